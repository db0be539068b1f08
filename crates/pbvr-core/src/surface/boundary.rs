//! The mesh's boundary: its external faces, tessellated on the cells' own maps.
//!
//! **External faces.** Every cell type has a fixed list of faces ([`local_faces`]), numbered as
//! Exodus II numbers the sides of its element (side `k` is local face `k - 1`, in VTK node
//! order): a face is external when no other face of the mesh has the same corner nodes. Faces
//! are matched by their sorted distinct corner node ids (a parallel sort of all faces, then runs
//! of equal keys). Every cell takes part, degenerate and inverted ones too: their faces still
//! bound the mesh, and leaving them out would open holes. A face of repeated nodes (a collapsed
//! hexahedron) is matched by its distinct nodes (a quadrilateral with one repeated node is the
//! triangle of its neighbour); a face collapsed to an edge gives triangles of zero area.
//!
//! **Tessellation.** A face is parametrised in the cell's reference coordinates: a triangular
//! face with corners `c0, c1, c2` (reference points) as `xi(u, v) = c0 + u (c1 - c0) + v (c2 -
//! c0)`, `u, v >= 0, u + v <= 1`; a quadrilateral with corners `c0..c3` bilinearly,
//! `xi(u, v) = (1-u)(1-v) c0 + u (1-v) c1 + u v c2 + (1-u) v c3`. A pyramid's side face, whose
//! apex is the whole reference face `t = 1`, is `xi = (b(u / (1 - v)), v)` with `b` the base
//! edge. The grid points `u, v = i / n, j / n` (`n` subdivisions per edge) map to
//! `X(xi(u, v)) = sum_i N_i(xi) X_i` with the cell's shape functions, so quadratic faces come
//! out curved and non-planar bilinear faces too; a triangular face has `n^2` triangles, a
//! quadrilateral `2 n^2`.
//!
//! **Watertight.** Points on a face's edges are not taken from the cell's map but from the edge
//! alone, in a form that depends only on the edge's nodes: with `A, B` its corners in the order
//! of their node ids (and `M` its midpoint node on quadratic cells), the point at parameter
//! `t = k / n` from `A` is `(1 - t) A + t B` (linear edges) or
//! `A (1 - t)(1 - 2 t) + 4 M t (1 - t) + B t (2 t - 1)` (quadratic edges). That is what the shape
//! functions give on an edge (only the edge's nodes have non-zero weight there), and two faces
//! that share the edge compute the same bits. So, with one `n` for the whole mesh, adjacent
//! faces meet exactly along their shared edges. The default `n` is therefore the largest one
//! the faces need: 1 when all are linear triangles (tetrahedra), 2 with bilinear
//! quadrilaterals (hexahedra, wedges, pyramids), 4 with quadratic faces.
//!
//! **Normals.** At each grid point, the face tangents `X_u = sum_a dxi_a/du J[a]` and `X_v`
//! (`J[a][k] = dX_k / dxi_a`) give `n = X_u x X_v`; a pyramid's side face is planar, its normal
//! that of its corners. Each face is oriented outward: away from the cell's centroid
//! `X(centroid)`, tested at the face's centre (inverted cells, with `det J < 0`, come out right
//! too), and its triangles are wound counter-clockwise seen from outside.
//!
//! **Scalars.** With a point field, `S(xi)` by the cell's shape functions; with a cell field, the
//! cell's value.
//!
//! Vertices are not shared between faces (a triangle soup for drawing); the triangles of one
//! face share theirs.

use rayon::prelude::*;

use super::SurfaceMesh;
use crate::cell::{self, quadratic_hexahedron, quadratic_tetra, CellType, Shape, MAX_NODES};
use crate::error::{Error, Result};
use crate::geometry::{add, cross, dot, normalize, scale, sub, Vec3};
use crate::mesh::{Field, Mesh};

