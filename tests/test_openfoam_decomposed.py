"""Decomposed OpenFOAM cases: processor0, processor1, ... read as pieces, one per processor
directory in numeric order, cells numbered consecutively; the render matches the undecomposed
case holding the same cells in the same order."""

from __future__ import annotations

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.errors import FormatError
from pbvr.io.pieces import is_multi_piece, piece_files, read_piece_block
from test_openfoam import (ascii_list, block_cells, header, p_values, poly_mesh, u_values, vec,
                           write)

TIMES = (0, 0.5, 1)


def write_poly(root, points, faces, owner, neighbour, patches, first_cell, n_cells, n_total,
               times=TIMES, zones=None, boundary=None):
    """A case in ``root`` of the polyMesh given (points renumbered to those the faces use),
    with the fields p and U of global cells ``first_cell``... at ``times``; ``zones``: ``{name:
    global cells}``, written as this case's cellZones (its own cells of them, local labels);
    ``boundary``: ``{field: boundaryField entries}`` (default none)."""
    used = sorted({v for f in faces for v in f})
    renumber = {v: i for i, v in enumerate(used)}
    pts = points[used]
    faces = [[renumber[v] for v in f] for f in faces]
    mesh_dir = root / "constant" / "polyMesh"
    mesh_dir.mkdir(parents=True)
    loc = "constant/polyMesh"
    write(mesh_dir / "points", header("ascii", "vectorField", loc, "points")
          + ascii_list(pts, vec))
    write(mesh_dir / "faces", header("ascii", "faceList", loc, "faces")
          + ascii_list(faces, lambda f: f"{len(f)}(" + " ".join(map(str, f)) + ")"))
    write(mesh_dir / "owner", header("ascii", "labelList", loc, "owner") + ascii_list(owner))
    write(mesh_dir / "neighbour", header("ascii", "labelList", loc, "neighbour")
          + ascii_list(neighbour))
    entries = "".join(f"    {name}\n    {{\n        type {kind};\n        nFaces {n};\n"
                      f"        startFace {s};\n    }}\n" for name, kind, n, s in patches)
    write(mesh_dir / "boundary", header("ascii", "polyBoundaryMesh", loc, "boundary")
          + f"{len(patches)}\n(\n{entries})\n")
    if zones:
        body = ""
        for name, members in zones.items():
            local = [c - first_cell for c in members if first_cell <= c < first_cell + n_cells]
            body += (f"{name}\n{{\n    type cellZone;\n    cellLabels List<label> "
                     f"{len(local)}(" + " ".join(map(str, local)) + ");\n}\n")
        write(mesh_dir / "cellZones", header("ascii", "regIOobject", loc, "cellZones")
              + f"{len(zones)}\n(\n{body})\n")
    mine = slice(first_cell, first_cell + n_cells)
    for t in times:
        d = root / f"{t:g}"
        d.mkdir()
        p = p_values(n_total, t)[mine]
        u = u_values(n_total, t)[mine]
        for name, cls, body in (
                ("p", "volScalarField", "internalField nonuniform List<scalar> "
                 + ascii_list(list(p), lambda v: repr(float(v))) + ";\n"),
                ("U", "volVectorField", "internalField nonuniform List<vector> "
                 + ascii_list(list(u), vec) + ";\n")):
            write(d / name, header("ascii", cls, f"{t:g}", name) + "dimensions [0 0 0 0 0 0 0];\n"
                  + body + "boundaryField {\n" + (boundary or {}).get(name, "") + "\n}\n")


