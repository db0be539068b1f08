"""Meshes stored as several pieces: a ``.pvtu`` file, a directory of piece files, a glob pattern.

Three ways to name the pieces:

- a **.pvtu** file (VTK XML ``PUnstructuredGrid``): its ``<Piece Source="...">`` elements, in
  file order, name ``.vtu`` files relative to the ``.pvtu``'s directory; each is read with the
  VTK XML reader (:mod:`.vtu`);
- a **directory**: every mesh file in it (an extension of :data:`pbvr.io.FORMATS` other than
  those of files that name other files, ``.pvtu .pvd .vtm .foam``; hidden files and
  sub-directories are left out; an OpenFOAM case directory is one mesh, not pieces);
- a **glob pattern** such as ``"out_*.vtu"`` (quote it on a shell command line), when no file
  has that exact name: the mesh files it matches.

Directory entries and glob matches are read in the order of their names, with runs of digits
compared as numbers (``out_2.vtu`` before ``out_10.vtu``).

:func:`read_pieces` yields the pieces one at a time, so a caller can hold one piece in memory;
:func:`read_multi` (what :func:`pbvr.io.read` does with such an input) joins them into one mesh.

Global cell ids (docs/CONVENTIONS.md item 8: the random streams are keyed by them, so a mesh
split into any pieces renders the image of the whole when the ids are kept). A piece that has a
cell array named one of :data:`GLOBAL_ID_ARRAYS` takes its ids from it (the array is then not a
field); otherwise the cells are numbered consecutively across the pieces in piece order, so the
pieces of a mesh split in its cell order get the cell numbers of the whole. All pieces or none
must carry ids; ids must be non-negative integers, unique over the pieces.

Ghost cells: cells whose ``vtkGhostType`` cell array has the duplicate-cell bit (1) set are
copies of cells another piece owns, and are dropped; ``vtkGhostType`` arrays are not fields.

Points are not merged across pieces: a point on the interface of two pieces appears once per
piece (every cell is sampled on its own, so duplicated points change nothing).

Every piece must have the same fields (names and numbers of components) as the first; a missing
piece file, a piece that cannot be read, a piece with other fields or a malformed ``.pvtu`` is a
one-line :class:`~pbvr.errors.FormatError` naming the input and the piece.
"""

from __future__ import annotations

import glob as _glob
import re
from pathlib import Path
from typing import Iterator

import numpy as np

from ..errors import FormatError, MeshError, OptionError
from ..mesh import Mesh
from .cells import vtk_xml_body
from .formats import FORMATS, read_unstructured_format
from .meshio_io import warn_skipped

#: Cell arrays that hold global cell ids, in the order they are looked for.
GLOBAL_ID_ARRAYS = ("GlobalCellIds", "vtkGlobalCellIds", "GlobalElementIds")
#: VTK's ghost-cell marker array and its duplicate-cell bit.
GHOST_ARRAY = "vtkGhostType"
GHOST_DUPLICATE_CELL = 1

_GLOB_CHARACTERS = set("*?[")


def is_multi_piece(path) -> bool:
    """Whether ``path`` names several pieces: a ``.pvtu`` file, a directory, or a glob pattern
    that is not the name of an existing file."""
    from .formats import is_openfoam_case

    from .openfoam import processor_directories

    path = Path(path)
    if path.suffix.lower() == ".pvtu" and not path.is_dir():
        return True
    if processor_directories(path):
        return True  # a decomposed OpenFOAM case: its processor directories
    if path.is_dir():
        return not is_openfoam_case(path)  # a case directory is one mesh
    return bool(_GLOB_CHARACTERS & set(str(path))) and not path.exists()


def _natural_key(path: Path):
    parts = re.split(r"(\d+)", str(path))
    return [int(p) if i % 2 else p for i, p in enumerate(parts)]


def _piece_extensions() -> set:
    from .formats import COLLECTION_EXTENSIONS
    return {ext for ext in FORMATS if ext not in COLLECTION_EXTENSIONS}


def _mesh_files(candidates, extensions) -> list:
    files = [p for p in candidates
             if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in extensions]
    return sorted(files, key=_natural_key)


def _pvtu_sources(path: Path) -> list:
    grid = vtk_xml_body(path, ("PUnstructuredGrid",))
    pieces = grid.findall("Piece")
    if not pieces:
        raise FormatError(f"{path}: no <Piece> element")
    sources = []
    for i, piece in enumerate(pieces):
        source = (piece.get("Source") or "").strip()
        if not source:
            raise FormatError(f"{path}: piece {i} has no Source attribute")
        sources.append(path.parent / source)
    return sources