/// The faces of each type, as cyclic lists of local (VTK) corner nodes in Exodus II side order.
const TETRA_FACES: [&[usize]; 4] = [&[0, 1, 3], &[1, 2, 3], &[0, 3, 2], &[0, 2, 1]];
const HEXAHEDRON_FACES: [&[usize]; 6] = [&[0, 1, 5, 4], &[1, 2, 6, 5], &[2, 3, 7, 6], &[0, 4, 7, 3], &[0, 3, 2, 1], &[4, 5, 6, 7]];
/// Exodus's wedge sides in VTK node order (the Exodus wedge is VTK's with nodes 1, 2 and 4, 5
/// swapped).
const WEDGE_FACES: [&[usize]; 5] = [&[0, 2, 5, 3], &[2, 1, 4, 5], &[0, 3, 4, 1], &[0, 1, 2], &[3, 5, 4]];
/// Side faces list the apex last (the parametrisation of [`FaceMap::PyramidSide`]).
const PYRAMID_FACES: [&[usize]; 5] = [&[0, 1, 4], &[1, 2, 4], &[2, 3, 4], &[3, 0, 4], &[0, 3, 2, 1]];

/// Local faces of a cell type: corner nodes (local indices, cyclic order); face `k` is the
/// Exodus II side `k + 1` of the element.
pub fn local_faces(ty: CellType) -> &'static [&'static [usize]] {
    match ty {
        CellType::Tetra | CellType::QuadraticTetra => &TETRA_FACES,
        CellType::Hexahedron | CellType::QuadraticHexahedron => &HEXAHEDRON_FACES,
        CellType::Wedge => &WEDGE_FACES,
        CellType::Pyramid => &PYRAMID_FACES,
    }
}

/// Reference coordinates of a type's corner nodes.
fn reference_corner(ty: CellType, node: usize) -> Vec3 {
    match ty {
        CellType::Tetra | CellType::QuadraticTetra => quadratic_tetra::NODES[node],
        CellType::Hexahedron | CellType::QuadraticHexahedron => quadratic_hexahedron::NODES[node],
        CellType::Wedge => cell::wedge::NODES[node],
        CellType::Pyramid => cell::pyramid::NODES[node],
    }
}

/// The midpoint node of the edge `(a, b)` of a quadratic type (local indices), `None` on linear
/// types.
fn edge_node(ty: CellType, a: usize, b: usize) -> Option<usize> {
    let find = |edges: &[(usize, usize)], first: usize| {
        edges.iter().position(|&(p, q)| (p, q) == (a, b) || (p, q) == (b, a)).map(|k| first + k)
    };
    match ty {
        CellType::QuadraticTetra => find(&quadratic_tetra::EDGES, 4),
        CellType::QuadraticHexahedron => find(&quadratic_hexahedron::EDGES, 8),
        _ => None,
    }
}

/// The subdivisions per edge a face of type `ty` needs by default: 1 for a linear triangle, 2
/// for a bilinear quadrilateral, 4 for a quadratic face.
pub fn default_face_subdivisions(ty: CellType, face: usize) -> usize {
    match ty {
        CellType::QuadraticTetra | CellType::QuadraticHexahedron => 4,
        _ if local_faces(ty)[face].len() == 4 => 2,
        _ => 1,
    }
}

/// The distinct corner node ids of a face, sorted and padded with -1: its key for matching.
/// Repeated nodes count once, so a collapsed quadrilateral (a hexahedron with repeated nodes
/// standing for a wedge) matches the triangle of the cell beside it.
fn face_key(mesh: &Mesh, canon: &[i64], c: usize, corners: &[usize]) -> [i64; 4] {
    let base = mesh.offsets[c] as usize;
    let mut ids = [i64::MAX; 4];
    for (k, &l) in corners.iter().enumerate() {
        ids[k] = canon[mesh.connectivity[base + l] as usize];
    }
    ids.sort_unstable();
    let mut key = [-1i64; 4];
    let mut n = 0;
    for &id in ids.iter().take(corners.len()) {
        if n == 0 || key[n - 1] != id {
            key[n] = id;
            n += 1;
        }
    }
    key
}

/// Each point's node as faces are matched: the smallest index of the points with bit-identical
/// coordinates. Meshes often repeat a node where blocks meet or where a structured O-grid
/// closes on itself (the LOx post's seam); faces there are interior, not boundary.
fn canonical_nodes(mesh: &Mesh) -> Vec<i64> {
    let bits = |p: usize| mesh.points[p].map(|v| (if v == 0.0 { 0.0 } else { v }).to_bits());
    // Sorted by (coordinate bits, index), the keys computed once (a comparator that loads the
    // points would wait on memory at every comparison).
    let mut order: Vec<([u64; 3], u32)> = (0..mesh.points.len()).into_par_iter().map(|p| (bits(p), p as u32)).collect();
    order.par_sort_unstable();
    let mut canon = vec![0i64; mesh.points.len()];
    let mut first = 0usize;
    for (k, &(b, p)) in order.iter().enumerate() {
        if k == 0 || b != order[k - 1].0 {
            first = p as usize;
        }
        canon[p as usize] = first as i64;
    }
    canon
}

