"""The command line, through ``pbvr.cli.main(argv)``: outputs, options, determinism, errors."""

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

import pbvr
from pbvr.cli import main

# Small and quick: every render here takes a fraction of a second on two cores.
FAST = ("--size", "64x48", "--repetitions", "4")
CORNERS = ((0, 0), (0, -1), (-1, 0), (-1, -1))


def run_cli(capfd, *argv):
    """``(status, stdout, stderr)`` of ``pbvr ARGV``; argparse's own exits count as statuses."""
    try:
        status = main([str(a) for a in argv])
    except SystemExit as e:  # argparse usage errors and --help
        status = e.code
    out, err = capfd.readouterr()
    return status, out, err


def render(capfd, tmp_path, *args, output="out.png", fast=True):
    """Run ``pbvr render ARGS -o tmp_path/OUTPUT -q`` (with the small defaults of FAST unless
    an argument overrides them); assert success and return the output path."""
    argv = list(args)
    if fast:
        for flag, value in zip(FAST[::2], FAST[1::2]):
            if flag not in argv:
                argv += [flag, value]
    out = tmp_path / output
    status, stdout, stderr = run_cli(capfd, "render", *argv, "-o", out, "-q")
    assert status == 0, stderr
    assert stderr == "" and stdout == ""
    assert out.is_file()
    return out


def pixels(path) -> np.ndarray:
    with Image.open(path) as im:
        assert im.format == "PNG" and im.mode == "RGB"
        return np.asarray(im).copy()


def stats_of(capfd, tmp_path, *args, name="stats.json"):
    stats_path = tmp_path / name
    image = render(capfd, tmp_path, *args, "--stats", stats_path,
                   output=name.replace(".json", ".png"))
    return json.loads(stats_path.read_text()), pixels(image)


def api_pixels(*, sampler="poisson", seed=0, projection="perspective", camera=None,
               shading=True, colormap="viridis"):
    """What ``pbvr render`` with the FAST options and these should write, computed through
    the Python API: the CLI's options must reach the same calls."""
    mesh = pbvr.sample_mesh(tetrahedra=False)
    tf = pbvr.TransferFunction(colormap)
    size = (64, 48)
    particles = pbvr.sample(mesh, None, tf, repetitions=4, sampler=sampler, seed=seed,
                            size=size, projection=projection)
    cam = camera or pbvr.Camera.default(mesh, projection)
    image = pbvr.render(particles, tf, camera=cam, size=size, shading=shading)
    return pbvr.output.to_uint8(image)


def assert_lit(img):
    """A visible share of the pixels differs from the black background."""
    assert img.max() > 20
    assert np.count_nonzero(img.max(axis=2)) > 0.02 * img.shape[0] * img.shape[1]


# --- pbvr render: output and --stats --------------------------------------------------------

def test_render_sample_writes_png_of_requested_size(capfd, tmp_path):
    out = render(capfd, tmp_path, "--size", "64x48")
    with Image.open(out) as im:
        assert im.size == (64, 48)
        assert im.info.get("Software") == "pbvr"
    img = pixels(out)
    assert img.shape == (48, 64, 3)
    assert_lit(img)


def test_render_stats_json(capfd, tmp_path):
    stats, img = stats_of(capfd, tmp_path)
    for key in ("cells", "particles", "particle_bytes", "sampling_seconds", "render_seconds",
                "peak_rss_bytes"):
        assert key in stats, key
    assert stats["cells"] == 39 * 31 * 31  # Blunt Fin: 40 x 32 x 32 points, hexahedra
    assert stats["points"] == 40 * 32 * 32
    assert stats["particles"] > 100
    assert stats["particle_bytes"] == 20 * stats["particles"]
    assert stats["sampling_seconds"] > 0 and stats["render_seconds"] > 0
    assert isinstance(stats["peak_rss_bytes"], int) and stats["peak_rss_bytes"] > 10 * 2**20
    assert (stats["width"], stats["height"]) == (64, 48)
    assert stats["repetitions"] == 4 and stats["sampler"] == "poisson"
    assert img.shape == (48, 64, 3)


def test_render_progress_goes_to_stderr_and_quiet_silences_it(capfd, tmp_path):
    out = tmp_path / "p.png"
    status, stdout, stderr = run_cli(capfd, "render", *FAST, "-o", out)
    assert status == 0 and stdout == ""
    assert "wrote" in stderr and str(out) in stderr
    assert all(line.startswith("pbvr: ") for line in stderr.splitlines())


def test_npy_output_is_float32_hxwx3_and_matches_png(capfd, tmp_path):
    npy = render(capfd, tmp_path, "--seed", "3", output="img.npy")
    png = render(capfd, tmp_path, "--seed", "3", output="img.png")
    image = np.load(npy)
    assert image.dtype == np.float32 and image.shape == (48, 64, 3)
    assert image.min() >= 0.0 and image.max() <= 1.0 and image.max() > 0.05
    as_bytes = (np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8)
    np.testing.assert_array_equal(as_bytes, pixels(png))


# --- pbvr render on a PLOT3D file -----------------------------------------------------------

