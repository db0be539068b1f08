#!/usr/bin/env python3
"""Paper-scale meshes from the real PLOT3D datasets, written as VTK XML pieces (.pvtu + .vtu).

Kawamura et al. (JCST 2010) rendered "Oral" (71,449,236 hexahedra, 74,452,754 nodes, 16 pieces)
and "Pump" (26,289,770 quadratic tetrahedra, 36,728,129 nodes, 32 pieces). Those meshes are not
public; this script makes meshes of the same kind, sizes and piece counts by refining the NASA
datasets of /work/shared/data (``$PBVR_DATA``), plus a refined LOx post of 39.4 M tetrahedra:

=======  ===========================  ============================  ======  ==================
name     source                       cells                         pieces  cells x nodes
=======  ===========================  ============================  ======  ==================
oral     Blunt Fin, 40x32x32          HEXAHEDRON, 456x396x396 grid  16      71.51 M x 74.39 M
pump     LOx post, 38x76x38           QUADRATIC_TETRA, 102x421x102  32      26.28 M x 36.73 M
                                      grid, 6 tetrahedra per hex
post     LOx post                     TETRA, 148x300x148 grid (4x    32      39.43 M x 7.37 M
                                      per axis), 6 tetrahedra per hex
=======  ===========================  ============================  ======  ==================

Both of the paper's meshes are matched within 0.1 % in cells and in nodes (``NAME.json`` has
the exact counts and differences).

Refinement. The source grid is refined in parameter space: the new grid of ``N_i x N_j x N_k``
cells has its nodes at the fractional grid coordinates ``u = a * n / N`` (``n`` source cells
along the axis, ``a = 0..N``). Positions and fields there come from a separable piecewise-cubic
Hermite interpolation of the source, one axis after the other: Catmull-Rom tangents (the
average of the two neighbouring differences; the one difference at the ends) limited per
component as in Fritsch-Carlson monotone interpolation (zero at a local extremum of the data,
at most 3 times either difference). The curves through the grid lines are C1 and interpolate
the source points, the cells are curved like the source grid, and nothing overshoots: no scalar
field (nor vector component) leaves the range of the source values, and a collapsed source edge (the Blunt Fin has 39, on
its k = 0 plane, at j = 0) stays collapsed instead of looping back (plain Catmull-Rom folds
the cells there: 194 inverted hexahedra in oral at ``--scale 0.01``). Fields are point fields in Float32: ``density`` (Q[0]), ``momentum`` (Q[1:4], 3
components) and ``energy`` (Q[4]) for oral; ``energy`` and ``momentum`` for pump; ``energy``
for post (the post's density is the constant 1).

Pieces. The grid is cut into slabs along one axis (oral: i, pump and post: j), as even as the
layer count allows (the first ``N % P`` slabs have one layer more). Each piece holds its own
nodes: the node plane between two slabs is in both, which is how the paper's node/cell ratios
come about. Nodes are numbered i fastest, then j, then k within a piece; cells are the slab's
hexahedra in the same order (hexahedron nodes in VTK order, :mod:`pbvr.io.structured`), and in
the tetrahedral meshes each hexahedron gives the six tetrahedra of its Kuhn/Freudenthal split
around the diagonal from node (i,j,k) to (i+1,j+1,k+1) (``HEX_TO_TETS``: every face diagonal
rises the same way, so neighbouring hexahedra conform). Cells are numbered consecutively over
the pieces in piece order (pbvr does so without a GlobalCellIds array).

Quadratic tetrahedra (pump). With every face cut along its rising diagonal, the edges of the
split grid are the axis edges, the face diagonals and the body diagonals, and their midpoints
are exactly the nodes of the grid refined twice as finely (a point of the doubled grid with one,
two or three odd coordinates is the midpoint of an axis edge, a face diagonal or a body
diagonal). So a piece's nodes are the refined mapping sampled at the doubled grid: each edge
midpoint is the mapping's point at the parametric midpoint of the edge (the cells are curved),
there is one node per distinct edge, and a slab of ``a x b x c`` cells has ``(2a+1)(2b+1)(2c+1)``
nodes. VTK node order: vertices 0-3, then the midpoints of edges 01, 12, 20, 03, 13, 23.

Counts, for a grid of ``N_i x N_j x N_k`` cells in ``P`` slabs along axis ``s``:

- oral: ``N_i N_j N_k`` cells; nodes ``prod(N_a + 1 for a != s) * (N_s + P)``.
- pump: ``6 N_i N_j N_k`` cells; nodes ``prod(2 N_a + 1 for a != s) * (2 N_s + P)``.
- post: ``6 N_i N_j N_k`` cells; nodes as for oral.

The oral and pump grids were found by an exhaustive search over the three cell counts (and
the slab axis) for both counts within 0.1 % of the paper's, picking the least anisotropic
refinement (largest over smallest ``N_a / n_a``): oral refines the Blunt Fin 11.7 x 12.8 x 12.8,
pump the post 2.8 x 5.6 x 2.8 (the node ratio 1.397 of the paper's Pump needs about 13 layers
per slab along the slab axis). ``--grid`` takes other sizes.

Orientation. Both sources are right-handed (pbvr's PLOT3D reader reports them so), so the
hexahedra keep VTK's order; a left-handed source would get pbvr's reordering
``(0, 3, 2, 1, 4, 7, 6, 5)``. Every tetrahedron is checked: one with a negative
``(v1-v0) . ((v2-v0) x (v3-v0))`` gets vertices 1 and 2 swapped (for quadratic ones, the
midpoints with them); the counts of flipped cells are in the JSON (zero for these data).
``--check`` also counts pbvr's invalid cells (:func:`pbvr.invalid_cells`: zero volume, det J
negative or changing sign) of every piece.

Blanking. The post's grid has iblank values -1 (fringe) and 1; pbvr's PLOT3D reader drops only
cells touching a node with iblank 0 (a hole), of which the post has none, so it keeps every
cell, and so does this script (which refuses a source with holes). No iblank array is written.

Files (``DIR`` is created): ``NAME.pvtu`` (a PUnstructuredGrid naming the pieces),
``NAME_00.vtu`` ... (one piece each) and ``NAME.json`` (counts, grid, paper's counts and the
relative differences, field ranges, bytes, seconds, peak RSS). ``--single`` additionally writes
``NAME.vtu``, all cells in one Piece: the pieces' nodes one after the other (the interface
nodes stay duplicated) and their cells in the same order, so it holds exactly the cells of the
pieces. It is written in the same pass as the pieces, each array's part at its precomputed
offset, so memory stays at about one piece. (Read the pieces through the ``.pvtu``: ``DIR``
read as a directory would also take ``NAME.vtu``.)

Format: VTK XML UnstructuredGrid 1.0, ``byte_order="LittleEndian" header_type="UInt64"``, no
compression, every DataArray ``format="appended"`` in one raw ``AppendedData`` section (``_``,
then per array a UInt64 byte count and the bytes). Points Float32; connectivity Int32 (Int64
if the whole mesh has more than 2^31 - 1 nodes); offsets Int64; types UInt8; fields Float32.
Every file is written under a hidden temporary name and renamed when complete.

``--scale F`` scales the cell count by about ``F`` (every ``N_a`` by ``F^(1/3)``, the slab axis
keeping at least one layer per piece) with the same structure and piece count: a quick small
version for tests.

Each run ends with a summary line (cells, nodes, bytes written, seconds, peak RSS), also in
the JSON. Full sizes on the 2-core development machine (23 GB RAM; the files land in the page
cache first, so a slower disk shows in the wall time):

======================  ========  ========  =================================================
command                 wall      peak RSS  written
======================  ========  ========  =================================================
``oral DIR --single``   38 s      0.57 GB   10.6 GB: 16 pieces 5.31 GB + oral.vtu 5.31 GB
``pump DIR``            13-17 s   0.25 GB   2.32 GB
``post DIR``            7 s       0.10 GB   1.10 GB
======================  ========  ========  =================================================

``--check`` (pbvr's invalid cells of every piece; zero in all three) adds 30 to 40 s to each
and about 0.4 GB to oral's peak RSS.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pbvr.io.plot3d import read_plot3d
from pbvr.io.structured import HEX_TO_TETS

DATA = Path(os.environ.get("PBVR_DATA", "/work/shared/data"))
AXES = "ijk"

VTK_TETRA, VTK_HEXAHEDRON, VTK_QUADRATIC_TETRA = 10, 12, 24
#: Hexahedron corners in VTK order, as (di, dj, dk).
HEX_CORNERS = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0),
                        (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)], dtype=np.int64)
#: pbvr's hexahedron order for a left-handed grid (pbvr.io.plot3d).
LEFT_HANDED_HEX = np.array([0, 3, 2, 1, 4, 7, 6, 5])
#: The vertex pairs of the six edges of a VTK quadratic tetrahedron, nodes 4..9.
QTET_EDGES = ((0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3))
#: Node permutations that swap vertices 1 and 2 (reversing the orientation).
FLIP_TETRA = np.array([0, 2, 1, 3])
FLIP_QUADRATIC_TETRA = np.array([0, 2, 1, 3, 6, 5, 4, 7, 9, 8])


@dataclass(frozen=True)
class Spec:
    name: str
    grid_file: str
    q_file: str
    kind: str  # "hex", "tet" or "qtet"
    grid: tuple  # cells along i, j, k
    slab_axis: int  # 0 = i, 1 = j, 2 = k
    pieces: int
    fields: tuple  # (name, Q indices)
    paper: dict | None
    target: dict = field(default_factory=dict)
    about: str = ""


BLUNTFIN = ("plot3d_bluntfin/bluntfinxyz.bin", "plot3d_bluntfin/bluntfinq.bin")
LOX_POST = ("plot3d_lox_post/postxyz.bin", "plot3d_lox_post/postq.bin")

SPECS = {
    "oral": Spec("oral", *BLUNTFIN, "hex", (456, 396, 396), 0, 16,
                 (("density", (0,)), ("energy", (4,)), ("momentum", (1, 2, 3))),
                 {"cells": 71_449_236, "nodes": 74_452_754, "pieces": 16},
                 about="the paper's Oral (hexahedra) sized, from the NASA Blunt Fin"),
    "pump": Spec("pump", *LOX_POST, "qtet", (102, 421, 102), 1, 32,
                 (("energy", (4,)), ("momentum", (1, 2, 3))),
                 {"cells": 26_289_770, "nodes": 36_728_129, "pieces": 32},
                 about="the paper's Pump (quadratic tetrahedra) sized, from the NASA LOx post"),
    "post": Spec("post", *LOX_POST, "tet", (148, 300, 148), 1, 32, (("energy", (4,)),), None,
                 {"cells": 37 * 75 * 37 * 64 * 6, "pieces": 32,
                  "what": "the LOx post's 37x75x37 hexahedra refined 4x per axis, 6 tetrahedra "
                          "each (37*75*37*64*6)"},
                 about="the NASA LOx post refined 4x per axis, linear tetrahedra"),
}


# --------------------------------------------------------------------------------------------
# Sizes

def scaled_grid(spec: Spec, scale: float, grid=None) -> tuple:
    grid = tuple(int(n) for n in (grid or spec.grid))
    if scale != 1.0:
        f = scale ** (1.0 / 3.0)
        grid = tuple(max(1, int(round(n * f))) for n in grid)
    grid = list(grid)
    grid[spec.slab_axis] = max(grid[spec.slab_axis], spec.pieces)
    return tuple(grid)


def slab_layers(n: int, pieces: int) -> list:
    base, extra = divmod(n, pieces)
    return [base + (s < extra) for s in range(pieces)]


def cells_per_hex(kind: str) -> int:
    return 1 if kind == "hex" else 6


def nodes_per_cell(kind: str) -> int:
    return {"hex": 8, "tet": 4, "qtet": 10}[kind]


def piece_counts(kind: str, grid: tuple, axis: int, layers: list) -> list:
    """(cells, nodes) of each slab."""
    out = []
    for c in layers:
        cells_ = list(grid)
        cells_[axis] = c
        hexes = int(np.prod(cells_))
        if kind == "qtet":
            nodes = int(np.prod([2 * n + 1 for n in cells_]))
        else:
            nodes = int(np.prod([n + 1 for n in cells_]))
        out.append((hexes * cells_per_hex(kind), nodes))
    return out


# --------------------------------------------------------------------------------------------
# The source grid and its refinement

def load_source(spec: Spec, data: Path):
    """The source as one (nk, nj, ni, C) float64 array: x, y, z, then the fields' components;
    with the source's dims (ni, nj, nk), whether it is left-handed, and its field ranges."""
    grid_path, q_path = data / spec.grid_file, data / spec.q_file
    for p in (grid_path, q_path):
        if not p.is_file():
            raise SystemExit(f"{p}: not found (set --data or PBVR_DATA to the shared data)")
    mesh = read_plot3d(grid_path, q_path)
    (ni, nj, nk), = mesh.metadata["dims"]
    iblank = mesh.point_data.get("iblank")
    if iblank is not None and (iblank == 0).any():
        raise SystemExit(f"{grid_path}: {int((iblank == 0).sum())} points with iblank 0 (holes): "
                         "pbvr drops the cells touching them, which this script does not do")
    q = np.stack([mesh.point_data["density"], *mesh.point_data["momentum"].T,
                  mesh.point_data["energy"]])
    columns = [mesh.points[:, 0], mesh.points[:, 1], mesh.points[:, 2]]
    ranges = {}
    for name, idx in spec.fields:
        columns += [q[i] for i in idx]
        values = q[idx[0]] if len(idx) == 1 else np.sqrt((q[list(idx)] ** 2).sum(axis=0))
        ranges[name] = [float(values.min()), float(values.max())]
    source = np.stack(columns, axis=1).reshape(nk, nj, ni, len(columns))
    return source, (ni, nj, nk), bool(mesh.metadata["left_handed"][0]), ranges


