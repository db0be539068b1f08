//! The exact sampler: thinning of a homogeneous Poisson process (Lewis and Shedler 1979).
//!
//! For a cell with local domain D, density bound `rho_hat >= rho(S(xi))` over the cell and
//! Jacobian bound `J_max w(xi) >= |det J(xi)|` (`w` a known factor in (0, 1],
//! `Shape::majorant_weight`: 1 but for the pyramid's `(1 - t)^2`; `|w| = integral_D w`,
//! `Shape::MAJORANT_VOLUME`, the reference volume where `w = 1`):
//!
//! ```text
//! n ~ Poisson(rho_hat J_max |w|)                 candidates, density w / |w| in D
//! keep xi with probability rho(S(xi)) |det J(xi)| / (rho_hat J_max w(xi))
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
//!
//! Clipping ([`super::clipping`]): the Poisson process of `rho` restricted to the clip region
//! is the Poisson process of `rho 1_region`, so dropping the accepted candidates outside the
//! region (and skipping the cells wholly outside before their counts are drawn) samples the
//! clipped volume exactly; the other candidates see the same numbers as without the clip.

use super::{CellRef, CellSample, Nodes, Sink};
use crate::cell::{self, Shape};
use crate::geometry::{det3, solve_rows};
use crate::particles::{encode_normal, NO_NORMAL};
use crate::random::{philox4x32_10, unit, Poisson, Stream};

/// Members sampled together from one stream.
pub const MEMBER_GROUP: u32 = 16;
/// Marks group streams apart from the per-member streams of the other samplers.
const GROUP_STREAM: u32 = 1 << 31;

pub(super) fn sample<S: Shape>(c: &CellRef, nodes: &mut Nodes, sink: &mut Sink) {
    sample_in::<S>(c, nodes, sink, lanes())
}

/// Cells sampled together by [`sample_cells`] (sized by the L2 cache: `machine`).
fn batch_cells() -> usize {
    crate::machine::sampler_batch_cells()
}

/// The plan of one cell of a batch.
#[derive(Clone, Copy)]
struct Plan {
    /// Mesh index of the cell and its sampling context.
    cell: usize,
    ty: crate::cell::CellType,
    id: u64,
    j_max: f64,
    lo: f64,
    hi: f64,
    rho_hat: f64,
    full: Poisson,
    last: Poisson,
    /// First count lane (one per group drawn) and, once counted, the candidate lanes.
    counts_at: u32,
    candidates: u32,
    kind: Kind,
    clip: super::CellClip,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// Counts in lanes, candidates in the shared lanes.
    Fine,
    /// Sampled on its own (more than 256 candidates per group, or more candidates than the
    /// lanes hold): [`sample_in`], the same numbers.
    Alone,
}

/// Scratch of [`sample_cells`], kept in the sink between batches.
#[derive(Default)]
pub(crate) struct Batch {
    plans: Vec<Plan>,
    counts: crate::random::Lanes,
    blocks: crate::random::Lanes,
    /// The group of each candidate lane.
    groups: Vec<u32>,
    /// The candidate count of each count lane.
    drawn: Vec<u32>,
    /// The table positions of the batch.
    positions: Vec<u32>,
}

/// Sample the cells at the table positions `cells` (runs, in order), batched: the count blocks of
/// [`batch_cells`] cells, then the candidate blocks of as many cells as [`lanes`] holds, are
/// computed together in SIMD lanes (the same numbers as each cell's streams, used in the same
/// order: each cell's candidates group by group, block by block, cells in order). A cell's
/// nodes are gathered only when one of its candidates belongs to a member being sampled.
#[allow(clippy::too_many_arguments)]
pub(super) fn sample_cells(
    mesh: &crate::Mesh,
    table: &super::CellTable,
    bounds: &super::ScalarBounds,
    cells: &[super::index::Run],
    density: &crate::DensityFunction,
    opts: &super::SamplingOptions,
    nodes: &mut Nodes,
    sink: &mut Sink,
) {
    let mut batch = std::mem::take(&mut sink.batch);
    let mut positions = std::mem::take(&mut batch.positions);
    let mut all = cells.iter().flat_map(|r| r.clone());
    loop {
        positions.clear();
        positions.extend(all.by_ref().take(batch_cells()));
        if positions.is_empty() {
            break;
        }
        sample_batch(mesh, table, bounds, &positions, density, opts, nodes, sink, &mut batch);
    }
    batch.positions = positions;
    sink.batch = batch;
}

