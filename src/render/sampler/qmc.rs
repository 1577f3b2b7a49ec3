//! Randomized quasi-Monte Carlo samplers: Halton, Hammersley and Sobol.
//!
//! Each is randomized per pixel by Owen scrambling (a random permutation of
//! the digits at every level, chosen by hashing the digits above it), so each
//! point is uniformly distributed — estimates stay unbiased and the per-pixel
//! variance keeps its meaning — while the points of one pixel keep their low
//! discrepancy.

use super::stratified::{permute, ONE_MINUS_EPS};
use super::{hash2, hash3, mix64, Sampler};

/// The first 128 primes: the Halton bases of dimensions 0..128. Dimensions
/// past that reuse the bases with an independent scramble.
const PRIMES: [u32; 128] = [
    2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53, 59, 61, 67, 71, 73, 79, 83, 89, 97,
    101, 103, 107, 109, 113, 127, 131, 137, 139, 149, 151, 157, 163, 167, 173, 179, 181, 191, 193,
    197, 199, 211, 223, 227, 229, 233, 239, 241, 251, 257, 263, 269, 271, 277, 281, 283, 293, 307,
    311, 313, 317, 331, 337, 347, 349, 353, 359, 367, 373, 379, 383, 389, 397, 401, 409, 419, 421,
    431, 433, 439, 443, 449, 457, 461, 463, 467, 479, 487, 491, 499, 503, 509, 521, 523, 541, 547,
    557, 563, 569, 571, 577, 587, 593, 599, 601, 607, 613, 617, 619, 631, 641, 643, 647, 653, 659,
    661, 673, 677, 683, 691, 701, 709, 719,
];

/// The radical inverse of `a` in `base`, Owen-scrambled by `key`: digit k is
/// permuted by a random permutation chosen from the key, the level k and the
/// digits below it — one independent permutation per node of the digit
/// tree. Each point is uniform on [0, 1), the elementary intervals of the
/// unscrambled points keep one point each, and the permutations break the
/// correlation between large neighbouring bases. (The level matters: without
/// it the prefixes 0 and 00 share a permutation, and a run of zero digits
/// maps to zero at every level.) Base 2 uses the Laine–Karras style hash
/// of the Sobol sampler, a full Owen scramble in a few operations.
pub fn owen_radical_inverse(mut a: u64, base: u32, key: u64) -> f32 {
    if base == 2 {
        use super::lanes::{hash32, owen_scramble_rev, to_unit};
        use crate::render::simd::scalar::{Scalar, U1};
        use crate::render::simd::Uint;
        let k = hash32(U1((key ^ (key >> 32)) as u32));
        // In the bit-reversed domain the van der Corput value of a is a itself.
        return to_unit::<Scalar>(owen_scramble_rev(U1(a as u32), k).reverse_bits()).0;
    }
    let b = base as u64;
    let inv_base = 1.0 / base as f64;
    let (mut reversed, mut inv_base_m, mut level) = (0u64, 1.0f64, 0u64);
    // Digits until the next one is below f32 resolution; all are scrambled,
    // even past the last nonzero digit of `a`.
    while inv_base_m > 1.0 / (1u64 << 24) as f64 {
        let next = a / b;
        let digit = a - next * b;
        let digit = permute(digit as u32, base, hash3(key, reversed, level) as u32) as u64;
        level += 1;
        reversed = reversed * b + digit;
        inv_base_m *= inv_base;
        a = next;
    }
    ((reversed as f64 * inv_base_m) as f32).min(ONE_MINUS_EPS)
}

/// Owen-scrambled Halton points; sample `i` of a pixel is point `i` of the
/// pixel's own scrambled sequence.
#[derive(Clone, Debug)]
pub struct Halton {
    seed: u64,
    pixel_key: u64,
    index: u32,
}

impl Sampler for Halton {
    fn new(seed: u64, _spp: u32) -> Self {
        Halton {
            seed: mix64(seed ^ 0x004a_170a),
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
        let base = PRIMES[dim as usize % PRIMES.len()];
        owen_radical_inverse(self.index as u64, base, hash2(self.pixel_key, dim as u64))
    }
}

/// Hammersley points for a known sample count N: dimension 0 is i/N
/// (rotated by a per-pixel random shift), the rest are scrambled radical
/// inverses in bases 2, 3, 5, …
#[derive(Clone, Debug)]
pub struct Hammersley {
    seed: u64,
    n: u32,
    pixel_key: u64,
    index: u32,
}

impl Sampler for Hammersley {
    fn new(seed: u64, spp: u32) -> Self {
        Hammersley {
            seed: mix64(seed ^ 0x4a33),
            n: spp.max(1),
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
        // Samples past N start another, independently randomized point set.
        let round = (self.index / self.n) as u64;
        let i = self.index % self.n;
        let key = hash3(self.pixel_key, dim as u64, round);
        if dim == 0 {
            let shift = super::bits_to_unit((key >> 32) as u32) as f64;
            let x = (i as f64 / self.n as f64 + shift).fract();
            (x as f32).min(ONE_MINUS_EPS)
        } else {
            let base = PRIMES[(dim as usize - 1) % PRIMES.len()];
            owen_radical_inverse(i as u64, base, key)
        }
    }
}

/// Owen-scrambled Sobol points (Burley 2020), seeded per pixel and padded in
/// 2D pairs: each pair of dimensions is a stratified 2D Sobol point set (a
/// (0, 2)-sequence), independently shuffled from the others, computed four
/// dimensions at a time. The arithmetic is in
/// [`super::lanes`], shared with the packet path tracer.
#[derive(Clone, Debug)]
pub struct Sobol {
    seed: u64,
    pixel_key: u32,
    index: u32,
    /// The last set of four dimensions computed for the current sample
    /// (u32::MAX: none).
    set: u32,
    values: [f32; 4],
}

impl Sobol {
    /// The seed's key, as the lanes of the packet path tracer use it.
    pub fn seed_key(&self) -> u64 {
        self.seed
    }
}

impl Sampler for Sobol {
    fn new(seed: u64, _spp: u32) -> Self {
        Sobol {
            seed: mix64(seed ^ 0x50b0),
            pixel_key: 0,
            index: 0,
            set: u32::MAX,
            values: [0.0; 4],
        }
    }
    #[inline]
    fn start(&mut self, pixel: u32, index: u32) {
        self.pixel_key = super::lanes::pixel_key(self.seed, pixel);
        self.index = index;
        self.set = u32::MAX;
    }
    #[inline]
    fn get1(&mut self, dim: u32) -> f32 {
        let set = dim / 4;
        if set != self.set {
            self.values = super::lanes::sobol_4d1(self.pixel_key, self.index, set);
            self.set = set;
        }
        self.values[(dim % 4) as usize]
    }
}
