"""The streaming engine from Python: member ranges, the persistent Renderer and its film,
progressive rendering, the noise estimate and --target-noise, the mesh handle, the scene, and
pieces streamed into a sink. Every comparison with the one-shot path is bit for bit."""

import json
import warnings

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.plan import inputs
from pbvr.scene import Scene

SIZE = (96, 72)
TF = pbvr.TransferFunction("coolwarm", "0:0,0.3:0.05,1:0.3")


@pytest.fixture(scope="module")
def mesh():
    """The Blunt Fin as hexahedra (37,479 cells)."""
    return pbvr.sample_mesh(tetrahedra=False)


@pytest.fixture(scope="module")
def full(mesh):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        return pbvr.sample(mesh, "density", TF, repetitions=144, seed=3, size=SIZE)


def quiet_sample(mesh, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        return pbvr.sample(mesh, "density", TF, size=SIZE, **kw)


def camera(mesh):
    return pbvr.Camera.default(mesh).orbit(-40, 25)


# --- member ranges --------------------------------------------------------------------------

@pytest.mark.parametrize("a, b", [(16, 48), (5, 23), (0, 1), (143, 144), (31, 33)])
def test_member_range_is_that_slice_of_the_full_set(mesh, full, a, b):
    part = quiet_sample(mesh, repetitions=144, seed=3, members=range(a, b))
    assert part.first_member == a and part.repetitions == b - a
    assert list(part.members) == list(range(a, b))
    lo, hi = full.member_offsets[a], full.member_offsets[b]
    np.testing.assert_array_equal(part.member_offsets, full.member_offsets[a:b + 1] - lo)
    for name in ("positions", "scalars", "normal_codes"):
        np.testing.assert_array_equal(getattr(part, name), getattr(full, name)[lo:hi])
    np.testing.assert_array_equal(part.member_index, full.member_index[lo:hi])


@pytest.mark.parametrize("members", [range(3, 3), range(0, 145), range(-1, 4), range(0, 10, 2),
                                     "all"])
def test_bad_member_ranges_are_refused(mesh, members):
    with pytest.raises(pbvr.OptionError):
        quiet_sample(mesh, repetitions=144, members=members)


# --- the renderer ---------------------------------------------------------------------------

def test_batches_and_merged_films_give_the_one_shot_bits(mesh, full):
    cam = camera(mesh)
    bg = (0.1, 0.1, 0.2)
    expected = pbvr.render(full, TF, camera=cam, size=SIZE, background=bg)
    r = pbvr.Renderer(TF, camera=cam, size=SIZE, background=bg)
    for batch in (range(0, 2), range(2, 40), range(40, 144)):
        r.add(full, batch)
    assert r.members == 144 and r.member_ranges == [range(0, 144)]
    np.testing.assert_array_equal(r.image(), expected)
    low = pbvr.Renderer(TF, camera=cam, size=SIZE, background=bg).add(full, range(0, 64))
    high = pbvr.Renderer(TF, camera=cam, size=SIZE, background=bg).add(full, range(64, 144))
    assert not np.array_equal(low.image(), expected)
    np.testing.assert_array_equal(pbvr.Renderer(TF, camera=cam, size=SIZE, background=bg)
                                  .merge(high).merge(low).image(), expected)
    np.testing.assert_array_equal(low.merge(high).image(), expected)
    # pbvr.render of a member range draws that range (its first k with members=k).
    part = quiet_sample(mesh, repetitions=144, seed=3, members=range(40, 60))
    np.testing.assert_array_equal(
        pbvr.render(part, TF, camera=cam, size=SIZE, background=bg, members=5),
        pbvr.Renderer(TF, camera=cam, size=SIZE, background=bg).add(full, range(40, 45)).image())
    # Members sampled apart add up as well.
    r = pbvr.Renderer(TF, camera=cam, size=SIZE, background=bg)
    for a, b in ((0, 10), (10, 144)):
        r.add(quiet_sample(mesh, repetitions=144, seed=3, members=range(a, b)))
    np.testing.assert_array_equal(r.image(), expected)


def test_uint8_images_have_the_bits_of_to_uint8(mesh, full):
    """Renderer.image_uint8 against pbvr.output.to_uint8(Renderer.image()): an empty renderer, a
    narrow film (a few members, a light background), a film widened by a merge past its
    32-bit bound at sub-pixel level 16, and a frame with a surface."""
    from pbvr.output import to_uint8
    from pbvr.surfaces import Surface

    cam = camera(mesh)
    bg = (0.9, 0.35, 0.1)
    r = pbvr.Renderer(TF, camera=cam, size=SIZE, background=bg)
    np.testing.assert_array_equal(r.image_uint8(), to_uint8(r.image()))
    r.add(full, range(0, 3))
    got = r.image_uint8()
    assert got.dtype == np.uint8 and got.shape == (SIZE[1], SIZE[0], 3)
    np.testing.assert_array_equal(got, to_uint8(r.image()))
    assert len(np.unique(got)) > 50
    sub = quiet_sample(mesh, repetitions=20, seed=4, subpixel=16)
    a = pbvr.Renderer(TF, camera=cam, size=SIZE, background=bg).add(sub, range(0, 10))
    b = pbvr.Renderer(TF, camera=cam, size=SIZE, background=bg).add(sub, range(10, 20))
    a.merge(b)
    np.testing.assert_array_equal(a.image_uint8(), to_uint8(a.image()))
    lo, hi = (np.asarray(full.options["bounds"], float).reshape(2, 3))
    z = 0.5 * (lo[2] + hi[2])
    wall = Surface([[lo[0], lo[1], z], [hi[0], lo[1], z], [hi[0], hi[1], z], [lo[0], hi[1], z]],
                   [[0, 1, 2], [0, 2, 3]], alpha=0.4, colour=(0.2, 0.8, 0.3))
    s = pbvr.Renderer(TF, camera=cam, size=SIZE, background=bg, surfaces=[wall]).add(full, range(0, 8))
    np.testing.assert_array_equal(s.image_uint8(), to_uint8(s.image()))


def test_renderer_refuses_members_twice_and_foreign_films(mesh, full):
    cam = camera(mesh)
    r = pbvr.Renderer(TF, camera=cam, size=SIZE).add(full, range(0, 8))
    with pytest.raises(pbvr.OptionError, match="overlap"):
        r.add(full, range(4, 12))
    with pytest.raises(pbvr.OptionError):
        r.merge(r)
    other = pbvr.Renderer(TF, camera=cam.orbit(10, 0), size=SIZE).add(full, range(8, 16))
    with pytest.raises(pbvr.OptionError, match="views"):
        r.merge(other)
    with pytest.raises(pbvr.OptionError):
        r.add(full, range(140, 150))
    assert r.members == 8


def test_view_changes_drop_members_and_background_does_not(mesh, full):
    r = pbvr.Renderer(TF, camera=camera(mesh), size=SIZE).add(full, range(0, 16))
    before = r.image()
    r.background = (1.0, 1.0, 1.0)
    assert r.members == 16 and not np.array_equal(r.image(), before)
    r.background = (0.0, 0.0, 0.0)
    np.testing.assert_array_equal(r.image(), before)
    r.camera = camera(mesh)  # the same camera: nothing dropped
    assert r.members == 16
    r.camera = camera(mesh).orbit(5, 0)
    assert r.members == 0
    assert (r.image() == 0).all()
    r.add(full, range(0, 16))
    r.transfer = pbvr.TransferFunction("viridis", "0:0,0.3:0.05,1:0.3")
    assert r.members == 0
    r.add(full, range(0, 16))
    r.size = (64, 64)
    assert r.members == 0 and r.image().shape == (64, 64, 3)


def test_render_members_option_is_the_renderer_with_the_first_members(mesh, full):
    cam = camera(mesh)
    lod = pbvr.render(full, TF, camera=cam, size=SIZE, members=2)
    np.testing.assert_array_equal(
        lod, pbvr.Renderer(TF, camera=cam, size=SIZE).add(full, range(0, 2)).image())


# --- progressive rendering ------------------------------------------------------------------

def test_progressive_frames_are_the_images_of_their_members(mesh, full):
    cam = camera(mesh)
    frames = list(pbvr.progressive(mesh, "density", TF, camera=cam, size=SIZE, repetitions=144,
                                   seed=3))
    assert [f.members for f in frames] == [1, 2, 4, 8, 16, 32, 64, 128, 144]
    for f in (frames[0], frames[3], frames[-1]):
        np.testing.assert_array_equal(
            f.image, pbvr.render(full, TF, camera=cam, size=SIZE, members=f.members))
    assert frames[-1].particles == len(full)
    assert all(b.seconds >= a.seconds for a, b in zip(frames, frames[1:]))
    # A particle set, with a schedule of the caller's.
    frames = list(pbvr.progressive(full, None, TF, camera=cam, size=SIZE, schedule=[3, 10, 144]))
    assert [f.members for f in frames] == [3, 10, 144]
    np.testing.assert_array_equal(frames[1].image,
                                  pbvr.render(full, TF, camera=cam, size=SIZE, members=10))


@pytest.mark.parametrize("schedule", [[], [0, 4], [4, 4], [8, 2], [1, 200]])
def test_bad_schedules_are_refused(full, schedule):
    with pytest.raises(pbvr.OptionError):
        pbvr.progressive(full, None, TF, size=SIZE, schedule=schedule)


# --- the noise estimate ---------------------------------------------------------------------

def test_noise_estimate_matches_the_deviation_over_20_seeds(mesh):
    """The estimate from one run's 16 members against the standard deviation of the image
    over 20 seeds (per pixel and channel, root mean square over covered pixels): within
    15%."""
    cam = camera(mesh)
    images, estimates = [], []
    for seed in range(20):
        p = quiet_sample(mesh, repetitions=16, seed=100 + seed)
        r = pbvr.Renderer(TF, camera=cam, size=SIZE, estimate_noise=True).add(p)
        images.append(r.image())
        estimates.append(r.noise_estimate())
    stack = np.stack(images).astype(np.float64)
    covered = (stack.max(axis=(0, 3)) > 0)
    assert covered.sum() > 0.2 * covered.size
    var = stack.var(axis=0, ddof=1).mean(axis=2)
    measured = float(np.sqrt(var[covered].mean()))
    assert np.mean(estimates) == pytest.approx(measured, rel=0.15)
    assert estimates[0] == pytest.approx(measured, rel=0.15)
    # Without estimate_noise, or before two members, there is none.
    p = quiet_sample(mesh, repetitions=2, seed=1)
    assert pbvr.Renderer(TF, camera=cam, size=SIZE).add(p).noise_estimate() is None
    assert pbvr.Renderer(TF, camera=cam, size=SIZE, estimate_noise=True).add(
        p, range(0, 1)).noise_estimate() is None


def run_cli(capfd, *argv):
    status = main([str(a) for a in argv])
    out, err = capfd.readouterr()
    return status, out, err


def test_target_noise_halved_quadruples_the_members(capfd, tmp_path):
    members = []
    for target in (0.02, 0.01):
        stats = tmp_path / f"{target}.json"
        status, _, err = run_cli(capfd, "render", "--size", "128x96", "--target-noise", target,
                                 "--stats", stats, "-o", tmp_path / f"{target}.png", "-q")
        assert status == 0, err
        s = json.loads(stats.read_text())
        assert s["noise_estimate"] <= target and s["target_noise"] == target
        members.append(s["repetitions"])
    assert 3.0 <= members[1] / members[0] <= 5.5, members


def test_target_noise_stops_at_the_cap_with_a_warning(capfd, tmp_path):
    stats = tmp_path / "s.json"
    status, _, err = run_cli(capfd, "render", "--size", "64x48", "--target-noise", "1e-6",
                             "--repetitions", "6", "--stats", stats, "-o", tmp_path / "x.png")
    assert status == 0
    assert "not reached with 6 members" in err
    assert json.loads(stats.read_text())["repetitions"] == 6


@pytest.mark.parametrize("argv, needle", [
    (["--target-noise", "0"], "positive"),
    (["--target-noise", "0.01", "--subpixel", "2"], "sub-pixel"),
    (["--target-noise", "0.01", "--export-ply", "x.ply"], "--export-ply"),
])
def test_target_noise_errors_are_one_line(capfd, tmp_path, argv, needle):
    status, _, err = run_cli(capfd, "render", *argv, "-o", tmp_path / "x.png")
    assert status == 1 and len(err.splitlines()) == 1 and needle in err


# --- the mesh handle ------------------------------------------------------------------------

def test_mesh_handle_is_made_once_and_follows_new_arrays(small_hex_mesh):
    m = small_hex_mesh
    handle = m.core()
    assert m.core() is handle and not handle.has_table
    pbvr.sample(m, "f", repetitions=2, size=(32, 32))
    assert handle.has_table and handle.table_bytes == 37 * m.n_cells  # kept for the next sampling
    assert m.core("f") == m.core("f")
    with pytest.raises(ValueError):
        m.points[0, 0] = 5.0  # the core holds the arrays: read-only
    with pytest.raises(ValueError):
        m.point_data["f"][0] = 1.0  # the field as the core took it: read-only too
    m.points = m.points + 1.0
    assert m.core() is not handle


# --- the scene ------------------------------------------------------------------------------

def test_scene_json_round_trip_and_unknown_keys(tmp_path):
    cam = pbvr.Camera.default(((0, 0, 0), (1, 1, 1))).orbit(10, 20)
    scene = Scene(field="density", opacity="0:0,1:0.2", repetitions=32, size=(64, 48),
                  camera=cam, background=(0.1, 0.2, 0.3), target_noise=0.01, scalar_range=(1, 2))
    path = tmp_path / "scene.json"
    path.write_text(scene.to_json())
    back = Scene.from_json(path)
    assert back == scene and back.camera == cam and back.size == (64, 48)
    data = json.loads(path.read_text())
    data["zoom_factor"] = 2
    path.write_text(json.dumps(data))
    with pytest.raises(pbvr.OptionError, match="zoom_factor"):
        Scene.from_json(path)
    with pytest.raises(pbvr.OptionError):
        Scene(sampler="gibbs")
    with pytest.raises(pbvr.OptionError):
        Scene(opacity="0:2")


def test_scene_from_the_command_line_renders_the_cli_image(capfd, tmp_path):
    from pbvr.cli import build_parser

    argv = ["render", "--size", "64x48", "--repetitions", "4", "--azimuth", "30",
            "--opacity", "0:0,1:0.2", "--colormap", "coolwarm", "--seed", "2"]
    scene = Scene.from_args(build_parser().parse_args(argv))
    assert scene.members == 4 and scene.size == (64, 48) and scene.colormap == "coolwarm"
    mesh, pieces = inputs.load(scene)
    assert pieces is None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        image = pbvr.render(inputs.sample(scene, mesh), scene.transfer, **scene.view_kwargs(mesh))
    out = tmp_path / "cli.npy"
    status, _, err = run_cli(capfd, *argv, "-o", out, "-q")
    assert status == 0, err
    np.testing.assert_array_equal(np.load(out), image)


# --- pieces into a sink ---------------------------------------------------------------------

def test_sample_pieces_into_a_sink_keeps_nothing_and_renders_the_whole(mesh, full):
    # Three pieces of cells drawn at random (each with its global ids), of about equal weight.
    cells = np.random.default_rng(5).permutation(mesh.n_cells)
    parts = [np.sort(p) for p in np.array_split(cells, 3)]

    def pieces():
        for p in parts:
            sub = pbvr.Mesh(mesh.points, mesh.cell_types[p],
                            np.concatenate([[0], np.cumsum(np.diff(mesh.offsets)[p])]),
                            np.concatenate([mesh.connectivity[mesh.offsets[c]:mesh.offsets[c + 1]]
                                            for c in p]),
                            point_data=mesh.point_data, cell_ids=mesh.cell_ids[p])
            yield sub

    cam = camera(mesh)
    r = pbvr.Renderer(TF, camera=cam, size=SIZE)
    got = []
    stats = pbvr.sample_pieces(pieces, "density", TF, repetitions=144, seed=3, size=SIZE,
                               sink=got.append)
    assert isinstance(stats, dict) and stats["particles"] == len(full)
    assert len(got) == 3 and sum(len(p) for p in got) == len(full)
    # Joined member by member they are the whole set's members (as multisets).
    joined = pbvr.sample_pieces(pieces, "density", TF, repetitions=144, seed=3, size=SIZE)
    np.testing.assert_array_equal(joined.member_offsets, full.member_offsets)
    r.add(joined)
    np.testing.assert_array_equal(r.image(), pbvr.render(full, TF, camera=cam, size=SIZE))
    # The guard counts the whole joined set: a limit each piece passes (the largest piece's
    # estimate) but the pieces together do not stops the run; into a sink it passes.
    o = joined.options
    estimates = [pbvr.estimate_particles(p, "density", TF, repetitions=144,
                                         scalar_range=o["scalar_range"],
                                         particle_size=o["particle_size"],
                                         unit_distance=o["unit_distance"]) for p in pieces()]
    limit = int(1.01 * max(estimates))
    assert sum(estimates) > 1.5 * limit and len(full) > 1.2 * limit
    with pytest.raises(pbvr.OptionError):
        pbvr.sample_pieces(pieces, "density", TF, repetitions=144, seed=3, size=SIZE,
                           max_particles=limit)
    assert pbvr.sample_pieces(pieces, "density", TF, repetitions=144, seed=3, size=SIZE,
                              max_particles=limit, sink=lambda p: None)["particles"] == len(full)


def test_one_shot_render_of_a_huge_image_does_not_keep_its_film(mesh):
    p = quiet_sample(mesh, repetitions=2, seed=1)
    pbvr.render(p, TF, size=(64, 64))
    shared = pbvr.Renderer.shared(0)
    assert shared._core is not None          # a small film stays for the next call
    # Just above the largest film a one-shot render keeps (film and staging film).
    from pbvr import api
    side = int((api._KEEP_FILM_BYTES / api._FILM_BYTES_PER_PIXEL) ** 0.5) + 8
    pbvr.render(p, TF, size=(side, side))
    assert shared._core is None
    small = pbvr.render(p, TF, size=(64, 64))
    np.testing.assert_array_equal(small, pbvr.render(p, TF, size=(64, 64)))


def test_stream_keys_of_two_renderers_composite_into_the_whole(mesh):
    """Renderer.stream_keys / set_stream_keys: two renderers stream halves of the members'
    particles; their keys composited by the nearest entry (pbvr.distributed's reduction),
    set into one and closed, give the film of all particles at once. Keys of the wrong size
    or particle size are refused in one line."""
    from pbvr.distributed import STREAM_KEY, nearest as _nearest

    cam = camera(mesh)
    members = range(4, 10)
    sub = quiet_sample(mesh, repetitions=144, seed=3, members=members)
    first, second = [], []  # every member cut at its middle
    for m in range(len(members)):
        r = sub.member(m)
        mid = (r.start + r.stop) // 2
        first.append((r.start, mid))
        second.append((mid, r.stop))

    def subset(spans):
        idx = np.concatenate([np.arange(a, b) for a, b in spans])
        offsets = np.concatenate([[0], np.cumsum([b - a for a, b in spans])]).astype(np.int64)
        return pbvr.ParticleSet(sub.positions[idx], sub.scalars[idx], sub.normal_codes[idx],
                                offsets, sub.sigma, sub.scalar_range, {}, dict(sub.options),
                                first_member=members.start)

    keys = []
    for spans in (first, second):
        r = pbvr.Renderer(TF, camera=cam, size=SIZE)
        r.begin_stream(members, scalar_range=sub.scalar_range)
        r.stream_add(subset(spans))
        keys.append(r)
    depth, code = keys[0].stream_keys()
    a = np.empty(depth.size, STREAM_KEY)
    a["depth"], a["code"] = depth, code
    b = np.empty_like(a)
    b["depth"], b["code"] = keys[1].stream_keys()
    _nearest(memoryview(a.tobytes()), memoryview(b).cast("B"), None)
    whole = keys[1]
    whole.set_stream_keys(b["depth"], b["code"], sub.sigma)
    whole.end_stream()
    want = pbvr.Renderer(TF, camera=cam, size=SIZE).add(sub)
    np.testing.assert_array_equal(whole.image(), want.image())
    alone = pbvr.Renderer(TF, camera=cam, size=SIZE)
    alone.begin_stream(members, scalar_range=sub.scalar_range)
    alone.stream_add(subset(first))
    alone.end_stream()
    assert not np.array_equal(alone.image(), want.image())  # half the particles is not all
    other = pbvr.Renderer(TF, camera=cam, size=SIZE)
    other.begin_stream(members, scalar_range=sub.scalar_range)
    with pytest.raises(pbvr.OptionError, match="keys for a group of"):
        other.set_stream_keys(depth[:-1], code[:-1], sub.sigma)
    other.stream_add(subset(first))
    with pytest.raises(pbvr.OptionError, match="another size"):
        other.set_stream_keys(depth, code, 2 * sub.sigma)
