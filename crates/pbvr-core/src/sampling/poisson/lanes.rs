//! The candidates of every cell type, eight at a time in SIMD lanes: the acceptance test
//! ([`super::candidate`]'s numbers, in the same IEEE operations and order: the same particles) in
//! 512-bit f64 vectors, then the accepted ones placed and pushed in order. A candidate is
//! short enough that its scalar evaluation (unit numbers, the local point, the shape
//! functions, the interpolated scalar, the density table and, for a non-affine cell, its
//! Jacobian) was most of a pass at the usual 1-20 particles a cell. Only on CPUs with
//! AVX-512 (the scalar path elsewhere, and the reference the tests compare with).

use super::{Groups, Normal, MEMBER_GROUP};
use crate::cell::{self, tetra::Tetra, CellType, Shape};
use crate::particles::encode_normal;
use crate::random::Lanes;
use crate::sampling::{CellRef, CellSample, MemberRange, Nodes, Sink};

/// Lanes per step.
const W: usize = 8;

#[cfg(test)]
thread_local! {
    /// Tests turn the lanes off on their thread to compare with the scalar path.
    pub(super) static SCALAR_ONLY: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Whether the SIMD lanes serve cells of shape `S` with this density on this CPU.
pub(super) fn available<S: Shape>(density: &crate::DensityFunction) -> bool {
    #[cfg(test)]
    if SCALAR_ONLY.with(|f| f.get()) {
        return false;
    }
    if !matches!(S::TYPE, CellType::Tetra | CellType::Hexahedron | CellType::Wedge | CellType::Pyramid | CellType::QuadraticTetra | CellType::QuadraticHexahedron) {
        return false;
    }
    #[cfg(target_arch = "x86_64")]
    {
        crate::simd::level() == crate::simd::Level::Avx512 && density.table_parts().0.len() >= 2
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = density;
        false
    }
}

/// Up to [`W`] candidates: the words of their blocks and their groups, with the
/// ensemble's group count and last group size (a group's size and first member follow).
/// Filled by whole 8-lane copies where the sources reach that far: the kernels load them
/// as vectors, and a vector load of eight separate scalar stores waits for them to retire.
#[derive(Default)]
pub(super) struct Step {
    pub(super) words: [[u32; W]; 4],
    pub(super) groups: [u32; W],
    pub(super) count: u32,
    pub(super) last_k: u32,
}

impl Step {
    /// The size and first member of lane `j`'s group.
    #[cfg(test)]
    fn group(&self, j: usize) -> (u32, u32) {
        let g = self.groups[j];
        (if g + 1 == self.count { self.last_k } else { MEMBER_GROUP }, g * MEMBER_GROUP)
    }
}

/// `dst` = `src[at..at + W]`, or (near the end of `src`) its first `n` entries and then
/// copies of the first.
#[inline(always)]
fn copy_lanes(dst: &mut [u32; W], src: &[u32], at: usize, n: usize) {
    match src.get(at..at + W) {
        Some(window) => dst.copy_from_slice(window),
        None => {
            for (j, d) in dst.iter_mut().enumerate() {
                *d = src[at + if j < n { j } else { 0 }];
            }
        }
    }
}

/// What the acceptance test leaves of a step: which lanes are kept (their member
/// wanted and the test passed), and per lane the member, the local point, the scalar,
/// for non-affine cells the Jacobian rows and the local gradient, and, where a lane was
/// kept, its world position and normal code ([`place_mapped`] pushes them).
#[derive(Default)]
pub(super) struct Kept {
    pub(super) mask: u8,
    pub(super) member: [u32; W],
    pub(super) xi: [[f64; W]; 3],
    pub(super) s: [f64; W],
    pub(super) j: [[f64; W]; 9],
    pub(super) g: [[f64; W]; 3],
    pub(super) p: [[f64; W]; 3],
    pub(super) normal: [u32; W],
}

/// The candidates `range` of one cell, through the lanes.
#[allow(clippy::too_many_arguments)]
pub(super) fn emit<S: Shape>(
    c: &CellRef,
    nodes: &mut Nodes,
    sink: &mut Sink,
    rho_hat: f64,
    lanes: &Lanes,
    groups_of: &[u32],
    range: std::ops::Range<usize>,
    groups: Groups,
) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: available() found the CPU features (callers check it first).
    unsafe {
        emit_avx512::<S>(c, nodes, sink, rho_hat, lanes, groups_of, range, groups)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (c, nodes, sink, rho_hat, lanes, groups_of, range, groups);
        unreachable!("available() is false without x86-64")
    }
}

