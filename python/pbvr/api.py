"""The Python API: sample a particle set from a mesh, render it with a camera.

    import pbvr
    mesh = pbvr.sample_mesh()                       # NASA Blunt Fin, tetrahedra
    tf = pbvr.TransferFunction("viridis", "0:0,1:0.1")
    particles = pbvr.sample(mesh, "density", tf, repetitions=64)
    image = pbvr.render(particles, tf, camera=pbvr.Camera.default(mesh).orbit(30, 20))

Defaults (the same in the CLI): the first point field, its full range, ``DEFAULT_REPETITIONS``
members, opacity unit distance = bounding-box diagonal / 100, particle size = the pixel width
at the mesh centre in the default view of a ``size`` image (docs/CONVENTIONS.md item 7).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from . import _core
from .camera import Camera, bounds_centre
from .errors import FieldError, MeshError, OptionError
from .mesh import Mesh
from .particles import ParticleSet
from .transfer import TransferFunction

DEFAULT_REPETITIONS = 64
DEFAULT_SIZE = (512, 512)
DEFAULT_SAMPLER = "poisson"
SAMPLERS = ("poisson", "metropolis", "uniform")
#: Opacity unit distance as a fraction of the bounding-box diagonal.
UNIT_DISTANCE_FRACTION = 1.0 / 100.0
#: ``sample`` refuses to generate more particles than this fraction of the physical memory holds.
MEMORY_FRACTION = 0.5


def _memory_limit() -> int:
    """The memory this process may use: the smallest of the physical memory, the cgroup limit
    and the address-space limit (ulimit -v)."""
    import os
    import resource

    limits = []
    try:
        limits.append(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        pass
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            limits.append(int(text))
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft not in (resource.RLIM_INFINITY, -1) and soft > 0:
        try:  # what is left of the address space
            used = int(Path("/proc/self/statm").read_text().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError, IndexError):
            used = 0
        limits.append(max(soft - used, 0))
    return min(limits) if limits else 8 << 30


def _max_particles() -> int:
    """Particles that fit in MEMORY_FRACTION of the usable memory (twice: sampling buffers)."""
    return int(_memory_limit() * MEMORY_FRACTION / (2 * ParticleSet.BYTES_PER_PARTICLE))


class PbvrWarning(UserWarning):
    """Something was skipped (degenerate or inverted cells, unreadable cell types); the result
    is still valid."""


def default_field(mesh: Mesh) -> str:
    names = mesh.field_names()
    if not names:
        raise FieldError(f"{mesh.source}: the mesh has no fields to render")
    return names[0]


def default_unit_distance(mesh: Mesh) -> float:
    lo, hi = mesh.bounds()
    return float(np.linalg.norm(np.asarray(hi) - np.asarray(lo))) * UNIT_DISTANCE_FRACTION


def default_particle_size(mesh: Mesh, size=DEFAULT_SIZE, projection: str = "perspective") -> float:
    cam = Camera.default(mesh, projection)
    return cam.pixel_width(bounds_centre(mesh), int(size[1]))


def _scalar_and_range(mesh: Mesh, field, scalar_range):
    name = field or default_field(mesh)
    scalar, where = mesh.scalar(name)
    if scalar.size == 0:
        raise FieldError(f"{mesh.source}: field {name!r} is empty")
    if scalar_range is None:
        lo, hi = float(scalar.min()), float(scalar.max())
        if not hi > lo:
            raise OptionError(f"{mesh.source}: field {name!r} is constant ({lo:g}); give a range "
                              f"MIN:MAX to map it")
    else:
        lo, hi = map(float, scalar_range)
        if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
            raise OptionError(f"bad range {lo:g}:{hi:g}: need finite MIN < MAX")
    return name, scalar, where, (lo, hi)


def _check_mesh(mesh: Mesh):
    if mesh.n_cells == 0:
        raise OptionError(f"{mesh.source}: the mesh has no cells")


def _core_mesh_args(mesh: Mesh, scalar, where):
    """The mesh as the core takes it (one tuple; see MeshArrays in crates/pbvr-py)."""
    return (mesh.points, mesh.cell_types, mesh.offsets, mesh.connectivity, mesh.cell_ids,
            np.ascontiguousarray(scalar, dtype=np.float64), where == "cell")


def _parameters(mesh, particle_size, unit_distance, size, projection, subpixel):
    sigma = float(particle_size) if particle_size is not None else \
        default_particle_size(mesh, size, projection)
    dt = float(unit_distance) if unit_distance is not None else default_unit_distance(mesh)
    if not (sigma > 0 and np.isfinite(sigma)):
        raise OptionError(f"particle size must be positive, got {sigma:g}")
    if not (dt > 0 and np.isfinite(dt)):
        raise OptionError(f"opacity unit distance must be positive, got {dt:g}")
    subpixel = int(subpixel)
    if not 1 <= subpixel <= 32:
        raise OptionError(f"sub-pixel level must be in 1..32, got {subpixel}")
    return sigma, dt, subpixel


def sample(mesh: Mesh, field: str | None = None, transfer: TransferFunction | None = None, *,
           scalar_range=None, repetitions: int = DEFAULT_REPETITIONS, subpixel: int = 1,
           sampler: str = DEFAULT_SAMPLER, seed: int = 0, particle_size: float | None = None,
           unit_distance: float | None = None, size=DEFAULT_SIZE,
           projection: str = "perspective", threads: int = 0,
           max_particles: int | None = None) -> ParticleSet:
    """Generate ``repetitions`` independent particle sets (ensemble members) from ``mesh``.

    Refuses (OptionError) when the expected particle count exceeds ``max_particles``
    (default: what half the physical memory holds), before any sampling.

    ``particle_size`` (sigma) and ``unit_distance`` (dt) are world lengths. With
    ``subpixel = L_S`` the particles have size sigma / L_S (hence L_S^2 times the density) for
    the paper's sub-pixel average; render them with the same ``subpixel``.
    """
    _check_mesh(mesh)
    transfer = transfer or TransferFunction()
    if sampler not in SAMPLERS:
        raise OptionError(f"unknown sampler {sampler!r}: use one of {', '.join(SAMPLERS)}")
    repetitions = int(repetitions)
    if not 1 <= repetitions <= 1 << 20:
        raise OptionError(f"repetition level must be in 1..{1 << 20}, got {repetitions}")
    name, scalar, where, (lo, hi) = _scalar_and_range(mesh, field, scalar_range)
    sigma, dt, subpixel = _parameters(mesh, particle_size, unit_distance, size, projection, subpixel)
    sigma /= subpixel
    limit = _max_particles() if max_particles is None else int(max_particles)
    # A bound without a pass over the cells first: the bounding box full at the densest
    # opacity (docs/CONVENTIONS.md item 2: rho = -ln(1 - alpha) / (dt sigma^2), capped at
    # 1/sigma^3); cells that do not overlap fill at most the box. Only when it exceeds the
    # limit is the estimate computed.
    lo_b, hi_b = mesh.bounds()
    alpha = float(np.max(transfer.opacity_table))
    rho_max = 1.0 / sigma**3 if alpha >= 1.0 else min(-np.log1p(-alpha) / (dt * sigma**2), 1.0 / sigma**3)
    bound = repetitions * float(np.prod(np.asarray(hi_b) - np.asarray(lo_b))) * rho_max
    expected = bound if bound <= limit else repetitions * _core.estimate_particles(
        _core_mesh_args(mesh, scalar, where), (transfer.opacity_table, lo, hi, sigma, dt),
        int(threads))
    if expected > limit:
        raise OptionError(
            f"{mesh.source}: these options would generate about {expected:.3g} particles "
            f"({expected * ParticleSet.BYTES_PER_PARTICLE / 1e9:.3g} GB), more than the "
            f"{limit:.3g} that fit in memory; raise the particle size, lower the repetitions, "
            f"the opacity or the sub-pixel level")
    out = _core.sample(_core_mesh_args(mesh, scalar, where),
                       (transfer.opacity_table, lo, hi, sigma, dt), repetitions, sampler,
                       int(seed) & (2**64 - 1), int(threads))
    stats = out["stats"]
    skipped = {k: stats[k] for k in ("degenerate_cells", "inverted_cells")
               if stats[k]}
    if skipped:
        warnings.warn(f"{mesh.source}: skipped " + ", ".join(
            f"{n} {k.replace('_cells', '')}" for k, n in skipped.items()) + " cells", PbvrWarning,
            stacklevel=2)
    options = {"field": name, "field_location": where, "sampler": sampler, "seed": int(seed),
               "repetitions": repetitions, "subpixel": subpixel, "particle_size": sigma * subpixel,
               "unit_distance": dt, "scalar_range": (lo, hi),
               "bounds": (tuple(map(float, lo_b)), tuple(map(float, hi_b)))}
    return ParticleSet(out["positions"], out["scalars"], out["normals"], out["member_offsets"],
                       out["sigma"], (lo, hi), stats, options)


def invalid_cells(mesh: Mesh, threads: int = 0) -> dict:
    """Counts of the cells sampling skips: ``{"degenerate": n, "inverted": m}`` (zero volume,
    or det J negative or changing sign; docs/CONVENTIONS.md item 10)."""
    _check_mesh(mesh)
    zeros = np.zeros(mesh.n_points, dtype=np.float64)
    degenerate, inverted = _core.invalid_cells(_core_mesh_args(mesh, zeros, "point"), int(threads))
    return {"degenerate": degenerate, "inverted": inverted}


def estimate_particles(mesh: Mesh, field: str | None = None,
                       transfer: TransferFunction | None = None, *, scalar_range=None,
                       repetitions: int = DEFAULT_REPETITIONS, subpixel: int = 1,
                       particle_size=None, unit_distance=None, size=DEFAULT_SIZE,
                       projection: str = "perspective", threads: int = 0) -> float:
    """Expected number of particles ``sample`` would generate (sum over cells of volume times
    the density at the centroid, times the members), computed without sampling."""
    _check_mesh(mesh)
    transfer = transfer or TransferFunction()
    _, scalar, where, (lo, hi) = _scalar_and_range(mesh, field, scalar_range)
    sigma, dt, subpixel = _parameters(mesh, particle_size, unit_distance, size, projection, subpixel)
    per_member = _core.estimate_particles(_core_mesh_args(mesh, scalar, where),
                                          (transfer.opacity_table, lo, hi, sigma / subpixel, dt),
                                          int(threads))
    return per_member * int(repetitions)


def render(particles: ParticleSet, transfer: TransferFunction | None = None, *,
           camera: Camera | None = None, size=DEFAULT_SIZE, background=(0.0, 0.0, 0.0),
           shading: bool = True, members: int | None = None, threads: int = 0,
           projection: str = "perspective") -> np.ndarray:
    """Render the ensemble average of ``particles``: a (height, width, 3) float32 array in
    [0, 1], row 0 at the top. ``members = k`` draws only the first k members (level of
    detail). Without ``camera``, the default view of the sampled mesh's bounds."""
    transfer = transfer or TransferFunction()
    width, height = (int(size[0]), int(size[1]))
    if camera is None:
        camera = Camera.default(particles.options["bounds"], projection)
    lo, hi = particles.scalar_range
    bg = tuple(float(c) for c in background)
    shade = (bool(shading), 0.3, 0.7, 0.2, 20.0)
    return _core.render(particles.positions, particles.scalars, particles.normal_codes,
                        particles.member_offsets, float(particles.sigma), transfer.colour_table,
                        float(lo), float(hi), camera._tuple(), width, height,
                        int(particles.options.get("subpixel", 1)), bg, shade, members,
                        int(threads))


