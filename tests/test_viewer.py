"""`pbvr view` in a real headless Chromium (Playwright): first frame, a drag (coarse frames while
it lasts, the full member count after it), an opacity edit, the saved state rendered by
`pbvr render --state` to the same pixels, and the token that guards every request.

The server runs as `pbvr view` in a subprocess. Without trame, Playwright or a Chromium the
tests are skipped and say why."""

import json
import os
import re
import shutil
import subprocess
import sys
import time
import urllib.error
import urllib.request
from io import BytesIO
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

pytest.importorskip("trame", reason="the viewer needs trame (pip install 'pbvr[view]')")
pytest.importorskip("trame_rca", reason="the viewer needs trame-rca")

REPETITIONS = 16
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def get(url: str, timeout: float = 10.0) -> tuple:
    try:
        with urllib.request.urlopen(url, timeout=timeout) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def viewer_address(proc, timeout: float = 120.0) -> tuple:
    """(base URL, token, URL) of a `pbvr view` process, from the line where it prints its
    address; fails with what it printed if it ends or prints none within ``timeout`` s."""
    lines = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(r"(http://\S+)", line)
        if m:
            url = m.group(1)
            return url.split("/?")[0], re.search(r"token=([^&\s]+)", url).group(1), url
    pytest.fail(f"pbvr view printed no URL (status {proc.poll()}):\n" + "".join(lines))


