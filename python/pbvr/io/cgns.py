"""CGNS files (``.cgns``): of the HDF5 flavour, read through h5py (``pip install pbvr[cgns]``),
or of the ADF flavour, read by :mod:`pbvr.io.adf` (the same node tree: :class:`_AdfNode`).

The CGNS/HDF5 mapping (CGNS File Mapping Manual, "SIDS-to-HDF5"): every node is an HDF5 group
with the attributes ``name``, ``label`` (the SIDS type, ``Zone_t``, ...) and ``type`` (the
data type: ``MT``, ``I4``, ``I8``, ``R4``, ``R8``, ``C1``); a node's data is the dataset
``" data"`` (a leading space) inside its group, its dimensions in the reverse (C) order of the
SIDS's Fortran order. What is read:

- every ``CGNSBase_t`` and every ``Zone_t`` in it; ``ZoneType`` ``Structured`` or
  ``Unstructured`` (zone sizes from the zone's data: vertices, cells);
- ``GridCoordinates`` ``CoordinateX/Y/Z`` (a 2-D base gets z = 0);
- **unstructured zones**: every ``Elements_t`` section (element type and size, then
  ``ElementRange`` and ``ElementConnectivity``, 1-based vertex numbers): ``TETRA_4``,
  ``PYRA_5``, ``PENTA_6``, ``HEXA_8``, ``TETRA_10``, ``HEXA_20`` and ``MIXED`` (each element's
  type code before its vertices; ``ElementStartOffset`` where the file has it). Other types
  (faces, edges, ``PYRA_14``, ``PENTA_15``, ``HEXA_27``, ...) are skipped and counted;
- **polyhedral zones**: ``NGON_n`` faces and ``NFACE_n`` cells (signed face numbers: negative
  where the face's normal points into the cell), with ``ElementStartOffset`` (CGNS 4) or each
  element's size before its entries (CGNS 3); the cells are made as an OpenFOAM polyMesh's
  (hexahedra, prisms, pyramids, tetrahedra recognised, other polyhedra split on their centres:
  :func:`_polyhedral_zone`). Node orders become VTK's: the CGNS ``PENTA_6`` is gmsh's wedge
  (``[0, 2, 1, 3, 5, 4]``), ``HEXA_20`` lists its vertical mid-edge nodes before the top ones
  like Exodus's; the others are VTK's;
- **structured zones**: ``NI x NJ x NK`` vertices, i fastest, become hexahedra
  (:func:`~pbvr.io.vts.structured_mesh`; ``tetrahedra=True`` splits them);
- ``FlowSolution_t`` nodes at ``Vertex`` (the default) or ``CellCenter`` (``GridLocation``):
  their ``DataArray_t`` children become point or cell fields (cell centres of an unstructured
  zone are the rows of its volume elements by element number); ``NAMEX/NAMEY/NAMEZ`` (or
  ``VelocityX``... ) are joined into vectors. Other locations are skipped;
- **rind planes** (``Rind_t`` under a ``FlowSolution_t`` or ``GridCoordinates_t``: ghost layers
  that structured solvers write around each zone, ``RindPlanes`` = ``[i_low, i_high, j_low,
  j_high, k_low, k_high]``, or ``[low, high]`` elements before and after an unstructured
  zone's): the arrays are read with their rind and the core of each kept
  (:func:`_strip_rind`), at the vertices and at the cell centres;
- **time steps**: ``BaseIterativeData_t`` (``TimeValues``) with each zone's
  ``ZoneIterativeData_t`` ``FlowSolutionPointers`` (and any other ``FlowSolution*Pointers``
  array, such as one for the cell-centre solutions) naming its solutions per step; ``time_step``
  picks one (default the last). Without them every ``FlowSolution_t`` is read (a field name
  repeated by a later solution gets the solution's name as a prefix);
- ``ZoneBC_t`` boundary conditions: names and types, listed by ``pbvr info``.

Zones are joined into one mesh (points not merged; fields that not every zone has are left out
with a warning); ``mesh.metadata`` has ``zones`` (name, type, cells; ``BASE/ZONE`` where the
file has several bases), ``bases`` (name, zones, cells), ``boundaries`` and the time steps
(those of the first base that has them). Each zone's cells, and each base's, are a cell zone
(``mesh.sets["cell_zones"]``, by the names above): ``--cell-zone`` picks zones or bases. A
file that is neither HDF5 nor ADF, or whose nodes contradict each other, is a one-line
:class:`~pbvr.errors.FormatError`.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from ..errors import FormatError, OptionError, PbvrError, PbvrWarning
from ..mesh import CellType, Mesh
from .cells import (EXODUS_TO_VTK, MALFORMED, count, mesh_from_blocks, mesh_from_vtk,
                    one_line, printable)

#: CGNS element type codes (SIDS ElementType_t) -> (name, nodes); 0 nodes: variable.
CGNS_TYPES = {
    2: ("NODE", 1), 3: ("BAR_2", 2), 4: ("BAR_3", 3), 5: ("TRI_3", 3), 6: ("TRI_6", 6),
    7: ("QUAD_4", 4), 8: ("QUAD_8", 8), 9: ("QUAD_9", 9), 10: ("TETRA_4", 4),
    11: ("TETRA_10", 10), 12: ("PYRA_5", 5), 13: ("PYRA_14", 14), 14: ("PENTA_6", 6),
    15: ("PENTA_15", 15), 16: ("PENTA_18", 18), 17: ("HEXA_8", 8), 18: ("HEXA_20", 20),
    19: ("HEXA_27", 27), 20: ("MIXED", 0), 21: ("PYRA_13", 13), 22: ("NGON_n", 0),
    23: ("NFACE_n", 0), 24: ("BAR_4", 4), 25: ("TRI_9", 9), 26: ("TRI_10", 10),
    27: ("QUAD_12", 12), 28: ("QUAD_16", 16), 29: ("TETRA_16", 16), 30: ("TETRA_20", 20),
    31: ("PYRA_21", 21), 32: ("PYRA_29", 29), 33: ("PYRA_30", 30), 34: ("PENTA_24", 24),
    35: ("PENTA_38", 38), 36: ("PENTA_40", 40), 37: ("HEXA_32", 32), 38: ("HEXA_56", 56),
    39: ("HEXA_64", 64), 40: ("BAR_5", 5), 41: ("TRI_12", 12), 42: ("TRI_15", 15),
    43: ("QUAD_P4_16", 16), 44: ("QUAD_25", 25), 45: ("TETRA_22", 22), 46: ("TETRA_34", 34),
    47: ("TETRA_35", 35), 48: ("PYRA_P4_29", 29), 49: ("PYRA_50", 50), 50: ("PYRA_55", 55),
    51: ("PENTA_33", 33), 52: ("PENTA_66", 66), 53: ("PENTA_75", 75), 54: ("HEXA_44", 44),
    55: ("HEXA_98", 98), 56: ("HEXA_125", 125),
}

#: CGNS codes pbvr reads -> its cell types.
KEPT = {10: CellType.TETRA, 12: CellType.PYRAMID, 14: CellType.WEDGE, 17: CellType.HEXAHEDRON,
        11: CellType.QUADRATIC_TETRA, 18: CellType.QUADRATIC_HEXAHEDRON}

#: CGNS order -> VTK order.
CGNS_ORDERS = {CellType.WEDGE: np.array([0, 2, 1, 3, 5, 4]), **EXODUS_TO_VTK}

#: Bytes of data per byte on disk beyond which a declared size is taken for damage.
_COMPRESSION_LIMIT = 1000


def _h5py(path):
    try:
        import h5py
    except ImportError:
        raise FormatError(f"{path}: reading CGNS files needs the h5py package "
                          f"(pip install 'pbvr[cgns]' or pip install h5py)") from None
    return h5py


def _str(value) -> str:
    if isinstance(value, np.ndarray):
        value = value.tobytes() if value.dtype.kind in "iuS" else str(value)
    if isinstance(value, (bytes, np.bytes_)):
        value = bytes(value).split(b"\x00", 1)[0].decode("utf-8", "replace")
    return printable(str(value), 120)


class _Node:
    """A CGNS node: an HDF5 group, its name, label and data."""

    def __init__(self, reader, group, name=None):
        self.r, self.g = reader, group
        attrs = group.attrs
        self.name = _str(attrs["name"]) if "name" in attrs else (name or "")
        self.label = _str(attrs["label"]) if "label" in attrs else ""

    def children(self, label=None):
        out = []
        for key in self.g:
            if key.startswith(" "):
                continue
            child = self.g.get(key)
            if child is None or not hasattr(child, "keys"):
                continue  # a dataset, or a dangling link
            node = _Node(self.r, child, key)
            if label is None or node.label == label:
                out.append(node)
        return out

    def child(self, name, label=None):
        for node in self.children(label):
            if node.name == name:
                return node
        return None

    def data(self, what=None):
        ds = self.g.get(" data")
        if ds is None or not hasattr(ds, "shape"):
            if what:
                self.r.fail(f"{what}: node {self.name!r} has no data")
            return None
        nbytes = int(np.prod(ds.shape, dtype=np.int64)) * ds.dtype.itemsize
        if nbytes > self.r.limit:
            self.r.fail(f"node {self.name!r} declares {nbytes:,} bytes of data, more than the "
                        f"file holds")
        return np.asarray(ds[()])

    def text(self) -> str:
        d = self.data()
        if d is None:
            return ""
        return _str(np.asarray(d).astype(np.uint8, copy=False).reshape(-1).tobytes()
                    if d.dtype.kind in "iu" else d)


class _AdfNode(_Node):
    """A CGNS node of an ADF file (:mod:`pbvr.io.adf`): the same view as an HDF5 group's."""

    def __init__(self, reader, node, label=None):
        self.r, self.n = reader, node
        self.name = printable(node.name, 120)
        self.label = printable(node.label if label is None else label, 120)

    def children(self, label=None):
        kids = []
        for c in self.n.children():
            try:
                kind = c.target_label  # a link's is its target's
            except FormatError:
                continue  # a dangling link, skipped as h5py skips one
            kids.append(_AdfNode(self.r, c, kind))
        return [k for k in kids if label is None or k.label == label]

    def data(self, what=None):
        d = self.n.values()
        if d is None and what:
            self.r.fail(f"{what}: node {self.name!r} has no data")
        return d


