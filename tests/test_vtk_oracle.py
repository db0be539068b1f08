"""VTK as a differential oracle for pbvr's readers: a corpus written here (every format and cell
type pbvr reads that a VTK reader also opens: several blocks, time steps, point and cell
fields; written by pbvr's writer, meshio, VTK, h5py and netCDF4 after each format's
specification), read by pbvr and by VTK, compared on what both must agree on: the 3-D cells per
type, the points, the fields' names and locations, their ranges (to float32 rounding) and the
time values. A mismatch names the file and the first difference."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

import pbvr
from pbvr.mesh import CellType

vtk = pytest.importorskip("vtk", reason="VTK is not installed (pip install pbvr[vtk])")
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402

#: Arrays VTK's readers add of their own (ids and block numbers), not fields of the file.
VTK_OWN = {"ObjectId", "GlobalNodeId", "GlobalElementId", "PedigreeNodeId", "PedigreeElementId",
           "vtkOriginalCellIds", "vtkOriginalPointIds", "vtkGhostType", "BlockId",
           "ElementBlockIds", "FileId", "IBLANK", "GlobalCellIds"}
#: VTK's names of fields pbvr names otherwise: the AVS UCD material number.
ALIASES = {"Material Id": "material"}
VTK_POLYHEDRON = 42
VTK_VOXEL = 11
#: Ranges agree to float32 rounding (the formats store float32 or float64; VTK may convert).
RTOL = 2e-7


_DIMENSION = getattr(vtk, "vtkCellTypeUtilities", vtk.vtkCellTypes).GetDimension


def _leaves(obj):
    if isinstance(obj, vtk.vtkCompositeDataSet):
        it = obj.NewIterator()
        it.InitTraversal()
        while not it.IsDoneWithTraversal():
            leaf = it.GetCurrentDataObject()
            if isinstance(leaf, vtk.vtkDataSet):
                yield leaf
            it.GoToNextItem()
    elif obj is not None:
        yield obj


def vtk_summary(obj) -> dict:
    """What VTK read, over its leaves with volume cells: 3-D cells per pbvr type name
    (voxels as hexahedra; polyhedra by themselves), points, and per (location, name) the
    range of each component."""
    types, points, ranges = {}, 0, {}
    for leaf in _leaves(obj):
        n = leaf.GetNumberOfCells()
        codes = np.array([leaf.GetCellType(c) for c in range(n)], np.int64)
        dims = np.array([_DIMENSION(int(c)) for c in codes])
        if not np.any(dims == 3):
            continue
        for code in codes[dims == 3]:
            code = 12 if code == VTK_VOXEL else int(code)
            name = "POLYHEDRON" if code == VTK_POLYHEDRON else CellType(code).name
            types[name] = types.get(name, 0) + 1
        points += leaf.GetNumberOfPoints()
        for data, where in ((leaf.GetPointData(), "point"), (leaf.GetCellData(), "cell")):
            for a in range(data.GetNumberOfArrays()):
                arr = data.GetArray(a)
                if arr is None or arr.GetName() in VTK_OWN:
                    continue
                values = vtk_to_numpy(arr).reshape(arr.GetNumberOfTuples(), -1)
                if where == "cell":
                    values = values[dims == 3]
                if not values.size:
                    continue
                lo, hi = values.min(axis=0), values.max(axis=0)
                name = ALIASES.get(arr.GetName(), arr.GetName())
                if values.shape[1] == 3 and name.endswith("_"):
                    name = name[:-1]  # VTK joins vel_x vel_y vel_z as 'vel_', pbvr as 'vel'
                key = (where, name)
                if key in ranges:
                    lo, hi = np.minimum(lo, ranges[key][0]), np.maximum(hi, ranges[key][1])
                ranges[key] = (lo, hi)
    return {"types": types, "points": points, "ranges": ranges}


def pbvr_summary(mesh) -> dict:
    """The same of a pbvr mesh; cells that are pieces of a split polyhedron (several cells
    of one original cell) count as one polyhedron, and the centre points the split added are
    not counted."""
    types = {}
    cell_types = np.asarray(mesh.cell_types)
    origin = getattr(mesh, "original_cells", None)
    pieces = np.zeros(len(cell_types), bool)
    meta = getattr(mesh, "metadata", None) or {}
    if origin is not None and len(origin) == len(cell_types) and meta.get("split_cells"):
        _, inverse, counts = np.unique(origin, return_inverse=True, return_counts=True)
        pieces = counts[inverse] > 1
        types["POLYHEDRON"] = int(np.unique(origin[pieces]).size)
    for code, k in zip(*np.unique(cell_types[~pieces], return_counts=True)):
        types[CellType(int(code)).name] = int(k)
    points = mesh.n_points - int(meta.get("centre_points", 0))
    ranges = {}
    for where, fields in (("point", mesh.point_data), ("cell", mesh.cell_data)):
        for name, values in fields.items():
            values = np.asarray(values).reshape(len(values), -1)
            name = name[:-len("@cells")] if name.endswith("@cells") else name  # OpenFOAM's
            ranges[(where, name)] = (values.min(axis=0), values.max(axis=0))
    # Fields pbvr says it left out (Exodus element variables not on every kept block).
    left_out = {("cell", n) for n in meta.get("partial_fields", ())}
    return {"types": types, "points": points, "ranges": ranges, "left_out": left_out}


def first_difference(path, pbvr_side: dict, vtk_side: dict, where: str = ""):
    """The first difference between the summaries, as one line naming the file, or None."""
    label = f"{Path(path).name}{where}"
    if pbvr_side["types"] != vtk_side["types"]:
        return f"{label}: 3-D cells per type: pbvr {pbvr_side['types']}, VTK {vtk_side['types']}"
    if pbvr_side["points"] != vtk_side["points"]:
        return f"{label}: points: pbvr {pbvr_side['points']}, VTK {vtk_side['points']}"
    a = set(pbvr_side["ranges"])
    b = set(vtk_side["ranges"]) - set(pbvr_side.get("left_out", ()))
    if a != b:
        return (f"{label}: fields: only pbvr {sorted(a - b)}, only VTK {sorted(b - a)}")
    for key in sorted(a):
        (lo1, hi1), (lo2, hi2) = pbvr_side["ranges"][key], vtk_side["ranges"][key]
        if lo1.shape != lo2.shape:
            return f"{label}: {key[0]} field {key[1]}: {lo1.size} components, VTK {lo2.size}"
        scale = np.maximum(np.maximum(np.abs(lo2), np.abs(hi2)), 1e-30)
        if not (np.all(np.abs(lo1 - lo2) <= RTOL * scale + 1e-30) and
                np.all(np.abs(hi1 - hi2) <= RTOL * scale + 1e-30)):
            return (f"{label}: {key[0]} field {key[1]}: range pbvr {lo1.tolist()}..{hi1.tolist()}, "
                    f"VTK {lo2.tolist()}..{hi2.tolist()}")
    return None


def vtk_times(reader) -> list:
    info = reader.GetOutputInformation(0)
    key = vtk.vtkStreamingDemandDrivenPipeline.TIME_STEPS()
    return [float(t) for t in info.Get(key)] if info.Has(key) else []


# --- the corpus ---------------------------------------------------------------------------

def _mixed_mesh():
    """Every linear and quadratic type pbvr reads, in VTK order, with point and cell fields
    of float64 and float32, a vector and an integer array."""
    import test_readers as R

    cells, points = [], []
    shapes = [(CellType.TETRA, R.VTK_TET), (CellType.HEXAHEDRON, R.VTK_HEX),
              (CellType.WEDGE, R.VTK_WEDGE), (CellType.PYRAMID, R.VTK_PYRAMID)]
    base = 0
    for k, (ctype, corners) in enumerate(shapes):
        points.append(corners + (2.0 * k, 0, 0))
        cells.append((ctype, np.arange(base, base + len(corners))[None]))
        base += len(corners)
    for ctype, (corners, edges) in ((CellType.QUADRATIC_TETRA, (R.VTK_TET, R.TET10_EDGES)),
                                    (CellType.QUADRATIC_HEXAHEDRON, (R.VTK_HEX, R.HEX20_EDGES))):
        pts = np.vstack([corners] + [(corners[a] + corners[b]) / 2 for a, b in edges])
        points.append(pts + (2.0 * len(cells), 0, 0))
        cells.append((ctype, np.arange(base, base + len(pts))[None]))
        base += len(pts)
    pts = np.vstack(points)
    n_cells = len(cells)
    return pbvr.Mesh.from_blocks(
        pts, cells,
        {"p": pts[:, 0] ** 2 - pts[:, 1], "v": pts * [1, -2, 3],
         "f32": (pts[:, 2] * 3 + 0.1).astype(np.float32)},
        {"rho": np.linspace(-1.5, 4.0, n_cells), "zone": np.arange(n_cells, dtype=np.int32)},
        source="corpus")


def _check(path, pbvr_mesh, vtk_obj, where=""):
    diff = first_difference(path, pbvr_summary(pbvr_mesh), vtk_summary(vtk_obj), where)
    if diff:
        pytest.fail(diff, pytrace=False)


def _read(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        return pbvr.read(path, **kw)


def _vtk_read(cls, path, setter="SetFileName", all_arrays=False):
    reader = getattr(vtk, cls)()
    getattr(reader, setter)(str(path))
    if all_arrays:
        reader.UpdateInformation()
        for what in ("CellArrays", "PointArrays"):
            if hasattr(reader, f"EnableAll{what}"):
                getattr(reader, f"EnableAll{what}")()
    if hasattr(reader, "ReadAllVariablesOn"):
        reader.ReadAllVariablesOn()
    reader.Update()
    return reader


def case_vtu(tmp):
    from pbvr.io.vtu import write_vtu

    path = tmp / "mixed.vtu"
    write_vtu(path, _mixed_mesh())
    _check(path, _read(path), _vtk_read("vtkXMLUnstructuredGridReader", path).GetOutput())


def case_meshio_vtu_and_legacy(tmp):
    import meshio

    m = _mixed_mesh()
    names = {CellType.TETRA: "tetra", CellType.HEXAHEDRON: "hexahedron", CellType.WEDGE: "wedge",
             CellType.PYRAMID: "pyramid", CellType.QUADRATIC_TETRA: "tetra10",
             CellType.QUADRATIC_HEXAHEDRON: "hexahedron20"}
    blocks = []
    for c in range(m.n_cells):
        nodes = m.connectivity[m.offsets[c]:m.offsets[c + 1]]
        ctype = CellType(int(m.cell_types[c]))
        if ctype == CellType.WEDGE:
            nodes = nodes[[0, 2, 1, 3, 5, 4]]  # meshio's wedge order
        blocks.append(meshio.CellBlock(names[ctype], nodes[None]))
    mm = meshio.Mesh(m.points, blocks, point_data=dict(m.point_data),
                     cell_data={k: [v[c:c + 1] for c in range(m.n_cells)]
                                for k, v in m.cell_data.items()})
    path = tmp / "meshio.vtu"
    meshio.write(path, mm, file_format="vtu")
    grid = _vtk_read("vtkXMLUnstructuredGridReader", path).GetOutput()
    _check(path, _read(path), grid)
    # Legacy files by VTK's own writer (meshio's legacy writer names int32 arrays
    # 'vtktypeint32', which VTK's legacy reader refuses), ASCII and binary (big-endian).
    for name, binary in (("legacy-ascii.vtk", False), ("legacy-binary.vtk", True)):
        path = tmp / name
        w = vtk.vtkUnstructuredGridWriter()
        w.SetFileName(str(path))
        w.SetInputData(grid)
        w.SetFileType(vtk.VTK_BINARY if binary else vtk.VTK_ASCII)
        w.Write()
        _check(path, _read(path), _vtk_read("vtkUnstructuredGridReader", path).GetOutput())


def case_structured_and_multiblock(tmp):
    """A .vts written by VTK, and a .vtm of it with an unstructured block (a nested block)."""
    sg = vtk.vtkStructuredGrid()
    sg.SetDimensions(4, 3, 2)
    pts = vtk.vtkPoints()
    for k in range(2):
        for j in range(3):
            for i in range(4):
                pts.InsertNextPoint(i + 0.1 * j, j, k + 0.05 * i)
    sg.SetPoints(pts)
    arr = vtk.vtkFloatArray()
    arr.SetName("T")
    for p in range(sg.GetNumberOfPoints()):
        arr.InsertNextValue(float(p) ** 1.5)
    sg.GetPointData().AddArray(arr)
    carr = vtk.vtkDoubleArray()
    carr.SetName("c")
    carr.SetNumberOfComponents(2)
    for c in range(sg.GetNumberOfCells()):
        carr.InsertNextTuple2(c, -2.0 * c)
    sg.GetCellData().AddArray(carr)
    path = tmp / "grid.vts"
    w = vtk.vtkXMLStructuredGridWriter()
    w.SetFileName(str(path))
    w.SetInputData(sg)
    w.Write()
    _check(path, _read(path), _vtk_read("vtkXMLStructuredGridReader", path).GetOutput())
    # The multiblock: the grid and an unstructured block with the same arrays.
    ug = vtk.vtkUnstructuredGrid()
    upts = vtk.vtkPoints()
    for p in [(10, 0, 0), (11, 0, 0), (10, 1, 0), (10, 0, 1)]:
        upts.InsertNextPoint(*p)
    ug.SetPoints(upts)
    ug.InsertNextCell(vtk.VTK_TETRA, 4, [0, 1, 2, 3])
    t2 = vtk.vtkFloatArray()
    t2.SetName("T")
    for v in (100.0, 101.0, 102.0, 103.0):
        t2.InsertNextValue(v)
    ug.GetPointData().AddArray(t2)
    c2 = vtk.vtkDoubleArray()
    c2.SetName("c")
    c2.SetNumberOfComponents(2)
    c2.InsertNextTuple2(7.0, 8.0)
    ug.GetCellData().AddArray(c2)
    inner = vtk.vtkMultiBlockDataSet()
    inner.SetBlock(0, ug)
    mb = vtk.vtkMultiBlockDataSet()
    mb.SetBlock(0, sg)
    mb.SetBlock(1, inner)
    path = tmp / "blocks.vtm"
    w = vtk.vtkXMLMultiBlockDataWriter()
    w.SetFileName(str(path))
    w.SetInputData(mb)
    w.Write()
    _check(path, _read(path), _vtk_read("vtkXMLMultiBlockDataReader", path).GetOutput())


def case_exodus(tmp):
    """Exodus II (netCDF4) of the tests' layouts: blocks of several types, steps, nodal and
    element variables; time values compared too."""
    import test_exodus_reader as E
    import test_exodus_steps as S

    # (Not the tests' older layout of a combined 'coord' array: VTK's Exodus reader fails to
    # read its coordinates and then crashes.)
    for name, write in (("blocks.exo", lambda p: E.write_new_layout(p, "NETCDF3_64BIT_OFFSET")),
                        ("cube.exo", lambda p: S.write_exodus(p))):
        path = tmp / name
        write(path)
        _exodus_library_attributes(path)
        reader = vtk.vtkExodusIIReader()
        reader.SetFileName(str(path))
        reader.UpdateInformation()
        reader.SetAllArrayStatus(vtk.vtkExodusIIReader.NODAL, 1)
        reader.SetAllArrayStatus(vtk.vtkExodusIIReader.ELEM_BLOCK, 1)
        times = vtk_times(reader)
        assert times and pbvr.io.time_steps(path) == pytest.approx(times, rel=1e-12), path.name
        for k, t in enumerate(times):
            reader.SetTimeStep(k)
            reader.Update()
            _check(path, _read(path, time_step=k), reader.GetOutput(), f" (time step {k})")


def _exodus_library_attributes(path):
    """What the Exodus library needs to open a file beyond what pbvr reads: the global
    attributes ``api_version``, ``version``, ``floating_point_word_size``, ``file_size`` and
    the ids of the blocks and side sets (``eb_prop1``, ``ss_prop1``)."""
    import netCDF4

    with netCDF4.Dataset(path, "a") as nc:
        nc.setncatts({"api_version": np.float32(8.1), "version": np.float32(8.1),
                      "floating_point_word_size": np.int32(8), "file_size": np.int32(1),
                      "maximum_name_length": np.int32(32)})
        for dim, var in (("num_side_sets", "ss_prop1"), ("num_el_blk", "eb_prop1")):
            if dim in nc.dimensions and var not in nc.variables:
                ids = nc.createVariable(var, "i4", (dim,))
                ids.setncattr("name", "ID")
                ids[:] = np.arange(1, len(nc.dimensions[dim]) + 1)


def case_cgns(tmp):
    import test_cgns_rind as C

    path = tmp / "rind.cgns"
    C.write_rind_case(path, steps=(0.25, 0.5, 1.0))
    reader = _vtk_read("vtkCGNSReader", path, all_arrays=True)
    times = vtk_times(reader)
    assert pbvr.io.time_steps(path) == pytest.approx(times), path.name
    for k, t in enumerate(times):
        reader.UpdateTimeStep(t)
        _check(path, _read(path, time_step=k), reader.GetOutputDataObject(0), f" (time step {k})")


def case_xdmf(tmp):
    import test_xdmf as X

    path = tmp / "solution.xdmf"
    X.write_dolfinx(path)
    reader = _vtk_read("vtkXdmfReader", path)
    times = vtk_times(reader)
    assert pbvr.io.time_steps(path) == pytest.approx(times), path.name
    for k, t in enumerate(times):
        reader.UpdateTimeStep(t)
        out = reader.GetOutputDataObject(0)
        # VTK gives each temporal collection (one per function) as a block of the mesh; pbvr
        # gives the mesh once with the functions of all: compare the first block's cells.
        blocks = list(_leaves(out))
        mesh = _read(path, time_step=k)
        merged = {"types": vtk_summary(blocks[0])["types"],
                  "points": vtk_summary(blocks[0])["points"], "ranges": {}}
        for b in blocks:
            merged["ranges"].update(vtk_summary(b)["ranges"])
        diff = first_difference(path, pbvr_summary(mesh), merged, f" (time step {k})")
        if diff:
            pytest.fail(diff, pytrace=False)


def case_xdmf_polyhedra(tmp):
    import test_xdmf as X

    path = tmp / "poly.xdmf"
    X.write_polyhedral_xdmf(path)
    _check(path, _read(path), _vtk_read("vtkXdmfReader", path).GetOutputDataObject(0))


def case_ensight(tmp):
    import test_ensight as S

    for binary in (False, True):
        case = S.write_case(tmp / ("binary" if binary else "ascii"), binary)
        _check(case, _read(case), S.read_with_vtk(case))


def case_avs_ucd(tmp):
    import meshio

    m = _mixed_mesh()
    keep = [c for c in range(4)]  # AVS UCD: the linear types
    blocks = []
    for c in keep:
        nodes = m.connectivity[m.offsets[c]:m.offsets[c + 1]]
        ctype = CellType(int(m.cell_types[c]))
        if ctype == CellType.WEDGE:
            nodes = nodes[[0, 2, 1, 3, 5, 4]]
        name = {CellType.TETRA: "tetra", CellType.HEXAHEDRON: "hexahedron",
                CellType.WEDGE: "wedge", CellType.PYRAMID: "pyramid"}[ctype]
        blocks.append(meshio.CellBlock(name, nodes[None]))
    used = np.unique(np.concatenate([b.data.ravel() for b in blocks]))
    assert used.max() < len(used) + 1
    pts = m.points[:used.max() + 1]
    mm = meshio.Mesh(pts, blocks, point_data={"p": m.point_data["p"][:len(pts)]},
                     cell_data={"rho": [m.cell_data["rho"][c:c + 1] for c in keep]})
    avs = tmp / "mesh.avs"
    meshio.write(avs, mm, file_format="avsucd")
    path = tmp / "mesh.inp"
    shutil.copy(avs, path)
    _check(path, _read(path), _vtk_read("vtkAVSucdReader", path).GetOutput())


def case_fluent(tmp):
    import test_vtk_fallback as F

    path = tmp / "two.cas"
    F.write_fluent_two_hexahedra(path)
    out = _vtk_read("vtkFLUENTReader", path).GetOutput()
    # VTK's blocks of face zones repeat the cells beside their faces: its cell zones only.
    from pbvr.io.vtk_io import _fluent_cell_zones

    kept, _ = _fluent_cell_zones(vtk, out)
    _check(path, _read(path), kept)


def case_fluent_cff(tmp):
    if not hasattr(vtk, "vtkFLUENTCFFReader"):
        pytest.skip("this VTK has no vtkFLUENTCFFReader")
    import test_fluent_cff as C

    path = C.write_cff(tmp / "pipe.cas.h5")
    _check(path, _read(path), _vtk_read("vtkFLUENTCFFReader", path).GetOutput())


def case_plot3d(tmp):
    import test_plot3d as P

    rng = np.random.default_rng(1)
    grids = [P.lattice(4, 3, 5, rng=rng), P.lattice(3, 4, 2, rng=rng, origin=(10.0, 0, 0))]
    qs = [rng.uniform(0.5, 2.0, (5,) + g.shape[1:]) for g in grids]
    P.write_grid(tmp / "gxyz.x", grids, order="<", markers=True, multi=True, real=4)
    P.write_q(tmp / "gq.x", qs, [(0.5, 2.0, 1e6, 3.0)] * 2, order="<", markers=True, multi=True,
              real=4)
    mesh = _read(tmp / "gxyz.x")
    r = vtk.vtkMultiBlockPLOT3DReader()
    r.SetXYZFileName(str(tmp / "gxyz.x"))
    r.SetQFileName(str(tmp / "gq.x"))
    r.SetBinaryFile(1)
    r.SetMultiGrid(1)
    r.SetHasByteCount(1)
    r.SetByteOrderToLittleEndian()
    r.AutoDetectFormatOff()
    r.Update()
    summary = vtk_summary(r.GetOutput())
    # VTK derives velocity and energy from Q by name ("Density", "Momentum", "StagnationEnergy");
    # pbvr names the five Q variables as PLOT3D's order gives them: compare the cells, the
    # points and the density's range.
    ours = pbvr_summary(mesh)
    assert ours["types"] == summary["types"] and ours["points"] == summary["points"]
    lo, hi = summary["ranges"][("point", "Density")]
    np.testing.assert_allclose([mesh.point_data["density"].min(), mesh.point_data["density"].max()],
                               [lo[0], hi[0]], rtol=RTOL)


def test_a_difference_is_named():
    """The comparison can fail: one field's range moved by 1e-5 relative, or one cell type
    counted differently, is named with the file."""
    ours = {"types": {"TETRA": 2}, "points": 8,
            "ranges": {("point", "p"): (np.array([0.0]), np.array([1.0]))}}
    same = {"types": {"TETRA": 2}, "points": 8,
            "ranges": {("point", "p"): (np.array([0.0]), np.array([1.0 + 1e-8]))}}
    assert first_difference("a.vtu", ours, same) is None
    moved = {**same, "ranges": {("point", "p"): (np.array([0.0]), np.array([1.00001]))}}
    assert first_difference("a.vtu", ours, moved).startswith("a.vtu: point field p: range")
    other = {**same, "types": {"TETRA": 1, "PYRAMID": 1}}
    assert "3-D cells per type" in first_difference("a.vtu", ours, other)
    fields = {**same, "ranges": {("cell", "p"): same["ranges"][("point", "p")]}}
    assert "only pbvr [('point', 'p')]" in first_difference("a.vtu", ours, fields)


def case_openfoam(tmp):
    """An OpenFOAM case (ASCII and binary) of hexahedra, prisms, pyramids and tetrahedra, its
    time directories' p and U (cell fields); VTK's reader without its boundary patches."""
    import test_openfoam as F

    for binary in (False, True):
        root = tmp / ("binary" if binary else "ascii")
        F.write_case(root, binary=binary)
        foam = root / "case.foam"
        foam.write_text("")
        r = vtk.vtkOpenFOAMReader()
        r.SetFileName(str(foam))
        r.UpdateInformation()
        r.DisableAllPatchArrays()
        r.SetPatchArrayStatus("internalMesh", 1)
        # The file's fields are the cells'; the point fields are interpolated (pbvr as
        # ParaView's reader does; VTK 9.7's interpolation of this case's U gives values of
        # 1e26 beside its 'Number of components do not match' errors): cells only.
        r.CreateCellToPointOff()
        times = vtk_times(r)
        assert pbvr.io.time_steps(foam) == pytest.approx(times), foam
        for k, t in enumerate(times):
            r.UpdateTimeStep(t)
            mesh = _read(foam, time_step=k)
            mesh.point_data = {}
            _check(foam, mesh, r.GetOutputDataObject(0), f" (time {t})")


CASES = {name[5:]: f for name, f in dict(globals()).items() if name.startswith("case_")}


@pytest.mark.parametrize("name", sorted(CASES))
def test_pbvr_reads_what_vtk_reads(tmp_path, name):
    CASES[name](tmp_path)
