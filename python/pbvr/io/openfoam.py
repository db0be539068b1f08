"""OpenFOAM cases: a case directory (holding ``constant/polyMesh``) or its ``.foam`` file (the
empty file ParaView opens; the case is its directory).

**Mesh** (``constant/polyMesh``, or ``TIME/polyMesh`` of the step read where the mesh moves):
``points`` (vectorField), ``faces`` (faceList, or faceCompactList: offsets then labels),
``owner`` and ``neighbour`` (labelList) and ``boundary`` (the patches: name, type, nFaces,
startFace). ASCII and binary files (``arch "LSB;label=32|64;scalar=64|32"`` of the header),
each possibly gzip-compressed (``points.gz``). A face's points run counter-clockwise seen
from outside its owner cell, so its right-hand normal points out of the owner and into the
neighbour.

**Cells** from their faces: hexahedra (6 quadrilaterals, 8 points), prisms (2 triangles and
3 quadrilaterals), pyramids (1 quadrilateral and 4 triangles) and tetrahedra (4 triangles) are
recognised, checked and kept as such, in VTK's node order (for a hexahedron: a face turned
inwards as its bottom, each bottom point's neighbour off that face above it; pbvr's wedge has
its triangle (0, 1, 2) facing outwards). Every other cell is split on a point at its centre
(the mean of its points): a triangular face into a tetrahedron, a quadrilateral into a
pyramid, a larger polygon, on a point at its centre (the mean of its points), into one
tetrahedron per edge; the pieces carry the cell's fields. ``mesh.original_cells`` gives the
case's cell of every mesh cell.

**Fields**: the ``volScalarField``, ``volVectorField`` (and symmetric tensor / tensor) files of
a time directory, their ``internalField`` ``uniform`` or ``nonuniform List<...>`` (ASCII or
binary). Each is kept twice, as ParaView's reader does by default ("Create cell-to-point
filtered data"): as a point field under its own name (``p``: each point the plain mean of the
cells that use it, a point on the faces of physical patches the mean of those faces'
``boundaryField`` values, :func:`point_fields`; smooth, and shaded by its gradient), and as the
cell field under ``NAME@cells`` (``p@cells``: one value per cell, blocky, its gradient zero).
Name either with ``--field``; the default field is the point one. A decomposed case is
interpolated over the whole case (the processor boundaries get the values of the undecomposed
case).

**Cell zones**: ``polyMesh/cellZones`` (each zone's ``cellLabels``, ASCII or binary) become
``mesh.sets["cell_zones"]`` (``{name: mesh cells}``, a split polyhedron's pieces in its zones;
a decomposed case's processors' zones joined) and ``mesh.metadata["zones"]``;
``--cell-zone NAME`` renders only them (:func:`pbvr.scene.select_zones`; a decomposed case read
in pieces, each processor's share: :func:`pbvr.scene.zone_pieces`).

**Time steps**: the directories whose names are numbers (``0``, ``0.5``, ``1e-05``), in
increasing time; ``time_step`` picks one (default: the last, ``-1`` too). ``mesh.metadata``:
``time_steps``, ``time_step``, ``time``, ``times``, ``patches`` (name, type, faces) and
``split_cells`` (polyhedra split, pieces). A malformed or missing file is a one-line
:class:`~pbvr.errors.FormatError` naming it.
"""

from __future__ import annotations

import gzip
import re
import zlib
from pathlib import Path

import numpy as np

from ..errors import FormatError, OptionError, PbvrError
from ..mesh import Mesh
from .cells import MALFORMED, one_line, printable
from .polyhedra import build_cells, polymesh_cells, split_polyhedron  # noqa: F401 (re-exported)

_PUNCT = b"(){}[];"
_SPACE = b" \t\r\n\f\v"
#: Field classes read, and their components.
FIELD_CLASSES = {"volScalarField": 1, "volVectorField": 3, "volSymmTensorField": 6,
                 "volTensorField": 9, "volSphericalTensorField": 1}
#: The longest list read (a uniform list N{value} takes no room in the file).
_MAX_ENTRIES = 1 << 28
#: Bytes a compressed file may expand to per byte on disk before it is refused as damaged.
_GZIP_LIMIT = 2000


def case_directory(path) -> Path:
    """The case directory of ``path`` (a ``.foam`` file's directory, or ``path``)."""
    path = Path(path)
    return path.parent if path.suffix.lower() == ".foam" else path


def processor_directories(path) -> list:
    """The processor directories (``processor0``, ``processor1``, ...; in numeric order) of a
    decomposed case (a directory or its ``.foam`` file) without ``constant/polyMesh`` of its
    own; an empty list for any other path."""
    case = case_directory(path)
    try:
        if not case.is_dir() or (case / "constant" / "polyMesh").is_dir():
            return []
        found = [(int(e.name[len("processor"):]), e) for e in case.iterdir()
                 if re.fullmatch(r"processor\d+", e.name) and e.is_dir()]
    except OSError:
        return []
    return [e for _, e in sorted(found)]


def decomposed_times(path) -> list:
    """The times of a decomposed case: those of ``processor0``, which every processor
    directory must have too (so that a time step picks the same time in all); a processor
    directory without ``constant/polyMesh`` or with other times is a :class:`FormatError`."""
    procs = processor_directories(path)
    if not procs:
        raise FormatError(f"{path}: not a decomposed OpenFOAM case (no processor directories)")
    first = None
    for proc in procs:
        if not (proc / "constant" / "polyMesh").is_dir():
            raise FormatError(f"{path}: {proc.name} has no constant/polyMesh")
        times = [t for t, _ in foam_times(proc)]
        if first is None:
            first = times
        elif times != first:
            raise FormatError(f"{path}: {proc.name} has other time directories than "
                              f"{procs[0].name} ({_times_text(times)} against "
                              f"{_times_text(first)})")
    return first


