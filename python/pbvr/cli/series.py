"""``pbvr render INPUT --time-steps all|A:B[:S] -o DIR/ [--movie OUT.gif]``: one image per time
step of an input with steps (Exodus II, ``.pvd``, CGNS, OpenFOAM), all with one camera, one
scalar range, one particle size and one opacity unit distance, so that the frames compare.

A first pass reads every chosen step (one at a time) for the bounds of their union (hence the
default camera, particle size and unit distance) and the range of the field over all of them
(the field: ``--field``, else the default field of the first step). The second pass reads,
samples and renders each step with those values and writes ``DIR/step_NNNN.png`` (``NNNN`` the
step's index in the input); ``--movie OUT.gif|OUT.mp4`` also writes the frames as a movie:
an animated GIF (Pillow) or an H.264 MP4 (the ffmpeg that the imageio-ffmpeg package ships;
``--fps``, default 10).
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path

import numpy as np

from ..errors import OptionError

#: The name of a step's image in the output directory.
FRAME_NAME = "step_{:04d}.png"
#: The comment pbvr writes into its GIF files (how it knows it may replace them).
GIF_COMMENT = b"pbvr"
#: The comment pbvr writes into its MP4 files' metadata (how it knows it may replace them).
MP4_COMMENT = "pbvr-movie"


def parse_steps(spec: str, n: int) -> list:
    """The step indices ``spec`` names among ``n`` steps: ``all``, or ``A:B[:S]`` (steps A,
    A+S, ... up to B, B included; A and B may be negative, counted from the end; A defaults
    to 0, B to the last, S to 1)."""
    spec = str(spec).strip()
    if spec == "all":
        return list(range(n))
    m = re.fullmatch(r"(-?\d*):(-?\d*)(?::(\d+))?", spec)
    if not m:
        raise OptionError(f"bad --time-steps {spec!r}: use all or A:B[:S] (steps A to B, every "
                          f"S-th)")
    a, b, s = m.groups()
    step = int(s) if s else 1
    if step < 1:
        raise OptionError(f"bad --time-steps {spec!r}: the stride S must be at least 1")
    first = int(a) if a else 0
    last = int(b) if b else n - 1
    for v in (first, last):
        if not -n <= v < n:
            raise OptionError(f"--time-steps {spec!r}: step {v} out of range; the input has "
                              f"{n} (0..{n - 1}, or negative from the end)")
    first, last = first % n, last % n
    if last < first:
        raise OptionError(f"--time-steps {spec!r}: the last step {last} comes before the "
                          f"first {first}")
    return list(range(first, last + 1, step))


def _gif_written_by_pbvr(path: Path) -> bool:
    from PIL import Image
    try:
        with Image.open(path) as im:
            return im.format == "GIF" and im.info.get("comment") == GIF_COMMENT
    except (OSError, ValueError):
        return False


def _mp4_written_by_pbvr(path: Path) -> bool:
    """Whether the MP4's metadata holds pbvr's comment (ffmpeg writes it in the moov box,
    at the end of the file)."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(1 << 16)
            f.seek(max(0, size - (1 << 20)))
            tail = f.read()
    except OSError:
        return False
    mark = MP4_COMMENT.encode()
    return head[4:8] == b"ftyp" and (mark in tail or mark in head)


def _movie_written_by_pbvr(path: Path) -> bool:
    return _mp4_written_by_pbvr(path) if path.suffix.lower() == ".mp4" else _gif_written_by_pbvr(path)


def _outputs(args):
    """``(frames directory or None, movie path or None)``, checked before any work."""
    from ..output import check_output

    movie = None
    if args.movie:
        movie = check_output(args.movie, (".gif", ".mp4"), _movie_written_by_pbvr,
                             what="--movie", force=args.force)
        if movie.suffix.lower() == ".mp4":
            _ffmpeg()  # a missing encoder is said before any work
    out = str(args.output)
    directory = None
    if out.endswith(("/", "\\")) or Path(out).is_dir():
        directory = Path(out)
        if directory.exists() and not directory.is_dir():
            raise OptionError(f"{out}: not a directory")
        if not directory.exists() and not directory.parent.is_dir():
            raise OptionError(f"{out}: directory {directory.parent} does not exist")
    elif movie is None or out != "pbvr.png":
        raise OptionError(f"{out}: with --time-steps, -o names the directory of the frames "
                          f"(end it with '/'); --movie OUT alone writes only the movie")
    return directory, movie


class _Steps:
    """The steps of one process: each read whole, sampled and rendered here."""

    rank = 0

    def __init__(self, scene):
        self.scene = scene

    def extent(self, k: int, specs):
        """The :class:`~pbvr.plan.Extent` of step ``k`` (with the ranges of ``specs``)."""
        from ..plan import Extent

        mesh = self.scene.replace(time_step=k).load_mesh()
        return Extent.of_mesh(mesh, specs)

    def frame(self, k: int, field, kw: dict, view: dict):
        """``(image, cells, particles, sampling seconds, render seconds)`` of step ``k``."""
        from .. import api

        scene = self.scene
        t1 = time.perf_counter()
        mesh = scene.replace(time_step=k).load_mesh()
        particles = api.sample(mesh, field, scene.transfer, **kw)
        # The step's own surfaces (its boundary, its isosurfaces).
        surfaces = scene.surface_objects(mesh, field, scene.colour_field, scene.clip)
        t2 = time.perf_counter()
        image = api.render(particles, scene.transfer, surfaces=surfaces, **view)
        return image, mesh.n_cells, len(particles), t2 - t1, time.perf_counter() - t2


