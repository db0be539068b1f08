"""Fields as users name them: names with ':' (gmsh's tags), vector components, the default
field (the first varying field that is not an id or tag array), and `pbvr info` on meshes
with tag fields only, constant fields, no fields, or invalid cells."""

from __future__ import annotations

import re
import warnings

import meshio
import numpy as np
import pytest

import pbvr
from pbvr import api
from pbvr.cli import main
from pbvr.defaults import choose_field, default_field, field_role
from pbvr.errors import FieldError
from pbvr.mesh import CellType, split_field_spec
from pbvr.io.structured import structured_hexahedra

UNIT_HEX = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0),
                     (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)], float)


def box(n=3):
    """n x n x n unit hexahedra over (n+1)^3 points."""
    axes = np.arange(n + 1, dtype=float)
    z, y, x = np.meshgrid(axes, axes, axes, indexing="ij")
    points = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    return points, structured_hexahedra(n + 1, n + 1, n + 1)


def mesh_with(point_data=None, cell_data=None, n=3):
    points, hexes = box(n)
    data = {k: (v(points) if callable(v) else v) for k, v in (point_data or {}).items()}
    cells = {k: (v(len(hexes)) if callable(v) else v) for k, v in (cell_data or {}).items()}
    return pbvr.Mesh.from_blocks(points, [(CellType.HEXAHEDRON, hexes)], data, cells,
                                 source="box")


# --- field specs ----------------------------------------------------------------------------

def test_split_field_spec():
    fields = {"gmsh:physical": np.zeros(4), "v": np.zeros((4, 3)), "s": np.zeros(4),
              "a:b": np.zeros((4, 2)), "v:x": np.ones(4)}
    assert split_field_spec("gmsh:physical", fields) == ("gmsh:physical", "")
    assert split_field_spec("v", fields) == ("v", "")
    assert split_field_spec("v:y", fields) == ("v", "y")
    assert split_field_spec("v:magnitude", fields) == ("v", "magnitude")
    assert split_field_spec("v:2", fields) == ("v", "2")
    assert split_field_spec("v:x", fields) == ("v:x", "")      # a field's whole name wins
    assert split_field_spec("a:b:1", fields) == ("a:b", "1")   # the last ':' splits
    assert split_field_spec("s:x", fields) == ("s:x", "")      # a scalar has no components
    assert split_field_spec("v:w", fields) == ("v:w", "")
    assert split_field_spec("gmsh:physical:x", fields) == ("gmsh:physical:x", "")


def test_names_with_colons_and_components():
    x = lambda p: p[:, 0]  # noqa: E731
    mesh = mesh_with({"gmsh:weird": x, "vel": lambda p: p * [1, 2, 3]},
                     {"gmsh:physical": np.arange(27) % 3 + 1})
    values, where = mesh.scalar("gmsh:physical")
    assert where == "cell" and values.tolist() == (np.arange(27) % 3 + 1).tolist()
    values, where = mesh.scalar("gmsh:weird")
    assert where == "point" and values.max() == 3.0
    np.testing.assert_allclose(mesh.scalar("vel:y")[0], 2 * mesh.points[:, 1])
    np.testing.assert_allclose(mesh.scalar("vel:2")[0], 3 * mesh.points[:, 2])
    np.testing.assert_allclose(mesh.scalar("vel")[0],
                               np.linalg.norm(mesh.points * [1, 2, 3], axis=1))
    with pytest.raises(FieldError, match=r"field 'gmsh:weird' is a scalar; drop ':x'"):
        mesh.scalar("gmsh:weird:x")
    with pytest.raises(FieldError, match=r"no field 'vel:w' .*'vel' has 3 components"):
        mesh.scalar("vel:w")
    with pytest.raises(FieldError, match=r"no field 'gmsh'"):
        mesh.scalar("gmsh")
    p = pbvr.sample(mesh, "gmsh:physical", repetitions=1, size=(16, 16))
    assert p.options["field"] == "gmsh:physical" and p.scalar_range == (1.0, 3.0)


# --- the default field ----------------------------------------------------------------------