def piece_files(spec) -> list:
    """The piece files ``spec`` names (a ``.pvtu``, a directory or a glob pattern), in piece
    order. A ``.pvtu``'s pieces are listed whether or not they exist (reading reports a missing
    one); a directory or a pattern that names no mesh file is a :class:`FormatError`."""
    from .openfoam import decomposed_times, processor_directories

    path = Path(spec)
    if path.suffix.lower() == ".pvtu" and not path.is_dir():
        return _pvtu_sources(path)
    procs = processor_directories(path)
    if procs:
        decomposed_times(path)  # every processor has the same times
        return procs
    extensions = _piece_extensions()
    if path.is_dir():
        files = _mesh_files(path.iterdir(), extensions)
        if not files:
            raise FormatError(f"{path}: directory holds no mesh files (extensions "
                              f"{' '.join(sorted(extensions))}; a .pvtu is read by its own path)")
        return files
    matches = [Path(m) for m in _glob.glob(str(path))]
    files = _mesh_files(matches, extensions)
    if not files:
        what = f"matches {len(matches)} entries, none a mesh file" if matches else \
            "matches no files"
        raise FormatError(f"{path}: pattern {what}")
    return files


def _read_piece(path: Path, tetrahedra: bool = False, time_step: int | None = None) -> Mesh:
    if path.is_dir():  # a processor directory of a decomposed OpenFOAM case
        from .openfoam import read_openfoam
        return read_openfoam(path, time_step)
    return read_unstructured_format(path, tetrahedra=tetrahedra)


def _is_piece(path: Path) -> bool:
    from .formats import is_openfoam_case
    return path.is_file() or (path.is_dir() and is_openfoam_case(path))


def _keep_cells(mesh: Mesh, keep: np.ndarray) -> Mesh:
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


def _global_ids(arr: np.ndarray, what: str) -> np.ndarray:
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
        ids = _global_ids(mesh.cell_data.pop(names[0]), f"{mesh.source}: cell array {names[0]!r}")
        for other in names[1:]:
            mesh.cell_data.pop(other)
        if np.unique(ids).size != ids.size:
            raise FormatError(f"{mesh.source}: cell array {names[0]!r} repeats ids")
        mesh.cell_ids = ids
    return mesh


def _signature(mesh: Mesh) -> dict:
    return {(kind, name): np.shape(arr)[1:]
            for kind, data in (("point", mesh.point_data), ("cell", mesh.cell_data))
            for name, arr in data.items()}


def _describe(kind_name, shape) -> str:
    kind, name = kind_name
    comps = f", {shape[0]} components" if shape else ""
    return f"{kind} field {name!r}{comps}"


def _compare_fields(first: dict, this: dict, where: str) -> None:
    if this == first:
        return
    missing = [_describe(k, first[k]) for k in first if k not in this]
    extra = [_describe(k, this[k]) for k in this if k not in first]
    changed = [f"{_describe(k, this[k])} (the first piece: {first[k][0] if first[k] else 1})"
               for k in this if k in first and this[k] != first[k]]
    parts = ([f"lacks {', '.join(missing)}"] if missing else []) + \
            ([f"has the extra {', '.join(extra)}"] if extra else []) + \
            ([f"has {', '.join(changed)}"] if changed else [])
    raise FormatError(f"{where}: other fields than the first piece: {'; '.join(parts)}")


def read_pieces(spec, *, warn: bool = True, time_step: int | None = None) -> Iterator[Mesh]:
    """The pieces of ``spec`` (a ``.pvtu``, a directory or a glob pattern), one at a time.

    Each piece is a :class:`~pbvr.mesh.Mesh` whose ``cell_ids`` are its global cell ids, with
    ``source`` its file and ``skipped`` the cells its reader left out (reported in one warning
    per piece unless ``warn`` is false). The list of pieces is checked at the call; each piece
    is read and checked when the iteration reaches it. ``time_step`` picks the time of the
    processor directories of a decomposed OpenFOAM case (the same in all; default: the last).
    """
    label = str(spec)
    paths = piece_files(spec)
    return _iter_pieces(label, paths, Path(spec).suffix.lower() == ".pvtu", warn,
                        time_step=time_step)


