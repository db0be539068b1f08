//! Tiled rasterisation: a tile's Z-buffer and sums stay in the L1 cache for every member.
//!
//! A frame is drawn in batches of consecutive members (at most [`batch_particles`] particles
//! and [`BATCH_MEMBERS`] members; a larger member is a batch of its own). Per batch, two
//! parallel passes:
//! 1. bin: the batch's particles are cut into chunks of [`chunk`] particles (sized by the L2 cache); each chunk projects its
//!    particles once into [`Splat`] records (one per screen tile a footprint overlaps) and
//!    sorts them by tile (a counting sort, which keeps the particle order within a tile);
//! 2. draw: each tile (in parallel) reads its records chunk by chunk. Chunks are in particle
//!    order and particles are grouped by member, so a tile sees its records member by member:
//!    it Z-buffers a member's records, then shades the pixels the member touched, adds the
//!    quantised colours to its sums and clears those entries, and goes on with the next.
//!
//! A tile covers `TILE_OUT / L_S` output pixels on a side (`2 TILE_OUT / L_S` from `L_S = 8`),
//! i.e. about 32 (64) sub-pixels and never more than 64, so the sub-pixel box filter happens
//! inside the tile and the sums are kept at output resolution (the sub-pixel frame buffer is
//! never allocated whole). The frame's sums
//! are stored tile by tile, so each tile owns one contiguous slice of them. A tile adds into
//! 32-bit sums (at most `4095 / L_S^2` members at a time, so they cannot overflow: a member
//! adds at most `L_S^2 2^20` quanta to an output pixel): those of a narrow film directly
//! ([`draw_narrow`], the usual case: film.rs); for a wide film's 64-bit sums it folds them,
//! in a call of one batch (or with noise tracking) from a per-thread tile in cache at the end
//! of the batch, in a call of several batches from a frame-sized 32-bit staging film once per
//! call (or every `4095 / L_S^2` members), so that the film is not read and written once per
//! batch (at 1920 x 1080 batches hold two members: 32 folds of the 66 MB film a frame).
//!
//! The records, the binning scratch and the staging film (once a wide film needed it) are
//! kept between frames (a pool, per-thread scratch), so that a frame does not pay for fresh
//! pages: about 16 bytes per particle of the largest batch stay allocated, and 16 bytes per
//! output pixel for the staging film.
//!
//! Compared with drawing whole members into a frame-sized Z-buffer (`direct.rs`), a member's
//! particles are sparse on the screen (a few percent of the pixels), so a frame-sized buffer
//! is swept from the L3 cache once per member; here the sweep happens once per batch, through
//! the binned records, which stream.

use rayon::prelude::*;

use super::grid::{Grid, Target};
use super::projection::Projector;
use super::shading::{unpack, Shader};
use super::surfaces::Layers;
use crate::particles::ParticleView;

/// Most particles per batch (16 bytes per record: about 16 MB of records).
const BATCH_PARTICLES: usize = 1 << 20;
/// Fewest particles per batch (8 MB of records).
const BATCH_PARTICLES_MIN: usize = 1 << 19;

/// Particles per batch for `grid`: 2048 per tile, within [`BATCH_PARTICLES_MIN`] and
/// [`BATCH_PARTICLES`]. Smaller batches keep their records nearer in the cache hierarchy;
/// but each batch visits every tile it has records in, and moves that tile's sums (16 KB) in
/// and out: at 2048 particles a tile those stay under half the records' bytes. Measured
/// (paired frames in one process): at 512 x 512 (256 tiles) batches of 512 k particles drew
/// frames 0.93-0.96x the time of 1 M ones; at 1920 x 1080 (2040 tiles) 0.98-1.03x, and 2 M
/// ones 1.11x.
fn batch_particles(grid: &Grid) -> usize {
    (grid.tiles() * 2048).clamp(BATCH_PARTICLES_MIN, BATCH_PARTICLES)
}
/// Most members per batch (the member index of a record has 8 bits).
const BATCH_MEMBERS: usize = 256;

/// Members per batch for `grid`: [`BATCH_MEMBERS`], and at most `4095 / L_S^2` (what a tile's
/// 32-bit sums hold).
fn batch_members(grid: &Grid) -> usize {
    BATCH_MEMBERS.min(4095 / (grid.ls * grid.ls)).max(1)
}
/// Most particles per binning chunk: sized by the L2 cache (`machine::render_chunk`).
fn chunk() -> usize {
    crate::machine::render_chunk()
}

/// A particle projected into one tile, 16 bytes: the sub-pixels it covers there,
/// `[x0, x1) x [y0, y1)` relative to the tile's corner, packed as `x0 | (x1 - 1) << 6 |
/// y0 << 12 | (y1 - 1) << 18 | member << 24` (a tile side is at most 64 sub-pixels; member
/// within the batch), its depth as ordered bits (positive f32 compare like u32) and its shaded
/// colour code (shading.rs), computed once per particle in the binning pass.
#[derive(Clone, Copy, Default)]
#[repr(C)]
struct Splat {
    rect: u32,
    depth: u32,
    code: u64,
}

/// One chunk's records sorted by tile: tile `t` owns `splats[starts[t]..starts[t + 1]]`.
#[derive(Default)]
struct Bins {
    splats: Vec<Splat>,
    starts: Vec<u32>,
}

/// Scratch of one binning task, reused across its chunks: per particle of the chunk, its
/// colour code, its tile (or [`MULTI`], [`NONE`]), its packed rectangle and its depth bits.
#[derive(Default)]
struct BinScratch {
    codes: Vec<u64>,
    tiles: Vec<u32>,
    rects: Vec<u32>,
    depths: Vec<u32>,
    counts: Vec<u32>,
    /// Records of footprints over several tiles, in particle order, with their tiles.
    extra: Vec<(u32, Splat)>,
}

/// Tile marks of [`BinScratch::tiles`]: a footprint over several tiles, and one that covers
/// no pixel (off screen, in front of the near plane, or too small to cover a pixel centre).
const MULTI: u32 = u32::MAX - 1;
const NONE: u32 = u32::MAX;

