//! `pbvr._core`: the thin binding of pbvr-core. It converts arrays (borrowing numpy buffers,
//! moving result vectors into numpy without copies), releases the GIL around core calls, and
//! maps core errors to the exceptions of `pbvr.errors` (in `errors.rs`). No rendering logic
//! lives here.

mod errors;

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use pbvr_core::particles::ParticleView;
use pbvr_core::render::ColourMap;
use pbvr_core::{Camera, DensityFunction, Field, Mesh, RenderOptions, Sampler, SamplingOptions, Shading};

use errors::{core_error, option_error};

/// Rows of an (n, 3) C-contiguous array as `[T; 3]`.
fn rows3<'a, T: numpy::Element>(a: &'a PyReadonlyArray2<'_, T>, what: &str) -> PyResult<&'a [[T; 3]]> {
    if a.shape()[1] != 3 {
        return Err(option_error(format!("{what} must have shape (n, 3)")));
    }
    let flat = a.as_slice().map_err(|_| option_error(format!("{what} must be C-contiguous")))?;
    Ok(flat.as_chunks::<3>().0)
}

fn slice<'a, T: numpy::Element>(a: &'a PyReadonlyArray1<'_, T>, what: &str) -> PyResult<&'a [T]> {
    a.as_slice().map_err(|_| option_error(format!("{what} must be a contiguous 1-D array")))
}

/// The mesh as Python passes it: `(points (n, 3) f64, cell_types u8, offsets i64,
/// connectivity i64, cell_ids u64, scalars f64, scalars_on_cells bool)`.
#[derive(FromPyObject)]
struct MeshArrays<'py>(
    PyReadonlyArray2<'py, f64>,
    PyReadonlyArray1<'py, u8>,
    PyReadonlyArray1<'py, i64>,
    PyReadonlyArray1<'py, i64>,
    PyReadonlyArray1<'py, u64>,
    PyReadonlyArray1<'py, f64>,
    bool,
);

impl MeshArrays<'_> {
    /// The core's borrowed view of the arrays (checked once, in Mesh::new).
    fn view(&self) -> PyResult<Mesh<'_>> {
        let values = slice(&self.5, "scalars")?;
        let field = if self.6 { Field::Cell(values) } else { Field::Point(values) };
        Mesh::new(
            rows3(&self.0, "points")?,
            slice(&self.1, "cell_types")?,
            slice(&self.2, "offsets")?,
            slice(&self.3, "connectivity")?,
            slice(&self.4, "cell_ids")?,
            field,
        )
        .map_err(core_error)
    }
}

/// The density as Python passes it: `(opacity table f32, smin, smax, sigma, dt)`.
#[derive(FromPyObject)]
struct DensityArgs<'py>(PyReadonlyArray1<'py, f32>, f64, f64, f64, f64);

impl DensityArgs<'_> {
    fn build(&self) -> PyResult<DensityFunction> {
        DensityFunction::new(slice(&self.0, "opacity")?, self.1, self.2, self.3, self.4).map_err(core_error)
    }
}

/// Sample a particle set. Returns a dict of numpy arrays (positions (n,3) float32, scalars
/// float32, normals uint32 octahedral codes, member_offsets int64) and the sampling stats.
#[pyfunction]
#[pyo3(signature = (mesh, density, repetitions, sampler, seed, threads))]
#[allow(clippy::too_many_arguments)]
fn sample<'py>(
    py: Python<'py>,
    mesh: MeshArrays<'py>,
    density: DensityArgs<'py>,
    repetitions: u32,
    sampler: &str,
    seed: u64,
    threads: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let sampler: Sampler = sampler.parse().map_err(core_error)?;
    let mesh = mesh.view()?;
    let density = density.build()?;
    let opts = SamplingOptions::new(sampler, repetitions, seed);
    let (set, stats) = py
        .detach(|| pbvr_core::with_threads(threads, || pbvr_core::sample(&mesh, &density, &opts)))
        .map_err(core_error)?
        .map_err(core_error)?;
    let n = set.len();
    // [f32; 3] has the layout of three f32: hand the buffer to numpy without copying.
    let positions = {
        let mut v = std::mem::ManuallyDrop::new(set.positions);
        // SAFETY: same allocation, element type f32 with the alignment of [f32; 3].
        unsafe { Vec::from_raw_parts(v.as_mut_ptr() as *mut f32, v.len() * 3, v.capacity() * 3) }
    };
    let out = PyDict::new(py);
    out.set_item("positions", PyArray1::from_vec(py, positions).reshape([n, 3])?)?;
    out.set_item("scalars", PyArray1::from_vec(py, set.scalars))?;
    out.set_item("normals", PyArray1::from_vec(py, set.normals))?;
    let offsets: Vec<i64> = set.member_offsets.iter().map(|&o| o as i64).collect();
    out.set_item("member_offsets", PyArray1::from_vec(py, offsets))?;
    out.set_item("sigma", set.sigma)?;
    let st = PyDict::new(py);
    st.set_item("cells", stats.cells)?;
    st.set_item("degenerate_cells", stats.degenerate)?;
    st.set_item("inverted_cells", stats.inverted)?;
    st.set_item("candidates", stats.candidates)?;
    st.set_item("particles", stats.particles)?;
    st.set_item("truncated_chains", stats.truncated_chains)?;
    out.set_item("stats", st)?;
    Ok(out)
}