/// The external faces `(cell, local face)` of the mesh, in cell order: the faces whose sorted
/// distinct corner nodes (points at the same coordinates being one node) no other face has.
/// All cells count, invalid ones too.
pub fn external_faces(mesh: &Mesh) -> Vec<(usize, u8)> {
    let canon = canonical_nodes(mesh);
    let canon = &canon[..];
    if mesh.points.len() < u32::MAX as usize {
        // Node ids in 32 bits (the padding -1 becomes u32::MAX, above every id): 24-byte
        // records sort faster than 40-byte ones, to the same order.
        let narrow = |k: [i64; 4]| k.map(|v| v as u32);
        return unique_faces(mesh, canon, narrow);
    }
    unique_faces(mesh, canon, |k| k)
}

/// The faces whose key (as `key` maps it, order-preserving) no other face has, in cell order.
fn unique_faces<K: Ord + Copy + Send + Sync>(mesh: &Mesh, canon: &[i64], key: impl Fn([i64; 4]) -> K + Sync) -> Vec<(usize, u8)> {
    let key = &key;
    let mut all: Vec<(K, u64)> = (0..mesh.n_cells())
        .into_par_iter()
        .flat_map_iter(|c| {
            let faces = local_faces(mesh.cell_type(c));
            faces.iter().enumerate().map(move |(f, corners)| (key(face_key(mesh, canon, c, corners)), ((c as u64) << 3) | f as u64))
        })
        .collect();
    all.par_sort_unstable();
    let mut out = Vec::new();
    let mut i = 0;
    while i < all.len() {
        let mut j = i + 1;
        while j < all.len() && all[j].0 == all[i].0 {
            j += 1;
        }
        if j == i + 1 {
            out.push(((all[i].1 >> 3) as usize, (all[i].1 & 7) as u8));
        }
        i = j;
    }
    out.par_sort_unstable();
    out
}

/// The corners of faces `(cell, local face)` as keys that match across meshes: each face's
/// distinct corner coordinates, sorted (lexicographically by their bits, -0 read as 0) and
/// padded with +inf to four points. Two pieces of one mesh share a face exactly when their
/// keys are equal (pieces repeat the points they share), so the external faces of the whole
/// are the external faces of the pieces whose key no other piece's face has.
pub fn face_corner_keys(mesh: &Mesh, faces: &[(usize, u8)]) -> Vec<[f64; 12]> {
    faces
        .par_iter()
        .map(|&(c, f)| {
            let corners = local_faces(mesh.cell_type(c))[f as usize];
            let base = mesh.offsets[c] as usize;
            let bits = |v: f64| (if v == 0.0 { 0.0 } else { v }).to_bits();
            let mut pts: Vec<[f64; 3]> = corners
                .iter()
                .map(|&l| mesh.points[mesh.connectivity[base + l] as usize].map(|v| if v == 0.0 { 0.0 } else { v }))
                .collect();
            pts.sort_by_key(|p| p.map(bits));
            pts.dedup();
            let mut key = [f64::INFINITY; 12];
            for (k, p) in pts.iter().take(4).enumerate() {
                key[3 * k..3 * k + 3].copy_from_slice(p);
            }
            key
        })
        .collect()
}

/// Triangles of faces: the mesh and, per triangle, its cell and local face.
#[derive(Clone, Debug, PartialEq)]
pub struct FaceTriangles {
    pub mesh: SurfaceMesh,
    pub triangle_cells: Vec<u64>,
    pub triangle_faces: Vec<u8>,
}

/// The largest subdivisions the mesh accepts per face edge.
pub const MAX_SUBDIVISIONS: usize = 64;

/// The boundary of the mesh: its external faces ([`external_faces`]) tessellated by
/// [`tessellate_faces`] (`subdivisions` per face edge, default the largest the faces need),
/// with the field's values as scalars when `scalars`.
pub fn boundary(mesh: &Mesh, subdivisions: Option<usize>, scalars: bool) -> Result<FaceTriangles> {
    let faces = external_faces(mesh);
    tessellate_faces(mesh, &faces, subdivisions, scalars)
}

