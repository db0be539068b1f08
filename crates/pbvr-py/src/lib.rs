//! `pbvr._core`: the thin binding of pbvr-core. It converts arrays (borrowing numpy buffers,
//! moving result vectors into numpy without copies), releases the GIL around core calls, and
//! maps core errors to the exceptions of `pbvr.errors` (in `errors.rs`). No rendering logic
//! lives here. Arguments are named: keyword arguments, and objects read by attribute (the
//! camera) or by key (the density).

mod errors;
mod surfaces;
mod surface_arg;
mod system;

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};

/// An open streamed group's keys: depth bits and colour codes.
type StreamKeys<'py> = (Bound<'py, PyArray1<u32>>, Bound<'py, PyArray1<u64>>);
use pyo3::prelude::*;
use pyo3::types::PyDict;

use pbvr_core::particles::ParticleView;
use pbvr_core::render::ColourMap;
use pbvr_core::{Camera, CellTable, DensityFunction, Field, Mesh, Raster, Sampler, SamplingOptions, ScalarBounds, Shading};

use errors::{core_error, option_error};

/// Rows of an (n, 3) C-contiguous array as `[T; 3]`.
fn rows3<'a, T: numpy::Element>(a: &'a PyReadonlyArray2<'_, T>, what: &str) -> PyResult<&'a [[T; 3]]> {
    if a.shape()[1] != 3 {
        return Err(option_error(format!("{what} must have shape (n, 3)")));
    }
    // (`as_slice` takes a Fortran-ordered array too, whose memory holds the columns.)
    if !a.is_c_contiguous() {
        return Err(option_error(format!("{what} must be C-contiguous")));
    }
    let flat = a.as_slice().map_err(|_| option_error(format!("{what} must be C-contiguous")))?;
    Ok(flat.as_chunks::<3>().0)
}

fn slice<'a, T: numpy::Element>(a: &'a PyReadonlyArray1<'_, T>, what: &str) -> PyResult<&'a [T]> {
    a.as_slice().map_err(|_| option_error(format!("{what} must be a contiguous 1-D array")))
}

fn shading(enabled: bool) -> Shading {
    if enabled {
        Shading::default()
    } else {
        Shading::off()
    }
}

/// A mesh checked once and kept on the core's side of the package: the geometry arrays
/// (numpy's, never copied), the scalar fields added to it (each checked once), and the cell
/// tables of sampling (pbvr_core::CellTable: spatial order, validity and |det J| bounds; and
/// per field the scalar bounds), computed at the first sampling and then kept (37 bytes per
/// cell, and 4 for each field's interval index). Python's `Mesh` makes one and hands it to every sample, estimate and reference
/// call. The package marks the arrays read-only; the core's accesses stay bounds-checked
/// regardless.
#[pyclass(frozen, module = "pbvr._core")]
struct MeshHandle {
    points: Py<PyArray2<f64>>,
    cell_types: Py<PyArray1<u8>>,
    offsets: Py<PyArray1<i64>>,
    connectivity: Py<PyArray1<i64>>,
    cell_ids: Py<PyArray1<u64>>,
    /// name -> (values, on cells, scalar bounds once sampled), each checked when added.
    fields: Mutex<HashMap<String, FieldEntry>>,
    table: OnceLock<CellTable>,
}

struct FieldEntry {
    values: Py<PyArray1<f64>>,
    on_cells: bool,
    bounds: Arc<OnceLock<ScalarBounds>>,
}

/// The arrays of a handle, borrowed for one call.
struct Borrowed<'py> {
    points: PyReadonlyArray2<'py, f64>,
    cell_types: PyReadonlyArray1<'py, u8>,
    offsets: PyReadonlyArray1<'py, i64>,
    connectivity: PyReadonlyArray1<'py, i64>,
    cell_ids: PyReadonlyArray1<'py, u64>,
    values: PyReadonlyArray1<'py, f64>,
    on_cells: bool,
}

impl Borrowed<'_> {
    /// The core's view (the geometry was checked when the handle was made, the field when it
    /// was added).
    fn mesh(&self) -> PyResult<Mesh<'_>> {
        let values = slice(&self.values, "scalars")?;
        let field = if self.on_cells { Field::Cell(values) } else { Field::Point(values) };
        Mesh::with_checked_geometry(
            rows3(&self.points, "points")?,
            slice(&self.cell_types, "cell_types")?,
            slice(&self.offsets, "offsets")?,
            slice(&self.connectivity, "connectivity")?,
            slice(&self.cell_ids, "cell_ids")?,
            field,
        )
        .map_err(core_error)
    }
}

#[pymethods]
impl MeshHandle {
    #[new]
    fn new(
        py: Python<'_>,
        points: Bound<'_, PyArray2<f64>>,
        cell_types: Bound<'_, PyArray1<u8>>,
        offsets: Bound<'_, PyArray1<i64>>,
        connectivity: Bound<'_, PyArray1<i64>>,
        cell_ids: Bound<'_, PyArray1<u64>>,
    ) -> PyResult<Self> {
        {
            let (p, t, o, c, i) = (points.readonly(), cell_types.readonly(), offsets.readonly(), connectivity.readonly(), cell_ids.readonly());
            let (p, t, o, c, i) =
                (rows3(&p, "points")?, slice(&t, "cell_types")?, slice(&o, "offsets")?, slice(&c, "connectivity")?, slice(&i, "cell_ids")?);
            py.detach(|| Mesh::check_geometry(p, t, o, c, i)).map_err(core_error)?;
        }
        Ok(MeshHandle {
            points: points.unbind(),
            cell_types: cell_types.unbind(),
            offsets: offsets.unbind(),
            connectivity: connectivity.unbind(),
            cell_ids: cell_ids.unbind(),
            fields: Mutex::new(HashMap::new()),
            table: OnceLock::new(),
        })
    }

