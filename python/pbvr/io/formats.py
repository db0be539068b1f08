"""The file formats pbvr reads and the reader of each (by extension): the one dispatch that
single files (:func:`pbvr.io.read`) and the pieces of a mesh (:mod:`.pieces`) share."""

from __future__ import annotations

import threading
from pathlib import Path

from ..errors import FormatError
from ..mesh import Mesh
from .avs_ucd import read_avs_ucd, sniff
from .kvsml import read_kvsml
from .meshio_io import read_meshio
from .vtk_legacy import read_vtk_legacy
from .vts import read_vts
from .vtu import read_vtu

# The tables of extensions (in .extensions, below the readers), re-exported.
from .extensions import (COLLECTION_EXTENSIONS, DISPATCH, EXODUS_EXTENSIONS,  # noqa: E402,F401
                         FORMATS, PLOT3D_GRID_EXTENSIONS, STRUCTURED_EXTENSIONS,
                         TIME_STEP_EXTENSIONS, is_openfoam_case)


def takes_time_step(path) -> bool:
    """Whether ``path`` is of a format with time steps."""
    from .openfoam import processor_directories
    return Path(path).suffix.lower() in TIME_STEP_EXTENSIONS or is_openfoam_case(path) or \
        bool(processor_directories(path))


def time_steps(path) -> list:
    """The times of the steps stored in ``path`` (a format of :func:`takes_time_step`; an
    empty list for a file without steps or of another format)."""
    path = Path(path)
    ext = path.suffix.lower()
    from .openfoam import decomposed_times, processor_directories
    if processor_directories(path):
        return decomposed_times(path)
    if is_openfoam_case(path):
        from .openfoam import foam_times
        return [t for t, _ in foam_times(path)]
    if ext in EXODUS_EXTENSIONS:
        from .exodus import time_steps as exodus_times
        return [float(t) for t in exodus_times(path)]
    if ext == ".pvd":
        from .paraview import pvd_times
        return pvd_times(path)
    if ext == ".cgns":
        from .cgns import cgns_times
        return cgns_times(path)
    if ext in (".xdmf", ".xmf"):
        from .xdmf import xdmf_times
        return xdmf_times(path)
    return []


def supported() -> str:
    """The extensions pbvr reads, grouped by format (for error messages)."""
    groups: dict = {}
    for ext, name in FORMATS.items():
        groups.setdefault(name, []).append(ext)
    parts = [f"{' '.join(exts)} ({name})" for name, exts in groups.items()]
    from .vtk_io import VTK_READERS
    return ", ".join(parts + [" ".join(PLOT3D_GRID_EXTENSIONS) + " (PLOT3D grid)",
                              " ".join(VTK_READERS) + " (through VTK, if installed)"])


def _read_inp(path: Path) -> Mesh:
    kind = sniff(path)
    if kind == "avs":
        return read_avs_ucd(path)
    if kind == "abaqus":
        return read_meshio(path, "abaqus")
    raise FormatError(f"{path}: neither an AVS UCD file (a line of 5 integers after '#' comments) "
                      f"nor an Abaqus input file ('*' keywords)")


#: The files being read by this thread, outermost first: a collection (``.pvd``, ``.vtm``,
#: ``.pvtu``) that names itself, or two that name each other, would otherwise be read until
#: the interpreter's recursion limit.
_READING = threading.local()
#: Collections nested in one another beyond which reading stops.
MAX_NESTING = 32


def read_unstructured_format(path: Path, *, tetrahedra: bool = False,
                             time_step: int | None = None) -> Mesh:
    """The reader of one file of the formats in :data:`FORMATS`, chosen by its extension (the
    one dispatch that single files and pieces share). A file that is being read already
    further out (a cycle of collections) is a :class:`FormatError` naming the cycle."""
    path = Path(path)
    stack = getattr(_READING, "stack", None)
    if stack is None:
        stack = _READING.stack = []
    try:
        key = path.resolve()
    except (OSError, RuntimeError):
        key = path.absolute()
    if key in (k for k, _ in stack) or len(stack) >= MAX_NESTING:
        chain = " -> ".join(str(p) for _, p in stack) + f" -> {path}"
        what = "a cycle of collections" if key in (k for k, _ in stack) else \
            f"collections nested more than {MAX_NESTING} deep"
        raise FormatError(f"{what} ({chain})")
    if path.exists() and not path.is_file() and not path.is_dir():
        raise FormatError(f"{path}: not a regular file (a pipe, socket or device)")
    stack.append((key, path))
    try:
        return _read_format(path, tetrahedra=tetrahedra, time_step=time_step)
    finally:
        stack.pop()


def _read_format(path: Path, *, tetrahedra: bool, time_step: int | None) -> Mesh:
    ext = path.suffix.lower()
    if ext == ".vtu":
        return read_vtu(path)
    if ext == ".vts":
        return read_vts(path, tetrahedra=tetrahedra)
    if ext == ".vtk":
        return read_vtk_legacy(path, tetrahedra=tetrahedra)
    if ext == ".kvsml":
        return read_kvsml(path)
    if ext in (".inp", ".ucd"):
        return _read_inp(path)
    if ext in EXODUS_EXTENSIONS:
        from .exodus import read_exodus
        return read_exodus(path, time_step)
    if ext == ".pvd":
        from .paraview import read_pvd
        return read_pvd(path, time_step, tetrahedra=tetrahedra)
    if ext == ".vtm":
        from .paraview import read_vtm
        return read_vtm(path, tetrahedra=tetrahedra)
    if ext == ".cgns":
        from .cgns import read_cgns
        return read_cgns(path, time_step, tetrahedra=tetrahedra)
    if ext in (".xdmf", ".xmf"):
        from .xdmf import read_xdmf
        return read_xdmf(path, time_step, tetrahedra=tetrahedra)
    if ext == ".foam":
        from .openfoam import case_directory, processor_directories, read_openfoam
        case = case_directory(path)
        if not (case / "constant" / "polyMesh").is_dir() and processor_directories(case):
            from .pieces import read_decomposed
            return read_decomposed(path, time_step)
        return read_openfoam(path, time_step)
    if ext == ".pvtu":
        from .pieces import read_multi
        return read_multi(path)
    return read_meshio(path)


# Collections and pieces read their members through this dispatch (.extensions.read_format).
DISPATCH.append(read_unstructured_format)
