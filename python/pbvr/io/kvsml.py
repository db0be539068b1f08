"""KVSML reader for unstructured volumes (``.kvsml``), KVS's XML format::

    <KVSML>
      <Object type="UnstructuredVolumeObject">
        <UnstructuredVolumeObject cell_type="tetrahedra">
          <Node nnodes="N">
            <Value veclen="1" [label="name"]> <DataArray .../> </Value>
            <Coord> <DataArray .../> </Coord>
          </Node>
          <Cell ncells="M"> <Connection> <DataArray .../> </Connection> </Cell>
        </UnstructuredVolumeObject>
      </Object>
    </KVSML>

A ``DataArray`` holds its values as text, or names an external ``file`` (relative to the
``.kvsml`` file) in ``format="ascii"`` (numbers separated by spaces, commas, tabs or newlines)
or ``format="binary"`` (raw values, ``endian="little"`` unless it says ``big``); ``type`` is one
of ``char uchar short ushort int uint float double`` (or their ``unsigned ...`` spellings).
Connections are 0-based. Cell types: ``tetrahedra``, ``quadratic tetrahedra``, ``hexahedra``,
``quadratic hexahedra``, ``pyramid``, ``prism``; KVS's node orders are AVS UCD's and are
converted to VTK's (:mod:`pbvr.io.cells`). The node value becomes the point field named by the
``label`` attribute, or ``value``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..mesh import CellType, Mesh
from .cells import KVS_TO_VTK, mesh_from_blocks, read_guarded

CELL_TYPES = {
    "tetrahedra": CellType.TETRA,
    "quadratic tetrahedra": CellType.QUADRATIC_TETRA,
    "hexahedra": CellType.HEXAHEDRON,
    "quadratic hexahedra": CellType.QUADRATIC_HEXAHEDRON,
    "pyramid": CellType.PYRAMID,
    "prism": CellType.WEDGE,
}

_TYPES = {"char": "i1", "unsigned char": "u1", "uchar": "u1", "short": "i2",
          "unsigned short": "u2", "ushort": "u2", "int": "i4", "unsigned int": "u4",
          "uint": "u4", "float": "f4", "double": "f8"}


def _child(path: Path, parent, tag: str):
    elem = parent.find(tag)
    if elem is None:
        raise FormatError(f"{path}: no <{tag}> in <{parent.tag}>")
    return elem


def _size(path: Path, elem, attr: str) -> int:
    try:
        value = int(elem.get(attr, ""))
    except ValueError:
        raise FormatError(f"{path}: <{elem.tag}> needs an integer {attr}, got "
                          f"{elem.get(attr)!r}") from None
    if value < 0:
        raise FormatError(f"{path}: <{elem.tag}> {attr}={value} is negative")
    return value


def _array(path: Path, parent, count: int, what: str) -> np.ndarray:
    elem = _child(path, parent, "DataArray")
    code = _TYPES.get((elem.get("type") or "").strip())
    if code is None:
        raise FormatError(f"{path}: {what}: unknown DataArray type {elem.get('type')!r}")
    dt = np.dtype(code)
    file = elem.get("file")
    if file is None:
        text = elem.text or ""
    else:
        target = path.parent / file
        try:
            raw = target.read_bytes()
        except OSError as e:
            raise FormatError(f"{path}: {what}: cannot read its data file {target} "
                              f"({e.strerror})") from None
        fmt = (elem.get("format") or "").lower()
        if fmt == "binary":
            order = ">" if (elem.get("endian") or "little").lower() == "big" else "<"
            if len(raw) != count * dt.itemsize:
                raise FormatError(f"{path}: {what}: {target.name} has {len(raw)} bytes, expected "
                                  f"{count} {elem.get('type')} values ({count * dt.itemsize} "
                                  f"bytes)")
            return np.frombuffer(raw, dt.newbyteorder(order), count).astype(dt)
        if fmt != "ascii":
            raise FormatError(f"{path}: {what}: unknown DataArray format {fmt!r}")
        text = raw.decode("latin-1")
    words = text.replace(",", " ").split()
    if len(words) != count:
        raise FormatError(f"{path}: {what}: {len(words)} values, expected {count}")
    try:
        return np.array(words, dtype=np.float64 if dt.kind == "f" else np.int64).astype(dt)
    except (ValueError, OverflowError):
        raise FormatError(f"{path}: {what}: non-numeric value") from None


def read_kvsml(path) -> Mesh:
    """Read a KVSML ``UnstructuredVolumeObject``."""
    return read_guarded(path, _read, "KVSML")


def _read(path: Path, data: bytes) -> Mesh:
    root = ET.fromstring(data)
    if root.tag != "KVSML":
        raise FormatError(f"{path}: not a KVSML file (root element <{root.tag[:40]}>)")
    obj = _child(path, root, "Object")
    volume = obj.find("UnstructuredVolumeObject")
    if volume is None:
        raise FormatError(f"{path}: KVSML object of type {obj.get('type')!r} is not an "
                          f"UnstructuredVolumeObject")
    kind = (volume.get("cell_type") or "").strip().lower()
    if kind == "point":
        raise FormatError(f"{path}: a point object (cell_type=\"point\") has no cells")
    ctype = CELL_TYPES.get(kind)
    if ctype is None:
        raise FormatError(f"{path}: unknown cell_type {volume.get('cell_type')!r}; known: "
                          + ", ".join(CELL_TYPES))
    node = _child(path, volume, "Node")
    nnodes = _size(path, node, "nnodes")
    coords = _array(path, _child(path, node, "Coord"), 3 * nnodes, "coordinates")
    point_data = {}
    value = node.find("Value")
    if value is not None:
        veclen = _size(path, value, "veclen") if value.get("veclen") is not None else 1
        if veclen < 1:
            raise FormatError(f"{path}: <Value> veclen must be positive")
        values = _array(path, value, nnodes * veclen, "node values")
        point_data[value.get("label") or "value"] = values.reshape(nnodes, veclen) \
            if veclen > 1 else values
    cell = _child(path, volume, "Cell")
    ncells = _size(path, cell, "ncells")
    conn = _array(path, _child(path, cell, "Connection"), ncells * ctype.n_nodes,
                  "connections").astype(np.int64).reshape(ncells, ctype.n_nodes)
    perm = KVS_TO_VTK.get(ctype)
    return mesh_from_blocks(coords.reshape(nnodes, 3), [(ctype, conn if perm is None
                                                         else conn[:, perm])],
                            point_data, source=str(path))
