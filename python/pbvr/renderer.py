"""The renderer the caller owns: a film that grows member by member.

    renderer = pbvr.Renderer(tf, camera=camera, size=(512, 512))
    renderer.add(coarse)            # members 0..1: an image at once
    first = renderer.image()
    renderer.add(rest)              # the other members: the image refines
    final = renderer.image()        # the same bits as pbvr.render(all of them)

It keeps the core's thread pool, binned records, per-thread scratch and the film (the exact
integer sums of the members drawn; docs/CONVENTIONS.md item 4) between calls. A new camera,
size, transfer function or shading drops the members drawn, nothing else; the background is
applied when the image is read. Two renderers of the same view holding disjoint members merge
exactly (:meth:`Renderer.merge`): the sums of independent members add up, while a member's
pixel, the nearest particle over all cells, does not split over cells.

The colour map is applied over the particles' scalar range (the one they were sampled with),
and the sub-pixel level is theirs: both are fixed by the first particles added and must agree
for the ones added after them.
"""

from __future__ import annotations

import threading

import numpy as np

from . import _core, display
from .camera import Camera
from .defaults import DEFAULT_SIZE, PROJECTIONS, check_size
from .errors import OptionError
from .particles import ParticleSet
from .transfer import TransferFunction

_SHARED = threading.local()


