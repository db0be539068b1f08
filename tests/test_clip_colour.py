"""Clipping and a colour field (docs/CONVENTIONS.md items 21 and 23): pbvr.Clip, the API,
particle files, transfer-function edits and the command line.

Tolerances: positions are float32, so a particle within 1e-6 of a clip plane may fall on
either side of it once rounded (excluded from the exact comparisons); a linear colour field is
reproduced by the shape functions, so colour values match ``x + 2y`` at the float32 position
within 1e-5 relative.
"""

import json
from dataclasses import replace

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.errors import FieldError, OptionError, PbvrWarning
from pbvr.io.structured import split_hexahedra_to_tetrahedra

from conftest import build_box_mesh

ROUNDING = 1e-6


@pytest.fixture(scope="module")
def mesh():
    """A 6 x 6 x 6 box of hexahedra split into tetrahedra, the point field ``f``, the linear
    point field ``lin = x + 2y`` and a cell field ``column`` (the cell's centroid x)."""
    m = split_hexahedra_to_tetrahedra(build_box_mesh(
        dims=(7, 7, 7), point_data={"lin": lambda p: p[:, 0] + 2.0 * p[:, 1]}))
    start = m.offsets[:-1]
    x = m.points[m.connectivity, 0]
    m.cell_data["column"] = np.add.reduceat(x, start) / np.diff(m.offsets)
    return m


@pytest.fixture(scope="module")
def tf():
    return pbvr.TransferFunction("viridis", "0:0.05,1:0.3")


def depth(clip, positions):
    """The signed distance of each float32 position to the region's boundary (> 0 inside)."""
    x = np.asarray(positions, dtype=np.float64)
    return np.min([(x - np.asarray(p)) @ np.asarray(n) for p, n in clip.planes], axis=0)


# --- pbvr.Clip ------------------------------------------------------------------------------

def test_clip_parses_and_contains():
    assert pbvr.Clip.parse_plane("1,2,3,0,0,-2") == ((1.0, 2.0, 3.0), (0.0, 0.0, -2.0))
    assert pbvr.Clip.parse_box("0:1,-1:2.5,3:4") == ((0.0, -1.0, 3.0), (1.0, 2.5, 4.0))
    clip = pbvr.Clip(planes=[((0, 0, 0), (0, 0, -2))], box=((-1, -1, -1), (1, 1, 1)))
    assert len(clip.planes) == 7 and clip.planes[0] == ((0.0, 0.0, 0.0), (0.0, 0.0, -1.0))
    assert all(abs(np.linalg.norm(n) - 1) < 1e-15 for _, n in clip.planes)
    pts = np.array([[0.5, 0.5, -0.5], [0.5, 0.5, 0.5], [1.5, 0, -0.5], [0, 0, 0]])
    assert clip.contains(pts).tolist() == [True, False, False, True]
    assert clip.contains([0.0, 0.0, -1.0]) and not clip.contains([0.0, 0.0, -1.01])
    same = pbvr.Clip(planes=[((0, 0, 0), (0, 0, -1))], box=((-1, -1, -1), (1, 1, 1)))
    assert clip == same and clip.digest() == same.digest()
    assert pbvr.Clip(box=((-1, -1, -1), (1, 1, 2))).digest() != \
        pbvr.Clip(box=((-1, -1, -1), (1, 1, 1))).digest()
    assert pbvr.Clip.from_options(clip.to_options()) == clip


@pytest.mark.parametrize("text", ["1,2,3", "1,2,3,4,5,x", "0,0,0,0,0,0", "1,2,3,4,5,6,7",
                                  "nan,0,0,1,0,0"])
def test_malformed_planes_are_refused(text):
    with pytest.raises(OptionError, match="clip plane"):
        pbvr.Clip.parse_plane(text)


@pytest.mark.parametrize("text", ["0:1,0:1", "1:0,0:1,0:1", "0:1,0:1,a:b", "0-1,0:1,0:1"])
def test_malformed_boxes_are_refused(text):
    with pytest.raises(OptionError, match="clip box"):
        pbvr.Clip.parse_box(text)


