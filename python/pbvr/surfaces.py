"""Surfaces drawn in the same ensemble as the volume (the paper's Fig. 8).

A :class:`Surface` is a triangle mesh with an opacity ``alpha`` and a colour: a fixed RGB, or
(``colour=None``) the transfer function's colour map of its per-vertex ``scalars``. It is an
opacity step on every ray that crosses it (docs/CONVENTIONS.md item 22): the renderer draws
it per pixel into every member, the reference renderer crosses it on the pixel's ray.

Where surfaces come from:

- :func:`boundary`: the mesh's external faces (faces no other cell shares, matched by their
  corner nodes), tessellated on the cells' own maps (quadratic and non-planar bilinear faces
  come out curved; ``subdivisions`` per face edge, default 1 for linear triangles, 2 with
  bilinear quadrilaterals, 4 with quadratic faces), watertight, with outward normals;
- :func:`side_set`: the faces of an Exodus side set, tessellated the same way;
- :func:`isosurface`: ``S = value`` by marching tetrahedra in each cell's reference domain,
  normals ``grad S / |grad S|``;
- :func:`plane_section`: the cut face of a clip plane, coloured by the field;
- :func:`read_surface`: STL, OBJ, PLY, OFF (through meshio), legacy ``.vtk`` POLYDATA and VTK
  XML ``.vtp`` files.

The geometry is computed by pbvr-core (``crates/pbvr-core/src/surface/boundary.rs`` and
``isosurface.rs``, where the maths is written out).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from . import _core
from .errors import FieldError, FormatError, OptionError


@dataclass
class Surface:
    #: (n, 3) float64 world coordinates of the vertices.
    positions: np.ndarray
    #: (m, 3) uint32 vertex indices of the triangles.
    triangles: np.ndarray
    #: (n, 3) float32 per-vertex normals, or None (each triangle shaded with its plane's normal).
    normals: np.ndarray | None = None
    #: (n,) float32 per-vertex scalars (the field, or the colour field), or None.
    scalars: np.ndarray | None = None
    #: Opacity in [0, 1].
    alpha: float = 1.0
    #: RGB in [0, 1], or None: coloured by ``scalars`` through the colour map.
    colour: tuple | None = (1.0, 1.0, 1.0)
    #: What it is, for messages and ``pbvr info`` ("boundary", "isosurface 0.5", a file name).
    name: str = "surface"

    def __post_init__(self):
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64).reshape(-1, 3)
        self.triangles = np.ascontiguousarray(self.triangles, dtype=np.uint32).reshape(-1, 3)
        if self.normals is not None:
            self.normals = np.ascontiguousarray(self.normals, dtype=np.float32).reshape(-1, 3)
        if self.scalars is not None:
            self.scalars = np.ascontiguousarray(self.scalars, dtype=np.float32).reshape(-1)
        if self.colour is not None:
            self.colour = tuple(float(c) for c in self.colour)
            if len(self.colour) != 3:
                raise ValueError(f"{self.name}: a surface colour is three numbers (RGB), got {self.colour}")
        if not 0.0 <= float(self.alpha) <= 1.0:
            raise ValueError(f"{self.name}: a surface opacity must be in [0, 1], got {self.alpha}")
        self.alpha = float(self.alpha)

    @property
    def n_triangles(self) -> int:
        return int(self.triangles.shape[0])

    def with_style(self, alpha: float | None = None, colour=..., name: str | None = None) -> "Surface":
        """The same geometry with another opacity, colour or name."""
        return Surface(self.positions, self.triangles, self.normals, self.scalars,
                       self.alpha if alpha is None else alpha,
                       self.colour if colour is ... else colour,
                       self.name if name is None else name)


def _from_core(d: dict, name: str) -> Surface:
    """A :class:`Surface` of a core result, coloured by its scalars when it has them."""
    scalars = d.get("scalars")
    return Surface(d["positions"], d["triangles"], d.get("normals"), scalars,
                   colour=None if scalars is not None else (1.0, 1.0, 1.0), name=name)


def _field_key(mesh, field: str | None):
    return None if field is None else mesh.core(field)[0]


def boundary(mesh, field: str | None = None, *, subdivisions: int | None = None,
             threads: int = 0) -> Surface:
    """The boundary of ``mesh``: its external faces tessellated on the cells' maps, with
    outward normals and, when ``field`` is given, the field's values as scalars (coloured by
    the colour map; white otherwise). ``subdivisions`` per face edge (1 to 64); by default the
    largest the faces need (1 linear triangles, 2 bilinear quadrilaterals, 4 quadratic faces),
    one for all faces so that they meet exactly along shared edges."""
    handle = mesh.core()
    key = _field_key(mesh, field)
    d = _core.boundary_surface(handle, field=key, subdivisions=_subdivisions(subdivisions),
                               threads=int(threads))
    return _from_core(d, "boundary")


def _subdivisions(n):
    if n is None:
        return None
    if isinstance(n, bool) or int(n) != n or not 1 <= int(n) <= 64:
        raise OptionError(f"face subdivisions must be an integer from 1 to 64, got {n!r}")
    return int(n)


def external_faces(mesh, *, threads: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(cells, faces)``: the external faces of ``mesh`` as cell indices and local face
    numbers (local face ``k`` is the Exodus side ``k + 1`` of the cell's element type)."""
    return _core.external_faces(mesh.core(), threads=int(threads))


