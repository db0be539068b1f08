"""PBVR images with surfaces, clipping and a colour field against the reference renderer on
the Blunt Fin (docs/CONVENTIONS.md items 13, 21-23): the mean signed difference over active
pixels (the bias) is below 1% of the reference's brightness and within 4 standard errors,
and the error to the reference halves with every 4x more members (L_R^-1/2, noise only).
"""

import math

import numpy as np
import pytest

import pbvr
from pbvr import metrics

SIZE = (96, 96)


@pytest.fixture(scope="module")
def bluntfin():
    return pbvr.sample_mesh(tetrahedra=True)


@pytest.fixture(scope="module")
def transfer():
    return pbvr.TransferFunction()


def _quiet(fn, *a, **kw):
    with pytest.warns(pbvr.PbvrWarning):
        return fn(*a, **kw)


def _check_against_reference(ref, images: dict):
    """``images``: members -> image of the same particle set drawn with that many members."""
    errors = {k: metrics.mean_rgb_distance(img, ref) for k, img in images.items()}
    ks = sorted(errors)
    for a, b in zip(ks, ks[1:]):
        ratio = errors[a] / errors[b]
        assert 1.6 < ratio < 2.5, errors  # 2 for noise alone (4x the members)
    image = images[ks[-1]]
    active = metrics.active_pixels(image, ref)
    d = (image.astype(np.float64) - ref)[active]
    bias, se = d.mean(), d.std() / math.sqrt(d.size)
    assert abs(bias) < 4 * se + 1e-4, (bias, se)
    assert abs(bias) < 0.01 * ref[active].mean(), (bias, ref[active].mean())
    return errors


def test_the_blunt_fin_with_its_boundary_matches_the_reference(bluntfin, transfer):
    from pbvr.surfaces import boundary

    surf = boundary(bluntfin).with_style(alpha=0.3, colour=(0.9, 0.9, 0.9))
    ref = _quiet(pbvr.reference, bluntfin, None, transfer, size=SIZE, surfaces=[surf])
    plain_ref = _quiet(pbvr.reference, bluntfin, None, transfer, size=SIZE)
    # The surface shows: the reference with it differs clearly from the one without.
    assert np.abs(ref - plain_ref).mean() > 0.02
    particles = _quiet(pbvr.sample, bluntfin, None, transfer, size=SIZE, repetitions=64)
    images = {k: pbvr.render(particles, transfer, size=SIZE, members=k, surfaces=[surf])
              for k in (4, 16, 64)}
    _check_against_reference(ref, images)


def test_an_isosurface_inside_the_volume_matches_the_reference(bluntfin, transfer):
    from pbvr.surfaces import isosurface

    iso = isosurface(bluntfin, "density", 2.5).with_style(alpha=0.5, colour=None)
    assert iso.n_triangles > 1000
    ref = _quiet(pbvr.reference, bluntfin, None, transfer, size=SIZE, surfaces=[iso])
    particles = _quiet(pbvr.sample, bluntfin, None, transfer, size=SIZE, repetitions=64)
    images = {k: pbvr.render(particles, transfer, size=SIZE, members=k, surfaces=[iso])
              for k in (4, 16, 64)}
    _check_against_reference(ref, images)


def test_a_clipped_blunt_fin_matches_the_clipped_reference(bluntfin, transfer):
    """A plane and a box: particles outside are never made, the reference integrates only
    inside, and the images agree as unclipped ones do (and differ from the unclipped)."""
    clip = pbvr.Clip(planes=[((4.0, 0.0, 0.0), (1.0, 0.2, 0.0))],
                     box=((-10.0, 0.0, 0.0), (20.0, 6.0, 10.0)))
    ref = _quiet(pbvr.reference, bluntfin, None, transfer, size=SIZE, clip=clip)
    plain_ref = _quiet(pbvr.reference, bluntfin, None, transfer, size=SIZE)
    assert np.abs(ref - plain_ref).mean() > 0.05 * plain_ref.mean()
    particles = _quiet(pbvr.sample, bluntfin, None, transfer, size=SIZE, repetitions=64, clip=clip)
    images = {k: pbvr.render(particles, transfer, size=SIZE, members=k) for k in (4, 16, 64)}
    _check_against_reference(ref, images)


