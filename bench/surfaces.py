"""The cost of surfaces drawn with the volume (docs/CONVENTIONS.md item 22), and the images of
the paper's Fig. 8 kind.

Frames of 512 x 512 at L_R = 144 on the NASA Blunt Fin (hexahedra, field density, default
ramp) and the LOx post (tetrahedra, field energy), warm renderers, interleaved, medians:

- ``volume``: the frame without surfaces;
- ``boundary``: the same frame with the mesh's boundary at opacity 0.3 (its steps built once
  for the view: what a refining viewer draws member batch after member batch);
- ``volume, new view`` and ``boundary, new view``: each frame from a camera turned by 1
  degree, so the boundary's steps are rebuilt every frame (what orbiting costs);
- ``steps built``: the boundary's per-pixel steps built alone for the view.

Target: the boundary frame at most 1.3x the frame without it.

Images (bench/results/surfaces-*.png): the LOx post with its boundary and the volume, the
Blunt Fin's fin and floor (its boundary) with the volume, an isosurface inside a volume.

    .venv/bin/python bench/surfaces.py            # writes bench/results/surfaces.{json,md}
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

NAME = "surfaces"
DATA = common.DATA
SIZE = (512, 512)
REPETITIONS = 144
TARGETS = {
    "bluntfin_ratio": ("<=", 1.3, "Blunt Fin: boundary frame / volume frame (same view)"),
    "post_ratio": ("<=", 1.3, "LOx post: boundary frame / volume frame (same view)"),
}


def say(text: str) -> None:
    print(f"[{NAME}] {text}", file=sys.stderr, flush=True)


def meshes(pbvr):
    from pbvr.io import read_plot3d

    fin = DATA / "plot3d_bluntfin" / "bluntfinxyz.bin"
    post = DATA / "plot3d_lox_post" / "postxyz.bin"
    out = []
    if fin.is_file():
        m = read_plot3d(str(fin), str(fin).replace("xyz", "q"))
        out.append(("Blunt Fin", "bluntfin", m, "density", 30.0, 20.0))
    if post.is_file():
        m = read_plot3d(str(post), str(post).replace("xyz", "q"), tetrahedra=True)
        out.append(("LOx post", "post", m, "energy", 30.0, 20.0))
    return out


def frame_case(pbvr, label, mesh, field, az, el, threads, repeats):
    from pbvr.surfaces import boundary

    tf = pbvr.TransferFunction()
    particles = pbvr.sample(mesh, field, tf, repetitions=REPETITIONS, size=SIZE, threads=threads)
    t0 = time.perf_counter()
    surf = boundary(mesh).with_style(alpha=0.3, colour=(0.85, 0.85, 0.85))
    t_boundary = time.perf_counter() - t0
    base = pbvr.Camera.default(particles.options["bounds"], "perspective")
    cam = base.orbit(az, el, 1.0)
    plain = pbvr.Renderer(tf, camera=cam, size=SIZE, threads=threads)
    with_s = pbvr.Renderer(tf, camera=cam, size=SIZE, threads=threads, surfaces=[surf])
    times = {k: [] for k in ("volume", "boundary", "volume, new view", "boundary, new view")}

    def frame(r, camera=None):
        if camera is not None:
            r.camera = camera
        r.clear()
        t = time.perf_counter()
        r.add(particles)
        r.image()
        return time.perf_counter() - t

    for r in (plain, with_s):  # warm: pools, buffers, the boundary's steps
        frame(r)
    for i in range(repeats):
        times["volume"].append(frame(plain))
        times["boundary"].append(frame(with_s))
        turned = base.orbit(az + 1.0 + i, el, 1.0)
        times["volume, new view"].append(frame(plain, turned))
        times["boundary, new view"].append(frame(with_s, turned))
    plain.camera = cam
    with_s.camera = cam
    frame(with_s)
    st = with_s.surface_stats()
    # The steps alone: a renderer set up for the view holds no member, so each call of
    # surface_stats() builds them anew.
    probe = pbvr.Renderer(tf, camera=cam, size=SIZE, threads=threads, surfaces=[surf]).prepare(particles)
    builds = []
    for _ in range(repeats):
        t = time.perf_counter()
        probe.surface_stats()
        builds.append(time.perf_counter() - t)
    med = {k: statistics.median(v) for k, v in times.items()}
    return {
        "mesh": label, "cells": mesh.n_cells, "field": field, "particles": len(particles),
        "boundary_triangles": surf.n_triangles, "boundary_seconds": t_boundary,
        "surface_pixel_steps": st["surface_pixel_steps"], "times": times, "median_s": med,
        "ratio": med["boundary"] / med["volume"],
        "ratio_new_view": med["boundary, new view"] / med["volume, new view"],
        "steps_build_s": statistics.median(builds),
    }


def fin_and_floor(pbvr, mesh):
    """The Blunt Fin's walls: the external faces on its grid planes k = 0 (the floor, z = 0)
    and j = 0 (the fin), picked from the boundary by their corner points."""
    import numpy as np
    from pbvr.surfaces import Surface, boundary

    grid = mesh.points.reshape(32, 32, 40, 3)  # k, j, i
    wall = {tuple(p) for p in np.concatenate([grid[0].reshape(-1, 3), grid[:, 0].reshape(-1, 3)])}
    b = boundary(mesh, subdivisions=1)
    on = np.array([tuple(p) in wall for p in b.positions])
    keep = b.triangles[on[b.triangles].all(axis=1)]
    return Surface(b.positions, keep, b.normals, None, 1.0, (0.8, 0.8, 0.8), "fin and floor")


def images(pbvr, cases, threads, out_dir: Path) -> list:
    from pbvr.output import save_image
    from pbvr.surfaces import boundary, isosurface

    made = []
    for label, key, mesh, field, az, el in cases:
        if key == "post":
            tf = pbvr.TransferFunction("plasma", "0:0,0.3:0,0.6:0.2,1:0.6")
            particles = pbvr.sample(mesh, field, tf, repetitions=REPETITIONS, size=SIZE, threads=threads)
            cam = pbvr.Camera.default(particles.options["bounds"], "perspective").orbit(0.0, 35.0, 1.0)
            b = boundary(mesh).with_style(alpha=0.2, colour=(0.85, 0.85, 0.9), name="boundary")
            path = out_dir / "surfaces-post-boundary.png"
            save_image(path, pbvr.render(particles, tf, camera=cam, size=SIZE, threads=threads,
                                         surfaces=[b]), force=True)
            made.append((f"{label}: {field} with the mesh's boundary at opacity 0.2 (Fig. 8 "
                         f"style)", path))
            continue
        tf = pbvr.TransferFunction("plasma", "0:0,0.15:0.02,0.6:0.2,1:0.5")
        particles = pbvr.sample(mesh, field, tf, repetitions=REPETITIONS, size=SIZE, threads=threads)
        cam = pbvr.Camera.default(particles.options["bounds"], "perspective").orbit(-35.0, 35.0, 1.2)
        path = out_dir / "surfaces-bluntfin-walls.png"
        save_image(path, pbvr.render(particles, tf, camera=cam, size=SIZE, threads=threads,
                                     surfaces=[fin_and_floor(pbvr, mesh)]), force=True)
        made.append((f"{label}: {field} with the fin and the floor (opaque)", path))
        lo, hi = (float(v) for v in mesh.field_range(field))
        value = 1.5
        iso = isosurface(mesh, field, value).with_style(alpha=0.4, colour=None,
                                                        name=f"isosurface {value:g}")
        soft = pbvr.TransferFunction("viridis", "0:0,0.35:0,1:0.5")
        p2 = pbvr.sample(mesh, field, soft, repetitions=REPETITIONS, size=SIZE, threads=threads)
        path = out_dir / "surfaces-bluntfin-isosurface.png"
        save_image(path, pbvr.render(p2, soft, camera=cam, size=SIZE, threads=threads,
                                     surfaces=[iso, fin_and_floor(pbvr, mesh)]), force=True)
        made.append((f"{label}: the isosurface {field} = {value:g} (opacity 0.4, coloured by the "
                     f"colour map over {lo:.3g}..{hi:.3g}) in the volume of the higher densities, "
                     f"with the fin and the floor", path))
    return made


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--no-images", action="store_true")
    args = ap.parse_args(argv)
    pbvr = common.import_pbvr(NAME)
    warnings.simplefilter("ignore", pbvr.PbvrWarning)
    cases = meshes(pbvr)
    if not cases:
        say(f"no dataset under {DATA}; nothing measured")
        return 1
    data = {"benchmark": NAME, "date": common.utc_now(), "machine": common.machine(),
            "command": common.command(), "threads": args.threads, "repeats": args.repeats,
            "size": SIZE, "repetitions": REPETITIONS}
    data["frames"] = []
    for label, key, mesh, field, az, el in cases:
        say(f"{label}: frames")
        data["frames"].append(frame_case(pbvr, label, mesh, field, az, el, args.threads, args.repeats))
    out_dir = Path(__file__).resolve().parent / "results"
    data["images"] = [] if args.no_images else \
        [(t, common.relative(p)) for t, p in images(pbvr, cases, args.threads, out_dir)]
    got = {}
    for c in data["frames"]:
        got["bluntfin_ratio" if c["mesh"] == "Blunt Fin" else "post_ratio"] = c["ratio"]
    data["targets"] = common.evaluate_targets(TARGETS, got)
    md = markdown(data)
    json_path, md_path = common.write_results(NAME, data, md)
    say(f"wrote {common.relative(json_path)} and {common.relative(md_path)}")
    print(md)
    return 0


def markdown(d) -> str:
    f = common.fmt
    lines = [f"# Surfaces with the volume ({d['date']})", "", common.machine_markdown(d["machine"]), "",
             f"Command: `{d['command']['line']}`; {d['threads']} threads, {SIZE[0]} x {SIZE[1]}, "
             f"L_R = {REPETITIONS}, default ramp, boundary at opacity 0.3; frame = add all members "
             f"to a cleared warm renderer and read the image; medians of {d['repeats']} "
             f"interleaved runs.", ""]
    rows = []
    for c in d["frames"]:
        m = c["median_s"]
        rows.append([c["mesh"], f(c["cells"]), f(c["particles"]), f(c["boundary_triangles"]),
                     f(c["surface_pixel_steps"]), f(m["volume"] * 1e3), f(m["boundary"] * 1e3),
                     f(c["ratio"]), f(m["volume, new view"] * 1e3), f(m["boundary, new view"] * 1e3),
                     f(c["ratio_new_view"]), f(c["steps_build_s"] * 1e3), f(c["boundary_seconds"])])
    lines += [common.markdown_table(
        ["mesh", "cells", "particles", "boundary triangles", "pixel steps", "volume ms",
         "boundary ms", "ratio", "volume ms (new view)", "boundary ms (new view)",
         "ratio (new view)", "steps built in ms", "boundary made in s"], rows), ""]
    lines += ["## Targets", ""]
    rows = [[k, v["direction"] + " " + f(v["target"]), f(v["measured"]),
             "-" if v["met"] is None else "met" if v["met"] else "missed", v["what"]]
            for k, v in d["targets"].items()]
    lines += [common.markdown_table(["target", "bound", "value", "", "what"], rows), ""]
    if d["images"]:
        lines += ["## Images", ""]
        for text, path in d["images"]:
            lines += [f"- {text}: `{path}`"]
        lines += [""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
