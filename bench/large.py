"""The paper's scale on one machine: the Oral- and Pump-sized meshes of tools/make_large.py.

Per case, in a fresh process (so that its peak RSS is the case's): the summary pass, then the
mesh read and sampled piece by piece (a single .vtu range by range) at L_R = 100, 512 x 512,
the pieces' particles joined into one set; then warm frame times of the coarse (L_R = 2) and
the fine (L_R = 100) image as the viewer draws them (``pbvr.render`` with ``members=k``),
medians of repeated draws; the peak RSS; and, for the streamed case, ``pbvr render --stream``
(no particle set held). The transfer functions are chosen to give about the paper's particle
counts (Oral 31.89 M, Pump 13.10 M at L_R = 100); they are stated in the table.

    .venv/bin/python tools/make_large.py oral /work/large --single
    .venv/bin/python tools/make_large.py pump /work/large
    .venv/bin/python bench/large.py --data /work/large      # writes bench/results/large.{json,md}
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

NAME = "large"
SIZE = (512, 512)
REPETITIONS = 100
COARSE = 2

#: The paper's figures (Kawamura et al. 2010, Tables 1 and 3): a PC cluster for sampling.
PAPER = {
    "oral": {"cells": 71_449_236, "nodes": 74_452_754, "pieces": 16, "particles": 31_890_000,
             "sampling_s": 25.75},
    "pump": {"cells": 26_289_770, "nodes": 36_728_129, "pieces": 32, "particles": 13_097_195,
             "sampling_s": 47.65, "coarse_fps": 93.7, "fine_fps": 1.58},
}

CASES = {
    "oral": {"input": "oral.pvtu", "field": "density", "opacity": "0:0,1:0.85", "paper": "oral",
             "what": "Oral-size hexahedra, 16 pieces"},
    "oral-single": {"input": "oral.vtu", "field": "density", "opacity": "0:0,1:0.85",
                    "paper": "oral", "what": "Oral-size hexahedra, one .vtu read by ranges"},
    "pump": {"input": "pump.pvtu", "field": "energy", "opacity": "0:0,1:0.17", "paper": "pump",
             "what": "Pump-size quadratic tetrahedra, 32 pieces"},
}


def child(args) -> int:
    import pbvr
    from pbvr.memory import keep_freed_memory
    from pbvr.plan import inputs
    from pbvr.scene import Scene

    keep_freed_memory()  # as the command line does

    case = CASES[args.case]
    path = Path(args.data) / case["input"]
    scene = Scene(input=str(path), field=case["field"], opacity=case["opacity"],
                  repetitions=REPETITIONS, size=SIZE)
    row = {"case": args.case, "input": str(path), "field": case["field"],
           "opacity": case["opacity"]}
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        if args.stream:
            from pbvr.pipeline import render_streamed
            summary, pieces = inputs.load(scene)
            row["summary_s"] = time.perf_counter() - t0
            kw = scene.sampling_kwargs()
            for k in ("subpixel", "size", "threads"):
                kw.pop(k)
            _, info = render_streamed(pieces, scene.field, scene.transfer, summary=summary,
                                      **kw, **scene.view_kwargs(summary))
            row.update(total_s=time.perf_counter() - t0, particles=info["particles"],
                       passes=info["passes"], group=info["group"],
                       buffer_bytes=info["buffer_bytes"],
                       largest_part_bytes=info["largest_part_bytes"],
                       read_s=info["stats"].get("read_seconds"),
                       sample_s=info["sampling_seconds"] - info["stats"].get("read_seconds", 0),
                       draw_s=info["render_seconds"])
        else:
            summary, pieces = inputs.load(scene)
            row["summary_s"] = time.perf_counter() - t0
            particles = inputs.sample(scene, summary, pieces)
            row["read_sample_s"] = time.perf_counter() - t0
            row.update(particles=len(particles), particle_bytes=particles.nbytes,
                       # (not split where a single .vtu is small enough to be read whole)
                       read_s=particles.options.get("read_seconds"),
                       sample_s=particles.options.get("sample_seconds"),
                       cells=summary.n_cells, points=summary.n_points,
                       pieces=getattr(summary, "pieces", 1))  # a Mesh where read whole
            row["rss_after_sampling_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
            cam = scene.view_camera(summary)
            tf = scene.transfer
            for label, members, reps in (("coarse", COARSE, 9), ("fine", None, 5)):
                pbvr.render(particles, tf, camera=cam, size=SIZE, members=members)  # warm
                times = []
                for _ in range(reps):
                    t = time.perf_counter()
                    pbvr.render(particles, tf, camera=cam, size=SIZE, members=members)
                    times.append(time.perf_counter() - t)
                row[f"{label}_frame_s"] = statistics.median(times)
                row[f"{label}_frame_all_s"] = times
    row["peak_rss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    Path(args.out).write_text(json.dumps(row))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=str(common.LARGE_DATA), help="where tools/make_large.py wrote")
    ap.add_argument("--cases", default="oral,oral-single,pump,pump-stream",
                    help="comma-separated: " + ", ".join(CASES) + ", and NAME-stream for "
                         "streamed rendering")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--case")
    ap.add_argument("--stream", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    if args.child:
        return child(args)
    common.import_pbvr(NAME)
    rows = []
    for name in args.cases.split(","):
        base, stream = (name[:-7], True) if name.endswith("-stream") else (name, False)
        if base not in CASES or not (Path(args.data) / CASES[base]["input"]).exists():
            print(f"large: skipping {name}: no {Path(args.data) / CASES.get(base, {}).get('input', '?')} "
                  f"(tools/make_large.py)", file=sys.stderr)
            continue
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "row.json"
            cmd = [sys.executable, __file__, "--child", "--case", base, "--data", args.data,
                   "--out", str(out)] + (["--stream"] if stream else [])
            t = time.perf_counter()
            subprocess.run(cmd, check=True, timeout=3600)
            row = json.loads(out.read_text())
        row["name"], row["stream"], row["wall_s"] = name, stream, time.perf_counter() - t
        rows.append(row)
        print(f"large: {name}: {json.dumps({k: v for k, v in row.items() if not k.endswith('_all_s')})}",
              file=sys.stderr)
    data = {"benchmark": NAME, "date": common.utc_now(), "machine": common.machine(),
            "command": common.command(), "size": SIZE, "repetitions": REPETITIONS,
            "coarse_members": COARSE, "paper": PAPER, "rows": rows}
    by = {r["name"]: r for r in rows}
    measured, targets = {}, {}
    if "oral" in by:
        measured["oral_read_sample_s"] = by["oral"]["read_sample_s"]
        targets["oral_read_sample_s"] = ("<=", 60, "Oral, 16 pieces: read + sample, s")
        measured["oral_peak_rss_gb"] = by["oral"]["peak_rss_bytes"] / 1e9
        targets["oral_peak_rss_gb"] = ("<=", 4, "Oral, 16 pieces: peak RSS, GB")
    if "oral-single" in by:
        measured["oral_single_peak_rss_gb"] = by["oral-single"]["peak_rss_bytes"] / 1e9
        targets["oral_single_peak_rss_gb"] = ("<=", 10, "Oral, one .vtu: peak RSS, GB")
    if "pump" in by:
        measured["pump_sample_s"] = by["pump"]["read_sample_s"]
        targets["pump_sample_s"] = ("<=", 47.65, "Pump, 32 pieces: read + sample, s (paper: sampling alone)")
    data["targets"] = common.evaluate_targets(targets, measured)
    md = markdown(data)
    common.write_results(NAME, data, md)
    print(md)
    return 0


def markdown(d) -> str:
    f = common.fmt
    rows = []
    for r in d["rows"]:
        paper = PAPER[CASES[r["case"]]["paper"]]
        if r["stream"]:
            rows.append([r["name"], f"`{r['opacity']}`", f(r["particles"]), f(r["summary_s"]),
                         f(r.get("read_s") or 0), f(r.get("sample_s") or 0),
                         f(r["total_s"]) + f" (streamed, {r['passes']} pass)", "-", "-",
                         f(r["peak_rss_bytes"] / 1e9)])
            continue
        rows.append([r["name"], f"`{r['opacity']}`",
                     f"{f(r['particles'])} (paper {f(paper['particles'])})", f(r["summary_s"]),
                     f(r["read_s"]), f(r["sample_s"]),
                     f"{f(r['read_sample_s'])} (paper: sampling {paper['sampling_s']})",
                     f"{f(1 / r['coarse_frame_s'])}" + (f" (paper {paper['coarse_fps']})" if "coarse_fps" in paper else ""),
                     f"{f(1 / r['fine_frame_s'])}" + (f" (paper {paper['fine_fps']})" if "fine_fps" in paper else ""),
                     f(r["peak_rss_bytes"] / 1e9)])
    targets = [[t["what"], f(t["measured"]), f"{t['direction']} {t['target']}",
                "-" if t["met"] is None else ("met" if t["met"] else "missed")]
               for t in d["targets"].values()]
    return "\n".join([
        f"# Paper-scale meshes ({d['date']})", "", common.machine_markdown(d["machine"]), "",
        f"Command: `{d['command']['line']}`; {d['size'][0]} x {d['size'][1]}, L_R = "
        f"{d['repetitions']}, coarse frame L_R = {d['coarse_members']}; seconds, GB. "
        "Summary: the pass fixing bounds and ranges (no mesh built for raw appended .vtu); "
        "read and sample: summed over the pieces; read + sample: from the start to the joined "
        "set (summary included).", "",
        common.markdown_table(["case", "opacity", "particles", "summary", "read", "sample",
                               "read + sample", "coarse fps", "fine fps", "peak RSS GB"], rows),
        "", common.markdown_table(["target", "measured", "target", ""], targets), ""])


if __name__ == "__main__":
    sys.exit(main())
