"""VTK XML structured-grid reader (``.vts``), and the conversion of any structured VTK grid
(this one and the legacy ``STRUCTURED_GRID``, ``STRUCTURED_POINTS`` and ``RECTILINEAR_GRID``
datasets of :mod:`.vtk_legacy`) into hexahedra.

A ``<StructuredGrid>`` has a ``WholeExtent`` and pieces, each with an ``Extent``
``"i0 i1 j0 j1 k0 k1"`` of ``ni x nj x nk`` points (``ni = i1 - i0 + 1``), a ``<Points>``
DataArray of 3 components and ``<PointData>`` / ``<CellData>`` arrays. Data arrays are decoded
as in :mod:`.vtu` (ascii, base64, appended raw or base64, zlib or LZMA compression, ``UInt32`` or
``UInt64`` headers). Several pieces become blocks of one mesh (a point on two pieces' common face
is listed by both).

Points and cells are numbered as VTK does, i fastest (:mod:`.structured`): point ``(i, j, k)`` is
``i + ni*(j + nj*k)`` and cell data rows run over the ``(ni-1)(nj-1)(nk-1)`` hexahedra in the
same order. A block whose first nondegenerate cell has a negative volume is left-handed and its
hexahedra get the mirrored node order, like a PLOT3D block's (:mod:`.plot3d`). With
``tetrahedra=True`` every hexahedron is split into six tetrahedra
(:func:`~pbvr.io.structured.split_hexahedra_to_tetrahedra`). A grid with a dimension of one point
(a 2-D slab) has no 3-D cells and is a :class:`~pbvr.errors.FormatError`.

The mesh gets a ``metadata`` dict: ``dims`` (list of (ni, nj, nk), one per piece) and
``left_handed`` (per piece).
"""

from __future__ import annotations

import binascii
import lzma
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..mesh import CellType, Mesh
from .cells import mesh_from_blocks, read_guarded
from .plot3d import structured_hexahedra_of
from .structured import split_hexahedra_to_tetrahedra
from .vtk_xml import DataArrays, read_attributes, components, split_appended


def check_dims(path, dims) -> tuple[int, int, int]:
    """``dims`` as three ints of at least 2 points each, or a :class:`FormatError`."""
    dims = tuple(int(d) for d in dims)
    if len(dims) != 3 or min(dims) < 1:
        raise FormatError(f"{path}: bad structured grid dimensions {dims}")
    if min(dims) < 2:
        raise FormatError(f"{path}: a structured grid of {'x'.join(map(str, dims))} points is not "
                          f"3-D (each dimension needs at least 2 points), so it has no cells to "
                          f"render")
    return dims


def structured_mesh(path, blocks, *, tetrahedra: bool = False) -> Mesh:
    """A mesh of hexahedra (or tetrahedra) from structured blocks.

    ``blocks`` are ``(dims, points, point_data, cell_data)``: ``dims`` checked by
    :func:`check_dims`, ``points`` ``(ni*nj*nk, 3)`` i fastest, and field dicts with rows per point
    and per cell of the block. Fields present in every block with the same shape are kept.
    """
    path = Path(path)
    points, conns, pfs, cfs, dims_list, left_handed, base = [], [], [], [], [], [], 0
    for dims, pts, pf, cf in blocks:
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        if len(pts) != dims[0] * dims[1] * dims[2]:
            raise FormatError(f"{path}: {len(pts)} points for a structured grid of "
                              f"{'x'.join(map(str, dims))} points")
        conn, left = structured_hexahedra_of(pts, None, dims)
        points.append(pts)
        conns.append(conn + base)
        pfs.append(pf)
        cfs.append(cf)
        dims_list.append(dims)
        left_handed.append(left)
        base += len(pts)

    def joined(fields):
        first = fields[0]
        return {k: np.concatenate([np.asarray(f[k]) for f in fields]) for k in first
                if all(k in f and np.shape(f[k])[1:] == np.shape(first[k])[1:] for f in fields)}

    mesh = mesh_from_blocks(np.concatenate(points),
                            [(CellType.HEXAHEDRON, np.concatenate(conns))],
                            joined(pfs), joined(cfs), source=str(path))
    mesh.metadata = {"dims": dims_list, "left_handed": left_handed}
    if not tetrahedra:
        return mesh
    from .joining import adopt_global_ids  # the ids name hexahedra; adopt them before splitting
    out = split_hexahedra_to_tetrahedra(adopt_global_ids(mesh))
    out.skipped = dict(mesh.skipped)
    return out