def test_default_field_passes_over_ids_tags_and_constants():
    n_cells = 27
    mesh = mesh_with(
        {"GlobalNodeId": lambda p: np.arange(len(p), dtype=float),
         "PedigreeNodeId": lambda p: np.arange(len(p), dtype=np.int64),
         "constant": lambda p: np.full(len(p), 2.5),
         "node_index": lambda p: np.arange(len(p), dtype=np.int32)[::-1].copy(),
         "temperature": lambda p: p[:, 0] + p[:, 2]},
        {"material": np.arange(n_cells) % 2, "gmsh:physical": np.ones(n_cells, int),
         "GlobalCellIds": np.arange(n_cells)})
    roles = {name: field_role(mesh, name) for name in mesh.field_names()}
    assert roles == {"GlobalNodeId": "id", "PedigreeNodeId": "id", "constant": "constant",
                     "node_index": "id", "temperature": "data", "material": "tag",
                     "gmsh:physical": "tag", "GlobalCellIds": "id"}
    name, why, passed = choose_field(mesh)
    assert name == "temperature" and "not an id or tag" in why
    assert passed["id"] == ["GlobalNodeId", "PedigreeNodeId", "node_index", "GlobalCellIds"]
    assert passed["constant"] == ["constant"] and passed["tag"] == ["material", "gmsh:physical"]
    p = pbvr.sample(mesh, repetitions=1, size=(16, 16))
    assert p.options["field"] == "temperature" and p.scalar_range == (0.0, 6.0)


def test_integer_arrays_by_their_values():
    n_cells = 125
    mesh = mesh_with(cell_data={"zone_of": np.arange(n_cells) % 4,       # 4 values: a tag
                                "count": np.arange(n_cells) % 50,        # 50 values: data
                                "serial": np.arange(n_cells)[::-1].copy()}, n=5)  # all distinct
    assert field_role(mesh, "zone_of") == "tag"
    assert field_role(mesh, "count") == "data"
    assert field_role(mesh, "serial") == "id"
    assert default_field(mesh) == "count"