def decompose(faces, owner, neighbour, patches, a, b):
    """The polyMesh of cells ``a..b-1`` of a case, as decomposePar leaves it: the internal
    faces between two of them, the faces to other processors these cells own (a ``processor``
    patch), the case's boundary faces of these cells, then the faces to other processors
    owned there (a second ``processor`` patch, each face turned outwards from its cell here).
    Every cell then lists its faces in the case's order first, so it is rebuilt with the same
    node order as in the case."""
    inside = lambda c: a <= c < b  # noqa: E731
    n_int = len(neighbour)
    internal = [i for i in range(n_int) if inside(owner[i]) and inside(neighbour[i])]
    cross = [i for i in range(n_int) if inside(owner[i]) != inside(neighbour[i])]
    out_faces = [faces[i] for i in internal]
    out_owner = [owner[i] - a for i in internal]
    out_neighbour = [neighbour[i] - a for i in internal]
    owned = [i for i in cross if inside(owner[i])]
    out_patches = [("procToHigher", "processor", len(owned), len(out_faces))]
    out_faces += [faces[i] for i in owned]
    out_owner += [owner[i] - a for i in owned]
    for name, kind, n, start in patches:
        rows = [i for i in range(start, start + n) if inside(owner[i])]
        out_patches.append((name, kind, len(rows), len(out_faces)))
        out_faces += [faces[i] for i in rows]
        out_owner += [owner[i] - a for i in rows]
    taken = [i for i in cross if not inside(owner[i])]
    out_patches.append(("procToLower", "processor", len(taken), len(out_faces)))
    out_faces += [faces[i][::-1] for i in taken]
    out_owner += [neighbour[i] - a for i in taken]
    return out_faces, out_owner, out_neighbour, out_patches


def write_whole_and_decomposed(whole, dec, cuts, zones=None, boundary=None):
    """The cells of the test case as one case in ``whole`` and split at the cell numbers
    ``cuts`` into processor directories of ``dec`` (processor k holds the cells from cut k - 1
    to cut k); ``zones`` (``{name: cells}``) as cellZones of each."""
    points, cells = block_cells()
    n = len(cells)
    faces, owner, neighbour, patches = poly_mesh(points, cells)
    write_poly(whole, points, faces, owner, neighbour, patches, 0, n, n, zones=zones,
               boundary=boundary)
    bounds = [0, *cuts, n]
    for k, (a, b) in enumerate(zip(bounds, bounds[1:])):
        parts = decompose(faces, owner, neighbour, patches, a, b)
        write_poly(dec / f"processor{k}", points, *parts, a, b - a, n, zones=zones,
                   boundary=boundary)


@pytest.fixture
def cases(tmp_path):
    """(whole, decomposed): the cells of the test case in one case and split in two
    processor directories (cells 0..14, 15..30); the decomposed case also has a .foam file."""
    whole, dec = tmp_path / "whole", tmp_path / "decomposed"
    (dec / "system").mkdir(parents=True)
    (dec / "case.foam").write_text("")
    write_whole_and_decomposed(whole, dec, [15])
    return whole, dec


def test_decomposed_case_is_joined(cases):
    whole, dec = cases
    ref = pbvr.read(whole)
    mesh = pbvr.read(dec)
    assert is_multi_piece(dec) and is_multi_piece(dec / "case.foam")
    assert [p.name for p in piece_files(dec)] == ["processor0", "processor1"]
    assert mesh.n_cells == ref.n_cells == 45  # 31 cells, the polyhedron in 15 pieces
    assert mesh.pieces == 2
    np.testing.assert_array_equal(mesh.cell_types, ref.cell_types)
    np.testing.assert_array_equal(mesh.cell_ids, np.arange(45))
    np.testing.assert_allclose(mesh.cell_data["p@cells"], ref.cell_data["p@cells"])
    np.testing.assert_allclose(mesh.cell_data["U@cells"], ref.cell_data["U@cells"])
    assert mesh.metadata["processors"] == 2 and mesh.metadata["time"] == 1.0
    assert pbvr.io.time_steps(dec) == [0.0, 0.5, 1.0]
    mid = pbvr.read(dec / "case.foam", time_step=1)
    np.testing.assert_allclose(mid.cell_data["p@cells"], pbvr.read(whole, time_step=1).cell_data["p@cells"])
    assert mid.metadata["time"] == 0.5
    first = pbvr.read(dec, time_step=0)
    np.testing.assert_allclose(first.cell_data["p@cells"], 2.5 * 0 + p_values(31, 0)[
        pbvr.read(whole, time_step=0).original_cells])


def test_piece_blocks_are_processors(cases):
    whole, dec = cases
    block = read_piece_block(dec, range(1, 2), time_step=1)
    assert len(block) == 1 and block[0].source.endswith("processor1")
    assert block[0].numbered and block[0].cell_ids[0] == 0
    ref = pbvr.read(whole, time_step=1)
    np.testing.assert_allclose(block[0].cell_data["p@cells"], ref.cell_data["p@cells"][-block[0].n_cells:])


