"""XDMF files as FEniCS (dolfin), FEniCSx (dolfinx), meshio and structured solvers write them,
written here after the XDMF model (xdmf.org): light data in XML, heavy data in HDF5 (h5py),
temporal collections whose steps include the mesh written once (``xi:include`` with an
``xpointer``) or carry their own, node- and cell-centred attributes, XDMF 2 and 3, spatial
collections, structured topologies. Fields are analytic functions of position and time, so a
value at the wrong point, cell or step shows. VTK's XDMF reader is the second opinion."""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.errors import FormatError, OptionError, PbvrError

h5py = pytest.importorskip("h5py")

XI = 'xmlns:xi="http://www.w3.org/2001/XInclude"'
TIMES = [0.0, 0.5, 1.25]


def box_tetrahedra(n=2):
    """The unit cube in ``n^3`` cubes of 6 tetrahedra each (all positively oriented)."""
    g = np.arange(n + 1) / n
    z, y, x = np.meshgrid(g, g, g, indexing="ij")
    points = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    vid = lambda i, j, k: (k * (n + 1) + j) * (n + 1) + i  # noqa: E731
    tets = []
    for i, j, k in itertools.product(range(n), repeat=3):
        for perm in itertools.permutations(range(3)):
            corner = np.array([i, j, k])
            path = [vid(*corner)]
            for axis in perm:
                corner = corner.copy()
                corner[axis] += 1
                path.append(vid(*corner))
            x4 = points[path]
            if np.linalg.det(x4[1:] - x4[0]) < 0:
                path[1], path[2] = path[2], path[1]
            tets.append(path)
    return points, np.array(tets)


def u_field(x, t):
    return x[:, 0] + 2 * x[:, 1] - x[:, 2] + 10 * t


def sigma_field(c, t):
    return np.column_stack([c[:, 0] + t, c[:, 1] * (1 + t), -c[:, 2]])


def centres(mesh):
    sums = np.add.reduceat(mesh.points[mesh.connectivity], mesh.offsets[:-1], axis=0)
    return sums / np.diff(mesh.offsets)[:, None]


def write_dolfinx(path, version="3.0"):
    """As dolfinx's XDMFFile writes ``write_mesh`` then ``write_function(u, t)`` and
    ``write_function(sigma, t)`` (DG0, cell-centred) for each time: the mesh grid once, one
    temporal collection per function, each step including the mesh's topology and geometry."""
    points, tets = box_tetrahedra()
    cells = points[tets].mean(axis=1)
    h5 = path.with_suffix(".h5")
    with h5py.File(h5, "w") as f:
        f["Mesh/mesh/geometry"] = points
        f["Mesh/mesh/topology"] = tets.astype(np.int64)
        for k, t in enumerate(TIMES):
            f[f"Function/u/{k}"] = u_field(points, t)[:, None]
            f[f"Function/sigma/{k}"] = sigma_field(cells, t)
    include = ('<xi:include xpointer="xpointer(/Xdmf/Domain/Grid[@GridType=\'Uniform\'][1]'
               '/*[self::Topology or self::Geometry])" />')
    steps = {name: "".join(
        f'<Grid Name="{name}" GridType="Uniform">{include}<Time Value="{t}" />'
        f'<Attribute Name="{name}" AttributeType="{kind}" Center="{centre}">'
        f'<DataItem Dimensions="{n} {c}" Format="HDF">{h5.name}:/Function/{name}/{k}</DataItem>'
        f'</Attribute></Grid>' for k, t in enumerate(TIMES))
        for name, kind, centre, n, c in (("u", "Scalar", "Node", len(points), 1),
                                         ("sigma", "Vector", "Cell", len(tets), 3))}
    path.write_text(
        f'<?xml version="1.0"?>\n<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n'
        f'<Xdmf Version="{version}" {XI}><Domain>'
        f'<Grid Name="mesh" GridType="Uniform">'
        f'<Topology TopologyType="Tetrahedron" NumberOfElements="{len(tets)}" NodesPerElement="4">'
        f'<DataItem Dimensions="{len(tets)} 4" NumberType="Int" Format="HDF">'
        f'{h5.name}:/Mesh/mesh/topology</DataItem></Topology>'
        f'<Geometry GeometryType="XYZ"><DataItem Dimensions="{len(points)} 3" Format="HDF">'
        f'{h5.name}:/Mesh/mesh/geometry</DataItem></Geometry></Grid>'
        f'<Grid Name="u" GridType="Collection" CollectionType="Temporal">{steps["u"]}</Grid>'
        f'<Grid Name="sigma" GridType="Collection" CollectionType="Temporal">{steps["sigma"]}'
        f'</Grid></Domain></Xdmf>\n')
    return points, tets


