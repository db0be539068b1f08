//! The cell table: what sampling needs of every cell that depends only on the mesh (and, for
//! the scalar bounds, its field), computed once and reused by every sampling of that mesh:
//! another transfer function, another seed, another range of members.
//!
//! - [`CellTable`] (geometry): the cells in spatial order (see [`spatial_order`]) and, per
//!   position in that order, the cell's validity and its bound `J_max >= |det J|`
//!   ([`crate::cell::validity_and_det_j_bound`]), its global id and its type, so that a pass
//!   reads them in sequence (the order jumps about the mesh's own arrays): 21 bytes per cell.
//! - [`ScalarBounds`] (field): per position, the bounds `[lo, hi]` of the interpolated scalar
//!   over the cell (`Shape::scalar_bounds`; the value itself for a cell field): 16 bytes per
//!   cell; and their [`IntervalIndex`] (4 bytes per cell), which gives for a density the
//!   positions of the cells that can hold a particle, so that a pass visits only those.
//!
//! With them a sampling pass reads a cell's density bound `rho_hat = max rho over [lo, hi]`
//! and its candidate rate `rho_hat J_max |D|` without touching its nodes; the nodes are
//! gathered only for a cell that has a candidate of a member being sampled. The numbers are
//! those the samplers computed per cell before (the same functions), so the particles are the
//! same bits.

use rayon::prelude::*;

use super::index::IntervalIndex;
use super::spatial_order;
use crate::cell::{self, Shape, Validity, MAX_NODES};
use crate::error::{Error, Result};
use crate::mesh::Mesh;

/// `j_max` entries of invalid cells (valid cells have `J_max > 0`).
pub(crate) const DEGENERATE: f64 = 0.0;
pub(crate) const INVERTED: f64 = -1.0;

/// Whether a cell of table entry `j_max` is valid; an invalid one is counted in `stats` (as
/// every sampler skips it).
#[inline]
pub(crate) fn valid(j_max: f64, stats: &mut super::SamplingStats) -> bool {
    if j_max == DEGENERATE {
        stats.degenerate += 1;
        false
    } else if j_max == INVERTED {
        stats.inverted += 1;
        false
    } else {
        true
    }
}

/// Cells per work item of the table passes.
const CHUNK: usize = 4096;

/// The geometry part: spatial order, validity and |det J| bound of every cell.
pub struct CellTable {
    pub(crate) order: Vec<u32>,
    pub(crate) j_max: Vec<f64>,
    pub(crate) ids: Vec<u64>,
    pub(crate) types: Vec<crate::cell::CellType>,
}

/// The field part: scalar bounds of every cell, in the order of a [`CellTable`], and their
/// interval index.
pub struct ScalarBounds {
    pub(crate) bounds: Vec<[f64; 2]>,
    pub index: IntervalIndex,
}

impl CellTable {
    /// The table of `mesh` (its field is not read).
    pub fn new(mesh: &Mesh) -> Self {
        let order = spatial_order(mesh);
        let j_max = map_gathered(mesh, &order, |c, x, _| {
            let (validity, j) = crate::with_shape!(mesh.cell_type(c), S => cell::validity_and_det_j_bound::<S>(x));
            match validity {
                Validity::Valid => j,
                Validity::Degenerate => DEGENERATE,
                Validity::Inverted => INVERTED,
            }
        });
        let ids = order.par_iter().map(|&c| mesh.cell_ids[c as usize]).collect();
        let types = order.par_iter().map(|&c| mesh.cell_type(c as usize)).collect();
        CellTable { order, j_max, ids, types }
    }

    pub fn n_cells(&self) -> usize {
        self.order.len()
    }

    /// Whether the cell at each position is valid (sampled; the others are degenerate or
    /// inverted).
    pub fn valid_cells(&self) -> Vec<bool> {
        self.j_max.iter().map(|&j| j != DEGENERATE && j != INVERTED).collect()
    }

    /// Bytes held (21 per cell).
    pub fn nbytes(&self) -> usize {
        self.order.len() * 4 + self.j_max.len() * 8 + self.ids.len() * 8 + self.types.len() * std::mem::size_of::<crate::cell::CellType>()
    }

    /// The scalar bounds of `mesh`'s field over each cell, in this table's order, with their
    /// interval index.
    pub fn scalar_bounds(&self, mesh: &Mesh) -> Result<ScalarBounds> {
        self.check(mesh)?;
        let bounds = map_gathered(mesh, &self.order, |c, _, s| {
            if mesh.is_cell_field() || s.iter().all(|&v| v == s[0]) {
                // A cell field, or nodes of one value: the field is that value over the cell
                // (exactly: a quadratic cell's Bernstein bounds would round it into an
                // interval, and the cell would then pass for one with a gradient:
                // sampling::no_gradient).
                [s[0], s[0]]
            } else {
                let (lo, hi) = crate::with_shape!(mesh.cell_type(c), S => S::scalar_bounds(s));
                [lo, hi]
            }
        });
        let index = IntervalIndex::new(self, &bounds);
        Ok(ScalarBounds { bounds, index })
    }

