"""The index of the benchmark results: ``bench/results/README.md`` generated from the JSON files
that the suites write (``SUITE.json``, and ``SUITE/SUITE.json`` for a suite with a folder of its
own). Per suite: its date, machine, commit and command, and its headline figures: every target
the JSON holds with its measured value and verdict (``common.evaluate_targets``' output, or the
suite's own rows that carry a target), else a few figures read from the suite's results.

    python bench/index.py [DIR]        # default bench/results ($PBVR_BENCH_RESULTS)

bench/run.py writes it after its suites; a file there that is not a suite's result (no date or
no machine, such as a render's ``--stats``) is left out. ``run.json`` (bench/run.py's last run:
which suites ran, which were skipped and why) is listed at the end where present.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402
from common import fmt, markdown_table  # noqa: E402


def suite_files(results: Path) -> list:
    """The suites' JSON files under ``results``, sorted by name."""
    files = [p for p in results.glob("*.json") if p.name != "run.json"]
    files += [d / f"{d.name}.json" for d in results.iterdir()
              if d.is_dir() and (d / f"{d.name}.json").is_file()]
    return sorted(files, key=lambda p: p.stem)


def load(path: Path):
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or "date" not in data or "machine" not in data:
        return None
    return data


def machine_line(m: dict) -> str:
    cores = m.get("usable_cores") or m.get("cores")
    return f"{m.get('cpu', '?')}, {cores} cores, {fmt(m.get('memory_gib'))} GiB"


#: Scripts renamed since some of the results were written: old name -> new name.
RENAMED = {"bench/speed.py": "bench/paper_tables.py", "bench/speed2.py": "bench/frame_costs.py"}


def command_line(data: dict) -> str:
    argv = (data.get("command") or {}).get("argv") or []
    if not argv:
        return "`-`"
    now = RENAMED.get(argv[0])
    return f"`python {' '.join(argv)}`" + (f" ({argv[0]} is now {now})" if now else "")


def text(value) -> str:
    """A table cell: numbers as :func:`common.fmt` writes them, ``|`` escaped."""
    return (value if isinstance(value, str) else fmt(value)).replace("|", "\\|")


def ratio_of(direction: str, target, measured):
    """Measured over target (``>=``) or target over measured (``<=``): at least 1 is met."""
    try:
        return measured / target if direction == ">=" else target / measured
    except (TypeError, ZeroDivisionError):
        return None


def verdict(met) -> str:
    return {True: "met", False: "**missed**", None: "not measured"}[met]


def target_rows(data: dict) -> list:
    """(what, measured, direction + target, ratio, verdict) for every target in ``data``."""
    rows = []
    targets = data.get("targets")
    if isinstance(targets, dict):
        for key, t in targets.items():
            if not isinstance(t, dict) or not ("measured" in t or "met" in t):
                continue
            d = t.get("direction") or t.get("op") or ""
            ratio = t.get("ratio")
            if ratio is None:
                ratio = ratio_of(d, t.get("target"), t.get("measured"))
            rows.append((t.get("what") or key, t.get("measured"), f"{d} {fmt(t.get('target'))}",
                         ratio, verdict(t.get("met"))))
    for m in data.get("metrics") or []:  # foundation: its measured rows carry their target
        if isinstance(m, dict) and "target" in m:
            rows.append((m.get("label") or m.get("key"), m.get("value"),
                         f"{m.get('direction', '')} {fmt(m.get('target'))}", m.get("ratio"),
                         verdict(m.get("passed"))))
    for r in data.get("quadratic_vs_linear_tetra") or []:  # cells
        rows.append((f"quadratic / linear tetrahedra per particle, {r['case']}", r.get("ratio"),
                     f"<= {fmt(r.get('target'))}", ratio_of("<=", r.get("target"), r.get("ratio")),
                     verdict(r.get("passed"))))
    return [tuple(text(c) for c in row) for row in rows]


def _cells(d):
    return [(f"{r['key']} ({r['sampler']}), M particles/s", r["rate"] / 1e6)
            for r in d["results"] if r.get("sampler") == "poisson"]


def _paper_samplers(d):
    return [(f"{k}, M particles/s", r["rate_m_per_s"]) for k, r in d["runs"].items()]


def _pieces(d):
    return [(f"{k}: {s}", v) for k, r in d["median"].items() for s, v in r.items()]


def _front_ends(d):
    out = []
    for case, r in d["median"].items():
        this, other = r.get("this", {}), r.get("other", {})
        for stage, v in this.items():
            if other.get(stage):
                out.append((f"{case}: {stage}, this / other", v / other[stage]))
    return out


