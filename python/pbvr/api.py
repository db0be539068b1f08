"""The Python API: sample a particle set from a mesh, render it with a camera.

    import pbvr
    mesh = pbvr.sample_mesh()                       # NASA Blunt Fin, tetrahedra
    tf = pbvr.TransferFunction("viridis", "0:0,1:0.1")
    particles = pbvr.sample(mesh, "density", tf, repetitions=64)
    image = pbvr.render(particles, tf, camera=pbvr.Camera.default(mesh).orbit(30, 20))

The defaults (the same in the CLI) are in :mod:`pbvr.defaults`; a mesh in pieces is sampled
by :mod:`pbvr.pipeline`; an image that grows member by member comes from
:class:`pbvr.Renderer` and :func:`pbvr.progressive`.
"""

from __future__ import annotations

import warnings

import numpy as np

from . import _core, defaults
from . import reuse as _reuse
from .camera import Camera
from .defaults import (DEFAULT_REPETITIONS, DEFAULT_SAMPLER, DEFAULT_SIZE, MAX_REPETITIONS,
                       SAMPLERS, check_mesh, default_field, default_particle_size,
                       default_unit_distance, parameters, scalar_and_range)
from .errors import OptionError, PbvrWarning, warn_invalid_cells
from .io import sample_mesh  # noqa: F401 (pbvr.sample_mesh)
from .foreign import as_mesh
from .mesh import Mesh
from .output import save_image, to_uint8
from .particles import ParticleSet
from .transfer import TransferFunction

__all__ = ["DEFAULT_REPETITIONS", "DEFAULT_SAMPLER", "DEFAULT_SIZE", "SAMPLERS", "PbvrWarning",
           "default_field", "default_particle_size", "default_unit_distance",
           "estimate_particles", "invalid_cells", "member_range", "render", "sample",
           "sample_mesh", "save_image", "to_uint8"]


def member_range(members, repetitions: int) -> tuple:
    """``(a, b)``: members ``a..b-1`` of a ``repetitions``-member ensemble, from a ``range``
    (step 1), a pair, or None (all)."""
    if members is None:
        return 0, repetitions
    if isinstance(members, range):
        if members.step != 1:
            raise OptionError(f"members must be a range with step 1, got {members}")
        a, b = members.start, members.stop
    else:
        try:
            a, b = (int(members[0]), int(members[1]))
        except (TypeError, ValueError, IndexError):
            raise OptionError(f"members must be a range(a, b), got {members!r}") from None
    if not 0 <= a < b <= repetitions:
        raise OptionError(f"members {a}..{b - 1} are not within the {repetitions} members "
                          f"of the ensemble")
    return int(a), int(b)


