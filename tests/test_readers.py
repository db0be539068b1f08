"""Mesh readers: the real data sets, round trips through meshio's writers, node orders against
the formats' reference cells, and bad input (truncated, garbage and fuzzed files)."""

import shutil
import signal
import warnings
from pathlib import Path

import meshio
import numpy as np
import pytest

import pbvr
from pbvr.errors import FormatError, MeshError, OptionError, PbvrError
from pbvr.io import from_meshio, read
from pbvr.io.avs_ucd import sniff
from pbvr.mesh import CellType

from shared_data import DATA  # noqa: E402 (the shared datasets)
needs_data = pytest.mark.skipif(not (DATA / "spx" / "spx.inp").exists(),
                                reason="shared data sets not present")

CYL = DATA / "cylinder_quadratic_tets"
NOTCH = DATA / "notch_fea"
SYN = DATA / "synthetic_cell_tests"
SPX = DATA / "spx"

#: The real files and what they hold: cells per type, points, skipped cells, field ranges.
REAL = {
    "CylinderQuadratic.vtk": (CYL / "CylinderQuadratic.vtk", {"QUADRATIC_TETRA": 1522}, 2814, {},
                              {"pressure": (-98.44, 7234.5)}),
    "CylinderLinear.vtk": (CYL / "CylinderLinear.vtk", {"TETRA": 1522}, 465, {},
                           {"vel_norm": (0.0, 1.0044)}),
    "can.vtu": (DATA / "can_crush" / "can.vtu", {"HEXAHEDRON": 4800}, 6724, {},
                {"EQPS": (0.02158, 2.894)}),
    "notch_disp.vtu": (NOTCH / "notch_disp.vtu", {"QUADRATIC_HEXAHEDRON": 2188}, 12717,
                       {"wedge15": 4}, {}),
    "notch_stress_fixed.vtk": (NOTCH / "notch_stress_fixed.vtk", {"HEXAHEDRON": 2188, "WEDGE": 4},
                               3537, {}, {"Nodal Stress-0": (-1.4536e5, 8.1078e6)}),
    "QuadraticTetra.vtu": (SYN / "QuadraticTetra.vtu", {"QUADRATIC_TETRA": 96}, 189, {},
                           {"Polynomial": (1.0, 7.0)}),
    "QuadraticPyramid.vtu": (SYN / "QuadraticPyramid.vtu", {}, 153, {"pyramid13": 48}, {}),
    "QuadraticWedge.vtu": (SYN / "QuadraticWedge.vtu", {}, 93, {"wedge15": 16}, {}),
    "TriQuadraticHexahedron.vtu": (SYN / "TriQuadraticHexahedron.vtu", {}, 117,
                                   {"hexahedron27": 7}, {}),
    "spx.inp": (SPX / "spx.inp", {"TETRA": 12936}, 2896, {}, {"density": (0.2, 1.0)}),
    "spx.kvsml": (SPX / "spx.kvsml", {"TETRA": 12936}, 2896, {}, {"value": (0.2, 1.0)}),
}


def quiet_read(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read(path, **kw)


def field_range(mesh, name):
    arr = mesh.point_data.get(name, mesh.cell_data.get(name))
    assert arr is not None, f"no field {name!r} in {mesh.field_names()}"
    return float(np.min(arr)), float(np.max(arr))


# --- geometric checks of VTK node orders ------------------------------------------------------

def triple(a, b, c):
    return float(np.dot(a, np.cross(b, c)))


HEX_CORNERS = [(1, 3, 4), (2, 0, 5), (3, 1, 6), (0, 2, 7), (7, 5, 0), (4, 6, 1), (5, 7, 2),
               (6, 4, 3)]
TET10_EDGES = [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)]
HEX20_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5),
               (2, 6), (3, 7)]


def vtk_cell_ok(ctype, p) -> bool:
    """Whether nodes ``p`` form a positively oriented cell in VTK's node order."""
    p = np.asarray(p, float)
    ctype = CellType(ctype)
    if ctype in (CellType.TETRA, CellType.QUADRATIC_TETRA):
        ok = triple(p[1] - p[0], p[2] - p[0], p[3] - p[0]) > 0
        if ctype == CellType.QUADRATIC_TETRA:
            ok &= all(np.allclose(p[4 + k], (p[a] + p[b]) / 2) for k, (a, b) in
                      enumerate(TET10_EDGES))
        return bool(ok)
    if ctype in (CellType.HEXAHEDRON, CellType.QUADRATIC_HEXAHEDRON):
        ok = all(triple(p[a] - p[i], p[b] - p[i], p[c] - p[i]) > 0
                 for i, (a, b, c) in enumerate(HEX_CORNERS))
        if ctype == CellType.QUADRATIC_HEXAHEDRON:
            ok &= all(np.allclose(p[8 + k], (p[a] + p[b]) / 2) for k, (a, b) in
                      enumerate(HEX20_EDGES))
        return bool(ok)
    if ctype == CellType.WEDGE:
        # As VTK files hold wedges (and VTK documents them): the normal of triangle (0, 1, 2)
        # points away from (3, 4, 5); node i + 3 is the other end of the edge from node i.
        bottom = triple(p[1] - p[0], p[2] - p[0], p[3] - p[0]) < 0
        top = triple(p[4] - p[3], p[5] - p[3], p[0] - p[3]) > 0
        sides = all(triple(p[(i + 1) % 3] - p[i], p[i + 3] - p[i], p[(i + 2) % 3] - p[i]) > 0
                    for i in range(3))
        return bool(bottom and top and sides)
    if ctype == CellType.PYRAMID:
        base = [triple(p[(i + 1) % 4] - p[i], p[(i + 3) % 4] - p[i], p[4] - p[i]) > 0
                for i in range(4)]
        return all(base)
    raise AssertionError(ctype)


