"""``pbvr reference [INPUT] -o REF.png``: the reference image, the emission-absorption
integral that ``pbvr render`` with the same options converges to (pbvr.reference)."""

from __future__ import annotations

import time
from pathlib import Path

from ..output import save_image
from ..errors import MeshError, OptionError
from ..reference import DEFAULT_SUPERSAMPLE, MAX_SUPERSAMPLE, reference
from . import options


def add_parser(sub) -> None:
    p = sub.add_parser("reference", help="ray-integrate the image PBVR converges to",
                       description="Integrate the emission-absorption model along view depth, "
                                   "averaged over each pixel's particle footprint: the image "
                                   "that `pbvr render` with the same options converges to as "
                                   "the repetitions grow. It takes render's options; those "
                                   "that only choose particles (--repetitions, --subpixel, "
                                   "--sampler, --seed) are accepted and do not change it.")
    options.add_input(p)
    p.add_argument("-o", "--output", default="reference.png", metavar="OUT",
                   help="output image: .png (8-bit) or .npy (float32 HxWx3); default "
                        "reference.png")
    p.add_argument("--force", action="store_true",
                   help="replace OUT even if it is not an image pbvr wrote")
    options.add_transfer(p)
    options.add_sampling(p)
    options.add_view(p)
    options.add_surfaces(p)
    g = p.add_argument_group("integration")
    g.add_argument("--supersample", type=int, default=DEFAULT_SUPERSAMPLE, metavar="K",
                   help=f"sample each pixel's footprint with K x K lines (default "
                        f"{DEFAULT_SUPERSAMPLE})")
    g.add_argument("--step", type=float, metavar="DZ",
                   help="step in view depth, world units (default: opacity unit distance / 4; "
                        "a quarter of the cell size in smaller cells)")
    p.add_argument("--stats", metavar="FILE.json",
                   help="write cells, skipped cells, step, lines, samples and seconds as JSON")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run)


def run(args) -> int:
    from ..particle_file import is_particle_file

    out = Path(args.output)
    if out.suffix.lower() not in (".png", ".npy"):
        raise OptionError(f"{out}: output must end in .png or .npy")
    options.check_stats(args)
    if args.input is not None and is_particle_file(args.input):
        raise OptionError(f"{args.input}: a particle file; the reference integrates a mesh")
    if not 1 <= args.supersample <= MAX_SUPERSAMPLE:
        raise OptionError(f"--supersample must be in 1..{MAX_SUPERSAMPLE}, got {args.supersample}")
    if args.step is not None and not args.step > 0:
        raise OptionError(f"--step must be a positive length, got {args.step:g}")
    scene = options.scene(args)
    mesh = scene.load_mesh()
    if mesh.n_cells == 0:
        raise MeshError(f"{mesh.source}: the mesh has no cells")
    size = scene.size
    from ..defaults import default_field
    from ..surface_spec import check_files

    check_files(scene.surfaces)
    surfaces = scene.surface_objects(mesh, scene.field or default_field(mesh), scene.colour_field,
                                     scene.clip)
    options.say(args, f"{mesh.source}: {mesh.n_cells:,} cells, {mesh.n_points:,} points; integrating "
               f"{size[0]}x{size[1]} pixels with {args.supersample}x{args.supersample} lines each")
    t0 = time.perf_counter()
    image, stats = reference(mesh, scene.field, scene.transfer, **scene.view_kwargs(mesh),
                             scalar_range=scene.scalar_range, particle_size=scene.particle_size,
                             unit_distance=scene.unit_distance, projection=scene.projection,
                             supersample=args.supersample, step=args.step, return_stats=True,
                             surfaces=surfaces, clip=scene.clip, colour_field=scene.colour_field,
                             colour_range=scene.colour_range)
    seconds = time.perf_counter() - t0
    options.say(args, f"integrated in {seconds:.3f} s (step {stats['step']:.6g}, "
               f"{stats['samples']:,} samples)")
    save_image(out, image, force=args.force)
    options.say(args, f"wrote {out}")
    if args.stats:
        record = {"input": mesh.source, "width": size[0], "height": size[1], "seconds": seconds,
                  **{k: (list(v) if isinstance(v, tuple) else v) for k, v in stats.items()}}
        from ..output import write_stats

        write_stats(args.stats, record)
    return 0