def sample(mesh: Mesh, field: str | None = None, transfer: TransferFunction | None = None, *,
           scalar_range=None, repetitions: int | None = None, members=None,
           subpixel: int = 1, sampler: str | None = None, seed: int | None = None,
           particle_size: float | None = None, unit_distance: float | None = None,
           size=DEFAULT_SIZE, projection: str = "perspective", threads: int = 0,
           max_particles: int | None = None, warn_skipped: bool = True,
           reuse: ParticleSet | None = None, in_place: bool = False, clip=None,
           colour_field: str | None = None, colour_range=None) -> ParticleSet:
    """Generate the ensemble members of ``mesh``: all ``repetitions`` (default 64) of them,
    or with ``members=range(a, b)`` exactly members ``a..b-1`` of that ensemble (the same
    particles, in the same order, as that slice of the full set; the set's ``first_member``
    is ``a``). ``sampler`` defaults to ``poisson``, ``seed`` to 0.

    ``reuse=old`` makes the set of ``transfer`` from the particles of ``old``, a set of the
    same members sampled by ``poisson`` with another opacity and otherwise the same options
    (field, scalar range, particle size, unit distance, sub-pixel level, seed, repetitions):
    old particles are kept with probability ``min(rho', rho) / rho`` and the density
    ``(rho' - rho)+`` is sampled where it is positive and added (:mod:`pbvr.reuse`; exact:
    docs/CONVENTIONS.md item 18). ``repetitions``, ``sampler`` and ``seed`` default to
    ``old``'s, and so do ``members`` when the repetitions are ``old``'s. A set that cannot be
    edited so (another sampler, another option) is resampled instead, with a
    :class:`pbvr.PbvrWarning` naming the reason. The result's
    ``stats["reuse"]`` counts the particles kept, dropped and added and times the steps.
    With ``in_place=True`` the edit may write into ``old``'s arrays (a pure thinning then
    needs no new memory: the new set's arrays are views of them) and ``old`` is left empty.

    Refuses (OptionError) when the expected particle count exceeds ``max_particles``
    (default: what half the physical memory holds), before any sampling.

    ``particle_size`` (sigma) and ``unit_distance`` (dt) are world lengths. With
    ``subpixel = L_S`` the particles have size sigma / L_S (hence L_S^2 times the density) for
    the paper's sub-pixel average; render them with the same ``subpixel``.

    ``clip`` (a :class:`pbvr.Clip`) keeps the particles inside its region only (normals
    pointing into the kept side; docs/CONVENTIONS.md item 21): exactly the set without it less
    the particles outside. ``colour_field`` names a second field (on points or cells) that
    colours the particles: each keeps its value there as ``colour_scalars``, and
    ``colour_range`` (default: the field's min..max) is what the colour map spans; the density
    and the normals stay those of ``field`` (item 23). Both are recorded in the set's options
    and kept by ``reuse`` (an edit with another clip region or colour field resamples).

    Degenerate and inverted cells are skipped with a :class:`pbvr.PbvrWarning` (unless
    ``warn_skipped`` is false: callers sampling a mesh in parts warn once for the whole).
    """
    mesh = as_mesh(mesh)
    check_mesh(mesh)
    from .clip import check_clip

    clip = check_clip(clip)
    if transfer is not None and not isinstance(transfer, TransferFunction):
        raise OptionError(f"transfer must be a pbvr.TransferFunction, got {type(transfer).__name__}")
    transfer = transfer or TransferFunction()
    if reuse is not None and not isinstance(reuse, ParticleSet):
        raise OptionError(f"reuse must be a ParticleSet, got {type(reuse).__name__}")
    held = reuse.options if reuse is not None else {}
    if sampler is None:
        sampler = held.get("sampler", DEFAULT_SAMPLER)
    if seed is None:
        seed = held.get("seed", 0)
    if repetitions is None:
        repetitions = held.get("repetitions", DEFAULT_REPETITIONS)
    if members is None and reuse is not None and repetitions == held.get("repetitions"):
        members = range(reuse.first_member, reuse.first_member + reuse.repetitions)
    if sampler not in SAMPLERS:
        raise OptionError(f"unknown sampler {sampler!r}: use one of {', '.join(SAMPLERS)}")
    repetitions = defaults.check_integer(repetitions, "the repetition level", 1, MAX_REPETITIONS)
    # Any 64-bit seed: a negative one is its two's complement (as it always was).
    seed = defaults.check_integer(seed, "the seed", -(2**63), 2**64 - 1) & (2**64 - 1)
    threads = defaults.check_threads(threads)
    first, end = member_range(members, repetitions)
    name, _, where, (lo, hi) = scalar_and_range(mesh, field, scalar_range)
    sigma, dt, subpixel = parameters(mesh, particle_size, unit_distance, size, projection, subpixel)
    sigma /= subpixel
    handle = mesh.core()
    key, _ = mesh.core(name)
    density = transfer.core_density((lo, hi), sigma, dt)
    check_particle_budget(mesh, name, transfer, (lo, hi), sigma, dt, end - first, threads,
                          max_particles)
    lo_b, hi_b = mesh.bounds()
    options = {"field": name, "field_location": where, "sampler": sampler, "seed": int(seed),
               "repetitions": repetitions, "subpixel": subpixel, "particle_size": sigma * subpixel,
               "unit_distance": dt, "scalar_range": (lo, hi),
               "bounds": (tuple(map(float, lo_b)), tuple(map(float, hi_b))),
               "n_cells": int(mesh.n_cells), "edit": 0,
               "opacity_table": _reuse.table_text(transfer.opacity_table)}
    colour_key, colour_lohi = None, None
    if colour_field is not None:
        colour_name, _, colour_where, colour_lohi = scalar_and_range(mesh, colour_field, colour_range)
        colour_key, _ = mesh.core(colour_name)
        options.update(colour_field=colour_name, colour_field_location=colour_where,
                       colour_range=colour_lohi)
    elif colour_range is not None:
        raise OptionError("colour_range maps a colour_field; give colour_field too (the "
                          "field's own colours follow scalar_range)")
    if clip is not None:
        options.update(clip=clip.to_options())
    if reuse is not None:
        reason = _reuse.refusal(reuse, sampler, options, sigma, (first, end))
        if reason is None:
            old_density = dict(density, opacity=_reuse.table_from(reuse.options["opacity_table"]))
            edited = _reuse.edit(handle, key, reuse, options, density, old_density, threads,
                                 in_place=bool(in_place), colour_key=colour_key)
            if warn_skipped:
                warn_invalid_cells(mesh.source, edited.stats)
            return edited
        warnings.warn(f"{mesh.source}: resampling instead of editing the particles given: "
                      f"{reason}", PbvrWarning, stacklevel=2)
    out = _core.sample(handle, field=key, density=density, repetitions=repetitions,
                       sampler=sampler, seed=seed, threads=threads,
                       members=(first, end), clip=None if clip is None else clip.core_planes(),
                       colour_field=colour_key)
    stats = out["stats"]
    if warn_skipped:
        warn_invalid_cells(mesh.source, stats)
    return ParticleSet(out["positions"], out["scalars"], out["normals"], out["member_offsets"],
                       out["sigma"], (lo, hi), stats, options, first_member=int(out["first_member"]),
                       colour_scalars=out.get("colours"), colour_range=colour_lohi)


