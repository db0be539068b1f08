//! Per-cell particle generation for every ensemble member.
//!
//! Each cell is sampled independently, in any order, from the random stream keyed by
//! `(seed, global cell id, member)`. Cells are processed in fixed chunks on the thread pool;
//! the output of each member is concatenated in chunk order, so the particle set depends on
//! neither the thread count nor the scheduling.
//!
//! Samplers (docs/CONVENTIONS.md, "Sampling"):
//! - [`Sampler::Poisson`] (default, exact): thinning of a homogeneous Poisson process of bound
//!   density; an exact inhomogeneous Poisson process of density rho(S(x)) in world space.
//! - [`Sampler::Metropolis`]: the paper's Algorithms 1 and 2 (count from the centroid density,
//!   an independent-proposal chain in local coordinates emitting accepted moves only). Biased.
//! - [`Sampler::Uniform`]: the paper's comparison: same count, uniform local positions.
//!
//! Every sampler honours the options' clip region ([`clipping`]: cells wholly outside are
//! skipped, particles outside dropped; the rest of the set unchanged) and, when the mesh has a
//! colour field, gives each particle its colour value (the colour field at the particle's
//! local coordinates: shape functions for a point field, the cell's value for a cell field),
//! evaluated for the particles kept only. The normals stay those of the density's field: the
//! particles' density, hence the structures one sees, follow that field, and shading shows
//! their shape.

pub mod clipping;
pub mod index;
mod metropolis;
mod poisson;
pub mod reuse;
mod table;
mod uniform;

pub use clipping::{ClipPlanes, MAX_CLIP_PLANES};
pub use index::IntervalIndex;
pub use poisson::MEMBER_GROUP;
pub use table::{CellTable, ScalarBounds};

use rayon::prelude::*;

use crate::cell::{self, Shape, Validity, MAX_NODES};
use crate::clip::ClipRegion;
use clipping::CellClip;
use crate::density::DensityFunction;
use crate::error::{Error, Result};
use crate::geometry::Vec3;
use crate::mesh::Mesh;
use crate::particles::{encode_normal, ParticleSet};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sampler {
    Poisson,
    Metropolis,
    Uniform,
}

impl std::str::FromStr for Sampler {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "poisson" => Ok(Sampler::Poisson),
            "metropolis" => Ok(Sampler::Metropolis),
            "uniform" => Ok(Sampler::Uniform),
            _ => Err(Error::Invalid(format!("unknown sampler {s:?}: use poisson, metropolis or uniform"))),
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub struct SamplingOptions {
    pub sampler: Sampler,
    /// Number of ensemble members L_R.
    pub repetitions: u32,
    pub seed: u64,
    /// The members to generate, `start..end` of the `repetitions`-member ensemble: exactly
    /// the particles those members have in the whole ensemble, in the same order.
    pub members: MemberRange,
    /// Sample `poisson` cell by cell instead of in batches of cells (the same particles; the
    /// simpler form, kept as a check on the batched one).
    pub unbatched: bool,
    /// Visit every cell instead of the cells the interval index selects (the same particles;
    /// kept as a check on the index).
    pub unindexed: bool,
    /// The clip region (empty: none): particles outside it are not emitted ([`clipping`]).
    pub clip: ClipPlanes,
}

/// Members `start..end` (half open) of an ensemble.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemberRange {
    pub start: u32,
    pub end: u32,
}

impl MemberRange {
    pub fn len(&self) -> usize {
        (self.end - self.start) as usize
    }
    pub fn is_empty(&self) -> bool {
        self.end <= self.start
    }
    pub fn contains(&self, m: u32) -> bool {
        self.start <= m && m < self.end
    }
}

impl SamplingOptions {
    /// Every member of an ensemble of `repetitions`.
    pub fn new(sampler: Sampler, repetitions: u32, seed: u64) -> Self {
        SamplingOptions {
            sampler,
            repetitions,
            seed,
            members: MemberRange { start: 0, end: repetitions },
            unbatched: false,
            unindexed: false,
            clip: ClipPlanes::default(),
        }
    }

    /// These options restricted to `region` (at most [`MAX_CLIP_PLANES`] planes).
    pub fn with_clip(self, region: &ClipRegion) -> Result<Self> {
        Ok(SamplingOptions { clip: ClipPlanes::new(region)?, ..self })
    }

