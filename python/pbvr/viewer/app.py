"""`pbvr view`: the level-of-detail viewer in the browser, on trame (a server-rendered image
area, trame-rca, with mouse events; trame-vuetify controls).

The particles and the renderer stay in this process (:class:`.engine.ViewEngine`); frames go
to the page as images. Security: the server binds to 127.0.0.1 unless told otherwise; every
request (the page, its assets, its websocket, the API) needs the random token of the printed
URL, as a query parameter (``token=`` or trame's ``secret=``) or as the cookie the page sets;
the websocket is also authenticated by trame with the same token. The browser never names a
file on the server: the input is chosen at launch and saves are downloads.

API (for automation and tests; ``token=T``): ``GET /api/state`` (JSON: frame, members,
repetitions, particles, interacting, camera, ...), ``GET /api/frame.png`` (the current frame,
lossless), ``GET /api/scene`` (the state file ``pbvr render --state`` reads; particles made
by opacity edits are sampled afresh first, so that it renders the page).
"""

from __future__ import annotations

import asyncio
import io
import json
import math
import secrets
import sys
import threading
from types import SimpleNamespace

import numpy as np

from ..errors import OptionError, PbvrError
from ..scene import Scene
from ..transfer import BUILTIN_COLORMAPS
from . import controls
from .controls import NO_COLOUR_FIELD
from .engine import AXES, ViewEngine, axis_view, dolly, orbit, pan
from .opacity_editor import OpacityEditor, histogram_path
from .opacity_editor import spec as opacity_spec

COOKIE = "pbvr_token"


#: The largest view the page may ask for (a side, and pixels: a 4096 x 4096 film is 0.8 GB),
#: and the largest still image (``/api/frame.png?scale=``: 16384 a side, as ``--size``).
MAX_VIEW_SIDE = 8192
MAX_VIEW_PIXELS = 4096 * 4096
MAX_STILL_SIDE = 16384
MAX_STILL_PIXELS = 8192 * 8192
#: The wheel's steps one event may zoom by (1.1 per step).
MAX_WHEEL_STEPS = 20.0