def test_render_plot3d_hexahedra_and_tetrahedra(capfd, tmp_path, small_plot3d):
    hexa, img_h = stats_of(capfd, tmp_path, small_plot3d, name="hex.json")
    tets, img_t = stats_of(capfd, tmp_path, small_plot3d, "--tetrahedra", name="tet.json")
    assert hexa["cells"] == 4 * 3 * 2 and tets["cells"] == 6 * 4 * 3 * 2
    assert hexa["points"] == tets["points"] == 5 * 4 * 3
    assert hexa["input"] == tets["input"] == str(small_plot3d)
    assert hexa["particles"] > 0 and tets["particles"] > 0
    assert_lit(img_h)
    assert_lit(img_t)


@pytest.mark.parametrize("field", ["momentum:magnitude", "momentum:x"])
def test_render_vector_field_components(capfd, tmp_path, small_plot3d, small_plot3d_arrays,
                                        field):
    stats, img = stats_of(capfd, tmp_path, small_plot3d, "--field", field)
    mom = small_plot3d_arrays["momentum"].astype(np.float64)
    values = np.linalg.norm(mom, axis=0) if field.endswith("magnitude") else mom[0]
    np.testing.assert_allclose(stats["scalar_range"], [values.min(), values.max()], rtol=1e-6)
    assert stats["particles"] > 0
    assert_lit(img)


def test_default_field_is_density(capfd, tmp_path, small_plot3d, small_plot3d_arrays):
    stats, _ = stats_of(capfd, tmp_path, small_plot3d)
    d = small_plot3d_arrays["density"].astype(np.float64)
    np.testing.assert_allclose(stats["scalar_range"], [d.min(), d.max()], rtol=1e-6)


def test_range_option_sets_the_scalar_range(capfd, tmp_path, small_plot3d):
    stats, _ = stats_of(capfd, tmp_path, small_plot3d, "--range", "1.5:2.5")
    assert stats["scalar_range"] == [1.5, 2.5]


# --- colour maps ----------------------------------------------------------------------------

def test_colormaps_differ_and_grayscale_is_gray(capfd, tmp_path):
    images = {name: pixels(render(capfd, tmp_path, "--colormap", name, output=f"{name}.png"))
              for name in ("coolwarm", "rainbow", "grayscale")}
    for img in images.values():
        assert_lit(img)
    assert not np.array_equal(images["coolwarm"], images["rainbow"])
    assert not np.array_equal(images["coolwarm"], images["grayscale"])
    for name in ("coolwarm", "grayscale"):
        np.testing.assert_array_equal(images[name], api_pixels(colormap=name))
    gray = images["grayscale"].astype(int)
    assert np.abs(gray[..., 0] - gray[..., 1]).max() <= 1
    assert np.abs(gray[..., 0] - gray[..., 2]).max() <= 1
    coloured = images["coolwarm"].astype(int)
    assert np.abs(coloured[..., 0] - coloured[..., 2]).max() > 20


def test_paraview_preset_file_and_name(capfd, tmp_path):
    preset = tmp_path / "presets.json"
    preset.write_text(json.dumps([
        {"Name": "AllRed", "ColorSpace": "RGB", "RGBPoints": [0, 1, 0, 0, 1, 1, 0, 0]},
        {"Name": "AllGreen", "ColorSpace": "RGB", "RGBPoints": [-5, 0, 1, 0, 7, 0, 1, 0]},
    ]))
    red = pixels(render(capfd, tmp_path, "--colormap", preset, "--no-shading",
                        output="red.png"))
    assert red[..., 0].max() > 20
    assert red[..., 1].max() == 0 and red[..., 2].max() == 0
    green = pixels(render(capfd, tmp_path, "--colormap", f"{preset}:AllGreen", "--no-shading",
                          output="green.png"))
    assert green[..., 1].max() > 20
    assert green[..., 0].max() == 0 and green[..., 2].max() == 0
    # Same particles, only the colour differs: the lit pixels coincide.
    np.testing.assert_array_equal(red[..., 0] > 0, green[..., 1] > 0)


# --- view options ---------------------------------------------------------------------------

def test_orthographic_projection(capfd, tmp_path):
    persp = pixels(render(capfd, tmp_path, output="persp.png"))
    ortho = pixels(render(capfd, tmp_path, "--projection", "orthographic", output="ortho.png"))
    assert_lit(ortho)
    assert not np.array_equal(persp, ortho)
    np.testing.assert_array_equal(ortho, api_pixels(projection="orthographic"))


def test_camera_file_with_default_view_matches_default(capfd, tmp_path):
    cam = tmp_path / "cam.json"
    cam.write_text(pbvr.Camera.default(pbvr.sample_mesh(tetrahedra=False)).to_json())
    default = render(capfd, tmp_path, output="default.png")
    from_file = render(capfd, tmp_path, "--camera", cam, output="file.png")
    assert from_file.read_bytes() == default.read_bytes()


def test_camera_file_changes_the_view(capfd, tmp_path):
    cam = pbvr.Camera.default(pbvr.sample_mesh(tetrahedra=False)).orbit(60, 30, 1.5)
    path = tmp_path / "cam.json"
    path.write_text(cam.to_json())
    default = pixels(render(capfd, tmp_path, output="default.png"))
    moved = pixels(render(capfd, tmp_path, "--camera", path, output="moved.png"))
    assert_lit(moved)
    assert not np.array_equal(default, moved)
    np.testing.assert_array_equal(moved, api_pixels(camera=cam))


