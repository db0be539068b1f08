"""Fluent CFF cases (``NAME.cas.h5`` with ``NAME.dat.h5``, Fluent's HDF5 "Common Fluids
Format"), read through VTK's vtkFLUENTCFFReader as ``.cas`` goes to vtkFLUENTReader: written
here with h5py in the layout that reader reads (``/meshes/1``: node, cell and face zones;
faces as node loops with the cells on either side, ``c0`` on the side the loop turns
counter-clockwise around; ``/results/1/phase-1/cells``: the cell fields named in ``fields``)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.errors import FormatError, PbvrError

h5py = pytest.importorskip("h5py")
vtk = pytest.importorskip("vtk", reason="VTK is not installed (pip install pbvr[vtk])")
if not hasattr(vtk, "vtkFLUENTCFFReader"):
    pytest.skip("this VTK has no vtkFLUENTCFFReader", allow_module_level=True)

PRESSURE = [10.0, 30.0, 20.0]
TEMPERATURE = [300.0, 310.0, 305.0]


def _mesh():
    """Three unit hexahedra in a row along x (cell zone 'fluid', cells 1-2; cell zone 'solid',
    cell 3): nodes, then faces as (node loop, c0, c1) with c1 = 0 on the boundary."""
    pts = [(x, y, z) for z in (0, 1) for y in (0, 1) for x in (0, 1, 2, 3)]
    nid = {p: i + 1 for i, p in enumerate(pts)}
    centre = {c: np.array([c - 0.5, 0.5, 0.5]) for c in (1, 2, 3)}

    def face(quad, c0, c1):
        q = np.array(quad, float)
        n = np.cross(q[1] - q[0], q[2] - q[0])
        if np.dot(n, q.mean(axis=0) - centre[c0]) > 0:  # turn counter-clockwise around c0
            quad = quad[::-1]
        return [nid[p] for p in quad], c0, c1

    interior = [face([(x, 0, 0), (x, 1, 0), (x, 1, 1), (x, 0, 1)], x, x + 1) for x in (1, 2)]
    walls = [face([(0, 0, 0), (0, 1, 0), (0, 1, 1), (0, 0, 1)], 1, 0),
             face([(3, 0, 0), (3, 1, 0), (3, 1, 1), (3, 0, 1)], 3, 0)]
    for c in (1, 2, 3):
        x0, x1 = c - 1, c
        walls += [face([(x0, 0, 0), (x1, 0, 0), (x1, 0, 1), (x0, 0, 1)], c, 0),
                  face([(x0, 1, 0), (x1, 1, 0), (x1, 1, 1), (x0, 1, 1)], c, 0),
                  face([(x0, 0, 0), (x1, 0, 0), (x1, 1, 0), (x0, 1, 0)], c, 0),
                  face([(x0, 0, 1), (x1, 0, 1), (x1, 1, 1), (x0, 1, 1)], c, 0)]
    return np.array(pts, float), interior, walls


def _zones(group, ids, ranges, **extra):
    topo = group.create_group("zoneTopology")
    topo.attrs["nZones"] = np.uint64(len(ids))
    topo["id"] = np.array(ids, np.int32)
    topo["minId"] = np.array([a for a, _ in ranges], np.uint64)
    topo["maxId"] = np.array([b for _, b in ranges], np.uint64)
    topo["dimension"] = np.full(len(ids), 3, np.uint64)
    for key, values in extra.items():
        topo[key] = np.array(values, np.int32)


def _ranged(group, name, values, lo, hi):
    ds = group.create_dataset(name, data=values)
    ds.attrs["minId"] = np.uint64(lo)
    ds.attrs["maxId"] = np.uint64(hi)
    return ds


def write_cff(path, data=True):
    """``path`` (``NAME.cas.h5``) and, with ``data``, ``NAME.dat.h5`` beside it."""
    pts, interior, walls = _mesh()
    faces = interior + walls
    with h5py.File(path, "w") as f:
        f.create_group("settings")
        m = f.create_group("meshes/1")
        m.attrs["dimension"] = np.int32(3)
        for key, n in (("node", len(pts)), ("cell", 3), ("face", len(faces))):
            m.attrs[f"{key}Offset"] = np.uint64(1)
            m.attrs[f"{key}Count"] = np.uint64(n)
        nodes = m.create_group("nodes")
        _zones(nodes, [1], [(1, len(pts))])
        _ranged(nodes.create_group("coords"), "1", pts, 1, len(pts))
        cells = m.create_group("cells")
        # Cell zones 2 (fluid: cells 1-2) and 5 (solid: cell 3), all hexahedra (type 4).
        _zones(cells, [2, 5], [(1, 2), (3, 3)], cellType=[4, 4], childZoneId=[0, 0])
        fgroup = m.create_group("faces")
        n_int = len(interior)
        _zones(fgroup, [3, 4], [(1, n_int), (n_int + 1, len(faces))], zoneType=[2, 3],
               faceType=[4, 4], childZoneId=[0, 0], shadowZoneId=[0, 0], flags=[0, 0])
        fn = fgroup.create_group("nodes")
        fn.attrs["nSections"] = np.uint64(1)
        sec = fn.create_group("1")
        sec.attrs["minId"] = np.uint64(1)
        sec.attrs["maxId"] = np.uint64(len(faces))
        sec["nnodes"] = np.array([len(q) for q, _, _ in faces], np.int16)
        sec["nodes"] = np.concatenate([q for q, _, _ in faces]).astype(np.uint32)
        for key, k in (("c0", 1), ("c1", 2)):
            g = fgroup.create_group(key)
            g.attrs["nSections"] = np.uint64(1)
            _ranged(g, "1", np.array([fc[k] for fc in faces], np.uint32), 1, len(faces))
    if not data:
        return path
    dat = path.with_name(path.name[:-len(".cas.h5")] + ".dat.h5")
    with h5py.File(dat, "w") as f:
        cells = f.create_group("results/1/phase-1/cells")
        names = b"SV_P;SV_T;"
        cells.create_dataset("fields", data=np.array(names + b"\0", dtype=f"S{len(names) + 1}"))
        for name, values in (("SV_P", PRESSURE), ("SV_T", TEMPERATURE)):
            g = cells.create_group(name)
            g.attrs["nSections"] = np.uint64(1)
            _ranged(g, "1", np.array(values), 1, 3)
    return path


def centres(mesh):
    sums = np.add.reduceat(mesh.points[mesh.connectivity], mesh.offsets[:-1], axis=0)
    return sums / np.diff(mesh.offsets)[:, None]


def test_cff_case_and_data(tmp_path):
    path = write_cff(tmp_path / "pipe.cas.h5")
    mesh = pbvr.read(path)
    assert mesh.metadata["format"] == "Fluent CFF case"
    assert mesh.cell_type_counts() == {"HEXAHEDRON": 3}
    assert not any(pbvr.api.invalid_cells(mesh).values())  # VTK's node order from the faces
    order = np.argsort(centres(mesh)[:, 0])
    np.testing.assert_array_equal(np.asarray(mesh.cell_data["SV_P"])[order], PRESSURE)
    np.testing.assert_array_equal(np.asarray(mesh.cell_data["SV_T"])[order], TEMPERATURE)
    assert pbvr.io.vtk_io.extension(path) == ".cas.h5"


def test_cff_on_the_command_line(tmp_path, capfd):
    path = write_cff(tmp_path / "pipe.cas.h5")
    assert main(["info", str(path)]) == 0
    out = capfd.readouterr().out
    assert "cells: 3" in out and "SV_P" in out and "fields: none" not in out
    image = tmp_path / "p.png"
    assert main(["render", str(path), "--field", "SV_T", "--size", "24x24", "--repetitions", "2",
                 "-q", "-o", str(image)]) == 0
    dat = tmp_path / "pipe.dat.h5"
    assert main(["info", str(dat)]) == 1
    err = capfd.readouterr().err
    assert "a Fluent CFF data file; read its case file (pipe.cas.h5)" in err


def test_cff_without_data_is_the_mesh(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        mesh = pbvr.read(write_cff(tmp_path / "bare.cas.h5", data=False))
    assert mesh.n_cells == 3 and not mesh.cell_data


def test_damaged_cff_files_are_one_line_errors(tmp_path):
    """Truncated and altered case and data files: a mesh or one line (VTK's reader trusts the
    file's ids and counts and can crash on them: it runs apart, pbvr.io.isolated)."""
    path = write_cff(tmp_path / "clean.cas.h5")
    clean_cas = path.read_bytes()
    clean_dat = (tmp_path / "clean.dat.h5").read_bytes()
    rng = np.random.default_rng(9)
    errors = 0
    for trial in range(30):
        cas, dat = bytearray(clean_cas), bytearray(clean_dat)
        target = cas if trial % 2 == 0 else dat
        if trial % 3 == 0:
            del target[int(rng.integers(0, len(target))):]
        else:
            for _ in range(int(rng.integers(1, 6))):
                target[int(rng.integers(0, len(target)))] = int(rng.integers(0, 256))
        case = tmp_path / f"t{trial}.cas.h5"
        case.write_bytes(bytes(cas))
        (tmp_path / f"t{trial}.dat.h5").write_bytes(bytes(dat))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", pbvr.PbvrWarning)
                pbvr.read(case)
        except PbvrError as e:
            assert "\n" not in str(e) and str(case) in str(e), e
            errors += 1
    assert errors >= 5
    (tmp_path / "empty.cas.h5").write_bytes(b"")
    with pytest.raises(FormatError, match=r"empty\.cas\.h5: no cells in any block \(The file "
                                          r".*empty\.cas\.h5 does not exist or is not a HDF5"):
        pbvr.read(tmp_path / "empty.cas.h5")


def test_a_field_list_vtk_would_not_return_from_is_refused(tmp_path):
    """VTK's reader splits the data file's field list at each ';' and loops for ever on one
    that does not end with ';': pbvr checks it first."""
    path = write_cff(tmp_path / "loop.cas.h5")
    with h5py.File(tmp_path / "loop.dat.h5", "a") as f:
        del f["results/1/phase-1/cells/fields"]
        f["results/1/phase-1/cells/fields"] = np.array(b"SV_P;SV_T\0", dtype="S10")
    with pytest.raises(FormatError, match=r"loop\.cas\.h5: its data file loop\.dat\.h5: the "
                                          r"field list of phase 1 "
                                          r"\('SV_P;SV_T'\) does not end with ';'"):
        pbvr.read(path)