/// The screen constants of the per-particle classification.
#[derive(Clone, Copy)]
struct Classify {
    /// Frame size in sub-pixels.
    w: i32,
    h: i32,
    /// Tile side in sub-pixels and `ceil(2^32 / side)`: `(x * recip) >> 32 == x / side` for
    /// every x below 2^26 (the error `x (recip side - 2^32) / 2^32` stays below 1/side).
    side: u32,
    recip: u64,
    /// `log2 side` where the side is a power of two (sub-pixel levels 1, 2, 4, 8, 16: the
    /// division is then a shift; the 64-bit multiplies were a fifth of the classification).
    shift: Option<u32>,
    tiles_x: u32,
}

impl Classify {
    fn new(grid: &Grid) -> Self {
        let side = grid.sub as u32;
        let shift = side.is_power_of_two().then(|| side.trailing_zeros());
        Classify { w: grid.w as i32, h: grid.h as i32, side, recip: (1u64 << 32).div_ceil(side as u64), shift, tiles_x: grid.tiles_x as u32 }
    }

    /// `x / side`: a shift (`POW2`, a power-of-two side) or a multiply.
    #[inline(always)]
    fn div<const POW2: bool>(&self, x: u32) -> u32 {
        if POW2 {
            x >> self.shift.unwrap_or(0)
        } else {
            ((x as u64 * self.recip) >> 32) as u32
        }
    }

    /// A block of one member's particles: tile, packed rectangle and depth bits of each
    /// (see [`Splat`]). Branch-free, so that it vectorises.
    #[inline(always)]
    fn block<const POW2: bool>(&self, proj: &Projector, positions: &[[f32; 3]], member_bits: u32, tiles: &mut [u32], rects: &mut [u32], depths: &mut [u32]) {
        // Runs of 64 particles (12 cache lines of positions), each fetching the lines of the
        // run 4 KB ahead: the positions stream from memory, and the loop would otherwise wait
        // on them (perf: the loads were the hottest instructions).
        const RUN: usize = 64;
        let n = positions.len().min(tiles.len()).min(rects.len()).min(depths.len());
        let mut at = 0;
        while at < n {
            let end = (at + RUN).min(n);
            let ahead = positions.as_ptr().wrapping_add(at + 5 * RUN) as *const u8;
            for line in 0..(RUN * 12).div_ceil(64) {
                prefetch(ahead.wrapping_add(64 * line) as *const Splat);
            }
            self.run::<POW2>(proj, &positions[at..end], member_bits, &mut tiles[at..end], &mut rects[at..end], &mut depths[at..end]);
            at = end;
        }
    }