    /// Only members `members` of the ensemble.
    pub fn with_members(self, members: std::ops::Range<u32>) -> Self {
        SamplingOptions { members: MemberRange { start: members.start, end: members.end }, ..self }
    }
}

/// What sampling did, for `--stats` and warnings.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SamplingStats {
    pub cells: u64,
    pub degenerate: u64,
    pub inverted: u64,
    /// Poisson candidates drawn (accepted or not), or Metropolis proposals.
    pub candidates: u64,
    pub particles: u64,
    /// Metropolis chains stopped at their proposal limit before reaching their count.
    pub truncated_chains: u64,
    /// Cells the pass visited: those the interval index selected (or every cell).
    pub visited: u64,
    /// Valid cells of the pass wholly outside the clip region (skipped before any draw).
    pub clipped_cells: u64,
    /// Particles drawn in cells that straddle the clip region and dropped as outside it.
    pub clipped_particles: u64,
}

impl SamplingStats {
    fn merge(mut self, o: &SamplingStats) -> Self {
        self.cells += o.cells;
        self.degenerate += o.degenerate;
        self.inverted += o.inverted;
        self.candidates += o.candidates;
        self.particles += o.particles;
        self.truncated_chains += o.truncated_chains;
        self.visited += o.visited;
        self.clipped_cells += o.clipped_cells;
        self.clipped_particles += o.clipped_particles;
        self
    }
}

/// One particle as the samplers emit it (the set stores these fields as separate arrays).
#[derive(Clone, Copy, Debug)]
struct Particle {
    position: [f32; 3],
    scalar: f32,
    normal: u32,
}

/// The gathered nodes of one cell and its sampling context.
pub(crate) struct CellSample<'a> {
    pub x: &'a [Vec3],
    pub s: &'a [f64],
    pub cell_field: bool,
    pub id: u64,
    /// An upper bound of |det J| over the cell (computed with its validity check).
    pub j_max: f64,
    pub density: &'a DensityFunction,
    pub opts: &'a SamplingOptions,
    /// The cell against the clip region (never `Outside`: those are skipped).
    pub clip: CellClip,
    /// The colour field at the nodes, and whether it is a cell field (`None`: no colour).
    pub colour: Option<(&'a [f64], bool)>,
}

impl CellSample<'_> {
    /// The colour value at shape function values `w` (0 without a colour field).
    #[inline]
    pub(crate) fn colour<S: Shape>(&self, w: &[f64; MAX_NODES]) -> f64 {
        match self.colour {
            None => 0.0,
            Some((v, true)) => v[0],
            Some((v, false)) => cell::combine_scalars::<S>(w, v),
        }
    }
}

/// A cell as the samplers first see it: its id, validity bound and scalar bounds (from the
/// cell table), its nodes not yet read.
pub(crate) struct CellRef<'a> {
    pub id: u64,
    pub j_max: f64,
    pub lo: f64,
    pub hi: f64,
    pub cell_field: bool,
    pub density: &'a DensityFunction,
    pub opts: &'a SamplingOptions,
    pub clip: CellClip,
}

/// Whether a cell's field has no gradient, so that its particles have no normal and its
/// scalar is its nodes' one value (docs/CONVENTIONS.md item 7): a cell field, or a point field
/// whose bounds over the cell are one value (a constant cell: the interpolation is then that
/// value everywhere, and the gradient zero, which rounding would otherwise leave at about
/// 1e-16 times the value, a random normal).
#[inline]
pub(crate) fn no_gradient(mesh: &Mesh, lo: f64, hi: f64) -> bool {
    mesh.is_cell_field() || lo == hi
}

/// The nodes of the current cell, gathered from the mesh at the first need (a cell without a
/// candidate of a member being sampled is never read).
pub(crate) struct Nodes<'m> {
    mesh: &'m Mesh<'m>,
    cell: usize,
    /// Nodes gathered (0: not yet).
    n: usize,
    x: [Vec3; MAX_NODES],
    s: [f64; MAX_NODES],
    /// The colour field's values at the nodes (gathered with them, if the mesh has one).
    colour: [f64; MAX_NODES],
}

