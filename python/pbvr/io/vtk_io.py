"""Meshes from VTK objects, and files pbvr does not read itself read through VTK (optional:
``pip install pbvr[vtk]``, or ``pip install vtk``).

:func:`from_vtk` converts a ``vtkUnstructuredGrid``, ``vtkStructuredGrid``, ``vtkImageData``,
``vtkRectilinearGrid`` (any ``vtkDataSet``; a PyVista dataset is one) or a
``vtkMultiBlockDataSet`` (its leaves appended) into a :class:`~pbvr.mesh.Mesh`: VTK cell types
mapped to pbvr's (voxels as hexahedra; a multiblock's leaves without volume cells left out and
their cells counted as skipped), polyhedra (``VTK_POLYHEDRON``) split into tetrahedra and
pyramids on their cell and face centres as the OpenFOAM reader splits them
(:func:`pbvr.io.openfoam.split_polyhedron`; the pieces carry the cell's fields,
``mesh.original_cells`` gives the VTK cell of each mesh cell), other types counted in
``mesh.skipped``. Numeric point and cell arrays become fields (cell arrays carried to the
pieces of a split polyhedron; an array that not every leaf with volume cells has is left out,
with a warning).

:func:`read_vtk` reads the files of :data:`VTK_READERS` (EnSight ``.case``, Fluent ``.cas`` and
CFF ``.cas.h5`` with its ``.dat.h5`` beside it (cell zones and their cell fields), VTK
XML image data and rectilinear grids and their parallel forms) with the matching VTK reader,
for :func:`pbvr.io.read`. Surface files (``.vtp``, ``.stl``, ...) are not volumes and are not
read.
"""

from __future__ import annotations

import glob
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..mesh import Mesh
from .cells import VTK_KEPT, VTK_VOXEL, mesh_from_vtk, one_line, printable

#: Extension -> (format name, VTK reader class, how the reader is given the file).
VTK_READERS = {
    ".case": ("EnSight Gold case", "vtkGenericEnSightReader", "SetCaseFileName"),
    ".cas": ("Fluent case", "vtkFLUENTReader", "SetFileName"),
    ".cas.h5": ("Fluent CFF case", "vtkFLUENTCFFReader", "SetFileName"),
    ".vti": ("VTK XML image data", "vtkXMLImageDataReader", "SetFileName"),
    ".vtr": ("VTK XML rectilinear grid", "vtkXMLRectilinearGridReader", "SetFileName"),
    ".pvti": ("VTK XML image data pieces", "vtkXMLPImageDataReader", "SetFileName"),
    ".pvtr": ("VTK XML rectilinear grid pieces", "vtkXMLPRectilinearGridReader",
              "SetFileName"),
    ".pvts": ("VTK XML structured grid pieces", "vtkXMLPStructuredGridReader", "SetFileName"),
}

#: Extensions of two parts (the Fluent CFF files ``NAME.cas.h5`` and ``NAME.dat.h5``).
DOUBLE_EXTENSIONS = (".cas.h5", ".dat.h5")


def extension(path) -> str:
    """The extension that names a file's format: ``.cas.h5`` and ``.dat.h5`` whole, else the
    suffix, in lower case."""
    name = Path(path).name.lower()
    return next((e for e in DOUBLE_EXTENSIONS if name.endswith(e)), Path(path).suffix.lower())


#: Surface formats: not volumes, so not read.
SURFACE_EXTENSIONS = (".vtp", ".pvtp", ".stl", ".ply", ".obj")

VTK_POLYHEDRON = 42


def _vtk(what: str):
    try:
        import vtk
        from vtkmodules.util import numpy_support
    except ImportError:
        raise FormatError(f"{what} needs VTK (pip install vtk, or pip install pbvr[vtk])") \
            from None
    return vtk, numpy_support


