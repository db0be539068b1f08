"""Annotations (pbvr.annotate): the scalar bar's colours against matplotlib's own colour map
at the ticks, the opacity ramp drawn over it, text where it belongs, the triad's axes
following the camera, crisp text at two sizes, the PNG text chunks (read back with Pillow),
and ``pbvr render --colorbar --axes --title`` (whose pixels without them stay the render's)."""

import numpy as np
import pytest
from matplotlib import colormaps
from PIL import Image

import pbvr
from pbvr import annotate
from pbvr.cli import main
from pbvr.errors import OptionError
from pbvr.output import png_text, save_image

RANGE = (-2.0, 3.0)


def black(h=360, w=480):
    return np.zeros((h, w, 3), dtype=np.float32)


def ink(image, threshold=0.5):
    """Where a pixel is bright (text or lines on black)."""
    return image.max(axis=2) > threshold


@pytest.mark.parametrize("position", annotate.POSITIONS)
def test_bar_colours_are_the_colour_map_at_the_ticks(position):
    tf = pbvr.TransferFunction("viridis", "0:0,1:0.4")
    out = annotate.colorbar(black(), tf, "pressure", RANGE, position)
    x0, y0, x1, y1 = annotate.colorbar_box(out.shape, "pressure", RANGE, position)
    vertical = position in ("left", "right")
    length = (y1 - y0) if vertical else (x1 - x0)
    reference = colormaps["viridis"]
    checked = 0
    for v in annotate.ticks(*RANGE):
        t = (v - RANGE[0]) / (RANGE[1] - RANGE[0])
        i = min(int(t * length), length - 1)  # the pixel along the bar that shows t
        # A pixel across the bar away from the opacity line (alpha/max = t here: the ramp
        # is linear; the line runs from the left edge (vertical) or the bottom edge
        # (horizontal) at alpha 0 to the other edge at the top opacity).
        if vertical:
            pixel = out[y1 - 1 - i, x1 - 2 if t <= 0.5 else x0 + 1]
        else:
            pixel = out[y0 + 1 if t <= 0.5 else y1 - 2, x0 + i]
        expected = np.asarray(reference(t)[:3])
        # One pixel of the bar spans 1/length in t; viridis changes by at most ~1.7 per unit.
        assert np.abs(pixel - expected).max() < 1.7 / length + 0.01, (position, v)
        checked += 1
    assert checked >= 3


