//! Independent uniform samples: a hash of (seed, pixel, index, dimension).
//! The arithmetic is in [`super::lanes`], shared with the packet path
//! tracer.

use super::lanes::{independent1, sample_key};
use super::{mix64, Sampler};

#[derive(Clone, Debug)]
pub struct Independent {
    seed: u64,
    key: (u32, u32),
}

impl Sampler for Independent {
    fn new(seed: u64, _spp: u32) -> Self {
        Independent {
            seed: mix64(seed ^ 0x1d3e_5a7b),
            key: (0, 0),
        }
    }
    #[inline]
    fn start(&mut self, pixel: u32, index: u32) {
        self.key = sample_key(self.seed, pixel, index);
    }
    #[inline]
    fn get1(&mut self, dim: u32) -> f32 {
        independent1(self.key.0, self.key.1, dim)
    }
}

impl Independent {
    /// The seed's key, as the lanes of the packet path tracer use it.
    pub fn seed_key(&self) -> u64 {
        self.seed
    }
}
