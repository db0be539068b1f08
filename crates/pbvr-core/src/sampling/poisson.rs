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
    sample_in::<S>(c, nodes, sink, LANES)
}

/// Cells sampled together by [`sample_cells`].
const BATCH_CELLS: usize = 512;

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
/// [`BATCH_CELLS`] cells, then the candidate blocks of as many cells as [`LANES`] holds, are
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
        positions.extend(all.by_ref().take(BATCH_CELLS));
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
        if total as usize > LANES / 4 {
            p.kind = Kind::Alone;
        } else {
            sink.count_candidates(total as u64);
        }
    }
    // 3. Candidate blocks of consecutive cells in windows of at most LANES, then each cell's
    //    candidates in order.
    let mut first = 0usize;
    while first < plans.len() {
        if plans[first].kind == Kind::Alone {
            let p = &plans[first];
            let cell = CellRef { id: p.id, j_max: p.j_max, lo: p.lo, hi: p.hi, cell_field: super::no_gradient(mesh, p.lo, p.hi), density, opts, clip: p.clip };
            nodes.reset(p.cell);
            crate::with_shape!(p.ty, S => sample_in::<S>(&cell, nodes, sink, LANES));
            first += 1;
            continue;
        }
        // The window: Fine cells from `first` whose candidates fit.
        let mut end = first;
        let mut n = 0usize;
        while end < plans.len() && plans[end].kind == Kind::Fine && n + plans[end].candidates as usize <= LANES {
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

/// Most random blocks computed at once for one cell (16 bytes each).
const LANES: usize = 4096;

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

/// The candidates of every cell type, eight at a time in SIMD lanes: the acceptance test
/// ([`candidate`]'s numbers, in the same IEEE operations and order: the same particles) in
/// 512-bit f64 vectors, then the accepted ones placed and pushed in order. A candidate is
/// short enough that its scalar evaluation (unit numbers, the local point, the shape
/// functions, the interpolated scalar, the density table and, for a non-affine cell, its
/// Jacobian) was most of a pass at the usual 1-20 particles a cell. Only on CPUs with
/// AVX-512 (the scalar path elsewhere, and the reference the tests compare with).
mod lanes {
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
}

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
        let mesh = crate::Mesh::new(&x, &[10], &[0, 4], &[0, 1, 2, 3], &[77], crate::Field::Point(&s)).unwrap();
        let (lo, hi) = <crate::cell::Tetra as Shape>::scalar_bounds(&s);
        let cell = CellRef { id: 77, j_max, lo, hi, cell_field: false, density: &density, opts: &opts, clip: crate::sampling::CellClip::Inside };
        let lambda = density.max_over(0.0, 1.0) * j_max * <crate::cell::Tetra as Shape>::REFERENCE_VOLUME;
        assert!(Poisson::new(lambda * MEMBER_GROUP as f64).single_part(), "lambda {lambda}");
        let run = |lanes_max: usize| {
            let mut sink = Sink::new(opts.members, false);
            let mut nodes = Nodes::new(&mesh);
            nodes.reset(0);
            sample_in::<crate::cell::Tetra>(&cell, &mut nodes, &mut sink, lanes_max);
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
        assert_eq!(run(1), (whole.clone(), candidates));
        // The scalar candidates give the same particles as the SIMD lanes of tetrahedra.
        lanes::SCALAR_ONLY.with(|f| f.set(true));
        let scalar = (run(LANES), run(7));
        lanes::SCALAR_ONLY.with(|f| f.set(false));
        assert_eq!(scalar.0, (whole.clone(), candidates));
        assert_eq!(scalar.1, (whole, candidates));
    }

    /// The SIMD acceptance tests of tetrahedra and hexahedra keep exactly the candidates of
    /// the scalar definition, with the same member, local point, scalar (and Jacobian and
    /// gradient) bits: random blocks, full and partial groups, member ranges, node scalars
    /// inside, outside and at the ends of the table's range, infinite and NaN ones, a cell
    /// field, and warped and inverted hexahedra (the Jacobian test).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_lanes_cube_root_is_the_scalar_one() {
        if crate::simd::level() != crate::simd::Level::Avx512 {
            return; // the lanes are not used on this CPU
        }
        let mut rng = crate::random::Stream::new(6, 6, 6);
        let mut values: Vec<f64> = (0..4000).map(|_| crate::random::unit(rng.next_u32())).collect();
        values.extend([0.5 / 4_294_967_296.0, 1.0 - 0.5 / 4_294_967_296.0, 0.125, 0.25, 0.5, 1e-300, 1e300]);
        values.extend((-40..0).flat_map(|k| {
            let p = 2f64.powi(k);
            [p, p * (1.0 + f64::EPSILON), p * (1.0 - f64::EPSILON / 2.0)]
        }));
        for chunk in values.chunks(8) {
            let mut v = [chunk[0]; 8];
            v[..chunk.len()].copy_from_slice(chunk);
            let mut out = [0.0f64; 8];
            // SAFETY: the CPU has AVX-512 (checked above).
            unsafe {
                use std::arch::x86_64::*;
                _mm512_storeu_pd(out.as_mut_ptr(), lanes::avx512_cube_root(_mm512_loadu_pd(v.as_ptr())));
            }
            for (a, b) in v.iter().zip(out) {
                assert_eq!(crate::cell::pyramid::cube_root(*a).to_bits(), b.to_bits(), "cube root of {a:e}");
            }
        }
    }

    /// The lanes' normal codes against `encode_normal(solve_rows(J, g))` where random
    /// gradients seldom go: near -z (the code that rounds to 0, kept apart from NO_NORMAL),
    /// the axes, zero, signed zeros, NaN and infinite gradients, singular and non-finite
    /// Jacobians, tiny and huge magnitudes, half-way roundings.
    #[test]
    fn the_lanes_normal_codes_are_the_scalar_ones() {
        if crate::simd::level() != crate::simd::Level::Avx512 {
            return; // the lanes are not used on this CPU
        }
        let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let skew = [[2.0, 0.3, -0.1], [0.2, 1.5, 0.4], [-0.3, 0.1, 0.9]];
        let singular = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 0.0]];
        let infinite = [[f64::INFINITY, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let h = 0.5 / 65535.0; // a half-way point of the 16-bit grid
        let gradients = [
            [-1e-7, -1e-7, -1.0], [-1e-9, -2e-9, -3.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0],
            [0.0, 0.0, 0.0], [-0.0, -0.0, -0.0], [f64::NAN, 0.0, 1.0], [f64::INFINITY, 1.0, 0.0], [1e-300, 2e-300, -1e-300],
            [1e300, -1e300, 1e300], [h, 0.0, 1.0 - h], [-h, h, -(1.0 - 2.0 * h)], [0.3, -0.2, -0.5], [-0.0, 0.5, -0.5],
        ];
        let mut cases: Vec<(crate::geometry::Mat3, [f64; 3])> = Vec::new();
        for m in [id, skew, singular, infinite] {
            for g in gradients {
                cases.push((m, g));
            }
        }
        for chunk in cases.chunks(8) {
            let mut jm = [id; 8];
            let mut g = [[0.0; 3]; 8];
            for (l, (m, b)) in chunk.iter().enumerate() {
                jm[l] = *m;
                g[l] = *b;
            }
            // SAFETY: the CPU has AVX-512 (checked above).
            let got = unsafe { lanes::avx512_normal_codes(&jm, &g) };
            for l in 0..chunk.len() {
                assert_eq!(got[l], encode_normal(solve_rows(&jm[l], g[l])), "J {:?}, g {:?}", jm[l], g[l]);
            }
        }
        assert_eq!(encode_normal(solve_rows(&id, [-1e-7, -1e-7, -1.0])), 0xFFFF_FFFF, "the case that rounds to code 0");
    }

    #[test]
    fn lanes_equal_the_scalar_test() {
        if crate::simd::level() != crate::simd::Level::Avx512 {
            return; // the lanes are not used on this CPU
        }
        let tet = [[0.0, 0.0, 0.0], [1.0, 0.1, 0.0], [0.2, 1.0, 0.1], [0.1, 0.3, 1.2]];
        let opacity: Vec<f32> = (0..64).map(|i| (0.9 * ((i as f32) * 0.37).sin().abs()).min(0.95)).collect();
        let density = DensityFunction::new(&opacity, -1.0, 2.0, 0.08, 0.5).unwrap();
        let mut rng = crate::random::Stream::new(4, 4, 4);
        let mut checked = [[0usize; 2]; 6];
        let mut normals = [0usize; 2];
        let special = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -1.0, 2.0, -0.0, 0.0, 1e300];
        for trial in 0..3000 {
            // 0: tetrahedron, 1: hexahedron, 2: quadratic tetrahedron, 3: wedge, 4: pyramid,
            // 5: quadratic hexahedron.
            let kind = trial % 6;
            let n = [4, 8, 10, 6, 5, 20][kind];
            // A unit cube with its nodes moved (strongly in some trials: folded cells).
            let warp = [0.05, 0.3, 0.9][trial % 3];
            let hex: Vec<[f64; 3]> = crate::cell::hexahedron::NODES.iter().map(|c| [c[0] + warp * (rng.uniform() - 0.5), c[1] + warp * (rng.uniform() - 0.5), c[2] + warp * (rng.uniform() - 0.5)]).collect();
            let qtet: Vec<[f64; 3]> = crate::cell::quadratic_tetra::NODES.iter().map(|c| [c[0] + 0.3 * warp * (rng.uniform() - 0.5), c[1] + 0.3 * warp * (rng.uniform() - 0.5), c[2] + 0.3 * warp * (rng.uniform() - 0.5)]).collect();
            let moved = |nodes: &[[f64; 3]], rng: &mut crate::random::Stream| -> Vec<[f64; 3]> {
                nodes.iter().map(|c| [0, 1, 2].map(|k| c[k] + 0.5 * warp * (rng.uniform() - 0.5))).collect()
            };
            let wedge = moved(&crate::cell::wedge::NODES, &mut rng);
            let pyramid = moved(&crate::cell::pyramid::NODES, &mut rng);
            let qhex = moved(&crate::cell::quadratic_hexahedron::NODES, &mut rng);
            let x: &[[f64; 3]] = [&tet[..], &hex[..], &qtet[..], &wedge[..], &pyramid[..], &qhex[..]][kind];
            let mut s = [0.0f64; 20];
            for v in &mut s[..n] {
                *v = if rng.uniform() < 0.1 { special[(rng.uniform() * 8.0) as usize % 8] } else { rng.uniform() * 4.0 - 1.5 };
            }
            let cell_field = trial % 5 == 0;
            let (reps, lo, hi) = [(144u32, 0u32, 144u32), (144, 17, 40), (20, 16, 20), (7, 0, 7)][(trial / 6) % 4];
            let opts = SamplingOptions::new(Sampler::Poisson, reps, 5).with_members(lo..hi);
            use crate::cell::{validity_and_det_j_bound as bound, Hexahedron, Pyramid, QuadraticHexahedron, QuadraticTetra, Tetra, Wedge};
            let j_max = match kind {
                1 => bound::<Hexahedron>(x).1,
                2 => bound::<QuadraticTetra>(x).1,
                3 => bound::<Wedge>(x).1,
                4 => bound::<Pyramid>(x).1,
                5 => bound::<QuadraticHexahedron>(x).1,
                _ => 1.0,
            }
            .max(1e-3);
            let cs = CellSample { x, s: &s[..n], cell_field, id: 1, j_max, density: &density, opts: &opts, clip: crate::sampling::CellClip::Inside, colour: None };
            let groups = Groups::new(&opts);
            let mut step = lanes::Step { count: groups.count, last_k: groups.last_k, ..Default::default() };
            for j in 0..8 {
                for w in 0..4 {
                    step.words[w][j] = rng.next_u32();
                }
                step.groups[j] = groups.lo + (rng.next_u32() % (groups.hi - groups.lo));
            }
            // Some points on the faces, edges and corners of the reference cell.
            if trial % 7 < 2 {
                step.words[1] = [0, u32::MAX, 0, 7, 7, u32::MAX, 1 << 31, 0];
                step.words[2] = [0, u32::MAX, u32::MAX, 7, 8, 0, 1 << 31, 0];
            }
            let rho_hat = density.max_over(-1.0, 2.0) * [1.0, 0.5, 0.05][trial % 3];
            let mut kept = lanes::Kept::default();
            // SAFETY: the CPU has the features (checked above).
            unsafe {
                match kind {
                    1 => lanes::accept_mapped_avx512::<Hexahedron>(&cs, rho_hat, opts.members, &step, &mut kept),
                    2 => lanes::accept_mapped_avx512::<QuadraticTetra>(&cs, rho_hat, opts.members, &step, &mut kept),
                    3 => lanes::accept_mapped_avx512::<Wedge>(&cs, rho_hat, opts.members, &step, &mut kept),
                    4 => lanes::accept_mapped_avx512::<Pyramid>(&cs, rho_hat, opts.members, &step, &mut kept),
                    5 => lanes::accept_mapped_avx512::<QuadraticHexahedron>(&cs, rho_hat, opts.members, &step, &mut kept),
                    _ => lanes::accept_tetra_avx512(&cs, rho_hat, opts.members, &step, &mut kept),
                }
            };
            for j in 0..8 {
                let (r, w) = (rho_hat, opts.members);
                let want = match kind {
                    1 => lanes::accept_lane::<Hexahedron>(&cs, r, w, &step, j),
                    2 => lanes::accept_lane::<QuadraticTetra>(&cs, r, w, &step, j),
                    3 => lanes::accept_lane::<Wedge>(&cs, r, w, &step, j),
                    4 => lanes::accept_lane::<Pyramid>(&cs, r, w, &step, j),
                    5 => lanes::accept_lane::<QuadraticHexahedron>(&cs, r, w, &step, j),
                    _ => lanes::accept_lane::<Tetra>(&cs, r, w, &step, j),
                };
                let got = (kept.mask >> j & 1 == 1).then(|| {
                    let jg = (kind > 0).then(|| {
                        let r = |a: usize| [kept.j[3 * a][j], kept.j[3 * a + 1][j], kept.j[3 * a + 2][j]];
                        ([r(0), r(1), r(2)], [kept.g[0][j], kept.g[1][j], kept.g[2][j]])
                    });
                    (kept.member[j], [kept.xi[0][j], kept.xi[1][j], kept.xi[2][j]], kept.s[j], jg)
                });
                type Lane = Option<(u32, [f64; 3], f64, Option<(crate::geometry::Mat3, [f64; 3])>)>;
                // Bits, with every NaN as one: NaN payloads are not reproducible across
                // operand orders (and a NaN gradient encodes no normal on either path).
                let b = |x: f64| if x.is_nan() { f64::NAN.to_bits() } else { x.to_bits() };
                let bits = |v: Lane| v.map(|(m, xi, s, jg)| (m, xi.map(b), b(s), jg.map(|(jm, g)| (jm.map(|r| r.map(b)), g.map(b)))));
                assert_eq!(bits(got), bits(want), "trial {trial} lane {j}: scalars {s:?}");
                // A kept lane of a non-affine cell: its position and normal code as placing
                // it from the scalar definitions gives them.
                if let (Some((_, xi, _, None)), 0) = (want, kind) {
                    let p = crate::cell::combine_points::<Tetra>(&crate::cell::shape_weights::<Tetra>(xi), x);
                    assert_eq!([kept.p[0][j], kept.p[1][j], kept.p[2][j]].map(f64::to_bits), p.map(f64::to_bits), "trial {trial} lane {j}: position");
                }
                if let (Some((_, xi, _, Some((jm, g)))), true) = (want, kind > 0) {
                    let w = match kind {
                        1 => crate::cell::shape_weights::<Hexahedron>(xi),
                        2 => crate::cell::shape_weights::<QuadraticTetra>(xi),
                        3 => crate::cell::shape_weights::<Wedge>(xi),
                        4 => crate::cell::shape_weights::<Pyramid>(xi),
                        _ => crate::cell::shape_weights::<QuadraticHexahedron>(xi),
                    };
                    let p = match kind {
                        1 => crate::cell::combine_points::<Hexahedron>(&w, x),
                        2 => crate::cell::combine_points::<QuadraticTetra>(&w, x),
                        3 => crate::cell::combine_points::<Wedge>(&w, x),
                        4 => crate::cell::combine_points::<Pyramid>(&w, x),
                        _ => crate::cell::combine_points::<QuadraticHexahedron>(&w, x),
                    };
                    let code = if cell_field { NO_NORMAL } else { encode_normal(solve_rows(&jm, g)) };
                    assert_eq!([kept.p[0][j], kept.p[1][j], kept.p[2][j]].map(f64::to_bits), p.map(f64::to_bits), "trial {trial} lane {j}: position");
                    assert_eq!(kept.normal[j], code, "trial {trial} lane {j}: normal code");
                    normals[usize::from(code != NO_NORMAL)] += 1;
                }
                checked[kind][usize::from(want.is_some())] += 1;
            }
        }
        for c in checked {
            assert!(c[0] > 200 && c[1] > 200, "kept / rejected lanes: {checked:?}");
        }
        assert!(normals[0] > 100 && normals[1] > 1000, "kept lanes without / with a normal: {normals:?}");
    }

    /// Whole passes over meshes of tetrahedra and of warped hexahedra (the batched path of
    /// many groups, member ranges, a colour field) give the same particles with the SIMD
    /// lanes as without.
    #[test]
    fn lanes_change_no_particle_of_a_pass() {
        for kind in 0..6 {
            pass_with_and_without_lanes(kind);
        }
    }

    /// `kind`: 0 tetrahedra, 1 hexahedra, 2 quadratic tetrahedra, and scattered moved copies
    /// of the reference wedge (3), pyramid (4) and quadratic hexahedron (5).
    fn pass_with_and_without_lanes(kind: usize) {
        let hexa = kind == 1;
        let mut rng = crate::random::Stream::new(8, 8, 8);
        let (mut points, mut connectivity, mut types) = (Vec::new(), Vec::new(), Vec::new());
        if kind >= 3 {
            let (nodes, vtk): (&[[f64; 3]], u8) = match kind {
                3 => (&crate::cell::wedge::NODES, 13),
                4 => (&crate::cell::pyramid::NODES, 14),
                _ => (&crate::cell::quadratic_hexahedron::NODES, 25),
            };
            for _ in 0..150 {
                let at = [rng.uniform(), rng.uniform(), rng.uniform()];
                for c in nodes {
                    connectivity.push(points.len() as i64);
                    points.push([0, 1, 2].map(|k| at[k] + 0.15 * c[k] + 0.01 * (rng.uniform() - 0.5)));
                }
                types.push(vtk);
            }
        } else if hexa {
            let q = 7usize; // nodes per side of a warped grid of 6^3 hexahedra
            for k in 0..q {
                for j in 0..q {
                    for i in 0..q {
                        let h = 1.0 / (q - 1) as f64;
                        points.push([(i as f64 + 0.3 * (rng.uniform() - 0.5)) * h, (j as f64 + 0.3 * (rng.uniform() - 0.5)) * h, (k as f64 + 0.3 * (rng.uniform() - 0.5)) * h]);
                    }
                }
            }
            let at = |i: usize, j: usize, k: usize| ((k * q + j) * q + i) as i64;
            for k in 0..q - 1 {
                for j in 0..q - 1 {
                    for i in 0..q - 1 {
                        connectivity.extend([at(i, j, k), at(i + 1, j, k), at(i + 1, j + 1, k), at(i, j + 1, k), at(i, j, k + 1), at(i + 1, j, k + 1), at(i + 1, j + 1, k + 1), at(i, j + 1, k + 1)]);
                        types.push(12u8);
                    }
                }
            }
        } else {
            points = (0..60).map(|_| [rng.uniform(), rng.uniform(), rng.uniform()]).collect();
            for c in 0..300 {
                let base = (c * 7) % 56;
                let corners = [base, base + 1, base + 2, base + 3];
                connectivity.extend(corners.map(|v| v as i64));
                if kind == 2 {
                    // Edge midpoints of this cell, moved a little: a curved cell.
                    for (a, b) in crate::cell::quadratic_tetra::EDGES {
                        let (p, q) = (points[corners[a]], points[corners[b]]);
                        connectivity.push(points.len() as i64);
                        points.push([0, 1, 2].map(|k| 0.5 * (p[k] + q[k]) + 0.01 * (rng.uniform() - 0.5)));
                    }
                }
                types.push(if kind == 2 { 24u8 } else { 10u8 });
            }
        }
        let s: Vec<f64> = points.iter().map(|p| p[0] + 0.5 * p[1] * p[2]).collect();
        let n = types.len();
        let per = [4, 8, 10, 6, 5, 20][kind];
        let offsets: Vec<i64> = (0..=n as i64).map(|c| per * c).collect();
        let ids: Vec<u64> = (0..n as u64).map(|c| 1000 + c).collect();
        let mesh = crate::Mesh::new(&points, &types, &offsets, &connectivity, &ids, crate::Field::Point(&s)).unwrap();
        let mesh = mesh.with_colour(crate::Field::Point(&s)).unwrap();
        let table = crate::CellTable::new(&mesh);
        let bounds = table.scalar_bounds(&mesh).unwrap();
        let opacity: Vec<f32> = (0..64).map(|i| 0.02 + 0.3 * i as f32 / 63.0).collect();
        let density = DensityFunction::new(&opacity, 0.0, 1.5, [0.03, 0.05, 0.03, 0.03, 0.03, 0.03][kind], 0.05).unwrap();
        let all = [0..table.n_cells() as u32];
        let mut compared = 0;
        for (reps, range) in [(144u32, 0..144u32), (144, 20..70), (50, 0..50)] {
            let opts = SamplingOptions::new(Sampler::Poisson, reps, 3).with_members(range);
            let run = |scalar: bool| {
                lanes::SCALAR_ONLY.with(|f| f.set(scalar));
                let sink = crate::sampling::sample_chunk(&mesh, &table, &bounds, &all, &density, &opts);
                lanes::SCALAR_ONLY.with(|f| f.set(false));
                let bits: Vec<_> = sink.particles.iter().zip(&sink.members).map(|(p, &m)| (p.position.map(f32::to_bits), p.scalar.to_bits(), p.normal, m)).collect();
                (bits, sink.colours.clone().map(|c| c.iter().map(|v| v.to_bits()).collect::<Vec<_>>()), sink.stats.particles)
            };
            let (simd, scalar) = (run(false), run(true));
            assert!(simd.0.len() > 1000, "{} particles", simd.0.len());
            assert!(simd == scalar, "cell kind {kind}, members {reps}: the lanes changed the particles");
            compared += simd.0.len();
        }
        assert!(compared > 5000);
    }
}
