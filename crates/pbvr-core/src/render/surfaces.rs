//! Surfaces in the ensemble: per pixel, the opacity steps of the surfaces its central ray
//! crosses, composited with each member's nearest particle (docs/CONVENTIONS.md item 22).
//!
//! A surface of opacity `alpha` and shaded colour `c'` crossed at view depth `z_s` is an
//! opacity step of the ray: the colour gains `T alpha c'` and the transmittance `T` becomes
//! `T (1 - alpha)`. With the surfaces of a pixel sorted by depth, `z_0 <= z_1 <= ...`, their
//! prefix composites are
//!
//! ```text
//! P_0 = 0, T_0 = 1,    P_{k+1} = P_k + T_k alpha_k c'_k,    T_{k+1} = T_k (1 - alpha_k)
//! ```
//!
//! and a member whose nearest particle lies at depth `d` with colour `q` (or which has none:
//! `d = inf`, `q` = the background) shows
//!
//! ```text
//! x = P_k + T_k q,     k = #{ j : z_j <= d }    (the surfaces in front of the particle)
//! ```
//!
//! This is stochastic transparency (draw each surface into a member with probability
//! `alpha`, keyed random numbers) with the coin flips integrated out: the coins are
//! independent of the particles, so `E[x]` over the coins is exactly the formula, and the
//! expectation over the members is the emission-absorption integral with the steps (the
//! reference renderer's). It needs no random numbers, adds no noise of its own, and a pixel's
//! steps are evaluated at its centre, so a surface looks the same at any zoom and any particle
//! size.
//!
//! The steps are computed once per view ([`Layers::build`]): each triangle is rasterised at
//! pixel centres in fixed point (1/256 pixel, exact integer edge functions with a top-left
//! rule, so a pixel on an edge two triangles share is drawn once), and each covered pixel
//! intersects its ray with the triangle in f64 for the depth and barycentric coordinates (the
//! normal and scalar are interpolated from the vertices; perspective-correct by
//! construction). `P` is kept in colour quanta (2^-20) and `T` in units of 2^-24, and the
//! composite is integer arithmetic, so images stay bit-identical for any thread count and
//! either rasteriser.

use rayon::prelude::*;

use super::shading::Shader;
use super::grid::Grid;
use super::{ColourMap, Shading};
use crate::camera::Camera;
use crate::geometry::{add, cross, dot, norm, scale, sub, Vec3};
use crate::surface::{Surface, SurfaceColour};

/// The transmittance unit: `T` is stored as a multiple of 2^-24.
pub(crate) const T_ONE: u32 = 1 << 24;

/// One step of a pixel: its depth (f32 bits, ordered like the value), and the composite of it
/// and every step in front: `P_{k+1}` in quanta, `T_{k+1}` in units of 2^-24.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Step {
    pub(crate) depth: u32,
    pub(crate) p: [u32; 3],
    pub(crate) t: u32,
}

/// The steps of every pixel of a frame, in the film's tile-major order (tiles.rs: tile by
/// tile, rows within a tile), so that a tile's draw reads its own run: pixel `i` owns
/// `steps[starts[i]..starts[i + 1]]`, sorted by depth.
#[derive(Clone, Debug, PartialEq)]
pub struct Layers {
    /// Tile side (output pixels) and tiles per row of the film.
    out: usize,
    tiles_x: usize,
    starts: Vec<u32>,
    steps: Vec<Step>,
    /// Triangles drawn and pixel steps made (for `--stats`).
    pub triangles: u64,
    pub fragments: u64,
}

/// A pixel's step before compositing: depth bits, shaded colour, opacity, and the order of
/// equal depths (surface, triangle).
#[derive(Clone, Copy)]
struct Fragment {
    pixel: u32,
    depth: u32,
    colour: [f32; 3],
    alpha: f32,
    order: u64,
}