class _Reader:
    def __init__(self, path: Path, f):
        self.path, self.f = path, f
        self.limit = max(path.stat().st_size, 1) * _COMPRESSION_LIMIT + (64 << 20)

    def fail(self, message: str):
        raise FormatError(f"{self.path}: {message}")

    def root(self) -> _Node:
        from .adf import AdfFile

        return _AdfNode(self, self.f.root) if isinstance(self.f, AdfFile) else _Node(self, self.f, "")


def _open(path: Path):
    from .adf import AdfFile, is_adf

    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    if is_adf(path):
        return AdfFile(path)
    h5py = _h5py(path)
    try:
        return h5py.File(str(path), "r")
    except (OSError, ValueError, RuntimeError, KeyError, TypeError) as e:
        raise FormatError(f"{path}: not a CGNS file (neither HDF5 nor ADF: {one_line(e)})") from None


def _guarded(path: Path, work):
    f = _open(path)
    try:
        return work(_Reader(path, f))
    except PbvrError:
        raise
    except MemoryError:
        raise FormatError(f"{path}: malformed CGNS file (sizes beyond memory)") from None
    except MALFORMED + (RuntimeError, OSError, AttributeError) as e:
        raise FormatError(f"{path}: malformed CGNS file ({one_line(e)})") from None
    finally:
        f.close()


