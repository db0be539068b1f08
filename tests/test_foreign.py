"""PyVista, VTK and meshio meshes wherever a mesh goes (pbvr.sample, pbvr.read, pbvr.show)
and particles back to PyVista (pbvr.to_pyvista), with real objects of those libraries: a
converted mesh samples the very particles of the same mesh built by pbvr."""

import numpy as np
import pytest

import pbvr
from pbvr import foreign
from pbvr.errors import OptionError
from pbvr.io.structured import structured_hexahedra

from conftest import BOX_DIMS, build_box_mesh

pv = pytest.importorskip("pyvista", reason="pyvista (make test installs it)")

KW = dict(repetitions=2, size=(48, 40), seed=3)


def hexahedra():
    return np.asarray(structured_hexahedra(*BOX_DIMS), dtype=np.int64).reshape(-1, 8)


def pyvista_grid(mesh):
    grid = pv.UnstructuredGrid({pv.CellType.HEXAHEDRON: hexahedra()}, mesh.points)
    grid.point_data["f"] = mesh.point_data["f"]
    return grid


def same_particles(a, b):
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.scalars, b.scalars)
    np.testing.assert_array_equal(a.member_offsets, b.member_offsets)


@pytest.fixture
def box():
    return build_box_mesh()


def test_a_pyvista_grid_samples_like_the_mesh(box):
    grid = pyvista_grid(box)
    assert foreign.kind(grid) == "pyvista"
    same_particles(pbvr.sample(grid, "f", **KW), pbvr.sample(box, "f", **KW))


def test_a_vtk_dataset_samples_like_the_mesh(box):
    vtk = pytest.importorskip("vtk")
    raw = vtk.vtkUnstructuredGrid()
    raw.DeepCopy(pyvista_grid(box))
    assert type(raw).__module__.startswith("vtkmodules") and foreign.kind(raw) == "vtk"
    same_particles(pbvr.sample(raw, "f", **KW), pbvr.sample(box, "f", **KW))


def test_a_meshio_mesh_samples_like_the_mesh(box):
    import meshio

    m = meshio.Mesh(box.points, [("hexahedron", hexahedra())], point_data={"f": box.point_data["f"]})
    assert foreign.kind(m) == "meshio"
    same_particles(pbvr.sample(m, "f", **KW), pbvr.sample(box, "f", **KW))


def test_read_takes_an_object_and_refuses_file_options(box):
    grid = pyvista_grid(box)
    mesh = pbvr.read(grid)
    assert isinstance(mesh, pbvr.Mesh) and mesh.n_cells == box.n_cells
    assert mesh.source == "<pyvista UnstructuredGrid>"
    np.testing.assert_array_equal(mesh.point_data["f"], box.point_data["f"])
    with pytest.raises(OptionError, match="in memory"):
        pbvr.read(grid, tetrahedra=True)
    assert foreign.as_mesh(box) is box and foreign.kind(np.zeros(3)) is None


def test_anything_else_is_refused_with_a_hint():
    with pytest.raises(OptionError, match="PyVista, VTK and meshio"):
        pbvr.sample(object())


def test_show_converts_before_the_viewer(box, monkeypatch):
    viewer = pytest.importorskip("pbvr.viewer", reason="the viewer (pbvr[view])")
    seen = {}
    monkeypatch.setattr(viewer, "show", lambda source, field, **kw: seen.setdefault("s", source))
    pbvr.show(pyvista_grid(box), "f")
    assert isinstance(seen["s"], pbvr.Mesh) and seen["s"].n_cells == box.n_cells


def test_to_pyvista_keeps_scalars_normals_and_members(box, tmp_path):
    particles = pbvr.sample(box, "f", **KW)
    poly = pbvr.to_pyvista(particles)
    assert isinstance(poly, pv.PolyData) and poly.n_points == len(particles)
    assert poly.n_cells == len(particles)  # one vertex a particle
    np.testing.assert_array_equal(poly.points, particles.positions)
    np.testing.assert_array_equal(poly.point_data["scalar"], particles.scalars)
    members = np.asarray(poly.point_data["member"])
    np.testing.assert_array_equal(np.bincount(members), np.diff(particles.member_offsets))
    normals = np.asarray(poly.point_data["normals"])
    lengths = np.linalg.norm(normals, axis=1)
    assert np.all((np.abs(lengths - 1) < 1e-5) | (lengths == 0)) and lengths.max() > 0
    assert poly.active_scalars_name == "scalar"
    # PyVista's own file keeps every column.
    path = tmp_path / "particles.vtp"
    poly.save(path)
    back = pv.read(path)
    for name in ("scalar", "normals", "member"):
        np.testing.assert_array_equal(back.point_data[name], poly.point_data[name])
    with pytest.raises(OptionError, match="ParticleSet"):
        pbvr.to_pyvista(box)


def test_to_pyvista_carries_a_colour_field(box):
    particles = pbvr.sample(box, "f", colour_field="v:x", **KW)
    poly = pbvr.to_pyvista(particles)
    np.testing.assert_array_equal(poly.point_data["colour"], particles.colour_scalars)
