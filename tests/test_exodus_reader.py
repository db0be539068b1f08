"""pbvr's own Exodus II reader: files written here with netCDF4 in Exodus's layouts (the older
one of ParaView's tutorial file ``can.ex2``: one ``coord`` array and one ``vals_nod_var``
array; the newer one: ``coordx/y/z``, ``vals_nod_var{k}``, several element blocks of their own
types, number maps, node and side sets), in netCDF classic, 64-bit offset and netCDF-4."""

from __future__ import annotations

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.errors import FormatError, OptionError
from pbvr.mesh import CellType

netCDF4 = pytest.importorskip("netCDF4")

LEN = 33


def _chars(nc, name, dim, words):
    if dim not in nc.dimensions:
        nc.createDimension(dim, len(words))
    var = nc.createVariable(name, "S1", (dim, "len_name"))
    for i, w in enumerate(words):
        var[i] = netCDF4.stringtochar(np.array([w.ljust(LEN)], dtype=f"S{LEN}"))[0]


def grid_points(nx, ny, nz):
    """Points of an nx x ny x nz box of unit hexahedra, x fastest."""
    return np.array([[x, y, z] for z in range(nz + 1) for y in range(ny + 1)
                     for x in range(nx + 1)], dtype=float)


def grid_hexes(nx, ny, nz):
    """Exodus (= VTK) HEX8 connectivity, 0-based, of the box."""
    def p(i, j, k):
        return i + (nx + 1) * (j + (ny + 1) * k)
    return np.array([[p(i, j, k), p(i + 1, j, k), p(i + 1, j + 1, k), p(i, j + 1, k),
                      p(i, j, k + 1), p(i + 1, j, k + 1), p(i + 1, j + 1, k + 1),
                      p(i, j + 1, k + 1)]
                     for k in range(nz) for j in range(ny) for i in range(nx)])


def temperature(points, step):
    return 10.0 * step + points[:, 0] + 2 * points[:, 1] + 3 * points[:, 2]


def write_tutorial_layout(path, fmt="NETCDF3_64BIT_OFFSET", steps=4):
    """The older layout of ParaView's tutorial file ``can.ex2``: ``coord (num_dim,
    num_nodes)``, ``vals_nod_var (time_step, num_nod_var, num_nodes)`` named by
    ``name_nod_var``, ``time_whole``; one HEX block (``elem_type = "HEX"``) of 2 x 2 x 1
    hexahedra, element variable ``EQPS`` per block, displacement ``DISPLX/Y/Z``."""
    pts = grid_points(2, 2, 1)
    hexes = grid_hexes(2, 2, 1)
    with netCDF4.Dataset(path, "w", format=fmt) as nc:
        nc.title = "tutorial layout"
        for name, n in (("len_string", LEN), ("len_name", LEN), ("len_line", 81), ("four", 4),
                        ("num_dim", 3), ("num_nodes", len(pts)), ("num_elem", len(hexes)),
                        ("num_el_blk", 1), ("num_el_in_blk1", len(hexes)),
                        ("num_nod_per_el1", 8), ("num_nod_var", 4), ("num_elem_var", 1)):
            nc.createDimension(name, n)
        nc.createDimension("time_step", None)
        nc.createVariable("time_whole", "f8", ("time_step",))[:] = 0.25 * np.arange(steps)
        nc.createVariable("coord", "f8", ("num_dim", "num_nodes"))[:] = pts.T
        nc.createVariable("eb_prop1", "i4", ("num_el_blk",))[:] = [7]
        conn = nc.createVariable("connect1", "i4", ("num_el_in_blk1", "num_nod_per_el1"))
        conn.elem_type = "HEX"
        conn[:] = hexes + 1
        _chars(nc, "name_nod_var", "num_nod_var", ["TEMP", "DISPLX", "DISPLY", "DISPLZ"])
        vals = nc.createVariable("vals_nod_var", "f8", ("time_step", "num_nod_var",
                                                        "num_nodes"))
        for s in range(steps):
            vals[s, 0] = temperature(pts, s)
            vals[s, 1] = s * pts[:, 0]
            vals[s, 2] = -s * pts[:, 1]
            vals[s, 3] = 0.5 * s
        _chars(nc, "name_elem_var", "num_elem_var", ["EQPS"])
        eqps = nc.createVariable("vals_elem_var1eb1", "f8", ("time_step", "num_el_in_blk1"))
        for s in range(steps):
            eqps[s] = 100 * s + np.arange(len(hexes))
    return pts, hexes


