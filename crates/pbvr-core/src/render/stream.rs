//! Streaming rendering (the paper's section 7): particles arrive in parts (the cells of a mesh
//! chunk by chunk) and each part is drawn at once into whole-frame Z-buffers kept for a group
//! of members, so the particle set is never held.
//!
//! A member's pixel shows its nearest particle over *all* cells: a minimum, which a film's sums
//! cannot hold (film.rs), so a member stays open, with its own Z-buffer, until every part has
//! been drawn. Per open member and pixel the buffer keeps the key of the nearest particle so
//! far, `(depth bits, colour code)` compared lexicographically: the smaller depth wins and an
//! equal depth goes to the smaller code, the rule of both rasterisers (mod.rs). A minimum over
//! a set does not depend on how the set is cut or ordered, so when the group is closed each
//! member's buffer holds exactly the winners the tiled rasteriser finds with all its particles
//! at once, and the film gets the same sums, bit for bit.
//!
//! Memory: 12 bytes per pixel and open member (a depth and a code), e.g. 3 MB per member at
//! 512 x 512; the caller chooses the group size (members sampled per pass over the cells).
//! Sub-pixel level 1 only (a member's buffer is at output resolution).

use rayon::prelude::*;

use super::projection::Projector;
use super::shading::{unpack, Shader};
use super::surfaces::Layers;
use super::grid::Grid;
use crate::particles::ParticleView;

/// The depth bits of an empty entry (no finite depth has them).
const EMPTY: u32 = u32::MAX;

/// The open members of a streamed frame: one Z-buffer each.
pub(crate) struct Group {
    /// Global ids of the open members.
    pub(crate) members: std::ops::Range<u64>,
    w: usize,
    h: usize,
    /// Per member, `w h` entries each.
    depth: Vec<u32>,
    code: Vec<u64>,
    /// The particle size of the parts drawn (all must agree).
    pub(crate) sigma: Option<f64>,
}

impl Group {
    pub(crate) fn new(members: std::ops::Range<u64>, w: usize, h: usize) -> Self {
        let n = (members.end - members.start) as usize * w * h;
        Group { members, w, h, depth: vec![EMPTY; n], code: vec![0; n], sigma: None }
    }

    /// Bytes held by the buffers.
    pub(crate) fn nbytes(&self) -> usize {
        self.depth.len() * 4 + self.code.len() * 8
    }

    /// The buffers' keys: per open member (in order) and pixel (row-major), the depth bits
    /// and colour code of the nearest particle so far (depth bits `u32::MAX`: none).
    pub(crate) fn keys(&self) -> (&[u32], &[u64]) {
        (&self.depth, &self.code)
    }

    /// Replace the buffers' keys with `depth` and `code` (as [`Group::keys`] gives them):
    /// the winners of the same members over other parts too, composited elsewhere by the
    /// same rule (e.g. over the ranks of a distributed run).
    pub(crate) fn set_keys(&mut self, depth: &[u32], code: &[u64]) -> Result<(), String> {
        if depth.len() != self.depth.len() || code.len() != self.code.len() {
            return Err(format!("{} and {} keys for a group of {} entries", depth.len(), code.len(), self.depth.len()));
        }
        self.depth.copy_from_slice(depth);
        self.code.copy_from_slice(code);
        Ok(())
    }

    /// Draw the members of `particles` (all of them open members of this group) into their
    /// buffers; parallel over members.
    pub(crate) fn draw(&mut self, particles: &ParticleView, proj: &Projector, shader: &Shader) {
        let (w, h) = (self.w, self.h);
        let first = (particles.first_member as u64 - self.members.start) as usize;
        let reps = particles.repetitions();
        let px = w * h;
        let depth = &mut self.depth[first * px..(first + reps) * px];
        let code = &mut self.code[first * px..(first + reps) * px];
        depth.par_chunks_mut(px).zip(code.par_chunks_mut(px)).enumerate().for_each(|(m, (depth, code))| {
            let r = particles.member(m);
            let (pos, sca, nor) = (&particles.positions[r.clone()], &particles.scalars[r.clone()], &particles.normals[r]);
            let mut codes = vec![0u64; pos.len()];
            shader.codes(sca, nor, &mut codes);
            for (&p, &c) in pos.iter().zip(&codes) {
                let ([x0, x1, y0, y1], d) = proj.footprint(p, w as i32, h as i32);
                for y in y0 as usize..y1 as usize {
                    let row = y * w;
                    for i in row + x0 as usize..row + x1 as usize {
                        let (od, oc) = (depth[i], code[i]);
                        if d < od || (d == od && c < oc) {
                            depth[i] = d;
                            code[i] = c;
                        }
                    }
                }
            }
        });
    }

    /// Add every member's winners into the tile-major `sums` (and `squares`) of `grid`, and
    /// mark the tiles drawn.
    pub(crate) fn resolve(&self, grid: &Grid, sums: &mut [[u64; 4]], squares: Option<&mut [u64]>, drawn: &mut [bool], layers: Option<&Layers>) {
        let px = self.w * self.h;
        let n = (self.members.end - self.members.start) as usize;
        let hit = grid.par_pixels(sums, squares, |i, s, mut q| {
            let mut any = false;
            for m in 0..n {
                if self.depth[m * px + i] == EMPTY {
                    continue;
                }
                let mut rgb = unpack(self.code[m * px + i]);
                if let Some(l) = layers {
                    rgb = l.composite(l.index(i % self.w, i / self.w), self.depth[m * px + i], rgb);
                }
                let [r, g, b] = rgb;
                s[0] += r as u64;
                s[1] += g as u64;
                s[2] += b as u64;
                s[3] += 1;
                if let Some(q) = q.as_deref_mut() {
                    let (r, g, b) = (r as u64, g as u64, b as u64);
                    *q += r * r + g * g + b * b;
                }
                any = true;
            }
            any
        });
        for (d, h) in drawn.iter_mut().zip(hit) {
            *d |= h;
        }
    }
}
