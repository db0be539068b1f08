"""``pbvr render [INPUT] -o OUT.png``: sample particles and render their ensemble average.

INPUT may also be a ``.pbvr`` particle file (``pbvr sample``): its particles are drawn as they
are, with any camera, colour map and image size; the options that apply when sampling are
refused for it.
"""

from __future__ import annotations

import os
import resource
import time
import warnings
from dataclasses import replace
from pathlib import Path

from .. import api, defaults, particle_file
from ..defaults import DEFAULT_SAMPLER
from ..errors import OptionError, PbvrWarning
from ..output import save_image
from ..particles import ParticleSet
from ..progressive import progressive
from ..transfer import DEFAULT_COLORMAP, TransferFunction
from . import options

#: The repetition cap of --target-noise when --repetitions is not given.
TARGET_NOISE_CAP = 1024

#: Options that apply when sampling, refused for a .pbvr INPUT (its particles are made).
SAMPLING_ONLY = (("field", "--field"), ("opacity", "--opacity"),
                 ("opacity_unit_distance", "--opacity-unit-distance"),
                 ("repetitions", "--repetitions"), ("subpixel", "--subpixel"),
                 ("sampler", "--sampler"), ("seed", "--seed"),
                 ("particle_size", "--particle-size"), ("q", "--q"),
                 ("tetrahedra", "--tetrahedra"), ("target_noise", "--target-noise"),
                 ("clip_plane", "--clip-plane"), ("clip_box", "--clip-box"),
                 ("color_field", "--color-field"), ("cell_zone", "--cell-zone"),
                 ("time_step", "--time-step"))
#: Their defaults where the parser's default is None (to tell a given value from none).
_SAMPLING_DEFAULTS = {"sampler": DEFAULT_SAMPLER, "seed": 0, "subpixel": 1}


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
    options.add_surfaces(p)
    p.add_argument("--state", metavar="FILE.json",
                   help="render a viewer state (pbvr view's Save, or a scene JSON): its input, "
                        "field, transfer function, sampling, camera and size; INPUT and those "
                        "options are then not given")
    p.add_argument("--target-noise", type=float, metavar="E",
                   help="add members until the estimated standard error of the image (root "
                        "mean square over covered pixels of the per-pixel standard error of "
                        "the ensemble mean) is at most E; --repetitions caps them (default "
                        f"cap {TARGET_NOISE_CAP}); --stats reports repetitions and "
                        "noise_estimate")
    p.add_argument("--distribution", choices=("members", "gather"), default="members",
                   help="under mpiexec: members (default: particles move to the rank of their "
                        "member, films are reduced) or gather (every particle to rank 0, the "
                        "baseline)")
    p.add_argument("--stream", action="store_true",
                   help="never hold the particle set: sample the mesh piece by piece (or range "
                        "by range of cells) and draw each piece's particles at once into the "
                        "Z-buffers of a group of members, 12 bytes per pixel and member; the "
                        "same image. For particle counts beyond memory")
    p.add_argument("--stream-members", type=int, metavar="G",
                   help="members per pass over the mesh with --stream (default: as many as "
                        f"{defaults.STREAM_BUFFER_BYTES >> 20} MiB of Z-buffers hold)")
    p.add_argument("--stats", metavar="FILE.json",
                   help="write cells, particles, particle_bytes, the stage times "
                        "(setup_seconds, load_seconds, sampling_seconds, render_seconds, "
                        "png_seconds) and peak_rss_bytes as JSON")
    options.add_time_series(p)
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run)