    #[inline(always)]
    fn run<const POW2: bool>(&self, proj: &Projector, positions: &[[f32; 3]], member_bits: u32, tiles: &mut [u32], rects: &mut [u32], depths: &mut [u32]) {
        for (((p, t), r), d) in positions.iter().zip(tiles.iter_mut()).zip(rects.iter_mut()).zip(depths.iter_mut()) {
            let ([x0, x1, y0, y1], depth) = proj.footprint(*p, self.w, self.h);
            let covers = (x0 < x1) & (y0 < y1);
            let (xl, yl) = (x1.wrapping_sub(1), y1.wrapping_sub(1));
            let (tx0, tx1, ty0, ty1) = (self.div::<POW2>(x0), self.div::<POW2>(xl), self.div::<POW2>(y0), self.div::<POW2>(yl));
            let single = (tx0 == tx1) & (ty0 == ty1);
            let (ox, oy) = (tx0 * self.side, ty0 * self.side);
            *r = (x0.wrapping_sub(ox) & 63)
                | (xl.wrapping_sub(ox) & 63) << 6
                | (y0.wrapping_sub(oy) & 63) << 12
                | (yl.wrapping_sub(oy) & 63) << 18
                | member_bits;
            *t = if !covers { NONE } else if single { ty0 * self.tiles_x + tx0 } else { MULTI };
            *d = depth;
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")] // as simd::level checks
    unsafe fn block_avx512<const POW2: bool>(&self, proj: &Projector, positions: &[[f32; 3]], member_bits: u32, tiles: &mut [u32], rects: &mut [u32], depths: &mut [u32]) {
        self.block::<POW2>(proj, positions, member_bits, tiles, rects, depths)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")] // as simd::level checks
    unsafe fn block_avx2<const POW2: bool>(&self, proj: &Projector, positions: &[[f32; 3]], member_bits: u32, tiles: &mut [u32], rects: &mut [u32], depths: &mut [u32]) {
        self.block::<POW2>(proj, positions, member_bits, tiles, rects, depths)
    }

    /// [`Classify::block`] with the widest SIMD the CPU has (same bits on every path).
    fn block_dispatch(&self, proj: &Projector, positions: &[[f32; 3]], member_bits: u32, tiles: &mut [u32], rects: &mut [u32], depths: &mut [u32]) {
        let pow2 = self.shift.is_some();
        match crate::simd::level() {
            // SAFETY: level() found the features the wrappers are compiled for.
            #[cfg(target_arch = "x86_64")]
            crate::simd::Level::Avx512 if pow2 => unsafe { self.block_avx512::<true>(proj, positions, member_bits, tiles, rects, depths) },
            #[cfg(target_arch = "x86_64")]
            crate::simd::Level::Avx512 => unsafe { self.block_avx512::<false>(proj, positions, member_bits, tiles, rects, depths) },
            #[cfg(target_arch = "x86_64")]
            crate::simd::Level::Avx2 if pow2 => unsafe { self.block_avx2::<true>(proj, positions, member_bits, tiles, rects, depths) },
            #[cfg(target_arch = "x86_64")]
            crate::simd::Level::Avx2 => unsafe { self.block_avx2::<false>(proj, positions, member_bits, tiles, rects, depths) },
            _ if pow2 => self.block::<true>(proj, positions, member_bits, tiles, rects, depths),
            _ => self.block::<false>(proj, positions, member_bits, tiles, rects, depths),
        }
    }
}

/// The renderer's working memory, kept between frames so that a frame does not pay for
/// fresh pages: the binned records and, per worker thread of the renderer's pool, the
/// binning scratch and a tile's Z-buffer and sums.
pub(crate) struct Workspace {
    bins: Vec<Bins>,
    workers: Vec<std::sync::Mutex<Worker>>,
    /// The staging film (without noise tracking): per output pixel, in the film's tile-major
    /// layout, the 32-bit sums of the members drawn since the last fold into the film's
    /// 64-bit sums, and per tile whether it holds any.
    staging: Vec<[u32; 4]>,
    staged: Vec<bool>,
}

#[derive(Default)]
struct Worker {
    bin: BinScratch,
    tile: TileState,
}

impl Workspace {
    pub(crate) fn new(threads: usize) -> Self {
        Workspace { bins: Vec::new(), workers: (0..threads.max(1)).map(|_| Default::default()).collect(), staging: Vec::new(), staged: Vec::new() }
    }

}

/// The calling worker's scratch (uncontended: each worker of the pool has its own).
fn worker(workers: &[std::sync::Mutex<Worker>]) -> std::sync::MutexGuard<'_, Worker> {
    let i = rayon::current_thread_index().unwrap_or(0) % workers.len();
    workers[i].lock().unwrap_or_else(|e| e.into_inner())
}

/// Draw `members` into `target` (tiles without records are untouched).
pub(crate) fn draw(
    particles: &ParticleView,
    members: std::ops::Range<usize>,
    grid: &Grid,
    proj: &Projector,
    shader: &Shader,
    target: Target,
    ws: &mut Workspace,
) {
    draw_in(particles, members, grid, proj, shader, target, ws, batch_particles(grid), chunk())
}

/// [`draw`] into a narrow film (film.rs): each batch's tiles add into the film's 32-bit
/// tiles directly (the film stays narrow with these members: the caller checks), without
/// staging or folds; a stale tile is zeroed first. No noise tracking (a narrow film has no
/// squared sums).
pub(crate) fn draw_narrow(particles: &ParticleView, members: std::ops::Range<usize>, grid: &Grid, proj: &Projector, shader: &Shader, target: NarrowTarget, ws: &mut Workspace) {
    draw_narrow_in(particles, members, grid, proj, shader, target, ws, batch_particles(grid), chunk())
}

/// A narrow film's sums, its marks of the stale and of the drawn tiles, and the surfaces'
/// steps.
pub(crate) type NarrowTarget<'a> = (&'a mut [[u32; 4]], &'a mut [bool], &'a mut [bool], Option<&'a Layers>);

/// [`draw_narrow`] with the batch and chunk sizes as parameters (tests use small ones).
#[allow(clippy::too_many_arguments)]
fn draw_narrow_in(
    particles: &ParticleView,
    members: std::ops::Range<usize>,
    grid: &Grid,
    proj: &Projector,
    shader: &Shader,
    (sums, stale, drawn, layers): NarrowTarget,
    ws: &mut Workspace,
    batch_particles: usize,
    chunk: usize,
) {
    let classify = Classify::new(grid);
    let out_of_sub = grid.out_of_sub();
    let tile_len = grid.out * grid.out;
    let Workspace { bins: kept, workers, .. } = ws;
    let workers = &workers[..];
    let mut bins = std::mem::take(kept);
    for (start, end) in batches(particles.member_offsets, members, batch_members(grid), batch_particles) {
        let chunks = bin_batch(particles, start, end, grid, &classify, proj, shader, workers, &mut bins, chunk);
        let batch = &bins[..chunks];
        sums.par_chunks_mut(tile_len).zip(stale.par_iter_mut().zip(drawn.par_iter_mut())).enumerate().for_each(|(t, (tile, (stale, drawn)))| {
            if *stale && batch.iter().any(|b| b.starts[t] != b.starts[t + 1]) {
                tile.fill([0; 4]);
                *stale = false;
            }
            if !*stale {
                *drawn |= worker(workers).tile.draw::<false>(t, batch, grid, &out_of_sub, Into::Stage(tile), layers);
            }
        });
    }
    keep_bins(kept, bins);
}

/// Consecutive members in batches of at most `batch_members` members and `batch_particles`
/// particles (a larger member is a batch of its own).
fn batches(offsets: &[usize], members: std::ops::Range<usize>, batch_members: usize, batch_particles: usize) -> Vec<(usize, usize)> {
    let mut batches = Vec::new();
    let mut start = members.start;
    while start < members.end {
        let mut end = start + 1;
        while end < members.end && end - start < batch_members && offsets[end + 1] - offsets[start] <= batch_particles {
            end += 1;
        }
        batches.push((start, end));
        start = end;
    }
    batches
}

/// Pass 1 for the batch of members `start..end`: its particles binned chunk by chunk into
/// `bins` (grown as needed). Returns the number of chunks.
#[allow(clippy::too_many_arguments)]
fn bin_batch(
    particles: &ParticleView,
    start: usize,
    end: usize,
    grid: &Grid,
    classify: &Classify,
    proj: &Projector,
    shader: &Shader,
    workers: &[std::sync::Mutex<Worker>],
    bins: &mut Vec<Bins>,
    chunk: usize,
) -> usize {
    let offsets = particles.member_offsets;
    let (first, last) = (offsets[start], offsets[end]);
    // Chunks of at most `chunk` particles, as many as a multiple of the threads, so that a
    // small batch (a coarse frame) keeps every thread busy: 161 k particles in chunks of
    // 32 k were 5 chunks for 2 threads.
    let threads = rayon::current_num_threads();
    let per_batch = threads * (last - first).div_ceil(threads * chunk);
    let chunk = (last - first).div_ceil(per_batch.max(1)).max(1);
    let chunks = (last - first).div_ceil(chunk);
    bins.resize_with(chunks.max(bins.len()), Bins::default);
    bins[..chunks].par_iter_mut().enumerate().for_each(|(c, out)| {
        let range = first + c * chunk..(first + (c + 1) * chunk).min(last);
        bin_chunk(particles, start, range, grid, classify, proj, shader, &mut worker(workers).bin, out);
    });
    chunks
}

/// Keep the records for the next frame; those of a one-off huge frame are freed.
fn keep_bins(kept: &mut Vec<Bins>, bins: Vec<Bins>) {
    if bins.iter().map(|b| b.splats.capacity()).sum::<usize>() * std::mem::size_of::<Splat>() <= super::POOL_BYTES {
        *kept = bins;
    }
}

/// [`draw`] with the batch and chunk sizes as parameters (tests use small ones).
#[allow(clippy::too_many_arguments)]
fn draw_in(
    particles: &ParticleView,
    members: std::ops::Range<usize>,
    grid: &Grid,
    proj: &Projector,
    shader: &Shader,
    target: Target,
    ws: &mut Workspace,
    batch_particles: usize,
    chunk: usize,
) {
    let classify = Classify::new(grid);
    let out_of_sub = grid.out_of_sub();
    let offsets = particles.member_offsets;
    let batch_members = batch_members(grid);
    let Target { sums, mut squares, drawn, layers } = target;
    let Workspace { bins: kept, workers, staging, staged } = ws;
    let workers = &workers[..];
    let tile_len = grid.out * grid.out;
    // Without noise tracking, a call of several batches adds each into the staging film's
    // 32-bit sums, which are folded into the film's 64-bit sums once per call (or when more
    // members would overflow them, `batch_members` at most at a time): a fold per batch moved
    // the whole film each time (at 1920 x 1080, 66 MB for batches of two members). Its
    // entries are zero between calls. A call of one batch folds it directly (staging would
    // add a pass over the film).
    let batches = batches(offsets, members, batch_members, batch_particles);
    let stage = squares.is_none() && batches.len() > 1;
    // (Two layouts can have the same number of entries and not of tiles: 64 x 64 pixels are
    // 4 tiles of 32^2 at L_S = 1 and 16 of 16^2 at L_S = 2.)
    if stage && (staging.len() != sums.len() || staged.len() != grid.tiles()) {
        *staging = vec![[0; 4]; sums.len()];
        *staged = vec![false; grid.tiles()];
    }
    let fold = |sums: &mut [[u64; 4]], drawn: &mut [bool], staging: &mut [[u32; 4]], staged: &mut [bool]| {
        sums.par_chunks_mut(tile_len).zip(staging.par_chunks_mut(tile_len)).zip(drawn.par_iter_mut().zip(staged.par_iter_mut())).for_each(
            |((tile_sums, tile_stage), (drawn, staged))| {
                if *staged {
                    fold_tile(tile_sums, tile_stage, &mut [], &mut [], !*drawn);
                    (*drawn, *staged) = (true, false);
                }
            },
        );
    };
    let mut staged_members = 0usize;
    let mut bins = std::mem::take(kept);
    for &(start, end) in &batches {
        let chunks = bin_batch(particles, start, end, grid, &classify, proj, shader, workers, &mut bins, chunk);
        let batch = &bins[..chunks];
        match squares.as_deref_mut() {
            Some(sq) => sums.par_chunks_mut(tile_len).zip(sq.par_chunks_mut(tile_len)).zip(drawn.par_iter_mut()).enumerate().for_each(
                |(t, ((tile_sums, tile_sq), drawn))| {
                    *drawn |= worker(workers).tile.draw::<true>(t, batch, grid, &out_of_sub, Into::Fold { sums: tile_sums, squares: tile_sq, fresh: !*drawn }, layers);
                },
            ),
            None if !stage => sums.par_chunks_mut(tile_len).zip(drawn.par_iter_mut()).enumerate().for_each(|(t, (tile_sums, drawn))| {
                *drawn |= worker(workers).tile.draw::<false>(t, batch, grid, &out_of_sub, Into::Fold { sums: tile_sums, squares: &mut [], fresh: !*drawn }, layers);
            }),
            None => {
                if staged_members + (end - start) > batch_members {
                    fold(sums, drawn, staging, staged);
                    staged_members = 0;
                }
                staging.par_chunks_mut(tile_len).zip(staged.par_iter_mut()).enumerate().for_each(|(t, (tile_stage, staged))| {
                    *staged |= worker(workers).tile.draw::<false>(t, batch, grid, &out_of_sub, Into::Stage(tile_stage), layers);
                });
                staged_members += end - start;
            }
        }
    }
    if stage {
        fold(sums, drawn, staging, staged);
    }
    keep_bins(kept, bins);
}

/// Pass 1 for one chunk: project each particle of `range` once, one record per tile it
/// overlaps, sorted by tile into `out` (a counting sort, stable: particle order within a
/// tile). `first_member` is the batch's first member.
#[allow(clippy::too_many_arguments)]
// Out of line: large, called once per chunk, and it keeps profiles readable.
#[inline(never)]
fn bin_chunk(
    particles: &ParticleView,
    first_member: usize,
    range: std::ops::Range<usize>,
    grid: &Grid,
    classify: &Classify,
    proj: &Projector,
    shader: &Shader,
    scratch: &mut BinScratch,
    out: &mut Bins,
) {
    let nt = grid.tiles();
    let len = range.len();
    let BinScratch { codes, tiles, rects, depths, counts, extra } = scratch;
    // Every entry below `len` is written before it is read: grow only.
    for v in [&mut *tiles, &mut *rects, &mut *depths] {
        if v.len() < len {
            v.resize(len, 0);
        }
    }
    if codes.len() < len {
        codes.resize(len, 0);
    }
    let (codes, tiles, rects, depths) = (&mut codes[..len], &mut tiles[..len], &mut rects[..len], &mut depths[..len]);
    shader.codes(&particles.scalars[range.clone()], &particles.normals[range.clone()], codes);
    // Classify the particles, member by member (the member index is part of the record).
    let offsets = particles.member_offsets;
    let mut m = offsets.partition_point(|&o| o <= range.start) - 1;
    let mut i = range.start;
    while i < range.end {
        let stop = offsets[m + 1].min(range.end);
        let (a, b) = (i - range.start, stop - range.start);
        let member_bits = ((m - first_member) as u32) << 24;
        classify.block_dispatch(proj, &particles.positions[i..stop], member_bits, &mut tiles[a..b], &mut rects[a..b], &mut depths[a..b]);
        i = stop;
        m += 1;
    }
    // Count the records per tile; footprints over several tiles get one record per tile.
    // Four interleaved histograms: consecutive particles often share a tile (they come out
    // of the sampler spatially coherent), and one counter would chain every increment
    // through a store-to-load forward.
    counts.clear();
    counts.resize(4 * nt, 0);
    {
        let (c0, rest) = counts.split_at_mut(nt);
        let (c1, rest) = rest.split_at_mut(nt);
        let (c2, c3) = rest.split_at_mut(nt);
        let mut quads = tiles.chunks_exact(4);
        for q in &mut quads {
            for (c, &t) in [&mut *c0, &mut *c1, &mut *c2, &mut *c3].into_iter().zip(q) {
                if t < MULTI {
                    // SAFETY: a single-tile mark is a tile index below nt (Classify::block).
                    unsafe { *c.get_unchecked_mut(t as usize) += 1 };
                }
            }
        }
        for &t in quads.remainder() {
            if t < MULTI {
                c0[t as usize] += 1;
            }
        }
        for k in 0..nt {
            c0[k] += c1[k] + c2[k] + c3[k];
        }
    }
    counts.truncate(nt);
    extra.clear();
    for (k, &t) in tiles.iter().enumerate() {
        if t == MULTI {
            let j = range.start + k;
            let ([x0, x1, y0, y1], depth) = proj.footprint(particles.positions[j], classify.w, classify.h);
            let member_bits = rects[k] & 0xFF00_0000;
            let (x0, x1, y0, y1) = (x0 as usize, x1 as usize, y0 as usize, y1 as usize);
            let side = grid.sub;
            let before = extra.len();
            for ty in y0 / side..=(y1 - 1) / side {
                let oy = ty * side;
                for tx in x0 / side..=(x1 - 1) / side {
                    let ox = tx * side;
                    let rect = ((x0.max(ox) - ox) | (x1.min(ox + side) - 1 - ox) << 6 | (y0.max(oy) - oy) << 12 | (y1.min(oy + side) - 1 - oy) << 18) as u32;
                    let t = ty * grid.tiles_x + tx;
                    extra.push((t as u32, Splat { rect: rect | member_bits, depth, code: codes[k] }));
                    counts[t] += 1;
                }
            }
            // The particle's records are the next ones of `extra`: keep their number.
            rects[k] = (extra.len() - before) as u32;
        }
    }
    out.starts.clear();
    out.starts.reserve(nt + 1);
    let mut acc = 0u32;
    for &c in counts.iter() {
        out.starts.push(acc);
        acc += c;
    }
    out.starts.push(acc);
    // Scatter in particle order; `counts` becomes the next free slot of each tile.
    counts.copy_from_slice(&out.starts[..nt]);
    out.splats.clear();
    if out.splats.capacity() < acc as usize {
        // A new buffer rather than `reserve`: growing would copy the old records (realloc
        // does not know they are dead). Room for a quarter more than a full chunk's particles
        // (or this count) keeps the next batches and frames, whose counts vary, from growing
        // it again.
        let room = (acc as usize).max(len);
        out.splats = Vec::with_capacity(room + room / 4);
    }
    let dst = out.splats.as_mut_ptr();
    let next = counts.as_mut_ptr();
    let mut next_extra = 0usize;
    for k in 0..len {
        // SAFETY: k < len, the length of all four scratch slices.
        let (t, rect, depth, code) = unsafe { (*tiles.get_unchecked(k), *rects.get_unchecked(k), *depths.get_unchecked(k), *codes.get_unchecked(k)) };
        if t < MULTI {
            // SAFETY: t < nt (a single-tile mark); the slots of tile t run from starts[t] to
            // starts[t + 1] <= acc (its count), so each of the acc slots is written exactly
            // once, within the capacity.
            unsafe {
                let slot = next.add(t as usize);
                let at = *slot as usize;
                store(dst.add(at), Splat { rect, depth, code });
                // Fetch the tile's run two lines ahead, so that its next stores do not wait
                // for the line (four records per line).
                prefetch(dst.wrapping_add(at + 8));
                *slot += 1;
            }
        } else if t == MULTI {
            for &(t, s) in &extra[next_extra..next_extra + rect as usize] {
                // SAFETY: as above (t < nt: a tile the footprint overlaps).
                unsafe {
                    let slot = next.add(t as usize);
                    dst.add(*slot as usize).write(s);
                    *slot += 1;
                }
            }
            next_extra += rect as usize;
        }
    }
    // SAFETY: all acc slots were written above.
    unsafe { out.splats.set_len(acc as usize) };
}

/// Write a record with one 16-byte store (SSE2, in every x86-64): the compiler's three
/// stores (4 + 4 + 8 bytes) each held a store-buffer entry while the record's line was
/// fetched, and the scatter waited on them (perf: a third of the binning pass on one store;
/// frames 0.97x with one). `dst` must be valid for writing a record.
#[inline(always)]
unsafe fn store(dst: *mut Splat, s: Splat) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_set_epi64x, _mm_storeu_si128};
        _mm_storeu_si128(dst as *mut _, _mm_set_epi64x(s.code as i64, ((s.depth as u64) << 32 | s.rect as u64) as i64));
    }
    #[cfg(not(target_arch = "x86_64"))]
    dst.write(s);
}

