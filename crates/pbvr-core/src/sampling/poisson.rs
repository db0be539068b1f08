//! The exact sampler: thinning of a homogeneous Poisson process (Lewis and Shedler 1979).
//!
//! For a cell with local domain D (reference volume |D|), density bound
//! `rho_hat >= rho(S(xi))` over the cell and Jacobian bound `J_max >= |det J(xi)|`:
//!
//! ```text
//! n ~ Poisson(rho_hat J_max |D|)                 candidates, uniform in D
//! keep xi with probability rho(S(xi)) |det J(xi)| / (rho_hat J_max)
//! ```
//!
//! The kept points form a Poisson process of intensity `rho(S(xi)) |det J(xi)|` in local
//! coordinates, i.e. `rho(S(x))` in world space: exact for any cell shape, no count rounding.
//!
//! Members are drawn in groups of [`MEMBER_GROUP`]: the group's stream, keyed by
//! `(seed, cell id, GROUP_STREAM | group)`, draws one Poisson process of mean `k lambda` for its
//! `k` members and assigns each candidate to one of them uniformly. By Poisson splitting the
//! members are independent Poisson processes of mean `lambda`, exactly as if each had its own
//! stream, while the per-(cell, member) cost (a stream and a count for every member of every
//! cell, most of them zero on fine meshes) is paid once per group. A member's particles depend
//! only on the seed, the cell id and its group's size, so the first `16 floor(L_R / 16)`
//! members are the same for any larger repetition level. A range of members `a..b` draws
//! only the groups that hold them, with the same numbers, and keeps the candidates of its
//! members: exactly those members' particles of the whole ensemble, in the same order.

use super::{CellSample, Sink};
use crate::cell::{self, Shape};
use crate::geometry::{det3, solve_rows};
use crate::particles::{encode_normal, NO_NORMAL};
use crate::random::{unit, Poisson, Stream};

/// Members sampled together from one stream.
pub const MEMBER_GROUP: u32 = 16;
/// Marks group streams apart from the per-member streams of the other samplers.
const GROUP_STREAM: u32 = 1 << 31;

pub(super) fn sample<S: Shape>(c: &CellSample, sink: &mut Sink) {
    sample_in::<S>(c, sink, LANES)
}

