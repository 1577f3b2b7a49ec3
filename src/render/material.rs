//! Materials and their BSDFs, evaluated in the local shading frame (z is the
//! normal). Only what scenes use is modelled; every BSDF has `eval`,
//! `sample` and `pdf` that agree with each other.

use super::warp;
use glam::{Vec2, Vec3};
use std::f32::consts::FRAC_1_PI;

#[derive(Clone, Debug)]
pub enum Material {
    /// One-sided Lambertian reflector: fr = albedo/π on the front, black
    /// behind.
    Diffuse { albedo: Vec3 },
}

/// A sampled direction: `weight` = fr·cos θ / pdf.
#[derive(Clone, Copy, Debug)]
pub struct BsdfSample {
    pub wi: Vec3,
    pub weight: Vec3,
    pub pdf: f32,
}

impl Material {
    /// fr(wo, wi)·cos θi, both directions local.
    #[inline]
    pub fn eval(&self, wo: Vec3, wi: Vec3) -> Vec3 {
        match self {
            Material::Diffuse { albedo } => {
                if wo.z <= 0.0 || wi.z <= 0.0 {
                    Vec3::ZERO
                } else {
                    *albedo * (FRAC_1_PI * wi.z)
                }
            }
        }
    }

    /// The solid-angle pdf with which `sample` picks `wi`.
    #[inline]
    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        match self {
            Material::Diffuse { .. } => {
                if wo.z <= 0.0 || wi.z <= 0.0 {
                    0.0
                } else {
                    warp::cosine_hemisphere_pdf(wi.z)
                }
            }
        }
    }

    /// Importance-samples fr·cos θ.
    #[inline]
    pub fn sample(&self, wo: Vec3, u: Vec2, _u_lobe: f32) -> Option<BsdfSample> {
        match self {
            Material::Diffuse { albedo } => {
                if wo.z <= 0.0 {
                    return None;
                }
                let wi = warp::cosine_hemisphere(u);
                let pdf = warp::cosine_hemisphere_pdf(wi.z);
                if pdf <= 0.0 {
                    return None;
                }
                Some(BsdfSample {
                    wi,
                    weight: *albedo,
                    pdf,
                })
            }
        }
    }

    /// The material with its albedo multiplied by `k` (a texel): how an
    /// albedo texture applies.
    #[inline]
    pub fn tinted(&self, k: Vec3) -> Material {
        match self {
            Material::Diffuse { albedo } => Material::Diffuse {
                albedo: *albedo * k,
            },
        }
    }

    /// Whether the material reflects only on its front side.
    pub fn one_sided(&self) -> bool {
        matches!(self, Material::Diffuse { .. })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diffuse_sample_eval_pdf_agree() {
        let m = Material::Diffuse {
            albedo: Vec3::splat(0.5),
        };
        let wo = Vec3::new(0.3, 0.1, 0.9).normalize();
        let mut rng = crate::render::sampler::Pcg::new(1);
        for _ in 0..1000 {
            let u = Vec2::new(rng.next_f32(), rng.next_f32());
            if let Some(s) = m.sample(wo, u, 0.0) {
                let pdf = m.pdf(wo, s.wi);
                assert!((pdf - s.pdf).abs() <= 1e-5 * pdf.max(1.0));
                let w = m.eval(wo, s.wi) / pdf;
                assert!((w - s.weight).abs().max_element() < 1e-4);
            }
        }
        // Behind the surface: black.
        assert_eq!(m.eval(-wo, wo), Vec3::ZERO);
        assert!(m.sample(-wo, Vec2::splat(0.5), 0.0).is_none());
    }

    #[test]
    fn diffuse_pdf_integrates_to_one() {
        let m = Material::Diffuse { albedo: Vec3::ONE };
        let wo = Vec3::Z;
        let n = 400;
        let mut sum = 0.0f64;
        for i in 0..n {
            for j in 0..n {
                let w = warp::uniform_sphere(Vec2::new(
                    (i as f32 + 0.5) / n as f32,
                    (j as f32 + 0.5) / n as f32,
                ));
                sum += m.pdf(wo, w) as f64;
            }
        }
        let integral = sum * 4.0 * std::f64::consts::PI / (n * n) as f64;
        assert!((integral - 1.0).abs() < 1e-3, "{integral}");
    }
}
