"""XDMF files (``.xdmf``, ``.xmf``; XDMF 2 and 3), as FEniCS, FEniCSx (dolfinx), meshio and
other solvers write them: the XML light data read with the standard library's parser, the HDF5
heavy data with h5py (``pip install pbvr[cgns]``).

What is read (the XDMF model, xdmf.org "XDMF Model and Format"):

- ``Domain`` > ``Grid``: ``GridType`` ``Uniform`` (the default), ``Collection`` (``CollectionType``
  ``Temporal``: time steps; ``Spatial``: parts joined) or ``Tree`` (as Spatial). A temporal
  collection's steps are its child grids, their time a ``<Time Value=...>`` of their own or the
  collection's ``<Time TimeType="List">`` (or ``HyperSlab``: start, stride, count) values, else
  their index. Several temporal collections (dolfinx writes one per function; a spatial
  collection may hold one per partition) are merged by time value; grids of one step on the
  same topology and geometry (the mesh written once and included in every step) become one
  mesh with the attributes of all, and so does a grid on the
  same geometry whose cells are the mesh's again (dolfinx's ``write_meshtags``: its tags, in
  its order, go to the mesh's cells; one of some of the cells only is not read). Without a
  temporal collection the domain's grids are joined;
- ``xi:include`` (XInclude) elements with an ``xpointer(...)`` expression (dolfinx and FEniCS
  include the mesh written once into each step): the XPath subset those writers use, absolute
  and ``//`` paths of element names or ``*`` with predicates ``[@Name='...']``, ``[N]`` and
  ``[self::A or self::B]`` (:func:`_select`); an ``href`` names another XML file. A
  ``DataItem`` with ``Reference`` stands for the one its text names;
- ``Topology`` (``TopologyType``, or ``Type``): ``Tetrahedron``, ``Pyramid``, ``Wedge``,
  ``Hexahedron``, ``Tetrahedron_10``, ``Hexahedron_20`` and ``Mixed`` (each cell's type code
  before its nodes; polygons and polylines with their node count, polyhedra with their faces:
  split on their centres as the OpenFOAM reader splits them, the pieces with the cell's
  values), ``BaseOffset`` subtracted; other types (triangles, ``Hexahedron_27``, ...) counted
  as skipped.
  Node orders are VTK's (as VTK's XDMF reader takes them); a grid whose linear wedges are all
  inverted in VTK's orientation (meshio writes its wedges, which are oriented as gmsh's, as they
  are) has them turned. ``3DSMesh``, ``3DRectMesh`` and ``3DCoRectMesh`` (``Dimensions`` "NZ NY NX")
  become hexahedra (``tetrahedra=True`` splits them);
- ``Geometry`` ``XYZ``, ``XY``, ``X_Y_Z``, ``VXVYVZ`` and ``ORIGIN_DXDYDZ`` (origin and spacing
  listed z, y, x);
- ``Attribute`` at ``Center`` ``Node`` or ``Cell`` (rows of the topology's cells; those of the
  kept cells kept), of any ``AttributeType``; other centres are left out;
- ``DataItem`` ``Format`` ``XML`` (values in the text), ``HDF`` (``file.h5:/path``, relative to the
  XDMF file) or ``Binary`` (a raw file: ``Endian``, ``Seek``), ``ItemType`` ``Uniform`` or
  ``HyperSlab``; ``NumberType`` (or ``DataType``) and ``Precision``. Every item's size is checked
  against its ``Dimensions``: a short file or dataset is refused, never read as zeros.

``mesh.metadata`` has ``blocks`` (the grids read: name, type, cells) and, for a temporal
collection, the time steps (``time_step`` picks one; default the last).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import FormatError, OptionError, PbvrError
from ..mesh import CellType, Mesh
from .cells import MALFORMED, count, mesh_from_vtk, one_line, printable

#: Topology names (lower case) -> (VTK code, nodes per cell); VTK codes of the types pbvr skips
#: name them in ``mesh.skipped``.
TOPOLOGIES = {
    "polyvertex": (2, 0), "polyline": (4, 0), "polygon": (7, 0), "triangle": (5, 3),
    "quadrilateral": (9, 4), "tetrahedron": (10, 4), "pyramid": (14, 5), "wedge": (13, 6),
    "hexahedron": (12, 8), "edge_3": (21, 3), "triangle_6": (22, 6), "quadrilateral_8": (23, 8),
    "quadrilateral_9": (28, 9), "tetrahedron_10": (24, 10), "pyramid_13": (27, 13),
    "wedge_15": (26, 15), "wedge_18": (32, 18), "hexahedron_20": (25, 20),
    "hexahedron_24": (33, 24), "hexahedron_27": (29, 27),
}
#: ``Mixed`` topology type codes -> topology name.
MIXED_CODES = {1: "polyvertex", 2: "polyline", 3: "polygon", 4: "triangle", 5: "quadrilateral",
               6: "tetrahedron", 7: "pyramid", 8: "wedge", 9: "hexahedron", 16: "polyhedron",
               34: "edge_3", 35: "quadrilateral_9", 36: "triangle_6", 37: "quadrilateral_8",
               38: "tetrahedron_10", 39: "pyramid_13", 40: "wedge_15", 41: "wedge_18",
               48: "hexahedron_20", 49: "hexahedron_24", 50: "hexahedron_27"}
VTK_POLYHEDRON = 42
STRUCTURED = ("3dsmesh", "3drectmesh", "3dcorectmesh")
XINCLUDE = "{http://www.w3.org/2001/XInclude}include"
#: Values beyond which a declared size is taken for damage.
MAX_VALUES = 1 << 40
MAX_DEPTH = 32


def _tag(element) -> str:
    tag = element.tag if isinstance(element.tag, str) else ""
    return tag.rsplit("}", 1)[-1]


def _attr(element, *names, default=None):
    for name in names:
        for key, value in element.attrib.items():
            if key.lower() == name.lower():
                return value
    return default


class _Doc:
    """One XDMF file: its XML trees (this file and those ``xi:include`` names), its heavy data
    files, and the reads of its items."""

    def __init__(self, path: Path):
        self.path = path
        self.trees: dict = {}
        self.h5: dict = {}
        self.root = self.tree(path)
        if _tag(self.root) != "Xdmf":
            self.fail(f"not an XDMF file (its root element is <{printable(_tag(self.root), 40)}>, "
                      f"not <Xdmf>)")

    def fail(self, message: str):
        raise FormatError(f"{self.path}: {message}")

    def tree(self, path: Path):
        key = str(path.resolve())
        if key not in self.trees:
            if not path.is_file():
                self.fail(f"xi:include names {path.name!r}, which is not a file")
            try:
                self.trees[key] = ET.parse(str(path)).getroot()
            except ET.ParseError as e:
                raise FormatError(f"{path}: not an XDMF file (XML error: {one_line(e)})") from None
        return self.trees[key]

    def close(self):
        for f in self.h5.values():
            f.close()
        self.h5 = {}

    # --- the tree, includes expanded ----------------------------------------------------

    def children(self, element, depth: int = 0) -> list:
        """``element``'s child elements, each ``xi:include`` replaced by what it selects."""
        out = []
        for child in element:
            if not isinstance(child.tag, str):
                continue  # a comment or processing instruction
            if child.tag != XINCLUDE:
                out.append(child)
                continue
            if depth >= MAX_DEPTH:
                self.fail(f"xi:include nested more than {MAX_DEPTH} deep")
            root = self.root
            href = child.get("href")
            if href:
                root = self.tree(self.path.parent / href)
            pointer = child.get("xpointer")
            if pointer is None:
                selected = [root]
            else:
                m = re.fullmatch(r"\s*xpointer\((.*)\)\s*", pointer, re.S)
                if m is None:
                    self.fail(f"xi:include xpointer {printable(pointer, 80)!r}: only xpointer(...) "
                              f"expressions are read")
                selected = _select(self, root, m.group(1))
            for s in selected:
                if s.tag == XINCLUDE:
                    wrapper = ET.Element("wrapper")
                    wrapper.append(s)
                    out += self.children(wrapper, depth + 1)
                else:
                    out.append(s)
        return out

    def child(self, element, tag: str):
        return next((c for c in self.children(element) if _tag(c) == tag), None)

    # --- data items ---------------------------------------------------------------------

    def data(self, item, what: str, depth: int = 0) -> np.ndarray:
        """The values of a ``DataItem``, shaped by its ``Dimensions``."""
        if item is None:
            self.fail(f"{what}: no DataItem")
        if depth > MAX_DEPTH:
            self.fail(f"{what}: DataItem references nested more than {MAX_DEPTH} deep")
        ref = _attr(item, "Reference")
        if ref is not None:
            expr = (item.text or "").strip() if ref.strip().upper() == "XML" else ref.strip()
            found = _select(self, self.root, expr)
            if not found:
                self.fail(f"{what}: the DataItem reference {printable(expr, 80)!r} names nothing")
            return self.data(found[0], what, depth + 1)
        dims = self.dimensions(item, what)
        kind = (_attr(item, "ItemType", default="Uniform") or "Uniform").strip().lower()
        if kind == "hyperslab":
            parts = [c for c in self.children(item) if _tag(c) == "DataItem"]
            if len(parts) != 2:
                self.fail(f"{what}: a HyperSlab DataItem needs 2 DataItems (the slab, the data)")
            slab = np.asarray(self.data(parts[0], what, depth + 1), np.int64).reshape(3, -1)
            source = self.data(parts[1], what, depth + 1)
            if slab.shape[1] != source.ndim or np.any(slab < 0) or np.any(slab[1] < 1):
                self.fail(f"{what}: HyperSlab {slab.tolist()} does not fit data of shape "
                          f"{source.shape}")
            index = tuple(slice(int(a), int(a + s * (n - 1) + 1), int(s)) for a, s, n in slab.T)
            values = source[index]
            if values.shape != tuple(int(n) for n in slab[2]):
                self.fail(f"{what}: HyperSlab {slab.tolist()} reaches past data of shape "
                          f"{source.shape}")
            return self._shaped(values, dims, what)
        if kind not in ("uniform", ""):
            self.fail(f"{what}: DataItem ItemType {printable(kind, 40)!r} is not read (Uniform "
                      f"and HyperSlab are)")
        fmt = (_attr(item, "Format", default="XML") or "XML").strip().upper()
        dtype = self.dtype(item, what)
        text = (item.text or "").strip()
        if fmt == "XML":
            try:
                values = np.array(text.split(), dtype=np.float64 if dtype.kind == "f" else np.int64)
            except ValueError:
                self.fail(f"{what}: XML DataItem values are not numbers")
            return self._shaped(values, dims, what)
        if fmt == "HDF":
            return self._shaped(self.hdf(text, dims, what), dims, what)
        if fmt == "BINARY":
            return self._shaped(self.binary(item, text, dims, dtype, what), dims, what)
        self.fail(f"{what}: DataItem Format {printable(fmt, 40)!r} is not read (XML, HDF and "
                  f"Binary are)")

    def dimensions(self, item, what: str) -> tuple:
        text = _attr(item, "Dimensions")
        if text is None:
            return ()
        try:
            dims = tuple(int(d) for d in text.split())
        except ValueError:
            self.fail(f"{what}: Dimensions {printable(text, 40)!r} are not integers")
        if any(d < 0 for d in dims) or np.prod(np.array(dims, np.float64)) > MAX_VALUES:
            self.fail(f"{what}: Dimensions {printable(text, 40)!r}")
        return dims

    def dtype(self, item, what: str) -> np.dtype:
        kind = (_attr(item, "NumberType", "DataType", default="Float") or "Float").strip().lower()
        size = int(_attr(item, "Precision", default="4" if kind in ("float", "int", "uint")
                         else "1") or 4)
        table = {"float": "f", "int": "i", "uint": "u", "char": "i", "uchar": "u"}
        if kind not in table or size not in (1, 2, 4, 8) or (kind == "float" and size < 4):
            self.fail(f"{what}: DataItem NumberType {kind!r} Precision {size}")
        return np.dtype(f"{table[kind]}{size}")

    def _shaped(self, values: np.ndarray, dims: tuple, what: str) -> np.ndarray:
        if not dims:
            return values
        n = int(np.prod(dims, dtype=np.int64))
        if values.size != n:
            self.fail(f"{what}: a DataItem of Dimensions {' '.join(map(str, dims))} "
                      f"({n:,} values) holds {values.size:,}")
        return values.reshape(dims)

    def hdf(self, text: str, dims: tuple, what: str) -> np.ndarray:
        name, sep, inner = text.rpartition(":")
        if not sep or not name:
            self.fail(f"{what}: HDF DataItem {printable(text, 80)!r} is not FILE:/PATH")
        try:
            import h5py
        except ImportError:
            self.fail("reading this file needs the h5py package for its HDF5 data "
                      "(pip install 'pbvr[cgns]' or pip install h5py)")
        target = Path(name) if Path(name).is_absolute() else self.path.parent / name
        key = str(target)
        if key not in self.h5:
            if not target.is_file():
                self.fail(f"{what}: its HDF5 file {name!r} is not there")
            try:
                self.h5[key] = h5py.File(str(target), "r")
            except (OSError, ValueError) as e:
                self.fail(f"{what}: cannot open {name!r} as HDF5 ({one_line(e)})")
        ds = self.h5[key].get(inner)
        if ds is None or not hasattr(ds, "shape"):
            self.fail(f"{what}: {name}:{inner} is not a dataset")
        n = int(np.prod(ds.shape, dtype=np.int64))
        if dims and n != int(np.prod(dims, dtype=np.int64)):
            self.fail(f"{what}: {name}:{inner} holds {n:,} values, its DataItem's Dimensions "
                      f"{' '.join(map(str, dims))} say {int(np.prod(dims, dtype=np.int64)):,}")
        if ds.dtype.kind not in "iuf":
            self.fail(f"{what}: {name}:{inner} is not numeric ({ds.dtype})")
        try:
            return np.asarray(ds[()]).reshape(-1)
        except (OSError, ValueError, RuntimeError) as e:
            self.fail(f"{what}: cannot read {name}:{inner} ({one_line(e)})")

    def binary(self, item, text: str, dims: tuple, dtype: np.dtype, what: str) -> np.ndarray:
        target = Path(text) if Path(text).is_absolute() else self.path.parent / text
        if not target.is_file():
            self.fail(f"{what}: its binary file {text!r} is not there")
        endian = (_attr(item, "Endian", default="Native") or "Native").strip().lower()
        order = {"big": ">", "little": "<"}.get(endian, "=")
        try:
            seek = int(_attr(item, "Seek", default="0") or 0)
        except ValueError:
            self.fail(f"{what}: Seek {_attr(item, 'Seek')!r}")
        n = int(np.prod(dims, dtype=np.int64)) if dims else None
        size = target.stat().st_size
        if n is None:
            n = (size - seek) // dtype.itemsize
        if seek < 0 or seek + n * dtype.itemsize > size:
            self.fail(f"{what}: {text} has {size:,} bytes; its DataItem needs {n:,} values of "
                      f"{dtype.itemsize} bytes from byte {seek:,}")
        return np.fromfile(target, dtype=dtype.newbyteorder(order), count=n, offset=seek)


