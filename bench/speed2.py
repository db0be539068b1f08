"""Speed, round two: warm rendering rates against the streaming-copy limit, one-shot
``pbvr render`` stage by stage, and the cost of a coarse (2-member) frame, in one run.

- copy bandwidth: ``np.copyto`` of a 256 MiB float64 array (read plus write counted), median of
  7; the rendering limit is that bandwidth over the 20 bytes a particle occupies (a frame reads
  every particle once, and nothing can be faster than streaming them).
- warm rendering: ``pbvr.render`` of the Blunt Fin and the LOx post at L_R = 144 (particles
  sampled for 512 x 512, the speed suite's orthographic view and transfer function), at
  512 x 512 and at 1920 x 1080 (the same particles, so footprints of about 2.1 pixels a side
  there), and 2-member frames (``members=2``) of both; the cases interleaved, medians.
- one-shot: ``pbvr render`` in a fresh process (the demo's command of the Makefile, and the
  post with the speed suite's view), wall time and its ``--stats`` stage times, interleaved;
  the warm render of the same particles (a ``pbvr sample`` file) in-process gives the ratio.
- ``--before DIR``: also run the one-shot commands and the warm cases with the pbvr package in
  DIR (a copy of ``python/pbvr`` with its built ``_core``), interleaved with this tree's.

    .venv/bin/python bench/speed2.py [--repeats 7] [--before /tmp/pbvr-before/python]

Writes bench/results/speed2.json and bench/results/speed2.md.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

NAME = "speed2"
ROOT = Path(__file__).resolve().parent.parent
POST_GRID = "/work/shared/data/plot3d_lox_post/postxyz.bin"
PBVR = str(ROOT / ".venv" / "bin" / "pbvr")
DEMO_ARGS = ["--tetrahedra", "--field", "density", "--azimuth", "-50", "--elevation", "35",
             "--zoom", "1.1", "--range", "0.9:3.0", "--opacity",
             "0:0,0.06:0,0.12:0.05,0.4:0.15,1:0.6", "--colormap", "turbo", "--repetitions", "144"]
POST_ARGS = [POST_GRID, "--tetrahedra", "--field", "energy", "--projection", "orthographic",
             "--azimuth", "30", "--elevation", "20", "--repetitions", "144"]
SIZES = ((512, 512), (1920, 1080))

#: The warm-rate worker: run in a child so that `--before` can point it at another package.
WARM_CHILD = r'''
import json, sys, time
import pbvr
tf = pbvr.TransferFunction()
cases = json.loads(sys.argv[1])
out = {}
sets = {}
for c in cases:
    f = c["file"]
    if f not in sets:
        sets[f] = pbvr.load_particles(f)
    p = sets[f]
    cam = pbvr.Camera.default(p.options["bounds"], c["projection"]).orbit(c["azimuth"], c["elevation"], c["zoom"])
    tfc = pbvr.TransferFunction(c["colormap"]) if c.get("colormap") else tf
    kw = dict(camera=cam, size=tuple(c["size"]), members=c["members"], threads=2)
    pbvr.render(p, tfc, **kw)
    t = []
    for _ in range(c["repeats"]):
        t0 = time.perf_counter()
        pbvr.render(p, tfc, **kw)
        t.append(time.perf_counter() - t0)
    n = len(p) if c["members"] is None else int(p.member_offsets[c["members"]])
    out[c["key"]] = {"seconds": t, "particles": n}
print(json.dumps(out))
'''


def say(*a):
    print(*a, file=sys.stderr, flush=True)


def copy_bandwidth(repeats: int = 7) -> dict:
    a = np.ones(1 << 25)
    b = np.empty_like(a)
    np.copyto(b, a)
    t = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        np.copyto(b, a)
        t.append(time.perf_counter() - t0)
    med = statistics.median(t)
    return {"bytes": 2 * a.nbytes, "seconds": t, "bandwidth": 2 * a.nbytes / med,
            "best_bandwidth": 2 * a.nbytes / min(t)}


def env_for(package_dir):
    env = dict(os.environ)
    if package_dir:
        env["PYTHONPATH"] = str(package_dir) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def one_shot(args_list, package_dir, work: Path, tag: str) -> dict:
    stats = work / f"{tag}.json"
    cmd = [sys.executable, "-c", "import sys; from pbvr.cli import main; sys.exit(main())",
                                     "render", *args_list, "--stats", str(stats), "-o",
           str(work / f"{tag}.png"), "--force", "-q"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env_for(package_dir), stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    s = json.loads(stats.read_text())
    return {"wall_seconds": wall, **{k: v for k, v in s.items() if k.endswith("_seconds")},
            "particles": s.get("particles")}


def warm(cases, package_dir) -> dict:
    r = subprocess.run([sys.executable, "-c", WARM_CHILD, json.dumps(cases)], check=True,
                       env=env_for(package_dir), capture_output=True, text=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def med(xs):
    return statistics.median(xs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=7, help="interleaved runs (default 7)")
    ap.add_argument("--inner", type=int, default=3, help="timed renders per warm case and run")
    ap.add_argument("--before", help="a pbvr package directory to compare with (see the module doc)")
    args = ap.parse_args(argv)
    common.import_pbvr(NAME)
    t_start = time.perf_counter()
    data = {"benchmark": NAME, "date": common.utc_now(), "machine": common.machine(),
            "command": common.command(), "threads": 2, "repeats": args.repeats,
            "load_average_start": os.getloadavg()}
    data["copy"] = copy_bandwidth()
    say(f"copy bandwidth {data['copy']['bandwidth'] / 1e9:.1f} GB/s")
    work = Path(tempfile.mkdtemp(prefix="pbvr-speed2-"))
    # The particle sets: the speed suite's (default transfer function, orthographic 512^2), and
    # the demo's (its own options).
    files = {"Blunt Fin": work / "fin.pbvr", "LOx post": work / "post.pbvr", "demo": work / "demo.pbvr"}
    common_sample = ["--projection", "orthographic", "--repetitions", "144", "--force", "-q"]
    subprocess.run([PBVR, "sample", "--tetrahedra", "--field", "density", *common_sample, "-o", str(files["Blunt Fin"])], check=True)
    subprocess.run([PBVR, "sample", POST_GRID, "--tetrahedra", "--field", "energy", *common_sample, "-o", str(files["LOx post"])], check=True)
    # The demo's sampling options (its view options are the render's only).
    demo_sample = [x for i, x in enumerate(DEMO_ARGS) if x not in ("--azimuth", "--elevation", "--zoom")
                   and (i == 0 or DEMO_ARGS[i - 1] not in ("--azimuth", "--elevation", "--zoom"))]
    subprocess.run([PBVR, "sample", *demo_sample, "--force", "-q", "-o", str(files["demo"])], check=True)
    view = {"projection": "orthographic", "azimuth": 30.0, "elevation": 20.0, "zoom": 1.0}
    cases = []
    for name in ("Blunt Fin", "LOx post"):
        for size in SIZES:
            for members in (None, 2):
                key = f"{name} {size[0]}x{size[1]} {'all' if members is None else members}"
                cases.append({"key": key, "file": str(files[name]), "size": size, "members": members,
                              "repeats": args.inner, **view})
    cases.append({"key": "demo 512x512 all", "file": str(files["demo"]), "size": (512, 512), "members": None,
                  "repeats": args.inner, "projection": "perspective", "azimuth": -50.0, "elevation": 35.0,
                  "zoom": 1.1, "colormap": "turbo"})
    trees = {"after": None}
    if args.before:
        trees = {"before": args.before, "after": None}
    warm_runs = {t: [] for t in trees}
    shots = {t: {"demo": [], "LOx post": []} for t in trees}
    for r in range(args.repeats):
        for t, pkg in trees.items():
            warm_runs[t].append(warm(cases, pkg))
            shots[t]["demo"].append(one_shot(DEMO_ARGS, pkg, work, f"demo-{t}"))
            shots[t]["LOx post"].append(one_shot(POST_ARGS, pkg, work, f"post-{t}"))
        say(f"run {r + 1}/{args.repeats} done, load {os.getloadavg()[0]:.2f}")
    limit = data["copy"]["bandwidth"] / 20.0
    results = {}
    for t in trees:
        w = {}
        for c in cases:
            secs = [s for run in warm_runs[t] for s in run[c["key"]]["seconds"]]
            n = warm_runs[t][0][c["key"]]["particles"]
            w[c["key"]] = {"particles": n, "median_seconds": med(secs), "rate": n / med(secs),
                           "copy_limit_ratio": n / med(secs) / limit, "seconds": secs}
        o = {}
        for name, runs in shots[t].items():
            keys = [k for k in runs[0] if k.endswith("_seconds")]
            o[name] = {k: med([x[k] for x in runs if x.get(k) is not None]) for k in keys}
            o[name]["particles"] = runs[0]["particles"]
            o[name]["runs"] = runs
        o["demo"]["warm_render_seconds"] = w["demo 512x512 all"]["median_seconds"]
        o["demo"]["one_shot_over_warm"] = o["demo"]["render_seconds"] / o["demo"]["warm_render_seconds"]
        results[t] = {"warm": w, "one_shot": o}
    data.update(results=results, copy_limit_rate=limit, load_average_end=os.getloadavg(),
                wall_s=time.perf_counter() - t_start)
    common.write_results(NAME, data, markdown(data))
    say(f"wrote bench/results/{NAME}.json and .md")
    return 0


def markdown(data) -> str:
    res = data["results"]
    trees = list(res)
    lim = data["copy_limit_rate"]
    lines = [f"# Speed, round two ({data['date']})", "", common.machine_markdown(data["machine"]), "",
             f"Command: `{data['command']['line']}`; 2 threads; {data['repeats']} interleaved runs"
             f" ({', '.join(trees)}), medians. Load average at the start "
             f"{data['load_average_start'][0]:.2f}, at the end {data['load_average_end'][0]:.2f} "
             "(the machine is shared).", "",
             f"Copy bandwidth (np.copyto, 256 MiB, read + write): {data['copy']['bandwidth'] / 1e9:.1f} GB/s "
             f"(best {data['copy']['best_bandwidth'] / 1e9:.1f}); streaming limit at 20 bytes a particle: "
             f"{lim / 1e6:.0f} M particles/s.", "", "## Warm rendering", ""]
    head = ["case", "particles"] + [f"{t} ms" for t in trees] + [f"{t} M/s" for t in trees] + [f"{t} / copy limit" for t in trees]
    rows = []
    for key, w in res[trees[-1]]["warm"].items():
        rows.append([key, f"{w['particles']:,}"] + [common.fmt(res[t]["warm"][key]["median_seconds"] * 1e3) for t in trees]
                    + [common.fmt(res[t]["warm"][key]["rate"] / 1e6) for t in trees]
                    + [common.fmt(res[t]["warm"][key]["copy_limit_ratio"]) for t in trees])
    lines += [common.markdown_table(head, rows), "", "## One-shot `pbvr render` (fresh process), seconds", ""]
    stages = ["wall_seconds", "setup_seconds", "load_seconds", "sampling_seconds", "render_seconds", "png_seconds"]
    head = ["run", "tree"] + [s.replace("_seconds", "") for s in stages]
    rows = []
    for name in ("demo", "LOx post"):
        for t in trees:
            o = res[t]["one_shot"][name]
            rows.append([name, t] + [common.fmt(o.get(s)) if o.get(s) is not None else "-" for s in stages])
    lines += [common.markdown_table(head, rows), ""]
    for t in trees:
        d = res[t]["one_shot"]["demo"]
        lines.append(f"- {t}: the demo's one-shot render {d['render_seconds'] * 1e3:.1f} ms against "
                     f"{d['warm_render_seconds'] * 1e3:.1f} ms warm: {d['one_shot_over_warm']:.2f}x")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
