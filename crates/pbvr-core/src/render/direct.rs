//! Direct rasterisation: each thread draws whole members into a frame-sized Z-buffer.
//!
//! The simplest form of the rule, kept as an independent check on the tiled rasteriser (the
//! default; same bits). Per member, after the member's colour codes are computed (shading.rs),
//! two passes:
//! 1. depth test: each particle is projected once and, for each pixel of its footprint, its
//!    key `depth bits << 32 | index in the member` replaces the pixel's entry if smaller (one
//!    64-bit minimum; `z > 0` in front of the near plane, so the bits of `z` order like `z`).
//!    A pixel seen for the first time in this member is appended to the member's list of
//!    touched pixels (branch-free: the index is always written, the count advances only for
//!    an empty entry). Equal depths, which the index must not decide, go to [`tie`], which
//!    keeps the smaller colour code as the tiled rasteriser does, so the winner does not
//!    depend on the particle order.
//! 2. accumulation: each touched pixel adds its winner's code to the pixel's sums, and the
//!    entry is emptied again (no per-member clear of the frame).
//!
//! The particles of a member are spatially coherent (cells are sampled in Morton order),
//! which keeps the Z-buffer and sum accesses in cache. Threads take contiguous ranges of
//! members and keep their own sums, which merge exactly. A thread's sums are 32-bit (16
//! bytes per pixel, half the cache footprint of 64-bit sums) and are folded into 64-bit ones
//! every [`FOLD`] members, before they could overflow.

use rayon::prelude::*;

use super::projection::Projector;
use super::shading::{unpack, Shader};
use super::surfaces::Layers;
use super::grid::{Grid, Target};

use crate::particles::ParticleView;

/// An empty Z-buffer entry (no finite depth has these bits).
const EMPTY: u64 = u64::MAX;

/// Members a thread adds into its 32-bit sums before folding them into 64-bit ones: a member
/// adds at most 2^20 quanta per channel and pixel, and 4095 * 2^20 < 2^32.
const FOLD: u32 = 4095;

/// One thread's state: its Z-buffer, the pixels its current member touched, its sums.
struct Frame {
    w: usize,
    h: usize,
    zbuf: Vec<u64>,
    /// One slot per pixel and one spare, for the branch-free append.
    touched: Vec<u32>,
    /// The current member's colour codes (shading.rs), one per particle.
    codes: Vec<u64>,
    /// Per pixel: the three colour sums and the hit count of the members since the last fold.
    sums: Vec<[u32; 4]>,
    pending: u32,
    /// Folded sums (allocated at the first fold).
    wide: Vec<[u64; 4]>,
    /// Squared sums `|q|^2` per pixel (noise tracking; empty otherwise).
    squares: Vec<u64>,
}

impl Frame {
    fn new(w: usize, h: usize, track_noise: bool) -> Self {
        Frame {
            w,
            h,
            zbuf: vec![EMPTY; w * h],
            touched: vec![0; w * h + 1],
            codes: Vec::new(),
            sums: vec![[0; 4]; w * h],
            pending: 0,
            wide: Vec::new(),
            squares: if track_noise { vec![0; w * h] } else { Vec::new() },
        }
    }