def _bases(r: _Reader) -> list:
    root = r.root()
    bases = root.children("CGNSBase_t")
    if not bases:
        r.fail("no CGNSBase_t node: not a CGNS file")
    return bases


def _steps(r: _Reader, base: _Node):
    """The times of a base's BaseIterativeData (None without one)."""
    for it in base.children("BaseIterativeData_t"):
        times = it.child("TimeValues")
        if times is not None:
            values = times.data()
            if values is not None:
                return [float(t) for t in np.asarray(values, dtype=np.float64).reshape(-1)]
        steps = it.data()
        if steps is not None and np.asarray(steps).size:
            return [float(i) for i in range(int(np.asarray(steps).reshape(-1)[0]))]
    return None


def cgns_times(path) -> list:
    """The times of a CGNS file's steps (its first base's BaseIterativeData; [] without)."""
    path = Path(path)
    return _guarded(path, lambda r: _steps(r, _bases(r)[0]) or [])


def read_cgns(path, time_step: int | None = None, *, tetrahedra: bool = False) -> Mesh:
    """The zones of the CGNS file ``path`` (HDF5 or ADF) joined into one mesh, with the fields of
    ``time_step`` where the file has steps (default: the last)."""
    path = Path(path)
    return _guarded(path, lambda r: _read(r, time_step, tetrahedra))


def _read(r: _Reader, time_step, tetrahedra: bool) -> Mesh:
    from .joining import join_pieces

    meshes, zones, boundaries = [], [], []
    times = None
    step = None
    bases = _bases(r)
    several = len(bases) > 1
    base_info, zone_cells = [], {}
    for base in bases:
        first_zone = len(zones)
        base_times = _steps(r, base)
        if base_times is not None and times is None:
            times = base_times
            if times:
                n = len(times)
                s = -1 if time_step is None else int(time_step)
                if not -n <= s < n:
                    raise OptionError(f"{r.path}: time step {s} out of range; the file has {n} "
                                      f"(0..{n - 1}, or -1 for the last)")
                step = s % n
        for zone in base.children("Zone_t"):
            mesh, info = _zone(r, base, zone, step, tetrahedra)
            if several:
                info["name"] = f"{base.name}/{info['name']}"
            zones.append(info)
            for bc in zone.children("ZoneBC_t"):
                for b in bc.children("BC_t"):
                    boundaries.append((b.name, b.text(), _bc_size(b)))
            if mesh is not None and mesh.n_cells:
                zone_cells.setdefault(info["name"], []).append(len(meshes))
                meshes.append(mesh)
        base_info.append({"name": base.name, "zones": len(zones) - first_zone,
                          "cells": sum(z["cells"] for z in zones[first_zone:]),
                          "meshes": [k for z in zones[first_zone:]
                                     for k in zone_cells.get(z["name"], [])]})
    if times is None and time_step is not None and int(time_step) not in (0, -1):
        raise OptionError(f"{r.path}: time step {time_step} out of range; the file stores no "
                          f"time steps")
    if not meshes:
        skipped = {}
        for z in zones:
            for k, n in z.get("skipped", {}).items():
                count(skipped, k, n)
        mesh = mesh_from_blocks(np.zeros((0, 3)), [], source=str(r.path), skipped=skipped)
    else:
        numbered = []
        first = 0
        for m in meshes:
            m.cell_ids = np.arange(first, first + m.n_cells, dtype=np.uint64)
            first += m.n_cells
            m.skipped = getattr(m, "skipped", {})
            numbered.append(m)
        if len(numbered) == 1:
            mesh = numbered[0]
        else:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                mesh = join_pieces(numbered, str(r.path), common_fields=True)
            for w in caught:
                warnings.warn(str(w.message).replace("piece", "zone"), PbvrWarning, stacklevel=4)
        skipped = {}
        for z in zones:
            for k, n in z.get("skipped", {}).items():
                count(skipped, k, n)
        mesh.skipped = skipped
    meta = {"format": "CGNS", "zones": [{k: v for k, v in z.items() if k != "skipped"}
                                        for z in zones],
            "bases": [{k: v for k, v in b.items() if k != "meshes"} for b in base_info]}
    if meshes:
        # Each zone's cells and each base's: the zones pbvr's --cell-zone picks.
        starts = np.cumsum([0] + [m.n_cells for m in meshes])
        span = lambda ks: np.concatenate([np.arange(starts[k], starts[k + 1]) for k in ks]) \
            if ks else np.zeros(0, np.int64)  # noqa: E731
        sets = {name: span(ks) for name, ks in zone_cells.items()}
        if several:
            sets.update({b["name"]: span(b["meshes"]) for b in base_info
                         if b["name"] not in sets})
        mesh.sets = {**(getattr(mesh, "sets", None) or {}), "cell_zones": sets}
    if boundaries:
        meta["boundaries"] = boundaries
    if times:
        meta.update(time_steps=len(times), time_step=step, time=times[step], times=times)
    mesh.metadata = meta
    mesh.source = str(r.path)
    return mesh