# --- sampling -------------------------------------------------------------------------------

@pytest.mark.parametrize("sampler", ["poisson", "metropolis", "uniform"])
def test_a_clipped_set_is_the_unclipped_set_less_the_particles_outside(mesh, tf, sampler):
    clip = pbvr.Clip(planes=[((0.1, 1.4, 2.7), (1.0, -0.5, 0.4))], box=((-2, 0.3, 0), (2, 2.8, 9)))
    kw = dict(repetitions=5, sampler=sampler, seed=3, particle_size=0.03)
    full = pbvr.sample(mesh, "f", tf, **kw)
    clipped = pbvr.sample(mesh, "f", tf, clip=clip, **kw)
    assert clipped.stats["clipped_cells"] > 0 and clipped.stats["clipped_particles"] > 0
    assert clipped.options["clip"] == clip.to_options()
    assert 0 < len(clipped) < len(full)
    for m in range(full.repetitions):
        a, b = full.positions[full.member(m)], clipped.positions[clipped.member(m)]
        d = depth(clip, a)
        # Away from the planes the clipped member is exactly the unclipped one filtered.
        near = np.abs(d) < ROUNDING
        assert near.sum() <= 2
        keep = clip.contains(a) if not near.any() else None
        if keep is not None:
            np.testing.assert_array_equal(b, a[keep])
            np.testing.assert_array_equal(clipped.scalars[clipped.member(m)],
                                          full.scalars[full.member(m)][keep])
        assert np.all(depth(clip, b) > -ROUNDING)


def test_clip_keeping_everything_changes_no_particle(mesh, tf):
    lo, hi = mesh.bounds()
    everything = pbvr.Clip(box=(tuple(np.asarray(lo) - 1), tuple(np.asarray(hi) + 1)))
    a = pbvr.sample(mesh, "f", tf, repetitions=3, particle_size=0.05)
    b = pbvr.sample(mesh, "f", tf, repetitions=3, particle_size=0.05, clip=everything)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.normal_codes, b.normal_codes)
    assert b.stats["clipped_cells"] == 0 and b.stats["clipped_particles"] == 0


def test_colour_values_are_the_colour_field_at_the_particles(mesh, tf):
    plain = pbvr.sample(mesh, "f", tf, repetitions=4, particle_size=0.04)
    s = pbvr.sample(mesh, "f", tf, repetitions=4, particle_size=0.04, colour_field="lin")
    assert plain.colour_scalars is None and plain.colour_range is None
    assert s.colour_scalars.dtype == np.float32 and s.colour_scalars.shape == (len(s),)
    # The density, positions and normals follow f, not the colour field.
    np.testing.assert_array_equal(s.positions, plain.positions)
    np.testing.assert_array_equal(s.normal_codes, plain.normal_codes)
    want = s.positions[:, 0].astype(np.float64) + 2.0 * s.positions[:, 1]
    assert np.all(np.abs(s.colour_scalars - want) <= 1e-5 * np.maximum(np.abs(want), 1.0))
    lin = mesh.point_data["lin"]
    assert s.colour_range == (float(lin.min()), float(lin.max()))
    assert s.options["colour_field"] == "lin" and s.options["colour_field_location"] == "point"
    assert s.nbytes == 24 * len(s) and plain.nbytes == 20 * len(plain)
    given = pbvr.sample(mesh, "f", tf, repetitions=1, particle_size=0.04, colour_field="lin",
                        colour_range=(0, 3))
    assert given.colour_range == (0.0, 3.0)


def test_a_cell_colour_field_gives_the_cells_value(mesh, tf):
    s = pbvr.sample(mesh, "f", tf, repetitions=3, particle_size=0.04, colour_field="column")
    values = np.unique(mesh.cell_data["column"].astype(np.float32))
    assert np.isin(s.colour_scalars, values).all()
    # A tetrahedron's centroid is within a column width (1/3) of its particles.
    assert np.all(np.abs(s.colour_scalars - s.positions[:, 0]) <= 1.0 / 3.0 + ROUNDING)
    assert s.options["colour_field_location"] == "cell"


