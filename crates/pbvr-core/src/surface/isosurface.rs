//! Isosurfaces `S = value` of the field and cut faces of clip planes, by marching tetrahedra
//! in each cell's reference domain.
//!
//! **Decomposition.** Each cell's reference domain is split into tetrahedra ([`decomposition`]):
//! a tetrahedron is itself; a hexahedron 6 tetrahedra around its diagonal from node 0 to node 6
//! (`(0,1,2,6) (0,2,3,6) (0,3,7,6) (0,7,4,6) (0,4,5,6) (0,5,1,6)`, the split of structured grids,
//! conforming between neighbours of a grid); a wedge 3 (`(0,1,2,5) (0,1,5,4) (0,4,5,3)`); a
//! pyramid 2 (`(0,1,2,4) (0,2,3,4)`); a quadratic tetrahedron the 8 tetrahedra of its
//! edge-midpoint split, each split so again (64); a quadratic hexahedron 2 x 2 x 2 sub-cubes of
//! 6 tetrahedra each (48). The pyramid is split in the coordinates
//! `p = ((1 - t) r, (1 - t) s, t)`, where its reference domain is a pyramid (apex `p = (0, 0, 1)`)
//! and its map is affine for a parallelogram base; `xi = (p_0 / (1 - p_2), p_1 / (1 - p_2), p_2)`.
//!
//! **Marching.** The level function `f` is evaluated at the sub-tetrahedra's corners (`f =
//! S(xi) - value` through the cell's shape functions, or `f = (X(xi) - p) . n` for a plane). A
//! corner with `f >= 0` is above. An edge from a corner `a` below to `b` above is cut at
//! `xi = xi_a + t (xi_b - xi_a)`, `t = f_a / (f_a - f_b)` (linear interpolation in reference
//! coordinates), then refined to the root of `f` along the edge where `f` is not linear there
//! (curved cells, quadratic fields: [`edge_root`]); the vertex is `X(xi)` on the cell's map, so
//! every vertex lies on the surface. One corner apart gives a triangle, two apart a
//! quadrilateral (two triangles). The triangles are exact where `f` is linear in the
//! sub-tetrahedra's coordinates (a linear field, or a plane, in an affine cell); elsewhere they
//! are chords of the surface, converging with the refinement.
//!
//! **Normals and scalars.** An isosurface vertex has the normal `grad S / |grad S|` (world
//! gradient at `xi`; zero where it vanishes) and the scalar `value`, or, where the mesh has a
//! colour field ([`Mesh::with_colour`]), that field's value at `xi` (interpolated through the
//! cell's shape functions like the particles' colour values; the cell's value for a cell
//! field); a plane section the plane's unit normal and the field's value at `xi` (the cell's
//! value for a cell field). Triangles are
//! wound counter-clockwise seen from the side the normals point to (`+grad f`).
//!
//! Invalid cells (`cell::validity`) are skipped. Cells are processed in parallel; the output is
//! in cell order whatever the thread count. Vertices are not shared between sub-tetrahedra.

use rayon::prelude::*;

use super::SurfaceMesh;
use crate::cell::{self, CellType, Shape, Validity, MAX_NODES};
use crate::error::{Error, Result};
use crate::geometry::{add, cross, dot, norm, normalize, scale, sub, Vec3};
use crate::mesh::{Field, Mesh};

/// A cell type's reference domain as tetrahedra: corner points (in the marching coordinates)
/// and the tetrahedra's corner indices.
#[derive(Clone, Debug)]
pub struct Decomposition {
    pub points: Vec<Vec3>,
    pub tets: Vec<[usize; 4]>,
}

const HEX_TETS: [[usize; 4]; 6] = [[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]];
const WEDGE_TETS: [[usize; 4]; 3] = [[0, 1, 2, 5], [0, 1, 5, 4], [0, 4, 5, 3]];
const PYRAMID_TETS: [[usize; 4]; 2] = [[0, 1, 2, 4], [0, 2, 3, 4]];

/// Points and tetrahedra with shared points merged (the points are exact binary fractions).
#[derive(Default)]
struct Builder {
    points: Vec<Vec3>,
    tets: Vec<[usize; 4]>,
}

impl Builder {
    fn point(&mut self, p: Vec3) -> usize {
        match self.points.iter().position(|q| *q == p) {
            Some(i) => i,
            None => {
                self.points.push(p);
                self.points.len() - 1
            }
        }
    }

    fn tet(&mut self, c: [Vec3; 4]) {
        let t = c.map(|p| self.point(p));
        self.tets.push(t);
    }

