"""The cost of reading files through VTK in a child process (pbvr.io.isolated: a reader that
crashes or loops on a damaged file costs one line, not the process) against reading in this
process (``PBVR_READ_IN_PROCESS=1``), on an EnSight Gold case (C binary) of an N^3 grid of
hexahedra with a per-node and a per-element scalar, written by VTK's vtkEnSightWriter.
Interleaved runs, medians; the ratio is the overhead of the fork and of the result's
transfer (pickled through a pipe).

    .venv/bin/python bench/vtk_read.py              # writes bench/results/vtk_read.{json,md}
    .venv/bin/python bench/vtk_read.py --n 40 --repeats 3
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

NAME = "vtk_read"


def write_case(folder: Path, n: int) -> Path:
    import vtk
    from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray

    from pbvr.io.structured import structured_hexahedra

    g = np.arange(n + 1, dtype=float)
    z, y, x = np.meshgrid(g, g, g, indexing="ij")
    hexes = structured_hexahedra(n + 1, n + 1, n + 1).astype(np.int64)
    ug = vtk.vtkUnstructuredGrid()
    points = vtk.vtkPoints()
    points.SetData(numpy_to_vtk(np.column_stack([x.ravel(), y.ravel(), z.ravel()]), deep=True))
    ug.SetPoints(points)
    cells = vtk.vtkCellArray()
    cells.SetData(numpy_to_vtkIdTypeArray(np.arange(0, hexes.size + 1, 8), deep=True),
                  numpy_to_vtkIdTypeArray(hexes.ravel(), deep=True))
    ug.SetCells(vtk.VTK_HEXAHEDRON, cells)
    x = numpy_to_vtk(np.arange(ug.GetNumberOfPoints(), dtype=np.float32) % 97, deep=True)
    x.SetName("p")
    ug.GetPointData().AddArray(x)
    c = numpy_to_vtk(np.arange(ug.GetNumberOfCells(), dtype=np.float32) % 13, deep=True)
    c.SetName("rho")
    ug.GetCellData().AddArray(c)
    ids = vtk.vtkIntArray()
    ids.SetName("BlockId")
    ids.SetNumberOfTuples(ug.GetNumberOfCells())
    ids.Fill(1)
    ug.GetCellData().AddArray(ids)  # (the part each cell goes to)
    w = vtk.vtkEnSightWriter()
    w.SetPath(str(folder))
    w.SetBaseName("grid")
    w.SetInputData(ug)
    w.Write()
    w.WriteCaseFile(1)
    (case,) = folder.glob("*.case")
    return case


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=80, help="cells per edge (default 80: 512,000)")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    import pbvr

    with tempfile.TemporaryDirectory() as tmp:
        case = write_case(Path(tmp), args.n)
        size = sum(p.stat().st_size for p in Path(tmp).iterdir())

        def read():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return pbvr.io.read(case)

        runs = {"child process": [], "this process": []}
        cells = None
        for k in range(args.repeats + 1):  # the first round is a warm-up
            for mode in runs:
                if mode == "this process":
                    os.environ["PBVR_READ_IN_PROCESS"] = "1"
                else:
                    os.environ.pop("PBVR_READ_IN_PROCESS", None)
                t0 = time.perf_counter()
                mesh = read()
                dt = time.perf_counter() - t0
                cells = mesh.n_cells
                del mesh
                if k:
                    runs[mode].append(dt)
        os.environ.pop("PBVR_READ_IN_PROCESS", None)
    medians = {m: float(np.median(t)) for m, t in runs.items()}
    ratio = medians["child process"] / medians["this process"]
    info = common.machine()
    data = {"machine": info, "date": common.utc_now(), "command": common.command(),
            "load_average": os.getloadavg(), "cells": cells, "case_bytes": size,
            "runs_s": runs, "median_s": medians, "ratio_child_to_this": ratio}
    rows = [[m, common.fmt(medians[m]), common.fmt(min(runs[m])), common.fmt(max(runs[m]))]
            for m in runs]
    md = (f"## Reading through VTK in a child process\n\n{common.machine_markdown(info)}\n"
          f"Date {data['date']}; command `{data['command']['line']}`; load average "
          f"{', '.join(f'{v:.2f}' for v in data['load_average'])}.\n\n"
          f"EnSight Gold (C binary) case of {cells:,} hexahedra, a per-node and a per-element "
          f"scalar ({size / 1e6:.1f} MB), read by `pbvr.io.read`; {args.repeats} interleaved "
          f"runs after a warm-up.\n\n"
          + common.markdown_table(["read", "median s", "min s", "max s"], rows)
          + f"\nChild process / this process: {ratio:.2f}.\n")
    json_path, md_path = common.write_results(NAME, data, md)
    print(md)
    print(f"wrote {common.relative(json_path)} and {common.relative(md_path)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
