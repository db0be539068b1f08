//! Direct rasterisation: each thread draws whole members into a frame-sized Z-buffer.
//!
//! For ensembles (many members, no sub-pixels) this does the least work per particle: one
//! projection, one depth test per covered pixel, one shading per pixel a member covers. The
//! particles of a member are spatially coherent (cells are sampled in Morton order), which
//! keeps the Z-buffer accesses in cache. Threads take contiguous ranges of members and keep
//! their own sums of quantised colours (mod.rs), which merge exactly.

use rayon::prelude::*;

use super::{ceil_clamped, quantise, Sums};
use super::projection::Projector;
use super::shading::Shader;

use crate::particles::ParticleView;

/// The Z-buffer entry of one pixel: the ordering key of the nearest particle so far (depth
/// bits, then scalar bits), its normal, and the member that wrote it (older entries are empty).
#[derive(Clone, Copy, Default)]
#[repr(C, align(16))]
struct Entry {
    key: u64,
    normal: u32,
    stamp: u32,
}

/// One thread's state: its Z-buffer, the pixels its current member touched, its sums.
struct Frame {
    w: usize,
    h: usize,
    zbuf: Vec<Entry>,
    stamp: u32,
    touched: Vec<u32>,
    /// Per pixel: the three colour sums and the hit count, in one 32-byte record.
    sums: Vec<[u64; 4]>,
}

impl Frame {
    fn new(w: usize, h: usize) -> Self {
        Frame {
            w,
            h,
            zbuf: vec![Entry::default(); w * h],
            stamp: 0,
            touched: Vec::new(),
            sums: vec![[0; 4]; w * h],
        }
    }

    fn draw_member(&mut self, particles: &ParticleView, m: usize, proj: &Projector, shader: &Shader) {
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.zbuf.iter_mut().for_each(|e| e.stamp = 0);
            self.stamp = 1;
        }
        let stamp = self.stamp;
        let (wi, hi) = (self.w as i32, self.h as i32);
        let r = particles.member(m);
        let (pos, sca, nor) = (&particles.positions[r.clone()], &particles.scalars[r.clone()], &particles.normals[r]);
        for i in 0..pos.len() {
            let Some((cx, cy, z, w)) = proj.project(pos[i]) else { continue };
            let half = 0.5 * w;
            let (x0, x1) = (ceil_clamped(cx - half - 0.5, 0, wi) as usize, ceil_clamped(cx + half - 0.5, 0, wi) as usize);
            let (y0, y1) = (ceil_clamped(cy - half - 0.5, 0, hi) as usize, ceil_clamped(cy + half - 0.5, 0, hi) as usize);
            // z > 0 in front of the near plane, so its bits order like the value.
            let key = ((z.to_bits() as u64) << 32) | sca[i].to_bits() as u64;
            let normal = nor[i];
            for y in y0..y1 {
                let row = y * self.w;
                for idx in row + x0..row + x1 {
                    let e = &mut self.zbuf[idx];
                    if e.stamp != stamp {
                        self.touched.push(idx as u32);
                        *e = Entry { key, normal, stamp };
                    } else if (key, normal) < (e.key, e.normal) {
                        e.key = key;
                        e.normal = normal;
                    }
                }
            }
        }
        for &idx in &self.touched {
            let idx = idx as usize;
            let e = self.zbuf[idx];
            let c = shader.shade(shader.colour(f32::from_bits(e.key as u32)), e.normal);
            let sum = &mut self.sums[idx];
            for k in 0..3 {
                sum[k] += quantise(c[k]);
            }
            sum[3] += 1;
        }
        self.touched.clear();
    }
}

/// Draw `members` (at sub-pixel level 1) into `sums`.
pub(crate) fn draw(particles: &ParticleView, members: std::ops::Range<usize>, w: usize, h: usize, proj: &Projector, shader: &Shader, sums: &mut Sums) {
    let n = members.len();
    let parts = rayon::current_num_threads().clamp(1, n.max(1));
    let frames: Vec<Frame> = (0..parts)
        .into_par_iter()
        .map(|k| {
            let mut f = Frame::new(w, h);
            for m in members.start + k * n / parts..members.start + (k + 1) * n / parts {
                f.draw_member(particles, m, proj, shader);
            }
            f
        })
        .collect();
    for f in &frames {
        for (i, c) in f.sums.iter().enumerate() {
            for k in 0..3 {
                sums.colour[i][k] += c[k];
            }
            sums.hits[i] += c[3] as u32;
        }
    }
}
