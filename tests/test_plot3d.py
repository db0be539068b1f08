"""PLOT3D reader and structured-grid helpers, against the NASA files and a writer of its own."""

import itertools
import time
from pathlib import Path

import numpy as np
import pytest

from pbvr.errors import FormatError, MeshError
from pbvr.io import read
from pbvr.io.plot3d import read_plot3d
from pbvr.io.structured import split_hexahedra_to_tetrahedra, structured_hexahedra
from pbvr.mesh import CellType, Mesh

from shared_data import DATA  # noqa: E402 (the shared datasets)
BLUNTFIN = DATA / "plot3d_bluntfin"
LOX = DATA / "plot3d_lox_post"
needs_data = pytest.mark.skipif(not (BLUNTFIN / "bluntfinxyz.bin").exists()
                                or not (LOX / "postxyz.bin").exists(),
                                reason="PLOT3D data sets not present")

TETS = [(0, 1, 2, 6), (0, 2, 3, 6), (0, 3, 7, 6), (0, 7, 4, 6), (0, 4, 5, 6), (0, 5, 1, 6)]
UNIT_CUBE = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0),
                      (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)], dtype=float)


def tet_volumes(points, tets):
    p = points[np.asarray(tets)]
    a, b, c = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]
    return np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0


def hex_volumes(mesh):
    conn = mesh.connectivity.reshape(-1, 8)
    return tet_volumes(mesh.points, conn[:, TETS].reshape(-1, 4)).reshape(-1, 6).sum(axis=1)


# --- an independent PLOT3D writer -----------------------------------------------------------

def _records(chunks, order, markers):
    if not markers:
        return b"".join(chunks)
    mark = np.dtype(order + "i4")
    return b"".join(np.array([len(c)], mark).tobytes() + c + np.array([len(c)], mark).tobytes()
                    for c in chunks)


def _head(blocks, order, multi):
    i4 = np.dtype(order + "i4")
    dims = np.array([b.shape[:0:-1] for b in blocks], i4)
    return ([np.array([len(blocks)], i4).tobytes()] if multi else []) + [dims.tobytes()]


def write_grid(path, blocks, *, order=">", markers=False, multi=False, real=4, iblank=None):
    """``blocks``: arrays (3, nk, nj, ni); ``iblank``: arrays (nk, nj, ni) or None."""
    chunks = _head(blocks, order, multi)
    for n, b in enumerate(blocks):
        data = b.astype(order + f"f{real}").tobytes()
        if iblank is not None:
            data += iblank[n].astype(order + "i4").tobytes()
        chunks.append(data)
    Path(path).write_bytes(_records(chunks, order, markers))


def write_q(path, blocks, params, *, order=">", markers=False, multi=False, real=4, tail=b""):
    """``blocks``: arrays (5, nk, nj, ni) of density, momentum x y z, energy."""
    chunks = _head(blocks, order, multi)
    for b, p in zip(blocks, params):
        chunks += [np.asarray(p).astype(order + f"f{real}").tobytes(),
                   b.astype(order + f"f{real}").tobytes()]
    Path(path).write_bytes(_records(chunks, order, markers) + tail)


def lattice(ni, nj, nk, rng=None, origin=(0.0, 0.0, 0.0)):
    k, j, i = np.meshgrid(np.arange(nk), np.arange(nj), np.arange(ni), indexing="ij")
    xyz = np.stack([i, j, k]).astype(float) + np.asarray(origin)[:, None, None, None]
    if rng is not None:
        xyz += rng.uniform(-0.2, 0.2, xyz.shape)
    return xyz


def expected_hexahedra(ni, nj, nk, base=0):
    def p(i, j, k):
        return base + i + ni * (j + nj * k)
    return np.array([[p(i, j, k), p(i + 1, j, k), p(i + 1, j + 1, k), p(i, j + 1, k),
                      p(i, j, k + 1), p(i + 1, j, k + 1), p(i + 1, j + 1, k + 1), p(i, j + 1, k + 1)]
                     for k in range(nk - 1) for j in range(nj - 1) for i in range(ni - 1)])


