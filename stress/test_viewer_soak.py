"""A soak of the viewer over its websocket (``make stress``): thousands of seeded random
messages, as a page and a hostile page would send them: control edits (valid and not),
drags, wheel turns, resizes, triggers. Every message is answered, the engine keeps drawing,
the scene stays within the server's lists, and the resident memory after a warm-up grows by
less than 150 MB. The counts of messages and refusals are printed."""

from __future__ import annotations

import asyncio
import math
import resource
from collections import Counter

import numpy as np
import pytest

pytest.importorskip("trame")
aiohttp = pytest.importorskip("aiohttp")

from test_viewer_state import Client, check_held  # noqa: E402

from pbvr.scene import Scene  # noqa: E402
from pbvr.viewer.app import ViewerApp  # noqa: E402

MESSAGES = 3000
WARM_UP = 500

VALID = {
    "field": ["density", "energy"], "colormap": ["viridis", "turbo", "grayscale"],
    "opacity": ["0:0,1:0.3", "0:0.1,0.5:0,1:0.5", "0:0.05"], "scalar_range": ["", "1:3", "0.5:2"],
    "repetitions": ["2", "3", 4], "seed": ["0", "5", 9], "sampler": ["poisson", "uniform"],
    "shading": [True, False], "projection": ["perspective", "orthographic"],
    "background": ["0,0,0", "1,1,1"], "boundary": [True, False], "boundary_alpha": [0.2, 0.6],
    "isosurfaces": ["", "2.0", "1.5:0.3; 2.5"], "clip_planes": ["", "3,0,0,1,0,0"],
    "colour_field": ["(the field)", "energy"], "unit_distance": ["", "0.5"],
    "particle_size": [""], "target_noise": ["", "0.05"],
}
HOSTILE = ["/etc/passwd", None, math.nan, -1, 2**63, [], {"a": 1}, "x" * 5000, "1e999", True]


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize()


def test_viewer_soak():
    app = ViewerApp(Scene(repetitions=2, size=(64, 48)), name="pbvr-soak")
    url = app.start_in_thread()
    base, token = url.split("/?")[0], url.split("token=")[1].split("&")[0]
    initial = dict(colormaps=app.choices.colormaps, fields=app.choices.fields)
    rng = np.random.default_rng(11)
    counts = Counter()
    rss = {}

    async def run():
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"{base.replace('http', 'ws')}/ws?token={token}",
                                          max_msg_size=0) as ws:
                client = Client(ws)
                assert "result" in await client.call("wslink.hello", {"secret": token})
                ctrl = app.server.controller
                for k in range(MESSAGES):
                    if k == WARM_UP:
                        app.engine.wait_idle(120)
                        rss["warm"] = rss_bytes()
                    r = rng.random()
                    if r < 0.45:
                        key = str(rng.choice(list(VALID)))
                        hostile = rng.random() < 0.3
                        pool = HOSTILE if hostile else VALID[key]
                        value = pool[int(rng.integers(len(pool)))]
                        reply = await client.call("trame.state.update", [{"key": key, "value": value}])
                        counts["hostile edit" if hostile else "edit"] += 1
                        counts["refused"] += bool(app.server.state.error)
                    elif r < 0.75:
                        x, y = (float(v) for v in rng.uniform(0, 64, 2))
                        kind = str(rng.choice(["LeftButtonPress", "MouseMove", "MouseMove",
                                               "LeftButtonRelease", "MouseWheel"]))
                        event = {"type": kind, "x": x, "y": y, "spinY": float(rng.normal(0, 3))}
                        reply = await client.call("trame.rca.event", "view", "soak", event)
                        counts["mouse"] += 1
                    elif r < 0.85:
                        w, h = (int(v) for v in rng.integers(16, 400, 2))
                        reply = await client.call("trame.rca.size", "view", "soak", {"w": w, "h": h, "p": 1})
                        counts["resize"] += 1
                    else:
                        fn = [app.camera_action, app.editor_press, app.editor_move,
                              app.editor_release][int(rng.integers(4))]
                        args = [str(rng.choice(["reset", "+x", "-z"]))] if fn is app.camera_action \
                            else [float(v) for v in rng.uniform(-0.2, 1.2, 2)]
                        reply = await client.call("trame.trigger", ctrl.trigger_name(fn), args)
                        counts["trigger"] += 1
                    assert "id" in reply
                    if k % 250 == 0:
                        check_held(app, initial, strict=False)

    try:
        asyncio.run(run())
        assert app.engine.wait_idle(300)
        rss["end"] = rss_bytes()
        check_held(app, initial, strict=False)
        before = app.engine.published.number
        app.engine.request(False)
        assert app.engine.wait_idle(120) and app.engine.published.number > before
        assert app.engine._thread.is_alive()
    finally:
        app.stop()
    growth = (rss["end"] - rss["warm"]) / 2**20
    print(f"\nviewer soak: {MESSAGES} messages {dict(counts)}; resident memory "
          f"{rss['warm'] / 2**20:.0f} MB after {WARM_UP}, {rss['end'] / 2**20:.0f} MB at the end")
    assert growth < 150, f"resident memory grew by {growth:.0f} MB"
