//! Eight lanes of f64 and u32: the operations the SIMD kernels are written in, one source
//! for every path.
//!
//! A kernel is a generic `#[inline(always)]` function over a [`Simd`] token; a path calls
//! it with its token inside a wrapper compiled for its features. [`Portable`] is plain Rust
//! over arrays (the AVX2 path is this code compiled for AVX2 and FMA, which the compiler
//! vectorises into pairs of 256-bit vectors; the portable path is the same code for the
//! baseline target); `simd::avx512::Avx512` maps each operation to one AVX-512 instruction.
//! A token is a proof that the CPU has the path's features: only the portable one can be
//! made without `unsafe`.
//!
//! Each operation is an IEEE operation rounded once, or an exact one; where an instruction's
//! rule differs from a plain expression, the operation follows the instruction (`min`,
//! `max`), and the portable lanes spell that rule out, so that every path gives the same
//! bits.

// Lanes are indexed in lockstep over several arrays (the form the compiler vectorises).
#![allow(clippy::needless_range_loop)]

use std::ops::{Add, BitAnd, BitOr, Div, Mul, Sub};

/// Lanes of every vector.
pub(crate) const W: usize = 8;

/// The lane operations of one SIMD path (see the module).
///
/// # Safety
/// A value of an implementing type may exist only where the CPU has the features its
/// operations use.
pub(crate) unsafe trait Simd: Copy {
    /// Eight f64.
    type F: Copy + Add<Output = Self::F> + Sub<Output = Self::F> + Mul<Output = Self::F> + Div<Output = Self::F>;
    /// Eight u32.
    type U: Copy;
    /// A lane mask of f64 comparisons.
    type M: Copy + BitAnd<Output = Self::M> + BitOr<Output = Self::M>;

    fn splat(self, v: f64) -> Self::F;
    #[cfg_attr(not(test), allow(dead_code))]
    fn load(self, v: &[f64; W]) -> Self::F;
    fn store(self, v: Self::F, out: &mut [f64; W]);
    fn splat_u(self, v: u32) -> Self::U;
    fn load_u(self, v: &[u32; W]) -> Self::U;
    fn store_u(self, v: Self::U, out: &mut [u32; W]);

    /// `if a < b { a } else { b }` (NaN in either gives `b`).
    fn min(self, a: Self::F, b: Self::F) -> Self::F;
    /// `if a > b { a } else { b }` (NaN in either gives `b`).
    fn max(self, a: Self::F, b: Self::F) -> Self::F;
    /// The sign bit cleared.
    fn abs(self, a: Self::F) -> Self::F;
    /// The sign bit flipped.
    fn neg(self, a: Self::F) -> Self::F;
    /// Rounded toward zero to an integer (NaN and infinities as they are).
    fn trunc(self, a: Self::F) -> Self::F;
    /// `v^(1/3)` as `cell::pyramid::cube_root` computes it (its operations in its order).
    fn cube_root(self, v: Self::F) -> Self::F;

    /// `a < b` (false with a NaN).
    fn lt(self, a: Self::F, b: Self::F) -> Self::M;
    /// `a > b` (false with a NaN).
    fn gt(self, a: Self::F, b: Self::F) -> Self::M;
    /// `a >= b` (false with a NaN).
    fn ge(self, a: Self::F, b: Self::F) -> Self::M;
    /// `a != b` (true with a NaN).
    fn ne(self, a: Self::F, b: Self::F) -> Self::M;
    /// `m ? a : b` per lane.
    fn select(self, m: Self::M, a: Self::F, b: Self::F) -> Self::F;
    /// Lane `j` of the mask as bit `j`.
    fn bits(self, m: Self::M) -> u8;

    /// `random::unit` of each lane: `(w + 1/2) 2^-32`.
    fn unit(self, w: Self::U) -> Self::F;
    /// A value in `[0, 2^32)` with no fraction, as u32 (exact; other lanes unspecified).
    fn to_u32(self, a: Self::F) -> Self::U;
    /// `table[i] + f (table[i + 1] - table[i])` with `i = min(p as usize, table.len() - 2)`
    /// (`as` truncates, NaN gives 0) and `f = p - i`: a table of at least two entries.
    fn interpolate(self, table: &[f64], p: Self::F) -> Self::F;

