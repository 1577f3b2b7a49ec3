//! Eight lanes on AVX2 (and FMA, which the crate is built for: x86-64-v3).
//! Masks are vectors of all-ones or all-zeros lanes.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;
use std::ops::{Add, BitAnd, BitOr, BitXor, Div, Mul, Neg, Not, Shl, Shr, Sub};

use super::{Float, Mask, Simd, Uint};

#[derive(Clone, Copy, Debug)]
pub struct Avx2;

impl Simd for Avx2 {
    const W: usize = 8;
    type F = F8;
    type U = U8;
    type M = M8;
}

#[derive(Clone, Copy, Debug)]
#[repr(transparent)]
pub struct F8(pub __m256);
#[derive(Clone, Copy, Debug)]
#[repr(transparent)]
pub struct U8(pub __m256i);
#[derive(Clone, Copy, Debug)]
#[repr(transparent)]
pub struct M8(pub __m256);

// SAFETY (every `unsafe` block below): the crate is built with AVX2 and FMA
// enabled (.cargo/config.toml, x86-64-v3), so these intrinsics are always
// available; loads and stores go through slices of at least eight lanes.

impl Mask for M8 {
    #[inline(always)]
    fn splat(b: bool) -> Self {
        unsafe { M8(_mm256_castsi256_ps(_mm256_set1_epi32(-(b as i32)))) }
    }
    #[inline(always)]
    fn bits(self) -> u32 {
        unsafe { _mm256_movemask_ps(self.0) as u32 }
    }
    #[inline(always)]
    fn from_bits(bits: u32) -> Self {
        unsafe {
            let b = _mm256_set1_epi32(bits as i32);
            let lane = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
            M8(_mm256_castsi256_ps(_mm256_cmpeq_epi32(
                _mm256_and_si256(b, lane),
                lane,
            )))
        }
    }
    #[inline(always)]
    fn and_not(self, other: Self) -> Self {
        unsafe { M8(_mm256_andnot_ps(other.0, self.0)) }
    }
}

impl BitAnd for M8 {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        unsafe { M8(_mm256_and_ps(self.0, o.0)) }
    }
}
impl BitOr for M8 {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, o: Self) -> Self {
        unsafe { M8(_mm256_or_ps(self.0, o.0)) }
    }
}
impl Not for M8 {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        unsafe {
            M8(_mm256_xor_ps(
                self.0,
                _mm256_castsi256_ps(_mm256_set1_epi32(-1)),
            ))
        }
    }
}

macro_rules! f8_op {
    ($tr:ident, $f:ident, $intr:ident) => {
        impl $tr for F8 {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                unsafe { F8($intr(self.0, o.0)) }
            }
        }
    };
}
f8_op!(Add, add, _mm256_add_ps);
f8_op!(Sub, sub, _mm256_sub_ps);
f8_op!(Mul, mul, _mm256_mul_ps);
f8_op!(Div, div, _mm256_div_ps);

impl Neg for F8 {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        unsafe { F8(_mm256_xor_ps(self.0, _mm256_set1_ps(-0.0))) }
    }
}

