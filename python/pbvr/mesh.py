"""The unstructured mesh: points, cells of several types, point and cell fields.

Layout (VTK's and OpenVKL's flat arrays):

- ``points``: ``(n_points, 3)`` float64 world coordinates;
- ``cell_types``: ``(n_cells,)`` uint8 VTK cell codes (:class:`CellType`);
- ``offsets``: ``(n_cells + 1,)`` int64, cell ``i`` owns ``connectivity[offsets[i]:offsets[i+1]]``;
- ``connectivity``: int64 point indices in VTK node order;
- ``point_data`` / ``cell_data``: name -> array with ``n_points`` / ``n_cells`` rows, one column
  per component (scalars are 1-D).

Meshes may mix cell types. The constructor checks every length and index and names the offending
array in its error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from .errors import FieldError, MeshError


class CellType(IntEnum):
    """Cell types by VTK code. Node orders are VTK's (see docs/CONVENTIONS.md)."""

    TETRA = 10
    HEXAHEDRON = 12
    WEDGE = 13
    PYRAMID = 14
    QUADRATIC_TETRA = 24
    QUADRATIC_HEXAHEDRON = 25

    @property
    def n_nodes(self) -> int:
        return _NODES[self]


_NODES = {
    CellType.TETRA: 4,
    CellType.HEXAHEDRON: 8,
    CellType.WEDGE: 6,
    CellType.PYRAMID: 5,
    CellType.QUADRATIC_TETRA: 10,
    CellType.QUADRATIC_HEXAHEDRON: 20,
}


#: Node count by VTK code (uint8 index), 0 for codes pbvr does not have.
_EXPECTED_NODES = np.zeros(256, dtype=np.int64)
for _t, _k in _NODES.items():
    _EXPECTED_NODES[int(_t)] = _k


