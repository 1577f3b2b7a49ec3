//! Smooth glass: exact dielectric Fresnel, reflection or refraction chosen
//! with probability F or 1 − F, two-sided. `eta` is the index inside (the
//! side the normal points away from) relative to outside; below 1, a bubble.

use super::{fresnel_dielectric, BsdfSample};
use glam::Vec3;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dielectric {
    pub eta: f32,
}

impl Dielectric {
    /// Both weights are F/F and (1 − F)/(1 − F) times the radiance scaling,
    /// so a sample carries exactly 1 (reflection) or (η_o/η_i)²
    /// (refraction): radiance/η² is what crosses the boundary unchanged.
    #[inline]
    pub fn sample(&self, wo: Vec3, u_lobe: f32) -> BsdfSample {
        let f = fresnel_dielectric(wo.z, self.eta);
        if u_lobe < f || f >= 1.0 {
            return BsdfSample {
                wi: Vec3::new(-wo.x, -wo.y, wo.z),
                weight: Vec3::ONE,
                pdf: f,
                delta: true,
            };
        }
        // η_t/η_i for light crossing from wi's side to wo's side.
        let (etap, sign) = if wo.z >= 0.0 {
            (self.eta, 1.0)
        } else {
            (1.0 / self.eta, -1.0)
        };
        let cos_o = wo.z.abs();
        let sin2_t = (1.0 - cos_o * cos_o).max(0.0) / (etap * etap);
        let cos_t = (1.0 - sin2_t).max(0.0).sqrt();
        let wi = (-wo / etap + Vec3::new(0.0, 0.0, sign * (cos_o / etap - cos_t))).normalize();
        BsdfSample {
            wi,
            weight: Vec3::splat(1.0 / (etap * etap)),
            pdf: 1.0 - f,
            delta: true,
        }
    }
}
