"""Rich display in a real Jupyter kernel (nbclient runs a notebook in ipykernel): a mesh, a
particle set and a renderer show few-line HTML summaries (no array dumps), the renderer its
image as PNG; ``pbvr.render`` still gives a plain numpy array. Also the summaries in this
process."""

import base64
import io
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import pbvr
from pbvr.output import to_uint8

SIZE = (64, 48)


def test_summaries_are_short_and_name_what_matters():
    mesh = pbvr.sample_mesh(tetrahedra=False)
    text = repr(mesh)
    assert len(text.splitlines()) <= 8 and "37,479" in text and "density (point)" in text
    assert "array(" not in text and "<table>" in mesh._repr_html_()
    particles = pbvr.sample(mesh, "density", repetitions=2, size=SIZE)
    text = repr(particles)
    assert len(text.splitlines()) <= 8 and f"{len(particles):,}" in text
    assert "density in [" in text and "array(" not in text
    renderer = pbvr.Renderer(size=SIZE)
    assert renderer._repr_png_() is None and "<img" not in renderer._repr_html_()
    renderer.add(particles)
    png = Image.open(io.BytesIO(renderer._repr_png_()))
    assert png.size == SIZE
    np.testing.assert_array_equal(np.asarray(png.convert("RGB")), to_uint8(renderer.image()))
    html = pbvr.display.html_table("<x>", [("a&b", "<c>")])
    assert "&lt;x&gt;" in html and "a&amp;b" in html and "&lt;c&gt;" in html


CELLS = [
    "import pbvr\nmesh = pbvr.sample_mesh(tetrahedra=False)\nmesh",
    f"particles = pbvr.sample(mesh, 'density', repetitions=2, size={SIZE})\nparticles",
    f"renderer = pbvr.Renderer(size={SIZE})\nrenderer.add(particles)\nrenderer",
    f"image = pbvr.render(particles, size={SIZE})\n(type(image).__module__, type(image).__name__)",
    "import numpy as np\nnp.save('image.npy', image)\nnp.save('film.npy', renderer.image())",
]


def test_a_notebook_renders_and_displays(tmp_path):
    nbformat = pytest.importorskip("nbformat", reason="nbformat (make test installs it)")
    nbclient = pytest.importorskip("nbclient", reason="nbclient (make test installs it)")
    pytest.importorskip("ipykernel", reason="ipykernel (make test installs it)")
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(c) for c in CELLS])
    python = str(Path(pbvr.__file__).resolve().parents[1])
    env_path = os.environ.get("PYTHONPATH", "")
    os.environ["PYTHONPATH"] = python + (os.pathsep + env_path if env_path else "")
    try:
        nbclient.NotebookClient(nb, timeout=120, kernel_name="python3",
                                resources={"metadata": {"path": str(tmp_path)}}).execute()
    finally:
        os.environ["PYTHONPATH"] = env_path
        if not env_path:
            del os.environ["PYTHONPATH"]
    out = [c.outputs for c in nb.cells]
    assert all(not any(o.output_type == "error" for o in cell) for cell in out)
    mesh, particles, renderer, kind = (cell[-1]["data"] for cell in out[:4])
    assert "pbvr.Mesh" in mesh["text/html"] and "37,479" in mesh["text/html"]
    assert len(mesh["text/plain"].splitlines()) <= 8
    assert "pbvr.ParticleSet" in particles["text/html"]
    assert len(particles["text/plain"]) < 400  # a summary, not 6.9 kB of arrays
    png = Image.open(io.BytesIO(base64.b64decode(renderer["image/png"])))
    film = np.load(tmp_path / "film.npy")
    np.testing.assert_array_equal(np.asarray(png.convert("RGB")), to_uint8(film))
    assert "data:image/png;base64," in renderer["text/html"]
    assert kind["text/plain"] == "('numpy', 'ndarray')"
    image = np.load(tmp_path / "image.npy")
    assert image.shape == (SIZE[1], SIZE[0], 3) and image.dtype == np.float32
