"""Surfaces drawn with the volume through the API and the command line (docs/CONVENTIONS.md
item 22): the renderer's plumbing, the surface specs, scene files, and the errors."""

import json

import numpy as np
import pytest

import pbvr
from pbvr.cli import main
from pbvr.errors import OptionError
from pbvr.scene import Scene
from pbvr.surface_spec import parse_isosurface, parse_surface
from pbvr.surfaces import Surface


def run_cli(capfd, *argv):
    try:
        status = main([str(a) for a in argv])
    except SystemExit as e:
        status = e.code
    out, err = capfd.readouterr()
    return status, out, err


@pytest.fixture(scope="module")
def blunt():
    mesh = pbvr.sample_mesh(tetrahedra=False)
    return mesh, pbvr.sample(mesh, repetitions=8, size=(64, 48))


def _bounds(particles):
    b = np.asarray(particles.options["bounds"], float).reshape(2, 3)
    return b[0], b[1]


def _square(lo, hi, z, alpha, colour):
    return Surface([[lo[0], lo[1], z], [hi[0], lo[1], z], [hi[0], hi[1], z], [lo[0], hi[1], z]],
                   [[0, 1, 2], [0, 2, 3]], alpha=alpha, colour=colour)


def test_a_clear_surface_changes_no_bit_and_an_opaque_one_hides_the_volume(blunt):
    _, particles = blunt
    lo, hi = _bounds(particles)
    plain = pbvr.render(particles, size=(64, 48), shading=False)
    clear = pbvr.render(particles, size=(64, 48), shading=False,
                        surfaces=[_square(lo, hi, hi[2], 0.0, (1, 0, 0))])
    assert np.array_equal(plain, clear)
    # A wall in front of the whole view (far larger than it), opaque: every pixel is its colour.
    big_lo, big_hi = lo - 100 * (hi - lo), hi + 100 * (hi - lo)
    camera = pbvr.Camera.default(particles.options["bounds"], "orthographic")
    wall = _square(big_lo, big_hi, hi[2] + 0.1 * (hi[2] - lo[2]), 1.0, (0.25, 0.5, 0.75))
    image = pbvr.render(particles, size=(64, 48), shading=False, camera=camera, surfaces=[wall])
    assert np.allclose(image, [0.25, 0.5, 0.75], atol=1e-6)
    # Half opacity: halfway between the wall and the volume behind it, pixel for pixel.
    half = pbvr.render(particles, size=(64, 48), shading=False, camera=camera,
                       surfaces=[wall.with_style(alpha=0.5)])
    behind = pbvr.render(particles, size=(64, 48), shading=False, camera=camera)
    assert np.allclose(half, 0.5 * np.array([0.25, 0.5, 0.75]) + 0.5 * behind, atol=2e-6)


def test_a_renderer_keeps_its_surfaces_and_drops_members_when_they_change(blunt):
    _, particles = blunt
    lo, hi = _bounds(particles)
    s = _square(lo, hi, 0.5 * (lo[2] + hi[2]), 0.5, (1, 1, 1))
    r = pbvr.Renderer(size=(64, 48), surfaces=[s])
    r.add(particles)
    assert r.members == 8 and r.surfaces == [s]
    stats = r.surface_stats()
    assert stats["triangles"] == 2 and stats["surface_pixel_steps"] > 100
    r.surfaces = [s]
    assert r.members == 8
    r.surfaces = [s.with_style(alpha=0.6)]
    assert r.members == 0
    with pytest.raises(OptionError, match="Surface"):
        pbvr.Renderer(surfaces=["boundary"])


def test_surface_specs_parse_with_defaults_names_and_paths():
    b = parse_surface("boundary")
    assert (b.kind, b.alpha, b.colour) == ("boundary", 0.3, (0.85, 0.85, 0.85))
    assert parse_surface("boundary:0.4:red").colour == (1.0, 0.0, 0.0)
    assert parse_surface("boundary:0.4:field").colour is None
    assert parse_surface("boundary:1:0.1,0.2,0.3").colour == (0.1, 0.2, 0.3)
    s = parse_surface("sideset:wall:0.2")
    assert (s.kind, s.target, s.alpha) == ("sideset", "wall", 0.2)
    f = parse_surface("/data/case:3/body.stl:0.7:#ff0000")
    assert (f.kind, f.target, f.alpha, f.colour) == ("file", "/data/case:3/body.stl", 0.7, (1.0, 0.0, 0.0))
    assert parse_surface("body.stl").alpha == 0.5
    i = parse_isosurface("2.5:0.25")
    assert (i.kind, i.target, i.alpha, i.colour) == ("isosurface", 2.5, 0.25, None)
    # Normalised texts parse back to the same spec.
    for spec in (b, s, f, i, parse_surface("clip")):
        assert parse_surface(spec.text) == spec
    for bad in ("boundary:2", "boundary:x", "boundary:0.5:nocolour", "sideset", "boundary:0.5:1,2",
                "boundary:0.1:red:extra"):
        with pytest.raises(OptionError):
            parse_surface(bad)
    with pytest.raises(OptionError):
        parse_isosurface("nan")


