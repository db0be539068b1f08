"""CGNS (HDF5) files, written here with h5py in the CGNS/HDF5 layout of the CGNS File
Mapping Manual ("SIDS-to-HDF5"): each node an HDF5 group with the attributes ``name``,
``label`` (the SIDS type) and ``type`` (``MT I4 I8 R4 R8 C1``), its data in the dataset
``" data"`` with the dimensions of the SIDS's Fortran arrays reversed (C order), character
data as int8 arrays; the root carries ``" format"`` and ``" hdf5version"`` and a
``CGNSLibraryVersion`` node, as cgnslib writes them. Cells are written in CGNS node order,
from the SIDS's element descriptions (independent of VTK's arrays)."""

from __future__ import annotations

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.errors import FormatError, OptionError

h5py = pytest.importorskip("h5py")

#: SIDS ElementType_t codes.
TETRA_4, TETRA_10, PYRA_5, PENTA_6, HEXA_8, HEXA_20, QUAD_4, MIXED = 10, 11, 12, 14, 17, 18, 7, 20

UNIT_HEX = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0),
                     (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)], float)
#: SIDS HEXA_20 mid-edge nodes 9..20: the bottom edges, the vertical edges, the top edges.
CGNS_HEX20_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (0, 4), (1, 5), (2, 6), (3, 7),
                    (4, 5), (5, 6), (6, 7), (7, 4)]
#: SIDS TETRA_10 mid-edge nodes 5..10.
CGNS_TET10_EDGES = [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)]
VTK_HEX20_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4),
                   (1, 5), (2, 6), (3, 7)]


def _fixed(text, size):
    return np.array(text.encode(), dtype=f"S{size}")


def node(parent, name, label, dtype="MT", data=None):
    """A CGNS node: group ``name`` with the name/label/type/flags attributes and, for data,
    the ``" data"`` dataset (strings as int8 characters)."""
    g = parent.create_group(name, track_order=True)  # cgnslib tracks creation order
    g.attrs["name"] = _fixed(name, 33)
    g.attrs["label"] = _fixed(label, 33)
    g.attrs["type"] = _fixed(dtype, 3)
    g.attrs["flags"] = np.array([1], np.int32)
    if data is not None:
        if dtype == "C1" and isinstance(data, np.ndarray):
            arr = data.astype(np.int8)
        elif dtype == "C1":
            arr = np.frombuffer(data.encode() if isinstance(data, str) else data, np.int8)
        else:
            arr = np.asarray(data, dtype={"I4": np.int32, "I8": np.int64, "R4": np.float32,
                                          "R8": np.float64}[dtype])
        g.create_dataset(" data", data=arr)
    return g


def cgns_file(path):
    f = h5py.File(path, "w", track_order=True)
    f.attrs["name"] = _fixed("HDF5 MotherNode", 33)
    f.attrs["label"] = _fixed("Root Node of HDF5 File", 33)
    f.attrs["type"] = _fixed("MT", 3)
    f.create_dataset(" format", data=np.frombuffer(b"IEEE_LITTLE_32", np.int8))
    f.create_dataset(" hdf5version", data=np.frombuffer(b"HDF5 Version 1.10.7".ljust(33, b"\0"),
                                                        np.int8))
    node(f, "CGNSLibraryVersion", "CGNSLibraryVersion_t", "R4", [4.2])
    return f


def with_midpoints(corners, edges):
    return np.vstack([corners] + [(corners[a] + corners[b]) / 2 for a, b in edges])


def unstructured_cells():
    """Points and CGNS-ordered cells: 2 hexahedra, 1 tetrahedron, then (the MIXED section) a
    pyramid, a prism, a quadratic tetrahedron, a quadratic hexahedron and a quadrilateral."""
    pts, cells = [], []
    base = 0

    def add(p, code):
        nonlocal base
        p = np.asarray(p, float)
        pts.append(p)
        cells.append((code, np.arange(base, base + len(p))))
        base += len(p)

    add(UNIT_HEX, HEXA_8)
    add(UNIT_HEX + (1, 0, 0), HEXA_8)
    add([(3, 0, 0), (4, 0, 0), (3, 1, 0), (3, 0, 1)], TETRA_4)
    add([(5, 0, 0), (6, 0, 0), (6, 1, 0), (5, 1, 0), (5.5, 0.5, 1)], PYRA_5)
    # SIDS PENTA_6: triangle 1-2-3 at the bottom, counter-clockwise seen from 4-5-6 above.
    add([(7, 0, 0), (8, 0, 0), (7, 1, 0), (7, 0, 1), (8, 0, 1), (7, 1, 1)], PENTA_6)
    add(with_midpoints(np.array([(9, 0, 0), (10, 0, 0), (9, 1, 0), (9, 0, 1)], float),
                       CGNS_TET10_EDGES), TETRA_10)
    add(with_midpoints(UNIT_HEX + (11, 0, 0), CGNS_HEX20_EDGES), HEXA_20)
    add([(13, 0, 0), (14, 0, 0), (14, 1, 0), (13, 1, 0)], QUAD_4)
    return np.vstack(pts), cells


