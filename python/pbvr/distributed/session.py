"""Sessions: sampling over the ranks and the render strategies (all members, a noise target,
streamed) built on the partition, the exchange and the reductions."""

from __future__ import annotations


import numpy as np

from .. import defaults
from ..api import sample
from ..errors import OptionError
from ..renderer import Renderer
from .exchange import exchange, gather_particles, member_template
from .partition import DISTRIBUTIONS, clip_colour, comm_of, extent_of_parts, field_and_range
from .ranks import RankState
from .reduce import STREAM_KEY, nearest, reduce_films
from .surfaces import surfaces_of_parts


def sample_parts(parts, field, transfer, *, comm=None, repetitions=defaults.DEFAULT_REPETITIONS,
                 scalar_range=None, particle_size=None, unit_distance=None,
                 size=defaults.DEFAULT_SIZE, projection="perspective", sampler="poisson",
                 seed=0, subpixel=1, threads=0, clip=None, colour_field=None,
                 colour_range=None) -> tuple:
    """Every member of this rank's cells (``parts``: its meshes), with the defaults of the
    whole mesh: ``(particle sets, field, bounds)``. ``clip`` and ``colour_field`` (with
    ``colour_range``, default the colour field's range over the whole mesh) as for
    :func:`pbvr.sample`."""
    comm = comm_of(comm)
    # The whole mesh's extent, once: the field's and the colour field's ranges from it.
    extent = extent_of_parts(parts, comm, (field, colour_field))
    field, bounds, scalar_range = field_and_range(parts, field, scalar_range, comm, extent)
    sigma, dt, _ = defaults.parameters(bounds, particle_size, unit_distance, size, projection,
                                       subpixel)
    extra = clip_colour(parts, comm, clip, colour_field, colour_range, extent)
    sets = [sample(p, field, transfer, repetitions=repetitions, scalar_range=scalar_range,
                   particle_size=sigma, unit_distance=dt, size=size, projection=projection,
                   sampler=sampler, seed=seed, subpixel=subpixel, threads=threads,
                   warn_skipped=False, **extra)
            for p in parts if p.n_cells]
    for s in sets:
        s.options["bounds"] = (tuple(map(float, bounds[0])), tuple(map(float, bounds[1])))
    return sets, field, bounds


class Session:
    """A distributed run that keeps its particles: sampled and exchanged once, then any
    number of views, each a film reduction and no particle transfer.

        session = Session(parts, "density", tf, comm=comm, repetitions=144)
        image = session.frame(camera)          # rank 0: the image; others: None
        image = session.frame(other_camera)    # moves the film (32 B a pixel), no particle
    """

    def __init__(self, parts, field, transfer, *, comm=None, distribution="members",
                 size=defaults.DEFAULT_SIZE, projection="perspective", threads=0, surfaces=(),
                 **sampling):
        import time

        self.comm = comm = comm_of(comm)
        if distribution not in DISTRIBUTIONS:
            raise OptionError(f"unknown distribution {distribution!r}: use members or gather")
        self.distribution, self.transfer, self.size = distribution, transfer, size
        self.projection, self.threads = projection, threads
        self.repetitions = repetitions = int(sampling.pop("repetitions", defaults.DEFAULT_REPETITIONS))
        self.seconds = {}
        t0 = time.perf_counter()
        sets, self.field, self.bounds = sample_parts(parts, field, transfer, comm=comm,
                                                     repetitions=repetitions, size=size,
                                                     projection=projection, threads=threads,
                                                     **sampling)
        self.seconds["sample"] = time.perf_counter() - t0
        self.sampled_particles = sum(len(s) for s in sets)
        # The surfaces (scene texts), whole on every rank: each draws them into its members.
        t0 = time.perf_counter()
        self.surfaces = surfaces_of_parts(surfaces, parts, self.field, comm, threads=threads,
                                          colour_field=sampling.get("colour_field"),
                                          clip=sampling.get("clip")) if surfaces else []
        if surfaces:
            self.seconds["surfaces"] = time.perf_counter() - t0
        # Every rank needs the set-level options (sigma, range) even without cells of its own.
        template, colours, self.particle_size, _ = member_template(sets, comm, repetitions)
        sets = sets or [template]
        t0 = time.perf_counter()
        if distribution == "gather":
            self.mine, self.sent_bytes = gather_particles(sets, repetitions, comm, template, colours)
        else:
            self.mine, self.sent_bytes = exchange(sets, repetitions, comm, template, colours=colours)
        self.seconds["exchange"] = time.perf_counter() - t0
        self.film_bytes = 0
        self._renderer = None

    def frame(self, camera=None, *, background=(0.0, 0.0, 0.0), shading=True):
        """The image of ``camera`` on rank 0 (None on the others): each rank draws its
        members, the films are summed to rank 0 (``MPI.SUM`` of integers: exact)."""
        import time

        t0 = time.perf_counter()
        comm, rank = self.comm, self.comm.Get_rank()
        if camera is None:
            from ..camera import Camera
            camera = Camera.default(self.bounds, self.projection)
        if self._renderer is None:
            self._renderer = Renderer(self.transfer, camera=camera, size=self.size,
                                      background=background, shading=shading,
                                      projection=self.projection, threads=self.threads)
        r = self._renderer
        r.reset(self.transfer, camera=camera, size=self.size, background=background,
                shading=shading, projection=self.projection, surfaces=self.surfaces)
        r.add(self.mine)
        image = None
        if self.distribution == "members" and comm.Get_size() > 1:
            self.film_bytes += reduce_films(r, comm, r)
        if rank == 0:
            image = r.image()
        self.seconds["frame"] = time.perf_counter() - t0
        return image