def test_tutorial_layout_is_read(tmp_path):
    path = tmp_path / "can.ex2"
    pts, hexes = write_tutorial_layout(path)
    mesh = pbvr.read(path)
    assert mesh.cell_type_counts() == {"HEXAHEDRON": 4} and mesh.n_points == 18
    np.testing.assert_array_equal(mesh.points, pts)
    np.testing.assert_array_equal(mesh.connectivity.reshape(-1, 8), hexes)
    meta = mesh.metadata
    assert meta["time_steps"] == 4 and meta["time_step"] == 3 and meta["time"] == 0.75
    assert meta["blocks"] == [{"name": "block 7", "id": 7, "type": "HEX", "cells": 4,
                               "read": True}]
    np.testing.assert_allclose(mesh.point_data["TEMP"], temperature(pts, 3))
    np.testing.assert_allclose(mesh.point_data["DISPL"],
                               np.column_stack([3 * pts[:, 0], -3 * pts[:, 1],
                                                np.full(18, 1.5)]))
    np.testing.assert_allclose(mesh.cell_data["EQPS"], [300, 301, 302, 303])
    first = pbvr.read(path, time_step=0)
    np.testing.assert_allclose(first.point_data["TEMP"], temperature(pts, 0))
    np.testing.assert_allclose(first.cell_data["EQPS"], [0, 1, 2, 3])
    assert pbvr.read(path, time_step=-3).metadata["time"] == 0.25
    with pytest.raises(OptionError, match="time step 4 out of range; the file has 4"):
        pbvr.read(path, time_step=4)
    # Rendered: the default field is the first varying nodal variable.
    particles = pbvr.sample(mesh, repetitions=1, size=(32, 32))
    assert particles.options["field"] == "TEMP" and len(particles) > 0
    assert particles.scalar_range == (30.0, 30.0 + 2 + 4 + 3)


@pytest.mark.parametrize("fmt", ["NETCDF3_CLASSIC", "NETCDF3_64BIT_OFFSET", "NETCDF4",
                                 "NETCDF4_CLASSIC"])
def test_every_netcdf_flavour(tmp_path, fmt):
    path = tmp_path / "can.exo"
    pts, _ = write_tutorial_layout(path, fmt=fmt, steps=2)
    mesh = pbvr.read(path, time_step=1)
    np.testing.assert_allclose(mesh.point_data["TEMP"], temperature(pts, 1))


# --- the newer layout: several blocks, maps, sets -------------------------------------------

#: Reference cells in Exodus node order, from the Exodus II manual's node tables (corners,
#: then mid-edge nodes in its edge order), independent of VTK's arrays.
EXO_HEX20_CORNERS = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0),
                              (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)], float)
#: Exodus HEX20 mid-edge nodes 9..20: bottom edges, the vertical edges, then the top edges.
EXO_HEX20_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (0, 4), (1, 5), (2, 6), (3, 7),
                   (4, 5), (5, 6), (6, 7), (7, 4)]
#: Exodus TETRA10 mid-edge nodes 5..10.
EXO_TET10_EDGES = [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)]
#: VTK's (pbvr's) edge orders of the same cells.
VTK_HEX20_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4),
                   (1, 5), (2, 6), (3, 7)]
VTK_TET10_EDGES = EXO_TET10_EDGES


def with_midpoints(corners, edges):
    return np.vstack([corners] + [(corners[a] + corners[b]) / 2 for a, b in edges])


