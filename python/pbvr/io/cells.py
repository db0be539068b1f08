"""What the readers share: cell-type tables, node-order permutations, field clean-up, and the
conversion of VTK-style flat cell arrays into a :class:`~pbvr.mesh.Mesh`.

Every reader returns a mesh with a ``skipped`` attribute: ``{type name: count}`` of the cells it
left out because pbvr has no such type (vertices, lines, triangles, quadrilaterals, quadratic
wedges and pyramids, triquadratic hexahedra, polyhedra, ...). Names are meshio's (``"triangle"``,
``"wedge15"``, ``"hexahedron27"``). :func:`pbvr.io.read` turns a non-empty ``skipped`` into one
warning line.

Node orders. pbvr keeps VTK's (docs/CONVENTIONS.md). The permutations below give, for a cell
whose nodes ``c`` are in a format's order, the VTK-ordered cell ``c[perm]``:

- meshio uses VTK's orders except for the linear wedge, where it uses gmsh's (the normal of the
  triangle (0, 1, 2) points into the cell; in VTK it points out of it): ``[0, 2, 1, 3, 5, 4]``.
  pbvr's wedges are oriented like those of VTK files and VTK's documentation (the right-hand
  normal of (0, 1, 2) points away from (3, 4, 5)); VTK's own parametric coordinates take the
  other orientation as positive, so VTK 9's cell-size filter gives these wedges a negative
  volume (all the wedges of the shared test data, VTK's own ``QuadraticWedge.vtu`` included).
- AVS UCD and KVS (which reads AVS UCD without reordering) list the faces the other way round:
  tetrahedra ``[0, 1, 3, 2]`` (the SPX mesh's tetrahedra all have a negative VTK volume as
  written), hexahedra top face first ``[4, 5, 6, 7, 0, 1, 2, 3]``, pyramids apex first
  ``[1, 2, 3, 4, 0]``; prisms already have VTK's orientation (triangle (0, 1, 2) facing out,
  node ``i + 3`` above node ``i``). The quadratic tetrahedron and hexahedron follow from KVS's
  shape functions (see :data:`KVS_TO_VTK`).
- Exodus II lists the hexahedron's vertical mid-edge nodes before the top ones (libMesh's Hex20):
  ``[0..11, 16, 17, 18, 19, 12, 13, 14, 15]``.
"""

from __future__ import annotations

import os

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import FormatError, PbvrError
from ..mesh import CellType, Mesh

#: meshio cell-type name -> pbvr cell type.
MESHIO_TYPES = {
    "tetra": CellType.TETRA,
    "hexahedron": CellType.HEXAHEDRON,
    "wedge": CellType.WEDGE,
    "pyramid": CellType.PYRAMID,
    "tetra10": CellType.QUADRATIC_TETRA,
    "hexahedron20": CellType.QUADRATIC_HEXAHEDRON,
}

#: meshio order -> VTK order, for the types where they differ.
MESHIO_TO_VTK = {CellType.WEDGE: np.array([0, 2, 1, 3, 5, 4])}

#: Exodus II order -> VTK order (applied to meshio's cells read from Exodus files).
EXODUS_TO_VTK = {CellType.QUADRATIC_HEXAHEDRON: np.r_[0:12, 16:20, 12:16]}

#: AVS UCD / KVS order -> VTK order.
KVS_TO_VTK = {
    CellType.TETRA: np.array([0, 1, 3, 2]),
    CellType.HEXAHEDRON: np.array([4, 5, 6, 7, 0, 1, 2, 3]),
    CellType.PYRAMID: np.array([1, 2, 3, 4, 0]),
    # KVS: corners (0, x, z, y) of the unit tetrahedron, then edges 01 02 03 12 23 13.
    CellType.QUADRATIC_TETRA: np.array([0, 1, 3, 2, 4, 9, 6, 5, 7, 8]),
    # KVS: corners like its linear hexahedron, then the top edges, the bottom ones, the vertical.
    CellType.QUADRATIC_HEXAHEDRON: np.r_[4:8, 0:4, 12:16, 8:12, 16:20],
}

