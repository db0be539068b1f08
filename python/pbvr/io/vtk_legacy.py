"""Legacy VTK reader (``.vtk``): ``DATASET UNSTRUCTURED_GRID``, ASCII or BINARY (big-endian),
file versions up to 4.2 (``CELLS n size`` with a count before each cell) and 5.x (``CELLS``
followed by ``OFFSETS`` and ``CONNECTIVITY`` arrays).

The structured datasets become hexahedra like a ``.vts`` file's (:mod:`.vts`: points i fastest,
cell data in VTK's cell order, left-handed grids mirrored, ``tetrahedra=True`` splits them):
``STRUCTURED_GRID`` (``DIMENSIONS nx ny nz`` and ``POINTS``), ``RECTILINEAR_GRID``
(``DIMENSIONS`` and ``X_COORDINATES`` / ``Y_COORDINATES`` / ``Z_COORDINATES``) and
``STRUCTURED_POINTS`` (``DIMENSIONS``, ``ORIGIN`` and ``SPACING`` or ``ASPECT_RATIO``).

Read: ``POINTS``, the cells, ``CELL_TYPES``, and in ``POINT_DATA`` / ``CELL_DATA`` the
``SCALARS`` (with their ``LOOKUP_TABLE`` line), ``COLOR_SCALARS``, ``VECTORS``, ``NORMALS``,
``TENSORS``, ``TENSORS6``, ``TEXTURE_COORDINATES``, ``GLOBAL_IDS``, ``PEDIGREE_IDS`` and
``FIELD`` arrays. ``METADATA`` blocks, lookup tables and dataset-level ``FIELD`` data are skipped.
Names are decoded like VTK does (``Nodal%20Stress`` -> ``Nodal Stress``). The binary data of the
last array need not end in a newline.

meshio 5.3 does not read this layout when the file lacks that last newline (the pyvista copies of
``CylinderLinear.vtk`` and ``CylinderQuadratic.vtk`` do), so pbvr reads legacy VTK itself.
"""

from __future__ import annotations

from pathlib import Path
from urllib.parse import unquote

import numpy as np

from ..errors import FormatError, OptionError
from ..mesh import Mesh
from .cells import mesh_from_vtk, read_guarded
from .vts import check_dims, structured_mesh

_DTYPES = {
    "bit": None, "unsigned_char": "u1", "char": "i1", "unsigned_short": "u2", "short": "i2",
    "unsigned_int": "u4", "int": "i4", "unsigned_long": "u8", "long": "i8", "float": "f4",
    "double": "f8", "vtkidtype": "i4", "vtktypeint8": "i1", "vtktypeuint8": "u1",
    "vtktypeint16": "i2", "vtktypeuint16": "u2", "vtktypeint32": "i4", "vtktypeuint32": "u4",
    "vtktypeint64": "i8", "vtktypeuint64": "u8", "vtktypefloat32": "f4",
    "vtktypefloat64": "f8",
}
_WHITESPACE = np.frombuffer(b" \t\n\r\v\f", np.uint8)


