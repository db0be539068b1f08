"""`pbvr render INPUT --time-steps ... -o DIR/ [--movie OUT.gif]`: one frame per step with one
camera, scalar range, particle size and unit distance over all steps."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

import pbvr
from pbvr.cli import main
from pbvr.cli.series import parse_steps
from pbvr.errors import OptionError

from test_collections import box_mesh, write_pvd
from pbvr.io.vtu import write_vtu

FAST = ["--size", "40x32", "--repetitions", "4"]


def moving_series(tmp_path, n=4, dims=(3, 3, 3)):
    """A box of ``dims`` points that moves +1 in x per step, field f = 10 t + x (t = step)."""
    entries = []
    for s in range(n):
        name = f"m_{s}.vtu"
        write_vtu(tmp_path / name, box_mesh((s, 0, 0), dims=dims, t=float(s)))
        entries.append((float(s), 0, name))
    path = tmp_path / "moving.pvd"
    write_pvd(path, entries)
    return path


def test_parse_steps():
    assert parse_steps("all", 4) == [0, 1, 2, 3]
    assert parse_steps("1:3", 5) == [1, 2, 3]
    assert parse_steps("0:4:2", 5) == [0, 2, 4]
    assert parse_steps("::3", 7) == [0, 3, 6]
    assert parse_steps("-2:-1", 5) == [3, 4]
    assert parse_steps(":", 2) == [0, 1]
    for bad in ("x", "1:9", "3:1", "0:2:0", "1"):
        with pytest.raises(OptionError):
            parse_steps(bad, 5)


def test_frames_share_camera_and_range(tmp_path, capsys):
    path = moving_series(tmp_path)
    out = tmp_path / "frames"
    stats = tmp_path / "series.json"
    assert main(["render", str(path), "--time-steps", "all", *FAST, "-o", f"{out}/",
                 "--stats", str(stats), "--movie", str(tmp_path / "m.gif")]) == 0
    err = capsys.readouterr().err
    assert "4 of 4 time step(s); field f in [0, 35]" in err
    files = sorted(p.name for p in out.iterdir())
    assert files == [f"step_{k:04d}.png" for k in range(4)]
    data = json.loads(stats.read_text())
    # One range over the steps: min of step 0 (x in 0..2) to max of step 3 (30 + 3..5) ...
    assert data["scalar_range"] == [0.0, 35.0]
    # ... one particle size and unit distance, from the union of the bounds (x 0..5).
    lo, hi = np.array(data["bounds"][0]), np.array(data["bounds"][1])
    np.testing.assert_allclose(lo, [0, 0, 0])
    np.testing.assert_allclose(hi, [5, 2, 2])
    assert data["unit_distance"] == pytest.approx(np.linalg.norm(hi - lo) / 100)
    assert [s["step"] for s in data["steps"]] == [0, 1, 2, 3]
    # A frame is the single render of its step with the shared values.
    from pbvr.camera import Camera
    mesh = pbvr.read(path, time_step=2)
    tf = pbvr.TransferFunction()
    p = pbvr.sample(mesh, "f", tf, scalar_range=(0.0, 35.0), repetitions=4,
                    particle_size=data["particle_size"], unit_distance=data["unit_distance"],
                    size=(40, 32))
    image = pbvr.render(p, tf, camera=Camera.default((lo, hi)), size=(40, 32))
    from pbvr.output import to_uint8
    expected = to_uint8(image)
    got = np.asarray(Image.open(out / "step_0002.png").convert("RGB"))
    np.testing.assert_array_equal(got, expected)
    # The box moves right in the fixed view: its lit columns move with it.
    cols = [np.flatnonzero(np.asarray(Image.open(out / f).convert("L")).max(axis=0) > 0)
            for f in files]
    assert all(a.mean() < b.mean() for a, b in zip(cols, cols[1:]))
    with Image.open(tmp_path / "m.gif") as gif:
        assert gif.n_frames == 4 and gif.size == (40, 32)


def test_frames_take_clip_colour_field_and_surfaces(tmp_path, capsys):
    """--time-steps with a clip plane, a colour field (one range over the steps) and the
    boundary: each frame is the single render of its step with those values and its own
    boundary."""
    path = moving_series(tmp_path)
    out = tmp_path / "frames"
    stats = tmp_path / "series.json"
    extra = ["--clip-plane", "3.5,0,0,-1,0,0", "--color-field", "f", "--surface", "boundary:0.3:0.5,0.5,0.5"]
    assert main(["render", str(path), "--time-steps", "all", *FAST, *extra, "-o", f"{out}/",
                 "--stats", str(stats), "-q"]) == 0
    data = json.loads(stats.read_text())
    from pbvr.camera import Camera
    from pbvr.output import to_uint8
    from pbvr.surfaces import boundary

    lo, hi = np.array(data["bounds"][0]), np.array(data["bounds"][1])
    mesh = pbvr.read(path, time_step=2)
    tf = pbvr.TransferFunction()
    p = pbvr.sample(mesh, "f", tf, scalar_range=(0.0, 35.0), repetitions=4,
                    particle_size=data["particle_size"], unit_distance=data["unit_distance"],
                    size=(40, 32), clip=pbvr.Clip(planes=[((3.5, 0, 0), (-1, 0, 0))]),
                    colour_field="f", colour_range=(0.0, 35.0))
    wall = boundary(mesh).with_style(alpha=0.3, colour=(0.5, 0.5, 0.5))
    image = pbvr.render(p, tf, camera=Camera.default((lo, hi)), size=(40, 32), surfaces=[wall])
    got = np.asarray(Image.open(out / "step_0002.png").convert("RGB"))
    np.testing.assert_array_equal(got, to_uint8(image))
    plain = pbvr.render(p, tf, camera=Camera.default((lo, hi)), size=(40, 32))
    assert not np.array_equal(to_uint8(plain), got)  # the surface is drawn


def test_a_range_of_steps_and_movie_only(tmp_path, capsys):
    path = moving_series(tmp_path)
    movie = tmp_path / "two.gif"
    assert main(["render", str(path), "--time-steps", "1:3:2", *FAST, "--movie", str(movie),
                 "--fps", "4", "-q"]) == 0
    with Image.open(movie) as gif:
        assert gif.n_frames == 2 and gif.info["duration"] == 250
    assert not (tmp_path / "pbvr.png").exists()
    # Replacing pbvr's own GIF is allowed, a foreign file is not.
    assert main(["render", str(path), "--time-steps", "0:1", *FAST, "--movie", str(movie),
                 "-q"]) == 0
    other = tmp_path / "mine.gif"
    Image.new("RGB", (2, 2)).save(other)
    assert main(["render", str(path), "--time-steps", "0:1", *FAST, "--movie", str(other),
                 "-q"]) == 1
    assert "not written by pbvr" in capsys.readouterr().err


def test_an_mp4_movie_holds_the_frames(tmp_path, capsys):
    """The MP4 decodes (with the same ffmpeg) to as many frames as steps, of the image size
    (odd sizes padded to even), and close to the PNG frames (H.264 is lossy: mean absolute
    difference below 8 of 255); pbvr replaces its own MP4, never a foreign one."""
    ffmpeg = pytest.importorskip("imageio_ffmpeg")
    path = moving_series(tmp_path)
    movie, frames = tmp_path / "m.mp4", tmp_path / "frames"
    size = ["--size", "41x33", "--repetitions", "8"]
    assert main(["render", str(path), "--time-steps", "all", *size, "-o", f"{frames}/",
                 "--movie", str(movie), "--fps", "5", "-q"]) == 0
    reader = ffmpeg.read_frames(str(movie))
    meta = next(reader)
    assert tuple(meta["size"]) == (42, 34) and abs(meta["fps"] - 5) < 1e-6
    decoded = [np.frombuffer(f, np.uint8).reshape(34, 42, 3) for f in reader]
    assert len(decoded) == 4
    for k, d in enumerate(decoded):
        png = np.asarray(Image.open(frames / f"step_{k:04d}.png"))
        assert np.abs(d[:33, :41].astype(int) - png.astype(int)).mean() < 8
    assert main(["render", str(path), "--time-steps", "0:1", *FAST, "--movie", str(movie),
                 "-q"]) == 0
    other = tmp_path / "mine.mp4"
    other.write_bytes(b"\0\0\0\x18ftypisom" + bytes(100))
    assert main(["render", str(path), "--time-steps", "0:1", *FAST, "--movie", str(other),
                 "-q"]) == 1
    assert "not written by pbvr" in capsys.readouterr().err


@pytest.mark.parametrize("args,needle", [
    (["--time-steps", "all", "-o", "x.png"], "names the directory"),
    (["--time-steps", "0:9", "-o", "d/"], "out of range"),
    (["--time-steps", "all", "--time-step", "1", "-o", "d/"], "give one of them"),
    (["--movie", "m.gif"], "give --time-steps"),
    (["--time-steps", "all", "--stream", "-o", "d/"], "--stream"),
])
def test_refusals(tmp_path, capsys, args, needle):
    path = moving_series(tmp_path)
    args = [a.replace("d/", f"{tmp_path}/d/") for a in args]
    assert main(["render", str(path), *args, *FAST, "-q"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err


def test_input_without_steps(tmp_path, capsys):
    path = tmp_path / "one.vtu"
    write_vtu(path, box_mesh((0, 0, 0)))
    assert main(["render", str(path), "--time-steps", "all", "-o", f"{tmp_path}/d/", "-q"]) == 1
    assert "applies to inputs with time steps" in capsys.readouterr().err


def test_a_users_file_among_the_frames_stops_the_run_before_any_step(tmp_path, capsys):
    # DIR/step_0002.png not written by pbvr: refused before step 0 is drawn, nothing written.
    path = moving_series(tmp_path)
    out = tmp_path / "frames"
    out.mkdir()
    (out / "step_0002.png").write_bytes(b"mine")
    assert main(["render", str(path), "--time-steps", "all", *FAST, "-o", f"{out}/"]) == 1
    err = capsys.readouterr().err
    assert "step_0002.png" in err and "--force" in err
    assert sorted(p.name for p in out.iterdir()) == ["step_0002.png"]
    assert (out / "step_0002.png").read_bytes() == b"mine"