    /// Check the field `values` (one per point, or per cell with `on_cells`) once and keep it
    /// under `name`.
    fn add_field(&self, py: Python<'_>, name: String, values: Bound<'_, PyArray1<f64>>, on_cells: bool) -> PyResult<()> {
        {
            let b = self.borrow_with(py, values.clone(), on_cells)?;
            b.mesh()?;
        }
        let entry = FieldEntry { values: values.unbind(), on_cells, bounds: Arc::new(OnceLock::new()) };
        self.fields.lock().unwrap_or_else(|e| e.into_inner()).insert(name, entry);
        Ok(())
    }

    fn has_field(&self, name: &str) -> bool {
        self.fields.lock().unwrap_or_else(|e| e.into_inner()).contains_key(name)
    }

    #[getter]
    fn n_cells(&self, py: Python<'_>) -> usize {
        self.cell_types.bind(py).len()
    }

    /// Whether the cell table has been computed (it is, at the first sampling).
    #[getter]
    fn has_table(&self) -> bool {
        self.table.get().is_some()
    }

    /// Bytes held by the cell tables (the geometry's and every sampled field's bounds).
    #[getter]
    fn table_bytes(&self) -> usize {
        let fields = self.fields.lock().unwrap_or_else(|e| e.into_inner());
        self.table.get().map_or(0, |t| t.nbytes()) + fields.values().filter_map(|f| f.bounds.get()).map(|b| b.nbytes()).sum::<usize>()
    }

    /// Bytes held by the interval indexes of the sampled fields (about 4 per cell each).
    #[getter]
    fn index_bytes(&self) -> usize {
        let fields = self.fields.lock().unwrap_or_else(|e| e.into_inner());
        fields.values().filter_map(|f| f.bounds.get()).map(|b| b.index.nbytes()).sum::<usize>()
    }
}

impl MeshHandle {
    /// The cell table and the field's scalar bounds (with their interval index), computed at
    /// the first need and kept. Call on the sampling pool (the passes are parallel).
    fn tables<'a>(&'a self, view: &Mesh, bounds: &'a OnceLock<ScalarBounds>) -> pbvr_core::Result<(&'a CellTable, &'a ScalarBounds)> {
        let table = self.table.get_or_init(|| CellTable::new(view));
        let bounds = match bounds.get() {
            Some(b) => b,
            None => {
                let b = table.scalar_bounds(view)?;
                bounds.get_or_init(|| b)
            }
        };
        Ok((table, bounds))
    }

    fn borrow_with<'py>(&self, py: Python<'py>, values: Bound<'py, PyArray1<f64>>, on_cells: bool) -> PyResult<Borrowed<'py>> {
        Ok(Borrowed {
            points: self.points.bind(py).readonly(),
            cell_types: self.cell_types.bind(py).readonly(),
            offsets: self.offsets.bind(py).readonly(),
            connectivity: self.connectivity.bind(py).readonly(),
            cell_ids: self.cell_ids.bind(py).readonly(),
            values: values.readonly(),
            on_cells,
        })
    }

    fn field(&self, py: Python<'_>, name: &str) -> PyResult<FieldEntry> {
        let fields = self.fields.lock().unwrap_or_else(|e| e.into_inner());
        let f = fields.get(name).ok_or_else(|| option_error(format!("no field {name:?} was added to the mesh handle")))?;
        Ok(FieldEntry { values: f.values.clone_ref(py), on_cells: f.on_cells, bounds: f.bounds.clone() })
    }

    /// The arrays with the field `name` (added before).
    fn borrow<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Borrowed<'py>> {
        let f = self.field(py, name)?;
        self.borrow_with(py, f.values.into_bound(py), f.on_cells)
    }

    /// The arrays with a zero point field (for the geometry-only calls).
    fn borrow_geometry<'py>(&self, py: Python<'py>) -> PyResult<Borrowed<'py>> {
        let n = self.points.bind(py).shape()[0];
        self.borrow_with(py, PyArray1::from_vec(py, vec![0.0; n]), false)
    }
}

/// The density as Python passes it: a dict with `opacity` (float32 table), `range` (smin,
/// smax), `sigma` (particle size) and `unit_distance` (dt).
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
struct DensityArgs<'py> {
    opacity: PyReadonlyArray1<'py, f32>,
    range: (f64, f64),
    sigma: f64,
    unit_distance: f64,
}

impl DensityArgs<'_> {
    fn build(&self) -> PyResult<DensityFunction> {
        DensityFunction::new(slice(&self.opacity, "opacity")?, self.range.0, self.range.1, self.sigma, self.unit_distance).map_err(core_error)
    }
}

/// The clip region of `planes`, (point, normal) pairs whose normal points into the kept
/// half-space (docs/CONVENTIONS.md item 21); none: no clipping.
fn clip_region(planes: Option<Vec<([f64; 3], [f64; 3])>>) -> PyResult<pbvr_core::ClipRegion> {
    let mut region = pbvr_core::ClipRegion::default();
    for (point, normal) in planes.into_iter().flatten() {
        region.planes.push(pbvr_core::Plane::new(point, normal).map_err(core_error)?);
    }
    Ok(region)
}

/// The values of the handle's field `name` as a colour field, borrowed for one call.
pub(crate) fn colour_values<'py>(py: Python<'py>, mesh: &MeshHandle, name: Option<&str>) -> PyResult<Option<(PyReadonlyArray1<'py, f64>, bool)>> {
    name.map(|name| {
        let f = mesh.field(py, name)?;
        Ok((f.values.into_bound(py).readonly(), f.on_cells))
    })
    .transpose()
}

/// `view` with the colour field `colour` (from [`colour_values`]), if any.
pub(crate) fn with_colour<'a>(view: Mesh<'a>, colour: &'a Option<(PyReadonlyArray1<'_, f64>, bool)>) -> PyResult<Mesh<'a>> {
    match colour {
        None => Ok(view),
        Some((values, on_cells)) => {
            let values = slice(values, "colour field")?;
            view.with_colour(if *on_cells { Field::Cell(values) } else { Field::Point(values) }).map_err(core_error)
        }
    }
}

