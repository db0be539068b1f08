//! Surfaces on a pixel's central ray: where the ray crosses their triangles, and the shaded
//! colour and opacity of each crossing (docs/CONVENTIONS.md item 13).
//!
//! The renderer draws a surface per pixel at the pixel centre, so the reference crosses it on
//! the central ray `p(z) = origin + z d` (`d . forward = 1`: `z` is view depth, as for the
//! footprint lines). Crossings are found by the Moller-Trumbore test in f64 over a BVH of the
//! triangles' boxes (the cells' [`Bvh`]):
//!
//! ```text
//! e1 = v1 - v0, e2 = v2 - v0, p = d x e2, det = e1 . p, s = o - v0, q = s x e1
//! u = (s . p) / det,  v = (d . q) / det,  z = (e2 . q) / det
//! hit where u >= 0, v >= 0, u + v <= 1 (within BARYCENTRIC_SLACK)
//! ```
//!
//! A ray through an edge or a vertex that triangles of one surface share meets each of them
//! at the same depth; such edge crossings of one surface within [`DEPTH_TOLERANCE`] of each
//! other count once, so a tessellated surface is one opacity step wherever the ray meets it.
//!
//! At a crossing with barycentric weights `(w, u, v)`, `w = 1 - u - v`, the colour is the fixed
//! RGB or the colour table at `w s0 + u s1 + v s2` (per-vertex scalars), shaded as particles
//! are (item 7) with the normal `w n0 + u n1 + v n2` (the triangle's plane normal where the
//! surface has no normals or that sum is zero).

use crate::error::Result;
use crate::geometry::{cross, dot, norm, sub, Vec3};
use crate::surface::{Surface, SurfaceColour};

use super::bvh::{Aabb, Bvh, Line};
use super::cells::Lighting;
use super::Palette;

/// How far outside a triangle (in barycentric weight) a crossing still counts: rays through
/// a shared edge then meet both triangles, and the duplicate is dropped, instead of slipping
/// between them by rounding.
pub const BARYCENTRIC_SLACK: f64 = 1e-9;
/// Edge crossings of one surface closer in depth than this (relative to the surface's size)
/// are one crossing.
pub const DEPTH_TOLERANCE: f64 = 1e-9;

/// One crossing of a surface by a central ray.
#[derive(Clone, Copy, Debug)]
pub struct Crossing {
    /// View depth of the hit.
    pub z: f64,
    pub alpha: f64,
    /// The shaded colour `c'`.
    pub colour: [f64; 3],
    surface: u32,
    triangle: u32,
    /// Whether the hit lies on (or within the slack of) an edge.
    edge: bool,
}

struct Triangle {
    v: [Vec3; 3],
    surface: u32,
    index: u32,
}

/// The surfaces that can change a pixel (opacity above 0), their triangles and a BVH of them.
pub struct Surfaces<'a> {
    surfaces: Vec<&'a Surface>,
    /// Depth tolerance per surface ([`DEPTH_TOLERANCE`] times its box diagonal).
    tolerance: Vec<f64>,
    triangles: Vec<Triangle>,
    bvh: Bvh,
}

impl<'a> Surfaces<'a> {
    /// Check every surface and prepare those with an opacity above 0 (an opacity of 0
    /// changes nothing and is left out, so the image is that of no surface, bit for bit).
    pub fn new(all: &'a [Surface]) -> Result<Self> {
        let mut surfaces = Vec::new();
        let mut tolerance = Vec::new();
        let mut triangles = Vec::new();
        let mut boxes = Vec::new();
        for surface in all {
            surface.check()?;
            if surface.alpha <= 0.0 {
                continue;
            }
            let id = surfaces.len() as u32;
            let m = &surface.mesh;
            let bounds = Aabb::of_points(&m.positions);
            let diagonal = if m.positions.is_empty() { 0.0 } else { norm(sub(bounds.hi, bounds.lo)) };
            let pad = DEPTH_TOLERANCE * diagonal;
            for (index, t) in m.triangles.iter().enumerate() {
                let v = t.map(|i| m.positions[i as usize]);
                let b = Aabb::of_points(&v);
                // Padded, so that a rounding of the box test never loses a hit on its boundary.
                boxes.push(Aabb { lo: b.lo.map(|x| x - pad), hi: b.hi.map(|x| x + pad) });
                triangles.push(Triangle { v, surface: id, index: index as u32 });
            }
            surfaces.push(surface);
            tolerance.push(pad);
        }
        Ok(Surfaces { surfaces, tolerance, bvh: Bvh::build(&boxes), triangles })
    }

