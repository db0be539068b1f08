"""Options shared by the subcommands; they become one :class:`pbvr.scene.Scene`.

Every default here is the API's default (pbvr.defaults), so the CLI and Python agree.
"""

from __future__ import annotations

import argparse
import sys

from .. import defaults
from ..annotate import POSITIONS as COLORBAR_POSITIONS
from ..plan import inputs
from ..scene import THREADS_ENV, Scene
from ..transfer import DEFAULT_COLORMAP, DEFAULT_OPACITY


def add_input(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", nargs="?", metavar="INPUT",
                   help="mesh file: VTK .vtu/.vts/.vtk, ParaView .pvd/.vtm, Gmsh .msh, XDMF "
                        ".xdmf, Exodus .e/.exo/.ex2, CGNS .cgns, an OpenFOAM case (directory or "
                        ".foam), AVS UCD or Abaqus .inp, KVSML .kvsml, PLOT3D grid "
                        ".xyz/.bin/.x/.g/.p3d (its Q "
                        "file is found beside it or given with --q); several pieces as a .pvtu, "
                        "a directory or a quoted glob ('out_*.vtu'); for render, also a .pbvr "
                        "particle file. Default: the built-in NASA Blunt Fin sample")
    p.add_argument("--q", metavar="QFILE", help="PLOT3D Q (solution) file for INPUT")
    p.add_argument("--time-step", type=int, metavar="N",
                   help="time step of an Exodus II file, a .pvd collection, a CGNS or XDMF file "
                        "or an OpenFOAM case, from 0 (default: the last; -1 too)")
    p.add_argument("--chunk-cells", type=int, default=None, metavar="N",
                   help=f"read and sample a single .vtu of more than N cells (raw appended "
                        f"arrays) in ranges of about N cells, holding one range in memory "
                        f"(default {defaults.CHUNK_CELLS:,}; 0: read it whole)")
    p.add_argument("--tetrahedra", action="store_true",
                   help="split structured hexahedra into 6 tetrahedra each (along the diagonal "
                        "from local node 0 to 6; conforming between neighbours)")


def add_time_series(p: argparse.ArgumentParser) -> None:
    """``pbvr render``'s options for a series of time steps (:mod:`pbvr.cli.series`)."""
    g = p.add_argument_group("time series")
    g.add_argument("--time-steps", metavar="all|A:B[:S]",
                   help="render several time steps of INPUT (all, or steps A to B, B included, "
                        "every S-th) with one camera, scalar range, particle size and unit "
                        "distance over all of them; -o names the directory of the frames "
                        "(DIR/, written as DIR/step_NNNN.png)")
    g.add_argument("--movie", metavar="OUT.gif|OUT.mp4",
                   help="with --time-steps, also write the frames as a movie: an animated GIF, "
                        "or an H.264 MP4 (ffmpeg from the imageio-ffmpeg package) (without "
                        "-o DIR/, only the movie)")
    g.add_argument("--fps", type=float, metavar="F", help="frames per second of --movie "
                                                          "(default 10)")


