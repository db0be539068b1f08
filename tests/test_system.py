"""pbvr.system: the SIMD path, CPU features, cache sizes and threads the core reports, and
PBVR_SIMD / PBVR_CACHE_L2 read in a fresh process. The SIMD paths give the same particles
and image (the core's tests compare them kernel by kernel; here once end to end)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pbvr
import pbvr.system

PATHS = ("avx512", "avx2", "portable")


def child(code: str, **env) -> str:
    e = dict(os.environ)
    e.pop("PBVR_SIMD", None)
    e.pop("PBVR_CACHE_L2", None)
    e.update(env)
    e["PYTHONPATH"] = str(Path(pbvr.__file__).resolve().parent.parent) + os.pathsep + e.get("PYTHONPATH", "")
    r = subprocess.run([sys.executable, "-c", code], env=e, capture_output=True, text=True, check=True)
    return r.stdout, r.stderr


def describe_in_child(**env):
    out, err = child("import json, pbvr.system; print(json.dumps(pbvr.system.describe()))", **env)
    return json.loads(out), err


def sysfs_size(level: str, kinds) -> int:
    """The sysfs size of cpu0's cache of ``level`` and one of ``kinds``, in bytes (0: none)."""
    base = Path("/sys/devices/system/cpu/cpu0/cache")
    for d in sorted(base.glob("index*")):
        try:
            if (d / "level").read_text().strip() == level and (d / "type").read_text().strip() in kinds:
                text = (d / "size").read_text().strip()
                scale = {"K": 1 << 10, "M": 1 << 20}.get(text[-1], 1)
                return int(text.rstrip("KM")) * scale
        except OSError:
            continue
    return 0


def test_the_description_holds_what_it_says():
    d = pbvr.system.describe()
    assert d["simd"] in PATHS and d["simd"] in d["simd_supported"]
    assert d["simd_supported"][0] == "portable"
    assert d["simd_supported"] == sorted(d["simd_supported"], key=["portable", "avx2", "avx512"].index)
    assert ("avx2" in d["simd_supported"]) == ({"avx2", "fma"} <= set(d["features"]))
    c = d["caches"]
    assert c["source"] in ("sysfs", "cpuid", "defaults")
    assert 8 << 10 <= c["l1d"] <= c["l2"]
    if c["source"] == "sysfs":
        assert c["l1d"] == sysfs_size("1", ("Data", "Unified"))
        assert c["l2"] == sysfs_size("2", ("Unified", "Data"))
        assert c["l3"] == sysfs_size("3", ("Unified", "Data"))
    assert d["threads"] == len(os.sched_getaffinity(0)) or d["threads"] >= 1
    assert set(d["sizes"]) == {"render_chunk", "sampler_batch_cells", "sampler_lanes"}
    text = pbvr.system.text(d)
    assert f"simd: {d['simd']}" in text and f"threads: {d['threads']}" in text
    assert "L2 512 KiB" in pbvr.system.text({**d, "caches": {**c, "l2": 512 << 10}})


def test_pbvr_simd_forces_a_path_never_above_the_cpu():
    here = pbvr.system.describe()
    for path in PATHS:
        d, err = describe_in_child(PBVR_SIMD=path)
        assert d["simd_requested"] == path
        if path in here["simd_supported"]:
            assert (d["simd"], d["simd_note"], err) == (path, None, "")
        else:
            # The widest path below the request, said once on stderr.
            below = [p for p in here["simd_supported"] if PATHS.index(p) >= PATHS.index(path)]
            assert d["simd"] == below[-1]
            assert "not supported" in d["simd_note"] and err.count("\n") == 1 and "not supported" in err
    d, err = describe_in_child(PBVR_SIMD="sse9")
    assert d["simd"] == here["simd_supported"][-1]
    assert '"sse9"' in d["simd_note"] and err.strip() == "pbvr: " + d["simd_note"]


def test_the_l2_budget_sizes_the_batches():
    small, _ = describe_in_child(PBVR_CACHE_L2="64K")
    big, _ = describe_in_child(PBVR_CACHE_L2="8M")
    assert (small["l2_budget"], big["l2_budget"]) == (64 << 10, 8 << 20)
    # The floors (measured) below 2 MiB, larger sizes above.
    assert small["sizes"] == {"render_chunk": 32768, "sampler_batch_cells": 512, "sampler_lanes": 4096}
    assert big["sizes"] == {"render_chunk": 65536, "sampler_batch_cells": 2048, "sampler_lanes": 16384}
    # Not a size: the caches' own L2.
    bad, _ = describe_in_child(PBVR_CACHE_L2="lots")
    assert bad["l2_budget"] == bad["caches"]["l2"]


RUN = r"""
import hashlib, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from conftest import build_box_mesh
from pbvr.io.structured import split_hexahedra_to_tetrahedra
import pbvr
mesh = split_hexahedra_to_tetrahedra(build_box_mesh(dims=(9, 9, 9), point_data={"f": lambda p: np.sin(3 * p[:, 0]) + p[:, 1] * p[:, 2]}))
tf = pbvr.TransferFunction("viridis", "0:0.05,1:0.6")
p = pbvr.sample(mesh, "f", tf, repetitions=48, size=(96, 80), threads=2)
img = pbvr.render(p, tf, size=(96, 80), threads=2)
h = hashlib.sha256()
for a in (p.positions, p.scalars, p.normal_codes, p.member_offsets, img):
    h.update(np.ascontiguousarray(a).tobytes())
print(len(p), h.hexdigest())
"""


def test_every_path_gives_the_same_particles_and_image():
    tests_dir = str(Path(__file__).resolve().parent)
    got = {}
    for path in pbvr.system.describe()["simd_supported"]:
        out, _ = child(RUN.replace("sys.argv[1]", repr(tests_dir)), PBVR_SIMD=path)
        got[path] = out.split()
    n = int(next(iter(got.values()))[0])
    assert n > 10_000, got
    assert len({tuple(v) for v in got.values()}) == 1, got


def test_pbvr_info_system_says_the_path_caches_and_threads(capsys):
    """``pbvr info --system``: the path taken, the caches and the threads, as pbvr.system
    describes them; with an INPUT it is a usage line."""
    import pbvr.system
    from pbvr.cli import main

    assert main(["info", "--system"]) == 0
    out = capsys.readouterr().out
    d = pbvr.system.describe()
    assert out.strip() == pbvr.system.text().strip()
    assert d["simd"] in out and str(d["threads"]) in out
    assert main(["info", "--system", "mesh.vtu"]) != 0
    assert "without INPUT" in capsys.readouterr().err
