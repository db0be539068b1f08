//! Mesh builders and statistics shared by the integration tests.
#![allow(dead_code)]

use std::collections::HashMap;

use pbvr_core::cell::{quadratic_hexahedron, quadratic_tetra};
use pbvr_core::{Field, Mesh};
use statrs::distribution::{ChiSquared, ContinuousCDF};

/// A mesh that owns its arrays; `view` borrows it as the core's `Mesh`.
#[derive(Clone)]
pub struct OwnedMesh {
    pub points: Vec<[f64; 3]>,
    pub cell_types: Vec<u8>,
    pub offsets: Vec<i64>,
    pub connectivity: Vec<i64>,
    pub cell_ids: Vec<u64>,
    pub scalars: Vec<f64>,
    pub cell_field: bool,
}

impl OwnedMesh {
    pub fn view(&self) -> Mesh<'_> {
        let field = if self.cell_field { Field::Cell(&self.scalars) } else { Field::Point(&self.scalars) };
        Mesh::new(&self.points, &self.cell_types, &self.offsets, &self.connectivity, &self.cell_ids, field).unwrap()
    }

    pub fn from_cells(points: Vec<[f64; 3]>, cells: Vec<(u8, Vec<i64>)>, scalars: Vec<f64>) -> Self {
        let mut offsets = vec![0i64];
        let mut connectivity = vec![];
        let mut cell_types = vec![];
        for (t, c) in cells {
            cell_types.push(t);
            connectivity.extend(c);
            offsets.push(connectivity.len() as i64);
        }
        let n = cell_types.len() as u64;
        OwnedMesh { points, cell_types, offsets, connectivity, cell_ids: (0..n).collect(), scalars, cell_field: false }
    }

    /// The same cells in another order, keeping their global ids.
    pub fn permuted(&self, perm: &[usize]) -> Self {
        let mut out = self.clone();
        out.cell_types.clear();
        out.connectivity.clear();
        out.cell_ids.clear();
        out.offsets = vec![0];
        let cell_scalars = self.cell_field;
        let mut scalars = vec![];
        for &c in perm {
            out.cell_types.push(self.cell_types[c]);
            let (a, b) = (self.offsets[c] as usize, self.offsets[c + 1] as usize);
            out.connectivity.extend_from_slice(&self.connectivity[a..b]);
            out.offsets.push(out.connectivity.len() as i64);
            out.cell_ids.push(self.cell_ids[c]);
            if cell_scalars {
                scalars.push(self.scalars[c]);
            }
        }
        if cell_scalars {
            out.scalars = scalars;
        }
        out
    }
}

/// An axis-aligned box `[0, size]` of `n[0] x n[1] x n[2]` hexahedra, scalar `f(point)`.
pub fn box_hexahedra(n: [usize; 3], size: [f64; 3], f: impl Fn([f64; 3]) -> f64) -> OwnedMesh {
    let (nx, ny, nz) = (n[0] + 1, n[1] + 1, n[2] + 1);
    let id = |i: usize, j: usize, k: usize| (i + nx * (j + ny * k)) as i64;
    let mut points = vec![];
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                points.push([
                    size[0] * i as f64 / n[0] as f64,
                    size[1] * j as f64 / n[1] as f64,
                    size[2] * k as f64 / n[2] as f64,
                ]);
            }
        }
    }
    let mut cells = vec![];
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                cells.push((
                    12u8,
                    vec![
                        id(i, j, k),
                        id(i + 1, j, k),
                        id(i + 1, j + 1, k),
                        id(i, j + 1, k),
                        id(i, j, k + 1),
                        id(i + 1, j, k + 1),
                        id(i + 1, j + 1, k + 1),
                        id(i, j + 1, k + 1),
                    ],
                ));
            }
        }
    }
    let scalars = points.iter().map(|&p| f(p)).collect();
    OwnedMesh::from_cells(points, cells, scalars)
}

/// The 6-tetrahedron split of each hexahedron along its 0-6 diagonal (conforming on grids).
pub const HEX_TO_TETS: [[usize; 4]; 6] = [[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]];

pub fn split_to_tetrahedra(m: &OwnedMesh) -> OwnedMesh {
    let mut cells = vec![];
    for c in 0..m.cell_types.len() {
        let a = m.offsets[c] as usize;
        let hex = &m.connectivity[a..a + 8];
        for t in HEX_TO_TETS {
            cells.push((10u8, t.iter().map(|&k| hex[k]).collect()));
        }
    }
    OwnedMesh::from_cells(m.points.clone(), cells, m.scalars.clone())
}

