"""Particle files (``.pbvr``): a sampled :class:`~pbvr.particles.ParticleSet` on disk, and PLY
export.

A particle set is sampled once (``pbvr sample``, :func:`save_particles`) and rendered any number
of times with any camera, colour map and image size (``pbvr render FILE.pbvr``,
:func:`load_particles`): the particles keep their field values, so colours are applied at render
time, while their density (the opacity, the particle size, the scalar range of the opacity and
the members) is fixed by the sampling.

Layout, version 1
-----------------

All numbers little-endian. Offsets are in bytes from the start of the file.

======  ==================  ================================================================
offset  size                content
======  ==================  ================================================================
0       8                   magic ``b"PBVRPART"``
8       4                   ``uint32`` format version, 1
12      4                   ``uint32`` header length ``H``
16      ``H``               header: a UTF-8 JSON object (below)
16+H    0..7                zero bytes up to the next multiple of 8: the data section starts
                            at ``D = 8 * ceil((16 + H) / 8)``
D       8 (L_R + 1)         ``member_offsets``: ``int64``, member ``m`` is particles
                            ``[member_offsets[m], member_offsets[m+1])``
..      12 n                ``positions``: ``float32`` ``(n, 3)``, x y z of each particle
..      4 n                 ``scalars``: ``float32`` ``(n,)``, the field value
..      4 n                 ``normal_codes``: ``uint32`` ``(n,)``, octahedral normals (0: none)
..      4 n                 version 2 only: ``colour_scalars``: ``float32`` ``(n,)``, the colour
                            field's value at each particle (a set sampled with a colour field)
======  ==================  ================================================================

Version 2 is version 1 with the ``colour_scalars`` array last and, in the header,
``"colour_range"``: ``[min, max]`` that the colour map spans over them (and the colour field's
name under ``"sampling"``). A set without colour values is written as version 1, so the files
older readers know stay as they were; this reader reads both.

Every array starts at a multiple of 8 bytes from the start of the file and is followed by zero
bytes up to the next multiple of 8 (so the last one too): array ``k`` starts at ``D`` plus its
``offset`` in the header's ``arrays`` list, and the file is exactly ``D`` plus the padded sizes
long. ``n`` is the particle count, ``L_R`` the number of ensemble members.

The header object has:

- ``"format": "pbvr particles"``, ``"version": 1``, ``"byte_order": "little"``;
- ``"count"`` (n), ``"repetitions"`` (L_R, the members held), ``"member_offsets_length"``
  (L_R + 1);
- ``"first_member"`` and ``"ensemble_repetitions"`` (optional, 0 and L_R when absent): a set of
  members ``a..b-1`` of a larger ensemble holds ``a`` and the ensemble's size (the particles
  are those members' of the whole ensemble: ``pbvr.sample(..., members=range(a, b))``);
- ``"sigma"``: the particles' side length, world units (with sub-pixel sampling, the nominal
  size divided by the sub-pixel level);
- ``"scalar_range"``: ``[min, max]`` the transfer function was applied over;
- ``"field"``: the sampled field's name (or null); ``"bounds"``: ``[[x, y, z], [x, y, z]]``,
  the sampled mesh's bounds (the default camera frames them);
- ``"sampling"``: the other sampling options: ``sampler``, ``seed``, ``opacity`` (the opacity
  spec string or a list of ``[t, alpha]`` points, or null when unknown), ``unit_distance``,
  ``subpixel``, ``particle_size`` (nominal sigma), ``field_location``, ``colormap`` (when known);
- ``"stats"``: the sampling statistics;
- ``"arrays"``: ``[{"name", "dtype", "shape", "offset"}, ...]``, the four arrays in file order,
  ``dtype`` as numpy spells it (``"<i8"``, ``"<f4"``, ``"<u4"``), ``offset`` from ``D``.

A reader must refuse a version it does not know. :func:`load_particles` maps the arrays from
the file (``numpy.memmap``, read-only) rather than reading them into memory, and checks the
magic, the version, the header and that the file size is exactly what the header implies.

PLY export
----------

:func:`export_ply` writes a binary little-endian PLY point cloud, one vertex per particle, 32
bytes each::

    ply
    format binary_little_endian 1.0
    comment pbvr particles
    comment field NAME
    comment scalar_range MIN MAX
    comment particle_size SIGMA
    comment members L_R
    element vertex N
    property float x
    property float y
    property float z
    property float scalar
    property float nx
    property float ny
    property float nz
    property int member
    end_header

``nx ny nz`` is the decoded unit normal (zero for a particle without one), ``member`` the
ensemble member the particle belongs to.

Outputs replace an existing file only if pbvr wrote it (a ``.pbvr`` with the magic bytes, a
PLY with the ``comment pbvr particles`` line) or when ``force`` is set.
"""

