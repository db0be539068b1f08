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
//! resolution (the sub-pixel frame buffer is never allocated whole). Members are
//! processed in batches of at most [`BATCH_SPLATS`] particles to bound the binning memory.

use rayon::prelude::*;

use super::{ceil_clamped, quantise, Sums};
use super::projection::Projector;
use super::shading::Shader;
use crate::particles::ParticleView;

/// Output pixels per tile side at sub-pixel level 1.
const TILE_OUT: usize = 32;
/// Most particles binned at once (24 + 20 bytes per record while binning: about 180 MB).
const BATCH_SPLATS: usize = 4 << 20;

/// A particle projected into one tile: the sub-pixels it covers there, `[x0, x1) x [y0, y1)`
/// relative to the tile's corner (a tile side is at most 64 sub-pixels), its depth as ordered
/// bits (positive f32 compare like u32) and its payload. 16 bytes.
#[derive(Clone, Copy, Default)]
#[repr(C)]
struct Splat {
    rect: [u8; 4],
    depth: u32,
    scalar: f32,
    normal: u32,
}

impl Splat {
    /// The Z-buffer key: nearer first, ties by the scalar's then the normal's bits (a total
    /// order, so the nearest particle does not depend on the particle order).
    #[inline(always)]
    fn key(&self) -> (u64, u32) {
        (((self.depth as u64) << 32) | self.scalar.to_bits() as u64, self.normal)
    }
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
}

impl GridTables {
}

