"""`mpiexec -n N pbvr render`: cell-parallel sampling, member-parallel rendering (and the
gather baseline) give the bits of the single-process image, for a mesh split by cell ranges
and for a mesh in 16 pieces, for the poisson and metropolis samplers; an error on the ranks
ends them all with a line naming the rank."""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mpi4py", reason="mpi4py is missing (pip install 'pbvr[mpi]')")
BIN = Path(sys.executable).parent
MPIEXEC = shutil.which("mpiexec", path=str(BIN)) or shutil.which("mpiexec")
if MPIEXEC is None:
    pytest.skip("no mpiexec (pip install mpich)", allow_module_level=True)
PBVR = str(BIN / "pbvr")
FAST = ["--size", "96x72", "--repetitions", "20", "-q", "--force"]


def render(tmp_path, name, ranks, *args):
    out = tmp_path / f"{name}.npy"
    argv = ([MPIEXEC, "-n", str(ranks)] if ranks else []) + [PBVR, "render", *args, *FAST, "-o", str(out)]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return np.load(out)


@pytest.mark.parametrize("sampler", ["poisson", "metropolis"])
def test_cell_ranges_give_the_single_process_image(tmp_path, sampler):
    import json

    opts = ["--tetrahedra", "--sampler", sampler, "--seed", "4", "--opacity", "0:0,1:0.2"]
    serial = render(tmp_path, "serial", 0, *opts, "--stats", str(tmp_path / "serial.json"))
    assert (serial.max(axis=2) > 0.05).mean() > 0.05
    for n in (1, 2, 3):
        stats = tmp_path / f"n{n}.json"
        np.testing.assert_array_equal(render(tmp_path, f"n{n}", n, *opts, "--stats", str(stats)),
                                      serial, err_msg=f"{n} ranks")
        # rank 0 writes the stats: the particles of all ranks, one entry per rank
        s = json.loads(stats.read_text())
        if n > 1:  # (one rank runs as one process)
            assert s["ranks"] == n and len(s["per_rank"]) == n
        assert s["particles"] == json.loads((tmp_path / "serial.json").read_text())["particles"]
    np.testing.assert_array_equal(render(tmp_path, "gather", 3, *opts, "--distribution", "gather"),
                                  serial)


def test_subpixel_levels_under_mpi_give_the_single_process_image(tmp_path):
    """--subpixel 2 and 3 (the sub-pixel particles' size and density, the films' tiles of
    output pixels reduced as at level 1), with a boundary drawn into every sub-pixel."""
    opts = ["--tetrahedra", "--seed", "6", "--opacity", "0:0,1:0.2",
            "--surface", "boundary:0.3:white"]
    images = {}
    for level in ("2", "3"):
        serial = render(tmp_path, f"serial{level}", 0, *opts, "--subpixel", level)
        assert (serial.max(axis=2) > 0.05).mean() > 0.05
        images[level] = serial
        for n in (2, 3):
            np.testing.assert_array_equal(render(tmp_path, f"n{n}-{level}", n, *opts, "--subpixel", level),
                                          serial, err_msg=f"{n} ranks, level {level}")
    assert not np.array_equal(images["2"], images["3"])


def test_pieces_give_the_single_process_image(tmp_path):
    from test_pieces import N_PIECES, split

    import pbvr

    mesh = pbvr.sample_mesh(tetrahedra=True)
    pvtu = split(mesh, tmp_path / "pieces")
    assert len(list((tmp_path / "pieces").glob("*.vtu"))) == N_PIECES == 16
    serial = render(tmp_path, "serial", 0, str(pvtu))
    for n in (1, 2, 3):
        np.testing.assert_array_equal(render(tmp_path, f"n{n}", n, str(pvtu)), serial,
                                      err_msg=f"{n} ranks")