@pytest.fixture(scope="module")
def viewer():
    """A running `pbvr view` of the built-in sample: (base URL, token, process)."""
    pbvr_cli = Path(sys.executable).with_name("pbvr")
    proc = subprocess.Popen([str(pbvr_cli), "view", "--no-browser", "--port", "0", "-q",
                             "--repetitions", str(REPETITIONS), "--tetrahedra",
                             "--interactive-members", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        base, token, url = viewer_address(proc)
    except BaseException:
        proc.kill()
        raise
    yield base, token, url
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()


def state(viewer) -> dict:
    base, token, _ = viewer
    status, body = get(f"{base}/api/state?token={token}")
    assert status == 200, body
    return json.loads(body)


def frame(viewer) -> np.ndarray:
    base, token, _ = viewer
    status, body = get(f"{base}/api/frame.png?token={token}")
    assert status == 200
    return np.asarray(Image.open(BytesIO(body)).convert("RGB"))


def wait_for(cond, timeout=30.0, what="condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_token_is_required_for_the_page_and_the_api(viewer):
    base, token, url = viewer
    for path in ("/", "/index.html", "/api/state", "/api/frame.png", "/api/scene"):
        assert get(base + path)[0] == 403, path
        assert get(f"{base}{path}?token=wrong{token}")[0] == 403, path
    assert get(f"{base}/api/state?token={token}")[0] == 200
    status, body = get(url)
    assert status == 200 and b"<html" in body.lower()


@pytest.fixture(scope="module")
def page(viewer):
    if CHROMIUM is None:
        pytest.skip("no Chromium on this machine (apt-get install chromium)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright is missing")
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True,
                                     args=["--no-sandbox", "--disable-gpu"])
        pg = browser.new_page(viewport={"width": 1100, "height": 700})
        pg.goto(viewer[2])
        pg.wait_for_selector("#pbvr-view", timeout=30000)
        yield pg
        browser.close()


def full(viewer):
    s = state(viewer)
    return s if s["members"] == REPETITIONS and not s["interacting"] else None


def test_first_frame_shows_the_sample(viewer, page):
    def settled():
        # (The page may resize the view between the state and the frame: wait for a full
        # frame of the view's size.)
        s = full(viewer)
        if s is None:
            return None
        img = frame(viewer)
        return (s, img) if img.shape[:2] == (s["size"][1], s["size"][0]) else None

    s, img = wait_for(settled, what="the first full frame at the view's size")
    assert s["frame"] >= 1 and s["particles"] > 0
    lit = (img.max(axis=2) > 20).mean()
    assert lit > 0.05, f"only {lit:.1%} of the frame is lit"
    # The page shows an image in the view element.
    box = page.locator("#pbvr-view").bounding_box()
    assert box and box["width"] > 100 and box["height"] > 100


def test_drag_changes_the_camera_coarse_then_full(viewer, page):
    wait_for(lambda: full(viewer), what="a still frame")
    before = state(viewer)
    image_before = frame(viewer)
    box = page.locator("#pbvr-view").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.down()
    seen = []
    for i in range(1, 25):
        page.mouse.move(cx + 6 * i, cy + 2 * i)
        time.sleep(0.03)
        s = state(viewer)
        if s["interacting"]:
            seen.append(s["members"])
    page.mouse.up()
    assert seen, "no frame state seen during the drag"
    assert min(seen) < REPETITIONS, f"frames during the drag had {seen} members"
    after = wait_for(lambda: full(viewer), what="the still frame after the drag")
    assert after["camera"] != before["camera"]
    assert after["frame"] > before["frame"]
    assert not np.array_equal(frame(viewer), image_before)


def test_opacity_edit_changes_the_image(viewer, page):
    wait_for(lambda: full(viewer), what="a still frame")
    before = state(viewer)
    image_before = frame(viewer)
    field = page.locator("#pbvr-opacity")
    field.fill("0:0,0.5:0.02,1:0.4")
    field.press("Enter")
    # A full frame of the new opacity's particles (a frame of another cause may come first).
    after = wait_for(lambda: (lambda s: s if s["frame"] > before["frame"] and
                              s["members"] == REPETITIONS and
                              s["particles"] != before["particles"] else None)(state(viewer)),
                     what="a full frame of the new opacity")
    assert after["members"] == REPETITIONS
    assert not np.array_equal(frame(viewer), image_before)


def test_saved_state_renders_to_the_same_pixels(viewer, page, tmp_path):
    base, token, _ = viewer
    wait_for(lambda: full(viewer), what="a still frame")
    status, body = get(f"{base}/api/scene?token={token}")
    assert status == 200
    path = tmp_path / "state.json"
    path.write_bytes(body)
    shown = frame(viewer)
    out = tmp_path / "again.png"
    pbvr_cli = Path(sys.executable).with_name("pbvr")
    done = subprocess.run([str(pbvr_cli), "render", "--state", str(path), "-o", str(out), "-q"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    again = np.asarray(Image.open(out).convert("RGB"))
    np.testing.assert_array_equal(again, shown)


def test_show_serves_the_viewer_from_this_process():
    """`pbvr.show` (the notebook's entry) serves the viewer on a thread of this process."""
    import pbvr

    url = pbvr.show(pbvr.sample_mesh(tetrahedra=False), "density", repetitions=4, size=(96, 64))
    url = getattr(url, "src", url)  # an IFrame where IPython is there
    try:
        base, token = url.split("/?")[0], re.search(r"token=([^&\s]+)", url).group(1)
        assert get(base + "/api/state")[0] == 403
        s = wait_for(lambda: (lambda s: s if s["members"] == 4 else None)(
            json.loads(get(f"{base}/api/state?token={token}")[1])), what="a full frame")
        assert s["particles"] > 0 and s["frame"] >= 1
    finally:
        from pbvr.viewer import _SHOWN
        while _SHOWN:
            _SHOWN.pop().stop()


def test_a_token_that_starts_with_a_dash_is_served(tmp_path):
    """URL-safe tokens may start with '-': `pbvr view` must give it to trame as its websocket
    secret, not as an option (one token in 64 ended the viewer at start)."""
    import signal
    import subprocess
    import sys

    code = ("import secrets, sys; secrets.token_urlsafe = lambda n: '-dash' + 'x' * 27; "
            "from pbvr.cli import main; sys.exit(main(sys.argv[1:]))")
    proc = subprocess.Popen([sys.executable, "-c", code, "view", "--no-browser", "--port", "0",
                             "--repetitions", "2", "--size", "64x48"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        base, token, _ = viewer_address(proc, timeout=60)
        assert token.startswith("-dash")
        s = wait_for(lambda: (lambda s: s if s["members"] == 2 else None)(
            json.loads(get(f"{base}/api/state?token={token}")[1])), what="a full frame")
        assert s["frame"] >= 1
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)


def test_png_at_twice_the_size_is_rendered_not_scaled(viewer, page):
    base, token, _ = viewer
    wait_for(lambda: full(viewer), what="a still frame")
    shown = frame(viewer)
    status, body = get(f"{base}/api/frame.png?token={token}&scale=2", timeout=60)
    assert status == 200
    big = np.asarray(Image.open(BytesIO(body)).convert("RGB")).astype(np.float64)
    assert big.shape[:2] == (2 * shown.shape[0], 2 * shown.shape[1])
    # The same expected image on a finer grid: its 2 x 2 means are close to the frame, and
    # it is not the frame with its pixels repeated.
    means = big.reshape(shown.shape[0], 2, shown.shape[1], 2, 3).mean(axis=(1, 3))
    assert np.abs(means - shown).mean() < 6.0
    assert not np.array_equal(big[::2, ::2], shown)
    assert get(f"{base}/api/frame.png?token={token}&scale=99")[0] == 400


def test_engine_reads_another_time_step(tmp_path):
    """A time step chosen in the viewer reads that step of the file and redraws."""
    pytest.importorskip("netCDF4")
    from test_exodus_steps import write_exodus

    from pbvr.scene import Scene
    from pbvr.viewer.engine import ViewEngine

    path = tmp_path / "steps.e"
    write_exodus(path, steps=3)
    scene = Scene(input=str(path), field="temp", time_step=0, repetitions=4,
                  size=(64, 48), scalar_range=(0.0, 3.0), opacity="0:0.05,1:0.5")
    engine = ViewEngine(scene)
    try:
        engine.request()
        assert engine.wait_idle() and engine.error is None, engine.error
        assert engine.published.members == 4
        first = engine.published.image
        engine.set_scene(scene.replace(time_step=2))
        assert engine.wait_idle()
        assert engine.mesh.metadata["time_step"] == 2 and engine.published.members == 4
        assert not np.array_equal(engine.published.image, first)
    finally:
        engine.close()


def test_dragging_an_opacity_point_changes_the_image(viewer, page):
    wait_for(lambda: full(viewer), what="a still frame")
    before = state(viewer)
    image_before = frame(viewer)
    editor = page.locator("#pbvr-opacity-editor")
    box = editor.bounding_box()
    assert box and box["width"] > 50
    # The last point (t = 1) sits at the right edge: drag it up to a higher opacity.
    opacity_before = page.locator("#pbvr-opacity").input_value()
    x = box["x"] + box["width"] - 2
    points = page.evaluate("() => Array.from(document.querySelectorAll('#pbvr-opacity-editor circle'))"
                           ".map(c => [c.getAttribute('cx'), c.getAttribute('cy')])")
    last_y = float(points[-1][1])
    page.mouse.move(x, box["y"] + box["height"] * last_y)
    page.mouse.down()
    for k in range(1, 6):
        page.mouse.move(x, box["y"] + box["height"] * (last_y * (1 - k / 6)))
        time.sleep(0.02)
    page.mouse.up()
    # The release reaches the server after the moves (a loaded machine may take a while): the
    # opacity text changes first, then the frames of the new opacity come.
    wait_for(lambda: page.locator("#pbvr-opacity").input_value() != opacity_before,
             what="the dragged opacity")
    after = wait_for(lambda: (lambda s: s if s["frame"] > before["frame"] and
                              s["members"] == REPETITIONS and
                              s["particles"] != before["particles"] else None)(state(viewer)),
                     what="a full frame of the dragged opacity")
    assert after["particles"] != before["particles"]
    assert not np.array_equal(frame(viewer), image_before)


def test_the_viewer_holds_a_mesh_in_pieces_joined(tmp_path):
    """`pbvr view` of a decomposed OpenFOAM case (pieces): the pieces joined, so the frames
    are those of the undecomposed case, at every time step chosen."""
    from test_openfoam_decomposed import write_whole_and_decomposed

    from pbvr.cli.view import viewer_mesh
    from pbvr.scene import Scene
    from pbvr.viewer.engine import ViewEngine

    whole, dec = tmp_path / "whole", tmp_path / "dec"
    write_whole_and_decomposed(whole, dec, [9, 15, 24])
    said = []
    frames = {}
    for name, path in (("whole", whole), ("dec", dec)):
        scene = Scene(input=str(path), field="p", time_step=1, repetitions=4, size=(48, 40),
                      scalar_range=(0.0, 150.0), seed=2)
        engine = ViewEngine(scene, viewer_mesh(scene, said.append))
        try:
            engine.request()
            assert engine.wait_idle() and engine.error is None, engine.error
            frames[name] = [engine.published.image]
            engine.set_scene(scene.replace(time_step=2))
            assert engine.wait_idle() and engine.error is None, engine.error
            frames[name].append(engine.published.image)
        finally:
            engine.close()
    assert len(said) == 1 and "pieces, joined" in said[0]  # said for the decomposed case only
    assert not np.array_equal(frames["whole"][0], frames["whole"][1])
    for a, b in zip(frames["dec"], frames["whole"]):
        np.testing.assert_array_equal(a, b)
