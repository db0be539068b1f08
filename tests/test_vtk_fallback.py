"""Meshes from VTK objects (Mesh.from_vtk) and files read through VTK (pbvr.io.read's fallback
for extensions pbvr does not read itself). VTK is optional: the tests that need it skip."""

from __future__ import annotations

import sys

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.errors import FormatError
from pbvr.mesh import CellType


def _vtk():
    return pytest.importorskip("vtk", reason="VTK is not installed (pip install pbvr[vtk])")


def _points(vtk, coords):
    pts = vtk.vtkPoints()
    for c in coords:
        pts.InsertNextPoint(*map(float, c))
    return pts


def _array(vtk, name, values, components=1):
    arr = vtk.vtkDoubleArray()
    arr.SetName(name)
    arr.SetNumberOfComponents(components)
    for v in np.asarray(values, float).reshape(-1, components):
        arr.InsertNextTuple(list(v))
    return arr


CUBE = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
#: The cube's faces, counter-clockwise seen from outside (points x + 2y + 4z).
CUBE_FACES = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2],
              [1, 3, 7, 5]]


def volume(mesh):
    total = 0.0
    for c in range(mesh.n_cells):
        nodes = mesh.connectivity[mesh.offsets[c]:mesh.offsets[c + 1]]
        x = mesh.points[nodes]
        tet = lambda a, b, c_, d: np.dot(b - a, np.cross(c_ - a, d - a)) / 6  # noqa: E731
        t = mesh.cell_types[c]
        if t == CellType.TETRA:
            total += tet(*x)
        elif t == CellType.PYRAMID:
            total += tet(x[0], x[1], x[2], x[4]) + tet(x[0], x[2], x[3], x[4])
        elif t == CellType.HEXAHEDRON:
            for a, b, c_, d in ((0, 1, 3, 4), (1, 2, 3, 6), (1, 3, 4, 6), (3, 4, 6, 7),
                                (1, 4, 5, 6)):
                total += tet(x[a], x[b], x[c_], x[d])
    return total


def mixed_grid(vtk):
    """Cells: a hexahedron (the unit cube), a voxel (the cube moved by x + 2), a triangle,
    a tetrahedron (x + 4) and a polyhedron (the cube moved by x + 6, its 6 faces)."""
    coords = np.vstack([CUBE, CUBE + [2, 0, 0], CUBE + [4, 0, 0], CUBE + [6, 0, 0]])
    ug = vtk.vtkUnstructuredGrid()
    ug.SetPoints(_points(vtk, coords))
    hex_order = [0, 1, 3, 2, 4, 5, 7, 6]
    ug.InsertNextCell(vtk.VTK_HEXAHEDRON, 8, hex_order)
    ug.InsertNextCell(vtk.VTK_VOXEL, 8, list(range(8, 16)))
    ug.InsertNextCell(vtk.VTK_TRIANGLE, 3, [0, 1, 2])
    ug.InsertNextCell(vtk.VTK_TETRA, 4, [16, 17, 18, 20])
    faces = vtk.vtkIdList()
    faces.InsertNextId(6)
    for f in CUBE_FACES:
        faces.InsertNextId(4)
        for p in f:
            faces.InsertNextId(24 + p)
    ug.InsertNextCell(vtk.VTK_POLYHEDRON, faces)
    ug.GetPointData().AddArray(_array(vtk, "x", coords[:, 0]))
    ug.GetCellData().AddArray(_array(vtk, "id", np.arange(5) * 10.0))
    ug.GetCellData().AddArray(_array(vtk, "v", np.arange(15.0), 3))
    return ug