def _arrays(data, n: int, to_numpy) -> dict:
    out = {}
    for i in range(data.GetNumberOfArrays()):
        arr = data.GetArray(i)  # None for string and other non-numeric arrays
        if arr is None:
            continue
        values = np.asarray(to_numpy(arr))
        if values.shape[0] != n:
            continue
        if values.ndim == 2 and values.shape[1] == 1:
            values = values[:, 0]
        out[arr.GetName() or f"array{i}"] = values
    return out


def _cell_types(vtk, ug):
    """The cell types array (``GetCellTypes()`` from VTK 9.6, ``GetCellTypesArray()``
    before)."""
    try:
        arr = ug.GetCellTypes()
        if isinstance(arr, vtk.vtkDataArray):
            return arr
    except TypeError:
        pass
    return ug.GetCellTypesArray()


def _leaf_types(vtk, ns, leaf) -> np.ndarray:
    """The VTK cell types of a dataset's cells."""
    if isinstance(leaf, vtk.vtkUnstructuredGrid):
        return np.asarray(ns.vtk_to_numpy(_cell_types(vtk, leaf)), np.int64)
    n = leaf.GetNumberOfCells()
    if isinstance(leaf, (vtk.vtkStructuredGrid, vtk.vtkImageData, vtk.vtkRectilinearGrid)):
        return np.full(n, leaf.GetCellType(0) if n else 0, np.int64)  # (one type throughout)
    return np.array([leaf.GetCellType(c) for c in range(n)], np.int64)


def _array_names(data) -> set:
    return {data.GetArrayName(i) for i in range(data.GetNumberOfArrays())
            if data.GetArray(i) is not None}


def _unstructured(vtk, ns, obj, source: str):
    """``(grid, skipped, dropped)``: ``obj`` as one vtkUnstructuredGrid (a multiblock's leaves
    appended), the cells of the leaves left out by type name, and the fields left out.

    Leaves without a volume cell (the surface parts of an EnSight case, which carry none of
    the per-element variables of its volume parts) are left out, their cells counted as
    skipped: appended, they would make VTK drop every array the volume parts have and they
    lack. Arrays that some volume leaves lack are dropped by the append (``dropped``)."""
    if isinstance(obj, vtk.vtkUnstructuredGrid):
        return obj, {}, []
    if isinstance(obj, vtk.vtkCompositeDataSet):
        from .cells import count, vtk_type_name

        volume_types = np.array(sorted(set(VTK_KEPT) | {VTK_VOXEL, VTK_POLYHEDRON}))
        leaves = []
        it = obj.NewIterator()
        it.InitTraversal()
        while not it.IsDoneWithTraversal():
            leaf = it.GetCurrentDataObject()
            if isinstance(leaf, vtk.vtkDataSet) and leaf.GetNumberOfCells():
                types = _leaf_types(vtk, ns, leaf)
                leaves.append((leaf, types, bool(np.isin(types, volume_types).any())))
            it.GoToNextItem()
        if not leaves:
            raise FormatError(f"{source}: no cells in any block")
        skipped: dict = {}
        if any(volume for _, _, volume in leaves):
            for _, types, volume in leaves:
                if not volume:
                    codes, counts = np.unique(types, return_counts=True)
                    for code, k in zip(codes, counts):
                        count(skipped, vtk_type_name(code), k)
            leaves = [leaf for leaf in leaves if leaf[2]]
        dropped = []
        for kind in ("GetPointData", "GetCellData"):
            names = [_array_names(getattr(leaf, kind)()) for leaf, _, _ in leaves]
            dropped += sorted(set().union(*names) - set.intersection(*names))
        append = vtk.vtkAppendFilter()
        for leaf, _, _ in leaves:
            append.AddInputData(leaf)
        append.Update()
        return append.GetOutput(), skipped, dropped
    if isinstance(obj, vtk.vtkDataSet):
        append = vtk.vtkAppendFilter()
        append.AddInputData(obj)
        append.Update()
        return append.GetOutput(), {}, []
    raise FormatError(f"{source}: not a VTK dataset ({type(obj).__name__})")