def test_camera_looking_away_sees_only_background(capfd, tmp_path):
    lo, hi = pbvr.sample_mesh(tetrahedra=False).bounds()
    centre = 0.5 * (lo + hi)
    path = tmp_path / "away.json"
    path.write_text(json.dumps({"position": list(centre + [0, 0, 60]),
                                "focal_point": list(centre + [0, 0, 120]),
                                "view_up": [0, 1, 0], "view_angle": 30}))
    img = pixels(render(capfd, tmp_path, "--camera", path, "--background", "0.2,0.4,0.6"))
    expected = (np.array([0.2, 0.4, 0.6]) * 255 + 0.5).astype(np.uint8)
    assert (img == expected).all()


def test_subpixel(capfd, tmp_path):
    plain, _ = stats_of(capfd, tmp_path, "--repetitions", "8", name="plain.json")
    sub, img = stats_of(capfd, tmp_path, "--subpixel", "2", "--repetitions", "8",
                        name="sub.json")
    assert sub["subpixel"] == 2 and img.shape == (48, 64, 3)
    assert_lit(img)
    # Particles of size sigma / 2: four times the density.
    assert sub["particles"] / plain["particles"] == pytest.approx(4.0, rel=0.1)
    assert sub["particle_size"] == pytest.approx(plain["particle_size"])


def test_subpixel_defaults_to_one_repetition(capfd, tmp_path):
    out = tmp_path / "s.png"
    stats_path = tmp_path / "s.json"
    status, _, err = run_cli(capfd, "render", "--size", "32x32", "--subpixel", "2", "-q",
                             "-o", out, "--stats", stats_path)
    assert status == 0, err
    assert json.loads(stats_path.read_text())["repetitions"] == 1


@pytest.mark.parametrize("sampler", ["metropolis", "uniform"])
def test_samplers(capfd, tmp_path, sampler):
    poisson = pixels(render(capfd, tmp_path, output="poisson.png"))
    stats, img = stats_of(capfd, tmp_path, "--sampler", sampler)
    assert stats["sampler"] == sampler and stats["particles"] > 100
    assert_lit(img)
    assert not np.array_equal(img, poisson)
    np.testing.assert_array_equal(img, api_pixels(sampler=sampler))


def test_no_shading(capfd, tmp_path):
    shaded = pixels(render(capfd, tmp_path, output="shaded.png"))
    flat = pixels(render(capfd, tmp_path, "--no-shading", output="flat.png"))
    assert_lit(flat)
    assert not np.array_equal(shaded, flat)
    np.testing.assert_array_equal(flat, api_pixels(shading=False))
    np.testing.assert_array_equal(shaded, api_pixels())


def test_background_colour(capfd, tmp_path):
    black = pixels(render(capfd, tmp_path, output="black.png"))
    white = pixels(render(capfd, tmp_path, "--background", "1,1,1", output="white.png"))
    for r, c in CORNERS:
        assert (black[r, c] == 0).all()
        assert (white[r, c] == 255).all()
    assert white.min() < 200  # the volume is still drawn over the white


# --- determinism ----------------------------------------------------------------------------

def test_same_seed_same_bytes_across_thread_counts(capfd, tmp_path):
    one = render(capfd, tmp_path, "--seed", "7", "--threads", "1", output="t1.png")
    two = render(capfd, tmp_path, "--seed", "7", "--threads", "2", output="t2.png")
    assert one.read_bytes() == two.read_bytes()
    other = render(capfd, tmp_path, "--seed", "8", "--threads", "2", output="s8.png")
    assert not np.array_equal(pixels(other), pixels(one))
    np.testing.assert_array_equal(pixels(other), api_pixels(seed=8))


def test_threads_environment_variable(capfd, tmp_path, monkeypatch):
    ref = render(capfd, tmp_path, "--seed", "5", "--threads", "1", output="ref.png")
    monkeypatch.setenv("PBVR_NUM_THREADS", "2")
    env = render(capfd, tmp_path, "--seed", "5", output="env.png")
    assert env.read_bytes() == ref.read_bytes()
    monkeypatch.setenv("PBVR_NUM_THREADS", "many")
    status, _, err = run_cli(capfd, "render", *FAST, "-q", "-o", tmp_path / "x.png")
    assert status == 1 and "PBVR_NUM_THREADS" in err and len(err.splitlines()) == 1


# --- pbvr info ------------------------------------------------------------------------------

ESTIMATE = re.compile(r"particles \(estimate, field (\S+), (\d+) members\): ([\d,]+)")


def parse_estimate(text):
    m = ESTIMATE.search(text)
    assert m, text
    return m.group(1), int(m.group(2)), int(m.group(3).replace(",", ""))


def fmt(v):
    return f"{v:.6g}"


def test_info_on_the_sample(capfd):
    status, out, err = run_cli(capfd, "info", *FAST)
    assert status == 0 and err == ""
    assert "cells: 37,479  (HEXAHEDRON 37,479)" in out
    assert "points: 40,960" in out
    lo, hi = pbvr.sample_mesh(tetrahedra=False).bounds()
    assert "bounds: " + "  ".join(f"{a}=[{fmt(l)}, {fmt(h)}]" for a, l, h in zip("xyz", lo, hi)) \
        in out
    for name in ("density (point)", "momentum (point 3 components, magnitude)",
                 "energy (point)"):
        assert re.search(re.escape(name) + r": \[-?[\d.e+-]+, -?[\d.e+-]+\]", out), name
    field, members, estimate = parse_estimate(out)
    assert (field, members) == ("density", 4)
    assert estimate > 100


