"""Reads mutated input files as `pbvr info` and pbvr.read do and reports each outcome as a
JSON line (run in a process of its own, so that a crash ends the worker, not the stress run).

argv: a JSON file holding ``[{"path", "read", "original", "original_read", "cli"}, ...]``:
``read`` how to read the mutated file, ``["mesh", PATH]`` (pbvr.read),
``["particles", PATH]`` (pbvr.load_particles) or ``["plot3d", GRID, Q]``; ``original_read``
the same for the file before it was mutated (``original`` names it); ``cli`` the `pbvr`
arguments that read the mutated file."""

import contextlib
import hashlib
import io
import json
import signal
import sys
import warnings

import numpy as np

import pbvr
from pbvr.cli import main
from pbvr.errors import PbvrError

SECONDS = 30


class Hang(Exception):
    pass


def _alarm(*_):
    raise Hang()


def digest(obj) -> str:
    h = hashlib.sha256()
    if isinstance(obj, pbvr.Mesh):
        arrays = [obj.points, obj.cell_types, obj.offsets, obj.connectivity]
        arrays += [obj.point_data[k] for k in sorted(obj.point_data)]
        arrays += [obj.cell_data[k] for k in sorted(obj.cell_data)]
    else:
        arrays = [obj.positions, obj.scalars]
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def read(spec):
    kind, *paths = spec
    if kind == "mesh":
        return pbvr.read(paths[0])
    if kind == "particles":
        return pbvr.load_particles(paths[0])
    return pbvr.io.read_plot3d(paths[0], paths[1])


def outcome(item: dict, originals: dict) -> dict:
    out = {"path": item["path"]}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            got = read(item["read"])
        out["read"] = "same" if digest(got) == originals[item["original"]] else "different"
    except PbvrError as e:
        out["read"] = "refused"
        out["message"] = str(e)
    except Hang:
        out["read"] = "hang"
    except Exception as e:  # noqa: BLE001 - an internal error: what the stress run looks for
        out["read"] = "internal"
        out["message"] = f"{type(e).__name__}: {e}"
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            out["status"] = main(item["cli"])
    except Hang:
        out["status"] = "hang"
    except SystemExit as e:
        out["status"] = e.code
    out["stderr"] = [l for l in err.getvalue().splitlines() if "warning" not in l]
    return out


def main_worker(spec: str) -> None:
    items = json.loads(open(spec).read())
    signal.signal(signal.SIGALRM, _alarm)
    originals = {}
    for item in items:
        if item["original"] not in originals:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                originals[item["original"]] = digest(read(item["original_read"]))
    for item in items:
        signal.alarm(SECONDS)
        try:
            print(json.dumps(outcome(item, originals)), flush=True)
        finally:
            signal.alarm(0)


if __name__ == "__main__":
    main_worker(sys.argv[1])
