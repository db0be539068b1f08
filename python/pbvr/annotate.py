"""Annotations drawn onto a rendered image: a scalar bar (:func:`colorbar`), an orientation
triad (:func:`axes`), a title (:func:`title`) and a corner label (:func:`label`, the time of a
time-series frame).

Each takes a float ``(H, W, 3)`` image (values in [0, 1], as :func:`pbvr.render` gives) and
returns a new float32 image; the input is never changed. Text is rasterised at the image's
own pixel size by FreeType (Pillow) with the DejaVu Sans font that matplotlib ships, and
lines are drawn at four times the resolution and box-filtered, so annotations are crisp and
antialiased at any image size. Sizes follow the image's smaller side ``s``: text
``0.032 s`` pixels high (at least 8), margins ``0.03 s``.

Text is white or black, whichever contrasts with the mean luminance (Rec. 709 weights) of
the region it covers.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .errors import OptionError

#: Where :func:`colorbar` may go.
POSITIONS = ("right", "left", "top", "bottom")
#: The triad's axis colours: x red, y green, z blue.
AXIS_COLOURS = ((0.95, 0.25, 0.25), (0.3, 0.85, 0.3), (0.35, 0.55, 1.0))
#: Supersampling factor of drawn lines.
SUPERSAMPLE = 4


# --------------------------------------------------------------------------------------------
# Sizes, fonts, compositing


def _checked(image) -> np.ndarray:
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise OptionError(f"an annotated image is (H, W, 3), got shape {arr.shape}")
    return np.array(arr, dtype=np.float32)  # a copy: the input is not changed


def sizes(shape) -> dict:
    """The pixel sizes of the annotations of an image of ``shape`` ``(H, W, ...)``: ``font``
    (text height), ``margin``, ``line`` (stroke width), ``gap`` (text to bar)."""
    s = min(int(shape[0]), int(shape[1]))
    return {"font": max(8, int(round(0.032 * s))), "margin": max(2, int(round(0.03 * s))),
            "line": max(1, int(round(s / 300))), "gap": max(2, int(round(0.012 * s)))}


@lru_cache(maxsize=16)
def font(pixels: int):
    """DejaVu Sans (matplotlib's own copy) at ``pixels`` pixels (Pillow's FreeType font)."""
    from pathlib import Path

    import matplotlib
    from PIL import ImageFont

    path = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
    return ImageFont.truetype(str(path), int(pixels))


def text_mask(text: str, pixels: int) -> np.ndarray:
    """The coverage (float in [0, 1]) of ``text`` at ``pixels``: a ``(h, w)`` array, ``h`` the
    font's ascent plus descent, the pen at the left edge."""
    from PIL import Image, ImageDraw

    f = font(pixels)
    ascent, descent = f.getmetrics()
    width = max(1, int(np.ceil(f.getlength(text))) + 1)
    canvas = Image.new("L", (width, ascent + descent), 0)
    ImageDraw.Draw(canvas).text((0, 0), text, fill=255, font=f, anchor="la")
    return np.asarray(canvas, dtype=np.float32) / 255.0


def text_size(text: str, pixels: int) -> tuple:
    """``(width, height)`` in pixels of :func:`text_mask`."""
    f = font(pixels)
    ascent, descent = f.getmetrics()
    return max(1, int(np.ceil(f.getlength(text))) + 1), ascent + descent


def _blend(out: np.ndarray, mask: np.ndarray, x: int, y: int, colour) -> None:
    """``out`` over the box at ``(x, y)`` := ``colour`` with coverage ``mask`` (clipped to
    the image)."""
    h, w = mask.shape
    H, W = out.shape[:2]
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + w, W), min(y + h, H)
    if x0 >= x1 or y0 >= y1:
        return
    a = mask[y0 - y:y1 - y, x0 - x:x1 - x, None]
    region = out[y0:y1, x0:x1]
    region[...] = region * (1.0 - a) + np.asarray(colour, dtype=np.float32) * a


def _paste(out: np.ndarray, block: np.ndarray, x: int, y: int) -> None:
    """``block`` copied into ``out`` at ``(x, y)``, clipped to the image."""
    h, w = block.shape[:2]
    H, W = out.shape[:2]
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + w, W), min(y + h, H)
    if x0 < x1 and y0 < y1:
        out[y0:y1, x0:x1] = block[y0 - y:y1 - y, x0 - x:x1 - x]


def luminance(rgb) -> np.ndarray:
    rgb = np.asarray(rgb, dtype=np.float64)
    return rgb[..., 0] * 0.2126 + rgb[..., 1] * 0.7152 + rgb[..., 2] * 0.0722


