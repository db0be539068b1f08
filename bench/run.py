"""Every benchmark suite in one command (``make bench``), then the index of their results.

Each suite is one script of bench/ run in its own process with this interpreter; it writes
``SUITE.json`` and ``SUITE.md`` through ``common.write_results``. Then bench/index.py writes the
folder's ``README.md``, and ``run.json`` records which suites ran, failed or were skipped and why
(a suite whose inputs are absent is skipped, not failed: VTK, ``mpiexec``, Chromium, the
shared datasets, the paper-scale meshes of tools/make_large.py, another checkout to compare).

    python bench/run.py                      # every suite at full size (about 45 minutes: bench/README.md)
    python bench/run.py --quick              # small cases; results in bench/results/quick/
    python bench/run.py --suites foundation,cells --quick
    python bench/run.py --list               # the suites, what each needs, and their commands

``--quick`` gives each suite its small case (its own ``--quick`` or fewer repeats and sizes),
makes the paper-scale meshes at ``--scale 0.002`` in the results folder for the suites that read
them, and writes to ``bench/results/quick/`` unless ``--results`` says otherwise, so that a
quick run never replaces the full runs' results. Its figures only show that the suites run.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Tuple

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402
import index  # noqa: E402

#: The paper-scale meshes (tools/make_large.py): mesh -> (file a suite reads, make_large's flags).
LARGE_MESHES = {"oral": ("oral.pvtu", ("--single",)), "pump": ("pump.pvtu", ()),
                "post": ("post.pvtu", ())}
#: The scale of the quick runs' meshes (a few seconds each; tests/test_make_large.py's).
QUICK_SCALE = 0.002


@dataclass(frozen=True)
class Suite:
    """One benchmark: ``script`` run with ``args`` (full) or ``quick`` (None: full runs only).
    Arguments may name ``{large}`` (the paper-scale meshes' folder), ``{vtk_python}`` and
    ``{other}``; ``needs`` are the inputs checked before it runs (:func:`missing`)."""

    name: str
    script: str
    what: str
    args: Tuple[str, ...] = ()
    quick: Optional[Tuple[str, ...]] = ()
    needs: Tuple[str, ...] = ()
    quick_needs: Tuple[str, ...] = ()  # needed by the quick case besides ``needs``
    time: str = ""
    optional: bool = False  # a script that may be absent from this tree (skipped, not failed)


SUITES = (
    Suite("foundation", "foundation.py", "sampling and rendering rates, 1 and 2 threads, bytes "
          "per particle, peak RSS (the built-in Blunt Fin, 512 x 512, L_R = 144)",
          quick=("--quick",), time="10 s"),
    Suite("cells", "cells.py", "sampling rate per cell type and sampler (box meshes of every "
          "type, the Blunt Fin, the quadratic cylinder and its linear twin)",
          quick=("--quick",), time="15 s"),
    Suite("fidelity", "fidelity.py", "the paper's Fig. 6, 7 and 9: error to the reference and "
          "fluctuation against L_R, per sampler (Blunt Fin, LOx post)",
          quick=("--quick",), needs=("post",), time="2 min"),
    Suite("vtk_crosscheck", "vtk_crosscheck.py", "the reference renderer against VTK's ray cast "
          "and projected tetrahedra (Blunt Fin)", args=("--vtk-python", "{vtk_python}"),
          quick=("--vtk-python", "{vtk_python}", "--size", "96x96", "--repetitions", "16"),
          needs=("vtk",), time="15 s"),
    Suite("paper_tables", "paper_tables.py", "the paper's Tables 1, 2 and 5; frame cost against "
          "mesh size (the post refined to 4.9 M and 39.4 M tets) beside VTK's mappers; error "
          "beside VTK's", args=("{vtk}", "--vtk-timeout", "600"), quick=("--quick", "--no-vtk"),
          needs=("post",),
          time="20 min (quick 1 min)"),
    Suite("frame_costs", "frame_costs.py", "warm frames against the streaming-copy limit, "
          "one-shot `pbvr render` stage by stage, 2-member frames, the 1080p set, the exact "
          "sampler against Metropolis, the post's frame against VTK's fastest mapper",
          args=("{vtk}",), quick=("--repeats", "1", "--inner", "1", "--no-vtk"),
          needs=("post",), time="2 min"),
    Suite("paper_samplers", "paper_samplers.py", "the three samplers on the dense case (Blunt "
          "Fin tets, opacity 0:0,1:0.25, 10.3 M particles)",
          quick=("--repeats", "1", "--inner", "1"), time="1 min"),
    Suite("paper_samplers_vtk", "paper_samplers.py", "the same on VTK's 5-tetrahedron split of "
          "the grid", args=("--mesh", "vtk"),
          quick=("--mesh", "vtk", "--repeats", "1", "--inner", "1"), needs=("vtk-here",),
          time="1 min"),
    Suite("streaming", "streaming.py", "progressive rendering of the post (first image, 2 "
          "members, full image) against one-shot; noise tracking",
          quick=("--repeats", "1"), needs=("post",), time="1 min"),
    Suite("reuse", "reuse.py", "the interval index (narrow against full opacity, the post and "
          "its 39 M-tet refinement) and transfer-function edits against resampling",
          quick=("--repeats", "1", "--large", "skip", "--reference-members", "32"),
          needs=("post",), time="2 min (more where the 39 M-tet mesh is refined in memory)"),
    Suite("surfaces", "surfaces.py", "a frame with the mesh's boundary against the volume alone; "
          "the Fig. 8 kind of images", quick=("--repeats", "1", "--no-images"), time="1 min"),
    Suite("viewer", "viewer.py", "`pbvr view` in headless Chromium: first frame, drag fps, "
          "release to full, opacity edits (Blunt Fin, post)", needs=("chromium", "post"),
          time="30 s"),
    Suite("distributed", "distributed.py", "`mpiexec`: 1 against 2 ranks, members against "
          "gather, bytes moved, peak RSS per rank; a model of 2..1024 ranks (the post)",
          quick=("--input", "{large}/post.pvtu"), needs=("mpiexec", "post"),
          quick_needs=("large:post",), time="1 min"),
    Suite("distributed-post39m", "distributed.py", "the same on the post refined to 39.4 M "
          "tets in 32 pieces", args=("--input", "{large}/post.pvtu", "--name",
                                     "distributed-post39m"),
          quick=None, needs=("mpiexec", "large:post"), time="3 min"),
    Suite("large", "large.py", "the paper's scale: Oral (71.5 M hexahedra, 16 pieces and one "
          ".vtu) and Pump (26.3 M quadratic tets) read, sampled, drawn; peak RSS",
          args=("--data", "{large}"), quick=("--data", "{large}"),
          needs=("large:oral", "large:pump"), time="5 min"),
    Suite("pieces", "pieces.py", "reading and sampling Oral pieces with and without reusing "
          "freed memory", args=("--data", "{large}"), quick=("--data", "{large}"),
          needs=("large:oral",), time="2 min"),
    Suite("front_ends", "front_ends.py", "the front ends' own cost: one-shot runs under this "
          "tree and another checkout over the same core", args=("--other", "{other}"),
          quick=("--other", "{other}", "--repeats", "1", "--cases", "default"),
          needs=("other",), time="2 min"),
    Suite("vtk_read", "vtk_read.py", "reading through VTK in a child process (pbvr.io.isolated) "
          "against in this process, an EnSight case of N^3 hexahedra",
          quick=("--n", "30", "--repeats", "1"), needs=("vtk-here",), time="20 s"),
    Suite("simd", "simd.py", "the SIMD kernels (bench/simd.py: its --help)", time="-",
          optional=True),
)


def vtk_python(given: Optional[str]) -> Optional[str]:
    """An interpreter with ``vtk``: ``given``, else this one if it has it, else none."""
    if given:
        return given
    return sys.executable if importlib.util.find_spec("vtk") else None


def find_mpiexec() -> Optional[str]:
    return shutil.which("mpiexec", path=str(Path(sys.executable).parent)) or shutil.which("mpiexec")


def missing(need: str, ctx: dict) -> Optional[str]:
    """Why the input ``need`` is absent, or None where it is there."""
    if need == "post":
        return None if Path(common.POST_GRID).exists() else f"no {common.POST_GRID} ($PBVR_DATA)"
    if need == "vtk":
        return None if ctx["vtk_python"] else "no VTK (--vtk-python or `pip install vtk`)"
    if need == "vtk-here":
        return None if importlib.util.find_spec("vtk") else "no vtk in this interpreter"
    if need == "mpiexec":
        return None if find_mpiexec() else "no mpiexec (pip install mpi4py mpich)"
    if need == "chromium":
        if not (shutil.which("chromium") or shutil.which("chromium-browser")):
            return "no Chromium (apt-get install chromium)"
        return None if importlib.util.find_spec("playwright") else "no playwright"
    if need == "other":
        return None if ctx["other"] else "no other checkout to compare with (--other, OTHER=)"
    if need.startswith("large:"):
        f = ctx["large"] / LARGE_MESHES[need[6:]][0]
        return None if f.exists() else f"no {f} (tools/make_large.py {need[6:]} {ctx['large']})"
    raise ValueError(f"unknown need {need!r}")


def suite_args(suite: Suite, quick: bool, ctx: dict) -> list:
    args = list(suite.quick if quick else suite.args)
    if suite.optional and quick and (common.BENCH_DIR / suite.script).exists() \
            and "--quick" in help_text(suite):
        args.append("--quick")
    vtk = (["--vtk-python", ctx["vtk_python"]] if ctx["vtk_python"] else ["--no-vtk"])
    out = []
    for a in args:
        if a == "{vtk}":
            out += vtk
        else:
            out.append(a.format(large=ctx["large"], vtk_python=ctx["vtk_python"],
                                other=ctx["other"]))
    return out


def help_text(suite: Suite) -> str:
    p = subprocess.run([sys.executable, f"bench/{suite.script}", "--help"], cwd=common.REPO,
                       capture_output=True, text=True, timeout=120)
    return p.stdout


def make_quick_meshes(folder: Path, wanted, env: dict) -> None:
    """The paper-scale meshes at :data:`QUICK_SCALE` in ``folder`` (kept for the next run)."""
    for mesh in wanted:
        name, flags = LARGE_MESHES[mesh]
        if (folder / name).exists():
            continue
        cmd = [sys.executable, "tools/make_large.py", mesh, str(folder),
               "--scale", str(QUICK_SCALE), *flags]
        print(f"run: {shlex.join(cmd)}", flush=True)
        subprocess.run(cmd, check=True, env=env, cwd=common.REPO)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="suites: " + ", ".join(s.name for s in SUITES))
    ap.add_argument("--quick", action="store_true",
                    help="small cases; results in bench/results/quick/ unless --results")
    ap.add_argument("--suites", help="comma-separated suites to run (default: all)")
    ap.add_argument("--skip", default="", help="comma-separated suites to leave out")
    ap.add_argument("--results", type=Path, help="the results folder (default bench/results, "
                    "or bench/results/quick with --quick)")
    ap.add_argument("--large", type=Path, help="the paper-scale meshes of tools/make_large.py "
                    f"(default $PBVR_LARGE_DATA or {common.LARGE_DATA}; with --quick, small "
                    "ones made in the results folder)")
    ap.add_argument("--vtk-python", help="an interpreter with vtk (default: this one if it "
                    "has it)")
    ap.add_argument("--other", help="another checkout of pbvr for front_ends")
    ap.add_argument("--list", action="store_true", help="list the suites and exit")
    args = ap.parse_args(argv)

    names = [s.name for s in SUITES]
    chosen = args.suites.split(",") if args.suites else names
    unknown = [n for n in chosen + [n for n in args.skip.split(",") if n] if n not in names]
    if unknown:
        ap.error(f"unknown suite {unknown[0]!r} (suites: {', '.join(names)})")
    suites = [s for s in SUITES if s.name in chosen and s.name not in args.skip.split(",")]

    results = args.results or (common.RESULTS_DIR / "quick" if args.quick else common.RESULTS_DIR)
    large = args.large or (results / "large-data" if args.quick else common.LARGE_DATA)
    ctx = {"large": large, "vtk_python": vtk_python(args.vtk_python), "other": args.other}
    env = dict(os.environ, PBVR_BENCH_RESULTS=str(results))

    if args.list:
        for s in suites:
            if args.quick and s.quick is None:
                cmd = "(full runs only)"
            elif s.optional and not (common.BENCH_DIR / s.script).exists():
                cmd = f"(bench/{s.script} is not in this tree)"
            else:
                cmd = shlex.join([f"bench/{s.script}", *suite_args(s, args.quick, ctx)])
            needs = s.needs + (s.quick_needs if args.quick else ())
            absent = [r for r in (missing(n, ctx) for n in needs) if r]
            print(f"{s.name}: {s.what}\n    {cmd}\n    time: {s.time}; needs: "
                  f"{', '.join(needs) or 'nothing'}" + (f" (absent: {'; '.join(absent)})"
                                                       if absent else ""))
        return 0

    results.mkdir(parents=True, exist_ok=True)
    if args.quick and not args.large:
        wanted = sorted({n[6:] for s in suites if s.quick is not None
                         for n in s.needs + s.quick_needs if n.startswith("large:")})
        if wanted and missing("post", ctx) is None:
            large.mkdir(parents=True, exist_ok=True)
            make_quick_meshes(large, wanted, env)

    record = []
    for s in suites:
        script = common.BENCH_DIR / s.script
        reason = None
        if s.optional and not script.exists():
            reason = f"bench/{s.script} is not in this tree"
        elif args.quick and s.quick is None:
            reason = "full runs only"
        else:
            needs = s.needs + (s.quick_needs if args.quick else ())
            reason = next((r for r in (missing(n, ctx) for n in needs) if r), None)
        if reason:
            print(f"bench: {s.name}: skipped ({reason})", flush=True)
            record.append({"suite": s.name, "status": f"skipped: {reason}"})
            continue
        cmd = [sys.executable, f"bench/{s.script}", *suite_args(s, args.quick, ctx)]
        print(f"bench: {s.name}: {shlex.join(cmd)}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.run(cmd, env=env, cwd=common.REPO).returncode
        seconds = round(time.perf_counter() - t0, 1)
        status = "ran" if rc == 0 else f"failed (exit status {rc})"
        print(f"bench: {s.name}: {status} in {seconds} s", flush=True)
        record.append({"suite": s.name, "status": status, "seconds": seconds})

    run = {"date": common.utc_now(), "command": shlex.join(["python", *sys.argv]),
           "quick": args.quick, "machine": common.machine(), "suites": record}
    (results / "run.json").write_text(json.dumps(run, indent=2) + "\n")
    print(f"bench: index in {common.relative(index.write_index(results))}")
    failed = [r["suite"] for r in record if r["status"].startswith("failed")]
    if failed:
        print(f"bench: failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
