//! The independent and Sobol samplers written once for lanes of paths
//! ([`Simd`]): the packet path tracer draws a dimension for eight or sixteen
//! paths in a few vector instructions, and the scalar samplers are the same
//! code on one lane ([`Scalar`]), so both give every (seed, pixel, sample
//! index, dimension) exactly the same value.
//!
//! - Independent: the dimension hashed with a 64-bit key of (seed, pixel,
//!   index), by a 32-bit integer hash (Wellons' "lowbias32") twice — no
//!   64-bit multiply, which AVX2 lacks.
//! - Sobol: Owen-scrambled Sobol points in 2D pairs (Burley 2020: the
//!   sample index shuffled by a nested uniform scramble, the first two Sobol
//!   dimensions, each scrambled on its own), every pair with its own
//!   shuffle, so the pairs are independent paddings of one another; pairs
//!   are computed two or four dimensions at a time. Scrambles are
//!   Laine–Karras-style hashes in the bit-reversed domain, where a carry
//!   only ever moves from a bit to more significant ones of the reversed
//!   value: each output bit depends on the input bits above it in the
//!   original order, as an Owen scramble must.

use crate::render::simd::scalar::{Scalar, F1, U1};
use crate::render::simd::{Float, Simd, Uint};

/// Wellons' lowbias32: a 32-bit integer hash with low bias.
#[inline(always)]
pub fn hash32<U: Uint>(x: U) -> U {
    let mut x = x;
    x = x ^ (x >> 16);
    x = x * U::splat(0x7feb_352d);
    x = x ^ (x >> 15);
    x = x * U::splat(0x846c_a68b);
    x ^ (x >> 16)
}

/// The top 24 bits as a float in [0, 1) (every value exact).
#[inline(always)]
pub fn to_unit<S: Simd>(bits: S::U) -> S::F {
    (bits >> 8).to_f32() * S::F::splat(1.0 / (1u32 << 24) as f32)
}

/// Dimension `dim` (per lane) of the independent sampler, from the
/// samples' key halves.
#[inline(always)]
pub fn independent<S: Simd>(lo: S::U, hi: S::U, dim: S::U) -> S::F {
    let h = hash32(hi ^ hash32(lo + dim * S::U::splat(0x9e37_79b9)));
    to_unit::<S>(h)
}

/// An Owen scramble of a bit-reversed value by `seed` (Laine–Karras hash,
/// with the constants Burley published for it).
#[inline(always)]
pub fn owen_scramble_rev<U: Uint>(x: U, seed: U) -> U {
    let mut x = x;
    x = x ^ (x * U::splat(0x3d20_adea));
    x = x + seed;
    x = x * ((seed >> 16) | U::splat(1));
    x = x ^ (x * U::splat(0x0552_6c56));
    x ^ (x * U::splat(0x53a2_2864))
}

/// Sobol dimension 1 of a 16-bit index, in the bit-reversed domain (bit j
/// is the point's j-th binary digit, as the index's bit j is dimension 0's).
///
/// Dimension 1's primitive polynomial is x + 1 (Joe and Kuo's table: degree
/// 1, m_1 = 1), so its direction numbers are v_i = v_{i−1} ⊕ (v_{i−1} ≫ 1):
/// the rows of Pascal's triangle mod 2. By Lucas's theorem, digit j is then
/// the XOR of the index bits i whose binary digits include j's (i & j = j),
/// a superset sum over the bits of the index, which four butterfly steps
/// compute — a step per bit of the digit's position.
#[inline(always)]
pub fn sobol_dim1_rev<U: Uint>(index: U) -> U {
    let mut y = index;
    y = y ^ ((y >> 1) & U::splat(0x5555));
    y = y ^ ((y >> 2) & U::splat(0x3333));
    y = y ^ ((y >> 4) & U::splat(0x0f0f));
    y ^ ((y >> 8) & U::splat(0x00ff))
}