def test_bad_colour_options_are_refused(mesh, tf):
    with pytest.raises(FieldError, match="nope"):
        pbvr.sample(mesh, "f", tf, repetitions=1, colour_field="nope")
    with pytest.raises(OptionError, match="colour_field"):
        pbvr.sample(mesh, "f", tf, repetitions=1, colour_range=(0, 1))
    with pytest.raises(OptionError, match="pbvr.Clip"):
        pbvr.sample(mesh, "f", tf, repetitions=1, clip=[((0, 0, 0), (1, 0, 0))])


def test_rendering_colours_by_the_colour_scalars(mesh, tf):
    s = pbvr.sample(mesh, "f", tf, repetitions=4, particle_size=0.04, colour_field="lin")
    cam = pbvr.Camera.default(mesh).orbit(30, 20)
    image = pbvr.render(s, tf, camera=cam, size=(48, 40))
    as_scalars = replace(s, scalars=s.colour_scalars, scalar_range=s.colour_range,
                         colour_scalars=None, colour_range=None)
    np.testing.assert_array_equal(image, pbvr.render(as_scalars, tf, camera=cam, size=(48, 40)))
    uncoloured = replace(s, colour_scalars=None, colour_range=None)
    assert not np.array_equal(image, pbvr.render(uncoloured, tf, camera=cam, size=(48, 40)))
    r = pbvr.Renderer(tf, camera=cam, size=(48, 40))
    r.add(s)
    np.testing.assert_array_equal(r.image(), image)


# --- particle files -------------------------------------------------------------------------

def test_particle_file_round_trip_with_colour_scalars(mesh, tf, tmp_path):
    clip = pbvr.Clip(planes=[((0, 1.5, 0), (0, 1, 0))])
    s = pbvr.sample(mesh, "f", tf, repetitions=3, particle_size=0.04, colour_field="lin",
                    colour_range=(-1, 7), clip=clip)
    path = pbvr.save_particles(tmp_path / "c.pbvr", s)
    assert int.from_bytes(path.read_bytes()[8:12], "little") == 2
    back = pbvr.load_particles(path)
    np.testing.assert_array_equal(back.colour_scalars, s.colour_scalars)
    np.testing.assert_array_equal(back.positions, s.positions)
    assert back.colour_range == (-1.0, 7.0)
    assert back.options["colour_field"] == "lin" and back.options["clip"] == clip.to_options()
    # Without colour values a file keeps version 1 (the layout older readers know).
    plain = pbvr.save_particles(tmp_path / "p.pbvr", replace(s, colour_scalars=None, colour_range=None))
    assert int.from_bytes(plain.read_bytes()[8:12], "little") == 1
    assert pbvr.load_particles(plain).colour_scalars is None
    # A version 2 file without its colour range is refused.
    data = bytearray(path.read_bytes())
    at = data.find(b'"colour_range"')
    data[at:at + 14] = b'"colour_rangX"'
    (tmp_path / "bad.pbvr").write_bytes(bytes(data))
    with pytest.raises(pbvr.FormatError, match="colour_range"):
        pbvr.load_particles(tmp_path / "bad.pbvr")


# --- transfer-function edits ----------------------------------------------------------------

