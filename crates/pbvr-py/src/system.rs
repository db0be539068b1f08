//! The machine as the core sees it: SIMD path, CPU features, cache sizes, threads.

use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A dict: `simd` (the path taken), `simd_requested` (PBVR_SIMD or None), `simd_note` (why
/// the path is not the one requested, or None), `simd_supported` (narrowest first),
/// `features`, `caches` (`l1d`, `l2`, `l3` bytes and their `source`), `l2_budget` (the L2
/// size the derived sizes use), `sizes` (those sizes), `threads`, `arch`.
#[pyfunction]
pub(crate) fn system_info(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let s = pbvr_core::machine::system();
    let d = PyDict::new(py);
    d.set_item("simd", s.simd.level.name())?;
    d.set_item("simd_requested", s.simd.requested)?;
    d.set_item("simd_note", s.simd.note)?;
    d.set_item("simd_supported", s.supported.iter().map(|l| l.name()).collect::<Vec<_>>())?;
    d.set_item("features", s.features)?;
    let c = PyDict::new(py);
    c.set_item("l1d", s.caches.l1d)?;
    c.set_item("l2", s.caches.l2)?;
    c.set_item("l3", s.caches.l3)?;
    c.set_item("source", s.caches.source)?;
    d.set_item("caches", c)?;
    d.set_item("l2_budget", s.l2_budget)?;
    let z = PyDict::new(py);
    for (name, value) in s.sizes {
        z.set_item(name, value)?;
    }
    d.set_item("sizes", z)?;
    d.set_item("threads", s.threads)?;
    d.set_item("arch", s.arch)?;
    Ok(d)
}