/// [`emit`] compiled for the lanes' features, so that the kernels and the placement
/// (its rounding of normal codes included, a libm call on baseline x86-64) inline into it.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")] // as simd::level checks
#[allow(clippy::too_many_arguments)]
unsafe fn emit_avx512<S: Shape>(
    c: &CellRef,
    nodes: &mut Nodes,
    sink: &mut Sink,
    rho_hat: f64,
    lanes: &Lanes,
    groups_of: &[u32],
    range: std::ops::Range<usize>,
    groups: Groups,
) {
    // The caller has found a wanted candidate: the nodes are needed.
    let cs = nodes.sample(c);
    let mut normal = Normal::of::<S>(c.cell_field);
    let mut step = Step { count: groups.count, last_k: groups.last_k, ..Step::default() };
    let mut kept = Kept::default();
    let mut at = range.start;
    while at < range.end {
        // A short last step reads on (or repeats its first lane): those lanes are masked off.
        let n = (range.end - at).min(W);
        for w in 0..4 {
            copy_lanes(&mut step.words[w], &lanes.c[w], at, n);
        }
        copy_lanes(&mut step.groups, groups_of, at, n);
        if S::TYPE == CellType::Tetra {
            accept_tetra_avx512(&cs, rho_hat, c.opts.members, &step, &mut kept)
        } else {
            accept_mapped_avx512::<S>(&cs, rho_hat, c.opts.members, &step, &mut kept)
        }
        let mut mask = kept.mask & ((1u16 << n) - 1) as u8;
        while mask != 0 {
            let j = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            if S::TYPE == CellType::Tetra {
                place_tetra(&cs, sink, &kept, j, &mut normal);
            } else {
                place_mapped::<S>(&cs, sink, &kept, j);
            }
        }
        at += n;
    }
}

/// The kept candidate of lane `j` of a tetrahedron: the clip test and the push of its
/// position, which the kernel computed in lanes (as in [`super::candidate`]: the cell's
/// normal encoded once).
#[inline(always)]
fn place_tetra(cs: &CellSample, sink: &mut Sink, kept: &Kept, j: usize, normal: &mut Normal) {
    let code = match *normal {
        Normal::Constant(code) => code,
        _ => {
            let code = encode_normal(cell::world_gradient::<Tetra>(cs.x, cs.s, Tetra::centroid()));
            *normal = Normal::Constant(code);
            code
        }
    };
    let p = [kept.p[0][j], kept.p[1][j], kept.p[2][j]];
    if !sink.clipped(cs, p) {
        sink.push(kept.member[j] as usize, p, kept.s[j], code, colour::<Tetra>(cs, kept, j));
    }
}

/// The colour value of kept lane `j` (0 without a colour field; its shape functions are
/// evaluated only with one).
#[inline(always)]
fn colour<S: Shape>(cs: &CellSample, kept: &Kept, j: usize) -> f64 {
    match cs.colour {
        None => 0.0,
        Some(_) => cs.colour::<S>(&cell::shape_weights::<S>([kept.xi[0][j], kept.xi[1][j], kept.xi[2][j]])),
    }
}

/// The kept candidate of lane `j` of a non-affine cell: the clip test and the push of its
/// position and normal code, which the kernel computed in lanes (as in
/// [`super::candidate`]: `combine_points`, and `encode_normal(solve_rows(J, g))` or none
/// for a cell field).
#[inline(always)]
fn place_mapped<S: Shape>(cs: &CellSample, sink: &mut Sink, kept: &Kept, j: usize) {
    let p = [kept.p[0][j], kept.p[1][j], kept.p[2][j]];
    if sink.clipped(cs, p) {
        return;
    }
    sink.push(kept.member[j] as usize, p, kept.s[j], kept.normal[j], colour::<S>(cs, kept, j));
}