def boundary_of_pieces(pieces_of, field: str | None = None, *, subdivisions: int | None = None,
                       threads: int = 0, progress=None) -> Surface:
    """The boundary of a mesh given as pieces (``pieces_of()`` a fresh iterator of meshes, as
    :func:`pbvr.pipeline.sample_pieces` takes): the external faces of the pieces that no other
    piece has, matched by their corner coordinates (pieces repeat the points they share), then
    tessellated piece by piece with one subdivision count for all (the largest any kept face
    needs, as :func:`boundary` chooses it for one mesh). The pieces are read twice; memory is
    96 bytes per external face of every piece, then the surface."""
    cells, faces, keys, types = [], [], [], []
    for k, piece in enumerate(pieces_of()):
        c, f, key = _core.external_face_keys(piece.core(), threads=int(threads))
        cells.append(c)
        faces.append(f)
        keys.append(key)
        types.append(np.asarray(piece.cell_types)[c])
        if progress:
            progress(f"boundary: piece {k + 1}, {c.size:,} external faces")
    if not keys:
        raise OptionError("no pieces to take the boundary of")
    allkeys = np.ascontiguousarray(np.concatenate(keys))
    rows = allkeys.view(np.dtype((np.void, allkeys.dtype.itemsize * 12))).reshape(-1)
    _, inverse, counts = np.unique(rows, return_inverse=True, return_counts=True)
    once = counts[inverse.reshape(-1)] == 1
    ends = np.cumsum([0] + [c.size for c in cells])
    kept = [once[a:b] for a, b in zip(ends[:-1], ends[1:])]
    if subdivisions is None:
        subdivisions = subdivisions_needed(np.concatenate([t[m] for t, m in zip(types, kept)]),
                                           np.concatenate([f[m] for f, m in zip(faces, kept)]))
    parts = []
    for k, piece in enumerate(pieces_of()):
        if kept[k].any():
            parts.append(faces_surface(piece, cells[k][kept[k]], faces[k][kept[k]], field,
                                       subdivisions=subdivisions, threads=threads))
    return join_surfaces(parts, "boundary")


def subdivisions_needed(types, faces) -> int:
    """The subdivisions per face edge that external faces of cell types ``types`` (VTK codes)
    and local face numbers ``faces`` need, as :func:`boundary` chooses them: 4 for quadratic
    cells, 2 for bilinear quadrilaterals, 1 for linear triangles only."""
    types, faces = np.asarray(types), np.asarray(faces)
    quads = np.zeros(types.size, bool)
    for code, local in _QUAD_FACES.items():
        sel = types == code
        quads[sel] = np.isin(faces[sel], local)
    return 4 if np.isin(types, (24, 25)).any() else 2 if quads.any() else 1


