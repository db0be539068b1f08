"""``pbvr info INPUT``: the mesh summary and the particle count the options would give."""

from __future__ import annotations

import numpy as np

from .. import api, defaults
from ..plan import inputs
from ..particles import ParticleSet
from . import options


def add_parser(sub) -> None:
    p = sub.add_parser("info", help="print a mesh summary and the expected particle count",
                       description="Print cell types and counts, points, bounds, fields with "
                                   "their ranges, and the number of particles `pbvr render` "
                                   "with the same options would generate (an estimate "
                                   "computed without sampling).")
    options.add_input(p)
    options.add_transfer(p)
    options.add_sampling(p)
    p.add_argument("-q", "--quiet", action="store_true",
                   help="no progress lines (a mesh in pieces is summarised piece by piece)")
    p.add_argument("--system", action="store_true",
                   help="print the machine as pbvr's core sees it instead (no INPUT): the SIMD "
                        "path (PBVR_SIMD forces a narrower one), CPU features, cache sizes and "
                        "the sizes derived from them, threads")
    p.set_defaults(run=run)


def _fmt(v: float) -> str:
    return f"{v:.6g}"


def _particle_file(path) -> int:
    from ..particle_file import load_particles

    p = load_particles(path)
    lo, hi = p.options.get("bounds", ((float("nan"),) * 3,) * 2)
    print("\n".join([
        f"{path}",
        f"  particle file: {len(p):,} particles in {p.repetitions} members "
        f"({p.nbytes / 1e6:,.1f} MB), particle size {p.sigma:.6g}",
        f"  field {p.options.get('field', '?')} in [{p.scalar_range[0]:.6g}, "
        f"{p.scalar_range[1]:.6g}], sampler {p.options.get('sampler', '?')}, "
        f"seed {p.options.get('seed', '?')}",
        "  bounds: " + "  ".join(f"{a}=[{_fmt(l)}, {_fmt(h)}]" for a, l, h in zip("xyz", lo, hi)),
    ]))
    return 0


def _field_lines(fields, range_of) -> list:
    """One line per field ``(kind, name, components)``: its range (of the magnitude for
    vectors), from ``range_of(name) -> (lo, hi, nonfinite count)``."""
    lines = ["  fields:"]
    for kind, name, comps in fields:
        lo, hi, bad = range_of(name)
        rng = f"[{_fmt(lo)}, {_fmt(hi)}]" if lo <= hi else "(no values)"
        if lo == hi:
            rng += " (constant)"
        what = "" if comps == 1 else f" {comps} components, magnitude"
        lines.append(f"    {name} ({kind}{what}): {rng}" + (f", {bad} NaN/Inf" if bad else ""))
    return lines


def _in_memory(mesh):
    """``range_of(name)`` of a mesh read whole: :func:`pbvr.field_roles.value_range`, the rule
    of every extent (a vector's magnitude; NaN/Inf values counted, not ranged)."""
    from ..field_roles import value_range

    def range_of(name, kind="point"):
        data = mesh.point_data if name in mesh.point_data else mesh.cell_data
        return value_range(data[name], name, mesh.source)
    return range_of