/// Hint the CPU to fetch the cache line at `p` (no effect on results).
#[inline(always)]
fn prefetch(p: *const Splat) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch never faults, whatever the address.
    unsafe {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        _mm_prefetch::<_MM_HINT_T0>(p as *const i8);
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

/// A tile's Z-buffer entry: the depth bits and the colour code of the nearest record so far.
/// Ties of depth go to the smaller code: a total order on what a record shows, so the pixel
/// does not depend on the record order.
#[derive(Clone, Copy)]
#[repr(C, align(16))]
struct Entry {
    code: u64,
    depth: u32,
}

/// An empty entry (farther than any particle: no finite depth has these bits).
const EMPTY: Entry = Entry { code: 0, depth: u32::MAX };

/// A tile's working state, kept per thread between tiles: between uses every Z-buffer entry
/// is empty and every sum zero (each draw clears what it used).
#[derive(Default)]
struct TileState {
    zbuf: Vec<Entry>,
    /// One spare entry: the branch-free push writes before it knows whether to count.
    touched: Vec<u16>,
    local: Vec<[u32; 4]>,
    /// The squared sums of the batch (noise tracking): `|q|^2` per member and pixel is below
    /// 3 2^40, so 4095 members stay below 2^54.
    local_sq: Vec<u64>,
}

impl TileState {
    /// Pass 2 for tile `t`: every member of the batch, in order, added to the tile's sums
    /// (and, with `SQ`, the squared sums; sub-pixel level 1). Whether the tile had records
    /// (else its sums are untouched), `into` a staging tile or folded into the film's
    /// ([`Into`]).
    #[inline(never)]
    fn draw<const SQ: bool>(&mut self, t: usize, bins: &[Bins], grid: &Grid, out_of_sub: &[u16], into: Into, layers: Option<&Layers>) -> bool {
        if bins.iter().all(|b| b.starts[t] == b.starts[t + 1]) {
            return false; // No record in this tile: nothing to add.
        }
        let side = grid.sub;
        let tile_len = grid.out * grid.out;
        if self.zbuf.len() != side * side || self.local.len() != tile_len {
            *self = TileState {
                zbuf: vec![EMPTY; side * side],
                touched: vec![0; side * side + 1],
                local: vec![[0; 4]; tile_len],
                local_sq: Vec::new(),
            };
        }
        if SQ && self.local_sq.len() != tile_len {
            self.local_sq = vec![0; tile_len];
        }
        let TileState { zbuf, touched, local, local_sq } = self;
        let (local, fold): (&mut [[u32; 4]], _) = match into {
            Into::Stage(stage) => {
                // Fetch the staging tile (its lines are added to in the record order).
                for line in (0..stage.len()).step_by(4) {
                    prefetch(stage.as_ptr().wrapping_add(line) as *const Splat);
                }
                (stage, None)
            }
            Into::Fold { sums, squares, fresh } => (&mut local[..], Some((sums, squares, fresh))),
        };
        // The surfaces of this tile: its first output pixel in their tile-major order, the
        // film's; a tile without steps composites nothing.
        let layers = layers.filter(|l| l.tile_has(t)).map(|l| (l, t * tile_len));
        let mut n_touched = 0usize;
        let mut member = u32::MAX;
        for (c, b) in bins.iter().enumerate() {
            let (lo, hi) = (b.starts[t] as usize, b.starts[t + 1] as usize);
            // The runs of a tile are short and scattered, too short for the hardware prefetcher
            // to follow: fetch the next run (up to 2 KB) while this one is drawn.
            if let Some(next) = bins.get(c + 1) {
                let (a, z) = (next.starts[t] as usize, next.starts[t + 1] as usize);
                let base = next.splats.as_ptr().wrapping_add(a);
                for line in 0..(z - a).div_ceil(4).min(32) {
                    prefetch(base.wrapping_add(4 * line));
                }
            }
            let mut run = &b.splats[lo..hi];
            while let Some(first) = run.first() {
                let m = first.rect >> 24;
                if m != member {
                    resolve::<SQ>(zbuf, &touched[..n_touched], out_of_sub, local, local_sq, grid.ls == 1, layers);
                    n_touched = 0;
                    member = m;
                }
                let k = depth_test(zbuf, touched, &mut n_touched, run, side);
                run = &run[k..];
            }
        }
        resolve::<SQ>(zbuf, &touched[..n_touched], out_of_sub, local, local_sq, grid.ls == 1, layers);
        if let Some((sums, squares, fresh)) = fold {
            fold_tile(sums, local, if SQ { squares } else { &mut [] }, if SQ { &mut local_sq[..] } else { &mut [] }, fresh);
        }
        true
    }
}

/// The depth test of one entry (a branch-free push of first touches).
#[inline(always)]
fn test(zbuf: &mut [Entry], touched: &mut [u16], n_touched: &mut usize, i: usize, s: &Splat) {
    // SAFETY: callers pass i < side^2 = zbuf.len(); n_touched counts distinct entries, so
    // n_touched <= side^2 < touched.len().
    unsafe {
        let e = *zbuf.get_unchecked(i);
        *touched.get_unchecked_mut(*n_touched) = i as u16;
        *n_touched += usize::from(e.depth == EMPTY.depth);
        // (depth, code) compared as one 128-bit number: a compare and borrow, no branch (the
        // outcome is a coin toss a branch would mispredict).
        let key = |depth: u32, code: u64| (depth as u128) << 64 | code as u128;
        let closer = key(s.depth, s.code) < key(e.depth, e.code);
        *zbuf.get_unchecked_mut(i) = if closer { Entry { code: s.code, depth: s.depth } } else { e };
    }
}

/// Depth-test the leading records of `run` that belong to its first record's member; returns
/// how many. Out of line, so that this loop, where a tile's time goes, keeps its few values in
/// registers: inside the member loop (with the resolve beside it) the compiler kept the record
/// pointer on the stack, and each record waited on its store and reload (frames 0.96x).
#[inline(never)]
fn depth_test(zbuf: &mut [Entry], touched: &mut [u16], n_touched: &mut usize, run: &[Splat], side: usize) -> usize {
    let member = run[0].rect >> 24;
    let mut n = *n_touched;
    for (k, s) in run.iter().enumerate() {
        if s.rect >> 24 != member {
            *n_touched = n;
            return k;
        }
        let x0 = (s.rect & 63) as usize;
        let y0 = ((s.rect >> 12) & 63) as usize;
        if (s.rect ^ (s.rect >> 6)) & 0x3F03F == 0 {
            // One pixel (x1 - 1 == x0, y1 - 1 == y0): the common case at the default
            // particle size.
            test(zbuf, touched, &mut n, y0 * side + x0, s);
        } else {
            n = test_rect(zbuf, touched, n, s, side);
        }
    }
    *n_touched = n;
    run.len()
}

/// [`depth_test`] of a record over several pixels, out of line (its loop's registers would
/// otherwise push the one-pixel loop's onto the stack). Returns the new count of touches.
#[inline(never)]
fn test_rect(zbuf: &mut [Entry], touched: &mut [u16], mut n: usize, s: &Splat, side: usize) -> usize {
    let (x0, y0) = ((s.rect & 63) as usize, ((s.rect >> 12) & 63) as usize);
    let x1 = ((s.rect >> 6) & 63) as usize + 1;
    let y1 = ((s.rect >> 18) & 63) as usize + 1;
    for y in y0..y1 {
        for i in y * side + x0..y * side + x1 {
            test(zbuf, touched, &mut n, i, s);
        }
    }
    n
}

/// Where a tile's members go: added into 32-bit sums in place (a narrow film's tile, or a
/// staging tile folded later), or into the tile's working sums and folded into a wide film's
/// tile at the end of the batch.
enum Into<'a> {
    Stage(&'a mut [[u32; 4]]),
    Fold { sums: &'a mut [[u64; 4]], squares: &'a mut [u64], fresh: bool },
}

/// Add a tile's 32-bit sums (and squared sums) into the film's and clear them. `fresh`: the
/// film has not drawn this tile, so its sums are zero (a wide film's invariant for undrawn
/// tiles: only narrow films leave stale tiles) and are stored rather than added to: a fresh film's pages are then faulted in
/// once, by the stores, instead of twice (a read maps the shared zero page, the write after
/// it copies it).
fn fold_tile(sums: &mut [[u64; 4]], local: &mut [[u32; 4]], squares: &mut [u64], local_sq: &mut [u64], fresh: bool) {
    if fresh {
        for (s, l) in sums.iter_mut().zip(local.iter_mut()) {
            *s = l.map(u64::from);
            *l = [0; 4];
        }
        for (s, l) in squares.iter_mut().zip(local_sq.iter_mut()) {
            *s = *l;
            *l = 0;
        }
    } else {
        for (s, l) in sums.iter_mut().zip(local.iter_mut()) {
            for k in 0..4 {
                s[k] += l[k] as u64;
            }
            *l = [0; 4];
        }
        for (s, l) in squares.iter_mut().zip(local_sq.iter_mut()) {
            *s += *l;
            *l = 0;
        }
    }
}

/// A tile's surfaces: the frame's steps and the tile's first pixel in their order.
type TileLayers<'a> = (&'a Layers, usize);