def test_render_matches_undecomposed(cases, tmp_path, capfd):
    whole, dec = cases
    common = ["--size", "48x40", "--repetitions", "3", "--seed", "5", "-q"]
    images = {}
    for name, spec in (("whole", whole), ("dir", dec), ("foam", dec / "case.foam")):
        out = tmp_path / f"{name}.png"
        assert main(["render", str(spec), *common, "-o", str(out)]) == 0, capfd.readouterr()
        images[name] = out.read_bytes()
    assert images["dir"] == images["whole"]
    assert images["foam"] == images["whole"]


def test_processors_with_other_times(cases):
    _, dec = cases
    (dec / "processor1" / "2").mkdir()
    with pytest.raises(FormatError, match=r"processor1 has other time directories than "
                                          r"processor0 \(0, 0.5, 1, 2 against 0, 0.5, 1\)"):
        pbvr.read(dec)


def test_processor_without_mesh(cases, capfd):
    _, dec = cases
    (dec / "processor2").mkdir()
    status = main(["info", str(dec)])
    err = capfd.readouterr().err
    assert status != 0 and "processor2 has no constant/polyMesh" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_processors_in_numeric_order(tmp_path):
    from pbvr.io.openfoam import processor_directories

    for k in (10, 2, 0, 1):
        (tmp_path / f"processor{k}").mkdir()
    (tmp_path / "processorX").mkdir()
    assert [p.name for p in processor_directories(tmp_path)] == \
        ["processor0", "processor1", "processor2", "processor10"]
    (tmp_path / "constant" / "polyMesh").mkdir(parents=True)  # a case of its own
    assert processor_directories(tmp_path) == []


def test_render_of_a_time_step_matches_undecomposed(cases, tmp_path, capfd):
    """`pbvr render CASE --time-step K` of the decomposed case: the same step in every
    processor, the image of the undecomposed case's step."""
    whole, dec = cases
    common = ["--field", "p", "--size", "64x48", "--repetitions", "4", "-q", "--force",
              "--time-step", "1"]
    images = []
    for spec in (whole, dec):
        out = tmp_path / f"{spec.name}-step.npy"
        assert main(["render", str(spec), *common, "-o", str(out)]) == 0, capfd.readouterr()
        images.append(np.load(out))
    np.testing.assert_array_equal(images[0], images[1])
    last = tmp_path / "last.npy"
    assert main(["render", str(dec), *common[:-2], "-o", str(last)]) == 0
    assert not np.array_equal(np.load(last), images[1]), "another step, another image"



def test_patches_of_a_decomposed_case_are_the_whole_cases(cases, tmp_path, capfd):
    """A patch of a decomposed case is the union of the processors' shares: read joined
    (``mesh.sets``) or in pieces (``--surface patch:NAME``), the same faces and the same image
    as the undecomposed case's; the faces between processors are no patch of the joined mesh."""
    from pbvr import surfaces

    whole, dec = cases

    def area(s):
        p = s.positions[s.triangles.astype(np.int64)]
        return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()

    def key(s):
        """The triangles as sorted rows of their corners' (x, y, z, value)."""
        t = s.triangles.astype(np.int64)
        corners = np.concatenate([s.positions[t], s.scalars[t][..., None].astype(np.float64)], axis=2)
        rows = np.round(np.sort(corners.view([("", corners.dtype)] * 4).reshape(t.shape), axis=1)
                        .view(corners.dtype).reshape(len(t), 12), 6)
        return sorted(map(tuple, rows))

    ref, joined = pbvr.read(whole), pbvr.read(dec)
    assert set(joined.sets["patches"]) == set(ref.sets["patches"]) == {"inlet", "walls"}
    for name in ("inlet", "walls"):
        a, b = surfaces.patch(ref, name, "p"), surfaces.patch(joined, name, "p")
        assert b.n_triangles == a.n_triangles and area(b) == pytest.approx(area(a), rel=1e-12)
        assert key(a) == key(b)
    common = ["--size", "48x40", "--repetitions", "3", "--seed", "5", "-q",
              "--surface", "patch:walls:0.6", "--surface", "patch:inlet:0.8:red"]
    images = {}
    for name, spec in (("whole", whole), ("dir", dec), ("foam", dec / "case.foam")):
        out = tmp_path / f"{name}.npy"
        assert main(["render", str(spec), *common, "-o", str(out)]) == 0, capfd.readouterr()
        images[name] = np.load(out)
    plain = tmp_path / "plain.npy"
    assert main(["render", str(whole), *common[:7], "-o", str(plain)]) == 0
    assert not np.array_equal(images["whole"], np.load(plain))
    np.testing.assert_array_equal(images["dir"], images["whole"])
    np.testing.assert_array_equal(images["foam"], images["whole"])
    assert main(["render", str(dec), *common[:7], "--surface", "patch:nosuch", "-o",
                 str(tmp_path / "x.png")]) == 1
    assert "no piece has a patch 'nosuch'" in capfd.readouterr().err