/// The scalar acceptance test of one lane (the definition the SIMD lanes reproduce; the
/// tests compare them): member, local point, scalar, and for hexahedra the Jacobian and
/// local gradient.
#[cfg(test)]
#[allow(clippy::type_complexity)]
pub(super) fn accept_lane<S: Shape>(cs: &CellSample, rho_hat: f64, wanted: MemberRange, step: &Step, j: usize) -> Option<(u32, [f64; 3], f64, Option<(crate::geometry::Mat3, [f64; 3])>)> {
    let (k, first) = step.group(j);
    let ak = step.words[0][j] as u64 * k as u64;
    let m = first + (ak >> 32) as u32;
    let u = crate::random::unit(ak as u32);
    let unit = crate::random::unit;
    let xi = S::sample_majorant([unit(step.words[1][j]), unit(step.words[2][j]), unit(step.words[3][j])]);
    let w = cell::shape_weights::<S>(xi);
    let s = if cs.cell_field { cs.s[0] } else { cell::combine_scalars::<S>(&w, cs.s) };
    let rho = cs.density.rho(s);
    let bound = u * rho_hat;
    if !(wanted.contains(m) && bound < rho) {
        return None;
    }
    if S::TYPE == CellType::Tetra {
        return Some((m, xi, s, None));
    }
    let (jm, g) = cell::jacobian_and_local_gradient::<S>(cs.x, cs.s, xi);
    (bound * cs.j_max * S::majorant_weight(xi) < rho * crate::geometry::det3(&jm).abs()).then_some((m, xi, s, Some((jm, g))))
}

/// [`avx512::cube_root`] for the tests.
#[cfg(all(test, target_arch = "x86_64"))]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")]
pub(super) unsafe fn avx512_cube_root(v: std::arch::x86_64::__m512d) -> std::arch::x86_64::__m512d {
    avx512::cube_root(v)
}