def _bc_size(bc: _Node) -> int:
    for name in ("PointList", "ElementList", "PointRange", "ElementRange"):
        node = bc.child(name)
        if node is not None:
            d = node.data()
            if d is None:
                continue
            d = np.asarray(d).reshape(-1)
            if "Range" in name and d.size >= 2:
                if d.size == 2:
                    return int(d[1] - d[0] + 1)
                half = d.size // 2  # structured range: (2, index dim) reversed
                lo, hi = np.asarray(node.data()).reshape(2, half)
                return int(np.prod(np.abs(hi - lo) + 1))
            return int(d.size)
    return 0


def _zone_type(zone: _Node) -> str:
    node = zone.child("ZoneType")
    return node.text() if node is not None else "Unstructured"


def _rind(r, node: _Node, index_dim: int, what: str) -> np.ndarray:
    """The rind planes of a ``FlowSolution_t`` or ``GridCoordinates_t`` (SIDS ``Rind_t``:
    ``RindPlanes``, a low and a high count per index direction, i first), as an
    ``(index_dim, 2)`` array; zeros without a ``Rind_t``."""
    for rind in node.children("Rind_t"):
        d = rind.data()
        if d is None:
            continue
        d = np.asarray(d).reshape(-1)
        if d.dtype.kind not in "iu" or d.size != 2 * index_dim or np.any(d < 0) or \
                np.any(d > 1 << 20):
            r.fail(f"{what}: {node.name}/{rind.name}: RindPlanes {printable(str(d.tolist()), 60)} "
                   f"(expected {2 * index_dim} counts >= 0)")
        return d.astype(np.int64).reshape(index_dim, 2)
    return np.zeros((index_dim, 2), np.int64)


def _strip_rind(r, d: np.ndarray, core: tuple, rind: np.ndarray, what: str, unit: str):
    """The values of ``d`` inside its rind: ``core`` is the array's extent without rind in C
    order (``(nk, nj, ni)`` or ``(n,)``), ``rind`` the planes in SIDS order (i first), so the
    array holds ``(nk + k_low + k_high, nj + ..., ni + ...)`` values, i fastest."""
    planes = rind[::-1]  # C order: k, j, i
    padded = tuple(int(n + lo + hi) for n, (lo, hi) in zip(core, planes))
    total = int(np.prod(padded, dtype=np.int64))
    n = int(np.prod(core, dtype=np.int64))
    if d.size != total:
        with_rind = f" with rind planes {rind.reshape(-1).tolist()} ({total} values)" \
            if rind.any() else ""
        r.fail(f"{what} has {d.size} values for {n} {unit}{with_rind}")
    if not rind.any():
        return d.reshape(-1)
    inner = tuple(slice(int(lo), int(lo + c)) for c, (lo, _) in zip(core, planes))
    return np.ascontiguousarray(d.reshape(padded)[inner]).reshape(-1)


def _coordinates(r: _Reader, zone: _Node, n: int, what: str, core=None) -> np.ndarray:
    """The zone's vertices; ``core``: a structured zone's vertex extent in C order (its
    coordinates may carry rind planes), else None."""
    grids = zone.children("GridCoordinates_t")
    grid = next((g for g in grids if g.name == "GridCoordinates"), grids[0] if grids else None)
    if grid is None:
        r.fail(f"{what}: no GridCoordinates")
    core = (n,) if core is None else tuple(core)
    rind = _rind(r, grid, len(core), what)
    axes = []
    for a in "XYZ":
        node = grid.child(f"Coordinate{a}")
        if node is None:
            axes.append(None)
            continue
        d = np.asarray(node.data(f"{what}: Coordinate{a}"), dtype=np.float64).reshape(-1)
        axes.append(_strip_rind(r, d, core, rind, f"{what}: Coordinate{a}", "vertices"))
    if axes[0] is None:
        r.fail(f"{what}: no CoordinateX")
    return np.column_stack([a if a is not None else np.zeros(n) for a in axes])


