"""Transfer-function edits without resampling, exactly (docs/CONVENTIONS.md item 18).

``pbvr.sample(mesh, field, new_tf, reuse=old)`` makes the particles of ``new_tf`` from a set
``old`` that the ``poisson`` sampler made with another opacity and otherwise the same options:
every particle keeps its scalar, so a new density ``rho' <= rho`` is an exact thinning of the
old Poisson process (each particle kept with probability ``rho'(s) / rho(s)``, from a keyed
random number of its own bits), and where ``rho' > rho`` the difference ``(rho' - rho)+`` is
sampled in the cells whose scalar interval meets it (the interval index) and added to each
member. The work is the core's (``pbvr_core::sampling::reuse``); this module checks that the
set can be edited, names the edit and records it.

A set records what reuse needs in its ``options``: ``opacity_table`` (the float32 opacity
table it was sampled with, as base64 text: :func:`table_text`), ``edit`` (the digest of its edits since it was sampled, 0 for a
fresh set) and ``n_cells``, beside the sampling options every set records.

Clipping and colours (docs/CONVENTIONS.md items 21, 23): a thinning keeps a subset, so a
clipped set stays clipped, and the top-up is sampled with the set's clip region; a set's
colour values move with its particles and the top-up evaluates the colour field for its own.
A request with another clip region or another colour field than the set's is resampled (with
the warning naming the difference): the kept particles would be those of the old region.
"""

from __future__ import annotations

import base64
import hashlib
import time

import numpy as np

from . import _core
from .particles import ParticleSet

#: The options a set and a request must share for the set to be edited (beside the sampler,
#: the opacity table's size and the members).
SHARED_OPTIONS = ("field", "field_location", "seed", "repetitions", "subpixel", "particle_size",
                  "unit_distance", "scalar_range", "n_cells")


def edit_digest(previous: int, opacity_table) -> int:
    """The digest naming an edit to ``opacity_table`` of a set whose edits so far have the
    digest ``previous`` (0: a fresh set): the first 8 bytes, little-endian, of
    BLAKE2b(``previous`` as 8 little-endian bytes || the table as little-endian float32),
    personalised ``pbvr-tf-edit``. Each step of a set's history gets its own digest, hence its
    own random numbers: a later edit never reuses an earlier one's thinning numbers."""
    h = hashlib.blake2b(digest_size=8, person=b"pbvr-tf-edit")
    h.update(int(previous).to_bytes(8, "little"))
    h.update(np.ascontiguousarray(opacity_table, dtype="<f4").tobytes())
    return int.from_bytes(h.digest(), "little")


def refusal(old: ParticleSet, sampler: str, options: dict, sigma: float, members) -> str | None:
    """Why ``old`` cannot be edited into a set with ``options`` (what :func:`pbvr.sample`
    records for the request, its ``opacity_table`` included), particle size ``sigma`` (the
    sampled one: the size over the sub-pixel level) and members ``members`` (a pair
    ``a, b``): None when it can."""
    o = old.options
    if o.get("sampler") != "poisson":
        return (f"the set was sampled by {o.get('sampler', 'an unknown sampler')}; only "
                f"poisson sets are edited exactly")
    if sampler != "poisson":
        return f"the {sampler} sampler was asked for; only poisson sets are edited"
    if "pieces" in o:
        return "the set was sampled piece by piece"
    if not isinstance(o.get("opacity_table"), str) or o.get("edit") is None:
        return "the set does not record the opacity table it was sampled with"
    for k in SHARED_OPTIONS:
        if k not in o:
            return f"the set does not record its {k.replace('_', ' ')}"
        a, b = o[k], options[k]
        if (tuple(a) != tuple(b)) if isinstance(b, tuple) else (a != b):
            return f"its {k.replace('_', ' ')} differs ({a!r} against {b!r})"
    if len(o["opacity_table"]) != len(options["opacity_table"]):
        return "its opacity table has another size"
    if (old.first_member, old.first_member + old.repetitions) != tuple(members):
        return (f"it holds members {old.first_member}..{old.first_member + old.repetitions - 1}"
                f", not {members[0]}..{members[1] - 1}")
    if float(old.sigma) != float(sigma):
        return f"its particle size differs ({old.sigma!r} against {sigma!r})"
    if (o.get("clip") or None) != (options.get("clip") or None):
        return "its clip region differs"
    for k in ("colour_field", "colour_field_location"):
        if o.get(k) != options.get(k):
            return f"its colour field differs ({o.get(k)!r} against {options.get(k)!r})"
    if (old.colour_scalars is None) != (options.get("colour_field") is None):
        return "it holds no colour values" if old.colour_scalars is None else \
            "it holds colour values but no colour field was asked for"
    return None


