"""The defaults every part of pbvr shares (docs/CONVENTIONS.md item 6): the API, the pieces
pipeline, the reference renderer and the command line take them from here.

- field: the first varying point (else cell) field that is not an id or tag array
  (:func:`choose_field`);
- scalar range: the field's range;
- ``DEFAULT_REPETITIONS`` members, ``DEFAULT_SIZE`` images, the ``poisson`` sampler;
- opacity unit distance dt: the bounding-box diagonal times ``UNIT_DISTANCE_FRACTION``;
- particle size sigma: the pixel width at the mesh centre in the default view of the image;
- the memory guard: sampling refuses more particles than ``MEMORY_FRACTION`` of the usable
  memory holds.
"""

from __future__ import annotations

import os
from pathlib import Path

import math

import numpy as np

from . import _core
from .errors import FieldError, MeshError, OptionError
from .validation import (F32_MAX, check_float32_range, check_integer, check_range,  # noqa: F401
                         check_size, check_threads, parse_size)
from .field_roles import (CAMEL_IDS, ID_ARRAYS, TAG_DISTINCT, TAG_NAMES, FieldStats,  # noqa: F401
                          choose_from_roles, is_tag_name)

DEFAULT_REPETITIONS = 64
DEFAULT_SIZE = (512, 512)
DEFAULT_SAMPLER = "poisson"
SAMPLERS = ("poisson", "metropolis", "uniform")
PROJECTIONS = ("perspective", "orthographic")
#: Opacity unit distance as a fraction of the bounding-box diagonal.
UNIT_DISTANCE_FRACTION = 1.0 / 100.0
#: Sampling refuses to generate more particles than this fraction of the memory holds.
MEMORY_FRACTION = 0.5
#: The largest repetition level.
MAX_REPETITIONS = 1 << 20
#: The largest sub-pixel level.
MAX_SUBPIXEL = int(_core.MAX_SUBPIXEL)
#: Members the exact sampler draws from one random stream (docs/CONVENTIONS.md item 8).
MEMBER_GROUP = int(_core.MEMBER_GROUP)
#: Bytes per particle (docs/CONVENTIONS.md item 9).
BYTES_PER_PARTICLE = int(_core.BYTES_PER_PARTICLE)


def _cgroup_limits(root: Path = Path("/sys/fs/cgroup"), table: Path = Path("/proc/self/cgroup")) -> list:
    """The memory limits of this process's cgroup and of every cgroup above it (v2
    ``memory.max``, v1 ``memory.limit_in_bytes``), found through ``/proc/self/cgroup``: a
    limit set on a parent (a systemd slice, a container's group) binds its children."""
    try:
        lines = table.read_text().splitlines()
    except OSError:
        lines = []
    places = [(root, "memory.max"), (root / "memory", "memory.limit_in_bytes")]  # (no table)
    for line in lines:
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        if parts[0] == "0" and parts[1] == "":
            places.append((root / parts[2].lstrip("/"), "memory.max"))
        elif "memory" in parts[1].split(","):
            places.append((root / "memory" / parts[2].lstrip("/"), "memory.limit_in_bytes"))
    out = []
    for where, name in places:
        top = root if name == "memory.max" else root / "memory"
        while True:
            try:
                text = (where / name).read_text().strip()
            except OSError:
                text = ""
            if text.isdigit():
                out.append(int(text))
            if where == top or top not in where.parents:
                break
            where = where.parent
    return out


