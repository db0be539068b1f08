"""SIMD paths and cache-derived sizes: warm sampling and rendering of linear tetrahedra on each
SIMD path this machine supports, against an older build, in one run.

- variants: this tree with ``PBVR_SIMD=avx2`` and with ``PBVR_SIMD=portable`` (any path the
  CPU lacks is skipped), and with ``--before DIR`` the pbvr package in DIR (a copy of
  ``python/pbvr`` with its own built ``_core``: the code before the SIMD layer); with
  ``--l2 SIZE`` (repeatable) this tree's widest path again with ``PBVR_CACHE_L2=SIZE``,
  which sizes the renderer's binning chunks and the sampler's batches for that L2 cache.
- data: the LOx post split into tetrahedra (513,375 tetrahedra, field ``energy``, the
  speed suite's orthographic 512 x 512 view, L_R = 144) and the built-in Blunt Fin sample
  as tetrahedra (field ``density``).
- warm sampling: ``pbvr.sample`` after one untimed pass in the same process, ``--inner``
  passes per run; warm rendering: ``pbvr.render`` of those particles at 512 x 512, all
  members, after one untimed frame. Process CPU time is recorded beside wall time (their
  ratio: the cores kept busy).
- the variants' runs interleaved, ``--repeats`` times, each in a fresh child process;
  medians over every timed pass.

    .venv/bin/python bench/simd.py [--repeats 5] [--inner 3] [--before /tmp/pbvr-old/python] [--l2 2M]

Writes bench/results/simd.json and bench/results/simd.md.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

NAME = "simd"
ROOT = Path(__file__).resolve().parent.parent
POST_GRID = str(common.DATA / "plot3d_lox_post" / "postxyz.bin")

#: The worker: one variant's warm passes (run with the variant's PYTHONPATH and environment).
CHILD = r'''
import json, os, sys, time, warnings
import pbvr
warnings.simplefilter("ignore")
cases, inner = json.loads(sys.argv[1]), int(sys.argv[2])
out = {"system": None, "cases": {}}
try:
    import pbvr.system
    out["system"] = pbvr.system.describe()
except (ImportError, AttributeError):
    pass
def timed(f):
    c0, t0 = time.process_time(), time.perf_counter()
    r = f()
    return r, time.perf_counter() - t0, time.process_time() - c0
for c in cases:
    mesh = pbvr.read(c["mesh"], tetrahedra=True) if c["mesh"] else pbvr.sample_mesh(tetrahedra=True)
    tf = pbvr.TransferFunction()
    kw = dict(repetitions=144, threads=2, size=(512, 512), projection="orthographic")
    p = pbvr.sample(mesh, c["field"], tf, **kw)
    res = {"sample_seconds": [], "sample_cpu_seconds": [], "render_seconds": [], "render_cpu_seconds": [],
           "particles": len(p), "cells": int(mesh.n_cells)}
    del p
    for _ in range(inner):
        p, wall, cpu = timed(lambda: pbvr.sample(mesh, c["field"], tf, **kw))
        res["sample_seconds"].append(wall)
        res["sample_cpu_seconds"].append(cpu)
        if len(p) != res["particles"]:
            raise SystemExit(f"{c['key']}: {len(p)} particles, then {res['particles']}")
    cam = pbvr.Camera.default(p.options["bounds"], "orthographic").orbit(30.0, 20.0, 1.0)
    rkw = dict(camera=cam, size=(512, 512), threads=2)
    img = pbvr.render(p, tf, **rkw)
    for _ in range(inner):
        img2, wall, cpu = timed(lambda: pbvr.render(p, tf, **rkw))
        res["render_seconds"].append(wall)
        res["render_cpu_seconds"].append(cpu)
    import hashlib, numpy as np
    res["image_sha256"] = hashlib.sha256(np.ascontiguousarray(img2).tobytes()).hexdigest()
    res["particles_sha256"] = hashlib.sha256(np.ascontiguousarray(p.positions).tobytes()).hexdigest()
    out["cases"][c["key"]] = res
print(json.dumps(out))
'''

CASES = [
    {"key": "LOx post (tetrahedra)", "mesh": POST_GRID, "field": "energy"},
    {"key": "Blunt Fin (tetrahedra)", "mesh": None, "field": "density"},
]

#: Issue 28's targets on the AVX2 machine: key -> (direction, value, what).
TARGETS = {
    "sample_post_avx2": (">=", 30e6, "sampling, LOx post tetrahedra, warm, avx2, particles/s"),
    "render_post_avx2": (">=", 150e6, "rendering, LOx post 512 x 512, all members, warm, avx2, particles/s"),
    "portable_over_avx2_sampling": ("<=", 2.0, "portable / avx2 sampling time, LOx post"),
    "portable_over_avx2_rendering": ("<=", 2.0, "portable / avx2 rendering time, LOx post"),
}


def say(*a):
    print(*a, file=sys.stderr, flush=True)


def run_child(package_dir, env_extra: dict, inner: int) -> dict:
    env = dict(os.environ)
    env.pop("PBVR_SIMD", None)
    env.pop("PBVR_CACHE_L2", None)
    env.update(env_extra)
    env["PYTHONPATH"] = str(package_dir) + os.pathsep + env.get("PYTHONPATH", "")
    r = subprocess.run([sys.executable, "-c", CHILD, json.dumps(CASES), str(inner)], check=True, env=env,
                       capture_output=True, text=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="interleaved runs of every variant (default 5)")
    ap.add_argument("--inner", type=int, default=3, help="timed passes per case and run (default 3)")
    ap.add_argument("--before", help="a pbvr package directory to compare with (see the module doc)")
    ap.add_argument("--before-name", default="before", help="its name in the tables")
    ap.add_argument("--l2", action="append", default=[], help="also the widest path with PBVR_CACHE_L2=SIZE")
    args = ap.parse_args(argv)
    common.import_pbvr(NAME)
    import pbvr.system
    here = pbvr.system.describe()
    this = ROOT / "python"
    variants = {}
    for level in ("avx512", "avx2", "portable"):
        if level in here["simd_supported"]:
            variants[level] = (this, {"PBVR_SIMD": level})
    widest = here["simd_supported"][-1]
    for size in args.l2:
        variants[f"{widest}, L2 budget {size}"] = (this, {"PBVR_SIMD": widest, "PBVR_CACHE_L2": size})
    if args.before:
        variants[args.before_name] = (Path(args.before), {})
    data = {"benchmark": NAME, "date": common.utc_now(), "machine": common.machine(), "system": here,
            "command": common.command(), "threads": 2, "repeats": args.repeats, "inner": args.inner,
            "variants": {k: {"package": str(v[0]), "env": v[1]} for k, v in variants.items()},
            "load_average_start": os.getloadavg()}
    t0 = time.perf_counter()
    runs = {k: [] for k in variants}
    for r in range(args.repeats):
        for k, (pkg, env) in variants.items():
            runs[k].append(run_child(pkg, env, args.inner))
        say(f"run {r + 1}/{args.repeats} done, load {os.getloadavg()[0]:.2f}")
    data["load_average_end"] = os.getloadavg()
    data["seconds"] = time.perf_counter() - t0
    results = {}
    for k, rs in runs.items():
        results[k] = {"system": rs[0]["system"], "cases": {}}
        for c in CASES:
            key = c["key"]
            per = [x["cases"][key] for x in rs]
            n = per[0]["particles"]
            cat = {f: [t for x in per for t in x[f]] for f in ("sample_seconds", "sample_cpu_seconds", "render_seconds", "render_cpu_seconds")}
            s_med, r_med = statistics.median(cat["sample_seconds"]), statistics.median(cat["render_seconds"])
            results[k]["cases"][key] = {
                **cat, "particles": n, "cells": per[0]["cells"],
                "sample_median_s": s_med, "sample_rate": n / s_med,
                "sample_cores_busy": statistics.median(c_ / w for c_, w in zip(cat["sample_cpu_seconds"], cat["sample_seconds"])),
                "render_median_s": r_med, "render_rate": n / r_med,
                "image_sha256": sorted({x["image_sha256"] for x in per}),
                "particles_sha256": sorted({x["particles_sha256"] for x in per}),
            }
    data["results"] = results
    post = "LOx post (tetrahedra)"
    got = {}
    if "avx2" in results:
        a = results["avx2"]["cases"][post]
        got["sample_post_avx2"] = a["sample_rate"]
        got["render_post_avx2"] = a["render_rate"]
        if "portable" in results:
            p = results["portable"]["cases"][post]
            got["portable_over_avx2_sampling"] = p["sample_median_s"] / a["sample_median_s"]
            got["portable_over_avx2_rendering"] = p["render_median_s"] / a["render_median_s"]
    data["targets"] = common.evaluate_targets(TARGETS, got)
    # Every variant must give the same particles and images.
    data["same_bits"] = {c["key"]: len({tuple(r["cases"][c["key"]]["particles_sha256"]) for r in results.values()}) == 1
                         and len({tuple(r["cases"][c["key"]]["image_sha256"]) for r in results.values()}) == 1
                         for c in CASES}
    paths = common.write_results(NAME, data, markdown(data))
    say("wrote " + ", ".join(common.relative(p) for p in paths))
    return 0


def markdown(data) -> str:
    res = data["results"]
    lines = [f"## SIMD paths ({data['date']})", "", common.machine_markdown(data["machine"])]
    s = data["system"]
    c = s["caches"]
    lines += [f"- SIMD paths supported: {', '.join(s['simd_supported'])}; caches L1d {c['l1d'] >> 10} KiB, "
              f"L2 {c['l2'] >> 10} KiB, L3 {c['l3'] >> 20} MiB ({c['source']}); threads {s['threads']}",
              f"- command: `{data['command']['line']}`",
              f"- {data['repeats']} interleaved runs x {data['inner']} warm passes per variant, 2 threads; "
              f"load average {data['load_average_start'][0]:.2f} at the start, {data['load_average_end'][0]:.2f} at the end",
              ""]
    t = data["targets"]
    lines += ["### Targets", "", common.markdown_table(
        ["target", "measured", "goal", "met"],
        [[v["what"], v["measured"], f"{v['direction']} {common.fmt(v['target'])}", v["met"]] for v in t.values()],
        align="lrrr"), ""]
    base = next(iter(res))
    for case in CASES:
        key = case["key"]
        first = res[base]["cases"][key]
        lines += [f"### {key}: {first['cells']:,} cells, {first['particles']:,} particles", ""]
        rows = []
        for k, r in res.items():
            x = r["cases"][key]
            b = res[base]["cases"][key]
            sizes = (r.get("system") or {}).get("sizes") or {}
            rows.append([k, x["sample_median_s"], x["sample_rate"] / 1e6, x["sample_cores_busy"],
                         x["sample_median_s"] / b["sample_median_s"], x["render_median_s"] * 1e3, x["render_rate"] / 1e6,
                         x["render_median_s"] / b["render_median_s"],
                         ", ".join(f"{n} {v}" for n, v in sizes.items()) or "-"])
        lines += [common.markdown_table(
            ["variant", "sample s", "sample M/s", "cores busy", f"time / {base}", "render ms", "render M/s",
             f"time / {base}", "derived sizes"], rows, align="lrrrrrrrl"), ""]
        lines.append(f"Same particles and image in every variant: {common.fmt(data['same_bits'][key])}.")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