def limited_tangents(a: np.ndarray, axis: int) -> np.ndarray:
    """Catmull-Rom tangents along ``axis`` (unit parameter spacing), limited per component as
    in Fritsch-Carlson: zero where the neighbouring differences differ in sign or one is zero,
    at most three times the smaller one."""
    d = np.diff(a, axis=axis)
    n = a.shape[axis]
    before = np.take(d, np.r_[0, np.arange(n - 1)], axis=axis)
    after = np.take(d, np.r_[np.arange(n - 1), n - 2], axis=axis)
    limit = 3.0 * np.minimum(np.abs(before), np.abs(after))
    m = np.clip(0.5 * (before + after), -limit, limit)
    m[before * after <= 0] = 0.0
    return m


def hermite(a: np.ndarray, axis: int, u: np.ndarray) -> np.ndarray:
    """``a`` resampled along ``axis`` at the fractional indices ``u`` (0 <= u <= n-1) by the
    monotone piecewise-cubic Hermite interpolation of :func:`limited_tangents`."""
    n = a.shape[axis]
    seg = np.minimum(np.floor(u).astype(np.intp), n - 2)
    t = u - seg
    shape = [1] * a.ndim
    shape[axis] = len(u)
    w = [np.reshape(x, shape) for x in ((1 + 2 * t) * (1 - t) ** 2, t * (1 - t) ** 2,
                                        t * t * (3 - 2 * t), t * t * (t - 1))]
    m = limited_tangents(a, axis)
    out = w[0] * np.take(a, seg, axis=axis)
    out += w[1] * np.take(m, seg, axis=axis)
    out += w[2] * np.take(a, seg + 1, axis=axis)
    out += w[3] * np.take(m, seg + 1, axis=axis)
    return out


