"""Helpers shared by the benchmarks: machine description, timing, result files, tables.

Each benchmark writes ``bench/results/NAME.json`` (everything measured, raw timings included)
and ``bench/results/NAME.md`` (a readable section) through :func:`write_results`.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import resource
import shlex
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, List, Optional, Sequence

BENCH_DIR = Path(__file__).resolve().parent
REPO = BENCH_DIR.parent
#: Where the results go: ``$PBVR_BENCH_RESULTS``, else ``bench/results`` (bench/run.py points
#: its quick runs elsewhere, so that they do not replace the full runs' results).
RESULTS_DIR = Path(os.environ.get("PBVR_BENCH_RESULTS") or BENCH_DIR / "results")
#: The real datasets: ``$PBVR_DATA``, else ``../shared/data`` beside the repository (as the tests).
DATA = Path(os.environ.get("PBVR_DATA") or REPO.parent / "shared" / "data")
#: The LOx post's PLOT3D grid (its solution file lies beside it).
POST_GRID = str(DATA / "plot3d_lox_post" / "postxyz.bin")
#: The paper-scale meshes that tools/make_large.py writes: ``$PBVR_LARGE_DATA``, else /work/large.
LARGE_DATA = Path(os.environ.get("PBVR_LARGE_DATA") or "/work/large")


# --------------------------------------------------------------------------------------------
# Machine, date, command

def _read(path: str) -> str:
    try:
        return Path(path).read_text()
    except OSError:
        return ""


def cpu_model() -> str:
    for line in _read("/proc/cpuinfo").splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("model name", "Model", "cpu model"):
            return value.strip()
    return platform.processor() or platform.machine() or "unknown"


def memory_total_bytes() -> Optional[int]:
    for line in _read("/proc/meminfo").splitlines():
        if line.startswith("MemTotal:"):
            parts = line.split()
            if len(parts) >= 2 and parts[1].isdigit():
                return int(parts[1]) * 1024  # the value is in kB (KiB)
    return None


def _git(*args: str) -> Optional[str]:
    try:
        out = subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


def git_commit() -> str:
    out = _git("rev-parse", "--short", "HEAD")
    return out.strip() if out and out.strip() else "unknown"


def git_dirty() -> Optional[bool]:
    """Whether the working tree differs from HEAD (tracked or untracked files), leaving out
    ``bench/results/`` which the benchmarks themselves write. None if git is unavailable."""
    out = _git("status", "--porcelain")
    if out is None:
        return None
    changed = [line[3:] for line in out.splitlines() if line.strip()]
    return any(not path.strip('"').startswith("bench/results/") for path in changed)


def package_versions() -> dict:
    versions = {}
    try:
        import numpy
        versions["numpy"] = numpy.__version__
    except ImportError:
        versions["numpy"] = None
    try:
        import pbvr
        versions["pbvr"] = getattr(pbvr, "__version__", "unknown")
    except ImportError:
        versions["pbvr"] = None
    return versions


def machine() -> dict:
    """A description of the machine and the software under test."""
    mem = memory_total_bytes()
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = None
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "usable_cores": usable,
        "memory_bytes": mem,
        "memory_gib": round(mem / 2**30, 1) if mem else None,
        "os": platform.platform(),
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        **package_versions(),
        "git_commit": git_commit(),
        "git_dirty": git_dirty(),
    }


def utc_now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def command() -> dict:
    """The exact command line: ``argv`` as given and as one shell-quoted string."""
    return {"argv": list(sys.argv), "line": shlex.join([sys.executable, *sys.argv]),
            "cwd": os.getcwd()}


def peak_rss_bytes() -> int:
    """Peak resident set size of this process so far (``ru_maxrss``)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(rss) if sys.platform == "darwin" else int(rss) * 1024  # Linux reports KiB


# --------------------------------------------------------------------------------------------
# Timing

@dataclass
class Timing:
    """Wall-clock seconds of each timed call (warm-up calls kept apart) and their median.
    ``result`` is the value the last call returned; it is not part of :meth:`as_dict`."""

    times: List[float]
    warmup: List[float] = field(default_factory=list)
    result: Any = field(default=None, repr=False)

    @property
    def median(self) -> float:
        return statistics.median(self.times)

    @property
    def min(self) -> float:
        return min(self.times)

    @property
    def max(self) -> float:
        return max(self.times)

    @property
    def spread(self) -> float:
        """(max - min) / median: a rough measure of the noise."""
        return (self.max - self.min) / self.median if self.median > 0 else 0.0

    def as_dict(self) -> dict:
        return {"median_s": self.median, "min_s": self.min, "max_s": self.max,
                "times_s": list(self.times), "warmup_s": list(self.warmup)}


def timed(fn: Callable[[], Any], repeats: int, warmup: int = 1) -> Timing:
    """Call ``fn`` ``warmup`` times, then ``repeats`` times; every call is timed with
    ``time.perf_counter`` and only the ``repeats`` calls count towards the median. The previous
    call's result is released before the next call, so results do not pile up in memory."""
    if repeats < 1:
        raise ValueError("repeats must be at least 1")
    warm: List[float] = []
    times: List[float] = []
    result = None
    for i in range(warmup + repeats):
        result = None
        t0 = time.perf_counter()
        result = fn()
        dt = time.perf_counter() - t0
        (warm if i < warmup else times).append(dt)
    return Timing(times, warm, result)


