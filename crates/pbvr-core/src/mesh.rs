//! A read-only view of an unstructured mesh in VTK's flat layout (as OpenVKL takes it).
//!
//! `points[p]` world coordinates; cell `c` has type `cell_types[c]` (VTK code) and nodes
//! `connectivity[offsets[c]..offsets[c + 1]]` in VTK order; `cell_ids[c]` is its global id, which
//! keys its random streams. The scalar field lives on points or on cells.

use crate::cell::CellType;
use crate::error::{Error, Result};
use crate::geometry::Vec3;

#[derive(Clone, Copy, Debug)]
pub enum Field<'a> {
    /// One value per point, interpolated with the cell's shape functions.
    Point(&'a [f64]),
    /// One value per cell, constant over the cell (its gradient, hence its normal, is zero).
    Cell(&'a [f64]),
}

#[derive(Clone, Copy, Debug)]
pub struct Mesh<'a> {
    pub points: &'a [Vec3],
    pub cell_types: &'a [u8],
    pub offsets: &'a [i64],
    pub connectivity: &'a [i64],
    pub cell_ids: &'a [u64],
    pub field: Field<'a>,
    /// A second field that colours the particles (`--color-field`) while `field` sets their
    /// density; `None`: `field` does both.
    pub colour: Option<Field<'a>>,
}

impl<'a> Mesh<'a> {
    /// Check every length and index once, so the samplers can index without checks failing.
    pub fn new(
        points: &'a [Vec3],
        cell_types: &'a [u8],
        offsets: &'a [i64],
        connectivity: &'a [i64],
        cell_ids: &'a [u64],
        field: Field<'a>,
    ) -> Result<Self> {
        Self::check_geometry(points, cell_types, offsets, connectivity, cell_ids)?;
        Self::with_checked_geometry(points, cell_types, offsets, connectivity, cell_ids, field)
    }

    /// The checks of [`Mesh::new`] on the geometry alone: cell types, node counts, offsets,
    /// connectivity indices, finite points. A caller that keeps the arrays unchanged (a mesh
    /// handle) checks them once and then builds views with [`Mesh::with_checked_geometry`].
    pub fn check_geometry(points: &[Vec3], cell_types: &[u8], offsets: &[i64], connectivity: &[i64], cell_ids: &[u64]) -> Result<()> {
        let n_cells = cell_types.len();
        if n_cells == 0 {
            return Err(Error::Mesh("the mesh has no cells".into()));
        }
        if offsets.len() != n_cells + 1 || cell_ids.len() != n_cells {
            return Err(Error::Mesh(format!(
                "{n_cells} cells need {} offsets and {n_cells} cell ids, got {} and {}",
                n_cells + 1,
                offsets.len(),
                cell_ids.len()
            )));
        }
        if offsets[0] != 0 || offsets[n_cells] as usize != connectivity.len() {
            return Err(Error::Mesh("offsets must run from 0 to the connectivity length".into()));
        }
        for c in 0..n_cells {
            let ty = CellType::from_vtk(cell_types[c])
                .ok_or_else(|| Error::Mesh(format!("cell {c} has unknown VTK type {}", cell_types[c])))?;
            if offsets[c + 1] - offsets[c] != ty.n_nodes() as i64 {
                return Err(Error::Mesh(format!(
                    "cell {c} ({}) has {} nodes, expected {}",
                    ty.name(),
                    offsets[c + 1] - offsets[c],
                    ty.n_nodes()
                )));
            }
        }
        let n_points = points.len() as i64;
        if let Some(bad) = connectivity.iter().find(|&&i| i < 0 || i >= n_points) {
            return Err(Error::Mesh(format!("connectivity index {bad} is out of range for {n_points} points")));
        }
        if points.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(Error::Mesh("points hold NaN or Inf coordinates".into()));
        }
        Ok(())
    }

    /// A view of arrays that passed [`Mesh::check_geometry`]; only the field is checked. Every
    /// access stays bounds-checked, so arrays changed since their check give a panic, never
    /// undefined behaviour.
    pub fn with_checked_geometry(
        points: &'a [Vec3],
        cell_types: &'a [u8],
        offsets: &'a [i64],
        connectivity: &'a [i64],
        cell_ids: &'a [u64],
        field: Field<'a>,
    ) -> Result<Self> {
        let n_cells = cell_types.len();
        let (values, rows, kind) = match field {
            Field::Point(v) => (v, points.len(), "point"),
            Field::Cell(v) => (v, n_cells, "cell"),
        };
        if values.len() != rows {
            return Err(Error::Field(format!("{kind} field has {} values for {rows} {kind}s", values.len())));
        }
        let bad = values.iter().filter(|v| !v.is_finite()).count();
        if bad > 0 {
            return Err(Error::Field(format!("the scalar field has {bad} NaN/Inf values")));
        }
        Ok(Mesh { points, cell_types, offsets, connectivity, cell_ids, field, colour: None })
    }

    pub fn n_cells(&self) -> usize {
        self.cell_types.len()
    }

    pub fn cell_type(&self, c: usize) -> CellType {
        CellType::from_vtk(self.cell_types[c]).expect("checked in Mesh::new")
    }

    /// Gather the node positions and scalars of cell `c` into `x` and `s`; returns the node count.
    /// For a cell field every node gets the cell's value.
    #[inline]
    pub fn gather(&self, c: usize, x: &mut [Vec3], s: &mut [f64]) -> usize {
        let (a, b) = (self.offsets[c] as usize, self.offsets[c + 1] as usize);
        for (k, &p) in self.connectivity[a..b].iter().enumerate() {
            x[k] = self.points[p as usize];
            s[k] = match self.field {
                Field::Point(v) => v[p as usize],
                Field::Cell(v) => v[c],
            };
        }
        b - a
    }

    /// This view with `colour` as its colour field (checked as the field is).
    pub fn with_colour(self, colour: Field<'a>) -> Result<Self> {
        let m = Self::with_checked_geometry(self.points, self.cell_types, self.offsets, self.connectivity, self.cell_ids, colour)
            .map_err(|e| Error::Field(format!("colour field: {e}")))?;
        Ok(Mesh { colour: Some(m.field), ..self })
    }

    /// The colour field's values at the nodes of cell `c` (as [`Mesh::gather`] gives the
    /// field's), or the field's own when there is no colour field.
    #[inline]
    pub fn gather_colour(&self, c: usize, s: &mut [f64]) -> usize {
        let field = self.colour.unwrap_or(self.field);
        let (a, b) = (self.offsets[c] as usize, self.offsets[c + 1] as usize);
        for (k, &p) in self.connectivity[a..b].iter().enumerate() {
            s[k] = match field {
                Field::Point(v) => v[p as usize],
                Field::Cell(v) => v[c],
            };
        }
        b - a
    }

    pub fn is_cell_field(&self) -> bool {
        matches!(self.field, Field::Cell(_))
    }
}
