"""Meshes from PyVista datasets built here (pbvr.io.from_pyvista and Mesh.from_vtk): an
UnstructuredGrid of several cell types, a StructuredGrid, their fields and a render.
PyVista is a test dependency (optional for users); the tests skip without it."""

from __future__ import annotations

import numpy as np
import pytest

import pbvr
from pbvr.mesh import CellType
from test_vtk_fallback import volume

pv = pytest.importorskip("pyvista", reason="pyvista is not installed (pip install pyvista)")


def unstructured():
    """A hexahedron (the unit cube), a wedge, a pyramid and a tetrahedron beside it, a voxel
    (the cube moved by z + 2), and a quad (not a volume)."""
    cube = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                     [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    # VTK's wedge: the triangle (0, 1, 2) faces out of the cell (clockwise seen from (3, 4, 5)).
    wedge = np.array([[2, 0, 0], [2, 1, 0], [3, 0, 0], [2, 0, 1], [2, 1, 1], [3, 0, 1]], float)
    pyramid = np.array([[4, 0, 0], [5, 0, 0], [5, 1, 0], [4, 1, 0], [4.5, 0.5, 1]], float)
    tet = np.array([[6, 0, 0], [7, 0, 0], [6, 1, 0], [6, 0, 1]], float)
    voxel = cube[[0, 1, 3, 2, 4, 5, 7, 6]] + [0, 0, 2]
    points = np.vstack([cube, wedge, pyramid, tet, voxel])
    starts = np.cumsum([0, 8, 6, 5, 4])
    cells = np.concatenate([
        [8, *range(0, 8)], [6, *range(8, 14)], [5, *range(14, 19)], [4, *range(19, 23)],
        [8, *range(23, 31)], [4, 0, 1, 2, 3]])
    types = np.array([pv.CellType.HEXAHEDRON, pv.CellType.WEDGE, pv.CellType.PYRAMID,
                      pv.CellType.TETRA, pv.CellType.VOXEL, pv.CellType.QUAD], np.uint8)
    grid = pv.UnstructuredGrid(cells, types, points)
    grid.point_data["x"] = points[:, 0]
    grid.point_data["v"] = points * [1, 2, 3]
    grid.cell_data["c"] = np.arange(6) * 10.0
    return grid, starts


def test_unstructured_grid():
    grid, _ = unstructured()
    with pytest.warns(pbvr.PbvrWarning, match="skipped 1 cells"):
        mesh = pbvr.io.from_pyvista(grid)
    assert mesh.cell_type_counts() == {"TETRA": 1, "HEXAHEDRON": 2, "WEDGE": 1, "PYRAMID": 1}
    assert list(mesh.cell_types) == [CellType.HEXAHEDRON, CellType.WEDGE, CellType.PYRAMID,
                                     CellType.TETRA, CellType.HEXAHEDRON]
    assert mesh.skipped == {"quad": 1} and mesh.n_points == 31
    np.testing.assert_array_equal(mesh.cell_data["c"], [0, 10, 20, 30, 40])
    np.testing.assert_array_equal(mesh.point_data["x"], grid.points[:, 0])
    assert mesh.point_data["v"].shape == (31, 3)
    # The voxel is a hexahedron in VTK's order: its nodes run around the bottom face.
    nodes = mesh.connectivity[mesh.offsets[4]:mesh.offsets[5]]
    np.testing.assert_array_equal(mesh.points[nodes], grid.points[:8] + [0, 0, 2])
    assert pbvr.api.invalid_cells(mesh) == {"degenerate": 0, "inverted": 0}
    lo, hi = mesh.bounds()
    np.testing.assert_array_equal(lo, [0, 0, 0])
    np.testing.assert_array_equal(hi, [7, 1, 3])
    with pytest.warns(pbvr.PbvrWarning):
        same = pbvr.Mesh.from_vtk(grid)
    np.testing.assert_array_equal(same.connectivity, mesh.connectivity)


def test_structured_grid_renders(tmp_path):
    x, y, z = np.meshgrid(np.linspace(0, 2, 5), np.linspace(0, 1, 4), np.linspace(0, 1, 3),
                          indexing="ij")
    grid = pv.StructuredGrid(x + 0.3 * z, y, z)  # sheared
    grid.point_data["f"] = (grid.points ** 2).sum(axis=1)
    grid.cell_data["g"] = np.arange(grid.n_cells, dtype=float)
    mesh = pbvr.io.from_pyvista(grid)
    assert mesh.cell_type_counts() == {"HEXAHEDRON": 4 * 3 * 2} and mesh.n_points == 60
    np.testing.assert_allclose(mesh.point_data["f"], (mesh.points ** 2).sum(axis=1))
    np.testing.assert_array_equal(np.sort(mesh.cell_data["g"]), np.arange(24.0))
    assert pbvr.api.invalid_cells(mesh) == {"degenerate": 0, "inverted": 0}
    lo, hi = mesh.bounds()
    np.testing.assert_allclose(lo, [0, 0, 0])
    np.testing.assert_allclose(hi, [2.3, 1, 1])
    # The cells fill the sheared box: volume 2 x 1 x 1.
    assert volume(mesh) == pytest.approx(2.0)
    particles = pbvr.sample(mesh, "f", repetitions=2, seed=1)
    image = pbvr.render(particles, size=(32, 24))
    assert np.asarray(image).shape[:2] == (24, 32) and np.asarray(image).max() > 0