# --------------------------------------------------------------------------------------------
# Output

def fmt(value: Any, digits: int = 3) -> str:
    """A number with ``digits`` significant digits (integers in full), or the value as text."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return f"{value:,}"
    if isinstance(value, float):
        if value == 0 or not (abs(value) < float("inf")):
            return f"{value:g}"
        if abs(value) >= 10 ** digits:
            return f"{value:,.0f}"
        return f"{value:#.{digits}g}".rstrip(".")
    return str(value)


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]],
                   align: Optional[str] = None) -> str:
    """A padded markdown table (readable as plain text too). ``align``: one character per column,
    ``l`` or ``r``; by default the first column is left-aligned and the others right-aligned."""
    cells = [[str(h) for h in headers]] + [[c if isinstance(c, str) else fmt(c) for c in row]
                                           for row in rows]
    ncol = len(headers)
    if any(len(r) != ncol for r in cells):
        raise ValueError("every row needs one cell per header")
    align = align or ("l" + "r" * (ncol - 1))
    widths = [max(3, *(len(r[i]) for r in cells)) for i in range(ncol)]

    def line(row):
        return "| " + " | ".join(c.ljust(w) if a == "l" else c.rjust(w)
                                 for c, w, a in zip(row, widths, align)) + " |"

    rule = "|" + "|".join(("-" * (w + 1) + ":") if a == "r" else (":" + "-" * (w + 1))
                          for w, a in zip(widths, align)) + "|"
    return "\n".join([line(cells[0]), rule] + [line(r) for r in cells[1:]])


def machine_markdown(info: dict) -> str:
    """Bullet lines describing the machine (as returned by :func:`machine`)."""
    cores = f"{info['cores']}"
    if info.get("usable_cores") not in (None, info["cores"]):
        cores += f" ({info['usable_cores']} usable)"
    dirty = {True: ", dirty tree", False: "", None: ""}[info.get("git_dirty")]
    return "\n".join([
        f"- CPU: {info['cpu']}, {cores} cores, {fmt(info.get('memory_gib'))} GiB memory",
        f"- OS: {info['os']}",
        f"- {info['python']}, numpy {info.get('numpy')}, pbvr {info.get('pbvr')}",
        f"- commit: {info['git_commit']}{dirty}",
    ])


def evaluate_targets(targets: dict, got: dict) -> dict:
    """``{key: {direction, target, what, measured, ratio, met}}`` for ``targets`` (key ->
    (direction "<=" or ">=", value, what)) and the measured ``got`` (a missing key or None: not
    measured, ``ratio`` and ``met`` None); ``ratio`` is the measured value over the target, or
    the target over it for "<=" (at least 1: met)."""
    out = {}
    for k, (d, v, w) in targets.items():
        m = got.get(k)
        ratio = None if m is None or (d == "<=" and m == 0) else (v / m if d == "<=" else m / v)
        out[k] = {"direction": d, "target": v, "what": w, "measured": m, "ratio": ratio,
                  "met": None if m is None else (m <= v if d == "<=" else m >= v)}
    return out


def write_results(name: str, data: dict, markdown: str) -> tuple:
    """Write ``bench/results/NAME.json`` and ``NAME.md``; return their paths."""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    json_path = RESULTS_DIR / f"{name}.json"
    md_path = RESULTS_DIR / f"{name}.md"
    json_path.write_text(json.dumps(data, indent=2, default=_json_default) + "\n")
    md_path.write_text(markdown.rstrip("\n") + "\n")
    return json_path, md_path


def relative(path) -> str:
    """``path`` relative to the working directory where it lies below it, else as given."""
    try:
        return str(Path(path).relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def _json_default(obj):
    try:
        import numpy as np
        if isinstance(obj, np.generic):
            return obj.item()
        if isinstance(obj, np.ndarray):
            return obj.tolist()
    except ImportError:
        pass
    if isinstance(obj, (tuple, set)):
        return list(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def vtk_version(python: str) -> Optional[str]:
    """The VTK version importable by the interpreter ``python`` (the benchmarks run VTK in a
    separate environment; it is not a pbvr dependency), or None."""
    try:
        p = subprocess.run([python, "-c", "import vtk; print(vtk.vtkVersion.GetVTKVersion())"],
                           capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.SubprocessError):
        return None
    return p.stdout.strip() if p.returncode == 0 else None


def import_pbvr(name: str):
    """``import pbvr`` (with ``pbvr.api``), or exit with one line saying how to build it."""
    try:
        import pbvr
        import pbvr.api  # noqa: F401
    except ImportError as e:
        raise SystemExit(f"{name}: cannot import pbvr ({e}); run `make build` and use "
                         f".venv/bin/python") from None
    return pbvr