def write_new_layout(path, fmt="NETCDF4", combined=False):
    """coordx/y/z; blocks: 'solid' HEX8 (2 x 1 x 1 hexahedra), 'skin' SHELL4 (skipped),
    'tets' TETRA (2), 'quad' HEX20 (1), 'prisms' WEDGE (1, the Exodus wedge), 'tip' PYRAMID5
    (1), 'curved' TETRA10 (1); node and element number maps; two node sets, one side set;
    nodal 'pressure' and velocity 'vel_x/y/z'; element variables 'stress' on every block
    and 'damage' on 'solid' only (truth table), or one combined 'vals_elem_var'."""
    box = grid_points(2, 1, 1)
    hexes = grid_hexes(2, 1, 1)
    cells = []  # (name, elem_type, (m, k) 0-based connectivity)
    points = [box]
    base = len(box)

    def add(pts):
        nonlocal base
        points.append(np.asarray(pts, float))
        idx = np.arange(base, base + len(pts))
        base += len(pts)
        return idx

    cells.append(("solid", "HEX8", hexes))
    cells.append(("skin", "SHELL4", hexes[:, :4]))
    t = add(np.array([(3, 0, 0), (4, 0, 0), (3, 1, 0), (3, 0, 1), (4, 1, 1)], float))
    cells.append(("tets", "TETRA", np.array([[t[0], t[1], t[2], t[3]],
                                             [t[1], t[2], t[3], t[4]]])))
    h20 = add(with_midpoints(EXO_HEX20_CORNERS + (5, 0, 0), EXO_HEX20_EDGES))
    cells.append(("quad", "HEX20", h20[None]))
    # Exodus wedge: triangle 1-2-3 counter-clockwise seen from the top triangle 4-5-6.
    w = add(np.array([(7, 0, 0), (8, 0, 0), (7, 1, 0), (7, 0, 1), (8, 0, 1), (7, 1, 1)], float))
    cells.append(("prisms", "WEDGE", w[None]))
    p = add(np.array([(9, 0, 0), (10, 0, 0), (10, 1, 0), (9, 1, 0), (9.5, 0.5, 1)], float))
    cells.append(("tip", "PYRAMID5", p[None]))
    t10 = add(with_midpoints(np.array([(11, 0, 0), (12, 0, 0), (11, 1, 0), (11, 0, 1)], float),
                             EXO_TET10_EDGES))
    cells.append(("curved", "TETRA10", t10[None]))
    pts = np.vstack(points)
    n_elem = sum(len(c) for _, _, c in cells)
    node_map = 1000 + 2 * np.arange(len(pts))
    elem_map = 500 + np.arange(n_elem)[::-1]
    with netCDF4.Dataset(path, "w", format=fmt) as nc:
        for name, n in (("len_string", LEN), ("len_name", LEN), ("four", 4), ("num_dim", 3),
                        ("num_nodes", len(pts)), ("num_elem", n_elem),
                        ("num_el_blk", len(cells)), ("num_nod_var", 4), ("num_elem_var", 2),
                        ("num_node_sets", 2), ("num_side_sets", 1)):
            nc.createDimension(name, n)
        nc.createDimension("time_step", None)
        nc.createVariable("time_whole", "f8", ("time_step",))[:] = [0.0, 1.0, 2.0]
        for k, a in enumerate("xyz"):
            nc.createVariable(f"coord{a}", "f8", ("num_nodes",))[:] = pts[:, k]
        _chars(nc, "coor_names", "num_dim", ["x", "y", "z"])
        _chars(nc, "eb_names", "num_el_blk", [c[0] for c in cells])
        nc.createVariable("eb_prop1", "i4", ("num_el_blk",))[:] = 10 + np.arange(len(cells))
        for b, (name, etype, conn) in enumerate(cells, 1):
            nc.createDimension(f"num_el_in_blk{b}", len(conn))
            nc.createDimension(f"num_nod_per_el{b}", conn.shape[1])
            var = nc.createVariable(f"connect{b}", "i4", (f"num_el_in_blk{b}",
                                                         f"num_nod_per_el{b}"))
            var.elem_type = etype
            var[:] = conn + 1
        nc.createVariable("node_num_map", "i4", ("num_nodes",))[:] = node_map
        nc.createVariable("elem_num_map", "i4", ("num_elem",))[:] = elem_map
        _chars(nc, "ns_names", "num_node_sets", ["inlet", ""])
        nc.createVariable("ns_prop1", "i4", ("num_node_sets",))[:] = [1, 42]
        for s, nodes in enumerate([[0, 3, 6, 9], [base - 1]], 1):
            nc.createDimension(f"num_nod_ns{s}", len(nodes))
            nc.createVariable(f"node_ns{s}", "i4", (f"num_nod_ns{s}",))[:] = np.add(nodes, 1)
        _chars(nc, "ss_names", "num_side_sets", ["wall"])
        nc.createDimension("num_side_ss1", 3)
        # Element numbers (1-based, in block order): 1 and 2 are 'solid', 3 is 'skin'.
        nc.createVariable("elem_ss1", "i4", ("num_side_ss1",))[:] = [1, 3, 5]
        nc.createVariable("side_ss1", "i4", ("num_side_ss1",))[:] = [5, 1, 2]
        _chars(nc, "name_nod_var", "num_nod_var", ["pressure", "vel_x", "vel_y", "vel_z"])
        for i in range(4):
            var = nc.createVariable(f"vals_nod_var{i + 1}", "f8", ("time_step", "num_nodes"))
            for s in range(3):
                var[s] = temperature(pts, s) if i == 0 else (i + s) * pts[:, i - 1]
        _chars(nc, "name_elem_var", "num_elem_var", ["stress", "damage"])
        if combined:
            var = nc.createVariable("vals_elem_var", "f8", ("time_step", "num_elem_var",
                                                            "num_elem"))
            for s in range(3):
                var[s, 0] = 10 * s + np.arange(n_elem)
                var[s, 1] = -np.arange(n_elem) - 0.5
        else:
            tab = np.ones((len(cells), 2), np.int32)
            tab[1:, 1] = 0
            nc.createDimension("num_el_blk_tab", len(cells))
            nc.createVariable("elem_var_tab", "i4", ("num_el_blk", "num_elem_var"))[:] = tab
            first = 0
            for b, (_, _, conn) in enumerate(cells, 1):
                for v in (1, 2):
                    if not tab[b - 1, v - 1]:
                        continue
                    var = nc.createVariable(f"vals_elem_var{v}eb{b}", "f8",
                                            ("time_step", f"num_el_in_blk{b}"))
                    for s in range(3):
                        var[s] = (10 * s + first + np.arange(len(conn))) if v == 1 else -1.0
                first += len(conn)
    return pts, cells, node_map, elem_map