# --- the XPath subset of xpointer() ---------------------------------------------------------


def _steps(expr: str) -> list:
    """``[(descendant?, name, [predicate text, ...]), ...]`` of a location path."""
    steps, i, n = [], 0, len(expr)
    expr = expr.strip()
    n = len(expr)
    if not expr.startswith("/"):
        expr, n = "/" + expr, n + 1
    while i < n:
        if expr.startswith("//", i):
            descendant, i = True, i + 2
        elif expr[i] == "/":
            descendant, i = False, i + 1
        else:
            raise ValueError(expr)
        j = i
        while j < n and expr[j] not in "[/":
            j += 1
        name, preds = expr[i:j].strip(), []
        while j < n and expr[j] == "[":
            k, quote, depth = j + 1, None, 1
            while k < n and depth:
                ch = expr[k]
                if quote:
                    quote = None if ch == quote else quote
                elif ch in "'\"":
                    quote = ch
                elif ch == "[":
                    depth += 1
                elif ch == "]":
                    depth -= 1
                k += 1
            if depth:
                raise ValueError(expr)
            preds.append(expr[j + 1:k - 1].strip())
            j = k
        if not name:
            raise ValueError(expr)
        steps.append((descendant, name, preds))
        i = j
    return steps


def _matches(element, test: str) -> bool:
    """A predicate that is no position: ``@A='v'``, ``@A``, ``self::A or self::B``, joined by
    ``or`` / ``and``."""
    for alternative in re.split(r"\s+or\s+", test):
        if all(_one(element, part.strip()) for part in re.split(r"\s+and\s+", alternative)):
            return True
    return False


