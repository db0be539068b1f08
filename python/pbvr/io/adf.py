"""CGNS files of the ADF flavour (the CGNS library's own binary format before HDF5, still
written by ``cgnsconvert -a``/``hdf2adf`` and by older solvers): a read-only parser of the
node tree, from the format as the CGNS library's ADF core writes it (``src/adf``).

The file is a tree of nodes, each a fixed 246-byte header, found by disk pointers
``(block, offset)`` at byte ``4096 block + offset``:

- **file header** (186 bytes at 0): the "what" string ``ADF Database Version`` with the
  version letter at byte 25 (``A``: legacy, every integer ASCII hex; ``B``: disk pointers and
  dimension values binary in the file's byte order, other counts still ASCII hex), the
  numeric format at byte 100 (``L`` IEEE little-endian, ``B`` big-endian; ``C`` Cray and
  ``N`` native are refused), the 12 sizes of the writer's C types (bytes 106..129, two hex
  digits each: an ``I8`` may be 4 bytes in files of 32-bit systems), the root node's pointer
  (134);
- **node header** (``NoDe`` ... ``TaiL``): name and label (32 blank-padded bytes each), the
  number of children and the pointer to the sub-node table (``SNTb``: 16 bytes, then 44-byte
  entries of child name and pointer), the data type (``MT``, ``I4``, ``I8``, ``U4``, ``U8``,
  ``R4``, ``R8``, ``X4``, ``X8``, ``C1``, ``B1``, ``LK``), the dimensions (Fortran order,
  the first varying fastest), the number of data chunks and the pointer to the one chunk
  (``DaTa``: 16 bytes, the values, ``dEnD``) or to the table of chunks (``DCtb``: 16 bytes,
  then 24-byte entries of start and end pointers);
- **links** (type ``LK``): the data ``FILE>PATH`` (``>PATH`` within the file); the target's
  children and data stand for the link's (within the file, or in an ADF file named relative
  to this one's directory; at most 100 links deep).

Data come back as the HDF5 flavour's datasets do (:mod:`pbvr.io.cgns`): the dimensions in
reverse (C) order, native byte order, ``C1`` as int8. Every read is bounds-checked: a
damaged file is a one-line :class:`~pbvr.errors.FormatError`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FormatError

#: Bytes 4..23 of every ADF file.
MAGIC = b"ADF Database Version"
BLOCK = 4096
HEADER_SIZE = 186
NODE_SIZE = 246
#: The null pointer: block 0, offset 4096.
_BLANK = (0, BLOCK)
MAX_LINK_DEPTH = 100
MAX_DIMENSIONS = 12

#: Data type -> (numpy kind, index of its C size among the header's sizes, components).
#: The sizes: char, short, int, long, float, double (then the pointers').
_TYPES = {"I4": ("i", 2, 1), "U4": ("u", 2, 1), "I8": ("i", 3, 1), "U8": ("u", 3, 1),
          "R4": ("f", 4, 1), "R8": ("f", 5, 1), "X4": ("c", 4, 2), "X8": ("c", 5, 2),
          "C1": ("i", 0, 1), "B1": ("u", 0, 1), "LK": ("i", 0, 1)}


def is_adf(path) -> bool:
    """Whether ``path`` starts as an ADF file does."""
    try:
        with open(path, "rb") as f:
            head = f.read(32)
    except OSError:
        return False
    return head[4:24] == MAGIC


def _text(raw: bytes) -> str:
    """A blank-padded name: cut at a NUL, trailing blanks stripped."""
    return raw.split(b"\x00", 1)[0].rstrip(b" ").decode("latin-1")


class AdfFile:
    """An open ADF file (memory-mapped, read only)."""

    def __init__(self, path, *, depth: int = 0):
        self.path = Path(path)
        self.depth = depth
        self._others: dict = {}
        #: The targets of the links resolved so far, by the link node's byte position: each
        #: link is followed once (a tree of links naming links would otherwise be walked
        #: once per path through it, exponentially often).
        self._targets: dict = {}
        try:
            size = self.path.stat().st_size
            if size < HEADER_SIZE:
                self.fail(f"{size} bytes: shorter than an ADF file header")
            self.data = np.memmap(self.path, dtype=np.uint8, mode="r")
        except (OSError, ValueError) as e:
            raise FormatError(f"{self.path}: cannot read ({getattr(e, 'strerror', None) or e})") from None
        h = self._bytes(0, HEADER_SIZE)
        if h[4:24] != MAGIC:
            self.fail("not an ADF file")
        for tag, at in ((b"AdF0", 32), (b"AdF1", 64), (b"AdF2", 96), (b"AdF3", 102),
                        (b"AdF4", 130), (b"AdF5", 182)):
            if h[at:at + 4] != tag:
                self.fail(f"bad file header (no {tag.decode()} tag)")
        version = h[25:26]
        if version not in (b"A", b"B"):
            self.fail(f"ADF version letter {version!r}: only A and B files are read")
        self.legacy = version == b"A"
        fmt = h[100:101]
        if fmt == b"C":
            self.fail("a Cray-format ADF file: convert it on its machine (cgnsconvert -h)")
        if fmt == b"L":
            self.order = "<"
        elif fmt == b"B":
            self.order = ">"
        elif fmt == b"N" and not self.legacy:
            # Native: the byte order is not recorded; the root pointer's offset (266) tells.
            self.order = "<" if h[142:146] == b"\x0a\x01\x00\x00" else ">"
        else:
            self.fail(f"numeric format {fmt!r}: only IEEE little- and big-endian files are read")
        try:
            self.sizes = [int(h[106 + 2 * k:108 + 2 * k], 16) for k in range(12)]
        except ValueError:
            self.fail("bad file header (the type sizes are not hex digits)")
        # The end-of-file pointer (146) names the file's last byte in use: a file cut before
        # it has lost nodes or data.
        end = self._position(self._pointer(146)) + 1
        if size < end:
            self.fail(f"truncated: {size:,} bytes, its header's end-of-file pointer needs {end:,}")
        self.root = self.node(self._pointer(134), "/")

    def fail(self, message: str):
        raise FormatError(f"{self.path}: {message}")

    def close(self) -> None:
        """Let the mapping go (the arrays :meth:`AdfNode.values` gave are copies)."""
        self.data = np.zeros(0, np.uint8)
        for other in self._others.values():
            other.close()
        self._others = {}

    # --- raw reads ---------------------------------------------------------------------

    def _bytes(self, at: int, n: int) -> bytes:
        if at < 0 or n < 0 or at + n > self.data.size:
            self.fail(f"malformed ADF file (a structure at byte {at:,} runs past its end)")
        return self.data[at:at + n].tobytes()

    def _hex(self, raw: bytes, what: str) -> int:
        try:
            return int(raw, 16)
        except ValueError:
            self.fail(f"malformed ADF file ({what} {raw!r} is not hex digits)")

    def _pointer_of(self, raw: bytes) -> tuple:
        if self.legacy:
            return self._hex(raw[:8], "a disk pointer"), self._hex(raw[8:12], "a disk pointer")
        block = int.from_bytes(raw[:8], "little" if self.order == "<" else "big")
        offset = int.from_bytes(raw[8:12], "little" if self.order == "<" else "big")
        return block, offset

    def _pointer(self, at: int) -> tuple:
        return self._pointer_of(self._bytes(at, 12))

    def _position(self, ptr: tuple) -> int:
        block, offset = ptr
        if offset > BLOCK:
            self.fail(f"malformed ADF file (disk pointer offset {offset} beyond a block)")
        return block * BLOCK + offset

    def _tagged(self, ptr: tuple, tag: bytes, what: str) -> int:
        """The byte position of the structure ``ptr`` points at, checked to start with ``tag``."""
        at = self._position(ptr)
        if self._bytes(at, 4) != tag:
            self.fail(f"malformed ADF file (no {what} at byte {at:,})")
        return at

    def node(self, ptr: tuple, where: str) -> "AdfNode":
        at = self._tagged(ptr, b"NoDe", f"node {where}")
        raw = self._bytes(at, NODE_SIZE)
        if raw[242:246] != b"TaiL":
            self.fail(f"malformed ADF file (node {where} at byte {at:,} has no end tag)")
        return AdfNode(self, raw, where, at)

    def chunk(self, ptr: tuple, where: str) -> tuple:
        """``(first byte, bytes)`` of the values of the data chunk at ``ptr``."""
        at = self._tagged(ptr, b"DaTa", f"data chunk of {where}")
        end = self._position(self._pointer(at + 4))
        if end < at + 16 or self._bytes(end, 4) != b"dEnD":
            self.fail(f"malformed ADF file (the data chunk of {where} does not end)")
        return at + 16, end - at - 16

    def other(self, name: str) -> "AdfFile":
        """The ADF file a link names (relative to this file's directory)."""
        target = Path(name)
        if not target.is_absolute():
            target = self.path.parent / target
        key = str(target)
        if key not in self._others:
            if self.depth >= MAX_LINK_DEPTH:
                self.fail(f"links more than {MAX_LINK_DEPTH} deep")
            if not target.is_file():
                self.fail(f"a link names {name!r}, which is not a file")
            if not is_adf(target):
                self.fail(f"a link names {name!r}, which is not an ADF file")
            self._others[key] = AdfFile(target, depth=self.depth + 1)
        return self._others[key]


class AdfNode:
    """One node of an ADF file: its name, label, children and data (links followed)."""

    def __init__(self, file: AdfFile, raw: bytes, where: str, at: int = -1):
        self.file, self.where, self.at = file, where, at
        f = file
        self.name = _text(raw[4:36])
        self.label = _text(raw[36:68])
        self.n_children = f._hex(raw[68:76], "a child count")
        self._table = f._pointer_of(raw[84:96])
        self.type = _text(raw[96:128]).upper()
        ndim = f._hex(raw[128:130], "a dimension count")
        if ndim > MAX_DIMENSIONS:
            f.fail(f"malformed ADF file (node {where} has {ndim} dimensions)")
        if f.legacy:
            dims = [f._hex(raw[130 + 8 * k:138 + 8 * k], "a dimension") for k in range(ndim)]
        else:
            dims = np.frombuffer(raw[130:226], dtype=f"{f.order}u8")[:ndim].tolist()
        self.dims = [int(d) for d in dims]
        self.n_chunks = f._hex(raw[226:230], "a chunk count")
        self._data = f._pointer_of(raw[230:242])

    def _resolved(self, depth: int = 0) -> "AdfNode":
        """The node a link stands for (itself if it is no link); at most
        :data:`MAX_LINK_DEPTH` links deep, each link followed once per file."""
        if self.type != "LK":
            return self
        targets = self.file._targets
        if self.at in targets:
            got = targets[self.at]
            if got is None:
                self.file.fail(f"the link at {self.where} leads back to itself")
            return got
        if depth >= MAX_LINK_DEPTH:
            self.file.fail(f"links more than {MAX_LINK_DEPTH} deep at {self.where}")
        targets[self.at] = None  # (being resolved: a cycle meets it)
        text = bytes(self._raw_values()).decode("latin-1")
        name, sep, path = text.partition(">")
        if not sep:
            self.file.fail(f"malformed link at {self.where} ({text!r})")
        file = self.file.other(name) if name else self.file
        node = file.root
        for part in [p for p in path.split("/") if p]:
            node = node._resolved(depth + 1)
            node = next((c for c in node._children() if c.name == part), None)
            if node is None:
                self.file.fail(f"the link at {self.where} names {text!r}, which does not exist")
        targets[self.at] = node = node._resolved(depth + 1)
        return node

    @property
    def target_label(self) -> str:
        """The label of the node a link stands for (the ADF library writes links unlabelled);
        a node's own label otherwise."""
        return self._resolved().label if self.type == "LK" else self.label

    def _children(self) -> list:
        """The node's own children (a link's are its target's: :meth:`children`)."""
        f = self.file
        if self.n_children == 0 or tuple(self._table) == _BLANK:
            return []
        at = f._tagged(self._table, b"SNTb", f"sub-node table of {self.where}")
        end = f._position(f._pointer(at + 4))
        if (end - at - 16) // 44 < self.n_children or f._bytes(end, 4) != b"snTE":
            f.fail(f"malformed ADF file (the sub-node table of {self.where} is too short)")
        raw = f._bytes(at + 16, 44 * self.n_children)
        base = self.where.rstrip("/")
        return [f.node(f._pointer_of(raw[44 * k + 32:44 * k + 44]),
                       f"{base}/{_text(raw[44 * k:44 * k + 32])}") for k in range(self.n_children)]

    def children(self) -> list:
        return self._resolved()._children()

    def _raw_values(self) -> np.ndarray:
        """The node's data bytes (no link followed), as uint8."""
        f = self.file
        if self.type == "MT" or not self.dims:
            return np.zeros(0, np.uint8)
        kind = _TYPES.get(self.type.split("[")[0])
        if kind is None:
            f.fail(f"node {self.where}: data type {self.type!r} is not read")
        size = f.sizes[kind[1]] * kind[2]
        count = int(np.prod(np.array(self.dims, dtype=np.float64)))
        nbytes = size * count
        if nbytes > f.data.size:
            f.fail(f"node {self.where} declares {nbytes:,} bytes of data, more than the file holds")
        if nbytes == 0:  # a dimension of 0: an empty array (as HDF5 holds one)
            return np.zeros(0, np.uint8)
        if self.n_chunks == 0 or tuple(self._data) == _BLANK:
            f.fail(f"node {self.where} has no data")
        if self.n_chunks == 1:
            spans = [f.chunk(self._data, self.where)]
        else:
            at = f._tagged(self._data, b"DCtb", f"data-chunk table of {self.where}")
            end = f._position(f._pointer(at + 4))
            n = (end - at - 16) // 24
            if n < self.n_chunks or f._bytes(end, 4) != b"dcTE":
                f.fail(f"malformed ADF file (the data-chunk table of {self.where} is too short)")
            raw = f._bytes(at + 16, 24 * self.n_chunks)
            spans = [f.chunk(f._pointer_of(raw[24 * k:24 * k + 12]), self.where)
                     for k in range(self.n_chunks)]
        if sum(n for _, n in spans) < nbytes:
            f.fail(f"node {self.where}: its data chunks hold fewer bytes than its dimensions need")
        if len(spans) == 1:
            start, _ = spans[0]
            return f.data[start:start + nbytes]
        out = np.empty(nbytes, np.uint8)
        done = 0
        for start, n in spans:
            take = min(n, nbytes - done)
            out[done:done + take] = f.data[start:start + take]
            done += take
            if done == nbytes:
                break
        return out

    def values(self):
        """The node's data as an array (dimensions reversed, as HDF5 holds them; native byte
        order), or None for a node without data."""
        node = self._resolved()
        f = node.file
        if node.type == "MT" or not node.dims:
            return None
        raw = node._raw_values()  # (an unknown type fails here)
        kind, which, parts = _TYPES[node.type.split("[")[0]]
        size = f.sizes[which]
        if node.type in ("I8", "U8") and size == 4:  # a 32-bit writer's long
            arr = np.frombuffer(raw, dtype=f"{f.order}{kind}4").astype(np.int64 if kind == "i" else np.uint64)
        else:
            arr = np.frombuffer(raw, dtype=f"{f.order}{kind}{size * parts}")
            arr = arr.astype(arr.dtype.newbyteorder("="))
        return arr.reshape(node.dims[::-1])