/// Sample members `members = (a, b)` (default: all) of a `repetitions`-member ensemble of
/// the mesh's field `field`. Returns a dict of numpy arrays (positions (n,3) float32,
/// scalars float32, normals uint32 octahedral codes, member_offsets int64, and with
/// `colour_field` colours float32: that field at each particle), sigma, first_member and the
/// sampling stats. `clip` is a list of (point, normal) planes, the normal pointing into the
/// kept half-space: particles outside are not emitted. `indexed=False` visits every cell
/// instead of those the interval index selects (the same particles: a check on the index).
#[pyfunction]
#[pyo3(signature = (mesh, *, field, density, repetitions, sampler, seed, threads, members=None, indexed=true, clip=None, colour_field=None))]
#[allow(clippy::too_many_arguments)]
fn sample<'py>(
    py: Python<'py>,
    mesh: PyRef<'py, MeshHandle>,
    field: &str,
    density: DensityArgs<'py>,
    repetitions: u32,
    sampler: &str,
    seed: u64,
    threads: usize,
    members: Option<(u32, u32)>,
    indexed: bool,
    clip: Option<Vec<([f64; 3], [f64; 3])>>,
    colour_field: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let sampler: Sampler = sampler.parse().map_err(core_error)?;
    let arrays = mesh.borrow(py, field)?;
    let colour = colour_values(py, &mesh, colour_field)?;
    let view = with_colour(arrays.mesh()?, &colour)?;
    let density = density.build()?;
    let (a, b) = members.unwrap_or((0, repetitions));
    let opts = SamplingOptions { unindexed: !indexed, ..SamplingOptions::new(sampler, repetitions, seed).with_members(a..b) };
    let opts = opts.with_clip(&clip_region(clip)?).map_err(core_error)?;
    let handle = &*mesh;
    let bounds = handle.field(py, field)?.bounds;
    let (set, stats) = py
        .detach(|| {
            pbvr_core::with_threads(threads, || {
                let (table, bounds) = handle.tables(&view, &bounds)?;
                pbvr_core::sample_with(&view, table, bounds, &density, &opts)
            })
        })
        .map_err(core_error)?
        .map_err(core_error)?;
    let out = particle_dict(py, set)?;
    out.set_item("stats", stats_dict(py, &stats)?)?;
    Ok(out)
}

/// A particle set as the dict `sample` returns (its arrays moved into numpy, not copied).
fn particle_dict(py: Python<'_>, set: pbvr_core::ParticleSet) -> PyResult<Bound<'_, PyDict>> {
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
    if let Some(c) = set.colours {
        out.set_item("colours", PyArray1::from_vec(py, c))?;
    }
    let offsets: Vec<i64> = set.member_offsets.iter().map(|&o| o as i64).collect();
    out.set_item("member_offsets", PyArray1::from_vec(py, offsets))?;
    out.set_item("sigma", set.sigma)?;
    out.set_item("first_member", set.first_member)?;
    Ok(out)
}

fn stats_dict<'py>(py: Python<'py>, stats: &pbvr_core::SamplingStats) -> PyResult<Bound<'py, PyDict>> {
    let st = PyDict::new(py);
    st.set_item("cells", stats.cells)?;
    st.set_item("degenerate_cells", stats.degenerate)?;
    st.set_item("inverted_cells", stats.inverted)?;
    st.set_item("candidates", stats.candidates)?;
    st.set_item("particles", stats.particles)?;
    st.set_item("truncated_chains", stats.truncated_chains)?;
    st.set_item("visited_cells", stats.visited)?;
    st.set_item("clipped_cells", stats.clipped_cells)?;
    st.set_item("clipped_particles", stats.clipped_particles)?;
    Ok(st)
}

/// Borrowed particle arrays (as `Renderer.add` takes them), their offsets converted.
/// The core's view of particle arrays as the renderer's methods take them.
fn particle_view<'a>(
    positions: &'a PyReadonlyArray2<'_, f32>,
    scalars: &'a PyReadonlyArray1<'_, f32>,
    normals: &'a PyReadonlyArray1<'_, u32>,
    member_offsets: &'a [usize],
    sigma: f64,
    first_member: usize,
) -> PyResult<ParticleView<'a>> {
    Ok(ParticleView {
        positions: rows3(positions, "positions")?,
        scalars: slice(scalars, "scalars")?,
        normals: slice(normals, "normals")?,
        member_offsets,
        sigma,
        first_member,
    })
}

fn offsets_of(member_offsets: &PyReadonlyArray1<'_, i64>) -> PyResult<Vec<usize>> {
    slice(member_offsets, "member_offsets")?
        .iter()
        .map(|&o| usize::try_from(o).map_err(|_| option_error("member offsets must be non-negative".into())))
        .collect()
}

