"""The Python API: sample, render, estimates, defaults, the camera and the error classes."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import pbvr
from pbvr import (Camera, FieldError, FormatError, MeshError, OptionError, ParticleSet,
                  PbvrError, TransferFunction)
from pbvr.io.structured import split_hexahedra_to_tetrahedra
from pbvr.mesh import CellType

from conftest import BOX_LOWER, BOX_UPPER, build_box_mesh

SIZE = (64, 48)
GRADIENT = np.array([1.0, 2.0, 3.0])


def linear(points):
    return points @ GRADIENT


def lin_mesh(kind):
    mesh = build_box_mesh(point_data={"lin": linear})
    return mesh if kind == "hexahedra" else split_hexahedra_to_tetrahedra(mesh)


def sample(mesh, field="f", **kw):
    kw.setdefault("repetitions", 4)
    kw.setdefault("size", SIZE)
    return pbvr.sample(mesh, field, **kw)


# --- sample ---------------------------------------------------------------------------------

def test_sample_arrays(small_mesh):
    p = sample(small_mesh, repetitions=5, seed=1)
    assert isinstance(p, ParticleSet)
    n = len(p)
    assert n > 1000
    assert p.positions.shape == (n, 3) and p.positions.dtype == np.float32
    assert p.scalars.shape == (n,) and p.scalars.dtype == np.float32
    assert p.normal_codes.shape == (n,) and p.normal_codes.dtype == np.uint32
    assert p.member_offsets.shape == (6,) and p.member_offsets.dtype == np.int64
    for a in (p.positions, p.scalars, p.normal_codes, p.member_offsets):
        assert a.flags.c_contiguous
    assert p.positions.base is not None or p.positions.flags.owndata
    assert p.member_offsets[0] == 0 and len(p) == p.member_offsets[-1]
    assert p.repetitions == 5
    assert p.nbytes == 20 * n == ParticleSet.BYTES_PER_PARTICLE * n
    assert p.stats["particles"] == n and p.stats["cells"] == small_mesh.n_cells
    assert p.options["field"] == "f" and p.options["repetitions"] == 5


def test_member_runs(small_mesh):
    p = sample(small_mesh, repetitions=6)
    counts = np.diff(p.member_offsets)
    assert (counts > 0).all()
    index = p.member_index
    assert index.shape == (len(p),)
    assert (np.diff(index) >= 0).all()
    np.testing.assert_array_equal(np.bincount(index, minlength=6), counts)
    for m in range(6):
        assert (index[p.member(m)] == m).all()
    # Members are independent draws of the same process: similar sizes, different positions.
    assert counts.max() < 1.2 * counts.min()
    first, second = p.positions[p.member(0)], p.positions[p.member(1)]
    assert not np.array_equal(first[:100], second[:100])


def test_normals_unit_or_zero(small_mesh):
    p = sample(small_mesh)
    normals = p.normals
    assert normals.shape == (len(p), 3) and normals.dtype == np.float32
    norms = np.linalg.norm(normals, axis=1)
    assert np.all((np.abs(norms - 1.0) < 1e-5) | (norms == 0.0))
    # df/dz = 0.5 everywhere: every particle of the point field has a normal.
    assert np.all(np.abs(norms - 1.0) < 1e-5)


@pytest.mark.parametrize("kind", ["hexahedra", "tetrahedra"])
def test_normals_follow_the_gradient_and_scalars_interpolate(kind):
    mesh = lin_mesh(kind)
    p = sample(mesh, "lin")
    direction = GRADIENT / np.linalg.norm(GRADIENT)
    cos = np.abs(p.normals.astype(np.float64) @ direction)
    assert cos.min() > 0.999
    expected = linear(p.positions.astype(np.float64))
    np.testing.assert_allclose(p.scalars, expected, atol=1e-4 * np.abs(expected).max())


def test_cell_field_particles_have_no_normals(small_hex_mesh):
    cell_values = np.arange(small_hex_mesh.n_cells, dtype=np.float64)
    mesh = pbvr.Mesh(small_hex_mesh.points, small_hex_mesh.cell_types, small_hex_mesh.offsets,
                     small_hex_mesh.connectivity, cell_data={"c": cell_values})
    p = sample(mesh, "c", transfer=TransferFunction(opacity="0:0.1"))
    assert len(p) > 0 and p.options["field_location"] == "cell"
    assert (p.normal_codes == 0).all() and (p.normals == 0).all()
    assert set(np.unique(p.scalars)) <= set(cell_values.astype(np.float32))


def test_particles_lie_inside_the_mesh(small_mesh):
    p = sample(small_mesh, repetitions=8)
    lo, hi = small_mesh.bounds()
    np.testing.assert_allclose(lo, BOX_LOWER)
    np.testing.assert_allclose(hi, BOX_UPPER)
    eps = 1e-5 * np.linalg.norm(hi - lo)
    assert (p.positions >= lo - eps).all() and (p.positions <= hi + eps).all()
    f = small_mesh.point_data["f"]
    assert p.scalars.min() >= f.min() - 1e-5 and p.scalars.max() <= f.max() + 1e-5
    # They fill the box: each octant holds particles.
    octant = ((p.positions > 0.5 * (lo + hi)).astype(int) * [1, 2, 4]).sum(axis=1)
    assert set(np.unique(octant)) == set(range(8))


def _expected_per_member(tf, t_of, lo, hi, sigma, dt, n=80):
    """Midpoint-rule integral over the box of rho(t(x)) = -ln(1 - alpha) / dt / sigma^2 (the
    density is tabulated at the table entries and interpolated linearly between them), and
    the share of it where t > 1/2."""
    axes = [lo[k] + (np.arange(n) + 0.5) * (hi[k] - lo[k]) / n for k in range(3)]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    t = t_of(np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1))
    table = -np.log1p(-tf.opacity_table.astype(np.float64)) / dt / sigma**2
    rho = np.interp(t, np.linspace(0.0, 1.0, tf.resolution), table)
    cell = np.prod((hi - lo) / n)
    return rho.sum() * cell, rho[t > 0.5].sum() / rho.sum()


@pytest.mark.parametrize("kind", ["hexahedra", "tetrahedra"])
def test_poisson_sampler_count_and_distribution(kind):
    mesh = lin_mesh(kind)
    tf = TransferFunction("viridis", "0:0.01,1:0.3")
    p = sample(mesh, "lin", transfer=tf, repetitions=16)
    lo, hi = (np.asarray(b) for b in mesh.bounds())
    smin, smax = p.scalar_range
    lin = mesh.point_data["lin"]
    assert (smin, smax) == (lin.min(), lin.max())
    per_member, upper_share = _expected_per_member(
        tf, lambda q: (linear(q) - smin) / (smax - smin), lo, hi, p.sigma,
        p.options["unit_distance"])
    assert len(p) > 20000
    assert len(p) / 16 == pytest.approx(per_member, rel=0.03)
    t = (p.scalars - smin) / (smax - smin)
    assert np.mean(t > 0.5) == pytest.approx(upper_share, abs=0.02)


@pytest.mark.parametrize("sampler", ["poisson", "metropolis", "uniform"])
def test_samplers_give_particles_in_range(small_tet_mesh, sampler):
    p = sample(small_tet_mesh, sampler=sampler)
    assert len(p) > 1000 and p.options["sampler"] == sampler
    lo, hi = p.scalar_range
    assert p.scalars.min() >= lo - 1e-6 and p.scalars.max() <= hi + 1e-6


def test_sample_is_deterministic_across_threads(small_tet_mesh):
    a = sample(small_tet_mesh, seed=11, threads=1)
    b = sample(small_tet_mesh, seed=11, threads=2)
    for name in ("positions", "scalars", "normal_codes", "member_offsets"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    c = sample(small_tet_mesh, seed=12, threads=2)
    assert len(c) != len(a) or not np.array_equal(c.positions, a.positions)


def test_subpixel_particles(small_tet_mesh):
    plain = sample(small_tet_mesh, repetitions=8)
    sub = sample(small_tet_mesh, repetitions=8, subpixel=2)
    assert sub.sigma == pytest.approx(plain.sigma / 2)
    assert len(sub) / len(plain) == pytest.approx(4.0, rel=0.08)


# --- render ---------------------------------------------------------------------------------

def test_render_image(small_mesh):
    p = sample(small_mesh)
    image = pbvr.render(p, size=(40, 30))
    assert image.shape == (30, 40, 3) and image.dtype == np.float32
    assert image.min() >= 0.0 and image.max() <= 1.0
    assert image.max() > 0.05
    assert (image[0, 0] == 0).all() and (image[-1, -1] == 0).all()


def test_render_background(small_tet_mesh):
    p = sample(small_tet_mesh)
    image = pbvr.render(p, size=SIZE, background=(1.0, 0.5, 0.25))
    np.testing.assert_array_equal(image[0, 0], np.float32([1.0, 0.5, 0.25]))
    np.testing.assert_array_equal(image[-1, 0], np.float32([1.0, 0.5, 0.25]))


def test_render_members(small_tet_mesh):
    p = sample(small_tet_mesh, repetitions=6)
    full = pbvr.render(p, size=SIZE)
    one = pbvr.render(p, size=SIZE, members=1)
    assert not np.array_equal(full, one)
    first = p.member(0)
    alone = ParticleSet(p.positions[first].copy(), p.scalars[first].copy(),
                        p.normal_codes[first].copy(), np.array([0, first.stop], np.int64),
                        p.sigma, p.scalar_range, options=p.options)
    np.testing.assert_array_equal(one, pbvr.render(alone, size=SIZE))


def test_render_is_deterministic(small_tet_mesh):
    p = sample(small_tet_mesh)
    a = pbvr.render(p, size=SIZE, threads=1)
    b = pbvr.render(p, size=SIZE, threads=2)
    c = pbvr.render(p, size=SIZE)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)


def test_render_default_camera_is_the_mesh_default(small_tet_mesh):
    p = sample(small_tet_mesh)
    np.testing.assert_array_equal(
        pbvr.render(p, size=SIZE),
        pbvr.render(p, size=SIZE, camera=Camera.default(small_tet_mesh)))
    turned = pbvr.render(p, size=SIZE, camera=Camera.default(small_tet_mesh).orbit(90))
    assert not np.array_equal(turned, pbvr.render(p, size=SIZE))


def test_render_shading_and_colour(small_tet_mesh):
    tf = TransferFunction("grayscale")
    p = sample(small_tet_mesh, transfer=tf)
    shaded = pbvr.render(p, tf, size=SIZE)
    flat = pbvr.render(p, tf, size=SIZE, shading=False)
    assert not np.array_equal(shaded, flat)
    np.testing.assert_allclose(flat[..., 0], flat[..., 1], atol=1e-6)
    np.testing.assert_allclose(flat[..., 0], flat[..., 2], atol=1e-6)
    red = TransferFunction([(0, 1, 0, 0), (1, 1, 0, 0)])
    image = pbvr.render(p, red, size=SIZE, shading=False)
    assert image[..., 0].max() > 0.05 and image[..., 1:].max() == 0.0


def test_save_image_round_trip(small_tet_mesh, tmp_path):
    image = pbvr.render(sample(small_tet_mesh), size=SIZE)
    npy = pbvr.save_image(tmp_path / "a.npy", image)
    np.testing.assert_array_equal(np.load(npy), image)
    from PIL import Image
    png = pbvr.save_image(tmp_path / "a.png", image)
    with Image.open(png) as im:
        assert im.size == SIZE
        got = np.asarray(im)
    np.testing.assert_array_equal(got, (np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8))
    foreign = tmp_path / "b.png"
    foreign.write_bytes(b"keep me")
    with pytest.raises(OptionError, match="--force"):
        pbvr.save_image(foreign, image)
    assert foreign.read_bytes() == b"keep me"
    pbvr.save_image(foreign, image, force=True)
    assert foreign.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --- estimate_particles ---------------------------------------------------------------------

def test_estimate_positive_and_linear_in_repetitions(small_mesh):
    one = pbvr.estimate_particles(small_mesh, "f", repetitions=1, size=SIZE)
    assert one > 100
    for r in (2, 7, 64):
        assert pbvr.estimate_particles(small_mesh, "f", repetitions=r, size=SIZE) == \
            pytest.approx(r * one, rel=1e-12)
    # Smaller particles (a larger image) mean more of them: sigma^-2.
    big = pbvr.estimate_particles(small_mesh, "f", repetitions=1, size=(128, 96))
    assert big == pytest.approx(4 * one, rel=1e-9)


def test_estimate_matches_the_uniform_sampler_on_tetrahedra(small_tet_mesh):
    tf = TransferFunction("viridis", "0:0.02,1:0.2")
    estimate = pbvr.estimate_particles(small_tet_mesh, "f", tf, repetitions=16, size=SIZE)
    p = sample(small_tet_mesh, transfer=tf, repetitions=16, sampler="uniform")
    assert estimate > 20000
    assert len(p) == pytest.approx(estimate, rel=0.02)


# --- defaults -------------------------------------------------------------------------------

def test_default_unit_distance(small_mesh):
    diagonal = float(np.linalg.norm(BOX_UPPER - BOX_LOWER))
    assert pbvr.default_unit_distance(small_mesh) == pytest.approx(diagonal / 100, rel=1e-12)
    assert sample(small_mesh).options["unit_distance"] == pytest.approx(diagonal / 100)


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_default_particle_size(small_mesh, projection):
    size = (100, 50)
    centre = 0.5 * (BOX_LOWER + BOX_UPPER)
    cam = Camera.default(small_mesh, projection)
    sigma = pbvr.default_particle_size(small_mesh, size, projection)
    assert sigma == pytest.approx(cam.pixel_width(centre, size[1]), rel=1e-12)
    # Independently: the pixel width at the focal point of the default view.
    np.testing.assert_allclose(cam.focal_point, centre)
    if projection == "perspective":
        d = np.linalg.norm(np.subtract(cam.position, cam.focal_point))
        expected = 2 * d * math.tan(math.radians(cam.view_angle) / 2) / size[1]
    else:
        expected = 2 * cam.parallel_scale / size[1]
    assert sigma == pytest.approx(expected, rel=1e-9)
    p = sample(small_mesh, size=size, projection=projection)
    assert p.options["particle_size"] == pytest.approx(sigma)
    assert p.sigma == pytest.approx(sigma)


def test_default_camera_frames_the_bounding_sphere(small_mesh):
    cam = Camera.default(small_mesh)
    centre = 0.5 * (BOX_LOWER + BOX_UPPER)
    radius = 0.5 * np.linalg.norm(BOX_UPPER - BOX_LOWER)
    offset = np.subtract(cam.position, cam.focal_point)
    assert offset[0] == pytest.approx(0) and offset[1] == pytest.approx(0) and offset[2] > 0
    assert radius / np.linalg.norm(offset) == pytest.approx(math.sin(math.radians(15)))
    np.testing.assert_allclose(cam.focal_point, centre)
    assert cam.view_up == (0.0, 1.0, 0.0) and cam.view_angle == 30.0


def test_default_field_is_the_first_point_field(small_mesh):
    p = pbvr.sample(small_mesh, repetitions=1, size=SIZE)
    assert p.options["field"] == "f"
    f = small_mesh.point_data["f"]
    assert p.scalar_range == (f.min(), f.max())


def test_vector_field_components(small_mesh):
    v = small_mesh.point_data["v"]
    mag = pbvr.sample(small_mesh, "v:magnitude", repetitions=1, size=SIZE)
    np.testing.assert_allclose(mag.scalar_range, [np.linalg.norm(v, axis=1).min(),
                                                  np.linalg.norm(v, axis=1).max()])
    y = pbvr.sample(small_mesh, "v:y", repetitions=1, size=SIZE)
    np.testing.assert_allclose(y.scalar_range, [v[:, 1].min(), v[:, 1].max()])


# --- camera ---------------------------------------------------------------------------------

def test_orbit_azimuth_90(small_mesh):
    cam = Camera.default(small_mesh)
    turned = cam.orbit(azimuth=90)
    assert turned.focal_point == pytest.approx(cam.focal_point)
    before = np.subtract(cam.position, cam.focal_point)
    after = np.subtract(turned.position, turned.focal_point)
    assert np.linalg.norm(after) == pytest.approx(np.linalg.norm(before))
    assert np.dot(before, after) == pytest.approx(0.0, abs=1e-9 * np.dot(before, before))
    up = np.asarray(cam.view_up)
    assert np.dot(after, up) == pytest.approx(np.dot(before, up), abs=1e-9)
    # VTK's Azimuth: a right-handed rotation about view-up; +z seen from above goes to +x.
    np.testing.assert_allclose(after, [np.linalg.norm(before), 0, 0], atol=1e-9)
    back = cam.orbit(azimuth=360)
    np.testing.assert_allclose(back.position, cam.position, atol=1e-9)


def test_orbit_elevation_and_zoom(small_mesh):
    cam = Camera.default(small_mesh)
    up = cam.orbit(elevation=30)
    before = np.subtract(cam.position, cam.focal_point)
    after = np.subtract(up.position, up.focal_point)
    cos = np.dot(before, after) / np.dot(before, before)
    assert cos == pytest.approx(math.cos(math.radians(30)))
    assert after[1] > 0 and after[0] == pytest.approx(0, abs=1e-9)

    # Zoom keeps the position and magnifies: the pixel width at the focal point halves.
    for projection in ("perspective", "orthographic"):
        cam = Camera.default(small_mesh, projection)
        zoomed = cam.orbit(zoom=2)
        assert zoomed.position == pytest.approx(cam.position)
        assert zoomed.view_angle < cam.view_angle or projection == "orthographic"
        assert zoomed.pixel_width(cam.focal_point, 100) == \
            pytest.approx(cam.pixel_width(cam.focal_point, 100) / 2, rel=1e-9)
    assert Camera.default(small_mesh, "orthographic").orbit(zoom=4).parallel_scale == \
        pytest.approx(Camera.default(small_mesh, "orthographic").parallel_scale / 4)
    with pytest.raises(OptionError, match="zoom"):
        cam.orbit(zoom=0)


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_camera_json_round_trip(small_mesh, tmp_path, projection):
    cam = Camera.default(small_mesh, projection).orbit(30, 20, 1.3)
    text = cam.to_json()
    assert set(json.loads(text)) == {"position", "focal_point", "view_up", "view_angle",
                                     "parallel_scale", "parallel_projection"}
    path = tmp_path / "cam.json"
    path.write_text(text)
    back = Camera.from_json(path)
    assert back == cam
    assert back.parallel_projection == (projection == "orthographic")


def test_camera_json_defaults(tmp_path):
    path = tmp_path / "cam.json"
    path.write_text(json.dumps({"position": [0, 0, 5], "focal_point": [0, 0, 0]}))
    cam = Camera.from_json(path)
    assert cam.view_up == (0.0, 1.0, 0.0) and cam.view_angle == 30.0
    assert cam.parallel_projection is False


@pytest.mark.parametrize("content, match", [
    ({"position": [0, 0, 5], "focal_point": [0, 0, 0], "roll": 3}, "roll"),
    ({"focal_point": [0, 0, 0]}, "position"),
    ("[1, 2", "JSON"),
    ({"position": [0, 0, 5], "focal_point": [0, 0, 0], "view_up": [0, 0, 1]}, "parallel"),
])
def test_camera_json_errors(tmp_path, content, match):
    path = tmp_path / "cam.json"
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    with pytest.raises(OptionError, match=match):
        Camera.from_json(path)


def test_unknown_projection(small_mesh):
    with pytest.raises(OptionError, match="projection"):
        Camera.default(small_mesh, "fisheye")


# --- errors ---------------------------------------------------------------------------------

def test_error_hierarchy():
    for cls, builtin in ((MeshError, ValueError), (FieldError, KeyError),
                         (FormatError, ValueError), (OptionError, ValueError)):
        assert issubclass(cls, PbvrError) and issubclass(cls, builtin)
    assert issubclass(PbvrError, Exception) and not issubclass(PbvrError, ValueError)
    assert str(FieldError("no field 'x'")) == "no field 'x'"


def test_errors_raised_by_the_api(small_mesh, tmp_path):
    with pytest.raises(KeyError) as e:
        small_mesh.scalar("nosuch")
    assert isinstance(e.value, FieldError) and "f, v" in str(e.value)
    with pytest.raises(ValueError) as e:
        pbvr.Mesh(np.zeros((3, 3)), [10], [0, 4], [0, 1, 2, 3])
    assert isinstance(e.value, MeshError)
    with pytest.raises(ValueError) as e:
        pbvr.read(tmp_path / "nothing.xyz")
    assert isinstance(e.value, FormatError) and "nothing.xyz" in str(e.value)
    with pytest.raises(ValueError) as e:
        TransferFunction(opacity="0:1")
    assert isinstance(e.value, OptionError)
    with pytest.raises(OptionError, match="sampler"):
        sample(small_mesh, sampler="gibbs")
    with pytest.raises(OptionError, match="repetition"):
        sample(small_mesh, repetitions=0)
    with pytest.raises(OptionError, match="sub-pixel"):
        sample(small_mesh, subpixel=0)
    with pytest.raises(OptionError, match="particle size"):
        sample(small_mesh, particle_size=-1.0)
    with pytest.raises(OptionError, match="range"):
        sample(small_mesh, scalar_range=(2.0, 1.0))


def test_particle_count_limit(small_tet_mesh):
    expected = pbvr.estimate_particles(small_tet_mesh, "f", repetitions=4, size=SIZE)
    with pytest.raises(OptionError, match="particles"):
        sample(small_tet_mesh, max_particles=int(expected / 2))
    p = sample(small_tet_mesh, max_particles=int(expected * 2))
    assert len(p) == pytest.approx(expected, rel=0.1)


def test_nan_field_raises_field_error(small_hex_mesh):
    f = small_hex_mesh.point_data["f"].copy()
    f[5] = np.nan
    small_hex_mesh.point_data["bad"] = f
    with pytest.raises(FieldError, match="NaN"):
        sample(small_hex_mesh, "bad")


def test_constant_field_needs_a_range(small_hex_mesh):
    small_hex_mesh.point_data["c"] = np.full(small_hex_mesh.n_points, 2.5)
    with pytest.raises(OptionError, match="range") as e:
        sample(small_hex_mesh, "c")
    assert "constant" in str(e.value) and "'c'" in str(e.value)
    with pytest.raises(OptionError, match="range"):
        pbvr.estimate_particles(small_hex_mesh, "c")
    p = sample(small_hex_mesh, "c", scalar_range=(2.0, 3.0))
    assert len(p) > 0 and p.scalar_range == (2.0, 3.0)
    assert np.allclose(p.scalars, 2.5)


def test_mesh_without_cells():
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    mesh = pbvr.Mesh.from_blocks(points, [(CellType.TETRA, np.zeros((0, 4), np.int64))],
                                 point_data={"f": np.array([0.0, 1.0, 2.0])})
    assert mesh.n_cells == 0
    with pytest.raises(PbvrError, match="no cells"):
        pbvr.sample(mesh, "f")
    with pytest.raises(PbvrError, match="no cells"):
        pbvr.estimate_particles(mesh, "f")


def test_mesh_without_fields(small_hex_mesh):
    mesh = pbvr.Mesh(small_hex_mesh.points, small_hex_mesh.cell_types, small_hex_mesh.offsets,
                     small_hex_mesh.connectivity)
    with pytest.raises(FieldError, match="no fields"):
        pbvr.sample(mesh)


def test_sample_mesh():
    mesh = pbvr.sample_mesh()
    assert mesh.cell_type_counts() == {"TETRA": 224874}
    assert mesh.n_points == 40 * 32 * 32
    assert mesh.field_names()[0] == "density"
    assert pbvr.sample_mesh(tetrahedra=False).cell_type_counts() == {"HEXAHEDRON": 37479}


def test_submodules_the_readme_names_are_attributes_of_a_plain_import():
    # `import pbvr` alone, in a fresh interpreter: pbvr.surfaces, pbvr.scene and
    # pbvr.distributed load on first use; an unknown name is still an AttributeError.
    code = ("import pbvr, sys; assert 'pbvr.distributed' not in sys.modules; "
            "print(pbvr.surfaces.boundary.__name__, pbvr.scene.Scene.__name__, "
            "pbvr.distributed.Session.__name__)\n"
            "try:\n    pbvr.no_such_thing\nexcept AttributeError:\n    print('missing')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["boundary", "Scene", "Session", "missing"]


@pytest.mark.parametrize("sampler", ["poisson", "metropolis", "uniform"])
def test_constant_cells_have_no_normal_and_their_exact_value(sampler):
    # A point field constant over a hexahedron has no gradient: its particles carry no normal
    # (shown unshaded, docs/CONVENTIONS.md item 7) and the cell's value, although the
    # interpolated gradient rounds to about 1e-16 of the value there. Here the field is 0.1
    # at the nodes of x < 0.4 (the two layers of cells below x = 1/3) and varies beyond.
    mesh = build_box_mesh(point_data={"k": lambda p: np.where(p[:, 0] < 0.4, 0.1, 0.1 + p[:, 0] ** 2)})
    tf = pbvr.TransferFunction("viridis", "0:0.4,1:0.4")
    p = pbvr.sample(mesh, "k", tf, repetitions=4, size=(48, 48), scalar_range=(0.0, 1.5),
                    sampler=sampler, threads=2)
    x = p.positions[:, 0]
    lo, hi = BOX_LOWER[0], BOX_UPPER[0]
    layer = lo + 2 * (hi - lo) / 3  # the top of the second layer of the 3 x 3 x 3 cells
    flat = x < layer - 1e-6
    assert flat.sum() > 50 and (~flat).sum() > 50
    assert (p.normal_codes[flat] == 0).all()
    assert (p.scalars[flat] == np.float32(0.1)).all()
    assert (p.normal_codes[x > layer + 1e-6] != 0).mean() > 0.99


@pytest.fixture(scope="module")
def small_set():
    mesh = build_box_mesh()
    tf = pbvr.TransferFunction("viridis", "0:0.2,1:0.5")
    return mesh, tf, pbvr.sample(mesh, "f", tf, repetitions=4, size=(40, 32), threads=2)


def test_particle_arrays_in_column_order_or_of_other_types_are_converted(small_set):
    mesh, tf, p = small_set
    cam = pbvr.Camera.default(mesh)
    fortran = ParticleSet(np.asfortranarray(p.positions), p.scalars.astype(np.float64),
                          p.normal_codes, p.member_offsets.astype(np.int32), p.sigma, p.scalar_range,
                          {}, dict(p.options))
    assert fortran.positions.flags.c_contiguous and fortran.positions.dtype == np.float32
    assert np.array_equal(pbvr.render(fortran, tf, camera=cam, size=(40, 32)),
                          pbvr.render(p, tf, camera=cam, size=(40, 32)))
    # The core itself refuses an array in column order rather than reading its columns as rows.
    strided = ParticleSet(p.positions[::2], p.scalars[::2], p.normal_codes[::2],
                          np.array([0, len(p.positions[::2])]), p.sigma, p.scalar_range, {}, {})
    with pytest.raises(OptionError, match="C-contiguous"):
        pbvr.render(strided, tf, camera=cam, size=(40, 32))


def test_render_members_and_size_are_checked_not_bent(small_set):
    mesh, tf, p = small_set
    cam = pbvr.Camera.default(mesh)
    for k in (0, -1, 5, 2.5, True, "2"):
        with pytest.raises(OptionError, match="members must be an integer in 1..4"):
            pbvr.render(p, tf, camera=cam, size=(40, 32), members=k)
    assert np.array_equal(pbvr.render(p, tf, camera=cam, size=(40, 32), members=np.int64(2)),
                          pbvr.render(p, tf, camera=cam, size=(40, 32), members=2))
    # A "WxH" string is the size it says (it was read character by character).
    assert pbvr.render(p, tf, camera=cam, size="40x32").shape == (32, 40, 3)
    with pytest.raises(OptionError, match="size"):
        pbvr.render(p, tf, camera=cam, size="40by32")
    # The background is a colour in [0, 1]: images stay in [0, 1].
    for bad in ((2, -1, 0.5), (0, 0), "black", (0, 0, float("nan"))):
        with pytest.raises(OptionError, match="background"):
            pbvr.render(p, tf, camera=cam, size=(40, 32), background=bad)


def test_a_render_without_camera_does_not_inherit_the_last_one(small_set):
    mesh, tf, p = small_set
    pbvr.render(p, tf, camera=pbvr.Camera.default(mesh).orbit(90, 0, 3), size=(40, 32), threads=2)
    bare = ParticleSet(p.positions, p.scalars, p.normal_codes, p.member_offsets, p.sigma,
                       p.scalar_range, {}, {})
    with pytest.raises(OptionError, match="no bounds"):
        pbvr.render(bare, tf, size=(40, 32), threads=2)


def test_sampling_counts_seeds_and_threads_are_integers_in_range(small_set):
    mesh, tf, _ = small_set
    for kw, what in [({"repetitions": 2.5}, "repetition level"), ({"repetitions": 0}, "repetition level"),
                     ({"seed": 1.5}, "seed"), ({"seed": -(2**63) - 1}, "seed"), ({"seed": 2**64}, "seed"),
                     ({"threads": -1}, "threads"), ({"threads": 10**6}, "threads"), ({"threads": "2"}, "threads")]:
        with pytest.raises(OptionError, match=what):
            pbvr.sample(mesh, "f", tf, size=(40, 32), **kw)
    with pytest.raises(OptionError, match="threads"):
        pbvr.estimate_particles(mesh, "f", tf, threads=-2)
    with pytest.raises(OptionError, match="repetition level"):
        pbvr.estimate_particles(mesh, "f", tf, repetitions=-3)
    with pytest.raises(OptionError, match="threads"):
        pbvr.invalid_cells(mesh, threads=5000)
    a = pbvr.sample(mesh, "f", tf, repetitions=2, seed=2**64 - 1, size=(40, 32))
    b = pbvr.sample(mesh, "f", tf, repetitions=2, seed=0, size=(40, 32))
    assert not np.array_equal(a.positions[:10], b.positions[:10])
    # A negative seed is its 64-bit two's complement, as it always was.
    c = pbvr.sample(mesh, "f", tf, repetitions=2, seed=-1, size=(40, 32))
    assert np.array_equal(a.positions, c.positions)


def test_ranges_beyond_float32_are_refused_in_one_line(small_set):
    mesh, tf, _ = small_set
    huge = build_box_mesh(point_data={"g": lambda q: q[:, 0] * 1e39})
    with pytest.raises(OptionError, match="float32"):
        pbvr.sample(huge, "g", tf, size=(40, 32))
    tiny = build_box_mesh(point_data={"g": lambda q: 1.0 + q[:, 0] * 1e-12})
    with pytest.raises(OptionError, match="float32"):
        pbvr.sample(tiny, "g", tf, size=(40, 32))
    for bad in [(0, 1, 2), "0:1", (-1e39, 1.0)]:
        with pytest.raises(OptionError, match="range"):
            pbvr.sample(mesh, "f", tf, size=(40, 32), scalar_range=bad)
    # A large but float32-sized field samples as its rescaled self does.
    scaled = build_box_mesh(point_data={"g": lambda q: np.sin(q[:, 0]) * 1e30})
    unit = build_box_mesh(point_data={"g": lambda q: np.sin(q[:, 0])})
    a = pbvr.sample(scaled, "g", tf, repetitions=2, size=(40, 32))
    b = pbvr.sample(unit, "g", tf, repetitions=2, size=(40, 32))
    assert abs(len(a) - len(b)) <= 0.01 * len(b)


def test_camera_values_of_the_wrong_kind_are_refused():
    cam = Camera.default(build_box_mesh())
    for bad in (dict(azimuth=float("nan")), dict(elevation=float("inf"))):
        with pytest.raises(OptionError, match="finite"):
            cam.orbit(**bad)
    with pytest.raises(OptionError, match="projection"):
        cam.with_projection("bogus")
    data = json.loads(cam.to_json())
    data["parallel_projection"] = "false"
    with pytest.raises(OptionError, match="parallel_projection"):
        Camera.from_dict(data)
    data["parallel_projection"] = False
    assert Camera.from_dict(data) == cam


def test_a_perspective_view_too_close_for_any_particle_is_refused(small_set):
    # Zoomed so far that even the particles at the far side of the mesh would cover more than
    # the largest footprint: the image would be the background alone. Refused, as the
    # orthographic view of such particles is; a nearer zoom draws.
    mesh, tf, p = small_set
    cam = pbvr.Camera.default(mesh)
    with pytest.raises(OptionError, match="far side of the mesh"):
        pbvr.render(p, tf, camera=cam.orbit(zoom=400), size=(40, 32))
    assert pbvr.render(p, tf, camera=cam.orbit(zoom=4), size=(40, 32)).max() > 0


def test_arguments_of_the_wrong_type_are_pbvr_errors(small_set):
    mesh, tf, p = small_set
    with pytest.raises(OptionError, match="ParticleSet"):
        pbvr.render(mesh, tf)
    with pytest.raises(OptionError, match="pbvr.Mesh"):
        pbvr.sample("mesh.vtu", "f", tf)
    with pytest.raises(OptionError, match="TransferFunction"):
        pbvr.render(p, "viridis")
    with pytest.raises(OptionError, match="TransferFunction"):
        pbvr.sample(mesh, "f", "viridis")
    for kw in ({"particle_size": "a"}, {"unit_distance": "0.1"}):
        with pytest.raises(OptionError, match="must be a number"):
            pbvr.sample(mesh, "f", tf, **kw)
    texts = build_box_mesh(point_data={"s": lambda q: np.array(["a"] * len(q))})
    with pytest.raises(FieldError, match="does not hold numbers"):
        pbvr.sample(texts, "s", tf)
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    with pytest.raises(MeshError, match="0..255"):
        pbvr.Mesh(tet, np.array([266]), np.array([0, 4]), np.arange(4))
    with pytest.raises(MeshError, match="integers"):
        pbvr.Mesh(tet, np.array([10]), np.array([0, 4]), np.array([0, 1, 2, 2.7]))
    assert pbvr.Mesh(tet, np.array([10]), np.array([0, 4]), np.arange(4.0)).n_cells == 1


def test_constant_quadratic_hexahedra_have_no_normal_for_any_value():
    # Bernstein bounds of a quadratic hexahedron round most constants into an interval; the
    # cell table keeps a cell of one nodal value as that value, so every sampler and the
    # reference see it flat (0.1 rounds exactly: random constants are the test).
    rng = np.random.default_rng(5)
    corners = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    edges = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]
    points, values = [], []
    for i in range(8):
        base = corners * [1.1, 0.9, 1.3] + [i * 1.5, 0, 0] + rng.normal(0, 0.05, (8, 3))
        mids = [(base[a] + base[b]) / 2 + rng.normal(0, 0.03, 3) for a, b in edges]
        points.extend(np.vstack([base, mids]))
        values.extend([rng.uniform(0.05, 0.95)] * 20)
    mesh = pbvr.Mesh(np.array(points), np.full(8, CellType.QUADRATIC_HEXAHEDRON), np.arange(0, 161, 20),
                     np.arange(160), point_data={"k": np.array(values)})
    tf = pbvr.TransferFunction("viridis", "0:0.3,1:0.3")
    for sampler in ("poisson", "metropolis", "uniform"):
        p = pbvr.sample(mesh, "k", tf, scalar_range=(0, 1), repetitions=2, size=(48, 48), sampler=sampler)
        assert len(p) > 500 and (p.normal_codes == 0).all(), sampler
        assert set(np.unique(p.scalars)) <= set(np.float32(values))
    cam = pbvr.Camera.default(mesh)
    shaded = pbvr.reference(mesh, "k", tf, scalar_range=(0, 1), camera=cam, size=(32, 32))
    flat = pbvr.reference(mesh, "k", tf, scalar_range=(0, 1), camera=cam, size=(32, 32), shading=False)
    assert np.array_equal(shaded, flat)


def test_an_image_whose_film_exceeds_the_memory_is_refused(small_set, monkeypatch):
    # Under a memory limit (ulimit -v, a cgroup) a film that cannot fit is a one-line error,
    # not an aborted allocation; the limit here is what pbvr.defaults reads, set small. The
    # estimate is the film the frame uses: 28 bytes a pixel narrow (16 + the image's 12).
    from pbvr.renderer import film_bytes

    mesh, tf, p = small_set
    assert film_bytes((100, 10), 4, 1, False) == 1000 * 28
    assert film_bytes((100, 10), 4096, 1, False) == film_bytes((100, 10), 4, 1, True) - 8000 == 1000 * 60
    monkeypatch.setattr(pbvr.defaults, "memory_limit", lambda: 64 << 20)
    cam = pbvr.Camera.default(mesh)
    with pytest.raises(OptionError, match="needs about .* GB of film"):
        pbvr.render(p, tf, camera=cam, size=(2048, 2048))
    with pytest.raises(OptionError, match="needs about .* GB of film"):
        list(pbvr.progressive(p, None, tf, camera=cam, size=(2048, 2048)))
    assert pbvr.render(p, tf, camera=cam, size=(1400, 1400)).shape == (1400, 1400, 3)  # 55 MB
    # Refused before the film is made (the allocation is what would abort).
    r = pbvr.Renderer(tf, camera=cam, size=(2048, 2048))
    with pytest.raises(OptionError, match="GB of film"):
        r.check_view(p, 4)
    assert r._core is None


def test_the_memory_limit_of_a_nested_cgroup_is_found(tmp_path):
    # v2: the process's group and its parents under the cgroup root; v1 likewise under memory/.
    from pbvr.defaults import _cgroup_limits

    (tmp_path / "slice.slice" / "app").mkdir(parents=True)
    (tmp_path / "slice.slice" / "memory.max").write_text("3000000000\n")
    (tmp_path / "slice.slice" / "app" / "memory.max").write_text("max\n")
    (tmp_path / "memory" / "box").mkdir(parents=True)
    (tmp_path / "memory" / "box" / "memory.limit_in_bytes").write_text("2000000000\n")
    table = tmp_path / "cgroup"
    table.write_text("0::/slice.slice/app\n")
    assert _cgroup_limits(tmp_path, table) == [3000000000]
    table.write_text("4:memory:/box\n1:cpu:/elsewhere\n")
    assert _cgroup_limits(tmp_path, table) == [2000000000]
    table.write_text("")
    assert _cgroup_limits(tmp_path, table) == []