def test_a_colour_field_matches_the_reference(bluntfin, transfer):
    """Opacity from the density, colour from the energy, in both renderers."""
    ref = _quiet(pbvr.reference, bluntfin, None, transfer, size=SIZE, colour_field="energy")
    plain_ref = _quiet(pbvr.reference, bluntfin, None, transfer, size=SIZE)
    assert np.abs(ref - plain_ref).mean() > 0.05 * plain_ref.mean()
    particles = _quiet(pbvr.sample, bluntfin, None, transfer, size=SIZE, repetitions=64,
                       colour_field="energy")
    images = {k: pbvr.render(particles, transfer, size=SIZE, members=k) for k in (4, 16, 64)}
    _check_against_reference(ref, images)


def test_an_isosurface_coloured_by_the_colour_field_matches_the_reference(bluntfin, transfer):
    """``--isosurface 1:0.5:field --color-field energy``: the surface of the density,
    coloured like the particles by the energy, in both renderers."""
    from pbvr.surfaces import isosurface

    iso = isosurface(bluntfin, "density", 1.0, colour_field="energy").with_style(alpha=0.5, colour=None)
    plain = isosurface(bluntfin, "density", 1.0).with_style(alpha=0.5, colour=None)
    ref = _quiet(pbvr.reference, bluntfin, None, transfer, size=SIZE, surfaces=[iso],
                 colour_field="energy")
    plain_ref = _quiet(pbvr.reference, bluntfin, None, transfer, size=SIZE, surfaces=[plain],
                       colour_field="energy")
    # The surface shows, and its colours are the energy's, not the isovalue's.
    assert np.abs(ref - plain_ref).mean() > 0.25 * ref.mean()
    particles = _quiet(pbvr.sample, bluntfin, None, transfer, size=SIZE, repetitions=64,
                       colour_field="energy")
    images = {k: pbvr.render(particles, transfer, size=SIZE, members=k, surfaces=[iso])
              for k in (4, 16, 64)}
    _check_against_reference(ref, images)


@pytest.mark.parametrize("subpixel", [2, 3])
def test_surfaces_at_a_sub_pixel_level_match_the_reference(bluntfin, transfer, subpixel):
    """``--subpixel L_S`` with a surface: each sub-pixel's nearest particle is seen through
    its output pixel's steps, so the image still converges to the reference (L_S = 3 has
    tiles of 10 pixels, not a power of two)."""
    from pbvr.surfaces import boundary

    surf = boundary(bluntfin).with_style(alpha=0.3, colour=(0.9, 0.9, 0.9))
    ref = _quiet(pbvr.reference, bluntfin, None, transfer, size=SIZE, surfaces=[surf])
    particles = _quiet(pbvr.sample, bluntfin, None, transfer, size=SIZE, repetitions=16,
                       subpixel=subpixel)
    images = {k: pbvr.render(particles, transfer, size=SIZE, members=k, surfaces=[surf])
              for k in (1, 4, 16)}
    _check_against_reference(ref, images)
    # An opaque wall in front of every particle shows only itself, at every sub-pixel: where
    # the reference's ray meets it, the image is the same for any members and background.
    wall = boundary(bluntfin).with_style(alpha=1.0, colour=(0.2, 0.4, 0.6))
    refs = [_quiet(pbvr.reference, bluntfin, None, transfer, size=SIZE, surfaces=[wall],
                   background=bg) for bg in ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))]
    covered = np.all(refs[0] == refs[1], axis=2)
    assert 0.2 < covered.mean() < 0.9
    images = [pbvr.render(particles, transfer, size=SIZE, members=k, surfaces=[wall],
                          background=bg) for k, bg in ((1, (0.0, 0.0, 0.0)), (16, (1.0, 0.0, 0.0)))]
    same = np.all(images[0] == images[1], axis=2)
    # (Pixels on the silhouette may differ: the reference's ray test and the rasteriser's
    # coverage rule meet there.)
    assert same[covered].mean() > 0.98, same[covered].mean()