def _streamed(args, scene, pieces_of) -> int:
    """The summary of a mesh in pieces (or a large .vtu read in ranges): counts, bounds and
    field ranges from the summary pass (no mesh built where the files allow), then one pass
    reading a piece at a time for the invalid cells and the particle estimate, with the whole
    mesh's defaults."""
    import time

    from ..defaults import parameters
    t0 = time.perf_counter()
    summary, _ = inputs.load(scene, all_fields=True, pieces_of=pieces_of)
    field = scene.field or summary.field
    chunked = getattr(summary, "chunked", False)
    options.say(args, f"summary pass over {summary.pieces} "
                      f"{'ranges of cells' if chunked else 'pieces'} in "
                      f"{time.perf_counter() - t0:.2f} s")
    kw = scene.sampling_kwargs()
    for k in ("sampler", "seed"):
        kw.pop(k)
    lo, hi = summary.bounds()
    sigma, dt, _ = parameters((lo, hi), kw.pop("particle_size"), kw.pop("unit_distance"),
                              kw["size"], kw["projection"], kw["subpixel"])
    from ..pipeline import summary_range
    kw["scalar_range"] = summary_range(summary, scene.field, kw.get("scalar_range"))
    bad = {"degenerate": 0, "inverted": 0}
    estimate = 0.0
    t1 = time.perf_counter()
    for k, piece in enumerate(pieces_of()):
        if not piece.n_cells:
            continue
        n_cells = piece.n_cells
        counts = api.invalid_cells(piece, scene.threads)
        for key, n in counts.items():
            bad[key] += n
        if any(counts.values()):  # the estimate counts only the cells that render
            piece = _cells_of(piece, rendering_cells(piece, scene.threads))
        if piece.n_cells:
            estimate += api.estimate_particles(piece, field, scene.transfer, particle_size=sigma,
                                               unit_distance=dt, **kw)
        elapsed = time.perf_counter() - t1
        options.say(args, f"{'range' if chunked else 'piece'} {k + 1}/{summary.pieces}: "
                          f"{n_cells:,} cells ({elapsed:.1f} s so far)")
    lines = [f"{summary.source}"]
    lines.append(f"  cells: {summary.n_cells:,}  (" + ", ".join(
        f"{name} {n:,}" for name, n in summary.cell_type_counts().items()) + ")")
    if summary.skipped:
        lines.append("  not read (cell types pbvr does not render): " + ", ".join(
            f"{name} {n:,}" for name, n in summary.skipped.items()))
    lines.append(f"  invalid cells (skipped when rendering): {bad['degenerate']:,} degenerate, "
                 f"{bad['inverted']:,} inverted")
    lines.append(f"  points: {summary.n_points:,}")
    lines.append(f"  {'read in ranges of cells' if chunked else 'pieces'}: {summary.pieces}")
    lines.append("  bounds: " + "  ".join(f"{a}=[{_fmt(l)}, {_fmt(h)}]"
                                          for a, l, h in zip("xyz", lo, hi)))

    def streamed_range(name):
        rng = summary.field_ranges.get(name)
        return (np.inf, -np.inf, "some") if rng is None else (rng[0], rng[1], 0)

    lines += _field_lines(summary.fields or [], streamed_range)
    if scene.field is None:  # decided over every piece, as sampling decides it
        lines.append(_default_field_line(*summary.extent.choose_field()))
    lines.append(f"  particles (estimate, field {field}, {scene.members} members): "
                 f"{estimate:,.0f}  ({estimate * ParticleSet.BYTES_PER_PARTICLE / 1e6:,.1f} MB)")
    print("\n".join(lines))
    return 0


