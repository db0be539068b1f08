"""The executor: one entry point that runs a scene's plan and returns one :class:`RunResult`.

:func:`execute` loads what the scene names (a mesh held whole, a mesh in pieces or read in
ranges of cells, or under MPI each rank's share of the cells), resolves the plan once
(:meth:`pbvr.scene.Scene.plan`) and runs it with one of four strategies:

- ``"members"``: every member sampled, then drawn (:func:`pbvr.sample` or
  :func:`pbvr.pipeline.sample_pieces`, then :func:`pbvr.render`; under MPI
  :func:`pbvr.distributed.render`, members moved to their ranks and films reduced);
- ``"noise"``: members added batch by batch until the noise estimate reaches the scene's target
  (:func:`pbvr.progressive`; :func:`pbvr.distributed.render_to_noise`);
- ``"stream"``: no particle set held: each piece's particles drawn at once into the Z-buffers of
  a group of members (:func:`pbvr.pipeline.render_streamed`;
  :func:`pbvr.distributed.render_streamed`);
- a particle file's set drawn as it is (:func:`execute_particles`).

The strategies are the modules that implement them; the front ends (``pbvr render``, its time
series, ``mpiexec pbvr render``) call this module and hold no loop of their own. The result is
one typed record whose :meth:`RunResult.to_stats` is the ``--stats`` JSON of every path.
"""

from __future__ import annotations

import os
import resource
import time
import warnings
from dataclasses import dataclass, fields
from dataclasses import field as dataclass_field

from .. import api
from ..errors import OptionError, PbvrWarning
from ..particles import ParticleSet
from . import inputs
from .resolve import resolve

STRATEGIES = ("members", "noise", "stream")


