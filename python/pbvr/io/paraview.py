"""ParaView collections: ``.pvd`` (time steps and parts) and ``.vtm`` (VTK multiblock).

**.pvd** (``<VTKFile type="Collection">``): ``<DataSet timestep="T" part="P" file="F"/>``
elements name the files (relative to the ``.pvd``'s directory) of each time step and part.
The steps are the distinct ``timestep`` values in increasing order (a file without one is at
time 0); ``time_step`` picks one (default: the last, ``-1`` too), and the files of that step,
in the order of their ``part`` numbers (then file order), are read and joined as the pieces
of a ``.pvtu`` are (:func:`pbvr.io.pieces.read_piece_files`: global cell ids, ghost cells
dropped; fields not on every part are left out with a warning). Surface parts (``.vtp``
polygonal data, ``.stl``, ...) are left out with a warning; a step of surfaces only is a
one-line error saying so. A file may be of any format
pbvr reads (``.vtu``, ``.vts``, ``.pvtu``, ``.vtm``, legacy ``.vtk``, ...).

**.vtm** (``<VTKFile type="vtkMultiBlockDataSet">``, also ``vtkMultiPieceDataSet``,
``vtkPartitionedDataSet`` and ``vtkPartitionedDataSetCollection``): ``<Block>``, ``<Piece>``
and ``<Partitions>`` elements nest, ``<DataSet file="F"/>`` elements are the leaves. Every
leaf of an unstructured or structured grid (``.vtu .vts .pvtu .pvts``-less: the formats of
:data:`~pbvr.io.formats.FORMATS`, a nested ``.vtm`` too) is read, and all are joined into one
mesh (fields the blocks do not all have are left out, with a warning). Leaves of other types
(``.vtp`` polygonal data, ``.vti`` images, ``.vtr`` rectilinear grids, ...) are skipped with
one warning naming them; a leaf without a file is an empty block.

``mesh.metadata``: for a ``.pvd``, ``time_steps``, ``time_step``, ``time``, ``times`` and
``pieces_per_step``; for a ``.vtm`` (and a ``.pvd`` step of several parts), ``blocks``: the
name (the path of block names), the file type, the cells read, and why a block was not read.
A malformed collection, a missing file or a file that cannot be read is a one-line
:class:`~pbvr.errors.FormatError` naming the collection and the block.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

from ..errors import FormatError, OptionError, PbvrWarning
from ..mesh import Mesh
from .cells import printable, vtk_xml_body

#: Nesting of .vtm files in one another beyond which the reader stops (a file naming itself).
MAX_DEPTH = 16

#: Multiblock root types read like vtkMultiBlockDataSet.
MULTIBLOCK_TYPES = ("vtkMultiBlockDataSet", "vtkMultiPieceDataSet", "vtkPartitionedDataSet",
                    "vtkPartitionedDataSetCollection")

#: Surface files (polygonal data and the surface formats): parts without volume cells.
SURFACE_TYPES = (".vtp", ".pvtp", ".stl", ".ply", ".obj")

#: Leaf file types pbvr does not read, and what they hold.
OTHER_TYPES = {".vtp": "polygonal data", ".pvtp": "polygonal data", ".vti": "image data",
               ".pvti": "image data", ".vtr": "rectilinear grid", ".pvtr": "rectilinear grid",
               ".pvts": "structured grid pieces", ".vth": "hierarchical box data",
               ".vthb": "hierarchical box data", ".vtt": "table"}


# --- .pvd -----------------------------------------------------------------------------------

def _number(text, what: str, path: Path) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise FormatError(f"{path}: {what} {str(text)[:40]!r} is not a number") from None
    if not math.isfinite(value):
        raise FormatError(f"{path}: {what} {text!r} is not finite")
    return value


def pvd_steps(path) -> list:
    """``[(time, [(part, file), ...]), ...]`` of a ``.pvd``, steps in increasing time, the
    files of a step by part number (then file order)."""
    path = Path(path)
    body = vtk_xml_body(path, ("Collection",))
    steps: dict = {}
    for i, ds in enumerate(body.iter("DataSet")):
        name = (ds.get("file") or "").strip()
        if not name:
            raise FormatError(f"{path}: DataSet {i} has no file attribute")
        t = _number(ds.get("timestep", "0") or "0", f"DataSet {i} timestep", path)
        part = ds.get("part", "0") or "0"
        part = _number(part, f"DataSet {i} part", path)
        steps.setdefault(t, []).append((part, i, path.parent / name))
    if not steps:
        raise FormatError(f"{path}: the collection names no DataSet files")
    return [(t, [(p, f) for p, _, f in sorted(files, key=lambda x: (x[0], x[1]))])
            for t, files in sorted(steps.items())]


def pvd_times(path) -> list:
    """The times of the steps of a ``.pvd``."""
    return [t for t, _ in pvd_steps(path)]


def pick_step(path, n: int, step) -> int:
    """The index of ``step`` (default and ``-1``: the last) among ``n`` steps."""
    step = -1 if step is None else int(step)
    if not -n <= step < n:
        raise OptionError(f"{path}: time step {step} out of range; the file has {n} "
                          f"(0..{n - 1}, or -1 for the last)")
    return step % n


def read_pvd(path, time_step: int | None = None, *, tetrahedra: bool = False) -> Mesh:
    """The mesh of one time step of a ``.pvd`` collection (default: the last)."""
    from .pieces import read_piece_files

    path = Path(path)
    steps = pvd_steps(path)
    k = pick_step(path, len(steps), time_step)
    t, files = steps[k]
    surfaces = [f for _, f in files if f.suffix.lower() in SURFACE_TYPES]
    if surfaces and len(surfaces) == len(files):
        shown = ", ".join(printable(f.name, 60) for f in surfaces[:4])
        raise FormatError(f"{path}: its parts are surfaces (PolyData: {shown}"
                          f"{' ...' if len(surfaces) > 4 else ''}), not volume cells; pbvr "
                          f"renders volume meshes")
    if surfaces:
        warnings.warn(f"{path}: skipped {len(surfaces)} part(s) of time step {k} that are "
                      f"surfaces (PolyData): " + ", ".join(printable(f.name, 60)
                                                           for f in surfaces[:8]),
                      PbvrWarning, stacklevel=4)
        files = [(p, f) for p, f in files if f.suffix.lower() not in SURFACE_TYPES]
    names = [f"time step {k} part {p:g}" for p, _ in files]
    if len(files) == 1:
        mesh = _read_leaf(path, files[0][1], names[0], tetrahedra)
    else:
        mesh = read_piece_files(str(path), [f for _, f in files], names=names,
                                tetrahedra=tetrahedra, same_fields=False)
    meta = dict(getattr(mesh, "metadata", None) or {}) if len(files) == 1 else {}
    meta.update(format="ParaView collection", time_steps=len(steps), time_step=k, time=t,
                times=[s for s, _ in steps], pieces_per_step=len(files))
    if len(files) > 1:
        meta["blocks"] = [{"name": name, "type": f.suffix.lower().lstrip("."), "cells": n,
                           "read": True}
                          for name, (_, f), n in zip(names, files, mesh.piece_cells)]
    mesh.metadata = meta
    mesh.source = str(path)
    return mesh


def _read_leaf(label: Path, file: Path, name: str, tetrahedra: bool) -> Mesh:
    """One file of a collection, its errors naming the collection and the block."""
    from ..errors import MeshError
    from .extensions import read_format as read_unstructured_format

    where = f"{label}: {name} ({printable(str(file))})"
    if not file.is_file():
        raise FormatError(f"{where}: no such file" if not file.exists() else f"{where}: not a file")
    try:
        return read_unstructured_format(file, tetrahedra=tetrahedra)
    except FormatError as e:
        message = str(e)
        if message.startswith(f"{file}: "):
            message = message[len(str(file)) + 2:]
        raise FormatError(f"{where}: {message}") from None
    except (MeshError, OptionError) as e:
        raise FormatError(f"{where}: {e}") from None


# --- .vtm -----------------------------------------------------------------------------------

def vtm_leaves(path, depth: int = 0, prefix: str = "", seen=None) -> list:
    """``[(block name, file or None, why not read or None), ...]`` of a multiblock file, depth
    first; a nested ``.vtm`` is expanded in place."""
    from .extensions import FORMATS

    path = Path(path)
    seen = set() if seen is None else seen
    key = path.resolve()
    if depth > MAX_DEPTH or key in seen:
        raise FormatError(f"{path}: multiblock files nest more than {MAX_DEPTH} deep or name "
                          f"themselves")
    seen = seen | {key}
    body = vtk_xml_body(path, MULTIBLOCK_TYPES)
    out = []

    def walk(elem, names):
        for i, child in enumerate(list(elem)):
            label = printable(child.get("name") or
                              f"{str(child.tag).lower()} {child.get('index', i)}", 80)
            here = names + [label]
            if child.tag == "DataSet":
                name = (child.get("file") or "").strip()
                block = "/".join(here)
                if not name:
                    out.append((prefix + block, None, "empty block"))
                    continue
                file = path.parent / name
                ext = file.suffix.lower()
                if ext == ".vtm":
                    if not file.is_file():
                        raise FormatError(f"{path}: {block} ({file}): no such file")
                    out.extend(vtm_leaves(file, depth + 1, prefix + block + "/", seen))
                elif ext in OTHER_TYPES:
                    out.append((prefix + block, file, f"{ext} {OTHER_TYPES[ext]}"))
                elif ext in FORMATS:
                    out.append((prefix + block, file, None))
                else:
                    out.append((prefix + block, file, f"{ext or 'no extension'}: not a mesh "
                                                      f"format pbvr reads"))
            elif len(names) < 64:
                walk(child, here)

    walk(body, [])
    return out


def read_vtm(path, *, tetrahedra: bool = False) -> Mesh:
    """The blocks of a ``.vtm`` multiblock file that are grids, joined into one mesh."""
    from .pieces import read_piece_files

    path = Path(path)
    leaves = vtm_leaves(path)
    read = [(name, file) for name, file, why in leaves if why is None]
    not_read = [(name, why) for name, _, why in leaves if why is not None and why != "empty block"]
    if not_read:
        warnings.warn(f"{path}: skipped {len(not_read)} block(s) that are not grids: " +
                      ", ".join(f"{name} ({why})" for name, why in not_read[:8]) +
                      (" ..." if len(not_read) > 8 else ""), PbvrWarning, stacklevel=4)
    if not read:
        raise FormatError(f"{path}: no block is an unstructured or structured grid "
                          f"({len(leaves)} blocks)")
    mesh = read_piece_files(str(path), [f for _, f in read], names=[n for n, _ in read],
                            tetrahedra=tetrahedra, same_fields=False)
    blocks = []
    counts = iter(_piece_counts(mesh, len(read)))
    for name, file, why in leaves:
        if why is None:
            blocks.append({"name": name, "type": file.suffix.lower().lstrip("."),
                           "cells": next(counts), "read": True})
        else:
            blocks.append({"name": name, "type": file.suffix.lower().lstrip(".") if file
                           else "", "cells": 0, "read": False, "why": why})
    mesh.metadata = {"format": "VTK multiblock", "blocks": blocks}
    mesh.source = str(path)
    return mesh


def _piece_counts(mesh, n: int) -> list:
    counts = getattr(mesh, "piece_cells", None)
    return list(counts) if counts is not None else [0] * n