def memory_limit() -> int:
    """The memory this process may use: the smallest of the physical memory, the cgroup limit
    and the address-space limit (ulimit -v)."""
    import resource

    limits = []
    try:
        limits.append(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        pass
    limits.extend(_cgroup_limits())
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft not in (resource.RLIM_INFINITY, -1) and soft > 0:
        try:  # what is left of the address space
            used = int(Path("/proc/self/statm").read_text().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError, IndexError):
            used = 0
        limits.append(max(soft - used, 0))
    return min(limits) if limits else 8 << 30


def max_particles() -> int:
    """Particles that fit in MEMORY_FRACTION of the usable memory (twice: sampling buffers)."""
    return int(memory_limit() * MEMORY_FRACTION / (2 * BYTES_PER_PARTICLE))


def bounds_of(mesh_or_bounds):
    """``(lower, upper)`` of a mesh (anything with ``bounds()``) or of a bounds pair."""
    lo, hi = mesh_or_bounds.bounds() if hasattr(mesh_or_bounds, "bounds") else mesh_or_bounds
    return np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)


def field_role(mesh, name: str) -> str:
    """What a field of ``mesh`` is for the default choice (:attr:`pbvr.field_roles.FieldStats.role`):
    ``"id"``, ``"tag"``, ``"constant"``, ``"empty"`` or ``"data"``."""
    return _field_stats(mesh, {})(name).role


def _field_stats(mesh, cache: dict):
    """``stats(name)``: the :class:`~pbvr.field_roles.FieldStats` of a field of ``mesh``,
    taken once per name into ``cache``."""
    names = mesh.field_names()

    def stats(name):
        if name not in cache:
            where = "point" if name in mesh.point_data else "cell"
            arr = mesh.point_data[name] if where == "point" else mesh.cell_data[name]
            cache[name] = FieldStats.of_array(name, arr, where, names.index(name),
                                              str(getattr(mesh, "source", "<mesh>")))
        return cache[name]
    return stats


def choose_field(mesh, passed_over: bool = True) -> tuple:
    """``(name, why, passed)``: the default field of ``mesh`` (docs/CONVENTIONS.md item 6) and
    why, with the fields passed over for it (``{role: [names]}``; with ``passed_over`` false,
    only those looked at before the choice): :func:`pbvr.field_roles.choose_from_roles` over
    the fields' statistics, the rule an extent merged over pieces and ranks applies too
    (:meth:`pbvr.plan.Extent.choose_field`). ``name`` is None for a mesh without fields."""
    stats = _field_stats(mesh, {})
    return choose_from_roles(mesh.field_names(), lambda n: stats(n).role,
                             lambda n: stats(n).varies, passed_over)


def default_field(mesh) -> str:
    """The name of :func:`choose_field`'s field (FieldError for a mesh without one)."""
    name, why, _ = choose_field(mesh, passed_over=False)
    if name is None:
        raise FieldError(f"{mesh.source}: nothing to render: {why} (it has only geometry)")
    return name


def default_unit_distance(mesh_or_bounds) -> float:
    lo, hi = bounds_of(mesh_or_bounds)
    # math.hypot, not np.linalg.norm: a vector norm is a BLAS dot, and one BLAS call leaves
    # OpenBLAS's threads spinning beside sampling and drawing for the rest of the process.
    return math.hypot(*(float(h) - float(l) for l, h in zip(lo, hi))) * UNIT_DISTANCE_FRACTION


def default_particle_size(mesh_or_bounds, size=DEFAULT_SIZE, projection: str = "perspective") -> float:
    from .camera import Camera

    lo, hi = bounds_of(mesh_or_bounds)
    cam = Camera.default((lo, hi), projection)
    return cam.pixel_width(0.5 * (lo + hi), int(size[1]))


def scalar_and_range(mesh, field, scalar_range):
    """``(name, values, where, (lo, hi))``: the field (default: the first), its values, where
    it lives, and the range (default: the field's)."""
    name = field or default_field(mesh)
    scalar, where = mesh.scalar(name)
    if scalar.size == 0:
        raise FieldError(f"{mesh.source}: field {name!r} is empty")
    if scalar_range is not None:
        return name, scalar, where, check_range(scalar_range)
    lo, hi = range_rule(float(scalar.min()), float(scalar.max()), mesh.source, name,
                        named=field is not None)
    return name, scalar, where, (lo, hi)