#: VTK reference cells (unit tetrahedron and cube; the wedge as VTK files hold it).
VTK_TET = np.array([(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)], float)
VTK_HEX = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0),
                    (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)], float)
VTK_WEDGE = np.array([(0, 0, 0), (0, 1, 0), (1, 0, 0), (0, 0, 1), (0, 1, 1), (1, 0, 1)], float)
VTK_PYRAMID = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0.5, 0.5, 1)], float)


def with_midsides(corners, edges):
    return np.vstack([corners] + [(corners[a] + corners[b]) / 2 for a, b in edges])


VTK_CELLS = {CellType.TETRA: VTK_TET, CellType.HEXAHEDRON: VTK_HEX, CellType.WEDGE: VTK_WEDGE,
             CellType.PYRAMID: VTK_PYRAMID,
             CellType.QUADRATIC_TETRA: with_midsides(VTK_TET, TET10_EDGES),
             CellType.QUADRATIC_HEXAHEDRON: with_midsides(VTK_HEX, HEX20_EDGES)}


@pytest.mark.parametrize("ctype", list(VTK_CELLS))
def test_geometric_check_accepts_vtk_reference_cells_and_rejects_flips(ctype):
    ref = VTK_CELLS[ctype]
    assert vtk_cell_ok(ctype, ref)
    flipped = ref.copy()
    flipped[:, 2] *= -1  # a mirror image is inside out
    assert not vtk_cell_ok(ctype, flipped)


# --- the real data sets -----------------------------------------------------------------------

@needs_data
@pytest.mark.parametrize("name", list(REAL))
def test_real_files_open_with_the_documented_counts(name):
    path, cells, n_points, skipped, ranges = REAL[name]
    mesh = quiet_read(path)
    assert mesh.n_points == n_points
    assert mesh.cell_type_counts() == cells
    assert mesh.skipped == skipped
    for field, (lo, hi) in ranges.items():
        got = field_range(mesh, field)
        assert got == pytest.approx((lo, hi), rel=2e-3, abs=1e-3), field


@needs_data
def test_real_file_fields():
    can = quiet_read(DATA / "can_crush" / "can.vtu")
    for name in ("DISPL", "VEL", "ACCL"):
        assert can.point_data[name].shape == (6724, 3)
    assert can.cell_data["EQPS"].shape == (4800,)
    quad = quiet_read(CYL / "CylinderQuadratic.vtk")
    assert quad.point_data["velocity"].shape == (2814, 3)
    assert quad.cell_data["pressure"].shape == (1522,)
    lin = quiet_read(CYL / "CylinderLinear.vtk")
    assert set(lin.point_data) == {"velocity", "vel_norm"}  # the linear twin has no pressure
    notch = quiet_read(NOTCH / "notch_disp.vtu")
    assert notch.point_data["Nodal Displacement"].shape == (12717, 3)
    stress = quiet_read(NOTCH / "notch_stress_fixed.vtk")  # names decoded like VTK: %20 -> ' '
    assert stress.point_data["Nodal Stress"].shape == (3537, 6)


@needs_data
def test_skipped_cells_give_one_warning():
    with pytest.warns(pbvr.PbvrWarning, match=r"skipped 4 cells .*4 wedge15") as record:
        read(NOTCH / "notch_disp.vtu")
    assert len([w for w in record if issubclass(w.category, pbvr.PbvrWarning)]) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read(DATA / "can_crush" / "can.vtu")  # nothing skipped, no warning


@needs_data
def test_spx_avs_and_kvsml_are_the_same_mesh():
    avs, kvs = quiet_read(SPX / "spx.inp"), quiet_read(SPX / "spx.kvsml")
    np.testing.assert_allclose(kvs.points, avs.points, atol=1e-5)
    np.testing.assert_array_equal(kvs.connectivity, avs.connectivity)
    np.testing.assert_array_equal(kvs.cell_types, avs.cell_types)
    np.testing.assert_allclose(kvs.point_data["value"], avs.point_data["density"], atol=1e-6)
    assert avs.cell_data["material"].shape == (12936,)
    # cell 1 of the file is degenerate: nodes 1 1 2 21 (1-based)
    assert sorted(avs.connectivity[:4].tolist()) == [0, 0, 1, 20]