impl Float for F8 {
    type M = M8;
    type U = U8;
    #[inline(always)]
    fn splat(v: f32) -> Self {
        unsafe { F8(_mm256_set1_ps(v)) }
    }
    #[inline(always)]
    fn load(s: &[f32]) -> Self {
        assert!(s.len() >= 8);
        unsafe { F8(_mm256_loadu_ps(s.as_ptr())) }
    }
    #[inline(always)]
    fn store(self, out: &mut [f32]) {
        assert!(out.len() >= 8);
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), self.0) }
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f32 {
        let mut a = [0.0f32; 8];
        self.store(&mut a);
        a[i]
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        unsafe { F8(_mm256_sqrt_ps(self.0)) }
    }
    #[inline(always)]
    fn abs(self) -> Self {
        unsafe { F8(_mm256_andnot_ps(_mm256_set1_ps(-0.0), self.0)) }
    }
    #[inline(always)]
    fn sub_mul(self, a: Self, b: Self) -> Self {
        unsafe { F8(_mm256_fnmadd_ps(a.0, b.0, self.0)) }
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        unsafe { F8(_mm256_min_ps(self.0, o.0)) }
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        unsafe { F8(_mm256_max_ps(self.0, o.0)) }
    }
    #[inline(always)]
    fn lt(self, o: Self) -> M8 {
        unsafe { M8(_mm256_cmp_ps::<_CMP_LT_OQ>(self.0, o.0)) }
    }
    #[inline(always)]
    fn le(self, o: Self) -> M8 {
        unsafe { M8(_mm256_cmp_ps::<_CMP_LE_OQ>(self.0, o.0)) }
    }
    #[inline(always)]
    fn gt(self, o: Self) -> M8 {
        unsafe { M8(_mm256_cmp_ps::<_CMP_GT_OQ>(self.0, o.0)) }
    }
    #[inline(always)]
    fn ge(self, o: Self) -> M8 {
        unsafe { M8(_mm256_cmp_ps::<_CMP_GE_OQ>(self.0, o.0)) }
    }
    #[inline(always)]
    fn eq(self, o: Self) -> M8 {
        unsafe { M8(_mm256_cmp_ps::<_CMP_EQ_OQ>(self.0, o.0)) }
    }
    #[inline(always)]
    fn select(m: M8, a: Self, b: Self) -> Self {
        unsafe { F8(_mm256_blendv_ps(b.0, a.0, m.0)) }
    }
    #[inline(always)]
    fn to_bits(self) -> U8 {
        unsafe { U8(_mm256_castps_si256(self.0)) }
    }
    #[inline(always)]
    fn from_bits(u: U8) -> Self {
        unsafe { F8(_mm256_castsi256_ps(u.0)) }
    }
    #[inline(always)]
    fn to_u32(self) -> U8 {
        unsafe { U8(_mm256_cvttps_epi32(self.0)) }
    }
    #[inline(always)]
    fn pick4(table: &[f32; 4], idx: U8) -> Self {
        unsafe {
            let t = _mm_loadu_ps(table.as_ptr());
            F8(_mm256_permutevar_ps(_mm256_set_m128(t, t), idx.0))
        }
    }
}

macro_rules! u8_op {
    ($tr:ident, $f:ident, $intr:ident) => {
        impl $tr for U8 {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                unsafe { U8($intr(self.0, o.0)) }
            }
        }
    };
}
u8_op!(Add, add, _mm256_add_epi32);
u8_op!(Sub, sub, _mm256_sub_epi32);
u8_op!(Mul, mul, _mm256_mullo_epi32);
u8_op!(BitAnd, bitand, _mm256_and_si256);
u8_op!(BitOr, bitor, _mm256_or_si256);
u8_op!(BitXor, bitxor, _mm256_xor_si256);

impl Not for U8 {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        unsafe { U8(_mm256_xor_si256(self.0, _mm256_set1_epi32(-1))) }
    }
}
impl Shl<u32> for U8 {
    type Output = Self;
    #[inline(always)]
    fn shl(self, n: u32) -> Self {
        unsafe { U8(_mm256_sll_epi32(self.0, _mm_cvtsi32_si128(n as i32))) }
    }
}
impl Shr<u32> for U8 {
    type Output = Self;
    #[inline(always)]
    fn shr(self, n: u32) -> Self {
        unsafe { U8(_mm256_srl_epi32(self.0, _mm_cvtsi32_si128(n as i32))) }
    }
}

