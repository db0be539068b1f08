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

from . import display
from .errors import FieldError, MeshError, PbvrError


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


#: Conversions of other libraries' datasets into meshes, by name (``"vtk"``): registered by
#: :mod:`pbvr.io`, the layer above, so that this module never imports it.
CONVERTERS: dict = {}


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
        # Integer arrays must hold integers in their type's range: a cast would wrap a cell
        # type of 266 to 10 (a tetrahedron) or truncate a connectivity of 2.7 to 2.
        for name, dtype in (("cell_types", np.uint8), ("offsets", np.int64), ("connectivity", np.int64)):
            arr = np.asarray(getattr(self, name))
            if arr.size and arr.dtype.kind not in "iu":
                if arr.dtype.kind != "f" or not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
                    raise MeshError(f"{self.source}: {name} must hold integers, got {arr.dtype}")
            if name == "cell_types" and arr.size and (arr.min() < 0 or arr.max() > 255):
                raise MeshError(f"{self.source}: cell types are VTK codes in 0..255, got "
                                f"{arr.min()}..{arr.max()}")
        try:
            self.points = np.ascontiguousarray(self.points, dtype=np.float64)
        except (TypeError, ValueError):
            raise MeshError(f"{self.source}: points must be numbers") from None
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
    def from_vtk(cls, obj, source: str = "<vtk dataset>") -> "Mesh":
        """A mesh from a VTK dataset (``vtkUnstructuredGrid``, ``vtkStructuredGrid``,
        ``vtkImageData``, ``vtkRectilinearGrid``, a multiblock, or a PyVista dataset): see
        :func:`pbvr.io.vtk_io.from_vtk` (needs VTK: ``pip install pbvr[vtk]``). Cells of types
        pbvr does not read are counted in ``mesh.skipped`` and reported in one warning."""
        convert = CONVERTERS.get("vtk")
        if convert is None:  # (registered by pbvr.io, which ``import pbvr`` imports)
            raise MeshError("no VTK conversion is registered: import pbvr.io")
        return convert(obj, source)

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
            try:
                cached = (key, _core.MeshHandle(*arrays), {})
            except PbvrError as e:
                raise type(e)(f"{self.source}: {e}") from None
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
            lo, hi = cached[1]
            if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
                raise MeshError(f"{self.source}: points hold NaN or Inf coordinates")
            if self.n_cells and not (hi > lo).any():  # (a mesh of no cells says so elsewhere)
                raise MeshError(f"{self.source}: the cells' points all coincide (a mesh of no "
                                f"extent)")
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

    def summary(self) -> list:
        """``(name, value)`` rows that describe the mesh: source, cells by type, points,
        bounds, fields (where they live and their components)."""
        counts = ", ".join(f"{name.lower()} {n:,}" for name, n in self.cell_type_counts().items())
        rows = [("cells", f"{self.n_cells:,}" + (f" ({counts})" if counts else "")),
                ("points", f"{self.n_points:,}")]
        try:
            rows.append(("bounds", display.bounds_text(*self.bounds())))
        except MeshError as e:
            rows.append(("bounds", str(e)))
        fields = []
        for kind, data in (("point", self.point_data), ("cell", self.cell_data)):
            for name, arr in data.items():
                comps = 1 if np.ndim(arr) < 2 else int(np.shape(arr)[1])
                fields.append(f"{name} ({kind}" + (f", {comps} components)" if comps > 1 else ")"))
        rows.append(("fields", ", ".join(fields) or "none"))
        return rows

    def __repr__(self) -> str:
        return display.text_table(f"pbvr.Mesh {self.source}", self.summary())

    def _repr_html_(self) -> str:
        return display.html_table(f"pbvr.Mesh {self.source}", self.summary())

    def cell_type_counts(self) -> dict[str, int]:
        codes, counts = np.unique(self.cell_types, return_counts=True)
        return {CellType(int(c)).name: int(n) for c, n in zip(codes, counts)}

    def field_names(self) -> list[str]:
        return list(self.point_data) + [n for n in self.cell_data if n not in self.point_data]

    def scalar(self, spec: str) -> tuple[np.ndarray, str]:
        """The scalar field named by ``spec`` and where it lives (``"point"`` or ``"cell"``).

        ``spec`` is a field name (any name, ``gmsh:physical`` included), or for a vector
        field ``NAME:magnitude``, ``NAME:x|y|z`` or ``NAME:K`` (a bare vector name means its
        magnitude): :func:`split_field_spec`.

        Converted and checked once per field array (sampling a mesh chunk by chunk asks for
        it each time): assign a new array to a field to change it.
        """
        name, _ = split_field_spec(spec, self._field_arrays())
        source = self.point_data.get(name, self.cell_data.get(name))
        cache = self.__dict__.setdefault("_scalars", {})
        held = cache.get(spec)
        if held is None or held[0] is not source:  # the array itself: ids can be reused
            held = cache[spec] = (source, self._scalar(spec))
        return held[1]

    def _field_arrays(self) -> dict:
        """Name -> array of every field (a point field hides a cell field of its name)."""
        return {**self.cell_data, **self.point_data}

    def _scalar(self, spec: str) -> tuple[np.ndarray, str]:
        name, comp = split_field_spec(spec, self._field_arrays())
        if name in self.point_data:
            arr, where = self.point_data[name], "point"
        elif name in self.cell_data:
            arr, where = self.cell_data[name], "cell"
        else:
            raise FieldError(f"{self.source}: {missing_field(spec, self._field_arrays())}")
        arr, bad = scalar_values(arr, spec, self.source, name=name, component=comp)
        if bad:
            raise FieldError(f"{self.source}: field {spec!r} has {bad} NaN/Inf values")
        return np.ascontiguousarray(arr), where

    def field_range(self, spec: str) -> tuple[float, float]:
        """``(min, max)`` of the scalar field ``spec`` (:meth:`scalar`)."""
        values, _ = self.scalar(spec)
        return (float(values.min()), float(values.max())) if values.size else (np.inf, -np.inf)

    def cell_to_point(self, name: str) -> np.ndarray:
        """The cell field ``name`` interpolated to the points by vtkCellDataToPointData's rule:
        each point takes the plain mean of the values of the cells that use it,
        ``v_p = sum_{c ni p} v_c / #{c ni p}`` (a cell that lists a point twice counts twice; a
        point no cell uses takes 0). Float64, ``(n_points,)`` or ``(n_points, components)``;
        assign it to ``point_data`` to use it (``mesh.point_data[name] =
        mesh.cell_to_point(name)``: the point field then hides the cell field of its name)."""
        if name not in self.cell_data:
            raise FieldError(f"{self.source}: no cell field {name!r} (cell fields: "
                             f"{', '.join(self.cell_data) or 'none'})")
        values = np.asarray(self.cell_data[name], dtype=np.float64)
        cell_of = np.repeat(np.arange(self.n_cells), np.diff(self.offsets))
        counts = np.maximum(np.bincount(self.connectivity, minlength=self.n_points), 1)
        columns = values.reshape(self.n_cells, -1)
        out = np.column_stack([np.bincount(self.connectivity, weights=columns[cell_of, k],
                                           minlength=self.n_points) / counts
                               for k in range(columns.shape[1])])
        return out[:, 0] if values.ndim == 1 else out


