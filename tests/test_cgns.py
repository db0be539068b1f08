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
    with pytest.raises(FormatError, match=r"bad\.cgns: not a CGNS file \(neither HDF5 nor ADF"):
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


# NGON_n / NFACE_n: polyhedral zones (SIDS: faces as vertex loops, counter-clockwise seen from
# the side their normal points to; cells as signed face numbers, negative where the face's
# normal points into the cell).
NGON_N, NFACE_N = 22, 23


def hex_faces(v):
    """The 6 faces of a hexahedron of SIDS vertices ``v`` (bottom 0-3, top 4-7), each
    counter-clockwise seen from outside."""
    return [[v[0], v[3], v[2], v[1]], [v[4], v[5], v[6], v[7]], [v[0], v[1], v[5], v[4]],
            [v[1], v[2], v[6], v[5]], [v[2], v[3], v[7], v[6]], [v[3], v[0], v[4], v[7]]]


def polyhedral_mesh():
    """A 2 x 2 x 1 grid of unit hexahedra and, apart, a unit cube whose top face is cut into
    two quadrilaterals (two added points on its top edges, so two side faces are pentagons):
    a 7-face polyhedron. Returns ``(points, faces, cells)``: faces as vertex loops (0-based,
    outward from the first cell that has them), cells as lists of ``(face, outward)``."""
    pts = [(i, j, k) for k in (0, 1) for j in range(3) for i in range(3)]
    vid = lambda i, j, k: k * 9 + j * 3 + i  # noqa: E731
    faces, index, cells = [], {}, []
    for j in range(2):
        for i in range(2):
            v = [vid(i, j, 0), vid(i + 1, j, 0), vid(i + 1, j + 1, 0), vid(i, j + 1, 0),
                 vid(i, j, 1), vid(i + 1, j, 1), vid(i + 1, j + 1, 1), vid(i, j + 1, 1)]
            cell = []
            for f in hex_faces(v):
                key = frozenset(f)
                if key in index:
                    cell.append((index[key], False))  # the neighbour's face: points in
                else:
                    index[key] = len(faces)
                    faces.append(f)
                    cell.append((index[key], True))
            cells.append(cell)
    b = len(pts)
    pts += [(4, 0, 0), (5, 0, 0), (5, 1, 0), (4, 1, 0), (4, 0, 1), (5, 0, 1), (5, 1, 1),
            (4, 1, 1), (4.5, 0, 1), (4.5, 1, 1)]
    v = list(range(b, b + 8))
    m0, m1 = b + 8, b + 9  # the midpoints of the top edges 4-5 and 7-6
    poly = [[v[0], v[3], v[2], v[1]],               # bottom
            [v[0], v[1], v[5], m0, v[4]],           # front (a pentagon)
            [v[1], v[2], v[6], v[5]],               # right
            [v[2], v[3], v[7], m1, v[6]],           # back (a pentagon)
            [v[3], v[0], v[4], v[7]],               # left
            [v[4], m0, m1, v[7]], [m0, v[5], v[6], m1]]  # the top, in two
    cells.append([(len(faces) + k, True) for k in range(len(poly))])
    faces += poly
    return np.array(pts, float), faces, cells


def write_polyhedral(path, *, offsets=True, flip_boundary=True):
    """The mesh above as one NGON_n and one NFACE_n section (with ``ElementStartOffset``, or
    CGNS 3's counts before each element); ``flip_boundary`` writes every other boundary face
    reversed and names it negatively in its cell. Vertex field ``Pressure``, cell-centre field
    ``Density`` (1..5)."""
    pts, faces, cells = polyhedral_mesh()
    faces = [list(f) for f in faces]
    sign = {}
    shared = {f for c in cells for f, out in c if not out}
    for c in cells:
        for f, out in c:
            if out and f not in shared and flip_boundary and f % 2:
                faces[f] = faces[f][::-1]
                sign[f] = -1
    with cgns_file(path) as h:
        base = node(h, "Base", "CGNSBase_t", "I4", [3, 3])
        zone = node(base, "poly", "Zone_t", "I8", np.array([[len(pts)], [len(cells)], [0]]))
        node(zone, "ZoneType", "ZoneType_t", "C1", "Unstructured")
        grid = node(zone, "GridCoordinates", "GridCoordinates_t")
        for k, a in enumerate("XYZ"):
            node(grid, f"Coordinate{a}", "DataArray_t", "R8", pts[:, k])

        def section(name, code, lo, rows):
            sec = node(zone, name, "Elements_t", "I4", [code, 0])
            node(sec, "ElementRange", "IndexRange_t", "I8", [lo, lo + len(rows) - 1])
            if offsets:
                node(sec, "ElementConnectivity", "DataArray_t", "I8", np.concatenate(rows))
                node(sec, "ElementStartOffset", "DataArray_t", "I8",
                     np.concatenate([[0], np.cumsum([len(x) for x in rows])]))
            else:
                node(sec, "ElementConnectivity", "DataArray_t", "I8",
                     np.concatenate([[len(x), *x] for x in rows]))

        # Cells first (numbers 1..5), then the faces: cell-centre arrays follow the cells.
        n_cells = len(cells)
        section("Cells", NFACE_N, 1, [[(n_cells + 1 + f) * (1 if out else -1) * sign.get(f, 1)
                                       for f, out in c] for c in cells])
        section("Faces", NGON_N, n_cells + 1, [np.asarray(f) + 1 for f in faces])
        sol = node(zone, "Solution", "FlowSolution_t")
        node(sol, "Pressure", "DataArray_t", "R8", pressure(pts))
        cc = node(zone, "SolutionCells", "FlowSolution_t")
        node(cc, "GridLocation", "GridLocation_t", "C1", "CellCenter")
        node(cc, "Density", "DataArray_t", "R8", np.arange(1.0, n_cells + 1))
    return pts