def _times_text(times: list) -> str:
    return "none" if not times else ", ".join(f"{t:g}" for t in times[:6]) + \
        (", ..." if len(times) > 6 else "")


def foam_times(path) -> list:
    """``[(time, directory), ...]``: the time directories of a case, in increasing time."""
    case = case_directory(path)
    out = []
    try:
        entries = list(case.iterdir())
    except OSError as e:
        raise FormatError(f"{path}: cannot list the case directory {case} "
                          f"({e.strerror or e})") from None
    for entry in entries:
        name = entry.name
        if not re.fullmatch(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?", name):
            continue
        if entry.is_dir():
            out.append((float(name), entry))
    out.sort(key=lambda te: te[0])
    return out


# --- FoamFile parsing -----------------------------------------------------------------------

def _file(path: Path) -> Path:
    """``path`` or ``path.gz``."""
    if path.is_file():
        return path
    gz = path.with_name(path.name + ".gz")
    if gz.is_file():
        return gz
    raise FormatError(f"{path}: no such file")


def _bytes(path: Path) -> bytes:
    try:
        data = path.read_bytes()
    except OSError as e:
        raise FormatError(f"{path}: cannot read ({e.strerror or e})") from None
    if data[:2] == b"\x1f\x8b":
        try:
            d = zlib.decompressobj(16 + zlib.MAX_WBITS)
            out = d.decompress(data, max(len(data), 1) * _GZIP_LIMIT)
            if d.unconsumed_tail:
                raise FormatError(f"{path}: gzip data expands beyond {_GZIP_LIMIT} times its size")
            return out
        except (zlib.error, EOFError, gzip.BadGzipFile) as e:
            raise FormatError(f"{path}: corrupt gzip data ({one_line(e)})") from None
    return data


class FoamFile:
    """One OpenFOAM file: its header and a cursor over its body."""

    def __init__(self, path: Path):
        self.path = path
        self.data = _bytes(path)
        self.pos = 0
        self.header = {}
        self._header()
        self.binary = self.header.get("format", "ascii") == "binary"
        arch = self.header.get("arch", "")
        label = re.search(r"label\s*=\s*(\d+)", arch)
        scalar = re.search(r"scalar\s*=\s*(\d+)", arch)
        order = ">" if "MSB" in arch else "<"
        self.label = np.dtype(f"{order}i{int(label.group(1)) // 8 if label else 4}")
        self.scalar = np.dtype(f"{order}f{int(scalar.group(1)) // 8 if scalar else 8}")
        if self.label.itemsize not in (4, 8) or self.scalar.itemsize not in (4, 8):
            self.fail(f"arch {arch!r}: labels and scalars must be 32 or 64 bits")

    @property
    def cls(self) -> str:
        return self.header.get("class", "")

    def fail(self, message: str):
        raise FormatError(f"{self.path}: {message}")

    # tokens
    def skip(self) -> None:
        data, n = self.data, len(self.data)
        pos = self.pos
        while pos < n:
            c = data[pos]
            if c in _SPACE:
                pos += 1
            elif data.startswith(b"//", pos):
                end = data.find(b"\n", pos)
                pos = n if end < 0 else end + 1
            elif data.startswith(b"/*", pos):
                end = data.find(b"*/", pos + 2)
                pos = n if end < 0 else end + 2
            else:
                break
        self.pos = pos

    def token(self) -> bytes:
        self.skip()
        data, pos = self.data, self.pos
        if pos >= len(data):
            return b""
        c = data[pos:pos + 1]
        if c in (b"(", b")", b"{", b"}", b"[", b"]", b";"):
            self.pos = pos + 1
            return c
        if c == b'"':
            end = data.find(b'"', pos + 1)
            if end < 0:
                self.fail("unterminated string")
            self.pos = end + 1
            return data[pos:end + 1]
        end = pos
        n = len(data)
        while end < n and data[end] not in _SPACE and data[end] not in _PUNCT:
            if data.startswith(b"//", end) or data.startswith(b"/*", end):
                break
            end += 1
        self.pos = end
        return data[pos:end]

    def peek(self) -> bytes:
        pos = self.pos
        t = self.token()
        self.pos = pos
        return t

    def expect(self, want: bytes) -> None:
        t = self.token()
        if t != want:
            self.fail(f"expected {want.decode()!r}, found {_show(t)}")

    def _header(self) -> None:
        pos = self.pos
        if self.token() != b"FoamFile":
            self.pos = pos  # no header: ascii
            return
        self.expect(b"{")
        for _ in range(1000):
            key = self.token()
            if key == b"}":
                return
            if not key:
                self.fail("the FoamFile header does not end")
            value = []
            while True:
                t = self.token()
                if t in (b";", b""):
                    break
                if t == b"}":
                    self.fail("an entry of the FoamFile header does not end with ';'")
                value.append(t.strip(b'"'))
            self.header[_text(key)] = _text(b" ".join(value))
        self.fail("the FoamFile header does not end")

    def skip_entry(self) -> None:
        """Skip the value of a dictionary entry, up to its ';' or its '{...}' block."""
        depth = 0
        for _ in range(len(self.data)):
            t = self.token()
            if not t:
                return
            if t in (b"{", b"(", b"["):
                depth += 1
            elif t in (b"}", b")", b"]"):
                depth -= 1
                if depth <= 0 and t == b"}":
                    return
            elif t == b";" and depth == 0:
                return

    # lists
    def count(self) -> int:
        t = self.token()
        if not t.isdigit():
            self.fail(f"expected a list size, found {_show(t)}")
        n = int(t)
        if n > _MAX_ENTRIES:
            self.fail(f"list of {n:,} entries (more than {_MAX_ENTRIES:,})")
        return n

    def _binary(self, n: int, width: int, dtype) -> np.ndarray:
        nbytes = n * width * dtype.itemsize
        start = self.pos
        if start + nbytes > len(self.data):
            self.fail(f"binary list of {n:,} entries runs past the end of the file")
        arr = np.frombuffer(self.data, dtype=dtype, count=n * width, offset=start)
        self.pos = start + nbytes
        self.expect(b")")
        return arr.astype(dtype.newbyteorder("="))

    def _close(self) -> int:
        """The position of the ')' closing the list whose '(' was just read."""
        arr = np.frombuffer(self.data, np.uint8, offset=self.pos)
        depth = np.cumsum((arr == 40).astype(np.int64) - (arr == 41))
        below = np.flatnonzero(depth < 0)
        if not below.size:
            self.fail("a list does not end")
        return self.pos + int(below[0])

    def numbers(self, width: int, integer: bool) -> np.ndarray:
        """A list of scalars (``width`` 1), vectors or tensors (``width`` > 1) or labels."""
        dtype = self.label if integer else self.scalar
        if self.peek() == b"(":  # no size given
            self.token()
            n = None
        else:
            n = self.count()
            t = self.token()
            if t == b"{":  # uniform list: N{value}
                value = self._value(width, integer, b"}")
                return np.tile(value, (n, 1)).reshape(n, width) if width > 1 else \
                    np.full(n, value[0], dtype=np.int64 if integer else np.float64)
            if t != b"(":
                self.fail(f"expected '(' after the list size, found {_show(t)}")
            if self.binary and n:
                arr = self._binary(n, width, dtype)
                arr = arr.astype(np.int64 if integer else np.float64)
                return arr.reshape(n, width) if width > 1 else arr
        if n is not None and n * width * 2 > len(self.data) - self.pos + 2:
            self.fail(f"a list of {n:,} entries is longer than the rest of the file")
        end = self._close()
        body = self.data[self.pos:end]
        self.pos = end + 1
        if width > 1:
            body = body.replace(b"(", b" ").replace(b")", b" ")
        try:
            arr = np.array(body.split(), dtype=np.int64 if integer else np.float64)
        except (ValueError, OverflowError):
            self.fail("a list holds entries that are not numbers")
        if n is None:
            n = arr.size // width
        if arr.size != n * width:
            self.fail(f"a list of {n:,} entries holds {arr.size:,} numbers, expected "
                      f"{n * width:,}")
        return arr.reshape(n, width) if width > 1 else arr

    def _value(self, width: int, integer: bool, end: bytes) -> np.ndarray:
        values = []
        for _ in range(width + 4):
            t = self.token()
            if t in (end, b""):
                break
            if t not in (b"(", b")"):
                values.append(t)
        try:
            arr = np.array(values, dtype=np.int64 if integer else np.float64)
        except (ValueError, OverflowError):
            self.fail(f"uniform value {_show(b' '.join(values))} is not {width} number(s)")
        if arr.size != width:
            self.fail(f"uniform value has {arr.size} components, expected {width}")
        return arr

    def faces(self) -> tuple:
        """``(offsets, labels)`` of a faceList (``n(a b c ...)`` entries) or a
        faceCompactList (two label lists)."""
        if self.cls == "faceCompactList" or (self.binary and self.cls != "faceList"):
            offsets = self.numbers(1, True)
            labels = self.numbers(1, True)
            if offsets.size == 0:
                return np.zeros(1, np.int64), labels
            if offsets[0] != 0 or offsets[-1] != labels.size or np.any(np.diff(offsets) < 0):
                self.fail("face offsets do not run from 0 to the number of face labels")
            return offsets.astype(np.int64), labels
        if self.binary:
            self.fail("binary faceList files of this form are not read (write the case "
                      "as ascii, or with faceCompactList)")
        n = self.count()
        t = self.token()
        if t != b"(":
            self.fail(f"expected '(' after the face count, found {_show(t)}")
        end = self._close()
        body = self.data[self.pos:end]
        self.pos = end + 1
        found = re.findall(rb"(\d+)\s*\(([^()]*)\)", body)
        if len(found) != n:
            self.fail(f"{len(found):,} faces for the face count {n:,}")
        counts = np.array([int(c) for c, _ in found], dtype=np.int64)
        try:
            labels = np.array(b" ".join(b for _, b in found).split(), dtype=np.int64)
        except (ValueError, OverflowError):
            self.fail("a face holds entries that are not point labels")
        if labels.size != counts.sum():
            self.fail("a face's point count does not match its points")
        return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), labels

    def find(self, key: bytes) -> bool:
        """Move past the top-level entry ``key`` (False if the file has none)."""
        for _ in range(100000):
            t = self.token()
            if not t:
                return False
            if t == key:
                return True
            if t in (b"{", b"(", b"["):
                self.pos -= 1
                self.skip_entry()
            else:
                self.skip_entry()
        return False


