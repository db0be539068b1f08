"""``pbvr sample [INPUT] -o PARTICLES.pbvr``: sample particles once, render them later.

The particle file (layout in :mod:`pbvr.particle_file`) keeps the particles with the options
that made them; ``pbvr render PARTICLES.pbvr`` draws them with any camera, colour map and image
size, and gives the image ``pbvr render INPUT`` gives with the same options.
"""

from __future__ import annotations

from .. import particle_file
from ..plan import inputs
from . import options


def add_parser(sub) -> None:
    p = sub.add_parser("sample", help="sample particles from a mesh into a .pbvr file",
                       description="Sample particles from INPUT with the density the transfer "
                                   "function gives (the same options as `pbvr render`) and "
                                   "save them to a .pbvr particle file, which `pbvr render "
                                   "FILE.pbvr` draws with any camera and colour map. --size "
                                   "and --projection set the default particle size (one pixel "
                                   "at the mesh centre in the default view). Without INPUT, "
                                   "samples the built-in NASA Blunt Fin sample.")
    options.add_input(p)
    p.add_argument("-o", "--output", default="particles.pbvr", metavar="OUT.pbvr",
                   help="particle file to write (default particles.pbvr)")
    p.add_argument("--export-ply", metavar="FILE.ply",
                   help="also write the particles as a binary PLY point cloud: x y z scalar "
                        "nx ny nz (float) member (int)")
    p.add_argument("--force", action="store_true",
                   help="replace outputs even if they are not files pbvr wrote")
    options.add_transfer(p)
    options.add_sampling(p)
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(run=run)


def run(args) -> int:
    from .. import distributed

    comm = distributed.world()
    if comm is not None:
        return _run_distributed(args, comm)
    # Check the cheap options, and that the outputs may be written, before the expensive work.
    out = particle_file.check_output(args.output, particle_file.SUFFIX, force=args.force)
    ply = None
    if args.export_ply:
        ply = particle_file.check_output(args.export_ply, particle_file.PLY_SUFFIX,
                                         force=args.force)
    scene = options.scene(args)
    mesh, pieces = inputs.load(scene)
    particles, _ = options.sample_input(args, scene, mesh, pieces)
    particles.options["opacity"] = scene.opacity if scene.opacity is not None else \
        [list(p) for p in scene.transfer.opacity_points]
    particles.options["colormap"] = scene.colormap
    particle_file.save_particles(out, particles, force=args.force)
    options.say(args, f"wrote {out}")
    if ply is not None:
        particle_file.export_ply(ply, particles, force=args.force)
        options.say(args, f"wrote {ply}")
    return 0


def _run_distributed(args, comm) -> int:
    """`mpiexec -n N pbvr sample ...`: each rank samples its cells, the particles move to the
    ranks of their members, and each rank writes its members' particles into the one .pbvr
    file (readable by a single process; rank 0 writes the header)."""
    import os

    from .. import distributed
    from ..errors import PbvrError

    rank, size = comm.Get_rank(), comm.Get_size()
    try:
        out = particle_file.check_output(args.output, particle_file.SUFFIX, force=args.force) \
            if rank == 0 else None
        if args.export_ply and rank == 0:
            particle_file.check_output(args.export_ply, particle_file.PLY_SUFFIX, force=args.force)
        scene = options.scene(args)
        if scene.threads == 0:
            scene = scene.replace(threads=max(1, (os.cpu_count() or 1) // size))
        parts, source = distributed.scene_parts(scene, comm)
        local, stats = distributed.member_block(parts, scene.field, scene.transfer, comm=comm,
                                                **scene.sampling_kwargs(clip_colour=True))
        local.options["opacity"] = scene.opacity if scene.opacity is not None else \
            [list(p) for p in scene.transfer.opacity_points]
        local.options["colormap"] = scene.colormap
        written = particle_file.save_particles_parallel(out if rank == 0 else args.output, local, comm,
                                                        repetitions=scene.members, stats=stats,
                                                        force=args.force)
        if rank == 0:
            options.say(args, f"{source}: {size} ranks, each writing its members; wrote {written}")
        if args.export_ply:
            ply = particle_file.export_ply_parallel(args.export_ply, local, comm,
                                                    repetitions=scene.members, force=args.force)
            if rank == 0:
                options.say(args, f"wrote {ply}")
        return 0
    except (PbvrError, OSError) as e:
        return options.abort_ranks(comm, e)

