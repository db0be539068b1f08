"""The parallel VTK XML formats read through VTK (``.pvti``, ``.pvtr``, ``.pvts``): files of 2
pieces written here by VTK's own parallel writers, read with pbvr.read (counts, bounds, point
and cell fields), ``pbvr info`` and ``pbvr render``. VTK is optional: the tests skip without it."""

from __future__ import annotations

import numpy as np
import pytest

import pbvr
from pbvr.cli import main

vtk = pytest.importorskip("vtk", reason="VTK is not installed (pip install pbvr[vtk])")
from vtkmodules.util import numpy_support  # noqa: E402

DIMS = (6, 5, 4)  # points along x, y, z: 5 x 4 x 3 = 60 cells


def field(x):
    return x[:, 0] + 2 * x[:, 1] + 3 * x[:, 2]


def add_fields(data):
    """Point field f (linear in the points) and cell field g (the x of each cell's centre)."""
    pts = np.array([data.GetPoint(i) for i in range(data.GetNumberOfPoints())])
    f = numpy_support.numpy_to_vtk(field(pts), deep=True)
    f.SetName("f")
    data.GetPointData().AddArray(f)
    centres = []
    for c in range(data.GetNumberOfCells()):
        ids = data.GetCell(c).GetPointIds()
        centres.append(pts[[ids.GetId(k) for k in range(ids.GetNumberOfIds())]].mean(axis=0))
    g = numpy_support.numpy_to_vtk(np.array(centres)[:, 0].copy(), deep=True)
    g.SetName("g")
    data.GetCellData().AddArray(g)
    return pts


def image():
    img = vtk.vtkImageData()
    img.SetDimensions(*DIMS)
    img.SetOrigin(1.0, -2.0, 0.5)
    img.SetSpacing(0.5, 1.0, 2.0)
    return img


def rectilinear():
    rect = vtk.vtkRectilinearGrid()
    rect.SetDimensions(*DIMS)
    for setter, values in (("SetXCoordinates", [0, 0.5, 1.5, 3, 5, 8]),
                           ("SetYCoordinates", [-1, 0, 0.25, 2, 3]),
                           ("SetZCoordinates", [0, 1, 1.5, 4])):
        getattr(rect, setter)(numpy_support.numpy_to_vtk(np.asarray(values, float), deep=True))
    return rect


def structured():
    nx, ny, nz = DIMS
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    x = np.column_stack([i.ravel() + 0.25 * j.ravel(), j.ravel() * 1.0,
                         k.ravel() * 0.5 + 0.1 * i.ravel()])  # sheared, x fastest
    sg = vtk.vtkStructuredGrid()
    sg.SetDimensions(*DIMS)
    pts = vtk.vtkPoints()
    pts.SetData(numpy_support.numpy_to_vtk(x, deep=True))
    sg.SetPoints(pts)
    return sg


KINDS = {".pvti": (image, "vtkXMLPImageDataWriter", ".vti"),
         ".pvtr": (rectilinear, "vtkXMLPRectilinearGridWriter", ".vtr"),
         ".pvts": (structured, "vtkXMLPStructuredGridWriter", ".vts")}


def write(tmp_path, ext):
    make, writer_cls, piece_ext = KINDS[ext]
    data = make()
    pts = add_fields(data)
    writer = getattr(vtk, writer_cls)()
    path = tmp_path / f"grid{ext}"
    writer.SetFileName(str(path))
    writer.SetInputData(data)
    writer.SetNumberOfPieces(2)
    writer.SetStartPiece(0)
    writer.SetEndPiece(1)
    assert writer.Write() == 1
    pieces = sorted(p.name for p in tmp_path.rglob(f"*{piece_ext}"))
    assert len(pieces) == 2, pieces
    return path, pts


@pytest.mark.parametrize("ext", sorted(KINDS))
def test_parallel_file_of_two_pieces(tmp_path, ext):
    path, pts = write(tmp_path, ext)
    mesh = pbvr.read(path)
    assert mesh.cell_type_counts() == {"HEXAHEDRON": 60}
    assert mesh.n_points == 120  # the pieces joined on their shared layer of points
    assert pbvr.api.invalid_cells(mesh) == {"degenerate": 0, "inverted": 0}
    lo, hi = mesh.bounds()
    np.testing.assert_allclose(lo, pts.min(axis=0))
    np.testing.assert_allclose(hi, pts.max(axis=0))
    np.testing.assert_allclose(mesh.point_data["f"], field(mesh.points), atol=1e-12)
    centres = np.array([mesh.points[mesh.connectivity[mesh.offsets[c]:mesh.offsets[c + 1]]]
                        .mean(axis=0) for c in range(mesh.n_cells)])
    np.testing.assert_allclose(mesh.cell_data["g"], centres[:, 0], atol=1e-12)
    assert mesh.metadata["format"].endswith("pieces")


def test_parallel_file_info_and_render(tmp_path, capsys):
    path, _ = write(tmp_path, ".pvts")
    assert main(["info", str(path), "-q"]) == 0
    out = capsys.readouterr().out
    assert "cells: 60  (HEXAHEDRON 60)" in out and "points: 120" in out
    assert "f (point): [0, 20]" in out and "g (cell)" in out
    image_path = tmp_path / "grid.npy"
    assert main(["render", str(path), "--field", "f", "--size", "40x32", "--repetitions", "2",
                 "-q", "-o", str(image_path)]) == 0
    img = np.load(image_path)
    assert img.shape[:2] == (32, 40) and img.max() > 0