def _text(b: bytes) -> str:
    return printable(b.decode("utf-8", "replace"), 120)


def _show(t: bytes) -> str:
    return repr(_text(t[:40])) if t else "the end of the file"


def _read_foam(path: Path, work):
    """``work(FoamFile(path))`` with any failure as one FormatError naming the file."""
    try:
        return work(FoamFile(path))
    except PbvrError:
        raise
    except MemoryError:
        raise FormatError(f"{path}: malformed OpenFOAM file (sizes beyond memory)") from None
    except MALFORMED + (RecursionError,) as e:
        raise FormatError(f"{path}: malformed OpenFOAM file ({one_line(e)})") from None


# --- the mesh -------------------------------------------------------------------------------

def _poly_mesh(case: Path, time_dir: Path | None):
    """``(points, face offsets, face labels, owner, neighbour, patches)``."""
    mesh_dir = case / "constant" / "polyMesh"
    if time_dir is not None and ((time_dir / "polyMesh" / "points").is_file() or
                                 (time_dir / "polyMesh" / "points.gz").is_file()):
        points_file = _file(time_dir / "polyMesh" / "points")
    else:
        points_file = _file(mesh_dir / "points")
    points = _read_foam(points_file, lambda f: f.numbers(3, False))
    faces_file = _file(mesh_dir / "faces")
    offsets, labels = _read_foam(faces_file, lambda f: f.faces())
    owner_file = _file(mesh_dir / "owner")
    owner = _read_foam(owner_file, lambda f: f.numbers(1, True))
    try:
        neighbour_file = _file(mesh_dir / "neighbour")
        neighbour = _read_foam(neighbour_file, lambda f: f.numbers(1, True))
    except FormatError:
        if (mesh_dir / "neighbour").exists() or (mesh_dir / "neighbour.gz").exists():
            raise
        neighbour = np.zeros(0, np.int64)
    n_faces = offsets.size - 1
    if labels.size and (labels.min() < 0 or labels.max() >= len(points)):
        raise FormatError(f"{faces_file}: point labels outside 0..{len(points) - 1}")
    if owner.size != n_faces:
        raise FormatError(f"{owner_file}: {owner.size:,} owners for {n_faces:,} faces")
    if neighbour.size > n_faces:
        raise FormatError(f"{mesh_dir / 'neighbour'}: {neighbour.size:,} neighbours for "
                          f"{n_faces:,} faces")
    if np.any(np.diff(offsets) < 3):
        raise FormatError(f"{faces_file}: a face has fewer than 3 points")
    patches = []
    boundary = mesh_dir / "boundary"
    if boundary.is_file() or (mesh_dir / "boundary.gz").is_file():
        patches = _read_foam(_file(boundary), _patches)
    return points, offsets, labels, owner, neighbour, patches