#: VTK codes pbvr keeps, and VTK_VOXEL (11), read as a hexahedron.
VTK_KEPT = {int(t): t for t in CellType}
VTK_VOXEL = 11
VOXEL_TO_HEXAHEDRON = np.array([0, 1, 3, 2, 4, 5, 7, 6])

#: VTK code -> the code pbvr reads the cell as (voxels as hexahedra), 0 for the types it skips.
_READ_AS = np.zeros(256, dtype=np.uint8)
for _code in VTK_KEPT:
    _READ_AS[_code] = _code
_READ_AS[VTK_VOXEL] = int(CellType.HEXAHEDRON)

#: Names (meshio's where it has one) of the VTK codes pbvr skips.
VTK_NAMES = {
    0: "empty", 1: "vertex", 2: "poly_vertex", 3: "line", 4: "poly_line", 5: "triangle",
    6: "triangle_strip", 7: "polygon", 8: "pixel", 9: "quad", 15: "penta_prism",
    16: "hexa_prism", 21: "line3", 22: "triangle6", 23: "quad8", 26: "wedge15", 27: "pyramid13",
    28: "quad9", 29: "hexahedron27", 30: "quad6", 31: "wedge12", 32: "wedge18",
    33: "hexahedron24", 34: "triangle7", 35: "line4", 36: "quadratic_polygon",
    37: "pyramid19", 41: "convex_point_set", 42: "polyhedron", 68: "lagrange_curve",
    69: "lagrange_triangle", 70: "lagrange_quadrilateral", 71: "lagrange_tetrahedron",
    72: "lagrange_hexahedron", 73: "lagrange_wedge", 74: "lagrange_pyramid", 75: "bezier_curve",
    76: "bezier_triangle", 77: "bezier_quadrilateral", 78: "bezier_tetrahedron",
    79: "bezier_hexahedron", 80: "bezier_wedge", 81: "bezier_pyramid",
}


def vtk_type_name(code: int) -> str:
    return VTK_NAMES.get(int(code), f"vtk_type_{int(code)}")


def clean_field(arr):
    """A numeric field as pbvr keeps it, or None for a field it cannot use (strings, objects).

    Native byte order; ``(n, 1)`` becomes ``(n,)``; ``(n, a, b, ...)`` becomes ``(n, a*b*...)``;
    booleans become uint8.
    """
    arr = np.asarray(arr)
    if arr.dtype.kind == "b":
        arr = arr.astype(np.uint8)
    if arr.dtype.kind not in "iuf" or arr.ndim == 0:
        return None
    if not arr.dtype.isnative:
        arr = arr.astype(arr.dtype.newbyteorder("="))
    if arr.ndim > 2:
        arr = arr.reshape(arr.shape[0], -1)
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    return np.ascontiguousarray(arr)


def clean_fields(data: dict, rows: int, source: str, kind: str) -> dict:
    """:func:`clean_field` over ``data``, dropping unusable fields; a usable field of the wrong
    length is a :class:`FormatError`."""
    out = {}
    for name, arr in data.items():
        arr = clean_field(arr)
        if arr is None:
            continue
        if arr.shape[0] != rows:
            raise FormatError(f"{source}: {kind} field {name!r} has {arr.shape[0]} rows, expected "
                              f"{rows}")
        out[str(name)] = arr
    return out


def count(skipped: dict, name: str, n: int) -> None:
    if n:
        skipped[name] = skipped.get(name, 0) + int(n)


