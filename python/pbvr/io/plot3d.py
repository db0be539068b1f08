"""PLOT3D reader: 3-D whole multi-grid files (grid ``.xyz`` and optional solution ``.q``).

Grid file, as a stream of int32 and real values of one byte order::

    [nblocks]                              optional block count
    ni nj nk  (x nblocks)                  dims of every block
    per block: x[n] y[n] z[n] [iblank[n]]  n = ni*nj*nk, each array i fastest, then j, then k

Q file: the same header (its dims must equal the grid's), then per block
``mach alpha reynolds time`` (4 reals) and ``density[n] mx[n] my[n] mz[n] energy[n]``.

The layout is found from the file itself: big or little endian; with or without Fortran record
markers (an int32 byte count before and after each record: the block count, the dims, and the
data of each block form records); with or without the block count; float32 or float64 reals;
with or without iblank (int32 per point). A layout is accepted when its header is sane (positive
dims that fit the file) and the data fill the file exactly. A Q file may end in zero bytes after
its data (the NASA Blunt Fin Q file has 484).

Point ``(i, j, k)`` of a block is point ``i + ni*(j + nj*k)`` of it; blocks follow each other.
Cells are the block's hexahedra in VTK order (:mod:`pbvr.io.structured`). A block whose first
nondegenerate cell has a negative triple product ``(p1-p0) . ((p3-p0) x (p4-p0))`` is
left-handed: its hexahedra then use the node order ``(p0, p3, p2, p1, p4, p7, p6, p5)`` so every
cell keeps a positive volume. A cell with a node whose iblank is 0 (a hole) is dropped; fringe
(negative) and field (positive) nodes are kept, and the raw values are ``point_data["iblank"]``.

Q fields become ``point_data`` ``"density"``, ``"momentum"`` (n, 3) and ``"energy"``. The mesh
gets a ``metadata`` dict: ``dims`` (list of (ni, nj, nk)), ``grid_layout``, ``left_handed``
(per block) and, with a Q file, ``q_layout`` and the first block's ``mach``, ``alpha``,
``reynolds`` and ``time``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..mesh import CellType, Mesh
from .structured import split_hexahedra_to_tetrahedra, structured_hexahedra

_FLIP = np.array([0, 3, 2, 1, 4, 7, 6, 5])


@dataclass(frozen=True)
class _Layout:
    order: str
    markers: bool
    multi: bool
    real: int = 4
    iblank: bool = False

    def describe(self, reals: bool = True) -> str:
        parts = ["big-endian" if self.order == ">" else "little-endian",
                 "Fortran records" if self.markers else "no record markers",
                 "block count" if self.multi else "no block count"]
        if reals:
            parts += [f"float{8 * self.real}", "iblank" if self.iblank else "no iblank"]
        return ", ".join(parts)


@dataclass
class _Header:
    layout: _Layout
    stream: memoryview
    dims: list
    size: int

    @property
    def n_points(self) -> int:
        return sum(ni * nj * nk for ni, nj, nk in self.dims)

    def dims_text(self) -> str:
        return ", ".join(f"{ni}x{nj}x{nk}" for ni, nj, nk in self.dims)


def _load(path: Path) -> memoryview:
    if not path.exists():
        raise FormatError(f"{path}: no such file")
    if path.is_dir():
        raise FormatError(f"{path}: is a directory, not a PLOT3D file")
    try:
        return memoryview(path.read_bytes())
    except OSError as e:
        raise FormatError(f"{path}: cannot read ({e.strerror})") from None


def _all_zero(buf) -> bool:
    return not np.frombuffer(buf, np.uint8).any()


def _unrecord(buf: memoryview, order: str, zero_tail: bool):
    """Payloads of the Fortran records of ``buf`` joined, and the record lengths; None if not."""
    pos, end, parts, lengths = 0, len(buf), [], []
    while pos + 4 <= end:
        length = int(np.frombuffer(buf, order + "i4", 1, pos)[0])
        if length == 0 and zero_tail and parts:
            break
        if length <= 0 or pos + 8 + length > end:
            return None
        if int(np.frombuffer(buf, order + "i4", 1, pos + 4 + length)[0]) != length:
            return None
        parts.append(buf[pos + 4:pos + 4 + length])
        lengths.append(length)
        pos += 8 + length
    if not parts or (pos < end and not (zero_tail and _all_zero(buf[pos:]))):
        return None
    return memoryview(b"".join(parts)), lengths


def _header(stream: memoryview, layout: _Layout, per_point: int):
    """A :class:`_Header`, or why ``stream`` has no sane header in ``layout``."""
    n_bytes, off, n_blocks = len(stream), 0, 1
    if layout.multi:
        if n_bytes < 4:
            return "no block count"
        n_blocks, off = int(np.frombuffer(stream, layout.order + "i4", 1, 0)[0]), 4
        if n_blocks < 1 or off + 12 * n_blocks > n_bytes:
            return f"block count {n_blocks} does not fit"
    if off + 12 * n_blocks > n_bytes:
        return "shorter than its dims"
    dims = np.frombuffer(stream, layout.order + "i4", 3 * n_blocks, off).reshape(n_blocks, 3)
    dims = [tuple(int(d) for d in row) for row in dims]
    shown = ", ".join(f"{a}x{b}x{c}" for a, b, c in dims[:3]) + (", ..." if n_blocks > 3 else "")
    if any(d <= 0 for row in dims for d in row):
        return f"dims {shown} not positive"
    size = off + 12 * n_blocks
    need = size + per_point * sum(a * b * c for a, b, c in dims)
    if need > n_bytes:
        return f"dims {shown} need {need} bytes, found {n_bytes}"
    return _Header(layout, stream, dims, size)


def _headers(path: Path, buf: memoryview, per_point: int, zero_tail: bool, what: str):
    """Every sane header of ``buf`` over byte orders, record markers and block counts."""
    if len(buf) == 0:
        raise FormatError(f"{path}: empty file, not a PLOT3D {what} file")
    found, reasons = [], []
    for order in (">", "<"):
        records = _unrecord(buf, order, zero_tail)
        for markers in (False, True):
            if markers and records is None:
                continue
            stream, lengths = records if markers else (buf, None)
            for multi in (False, True):
                layout = _Layout(order, markers, multi)
                if markers and lengths[0] != (4 if multi else 12):
                    continue
                h = _header(stream, layout, per_point)
                if isinstance(h, str):
                    reasons.append(f"{layout.describe(False)}: {h}")
                else:
                    found.append(h)
    if not found:
        raise FormatError(f"{path}: not a PLOT3D 3-D {what} file ({len(buf)} bytes); no sane "
                          "header: " + "; ".join(reasons))
    return found


def _detect_grid(path: Path, buf: memoryview):
    tried, matches = [], []
    for h in _headers(path, buf, 12, False, "grid"):
        sizes = []
        for real in (4, 8):
            for iblank in (False, True):
                layout = _Layout(h.layout.order, h.layout.markers, h.layout.multi, real, iblank)
                need = h.size + h.n_points * (3 * real + 4 * iblank)
                sizes.append(str(need - h.size))
                if len(h.stream) == need:
                    matches.append((h, layout))
        tried.append(f"{h.layout.describe(False)}, dims {h.dims_text()}: data of "
                     f"{'/'.join(sizes)} bytes (float32, +iblank, float64, +iblank), found "
                     f"{len(h.stream) - h.size}")
    for h, layout in matches:
        blocks = _grid_blocks(h, layout)
        if all(np.isfinite(xyz).all() for xyz, _ in blocks):
            return h, layout, blocks
    if matches:
        h, layout = matches[0]
        return h, layout, _grid_blocks(h, layout)
    raise FormatError(f"{path}: {len(buf)} bytes match no PLOT3D grid layout; tried "
                      + "; ".join(tried))


def _grid_blocks(h: _Header, layout: _Layout):
    real = np.dtype(f"{layout.order}f{layout.real}")
    off, blocks = h.size, []
    for ni, nj, nk in h.dims:
        n = ni * nj * nk
        xyz = np.frombuffer(h.stream, real, 3 * n, off).reshape(3, n).T
        off += 3 * n * layout.real
        iblank = None
        if layout.iblank:
            iblank = np.frombuffer(h.stream, layout.order + "i4", n, off).astype(np.int32)
            off += 4 * n
        blocks.append((np.ascontiguousarray(xyz, dtype=np.float64), iblank))
    return blocks


def _detect_q(path: Path, buf: memoryview, grid_dims: list):
    exact, padded, tried = [], [], []
    for h in _headers(path, buf, 20, True, "Q"):
        sizes = []
        for real in (4, 8):
            layout = _Layout(h.layout.order, h.layout.markers, h.layout.multi, real)
            need = h.size + real * (4 * len(h.dims) + 5 * h.n_points)
            sizes.append(str(need - h.size))
            if len(h.stream) == need:
                exact.append((h, layout))
            elif len(h.stream) > need and not layout.markers:
                if _all_zero(h.stream[need:]):
                    padded.append((h, layout))
                else:
                    tried.append(f"{layout.describe(False)}, float{8 * real}, dims "
                                 f"{h.dims_text()}: the {len(h.stream) - need} bytes after the "
                                 f"data end at byte {need} are not all zero")
        tried.append(f"{h.layout.describe(False)}, dims {h.dims_text()}: data of "
                     f"{'/'.join(sizes)} bytes (float32/float64), found {len(h.stream) - h.size}")
    found = exact + padded
    if found:
        return next((f for f in found if f[0].dims == grid_dims), found[0])
    raise FormatError(f"{path}: {len(buf)} bytes match no PLOT3D Q layout; tried "
                      + "; ".join(tried))


def _q_blocks(h: _Header, layout: _Layout):
    real = np.dtype(f"{layout.order}f{layout.real}")
    off, blocks = h.size, []
    for ni, nj, nk in h.dims:
        n = ni * nj * nk
        params = np.frombuffer(h.stream, real, 4, off).astype(np.float64)
        off += 4 * layout.real
        q = np.frombuffer(h.stream, real, 5 * n, off).reshape(5, n).astype(np.float64)
        off += 5 * n * layout.real
        blocks.append((params, q))
    return blocks


def structured_hexahedra_of(xyz: np.ndarray, iblank, dims) -> tuple[np.ndarray, bool]:
    conn = structured_hexahedra(*dims)
    if iblank is not None:
        conn = conn[(iblank[conn] != 0).all(axis=1)]
    if len(conn) == 0:
        return conn, False
    p0 = xyz[conn[:, 0]]
    e1, e3, e4 = (xyz[conn[:, c]] - p0 for c in (1, 3, 4))
    triple = np.einsum("ij,ij->i", e1, np.cross(e3, e4))
    scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e3, axis=1) * np.linalg.norm(e4, axis=1)
    sane = np.nonzero(np.abs(triple) > 1e-9 * scale)[0]
    left = bool(sane.size and triple[sane[0]] < 0)
    return (conn[:, _FLIP] if left else conn), left


def read_plot3d(xyz_path, q_path=None, *, tetrahedra: bool = False) -> Mesh:
    """Read a PLOT3D grid (and Q solution) into a :class:`~pbvr.mesh.Mesh` of hexahedra.

    With ``tetrahedra=True`` every hexahedron is split into six tetrahedra
    (:func:`~pbvr.io.structured.split_hexahedra_to_tetrahedra`). Layouts, numbering and
    orientation are described in the module docstring. Any unreadable or inconsistent file
    raises :class:`~pbvr.errors.FormatError` naming it.
    """
    xyz_path = Path(xyz_path)
    grid, layout, blocks = _detect_grid(xyz_path, _load(xyz_path))
    points, conns, iblanks, left_handed, base = [], [], [], [], 0
    for (xyz, iblank), dims in zip(blocks, grid.dims):
        conn, left = structured_hexahedra_of(xyz, iblank, dims)
        points.append(xyz)
        conns.append(conn + base)
        iblanks.append(iblank)
        left_handed.append(left)
        base += len(xyz)
    point_data = {}
    if layout.iblank:
        point_data["iblank"] = np.concatenate(iblanks)
    metadata = {"dims": list(grid.dims), "grid_layout": layout.describe(),
                "left_handed": left_handed}
    if q_path is not None:
        q_path = Path(q_path)
        qh, q_layout = _detect_q(q_path, _load(q_path), grid.dims)
        if qh.dims != grid.dims:
            raise FormatError(f"{q_path}: Q dims {qh.dims_text()} do not match the grid dims "
                              f"{grid.dims_text()} of {xyz_path}")
        q_blocks = _q_blocks(qh, q_layout)
        q = np.concatenate([b[1] for b in q_blocks], axis=1)
        point_data["density"] = np.ascontiguousarray(q[0])
        point_data["momentum"] = np.ascontiguousarray(q[1:4].T)
        point_data["energy"] = np.ascontiguousarray(q[4])
        mach, alpha, reynolds, time = (float(v) for v in q_blocks[0][0])
        metadata.update(q_layout=f"{q_layout.describe(False)}, float{8 * q_layout.real}",
                        mach=mach, alpha=alpha, reynolds=reynolds, time=time)
    mesh = Mesh.from_blocks(np.concatenate(points), [(CellType.HEXAHEDRON, np.concatenate(conns))],
                            point_data=point_data, source=str(xyz_path))
    mesh.metadata = metadata
    return split_hexahedra_to_tetrahedra(mesh) if tetrahedra else mesh
