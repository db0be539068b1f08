import json

import matplotlib
import numpy as np
import pytest

from pbvr.errors import OptionError, PbvrError
from pbvr.transfer import (
    BUILTIN_COLORMAPS,
    DEFAULT_OPACITY,
    PRESET_MAX_ALPHA,
    TransferFunction,
    colormap,
    parse_opacity,
    parse_range,
    parse_rgb,
    parse_size,
)

F32 = 1e-7  # float32 rounding of values in [0, 1]


def _points(pts):
    pts = np.asarray(pts, dtype=np.float64)
    return pts[:, 0], pts[:, 1:]


# ---------------------------------------------------------------- parse_opacity


def test_parse_opacity_reads_points_and_whitespace():
    assert parse_opacity("0:0,0.6:0.05,1:0.4") == [(0.0, 0.0), (0.6, 0.05), (1.0, 0.4)]
    assert parse_opacity(" 0 : 0 ,\t1:1e-1 ") == [(0.0, 0.0), (1.0, 0.1)]
    assert parse_opacity("0.5:0.2") == [(0.5, 0.2)]
    assert parse_opacity(DEFAULT_OPACITY) == [(0.0, 0.0), (1.0, 0.1)]


@pytest.mark.parametrize(
    "spec",
    [
        "",
        "   ",
        "0:0,",
        ",0:0",
        "a:b",
        "0:0:0",
        "0.5",
        "0.5:0.1,0.2:0.3",
        "0.5:0.1,0.5:0.3",
        "0:1.0",
        "0:1",
        "0:-0.1",
        "2:0.1",
        "-0.1:0.1",
        "0:nan",
        "inf:0.1",
        "0x1:0.1",
        "1_0:0.1",
    ],
)
def test_parse_opacity_rejects_malformed_specs(spec):
    with pytest.raises(OptionError) as info:
        parse_opacity(spec)
    msg = str(info.value)
    assert repr(spec) in msg
    assert "T:ALPHA,T:ALPHA,... e.g. 0:0,1:0.1" in msg
    assert "\n" not in msg
    assert isinstance(info.value, ValueError) and isinstance(info.value, PbvrError)


def test_parse_opacity_alpha_one_says_use_less_than_one():
    with pytest.raises(OptionError, match=r"< 1 \(e\.g\. 0\.999\)"):
        parse_opacity("0:0,1:1.0")


def test_opacity_points_list_follows_the_same_rules():
    tf = TransferFunction(opacity=[(0.0, 0.0), (1.0, 0.2)])
    assert tf.alpha(1.0) == pytest.approx(0.2, abs=F32)
    for bad in ([], [(0.0, 1.0)], [(0.5, 0.1), (0.2, 0.1)], [(0.0, "x")], [(0.0, 0.1, 0.2)]):
        with pytest.raises(OptionError):
            TransferFunction(opacity=bad)


# ---------------------------------------------------------------- tables and interpolation


def test_tables_have_the_core_layout():
    tf = TransferFunction()
    assert tf.colour_table.shape == (1024, 3) and tf.colour_table.dtype == np.float32
    assert tf.opacity_table.shape == (1024,) and tf.opacity_table.dtype == np.float32
    assert tf.colour_table.flags.c_contiguous and tf.opacity_table.flags.c_contiguous
    assert tf.resolution == 1024
    assert TransferFunction(resolution=7).opacity_table.shape == (7,)


def test_opacity_table_samples_the_control_points():
    spec = "0:0,0.6:0.05,1:0.4"
    tf = TransferFunction(opacity=spec)
    ts, alphas = _points(parse_opacity(spec))
    grid = np.arange(1024) / 1023
    np.testing.assert_allclose(tf.opacity_table, np.interp(grid, ts, alphas[:, 0]), atol=F32)
    assert tf.max_opacity == pytest.approx(0.4, abs=F32)


