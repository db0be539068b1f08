"""EnSight Gold cases through VTK (vtkGenericEnSightReader), written here after the EnSight
Gold format (ASCII and C binary geometry and variable files): several parts of tetrahedra,
hexahedra, pyramids, prisms and an ``nfaced`` polyhedron, a surface part (``quad4``) without
variables, per-node and per-element scalars and vectors. The per-element values are those of
each element's number, so a value carried to the wrong cell shows; the polyhedron, which pbvr
splits, must give its value to every piece."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.errors import PbvrError

vtk = pytest.importorskip("vtk", reason="VTK is not installed (pip install pbvr[vtk])")

CUBE = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
#: EnSight hexa8 (as VTK's hexahedron): bottom counter-clockwise, then the top.
HEXA8 = [0, 1, 3, 2, 4, 5, 7, 6]
#: The cube's faces, counter-clockwise seen from outside (points x + 2y + 4z).
CUBE_FACES = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]


def parts():
    """``[(description, points, [(element type, connectivity 1-based | faces), ...]), ...]``."""
    p1 = np.vstack([CUBE, [[0, 0, 2]]])
    p2 = np.vstack([CUBE + [3, 0, 0], [[3.5, 0.5, 1.5]], CUBE + [5, 0, 0]])
    p3 = np.array([(8, 0, 0), (9, 0, 0), (8, 1, 0), (8, 0, 1), (9, 0, 1), (8, 1, 1)], float)
    wall = CUBE[:4] + [0, 0, -1]
    return [
        ("fluid", p1, [("hexa8", np.array([HEXA8]) + 1), ("tetra4", np.array([[5, 6, 7, 9]]))]),
        ("mixed", p2, [("pyramid5", np.array([[5, 6, 8, 7, 9]])),
                       ("nfaced", [[[10 + v for v in f] for f in CUBE_FACES]])]),
        ("wall", wall, [("quad4", np.array([[1, 2, 4, 3]]))]),
        ("prism", p3, [("penta6", np.array([[1, 2, 3, 4, 5, 6]]))]),
    ]


class _Out:
    """The records of one EnSight Gold file: 80-character strings, int32 and float32 values
    (C binary), or lines (ASCII: integers in 10 columns, reals in 12)."""

    def __init__(self, binary: bool):
        self.binary = binary
        self.parts: list = []

    def s(self, text):
        self.parts.append(text.encode().ljust(80, b"\0")[:80] if self.binary else text + "\n")

    def i(self, values, per_line=1):
        v = np.asarray(values, np.int64).reshape(-1, per_line)
        self.parts.append(v.astype("<i4").tobytes() if self.binary else
                          "".join("".join(f"{x:10d}" for x in row) + "\n" for row in v))

    def f(self, values):
        v = np.asarray(values, np.float64).reshape(-1)
        self.parts.append(v.astype("<f4").tobytes() if self.binary else
                          "".join(f"{x:12.5e}\n" for x in v))

    def bytes(self):
        return b"".join(p if isinstance(p, bytes) else p.encode() for p in self.parts)


def element_value(part: int, block: int, element: int) -> float:
    return 100.0 * part + 10.0 * block + element + 1


def node_scalar(x):
    return x[:, 0] + 2 * x[:, 1] + 3 * x[:, 2]


def node_vector(x):
    return np.column_stack([x[:, 1], x[:, 2], -x[:, 0]])


def write_case(folder, binary: bool, name="flow"):
    """The case ``folder/name.case`` with the parts above: geometry, ``p`` (scalar per node),
    ``u`` (vector per node), ``rho`` (scalar per element) and ``vel`` (vector per element:
    ``rho, rho + 1000, rho + 2000``); the wall part has no variables."""
    folder.mkdir(parents=True, exist_ok=True)
    g = _Out(binary)
    if binary:
        g.s("C Binary")
    for line in ("pbvr test case", "geometry", "node id off", "element id off"):
        g.s(line)
    for k, (desc, pts, blocks) in enumerate(parts()):
        g.s("part")
        g.i([k + 1])
        g.s(desc)
        g.s("coordinates")
        g.i([len(pts)])
        for a in range(3):
            g.f(pts[:, a])
        for etype, conn in blocks:
            g.s(etype)
            g.i([len(conn)])
            if etype == "nfaced":
                g.i([len(c) for c in conn])
                g.i([len(f) for c in conn for f in c])
                for c in conn:
                    for f in c:
                        g.i(f, len(f))
            else:
                g.i(conn, conn.shape[1])
    (folder / f"{name}.geo").write_bytes(g.bytes())

    def variable(var, components, per_node):
        out = _Out(binary)
        out.s(f"{var} values")
        for k, (_, pts, blocks) in enumerate(parts()):
            if blocks[0][0] == "quad4":
                continue  # the wall part carries no variables
            out.s("part")
            out.i([k + 1])
            if per_node:
                out.s("coordinates")
                v = node_scalar(pts)[:, None] if components == 1 else node_vector(pts)
                for a in range(components):
                    out.f(v[:, a])
                continue
            for b, (etype, conn) in enumerate(blocks):
                out.s(etype)
                v = np.array([element_value(k, b, e) for e in range(len(conn))])
                for a in range(components):
                    out.f(v + 1000.0 * a)
        (folder / f"{name}.{var}").write_bytes(out.bytes())

    variable("p", 1, True)
    variable("u", 3, True)
    variable("rho", 1, False)
    variable("vel", 3, False)
    case = folder / f"{name}.case"
    case.write_text("FORMAT\ntype: ensight gold\n\nGEOMETRY\n"
                    f"model: {name}.geo\n\nVARIABLE\n"
                    f"scalar per node: p {name}.p\nvector per node: u {name}.u\n"
                    f"scalar per element: rho {name}.rho\n"
                    f"vector per element: vel {name}.vel\n")
    return case


def _tet(a, b, c, d):
    return np.dot(b - a, np.cross(c - a, d - a)) / 6


#: Tetrahedral splits (VTK node orders) for the volumes of the cells pbvr makes.
SPLITS = {int(pbvr.CellType.TETRA): [(0, 1, 2, 3)],
          int(pbvr.CellType.PYRAMID): [(0, 1, 2, 4), (0, 2, 3, 4)],
          int(pbvr.CellType.WEDGE): [(0, 1, 2, 3), (1, 2, 3, 4), (2, 3, 4, 5)],
          int(pbvr.CellType.HEXAHEDRON): [(0, 1, 3, 4), (1, 2, 3, 6), (1, 3, 4, 6), (3, 4, 6, 7),
                                          (1, 4, 5, 6)]}


def volumes(mesh):
    out = []
    for c in range(mesh.n_cells):
        x = mesh.points[mesh.connectivity[mesh.offsets[c]:mesh.offsets[c + 1]]]
        out.append(sum(_tet(*x[list(t)]) for t in SPLITS[int(mesh.cell_types[c])]))
    return np.abs(np.array(out))


def read_with_vtk(case):
    r = vtk.vtkGenericEnSightReader()
    r.SetCaseFileName(str(case))
    r.ReadAllVariablesOn()
    r.Update()
    return r.GetOutput()


@pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
def test_per_node_and_per_element_variables(tmp_path, binary):
    case = write_case(tmp_path / "case", binary)
    with pytest.warns(pbvr.PbvrWarning, match=r"skipped 1 cells .*\(1 quad\)"):
        mesh = pbvr.read(case)
    assert set(mesh.cell_data) == {"rho", "vel"} and set(mesh.point_data) == {"p", "u"}
    counts = mesh.cell_type_counts()
    assert counts["HEXAHEDRON"] == 1 and counts["TETRA"] == 1 and counts["WEDGE"] == 1
    assert counts["PYRAMID"] >= 1 + 6  # the pyramid and the polyhedron's pieces
    # Each element's value on its cells; the pieces of the polyhedron fill its unit volume.
    rho = mesh.cell_data["rho"]
    vol = volumes(mesh)
    expected = {element_value(0, 0, 0): 1.0, element_value(0, 1, 0): 1 / 6,
                element_value(1, 0, 0): 1 / 3 * 0.5, element_value(1, 1, 0): 1.0,
                element_value(3, 0, 0): 0.5}
    assert set(np.unique(rho).tolist()) == set(expected)
    for value, v in expected.items():
        assert vol[rho == value].sum() == pytest.approx(v, rel=1e-6), value
    assert (rho == element_value(1, 1, 0)).sum() == 6
    np.testing.assert_allclose(mesh.cell_data["vel"], rho[:, None] + [0, 1000, 2000], rtol=1e-6)
    # Node values at every point, the centres pbvr added included (linear fields: exact means).
    np.testing.assert_allclose(mesh.point_data["p"], node_scalar(mesh.points), rtol=1e-5,
                               atol=1e-5)
    np.testing.assert_allclose(mesh.point_data["u"], node_vector(mesh.points), atol=1e-5)


@pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
def test_the_cells_carry_vtks_cell_values(tmp_path, binary):
    """pbvr's cells against VTK's own reading: each mesh cell has the values of the VTK cell
    it came from (``mesh.original_cells``), the volume cells of VTK's parts all there."""
    case = write_case(tmp_path / "case", binary)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        mesh = pbvr.read(case)
    out = read_with_vtk(case)
    from vtkmodules.util.numpy_support import vtk_to_numpy

    rows, types = [], []
    for i in range(out.GetNumberOfBlocks()):
        block = out.GetBlock(i)
        for c in range(block.GetNumberOfCells()):
            if block.GetCell(c).GetCellDimension() == 3:
                types.append(block.GetCellType(c))
                rows.append({n: vtk_to_numpy(block.GetCellData().GetArray(n))[c]
                             for n in ("rho", "vel")})
    assert len(rows) == 5 and np.unique(mesh.original_cells).size == 5
    assert sorted(types) == sorted([12, 10, 14, 42, 13])
    for name in ("rho", "vel"):
        want = np.array([rows[k][name] for k in mesh.original_cells])
        np.testing.assert_array_equal(mesh.cell_data[name], want.astype(mesh.cell_data[name].dtype))


