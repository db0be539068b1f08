"""Meshes from meshio and pyvista objects, and the formats pbvr reads through meshio.

:func:`read_meshio` reads gmsh ``.msh``, XDMF ``.xdmf``/``.xmf`` and Abaqus ``.inp`` files for
:func:`pbvr.io.read` (XDMF with HDF5 data needs ``h5py``: ``pip install pbvr[cgns]``), and Exodus
II when asked by name (``pbvr.io.read`` reads Exodus with its own :mod:`.exodus`). Any failure
of meshio on a bad file becomes a one-line :class:`~pbvr.errors.FormatError`; meshio's own
warnings become :class:`~pbvr.PbvrWarning` lines.

:func:`from_meshio` keeps the cell blocks of the types pbvr has (tetra, hexahedron, wedge,
pyramid, tetra10, hexahedron20), converts meshio's wedge order to VTK's, pads 2-D points with
z = 0, and counts the other blocks in ``mesh.skipped``. Point data is kept; cell data (one array
per block in meshio) is joined over the kept blocks, and a cell field missing from any kept block
is dropped.

:func:`from_pyvista` converts a ``pyvista.UnstructuredGrid`` (or any pyvista dataset that casts
to one); pyvista is imported only there. A pyvista dataset is a VTK object, converted by
:func:`pbvr.io.vtk_io.from_vtk` (polyhedra split, multiblocks appended).
"""

from __future__ import annotations

import contextlib
import io
import warnings
from pathlib import Path

import numpy as np

from ..errors import PbvrWarning, FormatError, PbvrError
from ..mesh import Mesh
from .cells import (EXODUS_TO_VTK, MESHIO_TO_VTK, MESHIO_TYPES, count, mesh_from_blocks,
                    mesh_from_vtk, one_line)

#: File extension -> meshio format name, for the formats pbvr reads through meshio.
MESHIO_FORMATS = {".msh": "gmsh", ".xdmf": "xdmf", ".xmf": "xdmf", ".inp": "abaqus",
                  ".e": "exodus", ".exo": "exodus", ".ex2": "exodus"}

#: Optional packages some meshio readers import, and what needs them.
_OPTIONAL = {"netCDF4": "Exodus II files", "h5py": "XDMF files with HDF5 data"}


def _warn(message: str, stacklevel: int = 3) -> None:
    warnings.warn(message, PbvrWarning, stacklevel=stacklevel)


def warn_skipped(mesh: Mesh, stacklevel: int = 3) -> None:
    """One warning line for the cells a reader skipped (``mesh.skipped``), if any."""
    skipped = getattr(mesh, "skipped", None)
    if skipped:
        kinds = ", ".join(f"{n} {name}" for name, n in sorted(skipped.items()))
        _warn(f"{mesh.source}: skipped {sum(skipped.values())} cells of types pbvr does not "
              f"read ({kinds})", stacklevel)


def _convert(m, source: str, orders: dict) -> Mesh:
    points = np.asarray(m.points)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise FormatError(f"{source}: points must have 2 or 3 coordinates, got shape "
                          f"{points.shape}")
    blocks, kept, skipped = [], [], {}
    for i, block in enumerate(m.cells):
        ctype = MESHIO_TYPES.get(block.type)
        data = np.asarray(block.data)
        if ctype is None:
            count(skipped, block.type, len(data))
            continue
        if data.ndim != 2 or data.shape[1] != ctype.n_nodes:
            raise FormatError(f"{source}: {block.type} block {i} has shape {data.shape}")
        perm = orders.get(ctype)
        blocks.append((ctype, data if perm is None else data[:, perm]))
        kept.append(i)
    cell_data = {}
    for name, per_block in (m.cell_data or {}).items():
        try:
            arrays = [np.asarray(per_block[i]) for i in kept]
        except (IndexError, TypeError):
            continue
        if all(a.ndim >= 1 and a.shape[0] == len(b[1]) for a, b in zip(arrays, blocks)) and \
                len({a.shape[1:] for a in arrays}) <= 1 and arrays:
            cell_data[name] = np.concatenate(arrays)
    point_data = {k: v for k, v in (m.point_data or {}).items()
                  if np.ndim(v) >= 1 and np.shape(v)[0] == len(points)}
    return mesh_from_blocks(points, blocks, point_data, cell_data, source=source,
                            skipped=skipped)


def from_meshio(m, source: str = "<meshio mesh>") -> Mesh:
    """A :class:`~pbvr.mesh.Mesh` from a ``meshio.Mesh`` (node orders converted to VTK's).

    Cells of other types are counted in ``mesh.skipped`` and reported in one warning.
    """
    mesh = _convert(m, source, MESHIO_TO_VTK)
    warn_skipped(mesh)
    return mesh


def _patch_meshio(meshio) -> None:
    """Give meshio 5.3 the topological dimension of the cell types its readers produce but its
    ``topological_dimension`` table lacks (``wedge15``, ``pyramid13``, ...); without it any file
    holding such a cell fails to read."""
    try:
        table = meshio._mesh.topological_dimension
        names = set(meshio._vtk_common.vtk_to_meshio_type.values())
        names |= set(meshio.gmsh.common._gmsh_to_meshio_type.values())
    except AttributeError:
        return
    for name in names:
        if name not in table and isinstance(name, str):
            base = name.rstrip("0123456789")
            table[name] = {"vertex": 0, "line": 1, "triangle": 2, "quad": 2,
                           "polygon": 2}.get(base, 3)