def test_alpha_matches_numpy_interp_when_points_lie_on_table_entries():
    # resolution 11: entries at 0, 0.1, ..., 1, so every control point is an entry
    spec = "0:0.02,0.3:0.05,0.6:0.01,0.8:0.5,1:0.4"
    tf = TransferFunction(opacity=spec, resolution=11)
    ts, alphas = _points(parse_opacity(spec))
    t = np.random.default_rng(1).random(1000)
    np.testing.assert_allclose(tf.alpha(t), np.interp(t, ts, alphas[:, 0]), atol=F32)
    # exactly the control values at the control points
    np.testing.assert_allclose(tf.alpha(ts), alphas[:, 0], atol=F32)


def test_alpha_at_default_resolution_is_within_the_kink_bound():
    # control points between table entries: the table's interpolant deviates from the
    # piecewise-linear function only in the interval holding a kink, by at most
    # |slope change| * h / 4 with h = 1 / (N - 1)
    spec = "0:0,0.3141:0.2,0.6:0.05,1:0.4"
    tf = TransferFunction(opacity=spec)
    ts, alphas = _points(parse_opacity(spec))
    a = alphas[:, 0]
    slopes = np.diff(a) / np.diff(ts)
    bound = np.abs(np.diff(slopes)).max() / 1023 / 4
    t = np.random.default_rng(2).random(1000)
    err = np.abs(tf.alpha(t) - np.interp(t, ts, a))
    assert err.max() <= bound + F32
    # control points at table entries (0 and 1) are exact
    np.testing.assert_allclose(tf.alpha([0.0, 1.0]), [0.0, 0.4], atol=F32)


def test_alpha_and_colour_are_the_tables_linear_interpolation():
    tf = TransferFunction("coolwarm", "0:0.3,0.25:0.02,1:0.2", resolution=64)
    grid = np.arange(64) / 63
    t = np.random.default_rng(3).random(1000)
    np.testing.assert_allclose(tf.alpha(t), np.interp(t, grid, tf.opacity_table), atol=1e-12)
    col = tf.colour(t)
    assert col.shape == (1000, 3)
    for k in range(3):
        np.testing.assert_allclose(col[:, k], np.interp(t, grid, tf.colour_table[:, k]), atol=1e-12)
    np.testing.assert_allclose(tf.alpha(grid), tf.opacity_table, atol=1e-12)
    np.testing.assert_allclose(tf.colour(grid), tf.colour_table, atol=1e-12)


def test_alpha_and_colour_are_vectorised_over_shapes():
    tf = TransferFunction()
    t = np.linspace(0, 1, 12).reshape(3, 4)
    assert tf.alpha(t).shape == (3, 4)
    assert tf.colour(t).shape == (3, 4, 3)
    assert np.ndim(tf.alpha(0.5)) == 0
    assert tf.colour(0.5).shape == (3,)
    assert np.isnan(tf.alpha(np.nan))


def test_clamping_outside_unit_interval():
    tf = TransferFunction("viridis", "0:0.05,1:0.3")
    assert tf.alpha(-3.0) == tf.alpha(0.0) == pytest.approx(0.05, abs=F32)
    assert tf.alpha(7.5) == tf.alpha(1.0) == pytest.approx(0.3, abs=F32)
    np.testing.assert_array_equal(tf.colour(-1e9), tf.colour_table[0])
    np.testing.assert_array_equal(tf.colour(2.0), tf.colour_table[-1])


def test_opacity_is_held_constant_outside_the_control_points():
    tf = TransferFunction(opacity="0.2:0.05,0.8:0.3", resolution=11)
    np.testing.assert_allclose(tf.alpha([0.0, 0.1, 0.2]), 0.05, atol=F32)
    np.testing.assert_allclose(tf.alpha([0.8, 0.9, 1.0]), 0.3, atol=F32)
    np.testing.assert_allclose(TransferFunction(opacity="0.4:0.07").opacity_table, 0.07, atol=F32)


