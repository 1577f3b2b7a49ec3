//! Independent uniform samples: a hash of (seed, pixel, index, dimension).

use super::{bits_to_unit, hash2, mix64, Sampler};

#[derive(Clone, Debug)]
pub struct Independent {
    seed: u64,
    key: u64,
}

impl Sampler for Independent {
    fn new(seed: u64, _spp: u32) -> Self {
        Independent {
            seed: mix64(seed ^ 0x1d3e_5a7b),
            key: 0,
        }
    }
    #[inline]
    fn start(&mut self, pixel: u32, index: u32) {
        self.key = hash2(self.seed, ((pixel as u64) << 32) | index as u64);
    }
    #[inline]
    fn get1(&mut self, dim: u32) -> f32 {
        bits_to_unit((hash2(self.key, dim as u64) >> 32) as u32)
    }
}
