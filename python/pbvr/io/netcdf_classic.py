"""The size a netCDF classic file must have, from its header.

The netCDF library reads the bytes a truncated classic or 64-bit-offset file lacks as zeros
(fill values), so a cut-off Exodus file would give fields of zeros. The header says where
every variable's data lie (the netCDF classic format specification: ``magic numrecs dim_list
gatt_list var_list``, big-endian; each variable's ``begin`` offset, its dimensions and type):
a fixed-size variable ends at ``begin + product(shape) * size``; a record variable's last
record at ``begin + (numrecs - 1) * recsize + size of one record``, where ``recsize`` is the
sum of the record variables' padded record sizes (one record variable alone: unpadded).
:func:`needed_size` gives the largest such end; the sizes are computed from the dimensions,
not from the header's ``vsize`` (which saturates at 2^32 - 1 for large variables).

CDF-1 (classic: 32-bit offsets), CDF-2 (64-bit offsets) and CDF-5 (64-bit data) are read;
netCDF-4 files are HDF5 files, whose library checks their end itself.
"""

from __future__ import annotations

import struct

#: The bytes of each netCDF type (NC_BYTE .. NC_UINT64).
_TYPE_SIZES = {1: 1, 2: 1, 3: 2, 4: 4, 5: 4, 6: 8, 7: 1, 8: 2, 9: 4, 10: 8, 11: 8}
_DIMENSION, _VARIABLE, _ATTRIBUTE = 10, 11, 12
#: numrecs of a file being written as a stream: unknown.
_STREAMING = 0xFFFFFFFF


class HeaderError(ValueError):
    """The header is not a well-formed netCDF classic header."""


class _Reader:
    def __init__(self, data: bytes, version: int):
        self.data, self.pos = data, 4
        self.big = version == 5          # CDF-5: 64-bit counts and sizes
        self.offset64 = version in (2, 5)

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise HeaderError("the header ends early")
        b = self.data[self.pos:self.pos + n]
        self.pos += n
        return b

    def u32(self) -> int:
        return struct.unpack(">I", self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack(">Q", self.take(8))[0]

    def count(self) -> int:
        return self.u64() if self.big else self.u32()

    def offset(self) -> int:
        return self.u64() if self.offset64 else self.u32()

    def name(self) -> bytes:
        n = self.count()
        return self.take(_padded(n))[:n]

    def list_header(self, tag: int) -> int:
        """The element count of a list (0 for an ABSENT list)."""
        t = self.u32()
        n = self.count()
        if t == 0 and n == 0:
            return 0
        if t != tag:
            raise HeaderError(f"expected list tag {tag}, got {t}")
        return n

    def skip_attributes(self) -> None:
        for _ in range(self.list_header(_ATTRIBUTE)):
            self.name()
            size = _type_size(self.u32())
            self.take(_padded(self.count() * size))


def _padded(n: int) -> int:
    return (n + 3) // 4 * 4


def _type_size(t: int) -> int:
    if t not in _TYPE_SIZES:
        raise HeaderError(f"unknown variable type {t}")
    return _TYPE_SIZES[t]


def classic_version(head: bytes) -> int | None:
    """1, 2 or 5 for a netCDF classic file starting with ``head``; None otherwise."""
    if len(head) >= 4 and head[:3] == b"CDF" and head[3] in (1, 2, 5):
        return head[3]
    return None


def needed_size(header: bytes) -> int | None:
    """The bytes a classic netCDF file with this header must hold (``header``: the file's
    start, at least its whole header); None when the file is being streamed (numrecs
    unknown). A :class:`HeaderError` for a header that is not well formed."""
    version = classic_version(header)
    if version is None:
        raise HeaderError("not a netCDF classic file")
    r = _Reader(header, version)
    numrecs = r.count()
    if numrecs == (_STREAMING if not r.big else 0xFFFFFFFFFFFFFFFF):
        return None
    dims = []
    for _ in range(r.list_header(_DIMENSION)):
        r.name()
        dims.append(r.count())
    r.skip_attributes()
    fixed_end, record_vars = r.pos, []
    for _ in range(r.list_header(_VARIABLE)):
        r.name()
        ids = [r.count() for _ in range(r.count())]
        if any(i >= len(dims) for i in ids):
            raise HeaderError("a variable names a dimension that is not there")
        r.skip_attributes()
        size = _type_size(r.u32())
        r.count()  # vsize: recomputed below
        begin = r.offset()
        shape = [dims[i] for i in ids]
        is_record = bool(shape) and shape[0] == 0
        for n in (shape[1:] if is_record else shape):
            size *= n
        if is_record:
            record_vars.append((begin, size))
        else:
            fixed_end = max(fixed_end, begin + size)
    end = fixed_end
    if record_vars and numrecs > 0:
        recsize = record_vars[0][1] if len(record_vars) == 1 else \
            sum(_padded(s) for _, s in record_vars)
        end = max(end, max(begin + (numrecs - 1) * recsize + s for begin, s in record_vars))
    return end


def check_size(path, open_file=open) -> str | None:
    """Why the classic netCDF file ``path`` is too short for its header (a phrase), or None
    (long enough, not a classic file, or a header this cannot judge: the netCDF library then
    says what it makes of it)."""
    with open_file(path, "rb") as f:
        head = f.read(4)
        if classic_version(head) is None:
            return None
        size = f.seek(0, 2)
        # The header holds at most the names and attributes: read in growing pieces.
        chunk = 1 << 16
        while True:
            f.seek(0)
            data = f.read(min(chunk, size))
            try:
                need = needed_size(data)
                break
            except HeaderError as e:
                if "ends early" not in str(e) or chunk >= size:
                    return None if "ends early" not in str(e) else \
                        f"truncated: {size:,} bytes end inside the header"
                chunk *= 16
    if need is not None and size < need:
        return f"truncated: {size:,} bytes, its header's layout needs {need:,}"
    return None
