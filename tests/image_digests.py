"""Digests of images made through every front end, to hold their bits fixed across changes of
structure (``tests/data/image_digests.json``; ``tests/test_image_digests.py`` compares).

Each case makes one float image (the ``.npy`` output of the command line, or the array the API
or the viewer's engine returns) of small sizes and few members; its digest is the SHA-256 of
the float32 array's bytes with its shape. Run as a script to print or (``--write``) record the
digests of this build:

    python tests/image_digests.py [--write] [--only NAME ...]
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DIGESTS = HERE / "data" / "image_digests.json"
BIN = Path(sys.executable).parent
MPIEXEC = shutil.which("mpiexec", path=str(BIN)) or shutil.which("mpiexec")
SMALL = ["--size", "64x48", "--repetitions", "8"]
OPACITY = ["--opacity", "0:0,0.3:0.05,1:0.4"]


def digest(image) -> str:
    arr = np.ascontiguousarray(np.asarray(image, dtype=np.float32))
    h = hashlib.sha256(repr(arr.shape).encode())
    h.update(arr.tobytes())
    return h.hexdigest()[:24]


class Inputs:
    """The files the cases read, written once into ``root``: the built-in sample as one .vtu
    of tetrahedra, the same split into 6 pieces (a .pvtu), a 3-step .pvd series, a .pbvr file."""

    def __init__(self, root: Path):
        import pbvr
        from pbvr.io.vtu import write_vtu

        self.root = root
        root.mkdir(parents=True, exist_ok=True)
        mesh = pbvr.sample_mesh(tetrahedra=True)
        self.vtu = root / "bluntfin.vtu"
        write_vtu(self.vtu, mesh)
        sys.path.insert(0, str(HERE))
        from test_pieces import split  # the pieces of the readers' tests
        from test_time_series import moving_series

        self.pvtu = split(mesh, root / "pieces")
        self.pvd = moving_series(root, n=3, dims=(5, 4, 4))
        self.pbvr = root / "sample.pbvr"
        code = cli(["sample", "--size", "64x48", "--repetitions", "8", *OPACITY, "-q",
                    "--force", "-o", str(self.pbvr)])
        assert code == 0


def cli(argv) -> int:
    from pbvr.cli import main

    return main([str(a) for a in argv])


def cli_image(tmp: Path, name: str, argv) -> np.ndarray:
    out = tmp / f"{name}.npy"
    code = cli(["render", *argv, "-q", "--force", "-o", out])
    if code != 0:
        raise RuntimeError(f"{name}: pbvr render exited {code}")
    return np.load(out)


def mpi_image(tmp: Path, name: str, ranks: int, argv) -> np.ndarray:
    out = tmp / f"{name}.npy"
    cmd = [MPIEXEC, "-n", str(ranks), str(BIN / "pbvr"), "render", *map(str, argv), "-q",
           "--force", "-o", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if done.returncode != 0:
        raise RuntimeError(f"{name}: {done.stderr.strip()}")
    return np.load(out)


def cli_cases(inp: Inputs):
    """``(name, argv)`` of the one-shot command line's cases."""
    s, o = SMALL, OPACITY
    yield "cli-default", [*s]
    yield "cli-tetrahedra", ["--tetrahedra", *s, *o]
    yield "cli-metropolis", ["--sampler", "metropolis", *s, *o]
    yield "cli-uniform", ["--sampler", "uniform", *s, *o]
    yield "cli-subpixel2", ["--subpixel", "2", "--size", "64x48", "--repetitions", "2", *o]
    yield "cli-colormap-range", ["--colormap", "turbo", "--range", "0.9:3.0", *s, *o]
    yield "cli-orthographic", ["--projection", "orthographic", *s, *o]
    yield "cli-view", ["--azimuth", "30", "--elevation", "20", "--zoom", "1.3", *s, *o]
    yield "cli-background", ["--background", "1,1,1", *s, *o]
    yield "cli-no-shading", ["--no-shading", *s, *o]
    yield "cli-seed", ["--seed", "7", *s, *o]
    yield "cli-particle-size", ["--particle-size", "0.08", *s, *o]
    yield "cli-unit-distance", ["--opacity-unit-distance", "0.5", *s, *o]
    yield "cli-clip-plane", ["--clip-plane", "0,0,0,1,0,0", *s, *o]
    yield "cli-clip-box", ["--clip-box", "-2:8,0:6,0:4", *s, *o]
    yield "cli-colour-field", ["--color-field", "energy", *s, *o]
    yield "cli-surface-boundary", ["--surface", "boundary:0.3", *s, *o]
    yield "cli-isosurface", ["--isosurface", "1.5", *s, *o]
    yield "cli-stream", ["--stream", *s, *o]
    yield "cli-stream-group3", ["--stream", "--stream-members", "3", *s, *o]
    yield "cli-target-noise", ["--target-noise", "0.06", "--repetitions", "32",
                               "--size", "64x48", *o]
    yield "cli-vtu", [inp.vtu, *s, *o]
    yield "cli-vtu-chunked", [inp.vtu, "--chunk-cells", "40000", *s, *o]
    yield "cli-pieces", [inp.pvtu, *s, *o]
    yield "cli-pieces-stream", [inp.pvtu, "--stream", *s, *o]
    yield "cli-pieces-colour", [inp.pvtu, "--color-field", "energy", *s, *o]
    yield "cli-pbvr", [inp.pbvr, "--size", "64x48"]
    yield "cli-pbvr-view", [inp.pbvr, "--size", "64x48", "--azimuth", "40", "--colormap",
                            "turbo"]
    yield "cli-time-step", [inp.pvd, "--time-step", "1", "--size", "40x32", "--repetitions",
                            "4"]