@needs_data
def test_real_cells_have_vtk_orientation():
    spx = quiet_read(SPX / "spx.inp")
    tets = spx.connectivity.reshape(-1, 4)
    ok = np.array([vtk_cell_ok(CellType.TETRA, spx.points[t]) for t in tets])
    assert ok.sum() >= 12900  # 12,924 positive, 11 inverted, 1 degenerate in the file
    notch = quiet_read(NOTCH / "notch_stress_fixed.vtk")
    for ctype in (CellType.WEDGE, CellType.HEXAHEDRON):
        sel = np.flatnonzero(notch.cell_types == ctype)
        for i in sel:
            nodes = notch.connectivity[notch.offsets[i]:notch.offsets[i + 1]]
            assert vtk_cell_ok(ctype, notch.points[nodes]), (ctype.name, i)
    can = quiet_read(DATA / "can_crush" / "can.vtu")  # crushed: 51 hexahedra are distorted
    hexes = can.connectivity.reshape(-1, 8)
    ok = [vtk_cell_ok(CellType.HEXAHEDRON, can.points[h]) for h in hexes]
    flipped = [vtk_cell_ok(CellType.HEXAHEDRON, can.points[h][[4, 5, 6, 7, 0, 1, 2, 3]])
               for h in hexes]
    assert sum(ok) >= 4700 and not any(flipped)


# --- reference cells in AVS UCD / KVSML order ------------------------------------------------
# Node positions from KVS's shape functions (KVS reads AVS UCD without reordering).

KVS_CELLS = {
    "tet": (CellType.TETRA, [(1, 0, 0), (0, 1, 0), (0, 0, 1), (0, 0, 0)]),
    "hex": (CellType.HEXAHEDRON, [(0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1),
                                  (0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]),
    "prism": (CellType.WEDGE, [(0, 0, 1), (1, 0, 1), (0, 1, 1), (0, 0, 0), (1, 0, 0), (0, 1, 0)]),
    "pyr": (CellType.PYRAMID, [(0, 0, 1), (-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)]),
    "tet2": (CellType.QUADRATIC_TETRA, [(0, 0, 0), (1, 0, 0), (0, 0, 1), (0, 1, 0), (.5, 0, 0),
                                        (0, 0, .5), (0, .5, 0), (.5, 0, .5), (0, .5, .5),
                                        (.5, .5, 0)]),
    "hex2": (CellType.QUADRATIC_HEXAHEDRON,
             [(0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1), (0, 0, 0), (1, 0, 0), (1, 1, 0),
              (0, 1, 0), (.5, 0, 1), (1, .5, 1), (.5, 1, 1), (0, .5, 1), (.5, 0, 0), (1, .5, 0),
              (.5, 1, 0), (0, .5, 0), (0, 0, .5), (1, 0, .5), (1, 1, .5), (0, 1, .5)]),
}


def write_avs(path, pts, cells, node_ids=None, node_data=None, cell_data=None):
    """An AVS UCD file: ``cells`` are (type, [node ids]); ids 1-based unless ``node_ids``."""
    node_ids = list(range(1, len(pts) + 1)) if node_ids is None else node_ids
    lines = ["# written by the test", f"{len(pts)} {len(cells)} "
             f"{sum(v.shape[1] if v.ndim > 1 else 1 for v in (node_data or {}).values())} "
             f"{sum(v.shape[1] if v.ndim > 1 else 1 for v in (cell_data or {}).values())} 0"]
    lines += [f"{i} {x!r} {y!r} {z!r}" for i, (x, y, z) in zip(node_ids, pts)]
    lines += [f"{c + 1} 7 {kind} " + " ".join(str(n) for n in nodes)
              for c, (kind, nodes) in enumerate(cells)]
    for data, ids in ((node_data, node_ids), (cell_data, range(1, len(cells) + 1))):
        if not data:
            continue
        sizes = [v.shape[1] if v.ndim > 1 else 1 for v in data.values()]
        lines.append(f"{len(data)} " + " ".join(map(str, sizes)))
        lines += [f"{name}, unit" for name in data]
        cols = np.column_stack([v.reshape(len(v), -1) for v in data.values()])
        lines += [f"{i} " + " ".join(repr(float(x)) for x in row) for i, row in zip(ids, cols)]
    Path(path).write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("kind", list(KVS_CELLS))
def test_avs_ucd_reference_cells_become_valid_vtk_cells(tmp_path, kind):
    ctype, pts = KVS_CELLS[kind]
    ids = [10 * i + 3 for i in range(len(pts))]  # arbitrary node ids
    path = tmp_path / f"{kind}.inp"
    write_avs(path, pts, [(kind, ids)], node_ids=ids, node_data={"f": np.arange(len(pts)) * 1.5},
              cell_data={"c": np.array([4.0])})
    mesh = read(path)
    assert mesh.cell_type_counts() == {ctype.name: 1}
    assert vtk_cell_ok(ctype, mesh.points[mesh.connectivity])
    np.testing.assert_array_equal(mesh.point_data["f"], np.arange(len(pts)) * 1.5)
    assert mesh.cell_data["c"].tolist() == [4.0] and mesh.cell_data["material"].tolist() == [7]


@pytest.mark.parametrize("kind", list(KVS_CELLS))
def test_kvsml_reference_cells_become_valid_vtk_cells(tmp_path, kind):
    ctype, pts = KVS_CELLS[kind]
    name = {"tet": "tetrahedra", "hex": "hexahedra", "prism": "prism", "pyr": "pyramid",
            "tet2": "quadratic tetrahedra", "hex2": "quadratic hexahedra"}[kind]
    coords = " ".join(repr(float(v)) for p in pts for v in p)
    (tmp_path / "conn.dat").write_bytes(np.arange(len(pts), dtype="<u4").tobytes())
    (tmp_path / f"{kind}.kvsml").write_text(f"""<?xml version="1.0" ?>
<KVSML><Object type="UnstructuredVolumeObject">
 <UnstructuredVolumeObject cell_type="{name}">
  <Node nnodes="{len(pts)}">
   <Value veclen="2" label="grad"><DataArray type="double">{" ".join(["1, 2"] * len(pts))}
   </DataArray></Value>
   <Coord><DataArray type="float">{coords}</DataArray></Coord>
  </Node>
  <Cell ncells="1"><Connection>
   <DataArray type="uint" file="conn.dat" format="binary" endian="little"/>
  </Connection></Cell>
 </UnstructuredVolumeObject></Object></KVSML>""")
    mesh = read(tmp_path / f"{kind}.kvsml")
    assert mesh.cell_type_counts() == {ctype.name: 1}
    assert vtk_cell_ok(ctype, mesh.points[mesh.connectivity])
    assert mesh.point_data["grad"].shape == (len(pts), 2)


def test_avs_ucd_mixed_types_skips_surface_cells(tmp_path):
    pts = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 1)]
    path = tmp_path / "mixed.ucd"
    write_avs(path, pts, [("tri", [1, 2, 3]), ("tet", [1, 2, 4, 3]), ("line", [1, 5]),
                          ("pt", [5]), ("quad", [1, 2, 5, 3]), ("tet", [2, 3, 4, 5])],
              cell_data={"c": np.arange(6.0)})
    mesh = quiet_read(path)
    assert mesh.cell_type_counts() == {"TETRA": 2}
    assert mesh.skipped == {"triangle": 1, "line": 1, "vertex": 1, "quad": 1}
    assert mesh.cell_data["c"].tolist() == [1.0, 5.0]  # data follow the kept cells
    assert vtk_cell_ok(CellType.TETRA, mesh.points[mesh.connectivity[:4]])


