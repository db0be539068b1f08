"""Transfer-function edits without resampling (pbvr.sample(..., reuse=old); pbvr.reuse;
docs/CONVENTIONS.md item 18): thinning and top-up are exact (counts against a fresh sample,
scalar histograms against rho' times the volume per scalar), reproducible, respect member
ranges, fall back with a warning when the set cannot be edited, and the viewer's engine edits
the chunks it holds.

Fixed seeds throughout; every statistical check states its tolerance and has a negative
control (the unedited set fails the same check)."""

import math
import warnings

import numpy as np
import pytest

import pbvr
from pbvr.reuse import edit_digest, table_from

SIZE = (256, 256)
BASE = "0:0,1:0.1"
# The Blunt Fin's density has most of its volume at 0.1..0.25 of its range: the edits act there.
#: Below BASE everywhere (pure thinning: halved, with a dip on a band).
LOWER = "0:0,0.15:0.006,0.2:0.002,0.3:0.02,1:0.05"
#: Above BASE everywhere, raised on the band 0.15..0.25 only (pure top-up).
RAISED = "0:0,0.15:0.015,0.2:0.08,0.25:0.025,1:0.1"
#: Lower below about 0.17 and above 0.3, higher between (both).
MIXED = "0:0,0.15:0,0.2:0.06,1:0.02"
REPS = 32
#: The uniform sample's opacity (the volume per scalar) and its members.
UNIFORM = "0:0.05,1:0.05"


