"""The viewer's state as the browser can write it, whatever its widgets allow: every control,
every list the page shows, every trigger and the view's resize and mouse events, written over
the websocket (trame's own protocol, wslink, msgpack) with hostile values: paths (a colour-map
preset of this test among them, and /etc/passwd), huge and negative numbers, NaN and
infinities, wrong types, megabyte strings. The server must answer every message, open no file,
keep a scene whose every value is in its own lists and ranges (a choice no widget gives is put
back), and draw frames afterwards."""

import asyncio
import json
import math
import os
import sys
import urllib.request
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("trame", reason="the viewer needs trame (pip install 'pbvr[view]')")
pytest.importorskip("trame_rca", reason="the viewer needs trame-rca")
msgpack = pytest.importorskip("msgpack")
aiohttp = pytest.importorskip("aiohttp")

from pbvr.scene import Scene  # noqa: E402
from pbvr.transfer import BUILTIN_COLORMAPS  # noqa: E402
from pbvr.viewer import controls  # noqa: E402
from pbvr.viewer.app import (MAX_VIEW_PIXELS, MAX_VIEW_SIDE, ViewerApp,  # noqa: E402
                             usable_camera, view_size)


class Client:
    """A wslink client: hello with the token, then RPCs, each answered before the next."""

    def __init__(self, ws):
        self.ws, self.n = ws, 0

    async def _send(self, rpc_id, method, args):
        from wslink.chunking import generate_chunks

        message = msgpack.packb({"wslink": "1.0", "id": rpc_id, "method": method,
                                 "args": args, "kwargs": {}}, use_bin_type=True)
        for chunk in generate_chunks(message, 0):
            await self.ws.send_bytes(chunk)

    async def call(self, method, *args, timeout=60.0):
        """The reply to ``method(*args)``: its result or error (a dict)."""
        from wslink.chunking import UnChunker

        self.n += 1
        rpc_id = f"{'system' if method == 'wslink.hello' else 'rpc'}:c0:{self.n}"
        await self._send(rpc_id, method, list(args))
        unchunker = UnChunker()
        unchunker.set_max_message_size(1 << 30)
        while True:
            msg = await asyncio.wait_for(self.ws.receive(), timeout)
            assert msg.type == aiohttp.WSMsgType.BINARY, f"the server closed the websocket ({msg})"
            full = unchunker.process_chunk(msg.data)
            if full is not None and full.get("id") == rpc_id:
                return full


def fuzz_values(canary: str) -> list:
    """The hostile values written into every key."""
    return [canary, f"{canary}:Canary", "/etc/passwd", "../../../../etc/passwd", "~/.ssh/id_rsa",
            "", " ", None, True, False, 0, -1, 2**64 - 1, -(2**63), 1e308, -1e308,
            math.nan, math.inf, -math.inf, [], [canary], ["/etc/passwd", 1], {"path": canary},
            b"\x00\xff", "x" * 1_000_000, "1e999", "nan", "0:0," * 600, "1;" * 500,
            "0:0,1:0.5;" * 300, "${token}", "<script>alert(1)</script>"]


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("canary")
    canary = tmp / "canary_preset.json"
    canary.write_text(json.dumps([{"Name": "Canary", "RGBPoints": [0, 1, 0, 0, 1, 0, 1, 0]}]))
    app = ViewerApp(Scene(repetitions=2, size=(32, 24)), name="pbvr-state-fuzz")
    argv = list(sys.argv)
    url = app.start_in_thread()
    assert sys.argv == argv  # (the process's own while a thread serves)
    try:
        yield app, url, str(canary)
    finally:
        app.stop()


def watch_opens(monkeypatch, forbidden):
    """Every file the process opens or asks about whose path holds one of ``forbidden``."""
    seen = []

    def hook(event, args):
        if event == "open" and args and any(f in str(args[0]) for f in forbidden):
            seen.append(str(args[0]))

    sys.addaudithook(hook)  # (an audit hook stays; it only records)
    real_isfile, real_exists = os.path.isfile, os.path.exists
    monkeypatch.setattr(os.path, "isfile", lambda p: (seen.append(str(p)) if any(
        f in str(p) for f in forbidden) else None) or real_isfile(p))
    monkeypatch.setattr(os.path, "exists", lambda p: (seen.append(str(p)) if any(
        f in str(p) for f in forbidden) else None) or real_exists(p))
    return seen


def check_held(app, initial, strict=True):
    """The server's scene and lists are its own, every restored choice is the server's (not
    ``strict``: where no error is shown; while a text control's error is, the page's other
    choices wait for it to be corrected)."""
    c, s, sc = app.choices, app.server.state, app.scene
    assert c.colormaps == initial["colormaps"] and c.fields == initial["fields"]
    assert sc.colormap in c.colormaps and (sc.field in c.fields)
    assert sc.sampler in c.samplers and sc.projection in c.projections
    assert sc.colour_field is None or sc.colour_field in c.fields
    assert 1 <= sc.members <= 1 << 20 and isinstance(sc.seed, int)
    assert list(s.colormaps) == list(c.colormaps) and list(s.fields) == list(c.fields)
    assert list(s.colour_fields) == list(c.colour_fields) and s.time_steps == c.time_steps
    for key in ("field", "colormap", "sampler", "projection", "colour_field", "shading", "boundary"):
        assert s[key] == app._control_values(sc)[key] or (not strict and s.error), key