def from_vtk(obj, source: str = "<vtk dataset>") -> Mesh:
    """A :class:`~pbvr.mesh.Mesh` from a VTK dataset or multiblock (or a PyVista dataset); see
    the module's description. Skipped cells are in ``mesh.skipped`` (not warned of here:
    :func:`pbvr.io.read` and :meth:`pbvr.Mesh.from_vtk` report them)."""
    vtk, ns = _vtk("from_vtk")
    ug, skipped_leaves, dropped = _unstructured(vtk, ns, obj, source)
    if dropped:
        import warnings

        from ..errors import PbvrWarning
        warnings.warn(f"{source}: fields not on every block with volume cells left out: "
                      f"{', '.join(map(str, dropped))}", PbvrWarning, stacklevel=3)
    n_cells = ug.GetNumberOfCells()
    pts = ug.GetPoints()
    points = np.asarray(ns.vtk_to_numpy(pts.GetData()), dtype=np.float64) if pts is not None \
        else np.zeros((0, 3))
    if n_cells:
        cells = ug.GetCells()
        types = np.asarray(ns.vtk_to_numpy(_cell_types(vtk, ug)), np.int64)
        offsets = np.asarray(ns.vtk_to_numpy(cells.GetOffsetsArray()), np.int64)
        conn = np.asarray(ns.vtk_to_numpy(cells.GetConnectivityArray()), np.int64)
    else:
        types = np.zeros(0, np.int64)
        offsets = np.zeros(1, np.int64)
        conn = np.zeros(0, np.int64)
    point_data = _arrays(ug.GetPointData(), len(points), ns.vtk_to_numpy)
    cell_data = _arrays(ug.GetCellData(), n_cells, ns.vtk_to_numpy)
    origin = np.arange(n_cells)
    split = pieces = 0
    poly = np.flatnonzero(types == VTK_POLYHEDRON)
    if poly.size:
        from .polyhedra import split_polyhedron

        new_points: list = []
        next_point = len(points)
        out_types, out_conn, out_origin = [], [], []
        is_poly = np.zeros(n_cells, bool)
        is_poly[poly] = True
        ids = vtk.vtkIdList()
        for c in range(n_cells):
            if not is_poly[c]:
                out_types.append(int(types[c]))
                out_conn.append(conn[offsets[c]:offsets[c + 1]])
                out_origin.append(c)
                continue
            faces = _faces(ug, c, ids)
            if len(faces) < 4 or any(len(f) < 3 for f in faces):
                raise FormatError(f"{source}: polyhedron cell {c} has {len(faces)} faces "
                                  f"(at least 4 of 3 or more points needed)")
            parts, next_point = split_polyhedron(points, faces, new_points, next_point)
            for t, nodes in parts:
                out_types.append(int(t))
                out_conn.append(np.asarray(nodes, np.int64))
                out_origin.append(c)
            split += 1
            pieces += len(parts)
        if new_points:
            points = np.vstack([points, np.asarray(new_points).reshape(-1, 3)])
        types = np.asarray(out_types, np.int64)
        offsets = np.concatenate([[0], np.cumsum([len(c) for c in out_conn])]).astype(np.int64)
        conn = np.concatenate(out_conn).astype(np.int64)
        origin = np.asarray(out_origin, np.int64)
        cell_data = {k: v[origin] for k, v in cell_data.items()}
        # The centre points carry the mean of the polyhedron's point values.
        if point_data:
            point_data = _extend_point_data(point_data, ug, poly, len(points), vtk, ns)
    mesh = mesh_from_vtk(points, types, offsets, conn, point_data, cell_data, source=source)
    for name, k in skipped_leaves.items():
        mesh.skipped[name] = mesh.skipped.get(name, 0) + k
    mesh.original_cells = origin[np.isin(types, list(VTK_KEPT) + [VTK_VOXEL])]
    mesh.metadata = {"format": "VTK"}
    if split:
        mesh.metadata["split_cells"] = (split, pieces)
        mesh.metadata["centre_points"] = int(len(points) - ug.GetNumberOfPoints())
    return mesh