def _one(element, test: str) -> bool:
    m = re.fullmatch(r"@([\w:.-]+)\s*=\s*(['\"])(.*)\2", test, re.S)
    if m:
        return element.get(m.group(1)) == m.group(3)
    m = re.fullmatch(r"@([\w:.-]+)", test)
    if m:
        return m.group(1) in element.attrib
    m = re.fullmatch(r"self::([\w:.-]+)", test)
    if m:
        return _tag(element) == m.group(1).rsplit(":", 1)[-1]
    raise ValueError(test)


def _select(doc: _Doc, root, expr: str) -> list:
    """The elements of ``root``'s tree the absolute location path ``expr`` selects."""
    try:
        steps = _steps(expr)
    except ValueError:
        doc.fail(f"xpointer path {printable(expr, 80)!r} is not of the forms read")
    top = ET.Element("document")
    top.append(root)
    context = [top]
    for descendant, name, preds in steps:
        found = []
        for ctx in context:
            pool = [e for e in ctx.iter() if e is not ctx] if descendant else list(ctx)
            pool = [e for e in pool if isinstance(e.tag, str) and
                    (name == "*" or _tag(e) == name.rsplit(":", 1)[-1])]
            for p in preds:
                if re.fullmatch(r"\d+", p):
                    k = int(p)
                    pool = pool[k - 1:k] if k >= 1 else []
                elif p == "last()":
                    pool = pool[-1:]
                else:
                    try:
                        pool = [e for e in pool if _matches(e, p)]
                    except ValueError:
                        doc.fail(f"xpointer predicate {printable(p, 60)!r} is not of the "
                                 f"forms read")
            found += [e for e in pool if not any(e is f for f in found)]
        context = found
    top.remove(root)
    return context


