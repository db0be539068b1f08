"""Distributed runs: 1 vs 2 ranks on this machine, member-parallel against the gather baseline,
and a model of N = 2..1024 ranks fitted to the measured costs.

The LOx post as 616,050 tetrahedra (`energy`, default transfer function, 512 x 512, L_R = 144)
split by cell ranges, or with ``--input`` a mesh in pieces (each rank reads its block of
pieces) or a single .vtu (each rank reads its cell ranges); per rank: read, sampling,
exchange, a first frame and a new view (a second camera: a film reduction, no particle
transfer), bytes moved, peak RSS.

    .venv/bin/python bench/distributed.py        # runs mpiexec itself; writes bench/results/distributed.{json,md}
    .venv/bin/python tools/make_large.py post /work/large
    .venv/bin/python bench/distributed.py --input /work/large/post.pvtu --name distributed-post39m
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

NAME = "distributed"
POST_GRID = common.POST_GRID
SIZE = (512, 512)
REPETITIONS = 144
#: Assumed interconnect for the model (stated, not measured): bandwidth and latency per message.
LINK_BYTES_PER_S = 10e9
LINK_LATENCY_S = 5e-6


def child(args) -> int:
    """One run under mpiexec: rank 0 writes its and the others' figures to args.out."""
    from mpi4py import MPI

    import pbvr
    from pbvr import distributed

    comm = MPI.COMM_WORLD
    rank, size = comm.Get_rank(), comm.Get_size()
    from pbvr.memory import keep_freed_memory
    from pbvr.scene import Scene

    keep_freed_memory()  # as the command line does
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if args.input == POST_GRID:
            mesh = pbvr.read(POST_GRID, tetrahedra=True)
            parts = [distributed.mesh_part(mesh, distributed.cell_range(mesh.n_cells, rank, size))]
            del mesh
        else:
            parts, _ = distributed.scene_parts(Scene(input=args.input), comm)
    t_read = time.perf_counter() - t0
    cells = comm.allreduce(sum(p.n_cells for p in parts))
    tf = pbvr.TransferFunction()
    comm.Barrier()
    s = distributed.Session(parts, "energy", tf, comm=comm, distribution=args.distribution,
                            size=SIZE, projection="orthographic", threads=args.threads,
                            repetitions=REPETITIONS)
    cam = pbvr.Camera.default(s.bounds, "orthographic")
    comm.Barrier()
    t0 = time.perf_counter()
    s.frame(cam.orbit(30, 20))
    first = time.perf_counter() - t0
    film_first = s.film_bytes
    sent_before = s.sent_bytes
    comm.Barrier()
    t0 = time.perf_counter()
    s.frame(cam.orbit(-60, 10))
    second = time.perf_counter() - t0
    row = {"rank": rank, "read_s": t_read, "sample_s": s.seconds["sample"],
           "exchange_s": s.seconds["exchange"], "first_frame_s": first, "new_view_s": second,
           "particles_sampled": s.sampled_particles, "particles_drawn": len(s.mine),
           "sent_bytes": sent_before, "new_view_particle_bytes": s.sent_bytes - sent_before,
           "new_view_film_bytes": s.film_bytes - film_first,
           "cells": cells, "cells_held": sum(p.n_cells for p in parts),
           "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}
    rows = comm.gather(row, root=0)
    if rank == 0:
        Path(args.out).write_text(json.dumps(rows))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--distribution", default="members")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out")
    ap.add_argument("--input", default=POST_GRID,
                    help="the mesh (default: the LOx post as tetrahedra, split by cell ranges); "
                         "a .pvtu / directory of pieces or a single .vtu")
    ap.add_argument("--name", default=NAME, help=f"results name (default {NAME})")
    args = ap.parse_args(argv)
    if args.child:
        return child(args)
    common.import_pbvr(NAME)
    mpiexec = shutil.which("mpiexec", path=str(Path(sys.executable).parent)) or shutil.which("mpiexec")
    if mpiexec is None or not Path(args.input).exists():
        print(f"distributed: needs mpiexec and {args.input}", file=sys.stderr)
        return 1
    # The files in the page cache before any case is timed (else the first case reads the
    # disk and the others memory).
    inputs = [Path(args.input)]
    if Path(args.input).suffix.lower() == ".pvtu":
        from pbvr.io.pieces import piece_files
        inputs += piece_files(args.input)
    for path in inputs:
        with open(path, "rb") as f:
            while f.read(1 << 26):
                pass
    runs = []
    cases = [(1, "members", 1), (1, "members", 2), (2, "members", 1), (2, "gather", 1)]
    for ranks, dist, threads in cases:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "rows.json"
            cmd = [mpiexec, "-n", str(ranks), sys.executable, __file__, "--child",
                   "--distribution", dist, "--threads", str(threads), "--out", str(out),
                   "--input", args.input]
            subprocess.run(cmd, check=True, timeout=900)
            rows = json.loads(out.read_text())
        runs.append({"ranks": ranks, "distribution": dist, "threads_per_rank": threads, "rows": rows})
        wall = max(r["sample_s"] for r in rows)
        print(f"distributed: {ranks} rank(s) x {threads} thread(s), {dist}: sampling {wall:.3f} s, "
              f"first frame {max(r['first_frame_s'] for r in rows):.3f} s, new view "
              f"{max(r['new_view_s'] for r in rows):.3f} s", file=sys.stderr)
    data = {"benchmark": NAME, "date": common.utc_now(), "machine": common.machine(),
            "command": common.command(), "size": SIZE, "repetitions": REPETITIONS,
            "input": args.input, "cells": runs[0]["rows"][0]["cells"], "runs": runs}
    data["model"] = model(runs)
    by = {(r["ranks"], r["distribution"], r["threads_per_rank"]): r for r in runs}
    one = max(x["sample_s"] for x in by[(1, "members", 1)]["rows"])
    two = max(x["sample_s"] for x in by[(2, "members", 1)]["rows"])
    new_view_particles = sum(x["new_view_particle_bytes"] for x in by[(2, "members", 1)]["rows"])
    data["targets"] = common.evaluate_targets(
        {"sampling_speedup_2_ranks": (">=", 1.7, "sampling, 2 ranks x 1 thread against 1 rank x 1 thread"),
         "new_view_particle_bytes": ("<=", 0, "particle bytes moved by a new view (members)")},
        {"sampling_speedup_2_ranks": one / two, "new_view_particle_bytes": new_view_particles})
    md = markdown(data)
    common.write_results(args.name, data, md)
    print(md)
    return 0


