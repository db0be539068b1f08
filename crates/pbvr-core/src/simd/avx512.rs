//! [`Simd`] in AVX-512 (F, DQ, VL): one 512-bit vector of f64, a 256-bit one of u32 and an
//! 8-bit mask register, one instruction per operation (see `simd::lanes` for each one's
//! rule). Its kernels run only inside wrappers compiled with
//! `#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")]`, where these operations
//! inline into single instructions.

use std::arch::x86_64::*;
use std::ops::{Add, BitAnd, BitOr, Div, Mul, Sub};

use super::lanes::{Simd, W};

/// The AVX-512 token.
#[derive(Clone, Copy)]
pub(crate) struct Avx512(());

impl Avx512 {
    /// # Safety
    /// The CPU has AVX-512 F, DQ and VL and AVX2 (`simd::supported` lists [`super::Level::Avx512`]).
    #[inline(always)]
    pub(crate) unsafe fn new() -> Self {
        Avx512(())
    }
}

#[derive(Clone, Copy)]
pub(crate) struct Z(__m512d);
#[derive(Clone, Copy)]
pub(crate) struct K(__mmask8);

macro_rules! binary {
    ($trait:ident, $f:ident, $op:ident) => {
        impl $trait for Z {
            type Output = Z;
            #[inline(always)]
            fn $f(self, o: Z) -> Z {
                // SAFETY: a Z exists only where an Avx512 token does.
                Z(unsafe { $op(self.0, o.0) })
            }
        }
    };
}
binary!(Add, add, _mm512_add_pd);
binary!(Sub, sub, _mm512_sub_pd);
binary!(Mul, mul, _mm512_mul_pd);
binary!(Div, div, _mm512_div_pd);

impl BitAnd for K {
    type Output = K;
    #[inline(always)]
    fn bitand(self, o: K) -> K {
        K(self.0 & o.0)
    }
}

impl BitOr for K {
    type Output = K;
    #[inline(always)]
    fn bitor(self, o: K) -> K {
        K(self.0 | o.0)
    }
}

// SAFETY: a token exists only where the CPU has the features (Avx512::new). Each operation's
// body is one or a few intrinsics of those features.
unsafe impl Simd for Avx512 {
    type F = Z;
    type U = __m256i;
    type M = K;

