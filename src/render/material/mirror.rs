//! The perfect mirror: a conductor of roughness 0, reflecting into the one
//! mirror direction with its Fresnel reflectance. A delta lobe: `eval` and
//! `pdf` are zero for every direction a sampler could propose.

use super::{flip_z, upper, BsdfSample, Fresnel};
use glam::Vec3;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mirror {
    pub fresnel: Fresnel,
    pub two_sided: bool,
}

impl Mirror {
    #[inline]
    pub fn sample(&self, wo: Vec3) -> Option<BsdfSample> {
        let back = wo.z < 0.0;
        let (w, _) = upper(wo, wo, self.two_sided)?;
        let wi = Vec3::new(-w.x, -w.y, w.z);
        Some(BsdfSample {
            wi: if back { flip_z(wi) } else { wi },
            weight: self.fresnel.eval(w.z),
            pdf: 1.0,
            delta: true,
        })
    }
}