def model(runs) -> dict:
    """Time per new view and per new transfer function for N ranks, from the 1-rank costs:
    sampling and drawing scale as 1/N (cells and members spread evenly); the members
    distribution adds an exchange of every particle once per transfer function (each rank
    sends (N-1)/N of its particles) and a film reduction per view (log2 N steps of W H 32
    bytes); the gather baseline sends every particle to rank 0 per transfer function and draws
    them all there (no speed-up of the frame)."""
    import math

    base = next(r for r in runs if r["ranks"] == 1 and r["threads_per_rank"] == 1)["rows"][0]
    particles = base["particles_sampled"]
    sample_s = base["sample_s"]
    frame_s = base["new_view_s"]
    film = SIZE[0] * SIZE[1] * 32
    rows = []
    for n in (2, 4, 16, 64, 256, 1024):
        link = lambda b: LINK_LATENCY_S + b / LINK_BYTES_PER_S  # noqa: E731
        steps = math.ceil(math.log2(n))
        members_view = frame_s / n + steps * link(film)
        members_tf = sample_s / n + link(particles * 20 / n * (n - 1) / n) + members_view
        gather_view = frame_s
        gather_tf = sample_s / n + link(particles * 20 * (n - 1) / n) + gather_view
        rows.append({"ranks": n, "members_view_s": members_view, "members_tf_s": members_tf,
                     "gather_view_s": gather_view, "gather_tf_s": gather_tf})
    return {"assumptions": {"link_bytes_per_s": LINK_BYTES_PER_S, "link_latency_s": LINK_LATENCY_S,
                            "particles": particles, "sample_1rank_s": sample_s,
                            "frame_1rank_s": frame_s, "film_bytes": film},
            "rows": rows}


def _input_words(d) -> str:
    cells = d.get("cells", 616050)
    if d.get("input", POST_GRID) == POST_GRID:
        return f"the LOx post ({cells:,} tets) split by cell ranges"
    how = "a single file read by cell ranges" if str(d["input"]).endswith(".vtu") else \
        "in pieces, a block of pieces per rank"
    return f"`{d['input']}` ({cells:,} cells, {how})"


def markdown(d) -> str:
    f = common.fmt
    rows = []
    for r in d["runs"]:
        for x in r["rows"]:
            rows.append([f"{r['ranks']} x {r['threads_per_rank']}", r["distribution"], x["rank"],
                         f(x["read_s"]), f(x["sample_s"]), f(x["exchange_s"]), f(x["first_frame_s"]),
                         f(x["new_view_s"]), f(x["particles_drawn"]), f(x["sent_bytes"] / 1e6),
                         f(x["new_view_particle_bytes"] / 1e6), f(x["new_view_film_bytes"] / 1e6),
                         f(x["peak_rss_bytes"] / 2**20)])
    mrows = [[m["ranks"], f(m["members_view_s"] * 1e3), f(m["gather_view_s"] * 1e3),
              f(m["members_tf_s"] * 1e3), f(m["gather_tf_s"] * 1e3)] for m in d["model"]["rows"]]
    targets = [[t["what"], f(t["measured"]), f"{t['direction']} {t['target']}",
                "-" if t["met"] is None else ("met" if t["met"] else "missed")]
               for t in d["targets"].values()]
    a = d["model"]["assumptions"]
    return "\n".join([
        f"# Distributed runs ({d['date']})", "", common.machine_markdown(d["machine"]), "",
        f"Command: `{d['command']['line']}`; {_input_words(d)}, "
        f"`energy`, {d['size'][0]} x {d['size'][1]}, L_R = {d['repetitions']}; seconds, MB, MiB.", "",
        common.markdown_table(["ranks x threads", "distribution", "rank", "read", "sampling",
                               "exchange", "first frame", "new view", "particles drawn",
                               "sent MB", "new view: particle MB", "new view: film MB",
                               "peak RSS MiB"], rows), "",
        common.markdown_table(["target", "measured", "target", ""], targets), "",
        "Model (stated, not measured beyond 2 ranks): sampling and drawing scale as 1/N; "
        f"interconnect {a['link_bytes_per_s'] / 1e9:g} GB/s and {a['link_latency_s'] * 1e6:g} us "
        f"per message; {a['particles']:,} particles, 1-rank sampling {f(a['sample_1rank_s'])} s, "
        f"frame {f(a['frame_1rank_s'])} s, film {a['film_bytes']:,} bytes (ms):", "",
        common.markdown_table(["ranks", "members: new view", "gather: new view",
                               "members: new transfer function", "gather: new transfer function"],
                              mrows), ""])


if __name__ == "__main__":
    sys.exit(main())
