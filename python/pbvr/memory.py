"""Process memory: keep freed blocks for reuse instead of handing them back to the system.

A mesh sampled piece by piece (or range by range) allocates the same large arrays again and
again: a piece's connectivity, points and fields, the core's cell tables, the particles. glibc
serves blocks above its mmap threshold (at most 32 MB) with fresh mappings and unmaps them on
free, so every piece pays for faulting in and zeroing hundreds of megabytes of fresh pages.
Reading an Oral piece (4.5 M hexahedra) took 0.90 s with fresh pages and 0.45 s with
freed blocks kept, on the 2-core VM of bench/README.md (``bench/pieces.py``, medians of 10
pieces, 2026-12-15); sampling it was the same either way. :func:`keep_freed_memory` asks
malloc to serve large blocks from its heap and to keep up to 2 GB of freed memory there, so
the next piece reuses pages already mapped.

The cost is that freed memory is not returned to the system while the process runs (the
resident set stays near its peak): the command line turns it on for its own process
(``PBVR_KEEP_FREED_MEMORY=0`` turns it off); a program embedding pbvr decides for itself.
Allocations of the core's worker threads beyond their arenas still get fresh mappings.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

#: glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
#: Freed memory kept at the top of the heap before it is trimmed.
KEEP_BYTES = 2 ** 31 - 1

_state = {"on": False}


def keep_freed_memory() -> bool:
    """Serve large blocks from malloc's heap and keep freed memory for reuse (glibc only;
    elsewhere, or with ``PBVR_KEEP_FREED_MEMORY=0``, nothing changes). Returns whether it is
    on."""
    if _state["on"]:
        return True
    if os.environ.get("PBVR_KEEP_FREED_MEMORY", "1").strip() == "0":
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    _state["on"] = bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, KEEP_BYTES))
    return _state["on"]