#[allow(clippy::too_many_arguments)]
fn sample_batch(
    mesh: &crate::Mesh,
    table: &super::CellTable,
    bounds: &super::ScalarBounds,
    positions: &[u32],
    density: &crate::DensityFunction,
    opts: &super::SamplingOptions,
    nodes: &mut Nodes,
    sink: &mut Sink,
    batch: &mut Batch,
) {
    let gr = Groups::new(opts);
    let lanes_max = lanes();
    let (g_lo, g_hi, wanted) = (gr.lo, gr.hi, opts.members);
    let per_cell = (g_hi - g_lo) as usize;
    let Batch { plans, counts, blocks, groups: lane_groups, drawn, .. } = batch;
    // 1. Each cell's density bound and count distributions; the count blocks of the cells
    //    whose groups take one uniform number each.
    plans.clear();
    counts.resize(positions.len() * per_cell);
    let mut n_counts = 0usize;
    for k in positions.iter().map(|&k| k as usize) {
        sink.stats.cells += 1;
        let j_max = table.j_max[k];
        if !super::table::valid(j_max, &mut sink.stats) {
            continue;
        }
        let (cell, ty) = (table.order[k] as usize, table.types[k]);
        let clip = crate::with_shape!(ty, S => opts.clip.cell::<S>(mesh, cell));
        if clip == super::CellClip::Outside {
            sink.stats.clipped_cells += 1;
            continue;
        }
        let [lo, hi] = bounds.bounds[k];
        let rho_hat = density.max_over(lo, hi);
        if !(rho_hat > 0.0) {
            continue;
        }
        let volume = crate::with_shape!(ty, S => S::MAJORANT_VOLUME);
        let (full, last) = gr.distributions(rho_hat * j_max * volume);
        let id = table.ids[k];
        let kind = if full.single_part() && last.single_part() { Kind::Fine } else { Kind::Alone };
        let counts_at = n_counts as u32;
        if kind == Kind::Fine {
            for g in g_lo..g_hi {
                counts.set(n_counts, [id as u32, (id >> 32) as u32, GROUP_STREAM | g, 0]);
                n_counts += 1;
            }
        }
        plans.push(Plan { cell, ty, id, j_max, lo, hi, rho_hat, full, last, counts_at, candidates: 0, kind, clip });
    }
    counts.resize(n_counts);
    counts.philox(opts.seed);
    // 2. The counts; cells with more candidates than a quarter of the lanes go alone.
    drawn.clear();
    drawn.resize(n_counts, 0);
    for p in plans.iter_mut().filter(|p| p.kind == Kind::Fine) {
        let mut total = 0u32;
        for (i, g) in (g_lo..g_hi).enumerate() {
            let d = if gr.is_last(g) { &p.last } else { &p.full };
            let n = d.draw_single(unit(counts.c[0][p.counts_at as usize + i])) as u32;
            drawn[p.counts_at as usize + i] = n;
            total += n;
        }
        p.candidates = total;
        if total as usize > lanes_max / 4 {
            p.kind = Kind::Alone;
        } else {
            sink.count_candidates(total as u64);
        }
    }
    // 3. Candidate blocks of consecutive cells in windows of at most `lanes_max`, then each cell's
    //    candidates in order.
    let mut first = 0usize;
    while first < plans.len() {
        if plans[first].kind == Kind::Alone {
            let p = &plans[first];
            let cell = CellRef { id: p.id, j_max: p.j_max, lo: p.lo, hi: p.hi, cell_field: super::no_gradient(mesh, p.lo, p.hi), density, opts, clip: p.clip };
            nodes.reset(p.cell);
            crate::with_shape!(p.ty, S => sample_in::<S>(&cell, nodes, sink, lanes_max));
            first += 1;
            continue;
        }
        // The window: Fine cells from `first` whose candidates fit.
        let mut end = first;
        let mut n = 0usize;
        while end < plans.len() && plans[end].kind == Kind::Fine && n + plans[end].candidates as usize <= lanes_max {
            n += plans[end].candidates as usize;
            end += 1;
        }
        blocks.resize(n);
        lane_groups.clear();
        let mut at = 0usize;
        for p in &plans[first..end] {
            for (i, g) in (g_lo..g_hi).enumerate() {
                for j in 1..=drawn[p.counts_at as usize + i] {
                    blocks.set(at, [p.id as u32, (p.id >> 32) as u32, GROUP_STREAM | g, j]);
                    lane_groups.push(g);
                    at += 1;
                }
            }
        }
        blocks.philox(opts.seed);
        let mut at = 0usize;
        for p in &plans[first..end] {
            let n = p.candidates as usize;
            if (at..at + n).any(|i| member(blocks.get(i), lane_groups[i] * MEMBER_GROUP, gr.k(lane_groups[i]), wanted).is_some()) {
                let cell = CellRef { id: p.id, j_max: p.j_max, lo: p.lo, hi: p.hi, cell_field: super::no_gradient(mesh, p.lo, p.hi), density, opts, clip: p.clip };
                nodes.reset(p.cell);
                crate::with_shape!(p.ty, S => emit::<S>(&cell, nodes, sink, p.rho_hat, blocks, &lane_groups[..], at..at + n, gr));
            }
            at += n;
        }
        first = end;
    }
}

