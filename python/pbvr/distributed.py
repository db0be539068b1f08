"""Distributed runs over MPI (mpi4py): cell-parallel sampling, member-parallel rendering.

A member's image needs all of that member's particles and no other member's, and films of
disjoint members add up exactly (docs/CONVENTIONS.md item 14). So:

1. each rank holds a share of the cells (pieces ``r, r + N, ...`` of a mesh in pieces, or a
   range of the cells of a single mesh) and the summary (bounds, field range, hence the
   defaults) is an ``allreduce``, not a read of everything on rank 0;
2. each rank samples its cells for every member (global cell ids key the random streams, so
   the particles do not depend on ``N``);
3. the particles move once, to the rank that owns their member (members ``r L / N .. (r + 1)
   L / N`` on rank ``r``): one ``Alltoallv`` per particle array;
4. each rank draws its members into its film, and the films are reduced (an ``MPI.SUM`` of
   their integer sums, tree-reduced by MPI) to rank 0, which resolves the image. A new view
   costs a film reduction (32 bytes a pixel, padded to whole tiles), not a particle transfer.

``distribution="gather"`` is the baseline (JAEA's in-situ PBVR): every particle to rank 0,
which draws them all. Both give the bits of a single-process ``pbvr render``. Functions take a
``comm`` (default ``MPI.COMM_WORLD``), so they run serially with ``COMM_SELF``.

Variations on the same steps: :func:`render_to_noise` (members added in batches until rank 0's
estimate of the reduced film reaches a target), :func:`render_streamed` (no particle set held:
each group of members' Z-buffers reduced by the nearest entry, :func:`_nearest`),
:func:`surfaces_of_parts` (the surfaces made by all ranks, whole on each), the viewer's
:func:`serve_worker` / :func:`distributed_engine`, and :func:`reduce_films`, the one reduction
of films they share.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import defaults
from .api import sample
from .errors import FormatError, OptionError
from .mesh import mesh_part  # noqa: F401 (re-exported: pbvr.distributed.mesh_part)
from .particles import ParticleSet
from .plan.extent import Extent
from .renderer import Renderer

DISTRIBUTIONS = ("members", "gather")


def world():
    """``MPI.COMM_WORLD`` when this process runs under ``mpiexec`` with more than one rank
    (and mpi4py is there), else None."""
    import os

    if not any(k in os.environ for k in ("PMI_RANK", "PMI_SIZE", "OMPI_COMM_WORLD_SIZE",
                                         "PMIX_RANK", "HYDRA_CONTROL_FD")):
        return None
    try:
        from mpi4py import MPI
    except ImportError:
        return None
    comm = MPI.COMM_WORLD
    return comm if comm.Get_size() > 1 else None


def _comm(comm):
    if comm is None:
        from mpi4py import MPI
        comm = MPI.COMM_WORLD
    return comm


#: A single mesh is cut into this many cell ranges per rank, dealt out in turn.
RANGES_PER_RANK = 32


def cell_range(n_cells: int, rank: int, size: int) -> np.ndarray:
    """The cells of ``rank`` of ``size`` when a single mesh is split by cell ranges: the mesh
    is cut into ``RANGES_PER_RANK x size`` contiguous ranges dealt out in turn, so that each
    rank holds ranges from all over the mesh (the work follows the particles, which a
    transfer function gathers in some regions: one range per rank left one rank with 3/4 of
    the work on the LOx post) and every part is still a set of contiguous ranges."""
    k = RANGES_PER_RANK * size
    edges = [i * n_cells // k for i in range(k + 1)]
    mine = [np.arange(edges[i], edges[i + 1]) for i in range(rank, k, size)]
    return np.concatenate(mine) if mine else np.zeros(0, dtype=np.int64)


def member_range(repetitions: int, rank: int, size: int) -> range:
    """The members ``rank`` of ``size`` owns and draws."""
    return range(rank * repetitions // size, (rank + 1) * repetitions // size)


def extent_of_parts(parts, comm, specs=()) -> Extent:
    """The :class:`~pbvr.plan.Extent` of the mesh every rank's ``parts`` make up: each rank's
    merged, then allreduced (one allgather of the small records), with the exact ranges of the
    field ``specs``. Every rank gets the same extent, the one one process gets of the whole
    mesh."""
    return Extent.of_parts(parts, specs, source="the mesh").allreduce(comm)


def summary(parts, field, comm) -> tuple:
    """``(field, (lower, upper), (smin, smax))`` over every rank's parts: the default field
    (decided over the whole mesh's extent, :meth:`pbvr.plan.Extent.default_field`), the bounds
    and the field's data range."""
    extent = extent_of_parts(parts, comm, (field,))
    if extent.n_cells == 0:
        raise OptionError("the mesh has no cells")
    field = field if field is not None else extent.default_field()
    lo, hi = extent.field_range(field)
    return field, extent.bounds(), (float(lo), float(hi))


def colour_summary(parts, colour_field: str, comm, given=None) -> tuple:
    """The range a colour field's colour map spans over the whole mesh: ``given``, else its
    min..max over every rank's parts (:func:`pbvr.plan.colour_range`), as :func:`pbvr.sample`
    takes it for one mesh."""
    from .plan.resolve import colour_range

    if given is not None:
        return tuple(map(float, given))
    return colour_range(extent_of_parts(parts, comm, (colour_field,)), colour_field)


def field_extent(parts, name: str, comm) -> tuple:
    """``(min, max)`` of field ``name`` over every rank's parts (infinite where no rank has a
    value)."""
    return extent_of_parts(parts, comm, (name,)).field_range(name)


def sample_parts(parts, field, transfer, *, comm=None, repetitions=defaults.DEFAULT_REPETITIONS,
                 scalar_range=None, particle_size=None, unit_distance=None,
                 size=defaults.DEFAULT_SIZE, projection="perspective", sampler="poisson",
                 seed=0, subpixel=1, threads=0, clip=None, colour_field=None,
                 colour_range=None) -> tuple:
    """Every member of this rank's cells (``parts``: its meshes), with the defaults of the
    whole mesh: ``(particle sets, field, bounds)``. ``clip`` and ``colour_field`` (with
    ``colour_range``, default the colour field's range over the whole mesh) as for
    :func:`pbvr.sample`."""
    comm = _comm(comm)
    field, bounds, scalar_range = _field_and_range(parts, field, scalar_range, comm)
    sigma, dt, _ = defaults.parameters(bounds, particle_size, unit_distance, size, projection,
                                       subpixel)
    extra = _clip_colour(parts, comm, clip, colour_field, colour_range)
    sets = [sample(p, field, transfer, repetitions=repetitions, scalar_range=scalar_range,
                   particle_size=sigma, unit_distance=dt, size=size, projection=projection,
                   sampler=sampler, seed=seed, subpixel=subpixel, threads=threads,
                   warn_skipped=False, **extra)
            for p in parts if p.n_cells]
    for s in sets:
        s.options["bounds"] = (tuple(map(float, bounds[0])), tuple(map(float, bounds[1])))
    return sets, field, bounds


def _field_and_range(parts, field, scalar_range, comm) -> tuple:
    """``(field, bounds, scalar range)`` of the whole mesh (:func:`summary`): ``field`` or
    the default one, ``scalar_range`` or the field's range by :func:`pbvr.defaults.range_rule`,
    as :func:`pbvr.sample` takes them for one mesh."""
    chosen, bounds, (lo, hi) = summary(parts, field, comm)
    shown = defaults.range_rule(lo, hi, "the mesh", chosen, scalar_range,
                                named=field is not None)
    return chosen, bounds, shown


def _clip_colour(parts, comm, clip, colour_field, colour_range) -> dict:
    """The clip and colour-field keyword arguments of :func:`pbvr.sample` for a rank's parts,
    the colour range (unless given) the whole mesh's (:func:`colour_summary`)."""
    extra = {}
    if clip is not None:
        extra["clip"] = clip
    if colour_field is not None:
        extra.update(colour_field=colour_field,
                     colour_range=colour_summary(parts, colour_field, comm, colour_range))
    return extra


def _template(sets, comm, members: int, first_member: int = 0) -> tuple:
    """What every rank needs of the sets, even one without cells of its own: ``(template,
    colours, sigma, options)``, the template this rank's first set or an empty set of
    ``members`` members from ``first_member`` with the ranks' particle size, ranges and
    options, ``colours`` whether the sets carry colour values (every rank alike)."""
    info = comm.allgather((sets[0].sigma, sets[0].scalar_range, sets[0].options,
                           sets[0].colour_range) if sets else None)
    sigma, scalar_range, options, colour_range = next(i for i in info if i is not None)
    colours = colour_range is not None
    template = sets[0] if sets else ParticleSet(
        np.zeros((0, 3), np.float32), np.zeros(0, np.float32), np.zeros(0, np.uint32),
        np.zeros(members + 1, np.int64), sigma, scalar_range, {}, dict(options),
        first_member=first_member, colour_scalars=np.zeros(0, np.float32) if colours else None,
        colour_range=colour_range)
    return template, colours, sigma, options


def _counts(sets, repetitions: int) -> np.ndarray:
    """Particles per member over this rank's sets."""
    c = np.zeros(repetitions, dtype=np.int64)
    for s in sets:
        c += np.diff(s.member_offsets)
    return c


def exchange(sets, repetitions: int, comm, template: ParticleSet | None,
             window: range | None = None, colours: bool = False) -> tuple:
    """Move every particle to the rank that owns its member (one Alltoallv per array): this
    rank's members as one ParticleSet, and the bytes it sent. The sets hold members ``window``
    (default: all ``repetitions``) of the ensemble; with ``colours`` (every rank alike) their
    colour values move too."""
    from mpi4py import MPI

    size, rank = comm.Get_size(), comm.Get_rank()
    window = window if window is not None else range(repetitions)
    if size == 1 and len(sets) == 1:
        return sets[0], 0  # one process holds every member already
    w0 = window.start

    def clip(r):
        own = member_range(repetitions, r, size)
        return range(max(own.start, window.start), max(min(own.stop, window.stop), max(own.start, window.start)))

    owned = [clip(r) for r in range(size)]
    counts = np.zeros(len(window), dtype=np.int64)
    for st in sets:
        counts += np.diff(st.member_offsets)
    # Per destination, set by set: the particles of its members, a contiguous run of each set
    # (members are stored in order); each member's particles come set after set from here,
    # so member m's particles from this rank are the runs of m of every set, in set order.
    send_n = np.array([sum(int(counts[m - w0]) for m in owned[r]) for r in range(size)], dtype=np.int64)
    recv_n = np.empty(size, dtype=np.int64)
    comm.Alltoall(send_n, recv_n)
    all_counts = np.empty((size, len(window)), dtype=np.int64)
    comm.Allgather(counts, all_counts)

    def pack(name, dtype, width):
        parts = []
        for r in range(size):
            for m in owned[r]:
                for st in sets:
                    parts.append(getattr(st, name)[st.member(m - w0)])
        flat = np.concatenate(parts) if parts else np.zeros((0, width) if width > 1 else 0, dtype)
        return np.ascontiguousarray(flat, dtype=dtype).reshape(-1)

    out = {}
    sent = 0
    mine = owned[rank]
    total = int(recv_n.sum())
    arrays_moved = [("positions", np.float32, 3), ("scalars", np.float32, 1),
                    ("normal_codes", np.uint32, 1)]
    if colours:
        arrays_moved.append(("colour_scalars", np.float32, 1))
    for name, dtype, width in arrays_moved:
        buf = pack(name, dtype, width)
        recv = np.empty(total * width, dtype=dtype)
        comm.Alltoallv([buf, send_n * width, MPI._typedict[np.dtype(dtype).char]],
                       [recv, recv_n * width, MPI._typedict[np.dtype(dtype).char]])
        sent += buf.nbytes
        out[name] = recv.reshape(-1, 3) if width == 3 else recv
    # Received: from each source rank, its particles of my members, member by member. Member
    # m of mine: the source ranks' parts of m, in rank order.
    src_start = np.concatenate([[0], np.cumsum(recv_n)])[:-1]
    pieces = {name: [] for name in out}
    sizes = []
    for m in mine:
        n_m = 0
        for r in range(size):
            before = int(all_counts[r, mine.start - w0:m - w0].sum())
            a = int(src_start[r]) + before
            k = int(all_counts[r, m - w0])
            for name in out:
                pieces[name].append(out[name][a:a + k])
            n_m += k
        sizes.append(n_m)
    arrays = {name: (np.concatenate(v) if v else out[name][:0]) for name, v in pieces.items()}
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64) if mine else np.zeros(1, np.int64)
    t = template
    options = dict(t.options) if t is not None else {}
    sigma = t.sigma if t is not None else 1.0
    scalar_range = t.scalar_range if t is not None else (0.0, 1.0)
    member = ParticleSet(np.ascontiguousarray(arrays["positions"]).reshape(-1, 3),
                         arrays["scalars"], arrays["normal_codes"], offsets, sigma, scalar_range,
                         {}, options, first_member=mine.start,
                         colour_scalars=arrays.get("colour_scalars"),
                         colour_range=t.colour_range if t is not None and colours else None)
    return member, sent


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

        self.comm = comm = _comm(comm)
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
        template, colours, self.particle_size, _ = _template(sets, comm, repetitions)
        sets = sets or [template]
        t0 = time.perf_counter()
        if distribution == "gather":
            self.mine, self.sent_bytes = _gather(sets, repetitions, comm, template, colours)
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
            from .camera import Camera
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