def test_unstructured_grid_types_fields_and_polyhedra():
    vtk = _vtk()
    with pytest.warns(pbvr.PbvrWarning, match=r"skipped 1 cells .*1 triangle"):
        mesh = pbvr.Mesh.from_vtk(mixed_grid(vtk), "mixed")
    # hexahedron, voxel as hexahedron, tetrahedron, 6 pyramids of the polyhedron
    assert list(mesh.cell_types[:3]) == [CellType.HEXAHEDRON, CellType.HEXAHEDRON,
                                         CellType.TETRA]
    assert list(mesh.cell_types[3:]) == [CellType.PYRAMID] * 6
    assert mesh.skipped == {"triangle": 1}
    assert mesh.metadata["split_cells"] == (1, 6)
    np.testing.assert_array_equal(mesh.original_cells, [0, 1, 3] + [4] * 6)
    np.testing.assert_allclose(mesh.cell_data["id"], [0, 10, 30] + [40] * 6)
    assert mesh.cell_data["v"].shape == (9, 3)
    np.testing.assert_allclose(mesh.cell_data["v"][2:4], [[9, 10, 11], [12, 13, 14]])
    # The centre point of the polyhedron holds the mean of its points' values.
    np.testing.assert_allclose(mesh.point_data["x"][-1], 6.5)
    np.testing.assert_allclose(mesh.points[-1], [6.5, 0.5, 0.5])
    # Every piece has a positive volume: the cube, the voxel, the tetrahedron, the cube.
    assert volume(mesh) == pytest.approx(1 + 1 + 1 / 6 + 1)
    for c in range(mesh.n_cells):
        one = pbvr.Mesh(mesh.points, mesh.cell_types[c:c + 1],
                        np.array([0, mesh.offsets[c + 1] - mesh.offsets[c]]),
                        mesh.connectivity[mesh.offsets[c]:mesh.offsets[c + 1]])
        assert volume(one) > 0


def image(vtk, dims=(4, 3, 3)):
    img = vtk.vtkImageData()
    img.SetDimensions(*dims)
    img.SetOrigin(1.0, -1.0, 0.5)
    img.SetSpacing(0.5, 1.0, 0.25)
    n = int(np.prod(dims))
    pts = np.array([img.GetPoint(i) for i in range(n)])
    img.GetPointData().AddArray(_array(vtk, "f", pts[:, 0] + 2 * pts[:, 1] * pts[:, 2]))
    return img, pts


def test_image_structured_and_rectilinear_grids_agree():
    vtk = _vtk()
    img, pts = image(vtk)
    sg = vtk.vtkStructuredGrid()
    sg.SetDimensions(4, 3, 3)
    sg.SetPoints(_points(vtk, pts))
    sg.GetPointData().AddArray(img.GetPointData().GetArray("f"))
    rg = vtk.vtkRectilinearGrid()
    rg.SetDimensions(4, 3, 3)
    for axis, values in zip("XYZ", (np.unique(pts[:, 0]), np.unique(pts[:, 1]),
                                     np.unique(pts[:, 2]))):
        getattr(rg, f"Set{axis}Coordinates")(_array(vtk, axis, values))
    rg.GetPointData().AddArray(img.GetPointData().GetArray("f"))
    meshes = [pbvr.Mesh.from_vtk(g) for g in (img, sg, rg)]
    for m in meshes:
        assert m.n_cells == 3 * 2 * 2 and set(m.cell_types) == {CellType.HEXAHEDRON}
        assert volume(m) == pytest.approx(1.5 * 2 * 0.5)
        corners = m.points[m.connectivity].reshape(-1, 8, 3)
        np.testing.assert_allclose(corners, meshes[0].points[meshes[0].connectivity]
                                   .reshape(-1, 8, 3))
        np.testing.assert_allclose(m.point_data["f"][m.connectivity],
                                   meshes[0].point_data["f"][meshes[0].connectivity])


def test_multiblock_leaves_appended():
    vtk = _vtk()
    mb = vtk.vtkMultiBlockDataSet()
    mb.SetBlock(0, image(vtk)[0])
    mb.SetBlock(1, image(vtk, (2, 2, 2))[0])
    mesh = pbvr.Mesh.from_vtk(mb)
    assert mesh.n_cells == 12 + 1


def write_xml(vtk, writer_class, data, path):
    w = getattr(vtk, writer_class)()
    w.SetFileName(str(path))
    w.SetInputData(data)
    assert w.Write() == 1
    return path