class _DistributedSteps:
    """The steps under ``mpiexec``: each rank reads its share of each step's cells
    (``distributed.scene_parts``), the extents are allreduced, each frame is
    ``distributed.render`` (the image on rank 0, None elsewhere)."""

    def __init__(self, scene, comm, distribution: str):
        self.scene, self.comm, self.distribution = scene, comm, distribution
        self.rank = comm.Get_rank()

    def extent(self, k: int, specs):
        """The extent of step ``k`` over every rank's share of its cells."""
        from .. import distributed

        parts, _ = distributed.scene_parts(self.scene.replace(time_step=k), self.comm)
        return distributed.extent_of_parts(parts, self.comm, specs)

    def frame(self, k: int, field, kw: dict, view: dict):
        from .. import distributed

        scene = self.scene
        parts, _ = distributed.scene_parts(scene.replace(time_step=k), self.comm)
        from ..plan.executor import distributed_sampling

        result = distributed.render(parts, field, scene.transfer, comm=self.comm,
                                    distribution=self.distribution, projection=scene.projection,
                                    surfaces=scene.surfaces, **view, **distributed_sampling(kw))
        cells = self.comm.allreduce(sum(p.n_cells for p in parts))
        particles = self.comm.allreduce(result["particles"])
        seconds = result["seconds"]
        return (result["image"], cells, particles, seconds.get("sample", 0.0),
                seconds.get("frame", 0.0))