/// [`sample`] with at most `lanes_max` random blocks computed at once (tests use small ones).
fn sample_in<S: Shape>(c: &CellSample, sink: &mut Sink, lanes_max: usize) {
    let (lo, hi) = if c.cell_field { (c.s[0], c.s[0]) } else { S::scalar_bounds(c.s) };
    let rho_hat = c.density.max_over(lo, hi);
    if !(rho_hat > 0.0) {
        return;
    }
    let affine = S::TYPE == crate::CellType::Tetra;
    let j_max = c.j_max;
    let lambda = rho_hat * j_max * S::REFERENCE_VOLUME;
    // In an affine cell det J is constant (no Jacobian factor in the acceptance) and the
    // gradient of a linear field is constant: its normal is encoded once, at the first
    // particle kept (most cells of a fine mesh keep none for a given member range).
    let mut normal = if !affine {
        Normal::PerParticle
    } else if c.cell_field {
        Normal::Constant(NO_NORMAL)
    } else {
        Normal::Lazy
    };
    let reps = c.opts.repetitions;
    let groups = reps.div_ceil(MEMBER_GROUP);
    // Only the groups of the members asked for are drawn; a candidate of another member of
    // such a group is dropped before its position is computed (member ranges).
    let wanted = c.opts.members;
    let (g_lo, g_hi) = (wanted.start / MEMBER_GROUP, wanted.end.div_ceil(MEMBER_GROUP));
    // Every group but the last has MEMBER_GROUP members: two prepared count distributions.
    let full = Poisson::new(lambda * MEMBER_GROUP as f64);
    let last_k = reps - (groups - 1) * MEMBER_GROUP;
    // The last group's distribution only if it is drawn.
    let last = if last_k == MEMBER_GROUP || g_hi < groups { full } else { Poisson::new(lambda * last_k as f64) };
    let size = |g: u32| if g + 1 == groups { (last_k, &last) } else { (MEMBER_GROUP, &full) };
    let ctr = |g: u32, block: u32| [c.id as u32, (c.id >> 32) as u32, GROUP_STREAM | g, block];
    if !(full.single_part() && last.single_part()) {
        // Coarse cells (more than 256 candidates per group): one stream per group.
        for g in g_lo..g_hi {
            let (k, d) = size(g);
            let mut rng = Stream::new(c.opts.seed, c.id, GROUP_STREAM | g);
            let n = rng.poisson_with(d);
            sink.count_candidates(n);
            for _ in 0..n {
                candidate::<S>(c, sink, wanted, g * MEMBER_GROUP, k, rng.block(), rho_hat, affine, &mut normal);
            }
        }
        return;
    }
    // The same numbers as the streams above, all blocks of the cell at once (SIMD lanes):
    // block 0 of each group's stream gives its count (word 0), blocks 1..=n its candidates.
    let n_groups = (g_hi - g_lo) as usize;
    let mut lanes = std::mem::take(&mut sink.lanes);
    lanes.resize(n_groups);
    for g in g_lo..g_hi {
        lanes.set((g - g_lo) as usize, ctr(g, 0));
    }
    lanes.philox(c.opts.seed);
    // counts[g] for g in g_lo..g_hi (the vector is indexed from g_lo).
    let mut counts = std::mem::take(&mut sink.group_counts);
    counts.resize(n_groups, 0);
    let mut total = 0usize;
    for g in g_lo..g_hi {
        let i = (g - g_lo) as usize;
        let n = size(g).1.draw_single(unit(lanes.c[0][i]));
        counts[i] = n as u32;
        total += n as usize;
    }
    sink.count_candidates(total as u64);
    // The candidates' blocks, group by group, in batches of at most LANES (bounded scratch
    // whatever the repetition level).
    let count = |g: u32| counts[(g - g_lo) as usize];
    let (mut g, mut j) = (g_lo, 0u32);
    while g < g_hi {
        lanes.resize(total.min(lanes_max));
        let mut n = 0;
        let (g0, j0) = (g, j);
        while n < lanes_max && g < g_hi {
            if j == count(g) {
                (g, j) = (g + 1, 0);
                continue;
            }
            j += 1;
            lanes.set(n, ctr(g, j));
            n += 1;
        }
        lanes.resize(n);
        lanes.philox(c.opts.seed);
        // Replay the same (group, block) sequence for the candidates.
        let (mut h, mut b) = (g0, j0);
        for i in 0..n {
            while b == count(h) {
                (h, b) = (h + 1, 0);
            }
            b += 1;
            candidate::<S>(c, sink, wanted, h * MEMBER_GROUP, size(h).0, lanes.get(i), rho_hat, affine, &mut normal);
        }
        total -= n;
    }
    sink.lanes = lanes;
    sink.group_counts = counts;
}

/// Most random blocks computed at once for one cell (16 bytes each).
const LANES: usize = 4096;

