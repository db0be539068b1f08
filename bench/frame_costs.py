"""Frame costs: warm rendering rates against the streaming-copy limit, one-shot
``pbvr render`` stage by stage, and the cost of a coarse (2-member) frame, in one run.

- copy bandwidth: ``np.copyto`` of a 256 MiB float64 array (read plus write counted), median of
  7; the rendering limit is that bandwidth over the 20 bytes a particle occupies (a frame reads
  every particle once, and nothing can be faster than streaming them).
- warm rendering: ``pbvr.render`` of the Blunt Fin and the LOx post at L_R = 144 (particles
  sampled for 512 x 512, bench/paper_tables.py's orthographic view and transfer function), at
  512 x 512 and at 1920 x 1080 (the same particles, so footprints of about 2.1 pixels a side
  there), and 2-member frames (``members=2``) of both; the cases interleaved, medians.
- one-shot: ``pbvr render`` in a fresh process (the demo's command of the Makefile, and the
  post with bench/paper_tables.py's view), wall time and its ``--stats`` stage times, interleaved;
  the warm render of the same particles (a ``pbvr sample`` file) in-process gives the ratio.
- the issue's 1080p set: the post sampled for 1920 x 1080 at L_R = 64 (about 23 M particles,
  one-pixel footprints), drawn whole at 1920 x 1080.
- the exact sampler against the paper's Metropolis sampler on the same set, warm, interleaved:
  the dense case of the samplers' benchmark (the Blunt Fin's tetrahedra, opacity ``0:0,1:0.25``,
  L_R = 144, 10.3 M particles) and the post at L_R = 144 (``sampler_child``).
- pbvr's full frame of the post (512 x 512, L_R = 144) against VTK's fastest mapper on it
  (``vtkProjectedTetrahedraMapper``; the ray caster takes seconds a frame there: bench/paper_tables.py)
  in the same run, through bench/paper_tables.py's VTK child; ``--vtk-python`` names an interpreter
  with ``vtk`` (default: this one if it has it), ``--no-vtk`` skips it.
- ``--before DIR``: also run the one-shot commands and the warm cases with the pbvr package in
  DIR (a copy of ``python/pbvr`` with its built ``_core``), interleaved with this tree's.

The markdown's first table holds the issue's targets, each with its verdict.

    .venv/bin/python bench/frame_costs.py [--repeats 7] [--before /tmp/pbvr-before/python]

Writes bench/results/frame_costs.json and bench/results/frame_costs.md.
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

NAME = "frame_costs"
ROOT = Path(__file__).resolve().parent.parent
POST_GRID = common.POST_GRID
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


#: The samplers' worker: warm passes of the exact sampler and the paper's Metropolis sampler,
#: alternated, on the same meshes and transfer functions.
SAMPLER_CHILD = r'''
import json, sys, time, warnings
import pbvr
warnings.simplefilter("ignore")
cases = json.loads(sys.argv[1])
inner = int(sys.argv[2])
out = {}
for c in cases:
    mesh = pbvr.read(c["mesh"], tetrahedra=True) if c["mesh"] else pbvr.sample_mesh(tetrahedra=True)
    tf = pbvr.TransferFunction(c.get("colormap", "viridis"), c["opacity"]) if c["opacity"] else pbvr.TransferFunction()
    kw = dict(repetitions=144, threads=2, scalar_range=c.get("scalar_range"), **c["view"])
    res = {s: {"seconds": []} for s in c["samplers"]}
    for s in res:
        p = pbvr.sample(mesh, c["field"], tf, sampler=s, **kw)
        res[s]["particles"] = len(p)
        del p
    for _ in range(inner):
        for s in res:
            t0 = time.perf_counter()
            p = pbvr.sample(mesh, c["field"], tf, sampler=s, **kw)
            res[s]["seconds"].append(time.perf_counter() - t0)
            del p
    out[c["key"]] = res
print(json.dumps(out))
'''

#: The samplers' cases: the dense case of bench/paper_samplers.py (its sampling call: the
#: default particle size) and the post with bench/paper_tables.py's particle size.
SAMPLER_CASES = [
    {"key": "Blunt Fin, opacity 0:0,1:0.25 (dense case)", "mesh": None, "field": "density", "opacity": "0:0,1:0.25",
     "view": {}, "samplers": ["poisson", "metropolis"]},
    {"key": "LOx post, default transfer function", "mesh": POST_GRID, "field": "energy", "opacity": None,
     "view": {"size": [512, 512], "projection": "orthographic"}, "samplers": ["poisson", "metropolis"]},
]
#: The demo's sampling (its command's options): warm, against the one-shot run's sampling stage.
DEMO_SAMPLING = {"key": "demo", "mesh": None, "field": "density", "colormap": "turbo",
                 "opacity": "0:0,0.06:0,0.12:0.05,0.4:0.15,1:0.6", "scalar_range": [0.9, 3.0], "view": {},
                 "samplers": ["poisson"]}

#: Issue 16's targets: key -> (direction, value, what).
TARGETS = {
    "render_fin_512": (">=", 300e6, "rendering, Blunt Fin 512 x 512, all members, particles/s"),
    "render_post_512": (">=", 300e6, "rendering, LOx post 512 x 512, all members, particles/s"),
    "render_post_1080p": (">=", 200e6, "rendering, the post sampled for 1920 x 1080 (L_R = 64), particles/s"),
    "copy_limit_post_512": (">=", 0.25, "rendering, post 512 x 512, / streaming-copy limit"),
    "coarse_post_ms": ("<=", 1.0, "2-member frame of the post, 512 x 512, ms"),
    "demo_one_shot_over_warm": ("<=", 1.3, "the demo's one-shot render / its warm render"),
    "demo_sampling_one_shot_over_warm": ("<=", 1.3, "the demo's one-shot sampling / its warm sampling"),
    "demo_wall_s": ("<=", 1.0, "`make demo`'s render command, wall seconds"),
    "poisson_over_metropolis": (">=", 5.0, "exact sampler / Metropolis, dense case, same run"),
    "post_vs_vtk": (">=", 10.0, "post 512 x 512 frame, times faster than VTK's fastest"),
}


def targets(data) -> dict:
    """Each target's measured value (None where the run has no figure for it)."""
    res = data["results"][list(data["results"])[-1]]
    w, o = res["warm"], res["one_shot"]
    samplers = data.get("samplers", {}).get(SAMPLER_CASES[0]["key"])
    vtk = data.get("vtk", {}).get("mappers", {}).get("projected_tetrahedra")
    measured = {
        "render_fin_512": w["Blunt Fin 512x512 all"]["rate"],
        "render_post_512": w["LOx post 512x512 all"]["rate"],
        "render_post_1080p": w["LOx post for 1080p 1920x1080 all"]["rate"],
        "copy_limit_post_512": w["LOx post 512x512 all"]["copy_limit_ratio"],
        "coarse_post_ms": w["LOx post 512x512 2"]["median_seconds"] * 1e3,
        "demo_one_shot_over_warm": o["demo"]["one_shot_over_warm"],
        "demo_sampling_one_shot_over_warm": o["demo"]["sampling_one_shot_over_warm"],
        "demo_wall_s": o["demo"]["wall_seconds"],
        "poisson_over_metropolis": samplers["poisson"]["rate"] / samplers["metropolis"]["rate"] if samplers else None,
        "post_vs_vtk": vtk["frame_median_s"] / w["LOx post 512x512 all"]["median_seconds"] if vtk else None,
    }
    return common.evaluate_targets(TARGETS, measured)


