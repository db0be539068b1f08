"""Validation: the checks of the values a user gives (numbers, ranges, sizes, counts), the
lowest layer of the package above the errors. Each raises :class:`pbvr.OptionError` naming
the value and what it must be."""

from __future__ import annotations

import re

import numpy as np

from .errors import OptionError

_SIZE = re.compile(r"\s*(\d+)\s*[xX]\s*(\d+)\s*")
#: The largest image side.
_MAX_SIZE = 16384

#: The largest magnitude of a float32: particles hold their scalars in float32.
F32_MAX = float(np.finfo(np.float32).max)


def check_range(scalar_range, what: str = "range") -> tuple:
    try:
        lo, hi = map(float, scalar_range)
    except (TypeError, ValueError):
        raise OptionError(f"bad {what} {scalar_range!r}: need two numbers MIN < MAX") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
        raise OptionError(f"bad {what} {lo:g}:{hi:g}: need finite MIN < MAX")
    check_float32_range(lo, hi, what)
    return lo, hi


def check_float32_range(lo: float, hi: float, what: str = "range") -> None:
    """A scalar range the particles' float32 scalars can resolve: both ends within float32 and
    apart once rounded to it (beyond, the colours and the density would be those of infinite
    or merged values)."""
    if not (abs(lo) <= F32_MAX and abs(hi) <= F32_MAX):
        raise OptionError(f"{what} {lo:g}:{hi:g} is beyond float32 (|x| <= {F32_MAX:.3g}), in "
                          f"which particles hold their scalars: rescale the field")
    lo32, hi32 = float(np.float32(lo)), float(np.float32(hi))
    if not lo32 < hi32:
        raise OptionError(f"{what} {lo:.17g}:{hi:.17g} is narrower than float32 resolves "
                          f"(particles hold their scalars in float32): rescale the field")
    if hi32 - lo32 > F32_MAX:
        raise OptionError(f"{what} {lo:g}:{hi:g} is wider than float32 holds (particles hold "
                          f"their scalars in float32): rescale the field")


def check_integer(value, what: str, lo: int, hi: int) -> int:
    """``value`` as an int in ``lo..hi`` (an integral number; a bool, a string, a fraction or a
    value out of range is an :class:`OptionError` naming ``what``)."""
    ok = not isinstance(value, (bool, str, bytes))
    if ok and not isinstance(value, (int, np.integer)):
        try:
            ok = float(value).is_integer()
        except (TypeError, ValueError, OverflowError):
            ok = False
    if not ok or not lo <= int(value) <= hi:
        raise OptionError(f"{what} must be an integer in {lo}..{hi}, got {value!r}")
    return int(value)


def check_threads(threads) -> int:
    """A thread count: 0 (all cores) to 4096."""
    return check_integer(threads, "threads (0: all cores)", 0, 4096)


def check_size(size) -> tuple:
    """``(width, height)`` of an image size: a pair of integers, or a ``"WxH"`` string."""
    if isinstance(size, str):
        return parse_size(size)
    try:
        width, height = (int(size[0]), int(size[1]))
    except (TypeError, ValueError, IndexError):
        raise OptionError(f"image size must be (width, height), got {size!r}") from None
    if not (1 <= width <= 16384 and 1 <= height <= 16384):
        raise OptionError(f"image size {width}x{height} is outside 1..16384")
    return width, height


def parse_size(spec: str) -> tuple[int, int]:
    """Parse ``"WxH"`` (e.g. ``512x512``) into integers, each in 1..16384."""
    form = f"expected WxH with integers in 1..{_MAX_SIZE}, e.g. 512x512"
    match = _SIZE.fullmatch(spec) if isinstance(spec, str) else None
    if not match:
        raise OptionError(f"bad size {spec!r}: {form}")
    w, h = int(match.group(1)), int(match.group(2))
    if not (1 <= w <= _MAX_SIZE and 1 <= h <= _MAX_SIZE):
        raise OptionError(f"bad size {spec!r}: {form}")
    return w, h
