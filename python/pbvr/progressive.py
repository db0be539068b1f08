"""Progressive rendering: the paper's level of detail as an image that refines while the user
watches, and rendering to a noise target.

    for frame in pbvr.progressive(mesh, "density", tf, camera=camera, repetitions=144):
        show(frame.image)            # after 1, 2, 4, 8, ... 144 members

Every frame comes from the same film (:class:`pbvr.Renderer`): the image after ``k`` members
has the same bits as :func:`pbvr.render` of those ``k`` members. From a mesh, the members of
the next batch are sampled (``pbvr.sample(..., members=range(a, b))``) on a worker thread while
the current batch is drawn; from a particle set, its members are drawn batch by batch.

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


def _next_target(members: int, estimate: float | None, target: float, cap: int) -> int:
    if estimate is None:
        return min(cap, max(members + 1, NOISE_FIRST_BATCH))
    needed = members * (estimate / target) ** 2 * NOISE_MARGIN
    return int(min(cap, max(members + 1, min(math.ceil(needed), NOISE_MAX_GROWTH * members))))


def progressive(source, field: str | None = None, transfer: TransferFunction | None = None, *,
                camera=None, size=DEFAULT_SIZE, background=(0.0, 0.0, 0.0), shading: bool = True,
                projection: str = "perspective", repetitions: int | None = None,
                schedule=None, target_noise: float | None = None,
                renderer: Renderer | None = None, threads: int = 0,
                **sampling) -> Iterator[Frame]:
    """Yield a :class:`Frame` after each batch of members.

    ``source`` is a :class:`pbvr.Mesh` (sampled batch by batch; ``field``, ``transfer`` and
    ``sampling`` options as :func:`pbvr.sample` takes them: ``seed``, ``sampler``,
    ``scalar_range``, ``particle_size``, ``unit_distance``, ``subpixel``, ``max_particles``)
    or a :class:`pbvr.ParticleSet` (its members drawn batch by batch). ``repetitions`` is
    the ensemble size (default ``DEFAULT_REPETITIONS``, or all the set's members): the cap
    with ``target_noise``. ``schedule`` gives the cumulative member counts (default 1, 2, 4,
    8, ...). ``renderer`` may be given to keep its buffers between runs (it is cleared first).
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
                            estimate_noise=target_noise is not None, threads=threads)
    else:
        renderer.reset(transfer, camera=camera, size=size, background=background,
                       shading=shading, projection=projection)
        renderer.estimate_noise = renderer.estimate_noise or target_noise is not None
    return _run(source, is_set, field, transfer, cap, counts, target_noise, renderer, threads,
                size, projection, sampling)


def _run(source, is_set, field, transfer, cap, counts, target_noise, renderer, threads, size,
         projection, sampling) -> Iterator[Frame]:
    start = time.perf_counter()
    t_sample = t_render = 0.0
    n_particles = 0
    fixed = dict(sampling)
    stats = {} if not is_set else dict(source.stats)

    def draw_members(a: int, b: int):
        """Particles of members a..b-1: a slice of the set, or sampled."""
        nonlocal t_sample
        if is_set:
            offset = source.first_member
            return source, range(offset + a, offset + b)
        t0 = time.perf_counter()
        # Skipped cells are reported once, by the first batch.
        part = sample(source, field, transfer, repetitions=cap, members=range(a, b),
                      size=size, projection=projection, threads=threads,
                      warn_skipped=a == 0, **fixed)
        t_sample += time.perf_counter() - t0
        return part, part.members

    def first_batch_end() -> int:
        return counts[0] if counts is not None else _next_target(0, None, target_noise, cap)

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="pbvr-sample") as pool:
        done, end = 0, first_batch_end()
        # The first batch fixes what the later ones reuse (range, sizes): no re-derivation.
        part, members = draw_members(done, end)
        if not is_set:
            o = part.options
            fixed.update(scalar_range=o["scalar_range"], particle_size=o["particle_size"],
                         unit_distance=o["unit_distance"])
            field = o["field"]
        step = 0
        while True:
            # Sample the next batch (scheduled ahead) while this one is drawn; a noise target
            # decides the next batch only after this one, so it samples after drawing.
            nxt = None
            if counts is not None and step + 1 < len(counts):
                nxt = pool.submit(draw_members, end, counts[step + 1])
            t0 = time.perf_counter()
            renderer.add(part, members)
            image = renderer.image()
            t_render += time.perf_counter() - t0
            n_particles += int(part.member_offsets[members.stop - part.first_member]
                               - part.member_offsets[members.start - part.first_member])
            if not is_set:
                for k, v in part.stats.items():
                    stats[k] = stats.get(k, 0) + v
            done = end
            estimate = renderer.noise_estimate()
            yield Frame(image, done, estimate, time.perf_counter() - start, t_sample, t_render,
                        n_particles, dict(part.options), dict(stats))
            if done >= cap:
                return
            if counts is not None:
                step += 1
                if step >= len(counts):
                    return
                end = counts[step]
                part, members = nxt.result()
            else:
                if estimate is not None and estimate <= target_noise:
                    return
                end = _next_target(done, estimate, target_noise, cap)
                part, members = draw_members(done, end)
