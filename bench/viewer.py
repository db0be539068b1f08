"""The viewer through a real browser: `pbvr view` driven by headless Chromium (Playwright).

On the Blunt Fin (built-in sample, its opening view) and the LOx post (616,050 tets, `energy`),
L_R = 144, a view area of about 512 x 512:

- time to the first frame after launch (process start to the first image in the page);
- frames per second received by the page during a 2 s drag, and their member counts;
- time from the release to the full image (target <= 1 s on the post);
- opacity edit to the first and to the full image (targets <= 0.5 s and <= 1.5 s on the
  Blunt Fin).

    .venv/bin/python bench/viewer.py          # writes bench/results/viewer.{json,md}
    .venv/bin/python bench/viewer.py --screenshot docs/viewer.png

Frames are counted in the page (a MutationObserver on the view's image), states read from
/api/state.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

NAME = "viewer"
POST_GRID = common.POST_GRID
REPETITIONS = 144
DRAWER, TOOLBAR = 256, 64   # the layout around the view, in CSS pixels
TARGETS = {
    "post_release_to_full_s": ("<=", 1.0, "post: release to the full image, s"),
    "bluntfin_opacity_first_s": ("<=", 0.5, "Blunt Fin: opacity edit to the first image, s"),
    "bluntfin_opacity_full_s": ("<=", 1.5, "Blunt Fin: opacity edit to the full image, s"),
    "drag_fps_bluntfin": (">=", 20.0, "Blunt Fin: frames per second during a drag"),
    "drag_fps_post": (">=", 20.0, "post: frames per second during a drag"),
}

COUNT_FRAMES = """() => {
  window.__frames = [];
  const root = document.querySelector('#pbvr-view');
  const seen = new WeakSet();
  const watch = (img) => { if (seen.has(img)) return; seen.add(img);
    new MutationObserver(() => window.__frames.push(performance.now()))
      .observe(img, {attributes: true, attributeFilter: ['src']}); };
  root.querySelectorAll('img').forEach(watch);
  new MutationObserver(() => root.querySelectorAll('img').forEach(watch))
    .observe(root, {childList: true, subtree: true});
}"""


def say(*a):
    print("viewer:", *a, file=sys.stderr, flush=True)


def get_json(url):
    with urllib.request.urlopen(url, timeout=10) as r:
        return json.loads(r.read())


def run_case(pw_chromium, chromium, label, argv, screenshot=None):
    pbvr_cli = Path(sys.executable).with_name("pbvr")
    t_launch = time.perf_counter()
    proc = subprocess.Popen([str(pbvr_cli), "view", "--no-browser", "--port", "0", "-q",
                             "--repetitions", str(REPETITIONS), *argv],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        url = None
        while url is None:
            line = proc.stdout.readline()
            if not line:
                raise RuntimeError(f"{label}: pbvr view printed no URL")
            m = re.search(r"(http://\S+)", line)
            url = m.group(1) if m else None
        token = re.search(r"token=([^&\s]+)", url).group(1)
        base = url.split("/?")[0]
        api = lambda: get_json(f"{base}/api/state?token={token}")  # noqa: E731
        browser = pw_chromium.launch(executable_path=chromium, headless=True,
                                     args=["--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": DRAWER + 512, "height": TOOLBAR + 512})
        page.goto(url)
        page.wait_for_function("() => { const i = document.querySelector('#pbvr-view img');"
                               " return i && i.naturalWidth > 0; }", timeout=120000)
        first_frame = time.perf_counter() - t_launch

        def wait(cond, timeout=60.0):
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < timeout:
                s = api()
                if cond(s):
                    return s, time.perf_counter() - t0
                time.sleep(0.01)
            raise RuntimeError(f"{label}: timed out")

        full = lambda s: s["members"] == REPETITIONS and not s["interacting"]  # noqa: E731
        s, _ = wait(full, 120)
        size = s["size"]
        if screenshot:
            page.screenshot(path=screenshot)
        # A 2 s drag, 60 moves a second.
        page.evaluate(COUNT_FRAMES)
        box = page.locator("#pbvr-view").bounding_box()
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        page.mouse.move(cx, cy)
        page.mouse.down()
        members, t0 = [], time.perf_counter()
        i = 0
        while time.perf_counter() - t0 < 2.0:
            i += 1
            page.mouse.move(cx + 120 * ((i % 120) / 120 - 0.5), cy + 40 * ((i % 60) / 60 - 0.5))
            if i % 6 == 0:
                members.append(api()["members"])
            time.sleep(1 / 60)
        drag_s = time.perf_counter() - t0
        frames = page.evaluate("() => window.__frames.length")
        page.mouse.up()
        _, release = wait(full)
        # An opacity edit.
        before = api()["frame"]
        field = page.locator("#pbvr-opacity")
        t0 = time.perf_counter()
        field.fill("0:0,0.3:0.02,0.7:0.1,1:0.5")
        _, first = wait(lambda s: s["frame"] > before)
        _, whole = wait(full)
        whole += first
        browser.close()
        return {"label": label, "argv": argv, "view_size": size, "first_frame_s": first_frame,
                "drag_s": drag_s, "drag_frames": frames, "drag_fps": frames / drag_s,
                "drag_members": members, "release_to_full_s": release,
                "opacity_first_s": first, "opacity_full_s": whole}
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--screenshot", help="save the Blunt Fin's opening page as this PNG")
    args = ap.parse_args(argv)
    common.import_pbvr(NAME)
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        say("no Chromium (apt-get install chromium); nothing measured")
        return 1
    from playwright.sync_api import sync_playwright

    cases = [("Blunt Fin", [])]
    if Path(POST_GRID).is_file():
        cases.append(("LOx post", [POST_GRID, "--tetrahedra", "--field", "energy"]))
    results = []
    with sync_playwright() as pw:
        for label, case in cases:
            shot = args.screenshot if label == "Blunt Fin" else None
            r = run_case(pw.chromium, chromium, label, case, shot)
            say(f"{label}: first frame {r['first_frame_s']:.2f} s, drag {r['drag_fps']:.1f} fps "
                f"(members {sorted(set(r['drag_members']))}), release to full "
                f"{r['release_to_full_s']:.2f} s, opacity first {r['opacity_first_s']:.2f} s, "
                f"full {r['opacity_full_s']:.2f} s")
            results.append(r)
    by = {r["label"]: r for r in results}
    got = {"bluntfin_opacity_first_s": by["Blunt Fin"]["opacity_first_s"],
           "bluntfin_opacity_full_s": by["Blunt Fin"]["opacity_full_s"],
           "drag_fps_bluntfin": by["Blunt Fin"]["drag_fps"]}
    if "LOx post" in by:
        got["post_release_to_full_s"] = by["LOx post"]["release_to_full_s"]
        got["drag_fps_post"] = by["LOx post"]["drag_fps"]
    data = {"benchmark": NAME, "date": common.utc_now(), "machine": common.machine(),
            "command": common.command(), "repetitions": REPETITIONS, "cases": results,
            "targets": common.evaluate_targets(TARGETS, got)}
    md = markdown(data)
    common.write_results(NAME, data, md)
    print(md)
    return 0


def markdown(d) -> str:
    f = common.fmt
    rows = [[r["label"], f"{r['view_size'][0]} x {r['view_size'][1]}", f(r["first_frame_s"]),
             f(r["drag_fps"]), f"{min(r['drag_members'])}-{max(r['drag_members'])}",
             f(r["release_to_full_s"]), f(r["opacity_first_s"]), f(r["opacity_full_s"])]
            for r in d["cases"]]
    targets = [[t["what"], f(t["measured"]), f"{t['direction']} {t['target']}",
                "-" if t["met"] is None else ("met" if t["met"] else "missed")]
               for t in d["targets"].values()]
    return "\n".join([
        f"# The viewer through the browser ({d['date']})", "", common.machine_markdown(d["machine"]), "",
        f"Command: `{d['command']['line']}`; headless Chromium, L_R = {d['repetitions']}, seconds.", "",
        common.markdown_table(["mesh", "view", "first frame", "drag fps", "drag members",
                               "release to full", "opacity: first", "opacity: full"], rows), "",
        common.markdown_table(["target", "measured", "target", ""], targets), ""])


if __name__ == "__main__":
    sys.exit(main())