def _fidelity(d):
    out = []
    for name, ds in d["datasets"].items():
        for s in ("poisson", "metropolis", "uniform"):
            fit = ds["fig6"]["ensemble"].get(s, {}).get("error_fit")
            if fit:
                out.append((f"{name}: error to the reference against L_R, exponent, {s}",
                            fit["exponent"]))
        fit = ds["fig7"].get("poisson", {}).get("fit_first_from_4")
        if fit:
            out.append((f"{name}: fluctuation against L_R >= 4, exponent (-0.5 expected)",
                        fit["exponent"]))
    return out


def _vtk_crosscheck(d):
    return [(f"{pair}: PSNR, dB", e["psnr"]) for pair, e in d.get("errors", {}).items()
            if pair.startswith("reference vs")]


def _table2(d):
    return [(f"L_S = {r['level']}: sub-pixel / ensemble fps",
             f"{fmt(r['subpixel_fps'])} / {fmt(r['ensemble_fps'])}") for r in d["table2"]]


#: Figures for the suites whose JSON holds no target: file stem -> rows (what, value).
HEADLINES = {"cells": _cells, "paper_samplers": _paper_samplers,
             "paper_samplers_vtk": _paper_samplers, "pieces": _pieces,
             "front_ends": _front_ends, "fidelity": _fidelity,
             "vtk_crosscheck": _vtk_crosscheck, "paper_tables-table2": _table2}


def headline_rows(stem: str, data: dict) -> list:
    try:
        rows = HEADLINES[stem](data) if stem in HEADLINES else []
        return [tuple(text(c) for c in row) for row in rows]
    except (KeyError, TypeError, ValueError, ZeroDivisionError, AttributeError):
        return []


def wall_seconds(data: dict):
    for key in ("wall_s", "total_s", "seconds"):
        if isinstance(data.get(key), (int, float)):
            return data[key]
    return None


def index(results: Path) -> str:
    suites = [(p, d) for p in suite_files(results) if (d := load(p)) is not None]
    lines = ["# Benchmark results", "",
             f"Generated by `bench/index.py` from the JSON files of this folder ({len(suites)} "
             "suites); each suite's own table is its `.md` file. Figures of different dates or "
             "machines do not compare: compare within a run (bench/README.md).", ""]
    rows = []
    for p, d in suites:
        rel = p.relative_to(results).with_suffix(".md").as_posix()
        targets = target_rows(d)
        met = sum(r[4] == "met" for r in targets)
        rows.append((f"[{p.stem}]({rel})", d["date"], machine_line(d["machine"]),
                     d["machine"].get("git_commit", "-"),
                     f"{met} of {len(targets)} met" if targets else "-", wall_seconds(d)))
    lines += [markdown_table(["suite", "date", "machine", "commit", "targets", "wall s"], rows,
                             "llllrr"), ""]
    for p, d in suites:
        lines += [f"## {p.stem}", "", f"{d['date']}, {machine_line(d['machine'])}; "
                  f"{command_line(d)}" + (" (quick)" if d.get("quick") else ""), ""]
        targets = target_rows(d)
        if targets:
            lines += [markdown_table(["target", "measured", "target", "ratio", "verdict"],
                                     targets, "lrrrl"), ""]
        figures = headline_rows(p.stem, d)
        if figures:
            lines += [markdown_table(["figure", "value"], figures), ""]
        if not targets and not figures:
            lines += [f"No target; the figures are in `{p.relative_to(results).with_suffix('.md')}`.", ""]
    run = results / "run.json"
    if run.is_file():
        try:
            last = json.loads(run.read_text())
            lines += ["## The last `bench/run.py`", "",
                      f"{last['date']}, `{last['command']}`", "",
                      markdown_table(["suite", "status", "s"],
                                     [(s["suite"], s["status"], s.get("seconds"))
                                      for s in last["suites"]], "llr"), ""]
        except (OSError, ValueError, KeyError, TypeError):
            pass
    return "\n".join(lines)


def write_index(results: Path = common.RESULTS_DIR) -> Path:
    path = results / "README.md"
    path.write_text(index(results).rstrip("\n") + "\n")
    return path


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    results = Path(argv[0]) if argv else common.RESULTS_DIR
    if not results.is_dir():
        print(f"index: {results} is not a folder", file=sys.stderr)
        return 2
    print(f"index: wrote {common.relative(write_index(results))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
