"""Joining pieces: global cell ids, ghost cells and the fields every piece must share, the
part of reading a mesh in pieces that the readers of single formats need too (a ``.vtu``'s
id array, a CGNS file's zones, an OpenFOAM case's processors)."""

from __future__ import annotations

import warnings

import numpy as np

from ..errors import FormatError, PbvrWarning
from ..mesh import Mesh

#: Cell arrays that hold global cell ids (the first present is taken).
GLOBAL_ID_ARRAYS = ("GlobalCellIds", "vtkGlobalCellIds", "GlobalElementIds")
#: VTK's ghost-cell marker array and its duplicate-cell bit.
GHOST_ARRAY = "vtkGhostType"
GHOST_DUPLICATE_CELL = 1


def keep_cells(mesh: Mesh, keep: np.ndarray) -> Mesh:
    """``mesh`` with only the cells where ``keep`` is true (points unchanged)."""
    sizes = np.diff(mesh.offsets)[keep]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    starts = mesh.offsets[:-1][keep]
    index = np.repeat(starts - offsets[:-1], sizes) + np.arange(int(offsets[-1]))
    out = Mesh(mesh.points, mesh.cell_types[keep], offsets, mesh.connectivity[index],
               dict(mesh.point_data), {k: v[keep] for k, v in mesh.cell_data.items()},
               source=mesh.source)
    out.skipped = getattr(mesh, "skipped", {})
    return out


def global_ids(arr: np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.ndim != 1:
        raise FormatError(f"{what} has {arr.shape[1]} components, expected 1")
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or np.any(arr != np.floor(arr)):
            raise FormatError(f"{what} holds values that are not integers")
        if arr.size and (arr.min() < 0 or arr.max() >= 2.0 ** 64):
            raise FormatError(f"{what} holds ids outside 0..2^64-1")
    elif arr.dtype.kind == "i":
        if arr.size and arr.min() < 0:
            raise FormatError(f"{what} holds negative ids (smallest {int(arr.min())})")
    elif arr.dtype.kind != "u":
        raise FormatError(f"{what} is not numeric")
    return np.ascontiguousarray(arr.astype(np.uint64))


def adopt_global_ids(mesh: Mesh) -> Mesh:
    """Take a single file's global cell ids from its id array (as for pieces), so that a file
    renders the same whether it is read alone or as one piece of several."""
    names = [n for n in GLOBAL_ID_ARRAYS if n in mesh.cell_data]
    if names:
        ids = global_ids(mesh.cell_data.pop(names[0]), f"{mesh.source}: cell array {names[0]!r}")
        for other in names[1:]:
            mesh.cell_data.pop(other)
        if np.unique(ids).size != ids.size:
            raise FormatError(f"{mesh.source}: cell array {names[0]!r} repeats ids")
        mesh.cell_ids = ids
    return mesh


def field_signature(mesh: Mesh) -> dict:
    return {(kind, name): np.shape(arr)[1:]
            for kind, data in (("point", mesh.point_data), ("cell", mesh.cell_data))
            for name, arr in data.items()}


def describe_field(kind_name, shape) -> str:
    kind, name = kind_name
    comps = f", {shape[0]} components" if shape else ""
    return f"{kind} field {name!r}{comps}"


def compare_fields(first: dict, this: dict, where: str) -> None:
    if this == first:
        return
    missing = [describe_field(k, first[k]) for k in first if k not in this]
    extra = [describe_field(k, this[k]) for k in this if k not in first]
    changed = [f"{describe_field(k, this[k])} (the first piece: {first[k][0] if first[k] else 1})"
               for k in this if k in first and this[k] != first[k]]
    parts = ([f"lacks {', '.join(missing)}"] if missing else []) + \
            ([f"has the extra {', '.join(extra)}"] if extra else []) + \
            ([f"has {', '.join(changed)}"] if changed else [])
    raise FormatError(f"{where}: other fields than the first piece: {'; '.join(parts)}")


def join_pieces(pieces: list, label: str, *, common_fields: bool = False) -> Mesh:
    """Pieces (meshes with their global cell ids) joined into one mesh: points not merged,
    cells, fields and global cell ids in piece order, ``skipped`` summed. With
    ``common_fields`` only the fields every piece has (with the same components) are kept, and
    a warning names the others; else every piece must have the first's."""
    if not pieces:
        raise FormatError(f"{label}: no pieces")
    n_points = np.cumsum([0] + [p.n_points for p in pieces])
    n_conn = np.cumsum([0] + [p.connectivity.shape[0] for p in pieces])
    points = np.concatenate([p.points for p in pieces])
    cell_types = np.concatenate([p.cell_types for p in pieces])
    offsets = np.concatenate([[0]] + [p.offsets[1:] + n_conn[k] for k, p in enumerate(pieces)])
    connectivity = np.concatenate([p.connectivity + n_points[k] for k, p in enumerate(pieces)])
    first = pieces[0]
    dropped = set()

    def common(kind):
        names = {}
        for name, arr in getattr(first, kind).items():
            if all(name in getattr(p, kind) and
                   np.shape(getattr(p, kind)[name])[1:] == np.shape(arr)[1:] for p in pieces):
                names[name] = None
        for p in pieces:
            dropped.update(n for n in getattr(p, kind) if n not in names)
        return names

    point_names = common("point_data") if common_fields else first.point_data
    cell_names = common("cell_data") if common_fields else first.cell_data
    if dropped:
        warnings.warn(f"{label}: fields not on every piece, left out: "
                      f"{', '.join(sorted(dropped))}", PbvrWarning, stacklevel=3)
    point_data = {name: np.concatenate([p.point_data[name] for p in pieces])
                  for name in point_names}
    cell_data = {name: np.concatenate([p.cell_data[name] for p in pieces])
                 for name in cell_names}
    cell_ids = np.concatenate([p.cell_ids for p in pieces])
    if cell_ids.size > 1:
        ordered = np.sort(cell_ids)
        repeated = ordered[1:] == ordered[:-1]
        if repeated.any():
            example = int(ordered[1:][repeated][0])
            raise FormatError(f"{label}: {int(repeated.sum())} cells repeat the global cell id of "
                              f"another cell (e.g. id {example}); global cell ids must be unique")
    skipped: dict = {}
    for p in pieces:
        for name, n in p.skipped.items():
            skipped[name] = skipped.get(name, 0) + n
    mesh = Mesh(points, cell_types, offsets, connectivity, point_data, cell_data,
                cell_ids=cell_ids, source=label)
    mesh.skipped = skipped
    mesh.pieces = len(pieces)
    mesh.piece_cells = [p.n_cells for p in pieces]
    return mesh
