//! A rough conductor: GGX (Trowbridge–Reitz) microfacets with
//! height-correlated Smith shadowing, sampled by the normals visible from
//! the viewing direction (Heitz 2018), with the conductor's Fresnel at the
//! microfacet.

use super::{flip_z, ggx, reflect, upper, BsdfSample, Fresnel};
use glam::{Vec2, Vec3};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Conductor {
    pub fresnel: Fresnel,
    /// GGX α = roughness², at least [`super::ALPHA_MIN`].
    pub alpha: f32,
    pub two_sided: bool,
}

impl Conductor {
    #[inline]
    pub fn eval(&self, wo: Vec3, wi: Vec3) -> Vec3 {
        let Some((wo, wi)) = upper(wo, wi, self.two_sided) else {
            return Vec3::ZERO;
        };
        match ggx::half(wo, wi) {
            Some(h) => self.fresnel.eval(wo.dot(h)) * ggx::eval_no_fresnel(self.alpha, wo, wi, h),
            None => Vec3::ZERO,
        }
    }

    #[inline]
    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        match upper(wo, wi, self.two_sided) {
            Some((wo, wi)) => ggx::half(wo, wi).map_or(0.0, |h| ggx::pdf(self.alpha, wo, h)),
            None => 0.0,
        }
    }

    #[inline]
    pub fn sample(&self, wo: Vec3, u: Vec2) -> Option<BsdfSample> {
        let back = wo.z < 0.0;
        let (wo, _) = upper(wo, wo, self.two_sided)?;
        let h = ggx::sample_visible_normal(self.alpha, wo, u);
        let wi = reflect(wo, h);
        if wi.z <= 0.0 {
            return None;
        }
        let pdf = ggx::pdf(self.alpha, wo, h);
        if pdf.is_nan() || pdf <= 0.0 {
            return None;
        }
        Some(BsdfSample {
            wi: if back { flip_z(wi) } else { wi },
            weight: self.fresnel.eval(wo.dot(h)) * ggx::weight_no_fresnel(self.alpha, wo, wi),
            pdf,
            delta: false,
        })
    }
}