def test_ranks_reading_their_ranges_of_one_file_give_the_single_process_image(tmp_path):
    """A single .vtu of raw appended arrays: each rank maps it and reads only its cell ranges
    (tests/test_streamed_input.py checks what each rank holds); the image is the serial one,
    read whole or in ranges of cells."""
    import pbvr
    from pbvr.io.vtu import write_vtu

    path = tmp_path / "bluntfin.vtu"
    write_vtu(path, pbvr.sample_mesh(tetrahedra=True))
    opts = [str(path), "--opacity", "0:0,1:0.2", "--seed", "2"]
    serial = render(tmp_path, "serial", 0, *opts, "--chunk-cells", "0")
    assert (serial.max(axis=2) > 0.05).mean() > 0.05
    np.testing.assert_array_equal(render(tmp_path, "chunked", 0, *opts, "--chunk-cells", "60000"),
                                  serial)
    for n in (2, 3):
        np.testing.assert_array_equal(render(tmp_path, f"n{n}", n, *opts), serial,
                                      err_msg=f"{n} ranks")


def test_info_under_mpi_sums_the_ranks_shares(tmp_path):
    """`mpiexec -n 2 pbvr info`: each rank counts its share; the lines are the single
    process's (but the points, which ranks sharing them count once each)."""
    import pbvr
    from pbvr.io.vtu import write_vtu

    path = tmp_path / "bluntfin.vtu"
    write_vtu(path, pbvr.sample_mesh(tetrahedra=True))
    for source in (str(path), None):
        args = [source] if source else []
        serial = subprocess.run([PBVR, "info", *args, "-q"], capture_output=True, text=True,
                                timeout=120)
        assert serial.returncode == 0, serial.stderr
        done = subprocess.run([MPIEXEC, "-n", "2", PBVR, "info", *args], capture_output=True,
                              text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        keep = lambda text: [l for l in text.splitlines()  # noqa: E731
                             if not l.lstrip().startswith(("points:", "ranks:", "surfaces:"))]
        assert keep(done.stdout) == keep(serial.stdout)
        assert "ranks: 2" in done.stdout and "particles (estimate" in done.stdout


def test_an_error_ends_every_rank(tmp_path):
    argv = [MPIEXEC, "-n", "2", PBVR, "render", "--field", "nope", *FAST, "-o", str(tmp_path / "x.npy")]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert done.returncode != 0
    lines = [l for l in done.stderr.splitlines() if l.startswith("pbvr: error:")]
    assert lines and all("rank " in l and "no field 'nope'" in l for l in lines)


@pytest.mark.parametrize("extra", [(), ("--clip-plane", "3,0,0,1,0.2,0", "--color-field", "energy")],
                         ids=["plain", "clip-colour"])
def test_sample_writes_one_file_with_the_serial_particles(tmp_path, extra):
    """`mpiexec -n 3 pbvr sample`: one file of the serial particles (member by member, as
    sets of rows), with clipping and colour values too (a version-2 file)."""
    import pbvr

    args = ["sample", "--tetrahedra", "--size", "96x72", "--repetitions", "20", "-q", "--force",
            *extra]
    serial, parallel = tmp_path / "serial.pbvr", tmp_path / "parallel.pbvr"
    for argv, out in (([], serial), ([MPIEXEC, "-n", "3"], parallel)):
        done = subprocess.run(argv + [PBVR, *args, "-o", str(out)], capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr
    a, b = pbvr.load_particles(serial), pbvr.load_particles(parallel)
    np.testing.assert_array_equal(a.member_offsets, b.member_offsets)
    assert (a.colour_scalars is None) == (b.colour_scalars is None) == (not extra)

    def rows(p, m):
        r = p.member(m)
        cols = [p.positions[r].view(np.uint32), p.scalars[r].view(np.uint32), p.normal_codes[r]]
        if p.colour_scalars is not None:
            cols.append(p.colour_scalars[r].view(np.uint32))
        t = np.column_stack(cols)
        return t[np.lexsort(t.T[::-1])]

    for m in range(20):
        np.testing.assert_array_equal(rows(b, m), rows(a, m), err_msg=f"member {m}")
    assert b.sigma == a.sigma and b.scalar_range == a.scalar_range
    assert b.colour_range == a.colour_range


SESSION = r'''
import sys, warnings, numpy as np, pbvr
from mpi4py import MPI
from pbvr import distributed
warnings.simplefilter("ignore")
comm = MPI.COMM_WORLD
mesh = pbvr.sample_mesh(tetrahedra=True)
part = distributed.mesh_part(mesh, distributed.cell_range(mesh.n_cells, comm.rank, comm.size))
tf = pbvr.TransferFunction("viridis", "0:0,1:0.2")
s = distributed.Session([part], "density", tf, comm=comm, size=(96, 72), repetitions=12, seed=2,
                        threads=1)
sent = s.sent_bytes
cams = [pbvr.Camera.default(s.bounds).orbit(a, 15) for a in (0, 70)]
images = [s.frame(c) for c in cams]
moved = comm.allreduce(s.sent_bytes - sent)
if comm.rank == 0:
    p = pbvr.sample(mesh, "density", tf, size=(96, 72), repetitions=12, seed=2, threads=1)
    for c, im in zip(cams, images):
        assert np.array_equal(im, pbvr.render(p, tf, camera=c, size=(96, 72), threads=1))
    film = s._renderer.film_arrays()[0].nbytes  # tile-padded: 96 x 96 x 32 bytes
    assert moved == 0 and film == 96 * 96 * 32 and s.film_bytes == 2 * film, (moved, s.film_bytes)
    print("ok", comm.size)
'''


def test_a_new_view_moves_a_film_not_particles(tmp_path):
    script = tmp_path / "session.py"
    script.write_text(SESSION)
    done = subprocess.run([MPIEXEC, "-n", "2", sys.executable, str(script)], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "ok 2" in done.stdout


@pytest.mark.parametrize("surfaces", [(), ("--surface", "boundary:0.3:grey", "--isosurface", "1:0.5"),
                                      ("--clip-plane", "3,0,0,1,0.2,0", "--color-field", "energy",
                                       "--surface", "clip")],
                         ids=["volume", "surfaces", "clip-colour"])
def test_viewer_under_mpi_shows_the_single_process_image(tmp_path, surfaces):
    """`mpiexec -n 2 pbvr view`: rank 0 serves, both ranks draw their members (and the
    surfaces, made by the ranks together); the still frame is the image `pbvr render --state`
    of its saved state renders in one process."""
    pytest.importorskip("trame")
    import json
    import time
    import urllib.request
    from io import BytesIO

    from PIL import Image
    from test_viewer import viewer_address

    proc = subprocess.Popen([MPIEXEC, "-n", "2", PBVR, "view", "--no-browser", "--port", "0", "-q",
                             "--repetitions", "16", "--size", "128x96", *surfaces],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 120  # for the address and the full frame together
    try:
        base, token, _ = viewer_address(proc, timeout=120)
        get = lambda path: urllib.request.urlopen(f"{base}{path}?token={token}", timeout=30).read()  # noqa: E731
        while True:
            s = json.loads(get("/api/state"))
            if s["members"] == 16 and not s["interacting"]:
                # The films' squared sums are reduced too: the noise estimate is there.
                assert s.get("noise_estimate") is not None and s["noise_estimate"] > 0, s
                break
            assert time.monotonic() < deadline, s
            time.sleep(0.1)
        frame = np.asarray(Image.open(BytesIO(get("/api/frame.png"))).convert("RGB"))
        # A PNG at twice the size, drawn by both ranks (its pixels' 2 x 2 means near the frame).
        big = np.asarray(Image.open(BytesIO(get_scaled(base, token, 2))).convert("RGB"))
        assert big.shape == (2 * frame.shape[0], 2 * frame.shape[1], 3)
        means = big.astype(float).reshape(frame.shape[0], 2, frame.shape[1], 2, 3).mean(axis=(1, 3))
        assert np.abs(means - frame).mean() < 8.0
        state = tmp_path / "state.json"
        state.write_bytes(get("/api/scene"))
        shown = sum(a in ("--surface", "--isosurface") for a in surfaces)
        assert len(json.loads(state.read_bytes()).get("surfaces") or ()) == shown
    finally:
        import os
        import signal
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)
    out = tmp_path / "again.png"
    done = subprocess.run([PBVR, "render", "--state", str(state), "-o", str(out), "-q"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    np.testing.assert_array_equal(np.asarray(Image.open(out).convert("RGB")), frame)
    assert (frame.max(axis=2) > 20).mean() > 0.02


def get_scaled(base, token, scale):
    import urllib.request
    return urllib.request.urlopen(f"{base}/api/frame.png?token={token}&scale={scale}", timeout=60).read()


def test_surfaces_under_mpi_give_the_single_process_image(tmp_path):
    """The boundary (faces matched across the ranks' parts), an isosurface (each rank marches
    its cells) and a surface file, for a mesh cut into cell ranges and for one in 16 pieces:
    the bits of the single-process image."""
    import meshio
    from test_pieces import split

    import pbvr

    stl = tmp_path / "tri.stl"
    meshio.write_points_cells(stl, np.array([[-5.0, -5, 0.5], [15, -5, 0.5], [0, 12, 6.0]]),
                              [("triangle", np.array([[0, 1, 2]]))])
    shown = ["--surface", "boundary:0.3:grey", "--isosurface", "1:0.5", "--surface", f"{stl}:0.4:blue"]
    opts = ["--tetrahedra", "--opacity", "0:0,1:0.2", *shown]
    serial = render(tmp_path, "serial", 0, *opts)
    plain = render(tmp_path, "plain", 0, "--tetrahedra", "--opacity", "0:0,1:0.2")
    assert np.abs(serial - plain).mean() > 0.01  # the surfaces show
    for n in (2, 3):
        np.testing.assert_array_equal(render(tmp_path, f"n{n}", n, *opts), serial, err_msg=f"{n} ranks")
    pvtu = split(pbvr.sample_mesh(tetrahedra=True), tmp_path / "pieces")
    serial = render(tmp_path, "pieces", 0, str(pvtu), *shown)
    np.testing.assert_array_equal(render(tmp_path, "pieces3", 3, str(pvtu), *shown), serial)


def test_clipping_and_a_colour_field_under_mpi_give_the_single_process_image(tmp_path):
    """--clip-plane, --color-field (its range reduced over the ranks, its values moved with the
    particles), the cut face and an isosurface coloured by the colour field: the bits of one
    process, for both distributions."""
    opts = ["--tetrahedra", "--clip-plane", "3,0,0,1,0.2,0", "--color-field", "energy",
            "--surface", "clip", "--isosurface", "1:0.5", "--opacity", "0:0,1:0.2"]
    serial = render(tmp_path, "serial", 0, *opts)
    plain = render(tmp_path, "plain", 0, "--tetrahedra", "--opacity", "0:0,1:0.2")
    assert np.abs(serial - plain).mean() > 0.01
    for n in (2, 3):
        np.testing.assert_array_equal(render(tmp_path, f"n{n}", n, *opts), serial, err_msg=f"{n} ranks")
    np.testing.assert_array_equal(render(tmp_path, "gather", 3, *opts, "--distribution", "gather"),
                                  serial)


def test_time_steps_under_mpi_are_the_single_process_frames(tmp_path):
    """`mpiexec -n N pbvr render --time-steps all -o DIR/ --movie M.gif`: each rank holds its
    share of each step, the extents over the steps are reduced, rank 0 writes the frames, the
    movie and the stats: the single process's frames bit for bit, with a clip plane, a colour
    field (one range over the steps) and each step's boundary."""
    import json

    from PIL import Image
    from test_time_series import moving_series

    path = moving_series(tmp_path)
    extra = ["--size", "40x32", "--repetitions", "5", "--seed", "2", "-q", "--clip-plane",
             "3.5,0,0,-1,0,0", "--color-field", "f", "--surface", "boundary:0.3:0.5,0.5,0.5"]
    runs = {}
    for ranks in (0, 2, 3):
        out = tmp_path / f"frames{ranks}"
        argv = ([MPIEXEC, "-n", str(ranks)] if ranks else []) + \
            [PBVR, "render", str(path), "--time-steps", "all", *extra, "-o", f"{out}/",
             "--movie", str(tmp_path / f"m{ranks}.gif"), "--stats", str(tmp_path / f"s{ranks}.json")]
        done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        frames = sorted(out.iterdir())
        assert [f.name for f in frames] == [f"step_{k:04d}.png" for k in range(4)]
        runs[ranks] = [np.asarray(Image.open(f).convert("RGB")) for f in frames]
        stats = json.loads((tmp_path / f"s{ranks}.json").read_text())
        assert stats["scalar_range"] == [0.0, 35.0] and len(stats["steps"]) == 4
        runs[ranks, "particles"] = [s["particles"] for s in stats["steps"]]
        with Image.open(tmp_path / f"m{ranks}.gif") as gif:
            assert gif.n_frames == 4
    assert all(f.max() > 0 for f in runs[0]) and not np.array_equal(runs[0][0], runs[0][3])
    for ranks in (2, 3):
        for k in range(4):
            np.testing.assert_array_equal(runs[ranks][k], runs[0][k], err_msg=f"{ranks} ranks, step {k}")
        assert runs[ranks, "particles"] == runs[0, "particles"]


def test_the_default_field_under_mpi_is_the_single_process_one(tmp_path):
    """Without --field, the ranks take the field one process would (pbvr.defaults'
    rule: the first varying field that is not an id or tag array), not the first array."""
    import pbvr
    from pbvr.io.vtu import write_vtu

    mesh = pbvr.sample_mesh(tetrahedra=True)
    data = dict(mesh.point_data)
    mesh.point_data.clear()
    mesh.point_data["node"] = np.arange(mesh.n_points, dtype=np.int32)  # an id array, first
    mesh.point_data.update(data)
    path = tmp_path / "ids_first.vtu"
    write_vtu(path, mesh)
    assert pbvr.read(path).field_names()[0] == "node"
    serial = render(tmp_path, "serial", 0, str(path), "--seed", "1")
    assert not np.array_equal(serial, render(tmp_path, "ids", 0, str(path), "--field", "node"))
    np.testing.assert_array_equal(render(tmp_path, "n2", 2, str(path), "--seed", "1"), serial)


VIEWER_STEPS = r'''
import sys
import numpy as np
from mpi4py import MPI
from pbvr import distributed
from pbvr.scene import Scene

comm = MPI.COMM_WORLD
scene = Scene.from_json(sys.argv[1])
parts, _ = distributed.scene_parts(scene, comm)
bounds = distributed.global_bounds(parts, comm)
if comm.rank:
    distributed.serve_worker(parts, comm)
    sys.exit(0)
try:
    ui = next(p for p in parts if p.n_cells)
except StopIteration:
    comm.Abort(3)
ui.metadata = {"time_steps": 4, "time_step": 0}
from pbvr.viewer.distributed_engine import DistributedEngine
engine = DistributedEngine(scene, parts, ui, comm, bounds)
try:
    out = {}
    engine.request()
    assert engine.wait_idle(120) and engine.error is None, engine.error
    out["step0"] = engine.published.image
    engine.set_scene(scene.replace(time_step=2))
    assert engine.wait_idle(120) and engine.error is None, engine.error
    assert engine.mesh.metadata["time_step"] == 2, engine.mesh.metadata
    out["step2"] = engine.published.image
    out["members"] = np.array([engine.published.members])
    out["big"] = engine.still_image(2)
    np.savez(sys.argv[2], **out)
finally:
    engine.close()
'''


def test_the_viewer_under_mpi_reads_time_steps_and_renders_larger_pngs(tmp_path):
    """The distributed viewer engine: a time step chosen on the page makes every rank read its
    share of that step (the frame is the single-process engine's, bit for bit), and a PNG at
    twice the view's size is drawn by the ranks and reduced: the single-process engine's
    still image."""
    from test_time_series import moving_series

    from pbvr.scene import Scene
    from pbvr.viewer.engine import ViewEngine

    path = moving_series(tmp_path, dims=(6, 5, 5))  # 100 cells: some on each rank
    scene = Scene(input=str(path), field="f", time_step=0, repetitions=6, size=(48, 40),
                  scalar_range=(0.0, 38.0), seed=3, surfaces=("boundary:0.3:0.5,0.5,0.5",),
                  threads=1)
    state = tmp_path / "scene.json"
    state.write_text(scene.to_json())
    script = tmp_path / "steps.py"
    script.write_text(VIEWER_STEPS)
    got = tmp_path / "got.npz"
    done = subprocess.run([MPIEXEC, "-n", "2", sys.executable, str(script), str(state), str(got)],
                          capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    got = np.load(got)
    engine = ViewEngine(scene)
    try:
        engine.request()
        assert engine.wait_idle(120)
        np.testing.assert_array_equal(got["step0"], engine.published.image)
        engine.set_scene(scene.replace(time_step=2))
        assert engine.wait_idle(120)
        assert int(got["members"][0]) == engine.published.members == 6
        np.testing.assert_array_equal(got["step2"], engine.published.image)
        big = engine.still_image(2)
    finally:
        engine.close()
    assert not np.array_equal(got["step0"], got["step2"])
    assert got["big"].shape == (80, 96, 3)
    np.testing.assert_array_equal(got["big"], big)


def test_a_noise_target_under_mpi_reaches_the_single_process_members_and_image(tmp_path):
    """--target-noise over the ranks: the batches one process draws, decided by rank 0's
    estimate of the reduced film (squared sums too): the same members, estimate and image,
    for cell ranges and for a mesh in pieces (which one process refuses with a noise target),
    with a boundary drawn into every member."""
    import json

    from test_pieces import split

    import pbvr

    opts = ["--seed", "5", "--opacity", "0:0,1:0.2", "--surface",
            "boundary:0.3:grey", "--target-noise", "0.015", "--repetitions", "300"]

    def run(name, ranks, *source):
        source = source or ("--tetrahedra",)
        out, stats = tmp_path / f"{name}.npy", tmp_path / f"{name}.json"
        argv = ([MPIEXEC, "-n", str(ranks)] if ranks else []) + \
            [PBVR, "render", *source, *opts, "--size", "96x72", "-q", "--force", "-o", str(out),
             "--stats", str(stats)]
        done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        return np.load(out), json.loads(stats.read_text())

    serial, s = run("serial", 0)
    assert 2 < s["repetitions"] < 300 and s["noise_estimate"] <= 0.015
    pvtu = split(pbvr.sample_mesh(tetrahedra=True), tmp_path / "pieces")
    for name, ranks, source in (("n2", 2, ()), ("n3", 3, ()), ("pieces", 3, (str(pvtu),))):
        image, st = run(name, ranks, *source)
        assert (st["repetitions"], st["noise_estimate"], st["particles"]) == \
            (s["repetitions"], s["noise_estimate"], s["particles"]), name
        np.testing.assert_array_equal(image, serial, err_msg=name)


def _ply_rows(path):
    """A PLY's header and its vertices as rows of bits (the member among them), sorted."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    head = data[:end].decode()
    names = [l.split()[-1] for l in head.splitlines() if l.startswith("property")]
    rec = np.frombuffer(data[end:], dtype=np.dtype([(n, "<i4" if n == "member" else "<u4") for n in names]))
    table = np.column_stack([rec[n].astype(np.int64) for n in names])
    order = np.lexsort(table.T[::-1])
    return head, table[order]


@pytest.mark.parametrize("command", [["sample"], ["render"], ["render", "--distribution", "gather"]],
                         ids=["sample", "render", "render-gather"])
def test_ply_under_mpi_holds_the_single_process_particles(tmp_path, command):
    """`--export-ply` under mpiexec: every rank writes its block of members into the one PLY
    (rank 0 the header): the single process's header, and its vertices member by member (the
    order inside a member follows the ranks), with colour values too."""
    out = "x.pbvr" if command[0] == "sample" else "x.npy"
    common = [*command, "--tetrahedra", "--size", "64x48", "--repetitions", "7", "-q", "--force",
              "--color-field", "energy", "--clip-plane", "3,0,0,1,0.2,0"]
    plys = {}
    for name, ranks in (("serial", 0), ("n3", 3)):
        ply = tmp_path / f"{name}.ply"
        argv = ([MPIEXEC, "-n", str(ranks)] if ranks else []) + \
            [PBVR, *common, "-o", str(tmp_path / f"{name}-{out}"), "--export-ply", str(ply)]
        done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        plys[name] = _ply_rows(ply)
    (head_a, rows_a), (head_b, rows_b) = plys["serial"], plys["n3"]
    assert head_b == head_a and "property float colour" in head_a
    assert len(rows_a) > 1000 and set(rows_a[:, -1]) == set(range(7))
    np.testing.assert_array_equal(rows_b, rows_a)


def test_streamed_rendering_under_mpi_is_the_single_process_image(tmp_path):
    """`--stream` over the ranks: each rank draws its cells' particles for a group of
    members into Z-buffers, reduced to rank 0 by the nearest entry: the single process's
    image (streamed or not), with a boundary, a clip plane and a colour field; for cell
    ranges on 2 and 3 ranks and 16 pieces on 3."""
    import json

    from test_pieces import split

    import pbvr

    opts = ["--seed", "3", "--opacity", "0:0,1:0.2", "--surface", "boundary:0.3:white",
            "--clip-plane", "3,0,0,1,0.2,0", "--color-field", "energy"]
    serial = render(tmp_path, "serial", 0, "--tetrahedra", *opts)  # 20 members (FAST)
    assert (serial.max(axis=2) > 0.05).mean() > 0.05
    pvtu = split(pbvr.sample_mesh(tetrahedra=True), tmp_path / "pieces")
    for name, ranks, source in (("n2", 2, ["--tetrahedra"]), ("n3", 3, ["--tetrahedra"]),
                                ("pieces", 3, [str(pvtu)])):
        stats = tmp_path / f"{name}.json"
        image = render(tmp_path, name, ranks, *source, *opts, "--stream", "--stream-members", "6",
                       "--stats", str(stats))
        np.testing.assert_array_equal(image, serial, err_msg=name)
        s = json.loads(stats.read_text())
        assert s["stream"] and s["passes"] == 4 and s["group"] == 6 and s["ranks"] == ranks


def test_the_streamed_reduction_keeps_the_nearest_entry_and_its_tie_rule():
    """distributed._nearest (the MPI.Op of streamed Z-buffers): per entry the smaller depth,
    an equal depth to the smaller code (the rasterisers' rule), whichever side it is on; an
    empty entry (depth bits 2^32 - 1) loses to any particle."""
    from pbvr.distributed import STREAM_KEY, nearest as _nearest

    empty = np.iinfo(np.uint32).max
    a = np.array([(5, 9), (5, 3), (7, 1), (empty, 0), (2, 8)], STREAM_KEY)
    b = np.array([(6, 1), (5, 4), (5, 9), (3, 6), (2, 2)], STREAM_KEY)
    want = np.array([(5, 9), (5, 3), (5, 9), (3, 6), (2, 2)], STREAM_KEY)
    for x, y in ((a, b), (b, a)):
        out = y.copy()
        _nearest(memoryview(x.tobytes()), memoryview(out).cast("B"), None)
        np.testing.assert_array_equal(out, want)


def test_a_particle_file_under_mpi_is_the_single_process_image(tmp_path):
    """`mpiexec -n N pbvr render FILE.pbvr`: each rank draws its block of the file's members
    (a rank without any when there are fewer members than ranks), the films summed on rank 0:
    the single process's image, colour values and --color-range included."""
    for reps, extra in ((7, []), (2, ["--color-field", "energy"])):
        pbvr_file = tmp_path / f"p{reps}.pbvr"
        done = subprocess.run([PBVR, "sample", "--tetrahedra", "--repetitions", str(reps), "-q",
                               "--force", *extra, "-o", str(pbvr_file)],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        shown = ["--color-range", "0.5:3"] if extra else []
        images = {}
        for ranks in (0, 2, 3):
            out = tmp_path / f"r{reps}-{ranks}.npy"
            argv = ([MPIEXEC, "-n", str(ranks)] if ranks else []) + \
                [PBVR, "render", str(pbvr_file), "--size", "96x72", "-q", "--force", *shown,
                 "-o", str(out)]
            done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
            assert done.returncode == 0, done.stderr
            images[ranks] = np.load(out)
        assert (images[0].max(axis=2) > 0.05).mean() > 0.05
        for ranks in (2, 3):
            np.testing.assert_array_equal(images[ranks], images[0], err_msg=f"{reps} members, {ranks} ranks")
    # What applies only when sampling is refused as in one process.
    done = subprocess.run([MPIEXEC, "-n", "2", PBVR, "render", str(pbvr_file), "--field", "energy",
                           "-o", str(tmp_path / "x.png")], capture_output=True, text=True, timeout=120)
    assert done.returncode != 0 and "--field applies when sampling" in done.stderr


WORKER_ERROR = r'''
import sys
import numpy as np
from mpi4py import MPI
from pbvr import distributed as D
from pbvr.io import sample_mesh
from pbvr.errors import PbvrError
from pbvr.scene import Scene
comm = MPI.COMM_WORLD
m = sample_mesh(tetrahedra=True)
m.cell_data = {"c": np.ones(m.n_cells)}
parts = [D.mesh_part(m, D.cell_range(m.n_cells, comm.rank, comm.size))]
if comm.rank:
    D.serve_worker(parts, comm)
    sys.exit(0)
state = D.RankState(parts, comm)
bad = Scene().replace(field="c", repetitions=4)  # a constant field without a range
try:
    comm.bcast(("sample", bad.to_dict(), 4, 0, 4), root=0)
    state.sample(bad.to_dict(), 4, 0, 4)
    raise SystemExit("the constant field was not refused")
except PbvrError as e:
    print("refused:", e, flush=True)
good = bad.replace(field="density")
comm.bcast(("sample", good.to_dict(), 4, 0, 4), root=0)  # the workers are still there
print("particles", state.sample(good.to_dict(), 4, 0, 4), flush=True)
comm.bcast(("stop",), root=0)
'''


def test_a_refused_step_leaves_the_viewers_ranks_in_step(tmp_path):
    """Under `mpiexec pbvr view`, a step that every rank refuses (a constant field without a
    range, chosen on the page) leaves the workers waiting for the next step, as rank 0's
    engine shows the error and goes on (they had left their loop: the next step hung)."""
    script = tmp_path / "worker_error.py"
    script.write_text(WORKER_ERROR)
    done = subprocess.run([MPIEXEC, "-n", "3", sys.executable, str(script)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "refused:" in done.stdout and "is constant" in done.stdout
    assert int(done.stdout.split("particles")[1].split()[0]) > 1000


DEFAULT_FIELD = r'''
import numpy as np
from mpi4py import MPI
from pbvr import distributed as D
from pbvr.io import sample_mesh
from pbvr.defaults import choose_field
comm = MPI.COMM_WORLD
m = sample_mesh()
n = m.n_cells
a = np.zeros(n)
a[D.cell_range(n, comm.size - 1, comm.size)[:5]] = 1.0  # varies only on the last rank's cells
m.cell_data = {"a": a, "b": np.linspace(0, 1, n), "ids": np.arange(n, dtype=np.int32)}
m.point_data = {}
parts = [D.mesh_part(m, D.cell_range(n, comm.rank, comm.size))]
got = D.summary(parts, None, comm)[0]
assert got == choose_field(m, passed_over=False)[0] == "a", got
print("ok", comm.rank)
'''


def test_the_default_field_follows_the_whole_meshs_extents(tmp_path):
    """The default field under MPI: a field constant on rank 0's cells but varying on another
    rank's is the whole mesh's default (its extent is reduced over the ranks)."""
    script = tmp_path / "default_field.py"
    script.write_text(DEFAULT_FIELD)
    done = subprocess.run([MPIEXEC, "-n", "3", sys.executable, str(script)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("ok") == 3  # (the ranks' lines may come interleaved)