def _gather(sets, repetitions, comm, template, colours: bool = False) -> tuple:
    """The baseline: every particle to rank 0 (members in order), nothing elsewhere."""
    size, rank = comm.Get_size(), comm.Get_rank()
    if size == 1:
        return exchange(sets, repetitions, comm, template, colours=colours)
    # Rank 0 owns every member: an exchange where the other ranks own none.
    counts = _counts(sets, repetitions)
    local = []
    for m in range(repetitions):
        for s in sets:
            local.append((m, s))
    arrays = {}
    sent = 0
    for name in ("positions", "scalars", "normal_codes") + (("colour_scalars",) if colours else ()):
        parts = [getattr(s, name)[s.member(m)] for m, s in local]
        buf = np.concatenate(parts) if parts else getattr(sets[0], name)[:0]
        sent += buf.nbytes if rank else 0
        arrays[name] = comm.gather(buf, root=0)
    all_counts = comm.gather(counts, root=0)
    colour_range = template.colour_range if colours else None
    if rank != 0:
        empty = ParticleSet(template.positions[:0], template.scalars[:0], template.normal_codes[:0],
                            np.zeros(1, np.int64), template.sigma, template.scalar_range, {},
                            dict(template.options), first_member=0,
                            colour_scalars=np.zeros(0, np.float32) if colours else None,
                            colour_range=colour_range)
        return empty, sent
    starts = [np.concatenate([[0], np.cumsum(c)]) for c in all_counts]
    pieces = {name: [] for name in arrays}
    sizes = []
    for m in range(repetitions):
        for r in range(size):
            a, b = int(starts[r][m]), int(starts[r][m + 1])
            for name in arrays:
                pieces[name].append(arrays[name][r][a:b])
        sizes.append(sum(int(c[m]) for c in all_counts))
    cat = {name: np.concatenate(v) for name, v in pieces.items()}
    return ParticleSet(cat["positions"].reshape(-1, 3), cat["scalars"], cat["normal_codes"],
                       np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64), template.sigma,
                       template.scalar_range, {}, dict(template.options), first_member=0,
                       colour_scalars=cat.get("colour_scalars"), colour_range=colour_range), sent


