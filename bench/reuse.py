"""The interval index and transfer-function edits without resampling (docs/CONVENTIONS.md
item 18), on the LOx post as 616,050 tetrahedra (field ``energy``, 512 x 512,
bench/paper_tables.py's orthographic view, L_R = 144).

- index: a narrow transfer function (opacity non-zero on 5% of the range, 0.50..0.55) against
  the full-range one (the default ramp), warm (the cell tables built), with the index and
  without it (a pass over every cell, the same particles), on the post and on its 39 M-tet
  refinement (``post.pvtu`` of tools/make_large.py in ``$PBVR_LARGE_DATA`` or /work/large, read joined if it is there, else the post refined x8
  twice in memory as bench/paper_tables.py does; ``--large skip`` leaves it out);
- edits: from the set of the default ramp, edits that lower the opacity (pure thinning) or
  raise it (pure top-up) on one band of 10% of the range, 0.45..0.55, and, for comparison, on
  the band where most of the post's volume is (0.62..0.72) and everywhere (halved); each
  timed as ``pbvr.sample(..., reuse=old)`` (copied, and in place as the viewer does) against
  resampling (``pbvr.sample`` of the new opacity), interleaved, medians;
- images: for each edit, the edited set's image and the resampled one against a reference of
  many members (``--reference-members``, another seed): mean brightness and per-pixel RMS
  error to the reference.

Targets: narrow sampling <= 0.25 of the full-range one on the 39 M-tet mesh; the lowering edit
on 0.45..0.55 >= 10x faster than resampling, the raising one >= 3x; both images statistically
equal to the resampled one's (mean brightness within 1%, RMS error to the reference within 5%).

    .venv/bin/python bench/reuse.py                  # writes bench/results/reuse.{json,md}
    .venv/bin/python bench/reuse.py --large skip --repeats 3
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

NAME = "reuse"
POST_GRID = common.POST_GRID
LARGE = common.LARGE_DATA / "post.pvtu"
FIELD = "energy"
SIZE = (512, 512)
AZIMUTH, ELEVATION = 30.0, 20.0
REPETITIONS = 144
FULL = "0:0,1:0.1"
NARROW = "0:0,0.5:0,0.5001:0.2,0.5499:0.2,0.55:0,1:0"
TARGETS = {
    "large_narrow_over_full": ("<=", 0.25, "39 M-tet post: narrow / full-range sampling time"),
    "lower_speedup": (">=", 10.0, "lower 0.45..0.55: resampling / edit (in place)"),
    "raise_speedup": (">=", 3.0, "raise 0.45..0.55: resampling / edit"),
    "lower_brightness": ("<=", 0.01, "lower 0.45..0.55: |mean edited / mean resampled - 1|"),
    "raise_brightness": ("<=", 0.01, "raise 0.45..0.55: |mean edited / mean resampled - 1|"),
    "lower_rms": ("<=", 0.05, "lower 0.45..0.55: |RMS error edited / RMS error resampled - 1|"),
    "raise_rms": ("<=", 0.05, "raise 0.45..0.55: |RMS error edited / RMS error resampled - 1|"),
}


def band(a: float, b: float, value: float) -> str:
    """The default ramp with the opacity ``value`` on ``a..b`` of the range."""
    e = 0.001
    return f"0:0,{a}:{0.1 * a:.4f},{a + e}:{value},{b - e}:{value},{b}:{0.1 * b:.4f},1:0.1"


#: name -> (opacity, kind); the first two are the targets' edits.
EDITS = {
    "lower 0.45..0.55": (band(0.45, 0.55, 0.01), "thin"),
    "raise 0.45..0.55": (band(0.45, 0.55, 0.2), "top-up"),
    "lower 0.62..0.72": (band(0.62, 0.72, 0.01), "thin"),
    "raise 0.62..0.72": (band(0.62, 0.72, 0.2), "top-up"),
    "halve everywhere": ("0:0,1:0.05", "thin"),
}


def say(*a):
    print(f"{NAME}:", *a, file=sys.stderr, flush=True)


def median(v):
    return statistics.median(v)


def core_sample(pbvr, mesh, opacity, indexed, threads, repetitions=REPETITIONS):
    """``pbvr.sample``'s pass through the core, with or without the interval index."""
    from pbvr import _core
    from pbvr.defaults import parameters, scalar_and_range

    tf = pbvr.TransferFunction("viridis", opacity)
    name, _, _, (lo, hi) = scalar_and_range(mesh, FIELD, None)
    sigma, dt, _ = parameters(mesh, None, None, SIZE, "orthographic", 1)
    key, _ = mesh.core(name)
    out = _core.sample(mesh.core(), field=key, density=tf.core_density((lo, hi), sigma, dt),
                       repetitions=repetitions, sampler="poisson", seed=0, threads=threads,
                       indexed=indexed)
    return len(out["scalars"]), out["stats"]