impl Uint for U8 {
    type M = M8;
    type F = F8;
    #[inline(always)]
    fn splat(v: u32) -> Self {
        unsafe { U8(_mm256_set1_epi32(v as i32)) }
    }
    #[inline(always)]
    fn load(s: &[u32]) -> Self {
        assert!(s.len() >= 8);
        unsafe { U8(_mm256_loadu_si256(s.as_ptr() as *const __m256i)) }
    }
    #[inline(always)]
    fn store(self, out: &mut [u32]) {
        assert!(out.len() >= 8);
        unsafe { _mm256_storeu_si256(out.as_mut_ptr() as *mut __m256i, self.0) }
    }
    #[inline(always)]
    fn lane(self, i: usize) -> u32 {
        let mut a = [0u32; 8];
        self.store(&mut a);
        a[i]
    }
    #[inline(always)]
    fn eq(self, o: Self) -> M8 {
        unsafe { M8(_mm256_castsi256_ps(_mm256_cmpeq_epi32(self.0, o.0))) }
    }
    #[inline(always)]
    fn lt(self, o: Self) -> M8 {
        // Unsigned order is signed order with the top bit flipped.
        unsafe {
            let top = _mm256_set1_epi32(i32::MIN);
            M8(_mm256_castsi256_ps(_mm256_cmpgt_epi32(
                _mm256_xor_si256(o.0, top),
                _mm256_xor_si256(self.0, top),
            )))
        }
    }
    #[inline(always)]
    fn select(m: M8, a: Self, b: Self) -> Self {
        unsafe {
            U8(_mm256_castps_si256(_mm256_blendv_ps(
                _mm256_castsi256_ps(b.0),
                _mm256_castsi256_ps(a.0),
                m.0,
            )))
        }
    }
    #[inline(always)]
    fn to_f32(self) -> F8 {
        // Exact for values below 2³¹ (converted as signed).
        unsafe { F8(_mm256_cvtepi32_ps(self.0)) }
    }
    #[inline(always)]
    unsafe fn gather(self, table: &[u32]) -> Self {
        U8(_mm256_i32gather_epi32::<4>(
            table.as_ptr() as *const i32,
            self.0,
        ))
    }
    #[inline(always)]
    unsafe fn gather_f32(self, table: &[f32]) -> F8 {
        F8(_mm256_i32gather_ps::<4>(table.as_ptr(), self.0))
    }
    #[inline(always)]
    fn permute(self, table: Self) -> Self {
        unsafe { U8(_mm256_permutevar8x32_epi32(table.0, self.0)) }
    }
    #[inline(always)]
    fn iota() -> Self {
        unsafe { U8(_mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7)) }
    }
    #[inline(always)]
    fn reverse_bits(self) -> Self {
        unsafe {
            // The bytes of each lane in reverse order, then the bits of each
            // byte through a table of reversed nibbles.
            let bytes = _mm256_setr_epi8(
                3, 2, 1, 0, 7, 6, 5, 4, 11, 10, 9, 8, 15, 14, 13, 12, 3, 2, 1, 0, 7, 6, 5, 4, 11,
                10, 9, 8, 15, 14, 13, 12,
            );
            let x = _mm256_shuffle_epi8(self.0, bytes);
            let rev = _mm256_setr_epi8(
                0x0, 0x8, 0x4, 0xc, 0x2, 0xa, 0x6, 0xe, 0x1, 0x9, 0x5, 0xd, 0x3, 0xb, 0x7, 0xf,
                0x0, 0x8, 0x4, 0xc, 0x2, 0xa, 0x6, 0xe, 0x1, 0x9, 0x5, 0xd, 0x3, 0xb, 0x7, 0xf,
            );
            let low = _mm256_set1_epi8(0x0f);
            let lo = _mm256_shuffle_epi8(rev, _mm256_and_si256(x, low));
            let hi = _mm256_shuffle_epi8(rev, _mm256_and_si256(_mm256_srli_epi16::<4>(x), low));
            U8(_mm256_or_si256(_mm256_slli_epi16::<4>(lo), hi))
        }
    }
}
