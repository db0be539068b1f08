"""OpenFOAM cases written here: a 3 x 3 x 3 block of hexahedra, a prism, a pyramid, a
tetrahedron and one polyhedron (a cube whose top is split in two, so that two of its sides are
pentagons), in ASCII and binary, some files gzip-compressed; cell fields in three time
directories. Faces are oriented by geometry (right-hand normal away from the owner's centre),
independent of the reader's shape rules."""

from __future__ import annotations

import gzip

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.errors import FormatError, OptionError
from pbvr.mesh import CellType

HEADER = """FoamFile
{{
    version     2.0;
    format      {fmt};
    class       {cls};
    arch        "LSB;label={label};scalar=64";
    location    "{location}";
    object      {obj};
}}
// * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * //

"""


def block_cells():
    """Points and cells (each a list of faces, each face a loop of point indices)."""
    pts = {}

    def p(x, y, z):
        key = (round(x, 6), round(y, 6), round(z, 6))
        if key not in pts:
            pts[key] = len(pts)
        return pts[key]

    cells = []
    for k in range(3):
        for j in range(3):
            for i in range(3):
                c = [p(i + a, j + b, k + d) for d in (0, 1) for b in (0, 1) for a in (0, 1)]
                # c: index a + 2b + 4d
                cells.append([[c[0], c[1], c[3], c[2]], [c[4], c[5], c[7], c[6]],
                              [c[0], c[1], c[5], c[4]], [c[2], c[3], c[7], c[6]],
                              [c[0], c[2], c[6], c[4]], [c[1], c[3], c[7], c[5]]])
    # A polyhedron on top of cell (0, 0, 2): the cube [0,1]^2 x [3,4], its top split at x=0.5.
    b = [p(0, 0, 3), p(1, 0, 3), p(1, 1, 3), p(0, 1, 3)]
    t = [p(0, 0, 4), p(1, 0, 4), p(1, 1, 4), p(0, 1, 4)]
    m0, m1 = p(0.5, 0, 4), p(0.5, 1, 4)
    cells.append([b, [t[0], m0, m1, t[3]], [m0, t[1], t[2], m1],
                  [b[0], b[1], t[1], m0, t[0]], [b[3], b[2], t[2], m1, t[3]],
                  [b[0], b[3], t[3], t[0]], [b[1], b[2], t[2], t[1]]])
    # A prism on top of cell (2, 0, 2): triangle (2,0)-(3,0)-(2,1) extruded z 3..4.
    w = [p(2, 0, 3), p(3, 0, 3), p(2, 1, 3), p(2, 0, 4), p(3, 0, 4), p(2, 1, 4)]
    cells.append([[w[0], w[1], w[2]], [w[3], w[4], w[5]], [w[0], w[1], w[4], w[3]],
                  [w[1], w[2], w[5], w[4]], [w[2], w[0], w[3], w[5]]])
    # A pyramid below cell (1, 1, 0): base the cell's bottom, apex at z = -1.
    q = [p(1, 1, 0), p(2, 1, 0), p(2, 2, 0), p(1, 2, 0)]
    a = p(1.5, 1.5, -1)
    cells.append([q, [q[0], q[1], a], [q[1], q[2], a], [q[2], q[3], a], [q[3], q[0], a]])
    # A tetrahedron apart.
    e = [p(5, 0, 0), p(6, 0, 0), p(5, 1, 0), p(5, 0, 1)]
    cells.append([[e[0], e[1], e[2]], [e[0], e[1], e[3]], [e[1], e[2], e[3]],
                  [e[0], e[2], e[3]]])
    points = np.zeros((len(pts), 3))
    for key, i in pts.items():
        points[i] = key
    return points, cells


def orient(points, face, centre):
    """``face`` ordered so that its right-hand (Newell) normal points away from ``centre``."""
    f = np.asarray(face)
    x = points[f]
    n = np.cross(x, np.roll(x, -1, axis=0)).sum(axis=0)
    return list(face) if np.dot(n, x.mean(axis=0) - centre) > 0 else list(face[::-1])