def _volumes(mesh):
    """Cell volumes of hexahedra, pyramids and tetrahedra (tetrahedral splits)."""
    splits = {int(pbvr.CellType.HEXAHEDRON): [(0, 1, 3, 4), (1, 2, 3, 6), (1, 3, 4, 6), (1, 4, 5, 6),
                                               (3, 4, 6, 7)],
              int(pbvr.CellType.PYRAMID): [(0, 1, 2, 4), (0, 2, 3, 4)],
              int(pbvr.CellType.TETRA): [(0, 1, 2, 3)]}
    out = []
    for c in range(mesh.n_cells):
        nodes = mesh.connectivity[mesh.offsets[c]:mesh.offsets[c + 1]]
        x = mesh.points[nodes]
        out.append(sum(np.linalg.det(np.array([x[b] - x[a], x[c_] - x[a], x[d] - x[a]])) / 6
                       for a, b, c_, d in splits[int(mesh.cell_types[c])]))
    return np.array(out)


@pytest.mark.parametrize("offsets", [True, False], ids=["cgns4", "cgns3"])
def test_polyhedral_zones_are_read(tmp_path, offsets):
    """NGON_n/NFACE_n: the four hexahedra are hexahedra, the 7-face polyhedron is split on
    its centre into pieces filling its unit volume; every cell has positive volume (faces
    written reversed and named negatively count as turned); point fields at the added centres
    are the means of their points, cell fields follow the polyhedron."""
    path = tmp_path / "poly.cgns"
    pts = write_polyhedral(path, offsets=offsets)
    mesh = pbvr.read(path)
    types = np.asarray(mesh.cell_types)
    assert (types == int(pbvr.CellType.HEXAHEDRON)).sum() == 4
    vol = _volumes(mesh)
    assert np.all(vol > 0), vol
    dens = mesh.cell_data["Density"]
    np.testing.assert_allclose([vol[dens == d].sum() for d in range(1, 6)], 1.0, rtol=1e-12)
    assert np.all(dens[types == int(pbvr.CellType.HEXAHEDRON)] <= 4)
    assert (dens == 5).sum() >= 7  # the polyhedron's pieces
    p = mesh.point_data["Pressure"]
    np.testing.assert_allclose(p[:len(pts)], pressure(pts))
    centre = mesh.points[len(pts)]
    assert np.allclose(centre, [4.5, 0.5, 0.6])  # the mean of its 10 points
    np.testing.assert_allclose(p[len(pts)], pressure(pts[18:]).mean())
    assert not any(pbvr.api.invalid_cells(mesh).values())
    # It renders, and the unflipped file is the same mesh.
    same = tmp_path / "same.cgns"
    write_polyhedral(same, offsets=offsets, flip_boundary=False)
    other = pbvr.read(same)
    np.testing.assert_array_equal(other.cell_types, mesh.cell_types)
    np.testing.assert_allclose(np.sort(_volumes(other)), np.sort(vol), rtol=1e-12)
    assert main(["render", str(path), "--size", "48x40", "--repetitions", "2", "-q",
                 "-o", str(tmp_path / "poly.png")]) == 0


def test_bad_polyhedral_zones_are_one_line_errors(tmp_path):
    path = tmp_path / "poly.cgns"
    write_polyhedral(path)
    with h5py.File(path, "r+") as h:
        conn = h["Base/poly/Cells/ElementConnectivity/ data"]
        data = conn[...]
        data[0] = 10_000
        conn[...] = data
    with pytest.raises(FormatError, match="NFACE_n cells name faces that no NGON_n section has"):
        pbvr.read(path)