def edit(handle, key: str, old: ParticleSet, options: dict, density: dict, old_density: dict,
         threads: int, in_place: bool = False, colour_key: str | None = None) -> ParticleSet:
    """The set of ``density`` made from ``old`` (checked by :func:`refusal`); ``options`` are
    the new set's (with its ``opacity_table``), its ``edit`` digest set here. With
    ``in_place`` a pure thinning overwrites ``old``'s arrays and the new set holds their
    first entries; ``old`` is left empty either way (its members with no particles).
    ``colour_key`` names the colour field in the handle (a set with colour values)."""
    digest = edit_digest(old.options["edit"], table_from(options["opacity_table"]))
    colours = old.colour_scalars
    arrays = (old.positions, old.scalars, old.normal_codes) + (() if colours is None else (colours,))
    writable = in_place and all(isinstance(a, np.ndarray) and a.flags.writeable
                                and a.flags.c_contiguous for a in arrays)
    t0 = time.perf_counter()
    out = _core.reuse(handle, field=key, positions=old.positions, scalars=old.scalars,
                      normals=old.normal_codes, member_offsets=old.member_offsets,
                      sigma=float(old.sigma), first_member=int(old.first_member),
                      old_density=old_density, density=density,
                      repetitions=int(options["repetitions"]),
                      seed=int(options["seed"]) & (2**64 - 1), edit=digest, threads=int(threads),
                      in_place=writable, colours=colours, clip=_clip_planes(options),
                      colour_field=colour_key if colours is not None else None)
    thinned_in_place = "positions" not in out
    if thinned_in_place:  # the kept particles lead old's arrays
        n = int(out["member_offsets"][-1])
        out.update(positions=old.positions[:n], scalars=old.scalars[:n],
                   normals=old.normal_codes[:n], sigma=old.sigma, first_member=old.first_member)
        if colours is not None:
            out.update(colours=colours[:n])
    if in_place:
        empty(old)
    seconds = time.perf_counter() - t0
    top_up = out["top_up"]
    st = out["reuse"]
    stats = {k: old.stats.get(k, 0) for k in ("cells", "degenerate_cells", "inverted_cells")}
    stats.update(particles=int(out["positions"].shape[0]), candidates=top_up["candidates"],
                 truncated_chains=0, visited_cells=top_up["visited_cells"],
                 reuse={"kept": st["kept"], "dropped": st["dropped"], "added": st["added"],
                        "thin_s": st["thin_seconds"], "top_up_s": st["top_up_seconds"],
                        "assemble_s": st["assemble_seconds"], "total_s": seconds,
                        "in_place": thinned_in_place,
                        "edit": digest, "top_up": dict(top_up)})
    options = dict(options, edit=digest)
    return ParticleSet(out["positions"], out["scalars"], out["normals"], out["member_offsets"],
                       out["sigma"], tuple(options["scalar_range"]), stats, options,
                       first_member=int(out["first_member"]), colour_scalars=out.get("colours"),
                       colour_range=None if out.get("colours") is None
                       else tuple(options["colour_range"]))


def _clip_planes(options: dict):
    """The (point, normal) planes of a set's recorded clip region (None without one)."""
    rows = options.get("clip")
    return [(tuple(r[:3]), tuple(r[3:])) for r in rows] if rows else None


def empty(particles: ParticleSet) -> None:
    """Leave ``particles`` with its members and no particle (its arrays were taken over)."""
    particles.positions = particles.positions[:0]
    particles.scalars = particles.scalars[:0]
    particles.normal_codes = particles.normal_codes[:0]
    if particles.colour_scalars is not None:
        particles.colour_scalars = particles.colour_scalars[:0]
    particles.member_offsets = np.zeros_like(particles.member_offsets)


def table_text(opacity_table) -> str:
    """An opacity table as a set records it: its little-endian float32 bytes in base64 (a
    string, so that the options stay plain values that a particle file keeps exactly)."""
    return base64.b64encode(np.ascontiguousarray(opacity_table, dtype="<f4").tobytes()).decode()


def table_from(text: str) -> np.ndarray:
    """The float32 opacity table of :func:`table_text`."""
    return np.frombuffer(base64.b64decode(text), dtype="<f4").astype(np.float32)