def index_case(pbvr, mesh, label, threads, repeats):
    """Full against narrow, with and without the index, interleaved."""
    say(f"{label}: {mesh.n_cells:,} cells; warming up (cell tables)")
    t0 = time.perf_counter()
    core_sample(pbvr, mesh, FULL, True, threads, repetitions=1)
    warm = time.perf_counter() - t0
    runs = {k: [] for k in ("full", "narrow", "full_unindexed", "narrow_unindexed")}
    info = {}
    for i in range(repeats):
        for k in runs:
            opacity = FULL if k.startswith("full") else NARROW
            t0 = time.perf_counter()
            n, st = core_sample(pbvr, mesh, opacity, not k.endswith("unindexed"), threads)
            runs[k].append(time.perf_counter() - t0)
            info[k] = {"particles": n, "visited_cells": st["visited_cells"], "cells": st["cells"]}
        say(f"{label} repeat {i + 1}/{repeats}: " + ", ".join(f"{k} {v[-1]:.3f} s" for k, v in runs.items()))
    out = {"mesh": label, "cells": mesh.n_cells, "first_pass_s": warm,
           "runs": {k: {"median_s": median(v), "times_s": v, **info[k]} for k, v in runs.items()}}
    out["narrow_over_full"] = out["runs"]["narrow"]["median_s"] / out["runs"]["full"]["median_s"]
    out["narrow_index_gain"] = out["runs"]["narrow_unindexed"]["median_s"] / out["runs"]["narrow"]["median_s"]
    return out


def large_mesh(pbvr, post, how):
    if how == "skip":
        return None, "skipped (--large skip)"
    if LARGE.exists() and how in ("auto", "file"):
        say(f"reading {LARGE} joined")
        t0 = time.perf_counter()
        m = pbvr.read(str(LARGE))
        return m, f"{LARGE} read joined ({time.perf_counter() - t0:.0f} s)"
    if how == "file":
        return None, f"{LARGE} is not there"
    import paper_tables

    say(f"{LARGE} is not there: refining the post x8 twice in memory (bench/paper_tables.py)")
    t0 = time.perf_counter()
    m = post
    for _ in range(2):
        m = paper_tables.refine_tetrahedra(pbvr, m, FIELD)
    return m, f"the post refined x8 twice in memory, as bench/paper_tables.py does ({LARGE} was not there; {time.perf_counter() - t0:.0f} s)"


def copy_of(pbvr, p):
    return pbvr.ParticleSet(p.positions.copy(), p.scalars.copy(), p.normal_codes.copy(),
                            p.member_offsets.copy(), p.sigma, p.scalar_range, dict(p.stats),
                            dict(p.options), first_member=p.first_member)