/// Add a member's nearest records to the sums and clear the entries used (`direct`: the
/// sub-pixels are the output pixels, sub-pixel level 1), composited with the surfaces in
/// front of each: the steps of the output pixel, on its centre's ray, for each of its
/// `L_S^2` sub-pixels (surfaces.rs).
#[inline]
fn resolve<const SQ: bool>(
    zbuf: &mut [Entry],
    touched: &[u16],
    out_of_sub: &[u16],
    sums: &mut [[u32; 4]],
    squares: &mut [u64],
    direct: bool,
    layers: Option<TileLayers>,
) {
    #[inline(always)]
    fn add<const SQ: bool>(zbuf: &mut [Entry], i: usize, o: usize, sums: &mut [[u32; 4]], squares: &mut [u64], layers: Option<TileLayers>) {
        let mut rgb = unpack(zbuf[i].code);
        if let Some((l, base)) = layers {
            // The steps of the output pixel the sub-pixel lies in.
            rgb = l.composite(base + o, zbuf[i].depth, rgb);
        }
        let [r, g, b] = rgb;
        zbuf[i] = EMPTY;
        let s = &mut sums[o];
        s[0] += r;
        s[1] += g;
        s[2] += b;
        s[3] += 1;
        if SQ {
            let (r, g, b) = (r as u64, g as u64, b as u64);
            squares[o] += r * r + g * g + b * b;
        }
    }
    if direct {
        for &i in touched {
            add::<SQ>(zbuf, i as usize, i as usize, sums, squares, layers);
        }
    } else {
        for &i in touched {
            add::<SQ>(zbuf, i as usize, out_of_sub[i as usize] as usize, sums, squares, layers);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use crate::random::Stream;
    use crate::render::{ColourMap, Shading};

    #[test]
    fn tile_division_by_multiply_is_exact() {
        for side in 1..=64u32 {
            let shift = side.is_power_of_two().then(|| side.trailing_zeros());
            let c = Classify { w: 0, h: 0, side, recip: (1u64 << 32).div_ceil(side as u64), shift, tiles_x: 0 };
            for x in (0..1u32 << 20).chain([(1 << 26) - 1, u32::MAX / 64]) {
                assert_eq!(c.div::<false>(x), x / side, "{x} / {side}");
                if shift.is_some() {
                    assert_eq!(c.div::<true>(x), x / side, "{x} / {side} as a shift");
                }
            }
        }
    }

    /// The staging film against independent paths: at sub-pixel level 16 (at most 15 members
    /// between folds, so a call of 40 members folds between batches) against the sum of the
    /// films of each member drawn alone; at level 1 against the per-batch fold of the
    /// noise-tracking path (300 members, two batches), sums and squared sums.
    #[test]
    fn the_staging_film_folds_what_per_member_films_add_up_to() {
        let mut rng = Stream::new(9, 9, 9);
        let members = 300usize;
        let n = 6000;
        let positions: Vec<[f32; 3]> = (0..n).map(|_| [rng.uniform() as f32, rng.uniform() as f32, rng.uniform() as f32]).collect();
        let scalars: Vec<f32> = (0..n).map(|_| rng.uniform() as f32).collect();
        let normals: Vec<u32> = (0..n).map(|_| rng.next_u32() | 1).collect();
        // Members 0..40 of 100 particles each, the others sharing the rest.
        let offsets: Vec<usize> = (0..=members).map(|m| if m <= 40 { 100 * m } else { 4000 + (m - 40) * (n - 4000) / (members - 40) }).collect();
        let table = [[0.1f32, 0.2, 0.9], [0.9, 0.5, 0.1], [0.3, 1.0, 0.2]];
        let colours = ColourMap { table: &table, smin: 0.0, smax: 1.0 };
        let camera = Camera::framing([0.0; 3], [1.0; 3], false);
        let (w, h) = (40usize, 30usize);
        // Footprints of several output pixels: at L_S = 16 a pixel then takes up to 256
        // sub-pixels of each of many members, more than 32 bits hold over 40 members.
        let sigma = 0.15;
        let view = ParticleView { positions: &positions, scalars: &scalars, normals: &normals, member_offsets: &offsets, sigma, first_member: 0 };
        let draw_members = |grid: &Grid, range: std::ops::Range<usize>, squares: bool, ws: &mut Workspace| {
            let proj = Projector::new(&camera, (w * grid.ls) as u32, (h * grid.ls) as u32, sigma);
            let shader = Shader::new(&Shading::default(), proj.forward, &colours);
            let mut sums = vec![[0u64; 4]; grid.sum_len()];
            let mut sq = squares.then(|| vec![0u64; grid.sum_len()]);
            let mut drawn = vec![false; grid.tiles()];
            let target = Target { sums: &mut sums, squares: sq.as_deref_mut(), drawn: &mut drawn, layers: None };
            draw(&view, range, grid, &proj, &shader, target, ws);
            for (t, tile) in sums.chunks(grid.out * grid.out).enumerate() {
                assert_eq!(drawn[t], tile.iter().any(|s| *s != [0; 4]), "tile {t}: drawn flag");
            }
            (sums, sq)
        };
        let grid = Grid::new(w, h, 16);
        let mut ws = Workspace::new(rayon::current_num_threads());
        let (all, _) = draw_members(&grid, 0..40, false, &mut ws);
        let mut summed = vec![[0u64; 4]; grid.sum_len()];
        for m in 0..40 {
            let (one, _) = draw_members(&grid, m..m + 1, false, &mut ws);
            for (s, o) in summed.iter_mut().zip(&one) {
                for k in 0..4 {
                    s[k] += o[k];
                }
            }
        }
        assert!(all.iter().any(|s| s[..3].iter().any(|&c| c > u32::MAX as u64)), "no sum beyond 32 bits");
        assert_eq!(all, summed, "40 members at L_S = 16 against the members drawn one by one");
        assert!(ws.staging.iter().all(|s| *s == [0; 4]), "the staging film is zero between calls");
        let grid = Grid::new(w, h, 1);
        let (staged, _) = draw_members(&grid, 0..members, false, &mut ws);
        let (folded, squares) = draw_members(&grid, 0..members, true, &mut ws);
        assert_eq!(staged, folded, "staging against the per-batch fold");
        assert!(squares.unwrap().iter().any(|&q| q > 0));
    }

    /// A workspace reused across layouts with as many entries and other tiles (64 x 64 pixels
    /// at L_S = 1 and 2) draws what a fresh one does, through the staging film.
    #[test]
    fn the_staging_film_follows_the_tile_layout() {
        let mut rng = Stream::new(10, 10, 10);
        let n = 8000;
        let positions: Vec<[f32; 3]> = (0..n).map(|_| [rng.uniform() as f32, rng.uniform() as f32, rng.uniform() as f32]).collect();
        let scalars: Vec<f32> = (0..n).map(|_| rng.uniform() as f32).collect();
        let normals: Vec<u32> = (0..n).map(|_| rng.next_u32() | 1).collect();
        let offsets: Vec<usize> = (0..=40).map(|m| m * n / 40).collect();
        let table = [[0.1f32, 0.2, 0.9], [0.9, 0.5, 0.1]];
        let colours = ColourMap { table: &table, smin: 0.0, smax: 1.0 };
        let camera = Camera::framing([0.0; 3], [1.0; 3], false);
        let view = ParticleView { positions: &positions, scalars: &scalars, normals: &normals, member_offsets: &offsets, sigma: 0.03, first_member: 0 };
        let run = |ls: usize, ws: &mut Workspace| {
            let grid = Grid::new(64, 64, ls);
            let proj = Projector::new(&camera, (64 * ls) as u32, (64 * ls) as u32, 0.03);
            let shader = Shader::new(&Shading::default(), proj.forward, &colours);
            let mut sums = vec![[0u64; 4]; grid.sum_len()];
            let mut drawn = vec![false; grid.tiles()];
            let target = Target { sums: &mut sums, squares: None, drawn: &mut drawn, layers: None };
            // Batches of 5 members: the staging film.
            draw_in(&view, 0..40, &grid, &proj, &shader, target, ws, 1000, 1 << 15);
            (grid.sum_len(), grid.tiles(), sums)
        };
        let mut ws = Workspace::new(rayon::current_num_threads());
        let (len1, tiles1, _) = run(1, &mut ws);
        let (len2, tiles2, reused) = run(2, &mut ws);
        assert_eq!(len1, len2);
        assert_ne!(tiles1, tiles2);
        let (_, _, fresh) = run(2, &mut Workspace::new(rayon::current_num_threads()));
        assert!(fresh.iter().any(|s| s[3] > 0));
        assert_eq!(reused, fresh);
    }

    /// Random particles of several members, some sizes spanning several tiles, drawn with
    /// small batches and chunks (members split across chunks and batches) against the direct
    /// rasteriser, and at several sub-pixel levels against one batch.
    #[test]
    fn batches_chunks_and_large_footprints_change_nothing() {
        let mut rng = Stream::new(7, 7, 7);
        let n = 30_000;
        let positions: Vec<[f32; 3]> = (0..n).map(|_| [rng.uniform() as f32, rng.uniform() as f32, rng.uniform() as f32]).collect();
        // Quantised scalars and a few depths repeated, so that ties happen.
        let scalars: Vec<f32> = (0..n).map(|_| (rng.uniform() * 8.0).floor() as f32 / 8.0).collect();
        let normals: Vec<u32> = (0..n).map(|i| if i % 7 == 0 { 0 } else { rng.next_u32() | 1 }).collect();
        let offsets: Vec<usize> = [0, 1, 5000, 5001, 12_000, 20_000, n].to_vec();
        let table = [[0.1f32, 0.2, 0.9], [0.9, 0.5, 0.1], [0.3, 1.0, 0.2]];
        let colours = ColourMap { table: &table, smin: 0.0, smax: 1.0 };
        let camera = Camera::framing([0.0; 3], [1.0; 3], false);
        let (w, h) = (70usize, 50usize);
        for sigma in [0.004, 0.05] {
            let view = ParticleView { positions: &positions, scalars: &scalars, normals: &normals, member_offsets: &offsets, sigma, first_member: 0 };
            for ls in [1usize, 2, 3, 9] {
                let grid = Grid::new(w, h, ls);
                let proj = Projector::new(&camera, (w * ls) as u32, (h * ls) as u32, sigma);
                let shader = Shader::new(&Shading::default(), proj.forward, &colours);
                let draw_with = |batch: usize, chunk: usize| {
                    let mut sums = vec![[0u64; 4]; grid.sum_len()];
                    let mut drawn = vec![false; grid.tiles()];
                    let mut ws = Workspace::new(rayon::current_num_threads());
                    let target = Target { sums: &mut sums, squares: None, drawn: &mut drawn, layers: None };
                    draw_in(&view, 0..offsets.len() - 1, &grid, &proj, &shader, target, &mut ws, batch, chunk);
                    for (t, tile) in sums.chunks(grid.out * grid.out).enumerate() {
                        assert!(drawn[t] || tile.iter().all(|s| *s == [0; 4]), "tile {t} has sums but is not marked");
                    }
                    sums
                };
                let whole = draw_with(1 << 20, 1 << 15);
                assert!(whole.iter().any(|s| s[3] > 1), "sigma {sigma}: no pixel hit twice");
                assert_eq!(whole, draw_with(7000, 1000), "sigma {sigma}, L_S {ls}: small batches and chunks");
                assert_eq!(whole, draw_with(1, 333), "sigma {sigma}, L_S {ls}: one member per batch");
                if ls == 1 {
                    let mut direct = vec![[0u64; 4]; grid.sum_len()];
                    let mut drawn = vec![false; grid.tiles()];
                    let target = Target { sums: &mut direct, squares: None, drawn: &mut drawn, layers: None };
                    crate::render::direct::draw(&view, 0..offsets.len() - 1, &grid, &proj, &shader, target);
                    assert_eq!(whole, direct, "sigma {sigma}: tiled vs direct");
                }
            }
        }
    }
}
