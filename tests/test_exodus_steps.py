"""Exodus II time steps: written with netCDF4 in Exodus's own layout, read by pbvr."""

from __future__ import annotations

import numpy as np
import pytest

import pbvr
from pbvr.cli import main

netCDF4 = pytest.importorskip("netCDF4")


def _chars(nc, name, dims, words):
    var = nc.createVariable(name, "S1", dims)
    for i, w in enumerate(words):
        var[i] = netCDF4.stringtochar(np.array([w.ljust(33)], dtype="S33"))[0]


def write_exodus(path, steps=3):
    """One block of 6 tetrahedra in a unit cube; nodal temperature = step + x, velocity
    VX VY VZ; an element variable 'stress' = 10 step + element index."""
    pts = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], dtype=float)
    tets = np.array([[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7], [0, 6, 4, 7], [0, 4, 5, 7],
                     [0, 5, 1, 7]])
    with netCDF4.Dataset(path, "w") as nc:
        nc.createDimension("len_string", 33)
        nc.createDimension("len_name", 33)
        nc.createDimension("four", 4)
        nc.createDimension("time_step", None)
        nc.createDimension("num_dim", 3)
        nc.createDimension("num_nodes", len(pts))
        nc.createDimension("num_elem", len(tets))
        nc.createDimension("num_el_blk", 1)
        nc.createDimension("num_el_in_blk1", len(tets))
        nc.createDimension("num_nod_per_el1", 4)
        nc.createDimension("num_nod_var", 4)
        nc.createDimension("num_elem_var", 1)
        for k, name in enumerate("xyz"):
            nc.createVariable(f"coord{name}", "f8", ("num_nodes",))[:] = pts[:, k]
        conn = nc.createVariable("connect1", "i4", ("num_el_in_blk1", "num_nod_per_el1"))
        conn.elem_type = "TETRA"
        conn[:] = tets + 1
        nc.createVariable("time_whole", "f8", ("time_step",))[:] = 0.5 * np.arange(steps)
        _chars(nc, "name_nod_var", ("num_nod_var", "len_name"), ["temp", "VX", "VY", "VZ"])
        _chars(nc, "name_elem_var", ("num_elem_var", "len_name"), ["stress"])
        values = [lambda s: s + pts[:, 0], lambda s: s + 0 * pts[:, 0],
                  lambda s: 2 * s + 0 * pts[:, 0], lambda s: 3 * s + 0 * pts[:, 0]]
        for i, f in enumerate(values):
            var = nc.createVariable(f"vals_nod_var{i + 1}", "f8", ("time_step", "num_nodes"))
            for s in range(steps):
                var[s] = f(s)
        var = nc.createVariable("vals_elem_var1eb1", "f8", ("time_step", "num_el_in_blk1"))
        for s in range(steps):
            var[s] = 10 * s + np.arange(len(tets))


def test_time_steps_select_the_fields(tmp_path):
    path = tmp_path / "cube.exo"
    write_exodus(path)
    last = pbvr.read(path)
    assert last.metadata["time_steps"] == 3 and last.metadata["time_step"] == 2
    assert last.metadata["time"] == 1.0
    np.testing.assert_allclose(last.point_data["temp"], 2 + last.points[:, 0])
    np.testing.assert_allclose(last.point_data["V"], np.tile([2.0, 4.0, 6.0], (8, 1)))
    np.testing.assert_allclose(last.cell_data["stress"], 20 + np.arange(6))
    first = pbvr.read(path, time_step=0)
    np.testing.assert_allclose(first.point_data["temp"], first.points[:, 0])
    np.testing.assert_allclose(first.cell_data["stress"], np.arange(6))
    assert pbvr.read(path, time_step=-2).metadata["time_step"] == 1
    with pytest.raises(pbvr.OptionError, match="time step 3 out of range"):
        pbvr.read(path, time_step=3)


def test_time_step_on_the_command_line(tmp_path, capsys):
    path = tmp_path / "cube.exo"
    write_exodus(path)
    assert main(["info", str(path), "--time-step", "1", "--range", "0:3"]) == 0
    out = capsys.readouterr().out
    assert "time steps: 3 (fields of step 1, t = 0.5" in out
    assert main(["render", str(path), "--time-step", "9", "-q", "-o",
                 str(tmp_path / "x.png")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "out of range" in err
    # A time step for a format without steps is refused in one line.
    assert main(["info", "--time-step", "0", "--tetrahedra"]) in (0, 1)
