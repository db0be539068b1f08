//! Surfaces from the mesh: its boundary (or chosen faces), isosurfaces and plane sections, as
//! dicts of numpy arrays (`positions` (n, 3) float64, `triangles` (m, 3) uint32, `normals`
//! (n, 3) float32, `scalars` (n,) float32 or None).

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use pbvr_core::surface::{self, FaceTriangles};
use pbvr_core::SurfaceMesh;

use crate::errors::{core_error, option_error};
use crate::{slice, Borrowed, MeshHandle};

fn surface_dict(py: Python<'_>, m: SurfaceMesh) -> PyResult<Bound<'_, PyDict>> {
    let (n, t) = (m.positions.len(), m.triangles.len());
    let out = PyDict::new(py);
    out.set_item("positions", PyArray1::from_vec(py, m.positions.into_flattened()).reshape([n, 3])?)?;
    out.set_item("triangles", PyArray1::from_vec(py, m.triangles.into_flattened()).reshape([t, 3])?)?;
    match m.normals {
        Some(v) => out.set_item("normals", PyArray1::from_vec(py, v.into_flattened()).reshape([n, 3])?)?,
        None => out.set_item("normals", py.None())?,
    }
    match m.scalars {
        Some(v) => out.set_item("scalars", PyArray1::from_vec(py, v))?,
        None => out.set_item("scalars", py.None())?,
    }
    Ok(out)
}

fn faces_dict(py: Python<'_>, f: FaceTriangles) -> PyResult<Bound<'_, PyDict>> {
    let out = surface_dict(py, f.mesh)?;
    let cells: Vec<i64> = f.triangle_cells.iter().map(|&c| c as i64).collect();
    out.set_item("triangle_cells", PyArray1::from_vec(py, cells))?;
    out.set_item("triangle_faces", PyArray1::from_vec(py, f.triangle_faces))?;
    Ok(out)
}

/// The arrays with the field `field` (added to the handle before), or the geometry alone.
fn arrays<'py>(py: Python<'py>, mesh: &MeshHandle, field: Option<&str>) -> PyResult<Borrowed<'py>> {
    match field {
        Some(name) => mesh.borrow(py, name),
        None => mesh.borrow_geometry(py),
    }
}

/// The boundary faces' cells and their local face numbers.
type FaceArrays<'py> = (Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<u8>>);

/// The mesh's external faces `(cells int64, local faces uint8)` in cell order (local face `k`
/// is Exodus side `k + 1`).
#[pyfunction]
#[pyo3(signature = (mesh, *, threads=0))]
pub fn external_faces<'py>(
    py: Python<'py>,
    mesh: PyRef<'py, MeshHandle>,
    threads: usize,
) -> PyResult<FaceArrays<'py>> {
    let arrays = mesh.borrow_geometry(py)?;
    let view = arrays.mesh()?;
    let faces = py.detach(|| pbvr_core::with_threads(threads, || surface::external_faces(&view))).map_err(core_error)?;
    let cells: Vec<i64> = faces.iter().map(|f| f.0 as i64).collect();
    let local: Vec<u8> = faces.iter().map(|f| f.1).collect();
    Ok((PyArray1::from_vec(py, cells), PyArray1::from_vec(py, local)))
}

/// The external faces `(cells, local faces)` and their corner keys ((n, 12) float64: the
/// sorted distinct corner coordinates, padded with +inf), for matching faces across pieces.
#[pyfunction]
#[pyo3(signature = (mesh, *, threads=0))]
#[allow(clippy::type_complexity)]
pub fn external_face_keys<'py>(
    py: Python<'py>,
    mesh: PyRef<'py, MeshHandle>,
    threads: usize,
) -> PyResult<(Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<u8>>, Bound<'py, numpy::PyArray2<f64>>)> {
    let arrays = mesh.borrow_geometry(py)?;
    let view = arrays.mesh()?;
    let (faces, keys) = py
        .detach(|| {
            pbvr_core::with_threads(threads, || {
                let faces = surface::external_faces(&view);
                let keys = surface::face_corner_keys(&view, &faces);
                (faces, keys)
            })
        })
        .map_err(core_error)?;
    let n = keys.len();
    let cells: Vec<i64> = faces.iter().map(|f| f.0 as i64).collect();
    let local: Vec<u8> = faces.iter().map(|f| f.1).collect();
    let flat: Vec<f64> = keys.into_iter().flatten().collect();
    Ok((PyArray1::from_vec(py, cells), PyArray1::from_vec(py, local), PyArray1::from_vec(py, flat).reshape([n, 12])?))
}

