"""``pbvr render [INPUT] -o OUT.png``: sample particles and render their ensemble average.

INPUT may also be a ``.pbvr`` particle file (``pbvr sample``): its particles are drawn as they
are, with any camera, colour map and image size; the options that apply when sampling are
refused for it.
"""

from __future__ import annotations

import json
import resource
import time
from dataclasses import replace
from pathlib import Path

from .. import api, particle_file
from ..errors import OptionError
from ..transfer import DEFAULT_COLORMAP, TransferFunction, parse_range
from . import options

#: Options that apply when sampling, refused for a .pbvr INPUT (its particles are made).
SAMPLING_ONLY = (("field", "--field"), ("opacity", "--opacity"),
                 ("opacity_unit_distance", "--opacity-unit-distance"),
                 ("repetitions", "--repetitions"), ("subpixel", "--subpixel"),
                 ("sampler", "--sampler"), ("seed", "--seed"),
                 ("particle_size", "--particle-size"), ("q", "--q"),
                 ("tetrahedra", "--tetrahedra"))
#: Their defaults where the parser's default is None (to tell a given value from none).
_SAMPLING_DEFAULTS = {"sampler": api.DEFAULT_SAMPLER, "seed": 0, "subpixel": 1}


def add_parser(sub) -> None:
    p = sub.add_parser("render", help="render a mesh to a PNG (or .npy float image)",
                       description="Sample particles from INPUT with a density derived from "
                                   "the transfer function, project them with a Z-buffer, and "
                                   "average the ensemble members. Without INPUT, renders the "
                                   "built-in NASA Blunt Fin sample. INPUT may be a .pbvr "
                                   "particle file (pbvr sample): its particles are drawn with "
                                   "the view options, --colormap, --range (colours only) and "
                                   "--size; the sampling options are refused for it.")
    options.add_input(p)
    p.add_argument("-o", "--output", default="pbvr.png", metavar="OUT",
                   help="output image: .png (8-bit) or .npy (float32 HxWx3); default pbvr.png")
    p.add_argument("--force", action="store_true",
                   help="replace OUT even if it is not an image pbvr wrote")
    p.add_argument("--export-ply", metavar="FILE.ply",
                   help="also write the particles as a binary PLY point cloud: x y z scalar "
                        "nx ny nz (float) member (int)")
    options.add_transfer(p)
    options.add_sampling(p)
    p.set_defaults(**{dest: None for dest in _SAMPLING_DEFAULTS})
    options.add_view(p)
    p.add_argument("--stats", metavar="FILE.json",
                   help="write cells, particles, particle_bytes, sampling_seconds, "
                        "render_seconds and peak_rss_bytes as JSON")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run)


def run(args) -> int:
    given = [flag for dest, flag in SAMPLING_ONLY
             if getattr(args, dest) is not None and getattr(args, dest) is not False]
    for dest, value in _SAMPLING_DEFAULTS.items():
        if getattr(args, dest) is None:
            setattr(args, dest, value)
    out = Path(args.output)
    if out.suffix.lower() not in (".png", ".npy"):
        raise OptionError(f"{out}: output must end in .png or .npy")
    if args.stats and Path(args.stats).suffix.lower() != ".json":
        raise OptionError(f"{args.stats}: --stats must name a .json file")
    if args.export_ply:
        particle_file.check_output(args.export_ply, particle_file.PLY_SUFFIX, force=args.force)
    if args.input is not None and particle_file.is_particle_file(args.input):
        if given:
            raise OptionError(f"{args.input}: {', '.join(given)} appl"
                              f"{'ies' if len(given) == 1 else 'y'} when sampling; a .pbvr "
                              f"file carries its particles (sample again with pbvr sample)")
        return _render_particle_file(args, out)
    # Check the cheap options before the expensive work.
    size = options.size(args)
    background = options.background(args)
    tf = options.transfer(args)
    kw = options.sampling_kwargs(args)
    mesh, pieces = options.load_input(args)
    camera = options.camera(args, mesh)
    particles, t_sample = options.sample_input(args, mesh, pieces, tf, kw)
    t0 = time.perf_counter()
    image = api.render(particles, tf, camera=camera, size=size, background=background,
                       shading=not args.no_shading, threads=kw["threads"])
    t_render = time.perf_counter() - t0
    options.say(args, f"rendered {size[0]}x{size[1]} in {t_render:.3f} s "
               f"({len(particles) / max(t_render, 1e-9) / 1e6:.1f} M particles/s)")
    api.save_image(out, image, force=args.force)
    options.say(args, f"wrote {out}")
    _export_ply(args, particles)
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