/// [`avx512::normal_code`] of eight Jacobians and local gradients, for the tests.
#[cfg(all(test, target_arch = "x86_64"))]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")]
pub(super) unsafe fn avx512_normal_codes(jm: &[crate::geometry::Mat3; 8], g: &[[f64; 3]; 8]) -> [u32; 8] {
    use std::arch::x86_64::*;
    let lane = |f: &dyn Fn(usize) -> f64| _mm512_loadu_pd([0, 1, 2, 3, 4, 5, 6, 7].map(f).as_ptr());
    let r = [0, 1, 2].map(|a| [0, 1, 2].map(|k| lane(&|l| jm[l][a][k])));
    let b = [0, 1, 2].map(|k| lane(&|l| g[l][k]));
    let det = lane(&|l| crate::geometry::det3(&jm[l]));
    let c0 = [0, 1, 2].map(|k| lane(&|l| crate::geometry::cross(jm[l][1], jm[l][2])[k]));
    let mut out = [0u32; 8];
    _mm256_storeu_si256(out.as_mut_ptr() as *mut __m256i, avx512::normal_code(r, c0, det, b));
    out
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    #[inline(always)]
    pub(super) unsafe fn pd(v: f64) -> __m512d {
        _mm512_set1_pd(v)
    }

    #[inline(always)]
    pub(super) unsafe fn load(v: &[u32; 8]) -> __m256i {
        _mm256_loadu_si256(v.as_ptr() as *const __m256i)
    }

    /// `random::unit` in lanes: `(w + 1/2) 2^-32`.
    #[inline(always)]
    pub(super) unsafe fn unit(v: __m256i) -> __m512d {
        _mm512_mul_pd(_mm512_add_pd(_mm512_cvtepu32_pd(v), pd(0.5)), pd(1.0 / 4_294_967_296.0))
    }

    /// `cell::pyramid::cube_root` in lanes, its operations in its order. `getexp` and
    /// `getmant` split `v` into `2^e m` exactly; `q = floor((e + 1/2) / 3)` is `e`'s
    /// Euclidean quotient (the half keeps the product off the integers); the scalings by
    /// powers of two are exact.
    #[inline(always)]
    pub(super) unsafe fn cube_root(v: __m512d) -> __m512d {
        let (sub, mul, add, div) = (_mm512_sub_pd, _mm512_mul_pd, _mm512_add_pd, _mm512_div_pd);
        let e = _mm512_getexp_pd(v);
        let m = _mm512_getmant_pd::<_MM_MANT_NORM_1_2, _MM_MANT_SIGN_SRC>(v);
        // Round down, exceptions suppressed.
        let q = _mm512_roundscale_pd::<0x09>(mul(add(e, pd(0.5)), pd(1.0 / 3.0)));
        let y = _mm512_scalef_pd(m, sub(e, mul(pd(3.0), q)));
        let [c0, c1, c2] = crate::cell::pyramid::CUBE_ROOT_GUESS;
        let mut x = add(pd(c0), mul(y, add(pd(c1), mul(y, pd(c2)))));
        for _ in 0..3 {
            let x3 = mul(mul(x, x), x);
            x = div(mul(x, add(x3, mul(pd(2.0), y))), add(mul(pd(2.0), x3), y));
        }
        _mm512_scalef_pd(x, q)
    }

    /// The lanes' world positions from their shape function values `w` (one per node of
    /// `x`): `combine_points`, from 0, node by node.
    #[inline(always)]
    pub(super) unsafe fn positions(w: &[__m512d], x: &[[f64; 3]], out: &mut super::Kept) {
        for k in 0..3 {
            let mut p = pd(0.0);
            for (wi, xi) in w.iter().zip(x) {
                p = _mm512_add_pd(p, _mm512_mul_pd(*wi, pd(xi[k])));
            }
            _mm512_storeu_pd(out.p[k].as_mut_ptr(), p);
        }
    }

    /// `encode_normal(solve_rows(J, g))` in lanes, their operations in their order: the
    /// rows of J, `cross(J1, J2)` and `det3(J)` as the kernel has them. (No closures or
    /// array maps here: they would not inherit the caller's target features, and their
    /// intrinsics would become calls.)
    #[inline(always)]
    pub(super) unsafe fn normal_code(r: [[__m512d; 3]; 3], c0: [__m512d; 3], det: __m512d, b: [__m512d; 3]) -> __m256i {
        let (sub, mul, add, div) = (_mm512_sub_pd, _mm512_mul_pd, _mm512_add_pd, _mm512_div_pd);
        // solve_rows: zeros unless det is finite and non-zero.
        let solvable = _mm512_cmp_pd_mask::<_CMP_NEQ_UQ>(det, pd(0.0)) & _mm512_cmp_pd_mask::<_CMP_LT_OQ>(abs(det), pd(f64::INFINITY));
        let inv = div(pd(1.0), det);
        let (c1, c2) = (cross(r[2], r[0]), cross(r[0], r[1]));
        let mut g = [pd(0.0); 3];
        for k in 0..3 {
            g[k] = _mm512_maskz_mov_pd(solvable, mul(add(add(mul(b[0], c0[k]), mul(b[1], c1[k])), mul(b[2], c2[k])), inv));
        }
        // encode_normal.
        let l1 = add(add(abs(g[0]), abs(g[1])), abs(g[2]));
        let valid = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(l1, pd(0.0)) & _mm512_cmp_pd_mask::<_CMP_LT_OQ>(l1, pd(f64::INFINITY));
        let (x, y) = (div(g[0], l1), div(g[1], l1));
        let lower = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(g[2], pd(0.0));
        let fx = mul(sub(pd(1.0), abs(y)), sign(x));
        let fy = mul(sub(pd(1.0), abs(x)), sign(y));
        let (x, y) = (_mm512_mask_blend_pd(lower, x, fx), _mm512_mask_blend_pd(lower, y, fy));
        let code = _mm256_or_si256(unorm16(x), _mm256_slli_epi32::<16>(unorm16(y)));
        // Code 0 is NO_NORMAL: (0, 0) encodes -z, as (1, 1) does.
        let zero = _mm256_cmpeq_epi32_mask(code, _mm256_setzero_si256());
        let code = _mm256_mask_mov_epi32(code, zero, _mm256_set1_epi32(-1));
        _mm256_maskz_mov_epi32(valid, code)
    }

    #[inline(always)]
    pub(super) unsafe fn abs(v: __m512d) -> __m512d {
        _mm512_castsi512_pd(_mm512_and_si512(_mm512_castpd_si512(v), _mm512_set1_epi64(i64::MAX)))
    }

    #[inline(always)]
    pub(super) unsafe fn cross(a: [__m512d; 3], b: [__m512d; 3]) -> [__m512d; 3] {
        let (sub, mul) = (_mm512_sub_pd, _mm512_mul_pd);
        [sub(mul(a[1], b[2]), mul(a[2], b[1])), sub(mul(a[2], b[0]), mul(a[0], b[2])), sub(mul(a[0], b[1]), mul(a[1], b[0]))]
    }

    /// 1 where `v >= 0`, else -1.
    #[inline(always)]
    unsafe fn sign(v: __m512d) -> __m512d {
        _mm512_mask_blend_pd(_mm512_cmp_pd_mask::<_CMP_GE_OQ>(v, pd(0.0)), pd(-1.0), pd(1.0))
    }

    /// `((v 0.5 + 0.5) 65535).round().clamp(0, 65535) as u32` for `v` in [-1, 1]: the
    /// argument is in [0, 65535] and its fraction exact, so rounding half away from zero
    /// is the truncation plus one where the fraction is at least one half.
    #[inline(always)]
    unsafe fn unorm16(v: __m512d) -> __m256i {
        let a = _mm512_mul_pd(_mm512_add_pd(_mm512_mul_pd(v, pd(0.5)), pd(0.5)), pd(65535.0));
        let t = _mm512_roundscale_pd::<0x0B>(a); // truncate, exceptions suppressed
        let up = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(_mm512_sub_pd(a, t), pd(0.5));
        let r = _mm512_mask_add_pd(t, up, t, pd(1.0));
        _mm512_cvttpd_epu32(_mm512_min_pd(_mm512_max_pd(r, pd(0.0)), pd(65535.0)))
    }

    /// Member `first + floor(a k / 2^32)` and acceptance number `unit(a k mod 2^32)`.
    #[inline(always)]
    pub(super) unsafe fn member_and_u(step: &super::Step) -> (__m256i, __m512d) {
        // A group's first member g 16 and size (16, or last_k for the last group).
        const _: () = assert!(super::MEMBER_GROUP == 16);
        let g = load(&step.groups);
        let last = _mm256_cmpeq_epi32_mask(g, _mm256_set1_epi32(step.count as i32 - 1));
        let k = _mm256_mask_blend_epi32(last, _mm256_set1_epi32(16), _mm256_set1_epi32(step.last_k as i32));
        let first = _mm256_slli_epi32::<4>(g);
        let ak = _mm512_mul_epu32(_mm512_cvtepu32_epi64(load(&step.words[0])), _mm512_cvtepu32_epi64(k));
        let m = _mm256_add_epi32(first, _mm512_cvtepi64_epi32(_mm512_srli_epi64::<32>(ak)));
        (m, unit(_mm512_cvtepi64_epi32(ak)))
    }

    /// `rho(s)` (DensityFunction::rho): the table position clamped to [0, N - 1] (NaN
    /// stays NaN), its entry (NaN converts to 0, as `as usize` does) capped at N - 2,
    /// linear, positive part.
    #[inline(always)]
    pub(super) unsafe fn rho(density: &crate::DensityFunction, s: __m512d) -> __m512d {
        let (table, smin, per_unit) = density.table_parts();
        let last = (table.len() - 1) as f64;
        let mut p = _mm512_mul_pd(_mm512_sub_pd(s, pd(smin)), pd(per_unit));
        p = _mm512_mask_mov_pd(p, _mm512_cmp_pd_mask::<_CMP_LT_OQ>(p, pd(0.0)), pd(0.0));
        p = _mm512_mask_mov_pd(p, _mm512_cmp_pd_mask::<_CMP_GT_OQ>(p, pd(last)), pd(last));
        let ordered = _mm512_cmp_pd_mask::<_CMP_ORD_Q>(p, p);
        let i = _mm512_min_epu64(_mm512_maskz_mov_epi64(ordered, _mm512_cvttpd_epu64(p)), _mm512_set1_epi64(table.len() as i64 - 2));
        let f = _mm512_sub_pd(p, _mm512_cvtepu64_pd(i));
        let r0 = _mm512_i64gather_pd::<8>(i, table.as_ptr());
        let r1 = _mm512_i64gather_pd::<8>(i, table.as_ptr().add(1));
        _mm512_max_pd(_mm512_add_pd(r0, _mm512_mul_pd(f, _mm512_sub_pd(r1, r0))), pd(0.0))
    }

    /// `Tetra::sample_reference` in lanes: the three numbers sorted by min/max networks
    /// (its swaps: no NaN comes from `unit`), then their differences.
    #[inline(always)]
    pub(super) unsafe fn sorted_barycentric(x0: __m512d, x1: __m512d, x2: __m512d) -> [__m512d; 3] {
        let (a1, b1) = (_mm512_min_pd(x0, x1), _mm512_max_pd(x0, x1));
        let (b2, c2) = (_mm512_min_pd(b1, x2), _mm512_max_pd(b1, x2));
        let (a3, b3) = (_mm512_min_pd(a1, b2), _mm512_max_pd(a1, b2));
        [a3, _mm512_sub_pd(b3, a3), _mm512_sub_pd(c2, b3)]
    }

    /// Lanes whose member is in `wanted`.
    #[inline(always)]
    pub(super) unsafe fn wanted_mask(m: __m256i, wanted: crate::sampling::MemberRange) -> __mmask8 {
        _mm256_cmpge_epu32_mask(m, _mm256_set1_epi32(wanted.start as i32)) & _mm256_cmplt_epu32_mask(m, _mm256_set1_epi32(wanted.end as i32))
    }

    /// `sum_i w_i v_i` in node order, from the first product (as `Iterator::sum`, whose
    /// -0.0 start changes no value).
    #[inline(always)]
    pub(super) unsafe fn combine(w: &[__m512d], v: &[f64]) -> __m512d {
        let mut acc = _mm512_mul_pd(w[0], pd(v[0]));
        for (wi, vi) in w.iter().zip(v).skip(1) {
            acc = _mm512_add_pd(acc, _mm512_mul_pd(*wi, pd(*vi)));
        }
        acc
    }
}