from __future__ import annotations

import json
import math
import os
import struct
from pathlib import Path

import numpy as np

from .errors import FormatError, OptionError
from .atomic import discard, temporary_name, write_file
from .output import check_output as check_output_rule
from .particles import ParticleSet

MAGIC = b"PBVRPART"
VERSION = 1
#: The version of a file with colour values (the ``colour_scalars`` array).
COLOUR_VERSION = 2
SUFFIX = ".pbvr"
PLY_SUFFIX = ".ply"
PLY_COMMENT = "comment pbvr particles"
_PREAMBLE = struct.Struct("<8sII")
_ALIGN = 8
#: The largest header :func:`load_particles` accepts (far above any real one).
MAX_HEADER_BYTES = 64 << 20
#: (name, dtype, per-particle shape); ``member_offsets`` has L_R + 1 entries instead.
ARRAYS = (("member_offsets", "<i8", None), ("positions", "<f4", (3,)),
          ("scalars", "<f4", ()), ("normal_codes", "<u4", ()))
#: Options stored at the top of the header; the others go under "sampling".
_TOP_OPTIONS = ("field", "repetitions", "scalar_range", "bounds", "colour_range")
#: The array a version 2 file adds.
COLOUR_ARRAY = ("colour_scalars", "<f4", ())

PLY_VERTEX = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("scalar", "<f4"),
                       ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"), ("member", "<i4")])
#: The vertex of a set with colour values (``--color-field``): ``colour`` after ``scalar``.
PLY_VERTEX_COLOUR = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("scalar", "<f4"),
                              ("colour", "<f4"), ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"),
                              ("member", "<i4")])
_PLY_CHUNK = 1 << 20


def _ply_vertex(particles) -> np.dtype:
    return PLY_VERTEX if getattr(particles, "colour_scalars", None) is None else PLY_VERTEX_COLOUR


