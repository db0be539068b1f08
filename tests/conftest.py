"""Shared fixtures: a small in-memory mesh and a tiny PLOT3D grid + Q pair written with numpy."""

from pathlib import Path

import numpy as np
import pytest

import shared_data

import pbvr
from pbvr.io.structured import split_hexahedra_to_tetrahedra, structured_hexahedra
from pbvr.mesh import CellType

# --- the in-memory box ----------------------------------------------------------------------

#: Point counts and extents of the small structured box (i fastest, then j, then k).
BOX_DIMS = (4, 4, 4)
BOX_LOWER = np.array([-1.0, 0.0, 2.0])
BOX_UPPER = np.array([1.0, 3.0, 3.5])


def box_points(dims=BOX_DIMS, lower=BOX_LOWER, upper=BOX_UPPER) -> np.ndarray:
    """Points ``i + ni*(j + nj*k)`` of a regular axis-aligned box, (n, 3) float64."""
    ni, nj, nk = dims
    axes = [np.linspace(lo, hi, n) for lo, hi, n in zip(lower, upper, dims)]
    k, j, i = np.meshgrid(np.arange(nk), np.arange(nj), np.arange(ni), indexing="ij")
    return np.stack([axes[0][i.ravel()], axes[1][j.ravel()], axes[2][k.ravel()]], axis=1)


def smooth_field(points: np.ndarray) -> np.ndarray:
    x, y, z = points.T
    return np.sin(x) + 0.3 * y * y + 0.5 * z


def vector_field(points: np.ndarray) -> np.ndarray:
    x, y, z = points.T
    return np.stack([y - 1.5, -x, 0.5 * z], axis=1)


def build_box_mesh(dims=BOX_DIMS, lower=BOX_LOWER, upper=BOX_UPPER, point_data=None):
    points = box_points(dims, lower, upper)
    data = {"f": smooth_field(points), "v": vector_field(points)}
    if point_data:
        data.update({k: v(points) if callable(v) else v for k, v in point_data.items()})
    return pbvr.Mesh.from_blocks(points, [(CellType.HEXAHEDRON, structured_hexahedra(*dims))],
                                 point_data=data, source="small box")


@pytest.fixture
def small_hex_mesh():
    """27 hexahedra over 4x4x4 points, point fields ``f`` (scalar) and ``v`` (vector)."""
    return build_box_mesh()


@pytest.fixture
def small_tet_mesh(small_hex_mesh):
    """The 6-tetrahedra split of :func:`small_hex_mesh` (162 tetrahedra)."""
    return split_hexahedra_to_tetrahedra(small_hex_mesh)


@pytest.fixture(params=["hexahedra", "tetrahedra"])
def small_mesh(request):
    """The small box as hexahedra and as its 6-tetrahedra split."""
    mesh = build_box_mesh()
    return mesh if request.param == "hexahedra" else split_hexahedra_to_tetrahedra(mesh)


# --- PLOT3D ---------------------------------------------------------------------------------

#: Dims of the tiny PLOT3D block: distinct so that an i/j/k mix-up changes the mesh.
PLOT3D_DIMS = (5, 4, 3)
PLOT3D_PARAMS = (0.5, 2.0, 1.0e5, 0.25)  # mach, alpha, reynolds, time


def plot3d_arrays(dims=PLOT3D_DIMS) -> dict:
    """Coordinates and Q fields of the tiny block, each indexed ``[i, j, k]`` (float32)."""
    ni, nj, nk = dims
    i, j, k = np.meshgrid(np.arange(ni), np.arange(nj), np.arange(nk), indexing="ij")
    x = 0.5 * i + 0.05 * j
    y = 0.4 * j
    z = 0.3 * k + 0.02 * i
    density = 1.0 + 0.5 * x + 0.25 * y * y + 0.1 * z
    momentum = np.stack([x - 1.0, 2.0 * y, -z])
    energy = 2.5 + x * y
    f32 = lambda a: np.asarray(a, dtype=np.float32)  # noqa: E731
    return {"x": f32(x), "y": f32(y), "z": f32(z), "density": f32(density),
            "momentum": f32(momentum), "energy": f32(energy)}


def write_plot3d(directory, arrays=None, *, dims=None, name="box", params=PLOT3D_PARAMS,
                 q=True) -> Path:
    """Write ``{name}xyz.bin`` (and ``{name}q.bin``): big-endian float32, no record markers,
    no block count; each block in Fortran order (i fastest). Returns the grid path."""
    arrays = plot3d_arrays() if arrays is None else arrays
    dims = tuple(arrays["x"].shape) if dims is None else tuple(dims)
    header = np.array(dims, dtype=">i4").tobytes()
    block = lambda a: np.asarray(a, dtype=">f4").ravel(order="F").tobytes()  # noqa: E731
    directory = Path(directory)
    grid = directory / f"{name}xyz.bin"
    grid.write_bytes(header + b"".join(block(arrays[c]) for c in "xyz"))
    if q:
        mom = arrays["momentum"]
        (directory / f"{name}q.bin").write_bytes(
            header + np.array(params, dtype=">f4").tobytes() + block(arrays["density"])
            + block(mom[0]) + block(mom[1]) + block(mom[2]) + block(arrays["energy"]))
    return grid


@pytest.fixture
def plot3d_writer():
    """:func:`write_plot3d`, for tests that need a variant of the tiny pair."""
    return write_plot3d


@pytest.fixture
def small_plot3d_arrays():
    """The arrays :func:`small_plot3d` writes, indexed ``[i, j, k]``."""
    return plot3d_arrays()


@pytest.fixture
def small_plot3d(tmp_path):
    """A 5x4x3 PLOT3D grid ``boxxyz.bin`` and its Q file ``boxq.bin``; returns the grid path."""
    return write_plot3d(tmp_path)


# --- the shared datasets ------------------------------------------------------------------


def pytest_collection_modifyitems(config, items):
    """Tests of modules that read the shared datasets carry the ``shared_data`` mark."""
    for item in items:
        if getattr(item.module, "DATA", None) is shared_data.DATA:
            item.add_marker(pytest.mark.shared_data)


def pytest_terminal_summary(terminalreporter):
    """How many tests read the shared datasets, and how many were skipped without them."""
    marked = [r for key in ("passed", "failed", "skipped")
              for r in terminalreporter.stats.get(key, [])
              if "shared_data" in getattr(r, "keywords", {}) and r.when in ("call", "setup")]
    if not marked:
        return
    skipped = sum(1 for r in marked if r.skipped)
    where = shared_data.DATA
    state = "present" if where.is_dir() else "absent"
    terminalreporter.write_line(f"shared data ({where}, {state}): {len(marked)} test(s) of "
                                f"modules that read it, {skipped} skipped")
