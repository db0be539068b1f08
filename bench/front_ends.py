"""The front ends' own cost: one-shot command-line runs of the same cases under two Python trees
of pbvr (this one and another, e.g. a checkout of an older commit) over the same compiled core,
alternated, medians of the wall time and of the stages ``--stats`` reports, and their ratios.

A change of structure (one plan and one executor under every front end) must not slow a run;
this measures what the Python layers add around the core (loading, deciding the plan, stats).

    python bench/front_ends.py --other /path/to/old/checkout [--repeats 7]

The other tree's ``python/`` is put first on ``PYTHONPATH`` with this tree's compiled core
copied into it (the core must be the same: only the Python differs). Writes
``bench/results/front_ends.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

HERE = common.REPO

CASES = {
    "demo": ["render", "--tetrahedra", "--field", "density", "--azimuth", "-50", "--elevation",
             "35", "--zoom", "1.1", "--range", "0.9:3.0", "--opacity",
             "0:0,0.06:0,0.12:0.05,0.4:0.15,1:0.6", "--colormap", "turbo", "--repetitions",
             "144"],
    "default": ["render", "--size", "256x256", "--repetitions", "32"],
    "pieces": ["render", "{pieces}", "--size", "256x256", "--repetitions", "32"],
    "stream": ["render", "--tetrahedra", "--stream", "--size", "256x256", "--repetitions", "32"],
    "noise": ["render", "--tetrahedra", "--target-noise", "0.03", "--repetitions", "64",
              "--size", "256x256"],
    "info-pieces": ["info", "{pieces}"],
}


def tree_env(python_dir: Path) -> dict:
    import os

    env = dict(os.environ)
    env["PYTHONPATH"] = str(python_dir)
    env.setdefault("PBVR_NUM_THREADS", "0")
    return env


def run_case(python_dir: Path, argv: list, work: Path) -> dict:
    out, stats = work / "o.png", work / "s.json"
    cmd = [sys.executable, "-m", "pbvr.cli", *argv, "-q"]
    if argv[0] == "render":
        cmd += ["--force", "-o", str(out), "--stats", str(stats)]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=tree_env(python_dir), capture_output=True, text=True,
                          timeout=600)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)}: {done.stderr.strip()}")
    got = {"wall_seconds": wall}
    if argv[0] == "render":
        s = json.loads(stats.read_text())
        got.update({k: s[k] for k in ("sampling_seconds", "render_seconds") if k in s})
        stats.unlink()
    return got


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--other", required=True, help="a checkout of pbvr to compare with")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--cases", nargs="*", default=list(CASES))
    args = p.parse_args(argv)
    core = next((HERE / "python" / "pbvr").glob("_core*.so"))
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        other = work / "other"
        other_commit = subprocess.run(["git", "-C", str(args.other), "rev-parse", "--short",
                                       "HEAD"], capture_output=True, text=True).stdout.strip()
        shutil.copytree(Path(args.other) / "python", other,
                        ignore=shutil.ignore_patterns("__pycache__", "_core*.so"))
        shutil.copy(core, other / "pbvr" / core.name)
        trees = {"this": HERE / "python", "other": other}
        # A mesh in pieces both trees read (written by this tree).
        sys.path.insert(0, str(HERE / "tests"))
        import pbvr
        from test_pieces import split

        pieces = split(pbvr.sample_mesh(tetrahedra=True), work / "pieces")
        raw = {case: {name: [] for name in trees} for case in args.cases}
        for case in args.cases:
            argv_case = [a.replace("{pieces}", str(pieces)) for a in CASES[case]]
            for name, tree in trees.items():  # a warm-up run of each (page cache, bytecode)
                run_case(tree, argv_case, work)
            for _ in range(args.repeats):
                for name, tree in trees.items():  # alternated
                    raw[case][name].append(run_case(tree, argv_case, work))
    rows, summary = [], {}
    for case, by_tree in raw.items():
        med = {name: {k: statistics.median(r[k] for r in runs) for k in runs[0]}
               for name, runs in by_tree.items()}
        summary[case] = med
        for stage in med["this"]:
            a, b = med["this"][stage], med["other"][stage]
            rows.append([case, stage, f"{b:.3f}", f"{a:.3f}", f"{a / b:.3f}" if b else "-"])
    info = common.machine()
    label = f"commit {other_commit}" if other_commit else "another checkout"
    data = {"machine": info, "command": common.command(), "date": common.utc_now(),
            "other": label, "repeats": args.repeats, "median": summary, "raw": raw}
    md = (f"# Front ends: this tree against {label}\n\n{common.machine_markdown(info)}\n\n"
          f"Medians of {args.repeats} alternated one-shot runs each (seconds), the same "
          f"compiled core under both; ratio = this / other.\n\n" +
          common.markdown_table(["case", "stage", "other", "this", "ratio"], rows) + "\n")
    common.write_results("front_ends", data, md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