def test_vti_read_through_vtk_renders_like_the_vts(tmp_path, capfd):
    vtk = _vtk()
    img, pts = image(vtk, (6, 5, 4))
    vti = write_xml(vtk, "vtkXMLImageDataWriter", img, tmp_path / "grid.vti")
    sg = vtk.vtkStructuredGrid()
    sg.SetDimensions(6, 5, 4)
    sg.SetPoints(_points(vtk, pts))
    sg.GetPointData().AddArray(img.GetPointData().GetArray("f"))
    vts = write_xml(vtk, "vtkXMLStructuredGridWriter", sg, tmp_path / "grid.vts")
    a, b = pbvr.io.read(vti), pbvr.io.read(vts)  # .vts: pbvr's own reader
    assert a.n_cells == b.n_cells == 60 and a.metadata["format"] == "VTK XML image data"
    np.testing.assert_allclose(a.points[a.connectivity], b.points[b.connectivity])
    np.testing.assert_allclose(a.point_data["f"][a.connectivity],
                               b.point_data["f"][b.connectivity])
    out = {}
    for path in (vti, vts):
        png = tmp_path / f"{path.suffix[1:]}.png"
        assert main(["render", str(path), "--size", "40x32", "--repetitions", "2", "-q",
                     "-o", str(png)]) == 0
        out[path.suffix] = png.read_bytes()
    assert out[".vti"] == out[".vts"]
    rect = vtk.vtkRectilinearGrid()
    rect.SetDimensions(2, 2, 3)
    rect.SetXCoordinates(_array(vtk, "x", [0, 1]))
    rect.SetYCoordinates(_array(vtk, "y", [0, 2]))
    rect.SetZCoordinates(_array(vtk, "z", [0, 1, 3]))
    vtr = write_xml(vtk, "vtkXMLRectilinearGridWriter", rect, tmp_path / "r.vtr")
    assert volume(pbvr.io.read(vtr)) == pytest.approx(6)


def test_bad_vtk_files(tmp_path, capfd):
    _vtk()
    bad = tmp_path / "bad.vti"
    bad.write_text("<VTKFile type='ImageData'> not a grid")
    assert main(["info", str(bad)]) != 0
    err = capfd.readouterr().err
    assert str(bad) in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    with pytest.raises(FormatError, match="no such file"):
        pbvr.io.read(tmp_path / "missing.case")
    with pytest.raises(FormatError, match="not a VTK dataset"):
        pbvr.Mesh.from_vtk(object())


def test_surfaces_are_not_read(tmp_path):
    path = tmp_path / "s.vtp"
    path.write_text("<VTKFile/>")
    with pytest.raises(FormatError, match=r"s\.vtp: \.vtp holds surfaces, not volume cells"):
        pbvr.io.read(path)


def test_without_vtk_one_line_naming_pip(tmp_path, monkeypatch, capfd):
    for name in ("vtk", "vtkmodules", "vtkmodules.util"):
        monkeypatch.setitem(sys.modules, name, None)  # import fails as without VTK
    path = tmp_path / "x.case"
    path.write_text("FORMAT\ntype: ensight gold\n")
    with pytest.raises(FormatError, match=r"x\.case: reading EnSight Gold case files needs VTK "
                                          r"\(pip install vtk"):
        pbvr.io.read(path)
    with pytest.raises(FormatError, match=r"from_vtk needs VTK \(pip install vtk"):
        pbvr.Mesh.from_vtk(object())
    (tmp_path / "y.cas").write_bytes(b"(0 \"fluent\")")
    assert main(["info", str(tmp_path / "y.cas")]) != 0
    err = capfd.readouterr().err
    assert "pip install vtk" in err and len(err.strip().splitlines()) == 1


def test_ensight_case_through_vtk(tmp_path):
    vtk = _vtk()
    ug = vtk.vtkUnstructuredGrid()
    ug.SetPoints(_points(vtk, np.vstack([CUBE, [[0, 0, 2]]])))
    ug.InsertNextCell(vtk.VTK_HEXAHEDRON, 8, [0, 1, 3, 2, 4, 5, 7, 6])
    ug.InsertNextCell(vtk.VTK_TETRA, 4, [4, 5, 6, 8])
    ug.GetPointData().AddArray(_array(vtk, "f", np.arange(9) * 0.5))
    ids = vtk.vtkIntArray()
    ids.SetName("BlockId")  # the part each cell goes to
    for _ in range(2):
        ids.InsertNextValue(1)
    ug.GetCellData().AddArray(ids)
    w = vtk.vtkEnSightWriter()
    w.SetPath(str(tmp_path))
    w.SetBaseName("grid")
    w.SetInputData(ug)
    w.Write()
    w.WriteCaseFile(1)
    (case,) = tmp_path.glob("*.case")
    mesh = pbvr.io.read(case)
    assert mesh.metadata["format"] == "EnSight Gold case"
    assert sorted(mesh.cell_types) == [CellType.TETRA, CellType.HEXAHEDRON]
    assert volume(mesh) == pytest.approx(1 + 1 / 6)
    (name,) = mesh.point_data  # EnSight's writer names it f_n
    np.testing.assert_allclose(np.sort(mesh.point_data[name]), np.arange(9) * 0.5)


