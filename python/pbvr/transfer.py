"""Transfer functions and the small option parsers of the renderer.

A transfer function maps a scalar ``s`` to a colour ``c(s)`` (RGB in [0, 1]) and an opacity
``alpha(s)`` in [0, 1). ``alpha`` is the opacity of a ray segment of length ``dt``, the *opacity
unit distance* in world units: a segment of length ``l`` has opacity ``1 - (1 - alpha)**(l / dt)``
and the extinction coefficient is ``-ln(1 - alpha) / dt``. That is why ``alpha = 1`` (infinite
extinction) is refused.

Both functions are defined on the normalised scalar ``t = (s - smin) / (smax - smin)``, clamped to
[0, 1]. The renderer core consumes them as two tables sampled uniformly over ``t``:

- ``colour_table``: float32 ``(N, 3)``;
- ``opacity_table``: float32 ``(N,)``;

with entry ``i`` at ``t_i = i / (N - 1)`` (N = 1024 by default) and linear interpolation between
entries. :meth:`TransferFunction.alpha` and :meth:`TransferFunction.colour` evaluate exactly that
interpolation of the tables, so they agree with the core up to rounding.

Opacity is given as piecewise-linear control points ``T:ALPHA,T:ALPHA,...`` on ``t`` (see
:func:`parse_opacity`); colour comes from a built-in colour map or a ParaView preset file (see
:func:`colormap`).
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Optional, Sequence, Tuple, Union

import numpy as np

from .errors import OptionError
from .validation import check_float32_range, parse_size  # noqa: F401 (parse_size: re-exported)

#: Linear opacity ramp from 0 at the minimum to 0.1 at the maximum of the scalar range.
DEFAULT_OPACITY = "0:0,1:0.1"
DEFAULT_COLORMAP = "viridis"
DEFAULT_RESOLUTION = 1024

#: Built-in colour maps; all but ``grayscale`` are sampled from matplotlib at 256 entries.
BUILTIN_COLORMAPS = (
    "viridis",
    "plasma",
    "inferno",
    "magma",
    "cividis",
    "turbo",
    "jet",
    "coolwarm",
    "rainbow",
    "grayscale",
)
_ALIASES = {"gray": "grayscale", "grey": "grayscale"}
_MATPLOTLIB_SAMPLES = 256

#: Opacity a ParaView preset's ``alpha = 1`` is lowered to (pbvr needs ``alpha < 1``).
PRESET_MAX_ALPHA = 0.999

# The largest float32 below 1: a float64 alpha just under 1 must not round up to 1 in a table.
_ALPHA_CEIL32 = np.nextafter(np.float32(1.0), np.float32(0.0))

_OPACITY_FORM = "expected T:ALPHA,T:ALPHA,... e.g. 0:0,1:0.1"
_FLOAT = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?")
_PRESET_NAME = re.compile(r"(.*?\.json):(.*)", re.IGNORECASE | re.DOTALL)


def _parse_float(text: str) -> Optional[float]:
    """A finite decimal float (no nan/inf, hex or underscores), or None."""
    text = text.strip()
    if not _FLOAT.fullmatch(text):
        return None
    value = float(text)
    return value if math.isfinite(value) else None


# --------------------------------------------------------------------------------------------
# Opacity


def _opacity_error(shown: str, why: str) -> OptionError:
    return OptionError(f"bad opacity spec {shown}: {why}; {_OPACITY_FORM}")


def _check_opacity_points(points, shown: str) -> list:
    """Validate ``(t, alpha)`` pairs by the rules of :func:`parse_opacity`; return float tuples."""
    try:
        pairs = [tuple(p) for p in points]
    except TypeError:
        raise _opacity_error(shown, "control points must be (t, alpha) pairs") from None
    if not pairs:
        raise _opacity_error(shown, "at least one control point is needed")
    out = []
    for k, pair in enumerate(pairs, start=1):
        if len(pair) != 2 or not all(
            isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
            for v in pair
        ):
            raise _opacity_error(shown, f"control point {k} is not a (t, alpha) pair of numbers")
        t, a = float(pair[0]), float(pair[1])
        if not (math.isfinite(t) and math.isfinite(a)):
            raise _opacity_error(shown, f"control point {k} is not finite")
        if not 0.0 <= t <= 1.0:
            raise _opacity_error(shown, f"t = {t:g} is outside [0, 1]")
        if a >= 1.0:
            raise _opacity_error(
                shown,
                f"alpha = {a:g} at t = {t:g} must be < 1 (e.g. 0.999); alpha = 1 is infinite "
                "extinction",
            )
        if a < 0.0:
            raise _opacity_error(shown, f"alpha = {a:g} at t = {t:g} is negative; use [0, 1)")
        if out and t <= out[-1][0]:
            raise _opacity_error(
                shown, f"t values must be strictly increasing ({out[-1][0]:g} then {t:g})"
            )
        out.append((t, a))
    return out


def parse_opacity(spec: str) -> list[tuple[float, float]]:
    """Parse ``"T:ALPHA,T:ALPHA,..."`` into piecewise-linear opacity control points.

    ``T`` is the normalised scalar in [0, 1], strictly increasing from point to point; ``ALPHA``
    the opacity per opacity unit distance, in [0, 1). Both are decimal floats; whitespace around
    them is ignored. Before the first and after the last point ``alpha`` is held constant, so a
    single point gives a constant opacity. Example: ``"0:0,0.6:0.05,1:0.4"``.
    """
    if not isinstance(spec, str):
        raise _opacity_error(repr(spec), "the spec must be a string")
    shown = repr(spec)
    if not spec.strip():
        raise _opacity_error(shown, "at least one control point is needed")
    points = []
    for k, item in enumerate(spec.split(","), start=1):
        if not item.strip():
            raise _opacity_error(shown, f"control point {k} is empty")
        parts = item.split(":")
        if len(parts) != 2:
            raise _opacity_error(shown, f"control point {k} ({item.strip()!r}) is not T:ALPHA")
        t, a = _parse_float(parts[0]), _parse_float(parts[1])
        if t is None or a is None:
            raise _opacity_error(
                shown, f"control point {k} ({item.strip()!r}) does not hold two finite numbers"
            )
        points.append((t, a))
    return _check_opacity_points(points, shown)


# --------------------------------------------------------------------------------------------
# Colour maps


def _unknown_colormap(name: str) -> OptionError:
    names = ", ".join(BUILTIN_COLORMAPS + tuple(_ALIASES))
    return OptionError(
        f"unknown colour map {name!r}; built-in names: {names}; "
        "a ParaView colour-map preset (.json file, optionally FILE.json:NAME) is also accepted"
    )


#: matplotlib's samples of the built-in maps (all but grayscale, in BUILTIN_COLORMAPS
#: order), ``(maps, _MATPLOTLIB_SAMPLES, 3)`` float64, written from matplotlib 3.11
#: (``cmap(np.linspace(0, 1, 256))[:, :3]``; tests/test_colormap_tables.py compares them with
#: the installed matplotlib): reading them takes 5 ms, importing matplotlib about 90 ms of a
#: one-shot ``pbvr render``.
_TABLES = Path(__file__).parent / "data" / "colormaps.npy"


def _builtin_colormap(name: str) -> list:
    if name == "grayscale":
        return [(0.0, 0.0, 0.0, 0.0), (1.0, 1.0, 1.0, 1.0)]
    t = np.linspace(0.0, 1.0, _MATPLOTLIB_SAMPLES)
    try:
        rgb = np.load(_TABLES)[BUILTIN_COLORMAPS.index(name)]
    except (OSError, ValueError, IndexError):
        import matplotlib

        rgb = np.asarray(matplotlib.colormaps[name](t), dtype=np.float64)[:, :3]
    return [(float(ti), float(r), float(g), float(b)) for ti, (r, g, b) in zip(t, rgb)]


def _preset_numbers(preset: dict, key: str, where: str) -> np.ndarray:
    """The flat ``key`` array of a preset as ``(n, 4)`` float64 rows."""
    raw = preset[key]
    if (
        not isinstance(raw, list)
        or not raw
        or len(raw) % 4
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in raw)
    ):
        raise OptionError(f"{where}: {key!r} must be a non-empty list of numbers, 4 per point")
    rows = np.asarray(raw, dtype=np.float64).reshape(-1, 4)
    if not np.all(np.isfinite(rows)):
        raise OptionError(f"{where}: {key!r} holds non-finite numbers")
    return rows


def _normalise_x(x: np.ndarray, log_scale: bool, key: str, where: str) -> np.ndarray:
    """Map control-point positions from their own min..max to [0, 1], as ParaView does when it
    applies a preset to a data range (in log10 space when the preset says ``UseLogScale``)."""
    if log_scale and np.all(x > 0):
        x = np.log10(x)
    lo, hi = float(x.min()), float(x.max())
    if len(x) == 1:
        return np.zeros(1)
    if not hi > lo:
        raise OptionError(f"{where}: the x values of {key!r} are all equal")
    return np.clip((x - lo) / (hi - lo), 0.0, 1.0)


def _read_preset(path: str, name: Optional[str]) -> Tuple[list, Optional[list]]:
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except OSError as exc:
        raise OptionError(
            f"cannot read colour-map preset {path!r}: {exc.strerror or exc}"
        ) from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise OptionError(f"colour-map preset {path!r} is not valid JSON: {exc}") from None
    except RecursionError:
        raise OptionError(f"colour-map preset {path!r} is not a preset (its JSON nests too "
                          f"deep)") from None

    presets = doc if isinstance(doc, list) else [doc]
    if not presets or not all(isinstance(p, dict) for p in presets):
        raise OptionError(
            f"colour-map preset {path!r} must hold a preset object or a non-empty list of them"
        )
    if name:
        found = [p for p in presets if p.get("Name") == name]
        if not found:
            found = [p for p in presets if str(p.get("Name", "")).lower() == name.lower()]
        if not found:
            names = [str(p["Name"]) for p in presets if "Name" in p]
            listed = ", ".join(repr(n) for n in names[:10]) + (", ..." if len(names) > 10 else "")
            raise OptionError(
                f"colour-map preset {path!r} has no preset named {name!r} "
                f"(presets: {listed or 'none named'})"
            )
        preset = found[0]
    else:
        preset = presets[0]

    label = preset.get("Name")
    where = f"colour-map preset {path!r}" + (f" ({label!r})" if label else "")
    if "RGBPoints" not in preset:
        extra = " (indexed colour presets are not supported)" if "IndexedColors" in preset else ""
        raise OptionError(f"{where} has no 'RGBPoints'{extra}")
    log_scale = bool(preset.get("UseLogScale", False))

    rows = _preset_numbers(preset, "RGBPoints", where)
    rows = rows[np.argsort(rows[:, 0], kind="stable")]
    rgb = rows[:, 1:]
    if np.any(rgb < -1e-6) or np.any(rgb > 1 + 1e-6):
        raise OptionError(f"{where}: 'RGBPoints' colours must lie in [0, 1]")
    rgb = np.clip(rgb, 0.0, 1.0)
    x = _normalise_x(rows[:, 0], log_scale, "RGBPoints", where)
    if len(x) == 1:
        x, rgb = np.array([0.0, 1.0]), np.repeat(rgb, 2, axis=0)
    colour = [(float(t), float(r), float(g), float(b)) for t, (r, g, b) in zip(x, rgb)]

    opacity = None
    if "Points" in preset:
        rows = _preset_numbers(preset, "Points", where)
        rows = rows[np.argsort(rows[:, 0], kind="stable")]
        alpha = rows[:, 1]
        if np.any(alpha < 0.0) or np.any(alpha > 1.0):
            raise OptionError(f"{where}: 'Points' opacities must lie in [0, 1]")
        alpha = np.minimum(alpha, PRESET_MAX_ALPHA)
        x = _normalise_x(rows[:, 0], log_scale, "Points", where)
        opacity = [(float(t), float(a)) for t, a in zip(x, alpha)]
    return colour, opacity


def colormap(name_or_path: str) -> Tuple[list, Optional[list]]:
    """Load a colour map: ``(colour_points, opacity_points or None)``.

    ``colour_points`` is a list of ``(t, r, g, b)`` with ``t`` non-decreasing from 0 to 1 (a
    repeated ``t`` is a step); colours are linearly interpolated in RGB between points.
    ``opacity_points`` is a list of ``(t, alpha)`` or None.

    ``name_or_path`` is one of :data:`BUILTIN_COLORMAPS` (case-insensitive; ``gray`` and ``grey``
    are aliases of ``grayscale``, which runs from black to white; the others are matplotlib's
    maps sampled at 256 entries), or the path of a ParaView colour-map preset JSON file, ``FILE``
    or ``FILE.json:NAME``. The file holds one preset object or a list of them; the preset whose
    ``"Name"`` is ``NAME`` is used (an exact match, else a case-insensitive one), or the first one
    without ``NAME``. Of a preset:

    - ``"RGBPoints"`` ``[x, r, g, b, ...]`` gives the colours. ``x`` may be in data or normalised
      units: as ParaView does when it applies a preset to a data range, the points are sorted by
      ``x`` and ``x`` is rescaled to [0, 1] from its own min..max (in log10 space when
      ``"UseLogScale"`` is true and every ``x`` is positive). A single point is a constant colour.
    - ``"Points"`` ``[x, alpha, midpoint, sharpness, ...]``, if present, gives the opacity, with
      ``x`` rescaled from its own min..max likewise. Only ``x`` and ``alpha`` are used: midpoint
      and sharpness are ignored, so opacity is piecewise linear between the points. ParaView's
      ``alpha = 1`` is lowered to :data:`PRESET_MAX_ALPHA`, since pbvr needs ``alpha < 1``.
    - ``"ColorSpace"`` is ignored: colours are always interpolated in RGB, so presets made for
      Diverging, Lab or HSV interpolation look slightly different between their points.
    - ``"NanColor"``, ``"IndexedColors"``, ``"Annotations"`` and other members are not used;
      indexed (categorical) presets without ``"RGBPoints"`` are refused.
    """
    if not isinstance(name_or_path, str) or not name_or_path.strip():
        raise _unknown_colormap(str(name_or_path))
    key = name_or_path.strip().lower()
    key = _ALIASES.get(key, key)
    if key in BUILTIN_COLORMAPS:
        return _builtin_colormap(key), None

    path, name = name_or_path, None
    if not os.path.isfile(path):
        match = _PRESET_NAME.fullmatch(name_or_path)
        if match:
            path, name = match.group(1), match.group(2).strip() or None
    looks_like_path = (
        os.path.isfile(path)
        or path.lower().endswith(".json")
        or "/" in path
        or os.sep in path
    )
    if not looks_like_path:
        raise _unknown_colormap(name_or_path)
    return _read_preset(path, name)


def _check_colour_points(points, shown: str) -> list:
    try:
        rows = np.asarray([tuple(p) for p in points], dtype=np.float64)
    except (TypeError, ValueError):
        rows = None
    if rows is None or rows.ndim != 2 or rows.shape[1] != 4 or len(rows) == 0:
        raise OptionError(f"bad colour points {shown}: expected a list of (t, r, g, b)")
    if not np.all(np.isfinite(rows)):
        raise OptionError(f"bad colour points {shown}: values must be finite")
    t, rgb = rows[:, 0], rows[:, 1:]
    if np.any(t < 0) or np.any(t > 1) or np.any(np.diff(t) < 0):
        raise OptionError(f"bad colour points {shown}: t must be non-decreasing within [0, 1]")
    if np.any(rgb < 0) or np.any(rgb > 1):
        raise OptionError(f"bad colour points {shown}: r, g, b must lie in [0, 1]")
    return [tuple(float(v) for v in row) for row in rows]


_load_colormap = colormap


# --------------------------------------------------------------------------------------------
# Transfer function


def _grid(n: int) -> np.ndarray:
    return np.arange(n, dtype=np.float64) / (n - 1)


def _lookup(table: np.ndarray, t) -> np.ndarray:
    """Linear interpolation of a uniform table over [0, 1], ``t`` clamped; NaN stays NaN."""
    t = np.asarray(t, dtype=np.float64)
    nan = np.isnan(t)
    n = table.shape[0]
    x = np.clip(np.where(nan, 0.0, t), 0.0, 1.0) * (n - 1)
    i = np.minimum(np.floor(x).astype(np.intp), n - 2)
    f = x - i
    tab = table.astype(np.float64)
    if tab.ndim == 2:
        f = f[..., None]
        nan = nan[..., None]
    out = tab[i] * (1.0 - f) + tab[i + 1] * f
    return np.where(nan, np.nan, out)


class TransferFunction:
    """Colour and opacity over the normalised scalar, as the tables the renderer core consumes.

    ``colormap``: a built-in name or ParaView preset path (see :func:`colormap`), or a list of
    ``(t, r, g, b)`` points. ``opacity``: a spec string (see :func:`parse_opacity`), a list of
    ``(t, alpha)`` points, or None for the default: the preset's opacity if the ParaView preset
    has ``"Points"``, else :data:`DEFAULT_OPACITY`. An explicit opacity always wins over the
    preset's. ``resolution``: the number N of table entries, at ``t_i = i / (N - 1)``.

    The tables hold the piecewise-linear control-point functions sampled at ``t_i`` (exact at
    the entries; a control point between two entries is smoothed over that one interval).
    Opacities that would round to 1 in float32 are stored as the largest float32 below 1.
    """

    def __init__(
        self,
        colormap: Union[str, Sequence] = DEFAULT_COLORMAP,
        opacity: Union[str, Sequence, None] = None,
        resolution: int = DEFAULT_RESOLUTION,
    ):
        if (
            not isinstance(resolution, (int, np.integer))
            or isinstance(resolution, bool)
            or not 2 <= resolution <= 1 << 20
        ):
            raise OptionError(
                f"bad transfer-function resolution {resolution!r}: use an integer in 2..{1 << 20}"
            )
        resolution = int(resolution)

        preset_opacity = None
        if isinstance(colormap, str):
            colour_points, preset_opacity = _load_colormap(colormap)
            self.colormap_name: Optional[str] = colormap
        else:
            colour_points = _check_colour_points(colormap, repr(colormap))
            self.colormap_name = None

        if opacity is None:
            opacity_points = preset_opacity or parse_opacity(DEFAULT_OPACITY)
        elif isinstance(opacity, str):
            opacity_points = parse_opacity(opacity)
        else:
            opacity_points = _check_opacity_points(opacity, repr(opacity))

        self.colour_points = colour_points
        self.opacity_points = opacity_points
        grid = _grid(resolution)
        cp = np.asarray(colour_points, dtype=np.float64)
        colour = np.stack([np.interp(grid, cp[:, 0], cp[:, k]) for k in (1, 2, 3)], axis=1)
        op = np.asarray(opacity_points, dtype=np.float64)
        alpha = np.interp(grid, op[:, 0], op[:, 1])
        self._set_tables(colour, alpha)

    def _set_tables(self, colour: np.ndarray, alpha: np.ndarray) -> None:
        self.colour_table = np.ascontiguousarray(np.clip(colour, 0.0, 1.0), dtype=np.float32)
        self.opacity_table = np.ascontiguousarray(
            np.minimum(alpha.astype(np.float32), _ALPHA_CEIL32), dtype=np.float32
        )

    def core_density(self, scalar_range, sigma: float, unit_distance: float) -> dict:
        """The density of this opacity as the core takes it (docs/CONVENTIONS.md item 2):
        the opacity table over ``scalar_range``, particle size sigma, unit distance dt."""
        return {"opacity": self.opacity_table, "range": tuple(map(float, scalar_range)),
                "sigma": float(sigma), "unit_distance": float(unit_distance)}

    @classmethod
    def from_tables(cls, colour_table, opacity_table) -> "TransferFunction":
        """A transfer function given directly by its tables: ``colour_table`` ``(N, 3)`` with
        values in [0, 1] and ``opacity_table`` ``(N,)`` with values in [0, 1), N >= 2, entry ``i``
        at ``t_i = i / (N - 1)``. The control points are the table entries themselves."""
        try:
            colour = np.array(colour_table, dtype=np.float64)
            alpha = np.array(opacity_table, dtype=np.float64)
        except (TypeError, ValueError):
            raise OptionError("transfer-function tables must be numeric arrays") from None
        if colour.ndim != 2 or colour.shape[1] != 3 or colour.shape[0] < 2:
            raise OptionError(
                f"colour table must have shape (N, 3) with N >= 2, got {colour.shape}"
            )
        if alpha.shape != (colour.shape[0],):
            raise OptionError(
                f"opacity table must have shape ({colour.shape[0]},) to match the colour table, "
                f"got {alpha.shape}"
            )
        if not (np.all(np.isfinite(colour)) and np.all(np.isfinite(alpha))):
            raise OptionError("transfer-function tables hold NaN or Inf values")
        if np.any(colour < 0) or np.any(colour > 1):
            raise OptionError("colour table values must lie in [0, 1]")
        if np.any(alpha < 0) or np.any(alpha >= 1):
            raise OptionError("opacity table values must lie in [0, 1); use < 1, e.g. 0.999")
        self = cls.__new__(cls)
        self.colormap_name = None
        grid = _grid(colour.shape[0])
        self.colour_points = [(float(t), *map(float, c)) for t, c in zip(grid, colour)]
        self.opacity_points = [(float(t), float(a)) for t, a in zip(grid, alpha)]
        self._set_tables(colour, alpha)
        return self

    @property
    def resolution(self) -> int:
        """The number N of table entries."""
        return int(self.opacity_table.shape[0])

    @property
    def max_opacity(self) -> float:
        """The largest opacity in the table (the largest ``alpha(t)``)."""
        return float(self.opacity_table.max())

    def alpha(self, t):
        """Opacity at normalised scalars ``t`` (any shape; clamped to [0, 1]), float64, by linear
        interpolation of :attr:`opacity_table`."""
        return _lookup(self.opacity_table, t)[()]

    def colour(self, t):
        """RGB at normalised scalars ``t``: shape ``t.shape + (3,)``, float64, by linear
        interpolation of :attr:`colour_table`."""
        return _lookup(self.colour_table, t)

    def __repr__(self) -> str:
        source = self.colormap_name if self.colormap_name is not None else "tables"
        return (
            f"TransferFunction(colormap={source!r}, resolution={self.resolution}, "
            f"max_opacity={self.max_opacity:.4g})"
        )


# --------------------------------------------------------------------------------------------
# Other option parsers


def parse_range(spec: str) -> tuple[float, float]:
    """Parse ``"MIN:MAX"`` (e.g. ``0:1``, ``-1.5:2e3``) into finite floats with MIN < MAX."""
    shown = repr(spec)
    form = "expected MIN:MAX with finite numbers and MIN < MAX, e.g. 0:1 or -1.5:2e3"
    if not isinstance(spec, str):
        raise OptionError(f"bad range {shown}: {form}")
    parts = spec.split(":")
    if len(parts) != 2:
        raise OptionError(f"bad range {shown}: {form}")
    lo, hi = _parse_float(parts[0]), _parse_float(parts[1])
    if lo is None or hi is None or not lo < hi:
        raise OptionError(f"bad range {shown}: {form}")
    check_float32_range(lo, hi, f"range {shown}")
    return lo, hi


def parse_rgb(spec: str) -> tuple[float, float, float]:
    """Parse ``"R,G,B"`` (e.g. ``1,1,1``) into floats, each in [0, 1]."""
    form = "expected R,G,B with each a number in [0, 1], e.g. 1,1,1"
    if not isinstance(spec, str):
        raise OptionError(f"bad colour {spec!r}: {form}")
    values = [_parse_float(p) for p in spec.split(",")]
    if len(values) != 3 or any(v is None or not 0.0 <= v <= 1.0 for v in values):
        raise OptionError(f"bad colour {spec!r}: {form}")
    return values[0], values[1], values[2]
