//! Tiled rasterisation: the Z-buffer of a tile stays in cache for every member.
//!
//! A frame is drawn in three passes over the members to draw:
//! 1. project each particle once into a record ([`Splat`], 20 bytes) per screen tile its
//!    footprint overlaps, counting the records per member and tile;
//! 2. bin: scatter the records into slots ordered tile-major, then by member, then by
//!    particle order;
//! 3. for each tile (in parallel), for each member in order: Z-buffer the member's splats
//!    clipped to the tile, shade the touched pixels and add them to the tile's sums.
//!
//! A tile covers `TILE_OUT x TILE_OUT` output pixels, i.e. `TILE_OUT L_S` sub-pixels on a side,
//! so the sub-pixel box filter happens inside the tile and the sums are kept at output
//! resolution (the sub-pixel frame buffer is never allocated whole). Each output pixel is summed
//! by one tile in member order, so the image does not depend on the thread count. Members are
//! processed in batches of at most [`BATCH_SPLATS`] particles to bound the binning memory.

use rayon::prelude::*;

use super::projection::Projector;
use super::shading::Shader;
use super::ColourMap;
use crate::particles::ParticleView;

/// Output pixels per tile side at sub-pixel level 1.
const TILE_OUT: usize = 32;
/// Most particles binned at once (24 + 20 bytes per record while binning: about 180 MB).
const BATCH_SPLATS: usize = 4 << 20;

/// A particle projected to the screen.
#[derive(Clone, Copy, Default)]
#[repr(C)]
struct Splat {
    cx: f32,
    cy: f32,
    z: f32,
    scalar: f32,
    normal: u32,
}

/// The tile layout of a frame.
#[derive(Clone, Copy)]
pub(crate) struct Grid {
    /// Sub-pixel level.
    ls: usize,
    /// Tile side in output pixels and in sub-pixels.
    out: usize,
    sub: usize,
    /// Frame size in sub-pixels and output pixels.
    w: usize,
    h: usize,
    out_w: usize,
    out_h: usize,
    tiles_x: usize,
    tiles_y: usize,
}

/// Lookup tables that replace integer divisions in the per-particle loops.
pub(crate) struct GridTables {
    /// Tile column of each sub-pixel column, tile row of each sub-pixel row.
    col_tile: Vec<u32>,
    row_tile: Vec<u32>,
    /// Output pixel (within the tile) of each sub-pixel of a tile.
    out_of_sub: Vec<u32>,
}

impl Grid {
    pub(crate) fn new(out_w: usize, out_h: usize, ls: usize) -> Self {
        let out = (TILE_OUT / ls).max(1);
        let sub = out * ls;
        let (w, h) = (out_w * ls, out_h * ls);
        Grid { ls, out, sub, w, h, out_w, out_h, tiles_x: w.div_ceil(sub), tiles_y: h.div_ceil(sub) }
    }

    pub(crate) fn tables(&self) -> GridTables {
        GridTables {
            col_tile: (0..self.w).map(|x| (x / self.sub) as u32).collect(),
            row_tile: (0..self.h).map(|y| (y / self.sub) as u32).collect(),
            out_of_sub: (0..self.sub * self.sub)
                .map(|i| ((i / self.sub) / self.ls * self.out + (i % self.sub) / self.ls) as u32)
                .collect(),
        }
    }

    fn tiles(&self) -> usize {
        self.tiles_x * self.tiles_y
    }

    /// The sub-pixel columns (or rows) `[a, b)` whose centres lie in `[c - half, c + half)`,
    /// clipped to `[0, n)`: `a = ceil(c - half - 1/2)`, `b = ceil(c + half - 1/2)`.
    #[inline(always)]
    fn span(c: f32, half: f32, n: usize) -> (usize, usize) {
        let n = n as i32;
        (ceil_clamped(c - half - 0.5, 0, n) as usize, ceil_clamped(c + half - 0.5, 0, n) as usize)
    }

    /// Pixel rectangle `(x0, x1, y0, y1)` of a footprint, or `None` if it covers no pixel.
    #[inline(always)]
    fn footprint(&self, cx: f32, cy: f32, w: f32) -> Option<(usize, usize, usize, usize)> {
        let half = 0.5 * w;
        let (x0, x1) = Self::span(cx, half, self.w);
        let (y0, y1) = Self::span(cy, half, self.h);
        (x0 < x1 && y0 < y1).then_some((x0, x1, y0, y1))
    }

}

impl GridTables {
    /// Tiles overlapped by a pixel rectangle, as `(tx0..=tx1, ty0..=ty1)`.
    #[inline(always)]
    fn tile_span(&self, r: (usize, usize, usize, usize)) -> (usize, usize, usize, usize) {
        (
            self.col_tile[r.0] as usize,
            self.col_tile[r.1 - 1] as usize,
            self.row_tile[r.2] as usize,
            self.row_tile[r.3 - 1] as usize,
        )
    }
}