/// Expected particles per member, `sum_cells V rho(S(centroid))`, without sampling.
#[pyfunction]
#[pyo3(signature = (mesh, density, threads))]
#[allow(clippy::too_many_arguments)]
fn estimate_particles<'py>(
    py: Python<'py>,
    mesh: MeshArrays<'py>,
    density: DensityArgs<'py>,
    threads: usize,
) -> PyResult<f64> {
    let mesh = mesh.view()?;
    let density = density.build()?;
    py.detach(|| pbvr_core::with_threads(threads, || pbvr_core::sampling::estimate_particles_per_member(&mesh, &density)))
        .map_err(core_error)
}

/// `(degenerate, inverted)` cell counts: the cells sampling skips.
#[pyfunction]
fn invalid_cells<'py>(
    py: Python<'py>,
    mesh: MeshArrays<'py>,
    threads: usize,
) -> PyResult<(u64, u64)> {
    let mesh = mesh.view()?;
    py.detach(|| pbvr_core::with_threads(threads, || pbvr_core::sampling::invalid_cells(&mesh))).map_err(core_error)
}

type CameraTuple = ([f64; 3], [f64; 3], [f64; 3], f64, f64, bool);

fn camera_from(t: CameraTuple) -> Camera {
    Camera { position: t.0, focal_point: t.1, view_up: t.2, view_angle: t.3, parallel_scale: t.4, parallel_projection: t.5 }
}

fn camera_to(c: Camera) -> CameraTuple {
    (c.position, c.focal_point, c.view_up, c.view_angle, c.parallel_scale, c.parallel_projection)
}

/// The default camera of a bounding box, as (position, focal_point, view_up, view_angle,
/// parallel_scale, parallel_projection).
#[pyfunction]
fn camera_framing(lo: [f64; 3], hi: [f64; 3], parallel: bool) -> CameraTuple {
    camera_to(Camera::framing(lo, hi, parallel))
}

/// Apply VTK's Azimuth and Elevation, then magnify by `zoom` (see Camera::zoom).
#[pyfunction]
fn camera_orbit(camera: CameraTuple, azimuth: f64, elevation: f64, zoom: f64) -> PyResult<CameraTuple> {
    let mut c = camera_from(camera);
    c.validate().map_err(core_error)?;
    if !(zoom > 0.0 && zoom.is_finite()) {
        return Err(option_error(format!("zoom must be positive, got {zoom}")));
    }
    c.azimuth(azimuth);
    c.elevation(elevation);
    c.zoom(zoom);
    Ok(camera_to(c))
}

/// World size of one pixel at `point` for an image `height` pixels high.
#[pyfunction]
fn pixel_width(camera: CameraTuple, point: [f64; 3], height: u32) -> PyResult<f64> {
    let c = camera_from(camera);
    c.validate().map_err(core_error)?;
    Ok(c.pixel_width_at(point, height))
}

/// Render the ensemble average; returns a (height, width, 3) float32 array.
#[pyfunction]
#[pyo3(signature = (positions, scalars, normals, member_offsets, sigma, colour_table, smin, smax,
                    camera, width, height, subpixel, background, shading, members, threads))]