class Cursor:
    """A position in the file's bytes, reading keyword lines, binary blocks and ASCII numbers."""

    def __init__(self, path: Path, data: bytes, binary: bool, pos: int):
        self.path, self.data, self.binary, self.pos = path, data, binary, pos
        self._starts = self._ends = None

    def fail(self, what: str):
        raise FormatError(f"{self.path}: {what}")

    def line(self, required: bool = True) -> str | None:
        """The next non-blank line, stripped (None at the end of the file if not required)."""
        data, end = self.data, len(self.data)
        while self.pos < end:
            nl = data.find(b"\n", self.pos)
            nl = end if nl < 0 else nl
            text = data[self.pos:nl].strip()
            self.pos = nl + 1
            if text:
                try:
                    return text.decode("ascii")
                except UnicodeDecodeError:
                    self.fail(f"unreadable keyword line near byte {nl - len(text)}")
        if required:
            self.fail("unexpected end of file")
        return None

    def peek(self) -> str:
        """The next non-blank line (undecodable bytes replaced), without moving; "" at the end."""
        data, pos, end = self.data, self.pos, len(self.data)
        while pos < end:
            nl = data.find(b"\n", pos)
            nl = end if nl < 0 else nl
            text = data[pos:nl].strip()
            if text:
                return text[:64].decode("latin-1")
            pos = nl + 1
        return ""

    def _tokens(self):
        if self._starts is None:
            b = np.frombuffer(self.data, np.uint8)
            ws = np.isin(b, _WHITESPACE)
            edges = np.diff(np.concatenate([[1], ws.view(np.int8), [1]]))
            self._starts = np.flatnonzero(edges == -1)
            self._ends = np.flatnonzero(edges == 1)
        return self._starts, self._ends

    def values(self, n: int, dtype: str, what: str) -> np.ndarray:
        """``n`` numbers of ``dtype``: big-endian binary, or ASCII text."""
        if n < 0:
            self.fail(f"negative size {n} for {what}")
        dt = np.dtype(dtype)
        if self.binary:
            nbytes = n * dt.itemsize
            if self.pos + nbytes > len(self.data):
                self.fail(f"truncated: {what} needs {nbytes} bytes, {len(self.data) - self.pos} "
                          f"left")
            out = np.frombuffer(self.data, dt.newbyteorder(">"), n, self.pos)
            self.pos += nbytes
            if self.data[self.pos:self.pos + 1] == b"\n":
                self.pos += 1
            return out.astype(dt)
        if n == 0:
            return np.zeros(0, dt)
        starts, ends = self._tokens()
        k = int(np.searchsorted(starts, self.pos))
        if k + n > len(starts):
            self.fail(f"truncated: {what} needs {n} values, {len(starts) - k} left")
        text = self.data[starts[k]:ends[k + n - 1]]
        try:
            out = np.array(text.split(), dtype=np.float64 if dt.kind == "f" else np.int64)
        except (ValueError, OverflowError):
            self.fail(f"non-numeric value in {what}")
        self.pos = int(ends[k + n - 1])
        return out.astype(dt)

    def skip_metadata(self) -> None:
        """Skip a ``METADATA`` block (ends at a blank line) if one comes next."""
        if self.peek().upper() != "METADATA":
            return
        self.line()
        self.skip_to_blank_line()

    def skip_to_blank_line(self) -> None:
        data, end = self.data, len(self.data)
        while self.pos < end:
            nl = data.find(b"\n", self.pos)
            nl = end if nl < 0 else nl
            blank = not data[self.pos:nl].strip()
            self.pos = nl + 1
            if blank:
                return


def _dtype(cur: Cursor, name: str, what: str) -> str:
    dt = _DTYPES.get(name.lower(), "?")
    if dt is None or dt == "?":
        cur.fail(f"unsupported data type {name!r} for {what}")
    return dt


def read_int(cur: Cursor, word: str, what: str) -> int:
    try:
        value = int(word)
    except ValueError:
        cur.fail(f"{what}: expected an integer, got {word!r}")
    if value < 0:
        cur.fail(f"{what}: negative count {value}")
    return value


def _fields(cur: Cursor, n_arrays: int, rows: int, out: dict | None) -> None:
    """The arrays of a ``FIELD name n`` block; those with ``rows`` tuples go into ``out``."""
    for _ in range(n_arrays):
        head = cur.line().split()
        while head[0].upper() == "METADATA":
            cur.skip_to_blank_line()
            head = cur.line().split()
        if len(head) != 4:
            cur.fail(f"malformed FIELD array header {' '.join(head)!r}")
        name, comps, tuples = unquote(head[0]), read_int(cur, head[1], "FIELD"), read_int(cur, head[2],
                                                                                  "FIELD")
        if head[3].lower() == "string":
            cur.fail(f"string array {name!r} is not supported in legacy VTK files")
        arr = cur.values(comps * tuples, _dtype(cur, head[3], name), f"field {name!r}")
        cur.skip_metadata()
        if out is not None and tuples == rows:
            out[name] = arr.reshape(tuples, comps) if comps > 1 else arr


