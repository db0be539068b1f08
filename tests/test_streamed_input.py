"""Large inputs read in parts: a .vtu of raw appended arrays read memory-mapped, by cell
ranges (:meth:`VtuFile.read_cells`) and summarised without building the mesh
(:class:`VtuSummary`); a single file sampled in ranges of cells gives the image of the whole
read; ``pbvr info`` streams; a distributed run's ranks read only their ranges."""

from __future__ import annotations

import types as _types
import warnings

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.plan import inputs
from pbvr.distributed import RANGES_PER_RANK, mesh_part, scene_parts
from pbvr.errors import FormatError
from pbvr.io.pieces import chunked_vtu, read_pieces, summarize_pieces
from pbvr.io.vtu import open_vtu, write_vtu
from pbvr.pipeline import PiecesSummary
from pbvr.scene import Scene


def quiet(fn, *a, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        return fn(*a, **kw)


def mixed_file(path):
    """The built-in sample as tetrahedra with, between them, cells pbvr skips (triangles using
    a point far outside the mesh) and a few voxels; and a vector point field and a cell
    field. Returns the path."""
    mesh = pbvr.sample_mesh(tetrahedra=True)
    rng = np.random.default_rng(2)
    n = mesh.n_cells
    conn = mesh.connectivity.reshape(-1, 4)
    far = mesh.n_points  # one extra point, used only by the skipped triangles
    points = np.vstack([mesh.points, [[1e3, 1e3, 1e3]]])
    tri_at = np.sort(rng.choice(n, 50, replace=False))
    cells, kinds = [], []
    j = 0
    for i in range(n):
        while j < len(tri_at) and tri_at[j] == i:
            cells.append([int(conn[i, 0]), int(conn[i, 1]), far])
            kinds.append(5)
            j += 1
        cells.append(list(conn[i]))
        kinds.append(10)
    # Voxels at the end: unit cubes with their own points (VTK voxel node order).
    base = len(points)
    cube = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
    for v in range(3):
        points = np.vstack([points, cube * 0.1 + 0.5 * v])
        cells.append(list(range(base + 8 * v, base + 8 * v + 8)))
        kinds.append(11)
    sizes = np.array([len(c) for c in cells])
    fake = _types.SimpleNamespace(
        points=points, connectivity=np.concatenate([np.asarray(c, np.int64) for c in cells]),
        offsets=np.concatenate([[0], np.cumsum(sizes)]), cell_types=np.array(kinds, np.uint8),
        n_points=len(points), n_cells=len(cells), cell_ids=np.arange(len(cells), dtype=np.uint64),
        point_data={"density": np.append(mesh.point_data["density"], [1.0] + [2.0] * 24),
                    "momentum": np.vstack([mesh.point_data["momentum"], np.ones((25, 3))])},
        cell_data={"rank": np.arange(len(cells), dtype=np.float32)})
    write_vtu(path, fake)
    return path


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    path = mixed_file(tmp_path_factory.mktemp("mixed") / "mixed.vtu")
    return path, quiet(pbvr.io.read, path)


def assert_same_mesh(a, b):
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.cell_types, b.cell_types)
    np.testing.assert_array_equal(a.offsets, b.offsets)
    np.testing.assert_array_equal(a.connectivity, b.connectivity)
    np.testing.assert_array_equal(a.cell_ids, b.cell_ids)
    assert a.point_data.keys() == b.point_data.keys() and a.cell_data.keys() == b.cell_data.keys()
    for k in a.point_data:
        np.testing.assert_array_equal(a.point_data[k], b.point_data[k])
    for k in a.cell_data:
        np.testing.assert_array_equal(a.cell_data[k], b.cell_data[k])


def test_cell_ranges_are_the_whole_reads_cells(mixed):
    path, whole = mixed
    vtu = open_vtu(path)
    assert vtu.ranged() and vtu.n_cells == whole.n_cells + 50  # the triangles are not kept
    kept = np.flatnonzero(vtu.kept())
    rng = np.random.default_rng(7)
    for _ in range(5):
        edges = np.unique(np.concatenate([[0, vtu.n_cells], rng.integers(0, vtu.n_cells, 12)]))
        ranges = [(int(a), int(b)) for a, b in zip(edges[:-1:2], edges[1::2])]
        part = quiet(vtu.read_cells, ranges)
        file_cells = np.concatenate([np.arange(a, b) for a, b in ranges])
        # The kept cells among them, as whole-read cell numbers.
        cells = np.searchsorted(kept, file_cells[np.isin(file_cells, kept)])
        assert_same_mesh(part, mesh_part(whole, cells))
        # The source names the cells read.
        assert f"cells {ranges[0][0]:,}" in part.source


def test_summary_is_the_read_meshs(mixed):
    path, whole = mixed
    s = open_vtu(path).summary()
    assert (s.n_cells, s.n_points) == (whole.n_cells, whole.n_points)
    assert s.cell_type_counts() == whole.cell_type_counts()
    # The far point only the skipped triangles use is not in the bounds.
    for got, want in zip(s.bounds(), whole.bounds()):
        np.testing.assert_array_equal(got, want)
    assert s.bounds()[1].max() < 100
    assert s.field_names() == whole.field_names()
    for spec in ("density", "momentum", "momentum:y", "rank"):
        assert s.field_range(spec) == whole.field_range(spec), spec


