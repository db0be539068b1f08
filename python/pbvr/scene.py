"""The scene: one description of what to render, built once and consumed by everything.

A :class:`Scene` holds the input (a path, or the built-in sample), the field and the transfer
function, the sampling options and the view. The command line builds one from its arguments
(:meth:`Scene.from_args`), a program or a saved state from a dict or JSON
(:meth:`Scene.from_dict`, :meth:`Scene.from_json`; unknown keys are errors), and the CLI, the
benchmarks and later the viewer and the ranks of a distributed run take what they need from
it: the transfer function, the mesh, the camera, the sampling and view arguments of the API.

Every default is the API's (:mod:`pbvr.defaults`): a scene with nothing set renders what
``pbvr render`` with no options renders.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields, replace
from dataclasses import field as dataclass_field
from pathlib import Path

import numpy as np

from .camera import SCENE_CAMERA_READERS, Camera, read_json
from .defaults import (DEFAULT_REPETITIONS, DEFAULT_SAMPLER, DEFAULT_SIZE, MAX_REPETITIONS,
                       MAX_SUBPIXEL, PROJECTIONS, SAMPLERS, check_range, check_size)
from .errors import OptionError
from .transfer import DEFAULT_COLORMAP, TransferFunction

#: The version of the JSON form (``"pbvr_scene"`` key).
SCENE_VERSION = 1


@dataclass(frozen=True)
class Scene:
    # The input: a mesh file, a directory/glob/.pvtu of pieces, or None (built-in sample).
    input: str | None = None
    q: str | None = None
    time_step: int | None = None
    tetrahedra: bool = False
    # The transfer function.
    field: str | None = None
    colormap: str = DEFAULT_COLORMAP
    opacity: str | None = None
    scalar_range: tuple | None = None
    unit_distance: float | None = None
    # The particles.
    repetitions: int | None = None
    subpixel: int = 1
    sampler: str = DEFAULT_SAMPLER
    seed: int = 0
    particle_size: float | None = None
    # The view.
    size: tuple = DEFAULT_SIZE
    projection: str = "perspective"
    camera: Camera | None = None
    azimuth: float = 0.0
    elevation: float = 0.0
    zoom: float = 1.0
    background: tuple = (0.0, 0.0, 0.0)
    shading: bool = True
    # How to run.
    threads: int = 0
    target_noise: float | None = None
    #: A single .vtu of more cells than this (raw appended arrays) is read and sampled in
    #: ranges of about this many cells (None: :data:`pbvr.defaults.CHUNK_CELLS`; 0: whole).
    chunk_cells: int | None = None
    #: Surfaces drawn with the volume: normalised ``--surface``/``--isosurface`` texts
    #: (pbvr.surface_spec).
    surfaces: tuple = ()
    #: Clipping (docs/CONVENTIONS.md item 21): ``--clip-plane`` texts ``PX,PY,PZ,NX,NY,NZ``
    #: (the normal points into the kept half-space) and a ``--clip-box`` text.
    clip_planes: tuple = ()
    clip_box: str | None = None
    #: A second field colouring the particles (item 23), and the range its colour map spans
    #: (None: the field's min..max).
    colour_field: str | None = None
    colour_range: tuple | None = None
    #: Cell zones to render alone (an OpenFOAM case's ``cellZones``): the cells of any of them.
    cell_zones: tuple = ()
    _transfer: TransferFunction | None = dataclass_field(default=None, init=False, repr=False, compare=False)
    _clip: object = dataclass_field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "size", check_size(self.size))
        if self.projection not in PROJECTIONS:
            raise OptionError(f"unknown projection {self.projection!r}: use perspective or orthographic")
        if self.sampler not in SAMPLERS:
            raise OptionError(f"unknown sampler {self.sampler!r}: use one of {', '.join(SAMPLERS)}")
        if not 1 <= int(self.subpixel) <= MAX_SUBPIXEL:
            raise OptionError(f"sub-pixel level must be in 1..{MAX_SUBPIXEL}, got {self.subpixel}")
        if self.field is not None and not str(self.field).strip():
            raise OptionError("--field needs a field name (pbvr info lists them); leave it out "
                              "for the default field")
        if self.input is None and self.time_step is not None:
            raise OptionError("--time-step picks a step of an input with time steps; the "
                              "built-in sample has one")
        if self.repetitions is not None and not 1 <= int(self.repetitions) <= MAX_REPETITIONS:
            raise OptionError(f"repetition level must be in 1..{MAX_REPETITIONS}, got {self.repetitions}")
        if not 0 <= int(self.threads) <= 4096:
            raise OptionError(f"threads must be in 0..4096 (0: all cores), got {self.threads}")
        if self.scalar_range is not None:
            set_(self, "scalar_range", check_range(self.scalar_range))
        bg = tuple(float(c) for c in self.background)
        if len(bg) != 3 or not all(math.isfinite(c) and 0.0 <= c <= 1.0 for c in bg):
            raise OptionError(f"background must be three numbers in [0, 1], got {self.background!r}")
        set_(self, "background", bg)
        for name in ("azimuth", "elevation", "zoom"):
            if not math.isfinite(float(getattr(self, name))):
                raise OptionError(f"{name} must be finite, got {getattr(self, name)!r}")
        if not self.zoom > 0:
            raise OptionError(f"zoom must be positive, got {self.zoom:g}")
        for name in ("unit_distance", "particle_size", "target_noise"):
            v = getattr(self, name)
            if v is not None and not (float(v) > 0 and math.isfinite(float(v))):
                raise OptionError(f"{name.replace('_', ' ')} must be positive, got {float(v):g}")
        if self.chunk_cells is not None and not 0 <= int(self.chunk_cells) <= 2**40:
            raise OptionError(f"cells per chunk must be >= 0 (0: read whole), got "
                              f"{self.chunk_cells}")
        if self.target_noise is not None and self.subpixel != 1:
            raise OptionError("a noise target needs ensemble averaging (sub-pixel level 1)")
        if self.camera is not None and not isinstance(self.camera, Camera):
            set_(self, "camera", Camera.from_dict(self.camera, "scene camera"))
        from .surface_spec import parse_surface

        set_(self, "surfaces", tuple(parse_surface(str(t)).text for t in self.surfaces))
        from .clip import Clip

        set_(self, "clip_planes", tuple(str(t) for t in self.clip_planes))
        set_(self, "cell_zones", tuple(str(t) for t in self.cell_zones))
        set_(self, "_clip", Clip.from_text(self.clip_planes, self.clip_box))
        if self.colour_range is not None:
            if self.colour_field is None:
                raise OptionError("--color-range maps a --color-field; give --color-field too")
            set_(self, "colour_range", check_range(self.colour_range))
        # The transfer function is parsed once (and its errors raised here).
        set_(self, "_transfer", TransferFunction(self.colormap, self.opacity))

    # --- what the parts consume --------------------------------------------------------

    @property
    def transfer(self) -> TransferFunction:
        return self._transfer

    @property
    def clip(self):
        """The clip region (:class:`pbvr.Clip`), or None."""
        return self._clip

    def clip_colour_kwargs(self) -> dict:
        """The clip and colour-field keyword arguments of :func:`pbvr.sample` (empty when the
        scene has neither)."""
        kw = {}
        if self._clip is not None:
            kw["clip"] = self._clip
        if self.colour_field is not None:
            kw.update(colour_field=self.colour_field, colour_range=self.colour_range)
        return kw

    @property
    def members(self) -> int:
        """The repetition level: as given, else the default (1 with a sub-pixel level)."""
        if self.repetitions is not None:
            return int(self.repetitions)
        return 1 if self.subpixel > 1 else DEFAULT_REPETITIONS

    def sampling_kwargs(self, clip_colour: bool = False) -> dict:
        """The keyword arguments of :func:`pbvr.sample` (and ``sample_pieces``) but the mesh,
        the field and the transfer function; with ``clip_colour`` those of
        :meth:`clip_colour_kwargs` too."""
        kw = dict(scalar_range=self.scalar_range, repetitions=self.members,
                  subpixel=self.subpixel, sampler=self.sampler, seed=self.seed,
                  particle_size=self.particle_size, unit_distance=self.unit_distance,
                  size=self.size, projection=self.projection, threads=self.threads)
        return {**kw, **self.clip_colour_kwargs()} if clip_colour else kw

    def view_camera(self, mesh_or_bounds) -> Camera:
        """The camera: the scene's, or the default view of the mesh (or bounds), then the
        orbit and zoom."""
        cam = self.camera if self.camera is not None else \
            Camera.default(mesh_or_bounds, self.projection)
        return cam.orbit(self.azimuth, self.elevation, self.zoom)

    def view_kwargs(self, mesh_or_bounds) -> dict:
        """The keyword arguments of :func:`pbvr.render` and :class:`pbvr.Renderer` but the
        transfer function."""
        return dict(camera=self.view_camera(mesh_or_bounds), size=self.size,
                    background=self.background, shading=self.shading, threads=self.threads)

    def surface_objects(self, mesh, field: str, colour_field: str | None = None, clip=None,
                        pieces_of=None) -> list:
        """The scene's surfaces (:class:`pbvr.surfaces.Surface`) for ``mesh`` (None: a
        particle file, which can show only surface files), isosurfaces of ``field``; a mesh in
        pieces needs ``pieces_of`` (a fresh iterator of the pieces), read again for them."""
        from .surface_spec import build, parse_surface

        in_pieces = mesh is not None and not hasattr(mesh, "points")
        if self.surfaces and in_pieces and pieces_of is None:
            raise OptionError(f"{self.input}: surfaces of a mesh in pieces need its pieces")
        return [build(parse_surface(t), mesh, field, colour_field, clip,
                      pieces_of if in_pieces else None) for t in self.surfaces]

    def pieces(self, chunked: bool = True):
        """For a multi-piece input (.pvtu, directory, glob): a function returning a fresh
        iterator over its pieces; with ``chunked``, for a single .vtu of more than
        :attr:`chunk_cells` cells, one over ranges of its cells (:func:`pbvr.io.pieces.chunked_vtu`);
        else None."""
        from . import io
        from .defaults import CHUNK_CELLS
        from .io.pieces import chunked_vtu

        if self.input is None:
            return None
        path = Path(self.input)
        if not io.is_multi_piece(path):
            if not chunked or self.q or self.tetrahedra or self.time_step is not None:
                return None
            return chunked_vtu(path, CHUNK_CELLS if self.chunk_cells is None
                               else int(self.chunk_cells))
        from .io.formats import takes_time_step

        if self.q or self.tetrahedra or (self.time_step is not None and not takes_time_step(path)):
            raise OptionError(f"{self.input}: --q, --tetrahedra and --time-step do not apply to "
                              f"a mesh in pieces (--time-step: only to a decomposed OpenFOAM case)")
        step = self.time_step
        if self.cell_zones:
            zones, source = self.cell_zones, str(self.input)
            return lambda: zone_pieces(io.read_pieces(path, time_step=step), zones, source)
        return lambda: io.read_pieces(path, time_step=step)

    def load_mesh(self):
        """The mesh read whole (the built-in sample without an input)."""
        from . import io

        if self.input is None:
            if self.q:
                raise OptionError("--q needs an INPUT grid")
            mesh = io.sample_mesh(tetrahedra=self.tetrahedra)
        else:
            mesh = io.read(Path(self.input), q=self.q, tetrahedra=self.tetrahedra,
                           time_step=self.time_step)
        return select_zones(mesh, self.cell_zones) if self.cell_zones else mesh

    # --- construction -----------------------------------------------------------------

    @classmethod
    def from_args(cls, args) -> "Scene":
        """The scene of parsed command-line arguments (the options of ``pbvr render``; a
        subcommand without some of them gets their defaults)."""
        from .transfer import parse_range, parse_rgb, parse_size

        get = lambda name, default=None: getattr(args, name, default)  # noqa: E731
        camera = Camera.from_json(args.camera) if get("camera") else None
        return cls(
            input=None if get("input") is None else str(args.input), q=get("q"),
            time_step=get("time_step"), tetrahedra=bool(get("tetrahedra", False)),
            field=get("field"), colormap=get("colormap") or DEFAULT_COLORMAP,
            opacity=get("opacity"),
            scalar_range=parse_range(args.scalar_range) if get("scalar_range") else None,
            unit_distance=get("opacity_unit_distance"), repetitions=get("repetitions"),
            subpixel=1 if get("subpixel") is None else get("subpixel"),
            sampler=get("sampler") or DEFAULT_SAMPLER,
            seed=get("seed") or 0, particle_size=get("particle_size"),
            size=parse_size(get("size") or "512x512"), projection=get("projection") or "perspective",
            camera=camera, azimuth=get("azimuth", 0.0), elevation=get("elevation", 0.0),
            zoom=get("zoom", 1.0), background=parse_rgb(get("background") or "0,0,0"),
            shading=not get("no_shading", False), threads=_threads(get("threads")),
            target_noise=get("target_noise"), chunk_cells=get("chunk_cells"),
            surfaces=_surface_texts(args), clip_planes=tuple(get("clip_plane") or ()),
            clip_box=get("clip_box"), colour_field=get("color_field"),
            colour_range=parse_range(args.color_range) if get("color_range") else None,
            cell_zones=tuple(get("cell_zone") or ()))

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self) if not f.name.startswith("_")}
        if self.camera is not None:
            d["camera"] = json.loads(self.camera.to_json())
        for k in ("size", "scalar_range", "background", "surfaces", "clip_planes", "colour_range",
                  "cell_zones"):
            if d[k] is not None:
                d[k] = list(d[k])
        return {"pbvr_scene": SCENE_VERSION, **d}

    @classmethod
    def from_dict(cls, data: dict, source: str = "scene") -> "Scene":
        if not isinstance(data, dict):
            raise OptionError(f"{source}: a scene is a JSON object")
        data = dict(data)
        version = data.pop("pbvr_scene", SCENE_VERSION)
        if version != SCENE_VERSION:
            raise OptionError(f"{source}: scene version {version!r}; this pbvr reads {SCENE_VERSION}")
        allowed = {f.name for f in fields(cls) if not f.name.startswith("_")}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise OptionError(f"{source}: unknown scene keys {unknown}; allowed: {sorted(allowed)}")
        if data.get("camera") is not None:
            data["camera"] = Camera.from_dict(data["camera"], f"{source}: camera")
        for k in ("size", "scalar_range", "background", "surfaces", "clip_planes", "colour_range",
                  "cell_zones"):
            if isinstance(data.get(k), list):
                data[k] = tuple(data[k])
        try:
            return cls(**data)
        except (TypeError, ValueError) as e:
            if isinstance(e, OptionError):
                raise OptionError(f"{source}: {e}") from None
            raise OptionError(f"{source}: bad scene values ({e})") from None

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_json(cls, path) -> "Scene":
        return cls.from_dict(read_json(path, "scene"), str(path))

    def replace(self, **changes) -> "Scene":
        return replace(self, **changes)


def _surface_texts(args) -> tuple:
    """The normalised texts of ``--surface`` and ``--isosurface`` (in that order)."""
    from .surface_spec import parse_isosurface, parse_surface

    return tuple([parse_surface(t).text for t in getattr(args, "surface", None) or []] +
                 [parse_isosurface(t).text for t in getattr(args, "isosurface", None) or []])


#: The environment variable that sets the default thread count.
THREADS_ENV = "PBVR_NUM_THREADS"


def _threads(n) -> int:
    import os

    if n is None:
        env = os.environ.get(THREADS_ENV, "")
        try:
            n = int(env) if env else 0
        except ValueError:
            raise OptionError(f"{THREADS_ENV}={env!r} is not a number of threads") from None
    if n < 0 or n > 4096:
        raise OptionError(f"--threads must be in 0..4096 (0: all cores), got {n}")
    return int(n)


def camera_of_scene_file(data: dict, source: str) -> Camera:
    """The camera of a scene file (its camera, then its orbit and zoom, validated as a
    scene's): what :meth:`pbvr.Camera.from_json` gives for one."""
    scene = Scene.from_dict(data, source)
    if scene.camera is None:
        raise OptionError(f"{source}: a scene file without a camera (its view is the "
                          f"default view of its mesh): render it with --state instead")
    return scene.view_camera(None)


SCENE_CAMERA_READERS.append(camera_of_scene_file)

__all__ = ["Scene", "SCENE_VERSION", "THREADS_ENV", "camera_of_scene_file"]


def select_zones(mesh, names):
    """The cells of ``mesh`` in any of the cell zones ``names`` (``mesh.sets["cell_zones"]``), as
    a mesh of their own with their global ids (which key the random streams: with the whole
    mesh's sampling values given, its particles are the whole mesh's there) and fields; its
    source says so."""
    from .mesh import mesh_part

    zones = (getattr(mesh, "sets", None) or {}).get("cell_zones", {})
    missing = [n for n in names if n not in zones]
    if missing:
        known = ", ".join(repr(n) for n in zones) or "none"
        raise OptionError(f"{mesh.source}: no cell zone {missing[0]!r} (cell zones: {known})")
    cells = np.unique(np.concatenate([np.asarray(zones[n], np.int64) for n in names]))
    if cells.size == 0:
        raise OptionError(f"{mesh.source}: cell zone(s) {', '.join(names)} hold no cells")
    part = mesh_part(mesh, cells)
    part.source = f"{mesh.source} (cell zone{'s' if len(names) > 1 else ''} {', '.join(names)})"
    part.skipped = getattr(mesh, "skipped", {})
    return part


def zone_pieces(pieces, names, source: str):
    """The cells in any of the cell zones ``names`` of each piece (a decomposed case's
    processors hold their shares of its zones), pieces without any left out; an
    :class:`OptionError` once the pieces are read if a zone is in none of them."""
    seen, found = set(), set()
    yield from zone_shares(pieces, names, seen, found)
    check_zones_found(names, seen, found, source)


def zone_shares(pieces, names, seen: set, found: set):
    """The cells of each of ``pieces`` in any of the cell zones ``names`` (pieces without any
    left out); adds the zone names the pieces have to ``seen``, and those of ``names`` among
    them to ``found``."""
    for piece in pieces:
        zones = (getattr(piece, "sets", None) or {}).get("cell_zones", {})
        seen.update(zones)
        found.update(n for n in names if n in zones)
        here = [n for n in names if n in zones and len(zones[n])]
        if here:
            yield select_zones(piece, here)


def check_zones_found(names, seen: set, found: set, source: str) -> None:
    """An :class:`OptionError` naming the first of ``names`` no piece has (``found``: those
    some piece has; ``seen``: every zone name of the pieces)."""
    missing = [n for n in names if n not in found]
    if missing:
        known = ", ".join(repr(n) for n in sorted(seen)) or "none"
        raise OptionError(f"{source}: no cell zone {missing[0]!r} in its pieces (cell zones: {known})")
