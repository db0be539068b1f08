"""The machine as pbvr's core sees it: the SIMD path its hot loops take, the CPU features it
looked at, the cache sizes read at run time and the sizes derived from them, and the threads.

``PBVR_SIMD=avx512|avx2|neon|portable`` (read once, when the core first needs it) forces a
path; a path the CPU lacks is never taken (the widest one below the request is, and an
unknown value is ignored), and ``simd_note`` says why. On aarch64, ``neon`` names the
portable path, which the compiler vectorises with NEON there. ``PBVR_CACHE_L2`` (bytes, or with a
``K`` or ``M`` suffix) replaces the L2 size the derived sizes use.

    >>> import pbvr.system
    >>> pbvr.system.describe()["simd"]      # doctest: +SKIP
    'avx2'
    >>> print(pbvr.system.text())           # doctest: +SKIP
"""

from __future__ import annotations

from . import _core


def describe() -> dict:
    """The system description: ``simd`` (the path taken: ``avx512``, ``avx2`` or
    ``portable``), ``simd_requested`` (``PBVR_SIMD`` or None), ``simd_note`` (why the path
    is not the one requested, or None), ``simd_supported`` (the paths this CPU supports,
    narrowest first), ``features``, ``caches`` (``l1d``, ``l2``, ``l3`` in bytes and their
    ``source``: ``sysfs``, ``cpuid`` or ``defaults``), ``l2_budget`` (the L2 size the
    derived sizes use), ``sizes`` (those sizes by name), ``threads`` (available to this
    process) and ``arch``."""
    return dict(_core.system_info())


def _bytes(n: int) -> str:
    for unit, size in (("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size and n % size == 0:
            return f"{n // size} {unit}"
    return f"{n} B"


def text(info: dict | None = None) -> str:
    """:func:`describe` (or ``info``) as lines of ``name: value``."""
    d = describe() if info is None else info
    c = d["caches"]
    simd = d["simd"]
    if d.get("simd_requested"):
        simd += f" (PBVR_SIMD={d['simd_requested']})"
    lines = [
        f"simd: {simd}",
        f"simd supported: {', '.join(d['simd_supported'])}",
        f"cpu features: {' '.join(d['features']) or 'none detected'}",
        f"caches: L1d {_bytes(c['l1d'])}, L2 {_bytes(c['l2'])}, L3 {_bytes(c['l3'])} ({c['source']})",
        f"L2 budget: {_bytes(d['l2_budget'])}",
        "sizes: " + ", ".join(f"{k} {v}" for k, v in d["sizes"].items()),
        f"threads: {d['threads']}",
        f"arch: {d['arch']}",
    ]
    if d.get("simd_note"):
        lines.insert(1, f"simd note: {d['simd_note']}")
    return "\n".join(lines)
