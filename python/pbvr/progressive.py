"""Progressive rendering: the paper's level of detail as an image that refines while the user
watches, and rendering to a noise target.

    for frame in pbvr.progressive(mesh, "density", tf, camera=camera, repetitions=144):
        show(frame.image)            # after 1, 2, 4, 8, ... 144 members

Every frame comes from the same film (:class:`pbvr.Renderer`): the image after ``k`` members
has the same bits as :func:`pbvr.render` of those ``k`` members. From a mesh, members are
sampled (``pbvr.sample(..., members=range(a, b))``) in chunks aligned to the exact sampler's
groups of 16 members (:func:`sampling_chunks`: 16, then eight times as many, ...): a sampling
pass over the cells costs nearly as much for one member as for its group, so the first image
waits for one group. When the next frame needs the next chunk, that chunk is sampled on a
worker thread while the caller handles the frame just drawn (shows, encodes or sends it). From a particle set, its members are drawn frame by frame.

With ``target_noise = E`` members are added until the film's noise estimate (the root mean
square over covered pixels of the per-pixel standard error of the ensemble mean,
docs/CONVENTIONS.md item 15) is at most ``E``, with ``repetitions`` as the cap. The estimate
falls as ``1/sqrt(L)`` (the paper's eq. 24), so after each batch the members still needed are
predicted as ``L (estimate / E)^2`` and the next batch goes (a little past) there, growing at
most eightfold per batch.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from .api import sample
from .defaults import MEMBER_GROUP
from .defaults import DEFAULT_REPETITIONS, DEFAULT_SIZE, MAX_REPETITIONS
from .errors import OptionError
from .particles import ParticleSet
from .renderer import Renderer
from .transfer import TransferFunction

#: Members of the first batch when rendering to a noise target (an estimate needs 2).
NOISE_FIRST_BATCH = 4
#: The next batch aims this far past the predicted need (the estimate is itself noisy).
NOISE_MARGIN = 1.05
#: A batch at most multiplies the members by this.
NOISE_MAX_GROWTH = 8


@dataclass
class Frame:
    """One step of a progressive render."""
    #: (height, width, 3) float32, the mean over the members drawn so far.
    image: np.ndarray
    #: Members drawn so far.
    members: int
    #: The film's estimated standard error (None before 2 members or without noise tracking).
    noise_estimate: float | None
    #: Seconds since the start; sampling and drawing seconds so far (sampling overlaps
    #: drawing, so they can add up to more than the elapsed time).
    seconds: float
    sampling_seconds: float
    render_seconds: float
    #: The particles drawn so far.
    particles: int
    #: The options the particles were sampled with (field, range, sizes, seed; as
    #: ``ParticleSet.options``) and the sampling stats summed over the batches.
    options: dict
    sampling_stats: dict


def doubling_schedule(repetitions: int) -> list:
    """Cumulative member counts 1, 2, 4, 8, ... ending at ``repetitions``."""
    out, k = [], 1
    while k < repetitions:
        out.append(k)
        k *= 2
    return out + [repetitions]


def _check_schedule(schedule, repetitions: int) -> list:
    try:
        counts = [int(k) for k in schedule]
    except (TypeError, ValueError):
        raise OptionError(f"a schedule is a sequence of member counts, got {schedule!r}") from None
    if not counts or any(b <= a for a, b in zip(counts, counts[1:])) or counts[0] < 1 \
            or counts[-1] > repetitions:
        raise OptionError(f"a schedule must increase from 1 or more to at most {repetitions} "
                          f"members, got {counts}")
    return counts


def next_target(members: int, estimate: float | None, target: float, cap: int) -> int:
    if estimate is None:
        return min(cap, max(members + 1, NOISE_FIRST_BATCH))
    needed = members * (estimate / target) ** 2 * NOISE_MARGIN
    return int(min(cap, max(members + 1, min(math.ceil(needed), NOISE_MAX_GROWTH * members))))


def progressive(source, field: str | None = None, transfer: TransferFunction | None = None, *,
                camera=None, size=DEFAULT_SIZE, background=(0.0, 0.0, 0.0), shading: bool = True,
                projection: str = "perspective", repetitions: int | None = None,
                schedule=None, target_noise: float | None = None,
                renderer: Renderer | None = None, threads: int = 0, surfaces=(),
                **sampling) -> Iterator[Frame]:
    """Yield a :class:`Frame` after each batch of members.

    ``source`` is a :class:`pbvr.Mesh` (sampled batch by batch; ``field``, ``transfer`` and
    ``sampling`` options as :func:`pbvr.sample` takes them: ``seed``, ``sampler``,
    ``scalar_range``, ``particle_size``, ``unit_distance``, ``subpixel``, ``max_particles``)
    or a :class:`pbvr.ParticleSet` (its members drawn batch by batch). ``repetitions`` is
    the ensemble size (default ``DEFAULT_REPETITIONS``, or all the set's members): the cap
    with ``target_noise``. ``schedule`` gives the cumulative member counts (default 1, 2, 4,
    8, ...). ``renderer`` may be given to keep its buffers between runs (it is cleared first).
    ``surfaces`` (:class:`pbvr.surfaces.Surface`) are drawn into every member.
    """
    transfer = transfer or TransferFunction()
    is_set = isinstance(source, ParticleSet)
    if is_set:
        if sampling or field is not None:
            raise OptionError("a particle set is drawn as it is: sampling options do not apply")
        cap = source.repetitions if repetitions is None else min(int(repetitions), source.repetitions)
    else:
        cap = DEFAULT_REPETITIONS if repetitions is None else int(repetitions)
    if not 1 <= cap <= MAX_REPETITIONS:
        raise OptionError(f"repetition level must be in 1..{MAX_REPETITIONS}, got {cap}")
    if target_noise is not None:
        target_noise = float(target_noise)
        if not (target_noise > 0 and math.isfinite(target_noise)):
            raise OptionError(f"the noise target must be positive, got {target_noise:g}")
        if schedule is not None:
            raise OptionError("give a schedule or a noise target, not both")
        if cap < 2:
            raise OptionError("a noise target needs at least 2 members (--repetitions)")
    counts = None if target_noise is not None else \
        _check_schedule(schedule if schedule is not None else doubling_schedule(cap), cap)
    if renderer is None:
        renderer = Renderer(transfer, camera=camera, size=size, background=background,
                            shading=shading, projection=projection,
                            estimate_noise=target_noise is not None, threads=threads,
                            surfaces=surfaces)
    else:
        renderer.reset(transfer, camera=camera, size=size, background=background,
                       shading=shading, projection=projection, surfaces=surfaces)
        renderer.estimate_noise = renderer.estimate_noise or target_noise is not None
    return _run(source, is_set, field, transfer, cap, counts, target_noise, renderer, threads,
                size, projection, sampling)


#: Each sampling chunk of a progressive run ends at up to this many times the members before it.
CHUNK_GROWTH = 8


def sampling_chunks(repetitions: int) -> list:
    """Member counts at which a progressive run's sampling passes end: one group of the
    exact sampler first (16 members: a pass over the cells costs nearly as much for 1 member
    as for its whole group, whose random numbers it draws anyway), then up to eight times as
    many members each time, a chunk that would leave less than its own size to the last one
    taking the rest (16, 144 for 144 members; 16, 128, 1024 for 1024). Each pass pays the
    per-cell cost once (about 7% of a 144-member pass on the LOx post,
    bench/results/streaming.md), so there are few."""
    out, end = [], min(MEMBER_GROUP, repetitions)
    while True:
        out.append(end)
        if end >= repetitions:
            return out
        end = min(end * CHUNK_GROWTH, repetitions)
        if 2 * end > repetitions:
            end = repetitions

class _Members:
    """The members of a progressive run, sampled (or sliced from a set) in chunks ahead of
    the frames that draw them: ``take(a, b)`` gives ``[(particles, range), ...]`` covering
    members ``a..b-1``, waiting for the chunks still being sampled."""

    def __init__(self, source, is_set, field, transfer, cap, sample_kw, prefetch, pool):
        self.source, self.is_set, self.field, self.transfer = source, is_set, field, transfer
        self.cap, self.kw, self.prefetch, self.pool = cap, dict(sample_kw), prefetch, pool
        self.ends = sampling_chunks(cap)
        self.parts = []        # (particles, members) of the chunks sampled, in order
        self.pending = None    # the chunk being sampled: (future, end)
        self.sampled = 0       # members sampled (or in flight) so far
        self.seconds = 0.0
        self.stats: dict = {} if not is_set else dict(source.stats)
        self.options = dict(source.options) if is_set else None

    def _sample(self, a: int, b: int):
        t0 = time.perf_counter()
        # Skipped cells are reported once, by the first chunk.
        part = sample(self.source, self.field, self.transfer, repetitions=self.cap,
                      members=range(a, b), warn_skipped=a == 0, **self.kw)
        self.seconds += time.perf_counter() - t0
        return part

    def _start_next(self) -> None:
        if self.pending is not None or self.sampled >= self.cap:
            return
        end = next(e for e in self.ends if e > self.sampled)
        a, self.sampled = self.sampled, end
        if self.is_set:
            offset = self.source.first_member
            self._add(self.source, range(offset + a, offset + end))
            return
        if not self.parts:
            # The first chunk, here: it fixes what the others reuse (range, sizes).
            part = self._sample(a, end)
            o = part.options
            self.kw.update(scalar_range=o["scalar_range"], particle_size=o["particle_size"],
                           unit_distance=o["unit_distance"])
            self.field, self.options = o["field"], dict(o)
            self._add(part, part.members)
            return
        self.pending = (self.pool.submit(self._sample, a, end), end)

    def _add(self, part, members) -> None:
        self.parts.append((part, members))
        if not self.is_set:
            for k, v in part.stats.items():
                self.stats[k] = self.stats.get(k, 0) + v

    def _have(self) -> int:
        return self.parts[-1][1].stop - self._first() if self.parts else 0

    def _first(self) -> int:
        return self.source.first_member if self.is_set else 0

    def take(self, a: int, b: int) -> list:
        """The particle sets and member ranges of members ``a..b-1`` (relative indices)."""
        while self._have() < b:
            if self.pending is None:
                self._start_next()
                continue
            future, _ = self.pending
            self.pending = None
            part = future.result()
            self._add(part, part.members)
        first = self._first()
        out = []
        for part, members in self.parts:
            lo, hi = max(members.start, first + a), min(members.stop, first + b)
            if lo < hi:
                out.append((part, range(lo, hi)))
        # Chunks wholly drawn are dropped (memory holds the chunks still needed).
        self.parts = [(p, m) for p, m in self.parts if m.stop > first + b]
        return out

    def prefetch_for(self, end: int) -> None:
        """With a fixed schedule, start sampling the next chunk on the worker if the next
        frame (members ``0..end-1``) needs it: it runs while the caller handles the frame just
        drawn (shows it, encodes it, sends it), and not while this run's own frames are drawn,
        which would only share the cores."""
        if self.prefetch and self._have() < end:
            self._start_next()

    def wait(self) -> None:
        if self.pending is not None:
            self.pending[0].result()
            self.pending = None


def _run(source, is_set, field, transfer, cap, counts, target_noise, renderer, threads, size,
         projection, sampling) -> Iterator[Frame]:
    start = time.perf_counter()
    t_render = 0.0
    n_particles = 0
    sample_kw = dict(sampling, size=size, projection=projection, threads=threads)
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="pbvr-sample") as pool:
        # With a fixed schedule the next chunk is sampled while the current frames are drawn;
        # with a noise target only what the next frame needs is sampled.
        members = _Members(source, is_set, field, transfer, cap, sample_kw,
                           prefetch=counts is not None, pool=pool)
        try:
            done, step = 0, 0
            end = counts[0] if counts is not None else next_target(0, None, target_noise, cap)
            checked = False
            while True:
                batches = members.take(done, end)
                t0 = time.perf_counter()
                for part, rng in batches:
                    if not checked:  # (the view and the film, once: Renderer.check_view)
                        renderer.check_view(part, cap)
                        checked = True
                    renderer.add(part, rng)
                    n_particles += int(part.member_offsets[rng.stop - part.first_member]
                                       - part.member_offsets[rng.start - part.first_member])
                image = renderer.image()
                t_render += time.perf_counter() - t0
                done = end
                if counts is not None and step + 1 < len(counts):
                    members.prefetch_for(counts[step + 1])
                estimate = renderer.noise_estimate()
                yield Frame(image, done, estimate, time.perf_counter() - start, members.seconds,
                            t_render, n_particles, dict(members.options or {}),
                            dict(members.stats))
                if done >= cap:
                    return
                if counts is not None:
                    step += 1
                    if step >= len(counts):
                        return
                    end = counts[step]
                else:
                    if estimate is not None and estimate <= target_noise:
                        return
                    end = next_target(done, estimate, target_noise, cap)
        finally:
            members.wait()