def pressure(points, step=0):
    return 100.0 * step + points[:, 0] + 0.5 * points[:, 2]


def write_zone_unstructured(base, name, offsets=False, step_solutions=None):
    pts, cells = unstructured_cells()
    n_vol = 7
    # Fortran (1, 3) = [[NVertex, NCell3D, NBoundVertex]], reversed to C: (3, 1).
    zone = node(base, name, "Zone_t", "I8", np.array([[len(pts)], [n_vol], [0]]))
    node(zone, "ZoneType", "ZoneType_t", "C1", "Unstructured")
    grid = node(zone, "GridCoordinates", "GridCoordinates_t")
    for k, a in enumerate("XYZ"):
        node(grid, f"Coordinate{a}", "DataArray_t", "R8", pts[:, k])
    hexes = node(zone, "Hexes", "Elements_t", "I4", [HEXA_8, 0])
    node(hexes, "ElementRange", "IndexRange_t", "I8", [1, 2])
    node(hexes, "ElementConnectivity", "DataArray_t", "I8",
         np.concatenate([cells[0][1], cells[1][1]]) + 1)
    tets = node(zone, "Tets", "Elements_t", "I4", [TETRA_4, 0])
    node(tets, "ElementRange", "IndexRange_t", "I8", [3, 3])
    node(tets, "ElementConnectivity", "DataArray_t", "I8", cells[2][1] + 1)
    mixed = node(zone, "Mixed", "Elements_t", "I4", [MIXED, 0])
    node(mixed, "ElementRange", "IndexRange_t", "I8", [4, 8])
    flat, starts = [], [0]
    for code, idx in cells[3:]:
        flat += [code] + list(idx + 1)
        starts.append(len(flat))
    node(mixed, "ElementConnectivity", "DataArray_t", "I8", flat)
    if offsets:
        node(mixed, "ElementStartOffset", "DataArray_t", "I8", starts)
    faces = node(zone, "Boundary", "Elements_t", "I4", [QUAD_4, 0])
    node(faces, "ElementRange", "IndexRange_t", "I8", [9, 10])
    node(faces, "ElementConnectivity", "DataArray_t", "I8", np.r_[1, 2, 3, 4, 5, 6, 7, 8])
    for s, sol_name in enumerate(step_solutions or ["Solution"]):
        sol = node(zone, sol_name, "FlowSolution_t")
        node(sol, "GridLocation", "GridLocation_t", "C1", "Vertex")
        node(sol, "Pressure", "DataArray_t", "R8", pressure(pts, s))
        for k, a in enumerate("XYZ"):
            node(sol, f"Velocity{a}", "DataArray_t", "R8", (k + 1) * pts[:, k])
        cc = node(zone, f"{sol_name}Cells", "FlowSolution_t")
        node(cc, "GridLocation", "GridLocation_t", "C1", "CellCenter")
        node(cc, "Density", "DataArray_t", "R8", 10.0 * s + np.arange(1.0, n_vol + 1))
    bcs = node(zone, "ZoneBC", "ZoneBC_t")
    inlet = node(bcs, "inlet", "BC_t", "C1", "BCInflow")
    node(inlet, "PointList", "IndexArray_t", "I8", [[9, 10]])
    return pts, cells


def structured_arrays(dims=(3, 3, 2), origin=(0, 0, 5)):
    ni, nj, nk = dims
    k, j, i = np.meshgrid(np.arange(nk), np.arange(nj), np.arange(ni), indexing="ij")
    return (i + origin[0]).astype(float), (j + origin[1]).astype(float), \
        (k + origin[2]).astype(float)