def contrast_colour(image: np.ndarray, box) -> tuple:
    """White or black: the one that contrasts with the mean luminance of ``image`` in the box
    ``(x0, y0, x1, y1)`` (clipped; white for an empty box)."""
    x0, y0, x1, y1 = box
    H, W = image.shape[:2]
    region = image[max(y0, 0):min(y1, H), max(x0, 0):min(x1, W)]
    if region.size == 0 or float(luminance(region).mean()) < 0.5:
        return (1.0, 1.0, 1.0)
    return (0.0, 0.0, 0.0)


def _put_text(out, text, x, y, pixels, colour, align="left") -> tuple:
    """Draw ``text`` with its top at ``y``; ``x`` its left edge, centre or right edge
    (``align``). Returns its box ``(x0, y0, x1, y1)``."""
    mask = text_mask(text, pixels)
    h, w = mask.shape
    x = int(round(x - {"left": 0, "centre": w / 2, "right": w}[align]))
    y = int(round(y))
    _blend(out, mask, x, y, colour)
    return x, y, x + w, y + h


def _stroke(out, points, width: float, colour, box=None) -> None:
    """A polyline through ``points`` (image pixel coordinates, ``(x, y)``, pixel centres at
    ``i + 0.5``) ``width`` pixels wide, antialiased: drawn at :data:`SUPERSAMPLE` times the
    resolution over the box around the points and box-filtered."""
    from PIL import Image, ImageDraw

    pts = np.asarray(points, dtype=np.float64)
    pad = int(np.ceil(width)) + 2
    if box is None:
        box = (int(np.floor(pts[:, 0].min())) - pad, int(np.floor(pts[:, 1].min())) - pad,
               int(np.ceil(pts[:, 0].max())) + pad, int(np.ceil(pts[:, 1].max())) + pad)
    x0, y0, x1, y1 = box
    k = SUPERSAMPLE
    canvas = Image.new("L", ((x1 - x0) * k, (y1 - y0) * k), 0)
    scaled = [((px - x0) * k, (py - y0) * k) for px, py in pts]
    draw = ImageDraw.Draw(canvas)
    wk = max(1, int(round(width * k)))
    draw.line(scaled, fill=255, width=wk, joint="curve")
    r = wk / 2.0
    for px, py in (scaled[0], scaled[-1]):  # round caps
        draw.ellipse((px - r, py - r, px + r, py + r), fill=255)
    mask = np.asarray(canvas, dtype=np.float32).reshape(y1 - y0, k, x1 - x0, k)
    _blend(out, mask.mean(axis=(1, 3)) / 255.0, x0, y0, colour)


def _fill(out, box, colour) -> None:
    x0, y0, x1, y1 = box
    _blend(out, np.ones((y1 - y0, x1 - x0), dtype=np.float32), x0, y0, colour)


# --------------------------------------------------------------------------------------------
# The scalar bar


def ticks(lo: float, hi: float, n: int = 5) -> list:
    """Round values inside ``[lo, hi]`` (matplotlib's MaxNLocator, at most ``n`` + 1)."""
    from matplotlib.ticker import MaxNLocator

    values = MaxNLocator(nbins=n, steps=[1, 2, 2.5, 5, 10]).tick_values(lo, hi)
    eps = 1e-9 * (hi - lo)
    return [float(v) for v in values if lo - eps <= v <= hi + eps]


def tick_text(value: float) -> str:
    text = f"{value:.4g}"
    return "0" if text in ("-0", "0") else text


def _labels(lo: float, hi: float, length: int, text_extent: int) -> list:
    """``(t, text)``: the range's ends and the round ticks between them that keep at least
    one label's extent (``text_extent`` pixels along a bar ``length`` pixels long) away."""
    out = [(0.0, tick_text(lo)), (1.0, tick_text(hi))]
    clear = 1.2 * text_extent / max(length, 1)
    for v in ticks(lo, hi):
        t = (v - lo) / (hi - lo)
        if all(abs(t - u) >= clear for u, _ in out):
            out.append((t, tick_text(v)))
    return sorted(out)