def _faces(ug, c: int, ids) -> list:
    """The faces of polyhedron cell ``c`` of ``ug`` (point id lists), decoded from VTK's face
    stream ``[n_faces, n_0, ids..., n_1, ids..., ...]`` (``ids``: a vtkIdList to fill)."""
    ug.GetFaceStream(c, ids)
    stream = [ids.GetId(k) for k in range(ids.GetNumberOfIds())]
    faces, pos = [], 1
    for _ in range(stream[0] if stream else 0):
        k = stream[pos]
        faces.append(stream[pos + 1:pos + 1 + k])
        pos += k + 1
    return faces


def _extend_point_data(point_data: dict, ug, poly, n_points: int, vtk, ns) -> dict:
    """Point fields with values at the centre points the split added (in the order
    :func:`split_polyhedron` numbers them: per polyhedron its centre, then the centres of its
    faces of more than 4 points): the mean of the points each centre is the mean of."""
    ids = vtk.vtkIdList()
    groups = []
    for c in poly:
        faces = _faces(ug, int(c), ids)
        groups.append(sorted({p for f in faces for p in f}))
        groups += [f for f in faces if len(f) > 4]
    out = {}
    for name, v in point_data.items():
        extra = np.stack([v[g].mean(axis=0) for g in groups]).astype(v.dtype, copy=False) \
            if groups else v[:0]
        out[name] = np.concatenate([v, extra])[:n_points]
    return out


def _first_error(text: str) -> str:
    """The first message VTK logged (``class (0x...): message``), without the class and
    address, on one line."""
    import re

    for line in text.splitlines():
        m = re.match(r"\s*\w+ \(0x[0-9a-fA-F]+\): (.+)", line)
        if m:
            return " ".join(m.group(1).split())[:200]
    return ""


def read_vtk(path) -> Mesh:
    """The volume cells of ``path`` (an extension of :data:`VTK_READERS`) read through VTK, in
    a child process (:func:`pbvr.io.isolated.isolated`: VTK's readers of these formats crash
    on some damaged files)."""
    from .isolated import isolated

    path = Path(path)
    name, cls, setter = VTK_READERS[extension(path)]
    vtk, _ = _vtk(f"{path}: reading {name} files")
    if not hasattr(vtk, cls):
        raise FormatError(f"{path}: this VTK ({vtk.vtkVersion.GetVTKVersion()}) has no {cls} "
                          f"for {name} files; a newer one has (pip install -U vtk)")
    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    if cls == "vtkFLUENTCFFReader":
        _check_cff_data(path)
    # Ten minutes, and a second more per megabyte of the files of the case (NAME.*).
    stem = path.name.split(".", 1)[0]
    size = sum(p.stat().st_size for p in path.parent.glob(glob.escape(stem) + "*")
               if p.is_file())
    return isolated(lambda: _read_vtk(path), path, f"VTK's {cls}", timeout=600 + size / 1e6)


def _check_cff_data(path: Path) -> None:
    """What VTK's CFF reader does not check and would not come back from: the field lists
    (``/results/1/phase-N/cells/fields``) of the data file beside the case must end with ';'
    (the reader's loop over the names never ends otherwise). Read with h5py where it is
    installed; a data file that h5py cannot open is left to VTK's reader."""
    dat = path.with_name(path.name[:-len(".cas.h5")] + ".dat.h5")
    try:
        import h5py
    except ImportError:
        return
    if not dat.is_file():
        return
    try:
        f = h5py.File(str(dat), "r")
    except (OSError, ValueError):
        return
    try:
        results = f.get("results/1")
        for phase in range(1, 1 + (len(results) if results is not None else 0)):
            fields = f.get(f"results/1/phase-{phase}/cells/fields")
            if fields is None or not hasattr(fields, "shape"):
                continue
            raw = fields[()]
            text = raw.tobytes() if hasattr(raw, "tobytes") else bytes(raw)
            text = text.split(b"\0", 1)[0]
            if text and not text.endswith(b";"):
                raise FormatError(f"{path}: its data file {dat.name}: the field list of phase "
                                  f"{phase} ({printable(text.decode('latin-1'), 60)!r}) does "
                                  f"not end with ';': damaged")
    except (OSError, ValueError, KeyError, TypeError, RuntimeError) as e:
        raise FormatError(f"{path}: its data file {dat.name} is damaged ({one_line(e)})") \
            from None
    finally:
        f.close()


