//! The geometry of surfaces from the mesh: boundaries (external faces on the cells' maps),
//! isosurfaces and plane sections, against analytic areas and volumes.

mod common;

use std::collections::HashMap;

use common::{box_hexahedra, split_hexahedra, HexSplit, OwnedMesh};
use pbvr_core::cell::{self, QuadraticHexahedron, QuadraticTetra};
use pbvr_core::surface::{boundary, external_faces, isosurface, plane_section, tessellate_faces};
use pbvr_core::SurfaceMesh;

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

fn area(m: &SurfaceMesh) -> f64 {
    m.triangles
        .iter()
        .map(|t| {
            let p = t.map(|i| m.positions[i as usize]);
            0.5 * norm(cross(sub(p[1], p[0]), sub(p[2], p[0])))
        })
        .sum()
}

/// The volume the triangles enclose (divergence theorem): positive when they face outward.
fn enclosed_volume(m: &SurfaceMesh) -> f64 {
    m.triangles
        .iter()
        .map(|t| {
            let p = t.map(|i| m.positions[i as usize]);
            dot(p[0], cross(p[1], p[2])) / 6.0
        })
        .sum()
}

/// Every edge, after merging vertices of identical coordinates, is used by exactly two
/// triangles; returns the number of bad edges.
fn open_edges(m: &SurfaceMesh) -> usize {
    let mut id = HashMap::new();
    let merged: Vec<usize> = m
        .positions
        .iter()
        .map(|p| {
            let n = id.len();
            *id.entry(p.map(f64::to_bits)).or_insert(n)
        })
        .collect();
    let mut edges: HashMap<(usize, usize), usize> = HashMap::new();
    for t in &m.triangles {
        let v = t.map(|i| merged[i as usize]);
        if v[0] == v[1] || v[1] == v[2] || v[0] == v[2] {
            continue;
        }
        for k in 0..3 {
            let (a, b) = (v[k], v[(k + 1) % 3]);
            *edges.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    edges.values().filter(|&&c| c != 2).count()
}

/// Normals are unit, agree with the triangles' winding, and point away from `centre` (convex
/// cells).
fn check_outward(m: &SurfaceMesh, centre: [f64; 3]) {
    let normals = m.normals.as_ref().expect("normals");
    for (p, n) in m.positions.iter().zip(normals) {
        let n = n.map(|v| v as f64);
        assert!((norm(n) - 1.0).abs() < 1e-6, "normal {n:?} is not unit");
        assert!(dot(n, sub(*p, centre)) > 0.0, "normal {n:?} at {p:?} points inward");
    }
    for t in &m.triangles {
        let p = t.map(|i| m.positions[i as usize]);
        let g = cross(sub(p[1], p[0]), sub(p[2], p[0]));
        let n = normals[t[0] as usize].map(|v| v as f64);
        assert!(dot(g, n) > 0.0, "triangle {t:?} wound against its normal");
    }
}

fn single(ty: u8, points: Vec<[f64; 3]>) -> OwnedMesh {
    let n = points.len();
    let s = points.iter().map(|p| p[0] + 2.0 * p[1] - p[2]).collect();
    OwnedMesh::from_cells(points, vec![(ty, (0..n as i64).collect())], s)
}

fn unit_cube() -> Vec<[f64; 3]> {
    cell::hexahedron::NODES.to_vec()
}

fn centroid(p: &[[f64; 3]]) -> [f64; 3] {
    let mut c = [0.0; 3];
    for q in p {
        for k in 0..3 {
            c[k] += q[k] / p.len() as f64;
        }
    }
    c
}

/// Boundary of one cell: area, enclosed volume, watertight and outward.
fn check_single(m: &OwnedMesh, sub: Option<usize>, area_expected: f64, volume_expected: f64) -> SurfaceMesh {
    let b = boundary(&m.view(), sub, true).unwrap().mesh;
    b.check().unwrap();
    let a = area(&b);
    assert!((a - area_expected).abs() < 1e-12 * area_expected.max(1.0), "area {a} vs {area_expected}");
    let v = enclosed_volume(&b);
    assert!((v - volume_expected).abs() < 1e-12, "enclosed volume {v} vs {volume_expected}");
    assert_eq!(open_edges(&b), 0, "not watertight");
    check_outward(&b, centroid(&m.points));
    b
}

#[test]
fn single_linear_cells_have_their_analytic_areas() {
    let cube = check_single(&single(12, unit_cube()), None, 6.0, 1.0);
    assert_eq!(cube.triangles.len(), 6 * 2 * 4, "bilinear faces default to 2 subdivisions");
    let tet = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let b = check_single(&single(10, tet), None, 1.5 + 3f64.sqrt() / 2.0, 1.0 / 6.0);
    assert_eq!(b.triangles.len(), 4);
    let wedge = vec![[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 1.0], [1.0, 0.0, 1.0]];
    check_single(&single(13, wedge.clone()), None, 3.0 + 2f64.sqrt(), 0.5);
    // Listed the other way round (det J < 0): still outward.
    let mirrored = vec![wedge[0], wedge[2], wedge[1], wedge[3], wedge[5], wedge[4]];
    check_single(&single(13, mirrored), None, 3.0 + 2f64.sqrt(), 0.5);
    let pyramid = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.5, 0.5, 1.0]];
    check_single(&single(14, pyramid), Some(3), 1.0 + 2.0 * 1.25f64.sqrt(), 1.0 / 3.0);
    // Straight quadratic cells: the same shapes.
    let mut qt = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for (a, b) in cell::quadratic_tetra::EDGES {
        qt.push([0.5 * (qt[a][0] + qt[b][0]), 0.5 * (qt[a][1] + qt[b][1]), 0.5 * (qt[a][2] + qt[b][2])]);
    }
    check_single(&single(24, qt), None, 1.5 + 3f64.sqrt() / 2.0, 1.0 / 6.0);
    check_single(&single(25, cell::quadratic_hexahedron::NODES.to_vec()), None, 6.0, 1.0);
}