def render(parts, field, transfer, *, comm=None, distribution="members", camera=None,
           size=defaults.DEFAULT_SIZE, background=(0.0, 0.0, 0.0), shading=True,
           projection="perspective", threads=0, surfaces=(), **sampling) -> dict:
    """Sample and render a mesh held in parts by the ranks of ``comm``: the image on rank 0
    (None on the others) and what it cost on this rank: ``{"image", "particles" (sampled),
    "drawn_particles", "members", "sent_bytes", "film_bytes", "seconds": {...},
    "surfaces", "held"}`` (``held``: this rank's particles after the exchange, its block of
    members). ``surfaces``: scene texts (``boundary:0.3``, ``isosurface:2.5``, a file),
    made across the ranks (:func:`surfaces_of_parts`)."""
    s = Session(parts, field, transfer, comm=comm, distribution=distribution, size=size,
                projection=projection, threads=threads, surfaces=surfaces, **sampling)
    image = s.frame(camera, background=background, shading=shading)
    return {"image": image, "particles": s.sampled_particles, "members": list(s.mine.members),
            "drawn_particles": len(s.mine), "sent_bytes": s.sent_bytes, "film_bytes": s.film_bytes,
            "seconds": dict(s.seconds), "field": s.field, "particle_size": s.particle_size,
            "surfaces": s.surfaces, "held": s.mine}


def member_block(parts, field, transfer, *, comm=None, **sampling) -> tuple:
    """This rank's block of members of the whole mesh (sampled by every rank in its cells and
    exchanged), and the sampling stats summed over the ranks: what `pbvr sample` under MPI
    writes, each rank its part."""
    comm = comm_of(comm)
    repetitions = int(sampling.get("repetitions", defaults.DEFAULT_REPETITIONS))
    sets, _, _ = sample_parts(parts, field, transfer, comm=comm, **sampling)
    template, colours, _, options = member_template(sets, comm, repetitions)
    stats: dict = {}
    for st in sets:
        for k, v in st.stats.items():
            stats[k] = stats.get(k, 0) + v
    total: dict = {}
    for st in comm.allgather(stats):
        for k, v in st.items():
            total[k] = total.get(k, 0) + v
    mine, _ = exchange(sets or [template], repetitions, comm, template, colours=colours)
    mine.options = dict(options)
    return mine, total


def render_to_noise(scene, parts, comm, bounds, on_frame=None) -> dict:
    """`--target-noise` over the ranks: members sampled in the chunks of one process
    (:func:`pbvr.progressive.sampling_chunks`) by every rank in its cells and moved to their
    owners, drawn batch by batch as :func:`pbvr.progressive.progressive` draws them (the
    batches of :func:`pbvr.progressive.next_target`), the films and their squared sums
    reduced to rank 0 after each batch, whose noise estimate (broadcast) decides the next:
    the members, estimate and image of one process. ``scene``: the
    :class:`pbvr.scene.Scene` (its ``members`` the cap); ``on_frame(members, particles,
    estimate)`` is called on rank 0 after each batch. Returns ``{"image" (rank 0, else
    None), "members", "noise_estimate", "particles" (drawn, all ranks), "seconds"}``."""
    import json
    import time

    from ..progressive import next_target, sampling_chunks

    rank = comm.Get_rank()
    state = RankState(parts, comm)
    scene_dict = scene.to_dict()
    state.make_surfaces(scene_dict)
    camera = scene.view_camera(bounds)
    view = {"scene": scene_dict, "camera": json.loads(camera.to_json()), "size": list(scene.size)}
    cap, goal = scene.members, float(scene.target_noise)
    chunks = sampling_chunks(cap)
    target = None
    held = done = particles = 0
    end = next_target(0, None, goal, cap)
    seconds = {"sample": 0.0, "render": 0.0}
    while True:
        t0 = time.perf_counter()
        while held < end:
            b = next(c for c in chunks if c > held)
            state.sample(scene_dict, cap, held, b)
            held = b
        t1 = time.perf_counter()
        if rank == 0 and target is None:
            target = Renderer(scene.transfer, camera=camera, size=scene.size,
                              background=scene.background, shading=scene.shading,
                              projection=scene.projection, threads=scene.threads,
                              estimate_noise=True, surfaces=state.surfaces)
            target.prepare(state.sets[0])
        state.draw(view, done, end, target)
        mine = sum(int(p.member_offsets[min(p.members.stop, end) - p.first_member]
                       - p.member_offsets[max(p.first_member, done) - p.first_member])
                   for p in state.sets if max(p.first_member, done) < min(p.members.stop, end))
        particles += comm.allreduce(mine)
        done = end
        estimate = comm.bcast(target.noise_estimate() if rank == 0 else None, root=0)
        seconds["sample"] += t1 - t0
        seconds["render"] += time.perf_counter() - t1
        if on_frame is not None and rank == 0:
            on_frame(done, particles, estimate)
        if done >= cap or (estimate is not None and estimate <= goal):
            break
        end = next_target(done, estimate, goal, cap)
    return {"image": target.image() if rank == 0 else None, "members": done,
            "noise_estimate": estimate, "particles": particles, "seconds": seconds,
            "surfaces": state.surfaces}


