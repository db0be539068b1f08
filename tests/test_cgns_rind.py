"""CGNS solutions with rind planes (SIDS ``Rind_t``: ghost layers around each zone's arrays,
``RindPlanes = [i_low, i_high, j_low, j_high, k_low, k_high]``, or ``[low, high]`` for an
unstructured zone), as structured solvers write them: cell-centred and vertex solutions,
coordinates with rind, several zones and bases, time steps through BaseIterativeData and
ZoneIterativeData pointers. Written with h5py after the SIDS (tests/test_cgns.py's helpers),
and in the ADF form (tests/test_cgns_adf.py's writer). Every array holds an analytic function
of its padded index, so a rind stripped at the wrong side shows as values at the wrong cells."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.errors import FormatError, PbvrError

h5py = pytest.importorskip("h5py")

from test_cgns import HEXA_8, cgns_file, node  # noqa: E402
from test_cgns_adf import adf_copy  # noqa: E402

#: Structured zones: name -> (vertex dims NI NJ NK, origin, coordinate rind, cell rind,
#: vertex rind).
STRUCTURED = {
    "blk1": ((4, 3, 3), (0.0, 0.0, 0.0), (1, 1, 1, 1, 1, 1), (1, 1, 1, 1, 1, 1),
             (1, 1, 1, 1, 1, 1)),
    "blk2": ((3, 4, 2), (10.0, 0.0, 0.0), (0, 0, 0, 0, 0, 0), (2, 0, 0, 1, 1, 2),
             (0, 1, 2, 0, 0, 1)),
}


def density(c, step):
    return 1.0 + c[..., 0] + 10.0 * c[..., 1] + 100.0 * c[..., 2] + 1000.0 * step


def momentum(c, step):
    return np.stack([c[..., 0] + step, -c[..., 1], 2 * c[..., 2]], axis=-1)


def energy(c, step):
    return 3.0 * c[..., 0] - c[..., 2] + 0.5 * step


def pressure(x, step):
    return x[..., 0] + 2.0 * x[..., 1] + 3.0 * x[..., 2] + 7.0 * step


def _padded_grid(dims, origin, rind):
    """Vertex coordinates (C order (K, J, I, 3)) of a unit-spaced grid extended by ``rind``
    (SIDS order, i first)."""
    (il, ih, jl, jh, kl, kh) = rind
    ni, nj, nk = dims
    i = np.arange(-il, ni + ih) + origin[0]
    j = np.arange(-jl, nj + jh) + origin[1]
    k = np.arange(-kl, nk + kh) + origin[2]
    kk, jj, ii = np.meshgrid(k, j, i, indexing="ij")
    return np.stack([ii, jj, kk], axis=-1).astype(float)


def _padded_centres(dims, origin, rind):
    (il, ih, jl, jh, kl, kh) = rind
    ni, nj, nk = dims
    i = np.arange(-il, ni - 1 + ih) + origin[0] + 0.5
    j = np.arange(-jl, nj - 1 + jh) + origin[1] + 0.5
    k = np.arange(-kl, nk - 1 + kh) + origin[2] + 0.5
    kk, jj, ii = np.meshgrid(k, j, i, indexing="ij")
    return np.stack([ii, jj, kk], axis=-1)


def _solution(zone, name, location, rind, values):
    sol = node(zone, name, "FlowSolution_t")
    node(sol, "GridLocation", "GridLocation_t", "C1", location)
    if rind is not None:
        node(sol, "Rind", "Rind_t", "I4", list(rind))
    for key, arr in values.items():
        node(sol, key, "DataArray_t", "R8", arr)


def _cell_values(c, step):
    m = momentum(c, step)
    return {"Density": density(c, step), "MomentumX": m[..., 0], "MomentumY": m[..., 1],
            "MomentumZ": m[..., 2], "EnergyStagnationDensity": energy(c, step)}


def _structured_zone(base, name, spec, steps):
    dims, origin, grid_rind, cell_rind, vertex_rind = spec
    ni, nj, nk = dims
    zone = node(base, name, "Zone_t", "I4", np.array([[ni, nj, nk], [ni - 1, nj - 1, nk - 1],
                                                      [0, 0, 0]]))
    node(zone, "ZoneType", "ZoneType_t", "C1", "Structured")
    grid = node(zone, "GridCoordinates", "GridCoordinates_t")
    if any(grid_rind):
        node(grid, "Rind", "Rind_t", "I4", list(grid_rind))
    xyz = _padded_grid(dims, origin, grid_rind)
    for k, a in enumerate("XYZ"):
        node(grid, f"Coordinate{a}", "DataArray_t", "R8", xyz[..., k])
    for s in range(len(steps)):
        _solution(zone, f"Cells{s}", "CellCenter", cell_rind,
                  _cell_values(_padded_centres(dims, origin, cell_rind), s))
        _solution(zone, f"Nodes{s}", "Vertex", vertex_rind,
                  {"Pressure": pressure(_padded_grid(dims, origin, vertex_rind), s)})
    return zone


def _unstructured_zone(base, name, steps, origin=(30.0, 0.0, 0.0)):
    """Two unit hexahedra side by side; cell arrays with 2 ghost cells after them (rind
    ``[0, 2]``), vertex arrays with 1 ghost vertex before and 1 after."""
    o = np.asarray(origin)
    corners = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], float)
    pts = np.vstack([corners + o + (dx, 0, dz) for dz in (0, 1) for dx in (0,)] +
                    [corners[[1, 2]] + o + (1, 0, dz) for dz in (0, 1)])
    # points: 0-3 bottom of cell 0, 4-7 top of cell 0, 8-9 bottom right, 10-11 top right.
    hexes = [[0, 1, 2, 3, 4, 5, 6, 7], [1, 8, 9, 2, 5, 10, 11, 6]]
    zone = node(base, name, "Zone_t", "I8", np.array([[len(pts)], [2], [0]]))
    node(zone, "ZoneType", "ZoneType_t", "C1", "Unstructured")
    grid = node(zone, "GridCoordinates", "GridCoordinates_t")
    for k, a in enumerate("XYZ"):
        node(grid, f"Coordinate{a}", "DataArray_t", "R8", pts[:, k])
    sec = node(zone, "Hexes", "Elements_t", "I4", [HEXA_8, 0])
    node(sec, "ElementRange", "IndexRange_t", "I8", [1, 2])
    node(sec, "ElementConnectivity", "DataArray_t", "I8", np.array(hexes).reshape(-1) + 1)
    centres = np.array([pts[h].mean(axis=0) for h in hexes])
    ghosts = centres[[0, 1]] + (5.0, 5.0, 5.0)
    gpts = np.vstack([pts[:1] - 9.0, pts, pts[-1:] + 9.0])
    for s in range(len(steps)):
        _solution(zone, f"Cells{s}", "CellCenter", (0, 2),
                  _cell_values(np.vstack([centres, ghosts]), s))
        _solution(zone, f"Nodes{s}", "Vertex", (1, 1), {"Pressure": pressure(gpts, s)})


def _pointers(zone, steps):
    zit = node(zone, "ZoneIterativeData", "ZoneIterativeData_t")
    for kind, prefix in (("FlowSolutionPointers", "Cells"),
                         ("FlowSolutionVertexPointers", "Nodes")):
        names = b"".join(f"{prefix}{s}".encode().ljust(32) for s in range(len(steps)))
        node(zit, kind, "DataArray_t", "C1", np.frombuffer(names, np.int8).reshape(len(steps), 32))


def write_rind_case(path, steps=(0.0,), bases=("Fluid",)):
    """Base ``bases[0]``: the structured zones of :data:`STRUCTURED` and an unstructured zone
    ``hexes``; further bases: one zone ``blk1`` each, shifted by 50 per base. With more than
    one step: BaseIterativeData and ZoneIterativeData pointers in each base."""
    with cgns_file(path) as f:
        for b, bname in enumerate(bases):
            base = node(f, bname, "CGNSBase_t", "I4", [3, 3])
            if len(steps) > 1:
                it = node(base, "TimeIterValues", "BaseIterativeData_t", "I4", [len(steps)])
                node(it, "TimeValues", "DataArray_t", "R8", list(steps))
            if b == 0:
                zones = [_structured_zone(base, name, spec, steps)
                         for name, spec in STRUCTURED.items()]
                _unstructured_zone(base, "hexes", steps)
                zones.append(base["hexes"])
            else:
                dims, origin, *rinds = STRUCTURED["blk1"]
                zones = [_structured_zone(base, "blk1", (dims, (0.0, 50.0 * b, 0.0), *rinds),
                                          steps)]
            if len(steps) > 1:
                for z in zones:
                    _pointers(z, steps)


def centres(mesh):
    counts = np.diff(mesh.offsets)
    sums = np.add.reduceat(mesh.points[mesh.connectivity], mesh.offsets[:-1], axis=0)
    return sums / counts[:, None]


def check_fields(mesh, step):
    c = centres(mesh)
    np.testing.assert_allclose(mesh.cell_data["Density"], density(c, step), rtol=1e-13)
    np.testing.assert_allclose(mesh.cell_data["Momentum"], momentum(c, step), atol=1e-12)
    np.testing.assert_allclose(mesh.cell_data["EnergyStagnationDensity"], energy(c, step),
                               atol=1e-12)
    np.testing.assert_allclose(mesh.point_data["Pressure"], pressure(mesh.points, step),
                               rtol=1e-13)


@pytest.mark.parametrize("flavour", ["hdf5", "adf"])
def test_rind_planes_are_stripped_in_every_zone(tmp_path, flavour):
    path = tmp_path / "rind.cgns"
    write_rind_case(path)
    if flavour == "adf":
        adf_copy(path, tmp_path / "rind_adf.cgns")
        path = tmp_path / "rind_adf.cgns"
    mesh = pbvr.read(path)
    # 3x2x2 + 2x3x1 structured hexahedra and two unstructured ones.
    assert mesh.cell_type_counts() == {"HEXAHEDRON": 12 + 6 + 2}
    assert mesh.n_points == 36 + 24 + 12
    assert [z["name"] for z in mesh.metadata["zones"]] == ["blk1", "blk2", "hexes"]
    assert set(mesh.cell_data) == {"Density", "Momentum", "EnergyStagnationDensity"}
    assert set(mesh.point_data) == {"Pressure"}
    check_fields(mesh, 0)
    # The grid's own rind: blk1's points are its 4x3x3 core, no ghost vertex among them.
    assert mesh.points[:36].min(axis=0).tolist() == [0, 0, 0]
    assert mesh.points[:36].max(axis=0).tolist() == [3, 2, 2]


def test_info_lists_the_fields(tmp_path, capsys):
    path = tmp_path / "rind.cgns"
    write_rind_case(path)
    assert main(["info", str(path), "-q"]) == 0
    out = capsys.readouterr().out
    assert "fields: none" not in out
    for name in ("Density", "Momentum", "EnergyStagnationDensity", "Pressure"):
        assert name in out


@pytest.mark.parametrize("flavour", ["hdf5", "adf"])
def test_time_steps_and_bases(tmp_path, flavour):
    path = tmp_path / "steps.cgns"
    write_rind_case(path, steps=(0.25, 0.5, 1.0), bases=("Fluid", "Solid"))
    if flavour == "adf":
        adf_copy(path, tmp_path / "steps_adf.cgns")
        path = tmp_path / "steps_adf.cgns"
    assert pbvr.io.time_steps(path) == [0.25, 0.5, 1.0]
    for step in (0, 1, 2):
        mesh = pbvr.read(path, time_step=step)
        assert mesh.metadata["time"] == [0.25, 0.5, 1.0][step]
        check_fields(mesh, step)
    mesh = pbvr.read(path)
    assert mesh.metadata["time_step"] == 2
    assert [z["name"] for z in mesh.metadata["zones"]] == [
        "Fluid/blk1", "Fluid/blk2", "Fluid/hexes", "Solid/blk1"]
    assert mesh.metadata["bases"] == [{"name": "Fluid", "zones": 3, "cells": 20},
                                      {"name": "Solid", "zones": 1, "cells": 12}]
    zones = mesh.sets["cell_zones"]
    assert set(zones) == {"Fluid/blk1", "Fluid/blk2", "Fluid/hexes", "Solid/blk1", "Fluid",
                          "Solid"}
    np.testing.assert_array_equal(zones["Solid"], np.arange(20, 32))
    np.testing.assert_array_equal(zones["Fluid/blk2"], np.arange(12, 18))
    # A base picked as a cell zone: its cells only, with their fields.
    from pbvr.scene import select_zones

    solid = select_zones(mesh, ["Solid"])
    assert solid.n_cells == 12 and centres(solid)[:, 1].min() == 50.5
    check_fields(solid, 2)


def test_a_base_is_chosen_on_the_command_line(tmp_path, capsys):
    path = tmp_path / "bases.cgns"
    write_rind_case(path, bases=("Fluid", "Solid"))
    assert main(["info", str(path), "-q"]) == 0
    out = capsys.readouterr().out
    assert "bases: 2" in out and "Fluid: 3 zone(s), 20 cells" in out, out
    assert "Solid: 1 zone(s), 12 cells" in out
    assert main(["info", str(path), "--cell-zone", "Solid", "-q"]) == 0
    out = capsys.readouterr().out
    assert "cell zone Solid" in out and "cells: 12" in out.replace(",", ""), out
    image = tmp_path / "solid.png"
    assert main(["render", str(path), "--cell-zone", "Fluid/blk2", "--field", "Density",
                 "--size", "24x24", "--repetitions", "2", "-q", "-o", str(image)]) == 0
    assert image.is_file()


def test_vtk_reads_the_same_fields(tmp_path):
    """VTK's CGNS reader on the same file: the same cells per zone and field ranges."""
    vtk = pytest.importorskip("vtk")
    path = tmp_path / "rind.cgns"
    write_rind_case(path)
    mesh = pbvr.read(path)
    reader = vtk.vtkCGNSReader()
    reader.SetFileName(str(path))
    reader.UpdateInformation()  # (the arrays are known from here on)
    reader.EnableAllCellArrays()
    reader.EnableAllPointArrays()
    reader.Update()
    it = reader.GetOutput().NewIterator()
    it.InitTraversal()
    n_cells, blocks, ranges = 0, 0, {}
    while not it.IsDoneWithTraversal():
        block = it.GetCurrentDataObject()
        n_cells += block.GetNumberOfCells()
        blocks += 1
        for data, where in ((block.GetCellData(), "cell"), (block.GetPointData(), "point")):
            for a in range(data.GetNumberOfArrays()):
                arr = data.GetArray(a)
                lo, hi = arr.GetRange(-1) if arr.GetNumberOfComponents() > 1 else arr.GetRange()
                old = ranges.get((where, arr.GetName()), (np.inf, -np.inf))
                ranges[(where, arr.GetName())] = (min(old[0], lo), max(old[1], hi))
        it.GoToNextItem()
    assert n_cells == mesh.n_cells and blocks == 3
    for (where, name), (lo, hi) in ranges.items():
        values = (mesh.cell_data if where == "cell" else mesh.point_data)[name]
        values = np.linalg.norm(values, axis=1) if values.ndim > 1 else values
        np.testing.assert_allclose([values.min(), values.max()], [lo, hi], rtol=1e-12,
                                   err_msg=f"{where} {name}")
    assert {n for _, n in ranges} >= {"Density", "Momentum", "EnergyStagnationDensity",
                                      "Pressure"}


