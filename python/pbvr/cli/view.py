"""``pbvr view [INPUT]``: the interactive level-of-detail viewer in the browser."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import OptionError
from ..plan import inputs
from . import options


#: The opening view and transfer function of the built-in sample (those of `make demo`).
SAMPLE_VIEW = dict(tetrahedra=True, field="density", azimuth=-50.0, elevation=35.0, zoom=1.1,
                   scalar_range=(0.9, 3.0), opacity="0:0,0.06:0,0.12:0.05,0.4:0.15,1:0.6",
                   colormap="turbo")


def _untouched(args) -> bool:
    """No option of the view or the transfer function was given."""
    return all(getattr(args, k) in (None, False) for k in ("field", "colormap", "opacity",
                                                           "scalar_range", "camera")) and \
        (args.azimuth, args.elevation, args.zoom) == (0.0, 0.0, 1.0)


def add_parser(sub) -> None:
    p = sub.add_parser("view", help="explore a mesh in the browser (level of detail)",
                       description="Serve an interactive viewer of INPUT on this machine and "
                                   "open it in the browser: coarse images from a few members "
                                   "while the camera moves, refined member by member when it "
                                   "stops. Prints one line with the URL; its random token is "
                                   "required for every request. Binds to 127.0.0.1 unless "
                                   "--host says otherwise (over SSH: ssh -L PORT:127.0.0.1:PORT). "
                                   "Stop it with Ctrl-C. Without INPUT: the built-in NASA Blunt "
                                   "Fin sample, in the view of make demo (tetrahedra, turbo, its "
                                   "range and opacity, azimuth -50, elevation 35) unless a field, "
                                   "colour-map, opacity, range or view option is given.")
    options.add_input(p)
    options.add_transfer(p)
    options.add_sampling(p)
    options.add_view(p)
    options.add_surfaces(p)
    p.add_argument("--state", metavar="FILE.json",
                   help="start from a saved viewer state (the other options are then ignored)")
    p.add_argument("--target-noise", type=float, metavar="E",
                   help="refine until the estimated standard error is at most E (capped by "
                        "--repetitions)")
    p.add_argument("--interactive-members", type=int, metavar="K",
                   help="members drawn while the camera moves (default: as many as keep 20 "
                        "frames per second, measured)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=0, help="port (default: a free one)")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser")
    p.add_argument("-q", "--quiet", action="store_true", help="print only the URL and errors")
    p.set_defaults(run=run)


def run(args) -> int:
    try:
        from ..viewer import serve
    except ImportError as e:  # trame is an optional dependency
        raise OptionError(f"the viewer needs trame ({e.name} is missing): "
                          f"pip install 'pbvr[view]'") from None
    from ..scene import Scene

    scene = Scene.from_json(args.state) if args.state else options.scene(args)
    if not args.state and args.input is None and _untouched(args):
        # The built-in sample opens on a view that shows its features (the compressed layer
        # behind the bow shock ahead of the fin, and the wake along it; the free stream,
        # density below 1.06, is transparent), as `make demo` renders it.
        scene = scene.replace(**SAMPLE_VIEW)
    if args.interactive_members is not None and args.interactive_members < 1:
        raise OptionError(f"--interactive-members must be at least 1, got {args.interactive_members}")
    if not 0 <= args.port <= 65535:
        raise OptionError(f"--port must be in 0..65535, got {args.port}")
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        print(f"pbvr: warning: serving on {args.host}: anyone who can reach it and has the URL's "
              f"token can see the data", file=sys.stderr)
    from .. import distributed

    comm = distributed.world()
    if comm is not None:
        return _view_distributed(args, scene, comm, serve)
    options.say(args, f"loading {scene.input or 'the built-in sample'} ...")
    mesh = viewer_mesh(scene, lambda text: options.say(args, text))
    inputs.check_before_serving(scene, mesh)
    serve(scene, mesh, host=args.host, port=args.port, open_browser=not args.no_browser,
          on_url=lambda url: print(f"pbvr: viewer at {url}", flush=True),
          interactive_members=args.interactive_members)
    return 0


def viewer_mesh(scene, say=lambda text: None):
    """The mesh the viewer holds (it resamples at will): read whole; a mesh in pieces (a
    ``.pvtu``, a directory or glob of pieces, a decomposed OpenFOAM case) is read with its
    pieces joined, as :func:`pbvr.read` joins them (global cell ids kept: the particles are
    those of the pieces), and so are its other time steps."""
    if scene.pieces(chunked=False) is not None:
        say(f"{scene.input}: a mesh in pieces, joined (the viewer holds the mesh whole; "
            f"mpiexec -n N pbvr view spreads it over ranks)")
        return scene.load_mesh()
    mesh, _ = inputs.load(scene, chunked=False)
    return mesh


def _view_distributed(args, scene, comm, serve) -> int:
    """`mpiexec -n N pbvr view`: rank 0 serves the page; every rank samples its cells and
    draws its members for each frame (pbvr.distributed)."""
    from .. import distributed
    from ..errors import PbvrError

    rank = comm.Get_rank()
    try:
        parts, source = distributed.scene_parts(scene, comm)
        bounds = distributed.global_bounds(parts, comm)  # the default camera frames them
    except PbvrError as e:
        return options.abort_ranks(comm, e)
    if rank != 0:
        try:
            distributed.serve_worker(parts, comm)
        except Exception as e:  # noqa: BLE001 - whatever ends a worker must end every rank
            return options.abort_ranks(comm, e)
        return 0
    if not parts:
        return options.abort_ranks(comm, OptionError(
            f"{source}: rank 0 holds no cells of the mesh (it has too few for "
            f"{comm.Get_size()} ranks); run with fewer"))
    ui_mesh = next((p for p in parts if p.n_cells), parts[0])  # field names and histogram
    # The time steps of the input (the page's slider; each rank reads its share of a step).
    from .. import io

    path = Path(scene.input) if scene.input is not None else None
    if path is not None and io.takes_time_step(path):
        times = io.time_steps(path)
        if len(times) > 1:
            step = scene.time_step if scene.time_step is not None else len(times) - 1
            ui_mesh.metadata = {**(getattr(ui_mesh, "metadata", None) or {}),
                                "time_steps": len(times), "time_step": step % len(times)}
    from ..viewer.distributed_engine import DistributedEngine

    factory = lambda sc, mesh, **kw: DistributedEngine(sc, parts, mesh, comm, bounds, **kw)  # noqa: E731
    serve(scene, ui_mesh, host=args.host, port=args.port, open_browser=not args.no_browser,
          on_url=lambda url: print(f"pbvr: viewer at {url} ({comm.Get_size()} ranks)", flush=True),
          interactive_members=args.interactive_members, engine_factory=factory)
    return 0