/// The member groups of an ensemble (all of `MEMBER_GROUP` members but the last, of
/// `last_k`) and the ones a member range touches, `lo..hi`.
#[derive(Clone, Copy)]
struct Groups {
    count: u32,
    last_k: u32,
    lo: u32,
    hi: u32,
}

impl Groups {
    fn new(opts: &super::SamplingOptions) -> Self {
        let count = opts.repetitions.div_ceil(MEMBER_GROUP);
        let wanted = opts.members;
        Groups {
            count,
            last_k: opts.repetitions - (count - 1) * MEMBER_GROUP,
            lo: wanted.start / MEMBER_GROUP,
            hi: wanted.end.div_ceil(MEMBER_GROUP),
        }
    }

    #[inline(always)]
    fn is_last(&self, g: u32) -> bool {
        g + 1 == self.count
    }

    /// Members in group `g`.
    #[inline(always)]
    fn k(&self, g: u32) -> u32 {
        if self.is_last(g) {
            self.last_k
        } else {
            MEMBER_GROUP
        }
    }

    /// The count distributions of a cell of `lambda` candidates a member: of a full group, and
    /// of the last group (computed only if that group is drawn; else the full group's).
    fn distributions(&self, lambda: f64) -> (Poisson, Poisson) {
        let full = Poisson::new(lambda * MEMBER_GROUP as f64);
        let last = if self.last_k == MEMBER_GROUP || self.hi < self.count { full } else { Poisson::new(lambda * self.last_k as f64) };
        (full, last)
    }
}

/// The particles of one cell from its candidate blocks `lanes[range]` (groups in `groups_of`).
#[allow(clippy::too_many_arguments)]
fn emit<S: Shape>(
    c: &CellRef,
    nodes: &mut Nodes,
    sink: &mut Sink,
    rho_hat: f64,
    lanes: &crate::random::Lanes,
    groups_of: &[u32],
    range: std::ops::Range<usize>,
    groups: Groups,
) {
    let affine = S::TYPE == crate::CellType::Tetra;
    if lanes::available::<S>(c.density) {
        return lanes::emit::<S>(c, nodes, sink, rho_hat, lanes, groups_of, range, groups);
    }
    let mut normal = Normal::of::<S>(c.cell_field);
    for i in range {
        let (block, g) = (lanes.get(i), groups_of[i]);
        let k = groups.k(g);
        if let Some(m) = member(block, g * MEMBER_GROUP, k, c.opts.members) {
            candidate::<S>(&nodes.sample(c), sink, m, block, k, rho_hat, affine, &mut normal);
        }
    }
}

