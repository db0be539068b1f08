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
"""

from __future__ import annotations

import numpy as np

from . import _core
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
              threads: int = 0, return_stats: bool = False):
    """The expected PBVR image of ``mesh``: a (height, width, 3) float32 array in [0, 1], row 0
    at the top (with ``return_stats``, also a dict: cells, skipped cells, step, lines, samples).

    ``particle_size`` (sigma) and ``unit_distance`` (dt) are world lengths with the defaults of
    :func:`pbvr.sample` (the pixel width at the mesh centre in the default view of a ``size``
    image, and the bounding-box diagonal / 100); without ``camera`` the default view for
    ``projection``. ``supersample`` K samples each pixel's footprint with K x K lines;
    ``step`` is the step in view depth in world units (default dt / 4). Degenerate and inverted
    cells are skipped, with a :class:`pbvr.PbvrWarning`, as sampling skips them.
    """
    check_mesh(mesh)
    transfer = transfer or TransferFunction()
    name, _, _, (lo, hi) = scalar_and_range(mesh, field, scalar_range)
    sigma, dt, _ = parameters(mesh, particle_size, unit_distance, size, projection, 1)
    width, height = check_size(size)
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
    image, stats = _core.reference_render(
        mesh.core(), field=key, density=transfer.core_density((lo, hi), sigma, dt),
        colour_table=transfer.colour_table, camera=camera, width=width, height=height,
        background=bg, shading=bool(shading), supersample=supersample, step=step,
        threads=int(threads))
    warn_invalid_cells(mesh.source, stats)
    if return_stats:
        stats.update(particle_size=sigma, unit_distance=dt, scalar_range=(lo, hi),
                     supersample=supersample)
        return image, stats
    return image
