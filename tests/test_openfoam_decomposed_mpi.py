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


def render(tmp_path, name, ranks, spec, *extra):
    out = tmp_path / f"{name}.npy"
    argv = ([MPIEXEC, "-n", str(ranks)] if ranks else []) + \
        [PBVR, "render", str(spec), *FAST, *extra, "-o", str(out)]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return np.load(out)


def test_ranks_reading_processor_blocks_give_the_whole_image(tmp_path):
    from test_openfoam_decomposed import write_whole_and_decomposed

    dec = tmp_path / "dec"
    write_whole_and_decomposed(tmp_path / "whole", dec, [9, 15, 24])
    serial = render(tmp_path, "serial", 0, tmp_path / "whole")
    assert (serial.max(axis=2) > 0.05).mean() > 0.05
    np.testing.assert_array_equal(render(tmp_path, "dec", 0, dec), serial)
    for ranks in (2, 3):
        np.testing.assert_array_equal(render(tmp_path, f"n{ranks}", ranks, dec), serial,
                                      err_msg=f"{ranks} ranks")


def test_patches_and_the_boundary_under_mpi_give_the_whole_image(tmp_path):
    """Each rank draws its processors' shares of the patches and of the boundary, gathered to
    all: the image of the undecomposed case in one process."""
    from test_openfoam_decomposed import write_whole_and_decomposed

    dec = tmp_path / "dec"
    write_whole_and_decomposed(tmp_path / "whole", dec, [9, 15, 24])
    shown = ["--surface", "patch:walls:0.5", "--surface", "patch:inlet:0.8:red",
             "--surface", "boundary:0.2:white"]
    serial = render(tmp_path, "serial", 0, tmp_path / "whole", *shown)
    assert not np.array_equal(serial, render(tmp_path, "plain", 0, tmp_path / "whole"))
    for ranks in (2, 3):
        np.testing.assert_array_equal(render(tmp_path, f"n{ranks}", ranks, dec, *shown), serial,
                                      err_msg=f"{ranks} ranks")


def test_a_cell_zone_under_mpi_is_the_whole_cases(tmp_path):
    """--cell-zone of a decomposed case under mpiexec: each rank keeps its processors' shares
    of the zone (a rank whose processors have none of it holds nothing); the image is the
    undecomposed case's zone in one process, bit for bit. A zone no processor has is one line
    on every rank and a non-zero exit."""
    from test_openfoam_decomposed import write_whole_and_decomposed

    dec = tmp_path / "dec"
    zones = {"band": [3, 4, 5, 12, 13, 14, 16, 17, 20], "none": []}
    write_whole_and_decomposed(tmp_path / "whole", dec, [9, 15, 24], zones=zones)
    shown = ["--cell-zone", "band", "--surface", "boundary:0.3:white"]
    serial = render(tmp_path, "serial", 0, tmp_path / "whole", *shown)
    assert not np.array_equal(serial, render(tmp_path, "plain", 0, tmp_path / "whole"))
    assert (serial.max(axis=2) > 0.05).mean() > 0.02
    for ranks in (2, 3):  # on 3 ranks, the last holds processor3 alone: no cell of the zone
        np.testing.assert_array_equal(render(tmp_path, f"n{ranks}", ranks, dec, *shown), serial,
                                      err_msg=f"{ranks} ranks")
    done = subprocess.run([MPIEXEC, "-n", "2", PBVR, "render", str(dec), *FAST, "--cell-zone",
                           "nosuch", "-o", str(tmp_path / "x.png")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode != 0
    lines = [l for l in done.stderr.splitlines() if l.startswith("pbvr: error:")]
    # (mpiexec may drop a line of a rank it tears down: every line that came is the error)
    assert lines and all("no cell zone 'nosuch' in its pieces (cell zones: 'band', 'none')" in l
                         for l in lines), done.stderr


def test_time_steps_of_a_decomposed_case_under_mpi(tmp_path):
    """--time-steps of a decomposed case under mpiexec: each rank reads its processors at
    each step; the frames are the undecomposed case's in one process."""
    from PIL import Image
    from test_openfoam_decomposed import TIMES, write_whole_and_decomposed

    dec = tmp_path / "dec"
    write_whole_and_decomposed(tmp_path / "whole", dec, [9, 15, 24])
    frames = {}
    for name, ranks, spec in (("serial", 0, tmp_path / "whole"), ("n2", 2, dec), ("n3", 3, dec)):
        out = tmp_path / name
        argv = ([MPIEXEC, "-n", str(ranks)] if ranks else []) + \
            [PBVR, "render", str(spec), *FAST, "--time-steps", "all", "-o", f"{out}/"]
        done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        frames[name] = [np.asarray(Image.open(f)) for f in sorted(out.iterdir())]
    assert len(frames["serial"]) == len(TIMES) > 1
    assert not np.array_equal(frames["serial"][0], frames["serial"][-1])
    for name in ("n2", "n3"):
        for a, b in zip(frames[name], frames["serial"], strict=True):
            np.testing.assert_array_equal(a, b, err_msg=name)