#: The suffixes that name a part of a vector field (besides a component index).
FIELD_COMPONENTS = ("magnitude", "x", "y", "z")


def _is_component(suffix: str) -> bool:
    return suffix in FIELD_COMPONENTS or suffix.isdigit()


def split_field_spec(spec: str, fields) -> tuple[str, str]:
    """``(name, component)`` of a field spec over ``fields`` (a mapping name -> array, or
    name -> number of components).

    A field's whole name always wins (``gmsh:physical``, ``a:b``). Otherwise a ``:`` suffix
    names a component only when the name before the last ``:`` is a vector field (more than
    one component) and the suffix is ``magnitude``, ``x``, ``y``, ``z`` or an index; any
    other spec is a name as it stands (``component`` is then ``""``).
    """
    spec = str(spec)
    if spec in fields:
        return spec, ""
    base, sep, suffix = spec.rpartition(":")
    if sep and base in fields and _components(fields[base]) > 1 and _is_component(suffix):
        return base, suffix
    return spec, ""


def _components(arr) -> int:
    if isinstance(arr, (int, np.integer)):
        return int(arr)
    shape = np.shape(arr)
    return 1 if len(shape) < 2 else int(shape[1])


def missing_field(spec: str, fields) -> str:
    """The message for a spec that names no field of ``fields`` (without the source)."""
    base, sep, suffix = str(spec).rpartition(":")
    if sep and base in fields and _is_component(suffix):
        n = _components(fields[base])
        if n == 1:
            return f"field {base!r} is a scalar; drop ':{suffix}'"
        return (f"field {base!r} has {n} components; use {base}:magnitude, {base}:x|y|z or "
                f"{base}:0..{n - 1}, not {spec!r}")
    known = ", ".join(fields) or "none"
    text = f"no field {spec!r} (fields: {known})"
    if sep and base in fields and _components(fields[base]) > 1:
        n = _components(fields[base])
        text += (f"; {base!r} has {n} components: {base}:magnitude, {base}:x|y|z or "
                 f"{base}:0..{n - 1}")
    return text