def cell_zones(mesh_dir: Path, n_cells: int) -> dict:
    """``{name: cell labels}`` of ``polyMesh/cellZones`` (empty without the file): each zone's
    ``cellLabels`` list (ASCII or binary), checked against the case's ``n_cells`` cells."""
    path = mesh_dir / "cellZones"
    if not (path.is_file() or (mesh_dir / "cellZones.gz").is_file()):
        return {}

    def work(f: FoamFile) -> dict:
        out = {}
        for name, tokens in _entries(f, "zone"):
            labels = np.zeros(0, np.int64)
            for t, depth in tokens:
                if depth == 1 and t == b"cellLabels":
                    if f.peek().startswith(b"List"):
                        f.token()
                    labels = np.asarray(f.numbers(1, True), np.int64)
            if labels.size and (labels.min() < 0 or labels.max() >= n_cells):
                f.fail(f"zone {_text(name)} names cells outside 0..{n_cells - 1}")
            out[printable(_text(name.strip(b'"')), 80)] = labels
        return out

    return _read_foam(_file(path), work)


def _entries(f: FoamFile, what: str):
    """The ``NAME { ... }`` entries of a list file (``boundary``, ``cellZones``): yields
    ``(name, tokens)``, ``tokens`` an iterator of ``(token, depth)`` over the entry's body
    (braces left out, depth 1 at its top level), read from ``f`` as it is consumed (a caller
    may read a value with ``f`` in between); what the caller leaves of an entry is skipped."""
    if f.peek() != b"(":
        f.count()
    f.expect(b"(")
    for _ in range(100000):
        name = f.token()
        if name == b")" or not name:
            return
        f.expect(b"{")

        def body(name=name):
            depth = 1
            while True:
                t = f.token()
                if not t:
                    f.fail(f"{what} {_text(name)} does not end")
                if t == b"{":
                    depth += 1
                elif t == b"}":
                    depth -= 1
                    if depth == 0:
                        return
                else:
                    yield t, depth

        tokens = body()
        yield name, tokens
        for _ in tokens:
            pass


class Patch(tuple):
    """A boundary patch, ``(name, type, nFaces)``, with its ``groups`` (``inGroups``: the
    names a field's boundaryField may give its entry under, such as ``wall``)."""

    groups: tuple = ()


def _patches(f: FoamFile) -> list:
    """``[Patch((name, type, nFaces)), ...]`` of a boundary file."""
    out = []
    for name, tokens in _entries(f, "patch"):
        entries = {}
        key, value = None, []
        for t, depth in tokens:
            if depth != 1:
                continue
            if t == b";":
                if key is not None:
                    entries[key] = b" ".join(value)
                key, value = None, []
            elif key is None:
                key = _text(t)
            else:
                value.append(t)
        n = entries.get("nFaces", b"0")
        patch = Patch((_text(name.strip(b'"')), _text(entries.get("type", b"")),
                       int(n) if n.isdigit() else 0))
        # inGroups List<word> 2(wall walls) (its parentheses at depth 1 too).
        words = re.sub(rb"^\s*(List<word>)?\s*\d*\s*", b"", entries.get("inGroups", b""))
        patch.groups = tuple(_text(w) for w in words.replace(b"(", b" ").replace(b")", b" ").split())
        out.append(patch)
    return out


def patch_faces(patches, offsets, labels, n_internal: int) -> dict:
    """The faces of each boundary patch as polygons of case points: ``{name: (face offsets,
    point labels)}``. Boundary faces follow the internal ones, patch after patch in the order
    of the boundary file (OpenFOAM's layout), so patch ``k`` holds the ``nFaces`` faces after
    those of the patches before it."""
    out = {}
    first = int(n_internal)
    n_faces = len(offsets) - 1
    for name, _kind, n in patches:
        a, b = first, min(first + int(n), n_faces)
        first += int(n)
        if b <= a:
            continue
        lo, hi = int(offsets[a]), int(offsets[b])
        out[name] = (np.asarray(offsets[a:b + 1], dtype=np.int64) - lo,
                     np.asarray(labels[lo:hi], dtype=np.int64))
    return out