def write_zone_structured(base, name, step_solutions=None):
    x, y, z = structured_arrays()
    nk, nj, ni = x.shape
    # Fortran (IndexDimension, 3) = [[NI NJ NK], [NI-1 NJ-1 NK-1], [0 0 0]], reversed to C.
    node(base, name, "Zone_t", "I4", np.array([[ni, nj, nk], [ni - 1, nj - 1, nk - 1],
                                               [0, 0, 0]]))
    zone = base[name]
    node(zone, "ZoneType", "ZoneType_t", "C1", "Structured")
    grid = node(zone, "GridCoordinates", "GridCoordinates_t")
    for a, arr in zip("XYZ", (x, y, z)):
        node(grid, f"Coordinate{a}", "DataArray_t", "R8", arr)  # (NK, NJ, NI): i fastest
    for s, sol_name in enumerate(step_solutions or ["Solution"]):
        sol = node(zone, sol_name, "FlowSolution_t")
        node(sol, "Pressure", "DataArray_t", "R8", 100.0 * s + x + 0.5 * z)
        for a, arr in zip("XYZ", (x, 2 * y, 3 * z)):
            node(sol, f"Velocity{a}", "DataArray_t", "R8", arr)
        cc = node(zone, f"{sol_name}Cells", "FlowSolution_t")
        node(cc, "GridLocation", "GridLocation_t", "C1", "CellCenter")
        node(cc, "Density", "DataArray_t", "R8",
             10.0 * s + 50 + np.arange((nk - 1) * (nj - 1) * (ni - 1), dtype=float)
             .reshape(nk - 1, nj - 1, ni - 1))
    return x, y, z


def write_case(path, offsets=False, steps=None):
    with cgns_file(path) as f:
        base = node(f, "Base", "CGNSBase_t", "I4", [3, 3])
        sols = None
        if steps:
            sols = [f"Sol{s + 1}" for s in range(len(steps))]
            it = node(base, "TimeIterValues", "BaseIterativeData_t", "I4", [len(steps)])
            node(it, "TimeValues", "DataArray_t", "R8", steps)
        pts, cells = write_zone_unstructured(base, "mixed", offsets, sols)
        write_zone_structured(base, "block", sols)
        if steps:
            for zname in ("mixed", "block"):
                zit = node(base[zname], "ZoneIterativeData", "ZoneIterativeData_t")
                # Fortran (32, steps) characters: C order (steps, 32).
                pointers = np.frombuffer(b"".join(n.encode().ljust(32) for n in sols),
                                         np.int8).reshape(len(sols), 32)
                node(zit, "FlowSolutionPointers", "DataArray_t", "C1", pointers)
                cells = np.frombuffer(b"".join(f"{n}Cells".encode().ljust(32) for n in sols),
                                      np.int8).reshape(len(sols), 32)
                node(zit, "FlowSolutionCellCenterPointers", "DataArray_t", "C1", cells)
    return pts, cells


def nodes_of(mesh, i):
    return mesh.points[mesh.connectivity[mesh.offsets[i]:mesh.offsets[i + 1]]]


