"""tools/make_large.py at small --scale: the paper-sized meshes' structure, read back with pbvr.

Each mesh is generated once (module fixture) into a temporary directory and read through its
.pvtu (pieces joined) and, for oral and pump, through the single-piece file as well.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pbvr
from pbvr.io.pieces import piece_files, read_pieces
from pbvr.io.plot3d import read_plot3d
from pbvr.mesh import CellType

from shared_data import DATA  # noqa: E402 (the shared datasets)
SCRIPT = Path(__file__).resolve().parents[1] / "tools" / "make_large.py"
SOURCES = {"oral": DATA / "plot3d_bluntfin" / "bluntfinxyz.bin",
           "pump": DATA / "plot3d_lox_post" / "postxyz.bin",
           "post": DATA / "plot3d_lox_post" / "postxyz.bin"}
pytestmark = pytest.mark.skipif(not all(p.exists() for p in SOURCES.values()),
                                reason=f"PLOT3D data sets not present in {DATA}")

#: name -> (scale, --single, cell type, pieces, slab axis, fields (name, components))
CASES = {
    "oral": (0.002, True, CellType.HEXAHEDRON, 16, 0,
             (("density", 1), ("energy", 1), ("momentum", 3))),
    "pump": (0.002, True, CellType.QUADRATIC_TETRA, 32, 1, (("energy", 1), ("momentum", 3))),
    "post": (0.002, False, CellType.TETRA, 32, 1, (("energy", 1),)),
}
#: VTK quadratic tetrahedron: nodes 4..9 are the midpoints of these vertex pairs.
QTET_EDGES = ((0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3))


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """name -> (output dir, its JSON); the three meshes generated once."""
    out = {}
    for name, (scale, single, *_rest) in CASES.items():
        d = tmp_path_factory.mktemp(name)
        cmd = [sys.executable, str(SCRIPT), name, str(d), "--scale", str(scale),
               "--data", str(DATA)] + (["--single"] if single else [])
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr
        assert f"piece {CASES[name][3]}/{CASES[name][3]}:" in run.stderr
        assert "written in" in run.stderr.splitlines()[-1]
        out[name] = (d, json.loads((d / f"{name}.json").read_text()))
    return out


@pytest.fixture(scope="module")
def joined(made):
    return {name: pbvr.read(d / f"{name}.pvtu") for name, (d, _) in made.items()}


def expected_counts(name, info):
    """(cells, nodes) per piece from the grid, by the counting formulas."""
    kind, axis = CASES[name][2], CASES[name][4]
    out = []
    for layers in info["slab_layers"]:
        cells = list(info["grid_cells"])
        cells[axis] = layers
        hexes = int(np.prod(cells))
        if kind == CellType.QUADRATIC_TETRA:
            nodes = int(np.prod([2 * n + 1 for n in cells]))
        else:
            nodes = int(np.prod([n + 1 for n in cells]))
        out.append((hexes * (1 if kind == CellType.HEXAHEDRON else 6), nodes))
    return out


def piece_node_dims(name, info, s):
    """Node counts (i, j, k) of piece ``s``."""
    cells = list(info["grid_cells"])
    cells[CASES[name][4]] = info["slab_layers"][s]
    step = 2 if CASES[name][2] == CellType.QUADRATIC_TETRA else 1
    return tuple(step * n + 1 for n in cells)


@pytest.mark.parametrize("name", list(CASES))
def test_counts_pieces_and_types(made, joined, name):
    d, info = made[name]
    _, _, kind, pieces, axis, fields = CASES[name]
    mesh = joined[name]
    assert info["pieces"] == pieces == mesh.pieces == len(piece_files(d / f"{name}.pvtu"))
    assert info["slab_axis"] == "ijk"[axis]
    assert sum(info["slab_layers"]) == info["grid_cells"][axis]
    assert max(info["slab_layers"]) - min(info["slab_layers"]) <= 1
    counts = expected_counts(name, info)
    assert [c for c, _ in counts] == info["piece_cells"]
    assert [n for _, n in counts] == info["piece_nodes"]
    assert mesh.n_cells == info["cells"] == sum(c for c, _ in counts)
    assert mesh.n_points == info["nodes"] == sum(n for _, n in counts)
    assert mesh.cell_type_counts() == {kind.name: info["cells"]}
    assert np.array_equal(mesh.cell_ids, np.arange(info["cells"], dtype=np.uint64))
    assert {k: np.shape(v)[1:] for k, v in mesh.point_data.items()} == \
        {f: ((c,) if c > 1 else ()) for f, c in fields}
    for p, (cells, nodes) in zip(read_pieces(d / f"{name}.pvtu"), counts):
        assert (p.n_cells, p.n_points) == (cells, nodes)
        # every node of a piece is a node of some cell (one node per vertex and per edge)
        assert np.unique(p.connectivity).size == nodes
    assert info["flipped_cells"] == 0
    if info["paper"]:
        for key in ("cells", "nodes"):
            assert info["relative_difference"][key] == pytest.approx(
                info[key] / info["paper"][key] - 1.0)
    assert not list(d.glob(".*"))  # no temporary file left


@pytest.mark.parametrize("name", list(CASES))
def test_cells_valid_and_positive(joined, name):
    mesh = joined[name]
    assert pbvr.invalid_cells(mesh) == {"degenerate": 0, "inverted": 0}
    kind = CASES[name][2]
    if kind != CellType.HEXAHEDRON:
        conn = mesh.connectivity.reshape(mesh.n_cells, kind.n_nodes)
        p = mesh.points[conn[:, :4]]
        det = np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0],
                                                               p[:, 3] - p[:, 0]))
        assert (det > 0).all()


def test_quadratic_tetra_midpoints(made, joined):
    """Nodes 4..9 lie near the middles of edges 01 12 20 03 13 23 (curved, not straight), and
    each edge of a piece has one midpoint node, shared by all its cells."""
    mesh = joined["pump"]
    conn = mesh.connectivity.reshape(-1, 10)
    pts = mesh.points
    bend = []
    for m, (a, b) in enumerate(QTET_EDGES):
        va, vb, mid = pts[conn[:, a]], pts[conn[:, b]], pts[conn[:, 4 + m]]
        length = np.linalg.norm(vb - va, axis=1)
        off = np.linalg.norm(mid - 0.5 * (va + vb), axis=1)
        assert (off < 0.2 * length).all()
        bend.append(off / length)
    assert np.concatenate(bend).max() > 1e-3  # genuinely curved cells
    d, _ = made["pump"]
    for p in read_pieces(d / "pump.pvtu"):
        c = p.connectivity.reshape(-1, 10)
        edges = np.concatenate([np.sort(c[:, list(e)], axis=1) for e in QTET_EDGES])
        mids = np.concatenate([c[:, 4 + m] for m in range(6)])
        key = edges[:, 0] * p.n_points + edges[:, 1]
        ukey, first = np.unique(key, return_inverse=True)
        owner = np.full(ukey.size, -1)
        owner[first] = mids
        assert np.array_equal(owner[first], mids)  # one midpoint per edge
        # nodes = vertices + distinct edges
        assert np.unique(c[:, :4]).size + ukey.size == p.n_points


def test_post_tetrahedra_conform(made):
    """Within a piece every triangle is shared by two tetrahedra except the slab's boundary:
    two triangles per boundary quadrilateral."""
    d, info = made["post"]
    piece = next(iter(read_pieces(d / "post.pvtu")))
    ni, nj, nk = (n - 1 for n in piece_node_dims("post", info, 0))
    tets = np.sort(piece.connectivity.reshape(-1, 4), axis=1)
    faces = np.concatenate([tets[:, [0, 1, 2]], tets[:, [0, 1, 3]], tets[:, [0, 2, 3]],
                            tets[:, [1, 2, 3]]])
    _, count = np.unique(faces, axis=0, return_counts=True)
    assert set(count.tolist()) == {1, 2}
    assert (count == 1).sum() == 2 * 2 * (ni * nj + nj * nk + nk * ni)


@pytest.mark.parametrize("name", ["oral", "pump"])
def test_single_file_holds_the_pieces_cells(made, joined, name):
    d, info = made[name]
    single = pbvr.read(d / f"{name}.vtu")
    pieces = joined[name]
    assert single.n_cells == pieces.n_cells and single.n_points == pieces.n_points
    assert np.array_equal(single.cell_types, pieces.cell_types)
    assert np.array_equal(single.offsets, pieces.offsets)
    # the same point coordinates and field values, cell by cell
    assert np.array_equal(single.points[single.connectivity], pieces.points[pieces.connectivity])
    for f in pieces.point_data:
        assert np.array_equal(single.point_data[f][single.connectivity],
                              pieces.point_data[f][pieces.connectivity])


@pytest.mark.parametrize("name", list(CASES))
def test_fields_are_the_source_interpolated(made, name):
    """Refined nodes at whole source grid coordinates carry the source's points and values;
    the fields stay within the source's range, span most of it, and vary smoothly."""
    d, info = made[name]
    axis = CASES[name][4]
    src = read_plot3d(SOURCES[name], SOURCES[name].with_name(SOURCES[name].name.replace("xyz", "q")))
    (ni, nj, nk), = src.metadata["dims"]
    src_cells = (ni - 1, nj - 1, nk - 1)
    step = 2 if CASES[name][2] == CellType.QUADRATIC_TETRA else 1
    first, matched = 0, 0
    for s, p in enumerate(read_pieces(d / f"{name}.pvtu")):
        dims = piece_node_dims(name, info, s)
        # grid index of each node along each axis, and its source coordinate when whole
        idx = np.unravel_index(np.arange(p.n_points), dims[::-1])[::-1]
        whole = np.ones(p.n_points, bool)
        src_index = []
        for g in range(3):
            a = idx[g] + (step * first if g == axis else 0)
            n_new = step * info["grid_cells"][g]
            whole &= (a * src_cells[g]) % n_new == 0
            src_index.append(a * src_cells[g] // n_new)
        first += info["slab_layers"][s]
        sel = np.flatnonzero(whole)
        flat = src_index[0][sel] + ni * (src_index[1][sel] + nj * src_index[2][sel])
        assert np.allclose(p.points[sel], src.points[flat].astype(np.float32), rtol=0, atol=1e-5)
        for f in p.point_data:
            assert np.allclose(p.point_data[f][sel], src.point_data[f][flat].astype(np.float32),
                               rtol=1e-6, atol=1e-6)
        matched += sel.size
        # neighbours along i differ by little compared with the field's range (not noise)
        for f, values in p.point_data.items():
            v = np.asarray(values, np.float64).reshape(dims[::-1] + (-1,))
            lo, hi = np.min(src.point_data[f]), np.max(src.point_data[f])
            assert np.abs(np.diff(v, axis=2)).mean() < 0.05 * (hi - lo), f
    assert matched > 0
    for f, r in info["fields"].items():
        lo, hi = r["range"]
        slo, shi = r["source_range"]
        if r["components"] == 1:
            assert r["range_of"] == "values"
            np.testing.assert_allclose([slo, shi], [src.point_data[f].min(),
                                                    src.point_data[f].max()])
            tol = 1e-5 * max(abs(slo), abs(shi))
            assert slo - tol <= lo < hi <= shi + tol  # monotone interpolation: no overshoot
        else:  # magnitudes: each component is monotone, their combination nearly so
            assert r["range_of"] == "magnitude"
            assert 0 <= lo < hi <= 1.05 * shi
        assert hi - lo > 0.5 * (shi - slo)


def test_interface_nodes_are_duplicated(made):
    """The node plane between two slabs is in both pieces, with the same points and values."""
    d, info = made["oral"]
    pieces = list(read_pieces(d / "oral.pvtu"))
    for s in range(len(pieces) - 1):
        a, b = pieces[s], pieces[s + 1]
        da, db = piece_node_dims("oral", info, s), piece_node_dims("oral", info, s + 1)
        last = a.points.reshape(da[::-1] + (3,))[:, :, -1]
        head = b.points.reshape(db[::-1] + (3,))[:, :, 0]
        assert np.array_equal(last, head)
        ea = a.point_data["energy"].reshape(da[::-1])[:, :, -1]
        eb = b.point_data["energy"].reshape(db[::-1])[:, :, 0]
        assert np.array_equal(ea, eb)


def test_help():
    run = subprocess.run([sys.executable, str(SCRIPT), "--help"], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0
    for word in ("oral", "pump", "post", "--single", "--scale"):
        assert word in run.stdout