    #[inline(always)]
    fn splat(self, v: f64) -> Z {
        Z(unsafe { _mm512_set1_pd(v) })
    }
    #[inline(always)]
    fn load(self, v: &[f64; W]) -> Z {
        Z(unsafe { _mm512_loadu_pd(v.as_ptr()) })
    }
    #[inline(always)]
    fn store(self, v: Z, out: &mut [f64; W]) {
        unsafe { _mm512_storeu_pd(out.as_mut_ptr(), v.0) }
    }
    #[inline(always)]
    fn splat_u(self, v: u32) -> __m256i {
        unsafe { _mm256_set1_epi32(v as i32) }
    }
    #[inline(always)]
    fn load_u(self, v: &[u32; W]) -> __m256i {
        unsafe { _mm256_loadu_si256(v.as_ptr() as *const __m256i) }
    }
    #[inline(always)]
    fn store_u(self, v: __m256i, out: &mut [u32; W]) {
        unsafe { _mm256_storeu_si256(out.as_mut_ptr() as *mut __m256i, v) }
    }
    #[inline(always)]
    fn min(self, a: Z, b: Z) -> Z {
        Z(unsafe { _mm512_min_pd(a.0, b.0) })
    }
    #[inline(always)]
    fn max(self, a: Z, b: Z) -> Z {
        Z(unsafe { _mm512_max_pd(a.0, b.0) })
    }
    #[inline(always)]
    fn abs(self, a: Z) -> Z {
        Z(unsafe { _mm512_castsi512_pd(_mm512_and_si512(_mm512_castpd_si512(a.0), _mm512_set1_epi64(i64::MAX))) })
    }
    #[inline(always)]
    fn neg(self, a: Z) -> Z {
        Z(unsafe { _mm512_xor_pd(a.0, _mm512_set1_pd(-0.0)) })
    }
    #[inline(always)]
    fn trunc(self, a: Z) -> Z {
        // Toward zero, exceptions suppressed.
        Z(unsafe { _mm512_roundscale_pd::<0x0B>(a.0) })
    }
    /// `getexp` and `getmant` split `v` into `2^e m` exactly; `q = floor((e + 1/2) / 3)` is
    /// `e`'s Euclidean quotient (the half keeps the product off the integers); the scalings
    /// by powers of two are exact.
    #[inline(always)]
    fn cube_root(self, v: Z) -> Z {
        unsafe {
            let (sub, mul, add, div) = (_mm512_sub_pd, _mm512_mul_pd, _mm512_add_pd, _mm512_div_pd);
            let pd = _mm512_set1_pd;
            let e = _mm512_getexp_pd(v.0);
            let m = _mm512_getmant_pd::<_MM_MANT_NORM_1_2, _MM_MANT_SIGN_SRC>(v.0);
            // Round down, exceptions suppressed.
            let q = _mm512_roundscale_pd::<0x09>(mul(add(e, pd(0.5)), pd(1.0 / 3.0)));
            let y = _mm512_scalef_pd(m, sub(e, mul(pd(3.0), q)));
            let [c0, c1, c2] = crate::cell::pyramid::CUBE_ROOT_GUESS;
            let mut x = add(pd(c0), mul(y, add(pd(c1), mul(y, pd(c2)))));
            for _ in 0..3 {
                let x3 = mul(mul(x, x), x);
                x = div(mul(x, add(x3, mul(pd(2.0), y))), add(mul(pd(2.0), x3), y));
            }
            Z(_mm512_scalef_pd(x, q))
        }
    }
    #[inline(always)]
    fn lt(self, a: Z, b: Z) -> K {
        K(unsafe { _mm512_cmp_pd_mask::<_CMP_LT_OQ>(a.0, b.0) })
    }
    #[inline(always)]
    fn gt(self, a: Z, b: Z) -> K {
        K(unsafe { _mm512_cmp_pd_mask::<_CMP_GT_OQ>(a.0, b.0) })
    }
    #[inline(always)]
    fn ge(self, a: Z, b: Z) -> K {
        K(unsafe { _mm512_cmp_pd_mask::<_CMP_GE_OQ>(a.0, b.0) })
    }
    #[inline(always)]
    fn ne(self, a: Z, b: Z) -> K {
        K(unsafe { _mm512_cmp_pd_mask::<_CMP_NEQ_UQ>(a.0, b.0) })
    }
    #[inline(always)]
    fn select(self, m: K, a: Z, b: Z) -> Z {
        Z(unsafe { _mm512_mask_blend_pd(m.0, b.0, a.0) })
    }
    #[inline(always)]
    fn bits(self, m: K) -> u8 {
        m.0
    }
    #[inline(always)]
    fn unit(self, w: __m256i) -> Z {
        Z(unsafe { _mm512_mul_pd(_mm512_add_pd(_mm512_cvtepu32_pd(w), _mm512_set1_pd(0.5)), _mm512_set1_pd(1.0 / 4_294_967_296.0)) })
    }
    #[inline(always)]
    fn to_u32(self, a: Z) -> __m256i {
        unsafe { _mm512_cvttpd_epu32(a.0) }
    }
    #[inline(always)]
    fn interpolate(self, table: &[f64], p: Z) -> Z {
        unsafe {
            // NaN converts to 0, as `as usize` does.
            let ordered = _mm512_cmp_pd_mask::<_CMP_ORD_Q>(p.0, p.0);
            let i = _mm512_min_epu64(_mm512_maskz_mov_epi64(ordered, _mm512_cvttpd_epu64(p.0)), _mm512_set1_epi64(table.len() as i64 - 2));
            let f = _mm512_sub_pd(p.0, _mm512_cvtepu64_pd(i));
            let r0 = _mm512_i64gather_pd::<8>(i, table.as_ptr());
            let r1 = _mm512_i64gather_pd::<8>(i, table.as_ptr().add(1));
            Z(_mm512_add_pd(r0, _mm512_mul_pd(f, _mm512_sub_pd(r1, r0))))
        }
    }
    #[inline(always)]
    fn mul_wide_u(self, a: __m256i, b: __m256i) -> (__m256i, __m256i) {
        unsafe {
            let p = _mm512_mul_epu32(_mm512_cvtepu32_epi64(a), _mm512_cvtepu32_epi64(b));
            (_mm512_cvtepi64_epi32(_mm512_srli_epi64::<32>(p)), _mm512_cvtepi64_epi32(p))
        }
    }
    #[inline(always)]
    fn add_u(self, a: __m256i, b: __m256i) -> __m256i {
        unsafe { _mm256_add_epi32(a, b) }
    }
    #[inline(always)]
    fn or_u(self, a: __m256i, b: __m256i) -> __m256i {
        unsafe { _mm256_or_si256(a, b) }
    }
    #[inline(always)]
    fn shl4_u(self, a: __m256i) -> __m256i {
        unsafe { _mm256_slli_epi32::<4>(a) }
    }
    #[inline(always)]
    fn shl16_u(self, a: __m256i) -> __m256i {
        unsafe { _mm256_slli_epi32::<16>(a) }
    }
    #[inline(always)]
    fn select_eq_u(self, a: __m256i, b: u32, then: __m256i, other: __m256i) -> __m256i {
        unsafe { _mm256_mask_blend_epi32(_mm256_cmpeq_epi32_mask(a, _mm256_set1_epi32(b as i32)), other, then) }
    }
    #[inline(always)]
    fn maskz_u(self, m: K, a: __m256i) -> __m256i {
        unsafe { _mm256_maskz_mov_epi32(m.0, a) }
    }
    #[inline(always)]
    fn in_range_u(self, a: __m256i, lo: u32, hi: u32) -> K {
        unsafe { K(_mm256_cmpge_epu32_mask(a, _mm256_set1_epi32(lo as i32)) & _mm256_cmplt_epu32_mask(a, _mm256_set1_epi32(hi as i32))) }
    }
}