def test_avs_ucd_errors_name_the_file(tmp_path):
    path = tmp_path / "bad.inp"
    write_avs(path, [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)], [("tet", [1, 2, 3, 9])])
    with pytest.raises(FormatError, match=r"bad\.inp: .*node 9"):
        read(path)
    write_avs(path, [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)], [("tet", [1, 2, 3])])
    with pytest.raises(FormatError, match=r"bad\.inp"):
        read(path)


def test_inp_is_told_apart_by_content(tmp_path):
    avs = tmp_path / "a.inp"
    write_avs(avs, KVS_CELLS["tet"][1], [("tet", [1, 2, 3, 4])])
    assert sniff(avs) == "avs"
    abq = tmp_path / "b.inp"
    meshio.write(abq, meshio.Mesh(VTK_HEX, [("hexahedron", np.arange(8)[None])]),
                 file_format="abaqus")
    assert sniff(abq) == "abaqus"
    mesh = read(abq)
    assert mesh.cell_type_counts() == {"HEXAHEDRON": 1}
    assert vtk_cell_ok(CellType.HEXAHEDRON, mesh.points[mesh.connectivity])
    neither = tmp_path / "c.inp"
    neither.write_text("hello world\n")
    with pytest.raises(FormatError, match=r"c\.inp: neither an AVS UCD"):
        read(neither)


# --- legacy VTK details -----------------------------------------------------------------------

LEGACY = """# vtk DataFile Version 4.2
hand-written

ASCII
DATASET UNSTRUCTURED_GRID
FIELD FieldData 1
TIME 1 1 double
0.5
POINTS 9 float
0 0 0  1 0 0  1 1 0  0 1 0
0 0 1  1 0 1  1 1 1  0 1 1
2 2 2
METADATA
INFORMATION 0

CELLS 3 16
8 0 1 3 2 4 5 7 6
3 0 1 8
2 6 8
CELL_TYPES 3
11 5 3
CELL_DATA 3
SCALARS id%20number int 1
LOOKUP_TABLE default
10 20 30
POINT_DATA 9
SCALARS temp double 1
LOOKUP_TABLE default
0 1 2 3 4 5 6 7 8
VECTORS flow float
0 0 1  0 0 1  0 0 1  0 0 1  0 0 1  0 0 1  0 0 1  0 0 1  0 0 1
FIELD extra 2
vtkGhostType 1 9 unsigned_char
0 0 0 0 0 0 0 0 1
other 2 4 double
1 2 3 4 5 6 7 8
"""


def test_legacy_vtk_ascii_details(tmp_path):
    path = tmp_path / "hand.vtk"
    path.write_text(LEGACY)
    mesh = quiet_read(path)
    assert mesh.cell_type_counts() == {"HEXAHEDRON": 1}  # the voxel, reordered
    assert mesh.skipped == {"triangle": 1, "line": 1}
    assert vtk_cell_ok(CellType.HEXAHEDRON, mesh.points[mesh.connectivity])
    assert mesh.cell_data["id number"].tolist() == [10]
    assert mesh.point_data["temp"].tolist() == list(range(9))
    assert mesh.point_data["flow"].shape == (9, 3)
    assert mesh.point_data["vtkGhostType"].tolist() == [0] * 8 + [1]
    assert "other" not in mesh.point_data  # 4 tuples, not one per point