/// The set of density `density` made from a poisson set of density `old_density` (members
/// `members` of `repetitions`, seed `seed`, of the mesh's field `field`): each particle kept
/// with probability min(rho', rho) / rho, and (rho' - rho)+ sampled in the cells the interval
/// index selects and added to each member (pbvr_core::sampling::reuse; docs/CONVENTIONS.md
/// item 18). `edit` is the 64-bit digest naming the edit. Returns the dict of `sample`, with
/// `reuse` stats (kept, dropped, added, seconds of each step) and the top-up's sampling stats.
/// With `in_place` a pure thinning (no density added) moves the kept particles to the front
/// of the arrays given (which must be writable) instead of making new ones: the dict then
/// holds only `member_offsets` and the stats, and the caller keeps the first
/// `member_offsets[-1]` entries of its arrays. A set sampled with a colour field passes its
/// `colours` (moved with the particles, in place too) and `colour_field` (the top-up
/// evaluates it); a clipped set passes its `clip` planes (the top-up honours them).
#[pyfunction]
#[pyo3(signature = (mesh, *, field, positions, scalars, normals, member_offsets, sigma, first_member, old_density, density, repetitions, seed, edit, threads, in_place=false, colours=None, clip=None, colour_field=None))]
#[allow(clippy::too_many_arguments)]
fn reuse<'py>(
    py: Python<'py>,
    mesh: PyRef<'py, MeshHandle>,
    field: &str,
    positions: Bound<'py, PyArray2<f32>>,
    scalars: Bound<'py, PyArray1<f32>>,
    normals: Bound<'py, PyArray1<u32>>,
    member_offsets: PyReadonlyArray1<'py, i64>,
    sigma: f64,
    first_member: usize,
    old_density: DensityArgs<'py>,
    density: DensityArgs<'py>,
    repetitions: u32,
    seed: u64,
    edit: u64,
    threads: usize,
    in_place: bool,
    colours: Option<Bound<'py, PyArray1<f32>>>,
    clip: Option<Vec<([f64; 3], [f64; 3])>>,
    colour_field: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let (old, new) = (old_density.build()?, density.build()?);
    if colours.is_some() != colour_field.is_some() {
        return Err(option_error("a set's colour values and its colour field go together: pass both or neither".into()));
    }
    if in_place && !pbvr_core::sampling::reuse::adds(&old, &new).map_err(core_error)? {
        return thin_in_place(py, positions, scalars, normals, colours, member_offsets, first_member, &old, &new, seed, edit, threads);
    }
    let arrays = mesh.borrow(py, field)?;
    let colour = colour_values(py, &mesh, colour_field)?;
    let view = with_colour(arrays.mesh()?, &colour)?;
    let colours = colours.map(|c| c.readonly());
    let colours = colours.as_ref().map(|c| slice(c, "colours")).transpose()?;
    let offsets = offsets_of(&member_offsets)?;
    let (positions, scalars, normals) = (positions.readonly(), scalars.readonly(), normals.readonly());
    let particles = ParticleView {
        positions: rows3(&positions, "positions")?,
        scalars: slice(&scalars, "scalars")?,
        normals: slice(&normals, "normals")?,
        member_offsets: &offsets,
        sigma,
        first_member,
    };
    let n = particles.positions.len();
    if particles.scalars.len() != n || particles.normals.len() != n || offsets.first() != Some(&0) || offsets.last() != Some(&n) || offsets.windows(2).any(|w| w[0] > w[1]) {
        return Err(option_error("the particle arrays and member offsets do not agree".into()));
    }
    let members = u32::try_from(first_member).ok().and_then(|a| Some(a..a.checked_add(u32::try_from(particles.repetitions()).ok()?)?));
    let members = members.filter(|m| m.start < m.end && m.end <= repetitions).ok_or_else(|| option_error(format!("the set's members are not within the {repetitions} of the ensemble")))?;
    let opts = SamplingOptions::new(Sampler::Poisson, repetitions, seed).with_members(members);
    let opts = opts.with_clip(&clip_region(clip)?).map_err(core_error)?;
    let handle = &*mesh;
    let bounds = handle.field(py, field)?.bounds;
    let (set, stats) = py
        .detach(|| {
            pbvr_core::with_threads(threads, || {
                let (table, bounds) = handle.tables(&view, &bounds)?;
                pbvr_core::sampling::reuse::reuse_coloured(&view, table, bounds, &particles, colours, &old, &new, &opts, edit)
            })
        })
        .map_err(core_error)?
        .map_err(core_error)?;
    let out = particle_dict(py, set)?;
    let st = PyDict::new(py);
    st.set_item("kept", stats.kept)?;
    st.set_item("dropped", stats.dropped)?;
    st.set_item("added", stats.added)?;
    st.set_item("thin_seconds", stats.thin_seconds)?;
    st.set_item("top_up_seconds", stats.top_up_seconds)?;
    st.set_item("assemble_seconds", stats.assemble_seconds)?;
    out.set_item("reuse", st)?;
    out.set_item("top_up", stats_dict(py, &stats.top_up)?)?;
    Ok(out)
}

/// `reuse` of a pure thinning, in place (see there).
#[allow(clippy::too_many_arguments)]
fn thin_in_place<'py>(
    py: Python<'py>,
    positions: Bound<'py, PyArray2<f32>>,
    scalars: Bound<'py, PyArray1<f32>>,
    normals: Bound<'py, PyArray1<u32>>,
    colours: Option<Bound<'py, PyArray1<f32>>>,
    member_offsets: PyReadonlyArray1<'py, i64>,
    first_member: usize,
    old: &DensityFunction,
    new: &DensityFunction,
    seed: u64,
    edit: u64,
    threads: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let offsets = offsets_of(&member_offsets)?;
    let busy = |_| option_error("the particle arrays must be writable, and not in use elsewhere, to be thinned in place".into());
    let (mut p, mut s, mut q) = (positions.try_readwrite().map_err(busy)?, scalars.try_readwrite().map_err(busy)?, normals.try_readwrite().map_err(busy)?);
    if p.shape()[1] != 3 {
        return Err(option_error("positions must have shape (n, 3)".into()));
    }
    if !p.is_c_contiguous() {
        return Err(option_error("the particle arrays must be C-contiguous".into()));
    }
    let contiguous = |_| option_error("the particle arrays must be C-contiguous".into());
    let (p, s, q) = (p.as_slice_mut().map_err(contiguous)?, s.as_slice_mut().map_err(contiguous)?, q.as_slice_mut().map_err(contiguous)?);
    let p = p.as_chunks_mut::<3>().0;
    let mut c = colours.as_ref().map(|c| c.try_readwrite().map_err(busy)).transpose()?;
    let c = c.as_mut().map(|c| c.as_slice_mut().map_err(contiguous)).transpose()?;
    let n_before = p.len() as u64;
    let t0 = std::time::Instant::now();
    let set = pbvr_core::sampling::reuse::ArraysMut { positions: p, scalars: s, normals: q, colours: c, member_offsets: &offsets, first_member };
    let (offsets, kept) = py
        .detach(|| pbvr_core::with_threads(threads, || pbvr_core::sampling::reuse::thin_in_place(set, old, new, seed, edit)))
        .map_err(core_error)?
        .map_err(core_error)?;
    let seconds = t0.elapsed().as_secs_f64();
    let out = PyDict::new(py);
    let offsets: Vec<i64> = offsets.iter().map(|&o| o as i64).collect();
    out.set_item("member_offsets", PyArray1::from_vec(py, offsets))?;
    let st = PyDict::new(py);
    st.set_item("kept", kept)?;
    st.set_item("dropped", n_before - kept)?;
    st.set_item("added", 0)?;
    st.set_item("thin_seconds", seconds)?;
    st.set_item("top_up_seconds", 0.0)?;
    st.set_item("assemble_seconds", 0.0)?;
    out.set_item("reuse", st)?;
    out.set_item("top_up", stats_dict(py, &pbvr_core::SamplingStats::default())?)?;
    Ok(out)
}

