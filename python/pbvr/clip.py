"""Clipping: the convex region, an intersection of half-spaces, that the volume is kept in
(docs/CONVENTIONS.md item 21).

    clip = pbvr.Clip(planes=[((0.5, 0, 0), (1, 0, 0))])      # keep x >= 0.5
    clip = pbvr.Clip(box=((0, 0, 0), (1, 2, 1)))             # keep the inside of a box
    particles = pbvr.sample(mesh, "density", tf, clip=clip)

A plane ``(p, n)`` keeps the points ``x`` with ``(x - p) . n >= 0``: **its normal points into
the kept half-space**. A box ``[x0, x1] x [y0, y1] x [z0, z1]`` is the six planes keeping its
inside. Sampling drops the particles outside the region (an exact sample of the clipped
volume for ``poisson``: the Poisson process of ``rho`` restricted to the region is that of
``rho 1_region``), the reference renderer integrates inside it only.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np

from .errors import OptionError

#: The most planes a region holds (a box is six; the samplers' limit).
MAX_PLANES = 16


def _vector(values, what: str) -> tuple:
    try:
        v = tuple(float(x) for x in values)
    except (TypeError, ValueError):
        raise OptionError(f"{what} must be three numbers, got {values!r}") from None
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise OptionError(f"{what} must be three finite numbers, got {values!r}")
    return v


class Clip:
    """A clip region: ``planes`` a list of ``(point, normal)`` pairs (the normal of any
    non-zero length, pointing into the kept side) and ``box`` an optional
    ``((xmin, ymin, zmin), (xmax, ymax, zmax))``. :attr:`planes` lists every plane, the box's
    six last, as ``(point, unit normal)`` tuples."""

    def __init__(self, planes=(), box=None):
        out = []
        for k, plane in enumerate(planes or ()):
            try:
                point, normal = plane
            except (TypeError, ValueError):
                raise OptionError(f"clip plane {k}: expected (point, normal), got {plane!r}") from None
            p, n = _vector(point, f"clip plane {k}: the point"), _vector(normal, f"clip plane {k}: the normal")
            length = math.sqrt(sum(c * c for c in n))
            if not length > 0:
                raise OptionError(f"clip plane {k}: the normal must not be zero")
            out.append((p, tuple(c / length for c in n)))
        self.box = None
        if box is not None:
            try:
                lo, hi = box
            except (TypeError, ValueError):
                raise OptionError(f"a clip box is (min corner, max corner), got {box!r}") from None
            lo, hi = _vector(lo, "the clip box's min corner"), _vector(hi, "the clip box's max corner")
            for axis, a, b in zip("xyz", lo, hi):
                if not a <= b:
                    raise OptionError(f"the clip box's {axis} range {a:g}:{b:g} is empty (min > max)")
            self.box = (lo, hi)
            for k in range(3):
                e = [0.0, 0.0, 0.0]
                e[k] = 1.0
                out.append((lo, tuple(e)))
                e[k] = -1.0
                out.append((hi, tuple(e)))
        if len(out) > MAX_PLANES:
            raise OptionError(f"a clip region of {len(out)} planes; at most {MAX_PLANES} (a box "
                              f"counts six)")
        self.planes = out

    # --- parsing (the command line's forms) --------------------------------------------

    @staticmethod
    def parse_plane(text: str) -> tuple:
        """``"PX,PY,PZ,NX,NY,NZ"`` -> ``((px, py, pz), (nx, ny, nz))``: a point of the plane
        and its normal, which points into the kept half-space."""
        parts = str(text).split(",")
        try:
            v = [float(x) for x in parts]
        except ValueError:
            v = []
        if len(v) != 6 or not all(math.isfinite(x) for x in v):
            raise OptionError(f"clip plane {text!r}: expected PX,PY,PZ,NX,NY,NZ (six numbers: a "
                              f"point and the normal pointing into the kept side)")
        if not any(v[3:]):
            raise OptionError(f"clip plane {text!r}: the normal must not be zero")
        return tuple(v[:3]), tuple(v[3:])

    @staticmethod
    def parse_box(text: str) -> tuple:
        """``"XMIN:XMAX,YMIN:YMAX,ZMIN:ZMAX"`` -> ``((xmin, ymin, zmin), (xmax, ymax, zmax))``."""
        axes = str(text).split(",")
        lo, hi = [], []
        for a in axes:
            ends = a.split(":")
            try:
                x, y = (float(ends[0]), float(ends[1])) if len(ends) == 2 else (math.nan, math.nan)
            except ValueError:
                x = y = math.nan
            lo.append(x)
            hi.append(y)
        if len(axes) != 3 or not all(math.isfinite(v) for v in lo + hi):
            raise OptionError(f"clip box {text!r}: expected XMIN:XMAX,YMIN:YMAX,ZMIN:ZMAX")
        for axis, a, b in zip("xyz", lo, hi):
            if not a <= b:
                raise OptionError(f"clip box {text!r}: the {axis} range {a:g}:{b:g} is empty "
                                  f"(min > max)")
        return tuple(lo), tuple(hi)

    @classmethod
    def from_text(cls, planes=(), box: str | None = None) -> "Clip | None":
        """The region of ``--clip-plane`` texts and a ``--clip-box`` text; None if neither."""
        planes = [cls.parse_plane(t) for t in planes or ()]
        if not planes and box is None:
            return None
        return cls(planes, None if box is None else cls.parse_box(box))

    # --- what the parts use ------------------------------------------------------------

    def contains(self, points) -> np.ndarray:
        """Whether each of ``points`` ((n, 3) or (3,)) is kept: on the kept side of every plane,
        the boundary included (float64, as the samplers test)."""
        x = np.asarray(points, dtype=np.float64)
        keep = np.ones(x.shape[:-1], dtype=bool)
        for p, n in self.planes:
            keep &= (x - np.asarray(p)) @ np.asarray(n) >= 0.0
        return keep

    def core_planes(self) -> list:
        """The planes as the core's sampling takes them: a list of (point, normal) tuples."""
        return [(tuple(p), tuple(n)) for p, n in self.planes]

    def to_options(self) -> list:
        """The planes as a set's options record them: ``[[px, py, pz, nx, ny, nz], ...]``."""
        return [list(p) + list(n) for p, n in self.planes]

    @classmethod
    def from_options(cls, rows) -> "Clip | None":
        """The region of :meth:`to_options` rows (None for none)."""
        if not rows:
            return None
        return cls([(r[:3], r[3:]) for r in rows])

    def digest(self) -> str:
        """A short hex digest of the planes (their float64 bits, in order): equal regions
        given equally have equal digests."""
        h = hashlib.blake2b(digest_size=8, person=b"pbvr-clip")
        h.update(np.asarray(self.to_options(), dtype="<f8").tobytes())
        return h.hexdigest()

    def __eq__(self, other) -> bool:
        return isinstance(other, Clip) and self.planes == other.planes

    def __repr__(self) -> str:
        return f"Clip(planes={self.planes!r})"


def check_clip(clip) -> "Clip | None":
    """``clip`` as a :class:`Clip` (None stays None; an empty one becomes None)."""
    if clip is None:
        return None
    if not isinstance(clip, Clip):
        raise OptionError(f"clip must be a pbvr.Clip, got {type(clip).__name__}")
    return clip if clip.planes else None


__all__ = ["Clip", "MAX_PLANES", "check_clip"]