def test_info_tetrahedra_counts(capfd):
    status, out, _ = run_cli(capfd, "info", "--tetrahedra", *FAST)
    assert status == 0
    assert "cells: 224,874  (TETRA 224,874)" in out


def test_info_on_plot3d(capfd, small_plot3d, small_plot3d_arrays):
    status, out, err = run_cli(capfd, "info", small_plot3d, *FAST)
    assert status == 0 and err == ""
    assert str(small_plot3d) in out.splitlines()[0]
    assert "cells: 24  (HEXAHEDRON 24)" in out
    assert "points: 60" in out
    a = small_plot3d_arrays
    bounds = "  ".join(f"{c}=[{fmt(a[c].min())}, {fmt(a[c].max())}]" for c in "xyz")
    assert f"bounds: {bounds}" in out
    mag = np.linalg.norm(a["momentum"].astype(np.float64), axis=0)
    for line in (f"density (point): [{fmt(a['density'].min())}, {fmt(a['density'].max())}]",
                 f"energy (point): [{fmt(a['energy'].min())}, {fmt(a['energy'].max())}]",
                 f"momentum (point 3 components, magnitude): [{fmt(mag.min())}, "
                 f"{fmt(mag.max())}]"):
        assert line in out, line
    field, members, estimate = parse_estimate(out)
    assert field == "density" and members == 4
    mesh = pbvr.read(small_plot3d)
    expected = pbvr.estimate_particles(mesh, repetitions=4, size=(64, 48))
    assert estimate == round(expected)


def test_info_estimate_matches_uniform_render(capfd, tmp_path, small_plot3d):
    options = ("--tetrahedra", "--size", "64x64", "--repetitions", "32", "--field", "energy",
               "--opacity", "0:0.02,1:0.2")
    status, out, _ = run_cli(capfd, "info", small_plot3d, *options)
    assert status == 0
    _, members, estimate = parse_estimate(out)
    assert members == 32 and estimate > 20000  # Poisson error below 1%
    stats, _ = stats_of(capfd, tmp_path, small_plot3d, *options, "--sampler", "uniform")
    assert stats["particles"] == pytest.approx(estimate, rel=0.05)
    # The uniform sampler's count is unbiased: well inside the 5% on this many particles.
    assert stats["particles"] == pytest.approx(estimate, rel=0.02)


# --- bad input ------------------------------------------------------------------------------

def assert_one_line_error(status, out, err, *needles):
    assert status not in (0, None)
    assert status != 70, err  # 70: an internal error (a bug), not a message about the input
    assert "Traceback" not in out and "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("pbvr: error: "), err
    for needle in needles:
        assert str(needle) in lines[0], (needle, err)
    return lines[0]


def assert_usage_error(status, out, err, option, *needles):
    """A malformed option value: one line naming the option, exit 2, before any input is read."""
    assert status == 2, err
    assert "Traceback" not in out and "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("pbvr render: error: argument " + option), err
    for needle in needles:
        assert str(needle) in lines[0], (needle, err)
    return lines[0]


def render_error(capfd, tmp_path, *args, output="bad.png"):
    out = tmp_path / output
    status, stdout, stderr = run_cli(capfd, "render", *args, *FAST, "-q", "-o", out)
    return status, stdout, stderr


def test_missing_file(capfd, tmp_path):
    path = tmp_path / "nosuch.bin"
    assert_one_line_error(*render_error(capfd, tmp_path, path), path, "no such file")
    assert_one_line_error(*run_cli(capfd, "info", path), path, "no such file")


def test_directory_input(capfd, tmp_path):
    assert_one_line_error(*render_error(capfd, tmp_path, tmp_path), tmp_path, "directory")


def test_unknown_extension(capfd, tmp_path):
    path = tmp_path / "mesh.foo"
    path.write_bytes(b"\0" * 64)
    assert_one_line_error(*render_error(capfd, tmp_path, path), path, ".foo", ".xyz")


def test_unknown_field(capfd, tmp_path, small_plot3d):
    line = assert_one_line_error(*render_error(capfd, tmp_path, small_plot3d, "--field", "temp"),
                                 small_plot3d, "'temp'")
    for name in ("density", "momentum", "energy"):
        assert name in line
    assert_one_line_error(*run_cli(capfd, "info", small_plot3d, "--field", "momentum:w"),
                          "momentum")


def test_unknown_colormap(capfd, tmp_path):
    line = assert_one_line_error(*render_error(capfd, tmp_path, "--colormap", "nosuchmap"),
                                 "nosuchmap")
    assert "viridis" in line


def test_missing_preset_file(capfd, tmp_path):
    path = tmp_path / "none.json"
    assert_one_line_error(*render_error(capfd, tmp_path, "--colormap", path), path)


@pytest.mark.parametrize("spec, why", [("0:2", "< 1"), ("abc", "T:ALPHA"),
                                       ("0.5:0.1,0.2:0.1", "increasing")])
def test_malformed_opacity(capfd, tmp_path, spec, why):
    assert_usage_error(*render_error(capfd, tmp_path, "--opacity", spec), "--opacity",
                       "opacity", repr(spec), why)


@pytest.mark.parametrize("spec", ["12", "0x5", "axb"])
def test_malformed_size(capfd, tmp_path, spec):
    out = tmp_path / "bad.png"
    status, stdout, stderr = run_cli(capfd, "render", "--size", spec, "-q", "-o", out)
    assert_usage_error(status, stdout, stderr, "--size", "size", repr(spec))
    assert not out.exists()