def write_fenics(path):
    """As legacy FEniCS (dolfin) writes ``XDMFFile.write(u, t)``: one collection
    ``TimeSeries``, its first grid with the mesh, the later ones including it by name."""
    points, tets = box_tetrahedra()
    h5 = path.with_suffix(".h5")
    with h5py.File(h5, "w") as f:
        f["Mesh/0/mesh/geometry"] = points
        f["Mesh/0/mesh/topology"] = tets.astype(np.uint64)
        for k, t in enumerate(TIMES):
            f[f"VisualisationVector/{k}"] = u_field(points, t)[:, None]
    mesh = (f'<Topology NumberOfElements="{len(tets)}" TopologyType="Tetrahedron" '
            f'NodesPerElement="4"><DataItem Dimensions="{len(tets)} 4" NumberType="UInt" '
            f'Format="HDF">{h5.name}:/Mesh/0/mesh/topology</DataItem></Topology>'
            f'<Geometry GeometryType="XYZ"><DataItem Dimensions="{len(points)} 3" Format="HDF">'
            f'{h5.name}:/Mesh/0/mesh/geometry</DataItem></Geometry>')
    include = ('<xi:include xpointer="xpointer(//Grid[@Name=&quot;TimeSeries&quot;]/Grid[1]/'
               '*[self::Topology or self::Geometry])" />')
    grids = "".join(
        f'<Grid Name="mesh" GridType="Uniform">{mesh if k == 0 else include}'
        f'<Time Value="{t}" /><Attribute Name="u" AttributeType="Scalar" Center="Node">'
        f'<DataItem Dimensions="{len(points)} 1" Format="HDF">{h5.name}:/VisualisationVector/{k}'
        f'</DataItem></Attribute></Grid>' for k, t in enumerate(TIMES))
    path.write_text(f'<?xml version="1.0"?>\n<Xdmf Version="3.0" {XI}><Domain>'
                    f'<Grid Name="TimeSeries" GridType="Collection" CollectionType="Temporal">'
                    f'{grids}</Grid></Domain></Xdmf>\n')
    return points, tets


def write_moving(path):
    """XDMF 2: a temporal collection whose steps have their own mesh (the points moved by t
    in x), times listed once by the collection (``TimeType="List"``), vector point data, the
    second step's topology a ``Reference`` to the first's."""
    points, tets = box_tetrahedra(1)
    h5 = path.with_suffix(".h5")
    grids = []
    with h5py.File(h5, "w") as f:
        for k, t in enumerate(TIMES):
            f[f"step{k}/xyz"] = points + [t, 0, 0]
            f[f"step{k}/cells"] = tets.astype(np.int32)
            f[f"step{k}/v"] = (points + [t, 0, 0]) * 2
            topo = ('<DataItem Reference="XML">/Xdmf/Domain/Grid/Grid[1]/Topology/DataItem'
                    '</DataItem>' if k == 1 else
                    f'<DataItem Dimensions="{len(tets)} 4" NumberType="Int" Precision="4" '
                    f'Format="HDF">{h5.name}:/step{k}/cells</DataItem>')
            grids.append(
                f'<Grid Name="s{k}" GridType="Uniform"><Topology Type="Tetrahedron" '
                f'NumberOfElements="{len(tets)}">{topo}</Topology>'
                f'<Geometry Type="XYZ"><DataItem Dimensions="{len(points)} 3" NumberType="Float" '
                f'Precision="8" Format="HDF">{h5.name}:/step{k}/xyz</DataItem></Geometry>'
                f'<Attribute Name="v" AttributeType="Vector" Center="Node">'
                f'<DataItem Dimensions="{len(points)} 3" NumberType="Float" Precision="8" '
                f'Format="HDF">{h5.name}:/step{k}/v</DataItem></Attribute></Grid>')
    times = " ".join(map(str, TIMES))
    path.write_text(f'<?xml version="1.0"?>\n<Xdmf Version="2.0"><Domain>'
                    f'<Grid Name="motion" GridType="Collection" CollectionType="Temporal">'
                    f'<Time TimeType="List"><DataItem Format="XML" Dimensions="{len(TIMES)}">'
                    f'{times}</DataItem></Time>{"".join(grids)}</Grid></Domain></Xdmf>\n')
    return points, tets


