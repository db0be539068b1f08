"""Every real mesh in the shared data renders, and linear/quadratic twins look alike."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import pbvr

#: The shared datasets beside the repository (../shared/data from its root).
from shared_data import DATA  # noqa: E402 (the shared datasets)
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"{DATA} is not here")

CASES = [
    ("plot3d_bluntfin/bluntfinxyz.bin", "density"),
    ("plot3d_lox_post/postxyz.bin", "energy"),
    ("spx/spx.inp", "density"),
    ("spx/spx.kvsml", None),
    ("cylinder_quadratic_tets/CylinderQuadratic.vtk", "pressure"),
    ("cylinder_quadratic_tets/CylinderLinear.vtk", "vel_norm"),
    ("can_crush/can.vtu", "EQPS"),
    ("can_crush/can.vtu", "VEL:magnitude"),
    ("notch_fea/notch_disp.vtu", "Nodal Displacement:magnitude"),
    ("notch_fea/notch_stress_fixed.vtk", None),
    ("synthetic_cell_tests/QuadraticTetra.vtu", None),
]


def render(path: Path, field, **kw) -> tuple[np.ndarray, pbvr.ParticleSet]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        mesh = pbvr.read(path)
        tf = pbvr.TransferFunction("viridis", "0:0.02,1:0.3")
        particles = pbvr.sample(mesh, field, tf, repetitions=4, size=(64, 64), seed=3, **kw)
    image = pbvr.render(particles, tf, size=(64, 64),
                        camera=pbvr.Camera.default(mesh).orbit(30, 20))
    return image, particles


@pytest.mark.parametrize("name,field", CASES, ids=[f"{c[0]}:{c[1]}" for c in CASES])
def test_real_mesh_renders(name, field):
    path = DATA / name
    if not path.exists():
        pytest.skip(f"{path} is not here")
    image, particles = render(path, field)
    assert image.shape == (64, 64, 3) and np.isfinite(image).all()
    assert len(particles) > 100
    assert (image.sum(axis=2) > 0).mean() > 0.02, "almost nothing drawn"
    assert np.isfinite(particles.positions).all()
    lo, hi = particles.options["bounds"]
    assert (particles.positions >= np.asarray(lo) - 1e-4 * (np.asarray(hi) - lo).max()).all()
    assert (particles.positions <= np.asarray(hi) + 1e-4 * (np.asarray(hi) - lo).max()).all()


@needs_data
def test_wedges_of_real_files_are_valid():
    mesh = pbvr.read(DATA / "notch_fea" / "notch_stress_fixed.vtk")
    assert mesh.cell_type_counts()["WEDGE"] == 4
    assert pbvr.api.invalid_cells(mesh) == {"degenerate": 0, "inverted": 0}


@needs_data
def test_quadratic_cylinder_looks_like_its_linear_twin():
    quad = pbvr.read(DATA / "cylinder_quadratic_tets" / "CylinderQuadratic.vtk")
    lin = pbvr.read(DATA / "cylinder_quadratic_tets" / "CylinderLinear.vtk")
    for a, b in zip(quad.bounds(), lin.bounds()):
        np.testing.assert_allclose(a, b, atol=1e-6 * float(np.ptp(lin.points)))
    # The same field on both (velocity magnitude), the same camera, range and particle size.
    kw = dict(scalar_range=(0.0, float(np.linalg.norm(lin.point_data["velocity"], axis=1).max())),
              particle_size=pbvr.default_particle_size(lin, (64, 64)))
    tf = pbvr.TransferFunction("grayscale", "0:0.05,1:0.3")
    cam = pbvr.Camera.default(lin).orbit(30, 20)
    def image(mesh, seed):
        p = pbvr.sample(mesh, "velocity:magnitude", tf, repetitions=32, size=(64, 64), seed=seed, **kw)
        return pbvr.render(p, tf, camera=cam, size=(64, 64), shading=False)

    # The twins share their corner nodes (the linear twin is the quadratic mesh without its edge
    # nodes), but the quadratic one interpolates the solver's edge values and bows its boundary
    # edges, so it is brighter: the images are alike, not equal. Alike here: the same drawn
    # footprint, brightness within 25%, and pixel correlation close to that of two seeds of one
    # mesh.
    a, b, c = image(quad, 5), image(lin, 6), image(lin, 5)
    drawn_a, drawn_b = a.sum(axis=2) > 0, b.sum(axis=2) > 0
    assert (drawn_a & drawn_b).sum() > 0.9 * max(drawn_a.sum(), drawn_b.sum())
    assert abs(a.mean() / b.mean() - 1.0) < 0.25, (a.mean(), b.mean())
    corr = np.corrcoef(a.ravel(), b.ravel())[0, 1]
    noise_corr = np.corrcoef(c.ravel(), b.ravel())[0, 1]
    assert corr > 0.9 * noise_corr, (corr, noise_corr)
