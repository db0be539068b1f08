"""Structured VTK grids: XML ``.vts`` and legacy ``STRUCTURED_GRID`` / ``RECTILINEAR_GRID`` /
``STRUCTURED_POINTS``, written here by hand (and by VTK itself when a VTK install is at hand)."""

from __future__ import annotations

import base64
import subprocess
import textwrap
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest

import pbvr
from pbvr import FormatError, OptionError
from pbvr.api import invalid_cells
from pbvr.mesh import CellType

VTK_PYTHON = Path("/tmp/vtkenv/bin/python")
DIMS = (4, 3, 5)


def read(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return pbvr.io.read(path, **kw)


def grid(dims=DIMS, reverse_i=False):
    """Curvilinear points i fastest, a point field and a cell field."""
    ni, nj, nk = dims
    k, j, i = np.meshgrid(np.arange(nk), np.arange(nj), np.arange(ni), indexing="ij")
    i, j, k = (a.reshape(-1).astype(np.float64) for a in (i, j, k))
    if reverse_i:
        i = (ni - 1) - i
    x = 1.0 + i * 0.5 + 0.05 * j
    y = j * 0.7 + 0.1 * np.sin(i)
    z = k * 0.3 + 0.02 * i * j
    pts = np.column_stack([x, y, z])
    temp = x * 2 + y - z
    vel = np.column_stack([x, -y, z * 3])
    pressure = np.arange((ni - 1) * (nj - 1) * (nk - 1), dtype=np.float64) * 1.5 + 2
    return pts, {"temp": temp, "vel": vel}, {"pressure": pressure}


def _ascii(a):
    return " ".join(repr(float(v)) for v in np.asarray(a).reshape(-1))


def _b64(a, header="UInt32", compress=False):
    raw = np.ascontiguousarray(a, dtype="<f8").tobytes()
    hdt = "<u4" if header == "UInt32" else "<u8"
    if compress:
        comp = zlib.compress(raw)
        head = np.array([1, len(raw), len(raw), len(comp)], hdt).tobytes()
        return base64.b64encode(head).decode() + base64.b64encode(comp).decode()
    return base64.b64encode(np.array([len(raw)], hdt).tobytes() + raw).decode()


def write_vts(path, dims, pts, pdata, cdata, fmt="ascii", header="UInt32", compress=False,
              extent=None):
    ni, nj, nk = dims
    extent = extent or f"0 {ni - 1} 0 {nj - 1} 0 {nk - 1}"
    enc = _ascii if fmt == "ascii" else (lambda a: _b64(a, header, compress))

    def array(name, a):
        comps = 1 if np.ndim(a) == 1 else np.shape(a)[1]
        return (f'<DataArray type="Float64" Name="{name}" NumberOfComponents="{comps}" '
                f'format="{fmt}">{enc(a)}</DataArray>')

    attrs = f'header_type="{header}"' + (' compressor="vtkZLibDataCompressor"' if compress else "")
    text = f"""<?xml version="1.0"?>
<VTKFile type="StructuredGrid" version="1.0" byte_order="LittleEndian" {attrs}>
<StructuredGrid WholeExtent="{extent}">
<Piece Extent="{extent}">
<PointData>{''.join(array(k, v) for k, v in pdata.items())}</PointData>
<CellData>{''.join(array(k, v) for k, v in cdata.items())}</CellData>
<Points>{array("Points", pts)}</Points>
</Piece>
</StructuredGrid>
</VTKFile>
"""
    Path(path).write_text(text)
    return path


def write_legacy(path, dims, pts, pdata, cdata):
    ni, nj, nk = dims
    lines = ["# vtk DataFile Version 3.0", "structured test", "ASCII",
             "DATASET STRUCTURED_GRID", f"DIMENSIONS {ni} {nj} {nk}",
             f"POINTS {len(pts)} double", _ascii(pts)]
    lines += [f"POINT_DATA {len(pts)}", "SCALARS temp double 1", "LOOKUP_TABLE default",
              _ascii(pdata["temp"]), "VECTORS vel double", _ascii(pdata["vel"])]
    lines += [f"CELL_DATA {len(cdata['pressure'])}", "SCALARS pressure double",
              "LOOKUP_TABLE default", _ascii(cdata["pressure"])]
    Path(path).write_text("\n".join(lines) + "\n")
    return path


def check(mesh, dims, pts, pdata, cdata):
    ni, nj, nk = dims
    n_hex = (ni - 1) * (nj - 1) * (nk - 1)
    assert mesh.n_cells == n_hex
    assert set(mesh.cell_type_counts()) == {CellType.HEXAHEDRON.name}
    np.testing.assert_allclose(mesh.points, pts)
    assert invalid_cells(mesh) == {"degenerate": 0, "inverted": 0}
    for k, v in pdata.items():
        np.testing.assert_allclose(mesh.point_data[k], v)
    for k, v in cdata.items():
        np.testing.assert_allclose(mesh.cell_data[k], v)
    assert mesh.metadata["dims"] == [tuple(dims)]


def hex_centroids(mesh):
    return mesh.points[mesh.connectivity.reshape(-1, 8)].mean(axis=1)


@pytest.mark.parametrize("fmt,header,compress", [("ascii", "UInt32", False),
                                                 ("binary", "UInt32", False),
                                                 ("binary", "UInt64", False),
                                                 ("binary", "UInt64", True)])
def test_vts_reads_points_cells_and_fields(tmp_path, fmt, header, compress):
    pts, pdata, cdata = grid()
    path = write_vts(tmp_path / "g.vts", DIMS, pts, pdata, cdata, fmt, header, compress)
    mesh = read(path)
    check(mesh, DIMS, pts, pdata, cdata)
    assert mesh.metadata["left_handed"] == [False]


def test_vts_cell_data_follows_vtk_cell_order(tmp_path):
    pts, pdata, _ = grid()
    ni, nj, nk = DIMS
    # cell (i, j, k) is cell i + (ni-1)*(j + (nj-1)*k); its field is its i index
    k, j, i = np.meshgrid(np.arange(nk - 1), np.arange(nj - 1), np.arange(ni - 1), indexing="ij")
    mesh = read(write_vts(tmp_path / "o.vts", DIMS, pts, pdata,
                          {"ci": i.reshape(-1).astype(float), "ck": k.reshape(-1).astype(float)}))
    conn = mesh.connectivity.reshape(-1, 8)
    p = pts.reshape(nk, nj, ni, 3)
    expected_first = p[k, j, i].reshape(-1, 3)
    np.testing.assert_allclose(mesh.points[conn[:, 0]], expected_first)
    assert (mesh.cell_data["ci"] == i.reshape(-1)).all()


def test_vts_nonzero_extent_origin(tmp_path):
    pts, pdata, cdata = grid()
    path = write_vts(tmp_path / "e.vts", DIMS, pts, pdata, cdata, "binary",
                     extent="2 5 -1 1 10 14")
    check(read(path), DIMS, pts, pdata, cdata)


def test_legacy_structured_grid(tmp_path):
    pts, pdata, cdata = grid()
    mesh = read(write_legacy(tmp_path / "g.vtk", DIMS, pts, pdata, cdata))
    check(mesh, DIMS, pts, pdata, cdata)


@pytest.mark.parametrize("kind", ["vts", "vtk"])
def test_tetrahedra(tmp_path, kind):
    pts, pdata, cdata = grid()
    path = (write_vts(tmp_path / "t.vts", DIMS, pts, pdata, cdata, "binary") if kind == "vts"
            else write_legacy(tmp_path / "t.vtk", DIMS, pts, pdata, cdata))
    hexes = read(path)
    tets = read(path, tetrahedra=True)
    assert tets.n_cells == 6 * hexes.n_cells
    assert set(tets.cell_type_counts()) == {CellType.TETRA.name}
    assert invalid_cells(tets) == {"degenerate": 0, "inverted": 0}
    np.testing.assert_allclose(tets.cell_data["pressure"], np.repeat(cdata["pressure"], 6))
    np.testing.assert_allclose(tets.point_data["temp"], pdata["temp"])


@pytest.mark.parametrize("kind", ["vts", "vtk"])
def test_left_handed_grid_is_valid(tmp_path, kind):
    pts, pdata, cdata = grid(reverse_i=True)
    path = (write_vts(tmp_path / "l.vts", DIMS, pts, pdata, cdata) if kind == "vts"
            else write_legacy(tmp_path / "l.vtk", DIMS, pts, pdata, cdata))
    mesh = read(path)
    check(mesh, DIMS, pts, pdata, cdata)
    assert mesh.metadata["left_handed"] == [True]
    assert invalid_cells(read(path, tetrahedra=True)) == {"degenerate": 0, "inverted": 0}


def test_legacy_rectilinear_and_structured_points(tmp_path):
    x, y, z = [0.0, 1.0, 3.0], [0.0, 2.0], [5.0, 5.5, 6.0, 7.0]
    rect = tmp_path / "r.vtk"
    rect.write_text("# vtk DataFile Version 3.0\nr\nASCII\nDATASET RECTILINEAR_GRID\n"
                    "DIMENSIONS 3 2 4\n"
                    f"X_COORDINATES 3 float\n{_ascii(x)}\nY_COORDINATES 2 float\n{_ascii(y)}\n"
                    f"Z_COORDINATES 4 float\n{_ascii(z)}\n"
                    "CELL_DATA 6\nSCALARS c int\nLOOKUP_TABLE default\n0 1 2 3 4 5\n")
    mesh = read(rect)
    assert mesh.n_cells == 6 and invalid_cells(mesh) == {"degenerate": 0, "inverted": 0}
    np.testing.assert_allclose(mesh.points[:4], [[0, 0, 5], [1, 0, 5], [3, 0, 5], [0, 2, 5]])
    assert list(mesh.cell_data["c"]) == list(range(6))
    sp = tmp_path / "s.vtk"
    sp.write_text("# vtk DataFile Version 3.0\ns\nASCII\nDATASET STRUCTURED_POINTS\n"
                  "DIMENSIONS 3 3 3\nORIGIN 1 2 3\nSPACING 0.5 -1 2\n"
                  "POINT_DATA 27\nSCALARS v float\nLOOKUP_TABLE default\n"
                  + _ascii(np.arange(27)) + "\n")
    mesh = read(sp)
    assert mesh.n_cells == 8 and invalid_cells(mesh) == {"degenerate": 0, "inverted": 0}
    assert mesh.metadata["left_handed"] == [True]
    np.testing.assert_allclose(mesh.points[[0, 1, 3, 9]],
                               [[1, 2, 3], [1.5, 2, 3], [1, 1, 3], [1, 2, 5]])
    np.testing.assert_allclose(mesh.point_data["v"], np.arange(27))


def test_slab_is_a_clear_error(tmp_path):
    pts, pdata, cdata = grid((4, 3, 1))
    vts = write_vts(tmp_path / "slab.vts", (4, 3, 1), pts, pdata, {})
    with pytest.raises(FormatError, match=r"slab\.vts: .*4x3x1 points is not 3-D"):
        read(vts)
    vtk = tmp_path / "slab.vtk"
    vtk.write_text("# vtk DataFile Version 3.0\ns\nASCII\nDATASET STRUCTURED_GRID\n"
                   f"DIMENSIONS 4 3 1\nPOINTS 12 double\n{_ascii(pts)}\n")
    with pytest.raises(FormatError, match=r"slab\.vtk: .*4x3x1 points is not 3-D") as e:
        read(vtk)
    assert "\n" not in str(e.value)


def test_bad_files_name_the_path(tmp_path):
    pts, pdata, cdata = grid()
    good = write_vts(tmp_path / "good.vts", DIMS, pts, pdata, cdata, "binary").read_text()
    cases = {
        "truncated.vts": good[: len(good) // 2],
        "short.vts": good.replace('Extent="0 3 0 2 0 4"', 'Extent="0 3 0 2 0 5"', 2),
        "badextent.vts": good.replace('Extent="0 3 0 2 0 4"', 'Extent="0 3 0 2"', 2),
        "unstructured.vts": good.replace('type="StructuredGrid"', 'type="UnstructuredGrid"'),
    }
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(FormatError, match=name.replace(".", r"\.")) as e:
            read(tmp_path / name)
        assert "\n" not in str(e.value)
    legacy = write_legacy(tmp_path / "good.vtk", DIMS, pts, pdata, cdata).read_text()
    (tmp_path / "trunc.vtk").write_text(legacy[: len(legacy) // 3])
    (tmp_path / "dims.vtk").write_text(legacy.replace("DIMENSIONS 4 3 5", "DIMENSIONS 4 3 6"))
    (tmp_path / "cells.vtk").write_text(legacy.replace("CELL_DATA 24", "CELL_DATA 25"))
    for name in ("trunc.vtk", "dims.vtk", "cells.vtk"):
        with pytest.raises(FormatError, match=name.replace(".", r"\.")):
            read(tmp_path / name)


def test_tetrahedra_refused_for_unstructured(tmp_path):
    vtk = tmp_path / "u.vtk"
    vtk.write_text("# vtk DataFile Version 3.0\nu\nASCII\nDATASET UNSTRUCTURED_GRID\n"
                   "POINTS 4 float\n0 0 0 1 0 0 0 1 0 0 0 1\nCELLS 1 5\n4 0 1 2 3\n"
                   "CELL_TYPES 1\n10\n")
    assert read(vtk).n_cells == 1
    with pytest.raises(OptionError, match="structured"):
        read(vtk, tetrahedra=True)
    (tmp_path / "x.vtu").write_text("<VTKFile/>")
    with pytest.raises(OptionError, match="structured"):
        read(tmp_path / "x.vtu", tetrahedra=True)


_VTK_WRITER = textwrap.dedent("""
    import sys
    import numpy as np
    import vtk
    from vtk.util.numpy_support import numpy_to_vtk
    out, mode, ni, nj, nk = sys.argv[1], sys.argv[2], *map(int, sys.argv[3:6])
    data = np.load(sys.argv[6])
    g = vtk.vtkStructuredGrid()
    g.SetDimensions(ni, nj, nk)
    p = vtk.vtkPoints()
    p.SetData(numpy_to_vtk(data["pts"], deep=True))
    g.SetPoints(p)
    for kind, attrs in (("temp", g.GetPointData()), ("vel", g.GetPointData()),
                        ("pressure", g.GetCellData())):
        a = numpy_to_vtk(data[kind], deep=True)
        a.SetName(kind)
        attrs.AddArray(a)
    if out.endswith(".vts"):
        w = vtk.vtkXMLStructuredGridWriter()
        if mode == "ascii":
            w.SetDataModeToAscii()
        elif mode == "binary":
            w.SetDataModeToBinary()
        else:
            w.SetDataModeToAppended()
            w.SetCompressorTypeToLZMA()
    else:
        w = vtk.vtkStructuredGridWriter()
        if mode == "binary":
            w.SetFileTypeToBinary()
    w.SetFileName(out)
    w.SetInputData(g)
    assert w.Write() == 1
""")


@pytest.mark.skipif(not VTK_PYTHON.exists(), reason="no VTK install at /tmp/vtkenv")
@pytest.mark.parametrize("name,mode", [("a.vts", "ascii"), ("b.vts", "binary"),
                                       ("c.vts", "appended"), ("a.vtk", "ascii"),
                                       ("b.vtk", "binary")])
def test_against_vtk_writer(tmp_path, name, mode):
    pts, pdata, cdata = grid()
    np.savez(tmp_path / "d.npz", pts=pts, **pdata, **cdata)
    script = tmp_path / "w.py"
    script.write_text(_VTK_WRITER)
    subprocess.run([str(VTK_PYTHON), str(script), str(tmp_path / name), mode,
                    *map(str, DIMS), str(tmp_path / "d.npz")], check=True, timeout=120)
    mesh = read(tmp_path / name)
    check(mesh, DIMS, pts, pdata, cdata)
    assert read(tmp_path / name, tetrahedra=True).n_cells == 6 * mesh.n_cells