impl<'m> Nodes<'m> {
    fn new(mesh: &'m Mesh<'m>) -> Self {
        Nodes { mesh, cell: 0, n: 0, x: [[0.0; 3]; MAX_NODES], s: [0.0; MAX_NODES], colour: [0.0; MAX_NODES] }
    }

    fn reset(&mut self, cell: usize) {
        self.cell = cell;
        self.n = 0;
    }

    /// The cell with its nodes (gathered now if not yet).
    #[inline]
    pub(crate) fn sample<'a>(&'a mut self, c: &CellRef<'a>) -> CellSample<'a> {
        if self.n == 0 {
            self.n = self.mesh.gather(self.cell, &mut self.x, &mut self.s);
            if self.mesh.colour.is_some() {
                self.mesh.gather_colour(self.cell, &mut self.colour);
            }
        }
        let colour = self.mesh.colour.map(|f| (&self.colour[..self.n], matches!(f, crate::mesh::Field::Cell(_))));
        CellSample {
            x: &self.x[..self.n],
            s: &self.s[..self.n],
            cell_field: c.cell_field,
            id: c.id,
            j_max: c.j_max,
            density: c.density,
            opts: c.opts,
            clip: c.clip,
            colour,
        }
    }
}

/// Where a chunk's particles go: one buffer in emission order, with each particle's member
/// (relative to the first member sampled) and the count per member (the final arrays are
/// grouped by member: see [`sample`]).
pub(crate) struct Sink {
    particles: Vec<Particle>,
    /// The particles' colour values (with a colour field).
    colours: Option<Vec<f32>>,
    members: Vec<u32>,
    counts: Vec<u32>,
    first: usize,
    stats: SamplingStats,
    /// Scratch of the poisson sampler's random blocks.
    pub(crate) lanes: crate::random::Lanes,
    pub(crate) group_counts: Vec<u32>,
    /// The group of each of those blocks (the SIMD evaluation of the candidates).
    pub(crate) lane_groups: Vec<u32>,
    /// Scratch of the poisson sampler's batches of cells.
    pub(crate) batch: poisson::Batch,
}

/// The buffers of finished sinks, kept for the next pass: a pass writes every particle into
/// a sink before the member-ordered arrays, and fresh buffers would cost a page fault and a
/// page clear per page, plus the copies of their doublings, on every pass (about a tenth of
/// a warm pass). At most [`SINK_POOL_BYTES`] are kept.
static SINK_POOL: std::sync::Mutex<Vec<(Vec<Particle>, Vec<u32>)>> = std::sync::Mutex::new(Vec::new());
const SINK_POOL_BYTES: usize = 512 << 20;

/// Bytes a pooled pair of buffers holds.
fn pooled_bytes(p: &(Vec<Particle>, Vec<u32>)) -> usize {
    p.0.capacity() * std::mem::size_of::<Particle>() + p.1.capacity() * std::mem::size_of::<u32>()
}

fn pooled_buffers() -> (Vec<Particle>, Vec<u32>) {
    let mut pool = SINK_POOL.lock().unwrap_or_else(|e| e.into_inner());
    pool.pop().unwrap_or_default()
}

/// Return the buffers of `sinks` to the pool, as far as it has room.
fn recycle(sinks: Vec<Sink>) {
    let mut pool = SINK_POOL.lock().unwrap_or_else(|e| e.into_inner());
    let mut held: usize = pool.iter().map(pooled_bytes).sum();
    for sink in sinks {
        let (mut particles, mut members) = (sink.particles, sink.members);
        particles.clear();
        members.clear();
        let pair = (particles, members);
        if held + pooled_bytes(&pair) <= SINK_POOL_BYTES {
            held += pooled_bytes(&pair);
            pool.push(pair);
        }
    }
}

impl Sink {
    /// Free the sampler's scratch once the chunk is sampled: the sinks of a pass wait for the
    /// gather together, and a batch's count lanes grow with the member groups (cells of a
    /// batch times groups, 20 bytes each): the built-in sample at 80,000 members peaked at
    /// 1.03 GB with them kept, 0.17 GB without (12 against 1.3 KB a member).
    fn drop_scratch(&mut self) {
        self.lanes = Default::default();
        self.group_counts = Vec::new();
        self.lane_groups = Vec::new();
        self.batch = Default::default();
    }

