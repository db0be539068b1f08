"""The viewer's engine: the particles, the renderer and the level of detail, apart from any web
framework (the app in :mod:`.app` drives it; tests drive it directly).

The paper's level of detail (its Table 5): while the user moves the camera, frames are drawn
from a few members (``coarse``, chosen from the measured cost per member so that drawing takes
at most ``DRAW_SHARE / MIN_FPS`` s of each frame's period, at least 1 and at most L_R); when the user stops, the image refines
in place, 1, 2, 4, ... members up to L_R (or until the noise target is met), every step pushed.
Every change of view bumps a generation number; refinement work for an older generation
stops at its next step (a frame of a moving camera is shown even when the camera has moved on
while it was drawn: the next frame takes the newest camera). Particles are sampled once per transfer function (in two chunks, the
first 16 members at once), so a new camera costs frames, not sampling. An opacity edit keeps
the particles: each chunk held is edited into the new opacity's (thinned where the opacity
fell, topped up where it rose: :mod:`pbvr.reuse`, exact), chunk by chunk as the frames need
them, instead of being sampled again.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from .. import api
from ..camera import Camera
from ..errors import PbvrError
from ..progressive import sampling_chunks
from ..renderer import Renderer
from ..scene import Scene

#: The frame rate the coarse level of detail keeps while the camera moves.
MIN_FPS = 20.0
#: The share of a frame's period given to drawing (the rest: encoding, sending, events, and
#: the browser, which shares the cores when it runs on the same machine).
DRAW_SHARE = 0.5


@dataclass
class Published:
    """The frame the page shows."""
    image: np.ndarray      # (h, w, 3) uint8
    members: int
    generation: int
    number: int            # frames published so far
    noise_estimate: float | None
    seconds: float         # drawing time of this frame


def orbit(camera: Camera, dx: float, dy: float) -> Camera:
    """A trackball drag of ``(dx, dy)`` in units of the view's height: about 180 degrees across
    the view."""
    return camera.orbit(azimuth=-180.0 * dx, elevation=180.0 * dy)


def dolly(camera: Camera, factor: float) -> Camera:
    return camera.orbit(zoom=factor)


def pan(camera: Camera, dx: float, dy: float) -> Camera:
    """Move the camera and its focal point across the view by ``(dx, dy)`` view heights."""
    pos, foc, up = (np.asarray(v, dtype=np.float64) for v in (camera.position, camera.focal_point, camera.view_up))
    forward = foc - pos
    distance = float(np.linalg.norm(forward))
    forward /= distance
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    if camera.parallel_projection:
        height = 2.0 * camera.parallel_scale
    else:
        height = 2.0 * distance * np.tan(np.radians(camera.view_angle) / 2.0)
    shift = (-dx * right + dy * true_up) * height
    return Camera(tuple(pos + shift), tuple(foc + shift), tuple(true_up), camera.view_angle,
                  camera.parallel_scale, camera.parallel_projection)


AXES = {"+x": ((1, 0, 0), (0, 0, 1)), "-x": ((-1, 0, 0), (0, 0, 1)), "+y": ((0, 1, 0), (0, 0, 1)),
        "-y": ((0, -1, 0), (0, 0, 1)), "+z": ((0, 0, 1), (0, 1, 0)), "-z": ((0, 0, -1), (0, 1, 0))}


def axis_view(camera: Camera, axis: str) -> Camera:
    """Look along ``axis`` (from that side of the focal point) at the same distance."""
    direction, up = AXES[axis]
    foc = np.asarray(camera.focal_point, dtype=np.float64)
    distance = float(np.linalg.norm(foc - np.asarray(camera.position, dtype=np.float64)))
    return Camera(tuple(foc + distance * np.asarray(direction, float)), tuple(foc), up,
                  camera.view_angle, camera.parallel_scale, camera.parallel_projection)


class ViewEngine:
    """Particles, renderer and level of detail for one scene.

    ``request(interacting=...)`` asks for a frame of the current view; a worker thread draws it
    and calls ``on_frame(published)``. Scene changes (``set_scene``) resample when they change
    the particles (field, opacity, range, unit distance, repetitions, sampler, seed, particle
    size) and only redraw otherwise.
    """

    def __init__(self, scene: Scene, mesh=None, *, on_frame=None, interactive_members=None):
        self.scene = scene
        self.mesh = mesh if mesh is not None else scene.load_mesh()
        self._loaded = self._mesh_key(scene)
        self.on_frame = on_frame or (lambda frame: None)
        self.camera = scene.view_camera(self._view_bounds())
        self.home = self.camera
        self.size = tuple(scene.size)
        self._lock = threading.Condition()
        self._generation = 0
        self._interacting = False
        self._wanted = False
        self._sets: list = []            # particle sets held, members in order
        self._sampled_for = None         # the sampling key of the sets
        #: Sets of an earlier opacity, by member range, to be edited into the current one
        #: when their chunk is needed; and the lock that an edit in place and a still image
        #: take (the edit overwrites the old set's arrays).
        self._reusable: dict = {}
        self._particles_lock = threading.Lock()
        #: Set by :meth:`fresh`: the next frame samples every chunk anew.
        self._fresh_wanted = False
        self._sampling_seconds = 0.0
        #: Members drawn while the camera moves: fixed, or (None) chosen from the measured cost
        #: per member so that frames keep MIN_FPS.
        self.interactive_members = interactive_members
        self.coarse = interactive_members or 2
        self._seconds_per_member = None
        self.published: Published | None = None
        self._frames = 0
        self.renderer = Renderer(scene.transfer, camera=self.camera, size=self.size,
                                 background=scene.background, shading=scene.shading,
                                 estimate_noise=True, threads=scene.threads)
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="pbvr-view", daemon=True)
        self._thread.start()

    # --- requests from the page (any thread) ---------------------------------------------

    def request(self, interacting: bool = False) -> int:
        """A new frame of the current view (a new generation); returns its generation."""
        with self._lock:
            self._generation += 1
            self._interacting = bool(interacting)
            self._wanted = True
            self._lock.notify_all()
            return self._generation

    def set_camera(self, camera: Camera, interacting: bool = False) -> None:
        with self._lock:
            self.camera = camera
        self.request(interacting)

    def set_size(self, width: int, height: int) -> None:
        with self._lock:
            self.size = (max(16, int(width)), max(16, int(height)))
        self.request(False)

    def set_scene(self, scene: Scene) -> None:
        with self._lock:
            self.scene = scene
        self.request(False)

    def fresh(self, timeout: float = 120.0) -> bool:
        """Replace particles made by opacity edits with freshly sampled ones and wait until
        the view is drawn from them (nothing to do when none is an edit). A saved state is
        sampled afresh by ``pbvr render --state``; after this the page shows those very
        particles. Returns whether it finished within ``timeout`` seconds."""
        if not self.wait_idle(timeout):
            return False
        with self._lock:
            if not any("reuse" in p.stats for p in self._sets):
                return True
            self._fresh_wanted = True
        self.request(False)
        return self.wait_idle(timeout)

    def reset_camera(self) -> None:
        self.set_camera(self.home)

    def close(self) -> None:
        with self._lock:
            self._stop = True
            self._lock.notify_all()
        self._thread.join(timeout=10)

    @property
    def interacting(self) -> bool:
        return self._interacting

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Wait until the current generation is drawn in full (for tests and the still image)."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while self._wanted or self._busy:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._lock.wait(left)
        return True

    _busy = False
    #: The last error of a frame (a bad option from the page), shown in the overlay.
    error: str | None = None

    # --- the worker ----------------------------------------------------------------------

    @staticmethod
    def _mesh_key(scene: Scene):
        """What the mesh read depends on (another time step reads the file again)."""
        return (scene.input, scene.q, scene.tetrahedra, scene.time_step)

    def _sampling_key(self, scene: Scene):
        return (scene.field, scene.opacity, scene.scalar_range,
                scene.unit_distance, scene.members, scene.sampler, scene.seed, scene.particle_size,
                scene.subpixel)

    def _run(self) -> None:
        while True:
            with self._lock:
                while not self._wanted and not self._stop:
                    self._lock.wait()
                if self._stop:
                    return
                self._wanted = False
                self._busy = True
                generation, interacting = self._generation, self._interacting
                scene, camera, size = self.scene, self.camera, self.size
            try:
                self._draw(generation, interacting, scene, camera, size)
                self.error = None
            except PbvrError as e:  # a bad option from the page: shown there, the view stays
                self.error = str(e)
            except MemoryError:  # a step beyond memory: refused, the viewer stays up
                self.error = ("out of memory for this step: lower the repetitions, the size "
                              "or the opacity")
            except Exception as e:  # noqa: BLE001 - a bug: said in one line, the viewer stays
                self.error = f"internal error: {type(e).__name__}: {e}"
            finally:
                with self._lock:
                    self._busy = False
                    self._lock.notify_all()

    def _stale(self, generation: int) -> bool:
        return generation != self._generation or self._stop

    def _draw(self, generation, interacting, scene: Scene, camera, size) -> None:
        if self._mesh_key(scene) != self._loaded:
            self._load(scene)
            self._loaded = self._mesh_key(scene)
            self._sets, self._sampled_for, self._reusable = [], None, {}
        if self._fresh_wanted:
            self._fresh_wanted = False
            self._sets, self._sampled_for, self._reusable = [], None, {}
        r = self.renderer
        self._begin_view(scene, camera, size)
        total = scene.members
        key = self._sampling_key(scene)
        if key != self._sampled_for:
            self._keep_for_edit(self._sampled_for, key)
            self._sets, self._sampled_for = [], key
            self._drop_members()
        chunks = sampling_chunks(total)
        if interacting:
            schedule = [min(self.coarse, total)]
        else:
            schedule = [k for k in (1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024, 2048) if k < total] + [total]
        done = 0
        for end in schedule:
            # Sample the chunks this frame needs (once per transfer function).
            while self._held() < end:
                a = self._held()
                b = next(c for c in chunks if c > a)
                t0 = time.perf_counter()
                self._sample_chunk(scene, total, a, b)
                self._sampling_seconds = time.perf_counter() - t0
                if self._stale(generation):
                    return
            t0 = time.perf_counter()
            image = self._draw_members(done, end)
            seconds = time.perf_counter() - t0
            if end - done > 0:
                per = seconds / (end - done)
                self._seconds_per_member = per if self._seconds_per_member is None else \
                    0.5 * (self._seconds_per_member + per)
                self.coarse = self.interactive_members or \
                    int(max(1, min(total, DRAW_SHARE / MIN_FPS / max(self._seconds_per_member, 1e-6))))
            done = end
            # A frame of a moving camera is shown even if the camera has moved on meanwhile
            # (the next frame takes the newest camera); a refinement step of a view that is
            # gone is dropped, and the refinement stops.
            if self._stop or (not interacting and self._stale(generation)):
                return
            self._frames += 1
            self.published = Published(image, done, generation, self._frames,
                                       r.noise_estimate(), seconds)
            self.on_frame(self.published)
            target = scene.target_noise
            if not interacting and target is not None:
                estimate = r.noise_estimate()
                if estimate is not None and estimate <= target:
                    return

    # The steps of a frame, apart so that a distributed engine (pbvr.distributed) can spread
    # them over ranks: set the view, sample a chunk of members, draw members into the film.

    def _view_bounds(self):
        """What the default camera frames: the mesh (its bounds)."""
        return self.mesh

    def _load(self, scene: Scene) -> None:
        """Read the mesh of ``scene`` (another time step)."""
        self.mesh = scene.load_mesh()

    def _begin_view(self, scene: Scene, camera, size) -> None:
        self.renderer.reset(scene.transfer, camera=camera, size=size, background=scene.background,
                            shading=scene.shading, projection=scene.projection,
                            surfaces=self.surfaces(scene))

    _surface_key = None
    _surface_objects: list = []

    def surfaces(self, scene: Scene) -> list:
        """The scene's surfaces for the mesh shown, made once per mesh, field and surface
        specs (the renderer then draws them into every member)."""
        if not scene.surfaces:
            return []
        from ..defaults import default_field

        field = scene.field or default_field(self.mesh)
        colour_field = getattr(scene, "colour_field", None)
        clip = getattr(scene, "clip", None)
        key = (self._loaded, scene.surfaces, field, colour_field, repr(clip))
        if key != self._surface_key:
            self._surface_objects = scene.surface_objects(self.mesh, field, colour_field, clip)
            self._surface_key = key
        return self._surface_objects

    def _drop_members(self) -> None:
        """The particles are for another transfer function: forget them (``_sets`` is empty)."""

    #: The position of the opacity in the sampling key.
    _OPACITY = 1

    def _keep_for_edit(self, old_key, key) -> None:
        """The sets held are for ``old_key``: keep them (and those kept before and not yet
        edited) for ``_sample_chunk`` to edit when only the opacity changed, else let them
        go. Only this class's own sampling edits them (a subclass that samples otherwise,
        as the distributed engine, keeps none)."""
        same = old_key is not None and all(
            x == y for k, (x, y) in enumerate(zip(old_key, key)) if k != self._OPACITY)
        if not same or type(self)._sample_chunk is not ViewEngine._sample_chunk:
            self._reusable = {}
            return
        for part in self._sets:
            self._reusable[(part.first_member, part.members.stop)] = part

    def _sample_chunk(self, scene: Scene, total: int, a: int, b: int) -> None:
        """Sample members ``a..b-1`` of ``total`` (they join ``_sets``); from the set of
        those members kept from an earlier opacity, if any (edited in place: it is not used
        again)."""
        # (with clipping and the colour field: items 21, 23)
        kw = {k: v for k, v in scene.sampling_kwargs(clip_colour=True).items() if k != "repetitions"}
        old = self._reusable.pop((a, b), None)
        if old is not None and scene.sampler == "poisson":
            with self._particles_lock:
                part = api.sample(self.mesh, scene.field, scene.transfer, repetitions=total,
                                  members=range(a, b), warn_skipped=False, reuse=old,
                                  in_place=True, **kw)
        else:
            part = api.sample(self.mesh, scene.field, scene.transfer, repetitions=total,
                              members=range(a, b), warn_skipped=False, **kw)
        self._sets.append(part)

    def _draw_members(self, done: int, end: int) -> np.ndarray:
        """Add members ``done..end-1`` to the film; the image of all drawn so far (uint8)."""
        r = self.renderer
        for part in self._sets:
            lo, hi = max(part.first_member, done), min(part.members.stop, end)
            if lo < hi:
                r.add(part, range(lo, hi))
        return r.image_uint8()

    def still_image(self, scale: int = 1) -> np.ndarray:
        """The current view with all the members held, at ``scale`` times the view size,
        re-rendered (not scaled): (h, w, 3) uint8. The particles keep their world size, so the
        larger image has the same expected image at a finer grid."""
        with self._particles_lock:  # no set is edited in place while this one reads them
            with self._lock:
                scene, camera, size = self.scene, self.camera, self.size
                sets = list(self._sets)
            if not sets:
                raise PbvrError("no particles yet")
            r = Renderer(scene.transfer, camera=camera, size=(size[0] * scale, size[1] * scale),
                         background=scene.background, shading=scene.shading, threads=scene.threads,
                         surfaces=self.surfaces(scene))
            for part in sets:
                r.add(part)
        return r.image_uint8()

    def sampled_options(self) -> dict | None:
        """The options of the particles held (field, range, particle size, unit distance)."""
        sets = self._sets
        return dict(sets[0].options) if sets else None

    def _held(self) -> int:
        return self._sets[-1].members.stop if self._sets else 0

    @property
    def particles(self) -> int:
        return sum(len(p) for p in self._sets)

    @property
    def sampling_seconds(self) -> float:
        return self._sampling_seconds