def test_summary_pass_over_pieces_reads_no_mesh_and_agrees(tmp_path):
    mesh = pbvr.sample_mesh(tetrahedra=True)
    edges = np.linspace(0, mesh.n_cells, 5).astype(int)
    names = []
    for i in range(4):
        part = mesh_part(mesh, np.arange(edges[i], edges[i + 1]))
        part.cell_ids = np.arange(part.n_cells, dtype=np.uint64)  # numbered across pieces
        write_vtu(tmp_path / f"p{i}.vtu", part)
        names.append(f"p{i}.vtu")
    from test_pieces import write_pvtu

    pvtu = write_pvtu(tmp_path / "all.pvtu", names)
    light = list(summarize_pieces(pvtu))
    assert all(type(p).__name__ == "VtuSummary" for p in light)
    a = PiecesSummary(light, None, all_fields=True)
    b = PiecesSummary(read_pieces(pvtu), None, all_fields=True)
    assert (a.n_cells, a.n_points, a.pieces, a.field, a.scalar_range) == \
        (b.n_cells, b.n_points, b.pieces, b.field, b.scalar_range)
    assert a.field_ranges == b.field_ranges and a.fields == b.fields
    for x, y in zip(a.bounds(), b.bounds()):
        np.testing.assert_array_equal(x, y)


def test_chunked_single_file_renders_the_whole_reads_image(tmp_path, mixed):
    path, _ = mixed
    chunks = chunked_vtu(path, 40_000)
    assert chunks is not None and chunks.count == 6
    assert chunked_vtu(path, 0) is None and chunked_vtu(path, 10 ** 9) is None
    ids = np.concatenate([m.cell_ids for m in quiet(lambda: list(chunks()))])
    np.testing.assert_array_equal(ids, np.arange(len(ids)))
    common = ["render", str(path), "--field", "density", "--size", "96x72", "--repetitions", "8",
              "--opacity", "0:0,1:0.3", "-q", "--force"]
    images = {}
    for n in (0, 40_000, 77_777):
        out = tmp_path / f"c{n}.npy"
        assert quiet(main, common + ["--chunk-cells", str(n), "-o", str(out)]) == 0
        images[n] = np.load(out)
    assert (images[0].max(axis=2) > 0.05).mean() > 0.05
    for n in (40_000, 77_777):
        np.testing.assert_array_equal(images[n], images[0], err_msg=f"{n} cells per range")


def test_info_streams_with_the_same_summary(tmp_path, mixed, capsys):
    path, _ = mixed
    outs = []
    for n in (0, 50_000):
        assert quiet(main, ["info", str(path), "--chunk-cells", str(n), "-q"]) == 0
        outs.append(capsys.readouterr().out.splitlines())
    whole, streamed = outs
    # The boundary faces are counted for a mesh read whole only (faces are matched across the
    # whole mesh; a file read in ranges is not joined).
    assert any(l.lstrip().startswith("surfaces: boundary") for l in whole)
    whole = [l for l in whole if not l.lstrip().startswith("surfaces:")]
    assert [l for l in streamed if "ranges of cells" not in l] == whole
    assert any("read in ranges of cells: 5" in l for l in streamed)


class FakeComm:
    """The calls of the ranged branch of ``scene_parts``: this rank's place, and the
    agreement on the read (every other rank read without an error)."""

    def __init__(self, rank, size):
        self.rank, self.size = rank, size

    def Get_rank(self):
        return self.rank

    def Get_size(self):
        return self.size

    def allgather(self, value):
        return [value if r == self.rank else None for r in range(self.size)]


def test_ranks_read_only_their_ranges(mixed):
    path, whole = mixed
    scene = Scene(input=str(path))
    parts = [quiet(scene_parts, scene, FakeComm(r, 3))[0] for r in range(3)]
    assert all(len(p) == 1 for p in parts)
    parts = [p[0] for p in parts]
    ids = np.sort(np.concatenate([p.cell_ids for p in parts]))
    np.testing.assert_array_equal(ids, whole.cell_ids)
    for p in parts:
        assert p.n_cells < 0.4 * whole.n_cells and p.n_points < whole.n_points
        order = np.searchsorted(whole.cell_ids, p.cell_ids)
        ref = mesh_part(whole, order)
        assert_same_mesh(p, ref)
    assert RANGES_PER_RANK >= 2


