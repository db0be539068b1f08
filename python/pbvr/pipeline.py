"""Sampling streamed by piece: a mesh in pieces is read and sampled one piece at a time;
rendering streamed too (:func:`render_streamed`), so that no particle set is held.

A first pass over the pieces (:class:`PiecesSummary`, holding one piece at a time) fixes
what the whole mesh decides: bounds (hence the default particle size, unit distance and
camera) and the field's range. Each piece is then sampled with those values and its global
cell ids, so its particles are exactly the whole mesh's particles in its cells
(docs/CONVENTIONS.md item 8). :func:`sample_pieces` either joins them into one set (member
``m`` of the whole = member ``m`` of every piece, in piece order) or hands each piece's set
to a ``sink`` and keeps nothing, so memory holds one piece and its particles.
"""

from __future__ import annotations

import time

import numpy as np

from . import defaults
from .api import sample
from .defaults import DEFAULT_REPETITIONS, DEFAULT_SAMPLER, DEFAULT_SIZE
from .errors import MeshError, OptionError, warn_invalid_cells
from .particles import ParticleSet
from .plan.extent import Extent
from .transfer import TransferFunction


class PiecesSummary:
    """One pass over the pieces of a mesh (holding one piece at a time): their
    :class:`~pbvr.plan.Extent` merged (cell and point counts, bounds, every field's role and
    range), which fixes the defaults (field, particle size, unit distance, scalar range,
    camera) for sampling the pieces one by one. The default field is the whole mesh's
    (decided over every piece, as on N ranks), not the first piece's."""

    def __init__(self, pieces, field: str | None = None, source: str = "<pieces>",
                 all_fields: bool = False, specs=()):
        self.source = source
        self.pieces = 0
        #: Cells of types pbvr does not read, by type name (summed over the pieces).
        self.skipped: dict = {}
        extent = Extent()
        want = tuple(s for s in (field, *specs) if s)
        for piece in pieces:
            self.pieces += 1
            for name, n in (getattr(piece, "skipped", None) or {}).items():
                self.skipped[name] = self.skipped.get(name, 0) + n
            extent = extent.merge(Extent.of_mesh(piece, want))
        self.extent = extent.with_source(source)
        self.n_cells, self.n_points = self.extent.n_cells, self.extent.n_points
        if self.n_cells == 0:
            raise MeshError(f"{source}: the pieces hold no cells")
        self.field = field if field is not None else self.extent.default_field()
        #: ``[(kind, name, components)]`` of the fields every piece with cells holds.
        self.fields = [(f.location, f.name, f.components) for f in self.extent.fields]
        #: With ``all_fields``: name -> (min, max) of every field (vectors: the magnitude),
        #: or None where it holds NaN/Inf.
        self.field_ranges: dict = {}
        if all_fields:
            for f in self.extent.fields:
                self.field_ranges[f.name] = None if f.nonfinite else (f.lo, f.hi)
        self.scalar_range = self.extent.field_range(self.field)

    def bounds(self):
        return self.extent.bounds()

    def cell_type_counts(self) -> dict:
        return self.extent.cell_type_counts()


def summary_range(summary, field, scalar_range, source=None) -> tuple:
    """The scalar range of sampling the pieces: :func:`pbvr.defaults.range_rule` over the
    field's range over every piece (the rule of a mesh read whole)."""
    lo, hi = summary.scalar_range
    return defaults.range_rule(lo, hi, source or summary.source, field or summary.field,
                               scalar_range, named=field is not None)