class Renderer:
    """A persistent renderer: ``add`` members, read the ``image``, ``merge`` another
    renderer's film.

    ``camera`` defaults to the default view (``projection``) of the first particles' bounds;
    ``estimate_noise`` keeps the squared sums that :meth:`noise_estimate` needs (a few percent
    slower; sub-pixel level 1). ``threads``: 0 = all cores.
    """

    def __init__(self, transfer: TransferFunction | None = None, *, camera: Camera | None = None,
                 size=DEFAULT_SIZE, background=(0.0, 0.0, 0.0), shading: bool = True,
                 projection: str = "perspective", estimate_noise: bool = False,
                 threads: int = 0, surfaces=()):
        if projection not in PROJECTIONS:
            raise OptionError(f"unknown projection {projection!r}: use perspective or orthographic")
        threads = int(threads)
        if not 0 <= threads <= 4096:
            raise OptionError(f"threads must be in 0..4096 (0: all cores), got {threads}")
        self._transfer = transfer or TransferFunction()
        self._camera = camera
        self._size = check_size(size)
        self.background = background
        self._shading = bool(shading)
        self._projection = projection
        self._estimate_noise = bool(estimate_noise)
        self._threads = threads
        self._core = None
        self._scalar_range = None
        self._subpixel = 1
        self._view_camera = None
        self._surfaces = _check_surfaces(surfaces)
        self._surfaces_sent = None

    @classmethod
    def shared(cls, threads: int = 0) -> "Renderer":
        """A renderer kept per thread and thread count (what :func:`pbvr.render` uses), so
        that one-shot renders reuse its buffers and pool."""
        cache = getattr(_SHARED, "renderers", None)
        if cache is None:
            cache = _SHARED.renderers = {}
        r = cache.get(int(threads))
        if r is None:
            r = cache[int(threads)] = cls(threads=int(threads))
        return r

    def reset(self, transfer: TransferFunction, *, camera, size, background, shading: bool,
              projection: str, surfaces=()) -> None:
        """Set every view setting at once and drop the members drawn."""
        if projection not in PROJECTIONS:
            raise OptionError(f"unknown projection {projection!r}: use perspective or orthographic")
        self._size = check_size(size)
        self._transfer = transfer
        self._camera = camera
        self._shading = bool(shading)
        self._projection = projection
        self.background = background
        self._scalar_range = None
        self._view_camera = None  # (a default view comes from the next particles' bounds)
        self._surfaces = _check_surfaces(surfaces)
        if self._core is not None:
            self._core.clear()

    # The view. Setting any of these drops the members drawn when it changes.

    @property
    def camera(self) -> Camera | None:
        return self._camera if self._camera is not None else self._view_camera

    @camera.setter
    def camera(self, camera: Camera) -> None:
        self._camera = camera
        if self._core is not None:
            self._view_camera = camera
            self._core.set_camera(camera)

    @property
    def size(self) -> tuple:
        return self._size

    @size.setter
    def size(self, size) -> None:
        self._size = check_size(size)
        if self._core is not None:
            self._core.set_size(*self._size, self._subpixel)

    @property
    def transfer(self) -> TransferFunction:
        return self._transfer

    @transfer.setter
    def transfer(self, transfer: TransferFunction) -> None:
        self._transfer = transfer
        if self._core is not None:
            self._core.set_colours(transfer.colour_table, self._scalar_range)

    @property
    def shading(self) -> bool:
        return self._shading

    @shading.setter
    def shading(self, on: bool) -> None:
        self._shading = bool(on)
        if self._core is not None:
            self._core.set_shading(self._shading)

    @property
    def background(self) -> tuple:
        return self._background

    @background.setter
    def background(self, rgb) -> None:
        try:
            bg = tuple(float(c) for c in rgb)
        except (TypeError, ValueError):
            bg = ()
        if len(bg) != 3 or not all(0.0 <= c <= 1.0 for c in bg):
            raise OptionError(f"background must be three numbers in [0, 1], got {rgb!r}")
        self._background = bg

    @property
    def estimate_noise(self) -> bool:
        return self._estimate_noise

    @estimate_noise.setter
    def estimate_noise(self, on: bool) -> None:
        self._estimate_noise = bool(on)
        if self._core is not None:
            self._core.set_noise_tracking(self._estimate_noise)

    @property
    def surfaces(self) -> list:
        """The :class:`pbvr.surfaces.Surface` objects drawn into every member (opacity steps
        at the pixels' centres, docs/CONVENTIONS.md item 22); setting them drops the members
        drawn when they differ."""
        return list(self._surfaces)

    @surfaces.setter
    def surfaces(self, surfaces) -> None:
        self._surfaces = _check_surfaces(surfaces)
        if self._core is not None:
            self._send_surfaces()

    def _send_surfaces(self) -> None:
        # The objects sent (held, so that their ids stay theirs) and their styles: the core
        # compares digests of the arrays too, but sending copies them.
        key = [(id(s), s.alpha, s.colour) for s in self._surfaces]
        if self._surfaces_sent is None or key != self._surfaces_sent[0]:
            self._core.set_surfaces(self._surfaces)
            self._surfaces_sent = (key, list(self._surfaces))

    def surface_stats(self) -> dict | None:
        """``{"triangles", "surface_pixel_steps"}`` of the surfaces in the current view, or
        None without surfaces."""
        st = None if self._core is None else self._core.surface_stats()
        return None if st is None else {"triangles": int(st[0]), "surface_pixel_steps": int(st[1])}

    # The film.

    @property
    def members(self) -> int:
        """The number of members drawn so far."""
        return 0 if self._core is None else int(self._core.members)

    @property
    def member_ranges(self) -> list:
        """The ensemble members held, as ``range`` objects."""
        return [] if self._core is None else [range(a, b) for a, b in self._core.member_ranges]

    def _prepare(self, scalar_range, subpixel: int, bounds) -> None:
        """Make the core renderer for particles of ``scalar_range`` and ``subpixel``, or check
        that they match the members drawn (an empty film adopts them)."""
        scalar_range = tuple(map(float, scalar_range))
        if self._core is not None and self._core.members and \
                (scalar_range != self._scalar_range or subpixel != self._subpixel):
            raise OptionError(
                f"these particles were sampled with scalar range {scalar_range} and sub-pixel "
                f"level {subpixel}, the members drawn so far with {self._scalar_range} and "
                f"{self._subpixel}; clear() the renderer first")
        camera = self._camera
        if camera is None:
            # The default view of the particles' bounds, fixed while members are held.
            camera = self._view_camera
            empty = self._core is None or not self._core.members
            if bounds is not None and (camera is None or empty):
                camera = Camera.default(bounds, self._projection)
            if camera is None:
                raise OptionError("the particles record no bounds for a default view; "
                                  "give the renderer a camera")
        self._view_camera = camera
        if self._core is None:
            self._core = _core.Renderer(
                camera=camera, width=self._size[0], height=self._size[1], subpixel=subpixel,
                colour_table=self._transfer.colour_table, scalar_range=scalar_range,
                shading=self._shading, track_noise=self._estimate_noise, threads=self._threads)
        else:
            self._core.set_camera(camera)
            self._core.set_size(self._size[0], self._size[1], subpixel)
            self._core.set_colours(self._transfer.colour_table, scalar_range)
            self._core.set_shading(self._shading)
            self._core.set_noise_tracking(self._estimate_noise)
        self._send_surfaces()
        self._scalar_range, self._subpixel = scalar_range, subpixel

    def prepare(self, particles: ParticleSet) -> "Renderer":
        """Set the film up for particles like ``particles`` (their scalar range and sub-pixel
        level; without a camera, the default view of their bounds), drawing nothing: what
        :meth:`set_film_arrays` needs before it takes another film's sums."""
        # A set with colour values is coloured by them, over their range (item 23).
        self._prepare(particles.display_range, int(particles.options.get("subpixel", 1)),
                      particles.options.get("bounds"))
        return self

    def check_view(self, particles: ParticleSet, members: int) -> "Renderer":
        """Refuse, in one line, a frame of ``members`` members of ``particles`` that could only
        fail or come out empty: a film beyond the memory at hand (an aborted allocation
        otherwise, under a ``ulimit -v`` or a cgroup limit), or a perspective view so close
        that every particle would cover more than the largest footprint (none drawn). Called
        by :func:`pbvr.render` and :func:`pbvr.progressive` before they draw (before the film
        is made); a renderer a program drives call by call (the viewer, the ranks of a
        distributed run, which must agree on every call) is not checked."""
        from .defaults import memory_limit

        subpixel = int(particles.options.get("subpixel", 1))
        bounds = particles.options.get("bounds")
        camera = self._camera
        if camera is None and bounds is not None:  # the view add() will take (_prepare)
            held = self._core is not None and self._core.members
            camera = self._view_camera if held else Camera.default(bounds, self._projection)
        # Checked once per film and view (the memory limit reads /proc and the cgroup files,
        # some 100 us: a coarse frame is 1-2 ms).
        need = film_bytes(self._size, members, subpixel, self._estimate_noise)
        key = (need, self._size, subpixel, camera, particles.sigma, repr(bounds))
        if key == getattr(self, "_checked_view", None):
            return self
        have = memory_limit()
        if need > have:
            raise OptionError(f"an image of {self._size[0]}x{self._size[1]} needs about "
                              f"{need / 1e9:.3g} GB of film and image, more than the "
                              f"{have / 1e9:.3g} GB at hand; render a smaller image")
        if camera is not None:
            self._check_footprint(particles, camera, subpixel)
        self._checked_view = key
        return self

    def _check_footprint(self, particles: ParticleSet, cam: Camera, subpixel: int) -> None:
        """A perspective view so close that every particle of the mesh's bounds would cover
        more than the core's largest footprint (docs/CONVENTIONS.md item 3: those in front of
        that plane are not drawn) would draw nothing at all: refused, as an orthographic view
        of such particles is (by the core)."""
        bounds = particles.options.get("bounds")
        if cam.parallel_projection or bounds is None or not len(particles):
            return
        # (plain floats: a numpy dot or norm is a BLAS call, whose threads then spin)
        eye = [float(v) for v in cam.position]
        axis = [float(f) - e for f, e in zip(cam.focal_point, eye)]
        (lo, hi) = ([float(v) for v in b] for b in bounds)
        corners = [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        ahead = [c for c in corners if sum((ci - e) * a for ci, e, a in zip(c, eye, axis)) > 0.0]
        if not ahead:
            return
        height = self._size[1] * subpixel
        smallest = particles.sigma / max(cam.pixel_width(c, height) for c in ahead)
        if smallest > _core.MAX_FOOTPRINT:
            raise OptionError(f"particles would cover at least {smallest:.0f} pixels each, even "
                              f"at the far side of the mesh (at most {_core.MAX_FOOTPRINT:g}); "
                              f"lower the zoom or the particle size")

    def add(self, particles: ParticleSet, members=None) -> "Renderer":
        """Draw members of ``particles`` into the film: ``members`` is a range of ensemble
        indices within ``particles.members`` (default: all of them). Members the film already
        holds are refused (counted twice they would bias the image)."""
        held = particles.members
        if members is None:
            members = held
        if not isinstance(members, range) or members.step != 1:
            raise OptionError(f"members must be a range with step 1, got {members!r}")
        if len(members) and (members.start < held.start or members.stop > held.stop):
            raise OptionError(f"members {members.start}..{members.stop - 1} are not in this "
                              f"set, which holds {held.start}..{held.stop - 1}")
        self.prepare(particles)
        if len(members) == 0:
            return self
        self._core.add(positions=particles.positions, scalars=particles.display_scalars,
                       normals=particles.normal_codes, member_offsets=particles.member_offsets,
                       sigma=float(particles.sigma), first_member=int(particles.first_member),
                       start=members.start - held.start, end=members.stop - held.start)
        return self

    # --- streaming: members drawn part by part (docs/CONVENTIONS.md item 19) -----------

    def begin_stream(self, members: range, *, scalar_range, bounds=None) -> None:
        """Open ensemble members ``members`` for streaming: their particles then come in any
        number of parts (:meth:`stream_add`, e.g. the cells of a mesh piece by piece) and
        :meth:`end_stream` adds them to the film, with the bits :meth:`add` gives with all
        their particles at once. Each open member holds a Z-buffer of 12 bytes per pixel
        (:attr:`stream_bytes`). ``scalar_range`` is the particles' (colours), ``bounds``
        those of the mesh for the default view. Sub-pixel level 1 only."""
        if not isinstance(members, range) or members.step != 1 or not len(members):
            raise OptionError(f"members must be a non-empty range with step 1, got {members!r}")
        self._prepare(scalar_range, 1, bounds)
        self._core.begin_stream(members.start, members.stop)

    def stream_add(self, particles: ParticleSet) -> None:
        """Draw a part of the open members' particles (``particles.members`` within them)."""
        if self._core is None:
            raise OptionError("no streamed group is open (begin_stream)")
        if tuple(map(float, particles.display_range)) != self._scalar_range or \
                int(particles.options.get("subpixel", 1)) != 1:
            raise OptionError(f"these particles were sampled with scalar range "
                              f"{particles.display_range}, the open members with "
                              f"{self._scalar_range} (sub-pixel level 1)")
        self._core.stream_add(positions=particles.positions, scalars=particles.display_scalars,
                              normals=particles.normal_codes,
                              member_offsets=particles.member_offsets,
                              sigma=float(particles.sigma),
                              first_member=int(particles.first_member))

    def end_stream(self) -> None:
        """Close the open members: their images go into the film."""
        if self._core is None:
            raise OptionError("no streamed group is open (begin_stream)")
        self._core.end_stream()

    def stream_keys(self) -> tuple:
        """The open members' Z-buffers: ``(depth bits, colour codes)`` (uint32, uint64 arrays),
        one per open member and pixel (member by member, rows of pixels; depth bits
        ``2**32 - 1``: no particle). Per entry the smaller ``(depth, code)`` pair wins, so
        buffers drawn from other parts of the same members composite by that minimum
        (:func:`pbvr.distributed.render_streamed`)."""
        if self._core is None:
            raise OptionError("no streamed group is open (begin_stream)")
        return self._core.stream_keys()

    def set_stream_keys(self, depth, code, particle_size: float) -> None:
        """Replace the open members' Z-buffers (as :meth:`stream_keys` gives them) with the
        winners over more parts, drawn with particles of ``particle_size``; then
        :meth:`end_stream` adds them to the film."""
        if self._core is None:
            raise OptionError("no streamed group is open (begin_stream)")
        self._core.set_stream_keys(np.ascontiguousarray(depth, np.uint32),
                                   np.ascontiguousarray(code, np.uint64), float(particle_size))

    @property
    def stream_bytes(self) -> int:
        """Bytes held by the open members' Z-buffers."""
        return 0 if self._core is None else int(self._core.stream_bytes)

    def merge(self, other: "Renderer") -> "Renderer":
        """Add the film of ``other`` (same view, size and colour map; other members): exact,
        in any order."""
        if not isinstance(other, Renderer):
            raise OptionError(f"can merge a pbvr.Renderer, not {type(other).__name__}")
        if other is self:
            raise OptionError("a renderer cannot merge its own film (its members would count twice)")
        if other._core is None or not other.members:
            return self
        if self._camera is None and not self.members:
            self._view_camera = other.camera
        self._prepare(other._scalar_range, other._subpixel, None)
        self._core.merge(other._core)
        return self

    def film_arrays(self):
        """``(sums, squares, ranges)``: the film's exact integer sums ((pixels, 4) uint64, its
        own tile-major layout), its squared sums (or None) and the member ranges it holds.
        Element-wise sums of the arrays of renderers of the same view holding disjoint members
        are the film of all of them (what a distributed run reduces)."""
        if self._core is None:
            raise OptionError("the renderer has drawn nothing yet")
        sums, squares = self._core.film_sums()
        return sums, squares, [(r.start, r.stop) for r in self.member_ranges]

    def set_film_arrays(self, sums, squares, ranges) -> None:
        """Replace the film by ``film_arrays``-style arrays (e.g. a reduction of several);
        the view stays."""
        if self._core is None:
            raise OptionError("the renderer is not set up: prepare() it for the particles first")
        self._core.set_film(np.ascontiguousarray(sums, dtype=np.uint64),
                            None if squares is None else np.ascontiguousarray(squares, dtype=np.uint64),
                            [(int(a), int(b)) for a, b in ranges])

    def release(self) -> None:
        """Drop the members drawn and the film's memory (the next ``add`` makes a new one)."""
        self._core = None
        self._surfaces_sent = None
        self._scalar_range = None

    def clear(self) -> None:
        """Drop the members drawn (buffers and pool stay)."""
        if self._core is not None:
            self._core.clear()

    def image(self) -> np.ndarray:
        """The mean over the members drawn: a (height, width, 3) float32 array in [0, 1], row 0
        at the top; the background where no member has a particle (all of it, before any
        member)."""
        if self._core is None:
            w, h = self._size
            return np.broadcast_to(np.asarray(self._background, np.float32), (h, w, 3)).copy()
        return self._core.image(self._background)

    def image_uint8(self) -> np.ndarray:
        """:meth:`image` as 8-bit values, a (height, width, 3) uint8 array with the bits of
        ``pbvr.to_uint8(self.image())``, computed from the film directly (what a viewer shows:
        no float image in between)."""
        if self._core is None:
            from .output import to_uint8

            return to_uint8(self.image())
        return self._core.image_u8(self._background)

    def summary(self) -> list:
        """``(name, value)`` rows that describe the renderer: size, members drawn, camera,
        colour map, shading and background."""
        cam = self.camera
        view = "the default view of the first particles" if cam is None else (
            f"from ({', '.join(display.number(v) for v in cam.position)}) to "
            f"({', '.join(display.number(v) for v in cam.focal_point)}), " +
            ("orthographic" if cam.parallel_projection else f"{display.number(cam.view_angle)} deg"))
        tf = self._transfer
        return [("size", f"{self._size[0]}x{self._size[1]}"), ("members drawn", self.members),
                ("camera", view),
                ("colour map", tf.colormap_name or "tables"),
                ("shading", "on" if self._shading else "off"),
                ("background", ", ".join(display.number(v) for v in self._background))]

    def __repr__(self) -> str:
        return display.text_table("pbvr.Renderer", self.summary())

    def _repr_html_(self) -> str:
        """The summary, with the image where members are drawn."""
        return display.html_table("pbvr.Renderer", self.summary(),
                                  image=self.image() if self.members else None)

    def _repr_png_(self) -> bytes | None:
        """The image as PNG (None before any member: the summary alone then)."""
        return display.png_bytes(self.image()) if self.members else None

    def noise_estimate(self) -> float | None:
        """The estimated standard error of :meth:`image` against the image of infinitely many
        members: the root mean square over covered pixels of the per-pixel standard error of
        the ensemble mean (channels averaged), from the members drawn (docs/CONVENTIONS.md
        item 15). None before two members, or without ``estimate_noise``."""
        if self._core is None:
            return None
        return self._core.noise_estimate(self._background)


def film_bytes(size, members: int, subpixel: int, noise: bool) -> int:
    """A frame's memory (docs/CONVENTIONS.md item 14): the film's sums, 16 bytes a pixel while
    they fit in 32 bits (``members L_S^2 <= 4095``, no noise estimate), else 64-bit sums and a
    32-bit staging film (48) and the squared sums (8); and the float image read from it (12)."""
    narrow = not noise and members * subpixel * subpixel <= 4095
    return size[0] * size[1] * ((16 if narrow else 48 + (8 if noise else 0)) + 12)


def _check_surfaces(surfaces) -> list:
    """``surfaces`` as a list of :class:`pbvr.surfaces.Surface` (None: none)."""
    out = list(surfaces or ())
    if not out:
        return out  # (no import of the surfaces module: 2 ms of a one-shot render without any)
    from .surfaces import Surface

    for s in out:
        if not isinstance(s, Surface):
            raise OptionError(f"surfaces must be pbvr.surfaces.Surface objects, got {type(s).__name__}")
    return out