def run(args) -> int:
    from .. import distributed

    comm = distributed.world()
    series = args.time_steps is not None or args.movie is not None
    if comm is not None:
        return _run_distributed(args, comm, series)
    given = _given_sampling_options(args)
    for dest, value in _SAMPLING_DEFAULTS.items():
        if getattr(args, dest) is None:
            setattr(args, dest, value)
    if series:
        from .series import render_series
        if args.time_steps is None:
            raise OptionError("--movie writes the frames of --time-steps; give --time-steps")
        return render_series(args)
    if args.state and (given or args.input is not None or _given_scene_options(args)):
        given = given + _given_scene_options(args)
        raise OptionError(f"{args.state}: a state file names the input, the sampling and the "
                          f"view; give it without INPUT and without {', '.join(given) or 'them'}")
    out = Path(args.output)
    if out.suffix.lower() not in (".png", ".npy"):
        raise OptionError(f"{out}: output must end in .png or .npy")
    options.check_stats(args)
    if args.export_ply:
        if args.target_noise is not None:
            raise OptionError("--export-ply writes a fixed particle set; with --target-noise "
                              "the members are chosen as it goes: give --repetitions instead")
        particle_file.check_output(args.export_ply, particle_file.PLY_SUFFIX, force=args.force)
    if args.input is not None and particle_file.is_particle_file(args.input):
        _check_particle_file_options(args, given)
        return _render_particle_file(args, out)
    # Check the cheap options (one scene description of them all) before the expensive work.
    t_setup = time.perf_counter()
    scene = options.scene(args)
    t_setup = time.perf_counter() - t_setup
    from ..surface_spec import check_files
    check_files(scene.surfaces)
    if scene.target_noise is not None and args.repetitions is None:
        # The cap of a noise target: the largest default rather than the usual 64.
        scene = scene.replace(repetitions=TARGET_NOISE_CAP)
    if args.stream:
        return _render_streamed(args, scene, out)
    if args.stream_members is not None:
        raise OptionError("--stream-members applies with --stream")
    # A noise target samples member by member: the mesh read whole, even a large single file.
    t_load = time.perf_counter()
    mesh, pieces = scene.load(chunked=scene.target_noise is None)
    t_load = time.perf_counter() - t_load
    view = scene.view_kwargs(mesh)
    noise = None
    if scene.target_noise is not None:
        if pieces is not None:
            raise OptionError(f"{args.input}: --target-noise samples member by member; it takes a "
                              f"mesh read whole, not one in pieces")
        particles, t_sample, t_render, image, noise, surfaces = _render_to_noise(args, scene, mesh,
                                                                                 view)
    else:
        plan = scene.plan(mesh)
        particles, t_sample = options.sample_input(args, scene, mesh, pieces)
        surfaces = _surfaces(args, scene, mesh, plan.field, plan.colour_field, pieces)
        t0 = time.perf_counter()
        image = api.render(particles, scene.transfer, surfaces=surfaces, **view)
        t_render = time.perf_counter() - t0
    options.say(args, f"rendered {scene.size[0]}x{scene.size[1]} in {t_render:.3f} s "
               f"({len(particles) / max(t_render, 1e-9) / 1e6:.1f} M particles/s)")
    t_png = time.perf_counter()
    save_image(out, image, force=args.force)
    t_png = time.perf_counter() - t_png
    options.say(args, f"wrote {out}")
    _export_ply(args, particles)
    if args.stats:
        stats = {
            "input": mesh.source,
            "cells": mesh.n_cells,
            "points": mesh.n_points,
            "particles": len(particles),
            "particle_bytes": particles.nbytes,
            "bytes_per_particle": _bytes_per_particle(particles),
            "repetitions": particles.repetitions,
            "subpixel": scene.subpixel,
            "sampler": scene.sampler,
            "particle_size": particles.options["particle_size"],
            "unit_distance": particles.options["unit_distance"],
            "scalar_range": list(particles.scalar_range),
            "width": scene.size[0],
            "height": scene.size[1],
            "setup_seconds": t_setup,
            "load_seconds": t_load,
            "sampling_seconds": t_sample,
            "render_seconds": t_render,
            "png_seconds": t_png,
            "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
            "skipped_cells": {k: particles.stats[k] for k in
                              ("degenerate_cells", "inverted_cells")},
        }
        if scene.target_noise is not None:
            stats.update(target_noise=scene.target_noise, noise_estimate=noise,
                         repetitions_cap=scene.members)
        else:
            stats["plan"] = plan.to_dict()
        if scene.surfaces:
            stats["surfaces"] = [{"surface": s.name, "triangles": s.n_triangles,
                                  "alpha": s.alpha} for s in surfaces]
        _write_stats(args.stats, stats)
    return 0