# --- the real data sets ---------------------------------------------------------------------

@needs_data
def test_bluntfin():
    mesh = read_plot3d(BLUNTFIN / "bluntfinxyz.bin", BLUNTFIN / "bluntfinq.bin")
    assert mesh.metadata["dims"] == [(40, 32, 32)]
    assert mesh.n_points == 40960
    assert mesh.cell_type_counts() == {"HEXAHEDRON": 37479}
    rho, energy = mesh.point_data["density"], mesh.point_data["energy"]
    assert rho.min() == pytest.approx(0.193, rel=5e-3) and rho.max() == pytest.approx(4.98, rel=5e-3)
    assert energy.min() == pytest.approx(0.77, rel=5e-3)
    assert energy.max() == pytest.approx(25.2, rel=5e-3)
    assert mesh.point_data["momentum"].shape == (40960, 3)
    assert mesh.metadata["mach"] == pytest.approx(2.95)
    assert (hex_volumes(mesh) > 0).all()
    assert "iblank" not in mesh.point_data


@needs_data
def test_lox_post():
    mesh = read_plot3d(LOX / "postxyz.bin", LOX / "postq.bin")
    assert mesh.metadata["dims"] == [(38, 76, 38)]
    assert mesh.n_points == 109744
    iblank = mesh.point_data["iblank"]
    assert iblank.dtype == np.int32 and set(np.unique(iblank)) == {-1, 1}
    assert not (iblank == 0).any()
    assert mesh.n_cells == 102675 == 37 * 75 * 37
    energy = mesh.point_data["energy"]
    assert energy.min() == pytest.approx(-0.54, rel=5e-3)
    assert energy.max() == pytest.approx(4.40, rel=5e-3)
    assert (hex_volumes(mesh) > 0).all()


@needs_data
def test_lox_post_loads_fast_and_splits():
    start = time.perf_counter()
    mesh = read_plot3d(LOX / "postxyz.bin", LOX / "postq.bin", tetrahedra=True)
    assert time.perf_counter() - start < 1.0
    assert mesh.cell_type_counts() == {"TETRA": 616050}


@needs_data
def test_read_finds_sibling_q():
    mesh = read(BLUNTFIN / "bluntfinxyz.bin")
    assert "density" in mesh.point_data
    assert mesh.metadata["dims"] == [(40, 32, 32)]


# --- round trips ----------------------------------------------------------------------------

LAYOUTS = list(itertools.product([">", "<"], [False, True], [4, 8], [False, True],
                                 ["single", "counted", "two blocks"]))


@pytest.mark.parametrize("order,markers,real,with_iblank,blocking", LAYOUTS)
def test_round_trip(tmp_path, order, markers, real, with_iblank, blocking):
    rng = np.random.default_rng(7)
    shapes = [(4, 3, 5)] + ([(3, 4, 2)] if blocking == "two blocks" else [])
    grids = [lattice(*s, rng=rng, origin=(10.0 * n, 0, 0)) for n, s in enumerate(shapes)]
    iblank = ([rng.choice([-1, 1, 2], size=g.shape[1:]) for g in grids] if with_iblank else None)
    qs = [rng.uniform(0.5, 2.0, (5,) + g.shape[1:]) for g in grids]
    params = [(0.5 + n, 2.0, 1e6, 3.0) for n in range(len(grids))]
    multi = blocking != "single"
    kw = dict(order=order, markers=markers, multi=multi, real=real)
    write_grid(tmp_path / "gxyz.x", grids, iblank=iblank, **kw)
    write_q(tmp_path / "gq.x", qs, params, **kw)
    mesh = read(tmp_path / "gxyz.x")

    dtype = np.float32 if real == 4 else np.float64
    points = np.concatenate([g.reshape(3, -1).T for g in grids]).astype(dtype).astype(float)
    np.testing.assert_array_equal(mesh.points, points)
    base = np.cumsum([0] + [int(np.prod(s)) for s in shapes])
    conn = np.concatenate([expected_hexahedra(*s, base=b) for s, b in zip(shapes, base)])
    np.testing.assert_array_equal(mesh.connectivity.reshape(-1, 8), conn)
    assert (mesh.cell_types == CellType.HEXAHEDRON).all()
    q = np.concatenate([b.reshape(5, -1) for b in qs], axis=1).astype(dtype).astype(float)
    np.testing.assert_array_equal(mesh.point_data["density"], q[0])
    np.testing.assert_array_equal(mesh.point_data["momentum"], q[1:4].T)
    np.testing.assert_array_equal(mesh.point_data["energy"], q[4])
    if with_iblank:
        np.testing.assert_array_equal(mesh.point_data["iblank"],
                                      np.concatenate([b.reshape(-1) for b in iblank]))
    else:
        assert "iblank" not in mesh.point_data
    assert mesh.metadata["dims"] == shapes
    assert mesh.metadata["mach"] == 0.5 and mesh.metadata["reynolds"] == 1e6
    assert mesh.metadata["time"] == 3.0 and mesh.metadata["alpha"] == 2.0