def mesh_from_vtk(points, types, offsets, connectivity, point_data=None, cell_data=None, *,
                  source: str) -> Mesh:
    """A mesh from VTK's flat arrays (``offsets`` has ``n_cells + 1`` entries, starting at 0).

    Cells of the types pbvr keeps are kept in their order (voxels become hexahedra); the others
    are counted in ``mesh.skipped``. ``cell_data`` rows follow the kept cells.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise FormatError(f"{source}: points must have 3 coordinates, got shape {points.shape}")
    if points.shape[1] == 2:
        points = np.column_stack([points, np.zeros(len(points))])
    types = np.asarray(types).astype(np.int64, copy=False).reshape(-1)
    offsets = np.asarray(offsets).astype(np.int64, copy=False).reshape(-1)
    connectivity = np.asarray(connectivity).astype(np.int64, copy=False).reshape(-1)
    n = types.shape[0]
    if offsets.shape[0] != n + 1:
        raise FormatError(f"{source}: {n} cell types but {offsets.shape[0] - 1} cell offsets")
    if n and (offsets[0] != 0 or np.any(np.diff(offsets) < 0) or offsets[-1] > len(connectivity)):
        raise FormatError(f"{source}: cell offsets are not a non-decreasing run from 0 within the "
                          f"{len(connectivity)} connectivity entries")
    sizes = np.diff(offsets)
    # One lookup per cell: the type pbvr reads it as (voxels as hexahedra), 0 if none.
    if n and 0 <= int(types.min()) and int(types.max()) < 256:
        new_types = _READ_AS[types].astype(np.int64)
    else:
        new_types = np.where(np.isin(types, list(VTK_KEPT) + [VTK_VOXEL]), types, 0)
        new_types[types == VTK_VOXEL] = int(CellType.HEXAHEDRON)
    keep = new_types != 0
    skipped: dict = {}
    if not keep.all():
        codes, counts = np.unique(types[~keep], return_counts=True)
        for code, k in zip(codes, counts):
            count(skipped, vtk_type_name(code), k)
    all_kept = bool(keep.all())
    kept_types = new_types if all_kept else new_types[keep]
    expected = np.zeros(256, dtype=np.int64)
    for t in CellType:
        expected[int(t)] = t.n_nodes
    kept_sizes = sizes if all_kept else sizes[keep]
    wrong = kept_sizes != expected[kept_types]
    if wrong.any():
        i = int(np.flatnonzero(keep)[np.argmax(wrong)])
        name = CellType(int(new_types[i])).name
        raise FormatError(f"{source}: cell {i} ({name}) has {int(sizes[i])} nodes, expected "
                          f"{expected[new_types[i]]} ({int(wrong.sum())} such cells)")
    if all_kept and offsets[-1] == len(connectivity) and not np.any(types == VTK_VOXEL):
        # Every cell kept as it is (the usual case): the arrays as given, no gather.
        new_offsets, new_conn, codes = offsets, connectivity, ()
    else:
        new_offsets = np.concatenate([[0], np.cumsum(kept_sizes)]).astype(np.int64)
        new_conn = np.empty(int(new_offsets[-1]), dtype=np.int64)
        codes = np.unique(types[keep])
    starts = offsets[:-1][keep] if len(codes) else None
    for code in codes:
        sel = np.flatnonzero(types[keep] == code)
        k = int(expected[new_types[keep][sel[0]]])
        block = connectivity[starts[sel][:, None] + np.arange(k)]
        if code == VTK_VOXEL:
            block = block[:, VOXEL_TO_HEXAHEDRON]
        new_conn[new_offsets[sel][:, None] + np.arange(k)] = block
    point_data = clean_fields(point_data or {}, points.shape[0], source, "point")
    cell_data = clean_fields(cell_data or {}, n, source, "cell")
    cell_data = {k: np.ascontiguousarray(v if all_kept else v[keep]) for k, v in cell_data.items()}
    mesh = Mesh(points, kept_types.astype(np.uint8), new_offsets, new_conn, point_data, cell_data,
                source=source)
    mesh.skipped = skipped
    return mesh


def mesh_from_blocks(points, blocks, point_data=None, cell_data=None, *, source: str,
                     skipped=None) -> Mesh:
    """:meth:`Mesh.from_blocks` with ``skipped`` recorded and fields cleaned; ``blocks`` are
    ``(CellType, (m, k) connectivity)`` in VTK order, ``cell_data`` runs over all their cells."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim == 2 and points.shape[1] == 2:
        points = np.column_stack([points, np.zeros(len(points))])
    if points.ndim != 2 or points.shape[1] != 3:
        raise FormatError(f"{source}: points must have 3 coordinates, got shape {points.shape}")
    n_cells = sum(len(conn) for _, conn in blocks)
    mesh = Mesh.from_blocks(points, blocks,
                            clean_fields(point_data or {}, points.shape[0], source, "point"),
                            clean_fields(cell_data or {}, n_cells, source, "cell"), source=source)
    mesh.skipped = dict(skipped or {})
    return mesh