def check_particle_budget(mesh: Mesh, name: str, transfer: TransferFunction, scalar_range,
                          sigma: float, dt: float, members: int, threads: int = 0,
                          max_particles: int | None = None) -> None:
    """Refuse ``members`` members of ``mesh``'s field ``name`` (particle size ``sigma``, unit
    distance ``dt``) whose particles would pass ``max_particles`` (default: what fits in
    memory). A bound without a pass over the cells first: the bounding box full at the
    densest opacity (docs/CONVENTIONS.md item 2: rho = -ln(1 - alpha) / (dt sigma^2), capped
    at 1/sigma^3); cells that do not overlap fill at most the box. Only when it exceeds the
    limit is the estimate computed."""
    limit = defaults.max_particles() if max_particles is None else int(max_particles)
    lo_b, hi_b = mesh.bounds()
    alpha = float(np.max(transfer.opacity_table))
    # volume * rho_max = prod(extent / sigma) * min(-ln(1 - alpha) sigma / dt, 1), in float64
    # where any extent or size overflows (inf, or NaN: then the estimate decides).
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        sigma64 = np.float64(sigma)
        cells = np.prod((np.asarray(hi_b, np.float64) - np.asarray(lo_b, np.float64)) / sigma64)
        fill = 1.0 if alpha >= 1.0 else min(float(-np.log1p(-alpha) * sigma64 / np.float64(dt)), 1.0)
        bound = float(members * cells * fill)
    if bound <= limit:
        return
    key, _ = mesh.core(name)
    density = transfer.core_density(tuple(scalar_range), sigma, dt)
    expected = members * _core.estimate_particles(mesh.core(), field=key, density=density,
                                                  threads=int(threads))
    if expected > limit:
        raise defaults.too_many_particles(mesh.source, expected, limit)


