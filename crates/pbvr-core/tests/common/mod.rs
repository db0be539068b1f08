//! Mesh builders and statistics shared by the integration tests.
#![allow(dead_code)]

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