def test_default_opacity_is_a_linear_ramp():
    tf = TransferFunction()
    t = np.linspace(0, 1, 101)
    np.testing.assert_allclose(tf.alpha(t), 0.1 * t, atol=F32)
    assert tf.max_opacity == pytest.approx(0.1, abs=F32)


def test_alpha_just_below_one_stays_below_one_in_float32():
    tf = TransferFunction(opacity="0:0.99999999")
    assert tf.max_opacity < 1.0


@pytest.mark.parametrize("resolution", [1, 0, -4, 2.5, True, "1024"])
def test_bad_resolution(resolution):
    with pytest.raises(OptionError):
        TransferFunction(resolution=resolution)


def test_from_tables_round_trip():
    src = TransferFunction("plasma", "0:0,0.5:0.2,1:0.05", resolution=33)  # 0.5 is an entry
    tf = TransferFunction.from_tables(src.colour_table, src.opacity_table)
    np.testing.assert_array_equal(tf.colour_table, src.colour_table)
    np.testing.assert_array_equal(tf.opacity_table, src.opacity_table)
    t = np.random.default_rng(4).random(200)
    np.testing.assert_array_equal(tf.alpha(t), src.alpha(t))
    assert tf.colour_table.dtype == np.float32 and tf.opacity_table.dtype == np.float32
    assert tf.max_opacity == pytest.approx(0.2, abs=F32)


@pytest.mark.parametrize(
    "colour, opacity",
    [
        (np.zeros((4, 2)), np.zeros(4)),
        (np.zeros((4, 3)), np.zeros(5)),
        (np.zeros((1, 3)), np.zeros(1)),
        (np.zeros((4, 3)), np.full(4, 1.0)),
        (np.zeros((4, 3)), np.full(4, -0.1)),
        (np.full((4, 3), 1.5), np.zeros(4)),
        (np.full((4, 3), np.nan), np.zeros(4)),
    ],
)
def test_from_tables_rejects_bad_tables(colour, opacity):
    with pytest.raises(OptionError):
        TransferFunction.from_tables(colour, opacity)


# ---------------------------------------------------------------- built-in colour maps


def test_viridis_endpoints_equal_matplotlib():
    cmap = matplotlib.colormaps["viridis"]
    tf = TransferFunction("viridis")
    np.testing.assert_allclose(tf.colour_table[0], cmap(0.0)[:3], atol=F32)
    np.testing.assert_allclose(tf.colour_table[-1], cmap(1.0)[:3], atol=F32)
    np.testing.assert_allclose(tf.colour(0.5), cmap(0.5)[:3], atol=5e-3)
    pts, opacity = colormap("viridis")
    assert opacity is None
    assert len(pts) == 256 and pts[0][0] == 0.0 and pts[-1][0] == 1.0


@pytest.mark.parametrize("name", [n for n in BUILTIN_COLORMAPS if n != "grayscale"])
def test_builtin_maps_follow_matplotlib(name):
    cmap = matplotlib.colormaps[name]
    tf = TransferFunction(name, resolution=256)
    expected = np.asarray(cmap(np.linspace(0, 1, 256)))[:, :3]
    np.testing.assert_allclose(tf.colour_table, expected, atol=F32)


def test_grayscale_is_black_to_white_and_monotone():
    tf = TransferFunction("grayscale")
    np.testing.assert_array_equal(tf.colour_table[0], [0, 0, 0])
    np.testing.assert_array_equal(tf.colour_table[-1], [1, 1, 1])
    c = tf.colour_table
    assert np.all(np.diff(c, axis=0) >= 0)
    assert np.all(np.diff(c[:, 0]) > 0)
    np.testing.assert_array_equal(c[:, 0], c[:, 1])
    np.testing.assert_array_equal(c[:, 0], c[:, 2])
    for alias in ("gray", "grey", "GrayScale"):
        np.testing.assert_array_equal(TransferFunction(alias).colour_table, c)