/// Tessellate the faces `(cell, local face)` ([`local_faces`]) with `subdivisions` per edge
/// (default: the largest [`default_face_subdivisions`] of the faces, so that they meet along
/// shared edges), per-vertex outward normals and, when `scalars`, the field's values.
pub fn tessellate_faces(mesh: &Mesh, faces: &[(usize, u8)], subdivisions: Option<usize>, scalars: bool) -> Result<FaceTriangles> {
    for &(c, f) in faces {
        if c >= mesh.n_cells() {
            return Err(Error::Invalid(format!("face of cell {c}: the mesh has {} cells", mesh.n_cells())));
        }
        let ty = mesh.cell_type(c);
        let n = local_faces(ty).len();
        if f as usize >= n {
            return Err(Error::Invalid(format!(
                "cell {c} ({}) has faces 0..{} (sides 1..{n}), got face {f}",
                ty.name(),
                n - 1
            )));
        }
    }
    let n = match subdivisions {
        Some(n) if n == 0 || n > MAX_SUBDIVISIONS => {
            return Err(Error::Invalid(format!("face subdivisions must be 1 to {MAX_SUBDIVISIONS}, got {n}")))
        }
        Some(n) => n,
        None => faces.iter().map(|&(c, f)| default_face_subdivisions(mesh.cell_type(c), f as usize)).max().unwrap_or(1),
    };
    let vertices: usize = faces.iter().map(|&(c, f)| face_vertex_count(local_faces(mesh.cell_type(c))[f as usize].len(), n)).sum();
    if vertices > u32::MAX as usize {
        return Err(Error::Invalid(format!(
            "{vertices} surface vertices do not fit 32-bit indices: use fewer subdivisions (now {n})"
        )));
    }
    let parts: Vec<FaceTriangles> = faces
        .par_chunks(1024)
        .map(|chunk| {
            let mut part = empty(scalars);
            for &(c, f) in chunk {
                crate::with_shape!(mesh.cell_type(c), S => tessellate_face::<S>(mesh, c, f as usize, n, scalars, &mut part));
            }
            part
        })
        .collect();
    Ok(concatenate(parts, scalars))
}

fn face_vertex_count(corners: usize, n: usize) -> usize {
    if corners == 3 {
        (n + 1) * (n + 2) / 2
    } else {
        (n + 1) * (n + 1)
    }
}

fn empty(scalars: bool) -> FaceTriangles {
    FaceTriangles {
        mesh: SurfaceMesh { positions: vec![], triangles: vec![], normals: Some(vec![]), scalars: scalars.then(Vec::new) },
        triangle_cells: vec![],
        triangle_faces: vec![],
    }
}

/// The parts one after another (indices shifted), in their order.
fn concatenate(parts: Vec<FaceTriangles>, scalars: bool) -> FaceTriangles {
    let mut out = empty(scalars);
    for p in parts {
        let base = out.mesh.positions.len() as u32;
        out.mesh.positions.extend(p.mesh.positions);
        out.mesh.triangles.extend(p.mesh.triangles.iter().map(|t| t.map(|i| i + base)));
        if let (Some(a), Some(b)) = (out.mesh.normals.as_mut(), p.mesh.normals) {
            a.extend(b);
        }
        if let (Some(a), Some(b)) = (out.mesh.scalars.as_mut(), p.mesh.scalars) {
            a.extend(b);
        }
        out.triangle_cells.extend(p.triangle_cells);
        out.triangle_faces.extend(p.triangle_faces);
    }
    out
}

/// How a face's parameters `(u, v)` map to reference coordinates.
#[derive(Clone, Copy)]
enum FaceMap {
    Triangle([Vec3; 3]),
    Quad([Vec3; 4]),
    /// A pyramid side `(c0, c1, apex)`: `xi = (c0 + (u / (1 - v)) (c1 - c0), v)`.
    PyramidSide([Vec3; 2]),
}