    /// Tetrahedron `c` split `levels` times into the 8 of its edge midpoints.
    fn split_tet(&mut self, c: [Vec3; 4], levels: u32) {
        if levels == 0 {
            return self.tet(c);
        }
        let m = |a: usize, b: usize| scale(add(c[a], c[b]), 0.5);
        let (m01, m02, m03, m12, m13, m23) = (m(0, 1), m(0, 2), m(0, 3), m(1, 2), m(1, 3), m(2, 3));
        for t in [
            [c[0], m01, m02, m03],
            [m01, c[1], m12, m13],
            [m02, m12, c[2], m23],
            [m03, m13, m23, c[3]],
            // The octahedron around its diagonal m02-m13.
            [m02, m13, m01, m12],
            [m02, m13, m12, m23],
            [m02, m13, m23, m03],
            [m02, m13, m03, m01],
        ] {
            self.split_tet(t, levels - 1);
        }
    }

    /// The cube `origin + h [0, 1]^3` as 6 tetrahedra around its 0-6 diagonal.
    fn cube(&mut self, origin: Vec3, h: f64) {
        let corner = |l: usize| add(origin, scale(cell::hexahedron::NODES[l], h));
        for t in HEX_TETS {
            self.tet(t.map(corner));
        }
    }
}

/// The decomposition of a type's reference domain into tetrahedra (see the module's text).
pub fn decomposition(ty: CellType) -> Decomposition {
    let mut b = Builder::default();
    match ty {
        CellType::Tetra => b.split_tet([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], 0),
        CellType::QuadraticTetra => b.split_tet([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], 2),
        CellType::Hexahedron => b.cube([0.0; 3], 1.0),
        CellType::QuadraticHexahedron => {
            for k in 0..2 {
                for j in 0..2 {
                    for i in 0..2 {
                        b.cube([0.5 * i as f64, 0.5 * j as f64, 0.5 * k as f64], 0.5);
                    }
                }
            }
        }
        CellType::Wedge => {
            for t in WEDGE_TETS {
                b.tet(t.map(|l| cell::wedge::NODES[l]));
            }
        }
        CellType::Pyramid => {
            // In p coordinates the apex is (0, 0, 1), as pyramid::NODES lists it.
            for t in PYRAMID_TETS {
                b.tet(t.map(|l| cell::pyramid::NODES[l]));
            }
        }
    }
    Decomposition { points: b.points, tets: b.tets }
}

/// Reference coordinates `xi` of a point `p` of the marching coordinates (the identity but for
/// pyramids).
#[inline]
fn reference_of(ty: CellType, p: Vec3) -> Vec3 {
    if ty == CellType::Pyramid {
        let w = 1.0 - p[2];
        if w > 0.0 {
            [p[0] / w, p[1] / w, p[2]]
        } else {
            [0.0, 0.0, 1.0]
        }
    } else {
        p
    }
}

/// What is marched: the level function and what a vertex carries.
#[derive(Clone, Copy)]
enum Level {
    /// `S - value`; vertices carry `grad S / |grad S|` and `value` (or the colour field's value).
    Iso(f64),
    /// `(X - point) . normal`; vertices carry `normal` and, when asked, the field's value.
    Plane { point: Vec3, normal: Vec3, scalars: bool },
}

/// The isosurface `S = value` of the mesh's field (a point field: a cell field is constant per
/// cell and has no isosurface inside cells), its vertices' scalars the colour field's values
/// where the mesh has one, else `value`.
pub fn isosurface(mesh: &Mesh, value: f64) -> Result<SurfaceMesh> {
    if mesh.is_cell_field() {
        return Err(Error::Field(
            "an isosurface of a cell field is not defined (it is constant in each cell): use a point field, or interpolate the cell field to the points"
                .into(),
        ));
    }
    if !value.is_finite() {
        return Err(Error::Invalid(format!("the isosurface value must be finite, got {value}")));
    }
    Ok(march(mesh, Level::Iso(value)))
}

/// The cut face of the plane through `point` with normal `normal` (the zero set of
/// `(X - point) . normal`), with the field's values as scalars when `scalars`.
pub fn plane_section(mesh: &Mesh, point: Vec3, normal: Vec3, scalars: bool) -> Result<SurfaceMesh> {
    let len = norm(normal);
    if !(len > 0.0) || !len.is_finite() || !point.iter().all(|v| v.is_finite()) {
        return Err(Error::Invalid(format!(
            "a section plane needs a finite point and a non-zero finite normal, got point {point:?} normal {normal:?}"
        )));
    }
    Ok(march(mesh, Level::Plane { point, normal: scale(normal, 1.0 / len), scalars }))
}

/// Cells per parallel task.
const CHUNK: usize = 2048;