def test_a_scene_file_keeps_its_surfaces(tmp_path):
    scene = Scene(surfaces=("boundary:0.25:grey", "isosurface:1.5"))
    path = tmp_path / "scene.json"
    path.write_text(scene.to_json())
    back = Scene.from_json(path)
    assert back.surfaces == scene.surfaces
    assert json.loads(path.read_text())["surfaces"][0].startswith("boundary:0.25:")
    with pytest.raises(OptionError):
        Scene(surfaces=("boundary:7",))


def test_bad_surface_options_give_one_line_before_any_sampling(capfd, tmp_path):
    out = tmp_path / "o.png"
    status, _, err = run_cli(capfd, "render", "--surface", str(tmp_path / "missing.stl"), "-o", out)
    assert status != 0 and "missing.stl" in err and "Traceback" not in err
    assert "sampl" not in err.lower()
    status, _, err = run_cli(capfd, "render", "--surface", "boundary:1.5", "-o", out)
    assert status == 2 and err.strip().count("\n") == 0 and "opacity" in err
    status, _, err = run_cli(capfd, "render", "--isosurface", "abc", "-o", out)
    assert status == 2 and "not a number" in err
    assert not out.exists()
    # Surfaces at a sub-pixel level are drawn (each sub-pixel through its pixel's steps).
    status, _, err = run_cli(capfd, "render", "--surface", "boundary", "--subpixel", "2",
                             "--size", "48x40", "-q", "-o", out)
    assert status == 0 and out.exists(), err


def test_the_viewer_engine_draws_the_scene_surfaces_and_its_controls_edit_them():
    """The view engine draws the boundary into its frames (the final frame equals
    pbvr.render with the same surface) and the viewer's controls turn it into scene texts."""
    pytest.importorskip("trame")
    from types import SimpleNamespace

    from pbvr.viewer.app import ViewerApp
    from pbvr.viewer.engine import ViewEngine

    scene = Scene(repetitions=4, size=(64, 48), surfaces=("boundary:0.4:white",))
    engine = ViewEngine(scene)
    try:
        engine.request()
        assert engine.wait_idle() and engine.error is None, engine.error
        (surface,) = engine.surfaces(scene)
        assert surface.alpha == 0.4 and surface.colour == (1.0, 1.0, 1.0)
        particles = pbvr.sample(engine.mesh, repetitions=4, size=(64, 48))
        want = pbvr.render(particles, scene.transfer, camera=engine.camera, size=(64, 48),
                           surfaces=[surface])
        from pbvr.output import to_uint8
        assert np.array_equal(engine.published.image, to_uint8(want))
        engine.set_scene(scene.replace(surfaces=()))
        assert engine.wait_idle()
        assert not np.array_equal(engine.published.image, to_uint8(want))
    finally:
        engine.close()
    # The controls: the boundary switch and opacity, and the isosurfaces field.
    app = SimpleNamespace(scene=scene)
    state = SimpleNamespace(boundary=True, boundary_alpha=0.25, isosurfaces="2.5:0.5; 3")
    texts = ViewerApp._surfaces(app, state)
    assert texts == ("boundary:0.25:1,1,1", "isosurface:2.5:0.5", "isosurface:3")
    assert Scene(surfaces=texts).surfaces[0] == "boundary:0.25:1,1,1"
    state.boundary = False
    assert ViewerApp._surfaces(app, state) == ("isosurface:2.5:0.5", "isosurface:3")