def refine_block(source: np.ndarray, params: list, chunk_points: int = 1 << 19) -> np.ndarray:
    """The source (nk, nj, ni, C) sampled at the tensor grid ``params`` = (u_i, u_j, u_k)
    (fractional source indices): a (len u_k, len u_j, len u_i, C) float32 array. The axes
    are done from the least to the most expanding; the last one chunk by chunk."""
    array_axis = {0: 2, 1: 1, 2: 0}  # grid axis -> axis of the (k, j, i, C) array
    growth = [len(params[g]) / source.shape[array_axis[g]] for g in range(3)]
    order = sorted(range(3), key=lambda g: growth[g])
    a = source
    for g in order[:2]:
        a = hermite(a, array_axis[g], params[g])
    last = array_axis[order[2]]
    shape = list(a.shape)
    shape[last] = len(params[order[2]])
    out = np.empty(shape, np.float32)
    chunk_axis = max((x for x in (0, 1, 2) if x != last), key=lambda x: a.shape[x])
    per_row = int(np.prod(shape[:3])) // max(1, shape[chunk_axis])
    step = max(1, chunk_points // max(1, per_row))
    for start in range(0, a.shape[chunk_axis], step):
        index = [slice(None)] * 4
        index[chunk_axis] = slice(start, start + step)
        out[tuple(index)] = hermite(a[tuple(index)], last, params[order[2]])
    return out


# --------------------------------------------------------------------------------------------
# Cells of one slab

def cell_offsets(kind: str, dims: tuple) -> np.ndarray:
    """Node-index offsets from a hexahedron's base node: (1, 8) for hexahedra, (6, 4) or (6, 10)
    for its tetrahedra; ``dims`` = the slab's node counts along i, j (i fastest)."""
    ni, nj = dims[0], dims[1]
    flat = lambda c: c[..., 0] + ni * (c[..., 1] + nj * c[..., 2])  # noqa: E731
    if kind == "hex":
        return flat(HEX_CORNERS)[None, :]
    if kind == "tet":
        return flat(HEX_CORNERS[HEX_TO_TETS])
    corners = HEX_CORNERS[HEX_TO_TETS]  # (6, 4, 3)
    lattice = np.concatenate([2 * corners] + [corners[:, [a]] + corners[:, [b]]
                                              for a, b in QTET_EDGES], axis=1)
    return flat(lattice)


def slab_cells(kind: str, cells: tuple, node_dims: tuple, dtype, left_handed: bool):
    """Connectivity (n_cells, nodes per cell) of a slab of ``cells`` = (a, b, c) hexahedra."""
    a, b, c = cells
    ni, nj = node_dims[0], node_dims[1]
    step = 2 if kind == "qtet" else 1
    ii = np.arange(a, dtype=dtype) * step
    jj = np.arange(b, dtype=dtype) * (step * ni)
    kk = np.arange(c, dtype=dtype) * (step * ni * nj)
    base = (kk[:, None, None] + jj[None, :, None] + ii[None, None, :]).reshape(-1)
    offs = cell_offsets(kind, node_dims).astype(dtype)
    if kind == "hex" and left_handed:
        offs = offs[:, LEFT_HANDED_HEX]
    conn = base[:, None, None] + offs[None, :, :]
    return conn.reshape(-1, offs.shape[1])


def orient_tetrahedra(conn: np.ndarray, points: np.ndarray, kind: str,
                      chunk: int = 1 << 17) -> int:
    """Swap vertices 1 and 2 (and their midpoints) of every negatively oriented tetrahedron
    (``(v1-v0) . ((v2-v0) x (v3-v0)) < 0``, in float64 from the written float32 points); the
    number swapped."""
    perm = FLIP_TETRA if kind == "tet" else FLIP_QUADRATIC_TETRA
    flipped = 0
    for start in range(0, conn.shape[0], chunk):
        part = conn[start:start + chunk]
        p = [points[part[:, v]].astype(np.float64) for v in range(4)]
        det = np.einsum("ij,ij->i", p[1] - p[0], np.cross(p[2] - p[0], p[3] - p[0]))
        bad = np.flatnonzero(det < 0)
        if bad.size:
            part[bad] = part[bad][:, perm]
            flipped += int(bad.size)
    return flipped


# --------------------------------------------------------------------------------------------
# VTK XML

class Layout:
    """The DataArrays of a file, their offsets in the appended section and its XML head."""

    def __init__(self, n_points: int, n_cells: int, npc: int, fields, conn_type):
        self.n_points, self.n_cells = n_points, n_cells
        self.arrays = []  # (section, name, VTK type, components, bytes)
        for name, comps in fields:
            self.arrays.append(("PointData", name, "Float32", comps, 4 * comps * n_points))
        self.arrays.append(("Points", "Points", "Float32", 3, 12 * n_points))
        width = 4 if conn_type == "Int32" else 8
        self.arrays.append(("Cells", "connectivity", conn_type, 1,
                            width * npc * n_cells))
        self.arrays.append(("Cells", "offsets", "Int64", 1, 8 * n_cells))
        self.arrays.append(("Cells", "types", "UInt8", 1, n_cells))
        self.offsets, pos = {}, 0
        for arr in self.arrays:
            self.offsets[arr[1]] = pos
            pos += 8 + arr[4]
        self.appended_bytes = pos
        scalars = next((n for n, c in fields if c == 1), None)
        vectors = next((n for n, c in fields if c == 3), None)
        attrs = (f' Scalars="{scalars}"' if scalars else "") + \
                (f' Vectors="{vectors}"' if vectors else "")
        lines = ['<?xml version="1.0"?>',
                 '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
                 'header_type="UInt64">',
                 "  <UnstructuredGrid>",
                 f'    <Piece NumberOfPoints="{n_points}" NumberOfCells="{n_cells}">']
        for section, tag_attrs in (("PointData", attrs), ("CellData", ""), ("Points", ""),
                                   ("Cells", "")):
            lines.append(f"      <{section}{tag_attrs}>")
            for sec, name, vtype, comps, _ in self.arrays:
                if sec == section:
                    nc = f' NumberOfComponents="{comps}"' if comps > 1 else ""
                    lines.append(f'        <DataArray type="{vtype}" Name="{name}"{nc} '
                                 f'format="appended" offset="{self.offsets[name]}"/>')
            lines.append(f"      </{section}>")
        lines += ["    </Piece>", "  </UnstructuredGrid>", '  <AppendedData encoding="raw">',
                  "   _"]
        self.head = "\n".join(lines).encode("ascii")
        self.tail = b"\n  </AppendedData>\n</VTKFile>\n"
        self.data_start = len(self.head)  # the first byte after "_"
        self.size = self.data_start + self.appended_bytes + len(self.tail)

    def position(self, name: str) -> int:
        """File position of the first data byte of array ``name`` (after its byte count)."""
        return self.data_start + self.offsets[name] + 8


def pvtu_text(fields, sources) -> str:
    scalars = next((n for n, c in fields if c == 1), None)
    vectors = next((n for n, c in fields if c == 3), None)
    attrs = (f' Scalars="{scalars}"' if scalars else "") + \
            (f' Vectors="{vectors}"' if vectors else "")
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="PUnstructuredGrid" version="1.0" byte_order="LittleEndian" '
             'header_type="UInt64">',
             '  <PUnstructuredGrid GhostLevel="0">',
             f"    <PPointData{attrs}>"]
    for name, comps in fields:
        nc = f' NumberOfComponents="{comps}"' if comps > 1 else ""
        lines.append(f'      <PDataArray type="Float32" Name="{name}"{nc}/>')
    lines += ["    </PPointData>", "    <PCellData>", "    </PCellData>", "    <PPoints>",
              '      <PDataArray type="Float32" Name="Points" NumberOfComponents="3"/>',
              "    </PPoints>"]
    lines += [f'    <Piece Source="{s}"/>' for s in sources]
    lines += ["  </PUnstructuredGrid>", "</VTKFile>", ""]
    return "\n".join(lines)


