"""Resolving a scene against an extent: the one place where defaults are decided.

:func:`resolve` takes a :class:`pbvr.scene.Scene` (what the user asked for, with None where a
default applies) and the :class:`~pbvr.plan.extent.Extent` of the whole mesh (merged over its
pieces, ranks and time steps) and decides (docs/CONVENTIONS.md item 6):

- the field: the scene's, else the extent's default (:meth:`Extent.default_field`);
- the scalar range: the scene's, else the field's range over the whole extent
  (:func:`scalar_range`: a constant default field maps to the middle of a unit range, a
  constant field the user named needs a range);
- the colour field's range (:func:`colour_range`);
- the particle size sigma (the pixel width at the mesh centre in the default view, at the
  image size) and the opacity unit distance dt (the bounding-box diagonal / 100);
- the camera (the scene's, else the default view of the bounds, then orbit and zoom);
- the members (the repetition level: 64, or 1 with a sub-pixel level).

The result is a frozen :class:`Plan`; :meth:`Plan.to_dict` is what ``--stats`` records under
``"plan"``, with the names of the scene JSON.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields

from .. import defaults
from ..errors import FieldError, OptionError
from .extent import Extent


def scalar_range(extent: Extent, field: str, given=None, named: bool = True) -> tuple:
    """The range the transfer function spans over ``field``: ``given`` (checked), else the
    field's range over ``extent``. A constant field the user ``named`` needs a range; a
    constant default field (a mesh without a varying one) takes the middle of a unit range
    (:func:`pbvr.defaults.constant_range`)."""
    if given is not None:
        return defaults.check_range(given)
    lo, hi = extent.field_range(field)
    return defaults.range_rule(lo, hi, extent.source, field, named=named)


def colour_range(extent: Extent, colour_field: str, given=None) -> tuple:
    """The range a colour field's colour map spans: ``given``, else its range over
    ``extent`` (a constant colour field needs one)."""
    if given is not None:
        return defaults.check_range(given)
    lo, hi = extent.field_range(colour_field)
    if lo > hi:
        raise FieldError(f"{extent.source}: colour field {colour_field!r} is empty")
    if not hi > lo:
        raise OptionError(f"{extent.source}: colour field {colour_field!r} is constant "
                          f"({lo:g}); give a range MIN:MAX to map it (--color-range)")
    defaults.check_float32_range(lo, hi, f"{extent.source}: the range of colour field "
                                         f"{colour_field!r}")
    return lo, hi


@dataclass(frozen=True)
class Plan:
    """Every decided value of a render: nothing in it is None where a default exists.

    ``particle_size`` is sigma at sub-pixel level 1 (particles are sampled at sigma /
    ``subpixel``); ``bounds`` are the whole mesh's; ``camera`` is the view's
    (:class:`pbvr.Camera`), ``clip`` the :class:`pbvr.Clip` or None."""

    source: str
    field: str
    field_why: str
    scalar_range: tuple
    colour_field: str | None
    colour_range: tuple | None
    particle_size: float
    unit_distance: float
    subpixel: int
    repetitions: int
    sampler: str
    seed: int
    size: tuple
    projection: str
    bounds: tuple
    camera: object
    background: tuple
    shading: bool
    clip: object
    surfaces: tuple
    target_noise: float | None
    cells: int
    points: int

    def sampling_kwargs(self, threads: int = 0) -> dict:
        """The keyword arguments of :func:`pbvr.sample` but the mesh, the field and the
        transfer function: every default given as decided here, so each piece, rank or
        chunk samples with the whole mesh's."""
        kw = dict(scalar_range=self.scalar_range, repetitions=self.repetitions,
                  subpixel=self.subpixel, sampler=self.sampler, seed=self.seed,
                  particle_size=self.particle_size, unit_distance=self.unit_distance,
                  size=self.size, projection=self.projection, threads=threads)
        if self.clip is not None:
            kw["clip"] = self.clip
        if self.colour_field is not None:
            kw.update(colour_field=self.colour_field, colour_range=self.colour_range)
        return kw

    def view_kwargs(self, threads: int = 0) -> dict:
        """The keyword arguments of :func:`pbvr.render` but the transfer function."""
        return dict(camera=self.camera, size=self.size, background=self.background,
                    shading=self.shading, threads=threads)

    def to_dict(self) -> dict:
        """The plan as JSON values, named as the scene JSON names them."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["camera"] = json.loads(self.camera.to_json()) if self.camera is not None else None
        out["clip"] = self.clip.to_options() if self.clip is not None else None
        out["bounds"] = [list(map(float, b)) for b in self.bounds]
        for key in ("scalar_range", "colour_range", "size", "background", "surfaces"):
            if out[key] is not None:
                out[key] = list(out[key])
        return out


def resolve(scene, extent: Extent) -> Plan:
    """The :class:`Plan` of ``scene`` over ``extent`` (the whole mesh's)."""
    if scene.field is not None:
        field, why = scene.field, "given"
        _check_present(extent, field)
    else:
        field, why, _ = extent.choose_field(passed_over=False)
        if field is None:
            raise FieldError(f"{extent.source}: nothing to render: {why} (it has only geometry)")
    lo_hi = scalar_range(extent, field, scene.scalar_range, named=scene.field is not None)
    colour = None
    if scene.colour_field is not None:
        _check_present(extent, scene.colour_field)
        colour = colour_range(extent, scene.colour_field, scene.colour_range)
    elif scene.colour_range is not None:
        raise OptionError("colour_range maps a colour_field; give colour_field too (the "
                          "field's own colours follow scalar_range)")
    bounds = extent.bounds()
    sigma, dt, subpixel = defaults.parameters(bounds, scene.particle_size, scene.unit_distance,
                                              scene.size, scene.projection, scene.subpixel)
    return Plan(source=extent.source, field=field, field_why=why, scalar_range=tuple(lo_hi),
                colour_field=scene.colour_field, colour_range=colour, particle_size=sigma,
                unit_distance=dt, subpixel=subpixel, repetitions=scene.members,
                sampler=scene.sampler, seed=int(scene.seed), size=tuple(scene.size),
                projection=scene.projection,
                bounds=(tuple(map(float, bounds[0])), tuple(map(float, bounds[1]))),
                camera=scene.view_camera(bounds), background=tuple(scene.background),
                shading=bool(scene.shading), clip=scene.clip, surfaces=tuple(scene.surfaces),
                target_noise=scene.target_noise, cells=extent.n_cells, points=extent.n_points)


def _check_present(extent: Extent, spec: str) -> None:
    """A FieldError naming the fields when ``spec`` names none of ``extent``'s."""
    from ..mesh import missing_field, split_field_spec

    components = {f.name: f.components for f in extent.fields}
    name, _ = split_field_spec(spec, components)
    if name not in components:
        raise FieldError(f"{extent.source}: {missing_field(spec, components)}")