    fn new(members: MemberRange, colour: bool) -> Self {
        let (particles, member_of) = pooled_buffers();
        Sink {
            particles,
            colours: colour.then(Vec::new),
            members: member_of,
            counts: vec![0; members.len()],
            first: members.start as usize,
            stats: SamplingStats::default(),
            lanes: Default::default(),
            group_counts: Vec::new(),
            lane_groups: Vec::new(),
            batch: Default::default(),
        }
    }

    /// Emit the particle at local `xi` of the cell for member `m`, unless the clip region
    /// drops it.
    #[inline]
    pub(crate) fn emit<S: Shape>(&mut self, c: &CellSample, m: usize, xi: Vec3, scalar: f64) {
        let w = cell::shape_weights::<S>(xi);
        let p = cell::combine_points::<S>(&w, c.x);
        if self.clipped(c, p) {
            return;
        }
        let normal = if c.cell_field { 0 } else { encode_normal(cell::world_gradient::<S>(c.x, c.s, xi)) };
        self.push(m, p, scalar, normal, c.colour::<S>(&w));
    }

    /// [`Sink::emit`] with the cell's normal code kept in `normal` for affine cells
    /// (tetrahedra: a linear field's gradient is constant, so it is encoded once, at the
    /// centroid, as the Poisson sampler does; other types compute it per particle).
    #[inline]
    pub(crate) fn emit_cached<S: Shape>(&mut self, c: &CellSample, m: usize, xi: Vec3, scalar: f64, normal: &mut Option<u32>) {
        if S::TYPE != crate::CellType::Tetra {
            return self.emit::<S>(c, m, xi, scalar);
        }
        let w = cell::shape_weights::<S>(xi);
        let p = cell::combine_points::<S>(&w, c.x);
        if self.clipped(c, p) {
            return;
        }
        let code = *normal.get_or_insert_with(|| if c.cell_field { 0 } else { encode_normal(cell::world_gradient::<S>(c.x, c.s, S::centroid())) });
        self.push(m, p, scalar, code, c.colour::<S>(&w));
    }

    /// Whether the clip region drops the particle at world position `p` (f64, before
    /// rounding) of cell `c`; counted if so.
    #[inline]
    pub(crate) fn clipped(&mut self, c: &CellSample, p: Vec3) -> bool {
        if c.clip == CellClip::Straddles && !c.opts.clip.contains(p) {
            self.stats.clipped_particles += 1;
            true
        } else {
            false
        }
    }

    /// Emit a particle of member `m` (an ensemble index within the sampled range); `colour`
    /// is kept if the pass has a colour field.
    #[inline]
    pub(crate) fn push(&mut self, m: usize, p: Vec3, scalar: f64, normal: u32, colour: f64) {
        if let Some(c) = &mut self.colours {
            c.push(colour as f32);
        }
        let m = m - self.first;
        self.particles.push(Particle {
            position: [p[0] as f32, p[1] as f32, p[2] as f32],
            scalar: scalar as f32,
            normal,
        });
        self.members.push(m as u32);
        self.counts[m] += 1;
        self.stats.particles += 1;
    }

    pub(crate) fn count_candidates(&mut self, n: u64) {
        self.stats.candidates += n;
    }

    pub(crate) fn count_truncated_chain(&mut self) {
        self.stats.truncated_chains += 1;
    }
}

/// Cells per work item: large enough to amortise scheduling, small enough to balance 2+ cores.
const CHUNK: usize = 2048;

fn sample_cell<S: Shape>(c: &CellRef, nodes: &mut Nodes, sink: &mut Sink) {
    match c.opts.sampler {
        Sampler::Poisson => poisson::sample::<S>(c, nodes, sink),
        Sampler::Metropolis => metropolis::sample::<S>(&nodes.sample(c), sink),
        Sampler::Uniform => uniform::sample::<S>(&nodes.sample(c), sink),
    }
}

