//! The particle renderer: projection with the footprint rule, a Z-buffer per ensemble member,
//! deferred shading, and the ensemble (and sub-pixel) average.
//!
//! Footprint rule (docs/CONVENTIONS.md item 3): a particle of size sigma at view depth z
//! projects to a square of side `w = sigma * ppu(z)` pixels centred on its projected centre
//! `(cx, cy)`; it covers exactly the pixels whose centres lie in
//! `[cx - w/2, cx + w/2) x [cy - w/2, cy + w/2)`, i.e. columns
//! `ceil(cx - w/2 - 1/2) .. ceil(cx + w/2 - 1/2)` (end exclusive), so that the expected number
//! of pixels covered is `w^2` for any `w`, including `w < 1`.
//!
//! Each member keeps, per pixel, its nearest particle (smallest depth; ties are broken by the
//! scalar's and the normal's bits, so the result does not depend on the particle order). The
//! pixel is then shaded from that particle's scalar and normal. Per-member colours are
//! quantised to multiples of 2^-24 and summed in f64: every partial sum is exact, so the image
//! is bit-identical for any thread count and any order of the members. The image is
//! `(sum + background * (L - hits)) / L` per pixel, with `L = L_R` (times `L_S^2` after the
//! sub-pixel box filter).

mod shading;

use rayon::prelude::*;

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::geometry::sub;
use crate::particles::ParticleView;
use shading::Shader;
pub use shading::Shading;

#[derive(Clone, Debug)]
pub struct RenderOptions {
    pub width: u32,
    pub height: u32,
    /// Sub-pixel level L_S: render at L_S times the resolution and box-filter (paper sec. 5.1).
    pub subpixel: u32,
    pub background: [f32; 3],
    pub shading: Shading,
    /// Draw only the first `k` members (level of detail); `None` draws all.
    pub members: Option<usize>,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            width: 512,
            height: 512,
            subpixel: 1,
            background: [0.0; 3],
            shading: Shading::default(),
            members: None,
        }
    }
}

/// The colour map as the renderer reads it: a table over `[smin, smax]`, linear between entries.
#[derive(Clone, Copy, Debug)]
pub struct ColourMap<'a> {
    pub table: &'a [[f32; 3]],
    pub smin: f64,
    pub smax: f64,
}

impl ColourMap<'_> {
    #[inline]
    fn colour(&self, s: f32) -> [f32; 3] {
        let n = self.table.len();
        let scale = (n - 1) as f64 / (self.smax - self.smin);
        let t = ((s as f64 - self.smin) * scale).clamp(0.0, (n - 1) as f64);
        let i = (t as usize).min(n - 2);
        let f = (t - i as f64) as f32;
        let (a, b) = (self.table[i], self.table[i + 1]);
        [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])]
    }
}

/// An RGB float image, row 0 at the top, `rgb[(j * width + i) * 3 + c]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<f32>,
    /// Members drawn.
    pub members: usize,
}

/// Projection of world points to the screen in f32 (particle positions are f32).
#[derive(Clone, Copy)]
struct Projector {
    origin: [f64; 3],
    right: [f32; 3],
    up: [f32; 3],
    forward: [f32; 3],
    half_w: f32,
    half_h: f32,
    /// Orthographic: pixels per unit; perspective: pixels per unit at depth 1.
    k: f32,
    perspective: bool,
    near: f32,
    sigma: f32,
}