    fn draw_member(&mut self, particles: &ParticleView, m: usize, proj: &Projector, shader: &Shader, layers: Option<&Layers>) {
        let r = particles.member(m);
        let (pos, sca, nor) = (&particles.positions[r.clone()], &particles.scalars[r.clone()], &particles.normals[r]);
        let (wi, hi) = (self.w as i32, self.h as i32);
        self.codes.clear();
        self.codes.resize(pos.len(), 0);
        shader.codes(sca, nor, &mut self.codes);
        let codes = &self.codes[..];
        let zbuf = &mut self.zbuf[..];
        let touched = &mut self.touched[..];
        let mut count = 0usize;
        for (i, &p) in pos.iter().enumerate() {
            let ([x0, x1, y0, y1], depth) = proj.footprint(p, wi, hi);
            let (x0, x1, y0, y1) = (x0 as usize, x1 as usize, y0 as usize, y1 as usize);
            let key = ((depth as u64) << 32) | i as u64;
            for y in y0..y1 {
                let row = y * self.w;
                for idx in row + x0..row + x1 {
                    // SAFETY: x1 <= w and y1 <= h, so idx < w h = zbuf.len(); count is at most
                    // the number of distinct pixels touched so far, so count <= w h, and
                    // touched has w h + 1 slots.
                    unsafe {
                        let old = *zbuf.get_unchecked(idx);
                        *touched.get_unchecked_mut(count) = idx as u32;
                        count += usize::from(old == EMPTY);
                        *zbuf.get_unchecked_mut(idx) = if (old ^ key) >> 32 != 0 { old.min(key) } else { tie(old, key, codes) };
                    }
                }
            }
        }
        let sums = &mut self.sums[..];
        let squares = &mut self.squares[..];
        for &idx in &touched[..count] {
            let idx = idx as usize;
            let j = zbuf[idx] as u32 as usize;
            let depth = (zbuf[idx] >> 32) as u32;
            zbuf[idx] = EMPTY;
            let mut rgb = unpack(codes[j]);
            if let Some(l) = layers {
                rgb = l.composite(l.index(idx % self.w, idx / self.w), depth, rgb);
            }
            let [r, g, b] = rgb;
            let s = &mut sums[idx];
            s[0] += r;
            s[1] += g;
            s[2] += b;
            s[3] += 1;
            if let Some(q) = squares.get_mut(idx) {
                let (r, g, b) = (r as u64, g as u64, b as u64);
                *q += r * r + g * g + b * b;
            }
        }
        self.pending += 1;
        if self.pending == FOLD {
            self.fold();
        }
    }

    /// Add the 32-bit sums into the 64-bit ones and clear them.
    fn fold(&mut self) {
        if self.wide.is_empty() {
            self.wide = vec![[0; 4]; self.w * self.h];
        }
        for (w, s) in self.wide.iter_mut().zip(self.sums.iter_mut()) {
            for k in 0..4 {
                w[k] += s[k] as u64;
            }
            *s = [0; 4];
        }
        self.pending = 0;
    }
}

/// The entry of two equal depths: the smaller colour code, as in the tiled rasteriser
/// (equal codes show alike, so either may stay).
#[cold]
#[inline(never)]
fn tie(old: u64, key: u64, codes: &[u64]) -> u64 {
    let order = |e: u64| codes[e as u32 as usize];
    if order(key) < order(old) {
        key
    } else {
        old
    }
}

/// Draw `members` (at sub-pixel level 1) into the tile-major sums of `grid` (and squared
/// sums, if the target has them).
pub(crate) fn draw(particles: &ParticleView, members: std::ops::Range<usize>, grid: &Grid, proj: &Projector, shader: &Shader, target: Target) {
    let Target { sums, squares, drawn, layers } = target;
    drawn.fill(true);
    let track_noise = squares.is_some();
    let (w, h) = (grid.out_w, grid.out_h);
    let n = members.len();
    let parts = rayon::current_num_threads().clamp(1, n.max(1));
    let frames: Vec<Frame> = (0..parts)
        .into_par_iter()
        .map(|k| {
            let mut f = Frame::new(w, h, track_noise);
            for m in members.start + k * n / parts..members.start + (k + 1) * n / parts {
                f.draw_member(particles, m, proj, shader, layers);
            }
            f
        })
        .collect();
    // Merge the threads' sums, in parallel over tiles.
    grid.par_pixels(sums, squares, |i, s, mut q| {
        for f in &frames {
            if let Some(q) = q.as_deref_mut() {
                *q += f.squares[i];
            }
            let narrow = f.sums[i];
            let wide = f.wide.get(i).copied().unwrap_or_default();
            for c in 0..4 {
                s[c] += narrow[c] as u64 + wide[c];
            }
        }
        true
    });
}