def scalar_values(arr, spec: str, source: str, *, name: str | None = None,
                  component: str | None = None) -> tuple[np.ndarray, int]:
    """The scalar of the field array ``arr`` that ``spec`` names (float64), and its count of
    NaN/Inf values: the whole array for a scalar field, the magnitude of a vector field (or
    its ``component``: ``magnitude``, ``x|y|z`` or an index). Without ``name``, the spec is
    split as :func:`split_field_spec` would for a field of ``arr``'s shape."""
    try:
        arr = np.asarray(arr, dtype=np.float64)
    except (TypeError, ValueError):
        raise FieldError(f"{source}: field {name or spec!r} does not hold numbers") from None
    if name is None:
        base, sep, suffix = spec.rpartition(":")
        if sep and arr.ndim == 2 and arr.shape[1] > 1 and _is_component(suffix):
            name, component = base, suffix
        else:
            name, component = spec, ""
    comp = component or ""
    if arr.ndim == 2:
        n_comp = arr.shape[1]
        axes = {"x": 0, "y": 1, "z": 2}
        if comp in ("", "magnitude"):
            arr = np.linalg.norm(arr, axis=1) if n_comp > 1 else arr[:, 0]
        elif comp in axes and axes[comp] < n_comp:
            arr = arr[:, axes[comp]]
        elif comp.isdigit() and int(comp) < n_comp:
            arr = arr[:, int(comp)]
        else:
            raise FieldError(f"{source}: field {name!r} has {n_comp} components; use "
                             f"{name}:magnitude, {name}:x|y|z or {name}:0..{n_comp - 1}, "
                             f"not {spec!r}")
    elif comp:
        raise FieldError(f"{source}: field {name!r} is a scalar; drop ':{comp}'")
    return arr, int(np.count_nonzero(~np.isfinite(arr)))


def mesh_part(mesh: Mesh, cells) -> Mesh:
    """The cells ``cells`` (increasing indices) of ``mesh`` as a mesh of their own: the points
    they use, their global ids and fields."""
    cells = np.asarray(cells, dtype=np.int64)
    starts, ends = mesh.offsets[cells], mesh.offsets[cells + 1]
    lengths = ends - starts
    # The connectivity of the cells, in order.
    index = np.repeat(starts - np.concatenate([[0], np.cumsum(lengths)[:-1]]), lengths) + \
        np.arange(int(lengths.sum()))
    conn = mesh.connectivity[index]
    used, inverse = np.unique(conn, return_inverse=True)
    point_data = {k: np.asarray(v)[used] for k, v in mesh.point_data.items()}
    cell_data = {k: np.asarray(v)[cells] for k, v in mesh.cell_data.items()}
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    return Mesh(mesh.points[used], mesh.cell_types[cells], offsets, inverse.astype(np.int64),
                point_data, cell_data, cell_ids=mesh.cell_ids[cells],
                source=f"{mesh.source} ({len(cells):,} of its cells)")