# --- grids --------------------------------------------------------------------------------


def _grid_kind(grid) -> str:
    kind = (_attr(grid, "GridType", default="Uniform") or "Uniform").strip().lower()
    if kind == "collection":
        coll = (_attr(grid, "CollectionType", default="Spatial") or "Spatial").strip().lower()
        return "temporal" if coll == "temporal" else "spatial"
    return "spatial" if kind == "tree" else kind


def _grid_time(doc: _Doc, grid):
    t = doc.child(grid, "Time")
    if t is None:
        return None
    value = _attr(t, "Value")
    if value is not None:
        try:
            return float(value)
        except ValueError:
            doc.fail(f"grid {grid.get('Name')!r}: Time Value {printable(value, 40)!r}")
    return None


def _collection_times(doc: _Doc, grid, n: int):
    """The times of a temporal collection's ``n`` steps from its own ``Time`` (List,
    HyperSlab), or None."""
    t = doc.child(grid, "Time")
    if t is None:
        return None
    kind = (_attr(t, "TimeType", default="Single") or "Single").strip().lower()
    if kind not in ("list", "hyperslab"):
        return None
    values = np.asarray(doc.data(doc.child(t, "DataItem"), "Time"), np.float64).reshape(-1)
    if kind == "hyperslab":
        if values.size != 3:
            doc.fail(f"a HyperSlab Time has {values.size} values (start, stride, count)")
        values = values[0] + values[1] * np.arange(int(values[2]))
    if values.size < n:
        doc.fail(f"a collection of {n} steps lists {values.size} times")
    return [float(v) for v in values[:n]]


def _steps_of(doc: _Doc):
    """``(times, [[grid, ...] per step])`` from the temporal collections, or ``(None,
    [grids])`` without one."""
    domain = doc.child(doc.root, "Domain")
    if domain is None:
        doc.fail("no Domain element")
    grids = [g for g in doc.children(domain) if _tag(g) == "Grid"]
    if not grids:
        doc.fail("no Grid in its Domain")
    temporal = _temporal_collections(doc, grids)
    if not temporal:
        return None, [grids]
    by_time: dict = {}
    for coll in temporal:
        kids = [g for g in doc.children(coll) if _tag(g) == "Grid"]
        listed = _collection_times(doc, coll, len(kids))
        for k, g in enumerate(kids):
            t = _grid_time(doc, g)
            t = t if t is not None else (listed[k] if listed else float(k))
            key = next((u for u in by_time if np.isclose(u, t, rtol=1e-12, atol=0)), t)
            by_time.setdefault(key, []).append(g)
    times = sorted(by_time)
    if not times:
        doc.fail("its temporal collection has no grids")
    return times, [by_time[t] for t in times]


def _temporal_collections(doc: _Doc, grids: list, depth: int = 0) -> list:
    """The temporal collections among ``grids`` and inside their spatial collections (a
    spatial collection of one temporal collection per partition: their steps are merged by
    time and the partitions of a step joined)."""
    if depth > MAX_DEPTH:
        doc.fail(f"grids nested more than {MAX_DEPTH} deep")
    out = []
    for g in grids:
        kind = _grid_kind(g)
        if kind == "temporal":
            out.append(g)
        elif kind == "spatial":
            out += _temporal_collections(doc, [c for c in doc.children(g) if _tag(c) == "Grid"],
                                         depth + 1)
    return out