    pub fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }

    /// The crossings of `ray` within its depth range, sorted by depth (ties by surface, then
    /// triangle), shared-edge duplicates dropped.
    pub fn crossings(&self, ray: &Line, palette: &Palette, lighting: &Lighting, stack: &mut Vec<u32>, out: &mut Vec<Crossing>) {
        out.clear();
        if self.is_empty() {
            return;
        }
        self.bvh.for_each_candidate(ray, stack, |item| {
            let tri = &self.triangles[item as usize];
            let Some((z, u, v)) = intersect(ray.origin, ray.direction, &tri.v) else { return };
            if !(z >= ray.z_min && z <= ray.z_max) {
                return;
            }
            let edge = u.min(v).min(1.0 - u - v) <= BARYCENTRIC_SLACK;
            // Weights of a hit within the slack, brought back onto the triangle.
            let (u, v) = (u.max(0.0), v.max(0.0));
            let (u, v) = if u + v > 1.0 { (u / (u + v), v / (u + v)) } else { (u, v) };
            let w = 1.0 - u - v;
            let surface = self.surfaces[tri.surface as usize];
            let colour = shaded_colour(surface, tri, [w, u, v], palette, lighting);
            out.push(Crossing {
                z,
                alpha: surface.alpha as f64,
                colour,
                surface: tri.surface,
                triangle: tri.index,
                edge,
            });
        });
        out.sort_unstable_by(|a, b| a.z.total_cmp(&b.z).then(a.surface.cmp(&b.surface)).then(a.triangle.cmp(&b.triangle)));
        // One crossing per shared edge or vertex: drop an edge crossing that an earlier kept
        // edge crossing of the same surface matches in depth.
        let mut kept = 0;
        for i in 0..out.len() {
            let c = out[i];
            let tol = self.tolerance[c.surface as usize] + 4.0 * f64::EPSILON * c.z.abs();
            let duplicate = c.edge
                && out[..kept].iter().rev().take_while(|k| c.z - k.z <= tol).any(|k| k.edge && k.surface == c.surface);
            if !duplicate {
                out[kept] = c;
                kept += 1;
            }
        }
        out.truncate(kept);
    }
}

/// Moller-Trumbore: `(z, u, v)` where the line `o + z d` meets the triangle `v` (barycentric
/// `u` on `v1`, `v` on `v2`), or `None` (parallel, degenerate, or outside).
#[inline]
// The bounds tests are the published test's comparisons, which let a NaN through; a range's
// `contains` would not (this keeps the reference's results as they are).
#[allow(clippy::manual_range_contains)]
pub fn intersect(o: Vec3, d: Vec3, v: &[Vec3; 3]) -> Option<(f64, f64, f64)> {
    let e1 = sub(v[1], v[0]);
    let e2 = sub(v[2], v[0]);
    let p = cross(d, e2);
    let det = dot(e1, p);
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let inv = 1.0 / det;
    let s = sub(o, v[0]);
    let u = dot(s, p) * inv;
    if u < -BARYCENTRIC_SLACK || u > 1.0 + BARYCENTRIC_SLACK {
        return None;
    }
    let q = cross(s, e1);
    let w = dot(d, q) * inv;
    if w < -BARYCENTRIC_SLACK || u + w > 1.0 + BARYCENTRIC_SLACK {
        return None;
    }
    Some((dot(e2, q) * inv, u, w))
}