def poly_mesh(points, cells):
    """faces, owner, neighbour (internal faces first, by owner), patches."""
    seen = {}
    for c, faces in enumerate(cells):
        centre = points[sorted({v for f in faces for v in f})].mean(axis=0)
        for f in faces:
            key = frozenset(f)
            if key in seen:
                seen[key][2] = c
            else:
                seen[key] = [orient(points, f, centre), c, None]
    internal = sorted((v for v in seen.values() if v[2] is not None), key=lambda v: (v[1], v[2]))
    boundary = [v for v in seen.values() if v[2] is None]
    bottom = [v for v in boundary if np.allclose(points[v[0]][:, 2], 0)]
    walls = [v for v in boundary if not np.allclose(points[v[0]][:, 2], 0)]
    faces = [v[0] for v in internal + bottom + walls]
    owner = [v[1] for v in internal + bottom + walls]
    neighbour = [v[2] for v in internal]
    patches = [("inlet", "patch", len(bottom), len(internal)),
               ("walls", "wall", len(walls), len(internal) + len(bottom))]
    return faces, owner, neighbour, patches


def ascii_list(rows, fmt=str):
    return f"{len(rows)}\n(\n" + "\n".join(fmt(r) for r in rows) + "\n)\n"


def vec(r):
    return "(" + " ".join(repr(float(x)) for x in r) + ")"


def binary_list(arr, dtype):
    arr = np.ascontiguousarray(arr, dtype=dtype)
    n = arr.shape[0]
    return f"{n}\n(".encode() + arr.tobytes() + b")\n"


def write(path, text, compress=False):
    data = text if isinstance(text, bytes) else text.encode()
    if compress:
        path = path.with_name(path.name + ".gz")
        data = gzip.compress(data)
    path.write_bytes(data)


def header(fmt, cls, location, obj, label=32):
    return HEADER.format(fmt=fmt, cls=cls, location=location, obj=obj, label=label)


def p_values(n, t):
    return 1.5 * np.arange(n) + 100 * t


def u_values(n, t):
    return np.column_stack([np.arange(n), -np.arange(n), np.full(n, t)]).astype(float)


def write_case(root, binary=False, compress=(), label=32, times=(0, 0.5, 1), zones=None):
    """The case in ``root``; ``compress``: the file names to gzip; ``zones``: ``{name: cell
    labels}`` written as ``polyMesh/cellZones``."""
    points, cells = block_cells()
    faces, owner, neighbour, patches = poly_mesh(points, cells)
    mesh_dir = root / "constant" / "polyMesh"
    mesh_dir.mkdir(parents=True)
    (root / "system").mkdir()
    (root / "system" / "controlDict").write_text(header("ascii", "dictionary", "system",
                                                        "controlDict"))
    fmt = "binary" if binary else "ascii"
    loc = "constant/polyMesh"
    ldt = np.int32 if label == 32 else np.int64
    if binary:
        write(mesh_dir / "points", header(fmt, "vectorField", loc, "points", label).encode()
              + binary_list(points, np.float64), "points" in compress)
        offsets = np.concatenate([[0], np.cumsum([len(f) for f in faces])])
        write(mesh_dir / "faces", header(fmt, "faceCompactList", loc, "faces", label).encode()
              + binary_list(offsets, ldt) + binary_list(np.concatenate(faces), ldt),
              "faces" in compress)
        write(mesh_dir / "owner", header(fmt, "labelList", loc, "owner", label).encode()
              + binary_list(owner, ldt), "owner" in compress)
        write(mesh_dir / "neighbour", header(fmt, "labelList", loc, "neighbour", label).encode()
              + binary_list(neighbour, ldt), "neighbour" in compress)
    else:
        write(mesh_dir / "points", header(fmt, "vectorField", loc, "points")
              + ascii_list(points, vec), "points" in compress)
        write(mesh_dir / "faces", header(fmt, "faceList", loc, "faces")
              + ascii_list(faces, lambda f: f"{len(f)}(" + " ".join(map(str, f)) + ")"),
              "faces" in compress)
        write(mesh_dir / "owner", header(fmt, "labelList", loc, "owner")
              + ascii_list(owner), "owner" in compress)
        write(mesh_dir / "neighbour", header(fmt, "labelList", loc, "neighbour")
              + ascii_list(neighbour), "neighbour" in compress)
    entries = "".join(f"    {name}\n    {{\n        type            {kind};\n"
                      f"        inGroups        List<word> 1({kind});\n"
                      f"        nFaces          {n};\n        startFace       {s};\n    }}\n"
                      for name, kind, n, s in patches)
    write(mesh_dir / "boundary", header("ascii", "polyBoundaryMesh", loc, "boundary")
          + f"{len(patches)}\n(\n{entries})\n")
    if zones:
        body = b""
        for name, members in zones.items():
            labels = binary_list(members, ldt) if binary else \
                (f"{len(members)}(" + " ".join(map(str, members)) + ")\n").encode()
            body += (f"{name}\n{{\n    type cellZone;\ncellLabels      List<label> ").encode() + \
                labels + b";\n}\n"
        write(mesh_dir / "cellZones", header(fmt, "regIOobject", loc, "cellZones", label).encode()
              + f"{len(zones)}\n(\n".encode() + body + b")\n", "cellZones" in compress)
    n = len(cells)
    for t in times:
        d = root / (f"{t:g}")
        d.mkdir()
        bf = "boundaryField\n{\n    inlet { type fixedValue; value uniform 1; }\n" \
             "    walls { type zeroGradient; }\n}\n"
        if t == 0:
            p_text = "internalField   uniform 2.5;\n"
            u_text = "internalField   uniform (1 2 3);\n"
        elif binary:
            p_text = b"internalField   nonuniform List<scalar> " + \
                binary_list(p_values(n, t), np.float64) + b";\n"
            u_text = b"internalField   nonuniform List<vector> " + \
                binary_list(u_values(n, t), np.float64) + b";\n"
        else:
            p_text = "internalField   nonuniform List<scalar> " + \
                ascii_list(list(p_values(n, t)), lambda v: repr(float(v))) + ";\n"
            u_text = "internalField   nonuniform List<vector> " + \
                ascii_list(list(u_values(n, t)), vec) + ";\n"
        for name, cls, body in (("p", "volScalarField", p_text), ("U", "volVectorField", u_text)):
            head = header(fmt, cls, f"{t:g}", name) + "dimensions      [0 2 -2 0 0 0 0];\n\n"
            data = head.encode() + (body if isinstance(body, bytes) else body.encode()) + \
                bf.encode()
            write(d / name, data, name in compress)
        (d / "uniform").mkdir()
        (d / "phi").write_text(header("ascii", "surfaceScalarField", f"{t:g}", "phi")
                               + "internalField uniform 0;\nboundaryField {}\n")
    (root / "case.foam").write_text("")
    return points, cells, patches