/// The interval index of the mesh's field (computed with its scalar bounds if not yet): the
/// table positions it selects for `density` (int64), and per table position the cell's
/// interval `lo`, `hi` (float64) and validity (bool): what a test needs to check the
/// selection against an independent computation.
#[pyfunction]
#[pyo3(signature = (mesh, *, field, density, threads))]
#[allow(clippy::type_complexity)]
fn interval_selection<'py>(
    py: Python<'py>,
    mesh: PyRef<'py, MeshHandle>,
    field: &str,
    density: DensityArgs<'py>,
    threads: usize,
) -> PyResult<(Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<bool>>)> {
    let arrays = mesh.borrow(py, field)?;
    let view = arrays.mesh()?;
    let density = density.build()?;
    let handle = &*mesh;
    let bounds = handle.field(py, field)?.bounds;
    let (selected, lo, hi, valid) = py
        .detach(|| {
            pbvr_core::with_threads(threads, || {
                let (table, bounds) = handle.tables(&view, &bounds)?;
                let selected: Vec<i64> = bounds.index.select(&density).into_iter().flat_map(|r| (r.start as i64)..(r.end as i64)).collect();
                let (lo, hi) = bounds.intervals().iter().map(|b| (b[0], b[1])).unzip();
                Ok::<_, pbvr_core::Error>((selected, lo, hi, table.valid_cells()))
            })
        })
        .map_err(core_error)?
        .map_err(core_error)?;
    Ok((PyArray1::from_vec(py, selected), PyArray1::from_vec(py, lo), PyArray1::from_vec(py, hi), PyArray1::from_vec(py, valid)))
}

/// Expected particles per member, `sum_cells V rho(S(centroid))`, without sampling.
#[pyfunction]
#[pyo3(signature = (mesh, *, field, density, threads))]
fn estimate_particles<'py>(py: Python<'py>, mesh: PyRef<'py, MeshHandle>, field: &str, density: DensityArgs<'py>, threads: usize) -> PyResult<f64> {
    let arrays = mesh.borrow(py, field)?;
    let view = arrays.mesh()?;
    let density = density.build()?;
    py.detach(|| pbvr_core::with_threads(threads, || pbvr_core::sampling::estimate_particles_per_member(&view, &density)))
        .map_err(core_error)
}

/// `(degenerate, inverted)` cell counts: the cells sampling skips.
#[pyfunction]
#[pyo3(signature = (mesh, *, threads))]
fn invalid_cells<'py>(py: Python<'py>, mesh: PyRef<'py, MeshHandle>, threads: usize) -> PyResult<(u64, u64)> {
    let arrays = mesh.borrow_geometry(py)?;
    let view = arrays.mesh()?;
    py.detach(|| pbvr_core::with_threads(threads, || pbvr_core::sampling::invalid_cells(&view))).map_err(core_error)
}

/// A camera read from a Python object by attribute (`pbvr.Camera`).
#[derive(FromPyObject)]
struct CameraArg {
    #[pyo3(attribute)]
    position: [f64; 3],
    #[pyo3(attribute)]
    focal_point: [f64; 3],
    #[pyo3(attribute)]
    view_up: [f64; 3],
    #[pyo3(attribute)]
    view_angle: f64,
    #[pyo3(attribute)]
    parallel_scale: f64,
    #[pyo3(attribute)]
    parallel_projection: bool,
}

impl From<CameraArg> for Camera {
    fn from(c: CameraArg) -> Camera {
        Camera {
            position: c.position,
            focal_point: c.focal_point,
            view_up: c.view_up,
            view_angle: c.view_angle,
            parallel_scale: c.parallel_scale,
            parallel_projection: c.parallel_projection,
        }
    }
}

/// A camera as a dict of its named fields (`pbvr.Camera(**d)`).
fn camera_dict<'py>(py: Python<'py>, c: &Camera) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("position", c.position)?;
    d.set_item("focal_point", c.focal_point)?;
    d.set_item("view_up", c.view_up)?;
    d.set_item("view_angle", c.view_angle)?;
    d.set_item("parallel_scale", c.parallel_scale)?;
    d.set_item("parallel_projection", c.parallel_projection)?;
    Ok(d)
}

