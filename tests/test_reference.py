"""The reference renderer as the oracle of PBVR images, and the image metrics.

On the built-in sample (Blunt Fin, 224,874 tetrahedra) at 128 x 128 with default options, the
mean RGB distance of a PBVR image to the reference over the active pixels is pure noise: it
halves with every 4x more members, equals the distance expected from the noise alone (that of
two independent images, / sqrt 2), and stays below ERROR_64 at L_R = 64. The paper's pi r^2
density convention (sampling with alpha' = 1 - (1 - alpha)^(4/pi), rendering with the true
sigma) fails that bound: its images are biased towards more opacity.
"""

import math

import numpy as np
import pytest

import pbvr
from pbvr import metrics
from pbvr.cli import main

SIZE = (128, 128)
#: Mean RGB distance (RGB in [0, 1]) of the default L_R = 64 image to the reference; measured
#: 0.0195 - 0.0203 over seeds 0-4, the wrong density convention 0.0272 - 0.0281.
ERROR_64 = 0.0225


@pytest.fixture(scope="module")
def bluntfin():
    return pbvr.sample_mesh(tetrahedra=True)


@pytest.fixture(scope="module")
def transfer():
    return pbvr.TransferFunction()


@pytest.fixture(scope="module")
def expected(bluntfin, transfer):
    with pytest.warns(pbvr.PbvrWarning, match="115 degenerate"):
        return pbvr.reference(bluntfin, None, transfer, size=SIZE, return_stats=True)


def _pbvr(mesh, transfer, seed=0, colours=None, **kw):
    with pytest.warns(pbvr.PbvrWarning):
        particles = pbvr.sample(mesh, None, transfer, size=SIZE, seed=seed, **kw)
    return particles, colours or transfer


def _signed_bias(image, ref):
    """Mean signed difference over the active pixels and its standard error."""
    active = metrics.active_pixels(image, ref)
    d = (image.astype(np.float64) - ref)[active]
    return d.mean(), d.std() / math.sqrt(d.size)


def test_reference_uses_the_defaults_of_sample_and_render(bluntfin, expected):
    image, stats = expected
    assert image.shape == (128, 128, 3) and image.dtype == np.float32
    assert stats["particle_size"] == pytest.approx(pbvr.default_particle_size(bluntfin, SIZE))
    assert stats["unit_distance"] == pytest.approx(pbvr.default_unit_distance(bluntfin))
    assert stats["step"] == pytest.approx(stats["unit_distance"] / 4)
    assert stats["supersample"] == 4 and stats["lines"] == 128 * 128 * 16
    assert (stats["degenerate_cells"], stats["inverted_cells"]) == (115, 0)
    assert 0.0 <= image.min() and image.max() <= 1.0
    # The corners see only the background.
    assert np.all(image[0, 0] == 0.0)


def test_pbvr_error_to_the_reference_is_noise_that_halves_with_4x_members(bluntfin, transfer,
                                                                          expected):
    ref = expected[0]
    particles, _ = _pbvr(bluntfin, transfer, seed=0)
    errors = {k: metrics.mean_rgb_distance(pbvr.render(particles, transfer, size=SIZE,
                                                       members=k), ref) for k in (4, 16, 64)}
    assert errors[4] > errors[16] > errors[64]
    for a, b in ((4, 16), (16, 64)):
        assert 1.8 < errors[a] / errors[b] < 2.2, errors
    assert errors[64] < ERROR_64, errors
    # The noise alone: the distance between two independent images, / sqrt(2).
    image = pbvr.render(particles, transfer, size=SIZE)
    other = pbvr.render(_pbvr(bluntfin, transfer, seed=1)[0], transfer, size=SIZE)
    noise = metrics.mean_rgb_distance(image, other) / math.sqrt(2)
    assert errors[64] < 1.06 * noise, (errors[64], noise)
    bias, se = _signed_bias(image, ref)
    assert abs(bias) < 4 * se, (bias, se)


def test_the_pi_r2_density_convention_fails_the_bound(bluntfin, transfer, expected):
    ref = expected[0]
    alpha = transfer.opacity_table.astype(np.float64)
    pi_r2 = pbvr.TransferFunction.from_tables(transfer.colour_table,
                                              1.0 - (1.0 - alpha) ** (4.0 / math.pi))
    right = pbvr.render(_pbvr(bluntfin, transfer)[0], transfer, size=SIZE)
    wrong = pbvr.render(_pbvr(bluntfin, pi_r2)[0], transfer, size=SIZE)
    e_right = metrics.mean_rgb_distance(right, ref)
    e_wrong = metrics.mean_rgb_distance(wrong, ref)
    assert e_wrong > ERROR_64 > e_right
    assert e_wrong > 1.25 * e_right, (e_wrong, e_right)
    bias, se = _signed_bias(wrong, ref)
    assert bias > 20 * se, (bias, se)


