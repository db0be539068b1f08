"""VTK XML unstructured-grid reader (``.vtu``).

Data arrays may be ``ascii``, inline ``binary`` (base64) or ``appended`` (raw or base64), each
with a ``UInt32`` or ``UInt64`` size header, uncompressed or compressed by zlib or LZMA (LZ4
needs the ``lz4`` package). Several pieces are joined. Point and cell arrays of numeric types
become fields; others (strings, bits) and the dataset's ``FieldData`` are skipped.

meshio 5.3 fails on three of the five VTK XML files of the test data (a ``String`` array in
``FieldData``; quadratic wedges and pyramids), so pbvr reads VTK XML itself.
"""

from __future__ import annotations

import base64
import binascii
import lzma
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..mesh import Mesh
from .cells import mesh_from_vtk, read_guarded

_TYPES = {"Int8": "i1", "UInt8": "u1", "Int16": "i2", "UInt16": "u2", "Int32": "i4",
          "UInt32": "u4", "Int64": "i8", "UInt64": "u8", "Float32": "f4", "Float64": "f8"}


class _Arrays:
    """Decodes the DataArray elements of one file."""

    def __init__(self, path: Path, root, appended: bytes | None, appended_base64: bool):
        self.path = path
        self.appended, self.appended_base64 = appended, appended_base64
        order = root.get("byte_order", "LittleEndian")
        if order not in ("LittleEndian", "BigEndian"):
            self.fail(f"unknown byte_order {order!r}")
        self.order = "<" if order == "LittleEndian" else ">"
        header = root.get("header_type", "UInt32")
        if header not in ("UInt32", "UInt64"):
            self.fail(f"unknown header_type {header!r}")
        self.header = np.dtype(self.order + _TYPES[header])
        self.compressor = root.get("compressor", "")
        if self.compressor not in ("", "vtkZLibDataCompressor", "vtkLZ4DataCompressor",
                                   "vtkLZMADataCompressor"):
            self.fail(f"unknown compressor {self.compressor!r}")

    def fail(self, what: str):
        raise FormatError(f"{self.path}: {what}")

    def _decompress(self, block: bytes, size: int) -> bytes:
        if self.compressor == "vtkZLibDataCompressor":
            d = zlib.decompressobj()
            out = d.decompress(block, size)
        elif self.compressor == "vtkLZMADataCompressor":
            d = lzma.LZMADecompressor()
            out = d.decompress(block, size)
        else:
            try:
                import lz4.block
            except ImportError:
                self.fail("LZ4-compressed data needs the lz4 package (pip install lz4)")
            out = lz4.block.decompress(block, uncompressed_size=size)
        if len(out) != size:
            self.fail(f"a compressed block gives {len(out)} bytes, its header says {size}")
        return out

    def _from_raw(self, raw: bytes, pos: int, nbytes: int, what: str) -> bytes:
        """The payload of the header + data at ``raw[pos:]``: ``nbytes`` bytes expected."""
        h = self.header.itemsize
        if self.compressor:
            if pos + h > len(raw):
                self.fail(f"{what}: truncated header")
            nblocks = int(np.frombuffer(raw, self.header, 1, pos)[0])
            if pos + h * (3 + nblocks) > len(raw):
                self.fail(f"{what}: truncated compression header ({nblocks} blocks)")
            head = np.frombuffer(raw, self.header, 3 + nblocks, pos).astype(np.int64)
            block, last, sizes = int(head[1]), int(head[2]), head[3:]
            total = block * (nblocks - 1) + (last or block) if nblocks else 0
            if total != nbytes:
                self.fail(f"{what}: compressed data of {total} bytes, expected {nbytes}")
            pos += h * (3 + nblocks)
            if pos + int(sizes.sum()) > len(raw):
                self.fail(f"{what}: truncated compressed data")
            parts = []
            for i, csize in enumerate(sizes.tolist()):
                size = (last or block) if i == nblocks - 1 else block
                parts.append(self._decompress(raw[pos:pos + csize], size))
                pos += csize
            return b"".join(parts)
        if pos + h > len(raw):
            self.fail(f"{what}: truncated header")
        size = int(np.frombuffer(raw, self.header, 1, pos)[0])
        if size != nbytes:
            self.fail(f"{what}: {size} bytes of data, expected {nbytes}")
        if pos + h + size > len(raw):
            self.fail(f"{what}: truncated data ({len(raw) - pos - h} of {size} bytes)")
        return raw[pos + h:pos + h + size]

    def _from_base64(self, text: bytes, nbytes: int, what: str) -> bytes:
        """Header and data as VTK writes them: the header and the data each base64-encoded
        (the header's encoding then ends in '='), or both in one encoding."""
        h = self.header.itemsize
        chars = lambda n: 4 * -(-n // 3)  # noqa: E731
        if not self.compressor:
            hc = chars(h)
            if text[hc - 1:hc] == b"=":
                raw = base64.b64decode(text[:hc])[:h] + base64.b64decode(
                    text[hc:hc + chars(nbytes)])
            else:
                raw = base64.b64decode(text[:chars(h + nbytes)])
            return self._from_raw(raw, 0, nbytes, what)
        first = base64.b64decode(text[:chars(h)])[:h]
        if len(first) < h:
            self.fail(f"{what}: truncated header")
        nblocks = int(np.frombuffer(first, self.header, 1)[0])
        hb = h * (3 + nblocks)
        if nblocks < 0 or chars(hb) > len(text):
            self.fail(f"{what}: implausible block count {nblocks}")
        hc = chars(hb)
        head = base64.b64decode(text[:hc])[:hb]
        csum = int(np.frombuffer(head, self.header, nblocks, 3 * h).astype(np.int64).sum())
        if csum < 0 or chars(csum) > len(text):
            self.fail(f"{what}: compressed sizes exceed the data")
        if text[hc - 1:hc] == b"=":
            raw = head + base64.b64decode(text[hc:hc + chars(csum)])
        else:
            raw = base64.b64decode(text[:chars(hb + csum)])
        return self._from_raw(raw, 0, nbytes, what)

    def read(self, elem, count: int, what: str) -> np.ndarray | None:
        """The ``count`` values of a DataArray; None for a type pbvr does not use."""
        code = _TYPES.get(elem.get("type", ""))
        if code is None:
            return None
        dt = np.dtype(self.order + code)
        fmt = elem.get("format", "ascii")
        if fmt == "ascii":
            words = (elem.text or "").split()
            if len(words) != count:
                self.fail(f"{what}: {len(words)} ASCII values, expected {count}")
            try:
                values = np.array(words, dtype=np.float64 if dt.kind == "f" else np.int64)
            except (ValueError, OverflowError):
                self.fail(f"{what}: non-numeric ASCII value")
            return values.astype(dt.newbyteorder("="))
        nbytes = count * dt.itemsize
        if fmt == "binary":
            payload = self._from_base64(b"".join((elem.text or "").encode("ascii").split()),
                                        nbytes, what)
        elif fmt == "appended":
            if self.appended is None:
                self.fail(f"{what}: appended data but no AppendedData section")
            try:
                offset = int(elem.get("offset", ""))
            except ValueError:
                self.fail(f"{what}: bad offset {elem.get('offset')!r}")
            if not 0 <= offset < len(self.appended):
                self.fail(f"{what}: offset {offset} outside the appended data")
            if self.appended_base64:
                payload = self._from_base64(self.appended[offset:], nbytes, what)
            else:
                payload = self._from_raw(self.appended, offset, nbytes, what)
        else:
            self.fail(f"{what}: unknown format {fmt!r}")
        return np.frombuffer(payload, dt, count).astype(dt.newbyteorder("="))


def _components(arrays: _Arrays, elem, what: str) -> int:
    try:
        comps = int(elem.get("NumberOfComponents", "1"))
    except ValueError:
        arrays.fail(f"{what}: bad NumberOfComponents")
    if not 1 <= comps <= 4096:
        arrays.fail(f"{what}: bad NumberOfComponents {comps}")
    return comps


def _named(arrays: _Arrays, parent, name: str, count: int, what: str) -> np.ndarray:
    for elem in parent.findall("DataArray"):
        if elem.get("Name") == name:
            out = arrays.read(elem, count, what)
            if out is None:
                arrays.fail(f"{what}: unsupported type {elem.get('type')!r}")
            return out
    arrays.fail(f"no {name!r} array in <{parent.tag}>")


def _attributes(arrays: _Arrays, parent, rows: int, kind: str, out: list) -> None:
    if parent is None:
        return
    for elem in parent.findall("DataArray"):
        name = elem.get("Name") or f"{kind}_array_{len(out)}"
        what = f"{kind} array {name!r}"
        comps = _components(arrays, elem, what)
        arr = arrays.read(elem, rows * comps, what)
        if arr is not None:
            out.append((name, arr.reshape(rows, comps) if comps > 1 else arr))


def _split_appended(path: Path, data: bytes):
    """The XML without its AppendedData payload, the payload, and whether it is base64."""
    tag = data.find(b"<AppendedData")
    if tag < 0:
        return data, None, False
    close = data.find(b">", tag)
    if close < 0:
        raise FormatError(f"{path}: unterminated <AppendedData> tag")
    head = data[tag:close + 1].decode("latin-1")
    base64_encoded = 'encoding="base64"' in head or "encoding='base64'" in head
    under = data.find(b"_", close)
    if under < 0:
        raise FormatError(f"{path}: AppendedData without its '_' marker")
    end = data.rfind(b"</AppendedData>")
    payload = data[under + 1:end if end > under else len(data)]
    return data[:tag] + b"</VTKFile>", payload, base64_encoded


def read_vtu(path) -> Mesh:
    """Read a VTK XML ``UnstructuredGrid`` file."""
    return read_guarded(path, _read, "VTK XML", errors=(binascii.Error, zlib.error, lzma.LZMAError, EOFError, UnicodeError))


def _read(path: Path, data: bytes) -> Mesh:
    xml, appended, appended_base64 = _split_appended(path, data)
    root = ET.fromstring(xml)
    if root.tag != "VTKFile":
        raise FormatError(f"{path}: not a VTK XML file (root element <{root.tag[:40]}>)")
    if root.get("type") != "UnstructuredGrid":
        raise FormatError(f"{path}: VTK XML type {root.get('type')!r} is not supported (only "
                          f"UnstructuredGrid)")
    arrays = _Arrays(path, root, appended, appended_base64)
    grid = root.find("UnstructuredGrid")
    if grid is None:
        raise FormatError(f"{path}: no <UnstructuredGrid> element")
    pieces = grid.findall("Piece")
    if not pieces:
        raise FormatError(f"{path}: no <Piece> element")
    all_points, all_types, all_offsets, all_conn = [], [], [], []
    point_fields, cell_fields = [], []
    n_points = n_conn = 0
    for p, piece in enumerate(pieces):
        try:
            npts = int(piece.get("NumberOfPoints", ""))
            ncells = int(piece.get("NumberOfCells", "0"))
        except ValueError:
            raise FormatError(f"{path}: piece {p}: bad NumberOfPoints / NumberOfCells") from None
        if npts < 0 or ncells < 0 or (not arrays.compressor and npts + ncells > len(data)):
            raise FormatError(f"{path}: piece {p}: implausible sizes {npts} points, {ncells} "
                              f"cells for a {len(data)}-byte file")
        pts_elem = piece.find("Points")
        if pts_elem is None or pts_elem.find("DataArray") is None:
            if npts:
                raise FormatError(f"{path}: piece {p} has no <Points>")
            pts = np.zeros((0, 3))
        else:
            elem = pts_elem.find("DataArray")
            comps = _components(arrays, elem, "Points")
            if comps != 3:
                raise FormatError(f"{path}: points have {comps} components, expected 3")
            pts = arrays.read(elem, 3 * npts, "Points")
            if pts is None:
                raise FormatError(f"{path}: points of type {elem.get('type')!r}")
            pts = pts.reshape(npts, 3)
        cells = piece.find("Cells")
        if ncells:
            if cells is None:
                raise FormatError(f"{path}: piece {p} has {ncells} cells but no <Cells>")
            ends = _named(arrays, cells, "offsets", ncells, "cell offsets").astype(np.int64)
            if np.any(np.diff(ends) < 0) or ends[0] < 0 or (not arrays.compressor
                                                             and ends[-1] > len(data)):
                raise FormatError(f"{path}: piece {p}: cell offsets are not non-decreasing")
            conn = _named(arrays, cells, "connectivity", int(ends[-1]), "connectivity")
            types = _named(arrays, cells, "types", ncells, "cell types")
        else:
            ends, conn, types = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
        pf, cf = [], []
        _attributes(arrays, piece.find("PointData"), npts, "point", pf)
        _attributes(arrays, piece.find("CellData"), ncells, "cell", cf)
        all_points.append(pts)
        all_types.append(types.astype(np.int64))
        all_offsets.append(ends + n_conn)
        all_conn.append(conn.astype(np.int64) + n_points)
        point_fields.append(dict(pf))
        cell_fields.append(dict(cf))
        n_points += npts
        n_conn += len(conn)
    point_data = {k: np.concatenate([f[k] for f in point_fields]) for k in point_fields[0]
                  if all(k in f and f[k].shape[1:] == point_fields[0][k].shape[1:]
                         for f in point_fields)}
    cell_data = {k: np.concatenate([f[k] for f in cell_fields]) for k in cell_fields[0]
                 if all(k in f and f[k].shape[1:] == cell_fields[0][k].shape[1:]
                        for f in cell_fields)}
    offsets = np.concatenate([[0]] + all_offsets).astype(np.int64)
    return mesh_from_vtk(np.concatenate(all_points), np.concatenate(all_types), offsets,
                         np.concatenate(all_conn), point_data, cell_data, source=str(path))