fn march(mesh: &Mesh, level: Level) -> SurfaceMesh {
    let decompositions: Vec<(CellType, Decomposition)> = CellType::ALL.iter().map(|&t| (t, decomposition(t))).collect();
    let find = |ty: CellType| &decompositions.iter().find(|d| d.0 == ty).expect("every type").1;
    let n = mesh.n_cells();
    let parts: Vec<SurfaceMesh> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|k| {
            let mut part = SurfaceMesh { positions: vec![], triangles: vec![], normals: Some(vec![]), scalars: Some(vec![]) };
            let mut buf = Buffers::default();
            for c in k * CHUNK..((k + 1) * CHUNK).min(n) {
                let ty = mesh.cell_type(c);
                crate::with_shape!(ty, S => march_cell::<S>(mesh, c, find(ty), level, &mut buf, &mut part));
            }
            part
        })
        .collect();
    let with_scalars = !matches!(level, Level::Plane { scalars: false, .. });
    let mut out = SurfaceMesh { positions: vec![], triangles: vec![], normals: Some(vec![]), scalars: with_scalars.then(Vec::new) };
    for p in parts {
        let base = out.positions.len() as u32;
        out.positions.extend(p.positions);
        out.triangles.extend(p.triangles.iter().map(|t| t.map(|i| i + base)));
        out.normals.as_mut().expect("normals").extend(p.normals.expect("normals"));
        if let Some(s) = out.scalars.as_mut() {
            s.extend(p.scalars.expect("scalars"));
        }
    }
    out
}

#[derive(Default)]
struct Buffers {
    f: Vec<f64>,
}

fn march_cell<S: Shape>(mesh: &Mesh, c: usize, d: &Decomposition, level: Level, buf: &mut Buffers, out: &mut SurfaceMesh) {
    let mut x = [[0.0; 3]; MAX_NODES];
    let mut s = [0.0; MAX_NODES];
    let k = mesh.gather(c, &mut x, &mut s);
    let (x, s) = (&x[..k], &s[..k]);
    if cell::validity::<S>(x) != Validity::Valid {
        return;
    }
    let level_at = |p: Vec3| {
        let xi = reference_of(S::TYPE, p);
        match level {
            Level::Iso(v) => cell::interpolate::<S>(s, xi) - v,
            Level::Plane { point, normal, .. } => dot(sub(cell::world_from_local::<S>(x, xi), point), normal),
        }
    };
    buf.f.clear();
    buf.f.extend(d.points.iter().map(|&p| level_at(p)));
    let f = &buf.f;
    if f.iter().all(|&v| v >= 0.0) || f.iter().all(|&v| v < 0.0) {
        return;
    }
    // The colour field's values at the nodes (an isosurface coloured by it), for the cells
    // the surface crosses only.
    let mut colour = [0.0; MAX_NODES];
    if matches!(level, Level::Iso(_)) && mesh.colour.is_some() {
        mesh.gather_colour(c, &mut colour);
    }
    let colour = &colour[..k];
    let vertex = |out: &mut SurfaceMesh, a: usize, b: usize| -> u32 {
        // a below, b above: the root of f along the edge, from the linear guess.
        let t = edge_root(|t| level_at(add(d.points[a], scale(sub(d.points[b], d.points[a]), t))), f[a], f[b]);
        let p = add(d.points[a], scale(sub(d.points[b], d.points[a]), t));
        let xi = reference_of(S::TYPE, p);
        out.positions.push(cell::world_from_local::<S>(x, xi));
        let (normal, scalar) = match level {
            Level::Iso(v) => {
                let value = match mesh.colour {
                    None => v,
                    Some(Field::Point(_)) => cell::interpolate::<S>(colour, xi),
                    Some(Field::Cell(values)) => values[c],
                };
                (iso_normal::<S>(x, s, xi), value)
            }
            Level::Plane { normal, scalars, .. } => {
                let value = if !scalars {
                    0.0
                } else {
                    match mesh.field {
                        Field::Point(_) => cell::interpolate::<S>(s, xi),
                        Field::Cell(v) => v[c],
                    }
                };
                (normal, value)
            }
        };
        out.normals.as_mut().expect("normals").push(normal.map(|v| v as f32));
        out.scalars.as_mut().expect("scalars").push(scalar as f32);
        out.positions.len() as u32 - 1
    };
    for t in &d.tets {
        let above: Vec<usize> = t.iter().copied().filter(|&i| f[i] >= 0.0).collect();
        let below: Vec<usize> = t.iter().copied().filter(|&i| f[i] < 0.0).collect();
        match (below.len(), above.len()) {
            (1, 3) => {
                let a = below[0];
                let v = [vertex(out, a, above[0]), vertex(out, a, above[1]), vertex(out, a, above[2])];
                push_oriented(out, v);
            }
            (3, 1) => {
                let b = above[0];
                let v = [vertex(out, below[0], b), vertex(out, below[1], b), vertex(out, below[2], b)];
                push_oriented(out, v);
            }
            (2, 2) => {
                // The cycle (a0 b0) (a0 b1) (a1 b1) (a1 b0) of the cut edges.
                let (a0, a1, b0, b1) = (below[0], below[1], above[0], above[1]);
                let v = [vertex(out, a0, b0), vertex(out, a0, b1), vertex(out, a1, b1), vertex(out, a1, b0)];
                push_oriented(out, [v[0], v[1], v[2]]);
                push_oriented(out, [v[0], v[2], v[3]]);
            }
            _ => {}
        }
    }
}