def test_dolfinx_functions_over_time(tmp_path):
    path = tmp_path / "solution.xdmf"
    points, tets = write_dolfinx(path)
    assert pbvr.io.time_steps(path) == TIMES
    for k, t in enumerate(TIMES):
        mesh = pbvr.read(path, time_step=k)
        assert mesh.cell_type_counts() == {"TETRA": len(tets)}  # the mesh once, not per function
        assert set(mesh.point_data) == {"u"} and set(mesh.cell_data) == {"sigma"}
        np.testing.assert_allclose(mesh.point_data["u"], u_field(mesh.points, t), atol=1e-12)
        np.testing.assert_allclose(mesh.cell_data["sigma"], sigma_field(centres(mesh), t),
                                   atol=1e-12)
        assert mesh.metadata["time_step"] == k and mesh.metadata["time"] == t
    assert pbvr.read(path).metadata["time_step"] == 2
    assert not any(pbvr.api.invalid_cells(mesh).values())
    with pytest.raises(OptionError, match=r"time step 3 out of range; the file has 3"):
        pbvr.read(path, time_step=3)


def test_fenics_time_series(tmp_path):
    path = tmp_path / "u.xdmf"
    write_fenics(path)
    assert pbvr.io.time_steps(path) == TIMES
    for k, t in enumerate(TIMES):
        mesh = pbvr.read(path, time_step=k)
        assert mesh.n_cells == 48
        np.testing.assert_allclose(mesh.point_data["u"], u_field(mesh.points, t), atol=1e-12)


def test_a_mesh_per_step_xdmf2(tmp_path):
    path = tmp_path / "moving.xmf"
    points, _ = write_moving(path)
    assert pbvr.io.time_steps(path) == TIMES
    for k, t in enumerate(TIMES):
        mesh = pbvr.read(path, time_step=k)
        np.testing.assert_allclose(mesh.points, points + [t, 0, 0])
        np.testing.assert_allclose(mesh.point_data["v"], 2 * mesh.points)
        assert mesh.n_cells == 6


