//! Jittered stratification: each dimension pair of a pixel's `n×n` samples
//! puts one sample in each of `n×n` strata (one per stratum in each single
//! dimension too, with `n²` strata), visited in an order permuted per
//! (pixel, dimension) so that dimensions stay uncorrelated.

use super::{bits_to_unit, hash2, hash3, mix64, Sampler};

#[derive(Clone, Debug)]
pub struct Stratified {
    seed: u64,
    grid: u32,
    pixel_key: u64,
    index: u32,
}

impl Stratified {
    /// The side of the grid used for `spp` samples.
    pub fn grid_for(spp: u32) -> u32 {
        ((spp as f64).sqrt().round() as u32).max(1)
    }
}

/// Kensler's hashed permutation ("Correlated Multi-Jittered Sampling"):
/// element `i` of a random permutation of `0..n` chosen by `key`.
pub fn permute(mut i: u32, n: u32, key: u32) -> u32 {
    if n <= 1 {
        return 0;
    }
    let mut w = n - 1;
    w |= w >> 1;
    w |= w >> 2;
    w |= w >> 4;
    w |= w >> 8;
    w |= w >> 16;
    loop {
        i ^= key;
        i = i.wrapping_mul(0xe170893d);
        i ^= key >> 16;
        i ^= (i & w) >> 4;
        i ^= key >> 8;
        i = i.wrapping_mul(0x0929eb3f);
        i ^= key >> 23;
        i ^= (i & w) >> 1;
        i = i.wrapping_mul(1 | key >> 27);
        i = i.wrapping_mul(0x6935fa69);
        i ^= (i & w) >> 11;
        i = i.wrapping_mul(0x74dcb303);
        i ^= (i & w) >> 2;
        i = i.wrapping_mul(0x9e501cc3);
        i ^= (i & w) >> 2;
        i = i.wrapping_mul(0xc860a3df);
        i &= w;
        i ^= i >> 5;
        if i < n {
            break;
        }
    }
    (i.wrapping_add(key)) % n
}

impl Stratified {
    /// The stratum and the per-round key of the current sample in `dim`;
    /// samples past the grid start a new, independently permuted round.
    #[inline]
    fn stratum(&self, dim: u32, n: u32) -> (u32, u64) {
        let round = self.index / n;
        let key = hash3(self.pixel_key, dim as u64, round as u64);
        (permute(self.index % n, n, key as u32), key)
    }
}

impl Sampler for Stratified {
    fn new(seed: u64, spp: u32) -> Self {
        Stratified {
            seed: mix64(seed ^ 0x57a7),
            grid: Self::grid_for(spp),
            pixel_key: 0,
            index: 0,
        }
    }
    #[inline]
    fn start(&mut self, pixel: u32, index: u32) {
        self.pixel_key = hash2(self.seed, pixel as u64);
        self.index = index;
    }
    #[inline]
    fn get1(&mut self, dim: u32) -> f32 {
        let n = self.grid * self.grid;
        let (s, key) = self.stratum(dim, n);
        let jitter = bits_to_unit((hash2(key, self.index as u64) >> 32) as u32);
        ((s as f32 + jitter) / n as f32).min(ONE_MINUS_EPS)
    }
    #[inline]
    fn get2(&mut self, dim: u32) -> glam::Vec2 {
        let g = self.grid;
        let (s, key) = self.stratum(dim, g * g);
        let j = hash2(key ^ 0x2d2d, self.index as u64);
        let (jx, jy) = (bits_to_unit(j as u32), bits_to_unit((j >> 32) as u32));
        glam::Vec2::new(
            (((s % g) as f32 + jx) / g as f32).min(ONE_MINUS_EPS),
            (((s / g) as f32 + jy) / g as f32).min(ONE_MINUS_EPS),
        )
    }
}

pub(crate) const ONE_MINUS_EPS: f32 = 1.0 - f32::EPSILON / 2.0;