/// The acceptance test of a tetrahedron's step in eight f64 lanes: `xi` the sorted
/// barycentric point of the three unit numbers (min/max networks: the swaps of
/// `Tetra::sample_reference`), `s` interpolated, kept where `u rho_hat < rho(s)` and the
/// member is wanted.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")] // as simd::level checks
pub(super) unsafe fn accept_tetra_avx512(cs: &CellSample, rho_hat: f64, wanted: MemberRange, step: &Step, out: &mut Kept) {
    use avx512::*;
    use std::arch::x86_64::*;
    let (m, u) = member_and_u(step);
    let xi = sorted_barycentric(unit(load(&step.words[1])), unit(load(&step.words[2])), unit(load(&step.words[3])));
    // Tetra::weights.
    let w = [_mm512_sub_pd(_mm512_sub_pd(_mm512_sub_pd(pd(1.0), xi[0]), xi[1]), xi[2]), xi[0], xi[1], xi[2]];
    let s = if cs.cell_field { pd(cs.s[0]) } else { combine(&w, cs.s) };
    let accept = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(_mm512_mul_pd(u, pd(rho_hat)), rho(cs.density, s));
    out.mask = accept & wanted_mask(m, wanted);
    if out.mask != 0 {
        positions(&w, cs.x, out);
    }
    _mm256_storeu_si256(out.member.as_mut_ptr() as *mut __m256i, m);
    for (k, x) in xi.iter().enumerate() {
        _mm512_storeu_pd(out.xi[k].as_mut_ptr(), *x);
    }
    _mm512_storeu_pd(out.s.as_mut_ptr(), s);
}

