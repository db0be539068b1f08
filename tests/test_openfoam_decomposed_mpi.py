"""`mpiexec -n N pbvr render` of a decomposed OpenFOAM case: each rank reads its block of
processor directories (pbvr.io.pieces.read_piece_block); the image is the single-process image
of the undecomposed case."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mpi4py", reason="mpi4py is missing (pip install 'pbvr[mpi]')")
BIN = Path(sys.executable).parent
MPIEXEC = shutil.which("mpiexec", path=str(BIN)) or shutil.which("mpiexec")
if MPIEXEC is None:
    pytest.skip("no mpiexec (pip install mpich)", allow_module_level=True)
PBVR = str(BIN / "pbvr")
FAST = ["--size", "64x48", "--repetitions", "6", "--seed", "3", "-q", "--force"]


def render(tmp_path, name, ranks, spec):
    out = tmp_path / f"{name}.npy"
    argv = ([MPIEXEC, "-n", str(ranks)] if ranks else []) + \
        [PBVR, "render", str(spec), *FAST, "-o", str(out)]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return np.load(out)


def test_ranks_reading_processor_blocks_give_the_whole_image(tmp_path):
    from test_openfoam import block_cells, poly_mesh
    from test_openfoam_decomposed import decompose, write_poly

    points, cells = block_cells()
    n = len(cells)
    faces, owner, neighbour, patches = poly_mesh(points, cells)
    write_poly(tmp_path / "whole", points, faces, owner, neighbour, patches, 0, n, n)
    dec = tmp_path / "dec"
    for k, (a, b) in enumerate([(0, 9), (9, 15), (15, 24), (24, n)]):
        write_poly(dec / f"processor{k}", points,
                   *decompose(faces, owner, neighbour, patches, a, b), a, b - a, n)
    serial = render(tmp_path, "serial", 0, tmp_path / "whole")
    assert (serial.max(axis=2) > 0.05).mean() > 0.05
    np.testing.assert_array_equal(render(tmp_path, "dec", 0, dec), serial)
    for ranks in (2, 3):
        np.testing.assert_array_equal(render(tmp_path, f"n{ranks}", ranks, dec), serial,
                                      err_msg=f"{ranks} ranks")
