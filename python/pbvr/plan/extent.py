"""The extent: one mergeable summary of what is to be drawn.

An :class:`Extent` holds the bounds of the points cells use, the cell and point counts, the
cells of each type, the statistics of every field (:class:`pbvr.field_roles.FieldStats`: its
role, whether it varies, its range), the exact ranges of named field specs (``VEL:x``) and the
time values. It is built from one mesh (or a reader's summary of one), and folded over pieces,
ranks and time steps by one merge, :meth:`Extent.merge`, that is associative and commutative
(min, max, sums, unions): any grouping of the same parts gives the same extent, and so the same
defaults (:func:`pbvr.plan.resolve`). This is what makes a mesh render the same whole, in
pieces, streamed or on N ranks.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import reduce

import numpy as np

from ..errors import FieldError, MeshError
from ..field_roles import FieldStats, choose_from_roles, value_range


@dataclass(frozen=True)
class Extent:
    """What a mesh (or a part of it) holds, for deciding defaults. ``lower``/``upper`` are
    +inf/-inf for a part without cells."""

    lower: tuple = (np.inf, np.inf, np.inf)
    upper: tuple = (-np.inf, -np.inf, -np.inf)
    n_cells: int = 0
    n_points: int = 0
    parts: int = 0
    cell_types: tuple = ()          # (type name, count) pairs by VTK cell code
    fields: tuple = ()              # FieldStats, in the order of :meth:`field_names`
    spec_ranges: tuple = ()         # sorted (spec, lo, hi, nonfinite)
    time_values: tuple = ()         # sorted time values of the steps
    source: str = field(default="<mesh>", compare=False)

    # --- building ---------------------------------------------------------------------------

    @classmethod
    def of_mesh(cls, mesh, specs=(), time_values=()) -> "Extent":
        """The extent of one mesh: a :class:`pbvr.Mesh` or a reader's summary of one (an
        object with ``n_cells``, ``n_points``, ``bounds()``, ``cell_type_counts()``,
        ``point_data``, ``cell_data`` and ``field_range(spec)``), with the exact ranges of the
        field ``specs`` (components of vectors such as ``VEL:x``)."""
        from ..mesh import Mesh, split_field_spec

        source = str(getattr(mesh, "source", "<mesh>"))
        n_cells = int(mesh.n_cells)
        if not n_cells:  # a part without cells counts its points only
            return cls(n_points=int(mesh.n_points), source=source)
        lo, hi = mesh.bounds()
        lower, upper = tuple(map(float, lo)), tuple(map(float, hi))
        is_mesh = isinstance(mesh, Mesh)
        stats = []
        point_data, cell_data = mesh.point_data, mesh.cell_data
        names = list(point_data) + [n for n in cell_data if n not in point_data]
        for order, name in enumerate(names):
            where = "point" if name in point_data else "cell"
            arr = point_data[name] if where == "point" else cell_data[name]
            ranged = None
            if not is_mesh:  # a summary knows which rows are the mesh's
                ranged = _ranged(mesh, name)
            stats.append(FieldStats.of_array(name, arr, where, order, source, ranged))
        ranges = []
        for spec in sorted(set(s for s in specs if s)):
            arrays = {**cell_data, **point_data}
            name, comp = split_field_spec(spec, arrays)
            if name not in arrays:
                continue  # a missing field: named by resolve's error
            if is_mesh:
                lo_s, hi_s, bad = value_range(arrays[name], name, source, comp or "")
            else:
                lo_s, hi_s, bad = _ranged(mesh, spec)()
            ranges.append((spec, float(lo_s), float(hi_s), int(bad)))
        counts = mesh.cell_type_counts()
        return cls(lower, upper, n_cells, int(mesh.n_points), 1 if n_cells else 0,
                   tuple(sorted(((str(k), int(v)) for k, v in counts.items()), key=_type_order)), tuple(stats),
                   tuple(ranges), tuple(sorted(set(map(float, time_values)))), source)

    @classmethod
    def of_parts(cls, parts, specs=(), source: str | None = None) -> "Extent":
        """The extent of a mesh given as parts (pieces, ranges of cells): their merge."""
        got = reduce(Extent.merge, (cls.of_mesh(p, specs) for p in parts), cls())
        return replace(got, source=source) if source is not None else got

    def merge(self, other: "Extent") -> "Extent":
        """The extent of both parts together: associative and commutative. ``parts`` counts
        the parts with cells; the fields are those every such part holds (as a mesh joined
        from pieces keeps them), a part without cells adds its points only."""
        if not self.parts or not other.parts:
            fields = self.fields if self.parts else other.fields
            ranges = self.spec_ranges if self.parts else other.spec_ranges
        else:
            theirs = {f.name: f for f in other.fields}
            fields = tuple(sorted((f.merge(theirs[f.name]) for f in self.fields
                                   if f.name in theirs), key=lambda f: (f.order, f.name)))
            mine = {s: (lo, hi, bad) for s, lo, hi, bad in self.spec_ranges}
            ranges = []
            for s, lo, hi, bad in other.spec_ranges:
                if s in mine:
                    a, b, c = mine[s]
                    ranges.append((s, min(a, lo), max(b, hi), c + bad))
            ranges = tuple(sorted(ranges))
        counts = dict(self.cell_types)
        for k, v in other.cell_types:
            counts[k] = counts.get(k, 0) + v
        return Extent(tuple(map(min, self.lower, other.lower)),
                      tuple(map(max, self.upper, other.upper)), self.n_cells + other.n_cells,
                      self.n_points + other.n_points, self.parts + other.parts,
                      tuple(sorted(counts.items(), key=_type_order)), fields, ranges,
                      tuple(sorted(set(self.time_values) | set(other.time_values))),
                      self.source if self.parts or not other.parts else other.source)

    def allreduce(self, comm) -> "Extent":
        """The extent over every rank of ``comm`` (one allgather of these small records;
        None: this process alone)."""
        if comm is None or comm.size == 1:
            return self
        got = reduce(Extent.merge, comm.allgather(self), Extent())
        return replace(got, source=self.source)

    def with_source(self, source: str) -> "Extent":
        return replace(self, source=str(source))

    # --- reading ----------------------------------------------------------------------------

    def bounds(self) -> tuple:
        """``(lower, upper)`` float64 arrays (MeshError for an extent without cells)."""
        if not self.n_cells:
            raise MeshError(f"{self.source}: the mesh has no cells")
        return np.array(self.lower, dtype=np.float64), np.array(self.upper, dtype=np.float64)

    def cell_type_counts(self) -> dict:
        return dict(self.cell_types)

    def field_names(self) -> list:
        return [f.name for f in self.fields]

    def stats(self, name: str) -> FieldStats | None:
        return next((f for f in self.fields if f.name == name), None)

    def field_role(self, name: str) -> str:
        return self.stats(name).role

    def choose_field(self, passed_over: bool = True) -> tuple:
        """``(name, why, passed)``: the default field (:func:`pbvr.field_roles.choose_from_roles`
        over the merged statistics)."""
        by_name = {f.name: f for f in self.fields}
        return choose_from_roles(list(by_name), lambda n: by_name[n].role,
                                 lambda n: by_name[n].varies, passed_over)

    def default_field(self) -> str:
        name, why, _ = self.choose_field(passed_over=False)
        if name is None:
            raise FieldError(f"{self.source}: nothing to render: {why} (it has only geometry)")
        return name

    def has_range(self, spec: str) -> bool:
        """Whether the range of ``spec`` was taken (a field's own name, or a spec asked for)."""
        return self.stats(spec) is not None or any(s == spec for s, *_ in self.spec_ranges)

    def field_range(self, spec: str) -> tuple:
        """``(min, max)`` of field ``spec`` over every part (FieldError for NaN/Inf values or
        a spec whose range was not taken)."""
        got = next(((lo, hi, bad) for s, lo, hi, bad in self.spec_ranges if s == spec), None)
        if got is None:
            f = self.stats(spec)
            if f is None:
                from ..mesh import missing_field

                components = {f.name: f.components for f in self.fields}
                raise FieldError(f"{self.source}: {missing_field(spec, components)}")
            got = (f.lo, f.hi, f.nonfinite)
        lo, hi, bad = got
        if bad:
            raise FieldError(f"{self.source}: field {spec!r} has {bad} NaN/Inf values")
        return lo, hi


def _ranged(summary, spec: str):
    """``(lo, hi, nonfinite)`` of ``spec`` from a reader's summary (its ``field_range``, which
    knows the mesh's rows; NaN/Inf values are its FieldError)."""
    def take():
        try:
            lo, hi = summary.field_range(spec)
        except FieldError as e:
            if "NaN/Inf" in str(e):
                return np.inf, -np.inf, 1
            raise
        return lo, hi, 0
    return take


def _type_order(pair) -> tuple:
    """Cell types in the order of their VTK codes (as a mesh lists them), names after."""
    from ..mesh import CellType

    name = pair[0]
    return (CellType[name].value, name) if name in CellType.__members__ else (1 << 16, name)
