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
import re
from pathlib import Path

import math

import numpy as np

from . import _core
from .errors import FieldError, MeshError, OptionError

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


#: Arrays that number points or cells (never the default field).
ID_ARRAYS = frozenset(n.lower() for n in (
    "GlobalNodeId", "GlobalNodeIds", "GlobalCellId", "GlobalCellIds", "GlobalElementId",
    "GlobalElementIds", "PedigreeNodeId", "PedigreeNodeIds", "PedigreeCellId",
    "PedigreeCellIds", "PedigreeElementId", "PedigreeElementIds", "vtkOriginalPointIds",
    "vtkOriginalCellIds", "vtkGhostType", "vtkValidPointMask", "ObjectId", "BlockId",
    "ElementBlockIds", "node_num_map", "elem_num_map", "node_id", "node_ids", "cell_id",
    "cell_ids", "element_id", "element_ids", "elem_id", "point_id", "point_ids", "ids", "id"))

#: Names of material, region and tag arrays, matched whole and case-insensitively
#: (``gmsh:*``, ``medit:*`` and the like by their prefix; ``*_id``, ``*_ids``) ...
TAG_NAMES = re.compile(
    r"(?i)((gmsh|medit|tetgen|flac3d|abaqus|avs|cgns|foam|exodus):.*|materials?|"
    r"material_?ids?|mat(_?ids?)?|regions?|region_?ids?|zones?|zone_?ids?|blocks?|"
    r"block_?ids?|parts?|part_?ids?|cell_?tags?|entity_?ids?|physical(_?ids?)?|"
    r"geometrical|tags?|(element|elem|cell|node|point)_?(ids?|numbers?|tags?|types?)|"
    r".+_ids?)")
#: ... and camel-case id arrays (``MaterialIds``, ``CellEntityIds``), case-sensitively.
CAMEL_IDS = re.compile(r"[A-Za-z0-9]*[a-z0-9]Ids?")


def is_tag_name(name: str) -> bool:
    """Whether ``name`` is that of an id, material, region or tag array."""
    return name.lower() in ID_ARRAYS or bool(TAG_NAMES.fullmatch(name)) or \
        bool(CAMEL_IDS.fullmatch(name))


#: An integer field with at most this many distinct values is taken for a tag array.
TAG_DISTINCT = 32
#: Rows looked at to tell an integer id or tag array by its values.
_TAG_SAMPLE = 1 << 20


def field_role(mesh, name: str) -> str:
    """What a field is for the default choice: ``"id"`` (numbers points or cells: a known id
    array, or integers all distinct), ``"tag"`` (a material, region or gmsh tag array, or
    integers of at most :data:`TAG_DISTINCT` values), ``"constant"`` (one value; vectors by
    their magnitude), ``"empty"`` or ``"data"`` (a field with NaN/Inf values too: choosing
    it gives the error that names them)."""
    arr = mesh.point_data.get(name)
    if arr is None:
        arr = mesh.cell_data.get(name)
    arr = np.asarray(arr)
    if name.lower() in ID_ARRAYS:
        return "id"
    if is_tag_name(name):
        return "tag"
    if arr.shape[0] == 0:
        return "empty"
    if arr.dtype.kind in "iub" and arr.ndim == 1:
        head = arr[:_TAG_SAMPLE]
        distinct = np.unique(head)
        if distinct.size == head.size and head.size > 1:
            return "id"
        if distinct.size <= TAG_DISTINCT and distinct.size > 1:
            return "tag"
    lo, hi = _value_range(arr)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "data"  # NaN/Inf values: chosen all the same, and refused with its reason
    if not hi > lo:
        return "constant"
    return "data"


def _value_range(arr) -> tuple:
    """``(min, max)`` of a field's values (of the magnitude of a vector), in blocks of rows and
    without keeping a converted copy; NaN where a value is NaN."""
    arr = np.asarray(arr)
    if arr.shape[0] == 0:
        return np.inf, -np.inf
    if arr.ndim == 1:
        return float(arr.min()), float(arr.max())
    lo, hi = np.inf, -np.inf
    for a in range(0, arr.shape[0], 1 << 20):
        block = np.asarray(arr[a:a + (1 << 20)], dtype=np.float64)
        norm = np.sqrt(np.einsum("ij,ij->i", block, block)) if block.shape[1] > 1 else block[:, 0]
        lo, hi = min(lo, float(norm.min())), max(hi, float(norm.max()))
    return lo, hi