def one_line(e: BaseException, limit: int = 200) -> str:
    """An exception's message on one line, shortened to ``limit`` characters."""
    text = " ".join(str(e).split()) or type(e).__name__
    if len(text) > limit:
        text = text[:limit - 3] + "..."
    return text


def printable(text: str, limit: int = 200) -> str:
    """``text`` stripped, characters that are not printable as ``?``, at most ``limit``
    characters: names read from files go on one line of a message."""
    text = "".join(c if c.isprintable() else "?" for c in str(text).strip())
    return text if len(text) <= limit else text[:limit - 3] + "..."


#: Exceptions a parser raises on malformed input (turned into one-line FormatErrors).
MALFORMED = (ValueError, IndexError, KeyError, OverflowError, TypeError)


def map_file(path: Path):
    """The bytes of ``path`` memory-mapped read-only (``b""`` for an empty file): a reader
    that takes views of them copies only the arrays it keeps, and the pages it never touches
    are never read."""
    import mmap

    with open(path, "rb") as f:
        if os.fstat(f.fileno()).st_size == 0:
            return b""
        return mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)


def read_guarded(path, parse, kind: str, errors: tuple = (), *, mapped: bool = False):
    """Read ``path`` and ``parse(path, data)`` it, turning every failure of a malformed or
    unreadable file into one :class:`FormatError` line that names the file and the format.
    With ``mapped``, ``data`` is the file memory-mapped (:func:`map_file`), not read."""
    path = Path(path)
    try:
        data = map_file(path) if mapped else path.read_bytes()
    except OSError as e:
        raise FormatError(f"{path}: cannot read ({e.strerror})") from None
    try:
        return parse(path, data)
    except PbvrError:
        raise
    except ET.ParseError as e:
        raise FormatError(f"{path}: not well-formed XML ({one_line(e)})") from None
    except MALFORMED + tuple(errors) as e:
        raise FormatError(f"{path}: malformed {kind} file ({one_line(e)})") from None


def vtk_xml_root(path: Path, kinds: tuple, data: bytes | None = None) -> tuple:
    """``(root, body)`` of a VTK XML file: its ``<VTKFile>`` and the element named by its
    ``type``, which must be one of ``kinds``; ``data`` is the XML (default: the file read);
    a one-line :class:`FormatError` otherwise."""
    if data is None:
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise FormatError(f"{path}: no such file") from None
        except OSError as e:
            raise FormatError(f"{path}: cannot read ({e.strerror or e})") from None
    try:
        root = ET.fromstring(data)
    except ET.ParseError as e:
        raise FormatError(f"{path}: not well-formed XML ({one_line(e)})") from None
    except (ValueError, RecursionError) as e:
        raise FormatError(f"{path}: not readable XML ({one_line(e)})") from None
    if root.tag != "VTKFile":
        raise FormatError(f"{path}: not a VTK XML file (root element <{root.tag[:40]}>)")
    kind = root.get("type")
    if kind not in kinds:
        raise FormatError(f"{path}: VTK XML type {str(kind)[:40]!r} is not a "
                          f"{' / '.join(kinds)} file")
    body = root.find(kind)
    if body is None:
        raise FormatError(f"{path}: no <{kind}> element")
    return root, body


def vtk_xml_body(path: Path, kinds: tuple):
    """The element of a small VTK XML file (a ``.pvtu``, ``.pvd``, ``.vtm``) named by its
    ``type``, which must be one of ``kinds`` (:func:`vtk_xml_root`)."""
    return vtk_xml_root(path, kinds)[1]