def test_bar_draws_the_opacity_ramp_over_the_colours():
    """A ramp that is 0 up to t = 0.5 and rises to the top: the light line runs along the
    bar's left edge in its lower half and leaves it in its upper half."""
    tf = pbvr.TransferFunction("grayscale", "0:0,0.5:0,1:0.2")
    out = annotate.colorbar(black(), tf, "f", RANGE, "right")
    x0, y0, x1, y1 = annotate.colorbar_box(out.shape, "f", RANGE, "right")
    length = y1 - y0
    bar = out[y0:y1, x0:x1]
    plain = tf.colour((np.arange(length)[::-1] + 0.5) / length)[:, None, :]
    line = np.abs(bar - plain).max(axis=2) > 0.2  # where the line covers the ramp
    low = line[int(0.75 * length)]  # a row in the lower half (t = 0.25)
    top = line[int(0.05 * length)]  # near the top (t = 0.95: alpha/max = 0.9)
    width = x1 - x0
    assert low[:width // 3].any() and not low[width // 2:].any()
    assert top[width // 2:].any() and not top[:width // 4].any()


def test_bar_labels_and_name_sit_beside_and_above_the_bar():
    out = annotate.colorbar(black(), pbvr.TransferFunction(), "temperature", RANGE, "right")
    x0, y0, x1, y1 = annotate.colorbar_box(out.shape, "temperature", RANGE, "right")
    bright = ink(out)
    bright[y0:y1, x0:x1] = False  # the ramp itself (the viridis top is bright)
    right = bright[y0 - 10:y1 + 10, x1 + 3:]
    assert right.sum() > 50  # tick labels to the right of the bar
    assert bright[:y0 - 2, x0 - 5:].sum() > 30  # the name above it
    assert not bright[y0 - 2:, :x0 - 10].any()  # nothing left of it (below the name)
    assert not bright[y1 + 20:].any()  # nothing below it


def test_title_and_label_draw_where_asked():
    out = annotate.title(black(), "Blunt Fin")
    rows, cols = np.nonzero(ink(out))
    assert rows.max() < 0.15 * out.shape[0]
    assert abs(0.5 * (cols.min() + cols.max()) - out.shape[1] / 2) < 4
    lab = annotate.label(black(), "t = 0.25", "bottom-right")
    rows, cols = np.nonzero(ink(lab))
    assert rows.min() > 0.8 * lab.shape[0] and cols.min() > 0.6 * lab.shape[1]


def test_text_contrasts_with_what_is_under_it():
    white = np.ones((200, 300, 3), dtype=np.float32)
    out = annotate.title(white, "Title")
    assert out.min() < 0.1  # black text on white
    assert annotate.title(black(200, 300), "Title").max() > 0.9  # white on black


@pytest.mark.parametrize("scale", [1, 4])
def test_text_is_crisp_and_scales_with_the_image(scale):
    h, w = 120 * scale, 160 * scale
    out = annotate.title(black(h, w), "Hg")
    rows = np.nonzero(ink(out, 0.05).any(axis=1))[0]
    height = rows.max() - rows.min() + 1
    expected = 1.25 * annotate.sizes((h, w))["font"]
    assert 0.6 * expected < height < 1.3 * expected
    # Rasterised at its own size: fully covered pixels exist, not a blurred upscaled bitmap.
    assert (out.max(axis=2) > 0.99).sum() >= 4 * scale


def test_axes_follow_the_camera():
    def centres(camera):
        out = annotate.axes(black(), camera)
        r, g, b = out[..., 0], out[..., 1], out[..., 2]
        red = np.argwhere((r > 0.6) & (g < 0.5) & (b < 0.5))
        green = np.argwhere((g > 0.6) & (r < 0.5) & (b < 0.5))
        return red.mean(axis=0), green.mean(axis=0), out

    front = pbvr.Camera((0.0, 0.0, 5.0), (0.0, 0.0, 0.0))  # looking down -z, y up
    red, green, out = centres(front)
    assert red[1] > green[1] + 5  # x to the right of y
    assert green[0] < red[0] - 5  # y above x (smaller row)
    assert red[0] > 0.6 * out.shape[0] and red[1] < 0.4 * out.shape[1]  # lower left
    back = front.orbit(azimuth=180.0)  # from behind: x points left
    red_b, green_b, _ = centres(back)
    assert red_b[1] < green_b[1] - 5


def test_annotations_leave_the_input_alone_and_check_their_arguments():
    image = np.random.default_rng(0).random((64, 80, 3)).astype(np.float32)
    before = image.copy()
    annotate.colorbar(image, pbvr.TransferFunction(), "f", RANGE)
    annotate.axes(image, pbvr.Camera((0, 0, 1), (0, 0, 0)))
    assert np.array_equal(image, before)
    assert annotate.annotate(image) is image
    with pytest.raises(OptionError, match="position"):
        annotate.colorbar(image, pbvr.TransferFunction(), "f", RANGE, "middle")
    with pytest.raises(OptionError, match="range"):
        annotate.colorbar(image, pbvr.TransferFunction(), "f", (1.0, 1.0))
    with pytest.raises(OptionError, match="H, W, 3"):
        annotate.title(np.zeros((4, 4)), "x")


def test_png_text_chunks_read_back(tmp_path):
    text = png_text("pressure", (0.1, 2.5), colour_field="T", colour_range=(300.0, 400.0),
                    title="Case A", time=0.75)
    path = save_image(tmp_path / "a.png", black(8, 8), text=text)
    with Image.open(path) as im:
        got = dict(im.text)
    assert got["Software"] == "pbvr"
    assert got["Field"] == "pressure" and got["Scalar range"] == "0.1:2.5"
    assert got["Colour field"] == "T" and got["Colour range"] == "300.0:400.0"
    assert got["Title"] == "Case A" and float(got["Time"]) == 0.75


def _render(tmp_path, name, *extra):
    out = tmp_path / name
    status = main(["render", "--size", "96x72", "--repetitions", "2", *extra, "-o", str(out),
                   "-q"])
    assert status == 0
    return out


def test_render_annotates_only_when_asked_and_records_the_field(tmp_path):
    plain = _render(tmp_path, "plain.png", "--range", "0.9:3")
    marked = _render(tmp_path, "marked.png", "--range", "0.9:3", "--colorbar", "--axes",
                     "--title", "T")
    raw = _render(tmp_path, "raw.npy", "--range", "0.9:3")
    with Image.open(plain) as a, Image.open(marked) as b:
        pa, pb = np.asarray(a, dtype=np.int32), np.asarray(b, dtype=np.int32)
        assert a.text["Field"] == "density" and a.text["Scalar range"] == "0.9:3.0"
        assert b.text["Title"] == "T"
    # Without the options the PNG is the render's own image (the .npy's values, 8-bit).
    expected = (np.clip(np.load(raw), 0, 1) * 255 + 0.5).astype(np.int32)
    assert np.array_equal(pa, expected)
    # With them: the bar on the right, the triad lower left, the title on top changed pixels.
    changed = np.abs(pa - pb).max(axis=2) > 40
    h, w = changed.shape
    assert changed[:, int(0.7 * w):].sum() > 60
    assert changed[int(0.6 * h):, :int(0.35 * w)].sum() > 10
    assert changed[:int(0.15 * h), int(0.3 * w):int(0.7 * w)].sum() > 5


def test_time_label_needs_time_steps(tmp_path, capsys):
    status = main(["render", "--time-label", "-o", str(tmp_path / "x.png"), "-q"])
    assert status != 0
    assert "--time-steps" in capsys.readouterr().err


def test_time_series_frames_carry_their_time(tmp_path):
    from test_time_series import moving_series

    path = moving_series(tmp_path, n=2)
    plain, labelled = tmp_path / "plain", tmp_path / "labelled"
    fast = ["--size", "120x90", "--repetitions", "2", "-q"]
    assert main(["render", str(path), "--time-steps", "all", *fast, "-o", f"{plain}/"]) == 0
    assert main(["render", str(path), "--time-steps", "all", *fast, "--time-label",
                 "--colorbar", "-o", f"{labelled}/"]) == 0
    for k, t in enumerate((0.0, 1.0)):
        name = f"step_{k:04d}.png"
        with Image.open(plain / name) as a, Image.open(labelled / name) as b:
            assert b.text["Time"] == repr(t) and b.text["Field"] == "f"
            assert b.text["Scalar range"] == a.text["Scalar range"] == "0.0:13.0"  # f = 10 t + x, x up to 3 at step 1
            pa, pb = np.asarray(a, dtype=np.int32), np.asarray(b, dtype=np.int32)
        changed = np.abs(pa - pb).max(axis=2) > 40
        assert changed[:20, :40].sum() > 10  # "t = ..." in the top-left corner
        expected = annotate.label(np.asarray(pa, np.float32) / 255, f"t = {t:.6g}")
        # The label drawn over the plain frame: the labelled frame's top-left corner.
        got = np.asarray(pb[:20, :40], np.float32) / 255
        assert np.abs(got - expected[:20, :40]).max() <= 1.5 / 255


def test_under_mpiexec_the_annotations_are_the_single_process_ones(tmp_path):
    """2 ranks write the serial annotated PNG: with the field, range and camera given, and with
    the defaults (the ranks resolve the one plan of the whole mesh: its default field, range
    and view)."""
    import json
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    pytest.importorskip("mpi4py", reason="mpi4py is missing (pip install 'pbvr[mpi]')")
    bin_dir = Path(sys.executable).parent
    mpiexec = shutil.which("mpiexec", path=str(bin_dir)) or shutil.which("mpiexec")
    if mpiexec is None:
        pytest.skip("no mpiexec (pip install mpich)")
    camera = tmp_path / "camera.json"
    camera.write_text(json.dumps({"position": [3.0, 4.0, 40.0], "focal_point": [3.0, 4.0, 3.0],
                                  "view_up": [0.0, 1.0, 0.0]}))
    base = [str(bin_dir / "pbvr"), "render", "--size", "96x72", "--repetitions", "4", "-q",
            "--colorbar", "--axes"]
    for given in (["--field", "density", "--range", "0.9:3", "--camera", str(camera)], []):
        images = []
        for name, prefix in (("serial", []), ("ranks", [mpiexec, "-n", "2"])):
            out = tmp_path / f"{name}.png"
            done = subprocess.run(prefix + base + given + ["-o", str(out)], capture_output=True,
                                  text=True, timeout=300)
            assert done.returncode == 0, done.stderr
            with Image.open(out) as im:
                images.append((np.asarray(im).copy(), dict(im.text)))
        np.testing.assert_array_equal(images[0][0], images[1][0], err_msg=str(given))
        assert images[0][1] == images[1][1]
        assert images[0][1].get("Field") == "density"


def test_colorbar_before_the_input_takes_its_default_position(tmp_path):
    from pbvr.cli import default_colorbar_position
    from pbvr.io.vtu import write_vtu

    from conftest import build_box_mesh

    assert default_colorbar_position(["render", "--colorbar", "m.vtu"]) == \
        ["render", "--colorbar=right", "m.vtu"]
    assert default_colorbar_position(["render", "--colorbar", "top", "m.vtu"]) == \
        ["render", "--colorbar", "top", "m.vtu"]
    assert default_colorbar_position(["render", "--colorbar", "-q"]) == \
        ["render", "--colorbar", "-q"]
    mesh = tmp_path / "box.vtu"
    write_vtu(mesh, build_box_mesh())
    out = tmp_path / "box.png"
    assert main(["render", "--colorbar", str(mesh), "--size", "320x240", "--repetitions", "2",
                 "--field", "f", "-o", str(out), "-q"]) == 0
    with Image.open(out) as im:
        assert im.text["Field"] == "f"
        lo, hi = map(float, im.text["Scalar range"].split(":"))
        pixels = np.asarray(im, dtype=np.float32) / 255
    x0, y0, x1, y1 = annotate.colorbar_box(pixels.shape, "f", (lo, hi), "right")
    assert x0 > 0.6 * pixels.shape[1]
    # The colour map from the bar's bottom (t near 0, the opacity line at its left edge) to
    # its top (the line at its right edge).
    viridis, length = colormaps["viridis"], y1 - y0
    t_low, t_high = 2.5 / length, 1 - 2.5 / length  # rows y1 - 3 and y0 + 2
    assert np.abs(pixels[y1 - 3, x1 - 2] - viridis(t_low)[:3]).max() < 0.02
    assert np.abs(pixels[y0 + 2, x0 + 1] - viridis(t_high)[:3]).max() < 0.02


@pytest.mark.parametrize("shape", [(1, 1), (12, 9), (30, 200), (200, 30)])
def test_small_and_narrow_images_are_annotated_without_error(shape):
    """What does not fit is cut at the image's edges."""
    image = black(*shape)
    tf = pbvr.TransferFunction()
    for position in annotate.POSITIONS:
        assert annotate.colorbar(image, tf, "field", RANGE, position).shape == image.shape
    camera = pbvr.Camera((0.0, 0.0, 5.0), (0.0, 0.0, 0.0))
    assert annotate.axes(image, camera).shape == image.shape
    assert annotate.title(image, "A title").shape == image.shape
    assert annotate.label(image, "t = 1", "bottom-right").shape == image.shape