    /// `(a b) >> 32` and `(a b) mod 2^32` of the 64-bit product.
    fn mul_wide_u(self, a: Self::U, b: Self::U) -> (Self::U, Self::U);
    /// Wrapping sum.
    fn add_u(self, a: Self::U, b: Self::U) -> Self::U;
    fn or_u(self, a: Self::U, b: Self::U) -> Self::U;
    /// `a << 4`.
    fn shl4_u(self, a: Self::U) -> Self::U;
    /// `a << 16`.
    fn shl16_u(self, a: Self::U) -> Self::U;
    /// `a == b ? then : other` per lane.
    fn select_eq_u(self, a: Self::U, b: u32, then: Self::U, other: Self::U) -> Self::U;
    /// `m ? a : 0` per lane, `m` of the same lanes' f64 comparisons.
    fn maskz_u(self, m: Self::M, a: Self::U) -> Self::U;
    /// The lanes with `lo <= a < hi`.
    fn in_range_u(self, a: Self::U, lo: u32, hi: u32) -> Self::M;
}

/// Plain Rust lanes (see the module).
#[derive(Clone, Copy, Default)]
pub(crate) struct Portable;

/// Eight f64 of [`Portable`].
#[derive(Clone, Copy)]
pub(crate) struct F8(pub(crate) [f64; W]);
/// A mask of [`Portable`]: all ones or zero per lane, as the vector comparisons give (so
/// that a selection is bitwise and vectorises).
#[derive(Clone, Copy)]
pub(crate) struct M8([u64; W]);

macro_rules! lanewise {
    ($t:ident, $trait:ident, $f:ident, $op:tt) => {
        impl $trait for $t {
            type Output = $t;
            #[inline(always)]
            fn $f(self, o: $t) -> $t {
                let mut r = self.0;
                for j in 0..W {
                    r[j] = self.0[j] $op o.0[j];
                }
                $t(r)
            }
        }
    };
}
lanewise!(F8, Add, add, +);
lanewise!(F8, Sub, sub, -);
lanewise!(F8, Mul, mul, *);
lanewise!(F8, Div, div, /);
lanewise!(M8, BitAnd, bitand, &);
lanewise!(M8, BitOr, bitor, |);

#[inline(always)]
fn map(a: F8, f: impl Fn(f64) -> f64) -> F8 {
    let mut r = a.0;
    for v in &mut r {
        *v = f(*v);
    }
    F8(r)
}

#[inline(always)]
fn compare(a: F8, b: F8, f: impl Fn(f64, f64) -> bool) -> M8 {
    let mut m = [0u64; W];
    for j in 0..W {
        m[j] = if f(a.0[j], b.0[j]) { u64::MAX } else { 0 };
    }
    M8(m)
}

#[inline(always)]
fn map_u(a: [u32; W], b: [u32; W], f: impl Fn(u32, u32) -> u32) -> [u32; W] {
    let mut r = [0u32; W];
    for j in 0..W {
        r[j] = f(a[j], b[j]);
    }
    r
}

// SAFETY: plain Rust, on any CPU.
unsafe impl Simd for Portable {
    type F = F8;
    type U = [u32; W];
    type M = M8;

