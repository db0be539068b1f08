"""Streaming-engine benchmark: progressive rendering of the LOx post against one-shot rendering.

The LOx post as 616,050 tetrahedra (field ``energy``, the default transfer function, 512 x 512,
bench/paper_tables.py's orthographic view), L_R = 144 (about 11.6 M particles). In one process and
interleaved, ``--repeats`` times each (medians):

- one-shot: ``pbvr.sample`` of all 144 members, then ``pbvr.render`` (what ``pbvr render``
  does after reading the mesh);
- progressive: ``pbvr.progressive`` from the mesh with the doubling schedule (1, 2, 4, ...,
  128, 144 members: 9 images, each sampled ahead on a worker thread while the previous batch
  is drawn): the time to the first image (1 member), to 2 members, and to the full image;
- the cost of the film's noise tracking (squared sums): the 144-member frame drawn by a
  renderer with and without ``estimate_noise``;
- a warm renderer's frame against ``pbvr.render`` (the same work through the same object).

Target: the full progressive run costs at most 1.2x the one-shot time.

    .venv/bin/python bench/streaming.py                # writes bench/results/streaming.{json,md}
    .venv/bin/python bench/streaming.py --repeats 3
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

NAME = "streaming"
POST_GRID = common.POST_GRID
AZIMUTH, ELEVATION = 30.0, 20.0
SIZE = (512, 512)
REPETITIONS = 144
FIELD = "energy"
#: target key -> (direction, value, what)
TARGETS = {"progressive_over_one_shot": ("<=", 1.2, "full progressive run / one-shot sample + render")}


def say(*a):
    print("streaming:", *a, file=sys.stderr, flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    pbvr = common.import_pbvr(NAME)
    if not Path(POST_GRID).is_file():
        say(f"{POST_GRID} is missing; nothing measured")
        return 1
    th, reps = args.threads, args.repeats
    from pbvr.scene import Scene

    # The run as one scene description (what `pbvr render` with these options builds).
    scene = Scene(input=POST_GRID, tetrahedra=True, field=FIELD, repetitions=REPETITIONS,
                  size=SIZE, projection="orthographic", azimuth=AZIMUTH, elevation=ELEVATION,
                  threads=th)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mesh = scene.load_mesh()
    tf = scene.transfer
    cam = scene.view_camera(mesh)
    kw = dict(size=SIZE, projection=scene.projection, threads=th)

    def one_shot():
        t0 = time.perf_counter()
        p = pbvr.sample(mesh, FIELD, tf, repetitions=REPETITIONS, **kw)
        t1 = time.perf_counter()
        image = pbvr.render(p, tf, camera=cam, size=SIZE, threads=th)
        t2 = time.perf_counter()
        return {"sample_s": t1 - t0, "render_s": t2 - t1, "total_s": t2 - t0,
                "particles": len(p)}, image

    def progressive():
        t0 = time.perf_counter()
        marks = {}
        last = None
        for f in pbvr.progressive(mesh, FIELD, tf, camera=cam, repetitions=REPETITIONS, **kw):
            marks[f.members] = time.perf_counter() - t0
            last = f
        return {"first_s": marks[1], "two_s": marks[2], "total_s": marks[REPETITIONS],
                "frames": len(marks), "sampling_s": last.sampling_seconds,
                "render_s": last.render_seconds, "particles": last.particles}, last.image

    t_start = time.perf_counter()
    # Warm-up: the mesh handle (geometry check, spatial order), the pools and buffers.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        _, reference = one_shot()
        cold = time.perf_counter() - t0
        _, image = progressive()
        if not (image == reference).all():
            say("the progressive image differs from the one-shot image")
            return 1
        runs = {"one_shot": [], "progressive": []}
        for i in range(reps):
            runs["one_shot"].append(one_shot()[0])
            runs["progressive"].append(progressive()[0])
            say(f"repeat {i + 1}/{reps}: one-shot {runs['one_shot'][-1]['total_s']:.3f} s, "
                f"progressive {runs['progressive'][-1]['total_s']:.3f} s "
                f"(first image {runs['progressive'][-1]['first_s'] * 1e3:.0f} ms)")
        # Noise tracking and the warm renderer, on one particle set.
        p = pbvr.sample(mesh, FIELD, tf, repetitions=REPETITIONS, **kw)
    plain = pbvr.Renderer(tf, camera=cam, size=SIZE, threads=th)
    noisy = pbvr.Renderer(tf, camera=cam, size=SIZE, threads=th, estimate_noise=True)

    def frame(r):
        def go():
            r.clear()
            r.add(p)
            return r.image()
        return go

    t_plain = common.timed(frame(plain), reps)
    t_noisy = common.timed(frame(noisy), reps)
    t_render = common.timed(lambda: pbvr.render(p, tf, camera=cam, size=SIZE, threads=th), reps)
    t_estimate = common.timed(lambda: noisy.noise_estimate(), reps)

    def median(rows, key):
        import statistics
        return statistics.median(r[key] for r in rows)

    one = {k: median(runs["one_shot"], k) for k in ("sample_s", "render_s", "total_s")}
    prog = {k: median(runs["progressive"], k) for k in ("first_s", "two_s", "total_s", "sampling_s",
                                                         "render_s")}
    # The ratio per repeat (each pair ran back to back), then its median.
    ratios = [b["total_s"] / a["total_s"] for a, b in zip(runs["one_shot"], runs["progressive"])]
    ratio = sorted(ratios)[len(ratios) // 2]
    data = {"benchmark": NAME, "date": common.utc_now(), "machine": common.machine(),
            "command": common.command(), "size": SIZE, "threads": th, "repeats": reps,
            "mesh": {"source": mesh.source, "cells": mesh.n_cells, "points": mesh.n_points},
            "scene": scene.to_dict(),
            "repetitions": REPETITIONS, "particles": len(p), "cold_one_shot_s": cold,
            "runs": runs, "one_shot": one, "progressive": prog, "ratios": ratios,
            "frame_plain": t_plain.as_dict(), "frame_noise_tracking": t_noisy.as_dict(),
            "frame_pbvr_render": t_render.as_dict(), "noise_estimate_s": t_estimate.as_dict(),
            "noise_estimate": noisy.noise_estimate()}
    got = {"progressive_over_one_shot": ratio}
    data["targets"] = common.evaluate_targets(TARGETS, got)
    data["wall_s"] = time.perf_counter() - t_start
    md = markdown(data)
    common.write_results(NAME, data, md)
    print(md)
    return 0


def markdown(d) -> str:
    f = common.fmt
    one, prog = d["one_shot"], d["progressive"]
    rows = [
        ["one-shot: sample 144 members", f(one["sample_s"] * 1e3), "", ""],
        ["one-shot: render 144 members", f(one["render_s"] * 1e3), "", ""],
        ["one-shot: total", f(one["total_s"] * 1e3), "1", ""],
        ["progressive: first image (1 member)", f(prog["first_s"] * 1e3),
         f(prog["first_s"] / one["total_s"]), ""],
        ["progressive: 2 members", f(prog["two_s"] * 1e3), f(prog["two_s"] / one["total_s"]), ""],
        ["progressive: full image (144 members, 9 frames)", f(prog["total_s"] * 1e3),
         f(prog["total_s"] / one["total_s"]), f(sorted(d["ratios"])[len(d["ratios"]) // 2])],
    ]
    frames = [
        ["Renderer (warm, clear + add + image)", f(d["frame_plain"]["median_s"] * 1e3), "1"],
        ["Renderer with noise tracking", f(d["frame_noise_tracking"]["median_s"] * 1e3),
         f(d["frame_noise_tracking"]["median_s"] / d["frame_plain"]["median_s"])],
        ["pbvr.render (one-shot use of a shared Renderer)", f(d["frame_pbvr_render"]["median_s"] * 1e3),
         f(d["frame_pbvr_render"]["median_s"] / d["frame_plain"]["median_s"])],
        ["noise_estimate()", f(d["noise_estimate_s"]["median_s"] * 1e3), ""],
    ]
    t = d["targets"]["progressive_over_one_shot"]
    return "\n".join([
        f"# Streaming engine: progressive rendering ({d['date']})", "",
        common.machine_markdown(d["machine"]), "",
        f"Command: `{d['command']['line']}`; {d['threads']} threads, {d['size'][0]} x {d['size'][1]}, "
        f"{d['mesh']['source']}: {d['mesh']['cells']:,} tetrahedra, L_R = {d['repetitions']}, "
        f"{d['particles']:,} particles; medians of {d['repeats']} interleaved runs after a warm-up "
        f"(the first, cold one-shot run, with the mesh check and the cells' spatial order: "
        f"{f(d['cold_one_shot_s'] * 1e3)} ms).", "",
        common.markdown_table(["run", "ms", "/ one-shot", "median of per-run ratios"], rows), "",
        f"Target: full progressive run at most {t['target']}x the one-shot time: "
        f"{f(t['measured'])}x, {'met' if t['met'] else 'missed'}. Progressive sampling totals "
        f"{f(prog['sampling_s'] * 1e3)} ms and drawing {f(prog['render_s'] * 1e3)} ms; they overlap "
        f"(the next batch is sampled while the current one is drawn).", "",
        common.markdown_table(["144-member frame", "ms", "ratio"], frames), "",
    ])


if __name__ == "__main__":
    sys.exit(main())
