"""The documentation site builds with warnings as errors (mkdocs --strict, as ``make docs``):
the README as its front page, the guide, the API reference from the docstrings and the
gallery, whose pictures are made by running its scripts."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]


def test_the_site_builds(tmp_path):
    for module in ("mkdocs", "material", "mkdocstrings_handlers.python"):
        pytest.importorskip(module, reason=f"{module} (make test installs pbvr[docs])")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    python = str(ROOT / "python")
    env["PYTHONPATH"] = python + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    site = tmp_path / "site"
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d",
                           str(site)], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    front = (site / "index.html").read_text()
    assert "particle-based volume rendering" in front
    reference = (site / "reference" / "index.html").read_text()
    assert 'id="pbvr.api.sample"' in reference and 'id="pbvr.annotate.colorbar"' in reference
    scripts = sorted((ROOT / "docs" / "gallery").glob("*.py"))
    assert len(scripts) >= 3
    gallery = (site / "gallery" / "index.html").read_text()
    for script in scripts:
        png = site / "gallery" / f"{script.stem}.png"
        assert f'src="{png.name}"' in gallery
        with Image.open(png) as im:
            assert im.format == "PNG" and im.info.get("Software") == "pbvr"
            pixels = np.asarray(im.convert("RGB"))
        assert (pixels.max(axis=2) > 40).mean() > 0.02  # something drawn, not a black frame