def range_rule(lo: float, hi: float, source: str, name: str, given=None,
               named: bool = True) -> tuple:
    """The scalar-range rule, the one every path applies to the data range ``lo..hi`` of
    field ``name`` over the whole mesh: ``given`` (checked) if there is one; else the data
    range, which float32 must resolve; a constant field the user ``named`` needs a range, a
    constant default field (a mesh without a varying one: a plain gmsh mesh's tags) maps to
    the middle of a unit range (:func:`constant_range`), one colour and opacity everywhere."""
    if given is not None:
        return check_range(given)
    if lo > hi:
        raise FieldError(f"{source}: field {name!r} is empty")
    if hi > lo:
        check_float32_range(lo, hi, f"{source}: the range of field {name!r}")
        return lo, hi
    if named:
        raise OptionError(f"{source}: field {name!r} is constant ({lo:g}); give a range "
                          f"MIN:MAX to map it")
    return constant_range(lo)


def constant_range(value: float) -> tuple:
    """The scalar range of a constant default field: ``value`` in the middle of a unit range
    (so the mesh shows its shape in the colour map's middle colour)."""
    return float(value) - 0.5, float(value) + 0.5


def _is_real(value) -> bool:
    try:
        float(value)
    except (TypeError, ValueError):
        return False
    return True


def check_mesh(mesh) -> None:
    from .mesh import Mesh

    if not isinstance(mesh, Mesh):
        raise OptionError(f"expected a pbvr.Mesh (pbvr.read(path) reads one; PyVista, VTK "
                          f"and meshio meshes convert), got {type(mesh).__name__}")
    if mesh.n_cells == 0:
        raise MeshError(f"{mesh.source}: the mesh has no cells")


def parameters(mesh_or_bounds, particle_size, unit_distance, size, projection, subpixel):
    """``(sigma, dt, subpixel)`` with their defaults, checked."""
    if projection not in PROJECTIONS:
        raise OptionError(f"unknown projection {projection!r}: use perspective or orthographic")
    for value, what in ((particle_size, "particle size"), (unit_distance, "opacity unit distance")):
        if value is not None and (isinstance(value, (str, bytes, bool)) or not _is_real(value)):
            raise OptionError(f"{what} must be a number, got {value!r}")
    sigma = float(particle_size) if particle_size is not None else \
        default_particle_size(mesh_or_bounds, size, projection)
    dt = float(unit_distance) if unit_distance is not None else default_unit_distance(mesh_or_bounds)
    if not (sigma > 0 and np.isfinite(sigma)):
        raise OptionError(f"particle size must be positive, got {sigma:g}")
    if not (dt > 0 and np.isfinite(dt)):
        raise OptionError(f"opacity unit distance must be positive, got {dt:g}")
    subpixel = int(subpixel)
    if not 1 <= subpixel <= MAX_SUBPIXEL:
        raise OptionError(f"sub-pixel level must be in 1..{MAX_SUBPIXEL}, got {subpixel}")
    return sigma, dt, subpixel


def too_many_particles(source: str, expected: float, limit: float):
    """The error for options that would generate ``expected`` particles, beyond ``limit``."""
    return OptionError(
        f"{source}: these options would generate about {expected:.3g} particles "
        f"({expected * BYTES_PER_PARTICLE / 1e9:.3g} GB), more than the "
        f"{limit:.3g} that fit in memory; raise the particle size, lower the repetitions, "
        f"the opacity or the sub-pixel level")


#: A single .vtu of more cells than this (one piece of raw appended arrays) is read and sampled
#: in consecutive ranges of about this many cells, so memory holds one range (the particles are
#: the same: docs/CONVENTIONS.md item 8); ``--chunk-cells`` / ``Scene.chunk_cells`` change it.
CHUNK_CELLS = 4_000_000

#: Z-buffer memory of a streamed render (``pbvr render --stream``): members are opened as many
#: at a time as fit in this many bytes (12 per pixel and member), so that a 512 x 512 frame of
#: up to 340 members takes one pass over the mesh.
STREAM_BUFFER_BYTES = 1 << 30