def test_malformed_range(capfd, tmp_path):
    assert_usage_error(*render_error(capfd, tmp_path, "--range", "5:1"), "--range", "range", "'5:1'")


def test_malformed_background(capfd, tmp_path):
    assert_usage_error(*render_error(capfd, tmp_path, "--background", "1,1"), "--background", "'1,1'")


@pytest.mark.parametrize("point", [(1.0, 0.0, 0.0), (1.0, 2.0, 3.0)])
def test_empty_mesh(capfd, tmp_path, plot3d_writer, small_plot3d_arrays, point):
    # One grid point: a valid grid and Q file, but no cells.
    one = {k: (v[..., :1, :1, :1] if k == "momentum" else v[:1, :1, :1])
           for k, v in small_plot3d_arrays.items()}
    for c, value in zip("xyz", point):
        one[c] = np.full_like(one[c], value)
    grid = plot3d_writer(tmp_path, one, name="one")
    assert_one_line_error(*run_cli(capfd, "info", grid), grid, "no cells")
    assert_one_line_error(*render_error(capfd, tmp_path, grid), grid, "no cells")


def test_nan_scalars(capfd, tmp_path, plot3d_writer, small_plot3d_arrays):
    arrays = dict(small_plot3d_arrays)
    density = arrays["density"].copy()
    density[2, 1, 1] = np.nan
    arrays["density"] = density
    grid = plot3d_writer(tmp_path, arrays, name="nan")
    assert_one_line_error(*render_error(capfd, tmp_path, grid), grid, "NaN", "density")
    status, out, err = run_cli(capfd, "info", grid)
    assert_one_line_error(status, out, err, "NaN")
    # Another field of the same file still renders.
    render(capfd, tmp_path, grid, "--field", "energy")


def test_truncated_grid(capfd, tmp_path, small_plot3d):
    data = small_plot3d.read_bytes()
    small_plot3d.write_bytes(data[:-7])
    assert_one_line_error(*render_error(capfd, tmp_path, small_plot3d), small_plot3d)
    assert_one_line_error(*run_cli(capfd, "info", small_plot3d), small_plot3d)


def test_truncated_q(capfd, tmp_path, small_plot3d):
    q = small_plot3d.with_name("boxq.bin")
    q.write_bytes(q.read_bytes()[:-40])
    assert_one_line_error(*render_error(capfd, tmp_path, small_plot3d), q)


def test_existing_foreign_output_needs_force(capfd, tmp_path):
    out = tmp_path / "mine.png"
    original = b"my precious, not an image written by pbvr\n"
    out.write_bytes(original)
    assert_one_line_error(*render_error(capfd, tmp_path, output="mine.png"), out, "--force")
    assert out.read_bytes() == original
    render(capfd, tmp_path, "--force", output="mine.png")
    assert pixels(out).shape == (48, 64, 3)


def test_own_output_is_replaced_without_force(capfd, tmp_path):
    first = render(capfd, tmp_path, "--seed", "1", output="again.png")
    before = first.read_bytes()
    render(capfd, tmp_path, "--seed", "2", output="again.png")
    assert first.read_bytes() != before


def test_foreign_npy_like_file_needs_force(capfd, tmp_path):
    out = tmp_path / "data.npy"
    out.write_bytes(b"not numpy")
    assert_one_line_error(*render_error(capfd, tmp_path, output="data.npy"), out)
    assert out.read_bytes() == b"not numpy"


def test_output_into_missing_directory(capfd, tmp_path):
    target = tmp_path / "missing" / "out.png"
    assert_one_line_error(*render_error(capfd, tmp_path, output="missing/out.png"),
                          target.parent, "does not exist")
    assert not target.parent.exists()


def test_bad_output_extension(capfd, tmp_path):
    assert_one_line_error(*render_error(capfd, tmp_path, output="out.jpg"), "out.jpg",
                          ".png")


@pytest.mark.parametrize("content, needle", [
    ({"position": [0, 0, 10], "focal_point": [0, 0, 0], "zoom": 2}, "zoom"),
    ({"focal_point": [0, 0, 0], "view_up": [0, 1, 0]}, "position"),
    ("{not json", "JSON"),
    ({"position": [0, 0], "focal_point": [0, 0, 0]}, "3"),
    ({"position": [0, 0, 0], "focal_point": [0, 0, 0]}, "focal point"),
])
def test_bad_camera_file(capfd, tmp_path, content, needle):
    cam = tmp_path / "cam.json"
    cam.write_text(content if isinstance(content, str) else json.dumps(content))
    assert_one_line_error(*render_error(capfd, tmp_path, "--camera", cam), cam, needle)


def test_missing_camera_file(capfd, tmp_path):
    cam = tmp_path / "nocam.json"
    assert_one_line_error(*render_error(capfd, tmp_path, "--camera", cam), cam)