def cell_nodes(mesh, i):
    return mesh.points[mesh.connectivity[mesh.offsets[i]:mesh.offsets[i + 1]]]


def test_new_layout_blocks_maps_and_sets(tmp_path):
    path = tmp_path / "parts.e"
    pts, cells, node_map, elem_map = write_new_layout(path)
    with pytest.warns(pbvr.PbvrWarning, match=r"skipped 2 cells .*\(2 shell4\)"):
        mesh = pbvr.read(path)
    assert mesh.cell_type_counts() == {"TETRA": 2, "HEXAHEDRON": 2, "WEDGE": 1, "PYRAMID": 1,
                                       "QUADRATIC_TETRA": 1, "QUADRATIC_HEXAHEDRON": 1}
    assert [c.name for c in map(CellType, mesh.cell_types)] == [
        "HEXAHEDRON", "HEXAHEDRON", "TETRA", "TETRA", "QUADRATIC_HEXAHEDRON", "WEDGE",
        "PYRAMID", "QUADRATIC_TETRA"]
    blocks = mesh.metadata["blocks"]
    assert [(b["name"], b["type"], b["cells"], b["read"]) for b in blocks] == [
        ("solid", "HEX8", 2, True), ("skin", "SHELL4", 2, False), ("tets", "TETRA", 2, True),
        ("quad", "HEX20", 1, True), ("prisms", "WEDGE", 1, True), ("tip", "PYRAMID5", 1, True),
        ("curved", "TETRA10", 1, True)]
    # Every cell is valid in VTK order (a wrong wedge or HEX20 order would invert it) ...
    assert pbvr.api.invalid_cells(mesh) == {"degenerate": 0, "inverted": 0}
    # ... the mid-edge nodes sit on VTK's edges ...
    for i, edges in ((4, VTK_HEX20_EDGES), (7, VTK_TET10_EDGES)):
        x = cell_nodes(mesh, i)
        corners = 8 if i == 4 else 4
        for m, (a, b) in enumerate(edges):
            np.testing.assert_allclose(x[corners + m], (x[a] + x[b]) / 2)
    # ... and the wedge's triangle (0, 1, 2) faces away from (3, 4, 5) (VTK's documented order).
    w = cell_nodes(mesh, 5)
    normal = np.cross(w[1] - w[0], w[2] - w[0])
    assert np.dot(normal, w[3:].mean(axis=0) - w[:3].mean(axis=0)) < 0
    # Fields of the last step; velocity joined from vel_x/y/z.
    np.testing.assert_allclose(mesh.point_data["pressure"], temperature(pts, 2))
    np.testing.assert_allclose(mesh.point_data["vel"],
                               np.column_stack([(k + 3) * pts[:, k] for k in range(3)]))
    kept_rows = np.r_[0:2, 4:10]  # the elements of the kept blocks, in file order
    np.testing.assert_allclose(mesh.cell_data["stress"], 20 + kept_rows)
    assert "damage" not in mesh.cell_data and mesh.metadata["partial_fields"] == ["damage"]
    # Number maps: element numbers become the global cell ids.
    np.testing.assert_array_equal(mesh.node_numbers, node_map)
    np.testing.assert_array_equal(mesh.element_numbers, elem_map[kept_rows])
    np.testing.assert_array_equal(mesh.cell_ids, elem_map[kept_rows] - 1)
    # Sets, 0-based; the side of the skipped shell has cell -1.
    np.testing.assert_array_equal(mesh.sets["node_sets"]["inlet"], [0, 3, 6, 9])
    np.testing.assert_array_equal(mesh.sets["node_sets"]["nodeset 42"], [len(pts) - 1])
    cells_of, sides = mesh.sets["side_sets"]["wall"]
    np.testing.assert_array_equal(cells_of, [0, -1, 2])
    np.testing.assert_array_equal(sides, [5, 1, 2])
    assert mesh.metadata["node_sets"] == [("inlet", 4), ("nodeset 42", 1)]
    assert mesh.metadata["side_sets"] == [("wall", 3)]