def read_vts(path, *, tetrahedra: bool = False) -> Mesh:
    """Read a VTK XML ``StructuredGrid`` file into hexahedra (tetrahedra with
    ``tetrahedra=True``)."""
    return read_guarded(path, lambda p, d: _read(p, d, tetrahedra), "VTK XML",
                        errors=(binascii.Error, zlib.error, lzma.LZMAError, EOFError,
                                UnicodeError))


def _extent(path: Path, text, what: str) -> tuple[int, int, int]:
    words = (text or "").split()
    try:
        ext = [int(w) for w in words]
    except ValueError:
        ext = []
    if len(ext) != 6 or any(ext[2 * a + 1] < ext[2 * a] for a in range(3)):
        raise FormatError(f"{path}: bad {what} {text!r} (expected 'i0 i1 j0 j1 k0 k1')")
    return tuple(ext[2 * a + 1] - ext[2 * a] + 1 for a in range(3))


def _read(path: Path, data: bytes, tetrahedra: bool) -> Mesh:
    xml, appended, appended_base64 = split_appended(path, data)
    root = ET.fromstring(xml)
    if root.tag != "VTKFile":
        raise FormatError(f"{path}: not a VTK XML file (root element <{root.tag[:40]}>)")
    if root.get("type") != "StructuredGrid":
        raise FormatError(f"{path}: VTK XML type {root.get('type')!r} is not a StructuredGrid")
    arrays = DataArrays(path, root, appended, appended_base64)
    grid = root.find("StructuredGrid")
    if grid is None:
        raise FormatError(f"{path}: no <StructuredGrid> element")
    pieces = grid.findall("Piece")
    if not pieces:
        raise FormatError(f"{path}: no <Piece> element")
    if grid.get("WholeExtent") is not None:
        _extent(path, grid.get("WholeExtent"), "WholeExtent")
    blocks = []
    for p, piece in enumerate(pieces):
        ext = piece.get("Extent")
        if ext is None:
            if len(pieces) > 1 or grid.get("WholeExtent") is None:
                raise FormatError(f"{path}: piece {p} has no Extent")
            ext = grid.get("WholeExtent")
        dims = check_dims(path, _extent(path, ext, f"Extent of piece {p}"))
        npts = dims[0] * dims[1] * dims[2]
        ncells = (dims[0] - 1) * (dims[1] - 1) * (dims[2] - 1)
        if not arrays.compressor and npts > len(data):
            raise FormatError(f"{path}: piece {p}: implausible extent {ext!r} ({npts} points) "
                              f"for a {len(data)}-byte file")
        pts_elem = piece.find("Points")
        elem = None if pts_elem is None else pts_elem.find("DataArray")
        if elem is None:
            raise FormatError(f"{path}: piece {p} has no <Points>")
        comps = components(arrays, elem, "Points")
        if comps != 3:
            raise FormatError(f"{path}: points have {comps} components, expected 3")
        pts = arrays.read(elem, 3 * npts, "Points")
        if pts is None:
            raise FormatError(f"{path}: points of type {elem.get('type')!r}")
        pf, cf = [], []
        read_attributes(arrays, piece.find("PointData"), npts, "point", pf)
        read_attributes(arrays, piece.find("CellData"), ncells, "cell", cf)
        blocks.append((dims, pts.reshape(npts, 3), dict(pf), dict(cf)))
    return structured_mesh(path, blocks, tetrahedra=tetrahedra)