def _zone(r: _Reader, base: _Node, zone: _Node, step, tetrahedra: bool):
    from .vts import check_dims, structured_mesh

    what = f"zone {zone.name!r}"
    kind = _zone_type(zone)
    size = zone.data(what)
    if size is None:
        r.fail(f"{what}: no zone size")
    size = np.asarray(size, dtype=np.int64)
    info = {"name": zone.name, "type": kind, "cells": 0, "read": True}
    solutions = _solutions(r, zone, step)
    if kind == "Structured":
        # (3, index dim) in C order: vertices, cells, boundary vertices.
        size = size.reshape(size.shape[0], -1) if size.ndim == 2 else size.reshape(3, -1)
        dims = tuple(int(d) for d in size[0])
        if len(dims) != 3:
            info.update(read=False, why=f"a {len(dims)}-D structured zone")
            return None, info
        dims = check_dims(r.path, dims)
        n = dims[0] * dims[1] * dims[2]
        points = _coordinates(r, zone, n, what, dims[::-1])
        cells = (dims[0] - 1) * (dims[1] - 1) * (dims[2] - 1)
        pf, cf = _fields(r, solutions, n, cells, what, extent=dims[::-1])
        mesh = structured_mesh(r.path, [(dims, points, pf, cf)], tetrahedra=tetrahedra)
        info.update(type=f"structured {dims[0]}x{dims[1]}x{dims[2]}", cells=mesh.n_cells)
        return mesh, info
    if kind != "Unstructured":
        r.fail(f"{what}: ZoneType {kind!r} (expected Structured or Unstructured)")
    flat = size.reshape(-1)
    if flat.size < 2:
        r.fail(f"{what}: zone size {flat.tolist()} (expected vertices, cells, ...)")
    n_vertices, n_cells = int(flat[0]), int(flat[1])
    points = _coordinates(r, zone, n_vertices, what)
    blocks, numbers, skipped = [], [], {}
    sections = zone.children("Elements_t")
    if any(_element_code(r, s, what) == NFACE_N for s in sections):
        return _polyhedral_zone(r, zone, what, points, n_cells, sections, solutions, info)
    for section in sorted(sections, key=lambda sec: _range_start(sec)):  # by element number
        _section(r, section, n_vertices, blocks, numbers, skipped, what)
    info["skipped"] = skipped
    # The cells in element-number order (a MIXED section's types interleaved).
    numbers = np.concatenate(numbers) if numbers else np.zeros(0, np.int64)
    order = np.argsort(numbers, kind="stable")
    types = np.concatenate([np.full(len(c), int(t), np.uint8) for t, c in blocks]) \
        if blocks else np.zeros(0, np.uint8)
    sizes = np.concatenate([np.full(len(c), c.shape[1], np.int64) for _, c in blocks]) \
        if blocks else np.zeros(0, np.int64)
    flat = np.concatenate([c.reshape(-1) for _, c in blocks]) if blocks else np.zeros(0, np.int64)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    sizes, starts, types = sizes[order], starts[order], types[order]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    conn = flat[np.repeat(starts - offsets[:-1], sizes) + np.arange(int(offsets[-1]))]
    pf, cf = _fields(r, solutions, n_vertices, n_cells, what, [numbers[order]])
    mesh = mesh_from_vtk(points, types, offsets, conn, pf, cf, source=str(r.path))
    mesh.skipped = skipped
    info.update(type="unstructured", cells=mesh.n_cells)
    return mesh, info


#: The polygon and polyhedron element types.
NGON_N, NFACE_N = 22, 23


def _element_code(r, section: _Node, what: str) -> int:
    head = np.asarray(section.data(f"{what}: section {section.name!r}"), dtype=np.int64).reshape(-1)
    if head.size < 1:
        r.fail(f"{what}: section {section.name!r} has no element type")
    return int(head[0])


def _variable_section(r, section: _Node, what: str) -> tuple:
    """``(first element number, offsets, entries)`` of a section of elements of varying size
    (NGON_n, NFACE_n): ``ElementStartOffset`` with the entries (CGNS 4), or, without it, each
    element's size before its entries (CGNS 3)."""
    rng = section.child("ElementRange")
    conn_node = section.child("ElementConnectivity")
    if rng is None or conn_node is None:
        r.fail(f"{what}: section {section.name!r} needs ElementRange and ElementConnectivity")
    lo, hi = (int(x) for x in np.asarray(rng.data(f"{what}: ElementRange"),
                                         dtype=np.int64).reshape(-1)[:2])
    n = hi - lo + 1
    conn = np.asarray(conn_node.data(f"{what}: ElementConnectivity"), dtype=np.int64).reshape(-1)
    if n < 0 or n > conn.size:  # (every element has an entry at least)
        r.fail(f"{what}: section {section.name!r} has ElementRange {lo}..{hi} for "
               f"{conn.size} connectivity entries")
    offsets = _start_offsets(r, section, n, conn, what)
    if offsets is not None:
        return lo, offsets, conn
    offsets, keep, pos = np.zeros(n + 1, np.int64), np.ones(conn.size, bool), 0
    for e in range(n):
        if pos >= conn.size or conn[pos] < 1:
            r.fail(f"{what}: section {section.name!r} ends or has an empty element at its "
                   f"element {e + 1} of {n}")
        keep[pos] = False
        offsets[e + 1] = offsets[e] + conn[pos]
        pos += int(conn[pos]) + 1
    if pos != conn.size:
        r.fail(f"{what}: section {section.name!r} has {conn.size} entries, its {n} elements use {pos}")
    return lo, offsets, conn[keep]