/// The hexahedron's split into 2 wedges along the diagonal (0, 7) of its face `r = 0` and (1, 6)
/// of `r = 1`: triangles in the faces `r = 0, 1`, extruded along `r`. Each wedge lists its
/// `r = 0` triangle first, wound so that its normal points away from the `r = 1` triangle (VTK
/// files' orientation, `det J > 0`). Every hexahedron of a grid is split the same way, so the
/// triangles of neighbours along `r` match (conforming).
pub const HEX_TO_WEDGES: [[usize; 6]; 2] = [[0, 7, 3, 1, 6, 2], [0, 4, 7, 1, 5, 6]];

/// The hexahedron's faces as pyramid bases, wound so that their normal points into the
/// hexahedron (to the apex at its centre).
pub const HEX_TO_PYRAMIDS: [[usize; 4]; 6] =
    [[0, 1, 2, 3], [4, 7, 6, 5], [0, 4, 5, 1], [3, 2, 6, 7], [0, 3, 7, 4], [1, 5, 6, 2]];

/// How [`split_hexahedra`] rebuilds one hexahedron.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HexSplit {
    /// Kept as it is.
    Hexahedron,
    /// [`HEX_TO_TETS`].
    Tetrahedra,
    /// [`HEX_TO_WEDGES`].
    Wedges,
    /// [`HEX_TO_PYRAMIDS`], apex at a new node at the centre.
    Pyramids,
    /// [`HEX_TO_TETS`] with a node on each edge.
    QuadraticTetrahedra,
    /// The 20-node hexahedron, a node on each edge.
    QuadraticHexahedron,
}

/// A node on each edge of the mesh, shared by the cells through a map of edges.
///
/// With `slide = 0` the node is the edge's midpoint. Otherwise it sits at `1/2 + slide` or
/// `1/2 - slide` of the way from the edge's lower-numbered node to the other (the sign a hash
/// of the edge): still on the straight edge, so a cell keeps the shape of its corners, but its
/// parametrisation is no longer affine (det J varies inside it). `slide` below 1/4 keeps each
/// edge's map monotone. Scalars are interpolated linearly along the edge.
struct EdgeNodes {
    map: HashMap<(i64, i64), i64>,
    slide: f64,
}

impl EdgeNodes {
    fn node(&mut self, points: &mut Vec<[f64; 3]>, scalars: &mut Vec<f64>, a: i64, b: i64) -> i64 {
        let (lo, hi) = (a.min(b), a.max(b));
        if let Some(&k) = self.map.get(&(lo, hi)) {
            return k;
        }
        let h = (lo as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ (hi as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f);
        let sign = if (h >> 40) & 1 == 0 { 1.0 } else { -1.0 };
        let f = 0.5 + sign * self.slide;
        let (p, q) = (points[lo as usize], points[hi as usize]);
        points.push([p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1]), p[2] + f * (q[2] - p[2])]);
        scalars.push(scalars[lo as usize] + f * (scalars[hi as usize] - scalars[lo as usize]));
        let k = points.len() as i64 - 1;
        self.map.insert((lo, hi), k);
        k
    }
}