/// The boundary of the mesh (its external faces on the cells' maps, `subdivisions` per face
/// edge, default the largest the faces need: 1 linear triangles, 2 bilinear quadrilaterals,
/// 4 quadratic faces), with the field `field`'s values as scalars when given. Also
/// `triangle_cells` and `triangle_faces`.
#[pyfunction]
#[pyo3(signature = (mesh, *, field=None, subdivisions=None, threads=0))]
pub fn boundary_surface<'py>(
    py: Python<'py>,
    mesh: PyRef<'py, MeshHandle>,
    field: Option<&str>,
    subdivisions: Option<usize>,
    threads: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let arrays = arrays(py, &mesh, field)?;
    let view = arrays.mesh()?;
    let scalars = field.is_some();
    let faces = py
        .detach(|| pbvr_core::with_threads(threads, || surface::boundary(&view, subdivisions, scalars)))
        .map_err(core_error)?
        .map_err(core_error)?;
    faces_dict(py, faces)
}

/// The faces `(cells[i], faces[i])` (local face numbers, Exodus side - 1) tessellated as
/// `boundary_surface` tessellates external faces.
#[pyfunction]
#[pyo3(signature = (mesh, *, cells, faces, field=None, subdivisions=None, threads=0))]
#[allow(clippy::too_many_arguments)]
pub fn face_surface<'py>(
    py: Python<'py>,
    mesh: PyRef<'py, MeshHandle>,
    cells: PyReadonlyArray1<'py, i64>,
    faces: PyReadonlyArray1<'py, i64>,
    field: Option<&str>,
    subdivisions: Option<usize>,
    threads: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let (cells, faces) = (slice(&cells, "cells")?, slice(&faces, "faces")?);
    if cells.len() != faces.len() {
        return Err(option_error(format!("{} cells but {} faces", cells.len(), faces.len())));
    }
    let mut pairs = Vec::with_capacity(cells.len());
    for (&c, &f) in cells.iter().zip(faces) {
        if c < 0 || !(0..8).contains(&f) {
            return Err(option_error(format!("face ({c}, {f}) is not a cell index and a local face number 0..7")));
        }
        pairs.push((c as usize, f as u8));
    }
    let arrays = arrays(py, &mesh, field)?;
    let view = arrays.mesh()?;
    let scalars = field.is_some();
    let out = py
        .detach(|| pbvr_core::with_threads(threads, || surface::tessellate_faces(&view, &pairs, subdivisions, scalars)))
        .map_err(core_error)?
        .map_err(core_error)?;
    faces_dict(py, out)
}

/// The isosurface `S = value` of the (point) field `field`: vertices on the surface, normals
/// `grad S / |grad S|`, scalars `value`, or the values of the field `colour_field` there.
#[pyfunction]
#[pyo3(signature = (mesh, *, field, value, threads=0, colour_field=None))]
pub fn isosurface<'py>(py: Python<'py>, mesh: PyRef<'py, MeshHandle>, field: &str, value: f64, threads: usize, colour_field: Option<&str>) -> PyResult<Bound<'py, PyDict>> {
    let arrays = mesh.borrow(py, field)?;
    let colour = crate::colour_values(py, &mesh, colour_field)?;
    let view = crate::with_colour(arrays.mesh()?, &colour)?;
    let m = py
        .detach(|| pbvr_core::with_threads(threads, || surface::isosurface(&view, value)))
        .map_err(core_error)?
        .map_err(core_error)?;
    surface_dict(py, m)
}

/// The cut face of the plane through `point` with normal `normal`, coloured by the field
/// `field` when given.
#[pyfunction]
#[pyo3(signature = (mesh, *, point, normal, field=None, threads=0))]
pub fn plane_section<'py>(
    py: Python<'py>,
    mesh: PyRef<'py, MeshHandle>,
    point: [f64; 3],
    normal: [f64; 3],
    field: Option<&str>,
    threads: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let arrays = arrays(py, &mesh, field)?;
    let view = arrays.mesh()?;
    let scalars = field.is_some();
    let m = py
        .detach(|| pbvr_core::with_threads(threads, || surface::plane_section(&view, point, normal, scalars)))
        .map_err(core_error)?
        .map_err(core_error)?;
    surface_dict(py, m)
}
