"""Warm sampling rates of the three samplers on the dense case of the speed issue: the NASA
Blunt Fin split into 224,874 tetrahedra, field density, opacity ``0:0,1:0.25``, L_R = 144
(about 10.3 M particles), 2 threads. ``--mesh vtk`` takes instead the mesh the issue timed
KVS on: VTK's own split of the structured grid (``vtkDataSetTriangleFilter``, 5 tetrahedra a
hexahedron, 187,395 tetrahedra), read through a .vtu; its results go to
``paper_samplers_vtk.{json,md}``.

Each configuration runs in a fresh process (``--before DIR`` adds the same runs of another
build: a ``python`` directory holding ``pbvr`` with its built ``_core``), interleaved; each
process samples once to warm up and then ``--inner`` times; medians.

    .venv/bin/python bench/paper_samplers.py --before /tmp/pbvr-old/python
    .venv/bin/python bench/paper_samplers.py --mesh vtk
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
mesh = pbvr.read(sys.argv[6]) if len(sys.argv) > 6 else pbvr.sample_mesh(tetrahedra=True)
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


#: KVS's figures on VTK's split, from the issue (KVS commit 8822135, g++ -O3, OpenMP, 2
#: threads, this machine): M particles/s.
KVS = {"metropolis": 6.3, "uniform": 8.1}


def vtk_split(path: Path) -> int:
    """Write VTK's 5-tetrahedron split of the built-in Blunt Fin to ``path`` (a .vtu with the
    density field); returns its cell count."""
    import numpy as np
    import vtk
    from vtk.util.numpy_support import numpy_to_vtk

    here = Path(__file__).resolve().parents[1] / "python"
    sys.path.insert(0, str(here))
    import pbvr

    hexes = pbvr.sample_mesh(tetrahedra=False)
    ni, nj, nk = 40, 32, 32
    points = np.asarray(hexes.points, dtype=np.float64)
    if points.shape[0] != ni * nj * nk:
        raise SystemExit(f"the Blunt Fin has {points.shape[0]} points, not {ni * nj * nk}")
    grid = vtk.vtkStructuredGrid()
    grid.SetDimensions(ni, nj, nk)
    vp = vtk.vtkPoints()
    vp.SetData(numpy_to_vtk(points, deep=True))
    grid.SetPoints(vp)
    density = numpy_to_vtk(np.asarray(hexes.point_data["density"], dtype=np.float64), deep=True)
    density.SetName("density")
    grid.GetPointData().AddArray(density)
    split = vtk.vtkDataSetTriangleFilter()
    split.SetInputData(grid)
    split.Update()
    writer = vtk.vtkXMLUnstructuredGridWriter()
    writer.SetFileName(str(path))
    writer.SetInputData(split.GetOutput())
    writer.SetDataModeToAppended()
    writer.EncodeAppendedDataOff()
    writer.Write()
    return split.GetOutput().GetNumberOfCells()


def run(python_dir: str, inner: int, mesh_path: str | None = None) -> dict:
    proc = subprocess.run([sys.executable, "-c", CHILD, python_dir, OPACITY, str(REPETITIONS),
                           str(inner), ",".join(SAMPLERS), *([mesh_path] if mesh_path else [])],
                          capture_output=True, text=True, timeout=1200, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", metavar="DIR", help="the python directory of another build")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--inner", type=int, default=5)
    ap.add_argument("--mesh", choices=("pbvr", "vtk"), default="pbvr",
                    help="pbvr: the built-in 6-tetrahedron split (default); vtk: VTK's 5-tetrahedron split")
    args = ap.parse_args(argv)
    mesh_path, cells, name = None, 224_874, NAME
    if args.mesh == "vtk":
        import tempfile

        mesh_path = str(Path(tempfile.mkdtemp(prefix="pbvr-kvs-case-")) / "bluntfin-vtk5.vtu")
        cells, name = vtk_split(Path(mesh_path)), NAME + "_vtk"
    here = str(Path(__file__).resolve().parents[1] / "python")
    builds = {"after": here} if not args.before else {"before": args.before, "after": here}
    runs = {b: {s: [] for s in SAMPLERS} for b in builds}
    particles = {}
    for _ in range(args.repeats):
        for build, path in builds.items():
            for s, r in run(path, args.inner, mesh_path).items():
                runs[build][s] += r["seconds"]
                particles[(build, s)] = r["particles"]
    data = {"benchmark": NAME, "date": common.utc_now(), "machine": common.machine(),
            "command": common.command(), "mesh": args.mesh, "cells": cells, "opacity": OPACITY,
            "repetitions": REPETITIONS, "kvs": KVS if args.mesh == "vtk" else None,
            "repeats": args.repeats, "inner": args.inner, "builds": builds, "runs": {}}
    for build in builds:
        for s in SAMPLERS:
            med = statistics.median(runs[build][s])
            data["runs"][f"{build}/{s}"] = {"particles": particles[(build, s)], "median_s": med,
                                             "rate_m_per_s": particles[(build, s)] / med / 1e6,
                                             "seconds": runs[build][s]}
    md = markdown(data)
    common.write_results(name, data, md)
    print(md)
    return 0


def markdown(d) -> str:
    f = common.fmt
    lines = [f"# Samplers on the dense case ({d['date']})", "", common.machine_markdown(d["machine"]), "",
             f"Command: `{d['command']['line']}`; Blunt Fin as {f(d.get('cells', 224_874))} tetrahedra "
             f"({'VTK' if d.get('mesh') == 'vtk' else 'pbvr'}'s split), density, opacity "
             f"`{d['opacity']}`, L_R = {d['repetitions']}, 2 threads; {d['repeats']} fresh processes per "
             f"build, interleaved, {d['inner']} warm samplings each; medians.", ""]
    rows = []
    kvs = d.get("kvs") or {}
    for key, r in d["runs"].items():
        build, sampler = key.split("/")
        against = f"{r['rate_m_per_s'] / kvs[sampler]:.2f}x" if sampler in kvs else "-"
        rows.append([build, sampler, f(r["particles"]), f(r["median_s"]), f(r["rate_m_per_s"]), against])
    lines += [common.markdown_table(["build", "sampler", "particles", "median s", "M particles/s", "vs KVS"], rows), ""]
    if kvs:
        lines += [f"KVS on the same mesh and particle count (the issue's figures, measured on this machine): "
                  f"metropolis {kvs['metropolis']} M/s, uniform {kvs['uniform']} M/s; the target is 2x.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