/// Rebuild a mesh of hexahedra (point scalars) cell by cell, hexahedron `c` as `kind(c)`, with
/// edge nodes slid by `slide` (see [`EdgeNodes`]). The pieces of each hexahedron fill it exactly
/// and are positively oriented. Quadratic and linear cells side by side do not share their edge
/// nodes (not conforming), but with straight edges their faces coincide: no gaps, no overlaps.
pub fn split_hexahedra(m: &OwnedMesh, slide: f64, kind: impl Fn(usize) -> HexSplit) -> OwnedMesh {
    assert!(!m.cell_field);
    let mut points = m.points.clone();
    let mut scalars = m.scalars.clone();
    let mut edges = EdgeNodes { map: HashMap::new(), slide };
    let mut cells = vec![];
    for c in 0..m.cell_types.len() {
        assert_eq!(m.cell_types[c], 12);
        let a = m.offsets[c] as usize;
        let hex = &m.connectivity[a..a + 8];
        match kind(c) {
            HexSplit::Hexahedron => cells.push((12u8, hex.to_vec())),
            HexSplit::Tetrahedra => {
                for t in HEX_TO_TETS {
                    cells.push((10u8, t.iter().map(|&k| hex[k]).collect()));
                }
            }
            HexSplit::Wedges => {
                for w in HEX_TO_WEDGES {
                    cells.push((13u8, w.iter().map(|&k| hex[k]).collect()));
                }
            }
            HexSplit::Pyramids => {
                let mut centre = [0.0; 3];
                let mut s = 0.0;
                for &k in hex {
                    for d in 0..3 {
                        centre[d] += points[k as usize][d] / 8.0;
                    }
                    s += scalars[k as usize] / 8.0;
                }
                points.push(centre);
                scalars.push(s);
                let apex = points.len() as i64 - 1;
                for base in HEX_TO_PYRAMIDS {
                    let mut p: Vec<i64> = base.iter().map(|&k| hex[k]).collect();
                    p.push(apex);
                    cells.push((14u8, p));
                }
            }
            HexSplit::QuadraticTetrahedra => {
                for t in HEX_TO_TETS {
                    let mut q: Vec<i64> = t.iter().map(|&k| hex[k]).collect();
                    for (u, v) in quadratic_tetra::EDGES {
                        let node = edges.node(&mut points, &mut scalars, q[u], q[v]);
                        q.push(node);
                    }
                    cells.push((24u8, q));
                }
            }
            HexSplit::QuadraticHexahedron => {
                let mut q = hex.to_vec();
                for (u, v) in quadratic_hexahedron::EDGES {
                    q.push(edges.node(&mut points, &mut scalars, hex[u], hex[v]));
                }
                cells.push((25u8, q));
            }
        }
    }
    OwnedMesh::from_cells(points, cells, scalars)
}

/// Each hexahedron as 2 wedges ([`HEX_TO_WEDGES`]).
pub fn split_to_wedges(m: &OwnedMesh) -> OwnedMesh {
    split_hexahedra(m, 0.0, |_| HexSplit::Wedges)
}

/// Each hexahedron as 6 pyramids over its faces, apex at its centre ([`HEX_TO_PYRAMIDS`]).
pub fn split_to_pyramids(m: &OwnedMesh) -> OwnedMesh {
    split_hexahedra(m, 0.0, |_| HexSplit::Pyramids)
}

/// The 6-tetrahedron split as 10-node tetrahedra, edge nodes shared and slid by `slide`.
pub fn to_quadratic_tetrahedra(m: &OwnedMesh, slide: f64) -> OwnedMesh {
    split_hexahedra(m, slide, |_| HexSplit::QuadraticTetrahedra)
}

/// Each hexahedron as a 20-node hexahedron, edge nodes shared and slid by `slide`.
pub fn to_quadratic_hexahedra(m: &OwnedMesh, slide: f64) -> OwnedMesh {
    split_hexahedra(m, slide, |_| HexSplit::QuadraticHexahedron)
}

/// The box of [`box_hexahedra`] with every cell type: hexahedron `(i, j, k)` is split as the
/// `(i + k) mod 6`-th of hexahedra, tetrahedra, wedges, pyramids, quadratic tetrahedra and
/// quadratic hexahedra (diagonal slabs, so a ray along any axis meets several types), edge
/// nodes slid by `slide`.
pub fn mixed_box(n: [usize; 3], size: [f64; 3], slide: f64, f: impl Fn([f64; 3]) -> f64) -> OwnedMesh {
    const KINDS: [HexSplit; 6] = [
        HexSplit::Hexahedron,
        HexSplit::Tetrahedra,
        HexSplit::Wedges,
        HexSplit::Pyramids,
        HexSplit::QuadraticTetrahedra,
        HexSplit::QuadraticHexahedron,
    ];
    let hexes = box_hexahedra(n, size, f);
    split_hexahedra(&hexes, slide, |c| {
        let (i, k) = (c % n[0], c / (n[0] * n[1]));
        KINDS[(i + k) % 6]
    })
}

/// p-value of Pearson's chi-square statistic of `observed` counts against `expected` counts
/// (bins with small expectations should be pooled by the caller).
pub fn chi_square_p(observed: &[f64], expected: &[f64]) -> (f64, f64) {
    let chi2: f64 = observed.iter().zip(expected).map(|(o, e)| (o - e) * (o - e) / e).sum();
    let dof = (observed.len() - 1) as f64;
    (chi2, 1.0 - ChiSquared::new(dof).unwrap().cdf(chi2))
}

pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}
