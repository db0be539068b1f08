"""The opacity editor: the transfer function's control points over the field's histogram.

Drawn as an SVG in a unit box: x is the normalised scalar ``t``, y the opacity on a square-root
scale (``alpha = (1 - y)^2``), so that the small opacities volume rendering uses (0.01-0.1)
are not crushed at the bottom. The histogram behind is of the field's values over the scalar
range, log counts. Mouse down near a point picks it (else adds one), moving drags it (the end
points keep their ``t``; a point stays between its neighbours), release commits the new
opacity (which resamples); a double click on an inner point removes it. The geometry lives
here, on the server (the page only sends the pointer's position in the box), so it is tested
without a browser.
"""

from __future__ import annotations

import math

import numpy as np

#: Picking distance, in the unit box.
PICK = 0.06
#: The opacity of a point at the top of the box (the largest the table takes).
ALPHA_MAX = 0.999
BINS = 128
#: The most control points a press adds up to (the editor's own bound: presses come from the
#: page, which may send any number).
MAX_POINTS = 64


def alpha_of(y: float) -> float:
    return min(ALPHA_MAX, max(0.0, (1.0 - y) ** 2))


def y_of(alpha: float) -> float:
    return 1.0 - math.sqrt(max(0.0, min(1.0, alpha)))


def spec(points) -> str:
    """The opacity spec ``T:ALPHA,...`` of ``points``."""
    return ",".join(f"{t:.4g}:{a:.4g}" for t, a in points)


def histogram_path(values: np.ndarray, lo: float, hi: float) -> str:
    """An SVG path (unit box, y down) of the log counts of ``values`` in ``BINS`` bins over
    ``[lo, hi]``."""
    values = np.asarray(values, dtype=np.float64).ravel()
    counts, _ = np.histogram(values, bins=BINS, range=(lo, hi))
    h = np.log1p(counts.astype(np.float64))
    h = h / h.max() if h.max() > 0 else h
    parts = ["M0,1"]
    for i, v in enumerate(h):
        x0, x1 = i / BINS, (i + 1) / BINS
        y = 1.0 - 0.95 * v
        parts.append(f"L{x0:.4f},{y:.4f} L{x1:.4f},{y:.4f}")
    parts.append("L1,1 Z")
    return " ".join(parts)


def _unit(v: float) -> float:
    """``v`` clamped to [0, 1] (NaN: 0)."""
    v = float(v)
    return min(1.0, max(0.0, v)) if v == v else 0.0


class OpacityEditor:
    """The points being edited: ``[[t, alpha], ...]`` sorted by t, first at 0 and last at 1."""

    def __init__(self, points):
        self.points = [[float(t), float(a)] for t, a in points]
        self._drag: int | None = None

    def screen(self) -> list:
        """The points in the box: ``[[x, y], ...]``."""
        return [[t, y_of(a)] for t, a in self.points]

    def _nearest(self, x: float, y: float):
        best, where = PICK, None
        for i, (px, py) in enumerate(self.screen()):
            d = math.hypot(px - x, py - y)
            if d < best:
                best, where = d, i
        return where

    def press(self, x: float, y: float) -> None:
        """Pick the point near ``(x, y)``, or add one there (between its neighbours in t; none
        beyond :data:`MAX_POINTS`). Coordinates outside the box are clamped to it."""
        x, y = _unit(x), _unit(y)
        i = self._nearest(x, y)
        if i is None and len(self.points) >= MAX_POINTS:
            self._drag = None
            return
        if i is None:
            i = next((k for k, (t, _) in enumerate(self.points) if t > x), len(self.points)) \
                if x < 1.0 else len(self.points) - 1
            if 0 < i and self.points[i - 1][0] < x:
                self.points.insert(i, [x, alpha_of(y)])
            else:
                i = None
        self._drag = i

    def move(self, x: float, y: float) -> bool:
        """Drag the picked point to ``(x, y)``; whether anything moved."""
        if self._drag is None:
            return False
        i, n = self._drag, len(self.points)
        if i == 0:
            t = 0.0
        elif i == n - 1:
            t = 1.0
        else:
            eps = 1e-3
            t = min(self.points[i + 1][0] - eps, max(self.points[i - 1][0] + eps, _unit(x)))
        self.points[i] = [t, alpha_of(_unit(y))]
        return True

    def release(self) -> bool:
        """End a drag; whether there was one (the opacity is then to be committed)."""
        dragged, self._drag = self._drag is not None, None
        return dragged

    def remove(self, x: float, y: float) -> bool:
        """Remove the inner point near ``(x, y)``; whether one was removed."""
        i = self._nearest(x, y)
        if i is None or i in (0, len(self.points) - 1):
            return False
        del self.points[i]
        return True