def test_unknown_colormap_lists_names():
    with pytest.raises(OptionError) as info:
        colormap("nosuchmap")
    msg = str(info.value)
    assert "'nosuchmap'" in msg
    for name in BUILTIN_COLORMAPS + ("gray", "grey"):
        assert name in msg
    assert ".json" in msg and "ParaView" in msg
    with pytest.raises(OptionError, match="viridis"):
        TransferFunction("nosuchmap")


# ---------------------------------------------------------------- ParaView presets


PRESET = {
    "Name": "Test Map",
    "ColorSpace": "Diverging",
    "NanColor": [1, 1, 0],
    "RGBPoints": [-5.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 1.0, 10.0, 1.0, 0.0, 0.0],
    "Points": [-5.0, 0.0, 0.5, 0.0, 5.0, 0.2, 0.5, 0.0, 10.0, 0.6, 0.5, 0.0],
}
# RGBPoints at -5, 0, 10 -> t = 0, 1/3, 1; Points at -5, 5, 10 -> t = 0, 2/3, 1
EXPECTED_T = [0.0, 1 / 3, 1.0]
EXPECTED_RGB = [(0, 0, 1), (1, 1, 1), (1, 0, 0)]
EXPECTED_OPACITY = ([0.0, 2 / 3, 1.0], [0.0, 0.2, 0.6])


def _write(tmp_path, doc, name="map.json"):
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return str(path)


def _check_preset_tables(tf):
    grid = np.arange(tf.resolution) / (tf.resolution - 1)
    rgb = np.asarray(EXPECTED_RGB, dtype=np.float64)
    for k in range(3):
        np.testing.assert_allclose(
            tf.colour_table[:, k], np.interp(grid, EXPECTED_T, rgb[:, k]), atol=F32
        )
    np.testing.assert_allclose(tf.opacity_table, np.interp(grid, *EXPECTED_OPACITY), atol=F32)


def test_paraview_preset_single_object(tmp_path):
    path = _write(tmp_path, PRESET)
    colour, opacity = colormap(path)
    np.testing.assert_allclose([p[0] for p in colour], EXPECTED_T, atol=1e-12)
    np.testing.assert_allclose([p[1:] for p in colour], EXPECTED_RGB, atol=1e-12)
    np.testing.assert_allclose(np.array(opacity).T, EXPECTED_OPACITY, atol=1e-12)
    _check_preset_tables(TransferFunction(path))


def test_paraview_preset_list_picks_first_or_named(tmp_path):
    other = {"Name": "Other", "RGBPoints": [0, 0, 1, 0, 1, 0, 1, 0]}
    path = _write(tmp_path, [other, PRESET])
    tf_first = TransferFunction(path)
    np.testing.assert_allclose(tf_first.colour_table, np.tile([0, 1, 0], (1024, 1)), atol=F32)
    # "Other" has no Points: the default opacity applies
    np.testing.assert_allclose(tf_first.alpha([0, 1]), [0, 0.1], atol=F32)
    _check_preset_tables(TransferFunction(path + ":Test Map"))
    _check_preset_tables(TransferFunction(path + ":test map"))
    with pytest.raises(OptionError) as info:
        colormap(path + ":Missing")
    assert "'Missing'" in str(info.value) and "'Test Map'" in str(info.value)


def test_paraview_preset_normalised_units_and_unsorted_points(tmp_path):
    doc = {"RGBPoints": [1.0, 1, 0, 0, 0.0, 0, 0, 1, 0.25, 1, 1, 1]}
    tf = TransferFunction(_write(tmp_path, doc), resolution=5)
    np.testing.assert_allclose(tf.colour_table[0], [0, 0, 1], atol=F32)
    np.testing.assert_allclose(tf.colour_table[1], [1, 1, 1], atol=F32)
    np.testing.assert_allclose(tf.colour_table[-1], [1, 0, 0], atol=F32)