def _field(path: Path, n_cells: int):
    """``(name, values, boundary)`` of a volume field file, or None for another kind of file;
    ``boundary``: its ``boundaryField`` (:func:`_boundary_field`), None where it cannot be
    read (the points on the patches then take their cells' mean)."""
    def work(f: FoamFile):
        width = FIELD_CLASSES.get(f.cls)
        if width is None:
            return None
        name = f.header.get("object") or path.name.removesuffix(".gz")
        if not f.find(b"internalField"):
            f.fail("no internalField")
        kind = f.token()
        uniform = None
        if kind == b"uniform":
            uniform = f._value(width, False, b";")
            arr = np.tile(uniform, (n_cells, 1)) if width > 1 else np.full(n_cells, uniform[0])
        elif kind == b"nonuniform":
            f.token()  # List<scalar>, List<vector>, ...
            arr = f.numbers(width, False)
            if f.peek() == b";":
                f.token()
        else:
            f.fail(f"internalField is {_show(kind)}, expected uniform or nonuniform")
        if arr.shape[0] != n_cells:
            f.fail(f"internalField has {arr.shape[0]:,} values for {n_cells:,} cells")
        try:
            boundary = _boundary_field(f, width, uniform)
        except FormatError:
            boundary = None
        return printable(name, 80), np.asarray(arr, dtype=np.float64), boundary
    return _read_foam(path, work)


def _boundary_field(f: FoamFile, width: int, uniform) -> dict:
    """The ``boundaryField`` of a field file, from ``f``'s cursor: ``{patch key: (type,
    value)}``, the key a patch name or a quoted pattern (``"(inlet|outlet)"``), ``value`` the
    patch's ``value`` entry as rows (one row: uniform) or None without one (a ``$internalField``
    value is the internal field's uniform value, else None). Other entries are skipped."""
    if not f.find(b"boundaryField"):
        return {}
    f.expect(b"{")
    out = {}
    for _ in range(100000):
        key = f.token()
        if key in (b"}", b""):
            return out
        if key.startswith(b"#"):  # #include "file", #includeEtc ...: not followed
            f.token()
            continue
        at = f.pos
        if f.token() != b"{":  # e.g. a patch given as `name $other;`: not followed
            f.pos = at
            f.skip_entry()
            continue
        kind, value = None, None
        while True:
            t = f.token()
            if t == b"}":
                break
            if not t:
                f.fail("boundaryField does not end")
            if t.startswith(b"#"):  # a directive (#include "file", #remove x): its argument
                f.token()
                continue
            if t == b"type":
                kind = _text(f.token())
                f.skip_entry()
            elif t == b"value":
                how = f.token()
                if how == b"uniform":
                    value = f._value(width, False, b";").reshape(1, width)
                elif how == b"nonuniform":
                    f.token()  # List<scalar>, ...
                    value = np.asarray(f.numbers(width, False), np.float64).reshape(-1, width)
                    f.skip_entry()
                else:
                    if how == b"$internalField" and uniform is not None:
                        value = np.asarray(uniform, np.float64).reshape(1, width)
                    if how != b";":
                        f.skip_entry()
            else:
                _skip_value(f)
        out[key] = (kind, value)
    return out


def _skip_value(f: FoamFile) -> None:
    """Skip an entry's value, a verbatim block (``code #{ ... #};``, whose C++ may hold any
    braces and semicolons) as one."""
    f.skip()
    if f.data.startswith(b"#{", f.pos):
        end = f.data.find(b"#}", f.pos + 2)
        if end < 0:
            f.fail("a #{ block does not end")
        f.pos = end + 2
        if f.peek() == b";":
            f.token()
        return
    f.skip_entry()


def _fields(time_dir: Path, n_cells: int, boundary: dict | None = None) -> dict:
    """The volume fields of a time directory, ``{name: values per cell}``; with ``boundary``
    (a dict) their ``boundaryField`` entries too, ``{name: entries}``."""
    out = {}
    try:
        entries = sorted(time_dir.iterdir(), key=lambda e: (e.name.lower(), e.name))
    except OSError as e:
        raise FormatError(f"{time_dir}: cannot list ({e.strerror or e})") from None
    for entry in entries:
        if not entry.is_file() or entry.name.startswith("."):
            continue
        head = _head(entry)
        cls = re.search(rb"class\s+(\w+)\s*;", head)
        if not cls or cls.group(1).decode() not in FIELD_CLASSES:
            continue
        got = _field(entry, n_cells)
        if got is not None:
            name, arr, bf = got
            out[name] = arr
            if boundary is not None:
                boundary[name] = bf
    return out


def _physical(kind: str) -> bool:
    """Whether a patch of this ``boundary`` type gives its points their values (ParaView's
    reader: ``patch``, ``wall`` and the ``...Wall`` types; not the constraint types ``empty``,
    ``symmetry``, ``symmetryPlane``, ``wedge``, ``cyclic``, nor ``processor`` or the other
    ``mapped...`` and coupled types)."""
    return kind in ("patch", "wall") or kind.endswith("Wall")