@pytest.mark.parametrize("in_place", [False, True])
def test_an_edit_keeps_the_clip_and_the_colours(mesh, in_place):
    clip = pbvr.Clip(planes=[((0.1, 1.4, 2.7), (1.0, -0.5, 0.4))])
    old_tf = pbvr.TransferFunction("viridis", "0:0.1,1:0.3")
    kw = dict(repetitions=4, particle_size=0.04, colour_field="lin", clip=clip)
    old = pbvr.sample(mesh, "f", old_tf, **kw)
    n_old, old_range = len(old), old.colour_range
    # A lowering (a pure thinning: in place without new memory) and a general edit.
    for spec in ("0:0.05,1:0.15", "0:0,0.5:0.6,1:0.05"):
        with_warnings = []
        with _no_warning(with_warnings):
            new = pbvr.sample(mesh, "f", pbvr.TransferFunction("viridis", spec), reuse=old,
                              in_place=in_place, **kw)
        assert "reuse" in new.stats, with_warnings
        assert new.colour_scalars is not None and new.colour_scalars.shape == (len(new),)
        want = new.positions[:, 0].astype(np.float64) + 2.0 * new.positions[:, 1]
        assert np.all(np.abs(new.colour_scalars - want) <= 1e-5 * np.maximum(np.abs(want), 1.0))
        assert np.all(depth(clip, new.positions) > -ROUNDING)
        assert new.colour_range == old_range
        old = new if not in_place else pbvr.sample(mesh, "f", old_tf, **kw)
    assert n_old > 0


class _no_warning:
    """Record the PbvrWarnings raised inside the block into ``into`` and fail on any."""

    def __init__(self, into):
        self.into = into

    def __enter__(self):
        import warnings

        self._cm = warnings.catch_warnings(record=True)
        self._seen = self._cm.__enter__()
        warnings.simplefilter("always")
        return self

    def __exit__(self, *exc):
        self._cm.__exit__(*exc)
        self.into.extend(str(w.message) for w in self._seen if issubclass(w.category, PbvrWarning))
        assert not self.into, self.into


def test_an_edit_with_another_clip_or_colour_field_resamples(mesh):
    old_tf = pbvr.TransferFunction("viridis", "0:0.1,1:0.3")
    new_tf = pbvr.TransferFunction("viridis", "0:0.05,1:0.3")
    kw = dict(repetitions=2, particle_size=0.05)
    clip = pbvr.Clip(planes=[((0, 1.5, 0), (0, 1, 0))])
    old = pbvr.sample(mesh, "f", old_tf, clip=clip, colour_field="lin", **kw)
    other = pbvr.Clip(planes=[((0, 1.0, 0), (0, 1, 0))])
    with pytest.warns(PbvrWarning, match="clip region differs"):
        new = pbvr.sample(mesh, "f", new_tf, reuse=old, clip=other, colour_field="lin", **kw)
    assert "reuse" not in new.stats and np.all(depth(other, new.positions) > -ROUNDING)
    with pytest.warns(PbvrWarning, match="colour field differs"):
        new = pbvr.sample(mesh, "f", new_tf, reuse=old, clip=clip, colour_field="f", **kw)
    assert "reuse" not in new.stats


# --- the command line -----------------------------------------------------------------------

def run_cli(capfd, *argv):
    try:
        status = main([str(a) for a in argv])
    except SystemExit as e:
        status = e.code
    out, err = capfd.readouterr()
    return status, out, err


FAST = ("--size", "48x40", "--repetitions", "2")


@pytest.fixture(scope="module")
def fin_middle():
    lo, hi = pbvr.sample_mesh().bounds()
    return [(a + b) / 2 for a, b in zip(lo, hi)]


def test_cli_render_clipped_and_coloured_blunt_fin(capfd, tmp_path, fin_middle):
    from PIL import Image

    px, py, pz = fin_middle
    images = {}
    for name, extra in [("plain", []), ("clipped", ["--clip-plane", f"{px},{py},{pz},1,0,0"]),
                        ("coloured", ["--color-field", "energy"]),
                        ("both", ["--clip-plane", f"{px},{py},{pz},1,0,0", "--color-field",
                                  "energy", "--color-range", "2:3"])]:
        out = tmp_path / f"{name}.png"
        status, stdout, stderr = run_cli(capfd, "render", *FAST, "--field", "density", *extra,
                                         "-o", out, "-q")
        assert status == 0, stderr
        with Image.open(out) as im:
            images[name] = np.asarray(im).copy()
    assert not np.array_equal(images["plain"], images["clipped"])
    assert not np.array_equal(images["plain"], images["coloured"])
    assert not np.array_equal(images["clipped"], images["both"])