def _render_streamed(args, scene, out) -> int:
    """``--stream``: the image without holding the particle set (pipeline.render_streamed)."""
    from ..pipeline import PiecesSummary, render_streamed

    if args.export_ply or scene.target_noise is not None or scene.subpixel != 1:
        raise OptionError("--stream draws members part by part: it does not go with "
                          "--export-ply, --target-noise or --subpixel")
    if args.stream_members is not None and args.stream_members < 1:
        raise OptionError(f"--stream-members must be at least 1, got {args.stream_members}")
    mesh, pieces = scene.load()
    surfaces = []
    if pieces is None:  # a mesh read whole: one piece
        from ..defaults import default_field

        whole = mesh
        surfaces = _surfaces(args, scene, whole, scene.field or default_field(whole),
                             scene.colour_field)
        pieces = lambda: iter([whole])  # noqa: E731
        mesh = PiecesSummary([whole], scene.field, source=whole.source,
                             specs=(scene.colour_field,))
    elif scene.surfaces:
        surfaces = _surfaces(args, scene, mesh, scene.field or mesh.field, scene.colour_field,
                             pieces=pieces)
    counts = ", ".join(f"{name} {n:,}" for name, n in mesh.cell_type_counts().items())
    options.say(args, f"{mesh.source}: {mesh.n_cells:,} cells ({counts}), {mesh.n_points:,} "
                      f"points; streamed rendering of {scene.members} member(s)")
    view = scene.view_kwargs(mesh)
    kw = scene.sampling_kwargs(clip_colour=True)
    for k in ("subpixel", "size", "threads"):
        kw.pop(k)
    image, info = render_streamed(pieces, scene.field, scene.transfer, summary=mesh,
                                  group=args.stream_members, surfaces=surfaces,
                                  progress=lambda text: options.say(args, text), **kw, **view)
    options.say(args, f"{info['particles']:,} particles in {info['passes']} pass(es) of "
                      f"{info['group']} member(s): sampling {info['sampling_seconds']:.2f} s, "
                      f"drawing {info['render_seconds']:.2f} s")
    save_image(out, image, force=args.force)
    options.say(args, f"wrote {out}")
    if args.stats:
        _write_stats(args.stats, {
            "input": mesh.source, "cells": mesh.n_cells, "points": mesh.n_points,
            "particles": info["particles"], "repetitions": scene.members, "stream": True,
            "passes": info["passes"], "group": info["group"],
            "buffer_bytes": info["buffer_bytes"], "largest_part_bytes": info["largest_part_bytes"],
            "sampler": scene.sampler, "particle_size": info["particle_size"],
            "unit_distance": info["unit_distance"], "scalar_range": list(info["scalar_range"]),
            "width": scene.size[0], "height": scene.size[1],
            "sampling_seconds": info["sampling_seconds"], "render_seconds": info["render_seconds"],
            "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
            "skipped_cells": {k: info["stats"].get(k, 0) for k in
                              ("degenerate_cells", "inverted_cells")}})
    return 0


def _render_to_noise(args, scene, mesh, view):
    """Members added batch by batch until the noise estimate reaches --target-noise (capped
    at --repetitions): ``(summary of the particles drawn, sampling s, render s, image,
    estimate, surfaces)``."""
    options.say(args, f"{mesh.source}: {mesh.n_cells:,} cells, {mesh.n_points:,} points; "
               f"adding members until the noise estimate is at most {scene.target_noise:g} "
               f"(at most {scene.members})")
    kw = scene.sampling_kwargs(clip_colour=True)
    for k in ("repetitions", "size", "projection", "threads"):
        kw.pop(k)
    from ..defaults import default_field

    surfaces = _surfaces(args, scene, mesh, scene.field or default_field(mesh), scene.colour_field)
    last = None
    for last in progressive(mesh, scene.field, scene.transfer, repetitions=scene.members,
                            target_noise=scene.target_noise, projection=scene.projection,
                            surfaces=surfaces, **view, **kw):
        estimate = "-" if last.noise_estimate is None else f"{last.noise_estimate:.5f}"
        options.say(args, f"  {last.members} member(s), {last.particles:,} particles: noise "
                   f"estimate {estimate} ({last.seconds:.2f} s)")
    if last.noise_estimate is None or last.noise_estimate > scene.target_noise:
        warnings.warn(f"the noise target {scene.target_noise:g} was not reached with "
                      f"{last.members} members (estimate {last.noise_estimate}); raise "
                      f"--repetitions", PbvrWarning, stacklevel=2)
    drawn = _Drawn(last)
    return drawn, last.sampling_seconds, last.render_seconds, last.image, last.noise_estimate, \
        surfaces