def samplers(inner: int, package_dir) -> dict:
    r = subprocess.run([sys.executable, "-c", SAMPLER_CHILD, json.dumps(SAMPLER_CASES + [DEMO_SAMPLING]), str(inner)],
                       check=True, env=env_for(package_dir), capture_output=True, text=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def vtk_frame(vtk_python: str, work: Path, timeout: float) -> dict:
    """VTK's projected tetrahedra on the post, bench/paper_tables.py's view and transfer function
    (bench/paper_tables.py's child), in a child interpreter."""
    import warnings

    import pbvr
    import paper_tables
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mesh = pbvr.read(POST_GRID, tetrahedra=True)
    field = mesh.point_data["energy"]
    cam = paper_tables.camera_for(pbvr, mesh)
    args = argparse.Namespace(vtk_python=vtk_python)
    vwork = work / "vtk"
    vwork.mkdir(exist_ok=True)
    res = paper_tables.vtk_run(args, mesh, pbvr.TransferFunction(), cam, (float(field.min()), float(field.max())),
                        pbvr.api.default_unit_distance(mesh), vwork, timeout, mappers=("projected_tetrahedra",))
    for big in vwork.glob("*.npy"):
        big.unlink()
    return res


def default_vtk_python() -> str:
    """This interpreter if it has ``vtk``, else bench/paper_tables.py's default."""
    import importlib.util
    import paper_tables
    return sys.executable if importlib.util.find_spec("vtk") else paper_tables.DEFAULT_VTK_PYTHON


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
                                     "render", *args_list, "--threads", "2", "--stats", str(stats), "-o",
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
    ap.add_argument("--vtk-python", help="an interpreter with vtk (default: this one if it has it)")
    ap.add_argument("--vtk-timeout", type=float, default=600.0, help="seconds for VTK's run")
    ap.add_argument("--no-vtk", action="store_true", help="skip VTK's frame")
    args = ap.parse_args(argv)
    common.import_pbvr(NAME)
    t_start = time.perf_counter()
    data = {"benchmark": NAME, "date": common.utc_now(), "machine": common.machine(),
            "command": common.command(), "threads": 2, "repeats": args.repeats,
            "load_average_start": os.getloadavg()}
    data["copy"] = copy_bandwidth()
    say(f"copy bandwidth {data['copy']['bandwidth'] / 1e9:.1f} GB/s")
    work = Path(tempfile.mkdtemp(prefix="pbvr-frame-costs-"))
    # The particle sets: bench/paper_tables.py's (default transfer function, orthographic 512^2), and
    # the demo's (its own options).
    files = {"Blunt Fin": work / "fin.pbvr", "LOx post": work / "post.pbvr", "demo": work / "demo.pbvr",
             "LOx post for 1080p": work / "post1080.pbvr"}
    common_sample = ["--projection", "orthographic", "--repetitions", "144", "--force", "-q"]
    subprocess.run([PBVR, "sample", "--tetrahedra", "--field", "density", *common_sample, "-o", str(files["Blunt Fin"])], check=True)
    subprocess.run([PBVR, "sample", POST_GRID, "--tetrahedra", "--field", "energy", *common_sample, "-o", str(files["LOx post"])], check=True)
    # The 1080p set: particles of one pixel at 1920 x 1080, L_R = 64.
    subprocess.run([PBVR, "sample", POST_GRID, "--tetrahedra", "--field", "energy", "--projection", "orthographic",
                    "--repetitions", "64", "--size", "1920x1080", "--force", "-q", "-o", str(files["LOx post for 1080p"])],
                   check=True)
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
    cases.append({"key": "LOx post for 1080p 1920x1080 all", "file": str(files["LOx post for 1080p"]),
                  "size": (1920, 1080), "members": None, "repeats": args.inner, **view})
    cases.append({"key": "demo 512x512 all", "file": str(files["demo"]), "size": (512, 512), "members": None,
                  "repeats": args.inner, "projection": "perspective", "azimuth": -50.0, "elevation": 35.0,
                  "zoom": 1.1, "colormap": "turbo"})
    trees = {"after": None}
    if args.before:
        trees = {"before": args.before, "after": None}
    warm_runs = {t: [] for t in trees}
    shots = {t: {"demo": [], "LOx post": []} for t in trees}
    sampler_runs = []
    for r in range(args.repeats):
        for t, pkg in trees.items():
            warm_runs[t].append(warm(cases, pkg))
            shots[t]["demo"].append(one_shot(DEMO_ARGS, pkg, work, f"demo-{t}"))
            shots[t]["LOx post"].append(one_shot(POST_ARGS, pkg, work, f"post-{t}"))
        # This tree's samplers, one warm pass of each per run (alternated within the child).
        sampler_runs.append(samplers(1, None))
        say(f"run {r + 1}/{args.repeats} done, load {os.getloadavg()[0]:.2f}")
    data["samplers"] = {}
    for c in SAMPLER_CASES + [DEMO_SAMPLING]:
        k = c["key"]
        data["samplers"][k] = {}
        for s in c["samplers"]:
            secs = [x for run in sampler_runs for x in run[k][s]["seconds"]]
            n = sampler_runs[0][k][s]["particles"]
            data["samplers"][k][s] = {"particles": n, "seconds": secs, "median_seconds": med(secs), "rate": n / med(secs)}
    if not args.no_vtk:
        vtk_python = args.vtk_python or default_vtk_python()
        if common.vtk_version(vtk_python) is None:
            say(f"VTK not found at {vtk_python}: its frame is skipped (--vtk-python names one)")
        else:
            say("VTK's projected tetrahedra on the post ...")
            data["vtk"] = vtk_frame(vtk_python, work, args.vtk_timeout)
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
        if t == "after":  # (the warm sampling is this tree's)
            o["demo"]["warm_sampling_seconds"] = data["samplers"]["demo"]["poisson"]["median_seconds"]
            o["demo"]["sampling_one_shot_over_warm"] = o["demo"]["sampling_seconds"] / o["demo"]["warm_sampling_seconds"]
        results[t] = {"warm": w, "one_shot": o}
    data.update(results=results, copy_limit_rate=limit, load_average_end=os.getloadavg(),
                wall_s=time.perf_counter() - t_start)
    data["targets"] = targets(data)
    common.write_results(NAME, data, markdown(data))
    say(f"wrote bench/results/{NAME}.json and .md")
    return 0


def markdown(data) -> str:
    res = data["results"]
    trees = list(res)
    lim = data["copy_limit_rate"]
    lines = [f"# Frame costs ({data['date']})", "", common.machine_markdown(data["machine"]), "",
             f"Command: `{data['command']['line']}`; 2 threads; {data['repeats']} interleaved runs"
             f" ({', '.join(trees)}), medians. Load average at the start "
             f"{data['load_average_start'][0]:.2f}, at the end {data['load_average_end'][0]:.2f} "
             "(the machine is shared).", "",
             f"Copy bandwidth (np.copyto, 256 MiB, read + write): {data['copy']['bandwidth'] / 1e9:.1f} GB/s "
             f"(best {data['copy']['best_bandwidth'] / 1e9:.1f}); streaming limit at 20 bytes a particle: "
             f"{lim / 1e6:.0f} M particles/s.", "", "## Targets (this tree)", ""]
    rows = []
    for t in data["targets"].values():
        m = t["measured"]
        verdict = "-" if t["met"] is None else ("met" if t["met"] else "**missed**")
        rows.append([t["what"], "-" if m is None else common.fmt(m), f"{t['direction']} {common.fmt(t['target'])}",
                     "-" if t["ratio"] is None else common.fmt(t["ratio"]), verdict])
    lines += [common.markdown_table(["target", "measured", "target", "ratio", ""], rows), ""]
    if "samplers" in data:
        lines += ["## Samplers on the same sets (warm, alternated), M particles/s", ""]
        rows = [[k, f"{v['poisson']['particles']:,}", common.fmt(v["poisson"]["rate"] / 1e6),
                 common.fmt(v["metropolis"]["rate"] / 1e6), common.fmt(v["poisson"]["rate"] / v["metropolis"]["rate"])]
                for k, v in data["samplers"].items() if "metropolis" in v]
        lines += [common.markdown_table(["set (L_R = 144)", "particles", "poisson", "metropolis", "ratio"], rows), ""]
    if "vtk" in data:
        v = data["vtk"]
        m = v.get("mappers", {}).get("projected_tetrahedra")
        if m:
            lines += [f"VTK {v.get('vtk_version')} vtkProjectedTetrahedraMapper on the post, 512 x 512: "
                      f"{m['frame_median_s'] * 1e3:.0f} ms a frame (first render {m['first_render_s']:.2f} s).", ""]
        lines += [f"VTK: {k}: {e}" for k, e in v.items() if k.endswith("_error")]
    lines += ["## Warm rendering", ""]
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
        if "warm_sampling_seconds" in d:
            lines.append(f"- {t}: the demo's one-shot sampling {d['sampling_seconds'] * 1e3:.0f} ms against "
                         f"{d['warm_sampling_seconds'] * 1e3:.0f} ms warm: "
                         f"{d['sampling_one_shot_over_warm']:.2f}x")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