def test_the_viewer_controls_set_the_colour_field_clip_planes_and_surfaces():
    pytest.importorskip("trame")
    from pbvr.viewer.app import NO_COLOUR_FIELD, ViewerApp

    app = ViewerApp(Scene(repetitions=2, size=(32, 24)), name="pbvr-controls-test")
    try:
        s = app.server.state
        assert s.colour_field == NO_COLOUR_FIELD and "energy" in s.colour_fields
        s.colour_field = "energy"
        s.clip_planes = "3,0,0,1,0,0; 0,0,1,0,0,-1"
        s.boundary, s.boundary_alpha, s.isosurfaces = True, 0.2, "2.5"
        app._on_control()
        assert s.error == "", s.error
        sc = app.scene
        assert sc.colour_field == "energy"
        assert sc.clip_planes == ("3,0,0,1,0,0", "0,0,1,0,0,-1") and len(sc.clip.planes) == 2
        assert sc.surfaces == ("boundary:0.2:0.85,0.85,0.85", "isosurface:2.5:0.5:field")
        s.clip_planes = "1,2"
        app._on_control()
        assert s.error and app.scene.clip_planes == sc.clip_planes  # a bad plane: said, kept
        s.colour_field = NO_COLOUR_FIELD
        s.clip_planes = ""
        app._on_control()
        assert app.scene.colour_field is None and app.scene.clip is None
    finally:
        app.engine.close()


def test_the_command_line_draws_side_sets_files_isosurfaces_and_cut_faces(capfd, tmp_path):
    """Every surface source through pbvr render: an Exodus side set, an STL file written by
    meshio, an isosurface and the cut face of a clip plane; each changes the image, a
    surface of opacity 0 does not."""
    pytest.importorskip("netCDF4")
    import meshio
    from test_exodus_reader import write_new_layout

    exo = tmp_path / "mesh.e"
    write_new_layout(exo)
    fast = ["--size", "48x40", "--repetitions", "4", "--azimuth", "30", "--elevation", "20", "-q"]

    def render(name, *args, source=exo):
        out = tmp_path / f"{name}.npy"
        status, _, err = run_cli(capfd, "render", *([source] if source else []), *fast, *args,
                                 "-o", out)
        assert status == 0, err
        return np.load(out)

    plain = render("plain")
    assert not np.array_equal(render("wall", "--surface", "sideset:wall:0.8:red"), plain)
    assert np.array_equal(render("clear", "--surface", "sideset:wall:0:red"), plain)
    stl = tmp_path / "tri.stl"
    meshio.write_points_cells(stl, np.array([[-5.0, -5, 0.5], [5, -5, 0.5], [0, 5, 0.5]]),
                              [("triangle", np.array([[0, 1, 2]]))])
    assert not np.array_equal(render("stl", "--surface", f"{stl}:0.5:blue"), plain)
    from pbvr.defaults import default_field

    with pytest.warns(pbvr.PbvrWarning, match="skipped"):
        mesh = pbvr.read(exo)
    lo, hi = mesh.field_range(default_field(mesh))
    middle = f"{(lo + hi) / 2:.6g}"
    assert not np.array_equal(render("iso", "--isosurface", f"{middle}:0.5"), plain)
    # The default sample: an isosurface of the density coloured by --color-field (the
    # surface's colours change with the colour field), and a cut face of a clip plane,
    # coloured by the field.
    iso = ["--field", "density", "--isosurface", "1:0.8"]
    by_energy = render("iso_energy", *iso, "--color-field", "energy", source="")
    by_momentum = render("iso_momentum", *iso, "--color-field", "momentum:magnitude", source="")
    assert not np.array_equal(by_energy, by_momentum)
    cut = render("cut", "--clip-plane", "3,0,0,1,0,0", "--surface", "clip", source="")
    clipped = render("clipped", "--clip-plane", "3,0,0,1,0,0", source="")
    assert not np.array_equal(cut, clipped)
    status, _, err = run_cli(capfd, "render", exo, *fast, "--surface", "sideset:nosuch",
                             "-o", tmp_path / "x.png")
    assert status == 1 and "nosuch" in err and len(err.strip().splitlines()) == 1


def test_streamed_and_noise_target_renders_draw_the_surfaces(capfd, tmp_path):
    """--stream gives the bits of the stored path with a surface too; --target-noise draws
    it (an opaque wall in front: the image is the wall wherever it covers)."""
    fast = ["--size", "48x40", "--repetitions", "8", "--azimuth", "30", "-q"]
    outs = {}
    for name, extra in (("stored", []), ("stream", ["--stream", "--stream-members", "3"])):
        out = tmp_path / f"{name}.npy"
        status, _, err = run_cli(capfd, "render", *fast, "--surface", "boundary:0.4:red",
                                 *extra, "-o", out)
        assert status == 0, err
        outs[name] = np.load(out)
    assert np.array_equal(outs["stored"], outs["stream"])
    out = tmp_path / "noise.npy"
    status, _, err = run_cli(capfd, "render", "--size", "48x40", "--target-noise", "0.05",
                             "--repetitions", "16", "--surface", "boundary:1:0,0,1",
                             "--no-shading", "-q", "-o", out)
    assert status == 0, err
    image = np.load(out)
    covered = image[..., 2] > 0.99
    assert covered.mean() > 0.2 and np.allclose(image[covered], [0, 0, 1], atol=1e-6)