def _uniforms(doc: _Doc, grid, depth=0) -> list:
    if depth > MAX_DEPTH:
        doc.fail(f"grids nested more than {MAX_DEPTH} deep")
    kind = _grid_kind(grid)
    if kind == "uniform":
        return [grid]
    if kind in ("spatial", "temporal"):
        return [u for g in doc.children(grid) if _tag(g) == "Grid"
                for u in _uniforms(doc, g, depth + 1)]
    doc.fail(f"grid {grid.get('Name')!r}: GridType {printable(kind, 40)!r} is not read")


def _key(doc: _Doc, grid):
    """What a grid's mesh is made of: its Topology and Geometry (elements, data items' texts),
    so that grids including the same mesh are one mesh."""
    parts = []
    for tag in ("Topology", "Geometry"):
        e = doc.child(grid, tag)
        if e is None:
            return ("grid", id(grid))
        items = [c for c in doc.children(e) if _tag(c) == "DataItem"]
        parts.append((tag, ET.tostring(e, encoding="unicode") if not items else
                      tuple((c.get("Format"), (c.text or "").strip()[:256] if
                             (c.get("Format") or "XML").upper() != "XML" else id(c),
                             c.get("Dimensions"), c.get("Reference")) for c in items),
                      tuple(sorted(e.attrib.items()))))
    return tuple(parts)


def _attributes(doc: _Doc, grids: list, what: str) -> tuple:
    """``(point fields, cell fields)`` of the attributes of ``grids`` (grids on one topology and
    geometry; rows as in the file; a name repeated by a later grid prefixed with its name)."""
    pf, cf = {}, {}
    for grid in grids:
        attributes = [c for c in doc.children(grid) if _tag(c) == "Attribute"]
        for k, a in enumerate(attributes):
            centre = (_attr(a, "Center", default="Node") or "Node").strip().lower()
            if centre not in ("node", "cell"):
                continue
            name = printable(_attr(a, "Name", default=f"attribute{k}") or f"attribute{k}", 80)
            values = doc.data(doc.child(a, "DataItem"), f"{what}: attribute {name!r}")
            kind = (_attr(a, "AttributeType", "Type", default="Scalar") or "").strip().lower()
            comps = {"scalar": 1, "vector": 3, "tensor": 9, "tensor6": 6}.get(kind)
            if comps is None or values.size % comps or \
                    (comps > 1 and values.ndim > 1 and values.shape[-1] != comps):
                comps = values.shape[-1] if values.ndim > 1 else 1  # (a Matrix: its rows)
            values = values.reshape(-1, comps)
            target = pf if centre == "node" else cf
            if name in target:
                name = f"{printable(grid.get('Name') or 'grid', 80)}/{name}"
            target[name] = values[:, 0] if values.shape[1] == 1 else values
    return pf, cf


