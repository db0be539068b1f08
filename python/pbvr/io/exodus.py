"""Exodus II files (``.e .exo .ex2 .exii .g``), read by pbvr itself through the netCDF4
package: netCDF classic, 64-bit offset and netCDF-4 (HDF5) files.

What is read (the Exodus II layout, Sandia's SAND92-2137 and the SEACAS library):

- **coordinates**: ``coordx``/``coordy``/``coordz`` (one variable per axis), or the older single
  ``coord`` array ``(num_dim, num_nodes)``; a 2-D file gets z = 0;
- **element blocks** ``connect1..N`` (1-based node numbers), each with its own ``elem_type``,
  named by ``eb_names`` (else ``block <id>`` from ``eb_prop1``). Kept: ``HEX``/``HEX8``/
  ``HEXAHEDRON`` (8 nodes), ``HEX20``, ``TETRA``/``TET4``/``TETRA4`` (4), ``TETRA10``/``TET10``,
  ``WEDGE``/``WEDGE6``, ``PYRAMID``/``PYRAMID5``, told by name and node count; the other blocks
  (shells, quadrilaterals, beams, ``HEX27``, ``WEDGE15``, ...) are skipped and counted in
  ``mesh.skipped``. Node orders become VTK's: the Exodus wedge is gmsh's (``[0, 2, 1, 3, 5,
  4]``), the 20-node hexahedron lists its vertical mid-edge nodes before the top ones
  (:data:`~pbvr.io.cells.EXODUS_TO_VTK`); the others are VTK's;
- **time steps**: ``time_whole``; ``time_step`` picks one (default the last, ``-1`` too);
- **nodal variables** named by ``name_nod_var``: ``vals_nod_var1..N`` ``(time, node)`` or the
  older single ``vals_nod_var`` ``(time, variable, node)``;
- **element variables** named by ``name_elem_var``: ``vals_elem_var{V}eb{B}`` ``(time,
  element of block B)`` (a variable the truth table ``elem_var_tab`` leaves out of a kept block
  is not read, and listed in ``mesh.metadata["partial_fields"]``), or a combined
  ``vals_elem_var`` ``(time, variable, element)`` over the blocks in order;
- components named ``NAMEX NAMEY NAMEZ`` (or ``NAME_X``, lower case too) are joined into
  vectors ``NAME``;
- **number maps**: ``node_num_map`` and ``elem_num_map`` (global numbers, 1-based), stored as
  ``mesh.node_numbers`` and ``mesh.element_numbers`` (of the kept cells); element numbers that
  are unique become the cells' global ids minus one (so the pieces of a decomposed run sample
  the particles of the whole);
- **node sets** (``node_ns{S}``) and **side sets** (``elem_ss{S}``, ``side_ss{S}``), named by
  ``ns_names`` / ``ss_names`` (else ``<id>`` from ``ns_prop1`` / ``ss_prop1``), stored in
  ``mesh.sets``: ``{"node_sets": {name: point indices}, "side_sets": {name: (cell indices,
  side numbers)}}`` (0-based point and kept-cell indices; a side of a skipped block has cell
  index -1).

``mesh.metadata`` holds ``time_steps``, ``time_step``, ``time``, ``times``, ``blocks`` (name,
element type, cells, kept or not), ``node_sets`` and ``side_sets`` (name, size) and ``title``.
A file that netCDF cannot open, or whose variables contradict each other, is a one-line
:class:`~pbvr.errors.FormatError`.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import FormatError, OptionError, PbvrError
from ..mesh import CellType, Mesh
from . import netcdf_classic
from .cells import EXODUS_TO_VTK, MALFORMED, count, mesh_from_blocks, one_line, printable

#: Exodus element type (upper case, letters) and node count -> pbvr cell type.
_TYPES = {
    ("HEX", 8): CellType.HEXAHEDRON, ("HEXAHEDRON", 8): CellType.HEXAHEDRON,
    ("HEX", 20): CellType.QUADRATIC_HEXAHEDRON,
    ("HEXAHEDRON", 20): CellType.QUADRATIC_HEXAHEDRON,
    ("TETRA", 4): CellType.TETRA, ("TET", 4): CellType.TETRA,
    ("TETRA", 10): CellType.QUADRATIC_TETRA, ("TET", 10): CellType.QUADRATIC_TETRA,
    ("WEDGE", 6): CellType.WEDGE, ("PYRAMID", 5): CellType.PYRAMID,
    ("PYRA", 5): CellType.PYRAMID,
}

#: Exodus order -> VTK order.
EXODUS_ORDERS = {CellType.WEDGE: np.array([0, 2, 1, 3, 5, 4]), **EXODUS_TO_VTK}

#: Bytes a netCDF-4 file may hold per byte on disk (compressed variables), beyond which a
#: variable's declared size is taken for a damaged header rather than read.
_COMPRESSION_LIMIT = 1000


def _netcdf4(path):
    try:
        import netCDF4
    except ImportError:
        raise FormatError(f"{path}: reading Exodus II files needs the netCDF4 package "
                          f"(pip install netCDF4)") from None
    return netCDF4


def _open(path: Path):
    netCDF4 = _netcdf4(path)
    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    try:
        # (the netCDF library reads what a classic file lacks as zeros)
        short = netcdf_classic.check_size(path)
    except OSError as e:
        raise FormatError(f"{path}: cannot read ({e.strerror or e})") from None
    if short:
        raise FormatError(f"{path}: {short}")
    if _is_hdf5(path):
        _probe_in_child(path, netCDF4)
    try:
        nc = netCDF4.Dataset(str(path), "r")
    except (OSError, RuntimeError, ValueError, IndexError, KeyError, TypeError) as e:
        raise FormatError(f"{path}: not a readable netCDF (Exodus II) file "
                          f"({one_line(e)})") from None
    nc.set_auto_mask(False)
    return nc


#: Seconds a netCDF-4 file's header may take to open in the probe (:func:`_probe_in_child`;
#: a sound header opens in well under a second); ``PBVR_READ_TIMEOUT`` replaces it.
PROBE_SECONDS = 10.0
#: Files whose probe failed (path, size, modification time) -> the error: a file is opened
#: more than once by one command (its time steps, its mesh), and fails once.
_PROBE_FAILED: dict = {}


def _is_hdf5(path: Path) -> bool:
    """Whether ``path`` is an HDF5 file (netCDF-4): its signature at offset 0."""
    try:
        with open(path, "rb") as f:
            return f.read(8) == b"\x89HDF\r\n\x1a\n"
    except OSError:
        return False


def _probe_in_child(path: Path, netCDF4) -> None:
    """Open a netCDF-4 file's header (its dimensions, variables and attributes) in a child
    process first: on some damaged files HDF5 loops for ever inside the open, where no signal
    reaches it, and a child that does not answer within :data:`PROBE_SECONDS` is one line
    (:func:`pbvr.io.isolated.isolated`) instead of a hung run."""
    from .isolated import isolated, read_timeout

    def header():
        try:
            nc = netCDF4.Dataset(str(path), "r")
            try:
                for v in nc.variables.values():
                    v.ncattrs()
                nc.ncattrs()
            finally:
                nc.close()
        except (OSError, RuntimeError, ValueError, IndexError, KeyError, TypeError) as e:
            return one_line(e)  # (said by the parent as its own open would say it)
        return None

    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key in _PROBE_FAILED:
        raise FormatError(_PROBE_FAILED[key])
    try:
        problem = isolated(header, path, "the netCDF-4 library",
                           timeout=read_timeout(PROBE_SECONDS))
        if problem is not None:
            raise FormatError(f"{path}: not a readable netCDF (Exodus II) file ({problem})")
    except FormatError as e:
        _PROBE_FAILED[key] = str(e)
        raise


class _File:
    """One open Exodus file: checked reads of its variables."""

    def __init__(self, path: Path, nc):
        self.path, self.nc, self.v = path, nc, nc.variables
        size = max(path.stat().st_size, 1)
        classic = not str(nc.data_model).startswith("NETCDF4")
        self.limit = size if classic else size * _COMPRESSION_LIMIT + (64 << 20)

    def fail(self, message: str):
        raise FormatError(f"{self.path}: {message}")

    def dim(self, name: str, default=None) -> int:
        d = self.nc.dimensions.get(name)
        if d is None:
            if default is None:
                self.fail(f"no dimension {name!r}: not an Exodus II file")
            return default
        return len(d)

    def read(self, name: str, index=None) -> np.ndarray:
        var = self.v.get(name)
        if var is None:
            self.fail(f"no variable {name!r}")
        rows = int(np.prod(var.shape[1:], dtype=np.int64)) if index is not None else \
            int(np.prod(var.shape, dtype=np.int64))
        if rows * var.dtype.itemsize > self.limit:
            self.fail(f"variable {name!r} declares {rows:,} values, more than the file holds")
        data = var[:] if index is None else var[index]
        return np.asarray(data)

    def names(self, name: str, n: int) -> list:
        """The strings of the char variable ``name`` (n of them; '' where missing)."""
        if name not in self.v:
            return [""] * n
        raw = self.read(name)
        if raw.dtype.kind in "SU" and raw.ndim == 1 and \
                raw.dtype.itemsize > (1 if raw.dtype.kind == "S" else 4):
            rows = list(raw)  # decoded to whole strings already
        elif raw.ndim == 1:
            rows = [raw]
        else:
            rows = list(raw.reshape(raw.shape[0], -1))
        out = []
        for row in rows[:n]:
            if isinstance(row, np.ndarray):
                if row.dtype.kind == "U":
                    text = "".join(row.tolist()).encode("utf-8", "replace")
                elif row.dtype.kind == "S":
                    text = b"".join(row.tolist())
                else:
                    text = bytes(np.asarray(row, dtype=np.uint8))
            else:
                text = row if isinstance(row, bytes) else str(row).encode("utf-8", "replace")
            out.append(printable(text.split(b"\x00", 1)[0].decode("utf-8", "replace")))
        return out + [""] * (n - len(out))

    def ids(self, name: str, n: int) -> list:
        if name not in self.v:
            return list(range(1, n + 1))
        ids = self.read(name).reshape(-1)[:n]
        return [int(i) for i in ids] + list(range(len(ids) + 1, n + 1))


def _text(value) -> str:
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    return printable(str(value).split("\x00", 1)[0])


def _join_vectors(values: dict) -> dict:
    """Join NAMEX/NAMEY/NAMEZ (or NAME_X...) columns into (n, 3) vectors, each where its x
    column was."""
    vectors, used = {}, set()
    for name in values:
        m = re.fullmatch(r"(.+?)(_?)([Xx])", name)
        if m and name not in used:
            base, sep, x = m.groups()
            y, z = ("y", "z") if x == "x" else ("Y", "Z")
            ny, nz = base + sep + y, base + sep + z
            if ny in values and nz in values and base not in values and \
                    values[name].shape == values[ny].shape == values[nz].shape:
                vectors[name] = (base, np.column_stack([values[name], values[ny], values[nz]]))
                used.update({name, ny, nz})
    out = {}
    for name, v in values.items():
        if name in vectors:
            out[vectors[name][0]] = vectors[name][1]
        elif name not in used:
            out[name] = v
    return out


def _unique_names(names: list, what: str) -> list:
    out, seen = [], {}
    for i, name in enumerate(names):
        name = name or f"{what}{i + 1}"
        if name in seen:
            seen[name] += 1
            name = f"{name}_{seen[name]}"
        else:
            seen[name] = 0
        out.append(name)
    return out


def time_steps(path) -> np.ndarray:
    """The times of the steps in an Exodus file (empty if it stores none)."""
    path = Path(path)
    nc = _open(path)
    try:
        f = _File(path, nc)
        if "time_whole" not in f.v:
            return np.zeros(0)
        return np.asarray(f.read("time_whole"), dtype=np.float64).reshape(-1)
    except PbvrError:
        raise
    except MALFORMED + (RuntimeError, OSError, AttributeError, MemoryError) as e:
        raise FormatError(f"{path}: malformed Exodus II file ({one_line(e)})") from None
    finally:
        nc.close()


def read_exodus(path, time_step: int | None = None) -> Mesh:
    """The mesh of the Exodus II file ``path`` with the fields of ``time_step`` (default: the
    last)."""
    path = Path(path)
    nc = _open(path)
    try:
        return _read(_File(path, nc), -1 if time_step is None else int(time_step))
    except PbvrError:
        raise
    except MemoryError:
        raise FormatError(f"{path}: malformed Exodus II file (sizes beyond memory)") from None
    except MALFORMED + (RuntimeError, OSError, AttributeError) as e:
        raise FormatError(f"{path}: malformed Exodus II file ({one_line(e)})") from None
    finally:
        nc.close()


def _coordinates(f: _File) -> np.ndarray:
    n = f.dim("num_nodes", 0)
    ndim = f.dim("num_dim")
    if not 1 <= ndim <= 3:
        f.fail(f"num_dim is {ndim}, expected 1, 2 or 3")
    if "coordx" in f.v:
        axes = [f.read(f"coord{a}").reshape(-1) for a in "xyz"[:ndim] if f"coord{a}" in f.v]
        if len(axes) != ndim:
            f.fail(f"{len(axes)} of the {ndim} variables coordx/coordy/coordz")
    elif "coord" in f.v:
        coord = f.read("coord")
        if coord.ndim != 2 or coord.shape[0] < ndim:
            f.fail(f"coord has shape {coord.shape}, expected ({ndim}, {n})")
        axes = [coord[k] for k in range(ndim)]
    elif n == 0:
        axes = [np.zeros(0)] * ndim
    else:
        f.fail("no coordinates (coordx/coordy/coordz or coord)")
    for a in axes:
        if a.shape[0] != n:
            f.fail(f"{a.shape[0]} coordinates for num_nodes = {n}")
    axes = [np.asarray(a, dtype=np.float64) for a in axes]
    while len(axes) < 3:
        axes.append(np.zeros(n))
    return np.column_stack(axes)


def _element_type(f: _File, var) -> str:
    for attr in ("elem_type", "type"):
        if attr in var.ncattrs():
            return _text(var.getncattr(attr)).upper()
    return ""


def _read(f: _File, step: int) -> Mesh:
    path, v = f.path, f.v
    points = _coordinates(f)
    n_points = points.shape[0]
    n_blocks = f.dim("num_el_blk", 0)
    block_ids = f.ids("eb_prop1", n_blocks)
    block_names = f.names("eb_names", n_blocks)
    blocks, kept, skipped, described = [], [], {}, []
    sizes = []  # elements per block (all blocks, for the global element numbering)
    for b in range(1, n_blocks + 1):
        name = block_names[b - 1] or f"block {block_ids[b - 1]}"
        key = f"connect{b}"
        n_el = f.dim(f"num_el_in_blk{b}", 0)
        if key not in v:
            if n_el:
                f.fail(f"block {b} ({name}) has {n_el} elements but no {key}")
            sizes.append(0)
            described.append({"name": name, "id": block_ids[b - 1], "type": "", "cells": 0,
                              "read": False})
            continue
        var = v[key]
        etype = _element_type(f, var)
        conn = f.read(key)
        if conn.ndim != 2:
            conn = conn.reshape(n_el, -1) if n_el else conn.reshape(0, 0)
        if conn.shape[0] != n_el and f"num_el_in_blk{b}" in f.nc.dimensions:
            f.fail(f"{key} has {conn.shape[0]} rows, num_el_in_blk{b} = {n_el}")
        sizes.append(conn.shape[0])
        base = re.sub(r"[^A-Z]", "", etype)
        ctype = _TYPES.get((base, conn.shape[1]))
        described.append({"name": name, "id": block_ids[b - 1], "type": etype or "?",
                          "cells": int(conn.shape[0]), "read": ctype is not None})
        if ctype is None:
            known = base in {b for b, _ in _TYPES}
            count(skipped, (etype.lower() or "untyped") +
                  (f" of {conn.shape[1]} nodes" if known else ""), conn.shape[0])
            continue
        if conn.dtype.kind not in "iu":
            f.fail(f"{key} holds {conn.dtype} values, not node numbers")
        conn = conn.astype(np.int64) - 1
        if conn.size and (conn.min() < 0 or conn.max() >= n_points):
            f.fail(f"{key} ({name}) has node numbers outside 1..{n_points}")
        perm = EXODUS_ORDERS.get(ctype)
        blocks.append((ctype, conn if perm is None else conn[:, perm]))
        kept.append(b)
    first_element = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    n_elements = int(first_element[-1])

    # Time steps.
    times = np.asarray(f.read("time_whole"), np.float64).reshape(-1) if "time_whole" in v \
        else np.zeros(0)
    n_steps = times.size
    meta = {"format": "Exodus II", "time_steps": n_steps, "times": times.tolist(),
            "blocks": described, "title": _text(getattr(f.nc, "title", ""))}
    k = None
    if n_steps:
        if not -n_steps <= step < n_steps:
            raise OptionError(f"{path}: time step {step} out of range; the file has {n_steps} "
                              f"(0..{n_steps - 1}, or -1 for the last)")
        k = step % n_steps
        meta["time_step"], meta["time"] = k, float(times[k])
    elif step not in (-1, 0):
        raise OptionError(f"{path}: time step {step} out of range; the file stores no time "
                          f"steps")

    point_data = _nodal(f, k, n_points) if k is not None else {}
    cell_data, partial = _elemental(f, k, kept, sizes, first_element) if k is not None \
        else ({}, [])
    if partial:
        meta["partial_fields"] = partial
    mesh = mesh_from_blocks(points, blocks, point_data, cell_data, source=str(path),
                            skipped=skipped)
    # Number maps.
    kept_rows = np.concatenate([np.arange(first_element[b - 1], first_element[b])
                                for b in kept]).astype(np.int64) if kept else \
        np.zeros(0, np.int64)
    mesh.node_numbers = _num_map(f, "node_num_map", n_points)
    numbers = _num_map(f, "elem_num_map", n_elements)
    mesh.element_numbers = None if numbers is None else numbers[kept_rows]
    if mesh.element_numbers is not None and mesh.element_numbers.size and \
            mesh.element_numbers.min() >= 1 and \
            np.unique(mesh.element_numbers).size == mesh.element_numbers.size:
        mesh.cell_ids = (mesh.element_numbers - 1).astype(np.uint64)
    # Sets.
    cell_of = np.full(n_elements, -1, dtype=np.int64)
    cell_of[kept_rows] = np.arange(kept_rows.size)
    mesh.sets, meta["node_sets"], meta["side_sets"] = _sets(f, n_points, cell_of)
    mesh.metadata = meta
    return mesh


def _num_map(f: _File, name: str, n: int):
    if name not in f.v:
        return None
    arr = f.read(name).reshape(-1)
    if arr.shape[0] != n or arr.dtype.kind not in "iu":
        f.fail(f"{name} has {arr.shape[0]} {arr.dtype} entries, expected {n} integers")
    return arr.astype(np.int64)


def _nodal(f: _File, k: int, n_points: int) -> dict:
    v = f.v
    n_vars = f.dim("num_nod_var", 0)
    if not n_vars:
        return {}
    names = _unique_names(f.names("name_nod_var", n_vars), "nodal_variable_")
    values = {}
    for i, name in enumerate(names):
        key = f"vals_nod_var{i + 1}"
        if key in v:
            arr = f.read(key, k)
        elif "vals_nod_var" in v:  # the older layout: (time, variable, node)
            var = v["vals_nod_var"]
            if var.ndim != 3 or var.shape[1] != n_vars:
                f.fail(f"vals_nod_var has shape {var.shape}, expected (time, {n_vars}, nodes)")
            arr = f.read("vals_nod_var", (k, i))
        else:
            continue
        arr = np.asarray(arr, dtype=np.float64).reshape(-1)
        if arr.shape[0] != n_points:
            f.fail(f"nodal variable {name!r} has {arr.shape[0]} values for {n_points} nodes")
        values[name] = arr
    return _join_vectors(values)


def _elemental(f: _File, k: int, kept: list, sizes: list, first_element) -> tuple:
    v = f.v
    n_vars = f.dim("num_elem_var", 0)
    if not n_vars or not kept:
        return {}, []
    names = _unique_names(f.names("name_elem_var", n_vars), "element_variable_")
    table = None
    if "elem_var_tab" in v:
        table = f.read("elem_var_tab")
        if table.ndim != 2 or table.shape[1] != n_vars:
            table = None
    values, partial = {}, []
    combined = v.get("vals_elem_var")
    for i, name in enumerate(names):
        if combined is not None:  # (time, variable, element) over all blocks
            if combined.ndim != 3 or combined.shape[1] != n_vars or \
                    combined.shape[2] != int(first_element[-1]):
                f.fail(f"vals_elem_var has shape {combined.shape}, expected (time, {n_vars}, "
                       f"{int(first_element[-1])})")
            row = np.asarray(f.read("vals_elem_var", (k, i)), dtype=np.float64).reshape(-1)
            values[name] = np.concatenate([row[first_element[b - 1]:first_element[b]]
                                           for b in kept])
            continue
        parts = []
        for b in kept:
            key = f"vals_elem_var{i + 1}eb{b}"
            if key not in v or (table is not None and b - 1 < table.shape[0]
                                and not table[b - 1, i]):
                parts = None
                break
            arr = np.asarray(f.read(key, k), dtype=np.float64).reshape(-1)
            if arr.shape[0] != sizes[b - 1]:
                f.fail(f"{key} has {arr.shape[0]} values for the {sizes[b - 1]} elements of "
                       f"block {b}")
            parts.append(arr)
        if parts:
            values[name] = np.concatenate(parts)
        elif any(f"vals_elem_var{i + 1}eb{b}" in v for b in range(1, len(sizes) + 1)):
            partial.append(name)
    return _join_vectors(values), partial


def _sets(f: _File, n_points: int, cell_of: np.ndarray) -> tuple:
    sets = {"node_sets": {}, "side_sets": {}}
    listed = {"node_sets": [], "side_sets": []}
    n_ns = f.dim("num_node_sets", 0)
    ns_names = f.names("ns_names", n_ns)
    ns_ids = f.ids("ns_prop1", n_ns)
    for s in range(1, n_ns + 1):
        name = ns_names[s - 1] or f"nodeset {ns_ids[s - 1]}"
        key = f"node_ns{s}"
        nodes = f.read(key).reshape(-1).astype(np.int64) - 1 if key in f.v \
            else np.zeros(0, np.int64)
        if nodes.size and (nodes.min() < 0 or nodes.max() >= n_points):
            f.fail(f"{key} ({name}) has node numbers outside 1..{n_points}")
        sets["node_sets"][name] = nodes
        listed["node_sets"].append((name, int(nodes.size)))
    n_ss = f.dim("num_side_sets", 0)
    ss_names = f.names("ss_names", n_ss)
    ss_ids = f.ids("ss_prop1", n_ss)
    for s in range(1, n_ss + 1):
        name = ss_names[s - 1] or f"sideset {ss_ids[s - 1]}"
        elems = f.read(f"elem_ss{s}").reshape(-1).astype(np.int64) - 1 if f"elem_ss{s}" in f.v \
            else np.zeros(0, np.int64)
        sides = f.read(f"side_ss{s}").reshape(-1).astype(np.int64) if f"side_ss{s}" in f.v \
            else np.zeros(0, np.int64)
        if elems.shape != sides.shape:
            f.fail(f"side set {name}: {elems.size} elements but {sides.size} sides")
        if elems.size and (elems.min() < 0 or elems.max() >= cell_of.size):
            f.fail(f"elem_ss{s} ({name}) has element numbers outside 1..{cell_of.size}")
        sets["side_sets"][name] = (cell_of[elems], sides)
        listed["side_sets"].append((name, int(elems.size)))
    return sets, listed["node_sets"], listed["side_sets"]