@dataclass
class RunResult:
    """What a run made and what it cost. ``image`` is None on the ranks other than 0;
    ``held`` the particles this process holds afterwards (None where none are kept: a noise
    target or a streamed run). Fields left None are not recorded by :meth:`to_stats`."""

    image: object
    input: str
    strategy: str
    particles: int
    repetitions: int
    width: int
    height: int
    cells: int | None = None
    points: int | None = None
    particle_bytes: int | None = None
    bytes_per_particle: int | None = None
    subpixel: int | None = None
    sampler: str | None = None
    field: str | None = None
    particle_size: float | None = None
    unit_distance: float | None = None
    scalar_range: tuple | None = None
    repetitions_cap: int | None = None
    target_noise: float | None = None
    noise_estimate: float | None = None
    passes: int | None = None
    group: int | None = None
    buffer_bytes: int | None = None
    largest_part_bytes: int | None = None
    ranks: int | None = None
    distribution: str | None = None
    per_rank: list | None = None
    skipped_cells: dict | None = None
    surfaces: list = dataclass_field(default_factory=list)
    seconds: dict = dataclass_field(default_factory=dict)
    plan: object = None
    held: object = None

    #: Not part of the statistics.
    _NOT_STATS = ("image", "held", "seconds", "surfaces", "plan", "strategy")

    def to_stats(self, **extra) -> dict:
        """The ``--stats`` JSON: every recorded field, the stage times as ``<stage>_seconds``,
        the surfaces drawn, the plan, the peak resident memory, and ``extra``."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in self._NOT_STATS or value is None:
                continue
            out[f.name] = list(value) if isinstance(value, tuple) else value
        if self.strategy == "stream":
            out["stream"] = True
        for stage, seconds in self.seconds.items():
            out[f"{stage}_seconds"] = seconds
        if self.surfaces:
            out["surfaces"] = [{"surface": s.name, "triangles": s.n_triangles, "alpha": s.alpha}
                               for s in self.surfaces]
        if self.plan is not None:
            out["plan"] = self.plan.to_dict()
        out.update(extra)
        out["peak_rss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        return out


def _quiet(text: str) -> None:
    pass


def strategy_of(scene, stream: bool = False) -> str:
    """The strategy a scene asks for: ``"stream"``, ``"noise"`` (a noise target) or
    ``"members"``."""
    if stream:
        if scene.target_noise is not None or scene.subpixel != 1:
            raise OptionError("--stream draws members part by part: it does not go with "
                              "--export-ply, --target-noise or --subpixel")
        return "stream"
    return "noise" if scene.target_noise is not None else "members"


def bytes_per_particle(particles) -> int:
    """20 bytes, 24 with the colour values of a colour field (docs/CONVENTIONS.md item 9)."""
    coloured = getattr(particles, "colour_scalars", None) is not None
    return particles.BYTES_PER_PARTICLE + (4 if coloured else 0)


def execute(scene, *, strategy: str = "members", comm=None, distribution: str = "members",
            group: int | None = None, say=_quiet, make_surfaces=None) -> RunResult:
    """Run ``scene`` with ``strategy`` (:data:`STRATEGIES`), in this process (``comm`` None)
    or over the ranks of ``comm``. ``say(text)`` is told of the progress; ``group`` is the
    members per pass of a streamed run; ``make_surfaces(mesh, field, colour_field, pieces)``
    builds the scene's surfaces for a run in one process (default: the scene's own)."""
    if strategy not in STRATEGIES:
        raise OptionError(f"unknown strategy {strategy!r}: use one of {', '.join(STRATEGIES)}")
    if comm is not None:
        return _execute_ranks(scene, strategy, comm, distribution, group, say)
    if make_surfaces is None:
        def make_surfaces(mesh, field, colour_field, pieces):
            return scene.surface_objects(mesh, field, colour_field, scene.clip, pieces_of=pieces)
    # A noise target samples member by member: the mesh read whole, even a large single file.
    t_load = time.perf_counter()
    mesh, pieces = inputs.load(scene, chunked=strategy != "noise")
    t_load = time.perf_counter() - t_load
    if strategy == "noise" and pieces is not None:
        raise OptionError(f"{scene.input}: --target-noise samples member by member; it takes a "
                          f"mesh read whole, not one in pieces")
    plan = inputs.plan_of(scene, mesh)
    run = {"members": _members, "noise": _to_noise, "stream": _streamed}[strategy]
    result = run(scene, plan, mesh, pieces, group, say, make_surfaces)
    result.seconds = {"load": t_load, **result.seconds}
    return result


def _common(scene, plan, mesh, strategy: str, **kw) -> RunResult:
    return RunResult(image=kw.pop("image"), input=mesh.source, strategy=strategy,
                     cells=mesh.n_cells, points=mesh.n_points, width=scene.size[0],
                     height=scene.size[1], sampler=scene.sampler, plan=plan, **kw)


def _members(scene, plan, mesh, pieces, group, say, make_surfaces) -> RunResult:
    """Every member sampled (whole, or piece by piece and joined), then drawn."""
    particles, t_sample = inputs.sample_saying(scene, mesh, pieces, say)
    surfaces = make_surfaces(mesh, plan.field, plan.colour_field, pieces)
    t0 = time.perf_counter()
    image = api.render(particles, scene.transfer, surfaces=surfaces, **scene.view_kwargs(mesh))
    t_render = time.perf_counter() - t0
    say(f"rendered {scene.size[0]}x{scene.size[1]} in {t_render:.3f} s "
        f"({len(particles) / max(t_render, 1e-9) / 1e6:.1f} M particles/s)")
    o = particles.options
    return _common(scene, plan, mesh, "members", image=image, particles=len(particles),
                   particle_bytes=particles.nbytes, bytes_per_particle=bytes_per_particle(particles),
                   repetitions=particles.repetitions, subpixel=scene.subpixel,
                   particle_size=o["particle_size"], unit_distance=o["unit_distance"],
                   scalar_range=tuple(particles.scalar_range), surfaces=surfaces,
                   skipped_cells={k: particles.stats[k] for k in ("degenerate_cells",
                                                                  "inverted_cells")},
                   seconds={"sampling": t_sample, "render": t_render}, held=particles)


def _to_noise(scene, plan, mesh, pieces, group, say, make_surfaces) -> RunResult:
    """Members added batch by batch until the noise estimate reaches the scene's target
    (capped at its repetitions)."""
    from ..progressive import progressive

    say(f"{mesh.source}: {mesh.n_cells:,} cells, {mesh.n_points:,} points; adding members "
        f"until the noise estimate is at most {scene.target_noise:g} (at most {scene.members})")
    kw = scene.sampling_kwargs(clip_colour=True)
    for k in ("repetitions", "size", "projection", "threads"):
        kw.pop(k)
    surfaces = make_surfaces(mesh, plan.field, plan.colour_field, None)
    last = None
    for last in progressive(mesh, scene.field, scene.transfer, repetitions=scene.members,
                            target_noise=scene.target_noise, projection=scene.projection,
                            surfaces=surfaces, **scene.view_kwargs(mesh), **kw):
        estimate = "-" if last.noise_estimate is None else f"{last.noise_estimate:.5f}"
        say(f"  {last.members} member(s), {last.particles:,} particles: noise estimate "
            f"{estimate} ({last.seconds:.2f} s)")
    _warn_unreached(scene, last.members, last.noise_estimate)
    say(f"rendered {scene.size[0]}x{scene.size[1]} in {last.render_seconds:.3f} s "
        f"({last.particles / max(last.render_seconds, 1e-9) / 1e6:.1f} M particles/s)")
    o = last.options
    return _common(scene, plan, mesh, "noise", image=last.image, particles=last.particles,
                   particle_bytes=last.particles * ParticleSet.BYTES_PER_PARTICLE,
                   bytes_per_particle=ParticleSet.BYTES_PER_PARTICLE, repetitions=last.members,
                   subpixel=scene.subpixel, particle_size=o["particle_size"],
                   unit_distance=o["unit_distance"], scalar_range=tuple(o["scalar_range"]),
                   target_noise=scene.target_noise, noise_estimate=last.noise_estimate,
                   repetitions_cap=scene.members, surfaces=surfaces,
                   skipped_cells={k: last.sampling_stats[k] for k in ("degenerate_cells",
                                                                      "inverted_cells")},
                   seconds={"sampling": last.sampling_seconds, "render": last.render_seconds})


def _warn_unreached(scene, members: int, estimate) -> None:
    if estimate is None or estimate > scene.target_noise:
        warnings.warn(f"the noise target {scene.target_noise:g} was not reached with "
                      f"{members} members (estimate {estimate}); raise --repetitions",
                      PbvrWarning, stacklevel=3)


def _streamed(scene, plan, mesh, pieces, group, say, make_surfaces) -> RunResult:
    """The image without holding the particle set (:func:`pbvr.pipeline.render_streamed`)."""
    from ..pipeline import PiecesSummary, render_streamed

    if group is not None and group < 1:
        raise OptionError(f"--stream-members must be at least 1, got {group}")
    check_stream_memory(scene.size, scene.members, group)
    surfaces = []
    if pieces is None:  # a mesh read whole: one piece
        whole = mesh
        surfaces = make_surfaces(whole, plan.field, plan.colour_field, None)
        pieces = lambda: iter([whole])  # noqa: E731
        mesh = PiecesSummary([whole], scene.field, source=whole.source,
                             specs=(scene.colour_field,))
    elif scene.surfaces:
        surfaces = make_surfaces(mesh, plan.field, plan.colour_field, pieces)
    counts = ", ".join(f"{name} {n:,}" for name, n in mesh.cell_type_counts().items())
    say(f"{mesh.source}: {mesh.n_cells:,} cells ({counts}), {mesh.n_points:,} points; streamed "
        f"rendering of {scene.members} member(s)")
    kw = scene.sampling_kwargs(clip_colour=True)
    for k in ("subpixel", "size", "threads"):
        kw.pop(k)
    image, info = render_streamed(pieces, scene.field, scene.transfer, summary=mesh,
                                  group=group, surfaces=surfaces, progress=say, **kw,
                                  **scene.view_kwargs(mesh))
    say(f"{info['particles']:,} particles in {info['passes']} pass(es) of {info['group']} "
        f"member(s): sampling {info['sampling_seconds']:.2f} s, drawing "
        f"{info['render_seconds']:.2f} s")
    return _common(scene, plan, mesh, "stream", image=image, particles=info["particles"],
                   repetitions=scene.members, passes=info["passes"], group=info["group"],
                   buffer_bytes=info["buffer_bytes"],
                   largest_part_bytes=info["largest_part_bytes"],
                   particle_size=info["particle_size"], unit_distance=info["unit_distance"],
                   scalar_range=tuple(info["scalar_range"]), surfaces=surfaces,
                   skipped_cells={k: info["stats"].get(k, 0) for k in ("degenerate_cells",
                                                                       "inverted_cells")},
                   seconds={"sampling": info["sampling_seconds"],
                            "render": info["render_seconds"]})


def check_stream_memory(size, members: int, group: int | None) -> None:
    """Refuse, in one line and before any work, a streamed run whose film and Z-buffers (12
    bytes a pixel and member of a group: :func:`pbvr.pipeline.stream_group`) pass the memory
    at hand (an aborted allocation in the core otherwise)."""
    from ..defaults import memory_limit
    from ..pipeline import stream_group
    from ..renderer import film_bytes

    group = stream_group(members, size) if group is None else int(group)
    need = film_bytes(size, members, 1, False) + 12 * int(size[0]) * int(size[1]) * group
    have = memory_limit()
    if need > have:
        raise OptionError(f"a streamed image of {size[0]}x{size[1]} with {group} member(s) a "
                          f"pass needs about {need / 1e9:.3g} GB of film and Z-buffers, more "
                          f"than the {have / 1e9:.3g} GB at hand; render a smaller image")


def distributed_sampling(kw: dict) -> dict:
    """The sampling keywords of :func:`pbvr.distributed.render`: those of :func:`pbvr.sample`
    but the size, projection and threads, which it takes with the view."""
    return {k: v for k, v in kw.items() if k not in ("size", "projection", "threads")}


def _execute_ranks(scene, strategy, comm, distribution, group, say) -> RunResult:
    """The run over the ranks of ``comm``: every rank samples its share of the cells; the
    image is on rank 0 (None elsewhere); ``say`` speaks on rank 0 only."""
    from .. import distributed

    rank, size = comm.Get_rank(), comm.Get_size()
    if rank:
        say = _quiet
    if scene.threads == 0:
        scene = scene.replace(threads=max(1, (os.cpu_count() or 1) // size))
    t0 = time.perf_counter()
    parts, source = distributed.scene_parts(scene, comm)
    t_read = time.perf_counter() - t0
    say(f"{source}: {size} ranks, {distribution} distribution")
    bounds = distributed.global_bounds(parts, comm)
    # The plan of the whole mesh, the same on every rank (its extent is allreduced): what the
    # strategies below decide among the ranks, for the result (annotations, --stats).
    extent = distributed.extent_of_parts(parts, comm, (scene.field, scene.colour_field))
    plan = resolve(scene, extent.with_source(source))
    common = dict(input=source, ranks=size, width=scene.size[0], height=scene.size[1],
                  plan=plan, scalar_range=plan.scalar_range)
    if strategy == "stream":
        if group is not None and group < 1:
            raise OptionError(f"--stream-members must be at least 1, got {group}")
        check_stream_memory(scene.size, scene.members, group)  # (the same on every rank)
        result = distributed.render_streamed(scene, parts, comm, bounds, group=group,
                                             progress=say)
        s = result["seconds"]
        say(f"{result['particles']:,} particles in {result['passes']} pass(es) of "
            f"{result['group']} member(s): sampling {s['sample']:.2f} s, drawing "
            f"{s['draw']:.2f} s, reducing {s['reduce']:.2f} s (rank 0)")
        return RunResult(image=result["image"], strategy="stream", particles=result["particles"],
                         repetitions=scene.members, passes=result["passes"],
                         group=result["group"], buffer_bytes=result["buffer_bytes"],
                         seconds={"sampling": s["sample"], "render": s["draw"],
                                  "reduce": s["reduce"]}, **common)
    if strategy == "noise":
        say(f"{source}: adding members until the noise estimate is at most "
            f"{scene.target_noise:g} (at most {scene.members})")

        def said(members, particles, estimate):
            shown = "-" if estimate is None else f"{estimate:.5f}"
            say(f"  {members} member(s), {particles:,} particles: noise estimate {shown}")

        result = distributed.render_to_noise(scene, parts, comm, bounds,
                                             on_frame=said if rank == 0 else None)
        if rank == 0:
            _warn_unreached(scene, result["members"], result["noise_estimate"])
        return RunResult(image=result["image"], strategy="noise", particles=result["particles"],
                         repetitions=result["members"], repetitions_cap=scene.members,
                         target_noise=scene.target_noise,
                         noise_estimate=result["noise_estimate"], surfaces=result["surfaces"],
                         seconds={"read": t_read, "sampling": result["seconds"]["sample"],
                                  "render": result["seconds"]["render"]}, **common)
    kw = distributed_sampling(scene.sampling_kwargs(clip_colour=True))
    result = distributed.render(parts, scene.field, scene.transfer, comm=comm,
                                distribution=distribution, projection=scene.projection,
                                surfaces=scene.surfaces, **scene.view_kwargs(bounds), **kw)
    result["seconds"]["read"] = t_read
    per_rank = comm.gather({k: result[k] for k in ("particles", "drawn_particles", "sent_bytes",
                                                   "film_bytes", "seconds")}, root=0)
    return RunResult(image=result["image"], strategy="members", distribution=distribution,
                     particles=sum(s["particles"] for s in per_rank) if rank == 0 else
                     result["particles"], repetitions=scene.members, field=result["field"],
                     particle_size=result["particle_size"], per_rank=per_rank,
                     surfaces=result["surfaces"], held=result["held"], **common)


def execute_particles(scene, particles: ParticleSet, transfer, *, source: str, comm=None,
                      surfaces=(), load_seconds: float = 0.0, say=_quiet) -> RunResult:
    """A particle set drawn as it is, with the scene's view (a ``.pbvr`` file's; under MPI,
    ``comm``, each rank draws its block of the members and the films are summed on rank 0)."""
    if "bounds" not in particles.options and scene.camera is None:
        raise OptionError(f"{source}: the file records no bounds; give --camera")
    view = scene.view_kwargs(particles.options.get("bounds"))
    t0 = time.perf_counter()
    if comm is None:
        image = api.render(particles, transfer, surfaces=surfaces, **view)
    else:
        image = _members_over_ranks(particles, transfer, surfaces, view, comm)
    t_render = time.perf_counter() - t0
    if comm is None or comm.Get_rank() == 0:
        say(f"rendered {scene.size[0]}x{scene.size[1]} in {t_render:.3f} s "
            f"({len(particles) / max(t_render, 1e-9) / 1e6:.1f} M particles/s)")
    o = particles.options
    return RunResult(image=image, input=str(source), strategy="particles",
                     cells=particles.stats.get("cells"), particles=len(particles),
                     particle_bytes=particles.nbytes,
                     bytes_per_particle=bytes_per_particle(particles),
                     repetitions=particles.repetitions, subpixel=o.get("subpixel", 1),
                     sampler=o.get("sampler"), particle_size=o.get("particle_size", particles.sigma),
                     unit_distance=o.get("unit_distance"),
                     scalar_range=tuple(particles.scalar_range), width=scene.size[0],
                     height=scene.size[1], surfaces=list(surfaces),
                     seconds={"load": load_seconds, "render": t_render}, held=particles)


def _members_over_ranks(particles, transfer, surfaces, view, comm):
    """Rank ``r`` draws its block of the set's members (:func:`pbvr.distributed.member_range`;
    a file's set is memory-mapped, so a rank reads only the pages of its members), the films
    are summed on rank 0: its image (None elsewhere), the single process's bits."""
    from .. import distributed
    from ..renderer import Renderer

    rank, size = comm.Get_rank(), comm.Get_size()
    view = {**view, "threads": view.get("threads") or max(1, (os.cpu_count() or 1) // size)}
    block = distributed.member_range(particles.repetitions, rank, size)
    first = particles.first_member
    r = Renderer(transfer, surfaces=surfaces, **view)
    r.prepare(particles)
    if len(block):
        r.add(particles, range(first + block.start, first + block.stop))
    distributed.reduce_films(r, comm, r)
    return r.image() if rank == 0 else None