def test_legacy_vtk_wrong_counts(tmp_path):
    path = tmp_path / "bad.vtk"
    path.write_text(LEGACY.replace("CELL_TYPES 3\n11 5 3", "CELL_TYPES 2\n11 5"))
    with pytest.raises(FormatError, match=r"bad\.vtk: .*CELL_TYPES has 2 entries for 3 cells"):
        read(path)
    path.write_text(LEGACY.replace("CELLS 3 16", "CELLS 3 17"))
    with pytest.raises(FormatError, match=r"bad\.vtk"):
        read(path)
    path.write_text(LEGACY.replace("DATASET UNSTRUCTURED_GRID", "DATASET POLYDATA"))
    with pytest.raises(FormatError, match=r"POLYDATA is not supported"):
        read(path)


# --- round trips through meshio's writers ----------------------------------------------------

NODES = {"tetra": 4, "hexahedron": 8, "wedge": 6, "pyramid": 5, "tetra10": 10,
         "hexahedron20": 20, "triangle": 3, "quad": 4, "line": 2, "vertex": 1}
VOLUME = ["tetra", "hexahedron", "wedge", "pyramid", "tetra10", "hexahedron20"]


def sample_meshio(types, seed=0, n_points=50, point_data=True, cell_data=True):
    rng = np.random.default_rng(seed)
    points = rng.random((n_points, 3))
    cells = [meshio.CellBlock(t, np.array([rng.permutation(n_points)[:NODES[t]]
                                           for _ in range(2 + i)]))
             for i, t in enumerate(types)]
    pdata = {"s": rng.random(n_points), "v": rng.random((n_points, 3))} if point_data else {}
    cdata = {"c": [rng.random(len(b.data)) for b in cells]} if cell_data else {}
    return meshio.Mesh(points, cells, point_data=pdata, cell_data=cdata)


def assert_same(got, ref, fields=True):
    np.testing.assert_allclose(got.points, ref.points)
    np.testing.assert_array_equal(got.cell_types, ref.cell_types)
    np.testing.assert_array_equal(got.offsets, ref.offsets)
    np.testing.assert_array_equal(got.connectivity, ref.connectivity)
    if fields:
        for name, arr in ref.point_data.items():
            np.testing.assert_allclose(got.point_data[name], arr, err_msg=name)
        for name, arr in ref.cell_data.items():
            np.testing.assert_allclose(got.cell_data[name], arr, err_msg=name)


ROUND_TRIPS = {
    "vtu-ascii": (".vtu", dict(file_format="vtu", binary=False)),
    "vtu-binary": (".vtu", dict(file_format="vtu", binary=True, compression=None)),
    "vtu-zlib": (".vtu", dict(file_format="vtu", binary=True, compression="zlib")),
    "vtu-lzma": (".vtu", dict(file_format="vtu", binary=True, compression="lzma")),
    "vtk51-ascii": (".vtk", dict(file_format="vtk", binary=False)),
    "vtk51-binary": (".vtk", dict(file_format="vtk", binary=True)),
    "vtk42-ascii": (".vtk", dict(fmt_version="4.2", binary=False)),
    "vtk42-binary": (".vtk", dict(fmt_version="4.2", binary=True)),
}


@pytest.mark.parametrize("case", list(ROUND_TRIPS))
def test_round_trip_vtk_formats(tmp_path, case):
    ext, kw = ROUND_TRIPS[case]
    m = sample_meshio(VOLUME + ["triangle", "vertex"])
    path = tmp_path / f"mesh{ext}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if "fmt_version" in kw:
            meshio.vtk.write(path, m, **kw)
        else:
            meshio.write(path, m, **kw)
    got = quiet_read(path)
    assert got.skipped == {"triangle": 8, "vertex": 9}
    assert_same(got, from_meshio_quiet(m))


def from_meshio_quiet(m, source="<ref>"):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return from_meshio(m, source)


@pytest.mark.parametrize("file_format,binary", [("gmsh22", False), ("gmsh22", True),
                                                ("gmsh", False), ("gmsh", True)])
@pytest.mark.parametrize("ctype", VOLUME)
def test_round_trip_gmsh(tmp_path, file_format, binary, ctype):
    # meshio's ASCII gmsh writer prints numpy 2 scalars as "np.float64(...)" in NodeData, and
    # its 4.1 writer needs entity data for several cell types: one type a file, fields binary.
    m = sample_meshio([ctype], point_data=binary, cell_data=False)
    path = tmp_path / "mesh.msh"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        meshio.write(path, m, file_format=file_format, binary=binary)
    got = quiet_read(path)
    assert_same(got, from_meshio_quiet(m), fields=False)
    for name in m.point_data:
        np.testing.assert_allclose(got.point_data[name], m.point_data[name])
    assert "gmsh:geometrical" in got.cell_data


def test_round_trip_gmsh_mixed_with_surface_cells(tmp_path):
    m = sample_meshio(["tetra", "hexahedron20", "triangle"], point_data=False, cell_data=False)
    m.cell_data = {"gmsh:physical": [np.full(len(b.data), i + 1) for i, b in enumerate(m.cells)],
                   "gmsh:geometrical": [np.full(len(b.data), 1) for b in m.cells]}
    path = tmp_path / "mixed.msh"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        meshio.write(path, m, file_format="gmsh22", binary=False)
    got = quiet_read(path)
    assert got.skipped == {"triangle": 4}
    assert got.cell_data["gmsh:physical"].tolist() == [1, 1, 2, 2, 2]
    assert_same(got, from_meshio_quiet(m), fields=False)