impl Projector {
    fn new(camera: &Camera, width: u32, height: u32, sigma: f64) -> Self {
        let (r, u, f) = camera.basis();
        let c = |v: [f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
        let perspective = !camera.parallel_projection;
        let distance = crate::geometry::norm(sub(camera.focal_point, camera.position));
        Projector {
            origin: camera.position,
            right: c(r),
            up: c(u),
            forward: c(f),
            half_w: width as f32 * 0.5,
            half_h: height as f32 * 0.5,
            k: if perspective { camera.pixels_per_unit(1.0, height) as f32 } else { camera.pixels_per_unit(0.0, height) as f32 },
            perspective,
            near: if perspective { (1e-4 * distance) as f32 } else { f32::NEG_INFINITY },
            sigma: sigma as f32,
        }
    }

    /// `(cx, cy, depth, w)` of a particle, or `None` in front of the near plane.
    #[inline(always)]
    fn project(&self, p: [f32; 3]) -> Option<(f32, f32, f32, f32)> {
        let d = [
            (p[0] as f64 - self.origin[0]) as f32,
            (p[1] as f64 - self.origin[1]) as f32,
            (p[2] as f64 - self.origin[2]) as f32,
        ];
        let dot = |a: [f32; 3]| a[0] * d[0] + a[1] * d[1] + a[2] * d[2];
        let z = dot(self.forward);
        if z <= self.near {
            return None;
        }
        let ppu = if self.perspective { self.k / z } else { self.k };
        Some((self.half_w + dot(self.right) * ppu, self.half_h - dot(self.up) * ppu, z, self.sigma * ppu))
    }
}

/// The Z-buffer entry of one pixel for the member being drawn, packed so that a depth test
/// touches one cache line.
#[derive(Clone, Copy, Default)]
#[repr(C, align(16))]
struct Pixel {
    depth: f32,
    scalar: f32,
    normal: u32,
    /// The member (counted per frame) that last wrote this entry; older entries are empty.
    stamp: u32,
    /// Members that covered this pixel, and the sum of their quantised colours: kept beside
    /// the Z-buffer entry so that resolving a member touches one record per pixel.
    hits: u32,
    sum: [f64; 3],
}

/// One thread's buffers: the Z-buffer of the member being drawn and the running sums.
struct Frame {
    width: usize,
    height: usize,
    pixels: Vec<Pixel>,
    current: u32,
    touched: Vec<u32>,
}

/// Quantisation step of per-member colours: sums of up to 2^29 members stay exact in f64.
const QUANTUM: f32 = 16_777_216.0; // 2^24

/// `ceil(v)` clamped to `[lo, hi]`, without a libm call on baseline x86-64.
#[inline(always)]
fn ceil_clamped(v: f32, lo: i32, hi: i32) -> i32 {
    let v = v.clamp(lo as f32, hi as f32);
    let t = v as i32;
    t + i32::from((t as f32) < v)
}

impl Frame {
    fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        Frame {
            width,
            height,
            pixels: vec![Pixel::default(); n],
            current: 0,
            touched: Vec::new(),
        }
    }

    #[inline(always)]
    fn splat(&mut self, cx: f32, cy: f32, z: f32, w: f32, s: f32, n: u32) {
        let half = 0.5 * w;
        let (wi, hi) = (self.width as i32, self.height as i32);
        let x0 = ceil_clamped(cx - half - 0.5, 0, wi);
        let x1 = ceil_clamped(cx + half - 0.5, 0, wi);
        let y0 = ceil_clamped(cy - half - 0.5, 0, hi);
        let y1 = ceil_clamped(cy + half - 0.5, 0, hi);
        for y in y0..y1 {
            let row = y as usize * self.width;
            for idx in row + x0 as usize..row + x1 as usize {
                let px = &mut self.pixels[idx];
                if px.stamp != self.current {
                    px.stamp = self.current;
                    self.touched.push(idx as u32);
                } else if (z, s.to_bits(), n) >= (px.depth, px.scalar.to_bits(), px.normal) {
                    continue;
                }
                px.depth = z;
                px.scalar = s;
                px.normal = n;
            }
        }
    }