class _Drawn:
    """What the stats report of the particles a progressive run drew (it keeps none)."""
    BYTES_PER_PARTICLE = ParticleSet.BYTES_PER_PARTICLE

    def __init__(self, frame):
        self._n = frame.particles
        self.repetitions = frame.members
        self.options = frame.options
        self.scalar_range = frame.options["scalar_range"]
        self.stats = frame.sampling_stats
        self.nbytes = self._n * self.BYTES_PER_PARTICLE

    def __len__(self) -> int:
        return self._n


def _surfaces(args, scene, mesh, field, colour_field=None, pieces=None) -> list:
    """The scene's surfaces for ``mesh`` (None: a particle file; with ``pieces``, a mesh in
    pieces), isosurfaces of ``field``, printing what they are."""
    if not scene.surfaces:
        return []
    t0 = time.perf_counter()
    surfaces = scene.surface_objects(mesh, field, colour_field, getattr(scene, "clip", None),
                                     pieces_of=pieces)
    for s in surfaces:
        options.say(args, f"surface {s.name}: {s.n_triangles:,} triangles, opacity {s.alpha:g}")
    options.say(args, f"surfaces made in {time.perf_counter() - t0:.3f} s")
    return surfaces


def _bytes_per_particle(particles) -> int:
    """20 bytes, 24 with the colour values of a colour field (docs/CONVENTIONS.md item 9)."""
    coloured = getattr(particles, "colour_scalars", None) is not None
    return particles.BYTES_PER_PARTICLE + (4 if coloured else 0)


def _write_stats(path, stats: dict) -> None:
    from ..output import write_stats

    write_stats(path, stats)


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


#: The options besides the sampling ones that a state file replaces, with their parser
#: defaults (None: absent unless given).
_SCENE_OPTIONS = (("colormap", "--colormap", None), ("scalar_range", "--range", None),
                  ("camera", "--camera", None), ("azimuth", "--azimuth", 0.0),
                  ("elevation", "--elevation", 0.0), ("zoom", "--zoom", 1.0),
                  ("size", "--size", "512x512"), ("projection", "--projection", "perspective"),
                  ("background", "--background", "0,0,0"), ("no_shading", "--no-shading", False),
                  ("surface", "--surface", None), ("isosurface", "--isosurface", None),
                  ("color_range", "--color-range", None), ("chunk_cells", "--chunk-cells", None))


def _given_scene_options(args) -> list:
    """The options of :data:`_SCENE_OPTIONS` given on the command line."""
    return [flag for dest, flag, default in _SCENE_OPTIONS if getattr(args, dest, default) != default]


def _given_sampling_options(args) -> list:
    """The sampling options given on the command line (before their defaults are set)."""
    return [flag for dest, flag in SAMPLING_ONLY
            if getattr(args, dest) is not None and getattr(args, dest) is not False]


def _check_particle_file_options(args, given: list) -> None:
    """Refuse what applies only when sampling a mesh, for a ``.pbvr`` input."""
    if given:
        raise OptionError(f"{args.input}: {', '.join(given)} appl"
                          f"{'ies' if len(given) == 1 else 'y'} when sampling; a .pbvr "
                          f"file carries its particles (sample again with pbvr sample)")
    if args.stream or args.stream_members is not None or args.chunk_cells is not None:
        raise OptionError(f"{args.input}: --stream, --stream-members and --chunk-cells "
                          f"apply when sampling a mesh; a .pbvr file is drawn whole")