def invalid_cells(mesh: Mesh, threads: int = 0) -> dict:
    """Counts of the cells sampling skips: ``{"degenerate": n, "inverted": m}`` (zero volume,
    or det J negative or changing sign; docs/CONVENTIONS.md item 10)."""
    check_mesh(mesh)
    degenerate, inverted = _core.invalid_cells(mesh.core(), threads=defaults.check_threads(threads))
    return {"degenerate": degenerate, "inverted": inverted}


def estimate_particles(mesh: Mesh, field: str | None = None,
                       transfer: TransferFunction | None = None, *, scalar_range=None,
                       repetitions: int = DEFAULT_REPETITIONS, subpixel: int = 1,
                       particle_size=None, unit_distance=None, size=DEFAULT_SIZE,
                       projection: str = "perspective", threads: int = 0) -> float:
    """Expected number of particles ``sample`` would generate (sum over cells of volume times
    the density at the centroid, times the members), computed without sampling."""
    check_mesh(mesh)
    transfer = transfer or TransferFunction()
    repetitions = defaults.check_integer(repetitions, "the repetition level", 1, MAX_REPETITIONS)
    name, _, _, (lo, hi) = scalar_and_range(mesh, field, scalar_range)
    sigma, dt, subpixel = parameters(mesh, particle_size, unit_distance, size, projection, subpixel)
    key, _ = mesh.core(name)
    per_member = _core.estimate_particles(mesh.core(), field=key,
                                          density=transfer.core_density((lo, hi), sigma / subpixel, dt),
                                          threads=defaults.check_threads(threads))
    return per_member * repetitions


def render(particles: ParticleSet, transfer: TransferFunction | None = None, *,
           camera: Camera | None = None, size=DEFAULT_SIZE, background=(0.0, 0.0, 0.0),
           shading: bool = True, members: int | None = None, threads: int = 0,
           projection: str = "perspective", surfaces=()) -> np.ndarray:
    """Render the ensemble average of ``particles``: a (height, width, 3) float32 array in
    [0, 1], row 0 at the top. ``members = k`` draws only the first k members (level of
    detail; of a set holding members ``a..b-1``, its first k). Without ``camera``, the default
    view of the sampled mesh's bounds. ``surfaces``: :class:`pbvr.surfaces.Surface` objects
    drawn with the volume (docs/CONVENTIONS.md item 22).

    A one-shot use of :class:`pbvr.Renderer` (one kept per thread and thread count, so that
    repeated calls reuse its buffers and pool)."""
    from .renderer import Renderer

    if not isinstance(particles, ParticleSet):
        raise OptionError(f"render draws a pbvr.ParticleSet (pbvr.sample makes one), got "
                          f"{type(particles).__name__}")
    if transfer is not None and not isinstance(transfer, TransferFunction):
        raise OptionError(f"transfer must be a pbvr.TransferFunction, got {type(transfer).__name__}")
    held = particles.repetitions
    k = held if members is None else _member_count(members, held)
    renderer = Renderer.shared(threads)
    renderer.reset(transfer or TransferFunction(), camera=camera, size=size,
                   background=background, shading=shading, projection=projection,
                   surfaces=surfaces)
    renderer.check_view(particles, k)
    renderer.add(particles, particles.members[:k])
    image = renderer.image()
    if image.shape[0] * image.shape[1] * _FILM_BYTES_PER_PIXEL > _KEEP_FILM_BYTES:
        renderer.release()  # a one-off huge image: do not keep its film for the next call
    return image


def _member_count(members, held: int) -> int:
    """``members`` of :func:`render`: an integer in 1..held (the members the set holds)."""
    return defaults.check_integer(members, "members", 1, held)


#: The film's bytes per pixel at most (item 14: 16 while its sums fit in 32 bits, up to 4095
#: members at sub-pixel level 1; after that four 64-bit sums and the renderer's staging film
#: of four 32-bit sums), and the largest film a one-shot render keeps for the next call
#: (128 MB: up to 2.8 M pixels, 2560 x 1080 and below, at the widest).
_FILM_BYTES_PER_PIXEL = 48
_KEEP_FILM_BYTES = 128 << 20
