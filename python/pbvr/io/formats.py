"""The file formats pbvr reads and the reader of each (by extension): the one dispatch that
single files (:func:`pbvr.io.read`) and the pieces of a mesh (:mod:`.pieces`) share."""

from __future__ import annotations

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
    ".e": "Exodus II", ".exo": "Exodus II", ".ex2": "Exodus II", ".inp": "AVS UCD / Abaqus",
    ".ucd": "AVS UCD / Abaqus", ".kvsml": "KVSML", ".pvtu": "VTK XML pieces",
}

def supported() -> str:
    """The extensions pbvr reads, grouped by format (for error messages)."""
    groups: dict = {}
    for ext, name in FORMATS.items():
        groups.setdefault(name, []).append(ext)
    parts = [f"{' '.join(exts)} ({name})" for name, exts in groups.items()]
    return ", ".join(parts + [" ".join(PLOT3D_GRID_EXTENSIONS) + " (PLOT3D grid)"])


def _read_inp(path: Path) -> Mesh:
    kind = sniff(path)
    if kind == "avs":
        return read_avs_ucd(path)
    if kind == "abaqus":
        return read_meshio(path, "abaqus")
    raise FormatError(f"{path}: neither an AVS UCD file (a line of 5 integers after '#' comments) "
                      f"nor an Abaqus input file ('*' keywords)")


def read_unstructured_format(path: Path, *, tetrahedra: bool = False,
                             time_step: int | None = None) -> Mesh:
    """The reader of one file of the formats in :data:`FORMATS`, chosen by its extension (the
    one dispatch that single files and pieces share)."""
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
    mesh = read_meshio(path)
    if ext in (".e", ".exo", ".ex2"):
        from .exodus import select_time_step
        mesh = select_time_step(mesh, path, -1 if time_step is None else int(time_step))
    return mesh