def read_attributes(cur: Cursor, rows: int, out: dict) -> str | None:
    """The attribute arrays of a POINT_DATA / CELL_DATA section; the keyword that ends it."""
    while True:
        text = cur.line(required=False)
        if text is None:
            return None
        words = text.split()
        key = words[0].upper()
        if key in ("POINT_DATA", "CELL_DATA"):
            return text
        if key == "SCALARS":
            if len(words) < 3:
                cur.fail(f"malformed line {text!r}")
            name, dt = unquote(words[1]), _dtype(cur, words[2], words[1])
            comps = read_int(cur, words[3], "SCALARS") if len(words) > 3 else 1
            if cur.peek().upper().startswith("LOOKUP_TABLE"):
                cur.line()
            arr = cur.values(rows * comps, dt, f"scalars {name!r}")
            out[name] = arr.reshape(rows, comps) if comps > 1 else arr
        elif key == "COLOR_SCALARS":
            if len(words) != 3:
                cur.fail(f"malformed line {text!r}")
            comps = read_int(cur, words[2], "COLOR_SCALARS")
            arr = cur.values(rows * comps, "u1" if cur.binary else "f4", words[1])
            out[unquote(words[1])] = arr.reshape(rows, comps)
        elif key == "LOOKUP_TABLE":
            if len(words) != 3:
                cur.fail(f"malformed line {text!r}")
            cur.values(4 * read_int(cur, words[2], "LOOKUP_TABLE"), "u1" if cur.binary else "f4",
                       "lookup table")
        elif key in ("VECTORS", "NORMALS", "TENSORS", "TENSORS6"):
            if len(words) != 3:
                cur.fail(f"malformed line {text!r}")
            comps = {"VECTORS": 3, "NORMALS": 3, "TENSORS": 9, "TENSORS6": 6}[key]
            name = unquote(words[1])
            arr = cur.values(rows * comps, _dtype(cur, words[2], name), f"{key.lower()} {name!r}")
            out[name] = arr.reshape(rows, comps)
        elif key == "TEXTURE_COORDINATES":
            if len(words) != 4:
                cur.fail(f"malformed line {text!r}")
            comps, name = read_int(cur, words[2], key), unquote(words[1])
            arr = cur.values(rows * comps, _dtype(cur, words[3], name), f"texture {name!r}")
            out[name] = arr.reshape(rows, comps) if comps > 1 else arr
        elif key in ("GLOBAL_IDS", "PEDIGREE_IDS"):
            if len(words) != 3:
                cur.fail(f"malformed line {text!r}")
            name = unquote(words[1])
            out[name] = cur.values(rows, _dtype(cur, words[2], name), f"ids {name!r}")
        elif key == "FIELD":
            if len(words) != 3:
                cur.fail(f"malformed line {text!r}")
            _fields(cur, read_int(cur, words[2], "FIELD"), rows, out)
        elif key == "METADATA":
            cur.skip_to_blank_line()
        else:
            cur.fail(f"unknown keyword {words[0][:40]!r} in the data attributes")
        cur.skip_metadata()


def read_points(cur, text: str) -> np.ndarray:
    """The (n, 3) coordinates after a ``POINTS n type`` line ``text`` (and its metadata)."""
    words = text.split()
    if len(words) != 3:
        cur.fail(f"malformed line {text!r}")
    n = read_int(cur, words[1], "POINTS")
    points = cur.values(3 * n, _dtype(cur, words[2], "POINTS"), "POINTS").reshape(n, 3)
    cur.skip_metadata()
    return points