def _distributed(args, comm) -> int:
    """``mpiexec -n N pbvr info``: each rank reads its share (its pieces, or its ranges of a
    single file) and counts its cells, invalid cells and expected particles with the whole
    mesh's defaults; sums, bounds and field ranges are reductions; rank 0 prints. The same
    lines as one process, but the fields' ranges (each an Allreduce) and a ranks line."""

    from mpi4py import MPI

    from .. import distributed
    from ..defaults import parameters
    from ..errors import PbvrError

    rank, size = comm.Get_rank(), comm.Get_size()
    try:
        scene = options.scene(args)
        if scene.threads == 0:
            import os
            scene = scene.replace(threads=max(1, (os.cpu_count() or 1) // size))
        parts, source = distributed.scene_parts(scene, comm)
        # The whole mesh's extent over every rank: its default field and the range rule of
        # one process (a constant default field maps to the middle of a unit range).
        extent = distributed.extent_of_parts(parts, comm, (scene.field,)).with_source(source)
        field = scene.field if scene.field is not None else extent.default_field()
        lo, hi = extent.bounds()
        kw = scene.sampling_kwargs()
        for k in ("sampler", "seed"):
            kw.pop(k)
        sigma, dt, _ = parameters((lo, hi), kw.pop("particle_size"), kw.pop("unit_distance"),
                                  kw["size"], kw["projection"], kw["subpixel"])
        kw["scalar_range"] = defaults.range_rule(*extent.field_range(field), source, field,
                                                 kw.get("scalar_range"),
                                                 named=scene.field is not None)
        counts: dict = {}
        skipped: dict = {}
        mine = np.zeros(4)  # cells, points, degenerate, inverted
        estimate = 0.0
        for p in parts:
            for name, n in p.cell_type_counts().items():
                counts[name] = counts.get(name, 0) + n
            for name, n in (getattr(p, "skipped", None) or {}).items():
                skipped[name] = skipped.get(name, 0) + n
            mine[:2] += (p.n_cells, p.n_points)
            if p.n_cells:
                bad = api.invalid_cells(p, scene.threads)
                mine[2:] += (bad["degenerate"], bad["inverted"])
                # The estimate counts only the cells that render.
                valid = _cells_of(p, rendering_cells(p, scene.threads)) \
                    if bad["degenerate"] or bad["inverted"] else p
                if valid.n_cells:
                    estimate += api.estimate_particles(valid, field, scene.transfer,
                                                       particle_size=sigma, unit_distance=dt,
                                                       **kw)
        comm.Allreduce(MPI.IN_PLACE, mine, op=MPI.SUM)
        total = comm.allreduce(estimate, op=MPI.SUM)
        default_line = None
        if scene.field is None:  # decided over every rank's parts, as sampling decides it
            default_line = _default_field_line(*extent.choose_field())
        all_counts = comm.gather((counts, skipped), root=0)
        names = [(f.location, f.name, f.components) for f in extent.fields]
        ranges = {f.name: None if f.nonfinite else (f.lo, f.hi) for f in extent.fields}
        if rank == 0:
            types: dict = {}
            not_read: dict = {}
            for c, k in all_counts:
                for name, n in c.items():
                    types[name] = types.get(name, 0) + n
                for name, n in k.items():
                    not_read[name] = not_read.get(name, 0) + n
            lines = [source, f"  cells: {int(mine[0]):,}  (" + ", ".join(
                f"{name} {n:,}" for name, n in types.items()) + ")"]
            if not_read:
                lines.append("  not read (cell types pbvr does not render): " + ", ".join(
                    f"{name} {n:,}" for name, n in not_read.items()))
            lines.append(f"  invalid cells (skipped when rendering): {int(mine[2]):,} "
                         f"degenerate, {int(mine[3]):,} inverted")
            lines.append(f"  points: {int(mine[1]):,} held by the ranks (a point of cells of "
                         f"several ranks counts once per rank)")
            lines.append(f"  ranks: {size} (each read its share)")
            lines.append("  bounds: " + "  ".join(f"{a}=[{_fmt(l)}, {_fmt(h)}]"
                                                  for a, l, h in zip("xyz", lo, hi)))

            def range_of(name):
                r = ranges[name]
                return (np.inf, -np.inf, "some") if r is None else (r[0], r[1], 0)

            lines += _field_lines(names, range_of)
            if default_line:
                lines.append(default_line)
            lines.append(f"  particles (estimate, field {field}, {scene.members} members): "
                         f"{total:,.0f}  ({total * ParticleSet.BYTES_PER_PARTICLE / 1e6:,.1f} MB)")
            print("\n".join(lines), flush=True)
        return 0
    except (PbvrError, OSError) as e:
        return options.abort_ranks(comm, e)


def run(args) -> int:
    if getattr(args, "system", False):
        if args.input is not None:
            from ..errors import OptionError
            raise OptionError("--system describes this machine; give it without INPUT")
        from .. import system

        print(system.text())
        return 0
    if args.input and str(args.input).lower().endswith(".pbvr"):
        return _particle_file(args.input)
    from .. import distributed

    comm = distributed.world()
    if comm is not None:
        return _distributed(args, comm)
    scene = options.scene(args)
    pieces_of = scene.pieces()
    if pieces_of is not None:
        return _streamed(args, scene, pieces_of)
    mesh = scene.load_mesh()
    lines = [f"{mesh.source}"]
    lines.append(f"  cells: {mesh.n_cells:,}" + ("  (" + ", ".join(
        f"{name} {n:,}" for name, n in mesh.cell_type_counts().items()) + ")"
        if mesh.n_cells else ""))
    skipped = getattr(mesh, "skipped", None) or {}
    if skipped:
        lines.append("  not read (cell types pbvr does not render): " + ", ".join(
            f"{name} {n:,}" for name, n in skipped.items()))
    valid = None
    if mesh.n_cells:
        bad = api.invalid_cells(mesh, scene.threads)
        lines.append(f"  invalid cells (skipped when rendering): {bad['degenerate']:,} degenerate, "
                     f"{bad['inverted']:,} inverted")
        if bad["degenerate"] or bad["inverted"]:
            valid = rendering_cells(mesh, scene.threads)
    lines.append(f"  points: {mesh.n_points:,}")
    meta = getattr(mesh, "metadata", None) or {}
    lines += _structure_lines(mesh, meta)
    if mesh.n_cells:
        from ..surfaces import describe_surfaces, surfaces_of

        lines.append("  surfaces: " + describe_surfaces(surfaces_of(mesh, threads=scene.threads)))
    if getattr(mesh, "pieces", None):
        lines.append(f"  pieces: {mesh.pieces}")
    if mesh.n_points:
        lo, hi = mesh.bounds()
        lines.append("  bounds: " + "  ".join(f"{a}=[{_fmt(l)}, {_fmt(h)}]"
                                              for a, l, h in zip("xyz", lo, hi)))
    fields = [(kind, name, 1 if np.ndim(arr) == 1 else np.shape(arr)[1])
              for kind, data in (("point", mesh.point_data), ("cell", mesh.cell_data))
              for name, arr in data.items()]
    if fields:
        lines += _field_lines(fields, _in_memory(mesh))
    else:
        lines.append("  fields: none")
    lines += _estimate_lines(args, scene, mesh, valid, lines)
    print("\n".join(lines), flush=True)
    if not mesh.n_cells:
        from ..errors import MeshError
        raise MeshError(f"{mesh.source}: the mesh has no cells that pbvr renders")
    return 0


def _structure_lines(mesh, meta: dict) -> list:
    """Time steps, blocks, zones, patches, node and side sets a reader recorded in
    ``mesh.metadata``."""
    lines = []
    if meta.get("time_steps"):
        times = meta.get("times") or []
        span = f": t = {_fmt(times[0])} .. {_fmt(times[-1])}" if len(times) > 1 else ""
        lines.append(f"  time steps: {meta['time_steps']} (fields of step {meta['time_step']}, "
                     f"t = {meta['time']:.6g}; choose with --time-step){span}")
    bases = meta.get("bases") or []
    if len(bases) > 1 or (bases and meta.get("format") == "CGNS"):
        lines.append(f"  bases: {len(bases)} (each a cell zone for --cell-zone)")
        for b in bases:
            lines.append(f"    {b.get('name')}: {b.get('zones', 0)} zone(s), "
                         f"{b.get('cells', 0):,} cells")
    for key, title in (("blocks", "blocks"), ("zones", "zones")):
        items = meta.get(key) or []
        if items:
            lines.append(f"  {title}: {len(items)}")
            for b in items:
                what = f"{b.get('type') or '?'}, {b.get('cells', 0):,} cells"
                lines.append(f"    {b.get('name')}: {what}" +
                             ("" if b.get("read", True) else f" (not read: {b.get('why') or 'a type pbvr does not render'})"))
    if meta.get("pieces_per_step"):
        lines.append(f"  pieces of this step: {meta['pieces_per_step']}")
    for key, title, unit in (("patches", "boundary patches", "faces"),
                             ("node_sets", "node sets", "nodes"),
                             ("side_sets", "side sets", "sides"),
                             ("boundaries", "boundary conditions", "faces")):
        items = meta.get(key) or []
        if items:
            lines.append(f"  {title}: {len(items)}")
            for item in items:
                name, n = item[0], item[-1]
                kind = f" ({item[1]})" if len(item) > 2 and item[1] else ""
                lines.append(f"    {name}{kind}: {n:,} {unit}")
    if meta.get("partial_fields"):
        lines.append("  not read (element variables missing on some kept blocks): " +
                     ", ".join(meta["partial_fields"]))
    if meta.get("split_cells"):
        n, parts = meta["split_cells"]
        lines.append(f"  polyhedra split: {n:,} cells into {parts:,} tetrahedra and pyramids")
    return lines


def _estimate_lines(args, scene, mesh, valid, head: list) -> list:
    """The default-field line and the particle estimate over the cells that render
    (``valid``: their mask, None for all); one line saying why where there is none."""
    from ..defaults import choose_field, constant_range
    from ..errors import FieldError, MeshError, OptionError

    lines = []
    field = scene.field
    if field is None:
        field, why, passed = choose_field(mesh)
        if field is None:
            lines.append(f"  particles: none to estimate ({why})")
            return lines
        lines.append(_default_field_line(field, why, passed))
    if not mesh.n_cells:
        return lines
    kw = scene.sampling_kwargs()
    for k in ("sampler", "seed"):
        kw.pop(k)
    try:
        values, _ = mesh.scalar(field)
        if kw.get("scalar_range") is None and values.size:
            lo, hi = float(values.min()), float(values.max())
            if not hi > lo:
                if scene.field is not None:
                    lines.append(f"  particles: field {field} is constant ({lo:.6g}); give "
                                 f"--range MIN:MAX for an estimate")
                    return lines
                kw["scalar_range"] = constant_range(lo)
            else:
                kw["scalar_range"] = (lo, hi)
        target = mesh
        if valid is not None:
            # The whole mesh's defaults, over the cells that render.
            from ..defaults import parameters
            sigma, dt, _ = parameters(mesh, kw.pop("particle_size"), kw.pop("unit_distance"),
                                      kw["size"], kw["projection"], kw["subpixel"])
            kw.update(particle_size=sigma, unit_distance=dt)
            target = _cells_of(mesh, valid)
        estimate = api.estimate_particles(target, field, scene.transfer, **kw) \
            if target.n_cells else 0.0
    except (FieldError, OptionError, MeshError):
        print("\n".join(head + lines), flush=True)  # the description, then the error line
        raise
    lines.append(f"  particles (estimate, field {field}, {scene.members} members): "
                 f"{estimate:,.0f}  ({estimate * ParticleSet.BYTES_PER_PARTICLE / 1e6:,.1f} MB)")
    return lines


def _default_field_line(field, why, passed) -> str:
    words = {"id": "ids", "tag": "tags", "constant": "constant", "empty": "empty"}
    skipped = "; ".join(f"{words.get(role, role)} {', '.join(n for n in names if n != field)}"
                        for role, names in passed.items() if set(names) - {field})
    return f"  default field: {field} ({why}" + (f"; passed over: {skipped}" if skipped
                                                 else "") + ")"


def _sub_handle(mesh, a: int, b: int):
    from .. import _core

    o = mesh.offsets
    return _core.MeshHandle(mesh.points, mesh.cell_types[a:b],
                            np.ascontiguousarray(o[a:b + 1] - o[a]),
                            mesh.connectivity[o[a]:o[b]], mesh.cell_ids[a:b])


def rendering_cells(mesh, threads: int = 0) -> np.ndarray:
    """The mask of the cells sampling keeps (not degenerate, not inverted: the core's own
    test, docs/CONVENTIONS.md item 10), found by bisecting the cell ranges that hold invalid
    cells with the core's counts."""
    from .. import _core

    def invalid(a, b):
        d, i = _core.invalid_cells(_sub_handle(mesh, a, b), threads=int(threads))
        return d + i

    n = mesh.n_cells
    valid = np.ones(n, dtype=bool)
    total = invalid(0, n)
    stack = [(0, n, total)] if total else []
    while stack:
        a, b, k = stack.pop()
        if k == b - a:
            valid[a:b] = False
            continue
        mid = (a + b) // 2
        left = invalid(a, mid)
        for lo, hi, m in ((a, mid, left), (mid, b, k - left)):
            if m:
                stack.append((lo, hi, m))
    return valid


def _cells_of(mesh, keep: np.ndarray):
    """The mesh of the cells where ``keep`` is true (points, point fields and cell ids
    kept)."""
    from ..mesh import Mesh

    sizes = np.diff(mesh.offsets)[keep]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    starts = mesh.offsets[:-1][keep]
    index = np.repeat(starts - offsets[:-1], sizes) + np.arange(int(offsets[-1]))
    return Mesh(mesh.points, mesh.cell_types[keep], offsets, mesh.connectivity[index],
                dict(mesh.point_data), {k: v[keep] for k, v in mesh.cell_data.items()},
                cell_ids=mesh.cell_ids[keep], source=mesh.source)