def test_degenerate_cells_give_one_warning_line(capfd, tmp_path, plot3d_writer,
                                                small_plot3d_arrays):
    arrays = dict(small_plot3d_arrays)
    z = arrays["z"].copy()
    z[:, :, 1] = z[:, :, 0]  # the k = 0 layer of cells has no volume
    arrays["z"] = z
    grid = plot3d_writer(tmp_path, arrays, name="flat")
    for extra, skipped in (((), 4 * 3), (("--tetrahedra",), 6 * 4 * 3)):
        out = tmp_path / "flat.png"
        stats_path = tmp_path / "flat.json"
        status, stdout, err = run_cli(capfd, "render", grid, *extra, *FAST, "-q", "-o", out,
                                      "--stats", stats_path, "--force")
        assert status == 0 and "Traceback" not in stdout + err
        assert err.splitlines() == [f"pbvr: warning: {grid}: skipped {skipped} degenerate cells"]
        assert json.loads(stats_path.read_text())["skipped_cells"]["degenerate_cells"] == skipped
        assert_lit(pixels(out))


def test_absurd_particle_count_is_refused_quickly(tmp_path):
    # About 1e20 particles: refused from the estimate before any sampling.
    env = dict(os.environ, PBVR_NUM_THREADS="2")
    out = tmp_path / "never.png"
    proc = subprocess.run([sys.executable, "-m", "pbvr.cli", "render", "--particle-size", "1e-9",
                           *FAST, "-q", "-o", str(out)], capture_output=True, text=True,
                          timeout=60, env=env)
    assert_one_line_error(proc.returncode, proc.stdout, proc.stderr, "particles", "memory")
    assert not out.exists()


def test_usage_error_is_one_line(capfd, tmp_path):
    status, out, err = run_cli(capfd, "render", "--sampler", "nosuch")
    assert status == 2
    assert "Traceback" not in err and len(err.splitlines()) == 1 and "nosuch" in err


def test_errors_without_quiet_still_end_in_one_error_line(capfd, tmp_path, small_plot3d):
    status, out, err = run_cli(capfd, "render", small_plot3d, "--field", "temp", *FAST,
                               "-o", tmp_path / "x.png")
    assert status == 1 and "Traceback" not in out + err
    errors = [line for line in err.splitlines() if line.startswith("pbvr: error:")]
    assert len(errors) == 1 and "temp" in errors[0]
    assert err.splitlines()[-1] == errors[0]


def test_values_starting_with_a_minus_need_no_equals_sign(capfd, tmp_path):
    # argparse takes "-1:2" for an option; the command line joins it to its option, so a
    # range, a clip plane and a clip box with a negative first number read as with "=".
    for option, value, extra in [("--range", "-1:2.5", ()), ("--clip-plane", "-1,0,0,1,0,0", ()),
                                 ("--clip-box", "-5:10,-2:8,0:5", ()),
                                 ("--color-range", "-.5:3", ("--color-field", "energy"))]:
        spaced = render(capfd, tmp_path, option, value, *extra, output="spaced.png")
        joined = render(capfd, tmp_path, f"{option}={value}", *extra, output="joined.png")
        assert np.array_equal(np.asarray(Image.open(spaced)), np.asarray(Image.open(joined))), option
    # An abbreviation argparse takes (--ran for --range) takes it too.
    spaced = render(capfd, tmp_path, "--ran", "-1:2.5", output="abbreviated.png")
    joined = render(capfd, tmp_path, "--range=-1:2.5", output="joined.png")
    assert np.array_equal(np.asarray(Image.open(spaced)), np.asarray(Image.open(joined)))
    # A plain negative number was always a value, and still is.
    status, _, err = run_cli(capfd, "render", "--azimuth", "-30", "--elevation", "-.5", "--size", "16x16",
                             "--repetitions", "1", "-q", "-o", tmp_path / "a.png")
    assert status == 0, err
    # Only an option that takes a value takes it: a flag before "-1:2" leaves it a (bad) input.
    status, _, err = run_cli(capfd, "render", "--tetrahedra", "-1:2", "-o", tmp_path / "b.png")
    assert status != 0 and "Traceback" not in err


def test_a_closed_output_pipe_stops_quietly(tmp_path):
    # `pbvr info ... | head -1`: the reader closes the pipe; pbvr stops with the shell's SIGPIPE
    # status and no "internal error".
    r, w = os.pipe()
    os.close(r)
    try:
        proc = subprocess.run([sys.executable, "-c", "import sys; from pbvr.cli import main; sys.exit(main())",
                               "info", "--tetrahedra"], stdout=w, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(w)
    assert proc.returncode == 141, proc.stderr
    assert "internal error" not in proc.stderr and "Traceback" not in proc.stderr


def test_a_state_file_refuses_the_options_it_replaces_and_lends_its_camera(capfd, tmp_path):
    from types import SimpleNamespace

    from pbvr.scene import Scene

    base = Scene.from_args(SimpleNamespace(input=None, size="40x32", repetitions=2))
    cam = pbvr.Camera.default(pbvr.sample_mesh(), "perspective").orbit(35.0, 10.0, 1.2)
    state = tmp_path / "state.json"
    state.write_text(json.dumps(base.replace(camera=cam).to_dict()))
    from_state = render(capfd, tmp_path, "--state", state, output="state.png", fast=False)
    for extra in (["--azimuth", "10"], ["--size", "64x64"], ["--colormap", "turbo"], ["--field", "energy"],
                  ["--no-shading"]):
        status, out, err = run_cli(capfd, "render", "--state", state, *extra, "-o", tmp_path / "x.png")
        assert_one_line_error(status, out, err, str(state), extra[0])
        assert not (tmp_path / "x.png").exists()
    # --camera takes the camera of a state file: the same image as the state's own render.
    with_camera = render(capfd, tmp_path, "--camera", state, "--size", "40x32", "--repetitions", "2",
                         output="camera.png", fast=False)
    assert np.array_equal(pixels(from_state), pixels(with_camera))
    # A scene without a camera says so.
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps(base.to_dict()))
    assert_one_line_error(*run_cli(capfd, "render", "--camera", bare, "-o", tmp_path / "y.png"),
                          str(bare), "without a camera")