/// Draw `members` into `sums` (all members in the range, in order).
pub(crate) fn draw(
    particles: &ParticleView,
    members: std::ops::Range<usize>,
    grid: &Grid,
    proj: &Projector,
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
        draw_batch(particles, start..end, grid, &tables, proj, shader, sums);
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
///
/// Written for the common case of a footprint within one tile without unpredictable
/// branches: the record is always written and the count advanced by whether it covers a pixel.
fn project_member(particles: &ParticleView, m: usize, grid: &Grid, tables: &GridTables, proj: &Projector) -> Binned {
    let r = particles.member(m);
    let (pos, sca, nor) = (&particles.positions[r.clone()], &particles.scalars[r.clone()], &particles.normals[r]);
    let mut splats = vec![Splat::default(); pos.len() + 1];
    let mut tiles = vec![0u32; pos.len() + 1];
    let mut counts = vec![0u32; grid.tiles()];
    let mut n = 0usize;
    let (wi, hi) = (grid.w as i32, grid.h as i32);
    for i in 0..pos.len() {
        let Some((cx, cy, z, w)) = proj.project(pos[i]) else { continue };
        let half = 0.5 * w;
        let x0 = ceil_clamped(cx - half - 0.5, 0, wi) as usize;
        let x1 = ceil_clamped(cx + half - 0.5, 0, wi) as usize;
        let y0 = ceil_clamped(cy - half - 0.5, 0, hi) as usize;
        let y1 = ceil_clamped(cy + half - 0.5, 0, hi) as usize;
        let covers = x0 < x1 && y0 < y1;
        let (tx0, tx1) = (tables.col_tile[x0.min(grid.w - 1)] as usize, tables.col_tile[x1.max(1) - 1] as usize);
        let (ty0, ty1) = (tables.row_tile[y0.min(grid.h - 1)] as usize, tables.row_tile[y1.max(1) - 1] as usize);
        // z > 0 (in front of the near plane), so its bits order like the value.
        let mut s = Splat { rect: [0; 4], depth: z.to_bits(), scalar: sca[i], normal: nor[i] };
        if tx0 == tx1 && ty0 == ty1 {
            let (ox, oy) = (tx0 * grid.sub, ty0 * grid.sub);
            s.rect = [x0.saturating_sub(ox) as u8, x1.saturating_sub(ox) as u8, y0.saturating_sub(oy) as u8, y1.saturating_sub(oy) as u8];
            let t = ty0 * grid.tiles_x + tx0;
            splats[n] = s;
            tiles[n] = t as u32;
            counts[t] += u32::from(covers);
            n += usize::from(covers);
        } else if covers {
            for ty in ty0..=ty1 {
                let oy = ty * grid.sub;
                for tx in tx0..=tx1 {
                    let ox = tx * grid.sub;
                    let t = ty * grid.tiles_x + tx;
                    s.rect = [
                        (x0.max(ox) - ox) as u8,
                        (x1.min(ox + grid.sub) - ox) as u8,
                        (y0.max(oy) - oy) as u8,
                        (y1.min(oy + grid.sub) - oy) as u8,
                    ];
                    // Keep room for one record per remaining particle (the single-tile path
                    // writes without checking).
                    let need = n + 1 + (pos.len() - i);
                    if need > splats.len() {
                        splats.resize(need.max(2 * splats.len()), Splat::default());
                        tiles.resize(need.max(2 * tiles.len()), 0);
                    }
                    splats[n] = s;
                    tiles[n] = t as u32;
                    counts[t] += 1;
                    n += 1;
                }
            }
        }
    }
    splats.truncate(n);
    tiles.truncate(n);
    Binned { splats, tiles, counts }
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
    let results: Vec<(usize, Vec<[u64; 3]>, Vec<u32>)> = (0..nt)
        .into_par_iter()
        .map(|t| {
            let slots = &offsets[t * nm..=(t + 1) * nm];
            let (colour, hits) = draw_tile(t, &splats, slots, grid, tables, shader, sums);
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

/// An empty Z-buffer entry (farther than any particle).
const EMPTY: Splat = Splat { rect: [0; 4], depth: u32::MAX, scalar: 0.0, normal: 0 };

/// Draw every member of the batch into tile `t`, starting from the tile's current sums.
#[allow(clippy::too_many_arguments)]
fn draw_tile(
    t: usize,
    splats: &[Splat],
    slots: &[usize],
    grid: &Grid,
    tables: &GridTables,
    shader: &Shader,
    sums: &Sums,
) -> (Vec<[u64; 3]>, Vec<u32>) {
    let (sx0, sy0) = ((t % grid.tiles_x) * grid.sub, (t / grid.tiles_x) * grid.sub);
    let tw = grid.sub;
    let mut zbuf = vec![EMPTY; tw * tw];
    // One spare entry: the branch-free push writes before it knows whether to count.
    let mut touched = vec![0u32; tw * tw + 1];
    let mut n_touched = 0usize;
    // The tile's output pixels, loaded from the running sums (earlier batches).
    let (ox, oy) = (sx0 / grid.ls, sy0 / grid.ls);
    let mut colour = vec![[0u64; 3]; grid.out * grid.out];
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
            let [x0, x1, y0, y1] = s.rect;
            let key = s.key();
            for y in y0 as usize..y1 as usize {
                let row = y * tw;
                for x in x0 as usize..x1 as usize {
                    let i = row + x;
                    let e = zbuf[i];
                    // First touch of this entry by the member: remember it for the resolve
                    // (a branch-free push; `touched` has room for every entry of the tile).
                    touched[n_touched] = i as u32;
                    n_touched += usize::from(e.depth == EMPTY.depth);
                    let closer = key < e.key();
                    zbuf[i] = if closer { *s } else { e };
                }
            }
        }
        // Resolve the member: shade its nearest particles and clear the entries it used.
        for &i in &touched[..n_touched] {
            let i = i as usize;
            let e = zbuf[i];
            let c = shader.shade(shader.colour(e.scalar), e.normal);
            let o = tables.out_of_sub[i] as usize;
            for ch in 0..3 {
                colour[o][ch] += quantise(c[ch]);
            }
            hits[o] += 1;
            zbuf[i] = EMPTY;
        }
        n_touched = 0;
    }
    (colour, hits)
}
