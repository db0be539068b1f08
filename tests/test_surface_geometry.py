"""Surfaces from the mesh (boundary, side sets, isosurfaces, plane sections) and from files,
against analytic areas."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import pbvr
from pbvr import surfaces
from pbvr.errors import FieldError, FormatError, OptionError

from shared_data import DATA  # noqa: E402 (the shared datasets)
BUNDLED = Path(pbvr.__file__).resolve().parent / "data" / "bluntfin" / "bluntfinxyz.bin"


def area(s: surfaces.Surface) -> float:
    p = s.positions[s.triangles.astype(np.int64)]
    return float(0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())


def enclosed_volume(s: surfaces.Surface) -> float:
    p = s.positions[s.triangles.astype(np.int64)]
    return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)


def open_edges(s: surfaces.Surface) -> int:
    """Edges (vertices merged by identical coordinates) not used by exactly two triangles."""
    _, merged = np.unique(s.positions, axis=0, return_inverse=True)
    t = merged.reshape(-1)[s.triangles.astype(np.int64)]
    t = t[(t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])]
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return int((counts != 2).sum())


def box(n=(2, 2, 2), size=(1.0, 2.0, 3.0), tets=False, extra=None) -> pbvr.Mesh:
    """A box of hexahedra (or their 6-tetrahedron split) with the point fields ``f`` and ``z``,
    the cell field ``id`` and ``extra(points, cells)`` -> (point fields, cell fields)."""
    axes = [np.linspace(0, s, k + 1) for s, k in zip(size, n)]
    z, y, x = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    points = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    nx, ny = n[0] + 1, n[1] + 1
    hexes = []
    for k in range(n[2]):
        for j in range(n[1]):
            for i in range(n[0]):
                a = i + nx * (j + ny * k)
                hexes.append([a, a + 1, a + 1 + nx, a + nx, a + nx * ny, a + 1 + nx * ny,
                              a + 1 + nx + nx * ny, a + nx + nx * ny])
    hexes = np.array(hexes)
    if tets:
        split = np.array([[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6],
                          [0, 5, 1, 6]])
        blocks = [(pbvr.CellType.TETRA, hexes[:, split].reshape(-1, 4))]
    else:
        blocks = [(pbvr.CellType.HEXAHEDRON, hexes)]
    f = points[:, 0] + 0.5 * points[:, 1]
    cells = sum(len(b[1]) for b in blocks)
    more_points, more_cells = extra(points, cells) if extra else ({}, {})
    return pbvr.Mesh.from_blocks(points, blocks,
                                 point_data={"f": f, "z": points[:, 2], **more_points},
                                 cell_data={"id": np.arange(cells, dtype=float), **more_cells})


@pytest.mark.parametrize("tets", [False, True])
def test_boundary_of_a_grid_is_its_outer_faces(tets):
    m = box(tets=tets)
    s = surfaces.boundary(m, "z")
    assert s.name == "boundary" and s.colour is None
    assert area(s) == pytest.approx(22.0, abs=1e-11)
    assert enclosed_volume(s) == pytest.approx(6.0, abs=1e-11)
    assert open_edges(s) == 0
    # Outward normals: away from the box's centre, and the scalars are z.
    n = s.normals.astype(float)
    assert np.all(np.einsum("ij,ij->i", n, s.positions - [0.5, 1.0, 1.5]) > 0)
    np.testing.assert_allclose(s.scalars, s.positions[:, 2], atol=1e-6)
    info = surfaces.surfaces_of(m)
    assert info["boundary_faces"] == (48 if tets else 24)
    assert info["boundary_triangles"] == s.n_triangles
    plain = surfaces.boundary(m)
    assert plain.scalars is None and plain.colour == (1.0, 1.0, 1.0)


def test_subdivisions():
    m = box()
    assert surfaces.boundary(m, subdivisions=1).n_triangles == 48
    assert surfaces.boundary(m, subdivisions=3).n_triangles == 24 * 18
    for bad in (0, 65, 1.5, True):
        with pytest.raises(OptionError):
            surfaces.boundary(m, subdivisions=bad)


def test_side_sets_are_tessellated_faces():
    m = box()
    # Side 5 of a hexahedron is its face z = 0 (nodes 1, 4, 3, 2 in Exodus numbering).
    bottom = np.arange(4)
    m.sets = {"side_sets": {"bottom": (bottom, np.full(4, 5)), "skipped": (np.array([-1]),
                                                                            np.array([1]))}}
    s = surfaces.side_set(m, "bottom", "f")
    assert s.name == "side set bottom"
    assert area(s) == pytest.approx(2.0, abs=1e-12)
    assert np.all(s.positions[:, 2] == 0.0)
    assert np.all(s.normals[:, 2] == -1.0)
    assert surfaces.side_set(m, "skipped").n_triangles == 0
    with pytest.raises(OptionError, match="no side set 'top'"):
        surfaces.side_set(m, "top")
    m.sets["side_sets"]["bad"] = (np.array([0]), np.array([7]))
    with pytest.raises(FormatError, match="side set 'bad'"):
        surfaces.side_set(m, "bad")
    assert surfaces.surfaces_of(m)["side_sets"] == {"bottom": 4, "skipped": 1, "bad": 1}


@pytest.mark.parametrize("tets", [False, True])
def test_isosurface_of_a_linear_field_is_a_plane(tets):
    m = box(n=(4, 3, 3), size=(2.0, 1.0, 1.0), tets=tets)
    s = surfaces.isosurface(m, "f", 1.0)
    assert area(s) == pytest.approx(np.sqrt(1.25), abs=1e-11)
    np.testing.assert_allclose(s.positions[:, 0] + 0.5 * s.positions[:, 1], 1.0, atol=1e-12)
    g = np.array([1.0, 0.5, 0.0]) / np.sqrt(1.25)
    np.testing.assert_allclose(s.normals, np.broadcast_to(g, s.normals.shape), atol=1e-6)
    assert np.all(s.scalars == 1.0)
    with pytest.raises(FieldError, match="cell field"):
        surfaces.isosurface(m, "id", 1.0)


def test_plane_section_of_a_box():
    m = box(n=(4, 3, 3), size=(2.0, 1.0, 1.0))
    s = surfaces.plane_section(m, (1.0, 0.5, 0.5), (1.0, 1.0, 0.0), field="f")
    assert area(s) == pytest.approx(np.sqrt(2.0), abs=1e-11)
    np.testing.assert_allclose(s.scalars, s.positions[:, 0] + 0.5 * s.positions[:, 1], atol=1e-6)
    cut = surfaces.plane_section(m, (0.0, 0.0, 0.5), (0.0, 0.0, 1.0))
    assert area(cut) == pytest.approx(2.0, abs=1e-12) and cut.scalars is None
    with pytest.raises(OptionError):
        surfaces.plane_section(m, (0, 0, 0), (0, 0, 0))
    with pytest.raises(OptionError):
        surfaces.plane_section(m, (0, 0), (0, 0, 1))


def test_bundled_blunt_fin_boundary_is_watertight():
    m = pbvr.read(BUNDLED)
    s = surfaces.boundary(m, "density", subdivisions=1)
    assert open_edges(s) == 0
    assert enclosed_volume(s) > 0
    assert s.n_triangles == 2 * surfaces.surfaces_of(m)["boundary_faces"]


@pytest.mark.skipif(not (DATA / "plot3d_bluntfin").is_dir(), reason=f"{DATA} is not here")
def test_shared_blunt_fin_boundary_is_watertight():
    m = pbvr.read(DATA / "plot3d_bluntfin" / "bluntfinxyz.bin")
    s = surfaces.boundary(m)
    assert open_edges(s) == 0
    # Finer tessellations of the bilinear faces enclose nearly the same volume.
    fine = surfaces.boundary(m, subdivisions=4)
    assert open_edges(fine) == 0
    assert enclosed_volume(fine) == pytest.approx(enclosed_volume(s), rel=1e-3)


# --- files ---------------------------------------------------------------------------------

def _square_pyramid():
    """A closed pyramid: a quadrilateral base and four triangles."""
    points = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1.0]], float)
    tris = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    quad = np.array([[0, 3, 2, 1]])
    return points, tris, quad, 1.0 + 2.0 * np.sqrt(1.25)


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".vtk", ".vtu_as_vtp"])
def test_read_surface_files_written_by_meshio(tmp_path, suffix):
    import meshio

    points, tris, quad, expected = _square_pyramid()
    data = {"height": points[:, 2]}
    m = meshio.Mesh(points, [("triangle", tris), ("quad", quad)], point_data=data)
    if suffix == ".vtu_as_vtp":
        path = tmp_path / "s.vtp"
        _write_vtp(path, points, [*tris, *quad], data)
    else:
        path = tmp_path / f"s{suffix}"
        meshio.write(path, m, binary=False) if suffix != ".obj" else meshio.write(path, m)
    s = surfaces.read_surface(path)
    assert s.name == path.name
    assert s.n_triangles == 6
    assert area(s) == pytest.approx(expected, rel=1e-6)
    if suffix == ".obj":  # OBJ has no point data
        assert s.scalars is None
    else:
        np.testing.assert_allclose(s.scalars, points[:, 2], atol=1e-6)
        assert s.colour is None


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # meshio sniffing ASCII STL
def test_read_stl_and_normals(tmp_path):
    import meshio

    points, tris, quad, expected = _square_pyramid()
    tris = np.concatenate([tris, [[0, 3, 2], [0, 2, 1]]])
    path = tmp_path / "s.stl"
    meshio.write(path, meshio.Mesh(points, [("triangle", tris)]))
    s = surfaces.read_surface(path)
    assert area(s) == pytest.approx(expected, rel=1e-6) and s.scalars is None
    # PLY with vertex normals.
    path = tmp_path / "n.ply"
    normals = np.tile([0.0, 0.0, 1.0], (5, 1))
    meshio.write(path, meshio.Mesh(points, [("triangle", tris)],
                                   point_data={"nx": normals[:, 0], "ny": normals[:, 1],
                                               "nz": normals[:, 2], "t": points[:, 0]}),
                 binary=False)
    s = surfaces.read_surface(path)
    np.testing.assert_allclose(s.normals, normals)
    np.testing.assert_allclose(s.scalars, points[:, 0])


def _write_vtp(path, points, polys, data, fmt="ascii"):
    conn = np.concatenate([np.asarray(p) for p in polys])
    offsets = np.cumsum([len(p) for p in polys])

    def arr(name, a, comps=1):
        a = np.asarray(a)
        kind = "Float64" if a.dtype.kind == "f" else "Int64"
        if fmt == "ascii":
            body = " ".join(str(v) for v in a.ravel())
            enc = "ascii"
        else:
            import base64
            raw = np.ascontiguousarray(a, dtype="<f8" if kind == "Float64" else "<i8").tobytes()
            body = base64.b64encode(np.uint32(len(raw)).tobytes() + raw).decode()
            enc = "binary"
        return (f'<DataArray type="{kind}" Name="{name}" NumberOfComponents="{comps}" '
                f'format="{enc}">{body}</DataArray>')

    xml = (f'<?xml version="1.0"?><VTKFile type="PolyData" version="1.0" '
           f'byte_order="LittleEndian" header_type="UInt32"><PolyData>'
           f'<Piece NumberOfPoints="{len(points)}" NumberOfPolys="{len(polys)}">'
           f'<Points>{arr("Points", points, 3)}</Points>'
           f'<Polys>{arr("connectivity", conn)}{arr("offsets", offsets)}</Polys>'
           f'<PointData>{"".join(arr(k, v) for k, v in data.items())}</PointData>'
           f'</Piece></PolyData></VTKFile>')
    Path(path).write_text(xml)


def test_read_vtp_base64_and_field_choice(tmp_path):
    points, tris, quad, expected = _square_pyramid()
    path = tmp_path / "b.vtp"
    _write_vtp(path, points, [*tris, *quad], {"a": points[:, 0], "b": points[:, 1]}, fmt="binary")
    s = surfaces.read_surface(path)
    assert area(s) == pytest.approx(expected, rel=1e-12) and s.scalars is None
    s = surfaces.read_surface(path, field="b")
    np.testing.assert_allclose(s.scalars, points[:, 1])
    with pytest.raises(FieldError, match="no point array 'c'"):
        surfaces.read_surface(path, field="c")


def test_bad_surface_files_are_one_line_errors(tmp_path):
    bad = tmp_path / "bad.vtp"
    bad.write_text("<VTKFile type='PolyData'><PolyData><Piece NumberOfPoints='x'/></PolyData>"
                   "</VTKFile>")
    for path in (bad, tmp_path / "missing.stl", tmp_path / "x.txt"):
        with pytest.raises(FormatError) as e:
            surfaces.read_surface(path)
        assert str(path.name) in str(e.value) and "\n" not in str(e.value)
    garbage = tmp_path / "g.ply"
    garbage.write_bytes(b"ply\nformat nonsense\n\x00\x01")
    with pytest.raises(FormatError, match="g.ply"):
        surfaces.read_surface(garbage)


def test_info_lists_the_surfaces(capsys):
    from pbvr.cli import main

    assert main(["info", str(BUNDLED)]) == 0
    out = capsys.readouterr().out
    assert "surfaces: boundary 6,758 faces (54,064 triangles)" in out


#: Exodus II side numbering (the manual's tables): side k's nodes, 1-based, Exodus order.
EXODUS_SIDES = {
    "HEX8": [[1, 2, 6, 5], [2, 3, 7, 6], [3, 4, 8, 7], [1, 5, 8, 4], [1, 4, 3, 2], [5, 6, 7, 8]],
    "TETRA": [[1, 2, 4], [2, 3, 4], [1, 4, 3], [1, 3, 2]],
    "WEDGE": [[1, 2, 5, 4], [2, 3, 6, 5], [1, 4, 6, 3], [1, 3, 2], [4, 5, 6]],
    "PYRAMID5": [[1, 2, 5], [2, 3, 5], [3, 4, 5], [1, 5, 4], [1, 4, 3, 2]],
}


def test_exodus_side_sets_follow_the_exodus_side_numbering(tmp_path):
    import warnings

    netCDF4 = pytest.importorskip("netCDF4")
    from test_exodus_reader import write_new_layout

    path = tmp_path / "sides.e"
    pts, cells, _, _ = write_new_layout(path)
    first, element = 1, {}
    for name, etype, conn in cells:
        element[etype] = (first, conn[0])  # the block's first element number and its nodes
        first += len(conn)
    checked = 0
    for etype, sides in EXODUS_SIDES.items():
        number, nodes = element[etype]
        for side, corners in enumerate(sides, 1):
            with netCDF4.Dataset(path, "a") as nc:
                nc["elem_ss1"][:] = [number] * 3
                nc["side_ss1"][:] = [side] * 3
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", pbvr.PbvrWarning)
                mesh = pbvr.read(path)
            s = surfaces.side_set(mesh, "wall", subdivisions=1)
            expected = pts[nodes[np.array(corners) - 1]]
            got = np.unique(s.positions, axis=0)
            np.testing.assert_allclose(got, np.unique(expected, axis=0),
                                       err_msg=f"{etype} side {side}")
            # Normals point away from the element's centre.
            centre = pts[nodes].mean(axis=0)
            assert np.all(np.einsum("ij,ij->i", s.normals, s.positions - centre) > 0)
            checked += 1
    assert checked == 6 + 4 + 5 + 5


def _legacy_polydata(path, binary: bool):
    """The square pyramid as legacy VTK POLYDATA: its sides as one triangle strip and a
    triangle, its base a polygon; scalars and normals per point."""
    points, _, _, expected = _square_pyramid()
    # The strip (0, 1, 4, 2) is the triangles (0, 1, 4) and (4, 1, 2) (every second one
    # flipped), wound outward like the rest.
    strip = [0, 1, 4, 2]
    polys = [[2, 3, 4], [3, 0, 4], [0, 3, 2, 1]]
    normals = np.tile([0.0, 0.0, 1.0], (5, 1))
    head = (b"# vtk DataFile Version 3.0\npyramid\n" + (b"BINARY" if binary else b"ASCII")
            + b"\nDATASET POLYDATA\n")

    def block(values, dtype):
        a = np.asarray(values, dtype=dtype)
        if binary:
            return a.astype(a.dtype.newbyteorder(">")).tobytes() + b"\n"
        return (" ".join(str(v) for v in a.ravel()) + "\n").encode()

    body = b"POINTS 5 double\n" + block(points, "f8")
    body += b"TRIANGLE_STRIPS 1 5\n" + block([4] + strip, "i4")
    flat = [v for p in polys for v in [len(p)] + p]
    body += f"POLYGONS {len(polys)} {len(flat)}\n".encode() + block(flat, "i4")
    body += b"POINT_DATA 5\nSCALARS height double 1\nLOOKUP_TABLE default\n" + block(points[:, 2], "f8")
    body += b"NORMALS nrm float\n" + block(normals, "f4")
    Path(path).write_bytes(head + body)
    return points, normals, expected


@pytest.mark.parametrize("binary", [False, True])
def test_read_legacy_vtk_polydata(tmp_path, binary):
    path = tmp_path / "p.vtk"
    points, normals, expected = _legacy_polydata(path, binary)
    s = surfaces.read_surface(path)
    assert s.n_triangles == 6
    assert area(s) == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(s.normals, normals)
    np.testing.assert_allclose(s.scalars, points[:, 2])
    # The strip's triangles keep one winding: the closed surface encloses the pyramid
    # (measured from a point inside, so that every triangle counts).
    inside = surfaces.Surface(s.positions - [0.5, 0.5, 0.3], s.triangles)
    assert enclosed_volume(inside) == pytest.approx(1.0 / 3.0, rel=1e-12)
    assert open_edges(s) == 0
    path.write_bytes(path.read_bytes().replace(b"POLYGONS 3", b"POLYGONS 4"))
    with pytest.raises(FormatError, match="p.vtk"):
        surfaces.read_surface(path)


def test_read_vtp_normals_attribute(tmp_path):
    points, tris, quad, expected = _square_pyramid()
    path = tmp_path / "n.vtp"
    _write_vtp(path, points, [*tris, *quad], {"h": points[:, 2]})
    text = path.read_text()
    n = " ".join(["0 0 1"] * 5)
    text = text.replace("<PointData>", f'<PointData Normals="dir"><DataArray type="Float32" '
                        f'Name="dir" NumberOfComponents="3" format="ascii">{n}</DataArray>')
    path.write_text(text)
    s = surfaces.read_surface(path)
    np.testing.assert_allclose(s.normals, np.tile([0, 0, 1.0], (5, 1)))
    np.testing.assert_allclose(s.scalars, points[:, 2])


@pytest.mark.parametrize("name", ["spx/spx.inp", "cylinder_quadratic_tets/CylinderQuadratic.vtk",
                                  "can_crush/can.vtu"])
def test_shared_mesh_boundaries_are_watertight(name):
    import warnings

    if not (DATA / name).is_file():
        pytest.skip(f"{DATA / name} is not here")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        m = pbvr.read(DATA / name)
    s = surfaces.boundary(m)
    assert open_edges(s) == 0
    assert s.n_triangles == surfaces.surfaces_of(m)["boundary_triangles"]


@pytest.mark.parametrize("tets", [False, True])
def test_an_isosurface_coloured_by_a_second_field_carries_its_values(tets):
    """``colour_field``: each vertex's scalar is the colour field at the vertex (a linear point
    field, exact in every cell of the box), while the surface stays the opacity field's."""
    def extra(p, cells):
        return {"g": 2.0 * p[:, 0] - p[:, 1] + 3.0 * p[:, 2]}, {"c": np.arange(cells) + 7.0}

    m = box(n=(4, 3, 3), size=(2.0, 1.0, 1.0), tets=tets, extra=extra)
    plain = surfaces.isosurface(m, "f", 1.0)
    s = surfaces.isosurface(m, "f", 1.0, colour_field="g")
    np.testing.assert_array_equal(s.positions, plain.positions)
    np.testing.assert_array_equal(s.triangles, plain.triangles)
    x = s.positions.astype(np.float64)
    np.testing.assert_allclose(s.scalars, 2.0 * x[:, 0] - x[:, 1] + 3.0 * x[:, 2], atol=1e-5)
    assert np.ptp(s.scalars) > 1.0
    # A cell field colours each vertex with its cell's value.
    c = surfaces.isosurface(m, "f", 1.0, colour_field="c")
    values = np.unique(c.scalars)
    assert values.size > 1 and np.all(values == np.round(values)) and values.min() >= 7.0