def test_explicit_opacity_overrides_preset_points(tmp_path):
    path = _write(tmp_path, PRESET)
    tf = TransferFunction(path, opacity="0:0.3")
    np.testing.assert_allclose(tf.opacity_table, 0.3, atol=F32)
    tf = TransferFunction(path, opacity=DEFAULT_OPACITY)
    np.testing.assert_allclose(tf.alpha([0, 1]), [0, 0.1], atol=F32)


def test_preset_alpha_one_is_lowered(tmp_path):
    doc = {"RGBPoints": [0, 0, 0, 0, 1, 1, 1, 1], "Points": [0, 0, 0.5, 0, 1, 1.0, 0.5, 0]}
    tf = TransferFunction(_write(tmp_path, doc))
    assert tf.max_opacity == pytest.approx(PRESET_MAX_ALPHA, abs=F32)


@pytest.mark.parametrize(
    "content",
    [
        "{not json",
        "[]",
        "42",
        json.dumps({"Name": "x"}),
        json.dumps({"IndexedColors": [1, 0, 0]}),
        json.dumps({"RGBPoints": [0, 0, 0]}),
        json.dumps({"RGBPoints": [0, 0, 0, "red"]}),
        json.dumps({"RGBPoints": [0, 0, 0, 2.0, 1, 1, 1, 1]}),
        json.dumps({"RGBPoints": [3, 0, 0, 0, 3, 1, 1, 1]}),
        json.dumps({"RGBPoints": [0, 0, 0, 0, 1, 1, 1, 1], "Points": [0, 1.5, 0.5, 0]}),
    ],
)
def test_garbled_preset_names_the_path(tmp_path, content):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(OptionError) as info:
        colormap(str(path))
    assert str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_preset_names_the_path(tmp_path):
    path = str(tmp_path / "absent.json")
    with pytest.raises(OptionError) as info:
        colormap(path)
    assert path in str(info.value)
    with pytest.raises(OptionError) as info:
        colormap(path + ":Some Name")
    assert path in str(info.value)


# ---------------------------------------------------------------- other parsers


def test_parse_range():
    assert parse_range("0:1") == (0.0, 1.0)
    assert parse_range("-1.5:2e3") == (-1.5, 2000.0)
    assert parse_range(" -3 : -1e-2 ") == (-3.0, -0.01)


@pytest.mark.parametrize("spec", ["", "1", "1:1", "2:1", "0:inf", "nan:1", "a:b", "0:1:2", ":1"])
def test_parse_range_rejects(spec):
    with pytest.raises(OptionError, match="MIN:MAX") as info:
        parse_range(spec)
    assert repr(spec) in str(info.value)


def test_parse_size():
    assert parse_size("512x512") == (512, 512)
    assert parse_size("1920X1080") == (1920, 1080)
    assert parse_size("1x16384") == (1, 16384)


@pytest.mark.parametrize(
    "spec", ["", "512", "0x512", "512x0", "16385x10", "-1x5", "12.5x10", "axb", "5x5x5", "512*512"]
)
def test_parse_size_rejects(spec):
    with pytest.raises(OptionError, match="WxH") as info:
        parse_size(spec)
    assert repr(spec) in str(info.value)


def test_parse_rgb():
    assert parse_rgb("1,1,1") == (1.0, 1.0, 1.0)
    assert parse_rgb(" 0 , 0.5 ,1e-1") == (0.0, 0.5, 0.1)


@pytest.mark.parametrize("spec", ["", "1,1", "1,1,1,1", "255,0,0", "-0.1,0,0", "a,b,c", "1,,1"])
def test_parse_rgb_rejects(spec):
    with pytest.raises(OptionError, match="R,G,B") as info:
        parse_rgb(spec)
    assert repr(spec) in str(info.value)