/// Screen coordinates are snapped to 1/256 pixel.
const SUBPIXEL_BITS: u32 = 8;

impl Layers {
    /// The steps of `surfaces` seen by `camera` in a `width x height` frame, shaded with
    /// `shading` (colour map `colours` for surfaces coloured by their scalars). Perspective
    /// crossings nearer than `near` (view depth) are dropped, as particles there are.
    pub(crate) fn build(surfaces: &[Surface], camera: &Camera, grid: &Grid, shading: &Shading, colours: &ColourMap, near: f64) -> Layers {
        let (width, height) = (grid.out_w, grid.out_h);
        let (right, up, forward) = camera.basis();
        let view = View {
            eye: camera.position,
            right,
            up,
            forward,
            half_w: width as f64 * 0.5,
            half_h: height as f64 * 0.5,
            k: if camera.parallel_projection { camera.pixels_per_unit(0.0, height as u32) } else { camera.pixels_per_unit(1.0, height as u32) },
            perspective: !camera.parallel_projection,
            near: if camera.parallel_projection { f64::NEG_INFINITY } else { near },
            width,
            height,
            out: grid.out,
            tiles_x: grid.tiles_x,
        };
        let shader = Shader::new(shading, [forward[0] as f32, forward[1] as f32, forward[2] as f32], colours);
        // Every triangle of every surface, in order, in chunks drawn in parallel.
        let jobs: Vec<(usize, usize)> = surfaces
            .iter()
            .enumerate()
            // A surface of opacity 0 changes no pixel: it makes no step.
            .filter(|(_, surf)| surf.alpha > 0.0)
            .flat_map(|(s, surf)| (0..surf.mesh.triangles.len()).step_by(4096).map(move |t| (s, t)))
            .collect();
        let parts: Vec<Vec<Fragment>> = jobs
            .par_iter()
            .map(|&(s, t0)| {
                let surf = &surfaces[s];
                let mut out = Vec::new();
                for t in t0..(t0 + 4096).min(surf.mesh.triangles.len()) {
                    view.triangle(surf, s, t, shading, &shader, &mut out);
                }
                out
            })
            .collect();
        let fragments: u64 = parts.iter().map(|p| p.len() as u64).sum();
        // Counting sort by pixel (stable: surface and triangle order within a pixel).
        let n = grid.sum_len();
        let mut starts = vec![0u32; n + 1];
        for f in parts.iter().flatten() {
            starts[f.pixel as usize + 1] += 1;
        }
        for i in 0..n {
            starts[i + 1] += starts[i];
        }
        let mut next = starts[..n].to_vec();
        let empty = Fragment { pixel: 0, depth: 0, colour: [0.0; 3], alpha: 0.0, order: 0 };
        let mut sorted = vec![empty; fragments as usize];
        for f in parts.into_iter().flatten() {
            let slot = &mut next[f.pixel as usize];
            sorted[*slot as usize] = f;
            *slot += 1;
        }
        // Per pixel: sort by depth (then by the fixed order) and composite front to back. A
        // chunk of consecutive pixels owns a contiguous run of the steps.
        let pixels: Vec<usize> = (0..n).step_by(4096).collect();
        let steps: Vec<Step> = pixels
            .par_iter()
            .flat_map_iter(|&i0| {
                let i1 = (i0 + 4096).min(n);
                let mut out = Vec::with_capacity((starts[i1] - starts[i0]) as usize);
                let mut run: Vec<Fragment> = Vec::new();
                for i in i0..i1 {
                    run.clear();
                    run.extend_from_slice(&sorted[starts[i] as usize..starts[i + 1] as usize]);
                    run.sort_unstable_by_key(|f| (f.depth, f.order));
                    let (mut p, mut t) = ([0.0f64; 3], 1.0f64);
                    for f in &run {
                        let a = f.alpha as f64;
                        for k in 0..3 {
                            p[k] += t * a * f.colour[k] as f64;
                        }
                        t *= 1.0 - a;
                        let q = |v: f64| (v * super::QUANTUM as f64 + 0.5).clamp(0.0, super::QUANTUM as f64) as u32;
                        out.push(Step { depth: f.depth, p: [q(p[0]), q(p[1]), q(p[2])], t: (t * T_ONE as f64).round() as u32 });
                    }
                }
                out
            })
            .collect();
        let triangles = surfaces.iter().map(|s| s.mesh.triangles.len() as u64).sum();
        Layers { out: grid.out, tiles_x: grid.tiles_x, starts, steps, triangles, fragments }
    }