def sample_pieces(pieces, field: str | None = None, transfer: TransferFunction | None = None, *,
                  summary: PiecesSummary | None = None, scalar_range=None,
                  repetitions: int = DEFAULT_REPETITIONS, members=None, subpixel: int = 1,
                  sampler: str = DEFAULT_SAMPLER, seed: int = 0, particle_size=None,
                  unit_distance=None, size=DEFAULT_SIZE, projection: str = "perspective",
                  threads: int = 0, max_particles: int | None = None,
                  sink=None, progress=None, warn_invalid: bool = True, clip=None,
                  colour_field: str | None = None, colour_range=None) -> ParticleSet | dict:
    """:func:`pbvr.sample` for a mesh given as pieces, read and sampled one piece at a time.

    ``pieces()`` returns a fresh iterator over the pieces (each with its global cell ids, as
    :func:`pbvr.io.read_pieces` gives them). The defaults come from the whole mesh (one pass,
    or ``summary``), so the members hold the same particles as sampling the joined mesh, and
    render the same image; only the order of the particles within a member differs.

    Without ``sink`` the pieces' sets are joined into one; the memory guard
    (``max_particles``) counts the whole set, so a run that would not fit stops at the piece
    that passes the limit. With ``sink``, each piece's set is passed to ``sink(particles)``
    as soon as it is sampled and dropped: the guard then counts one piece, and the return
    value is the summed sampling stats.

    ``progress(text)``, when given, is told of each piece: its cells, the seconds to read and
    to sample it, and the rates.

    ``clip`` and ``colour_field`` as for :func:`pbvr.sample`; the colour map spans
    ``colour_range``, by default the colour field's range over every piece (the pieces are then
    read once more for it).
    """
    summary = summary or PiecesSummary(pieces(), field, specs=(colour_field,))
    scalar_range = summary_range(summary, field, scalar_range)
    field = field or summary.field
    bounds = summary.bounds()
    # The whole mesh's defaults, fixed for every piece.
    sigma, dt, _ = defaults.parameters(bounds, particle_size, unit_distance, size, projection,
                                       subpixel)
    limit = defaults.max_particles() if max_particles is None else int(max_particles)
    extra = {}
    if clip is not None:
        extra["clip"] = clip
    if colour_field is not None:
        extra.update(colour_field=colour_field,
                     colour_range=pieces_colour_range(pieces, colour_field, colour_range,
                                                      summary.source, summary))
    kept = 0
    parts = []
    stats: dict = {}
    count = summary.pieces
    timings: list = []
    t_read = time.perf_counter()
    for k, piece in enumerate(pieces()):
        t_sample = time.perf_counter()
        if piece.n_cells == 0:
            t_read = time.perf_counter()
            continue
        part = sample(piece, field, transfer, scalar_range=scalar_range,
                      repetitions=repetitions, members=members, subpixel=subpixel,
                      sampler=sampler, seed=seed, particle_size=sigma, unit_distance=dt,
                      size=size, projection=projection, threads=threads,
                      max_particles=limit if sink is not None else limit - kept,
                      warn_skipped=False, **extra)
        for key, v in part.stats.items():
            stats[key] = stats.get(key, 0) + v
        now = time.perf_counter()
        read_s, sample_s = t_sample - t_read, now - t_sample
        timings.append((read_s, sample_s))
        if progress is not None:
            progress(f"piece {k + 1}/{count}: {piece.n_cells / 1e6:,.2f} M cells read in "
                     f"{read_s:.2f} s ({piece.n_cells / max(read_s, 1e-9) / 1e6:,.1f} M cells/s), "
                     f"{len(part) / 1e6:,.2f} M particles sampled in {sample_s:.2f} s "
                     f"({len(part) / max(sample_s, 1e-9) / 1e6:,.1f} M/s)")
        part.options["bounds"] = (tuple(map(float, bounds[0])), tuple(map(float, bounds[1])))
        if sink is not None:
            sink(part)
        else:
            kept += len(part)
            parts.append(part)
        t_read = time.perf_counter()
    if warn_invalid:
        warn_invalid_cells(summary.source, stats)
    if sink is not None:
        stats["read_seconds"] = sum(r for r, _ in timings)
        stats["sample_seconds"] = sum(s for _, s in timings)
        return stats
    held = parts[0].repetitions
    # Member m of the whole: member m of every piece, in piece order.
    arrays = {}
    coloured = colour_field is not None
    for name in ("positions", "scalars", "normal_codes") + (("colour_scalars",) if coloured else ()):
        arrays[name] = np.concatenate([getattr(p, name)[p.member(m)] for m in range(held)
                                       for p in parts])
    sizes = np.array([[p.member_offsets[m + 1] - p.member_offsets[m] for p in parts]
                      for m in range(held)]).sum(axis=1)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    options = dict(parts[0].options)
    options["pieces"] = summary.pieces
    # Seconds spent reading and sampling, summed over the pieces.
    options["read_seconds"] = sum(r for r, _ in timings)
    options["sample_seconds"] = sum(s for _, s in timings)
    return ParticleSet(arrays["positions"], arrays["scalars"], arrays["normal_codes"], offsets,
                       parts[0].sigma, tuple(scalar_range), stats, options,
                       first_member=parts[0].first_member,
                       colour_scalars=arrays.get("colour_scalars"),
                       colour_range=parts[0].colour_range if coloured else None)


def pieces_colour_range(pieces, colour_field: str, colour_range=None, source="<pieces>",
                        summary: PiecesSummary | None = None) -> tuple:
    """The range the colour map spans over a colour field of a mesh in pieces: ``colour_range``,
    else the field's min..max over every piece (:func:`pbvr.plan.colour_range`: from
    ``summary``'s extent where it took the colour field's range, else one more read of the
    pieces), as :func:`pbvr.sample` takes it for a mesh read whole."""
    from .plan.resolve import colour_range as rule

    if colour_range is not None:
        return defaults.check_range(colour_range)
    extent = summary.extent if summary is not None else None
    if extent is None or not extent.has_range(colour_field):
        extent = Extent.of_parts((p for p in pieces()), (colour_field,), source=source)
    return rule(extent, colour_field)