def read_cell_lists(cur, text: str) -> tuple:
    """``(offsets, connectivity)`` (int64) after a ``KEY a b`` line ``text`` of cell lists
    (``CELLS``, or POLYDATA's ``POLYGONS``, ``LINES``, ...): the 5.x ``OFFSETS`` /
    ``CONNECTIVITY`` arrays, or the 4.x counted lists."""
    words = text.split()
    key = words[0].upper()
    if len(words) != 3:
        cur.fail(f"malformed line {text!r}")
    a, b = read_int(cur, words[1], key), read_int(cur, words[2], key)
    if cur.peek().upper().startswith("OFFSETS"):
        head = cur.line().split()
        offsets = cur.values(a, _dtype(cur, head[1] if len(head) > 1 else "?", "OFFSETS"),
                             "OFFSETS").astype(np.int64)
        cur.skip_metadata()
        head = cur.line().split()
        if head[0].upper() != "CONNECTIVITY" or len(head) != 2:
            cur.fail(f"expected CONNECTIVITY after the OFFSETS of {key}")
        conn = cur.values(b, _dtype(cur, head[1], "CONNECTIVITY"),
                          "CONNECTIVITY").astype(np.int64)
        if a == 0:
            offsets = np.zeros(1, np.int64)
    else:
        offsets, conn = _cells_v4(cur, a, b)
    cur.skip_metadata()
    return offsets, conn


def _cells_v4(cur: Cursor, n: int, size: int):
    flat = cur.values(size, "i4", "CELLS")
    if n == 0:
        return np.zeros(1, np.int64), np.zeros(0, np.int64)
    k = int(flat[0]) if size else -1
    if k >= 0 and size == n * (k + 1) and np.all(flat[::k + 1] == k):
        offsets = np.arange(n + 1, dtype=np.int64) * k
        conn = flat.reshape(n, k + 1)[:, 1:].reshape(-1)
        return offsets, conn
    counts = np.empty(n, np.int64)
    pos, values = 0, flat.tolist()
    for i in range(n):
        if pos >= size:
            cur.fail(f"CELLS: {size} values end before cell {i} of {n}")
        counts[i] = c = values[pos]
        if c < 0:
            cur.fail(f"CELLS: cell {i} has a negative node count")
        pos += c + 1
    if pos != size:
        cur.fail(f"CELLS: the {n} cells use {pos} values, the header says {size}")
    offsets = np.concatenate([[0], np.cumsum(counts)])
    starts = offsets[:-1] + np.arange(1, n + 1)
    idx = np.repeat(starts - offsets[:-1], counts) + np.arange(int(offsets[-1]))
    return offsets, flat.astype(np.int64)[idx]


_STRUCTURED = ("STRUCTURED_GRID", "RECTILINEAR_GRID", "STRUCTURED_POINTS")


def read_vtk_legacy(path, *, tetrahedra: bool = False) -> Mesh:
    """Read a legacy VTK ``UNSTRUCTURED_GRID`` file, or a structured one (``STRUCTURED_GRID``,
    ``RECTILINEAR_GRID``, ``STRUCTURED_POINTS``) into hexahedra, or tetrahedra with
    ``tetrahedra=True`` (an :class:`~pbvr.errors.OptionError` for an unstructured grid)."""
    return read_guarded(path, lambda p, d: _read(p, d, tetrahedra), "legacy VTK")


def _three(cur: Cursor, words: list, text: str, kind: str) -> list:
    if len(words) != 4:
        cur.fail(f"malformed line {text!r}")
    try:
        return [kind(w) for w in words[1:]]
    except ValueError:
        cur.fail(f"malformed line {text!r}")


def dataset_keyword(cur, key: str, words: list, text: str, where: str) -> None:
    """The dataset-level sections every layout shares: a FIELD block outside the attributes
    (read and dropped), METADATA (skipped); anything else is an error naming ``where``."""
    if key == "FIELD":
        if len(words) != 3:
            cur.fail(f"malformed line {text!r}")
        _fields(cur, read_int(cur, words[2], "FIELD"), -1, None)
    elif key == "METADATA":
        cur.skip_to_blank_line()
    else:
        cur.fail(f"unknown keyword {words[0][:40]!r}{where}")


