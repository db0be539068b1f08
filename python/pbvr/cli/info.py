"""``pbvr info INPUT``: the mesh summary and the particle count the options would give."""

from __future__ import annotations

import numpy as np

from .. import api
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


def run(args) -> int:
    if args.input and str(args.input).lower().endswith(".pbvr"):
        return _particle_file(args.input)
    scene = options.scene(args)
    mesh = scene.load_mesh()
    lines = [f"{mesh.source}"]
    lines.append(f"  cells: {mesh.n_cells:,}  (" + ", ".join(
        f"{name} {n:,}" for name, n in mesh.cell_type_counts().items()) + ")")
    skipped = getattr(mesh, "skipped", None) or {}
    if skipped:
        lines.append("  not read (cell types pbvr does not render): " + ", ".join(
            f"{name} {n:,}" for name, n in skipped.items()))
    if mesh.n_cells:
        bad = api.invalid_cells(mesh, scene.threads)
        lines.append(f"  invalid cells (skipped when rendering): {bad['degenerate']:,} degenerate, "
                     f"{bad['inverted']:,} inverted")
    lines.append(f"  points: {mesh.n_points:,}")
    meta = getattr(mesh, "metadata", None) or {}
    if meta.get("time_steps"):
        lines.append(f"  time steps: {meta['time_steps']} (fields of step {meta['time_step']}, "
                     f"t = {meta['time']:.6g}; choose with --time-step)")
    if getattr(mesh, "pieces", None):
        lines.append(f"  pieces: {mesh.pieces}")
    lo, hi = mesh.bounds()
    lines.append("  bounds: " + "  ".join(f"{a}=[{_fmt(l)}, {_fmt(h)}]"
                                          for a, l, h in zip("xyz", lo, hi)))
    lines.append("  fields:")
    for kind, data in (("point", mesh.point_data), ("cell", mesh.cell_data)):
        for name, arr in data.items():
            arr = np.asarray(arr)
            comps = 1 if arr.ndim == 1 else arr.shape[1]
            values = arr if comps == 1 else np.linalg.norm(arr, axis=1)
            finite = values[np.isfinite(values)]
            rng = f"[{_fmt(finite.min())}, {_fmt(finite.max())}]" if finite.size else "(no values)"
            what = "" if comps == 1 else f" {comps} components, magnitude"
            bad = values.size - finite.size
            lines.append(f"    {name} ({kind}{what}): {rng}" + (f", {bad} NaN/Inf" if bad else ""))
    kw = scene.sampling_kwargs()
    for k in ("sampler", "seed"):
        kw.pop(k)
    estimate = api.estimate_particles(mesh, scene.field, scene.transfer, **kw)
    field = scene.field or api.default_field(mesh)
    lines.append(f"  particles (estimate, field {field}, {scene.members} members): "
                 f"{estimate:,.0f}  ({estimate * ParticleSet.BYTES_PER_PARTICLE / 1e6:,.1f} MB)")
    print("\n".join(lines))
    return 0
