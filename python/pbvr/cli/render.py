"""``pbvr render [INPUT] -o OUT.png``: sample particles and render their ensemble average."""

from __future__ import annotations

import json
import resource
import sys
import time
from pathlib import Path

from .. import api
from ..errors import MeshError, OptionError
from . import options


def add_parser(sub) -> None:
    p = sub.add_parser("render", help="render a mesh to a PNG (or .npy float image)",
                       description="Sample particles from INPUT with a density derived from "
                                   "the transfer function, project them with a Z-buffer, and "
                                   "average the ensemble members. Without INPUT, renders the "
                                   "built-in NASA Blunt Fin sample.")
    options.add_input(p)
    p.add_argument("-o", "--output", default="pbvr.png", metavar="OUT",
                   help="output image: .png (8-bit) or .npy (float32 HxWx3); default pbvr.png")
    p.add_argument("--force", action="store_true",
                   help="replace OUT even if it is not an image pbvr wrote")
    options.add_transfer(p)
    options.add_sampling(p)
    g = p.add_argument_group("view")
    g.add_argument("--camera", metavar="FILE.json",
                   help="VTK-style camera: position, focal_point, view_up, view_angle or "
                        "parallel_scale, parallel_projection")
    g.add_argument("--azimuth", type=float, default=0.0, metavar="DEG",
                   help="rotate the camera about the view-up axis through the focal point")
    g.add_argument("--elevation", type=float, default=0.0, metavar="DEG",
                   help="rotate the camera about the horizontal axis through the focal point")
    g.add_argument("--zoom", type=float, default=1.0,
                   help="magnify by this factor (particles keep their size; >1 gives larger "
                        "footprints)")
    g.add_argument("--background", default="0,0,0", metavar="R,G,B",
                   help="background colour, each in [0, 1] (default 0,0,0)")
    g.add_argument("--no-shading", action="store_true", help="unlit colours")
    p.add_argument("--stats", metavar="FILE.json",
                   help="write cells, particles, particle_bytes, sampling_seconds, "
                        "render_seconds and peak_rss_bytes as JSON")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run)


def _say(args, text: str) -> None:
    if not args.quiet:
        print(f"pbvr: {text}", file=sys.stderr, flush=True)


def run(args) -> int:
    out = Path(args.output)
    if out.suffix.lower() not in (".png", ".npy"):
        raise OptionError(f"{out}: output must end in .png or .npy")
    if args.stats and Path(args.stats).suffix.lower() != ".json":
        raise OptionError(f"{args.stats}: --stats must name a .json file")
    # Check the cheap options before the expensive work.
    size = options.size(args)
    background = options.background(args)
    tf = options.transfer(args)
    kw = options.sampling_kwargs(args)
    mesh = options.load_mesh(args)
    if mesh.n_cells == 0:
        raise MeshError(f"{mesh.source}: the mesh has no cells")
    camera = options.camera(args, mesh)
    counts = ", ".join(f"{name} {n:,}" for name, n in mesh.cell_type_counts().items())
    _say(args, f"{mesh.source}: {mesh.n_cells:,} cells ({counts}), {mesh.n_points:,} points")
    _say(args, f"sampling {kw['repetitions']} member(s) with {args.sampler} ...")
    t0 = time.perf_counter()
    particles = api.sample(mesh, args.field, tf, sampler=args.sampler, seed=args.seed, **kw)
    t_sample = time.perf_counter() - t0
    rate = len(particles) / t_sample / 1e6 if t_sample > 0 else 0.0
    _say(args, f"sampled {len(particles):,} particles ({particles.nbytes / 1e6:,.1f} MB, field "
               f"{particles.options['field']} in [{particles.scalar_range[0]:.6g}, "
               f"{particles.scalar_range[1]:.6g}]) in {t_sample:.3f} s ({rate:.1f} M/s)")
    t0 = time.perf_counter()
    image = api.render(particles, tf, camera=camera, size=size, background=background,
                       shading=not args.no_shading, threads=kw["threads"])
    t_render = time.perf_counter() - t0
    _say(args, f"rendered {size[0]}x{size[1]} in {t_render:.3f} s "
               f"({len(particles) / max(t_render, 1e-9) / 1e6:.1f} M particles/s)")
    api.save_image(out, image, force=args.force)
    _say(args, f"wrote {out}")
    if args.stats:
        stats = {
            "input": mesh.source,
            "cells": mesh.n_cells,
            "points": mesh.n_points,
            "particles": len(particles),
            "particle_bytes": particles.nbytes,
            "bytes_per_particle": particles.BYTES_PER_PARTICLE,
            "repetitions": particles.repetitions,
            "subpixel": args.subpixel,
            "sampler": args.sampler,
            "particle_size": particles.options["particle_size"],
            "unit_distance": particles.options["unit_distance"],
            "scalar_range": list(particles.scalar_range),
            "width": size[0],
            "height": size[1],
            "sampling_seconds": t_sample,
            "render_seconds": t_render,
            "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
            "skipped_cells": {k: particles.stats[k] for k in
                              ("degenerate_cells", "inverted_cells")},
        }
        try:
            Path(args.stats).write_text(json.dumps(stats, indent=2) + "\n")
        except OSError as e:
            raise OptionError(f"{args.stats}: cannot write ({e.strerror or e})") from None
    return 0