    /// Whether no pixel has a step.
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// The tile-major index of output pixel `(x, y)`.
    #[inline]
    pub(crate) fn index(&self, x: usize, y: usize) -> usize {
        tile_major(x, y, self.out, self.tiles_x)
    }

    /// Whether tile `t` has any step.
    #[inline]
    pub(crate) fn tile_has(&self, t: usize) -> bool {
        let n = self.out * self.out;
        self.starts[(t + 1) * n] > self.starts[t * n]
    }

    /// The steps of pixel `i` (tile-major index).
    #[inline(always)]
    pub(crate) fn steps(&self, i: usize) -> &[Step] {
        let (a, b) = (self.starts[i] as usize, self.starts[i + 1] as usize);
        &self.steps[a..b]
    }

    /// What a member shows at pixel `i` (tile-major) whose nearest particle has depth bits `depth` and
    /// colour `q` (quanta): `P_k + T_k q` over the steps with depth <= the particle's.
    #[inline(always)]
    pub(crate) fn composite(&self, i: usize, depth: u32, q: [u32; 3]) -> [u32; 3] {
        let steps = self.steps(i);
        if steps.is_empty() || steps[0].depth > depth {
            return q;
        }
        let mut last = steps[0];
        for s in &steps[1..] {
            if s.depth > depth {
                break;
            }
            last = *s;
        }
        let t = last.t as u64;
        let half = 1u64 << 23;
        [
            last.p[0] + ((t * q[0] as u64 + half) >> 24) as u32,
            last.p[1] + ((t * q[1] as u64 + half) >> 24) as u32,
            last.p[2] + ((t * q[2] as u64 + half) >> 24) as u32,
        ]
    }

    /// The composite of all of pixel `i`'s (tile-major) steps, `(P_n in colour units, T_n)`: what a member
    /// without a particle there shows over the background `b` is `P_n + T_n b`.
    #[inline]
    pub(crate) fn behind(&self, i: usize) -> ([f64; 3], f64) {
        match self.steps(i).last() {
            None => ([0.0; 3], 1.0),
            Some(s) => (s.p.map(|v| v as f64 / super::QUANTUM as f64), s.t as f64 / T_ONE as f64),
        }
    }
}

/// The camera as the surface rasteriser uses it (f64).
struct View {
    eye: Vec3,
    right: Vec3,
    up: Vec3,
    forward: Vec3,
    half_w: f64,
    half_h: f64,
    /// Pixels per unit (orthographic) or per unit at depth 1 (perspective).
    k: f64,
    perspective: bool,
    near: f64,
    width: usize,
    height: usize,
    out: usize,
    tiles_x: usize,
}

impl View {
    /// View coordinates `(x, y, z)`: along right, up and forward from the eye.
    fn to_view(&self, p: Vec3) -> Vec3 {
        let d = sub(p, self.eye);
        [dot(d, self.right), dot(d, self.up), dot(d, self.forward)]
    }

    /// Screen coordinates (pixels, row 0 at the top) of a view-space point (z > 0 in
    /// perspective).
    fn to_screen(&self, v: Vec3) -> [f64; 2] {
        let ppu = if self.perspective { self.k / v[2] } else { self.k };
        [self.half_w + v[0] * ppu, self.half_h - v[1] * ppu]
    }