def read_piece_block(spec, block: range, *, warn: bool = False,
                     time_step: int | None = None) -> list:
    """Pieces ``block`` (indices in the order of :func:`piece_files`) of ``spec``, read now:
    the share of one process of a distributed run. Cells without global id arrays are
    numbered from 0 in piece order within the block and marked ``numbered`` (the caller adds
    the cells of the pieces before the block)."""
    label = str(spec)
    paths = piece_files(spec)
    return list(_iter_pieces(label, paths[block.start:block.stop], Path(spec).suffix.lower() == ".pvtu",
                             warn, first_index=block.start, time_step=time_step))


def _iter_pieces(label: str, paths: list, from_pvtu: bool, warn: bool,
                 first_index: int = 0, *, tetrahedra: bool = False,
                 same_fields: bool = True, labels=None,
                 time_step: int | None = None) -> Iterator[Mesh]:
    """The pieces ``paths`` read in turn (ghost cells dropped, global ids given); with
    ``same_fields`` every piece must have the first's fields. ``labels``, when given, name
    the pieces in messages instead of their indices."""
    first_fields = None
    id_name = None
    next_id = 0
    for i, path in enumerate(paths):
        where = f"{label}: {labels[i]} ({path})" if labels is not None else \
            f"{label}: piece {first_index + i} ({path})" if from_pvtu else f"{label}: piece {path}"
        if not _is_piece(path):
            raise FormatError(f"{where}: no such file" if not path.exists() else
                              f"{where}: not a file")
        try:
            mesh = _read_piece(path, tetrahedra, time_step)
        except FormatError as e:
            message = str(e)
            if message.startswith(f"{path}: "):
                message = message[len(str(path)) + 2:]
            raise FormatError(f"{where}: {message}") from None
        except (MeshError, OptionError) as e:
            raise FormatError(f"{where}: {e}") from None
        skipped = getattr(mesh, "skipped", None) or {}
        mesh.point_data.pop(GHOST_ARRAY, None)
        ghost = mesh.cell_data.pop(GHOST_ARRAY, None)
        if ghost is not None:
            ghost = np.asarray(ghost)
            duplicate = (ghost.astype(np.int64) & GHOST_DUPLICATE_CELL) != 0 \
                if ghost.ndim == 1 and ghost.dtype.kind in "iu" else None
            if duplicate is not None and duplicate.any():
                mesh = _keep_cells(mesh, ~duplicate)
        names = [n for n in GLOBAL_ID_ARRAYS if n in mesh.cell_data]
        ids_array = mesh.cell_data.pop(names[0]) if names else None
        for other in names[1:]:
            mesh.cell_data.pop(other)
        if i == 0:
            id_name = names[0] if names else None
        elif (ids_array is None) != (id_name is None):
            has = f"has no global cell id array ({' / '.join(GLOBAL_ID_ARRAYS)}) but the first " \
                  f"piece has {id_name!r}" if ids_array is None else \
                  f"has a global cell id array {names[0]!r} but the first piece has none"
            raise FormatError(f"{where}: {has}")
        fields = _signature(mesh)
        if first_fields is None:
            first_fields = fields
        elif same_fields:
            _compare_fields(first_fields, fields, where)
        if ids_array is not None:
            mesh.cell_ids = _global_ids(ids_array, f"{where}: cell array {names[0]!r}")
        else:
            mesh.cell_ids = np.arange(next_id, next_id + mesh.n_cells, dtype=np.uint64)
            mesh.numbered = True
        next_id += mesh.n_cells
        mesh.source = str(path)
        mesh.skipped = dict(skipped)
        mesh.piece_index = i
        if warn:
            warn_skipped(mesh, stacklevel=4)
        yield mesh


def summarize_pieces(spec, time_step: int | None = None) -> Iterator:
    """Per piece of ``spec``, what a summary pass needs (counts, cell types, bounds, field
    names and ranges: the methods :class:`pbvr.pipeline.PiecesSummary` calls): for a ``.vtu``
    piece of raw appended arrays without ghost cells, computed from the mapped file without
    building the mesh (:class:`~pbvr.io.vtu.VtuSummary`); else the piece read."""
    from .vtu import open_vtu

    label = str(spec)
    paths = piece_files(spec)
    from_pvtu = Path(spec).suffix.lower() == ".pvtu"
    for i, path in enumerate(paths):
        if path.suffix.lower() == ".vtu" and path.is_file():
            try:
                vtu = open_vtu(path)
                light = vtu.ranged() and not any(
                    e.get("Name") == GHOST_ARRAY for e in vtu.pieces[0].iter("DataArray"))
                if light:
                    yield vtu.summary()
                    continue
            except (FormatError, MeshError) as e:
                message = str(e)
                if message.startswith(f"{path}: "):
                    message = message[len(str(path)) + 2:]
                where = f"{label}: piece {i} ({path})" if from_pvtu else f"{label}: piece {path}"
                raise FormatError(f"{where}: {message}") from None
        yield from _iter_pieces(label, [path], from_pvtu, False, first_index=i,
                                time_step=time_step)


