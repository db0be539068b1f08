//! Surfaces from Python: `pbvr.surfaces.Surface` objects, read by attribute (positions,
//! triangles, normals, scalars, alpha, colour), as the core's `Surface`.

use numpy::{PyReadonlyArray1, PyReadonlyArray2};
use pbvr_core::{Surface, SurfaceColour, SurfaceMesh};
use pyo3::prelude::*;

/// One surface object as the core's surface (arrays copied: the renderer keeps them).
pub(crate) fn surface(obj: &Bound<'_, PyAny>) -> PyResult<Surface> {
    let positions: PyReadonlyArray2<'_, f64> = obj.getattr("positions")?.extract()?;
    let triangles: PyReadonlyArray2<'_, u32> = obj.getattr("triangles")?.extract()?;
    let normals: Option<PyReadonlyArray2<'_, f32>> = obj.getattr("normals")?.extract()?;
    let scalars: Option<PyReadonlyArray1<'_, f32>> = obj.getattr("scalars")?.extract()?;
    let alpha: f32 = obj.getattr("alpha")?.extract()?;
    let colour: Option<(f32, f32, f32)> = obj.getattr("colour")?.extract()?;
    let positions = crate::rows3(&positions, "surface positions")?.to_vec();
    let triangles = crate::rows3(&triangles, "surface triangles")?.to_vec();
    let normals = match &normals {
        Some(n) => Some(crate::rows3(n, "surface normals")?.to_vec()),
        None => None,
    };
    let scalars = match &scalars {
        Some(s) => Some(crate::slice(s, "surface scalars")?.to_vec()),
        None => None,
    };
    let colour = match colour {
        Some((r, g, b)) => SurfaceColour::Fixed([r, g, b]),
        None => SurfaceColour::Scalars,
    };
    Ok(Surface { mesh: SurfaceMesh { positions, triangles, normals, scalars }, alpha, colour })
}

/// A list of surface objects.
pub(crate) fn surfaces(list: &Bound<'_, PyAny>) -> PyResult<Vec<Surface>> {
    list.try_iter()?.map(|o| surface(&o?)).collect()
}