def to_uint8(image: np.ndarray) -> np.ndarray:
    return (np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


PNG_SOFTWARE = "pbvr"


def save_image(path, image: np.ndarray, *, force: bool = False) -> Path:
    """Write ``image`` as PNG (8-bit sRGB-encoded values as given) or ``.npy`` (float32).

    An existing file is replaced only if pbvr wrote it (a PNG tagged Software=pbvr, or a .npy)
    or ``force`` is set, so a user's file is never lost by a typo.
    """
    from PIL import Image, PngImagePlugin

    from .output import check_output

    path = check_output(path, (".png", ".npy"), _written_by_pbvr, what="output", force=force)
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            np.save(path, np.asarray(image, dtype=np.float32))
        else:
            info = PngImagePlugin.PngInfo()
            info.add_text("Software", PNG_SOFTWARE)
            Image.fromarray(to_uint8(image), "RGB").save(path, pnginfo=info)
    except OSError as e:
        raise OptionError(f"{path}: cannot write ({e.strerror or e})") from None
    return path


def _written_by_pbvr(path: Path) -> bool:
    if path.suffix.lower() == ".npy":
        try:
            np.load(path, allow_pickle=False)
            return True
        except (OSError, ValueError):
            return False
    from PIL import Image
    try:
        with Image.open(path) as im:
            return im.format == "PNG" and im.info.get("Software") == PNG_SOFTWARE
    except OSError:
        return False


def sample_mesh(tetrahedra: bool = True) -> Mesh:
    """The built-in sample: NASA Blunt Fin (40 x 32 x 32 PLOT3D grid). ``tetrahedra=True``
    splits each of its 37,479 hexahedra into 6 tetrahedra (224,874 tets)."""
    from .io import read_plot3d

    here = Path(__file__).parent / "data" / "bluntfin"
    mesh = read_plot3d(here / "bluntfinxyz.bin", here / "bluntfinq.bin", tetrahedra=tetrahedra)
    mesh.source = "bluntfin (built-in sample)"
    return mesh


class PiecesSummary:
    """One pass over the pieces of a mesh (holding one piece at a time): cell and point counts,
    bounds and the range of a field, which fix the defaults (particle size, unit distance,
    scalar range, camera) for sampling the pieces one by one."""

    def __init__(self, pieces, field: str | None = None, source: str = "<pieces>"):
        self.source = source
        self.n_cells = self.n_points = self.pieces = 0
        self._counts: dict = {}
        self.field = field
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        smin, smax = np.inf, -np.inf
        for piece in pieces:
            self.pieces += 1
            self.n_cells += piece.n_cells
            self.n_points += piece.n_points
            for name, n in piece.cell_type_counts().items():
                self._counts[name] = self._counts.get(name, 0) + n
            if piece.n_cells:
                a, b = piece.bounds()
                lo, hi = np.minimum(lo, a), np.maximum(hi, b)
                if self.field is None:
                    self.field = default_field(piece)
                values, _ = piece.scalar(self.field)
                if values.size:
                    smin, smax = min(smin, float(values.min())), max(smax, float(values.max()))
        if self.n_cells == 0:
            raise MeshError(f"{source}: the pieces hold no cells")
        self._bounds = (lo, hi)
        self.scalar_range = (smin, smax)

    def bounds(self):
        return self._bounds

    def cell_type_counts(self) -> dict:
        return dict(self._counts)


def sample_pieces(pieces, field: str | None = None, transfer: TransferFunction | None = None, *,
                  summary: PiecesSummary | None = None, scalar_range=None,
                  repetitions: int = DEFAULT_REPETITIONS, subpixel: int = 1,
                  sampler: str = DEFAULT_SAMPLER, seed: int = 0, particle_size=None,
                  unit_distance=None, size=DEFAULT_SIZE, projection: str = "perspective",
                  threads: int = 0, max_particles: int | None = None) -> ParticleSet:
    """:func:`sample` for a mesh given as pieces, read and sampled one piece at a time.

    ``pieces()`` returns a fresh iterator over the pieces (each with its global cell ids, as
    :func:`pbvr.io.read_pieces` gives them). The defaults come from the whole mesh (one pass,
    or ``summary``), so the members hold the same particles as sampling the joined mesh, and
    render the same image; only the order of the particles within a member differs.
    """
    summary = summary or PiecesSummary(pieces(), field)
    field = field or summary.field
    lo, hi = summary.bounds()
    if scalar_range is None:
        scalar_range = summary.scalar_range
        if not scalar_range[1] > scalar_range[0]:
            raise OptionError(f"{summary.source}: field {field!r} is constant "
                              f"({scalar_range[0]:g}); give a range MIN:MAX to map it")
    if particle_size is None:
        cam = Camera.default((lo, hi), projection)
        particle_size = cam.pixel_width(0.5 * (np.asarray(lo) + np.asarray(hi)), int(size[1]))
    if unit_distance is None:
        unit_distance = float(np.linalg.norm(np.asarray(hi) - np.asarray(lo))) * \
            UNIT_DISTANCE_FRACTION
    parts = []
    for piece in pieces():
        if piece.n_cells == 0:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PbvrWarning)
            parts.append(sample(piece, field, transfer, scalar_range=scalar_range,
                                repetitions=repetitions, subpixel=subpixel, sampler=sampler,
                                seed=seed, particle_size=particle_size,
                                unit_distance=unit_distance, size=size, projection=projection,
                                threads=threads, max_particles=max_particles))
    # Member m of the whole: member m of every piece, in piece order.
    arrays = {}
    for name in ("positions", "scalars", "normal_codes"):
        arrays[name] = np.concatenate([getattr(p, name)[p.member(m)] for m in range(repetitions)
                                       for p in parts])
    sizes = np.array([[p.member_offsets[m + 1] - p.member_offsets[m] for p in parts]
                      for m in range(repetitions)]).sum(axis=1)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    stats: dict = {}
    for p in parts:
        for k, v in p.stats.items():
            stats[k] = stats.get(k, 0) + v
    skipped = {k: stats.get(k, 0) for k in ("degenerate_cells", "inverted_cells") if stats.get(k)}
    if skipped:
        warnings.warn(f"{summary.source}: skipped " + ", ".join(
            f"{n} {k.replace('_cells', '')}" for k, n in skipped.items()) + " cells", PbvrWarning,
            stacklevel=2)
    options = dict(parts[0].options)
    options["bounds"] = (tuple(map(float, lo)), tuple(map(float, hi)))
    options["pieces"] = summary.pieces
    return ParticleSet(arrays["positions"], arrays["scalars"], arrays["normal_codes"], offsets,
                       parts[0].sigma, tuple(scalar_range), stats, options)