@dataclass
class Mesh:
    points: np.ndarray
    cell_types: np.ndarray
    offsets: np.ndarray
    connectivity: np.ndarray
    point_data: dict[str, np.ndarray] = field(default_factory=dict)
    cell_data: dict[str, np.ndarray] = field(default_factory=dict)
    #: Global cell ids that key the random streams (default: 0..n_cells-1). A mesh whose cells
    #: are reordered or split over pieces keeps its ids and so renders the same image.
    cell_ids: np.ndarray | None = None
    #: Where the mesh came from, for messages.
    source: str = "<mesh>"

    def __post_init__(self) -> None:
        self.points = np.ascontiguousarray(self.points, dtype=np.float64)
        self.cell_types = np.ascontiguousarray(self.cell_types, dtype=np.uint8)
        self.offsets = np.ascontiguousarray(self.offsets, dtype=np.int64)
        self.connectivity = np.ascontiguousarray(self.connectivity, dtype=np.int64)
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise MeshError(f"{self.source}: points must have shape (n, 3), got {self.points.shape}")
        n_cells = self.cell_types.shape[0]
        if self.offsets.shape != (n_cells + 1,):
            raise MeshError(f"{self.source}: offsets must have n_cells + 1 = {n_cells + 1} entries, "
                            f"got {self.offsets.shape[0]}")
        if n_cells and (self.offsets[0] != 0 or self.offsets[-1] != self.connectivity.shape[0]
                        or np.any(np.diff(self.offsets) < 0)):
            raise MeshError(f"{self.source}: offsets are not a non-decreasing run from 0 to "
                            f"len(connectivity) = {self.connectivity.shape[0]}")
        # One lookup per cell: its node count by type code (0: a type pbvr does not have).
        expected = _EXPECTED_NODES[self.cell_types]
        unknown = expected == 0
        if unknown.any():
            codes = sorted(set(int(c) for c in self.cell_types[unknown]))
            raise MeshError(f"{self.source}: {int(unknown.sum())} cells of unsupported VTK types "
                            f"{codes}")
        if n_cells:
            wrong = np.diff(self.offsets) != expected
            if wrong.any():
                i = int(np.argmax(wrong))
                raise MeshError(f"{self.source}: cell {i} ({CellType(self.cell_types[i]).name}) has "
                                f"{int(self.offsets[i + 1] - self.offsets[i])} nodes, expected "
                                f"{expected[i]} ({int(wrong.sum())} such cells)")
        if self.connectivity.size:
            lo, hi = int(self.connectivity.min()), int(self.connectivity.max())
            if lo < 0 or hi >= self.points.shape[0]:
                raise MeshError(f"{self.source}: connectivity index out of range [{lo}, {hi}] for "
                                f"{self.points.shape[0]} points")
        for kind, data, rows in (("point", self.point_data, self.n_points),
                                 ("cell", self.cell_data, n_cells)):
            for name, arr in list(data.items()):
                arr = np.asarray(arr)
                if arr.shape[:1] != (rows,) or arr.ndim > 2:
                    raise MeshError(f"{self.source}: {kind} field {name!r} has shape {arr.shape}, "
                                    f"expected ({rows},) or ({rows}, components)")
                data[name] = arr
        if self.cell_ids is None:
            self.cell_ids = np.arange(n_cells, dtype=np.uint64)
        else:
            self.cell_ids = np.ascontiguousarray(self.cell_ids, dtype=np.uint64)
            if self.cell_ids.shape != (n_cells,):
                raise MeshError(f"{self.source}: cell_ids must have {n_cells} entries")

    @classmethod
    def from_blocks(cls, points, blocks, point_data=None, cell_data=None, source="<mesh>") -> "Mesh":
        """Build a mesh from ``[(CellType, connectivity (m, k)), ...]`` blocks (meshio style).

        ``cell_data`` arrays then run over the cells of all blocks in block order.
        """
        types, conns = [], []
        for ctype, conn in blocks:
            ctype = CellType(ctype)
            conn = np.asarray(conn, dtype=np.int64)
            if conn.ndim != 2 or conn.shape[1] != ctype.n_nodes:
                raise MeshError(f"{source}: {ctype.name} block must have shape (m, {ctype.n_nodes}), "
                                f"got {conn.shape}")
            types.append(np.full(conn.shape[0], int(ctype), dtype=np.uint8))
            conns.append(conn.reshape(-1))
        cell_types = np.concatenate(types) if types else np.zeros(0, np.uint8)
        lengths = np.zeros(256, dtype=np.int64)
        for t, k in _NODES.items():
            lengths[int(t)] = k
        offsets = np.concatenate([[0], np.cumsum(lengths[cell_types])]).astype(np.int64)
        connectivity = np.concatenate(conns) if conns else np.zeros(0, np.int64)
        return cls(points, cell_types, offsets, connectivity, dict(point_data or {}),
                   dict(cell_data or {}), source=source)

    def core(self, field: str | None = None):
        """The mesh as the core keeps it: one handle, made (and its geometry checked) once,
        with the scalar fields asked for so far (each converted and checked once) and the
        cells' spatial order (computed at the first sampling). ``field`` is a field spec as
        :meth:`scalar` takes it; ``core(field)`` returns ``(name in the handle, where)``.

        The arrays the handle holds become read-only (the geometry, and a field array the
        core takes as it is): assign new arrays to change a mesh or a field, and the handle
        follows.
        """
        from . import _core

        arrays = (self.points, self.cell_types, self.offsets, self.connectivity, self.cell_ids)
        key = tuple(id(a) for a in arrays)
        cached = self.__dict__.get("_core_handle")
        if cached is None or cached[0] != key:
            for a in arrays:
                a.flags.writeable = False
            cached = (key, _core.MeshHandle(*arrays), {})
            self.__dict__["_core_handle"] = cached
        _, handle, fields = cached
        if field is None:
            return handle
        values, where = self.scalar(field)
        held = fields.get(field)
        if held is None or held[0] is not values:
            # The field as the scalar cache holds it (the same object while its source array
            # is the same), added to the handle under a name of its own.
            values.flags.writeable = False
            key = f"{field}#{len(fields)}"
            handle.add_field(key, np.ascontiguousarray(values, dtype=np.float64), where == "cell")
            held = fields[field] = (values, key, where)
        return held[1], held[2]

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def n_cells(self) -> int:
        return int(self.cell_types.shape[0])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds (lower, upper) of the points that cells use (computed once per
        set of arrays)."""
        if self.n_points == 0:
            raise MeshError(f"{self.source}: the mesh has no points")
        key = (id(self.points), id(self.connectivity))
        cached = self.__dict__.get("_bounds")
        if cached is None or cached[0] != key:
            cached = (key, self._bounds())
            self.__dict__["_bounds"] = cached
        lo, hi = cached[1]
        return lo.copy(), hi.copy()

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.connectivity.size:
            return self.points.min(axis=0), self.points.max(axis=0)
        # A mask, not np.unique: linear in the connectivity, no sort.
        mask = np.zeros(self.n_points, dtype=bool)
        mask[self.connectivity] = True
        used = self.points if mask.all() else self.points[mask]
        return used.min(axis=0), used.max(axis=0)

    def cell_type_counts(self) -> dict[str, int]:
        codes, counts = np.unique(self.cell_types, return_counts=True)
        return {CellType(int(c)).name: int(n) for c, n in zip(codes, counts)}

    def field_names(self) -> list[str]:
        return list(self.point_data) + [n for n in self.cell_data if n not in self.point_data]

    def scalar(self, spec: str) -> tuple[np.ndarray, str]:
        """The scalar field named by ``spec`` and where it lives (``"point"`` or ``"cell"``).

        ``spec`` is a field name, or for a vector field ``NAME:magnitude`` or ``NAME:x|y|z``
        (a bare vector name means its magnitude).

        Converted and checked once per field array (sampling a mesh chunk by chunk asks for
        it each time): assign a new array to a field to change it.
        """
        name = spec.partition(":")[0]
        source = self.point_data.get(name, self.cell_data.get(name))
        cache = self.__dict__.setdefault("_scalars", {})
        held = cache.get(spec)
        if held is None or held[0] is not source:  # the array itself: ids can be reused
            held = cache[spec] = (source, self._scalar(spec))
        return held[1]

    def _scalar(self, spec: str) -> tuple[np.ndarray, str]:
        name = spec.partition(":")[0]
        if name in self.point_data:
            arr, where = self.point_data[name], "point"
        elif name in self.cell_data:
            arr, where = self.cell_data[name], "cell"
        else:
            known = ", ".join(self.field_names()) or "none"
            raise FieldError(f"{self.source}: no field {name!r} (fields: {known})")
        arr, bad = scalar_values(arr, spec, self.source)
        if bad:
            raise FieldError(f"{self.source}: field {spec!r} has {bad} NaN/Inf values")
        return np.ascontiguousarray(arr), where

    def field_range(self, spec: str) -> tuple[float, float]:
        """``(min, max)`` of the scalar field ``spec`` (:meth:`scalar`)."""
        values, _ = self.scalar(spec)
        return (float(values.min()), float(values.max())) if values.size else (np.inf, -np.inf)


def scalar_values(arr, spec: str, source: str) -> tuple[np.ndarray, int]:
    """The scalar that ``spec`` (``NAME``, ``NAME:magnitude``, ``NAME:x|y|z`` or
    ``NAME:K``) names of the field array ``arr`` (float64), and its count of NaN/Inf values."""
    name, _, comp = spec.partition(":")
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim == 2:
        n_comp = arr.shape[1]
        axes = {"x": 0, "y": 1, "z": 2}
        if comp in ("", "magnitude"):
            arr = np.linalg.norm(arr, axis=1)
        elif comp in axes and axes[comp] < n_comp:
            arr = arr[:, axes[comp]]
        elif comp.isdigit() and int(comp) < n_comp:
            arr = arr[:, int(comp)]
        else:
            raise FieldError(f"{source}: field {name!r} has {n_comp} components; use "
                             f"{name}:magnitude or {name}:x|y|z, not {spec!r}")
    elif comp not in ("",):
        raise FieldError(f"{source}: field {name!r} is a scalar; drop ':{comp}'")
    return arr, int(np.count_nonzero(~np.isfinite(arr)))