def test_round_trip_abaqus(tmp_path):
    m = sample_meshio([t for t in VOLUME if t != "pyramid"] + ["triangle"], point_data=False,
                      cell_data=False)  # meshio's Abaqus writer has no pyramid, no fields
    path = tmp_path / "mesh.inp"
    meshio.write(path, m, file_format="abaqus")
    got = quiet_read(path)
    assert got.skipped == {"triangle": 7}
    assert_same(got, from_meshio_quiet(m), fields=False)


def test_round_trip_avs_ucd_through_meshio(tmp_path):
    # meshio writes AVS UCD (.avs) with its own node-order conversion: an independent writer.
    types = ["tetra", "hexahedron", "pyramid", "wedge"]
    rng = np.random.default_rng(3)
    blocks, points = [], []
    for t, cell in zip(types, [VTK_TET, VTK_HEX, VTK_PYRAMID, VTK_WEDGE]):
        ctype = {"tetra": CellType.TETRA, "hexahedron": CellType.HEXAHEDRON,
                 "pyramid": CellType.PYRAMID, "wedge": CellType.WEDGE}[t]
        base = sum(len(p) for p in points)
        points.append(cell * rng.uniform(0.5, 2.0) + rng.random(3))
        order = np.arange(len(cell)) if ctype != CellType.WEDGE else np.array([0, 2, 1, 3, 5, 4])
        blocks.append(meshio.CellBlock(t, (base + order)[None]))
    m = meshio.Mesh(np.vstack(points), blocks, point_data={"f": np.arange(23.0)})
    path = tmp_path / "mesh.avs"
    meshio.write(path, m, file_format="avsucd")
    target = tmp_path / "mesh.inp"
    shutil.copy(path, target)
    got = read(target)
    assert got.cell_type_counts() == {"TETRA": 1, "HEXAHEDRON": 1, "PYRAMID": 1, "WEDGE": 1}
    for i, ctype in enumerate(got.cell_types):
        nodes = got.connectivity[got.offsets[i]:got.offsets[i + 1]]
        assert vtk_cell_ok(ctype, got.points[nodes]), CellType(ctype).name
    np.testing.assert_array_equal(got.point_data["f"], np.arange(23.0))


XDMF_CASES = [[t] for t in VOLUME] + [["tetra", "hexahedron", "wedge", "pyramid"]]


@pytest.mark.parametrize("data_format", ["XML", "HDF"])
@pytest.mark.parametrize("types", XDMF_CASES, ids=["-".join(t) for t in XDMF_CASES])
def test_round_trip_xdmf(tmp_path, types, data_format):
    # meshio's XDMF reader and writer need h5py whatever the data format; its reader does not
    # know the mixed-topology code of a quadratic tetrahedron (38), so those go one type a file.
    pytest.importorskip("h5py")
    m = sample_meshio(types)
    path = tmp_path / "mesh.xdmf"
    meshio.write(path, m, file_format="xdmf", data_format=data_format)
    # pbvr reads an XDMF Wedge in VTK's node order, as VTK's XDMF reader does (meshio writes
    # its own wedges, oriented as gmsh's, unchanged; these random ones have no orientation):
    # the reference takes the wedges' nodes as written.
    as_written = meshio.Mesh(m.points, [meshio.CellBlock(b.type, b.data[:, [0, 2, 1, 3, 5, 4]]
                                                         if b.type == "wedge" else b.data)
                                        for b in m.cells],
                             point_data=m.point_data, cell_data=m.cell_data)
    assert_same(quiet_read(path), from_meshio_quiet(as_written))