    /// The table is `mesh`'s: as many cells, every position naming one of them.
    pub(crate) fn check(&self, mesh: &Mesh) -> Result<()> {
        if self.order.len() != mesh.n_cells() {
            return Err(Error::Invalid(format!("the cell table has {} cells, the mesh {}", self.order.len(), mesh.n_cells())));
        }
        Ok(())
    }
}

/// `f(cell, nodes, scalars)` of every cell of `order`, in that order, in parallel.
fn map_gathered<T: Send>(mesh: &Mesh, order: &[u32], f: impl Fn(usize, &[crate::geometry::Vec3], &[f64]) -> T + Sync) -> Vec<T> {
    order
        .par_chunks(CHUNK)
        .flat_map_iter(|cells| {
            let mut x = [[0.0; 3]; MAX_NODES];
            let mut s = [0.0; MAX_NODES];
            let f = &f;
            cells.iter().map(move |&c| {
                let c = c as usize;
                let n = mesh.gather(c, &mut x, &mut s);
                f(c, &x[..n], &s[..n])
            })
        })
        .collect()
}

impl ScalarBounds {
    /// The bounds `[lo, hi]` per position of the table.
    pub fn intervals(&self) -> &[[f64; 2]] {
        &self.bounds
    }

    /// Bytes of the bounds (16 per cell; the index's are [`IntervalIndex::nbytes`]).
    pub fn nbytes(&self) -> usize {
        self.bounds.len() * 16
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Field;

    /// The table holds what the per-cell functions give, at each cell's position in the
    /// spatial order, invalid cells marked.
    #[test]
    fn table_entries_are_the_cells_values() {
        // Two tetrahedra (one inverted) and a degenerate one, and a hexahedron.
        let points = [
            [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0],
            [2.0, 0.0, 0.0], [3.0, 0.0, 0.0], [2.0, 1.0, 0.0], [3.0, 1.0, 0.0],
            [2.0, 0.0, 1.0], [3.0, 0.0, 1.0], [2.0, 1.0, 1.0], [3.0, 1.0, 1.0],
        ];
        let types = [10u8, 10, 10, 12];
        let conn: Vec<i64> = vec![0, 1, 2, 3, 0, 2, 1, 3, 0, 1, 1, 3, 4, 5, 7, 6, 8, 9, 11, 10];
        let offsets = [0i64, 4, 8, 12, 20];
        let ids = [10u64, 11, 12, 13];
        let values: Vec<f64> = (0..points.len()).map(|i| (i as f64 * 0.7).sin()).collect();
        let mesh = Mesh::new(&points, &types, &offsets, &conn, &ids, Field::Point(&values)).unwrap();
        let table = CellTable::new(&mesh);
        let bounds = table.scalar_bounds(&mesh).unwrap();
        let mut seen = vec![false; 4];
        for (k, &c) in table.order.iter().enumerate() {
            let c = c as usize;
            seen[c] = true;
            let mut x = [[0.0; 3]; MAX_NODES];
            let mut s = [0.0; MAX_NODES];
            let n = mesh.gather(c, &mut x, &mut s);
            let (v, j) = crate::with_shape!(mesh.cell_type(c), S => cell::validity_and_det_j_bound::<S>(&x[..n]));
            let expected = match v {
                Validity::Valid => j,
                Validity::Degenerate => DEGENERATE,
                Validity::Inverted => INVERTED,
            };
            assert_eq!(table.j_max[k].to_bits(), expected.to_bits(), "cell {c}");
            let (lo, hi) = crate::with_shape!(mesh.cell_type(c), S => S::scalar_bounds(&s[..n]));
            assert_eq!(bounds.bounds[k], [lo, hi], "cell {c}");
        }
        assert!(seen.iter().all(|&s| s));
        let marks: Vec<f64> = table.order.iter().map(|&c| table.j_max[table.order.iter().position(|&d| d == c).unwrap()]).collect();
        assert!(marks.contains(&DEGENERATE) && marks.contains(&INVERTED) && marks.iter().filter(|&&j| j > 0.0).count() == 2);
        assert_eq!(table.nbytes(), 4 * 21);
        for (k, &c) in table.order.iter().enumerate() {
            assert_eq!((table.ids[k], table.types[k]), (ids[c as usize], mesh.cell_type(c as usize)));
        }
    }
}
