"""The slow fault matrix (``make stress``): every reader's files mutated by truncation at many
points, seeded bit flips and zeroed byte ranges, each mutated file read by ``pbvr.read`` and
by ``pbvr info`` in a worker process of its own (stress/fuzz_worker.py; a crash or a hang
ends the worker and fails the run, naming the file). The rules: no internal error (exit 70,
or an exception that is not a pbvr error) and no hang for any input; an error is one line; a
truncated file is refused, or reads exactly as the whole file does (the cut removed bytes
that hold nothing), and ``pbvr info`` exits 0 only then; of an ASCII file, a cut within its
last line may also read (a number cut short is still a number: nothing tells). The counts (inputs tried, faults
injected, outcomes) are printed per source. The fast parts of these checks run in
tests/test_truncated_files.py and tests/test_reader_fuzz.py."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DATA = Path(os.environ.get("PBVR_DATA", ROOT.parent / "shared" / "data"))
if not DATA.exists():
    DATA = Path("/work/shared/data")
TRUNCATIONS, FLIPS, ZEROS = 48, 40, 40


def shared(*parts):
    path = DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"{path} is not present")
    return path


def generated(kind: str, directory: Path) -> Path:
    """A file the tests write: Exodus (three netCDF flavours), CGNS (HDF5), a particle file."""
    sys.path.insert(0, str(ROOT / "tests"))
    if kind.startswith("exodus"):
        pytest.importorskip("netCDF4")
        from test_exodus_reader import write_tutorial_layout
        path = directory / f"{kind}.exo"
        write_tutorial_layout(path, fmt={"exodus-classic": "NETCDF3_CLASSIC",
                                         "exodus-64bit": "NETCDF3_64BIT_OFFSET",
                                         "exodus-netcdf4": "NETCDF4"}[kind])
        return path
    if kind == "cgns-hdf5":
        pytest.importorskip("h5py")
        from test_cgns import write_case
        path = directory / "case.cgns"
        write_case(path, steps=[0.1, 0.2])
        return path
    import pbvr
    path = directory / "set.pbvr"
    pbvr.save_particles(path, pbvr.sample(pbvr.sample_mesh(tetrahedra=False), "density",
                                          repetitions=3, size=(48, 48)))
    return path


#: Sources whose mutated file is ASCII text.
ASCII = {"vtk-legacy-ascii", "avs-ucd", "kvsml-data"}
#: name -> how to get the file mutated, its companions, and how it is read.
SOURCES = {
    "vtu-raw": lambda d: (shared("can_crush", "can.vtu"), [], "mesh"),
    "vtu-base64-zlib": lambda d: (shared("notch_fea", "notch_disp.vtu"), [], "mesh"),
    "vtu-quadratic": lambda d: (shared("synthetic_cell_tests", "TriQuadraticHexahedron.vtu"), [], "mesh"),
    "vtk-legacy-binary": lambda d: (shared("cylinder_quadratic_tets", "CylinderQuadratic.vtk"), [], "mesh"),
    "vtk-legacy-ascii": lambda d: (shared("notch_fea", "notch_stress_fixed.vtk"), [], "mesh"),
    "avs-ucd": lambda d: (shared("spx", "spx.inp"), [], "mesh"),
    "kvsml-header": lambda d: (shared("spx", "spx.kvsml"), [shared("spx", n) for n in (
        "spx_value.dat", "spx_coord.dat", "spx_connect.dat")], "mesh"),
    "kvsml-data": lambda d: (shared("spx", "spx_coord.dat"), [shared("spx", n) for n in (
        "spx.kvsml", "spx_value.dat", "spx_connect.dat")], "kvsml"),
    "plot3d-grid": lambda d: (shared("plot3d_bluntfin", "bluntfinxyz.bin"),
                              [shared("plot3d_bluntfin", "bluntfinq.bin")], "plot3d-grid"),
    "plot3d-q": lambda d: (shared("plot3d_bluntfin", "bluntfinq.bin"),
                           [shared("plot3d_bluntfin", "bluntfinxyz.bin")], "plot3d-q"),
    "adf-cgns": lambda d: (ROOT / "tests" / "data" / "adf" / "steps.cgns", [], "mesh"),
    "cgns-hdf5": lambda d: (generated("cgns-hdf5", d), [], "mesh"),
    "exodus-classic": lambda d: (generated("exodus-classic", d), [], "mesh"),
    "exodus-64bit": lambda d: (generated("exodus-64bit", d), [], "mesh"),
    "exodus-netcdf4": lambda d: (generated("exodus-netcdf4", d), [], "mesh"),
    "pbvr-particles": lambda d: (generated("pbvr", d), [], "particles"),
}


def mutations(data: bytes, seed: int):
    """``(kind, bytes)``: truncations at evenly spaced points and just short of the end, bit
    flips (1..16 bits), zeroed ranges (1 byte .. a tenth of the file)."""
    n = len(data)
    for cut in sorted(set(np.linspace(0, n - 1, TRUNCATIONS - 4).astype(int).tolist())
                      | {n - 1, n - 2, n - 3, n - 7}):
        yield "truncate", data[:cut]
    rng = np.random.default_rng(seed)
    for _ in range(FLIPS):
        buf = bytearray(data)
        for pos in rng.integers(0, n, int(rng.integers(1, 17))):
            buf[pos] ^= 1 << int(rng.integers(0, 8))
        yield "flip", bytes(buf)
    for _ in range(ZEROS):
        buf = bytearray(data)
        a = int(rng.integers(0, n))
        b = min(n, a + int(rng.integers(1, max(2, n // 10))))
        buf[a:b] = bytes(b - a)
        yield "zero", bytes(buf)


#: Seconds one input may take in the worker before it is taken for a hang (the worker's own
#: alarm stops a hang in Python after 30 s; one in a C library only this stops).
PER_INPUT_SECONDS = 90


def run_worker(items: list, tmp_path: Path) -> list:
    """The worker's outcome for each of ``items``: a worker that hangs on an input (no line
    within PER_INPUT_SECONDS) or dies is killed or restarted after it, the input recorded as
    a "hang" or a "crash"."""
    import selectors

    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "python")] + sys.path))
    results, start = [], 0
    while start < len(items):
        spec = tmp_path / f"items{start}.json"
        spec.write_text(json.dumps(items[start:]))
        log = tmp_path / f"worker{start}.err"
        with open(log, "w") as err:
            proc = subprocess.Popen([sys.executable, str(HERE / "fuzz_worker.py"), str(spec)],
                                    stdout=subprocess.PIPE, stderr=err, text=True, env=env)
        sel = selectors.DefaultSelector()
        sel.register(proc.stdout, selectors.EVENT_READ)
        done = 0
        while True:
            if not sel.select(timeout=PER_INPUT_SECONDS):
                proc.kill()
                proc.wait()
                outcome = "hang"
                break
            line = proc.stdout.readline()
            if line.startswith("{"):
                results.append(json.loads(line))
                done += 1
                continue
            if not line:
                proc.wait()
                outcome = None if start + done == len(items) else f"crash (status {proc.returncode})"
                break
        proc.stdout.close()
        start += done
        if outcome is not None:
            tail = log.read_text()[-500:].splitlines()
            results.append({"path": items[start]["path"], "read": outcome, "status": outcome,
                            "stderr": tail[-3:]})
            start += 1
    return results


def specs(how: str, path: Path, companions: list) -> tuple:
    """(read spec, cli arguments) of ``path`` read as ``how``."""
    if how in ("mesh", "kvsml"):
        target = path if how == "mesh" else next(c for c in companions if c.suffix == ".kvsml")
        return ["mesh", str(target)], ["info", str(target)]
    if how == "particles":
        return ["particles", str(path)], ["info", str(path)]
    other = str(companions[0])
    grid, q = (str(path), other) if how == "plot3d-grid" else (other, str(path))
    return ["plot3d", grid, q], ["info", grid, "--q", q]


@pytest.mark.parametrize("name", list(SOURCES))
def test_fault_matrix(tmp_path, name):
    src, companions, how = SOURCES[name](tmp_path)
    original = tmp_path / "original"
    work = tmp_path / "work"
    original.mkdir()
    work.mkdir()
    for f in [src, *companions]:
        shutil.copy(f, original / f.name)
        shutil.copy(f, work / f.name)
    data = src.read_bytes()
    orig_companions = [original / c.name for c in companions]
    original_read, _ = specs(how, original / src.name, orig_companions)
    items, kinds = [], []
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    for k, (kind, mutated) in enumerate(mutations(data, seed=sum(map(ord, name)))):
        # Each mutated input in a directory of its own, with its companions.
        d = inputs / f"{k:03d}"
        d.mkdir()
        for c in companions:
            os.link(work / c.name, d / c.name)
        (d / src.name).write_bytes(mutated)
        read, cli = specs(how, d / src.name, [d / c.name for c in companions])
        items.append({"path": str(d / src.name), "read": read, "original": name,
                      "original_read": original_read, "cli": cli})
        kinds.append(kind)
    results = run_worker(items, tmp_path)
    counts = Counter()
    bad = []
    body = data.rstrip()
    last_line = len(body) - body.rfind(b"\n") if name in ASCII else 0
    for kind, r, item in zip(kinds, results, items):
        in_last_line = Path(item["path"]).stat().st_size >= len(body) - last_line
        counts[(kind, r["read"], "exit 0" if r["status"] == 0 else f"exit {r['status']}")] += 1
        why = None
        if r["read"] == "internal" or r["status"] == 70 or str(r["read"]).startswith(("hang", "crash")):
            why = "internal error, hang or crash"
        elif r["status"] != 0 and (len(r["stderr"]) != 1 or not r["stderr"][0].startswith("pbvr: error:")):
            why = "not one line"
        elif any("Traceback" in l for l in r["stderr"]):
            why = "a traceback"
        elif kind == "truncate" and r["read"] == "different" and not in_last_line:
            why = "a truncated file read as another mesh"
        elif kind == "truncate" and r["status"] == 0 and r["read"] != "same" and not in_last_line:
            why = "a truncated file: exit 0"
        if why:
            bad.append(f"{kind} {r['path']}: {why}: read {r['read']} {r.get('message', '')!r}, "
                       f"exit {r['status']}, stderr {r['stderr'][:3]}")
    print(f"\n{name}: {len(items)} inputs ({Counter(kinds)}), outcomes:")
    for key, n in sorted(counts.items()):
        print(f"  {key[0]:9s} read {key[1]:9s} {key[2]:8s} {n}")
    assert not bad, f"{len(bad)} of {len(items)} inputs broke a rule:\n" + "\n".join(bad[:20])
