//! Lanes of f32 and u32 for the packet path tracer: one trait, [`Simd`],
//! with a type of eight lanes on AVX2 ([`avx2::Avx2`], what the crate is
//! built for) and of sixteen on AVX-512 ([`avx512::Avx512`], chosen at run
//! time where the CPU has it). The path loop is written once, generic over
//! it, and every function it calls is `#[inline(always)]` so that the whole
//! loop is compiled for the lane type it is instantiated with.
//!
//! The arithmetic is the scalar renderer's, lane by lane, without fused
//! multiply-adds where the scalar code has none, so a lane fed the same
//! random numbers follows the same path.

pub mod avx2;
#[cfg(target_arch = "x86_64")]
pub mod avx512;
pub mod scalar;

#[cfg(target_arch = "x86_64")]
include!("features.rs");
#[cfg(target_arch = "x86_64")]
pub(crate) use avx512_features;

use std::ops::{Add, BitAnd, BitOr, BitXor, Div, Mul, Neg, Not, Shl, Shr, Sub};

/// A lane width and its types.
pub trait Simd: Copy + Send + Sync + 'static {
    /// Lanes.
    const W: usize;
    type F: Float<M = Self::M, U = Self::U>;
    type U: Uint<M = Self::M, F = Self::F>;
    type M: Mask;
}

/// A mask: one boolean per lane.
pub trait Mask:
    Copy + BitAnd<Output = Self> + BitOr<Output = Self> + Not<Output = Self> + 'static
{
    fn splat(b: bool) -> Self;
    /// Lane i is bit i.
    fn bits(self) -> u32;
    fn from_bits(bits: u32) -> Self;
    #[inline(always)]
    fn any(self) -> bool {
        self.bits() != 0
    }
    #[inline(always)]
    fn none(self) -> bool {
        self.bits() == 0
    }
    /// `self & !other`.
    #[inline(always)]
    fn and_not(self, other: Self) -> Self {
        self & !other
    }
}

/// Lanes of f32.
pub trait Float:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + 'static
{
    type M: Mask;
    type U: Uint<M = Self::M, F = Self>;
    fn splat(v: f32) -> Self;
    fn load(s: &[f32]) -> Self;
    fn store(self, out: &mut [f32]);
    fn lane(self, i: usize) -> f32;
    fn sqrt(self) -> Self;
    fn abs(self) -> Self;
    /// `self − a·b` rounded once (a fused negated multiply-add).
    fn sub_mul(self, a: Self, b: Self) -> Self;
    /// The smaller of each pair (no NaN ordering: never given NaN).
    fn min(self, o: Self) -> Self;
    fn max(self, o: Self) -> Self;
    fn lt(self, o: Self) -> Self::M;
    fn le(self, o: Self) -> Self::M;
    fn gt(self, o: Self) -> Self::M;
    fn ge(self, o: Self) -> Self::M;
    fn eq(self, o: Self) -> Self::M;
    /// Lanes where `m` holds take `a`, the others `b`.
    fn select(m: Self::M, a: Self, b: Self) -> Self;
    fn to_bits(self) -> Self::U;
    fn from_bits(u: Self::U) -> Self;
    /// Truncated toward zero to an integer (for 0 ≤ self < 2³¹).
    fn to_u32(self) -> Self::U;
    /// `table[idx[i]]` per lane, for indices 0 to 3: one in-lane permute
    /// of the table broadcast, where a pick from three values by masks
    /// would take two blends and hold two masks.
    fn pick4(table: &[f32; 4], idx: Self::U) -> Self;
    /// Finite and not NaN.
    #[inline(always)]
    fn is_finite(self) -> Self::M {
        self.abs().lt(Self::splat(f32::INFINITY))
    }
    /// The magnitude of `self` with the sign of `s`.
    #[inline(always)]
    fn copysign(self, s: Self) -> Self {
        let sign = Self::U::splat(0x8000_0000);
        Self::from_bits((self.to_bits() & !sign) | (s.to_bits() & sign))
    }
    #[inline(always)]
    fn zero() -> Self {
        Self::splat(0.0)
    }
}