def sample(mesh, opacity, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        kw.setdefault("size", SIZE)
        return pbvr.sample(mesh, "density", pbvr.TransferFunction("viridis", opacity), **kw)


def edit(mesh, old, opacity, **kw):
    """An edit that must not fall back (a warning would be an error here)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", pbvr.PbvrWarning)
        warnings.filterwarnings("ignore", ".*skipped", pbvr.PbvrWarning)
        kw.setdefault("size", SIZE)
        r = pbvr.sample(mesh, "density", pbvr.TransferFunction("viridis", opacity), reuse=old,
                        **kw)
    assert "reuse" in r.stats
    return r


@pytest.fixture(scope="module")
def mesh():
    return pbvr.sample_mesh()


@pytest.fixture(scope="module")
def old(mesh):
    return sample(mesh, BASE, repetitions=REPS, seed=1)


@pytest.fixture(scope="module")
def volume(mesh):
    """A uniform sample (constant opacity) of 4 times the members: its scalars' histogram
    is the volume per scalar."""
    return sample(mesh, UNIFORM, repetitions=4 * REPS, seed=99)


def bits(p):
    return [np.ascontiguousarray(a).tobytes() for a in
            (p.positions, p.scalars, p.normal_codes, p.member_offsets)]


def rho_of(p, opacity):
    """rho'(s) at the particles' scalars, from the opacity table in numpy (item 2: linear
    between table entries), for the options of set ``p``."""
    a = pbvr.TransferFunction("viridis", opacity).opacity_table.astype(np.float64)
    sigma, dt = p.sigma, p.options["unit_distance"]
    rho = np.minimum(-np.log1p(-a) / (sigma**2 * dt), 1.0 / sigma**3)
    lo, hi = p.options["scalar_range"]
    t = np.clip((p.scalars.astype(np.float64) - lo) / (hi - lo), 0.0, 1.0) * (len(a) - 1)
    return np.interp(t, np.arange(len(a)), rho)


def p_chi2(chi2, dof):
    """Upper tail of the chi-square distribution (Wilson-Hilferty; good to a few per cent of
    p for dof >= 10)."""
    z = ((chi2 / dof) ** (1 / 3) - (1 - 2 / (9 * dof))) / math.sqrt(2 / (9 * dof))
    return 0.5 * math.erfc(z / math.sqrt(2))


def histogram_p(p, opacity, volume, bins=40):
    """p-value of the scalars of ``p`` against rho'(s) times the volume per scalar: the
    expected count in a bin is the uniform sample's particles there weighted by
    rho'(s) / rho_u and scaled to the members of ``p`` (its own variance counted);
    bins expecting fewer than 20 are left out."""
    lo, hi = p.options["scalar_range"]
    edges = np.linspace(lo, hi, bins + 1)
    observed, _ = np.histogram(p.scalars, edges)
    w = rho_of(volume, opacity) / rho_of(volume, UNIFORM) * (p.repetitions / volume.repetitions)
    expected, _ = np.histogram(volume.scalars, edges, weights=w)
    var_e, _ = np.histogram(volume.scalars, edges, weights=w * w)
    keep = expected >= 20
    chi2 = float(np.sum((observed[keep] - expected[keep]) ** 2 / (expected[keep] + var_e[keep])))
    return p_chi2(chi2, int(keep.sum())), int(keep.sum())


def count_z(a, b):
    """The difference of two independent Poisson totals in standard deviations."""
    return (len(a) - len(b)) / math.sqrt(len(a) + len(b))


# --- exactness -------------------------------------------------------------------------------

@pytest.mark.parametrize("opacity,kind", [(LOWER, "thin"), (RAISED, "top-up"), (MIXED, "both")])
def test_edits_are_samples_of_the_new_density(mesh, old, volume, opacity, kind):
    """Counts within 4 standard deviations of a fresh sample's (another seed), per-member
    counts Poisson-dispersed (variance / mean in 0.4..1.8 over 32 members), and the scalars'
    histogram matching rho' times the volume per scalar (p > 1e-4); the unedited set fails
    that histogram test (p < 1e-6)."""
    r = edit(mesh, old, opacity)
    st = r.stats["reuse"]
    assert st["kept"] + st["dropped"] == len(old) and st["kept"] + st["added"] == len(r)
    if kind == "thin":
        assert st["added"] == 0 and st["dropped"] > 0.3 * len(old)
    elif kind == "top-up":
        assert st["dropped"] == 0 and st["added"] > 0.02 * len(old)
    else:
        assert st["dropped"] > 0 and st["added"] > 0
    fresh = sample(mesh, opacity, repetitions=REPS, seed=2)
    assert len(fresh) > 40_000
    assert abs(count_z(r, fresh)) < 4, (len(r), len(fresh))
    counts = np.diff(r.member_offsets)
    assert 0.4 < counts.var(ddof=1) / counts.mean() < 1.8
    p, dof = histogram_p(r, opacity, volume)
    assert dof >= 20 and p > 1e-4, (p, dof)
    assert histogram_p(old, opacity, volume)[0] < 1e-6
    assert histogram_p(fresh, opacity, volume)[0] > 1e-4  # the check itself, on a fresh sample


def test_top_up_adds_only_where_the_density_rose(mesh, old):
    """Each member is its old particles, in order, then the added ones, whose scalars lie
    where rho' > rho (the band 0.15..0.25 of the range, within a table cell)."""
    r = edit(mesh, old, RAISED)
    lo, hi = old.options["scalar_range"]
    for m in range(0, REPS, 7):
        a, b = old.member(m), r.member(m)
        n_old = a.stop - a.start
        assert np.array_equal(r.positions[b][:n_old], old.positions[a])
        added = (r.scalars[b][n_old:] - lo) / (hi - lo)
        assert len(added) > 0 and added.min() > 0.149 and added.max() < 0.251


def test_a_chain_of_edits_stays_exact(mesh, old, volume):
    """BASE -> LOWER -> BASE -> LOWER: every step has its own digest (its own numbers), and
    the end is a sample of LOWER (count and histogram as above); back at BASE the counts
    match BASE's."""
    a = edit(mesh, old, LOWER)
    b = edit(mesh, a, BASE)
    c = edit(mesh, b, LOWER)
    digests = [a.options["edit"], b.options["edit"], c.options["edit"]]
    assert len(set(digests)) == 3 and 0 not in digests
    assert c.options["edit"] == edit_digest(b.options["edit"], table_from(c.options["opacity_table"]))
    assert abs(count_z(b, sample(mesh, BASE, repetitions=REPS, seed=5))) < 4
    fresh = sample(mesh, LOWER, repetitions=REPS, seed=6)
    assert abs(count_z(c, fresh)) < 4
    assert histogram_p(c, LOWER, volume)[0] > 1e-4
    assert bits(c) != bits(a)


# --- reproducibility and member ranges --------------------------------------------------------

def copy_of(p):
    return pbvr.ParticleSet(p.positions.copy(), p.scalars.copy(), p.normal_codes.copy(),
                            p.member_offsets.copy(), p.sigma, p.scalar_range, dict(p.stats),
                            dict(p.options), first_member=p.first_member)


@pytest.mark.parametrize("opacity", [LOWER, RAISED, MIXED])
def test_edits_are_reproducible(mesh, old, opacity):
    """The same bits twice, with 1 and 2 threads, copied or in place; in place leaves the old
    set empty and the new one in its memory (a pure thinning)."""
    one = edit(mesh, old, opacity, threads=1)
    assert bits(edit(mesh, old, opacity, threads=1)) == bits(one)
    assert bits(edit(mesh, old, opacity, threads=2)) == bits(one)
    scratch = copy_of(old)
    positions = scratch.positions
    placed = edit(mesh, scratch, opacity, threads=2, in_place=True)
    assert bits(placed) == bits(one)
    assert len(scratch) == 0 and scratch.repetitions == REPS
    assert placed.stats["reuse"]["in_place"] == (opacity == LOWER)
    assert np.shares_memory(placed.positions, positions) == (opacity == LOWER)


def test_member_ranges_edit_to_slices(mesh, old):
    """Chunks of members (as the viewer holds them) edit to the slices of the whole edit."""
    whole = edit(mesh, old, MIXED)
    for a, b in [(0, 16), (16, 30), (30, 32), (5, 6)]:
        part = sample(mesh, BASE, repetitions=REPS, seed=1, members=range(a, b))
        edited = edit(mesh, part, MIXED)
        assert edited.first_member == a and edited.repetitions == b - a
        lo, hi = whole.member_offsets[a - 0], whole.member_offsets[b]
        assert np.array_equal(edited.positions, whole.positions[lo:hi])
        assert np.array_equal(edited.scalars, whole.scalars[lo:hi])
        assert np.array_equal(edited.member_offsets, whole.member_offsets[a:b + 1] - lo)


def test_edit_of_a_loaded_set(mesh, old, tmp_path):
    """A set saved and loaded keeps what an edit needs; its read-only arrays are copied (an
    edit in place falls back to copying) to the same bits."""
    path = pbvr.save_particles(tmp_path / "p.pbvr", old)
    loaded = pbvr.load_particles(path)
    want = bits(edit(mesh, old, LOWER))
    assert bits(edit(mesh, loaded, LOWER)) == want
    assert bits(edit(mesh, loaded, LOWER, in_place=True)) == want


# --- fallbacks ------------------------------------------------------------------------------

def test_metropolis_sets_are_resampled_with_a_warning(mesh):
    old_m = sample(mesh, BASE, repetitions=4, sampler="metropolis")
    with pytest.warns(pbvr.PbvrWarning, match="metropolis"):
        r = pbvr.sample(mesh, "density", pbvr.TransferFunction("viridis", LOWER), reuse=old_m,
                        size=SIZE)
    assert "reuse" not in r.stats and r.options["sampler"] == "metropolis"
    assert bits(r) == bits(sample(mesh, LOWER, repetitions=4, sampler="metropolis"))


@pytest.mark.parametrize("change,why", [
    ({"seed": 4}, "seed"), ({"particle_size": 0.01}, "particle size"),
    ({"unit_distance": 0.2}, "unit distance"), ({"scalar_range": (1.0, 2.5)}, "scalar range"),
    ({"subpixel": 2}, "subpixel"), ({"repetitions": 24}, "repetitions"),
    ({"members": range(0, 8)}, "members"), ({"sampler": "uniform"}, "uniform"),
    ({"field": "energy"}, "field")])
def test_mismatched_options_resample_with_a_warning(mesh, old, change, why):
    """Any option that makes the set another density's or other members falls back to a
    fresh sample (the bits of pbvr.sample without reuse) and names the reason."""
    kw = dict(repetitions=REPS, seed=1)
    kw.update(change)
    field = kw.pop("field", "density")
    tf = pbvr.TransferFunction("viridis", LOWER)
    with pytest.warns(pbvr.PbvrWarning, match=why):
        r = pbvr.sample(mesh, field, tf, reuse=old, size=SIZE, **kw)
    assert "reuse" not in r.stats
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pbvr.PbvrWarning)
        assert bits(r) == bits(pbvr.sample(mesh, field, tf, size=SIZE, **kw))