/// The default camera of a bounding box.
#[pyfunction]
#[pyo3(signature = (lo, hi, *, parallel))]
fn camera_framing(py: Python<'_>, lo: [f64; 3], hi: [f64; 3], parallel: bool) -> PyResult<Bound<'_, PyDict>> {
    camera_dict(py, &Camera::framing(lo, hi, parallel))
}

/// Apply VTK's Azimuth and Elevation, then magnify by `zoom` (see Camera::zoom).
#[pyfunction]
#[pyo3(signature = (camera, *, azimuth, elevation, zoom))]
fn camera_orbit(py: Python<'_>, camera: CameraArg, azimuth: f64, elevation: f64, zoom: f64) -> PyResult<Bound<'_, PyDict>> {
    let mut c = Camera::from(camera);
    c.validate().map_err(core_error)?;
    if !(zoom > 0.0 && zoom.is_finite()) {
        return Err(option_error(format!("zoom must be positive, got {zoom}")));
    }
    c.azimuth(azimuth);
    c.elevation(elevation);
    c.zoom(zoom);
    camera_dict(py, &c)
}

/// World size of one pixel at `point` for an image `height` pixels high.
#[pyfunction]
#[pyo3(signature = (camera, point, *, height))]
fn pixel_width(camera: CameraArg, point: [f64; 3], height: u32) -> PyResult<f64> {
    let c = Camera::from(camera);
    c.validate().map_err(core_error)?;
    Ok(c.pixel_width_at(point, height))
}

/// The core's renderer (`pbvr.Renderer` wraps it): its pool, buffers and film live from
/// call to call. Methods that draw release the GIL.
#[pyclass(module = "pbvr._core", name = "Renderer")]
struct PyRenderer {
    inner: pbvr_core::Renderer,
}

#[pymethods]
impl PyRenderer {
    #[new]
    #[pyo3(signature = (*, camera, width, height, subpixel, colour_table, scalar_range, shading, track_noise, threads))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        camera: CameraArg,
        width: u32,
        height: u32,
        subpixel: u32,
        colour_table: PyReadonlyArray2<'_, f32>,
        scalar_range: (f64, f64),
        shading: bool,
        track_noise: bool,
        threads: usize,
    ) -> PyResult<Self> {
        let colours = ColourMap { table: rows3(&colour_table, "colour_table")?, smin: scalar_range.0, smax: scalar_range.1 };
        let cam = Camera::from(camera);
        let inner = py
            .detach(|| pbvr_core::Renderer::new(threads, &cam, (width, height, subpixel), &colours, self::shading(shading), track_noise))
            .map_err(core_error)?;
        Ok(PyRenderer { inner })
    }

    fn set_camera(&mut self, py: Python<'_>, camera: CameraArg) -> PyResult<()> {
        let cam = Camera::from(camera);
        let inner = &mut self.inner;
        py.detach(|| inner.set_camera(&cam)).map_err(core_error)
    }

    #[pyo3(signature = (width, height, subpixel))]
    fn set_size(&mut self, width: u32, height: u32, subpixel: u32) -> PyResult<()> {
        self.inner.set_size(width, height, subpixel).map_err(core_error)
    }

    #[pyo3(signature = (colour_table, scalar_range))]
    fn set_colours(&mut self, py: Python<'_>, colour_table: PyReadonlyArray2<'_, f32>, scalar_range: (f64, f64)) -> PyResult<()> {
        let table = rows3(&colour_table, "colour_table")?;
        let colours = ColourMap { table, smin: scalar_range.0, smax: scalar_range.1 };
        let inner = &mut self.inner;
        py.detach(|| inner.set_colours(&colours)).map_err(core_error)
    }

    fn set_shading(&mut self, py: Python<'_>, enabled: bool) {
        let inner = &mut self.inner;
        py.detach(|| inner.set_shading(shading(enabled)))
    }

    fn set_noise_tracking(&mut self, on: bool) -> PyResult<()> {
        self.inner.set_noise_tracking(on).map_err(core_error)
    }

    /// Surfaces drawn into every member: a list of `pbvr.surfaces.Surface` (drops the members
    /// drawn if they differ from the ones set).
    fn set_surfaces(&mut self, py: Python<'_>, surfaces: Bound<'_, PyAny>) -> PyResult<()> {
        let surfaces = surface_arg::surfaces(&surfaces)?;
        let inner = &mut self.inner;
        py.detach(|| inner.set_surfaces(surfaces)).map_err(core_error)
    }

    /// `(triangles, pixel steps)` of the surfaces in the current view, or None.
    fn surface_stats(&self, py: Python<'_>) -> Option<(u64, u64)> {
        let inner = &self.inner;
        py.detach(|| inner.layers().map(|l| (l.triangles, l.fragments)))
    }

    /// `auto`, `tiled` or `direct` (the same bits).
    fn set_raster(&mut self, raster: &str) -> PyResult<()> {
        self.inner.raster = match raster {
            "auto" => Raster::Auto,
            "tiled" => Raster::Tiled,
            "direct" => Raster::Direct,
            _ => return Err(option_error(format!("unknown rasteriser {raster:?}: use auto, tiled or direct"))),
        };
        Ok(())
    }

    /// Draw members `start..end` of the particle arrays (indices into `member_offsets`;
    /// global ids from `first_member`) into the film.
    #[pyo3(signature = (*, positions, scalars, normals, member_offsets, sigma, first_member, start, end))]
    #[allow(clippy::too_many_arguments)]
    fn add(
        &mut self,
        py: Python<'_>,
        positions: PyReadonlyArray2<'_, f32>,
        scalars: PyReadonlyArray1<'_, f32>,
        normals: PyReadonlyArray1<'_, u32>,
        member_offsets: PyReadonlyArray1<'_, i64>,
        sigma: f64,
        first_member: usize,
        start: usize,
        end: usize,
    ) -> PyResult<()> {
        let offsets = offsets_of(&member_offsets)?;
        let view = particle_view(&positions, &scalars, &normals, &offsets, sigma, first_member)?;
        let inner = &mut self.inner;
        py.detach(|| inner.add(&view, start..end)).map_err(core_error)
    }

    /// Open members `start..end` (global ids) for streaming (see the core's
    /// `Renderer::begin_stream`).
    fn begin_stream(&mut self, start: u64, end: u64) -> PyResult<()> {
        self.inner.begin_stream(start..end).map_err(core_error)
    }

    /// Draw a part of the open members' particles (members `first_member..` of the arrays).
    #[pyo3(signature = (*, positions, scalars, normals, member_offsets, sigma, first_member))]
    #[allow(clippy::too_many_arguments)]
    fn stream_add(
        &mut self,
        py: Python<'_>,
        positions: PyReadonlyArray2<'_, f32>,
        scalars: PyReadonlyArray1<'_, f32>,
        normals: PyReadonlyArray1<'_, u32>,
        member_offsets: PyReadonlyArray1<'_, i64>,
        sigma: f64,
        first_member: usize,
    ) -> PyResult<()> {
        let offsets = offsets_of(&member_offsets)?;
        let view = particle_view(&positions, &scalars, &normals, &offsets, sigma, first_member)?;
        let inner = &mut self.inner;
        py.detach(|| inner.stream_add(&view)).map_err(core_error)
    }

    /// Close the open group: its members go into the film.
    fn end_stream(&mut self, py: Python<'_>) -> PyResult<()> {
        let inner = &mut self.inner;
        py.detach(|| inner.end_stream()).map_err(core_error)
    }

    /// The open group's keys: `(depth bits uint32, colour codes uint64)`, one per open member
    /// and pixel (copies).
    fn stream_keys<'py>(&self, py: Python<'py>) -> PyResult<StreamKeys<'py>> {
        let (depth, code) = self.inner.stream_keys().map_err(core_error)?;
        Ok((PyArray1::from_slice(py, depth), PyArray1::from_slice(py, code)))
    }

    /// Replace the open group's keys (those of the same members over more parts), drawn with
    /// particles of size `sigma`.
    fn set_stream_keys(&mut self, depth: PyReadonlyArray1<'_, u32>, code: PyReadonlyArray1<'_, u64>, sigma: f64) -> PyResult<()> {
        let (depth, code) = (depth.as_slice().map_err(|e| option_error(e.to_string()))?, code.as_slice().map_err(|e| option_error(e.to_string()))?);
        self.inner.set_stream_keys(depth, code, sigma).map_err(core_error)
    }

    /// Bytes held by the open group's Z-buffers.
    #[getter]
    fn stream_bytes(&self) -> usize {
        self.inner.stream_bytes()
    }

    /// Add the film of `other` (same view and size, other members).
    fn merge(&mut self, py: Python<'_>, other: PyRef<'_, PyRenderer>) -> PyResult<()> {
        let film = other.inner.film();
        let inner = &mut self.inner;
        py.detach(|| inner.merge(film)).map_err(core_error)
    }

    fn clear(&mut self, py: Python<'_>) {
        let inner = &mut self.inner;
        py.detach(|| inner.clear())
    }

    /// The image of the members held: a (height, width, 3) float32 array.
    fn image<'py>(&self, py: Python<'py>, background: [f32; 3]) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let inner = &self.inner;
        let image = py.detach(|| inner.image(background));
        let (w, h) = (image.width as usize, image.height as usize);
        PyArray1::from_vec(py, image.rgb).reshape([h, w, 3])
    }

    /// The image as 8-bit values: a (height, width, 3) uint8 array.
    fn image_u8<'py>(&self, py: Python<'py>, background: [f32; 3]) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let inner = &self.inner;
        let rgb = py.detach(|| inner.image_u8(background));
        let (w, h) = (inner.film().width() as usize, inner.film().height() as usize);
        PyArray1::from_vec(py, rgb).reshape([h, w, 3])
    }

    fn noise_estimate(&self, py: Python<'_>, background: [f32; 3]) -> Option<f64> {
        let inner = &self.inner;
        py.detach(|| inner.noise_estimate(background))
    }

    /// The film's sums as a (pixels, 4) uint64 array (tile-major; a copy) and the squared
    /// sums (or None): what a distributed run reduces.
    #[allow(clippy::type_complexity)]
    fn film_sums<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyArray2<u64>>, Option<Bound<'py, PyArray1<u64>>>)> {
        let (sums, squares) = self.inner.film().raw();
        let flat: Vec<u64> = sums.iter().flatten().copied().collect();
        let sums = PyArray1::from_vec(py, flat).reshape([sums.len(), 4])?;
        Ok((sums, squares.map(|q| PyArray1::from_slice(py, q))))
    }

    /// Replace the film's members (global ranges) and sums (see `film_sums`).
    #[pyo3(signature = (sums, squares, ranges))]
    fn set_film(&mut self, sums: PyReadonlyArray2<'_, u64>, squares: Option<PyReadonlyArray1<'_, u64>>, ranges: Vec<(u64, u64)>) -> PyResult<()> {
        if sums.shape()[1] != 4 {
            return Err(option_error("film sums must have shape (pixels, 4)".into()));
        }
        if !sums.is_c_contiguous() {
            return Err(option_error("film sums must be C-contiguous".into()));
        }
        let flat = sums.as_slice().map_err(|_| option_error("film sums must be C-contiguous".into()))?;
        let rows = flat.as_chunks::<4>().0;
        let sq = match &squares {
            Some(q) => Some(slice(q, "squared sums")?),
            None => None,
        };
        self.inner.set_film_raw(rows, sq, &ranges).map_err(core_error)
    }

    #[getter]
    fn members(&self) -> u64 {
        self.inner.members()
    }

    #[getter]
    fn member_ranges(&self) -> Vec<(u64, u64)> {
        self.inner.film().member_ranges().into_iter().map(|r| (r.start, r.end)).collect()
    }

    #[getter]
    fn tracks_noise(&self) -> bool {
        self.inner.film().tracks_noise()
    }
}