def test_stats_files_follow_the_output_rule_and_never_replace_an_input(capfd, tmp_path):
    # --stats replaces only a statistics file pbvr wrote (or with --force), and never a file the
    # run reads (a camera, a state), whatever --force says; checked before any work.
    cam = pbvr.Camera.default(pbvr.sample_mesh(tetrahedra=False)).orbit(20.0, 10.0)
    camera = tmp_path / "camera.json"
    camera.write_text(cam.to_json())
    kept = camera.read_text()
    for extra in ([], ["--force"]):
        status, out, err = run_cli(capfd, "render", *FAST, "--camera", camera, "--stats", camera,
                                   *extra, "-o", tmp_path / "a.png", "-q")
        assert_one_line_error(status, out, err, str(camera))
        assert camera.read_text() == kept and not (tmp_path / "a.png").exists()
    foreign = tmp_path / "notes.json"
    foreign.write_text('{"mine": true}\n')
    status, out, err = run_cli(capfd, "render", *FAST, "--stats", foreign, "-o", tmp_path / "b.png", "-q")
    assert_one_line_error(status, out, err, str(foreign), "--force")
    assert foreign.read_text() == '{"mine": true}\n' and not (tmp_path / "b.png").exists()
    stats = tmp_path / "stats.json"
    for _ in range(2):  # the second run replaces the first's file
        render(capfd, tmp_path, "--stats", stats, output="c.png")
        assert json.loads(stats.read_text())["pbvr_stats"] == 1
    render(capfd, tmp_path, "--stats", foreign, "--force", output="d.png")
    assert "particles" in json.loads(foreign.read_text())


def test_collections_that_name_themselves_or_each_other_fail_in_one_line(capfd, tmp_path):
    head = '<?xml version="1.0"?>\n'
    (tmp_path / "self.pvd").write_text(head + '<VTKFile type="Collection" version="0.1"><Collection>'
                                       '<DataSet timestep="0" file="self.pvd"/></Collection></VTKFile>\n')
    (tmp_path / "self.pvtu").write_text(head + '<VTKFile type="PUnstructuredGrid" version="0.1">'
                                        '<PUnstructuredGrid GhostLevel="0"><PPoints><PDataArray '
                                        'type="Float32" NumberOfComponents="3"/></PPoints>'
                                        '<Piece Source="self.pvtu"/></PUnstructuredGrid></VTKFile>\n')
    (tmp_path / "ping.vtm").write_text(head + '<VTKFile type="vtkMultiBlockDataSet" version="1.0">'
                                       '<vtkMultiBlockDataSet><DataSet index="0" file="pong.pvd"/>'
                                       '</vtkMultiBlockDataSet></VTKFile>\n')
    (tmp_path / "pong.pvd").write_text(head + '<VTKFile type="Collection" version="0.1"><Collection>'
                                       '<DataSet timestep="0" file="ping.vtm"/></Collection></VTKFile>\n')
    for name in ("self.pvd", "self.pvtu", "ping.vtm", "pong.pvd"):
        path = tmp_path / name
        assert_one_line_error(*run_cli(capfd, "info", path), str(path), "a cycle of collections")