def _start_offsets(r, section: _Node, n: int, conn, what: str):
    """A section's ``ElementStartOffset`` (``n + 1`` increasing offsets into its ``conn``), or
    None where it has none."""
    start = section.child("ElementStartOffset")
    if start is None:
        return None
    offsets = np.asarray(start.data(f"{what}: ElementStartOffset"), np.int64).reshape(-1)
    if offsets.size != n + 1 or offsets[0] != 0 or offsets[-1] != conn.size or \
            np.any(np.diff(offsets) < 1):
        r.fail(f"{what}: section {section.name!r}: ElementStartOffset does not fit its "
               f"{conn.size} connectivity entries")
    return offsets


def _polyhedral_zone(r, zone: _Node, what: str, points, n_cells: int, sections, solutions, info):
    """An unstructured zone of polyhedra: ``NGON_n`` sections (faces: 1-based vertices,
    counter-clockwise seen from the side their normal points to) and ``NFACE_n`` sections
    (cells: their faces' element numbers, negative where the face's normal points into the
    cell). Each face is given to the cell it points out of (and the other cell as its
    neighbour, or flipped for a boundary face that points in) and the cells are made as an
    OpenFOAM polyMesh's are (:func:`pbvr.io.openfoam.polymesh_cells`: hexahedra, prisms,
    pyramids and tetrahedra recognised, other polyhedra split on their centres). Point fields
    at the added centres are the means of the points they are the centre of; cell fields
    follow each piece's polyhedron. Other element sections of the zone are skipped."""
    from .polyhedra import polymesh_cells

    n_vertices = len(points)
    skipped = {}
    faces, cells = [], []
    for s in sections:
        code = _element_code(r, s, what)
        if code == NGON_N:
            faces.append(_variable_section(r, s, what))
        elif code == NFACE_N:
            cells.append(_variable_section(r, s, what))
        else:
            name = CGNS_TYPES.get(code, (f"element_type_{code}", 0))[0]
            rng = np.asarray(s.child("ElementRange").data(), np.int64).reshape(-1) \
                if s.child("ElementRange") is not None else np.zeros(2, np.int64)
            count(skipped, name.lower(), int(rng[1] - rng[0] + 1))
    if not faces:
        r.fail(f"{what}: NFACE_n cells without an NGON_n section of faces")
    faces.sort(key=lambda f: f[0])
    cells.sort(key=lambda c: c[0])
    # Faces in element-number order: number -> row.
    face_lo = np.array([f[0] for f in faces])
    face_n = np.array([f[1].size - 1 for f in faces])
    face_base = np.concatenate([[0], np.cumsum(face_n)[:-1]])
    f_offsets = np.concatenate([[0]] + [f[1][1:] + sum(g[2].size for g in faces[:k])
                                        for k, f in enumerate(faces)]).astype(np.int64)
    f_labels = np.concatenate([f[2] for f in faces]) - 1
    if f_labels.size and (f_labels.min() < 0 or f_labels.max() >= n_vertices):
        r.fail(f"{what}: NGON_n faces name vertices outside 1..{n_vertices}")
    refs = np.concatenate([c[2] for c in cells])
    sizes = np.concatenate([np.diff(c[1]) for c in cells])
    cell_of = np.repeat(np.arange(sizes.size), sizes)
    number = np.abs(refs)
    sec = np.searchsorted(face_lo, number, side="right") - 1
    local = number - face_lo[np.maximum(sec, 0)]
    if np.any(refs == 0) or np.any(sec < 0) or np.any(local >= face_n[np.maximum(sec, 0)]):
        r.fail(f"{what}: NFACE_n cells name faces that no NGON_n section has")
    face = face_base[sec] + local
    n_faces = int(face_n.sum())
    uses = np.bincount(face, minlength=n_faces)
    if np.any(uses > 2):
        r.fail(f"{what}: NGON_n face {int(np.flatnonzero(uses > 2)[0]) + 1} belongs to more than two cells")
    out = refs > 0
    # Per used face: the cell it points out of (owner) and the other one (neighbour, or -1).
    owner = np.full(n_faces, -1, np.int64)
    inner = np.full(n_faces, -1, np.int64)
    np.put(owner, face[out], cell_of[out])
    np.put(inner, face[~out], cell_of[~out])
    both = (owner >= 0) & (inner >= 0)
    if np.any((uses == 2) & ~both):
        r.fail(f"{what}: a face shared by two NFACE_n cells points out of both or into both")
    flip = (owner < 0) & (inner >= 0)  # a boundary face pointing into its cell
    owner[flip], inner[flip] = inner[flip], -1
    internal, boundary = np.flatnonzero(both), np.flatnonzero((uses == 1))
    order = np.concatenate([internal, boundary])
    lengths = np.diff(f_offsets)[order]
    new_offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    # The faces' loops in that order, the turned ones reversed (index arithmetic, no loop).
    j = np.arange(int(new_offsets[-1])) - np.repeat(new_offsets[:-1], lengths)
    n_rep = np.repeat(lengths, lengths)
    j = np.where(np.repeat(flip[order], lengths), n_rep - 1 - j, j)
    new_labels = f_labels[np.repeat(f_offsets[order], lengths) + j]
    pts, types, c_offsets, conn, origin, (split, pieces), sources = polymesh_cells(
        points, new_offsets, new_labels, owner[order], inner[internal], f"{r.path}: {what}")
    if sizes.size != n_cells:
        r.fail(f"{what}: {sizes.size} NFACE_n cells for a zone of {n_cells} cells")
    numbers = np.concatenate([c[0] + np.arange(np.diff(c[1]).size) for c in cells])
    pf, cf = _fields(r, solutions, n_vertices, n_cells, what, [numbers])
    if sources:
        pf = {k: np.concatenate([v, np.stack([v[list(s)].mean(axis=0) for s in sources])])
              for k, v in pf.items()}
    cf = {k: v[origin] for k, v in cf.items()}
    mesh = mesh_from_vtk(pts, types, c_offsets, conn, pf, cf, source=str(r.path))
    mesh.skipped = skipped
    info.update(type="unstructured (polyhedra)", cells=mesh.n_cells, skipped=skipped,
                polyhedra=int(sizes.size), split=(int(split), int(pieces)))
    return mesh, info