def test_xdmf_wedges_of_meshio_are_turned_to_vtk_order(tmp_path):
    """Valid wedges written by meshio (its order: the normal of the triangle (0, 1, 2) points
    into the cell) are inverted as VTK takes XDMF wedges; pbvr turns a grid whose wedges are
    all so, and gives the cells their VTK orientation."""
    pytest.importorskip("h5py")
    wedge = np.array([(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (0, 1, 1)], float)
    pts = np.vstack([wedge, wedge + (2, 0, 0)])
    m = meshio.Mesh(pts, [meshio.CellBlock("wedge", np.array([[0, 1, 2, 3, 4, 5],
                                                                [6, 7, 8, 9, 10, 11]]))])
    path = tmp_path / "wedges.xdmf"
    meshio.write(path, m, file_format="xdmf")
    got = quiet_read(path)
    assert_same(got, from_meshio_quiet(m), fields=False)
    for c in range(2):
        assert vtk_cell_ok(CellType.WEDGE, got.points[got.connectivity[6 * c:6 * c + 6]])


def test_xdmf_without_h5py_says_so(tmp_path):
    try:
        import h5py  # noqa: F401
        pytest.skip("h5py is installed")
    except ImportError:
        pass
    path = tmp_path / "mesh.xdmf"
    path.write_text('<?xml version="1.0"?><Xdmf Version="3.0"><Domain><Grid Name="g">'
                    '<Topology TopologyType="Tetrahedron" NumberOfElements="1">'
                    '<DataItem Dimensions="1 4" Format="XML">0 1 2 3</DataItem></Topology>'
                    '<Geometry GeometryType="XYZ"><DataItem Dimensions="4 3" Format="HDF">'
                    'mesh.h5:/geometry</DataItem></Geometry></Grid></Domain></Xdmf>')
    (tmp_path / "mesh.h5").write_bytes(b"")
    with pytest.raises(FormatError, match=r"mesh\.xdmf: reading this file needs the h5py"):
        read(path)


def test_exodus_without_netcdf4_says_so(tmp_path):
    try:
        import netCDF4  # noqa: F401
        pytest.skip("netCDF4 is installed")
    except ImportError:
        pass
    path = tmp_path / "mesh.exo"
    path.write_bytes(b"CDF\x01" + bytes(100))
    with pytest.raises(FormatError, match=r"mesh\.exo: reading Exodus II files needs the "
                                          r"netCDF4 package"):
        read(path)


def test_exodus_node_orders(tmp_path):
    pytest.importorskip("netCDF4")
    # Exodus II lists the hexahedron's vertical mid-edge nodes before the top ones; its wedge
    # is gmsh's (meshio's) wedge.
    cells = {"hexahedron20": VTK_CELLS[CellType.QUADRATIC_HEXAHEDRON][np.r_[0:12, 16:20, 12:16]],
             "tetra10": VTK_CELLS[CellType.QUADRATIC_TETRA], "tetra": VTK_TET,
             "hexahedron": VTK_HEX, "wedge": VTK_WEDGE[[0, 2, 1, 3, 5, 4]],
             "pyramid": VTK_PYRAMID}
    for name, pts in cells.items():
        path = tmp_path / f"{name}.exo"
        meshio.write(path, meshio.Mesh(pts, [(name, np.arange(len(pts))[None])]))
        mesh = quiet_read(path)
        assert mesh.n_cells == 1
        assert vtk_cell_ok(mesh.cell_types[0], mesh.points[mesh.connectivity]), name


def test_vtk_ghost_and_original_id_arrays_are_kept(tmp_path):
    m = sample_meshio(["tetra", "hexahedron"], point_data=False, cell_data=False)
    m.point_data = {"vtkOriginalPointIds": np.arange(len(m.points), dtype=np.int64)}
    m.cell_data = {"vtkGhostType": [np.zeros(2, np.uint8), np.array([0, 1, 1], np.uint8)],
                   "vtkOriginalCellIds": [np.arange(2), np.arange(2, 5)]}
    path = tmp_path / "ghost.vtu"
    meshio.write(path, m)
    got = read(path)
    assert got.cell_data["vtkGhostType"].tolist() == [0, 0, 0, 1, 1]
    assert got.cell_data["vtkOriginalCellIds"].tolist() == [0, 1, 2, 3, 4]
    assert got.point_data["vtkOriginalPointIds"].tolist() == list(range(len(m.points)))


# --- from_meshio / from_pyvista ---------------------------------------------------------------

def test_from_meshio_converts_wedges_pads_2d_and_counts_skipped():
    wedge_gmsh_order = np.array([(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1),
                                 (0, 1, 1)], float)
    m = meshio.Mesh(wedge_gmsh_order, [("wedge", np.arange(6)[None]),
                                       ("triangle", np.array([[0, 1, 2], [3, 4, 5]]))],
                    cell_data={"c": [np.array([5.0]), np.array([1.0, 2.0])]})
    with pytest.warns(pbvr.PbvrWarning, match="skipped 2 cells"):
        mesh = from_meshio(m, "w")
    assert mesh.skipped == {"triangle": 2}
    assert vtk_cell_ok(CellType.WEDGE, mesh.points[mesh.connectivity])
    assert mesh.cell_data["c"].tolist() == [5.0]
    flat = meshio.Mesh(np.array([(0, 0), (1, 0), (0, 1)], float), [("triangle", [[0, 1, 2]])])
    mesh = from_meshio_quiet(flat)
    assert mesh.points.shape == (3, 3) and not mesh.points[:, 2].any() and mesh.n_cells == 0


def test_from_meshio_joins_cell_data_over_kept_blocks():
    m = sample_meshio(["tetra", "triangle", "hexahedron"])
    m.cell_data["partial"] = [np.ones(2), np.ones(3), None]
    mesh = from_meshio_quiet(m)
    assert mesh.cell_type_counts() == {"TETRA": 2, "HEXAHEDRON": 4}
    np.testing.assert_array_equal(mesh.cell_data["c"],
                                  np.concatenate([m.cell_data["c"][0], m.cell_data["c"][2]]))
    assert "partial" not in mesh.cell_data


def test_from_pyvista():
    pv = pytest.importorskip("pyvista")
    grid = pv.UnstructuredGrid({CellType.HEXAHEDRON: np.arange(8)[None],
                                5: np.array([[0, 1, 2]])}, VTK_HEX)
    grid.point_data["f"] = np.arange(8.0)
    grid.cell_data["c"] = np.array([1.0, 2.0])
    with pytest.warns(pbvr.PbvrWarning):
        mesh = pbvr.io.from_pyvista(grid)
    assert mesh.cell_type_counts() == {"HEXAHEDRON": 1} and mesh.skipped == {"triangle": 1}
    assert mesh.cell_data["c"].tolist() == [1.0]
    np.testing.assert_array_equal(mesh.point_data["f"], np.arange(8.0))


def test_pbvr_does_not_import_pyvista():
    import subprocess
    import sys
    code = "import sys, pbvr, pbvr.io; assert 'pyvista' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


# --- dispatch ---------------------------------------------------------------------------------

def test_unknown_extension_lists_supported(tmp_path):
    path = tmp_path / "mesh.foo"
    path.write_text("x")
    with pytest.raises(FormatError) as info:
        read(path)
    message = str(info.value)
    assert "mesh.foo" in message and "\n" not in message
    for ext in (".vtu", ".vtk", ".msh", ".xdmf", ".xmf", ".e", ".exo", ".ex2", ".inp", ".ucd",
                ".kvsml", ".xyz", ".p3d"):
        assert ext in message


def test_plot3d_options_refused_for_unstructured_files(tmp_path):
    path = tmp_path / "a.inp"
    write_avs(path, KVS_CELLS["tet"][1], [("tet", [1, 2, 3, 4])])
    with pytest.raises(OptionError):
        read(path, tetrahedra=True)
    with pytest.raises(OptionError):
        read(path, q=tmp_path / "q.bin")


# --- bad input --------------------------------------------------------------------------------

def real_files():
    files = [v[0] for v in REAL.values()]
    return [f for f in files if f.exists()]


def copy_real(src: Path, directory: Path) -> Path:
    """A copy of ``src`` in ``directory`` (with the KVSML data files it names)."""
    target = directory / src.name
    shutil.copy(src, target)
    if src.suffix == ".kvsml":
        for dat in src.parent.glob(src.stem + "_*.dat"):
            shutil.copy(dat, directory / dat.name)
    return target


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang()


def assert_clean(path: Path):
    """Reading ``path`` gives a Mesh or a one-line pbvr error naming the file; within 20 s."""
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(20)
    try:
        mesh = quiet_read(path)
    except Hang:
        pytest.fail(f"{path.name}: reading hung for 20 s")
    except PbvrError as e:
        assert isinstance(e, (FormatError, MeshError)), type(e)
        message = str(e)
        assert str(path) in message and "\n" not in message, message
        return None
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert isinstance(mesh, pbvr.Mesh) and isinstance(mesh.skipped, dict)
    return mesh


@needs_data
@pytest.mark.parametrize("name", list(REAL))
def test_truncated_and_garbage_copies_raise_format_errors(tmp_path, name):
    src = REAL[name][0]
    data = src.read_bytes()
    target = copy_real(src, tmp_path)
    for fraction in (0.0, 0.1, 0.5, 0.9):
        target.write_bytes(data[:int(len(data) * fraction)])
        with pytest.raises((FormatError, MeshError)) as info:
            quiet_read(target)
        assert str(target) in str(info.value) and "\n" not in str(info.value)
    rng = np.random.default_rng(7)
    for garbage in (rng.integers(0, 256, 4096, dtype=np.uint8).tobytes(),
                    b"\x00" * 1000, "lorem ipsum dolor\n".encode() * 50, data[:200] + bytes(
                        rng.integers(0, 256, 5000, dtype=np.uint8))):
        target.write_bytes(garbage)
        with pytest.raises((FormatError, MeshError)) as info:
            quiet_read(target)
        assert str(target) in str(info.value) and "\n" not in str(info.value)


@needs_data
def test_kvsml_missing_or_short_data_file(tmp_path):
    target = copy_real(SPX / "spx.kvsml", tmp_path)
    coord = tmp_path / "spx_coord.dat"
    coord.write_bytes(coord.read_bytes()[:1000])
    with pytest.raises(FormatError, match=r"spx\.kvsml: coordinates: \d+ values, expected 8688"):
        read(target)
    coord.unlink()
    with pytest.raises(FormatError, match=r"spx\.kvsml: coordinates: cannot read its data file"):
        read(target)


def mutations(data: bytes, seed: int, n: int = 30):
    """``n`` seeded mutations of ``data``: byte flips, truncations, duplicated chunks."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        buf = bytearray(data)
        kind = k % 3
        if kind == 0:
            for pos in rng.integers(0, len(buf), int(rng.integers(1, 20))):
                buf[pos] = int(rng.integers(0, 256))
        elif kind == 1:
            buf = buf[:int(rng.integers(0, len(buf)))]
        else:
            a = int(rng.integers(0, len(buf)))
            b = min(len(buf), a + int(rng.integers(1, 4096)))
            at = int(rng.integers(0, len(buf)))
            buf[at:at] = buf[a:b]
        yield bytes(buf)


def fuzz_sources(tmp_path):
    out = real_files()
    m = sample_meshio(VOLUME + ["triangle"], point_data=False, cell_data=False)
    for name, kw in (("g22.msh", dict(file_format="gmsh22", binary=False)),
                     ("g22b.msh", dict(file_format="gmsh22", binary=True)),
                     ("abq.inp", dict(file_format="abaqus"))):
        mesh = m if "abq" not in name else meshio.Mesh(m.points, [c for c in m.cells
                                                                  if c.type != "pyramid"])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            meshio.write(tmp_path / name, mesh, **kw)
        out.append(tmp_path / name)
    return out


def test_fuzzed_files_give_a_mesh_or_a_clean_error(tmp_path):
    (tmp_path / "src").mkdir()
    sources = fuzz_sources(tmp_path / "src")
    work = tmp_path / "work"
    work.mkdir()
    outcomes = {"mesh": 0, "error": 0}
    for i, src in enumerate(sources):
        data = src.read_bytes()
        target = copy_real(src, work)
        for mutated in mutations(data, seed=i):
            target.write_bytes(mutated)
            outcomes["mesh" if assert_clean(target) is not None else "error"] += 1
    assert outcomes["error"] > 0 and sum(outcomes.values()) == 30 * len(sources)
