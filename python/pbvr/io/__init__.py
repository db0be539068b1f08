"""File readers. :func:`read` picks one by the file's extension."""

from __future__ import annotations

from pathlib import Path

from ..errors import FormatError
from ..mesh import Mesh
from .plot3d import read_plot3d

PLOT3D_GRID_EXTENSIONS = (".xyz", ".bin", ".x", ".g", ".p3d")


def read(path, *, q=None, tetrahedra: bool = False) -> Mesh:
    """Read the mesh in ``path``.

    PLOT3D grids (``.xyz .bin .x .g .p3d``) take their Q solution from ``q`` or, when ``q`` is
    not given, from the sibling file named like the grid with ``xyz`` replaced by ``q``
    (``bluntfinxyz.bin`` -> ``bluntfinq.bin``) if it exists.
    """
    path = Path(path)
    if not path.exists():
        raise FormatError(f"{path}: no such file")
    if path.is_dir():
        raise FormatError(f"{path}: is a directory, not a mesh file")
    ext = path.suffix.lower()
    if ext not in PLOT3D_GRID_EXTENSIONS:
        raise FormatError(f"{path}: unknown file type {ext or '(no extension)'!r}; supported: "
                          + ", ".join(PLOT3D_GRID_EXTENSIONS) + " (PLOT3D grid)")
    if q is None and "xyz" in path.name:
        sibling = path.with_name(path.name.replace("xyz", "q"))
        if sibling.is_file():
            q = sibling
    return read_plot3d(path, q, tetrahedra=tetrahedra)