def stream_group(repetitions: int, size, budget: int | None = None) -> int:
    """Members drawn per pass of :func:`render_streamed`: as many as fit in ``budget`` bytes of
    Z-buffers (12 bytes per pixel and member; default :data:`defaults.STREAM_BUFFER_BYTES`),
    at least one."""
    budget = defaults.STREAM_BUFFER_BYTES if budget is None else int(budget)
    per_member = 12 * int(size[0]) * int(size[1])
    return int(max(1, min(repetitions, budget // per_member)))


def render_streamed(pieces, field: str | None = None, transfer: TransferFunction | None = None,
                    *, summary: PiecesSummary | None = None, scalar_range=None,
                    repetitions: int = DEFAULT_REPETITIONS, group: int | None = None,
                    sampler: str = DEFAULT_SAMPLER, seed: int = 0, particle_size=None,
                    unit_distance=None, size=DEFAULT_SIZE, projection: str = "perspective",
                    camera=None, background=(0.0, 0.0, 0.0), shading: bool = True,
                    threads: int = 0, progress=None, subpixel: int = 1, surfaces=(), clip=None,
                    colour_field: str | None = None, colour_range=None) -> tuple:
    """The image of a mesh given as pieces (``pieces()`` a fresh iterator, as for
    :func:`sample_pieces`), rendered without ever holding its particle set: members are
    opened ``group`` at a time (default :func:`stream_group`), every piece is sampled for
    them and its particles drawn at once into their Z-buffers and dropped, and the group is
    closed into the film; a new group reads the pieces again. The image is the one
    :func:`sample_pieces` then :func:`pbvr.render` give, bit for bit (docs/CONVENTIONS.md
    item 19). Memory: one piece, its particles for one group, and 12 bytes per pixel and
    member of the group. ``surfaces`` (:class:`pbvr.surfaces.Surface`) are drawn into every
    member; ``clip`` and ``colour_field`` (``colour_range``) as for :func:`sample_pieces`.
    Returns ``(image, info)`` with the sampling stats, particle count, passes, group and
    seconds."""
    from .renderer import Renderer

    if int(subpixel) != 1:
        raise OptionError("streamed rendering draws at sub-pixel level 1 (ensemble averaging)")
    summary = summary or PiecesSummary(pieces(), field, specs=(colour_field,))
    scalar_range = summary_range(summary, field, scalar_range)
    field = field or summary.field
    repetitions = int(repetitions)
    group = stream_group(repetitions, size) if group is None else int(group)
    if not 1 <= group:
        raise OptionError(f"a streamed group needs at least one member, got {group}")
    shown_range = scalar_range
    if colour_field is not None:
        # The films and Z-buffers see the colour values, over the colour range (taken once
        # here, not by every group's pass).
        colour_range = pieces_colour_range(pieces, colour_field, colour_range, summary.source,
                                           summary)
        shown_range = colour_range
    renderer = Renderer(transfer, camera=camera, size=size, background=background,
                        shading=shading, projection=projection, threads=threads,
                        surfaces=surfaces)
    stats: dict = {}
    particles = 0
    t_sample = t_draw = t_close = 0.0
    peak = 0
    passes = 0

    def sink(part):
        nonlocal particles, t_draw, peak
        t0 = time.perf_counter()
        renderer.stream_add(part)
        t_draw += time.perf_counter() - t0
        particles += len(part)
        peak = max(peak, part.nbytes)

    t_start = time.perf_counter()
    for a in range(0, repetitions, group):
        b = min(repetitions, a + group)
        renderer.begin_stream(range(a, b), scalar_range=shown_range, bounds=summary.bounds())
        buffers = renderer.stream_bytes
        t0 = time.perf_counter()
        got = sample_pieces(pieces, field, transfer, summary=summary, scalar_range=scalar_range,
                            repetitions=repetitions, members=range(a, b), sampler=sampler,
                            seed=seed, particle_size=particle_size, unit_distance=unit_distance,
                            size=size, projection=projection, threads=threads, sink=sink,
                            progress=progress, warn_invalid=a == 0, clip=clip,
                            colour_field=colour_field, colour_range=colour_range)
        t_sample += time.perf_counter() - t0
        for key, v in got.items():
            stats[key] = stats.get(key, 0) + v
        t0 = time.perf_counter()
        renderer.end_stream()
        t_close += time.perf_counter() - t0
        passes += 1
        if progress is not None:
            progress(f"members {a}..{b - 1} of {repetitions}: {particles:,} particles so far, "
                     f"{buffers / 1e6:,.0f} MB of Z-buffers ({time.perf_counter() - t_start:.1f} s)")
    image = renderer.image()
    sigma, dt, _ = defaults.parameters(summary.bounds(), particle_size, unit_distance, size,
                                       projection, 1)
    return image, {"stats": stats, "particles": particles, "passes": passes, "group": group,
                   "buffer_bytes": 12 * int(size[0]) * int(size[1]) * group,
                   "largest_part_bytes": peak, "particle_size": sigma, "unit_distance": dt,
                   "scalar_range": tuple(scalar_range), "field": field,
                   # the drawing of each part happens inside the sampling pass: apart here
                   "sampling_seconds": t_sample - t_draw, "render_seconds": t_draw + t_close,
                   "seconds": time.perf_counter() - t_start}