def test_a_set_without_its_opacity_table_is_resampled(mesh, old):
    bare = copy_of(old)
    del bare.options["opacity_table"]
    with pytest.warns(pbvr.PbvrWarning, match="opacity table"):
        r = pbvr.sample(mesh, "density", pbvr.TransferFunction("viridis", LOWER), reuse=bare,
                        size=SIZE)
    assert "reuse" not in r.stats
    with pytest.raises(pbvr.OptionError):
        pbvr.sample(mesh, "density", reuse="not a set")


# --- the viewer's engine ---------------------------------------------------------------------

def test_the_viewer_edits_the_chunks_it_holds(mesh):
    """An opacity edit in the engine edits each chunk it holds (16 and 32 members) into the
    new opacity's: the bits of editing a fresh sample of those members; a sampler change
    resamples."""
    from pbvr.scene import Scene
    from pbvr.viewer.engine import ViewEngine

    scene = Scene(opacity=BASE, repetitions=48, size=(64, 48), tetrahedra=True, threads=2)
    engine = ViewEngine(scene, mesh)
    try:
        engine.request()
        assert engine.wait_idle(60)
        first = list(engine._sets)
        assert [(p.first_member, p.members.stop) for p in first] == [(0, 16), (16, 48)]
        engine.set_scene(scene.replace(opacity=MIXED))
        assert engine.wait_idle(60) and engine.error is None
        edited = list(engine._sets)
        assert all("reuse" in p.stats for p in edited)
        assert all(len(p) == 0 for p in first)  # edited in place or copied, then let go
        for p in edited:
            a, b = p.first_member, p.members.stop
            kw = dict(repetitions=48, members=range(a, b), size=(64, 48))
            want = edit(mesh, sample(mesh, BASE, **kw), MIXED, repetitions=48, size=(64, 48))
            assert bits(p) == bits(want)
        # Saving a state samples the edited chunks afresh: then the engine holds what a
        # fresh sample (`pbvr render --state`) gives.
        assert engine.fresh(60)
        assert all("reuse" not in p.stats for p in engine._sets)
        fresh = [sample(mesh, MIXED, repetitions=48, members=range(a, b), size=(64, 48))
                 for a, b in [(0, 16), (16, 48)]]
        assert [bits(p) for p in engine._sets] == [bits(p) for p in fresh]
        engine.set_scene(scene.replace(opacity=MIXED, sampler="uniform"))
        assert engine.wait_idle(60)
        assert all("reuse" not in p.stats for p in engine._sets)
        assert engine.still_image().shape == (48, 64, 3)
    finally:
        engine.close()