def volume(points, ctype, nodes):
    x = points[nodes]
    tet = lambda a, b, c, d: np.dot(b - a, np.cross(c - a, d - a)) / 6  # noqa: E731
    if ctype == CellType.TETRA:
        return tet(*x)
    if ctype == CellType.PYRAMID:
        return tet(x[0], x[1], x[2], x[4]) + tet(x[0], x[2], x[3], x[4])
    raise AssertionError(ctype)


@pytest.mark.parametrize("variant", ["ascii", "binary", "binary-64", "gzip"])
def test_case_cells_and_fields(tmp_path, variant):
    kw = {"ascii": {}, "binary": {"binary": True}, "binary-64": {"binary": True, "label": 64},
          "gzip": {"compress": ("points", "faces", "owner", "p")}}[variant]
    points, cells, _ = write_case(tmp_path, **kw)
    mesh = pbvr.read(tmp_path / "case.foam")
    # 27 hexahedra, a prism, a pyramid, a tetrahedron; the polyhedron in 5 pyramids (its
    # quadrilaterals) and 10 tetrahedra (its two pentagons, 5 edges each).
    assert mesh.cell_type_counts() == {"HEXAHEDRON": 27, "WEDGE": 1, "PYRAMID": 6,
                                       "TETRA": 11}
    assert mesh.metadata["split_cells"] == (1, 15)
    assert pbvr.api.invalid_cells(mesh) == {"degenerate": 0, "inverted": 0}
    origin = mesh.original_cells
    np.testing.assert_array_equal(np.unique(origin), np.arange(31))
    # Cells in the case's order; each hexahedron holds its own 8 points, as VTK orders them.
    for c in range(27):
        i = int(np.flatnonzero(origin == c)[0])
        nodes = mesh.connectivity[mesh.offsets[i]:mesh.offsets[i + 1]]
        assert set(nodes) == {v for f in cells[c] for v in f}
        x = mesh.points[nodes]
        np.testing.assert_allclose(x[4:] - x[:4], np.tile(x[4] - x[0], (4, 1)))
    # The polyhedron's pieces fill its unit volume.
    pieces = np.flatnonzero(origin == 27)
    total = sum(volume(mesh.points, CellType(mesh.cell_types[i]),
                       mesh.connectivity[mesh.offsets[i]:mesh.offsets[i + 1]]) for i in pieces)
    assert total == pytest.approx(1.0)
    # Fields of the last time (1), carried to the pieces.
    meta = mesh.metadata
    assert meta["time_steps"] == 3 and meta["time_step"] == 2 and meta["time"] == 1.0
    np.testing.assert_allclose(mesh.cell_data["p@cells"], p_values(31, 1)[origin])
    np.testing.assert_allclose(mesh.cell_data["U@cells"], u_values(31, 1)[origin])
    assert "phi" not in mesh.cell_data and "phi" not in mesh.point_data
    first = pbvr.read(tmp_path, time_step=0)  # the case directory itself
    np.testing.assert_allclose(first.cell_data["p@cells"], 2.5)
    np.testing.assert_allclose(first.cell_data["U@cells"], np.tile([1.0, 2.0, 3.0], (45, 1)))
    assert meta["patches"] == [("inlet", "patch", 9), ("walls", "wall", 62)]