def test_q_trailing_zeros_allowed(tmp_path):
    g = lattice(3, 3, 3)
    write_grid(tmp_path / "g.xyz", [g])
    write_q(tmp_path / "g.q", [np.ones((5, 3, 3, 3))], [(1, 0, 1, 0)], tail=bytes(484))
    mesh = read_plot3d(tmp_path / "g.xyz", tmp_path / "g.q")
    np.testing.assert_array_equal(mesh.point_data["density"], np.ones(27))


def test_left_handed_grid_is_flipped(tmp_path):
    g = lattice(4, 3, 3)
    g[0] *= -1.0
    write_grid(tmp_path / "g.xyz", [g])
    mesh = read_plot3d(tmp_path / "g.xyz")
    assert mesh.metadata["left_handed"] == [True]
    np.testing.assert_array_equal(mesh.connectivity.reshape(-1, 8),
                                  expected_hexahedra(4, 3, 3)[:, [0, 3, 2, 1, 4, 7, 6, 5]])
    assert (hex_volumes(mesh) > 0).all()
    tets = read_plot3d(tmp_path / "g.xyz", tetrahedra=True)
    assert (tet_volumes(tets.points, tets.connectivity.reshape(-1, 4)) > 0).all()


def test_iblank_zero_drops_touching_cells(tmp_path):
    g = lattice(4, 4, 4)
    iblank = np.ones((4, 4, 4), dtype=np.int32)
    iblank[1, 1, 1] = 0
    iblank[3, 3, 3] = 0
    iblank[0, 0, 3] = -1
    write_grid(tmp_path / "g.xyz", [g], iblank=[iblank])
    mesh = read_plot3d(tmp_path / "g.xyz")
    holes = {1 + 4 * (1 + 4 * 1), 3 + 4 * (3 + 4 * 3)}
    kept = [c for c in expected_hexahedra(4, 4, 4) if not holes & set(c)]
    assert len(kept) == 27 - 8 - 1
    assert mesh.n_cells == 18
    np.testing.assert_array_equal(mesh.connectivity.reshape(-1, 8), kept)
    assert mesh.n_points == 64 and mesh.point_data["iblank"][3] == -1


# --- the 6-tetrahedron split ----------------------------------------------------------------

def test_split_tets_positive_on_unit_cube():
    hexes = Mesh.from_blocks(UNIT_CUBE, [(CellType.HEXAHEDRON, [list(range(8))])])
    tets = split_hexahedra_to_tetrahedra(hexes)
    vol = tet_volumes(tets.points, tets.connectivity.reshape(-1, 4))
    np.testing.assert_allclose(vol, 1 / 6)


