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

PLOT3D_GRID_EXTENSIONS = (".xyz", ".bin", ".x", ".g", ".p3d")

#: Extension -> format name, for the formats other than PLOT3D.
FORMATS = {
    ".vtu": "VTK XML", ".vts": "VTK XML structured grid", ".vtk": "legacy VTK", ".msh": "gmsh",
    ".xdmf": "XDMF", ".xmf": "XDMF",
    ".e": "Exodus II", ".exo": "Exodus II", ".ex2": "Exodus II", ".exii": "Exodus II",
    ".gen": "Exodus II", ".inp": "AVS UCD / Abaqus",
    ".ucd": "AVS UCD / Abaqus", ".kvsml": "KVSML", ".pvtu": "VTK XML pieces",
    ".pvd": "ParaView collection", ".vtm": "VTK multiblock", ".cgns": "CGNS (HDF5 or ADF)",
    ".foam": "OpenFOAM case",
}

#: Exodus II extensions.
EXODUS_EXTENSIONS = (".e", ".exo", ".ex2", ".exii", ".gen")

#: Formats that store time steps (``time_step`` picks one; an OpenFOAM case directory too).
TIME_STEP_EXTENSIONS = EXODUS_EXTENSIONS + (".pvd", ".foam", ".cgns", ".xdmf", ".xmf")

#: Files that name other files or a case (not pieces of a directory of mesh files).
COLLECTION_EXTENSIONS = (".pvtu", ".pvd", ".vtm", ".foam")

#: Formats whose structured grids ``tetrahedra=True`` splits.
STRUCTURED_EXTENSIONS = (".vts", ".vtk", ".vtm", ".cgns", ".xdmf", ".xmf")


def is_openfoam_case(path) -> bool:
    """Whether ``path`` is an OpenFOAM case: a ``.foam`` file, or a directory holding
    ``constant/polyMesh``."""
    path = Path(path)
    if path.suffix.lower() == ".foam":
        return True
    return path.is_dir() and (path / "constant" / "polyMesh").is_dir()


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
        from .openfoam import read_openfoam
        return read_openfoam(path, time_step)
    if ext == ".pvtu":
        from .pieces import read_multi
        return read_multi(path)
    return read_meshio(path)