def _patch_entry(entries: dict, name: str, groups=()):
    """The boundaryField entry of patch ``name``: its own, else that of one of its ``groups``
    (``inGroups``), else the last quoted pattern that matches it (OpenFOAM's order), else
    None."""
    got = entries.get(name.encode())
    if got is not None:
        return got
    for group in groups:
        got = entries.get(group.encode())
        if got is not None:
            return got
    for key in reversed(list(entries)):
        if key.startswith(b'"') and key.endswith(b'"') and len(key) > 1:
            try:
                if re.fullmatch(_text(key[1:-1]), name):
                    return entries[key]
            except re.error:
                continue
    return None


def boundary_face_values(patches, entries: dict, cell_values, owner, n_internal: int) -> tuple:
    """``(faces, values)``: the faces of the physical patches (:func:`_physical`) and one
    value (row) per face, by the rule of ParaView's OpenFOAM reader: the patch's ``value``
    entry (one row for every face, or one per face), zero for ``noSlip``, else (no value, a
    ``zeroGradient`` patch, an entry that does not fit) the value of the face's cell."""
    faces, values = [], []
    start = n_internal
    for patch in patches:
        name, kind, n = patch
        first, start = start, start + n
        if not n or not _physical(kind) or start > len(owner):  # (a boundary file past the faces)
            continue
        idx = np.arange(first, first + n)
        own = cell_values[owner[idx]]
        entry = _patch_entry(entries, name, getattr(patch, "groups", ()))
        value = None if entry is None else entry[1]
        if entry is not None and entry[0] == "noSlip":
            face = np.zeros_like(own)
        elif value is not None and value.shape[0] in (1, n) and \
                value.shape[1] == (1 if own.ndim == 1 else own.shape[1]):
            face = np.broadcast_to(value if own.ndim > 1 else value[:, 0], own.shape).copy()
        else:
            face = own
        faces.append(idx)
        values.append(face)
    if not faces:
        return np.zeros(0, np.int64), cell_values[:0]
    return np.concatenate(faces), np.concatenate(values)


def _boundary_sums(offsets, labels, faces, values, n: int) -> tuple:
    """``(counts, sums)`` per point of the boundary faces ``faces`` with their ``values``: the
    number of those faces that use it and the sum of their values."""
    lengths = offsets[faces + 1] - offsets[faces]
    at = np.repeat(offsets[faces] - np.concatenate([[0], np.cumsum(lengths)[:-1]]), lengths) + \
        np.arange(int(lengths.sum()))
    pts = labels[at]
    face_of = np.repeat(np.arange(faces.size), lengths)
    counts = np.bincount(pts, minlength=n).astype(np.float64)
    if values.ndim == 1:
        return counts, np.bincount(pts, weights=values[face_of], minlength=n)
    return counts, np.column_stack([np.bincount(pts, weights=values[face_of, k], minlength=n)
                                    for k in range(values.shape[1])])


def _head(path: Path) -> bytes:
    try:
        with open(path, "rb") as fh:
            start = fh.read(4096)
        if start[:2] == b"\x1f\x8b":
            d = zlib.decompressobj(16 + zlib.MAX_WBITS)
            return d.decompress(path.read_bytes(), 4096)
        return start
    except (OSError, zlib.error):
        return b""


# --- point fields ---------------------------------------------------------------------------

#: The suffix of the name under which a case's cell field is kept next to its point field.
CELL_SUFFIX = "@cells"
#: Processor-boundary tables kept (one per processor directory and time).
_TABLE_LIMIT = 4096
_tables: dict = {}


