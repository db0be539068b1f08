"""Field roles: what a mesh's arrays are for, and so which one is the default field
(docs/CONVENTIONS.md item 6).

A field is an ``"id"`` (it numbers points or cells), a ``"tag"`` (a material, region or gmsh
tag array), ``"constant"`` (one value; a vector by its magnitude), ``"empty"`` or ``"data"``.
The default field is the first varying data field (point fields before cell fields); without
one, the first varying tag array; then the first field that can be read.

The rule is written once, over a field's *statistics* (:class:`FieldStats`): its name, its
row count, whether it is one column of integers, whether the rows looked at are all distinct,
its distinct values while there are few, and its value range. Those statistics merge over the
pieces of a mesh and over ranks (:mod:`pbvr.plan.extent`), so a mesh decides the same field
whole, in pieces or on N ranks.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

#: Arrays that number points or cells (never the default field).
ID_ARRAYS = frozenset(n.lower() for n in (
    "GlobalNodeId", "GlobalNodeIds", "GlobalCellId", "GlobalCellIds", "GlobalElementId",
    "GlobalElementIds", "PedigreeNodeId", "PedigreeNodeIds", "PedigreeCellId",
    "PedigreeCellIds", "PedigreeElementId", "PedigreeElementIds", "vtkOriginalPointIds",
    "vtkOriginalCellIds", "vtkGhostType", "vtkValidPointMask", "ObjectId", "BlockId",
    "ElementBlockIds", "node_num_map", "elem_num_map", "node_id", "node_ids", "cell_id",
    "cell_ids", "element_id", "element_ids", "elem_id", "point_id", "point_ids", "ids", "id"))

#: Names of material, region and tag arrays, matched whole and case-insensitively
#: (``gmsh:*``, ``medit:*`` and the like by their prefix; ``*_id``, ``*_ids``) ...
TAG_NAMES = re.compile(
    r"(?i)((gmsh|medit|tetgen|flac3d|abaqus|avs|cgns|foam|exodus):.*|materials?|"
    r"material_?ids?|mat(_?ids?)?|regions?|region_?ids?|zones?|zone_?ids?|blocks?|"
    r"block_?ids?|parts?|part_?ids?|cell_?tags?|entity_?ids?|physical(_?ids?)?|"
    r"geometrical|tags?|(element|elem|cell|node|point)_?(ids?|numbers?|tags?|types?)|"
    r".+_ids?)")
#: ... and camel-case id arrays (``MaterialIds``, ``CellEntityIds``), case-sensitively.
CAMEL_IDS = re.compile(r"[A-Za-z0-9]*[a-z0-9]Ids?")

#: An integer field with at most this many distinct values is taken for a tag array.
TAG_DISTINCT = 32
#: Rows of each piece looked at to tell an integer id or tag array by its values.
TAG_SAMPLE = 1 << 20
#: Rows converted at a time when a range is taken (no converted copy of a whole field).
RANGE_BLOCK = 1 << 20


def is_tag_name(name: str) -> bool:
    """Whether ``name`` is that of an id, material, region or tag array."""
    return name.lower() in ID_ARRAYS or bool(TAG_NAMES.fullmatch(name)) or \
        bool(CAMEL_IDS.fullmatch(name))


def value_range(arr, spec: str | None = None, source: str = "<mesh>", component: str = "") -> tuple:
    """``(min, max, nonfinite)`` of the scalar of the field array ``arr`` that the API samples
    (:func:`pbvr.mesh.scalar_values`: float64, a vector's magnitude or ``component``), taken in
    blocks of rows so that no converted copy of the field is kept; ``(inf, -inf, 0)`` without
    rows. The range is over the finite values; ``nonfinite`` counts the others."""
    from .mesh import scalar_values

    lo, hi, bad = np.inf, -np.inf, 0
    n = len(arr)
    for a in range(0, n, RANGE_BLOCK):
        values, nonfinite = scalar_values(arr[a:a + RANGE_BLOCK], spec or "field", source,
                                          name=spec or "field", component=component)
        if nonfinite:
            bad += nonfinite
            values = values[np.isfinite(values)]
        if values.size:
            lo, hi = min(lo, float(values.min())), max(hi, float(values.max()))
    return lo, hi, bad


@dataclass(frozen=True)
class FieldStats:
    """The mergeable statistics of one field that its role and range follow from.

    ``order`` is the field's place in its mesh's field list (point fields first), ``rows`` its
    values, ``integer`` whether it is one column of integers, ``distinct_rows`` whether the
    first :data:`TAG_SAMPLE` rows of every piece are all distinct, ``distinct`` its distinct
    values while there are at most :data:`TAG_DISTINCT` (else None), ``lo``/``hi`` the range of
    its finite values (a vector's magnitude) and ``nonfinite`` its NaN/Inf values."""

    name: str
    location: str
    components: int
    order: int
    rows: int
    integer: bool
    distinct_rows: bool
    distinct: frozenset | None
    lo: float
    hi: float
    nonfinite: int

    @classmethod
    def of_array(cls, name: str, arr, location: str, order: int, source: str = "<mesh>",
                 ranged=None) -> "FieldStats":
        """The statistics of the field array ``arr``; ``ranged`` (a callable giving ``(lo,
        hi, nonfinite)``) stands for the range where the array's rows are not all the field's
        (a file's cell array of which some cells are skipped)."""
        shape = np.shape(arr)
        rows = int(shape[0]) if shape else 0
        components = 1 if len(shape) < 2 else int(shape[1])
        integer = np.asarray(arr[:0]).dtype.kind in "iub" and len(shape) == 1
        distinct_rows, distinct = False, None
        if integer and rows:
            head = np.unique(np.asarray(arr[:TAG_SAMPLE]))
            distinct_rows = head.size == min(rows, TAG_SAMPLE)
            if head.size <= TAG_DISTINCT:
                distinct = frozenset(head.tolist())
        elif integer:
            distinct_rows, distinct = True, frozenset()
        try:
            lo, hi, bad = ranged() if ranged is not None else value_range(arr, name, source)
        except Exception:  # values that are not numbers: a "data" field, refused when chosen
            lo, hi, bad = np.inf, -np.inf, max(rows, 1)
        return cls(name, location, components, order, rows, bool(integer), bool(distinct_rows),
                   distinct, float(lo), float(hi), int(bad))

    def merge(self, other: "FieldStats") -> "FieldStats":
        """The statistics of the field over both parts (associative and commutative)."""
        if self.distinct is None or other.distinct is None:
            distinct = None
        else:
            distinct = self.distinct | other.distinct
            distinct = distinct if len(distinct) <= TAG_DISTINCT else None
        return FieldStats(
            self.name, min(self.location, other.location),  # "cell" < "point": never mixed
            max(self.components, other.components), min(self.order, other.order),
            self.rows + other.rows, self.integer and other.integer,
            self.distinct_rows and other.distinct_rows, distinct, min(self.lo, other.lo),
            max(self.hi, other.hi), self.nonfinite + other.nonfinite)

    @property
    def varies(self) -> bool:
        return bool(self.hi > self.lo)

    @property
    def role(self) -> str:
        """``"id"``, ``"tag"``, ``"empty"``, ``"constant"`` or ``"data"`` (a field with NaN/Inf
        values too: choosing it gives the error that names them)."""
        if self.name.lower() in ID_ARRAYS:
            return "id"
        if is_tag_name(self.name):
            return "tag"
        if self.rows == 0:
            return "empty"
        if self.integer:
            if self.distinct_rows and self.rows > 1:
                return "id"
            if self.distinct is not None and len(self.distinct) > 1:
                return "tag"
        if self.nonfinite:
            return "data"
        return "data" if self.varies else "constant"


def choose_from_roles(names, role_of, varies, passed_over: bool = True) -> tuple:
    """``(name, why, passed)``: the default field among ``names`` given each one's role
    (``role_of(name)``) and whether it varies (``varies(name)``), with the fields passed over
    for it (``{role: [names]}``; with ``passed_over`` false, only those looked at before the
    choice). ``name`` is None where there is none."""
    roles, passed, chosen = {}, {}, None
    for name in names:
        roles[name] = role = role_of(name)
        if role != "data":
            passed.setdefault(role, []).append(name)
        elif chosen is None:
            chosen = name
            if not passed_over:
                break
    if chosen is not None:
        return chosen, "the first varying field that is not an id or tag array", passed
    for name, role in roles.items():
        if role == "tag" and varies(name):
            return name, "no varying data field: the first varying tag array", passed
    for name, role in roles.items():
        if role in ("constant", "tag", "id"):
            return name, "no varying field: every cell gets one colour", passed
    return None, "the mesh has no fields" if not names else "no field can be read", passed