def _range_start(section: _Node) -> int:
    rng = section.child("ElementRange")
    d = None if rng is None else rng.data()
    return int(np.asarray(d).reshape(-1)[0]) if d is not None and np.size(d) else 0


def _section(r, section, n_vertices, blocks, numbers, skipped, what):
    head = section.data(f"{what}: section {section.name!r}")
    head = np.asarray(head, dtype=np.int64).reshape(-1)
    if head.size < 1:
        r.fail(f"{what}: section {section.name!r} has no element type")
    code = int(head[0])
    name, k = CGNS_TYPES.get(code, (f"element_type_{code}", -1))
    rng = section.child("ElementRange")
    if rng is None:
        r.fail(f"{what}: section {section.name!r} has no ElementRange")
    lo, hi = (int(x) for x in np.asarray(rng.data(f"{what}: ElementRange"),
                                         dtype=np.int64).reshape(-1)[:2])
    count_ = hi - lo + 1
    if count_ < 0:
        r.fail(f"{what}: section {section.name!r} has ElementRange {lo}..{hi}")
    conn_node = section.child("ElementConnectivity")
    if conn_node is None:
        r.fail(f"{what}: section {section.name!r} has no ElementConnectivity")
    if code not in KEPT and code != 20:
        count(skipped, name.lower(), count_)
        return
    conn = np.asarray(conn_node.data(f"{what}: ElementConnectivity"), dtype=np.int64).reshape(-1)
    if code in KEPT:
        if conn.size != count_ * k:
            r.fail(f"{what}: section {section.name!r} ({name}) has {conn.size} connectivity "
                   f"entries for {count_} elements of {k} nodes")
        _add(r, blocks, numbers, KEPT[code], conn.reshape(count_, k), lo + np.arange(count_),
             n_vertices, what)
        return
    # MIXED: [type, nodes..., type, nodes..., ...]
    offsets = _start_offsets(r, section, count_, conn, what)
    if offsets is not None:
        starts = offsets[:-1]
    else:
        starts = np.empty(count_, np.int64)
        pos = 0
        sizes = {c: n for c, (_, n) in CGNS_TYPES.items()}
        for e in range(count_):
            if pos >= conn.size:
                r.fail(f"{what}: section {section.name!r} (MIXED) ends after {e} of {count_} "
                       f"elements")
            starts[e] = pos
            n = sizes.get(int(conn[pos]), 0)
            if n <= 0:
                r.fail(f"{what}: section {section.name!r} (MIXED) has element type code "
                       f"{int(conn[pos])} at entry {pos}")
            pos += n + 1
        if pos != conn.size:
            r.fail(f"{what}: section {section.name!r} (MIXED) has {conn.size} entries, its "
                   f"elements use {pos}")
    codes = conn[starts]
    for c in np.unique(codes):
        c = int(c)
        sel = np.flatnonzero(codes == c)
        cname, k = CGNS_TYPES.get(c, (f"element_type_{c}", 0))
        if c not in KEPT:
            count(skipped, cname.lower(), sel.size)
            continue
        idx = starts[sel][:, None] + 1 + np.arange(k)
        if idx.size and idx.max() >= conn.size:
            r.fail(f"{what}: section {section.name!r} (MIXED) is shorter than its elements")
        _add(r, blocks, numbers, KEPT[c], conn[idx], lo + sel, n_vertices, what)


