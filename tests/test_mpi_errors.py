"""Errors under `mpiexec`: one line, printed once, naming the rank where the error arose (a
bad piece on one rank; an error every rank meets; an error of rank 0 alone while the others
wait in a collective), and a failing exit status."""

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
FAST = ["--size", "32x24", "--repetitions", "3", "-q", "--force"]


def flip_offsets(path: Path, cell: int) -> None:
    """Negate cell ``cell``'s offset in a raw-appended .vtu (``header_type="UInt64"``)."""
    data = bytearray(path.read_bytes())
    under = data.index(b"_", data.index(b"<AppendedData")) + 1
    head = bytes(data[:under]).decode()
    at = under + int(head.split('Name="offsets"')[1].split('offset="')[1].split('"')[0]) + 8
    value = np.frombuffer(bytes(data[at + 8 * cell:at + 8 * cell + 8]), "<i8")[0]
    data[at + 8 * cell:at + 8 * cell + 8] = np.int64(-value).tobytes()
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def pieces(tmp_path_factory):
    """A .pvtu of three pieces, the middle one with flipped cell offsets (each of three ranks
    holds one piece: rank 1 the bad one)."""
    import pbvr
    from pbvr.io.vtu import write_vtu

    d = tmp_path_factory.mktemp("pieces")
    mesh = pbvr.sample_mesh(tetrahedra=False)
    for k in range(3):
        write_vtu(d / f"p{k}.vtu", mesh)
    flip_offsets(d / "p1.vtu", 100)
    (d / "all.pvtu").write_text(
        '<?xml version="1.0"?>\n<VTKFile type="PUnstructuredGrid" version="0.1" '
        'byte_order="LittleEndian">\n  <PUnstructuredGrid GhostLevel="0">\n'
        + "".join(f'    <Piece Source="p{k}.vtu"/>\n' for k in range(3))
        + "  </PUnstructuredGrid>\n</VTKFile>\n")
    return d


def errors(argv, timeout=120):
    done = subprocess.run([MPIEXEC, "-n", "3", PBVR, *argv], capture_output=True, text=True,
                          timeout=timeout)
    assert done.returncode != 0, done.stderr
    # (each line of pbvr's starts a line: none is joined to another)
    assert done.stderr.count("pbvr:") == len([l for l in done.stderr.splitlines()
                                              if l.startswith("pbvr:")]), done.stderr
    return [l for l in done.stderr.splitlines() if l.startswith("pbvr: error:")]


@pytest.mark.parametrize("command", [["render", "-o", "X.png", *FAST], ["info"],
                                     ["sample", "-o", "X.pbvr", "--repetitions", "3", "-q"]])
def test_a_bad_piece_on_one_rank_is_one_line_naming_it(pieces, tmp_path, command):
    argv = [a.replace("X", str(tmp_path / "x")) for a in command]
    argv.insert(1, str(pieces / "all.pvtu"))
    lines = errors(argv)
    assert len(lines) == 1, lines
    assert lines[0].startswith("pbvr: error: rank 1: ") and str(pieces / "p1.vtu") in lines[0]
    assert "cell offsets are not non-decreasing" in lines[0]
    assert not list(tmp_path.iterdir())


def test_an_error_of_every_rank_is_one_line(tmp_path):
    lines = errors(["render", "--field", "nope", *FAST, "-o", str(tmp_path / "x.npy")])
    assert len(lines) == 1 and lines[0].startswith("pbvr: error: rank 0: ")
    assert "no field 'nope'" in lines[0]


def test_an_error_of_rank_0_alone_is_one_line(tmp_path):
    """Rank 0 checks the output of a particle file while the others wait for its word."""
    lines = errors(["sample", "-o", str(tmp_path / "x.png"), "--repetitions", "3", "-q"])
    assert len(lines) == 1 and lines[0].startswith("pbvr: error: rank 0: ")
    assert "must end in .pbvr" in lines[0]


def test_a_malformed_command_line_is_said_once():
    done = subprocess.run([MPIEXEC, "-n", "3", PBVR, "info", "--bogus"], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 2
    assert [l for l in done.stderr.splitlines() if l.startswith("pbvr:")] == \
        ["pbvr: error: unrecognized arguments: --bogus (see pbvr --help)"]
