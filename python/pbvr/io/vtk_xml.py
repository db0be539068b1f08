"""The VTK XML data arrays: ``DataArray`` elements decoded (ASCII, inline binary in base64,
raw or base64 appended data; zlib, lz4-less lzma and uncompressed blocks; every numeric type),
the one decoder of the ``.vtu``/``.vts`` readers and of the ``.vtp`` surfaces."""

from __future__ import annotations

import base64
import binascii
import lzma
import zlib
from pathlib import Path

import numpy as np

from ..errors import FormatError
from .cells import read_guarded, vtk_xml_root  # noqa: F401


VTK_TYPES = {"Int8": "i1", "UInt8": "u1", "Int16": "i2", "UInt16": "u2", "Int32": "i4",
          "UInt32": "u4", "Int64": "i8", "UInt64": "u8", "Float32": "f4", "Float64": "f8"}


class DataArrays:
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
        self.header = np.dtype(self.order + VTK_TYPES[header])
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

    def _payload(self, elem, nbytes: int, what: str):
        """The bytes of a binary or appended DataArray: a view of the file for raw appended
        data, else the decoded bytes."""
        fmt = elem.get("format", "ascii")
        if fmt == "binary":
            return self._from_base64(b"".join((elem.text or "").encode("ascii").split()),
                                     nbytes, what)
        if fmt == "appended":
            if self.appended is None:
                self.fail(f"{what}: appended data but no AppendedData section")
            try:
                offset = int(elem.get("offset", ""))
            except ValueError:
                self.fail(f"{what}: bad offset {elem.get('offset')!r}")
            if not 0 <= offset < len(self.appended):
                self.fail(f"{what}: offset {offset} outside the appended data")
            if self.appended_base64:
                return self._from_base64(bytes(self.appended[offset:]), nbytes, what)
            return self._from_raw(self.appended, offset, nbytes, what)
        self.fail(f"{what}: unknown format {fmt!r}")

    def read(self, elem, count: int, what: str) -> np.ndarray | None:
        """The ``count`` values of a DataArray in its file type, or None for a type pbvr does
        not use. Raw appended data is returned as a read-only view of the mapped file (no
        copy): callers copy what they keep (a view must not outlive the reading, since the
        file may change under it)."""
        code = VTK_TYPES.get(elem.get("type", ""))
        if code is None:
            return None
        dt = np.dtype(self.order + code)
        if elem.get("format", "ascii") == "ascii":
            words = (elem.text or "").split()
            if len(words) != count:
                self.fail(f"{what}: {len(words)} ASCII values, expected {count}")
            try:
                values = np.array(words, dtype=np.float64 if dt.kind == "f" else np.int64)
            except (ValueError, OverflowError):
                self.fail(f"{what}: non-numeric ASCII value")
            return values.astype(dt.newbyteorder("="))
        return np.frombuffer(self._payload(elem, count * dt.itemsize, what), dt, count)

    def is_view(self, elem) -> bool:
        """Whether :meth:`read` gives ``elem`` as a view of the file (raw appended data)."""
        return (elem.get("format", "ascii") == "appended" and not self.compressor
                and not self.appended_base64 and self.appended is not None)


def components(arrays: DataArrays, elem, what: str) -> int:
    try:
        comps = int(elem.get("NumberOfComponents", "1"))
    except ValueError:
        arrays.fail(f"{what}: bad NumberOfComponents")
    if not 1 <= comps <= 4096:
        arrays.fail(f"{what}: bad NumberOfComponents {comps}")
    return comps


def named_array(arrays: DataArrays, parent, name: str, count: int, what: str) -> np.ndarray:
    for elem in parent.findall("DataArray"):
        if elem.get("Name") == name:
            out = arrays.read(elem, count, what)
            if out is None:
                arrays.fail(f"{what}: unsupported type {elem.get('type')!r}")
            return out
    arrays.fail(f"no {name!r} array in <{parent.tag}>")


def read_attributes(arrays: DataArrays, parent, rows: int, kind: str, out: list) -> None:
    if parent is None:
        return
    for elem in parent.findall("DataArray"):
        name = elem.get("Name") or f"{kind}_array_{len(out)}"
        what = f"{kind} array {name!r}"
        comps = components(arrays, elem, what)
        arr = arrays.read(elem, rows * comps, what)
        if arr is not None:
            out.append((name, arr.reshape(rows, comps) if comps > 1 else arr))


#: How far from the end of a file the closing tags of its appended data are looked for.
TAIL_BYTES = 1 << 16


def split_appended(path: Path, data: bytes):
    """The XML without its AppendedData payload, the payload, and whether it is base64."""
    tag = data.find(b"<AppendedData")
    if tag < 0:
        return bytes(data), None, False
    close = data.find(b">", tag)
    if close < 0:
        raise FormatError(f"{path}: unterminated <AppendedData> tag")
    head = data[tag:close + 1].decode("latin-1")
    base64_encoded = 'encoding="base64"' in head or "encoding='base64'" in head
    under = data.find(b"_", close)
    if under < 0:
        raise FormatError(f"{path}: AppendedData without its '_' marker")
    # The section's closing tags end the file (looked for near its end): without them the
    # file was cut, and an array of it may be short.
    end = data.rfind(b"</AppendedData>", max(under, len(data) - TAIL_BYTES))
    if end < 0 or data.find(b"</VTKFile>", end) < 0:
        raise FormatError(f"{path}: truncated (it ends before its closing "
                          f"</AppendedData></VTKFile> tags)")
    # A view of the payload, not a copy (``data`` may be a mapped file of many gigabytes).
    payload = memoryview(data)[under + 1:end]
    return data[:tag] + b"</VTKFile>", payload, base64_encoded


DECODE_ERRORS = (binascii.Error, zlib.error, lzma.LZMAError, EOFError, UnicodeError)