def _area(surface) -> float:
    p = surface.positions[surface.triangles]
    return float(0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())


def test_openfoam_patches_are_surfaces(capfd, tmp_path):
    """A case's patches as surfaces: the inlet is the case's 9 faces at z = 0 (8 unit squares
    and a tetrahedron's half square: area 8.5), the patches together are the mesh's boundary
    (same area), a patch coloured by a point field carries its values, and pbvr render and
    pbvr info know them."""
    from pbvr.surfaces import boundary, patch
    from test_openfoam import write_case

    write_case(tmp_path)
    mesh = pbvr.read(tmp_path / "case.foam")
    inlet, walls = patch(mesh, "inlet"), patch(mesh, "walls")
    assert inlet.n_triangles == 8 * 2 + 1 and np.all(inlet.positions[:, 2] == 0)
    assert _area(inlet) == pytest.approx(8.5, abs=1e-12)
    assert _area(inlet) + _area(walls) == pytest.approx(_area(boundary(mesh, subdivisions=1)), rel=1e-12)
    coloured = patch(mesh, "inlet", "p")
    values, _ = mesh.scalar("p")
    used = np.unique(np.asarray(mesh.sets["patches"]["inlet"][1]))
    assert np.array_equal(coloured.scalars, values[used].astype(np.float32))
    with pytest.raises(OptionError, match="no patch 'outlet'"):
        patch(mesh, "outlet")
    with pytest.raises(OptionError, match="point field"):
        patch(mesh, "inlet", "p@cells")
    out = tmp_path / "p.npy"
    fast = ["--size", "40x32", "--repetitions", "4", "-q", "--azimuth", "30", "--elevation", "30"]
    status, _, err = run_cli(capfd, "render", tmp_path / "case.foam", *fast,
                             "--surface", "patch:walls:0.5:field", "-o", out)
    assert status == 0, err
    status, _, err = run_cli(capfd, "render", tmp_path / "case.foam", *fast, "-o", tmp_path / "q.npy")
    assert not np.array_equal(np.load(out), np.load(tmp_path / "q.npy"))
    status, text, _ = run_cli(capfd, "info", tmp_path / "case.foam")
    assert status == 0 and "patches inlet (9 faces), walls (62 faces)" in text


def test_a_mesh_in_pieces_has_the_boundary_of_the_whole(capfd, tmp_path):
    """The boundary of 16 pieces (faces matched across pieces by their corners) is the whole
    mesh's: the same area and triangle count, and pbvr render of the .pvtu with the boundary
    and an isosurface gives the bits of the single file with them."""
    from pbvr.surfaces import boundary, boundary_of_pieces
    from test_pieces import quiet_read, split, write_vtu

    mesh = pbvr.sample_mesh(tetrahedra=True)
    single = tmp_path / "whole.vtu"
    write_vtu(single, mesh, np.arange(mesh.n_cells))
    pvtu = split(mesh, tmp_path / "pieces")
    pieces = [quiet_read(p) for p in sorted((tmp_path / "pieces").glob("piece_*.vtu"))]
    joined = boundary_of_pieces(lambda: iter(pieces))
    whole = boundary(mesh)
    assert joined.n_triangles == whole.n_triangles
    assert _area(joined) == pytest.approx(_area(whole), rel=1e-12)
    # Each piece alone has faces inside the whole (those at the cuts): more than the whole.
    assert sum(boundary(p).n_triangles for p in pieces) > whole.n_triangles
    fast = ["--size", "48x40", "--repetitions", "4", "--azimuth", "30", "--elevation", "20", "-q",
            "--surface", "boundary:0.3:white", "--isosurface", "2:0.5"]
    images = []
    for source in (single, pvtu):
        out = tmp_path / f"{source.stem}.npy"
        status, _, err = run_cli(capfd, "render", source, *fast, "-o", out)
        assert status == 0, err
        images.append(np.load(out))
    assert np.array_equal(images[0], images[1])
    out = tmp_path / "streamed.npy"
    status, _, err = run_cli(capfd, "render", pvtu, *fast, "--stream", "-o", out)
    assert status == 0, err
    assert np.array_equal(np.load(out), images[0])