def chunked_vtu(path, cells_per_chunk: int):
    """For a single ``.vtu`` of one piece of raw appended arrays with more than
    ``cells_per_chunk`` cells: a function giving a fresh iterator over consecutive cell ranges
    of it, each read as a mesh of its own with the global ids of a whole read (memory: one
    range); else None."""
    from .meshio_io import warn_skipped
    from .vtu import open_vtu

    path = Path(path)
    if path.suffix.lower() != ".vtu" or not path.is_file() or cells_per_chunk <= 0:
        return None
    vtu = open_vtu(path)
    if not vtu.ranged() or vtu.n_cells <= cells_per_chunk:
        return None
    ranges = vtu.chunks(cells_per_chunk)
    with_ids = [n for n in GLOBAL_ID_ARRAYS
                if any(e.get("Name") == n for e in vtu.pieces[0].iter("DataArray"))]
    keep = vtu.kept()
    skipped = {}
    if not keep.all():
        from .cells import vtk_type_name
        types = vtu._cells(0, connectivity=False)[2]
        codes, counts = np.unique(np.asarray(types)[~keep], return_counts=True)
        skipped = {vtk_type_name(int(c)): int(k) for c, k in zip(codes, counts)}
    # Nothing of the mapping is kept (its resident pages would stay with it): every pass
    # maps the file anew.
    del vtu

    def chunks():
        if skipped:
            probe = Mesh(np.zeros((0, 3)), np.zeros(0, np.uint8), np.zeros(1, np.int64),
                         np.zeros(0, np.int64), source=str(path))
            probe.skipped = dict(skipped)
            warn_skipped(probe, stacklevel=4)
        for k, (a, b) in enumerate(ranges):
            # A fresh mapping per range: the pages read for one range are released with it,
            # so the resident set stays about one range, not the whole file.
            part = open_vtu(path)
            part._keep = keep
            try:
                mesh = part.read_cells([(a, b)])
            except FormatError:
                raise
            except (ValueError, IndexError, TypeError, OverflowError) as e:
                raise FormatError(f"{path}: malformed VTK XML file ({e})") from None
            del part
            if with_ids:
                mesh = adopt_global_ids(mesh)
            mesh.piece_index = k
            yield mesh

    chunks.summary = lambda: open_vtu(path).summary()
    chunks.count = len(ranges)
    return chunks


def read_multi(spec, time_step: int | None = None) -> Mesh:
    """All the pieces of ``spec`` joined into one mesh (points not merged; cells, fields and
    global cell ids in piece order). Its ``skipped`` sums the pieces', reported in one warning.
    """

    from .openfoam import processor_directories, read_decomposed

    if processor_directories(spec):
        mesh = read_decomposed(spec, time_step)
        warn_skipped(mesh, stacklevel=4)
        return mesh
    label = str(spec)
    mesh = join_pieces(list(read_pieces(spec, warn=False)), label)
    warn_skipped(mesh, stacklevel=4)
    return mesh


def read_piece_files(label: str, paths: list, *, names=None, tetrahedra: bool = False,
                     same_fields: bool = True) -> Mesh:
    """The files ``paths`` read as the pieces of one mesh (as a ``.pvtu``'s are) and joined
    (:func:`join_pieces`); ``names`` name them in messages. Without ``same_fields`` the pieces
    may have other fields: the fields they all have are kept (with a warning for the
    others)."""
    pieces = list(_iter_pieces(label, list(paths), True, False, tetrahedra=tetrahedra,
                               same_fields=same_fields, labels=names))
    return join_pieces(pieces, label, common_fields=not same_fields)


def join_pieces(pieces: list, label: str, *, common_fields: bool = False) -> Mesh:
    """Pieces (meshes with their global cell ids) joined into one mesh: points not merged,
    cells, fields and global cell ids in piece order, ``skipped`` summed. With
    ``common_fields`` only the fields every piece has (with the same components) are kept, and
    a warning names the others; else every piece must have the first's."""
    import warnings

    from ..errors import PbvrWarning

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
