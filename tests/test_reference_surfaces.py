"""pbvr.reference with surfaces, a clip region and a colour field on the Blunt Fin: an opaque
black surface in front of the whole view gives a black image, a transparent one changes no
bit; a clip plane that keeps the whole mesh changes no bit, one that keeps none shows the
background; the field as its own colour field changes no bit. (The closed forms are in
crates/pbvr-core/tests/reference_surfaces.rs.)"""

import itertools

import numpy as np
import pytest

import pbvr
from pbvr.surfaces import Surface

SIZE = (40, 32)
WHITE = (1.0, 1.0, 1.0)


class Planes:
    """A clip region as pbvr.reference reads it: ``.planes``, a list of (point, normal)."""

    def __init__(self, *planes):
        self.planes = list(planes)


@pytest.fixture(scope="module")
def bluntfin():
    return pbvr.sample_mesh(tetrahedra=True)


def _reference(mesh, **kw):
    with pytest.warns(pbvr.PbvrWarning, match="degenerate"):
        return pbvr.reference(mesh, size=SIZE, supersample=2, **kw)


@pytest.fixture(scope="module")
def plain(bluntfin):
    return _reference(bluntfin, background=WHITE, return_stats=True)


def _view(mesh):
    camera = pbvr.Camera.default(mesh, "perspective")
    eye = np.asarray(camera.position, dtype=np.float64)
    forward = np.asarray(camera.focal_point, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward)
    up = np.asarray(camera.view_up, dtype=np.float64)
    up -= up.dot(forward) * forward
    up /= np.linalg.norm(up)
    right = np.cross(forward, up)
    return camera, eye, forward, up, right


def _screen(mesh, alpha, colour):
    """A square facing the camera, halfway between the eye and the mesh's nearest corner, four
    times wider than the view there."""
    camera, eye, forward, up, right = _view(mesh)
    lo, hi = mesh.points.min(axis=0), mesh.points.max(axis=0)
    corners = np.array(list(itertools.product(*zip(lo, hi))))
    depth = 0.5 * ((corners - eye) @ forward).min()
    assert depth > 0
    half = 4 * depth * np.tan(np.radians(camera.view_angle) / 2)
    centre = eye + depth * forward
    positions = [centre + half * (a * right + b * up) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    return Surface(np.array(positions), [[0, 1, 2], [0, 2, 3]], alpha=alpha, colour=colour)


def test_an_opaque_black_surface_in_front_gives_a_black_image(bluntfin, plain):
    black = [_screen(bluntfin, 1.0, (0.0, 0.0, 0.0))]
    image, stats = _reference(bluntfin, background=WHITE, shading=False, return_stats=True,
                              surfaces=black)
    assert image.shape == (SIZE[1], SIZE[0], 3)
    assert np.all(image == 0.0)
    assert stats["crossings"] == SIZE[0] * SIZE[1]
    assert plain[0].max() > 0.5
    # Shaded, it faces the headlight: only the specular term, k_s |n.v|^20 = 0.2.
    shaded = _reference(bluntfin, background=WHITE, surfaces=black)
    np.testing.assert_allclose(shaded, 0.2, atol=1e-6)


def test_a_transparent_surface_changes_no_bit(bluntfin, plain):
    image = _reference(bluntfin, background=WHITE, surfaces=[_screen(bluntfin, 0.0, (1.0, 0.0, 0.0))])
    np.testing.assert_array_equal(image, plain[0])


def test_a_half_transparent_surface_in_front_blends_with_the_volume(bluntfin, plain):
    red = (1.0, 0.0, 0.0)
    image = _reference(bluntfin, background=WHITE, shading=False,
                       surfaces=[_screen(bluntfin, 0.25, red)])
    unshaded = _reference(bluntfin, background=WHITE, shading=False)
    np.testing.assert_allclose(image, 0.25 * np.array(red) + 0.75 * unshaded, atol=2e-6)


def test_clipping(bluntfin, plain):
    _, eye, forward, _, _ = _view(bluntfin)
    lo, hi = bluntfin.points.min(axis=0), bluntfin.points.max(axis=0)
    centre = 0.5 * (lo + hi)
    far = centre + 10 * np.linalg.norm(hi - lo) * forward
    # A plane behind the mesh keeping the side towards the camera: everything is kept.
    keep_all = Planes((far, -forward))
    np.testing.assert_array_equal(_reference(bluntfin, background=WHITE, clip=keep_all), plain[0])
    # Its flip keeps nothing: the background.
    keep_none = Planes((far, forward))
    assert np.all(_reference(bluntfin, background=WHITE, clip=keep_none) == 1.0)
    # A plane through the centre keeps part of it.
    half = _reference(bluntfin, background=WHITE, clip=Planes((centre, (1.0, 0.0, 0.0))))
    assert np.isfinite(half).all() and np.abs(half - plain[0]).max() > 0.05
    with pytest.raises(pbvr.PbvrError, match="non-zero normal"):
        pbvr.reference(bluntfin, size=SIZE, clip=Planes((centre, (0.0, 0.0, 0.0))))
    with pytest.raises(pbvr.PbvrError, match="pbvr.clip.Clip"):
        pbvr.reference(bluntfin, size=SIZE, clip=[(centre, (1.0, 0.0, 0.0))])


def test_the_field_as_its_own_colour_field_changes_no_bit(bluntfin, plain):
    lo, hi = plain[1]["scalar_range"]
    field = pbvr.defaults.default_field(bluntfin)
    same = _reference(bluntfin, background=WHITE, colour_field=field, colour_range=(lo, hi))
    np.testing.assert_array_equal(same, plain[0])
    other = _reference(bluntfin, background=WHITE, colour_field=field, colour_range=(lo, 2 * hi - lo))
    assert np.abs(other - plain[0]).max() > 0.05