def test_split_volume_of_sheared_graded_grid():
    ni, nj, nk = 5, 4, 6
    rng = np.random.default_rng(3)
    axes = [np.cumsum(rng.uniform(0.3, 2.0, n)) for n in (ni, nj, nk)]
    k, j, i = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    shear = np.array([[1.0, 0.4, -0.3], [0.2, 0.9, 0.5], [-0.1, 0.3, 1.2]])
    points = (shear @ np.stack([i.ravel(), j.ravel(), k.ravel()])).T
    hexes = Mesh.from_blocks(points, [(CellType.HEXAHEDRON, structured_hexahedra(ni, nj, nk))])
    tets = split_hexahedra_to_tetrahedra(hexes)
    tet_vol = tet_volumes(points, tets.connectivity.reshape(-1, 4))
    assert (tet_vol > 0).all()
    conn = hexes.connectivity.reshape(-1, 8)
    edges = [points[conn[:, c]] - points[conn[:, 0]] for c in (1, 3, 4)]
    parallelepiped = np.linalg.det(np.stack(edges, axis=1))
    np.testing.assert_allclose(tet_vol.reshape(-1, 6).sum(axis=1), parallelepiped, rtol=1e-12)


def test_split_volume_of_perturbed_frustum():
    n = 5
    rng = np.random.default_rng(11)
    k, j, i = np.meshgrid(*(np.linspace(0, 1, n),) * 3, indexing="ij")
    interior = (i > 0) & (i < 1) & (j > 0) & (j < 1) & (k > 0) & (k < 1)
    i, j, k = (a + np.where(interior, rng.uniform(-0.06, 0.06, a.shape), 0) for a in (i, j, k))
    width = 2.0 - k
    points = np.stack([i * width, j * width, k]).reshape(3, -1).T
    hexes = Mesh.from_blocks(points, [(CellType.HEXAHEDRON, structured_hexahedra(n, n, n))])
    tets = split_hexahedra_to_tetrahedra(hexes)
    vol = tet_volumes(points, tets.connectivity.reshape(-1, 4))
    assert (vol > 0).all()
    assert vol.sum() == pytest.approx((4 + 1 + 2) / 3, rel=1e-12)


def test_split_is_conforming():
    n = 3
    points = lattice(n, n, n).reshape(3, -1).T
    hexes = Mesh.from_blocks(points, [(CellType.HEXAHEDRON, structured_hexahedra(n, n, n))])
    tets = split_hexahedra_to_tetrahedra(hexes).connectivity.reshape(-1, 4)
    faces = {}
    for tet in tets:
        for drop in range(4):
            face = tuple(sorted(np.delete(tet, drop)))
            faces[face] = faces.get(face, 0) + 1
    on_boundary = 0
    for face, count in faces.items():
        p = points[list(face)]
        boundary = any(np.all(p[:, a] == v) for a in range(3) for v in (0, n - 1))
        assert count == (1 if boundary else 2), (face, count)
        on_boundary += boundary
    assert on_boundary == 6 * (n - 1) ** 2 * 2


def test_split_keeps_data_and_numbers_cells():
    points = lattice(3, 2, 2).reshape(3, -1).T
    hexes = Mesh.from_blocks(points, [(CellType.HEXAHEDRON, structured_hexahedra(3, 2, 2))],
                             point_data={"t": np.arange(12.0)},
                             cell_data={"c": np.array([5.0, 7.0]), "v": np.eye(2)})
    tets = split_hexahedra_to_tetrahedra(hexes)
    assert tets.n_cells == 12
    np.testing.assert_array_equal(tets.cell_ids, np.arange(12))
    np.testing.assert_array_equal(tets.cell_data["c"], [5.0] * 6 + [7.0] * 6)
    np.testing.assert_array_equal(tets.cell_data["v"], np.repeat(np.eye(2), 6, axis=0))
    np.testing.assert_array_equal(tets.point_data["t"], np.arange(12.0))
    hexes.cell_ids = np.array([10, 20], dtype=np.uint64)
    np.testing.assert_array_equal(split_hexahedra_to_tetrahedra(hexes).cell_ids[[0, 5, 6, 11]],
                                  [60, 65, 120, 125])