def _render_particle_file(args, out: Path, comm=None) -> int:
    """A ``.pbvr`` file drawn (under ``mpiexec``, ``comm``: each rank its block of members)."""
    from argparse import Namespace

    if comm is not None and comm.Get_rank() != 0:
        args = Namespace(**{**vars(args), "quiet": True})  # rank 0 speaks

    from ..surface_spec import check_files

    # --color-range maps the file's colour values (below), not a colour field sampled here.
    scene = options.scene(Namespace(**{**vars(args), "color_range": None}))
    check_files(scene.surfaces)
    t0 = time.perf_counter()
    particles = particle_file.load_particles(args.input)
    t_load = time.perf_counter() - t0
    tf = _colours(args, particles)
    if "bounds" not in particles.options and scene.camera is None:
        raise OptionError(f"{args.input}: the file records no bounds; give --camera")
    view = scene.view_kwargs(particles.options.get("bounds"))
    o = particles.options
    options.say(args, f"{args.input}: {len(particles):,} particles ({particles.nbytes / 1e6:,.1f} MB), "
               f"{particles.repetitions} member(s), field {o.get('field')} in "
               f"[{particles.scalar_range[0]:.6g}, {particles.scalar_range[1]:.6g}], sampled "
               f"with {o.get('sampler', '?')} (seed {o.get('seed', '?')}); read in "
               f"{t_load:.3f} s")
    shown = particles if scene.scalar_range is None else \
        replace(particles, scalar_range=scene.scalar_range)  # colours only: the density is fixed
    if args.color_range:
        if particles.colour_scalars is None:
            raise OptionError(f"{args.input}: --color-range maps colour values; the file has "
                              f"none (sample with --color-field)")
        from ..transfer import parse_range
        shown = replace(shown, colour_range=parse_range(args.color_range))
    surfaces = _surfaces(args, scene, None, particles.options.get("field"),
                         particles.options.get("colour_field"))
    t0 = time.perf_counter()
    if comm is None:
        image = api.render(shown, tf, surfaces=surfaces, **view)
    else:
        image = _render_members_over_ranks(shown, tf, surfaces, view, comm)
        if comm.Get_rank() != 0:
            return 0
    t_render = time.perf_counter() - t0
    options.say(args, f"rendered {scene.size[0]}x{scene.size[1]} in {t_render:.3f} s "
               f"({len(particles) / max(t_render, 1e-9) / 1e6:.1f} M particles/s)")
    t_png = time.perf_counter()
    save_image(out, image, force=args.force)
    t_png = time.perf_counter() - t_png
    options.say(args, f"wrote {out}")
    _export_ply(args, particles)
    if args.stats:
        _write_stats(args.stats, {
            "input": str(args.input),
            "cells": particles.stats.get("cells"),
            "particles": len(particles),
            "particle_bytes": particles.nbytes,
            "bytes_per_particle": _bytes_per_particle(particles),
            "repetitions": particles.repetitions,
            "subpixel": o.get("subpixel", 1),
            "sampler": o.get("sampler"),
            "particle_size": o.get("particle_size", particles.sigma),
            "unit_distance": o.get("unit_distance"),
            "scalar_range": list(shown.scalar_range),
            "width": scene.size[0],
            "height": scene.size[1],
            "load_seconds": t_load,
            "render_seconds": t_render,
            "png_seconds": t_png,
            "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        })
    return 0


def _render_members_over_ranks(particles, tf, surfaces, view, comm):
    """A particle file under ``mpiexec``: rank ``r`` draws its block of the file's members
    (:func:`pbvr.distributed.member_range`; the file is memory-mapped, so a rank reads only
    the pages of its members), the films are summed on rank 0: its image (None elsewhere),
    the single process's bits."""
    from .. import distributed
    from ..renderer import Renderer

    rank, size = comm.Get_rank(), comm.Get_size()
    view = {**view, "threads": view.get("threads") or max(1, (os.cpu_count() or 1) // size)}
    block = distributed.member_range(particles.repetitions, rank, size)
    first = particles.first_member
    r = Renderer(tf, surfaces=surfaces, **view)
    r.prepare(particles)
    if len(block):
        r.add(particles, range(first + block.start, first + block.stop))
    distributed.reduce_films(r, comm, r)
    return r.image() if rank == 0 else None


def distributed_sampling(kw: dict) -> dict:
    """The sampling keywords of :func:`pbvr.distributed.render`: those of :func:`pbvr.sample`
    but the size, projection and threads, which it takes with the view."""
    return {k: v for k, v in kw.items() if k not in ("size", "projection", "threads")}


def _run_distributed(args, comm, series: bool = False) -> int:
    """`mpiexec -n N pbvr render ...`: every rank samples its share of the cells, the
    particles move to the rank of their member, the films are reduced to rank 0, which writes
    the image (pbvr.distributed); with ``series`` (--time-steps, --movie) so for each step.
    An error on any rank ends every rank."""

    from .. import distributed
    from ..errors import PbvrError

    rank, size = comm.Get_rank(), comm.Get_size()
    try:
        given = _given_sampling_options(args)
        for dest, value in _SAMPLING_DEFAULTS.items():
            if getattr(args, dest) is None:
                setattr(args, dest, value)
        if series:
            from .series import render_series
            if args.time_steps is None:
                raise OptionError("--movie writes the frames of --time-steps; give --time-steps")
            return render_series(args, comm)
        out = Path(args.output)
        if out.suffix.lower() not in (".png", ".npy"):
            raise OptionError(f"{out}: output must end in .png or .npy")
        options.check_stats(args)
        if args.input is not None and particle_file.is_particle_file(args.input):
            _check_particle_file_options(args, given)
            return _render_particle_file(args, out, comm)
        if args.export_ply:
            if args.target_noise is not None:
                raise OptionError("--export-ply writes a fixed particle set; with --target-noise "
                                  "the members are chosen as it goes: give --repetitions instead")
            if rank == 0:
                particle_file.check_output(args.export_ply, particle_file.PLY_SUFFIX,
                                           force=args.force)
        scene = options.scene(args)
        if scene.threads == 0:
            scene = scene.replace(threads=max(1, (os.cpu_count() or 1) // size))
        t0 = time.perf_counter()
        parts, source = distributed.scene_parts(scene, comm)
        t_read = time.perf_counter() - t0
        if rank == 0:
            options.say(args, f"{source}: {size} ranks, {args.distribution} distribution")
        if args.stream:
            return _render_distributed_streamed(args, scene, parts, source, comm, out)
        if args.stream_members is not None:
            raise OptionError("--stream-members applies with --stream")
        if scene.target_noise is not None:
            return _render_distributed_to_noise(args, scene, parts, source, comm, out, t_read)
        kw = distributed_sampling(scene.sampling_kwargs(clip_colour=True))
        bounds = distributed.global_bounds(parts, comm)
        view = scene.view_kwargs(bounds)
        result = distributed.render(parts, scene.field, scene.transfer, comm=comm,
                                    distribution=args.distribution, projection=scene.projection,
                                    surfaces=scene.surfaces, **view, **kw)
        result["seconds"]["read"] = t_read
        stats = comm.gather({k: result[k] for k in ("particles", "drawn_particles", "sent_bytes",
                                                    "film_bytes", "seconds")}, root=0)
        if args.export_ply:  # each rank writes its block of members
            ply = particle_file.export_ply_parallel(args.export_ply, result["held"], comm,
                                                    repetitions=scene.members, force=args.force)
            if rank == 0:
                options.say(args, f"wrote {ply}")
        if rank == 0:
            save_image(out, result["image"], force=args.force)
            options.say(args, f"wrote {out}")
            if args.stats:
                _write_stats(args.stats, {
                    "input": source, "ranks": size, "distribution": args.distribution,
                    "particles": sum(s["particles"] for s in stats),
                    "repetitions": scene.members, "width": scene.size[0],
                    "height": scene.size[1], "field": result["field"],
                    "particle_size": result["particle_size"], "per_rank": stats,
                    "surfaces": [{"surface": sf.name, "triangles": sf.n_triangles,
                                  "alpha": sf.alpha} for sf in result["surfaces"]],
                    "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024})
        return 0
    except (PbvrError, OSError) as e:
        return options.abort_ranks(comm, e)


def _render_distributed_to_noise(args, scene, parts, source, comm, out, t_read) -> int:
    """`mpiexec ... pbvr render --target-noise E`: members added batch by batch over the ranks
    until rank 0's estimate of the reduced film reaches E (distributed.render_to_noise)."""
    from .. import distributed

    rank = comm.Get_rank()
    if args.repetitions is None:
        scene = scene.replace(repetitions=TARGET_NOISE_CAP)
    bounds = distributed.global_bounds(parts, comm)
    if rank == 0:
        options.say(args, f"{source}: adding members until the noise estimate is at most "
                          f"{scene.target_noise:g} (at most {scene.members})")

    def said(members, particles, estimate):
        shown = "-" if estimate is None else f"{estimate:.5f}"
        options.say(args, f"  {members} member(s), {particles:,} particles: noise estimate "
                          f"{shown}")

    result = distributed.render_to_noise(scene, parts, comm, bounds, on_frame=said)
    if rank != 0:
        return 0
    estimate = result["noise_estimate"]
    if estimate is None or estimate > scene.target_noise:
        warnings.warn(f"the noise target {scene.target_noise:g} was not reached with "
                      f"{result['members']} members (estimate {estimate}); raise "
                      f"--repetitions", PbvrWarning, stacklevel=2)
    save_image(out, result["image"], force=args.force)
    options.say(args, f"wrote {out}")
    if args.stats:
        _write_stats(args.stats, {
            "input": source, "ranks": comm.Get_size(), "particles": result["particles"],
            "repetitions": result["members"], "repetitions_cap": scene.members,
            "target_noise": scene.target_noise, "noise_estimate": estimate,
            "width": scene.size[0], "height": scene.size[1], "read_seconds": t_read,
            "sampling_seconds": result["seconds"]["sample"],
            "render_seconds": result["seconds"]["render"],
            "surfaces": [{"surface": sf.name, "triangles": sf.n_triangles, "alpha": sf.alpha}
                         for sf in result["surfaces"]],
            "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024})
    return 0


def _render_distributed_streamed(args, scene, parts, source, comm, out) -> int:
    """`mpiexec ... pbvr render --stream`: no rank holds particles; each group's Z-buffers
    are reduced to rank 0 by the nearest entry (distributed.render_streamed)."""
    from .. import distributed

    if args.export_ply or scene.target_noise is not None or scene.subpixel != 1:
        raise OptionError("--stream draws members part by part: it does not go with "
                          "--export-ply, --target-noise or --subpixel")
    if args.stream_members is not None and args.stream_members < 1:
        raise OptionError(f"--stream-members must be at least 1, got {args.stream_members}")
    rank = comm.Get_rank()
    bounds = distributed.global_bounds(parts, comm)
    result = distributed.render_streamed(scene, parts, comm, bounds, group=args.stream_members,
                                         progress=lambda text: options.say(args, text))
    if rank != 0:
        return 0
    s = result["seconds"]
    options.say(args, f"{result['particles']:,} particles in {result['passes']} pass(es) of "
                      f"{result['group']} member(s): sampling {s['sample']:.2f} s, drawing "
                      f"{s['draw']:.2f} s, reducing {s['reduce']:.2f} s (rank 0)")
    save_image(out, result["image"], force=args.force)
    options.say(args, f"wrote {out}")
    if args.stats:
        _write_stats(args.stats, {
            "input": source, "ranks": comm.Get_size(), "particles": result["particles"],
            "repetitions": scene.members, "stream": True, "passes": result["passes"],
            "group": result["group"], "buffer_bytes": result["buffer_bytes"],
            "width": scene.size[0], "height": scene.size[1],
            "sampling_seconds": s["sample"], "render_seconds": s["draw"],
            "reduce_seconds": s["reduce"],
            "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024})
    return 0
