"""What a scene names, loaded and sampled: the step between the plain description
(:class:`pbvr.scene.Scene`) and the plan (:func:`pbvr.plan.resolve`).

- :func:`load`: the mesh read whole, or for a mesh in pieces (or a large ``.vtu`` read in
  ranges of cells) the summary pass over them (:class:`PiecesSummary`: their extent merged);
- :func:`plan_of`: the scene's plan over what :func:`load` gave;
- :func:`check_before_serving`: what the first frame would refuse, refused first (the
  viewer's check before it serves, and on each new scene);
- :func:`sample`: its particles (:func:`pbvr.sample`, or :func:`pbvr.pipeline.sample_pieces`
  piece by piece).
"""

from __future__ import annotations

from ..errors import MeshError, OptionError
from .extent import Extent
from .resolve import Plan, resolve


def load(scene, chunked: bool = True, all_fields: bool = False, pieces_of=None):
    """``(mesh, pieces)``: the mesh read whole, or for a mesh in pieces (or a large .vtu read
    in ranges of cells, with ``chunked``) a summary pass over them (``pieces`` then returns a
    fresh iterator over the pieces, else it is None). ``pieces_of``: what
    :meth:`Scene.pieces` returned, when the caller has asked already."""
    from ..io.pieces import summarize_pieces
    from ..pipeline import PiecesSummary

    if pieces_of is None:
        pieces_of = scene.pieces(chunked)
    if scene.cell_zones and hasattr(pieces_of, "summary"):
        raise OptionError(f"{scene.input}: --cell-zone selects cells of a mesh with cell zones; "
                          f"a .vtu read in ranges has none")
    specs = (scene.colour_field,)
    if pieces_of is None:
        mesh = scene.load_mesh()
    elif scene.cell_zones:  # the summary of the zones' cells, piece by piece
        mesh = PiecesSummary(pieces_of(), scene.field, source=str(scene.input),
                             all_fields=all_fields, specs=specs)
    elif hasattr(pieces_of, "summary"):  # a single file read in ranges of cells
        mesh = PiecesSummary([pieces_of.summary()], scene.field, source=str(scene.input),
                             all_fields=all_fields, specs=specs)
        mesh.pieces, mesh.chunked = pieces_of.count, True
    else:
        mesh = PiecesSummary(summarize_pieces(scene.input, scene.time_step), scene.field,
                             source=str(scene.input), all_fields=all_fields, specs=specs)
    if mesh.n_cells == 0:
        raise MeshError(f"{mesh.source}: the mesh has no cells")
    return mesh, pieces_of


def plan_of(scene, mesh) -> Plan:
    """The :class:`Plan` of ``scene`` over ``mesh`` (a mesh read whole, or the summary of one
    in pieces that :func:`load` gives): every default decided once, from the whole mesh's
    extent."""
    extent = getattr(mesh, "extent", None)
    if extent is None:
        extent = Extent.of_mesh(mesh, (scene.field, scene.colour_field))
    return resolve(scene, extent)


def sample_saying(scene, mesh, pieces_of=None, say=lambda text: None) -> tuple:
    """:func:`sample`, telling ``say(text)`` what it samples (cells, members, sampler), each
    piece, and what came of it (particles, field, range, seconds, rate):
    ``(particles, seconds)``."""
    import time

    counts = ", ".join(f"{name} {n:,}" for name, n in mesh.cell_type_counts().items())
    in_pieces = "" if pieces_of is None else \
        f" read in {mesh.pieces} ranges of cells" if getattr(mesh, "chunked", False) else \
        f" in {mesh.pieces} pieces"
    say(f"{mesh.source}: {mesh.n_cells:,} cells ({counts}), {mesh.n_points:,} points{in_pieces}")
    say(f"sampling {scene.members} member(s) with {scene.sampler} ...")
    t0 = time.perf_counter()
    particles = sample(scene, mesh, pieces_of, progress=say)
    seconds = time.perf_counter() - t0
    rate = len(particles) / seconds / 1e6 if seconds > 0 else 0.0
    say(f"sampled {len(particles):,} particles ({particles.nbytes / 1e6:,.1f} MB, field "
        f"{particles.options['field']} in [{particles.scalar_range[0]:.6g}, "
        f"{particles.scalar_range[1]:.6g}]) in {seconds:.3f} s ({rate:.1f} M/s)")
    return particles, seconds


def sample(scene, mesh, pieces_of=None, progress=None):
    """The particles of ``scene``: :func:`pbvr.sample` of the mesh, or ``sample_pieces`` of its
    pieces (``progress(text)`` told of each piece)."""
    from ..api import sample as sample_mesh
    from ..pipeline import sample_pieces

    if pieces_of is None:
        return sample_mesh(mesh, scene.field, scene.transfer, **scene.sampling_kwargs(True))
    return sample_pieces(pieces_of, scene.field, scene.transfer, summary=mesh,
                         progress=progress, **scene.sampling_kwargs(True))


def check_before_serving(scene, mesh) -> None:
    """What the first frame would refuse, refused before the server starts (one line, a
    non-zero exit) instead of only in the page's overlay: the field and its range, the colour
    field, side sets and patches the mesh lacks, and a particle count beyond memory (every
    member's, as :func:`pbvr.sample` bounds it: :func:`pbvr.api.check_particle_budget`)."""
    from .. import api, defaults
    from ..surface_spec import parse_surface

    name, _, _, (lo, hi) = defaults.scalar_and_range(mesh, scene.field, scene.scalar_range)
    if scene.colour_field is not None:
        mesh.scalar(scene.colour_field)
    for text in scene.surfaces:
        spec = parse_surface(text)
        if spec.kind in ("sideset", "patch"):
            key = "side_sets" if spec.kind == "sideset" else "patches"
            if spec.target not in ((getattr(mesh, "sets", None) or {}).get(key, {})):
                kind = "side set" if spec.kind == "sideset" else "patch"
                raise OptionError(f"--surface {spec.text}: {mesh.source} has no {kind} "
                                  f"{spec.target!r} (pbvr info lists them)")
    sigma, dt, subpixel = defaults.parameters(mesh, scene.particle_size, scene.unit_distance,
                                              scene.size, scene.projection, scene.subpixel)
    api.check_particle_budget(mesh, name, scene.transfer, (lo, hi), sigma / subpixel, dt,
                              scene.members, scene.threads)