def test_spatial_collection_and_structured_grids(tmp_path):
    """A spatial collection of an unstructured grid of a hexahedron and a wedge (XML data, a
    Mixed topology with a triangle that is skipped) and a 3DCoRectMesh (origin and spacing z,
    y, x), its cells' values in x-fastest order."""
    path = tmp_path / "parts.xdmf"
    hexa = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1),
                     (0, 1, 1)], float)
    wedge = np.array([(2, 0, 0), (3, 0, 0), (2, 1, 0), (2, 0, 1), (3, 0, 1), (2, 1, 1)], float)
    # VTK's wedge: (0, 1, 2) turns clockwise seen from (3, 4, 5).
    wedge = wedge[[0, 2, 1, 3, 5, 4]]
    pts = np.vstack([hexa, wedge])
    stream = [9, *range(8), 8, *range(8, 14), 4, 0, 1, 2]
    fmt = lambda a: " ".join(str(v) for v in np.asarray(a).ravel())  # noqa: E731
    path.write_text(
        f'<?xml version="1.0"?><Xdmf Version="3.0"><Domain>'
        f'<Grid Name="all" GridType="Collection" CollectionType="Spatial">'
        f'<Grid Name="cells" GridType="Uniform">'
        f'<Topology TopologyType="Mixed" NumberOfElements="3">'
        f'<DataItem Dimensions="{len(stream)}" NumberType="Int">{fmt(stream)}</DataItem></Topology>'
        f'<Geometry GeometryType="X_Y_Z">' + "".join(
            f'<DataItem Dimensions="{len(pts)}">{fmt(pts[:, a])}</DataItem>' for a in range(3)) +
        f'</Geometry><Attribute Name="q" Center="Cell"><DataItem Dimensions="3">7 8 9</DataItem>'
        f'</Attribute><Attribute Name="x" Center="Node"><DataItem Dimensions="{len(pts)}">'
        f'{fmt(pts[:, 0])}</DataItem></Attribute></Grid>'
        f'<Grid Name="block" GridType="Uniform"><Topology TopologyType="3DCoRectMesh" '
        f'Dimensions="2 3 4"/><Geometry GeometryType="ORIGIN_DXDYDZ">'
        f'<DataItem Dimensions="3">5 0 10</DataItem><DataItem Dimensions="3">1 0.5 0.25'
        f'</DataItem></Geometry>'
        f'<Attribute Name="q" Center="Cell"><DataItem Dimensions="1 2 3">0 1 2 3 4 5</DataItem>'
        f'</Attribute><Attribute Name="x" Center="Node"><DataItem Dimensions="2 3 4">'
        f'{fmt(10 + 0.25 * np.tile(np.arange(4), 6))}</DataItem></Attribute></Grid>'
        f'</Grid></Domain></Xdmf>')
    with pytest.warns(pbvr.PbvrWarning, match=r"\(1 triangle\)"):
        mesh = pbvr.read(path)
    assert mesh.cell_type_counts() == {"HEXAHEDRON": 1 + 6, "WEDGE": 1}
    assert not any(pbvr.api.invalid_cells(mesh).values())
    np.testing.assert_allclose(mesh.point_data["x"], mesh.points[:, 0])
    c = centres(mesh)
    np.testing.assert_allclose(mesh.cell_data["q"][:2], [7, 8])
    # The block: x from 10 by 0.25 (4 points), y from 0 by 0.5, z from 5 by 1.
    block = c[2:]
    assert block[:, 0].min() == pytest.approx(10.125) and block[:, 2].max() == pytest.approx(5.5)
    expected = np.round((block[:, 0] - 10.125) / 0.25) + 3 * np.round((block[:, 1] - 0.25) / 0.5)
    np.testing.assert_allclose(mesh.cell_data["q"][2:], expected)
    names = [b["name"] for b in mesh.metadata["blocks"]]
    assert names == ["cells", "block"]
    with pytest.warns(pbvr.PbvrWarning):
        tets = pbvr.read(path, tetrahedra=True)
    assert tets.cell_type_counts()["TETRA"] > 0