def edit_cases(pbvr, mesh, threads, repeats, reference_members):
    kw = dict(size=SIZE, projection="orthographic", threads=threads)
    base = pbvr.TransferFunction("viridis", FULL)
    cam = pbvr.Camera.default(mesh, "orthographic").orbit(AZIMUTH, ELEVATION)
    old = pbvr.sample(mesh, FIELD, base, repetitions=REPETITIONS, **kw)
    say(f"edits: the old set holds {len(old):,} particles")
    rows = []
    for name, (opacity, kind) in EDITS.items():
        tf = pbvr.TransferFunction("viridis", opacity)
        times = {"resample": [], "edit": [], "edit_in_place": []}
        for i in range(repeats):
            scratch = copy_of(pbvr, old)  # (untimed) the set an edit in place consumes
            t0 = time.perf_counter()
            fresh = pbvr.sample(mesh, FIELD, tf, repetitions=REPETITIONS, **kw)
            times["resample"].append(time.perf_counter() - t0)
            del fresh
            t0 = time.perf_counter()
            edited = pbvr.sample(mesh, FIELD, tf, reuse=old, **kw)
            times["edit"].append(time.perf_counter() - t0)
            del edited
            t0 = time.perf_counter()
            placed = pbvr.sample(mesh, FIELD, tf, reuse=scratch, in_place=True, **kw)
            times["edit_in_place"].append(time.perf_counter() - t0)
            stats = placed.stats["reuse"]
            del placed, scratch
        say(f"{name}: resample {median(times['resample']) * 1e3:.0f} ms, edit "
            f"{median(times['edit']) * 1e3:.0f} ms, in place {median(times['edit_in_place']) * 1e3:.0f} ms")
        # Images: the edited set, the resampled one, a reference of many members.
        edited = pbvr.sample(mesh, FIELD, tf, reuse=old, **kw)
        fresh = pbvr.sample(mesh, FIELD, tf, repetitions=REPETITIONS, **kw)
        img_edit = pbvr.render(edited, tf, camera=cam, size=SIZE, threads=threads)
        img_fresh = pbvr.render(fresh, tf, camera=cam, size=SIZE, threads=threads)
        ref = reference(pbvr, mesh, tf, cam, threads, reference_members)
        row = {"edit": name, "opacity": opacity, "kind": kind, "old_particles": len(old),
               "edited_particles": len(edited), "resampled_particles": len(fresh),
               "kept": stats["kept"], "dropped": stats["dropped"], "added": stats["added"],
               "in_place": stats["in_place"], "thin_s": stats["thin_s"], "top_up_s": stats["top_up_s"],
               "assemble_s": stats["assemble_s"],
               "top_up_visited_cells": stats["top_up"]["visited_cells"],
               **{f"{k}_median_s": median(v) for k, v in times.items()}, "times_s": times,
               "mean_edited": float(img_edit.mean()), "mean_resampled": float(img_fresh.mean()),
               "mean_reference": float(ref.mean()),
               "rms_edited": float(np.sqrt(np.mean((img_edit - ref) ** 2))),
               "rms_resampled": float(np.sqrt(np.mean((img_fresh - ref) ** 2)))}
        row["speedup_copy"] = row["resample_median_s"] / row["edit_median_s"]
        row["speedup_in_place"] = row["resample_median_s"] / row["edit_in_place_median_s"]
        row["brightness_diff"] = abs(row["mean_edited"] / row["mean_resampled"] - 1)
        row["rms_diff"] = abs(row["rms_edited"] / row["rms_resampled"] - 1)
        rows.append(row)
        del edited, fresh
    return rows


def reference(pbvr, mesh, tf, cam, threads, members):
    """The image of ``members`` members of another seed, sampled and drawn chunk by chunk."""
    r = pbvr.Renderer(tf, camera=cam, size=SIZE, threads=threads)
    step = 128
    for a in range(0, members, step):
        part = pbvr.sample(mesh, FIELD, tf, repetitions=members, members=range(a, min(a + step, members)),
                           seed=12345, size=SIZE, projection="orthographic", threads=threads)
        r.add(part)
        del part
    return r.image()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--large", choices=("auto", "file", "refine", "skip"), default="auto",
                    help=f"the 39 M-tet mesh: {LARGE} if there (auto), only that "
                         "(file), the in-memory refinement (refine), or none (skip)")
    ap.add_argument("--reference-members", type=int, default=1024)
    ap.add_argument("--keep-freed-memory", action="store_true",
                    help="as the command line does (pbvr.memory): freed memory is reused")
    args = ap.parse_args(argv)
    pbvr = common.import_pbvr(NAME)
    if not Path(POST_GRID).is_file():
        say(f"{POST_GRID} is missing; nothing measured")
        return 1
    if args.keep_freed_memory:
        from pbvr.memory import keep_freed_memory
        keep_freed_memory()
    from pbvr.io import read_plot3d

    warnings.simplefilter("ignore", pbvr.PbvrWarning)
    post = read_plot3d(POST_GRID, POST_GRID.replace("xyz", "q"), tetrahedra=True)
    post.source = "LOx post (tets)"
    data = {"benchmark": NAME, "date": common.utc_now(), "machine": common.machine(),
            "command": common.command(), "threads": args.threads, "repeats": args.repeats,
            "size": SIZE, "repetitions": REPETITIONS, "field": FIELD, "full": FULL,
            "narrow": NARROW, "keep_freed_memory": args.keep_freed_memory,
            "reference_members": args.reference_members}
    t_start = time.perf_counter()
    data["edits"] = edit_cases(pbvr, post, args.threads, args.repeats, args.reference_members)
    data["index"] = [index_case(pbvr, post, "LOx post", args.threads, args.repeats)]
    large, how = large_mesh(pbvr, post, args.large)
    data["large"] = how
    if large is not None:
        data["index"].append(index_case(pbvr, large, "LOx post x64 (39 M tets)", args.threads,
                                        max(2, min(args.repeats, 3))))
        del large
    data["seconds"] = time.perf_counter() - t_start
    got = {}
    if len(data["index"]) > 1:
        got["large_narrow_over_full"] = data["index"][1]["narrow_over_full"]
    by = {r["edit"]: r for r in data["edits"]}
    for key, name in (("lower", "lower 0.45..0.55"), ("raise", "raise 0.45..0.55")):
        r = by[name]
        got[f"{key}_speedup"] = r["speedup_in_place"]
        got[f"{key}_brightness"] = r["brightness_diff"]
        got[f"{key}_rms"] = r["rms_diff"]
    data["targets"] = common.evaluate_targets(TARGETS, got)
    md = markdown(data)
    json_path, md_path = common.write_results(NAME, data, md)
    say(f"wrote {common.relative(json_path)} and {common.relative(md_path)}")
    print(md)
    return 0


