//! Sixteen lanes on AVX-512 (F, VL, BW, DQ), chosen at run time: the crate
//! is built for x86-64-v3, so these types may only be used inside functions
//! compiled for those features (wrapped in `avx512_features! { fn ... }`)
//! and entered after `avx512_features!(detect)` said yes (see
//! `render::tile`). Every method is `#[inline(always)]`, so in such a
//! function the intrinsics are compiled in place. Masks are AVX-512 mask
//! registers.

use std::arch::x86_64::*;
use std::ops::{Add, BitAnd, BitOr, BitXor, Div, Mul, Neg, Not, Shl, Shr, Sub};

use super::{Float, Mask, Simd, Uint};

#[derive(Clone, Copy, Debug)]
pub struct Avx512;

impl Simd for Avx512 {
    const W: usize = 16;
    type F = F16;
    type U = U16;
    type M = M16;
}

#[derive(Clone, Copy, Debug)]
#[repr(transparent)]
pub struct F16(pub __m512);
#[derive(Clone, Copy, Debug)]
#[repr(transparent)]
pub struct U16(pub __m512i);
#[derive(Clone, Copy, Debug)]
#[repr(transparent)]
pub struct M16(pub __mmask16);

// SAFETY (every `unsafe` block below): these run only inside functions
// compiled with AVX-512 enabled, entered after the CPU was checked for it
// (module doc); loads and stores go through slices of at least 16 lanes.

impl Mask for M16 {
    #[inline(always)]
    fn splat(b: bool) -> Self {
        M16(if b { 0xffff } else { 0 })
    }
    #[inline(always)]
    fn bits(self) -> u32 {
        self.0 as u32
    }
    #[inline(always)]
    fn from_bits(bits: u32) -> Self {
        M16(bits as u16)
    }
}

impl BitAnd for M16 {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        M16(self.0 & o.0)
    }
}
impl BitOr for M16 {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, o: Self) -> Self {
        M16(self.0 | o.0)
    }
}
impl Not for M16 {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        M16(!self.0)
    }
}

macro_rules! f16_op {
    ($tr:ident, $f:ident, $intr:ident) => {
        impl $tr for F16 {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                unsafe { F16($intr(self.0, o.0)) }
            }
        }
    };
}
f16_op!(Add, add, _mm512_add_ps);
f16_op!(Sub, sub, _mm512_sub_ps);
f16_op!(Mul, mul, _mm512_mul_ps);
f16_op!(Div, div, _mm512_div_ps);

impl Neg for F16 {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        unsafe {
            F16(_mm512_castsi512_ps(_mm512_xor_si512(
                _mm512_castps_si512(self.0),
                _mm512_set1_epi32(i32::MIN),
            )))
        }
    }
}

impl Float for F16 {
    type M = M16;
    type U = U16;
    #[inline(always)]
    fn splat(v: f32) -> Self {
        unsafe { F16(_mm512_set1_ps(v)) }
    }
    #[inline(always)]
    fn load(s: &[f32]) -> Self {
        assert!(s.len() >= 16);
        unsafe { F16(_mm512_loadu_ps(s.as_ptr())) }
    }
    #[inline(always)]
    fn store(self, out: &mut [f32]) {
        assert!(out.len() >= 16);
        unsafe { _mm512_storeu_ps(out.as_mut_ptr(), self.0) }
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f32 {
        let mut a = [0.0f32; 16];
        self.store(&mut a);
        a[i]
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        unsafe { F16(_mm512_sqrt_ps(self.0)) }
    }
    #[inline(always)]
    fn abs(self) -> Self {
        unsafe { F16(_mm512_abs_ps(self.0)) }
    }
    #[inline(always)]
    fn sub_mul(self, a: Self, b: Self) -> Self {
        unsafe { F16(_mm512_fnmadd_ps(a.0, b.0, self.0)) }
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        unsafe { F16(_mm512_min_ps(self.0, o.0)) }
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        unsafe { F16(_mm512_max_ps(self.0, o.0)) }
    }
    #[inline(always)]
    fn lt(self, o: Self) -> M16 {
        unsafe { M16(_mm512_cmp_ps_mask::<_CMP_LT_OQ>(self.0, o.0)) }
    }
    #[inline(always)]
    fn le(self, o: Self) -> M16 {
        unsafe { M16(_mm512_cmp_ps_mask::<_CMP_LE_OQ>(self.0, o.0)) }
    }
    #[inline(always)]
    fn gt(self, o: Self) -> M16 {
        unsafe { M16(_mm512_cmp_ps_mask::<_CMP_GT_OQ>(self.0, o.0)) }
    }
    #[inline(always)]
    fn ge(self, o: Self) -> M16 {
        unsafe { M16(_mm512_cmp_ps_mask::<_CMP_GE_OQ>(self.0, o.0)) }
    }
    #[inline(always)]
    fn eq(self, o: Self) -> M16 {
        unsafe { M16(_mm512_cmp_ps_mask::<_CMP_EQ_OQ>(self.0, o.0)) }
    }
    #[inline(always)]
    fn select(m: M16, a: Self, b: Self) -> Self {
        unsafe { F16(_mm512_mask_blend_ps(m.0, b.0, a.0)) }
    }
    #[inline(always)]
    fn to_bits(self) -> U16 {
        unsafe { U16(_mm512_castps_si512(self.0)) }
    }
    #[inline(always)]
    fn from_bits(u: U16) -> Self {
        unsafe { F16(_mm512_castsi512_ps(u.0)) }
    }
    #[inline(always)]
    fn to_u32(self) -> U16 {
        unsafe { U16(_mm512_cvttps_epi32(self.0)) }
    }
    #[inline(always)]
    fn pick4(table: &[f32; 4], idx: U16) -> Self {
        unsafe {
            let t = _mm512_broadcast_f32x4(_mm_loadu_ps(table.as_ptr()));
            F16(_mm512_permutevar_ps(t, idx.0))
        }
    }
}

macro_rules! u16_op {
    ($tr:ident, $f:ident, $intr:ident) => {
        impl $tr for U16 {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                unsafe { U16($intr(self.0, o.0)) }
            }
        }
    };
}
u16_op!(Add, add, _mm512_add_epi32);
u16_op!(Sub, sub, _mm512_sub_epi32);
u16_op!(Mul, mul, _mm512_mullo_epi32);
u16_op!(BitAnd, bitand, _mm512_and_si512);
u16_op!(BitOr, bitor, _mm512_or_si512);
u16_op!(BitXor, bitxor, _mm512_xor_si512);