def test_vtk_reads_the_same(tmp_path):
    """VTK's XDMF reader on the dolfinx file: cells, points, ranges per step."""
    vtk = pytest.importorskip("vtk")
    path = tmp_path / "solution.xdmf"
    write_dolfinx(path)
    reader = vtk.vtkXdmfReader()
    reader.SetFileName(str(path))
    reader.UpdateInformation()
    for k, t in enumerate(TIMES):
        reader.UpdateTimeStep(t)
        out = reader.GetOutputDataObject(0)
        leaves = []
        it = out.NewIterator() if hasattr(out, "NewIterator") else None
        if it is None:
            leaves = [out]
        else:
            it.InitTraversal()
            while not it.IsDoneWithTraversal():
                leaves.append(it.GetCurrentDataObject())
                it.GoToNextItem()
        mesh = pbvr.read(path, time_step=k)
        ranges = {}
        for leaf in leaves:
            for data, where in ((leaf.GetPointData(), "point"), (leaf.GetCellData(), "cell")):
                for a in range(data.GetNumberOfArrays()):
                    arr = data.GetArray(a)
                    comp = -1 if arr.GetNumberOfComponents() > 1 else 0
                    ranges[(where, arr.GetName())] = arr.GetRange(comp)
        assert ranges[("point", "u")] == pytest.approx(
            (mesh.point_data["u"].min(), mesh.point_data["u"].max()), rel=1e-12)
        norm = np.linalg.norm(mesh.cell_data["sigma"], axis=1)
        assert ranges[("cell", "sigma")] == pytest.approx((norm.min(), norm.max()), rel=1e-12)
        assert leaves[0].GetNumberOfCells() == mesh.n_cells


def test_time_steps_on_the_command_line(tmp_path, capsys):
    path = tmp_path / "solution.xdmf"
    write_dolfinx(path)
    assert main(["info", str(path), "--time-step", "1", "-q"]) == 0
    out = capsys.readouterr().out
    assert "time steps: 3 (fields of step 1, t = 0.5" in out and "sigma" in out
    out_dir = tmp_path / "frames"
    out_dir.mkdir()
    assert main(["render", str(path), "--time-steps", "all", "--field", "u", "--size", "24x24",
                 "--repetitions", "2", "-q", "-o", str(out_dir) + "/"]) == 0
    assert len(list(out_dir.glob("*.png"))) == 3