/// [`sample`] with at most `lanes_max` random blocks computed at once (tests use small ones).
/// The cell's nodes are gathered only when a candidate of a wanted member comes up.
fn sample_in<S: Shape>(c: &CellRef, nodes: &mut Nodes, sink: &mut Sink, lanes_max: usize) {
    let rho_hat = c.density.max_over(c.lo, c.hi);
    if !(rho_hat > 0.0) {
        return;
    }
    let affine = S::TYPE == crate::CellType::Tetra;
    let j_max = c.j_max;
    let lambda = rho_hat * j_max * S::MAJORANT_VOLUME;
    let mut normal = Normal::of::<S>(c.cell_field);
    // Only the groups of the members asked for are drawn; a candidate of another member of
    // such a group is dropped before its position is computed (member ranges).
    let gr = Groups::new(c.opts);
    let (g_lo, g_hi, wanted) = (gr.lo, gr.hi, c.opts.members);
    // Every group but the last has MEMBER_GROUP members: two prepared count distributions.
    let (full, last) = gr.distributions(lambda);
    let size = |g: u32| (gr.k(g), if gr.is_last(g) { &last } else { &full });
    let ctr = |g: u32, block: u32| [c.id as u32, (c.id >> 32) as u32, GROUP_STREAM | g, block];
    if !(full.single_part() && last.single_part()) {
        // Coarse cells (more than 256 candidates per group): one stream per group.
        for g in g_lo..g_hi {
            let (k, d) = size(g);
            let mut rng = Stream::new(c.opts.seed, c.id, GROUP_STREAM | g);
            let n = rng.poisson_with(d);
            sink.count_candidates(n);
            for _ in 0..n {
                let block = rng.block();
                if let Some(m) = member(block, g * MEMBER_GROUP, k, wanted) {
                    candidate::<S>(&nodes.sample(c), sink, m, block, k, rho_hat, affine, &mut normal);
                }
            }
        }
        return;
    }
    // The same numbers as the streams above: block 0 of each group's stream gives its count
    // (word 0), blocks 1..=n its candidates.
    let n_groups = (g_hi - g_lo) as usize;
    let key = [c.opts.seed as u32, (c.opts.seed >> 32) as u32];
    if n_groups <= SCALAR_GROUPS {
        // A range of members in one or two groups (progressive batches): a few blocks per
        // cell, computed one by one.
        let mut counts = [0u32; SCALAR_GROUPS];
        let mut total = 0usize;
        for g in g_lo..g_hi {
            let n = size(g).1.draw_single(unit(philox4x32_10(ctr(g, 0), key)[0]));
            counts[(g - g_lo) as usize] = n as u32;
            total += n as usize;
        }
        sink.count_candidates(total as u64);
        if total < SCALAR_CANDIDATES {
            for g in g_lo..g_hi {
                let k = size(g).0;
                for j in 1..=counts[(g - g_lo) as usize] {
                    let block = philox4x32_10(ctr(g, j), key);
                    if let Some(m) = member(block, g * MEMBER_GROUP, k, wanted) {
                        candidate::<S>(&nodes.sample(c), sink, m, block, k, rho_hat, affine, &mut normal);
                    }
                }
            }
            return;
        }
        let mut all = std::mem::take(&mut sink.group_counts);
        all.clear();
        all.extend_from_slice(&counts[..n_groups]);
        candidates_in_lanes::<S>(c, nodes, sink, &all, total, g_lo, g_hi, lanes_max, rho_hat, affine, &mut normal);
        sink.group_counts = all;
        return;
    }
    // Many groups: all blocks of the cell at once (SIMD lanes).
    let mut lanes = std::mem::take(&mut sink.lanes);
    lanes.resize(n_groups);
    for g in g_lo..g_hi {
        lanes.set((g - g_lo) as usize, ctr(g, 0));
    }
    lanes.philox(c.opts.seed);
    sink.lanes = lanes;
    // counts[g] for g in g_lo..g_hi (the vector is indexed from g_lo).
    let mut counts = std::mem::take(&mut sink.group_counts);
    counts.resize(n_groups, 0);
    let mut total = 0usize;
    for g in g_lo..g_hi {
        let i = (g - g_lo) as usize;
        let n = size(g).1.draw_single(unit(sink.lanes.c[0][i]));
        counts[i] = n as u32;
        total += n as usize;
    }
    sink.count_candidates(total as u64);
    candidates_in_lanes::<S>(c, nodes, sink, &counts, total, g_lo, g_hi, lanes_max, rho_hat, affine, &mut normal);
    sink.group_counts = counts;
}

/// Groups drawn with scalar Philox (their counts), and candidates below which their blocks
/// are too (the SIMD lanes pay off from about 8 blocks).
pub(super) const SCALAR_GROUPS: usize = 2;
const SCALAR_CANDIDATES: usize = 8;