def write_fluent_two_hexahedra(path):
    """An ASCII Fluent case (``.cas``) of two unit hexahedra side by side in x (cell zone
    ``fluid``; face zones ``default-interior`` and ``walls``) and its data file (``.dat``) with
    the pressure 10 and 30 in the cells, written after the Fluent file format: node (10),
    cell (12) and face (13) sections in hexadecimal, each face's nodes followed by its two
    cells (c0 on the side its nodes turn counter-clockwise around; 0 outside)."""
    pts = [(x, y, z) for z in (0, 1) for y in (0, 1) for x in (0, 1, 2)]
    nid = {p: i + 1 for i, p in enumerate(pts)}
    centre = {1: np.array([0.5, 0.5, 0.5]), 2: np.array([1.5, 0.5, 0.5])}

    def face(quad, c0, c1):
        q = np.array(quad, float)
        n = np.cross(q[1] - q[0], q[2] - q[0])
        if np.dot(n, q.mean(axis=0) - centre[c0]) > 0:  # the nodes turn around c0's side
            quad = quad[::-1]
        return " ".join(f"{v:x}" for v in [nid[p] for p in quad] + [c0, c1])

    walls = []
    for c, (x0, x1) in ((1, (0, 1)), (2, (1, 2))):
        x = x0 if c == 1 else x1
        walls += [face([(x, 0, 0), (x, 1, 0), (x, 1, 1), (x, 0, 1)], c, 0),
                  face([(x0, 0, 0), (x1, 0, 0), (x1, 0, 1), (x0, 0, 1)], c, 0),
                  face([(x0, 1, 0), (x1, 1, 0), (x1, 1, 1), (x0, 1, 1)], c, 0),
                  face([(x0, 0, 0), (x1, 0, 0), (x1, 1, 0), (x0, 1, 0)], c, 0),
                  face([(x0, 0, 1), (x1, 0, 1), (x1, 1, 1), (x0, 1, 1)], c, 0)]
    n, nf = len(pts), 1 + len(walls)
    lines = ['(0 "two hexahedra")', "(2 3)", f"(10 (0 1 {n:x} 0 3))", "(12 (0 1 2 0))",
             f"(13 (0 1 {nf:x} 0))", f"(10 (1 1 {n:x} 1 3)(",
             *[f"{x} {y} {z}" for x, y, z in pts], "))", "(12 (2 1 2 1 4))",
             "(13 (3 1 1 2 4)(", face([(1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1)], 1, 2), "))",
             f"(13 (4 2 {nf:x} 3 4)(", *walls, "))",
             "(45 (2 fluid fluid)())", "(45 (3 interior default-interior)())",
             "(45 (4 wall walls)())"]
    path.write_text("\n".join(lines) + "\n")
    path.with_suffix(".dat").write_text('(0 "data")\n(300 (1 2 1 0 0 1 2)(\n10.0\n30.0\n))\n')


def test_fluent_case_through_vtk(tmp_path, capfd):
    """A Fluent case read by VTK's vtkFLUENTReader: its cell zone's cells once (the reader's
    blocks of face zones, which repeat the cells beside their faces, left out), the data
    file's pressure as a cell field, the zones listed by pbvr info."""
    _vtk()
    path = tmp_path / "two.cas"
    write_fluent_two_hexahedra(path)
    mesh = pbvr.read(path)
    assert mesh.cell_type_counts() == {"HEXAHEDRON": 2} and mesh.n_points == 12
    centres = np.array([mesh.points[mesh.connectivity[mesh.offsets[c]:mesh.offsets[c + 1]]].mean(axis=0)
                        for c in range(2)])
    pressure = np.asarray(mesh.cell_data["PRESSURE"])
    np.testing.assert_array_equal(pressure[np.argsort(centres[:, 0])], [10.0, 30.0])
    assert mesh.metadata["format"] == "Fluent case"
    zones = {z["name"]: z for z in mesh.metadata["zones"]}
    assert zones["fluid"]["cells"] == 2 and zones["walls"]["read"] is False
    assert main(["info", str(path)]) == 0
    out = capfd.readouterr().out
    assert "cells: 2" in out and "walls: wall, 0 cells (not read: a face zone)" in out
    assert "0 inverted" in out  # the faces' orientation gave VTK cells of positive volume