def join_surfaces(parts: list, name: str) -> Surface:
    """One surface of several (vertices renumbered; normals and scalars kept where every part
    has them)."""
    if not parts:
        return Surface(np.zeros((0, 3)), np.zeros((0, 3), np.uint32), name=name)
    offsets = np.cumsum([0] + [len(p.positions) for p in parts])
    both = lambda attr: None if any(getattr(p, attr) is None for p in parts) else \
        np.concatenate([getattr(p, attr) for p in parts])  # noqa: E731
    return Surface(np.concatenate([p.positions for p in parts]),
                   np.concatenate([p.triangles.astype(np.int64) + o for p, o in zip(parts, offsets)]),
                   both("normals"), both("scalars"), parts[0].alpha, parts[0].colour, name)


def faces_surface(mesh, cells, faces, field: str | None = None, *,
                  subdivisions: int | None = None, name: str = "faces",
                  threads: int = 0) -> Surface:
    """The faces ``(cells[i], faces[i])`` (local face numbers, Exodus side - 1) tessellated as
    :func:`boundary` tessellates external faces."""
    cells = np.ascontiguousarray(cells, dtype=np.int64).reshape(-1)
    faces = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1)
    d = _core.face_surface(mesh.core(), cells=cells, faces=faces, field=_field_key(mesh, field),
                           subdivisions=_subdivisions(subdivisions), threads=int(threads))
    return _from_core(d, name)


def side_set(mesh, name: str, field: str | None = None, *, subdivisions: int | None = None,
             threads: int = 0) -> Surface:
    """The faces of the Exodus side set ``name`` (``mesh.sets["side_sets"][name] = (cell
    indices, side numbers 1..)``), tessellated on the cells' maps. Sides of blocks pbvr does
    not read (cell index -1) are left out."""
    sets = (getattr(mesh, "sets", None) or {}).get("side_sets", {})
    if name not in sets:
        known = ", ".join(repr(n) for n in sets) or "none"
        raise OptionError(f"{mesh.source}: no side set {name!r} (side sets: {known})")
    cells, sides = (np.asarray(a, dtype=np.int64).reshape(-1) for a in sets[name])
    kept = cells >= 0
    cells, sides = cells[kept], sides[kept]
    if sides.size and sides.min() < 1:
        raise FormatError(f"{mesh.source}: side set {name!r} has side numbers below 1")
    try:
        return faces_surface(mesh, cells, sides - 1, field, subdivisions=subdivisions,
                             name=f"side set {name}", threads=threads)
    except OptionError as e:
        raise FormatError(f"{mesh.source}: side set {name!r}: {e}") from None


def patch(mesh, name: str, field: str | None = None) -> Surface:
    """The faces of the boundary patch ``name`` of an OpenFOAM case
    (``mesh.sets["patches"][name] = (face offsets, point labels)``), each polygon fanned into
    triangles from its first point, flat (each triangle shaded with its plane's normal),
    with the point field ``field`` as scalars when given."""
    sets = (getattr(mesh, "sets", None) or {}).get("patches", {})
    if name not in sets:
        known = ", ".join(repr(n) for n in sets) or "none"
        raise OptionError(f"{mesh.source}: no patch {name!r} (patches: {known})")
    offsets, labels = (np.asarray(a, dtype=np.int64) for a in sets[name])
    sizes = np.diff(offsets)
    if sizes.size and sizes.min() < 3:
        raise FormatError(f"{mesh.source}: patch {name!r} has a face of fewer than 3 points")
    fans = sizes - 2
    face = np.repeat(np.arange(sizes.size), fans)
    k = np.arange(int(fans.sum())) - np.repeat(np.cumsum(fans) - fans, fans) + 1
    start = offsets[:-1][face]
    tri = np.stack([labels[start], labels[start + k], labels[start + k + 1]], axis=1)
    if tri.size and (tri.min() < 0 or tri.max() >= len(mesh.points)):
        raise FormatError(f"{mesh.source}: patch {name!r} names points the mesh does not have")
    used, local = np.unique(tri, return_inverse=True)
    scalars = None
    if field is not None:
        values, where = mesh.scalar(field)
        if where != "point":
            raise OptionError(f"{mesh.source}: patch {name!r} is coloured by a point field; "
                              f"{field!r} lives on cells (use the point field of that name)")
        scalars = np.asarray(values, dtype=np.float32)[used]
    return Surface(np.asarray(mesh.points, dtype=np.float64)[used], local.reshape(-1, 3),
                   None, scalars, name=f"patch {name}")