/// The root in `[0, 1]` of `g` with `g(0) = g0 < 0 <= g(1) = g1`: the linear interpolation
/// `t = g0 / (g0 - g1)` (exact where `g` is linear along the edge, and then kept: a linear `g`
/// is zero there up to rounding), refined where it is not by the Illinois variant of regula
/// falsi until `|g(t)| <= 1e-12 (|g0| + |g1|)`, at most 16 steps.
fn edge_root(g: impl Fn(f64) -> f64, g0: f64, g1: f64) -> f64 {
    let (mut lo, mut hi, mut glo, mut ghi) = (0.0, 1.0, g0, g1);
    let tol = 1e-12 * (g0.abs() + g1.abs());
    let mut t = g0 / (g0 - g1);
    let mut side = 0;
    for _ in 0..16 {
        let gt = g(t);
        if gt.abs() <= tol || !gt.is_finite() {
            break;
        }
        if gt < 0.0 {
            (lo, glo) = (t, gt);
            if side < 0 {
                ghi *= 0.5;
            }
            side = -1;
        } else {
            (hi, ghi) = (t, gt);
            if side > 0 {
                glo *= 0.5;
            }
            side = 1;
        }
        t = (lo * ghi - hi * glo) / (ghi - glo);
    }
    t
}

/// `grad S / |grad S|` at `xi`; where the map is singular there (a pyramid's apex) it is taken a
/// little inside, towards the centroid; zero where the gradient vanishes.
fn iso_normal<S: Shape>(x: &[Vec3], s: &[f64], xi: Vec3) -> Vec3 {
    let mut g = cell::world_gradient::<S>(x, s, xi);
    if g == [0.0; 3] || !g.iter().all(|v| v.is_finite()) {
        let inner = add(xi, scale(sub(S::centroid(), xi), 1e-6));
        g = cell::world_gradient::<S>(x, s, inner);
    }
    let n = normalize(g);
    if n.iter().all(|v| v.is_finite()) {
        n
    } else {
        [0.0; 3]
    }
}

/// Push triangle `v`, wound so that its plane's normal agrees with its vertices' normals.
fn push_oriented(out: &mut SurfaceMesh, v: [u32; 3]) {
    let p = v.map(|i| out.positions[i as usize]);
    let geometric = cross(sub(p[1], p[0]), sub(p[2], p[0]));
    let normals = out.normals.as_ref().expect("normals");
    let mean = v.iter().fold([0.0; 3], |acc, &i| add(acc, normals[i as usize].map(|c| c as f64)));
    out.triangles.push(if dot(geometric, mean) < 0.0 { [v[0], v[2], v[1]] } else { v });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::det3;

    /// The sub-tetrahedra fill the reference domain: positive volumes summing to its volume.
    #[test]
    fn decompositions_fill_the_reference_domains() {
        for ty in CellType::ALL {
            let d = decomposition(ty);
            let mut total = 0.0;
            for t in &d.tets {
                let [a, b, c, e] = t.map(|i| d.points[i]);
                let v = det3(&[sub(b, a), sub(c, a), sub(e, a)]).abs() / 6.0;
                assert!(v > 0.0, "{ty:?}: flat sub-tetrahedron");
                total += v;
            }
            // In p coordinates the pyramid's domain is a pyramid of volume 1/3.
            let expected = match ty {
                CellType::Tetra | CellType::QuadraticTetra => 1.0 / 6.0,
                CellType::Wedge => 0.5,
                CellType::Pyramid => 1.0 / 3.0,
                _ => 1.0,
            };
            assert!((total - expected).abs() < 1e-14, "{ty:?}: {total} vs {expected}");
        }
        assert_eq!(decomposition(CellType::QuadraticTetra).tets.len(), 64);
        assert_eq!(decomposition(CellType::QuadraticHexahedron).tets.len(), 48);
    }
}