/// The reference image (the emission-absorption integral PBVR converges to): returns a
/// (height, width, 3) float32 array and a dict of stats. `clip_planes`: (k, 6) float64 rows
/// `point, normal` (the normal points into the kept side); `colour_field`: the name of a
/// field added to the handle that colours the volume, mapped over `colour_range` (default:
/// the density's range); `surfaces`: `pbvr.surfaces.Surface` objects (`surface_arg.rs`).
#[pyfunction]
#[pyo3(signature = (mesh, *, field, density, colour_table, camera, width, height, background, shading, supersample, step, threads, clip_planes=None, colour_field=None, colour_range=None, surfaces=None))]
#[allow(clippy::too_many_arguments)]
fn reference_render<'py>(
    py: Python<'py>,
    mesh: PyRef<'py, MeshHandle>,
    field: &str,
    density: DensityArgs<'py>,
    colour_table: PyReadonlyArray2<'py, f32>,
    camera: CameraArg,
    width: u32,
    height: u32,
    background: [f32; 3],
    shading: bool,
    supersample: u32,
    step: Option<f64>,
    threads: usize,
    clip_planes: Option<PyReadonlyArray2<'py, f64>>,
    colour_field: Option<&str>,
    colour_range: Option<(f64, f64)>,
    surfaces: Option<Bound<'py, PyAny>>,
) -> PyResult<(Bound<'py, PyArray3<f32>>, Bound<'py, PyDict>)> {
    let arrays = mesh.borrow(py, field)?;
    let colour_arrays = colour_field.map(|name| mesh.borrow(py, name)).transpose()?;
    let view = match &colour_arrays {
        Some(c) => {
            let values = slice(&c.values, "colour field")?;
            arrays.mesh()?.with_colour(if c.on_cells { Field::Cell(values) } else { Field::Point(values) }).map_err(core_error)?
        }
        None => arrays.mesh()?,
    };
    let density = density.build()?;
    let (smin, smax) = colour_range.unwrap_or(density.scalar_range());
    let colours = ColourMap { table: rows3(&colour_table, "colour_table")?, smin, smax };
    let mut clip = pbvr_core::ClipRegion::default();
    if let Some(rows) = &clip_planes {
        if rows.ndim() != 2 || rows.shape()[1] != 6 {
            return Err(option_error("clip planes must have shape (k, 6): a point and a normal per row".into()));
        }
        if !rows.is_c_contiguous() {
            return Err(option_error("clip planes must be C-contiguous".into()));
        }
        let flat = rows.as_slice().map_err(|_| option_error("clip planes must be C-contiguous".into()))?;
        for r in flat.as_chunks::<6>().0 {
            clip.planes.push(pbvr_core::Plane::new([r[0], r[1], r[2]], [r[3], r[4], r[5]]).map_err(core_error)?);
        }
    }
    let surfaces = match &surfaces {
        Some(list) => surface_arg::surfaces(list)?,
        None => Vec::new(),
    };
    for s in &surfaces {
        s.check().map_err(core_error)?;
    }
    let opts = pbvr_core::ReferenceOptions {
        width,
        height,
        background,
        shading: self::shading(shading),
        supersample,
        step,
        clip,
        surfaces,
    };
    let cam = Camera::from(camera);
    let image = py
        .detach(|| pbvr_core::with_threads(threads, || pbvr_core::reference_render(&view, &density, &colours, &cam, &opts)))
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
    st.set_item("crossings", image.stats.crossings)?;
    let (w, h) = (image.width as usize, image.height as usize);
    Ok((PyArray1::from_vec(py, image.rgb).reshape([h, w, 3])?, st))
}

