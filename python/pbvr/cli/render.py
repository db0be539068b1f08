"""``pbvr render [INPUT] -o OUT.png``: sample particles and render their ensemble average.

INPUT may also be a ``.pbvr`` particle file (``pbvr sample``): its particles are drawn as they
are, with any camera, colour map and image size; the options that apply when sampling are
refused for it.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

from .. import defaults, particle_file
from ..defaults import DEFAULT_SAMPLER
from ..errors import OptionError
from ..output import save_image
from ..plan.executor import execute, execute_particles, strategy_of
from ..transfer import DEFAULT_COLORMAP, TransferFunction
from . import options, overlays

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
    options.add_annotations(p, series=True)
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
    given = _given_sampling_options(args)
    for dest, value in _SAMPLING_DEFAULTS.items():
        if getattr(args, dest) is None:
            setattr(args, dest, value)
    if comm is None:
        return _run(args, None, series, given)
    from ..errors import PbvrError

    try:
        return _run(args, comm, series, given)
    except (PbvrError, OSError) as e:
        return options.abort_ranks(comm, e)


def _run(args, comm, series: bool, given: list) -> int:
    """One render, in this process (``comm`` None) or over the ranks of ``comm``: the options
    checked, the scene built, :func:`pbvr.plan.executor.execute` run, the image, the PLY and
    the statistics written (by rank 0)."""
    rank = 0 if comm is None else comm.Get_rank()
    if series:
        from .series import render_series
        if args.time_steps is None:
            raise OptionError("--movie writes the frames of --time-steps; give --time-steps")
        return render_series(args, comm)
    if comm is None and args.state and (given or args.input is not None or
                                        _given_scene_options(args)):
        given = given + _given_scene_options(args)
        raise OptionError(f"{args.state}: a state file names the input, the sampling and the "
                          f"view; give it without INPUT and without {', '.join(given) or 'them'}")
    if args.time_label:
        raise OptionError("--time-label labels the frames of --time-steps; give --time-steps")
    out = Path(args.output)
    if out.suffix.lower() not in (".png", ".npy"):
        raise OptionError(f"{out}: output must end in .png or .npy")
    options.check_stats(args)
    if args.input is not None and particle_file.is_particle_file(args.input):
        _check_particle_file_options(args, given)
        if args.export_ply and rank == 0:
            particle_file.check_output(args.export_ply, particle_file.PLY_SUFFIX, force=args.force)
        return _render_particle_file(args, out, comm)
    if args.export_ply:
        if args.target_noise is not None:
            raise OptionError("--export-ply writes a fixed particle set; with --target-noise "
                              "the members are chosen as it goes: give --repetitions instead")
        if args.stream:
            raise OptionError("--stream draws members part by part: it does not go with "
                              "--export-ply, --target-noise or --subpixel")
        if rank == 0:
            particle_file.check_output(args.export_ply, particle_file.PLY_SUFFIX,
                                       force=args.force)
    # Check the cheap options (one scene description of them all) before the expensive work.
    t_setup = time.perf_counter()
    scene = options.scene(args)
    t_setup = time.perf_counter() - t_setup
    if comm is None:
        from ..surface_spec import check_files
        check_files(scene.surfaces)
    if scene.target_noise is not None and args.repetitions is None:
        # The cap of a noise target: the largest default rather than the usual 64.
        scene = scene.replace(repetitions=TARGET_NOISE_CAP)
    strategy = strategy_of(scene, stream=args.stream)
    if args.stream_members is not None and strategy != "stream":
        raise OptionError("--stream-members applies with --stream")
    say = (lambda text: options.say(args, text)) if rank == 0 else (lambda text: None)
    result = execute(scene, strategy=strategy, comm=comm, distribution=args.distribution,
                     group=args.stream_members, say=say,
                     make_surfaces=lambda mesh, field, colour, pieces: _surfaces(
                         args, scene, mesh, field, colour, pieces))
    if args.export_ply and comm is not None:  # each rank writes its block of members
        ply = particle_file.export_ply_parallel(args.export_ply, result.held, comm,
                                                repetitions=scene.members, force=args.force)
        say(f"wrote {ply}")
    if rank != 0:
        return 0
    image, text = _annotated(args, scene, result)
    t_png = time.perf_counter()
    save_image(out, image, force=args.force, text=text)
    t_png = time.perf_counter() - t_png
    say(f"wrote {out}")
    if comm is None:
        _export_ply(args, result.held)
    if args.stats:
        extra = {} if comm is not None else {"setup_seconds": t_setup, "png_seconds": t_png}
        _write_stats(args.stats, result.to_stats(**extra))
    return 0


def _annotated(args, scene, result) -> tuple:
    """``(image, PNG text)`` of a run on a mesh: its image with the annotations asked for,
    drawn with the plan's field, ranges and camera (the one plan of the whole mesh, under
    ``mpiexec`` too)."""
    plan = result.plan
    return overlays.decorate(args, result.image, transfer=scene.transfer, field=plan.field,
                             scalar_range=plan.scalar_range, colour_field=plan.colour_field,
                             colour_range=plan.colour_range, camera=plan.camera)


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

    rank = 0 if comm is None else comm.Get_rank()
    if rank != 0:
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
    result = execute_particles(scene, shown, tf, source=args.input, comm=comm, surfaces=surfaces,
                               load_seconds=t_load, say=lambda text: options.say(args, text))
    if rank != 0:
        return 0
    image, text = overlays.decorate(
        args, result.image, transfer=tf, field=o.get("field") or "scalar",
        scalar_range=shown.scalar_range, colour_field=o.get("colour_field"),
        colour_range=shown.colour_range if o.get("colour_field") else None,
        camera=scene.view_camera(o.get("bounds")))
    t_png = time.perf_counter()
    save_image(out, image, force=args.force, text=text)
    t_png = time.perf_counter() - t_png
    options.say(args, f"wrote {out}")
    _export_ply(args, particles)
    if args.stats:
        _write_stats(args.stats, result.to_stats(png_seconds=t_png))
    return 0