impl Not for U16 {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        unsafe { U16(_mm512_xor_si512(self.0, _mm512_set1_epi32(-1))) }
    }
}
impl Shl<u32> for U16 {
    type Output = Self;
    #[inline(always)]
    fn shl(self, n: u32) -> Self {
        unsafe { U16(_mm512_sll_epi32(self.0, _mm_cvtsi32_si128(n as i32))) }
    }
}
impl Shr<u32> for U16 {
    type Output = Self;
    #[inline(always)]
    fn shr(self, n: u32) -> Self {
        unsafe { U16(_mm512_srl_epi32(self.0, _mm_cvtsi32_si128(n as i32))) }
    }
}

impl Uint for U16 {
    type M = M16;
    type F = F16;
    #[inline(always)]
    fn splat(v: u32) -> Self {
        unsafe { U16(_mm512_set1_epi32(v as i32)) }
    }
    #[inline(always)]
    fn load(s: &[u32]) -> Self {
        assert!(s.len() >= 16);
        unsafe { U16(_mm512_loadu_si512(s.as_ptr() as *const __m512i)) }
    }
    #[inline(always)]
    fn store(self, out: &mut [u32]) {
        assert!(out.len() >= 16);
        unsafe { _mm512_storeu_si512(out.as_mut_ptr() as *mut __m512i, self.0) }
    }
    #[inline(always)]
    fn lane(self, i: usize) -> u32 {
        let mut a = [0u32; 16];
        self.store(&mut a);
        a[i]
    }
    #[inline(always)]
    fn eq(self, o: Self) -> M16 {
        unsafe { M16(_mm512_cmpeq_epi32_mask(self.0, o.0)) }
    }
    #[inline(always)]
    fn lt(self, o: Self) -> M16 {
        unsafe { M16(_mm512_cmplt_epu32_mask(self.0, o.0)) }
    }
    #[inline(always)]
    fn select(m: M16, a: Self, b: Self) -> Self {
        unsafe { U16(_mm512_mask_blend_epi32(m.0, b.0, a.0)) }
    }
    #[inline(always)]
    fn to_f32(self) -> F16 {
        unsafe { F16(_mm512_cvtepi32_ps(self.0)) }
    }
    #[inline(always)]
    unsafe fn gather(self, table: &[u32]) -> Self {
        U16(_mm512_i32gather_epi32::<4>(
            self.0,
            table.as_ptr() as *const i32,
        ))
    }
    #[inline(always)]
    unsafe fn gather_f32(self, table: &[f32]) -> F16 {
        F16(_mm512_i32gather_ps::<4>(self.0, table.as_ptr()))
    }
    #[inline(always)]
    fn permute(self, table: Self) -> Self {
        unsafe { U16(_mm512_permutexvar_epi32(self.0, table.0)) }
    }
    #[inline(always)]
    fn iota() -> Self {
        unsafe {
            U16(_mm512_setr_epi32(
                0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15,
            ))
        }
    }
    #[inline(always)]
    fn reverse_bits(self) -> Self {
        unsafe {
            // As on AVX2: bytes reversed per lane, then each byte's bits
            // through a table of reversed nibbles.
            let bytes = _mm512_set4_epi32(0x0c0d0e0f, 0x08090a0b, 0x04050607, 0x00010203);
            let x = _mm512_shuffle_epi8(self.0, bytes);
            let rev = _mm512_set4_epi32(0x0f070b03, 0x0d050901, 0x0e060a02, 0x0c040800);
            let low = _mm512_set1_epi8(0x0f);
            let lo = _mm512_shuffle_epi8(rev, _mm512_and_si512(x, low));
            let hi = _mm512_shuffle_epi8(rev, _mm512_and_si512(_mm512_srli_epi16::<4>(x), low));
            U16(_mm512_or_si512(_mm512_slli_epi16::<4>(lo), hi))
        }
    }
}