def _add(r, blocks, numbers, ctype, conn, element_numbers, n_vertices, what):
    conn = conn - 1
    if conn.size and (conn.min() < 0 or conn.max() >= n_vertices):
        r.fail(f"{what}: {ctype.name} connectivity outside vertices 1..{n_vertices}")
    perm = CGNS_ORDERS.get(ctype)
    blocks.append((ctype, conn if perm is None else conn[:, perm]))
    numbers.append(np.asarray(element_numbers, dtype=np.int64))


def _solutions(r: _Reader, zone: _Node, step) -> list:
    """The FlowSolution nodes to read: those the step's pointers name (every
    ``FlowSolution*Pointers`` array of the zone's ZoneIterativeData), or all."""
    sols = zone.children("FlowSolution_t")
    if step is None:
        return sols
    names = []
    for it in zone.children("ZoneIterativeData_t"):
        for pointers in it.children():
            if not re.fullmatch(r"FlowSolution\w*Pointers", pointers.name):
                continue
            d = pointers.data()
            if d is None:
                continue
            d = np.asarray(d)
            rows = d.reshape(d.shape[0], -1) if d.ndim >= 2 else d.reshape(1, -1)
            if step >= rows.shape[0]:
                r.fail(f"zone {zone.name!r}: {pointers.name} has {rows.shape[0]} entries, no "
                       f"step {step}")
            row = np.asarray(rows[step])
            names.append(_str(row.astype(np.uint8).tobytes() if row.dtype.kind in "iu"
                              else row.tobytes()).strip())
    if not names:
        return sols
    names = [n for n in names if n.lower() != "null"]  # (SIDS: no solution at this step)
    chosen = [s for s in sols if s.name in names]
    missing = [n for n in names if n and n not in {s.name for s in sols}]
    if missing:
        r.fail(f"zone {zone.name!r}: step {step} names the solution {missing[0]!r}, which the "
               f"zone does not have")
    return chosen


def _location(sol: _Node) -> str:
    node = sol.child("GridLocation")
    return node.text() if node is not None else "Vertex"


def _fields(r, solutions, n_vertices, n_cells, what, numbers=None, extent=None):
    """Point and cell fields of ``solutions`` (their rind planes stripped); ``numbers``
    (unstructured): the element numbers of the kept cells, block by block, whose rows a
    cell-centre array gives; ``extent``: a structured zone's vertex extent in C order."""
    pf, cf = {}, {}
    rows = None if numbers is None else (np.concatenate(numbers) - 1 if numbers
                                         else np.zeros(0, np.int64))
    for sol in solutions:
        loc = _location(sol)
        if loc not in ("Vertex", "CellCenter"):
            continue
        target = pf if loc == "Vertex" else cf
        expected = n_vertices if loc == "Vertex" else n_cells
        if extent is None:
            core = (expected,)
        else:
            core = tuple(extent) if loc == "Vertex" else tuple(e - 1 for e in extent)
        rind = _rind(r, sol, len(core), what)
        for arr in sol.children("DataArray_t"):
            d = arr.data()
            if d is None or d.dtype.kind not in "iuf":
                continue
            d = _strip_rind(r, np.asarray(d).reshape(-1), core, rind,
                            f"{what}: {sol.name}/{arr.name}",
                            "vertices" if loc == "Vertex" else "cells")
            if loc == "CellCenter" and rows is not None:
                d = d[_cell_rows(r, rows, d.size, f"{what}: {sol.name}/{arr.name}")]
            name = arr.name if arr.name not in target else f"{sol.name}/{arr.name}"
            target[name] = d
    return _vectors(pf), _vectors(cf)


def _cell_rows(r, numbers: np.ndarray, n: int, what: str) -> np.ndarray:
    """The rows of a cell-centre array of ``n`` values for the kept elements of numbers
    ``numbers`` (0-based): the volume elements come first (numbers 1..n), else the array
    follows the kept elements in number order."""
    if not numbers.size or numbers.max() < n:
        return numbers
    order = np.argsort(numbers, kind="stable")
    if numbers.size == n:
        rows = np.empty(n, np.int64)
        rows[order] = np.arange(n)
        return rows
    r.fail(f"{what}: {n} cell-centre values do not match the {numbers.size} volume elements")


def _vectors(values: dict) -> dict:
    """``NAMEX NAMEY NAMEZ`` joined into vectors ``NAME``, where the x component was."""
    out, used = {}, set()
    joined = {}
    for name in values:
        m = re.fullmatch(r"(.+?)(_?)([Xx])", name)
        if not m:
            continue
        base, sep, x = m.groups()
        y, z = ("y", "z") if x == "x" else ("Y", "Z")
        ny, nz = base + sep + y, base + sep + z
        if ny in values and nz in values and base not in values:
            joined[name] = (base, np.column_stack([values[name], values[ny], values[nz]]))
            used.update({name, ny, nz})
    for name, v in values.items():
        if name in joined:
            out[joined[name][0]] = joined[name][1]
        elif name not in used:
            out[name] = v
    return out
