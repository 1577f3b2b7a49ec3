//! One lane: plain f32 and u32 (with wrapping arithmetic, as the vector
//! lanes have), so that code written for lanes also runs one value at a time
//! and gives the vector lanes' results exactly.

use std::ops::{Add, BitAnd, BitOr, BitXor, Div, Mul, Neg, Not, Shl, Shr, Sub};

use super::{Float, Mask, Simd, Uint};

#[derive(Clone, Copy, Debug)]
pub struct Scalar;

impl Simd for Scalar {
    const W: usize = 1;
    type F = F1;
    type U = U1;
    type M = M1;
}

#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(transparent)]
pub struct F1(pub f32);
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(transparent)]
pub struct U1(pub u32);
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(transparent)]
pub struct M1(pub bool);

impl Mask for M1 {
    #[inline(always)]
    fn splat(b: bool) -> Self {
        M1(b)
    }
    #[inline(always)]
    fn bits(self) -> u32 {
        self.0 as u32
    }
    #[inline(always)]
    fn from_bits(bits: u32) -> Self {
        M1(bits & 1 != 0)
    }
}
impl BitAnd for M1 {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        M1(self.0 & o.0)
    }
}
impl BitOr for M1 {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, o: Self) -> Self {
        M1(self.0 | o.0)
    }
}
impl Not for M1 {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        M1(!self.0)
    }
}

macro_rules! f1_op {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for F1 {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                F1(self.0 $op o.0)
            }
        }
    };
}
f1_op!(Add, add, +);
f1_op!(Sub, sub, -);
f1_op!(Mul, mul, *);
f1_op!(Div, div, /);
impl Neg for F1 {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        F1(-self.0)
    }
}

impl Float for F1 {
    type M = M1;
    type U = U1;
    #[inline(always)]
    fn splat(v: f32) -> Self {
        F1(v)
    }
    #[inline(always)]
    fn load(s: &[f32]) -> Self {
        F1(s[0])
    }
    #[inline(always)]
    fn store(self, out: &mut [f32]) {
        out[0] = self.0;
    }
    #[inline(always)]
    fn lane(self, _: usize) -> f32 {
        self.0
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        F1(self.0.sqrt())
    }
    #[inline(always)]
    fn abs(self) -> Self {
        F1(self.0.abs())
    }
    #[inline(always)]
    fn sub_mul(self, a: Self, b: Self) -> Self {
        F1((-a.0).mul_add(b.0, self.0))
    }
    // As vminps/vmaxps: the second operand when the first is not smaller
    // (larger), so the lanes agree exactly, NaN or not.
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        F1(if self.0 < o.0 { self.0 } else { o.0 })
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        F1(if self.0 > o.0 { self.0 } else { o.0 })
    }
    #[inline(always)]
    fn lt(self, o: Self) -> M1 {
        M1(self.0 < o.0)
    }
    #[inline(always)]
    fn le(self, o: Self) -> M1 {
        M1(self.0 <= o.0)
    }
    #[inline(always)]
    fn gt(self, o: Self) -> M1 {
        M1(self.0 > o.0)
    }
    #[inline(always)]
    fn ge(self, o: Self) -> M1 {
        M1(self.0 >= o.0)
    }
    #[inline(always)]
    fn eq(self, o: Self) -> M1 {
        M1(self.0 == o.0)
    }
    #[inline(always)]
    fn select(m: M1, a: Self, b: Self) -> Self {
        if m.0 {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn to_bits(self) -> U1 {
        U1(self.0.to_bits())
    }
    #[inline(always)]
    fn from_bits(u: U1) -> Self {
        F1(f32::from_bits(u.0))
    }
    #[inline(always)]
    fn to_u32(self) -> U1 {
        U1(self.0 as i32 as u32)
    }
    #[inline(always)]
    fn pick4(table: &[f32; 4], idx: U1) -> Self {
        F1(table[idx.0 as usize & 3])
    }
}

macro_rules! u1_op {
    ($tr:ident, $f:ident, $e:expr) => {
        impl $tr for U1 {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                let f: fn(u32, u32) -> u32 = $e;
                U1(f(self.0, o.0))
            }
        }
    };
}
u1_op!(Add, add, u32::wrapping_add);
u1_op!(Sub, sub, u32::wrapping_sub);
u1_op!(Mul, mul, u32::wrapping_mul);
u1_op!(BitAnd, bitand, |a, b| a & b);
u1_op!(BitOr, bitor, |a, b| a | b);
u1_op!(BitXor, bitxor, |a, b| a ^ b);
impl Not for U1 {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        U1(!self.0)
    }
}
impl Shl<u32> for U1 {
    type Output = Self;
    #[inline(always)]
    fn shl(self, n: u32) -> Self {
        U1(self.0.checked_shl(n).unwrap_or(0))
    }
}
impl Shr<u32> for U1 {
    type Output = Self;
    #[inline(always)]
    fn shr(self, n: u32) -> Self {
        U1(self.0.checked_shr(n).unwrap_or(0))
    }
}

impl Uint for U1 {
    type M = M1;
    type F = F1;
    #[inline(always)]
    fn splat(v: u32) -> Self {
        U1(v)
    }
    #[inline(always)]
    fn load(s: &[u32]) -> Self {
        U1(s[0])
    }
    #[inline(always)]
    fn store(self, out: &mut [u32]) {
        out[0] = self.0;
    }
    #[inline(always)]
    fn lane(self, _: usize) -> u32 {
        self.0
    }
    #[inline(always)]
    fn eq(self, o: Self) -> M1 {
        M1(self.0 == o.0)
    }
    #[inline(always)]
    fn lt(self, o: Self) -> M1 {
        M1(self.0 < o.0)
    }
    #[inline(always)]
    fn select(m: M1, a: Self, b: Self) -> Self {
        if m.0 {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn to_f32(self) -> F1 {
        F1(self.0 as i32 as f32)
    }
    #[inline(always)]
    unsafe fn gather(self, table: &[u32]) -> Self {
        U1(*table.get_unchecked(self.0 as usize))
    }
    #[inline(always)]
    unsafe fn gather_f32(self, table: &[f32]) -> F1 {
        F1(*table.get_unchecked(self.0 as usize))
    }
    #[inline(always)]
    fn permute(self, table: Self) -> Self {
        debug_assert_eq!(self.0, 0, "one lane: index 0 only");
        table
    }
    #[inline(always)]
    fn iota() -> Self {
        U1(0)
    }
    #[inline(always)]
    fn reverse_bits(self) -> Self {
        U1(self.0.reverse_bits())
    }
}