def test_a_cell_zone_of_a_decomposed_case_is_the_whole_cases(tmp_path, capfd):
    """--cell-zone of a decomposed case (the processors' shares of the zone, in pieces, and
    its joined mesh): the image of the undecomposed case's zone, bit for bit."""
    from pbvr.scene import select_zones

    whole, dec = tmp_path / "whole", tmp_path / "dec"
    (dec / "system").mkdir(parents=True)
    zones = {"band": [3, 4, 5, 12, 13, 14, 16, 17, 20], "none": []}
    write_whole_and_decomposed(whole, dec, [15], zones=zones)
    a, b = select_zones(pbvr.read(whole), ["band"]), select_zones(pbvr.read(dec), ["band"])
    assert a.n_cells == b.n_cells and a.n_cells >= 9
    np.testing.assert_array_equal(np.sort(a.cell_ids), np.sort(b.cell_ids))
    common = ["--size", "48x40", "--repetitions", "3", "--seed", "5", "-q", "--cell-zone", "band",
              "--surface", "boundary:0.3:white"]
    images = {}
    for name, spec in (("whole", whole), ("dir", dec)):
        out = tmp_path / f"{name}.npy"
        assert main(["render", str(spec), *common, "-o", str(out)]) == 0, capfd.readouterr()
        images[name] = np.load(out)
    np.testing.assert_array_equal(images["dir"], images["whole"])
    assert main(["render", str(dec), *common[:-4], "--cell-zone", "nosuch", "-o",
                 str(tmp_path / "x.png")]) == 1
    assert "no cell zone 'nosuch' in its pieces" in capfd.readouterr().err


def test_patch_values_at_boundary_points_of_a_decomposed_case(tmp_path):
    """The points on the patches take the patch values (pbvr.io.openfoam.point_fields) in a
    decomposed case as in the undecomposed one, where a patch point lies on the faces of
    several processors too (read joined and in pieces; the processor patches, also given
    values, do not count)."""
    from pbvr.io import read_pieces

    body = {"p": 'inlet { type fixedValue; value uniform 1; }\nwalls { type fixedValue; value uniform 7; }\n'
                 '"proc.*" { type processor; value uniform 1000; }',
            "U": "inlet { type fixedValue; value uniform (1 2 3); }\nwalls { type noSlip; }"}
    whole, dec = tmp_path / "whole", tmp_path / "dec"
    write_whole_and_decomposed(whole, dec, [9, 15, 24], boundary=body)
    ref = pbvr.read(whole)
    at = {name: {tuple(x): v for x, v in zip(ref.points.tolist(), np.asarray(ref.point_data[name]).tolist())}
          for name in ("p", "U")}
    assert at["p"][(0.0, 1.0, 2.0)] == 7.0  # a wall point
    joined = pbvr.read(dec)
    for mesh in [joined, *read_pieces(dec)]:
        for name in ("p", "U"):
            want = np.array([at[name][tuple(x)] for x in mesh.points.tolist()])
            np.testing.assert_allclose(mesh.point_data[name], want, rtol=1e-12, atol=1e-12,
                                       err_msg=f"{mesh.source}: {name}")