def colorbar_box(shape, field_name: str, scalar_range, position: str = "right") -> tuple:
    """The box ``(x0, y0, x1, y1)`` (pixels, end exclusive) of the colour ramp of
    :func:`colorbar` on an image of ``shape``. A vertical bar has ``t = 1`` at its top, a
    horizontal one ``t = 1`` at its right; pixel ``i`` along the bar shows ``t = (i + 0.5) /
    length``."""
    if position not in POSITIONS:
        raise OptionError(f"unknown colour bar position {position!r}: use one of "
                          f"{', '.join(POSITIONS)}")
    H, W = int(shape[0]), int(shape[1])
    z = sizes(shape)
    px, m, gap = z["font"], z["margin"], z["gap"]
    lo, hi = map(float, scalar_range)
    thick = max(4, int(round(0.035 * min(H, W))))
    label_w = max(text_size(tick_text(v), px)[0] for v in [lo, hi, *ticks(lo, hi)])
    tick_len = max(2, gap // 2 + 1)
    _, text_h = text_size(str(field_name), px)
    if position in ("right", "left"):
        length = max(8, int(round(0.5 * H)))
        y0 = (H - length) // 2 + (text_h + gap) // 2
        x0 = W - m - label_w - gap - tick_len - thick if position == "right" else m
        return x0, y0, x0 + thick, y0 + length
    length = max(8, int(round(0.5 * W)))
    x0 = (W - length) // 2
    y0 = H - m - text_h - gap - tick_len - thick if position == "bottom" else m + text_h + gap
    return x0, y0, x0 + length, y0 + thick


def colorbar(image, transfer, field_name: str, scalar_range, position: str = "right") -> np.ndarray:
    """``image`` with a scalar bar: the colour map of ``transfer`` (a
    :class:`pbvr.TransferFunction`) over ``scalar_range``, the opacity ramp drawn over it (a
    line at ``alpha(t) / max alpha`` across the bar), ``field_name`` above it and the range's
    ends and round ticks beside it. ``position``: right (default), left, top or bottom."""
    out = _checked(image)
    lo, hi = map(float, scalar_range)
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise OptionError(f"a colour bar needs a finite range MIN < MAX, got {scalar_range!r}")
    x0, y0, x1, y1 = colorbar_box(out.shape, field_name, (lo, hi), position)
    z = sizes(out.shape)
    px, gap, lw = z["font"], z["gap"], z["line"]
    vertical = position in ("right", "left")
    length = (y1 - y0) if vertical else (x1 - x0)
    thick = (x1 - x0) if vertical else (y1 - y0)
    tick_len = max(2, gap // 2 + 1)
    name_w, text_h = text_size(str(field_name), px)
    # The box of everything drawn, for the text colour.
    label_w = max(text_size(tick_text(v), px)[0] for v in [lo, hi, *ticks(lo, hi)])
    whole = ((x0, y0 - text_h - gap, x1 + tick_len + gap + label_w, y1) if vertical else
             (x0 - label_w // 2, y0 - text_h - gap, x1 + label_w // 2, y1 + tick_len + gap + text_h))
    ink = contrast_colour(out, whole)
    # The ramp.
    t = (np.arange(length, dtype=np.float64) + 0.5) / length
    rgb = transfer.colour(t).astype(np.float32)
    ramp = np.broadcast_to(rgb[::-1, None, :] if vertical else rgb[None, :, :],
                           (y1 - y0, x1 - x0, 3))
    _paste(out, ramp, x0, y0)
    # Its frame, one line outside the ramp.
    for box in ((x0 - lw, y0 - lw, x1 + lw, y0), (x0 - lw, y1, x1 + lw, y1 + lw),
                (x0 - lw, y0, x0, y1), (x1, y0, x1 + lw, y1)):
        _fill(out, box, ink)
    # The opacity ramp over the colours: a dark line under a light one.
    amax = max(float(transfer.max_opacity), 1e-30)
    ts = np.linspace(0.0, 1.0, max(2, min(length, 256)))
    a = np.clip(transfer.alpha(ts) / amax, 0.0, 1.0)
    inset = lw + 0.5
    if vertical:
        pts = np.stack([x0 + inset + a * (thick - 2 * inset), y1 - ts * length], axis=1)
    else:
        pts = np.stack([x0 + ts * length, y1 - inset - a * (thick - 2 * inset)], axis=1)
    box = (x0, y0, x1, y1)
    _stroke(out, pts, lw + 2, (0.0, 0.0, 0.0), box)
    _stroke(out, pts, lw, (1.0, 1.0, 1.0), box)
    # Ticks and labels.
    extent = text_h if vertical else label_w
    for tt, text in _labels(lo, hi, length, extent):
        if vertical:
            y = y1 - tt * length
            _fill(out, (x1 + lw, int(round(y - lw / 2)), x1 + lw + tick_len,
                        int(round(y - lw / 2)) + lw), ink)
            yy = min(max(y - text_h / 2, y0 - text_h / 2), y1 - text_h / 2)
            _put_text(out, text, x1 + lw + tick_len + gap // 2, yy, px, ink)
        else:
            x = x0 + tt * length
            _fill(out, (int(round(x - lw / 2)), y1 + lw, int(round(x - lw / 2)) + lw,
                        y1 + lw + tick_len), ink)
            _put_text(out, text, x, y1 + lw + tick_len, px, ink, align="centre")
    # The field's name above the bar (kept inside the image).
    name_y = y0 - lw - gap // 2 - text_h
    if vertical:
        nx = min(x0, out.shape[1] - 2 - name_w) if position == "right" else x0
        _put_text(out, str(field_name), max(nx, 0), name_y, px, ink)
    else:
        _put_text(out, str(field_name), (x0 + x1) / 2, name_y, px, ink, align="centre")
    return out


# --------------------------------------------------------------------------------------------
# The orientation triad


def view_basis(camera) -> tuple:
    """``(right, up, forward)`` unit vectors of ``camera`` (VTK's: forward = focal point -
    position, right = forward x view-up, up = right x forward)."""
    f = np.asarray(camera.focal_point, float) - np.asarray(camera.position, float)
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(camera.view_up, float))
    n = np.linalg.norm(r)
    if n < 1e-12:
        raise OptionError("the camera's view-up is parallel to its direction")
    r /= n
    return r, np.cross(r, f), f


def axes(image, camera) -> np.ndarray:
    """``image`` with an orientation triad in its lower-left corner: the world x, y, z axes
    (red, green, blue) as ``camera`` (a :class:`pbvr.Camera`) sees them, labelled, the axes
    pointing away from the viewer drawn first."""
    out = _checked(image)
    H, W = out.shape[:2]
    z = sizes(out.shape)
    px, m, lw = z["font"], z["margin"], z["line"]
    length = max(6.0, 0.08 * min(H, W))
    r, u, f = view_basis(camera)
    label_w, label_h = text_size("X", px)
    cx = m + label_w + length
    cy = H - m - label_h - length
    order = sorted(range(3), key=lambda k: -f[k])  # into the screen first
    for k in order:
        e = np.eye(3)[k]
        dx, dy = float(e @ r), -float(e @ u)
        tip = (cx + length * dx, cy + length * dy)
        if dx * dx + dy * dy > 1e-6:
            _stroke(out, [(cx, cy), tip], lw + 1, AXIS_COLOURS[k])
        n = max(np.hypot(dx, dy), 1e-9)
        lx = tip[0] + (0.6 * label_w + lw) * dx / n if n > 1e-3 else tip[0] + 0.6 * label_w
        ly = tip[1] + (0.6 * label_h + lw) * dy / n if n > 1e-3 else tip[1] - 0.6 * label_h
        _put_text(out, "XYZ"[k], lx, ly - label_h / 2, px, AXIS_COLOURS[k], align="centre")
    return out


# --------------------------------------------------------------------------------------------
# Text


def title(image, text: str) -> np.ndarray:
    """``image`` with ``text`` centred at its top, 1.25 times the label size."""
    out = _checked(image)
    z = sizes(out.shape)
    px = int(round(1.25 * z["font"]))
    w, h = text_size(str(text), px)
    x = out.shape[1] / 2
    ink = contrast_colour(out, (int(x - w / 2), z["margin"], int(x + w / 2), z["margin"] + h))
    _put_text(out, str(text), x, z["margin"], px, ink, align="centre")
    return out


def label(image, text: str, corner: str = "top-left") -> np.ndarray:
    """``image`` with ``text`` in a corner: top-left (default), top-right, bottom-left or
    bottom-right."""
    corners = ("top-left", "top-right", "bottom-left", "bottom-right")
    if corner not in corners:
        raise OptionError(f"unknown corner {corner!r}: use one of {', '.join(corners)}")
    out = _checked(image)
    H, W = out.shape[:2]
    z = sizes(out.shape)
    px, m = z["font"], z["margin"]
    w, h = text_size(str(text), px)
    x = m if corner.endswith("left") else W - m - w
    y = m if corner.startswith("top") else H - m - h
    _put_text(out, str(text), x, y, px, contrast_colour(out, (x, y, x + w, y + h)))
    return out


def annotate(image, *, transfer=None, field_name=None, scalar_range=None, camera=None,
             colorbar_position=None, show_axes=False, title_text=None, time_text=None):
    """``image`` with the annotations asked for: a colour bar at ``colorbar_position`` (needs
    ``transfer``, ``field_name``, ``scalar_range``), the triad (``show_axes``, needs
    ``camera``), a title and a time label (top-left). With none asked for, ``image`` itself
    (unchanged, not copied)."""
    out = image
    if colorbar_position is not None:
        out = colorbar(out, transfer, field_name, scalar_range, colorbar_position)
    if show_axes:
        out = axes(out, camera)
    if title_text:
        out = title(out, title_text)
    if time_text:
        out = label(out, time_text, "top-left")
    return out