#[allow(clippy::too_many_arguments)]
fn render<'py>(
    py: Python<'py>,
    positions: PyReadonlyArray2<'py, f32>,
    scalars: PyReadonlyArray1<'py, f32>,
    normals: PyReadonlyArray1<'py, u32>,
    member_offsets: PyReadonlyArray1<'py, i64>,
    sigma: f64,
    colour_table: PyReadonlyArray2<'py, f32>,
    smin: f64,
    smax: f64,
    camera: CameraTuple,
    width: u32,
    height: u32,
    subpixel: u32,
    background: [f32; 3],
    shading: (bool, f32, f32, f32, f32),
    members: Option<usize>,
    threads: usize,
) -> PyResult<Bound<'py, numpy::PyArray3<f32>>> {
    let offsets: Vec<usize> = slice(&member_offsets, "member_offsets")?
        .iter()
        .map(|&o| usize::try_from(o).map_err(|_| option_error("member offsets must be non-negative".into())))
        .collect::<PyResult<_>>()?;
    let view = ParticleView {
        positions: rows3(&positions, "positions")?,
        scalars: slice(&scalars, "scalars")?,
        normals: slice(&normals, "normals")?,
        member_offsets: &offsets,
        sigma,
    };
    let colours = ColourMap { table: rows3(&colour_table, "colour_table")?, smin, smax };
    let opts = RenderOptions {
        width,
        height,
        subpixel,
        background,
        shading: Shading { enabled: shading.0, ambient: shading.1, diffuse: shading.2, specular: shading.3, shininess: shading.4 },
        members,
        raster: pbvr_core::Raster::Auto,
    };
    let cam = camera_from(camera);
    let image = py
        .detach(|| pbvr_core::with_threads(threads, || pbvr_core::render(&view, &colours, &cam, &opts)))
        .map_err(core_error)?
        .map_err(core_error)?;
    let (w, h) = (image.width as usize, image.height as usize);
    Ok(PyArray1::from_vec(py, image.rgb).reshape([h, w, 3])?)
}

/// The reference image (the emission-absorption integral PBVR converges to): returns a
/// (height, width, 3) float32 array and a dict of stats.
#[pyfunction]
#[pyo3(signature = (mesh, density, colour_table, camera, width, height,
                    background, shading, supersample, step, threads))]
#[allow(clippy::too_many_arguments)]
fn reference_render<'py>(
    py: Python<'py>,
    mesh: MeshArrays<'py>,
    density: DensityArgs<'py>,
    colour_table: PyReadonlyArray2<'py, f32>,
    camera: CameraTuple,
    width: u32,
    height: u32,
    background: [f32; 3],
    shading: (bool, f32, f32, f32, f32),
    supersample: u32,
    step: Option<f64>,
    threads: usize,
) -> PyResult<(Bound<'py, numpy::PyArray3<f32>>, Bound<'py, PyDict>)> {
    let mesh = mesh.view()?;
    let density = density.build()?;
    let (smin, smax) = density.scalar_range();
    let colours = ColourMap { table: rows3(&colour_table, "colour_table")?, smin, smax };
    let opts = pbvr_core::ReferenceOptions {
        width,
        height,
        background,
        shading: Shading { enabled: shading.0, ambient: shading.1, diffuse: shading.2, specular: shading.3, shininess: shading.4 },
        supersample,
        step,
    };
    let cam = camera_from(camera);
    let image = py
        .detach(|| {
            pbvr_core::with_threads(threads, || pbvr_core::reference_render(&mesh, &density, &colours, &cam, &opts))
        })
        .map_err(core_error)?
        .map_err(core_error)?;
    let st = PyDict::new(py);
    st.set_item("cells", image.stats.cells)?;
    st.set_item("degenerate_cells", image.stats.degenerate)?;
    st.set_item("inverted_cells", image.stats.inverted)?;
    st.set_item("step", image.stats.step)?;
    st.set_item("lines", image.stats.lines)?;
    st.set_item("intervals", image.stats.intervals)?;
    st.set_item("samples", image.stats.samples)?;
    let (w, h) = (image.width as usize, image.height as usize);
    Ok((PyArray1::from_vec(py, image.rgb).reshape([h, w, 3])?, st))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(sample, m)?)?;
    m.add_function(wrap_pyfunction!(estimate_particles, m)?)?;
    m.add_function(wrap_pyfunction!(invalid_cells, m)?)?;
    m.add_function(wrap_pyfunction!(render, m)?)?;
    m.add_function(wrap_pyfunction!(reference_render, m)?)?;
    m.add_function(wrap_pyfunction!(camera_framing, m)?)?;
    m.add_function(wrap_pyfunction!(camera_orbit, m)?)?;
    m.add_function(wrap_pyfunction!(pixel_width, m)?)?;
    m.add("BYTES_PER_PARTICLE", pbvr_core::particles::BYTES_PER_PARTICLE)?;
    Ok(())
}