def test_streamed_renders_clip_and_colour_like_the_stored_path(capfd, tmp_path, fin_middle):
    """--stream with a clip plane, a colour field, the cut face and an isosurface coloured by
    the colour field: the bits of the stored path, for the mesh read whole and in pieces."""
    from test_pieces import split

    px, py, pz = fin_middle
    opts = ("--size", "48x40", "--repetitions", "6", "--field", "density",
            "--clip-plane", f"{px},{py},{pz},1,0.2,0", "--color-field", "energy",
            "--surface", "clip", "--isosurface", "1:0.5", "-q")
    pvtu = split(pbvr.sample_mesh(tetrahedra=True), tmp_path / "pieces")
    images = {}
    for name, extra in [("stored", ["--tetrahedra"]), ("stream", ["--tetrahedra", "--stream",
                                                                  "--stream-members", "4"]),
                        ("pieces", [pvtu]), ("pieces-stream", [pvtu, "--stream"])]:
        out = tmp_path / f"{name}.npy"
        status, _, err = run_cli(capfd, "render", *extra, *opts, "-o", out)
        assert status == 0, err
        images[name] = np.load(out)
    for name in ("stream", "pieces", "pieces-stream"):
        np.testing.assert_array_equal(images[name], images["stored"], err_msg=name)


def test_a_noise_target_takes_clip_colour_and_surfaces(capfd, tmp_path, fin_middle):
    """--target-noise with a clip plane, a colour field and an isosurface coloured by it: the
    image of the members it stopped at, drawn from one set sampled with the same options, and
    --stats lists the surface."""
    from pbvr.surfaces import isosurface

    px, py, pz = fin_middle
    out, stats = tmp_path / "n.npy", tmp_path / "n.json"
    status, _, err = run_cli(capfd, "render", "--tetrahedra", "--size", "48x40", "--field",
                             "density", "--clip-plane", f"{px},{py},{pz},1,0.2,0",
                             "--color-field", "energy", "--isosurface", "1:0.5",
                             "--target-noise", "0.03", "--repetitions", "16", "--stats", stats,
                             "-o", out, "-q")
    assert status == 0, err
    data = json.loads(stats.read_text())
    k = data["repetitions"]
    assert 1 < k <= 16 and data["surfaces"][0]["surface"] == "isosurface 1"
    mesh = pbvr.sample_mesh(tetrahedra=True)
    tf = pbvr.TransferFunction()
    clip = pbvr.Clip(planes=[((px, py, pz), (1.0, 0.2, 0.0))])
    with pytest.warns(PbvrWarning):
        p = pbvr.sample(mesh, "density", tf, repetitions=16, size=(48, 40), clip=clip,
                        colour_field="energy")
    iso = isosurface(mesh, "density", 1.0, colour_field="energy").with_style(alpha=0.5, colour=None)
    np.testing.assert_array_equal(np.load(out), pbvr.render(p, tf, size=(48, 40), members=k,
                                                            surfaces=[iso]))


def test_cli_sample_then_render_keeps_the_colours(capfd, tmp_path, fin_middle):
    px, py, pz = fin_middle
    particles = tmp_path / "fin.pbvr"
    status, _, err = run_cli(capfd, "sample", *FAST, "--clip-box",
                             f"{px}:100,-100:100,-100:100", "--color-field", "energy",
                             "-o", particles, "-q")
    assert status == 0, err
    s = pbvr.load_particles(particles)
    assert s.colour_scalars is not None and np.all(s.positions[:, 0] >= px - ROUNDING)
    assert s.options["colour_field"] == "energy"
    status, _, err = run_cli(capfd, "render", particles, "--size", "48x40", "--color-range",
                             "2:3", "-o", tmp_path / "f.png", "-q")
    assert status == 0, err
    status, _, err = run_cli(capfd, "render", particles, "--color-field", "energy",
                             "-o", tmp_path / "g.png", "-q")
    assert status == 1 and "--color-field" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("command", ["render", "sample", "view"])