def test_tags_only_and_constant_only():
    tags = mesh_with(cell_data={"gmsh:geometrical": np.ones(27, int),
                                "gmsh:physical": np.arange(27) // 9 + 1})
    name, why, _ = choose_field(tags)
    assert name == "gmsh:physical" and "tag" in why
    const = mesh_with({"c": lambda p: np.full(len(p), 4.0)})
    assert choose_field(const)[0] == "c"
    # The default field of a mesh without a varying one: one colour, range c +- 0.5.
    p = pbvr.sample(const, repetitions=1, size=(16, 16))
    assert p.scalar_range == (3.5, 4.5) and len(p) > 0
    # Named, a constant field still needs a range.
    with pytest.raises(pbvr.OptionError, match="constant"):
        pbvr.sample(const, "c", repetitions=1, size=(16, 16))
    bare = mesh_with()
    assert choose_field(bare)[0] is None
    with pytest.raises(FieldError, match="nothing to render: the mesh has no fields"):
        default_field(bare)


# --- gmsh meshes on the command line ---------------------------------------------------------

def write_gmsh(path, physical=None):
    points, hexes = box(2)
    phys = np.ones(len(hexes), int) if physical is None else physical
    m = meshio.Mesh(points, [("hexahedron", hexes)],
                    cell_data={"gmsh:physical": [phys], "gmsh:geometrical": [np.ones(8, int)]})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        meshio.write(path, m, file_format="gmsh22", binary=False)
    return points, hexes


def particles_line(out):
    m = re.search(r"particles \(estimate, field (\S+), (\d+) members\): ([\d,]+)", out)
    assert m, out
    return m.group(1), float(m.group(3).replace(",", ""))


def test_plain_gmsh_mesh_info_and_render(tmp_path, capsys):
    path = tmp_path / "plain.msh"
    write_gmsh(path)
    assert main(["info", str(path), "--size", "64x64"]) == 0
    out = capsys.readouterr().out
    assert "gmsh:physical (cell): [1, 1] (constant)" in out
    assert "default field: gmsh:physical (no varying field" in out
    field, estimate = particles_line(out)
    # The constant field maps to the middle of its range: the estimate of range 0.5:1.5.
    mesh = pbvr.read(path)
    expected = api.estimate_particles(mesh, "gmsh:physical", scalar_range=(0.5, 1.5),
                                      size=(64, 64))
    assert field == "gmsh:physical" and estimate == pytest.approx(expected, abs=1)
    assert main(["info", str(path), "--field", "gmsh:geometrical", "-q"]) == 0
    out = capsys.readouterr().out
    assert "field gmsh:geometrical is constant (1); give --range" in out
    image = tmp_path / "plain.png"
    assert main(["render", str(path), "--size", "32x32", "--repetitions", "2", "-o",
                 str(image)]) == 0
    err = capsys.readouterr().err
    assert "field gmsh:physical in [0.5, 1.5]" in err
    from PIL import Image
    assert np.asarray(Image.open(image)).max() > 0
    assert main(["render", str(path), "--field", "gmsh:geometrical", "--range", "0:2",
                 "--size", "32x32", "--repetitions", "2", "-q", "-o", str(image)]) == 0


def test_gmsh_physical_groups_colour_the_regions(tmp_path, capsys):
    path = tmp_path / "groups.msh"
    write_gmsh(path, physical=np.array([1, 1, 2, 2, 3, 3, 3, 3]))
    assert main(["info", str(path), "-q"]) == 0
    out = capsys.readouterr().out
    assert "default field: gmsh:physical (no varying data field: the first varying tag" in out
    assert "gmsh:physical (cell): [1, 3]" in out


def test_info_on_a_mesh_without_fields(tmp_path, capsys):
    points, hexes = box(2)
    path = tmp_path / "bare.vtu"
    meshio.write(path, meshio.Mesh(points, [("hexahedron", hexes)]))
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "cells: 8  (HEXAHEDRON 8)" in out and "fields: none" in out
    assert "particles: none to estimate (the mesh has no fields)" in out
    status = main(["render", str(path), "-q", "-o", str(tmp_path / "bare.png")])
    err = capsys.readouterr().err
    assert status == 1 and err.count("\n") == 1 and "no fields" in err


def test_info_estimate_counts_only_the_cells_that_render(tmp_path, capsys):
    # Two unit hexahedra and one inverted copy (top and bottom swapped) far away.
    good = np.vstack([UNIT_HEX, UNIT_HEX + (1, 0, 0)])
    bad = UNIT_HEX[[4, 5, 6, 7, 0, 1, 2, 3]] + (3, 0, 0)
    points = np.vstack([good, bad])
    cells = np.arange(24).reshape(3, 8)
    f = points[:, 0] + points[:, 1]
    path = tmp_path / "inverted.vtu"
    meshio.write(path, meshio.Mesh(points, [("hexahedron", cells)], point_data={"f": f}))
    assert main(["info", str(path), "--size", "64x64", "-q"]) == 0
    out = capsys.readouterr().out
    assert "0 degenerate, 1 inverted" in out
    _, estimate = particles_line(out)
    mesh = pbvr.read(path)
    from pbvr.cli.info import rendering_cells
    assert rendering_cells(mesh).tolist() == [True, True, False]
    # The independent expectation: the two good cells alone, with the whole mesh's particle
    # size, unit distance and range.
    from pbvr.defaults import parameters
    sigma, dt, _ = parameters(mesh, None, None, (64, 64), "perspective", 1)
    only_good = pbvr.Mesh.from_blocks(good, [(CellType.HEXAHEDRON, np.arange(16).reshape(2, 8))],
                                      {"f": f[:16]})
    expected = api.estimate_particles(only_good, "f", scalar_range=(f.min(), f.max()),
                                      particle_size=sigma, unit_distance=dt)
    every = api.estimate_particles(mesh, "f", size=(64, 64))
    assert estimate == pytest.approx(expected, abs=1)
    assert every > expected * 1.2  # the core's sum counts the inverted cell too


def test_rendering_cells_finds_scattered_invalid_cells():
    from pbvr.cli.info import rendering_cells
    rng = np.random.default_rng(3)
    n = 300
    flip = rng.random(n) < 0.1
    pts, conns = [], []
    for i in range(n):
        cell = UNIT_HEX[[4, 5, 6, 7, 0, 1, 2, 3]] if flip[i] else UNIT_HEX
        pts.append(cell + (2.0 * i, 0, 0))
        conns.append(np.arange(8) + 8 * i)
    mesh = pbvr.Mesh.from_blocks(np.vstack(pts), [(CellType.HEXAHEDRON, np.array(conns))],
                                 {"f": np.arange(8.0 * n)})
    np.testing.assert_array_equal(rendering_cells(mesh), ~flip)