/// Lanes of u32 (wrapping arithmetic).
pub trait Uint:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + BitAnd<Output = Self>
    + BitOr<Output = Self>
    + BitXor<Output = Self>
    + Not<Output = Self>
    + Shl<u32, Output = Self>
    + Shr<u32, Output = Self>
    + 'static
{
    type M: Mask;
    type F: Float<M = Self::M, U = Self>;
    fn splat(v: u32) -> Self;
    fn load(s: &[u32]) -> Self;
    fn store(self, out: &mut [u32]);
    fn lane(self, i: usize) -> u32;
    fn eq(self, o: Self) -> Self::M;
    /// Unsigned less-than.
    fn lt(self, o: Self) -> Self::M;
    fn select(m: Self::M, a: Self, b: Self) -> Self;
    /// The lanes' values as floats (exact below 2²⁴).
    fn to_f32(self) -> Self::F;
    /// `table[self[i]]` per lane.
    ///
    /// # Safety
    /// Every lane must index within `table`.
    unsafe fn gather(self, table: &[u32]) -> Self;
    /// `table[self[i]]` per lane.
    ///
    /// # Safety
    /// Every lane must index within `table`.
    unsafe fn gather_f32(self, table: &[f32]) -> Self::F;
    /// Lane `self[i]` of `table` per lane, for indices below the lane
    /// count: one permute across the vector, where a gather from memory
    /// would load lane by lane.
    fn permute(self, table: Self) -> Self;
    /// 0, 1, 2, …
    fn iota() -> Self;
    /// Each lane's 32 bits in reverse order.
    fn reverse_bits(self) -> Self;
}

/// Three lanes of coordinates: a vector per lane.
#[derive(Clone, Copy, Debug)]
pub struct V3<F> {
    pub x: F,
    pub y: F,
    pub z: F,
}

impl<F: Float> V3<F> {
    #[inline(always)]
    pub fn new(x: F, y: F, z: F) -> Self {
        V3 { x, y, z }
    }
    #[inline(always)]
    pub fn splat(v: glam::Vec3) -> Self {
        V3::new(F::splat(v.x), F::splat(v.y), F::splat(v.z))
    }
    #[inline(always)]
    pub fn zero() -> Self {
        V3::new(F::zero(), F::zero(), F::zero())
    }
    #[inline(always)]
    pub fn dot(self, o: Self) -> F {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    #[inline(always)]
    pub fn cross(self, o: Self) -> Self {
        V3::new(
            self.y * o.z - o.y * self.z,
            self.z * o.x - o.z * self.x,
            self.x * o.y - o.x * self.y,
        )
    }
    #[inline(always)]
    pub fn length_squared(self) -> F {
        self.dot(self)
    }
    #[inline(always)]
    pub fn scale(self, s: F) -> Self {
        V3::new(self.x * s, self.y * s, self.z * s)
    }
    /// The component-wise product.
    #[inline(always)]
    pub fn mul_elem(self, o: Self) -> Self {
        V3::new(self.x * o.x, self.y * o.y, self.z * o.z)
    }
    #[inline(always)]
    pub fn abs(self) -> Self {
        V3::new(self.x.abs(), self.y.abs(), self.z.abs())
    }
    /// Unit length (glam's `normalize`: times 1/length).
    #[inline(always)]
    pub fn normalize(self) -> Self {
        self.scale(F::splat(1.0) / self.length_squared().sqrt())
    }
    #[inline(always)]
    pub fn select(m: F::M, a: Self, b: Self) -> Self {
        V3::new(
            F::select(m, a.x, b.x),
            F::select(m, a.y, b.y),
            F::select(m, a.z, b.z),
        )
    }
    #[inline(always)]
    pub fn max_element(self) -> F {
        self.x.max(self.y).max(self.z)
    }
    /// Lane `i` as a glam vector.
    #[inline(always)]
    pub fn lane(self, i: usize) -> glam::Vec3 {
        glam::Vec3::new(self.x.lane(i), self.y.lane(i), self.z.lane(i))
    }
}

impl<F: Float> Add for V3<F> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        V3::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}

impl<F: Float> Sub for V3<F> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        V3::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}

impl<F: Float> Neg for V3<F> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        V3::new(-self.x, -self.y, -self.z)
    }
}

#[cfg(test)]
mod tests;
