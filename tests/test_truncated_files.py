"""Files cut short are refused, in one line naming the file, by every reader that can know the
size its file must have: netCDF classic and 64-bit-offset Exodus files (from their header's
record layout: the netCDF library would read the missing bytes as zeros), netCDF-4 ones
(HDF5's own checks), VTK XML with raw appended data, legacy binary VTK, PLOT3D, ADF (its
end-of-file pointer) and .pbvr particle files. Each is cut at 40 evenly spaced points and
just short of its end; only cuts of bytes that hold nothing (a final newline, PLOT3D's
trailing zeros, the unused end of an ADF file's last block) may read, and they read the
same mesh."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

import pbvr
from pbvr.errors import FormatError, MeshError
from pbvr.io import netcdf_classic

DATA = Path("/work/shared/data")
if not DATA.exists():
    DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
ADF = Path(__file__).parent / "data" / "adf"
needs_data = pytest.mark.skipif(not (DATA / "can_crush" / "can.vtu").exists(),
                                reason="shared data sets not present")


def cuts(n: int, k: int = 40) -> list:
    return sorted(set(np.linspace(0, n - 1, k).astype(int).tolist()) | {n - 1, n - 2, n - 5, n - 9})


def read_quietly(read, path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read(path)


def assert_refused_when_cut(path: Path, read, spare: int = 1):
    """Every cut of ``path`` (rewritten in place) is a one-line FormatError/MeshError naming
    it, but for cuts that leave at least ``len - spare`` bytes (bytes holding nothing), which
    must read as the whole file does. Returns the number of cuts refused."""
    data = path.read_bytes()
    whole = read_quietly(read, path)
    refused = 0
    try:
        for cut in cuts(len(data)):
            path.write_bytes(data[:cut])
            try:
                got = read_quietly(read, path)
            except (FormatError, MeshError) as e:
                message = str(e)
                assert str(path) in message and "\n" not in message, message
                refused += 1
                continue
            assert cut >= len(data) - spare, f"{path.name} cut to {cut} of {len(data)} bytes read"
            assert_same(got, whole)
    finally:
        path.write_bytes(data)
    return refused


def assert_same(a, b):
    if isinstance(a, pbvr.Mesh):
        np.testing.assert_array_equal(a.points, b.points)
        for name in b.field_names():
            np.testing.assert_array_equal(a.scalar(name)[0], b.scalar(name)[0])
    else:
        np.testing.assert_array_equal(a.positions, b.positions)


@pytest.mark.parametrize("fmt", ["NETCDF3_CLASSIC", "NETCDF3_64BIT_OFFSET", "NETCDF4"])
@pytest.mark.parametrize("layout", ["tutorial", "new"])
def test_truncated_exodus_files_are_refused(tmp_path, fmt, layout):
    pytest.importorskip("netCDF4")
    from test_exodus_reader import write_new_layout, write_tutorial_layout

    path = tmp_path / "cut.exo"
    (write_tutorial_layout if layout == "tutorial" else write_new_layout)(path, fmt=fmt)
    if fmt != "NETCDF4":
        # The layout from the header: exactly the file the library wrote.
        assert netcdf_classic.needed_size(path.read_bytes()) == path.stat().st_size
    assert assert_refused_when_cut(path, pbvr.read, spare=0) == len(cuts(path.stat().st_size))


def test_the_classic_layout_counts_records_and_padding(tmp_path):
    """Record variables (one record each of several variables, the records interleaved), a
    record variable alone (its records unpadded), a streaming file (numrecs unknown)."""
    netCDF4 = pytest.importorskip("netCDF4")
    for fmt in ("NETCDF3_CLASSIC", "NETCDF3_64BIT_OFFSET", "NETCDF3_64BIT_DATA"):
        for names in (("a",), ("a", "b", "c")):
            path = tmp_path / f"{fmt}{len(names)}.nc"
            with netCDF4.Dataset(path, "w", format=fmt) as nc:
                nc.createDimension("t", None)
                nc.createDimension("n", 3)
                nc.createVariable("fixed", "f8", ("n",))[:] = [1, 2, 3]
                for k, name in enumerate(names):
                    nc.createVariable(name, "i2" if k % 2 else "f4", ("t", "n"))[:] = \
                        np.arange(15).reshape(5, 3)
            data = path.read_bytes()
            assert netcdf_classic.needed_size(data) == len(data), (fmt, names)
            for cut in (len(data) - 1, len(data) - 6, len(data) // 2):
                path.write_bytes(data[:cut])
                assert "truncated" in netcdf_classic.check_size(path)
    streaming = bytearray(data)
    streaming[4:12] = b"\xff" * 8  # CDF-5: numrecs is 8 bytes
    assert netcdf_classic.needed_size(bytes(streaming)) is None
    (tmp_path / "other.nc").write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(100))
    assert netcdf_classic.check_size(tmp_path / "other.nc") is None  # not classic: HDF5's


@needs_data
@pytest.mark.parametrize("rel,spare", [("can_crush/can.vtu", 1), ("notch_fea/notch_disp.vtu", 1),
                                       ("synthetic_cell_tests/QuadraticTetra.vtu", 1),
                                       ("cylinder_quadratic_tets/CylinderQuadratic.vtk", 1),
                                       ("notch_fea/notch_stress_fixed.vtk", 1)])
def test_truncated_vtk_files_are_refused(tmp_path, rel, spare):
    path = tmp_path / Path(rel).name
    shutil.copy(DATA / rel, path)
    assert assert_refused_when_cut(path, pbvr.read, spare) >= 40


@needs_data
@pytest.mark.parametrize("which", ["grid", "q"])
def test_truncated_plot3d_files_are_refused(tmp_path, which):
    from pbvr.io import read_plot3d

    for name in ("bluntfinxyz.bin", "bluntfinq.bin"):
        shutil.copy(DATA / "plot3d_bluntfin" / name, tmp_path / name)
    xyz, q = tmp_path / "bluntfinxyz.bin", tmp_path / "bluntfinq.bin"
    # (the Q file ends in 484 zero bytes that hold nothing)
    path, spare = (xyz, 0) if which == "grid" else (q, 484)
    read = (lambda p: read_plot3d(p, q)) if which == "grid" else (lambda p: read_plot3d(xyz, p))
    assert assert_refused_when_cut(path, read, spare) >= 38


@pytest.mark.parametrize("name", ["mixed.cgns", "steps.cgns", "poly.cgns"])
def test_truncated_adf_files_are_refused(tmp_path, name):
    pytest.importorskip("h5py")
    from pbvr.io.adf import AdfFile

    path = tmp_path / name
    shutil.copy(ADF / name, path)
    end = AdfFile(path)._position(AdfFile(path)._pointer(146)) + 1
    assert end <= path.stat().st_size
    # What follows the end-of-file pointer is the unused rest of its last block.
    assert assert_refused_when_cut(path, pbvr.read, spare=path.stat().st_size - end) >= 36
    path.write_bytes(path.read_bytes()[:end - 1])
    with pytest.raises(FormatError, match="truncated"):
        AdfFile(path)


def test_truncated_particle_files_are_refused(tmp_path):
    from pbvr.particle_file import load_particles, save_particles

    mesh = pbvr.sample_mesh(tetrahedra=False)
    path = save_particles(tmp_path / "p.pbvr", pbvr.sample(mesh, "density", repetitions=2,
                                                           size=(32, 32)))
    assert assert_refused_when_cut(path, load_particles, spare=0) == len(cuts(path.stat().st_size))


def test_a_truncated_exodus_file_is_one_line_and_a_failing_exit(tmp_path, capfd):
    pytest.importorskip("netCDF4")
    from pbvr.cli import main
    from test_exodus_reader import write_tutorial_layout

    path = tmp_path / "cut.exo"
    write_tutorial_layout(path, fmt="NETCDF3_CLASSIC")
    data = path.read_bytes()
    path.write_bytes(data[:len(data) - 100])
    for argv in (["info", path], ["render", path, "-o", tmp_path / "x.png", "-q",
                                  "--size", "32x32", "--repetitions", "1"]):
        status = main([str(a) for a in argv])
        err = capfd.readouterr().err
        assert status not in (0, 70) and err.count("\n") == 1 and "truncated" in err, err
        assert not (tmp_path / "x.png").exists()


def test_a_netcdf4_header_that_never_opens_is_one_line(tmp_path):
    """A netCDF-4 (HDF5) Exodus file is opened first in a child process: where the library
    loops inside the open (HDF5 does on some damaged files, out of reach of any signal), the
    read is refused in one line after PBVR_READ_TIMEOUT seconds instead of hanging. (Run in a
    fresh interpreter: one that has started MPI reads in process, as it cannot fork.)"""
    import os
    import subprocess
    import sys

    import netCDF4

    path = tmp_path / "nc4.exo"
    with netCDF4.Dataset(str(path), "w", format="NETCDF4") as nc:
        nc.createDimension("num_dim", 3)
    code = f"""
import time, netCDF4, pbvr
real = netCDF4.Dataset
def hanging(name, *a, **kw):
    if str(name) == {str(path)!r}:
        while True:
            time.sleep(1)
    return real(name, *a, **kw)
netCDF4.Dataset = hanging
t0 = time.monotonic()
try:
    pbvr.read({str(path)!r})
except pbvr.FormatError as e:
    print("refused", round(time.monotonic() - t0), e)
"""
    env = dict(os.environ, PBVR_READ_TIMEOUT="2")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env=env)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("refused") and "did not finish in 2 s" in done.stdout
    assert int(done.stdout.split()[1]) < 30
