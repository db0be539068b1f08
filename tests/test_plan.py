"""The plan: the extent's merge is associative and commutative (any grouping of the parts gives
the same extent, and the extent of the whole mesh), and a mesh decides the same default field,
range and image whole, in pieces, streamed and on 2 and 3 ranks (one plan)."""

import itertools
import shutil
import subprocess
import sys
from functools import reduce
from pathlib import Path

import numpy as np
import pytest

import pbvr
from pbvr.distributed import mesh_part
from pbvr.plan import Extent, resolve
from pbvr.scene import Scene

from test_pieces import split


def parts_of(mesh, n, seed=0):
    """``mesh`` cut into ``n`` parts of consecutive cells at random places."""
    rng = np.random.default_rng(seed)
    cuts = np.sort(rng.choice(np.arange(1, mesh.n_cells), n - 1, replace=False))
    edges = np.concatenate([[0], cuts, [mesh.n_cells]])
    return [mesh_part(mesh, np.arange(a, b)) for a, b in zip(edges[:-1], edges[1:])]


def mixed_mesh():
    """The built-in sample's tetrahedra with fields of every role: an id array, a tag array of
    5 values, a field constant on the first cells' points but varying elsewhere, a vector."""
    mesh = pbvr.sample_mesh(tetrahedra=True)
    n = mesh.n_points
    first_points = np.unique(mesh.connectivity[: 4 * (mesh.n_cells // 16)])
    late = np.ones(n)
    late[first_points] = 0.0
    late[~np.isin(np.arange(n), first_points)] += mesh.points[~np.isin(np.arange(n), first_points), 0]
    data = dict(mesh.point_data)
    mesh.point_data.clear()
    mesh.point_data["node"] = np.arange(n, dtype=np.int64)
    mesh.point_data["region"] = (np.arange(n) % 5).astype(np.int32)
    mesh.point_data["late"] = late
    mesh.point_data.update(data)
    mesh.cell_data["cellvalue"] = np.linspace(-1.0, 2.0, mesh.n_cells)
    return mesh


def test_the_merge_is_associative_and_commutative():
    mesh = mixed_mesh()
    specs = ("momentum:x", "late")
    parts = [Extent.of_mesh(p, specs) for p in parts_of(mesh, 5, seed=1)]
    first = reduce(Extent.merge, parts)
    seen = set()
    for order in itertools.permutations(range(5)):
        seen.add(reduce(Extent.merge, (parts[i] for i in order)))
    # Other groupings: (a b) (c (d e)), (a e) (b d) c, with the identity anywhere.
    a, b, c, d, e = parts
    seen.add(a.merge(b).merge(c.merge(d.merge(e))))
    seen.add((a.merge(e)).merge(b.merge(d)).merge(c))
    seen.add(Extent().merge(first).merge(Extent()))
    assert seen == {first}
    # What the defaults follow is the whole mesh's: bounds, cells, types, roles and ranges
    # (points shared by two parts count twice: the parts' own points).
    whole = Extent.of_mesh(mesh, specs)
    assert decisions(first) == decisions(whole)
    assert first.parts == 5 and whole.parts == 1


def decisions(extent):
    return (extent.lower, extent.upper, extent.n_cells, extent.cell_types, extent.spec_ranges,
            [(f.name, f.location, f.components, f.role, f.varies, f.lo, f.hi, f.nonfinite)
             for f in extent.fields], extent.choose_field())


def test_the_extent_of_the_whole_is_the_meshs_own():
    mesh = mixed_mesh()
    e = Extent.of_mesh(mesh, ("momentum:y",))
    assert e.n_cells == mesh.n_cells and e.n_points == mesh.n_points
    np.testing.assert_array_equal(e.bounds()[0], mesh.bounds()[0])
    assert e.cell_type_counts() == mesh.cell_type_counts()
    assert e.field_names() == mesh.field_names()
    for name in mesh.field_names():
        assert e.field_range(name) == mesh.field_range(name), name
    assert e.field_range("momentum:y") == mesh.field_range("momentum:y")
    roles = {n: e.field_role(n) for n in mesh.field_names()}
    assert roles["node"] == "id" and roles["region"] == "tag" and roles["late"] == "data"
    assert roles["cellvalue"] == "data"
    assert e.choose_field() == pbvr.defaults.choose_field(mesh)
    assert e.default_field() == "late"


def test_a_part_without_cells_adds_its_points_only():
    mesh = mixed_mesh()
    empty = mesh_part(mesh, np.arange(0))
    e = Extent.of_mesh(mesh)
    got = Extent.of_mesh(empty).merge(e)
    assert got.fields == e.fields and got.n_cells == e.n_cells
    assert Extent.of_mesh(empty).parts == 0


def test_the_roles_follow_the_whole_not_the_first_part():
    """Field ``late`` is constant on the first sixteenth of the cells: that part alone would
    pass it over; merged over every part it is the default, as for the whole mesh."""
    mesh = mixed_mesh()
    parts = parts_of(mesh, 16)
    first = Extent.of_mesh(mesh_part(mesh, np.arange(mesh.n_cells // 16)))
    assert first.default_field() != "late"
    assert Extent.of_parts(parts).default_field() == "late"
    # An integer array with few values in each part but many over the whole is not a tag.
    ids = np.repeat(np.arange(mesh.n_cells // 100 + 1), 100)[: mesh.n_cells].astype(np.int32)
    mesh.cell_data["blocky"] = ids
    parts = parts_of(mesh, 64)
    assert Extent.of_mesh(parts[0]).field_role("blocky") == "tag"
    assert Extent.of_parts(parts).field_role("blocky") == Extent.of_mesh(mesh).field_role("blocky")


def test_resolve_decides_every_default_once():
    mesh = mixed_mesh()
    extent = Extent.of_parts(parts_of(mesh, 3))
    plan = resolve(Scene(size=(80, 60)), extent)
    assert plan.field == "late" and plan.scalar_range == mesh.field_range("late")
    assert plan.particle_size == pbvr.default_particle_size(mesh, (80, 60))
    assert plan.unit_distance == pbvr.default_unit_distance(mesh)
    assert plan.repetitions == pbvr.DEFAULT_REPETITIONS
    assert plan.camera == Scene(size=(80, 60)).view_camera(mesh)  # the CLI's view
    as_json = plan.to_dict()
    assert as_json["field"] == "late" and as_json["size"] == [80, 60]
    with pytest.raises(pbvr.OptionError, match="is constant"):
        resolve(Scene(field="late", scalar_range=None), Extent.of_mesh(parts_of(mesh, 16)[0]))
    with pytest.raises(pbvr.FieldError, match="no field 'nope'"):
        resolve(Scene(field="nope"), extent)
    plan = resolve(Scene(colour_field="momentum:x"), Extent.of_parts(parts_of(mesh, 3),
                                                                    ("momentum:x",)))
    assert plan.colour_range == mesh.field_range("momentum:x")


BIN = Path(sys.executable).parent
MPIEXEC = shutil.which("mpiexec", path=str(BIN)) or shutil.which("mpiexec")


def test_a_mesh_in_pieces_gets_one_field_range_and_image_everywhere(tmp_path):
    """Before the plan, a mesh in pieces took its default field from its first piece in one
    process and over all ranks under mpiexec: here ``late`` (constant on the first piece)
    was passed over in one process only. Now whole, in pieces, streamed and on 2 and 3 ranks
    give the same field, range and image."""
    import json

    from pbvr.cli import main
    from pbvr.io.vtu import write_vtu

    mesh = mixed_mesh()
    whole = tmp_path / "whole.vtu"
    write_vtu(whole, mesh)
    pvtu = split(mesh, tmp_path / "pieces")
    opts = ["--size", "64x48", "--repetitions", "6", "--opacity", "0:0,1:0.3", "-q", "--force"]

    def run(name, inp, *extra, ranks=0):
        out, stats = tmp_path / f"{name}.npy", tmp_path / f"{name}.json"
        argv = ["render", str(inp), *opts, *extra, "-o", str(out), "--stats", str(stats)]
        if ranks:
            done = subprocess.run([MPIEXEC, "-n", str(ranks), str(BIN / "pbvr"), *argv],
                                  capture_output=True, text=True, timeout=300)
            assert done.returncode == 0, done.stderr
        else:
            assert main(argv) == 0
        return np.load(out), json.loads(stats.read_text())

    ref, ref_stats = run("whole", whole)
    assert ref_stats["scalar_range"] == list(mesh.field_range("late"))
    runs = [("pieces", pvtu), ("stream", pvtu, "--stream")]
    if MPIEXEC is not None:
        runs += [("n2", pvtu, {"ranks": 2}), ("n3", pvtu, {"ranks": 3})]
    for name, inp, *extra in runs:
        kw = extra.pop() if extra and isinstance(extra[-1], dict) else {}
        got, stats = run(name, inp, *extra, **kw)
        np.testing.assert_array_equal(got, ref, err_msg=name)
        if "scalar_range" in stats:
            assert stats["scalar_range"] == ref_stats["scalar_range"], name


def test_the_plan_in_stats_is_what_sampling_did(tmp_path):
    """``pbvr render --stats``: the plan (decided once from the extent) names the field, range,
    particle size and unit distance the particles were sampled with, whole and in pieces."""
    import json

    from pbvr.cli import main

    mesh = mixed_mesh()
    pvtu = split(mesh, tmp_path / "pieces")
    for inp in (None, pvtu):
        stats = tmp_path / "s.json"
        argv = ["render", *([str(inp)] if inp else ["--tetrahedra"]), "--size", "48x40",
                "--repetitions", "3", "--opacity", "0:0,1:0.2", "-q", "--force",
                "-o", str(tmp_path / "o.png"), "--stats", str(stats)]
        assert main(argv) == 0
        got = json.loads(stats.read_text())
        plan = got["plan"]
        assert plan["scalar_range"] == got["scalar_range"]
        assert plan["particle_size"] == got["particle_size"]
        assert plan["unit_distance"] == got["unit_distance"]
        assert plan["repetitions"] == got["repetitions"] == 3
        assert plan["field"] == ("late" if inp else "density")
        assert plan["cells"] == got["cells"]


def test_sampling_with_the_plans_values_is_sampling_with_the_defaults():
    """The plan's values given explicitly (``Plan.sampling_kwargs``) sample the same particles
    as the defaults do, and its view draws the same image (the plan decides what sampling and
    drawing would have decided)."""
    mesh = pbvr.sample_mesh(tetrahedra=True)
    scene = Scene(tetrahedra=True, size=(48, 40), repetitions=3, opacity="0:0,1:0.2",
                  azimuth=20, colour_field="energy")
    plan = resolve(scene, Extent.of_mesh(mesh, ("energy",)))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        implicit = pbvr.sample(mesh, None, scene.transfer, **scene.sampling_kwargs(True))
        explicit = pbvr.sample(mesh, plan.field, scene.transfer, **plan.sampling_kwargs())
    for name in ("positions", "scalars", "normal_codes", "member_offsets", "colour_scalars"):
        np.testing.assert_array_equal(getattr(explicit, name), getattr(implicit, name))
    assert explicit.options["particle_size"] == implicit.options["particle_size"]
    a = pbvr.render(implicit, scene.transfer, **scene.view_kwargs(mesh))
    b = pbvr.render(explicit, scene.transfer, **plan.view_kwargs())
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("ranks", [0, 2])
def test_a_streamed_image_beyond_memory_is_one_line(tmp_path, ranks):
    """``--stream`` at 16000 x 16000 under a 2 GB address space: refused in one line before
    any work (the core's allocation would abort the process), on one process and on ranks."""
    import resource

    if ranks and MPIEXEC is None:
        pytest.skip("no mpiexec (pip install mpich)")

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))

    argv = [str(BIN / "pbvr"), "render", "--stream", "--size", "16000x16000",
            "--repetitions", "4", "-q", "-o", str(tmp_path / "big.png")]
    if ranks:
        argv = [MPIEXEC, "-n", str(ranks)] + argv
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300, preexec_fn=limit)
    assert done.returncode == 1, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.startswith("pbvr:")]
    assert len(lines) == 1 and "Z-buffers" in lines[0], done.stderr
    assert not (tmp_path / "big.png").exists()
