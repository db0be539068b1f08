"""ParaView collections: .pvd time steps and parts, .vtm multiblock files (nested, mixed
unstructured and structured blocks, blocks of other types skipped), written here."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.errors import FormatError, OptionError
from pbvr.io.structured import structured_hexahedra
from pbvr.io.vtu import write_vtu
from pbvr.mesh import CellType


def box_mesh(origin, dims=(3, 2, 2), t=0.0, extra=None):
    ni, nj, nk = dims
    ax = [np.arange(n, dtype=float) for n in dims]
    k, j, i = np.meshgrid(ax[2], ax[1], ax[0], indexing="ij")
    points = np.column_stack([i.ravel(), j.ravel(), k.ravel()]) + origin
    hexes = structured_hexahedra(ni, nj, nk)
    data = {"f": 10 * t + points[:, 0], "v": np.column_stack([points[:, 1], -points[:, 0],
                                                              np.full(len(points), t)])}
    data.update(extra or {})
    cells = {"c": np.arange(len(hexes), dtype=float) + 100 * t}
    return pbvr.Mesh.from_blocks(points, [(CellType.HEXAHEDRON, hexes)], data, cells,
                                 source="box")


def write_pvd(path, entries):
    """``entries``: (timestep, part, file) in the order to list them."""
    rows = "\n".join(f'    <DataSet timestep="{t}" group="" part="{p}" file="{f}"/>'
                     for t, p, f in entries)
    path.write_text(f'<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n'
                    f'  <Collection>\n{rows}\n  </Collection>\n</VTKFile>\n')


def make_series(tmp_path, times=(0.0, 0.5, 2.0)):
    entries = []
    for s, t in enumerate(times):
        for part, origin in enumerate([(0, 0, 0), (2, 0, 0)]):
            name = f"series_{s}_{part}.vtu"
            write_vtu(tmp_path / name, box_mesh(origin, t=t))
            entries.append((t, part, name))
    # Listed out of order: the reader sorts by time and part.
    entries = entries[::-1]
    path = tmp_path / "series.pvd"
    write_pvd(path, entries)
    return path


def test_pvd_steps_and_parts(tmp_path):
    path = make_series(tmp_path)
    assert pbvr.io.time_steps(path) == [0.0, 0.5, 2.0]
    mesh = pbvr.read(path)
    meta = mesh.metadata
    assert meta["time_steps"] == 3 and meta["time_step"] == 2 and meta["time"] == 2.0
    assert meta["pieces_per_step"] == 2
    assert mesh.n_cells == 4 and mesh.n_points == 24
    np.testing.assert_allclose(mesh.point_data["f"], 20 + mesh.points[:, 0])
    assert mesh.points[:12, 0].max() == 2.0 and mesh.points[12:, 0].min() == 2.0  # part order
    np.testing.assert_allclose(mesh.cell_data["c"], [200, 201, 200, 201])
    np.testing.assert_array_equal(mesh.cell_ids, np.arange(4))
    first = pbvr.read(path, time_step=0)
    np.testing.assert_allclose(first.point_data["f"], first.points[:, 0])
    assert pbvr.read(path, time_step=-2).metadata["time"] == 0.5
    with pytest.raises(OptionError, match="time step 3 out of range; the file has 3"):
        pbvr.read(path, time_step=3)


def test_pvd_step_joined_like_a_pvtu(tmp_path):
    path = make_series(tmp_path)
    pvtu = tmp_path / "step2.pvtu"
    pvtu.write_text('<?xml version="1.0"?><VTKFile type="PUnstructuredGrid" version="1.0">'
                    '<PUnstructuredGrid><Piece Source="series_2_0.vtu"/>'
                    '<Piece Source="series_2_1.vtu"/></PUnstructuredGrid></VTKFile>')
    a, b = pbvr.read(path), pbvr.read(pvtu)
    for name in ("points", "cell_types", "offsets", "connectivity", "cell_ids"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    for name in b.point_data:
        np.testing.assert_array_equal(a.point_data[name], b.point_data[name])


def test_pvd_on_the_command_line(tmp_path, capsys):
    path = make_series(tmp_path)
    assert main(["info", str(path), "--time-step", "1", "-q"]) == 0
    out = capsys.readouterr().out
    assert "time steps: 3 (fields of step 1, t = 0.5; choose with --time-step): t = 0 .. 2" in out
    assert "pieces of this step: 2" in out
    assert "time step 1 part 1: vtu, 2 cells" in out
    assert "f (point): [5, 9]" in out
    image = tmp_path / "s.png"
    assert main(["render", str(path), "--time-step", "0", "--size", "32x32",
                 "--repetitions", "2", "-q", "-o", str(image)]) == 0
    assert main(["render", str(path), "--time-step", "7", "-q", "-o", str(image)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "out of range" in err


def test_pvd_errors(tmp_path):
    path = tmp_path / "bad.pvd"
    write_pvd(path, [(0, 0, "missing.vtu")])
    with pytest.raises(FormatError, match=r"bad\.pvd: time step 0 part 0 .*missing\.vtu.*: "
                                          r"no such file"):
        pbvr.read(path)
    write_pvd(path, [("soon", 0, "a.vtu")])
    with pytest.raises(FormatError, match=r"bad\.pvd: DataSet 0 timestep 'soon' is not a number"):
        pbvr.read(path)
    path.write_text('<VTKFile type="Collection"><Collection/></VTKFile>')
    with pytest.raises(FormatError, match="names no DataSet"):
        pbvr.read(path)
    path.write_text("<VTKFile")
    with pytest.raises(FormatError, match="not well-formed XML"):
        pbvr.read(path)


# --- .vtm -----------------------------------------------------------------------------------

def write_vts(path, origin, dims=(3, 3, 2)):
    """An ASCII .vts: points i fastest, point field f = x, point field only_here."""
    ni, nj, nk = dims
    ax = [np.arange(n, dtype=float) for n in dims]
    k, j, i = np.meshgrid(ax[2], ax[1], ax[0], indexing="ij")
    pts = np.column_stack([i.ravel(), j.ravel(), k.ravel()]) + origin
    f = pts[:, 0]
    v = np.column_stack([pts[:, 1], -pts[:, 0], np.zeros(len(pts))])
    ext = f"0 {ni - 1} 0 {nj - 1} 0 {nk - 1}"
    text = " ".join
    path.write_text(
        f'<?xml version="1.0"?>\n<VTKFile type="StructuredGrid" version="1.0">\n'
        f'<StructuredGrid WholeExtent="{ext}"><Piece Extent="{ext}">\n'
        f'<PointData><DataArray type="Float64" Name="f" format="ascii">'
        f'{text(map(repr, f.tolist()))}</DataArray>'
        f'<DataArray type="Float64" Name="v" NumberOfComponents="3" format="ascii">'
        f'{text(map(repr, v.ravel().tolist()))}</DataArray>'
        f'<DataArray type="Float64" Name="only_here" format="ascii">'
        f'{text(["1"] * len(pts))}</DataArray></PointData>\n'
        f'<Points><DataArray type="Float64" NumberOfComponents="3" format="ascii">'
        f'{text(map(repr, pts.ravel().tolist()))}</DataArray></Points>\n'
        f'</Piece></StructuredGrid></VTKFile>\n')
    return pts


def write_multiblock(tmp_path):
    write_vtu(tmp_path / "internal.vtu", box_mesh((0, 0, 0), dims=(3, 2, 2)))
    write_vts(tmp_path / "solid.vts", (0, 0, 5))
    write_vtu(tmp_path / "deep.vtu", box_mesh((9, 0, 0), dims=(2, 2, 2)))
    (tmp_path / "wall.vtp").write_text("<VTKFile type='PolyData'/>")
    (tmp_path / "inner.vtm").write_text(
        '<?xml version="1.0"?><VTKFile type="vtkMultiBlockDataSet" version="1.0">'
        '<vtkMultiBlockDataSet><DataSet index="0" name="deep" file="deep.vtu"/>'
        '</vtkMultiBlockDataSet></VTKFile>')
    path = tmp_path / "case.vtm"
    path.write_text(
        '<?xml version="1.0"?>\n<VTKFile type="vtkMultiBlockDataSet" version="1.0">\n'
        '<vtkMultiBlockDataSet>\n'
        '  <Block index="0" name="fluid">\n'
        '    <DataSet index="0" name="internalMesh" file="internal.vtu"/>\n'
        '    <Block index="1" name="patches">\n'
        '      <DataSet index="0" name="wall" file="wall.vtp"/>\n'
        '    </Block>\n'
        '  </Block>\n'
        '  <DataSet index="1" name="solid" file="solid.vts"/>\n'
        '  <DataSet index="2" name="empty"/>\n'
        '  <Block index="3" name="more"><DataSet index="0" name="nested" file="inner.vtm"/>'
        '</Block>\n'
        '</vtkMultiBlockDataSet>\n</VTKFile>\n')
    return path


def test_vtm_nested_blocks_joined(tmp_path):
    path = write_multiblock(tmp_path)
    with pytest.warns(pbvr.PbvrWarning) as record:
        mesh = pbvr.read(path)
    messages = [str(w.message) for w in record]
    assert any("skipped 1 block(s) that are not grids: fluid/patches/wall (.vtp polygonal "
               "data)" in m for m in messages), messages
    assert any("fields not on every piece, left out: c, only_here" in m for m in messages), \
        messages
    # internal: 2 hexes, solid: 2 x 2 x 1 = 4 hexes, deep: 1 hex.
    assert mesh.cell_type_counts() == {"HEXAHEDRON": 7}
    assert mesh.n_points == 12 + 18 + 8
    np.testing.assert_allclose(mesh.point_data["f"], mesh.points[:, 0])
    assert sorted(mesh.point_data) == ["f", "v"] and mesh.cell_data == {}
    blocks = mesh.metadata["blocks"]
    assert [(b["name"], b["type"], b["cells"], b["read"]) for b in blocks] == [
        ("fluid/internalMesh", "vtu", 2, True), ("fluid/patches/wall", "vtp", 0, False),
        ("solid", "vts", 4, True), ("empty", "", 0, False),
        ("more/nested/deep", "vtu", 1, True)]
    assert pbvr.api.invalid_cells(mesh) == {"degenerate": 0, "inverted": 0}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tets = pbvr.read(path, tetrahedra=True)
    assert tets.cell_type_counts() == {"HEXAHEDRON": 3, "TETRA": 24}


def test_vtm_on_the_command_line(tmp_path, capsys):
    path = write_multiblock(tmp_path)
    assert main(["info", str(path), "-q"]) == 0
    captured = capsys.readouterr()
    assert "blocks: 5" in captured.out and "solid: vts, 4 cells" in captured.out
    assert "fluid/patches/wall: vtp, 0 cells (not read: .vtp polygonal data)" in captured.out
    assert "pbvr: warning:" in captured.err


def test_vtm_errors(tmp_path):
    path = tmp_path / "self.vtm"
    path.write_text('<VTKFile type="vtkMultiBlockDataSet"><vtkMultiBlockDataSet>'
                    '<DataSet index="0" file="self.vtm"/></vtkMultiBlockDataSet></VTKFile>')
    with pytest.raises(FormatError, match=r"self\.vtm: multiblock files nest"):
        pbvr.read(path)
    path.write_text('<VTKFile type="vtkMultiBlockDataSet"><vtkMultiBlockDataSet>'
                    '<DataSet index="0" file="a.vtp"/></vtkMultiBlockDataSet></VTKFile>')
    with pytest.raises(FormatError, match="no block is an unstructured or structured grid"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pbvr.read(path)
    path.write_text('<VTKFile type="vtkMultiBlockDataSet"><vtkMultiBlockDataSet>'
                    '<Block name="b"><DataSet index="0" name="x" file="gone.vtu"/></Block>'
                    '</vtkMultiBlockDataSet></VTKFile>')
    with pytest.raises(FormatError, match=r"self\.vtm: b/x \(.*gone\.vtu\): no such file"):
        pbvr.read(path)


def _write_vtp(path):
    """A VTK XML PolyData file of one triangle (ASCII), after the VTK file formats."""
    path.write_text('<?xml version="1.0"?>\n<VTKFile type="PolyData" version="0.1">'
                    '<PolyData><Piece NumberOfPoints="3" NumberOfPolys="1"><Points>'
                    '<DataArray type="Float32" NumberOfComponents="3" format="ascii">'
                    '0 0 0 1 0 0 0 1 0</DataArray></Points><Polys>'
                    '<DataArray type="Int32" Name="connectivity" format="ascii">0 1 2</DataArray>'
                    '<DataArray type="Int32" Name="offsets" format="ascii">3</DataArray>'
                    '</Polys></Piece></PolyData></VTKFile>\n')


def test_a_collection_of_surfaces_says_so(tmp_path, capsys):
    """A .pvd of .vtp parts: one line saying its parts are surfaces (PolyData); with a volume
    part beside them, the surfaces are left out with a warning and the volume is read."""
    for name in ("wall.vtp", "inlet.vtp"):
        _write_vtp(tmp_path / name)
    path = tmp_path / "surfaces.pvd"
    write_pvd(path, [(0, 0, "wall.vtp"), (0, 1, "inlet.vtp")])
    with pytest.raises(FormatError, match=r"surfaces\.pvd: its parts are surfaces \(PolyData: "
                                          r"wall\.vtp, inlet\.vtp\), not volume cells; pbvr "
                                          r"renders volume meshes$"):
        pbvr.read(path)
    assert main(["info", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "its parts are surfaces" in err
    write_vtu(tmp_path / "box.vtu", box_mesh((0, 0, 0)))
    write_pvd(path, [(0, 0, "wall.vtp"), (0, 1, "box.vtu")])
    with pytest.warns(pbvr.PbvrWarning, match=r"skipped 1 part\(s\) of time step 0 that are "
                                               r"surfaces \(PolyData\): wall\.vtp"):
        mesh = pbvr.read(path)
    assert mesh.n_cells == box_mesh((0, 0, 0)).n_cells