def isosurface(mesh, field: str, value: float, *, colour_field: str | None = None,
               threads: int = 0) -> Surface:
    """The isosurface ``S = value`` of the point field ``field`` (a cell field has none: a
    :class:`~pbvr.errors.FieldError`), coloured by ``value`` through the colour map, or by
    the field ``colour_field`` (its value at each vertex, interpolated in the cell as the
    particles' colour values are: ``--color-field``)."""
    key, where = mesh.core(field)
    if where == "cell":
        raise FieldError(f"{mesh.source}: field {field!r} is a cell field, constant in each "
                         f"cell: it has no isosurface (use a point field)")
    colour_key = None if colour_field is None else _field_key(mesh, colour_field)
    d = _core.isosurface(mesh.core(), field=key, value=float(value), threads=int(threads),
                         colour_field=colour_key)
    label = f"isosurface {field} = {float(value):g}"
    return _from_core(d, label if colour_field is None else f"{label} coloured by {colour_field}")


def plane_section(mesh, point, normal, field: str | None = None, *,
                  threads: int = 0) -> Surface:
    """The cut face of the plane through ``point`` with normal ``normal`` (a clip plane's
    section), coloured by ``field`` when given."""
    point = _vector(point, "point")
    normal = _vector(normal, "normal")
    d = _core.plane_section(mesh.core(), point=point, normal=normal,
                            field=_field_key(mesh, field), threads=int(threads))
    return _from_core(d, "plane section")


def _vector(v, what: str) -> list:
    try:
        out = [float(c) for c in np.asarray(v, dtype=np.float64).reshape(-1)]
    except (TypeError, ValueError):
        raise OptionError(f"a section plane's {what} is three numbers, got {v!r}") from None
    if len(out) != 3 or not all(np.isfinite(out)):
        raise OptionError(f"a section plane's {what} is three finite numbers, got {v!r}")
    return out


def surfaces_of(mesh, *, threads: int = 0) -> dict:
    """What surfaces ``mesh`` has, for ``pbvr info``: ``{"boundary_faces": n,
    "boundary_triangles": m (what :func:`boundary` makes at the default subdivisions, counted
    without tessellating), "side_sets": {name: sides}}``."""
    cells, faces = external_faces(mesh, threads=threads)
    types = np.asarray(mesh.cell_types)[cells]
    quads = np.zeros(cells.size, bool)
    for code, local in _QUAD_FACES.items():
        sel = types == code
        quads[sel] = np.isin(faces[sel], local)
    n = 4 if np.isin(types, (24, 25)).any() else 2 if quads.any() else 1
    triangles = n * n * (int(cells.size) + int(quads.sum()))
    all_sets = getattr(mesh, "sets", None) or {}
    sets = all_sets.get("side_sets", {})
    patches = all_sets.get("patches", {})
    return {"boundary_faces": int(cells.size), "boundary_triangles": int(triangles),
            "side_sets": {name: int(np.asarray(v[0]).size) for name, v in sets.items()},
            "patches": {name: int(len(v[0]) - 1) for name, v in patches.items()}}


#: Local faces that are quadrilaterals, per VTK cell type (the core's face tables).
_QUAD_FACES = {12: (0, 1, 2, 3, 4, 5), 25: (0, 1, 2, 3, 4, 5), 13: (0, 1, 2), 14: (4,)}


def describe_surfaces(info: dict) -> str:
    """One line of :func:`surfaces_of`'s counts."""
    text = f"boundary {info['boundary_faces']:,} faces ({info['boundary_triangles']:,} triangles)"
    if info["side_sets"]:
        text += "; side sets " + ", ".join(f"{n} ({k:,} sides)" for n, k in info["side_sets"].items())
    if info.get("patches"):
        text += "; patches " + ", ".join(f"{n} ({k:,} faces)" for n, k in info["patches"].items())
    return text


# --- surface files ---------------------------------------------------------------------------

