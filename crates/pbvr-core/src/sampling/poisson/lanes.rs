//! The candidates of every cell type, eight at a time in SIMD lanes: the acceptance test
//! ([`super::candidate`]'s numbers, in the same IEEE operations and order: the same
//! particles) in lanes of eight f64 ([`crate::simd::Simd`]: AVX-512, AVX2 or portable, one
//! source), then the accepted ones placed and pushed in order. A candidate is short enough
//! that its scalar evaluation (unit numbers, the local point, the shape functions, the
//! interpolated scalar, the density table and, for a non-affine cell, its Jacobian) was most
//! of a pass at the usual 1-20 particles a cell. [`super::candidate`] stays the definition
//! the tests compare every path with.

// The Jacobian's rows, nodes and components are indexed as the scalar definitions index them.
#![allow(clippy::needless_range_loop)]

use super::{Groups, Normal, MEMBER_GROUP};
use crate::cell::{self, tetra::Tetra, CellType, Shape};
use crate::particles::encode_normal;
use crate::random::Lanes;
use crate::sampling::{CellRef, CellSample, MemberRange, Nodes, Sink};
use crate::simd::lanes::{Portable, W};
#[cfg(any(test, target_arch = "x86_64"))]
use crate::simd::Level;
use crate::simd::Simd;