    #[inline(always)]
    fn splat(self, v: f64) -> F8 {
        F8([v; W])
    }
    #[inline(always)]
    fn load(self, v: &[f64; W]) -> F8 {
        F8(*v)
    }
    #[inline(always)]
    fn store(self, v: F8, out: &mut [f64; W]) {
        *out = v.0;
    }
    #[inline(always)]
    fn splat_u(self, v: u32) -> [u32; W] {
        [v; W]
    }
    #[inline(always)]
    fn load_u(self, v: &[u32; W]) -> [u32; W] {
        *v
    }
    #[inline(always)]
    fn store_u(self, v: [u32; W], out: &mut [u32; W]) {
        *out = v;
    }
    #[inline(always)]
    fn min(self, a: F8, b: F8) -> F8 {
        let mut r = b.0;
        for j in 0..W {
            r[j] = if a.0[j] < b.0[j] { a.0[j] } else { b.0[j] };
        }
        F8(r)
    }
    #[inline(always)]
    fn max(self, a: F8, b: F8) -> F8 {
        let mut r = b.0;
        for j in 0..W {
            r[j] = if a.0[j] > b.0[j] { a.0[j] } else { b.0[j] };
        }
        F8(r)
    }
    #[inline(always)]
    fn abs(self, a: F8) -> F8 {
        map(a, |v| f64::from_bits(v.to_bits() & !(1 << 63)))
    }
    #[inline(always)]
    fn neg(self, a: F8) -> F8 {
        map(a, |v| f64::from_bits(v.to_bits() ^ (1 << 63)))
    }
    #[inline(always)]
    fn trunc(self, a: F8) -> F8 {
        map(a, f64::trunc)
    }
    #[inline(always)]
    fn cube_root(self, v: F8) -> F8 {
        map(v, crate::cell::pyramid::cube_root)
    }
    #[inline(always)]
    fn lt(self, a: F8, b: F8) -> M8 {
        compare(a, b, |x, y| x < y)
    }
    #[inline(always)]
    fn gt(self, a: F8, b: F8) -> M8 {
        compare(a, b, |x, y| x > y)
    }
    #[inline(always)]
    fn ge(self, a: F8, b: F8) -> M8 {
        compare(a, b, |x, y| x >= y)
    }
    #[inline(always)]
    fn ne(self, a: F8, b: F8) -> M8 {
        compare(a, b, |x, y| x != y)
    }
    #[inline(always)]
    fn select(self, m: M8, a: F8, b: F8) -> F8 {
        let mut r = b.0;
        for j in 0..W {
            r[j] = f64::from_bits((a.0[j].to_bits() & m.0[j]) | (b.0[j].to_bits() & !m.0[j]));
        }
        F8(r)
    }
    #[inline(always)]
    fn bits(self, m: M8) -> u8 {
        let mut b = 0u8;
        for j in 0..W {
            b |= ((m.0[j] >> 63) as u8) << j;
        }
        b
    }
    #[inline(always)]
    fn unit(self, w: [u32; W]) -> F8 {
        let mut r = [0.0; W];
        for j in 0..W {
            r[j] = crate::random::unit(w[j]);
        }
        F8(r)
    }
    #[inline(always)]
    fn to_u32(self, a: F8) -> [u32; W] {
        let mut r = [0u32; W];
        for j in 0..W {
            r[j] = a.0[j] as u32;
        }
        r
    }
    #[inline(always)]
    fn interpolate(self, table: &[f64], p: F8) -> F8 {
        let last = table.len() - 2;
        let mut r = [0.0; W];
        for j in 0..W {
            let i = (p.0[j] as usize).min(last);
            let f = p.0[j] - i as f64;
            // SAFETY: i <= len - 2.
            let (a, b) = unsafe { (*table.get_unchecked(i), *table.get_unchecked(i + 1)) };
            r[j] = a + f * (b - a);
        }
        F8(r)
    }
    #[inline(always)]
    fn mul_wide_u(self, a: [u32; W], b: [u32; W]) -> ([u32; W], [u32; W]) {
        let (mut hi, mut lo) = ([0u32; W], [0u32; W]);
        for j in 0..W {
            let p = a[j] as u64 * b[j] as u64;
            hi[j] = (p >> 32) as u32;
            lo[j] = p as u32;
        }
        (hi, lo)
    }
    #[inline(always)]
    fn add_u(self, a: [u32; W], b: [u32; W]) -> [u32; W] {
        map_u(a, b, u32::wrapping_add)
    }
    #[inline(always)]
    fn or_u(self, a: [u32; W], b: [u32; W]) -> [u32; W] {
        map_u(a, b, |x, y| x | y)
    }
    #[inline(always)]
    fn shl4_u(self, a: [u32; W]) -> [u32; W] {
        map_u(a, a, |x, _| x << 4)
    }
    #[inline(always)]
    fn shl16_u(self, a: [u32; W]) -> [u32; W] {
        map_u(a, a, |x, _| x << 16)
    }
    #[inline(always)]
    fn select_eq_u(self, a: [u32; W], b: u32, then: [u32; W], other: [u32; W]) -> [u32; W] {
        let mut r = other;
        for j in 0..W {
            r[j] = if a[j] == b { then[j] } else { other[j] };
        }
        r
    }
    #[inline(always)]
    fn maskz_u(self, m: M8, a: [u32; W]) -> [u32; W] {
        let mut r = a;
        for j in 0..W {
            r[j] = a[j] & m.0[j] as u32;
        }
        r
    }
    #[inline(always)]
    fn in_range_u(self, a: [u32; W], lo: u32, hi: u32) -> M8 {
        let mut m = [0u64; W];
        for j in 0..W {
            m[j] = if lo <= a[j] && a[j] < hi { u64::MAX } else { 0 };
        }
        M8(m)
    }
}