def render_streamed(scene, parts, comm, bounds, *, group: int | None = None,
                    progress=None) -> dict:
    """`--stream` over the ranks: members opened ``group`` at a time (default
    :func:`pbvr.pipeline.stream_group`); each rank samples its cells for them and draws each
    part's particles at once into the group's Z-buffers (12 bytes per pixel and member), the
    buffers are reduced to rank 0 by the nearest entry (:func:`nearest`), which closes the
    group into its film. No rank holds a particle set; the image is the single process's
    (the minimum does not depend on how the cells are cut). ``scene``: the
    :class:`pbvr.scene.Scene`; ``bounds``: the whole mesh's. Returns ``{"image" (rank 0, else
    None), "particles" (all ranks), "passes", "group", "buffer_bytes", "seconds"}``."""
    import time

    from mpi4py import MPI

    from ..pipeline import stream_group

    rank = comm.Get_rank()
    field, _, scalar_range = field_and_range(parts, scene.field, scene.scalar_range, comm)
    sigma, dt, _ = defaults.parameters(bounds, scene.particle_size, scene.unit_distance,
                                       scene.size, scene.projection, 1)
    extra = clip_colour(parts, comm, scene.clip, scene.colour_field, scene.colour_range)
    shown = extra.get("colour_range", scalar_range)
    surfaces = surfaces_of_parts(scene.surfaces, parts, field, comm, threads=scene.threads,
                                 colour_field=scene.colour_field, clip=scene.clip) \
        if scene.surfaces else []
    renderer = Renderer(scene.transfer, camera=scene.view_camera(bounds), size=scene.size,
                        background=scene.background, shading=scene.shading,
                        projection=scene.projection, threads=scene.threads, surfaces=surfaces)
    reps = scene.members
    group = stream_group(reps, scene.size) if group is None else int(group)
    if group < 1:
        raise OptionError(f"a streamed group needs at least one member, got {group}")
    key_type = MPI.BYTE.Create_contiguous(STREAM_KEY.itemsize).Commit()
    nearest_op = MPI.Op.Create(nearest, commute=True)
    own = [p for p in parts if p.n_cells]
    particles, passes = 0, 0
    seconds = {"sample": 0.0, "draw": 0.0, "reduce": 0.0}
    t_start = time.perf_counter()
    try:
        for a in range(0, reps, group):
            b = min(reps, a + group)
            renderer.begin_stream(range(a, b), scalar_range=shown, bounds=bounds)
            for p in own:
                t0 = time.perf_counter()
                part = sample(p, field, scene.transfer, repetitions=reps, members=range(a, b),
                              scalar_range=scalar_range, particle_size=sigma, unit_distance=dt,
                              size=scene.size, projection=scene.projection,
                              sampler=scene.sampler, seed=scene.seed, threads=scene.threads,
                              warn_skipped=False, **extra)
                t1 = time.perf_counter()
                renderer.stream_add(part)
                particles += len(part)
                seconds["sample"] += t1 - t0
                seconds["draw"] += time.perf_counter() - t1
            t0 = time.perf_counter()
            depth, code = renderer.stream_keys()
            keys = np.empty(depth.size, STREAM_KEY)
            keys["depth"], keys["code"] = depth, code
            total = np.empty_like(keys) if rank == 0 else None
            comm.Reduce([keys, key_type], [total, key_type] if rank == 0 else None, op=nearest_op,
                        root=0)
            if rank == 0:
                renderer.set_stream_keys(total["depth"], total["code"], sigma)
                renderer.end_stream()
            seconds["reduce"] += time.perf_counter() - t0
            passes += 1
            if progress is not None and rank == 0:
                progress(f"members {a}..{b - 1} of {reps} ({time.perf_counter() - t_start:.1f} s)")
    finally:
        nearest_op.Free()
        key_type.Free()
    return {"image": renderer.image() if rank == 0 else None,
            "particles": comm.allreduce(particles), "passes": passes, "group": group,
            "buffer_bytes": STREAM_KEY.itemsize * scene.size[0] * scene.size[1] * group,
            "seconds": seconds, "surfaces": surfaces}