/// Sample the cells at the table positions `cells` (runs, in order).
fn sample_chunk(mesh: &Mesh, table: &CellTable, bounds: &ScalarBounds, cells: &[index::Run], density: &DensityFunction, opts: &SamplingOptions) -> Sink {
    let mut sink = Sink::new(opts.members, mesh.colour.is_some());
    let mut nodes = Nodes::new(mesh);
    // A range within one or two groups of the exact sampler draws a few blocks per cell: the
    // cell-by-cell path keeps them in registers and is the faster one there (measured with
    // examples/sample_pass.rs); more groups share SIMD lanes across cells.
    let groups = opts.members.end.div_ceil(poisson::MEMBER_GROUP) - opts.members.start / poisson::MEMBER_GROUP;
    if opts.sampler == Sampler::Poisson && !opts.unbatched && groups as usize > poisson::SCALAR_GROUPS {
        poisson::sample_cells(mesh, table, bounds, cells, density, opts, &mut nodes, &mut sink);
        sink.drop_scratch();
        return sink;
    }
    for k in cells.iter().flat_map(|r| r.start as usize..r.end as usize) {
        let c = table.order[k] as usize;
        sink.stats.cells += 1;
        let j_max = table.j_max[k];
        if !table::valid(j_max, &mut sink.stats) {
            continue;
        }
        let clip = crate::with_shape!(table.types[k], S => opts.clip.cell::<S>(mesh, c));
        if clip == CellClip::Outside {
            sink.stats.clipped_cells += 1;
            continue;
        }
        let [lo, hi] = bounds.bounds[k];
        let cr = CellRef { id: table.ids[k], j_max, lo, hi, cell_field: no_gradient(mesh, lo, hi), density, opts, clip };
        nodes.reset(c);
        crate::with_shape!(table.types[k], S => sample_cell::<S>(&cr, &mut nodes, &mut sink));
    }
    sink.drop_scratch();
    sink
}