def add_transfer(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("transfer function")
    g.add_argument("--field", metavar="NAME",
                   help="scalar field (any name, gmsh:physical too); vector fields as "
                        "NAME:magnitude, NAME:x|y|z or NAME:K (default: the first varying "
                        "field that is not an id or tag array)")
    g.add_argument("--colormap", default=None, metavar="NAME",
                   help=f"viridis, coolwarm, rainbow, grayscale, plasma, inferno, magma, "
                        f"cividis, turbo, jet, or a ParaView preset FILE.json[:NAME] "
                        f"(default {DEFAULT_COLORMAP})")
    g.add_argument("--opacity", default=None, metavar="SPEC", type=_checked(_parse_opacity),
                   help=f"piecewise-linear opacity on the normalised scalar, T:ALPHA,... "
                        f"(default {DEFAULT_OPACITY}, or the preset's opacity points)")
    g.add_argument("--range", dest="scalar_range", metavar="MIN:MAX", type=_checked(_parse_range),
                   help="scalar range mapped to [0, 1] (default: the field's range)")
    g.add_argument("--opacity-unit-distance", type=float, metavar="DT",
                   help="length over which a segment has the opacity ALPHA, world units "
                        "(default: bounding-box diagonal / 100)")


def add_sampling(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("particles")
    g.add_argument("--repetitions", type=int, metavar="L_R",
                   help=f"ensemble members averaged (default {defaults.DEFAULT_REPETITIONS}; 1 with "
                        f"--subpixel)")
    g.add_argument("--subpixel", type=int, default=1, metavar="L_S",
                   help="the paper's sub-pixel average: particles of size sigma/L_S rendered "
                        "into an L_S times larger buffer (1..32; default 1: off)")
    g.add_argument("--sampler", choices=defaults.SAMPLERS, default=defaults.DEFAULT_SAMPLER,
                   help="poisson: exact (default); metropolis: the paper's chain (biased); "
                        "uniform: the paper's comparison")
    g.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    g.add_argument("--particle-size", type=float, metavar="SIGMA",
                   help="particle side length, world units (default: one pixel at the mesh "
                        "centre in the default view)")
    g.add_argument("--size", default="512x512", metavar="WxH", type=_checked(_parse_size),
                   help="image size in pixels (default 512x512)")
    g.add_argument("--projection", choices=("perspective", "orthographic"),
                   default="perspective", help="default perspective")
    g.add_argument("--threads", type=int, default=None, metavar="N",
                   help=f"worker threads (default: ${THREADS_ENV}, else all cores)")
    g.add_argument("--cell-zone", action="append", metavar="NAME",
                   help="render only the cells of this cell zone (an OpenFOAM case's "
                        "cellZones; a CGNS file's zones as BASE/ZONE and its bases; listed by "
                        "pbvr info); repeatable: the cells of any")
    add_clip_colour(p)


# The checks of the values above at parse time (usage errors, exit 2, before any input is
# read); the scene parses the same texts again (pbvr.scene.Scene.from_args).
def _late(module: str, name: str):
    """``pbvr.<module>.<name>``, imported at its first call (the parser is built at start-up)."""
    def parse(text):
        import importlib

        return getattr(importlib.import_module(f"pbvr.{module}"), name)(text)

    parse.__name__ = name
    return parse


_parse_opacity = _late("transfer", "parse_opacity")
_parse_range = _late("transfer", "parse_range")
_parse_size = _late("transfer", "parse_size")
_parse_rgb = _late("transfer", "parse_rgb")
_parse_surface = _late("surface_spec", "parse_surface")
_parse_isosurface = _late("surface_spec", "parse_isosurface")


def _checked(parse):
    """An argparse type that checks a value with ``parse`` (one-line usage errors, exit 2)
    and keeps its text."""
    def check(text: str) -> str:
        from ..errors import OptionError

        try:
            parse(text)
        except OptionError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
        return text

    check.__name__ = parse.__name__
    return check


def add_clip_colour(p: argparse.ArgumentParser) -> None:
    """Clipping and the colour field (docs/CONVENTIONS.md items 21, 23)."""
    from ..clip import Clip
    from ..transfer import parse_range

    g = p.add_argument_group("clipping and colour field")
    g.add_argument("--clip-plane", action="append", type=_checked(Clip.parse_plane),
                   metavar="PX,PY,PZ,NX,NY,NZ",
                   help="keep the half-space on the side the normal (NX,NY,NZ) points to, of "
                        "the plane through (PX,PY,PZ): the points x with (x - P) . N >= 0; "
                        "repeatable (the region kept is on the kept side of every plane). "
                        "Example: --clip-plane 0,0,0,1,0,0 keeps x >= 0")
    g.add_argument("--clip-box", type=_checked(Clip.parse_box),
                   metavar="XMIN:XMAX,YMIN:YMAX,ZMIN:ZMAX",
                   help="keep the inside of this box (six planes whose normals point inwards); "
                        "with --clip-plane, the part of the box they keep")
    g.add_argument("--color-field", metavar="NAME",
                   help="colour the particles by this field (point or cell; vector fields as "
                        "for --field) while --field sets their density and normals")
    g.add_argument("--color-range", type=_checked(parse_range), metavar="A:B",
                   help="range of --color-field that the colour map spans (default: its "
                        "min..max)")


def add_view(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("view")
    g.add_argument("--camera", metavar="FILE.json",
                   help="VTK-style camera: position, focal_point, view_up, view_angle or "
                        "parallel_scale, parallel_projection; or a scene or viewer state file "
                        "(pbvr view's State), whose view it takes")
    g.add_argument("--azimuth", type=float, default=0.0, metavar="DEG",
                   help="rotate the camera about the view-up axis through the focal point")
    g.add_argument("--elevation", type=float, default=0.0, metavar="DEG",
                   help="rotate the camera about the horizontal axis through the focal point")
    g.add_argument("--zoom", type=float, default=1.0,
                   help="magnify by this factor (particles keep their size; >1 gives larger "
                        "footprints)")
    g.add_argument("--background", default="0,0,0", metavar="R,G,B", type=_checked(_parse_rgb),
                   help="background colour, each in [0, 1] (default 0,0,0)")
    g.add_argument("--no-shading", action="store_true", help="unlit colours")


def add_annotations(p: argparse.ArgumentParser, *, series: bool = False) -> None:
    """The annotations drawn onto the image after it is rendered (:mod:`pbvr.annotate`)."""
    g = p.add_argument_group("annotations (drawn onto the image; without them its pixels are "
                             "the render's)")
    g.add_argument("--colorbar", nargs="?", const="right", default=None,
                   choices=COLORBAR_POSITIONS, metavar="POSITION",
                   help="a scalar bar: the colour field's name, its range and ticks, the "
                        "colour map with the opacity ramp drawn over it; POSITION right "
                        "(default), left, top or bottom")
    g.add_argument("--axes", action="store_true",
                   help="an orientation triad (x red, y green, z blue) in the lower-left corner")
    g.add_argument("--title", metavar="TEXT", help="TEXT centred at the top of the image")
    if series:
        g.add_argument("--time-label", action="store_true",
                       help="with --time-steps, each frame's time (t = ...) in its top-left "
                            "corner")


def add_surfaces(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("surfaces (drawn into every member with the volume)")
    g.add_argument("--surface", action="append", metavar="SOURCE[:ALPHA[:COLOUR]]",
                   type=_checked(_parse_surface),
                   help="a surface: boundary (the mesh's external faces, quadratic faces "
                        "curved), sideset:NAME (Exodus), patch:NAME (OpenFOAM), clip (the "
                        "faces cut by --clip-plane/"
                        "--clip-box) or a file (STL, OBJ, PLY, .vtp, .vtk polydata); ALPHA its "
                        "opacity in [0, 1] (default 0.3 for boundary, 0.5 for side sets, patches and "
                        "files, 1 for clip), COLOUR a name, #rrggbb, R,G,B or field (the colour "
                        "map of the field); repeatable. Example: --surface boundary:0.3:grey")
    g.add_argument("--isosurface", action="append", metavar="VALUE[:ALPHA[:COLOUR]]",
                   type=_checked(_parse_isosurface),
                   help="the surface where the field equals VALUE (default opacity 0.5, "
                        "coloured by the colour map: at VALUE, or by --color-field where "
                        "given); repeatable")


def say(args, text: str) -> None:
    """Progress on stderr, unless --quiet."""
    if not args.quiet:
        print(f"pbvr: {text}", file=sys.stderr, flush=True)


def abort_ranks(comm, error) -> int:
    """Under MPI: end every rank after ``error`` with one line, ``pbvr: error: rank R: ...``
    naming the rank where it arose, printed once (:mod:`.rank_error`): an error on one rank
    must not leave the others waiting in a collective. Returns 1, for a caller that gets
    control back."""
    from .rank_error import end_ranks

    return end_ranks(comm, error)


def check_stats(args) -> None:
    """``--stats`` checked before the work: a ``.json`` file pbvr may write (output.py's rule),
    and not one of the files the command reads."""
    if not getattr(args, "stats", None):
        return
    from ..output import check_stats_output

    colormap = getattr(args, "colormap", None)
    preset = colormap.split(":", 1)[0] if colormap and ".json" in colormap.lower() else None
    surfaces = [text.split(":", 1)[0] for text in (getattr(args, "surface", None) or [])]
    inputs = [getattr(args, k, None) for k in ("input", "camera", "state", "q")] + [preset, *surfaces]
    check_stats_output(args.stats, force=getattr(args, "force", False), inputs=inputs)


def scene(args) -> Scene:
    """The one scene description of the command's arguments (pbvr.scene), or of the state
    file that ``--state`` names (the viewer's Save; its input, transfer function, sampling,
    camera and size replace the options)."""
    if getattr(args, "state", None):
        return Scene.from_json(args.state)
    return Scene.from_args(args)


def sample_input(args, scene: Scene, mesh, pieces_of):
    """Sample ``mesh`` (or its pieces, one at a time) as ``scene`` says, printing what it
    does (:func:`pbvr.plan.inputs.sample_saying`); ``(particles, seconds)``."""
    return inputs.sample_saying(scene, mesh, pieces_of, say=lambda text: say(args, text))