/// The candidates of groups `g_lo..g_hi` (`counts` each, `total` in all), their blocks
/// computed in SIMD lanes, at most `lanes_max` at a time (bounded scratch whatever the
/// repetition level).
#[allow(clippy::too_many_arguments)]
fn candidates_in_lanes<S: Shape>(
    c: &CellRef,
    nodes: &mut Nodes,
    sink: &mut Sink,
    counts: &[u32],
    mut total: usize,
    g_lo: u32,
    g_hi: u32,
    lanes_max: usize,
    rho_hat: f64,
    affine: bool,
    normal: &mut Normal,
) {
    let gr = Groups::new(c.opts);
    let wanted = c.opts.members;
    let ctr = |g: u32, block: u32| [c.id as u32, (c.id >> 32) as u32, GROUP_STREAM | g, block];
    let mut lanes = std::mem::take(&mut sink.lanes);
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
        if lanes::available::<S>(c.density) {
            // The group of each lane (the same replay), then the lanes' evaluation.
            let mut groups_of = std::mem::take(&mut sink.lane_groups);
            groups_of.clear();
            let (mut h, mut b) = (g0, j0);
            for _ in 0..n {
                while b == count(h) {
                    (h, b) = (h + 1, 0);
                }
                b += 1;
                groups_of.push(h);
            }
            if (0..n).any(|i| member(lanes.get(i), groups_of[i] * MEMBER_GROUP, gr.k(groups_of[i]), wanted).is_some()) {
                lanes::emit::<S>(c, nodes, sink, rho_hat, &lanes, &groups_of, 0..n, gr);
            }
            sink.lane_groups = groups_of;
            total -= n;
            continue;
        }
        // Replay the same (group, block) sequence for the candidates.
        let (mut h, mut b) = (g0, j0);
        for i in 0..n {
            while b == count(h) {
                (h, b) = (h + 1, 0);
            }
            b += 1;
            let (block, k) = (lanes.get(i), gr.k(h));
            if let Some(m) = member(block, h * MEMBER_GROUP, k, wanted) {
                candidate::<S>(&nodes.sample(c), sink, m, block, k, rho_hat, affine, normal);
            }
        }
        total -= n;
    }
    sink.lanes = lanes;
}

/// Most random blocks computed at once (16 bytes each, and their groups): sized by the L2
/// cache (`machine`).
fn lanes() -> usize {
    crate::machine::sampler_lanes()
}

/// The member of a candidate of the group whose first member is `first` (of `k`), if it is
/// one of `wanted`. Poisson splitting: each candidate of the group's process goes to one of
/// its k members uniformly (m = floor(a k / 2^32) of the block's word a), which gives k
/// independent Poisson processes of mean lambda.
#[inline(always)]
fn member(block: [u32; 4], first: u32, k: u32, wanted: super::MemberRange) -> Option<usize> {
    let m = first + ((block[0] as u64 * k as u64) >> 32) as u32;
    wanted.contains(m).then_some(m as usize)
}

/// One candidate of member `m` of a group of `k`, from its block.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn candidate<S: Shape>(c: &CellSample, sink: &mut Sink, m: usize, block: [u32; 4], k: u32, rho_hat: f64, affine: bool, normal: &mut Normal) {
    // The fraction of a k / 2^32 (see `member`) is uniform on a grid of k 2^-32 whatever
    // the member is: it serves as the acceptance number u (resolution at most 2^-28).
    let [a, b0, b1, b2] = block;
    let ak = a as u64 * k as u64;
    let u = unit(ak as u32);
    let xi = S::sample_majorant([unit(b0), unit(b1), unit(b2)]);
    // The shape functions at xi serve the scalar and, if kept, the position.
    let w = cell::shape_weights::<S>(xi);
    let s = if c.cell_field { c.s[0] } else { cell::combine_scalars::<S>(&w, c.s) };
    // Kept with probability rho / rho_hat (times |det J| / (J_max w) <= 1 in non-affine cells),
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
        Some(code) => {
            let p = cell::combine_points::<S>(&w, c.x);
            if !sink.clipped(c, p) {
                sink.push(m, p, s, code, c.colour::<S>(&w));
            }
        }
        None => {
            // One Jacobian serves the acceptance test and the normal.
            let (j, g) = cell::jacobian_and_local_gradient::<S>(c.x, c.s, xi);
            if !affine && bound * c.j_max * S::majorant_weight(xi) >= rho * det3(&j).abs() {
                return;
            }
            let p = cell::combine_points::<S>(&w, c.x);
            if sink.clipped(c, p) {
                return;
            }
            let code = if c.cell_field { NO_NORMAL } else { encode_normal(solve_rows(&j, g)) };
            sink.push(m, p, s, code, c.colour::<S>(&w));
        }
    }
}

mod lanes;

/// A cell's normal code: per particle (non-affine cells), or one for the whole cell (affine
/// cells, whose linear field has a constant gradient; cell fields have none), computed at
/// the first particle kept.
enum Normal {
    PerParticle,
    Constant(u32),
    Lazy,
}

impl Normal {
    /// In an affine cell det J is constant (no Jacobian factor in the acceptance) and the
    /// gradient of a linear field is constant: its normal is encoded once, at the first
    /// particle kept (most cells of a fine mesh keep none for a given member range).
    fn of<S: Shape>(cell_field: bool) -> Self {
        if S::TYPE != crate::CellType::Tetra {
            Normal::PerParticle
        } else if cell_field {
            Normal::Constant(NO_NORMAL)
        } else {
            Normal::Lazy
        }
    }
}

#[cfg(test)]
mod tests;
