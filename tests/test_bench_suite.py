"""bench/run.py and bench/index.py: every benchmark script is a suite of `make bench`, suites
whose inputs are absent are skipped with their reason, and the index reports each suite's
targets with the right verdicts. Nothing here times anything."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"
sys.path.insert(0, str(BENCH))

import common  # noqa: E402
import index  # noqa: E402
import run  # noqa: E402

#: The modules of bench/ that are not benchmarks.
NOT_SUITES = {"common.py", "vtk_scene.py", "run.py", "index.py"}


def test_every_script_is_a_suite():
    scripts = {p.name for p in BENCH.glob("*.py")} - NOT_SUITES
    listed = {s.script for s in run.SUITES}
    optional = {s.script for s in run.SUITES if s.optional}
    assert scripts - listed == set(), "a benchmark missing from bench/run.py's SUITES"
    assert listed - scripts <= optional, "a suite whose script is gone"
    assert len({s.name for s in run.SUITES}) == len(run.SUITES)


def _machine():
    return {"cpu": "Test CPU", "cores": 2, "usable_cores": 2, "memory_gib": 4.0,
            "git_commit": "abc1234"}


def test_index_reports_targets_and_leaves_out_other_files(tmp_path, monkeypatch):
    monkeypatch.setattr(common, "RESULTS_DIR", tmp_path)
    targets = common.evaluate_targets(
        {"rate": (">=", 10.0, "rate | per second"), "time": ("<=", 1.0, "time, s"),
         "absent": (">=", 1.0, "not measured here")},
        {"rate": 12.5, "time": 2.0})
    common.write_results("alpha", {"date": "2026-01-02T03:04:05Z", "machine": _machine(),
                                   "command": {"argv": ["bench/speed.py", "--quick"]},
                                   "targets": targets, "wall_s": 3.5}, "# alpha\n")
    (tmp_path / "beta").mkdir()  # a suite with a folder of its own (as fidelity)
    common.write_results("beta/beta", {"date": "2026-01-01T00:00:00Z", "machine": _machine(),
                                       "command": {"argv": ["bench/beta.py"]}}, "# beta\n")
    (tmp_path / "stats.json").write_text(json.dumps({"particles": 5}))  # a render's --stats
    (tmp_path / "broken.json").write_text("{")
    text = index.write_index(tmp_path).read_text()
    assert "(2 suites)" in text
    assert "[alpha](alpha.md)" in text and "[beta](beta/beta.md)" in text
    assert "stats" not in text and "broken" not in text
    assert "1 of 3 met" in text
    rows = {line[2:6]: [c.strip() for c in line.replace("\\|", "/").split("|")[1:-1]]
            for line in text.splitlines() if line[2:6] in ("rate", "time", "not ")}
    assert rows["rate"] == ["rate / per second", "12.5", ">= 10.0", "1.25", "met"]
    assert rows["time"] == ["time, s", "2.00", "<= 1.00", "0.500", "**missed**"]
    assert rows["not "] == ["not measured here", "-", ">= 1.00", "-", "not measured"]
    assert "rate \\| per second" in text  # the cell's | does not split the table
    assert "(bench/speed.py is now bench/paper_tables.py)" in text


def test_verdicts_and_ratios():
    rows = index.target_rows({"targets": common.evaluate_targets(
        {"a": (">=", 4.0, "a"), "b": ("<=", 4.0, "b")}, {"a": 2.0, "b": 2.0})})
    assert [(r[0], r[3], r[4]) for r in rows] == [("a", "0.500", "**missed**"),
                                                   ("b", "2.00", "met")]
    assert index.ratio_of("<=", 3.0, 0) is None


def test_run_skips_suites_whose_inputs_are_absent(tmp_path):
    suites = ["front_ends", "distributed-post39m"]
    simd_absent = not (BENCH / "simd.py").exists()
    if simd_absent:
        suites.append("simd")
    assert run.main(["--quick", "--suites", ",".join(suites), "--results", str(tmp_path)]) == 0
    record = {r["suite"]: r["status"] for r in json.loads((tmp_path / "run.json").read_text())
              ["suites"]}
    assert record["front_ends"].startswith("skipped: no other checkout")
    assert record["distributed-post39m"] == "skipped: full runs only"
    if simd_absent:
        assert record["simd"] == "skipped: bench/simd.py is not in this tree"
    assert "skipped: full runs only" in (tmp_path / "README.md").read_text()


def test_suite_arguments():
    by = {s.name: s for s in run.SUITES}
    ctx = {"large": Path("/data/large"), "vtk_python": None, "other": "/src/old"}
    assert run.suite_args(by["paper_tables"], False, ctx) == ["--no-vtk", "--vtk-timeout", "600"]
    assert run.suite_args(by["frame_costs"], False, dict(ctx, vtk_python="/v/python")) == \
        ["--vtk-python", "/v/python"]
    assert run.suite_args(by["large"], True, ctx) == ["--data", "/data/large"]
    assert run.suite_args(by["front_ends"], False, ctx) == ["--other", "/src/old"]
    assert run.missing("large:oral", ctx).startswith("no /data/large/oral.pvtu")


def test_unknown_suite_is_refused(capsys):
    with pytest.raises(SystemExit) as e:
        run.main(["--suites", "nonesuch", "--list"])
    assert e.value.code == 2
    assert "unknown suite 'nonesuch'" in capsys.readouterr().err


@pytest.mark.parametrize("script", sorted({s.script for s in run.SUITES}))
def test_every_suite_answers_help(script):
    if not (BENCH / script).exists():
        pytest.skip(f"bench/{script} is not in this tree")
    p = subprocess.run([sys.executable, str(BENCH / script), "--help"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("usage:")