def test_every_key_written_with_hostile_values(served, monkeypatch):
    app, url, canary = served
    base, token = url.split("/?")[0], url.split("token=")[1].split("&")[0]
    seen = watch_opens(monkeypatch, [os.path.dirname(canary), "/etc/passwd", ".ssh"])
    initial = dict(colormaps=app.choices.colormaps, fields=app.choices.fields)
    good = app._control_values(app.scene)
    first_scene = app.scene
    writes = refused = 0
    trame_keys = ["fields", "colormaps", "colour_fields", "time_steps", "opacity_points",
                  "histogram", "token", "error", "frame", "members", "particles"]

    async def run():
        nonlocal writes, refused
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"{base.replace('http', 'ws')}/ws?token={token}",
                                          max_msg_size=0) as ws:
                client = Client(ws)
                hello = await client.call("wslink.hello", {"secret": token})
                assert "result" in hello, hello
                for key in list(controls.CONTROLS) + trame_keys:
                    for value in fuzz_values(canary):
                        reply = await client.call("trame.state.update", [{"key": key, "value": value}])
                        assert "id" in reply
                        writes += 1
                        refused += bool(app.server.state.error)
                        check_held(app, initial)
                    # The key's good value again, so that the next key meets a valid scene.
                    if key in good:
                        await client.call("trame.state.update", [{"key": key, "value": good[key]}])
                # The page's own attempt at the hole: a preset path added to the list, then chosen.
                await client.call("trame.state.update",
                                  [{"key": "colormaps", "value": list(BUILTIN_COLORMAPS) + [canary]},
                                   {"key": "colormap", "value": canary}])
                check_held(app, initial)
                assert app.scene.colormap == first_scene.colormap
                # Triggers with any arguments.
                ctrl = app.server.controller
                for fn in (app.camera_action, app.editor_press, app.editor_move,
                           app.editor_release, app.editor_remove):
                    name = ctrl.trigger_name(fn)
                    for args in ([], [canary], [math.nan, math.nan], [1e308, -1e308],
                                 ["x", None], [[1], {"a": 2}], [0.5, 0.5, 0.5, 0.5], ["reset"],
                                 ["../+x"]):
                        reply = await client.call("trame.trigger", name, args)
                        assert "id" in reply
                        writes += 1
                assert len(app.editor.points) <= 64
                # The view's size and mouse events.
                for size in ({"w": 1e9, "h": 1e9, "p": 1}, {"w": 16000, "h": 16000, "p": 1},
                             {"w": math.nan, "h": 10, "p": 1}, {"w": 100, "h": 100, "p": 1e6},
                             {"w": "x", "h": [], "p": None}, {"w": -5, "h": 0, "p": 1},
                             {"w": 64, "h": 48, "p": 1}):
                    await client.call("trame.rca.size", "view", "fuzz", size)
                    writes += 1
                    w, h = app.engine.size
                    assert 16 <= w <= MAX_VIEW_SIDE and 16 <= h <= MAX_VIEW_SIDE
                    assert w * h <= MAX_VIEW_PIXELS
                events = [{"type": "LeftButtonPress", "x": 10, "y": 10},
                          {"type": "MouseMove", "x": math.nan, "y": 1e308},
                          {"type": "MouseMove", "x": 1e308, "y": -1e308},
                          {"type": "MouseMove", "x": "a", "y": None},
                          {"type": "LeftButtonRelease", "x": 0, "y": 0},
                          {"type": "MouseWheel", "x": 0, "y": 0, "spinY": -1e308},
                          {"type": "MouseWheel", "x": 0, "y": 0, "spinY": math.nan},
                          {"type": 5}, {"type": ["MouseWheel"]}, {"x": 1}]
                events += [{"type": "MouseWheel", "x": 0, "y": 0, "spinY": s} for s in [-1e4] * 80]
                events += [{"type": "MouseWheel", "x": 0, "y": 0, "spinY": s} for s in [1e4] * 160]
                for event in events:
                    await client.call("trame.rca.event", "view", "fuzz", event)
                    writes += 1
                    assert usable_camera(app.engine.camera, app.engine.home)
                # trame-rca's frame-dropping limit: a number, else ignored (frames still go).
                for limit in (5, "x", None, [1], math.nan):
                    await client.call("trame.rca.drop", "view", limit)
                    writes += 1
                limits = app.adapter.streamer.drop_frame_beyond
                assert all(isinstance(v, (int, float)) for v in limits.values()) and limits["view"] == 5
                # trame's own RPCs a page may call: the life-cycle hooks run once.
                adapter = app.adapter
                for hook in ("server_ready", "server_bind", "server_start", "error", "exception"):
                    reply = await client.call("trame.lifecycle.update", hook)
                    assert "id" in reply
                    writes += 1
                assert app.adapter is adapter
                # Everything back to the launch values: the launch scene, drawn.
                await client.call("trame.state.update", [{"key": k, "value": v} for k, v in good.items()])

    asyncio.run(run())
    assert not seen, f"the server looked at {seen[:5]}"
    assert writes > 1000 and refused > 300  # (what was tried; every write was answered)
    check_held(app, initial)
    assert app.scene == first_scene
    # The engine still draws: a new seed, a frame of it.
    before = app.engine.published.number if app.engine.published else 0
    app.engine.wait_idle(120)
    app.server.state.seed = 7
    app.server.state.flush()
    assert app.scene.seed == 7 and app.server.state.error == ""  # (an accepted change clears it)
    assert app.engine.wait_idle(120) and app.engine.error is None, app.engine.error
    assert app.engine._thread.is_alive() and app.engine.published.number > before
    with urllib.request.urlopen(f"{base}/api/state?token={token}", timeout=30) as r:
        assert json.loads(r.read())["frame"] == app.engine.published.number