/// `ceil(v)` clamped to `[lo, hi]`, without a libm call on baseline x86-64.
#[inline(always)]
fn ceil_clamped(v: f32, lo: i32, hi: i32) -> i32 {
    let v = v.clamp(lo as f32, hi as f32);
    let t = v as i32;
    t + i32::from((t as f32) < v)
}

/// Per output pixel: the summed shaded colours and the number of (member, sub-pixel) hits.
pub(crate) struct Sums {
    pub(crate) colour: Vec<[f64; 3]>,
    pub(crate) hits: Vec<u32>,
}

/// Draw `members` into `sums` (all members in the range, in order).
pub(crate) fn draw(
    particles: &ParticleView,
    members: std::ops::Range<usize>,
    grid: &Grid,
    proj: &Projector,
    colours: &ColourMap,
    shader: &Shader,
    sums: &mut Sums,
) {
    let tables = grid.tables();
    // Batches of consecutive members with at most BATCH_SPLATS particles (at least one member).
    let mut start = members.start;
    while start < members.end {
        let mut end = start + 1;
        while end < members.end && particles.member_offsets[end + 1] - particles.member_offsets[start] <= BATCH_SPLATS {
            end += 1;
        }
        draw_batch(particles, start..end, grid, &tables, proj, colours, shader, sums);
        start = end;
    }
}

/// One member's projected particles, in particle order, with the tile of each record.
struct Binned {
    splats: Vec<Splat>,
    tiles: Vec<u32>,
    counts: Vec<u32>,
}

/// Pass 1 for one member: project every particle once, one record per tile it overlaps.
fn project_member(particles: &ParticleView, m: usize, grid: &Grid, tables: &GridTables, proj: &Projector) -> Binned {
    let r = particles.member(m);
    let (pos, sca, nor) = (&particles.positions[r.clone()], &particles.scalars[r.clone()], &particles.normals[r]);
    let mut b = Binned { splats: Vec::with_capacity(pos.len()), tiles: Vec::with_capacity(pos.len()), counts: vec![0; grid.tiles()] };
    for i in 0..pos.len() {
        let Some((cx, cy, z, w)) = proj.project(pos[i]) else { continue };
        let Some(rect) = grid.footprint(cx, cy, w) else { continue };
        let (tx0, tx1, ty0, ty1) = tables.tile_span(rect);
        let s = Splat { cx, cy, z, scalar: sca[i], normal: nor[i] };
        for ty in ty0..=ty1 {
            for tx in tx0..=tx1 {
                let t = ty * grid.tiles_x + tx;
                b.splats.push(s);
                b.tiles.push(t as u32);
                b.counts[t] += 1;
            }
        }
    }
    b
}

/// A pointer that several threads write through at disjoint indices.
#[derive(Clone, Copy)]
struct Disjoint(*mut Splat);
unsafe impl Send for Disjoint {}
unsafe impl Sync for Disjoint {}

#[allow(clippy::too_many_arguments)]
fn draw_batch(
    particles: &ParticleView,
    members: std::ops::Range<usize>,
    grid: &Grid,
    tables: &GridTables,
    proj: &Projector,
    colours: &ColourMap,
    shader: &Shader,
    sums: &mut Sums,
) {
    let nt = grid.tiles();
    let nm = members.len();
    let binned: Vec<Binned> = members.into_par_iter().map(|m| project_member(particles, m, grid, tables, proj)).collect();
    // offsets[t * nm + k]: first slot of member k of the batch in tile t (tile-major, then
    // member, then particle order).
    let mut offsets = vec![0usize; nt * nm + 1];
    let mut acc = 0usize;
    for t in 0..nt {
        for (k, b) in binned.iter().enumerate() {
            offsets[t * nm + k] = acc;
            acc += b.counts[t] as usize;
        }
    }
    offsets[nt * nm] = acc;
    // Pass 2: scatter the records into their tiles. Each member writes only its own slots.
    let mut splats: Vec<Splat> = Vec::with_capacity(acc);
    let out = Disjoint(splats.as_mut_ptr());
    binned.par_iter().enumerate().for_each(|(k, b)| {
        let out = out;
        let mut next: Vec<usize> = (0..nt).map(|t| offsets[t * nm + k]).collect();
        for (s, &t) in b.splats.iter().zip(&b.tiles) {
            let t = t as usize;
            // SAFETY: slot next[t] lies in member k's range of tile t (counted in pass 1),
            // which no other member writes; every slot below `acc` is written exactly once.
            unsafe { out.0.add(next[t]).write(*s) };
            next[t] += 1;
        }
    });
    // SAFETY: all `acc` slots were initialised above.
    unsafe { splats.set_len(acc) };
    drop(binned);
    // Pass 3: tiles.
    let results: Vec<(usize, Vec<[f64; 3]>, Vec<u32>)> = (0..nt)
        .into_par_iter()
        .map(|t| {
            let slots = &offsets[t * nm..=(t + 1) * nm];
            let (colour, hits) = draw_tile(t, &splats, slots, grid, tables, proj, colours, shader, sums);
            (t, colour, hits)
        })
        .collect();
    for (t, colour, hits) in results {
        let (ox, oy) = ((t % grid.tiles_x) * grid.out, (t / grid.tiles_x) * grid.out);
        let ow = grid.out.min(grid.out_w - ox);
        for (row, y) in (oy..(oy + grid.out).min(grid.out_h)).enumerate() {
            let dst = y * grid.out_w + ox;
            sums.colour[dst..dst + ow].copy_from_slice(&colour[row * grid.out..row * grid.out + ow]);
            sums.hits[dst..dst + ow].copy_from_slice(&hits[row * grid.out..row * grid.out + ow]);
        }
    }
}