/// The seed of set `set` of sample `index` of a pixel whose key is
/// `pixel_key`: each block of 2¹⁶ samples (`index >> 16`) is another
/// randomization.
#[inline(always)]
fn set_seed<U: Uint>(pixel_key: U, index: U, set: U) -> U {
    let block = index >> 16;
    hash32(pixel_key ^ hash32(block ^ (set * U::splat(0x2545_f491))))
}

/// The keys of a set's two pairs: the index shuffle's, then each
/// dimension's scramble.
const PAIR_KEYS: [[u32; 3]; 2] = [
    [0x79c6_8e4a, 0x912f_69ba, 0x174f_18ab],
    [0x1b87_3593, 0x691e_72ca, 0xb40c_c1b8],
];

/// Pair `pair` (0 or 1) of a set whose seed is `seed`, for the index
/// reversed (`rev`): the first two Sobol dimensions of the index under a
/// nested uniform scramble (a shuffle of its own), each dimension then
/// Owen-scrambled on its own.
#[inline(always)]
fn sobol_pair<S: Simd>(seed: S::U, rev: S::U, pair: usize) -> [S::F; 2] {
    let u = S::U::splat;
    let [shuffle, key0, key1] = PAIR_KEYS[pair];
    let shuffled = owen_scramble_rev(rev, hash32(seed ^ u(shuffle)));
    // Dimension 0's digits are the index's own bits.
    let d0 = shuffled.reverse_bits() & u(0xffff);
    let d1 = sobol_dim1_rev(d0);
    let s0 = owen_scramble_rev(d0, hash32(seed ^ u(key0)));
    let s1 = owen_scramble_rev(d1, hash32(seed ^ u(key1)));
    [
        to_unit::<S>(s0.reverse_bits()),
        to_unit::<S>(s1.reverse_bits()),
    ]
}

/// The four dimensions of set `set` of sample `index` of a pixel whose key
/// is `pixel_key` (`index` below 2¹⁶ within its block of samples).
///
/// A set is two 2D pairs, each the first two Sobol dimensions under an
/// index shuffle of its own, so every pair is a (0, 2)-sequence: the light
/// point and the BSDF direction are each as well stratified as the pixel
/// position. (The third and fourth Sobol dimensions, which a 4D set would
/// give the second pair, are not a (0, 2)-sequence; measured on the Cornell
/// box at 256 spp, the 2D pairs lower the MSE by 3–4%.)
#[inline(always)]
pub fn sobol_4d<S: Simd>(pixel_key: S::U, index: S::U, set: S::U) -> [S::F; 4] {
    let seed = set_seed(pixel_key, index, set);
    let rev = (index & S::U::splat(0xffff)).reverse_bits();
    let [a, b] = sobol_pair::<S>(seed, rev, 0);
    let [c, d] = sobol_pair::<S>(seed, rev, 1);
    [a, b, c, d]
}

/// The first two dimensions of [`sobol_4d`]'s set, at half its cost.
#[inline(always)]
pub fn sobol_2d<S: Simd>(pixel_key: S::U, index: S::U, set: S::U) -> [S::F; 2] {
    let seed = set_seed(pixel_key, index, set);
    let rev = (index & S::U::splat(0xffff)).reverse_bits();
    sobol_pair::<S>(seed, rev, 0)
}

/// The per-pixel keys of a render's seed, a 64-bit key per sample (two
/// halves) for the independent sampler and a 32-bit key per pixel for Sobol.
#[inline(always)]
pub fn sample_key(seed: u64, pixel: u32, index: u32) -> (u32, u32) {
    let k = super::hash2(seed, ((pixel as u64) << 32) | index as u64);
    (k as u32, (k >> 32) as u32)
}

#[inline(always)]
pub fn pixel_key(seed: u64, pixel: u32) -> u32 {
    (super::hash2(seed, pixel as u64) >> 32) as u32
}

/// [`independent`] on one lane.
#[inline(always)]
pub fn independent1(lo: u32, hi: u32, dim: u32) -> f32 {
    independent::<Scalar>(U1(lo), U1(hi), U1(dim)).0
}