def _align(n: int) -> int:
    return -(-n // _ALIGN) * _ALIGN


def _layout(count: int, repetitions: int, colours: bool = False) -> tuple:
    """``[(name, dtype, shape, offset from D), ...]`` and the padded size of the data (with
    ``colours``, of version 2)."""
    out, offset = [], 0
    for name, dtype, per in ARRAYS + ((COLOUR_ARRAY,) if colours else ()):
        shape = (repetitions + 1,) if per is None else (count,) + per
        out.append((name, dtype, shape, offset))
        offset += _align(int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize)
    return out, offset


# --------------------------------------------------------------------------------------------
# Output files: the overwrite rule


def _starts_with(path: Path, prefix: bytes) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(len(prefix)) == prefix
    except OSError:
        return False


def _written_by_pbvr(path: Path) -> bool:
    if path.suffix.lower() == PLY_SUFFIX:
        try:
            with open(path, "rb") as f:
                head = f.read(4096)
        except OSError:
            return False
        return head.startswith(b"ply\n") and (PLY_COMMENT + "\n").encode() in \
            head.split(b"end_header", 1)[0]
    return _starts_with(path, MAGIC)


def check_output(path, suffix: str, *, force: bool = False) -> Path:
    """``path`` as an output of type ``suffix`` (``.pbvr`` or ``.ply``): the suffix matches, the
    directory exists, and an existing file is one pbvr wrote (unless ``force``)."""
    kind = "a particle file" if suffix == SUFFIX else "a PLY point cloud"
    path = check_output_rule(path, (suffix,), _written_by_pbvr, what=kind, force=force)
    return path


def _write_atomically(path: Path, write) -> None:
    """Write through ``write(file)`` to a temporary file beside ``path``, then rename it over
    ``path`` (a reader, or a memory map of the old file, never sees a partial file; a failed
    write leaves nothing: :mod:`pbvr.atomic`)."""
    write_file(path, write)


def _write_array(f, arr: np.ndarray, dtype: str) -> None:
    arr = np.ascontiguousarray(arr, dtype=dtype)
    nbytes = arr.nbytes
    if nbytes:
        f.write(arr.reshape(-1).view(np.uint8).data)
    f.write(b"\0" * (_align(nbytes) - nbytes))


# --------------------------------------------------------------------------------------------
# .pbvr


def _plain(value):
    """``value`` with numpy scalars and arrays, and tuples, as JSON types."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def _check_set(particles: ParticleSet) -> tuple:
    n = len(particles)
    offsets = np.asarray(particles.member_offsets)
    if offsets.ndim != 1 or offsets.shape[0] < 2:
        raise OptionError("a particle set needs member_offsets of at least 2 entries")
    if offsets[0] != 0 or offsets[-1] != n or np.any(np.diff(offsets) < 0):
        raise OptionError(f"member_offsets must run non-decreasing from 0 to {n}")
    if np.shape(particles.positions) != (n, 3) or np.shape(particles.scalars) != (n,) or \
            np.shape(particles.normal_codes) != (n,):
        raise OptionError(f"positions, scalars and normal codes must have {n} rows")
    if particles.colour_scalars is not None and np.shape(particles.colour_scalars) != (n,):
        raise OptionError(f"the colour scalars must have {n} rows")
    return n, offsets.shape[0] - 1


def _header(particles: ParticleSet, transfer=None) -> dict:
    n, repetitions = _check_set(particles)
    options = dict(particles.options)
    if transfer is not None:
        if options.get("opacity") is None:
            options["opacity"] = [list(p) for p in transfer.opacity_points]
        if options.get("colormap") is None and getattr(transfer, "colormap_name", None):
            options["colormap"] = transfer.colormap_name
    options.setdefault("opacity", None)
    bounds = options.get("bounds")
    if bounds is None and n:
        pos = np.asarray(particles.positions)
        bounds = (pos.min(axis=0).astype(float).tolist(), pos.max(axis=0).astype(float).tolist())
    lo, hi = (float(v) for v in particles.scalar_range)
    colours = particles.colour_scalars is not None
    layout, _ = _layout(n, repetitions, colours)
    extra = {"colour_range": [float(v) for v in particles.display_range]} if colours else {}
    return {
        "format": "pbvr particles",
        "version": COLOUR_VERSION if colours else VERSION,
        **extra,
        "byte_order": "little",
        "count": n,
        "repetitions": repetitions,
        "member_offsets_length": repetitions + 1,
        "first_member": int(particles.first_member),
        "ensemble_repetitions": int(options.get("repetitions") or particles.first_member + repetitions),
        "sigma": float(particles.sigma),
        "scalar_range": [lo, hi],
        "field": options.get("field"),
        "bounds": _plain(bounds),
        "sampling": _plain({k: v for k, v in options.items() if k not in _TOP_OPTIONS}),
        "stats": _plain(particles.stats),
        "arrays": [{"name": name, "dtype": dtype, "shape": list(shape), "offset": offset}
                   for name, dtype, shape, offset in layout],
    }


def save_particles(path, particles: ParticleSet, transfer=None, *, force: bool = False) -> Path:
    """Write ``particles`` to ``path`` (``.pbvr``, the layout in this module's docstring).

    The sampling options of ``particles.options`` go into the header; ``transfer`` (the
    :class:`~pbvr.TransferFunction` it was sampled with), when given, records the opacity points
    and colour map that the options lack. An existing file is replaced only if it is a pbvr
    particle file, or with ``force``. Returns the path.
    """
    path = check_output(path, SUFFIX, force=force)
    header = _header(particles, transfer)
    try:
        text = json.dumps(header, allow_nan=False).encode("utf-8")
    except (TypeError, ValueError) as e:
        raise OptionError(f"{path}: the particle set's options cannot be stored ({e})") from None
    preamble = _PREAMBLE.pack(MAGIC, header["version"], len(text))
    data_start = _align(len(preamble) + len(text))
    arrays = [particles.member_offsets, particles.positions, particles.scalars,
              particles.normal_codes]
    specs = list(ARRAYS)
    if particles.colour_scalars is not None:
        arrays.append(particles.colour_scalars)
        specs.append(COLOUR_ARRAY)

    def write(f):
        f.write(preamble)
        f.write(text)
        f.write(b"\0" * (data_start - len(preamble) - len(text)))
        for (name, dtype, _), arr in zip(specs, arrays):
            _write_array(f, arr, dtype)

    _write_atomically(path, write)
    return path


def _fail(path, what: str):
    raise FormatError(f"{path}: {what}")


def _number(value, what: str, path, *, integer=False, positive=False):
    if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
        _fail(path, f"header {what} is not {'an integer' if integer else 'a number'}")
    if not integer and not math.isfinite(value):
        _fail(path, f"header {what} is not finite")
    if positive and not value > 0:
        _fail(path, f"header {what} must be positive, got {value}")
    if integer and value < 0:
        _fail(path, f"header {what} is negative ({value})")
    return value


def read_header(path) -> tuple:
    """``(header dict, data offset D, file size)`` of a particle file, checked against the
    version 1 layout. Raises :class:`FormatError` naming the file."""
    path = Path(path)
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            pre = f.read(_PREAMBLE.size)
            if pre[:len(MAGIC)] != MAGIC:
                _fail(path, f"not a pbvr particle file (it does not start with "
                            f"{MAGIC.decode()})")
            if len(pre) < _PREAMBLE.size:
                _fail(path, f"truncated: {size} bytes, shorter than the {_PREAMBLE.size}-byte "
                            f"preamble")
            _, version, length = _PREAMBLE.unpack(pre)
            if version not in (VERSION, COLOUR_VERSION):
                newer = " (written by a newer pbvr)" if version > COLOUR_VERSION else ""
                _fail(path, f"particle file version {version}{newer}; this pbvr reads versions "
                            f"{VERSION} and {COLOUR_VERSION}")
            if length == 0 or length > MAX_HEADER_BYTES:
                _fail(path, f"implausible header length {length}")
            if length > size - _PREAMBLE.size:
                _fail(path, f"truncated: the header is {length} bytes, the file holds "
                            f"{size - _PREAMBLE.size} after the preamble")
            text = f.read(length)
    except FileNotFoundError:
        raise FormatError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise FormatError(f"{path}: is a directory, not a particle file") from None
    except OSError as e:
        raise FormatError(f"{path}: cannot read ({e.strerror or e})") from None
    try:
        header = json.loads(text.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        _fail(path, f"the header is not valid JSON ({' '.join(str(e).split())[:120]})")
    if not isinstance(header, dict):
        _fail(path, "the header is not a JSON object")
    if header.get("byte_order", "little") != "little":
        _fail(path, f"unsupported byte order {header.get('byte_order')!r}")
    for key in ("count", "repetitions", "member_offsets_length", "sigma", "scalar_range",
                "arrays"):
        if key not in header:
            _fail(path, f"the header has no {key!r}")
    n = _number(header["count"], "count", path, integer=True)
    reps = _number(header["repetitions"], "repetitions", path, integer=True, positive=True)
    if header["member_offsets_length"] != reps + 1:
        _fail(path, f"header member_offsets_length {header['member_offsets_length']!r} is not "
                    f"repetitions + 1 = {reps + 1}")
    _number(header["sigma"], "sigma", path, positive=True)
    rng = header["scalar_range"]
    if not isinstance(rng, list) or len(rng) != 2:
        _fail(path, "header scalar_range is not [min, max]")
    for v in rng:
        _number(v, "scalar_range", path)
    colours = version == COLOUR_VERSION
    if colours:
        crng = header.get("colour_range")
        if not isinstance(crng, list) or len(crng) != 2:
            _fail(path, "header colour_range is not [min, max] (a version 2 file has one)")
        for v in crng:
            _number(v, "colour_range", path)
    header["version"] = version
    layout, data_size = _layout(n, reps, colours)
    expected = [{"name": name, "dtype": dtype, "shape": list(shape), "offset": offset}
                for name, dtype, shape, offset in layout]
    if header["arrays"] != expected:
        _fail(path, f"the header's arrays do not follow the version {version} layout for "
                    f"{n} particles in {reps} members")
    data_start = _align(_PREAMBLE.size + length)
    if size != data_start + data_size:
        what = "truncated" if size < data_start + data_size else "trailing bytes"
        _fail(path, f"{what}: {size} bytes, the header implies {data_start + data_size} "
                    f"({n} particles, {reps} members)")
    return header, data_start, size


def _map(path: Path, dtype: str, shape: tuple, offset: int) -> np.ndarray:
    if int(np.prod(shape, dtype=np.int64)) == 0:
        return np.zeros(shape, dtype=np.dtype(dtype).newbyteorder("="))
    arr = np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape)
    if not arr.dtype.isnative:
        arr = arr.astype(arr.dtype.newbyteorder("="))
    return arr


def load_particles(path) -> ParticleSet:
    """Read a ``.pbvr`` particle file. The arrays are read-only memory maps of the file (the
    particles are not copied into memory); ``member_offsets`` is read and checked.

    A file that is not a particle file, of another version, truncated or corrupt gives a
    one-line :class:`FormatError` naming it.
    """
    path = Path(path)
    header, data_start, _ = read_header(path)
    arrays = {}
    try:
        colours = header["version"] == COLOUR_VERSION
        for name, dtype, shape, offset in _layout(header["count"], header["repetitions"], colours)[0]:
            arrays[name] = _map(path, dtype, shape, data_start + offset)
    except (OSError, ValueError) as e:
        raise FormatError(f"{path}: cannot map the particle arrays ({e})") from None
    offsets = np.array(arrays["member_offsets"], dtype=np.int64)
    n = header["count"]
    if offsets[0] != 0 or offsets[-1] != n or np.any(np.diff(offsets) < 0):
        _fail(path, f"corrupt member offsets (they must run non-decreasing from 0 to {n})")
    sampling = header.get("sampling") or {}
    if not isinstance(sampling, dict):
        _fail(path, "header sampling is not a JSON object")
    options = {}
    if header.get("field") is not None:
        options["field"] = header["field"]
    options.update((k, v) for k, v in sampling.items()
                   if not (k in ("opacity", "colormap") and v is None))
    # A set of members a..b-1 of a larger ensemble (pbvr.sample(members=range(a, b))): which
    # they are, and the ensemble's size (files without the keys hold members 0.. of their own).
    first = _number(header.get("first_member", 0), "first_member", path, integer=True)
    ensemble = _number(header.get("ensemble_repetitions", first + header["repetitions"]),
                       "ensemble_repetitions", path, integer=True)
    if ensemble < first + header["repetitions"]:
        _fail(path, f"header ensemble_repetitions {ensemble} is below first_member + repetitions "
                    f"({first} + {header['repetitions']})")
    options["repetitions"] = ensemble
    lo, hi = (float(v) for v in header["scalar_range"])
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        _fail(path, f"header scalar_range [{lo:g}, {hi:g}] is not a finite MIN < MAX")
    options["scalar_range"] = (lo, hi)
    level = sampling.get("subpixel", 1)
    if isinstance(level, bool) or not isinstance(level, int) or not 1 <= level <= 32:
        _fail(path, f"header sampling subpixel {level!r} is not a sub-pixel level in 1..32")
    bounds = header.get("bounds")
    if bounds is not None:
        try:
            lower, upper = (tuple(float(v) for v in b) for b in bounds)
            if len(lower) != 3 or len(upper) != 3 or not all(map(math.isfinite, lower + upper)):
                raise ValueError
        except (TypeError, ValueError):
            _fail(path, "header bounds are not [[x, y, z], [x, y, z]] of finite numbers")
        options["bounds"] = (lower, upper)
    stats = header.get("stats") or {}
    if not isinstance(stats, dict):
        _fail(path, "header stats is not a JSON object")
    colour_range = None
    if "colour_scalars" in arrays:
        colour_range = tuple(float(v) for v in header["colour_range"])
        options["colour_range"] = colour_range
    return ParticleSet(arrays["positions"], arrays["scalars"], arrays["normal_codes"], offsets,
                       float(header["sigma"]), (lo, hi), stats, options, first_member=first,
                       colour_scalars=arrays.get("colour_scalars"), colour_range=colour_range)


def is_particle_file(path) -> bool:
    """Whether ``path`` names a particle file by its suffix (``.pbvr``)."""
    return Path(path).suffix.lower() == SUFFIX


# --------------------------------------------------------------------------------------------
# PLY


def _comment(text) -> str:
    return " ".join(str(text).split())


def ply_header(particles: ParticleSet) -> bytes:
    """The PLY header :func:`export_ply` writes for ``particles``."""
    lo, hi = particles.scalar_range
    lines = ["ply", "format binary_little_endian 1.0", PLY_COMMENT]
    field = particles.options.get("field")
    if field is not None:
        lines.append(f"comment field {_comment(field)}")
    lines += [f"comment scalar_range {float(lo)!r} {float(hi)!r}",
              f"comment particle_size {float(particles.sigma)!r}",
              f"comment members {particles.repetitions}",
              f"element vertex {len(particles)}"]
    colour_field = particles.options.get("colour_field")
    if colour_field is not None:
        lines.append(f"comment colour_field {_comment(colour_field)}")
    lines += [f"property {'int' if name == 'member' else 'float'} {name}"
              for name in _ply_vertex(particles).names]
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode("ascii", "replace")


def export_ply(path, particles: ParticleSet, *, force: bool = False) -> Path:
    """Write ``particles`` as a binary little-endian PLY point cloud (x, y, z, scalar, nx, ny,
    nz float; member int; a set with colour values also ``colour`` after ``scalar``; see this
    module's docstring), in chunks so that memory stays small. An existing file is replaced
    only if pbvr wrote it, or with ``force``."""
    path = check_output(path, PLY_SUFFIX, force=force)
    _check_set(particles)
    offsets = np.asarray(particles.member_offsets, dtype=np.int64)

    def write(f):
        f.write(ply_header(particles))
        _write_ply_records(f, particles, offsets)

    _write_atomically(path, write)
    return path


def _write_ply_records(f, particles: ParticleSet, offsets, first_member: int = 0) -> None:
    """The PLY vertices of ``particles`` (members numbered from ``first_member``), written in
    chunks so that memory stays small."""
    n = len(particles)
    for a in range(0, n, _PLY_CHUNK):
        b = min(a + _PLY_CHUNK, n)
        chunk = ParticleSet(particles.positions[a:b], particles.scalars[a:b],
                            np.asarray(particles.normal_codes[a:b]),
                            np.array([0, b - a], dtype=np.int64), particles.sigma,
                            particles.scalar_range)
        rec = np.empty(b - a, dtype=_ply_vertex(particles))
        if particles.colour_scalars is not None:
            rec["colour"] = particles.colour_scalars[a:b]
        pos = np.asarray(chunk.positions, dtype=np.float32)
        rec["x"], rec["y"], rec["z"] = pos[:, 0], pos[:, 1], pos[:, 2]
        rec["scalar"] = chunk.scalars
        normals = chunk.normals
        rec["nx"], rec["ny"], rec["nz"] = normals[:, 0], normals[:, 1], normals[:, 2]
        rec["member"] = first_member + np.searchsorted(offsets, np.arange(a, b), side="right") - 1
        f.write(rec.view(np.uint8).data)


def _blocks(local: ParticleSet, comm, repetitions: int) -> tuple:
    """What the ranks' blocks of members make together: ``(member sizes of all, particles in
    all, particles before this rank's, colours)``, checked (every member once, in rank
    order; colour values on every rank or none)."""
    colours = local.colour_scalars is not None
    if len(set(comm.allgather(colours))) != 1:
        raise OptionError("some ranks hold colour values and some do not")
    sizes = np.concatenate(comm.allgather(np.diff(np.asarray(local.member_offsets, dtype=np.int64))))
    if sizes.shape[0] != repetitions:
        raise OptionError(f"the ranks hold {sizes.shape[0]} members of {repetitions}")
    counts = comm.allgather(len(local))
    return sizes, int(sum(counts)), int(sum(counts[:comm.Get_rank()])), colours


def _shell(local: ParticleSet, n: int, offsets, stats, colours: bool) -> ParticleSet:
    """A set of the whole's shape (no arrays behind it), for a header."""
    return ParticleSet(np.broadcast_to(np.zeros(3, np.float32), (n, 3)),
                       np.broadcast_to(np.float32(0), (n,)), np.broadcast_to(np.uint32(0), (n,)),
                       offsets, local.sigma, local.scalar_range, stats, local.options,
                       colour_scalars=np.broadcast_to(np.float32(0), (n,)) if colours else None,
                       colour_range=local.colour_range)


def _write_in_parallel(path, suffix: str, comm, force: bool, head, mine) -> Path:
    """One file written by every rank of ``comm``: rank 0 checks ``path``, writes
    ``head(f)`` (which returns ``(where the data start, their size)``) into a file beside it
    and sizes it; then every rank calls ``mine(f, start)`` to write its part; the file is
    renamed into place once every rank is done (removed if any failed)."""
    rank = comm.Get_rank()
    result = None
    if rank == 0:
        try:
            path = check_output(path, suffix, force=force)
            tmp = temporary_name(path)
            try:
                with open(tmp, "wb") as f:
                    start, data_size = head(f)
                    f.truncate(start + data_size)
            except BaseException:
                discard(tmp)
                raise
            result = (str(path), str(tmp), start, None)
        except (OptionError, OSError, TypeError, ValueError) as e:
            result = (None, None, 0, str(e))
    path_s, tmp_s, start, error = comm.bcast(result, root=0)
    if error is not None:
        raise OptionError(error)
    try:
        with open(tmp_s, "r+b") as f:
            mine(f, start)
        failed = None
    except OSError as e:
        failed = f"{tmp_s}: cannot write ({e.strerror or e})"
    failures = [f for f in comm.allgather(failed) if f]
    if rank == 0:
        if not failures:
            try:
                os.replace(tmp_s, path_s)
            except OSError as e:
                failures = [f"{path_s}: cannot write ({e.strerror or e})"]
        if failures:
            discard(Path(tmp_s))
    failures = comm.bcast(failures, root=0)  # (the rename's outcome too)
    if failures:
        raise OptionError(failures[0])
    return Path(path_s)


def save_particles_parallel(path, local: ParticleSet, comm, *, repetitions: int, stats: dict,
                            transfer=None, force: bool = False) -> Path:
    """One ``.pbvr`` file written by every rank of ``comm``: rank ``r`` holds a contiguous block
    of members (``local``: members ``local.first_member ..``, the blocks in rank order cover
    all ``repetitions``) and writes its particles where they go in the file; rank 0 writes the
    header (with ``stats``, summed over the ranks) and the member offsets. The file appears
    whole (written beside, then renamed) once every rank is done. Colour values (every rank's
    set has them, or none has) make a version-2 file, as :func:`save_particles` writes it."""
    sizes, n, before, colours = _blocks(local, comm, repetitions)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    layout, data_size = _layout(n, repetitions, colours)

    def head(f):
        header = _header(_shell(local, n, offsets, stats, colours), transfer)
        text = json.dumps(header, allow_nan=False).encode("utf-8")
        preamble = _PREAMBLE.pack(MAGIC, header["version"], len(text))
        start = _align(len(preamble) + len(text))
        f.write(preamble)
        f.write(text)
        f.write(b"\0" * (start - len(preamble) - len(text)))
        _write_array(f, offsets, "<i8")
        return start, data_size

    def mine(f, start):
        where = {name: start + offset for name, _, _, offset in layout}
        written = [("positions", local.positions, 12), ("scalars", local.scalars, 4),
                   ("normal_codes", local.normal_codes, 4)]
        if colours:
            written.append((COLOUR_ARRAY[0], local.colour_scalars, 4))
        for name, arr, width in written:
            f.seek(where[name] + before * width)
            f.write(np.ascontiguousarray(arr).reshape(-1).view(np.uint8).data)

    return _write_in_parallel(path, SUFFIX, comm, force, head, mine)


def export_ply_parallel(path, local: ParticleSet, comm, *, repetitions: int,
                        force: bool = False) -> Path:
    """One PLY point cloud (:func:`export_ply`'s) written by every rank of ``comm``, each its
    contiguous block of members (as :func:`save_particles_parallel` takes them) at its place
    in the vertices; rank 0 writes the header."""
    sizes, n, before, colours = _blocks(local, comm, repetitions)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    vertex = PLY_VERTEX_COLOUR if colours else PLY_VERTEX

    def head(f):
        header = ply_header(_shell(local, n, offsets, {}, colours))
        f.write(header)
        return len(header), n * vertex.itemsize

    def mine(f, start):
        f.seek(start + before * vertex.itemsize)
        _write_ply_records(f, local, np.asarray(local.member_offsets, dtype=np.int64),
                           first_member=int(local.first_member))

    return _write_in_parallel(path, PLY_SUFFIX, comm, force, head, mine)
