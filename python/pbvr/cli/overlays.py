"""The annotations of ``pbvr render`` (``--colorbar``, ``--axes``, ``--title``,
``--time-label``): drawn onto the rendered image before it is saved, with the field, range and
camera the run used; and the text chunks of its PNG."""

from __future__ import annotations

from .. import annotate
from ..output import png_text


def wanted(args) -> bool:
    """Whether any annotation is asked for."""
    return bool(getattr(args, "colorbar", None) or getattr(args, "axes", False) or
                getattr(args, "title", None) or getattr(args, "time_label", False))


def shown(field, scalar_range, colour_field=None, colour_range=None) -> tuple:
    """The field and range the colours show: the colour field's where there is one."""
    if colour_field is not None:
        return colour_field, colour_range
    return field, scalar_range


def decorate(args, image, *, transfer, field, scalar_range, camera, colour_field=None,
             colour_range=None, time=None):
    """``(image, png text)``: ``image`` with the annotations ``args`` asks for (itself when
    none) and the PNG text chunks of the run."""
    name, rng = shown(field, scalar_range, colour_field, colour_range)
    text = png_text(field, scalar_range, colour_field=colour_field, colour_range=colour_range,
                    title=getattr(args, "title", None), time=time)
    if not wanted(args):
        return image, text
    image = annotate.annotate(
        image, transfer=transfer, field_name=name, scalar_range=rng, camera=camera,
        colorbar_position=getattr(args, "colorbar", None),
        show_axes=getattr(args, "axes", False), title_text=getattr(args, "title", None),
        time_text=(f"t = {time:.6g}" if getattr(args, "time_label", False) and time is not None
                   else None))
    return image, text
