//! glTF 2.0 metallic-roughness: a GGX specular lobe with
//! F0 = mix(0.04, base_color, metallic) over a Lambertian base of colour
//! (1 − metallic)·base_color weighted by 1 − F. F is Schlick's at the
//! viewing angle, F(n·ωo), in both lobes, which bounds the albedo exactly:
//! F·1 + (1 − F)·1 ≤ 1 (glTF's F(ωo·h) inside the diffuse weight can
//! exceed 1 at grazing angles); the price is a BSDF that is not reciprocal,
//! which a path traced from the camera does not need. A lobe is chosen with
//! probability from the two lobes' weights; the pdf is the mixture's.

use super::{flip_z, ggx, reflect, schlick, upper, BsdfSample};
use crate::render::geometry::luminance;
use crate::render::warp;
use glam::{Vec2, Vec3};
use std::f32::consts::FRAC_1_PI;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Principled {
    pub base_color: Vec3,
    pub metallic: f32,
    /// GGX α = roughness², at least [`super::ALPHA_MIN`] (never a delta).
    pub alpha: f32,
    pub two_sided: bool,
}

impl Principled {
    /// F0 and the diffuse colour.
    #[inline]
    fn colours(&self) -> (Vec3, Vec3) {
        (
            Vec3::splat(0.04).lerp(self.base_color, self.metallic),
            self.base_color * (1.0 - self.metallic),
        )
    }

    /// Probability of sampling the specular lobe: its share of the two
    /// lobes' weights at this viewing angle.
    #[inline]
    fn specular_prob(f0: Vec3, diffuse: Vec3, cos_o: f32) -> f32 {
        let f = schlick(f0, cos_o);
        let s = luminance(f);
        let d = luminance((Vec3::ONE - f) * diffuse);
        if s + d > 0.0 {
            s / (s + d)
        } else {
            1.0
        }
    }

    #[inline]
    pub fn eval(&self, wo: Vec3, wi: Vec3) -> Vec3 {
        let Some((wo, wi)) = upper(wo, wi, self.two_sided) else {
            return Vec3::ZERO;
        };
        let Some(h) = ggx::half(wo, wi) else {
            return Vec3::ZERO;
        };
        let (f0, diffuse) = self.colours();
        let f = schlick(f0, wo.z);
        f * ggx::eval_no_fresnel(self.alpha, wo, wi, h)
            + (Vec3::ONE - f) * diffuse * (FRAC_1_PI * wi.z)
    }

    #[inline]
    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        let Some((wo, wi)) = upper(wo, wi, self.two_sided) else {
            return 0.0;
        };
        let Some(h) = ggx::half(wo, wi) else {
            return 0.0;
        };
        let (f0, diffuse) = self.colours();
        let ps = Self::specular_prob(f0, diffuse, wo.z);
        ps * ggx::pdf(self.alpha, wo, h) + (1.0 - ps) * warp::cosine_hemisphere_pdf(wi.z)
    }

    #[inline]
    pub fn sample(&self, wo: Vec3, u: Vec2, u_lobe: f32) -> Option<BsdfSample> {
        let back = wo.z < 0.0;
        let (wo_u, _) = upper(wo, wo, self.two_sided)?;
        let (f0, diffuse) = self.colours();
        let ps = Self::specular_prob(f0, diffuse, wo_u.z);
        let wi = if u_lobe < ps {
            reflect(wo_u, ggx::sample_visible_normal(self.alpha, wo_u, u))
        } else {
            warp::cosine_hemisphere(u)
        };
        if wi.z <= 0.0 {
            return None;
        }
        let wi = if back { flip_z(wi) } else { wi };
        let pdf = self.pdf(wo, wi);
        if pdf.is_nan() || pdf <= 0.0 {
            return None;
        }
        Some(BsdfSample {
            wi,
            weight: self.eval(wo, wi) / pdf,
            pdf,
            delta: false,
        })
    }
}