    /// The ray of the pixel centre `(px, py)`: origin and direction with `dir . forward = 1`,
    /// so that its parameter is view depth.
    fn ray(&self, px: f64, py: f64) -> (Vec3, Vec3) {
        let (a, b) = ((px - self.half_w) / self.k, (self.half_h - py) / self.k);
        if self.perspective {
            (self.eye, add(self.forward, add(scale(self.right, a), scale(self.up, b))))
        } else {
            (add(self.eye, add(scale(self.right, a), scale(self.up, b))), self.forward)
        }
    }

    /// Rasterise triangle `t` of surface `s` into `out`.
    fn triangle(&self, surf: &Surface, s: usize, t: usize, shading: &Shading, shader: &Shader, out: &mut Vec<Fragment>) {
        let mesh = &surf.mesh;
        let idx = mesh.triangles[t];
        let w = idx.map(|i| mesh.positions[i as usize]);
        let plane_n = cross(sub(w[1], w[0]), sub(w[2], w[0]));
        if norm(plane_n) == 0.0 {
            return;
        }
        let v = w.map(|p| self.to_view(p));
        let clipped = self.perspective && v.iter().any(|p| p[2] < self.near);
        // The part in front of the near plane, as a polygon in view space (perspective; at
        // most 4 vertices).
        let mut poly = [[0.0f64; 3]; 4];
        let mut len = 0usize;
        if clipped {
            for e in 0..3 {
                let (a, b) = (v[e], v[(e + 1) % 3]);
                let (ina, inb) = (a[2] >= self.near, b[2] >= self.near);
                if ina {
                    poly[len] = a;
                    len += 1;
                }
                if ina != inb {
                    // The same point whichever triangle clips this edge: interpolate from the
                    // lexicographically smaller end.
                    let (p, q) = if (a[0], a[1], a[2]) < (b[0], b[1], b[2]) { (a, b) } else { (b, a) };
                    let f = (self.near - p[2]) / (q[2] - p[2]);
                    poly[len] = [p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1]), self.near];
                    len += 1;
                }
            }
            if len < 3 {
                return;
            }
        } else {
            poly[..3].copy_from_slice(&v);
            len = 3;
        }
        let snap = |c: f64| (c * (1u32 << SUBPIXEL_BITS) as f64).round().clamp(-(1i64 << 40) as f64, (1i64 << 40) as f64) as i64;
        let mut screen = [[0i64; 2]; 4];
        for k in 0..len {
            let [x, y] = self.to_screen(poly[k]);
            screen[k] = [snap(x), snap(y)];
        }
        let colour = surf.colour;
        let normals = mesh.normals.as_ref().map(|n| idx.map(|i| n[i as usize]));
        let scalars = mesh.scalars.as_ref().map(|sc| idx.map(|i| sc[i as usize]));
        let order = ((s as u64) << 40) | t as u64;
        let z = [v[0][2], v[1][2], v[2][2]];
        let mut fragment = |px: f64, py: f64, depth: f64, b: [f64; 3]| {
            if !(depth >= self.near) || !depth.is_finite() {
                return;
            }
            let base = match colour {
                SurfaceColour::Fixed(c) => c,
                SurfaceColour::Scalars => {
                    let sc = scalars.expect("checked: coloured by scalars");
                    shader.colour((b[0] * sc[0] as f64 + b[1] * sc[1] as f64 + b[2] * sc[2] as f64) as f32)
                }
            };
            let n = match normals {
                Some(n) => {
                    let m = [0, 1, 2].map(|k| b[0] * n[0][k] as f64 + b[1] * n[1][k] as f64 + b[2] * n[2][k] as f64);
                    if norm(m) > 0.0 {
                        m
                    } else {
                        plane_n
                    }
                }
                None => plane_n,
            };
            let c = shade(shading, base, n, self.forward);
            out.push(Fragment {
                pixel: tile_major(px as usize, py as usize, self.out, self.tiles_x) as u32,
                depth: (depth as f32).to_bits(),
                colour: c,
                alpha: surf.alpha,
                order,
            });
        };
        if !clipped {
            // The triangle itself: depth and perspective-correct barycentric coordinates from
            // its screen-space weights `l` (1/z is linear on the screen).
            let tri = [screen[0], screen[1], screen[2]];
            self.cover(tri, |px, py, l| {
                if self.perspective {
                    let inv = l[0] / z[0] + l[1] / z[1] + l[2] / z[2];
                    let depth = 1.0 / inv;
                    fragment(px, py, depth, [l[0] / z[0] * depth, l[1] / z[1] * depth, l[2] / z[2] * depth]);
                } else {
                    fragment(px, py, l[0] * z[0] + l[1] * z[1] + l[2] * z[2], l);
                }
            });
        } else {
            // Fan of the clipped polygon; each covered pixel's ray meets the whole triangle.
            for f in 1..len - 1 {
                self.cover([screen[0], screen[f], screen[f + 1]], |px, py, _| {
                    let (o, d) = self.ray(px, py);
                    if let Some((depth, b)) = intersect(o, d, &w) {
                        fragment(px, py, depth, b);
                    }
                });
            }
        }
    }

    /// Call `f(x + 1/2, y + 1/2, l)` for every pixel `(x, y)` whose centre the triangle covers
    /// (fixed-point vertices; top-left rule on edges), with `l` the centre's screen-space
    /// barycentric weights of `tri`'s vertices (in the order given). Edge functions are exact
    /// integers, stepped incrementally in i64 where the coordinates allow (below 2^30 in
    /// magnitude: products below 2^62), else evaluated in i128.
    fn cover(&self, tri: [[i64; 2]; 3], f: impl FnMut(f64, f64, [f64; 3])) {
        let small = tri.iter().all(|p| p[0].abs() < 1 << 30 && p[1].abs() < 1 << 30);
        self.cover_with(tri, !small, f)
    }

    /// [`View::cover`], the edge functions stepped in i64 or (`wide`) evaluated in i128.
    fn cover_with(&self, tri: [[i64; 2]; 3], wide: bool, mut f: impl FnMut(f64, f64, [f64; 3])) {
        let area = edge(tri[0], tri[1], tri[2]);
        if area == 0 {
            return;
        }
        // Positively oriented; `perm` maps its vertices back to `tri`'s.
        let (t, perm) = if area < 0 { ([tri[0], tri[2], tri[1]], [0usize, 2, 1]) } else { (tri, [0, 1, 2]) };
        let area = area.abs() as f64;
        let one = 1i64 << SUBPIXEL_BITS;
        let half = one / 2;
        let lo_x = t.iter().map(|p| p[0]).min().unwrap();
        let hi_x = t.iter().map(|p| p[0]).max().unwrap();
        let lo_y = t.iter().map(|p| p[1]).min().unwrap();
        let hi_y = t.iter().map(|p| p[1]).max().unwrap();
        // Pixels x whose centres `x one + half` lie in [lo, hi], on the screen.
        let first = |lo: i64| (-((half - lo).div_euclid(one))).max(0);
        let x0 = first(lo_x);
        let x1 = (hi_x - half).div_euclid(one).min(self.width as i64 - 1);
        let y0 = first(lo_y);
        let y1 = (hi_y - half).div_euclid(one).min(self.height as i64 - 1);
        if x0 > x1 || y0 > y1 {
            return;
        }
        // An edge a -> b owns the centres on it when it is a "top" or "left" edge of the
        // positively oriented triangle; the same edge in the neighbour runs b -> a and does not.
        let owns = |a: [i64; 2], b: [i64; 2]| {
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            dy < 0 || (dy == 0 && dx > 0)
        };
        let bias = [owns(t[1], t[2]), owns(t[2], t[0]), owns(t[0], t[1])].map(|o| if o { 0i64 } else { -1 });
        // The edge values over the area are the weights of the opposite vertices, in `tri`'s order.
        let weights = |e: [f64; 3]| {
            let mut l = [0.0; 3];
            for k in 0..3 {
                l[perm[k]] = e[k] / area;
            }
            l
        };
        if !wide {
            // e_k(c) = A_k c_x + B_k c_y + C_k for edge (t[k+1], t[k+2]), stepped by one pixel.
            let coef = |a: [i64; 2], b: [i64; 2]| (-(b[1] - a[1]), b[0] - a[0], (b[1] - a[1]) * a[0] - (b[0] - a[0]) * a[1]);
            let c = [coef(t[1], t[2]), coef(t[2], t[0]), coef(t[0], t[1])];
            let (cx0, cy0) = (x0 * one + half, y0 * one + half);
            let mut row = [0i64; 3];
            for k in 0..3 {
                row[k] = c[k].0 * cx0 + c[k].1 * cy0 + c[k].2;
            }
            for y in y0..=y1 {
                let mut e = row;
                for x in x0..=x1 {
                    if e[0] + bias[0] >= 0 && e[1] + bias[1] >= 0 && e[2] + bias[2] >= 0 {
                        f(x as f64 + 0.5, y as f64 + 0.5, weights(e.map(|v| v as f64)));
                    }
                    for k in 0..3 {
                        e[k] += c[k].0 * one;
                    }
                }
                for k in 0..3 {
                    row[k] += c[k].1 * one;
                }
            }
        } else {
            for y in y0..=y1 {
                let cy = y * one + half;
                for x in x0..=x1 {
                    let p = [x * one + half, cy];
                    let e = [edge(t[1], t[2], p), edge(t[2], t[0], p), edge(t[0], t[1], p)];
                    if (0..3).all(|k| e[k] + bias[k] as i128 >= 0) {
                        // Below 2^82: well within f64's range.
                        f(x as f64 + 0.5, y as f64 + 0.5, weights(e.map(|v| v as f64)));
                    }
                }
            }
        }
    }
}