    fn draw_member(&mut self, particles: &ParticleView, m: usize, proj: &Projector, colours: &ColourMap, shader: &Shader) {
        self.current = self.current.wrapping_add(1);
        if self.current == 0 {
            self.pixels.iter_mut().for_each(|p| p.stamp = 0);
            self.current = 1;
        }
        let range = particles.member(m);
        let pos = &particles.positions[range.clone()];
        let sca = &particles.scalars[range.clone()];
        let nor = &particles.normals[range];
        for i in 0..pos.len() {
            if let Some((cx, cy, z, w)) = proj.project(pos[i]) {
                self.splat(cx, cy, z, w, sca[i], nor[i]);
            }
        }
        for &idx in &self.touched {
            let px = &mut self.pixels[idx as usize];
            let c = shader.shade(colours.colour(px.scalar), px.normal);
            for k in 0..3 {
                // c is in [0, 1]: round to the quantum by truncating c Q + 1/2.
                px.sum[k] += ((c[k] * QUANTUM + 0.5) as u32) as f64 * (1.0 / QUANTUM as f64);
            }
            px.hits += 1;
        }
        self.touched.clear();
    }
}

/// Render the ensemble average of `particles` on the current thread pool.
pub fn render(particles: &ParticleView, colours: &ColourMap, camera: &Camera, opts: &RenderOptions) -> Result<Image> {
    camera.validate()?;
    if opts.width == 0 || opts.height == 0 || opts.width > 16384 || opts.height > 16384 {
        return Err(Error::Invalid(format!("image size {}x{} is outside 1..16384", opts.width, opts.height)));
    }
    if opts.subpixel == 0 || opts.subpixel > 64 {
        return Err(Error::Invalid(format!("sub-pixel level {} is outside 1..64", opts.subpixel)));
    }
    if colours.table.len() < 2 || !(colours.smax > colours.smin) {
        return Err(Error::Invalid("the colour map needs 2+ entries and a non-empty range".into()));
    }
    let n = particles.positions.len();
    if particles.scalars.len() != n || particles.normals.len() != n {
        return Err(Error::Invalid("particle arrays differ in length".into()));
    }
    let reps = particles.repetitions();
    if reps == 0 || particles.member_offsets[0] != 0 || particles.member_offsets[reps] != n
        || particles.member_offsets.windows(2).any(|w| w[0] > w[1])
    {
        return Err(Error::Invalid("member offsets must run from 0 to the particle count".into()));
    }
    let members = opts.members.unwrap_or(reps).clamp(1, reps);
    let ls = opts.subpixel as usize;
    let (w, h) = (opts.width as usize * ls, opts.height as usize * ls);
    let proj = Projector::new(camera, w as u32, h as u32, particles.sigma);
    let shader = Shader::new(&opts.shading, proj.forward);
    // One frame per thread over a contiguous range of members; the sums are exact, so the
    // split does not change a bit of the result.
    let parts = rayon::current_num_threads().clamp(1, members);
    let frames: Vec<Frame> = (0..parts)
        .into_par_iter()
        .map(|k| {
            let mut f = Frame::new(w, h);
            for m in k * members / parts..(k + 1) * members / parts {
                f.draw_member(particles, m, &proj, colours, &shader);
            }
            f
        })
        .collect();
    let mut frames = frames.into_iter();
    let mut frame = frames.next().expect("at least one member");
    for b in frames {
        for (x, y) in frame.pixels.iter_mut().zip(&b.pixels) {
            x.hits += y.hits;
            for k in 0..3 {
                x.sum[k] += y.sum[k];
            }
        }
    }
    // Average over members, then the L_S x L_S box filter.
    let (ow, oh) = (opts.width as usize, opts.height as usize);
    let total = (members * ls * ls) as f64;
    let mut rgb = vec![0.0f32; ow * oh * 3];
    rgb.par_chunks_mut(ow * 3).enumerate().for_each(|(j, row)| {
        for i in 0..ow {
            let mut acc = [0.0f64; 3];
            let mut hits = 0u64;
            for sy in 0..ls {
                for sx in 0..ls {
                    let idx = (j * ls + sy) * w + i * ls + sx;
                    let px = &frame.pixels[idx];
                    for k in 0..3 {
                        acc[k] += px.sum[k];
                    }
                    hits += px.hits as u64;
                }
            }
            let miss = total - hits as f64;
            for k in 0..3 {
                row[3 * i + k] = ((acc[k] + opts.background[k] as f64 * miss) / total) as f32;
            }
        }
    });
    Ok(Image { width: opts.width, height: opts.height, rgb, members })
}

