"""AVS UCD reader (ASCII, single step; ``.inp`` or ``.ucd``).

Layout::

    # comments
    nnodes ncells nnodedata ncelldata nmodeldata
    id x y z                                  (nnodes lines; ids arbitrary integers)
    id material type n1 n2 ... nk             (ncells lines; node ids as above)
    ncomp c1 c2 ... cn                        (node data, if nnodedata > 0: n components,
    label, unit                                component i has ci values; n label lines,
    id v1 v2 ... v(c1+...+cn)                  then nnodes value lines)
    (the same for cell data, if ncelldata > 0, with cell ids)

Cell types ``tet``, ``hex``, ``prism``, ``pyr``, ``tet2`` and ``hex2`` are kept, their node
orders converted to VTK's (:mod:`pbvr.io.cells`); ``pt``, ``line``, ``tri``, ``quad`` (and
their quadratic forms) are counted in ``mesh.skipped``. The material numbers become the cell
field ``material``; a data component becomes a field named by its label (a vector if it has
several values). Model data is ignored.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..mesh import CellType, Mesh
from .cells import KVS_TO_VTK, count, mesh_from_vtk, read_guarded

#: AVS UCD cell type -> (pbvr type or None to skip, node count, name for ``skipped``).
CELL_TYPES = {
    "tet": (CellType.TETRA, 4, "tetra"),
    "hex": (CellType.HEXAHEDRON, 8, "hexahedron"),
    "prism": (CellType.WEDGE, 6, "wedge"),
    "pyr": (CellType.PYRAMID, 5, "pyramid"),
    "tet2": (CellType.QUADRATIC_TETRA, 10, "tetra10"),
    "hex2": (CellType.QUADRATIC_HEXAHEDRON, 20, "hexahedron20"),
    "pt": (None, 1, "vertex"),
    "line": (None, 2, "line"),
    "tri": (None, 3, "triangle"),
    "quad": (None, 4, "quad"),
    "line2": (None, 3, "line3"),
    "tri2": (None, 6, "triangle6"),
    "quad2": (None, 8, "quad8"),
    "prism2": (None, 15, "wedge15"),
    "pyr2": (None, 13, "pyramid13"),
}


def sniff(path) -> str | None:
    """``"avs"`` if ``path`` starts like an AVS UCD file, ``"abaqus"`` if like an Abaqus input
    file (``*`` keywords), None if like neither."""
    try:
        with open(path, "rb") as f:
            head = f.read(1 << 16)
    except OSError:
        return None
    for raw in head.decode("latin-1").splitlines():
        line = raw.strip()
        if not line:
            continue
        if line.startswith("*"):
            return "abaqus"
        if line.startswith("#"):
            continue
        words = line.split()
        if len(words) == 5 and all(_is_int(w) for w in words):
            return "avs"
        if len(words) == 1 and (_is_int(words[0]) or words[0] in ("data", "geom", "data_geom")):
            return "avs"
        return None
    return None


def _is_int(word: str) -> bool:
    try:
        int(word)
    except ValueError:
        return False
    return True


class _Ids:
    """Maps arbitrary integer ids to row indices."""

    def __init__(self, ids: np.ndarray, what: str, path: Path):
        self.n, self.what, self.path = len(ids), what, path
        self.first = int(ids[0]) if len(ids) else 0
        self.sequential = bool(len(ids)) and np.array_equal(ids, np.arange(len(ids)) + self.first)
        if not self.sequential:
            self.order = np.argsort(ids, kind="stable")
            self.sorted = ids[self.order]
            dup = np.flatnonzero(self.sorted[1:] == self.sorted[:-1])
            if dup.size:
                raise FormatError(f"{path}: {what} id {int(self.sorted[dup[0]])} is defined twice")

    def index(self, ids: np.ndarray, context: str) -> np.ndarray:
        if self.sequential:
            idx = ids - self.first
            bad = (idx < 0) | (idx >= self.n)
        else:
            pos = np.minimum(np.searchsorted(self.sorted, ids), max(self.n - 1, 0))
            bad = self.sorted[pos] != ids if self.n else np.ones(ids.shape, bool)
            idx = self.order[pos] if self.n else pos
        if bad.any():
            i = np.unravel_index(int(np.argmax(bad)), bad.shape)
            raise FormatError(f"{self.path}: {context} refers to {self.what} "
                              f"{int(ids[i])}, which is not defined")
        return idx


def _numbers(path: Path, lines: list, columns: int | None, what: str, dtype=np.float64):
    text = " ".join(lines).split()
    if columns is None or len(text) != len(lines) * columns:
        raise FormatError(f"{path}: {what}: expected {columns} values on each of {len(lines)} "
                          f"lines, found {len(text)} values")
    try:
        return np.array(text, dtype=dtype).reshape(len(lines), columns)
    except (ValueError, OverflowError):
        raise FormatError(f"{path}: {what}: non-numeric value") from None


def read_avs_ucd(path) -> Mesh:
    """Read an ASCII AVS UCD file."""
    return read_guarded(path, lambda path, data: _read(path, data.decode("latin-1")), "AVS UCD")


def _data_block(path: Path, lines: list, pos: int, rows: int, ids: _Ids, kind: str):
    """The fields of a node or cell data block starting at ``lines[pos]``; the next position."""
    if pos >= len(lines):
        raise FormatError(f"{path}: the {kind} data block is missing")
    head = lines[pos].split()
    try:
        sizes = [int(w) for w in head]
    except ValueError:
        raise FormatError(f"{path}: {kind} data: expected 'ncomp size1 size2 ...', got "
                          f"{lines[pos][:60]!r}") from None
    if not sizes or sizes[0] < 1 or len(sizes) != sizes[0] + 1 or min(sizes[1:]) < 1:
        raise FormatError(f"{path}: {kind} data: bad component line {lines[pos][:60]!r}")
    ncomp, sizes = sizes[0], sizes[1:]
    labels = []
    for line in lines[pos + 1:pos + 1 + ncomp]:
        label = line.split(",")[0].strip() or f"{kind}_data_{len(labels)}"
        while label in labels:
            label += "_"
        labels.append(label)
    if len(labels) != ncomp:
        raise FormatError(f"{path}: {kind} data: {ncomp} labels expected")
    pos += 1 + ncomp
    values = _numbers(path, lines[pos:pos + rows], 1 + sum(sizes), f"{kind} data values")
    if len(values) != rows:
        raise FormatError(f"{path}: {kind} data: {rows} value lines expected")
    order = ids.index(values[:, 0].astype(np.int64), f"a {kind} data line")
    if len(np.unique(order)) != rows:
        raise FormatError(f"{path}: {kind} data: some {kind}s have no values")
    table = np.empty_like(values[:, 1:])
    table[order] = values[:, 1:]
    fields, col = {}, 0
    for label, size in zip(labels, sizes):
        fields[label] = table[:, col] if size == 1 else table[:, col:col + size]
        col += size
    return fields, pos + rows


def _read(path: Path, text: str) -> Mesh:
    lines = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
    if not lines:
        raise FormatError(f"{path}: empty file, not an AVS UCD file")
    head = lines[0].split()
    if len(head) == 1:
        raise FormatError(f"{path}: multi-step AVS UCD files are not supported")
    if len(head) != 5 or not all(_is_int(w) for w in head):
        raise FormatError(f"{path}: not an AVS UCD file (the first line must be 'nnodes ncells "
                          f"nnodedata ncelldata nmodeldata', got {lines[0][:60]!r})")
    nn, nc, nnd, ncd, _ = (int(w) for w in head)
    if min(nn, nc, nnd, ncd) < 0 or 1 + nn + nc > len(lines):
        raise FormatError(f"{path}: header promises {nn} nodes and {nc} cells, the file has "
                          f"{len(lines) - 1} lines")
    nodes = _numbers(path, lines[1:1 + nn], 4, "node lines ('id x y z')")
    node_ids = nodes[:, 0]
    if np.any(node_ids != np.round(node_ids)):
        raise FormatError(f"{path}: node ids must be integers")
    node_map = _Ids(node_ids.astype(np.int64), "node", path)
    points = nodes[:, 1:]

    cell_lines = lines[1 + nn:1 + nn + nc]
    cell_ids = np.empty(nc, np.int64)
    materials = np.empty(nc, np.int64)
    kinds: list = [None] * nc
    conns: list = [None] * nc
    first = cell_lines[0].split() if nc else []
    table = None
    if nc and len(first) >= 3:
        words = " ".join(cell_lines).split()
        if len(words) == nc * len(first):
            table = np.array(words).reshape(nc, len(first))
            if not np.all(table[:, 2] == first[2]):
                table = None
    try:
        if table is not None:
            cell_ids[:] = table[:, 0].astype(np.int64)
            materials[:] = table[:, 1].astype(np.int64)
            uniform = (first[2].lower(), table[:, 3:].astype(np.int64))
        else:
            uniform = None
            for i, line in enumerate(cell_lines):
                words = line.split()
                if len(words) < 3:
                    raise FormatError(f"{path}: cell line {i + 1} has {len(words)} words, "
                                      f"expected 'id material type nodes...'")
                cell_ids[i], materials[i] = int(words[0]), int(words[1])
                kinds[i] = words[2].lower()
                conns[i] = [int(w) for w in words[3:]]
    except ValueError:
        raise FormatError(f"{path}: non-integer id or node in the cell lines") from None
    cell_map = _Ids(cell_ids, "cell", path)

    skipped: dict = {}
    keep = np.zeros(nc, bool)
    vtk_types = []
    groups = [(uniform[0], np.arange(nc), uniform[1])] if uniform else None
    if groups is None:
        groups = []
        for kind in sorted(set(kinds)):
            sel = np.array([i for i in range(nc) if kinds[i] == kind])
            lengths = {len(conns[i]) for i in sel}
            if len(lengths) != 1:
                raise FormatError(f"{path}: {kind} cells with different node counts "
                                  f"{sorted(lengths)}")
            groups.append((kind, sel, np.array([conns[i] for i in sel], np.int64)
                           .reshape(len(sel), lengths.pop())))
    for kind, sel, conn in groups:
        spec = CELL_TYPES.get(kind)
        if spec is None:
            count(skipped, kind, len(sel))
            continue
        ctype, k, name = spec
        if conn.shape[1] != k:
            raise FormatError(f"{path}: {kind} cell {int(cell_ids[sel[0]])} has {conn.shape[1]} "
                              f"nodes, expected {k}")
        if ctype is None:
            count(skipped, name, len(sel))
            continue
        idx = node_map.index(conn, f"{kind} cell")
        perm = KVS_TO_VTK.get(ctype)
        keep[sel] = True
        vtk_types.append((sel, int(ctype), idx if perm is None else idx[:, perm]))
    kept = np.flatnonzero(keep)
    rank = np.full(nc, -1, np.int64)
    rank[kept] = np.arange(len(kept))
    types = np.zeros(len(kept), np.int64)
    sizes = np.zeros(len(kept), np.int64)
    for sel, t, c in vtk_types:
        types[rank[sel]] = t
        sizes[rank[sel]] = c.shape[1]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    connectivity = np.empty(int(offsets[-1]), np.int64)
    for sel, _, c in vtk_types:
        connectivity[offsets[rank[sel]][:, None] + np.arange(c.shape[1])] = c

    pos = 1 + nn + nc
    point_data, cell_data = {}, {"material": materials}
    if nnd > 0:
        fields, pos = _data_block(path, lines, pos, nn, node_map, "node")
        point_data.update(fields)
    if ncd > 0:
        fields, pos = _data_block(path, lines, pos, nc, cell_map, "cell")
        cell_data.update(fields)
    cell_data = {k: v[keep] for k, v in cell_data.items()}
    mesh = mesh_from_vtk(points, types, offsets, connectivity, point_data, cell_data,
                         source=str(path))
    mesh.skipped = skipped
    return mesh