def markdown(d) -> str:
    f = common.fmt
    lines = [f"# Interval index and transfer-function edits ({d['date']})", "",
             common.machine_markdown(d["machine"]), "",
             f"Command: `{d['command']['line']}`; {d['threads']} threads, {SIZE[0]} x {SIZE[1]}, "
             f"field `{FIELD}`, L_R = {REPETITIONS}, medians of {d['repeats']} interleaved runs"
             f"{' (freed memory kept, as the command line does)' if d['keep_freed_memory'] else ''}. "
             f"Large mesh: {d['large']}.", "",
             "## The interval index: narrow against full-range transfer functions (warm)", "",
             f"Full: `{d['full']}`; narrow: `{d['narrow']}` (non-zero on 0.50..0.55 of the range).", ""]
    rows = []
    for c in d["index"]:
        r = c["runs"]
        rows.append([c["mesh"], f(c["cells"]), f(r["full"]["particles"]), f(r["narrow"]["particles"]),
                     f(r["full"]["median_s"]), f(r["narrow"]["median_s"]), f(c["narrow_over_full"]),
                     f(r["full_unindexed"]["median_s"]), f(r["narrow_unindexed"]["median_s"]),
                     f(r["narrow"]["visited_cells"])])
    lines += [common.markdown_table(["mesh", "cells", "full particles", "narrow particles", "full s",
                                     "narrow s", "narrow / full", "full s, no index",
                                     "narrow s, no index", "cells visited (narrow)"], rows), ""]
    lines += ["## Edits of the opacity against resampling (the LOx post)", ""]
    rows = []
    for r in d["edits"]:
        rows.append([r["edit"], f(r["old_particles"]), f(r["edited_particles"]), f(r["dropped"]),
                     f(r["added"]), f(r["resample_median_s"] * 1e3), f(r["edit_median_s"] * 1e3),
                     f(r["edit_in_place_median_s"] * 1e3), f(r["speedup_copy"]),
                     f(r["speedup_in_place"]),
                     f"{f(r['thin_s'] * 1e3)} / {f(r['top_up_s'] * 1e3)} / {f(r['assemble_s'] * 1e3)}"])
    lines += [common.markdown_table(["edit", "old", "new", "dropped", "added", "resample ms",
                                     "edit ms", "in place ms", "speed-up", "in place speed-up",
                                     "thin / top-up / assemble ms (in place)"], rows), ""]
    rows = []
    for r in d["edits"]:
        rows.append([r["edit"], f(r["mean_edited"], 5), f(r["mean_resampled"], 5),
                     f(r["brightness_diff"]), f(r["rms_edited"], 4), f(r["rms_resampled"], 4),
                     f(r["rms_diff"])])
    lines += [f"Images against a reference of {d['reference_members']} members (another seed):", "",
              common.markdown_table(["edit", "mean, edited", "mean, resampled", "|ratio - 1|",
                                     "RMS error, edited", "RMS error, resampled", "|ratio - 1|"], rows), ""]
    rows = [[v["what"], f(v["measured"]), f"{v['direction']} {f(v['target'])}",
             {True: "met", False: "missed", None: "not measured"}[v["met"]]]
            for v in d["targets"].values()]
    lines += ["## Targets", "", common.markdown_table(["target", "measured", "target", ""], rows)]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