def test_bad_xdmf_files_are_one_line_errors(tmp_path):
    path = tmp_path / "solution.xdmf"
    write_dolfinx(path)
    text = path.read_text()
    h5 = path.with_suffix(".h5")
    data = h5.read_bytes()
    h5.write_bytes(data[:len(data) // 2])  # a short heavy data file
    with pytest.raises(FormatError, match=r"solution\.xdmf: .*solution\.h5"):
        pbvr.read(path)
    write_dolfinx(path)
    path.write_text(text.replace('Dimensions="48 4"', 'Dimensions="47 4"'))
    with pytest.raises(FormatError, match=r"holds 192 values, its DataItem's Dimensions 47 4 "
                                          r"say 188"):
        pbvr.read(path)
    path.write_text(text.replace("[@GridType='Uniform'][1]", "[@GridType='Uniform'][2]"))
    with pytest.raises(FormatError, match=r"grid 'u': no Topology"):
        pbvr.read(path)
    path.write_text(text.replace("self::Topology", "ancestor::Topology"))
    with pytest.raises(FormatError, match=r"xpointer predicate .* is not of the forms read"):
        pbvr.read(path)
    h5.unlink()
    path.write_text(text)
    with pytest.raises(FormatError, match=r"its HDF5 file 'solution\.h5' is not there"):
        pbvr.read(path)
    path.write_text("<Xdmf><Domain>")
    with pytest.raises(FormatError, match=r"not an XDMF file \(XML error"):
        pbvr.read(path)


def test_damaged_xdmf_files_are_one_line_errors(tmp_path):
    """Truncated and altered XML and HDF5 files: a mesh or one line, never a traceback."""
    path = tmp_path / "solution.xdmf"
    write_dolfinx(path)
    clean_xml, clean_h5 = path.read_bytes(), path.with_suffix(".h5").read_bytes()
    rng = np.random.default_rng(5)
    errors = 0
    for trial in range(120):
        xml, h5 = bytearray(clean_xml), bytearray(clean_h5)
        target = xml if trial % 2 else h5
        if trial % 4 < 2:
            del target[int(rng.integers(0, len(target))):]
        else:
            for _ in range(int(rng.integers(1, 6))):
                target[int(rng.integers(0, len(target)))] = int(rng.integers(0, 256))
        path.write_bytes(bytes(xml))
        path.with_suffix(".h5").write_bytes(bytes(h5))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", pbvr.PbvrWarning)
                for step in (0, -1):
                    pbvr.read(path, time_step=step)
        except PbvrError as e:
            assert "\n" not in str(e), e
            errors += 1
    assert errors > 40


def write_polyhedral_xdmf(path):
    """A Mixed topology with a hexahedron and a polyhedron (code 16: a unit cube whose top is
    cut in two, 7 faces, every other one listed clockwise), cell values 4 and 9, point values
    x + 2z. Returns the points."""
    import test_cgns as C

    pts, faces, cells = C.polyhedral_mesh()
    hexa = [0, 1, 4, 3, 9, 10, 13, 12]  # cell (0, 0) of the 2 x 2 grid, VTK order
    poly = [faces[f] for f, _ in cells[4]]
    poly = [f if k % 2 else f[::-1] for k, f in enumerate(poly)]  # half of them turned
    stream = [9, *hexa, 16, len(poly)] + [v for f in poly for v in (len(f), *f)]
    fmt = lambda a: " ".join(str(v) for v in np.asarray(a).ravel())  # noqa: E731
    path.write_text(
        f'<?xml version="1.0"?><Xdmf Version="3.0"><Domain><Grid Name="g">'
        f'<Topology TopologyType="Mixed" NumberOfElements="2"><DataItem Dimensions="{len(stream)}"'
        f' NumberType="Int">{fmt(stream)}</DataItem></Topology>'
        f'<Geometry GeometryType="XYZ"><DataItem Dimensions="{len(pts)} 3">{fmt(pts)}</DataItem>'
        f'</Geometry><Attribute Name="d" Center="Cell"><DataItem Dimensions="2">4 9</DataItem>'
        f'</Attribute><Attribute Name="x" Center="Node"><DataItem Dimensions="{len(pts)}">'
        f'{fmt(pts[:, 0] + 2 * pts[:, 2])}</DataItem></Attribute></Grid></Domain></Xdmf>')
    return pts


def test_polyhedra_of_a_mixed_topology_are_split(tmp_path):
    """The polyhedron is split into pieces that fill its volume and carry its cell value;
    point values at the added centres are means."""
    import test_cgns as C

    path = tmp_path / "poly.xdmf"
    pts = write_polyhedral_xdmf(path)
    mesh = pbvr.read(path)
    vol = C._volumes(mesh)
    assert np.all(vol > 0), vol
    d = mesh.cell_data["d"]
    np.testing.assert_allclose([vol[d == 4].sum(), vol[d == 9].sum()], [1.0, 1.0], rtol=1e-12)
    assert (d == 9).sum() >= 7 and mesh.metadata["split_cells"][0] == 1
    np.testing.assert_allclose(mesh.point_data["x"], mesh.points[:, 0] + 2 * mesh.points[:, 2])
    assert mesh.n_points == len(pts) + mesh.metadata["centre_points"]
    np.testing.assert_array_equal(np.unique(mesh.original_cells), [0, 1])


def test_dolfinx_meshtags_are_the_mesh_cells_tags(tmp_path):
    """dolfinx's write_mesh then write_meshtags: a second grid on the mesh's geometry whose
    topology is the mesh's cells again (another order) with a cell attribute: one mesh, the
    tags on the right cells; tags of some cells only are not read (no cell drawn twice)."""
    path = tmp_path / "tags.xdmf"
    points, tets = write_dolfinx(path)
    rng = np.random.default_rng(2)
    order = rng.permutation(len(tets))
    h5 = path.with_suffix(".h5")
    with h5py.File(h5, "a") as f:
        f["MeshTags/cell_tags/topology"] = tets[order][:, [1, 0, 2, 3]]  # (any node order)
        f["MeshTags/cell_tags/Values"] = (order % 5).astype(np.int32)
        f["MeshTags/some/topology"] = tets[order[:10]]
        f["MeshTags/some/Values"] = np.arange(10, dtype=np.int32)
    text = path.read_text()
    include = ('<xi:include xpointer="xpointer(/Xdmf/Domain/Grid[@Name=\'mesh\']/Geometry)" />')

    def tags(name, n):
        return (f'<Grid Name="{name}" GridType="Uniform"><Topology TopologyType="Tetrahedron" '
                f'NumberOfElements="{n}" NodesPerElement="4"><DataItem Dimensions="{n} 4" '
                f'NumberType="Int" Format="HDF">{h5.name}:/MeshTags/{name}/topology</DataItem>'
                f'</Topology>{include}<Attribute Name="{name}" AttributeType="Scalar" '
                f'Center="Cell"><DataItem Dimensions="{n}" NumberType="Int" Format="HDF">'
                f'{h5.name}:/MeshTags/{name}/Values</DataItem></Attribute></Grid>')

    # Without the functions' collections: the mesh and its tags.
    head, tail = text.split('<Grid Name="u"')[0], "</Domain></Xdmf>\n"
    path.write_text(head + tags("cell_tags", len(tets)) + tags("some", 10) + tail)
    mesh = pbvr.read(path)
    assert mesh.cell_type_counts() == {"TETRA": len(tets)}
    expected = np.empty(len(tets), np.int64)
    expected[order] = order % 5
    np.testing.assert_array_equal(mesh.cell_data["cell_tags"], expected)
    blocks = {b["name"]: b for b in mesh.metadata["blocks"]}
    assert blocks["cell_tags"]["read"] is False and "grid 'mesh'" in blocks["cell_tags"]["why"]
    assert blocks["some"]["why"] == "tags of some cells of grid 'mesh'"


def test_a_spatial_collection_of_temporal_ones(tmp_path):
    """One temporal collection per partition inside a spatial collection: a step is the
    partitions at its time joined (not every step of every partition at once)."""
    path = tmp_path / "parts.xdmf"
    points, tets = box_tetrahedra(1)
    h5 = path.with_suffix(".h5")
    parts = []
    with h5py.File(h5, "w") as f:
        for r in range(2):
            f[f"p{r}/xyz"] = points + [2.0 * r, 0, 0]
            f[f"p{r}/cells"] = tets
            steps = []
            for k, t in enumerate(TIMES):
                f[f"p{r}/u{k}"] = u_field(points + [2.0 * r, 0, 0], t)
                steps.append(
                    f'<Grid Name="r{r}s{k}"><Time Value="{t}"/><Topology TopologyType="Tetrahedron"'
                    f' NumberOfElements="{len(tets)}"><DataItem Dimensions="{len(tets)} 4" '
                    f'NumberType="Int" Precision="8" Format="HDF">{h5.name}:/p{r}/cells'
                    f'</DataItem></Topology><Geometry GeometryType="XYZ">'
                    f'<DataItem Dimensions="{len(points)} 3" Precision="8" Format="HDF">{h5.name}:/p{r}/xyz</DataItem></Geometry>'
                    f'<Attribute Name="u" Center="Node"><DataItem Dimensions="{len(points)}" '
                    f'Precision="8" Format="HDF">{h5.name}:/p{r}/u{k}</DataItem></Attribute></Grid>')
            parts.append(f'<Grid Name="rank{r}" GridType="Collection" CollectionType="Temporal">'
                         f'{"".join(steps)}</Grid>')
    path.write_text(f'<?xml version="1.0"?><Xdmf Version="3.0"><Domain><Grid Name="all" '
                    f'GridType="Collection" CollectionType="Spatial">{"".join(parts)}</Grid>'
                    f'</Domain></Xdmf>')
    assert pbvr.io.time_steps(path) == TIMES
    for k, t in enumerate(TIMES):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", pbvr.PbvrWarning)
            mesh = pbvr.read(path, time_step=k)
        assert mesh.n_cells == 2 * len(tets)
        np.testing.assert_allclose(mesh.point_data["u"], u_field(mesh.points, t), atol=1e-12)