def test_time_steps_and_cli(tmp_path, capsys):
    write_case(tmp_path)
    assert pbvr.io.time_steps(tmp_path / "case.foam") == [0.0, 0.5, 1.0]
    mid = pbvr.read(tmp_path / "case.foam", time_step=1)
    np.testing.assert_allclose(mid.cell_data["p@cells"], p_values(31, 0.5)[mid.original_cells])
    with pytest.raises(OptionError, match="time step 3 out of range; the case has 3"):
        pbvr.read(tmp_path, time_step=3)
    assert main(["info", str(tmp_path), "--time-step", "1", "-q"]) == 0
    out = capsys.readouterr().out
    assert "time steps: 3 (fields of step 1, t = 0.5; choose with --time-step): t = 0 .. 1" in out
    assert "boundary patches: 2" in out and "inlet (patch): 9 faces" in out
    assert "walls (wall): 62 faces" in out
    assert "polyhedra split: 1 cells into 15 tetrahedra and pyramids" in out
    assert "default field: p" in out
    image = tmp_path / "foam.png"
    assert main(["render", str(tmp_path / "case.foam"), "--field", "U:x", "--size", "32x32",
                 "--repetitions", "2", "-q", "-o", str(image)]) == 0


def test_bad_cases(tmp_path):
    write_case(tmp_path)
    faces = tmp_path / "constant" / "polyMesh" / "faces"
    text = faces.read_text()
    faces.write_text(text.replace("4(", "4(9999 ", 1))
    with pytest.raises(FormatError, match=r"faces: a face's point count does not match"):
        pbvr.read(tmp_path)
    faces.write_text(text[:len(text) // 2])
    with pytest.raises(FormatError, match=r"faces: a list does not end"):
        pbvr.read(tmp_path)
    faces.write_text(text)
    owner = tmp_path / "constant" / "polyMesh" / "owner"
    owner.write_text(owner.read_text().replace("\n(\n", "\n(\n1 ", 1))
    with pytest.raises(FormatError, match=r"owner: a list of \d+ entries holds"):
        pbvr.read(tmp_path)
    (tmp_path / "constant" / "polyMesh" / "owner").unlink()
    with pytest.raises(FormatError, match=r"owner: no such file"):
        pbvr.read(tmp_path)
    empty = tmp_path / "other"
    empty.mkdir()
    (empty / "x.foam").write_text("")
    with pytest.raises(FormatError, match="not an OpenFOAM case"):
        pbvr.read(empty / "x.foam")


@pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
def test_cell_zones_are_read(tmp_path, binary):
    """``polyMesh/cellZones``: each zone's cells as mesh cells (a split polyhedron's pieces in
    its zone), listed by ``pbvr info``; a zone naming a cell the case lacks is one line."""
    n = len(block_cells()[1])
    zones = {"porous": [0, 1, 2, 5], "rest": list(range(6, n))}
    write_case(tmp_path / "case", binary=binary, zones=zones)
    mesh = pbvr.read(tmp_path / "case")
    got = mesh.sets["cell_zones"]
    assert set(got) == {"porous", "rest"}
    for name, cells in zones.items():
        np.testing.assert_array_equal(np.unique(mesh.original_cells[got[name]]), cells)
        assert np.all(np.isin(mesh.original_cells[got[name]], cells))
        # Every mesh cell of those case cells is in the zone (split pieces included).
        assert got[name].size == np.isin(mesh.original_cells, cells).sum()
    assert [z["name"] for z in mesh.metadata["zones"]] == ["porous", "rest"]
    bad = tmp_path / "bad"
    write_case(bad, binary=binary, zones={"x": [0, n + 3]})
    with pytest.raises(FormatError, match="names cells outside"):
        pbvr.read(bad)


def test_a_cell_zone_is_rendered_alone(tmp_path, capfd):
    """``--cell-zone NAME``: only the zone's cells (their global ids kept), listed by pbvr
    info; an unknown zone is one line naming the zones there are."""
    from pbvr.cli import main
    from pbvr.scene import select_zones

    n = len(block_cells()[1])
    write_case(tmp_path / "case", zones={"porous": [0, 1, 2, 5], "rest": list(range(6, n))})
    mesh = pbvr.read(tmp_path / "case")
    part = select_zones(mesh, ["porous"])
    cells = mesh.sets["cell_zones"]["porous"]
    assert part.n_cells == cells.size
    np.testing.assert_array_equal(part.cell_ids, mesh.cell_ids[cells])
    np.testing.assert_array_equal(part.cell_data["p@cells"], mesh.cell_data["p@cells"][cells])
    both = select_zones(mesh, ["porous", "rest"])
    assert both.n_cells == cells.size + mesh.sets["cell_zones"]["rest"].size
    common = ["--size", "40x32", "--repetitions", "2", "-q", "--field", "p@cells"]
    outs = {}
    for name, extra in (("whole", []), ("porous", ["--cell-zone", "porous"])):
        out = tmp_path / f"{name}.npy"
        assert main(["render", str(tmp_path / "case"), *common, *extra, "-o", str(out)]) == 0
        outs[name] = np.load(out)
    assert not np.array_equal(outs["whole"], outs["porous"])
    assert main(["info", str(tmp_path / "case")]) == 0
    text = capfd.readouterr().out
    assert "porous: cellZone" in text and "rest: cellZone" in text
    assert main(["render", str(tmp_path / "case"), *common, "--cell-zone", "nosuch",
                 "-o", str(tmp_path / "x.png")]) == 1
    err = capfd.readouterr().err
    assert "no cell zone 'nosuch' (cell zones: 'porous', 'rest')" in err and err.count("\n") == 1


def set_boundary_field(case, time, name, body):
    """Replace the boundaryField of field ``name`` at ``time`` with ``body`` (the entries)."""
    path = case / f"{time:g}" / name
    text = path.read_text()
    path.write_text(text[:text.index("boundaryField")] + "boundaryField\n{\n" + body + "\n}\n")


def p_with(case, time, body):
    """The point values of p at ``time`` (``{coordinates: value}``) with ``body`` as its
    boundaryField."""
    set_boundary_field(case, time, "p", body)
    return points_at(pbvr.read(case, time_step=time), "p")


def points_at(mesh, name):
    """``{coordinates: value}`` of a point field."""
    return {tuple(x): v for x, v in zip(mesh.points.tolist(), np.asarray(mesh.point_data[name]).tolist())}


def test_boundary_points_take_the_patch_values(tmp_path):
    """A point on physical patch faces takes the mean of those faces' values (fixedValue's
    value, zero for noSlip, the face's cell for zeroGradient; ``$internalField``: the uniform
    internal value), as ParaView's reader does; the points inside keep the mean of their
    cells; a boundaryField that cannot be read leaves the cells' mean at the boundary."""
    case_points, _, _ = write_case(tmp_path, times=(0, 1))
    set_boundary_field(tmp_path, 1, "p", "inlet { type fixedValue; value uniform 1; }\n"
                       "walls { type fixedValue; value uniform 7; }")
    set_boundary_field(tmp_path, 1, "U", '"(inlet|outlet)" { type fixedValue; value uniform (1 2 3); }\n'
                       "walls { type noSlip; }")
    mesh = pbvr.read(tmp_path, time_step=1)
    p, u = points_at(mesh, "p"), points_at(mesh, "U")
    # The corner (0, 0, 0): one inlet face (z = 0) and two wall faces (x = 0, y = 0).
    assert p[(0.0, 0.0, 0.0)] == pytest.approx((1 + 7 + 7) / 3)
    np.testing.assert_allclose(u[(0.0, 0.0, 0.0)], np.array([1, 2, 3]) / 3)
    # (1, 1, 0): three inlet faces and two walls of the pyramid below; (0, 1, 2): walls only.
    assert p[(1.0, 1.0, 0.0)] == pytest.approx((3 + 14) / 5) and p[(0.0, 1.0, 2.0)] == 7.0
    np.testing.assert_allclose(u[(1.0, 1.0, 0.0)], np.array([1, 2, 3]) * 3 / 5)
    np.testing.assert_array_equal(u[(0.0, 1.0, 2.0)], [0, 0, 0])
    cells_mean = cell_means(mesh, len(case_points))
    assert p[(1.0, 1.0, 1.0)] == pytest.approx(cells_mean[(1.0, 1.0, 1.0)])  # inside
    # zeroGradient: each face its cell's value (the corner's cell is case cell 0, p = 100).
    assert p_with(tmp_path, 1, "inlet { type fixedValue; value uniform 1; }\n"
                  "walls { type zeroGradient; }")[(0.0, 0.0, 0.0)] == pytest.approx((1 + 100 + 100) / 3)
    # A coded patch (its C++ between #{ and #} holds braces and semicolons) and a directive
    # inside a patch do not hide the patches after them.
    coded = p_with(tmp_path, 1, "inlet { type codedFixedValue; value uniform 1; "
                   "code #{ if (t > 0) { operator==(t); }; #}; #include \"x\" }\n"
                   "walls { type fixedValue; value uniform 7; }")
    assert coded[(0.0, 1.0, 2.0)] == 7.0 and coded[(0.0, 0.0, 0.0)] == pytest.approx(5.0)
    # $internalField (a uniform internal field at time 0: p = 2.5).
    p0 = p_with(tmp_path, 0, "inlet { type fixedValue; value $internalField; }\n"
                "walls { type fixedValue; value uniform 7; }")
    assert p0[(1.0, 1.0, 0.0)] == pytest.approx((3 * 2.5 + 14) / 5)
    assert p0[(0.0, 0.0, 0.0)] == pytest.approx((2.5 + 14) / 3)
    # A value that does not fit the field: that field keeps the cells' mean at the boundary.
    bad = p_with(tmp_path, 1, "inlet { type fixedValue; value uniform (1 2); }")
    for x, v in cells_mean.items():
        assert bad[x] == pytest.approx(v), x


def cell_means(mesh, n_case_points):
    """``{coordinates: p}`` at the case's points by the plain mean of the case cells that use
    each (written out here, apart from the reader's bincounts)."""
    users = {}
    for c in range(mesh.n_cells):
        for v in mesh.connectivity[mesh.offsets[c]:mesh.offsets[c + 1]]:
            if v < n_case_points:
                users.setdefault(int(v), set()).add(int(mesh.original_cells[c]))
    per_case_cell = {}
    for c in range(mesh.n_cells):
        per_case_cell[int(mesh.original_cells[c])] = float(mesh.cell_data["p@cells"][c])
    return {tuple(mesh.points[v].tolist()): sum(per_case_cell[c] for c in cs) / len(cs)
            for v, cs in users.items()}


BOUNDARY_CASES = {
    "fixed-zero-gradient": ("inlet { type fixedValue; value uniform 1; }\nwalls { type zeroGradient; }",
                            '".*" { type fixedValue; value uniform (1 2 3); }', "wall"),
    "calculated-noslip": ("inlet { type zeroGradient; }\nwalls { type calculated; value uniform 7; }",
                          "inlet { type fixedValue; value uniform (0 0 4); }\nwalls { type noSlip; }",
                          "wall"),
    "symmetry-plane": ("inlet { type fixedValue; value uniform 1; }\nwalls { type symmetryPlane; }",
                       "inlet { type fixedValue; value uniform (1 2 3); }\nwalls { type symmetryPlane; }",
                       "symmetryPlane"),
    "empty": ("inlet { type fixedValue; value uniform 1; }\nwalls { type empty; }",
              "inlet { type fixedValue; value uniform (1 2 3); }\nwalls { type empty; }", "empty"),
}


@pytest.mark.parametrize("case", list(BOUNDARY_CASES))
def test_point_fields_match_vtks_openfoam_reader(tmp_path, case, monkeypatch):
    """Every point value of p and U, against VTK's vtkOpenFOAMReader (cell-to-point on: what
    ParaView shows) on the same case: the patch rule, the constraint patches left out."""
    vtk = pytest.importorskip("vtk", reason="VTK is not installed (pip install pbvr[vtk])")
    from vtk.util.numpy_support import vtk_to_numpy

    import test_openfoam as here

    p_body, u_body, wall_type = BOUNDARY_CASES[case]
    plain = here.poly_mesh
    monkeypatch.setattr(here, "poly_mesh", lambda pts, cells: (
        lambda f, o, n, pa: (f, o, n, [(a, wall_type if a == "walls" else b, c, d) for a, b, c, d in pa]))(
        *plain(pts, cells)))
    write_case(tmp_path, times=(0, 1))
    set_boundary_field(tmp_path, 1, "p", p_body)
    set_boundary_field(tmp_path, 1, "U", u_body)
    mesh = pbvr.read(tmp_path, time_step=1)
    vtk.vtkObject.GlobalWarningDisplayOff()
    reader = vtk.vtkOpenFOAMReader()
    reader.SetFileName(str(tmp_path / "case.foam"))
    reader.CreateCellToPointOn()
    reader.UpdateInformation()
    reader.SetTimeValue(1.0)
    reader.Update()
    internal = reader.GetOutput().GetBlock(0)
    where = {tuple(np.float32(x).tolist()): k for k, x in enumerate(mesh.points)}
    theirs = vtk_to_numpy(internal.GetPoints().GetData())
    rows = [where[tuple(x.tolist())] for x in theirs]  # every VTK point is one of ours
    for name in ("p", "U"):
        got = np.asarray(mesh.point_data[name])[rows]
        np.testing.assert_allclose(got, vtk_to_numpy(internal.GetPointData().GetArray(name)),
                                   rtol=1e-6, atol=1e-6, err_msg=name)


def test_a_patch_takes_the_entry_of_its_group(tmp_path):
    """A boundaryField entry named after a patch group (the boundary file's ``inGroups``, here
    ``wall``) gives the patch its value, after the patch's own name and before patterns."""
    write_case(tmp_path, times=(0, 1))
    p = p_with(tmp_path, 1, 'inlet { type fixedValue; value uniform 1; }\n'
               'wall { type fixedValue; value uniform 7; }\n'
               '".*" { type fixedValue; value uniform 99; }')
    assert p[(0.0, 1.0, 2.0)] == 7.0 and p[(0.0, 0.0, 0.0)] == pytest.approx(5.0)
    p = p_with(tmp_path, 1, 'inlet { type fixedValue; value uniform 1; }\n'
               'wall { type fixedValue; value uniform 7; }\n'
               'walls { type fixedValue; value uniform 3; }')
    assert p[(0.0, 1.0, 2.0)] == 3.0  # the patch's own name first


def test_damaged_boundary_fields_read_or_fail_in_one_line(tmp_path):
    """Random damage to a field's boundaryField (characters changed, removed, added): the case
    reads (that field's boundary then falls back to its cells' mean where it cannot be
    parsed) or fails with a one-line error, never a traceback."""
    from pbvr.errors import PbvrError

    write_case(tmp_path, times=(0, 1))
    field = tmp_path / "1" / "p"
    clean = field.read_bytes()
    at = clean.index(b"boundaryField")
    rng = np.random.default_rng(11)
    alphabet = b' ;{}()"$#.*0123456789uniformnonuniformvalueList<scalar>type'
    for _ in range(150):
        tail = bytearray(clean[at:] + b"inlet { type fixedValue; value nonuniform List<scalar> 2(1 2); }\n")
        for _ in range(int(rng.integers(1, 7))):
            k = int(rng.integers(0, len(tail)))
            op = rng.random()
            if op < 0.4:
                tail[k] = alphabet[int(rng.integers(0, len(alphabet)))]
            elif op < 0.7:
                del tail[k]
            else:
                tail.insert(k, alphabet[int(rng.integers(0, len(alphabet)))])
        field.write_bytes(clean[:at] + bytes(tail))
        try:
            mesh = pbvr.read(tmp_path, time_step=1)
            assert np.all(np.isfinite(mesh.point_data["p"]))
        except PbvrError as e:
            assert "\n" not in str(e)
