"""Warm sampling rates of the three samplers on the dense case of the speed issue: the NASA
Blunt Fin split into 224,874 tetrahedra, field density, opacity ``0:0,1:0.25``, L_R = 144
(about 10.3 M particles), 2 threads.

Each configuration runs in a fresh process (``--before DIR`` adds the same runs of another
build: a ``python`` directory holding ``pbvr`` with its built ``_core``), interleaved; each
process samples once to warm up and then ``--inner`` times; medians.

    .venv/bin/python bench/paper_samplers.py --before /tmp/pbvr-old/python
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

NAME = "paper_samplers"
SAMPLERS = ("poisson", "metropolis", "uniform")
OPACITY = "0:0,1:0.25"
REPETITIONS = 144

CHILD = r"""
import json, statistics, sys, time, warnings
sys.path.insert(0, sys.argv[1])
import pbvr
warnings.simplefilter("ignore")
mesh = pbvr.sample_mesh(tetrahedra=True)
tf = pbvr.TransferFunction("viridis", sys.argv[2])
out = {}
for sampler in sys.argv[5].split(","):
    pbvr.sample(mesh, "density", tf, repetitions=int(sys.argv[3]), sampler=sampler, threads=2)
    ts = []
    for _ in range(int(sys.argv[4])):
        t = time.perf_counter()
        p = pbvr.sample(mesh, "density", tf, repetitions=int(sys.argv[3]), sampler=sampler, threads=2)
        ts.append(time.perf_counter() - t)
    out[sampler] = {"particles": len(p), "seconds": ts}
print(json.dumps(out))
"""


def run(python_dir: str, inner: int) -> dict:
    proc = subprocess.run([sys.executable, "-c", CHILD, python_dir, OPACITY, str(REPETITIONS),
                           str(inner), ",".join(SAMPLERS)], capture_output=True, text=True,
                          timeout=1200, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", metavar="DIR", help="the python directory of another build")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--inner", type=int, default=5)
    args = ap.parse_args(argv)
    here = str(Path(__file__).resolve().parents[1] / "python")
    builds = {"after": here} if not args.before else {"before": args.before, "after": here}
    runs = {b: {s: [] for s in SAMPLERS} for b in builds}
    particles = {}
    for _ in range(args.repeats):
        for build, path in builds.items():
            for s, r in run(path, args.inner).items():
                runs[build][s] += r["seconds"]
                particles[(build, s)] = r["particles"]
    data = {"benchmark": NAME, "date": common.utc_now(), "machine": common.machine(),
            "command": common.command(), "opacity": OPACITY, "repetitions": REPETITIONS,
            "repeats": args.repeats, "inner": args.inner, "builds": builds, "runs": {}}
    for build in builds:
        for s in SAMPLERS:
            med = statistics.median(runs[build][s])
            data["runs"][f"{build}/{s}"] = {"particles": particles[(build, s)], "median_s": med,
                                             "rate_m_per_s": particles[(build, s)] / med / 1e6,
                                             "seconds": runs[build][s]}
    md = markdown(data)
    common.write_results(NAME, data, md)
    print(md)
    return 0


def markdown(d) -> str:
    f = common.fmt
    lines = [f"# Samplers on the dense case ({d['date']})", "", common.machine_markdown(d["machine"]), "",
             f"Command: `{d['command']['line']}`; Blunt Fin as 224,874 tetrahedra, density, opacity "
             f"`{d['opacity']}`, L_R = {d['repetitions']}, 2 threads; {d['repeats']} fresh processes per "
             f"build, interleaved, {d['inner']} warm samplings each; medians.", ""]
    rows = []
    for key, r in d["runs"].items():
        build, sampler = key.split("/")
        rows.append([build, sampler, f(r["particles"]), f(r["median_s"]), f(r["rate_m_per_s"])])
    lines += [common.markdown_table(["build", "sampler", "particles", "median s", "M particles/s"], rows), ""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