_MESHIO_SUFFIXES = (".stl", ".obj", ".ply", ".vtk", ".off")


def read_surface(path, field: str | None = None) -> Surface:
    """A surface file: STL, OBJ, PLY, OFF (through meshio), legacy ``.vtk`` POLYDATA (ASCII or
    BINARY, read by pbvr; other legacy datasets of triangles and quadrilaterals through
    meshio) or VTK XML ``.vtp`` PolyData (ascii, base64 or appended arrays, read by pbvr).
    Triangles, quadrilaterals and polygons (fan-triangulated) and triangle strips; vertex
    normals when the file has them (``NORMALS``, a ``Normals`` attribute, ``nx ny nz``, OBJ's
    ``vn``); the point array ``field`` as scalars, or the file's only scalar point array. A bad
    file is a one-line :class:`~pbvr.errors.FormatError` naming it."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".vtp":
        from .io.vtk_xml import DECODE_ERRORS
        from .io.cells import read_guarded

        points, polys, point_data, normals = read_guarded(path, _read_vtp, "VTK XML PolyData",
                                                          errors=DECODE_ERRORS)
    elif suffix == ".vtk" and _legacy_dataset(path) == "POLYDATA":
        from .io.cells import read_guarded

        points, polys, point_data, normals = read_guarded(path, _read_vtk_polydata,
                                                          "legacy VTK")
    elif suffix in _MESHIO_SUFFIXES:
        points, polys, point_data, normals = _read_meshio(path)
    else:
        raise FormatError(f"{path}: not a surface file pbvr reads (.stl .obj .ply .off .vtk "
                          f".vtp)")
    return _assemble(path, points, polys, point_data, field, normals)


def _read_meshio(path: Path):
    import meshio

    from .io.meshio_io import captured_output

    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    # meshio prints its complaints about a bad file (and exits): they become the one line.
    try:
        with captured_output() as captured:
            m = meshio.read(path)
    except (Exception, SystemExit) as e:  # meshio raises anything (or exits) on bad files
        from .io.cells import one_line

        why = "" if isinstance(e, SystemExit) else one_line(e)
        if why in ("", "1"):  # (an exit, or an exception that says nothing)
            why = " ".join(captured.getvalue().split())[-200:] or "not readable"
        raise FormatError(f"{path}: not a readable surface file ({why})") from None
    polys = [np.asarray(b.data, dtype=np.int64) for b in m.cells
             if b.type in ("triangle", "quad") or b.type.startswith("polygon")]
    # meshio may hold polygons as lists of rows of different lengths
    polys = [p if p.ndim == 2 else np.asarray(p) for p in polys]
    return np.asarray(m.points, dtype=np.float64), polys, dict(m.point_data), []


def _legacy_dataset(path: Path) -> str | None:
    """The ``DATASET`` of a legacy VTK file (from its first lines), None if it has none."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return None
    for line in head.splitlines()[2:6]:
        words = line.split()
        if len(words) == 2 and words[0].upper() == b"DATASET":
            return words[1].decode("latin-1").upper()
    return None