def _mixed(doc: _Doc, flat: np.ndarray, n: int, what: str) -> tuple:
    """``(VTK types, offsets, connectivity, polyhedra)`` of a Mixed topology's stream of ``n``
    cells (or as many as it holds where ``n`` is None); ``polyhedra``: ``{cell: [face loop,
    ...]}`` of its polyhedra (code 16: the number of faces, then each face's node count and
    nodes), whose connectivity is empty."""
    types, starts, sizes, polyhedra = [], [], [], {}
    pos, size = 0, flat.size
    while pos < size and (n is None or len(types) < n):
        code = int(flat[pos])
        name = MIXED_CODES.get(code)
        if name is None:
            doc.fail(f"{what}: Mixed topology type code {code} at entry {pos}")
        if name == "polyhedron":
            if pos + 1 >= size:
                break
            faces, p, loops = int(flat[pos + 1]), pos + 2, []
            for _ in range(max(faces, 0)):
                k = int(flat[p]) if p < size else -1
                if k < 0 or p + 1 + k > size:
                    doc.fail(f"{what}: a Mixed topology ends inside a polyhedron")
                loops.append(flat[p + 1:p + 1 + k])
                p += k + 1
            polyhedra[len(types)] = loops
            types.append(VTK_POLYHEDRON)
            starts.append(pos + 2)
            sizes.append(0)
            pos = p
            continue
        vtk, k = TOPOLOGIES[name]
        if k == 0:  # polyvertex, polyline, polygon: their node count first
            if pos + 1 >= size:
                break
            k, pos = int(flat[pos + 1]), pos + 1
        if k < 0 or pos + 1 + k > size:
            doc.fail(f"{what}: a Mixed topology ends inside its cell {len(types)}")
        types.append(vtk)
        starts.append(pos + 1)
        sizes.append(k)
        pos += 1 + k
    if n is not None and len(types) < n:
        doc.fail(f"{what}: a Mixed topology of {n} cells holds {len(types)}")
    sizes = np.asarray(sizes, np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    idx = np.repeat(np.asarray(starts, np.int64) - offsets[:-1], sizes) + np.arange(offsets[-1])
    return np.asarray(types, np.int64), offsets, flat[idx], polyhedra


def _split_polyhedra(doc: _Doc, types, offsets, conn, polyhedra: dict, points, pf, cf,
                     what: str) -> tuple:
    """The polyhedra split on their centres as the OpenFOAM reader splits them
    (:func:`pbvr.io.openfoam.split_polyhedron`; each face turned, where it is not, to run
    counter-clockwise seen from outside: its Newell normal pointing away from the cell's
    centre): ``(types, offsets, conn, points, point fields, cell fields, origin, added
    points)``, the pieces with their polyhedron's cell values and the added points with the
    means of the points they are the centre of."""
    from .openfoam import split_polyhedron

    new_points, sources, next_point = [], [], len(points)
    out_types, out_conn, origin = [], [], []
    for c in range(len(types)):
        if c not in polyhedra:
            out_types.append(int(types[c]))
            out_conn.append(conn[offsets[c]:offsets[c + 1]])
            origin.append(c)
            continue
        loops = polyhedra[c]
        if len(loops) < 4 or any(len(f) < 3 for f in loops):
            doc.fail(f"{what}: polyhedron cell {c} has {len(loops)} faces (at least 4 of 3 or "
                     f"more points needed)")
        if any(f.min() < 0 or f.max() >= len(points) for f in loops):
            doc.fail(f"{what}: polyhedron cell {c} names points outside 0..{len(points) - 1}")
        centre = points[np.unique(np.concatenate(loops))].mean(axis=0)
        faces = []
        for f in loops:
            x = points[f]
            normal = np.cross(x, np.roll(x, -1, axis=0)).sum(axis=0)
            faces.append([int(v) for v in (f if np.dot(normal, x.mean(axis=0) - centre) >= 0
                                           else f[::-1])])
        parts, next_point = split_polyhedron(points, faces, new_points, next_point, sources)
        for t, nodes in parts:
            out_types.append(int(t))
            out_conn.append(np.asarray(nodes, np.int64))
            origin.append(c)
    added = len(new_points)
    if added:
        points = np.vstack([points, np.asarray(new_points).reshape(-1, 3)])
        pf = {k: np.concatenate([v, np.stack([v[list(src)].mean(axis=0) for src in sources])
                                 .astype(v.dtype, copy=False)]) for k, v in pf.items()}
    origin = np.asarray(origin, np.int64)
    offsets = np.concatenate([[0], np.cumsum([len(x) for x in out_conn])]).astype(np.int64)
    conn = np.concatenate(out_conn).astype(np.int64) if out_conn else np.zeros(0, np.int64)
    return (np.asarray(out_types, np.int64), offsets, conn, points, pf,
            {k: v[origin] for k, v in cf.items()}, origin, added)


def _points(doc: _Doc, geometry, what: str) -> np.ndarray:
    kind = (_attr(geometry, "GeometryType", "Type", default="XYZ") or "XYZ").strip().upper()
    items = [c for c in doc.children(geometry) if _tag(c) == "DataItem"]
    arrays = [np.asarray(doc.data(i, f"{what}: Geometry"), np.float64) for i in items]
    if kind in ("XYZ", "XY"):
        if len(arrays) != 1:
            doc.fail(f"{what}: Geometry {kind} needs one DataItem")
        k = 3 if kind == "XYZ" else 2
        if arrays[0].size % k:
            doc.fail(f"{what}: Geometry {kind} has {arrays[0].size} values, not a multiple of {k}")
        pts = arrays[0].reshape(-1, k)
        return pts if k == 3 else np.column_stack([pts, np.zeros(len(pts))])
    if kind == "X_Y_Z":
        if len(arrays) != 3 or len({a.size for a in arrays}) != 1:
            doc.fail(f"{what}: Geometry X_Y_Z needs three DataItems of one size")
        return np.column_stack([a.reshape(-1) for a in arrays])
    doc.fail(f"{what}: GeometryType {printable(kind, 40)!r} is not read for this topology")


def _structured(doc: _Doc, grids, topology, kind: str, what: str, tetrahedra: bool):
    from .vts import check_dims, structured_mesh

    dims = doc.dimensions(topology, f"{what}: Topology")  # NZ NY NX
    if len(dims) != 3:
        return None, f"a {len(dims)}-D structured topology"
    nz, ny, nx = dims
    geometry = doc.child(grids[0], "Geometry")
    if geometry is None:
        doc.fail(f"{what}: no Geometry")
    gkind = (_attr(geometry, "GeometryType", "Type", default="XYZ") or "XYZ").strip().upper()
    items = [c for c in doc.children(geometry) if _tag(c) == "DataItem"]
    if gkind == "ORIGIN_DXDYDZ":
        if len(items) != 2:
            doc.fail(f"{what}: Geometry ORIGIN_DXDYDZ needs two DataItems (origin, spacing)")
        origin, spacing = (np.asarray(doc.data(i, f"{what}: Geometry"), np.float64).reshape(-1)
                           for i in items)
        if origin.size != 3 or spacing.size != 3:
            doc.fail(f"{what}: Geometry ORIGIN_DXDYDZ needs 3 values each")
        axes = [origin[2 - a] + spacing[2 - a] * np.arange(n) for a, n in enumerate((nx, ny, nz))]
    elif gkind == "VXVYVZ":
        axes = [np.asarray(doc.data(i, f"{what}: Geometry"), np.float64).reshape(-1)
                for i in items]
        if len(axes) != 3 or [a.size for a in axes] != [nx, ny, nz]:
            doc.fail(f"{what}: Geometry VXVYVZ needs {nx}, {ny} and {nz} values")
    else:
        axes = None
    if axes is not None:
        zz, yy, xx = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
        pts = np.column_stack([xx.reshape(-1), yy.reshape(-1), zz.reshape(-1)])
    else:
        pts = _points(doc, geometry, what)
    dims3 = check_dims(doc.path, (nx, ny, nz))
    if len(pts) != nx * ny * nz:
        doc.fail(f"{what}: {len(pts)} points for a {nx}x{ny}x{nz} structured topology")
    pf, cf = _attributes(doc, grids, what)
    n_cells = (nx - 1) * (ny - 1) * (nz - 1)
    for name, v in list(pf.items()) + list(cf.items()):
        want = len(pts) if name in pf else n_cells
        if len(v) != want:
            doc.fail(f"{what}: attribute {name!r} has {len(v)} rows for {want} "
                     f"{'points' if name in pf else 'cells'}")
    return structured_mesh(doc.path, [(dims3, pts, pf, cf)], tetrahedra=tetrahedra), None


def _uniform(doc: _Doc, grids: list, tetrahedra: bool):
    """``(mesh or None, info)`` of uniform grids on one topology and geometry (the first's),
    with the attributes of all."""
    grid = grids[0]
    name = printable(grid.get("Name") or "grid", 80)
    what = f"grid {name!r}"
    topology = doc.child(grid, "Topology")
    if topology is None:
        doc.fail(f"{what}: no Topology")
    kind = (_attr(topology, "TopologyType", "Type", default="") or "").strip().lower()
    info = {"name": name, "type": kind or "?", "cells": 0}
    if kind in STRUCTURED:
        mesh, why = _structured(doc, grids, topology, kind, what, tetrahedra)
        if mesh is None:
            info.update(read=False, why=why)
        else:
            info.update(type=f"structured {kind}", cells=mesh.n_cells)
        return mesh, info
    if kind != "mixed" and kind not in TOPOLOGIES:
        if kind.startswith(("2d", "3d")):
            info.update(read=False, why=f"a {kind} topology")
            return None, info
        doc.fail(f"{what}: TopologyType {printable(kind, 40)!r} is not read")
    try:
        n = int(_attr(topology, "NumberOfElements", "Dimensions", default="-1").split()[0])
    except (ValueError, IndexError):
        doc.fail(f"{what}: NumberOfElements {_attr(topology, 'NumberOfElements')!r}")
    flat = np.asarray(doc.data(doc.child(topology, "DataItem"), f"{what}: Topology"))
    if flat.dtype.kind == "f":
        if not np.all(np.isfinite(flat)) or np.any(flat != np.round(flat)):
            doc.fail(f"{what}: Topology values are not integers")
    flat = flat.astype(np.int64).reshape(-1)
    base = int(_attr(topology, "BaseOffset", default="0") or 0)
    polyhedra: dict = {}
    if kind == "mixed":
        types, offsets, conn, polyhedra = _mixed(doc, flat, n if n >= 0 else None, what)
        polyhedra = {c: [loop - base for loop in fs] for c, fs in polyhedra.items()}
    else:
        vtk, k = TOPOLOGIES[kind]
        k = int(_attr(topology, "NodesPerElement", default=str(k)) or k) if k == 0 else k
        if k <= 0 or flat.size % k or (n >= 0 and flat.size != n * k):
            doc.fail(f"{what}: Topology {kind} has {flat.size} values for "
                     f"{n if n >= 0 else '?'} cells of {k} nodes")
        types = np.full(flat.size // k, vtk, np.int64)
        offsets = np.arange(0, flat.size + 1, k, dtype=np.int64)
        conn = flat
    conn = conn - base
    geometry = doc.child(grid, "Geometry")
    if geometry is None:
        doc.fail(f"{what}: no Geometry")
    points = _points(doc, geometry, what)
    if conn.size and (conn.min() < 0 or conn.max() >= len(points)):
        doc.fail(f"{what}: Topology names points outside 0..{len(points) - 1}")
    pf, cf = _attributes(doc, grids, what)
    for key, v in pf.items():
        if len(v) != len(points):
            doc.fail(f"{what}: attribute {key!r} has {len(v)} rows for {len(points)} points")
    for key, v in cf.items():
        if len(v) != len(types):
            doc.fail(f"{what}: attribute {key!r} has {len(v)} rows for {len(types)} cells")
    origin, added = np.arange(len(types)), 0
    if polyhedra:
        types, offsets, conn, points, pf, cf, origin, added = _split_polyhedra(
            doc, types, offsets, conn, polyhedra, points, pf, cf, what)
        info.update(split=(len(polyhedra), int(np.sum(np.isin(origin, list(polyhedra))))),
                    centre_points=added)
    conn = _wedges_turned(types, offsets, conn, points)
    mesh = mesh_from_vtk(points, types, offsets, conn, pf, cf, source=str(doc.path))
    if polyhedra:
        from .cells import VTK_KEPT
        mesh.original_cells = origin[np.isin(types, list(VTK_KEPT))]
    info.update(cells=mesh.n_cells)
    return mesh, info


def _wedges_turned(types, offsets, conn, points) -> np.ndarray:
    """The connectivity with the linear wedges turned to VTK's orientation where every one of
    them has the other (the normal of its triangle (0, 1, 2) pointing to (3, 4, 5))."""
    wedges = np.flatnonzero(types == int(CellType.WEDGE))
    if not wedges.size:
        return conn
    idx = offsets[wedges][:, None] + np.arange(6)
    x = points[conn[idx]]
    normal = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
    up = x[:, 3:].mean(axis=1) - x[:, :3].mean(axis=1)
    if not np.all(np.einsum("ij,ij->i", normal, up) > 0):
        return conn
    conn = conn.copy()
    conn[idx] = conn[idx][:, [0, 2, 1, 3, 5, 4]]
    return conn


def _step_mesh(doc: _Doc, grids: list, tetrahedra: bool):
    """One mesh of a step's grids: grids on the same topology and geometry read as one (with
    the attributes of all), the others joined."""
    from .joining import join_pieces

    groups: dict = {}
    for grid in [u for g in grids for u in _uniforms(doc, g)]:
        groups.setdefault(_key(doc, grid), []).append(grid)
    meshes, infos, skipped, geometries, names = [], [], {}, [], []
    for key, group in groups.items():
        mesh, info = _uniform(doc, group, tetrahedra)
        infos.append(info)
        if mesh is None:
            continue
        for k, c in mesh.skipped.items():
            count(skipped, k, c)
        if not mesh.n_cells:
            continue
        geometry = key[1] if len(key) == 2 and key[0] != "grid" else None
        earlier = next((k for k, g in enumerate(geometries)
                        if geometry is not None and g == geometry), None)
        if earlier is not None and _tags_of(meshes[earlier], names[earlier], mesh, info):
            continue
        meshes.append(mesh)
        geometries.append(geometry)
        names.append(info["name"])
    if not meshes:
        from .cells import mesh_from_blocks
        return mesh_from_blocks(np.zeros((0, 3)), [], source=str(doc.path), skipped=skipped), infos
    if len(meshes) == 1:
        mesh = meshes[0]
    else:
        first = 0
        for m in meshes:
            m.cell_ids = np.arange(first, first + m.n_cells, dtype=np.uint64)
            first += m.n_cells
        mesh = join_pieces(meshes, str(doc.path), common_fields=True)
    mesh.skipped = skipped
    return mesh, infos


def _tags_of(mesh, name: str, other, info: dict) -> bool:
    """Whether ``other`` (a grid on the same geometry as ``mesh``'s) holds cells of ``mesh``
    only: the grid of dolfinx's ``write_meshtags`` (the mesh's cells again, in another order,
    with their tags), which joined would draw them twice. Its attributes go to ``mesh`` where
    it has every cell of it; one of some cells only is not read."""
    if other.n_points != mesh.n_points:
        return False
    rows = _cell_rows(mesh, other)
    if rows is None:
        return False
    if np.unique(rows).size != mesh.n_cells or rows.size != mesh.n_cells:
        info.update(read=False, cells=0, why=f"tags of some cells of grid {name!r}")
        return True
    for key, v in other.cell_data.items():
        values = np.empty_like(v)
        values[rows] = v
        mesh.cell_data[key if key not in mesh.cell_data else f"{info['name']}/{key}"] = values
    for key, v in other.point_data.items():
        mesh.point_data[key if key not in mesh.point_data else f"{info['name']}/{key}"] = v
    info.update(read=False, cells=0, why=f"its attributes are on the cells of grid {name!r}")
    return True


def _cell_rows(mesh, other):
    """For each cell of ``other`` the row of the cell of ``mesh`` on the same points (any
    order), or None where one has none or the cells are not of one size."""
    sizes, other_sizes = np.diff(mesh.offsets), np.diff(other.offsets)
    if not sizes.size or np.any(sizes != sizes[0]) or np.any(other_sizes != sizes[0]):
        return None
    k = int(sizes[0])
    a = np.sort(mesh.connectivity.reshape(-1, k), axis=1)
    b = np.sort(other.connectivity.reshape(-1, k), axis=1)
    both = np.unique(np.concatenate([a, b]), axis=0, return_inverse=True)[1].reshape(-1)
    code_a, code_b = both[:len(a)], both[len(a):]
    order = np.argsort(code_a, kind="stable")
    at = np.searchsorted(code_a[order], code_b)
    at = np.minimum(at, len(a) - 1)
    if np.any(code_a[order][at] != code_b):
        return None
    return order[at]


def _guarded(path: Path, work):
    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    doc = None
    try:
        doc = _Doc(path)
        return work(doc)
    except PbvrError:
        raise
    except MemoryError:
        raise FormatError(f"{path}: malformed XDMF file (sizes beyond memory)") from None
    except MALFORMED + (RuntimeError, OSError, AttributeError, RecursionError) as e:
        raise FormatError(f"{path}: malformed XDMF file ({one_line(e)})") from None
    finally:
        if doc is not None:
            doc.close()


def xdmf_times(path) -> list:
    """The times of an XDMF file's temporal collection ([] without one)."""
    path = Path(path)
    return _guarded(path, lambda doc: _steps_of(doc)[0] or [])


def read_xdmf(path, time_step: int | None = None, *, tetrahedra: bool = False) -> Mesh:
    """The volume cells of the XDMF file ``path`` and the attributes of ``time_step`` (default:
    the last) where it has a temporal collection; see the module's description."""
    path = Path(path)
    return _guarded(path, lambda doc: _read(doc, time_step, tetrahedra))


def _read(doc: _Doc, time_step, tetrahedra: bool) -> Mesh:
    times, steps = _steps_of(doc)
    if times is None:
        if time_step is not None and int(time_step) not in (0, -1):
            raise OptionError(f"{doc.path}: time step {time_step} out of range; the file stores "
                              f"no time steps")
        step = 0
    else:
        n = len(times)
        s = -1 if time_step is None else int(time_step)
        if not -n <= s < n:
            raise OptionError(f"{doc.path}: time step {s} out of range; the file has {n} "
                              f"(0..{n - 1}, or -1 for the last)")
        step = s % n
    mesh, infos = _step_mesh(doc, steps[step], tetrahedra)
    splits = [b.pop("split") for b in infos if "split" in b]
    added = sum(b.pop("centre_points", 0) for b in infos)
    meta = {"format": "XDMF", "blocks": infos}
    if splits:
        meta.update(split_cells=(sum(a for a, _ in splits), sum(b for _, b in splits)),
                    centre_points=added)
    if times is not None:
        meta.update(time_steps=len(times), time_step=step, time=times[step], times=times)
    mesh.metadata = meta
    mesh.source = str(doc.path)
    return mesh