def choose_field(mesh, passed_over: bool = True) -> tuple:
    """``(name, why, passed)``: the default field of ``mesh`` (docs/CONVENTIONS.md item 6) and
    why, with the fields passed over for it (``{role: [names]}``; with ``passed_over`` false,
    only those looked at before the choice).

    The first point field, then cell field, that varies and is not an id or tag array
    (:func:`field_role`); without one, the first tag array that varies (a region colouring),
    then the first field that can be read (a constant one is drawn with one colour). ``name``
    is None for a mesh without fields."""
    return choose_from_roles(mesh.field_names(), lambda name: field_role(mesh, name),
                             lambda name: _varies(mesh, name), passed_over)


def choose_from_roles(names, role_of, varies, passed_over: bool = True) -> tuple:
    """:func:`choose_field`'s rule over the field ``names`` given each one's role
    (``role_of(name)``, as :func:`field_role` gives it) and whether it varies (``varies(name)``):
    what a mesh held in parts (pbvr.distributed) decides from its parts' roles and its
    extents over all of them."""
    roles, passed, chosen = {}, {}, None
    for name in names:
        roles[name] = role = role_of(name)
        if role != "data":
            passed.setdefault(role, []).append(name)
        elif chosen is None:
            chosen = name
            if not passed_over:
                break
    if chosen is not None:
        return chosen, "the first varying field that is not an id or tag array", passed
    for name, role in roles.items():
        if role == "tag" and varies(name):
            return name, "no varying data field: the first varying tag array", passed
    for name, role in roles.items():
        if role in ("constant", "tag", "id"):
            return name, "no varying field: every cell gets one colour", passed
    return None, "the mesh has no fields" if not names else "no field can be read", passed


def _varies(mesh, name: str) -> bool:
    arr = mesh.point_data.get(name)
    lo, hi = _value_range(arr if arr is not None else mesh.cell_data.get(name))
    return bool(hi > lo)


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


def scalar_and_range(mesh, field, scalar_range):
    """``(name, values, where, (lo, hi))``: the field (default: the first), its values, where
    it lives, and the range (default: the field's)."""
    name = field or default_field(mesh)
    scalar, where = mesh.scalar(name)
    if scalar.size == 0:
        raise FieldError(f"{mesh.source}: field {name!r} is empty")
    if scalar_range is None:
        lo, hi = float(scalar.min()), float(scalar.max())
        if not hi > lo:
            if field is not None:
                raise OptionError(f"{mesh.source}: field {name!r} is constant ({lo:g}); give a "
                                  f"range MIN:MAX to map it")
            # The default field of a mesh without a varying one (a plain gmsh mesh's tags):
            # the value in the middle of a unit range, one colour and opacity everywhere.
            lo, hi = constant_range(lo)
        else:
            check_float32_range(lo, hi, f"{mesh.source}: the range of field {name!r}")
    else:
        lo, hi = check_range(scalar_range)
    return name, scalar, where, (lo, hi)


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
        raise OptionError(f"expected a pbvr.Mesh (pbvr.read(path) reads one), got "
                          f"{type(mesh).__name__}")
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
    from .particles import ParticleSet

    return OptionError(
        f"{source}: these options would generate about {expected:.3g} particles "
        f"({expected * ParticleSet.BYTES_PER_PARTICLE / 1e9:.3g} GB), more than the "
        f"{limit:.3g} that fit in memory; raise the particle size, lower the repetitions, "
        f"the opacity or the sub-pixel level")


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
        from .transfer import parse_size

        return parse_size(size)
    try:
        width, height = (int(size[0]), int(size[1]))
    except (TypeError, ValueError, IndexError):
        raise OptionError(f"image size must be (width, height), got {size!r}") from None
    if not (1 <= width <= 16384 and 1 <= height <= 16384):
        raise OptionError(f"image size {width}x{height} is outside 1..16384")
    return width, height


#: A single .vtu of more cells than this (one piece of raw appended arrays) is read and sampled
#: in consecutive ranges of about this many cells, so memory holds one range (the particles are
#: the same: docs/CONVENTIONS.md item 8); ``--chunk-cells`` / ``Scene.chunk_cells`` change it.
CHUNK_CELLS = 4_000_000

#: Z-buffer memory of a streamed render (``pbvr render --stream``): members are opened as many
#: at a time as fit in this many bytes (12 per pixel and member), so that a 512 x 512 frame of
#: up to 340 members takes one pass over the mesh.
STREAM_BUFFER_BYTES = 1 << 30