def _read_vtk_polydata(path: Path, data: bytes):
    """A legacy VTK ``DATASET POLYDATA`` (ASCII or BINARY; ``POLYGONS``/``TRIANGLE_STRIPS`` in
    the count-per-cell layout or 5.x's ``OFFSETS``/``CONNECTIVITY``; ``VERTICES`` and
    ``LINES`` skipped), with the parsing of :mod:`pbvr.io.vtk_legacy`."""
    from .io.vtk_legacy import (Cursor, dataset_keyword, read_attributes, read_cell_lists, read_int,
                                 read_points)

    cur = Cursor(path, data, False, 0)
    cur.line()
    nl = data.find(b"\n", cur.pos)
    cur.pos = len(data) if nl < 0 else nl + 1  # the title line, may be blank
    mode = (cur.line() or "").upper()
    if mode not in ("ASCII", "BINARY"):
        cur.fail(f"third line must be ASCII or BINARY, got {mode[:40]!r}")
    cur.binary = mode == "BINARY"
    cur.line()  # DATASET POLYDATA (checked by the caller)
    points, polys, point_data, n_cells = None, [], {}, 0
    text = cur.line(required=False)
    while text is not None:
        words = text.split()
        key = words[0].upper()
        if key == "POINTS":
            points = read_points(cur, text)
        elif key in ("VERTICES", "LINES", "POLYGONS", "TRIANGLE_STRIPS"):
            offsets, conn = read_cell_lists(cur, text)
            n_cells += len(offsets) - 1
            if key in ("POLYGONS", "TRIANGLE_STRIPS"):
                polys += _polygons(offsets, conn, strips=key == "TRIANGLE_STRIPS")
        elif key in ("POINT_DATA", "CELL_DATA"):
            if len(words) != 2:
                cur.fail(f"malformed line {text!r}")
            rows = read_int(cur, words[1], key)
            expected = (len(points) if points is not None else -1) if key == "POINT_DATA" \
                else n_cells
            if rows != expected:
                cur.fail(f"{key} {rows} does not match the {expected} "
                         f"{'points' if key == 'POINT_DATA' else 'cells'}")
            text = read_attributes(cur, rows, point_data if key == "POINT_DATA" else {})
            continue
        else:
            dataset_keyword(cur, key, words, text, " in a POLYDATA file")
        text = cur.line(required=False)
    if points is None:
        cur.fail("no POINTS section")
    # The arrays the file declares as NORMALS (keyword lines are text, binary files too).
    declared = re.findall(rb"^[ \t]*NORMALS[ \t]+(\S+)", bytes(data), re.M)
    return np.asarray(points, dtype=np.float64), polys, point_data, \
        [unquote(n.decode("latin-1")) for n in declared]


def _polygons(offsets, conn, strips: bool) -> list:
    """Rows of vertex ids of each polygon (triangles of each strip, alternate ones flipped to
    keep the strip's winding)."""
    out = []
    if np.any(np.diff(offsets) < 0) or (offsets.size and offsets[-1] > conn.size):
        raise FormatError("cell offsets decrease or run past the connectivity")
    for a, b in zip(offsets[:-1], offsets[1:]):
        ids = conn[a:b]
        if b - a < 3:
            continue
        if strips:
            tri = np.stack([ids[:-2], ids[1:-1], ids[2:]], axis=1)
            tri[1::2] = tri[1::2][:, [1, 0, 2]]
            out.append(tri)
        else:
            out.append(ids[None, :])
    return out


def _read_vtp(path: Path, data: bytes):
    from .io.cells import vtk_xml_root
    from .io.vtk_xml import DataArrays, read_attributes, components, named_array, split_appended

    xml, appended, appended_base64 = split_appended(path, data)
    root, body = vtk_xml_root(path, ("PolyData",), xml)
    arrays = DataArrays(path, root, appended, appended_base64)
    pieces = body.findall("Piece")
    if not pieces:
        raise FormatError(f"{path}: no <Piece> element")
    all_points, all_polys, all_data, normals_names, base = [], [], [], [], 0
    for p, piece in enumerate(pieces):
        try:
            npts = int(piece.get("NumberOfPoints", "0"))
        except ValueError:
            raise FormatError(f"{path}: piece {p}: bad NumberOfPoints") from None
        if npts < 0 or (not arrays.compressor and npts > len(data)):
            raise FormatError(f"{path}: piece {p}: implausible {npts} points")
        pts = piece.find("Points")
        elem = None if pts is None else pts.find("DataArray")
        if elem is None:
            raise FormatError(f"{path}: piece {p} has no <Points>")
        if components(arrays, elem, "points") != 3:
            raise FormatError(f"{path}: piece {p}: points need 3 components")
        xyz = arrays.read(elem, 3 * npts, "points")
        if xyz is None:
            raise FormatError(f"{path}: points of unsupported type {elem.get('type')!r}")
        all_points.append(np.array(xyz, dtype=np.float64).reshape(npts, 3))
        for tag, strips in (("Polys", False), ("Strips", True)):
            section = piece.find(tag)
            try:
                n = int(piece.get(f"NumberOf{tag}", "0"))
            except ValueError:
                raise FormatError(f"{path}: piece {p}: bad NumberOf{tag}") from None
            if section is None or n == 0:
                continue
            offsets = np.array(named_array(arrays, section, "offsets", n, f"{tag} offsets"),
                               dtype=np.int64)
            total = int(offsets[-1]) if n else 0
            conn = np.array(named_array(arrays, section, "connectivity", total, f"{tag} connectivity"),
                            dtype=np.int64)
            if conn.size and (conn.min() < 0 or conn.max() >= npts):
                raise FormatError(f"{path}: piece {p}: {tag} connectivity outside 0..{npts - 1}")
            try:
                all_polys += _polygons(np.concatenate([[0], offsets]), conn + base, strips)
            except FormatError as e:
                raise FormatError(f"{path}: piece {p}: {tag}: {e}") from None
        found = []
        attributes = piece.find("PointData")
        read_attributes(arrays, attributes, npts, "point", found)
        if attributes is not None and attributes.get("Normals"):
            normals_names.append(attributes.get("Normals"))
        all_data.append(dict((name, np.array(arr)) for name, arr in found))
        base += npts
    points = np.concatenate(all_points) if all_points else np.zeros((0, 3))
    point_data = {}
    if all_data:
        for name in all_data[0]:
            if all(name in d for d in all_data):
                point_data[name] = np.concatenate([d[name] for d in all_data])
    return points, all_polys, point_data, normals_names