/// The cells in Morton (Z-curve) order of their first node's position on a 1024^3 grid over
/// the mesh bounds, ties broken by global id. Particles are emitted cell by cell, so each
/// member's particles come out spatially coherent: consecutive particles land near each other
/// on the screen from any view, which keeps the renderer's Z-buffer accesses in cache. The
/// order depends only on the geometry and the ids, not on the order the cells were given in.
pub fn spatial_order(mesh: &Mesh) -> Vec<u32> {
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in mesh.points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let spread = |v: u32| -> u64 {
        // Interleave the 10 bits of v with two zero bits each.
        let mut x = v as u64 & 0x3ff;
        x = (x | (x << 16)) & 0x0300_00ff;
        x = (x | (x << 8)) & 0x0300_f00f;
        x = (x | (x << 4)) & 0x030c_30c3;
        (x | (x << 2)) & 0x0924_9249
    };
    let mut keyed: Vec<(u64, u64, u32)> = (0..mesh.n_cells())
        .into_par_iter()
        .map(|c| {
            let p = mesh.points[mesh.connectivity[mesh.offsets[c] as usize] as usize];
            let q = |k: usize| {
                let t = if hi[k] > lo[k] { (p[k] - lo[k]) / (hi[k] - lo[k]) } else { 0.0 };
                ((t * 1023.0) as u32).min(1023)
            };
            (spread(q(0)) | spread(q(1)) << 1 | spread(q(2)) << 2, mesh.cell_ids[c], c as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|k| k.2).collect()
}

/// Sample every cell of `mesh` for the members `opts.members` of an `opts.repetitions`-member
/// ensemble, on the current thread pool.
pub fn sample(mesh: &Mesh, density: &DensityFunction, opts: &SamplingOptions) -> Result<(ParticleSet, SamplingStats)> {
    let table = CellTable::new(mesh);
    let bounds = table.scalar_bounds(mesh)?;
    sample_with(mesh, &table, &bounds, density, opts)
}

/// [`sample`] with the mesh's [`CellTable`] and its field's [`ScalarBounds`] computed
/// beforehand (a caller that samples the same mesh several times computes them once).
pub fn sample_with(mesh: &Mesh, table: &CellTable, bounds: &ScalarBounds, density: &DensityFunction, opts: &SamplingOptions) -> Result<(ParticleSet, SamplingStats)> {
    if opts.repetitions == 0 {
        return Err(Error::Invalid("the repetition level must be at least 1".into()));
    }
    let MemberRange { start, end } = opts.members;
    if !(start < end && end <= opts.repetitions) {
        return Err(Error::Invalid(format!("members {start}..{end} are not a non-empty part of 0..{}", opts.repetitions)));
    }
    table.check(mesh)?;
    if bounds.bounds.len() != table.n_cells() || bounds.index.n_cells() != table.n_cells() {
        return Err(Error::Invalid(format!("the scalar bounds have {} cells, the mesh {}", bounds.bounds.len(), mesh.n_cells())));
    }
    let n = table.n_cells();
    let chunks: Vec<Sink> = if opts.unindexed {
        (0..n.div_ceil(CHUNK))
            .into_par_iter()
            .map(|k| sample_chunk(mesh, table, bounds, std::slice::from_ref(&((k * CHUNK) as u32..((k + 1) * CHUNK).min(n) as u32)), density, opts))
            .collect()
    } else {
        // Only the cells that can hold a particle (the index's selection, in table order):
        // the cells left out would draw nothing.
        let items = index::work_items(&bounds.index.select(density), CHUNK);
        items.par_iter().map(|cells| sample_chunk(mesh, table, bounds, cells, density, opts)).collect()
    };
    let mut stats = chunks.iter().fold(SamplingStats::default(), |a, c| a.merge(&c.stats));
    stats.visited = stats.cells;
    if !opts.unindexed {
        // Every cell counts as visited, the invalid ones as skipped (the selection holds none).
        stats.cells = n as u64;
        stats.degenerate = bounds.index.degenerate;
        stats.inverted = bounds.index.inverted;
    }
    let set = gather(chunks, opts.members, density.sigma(), mesh.colour.is_some());
    Ok((set, stats))
}

/// The particle set of the chunks' sinks (members in order, each the concatenation of its
/// chunks' particles in chunk order).
fn gather(chunks: Vec<Sink>, members: MemberRange, sigma: f64, colour: bool) -> ParticleSet {
    let start = members.start;
    let reps = members.len();
    // Members in order, each the concatenation of its chunks' particles in chunk order (and
    // emission order within a chunk). Each chunk scatters its particles, in parallel, to the
    // slots it owns: for member m, from member_offsets[m] plus the counts of the chunks before.
    let mut member_offsets = Vec::with_capacity(reps + 1);
    member_offsets.push(0usize);
    let mut starts: Vec<Vec<usize>> = chunks.iter().map(|_| vec![0; reps]).collect();
    for m in 0..reps {
        let mut at = member_offsets[m];
        for (c, chunk) in chunks.iter().enumerate() {
            starts[c][m] = at;
            at += chunk.counts[m] as usize;
        }
        member_offsets.push(at);
    }
    let total = member_offsets[reps];
    let mut positions: Vec<[f32; 3]> = Vec::with_capacity(total);
    let mut scalars: Vec<f32> = Vec::with_capacity(total);
    let mut normals: Vec<u32> = Vec::with_capacity(total);
    let mut colours: Option<Vec<f32>> = colour.then(|| Vec::with_capacity(total));
    let colour_out = Disjoint(colours.as_mut().map_or(std::ptr::null_mut(), |c| c.as_mut_ptr()));
    let out = (Disjoint(positions.as_mut_ptr()), Disjoint(scalars.as_mut_ptr()), Disjoint(normals.as_mut_ptr()));
    chunks.par_iter().zip(starts.par_iter_mut()).for_each(|(chunk, next)| {
        let out = &out;
        let colour_out = &colour_out;
        for (i, (p, &m)) in chunk.particles.iter().zip(&chunk.members).enumerate() {
            let slot = &mut next[m as usize];
            // SAFETY: slot lies in this chunk's range of member m (its count, placed above),
            // which no other chunk writes; each of the `total` slots is written exactly once.
            // Every chunk has colours when the pass has (the same mesh).
            unsafe {
                out.0 .0.add(*slot).write(p.position);
                out.1 .0.add(*slot).write(p.scalar);
                out.2 .0.add(*slot).write(p.normal);
                if let Some(c) = &chunk.colours {
                    colour_out.0.add(*slot).write(c[i]);
                }
            }
            *slot += 1;
        }
    });
    recycle(chunks);
    // SAFETY: all `total` slots were written above.
    unsafe {
        positions.set_len(total);
        scalars.set_len(total);
        normals.set_len(total);
        if let Some(c) = &mut colours {
            c.set_len(total);
        }
    }
    ParticleSet { positions, scalars, normals, colours, member_offsets, sigma, first_member: start as usize }
}

/// A pointer that several threads write through at disjoint indices.
struct Disjoint<T>(*mut T);
// SAFETY: the writers never share an index (see the scatter in `sample`).
unsafe impl<T> Send for Disjoint<T> {}
unsafe impl<T> Sync for Disjoint<T> {}

/// A cell's expected particles of one member, `V rho(S(centroid))` (the Metropolis sampler's
/// count before rounding; hexahedra and quadratic tetrahedra take cheaper evaluations of
/// the same quadrature, which differ from `cell::volume` in the last bits: the Metropolis
/// sampler keeps `cell::volume`, so that its particles stay as they were).
#[inline]
fn expected_particles<S: Shape>(x: &[Vec3], s: &[f64], density: &DensityFunction) -> f64 {
    let volume = match S::TYPE {
        crate::CellType::Hexahedron => cell::hexahedron::quadrature_volume(x),
        crate::CellType::QuadraticTetra => cell::quadratic_tetra::quadrature_volume(x),
        _ => return metropolis::expected_count::<S>(x, s, density),
    };
    volume * density.rho(cell::interpolate::<S>(s, S::centroid()))
}

/// Expected number of particles per member, `sum_cells V rho(S(centroid))`: the count the
/// metropolis and uniform samplers draw on average (plus the invalid cells they skip), and an
/// estimate for poisson. No sampling.
pub fn estimate_particles_per_member(mesh: &Mesh, density: &DensityFunction) -> f64 {
    let n = mesh.n_cells();
    // Summed per chunk, then in chunk order: the same value for any thread count.
    let sums: Vec<f64> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|k| {
            let mut x = [[0.0; 3]; MAX_NODES];
            let mut s = [0.0; MAX_NODES];
            let mut sum = 0.0;
            for c in k * CHUNK..((k + 1) * CHUNK).min(n) {
                let m = mesh.gather(c, &mut x, &mut s);
                let (x, s) = (&x[..m], &s[..m]);
                // Invalid cells count too (their |det J| volume): checking them would cost more
                // than the estimate itself, and they are few.
                sum += crate::with_shape!(mesh.cell_type(c), S => expected_particles::<S>(x, s, density));
            }
            sum
        })
        .collect();
    sums.iter().sum()
}

/// How many cells are degenerate and how many inverted (the cells sampling skips).
pub fn invalid_cells(mesh: &Mesh) -> (u64, u64) {
    let n = mesh.n_cells();
    (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|k| {
            let mut x = [[0.0; 3]; MAX_NODES];
            let mut s = [0.0; MAX_NODES];
            let (mut degenerate, mut inverted) = (0u64, 0u64);
            for c in k * CHUNK..((k + 1) * CHUNK).min(n) {
                let m = mesh.gather(c, &mut x, &mut s);
                match crate::with_shape!(mesh.cell_type(c), S => cell::validity::<S>(&x[..m])) {
                    Validity::Valid => {}
                    Validity::Degenerate => degenerate += 1,
                    Validity::Inverted => inverted += 1,
                }
            }
            (degenerate, inverted)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
}


#[cfg(test)]
mod tests {
    use super::*;

    /// The pool of sink buffers keeps at most SINK_POOL_BYTES, and a buffer it hands out is
    /// empty whatever it held.
    #[test]
    fn the_sink_pool_is_bounded_and_hands_out_empty_buffers() {
        let members = MemberRange { start: 0, end: 4 };
        let big = SINK_POOL_BYTES / std::mem::size_of::<Particle>() / 3;
        let sinks: Vec<Sink> = (0..5)
            .map(|_| {
                let mut s = Sink::new(members, false);
                s.particles.reserve(big);
                s.push(1, [0.5, 0.25, 0.125], 0.5, 7, 0.0);
                s
            })
            .collect();
        recycle(sinks);
        {
            let pool = SINK_POOL.lock().unwrap();
            let held: usize = pool.iter().map(pooled_bytes).sum();
            assert!(held <= SINK_POOL_BYTES, "{held} bytes held");
            assert!(pool.iter().all(|p| p.0.is_empty() && p.1.is_empty()));
        }
        let s = Sink::new(members, false);
        assert!(s.particles.is_empty() && s.members.is_empty());
    }
}