def test_bad_rind_planes_are_one_line_errors(tmp_path):
    path = tmp_path / "bad.cgns"
    write_rind_case(path)
    with h5py.File(path, "r+") as f:
        del f["Fluid/blk2/Cells0/Rind"]
        node(f["Fluid/blk2/Cells0"], "Rind", "Rind_t", "I4", [1, 1, 1, 1])
    with pytest.raises(FormatError, match=r"bad\.cgns: zone 'blk2': Cells0/Rind: RindPlanes "
                                          r"\[1, 1, 1, 1\] \(expected 6 counts >= 0\)"):
        pbvr.read(path)
    write_rind_case(path)
    with h5py.File(path, "r+") as f:
        f["Fluid/blk1/Cells0/Rind/ data"][...] = [1, 1, 1, 1, 1, 2]
    with pytest.raises(FormatError, match=r"zone 'blk1': Cells0/Density has 80 values for 12 "
                                          r"cells with rind planes \[1, 1, 1, 1, 1, 2\] "
                                          r"\(100 values\)"):
        pbvr.read(path)


def test_damaged_rind_files_are_one_line_errors(tmp_path):
    """Random damage to the ADF copy (truncation, bytes changed): a mesh or one line."""
    src = tmp_path / "rind.cgns"
    write_rind_case(src, steps=(0.0, 1.0), bases=("A", "B"))
    clean_path = tmp_path / "clean.cgns"
    adf_copy(src, clean_path)
    clean = clean_path.read_bytes()
    rng = np.random.default_rng(11)
    path = tmp_path / "damaged.cgns"
    errors = 0
    for trial in range(150):
        data = bytearray(clean)
        if trial % 5 == 0:
            data = data[:int(rng.integers(0, len(data)))]
        else:
            for _ in range(int(rng.integers(1, 6))):
                data[int(rng.integers(0, len(data)))] = int(rng.integers(0, 256))
        path.write_bytes(bytes(data))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", pbvr.PbvrWarning)
                pbvr.read(path)
        except PbvrError as e:
            assert "\n" not in str(e), e
            errors += 1
    assert errors > 30


def test_a_null_pointer_is_a_step_without_that_solution(tmp_path):
    """SIDS: a FlowSolutionPointers entry 'Null' names no solution at that step."""
    path = tmp_path / "null.cgns"
    write_rind_case(path, steps=(0.0, 1.0))
    with h5py.File(path, "r+") as f:
        for zone in ("blk1", "blk2", "hexes"):
            ds = f[f"Fluid/{zone}/ZoneIterativeData/FlowSolutionVertexPointers/ data"]
            rows = ds[...]
            rows[0] = np.frombuffer(b"Null".ljust(32), np.int8)
            ds[...] = rows
    first = pbvr.read(path, time_step=0)
    assert "Pressure" not in first.point_data and "Density" in first.cell_data
    check_fields(pbvr.read(path, time_step=1), 1)