/// Unit normals (n, 3) float32 of octahedral codes (zero rows for code 0: no normal).
#[pyfunction]
fn decode_normals<'py>(py: Python<'py>, codes: PyReadonlyArray1<'py, u32>) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let codes = slice(&codes, "normal codes")?;
    let flat: Vec<f32> = codes.iter().flat_map(|&c| pbvr_core::particles::decode_normal(c).unwrap_or([0.0; 3])).collect();
    PyArray1::from_vec(py, flat).reshape([codes.len(), 3])
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<MeshHandle>()?;
    m.add_class::<PyRenderer>()?;
    m.add_function(wrap_pyfunction!(sample, m)?)?;
    m.add_function(wrap_pyfunction!(reuse, m)?)?;
    m.add_function(wrap_pyfunction!(interval_selection, m)?)?;
    m.add_function(wrap_pyfunction!(estimate_particles, m)?)?;
    m.add_function(wrap_pyfunction!(invalid_cells, m)?)?;
    m.add_function(wrap_pyfunction!(reference_render, m)?)?;
    m.add_function(wrap_pyfunction!(camera_framing, m)?)?;
    m.add_function(wrap_pyfunction!(camera_orbit, m)?)?;
    m.add_function(wrap_pyfunction!(pixel_width, m)?)?;
    m.add_function(wrap_pyfunction!(decode_normals, m)?)?;
    m.add_function(wrap_pyfunction!(system::system_info, m)?)?;
    m.add_function(wrap_pyfunction!(surfaces::external_faces, m)?)?;
    m.add_function(wrap_pyfunction!(surfaces::external_face_keys, m)?)?;
    m.add_function(wrap_pyfunction!(surfaces::boundary_surface, m)?)?;
    m.add_function(wrap_pyfunction!(surfaces::face_surface, m)?)?;
    m.add_function(wrap_pyfunction!(surfaces::isosurface, m)?)?;
    m.add_function(wrap_pyfunction!(surfaces::plane_section, m)?)?;
    m.add("BYTES_PER_PARTICLE", pbvr_core::particles::BYTES_PER_PARTICLE)?;
    m.add("MAX_SUBPIXEL", pbvr_core::render::MAX_SUBPIXEL)?;
    m.add("MAX_FOOTPRINT", pbvr_core::render::MAX_FOOTPRINT)?;
    m.add("MEMBER_GROUP", pbvr_core::sampling::MEMBER_GROUP)?;
    Ok(())
}
