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
from .extensions import FORMATS
from .extensions import read_format as read_unstructured_format
from .meshio_io import warn_skipped
from .joining import (GHOST_ARRAY, GHOST_DUPLICATE_CELL, GLOBAL_ID_ARRAYS, adopt_global_ids,  # noqa: F401
                      compare_fields, field_signature, global_ids, join_pieces, keep_cells)

#: Cell arrays that hold global cell ids, in the order they are looked for.
_GLOB_CHARACTERS = set("*?[")


def is_multi_piece(path) -> bool:
    """Whether ``path`` names several pieces: a ``.pvtu`` file, a directory, or a glob pattern
    that is not the name of an existing file."""
    from .extensions import is_openfoam_case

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
    from .extensions import COLLECTION_EXTENSIONS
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
    from .extensions import is_openfoam_case
    return path.is_file() or (path.is_dir() and is_openfoam_case(path))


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
                mesh = keep_cells(mesh, ~duplicate)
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
        fields = field_signature(mesh)
        if first_fields is None:
            first_fields = fields
        elif same_fields:
            compare_fields(first_fields, fields, where)
        if ids_array is not None:
            mesh.cell_ids = global_ids(ids_array, f"{where}: cell array {names[0]!r}")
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

    from .openfoam import processor_directories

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


def read_decomposed(path, time_step: int | None = None) -> Mesh:
    """A decomposed case (``processor0``, ``processor1``, ... each a case of its own) read as
    pieces, one per processor directory in numeric order, joined: cells numbered consecutively
    across the processors, the fields of the same time (``time_step``) in every processor."""
    from .openfoam import decomposed_times, joined_patches

    decomposed_times(path)
    pieces = list(read_pieces(path, warn=False, time_step=time_step))
    mesh = join_pieces(pieces, str(path))
    meta = dict(getattr(pieces[0], "metadata", {}) or {})
    meta.pop("patches", None)
    splits = [p.metadata["split_cells"] for p in pieces if "split_cells" in p.metadata]
    meta.pop("split_cells", None)
    if splits:
        meta["split_cells"] = (sum(a for a, _ in splits), sum(b for _, b in splits))
    meta["processors"] = len(pieces)
    mesh.metadata = meta
    mesh.sets = {"patches": joined_patches(pieces)}
    # Cell zones: each processor's, its cells numbered after the processors before it.
    meta.pop("zones", None)
    zones, base = {}, 0
    for p in pieces:
        for name, cells in ((getattr(p, "sets", None) or {}).get("cell_zones", {})).items():
            zones[name] = np.concatenate([zones.get(name, np.zeros(0, np.int64)), cells + base])
        base += p.n_cells
    if zones:
        mesh.sets["cell_zones"] = zones
        meta["zones"] = [{"name": name, "type": "cellZone", "cells": int(c.size)}
                         for name, c in zones.items()]
    return mesh
