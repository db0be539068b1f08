"""The extensions of the formats pbvr reads, and the one dispatch of a file to its reader.

This module sits below the readers: the collections (:mod:`.paraview`) and the pieces of a mesh
(:mod:`.pieces`) read their members through :func:`read_format`, which calls the dispatch that
:mod:`.formats` (above them, importing every reader) registers in :data:`DISPATCH` when it is
imported (``import pbvr`` imports it)."""

from __future__ import annotations

from pathlib import Path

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


#: The dispatch of a file to the reader of its format (:func:`pbvr.io.formats.read_unstructured_format`).
DISPATCH: list = []


def read_format(path, *, tetrahedra: bool = False, time_step: int | None = None):
    """The mesh of one file of the formats in :data:`FORMATS`, by the registered dispatch."""
    if not DISPATCH:  # (never: importing any part of pbvr imports pbvr.io.formats)
        raise RuntimeError("pbvr.io.formats has not registered its dispatch")
    return DISPATCH[0](path, tetrahedra=tetrahedra, time_step=time_step)
