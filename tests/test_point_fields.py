"""Cell fields interpolated to the points (vtkCellDataToPointData's rule: each point the plain
mean of the values of the cells that use it): ``Mesh.cell_to_point`` on a regular grid, the
OpenFOAM reader's point fields (``NAME``) next to its cell fields (``NAME@cells``), and a
decomposed case against the undecomposed one."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.errors import FieldError
from pbvr.mesh import CellType, Mesh
from test_openfoam import p_values, u_values, write_case
from test_openfoam_decomposed import cases  # noqa: F401 (a fixture)


def grid(nx, ny, nz):
    """Unit hexahedra on an nx x ny x nz grid, VTK node order; the cell centres."""
    idx = lambda i, j, k: i + (nx + 1) * (j + (ny + 1) * k)  # noqa: E731
    pts = np.array([(i, j, k) for k in range(nz + 1) for j in range(ny + 1)
                    for i in range(nx + 1)], float)
    conn, centres = [], []
    for k, j, i in itertools.product(range(nz), range(ny), range(nx)):
        conn.append([idx(i, j, k), idx(i + 1, j, k), idx(i + 1, j + 1, k), idx(i, j + 1, k),
                     idx(i, j, k + 1), idx(i + 1, j, k + 1), idx(i + 1, j + 1, k + 1),
                     idx(i, j + 1, k + 1)])
        centres.append((i + 0.5, j + 0.5, k + 0.5))
    return pts, np.array(conn), np.array(centres)


def linear(x):
    return 1.0 + x[..., 0] + 2 * x[..., 1] + 4 * x[..., 2]


def test_cell_to_point_on_a_grid():
    pts, conn, centres = grid(4, 3, 2)
    f = linear(centres)
    mesh = Mesh.from_blocks(pts, [(CellType.HEXAHEDRON, conn)],
                            cell_data={"f": f, "v": np.column_stack([f, 2 * f, -f])})
    values = mesh.cell_to_point("f")
    assert values.shape == (mesh.n_points,)
    # Interior points: the mean of the 8 centres around them is the point, so a linear field
    # is exact there.
    inside = np.all((pts > 0) & (pts < [4, 3, 2]), axis=1)
    assert inside.sum() == 3 * 2 * 1
    np.testing.assert_allclose(values[inside], linear(pts[inside]), rtol=0, atol=1e-12)
    # Every point: the plain mean of the cells that use it (at the boundary, the linear field
    # at the mean of the centres of fewer cells, not at the point).
    for p in range(mesh.n_points):
        users = np.flatnonzero((conn == p).any(axis=1))
        assert values[p] == pytest.approx(f[users].mean(), abs=1e-12)
    corner = int(np.flatnonzero(np.all(pts == 0, axis=1))[0])
    assert values[corner] == pytest.approx(linear(np.array([0.5, 0.5, 0.5])))
    assert values[corner] != pytest.approx(linear(pts[corner]))
    vec = mesh.cell_to_point("v")
    assert vec.shape == (mesh.n_points, 3)
    np.testing.assert_allclose(vec, np.column_stack([values, 2 * values, -values]), atol=1e-12)
    with pytest.raises(FieldError, match=r"no cell field 'g' \(cell fields: f, v\)"):
        mesh.cell_to_point("g")


def test_cell_to_point_unused_point_and_mixed_cells():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [9, 9, 9]], float)
    mesh = Mesh.from_blocks(pts, [(CellType.TETRA, [[0, 1, 2, 3], [1, 2, 3, 4]])],
                            cell_data={"f": np.array([2.0, 4.0])})
    np.testing.assert_allclose(mesh.cell_to_point("f"), [2, 3, 3, 3, 4, 0])


def case_cells_of_points(points, cells):
    """For each case point the case cells whose faces hold it."""
    users = [[] for _ in range(len(points))]
    for c, faces in enumerate(cells):
        for p in {v for f in faces for v in f}:
            users[p].append(c)
    return users


def boundary_face_values_of_points(points, cells, value):
    """``{point: [value(face, cell) of each boundary face holding it]}``, the boundary faces
    those of one cell only."""
    count = {}
    for c, faces in enumerate(cells):
        for f in faces:
            count.setdefault(frozenset(f), []).append((f, c))
    out = {}
    for key, users in count.items():
        if len(users) == 1:
            face, c = users[0]
            for v in face:
                out.setdefault(v, []).append(value(face, c))
    return out


def test_openfoam_point_fields(tmp_path):
    points, cells, _ = write_case(tmp_path)
    mesh = pbvr.read(tmp_path / "case.foam")
    n = len(cells)
    p, u = p_values(n, 1), u_values(n, 1)
    origin = mesh.original_cells
    np.testing.assert_allclose(mesh.cell_data["p@cells"], p[origin])
    np.testing.assert_allclose(mesh.cell_data["U@cells"], u[origin])
    assert set(mesh.point_data) == {"p", "U"} and set(mesh.cell_data) == {"p@cells", "U@cells"}
    # The case's points come first: each the mean over the case cells that use it (the
    # polyhedron once, not once per piece).
    # A point on boundary faces instead takes the mean of their values (the case's p:
    # fixedValue 1 on the inlet, the faces at z = 0; zeroGradient walls, each face its cell's
    # value); its U entry `uniform 1` does not fit a vector, so U keeps the cells' mean.
    users = case_cells_of_points(points, cells)
    np.testing.assert_array_equal(mesh.points[:len(points)], points)
    expected = np.array([p[c].mean() for c in users])
    on_faces = boundary_face_values_of_points(points, cells, lambda face, c: 1.0 if np.allclose(
        points[face][:, 2], 0) else p[c])
    for k, values in on_faces.items():
        expected[k] = np.mean(values)
    assert len(on_faces) > 20 and (len(points) - len(on_faces)) > 3
    np.testing.assert_allclose(mesh.point_data["p"][:len(points)], expected, rtol=1e-14)
    np.testing.assert_allclose(mesh.point_data["U"][:len(points)],
                               np.array([u[c].mean(axis=0) for c in users]), rtol=1e-14)
    # The split's added points (the polyhedron's centre, then its two pentagons' centres): the
    # mean of the point values of the points they are the centre of.
    poly = cells[27]
    extra = mesh.point_data["p"][len(points):]
    assert extra.size == 3
    pv = mesh.point_data["p"]
    assert extra[0] == pytest.approx(pv[sorted({v for f in poly for v in f})].mean())
    pentagons = [f for f in poly if len(f) == 5]
    assert sorted(extra[1:]) == pytest.approx(sorted(pv[f].mean() for f in pentagons))
    np.testing.assert_allclose(mesh.points[len(points):][1:].mean(axis=0),
                               np.mean([points[f].mean(axis=0) for f in pentagons], axis=0))
    # A point shared by cells of different values takes neither value.
    assert not np.isin(mesh.point_data["p"][:len(points)], p).all()
    assert pbvr.defaults.default_field(mesh) == "p"
    # The uniform first step: uniform point fields but at the inlet (fixedValue 1).
    first = pbvr.read(tmp_path, time_step=0)
    want = np.full(len(points), 2.5)
    for k, values in boundary_face_values_of_points(points, cells, lambda face, c: 1.0 if np.allclose(
            points[face][:, 2], 0) else 2.5).items():
        want[k] = np.mean(values)
    np.testing.assert_allclose(first.point_data["p"][:len(points)], want)
    np.testing.assert_allclose(first.point_data["U"], np.tile([1.0, 2.0, 3.0],
                                                              (first.n_points, 1)))


def test_openfoam_point_field_renders_shaded(tmp_path, capsys):
    write_case(tmp_path)
    common = ["--size", "48x40", "--repetitions", "4", "--seed", "3", "-q", "--force"]
    images = {}
    for field in ("p", "p@cells"):
        for shading in ((), ("--no-shading",)):
            out = tmp_path / f"{field}{len(shading)}.npy"
            assert main(["render", str(tmp_path / "case.foam"), "--field", field, *common,
                         *shading, "-o", str(out)]) == 0
            images[field, bool(shading)] = np.load(out)
    # The point field has a gradient: shading changes its image. The cell field has none:
    # its particles are drawn unshaded either way.
    assert not np.array_equal(images["p", False], images["p", True])
    np.testing.assert_array_equal(images["p@cells", False], images["p@cells", True])
    assert not np.array_equal(images["p", False], images["p@cells", False])
    mesh = pbvr.read(tmp_path / "case.foam")
    for field, shaded in (("p", True), ("p@cells", False)):
        particles = pbvr.sample(mesh, field, repetitions=2, seed=1)
        assert len(particles.normal_codes) > 0
        assert bool(np.any(particles.normal_codes != 0)) is shaded
    assert main(["info", str(tmp_path), "-q"]) == 0
    out = capsys.readouterr().out
    assert "p (point)" in out and "p@cells (cell)" in out and "default field: p" in out
    assert main(["render", str(tmp_path), "--field", "U@cells:x", *common, "-o",
                 str(tmp_path / "ux.png")]) == 0


def point_values_by_coordinates(mesh, name):
    out = {}
    for x, v in zip(map(tuple, mesh.points), mesh.point_data[name]):
        out.setdefault(x, []).append(np.atleast_1d(v))
    return out


@pytest.mark.parametrize("time_step", [None, 1])
def test_decomposed_point_fields_equal_undecomposed(cases, time_step):  # noqa: F811
    whole, dec = cases
    ref = pbvr.read(whole, time_step=time_step)
    joined = pbvr.read(dec, time_step=time_step)
    np.testing.assert_array_equal(joined.points, np.concatenate(
        [pbvr.read(dec / f"processor{k}", time_step=time_step).points for k in (0, 1)]))
    for name in ("p", "U"):
        want = point_values_by_coordinates(ref, name)
        got = point_values_by_coordinates(joined, name)
        assert set(got) == set(want)
        for x, values in got.items():
            # Points on the processor boundary appear in both processors: the same value
            # from each side, the undecomposed case's.
            for v in values:
                np.testing.assert_array_equal(v, want[x][0])
    # Without the other processor's cells the boundary points would differ: the mean over
    # processor0's own cells alone.
    piece = pbvr.read(dec / "processor0", time_step=time_step)
    local = piece.cell_to_point("p@cells")
    differs = local != piece.point_data["p"]
    assert differs.any()
    other = {tuple(x) for x in pbvr.read(dec / "processor1", time_step=time_step).points}
    shared = np.array([tuple(x) in other for x in piece.points])
    assert shared[differs].all()  # only points processor1 holds too


def test_decomposed_point_field_render_matches_undecomposed(cases, tmp_path):  # noqa: F811
    whole, dec = cases
    common = ["--field", "U:x", "--size", "48x40", "--repetitions", "3", "--seed", "5", "-q"]
    images = []
    for spec in (whole, dec):
        out = tmp_path / f"{spec.name}.npy"
        assert main(["render", str(spec), *common, "-o", str(out)]) == 0
        images.append(np.load(out))
    np.testing.assert_array_equal(images[0], images[1])


def test_four_processors_touching_at_points(tmp_path):
    """Four processor directories; the prism touches cell 20 at points only (no face), and
    they lie in different processors: the points still take the undecomposed values."""
    from test_openfoam_decomposed import write_whole_and_decomposed

    dec = tmp_path / "dec"
    write_whole_and_decomposed(tmp_path / "whole", dec, [9, 15, 24])
    want = point_values_by_coordinates(pbvr.read(tmp_path / "whole"), "p")
    got = point_values_by_coordinates(pbvr.read(dec), "p")
    assert max(len(v) for v in got.values()) >= 3  # points held by three processors
    for x, values in got.items():
        for v in values:
            np.testing.assert_array_equal(v, want[x][0])