def test_a_preset_path_from_the_page_is_refused_and_put_back():
    """The hole itself, on the server's state (as the page's write reaches it): the list is
    the server's, the choice is put back, the error names the choice, no preset is read."""
    app = ViewerApp(Scene(repetitions=2, size=(32, 24)), name="pbvr-state-preset")
    try:
        s = app.server.state
        s.ready()  # (as the server's start makes it: listeners run from now on)
        s.colormaps = list(BUILTIN_COLORMAPS) + ["/etc/passwd"]
        s.colormap = "/etc/passwd"
        s.flush()
        assert "/etc/passwd" not in s.colormaps and s.colormap == app.scene.colormap
        assert app.scene.colormap in BUILTIN_COLORMAPS
        assert "not one of the choices" in s.error
        s.colormap = "plasma"  # a listed name is taken
        s.flush()
        assert app.scene.colormap == "plasma" and s.error == ""
        # A text control's bad value is said and left for the user to correct; the scene stays.
        s.opacity = "0:0,1:"
        s.flush()
        assert s.error.startswith("bad opacity spec") and s.opacity == "0:0,1:"
        assert app.scene.opacity != "0:0,1:"
        # ... and stays shown when frames arrive.
        app.engine.wait_idle(60)
        app.adapter = SimpleNamespace(schedule_render=lambda: None)
        app._push()
        assert s.error.startswith("bad opacity spec")
        app.adapter = None
        # Particles beyond memory (a particle size of 1e-9) are refused before sampling.
        s.opacity, s.particle_size = "0:0.5,1:0.5", "1e-9"
        s.flush()
        assert "particles" in s.error and app.scene.particle_size is None
    finally:
        app.engine.close()


@pytest.mark.parametrize("w,h,want", [(640, 480, (640, 480)), (1e9, 10, (MAX_VIEW_SIDE, 16)),
                                      (8000, 8000, (4096, 4096)), (-1, 3, (16, 16)),
                                      (math.nan, 10, None), ("640", 480, None)])
def test_view_size_is_bounded(w, h, want):
    assert view_size(w, h) == want


def test_usable_camera_refuses_what_cannot_be_drawn():
    from pbvr.camera import Camera

    home = Camera((0.0, 0.0, 10.0), (0.0, 0.0, 0.0))
    assert usable_camera(home, home)
    assert usable_camera(home.orbit(zoom=1e3), home)
    assert not usable_camera(Camera((0.0, 0.0, math.nan), (0.0, 0.0, 0.0)), home)
    assert not usable_camera(Camera((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), home)  # no direction
    assert not usable_camera(Camera((0.0, 0.0, 10.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)), home)
    assert not usable_camera(Camera((0.0, 0.0, 1e12), (0.0, 0.0, 0.0)), home)
    assert not usable_camera(Camera((0.0, 0.0, 10.0), (0.0, 0.0, 0.0), view_angle=1e-9), home)
    assert np.isfinite(home.position).all()


@pytest.mark.parametrize("failure", [MemoryError, RuntimeError])
def test_the_engine_stays_up_after_a_step_fails(monkeypatch, failure):
    """A step that fails with anything (memory the core could not get, a bug) is said as the
    engine's error, and the next step draws: the viewer stays up."""
    from pbvr.scene import Scene
    from pbvr.viewer.engine import ViewEngine

    engine = ViewEngine(Scene(tetrahedra=True, repetitions=2, size=(40, 32)))
    try:
        real = ViewEngine._draw
        calls = []

        def failing(self, *args):
            calls.append(1)
            if len(calls) == 1:
                raise failure("no room")
            return real(self, *args)

        monkeypatch.setattr(ViewEngine, "_draw", failing)
        engine.request()
        assert engine.wait_idle(120)
        assert engine.error and ("memory" in engine.error or "RuntimeError" in engine.error)
        engine.request()
        assert engine.wait_idle(120) and engine.error is None, engine.error
        assert engine.published is not None and engine.published.members == 2
    finally:
        engine.close()