@contextlib.contextmanager
def captured_output():
    """What meshio prints and warns while reading (it reports bad files so, and may exit),
    gathered in a ``StringIO`` for pbvr's one line instead of the terminal."""
    captured = io.StringIO()
    with contextlib.redirect_stdout(captured), contextlib.redirect_stderr(captured), \
            warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield captured


def read_meshio(path, file_format: str | None = None) -> Mesh:
    """Read ``path`` with meshio (``file_format`` defaults to the one of its extension)."""
    path = Path(path)
    fmt = file_format or MESHIO_FORMATS.get(path.suffix.lower())
    try:
        import meshio
    except ImportError:
        raise FormatError(f"{path}: reading this format needs meshio (pip install meshio)") \
            from None
    if fmt == "exodus":
        try:
            import netCDF4  # noqa: F401
        except ImportError:
            raise FormatError(f"{path}: reading Exodus II files needs the netCDF4 package "
                              f"(pip install netCDF4)") from None
    _patch_meshio(meshio)
    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    try:
        with captured_output() as captured:
            m = meshio.read(path, file_format=fmt)
    except ModuleNotFoundError as e:
        need = f" ({_OPTIONAL[e.name]})" if e.name in _OPTIONAL else ""
        raise FormatError(f"{path}: reading this file needs the {e.name} package{need} "
                          f"(pip install {e.name})") from None
    except SystemExit:  # meshio exits when no reader accepts the file
        message = " ".join(captured.getvalue().split())[-200:] or "not readable"
        raise FormatError(f"{path}: cannot read as {fmt} ({message})") from None
    except RecursionError:
        raise FormatError(f"{path}: cannot read as {fmt}: nesting too deep") from None
    except Exception as e:  # meshio raises anything on a bad file
        what = type(e).__name__
        raise FormatError(f"{path}: cannot read as {fmt} ({what}: {one_line(e)})") from None
    for line in captured.getvalue().splitlines():
        line = " ".join(line.split())
        # Exodus time steps are read by pbvr.io.exodus, not skipped.
        if line and not (fmt == "exodus" and "Skipping some time data" in line):
            _warn(f"{path}: meshio: {line[:200]}", stacklevel=3)
    orders = dict(MESHIO_TO_VTK)
    if fmt == "exodus":
        orders.update(EXODUS_TO_VTK)
    try:
        return _convert(m, str(path), orders)
    except PbvrError:
        raise
    except (ValueError, IndexError, TypeError, KeyError, AttributeError) as e:
        raise FormatError(f"{path}: cannot read as {fmt} ({one_line(e)})") from None


def from_pyvista(grid, source: str = "<pyvista grid>") -> Mesh:
    """A :class:`~pbvr.mesh.Mesh` from a ``pyvista.UnstructuredGrid`` (or a dataset that casts
    to one): ``points``, ``celltypes``, ``offset``/``cell_connectivity`` (or the legacy
    ``cells`` array), ``point_data`` and ``cell_data``. VTK node orders are kept; voxels become
    hexahedra; cells of other types are counted in ``mesh.skipped`` and reported in one warning.
    """
    try:
        import pyvista
    except ImportError:
        raise FormatError("from_pyvista needs pyvista (pip install pyvista)") from None
    try:
        import vtk
    except ImportError:
        vtk = None
    if vtk is not None and isinstance(grid, vtk.vtkDataObject):
        # A pyvista dataset is a VTK object: read as one (polyhedra split, multiblocks).
        from .vtk_io import from_vtk
        mesh = from_vtk(grid, source)
        warn_skipped(mesh)
        return mesh
    if not isinstance(grid, pyvista.UnstructuredGrid):
        if not hasattr(grid, "cast_to_unstructured_grid"):
            raise FormatError(f"{source}: not a pyvista dataset ({type(grid).__name__})")
        grid = grid.cast_to_unstructured_grid()
    types = np.asarray(grid.celltypes, dtype=np.int64)
    offsets = None
    for name in ("cell_offsets", "offset", "offsets"):  # pyvista's names over its versions
        if name in dir(type(grid)):
            offsets = getattr(grid, name)
            break
    conn = getattr(grid, "cell_connectivity", None)
    if offsets is not None and conn is not None and len(offsets) == len(types) + 1:
        offsets, conn = np.asarray(offsets, np.int64), np.asarray(conn, np.int64)
    else:
        flat = np.asarray(grid.cells, np.int64)
        sizes, pos = [], 0
        for _ in range(len(types)):
            sizes.append(int(flat[pos]))
            pos += sizes[-1] + 1
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        starts = offsets[:-1] + np.arange(1, len(types) + 1)
        conn = flat[np.repeat(starts - offsets[:-1], sizes) + np.arange(int(offsets[-1]))]
    point_data = {name: np.asarray(grid.point_data[name]) for name in grid.point_data.keys()}
    cell_data = {name: np.asarray(grid.cell_data[name]) for name in grid.cell_data.keys()}
    mesh = mesh_from_vtk(np.asarray(grid.points), types, offsets, conn, point_data, cell_data,
                         source=source)
    warn_skipped(mesh)
    return mesh