def test_json_that_nests_too_deep_is_one_line_for_every_json_option(capfd, tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    for option in ("--camera", "--state", "--colormap"):
        status, out, err = run_cli(capfd, "render", option, deep, "-o", tmp_path / "x.png")
        assert_one_line_error(status, out, err, "deep.json", "nests too deep")


def test_compare_refuses_empty_nan_and_out_of_range_arrays(capfd, tmp_path):
    good = tmp_path / "good.npy"
    np.save(good, np.full((4, 5, 3), 0.5, np.float32))
    (tmp_path / "empty.npy").write_bytes(b"")
    bad = {"empty.npy": None, "nan.npy": np.where(np.arange(60).reshape(4, 5, 3) == 7, np.nan, 0.5),
           "big.npy": np.full((4, 5, 3), 300.0), "none.npy": np.zeros((0, 0, 3))}
    for name, arr in bad.items():
        if arr is not None:
            np.save(tmp_path / name, arr)
        assert_one_line_error(*run_cli(capfd, "compare", good, tmp_path / name), name)
    status, out, err = run_cli(capfd, "compare", good, good)
    assert status == 0 and "mean_rgb_distance 0 " in out, err


def test_an_unreadable_surface_file_is_one_line_and_prints_nothing_else(capfd, tmp_path):
    for name, data in (("empty.ply", b""), ("text.ply", b"hello\n"), ("empty.vtk", b"")):
        path = tmp_path / name
        path.write_bytes(data)
        status, out, err = run_cli(capfd, "render", *FAST, "-q", "--surface", path, "-o", tmp_path / "s.png")
        assert out == ""
        assert_one_line_error(status, out, err, name, "not a readable surface file")


def test_meshes_of_nan_points_or_no_extent_are_named_in_one_line(capfd, tmp_path):
    import meshio

    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    cells = [("tetra", np.array([[0, 1, 2, 3]]))]
    for name, pts, needle in (("nan.vtu", np.where(points == 1, np.nan, points), "NaN"),
                              ("point.vtu", np.zeros_like(points), "no extent")):
        path = tmp_path / name
        meshio.write(path, meshio.Mesh(pts, cells, point_data={"f": np.arange(4.0)}))
        for command in ("info", "render"):
            extra = ["-o", tmp_path / "x.png"] if command == "render" else []
            assert_one_line_error(*run_cli(capfd, command, path, *extra), str(path), needle)


@pytest.mark.parametrize("extra, needle", [(["--field", "nope"], "no field 'nope'"),
                                           (["--color-field", "nope"], "no field 'nope'"),
                                           (["--surface", "patch:inlet"], "patch 'inlet'"),
                                           (["--particle-size", "1e-6"], "fit in memory")])
def test_the_viewer_refuses_before_serving_what_its_first_frame_would(extra, needle):
    # One line and a non-zero exit, not a server whose page shows the error (a server would
    # run until the time limit: the test fails instead of hanging).
    pytest.importorskip("trame", reason="the viewer needs trame")
    proc = subprocess.run([sys.executable, "-c", "import sys; from pbvr.cli import main; sys.exit(main())",
                           "view", "--no-browser", "-q", "--port", "0", *extra],
                          capture_output=True, text=True, timeout=120)
    assert_one_line_error(proc.returncode, proc.stdout, proc.stderr, needle)


def test_a_pipe_as_input_is_refused_not_waited_on(tmp_path):
    # (in a child with a time limit: a read of the pipe would wait for a writer forever)
    fifo = tmp_path / "mesh.vtu"
    os.mkfifo(fifo)
    proc = subprocess.run([sys.executable, "-c", "import sys; from pbvr.cli import main; sys.exit(main())",
                           "info", str(fifo)], capture_output=True, text=True, timeout=120)
    assert_one_line_error(proc.returncode, proc.stdout, proc.stderr, str(fifo), "not a regular file")


def test_options_that_would_be_ignored_are_refused(capfd, tmp_path):
    out = tmp_path / "x.png"
    for extra, needle in ((["--subpixel", "0"], "sub-pixel level"), (["--field", ""], "field name"),
                          (["--time-step", "3"], "built-in sample")):
        assert_one_line_error(*run_cli(capfd, "render", *FAST, *extra, "-o", out), needle)
    particles = tmp_path / "p.pbvr"
    assert run_cli(capfd, "sample", *FAST, "-q", "-o", particles)[0] == 0
    assert_one_line_error(*run_cli(capfd, "render", particles, "--time-step", "0", "-o", out), "--time-step")
    assert not out.exists()


def test_a_vtk_camera_with_an_integer_projection_flag_and_a_state_with_an_orbit(capfd, tmp_path):
    # VTK writes parallel_projection as 0 or 1; a state's camera comes with its orbit and zoom.
    cam = pbvr.Camera.default(pbvr.sample_mesh(tetrahedra=False))
    data = json.loads(cam.to_json())
    data["parallel_projection"] = 0
    assert pbvr.Camera.from_dict(data) == cam
    data["parallel_projection"] = 1
    assert pbvr.Camera.from_dict(data).parallel_projection
    from types import SimpleNamespace

    from pbvr.scene import Scene

    scene = Scene.from_args(SimpleNamespace(input=None)).replace(camera=cam, azimuth=30.0, zoom=1.5)
    state = tmp_path / "state.json"
    state.write_text(json.dumps(scene.to_dict()))
    assert pbvr.Camera.from_json(state) == cam.orbit(30.0, 0.0, 1.5)
    # An explicit range beyond float32 is a usage error at once.
    status, out, err = run_cli(capfd, "render", "--range", "-3e39:1", "-o", tmp_path / "x.png")
    assert status == 2 and "float32" in err and len(err.strip().splitlines()) == 1


def test_a_view_too_close_is_refused_with_a_noise_target_too(capfd, tmp_path):
    # (pbvr.progressive draws the noise target's members: it checks the view as render does)
    for extra in ([], ["--target-noise", "0.01"]):
        status, out, err = run_cli(capfd, "render", "-q", "--size", "40x32", "--repetitions", "4", "--zoom", "400",
                                   *extra, "-o", tmp_path / "z.png")
        assert_one_line_error(status, out, err, "far side of the mesh")
        assert not (tmp_path / "z.png").exists()


def test_a_foreign_surface_file_fails_before_the_sampling(capfd, tmp_path):
    import meshio

    good = tmp_path / "tri.stl"
    meshio.write(good, meshio.Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float), [("triangle", np.array([[0, 1, 2]]))]))
    for name, data in (("empty.stl", b""), ("text.ply", b"hello\n"), ("bad.stl", b"\0" * 90),
                       ("page.vtp", b"not xml"), ("bad.off", b"3 1 0\n")):
        path = tmp_path / name
        path.write_bytes(data)
        status, out, err = run_cli(capfd, "render", *FAST, "--surface", path, "-o", tmp_path / "s.png")
        assert_one_line_error(status, out, err, name, "not a readable surface file")  # (no sampling line)
    for binary in (False, True):
        meshio.write(good, meshio.Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float),
                                       [("triangle", np.array([[0, 1, 2]]))]), binary=binary)
        render(capfd, tmp_path, "--surface", good, output="ok.png")