/// The index of output pixel `(x, y)` in the film's tile-major order (tiles of `side` output
/// pixels: 32 at sub-pixel level 1, `32 / L_S` or `64 / L_S` above, not always a power of two:
/// shifts and masks where it is one, divisions otherwise).
#[inline(always)]
fn tile_major(x: usize, y: usize, side: usize, tiles_x: usize) -> usize {
    if side.is_power_of_two() {
        let (shift, mask) = (side.trailing_zeros(), side - 1);
        (((y >> shift) * tiles_x + (x >> shift)) << (2 * shift)) + ((y & mask) << shift) + (x & mask)
    } else {
        ((y / side) * tiles_x + x / side) * side * side + (y % side) * side + x % side
    }
}

/// Twice the signed area of `(a, b, c)`, exact (coordinates below 2^41 in magnitude, products
/// in i128).
#[inline]
fn edge(a: [i64; 2], b: [i64; 2], c: [i64; 2]) -> i128 {
    (b[0] - a[0]) as i128 * (c[1] - a[1]) as i128 - (b[1] - a[1]) as i128 * (c[0] - a[0]) as i128
}

/// The crossing of the line `o + z d` with triangle `w`: its parameter `z` and barycentric
/// coordinates (clamped to the triangle: the pixel centre is inside up to rounding).
fn intersect(o: Vec3, d: Vec3, w: &[Vec3; 3]) -> Option<(f64, [f64; 3])> {
    // Moller-Trumbore.
    let (e1, e2) = (sub(w[1], w[0]), sub(w[2], w[0]));
    let p = cross(d, e2);
    let det = dot(e1, p);
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let inv = 1.0 / det;
    let s = sub(o, w[0]);
    let u = dot(s, p) * inv;
    let q = cross(s, e1);
    let v = dot(d, q) * inv;
    let z = dot(e2, q) * inv;
    let (u, v) = (u.clamp(0.0, 1.0), v.clamp(0.0, 1.0));
    let (u, v) = if u + v > 1.0 { (u / (u + v), v / (u + v)) } else { (u, v) };
    Some((z, [1.0 - u - v, u, v]))
}