def test_combined_element_variables(tmp_path):
    path = tmp_path / "combined.exo"
    write_new_layout(path, fmt="NETCDF3_64BIT_OFFSET", combined=True)
    mesh = pbvr.read(path, time_step=1)
    kept_rows = np.r_[0:2, 4:10]
    np.testing.assert_allclose(mesh.cell_data["stress"], 10 + kept_rows)
    np.testing.assert_allclose(mesh.cell_data["damage"], -kept_rows - 0.5)


def test_info_lists_steps_blocks_and_sets(tmp_path, capsys):
    path = tmp_path / "parts.e"
    write_new_layout(path)
    assert main(["info", str(path), "--time-step", "0", "--size", "32x32"]) == 0
    out = capsys.readouterr().out
    assert "time steps: 3 (fields of step 0, t = 0; choose with --time-step): t = 0 .. 2" in out
    assert "blocks: 7" in out and "skin: SHELL4, 2 cells (not read" in out
    assert "curved: TETRA10, 1 cells" in out
    assert "node sets: 2" in out and "inlet: 4 nodes" in out and "nodeset 42: 1 nodes" in out
    assert "side sets: 1" in out and "wall: 3 sides" in out
    assert "default field: pressure" in out


def test_render_the_tutorial_layout(tmp_path, capsys):
    path = tmp_path / "can.ex2"
    write_tutorial_layout(path)
    out = tmp_path / "can.png"
    assert main(["render", str(path), "--time-step", "1", "--field", "DISPL:x", "--size",
                 "48x48", "--repetitions", "4", "-q", "-o", str(out)]) == 0
    assert out.stat().st_size > 0


def test_broken_files_are_one_line_errors(tmp_path):
    path = tmp_path / "bad.exo"
    pts, hexes = write_tutorial_layout(path, fmt="NETCDF3_CLASSIC", steps=1)
    with netCDF4.Dataset(path, "a") as nc:
        nc.variables["connect1"][0, 0] = 99
    with pytest.raises(FormatError, match=r"bad\.exo: connect1 \(block 7\) has node numbers "
                                          r"outside 1\.\.18"):
        pbvr.read(path)
    path.write_bytes(b"CDF\x01" + bytes(60))
    with pytest.raises(FormatError, match=r"bad\.exo: "):
        pbvr.read(path)
    path.write_text("not netcdf")
    with pytest.raises(FormatError, match=r"bad\.exo: not a readable netCDF"):
        pbvr.read(path)