def _read_vtk(path: Path) -> Mesh:
    name, cls, setter = VTK_READERS[extension(path)]
    vtk, _ = _vtk(f"{path}: reading {name} files")
    reader = getattr(vtk, cls)()
    errors = vtk.vtkStringOutputWindow()
    previous = vtk.vtkOutputWindow.GetInstance()
    vtk.vtkOutputWindow.SetInstance(errors)
    logger = getattr(vtk, "vtkLogger", None)
    verbosity = logger.GetCurrentVerbosityCutoff() if logger is not None else None
    if logger is not None:
        logger.SetStderrVerbosity(logger.VERBOSITY_OFF)  # errors reach ``errors`` instead
    try:
        getattr(reader, setter)(str(path))
        if hasattr(reader, "ReadAllVariablesOn"):
            reader.ReadAllVariablesOn()
        reader.Update()
    finally:
        vtk.vtkOutputWindow.SetInstance(previous)
        if logger is not None:
            logger.SetStderrVerbosity(verbosity)
    output = reader.GetOutputDataObject(0)
    zones = None
    if cls in ("vtkFLUENTReader", "vtkFLUENTCFFReader"):
        output, zones = _fluent_cell_zones(vtk, output)
    message = _first_error(errors.GetOutput())
    if output is None or (isinstance(output, vtk.vtkDataSet) and not output.GetNumberOfCells()):
        why = f" ({message})" if message else ""
        raise FormatError(f"{path}: VTK's {cls} read no cells{why}")
    try:
        mesh = from_vtk(output, str(path))
    except FormatError as e:
        if message and "no cells" in str(e):
            raise FormatError(f"{e} ({message})") from None
        raise
    mesh.metadata["format"] = name
    if zones is not None:
        mesh.metadata["zones"] = zones
    return mesh


#: Fluent's cell zone types (the other zones are face zones: interior, wall, inlets, ...).
FLUENT_CELL_ZONES = ("fluid", "solid")


def _fluent_cell_zones(vtk, output) -> tuple:
    """The cell zones of vtkFLUENTReader's output and the list of all its zones (``name``,
    ``type``, ``cells``). The reader gives one block per zone, named ``NAME:TYPE``; the blocks
    of face zones (``interior``, ``wall``, ...) hold copies of the cells beside their faces,
    which must not be drawn twice: only the blocks of cell zones (``fluid``, ``solid``) are
    kept (all of them where no block is named so, as older VTK versions name them)."""
    if not isinstance(output, vtk.vtkMultiBlockDataSet):
        return output, None
    blocks = []
    for i in range(output.GetNumberOfBlocks()):
        meta = output.GetMetaData(i) if output.HasMetaData(i) else None
        name = meta.Get(vtk.vtkCompositeDataSet.NAME()) if meta is not None else None
        zone, _, kind = (name or "").rpartition(":")
        blocks.append((i, zone or name or f"block {i}", kind.lower() if zone else "",
                       output.GetBlock(i)))
    if not any(kind in FLUENT_CELL_ZONES for _, _, kind, _ in blocks):
        return output, None
    kept = vtk.vtkMultiBlockDataSet()
    zones = []
    for i, zone, kind, block in blocks:
        cells = int(block.GetNumberOfCells()) if block is not None else 0
        if kind in FLUENT_CELL_ZONES:
            zones.append({"name": zone, "type": kind, "cells": cells})
        else:
            zones.append({"name": zone, "type": kind, "cells": 0, "read": False,
                          "why": "a face zone"})
        if kind in FLUENT_CELL_ZONES and block is not None:
            kept.SetBlock(kept.GetNumberOfBlocks(), block)
    return kept, zones
