"""Rich display in notebooks: the few-line summaries (HTML and plain text) of a mesh, a
particle set and a renderer, and an image as PNG bytes. Jupyter calls the objects'
``_repr_html_`` and ``_repr_png_``; these build what they return."""

from __future__ import annotations

import html
import io

import numpy as np

from .output import to_uint8


def png_bytes(image) -> bytes:
    """The float ``(H, W, 3)`` image in [0, 1] as PNG bytes (8-bit, as :func:`pbvr.save_image`
    writes it)."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(to_uint8(np.asarray(image)), "RGB").save(buffer, format="PNG")
    return buffer.getvalue()


def html_table(title: str, rows, image=None) -> str:
    """An HTML summary: ``title`` above a two-column table of ``(name, value)`` rows (values
    escaped), and the image (a float array) inline as a PNG where given."""
    import base64

    body = "".join(f"<tr><th style='text-align:left;padding-right:1em'>{html.escape(str(k))}"
                   f"</th><td style='text-align:left'>{html.escape(str(v))}</td></tr>"
                   for k, v in rows)
    picture = ""
    if image is not None:
        data = base64.b64encode(png_bytes(image)).decode("ascii")
        picture = f"<img src='data:image/png;base64,{data}' alt='{html.escape(title)}'/>"
    return (f"<div class='pbvr-summary'><strong>{html.escape(title)}</strong>"
            f"<table>{body}</table>{picture}</div>")


def text_table(title: str, rows) -> str:
    """The plain-text summary: ``title`` then one ``name: value`` line a row."""
    return "\n".join([title] + [f"  {k}: {v}" for k, v in rows])


def number(value: float) -> str:
    return f"{float(value):.6g}"


def bounds_text(lo, hi) -> str:
    return " x ".join(f"[{number(a)}, {number(b)}]" for a, b in zip(lo, hi))