def _fan(polys: list) -> np.ndarray:
    """Triangles of polygons (rows of vertex ids), fanned from each polygon's first vertex."""
    out = []
    for block in polys:
        block = np.asarray(block, dtype=np.int64)
        if block.ndim != 2 or block.shape[1] < 3:
            continue
        for k in range(1, block.shape[1] - 1):
            out.append(np.stack([block[:, 0], block[:, k], block[:, k + 1]], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 3), np.int64)


#: Point-data names of vertex normals.
_NORMAL_NAMES = ("normals", "normal", "obj:vn", "vn")


def _assemble(path: Path, points, polys, point_data: dict, field, declared=()) -> Surface:
    """The surface of what a reader found; ``declared``: names of arrays the file marks as
    normals."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise FormatError(f"{path}: points must have 3 coordinates, got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise FormatError(f"{path}: points hold NaN or Inf coordinates")
    triangles = _fan(polys)
    if triangles.shape[0] == 0:
        raise FormatError(f"{path}: no triangles, quadrilaterals or polygons")
    if triangles.min() < 0 or triangles.max() >= points.shape[0]:
        raise FormatError(f"{path}: faces index past the {points.shape[0]} points")
    n = points.shape[0]
    data = {k: np.asarray(v) for k, v in point_data.items() if np.asarray(v).shape[:1] == (n,)}
    normals = None
    is_normal = {k for k in data if k.lower() in _NORMAL_NAMES or k in declared}
    for k in is_normal:
        if data[k].ndim == 2 and data[k].shape[1] == 3:
            normals = data[k]
    if normals is None and all(c in data for c in ("nx", "ny", "nz")):
        normals = np.stack([data["nx"], data["ny"], data["nz"]], axis=1)
    if normals is not None and not np.all(np.isfinite(normals)):
        normals = None
    skip = is_normal | {"nx", "ny", "nz"}
    scalar_names = [k for k, v in data.items() if k not in skip and v.ndim == 1
                    and np.issubdtype(v.dtype, np.number)]
    scalars = None
    if field is not None:
        if field not in data:
            known = ", ".join(repr(k) for k in data) or "none"
            raise FieldError(f"{path}: no point array {field!r} (point arrays: {known})")
        scalars = data[field]
        if scalars.ndim != 1:
            raise FieldError(f"{path}: point array {field!r} is not scalar (shape "
                             f"{scalars.shape})")
    elif len(scalar_names) == 1:
        scalars = data[scalar_names[0]]
    if scalars is not None:
        scalars = np.asarray(scalars, dtype=np.float64)
        if not np.all(np.isfinite(scalars)):
            raise FieldError(f"{path}: point array {field or scalar_names[0]!r} holds NaN/Inf")
    return Surface(points, triangles.astype(np.uint32), normals, scalars,
                   colour=None if scalars is not None else (1.0, 1.0, 1.0), name=path.name)

