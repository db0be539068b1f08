"""Foundation benchmark: sampling and rendering throughput, thread scaling and particle memory.

Workload: the built-in NASA Blunt Fin split into tetrahedra (224,874 tets), field ``density``,
the default transfer function (viridis, opacity ramp 0 -> 0.1), L_R = 144 members, a 512 x 512
image seen from the default camera orbited by azimuth 30, elevation 20. Each measurement is a
warm-up call and then ``--repeats`` timed calls; the figures are medians.

Targets (checked on 2 threads):

- sampling >= 10 M particles/s;
- rendering one frame of all members (shaded) >= 50 M particles/s;
- <= 20 bytes per particle.

    .venv/bin/python bench/foundation.py            # full run (5 repeats)
    .venv/bin/python bench/foundation.py --quick    # smoke run (2 repeats)

Writes bench/results/foundation.json (raw timings, medians, machine, targets) and
bench/results/foundation.md (a summary table).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

NAME = "foundation"
FIELD = "density"
AZIMUTH, ELEVATION = 30.0, 20.0
DEFAULT_REPEATS = 5
QUICK_REPEATS = 2
DEFAULT_THREADS = (2, 1)
TARGET_THREADS = 2
TIME_BUDGET_S = 180.0

#: metric key -> (direction, target, unit). ">=": higher is better; "<=": lower is better.
TARGETS = {
    "sampling_rate": (">=", 10e6, "particles/s"),
    "render_rate": (">=", 50e6, "particles/s"),
    "bytes_per_particle": ("<=", 20, "bytes"),
}


def parse_size(text: str):
    parts = text.lower().replace(",", "x").split("x")
    try:
        if len(parts) == 1:
            w = h = int(parts[0])
        elif len(parts) == 2:
            w, h = int(parts[0]), int(parts[1])
        else:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad size {text!r}: use WxH or N") from None
    if not (1 <= w <= 16384 and 1 <= h <= 16384):
        raise argparse.ArgumentTypeError(f"bad size {text!r}: sides must be in 1..16384")
    return w, h


def parse_threads(values):
    out = []
    for v in values:
        for part in str(v).split(","):
            if not part.strip():
                continue
            try:
                n = int(part)
            except ValueError:
                raise SystemExit(f"foundation: bad thread count {part!r}") from None
            if n < 1:
                raise SystemExit(f"foundation: thread counts must be >= 1, got {n}")
            if n not in out:
                out.append(n)
    if not out:
        raise SystemExit("foundation: give at least one thread count")
    return out


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=None,
                    help=f"timed calls per measurement, after one warm-up (default "
                         f"{DEFAULT_REPEATS}; {QUICK_REPEATS} with --quick)")
    ap.add_argument("--size", type=parse_size, default=(512, 512),
                    help="image size WxH or N (default 512x512)")
    ap.add_argument("--repetitions", type=int, default=144,
                    help="repetition level L_R, the number of ensemble members (default 144)")
    ap.add_argument("--threads", nargs="+", default=list(DEFAULT_THREADS),
                    help="thread counts to measure, e.g. --threads 2 1 or 2,1 (default 2 1); "
                         "targets are checked on 2 threads, speed-ups are against the smallest")
    ap.add_argument("--quick", action="store_true",
                    help=f"smoke run: {QUICK_REPEATS} repeats unless --repeats is given")
    args = ap.parse_args(argv)
    args.threads = parse_threads(args.threads)
    if args.repeats is None:
        args.repeats = QUICK_REPEATS if args.quick else DEFAULT_REPEATS
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    if args.repetitions < 1:
        ap.error("--repetitions must be at least 1")
    return args


def check(key, value):
    """(target, direction, ratio, passed) for a metric; ratio >= 1 means the target is met."""
    direction, target, _ = TARGETS[key]
    if value is None or value <= 0:
        return target, direction, None, False
    ratio = value / target if direction == ">=" else target / value
    return target, direction, ratio, ratio >= 1.0


def run(args):
    pbvr = common.import_pbvr("foundation")
    import numpy as np

    warnings.simplefilter("ignore", pbvr.PbvrWarning)
    started = time.perf_counter()
    info = common.machine()
    date = common.utc_now()
    cmd = common.command()

    t0 = time.perf_counter()
    mesh = pbvr.sample_mesh(tetrahedra=True)
    load_s = time.perf_counter() - t0
    transfer = pbvr.TransferFunction()
    camera = pbvr.Camera.default(mesh).orbit(AZIMUTH, ELEVATION)
    size = tuple(args.size)
    reps = args.repetitions

    def progress(msg):
        print(f"  [{time.perf_counter() - started:6.1f} s] {msg}", flush=True)

    print(f"foundation: {mesh.n_cells:,} cells, L_R = {reps}, {size[0]}x{size[1]}, threads "
          f"{', '.join(map(str, args.threads))}, {args.repeats} repeats (+1 warm-up)", flush=True)

    per_threads = {}
    sample_stats = None
    particle_info = None
    for threads in args.threads:
        progress(f"sampling, {threads} thread(s)")
        sampling = common.timed(
            lambda: pbvr.sample(mesh, FIELD, transfer, repetitions=reps, size=size,
                                threads=threads), args.repeats)
        particles = sampling.result
        n = len(particles)
        member0 = int(particles.member_offsets[1] - particles.member_offsets[0])
        if sample_stats is None:
            sample_stats = {k: int(v) for k, v in particles.stats.items()}
            particle_info = {"particles": n, "members": particles.repetitions,
                             "member0_particles": member0, "sigma": float(particles.sigma),
                             "scalar_range": list(map(float, particles.scalar_range)),
                             "bytes_per_particle": int(particles.BYTES_PER_PARTICLE),
                             "nbytes": int(particles.nbytes),
                             "array_nbytes": int(particles.positions.nbytes
                                                 + particles.scalars.nbytes
                                                 + particles.normal_codes.nbytes)}

        renders = {}
        for key, label, kwargs in (("shaded", f"render, {reps} members, shaded", {}),
                                   ("unshaded", f"render, {reps} members, no shading",
                                    {"shading": False}),
                                   ("one_member", "render, 1 member", {"members": 1})):
            progress(f"{label}, {threads} thread(s)")
            timing = common.timed(
                lambda: pbvr.render(particles, transfer, camera=camera, size=size,
                                    threads=threads, **kwargs), args.repeats)
            image = timing.result
            renders[key] = {**timing.as_dict(),
                            "particles": member0 if key == "one_member" else n,
                            "image_mean": float(np.mean(image)),
                            "timing": timing}
            timing.result = image = None

        per_threads[threads] = {
            "sampling": {**sampling.as_dict(), "particles": n, "timing": sampling},
            "render": renders,
        }
        sampling.result = particles = None

    peak_rss = common.peak_rss_bytes()
    total_s = time.perf_counter() - started

    # ---- metrics -----------------------------------------------------------------------------
    target_threads = TARGET_THREADS if TARGET_THREADS in per_threads else args.threads[0]
    base = min(per_threads)
    metrics = []

    def add(key, label, value, unit, threads=None, timing=None, display=None, target_key=None):
        row = {"key": key, "label": label, "value": value, "unit": unit, "threads": threads,
               "display": display if display is not None else value}
        if timing is not None:
            row["spread"] = timing.spread
        if target_key is not None:
            target, direction, ratio, passed = check(target_key, value)
            row.update(target=target, direction=direction, ratio=ratio, passed=passed)
        metrics.append(row)

    def thr(t):
        return f"{t} thread" + ("s" if t != 1 else "")

    for t, d in per_threads.items():
        s = d["sampling"]
        add(f"sampling_time_t{t}", f"sampling time, {thr(t)}", s["median_s"], "s", t,
            s["timing"])
    for t, d in per_threads.items():
        s = d["sampling"]
        rate = s["particles"] / s["median_s"]
        add(f"sampling_rate_t{t}", f"sampling rate, {thr(t)}", rate, "particles/s", t,
            s["timing"], rate / 1e6,
            target_key="sampling_rate" if t == target_threads else None)
    for key, label, target_key in (("shaded", f"render, {reps} members", "render_rate"),
                                   ("unshaded", f"render, {reps} members, no shading", None)):
        for t, d in per_threads.items():
            r = d["render"][key]
            add(f"render_{key}_time_t{t}", f"{label}, time, {thr(t)}", r["median_s"], "s", t,
                r["timing"])
        for t, d in per_threads.items():
            r = d["render"][key]
            rate = r["particles"] / r["median_s"]
            add(f"render_{key}_rate_t{t}", f"{label}, rate, {thr(t)}", rate, "particles/s", t,
                r["timing"], rate / 1e6,
                target_key=target_key if t == target_threads else None)
    for t, d in per_threads.items():
        r = d["render"]["one_member"]
        add(f"render_one_member_time_t{t}", f"render, 1 member, time, {thr(t)}", r["median_s"],
            "s", t, r["timing"], r["median_s"] * 1e3)

    speedups = {}
    for t in per_threads:
        if t == base:
            continue
        sp = {"sampling": per_threads[base]["sampling"]["median_s"]
              / per_threads[t]["sampling"]["median_s"]}
        for key in ("shaded", "unshaded", "one_member"):
            sp[f"render_{key}"] = (per_threads[base]["render"][key]["median_s"]
                                   / per_threads[t]["render"][key]["median_s"])
        speedups[t] = sp
        add(f"sampling_speedup_t{t}", f"sampling speed-up, {t} vs {base} threads",
            sp["sampling"], "x", t)
        add(f"render_shaded_speedup_t{t}", f"render speed-up, {t} vs {base} threads",
            sp["render_shaded"], "x", t)
        add(f"render_unshaded_speedup_t{t}",
            f"render speed-up (no shading), {t} vs {base} threads", sp["render_unshaded"], "x", t)

    add("particles", "particles", particle_info["particles"], "particles")
    add("bytes_per_particle", "bytes per particle", particle_info["bytes_per_particle"], "bytes",
        target_key="bytes_per_particle")
    add("particle_memory", "particle memory", particle_info["nbytes"], "bytes",
        display=particle_info["nbytes"] / 1e6)
    add("peak_rss", "peak RSS", peak_rss, "bytes", display=peak_rss / 1e6)

    display_units = {"s": "s", "particles/s": "M/s", "x": "x", "bytes": "bytes",
                     "particles": ""}
    for m in metrics:
        unit = display_units.get(m["unit"], m["unit"])
        if m["key"] in ("particle_memory", "peak_rss"):
            unit = "MB"
        elif m["key"].startswith("render_one_member_time"):
            unit = "ms"
        m["display_unit"] = unit

    # ---- results -----------------------------------------------------------------------------
    checked = [m for m in metrics if "target" in m]
    data = {
        "benchmark": NAME,
        "date": date,
        "command": cmd,
        "machine": info,
        "quick": bool(args.quick),
        "workload": {
            "mesh": mesh.source, "cells": int(mesh.n_cells), "tetrahedra": True,
            "field": FIELD, "colormap": transfer.colormap_name,
            "opacity": "0:0,1:0.1 (pbvr default)", "repetitions": reps,
            "size": list(size), "camera": {"azimuth": AZIMUTH, "elevation": ELEVATION,
                                           "zoom": 1.0, **_camera_dict(camera)},
            "threads": args.threads, "repeats": args.repeats, "warmup": 1,
            "mesh_load_s": load_s,
        },
        "particles": particle_info,
        "sampling_stats": sample_stats,
        "raw": {str(t): {"sampling": _strip(d["sampling"]),
                         "render": {k: _strip(v) for k, v in d["render"].items()}}
                for t, d in per_threads.items()},
        "speedup": {"baseline_threads": base,
                    **{str(t): sp for t, sp in speedups.items()}},
        "peak_rss_bytes": peak_rss,
        "targets": {k: {"direction": d, "target": v, "unit": u, "threads": target_threads
                        if k != "bytes_per_particle" else None}
                    for k, (d, v, u) in TARGETS.items()},
        "metrics": [{k: v for k, v in m.items() if k not in ("display", "display_unit")}
                    for m in metrics],
        "all_passed": all(m["passed"] for m in checked),
        "total_s": total_s,
        "within_time_budget": total_s < TIME_BUDGET_S,
    }

    table_rows = [[m["label"], _measured(m), _target(m), _ratio(m)] for m in metrics]
    table = common.markdown_table(["metric", "measured (median)", "target", "ratio"],
                                  table_rows)
    md = "\n".join([
        "## Foundation targets",
        "",
        f"Blunt Fin split into tetrahedra ({mesh.n_cells:,} tets), field `{FIELD}`, default "
        f"transfer function (viridis, opacity 0 -> 0.1), L_R = {reps}, {size[0]}x{size[1]}, "
        f"default camera orbited (azimuth {AZIMUTH:g}, elevation {ELEVATION:g}). Medians of "
        f"{args.repeats} timed runs after one warm-up"
        + (" (quick run)." if args.quick else "."),
        "",
        common.machine_markdown(info),
        f"- date: {date}",
        f"- command: `{cmd['line']}`",
        "",
        table,
        "",
        "Ratio: measured / target for a \">=\" target, target / measured for a \"<=\" target; "
        f"1 or more meets it. Targets are checked on {thr(target_threads)}; speed-up = time on "
        f"{thr(base)} / time on N threads. Particle memory and peak RSS in MB (10^6 bytes).",
    ])

    stdout_rows = [r + [_spread(m)] for r, m in zip(table_rows, metrics)]
    print()
    print(common.markdown_table(["metric", "measured (median)", "target", "ratio", "spread"],
                                stdout_rows))
    print()
    verdict = "; ".join(f"{m['label']}: {'pass' if m['passed'] else 'FAIL'}" for m in checked)
    print(f"targets: {verdict}")
    print(f"total {total_s:.1f} s" + ("" if total_s < TIME_BUDGET_S else
                                      f" (over the {TIME_BUDGET_S:.0f} s budget)"))
    json_path, md_path = common.write_results(NAME, data, md)
    print(f"wrote {common.relative(json_path)} and {common.relative(md_path)}")
    return data


def _strip(d):
    return {k: v for k, v in d.items() if k != "timing"}


def _camera_dict(camera):
    return {"position": list(camera.position), "focal_point": list(camera.focal_point),
            "view_up": list(camera.view_up), "view_angle": camera.view_angle}


def _measured(m):
    unit = m["display_unit"]
    value = common.fmt(m["display"])
    return f"{value} {unit}".strip()


def _target(m):
    if "target" not in m:
        return "-"
    target = m["target"]
    shown = target / 1e6 if m["unit"] == "particles/s" else target
    return f"{m['direction']} {common.fmt(shown)} {m['display_unit']}".strip()


def _ratio(m):
    if "target" not in m:
        return "-"
    if m["ratio"] is None:
        return "FAIL"
    return f"{m['ratio']:.2f} {'pass' if m['passed'] else 'FAIL'}"


def _spread(m):
    return f"{m['spread'] * 100:.0f}%" if "spread" in m else "-"


def main(argv=None):
    run(parse_args(argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
