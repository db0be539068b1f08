"""Time steps of Exodus II files.

meshio reads the mesh and the variables of the first time step only; this module replaces the
variables with those of the requested step, read with netCDF4 from Exodus's own layout:
``time_whole`` (the step times), nodal variables ``vals_nod_var{k}`` (time, node) named by
``name_nod_var``, element variables ``vals_elem_var{k}eb{b}`` (time, element of block b) named
by ``name_elem_var``. Components named ``NAMEX NAMEY NAMEZ`` (or ``NAME_X``...) are joined into
vectors as meshio does. Step ``-1`` (the default) is the last.
"""

from __future__ import annotations

import re

import numpy as np

from ..errors import FormatError, OptionError
from ..mesh import Mesh


def _names(var) -> list:
    var.set_auto_mask(False)
    return [b"".join(c).decode("utf-8", "replace").strip("\x00 ").strip() for c in var[:]]


def _join_vectors(values: dict) -> dict:
    """Join NAMEX/NAMEY/NAMEZ (or NAME_X...) columns into (n, 3) vectors."""
    out, used = {}, set()
    for name in values:
        m = re.fullmatch(r"(.*?)(_?)([Xx])", name)
        if m:
            base, sep, x = m.groups()
            y, z = ("y", "z") if x == "x" else ("Y", "Z")
            ny, nz = base + sep + y, base + sep + z
            if ny in values and nz in values:
                out[base] = np.column_stack([values[name], values[ny], values[nz]])
                used.update({name, ny, nz})
    for name, v in values.items():
        if name not in used:
            out[name] = v
    return out


def time_steps(path) -> np.ndarray:
    """The times of the steps in an Exodus file (empty if it stores none)."""
    import netCDF4

    with netCDF4.Dataset(path) as nc:
        if "time_whole" not in nc.variables:
            return np.zeros(0)
        return np.asarray(nc.variables["time_whole"][:], dtype=np.float64)


def select_time_step(mesh: Mesh, path, step: int = -1) -> Mesh:
    """Replace ``mesh``'s fields with those of time step ``step`` of the Exodus file ``path``."""
    import netCDF4

    try:
        nc = netCDF4.Dataset(path)
    except OSError as e:
        raise FormatError(f"{path}: cannot read as Exodus II ({e})") from None
    with nc:
        v = nc.variables
        times = np.asarray(v["time_whole"][:], dtype=np.float64) if "time_whole" in v else np.zeros(0)
        n = times.size
        mesh.metadata = dict(getattr(mesh, "metadata", {}) or {})
        mesh.metadata["time_steps"] = n
        if n == 0:
            return mesh
        if not -n <= step < n:
            raise OptionError(f"{path}: time step {step} out of range; the file has {n} "
                              f"(0..{n - 1}, or -1 for the last)")
        k = step % n
        mesh.metadata["time_step"] = k
        mesh.metadata["time"] = float(times[k])
        if "name_nod_var" in v:
            names = _names(v["name_nod_var"])
            values = {}
            for i, name in enumerate(names):
                key = f"vals_nod_var{i + 1}"
                if key in v:
                    values[name] = np.asarray(v[key][k], dtype=np.float64)
                elif "vals_nod_var" in v:  # old layout: (time, variable, node)
                    values[name] = np.asarray(v["vals_nod_var"][k, i], dtype=np.float64)
            for name, arr in _join_vectors(values).items():
                if arr.shape[0] == mesh.n_points:
                    mesh.point_data[name] = arr
        if "name_elem_var" in v:
            names = _names(v["name_elem_var"])
            blocks = sorted({int(m.group(1)) for key in v
                             if (m := re.fullmatch(r"connect(\d+)", key))})
            values = {}
            for i, name in enumerate(names):
                parts = [np.asarray(v[f"vals_elem_var{i + 1}eb{b}"][k], dtype=np.float64)
                         for b in blocks if f"vals_elem_var{i + 1}eb{b}" in v]
                if parts and len(parts) == len(blocks):
                    values[name] = np.concatenate(parts)
            for name, arr in _join_vectors(values).items():
                if arr.shape[0] == mesh.n_cells:
                    mesh.cell_data[name] = arr
    return mesh