/// The surface colour `c` shaded with the particles' model (item 7) for normal `n` (any
/// length) and view direction `v`: `c (k_a + k_d |n.v|) + k_s |n.v|^shininess`, clamped.
pub(crate) fn shade(shading: &Shading, c: [f32; 3], n: Vec3, v: Vec3) -> [f32; 3] {
    if !shading.enabled {
        return c;
    }
    let l = norm(n);
    if !(l > 0.0) {
        return c;
    }
    let ndv = (dot(n, v) / l).abs().min(1.0);
    let lit = shading.ambient as f64 + shading.diffuse as f64 * ndv;
    // An integral shininess (the default 20) by repeated multiplication: within a few ulps of
    // powf, at a fraction of its cost.
    let n = shading.shininess as f64;
    let power = if n.fract() == 0.0 && (0.0..=64.0).contains(&n) { ndv.powi(n as i32) } else { ndv.powf(n) };
    let spec = shading.specular as f64 * power;
    c.map(|x| ((x as f64 * lit + spec).clamp(0.0, 1.0)) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::Stream;

    /// The two evaluations of the edge functions cover the same pixels with the same weights,
    /// for triangles inside, across and beyond the screen.
    /// The tile-major index: the shift path (power-of-two sides) is the division definition,
    /// and every pixel of a frame gets its own index.
    #[test]
    fn tile_major_indices_are_the_tile_by_tile_order() {
        for side in [1usize, 2, 3, 4, 5, 8, 10, 16, 32] {
            let (tiles_x, tiles_y) = (3, 2);
            let mut seen = vec![false; tiles_x * tiles_y * side * side];
            for y in 0..tiles_y * side {
                for x in 0..tiles_x * side {
                    let i = tile_major(x, y, side, tiles_x);
                    assert_eq!(i, ((y / side) * tiles_x + x / side) * side * side + (y % side) * side + x % side);
                    assert!(!seen[i], "side {side}: ({x}, {y}) twice");
                    seen[i] = true;
                }
            }
        }
    }

    #[test]
    fn stepped_and_wide_edge_functions_agree() {
        let view = View {
            eye: [0.0; 3],
            right: [1.0, 0.0, 0.0],
            up: [0.0, 1.0, 0.0],
            forward: [0.0, 0.0, 1.0],
            half_w: 40.0,
            half_h: 30.0,
            k: 1.0,
            perspective: false,
            near: f64::NEG_INFINITY,
            width: 80,
            height: 60,
            out: 32,
            tiles_x: 3,
        };
        let mut rng = Stream::new(3, 1, 4);
        let mut covered = 0;
        for i in 0..2000 {
            let spread = if i % 3 == 0 { 400.0 } else { 90.0 };
            let tri = [0; 3].map(|_| [((rng.uniform() - 0.2) * spread * 256.0) as i64, ((rng.uniform() - 0.2) * spread * 256.0) as i64]);
            let (mut a, mut b) = (Vec::new(), Vec::new());
            view.cover_with(tri, false, |x, y, l| a.push((x, y, l)));
            view.cover_with(tri, true, |x, y, l| b.push((x, y, l)));
            assert_eq!(a, b, "triangle {tri:?}");
            for (_, _, l) in &a {
                assert!((l.iter().sum::<f64>() - 1.0).abs() < 1e-9 && l.iter().all(|&w| w >= -1e-12));
            }
            covered += a.len();
        }
        assert!(covered > 10_000, "{covered} pixels covered");
    }
}
