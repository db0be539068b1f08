"""The interval index (crates/pbvr-core/src/sampling/index.rs; docs/CONVENTIONS.md item 18):
a pass visits only the cells whose scalar interval meets a non-zero density, and gives the
particles of a pass over every cell, bit for bit, for every sampler and thread count."""

import hashlib
import warnings

import numpy as np
import pytest

import pbvr
from pbvr import _core

from shared_data import DATA  # noqa: E402 (the shared datasets)
POST = DATA / "plot3d_lox_post"

#: Opacities over the whole range (the default ramp), on 5% of it, on its lowest 3% (cells of
#: the lowest scalars only), and a step inside a table cell (a boundary case of the bins).
OPACITIES = {"full": "0:0,1:0.1", "narrow": "0:0,0.5:0,0.5001:0.2,0.5499:0.2,0.55:0,1:0",
             "low": "0:0.3,0.03:0.3,0.0301:0,1:0", "step": "0:0,0.70001:0,0.70002:0.4,1:0.4"}


@pytest.fixture(scope="module")
def bluntfin():
    return pbvr.sample_mesh()


@pytest.fixture(scope="module")
def post():
    if not (POST / "postxyz.bin").exists():
        pytest.skip(f"{POST} is not here")
    from pbvr.io import read_plot3d

    return read_plot3d(POST / "postxyz.bin", POST / "postq.bin", tetrahedra=True)


def core_args(mesh, field, opacity, size=(128, 128)):
    """The handle, field key and density of ``pbvr.sample`` with these options."""
    from pbvr.defaults import parameters, scalar_and_range

    tf = pbvr.TransferFunction("viridis", opacity)
    name, _, _, (lo, hi) = scalar_and_range(mesh, field, None)
    sigma, dt, _ = parameters(mesh, None, None, size, "perspective", 1)
    key, _ = mesh.core(name)
    return mesh.core(), key, tf.core_density((lo, hi), sigma, dt)


def digest(out):
    h = hashlib.sha256()
    for k in ("positions", "scalars", "normals", "member_offsets"):
        h.update(np.ascontiguousarray(out[k]).tobytes())
    return h.hexdigest()


def compare_paths(mesh, field):
    """Indexed against unindexed passes: every sampler, 1 and 2 threads, whole ensembles of
    one and several member groups and a member range; the particles and the stats agree."""
    seen = 0
    for name, opacity in OPACITIES.items():
        handle, key, density = core_args(mesh, field, opacity)
        for sampler in ("poisson", "metropolis", "uniform"):
            cases = [(40, None), (5, None)] + ([(40, (17, 35)), (144, (16, 32))] if sampler == "poisson" else [])
            for reps, members in cases:
                digests = set()
                for threads in (1, 2):
                    for indexed in (True, False):
                        out = _core.sample(handle, field=key, density=density, repetitions=reps,
                                           sampler=sampler, seed=11, threads=threads,
                                           members=members, indexed=indexed)
                        digests.add(digest(out))
                        st = {k: v for k, v in out["stats"].items() if k != "visited_cells"}
                        if indexed and threads == 1:
                            st_indexed, visited, n = st, out["stats"]["visited_cells"], len(out["scalars"])
                        elif threads == 1:
                            assert st == st_indexed, (name, sampler, reps, members)
                            assert out["stats"]["visited_cells"] == out["stats"]["cells"]
                assert len(digests) == 1, (name, sampler, reps, members)
                if name == "full":
                    assert n > 1000, (name, sampler, n)
                if name == "narrow":
                    # The index leaves most cells out of a narrow pass.
                    assert visited < 0.5 * st_indexed["cells"], (sampler, visited)
                seen += n
    return seen


def test_index_changes_no_particle_bluntfin(bluntfin):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        assert compare_paths(bluntfin, "density") > 100_000


def test_index_changes_no_particle_post(post):
    assert compare_paths(post, "energy") > 100_000


def rho_table(density):
    """The core's rho at the table entries (docs/CONVENTIONS.md item 2), in numpy."""
    a = np.asarray(density["opacity"], dtype=np.float64)
    sigma, dt = density["sigma"], density["unit_distance"]
    with np.errstate(divide="ignore"):
        tau = np.where(a >= 1.0, np.inf, -np.log1p(-a) / dt)
    return np.minimum(tau / sigma**2, 1.0 / sigma**3)


@pytest.mark.parametrize("opacity", list(OPACITIES.values()) + [
    "0:0,0.2:0,0.21:0.05,0.3:0,0.8:0,0.81:0.2,0.82:0,1:0", "0:0,1:0"])
@pytest.mark.parametrize("scalar_range", [None, (1.0, 1.5), (-1.0, 0.5)])
def test_selection_against_a_numpy_bound(bluntfin, opacity, scalar_range):
    """The selection holds every valid cell whose density bound (the range maximum over the
    table entries its interval touches, computed here in numpy from the cell's interval) is
    positive, and few others (the bins' rounding: at most 1% more, plus 50 cells)."""
    from pbvr.defaults import parameters, scalar_and_range

    tf = pbvr.TransferFunction("viridis", opacity)
    name, _, _, (lo, hi) = scalar_and_range(bluntfin, "density", scalar_range)
    sigma, dt, _ = parameters(bluntfin, None, None, (128, 128), "perspective", 1)
    key, _ = bluntfin.core(name)
    density = tf.core_density((lo, hi), sigma, dt)
    selected, c_lo, c_hi, valid = _core.interval_selection(bluntfin.core(), field=key,
                                                            density=density, threads=2)
    rho = rho_table(density)
    n = len(rho)
    per = (n - 1) / (hi - lo)
    a = np.floor(np.clip((c_lo - lo) * per, 0, n - 1)).astype(np.int64)
    b = np.minimum(np.ceil(np.clip((c_hi - lo) * per, 0, n - 1)).astype(np.int64), n - 1)
    # The bound is positive where a positive entry lies in a..b (prefix counts).
    positive = np.concatenate([[0], np.cumsum(rho > 0)])
    wanted = np.flatnonzero(valid & (positive[b + 1] - positive[a] > 0))
    assert np.all(np.diff(selected) > 0), "in table order, once each"
    assert valid[selected].all(), "no invalid cell is selected"
    assert np.isin(wanted, selected).all(), "a cell of positive bound was left out"
    assert len(selected) <= 1.01 * len(wanted) + 50, (len(selected), len(wanted))
    if "0:0,1:0" == opacity:
        assert len(selected) == 0
    if opacity == OPACITIES["full"] and scalar_range is None:
        assert len(wanted) > 0.9 * valid.sum()


def test_index_is_kept_with_the_bounds(bluntfin):
    """The index is built once per field with its scalar bounds (4 bytes a cell and a little
    more) and reported apart from the 37 bytes of the tables."""
    m = pbvr.sample_mesh()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        pbvr.sample(m, "density", repetitions=1, size=(64, 64))
    handle = m.core()
    assert handle.table_bytes == 37 * m.n_cells
    assert 4 * m.n_cells <= handle.index_bytes <= 4.1 * m.n_cells