def scene_parts(scene, comm) -> tuple:
    """This rank's meshes for a :class:`pbvr.scene.Scene`: its block of the pieces of a mesh
    in pieces (cells without global ids numbered across the ranks in piece order), or its
    ranges of the cells of a single mesh: read alone from a .vtu of raw appended arrays
    (the file memory-mapped; no rank holds the whole), else read whole and cut. Returns
    ``(parts, source)``."""
    from mpi4py import MPI

    from .io.pieces import piece_files, read_piece_block

    rank, size = comm.Get_rank(), comm.Get_size()
    if scene.pieces() is not None:
        block = member_range(len(piece_files(scene.input)), rank, size)
        parts = _agreed(comm, lambda: read_piece_block(scene.input, block, time_step=scene.time_step))
        cells = np.array([sum(p.n_cells for p in parts)], dtype=np.int64)
        first = np.zeros(1, dtype=np.int64)
        comm.Exscan(cells, first, op=MPI.SUM)
        if rank == 0:
            first[0] = 0  # Exscan leaves rank 0's buffer undefined
        for p in parts:
            if getattr(p, "numbered", False):
                p.cell_ids = p.cell_ids + np.uint64(first[0])
        if scene.cell_zones:
            # Each rank keeps its pieces' shares of the zones (their cells' global ids, given
            # above, key the random streams as in one process); a zone no rank's pieces have
            # is the same one-line error on every rank.
            from .scene import check_zones_found, zone_shares

            seen, found = set(), set()
            parts = list(zone_shares(parts, scene.cell_zones, seen, found))
            check_zones_found(scene.cell_zones, set().union(*comm.allgather(seen)),
                              set().union(*comm.allgather(found)), str(scene.input))
        return parts, str(scene.input)
    ranged = _ranged_vtu(scene)
    if ranged is not None:
        if scene.cell_zones:
            raise OptionError(f"{scene.input}: --cell-zone selects cells of a mesh with cell "
                              f"zones; a .vtu read in ranges has none")
        # Each rank maps the file and reads only its ranges of cells and the points they use.
        from .io.joining import GLOBAL_ID_ARRAYS, adopt_global_ids

        k = RANGES_PER_RANK * size
        n = ranged.n_cells
        edges = [i * n // k for i in range(k + 1)]
        mine = [(edges[i], edges[i + 1]) for i in range(rank, k, size) if edges[i + 1] > edges[i]]
        part = _agreed(comm, lambda: ranged.read_cells(mine) if mine else None)
        if part is None:
            return [], str(ranged.path)
        if any(e.get("Name") in GLOBAL_ID_ARRAYS for e in ranged.pieces[0].iter("DataArray")):
            part = adopt_global_ids(part)
        part.source = f"{ranged.path} ({part.n_cells:,} of its cells)"
        return [part], str(ranged.path)
    mesh = _agreed(comm, scene.load_mesh)
    return [mesh_part(mesh, cell_range(mesh.n_cells, rank, size))], mesh.source


def _agreed(comm, work):
    """``work()`` (no collective inside) on every rank; if it fails on any rank, the error is
    raised on every rank (the first failing rank's message), so that no rank goes on into a
    collective that a failed one never joins (the viewer's ranks then stay in step)."""
    from .errors import PbvrError

    try:
        out, error = work(), None
    except PbvrError as e:
        out, error = None, e
    reports = comm.allgather(None if error is None else (isinstance(error, FormatError), str(error)))
    first = next((r for r in reports if r is not None), None)
    if first is None:
        return out
    if error is not None:
        raise error
    raise (FormatError if first[0] else OptionError)(first[1])


def _ranged_vtu(scene):
    """The input's :class:`~pbvr.io.vtu.VtuFile` when it is a single .vtu that can be read
    by cell ranges (one piece of raw appended arrays), else None."""
    from .io.vtu import open_vtu

    if scene.input is None or scene.q or scene.tetrahedra or scene.time_step is not None:
        return None
    path = Path(scene.input)
    if path.suffix.lower() != ".vtu" or not path.is_file():
        return None
    vtu = open_vtu(path)
    return vtu if vtu.ranged() else None


def global_bounds(parts, comm) -> tuple:
    """The bounds of every rank's parts (an Allreduce)."""
    from mpi4py import MPI

    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for p in parts:
        if p.n_cells:
            a, b = p.bounds()
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    comm.Allreduce(MPI.IN_PLACE, lo, op=MPI.MIN)
    comm.Allreduce(MPI.IN_PLACE, hi, op=MPI.MAX)
    return lo, hi


def surfaces_of_parts(texts, parts, field: str, comm, *, colour_field: str | None = None,
                      clip=None, threads: int = 0) -> list:
    """The surfaces of the scene texts ``texts`` (``--surface`` / ``--isosurface`` specs) for a
    mesh held in ``parts`` by the ranks of ``comm``, whole on every rank (each rank draws all
    of them into its members; docs/CONVENTIONS.md item 22); coloured by ``colour_field`` (else
    ``field``) where a spec says ``field``:

    - ``boundary``: each rank keys the external faces of its parts by their corners; the keys
      of all ranks are gathered to every rank (96 bytes an external face of every part), the
      faces no other part has are the mesh's boundary, and each rank tessellates its own (one
      subdivision count for all, the largest any rank needs);
    - isosurfaces and the cut faces of ``clip``'s planes: each rank marches its cells;
    - side sets and patches: the shares the ranks' parts have (a decomposed OpenFOAM case's
      processors each hold their part of a patch);
    - files: read by every rank.

    The triangles each rank made are then gathered to all and joined in rank order."""
    from mpi4py import MPI

    from . import surfaces as S
    from .surface_spec import build, kept_by_planes, no_set_error, parse_surface, set_of_parts

    shown = colour_field or field
    out = []
    for text in texts:
        spec = parse_surface(text)
        if spec.kind == "file":
            out.append(build(spec, None, field))
            continue
        by_field = spec.colour is None
        own = [p for p in parts if p.n_cells]
        if spec.kind in ("sideset", "patch"):
            mine = set_of_parts(spec, parts, shown if by_field else None)
            if not comm.allreduce(mine is not None, op=MPI.LOR):
                raise no_set_error(spec)
            mine = mine if mine is not None else S.join_surfaces([], spec.label)
        elif spec.kind == "boundary":
            mine = _boundary_of_parts(parts, shown if by_field else None, comm, threads)
        elif spec.kind == "clip":
            planes = [] if clip is None else list(clip.planes)
            if not planes:
                raise OptionError("--surface clip: there is no --clip-plane or --clip-box to show")
            mine = S.join_surfaces([kept_by_planes(S.plane_section(p, pt, n, shown, threads=threads), clip, k)
                                    for p in own for k, (pt, n) in enumerate(planes)], spec.label)
        else:  # isosurface
            by = colour_field if by_field else None
            mine = S.join_surfaces([S.isosurface(p, field, spec.target, colour_field=by, threads=threads)
                                    for p in own], spec.label)
        pieces = [m for m in comm.allgather(_surface_arrays(mine)) if len(m[0])]
        whole = S.join_surfaces([S.Surface(*m) for m in pieces], spec.label) if pieces \
            else mine
        out.append(whole.with_style(alpha=spec.alpha, colour=spec.colour, name=spec.label))
    return out


def _surface_arrays(surf) -> tuple:
    """What a rank sends of its share of a surface."""
    return (surf.positions, surf.triangles, surf.normals, surf.scalars)


def _boundary_of_parts(parts, field, comm, threads: int):
    """This rank's share of the boundary of the mesh held by all ranks (see
    :func:`surfaces_of_parts`), as :func:`pbvr.surfaces.boundary_of_pieces` finds it for
    pieces read by one process."""
    from mpi4py import MPI

    from . import _core
    from . import surfaces as S

    cells, faces, keys, types = [], [], [], []
    parts = [p for p in parts if p.n_cells]  # (a rank may hold no cells: its keys are none)
    for p in parts:
        c, f, key = _core.external_face_keys(p.core(), threads=int(threads))
        cells.append(c)
        faces.append(f)
        keys.append(np.asarray(key, dtype=np.float64).reshape(len(c), 12))
        types.append(np.asarray(p.cell_types)[c])
    # Keys: (n, 12) float64, a face's sorted distinct corner coordinates (+inf padded).
    local = np.concatenate(keys) if keys else np.zeros((0, 12))
    every = comm.allgather(local)
    before = sum(len(k) for k in every[:comm.Get_rank()])
    allkeys = np.ascontiguousarray(np.concatenate(every))
    rows = allkeys.view(np.dtype((np.void, allkeys.dtype.itemsize * 12))).reshape(-1)
    _, inverse, counts = np.unique(rows, return_inverse=True, return_counts=True)
    once = (counts[inverse.reshape(-1)] == 1)[before:before + len(local)]
    ends = np.cumsum([0] + [len(c) for c in cells])
    kept = [once[a:b] for a, b in zip(ends[:-1], ends[1:])]
    need = S.subdivisions_needed(np.concatenate([t[m] for t, m in zip(types, kept)]) if kept else [],
                                 np.concatenate([f[m] for f, m in zip(faces, kept)]) if kept else [])
    subdivisions = comm.allreduce(need if any(m.any() for m in kept) else 1, op=MPI.MAX)
    shares = [S.faces_surface(p, c[m], f[m], field, subdivisions=subdivisions, threads=threads)
              for p, c, f, m in zip(parts, cells, faces, kept) if m.any()]
    return S.join_surfaces(shares, "boundary")


def member_block(parts, field, transfer, *, comm=None, **sampling) -> tuple:
    """This rank's block of members of the whole mesh (sampled by every rank in its cells and
    exchanged), and the sampling stats summed over the ranks: what `pbvr sample` under MPI
    writes, each rank its part."""
    comm = _comm(comm)
    repetitions = int(sampling.get("repetitions", defaults.DEFAULT_REPETITIONS))
    sets, _, _ = sample_parts(parts, field, transfer, comm=comm, **sampling)
    template, colours, _, options = _template(sets, comm, repetitions)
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


# --- the viewer over MPI: rank 0 serves the page, every rank draws its members --------------

class RankState:
    """What each rank keeps for the viewer: its parts of the mesh, its members' particles and
    a renderer of its own members."""

    def __init__(self, parts, comm):
        self.parts, self.comm = parts, comm
        self.sets: list = []
        self.local = None
        self.view = None
        self.surfaces: list = []

    def load(self, scene_dict: dict) -> None:
        """Collective: this rank's parts of the scene's mesh (another time step), read anew;
        the particles and surfaces of the old ones are dropped."""
        from .scene import Scene

        self.parts, _ = scene_parts(Scene.from_dict(scene_dict), self.comm)
        self.sets, self.surfaces = [], []

    def make_surfaces(self, scene_dict: dict) -> list:
        """Collective: the scene's surfaces, whole on every rank (:func:`surfaces_of_parts`),
        kept for the draws that follow."""
        from .scene import Scene

        scene = Scene.from_dict(scene_dict)
        self.surfaces = []
        if scene.surfaces:
            field = summary(self.parts, scene.field, self.comm)[0]
            self.surfaces = surfaces_of_parts(scene.surfaces, self.parts, field, self.comm,
                                              threads=scene.threads,
                                              colour_field=scene.colour_field, clip=scene.clip)
        return self.surfaces

    def sample(self, scene_dict: dict, total: int, a: int, b: int) -> int:
        """Collective: members ``a..b-1`` sampled by every rank in its cells and moved to their
        owners; returns the particles the ranks hold in all."""
        from .scene import Scene

        scene = Scene.from_dict(scene_dict)
        comm = self.comm
        if a == 0:
            self.sets = []
        field, bounds, scalar_range = _field_and_range(self.parts, scene.field, scene.scalar_range,
                                                       comm)
        sigma, dt, _ = defaults.parameters(bounds, scene.particle_size, scene.unit_distance,
                                           scene.size, scene.projection, scene.subpixel)
        extra = _clip_colour(self.parts, comm, scene.clip, scene.colour_field, scene.colour_range)
        sets = [sample(p, field, scene.transfer, repetitions=total, members=range(a, b),
                       scalar_range=scalar_range, particle_size=sigma, unit_distance=dt,
                       size=scene.size, projection=scene.projection, sampler=scene.sampler,
                       seed=scene.seed, subpixel=scene.subpixel, threads=scene.threads,
                       warn_skipped=False, **extra)
                for p in self.parts if p.n_cells]
        for st in sets:
            st.options["bounds"] = (tuple(map(float, bounds[0])), tuple(map(float, bounds[1])))
        template, colours, _, _ = _template(sets, comm, b - a, first_member=a)
        mine, _ = exchange(sets or [template], total, comm, template, window=range(a, b),
                           colours=colours)
        self.sets.append(mine)
        return comm.allreduce(len(mine))

    def draw(self, view: dict, done: int, end: int, target=None):
        """Collective: each rank adds its members ``done..end-1`` to its film; the films are
        summed into ``target`` (rank 0's display renderer)."""
        from .camera import Camera
        from .scene import Scene

        scene = Scene.from_dict(view["scene"])
        camera = Camera.from_dict(view["camera"])
        if self.local is None:
            # Squared sums too: the noise estimate of the reduced film (8 bytes a pixel more
            # in the reduction).
            self.local = Renderer(scene.transfer, camera=camera, size=tuple(view["size"]),
                                  threads=scene.threads, estimate_noise=True)
        if done == 0:
            self.local.reset(scene.transfer, camera=camera, size=tuple(view["size"]),
                             background=scene.background, shading=scene.shading,
                             projection=scene.projection, surfaces=self.surfaces)
        for part in self.sets:
            lo, hi = max(part.first_member, done), min(part.members.stop, end)
            self.local.add(part, range(lo, max(lo, hi)))
        self._reduce(self.local, target)

    def still(self, view: dict, target=None) -> None:
        """Collective: every member held drawn by its rank into a film of ``view``'s size (a
        PNG larger than the view), summed into ``target`` (rank 0's renderer of that size)."""
        from .camera import Camera
        from .scene import Scene

        scene = Scene.from_dict(view["scene"])
        r = Renderer(scene.transfer, camera=Camera.from_dict(view["camera"]),
                     size=tuple(view["size"]), background=scene.background, shading=scene.shading,
                     projection=scene.projection, threads=scene.threads, surfaces=self.surfaces)
        r.prepare(self.sets[0])
        for part in self.sets:
            r.add(part)
        self._reduce(r, target)

    def _reduce(self, renderer, target) -> None:
        reduce_films(renderer, self.comm, target)


def reduce_films(renderer, comm, target) -> int:
    """The films of every rank's ``renderer`` (their integer sums, and squared sums where
    they track noise) summed exactly (``MPI.SUM``) into ``target`` on rank 0 (None on the
    others), with the member ranges of all. Returns the bytes of this rank's sums."""
    from mpi4py import MPI

    sums, squares, ranges = renderer.film_arrays()
    root = comm.Get_rank() == 0
    total = np.empty_like(sums) if root else None
    comm.Reduce(sums, total, op=MPI.SUM, root=0)
    total_sq = None
    if squares is not None:
        total_sq = np.empty_like(squares) if root else None
        comm.Reduce(np.ascontiguousarray(squares), total_sq, op=MPI.SUM, root=0)
    all_ranges = comm.gather(ranges, root=0)
    if root and target is not None:
        target.set_film_arrays(total, total_sq, [rg for rs in all_ranges for rg in rs])
    return sums.nbytes


def render_to_noise(scene, parts, comm, bounds, on_frame=None) -> dict:
    """`--target-noise` over the ranks: members sampled in the chunks of one process
    (:func:`pbvr.progressive.sampling_chunks`) by every rank in its cells and moved to their
    owners, drawn batch by batch as :func:`pbvr.progressive.progressive` draws them (the
    batches of :func:`pbvr.progressive._next_target`), the films and their squared sums
    reduced to rank 0 after each batch, whose noise estimate (broadcast) decides the next:
    the members, estimate and image of one process. ``scene``: the
    :class:`pbvr.scene.Scene` (its ``members`` the cap); ``on_frame(members, particles,
    estimate)`` is called on rank 0 after each batch. Returns ``{"image" (rank 0, else
    None), "members", "noise_estimate", "particles" (drawn, all ranks), "seconds"}``."""
    import json
    import time

    from .progressive import _next_target, sampling_chunks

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
    end = _next_target(0, None, goal, cap)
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
        end = _next_target(done, estimate, goal, cap)
    return {"image": target.image() if rank == 0 else None, "members": done,
            "noise_estimate": estimate, "particles": particles, "seconds": seconds,
            "surfaces": state.surfaces}


#: A streamed Z-buffer entry as it travels between ranks: depth bits and colour code, packed
#: (12 bytes), so that a reduction cut into segments never splits an entry.
STREAM_KEY = np.dtype([("depth", "<u4"), ("code", "<u8")], align=False)


def _nearest(inbuf, outbuf, datatype) -> None:
    """The reduction of streamed Z-buffers (``MPI.Op``): per entry the smaller ``(depth,
    code)`` pair, the rule of the rasterisers (render/stream.rs); commutative and
    associative (a minimum over a total order), so any reduction tree gives one result."""
    a = np.frombuffer(inbuf, STREAM_KEY)
    b = np.frombuffer(outbuf, STREAM_KEY)
    take = (a["depth"] < b["depth"]) | ((a["depth"] == b["depth"]) & (a["code"] < b["code"]))
    b[take] = a[take]


def render_streamed(scene, parts, comm, bounds, *, group: int | None = None,
                    progress=None) -> dict:
    """`--stream` over the ranks: members opened ``group`` at a time (default
    :func:`pbvr.pipeline.stream_group`); each rank samples its cells for them and draws each
    part's particles at once into the group's Z-buffers (12 bytes per pixel and member), the
    buffers are reduced to rank 0 by the nearest entry (:func:`_nearest`), which closes the
    group into its film. No rank holds a particle set; the image is the single process's
    (the minimum does not depend on how the cells are cut). ``scene``: the
    :class:`pbvr.scene.Scene`; ``bounds``: the whole mesh's. Returns ``{"image" (rank 0, else
    None), "particles" (all ranks), "passes", "group", "buffer_bytes", "seconds"}``."""
    import time

    from mpi4py import MPI

    from .pipeline import stream_group

    rank = comm.Get_rank()
    field, _, scalar_range = _field_and_range(parts, scene.field, scene.scalar_range, comm)
    sigma, dt, _ = defaults.parameters(bounds, scene.particle_size, scene.unit_distance,
                                       scene.size, scene.projection, 1)
    extra = _clip_colour(parts, comm, scene.clip, scene.colour_field, scene.colour_range)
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
    nearest = MPI.Op.Create(_nearest, commute=True)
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
            comm.Reduce([keys, key_type], [total, key_type] if rank == 0 else None, op=nearest,
                        root=0)
            if rank == 0:
                renderer.set_stream_keys(total["depth"], total["code"], sigma)
                renderer.end_stream()
            seconds["reduce"] += time.perf_counter() - t0
            passes += 1
            if progress is not None and rank == 0:
                progress(f"members {a}..{b - 1} of {reps} ({time.perf_counter() - t_start:.1f} s)")
    finally:
        nearest.Free()
        key_type.Free()
    return {"image": renderer.image() if rank == 0 else None,
            "particles": comm.allreduce(particles), "passes": passes, "group": group,
            "buffer_bytes": STREAM_KEY.itemsize * scene.size[0] * scene.size[1] * group,
            "seconds": seconds, "surfaces": surfaces}


def serve_worker(parts, comm) -> None:
    """The loop of the ranks other than 0 under `mpiexec pbvr view`: do what rank 0 asks. A
    pbvr error in a step (a bad setting on the page: a constant field without a range, say)
    is the same on every rank, decided by the reduced values or agreed (:func:`_agreed`):
    rank 0 shows it on the page and the ranks wait for the next step; any other error ends
    every rank."""
    from .errors import PbvrError

    state = RankState(parts, comm)
    steps = {"sample": state.sample, "surfaces": state.make_surfaces, "draw": state.draw,
             "still": state.still, "load": state.load}
    while True:
        cmd = comm.bcast(None, root=0)
        if cmd[0] == "stop":
            return
        try:
            steps[cmd[0]](*cmd[1:])
        except PbvrError:
            continue