/// One candidate of the group whose first member is `first` (of `k`), from its block; kept
/// only for a member of `wanted`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn candidate<S: Shape>(
    c: &CellSample,
    sink: &mut Sink,
    wanted: super::MemberRange,
    first: u32,
    k: u32,
    block: [u32; 4],
    rho_hat: f64,
    affine: bool,
    normal: &mut Normal,
) {
    // Poisson splitting: each candidate of the group's process goes to one of its k members
    // uniformly (m = floor(a k / 2^32)), which gives k independent Poisson processes of mean
    // lambda. The fraction of a k / 2^32 is uniform on a grid of k 2^-32 whatever m is: it
    // serves as the acceptance number u (resolution at most 2^-28).
    let [a, b0, b1, b2] = block;
    let ak = a as u64 * k as u64;
    let m = first + (ak >> 32) as u32;
    if !wanted.contains(m) {
        return;
    }
    let m = m as usize;
    let u = unit(ak as u32);
    let xi = S::sample_reference([unit(b0), unit(b1), unit(b2)]);
    // The shape functions at xi serve the scalar and, if kept, the position.
    let w = cell::shape_weights::<S>(xi);
    let s = if c.cell_field { c.s[0] } else { cell::combine_scalars::<S>(&w, c.s) };
    // Kept with probability rho / rho_hat (times |det J| / J_max <= 1 in non-affine cells),
    // compared as u rho_hat < rho (no division): a candidate with u rho_hat >= rho is
    // rejected without computing the Jacobian.
    let rho = c.density.rho(s);
    let bound = u * rho_hat;
    if bound >= rho {
        return;
    }
    let constant = match *normal {
        Normal::Constant(code) => Some(code),
        Normal::Lazy => {
            let code = encode_normal(cell::world_gradient::<S>(c.x, c.s, S::centroid()));
            *normal = Normal::Constant(code);
            Some(code)
        }
        Normal::PerParticle => None,
    };
    match constant {
        Some(code) => sink.push(m, cell::combine_points::<S>(&w, c.x), s, code),
        None => {
            // One Jacobian serves the acceptance test and the normal.
            let (j, g) = cell::jacobian_and_local_gradient::<S>(c.x, c.s, xi);
            if !affine && bound * c.j_max >= rho * det3(&j).abs() {
                return;
            }
            let code = if c.cell_field { NO_NORMAL } else { encode_normal(solve_rows(&j, g)) };
            sink.push(m, cell::combine_points::<S>(&w, c.x), s, code);
        }
    }
}

/// A cell's normal code: per particle (non-affine cells), or one for the whole cell (affine
/// cells, whose linear field has a constant gradient; cell fields have none), computed at
/// the first particle kept.
enum Normal {
    PerParticle,
    Constant(u32),
    Lazy,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::density::DensityFunction;
    use crate::sampling::{Sampler, SamplingOptions};

    /// Computing a cell's random blocks in small batches gives the same particles (the same
    /// blocks in the same order), over many member groups and a partial last group.
    #[test]
    fn block_batches_change_nothing() {
        let x = [[0.0, 0.0, 0.0], [1.0, 0.1, 0.0], [0.2, 1.0, 0.1], [0.1, 0.3, 1.2]];
        let s = [0.0, 1.0, 0.5, 0.8];
        // About 3 candidates per member: one-part group counts, the batched path.
        let opacity: Vec<f32> = (0..64).map(|i| 0.01 + 0.04 * i as f32 / 63.0).collect();
        let density = DensityFunction::new(&opacity, 0.0, 1.0, 0.08, 0.5).unwrap();
        let opts = SamplingOptions::new(Sampler::Poisson, 1000, 5);
        let (validity, j_max) = crate::cell::validity_and_det_j_bound::<crate::cell::Tetra>(&x);
        assert_eq!(validity, crate::cell::Validity::Valid);
        let cs = CellSample { x: &x, s: &s, cell_field: false, id: 77, j_max, density: &density, opts: &opts };
        let lambda = density.max_over(0.0, 1.0) * j_max * <crate::cell::Tetra as Shape>::REFERENCE_VOLUME;
        assert!(Poisson::new(lambda * MEMBER_GROUP as f64).single_part(), "lambda {lambda}");
        let run = |lanes_max: usize| {
            let mut sink = Sink::new(opts.members);
            sample_in::<crate::cell::Tetra>(&cs, &mut sink, lanes_max);
            let bits: Vec<([u32; 3], u32, u32, u32)> = sink
                .particles
                .iter()
                .zip(&sink.members)
                .map(|(p, &m)| (p.position.map(f32::to_bits), p.scalar.to_bits(), p.normal, m))
                .collect();
            (bits, sink.stats.candidates)
        };
        let (whole, candidates) = run(LANES);
        assert!(candidates > 3 * 7 && whole.len() > 100, "{candidates} candidates, {} particles", whole.len());
        assert_eq!(run(7), (whole.clone(), candidates));
        assert_eq!(run(1), (whole, candidates));
    }
}