def _incidence(offsets, connectivity, origin, n_case_points: int) -> tuple:
    """``(point, cell)``: every pair of a case point and a case cell that uses it, once (the
    pieces of a split polyhedron are one cell; the added points are left out)."""
    n_cells = int(origin.max()) + 1 if origin.size else 0
    cell_of = np.repeat(origin, np.diff(offsets))
    split = (np.bincount(origin, minlength=n_cells) > 1)[cell_of]
    case_point = connectivity < n_case_points
    simple = case_point & ~split
    pts, cells = [connectivity[simple]], [cell_of[simple]]
    pieces = case_point & split
    if pieces.any():
        key = np.unique(connectivity[pieces] * n_cells + cell_of[pieces])
        pts.append(key // n_cells)
        cells.append(key % n_cells)
    return np.concatenate(pts), np.concatenate(cells)


def _sums(pts, cells, n: int, fields: dict) -> tuple:
    """``(counts, {name: sums})`` over the pairs: per point the number of its cells and the
    sum of their values."""
    counts = np.bincount(pts, minlength=n).astype(np.float64)
    sums = {}
    for name, arr in fields.items():
        if arr.ndim == 1:
            sums[name] = np.bincount(pts, weights=arr[cells], minlength=n)
        else:
            sums[name] = np.column_stack([np.bincount(pts, weights=arr[cells, k], minlength=n)
                                          for k in range(arr.shape[1])])
    return counts, sums


def _surface_points(offsets, labels, n_internal: int) -> np.ndarray:
    """The points on the boundary faces (those after the ``n_internal`` internal faces: every
    patch, processor patches too), sorted. A point that cells of two processor directories
    use lies on the surface of each one's region, so on one of its boundary faces (a
    processor patch, or a case patch where cells touch only at points or edges)."""
    return np.unique(labels[offsets[n_internal]:])


def _coordinate_keys(x: np.ndarray) -> np.ndarray:
    """One comparable key per row of coordinates (bit patterns; -0.0 as 0.0)."""
    x = np.ascontiguousarray(x + 0.0, dtype=np.float64)
    return x.view(np.dtype((np.void, 24))).reshape(-1)


def _processor_table(proc: Path, time_name) -> tuple:
    """``(keys, counts, sums)`` of a processor directory at the points of its boundary faces
    (:func:`_surface_points`): their coordinate keys, and the number and sum of the values of the cells of this
    processor that use each (the cells of a point: the owners and neighbours of its faces).
    Kept per directory, time and file dates."""
    time_dir = proc / time_name if time_name is not None else None
    mesh_dir = proc / "constant" / "polyMesh"
    stamp = []
    for d in (mesh_dir, time_dir, time_dir / "polyMesh" if time_dir else None):
        try:
            stamp += [(e.name, e.stat().st_mtime_ns, e.stat().st_size) for e in d.iterdir()
                      if e.is_file()] if d is not None and d.is_dir() else []
        except OSError:
            pass
    key = (str(proc.resolve()), time_name, tuple(sorted(stamp)))
    held = _tables.get(key)
    if held is not None:
        return held
    if time_dir is not None and not time_dir.is_dir():
        raise FormatError(f"{proc}: no time directory {time_name} (the other processors have it)")
    points, offsets, labels, owner, neighbour, patches = _poly_mesh(proc, time_dir)
    shared = _surface_points(offsets, labels, neighbour.size)
    n_cells = int(max(owner.max() if owner.size else -1,
                      neighbour.max() if neighbour.size else -1)) + 1
    boundary: dict = {}
    fields = _fields(time_dir, n_cells, boundary) if time_dir is not None else {}
    mark = np.zeros(len(points), bool)
    mark[shared] = True
    hit = mark[labels]
    face = np.repeat(np.arange(offsets.size - 1), np.diff(offsets))[hit]
    pts = labels[hit]
    inner = face < neighbour.size
    pair = np.unique(np.concatenate([pts * n_cells + owner[face],
                                     pts[inner] * n_cells + neighbour[face[inner]]]))
    where = np.searchsorted(shared, pair // n_cells)
    counts, sums = _sums(where, pair % n_cells, shared.size, fields)
    # Its physical patches' faces at those points (the patch values of boundary points).
    faced = {name: _boundary_sums(offsets, labels, *boundary_face_values(
                 patches, boundary[name] or {}, fields[name], owner, neighbour.size), len(points))
             for name in fields if boundary.get(name) is not None}
    held = (_coordinate_keys(points[shared]), counts, sums,
            {name: (c[shared], t[shared]) for name, (c, t) in faced.items()})
    if len(_tables) >= _TABLE_LIMIT:
        _tables.clear()
    _tables[key] = held
    return held


def _add_other_processors(case: Path, time_dir, points, offsets, labels, n_internal: int,
                          counts, sums, faced: dict) -> None:
    """Add to ``counts`` and ``sums`` (in place) the cells of the other processor directories
    of the decomposed case that use the points of this one's boundary faces (matched by their
    coordinates, bit for bit: decomposePar copies them from the case), and to ``faced``
    (``{name: (counts, sums)}`` of the physical patches' faces) their patch faces there."""
    others = [p for p in processor_directories(case.parent) if p.name != case.name]
    shared = _surface_points(offsets, labels, n_internal)
    if not others or not shared.size:
        return
    time_name = time_dir.name if time_dir is not None else None
    tables = [_processor_table(p, time_name) for p in others]
    for p, (_, _, other, _) in zip(others, tables):
        missing = [name for name in sums if name not in other]
        if missing:
            raise FormatError(f"{p}: no field {missing[0]} at time {time_name} "
                              f"({case.name} has it)")
    keys = np.concatenate([_coordinate_keys(points[shared])] + [t[0] for t in tables])
    _, group = np.unique(keys, return_inverse=True)
    group = group.reshape(-1)
    mine, rest = group[:shared.size], group[shared.size:]
    n = int(group.max()) + 1

    def add(total, other):
        if total.ndim == 1:
            total[shared] += np.bincount(rest, weights=other, minlength=n)[mine]
        else:
            for k in range(total.shape[1]):
                total[shared, k] += np.bincount(rest, weights=other[:, k], minlength=n)[mine]

    add(counts, np.concatenate([t[1] for t in tables]))
    for name, total in sums.items():
        add(total, np.concatenate([t[2][name] for t in tables]))
    for name, (c, total) in faced.items():
        # (A processor whose field file has no readable boundaryField adds no patch faces.)
        width = total.shape[1:]
        add(c, np.concatenate([t[3][name][0] if name in t[3] else np.zeros(len(t[0]))
                               for t in tables]))
        add(total, np.concatenate([t[3][name][1] if name in t[3] else np.zeros((len(t[0]),) + width)
                                   for t in tables]))


def point_fields(case: Path, time_dir, mesh: Mesh, origin, n_case_points: int, sources: list,
                 fields: dict, offsets, labels, n_internal: int, patches=(), owner=None,
                 boundary: dict | None = None) -> dict:
    """The point fields of a case's cell fields (``fields``: one row per case cell), by
    vtkCellDataToPointData's rule, which ParaView's OpenFOAM reader applies by default: each
    case point takes the plain mean of the values of the case cells that use it (each cell
    once: the pieces of a split polyhedron are one cell), ``v_p = sum_{c ni p} v_c / #{c ni p}``;
    a point no cell uses takes 0. The points the split of polyhedra adds take the mean of the
    point values of the points they are the centre of.

    ``offsets``, ``labels``: the case's faces, the first ``n_internal`` internal. In a processor
    directory of a decomposed case the cells of the other processor directories that use the
    points of its boundary faces count too, so the points on the
    processor boundaries take the values of the undecomposed case from both sides (equal up to
    the rounding of the sums' order).

    A point on the faces of physical patches (``patches``, ``owner``: the case's; ``boundary``:
    each field's ``boundaryField``, :func:`_boundary_field`) takes instead the plain mean of
    those faces' values (:func:`boundary_face_values`), as ParaView's reader does: a
    ``fixedValue`` wall shows its value at the wall, a ``zeroGradient`` outlet the values of
    its cells' faces. A field whose boundaryField cannot be read keeps the cells' mean there."""
    n = mesh.n_points
    pts, cells = _incidence(mesh.offsets, mesh.connectivity, origin, n_case_points)
    counts, sums = _sums(pts, cells, n_case_points, fields)
    faced = {}
    if owner is not None:
        for name, arr in fields.items():
            entries = (boundary or {}).get(name)
            if entries is not None:
                faced[name] = _boundary_sums(offsets, labels, *boundary_face_values(
                    patches, entries, arr, owner, n_internal), n_case_points)
    if re.fullmatch(r"processor\d+", case.name):
        _add_other_processors(case, time_dir, mesh.points, offsets, labels, n_internal, counts,
                              sums, faced)
    out = {}
    divisor = np.maximum(counts, 1.0)
    flat = np.concatenate([np.asarray(s, np.int64) for s in sources]) if sources else \
        np.zeros(0, np.int64)
    lengths = np.array([len(s) for s in sources], np.int64)
    added = np.repeat(np.arange(len(sources)), lengths)
    for name, total in sums.items():
        values = total / (divisor if total.ndim == 1 else divisor[:, None])
        if name in faced:
            c, t = faced[name]
            on = c > 0
            values[on] = t[on] / (c[on] if t.ndim == 1 else c[on, None])
        if n > n_case_points:
            extra = np.empty((n - n_case_points,) + values.shape[1:])
            for k in range(1 if values.ndim == 1 else values.shape[1]):
                col = values if values.ndim == 1 else values[:, k]
                mean = np.bincount(added, weights=col[flat], minlength=len(sources)) / lengths
                if values.ndim == 1:
                    extra[:] = mean
                else:
                    extra[:, k] = mean
            values = np.concatenate([values, extra])
        out[name] = values
    return out


# --- the case -------------------------------------------------------------------------------

def read_openfoam(path, time_step: int | None = None) -> Mesh:
    """The mesh of an OpenFOAM case (a directory or its ``.foam`` file) with the cell fields
    of ``time_step`` (default: the last time directory)."""
    from .cells import mesh_from_vtk

    path = Path(path)
    case = case_directory(path)
    if not (case / "constant" / "polyMesh").is_dir():
        if processor_directories(case):
            raise FormatError(f"{path}: a decomposed case (processor directories, no "
                              f"constant/polyMesh): read it with pbvr.read or pbvr.read_pieces")
        raise FormatError(f"{path}: not an OpenFOAM case (no constant/polyMesh in {case})")
    times = foam_times(case)
    meta = {"format": "OpenFOAM", "time_steps": len(times), "times": [t for t, _ in times]}
    time_dir = None
    if times:
        n = len(times)
        s = -1 if time_step is None else int(time_step)
        if not -n <= s < n:
            raise OptionError(f"{path}: time step {s} out of range; the case has {n} "
                              f"(0..{n - 1}, or -1 for the last)")
        k = s % n
        time_dir = times[k][1]
        meta.update(time_step=k, time=times[k][0])
    elif time_step not in (None, 0, -1):
        raise OptionError(f"{path}: time step {time_step} out of range; the case has no time "
                          f"directories")
    points, offsets, labels, owner, neighbour, patches = _poly_mesh(case, time_dir)
    where = str(case / "constant" / "polyMesh")
    pts, types, cell_offsets, conn, origin, (split, pieces), sources = \
        build_cells(points, offsets, labels, owner, neighbour, where)
    n_cells = int(origin.max()) + 1 if origin.size else 0
    boundary: dict = {}
    fields = _fields(time_dir, n_cells, boundary) if time_dir is not None else {}
    cell_data = {name + CELL_SUFFIX: arr[origin] for name, arr in fields.items()}
    mesh = mesh_from_vtk(pts, types, cell_offsets, conn, {}, cell_data, source=str(path))
    if fields:
        mesh.point_data.update(point_fields(case, time_dir, mesh, origin, len(points), sources,
                                            fields, offsets, labels, neighbour.size, patches,
                                            owner, boundary))
    mesh.original_cells = origin
    meta["patches"] = patches
    mesh.sets = {"patches": patch_faces(patches, offsets, labels, neighbour.size)}
    # Cell zones, as mesh cells (a split polyhedron's pieces belong to its zones).
    zones = cell_zones(case / "constant" / "polyMesh", n_cells)
    if zones:
        mesh.sets["cell_zones"] = {name: np.flatnonzero(np.isin(origin, cells))
                                   for name, cells in zones.items()}
        meta["zones"] = [{"name": name, "type": "cellZone", "cells": int(c.size)}
                         for name, c in mesh.sets["cell_zones"].items()]
    if split:
        meta["split_cells"] = (split, pieces)
        meta["centre_points"] = int(len(pts) - len(points))
    mesh.metadata = meta
    return mesh


def joined_patches(pieces) -> dict:
    """The boundary patches of a decomposed case's processors as patches of their joined mesh
    (points not merged: piece ``k``'s labels shifted by the points of the pieces before it),
    each the union of the processors' shares in processor order; the ``processor`` patches
    (the faces between processors) are left out."""
    out = {}
    base = 0
    for p in pieces:
        kinds = {name: kind for name, kind, _ in (getattr(p, "metadata", None) or {}).get("patches", [])}
        for name, (offsets, labels) in ((getattr(p, "sets", None) or {}).get("patches", {})).items():
            if kinds.get(name) == "processor":
                continue
            o, lab = out.get(name, (np.zeros(1, np.int64), np.zeros(0, np.int64)))
            out[name] = (np.concatenate([o, np.asarray(offsets[1:], np.int64) + lab.size]),
                         np.concatenate([lab, np.asarray(labels, np.int64) + base]))
        base += p.n_points
    return out
