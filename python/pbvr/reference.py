"""The reference renderer: the emission-absorption integral that PBVR images converge to.

    import pbvr
    mesh = pbvr.sample_mesh()
    expected = pbvr.reference(mesh)                       # (H, W, 3) float32
    particles = pbvr.sample(mesh)
    image = pbvr.render(particles)
    pbvr.metrics.compare(image, expected)                 # mean RGB distance, RMSE, PSNR

For every pixel it integrates ``E[B] = integral <c' tau> T dz + T(inf) background`` along view
depth ``z``, with ``tau`` the extinction the sampler realises (``rho sigma^2``, from the same
opacity table, range, particle size and unit distance), ``c'`` the colour map shaded as the
renderer shades it, and ``<.>`` the mean over the particle footprint (``sigma x sigma`` in
planes of constant depth), sampled by ``supersample x supersample`` lines. The defaults are
those of :func:`pbvr.sample` and :func:`pbvr.render` (particle size, opacity unit distance,
camera), so ``reference(mesh, ...)`` and ``render(sample(mesh, ...), ...)`` with the same
arguments estimate the same image. The step in view depth defaults to ``dt / 4`` (and a
quarter of the cell size in cells smaller than ``dt``); see ``docs/CONVENTIONS.md``.

With ``clip`` the volume is integrated inside the clip region only (``tau = 0`` outside);
with ``colour_field`` the colour map reads that field (over ``colour_range``) while ``field``
sets the opacity and the shading normal; each of ``surfaces`` (:class:`pbvr.surfaces.Surface`)
is an opacity step on the pixel's central ray: ``C += T alpha c'``, ``T *= 1 - alpha``.
"""

from __future__ import annotations

import numpy as np

from . import _core, defaults
from .camera import Camera
from .defaults import DEFAULT_SIZE, check_mesh, check_size, parameters, scalar_and_range
from .errors import OptionError, warn_invalid_cells
from .mesh import Mesh
from .transfer import TransferFunction

#: Footprint supersampling: ``K x K`` lines per pixel.
DEFAULT_SUPERSAMPLE = 4
MAX_SUPERSAMPLE = 16


def reference(mesh: Mesh, field: str | None = None, transfer: TransferFunction | None = None, *,
              camera: Camera | None = None, size=DEFAULT_SIZE, background=(0.0, 0.0, 0.0),
              shading: bool = True, scalar_range=None, particle_size: float | None = None,
              unit_distance: float | None = None, projection: str = "perspective",
              supersample: int = DEFAULT_SUPERSAMPLE, step: float | None = None,
              threads: int = 0, return_stats: bool = False, clip=None,
              colour_field: str | None = None, colour_range=None, surfaces=None):
    """The expected PBVR image of ``mesh``: a (height, width, 3) float32 array in [0, 1], row 0
    at the top (with ``return_stats``, also a dict: cells, skipped cells, step, lines, samples).

    ``particle_size`` (sigma) and ``unit_distance`` (dt) are world lengths with the defaults of
    :func:`pbvr.sample` (the pixel width at the mesh centre in the default view of a ``size``
    image, and the bounding-box diagonal / 100); without ``camera`` the default view for
    ``projection``. ``supersample`` K samples each pixel's footprint with K x K lines;
    ``step`` is the step in view depth in world units (default dt / 4). Degenerate and inverted
    cells are skipped, with a :class:`pbvr.PbvrWarning`, as sampling skips them.

    ``clip`` is a :class:`pbvr.clip.Clip` (any object whose ``.planes`` is a list of
    ``(point, normal)``, the normal pointing into the kept side); ``colour_field`` names a field
    that colours the volume, mapped over ``colour_range`` (default: its min..max);
    ``surfaces`` is a list of :class:`pbvr.surfaces.Surface`.
    """
    check_mesh(mesh)
    transfer = transfer or TransferFunction()
    name, _, _, (lo, hi) = scalar_and_range(mesh, field, scalar_range)
    sigma, dt, _ = parameters(mesh, particle_size, unit_distance, size, projection, 1)
    width, height = check_size(size)
    # The image is held twice (the core's float RGB, then the array given back): refused
    # here, in one line, where that alone does not fit (the core's allocation would abort).
    need, limit = 2 * 12 * width * height, defaults.memory_limit()
    if need > limit:
        raise OptionError(f"a {width}x{height} reference image needs {need / 2**30:.3g} GiB, "
                          f"more than the {limit / 2**30:.3g} GiB this process may use; "
                          f"lower --size")
    if camera is None:
        camera = Camera.default(mesh, projection)
    supersample = int(supersample)
    if not 1 <= supersample <= MAX_SUPERSAMPLE:
        raise OptionError(f"supersampling must be in 1..{MAX_SUPERSAMPLE}, got {supersample}")
    if step is not None:
        step = float(step)
        if not (step > 0 and np.isfinite(step)):
            raise OptionError(f"the reference step must be a positive length, got {step:g}")
    bg = tuple(float(c) for c in background)
    key, _ = mesh.core(name)
    colour_key, colour_lohi = None, None
    if colour_field is not None:
        colour_name, _, _, colour_lohi = scalar_and_range(mesh, colour_field, colour_range)
        colour_key, _ = mesh.core(colour_name)
    elif colour_range is not None:
        raise OptionError("colour_range maps a colour_field; give colour_field too (the "
                          "field's own colours follow scalar_range)")
    image, stats = _core.reference_render(
        mesh.core(), field=key, density=transfer.core_density((lo, hi), sigma, dt),
        colour_table=transfer.colour_table, camera=camera, width=width, height=height,
        background=bg, shading=bool(shading), supersample=supersample, step=step,
        threads=int(threads), clip_planes=_clip_planes(clip), colour_field=colour_key,
        colour_range=colour_lohi, surfaces=[_surface_arg(s) for s in surfaces or ()])
    warn_invalid_cells(mesh.source, stats)
    if return_stats:
        stats.update(particle_size=sigma, unit_distance=dt, scalar_range=(lo, hi),
                     supersample=supersample)
        if colour_lohi is not None:
            stats.update(colour_range=colour_lohi)
        return image, stats
    return image


def _clip_planes(clip):
    """The clip region's planes as the core takes them: (k, 6) float64 rows ``point, normal``;
    None without a clip."""
    if clip is None:
        return None
    planes = getattr(clip, "planes", None)
    if planes is None:
        raise OptionError(f"clip must be a pbvr.clip.Clip (an object with .planes), got "
                          f"{type(clip).__name__}")
    rows = []
    for plane in planes:
        point, normal = plane
        row = [float(v) for v in point] + [float(v) for v in normal]
        if len(row) != 6:
            raise OptionError(f"a clip plane is a 3-D point and a 3-D normal, got {plane!r}")
        rows.append(row)
    return np.ascontiguousarray(np.array(rows, dtype=np.float64).reshape(-1, 6))


def _surface_arg(surface):
    """``surface`` checked to be a :class:`pbvr.surfaces.Surface` (the core reads its arrays)."""
    from .surfaces import Surface

    if not isinstance(surface, Surface):
        raise OptionError(f"surfaces must be pbvr.surfaces.Surface objects, got "
                          f"{type(surface).__name__}")
    return surface