/// The colour `c'` of `surface` at barycentric weights `b` of `tri` (see the module comment).
fn shaded_colour(surface: &Surface, tri: &Triangle, b: [f64; 3], palette: &Palette, lighting: &Lighting) -> [f64; 3] {
    let m = &surface.mesh;
    let ids = m.triangles[tri.index as usize];
    let weigh = |f: &dyn Fn(usize) -> f64| (0..3).map(|k| b[k] * f(ids[k] as usize)).sum::<f64>();
    let c = match surface.colour {
        SurfaceColour::Fixed(c) => c.map(|x| x as f64),
        SurfaceColour::Scalars => {
            let s = m.scalars.as_ref().expect("checked by Surface::check");
            palette.colour(weigh(&|i| s[i] as f64))
        }
    };
    let interpolated = m.normals.as_ref().map(|n| [0, 1, 2].map(|q| weigh(&|i| n[i][q] as f64)));
    let normal = match interpolated {
        Some(n) if norm(n) > 0.0 && norm(n).is_finite() => n,
        _ => cross(sub(tri.v[1], tri.v[0]), sub(tri.v[2], tri.v[0])),
    };
    lighting.of_gradient(normal).apply(c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surface::SurfaceMesh;

    #[test]
    fn moller_trumbore_finds_the_depth_and_the_weights() {
        let v = [[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [0.0, 2.0, 3.0]];
        let (z, u, w) = intersect([0.5, 0.5, -1.0], [0.0, 0.0, 1.0], &v).unwrap();
        // The plane z = 1 + y holds (0.5, 0.5, 1.5): 2.5 along d from z = -1.
        assert!((z - 2.5).abs() < 1e-12 && (u - 0.25).abs() < 1e-12 && (w - 0.25).abs() < 1e-12);
        assert!(intersect([1.5, 1.5, -1.0], [0.0, 0.0, 1.0], &v).is_none());
        assert!(intersect([0.5, 0.5, -1.0], [1.0, 0.0, 0.0], &v).is_none());
    }

    #[test]
    fn a_ray_through_a_shared_edge_or_vertex_crosses_once() {
        // A unit square of 2 x 2 quads (8 triangles) in z = 0; rays through its edges and its
        // centre vertex.
        let mut positions = vec![];
        for j in 0..3 {
            for i in 0..3 {
                positions.push([i as f64 * 0.5, j as f64 * 0.5, 0.0]);
            }
        }
        let mut triangles = vec![];
        for j in 0..2u32 {
            for i in 0..2u32 {
                let a = i + 3 * j;
                triangles.push([a, a + 1, a + 4]);
                triangles.push([a, a + 4, a + 3]);
            }
        }
        let surface = Surface {
            mesh: SurfaceMesh { positions, triangles, normals: None, scalars: None },
            alpha: 0.5,
            colour: SurfaceColour::Fixed([1.0, 0.0, 0.0]),
        };
        let all = [surface];
        let set = Surfaces::new(&all).unwrap();
        let table = vec![[0.0f32; 3], [1.0; 3]];
        let palette = Palette::new(&crate::render::ColourMap { table: &table, smin: 0.0, smax: 1.0 });
        let lighting = Lighting { shading: crate::render::Shading::off(), view: [0.0, 0.0, -1.0] };
        let (mut stack, mut out) = (vec![], vec![]);
        for (x, y, n) in [(0.5, 0.5, 1), (0.25, 0.25, 1), (0.5, 0.3, 1), (0.3, 0.5, 1), (0.2, 0.7, 1), (1.2, 0.5, 0)] {
            let ray = Line::new([x, y, 2.0], [0.0, 0.0, -1.0], f64::NEG_INFINITY, f64::INFINITY);
            set.crossings(&ray, &palette, &lighting, &mut stack, &mut out);
            assert_eq!(out.len(), n, "at ({x}, {y}): {out:?}");
            if n == 1 {
                assert!((out[0].z - 2.0).abs() < 1e-12 && out[0].colour == [1.0, 0.0, 0.0]);
            }
        }
    }
}