def _read_structured(cur: Cursor, dataset: str, tetrahedra: bool) -> Mesh:
    """The rest of a structured dataset, after its DATASET line."""
    dims = points = origin = spacing = None
    coords: dict = {}
    point_data: dict = {}
    cell_data: dict = {}
    text = cur.line(required=False)
    while text is not None:
        words = text.split()
        key = words[0].upper()
        if key == "DIMENSIONS":
            dims = check_dims(cur.path, _three(cur, words, text, int))
        elif key == "POINTS" and dataset == "STRUCTURED_GRID":
            if len(words) != 3:
                cur.fail(f"malformed line {text!r}")
            n = read_int(cur, words[1], "POINTS")
            if dims is not None and n != dims[0] * dims[1] * dims[2]:
                cur.fail(f"POINTS {n} does not match DIMENSIONS {' '.join(map(str, dims))}")
            points = cur.values(3 * n, _dtype(cur, words[2], "POINTS"), "POINTS").reshape(n, 3)
            cur.skip_metadata()
        elif key in ("X_COORDINATES", "Y_COORDINATES", "Z_COORDINATES") \
                and dataset == "RECTILINEAR_GRID":
            if len(words) != 3:
                cur.fail(f"malformed line {text!r}")
            n = read_int(cur, words[1], key)
            axis = "XYZ".index(key[0])
            if dims is not None and n != dims[axis]:
                cur.fail(f"{key} {n} does not match DIMENSIONS {' '.join(map(str, dims))}")
            coords[axis] = cur.values(n, _dtype(cur, words[2], key), key).astype(np.float64)
            cur.skip_metadata()
        elif key == "ORIGIN" and dataset == "STRUCTURED_POINTS":
            origin = _three(cur, words, text, float)
        elif key in ("SPACING", "ASPECT_RATIO") and dataset == "STRUCTURED_POINTS":
            spacing = _three(cur, words, text, float)
        elif key in ("POINT_DATA", "CELL_DATA"):
            if len(words) != 2:
                cur.fail(f"malformed line {text!r}")
            if dims is None:
                cur.fail(f"{key} before DIMENSIONS")
            rows = read_int(cur, words[1], key)
            expected = dims[0] * dims[1] * dims[2] if key == "POINT_DATA" else \
                (dims[0] - 1) * (dims[1] - 1) * (dims[2] - 1)
            if rows != expected:
                cur.fail(f"{key} {rows} does not match the {expected} "
                         f"{'points' if key == 'POINT_DATA' else 'cells'} of a "
                         f"{'x'.join(map(str, dims))} grid")
            text = read_attributes(cur, rows, point_data if key == "POINT_DATA" else cell_data)
            continue
        else:
            dataset_keyword(cur, key, words, text, f" in a {dataset} dataset")
        text = cur.line(required=False)

    if dims is None:
        cur.fail(f"no DIMENSIONS in a {dataset} dataset")
    if dataset == "STRUCTURED_GRID":
        if points is None:
            cur.fail("no POINTS section")
        if len(points) != dims[0] * dims[1] * dims[2]:
            cur.fail(f"POINTS {len(points)} does not match DIMENSIONS "
                     f"{' '.join(map(str, dims))}")
    elif dataset == "RECTILINEAR_GRID":
        missing = [f"{'XYZ'[a]}_COORDINATES" for a in range(3) if a not in coords]
        if missing:
            cur.fail(f"no {', '.join(missing)} section")
        for a in range(3):
            if len(coords[a]) != dims[a]:
                cur.fail(f"{'XYZ'[a]}_COORDINATES {len(coords[a])} does not match DIMENSIONS "
                         f"{' '.join(map(str, dims))}")
        points = _lattice(coords[0], coords[1], coords[2])
    else:
        origin = origin if origin is not None else [0.0, 0.0, 0.0]
        spacing = spacing if spacing is not None else [1.0, 1.0, 1.0]
        points = _lattice(*(origin[a] + spacing[a] * np.arange(dims[a]) for a in range(3)))
    return structured_mesh(cur.path, [(dims, points, point_data, cell_data)],
                           tetrahedra=tetrahedra)