/// [`sobol_4d`] on one lane.
#[inline(always)]
pub fn sobol_4d1(pixel_key: u32, index: u32, set: u32) -> [f32; 4] {
    sobol_4d::<Scalar>(U1(pixel_key), U1(index), U1(set)).map(|F1(x)| x)
}

/// A sampler for lanes of paths, each lane its own pixel and sample index.
pub trait LaneSampler<S: Simd>: Sized {
    /// For a render of `seed` (the scalar sampler's mixed seed).
    fn new(seed: u64) -> Self;
    /// Lanes `fresh` start sample `index` of `pixel`.
    fn start(&mut self, fresh: u32, pixel: &[u32], index: &[u32]);
    /// Dimensions `first..first + 4` of each lane's sample (`first` a
    /// multiple of four, per lane).
    fn dims4(&self, first: S::U) -> [S::F; 4];
    /// The first two of [`Self::dims4`]'s dimensions, for a caller that
    /// needs no more.
    fn dims2(&self, first: S::U) -> [S::F; 2];
}

/// [`super::Independent`] for lanes.
pub struct IndependentLanes<S: Simd> {
    seed: u64,
    lo: S::U,
    hi: S::U,
}

impl<S: Simd> LaneSampler<S> for IndependentLanes<S> {
    fn new(seed: u64) -> Self {
        IndependentLanes {
            seed,
            lo: S::U::splat(0),
            hi: S::U::splat(0),
        }
    }
    #[inline(always)]
    fn start(&mut self, fresh: u32, pixel: &[u32], index: &[u32]) {
        let (mut lo, mut hi) = ([0u32; 16], [0u32; 16]);
        self.lo.store(&mut lo);
        self.hi.store(&mut hi);
        let mut bits = fresh;
        while bits != 0 {
            let l = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            (lo[l], hi[l]) = sample_key(self.seed, pixel[l], index[l]);
        }
        self.lo = S::U::load(&lo);
        self.hi = S::U::load(&hi);
    }
    #[inline(always)]
    fn dims4(&self, first: S::U) -> [S::F; 4] {
        let u = S::U::splat;
        let mut out = [S::F::zero(); 4];
        for (k, o) in out.iter_mut().enumerate() {
            *o = independent::<S>(self.lo, self.hi, first + u(k as u32));
        }
        out
    }
    #[inline(always)]
    fn dims2(&self, first: S::U) -> [S::F; 2] {
        [
            independent::<S>(self.lo, self.hi, first),
            independent::<S>(self.lo, self.hi, first + S::U::splat(1)),
        ]
    }
}

/// [`super::Sobol`] for lanes.
pub struct SobolLanes<S: Simd> {
    seed: u64,
    key: S::U,
    index: S::U,
}

impl<S: Simd> LaneSampler<S> for SobolLanes<S> {
    fn new(seed: u64) -> Self {
        SobolLanes {
            seed,
            key: S::U::splat(0),
            index: S::U::splat(0),
        }
    }
    #[inline(always)]
    fn start(&mut self, fresh: u32, pixel: &[u32], index: &[u32]) {
        let (mut key, mut idx) = ([0u32; 16], [0u32; 16]);
        self.key.store(&mut key);
        self.index.store(&mut idx);
        let mut bits = fresh;
        while bits != 0 {
            let l = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            key[l] = pixel_key(self.seed, pixel[l]);
            idx[l] = index[l];
        }
        self.key = S::U::load(&key);
        self.index = S::U::load(&idx);
    }
    #[inline(always)]
    fn dims4(&self, first: S::U) -> [S::F; 4] {
        sobol_4d::<S>(self.key, self.index, first >> 2)
    }
    #[inline(always)]
    fn dims2(&self, first: S::U) -> [S::F; 2] {
        sobol_2d::<S>(self.key, self.index, first >> 2)
    }
}