def render_series(args, comm=None) -> int:
    """The frames of ``args.time_steps`` (and the movie); under ``mpiexec`` (``comm``) every
    rank holds its share of each step's cells and rank 0 writes the frames."""
    from .. import io
    from .. import plan
    from ..defaults import parameters
    from ..plan import Extent
    from ..output import save_image, to_uint8
    from . import options
    from .overlays import decorate

    if args.input is None:
        raise OptionError("--time-steps needs an INPUT with time steps (Exodus II, .pvd, CGNS, "
                          "OpenFOAM)")
    if args.time_step is not None:
        raise OptionError("--time-step picks one step, --time-steps several: give one of them")
    for flag, given in (("--state", args.state), ("--stream", args.stream),
                        ("--target-noise", args.target_noise is not None),
                        ("--export-ply", args.export_ply)):
        if given:
            raise OptionError(f"--time-steps renders each step on its own; it does not go with "
                              f"{flag}")
    if args.fps is not None and not 0 < args.fps <= 100:
        raise OptionError(f"--fps must be in (0, 100], got {args.fps:g}")
    options.check_stats(args)
    directory, movie = _outputs(args)
    path = Path(args.input)
    if not io.takes_time_step(path):
        raise OptionError(f"{path}: --time-steps applies to inputs with time steps (Exodus II, "
                          f".pvd, CGNS, OpenFOAM)")
    times = io.time_steps(path)
    if not times:
        raise OptionError(f"{path}: the input stores no time steps")
    steps = parse_steps(args.time_steps, len(times))
    if directory is not None:
        from ..output import image_written_by_pbvr, check_output

        # Every frame's file follows the output rule before any step is read (a user's
        # DIR/step_0003.png stops the run now, not after three steps).
        for k in steps:
            if (directory / FRAME_NAME.format(k)).exists():
                check_output(directory / FRAME_NAME.format(k), (".png",), image_written_by_pbvr,
                             what="a frame", force=args.force)
    scene = options.scene(args)
    if comm is None:
        source = _Steps(scene)
    else:
        if scene.threads == 0:
            scene = scene.replace(threads=max(1, (os.cpu_count() or 1) // comm.Get_size()))
        source = _DistributedSteps(scene, comm, args.distribution)
    lead = source.rank == 0  # the process that speaks and writes

    def say(text):
        if lead:
            options.say(args, text)

    # Pass 1: the extent of every step, merged: bounds, the default field and the ranges
    # over all of them (one plan for every frame).
    t0 = time.perf_counter()
    specs = (scene.field, scene.colour_field)
    extent = Extent()
    for k in steps:
        step = source.extent(k, specs)
        if step.n_cells == 0:
            raise OptionError(f"{path}: time step {k} has no cells")
        extent = extent.merge(step)
    extent = extent.with_source(f"{path} over the steps")
    field = scene.field
    if field is None:
        field, why, _ = extent.choose_field(passed_over=False)
        if field is None:
            raise OptionError(f"{path}: nothing to render: {why}")
        say(f"field {field} ({why}; choose with --field)")
    lo, hi = extent.bounds()
    scalar_range = plan.scalar_range(extent, field, scene.scalar_range,
                                     named=scene.field is not None)
    sigma, dt, _ = parameters((lo, hi), scene.particle_size, scene.unit_distance, scene.size,
                              scene.projection, scene.subpixel)
    view = scene.view_kwargs((lo, hi))
    say(f"{path}: {len(steps)} of {len(times)} time step(s); field {field} in "
        f"[{scalar_range[0]:.6g}, {scalar_range[1]:.6g}] and one camera over all "
        f"({time.perf_counter() - t0:.2f} s)" +
        (f"; {comm.Get_size()} ranks, {args.distribution} distribution" if comm is not None else ""))

    # Pass 2: each step with the same values (a colour field over one range as well).
    kw = scene.sampling_kwargs(clip_colour=True)
    kw.update(scalar_range=scalar_range, particle_size=sigma, unit_distance=dt)
    if scene.colour_field is not None:
        kw["colour_range"] = plan.colour_range(extent, scene.colour_field, scene.colour_range)
    if directory is not None and lead:
        directory.mkdir(exist_ok=True)
    frames, per_step = [], []
    for n, k in enumerate(steps):
        image, cells, particles, t_sample, t_render = source.frame(k, field, kw, view)
        if not lead:
            continue
        image, text = decorate(args, image, transfer=scene.transfer, field=field,
                               scalar_range=scalar_range, camera=view["camera"],
                               colour_field=scene.colour_field,
                               colour_range=kw.get("colour_range"), time=float(times[k]))
        written = None
        if directory is not None:
            written = save_image(directory / FRAME_NAME.format(k), image, force=args.force,
                                 text=text)
        if movie is not None:
            frames.append(to_uint8(image))
        per_step.append({"step": k, "time": float(times[k]), "cells": cells,
                         "particles": particles, "sampling_seconds": t_sample,
                         "render_seconds": t_render, "image": str(written) if written else None})
        say(f"step {k} (t = {times[k]:.6g}, {n + 1}/{len(steps)}): {particles:,} particles, "
            f"{t_sample + t_render:.2f} s" + (f" -> {written}" if written else ""))
    if not lead:
        return 0
    if movie is not None:
        if movie.suffix.lower() == ".mp4":
            _write_mp4(movie, frames, args.fps or 10.0)
        else:
            _write_gif(movie, frames, args.fps or 10.0)
        say(f"wrote {movie} ({len(frames)} frames)")
    if args.stats:
        from ..output import write_stats

        write_stats(args.stats, {
                "input": str(path), "field": field, "scalar_range": list(scalar_range),
                "particle_size": sigma, "unit_distance": dt,
                "bounds": [lo.tolist(), hi.tolist()], "width": scene.size[0],
                "height": scene.size[1], "repetitions": scene.members, "steps": per_step,
                **({"ranks": comm.Get_size(), "distribution": args.distribution}
                   if comm is not None else {})})
    return 0


def _write_gif(path: Path, frames: list, fps: float) -> None:
    from PIL import Image

    images = [Image.fromarray(f, "RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT)
              for f in frames]
    from ..atomic import replacing

    with replacing(path) as tmp:  # beside the target, renamed into place
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], loop=0,
                       duration=max(int(round(1000.0 / fps)), 10), comment=GIF_COMMENT)


def _ffmpeg():
    """The ``imageio_ffmpeg`` module (its ffmpeg binary), or a one-line error saying how to get
    it."""
    try:
        import imageio_ffmpeg
        imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError) as e:
        raise OptionError(f"--movie OUT.mp4 needs ffmpeg: pip install imageio-ffmpeg "
                          f"(or write a .gif); {e}") from None
    return imageio_ffmpeg


def _write_mp4(path: Path, frames: list, fps: float) -> None:
    """H.264 (yuv420p, which players expect) at ``fps``; an odd width or height is padded by
    one pixel (the edge repeated: yuv420p needs even sizes)."""
    ffmpeg = _ffmpeg()
    h, w = frames[0].shape[:2]
    ph, pw = h + h % 2, w + w % 2
    from ..atomic import replacing

    with replacing(path) as tmp:  # beside the target, renamed into place
        try:
            # (the temporary's name does not end in .mp4: the container is named)
            writer = ffmpeg.write_frames(str(tmp), (pw, ph), fps=float(fps), codec="libx264",
                                         quality=8, macro_block_size=2, pix_fmt_out="yuv420p",
                                         output_params=["-metadata", f"comment={MP4_COMMENT}",
                                                        "-f", "mp4"],
                                         ffmpeg_log_level="error")
            writer.send(None)
            for f in frames:
                if (ph, pw) != (h, w):
                    f = np.pad(f, ((0, ph - h), (0, pw - w), (0, 0)), mode="edge")
                writer.send(np.ascontiguousarray(f))
            writer.close()
        except (OSError, RuntimeError) as e:
            raise OptionError(f"{path}: cannot write the movie ({e})") from None
