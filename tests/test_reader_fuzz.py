"""The fuzz test of tests/test_readers.py (seeded byte flips, truncations and duplicated
chunks) over the readers of Exodus II (netCDF classic, 64-bit offset, netCDF-4), .pvd and .vtm
collections, CGNS (HDF5, with rind planes too), XDMF (its XML and HDF5 files), EnSight Gold
and Fluent CFF cases through VTK, and OpenFOAM cases (each of their files mutated in turn,
ASCII, binary and gzip-compressed): every mutated input gives a mesh or a one-line pbvr error
naming the file, within 20 s."""

from __future__ import annotations

import shutil
import warnings

import pytest

import pbvr
from test_readers import assert_clean, mutations

N = 30  # mutations per file


def fuzz(target, data, seed, read=None):
    outcomes = {"mesh": 0, "error": 0}
    for mutated in mutations(data, seed=seed, n=N):
        target.write_bytes(mutated)
        got = assert_clean(target) if read is None else read()
        outcomes["mesh" if got is not None else "error"] += 1
    target.write_bytes(data)
    assert sum(outcomes.values()) == N
    return outcomes


@pytest.mark.parametrize("fmt", ["NETCDF3_CLASSIC", "NETCDF3_64BIT_OFFSET", "NETCDF4"])
def test_fuzzed_exodus(tmp_path, fmt):
    pytest.importorskip("netCDF4")
    from test_exodus_reader import write_new_layout, write_tutorial_layout
    errors = 0
    for i, write in enumerate((write_tutorial_layout, write_new_layout)):
        src = tmp_path / f"src{i}.exo"
        write(src, fmt=fmt)
        errors += fuzz(tmp_path / f"fuzz{i}.exo", src.read_bytes(), seed=10 + i)["error"]
    assert errors > 0


def test_fuzzed_cgns(tmp_path):
    pytest.importorskip("h5py")
    from test_cgns import write_case
    errors = 0
    for i, kw in enumerate(({"steps": [0.1, 0.2]}, {"offsets": True})):
        src = tmp_path / f"src{i}.cgns"
        write_case(src, **kw)
        errors += fuzz(tmp_path / f"fuzz{i}.cgns", src.read_bytes(), seed=20 + i)["error"]
    assert errors > 0


def test_fuzzed_collections(tmp_path):
    from test_collections import make_series, write_multiblock
    (tmp_path / "s").mkdir()
    (tmp_path / "m").mkdir()
    series = make_series(tmp_path / "s")
    multi = write_multiblock(tmp_path / "m")
    errors = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i, path in enumerate((series, multi, tmp_path / "m" / "inner.vtm",
                                  tmp_path / "s" / "series_2_1.vtu")):
            top = series if path.parent == series.parent else multi
            errors += fuzz(path, path.read_bytes(), seed=30 + i,
                           read=lambda top=top: _clean_read(top))["error"]
    assert errors > 0


def _clean_read(path):
    """Like assert_clean, for an input made of several files: the one-line error names a file
    in the input's directory (the input, or the file of it that is broken)."""
    import signal

    from test_readers import Hang, _alarm
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(20)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return pbvr.read(path)
    except Hang:
        pytest.fail(f"{path}: reading hung for 20 s")
    except pbvr.PbvrError as e:
        message = str(e)
        assert isinstance(e, (pbvr.FormatError, pbvr.MeshError)), type(e)
        assert str(path.parent) in message and "\n" not in message, message
        return None
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@pytest.mark.parametrize("variant", ["ascii", "binary", "gzip"])
def test_fuzzed_openfoam(tmp_path, variant):
    from test_openfoam import write_case
    case = tmp_path / "case"
    case.mkdir()
    kw = {"ascii": {}, "binary": {"binary": True},
          "gzip": {"compress": ("points", "faces", "p")}}[variant]
    write_case(case, times=(0, 1), **kw)
    files = sorted(p for p in case.rglob("*") if p.is_file() and p.stat().st_size and
                   p.name != "controlDict")
    errors = 0
    for i, path in enumerate(files):
        errors += fuzz(path, path.read_bytes(), seed=40 + i,
                       read=lambda: _clean_read(case / "case.foam"))["error"]
    assert errors > 0
    shutil.rmtree(case)


def test_fuzzed_cgns_with_rind_planes(tmp_path):
    pytest.importorskip("h5py")
    from test_cgns_rind import write_rind_case
    src = tmp_path / "src.cgns"
    write_rind_case(src, steps=(0.0, 1.0), bases=("A", "B"))
    assert fuzz(tmp_path / "fuzz.cgns", src.read_bytes(), seed=50)["error"] > 0


def test_fuzzed_xdmf(tmp_path):
    """The XML and the HDF5 heavy data of a dolfinx-style file, each mutated in turn."""
    pytest.importorskip("h5py")
    from test_xdmf import write_dolfinx
    path = tmp_path / "solution.xdmf"
    write_dolfinx(path)
    errors = 0
    for i, part in enumerate((path, path.with_suffix(".h5"))):
        errors += fuzz(part, part.read_bytes(), seed=60 + i,
                       read=lambda: _clean_read(path))["error"]
    assert errors > 0


@pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
def test_fuzzed_ensight(tmp_path, binary, monkeypatch):
    """Each file of an EnSight Gold case (read by VTK's reader in a child process, which
    crashes on some of these and loops for ever on others: one line each; the loops are
    stopped after PBVR_READ_TIMEOUT seconds)."""
    pytest.importorskip("vtk")
    monkeypatch.setenv("PBVR_READ_TIMEOUT", "2")
    from test_ensight import write_case
    case = write_case(tmp_path / "case", binary)
    errors = 0
    for i, part in enumerate(sorted(case.parent.glob("flow.*"))):
        errors += fuzz(part, part.read_bytes(), seed=70 + i,
                       read=lambda: _clean_read(case))["error"]
    assert errors > 0


def test_fuzzed_fluent_cff(tmp_path):
    vtk = pytest.importorskip("vtk")
    pytest.importorskip("h5py")
    if not hasattr(vtk, "vtkFLUENTCFFReader"):
        pytest.skip("this VTK has no vtkFLUENTCFFReader")
    from test_fluent_cff import write_cff
    case = write_cff(tmp_path / "pipe.cas.h5")
    errors = 0
    for i, part in enumerate((case, tmp_path / "pipe.dat.h5")):
        errors += fuzz(part, part.read_bytes(), seed=80 + i,
                       read=lambda: _clean_read(case))["error"]
    assert errors > 0