impl FaceMap {
    /// `xi(u, v)` and the tangents `dxi/du`, `dxi/dv` (unused on pyramid sides).
    fn eval(&self, u: f64, v: f64) -> (Vec3, Vec3, Vec3) {
        match *self {
            FaceMap::Triangle([c0, c1, c2]) => {
                let (du, dv) = (sub(c1, c0), sub(c2, c0));
                (add(c0, add(scale(du, u), scale(dv, v))), du, dv)
            }
            FaceMap::Quad([c0, c1, c2, c3]) => {
                let mut xi = [0.0; 3];
                for k in 0..3 {
                    xi[k] = (1.0 - u) * (1.0 - v) * c0[k] + u * (1.0 - v) * c1[k] + u * v * c2[k] + (1.0 - u) * v * c3[k];
                }
                let du = add(scale(sub(c1, c0), 1.0 - v), scale(sub(c2, c3), v));
                let dv = add(scale(sub(c3, c0), 1.0 - u), scale(sub(c2, c1), u));
                (xi, du, dv)
            }
            FaceMap::PyramidSide([c0, c1]) => {
                let w = if v < 1.0 { u / (1.0 - v) } else { 0.0 };
                let b = add(c0, scale(sub(c1, c0), w));
                ([b[0], b[1], v], [0.0; 3], [0.0; 3])
            }
        }
    }
}

/// The point at `k / n` along the edge from node `a` to node `b` (global ids; `m` its midpoint
/// node on quadratic cells), computed from the edge's nodes in the order of their ids so that
/// every face through the edge gets the same bits.
fn edge_point(points: &[Vec3], a: i64, b: i64, m: Option<i64>, k: usize, n: usize) -> Vec3 {
    let (a, b, k) = if a <= b { (a, b, k) } else { (b, a, n - k) };
    let (pa, pb) = (points[a as usize], points[b as usize]);
    if k == 0 {
        return pa;
    }
    if k == n {
        return pb;
    }
    let t = k as f64 / n as f64;
    let mut p = [0.0; 3];
    match m {
        None => {
            for d in 0..3 {
                p[d] = (1.0 - t) * pa[d] + t * pb[d];
            }
        }
        Some(m) => {
            let pm = points[m as usize];
            let (wa, wm, wb) = ((1.0 - t) * (1.0 - 2.0 * t), 4.0 * t * (1.0 - t), t * (2.0 * t - 1.0));
            for d in 0..3 {
                p[d] = wa * pa[d] + wm * pm[d] + wb * pb[d];
            }
        }
    }
    p
}