@pytest.mark.parametrize("offsets", [False, True], ids=["mixed-v3", "mixed-start-offsets"])
def test_unstructured_and_structured_zones(tmp_path, offsets):
    path = tmp_path / "case.cgns"
    pts, _ = write_case(path, offsets)
    with pytest.warns(pbvr.PbvrWarning, match=r"skipped 3 cells .*\(3 quad_4\)"):
        mesh = pbvr.read(path)
    assert mesh.cell_type_counts() == {"TETRA": 1, "HEXAHEDRON": 6, "WEDGE": 1, "PYRAMID": 1,
                                       "QUADRATIC_TETRA": 1, "QUADRATIC_HEXAHEDRON": 1}
    assert mesh.n_points == len(pts) + 18
    zones = mesh.metadata["zones"]
    assert [(z["name"], z["type"], z["cells"]) for z in zones] == [
        ("mixed", "unstructured", 7), ("block", "structured 3x3x2", 4)]
    assert mesh.metadata["boundaries"] == [("inlet", "BCInflow", 2)]
    # Valid cells in VTK order; mid-edge nodes on VTK's edges; the wedge faces VTK's way.
    assert pbvr.api.invalid_cells(mesh) == {"degenerate": 0, "inverted": 0}
    types = [pbvr.CellType(t).name for t in mesh.cell_types[:7]]
    assert types == ["HEXAHEDRON", "HEXAHEDRON", "TETRA", "PYRAMID", "WEDGE",
                     "QUADRATIC_TETRA", "QUADRATIC_HEXAHEDRON"]
    x = nodes_of(mesh, 6)
    for m, (a, b) in enumerate(VTK_HEX20_EDGES):
        np.testing.assert_allclose(x[8 + m], (x[a] + x[b]) / 2)
    x = nodes_of(mesh, 5)
    for m, (a, b) in enumerate(CGNS_TET10_EDGES):
        np.testing.assert_allclose(x[4 + m], (x[a] + x[b]) / 2)
    w = nodes_of(mesh, 4)
    assert np.dot(np.cross(w[1] - w[0], w[2] - w[0]), w[3:].mean(0) - w[:3].mean(0)) < 0
    # Fields: vertex pressure and velocity (joined), cell-centre density of both zones.
    np.testing.assert_allclose(mesh.point_data["Pressure"], pressure(mesh.points))
    np.testing.assert_allclose(mesh.point_data["Velocity"], mesh.points * [1, 2, 3])
    np.testing.assert_allclose(mesh.cell_data["Density"],
                               np.r_[1:8, 50, 51, 52, 53].astype(float))
    # The structured zone's cells: i fastest, 2 x 2 x 1 hexahedra at z = 5..6.
    centres = np.array([nodes_of(mesh, i).mean(axis=0) for i in range(7, 11)])
    np.testing.assert_allclose(centres, [(0.5, 0.5, 5.5), (1.5, 0.5, 5.5), (0.5, 1.5, 5.5),
                                         (1.5, 1.5, 5.5)])


def test_time_steps(tmp_path):
    path = tmp_path / "steps.cgns"
    write_case(path, steps=[0.1, 0.2, 0.4])
    assert pbvr.io.time_steps(path) == [0.1, 0.2, 0.4]
    with pytest.warns(pbvr.PbvrWarning):
        last = pbvr.read(path)
    assert last.metadata["time_step"] == 2 and last.metadata["time"] == 0.4
    np.testing.assert_allclose(last.point_data["Pressure"], pressure(last.points, 2))
    np.testing.assert_allclose(last.cell_data["Density"][:7], 20 + np.arange(1.0, 8))
    with pytest.warns(pbvr.PbvrWarning):
        first = pbvr.read(path, time_step=0)
    np.testing.assert_allclose(first.point_data["Pressure"], pressure(first.points, 0))
    with pytest.raises(OptionError, match="time step 3 out of range; the file has 3"):
        pbvr.read(path, time_step=3)


def test_cgns_on_the_command_line(tmp_path, capsys):
    path = tmp_path / "steps.cgns"
    write_case(path, steps=[0.1, 0.2])
    assert main(["info", str(path), "--time-step", "0", "-q"]) == 0
    out = capsys.readouterr().out
    assert "zones: 2" in out and "mixed: unstructured, 7 cells" in out
    assert "block: structured 3x3x2, 4 cells" in out
    assert "boundary conditions: 1" in out and "inlet (BCInflow): 2 faces" in out
    assert "time steps: 2 (fields of step 0, t = 0.1; choose with --time-step): t = 0.1 .. 0.2" in out
    assert "default field: Pressure" in out
    image = tmp_path / "c.png"
    assert main(["render", str(path), "--field", "Velocity:z", "--size", "32x32",
                 "--repetitions", "2", "-q", "-o", str(image)]) == 0
    assert main(["render", str(path), "--tetrahedra", "--size", "32x32", "--repetitions", "2",
                 "-q", "-o", str(image)]) == 0


def test_bad_cgns_files(tmp_path):
    path = tmp_path / "bad.cgns"
    path.write_bytes(b"NOT HDF5" * 100)
    with pytest.raises(FormatError, match=r"bad\.cgns: not a CGNS file of the HDF5 flavour"):
        pbvr.read(path)
    with cgns_file(path):
        pass
    with pytest.raises(FormatError, match=r"bad\.cgns: no CGNSBase_t node"):
        pbvr.read(path)
    write_case(path)
    with h5py.File(path, "a") as f:
        conn = f["Base/mixed/Tets/ElementConnectivity/ data"]
        conn[0] = 999
    with pytest.raises(FormatError, match=r"bad\.cgns: zone 'mixed': TETRA connectivity "
                                          r"outside vertices 1\.\.\d+"):
        pbvr.read(path)