/// A trilinear hexahedron's face `(a, b, c, d)` (cyclic) has the area `int |X_u x X_v|` of the
/// bilinear patch, here by the midpoint rule on 2048 x 2048 points.
fn bilinear_area(a: [f64; 3], b: [f64; 3], c: [f64; 3], d: [f64; 3]) -> f64 {
    let m = 2048;
    let h = 1.0 / m as f64;
    let mut total = 0.0;
    for i in 0..m {
        for j in 0..m {
            let (u, v) = ((i as f64 + 0.5) * h, (j as f64 + 0.5) * h);
            let mut xu = [0.0; 3];
            let mut xv = [0.0; 3];
            for k in 0..3 {
                xu[k] = (1.0 - v) * (b[k] - a[k]) + v * (c[k] - d[k]);
                xv[k] = (1.0 - u) * (d[k] - a[k]) + u * (c[k] - b[k]);
            }
            total += norm(cross(xu, xv)) * h * h;
        }
    }
    total
}

#[test]
fn a_distorted_hexahedron_has_the_area_of_its_bilinear_faces() {
    let x = vec![
        [0.0, 0.0, 0.0],
        [1.2, 0.1, 0.0],
        [1.0, 1.1, 0.3],
        [-0.1, 0.9, 0.0],
        [0.1, 0.0, 1.0],
        [1.0, -0.2, 1.3],
        [1.3, 1.0, 0.9],
        [0.0, 1.2, 1.1],
    ];
    let faces = [[0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [0, 4, 7, 3], [0, 3, 2, 1], [4, 5, 6, 7]];
    let exact: f64 = faces.iter().map(|f| bilinear_area(x[f[0]], x[f[1]], x[f[2]], x[f[3]])).sum();
    let m = single(12, x.clone());
    let mut last = f64::INFINITY;
    for n in [1, 2, 4, 8, 16, 32] {
        let b = boundary(&m.view(), Some(n), false).unwrap().mesh;
        assert_eq!(open_edges(&b), 0);
        let err = (area(&b) - exact).abs();
        assert!(err < last, "n = {n}: error {err} did not shrink from {last}");
        last = err;
        if n == 1 {
            // Non-planar faces: two flat triangles per face miss the area.
            assert!(err > 1e-4 * exact, "the test's faces are too flat to tell");
        }
    }
    assert!(last < 1e-4 * exact, "n = 32: error {last} of {exact}");
    // The triangulated volume converges to the cell's.
    let b = boundary(&m.view(), Some(32), false).unwrap().mesh;
    let v = cell::volume::<cell::Hexahedron>(&x);
    assert!((enclosed_volume(&b) - v).abs() < 1e-3 * v, "{} vs {v}", enclosed_volume(&b));
    check_outward(&b, centroid(&x));
}

/// Areas at `n` and `2 n` subdivisions, converging (second order) to a limit.
fn converging_areas(m: &OwnedMesh, volume: f64) {
    let areas: Vec<f64> = [2, 4, 8, 16, 32]
        .iter()
        .map(|&n| {
            let b = boundary(&m.view(), Some(n), false).unwrap().mesh;
            assert_eq!(open_edges(&b), 0, "n = {n}: not watertight");
            assert!(enclosed_volume(&b) > 0.0);
            area(&b)
        })
        .collect();
    let diffs: Vec<f64> = areas.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
    for w in diffs.windows(2) {
        let ratio = w[0] / w[1];
        assert!(ratio > 3.0 && ratio < 5.0, "area differences {diffs:?} do not shrink 4x per halving");
    }
    assert!(diffs[0] > 1e-6, "the test cell is not curved enough: {areas:?}");
    let b = boundary(&m.view(), Some(32), false).unwrap().mesh;
    assert!((enclosed_volume(&b) - volume).abs() < 1e-3 * volume, "{} vs {volume}", enclosed_volume(&b));
}

#[test]
fn curved_quadratic_cells_converge() {
    let mut qt = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for (a, b) in cell::quadratic_tetra::EDGES {
        qt.push([0.5 * (qt[a][0] + qt[b][0]), 0.5 * (qt[a][1] + qt[b][1]), 0.5 * (qt[a][2] + qt[b][2])]);
    }
    qt[4][1] -= 0.1; // edge (0, 1) bulges out of y = 0
    qt[5][0] += 0.08; // edge (1, 2) bulges out of the slanted face
    qt[5][1] += 0.08;
    qt[9][2] += 0.05;
    let v = cell::volume::<QuadraticTetra>(&qt);
    converging_areas(&single(24, qt), v);

    let mut qh = cell::quadratic_hexahedron::NODES.to_vec();
    qh[8][1] -= 0.15;
    qh[13][0] += 0.1;
    qh[18][2] += 0.1;
    let v = cell::volume::<QuadraticHexahedron>(&qh);
    converging_areas(&single(25, qh), v);
}

#[test]
fn a_grid_has_only_its_outer_faces() {
    let hexes = box_hexahedra([2, 2, 2], [1.0, 2.0, 3.0], |p| p[0] + p[1] * p[2]);
    let outer = 2.0 * (1.0 * 2.0 + 2.0 * 3.0 + 1.0 * 3.0);
    let faces = external_faces(&hexes.view());
    assert_eq!(faces.len(), 24);
    for split in [
        HexSplit::Hexahedron,
        HexSplit::Tetrahedra,
        HexSplit::Wedges,
        HexSplit::Pyramids,
        HexSplit::QuadraticTetrahedra,
        HexSplit::QuadraticHexahedron,
    ] {
        let m = split_hexahedra(&hexes, 0.1, |_| split);
        let faces = external_faces(&m.view());
        let expected = match split {
            HexSplit::Hexahedron | HexSplit::QuadraticHexahedron | HexSplit::Pyramids => 24,
            HexSplit::Tetrahedra | HexSplit::QuadraticTetrahedra => 48,
            // The faces x = const are two wedge triangles each; the others one wedge quadrilateral.
            HexSplit::Wedges => 16 + 8 + 8,
        };
        assert_eq!(faces.len(), expected, "{split:?}");
        let b = boundary(&m.view(), None, true).unwrap();
        b.mesh.check().unwrap();
        let a = area(&b.mesh);
        assert!((a - outer).abs() < 1e-11, "{split:?}: area {a} vs {outer}");
        let v = enclosed_volume(&b.mesh);
        assert!((v - 6.0).abs() < 1e-11, "{split:?}: volume {v}");
        assert_eq!(open_edges(&b.mesh), 0, "{split:?}: not watertight");
        check_outward(&b.mesh, [0.5, 1.0, 1.5]);
        // The field on the boundary is the field's values there (linear along straight
        // edges: exact at the corners, interpolated inside).
        let s = b.mesh.scalars.as_ref().unwrap();
        for (p, &v) in b.mesh.positions.iter().zip(s) {
            if matches!(split, HexSplit::Hexahedron) {
                assert!((v as f64 - (p[0] + p[1] * p[2])).abs() < 1e-5, "{p:?}: {v}");
            }
        }
        // Per triangle: its cell and face.
        assert_eq!(b.triangle_cells.len(), b.mesh.triangles.len());
        assert_eq!(b.triangle_faces.len(), b.mesh.triangles.len());
    }
}

#[test]
fn a_mixed_mesh_is_watertight() {
    // A unit cube, a pyramid on its top (apex 1/2 above it) and a wedge on its face x = 1.
    let mut points = unit_cube();
    points.push([0.5, 0.5, 1.5]); // 8: apex
    points.push([1.5, 0.5, 0.0]); // 9
    points.push([1.5, 0.5, 1.0]); // 10
    let mut cells = vec![(12u8, (0..8).collect::<Vec<i64>>()), (14u8, vec![4, 5, 6, 7, 8])];
    // Wedge triangle (1, 2, 9) at z = 0 and (5, 6, 10) at z = 1, ordered for det J > 0.
    let w = vec![1i64, 2, 9, 5, 6, 10];
    cells.push((13u8, w));
    let s = points.iter().map(|p| p[2]).collect();
    let m = OwnedMesh::from_cells(points, cells, s);
    assert_eq!(cell::validity::<cell::Wedge>(&[m.points[1], m.points[2], m.points[9], m.points[5], m.points[6], m.points[10]]), cell::Validity::Valid);
    let b = boundary(&m.view(), None, true).unwrap().mesh;
    let expected = 4.0 + 4.0 * 0.5 * 0.5f64.sqrt() + 0.5 + 2.0 * 0.5f64.sqrt();
    assert!((area(&b) - expected).abs() < 1e-12, "{} vs {expected}", area(&b));
    assert!((enclosed_volume(&b) - (1.0 + 1.0 / 6.0 + 0.25)).abs() < 1e-12);
    assert_eq!(open_edges(&b), 0);
    assert_eq!(external_faces(&m.view()).len(), 4 + 4 + 4);
}

#[test]
fn faces_are_checked() {
    let m = single(10, vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
    let e = tessellate_faces(&m.view(), &[(0, 4)], None, false).unwrap_err().to_string();
    assert!(e.contains("faces 0..3"), "{e}");
    let e = tessellate_faces(&m.view(), &[(1, 0)], None, false).unwrap_err().to_string();
    assert!(e.contains("1 cells"), "{e}");
    assert!(boundary(&m.view(), Some(0), false).is_err());
    // One face: its triangle and nothing else.
    let t = tessellate_faces(&m.view(), &[(0, 3)], None, false).unwrap();
    assert_eq!(t.mesh.triangles.len(), 1);
    assert!(t.mesh.positions.iter().all(|p| p[2] == 0.0), "side 4 of a tetra is (1, 3, 2): z = 0");
    assert_eq!(t.triangle_faces, vec![3]);
}

/// A box `[0, 2] x [0, 1] x [0, 1]` of 4 x 3 x 3 hexahedra, split as `split`, field `f`.
fn box_of(split: HexSplit, slide: f64, f: impl Fn([f64; 3]) -> f64) -> OwnedMesh {
    let hexes = box_hexahedra([4, 3, 3], [2.0, 1.0, 1.0], f);
    split_hexahedra(&hexes, slide, |_| split)
}

const SPLITS: [HexSplit; 6] = [
    HexSplit::Hexahedron,
    HexSplit::Tetrahedra,
    HexSplit::Wedges,
    HexSplit::Pyramids,
    HexSplit::QuadraticTetrahedra,
    HexSplit::QuadraticHexahedron,
];

#[test]
fn isosurfaces_of_a_linear_field_are_planes() {
    // S = x + y / 2; S = 1 is the plane through (1, 0) and (1/2, 1), extruded along z.
    let f = |p: [f64; 3]| p[0] + 0.5 * p[1];
    let exact = 1.25f64.sqrt();
    let g = [1.0 / exact, 0.5 / exact, 0.0];
    for split in SPLITS {
        let m = box_of(split, 0.0, f);
        let iso = isosurface(&m.view(), 1.0).unwrap();
        iso.check().unwrap();
        let a = area(&iso);
        assert!((a - exact).abs() < 1e-11, "{split:?}: area {a} vs {exact}");
        let normals = iso.normals.as_ref().unwrap();
        for (p, n) in iso.positions.iter().zip(normals) {
            assert!((f(*p) - 1.0).abs() < 1e-12, "{split:?}: vertex {p:?} off the plane");
            for k in 0..3 {
                assert!((n[k] as f64 - g[k]).abs() < 1e-6, "{split:?}: normal {n:?}");
            }
        }
        assert!(iso.scalars.as_ref().unwrap().iter().all(|&s| s == 1.0));
        // Wound along +grad S.
        for t in &iso.triangles {
            let p = t.map(|i| iso.positions[i as usize]);
            let c = cross(sub(p[1], p[0]), sub(p[2], p[0]));
            assert!(dot(c, g) >= 0.0, "{split:?}: triangle against grad S");
        }
        // Outside the range: nothing.
        assert!(isosurface(&m.view(), 5.0).unwrap().triangles.is_empty());
    }
    // Curved parametrisations (edge nodes slid along the edges, so S is not linear in xi):
    // the vertices are refined onto the surface, and a plane's chords are the plane.
    for split in [HexSplit::QuadraticTetrahedra, HexSplit::QuadraticHexahedron] {
        for slide in [0.1, 0.05] {
            let iso = isosurface(&box_of(split, slide, f).view(), 1.0).unwrap();
            let err = (area(&iso) - exact).abs();
            let off = iso.positions.iter().map(|p| (f(*p) - 1.0).abs()).fold(0.0, f64::max);
            assert!(err < 1e-9 && off < 1e-10, "{split:?}, slide {slide}: area error {err}, S off by {off}");
        }
    }
}

#[test]
fn isosurfaces_of_a_quadratic_field_converge_to_the_sphere() {
    // S = |X - c|^2 is reproduced exactly by quadratic cells; S = r^2 is a sphere of area
    // 4 pi r^2, approached from inside by chords (second order).
    let c = [1.0, 0.5, 0.5];
    let r = 0.4;
    let f = move |p: [f64; 3]| (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2);
    let exact = 4.0 * std::f64::consts::PI * r * r;
    let mut errors = vec![];
    for n in [[4, 2, 2], [8, 4, 4]] {
        let hexes = box_hexahedra(n, [2.0, 1.0, 1.0], f);
        let m = split_hexahedra(&hexes, 0.0, |_| HexSplit::QuadraticTetrahedra);
        // Quadratic nodes carry the exact field (the builder interpolates it linearly).
        let mut m = m;
        m.scalars = m.points.iter().map(|&p| f(p)).collect();
        let iso = isosurface(&m.view(), r * r).unwrap();
        let off = iso.positions.iter().map(|&p| (f(p).sqrt() - r).abs()).fold(0.0, f64::max);
        assert!(off < 1e-9, "vertices off the sphere by {off}");
        let normals = iso.normals.as_ref().unwrap();
        for (p, n) in iso.positions.iter().zip(normals) {
            let radial = sub(*p, c);
            assert!(dot(n.map(|v| v as f64), radial) > 0.999 * norm(radial), "normal {n:?} at {p:?} not radial");
        }
        errors.push(exact - area(&iso));
    }
    assert!(errors[0] > 0.0 && errors[1] > 0.0, "chords lie inside: {errors:?}");
    assert!(errors[1] < errors[0] / 3.0 && errors[1] < 1e-2 * exact, "{errors:?}");
}

#[test]
fn isosurfaces_of_cell_fields_are_refused() {
    let mut m = box_of(HexSplit::Hexahedron, 0.0, |p| p[0]);
    m.cell_field = true;
    m.scalars = (0..m.cell_types.len()).map(|c| c as f64).collect();
    let e = isosurface(&m.view(), 1.0).unwrap_err().to_string();
    assert!(e.contains("cell field"), "{e}");
}

#[test]
fn plane_sections_of_a_box_have_the_analytic_area() {
    let f = |p: [f64; 3]| 1.0 + p[0] - 2.0 * p[1] + 0.5 * p[2];
    for split in SPLITS {
        let m = box_of(split, 0.0, f);
        // x + y = 1.5: from (1.5, 0) to (0.5, 1), extruded along z.
        let s = plane_section(&m.view(), [1.0, 0.5, 0.5], [1.0, 1.0, 0.0], true).unwrap();
        s.check().unwrap();
        let a = area(&s);
        assert!((a - 2f64.sqrt()).abs() < 1e-11, "{split:?}: area {a}");
        let scalars = s.scalars.as_ref().unwrap();
        for (p, &v) in s.positions.iter().zip(scalars) {
            assert!((p[0] + p[1] - 1.5).abs() < 1e-12);
            assert!((v as f64 - f(*p)).abs() < 1e-5, "{split:?}: scalar {v} at {p:?}");
        }
        let h = 0.5f64.sqrt() as f32;
        assert!(s.normals.as_ref().unwrap().iter().all(|n| (n[0] - h).abs() < 1e-6 && (n[1] - h).abs() < 1e-6 && n[2] == 0.0));
        // Through a layer of nodes (x = 1): the section once, not once per side.
        let s = plane_section(&m.view(), [1.0, 0.0, 0.0], [-2.0, 0.0, 0.0], false).unwrap();
        assert!(s.scalars.is_none());
        assert!((area(&s) - 1.0).abs() < 1e-11, "{split:?}: node layer area {}", area(&s));
    }
    let m = box_of(HexSplit::Hexahedron, 0.0, f);
    assert!(plane_section(&m.view(), [0.0; 3], [0.0; 3], false).is_err());
    // A cell field colours the section with the cells' values.
    let mut mc = m.clone();
    mc.cell_field = true;
    mc.scalars = (0..mc.cell_types.len()).map(|c| c as f64).collect();
    let s = plane_section(&mc.view(), [0.25, 0.0, 0.0], [1.0, 0.0, 0.0], true).unwrap();
    let cells_in_first_column: Vec<f32> = (0..36).filter(|c| c % 4 == 0).map(|c| c as f32).collect();
    assert!(s.scalars.unwrap().iter().all(|v| cells_in_first_column.contains(v)));
}

#[test]
fn output_does_not_depend_on_the_thread_count() {
    let m = box_of(HexSplit::QuadraticTetrahedra, 0.1, |p| (p[0] * 3.0).sin() + p[1] * p[2]);
    let run = |threads| {
        pbvr_core::with_threads(threads, || {
            let v = m.view();
            (boundary(&v, None, true).unwrap(), isosurface(&v, 0.5).unwrap(), plane_section(&v, [1.0, 0.5, 0.5], [1.0, 2.0, 3.0], true).unwrap())
        })
        .unwrap()
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a, b);
    assert!(!a.1.triangles.is_empty() && !a.2.triangles.is_empty());
}

#[test]
fn collapsed_hexahedra_match_their_neighbours_faces() {
    // A unit cube; a wedge written as a hexahedron with repeated nodes on its face x = 1; a
    // wedge beside the collapsed cell's quadrilateral (2, 8, 9, 6); a tetrahedron under its
    // bottom, the quadrilateral (1, 8, 8, 2) that is the triangle (1, 8, 2).
    let mut points = unit_cube();
    points.push([1.5, 0.5, 0.0]); // 8
    points.push([1.5, 0.5, 1.0]); // 9
    points.push([1.0, 1.5, 0.0]); // 10
    points.push([1.0, 1.5, 1.0]); // 11
    points.push([1.2, 0.5, -1.0]); // 12
    let collapsed = vec![1i64, 8, 8, 2, 5, 9, 9, 6];
    let wedge = vec![2i64, 10, 8, 6, 11, 9];
    let tet = vec![1i64, 2, 8, 12];
    let cells = vec![(12u8, (0..8).collect::<Vec<i64>>()), (12u8, collapsed), (13u8, wedge), (10u8, tet)];
    let s = points.iter().map(|p| p[0]).collect();
    let m = OwnedMesh::from_cells(points.clone(), cells, s);
    let faces = external_faces(&m.view());
    // Cube 5; collapsed cell: its quadrilateral (1, 8, 9, 5), its top and the face collapsed
    // to the edge (8, 9); wedge: 2 triangles, 2 quadrilaterals; tetrahedron 3.
    assert_eq!(faces.len(), 5 + 3 + 4 + 3, "{faces:?}");
    assert!(!faces.contains(&(1, 4)), "the collapsed bottom is the tetrahedron's face");
    let b = boundary(&m.view(), None, false).unwrap().mesh;
    assert_eq!(open_edges(&b), 0);
    let tri = |a: usize, b: usize, c: usize| 0.5 * norm(cross(sub(points[b], points[a]), sub(points[c], points[a])));
    let r = 0.5f64.sqrt();
    // Cube 5; collapsed cell: the quadrilateral over (1)-(8) (length r) and its top (1/4);
    // wedge: two triangles of 1/8 and the quadrilaterals over (2)-(10) (length 1/2) and
    // (10)-(8) (length sqrt(5/4)); the tetrahedron's three sides.
    let expected = 5.0 + r + 0.25 + 0.25 + 0.5 + 1.25f64.sqrt() + tri(1, 2, 12) + tri(2, 8, 12) + tri(8, 1, 12);
    assert!((area(&b) - expected).abs() < 1e-12, "{} vs {expected}", area(&b));
}

/// Points repeated at the same coordinates are one node for matching faces: two cubes side by
/// side, each with its own copy of the four shared points (as block meshes and closed O-grids
/// write them), have the 10 outer faces, not 12.
#[test]
fn repeated_points_are_one_node() {
    let cube = unit_cube();
    let mut points = cube.clone();
    points.extend(cube.iter().map(|p| [p[0] + 1.0, p[1], p[2]]));
    let cells = vec![(12u8, (0..8).collect::<Vec<i64>>()), (12u8, (8..16).collect::<Vec<i64>>())];
    let n = points.len();
    let m = OwnedMesh::from_cells(points, cells, vec![0.0; n]);
    assert_eq!(external_faces(&m.view()).len(), 10);
    let b = boundary(&m.view(), Some(1), false).unwrap().mesh;
    assert!((area(&b) - 10.0).abs() < 1e-12);
}

/// Corner keys match a face across meshes that repeat its points: the two cubes above as two
/// separate meshes have one key in common (the shared face), and a face's key does not depend
/// on the cell's node order.
#[test]
fn corner_keys_match_shared_faces_across_meshes() {
    use pbvr_core::surface::face_corner_keys;
    let a = single(12, unit_cube());
    let b = single(12, unit_cube().iter().map(|p| [p[0] + 1.0, p[1], p[2]]).collect());
    let keys = |m: &OwnedMesh| {
        let faces = external_faces(&m.view());
        face_corner_keys(&m.view(), &faces).into_iter().map(|k| k.map(f64::to_bits)).collect::<Vec<_>>()
    };
    let (ka, kb) = (keys(&a), keys(&b));
    let shared = ka.iter().filter(|k| kb.contains(k)).count();
    assert_eq!(shared, 1);
    // Quadrilaterals have four corners; a tetrahedron's triangles are padded with +inf.
    assert!(ka.iter().all(|k| k.iter().all(|&v| f64::from_bits(v).is_finite())));
    let tet = single(10, vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
    let kt = keys(&tet);
    assert_eq!(kt.len(), 4);
    assert!(kt.iter().all(|k| k[9..].iter().all(|&v| v == f64::INFINITY.to_bits()) && k[..9].iter().all(|&v| f64::from_bits(v).is_finite())));
}