def test_a_truncated_file_is_one_line_error(tmp_path, mixed):
    path, _ = mixed
    data = path.read_bytes()
    bad = tmp_path / "cut.vtu"
    bad.write_bytes(data[:len(data) // 2])
    with pytest.raises(FormatError, match="cut.vtu"):
        vtu = open_vtu(bad)
        vtu.read_cells([(0, 10)])
    assert main(["info", str(bad), "-q"]) != 0


def test_streamed_rendering_gives_the_stored_paths_bits(tmp_path):
    """pipeline.render_streamed (members opened a group at a time, each piece's particles
    drawn at once and dropped) against sample_pieces + render with every particle held."""
    from pbvr.pipeline import render_streamed, sample_pieces

    mesh = pbvr.sample_mesh(tetrahedra=True)
    edges = np.linspace(0, mesh.n_cells, 4).astype(int)
    pieces = [mesh_part(mesh, np.arange(edges[i], edges[i + 1])) for i in range(3)]
    tf = pbvr.TransferFunction("viridis", "0:0,0.3:0.05,1:0.3")
    summary = PiecesSummary(pieces, "density")
    cam = pbvr.Camera.default(summary.bounds()).orbit(40, 15)
    kw = dict(repetitions=12, seed=5, size=(80, 64))
    held = quiet(sample_pieces, lambda: iter(pieces), "density", tf, summary=summary, **kw)
    assert len(held) > 5_000
    reference = pbvr.render(held, tf, camera=cam, size=(80, 64))
    for group in (12, 5, 1):
        image, info = quiet(render_streamed, lambda: iter(pieces), "density", tf,
                            summary=summary, camera=cam, group=group, **kw)
        np.testing.assert_array_equal(image, reference, err_msg=f"groups of {group}")
        assert info["particles"] == len(held) and info["passes"] == -(-12 // group)
        assert info["buffer_bytes"] == 12 * 80 * 64 * group
    with pytest.raises(pbvr.errors.OptionError, match="sub-pixel"):
        render_streamed(lambda: iter(pieces), "density", tf, summary=summary, subpixel=2)


def test_render_stream_cli_matches_and_refuses_what_it_cannot_do(tmp_path, mixed):
    path, _ = mixed
    common = ["render", str(path), "--field", "density", "--size", "64x48", "--repetitions",
              "6", "-q", "--force"]
    out_a, out_b = tmp_path / "a.npy", tmp_path / "b.npy"
    assert quiet(main, common + ["-o", str(out_a)]) == 0
    assert quiet(main, common + ["--stream", "--stream-members", "4", "--chunk-cells", "50000",
                                 "-o", str(out_b), "--stats", str(tmp_path / "s.json")]) == 0
    np.testing.assert_array_equal(np.load(out_a), np.load(out_b))
    import json
    stats = json.loads((tmp_path / "s.json").read_text())
    assert stats["stream"] and stats["passes"] == 2 and stats["group"] == 4
    assert main(common + ["--stream", "--subpixel", "2", "-o", str(out_b)]) != 0
    assert main(common + ["--stream-members", "2", "-o", str(out_b)]) != 0


def test_pieces_with_a_constant_default_field_render_like_the_whole_mesh(tmp_path):
    """A mesh whose only field is constant: read whole, its default field maps to the middle
    of a unit range; in pieces (and under the chunked reader) the same, not an error."""
    from test_pieces import write_pvtu

    mesh = pbvr.sample_mesh(tetrahedra=True)
    flat = pbvr.Mesh(mesh.points, mesh.cell_types, mesh.offsets, mesh.connectivity,
                     {"c": np.full(mesh.n_points, 2.5)})
    write_vtu(tmp_path / "whole.vtu", flat)
    edges = np.linspace(0, flat.n_cells, 3).astype(int)
    for i in range(2):
        part = mesh_part(flat, np.arange(edges[i], edges[i + 1]))
        part.cell_ids = np.arange(part.n_cells, dtype=np.uint64)
        write_vtu(tmp_path / f"p{i}.vtu", part)
    pvtu = write_pvtu(tmp_path / "all.pvtu", ["p0.vtu", "p1.vtu"])
    common = ["render", "--size", "64x48", "--repetitions", "4", "-q", "--force"]
    images = []
    for args in ([str(tmp_path / "whole.vtu"), "--chunk-cells", "0"], [str(pvtu)],
                 [str(tmp_path / "whole.vtu"), "--chunk-cells", "100000"]):
        out = tmp_path / f"i{len(images)}.npy"
        assert quiet(main, common + args + ["-o", str(out)]) == 0, args
        images.append(np.load(out))
    assert images[0].max() > 0.05
    for other in images[1:]:
        np.testing.assert_array_equal(other, images[0])
    # A constant field named by the user still needs a range.
    assert main(common + [str(pvtu), "--field", "c", "-o", str(tmp_path / "x.npy")]) != 0


def test_noise_target_and_viewer_read_a_large_file_whole(tmp_path, mixed):
    """Sampling member by member (--target-noise) and the viewer hold the mesh whole: a file
    above --chunk-cells is not cut into ranges for them."""
    path, _ = mixed
    out = tmp_path / "n.npy"
    assert quiet(main, ["render", str(path), "--field", "density", "--size", "48x36",
                        "--chunk-cells", "50000", "--target-noise", "0.05", "--repetitions",
                        "8", "-q", "--force", "-o", str(out)]) == 0
    scene = Scene(input=str(path), chunk_cells=50_000)
    mesh, pieces = quiet(inputs.load, scene, chunked=False)
    assert pieces is None and mesh.n_cells == open_vtu(path).kept().sum()
    assert scene.pieces() is not None