#[cfg(test)]
thread_local! {
    /// Tests turn the lanes off on their thread to compare with the scalar path.
    pub(super) static SCALAR_ONLY: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Whether the SIMD lanes serve cells of shape `S` with this density (on every path: the
/// six shapes with lane kernels, and a density table of at least two entries).
pub(super) fn available<S: Shape>(density: &crate::DensityFunction) -> bool {
    #[cfg(test)]
    if SCALAR_ONLY.with(|f| f.get()) {
        return false;
    }
    matches!(S::TYPE, CellType::Tetra | CellType::Hexahedron | CellType::Wedge | CellType::Pyramid | CellType::QuadraticTetra | CellType::QuadraticHexahedron)
        && density.table_parts().0.len() >= 2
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

/// The candidates `range` of one cell, through the lanes of the process's SIMD path.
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
    match crate::simd::level() {
        // SAFETY: level() takes a path only where the CPU has its features.
        #[cfg(target_arch = "x86_64")]
        Level::Avx512 => unsafe { emit_avx512::<S>(c, nodes, sink, rho_hat, lanes, groups_of, range, groups) },
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => unsafe { emit_avx2::<S>(c, nodes, sink, rho_hat, lanes, groups_of, range, groups) },
        _ => emit_in::<S, Portable>(Portable, c, nodes, sink, rho_hat, lanes, groups_of, range, groups),
    }
}

/// [`emit_in`] compiled for AVX-512, so that the kernels and the placement (its rounding of
/// normal codes included, a libm call on baseline x86-64) inline into it.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")] // as simd::supported checks
#[allow(clippy::too_many_arguments)]
unsafe fn emit_avx512<S: Shape>(c: &CellRef, nodes: &mut Nodes, sink: &mut Sink, rho_hat: f64, lanes: &Lanes, groups_of: &[u32], range: std::ops::Range<usize>, groups: Groups) {
    // SAFETY: the caller found the features.
    let t = unsafe { crate::simd::avx512::Avx512::new() };
    emit_in::<S, _>(t, c, nodes, sink, rho_hat, lanes, groups_of, range, groups)
}

/// [`emit_in`] of the portable lanes compiled for AVX2 and FMA (vectorised by the compiler).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")] // as simd::supported checks
#[allow(clippy::too_many_arguments)]
unsafe fn emit_avx2<S: Shape>(c: &CellRef, nodes: &mut Nodes, sink: &mut Sink, rho_hat: f64, lanes: &Lanes, groups_of: &[u32], range: std::ops::Range<usize>, groups: Groups) {
    emit_in::<S, Portable>(Portable, c, nodes, sink, rho_hat, lanes, groups_of, range, groups)
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn emit_in<S: Shape, T: Simd>(
    t: T,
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
        accept::<S, T>(t, &cs, rho_hat, c.opts.members, &step, &mut kept);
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
/// The acceptance test of a step on the lanes of `t`: [`accept_tetra`] or [`accept_mapped`].
#[inline(always)]
pub(super) fn accept<S: Shape, T: Simd>(t: T, cs: &CellSample, rho_hat: f64, wanted: MemberRange, step: &Step, out: &mut Kept) {
    if S::TYPE == CellType::Tetra {
        accept_tetra(t, cs, rho_hat, wanted, step, out)
    } else {
        accept_mapped::<S, T>(t, cs, rho_hat, wanted, step, out)
    }
}

/// [`accept`] on the path `level` (tests: every path against the scalar definition).
#[cfg(test)]
pub(super) fn accept_on<S: Shape>(level: Level, cs: &CellSample, rho_hat: f64, wanted: MemberRange, step: &Step, out: &mut Kept) {
    assert!(crate::simd::supported().contains(&level));
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")]
    unsafe fn avx512<S: Shape>(cs: &CellSample, rho_hat: f64, wanted: MemberRange, step: &Step, out: &mut Kept) {
        accept::<S, _>(unsafe { crate::simd::avx512::Avx512::new() }, cs, rho_hat, wanted, step, out)
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn avx2<S: Shape>(cs: &CellSample, rho_hat: f64, wanted: MemberRange, step: &Step, out: &mut Kept) {
        accept::<S, Portable>(Portable, cs, rho_hat, wanted, step, out)
    }
    match level {
        // SAFETY: the CPU has the features (asserted above).
        #[cfg(target_arch = "x86_64")]
        Level::Avx512 => unsafe { avx512::<S>(cs, rho_hat, wanted, step, out) },
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => unsafe { avx2::<S>(cs, rho_hat, wanted, step, out) },
        _ => accept::<S, Portable>(Portable, cs, rho_hat, wanted, step, out),
    }
}

/// `encode_normal(solve_rows(J, g))` of eight Jacobians and gradients on the path `level`,
/// and `cube_root` of eight values (tests).
#[cfg(test)]
pub(super) fn normal_codes_and_cube_roots_on(level: Level, jm: &[crate::geometry::Mat3; W], g: &[[f64; 3]; W], v: &[f64; W]) -> ([u32; W], [f64; W]) {
    assert!(crate::simd::supported().contains(&level));
    #[inline(always)]
    fn run<T: Simd>(t: T, jm: &[crate::geometry::Mat3; W], g: &[[f64; 3]; W], v: &[f64; W]) -> ([u32; W], [f64; W]) {
        let lane = |f: &dyn Fn(usize) -> f64| t.load(&[0, 1, 2, 3, 4, 5, 6, 7].map(f));
        let r = [0, 1, 2].map(|a| [0, 1, 2].map(|k| lane(&|l| jm[l][a][k])));
        let b = [0, 1, 2].map(|k| lane(&|l| g[l][k]));
        let det = lane(&|l| crate::geometry::det3(&jm[l]));
        let c0 = [0, 1, 2].map(|k| lane(&|l| crate::geometry::cross(jm[l][1], jm[l][2])[k]));
        let (mut codes, mut roots) = ([0u32; W], [0.0; W]);
        t.store_u(normal_code(t, r, c0, det, b), &mut codes);
        t.store(t.cube_root(t.load(v)), &mut roots);
        (codes, roots)
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")]
    unsafe fn avx512(jm: &[crate::geometry::Mat3; W], g: &[[f64; 3]; W], v: &[f64; W]) -> ([u32; W], [f64; W]) {
        run(unsafe { crate::simd::avx512::Avx512::new() }, jm, g, v)
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn avx2(jm: &[crate::geometry::Mat3; W], g: &[[f64; 3]; W], v: &[f64; W]) -> ([u32; W], [f64; W]) {
        run(Portable, jm, g, v)
    }
    match level {
        // SAFETY: the CPU has the features (asserted above).
        #[cfg(target_arch = "x86_64")]
        Level::Avx512 => unsafe { avx512(jm, g, v) },
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => unsafe { avx2(jm, g, v) },
        _ => run(Portable, jm, g, v),
    }
}

/// The lanes' world positions from their shape function values `w` (one per node of `x`):
/// `combine_points`, from 0, node by node.
#[inline(always)]
fn positions<T: Simd>(t: T, w: &[T::F], x: &[[f64; 3]], out: &mut Kept) {
    for k in 0..3 {
        let mut p = t.splat(0.0);
        for (wi, xi) in w.iter().zip(x) {
            p = p + *wi * t.splat(xi[k]);
        }
        t.store(p, &mut out.p[k]);
    }
}

/// `encode_normal(solve_rows(J, g))` in lanes, their operations in their order: the rows of
/// J, `cross(J1, J2)` and `det3(J)` as the kernel has them.
#[inline(always)]
fn normal_code<T: Simd>(t: T, r: [[T::F; 3]; 3], c0: [T::F; 3], det: T::F, b: [T::F; 3]) -> T::U {
    let (zero, one) = (t.splat(0.0), t.splat(1.0));
    // solve_rows: zeros unless det is finite and non-zero.
    let solvable = t.ne(det, zero) & t.lt(t.abs(det), t.splat(f64::INFINITY));
    let inv = one / det;
    let (c1, c2) = (cross(r[2], r[0]), cross(r[0], r[1]));
    let mut g = [zero; 3];
    for k in 0..3 {
        g[k] = t.select(solvable, (b[0] * c0[k] + b[1] * c1[k] + b[2] * c2[k]) * inv, zero);
    }
    // encode_normal.
    let l1 = t.abs(g[0]) + t.abs(g[1]) + t.abs(g[2]);
    let valid = t.gt(l1, zero) & t.lt(l1, t.splat(f64::INFINITY));
    let (x, y) = (g[0] / l1, g[1] / l1);
    let lower = t.lt(g[2], zero);
    let fx = (one - t.abs(y)) * sign(t, x);
    let fy = (one - t.abs(x)) * sign(t, y);
    let (x, y) = (t.select(lower, fx, x), t.select(lower, fy, y));
    let code = t.or_u(unorm16(t, x), t.shl16_u(unorm16(t, y)));
    // Code 0 is NO_NORMAL: (0, 0) encodes -z, as (1, 1) does.
    let code = t.select_eq_u(code, 0, t.splat_u(u32::MAX), code);
    t.maskz_u(valid, code)
}

#[inline(always)]
fn cross<F: Copy + std::ops::Sub<Output = F> + std::ops::Mul<Output = F>>(a: [F; 3], b: [F; 3]) -> [F; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// 1 where `v >= 0`, else -1.
#[inline(always)]
fn sign<T: Simd>(t: T, v: T::F) -> T::F {
    t.select(t.ge(v, t.splat(0.0)), t.splat(1.0), t.splat(-1.0))
}

/// `((v 0.5 + 0.5) 65535).round().clamp(0, 65535) as u32` for `v` in [-1, 1]: the argument
/// is in [0, 65535] and its fraction exact, so rounding half away from zero is the
/// truncation plus one where the fraction is at least one half.
#[inline(always)]
fn unorm16<T: Simd>(t: T, v: T::F) -> T::U {
    let a = (v * t.splat(0.5) + t.splat(0.5)) * t.splat(65535.0);
    let r = t.trunc(a);
    let up = t.ge(a - r, t.splat(0.5));
    let r = t.select(up, r + t.splat(1.0), r);
    t.to_u32(t.min(t.max(r, t.splat(0.0)), t.splat(65535.0)))
}

/// Member `first + floor(a k / 2^32)` and acceptance number `unit(a k mod 2^32)`.
#[inline(always)]
fn member_and_u<T: Simd>(t: T, step: &Step) -> (T::U, T::F) {
    // A group's first member g 16 and size (16, or last_k for the last group).
    const _: () = assert!(MEMBER_GROUP == 16);
    let g = t.load_u(&step.groups);
    let k = t.select_eq_u(g, step.count.wrapping_sub(1), t.splat_u(step.last_k), t.splat_u(16));
    let (hi, lo) = t.mul_wide_u(t.load_u(&step.words[0]), k);
    (t.add_u(t.shl4_u(g), hi), t.unit(lo))
}

/// `rho(s)` (DensityFunction::rho): the table position clamped to [0, N - 1] (NaN stays
/// NaN), interpolated (its entry capped at N - 2, NaN as entry 0), positive part.
#[inline(always)]
fn rho<T: Simd>(t: T, density: &crate::DensityFunction, s: T::F) -> T::F {
    let (table, smin, per_unit) = density.table_parts();
    let (zero, last) = (t.splat(0.0), t.splat((table.len() - 1) as f64));
    let p = (s - t.splat(smin)) * t.splat(per_unit);
    let p = t.select(t.lt(p, zero), zero, p);
    let p = t.select(t.gt(p, last), last, p);
    t.max(t.interpolate(table, p), zero)
}

/// `Tetra::sample_reference` in lanes: the three numbers sorted by min/max networks (its
/// swaps: no NaN comes from `unit`), then their differences.
#[inline(always)]
fn sorted_barycentric<T: Simd>(t: T, x0: T::F, x1: T::F, x2: T::F) -> [T::F; 3] {
    let (a1, b1) = (t.min(x0, x1), t.max(x0, x1));
    let (b2, c2) = (t.min(b1, x2), t.max(b1, x2));
    let (a3, b3) = (t.min(a1, b2), t.max(a1, b2));
    [a3, b3 - a3, c2 - b3]
}

/// `sum_i w_i v_i` in node order, from the first product (as `Iterator::sum`, whose -0.0
/// start changes no value).
#[inline(always)]
fn combine<T: Simd>(t: T, w: &[T::F], v: &[f64]) -> T::F {
    let mut acc = w[0] * t.splat(v[0]);
    for (wi, vi) in w.iter().zip(v).skip(1) {
        acc = acc + *wi * t.splat(*vi);
    }
    acc
}

/// The acceptance test of a tetrahedron's step in eight f64 lanes: `xi` the sorted
/// barycentric point of the three unit numbers (min/max networks: the swaps of
/// `Tetra::sample_reference`), `s` interpolated, kept where `u rho_hat < rho(s)` and the
/// member is wanted.
#[inline(always)]
fn accept_tetra<T: Simd>(t: T, cs: &CellSample, rho_hat: f64, wanted: MemberRange, step: &Step, out: &mut Kept) {
    let (m, u) = member_and_u(t, step);
    let xi = sorted_barycentric(t, t.unit(t.load_u(&step.words[1])), t.unit(t.load_u(&step.words[2])), t.unit(t.load_u(&step.words[3])));
    // Tetra::weights.
    let w = [t.splat(1.0) - xi[0] - xi[1] - xi[2], xi[0], xi[1], xi[2]];
    let s = if cs.cell_field { t.splat(cs.s[0]) } else { combine(t, &w, cs.s) };
    let accept = t.lt(u * t.splat(rho_hat), rho(t, cs.density, s));
    out.mask = t.bits(accept & t.in_range_u(m, wanted.start, wanted.end));
    if out.mask != 0 {
        positions(t, &w, cs.x, out);
    }
    t.store_u(m, &mut out.member);
    for (k, x) in xi.iter().enumerate() {
        t.store(*x, &mut out.xi[k]);
    }
    t.store(s, &mut out.s);
}

/// The acceptance test of a step of a non-affine cell in eight f64 lanes: `xi` from the
/// three unit numbers (`S::sample_majorant`: as they are, sorted as for a tetrahedron,
/// folded for the wedge, `t = 1 - v^(1/3)` for the pyramid), the shape functions, `s`
/// interpolated, the first test `u rho_hat < rho(s)`, then the Jacobian rows
/// `J[a][k] = sum_i dN_i/dxi_a x_i[k]` and the local gradient (sums from 0.0, as
/// `jacobian_and_local_gradient`), and the second test `u rho_hat J_max w(xi) < rho |det J|`.
/// Each shape's functions are written as in its scalar module, operation for operation.
#[inline(always)]
fn accept_mapped<S: Shape, T: Simd>(t: T, cs: &CellSample, rho_hat: f64, wanted: MemberRange, step: &Step, out: &mut Kept) {
    let (zero, one) = (t.splat(0.0), t.splat(1.0));
    let (m, u) = member_and_u(t, step);
    let (x0, x1, x2) = (t.unit(t.load_u(&step.words[1])), t.unit(t.load_u(&step.words[2])), t.unit(t.load_u(&step.words[3])));
    let xi = match S::TYPE {
        CellType::QuadraticTetra => sorted_barycentric(t, x0, x1, x2),
        CellType::Wedge => {
            // The unit square folded along r + s = 1.
            let fold = t.gt(x0 + x1, one);
            [t.select(fold, one - x0, x0), t.select(fold, one - x1, x1), x2]
        }
        // t = 1 - v^(1/3) (Pyramid::sample_majorant).
        CellType::Pyramid => [x0, x1, one - t.cube_root(x2)],
        _ => [x0, x1, x2],
    };
    let nodes = S::NODES;
    let mut w = [zero; 20];
    let mut d = [[zero; 3]; 20];
    match S::TYPE {
        CellType::Wedge => {
            const DL: [[f64; 2]; 3] = [[-1.0, -1.0], [0.0, 1.0], [1.0, 0.0]];
            let l = [one - xi[0] - xi[1], xi[1], xi[0]];
            let (b, tt) = (one - xi[2], xi[2]);
            for i in 0..3 {
                w[i] = l[i] * b;
                w[i + 3] = l[i] * tt;
                d[i] = [t.splat(DL[i][0]) * b, t.splat(DL[i][1]) * b, t.neg(l[i])];
                d[i + 3] = [t.splat(DL[i][0]) * tt, t.splat(DL[i][1]) * tt, l[i]];
            }
        }
        CellType::Pyramid => {
            let [r, s, tt] = xi;
            let (rm, sm, tm) = (one - r, one - s, one - tt);
            w[..5].copy_from_slice(&[rm * sm * tm, r * sm * tm, r * s * tm, rm * s * tm, tt]);
            d[0] = [t.neg(sm) * tm, t.neg(rm) * tm, t.neg(rm) * sm];
            d[1] = [sm * tm, t.neg(r) * tm, t.neg(r) * sm];
            d[2] = [s * tm, r * tm, t.neg(r) * s];
            d[3] = [t.neg(s) * tm, rm * tm, t.neg(rm) * s];
            d[4] = [zero, zero, one];
        }
        CellType::QuadraticHexahedron => {
            use crate::cell::quadratic_hexahedron::U;
            let u = [t.splat(2.0) * xi[0] - one, t.splat(2.0) * xi[1] - one, t.splat(2.0) * xi[2] - one];
            for (i, cc) in U.iter().enumerate() {
                if i < 8 {
                    let f = [one + u[0] * t.splat(cc[0]), one + u[1] * t.splat(cc[1]), one + u[2] * t.splat(cc[2])];
                    let g = u[0] * t.splat(cc[0]) + u[1] * t.splat(cc[1]) + u[2] * t.splat(cc[2]) - t.splat(2.0);
                    w[i] = t.splat(0.125) * f[0] * f[1] * f[2] * g;
                    d[i] = [t.splat(0.25) * t.splat(cc[0]) * f[1] * f[2] * (g + f[0]), t.splat(0.25) * t.splat(cc[1]) * f[0] * f[2] * (g + f[1]), t.splat(0.25) * t.splat(cc[2]) * f[0] * f[1] * (g + f[2])];
                } else {
                    let mut v = t.splat(0.25);
                    let (mut f, mut df) = ([zero; 3], [zero; 3]);
                    for a in 0..3 {
                        if cc[a] == 0.0 {
                            f[a] = one - u[a] * u[a];
                            df[a] = t.splat(-2.0) * u[a];
                        } else {
                            f[a] = one + u[a] * t.splat(cc[a]);
                            df[a] = t.splat(cc[a]);
                        }
                        v = v * f[a];
                    }
                    w[i] = v;
                    d[i] = [t.splat(0.5) * df[0] * f[1] * f[2], t.splat(0.5) * f[0] * df[1] * f[2], t.splat(0.5) * f[0] * f[1] * df[2]];
                }
            }
        }
        CellType::Hexahedron => {
            use crate::cell::hexahedron::NODES;
            // f(u; 0) = 1 - u, f(u; 1) = u per axis; df = -1 or 1.
            for (i, n) in NODES.iter().enumerate() {
                let mut f = [zero; 3];
                let mut df = [zero; 3];
                for a in 0..3 {
                    (f[a], df[a]) = if n[a] == 0.0 { (one - xi[a], t.splat(-1.0)) } else { (xi[a], one) };
                }
                w[i] = f[0] * f[1] * f[2];
                d[i] = [df[0] * f[1] * f[2], f[0] * df[1] * f[2], f[0] * f[1] * df[2]];
            }
        }
        CellType::QuadraticTetra => {
            use crate::cell::quadratic_tetra::EDGES;
            const DL: [[f64; 3]; 4] = [[-1.0, -1.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
            let l = [one - xi[0] - xi[1] - xi[2], xi[0], xi[1], xi[2]];
            for i in 0..4 {
                w[i] = l[i] * (t.splat(2.0) * l[i] - one);
                let f = t.splat(4.0) * l[i] - one;
                d[i] = [f * t.splat(DL[i][0]), f * t.splat(DL[i][1]), f * t.splat(DL[i][2])];
            }
            for (e, &(a, b)) in EDGES.iter().enumerate() {
                w[4 + e] = t.splat(4.0) * l[a] * l[b];
                let (la, lb) = (t.splat(4.0) * l[a], t.splat(4.0) * l[b]);
                d[4 + e] = [la * t.splat(DL[b][0]) + lb * t.splat(DL[a][0]), la * t.splat(DL[b][1]) + lb * t.splat(DL[a][1]), la * t.splat(DL[b][2]) + lb * t.splat(DL[a][2])];
            }
        }
        // available() admits no other shape.
        _ => unreachable!("no SIMD lanes for {:?}", S::TYPE),
    }
    let s = if cs.cell_field { t.splat(cs.s[0]) } else { combine(t, &w[..nodes], cs.s) };
    let rho = rho(t, cs.density, s);
    let bound = u * t.splat(rho_hat);
    let first = t.lt(bound, rho) & t.in_range_u(m, wanted.start, wanted.end);
    let mut j = [[zero; 3]; 3];
    let mut g = [zero; 3];
    if t.bits(first) != 0 {
        for i in 0..nodes {
            for a in 0..3 {
                for k in 0..3 {
                    j[a][k] = j[a][k] + d[i][a] * t.splat(cs.x[i][k]);
                }
                g[a] = g[a] + d[i][a] * t.splat(cs.s[i]);
            }
        }
    }
    // det3 = dot(J0, cross(J1, J2)).
    let (r0, r1, r2) = (j[0], j[1], j[2]);
    let cx = cross(r1, r2);
    let det = r0[0] * cx[0] + r0[1] * cx[1] + r0[2] * cx[2];
    // The Jacobian bound J_max w(xi) (Shape::majorant_weight: (1 - t)^2 for the pyramid).
    let limit = match S::TYPE {
        CellType::Pyramid => {
            let tm = one - xi[2];
            bound * t.splat(cs.j_max) * (tm * tm)
        }
        _ => bound * t.splat(cs.j_max),
    };
    let second = t.lt(limit, rho * t.abs(det));
    out.mask = t.bits(first & second);
    if out.mask != 0 {
        positions(t, &w[..nodes], cs.x, out);
        let code = if cs.cell_field { t.splat_u(0) } else { normal_code(t, [r0, r1, r2], cx, det, g) };
        t.store_u(code, &mut out.normal);
    }
    t.store_u(m, &mut out.member);
    for k in 0..3 {
        t.store(xi[k], &mut out.xi[k]);
        t.store(g[k], &mut out.g[k]);
        for a in 0..3 {
            t.store(j[a][k], &mut out.j[3 * a + k]);
        }
    }
    t.store(s, &mut out.s);
}