def _lattice(x, y, z) -> np.ndarray:
    """The points of the tensor-product grid ``x x y x z``, i fastest."""
    zz, yy, xx = np.meshgrid(z, y, x, indexing="ij")
    return np.column_stack([xx.reshape(-1), yy.reshape(-1), zz.reshape(-1)])


def _read(path: Path, data: bytes, tetrahedra: bool = False) -> Mesh:
    if not data.startswith(b"# vtk DataFile"):
        raise FormatError(f"{path}: not a legacy VTK file (no '# vtk DataFile' header)")
    cur = Cursor(path, data, False, 0)
    cur.line()  # version line
    nl = data.find(b"\n", cur.pos)
    cur.pos = len(data) if nl < 0 else nl + 1  # title line, may be blank
    mode = (cur.line() or "").upper()
    if mode not in ("ASCII", "BINARY"):
        cur.fail(f"third line must be ASCII or BINARY, got {mode[:40]!r}")
    cur.binary = mode == "BINARY"
    words = cur.line().split()
    if len(words) != 2 or words[0].upper() != "DATASET":
        cur.fail(f"expected 'DATASET UNSTRUCTURED_GRID', got {' '.join(words)[:60]!r}")
    dataset = words[1].upper()
    if dataset in _STRUCTURED:
        return _read_structured(cur, dataset, tetrahedra)
    if dataset != "UNSTRUCTURED_GRID":
        cur.fail(f"dataset type {words[1][:40]} is not supported (only UNSTRUCTURED_GRID, "
                 f"{', '.join(_STRUCTURED)})")
    if tetrahedra:
        raise OptionError(f"{path}: splitting into tetrahedra applies to structured grids only "
                          f"(this is an UNSTRUCTURED_GRID)")

    points = types = offsets = conn = None
    point_data: dict = {}
    cell_data: dict = {}
    text = cur.line(required=False)
    while text is not None:
        words = text.split()
        key = words[0].upper()
        if key == "POINTS":
            points = read_points(cur, text)
        elif key == "CELLS":
            offsets, conn = read_cell_lists(cur, text)
        elif key == "CELL_TYPES":
            if len(words) != 2:
                cur.fail(f"malformed line {text!r}")
            types = cur.values(read_int(cur, words[1], "CELL_TYPES"), "i4", "CELL_TYPES")
            if offsets is not None and len(types) != len(offsets) - 1:
                cur.fail(f"CELL_TYPES has {len(types)} entries for {len(offsets) - 1} cells")
            cur.skip_metadata()
        elif key in ("POINT_DATA", "CELL_DATA"):
            if len(words) != 2:
                cur.fail(f"malformed line {text!r}")
            rows = read_int(cur, words[1], key)
            expected = (len(points) if points is not None else -1) if key == "POINT_DATA" else \
                (len(types) if types is not None else -1)
            if rows != expected:
                cur.fail(f"{key} {rows} does not match the {expected} "
                         f"{'points' if key == 'POINT_DATA' else 'cells'}")
            text = read_attributes(cur, rows, point_data if key == "POINT_DATA" else cell_data)
            continue
        else:
            dataset_keyword(cur, key, words, text, "")
        text = cur.line(required=False)

    if points is None:
        cur.fail("no POINTS section")
    if offsets is None:
        offsets, conn = np.zeros(1, np.int64), np.zeros(0, np.int64)
    if types is None:
        if len(offsets) > 1:
            cur.fail("no CELL_TYPES section")
        types = np.zeros(0, np.int64)
    if len(types) != len(offsets) - 1:
        cur.fail(f"CELL_TYPES has {len(types)} entries for {len(offsets) - 1} cells")
    return mesh_from_vtk(points, types, offsets, conn, point_data, cell_data, source=str(path))
