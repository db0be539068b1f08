"""Cell-type benchmark: sampling throughput per cell type.

Workload: one mesh of the box [0, 1]^3 per cell type, built with numpy, all with the same
point field ``f = 0.5 + 0.4 sin(3x) cos(2y) z``, the same transfer function (viridis, opacity
0.05 -> 0.2), the same repetition level, particle size and opacity unit distance, so that every
type gets about the same number of particles:

- HEXAHEDRON: a structured grid;
- TETRA: the grid's hexahedra split into 6 tetrahedra around the diagonal from node 0 to 6;
- WEDGE: 2 per hexahedron (VTK orientation: the right-hand normal of triangle 0, 1, 2 points
  away from triangle 3, 4, 5);
- PYRAMID: 6 per hexahedron, one on each face, around an added centre node;
- QUADRATIC_TETRA: the TETRA mesh with its edge midpoints (shared through an edge map);
- QUADRATIC_HEXAHEDRON: 20-node hexahedra of a structured grid, edge midpoints shared the same way.

The interior of every box mesh is moved by a smooth warp that vanishes on the boundary
(``--warp``, amplitude of the displacement; 0 keeps the cells straight), so the hexahedra are
not parallelepipeds and the quadratic cells are curved. Every box mesh is checked with
``pbvr.api.invalid_cells``: a degenerate or inverted cell stops the benchmark.

Real meshes: the built-in Blunt Fin split into tetrahedra (field ``density``) and the cylinder
pair in the shared data's cylinder_quadratic_tets, the same geometry as 1,522 linear and 1,522
quadratic tetrahedra (field ``velocity:magnitude``, a common scalar range), sampled at a higher
repetition level because the meshes are small.

Each case is ``pbvr.sample(..., threads=2)``. A warm-up round runs every case once, then each
of ``--repeats`` rounds times every case once (so a change in the machine's load touches all
cases alike); the figures are medians over the rounds. The default (Poisson) sampler is timed
on every mesh, the ``metropolis`` and ``uniform`` samplers on the box TETRA and
QUADRATIC_TETRA meshes.

Target: quadratic tetrahedra cost at most 3x the time per particle of linear tetrahedra.

    .venv/bin/python bench/cells.py            # full run (5 repeats)
    .venv/bin/python bench/cells.py --quick    # smoke run (2 repeats)

Writes bench/results/cells.json (raw timings, medians, machine, date, command) and
bench/results/cells.md (the table).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

NAME = "cells"
DEFAULT_REPEATS = 5
QUICK_REPEATS = 2
THREADS = 2
TIME_BUDGET_S = 180.0
TARGET_RATIO = 3.0  # QUADRATIC_TETRA ns/particle <= 3 x TETRA ns/particle

COLORMAP = "viridis"
OPACITY = "0:0.05,1:0.2"
BOX_FIELD = "f"
BOX_REPETITIONS = 16
BOX_PARTICLES = 3.0e6
BLUNTFIN_FIELD = "density"
BLUNTFIN_REPETITIONS = 16
BLUNTFIN_PARTICLES = 3.0e6
CYLINDER_DIR = common.DATA / "cylinder_quadratic_tets"
CYLINDER_FIELD = "velocity:magnitude"
CYLINDER_REPETITIONS = 256
CYLINDER_PARTICLES = 1.0e6
SAMPLERS = ("poisson", "metropolis", "uniform")
VARIANT_TYPES = ("TETRA", "QUADRATIC_TETRA")

#: Box cell type -> hexahedra per axis of the underlying grid (cells: n^3 times the split).
GRID = {
    "HEXAHEDRON": 50,            # 125,000 hexahedra
    "TETRA": 30,                 # 162,000 tetrahedra
    "WEDGE": 40,                 # 128,000 wedges
    "PYRAMID": 30,               # 162,000 pyramids
    "QUADRATIC_TETRA": 30,       # 162,000 quadratic tetrahedra
    "QUADRATIC_HEXAHEDRON": 40,  # 64,000 quadratic hexahedra
}
BOX_TYPES = tuple(GRID)

#: Hexahedron (VTK order) -> 6 tetrahedra around the diagonal 0-6 (conforming between neighbours).
HEX_TO_TETS = ((0, 1, 2, 6), (0, 2, 3, 6), (0, 3, 7, 6), (0, 7, 4, 6), (0, 4, 5, 6), (0, 5, 1, 6))
#: Hexahedron -> 2 wedges split by the bottom diagonal 0-2; triangle (0, 1, 2) of each wedge is
#: wound clockwise seen from +z, so its normal points down, away from the top triangle.
HEX_TO_WEDGES = ((0, 2, 1, 4, 6, 5), (0, 3, 2, 4, 7, 6))
#: Hexahedron faces wound so that their normal points into the hexahedron, i.e. to the centre
#: that is the apex of the pyramid on that face.
HEX_FACES_INWARD = ((0, 1, 2, 3), (4, 7, 6, 5), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3),
                    (3, 7, 4, 0))
#: Corner pairs of the edge nodes, VTK order.
QUADRATIC_TETRA_EDGES = ((0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3))
QUADRATIC_HEXAHEDRON_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
                              (0, 4), (1, 5), (2, 6), (3, 7))


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=None,
                    help=f"timed calls per case, after one warm-up (default {DEFAULT_REPEATS}; "
                         f"{QUICK_REPEATS} with --quick)")
    ap.add_argument("--quick", action="store_true",
                    help=f"smoke run: {QUICK_REPEATS} repeats unless --repeats is given")
    ap.add_argument("--warp", type=float, default=0.04,
                    help="amplitude of the smooth interior warp of the box meshes (default 0.04; "
                         "0 for straight cells)")
    ap.add_argument("--threads", type=int, default=THREADS,
                    help=f"sampling threads (default {THREADS})")
    args = ap.parse_args(argv)
    if args.repeats is None:
        args.repeats = QUICK_REPEATS if args.quick else DEFAULT_REPEATS
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    if args.threads < 1:
        ap.error("--threads must be at least 1")
    if not 0 <= args.warp <= 0.1:
        ap.error("--warp must be in [0, 0.1] (larger warps may invert cells)")
    return args


# --------------------------------------------------------------------------------------------
# Box meshes

def grid(n, np):
    """Points of the (n+1)^3 grid over [0, 1]^3 and its n^3 hexahedra (VTK node order)."""
    m = n + 1
    ax = np.linspace(0.0, 1.0, m)
    z, y, x = np.meshgrid(ax, ax, ax, indexing="ij")
    points = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    i, j, k = np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij")
    base = (i + m * (j + m * k)).ravel()
    dx, dy, dz = 1, m, m * m
    hexes = np.stack([base, base + dx, base + dx + dy, base + dy,
                      base + dz, base + dx + dz, base + dx + dy + dz, base + dy + dz], axis=1)
    return points, hexes.astype(np.int64)


def add_midpoints(points, corners, edges, np):
    """Append one node per distinct edge (shared by every cell that has the edge) at its
    midpoint; return the new points and the connectivity corners + edge nodes."""
    n = points.shape[0]
    e = np.asarray(edges)
    a, b = corners[:, e[:, 0]], corners[:, e[:, 1]]
    lo, hi = np.minimum(a, b).ravel(), np.maximum(a, b).ravel()
    keys, first, inverse = np.unique(lo * n + hi, return_index=True, return_inverse=True)
    mid = 0.5 * (points[lo[first]] + points[hi[first]])
    edge_nodes = n + inverse.reshape(corners.shape[0], len(edges))
    return np.concatenate([points, mid]), np.concatenate([corners, edge_nodes], axis=1)


def warp(points, amplitude, np):
    """Move interior points by ``amplitude * b(p) * (1, -1, 0.5)`` with
    ``b = sin(pi x) sin(pi y) sin(pi z)``: smooth, zero on the box faces (so the box stays
    [0, 1]^3), and one-to-one for the allowed amplitudes."""
    if amplitude == 0:
        return points
    b = np.prod(np.sin(np.pi * points), axis=1)
    return points + amplitude * b[:, None] * np.array([1.0, -1.0, 0.5])


def box_field(points, np):
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    return 0.5 + 0.4 * np.sin(3.0 * x) * np.cos(2.0 * y) * z


def build_box(cell_type, amplitude, pbvr, np):
    n = GRID[cell_type]
    points, hexes = grid(n, np)
    if cell_type == "HEXAHEDRON":
        conn = hexes
    elif cell_type in ("TETRA", "QUADRATIC_TETRA"):
        conn = hexes[:, np.array(HEX_TO_TETS)].reshape(-1, 4)
        if cell_type == "QUADRATIC_TETRA":
            points, conn = add_midpoints(points, conn, QUADRATIC_TETRA_EDGES, np)
    elif cell_type == "WEDGE":
        conn = hexes[:, np.array(HEX_TO_WEDGES)].reshape(-1, 6)
    elif cell_type == "PYRAMID":
        centres = points[hexes].mean(axis=1)
        centre_ids = points.shape[0] + np.arange(hexes.shape[0])
        points = np.concatenate([points, centres])
        bases = hexes[:, np.array(HEX_FACES_INWARD)]                 # (h, 6, 4)
        apex = np.broadcast_to(centre_ids[:, None, None], bases.shape[:2] + (1,))
        conn = np.concatenate([bases, apex], axis=2).reshape(-1, 5)
    elif cell_type == "QUADRATIC_HEXAHEDRON":
        points, conn = add_midpoints(points, hexes, QUADRATIC_HEXAHEDRON_EDGES, np)
    else:
        raise ValueError(cell_type)
    points = warp(points, amplitude, np)
    mesh = pbvr.Mesh.from_blocks(points, [(pbvr.CellType[cell_type], conn)],
                                 point_data={BOX_FIELD: box_field(points, np)},
                                 source=f"box {cell_type}")
    lo, hi = mesh.bounds()
    if not (np.allclose(lo, 0.0) and np.allclose(hi, 1.0)):
        raise SystemExit(f"{NAME}: {mesh.source}: bounds {lo} .. {hi}, expected [0, 1]^3")
    return mesh


# --------------------------------------------------------------------------------------------
# Measurement

def size_for(pbvr, mesh, field, transfer, repetitions, target, scalar_range, unit_distance,
             threads):
    """The particle size that makes the expected particle count ``target`` (density is
    proportional to 1 / sigma^2 below its cap), from the default size in three steps."""
    sigma = pbvr.default_particle_size(mesh)
    for _ in range(3):
        est = pbvr.estimate_particles(mesh, field, transfer, scalar_range=scalar_range,
                                      repetitions=repetitions, particle_size=sigma,
                                      unit_distance=unit_distance, threads=threads)
        if est <= 0:
            raise SystemExit(f"{NAME}: {mesh.source}: no particles expected")
        sigma *= math.sqrt(est / target)
    return sigma


def run(args):
    pbvr = common.import_pbvr(NAME)
    import numpy as np

    started = time.perf_counter()
    info = common.machine()
    date = common.utc_now()
    cmd = common.command()
    threads = args.threads
    transfer = pbvr.TransferFunction(COLORMAP, OPACITY)

    def progress(msg):
        print(f"  [{time.perf_counter() - started:6.1f} s] {msg}", flush=True)

    print(f"{NAME}: {len(BOX_TYPES)} box meshes + Blunt Fin + cylinder pair, {threads} threads, "
          f"{args.repeats} repeats (+1 warm-up)", flush=True)

    # ---- meshes ------------------------------------------------------------------------------
    meshes = {}
    for ctype in BOX_TYPES:
        t0 = time.perf_counter()
        mesh = build_box(ctype, args.warp, pbvr, np)
        build_s = time.perf_counter() - t0
        bad = pbvr.api.invalid_cells(mesh, threads=threads)
        if bad["degenerate"] or bad["inverted"]:
            raise SystemExit(f"{NAME}: {mesh.source}: {bad['degenerate']} degenerate and "
                             f"{bad['inverted']} inverted cells; the mesh builder is wrong")
        meshes[ctype] = {"mesh": mesh, "group": "box", "label": ctype, "type": ctype,
                         "field": BOX_FIELD, "build_s": build_s, "invalid": bad}
        progress(f"built {mesh.source}: {mesh.n_cells:,} cells, {mesh.n_points:,} points, "
                 f"valid ({build_s:.2f} s)")

    t0 = time.perf_counter()
    bluntfin = pbvr.sample_mesh(tetrahedra=True)
    meshes["bluntfin"] = {"mesh": bluntfin, "group": "bluntfin", "label": "Blunt Fin (tets)",
                          "type": "TETRA", "field": BLUNTFIN_FIELD,
                          "build_s": time.perf_counter() - t0,
                          "invalid": pbvr.api.invalid_cells(bluntfin, threads=threads)}
    for key, fname, ctype in (("cylinder_linear", "CylinderLinear.vtk", "TETRA"),
                              ("cylinder_quadratic", "CylinderQuadratic.vtk", "QUADRATIC_TETRA")):
        path = CYLINDER_DIR / fname
        if not path.is_file():
            raise SystemExit(f"{NAME}: {path}: no such file")
        t0 = time.perf_counter()
        mesh = pbvr.read(path)
        meshes[key] = {"mesh": mesh, "group": "cylinder", "type": ctype, "field": CYLINDER_FIELD,
                       "label": f"Cylinder {'quadratic' if ctype != 'TETRA' else 'linear'}",
                       "build_s": time.perf_counter() - t0,
                       "invalid": pbvr.api.invalid_cells(mesh, threads=threads)}
    for key in ("bluntfin", "cylinder_linear", "cylinder_quadratic"):
        m = meshes[key]
        progress(f"read {m['mesh'].source}: {m['mesh'].n_cells:,} cells "
                 f"{m['mesh'].cell_type_counts()}, invalid {m['invalid']}")

    # ---- parameters: the same per group, so the particle counts are comparable ---------------
    groups = {}
    box_dt = pbvr.default_unit_distance(meshes["TETRA"]["mesh"])
    groups["box"] = {"repetitions": BOX_REPETITIONS, "unit_distance": box_dt,
                     "scalar_range": None, "field": BOX_FIELD,
                     "particle_size": size_for(pbvr, meshes["TETRA"]["mesh"], BOX_FIELD,
                                               transfer, BOX_REPETITIONS, BOX_PARTICLES, None,
                                               box_dt, threads),
                     "target_particles": BOX_PARTICLES, "size_from": "box TETRA"}
    bf_dt = pbvr.default_unit_distance(bluntfin)
    groups["bluntfin"] = {"repetitions": BLUNTFIN_REPETITIONS, "unit_distance": bf_dt,
                          "scalar_range": None, "field": BLUNTFIN_FIELD,
                          "particle_size": size_for(pbvr, bluntfin, BLUNTFIN_FIELD, transfer,
                                                    BLUNTFIN_REPETITIONS, BLUNTFIN_PARTICLES,
                                                    None, bf_dt, threads),
                          "target_particles": BLUNTFIN_PARTICLES, "size_from": "Blunt Fin"}
    lin, quad = meshes["cylinder_linear"]["mesh"], meshes["cylinder_quadratic"]["mesh"]
    ranges = [m.scalar(CYLINDER_FIELD)[0] for m in (lin, quad)]
    cyl_range = (float(min(r.min() for r in ranges)), float(max(r.max() for r in ranges)))
    cyl_dt = pbvr.default_unit_distance(lin)
    groups["cylinder"] = {"repetitions": CYLINDER_REPETITIONS, "unit_distance": cyl_dt,
                          "scalar_range": cyl_range, "field": CYLINDER_FIELD,
                          "particle_size": size_for(pbvr, lin, CYLINDER_FIELD, transfer,
                                                    CYLINDER_REPETITIONS, CYLINDER_PARTICLES,
                                                    cyl_range, cyl_dt, threads),
                          "target_particles": CYLINDER_PARTICLES, "size_from": "Cylinder linear"}

    # ---- cases -------------------------------------------------------------------------------
    # Rounds: a warm-up round, then ``repeats`` rounds that each time every case once, so that
    # a change in the machine's load touches all cases alike; the cases compared with each
    # other run next to each other within a round.
    order = ["TETRA", "QUADRATIC_TETRA"] + [k for k in meshes if k not in VARIANT_TYPES]
    cases = [(key, "poisson") for key in order]
    cases += [(ctype, s) for s in SAMPLERS[1:] for ctype in VARIANT_TYPES]

    def make_call(mesh, g, sampler):
        def call():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", pbvr.PbvrWarning)
                return pbvr.sample(mesh, g["field"], transfer, scalar_range=g["scalar_range"],
                                   repetitions=g["repetitions"], sampler=sampler,
                                   particle_size=g["particle_size"],
                                   unit_distance=g["unit_distance"], threads=threads)
        return call

    calls = [make_call(meshes[k]["mesh"], groups[meshes[k]["group"]], s) for k, s in cases]
    timings = [common.Timing([], []) for _ in cases]
    cpu_times = [[] for _ in cases]
    outputs = [None] * len(cases)
    load_before = _loadavg()
    for rnd in range(1 + args.repeats):
        progress("warm-up round" if rnd == 0 else f"round {rnd} of {args.repeats}")
        for i, call in enumerate(calls):
            c0, t0 = time.process_time(), time.perf_counter()
            particles = call()
            dt, dc = time.perf_counter() - t0, time.process_time() - c0
            if rnd == 0:
                timings[i].warmup.append(dt)
            else:
                timings[i].times.append(dt)
                cpu_times[i].append(dc)
            outputs[i] = (len(particles), {k: int(v) for k, v in particles.stats.items()})
            particles = None
    load_after = _loadavg()

    results = []
    for (key, sampler), timing, cpu, (n, particles_stats) in zip(cases, timings, cpu_times,
                                                                outputs):
        m = meshes[key]
        mesh = m["mesh"]
        sec = timing.median
        results.append({
            "key": key, "label": m["label"], "group": m["group"], "cell_type": m["type"],
            "sampler": sampler, "cells": mesh.n_cells, "points": mesh.n_points,
            "particles": n, "particles_per_cell": n / mesh.n_cells,
            "seconds": sec, "rate": n / sec, "ns_per_particle": sec / n * 1e9,
            "spread": timing.spread, "stats": particles_stats, **timing.as_dict(),
            "cpu_times_s": cpu,
        })
    order_index = {k: i for i, k in enumerate(meshes)}
    results.sort(key=lambda r: (SAMPLERS.index(r["sampler"]), order_index[r["key"]]))

    # ---- ratios ------------------------------------------------------------------------------
    def find(key, sampler):
        return next(r for r in results if r["key"] == key and r["sampler"] == sampler)

    for r in results:
        base = find("TETRA", r["sampler"]) if r["key"] in BOX_TYPES else find("TETRA", "poisson")
        r["vs_box_tetra"] = r["ns_per_particle"] / base["ns_per_particle"]
    checks = []
    pairs = [(f"box, {s}", find("QUADRATIC_TETRA", s), find("TETRA", s)) for s in SAMPLERS]
    pairs.append(("cylinder, poisson", find("cylinder_quadratic", "poisson"),
                  find("cylinder_linear", "poisson")))
    for case, q, t in pairs:
        # Per round: the two cases ran one after the other, under the same load.
        paired = [(tq / q["particles"]) / (tt / t["particles"])
                  for tq, tt in zip(q["times_s"], t["times_s"])]
        checks.append({"case": case, "quadratic_ns": q["ns_per_particle"],
                       "linear_ns": t["ns_per_particle"], "paired_ratios": paired,
                       "paired_median": statistics.median(paired)})
    for c in checks:
        c["ratio"] = c["quadratic_ns"] / c["linear_ns"]
        c["target"] = TARGET_RATIO
        c["passed"] = c["ratio"] <= TARGET_RATIO
    peak_rss = common.peak_rss_bytes()
    total_s = time.perf_counter() - started

    # ---- tables ------------------------------------------------------------------------------
    headers = ["mesh", "sampler", "cells", "particles", "particles/cell", "median s",
               "M particles/s", "ns/particle", "vs TETRA"]

    def row(r):
        return [r["label"], r["sampler"], r["cells"], r["particles"],
                f"{r['particles_per_cell']:.1f}", f"{r['seconds']:.3f}", f"{r['rate'] / 1e6:.2f}",
                f"{r['ns_per_particle']:.1f}", f"{r['vs_box_tetra']:.2f}x"]

    main_rows = [r for r in results if r["sampler"] == "poisson"]
    variant_rows = [r for r in results if r["key"] in VARIANT_TYPES]
    variant_rows.sort(key=lambda r: (SAMPLERS.index(r["sampler"]), VARIANT_TYPES.index(r["key"])))
    table = common.markdown_table(headers, [row(r) for r in main_rows])
    variants = common.markdown_table(headers, [row(r) for r in variant_rows])
    check_table = common.markdown_table(
        ["quadratic vs linear tetrahedra", "QUADRATIC_TETRA ns/particle", "TETRA ns/particle",
         "ratio", "per round: median [min, max]", "target", "verdict"],
        [[c["case"], f"{c['quadratic_ns']:.1f}", f"{c['linear_ns']:.1f}", f"{c['ratio']:.2f}x",
          f"{c['paired_median']:.2f}x [{min(c['paired_ratios']):.2f}, "
          f"{max(c['paired_ratios']):.2f}]",
          f"<= {TARGET_RATIO:g}x", "pass" if c["passed"] else "FAIL"] for c in checks])

    g = groups
    md = "\n".join([
        "## Sampling throughput per cell type",
        "",
        f"`pbvr.sample` on {threads} threads, transfer function {COLORMAP} with opacity "
        f"`{OPACITY}`. Medians of {args.repeats} rounds after a warm-up round; each round "
        f"times every case once" + (" (quick run)." if args.quick else "."),
        "",
        f"- Box meshes: [0, 1]^3, field `{BOX_FIELD} = 0.5 + 0.4 sin(3x) cos(2y) z` at the points, "
        f"interior warp amplitude {args.warp:g}, L_R = {g['box']['repetitions']}, particle size "
        f"{g['box']['particle_size']:.4g}, unit distance {g['box']['unit_distance']:.4g}; grids of "
        + ", ".join(f"{GRID[t]}^3 ({t})" for t in BOX_TYPES) + " hexahedra before splitting.",
        f"- Blunt Fin split into tetrahedra, field `{BLUNTFIN_FIELD}`, L_R = "
        f"{g['bluntfin']['repetitions']}, particle size {g['bluntfin']['particle_size']:.4g} "
        f"({meshes['bluntfin']['invalid']['degenerate']} degenerate cells skipped).",
        f"- Cylinder: CylinderLinear.vtk and CylinderQuadratic.vtk, field `{CYLINDER_FIELD}`, "
        f"range {cyl_range[0]:.4g}:{cyl_range[1]:.4g} for both, L_R = "
        f"{g['cylinder']['repetitions']}, particle size {g['cylinder']['particle_size']:.4g}.",
        "",
        common.machine_markdown(info),
        f"- date: {date}",
        f"- command: `{cmd['line']}`",
        f"- load average (1, 5, 15 min) before the timed rounds: {_fmt_load(load_before)}, "
        f"after: {_fmt_load(load_after)}",
        "",
        table,
        "",
        "Samplers on the box tetrahedra:",
        "",
        variants,
        "",
        check_table,
        "",
        "vs TETRA: ns/particle over that of the box TETRA mesh with the same sampler (Poisson for "
        "the real meshes). The particle counts differ by a few per cent between meshes; "
        "ns/particle = median seconds / particles, the whole `pbvr.sample` call included. "
        "Ratio: QUADRATIC_TETRA ns/particle over TETRA ns/particle from the medians (the "
        "verdict); per round: the same ratio within each round, where the two ran one after the "
        "other.",
    ])

    print()
    print(common.markdown_table(headers + ["spread"],
                                [row(r) + [f"{r['spread'] * 100:.0f}%"] for r in main_rows]))
    print()
    print(common.markdown_table(headers + ["spread"],
                                [row(r) + [f"{r['spread'] * 100:.0f}%"] for r in variant_rows]))
    print()
    print(check_table)
    print()
    print(f"total {total_s:.1f} s" + ("" if total_s < TIME_BUDGET_S else
                                      f" (over the {TIME_BUDGET_S:.0f} s budget)"))

    data = {
        "benchmark": NAME,
        "date": date,
        "command": cmd,
        "machine": info,
        "quick": bool(args.quick),
        "workload": {
            "colormap": COLORMAP, "opacity": OPACITY, "threads": threads,
            "repeats": args.repeats, "warmup": 1, "warp_amplitude": args.warp,
            "box_field": "0.5 + 0.4 sin(3x) cos(2y) z", "grid_hexahedra_per_axis": GRID,
            "groups": groups,
            "meshes": {k: {"source": m["mesh"].source, "label": m["label"], "group": m["group"],
                           "cell_types": m["mesh"].cell_type_counts(),
                           "cells": m["mesh"].n_cells, "points": m["mesh"].n_points,
                           "field": m["field"], "invalid_cells": m["invalid"],
                           "build_or_read_s": m["build_s"]}
                       for k, m in meshes.items()},
        },
        "results": results,
        "quadratic_vs_linear_tetra": checks,
        "target_ratio": TARGET_RATIO,
        "all_passed": all(c["passed"] for c in checks),
        "load_average_before": load_before,
        "load_average_after": load_after,
        "peak_rss_bytes": peak_rss,
        "total_s": total_s,
        "within_time_budget": total_s < TIME_BUDGET_S,
    }
    json_path, md_path = common.write_results(NAME, data, md)
    print(f"wrote {common.relative(json_path)} and {common.relative(md_path)}")
    return data


def _loadavg():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def _fmt_load(load):
    return "-" if load is None else ", ".join(f"{x:.2f}" for x in load)


def main(argv=None):
    run(parse_args(argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