def test_info_and_render(tmp_path, capsys):
    case = write_case(tmp_path / "case", True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        assert main(["info", str(case), "-q"]) == 0
        out = capsys.readouterr().out
        assert "fields: none" not in out and "rho" in out and "vel" in out
        image = tmp_path / "e.png"
        assert main(["render", str(case), "--field", "rho", "--size", "24x24",
                     "--repetitions", "2", "-q", "-o", str(image)]) == 0
    assert image.is_file()


def test_a_field_missing_on_a_volume_part_is_left_out_with_a_warning(tmp_path):
    case = write_case(tmp_path / "case", False)
    text = (tmp_path / "case" / "flow.rho").read_text()
    cut = text.index("part\n         4")  # the prism part's values removed
    (tmp_path / "case" / "flow.rho").write_text(text[:cut])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mesh = pbvr.read(case)
    messages = [str(w.message) for w in caught if issubclass(w.category, pbvr.PbvrWarning)]
    assert any("fields not on every block with volume cells left out: rho" in m
               for m in messages), messages
    assert "rho" not in mesh.cell_data and "vel" in mesh.cell_data


@pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
def test_damaged_cases_are_one_line_errors(tmp_path, binary):
    """Truncated and bit-flipped geometry and variable files: a mesh or a one-line error,
    never a traceback (VTK's reader logs its complaints; pbvr says them in one line)."""
    clean = write_case(tmp_path / "clean", binary)
    rng = np.random.default_rng(3)
    outcomes = {"error": 0, "read": 0}
    for trial in range(24):
        folder = tmp_path / f"t{trial}"
        case = write_case(folder, binary)
        target = folder / ("flow.geo" if trial % 2 == 0 else "flow.rho")
        data = bytearray(target.read_bytes())
        if trial % 3 == 0:
            data = data[:int(rng.integers(0, len(data)))]
        else:
            for _ in range(int(rng.integers(1, 4))):
                data[int(rng.integers(0, len(data)))] = int(rng.integers(0, 256))
        target.write_bytes(bytes(data))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", pbvr.PbvrWarning)
                pbvr.read(case)
            outcomes["read"] += 1
        except PbvrError as e:
            assert "\n" not in str(e) and str(case) in str(e), e
            outcomes["error"] += 1
    assert outcomes["error"] >= 4, outcomes
    assert clean.is_file()