def _finite(value) -> float | None:
    """``value`` as a finite float, or None (a string, NaN, a list, ...)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    x = float(value)
    return x if math.isfinite(x) else None


def view_size(width, height) -> tuple | None:
    """The view size the page asks for, within :data:`MAX_VIEW_SIDE` and
    :data:`MAX_VIEW_PIXELS` (scaled down to fit, as trame-rca's pixel cap does), or None for
    values that are not finite numbers."""
    w, h = _finite(width), _finite(height)
    if w is None or h is None:
        return None
    w, h = min(max(16.0, w), MAX_VIEW_SIDE), min(max(16.0, h), MAX_VIEW_SIDE)
    if w * h > MAX_VIEW_PIXELS:
        f = math.sqrt(MAX_VIEW_PIXELS / (w * h))
        w, h = max(16.0, w * f), max(16.0, h * f)
    return int(w), int(h)


def usable_camera(camera, home) -> bool:
    """Whether ``camera`` (after a page's drag or wheel) can be drawn: finite, its focal point
    at a distance from it, its view neither closed nor past 180 degrees, within 1e9 of the
    home view's distance and scale either way."""
    try:
        vectors = np.array([camera.position, camera.focal_point, camera.view_up], np.float64)
        angle, scale = float(camera.view_angle), float(camera.parallel_scale)
        home_d = float(np.linalg.norm(np.subtract(home.focal_point, home.position)))
    except (TypeError, ValueError):
        return False
    if vectors.shape != (3, 3) or not (np.isfinite(vectors).all() and math.isfinite(angle)
                                       and math.isfinite(scale)):
        return False
    d = float(np.linalg.norm(vectors[1] - vectors[0]))
    up = float(np.linalg.norm(np.cross(vectors[1] - vectors[0], vectors[2])))
    lo, hi = 1e-9, 1e9
    return (lo * home_d <= d <= hi * home_d and up > 0.0 and 1e-7 < angle < 179.9
            and lo * home.parallel_scale <= scale <= hi * home.parallel_scale)


class _Limits(dict):
    """trame-rca's frame-dropping limits, by view: only numbers are taken."""

    def __setitem__(self, key, value):
        if _finite(value) is not None:
            super().__setitem__(key, value)


class _Window:
    """The RCA window (duck-typed): the engine's last frame, and the page's events (checked:
    a size is bounded, an event of other types or values than a browser sends is ignored)."""

    def __init__(self, app: "ViewerApp"):
        self.app = app
        self._drag = None   # (kind, x, y, camera at press)

    @property
    def img_cols_rows(self):
        frame = self.app.engine.published
        if frame is None:
            w, h = self.app.engine.size
            image = np.zeros((h, w, 3), np.uint8)
        else:
            image = frame.image
        return image, image.shape[1], image.shape[0]

    def process_resize_event(self, width, height) -> None:
        size = view_size(width, height)
        if size is not None and size != tuple(self.app.engine.size):
            self.app.engine.set_size(*size)

    def _move(self, camera, interacting=True) -> None:
        engine = self.app.engine
        if usable_camera(camera, engine.home):
            engine.set_camera(camera, interacting=interacting)

    def process_interaction_event(self, event) -> None:
        if not isinstance(event, dict) or not isinstance(event.get("type", ""), str):
            return
        kind = event.get("type", "")
        engine = self.app.engine
        h = max(1, engine.size[1])
        x, y = _finite(event.get("x", 0.0)), _finite(event.get("y", 0.0))
        if x is None or y is None:
            return
        try:
            if kind in ("LeftButtonPress", "RightButtonPress", "MiddleButtonPress"):
                mode = "orbit" if kind == "LeftButtonPress" and not event.get("shiftKey") else "pan"
                self._drag = (mode, x, y, engine.camera)
                engine.set_camera(engine.camera, interacting=True)
            elif kind == "MouseMove" and self._drag is not None:
                mode, x0, y0, cam = self._drag
                dx, dy = (x - x0) / h, (y - y0) / h
                self._move(orbit(cam, dx, dy) if mode == "orbit" else pan(cam, dx, dy))
            elif kind.endswith("ButtonRelease"):
                if self._drag is not None:
                    self._drag = None
                    engine.request(interacting=False)
            elif kind == "MouseWheel":
                spin = _finite(event.get("spinY", 0.0))
                if spin is not None:
                    spin = min(MAX_WHEEL_STEPS, max(-MAX_WHEEL_STEPS, spin))
                    self._move(dolly(engine.camera, 1.1 ** (-spin)))
            elif kind == "EndMouseWheel":
                engine.request(interacting=False)
        except (PbvrError, ValueError, ZeroDivisionError, OverflowError, FloatingPointError):
            return  # a camera the core refuses: the view stays


#: The pointer's position in the element's box, as the page sends it: [x, y] in [0, 1].
_POINTER = ("[($event.clientX - $event.currentTarget.getBoundingClientRect().left)"
            " / $event.currentTarget.getBoundingClientRect().width,"
            " ($event.clientY - $event.currentTarget.getBoundingClientRect().top)"
            " / $event.currentTarget.getBoundingClientRect().height]")


def _element(tag, children=None, props=(), events=(), **kwargs):
    """An HTML/SVG element with the attributes and events named (trame's generic element)."""
    from trame_client.widgets.core import AbstractElement

    class _Element(AbstractElement):
        def __init__(self):
            super().__init__(tag, children, **kwargs)
            self._attr_names += list(props)
            self._event_names += list(events)

    return _Element()


def _count(value) -> int:
    """A non-negative count from a mesh's metadata (0 for anything else)."""
    try:
        return max(0, int(value or 0))
    except (TypeError, ValueError, OverflowError):
        return 0


class ViewerApp:
    """The trame app of one scene."""

    def __init__(self, scene: Scene, mesh=None, *, token: str | None = None, name="pbvr",
                 interactive_members: int | None = None, engine_factory=None):
        from trame.app import get_server

        self.token = token or secrets.token_urlsafe(24)
        self.server = get_server(name, client_type="vue3")
        self.scene = scene
        self.loop = None
        self.adapter = None
        self.window = _Window(self)
        # The engine (a distributed one under MPI: pbvr.viewer.distributed_engine).
        self.engine = (engine_factory or ViewEngine)(scene, mesh, on_frame=self._on_frame,
                                                     interactive_members=interactive_members)
        self._build_state()
        self._build_ui()
        self.server.controller.on_server_bind.add(self._bind)
        self.server.controller.on_server_ready.add(self._ready)

    # --- frames from the engine's thread ---------------------------------------------------

    def _on_frame(self, frame) -> None:
        loop = self.loop
        if loop is not None and self.adapter is not None:
            loop.call_soon_threadsafe(self._push)

    def _push(self) -> None:
        self.adapter.schedule_render()
        e = self.engine
        f = e.published
        with self.server.state as s:
            s.frame = f.number if f else 0
            s.members = f.members if f else 0
            s.particles = e.particles
            s.noise = "-" if f is None or f.noise_estimate is None else f"{f.noise_estimate:.4f}"
            s.frame_ms = round(f.seconds * 1e3, 1) if f else 0
            s.sampling_ms = round(e.sampling_seconds * 1e3, 1)
            # (a control's refusal stays shown until the controls are corrected)
            s.error = self._control_error or e.error or ""

    # --- state and controls ----------------------------------------------------------------

    def _build_state(self) -> None:
        s, sc = self.server.state, self.scene
        names = tuple(self.engine.mesh.field_names())
        meta = getattr(self.engine.mesh, "metadata", None) or {}
        # What the page chooses among, held here: the page's copies are for showing only (a
        # preset file is named at launch, never by the page; the page names an entry).
        self.choices = controls.Choices(
            fields=names,
            colormaps=tuple(BUILTIN_COLORMAPS) + ((sc.colormap,) if sc.colormap not in BUILTIN_COLORMAPS else ()),
            colour_fields=(NO_COLOUR_FIELD,) + names,
            time_steps=max(1, _count(meta.get("time_steps", 1))))
        self._time_step = min(self.choices.time_steps - 1, _count(meta.get("time_step", 0)))
        self._restoring = False
        self._shown_lists()
        for key, value in self._control_values(sc).items():
            s[key] = value
        s.frame = s.members = s.particles = 0
        s.noise, s.frame_ms, s.sampling_ms, s.error = "-", 0, 0, ""
        self._control_error = ""
        self.editor = OpacityEditor(sc.transfer.opacity_points)
        s.opacity_points = self.editor.screen()
        s.histogram = self._histogram(sc)
        s.token = self.token
        for key in controls.CONTROLS:
            s.change(key)(self._on_control)
        for key in ("fields", "colormaps", "colour_fields", "time_steps"):
            s.change(key)(self._shown_lists)

    def _shown_lists(self, **_) -> None:
        """The page's copies of the server's lists (put back when the page writes them)."""
        s, c = self.server.state, self.choices
        s.fields, s.colormaps, s.colour_fields = list(c.fields), list(c.colormaps), list(c.colour_fields)
        s.time_steps = c.time_steps

    def _control_values(self, sc: Scene) -> dict:
        """The page's control values of the scene ``sc``."""
        boundary = [t for t in sc.surfaces if t.startswith("boundary:")]
        return dict(
            field=sc.field or (self.choices.fields[0] if self.choices.fields else None),
            colormap=sc.colormap,
            opacity=sc.opacity or ",".join(f"{t:g}:{a:g}" for t, a in sc.transfer.opacity_points),
            scalar_range="" if sc.scalar_range is None else f"{sc.scalar_range[0]:g}:{sc.scalar_range[1]:g}",
            repetitions=sc.members,
            target_noise="" if sc.target_noise is None else f"{sc.target_noise:g}",
            sampler=sc.sampler, seed=sc.seed, shading=sc.shading,
            background=",".join(f"{c:g}" for c in sc.background), projection=sc.projection,
            unit_distance="" if sc.unit_distance is None else f"{sc.unit_distance:g}",
            particle_size="" if sc.particle_size is None else f"{sc.particle_size:g}",
            boundary=bool(boundary),
            boundary_alpha=float(boundary[0].split(":")[1]) if boundary else 0.3,
            isosurfaces="; ".join(t[len("isosurface:"):] for t in sc.surfaces
                                  if t.startswith("isosurface:")),
            colour_field=sc.colour_field or NO_COLOUR_FIELD,
            clip_planes="; ".join(sc.clip_planes),
            time_step=self._time_step if sc.time_step is None else int(sc.time_step))

    def _on_control(self, **_) -> None:
        s = self.server.state
        try:
            v = controls.read(s, self.choices)
            scene = self.scene.replace(
                field=v["field"], colormap=v["colormap"], opacity=v["opacity"],
                scalar_range=v["scalar_range"], repetitions=v["repetitions"],
                sampler=v["sampler"], seed=v["seed"], target_noise=v["target_noise"],
                shading=v["shading"], background=v["background"], projection=v["projection"],
                unit_distance=v["unit_distance"], particle_size=v["particle_size"],
                time_step=v["time_step"] if self.choices.time_steps > 1 else self.scene.time_step,
                surfaces=self._surfaces(SimpleNamespace(boundary=v["boundary"],
                                                        boundary_alpha=v["boundary_alpha"],
                                                        isosurfaces="; ".join(v["isosurfaces"]))),
                colour_field=v["colour_field"],
                colour_range=self.scene.colour_range if v["colour_field"] == self.scene.colour_field else None,
                clip_planes=v["clip_planes"])
            if self.engine._sampling_key(scene) != self.engine._sampling_key(self.scene):
                # Particles beyond memory are refused here, as at launch (every member's).
                from ..plan.inputs import check_before_serving

                check_before_serving(scene, self.engine.mesh)
        except controls.ControlError as e:
            s.error = self._control_error = str(e)
            if e.restore:  # a value no widget gives: the server's own is put back
                self._restoring = True
                s[e.key] = self._control_values(self.scene)[e.key]
            return
        except (PbvrError, ValueError, TypeError, OverflowError) as e:
            s.error = self._control_error = str(e) or type(e).__name__
            return
        if scene == self.scene and self._restoring:
            self._restoring = False  # the pass after a value was put back: its error stays
            return
        self._restoring = False
        s.error = self._control_error = ""
        if (scene.field, scene.scalar_range) != (self.scene.field, self.scene.scalar_range):
            s.histogram = self._histogram(scene)
        if scene.opacity != self.scene.opacity:
            self.editor = OpacityEditor(scene.transfer.opacity_points)
            s.opacity_points = self.editor.screen()
        if scene.projection != self.scene.projection:
            self.engine.camera = self.engine.camera.with_projection(scene.projection)
        self.scene = scene
        self.engine.set_scene(scene)

    def _surfaces(self, s) -> tuple:
        """The scene's surfaces from the controls: the boundary switch and opacity, the
        isosurfaces (``VALUE[:ALPHA[:COLOUR]]; ...``), and the others given at launch."""
        kept = [t for t in self.scene.surfaces
                if not t.startswith(("boundary:", "isosurface:"))]
        old = [t for t in self.scene.surfaces if t.startswith("boundary:")]
        colour = old[0].split(":", 2)[2] if old else "0.85,0.85,0.85"
        boundary = [f"boundary:{float(s.boundary_alpha):g}:{colour}"] if s.boundary else []
        iso = [f"isosurface:{t.strip()}" for t in str(s.isosurfaces or "").split(";") if t.strip()]
        return tuple(kept + boundary + iso)

    def _histogram(self, scene: Scene) -> str:
        """The outline of the field's log histogram over the scalar range."""
        try:
            values, _ = self.engine.mesh.scalar(scene.field or self.engine.mesh.field_names()[0])
        except (PbvrError, IndexError):
            return "M0,1 Z"
        lo, hi = scene.scalar_range or (float(values.min()), float(values.max()))
        return histogram_path(values, lo, hi) if hi > lo else "M0,1 Z"

    # The opacity editor's events (the pointer in the editor's unit box).

    def editor_press(self, x=None, y=None, *_) -> None:
        x, y = _finite(x), _finite(y)
        if x is not None and y is not None:
            self.editor.press(x, y)
            self.server.state.opacity_points = self.editor.screen()

    def editor_move(self, x=None, y=None, *_) -> None:
        x, y = _finite(x), _finite(y)
        if x is not None and y is not None and self.editor.move(x, y):
            self.server.state.opacity_points = self.editor.screen()

    def editor_release(self, *_) -> None:
        if self.editor.release():
            self.server.state.opacity = opacity_spec(self.editor.points)

    def editor_remove(self, x=None, y=None, *_) -> None:
        x, y = _finite(x), _finite(y)
        if x is not None and y is not None and self.editor.remove(x, y):
            self.server.state.opacity_points = self.editor.screen()
            self.server.state.opacity = opacity_spec(self.editor.points)

    #: The camera buttons' actions.
    CAMERA_ACTIONS = ("reset",) + tuple(AXES)

    def camera_action(self, action=None, *_) -> None:
        e = self.engine
        if not isinstance(action, str) or action not in self.CAMERA_ACTIONS:
            return
        if action == "reset":
            e.reset_camera()
        else:
            e.set_camera(axis_view(e.camera, action))

    def _build_ui(self) -> None:
        from trame.ui.vuetify3 import SinglePageWithDrawerLayout
        from trame.widgets import html, rca
        from trame.widgets import vuetify3 as v

        with SinglePageWithDrawerLayout(self.server, full_height=True) as layout:
            layout.title.set_text("pbvr")
            with layout.toolbar:
                v.VSpacer()
                for action in ("reset", "+x", "-x", "+y", "-y", "+z", "-z"):
                    v.VBtn(action, click=(self.camera_action, f"['{action}']"), variant="text",
                           density="compact")
                v.VBtn("PNG", href=("`/api/frame.png?token=${token}`",), variant="text",
                       density="compact", download="pbvr.png")
                v.VBtn("PNG x2", href=("`/api/frame.png?token=${token}&scale=2`",), variant="text",
                       density="compact", download="pbvr-x2.png")
                v.VBtn("state", href=("`/api/scene?token=${token}`",), variant="text",
                       density="compact", download="pbvr-state.json")
            with layout.drawer:
                with v.VContainer(classes="pa-2"):
                    v.VSelect(label="field", v_model=("field",), items=("fields",), density="compact")
                    v.VSelect(label="colour map", v_model=("colormap",), items=("colormaps",),
                              density="compact")
                    html.Div("opacity (drag the points; click to add, double-click to remove)",
                             style="font-size: 12px; color: #888;")
                    with _element("svg", props=[("view_box", "viewBox"),
                                                ("preserve_aspect_ratio", "preserveAspectRatio"),
                                                "width", "height", "id", "style"],
                                  events=["mousedown", "mousemove", "mouseup", "mouseleave", "dblclick"],
                                  view_box="0 0 1 1", preserve_aspect_ratio="none", width="100%",
                                  height="90", id="pbvr-opacity-editor",
                                  style="background: #222; cursor: crosshair; user-select: none;",
                                  mousedown=(self.editor_press, _POINTER),
                                  mousemove=(self.editor_move, _POINTER),
                                  mouseup=(self.editor_release,), mouseleave=(self.editor_release,),
                                  dblclick=(self.editor_remove, _POINTER)):
                        _element("path", props=["d", "fill"], d=("histogram",), fill="#555")
                        _element("polyline", props=["points", "fill", "stroke", ("stroke_width", "stroke-width"),
                                                    ("vector_effect", "vector-effect")],
                                 points=("opacity_points.map(p => p[0] + ',' + p[1]).join(' ')",),
                                 fill="none", stroke="#fc6", stroke_width="2",
                                 vector_effect="non-scaling-stroke")
                        _element("circle", props=["cx", "cy", "r", "fill"],
                                 v_for="(p, i) in opacity_points", key=("i",), cx=("p[0]",),
                                 cy=("p[1]",), r="0.02", fill="#fc6")
                    v.VTextField(label="opacity T:ALPHA,...", v_model=("opacity",), density="compact",
                                 id="pbvr-opacity")
                    v.VTextField(label="range MIN:MAX", v_model=("scalar_range",), density="compact")
                    v.VTextField(label="repetitions", v_model=("repetitions",), density="compact")
                    v.VTextField(label="noise target", v_model=("target_noise",), density="compact")
                    v.VSelect(label="sampler", v_model=("sampler",),
                              items=("['poisson', 'metropolis', 'uniform']",), density="compact")
                    v.VTextField(label="seed", v_model=("seed",), density="compact")
                    v.VTextField(label="opacity unit distance", v_model=("unit_distance",),
                                 density="compact", placeholder="diagonal / 100")
                    v.VTextField(label="particle size", v_model=("particle_size",), density="compact",
                                 placeholder="one pixel at the centre")
                    v.VSelect(label="projection", v_model=("projection",),
                              items=("['perspective', 'orthographic']",), density="compact")
                    v.VSlider(v_if=("time_steps > 1",), label="time step", v_model=("time_step",),
                              min=0, max=("time_steps - 1",), step=1, thumb_label=True,
                              id="pbvr-time-step", density="compact")
                    v.VSwitch(label="shading", v_model=("shading",), density="compact")
                    v.VSelect(label="colour field", v_model=("colour_field",),
                              items=("colour_fields",), density="compact")
                    v.VTextField(label="clip planes PX,PY,PZ,NX,NY,NZ; ... (normal: kept side)",
                                 v_model=("clip_planes",), density="compact")
                    v.VSwitch(label="boundary surface", v_model=("boundary",), density="compact")
                    v.VSlider(v_if=("boundary",), label="boundary opacity",
                              v_model=("boundary_alpha",), min=0, max=1, step=0.05,
                              density="compact", thumb_label=True)
                    v.VTextField(label="isosurfaces VALUE[:ALPHA]; ...", v_model=("isosurfaces",),
                                 density="compact")
                    v.VTextField(label="background R,G,B", v_model=("background",), density="compact")
                    html.Div("{{ error }}", style="color: #c33; font-size: 12px;")
            with layout.content:
                with html.Div(style="position: relative; width: 100%; height: 100%;"):
                    area = rca.RemoteControlledArea(name="view", display="image", id="pbvr-view",
                                                    style="width: 100%; height: 100%;")
                    html.Div("{{ members }} / {{ repetitions }} members, {{ particles }} particles, "
                             "frame {{ frame_ms }} ms, sampling {{ sampling_ms }} ms, noise {{ noise }}",
                             id="pbvr-overlay",
                             style="position: absolute; left: 8px; bottom: 8px; color: #ddd; "
                                   "font: 12px monospace; background: rgba(0,0,0,0.4); padding: 2px 6px;")
        self._area = area
        # JPEG at 70 while frames follow each other, re-sent at 92 once the view rests.
        self._scheduler_args = dict(target_fps=60.0, interactive_quality=70, still_quality=92,
                                    rca_encoder="jpeg")

    # --- server hooks ----------------------------------------------------------------------

    def _bind(self, wslink_server=None) -> None:
        """Before the web server starts: the token check on every request, and the API."""
        from aiohttp import web

        if wslink_server is None or getattr(self, "_bound", False):
            return  # (a page may call the life-cycle hooks: the server binds once)
        self._bound = True
        if getattr(self, "_argv", None) is not None:
            sys.argv = self._argv  # trame has read its options: the process's own again

        token = self.token
        # The websocket's secret is the token whatever trame made of the command line (it
        # ignores sys.argv where pytest is loaded, and would take wslink's well-known key).
        protocol = self.server.protocol
        if protocol is not None and hasattr(protocol, "updateSecret"):
            protocol.updateSecret(token)

        @web.middleware
        async def check_token(request, handler):
            given = request.query.get("token") or request.query.get("secret") or \
                request.cookies.get(COOKIE)
            if not given or not secrets.compare_digest(given, token):
                return web.Response(status=403, text="pbvr: a valid token is required\n")
            response = await handler(request)
            if request.cookies.get(COOKIE) != token:
                response.set_cookie(COOKIE, token, httponly=True, samesite="Strict")
            return response

        app = wslink_server.app
        app.middlewares.append(check_token)
        app.router.add_get("/api/state", self._api_state)
        app.router.add_get("/api/frame.png", self._api_frame)
        app.router.add_get("/api/scene", self._api_scene)

    def _ready(self, **_) -> None:
        from trame_rca.schedulers import RcaImageRenderScheduler
        from trame_rca.utils import RcaViewAdapter

        if self.adapter is not None:  # once (a page may call the life-cycle hooks again)
            return
        self.loop = asyncio.get_event_loop()
        scheduler = RcaImageRenderScheduler(self.window, **self._scheduler_args)
        self.adapter = RcaViewAdapter(self.window, "view", scheduler=scheduler,
                                      do_schedule_render_on_interaction=False)
        self._area.add_view_handler(self.adapter)
        streamer = getattr(self.adapter, "streamer", None)
        if isinstance(getattr(streamer, "drop_frame_beyond", None), dict):
            # The page sets trame-rca's frame-dropping limit (trame.rca.drop): a limit that is
            # not a number would fail every frame's push, for every page.
            streamer.drop_frame_beyond = _Limits(streamer.drop_frame_beyond)
        self.engine.request(False)

    def state_scene(self) -> Scene:
        """The scene of what the page shows (its camera, its size): what Save writes."""
        e = self.engine
        scene = self.scene.replace(camera=e.camera, azimuth=0.0, elevation=0.0, zoom=1.0,
                                   size=tuple(e.size))
        sampled = e.sampled_options()
        if sampled:
            # What the particles were sampled with (their size follows the view size at the
            # start, not the window's now), so that the state renders the same particles.
            scene = scene.replace(field=sampled["field"], scalar_range=sampled["scalar_range"],
                                  particle_size=sampled["particle_size"],
                                  unit_distance=sampled["unit_distance"])
        return scene

    async def _api_state(self, request):
        from aiohttp import web

        e = self.engine
        f = e.published
        cam = json.loads(e.camera.to_json())
        body = {"frame": f.number if f else 0, "members": f.members if f else 0,
                "repetitions": self.scene.members, "particles": e.particles,
                "interacting": e.interacting, "camera": cam, "size": list(e.size),
                "noise_estimate": None if f is None else f.noise_estimate,
                "coarse": e.coarse, "error": e.error}
        return web.json_response(body)

    async def _api_frame(self, request):
        from aiohttp import web
        from PIL import Image

        frame = self.engine.published
        if frame is None:
            return web.Response(status=503, text="no frame yet\n")
        try:
            scale = int(request.query.get("scale", "1"))
        except ValueError:
            scale = 0
        if not 1 <= scale <= 8:
            return web.Response(status=400, text="scale must be 1..8\n")
        w, h = (scale * n for n in self.engine.size)
        if max(w, h) > MAX_STILL_SIDE or w * h > MAX_STILL_PIXELS:
            return web.Response(status=400, text=f"{w}x{h} is larger than a still image may be "
                                                 f"({MAX_STILL_SIDE} a side, {MAX_STILL_PIXELS} pixels)\n")
        if scale == 1:
            image = frame.image
        else:
            # Re-rendered at the larger size with every member held (off the event loop).
            loop = asyncio.get_running_loop()
            try:
                image = await loop.run_in_executor(None, self.engine.still_image, scale)
            except PbvrError as e:
                return web.Response(status=503, text=f"{e}\n")
        buf = io.BytesIO()
        Image.fromarray(image, "RGB").save(buf, format="PNG")
        return web.Response(body=buf.getvalue(), content_type="image/png")

    async def _api_scene(self, request):
        from aiohttp import web

        # Particles edited from another opacity are not what `pbvr render --state` samples:
        # sample them afresh first (off the event loop), so that the state renders the page.
        await asyncio.get_running_loop().run_in_executor(None, self.engine.fresh)
        return web.Response(text=self.state_scene().to_json() + "\n", content_type="application/json")

    # --- running -----------------------------------------------------------------------------

    def start_in_thread(self, *, host: str = "127.0.0.1", port: int = 0, timeout: float = 120.0) -> str:
        """Serve on a thread of its own (with its own event loop), as a notebook needs; returns
        the URL once the server listens. :meth:`stop` ends it."""
        ready = threading.Event()
        box = {}

        def run():
            self._thread_loop = asyncio.new_event_loop()
            asyncio.set_event_loop(self._thread_loop)
            try:
                self.start(host=host, port=port, open_browser=False,
                           on_url=lambda url: (box.setdefault("url", url), ready.set()), thread=True)
            except BaseException as e:  # reported to the caller below
                box["error"] = e
                ready.set()

        self._serving = threading.Thread(target=run, name="pbvr-viewer", daemon=True)
        self._serving.start()
        if not ready.wait(timeout) or "error" in box:
            raise OptionError(f"the viewer did not start: {box.get('error', 'timed out')}")
        return box["url"]

    def stop(self) -> None:
        """End a server started with :meth:`start_in_thread`."""
        loop = getattr(self, "_thread_loop", None)
        if loop is not None and loop.is_running():
            asyncio.run_coroutine_threadsafe(self.server.stop(), loop).result(timeout=30)
        self._serving.join(timeout=30)

    def start(self, *, host: str = "127.0.0.1", port: int = 0, open_browser: bool = True,
              on_url=None, thread: bool = False) -> None:
        """Serve until interrupted; ``on_url(url)`` is called once the server listens."""
        announced = []

        def announce(**_):
            if announced:  # once (a page may call the life-cycle hooks again)
                return
            announced.append(True)
            url = f"http://{host}:{self.server.port}/?token={self.token}&secret={self.token}"
            (on_url or print)(url)
            if open_browser:
                import webbrowser
                threading.Thread(target=webbrowser.open, args=(url,), daemon=True).start()

        self.server.controller.on_server_ready.add(announce)
        # trame reads its options from the command line: give it only the token (its
        # websocket secret), never pbvr's own arguments; joined by '=', since a URL-safe
        # token may start with '-' (argparse would take it for an option).
        argv, sys.argv = sys.argv, [sys.argv[0], f"--authKey={self.token}"]
        self._argv = argv  # (given back once trame has read it: a thread serves on)
        try:
            self.server.start(host=host, port=port, open_browser=False, show_connection_info=False,
                              timeout=0, disable_logging=True, thread=thread)
        except OSError as e:  # the port is taken, the address is not this machine's, ...
            raise OptionError(f"cannot serve on {host}:{port}: {e.strerror or e}") from None
        finally:
            sys.argv = argv
            self.engine.close()
