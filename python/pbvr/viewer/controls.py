"""The page's controls, checked on the server.

Everything the page holds is state the browser can write, whatever the page's widgets allow:
a value is taken only if it has its control's type and lies in the server's own list or range
(:class:`Choices`, made once from the mesh and the launch options; the lists the page shows are
copies, never read back). A choice names an entry of a server list (a field, a colour map, a
sampler), never a path; texts are parsed by the same parsers as the command line, with a
length bound; numbers must be finite and in range. A refused value is an
:class:`ControlError` naming the control; the scene the server holds stays as it was.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..defaults import MAX_REPETITIONS, PROJECTIONS, SAMPLERS
from ..errors import OptionError

#: The longest text a control takes (an opacity of some hundred points, a few clip planes).
MAX_TEXT = 2000
#: Isosurfaces and clip planes the page may ask for.
MAX_ITEMS = 16
#: The choice of the colour field that means "colour by the field itself".
NO_COLOUR_FIELD = "(the field)"
#: Seeds: any 64-bit value (a negative one is its two's complement, as pbvr.sample takes it).
SEED_RANGE = (-(2**63), 2**64 - 1)


class ControlError(OptionError):
    """A control's value refused; ``key`` names the control, ``restore`` whether the page's
    value is to be put back (a value no widget of its kind gives: a choice outside the list, a
    wrong type), rather than left for the user to correct."""

    def __init__(self, key: str, message: str, restore: bool):
        super().__init__(message)
        self.key, self.restore = key, restore


@dataclass(frozen=True)
class Choices:
    """What the page may choose among: held by the server."""
    fields: tuple
    colormaps: tuple
    colour_fields: tuple
    time_steps: int
    samplers: tuple = SAMPLERS
    projections: tuple = PROJECTIONS


def choice(key: str, value, allowed) -> str:
    if not isinstance(value, str) or value not in allowed:
        shown = repr(value) if isinstance(value, str) and len(value) <= 80 else type(value).__name__
        raise ControlError(key, f"{key}: {shown} is not one of the choices", restore=True)
    return value


def text(key: str, value) -> str:
    """A text control's value: a string of at most :data:`MAX_TEXT` characters (a number, as
    the state holds it before the user types, is its text)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = f"{value:g}" if isinstance(value, float) else str(value)
    if value is None:
        value = ""
    if not isinstance(value, str):
        raise ControlError(key, f"{key}: expected text, got {type(value).__name__}", restore=True)
    if len(value) > MAX_TEXT:
        raise ControlError(key, f"{key}: more than {MAX_TEXT} characters", restore=True)
    return value.strip()


def integer(key: str, value, lo: int, hi: int, restore: bool = False) -> int:
    t = text(key, value)
    try:
        n = int(t, 10)
    except ValueError:
        raise ControlError(key, f"{key}: {t[:40]!r} is not an integer", restore) from None
    if not lo <= n <= hi:
        raise ControlError(key, f"{key} must be in {lo}..{hi}, got {t[:40]}", restore)
    return n


def number(key: str, value, lo: float, hi: float, restore: bool = False,
           open_low: bool = False) -> float:
    """A finite number in ``[lo, hi]`` (``(lo, hi]`` with ``open_low``)."""
    t = text(key, value)
    try:
        x = float(t)
    except ValueError:
        raise ControlError(key, f"{key}: {t[:40]!r} is not a number", restore) from None
    if not (math.isfinite(x) and (x > lo if open_low else x >= lo) and x <= hi):
        raise ControlError(key, f"{key} must be a finite number in {'(' if open_low else '['}"
                                f"{lo:g}, {hi:g}], got {t[:40]}", restore)
    return x


def optional_positive(key: str, value) -> float | None:
    """A positive finite number, or None for an empty field."""
    if value in (None, ""):
        return None
    return number(key, value, 0.0, math.inf, open_low=True)


def flag(key: str, value) -> bool:
    if not isinstance(value, bool):
        raise ControlError(key, f"{key}: expected true or false, got {type(value).__name__}",
                           restore=True)
    return value


def items(key: str, value) -> list:
    """The non-empty ``;``-separated items of a text control (at most :data:`MAX_ITEMS`)."""
    parts = [t.strip() for t in text(key, value).split(";") if t.strip()]
    if len(parts) > MAX_ITEMS:
        raise ControlError(key, f"{key}: at most {MAX_ITEMS} items, got {len(parts)}", False)
    return parts


def _parsed(key: str, parse, value: str):
    try:
        return parse(value)
    except OptionError as e:
        raise ControlError(key, str(e), restore=False) from None


#: The controls whose state the page writes (and the server reads); every other key of the
#: page's state the server writes only.
CONTROLS = ("field", "colormap", "opacity", "scalar_range", "repetitions", "target_noise",
            "sampler", "seed", "shading", "background", "projection", "unit_distance",
            "particle_size", "time_step", "boundary", "boundary_alpha", "isosurfaces",
            "colour_field", "clip_planes")


def read(state, choices: Choices) -> dict:
    """The checked values of :data:`CONTROLS` in ``state`` (anything with ``state[key]`` or
    attributes): the field, the colour map, ... as the scene takes them (the opacity, range and
    background as texts, parsed by the scene); a :class:`ControlError` for the first refused."""
    from ..transfer import parse_range, parse_rgb

    get = (lambda k: state[k]) if hasattr(state, "__getitem__") else (lambda k: getattr(state, k))
    out = {}
    field = get("field")
    out["field"] = None if field is None and not choices.fields else \
        choice("field", field, choices.fields)
    out["colormap"] = choice("colormap", get("colormap"), choices.colormaps)
    out["opacity"] = text("opacity", get("opacity")) or None
    rng = text("scalar_range", get("scalar_range"))
    out["scalar_range"] = _parsed("scalar_range", parse_range, rng) if rng else None
    out["background"] = _parsed("background", parse_rgb, text("background", get("background")))
    out["repetitions"] = integer("repetitions", get("repetitions"), 1, MAX_REPETITIONS)
    out["target_noise"] = optional_positive("target_noise", get("target_noise"))
    out["sampler"] = choice("sampler", get("sampler"), choices.samplers)
    out["seed"] = integer("seed", get("seed"), *SEED_RANGE)
    out["shading"] = flag("shading", get("shading"))
    out["projection"] = choice("projection", get("projection"), choices.projections)
    out["unit_distance"] = optional_positive("unit_distance", get("unit_distance"))
    out["particle_size"] = optional_positive("particle_size", get("particle_size"))
    out["time_step"] = integer("time_step", get("time_step"), 0, choices.time_steps - 1,
                               restore=True) if choices.time_steps > 1 else None
    out["boundary"] = flag("boundary", get("boundary"))
    out["boundary_alpha"] = number("boundary_alpha", get("boundary_alpha"), 0.0, 1.0, restore=True)
    out["isosurfaces"] = items("isosurfaces", get("isosurfaces"))
    colour = get("colour_field")
    out["colour_field"] = None if colour == NO_COLOUR_FIELD else \
        choice("colour_field", colour, choices.colour_fields)
    out["clip_planes"] = tuple(items("clip_planes", get("clip_planes")))
    return out