/// The acceptance test of a step of a non-affine cell (hexahedra, quadratic tetrahedra)
/// in eight f64 lanes: `xi` from the three unit numbers (`S::sample_reference`: as they
/// are, or sorted as for a tetrahedron), the shape functions, `s` interpolated, the first
/// test `u rho_hat < rho(s)`, then the Jacobian rows `J[a][k] = sum_i dN_i/dxi_a x_i[k]`
/// and the local gradient (sums from 0.0, as `jacobian_and_local_gradient`), and the
/// second test `u rho_hat J_max < rho |det J|`. Each shape's functions are written as in
/// its scalar module, operation for operation.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")] // as simd::level checks
pub(super) unsafe fn accept_mapped_avx512<S: Shape>(cs: &CellSample, rho_hat: f64, wanted: MemberRange, step: &Step, out: &mut Kept) {
    use avx512::*;
    use std::arch::x86_64::*;
    let (sub, mul, add) = (_mm512_sub_pd, _mm512_mul_pd, _mm512_add_pd);
    let (m, u) = member_and_u(step);
    let (x0, x1, x2) = (unit(load(&step.words[1])), unit(load(&step.words[2])), unit(load(&step.words[3])));
    let neg = |v: __m512d| _mm512_xor_pd(v, pd(-0.0));
    let xi = match S::TYPE {
        CellType::QuadraticTetra => sorted_barycentric(x0, x1, x2),
        CellType::Wedge => {
            // The unit square folded along r + s = 1.
            let fold = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(add(x0, x1), pd(1.0));
            [_mm512_mask_blend_pd(fold, x0, sub(pd(1.0), x0)), _mm512_mask_blend_pd(fold, x1, sub(pd(1.0), x1)), x2]
        }
        // t = 1 - v^(1/3) (Pyramid::sample_majorant).
        CellType::Pyramid => [x0, x1, sub(pd(1.0), cube_root(x2))],
        _ => [x0, x1, x2],
    };
    let nodes = S::NODES;
    let mut w = [pd(0.0); 20];
    let mut d = [[pd(0.0); 3]; 20];
    match S::TYPE {
        CellType::Wedge => {
            const DL: [[f64; 2]; 3] = [[-1.0, -1.0], [0.0, 1.0], [1.0, 0.0]];
            let l = [sub(sub(pd(1.0), xi[0]), xi[1]), xi[1], xi[0]];
            let (b, t) = (sub(pd(1.0), xi[2]), xi[2]);
            for i in 0..3 {
                w[i] = mul(l[i], b);
                w[i + 3] = mul(l[i], t);
                d[i] = [mul(pd(DL[i][0]), b), mul(pd(DL[i][1]), b), neg(l[i])];
                d[i + 3] = [mul(pd(DL[i][0]), t), mul(pd(DL[i][1]), t), l[i]];
            }
        }
        CellType::Pyramid => {
            let [r, s, t] = xi;
            let (rm, sm, tm) = (sub(pd(1.0), r), sub(pd(1.0), s), sub(pd(1.0), t));
            w[..5].copy_from_slice(&[mul(mul(rm, sm), tm), mul(mul(r, sm), tm), mul(mul(r, s), tm), mul(mul(rm, s), tm), t]);
            d[0] = [mul(neg(sm), tm), mul(neg(rm), tm), mul(neg(rm), sm)];
            d[1] = [mul(sm, tm), mul(neg(r), tm), mul(neg(r), sm)];
            d[2] = [mul(s, tm), mul(r, tm), mul(neg(r), s)];
            d[3] = [mul(neg(s), tm), mul(rm, tm), mul(neg(rm), s)];
            d[4] = [pd(0.0), pd(0.0), pd(1.0)];
        }
        CellType::QuadraticHexahedron => {
            use crate::cell::quadratic_hexahedron::U;
            let u = [0, 1, 2].map(|a| sub(mul(pd(2.0), xi[a]), pd(1.0)));
            for (i, c) in U.iter().enumerate() {
                if i < 8 {
                    let f = [0, 1, 2].map(|a| add(pd(1.0), mul(u[a], pd(c[a]))));
                    let g = sub(add(add(mul(u[0], pd(c[0])), mul(u[1], pd(c[1]))), mul(u[2], pd(c[2]))), pd(2.0));
                    w[i] = mul(mul(mul(mul(pd(0.125), f[0]), f[1]), f[2]), g);
                    d[i] = [
                        mul(mul(mul(mul(pd(0.25), pd(c[0])), f[1]), f[2]), add(g, f[0])),
                        mul(mul(mul(mul(pd(0.25), pd(c[1])), f[0]), f[2]), add(g, f[1])),
                        mul(mul(mul(mul(pd(0.25), pd(c[2])), f[0]), f[1]), add(g, f[2])),
                    ];
                } else {
                    let mut v = pd(0.25);
                    let (mut f, mut df) = ([pd(0.0); 3], [pd(0.0); 3]);
                    for a in 0..3 {
                        if c[a] == 0.0 {
                            f[a] = sub(pd(1.0), mul(u[a], u[a]));
                            df[a] = mul(pd(-2.0), u[a]);
                        } else {
                            f[a] = add(pd(1.0), mul(u[a], pd(c[a])));
                            df[a] = pd(c[a]);
                        }
                        v = mul(v, f[a]);
                    }
                    w[i] = v;
                    d[i] = [mul(mul(mul(pd(0.5), df[0]), f[1]), f[2]), mul(mul(mul(pd(0.5), f[0]), df[1]), f[2]), mul(mul(mul(pd(0.5), f[0]), f[1]), df[2])];
                }
            }
        }
        CellType::Hexahedron => {
            use crate::cell::hexahedron::NODES;
            // f(u; 0) = 1 - u, f(u; 1) = u per axis; df = -1 or 1.
            let f = |a: usize, node: f64| if node == 0.0 { sub(pd(1.0), xi[a]) } else { xi[a] };
            let df = |node: f64| pd(if node == 0.0 { -1.0 } else { 1.0 });
            for (i, c) in NODES.iter().enumerate() {
                let (fr, fs, ft) = (f(0, c[0]), f(1, c[1]), f(2, c[2]));
                w[i] = mul(mul(fr, fs), ft);
                d[i] = [mul(mul(df(c[0]), fs), ft), mul(mul(fr, df(c[1])), ft), mul(mul(fr, fs), df(c[2]))];
            }
        }
        CellType::QuadraticTetra => {
            use crate::cell::quadratic_tetra::EDGES;
            const DL: [[f64; 3]; 4] = [[-1.0, -1.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
            let l = [sub(sub(sub(pd(1.0), xi[0]), xi[1]), xi[2]), xi[0], xi[1], xi[2]];
            for i in 0..4 {
                w[i] = mul(l[i], sub(mul(pd(2.0), l[i]), pd(1.0)));
                let f = sub(mul(pd(4.0), l[i]), pd(1.0));
                d[i] = [mul(f, pd(DL[i][0])), mul(f, pd(DL[i][1])), mul(f, pd(DL[i][2]))];
            }
            for (e, &(a, b)) in EDGES.iter().enumerate() {
                w[4 + e] = mul(mul(pd(4.0), l[a]), l[b]);
                let (la, lb) = (mul(pd(4.0), l[a]), mul(pd(4.0), l[b]));
                d[4 + e] = [0, 1, 2].map(|k| add(mul(la, pd(DL[b][k])), mul(lb, pd(DL[a][k]))));
            }
        }
        // available() admits no other shape.
        _ => unreachable!("no SIMD lanes for {:?}", S::TYPE),
    }
    let s = if cs.cell_field { pd(cs.s[0]) } else { combine(&w[..nodes], cs.s) };
    let rho = rho(cs.density, s);
    let bound = mul(u, pd(rho_hat));
    let first = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(bound, rho) & wanted_mask(m, wanted);
    let mut j = [[pd(0.0); 3]; 3];
    let mut g = [pd(0.0); 3];
    if first != 0 {
        for i in 0..nodes {
            for a in 0..3 {
                for k in 0..3 {
                    j[a][k] = add(j[a][k], mul(d[i][a], pd(cs.x[i][k])));
                }
                g[a] = add(g[a], mul(d[i][a], pd(cs.s[i])));
            }
        }
    }
    // det3 = dot(J0, cross(J1, J2)).
    let (r0, r1, r2) = (j[0], j[1], j[2]);
    let cx = cross(r1, r2);
    let det = add(add(mul(r0[0], cx[0]), mul(r0[1], cx[1])), mul(r0[2], cx[2]));
    let abs_det = abs(det);
    // The Jacobian bound J_max w(xi) (Shape::majorant_weight: (1 - t)^2 for the pyramid).
    let limit = match S::TYPE {
        CellType::Pyramid => {
            let tm = sub(pd(1.0), xi[2]);
            mul(mul(bound, pd(cs.j_max)), mul(tm, tm))
        }
        _ => mul(bound, pd(cs.j_max)),
    };
    let second = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(limit, mul(rho, abs_det));
    out.mask = first & second;
    if out.mask != 0 {
        positions(&w[..nodes], cs.x, out);
        let code = if cs.cell_field { _mm256_setzero_si256() } else { normal_code([r0, r1, r2], cx, det, g) };
        _mm256_storeu_si256(out.normal.as_mut_ptr() as *mut __m256i, code);
    }
    _mm256_storeu_si256(out.member.as_mut_ptr() as *mut __m256i, m);
    for k in 0..3 {
        _mm512_storeu_pd(out.xi[k].as_mut_ptr(), xi[k]);
        _mm512_storeu_pd(out.g[k].as_mut_ptr(), g[k]);
        for a in 0..3 {
            _mm512_storeu_pd(out.j[3 * a + k].as_mut_ptr(), j[a][k]);
        }
    }
    _mm512_storeu_pd(out.s.as_mut_ptr(), s);
}
