"""Particle files (.pbvr) and PLY export: the layout, round trips, rendering a saved set,
`pbvr sample` / `pbvr render FILE.pbvr`, and bad files."""

from __future__ import annotations

import json
import struct
import warnings

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.errors import FormatError, OptionError
from pbvr.particle_file import (MAGIC, export_ply, load_particles, read_header,
                                save_particles)

SIZE = (64, 48)
FAST = ("--size", "64x48", "--repetitions", "4")


@pytest.fixture(scope="module")
def mesh():
    return pbvr.sample_mesh(tetrahedra=False)


@pytest.fixture(scope="module")
def transfer():
    return pbvr.TransferFunction("coolwarm", "0:0,0.4:0.05,1:0.3")


@pytest.fixture(scope="module")
def particles(mesh, transfer):
    return pbvr.sample(mesh, "density", transfer, repetitions=4, size=SIZE, seed=7)


@pytest.fixture
def saved(tmp_path, particles, transfer):
    return save_particles(tmp_path / "p.pbvr", particles, transfer)


def bits(arr):
    return np.ascontiguousarray(arr).view(np.uint8).tobytes()


# --- round trip ------------------------------------------------------------------------------

def test_round_trip_is_bit_identical(tmp_path, particles):
    path = save_particles(tmp_path / "p.pbvr", particles)
    loaded = load_particles(path)
    for name in ("positions", "scalars", "normal_codes", "member_offsets"):
        a, b = getattr(particles, name), getattr(loaded, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert bits(a) == bits(b), name
    assert loaded.sigma == particles.sigma
    assert loaded.scalar_range == particles.scalar_range
    assert loaded.options == particles.options
    assert loaded.stats == particles.stats
    assert loaded.repetitions == particles.repetitions == 4
    # Mapped from the file, read-only: a big file is not read into memory.
    assert isinstance(loaded.positions, np.memmap) and not loaded.positions.flags.writeable


def test_transfer_function_is_recorded(saved, particles, transfer):
    loaded = load_particles(saved)
    assert loaded.options["opacity"] == [[0.0, 0.0], [0.4, 0.05], [1.0, 0.3]]
    assert loaded.options["colormap"] == "coolwarm"
    assert {k: v for k, v in loaded.options.items() if k not in ("opacity", "colormap")} == \
        particles.options


def test_layout_as_documented(saved, particles):
    """Read the file with nothing but struct, json and numpy.frombuffer."""
    data = saved.read_bytes()
    assert data[:8] == b"PBVRPART"
    version, length = struct.unpack("<II", data[8:16])
    assert version == 1
    header = json.loads(data[16:16 + length].decode("utf-8"))
    start = -(-(16 + length) // 8) * 8
    assert set(data[16 + length:start]) <= {0}
    n, reps = len(particles), particles.repetitions
    assert header["count"] == n and header["repetitions"] == reps
    assert header["member_offsets_length"] == reps + 1
    assert header["byte_order"] == "little"
    assert header["sigma"] == particles.sigma
    assert header["scalar_range"] == list(particles.scalar_range)
    assert header["field"] == "density"
    assert header["bounds"] == [list(b) for b in particles.options["bounds"]]
    sampling = header["sampling"]
    assert sampling["sampler"] == "poisson" and sampling["seed"] == 7
    assert sampling["subpixel"] == 1 and sampling["unit_distance"] > 0
    pos = start
    for (name, dtype, count), arr in zip(
            [("member_offsets", "<i8", reps + 1), ("positions", "<f4", 3 * n),
             ("scalars", "<f4", n), ("normal_codes", "<u4", n)],
            [particles.member_offsets, particles.positions, particles.scalars,
             particles.normal_codes]):
        entry = next(a for a in header["arrays"] if a["name"] == name)
        assert entry["dtype"] == dtype and start + entry["offset"] == pos
        assert pos % 8 == 0
        nbytes = count * np.dtype(dtype).itemsize
        np.testing.assert_array_equal(np.frombuffer(data, dtype, count, pos), arr.reshape(-1))
        padded = -(-nbytes // 8) * 8
        assert set(data[pos + nbytes:pos + padded]) <= {0}
        pos += padded
    assert pos == len(data)


def test_a_member_range_keeps_its_place_in_the_ensemble(tmp_path, mesh, transfer, particles):
    # Members 2..3 of a 4-member ensemble: the file records which members and of what
    # ensemble, so the loaded set joins a renderer holding members 0..1 and is edited (reuse)
    # as the set in memory is.
    sub = pbvr.sample(mesh, "density", transfer, repetitions=4, members=range(2, 4), size=SIZE, seed=7)
    loaded = load_particles(save_particles(tmp_path / "sub.pbvr", sub, transfer))
    header = read_header(tmp_path / "sub.pbvr")[0]
    assert (header["first_member"], header["ensemble_repetitions"], header["repetitions"]) == (2, 4, 2)
    assert loaded.first_member == 2 and loaded.members == range(2, 4)
    assert loaded.options["repetitions"] == 4
    for name in ("positions", "scalars", "normal_codes", "member_offsets"):
        assert bits(getattr(loaded, name)) == bits(getattr(sub, name))
    cam = pbvr.Camera.default(mesh)
    r = pbvr.Renderer(transfer, camera=cam, size=SIZE, threads=2)
    r.add(particles, range(0, 2))
    r.add(loaded)
    whole = pbvr.render(particles, transfer, camera=cam, size=SIZE, threads=2)
    assert np.array_equal(r.image(), whole)
    edited = pbvr.TransferFunction("coolwarm", "0:0,0.4:0.03,1:0.2")
    a = pbvr.sample(mesh, "density", edited, reuse=sub, size=SIZE)
    b = pbvr.sample(mesh, "density", edited, reuse=loaded, size=SIZE)
    assert a.first_member == b.first_member == 2
    assert bits(a.positions) == bits(b.positions) and bits(a.member_offsets) == bits(b.member_offsets)
    # A header that puts the members beyond its ensemble is refused in one line.
    data = bytearray((tmp_path / "sub.pbvr").read_bytes())
    at = data.index(b'"ensemble_repetitions": 4')
    data[at:at + len(b'"ensemble_repetitions": 4')] = b'"ensemble_repetitions": 3'
    (tmp_path / "bad.pbvr").write_bytes(bytes(data))
    with pytest.raises(FormatError, match="ensemble_repetitions 3"):
        load_particles(tmp_path / "bad.pbvr")


def test_empty_set_round_trip(tmp_path, mesh):
    tf = pbvr.TransferFunction("viridis", "0:0")
    empty = pbvr.sample(mesh, "density", tf, repetitions=3, size=SIZE)
    assert len(empty) == 0
    loaded = load_particles(save_particles(tmp_path / "e.pbvr", empty))
    assert len(loaded) == 0 and loaded.repetitions == 3
    image = pbvr.render(loaded, tf, size=SIZE)
    assert image.shape == (48, 64, 3) and image.max() == 0


def test_replacing_a_mapped_file_keeps_the_old_set(tmp_path, particles, mesh, transfer):
    path = save_particles(tmp_path / "p.pbvr", particles)
    first = load_particles(path)
    other = pbvr.sample(mesh, "density", transfer, repetitions=2, size=SIZE, seed=1)
    save_particles(path, other)
    assert bits(first.positions) == bits(particles.positions)
    assert load_particles(path).repetitions == 2


# --- rendering a saved set -------------------------------------------------------------------

def test_loaded_set_renders_the_same_image(saved, particles, mesh, transfer):
    loaded = load_particles(saved)
    for camera in (pbvr.Camera.default(mesh).orbit(40, -25, 1.3),
                   pbvr.Camera.default(mesh, "orthographic").orbit(-70, 10)):
        for tf in (transfer, pbvr.TransferFunction("grayscale")):
            a = pbvr.render(particles, tf, camera=camera, size=SIZE)
            b = pbvr.render(loaded, tf, camera=camera, size=SIZE)
            assert a.max() > 0.05 and np.array_equal(a, b)
    assert np.array_equal(pbvr.render(particles, transfer, size=SIZE),
                          pbvr.render(loaded, transfer, size=SIZE))


def test_subpixel_set_renders_the_same_image(tmp_path, mesh, transfer):
    sub = pbvr.sample(mesh, "density", transfer, repetitions=1, subpixel=2, size=SIZE)
    loaded = load_particles(save_particles(tmp_path / "s.pbvr", sub))
    assert loaded.options["subpixel"] == 2 and loaded.sigma == sub.sigma
    assert np.array_equal(pbvr.render(sub, transfer, size=SIZE),
                          pbvr.render(loaded, transfer, size=SIZE))


# --- the command line ------------------------------------------------------------------------

def run_cli(capfd, *argv):
    try:
        status = main([str(a) for a in argv])
    except SystemExit as e:
        status = e.code
    out, err = capfd.readouterr()
    return status, out, err


def ok(capfd, *argv):
    status, out, err = run_cli(capfd, *argv)
    assert status == 0, err
    return out, err


def one_line_error(capfd, *argv, needles=()):
    status, out, err = run_cli(capfd, *argv)
    assert status == 1, err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("pbvr: error: "), err
    for needle in needles:
        assert str(needle) in lines[0], (needle, lines[0])
    return lines[0]


SAMPLING = ("--field", "density", "--opacity", "0:0,0.5:0.04,1:0.25", "--seed", "4",
            "--range", "0.5:4")


def test_sample_then_render_equals_render(capfd, tmp_path):
    pbvr_file = tmp_path / "p.pbvr"
    _, err = ok(capfd, "sample", *SAMPLING, *FAST, "--colormap", "coolwarm", "-o", pbvr_file)
    assert "sampled" in err and f"wrote {pbvr_file}" in err
    assert all(line.startswith("pbvr: ") for line in err.splitlines())
    view = ("--azimuth", "30", "--elevation", "15", "--zoom", "1.2", "--size", "64x48")
    direct, saved = tmp_path / "direct.png", tmp_path / "saved.png"
    ok(capfd, "render", *SAMPLING, *FAST, *view, "--colormap", "coolwarm", "-q", "-o", direct)
    _, err = ok(capfd, "render", pbvr_file, *view, "-o", saved)  # the sampled colour map
    assert "particles" in err and f"wrote {saved}" in err
    assert saved.read_bytes() == direct.read_bytes()
    # Another colour map and projection: the same as sampling again with them.
    view2 = ("--colormap", "rainbow", "--projection", "orthographic", "--no-shading",
             "--background", "1,1,1")
    direct2, saved2 = tmp_path / "direct2.png", tmp_path / "saved2.png"
    ok(capfd, "sample", *SAMPLING, *FAST, "--projection", "orthographic", "-o",
       tmp_path / "o.pbvr", "-q")
    ok(capfd, "render", *SAMPLING, *FAST, *view2, "-q", "-o", direct2)
    ok(capfd, "render", tmp_path / "o.pbvr", *view2, "--size", "64x48", "-q", "-o", saved2)
    assert saved2.read_bytes() == direct2.read_bytes()
    assert saved2.read_bytes() != saved.read_bytes()


def test_render_pbvr_range_changes_colours_only(capfd, tmp_path):
    pbvr_file = tmp_path / "p.pbvr"
    ok(capfd, "sample", *SAMPLING, *FAST, "-o", pbvr_file, "-q")
    a, b = tmp_path / "a.npy", tmp_path / "b.npy"
    ok(capfd, "render", pbvr_file, "--size", "64x48", "-q", "-o", a)
    ok(capfd, "render", pbvr_file, "--size", "64x48", "--range", "2:3", "-q", "-o", b)
    ia, ib = np.load(a), np.load(b)
    assert not np.array_equal(ia, ib)
    assert np.array_equal(ia.max(axis=2) > 0, ib.max(axis=2) > 0)  # the same particles


@pytest.mark.parametrize("option", [("--opacity", "0:0.1"), ("--repetitions", "8"),
                                    ("--sampler", "poisson"), ("--particle-size", "0.1"),
                                    ("--field", "density"), ("--seed", "0"),
                                    ("--subpixel", "2"), ("--opacity-unit-distance", "1"),
                                    ("--tetrahedra",)])
def test_render_pbvr_refuses_sampling_options(capfd, saved, tmp_path, option):
    line = one_line_error(capfd, "render", saved, *option, "-o", tmp_path / "x.png",
                          needles=(saved, option[0], "sampling"))
    assert not (tmp_path / "x.png").exists()
    assert "appl" in line and "when sampling" in line


def test_export_ply(capfd, tmp_path):
    ply, pbvr_file = tmp_path / "cloud.ply", tmp_path / "p.pbvr"
    ok(capfd, "sample", *FAST, "--seed", "2", "-o", pbvr_file, "--export-ply", ply, "-q")
    particles = load_particles(pbvr_file)
    header, vertices = parse_ply(ply.read_bytes())
    assert header[:2] == ["ply", "format binary_little_endian 1.0"]
    assert f"element vertex {len(particles)}" in header
    assert [h for h in header if h.startswith("property")] == [
        "property float x", "property float y", "property float z", "property float scalar",
        "property float nx", "property float ny", "property float nz", "property int member"]
    assert len(vertices) == len(particles) > 100
    xyz = np.stack([vertices["x"], vertices["y"], vertices["z"]], axis=1)
    assert bits(xyz) == bits(particles.positions)
    assert bits(vertices["scalar"]) == bits(particles.scalars)
    normals = np.stack([vertices["nx"], vertices["ny"], vertices["nz"]], axis=1)
    np.testing.assert_array_equal(normals, particles.normals)
    np.testing.assert_array_equal(vertices["member"], particles.member_index)
    lengths = np.linalg.norm(normals, axis=1)
    assert np.all((np.abs(lengths - 1) < 1e-5) | (lengths == 0))
    # pbvr render writes the same cloud from the mesh and from the particle file.
    ply2, ply3 = tmp_path / "r.ply", tmp_path / "f.ply"
    ok(capfd, "render", *FAST, "--seed", "2", "-o", tmp_path / "r.png", "--export-ply", ply2,
       "-q")
    ok(capfd, "render", pbvr_file, "--size", "64x48", "-o", tmp_path / "f.png",
       "--export-ply", ply3, "-q")
    assert ply2.read_bytes() == ply.read_bytes() == ply3.read_bytes()
    meshio = pytest.importorskip("meshio")
    m = meshio.read(ply)
    assert m.points.shape == (len(particles), 3)
    np.testing.assert_array_equal(m.point_data["member"], particles.member_index)
    np.testing.assert_array_equal(m.point_data["scalar"], particles.scalars)


def parse_ply(data: bytes):
    """A minimal binary little-endian PLY reader: header lines and the vertex records."""
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    count = next(int(h.split()[2]) for h in header if h.startswith("element vertex"))
    types = {"float": "<f4", "int": "<i4", "uchar": "u1", "double": "<f8"}
    dtype = np.dtype([(h.split()[2], types[h.split()[1]]) for h in header
                      if h.startswith("property")])
    assert len(data) - end == count * dtype.itemsize
    return header, np.frombuffer(data, dtype, count, end)


def test_export_ply_api(tmp_path, particles):
    path = export_ply(tmp_path / "a.ply", particles)
    header, vertices = parse_ply(path.read_bytes())
    assert "comment field density" in header and "comment members 4" in header
    assert len(vertices) == len(particles)


def test_export_ply_keeps_the_colour_values(tmp_path):
    """A set sampled with a colour field writes its colour values as a ``colour`` property."""
    mesh = pbvr.sample_mesh(tetrahedra=False)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        coloured = pbvr.sample(mesh, "density", repetitions=2, size=(32, 24), colour_field="energy")
    header, vertices = parse_ply(export_ply(tmp_path / "c.ply", coloured).read_bytes())
    assert "property float colour" in header and "comment colour_field energy" in header
    assert np.array_equal(vertices["colour"], coloured.colour_scalars)
    assert np.array_equal(vertices["scalar"], coloured.scalars)


# --- outputs are never lost by a typo --------------------------------------------------------

def test_overwrite_rules(tmp_path, particles):
    foreign = tmp_path / "notes.pbvr"
    foreign.write_text("my notes")
    with pytest.raises(OptionError, match="--force"):
        save_particles(foreign, particles)
    assert foreign.read_text() == "my notes"
    save_particles(foreign, particles, force=True)
    assert foreign.read_bytes()[:8] == MAGIC
    save_particles(foreign, particles)  # a file pbvr wrote may be replaced
    with pytest.raises(OptionError, match=r"\.pbvr"):
        save_particles(tmp_path / "p.bin", particles)
    ply = tmp_path / "cloud.ply"
    ply.write_text("ply\nformat ascii 1.0\nend_header\n")
    with pytest.raises(OptionError, match="--force"):
        export_ply(ply, particles)
    export_ply(ply, particles, force=True)
    export_ply(ply, particles)
    with pytest.raises(OptionError, match=r"\.ply"):
        export_ply(tmp_path / "cloud.txt", particles)


def test_cli_refuses_to_overwrite_before_sampling(capfd, tmp_path):
    foreign = tmp_path / "keep.pbvr"
    foreign.write_text("keep")
    one_line_error(capfd, "sample", *FAST, "-o", foreign, needles=(foreign, "--force"))
    assert foreign.read_text() == "keep"
    ply = tmp_path / "keep.ply"
    ply.write_text("keep")
    one_line_error(capfd, "sample", *FAST, "-o", tmp_path / "p.pbvr", "--export-ply", ply,
                   needles=(ply, "--force"))
    assert not (tmp_path / "p.pbvr").exists()
    one_line_error(capfd, "sample", *FAST, "-o", tmp_path / "p.png", needles=(".pbvr",))


# --- bad files -------------------------------------------------------------------------------

def corrupt(saved, how):
    data = bytearray(saved.read_bytes())
    length = struct.unpack("<I", data[12:16])[0]
    if how == "magic":
        data[:8] = b"PBVRPARX"
    elif how == "future version":
        data[8:12] = struct.pack("<I", 3)
    elif how == "truncated arrays":
        data = data[:len(data) - 100]
    elif how == "trailing bytes":
        data += b"\0" * 8
    elif how == "truncated header":
        data = data[:16 + length // 2]
    elif how == "header garbage":
        data[16:16 + length] = b"{" + b"\xff" * (length - 1)
    elif how == "header not json":
        data[16:16 + length] = b"[" * length
    elif how == "header length":
        data[12:16] = struct.pack("<I", len(data) * 4)
    elif how == "wrong count":
        header = json.loads(data[16:16 + length])
        header["count"] += 1
        text = json.dumps(header).encode()
        data = data[:12] + struct.pack("<I", len(text)) + text + data[16 + length:]
    elif how == "member offsets":
        start = -(-(16 + length) // 8) * 8
        data[start + 8:start + 16] = struct.pack("<q", -5)
    elif how == "empty":
        data = b""
    elif how == "preamble":
        data = data[:12]
    saved.write_bytes(bytes(data))
    return saved


BAD = {"magic": "not a pbvr particle file", "future version": "version 3",
       "truncated arrays": "truncated", "trailing bytes": "trailing",
       "truncated header": "truncated", "header garbage": "JSON",
       "header not json": "JSON", "header length": "truncated", "wrong count": "",
       "member offsets": "member offsets", "empty": "not a pbvr particle file",
       "preamble": "truncated"}


@pytest.mark.parametrize("how", list(BAD))
def test_bad_files(capfd, saved, tmp_path, how):
    corrupt(saved, how)
    with pytest.raises(FormatError) as info:
        load_particles(saved)
    message = str(info.value)
    assert message.startswith(f"{saved}: ") and "\n" not in message
    assert BAD[how] in message
    one_line_error(capfd, "render", saved, "-o", tmp_path / "x.png", needles=(saved, BAD[how]))


def test_missing_and_directory_inputs(capfd, tmp_path):
    with pytest.raises(FormatError, match="no such file"):
        load_particles(tmp_path / "none.pbvr")
    with pytest.raises(FormatError, match="directory"):
        read_header(tmp_path)
    one_line_error(capfd, "render", tmp_path / "none.pbvr", "-o", tmp_path / "x.png",
                   needles=("none.pbvr", "no such file"))


def test_a_mesh_is_not_a_particle_file(tmp_path):
    path = tmp_path / "m.pbvr"
    path.write_bytes(b"<VTKFile/>" * 10)
    with pytest.raises(FormatError, match="not a pbvr particle file"):
        load_particles(path)


def test_sampling_warnings_reach_the_cli(capfd, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        status, _, err = run_cli(capfd, "sample", "--tetrahedra", *FAST, "-o",
                                 tmp_path / "t.pbvr", "-q")
    assert status == 0
    assert "warning" in err and "degenerate" in err


def test_info_summarises_a_particle_file(tmp_path, capsys):
    from pbvr.cli import main

    out = tmp_path / "p.pbvr"
    assert main(["sample", "--size", "32x32", "--repetitions", "3", "-q", "-o", str(out)]) == 0
    saved = pbvr.load_particles(out)
    capsys.readouterr()
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"{len(saved):,} particles in 3 members" in text
    assert "field density" in text


def _edit_header(path, edit):
    """Rewrite the header JSON of ``path`` in place (same length: padded with blanks)."""
    data = bytearray(path.read_bytes())
    length = struct.unpack("<I", data[12:16])[0]
    header = json.loads(data[16:16 + length])
    edit(header)
    text = json.dumps(header, separators=(",", ":")).encode()
    assert len(text) <= length
    data[16:16 + length] = text + b" " * (length - len(text))
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("edit, needle", [
    (lambda h: h.update(scalar_range=[5.0, 1.0]), "scalar_range"),
    (lambda h: h.update(scalar_range=[1.0, 1.0]), "scalar_range"),
    (lambda h: h["bounds"][0].__setitem__(1, float("nan")), "bounds"),
    (lambda h: h["sampling"].update(subpixel=1000), "subpixel"),
    (lambda h: h.update(first_member=-1), "first_member"),
])
def test_headers_whose_values_make_no_image_are_refused(capfd, saved, tmp_path, edit, needle):
    _edit_header(saved, edit)
    with pytest.raises(FormatError, match=needle):
        load_particles(saved)
    status = main(["render", str(saved), "-o", str(tmp_path / "x.png"), "-q"])
    err = capfd.readouterr().err
    assert status == 1 and err.startswith(f"pbvr: error: {saved}: ") and err.count("\n") == 1, err