def _export_ply(args, particles) -> None:
    if args.export_ply:
        path = particle_file.export_ply(args.export_ply, particles, force=args.force)
        options.say(args, f"wrote {path}")


def _colours(args, particles) -> TransferFunction:
    """The colour map: --colormap, else the one the particles were sampled with."""
    if args.colormap:
        return TransferFunction(args.colormap)
    name = particles.options.get("colormap") or DEFAULT_COLORMAP
    try:
        return TransferFunction(name)
    except OptionError as e:
        raise OptionError(f"{args.input}: the colour map it was sampled with cannot be loaded "
                          f"({e}); give --colormap") from None


def _render_particle_file(args, out: Path) -> int:
    size = options.size(args)
    background = options.background(args)
    threads = options.threads(args)
    scalar_range = parse_range(args.scalar_range) if args.scalar_range else None
    t0 = time.perf_counter()
    particles = particle_file.load_particles(args.input)
    t_load = time.perf_counter() - t0
    tf = _colours(args, particles)
    if "bounds" not in particles.options and not args.camera:
        raise OptionError(f"{args.input}: the file records no bounds; give --camera")
    camera = options.camera(args, particles.options.get("bounds"))
    o = particles.options
    options.say(args, f"{args.input}: {len(particles):,} particles ({particles.nbytes / 1e6:,.1f} MB), "
               f"{particles.repetitions} member(s), field {o.get('field')} in "
               f"[{particles.scalar_range[0]:.6g}, {particles.scalar_range[1]:.6g}], sampled "
               f"with {o.get('sampler', '?')} (seed {o.get('seed', '?')}); read in "
               f"{t_load:.3f} s")
    shown = particles if scalar_range is None else \
        replace(particles, scalar_range=scalar_range)  # colours only: the density is fixed
    t0 = time.perf_counter()
    image = api.render(shown, tf, camera=camera, size=size, background=background,
                       shading=not args.no_shading, threads=threads)
    t_render = time.perf_counter() - t0
    options.say(args, f"rendered {size[0]}x{size[1]} in {t_render:.3f} s "
               f"({len(particles) / max(t_render, 1e-9) / 1e6:.1f} M particles/s)")
    api.save_image(out, image, force=args.force)
    options.say(args, f"wrote {out}")
    _export_ply(args, particles)
    if args.stats:
        stats = {
            "input": str(args.input),
            "cells": particles.stats.get("cells"),
            "particles": len(particles),
            "particle_bytes": particles.nbytes,
            "bytes_per_particle": particles.BYTES_PER_PARTICLE,
            "repetitions": particles.repetitions,
            "subpixel": o.get("subpixel", 1),
            "sampler": o.get("sampler"),
            "particle_size": o.get("particle_size", particles.sigma),
            "unit_distance": o.get("unit_distance"),
            "scalar_range": list(shown.scalar_range),
            "width": size[0],
            "height": size[1],
            "load_seconds": t_load,
            "render_seconds": t_render,
            "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        }
        try:
            Path(args.stats).write_text(json.dumps(stats, indent=2) + "\n")
        except OSError as e:
            raise OptionError(f"{args.stats}: cannot write ({e.strerror or e})") from None
    return 0