/// The Z-buffer entry of one sub-pixel of a tile.
#[derive(Clone, Copy)]
struct Nearest {
    z: f32,
    scalar: f32,
    normal: u32,
}

const EMPTY: Nearest = Nearest { z: f32::INFINITY, scalar: 0.0, normal: 0 };

/// Draw every member of the batch into tile `t`, starting from the tile's current sums.
#[allow(clippy::too_many_arguments)]
fn draw_tile(
    t: usize,
    splats: &[Splat],
    slots: &[usize],
    grid: &Grid,
    tables: &GridTables,
    proj: &Projector,
    colours: &ColourMap,
    shader: &Shader,
    sums: &Sums,
) -> (Vec<[f64; 3]>, Vec<u32>) {
    let (sx0, sy0) = ((t % grid.tiles_x) * grid.sub, (t / grid.tiles_x) * grid.sub);
    let (sx1, sy1) = ((sx0 + grid.sub).min(grid.w), (sy0 + grid.sub).min(grid.h));
    let tw = grid.sub;
    let mut zbuf = vec![EMPTY; tw * tw];
    // One spare entry: the branch-free push writes before it knows whether to count.
    let mut touched = vec![0u32; tw * tw + 1];
    let mut n_touched = 0usize;
    // The tile's output pixels, loaded from the running sums (earlier batches).
    let (ox, oy) = (sx0 / grid.ls, sy0 / grid.ls);
    let mut colour = vec![[0.0f64; 3]; grid.out * grid.out];
    let mut hits = vec![0u32; grid.out * grid.out];
    for row in 0..grid.out.min(grid.out_h - oy) {
        for col in 0..grid.out.min(grid.out_w - ox) {
            let src = (oy + row) * grid.out_w + ox + col;
            colour[row * grid.out + col] = sums.colour[src];
            hits[row * grid.out + col] = sums.hits[src];
        }
    }
    for k in 0..slots.len() - 1 {
        for s in &splats[slots[k]..slots[k + 1]] {
            let half = 0.5 * proj.footprint(s.z);
            let (x0, x1) = Grid::span(s.cx, half, grid.w);
            let (y0, y1) = Grid::span(s.cy, half, grid.h);
            let (x0, x1, y0, y1) = (x0.max(sx0), x1.min(sx1), y0.max(sy0), y1.min(sy1));
            for y in y0..y1 {
                let row = (y - sy0) * tw;
                for x in x0..x1 {
                    let i = row + x - sx0;
                    let e = zbuf[i];
                    // First touch of this entry by the member: remember it for the resolve
                    // (a branch-free push; `touched` has room for every entry of the tile).
                    touched[n_touched] = i as u32;
                    n_touched += usize::from(e.z == f32::INFINITY);
                    let closer = (s.z, s.scalar.to_bits(), s.normal) < (e.z, e.scalar.to_bits(), e.normal);
                    zbuf[i] = if closer { Nearest { z: s.z, scalar: s.scalar, normal: s.normal } } else { e };
                }
            }
        }
        // Resolve the member: shade its nearest particles and clear the entries it used.
        for &i in &touched[..n_touched] {
            let i = i as usize;
            let e = zbuf[i];
            let c = shader.shade(colours.colour(e.scalar), e.normal);
            let o = tables.out_of_sub[i] as usize;
            for ch in 0..3 {
                colour[o][ch] += c[ch] as f64;
            }
            hits[o] += 1;
            zbuf[i] = EMPTY;
        }
        n_touched = 0;
    }
    (colour, hits)
}