/// The tessellation of local face `f` of cell `c` (type `S`) with `n` subdivisions, appended.
fn tessellate_face<S: Shape>(mesh: &Mesh, c: usize, f: usize, n: usize, scalars: bool, out: &mut FaceTriangles) {
    let mut x = [[0.0; 3]; MAX_NODES];
    let mut s = [0.0; MAX_NODES];
    let k = mesh.gather(c, &mut x, &mut s);
    let (x, s) = (&x[..k], &s[..k]);
    let base = mesh.offsets[c] as usize;
    let node = |l: usize| mesh.connectivity[base + l];
    let corners = local_faces(S::TYPE)[f];
    let nc = corners.len();
    let refs: Vec<Vec3> = corners.iter().map(|&l| reference_corner(S::TYPE, l)).collect();
    let map = match (S::TYPE, nc) {
        (CellType::Pyramid, 3) => FaceMap::PyramidSide([refs[0], refs[1]]),
        (_, 3) => FaceMap::Triangle([refs[0], refs[1], refs[2]]),
        _ => FaceMap::Quad([refs[0], refs[1], refs[2], refs[3]]),
    };
    // A pyramid side is the planar triangle of its corners.
    let flat_normal = cross(sub(x[corners[1]], x[corners[0]]), sub(x[corners[2]], x[corners[0]]));
    let zero = [0.0; MAX_NODES];
    let normal_at = |u: f64, v: f64| -> Vec3 {
        if let FaceMap::PyramidSide(_) = map {
            return flat_normal;
        }
        let (xi, du, dv) = map.eval(u, v);
        let j = cell::jacobian_and_local_gradient::<S>(x, &zero[..S::NODES], xi).0;
        let tangent = |d: Vec3| add(add(scale(j[0], d[0]), scale(j[1], d[1])), scale(j[2], d[2]));
        cross(tangent(du), tangent(dv))
    };
    // Outward: away from the cell's centroid, tested at the face's centre.
    let (uc, vc) = if nc == 3 { (1.0 / 3.0, 1.0 / 3.0) } else { (0.5, 0.5) };
    let centre = cell::world_from_local::<S>(x, map.eval(uc, vc).0);
    let inside = cell::world_from_local::<S>(x, S::centroid());
    let outward = dot(normal_at(uc, vc), sub(centre, inside)) >= 0.0;
    let sign = if outward { 1.0 } else { -1.0 };

    // The edge through the face-local corners (p, q), and the step along it.
    let edge = |p: usize, q: usize, k: usize| -> Vec3 {
        let (a, b) = (corners[p], corners[q]);
        edge_point(mesh.points, node(a), node(b), edge_node(S::TYPE, a, b).map(node), k, n)
    };
    let first = out.mesh.positions.len() as u32;
    let mut push = |i: usize, j: usize| {
        let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
        let on_edge = if nc == 3 {
            if j == 0 {
                Some(edge(0, 1, i))
            } else if i == 0 {
                Some(edge(0, 2, j))
            } else if i + j == n {
                Some(edge(1, 2, j))
            } else {
                None
            }
        } else if j == 0 {
            Some(edge(0, 1, i))
        } else if i == n {
            Some(edge(1, 2, j))
        } else if j == n {
            Some(edge(3, 2, i))
        } else if i == 0 {
            Some(edge(0, 3, j))
        } else {
            None
        };
        let xi = map.eval(u, v).0;
        let p = on_edge.unwrap_or_else(|| cell::world_from_local::<S>(x, xi));
        out.mesh.positions.push(p);
        let nv = normalize(scale(normal_at(u, v), sign));
        let nv = if nv.iter().all(|v| v.is_finite()) { nv } else { [0.0; 3] };
        out.mesh.normals.as_mut().expect("normals").push(nv.map(|v| v as f32));
        if scalars {
            let value = match mesh.field {
                Field::Point(_) => cell::interpolate::<S>(s, xi),
                Field::Cell(v) => v[c],
            };
            out.mesh.scalars.as_mut().expect("scalars").push(value as f32);
        }
    };
    // Grid points in rows of j; `index(i, j)` finds them.
    let mut row_start = Vec::with_capacity(n + 2);
    let mut count = 0u32;
    for j in 0..=n {
        row_start.push(count);
        let imax = if nc == 3 { n - j } else { n };
        for i in 0..=imax {
            push(i, j);
            count += 1;
        }
    }
    let index = |i: usize, j: usize| first + row_start[j] + i as u32;
    let mut tri = |a: u32, b: u32, c2: u32| {
        out.mesh.triangles.push(if outward { [a, b, c2] } else { [a, c2, b] });
        out.triangle_cells.push(c as u64);
        out.triangle_faces.push(f as u8);
    };
    for j in 0..n {
        let imax = if nc == 3 { n - j } else { n };
        for i in 0..imax {
            if nc == 3 {
                tri(index(i, j), index(i + 1, j), index(i, j + 1));
                if i + 1 < imax {
                    tri(index(i + 1, j), index(i + 1, j + 1), index(i, j + 1));
                }
            } else {
                tri(index(i, j), index(i + 1, j), index(i + 1, j + 1));
                tri(index(i, j), index(i + 1, j + 1), index(i, j + 1));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faces_cover_the_reference_boundary_once() {
        // Every face's corners lie on one face of the reference domain, and the faces' corner
        // sets are distinct.
        for ty in CellType::ALL {
            let faces = local_faces(ty);
            let mut keys: Vec<Vec<usize>> = faces.iter().map(|f| { let mut k = f.to_vec(); k.sort(); k }).collect();
            keys.sort();
            keys.dedup();
            assert_eq!(keys.len(), faces.len(), "{ty:?}");
            let corners: usize = faces.iter().map(|f| f.len()).sum();
            // Euler: each corner-edge of the polyhedron is in two faces.
            let edges = corners / 2;
            let vertices = match ty {
                CellType::Tetra | CellType::QuadraticTetra => 4,
                CellType::Hexahedron | CellType::QuadraticHexahedron => 8,
                CellType::Wedge => 6,
                CellType::Pyramid => 5,
            };
            assert_eq!(vertices + faces.len(), edges + 2, "{ty:?}");
        }
    }

    #[test]
    fn edge_points_do_not_depend_on_the_direction() {
        let points = [[0.1, 0.2, 0.3], [1.7, -0.3, 0.9], [0.8, 0.4, 0.5]];
        for k in 0..=5 {
            assert_eq!(edge_point(&points, 0, 1, None, k, 5), edge_point(&points, 1, 0, None, 5 - k, 5));
            assert_eq!(edge_point(&points, 0, 1, Some(2), k, 5), edge_point(&points, 1, 0, Some(2), 5 - k, 5));
        }
    }
}