@pytest.mark.parametrize("bad", [["--clip-plane", "1,2,3"], ["--clip-plane", "0,0,0,0,0,0"],
                                 ["--clip-box", "1:0,0:1,0:1"], ["--clip-box", "0:1"],
                                 ["--color-range", "3"], ["--color-range", "2:1"]])
def test_malformed_options_are_one_line_usage_errors(capfd, tmp_path, command, bad):
    output = [] if command == "view" else ["-o", tmp_path / "x.png"]
    status, out, err = run_cli(capfd, command, *bad, *output)
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and bad[0] in lines[0], err


def test_cli_help_explains_the_normal(capfd):
    status, out, _ = run_cli(capfd, "render", "--help")
    assert status == 0
    text = " ".join(out.split())
    assert "--clip-plane" in text and "the side the normal (NX,NY,NZ) points to" in text


def test_cli_unknown_colour_field_is_one_line(capfd, tmp_path):
    status, _, err = run_cli(capfd, "render", *FAST, "--color-field", "nope", "-o",
                             tmp_path / "x.png", "-q")
    assert status == 1 and "nope" in err and len(err.strip().splitlines()) == 1


def test_the_viewer_engine_samples_clipped_and_coloured(fin_middle):
    from pbvr.scene import Scene
    from pbvr.viewer.engine import ViewEngine

    px, py, pz = fin_middle
    scene = Scene(repetitions=2, size=(48, 40), field="density",
                  clip_planes=(f"{px},{py},{pz},1,0,0",), colour_field="energy")
    assert scene.clip.planes[0][1] == (1.0, 0.0, 0.0)
    assert Scene.from_dict(scene.to_dict()) == scene
    engine = ViewEngine(scene)
    try:
        engine.request()
        assert engine.wait_idle() and engine.error is None, engine.error
        sets = list(engine._sets)
        assert sets and all(s.colour_scalars is not None for s in sets)
        assert all(np.all(s.positions[:, 0] >= px - ROUNDING) for s in sets)
    finally:
        engine.close()


def test_cli_reference_takes_the_clip_and_the_colour_field(capfd, tmp_path, fin_middle):
    from PIL import Image

    px, py, pz = fin_middle
    small = ("--size", "24x20", "--supersample", "1")
    images = {}
    for name, extra in [("plain", []), ("clipped", ["--clip-plane", f"{px},{py},{pz},1,0,0"]),
                        ("coloured", ["--color-field", "energy"])]:
        out = tmp_path / f"{name}.png"
        status, _, err = run_cli(capfd, "reference", *small, "--field", "density", *extra,
                                 "-o", out, "-q")
        assert status == 0, err
        with Image.open(out) as im:
            images[name] = np.asarray(im).copy()
    assert not np.array_equal(images["plain"], images["clipped"])
    assert not np.array_equal(images["plain"], images["coloured"])
    status, _, err = run_cli(capfd, "reference", "--clip-box", "1:0,0:1,0:1", "-o",
                             tmp_path / "x.png")
    assert status == 2 and len(err.strip().splitlines()) == 1


def test_stats_count_the_colour_values_in_the_bytes_per_particle(capfd, tmp_path):
    stats = {}
    for name, extra in (("plain", []), ("coloured", ["--color-field", "energy"])):
        path = tmp_path / f"{name}.json"
        status, _, err = run_cli(capfd, "render", "--size", "32x24", "--repetitions", "2", "-q",
                                 *extra, "--stats", path, "-o", tmp_path / f"{name}.png")
        assert status == 0, err
        stats[name] = json.loads(path.read_text())
    assert stats["plain"]["bytes_per_particle"] == 20
    assert stats["coloured"]["bytes_per_particle"] == 24
    assert stats["coloured"]["particle_bytes"] == 24 * stats["coloured"]["particles"]