def api_cases(inp: Inputs):
    """``(name, make_image)`` of the Python API's cases."""
    import pbvr

    def sampled(**kw):
        mesh = pbvr.sample_mesh(tetrahedra=True)
        tf = pbvr.TransferFunction("viridis", "0:0,0.3:0.05,1:0.4")
        return mesh, tf, pbvr.sample(mesh, None, tf, repetitions=8, size=(64, 48), seed=3, **kw)

    def api_render():
        mesh, tf, p = sampled()
        return pbvr.render(p, tf, size=(64, 48))

    def api_members():
        mesh, tf, p = sampled()
        return pbvr.render(p, tf, size=(64, 48), members=3)

    def api_camera():
        mesh, tf, p = sampled()
        cam = pbvr.Camera.default(mesh).orbit(25, 15)
        return pbvr.render(p, tf, size=(64, 48), camera=cam)

    def api_progressive():
        mesh = pbvr.sample_mesh(tetrahedra=True)
        tf = pbvr.TransferFunction("viridis", "0:0,0.3:0.05,1:0.4")
        last = None
        for frame in pbvr.progressive(mesh, None, tf, repetitions=8, size=(64, 48), seed=3):
            last = frame.image
        return last

    def api_renderer():
        mesh, tf, p = sampled()
        r = pbvr.Renderer(tf, size=(64, 48))
        r.add(p, p.members[:5])
        r.add(p, p.members[5:])
        return r.image()

    def api_reuse():
        mesh, tf, p = sampled()
        tf2 = pbvr.TransferFunction("viridis", "0:0,0.3:0.02,1:0.3")
        p2 = pbvr.sample(mesh, None, tf2, repetitions=8, size=(64, 48), seed=3, reuse=p)
        return pbvr.render(p2, tf2, size=(64, 48))

    yield "api-render", api_render
    yield "api-members3", api_members
    yield "api-camera", api_camera
    yield "api-progressive-last", api_progressive
    yield "api-renderer-add", api_renderer
    yield "api-reuse-thin", api_reuse


def viewer_cases(inp: Inputs):
    from pbvr.scene import Scene

    def still(scene):
        from pbvr.viewer.engine import ViewEngine

        engine = ViewEngine(scene)
        try:
            engine.request()
            if not engine.wait_idle(120) or engine.error is not None:
                raise RuntimeError(f"viewer: {engine.error}")
            return engine.still_image(1)
        finally:
            engine.close()

    base = dict(opacity="0:0,0.3:0.05,1:0.4", repetitions=8, size=(64, 48))
    yield "viewer-still", lambda: still(Scene(tetrahedra=True, **base))
    yield "viewer-still-pieces", lambda: still(Scene(input=str(inp.pvtu), **base))
    yield "viewer-still-clip-colour", lambda: still(Scene(
        tetrahedra=True, clip_planes=("0,0,0,1,0,0",), colour_field="energy", **base))


def series_cases(inp: Inputs, tmp: Path):
    def frames():
        out = tmp / "frames"
        code = cli(["render", inp.pvd, "--time-steps", "all", "--size", "40x32",
                    "--repetitions", "4", "-q", "--force", "-o", f"{out}/"])
        if code != 0:
            raise RuntimeError(f"series: exit {code}")
        pngs = sorted(out.glob("*.png"))
        from PIL import Image

        return np.stack([np.asarray(Image.open(p), dtype=np.float32) for p in pngs])

    yield "series-frames", frames


def mpi_cases(inp: Inputs):
    s, o = SMALL, OPACITY
    for n in (2, 3):
        for dist in ("members", "gather"):
            yield f"mpi{n}-{dist}", n, ["--tetrahedra", "--distribution", dist, *s, *o]
    yield "mpi2-pieces", 2, [inp.pvtu, *s, *o]
    yield "mpi3-pieces", 3, [inp.pvtu, *s, *o]
    yield "mpi2-vtu-ranges", 2, [inp.vtu, *s, *o]
    yield "mpi3-stream", 3, ["--stream", *s, *o]
    yield "mpi2-target-noise", 2, ["--target-noise", "0.06", "--repetitions", "32",
                                   "--size", "64x48", *o]
    yield "mpi2-pbvr", 2, [inp.pbvr, "--size", "64x48"]
    yield "mpi2-clip-colour", 2, ["--clip-plane", "0,0,0,1,0,0", "--color-field", "energy",
                                  *s, *o]
    yield "mpi2-surface", 2, ["--surface", "boundary:0.3", *s, *o]


def compute(only=None, with_mpi=True) -> dict:
    """``{case: digest}`` of every case (or those named in ``only``)."""
    out = {}
    want = (lambda name: True) if not only else (lambda name: name in only)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        inp = Inputs(tmp / "inputs")
        for name, argv in cli_cases(inp):
            if want(name):
                out[name] = digest(cli_image(tmp, name, argv))
        for group in (api_cases(inp), viewer_cases(inp), series_cases(inp, tmp)):
            for name, make in group:
                if want(name):
                    out[name] = digest(make())
        if with_mpi and MPIEXEC is not None:
            for name, ranks, argv in mpi_cases(inp):
                if want(name):
                    out[name] = digest(mpi_image(tmp, name, ranks, argv))
    return out


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--write", action="store_true", help="record into " + str(DIGESTS))
    p.add_argument("--only", nargs="*")
    args = p.parse_args(argv)
    os.environ.setdefault("PBVR_THREADS", "2")
    got = compute(args.only)
    print(json.dumps(got, indent=1))
    if args.write:
        DIGESTS.parent.mkdir(parents=True, exist_ok=True)
        DIGESTS.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