def pwrite_all(fd: int, data, pos: int) -> None:
    view = memoryview(data).cast("B")
    while len(view):
        n = os.pwrite(fd, view, pos)
        view, pos = view[n:], pos + n


def write_piece(path: Path, layout: Layout, arrays: dict) -> int:
    """Write one complete file (temporary name, then renamed); its size."""
    tmp = path.with_name(f".{path.name}.part")
    try:
        with open(tmp, "wb") as f:
            f.write(layout.head)
            for _, name, _, _, nbytes in layout.arrays:
                data = np.ascontiguousarray(arrays[name])
                assert data.nbytes == nbytes, (name, data.nbytes, nbytes)
                f.write(np.uint64(nbytes).tobytes())
                f.write(memoryview(data).cast("B"))
            f.write(layout.tail)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
    return layout.size


def write_text(path: Path, text: str) -> int:
    """Write a small file under a temporary name, then rename it; its size."""
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path.stat().st_size


class SingleFile:
    """The one-piece file, written piece by piece at precomputed positions."""

    def __init__(self, path: Path, layout: Layout, counts: list, nodes_per_cell: int,
                 conn_width: int, fields):
        self.path, self.layout = path, layout
        self.tmp = path.with_name(f".{path.name}.part")
        self.fd = os.open(self.tmp, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        os.ftruncate(self.fd, layout.size)
        pwrite_all(self.fd, layout.head, 0)
        for _, name, _, _, nbytes in layout.arrays:
            pwrite_all(self.fd, np.uint64(nbytes).tobytes(), layout.data_start
                       + layout.offsets[name])
        pwrite_all(self.fd, layout.tail, layout.data_start + layout.appended_bytes)
        cells = np.cumsum([0] + [c for c, _ in counts])
        nodes = np.cumsum([0] + [n for _, n in counts])
        self.cell_base, self.node_base = cells, nodes
        per_node = {name: 4 * comps for name, comps in fields}
        per_node["Points"] = 12
        per_cell = {"connectivity": conn_width * nodes_per_cell, "offsets": 8, "types": 1}
        self.starts = []
        for s in range(len(counts)):
            pos = {name: layout.position(name) + int(nodes[s]) * w for name, w in per_node.items()}
            pos.update({name: layout.position(name) + int(cells[s]) * w
                        for name, w in per_cell.items()})
            self.starts.append(pos)
        self.nodes_per_cell = nodes_per_cell

    def add(self, s: int, arrays: dict) -> None:
        for name, pos in self.starts[s].items():
            data = arrays[name]
            if name == "connectivity":
                data = data + data.dtype.type(self.node_base[s])
            elif name == "offsets":
                data = data + np.int64(self.cell_base[s] * self.nodes_per_cell)
            pwrite_all(self.fd, np.ascontiguousarray(data), pos)

    def close(self) -> int:
        os.close(self.fd)
        os.replace(self.tmp, self.path)
        return self.layout.size

    def abort(self) -> None:
        os.close(self.fd)
        self.tmp.unlink(missing_ok=True)


# --------------------------------------------------------------------------------------------
# Driver

def human(n: float, unit: str = "") -> str:
    for scale, prefix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(n) >= scale:
            return f"{n / scale:.2f} {prefix}{unit}"
    return f"{n:.0f} {unit}".rstrip()


def peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB


def generate(spec: Spec, out_dir: Path, *, scale: float = 1.0, single: bool = False,
             check: bool = False, data: Path = DATA, grid=None, quiet: bool = False) -> dict:
    t_start = time.perf_counter()
    log = (lambda *a: None) if quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    source, src_dims, left_handed, src_ranges = load_source(spec, data)
    grid = scaled_grid(spec, scale, grid)
    axis, kind, P = spec.slab_axis, spec.kind, spec.pieces
    layers = slab_layers(grid[axis], P)
    counts = piece_counts(kind, grid, axis, layers)
    n_cells = sum(c for c, _ in counts)
    n_nodes = sum(n for _, n in counts)
    npc = nodes_per_cell(kind)
    conn_type, conn_dtype = ("Int32", np.int32) if n_nodes <= 2 ** 31 - 1 else ("Int64", np.int64)
    vtk_type = {"hex": VTK_HEXAHEDRON, "tet": VTK_TETRA, "qtet": VTK_QUADRATIC_TETRA}[kind]
    fields = [(name, len(idx)) for name, idx in spec.fields]
    step = 2 if kind == "qtet" else 1
    src_cells = [d - 1 for d in src_dims]
    # fractional source indices of the refined nodes along each axis
    params = [np.arange(step * grid[g] + 1) * (src_cells[g] / (step * grid[g])) for g in range(3)]
    out_dir.mkdir(parents=True, exist_ok=True)
    width = len(str(P - 1))
    names = [f"{spec.name}_{s:0{width}d}.vtu" for s in range(P)]
    log(f"{spec.name}: {spec.about}; grid {grid[0]}x{grid[1]}x{grid[2]} cells from "
        f"{src_dims[0]}x{src_dims[1]}x{src_dims[2]} points, {P} slabs along {AXES[axis]}: "
        f"{human(n_cells)} cells, {human(n_nodes)} nodes -> {out_dir}")
    big = None
    if single:
        big = SingleFile(out_dir / f"{spec.name}.vtu", Layout(n_nodes, n_cells, npc, fields,
                                                               conn_type),
                         counts, npc, np.dtype(conn_dtype).itemsize, fields)
    written, flipped = 0, 0
    ranges = {name: [np.inf, -np.inf] for name, _ in fields}
    invalid = {"degenerate": 0, "inverted": 0}
    first_layer = 0
    try:
        for s in range(P):
            t0 = time.perf_counter()
            cells_ = list(grid)
            cells_[axis] = layers[s]
            sub = list(params)
            lo = step * first_layer
            sub[axis] = params[axis][lo:lo + step * layers[s] + 1]
            first_layer += layers[s]
            block = refine_block(source, sub)  # (nk', nj', ni', C) float32
            node_dims = (block.shape[2], block.shape[1], block.shape[0])
            flat = block.reshape(-1, block.shape[3])
            arrays = {"Points": np.ascontiguousarray(flat[:, :3])}
            col = 3
            for name, comps in fields:
                arr = np.ascontiguousarray(flat[:, col:col + comps])
                arrays[name] = arr if comps > 1 else arr.reshape(-1)
                mag = arr[:, 0] if comps == 1 else np.sqrt((arr.astype(np.float64) ** 2).sum(1))
                ranges[name] = [min(ranges[name][0], float(mag.min())),
                                max(ranges[name][1], float(mag.max()))]
                col += comps
            del block, flat
            conn = slab_cells(kind, tuple(cells_), node_dims, conn_dtype, left_handed)
            if kind != "hex":
                flipped += orient_tetrahedra(conn, arrays["Points"], kind)
            nc = conn.shape[0]
            assert (nc, arrays["Points"].shape[0]) == counts[s], (nc, counts[s])
            arrays["connectivity"] = conn.reshape(-1)
            arrays["offsets"] = np.arange(npc, npc * nc + 1, npc, dtype=np.int64)
            arrays["types"] = np.full(nc, vtk_type, np.uint8)
            if check:
                bad = piece_invalid_cells(arrays, fields)
                invalid = {k: invalid[k] + bad[k] for k in invalid}
            written += write_piece(out_dir / names[s],
                                   Layout(counts[s][1], nc, npc, fields, conn_type), arrays)
            if big is not None:
                big.add(s, arrays)
            del arrays, conn
            dt = time.perf_counter() - t0
            log(f"piece {s + 1}/{P}: {human(nc)} cells, {human(counts[s][1])} nodes, {dt:.1f} s "
                f"({human(nc / dt)} cells/s)" + (f"; invalid so far {invalid}" if check else ""))
        if big is not None:
            written += big.close()
            big = None
    except BaseException:
        if big is not None:
            big.abort()
        raise
    pvtu = out_dir / f"{spec.name}.pvtu"
    written += write_text(pvtu, pvtu_text(fields, names))
    seconds = time.perf_counter() - t_start
    reference = spec.paper or spec.target
    rel = {k: (v / reference[k] - 1.0) for k, v in (("cells", n_cells), ("nodes", n_nodes))
           if k in reference}
    info = {
        "name": spec.name, "about": spec.about,
        "cell_type": {"hex": "HEXAHEDRON", "tet": "TETRA", "qtet": "QUADRATIC_TETRA"}[kind],
        "vtk_cell_type": vtk_type,
        "cells": n_cells, "nodes": n_nodes, "pieces": P,
        "grid_cells": list(grid), "slab_axis": AXES[axis], "slab_layers": layers,
        "piece_cells": [c for c, _ in counts], "piece_nodes": [n for _, n in counts],
        "node_lattice": "doubled (2N+1 per axis): edge midpoints" if kind == "qtet" else "N+1",
        "source": {"grid": str(data / spec.grid_file), "q": str(data / spec.q_file),
                   "dims": list(src_dims), "left_handed": left_handed},
        "refinement": [grid[g] / src_cells[g] for g in range(3)],
        "interpolation": "separable monotone cubic Hermite (Catmull-Rom tangents, "
                         "Fritsch-Carlson limited) in grid parameter space",
        "fields": {name: {"components": comps, "q": list(idx), "range": ranges[name],
                          "source_range": src_ranges[name],
                          "range_of": "values" if comps == 1 else "magnitude"}
                   for (name, idx), (_, comps) in zip(spec.fields, fields)},
        "flipped_cells": flipped,
        "paper": spec.paper, "target": spec.target or None, "relative_difference": rel,
        "scale": scale, "files": [pvtu.name] + names, "single": f"{spec.name}.vtu" if single
        else None, "connectivity_type": conn_type,
        "bytes_written": written, "seconds": seconds, "peak_rss_bytes": peak_rss_bytes(),
    }
    if check:
        info["invalid_cells"] = invalid
    write_text(out_dir / f"{spec.name}.json", json.dumps(info, indent=1) + "\n")
    diffs = ", ".join(f"{k} {100 * v:+.3f} %" for k, v in rel.items())
    log(f"{spec.name}: {n_cells:,} cells, {n_nodes:,} nodes in {P} pieces"
        + (f" (+ {spec.name}.vtu)" if single else "") + f"; {human(written, 'B')} written in "
        f"{seconds:.1f} s; peak RSS {human(info['peak_rss_bytes'], 'B')}; vs "
        f"{'paper' if spec.paper else 'target'}: {diffs}; {flipped} cells flipped"
        + (f"; invalid cells {invalid}" if check else ""))
    return info


def piece_invalid_cells(arrays: dict, fields) -> dict:
    import pbvr

    npc = int(arrays["offsets"][0])
    nc = arrays["types"].shape[0]
    mesh = pbvr.Mesh(arrays["Points"].astype(np.float64), arrays["types"],
                     np.arange(0, npc * nc + 1, npc, dtype=np.int64),
                     arrays["connectivity"].astype(np.int64))
    return pbvr.invalid_cells(mesh)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="make_large.py", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Write paper-scale meshes refined from the NASA PLOT3D datasets as VTK XML\n"
                    "pieces: DIR/NAME.pvtu, DIR/NAME_00.vtu ..., and DIR/NAME.json (counts).",
        epilog="meshes:\n" + "\n".join(
            f"  {n:5s} {s.about}:\n        {s.kind}, grid {'x'.join(map(str, s.grid))} cells, "
            f"{s.pieces} pieces" for n, s in SPECS.items())
        + "\n\nProgress goes to stderr, one line per piece, then a summary line. The script's\n"
          "docstring describes the refinement, the counts and the file format.")
    parser.add_argument("mesh", choices=sorted(SPECS), help="which mesh to make")
    parser.add_argument("dir", type=Path, help="output directory (created)")
    parser.add_argument("--single", action="store_true",
                        help="also write DIR/NAME.vtu holding all cells in one Piece (the "
                             "pieces' nodes and cells in piece order), streamed in the same pass")
    parser.add_argument("--scale", type=float, default=1.0, metavar="F",
                        help="scale the cell count by about F (e.g. 0.01), same structure and "
                             "piece count (default 1: the full size)")
    parser.add_argument("--grid", type=int, nargs=3, metavar=("NI", "NJ", "NK"),
                        help="cells along i, j, k instead of the built-in sizes (before --scale)")
    parser.add_argument("--check", action="store_true",
                        help="count pbvr's invalid cells (pbvr.invalid_cells) of every piece")
    parser.add_argument("--data", type=Path, default=DATA,
                        help=f"the shared datasets folder (default $PBVR_DATA or {DATA})")
    args = parser.parse_args(argv)
    if not args.scale > 0:
        parser.error("--scale must be positive")
    if args.grid and min(args.grid) < 1:
        parser.error("--grid sizes must be positive")
    generate(SPECS[args.mesh], args.dir, scale=args.scale, single=args.single, check=args.check,
             data=args.data, grid=args.grid)
    return 0


if __name__ == "__main__":
    sys.exit(main())