def test_split_refuses_other_cells():
    mesh = Mesh.from_blocks(UNIT_CUBE[:4], [(CellType.TETRA, [[0, 1, 3, 2]])])
    with pytest.raises(MeshError, match="only hexahedra"):
        split_hexahedra_to_tetrahedra(mesh)


def test_structured_hexahedra_degenerate_dims():
    assert structured_hexahedra(5, 1, 3).shape == (0, 8)
    with pytest.raises(MeshError):
        structured_hexahedra(0, 2, 2)


# --- bad input ------------------------------------------------------------------------------

def raises_naming(path, func, *args, match=None, **kw):
    with pytest.raises(FormatError) as info:
        func(*args, **kw)
    message = str(info.value)
    assert str(path) in message and "\n" not in message
    if match:
        assert match in message, message
    return message


@pytest.fixture
def small_grid(tmp_path):
    path = tmp_path / "smallxyz.bin"
    write_grid(path, [lattice(3, 4, 5)])
    return path


def test_truncated_grid(small_grid):
    small_grid.write_bytes(small_grid.read_bytes()[:-10])
    raises_naming(small_grid, read_plot3d, small_grid)


@needs_data
def test_truncated_real_grid(tmp_path):
    path = tmp_path / "bluntfinxyz.bin"
    path.write_bytes((BLUNTFIN / "bluntfinxyz.bin").read_bytes()[:300000])
    raises_naming(path, read_plot3d, path)


def test_size_matching_no_layout(small_grid):
    small_grid.write_bytes(small_grid.read_bytes() + bytes(4))
    message = raises_naming(small_grid, read_plot3d, small_grid, match="no PLOT3D grid layout")
    assert "720" in message and "724" in message


def test_garbage_and_empty(tmp_path):
    garbage = tmp_path / "garbage.xyz"
    garbage.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    raises_naming(garbage, read_plot3d, garbage)
    empty = tmp_path / "empty.xyz"
    empty.write_bytes(b"")
    raises_naming(empty, read_plot3d, empty, match="empty")


def test_bad_dims(tmp_path):
    path = tmp_path / "dims.xyz"
    for dims in ([4, 0, 4], [4, -3, 4], [1000, 1000, 1000]):
        path.write_bytes(np.array(dims, ">i4").tobytes() + bytes(4 * 3 * 64))
        raises_naming(path, read_plot3d, path)


def test_q_dims_mismatch(tmp_path, small_grid):
    q = tmp_path / "smallq.bin"
    write_q(q, [np.ones((5, 6, 4, 3))], [(1, 0, 1, 0)])
    raises_naming(q, read_plot3d, small_grid, q, match="do not match")


def test_q_nonzero_trailing_bytes(tmp_path, small_grid):
    q = tmp_path / "smallq.bin"
    write_q(q, [np.ones((5, 5, 4, 3))], [(1, 0, 1, 0)], tail=bytes(20) + b"\x01" + bytes(11))
    raises_naming(q, read_plot3d, small_grid, q, match="not all zero")


def test_missing_files(tmp_path, small_grid):
    missing = tmp_path / "nothere.xyz"
    raises_naming(missing, read_plot3d, missing, match="no such file")
    raises_naming(missing, read, missing, match="no such file")
    raises_naming(missing, read_plot3d, small_grid, missing, match="no such file")


def test_read_dispatch_errors(tmp_path, small_grid):
    raises_naming(tmp_path, read, tmp_path, match="directory")
    other = tmp_path / "mesh.foo"
    other.write_bytes(b"x")
    message = raises_naming(other, read, other)
    assert ".xyz" in message and ".p3d" in message


def test_read_without_sibling_q(small_grid):
    mesh = read(small_grid)
    assert mesh.n_cells == 2 * 3 * 4 and "density" not in mesh.point_data