def test_subpixel_average_agrees_with_the_ensemble_at_equal_cost(bluntfin, transfer, expected):
    # L_S = 4 (one member of 16x the density, drawn into 4x4 sub-pixels) against L_R = 16.
    ref = expected[0]
    ensemble = pbvr.render(_pbvr(bluntfin, transfer, repetitions=16)[0], transfer, size=SIZE)
    subpixel = pbvr.render(_pbvr(bluntfin, transfer, subpixel=4, repetitions=1)[0], transfer,
                           size=SIZE)
    e_ens = metrics.mean_rgb_distance(ensemble, ref)
    e_sub = metrics.mean_rgb_distance(subpixel, ref)
    assert abs(e_sub / e_ens - 1) < 0.08, (e_sub, e_ens)
    for image in (ensemble, subpixel):
        bias, se = _signed_bias(image, ref)
        assert abs(bias) < 4 * se, (bias, se)


def test_orthographic_reference_matches_orthographic_pbvr(bluntfin, transfer):
    size = (64, 64)
    with pytest.warns(pbvr.PbvrWarning):
        ref = pbvr.reference(bluntfin, None, transfer, size=size, projection="orthographic")
        runs = [pbvr.sample(bluntfin, None, transfer, size=size, projection="orthographic",
                            seed=s) for s in (0, 1)]
    cam = pbvr.Camera.default(bluntfin, "orthographic")
    a, b = (pbvr.render(p, transfer, size=size, camera=cam) for p in runs)
    noise = metrics.mean_rgb_distance(a, b) / math.sqrt(2)
    assert metrics.mean_rgb_distance(a, ref) < 1.1 * noise


def test_reference_rejects_bad_options(small_tet_mesh):
    with pytest.raises(pbvr.OptionError, match="supersampling"):
        pbvr.reference(small_tet_mesh, size=(8, 8), supersample=0)
    with pytest.raises(pbvr.OptionError, match="step"):
        pbvr.reference(small_tet_mesh, size=(8, 8), step=-1.0)
    image = pbvr.reference(small_tet_mesh, size=(12, 8), supersample=1, shading=False,
                           background=(1.0, 1.0, 1.0))
    assert image.shape == (8, 12, 3)
    assert np.all(image[0, 0] == 1.0)


# --- metrics ---------------------------------------------------------------------------------


def test_metrics_on_known_images():
    a = np.zeros((4, 5, 3))
    b = np.zeros((4, 5, 3))
    b[1, 2] = (0.6, 0.0, 0.8)
    b[3, 4] = (0.3, 0.4, 0.0)
    r = metrics.compare(a, b)
    assert r["active_pixels"] == 2
    assert r["mean_rgb_distance"] == pytest.approx(0.75)  # (1.0 + 0.5) / 2
    assert r["rmse"] == pytest.approx(math.sqrt(1.25 / 60))
    assert r["psnr"] == pytest.approx(-20 * math.log10(math.sqrt(1.25 / 60)))
    assert metrics.psnr(a, a) == math.inf and metrics.mean_rgb_distance(a, a) == 0.0
    # A pixel below half an 8-bit step from the background is not active.
    b[0, 0] = (0.4 / 255, 0.0, 0.0)
    assert metrics.active_pixels(a, b).sum() == 2
    # Another background: everything that is not white is active.
    assert metrics.active_pixels(a, b, background=(1, 1, 1)).all()
    with pytest.raises(pbvr.OptionError, match="differ"):
        metrics.compare(a, np.zeros((5, 4, 3)))


def test_cli_reference_and_compare(tmp_path, capsys):
    ref_npy, ref_png = tmp_path / "ref.npy", tmp_path / "ref.png"
    assert main(["reference", "--size", "24x20", "-o", str(ref_npy), "-q"]) == 0
    assert main(["reference", "--size", "24x20", "-o", str(ref_png), "-q", "--supersample", "2",
                 "--repetitions", "8", "--seed", "3"]) == 0
    image = np.load(ref_npy)
    assert image.shape == (20, 24, 3)
    capsys.readouterr()
    assert main(["compare", str(ref_npy), str(ref_png)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split()[0] for line in lines] == ["mean_rgb_distance", "rmse", "psnr"]
    assert float(lines[0].split()[1]) < 0.01
    small = tmp_path / "small.npy"
    np.save(small, np.zeros((4, 4, 3), dtype=np.float32))
    assert main(["compare", str(ref_npy), str(small)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "differ in size" in err[0]
    assert main(["compare", str(ref_npy), str(tmp_path / "missing.png")]) == 1
    assert "no such file" in capsys.readouterr().err
    assert main(["reference", "-o", str(tmp_path / "x.jpg")]) == 1
