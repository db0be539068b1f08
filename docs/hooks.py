"""mkdocs hooks of the documentation site: the README as the front page (its images taken
from where they lie in the repository), CHANGELOG.md as a page, and the gallery: every
script in docs/gallery/ run at build time, its image and source on one page."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[1]
GALLERY = ROOT / "docs" / "gallery"
#: Seconds a gallery script may take.
SCRIPT_TIMEOUT = 120


def _front_page() -> str:
    """The README with its links into docs/ made relative to the site's root."""
    return (ROOT / "README.md").read_text().replace("](docs/", "](")


def _run(script: Path, out: Path) -> None:
    env = dict(os.environ)
    python = str(ROOT / "python")
    env["PYTHONPATH"] = python + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    done = subprocess.run([sys.executable, str(script), str(out)], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=SCRIPT_TIMEOUT)
    if done.returncode != 0 or not out.is_file():
        raise PluginError(f"docs/gallery/{script.name} failed: {done.stderr.strip()[-500:]}")


def _gallery(config, files) -> str:
    """Run each gallery script; the page (title and text from the script's docstring, the
    image, the source) and the images added to the site."""
    parts = ["# Gallery", "",
             "Each picture is made by running its script when the site is built "
             "(`make docs`); the script is shown under it.", ""]
    with tempfile.TemporaryDirectory() as tmp:
        for script in sorted(GALLERY.glob("*.py")):
            image = Path(tmp) / f"{script.stem}.png"
            _run(script, image)
            files.append(File.generated(config, f"gallery/{script.stem}.png",
                                        content=image.read_bytes()))
            source = script.read_text()
            doc = ast.get_docstring(ast.parse(source)) or script.stem
            title, _, text = doc.partition("\n")
            code = re.sub(r'^""".*?"""\n+', "", source, count=1, flags=re.S)
            parts += [f"## {title.strip()}", "", text.strip(), "",
                      f"![{title.strip()}](gallery/{script.stem}.png)", "",
                      "```python", code.rstrip(), "```", ""]
    return "\n".join(parts)


def on_files(files, config):
    files.append(File.generated(config, "index.md", content=_front_page()))
    files.append(File.generated(config, "changelog.md",
                                content=(ROOT / "CHANGELOG.md").read_text()))
    # The README's pictures that lie outside docs/ (the benchmarks' results).
    for rel in sorted(set(re.findall(r"\]\((bench/[^)]+\.png)\)", _front_page()))):
        files.append(File.generated(config, rel, content=(ROOT / rel).read_bytes()))
    for f in list(files):  # the scripts are shown on the gallery page, not served alone
        if f.src_uri.startswith("gallery/") and f.src_uri.endswith(".py"):
            files.remove(f)
    files.append(File.generated(config, "gallery.md", content=_gallery(config, files)))
    return files
