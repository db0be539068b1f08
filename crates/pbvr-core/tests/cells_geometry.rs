//! Geometry of every cell type, checked from outside the cell modules: the proven bounds of
//! |det J| and of the interpolated scalar against dense random sampling, world-to-local
//! round trips, and quadrature volumes of curved cells against a world-space Monte Carlo
//! estimate that uses neither det J nor quadrature (tests/cells_fixtures.rs).

#[path = "cells_fixtures.rs"]
mod fixtures;

use fixtures::*;
use pbvr_core::cell::{
    self, det_j, interpolate, local_from_world, world_from_local, Hexahedron, Pyramid, QuadraticHexahedron,
    QuadraticTetra, Shape, Tetra, Validity, Wedge,
};
use pbvr_core::geometry::Vec3;
use pbvr_core::random::Stream;

const POINTS: usize = 20_000;

fn perturbed(x: &[Vec3], amount: f64, rng: &mut Stream) -> Vec<Vec3> {
    x.iter().map(|p| [0, 1, 2].map(|k| p[k] + amount * (2.0 * rng.uniform() - 1.0))).collect()
}

/// |det J| <= det_j_bound at POINTS random points, for the fixture and for 20 random
/// perturbations of it (valid or not: the bound is proven for any node positions). Returns the
/// fixture's efficiency max |det J| / bound.
fn check_det_j_bound<S: Shape>(x: &[Vec3], seed: u64) -> f64 {
    let mut rng = Stream::new(seed, 1, 0);
    let bound = S::det_j_bound(x);
    let mut seen: f64 = 0.0;
    for _ in 0..POINTS {
        let xi = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
        let d = det_j::<S>(x, xi).abs();
        assert!(d <= bound, "{:?}: |det J| {d} > bound {bound} at {xi:?}", S::TYPE);
        seen = seen.max(d);
    }
    for _ in 0..20 {
        let y = perturbed(x, 0.3, &mut rng);
        let bound = S::det_j_bound(&y);
        for _ in 0..POINTS / 20 {
            let xi = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
            let d = det_j::<S>(&y, xi).abs();
            assert!(d <= bound, "{:?}: |det J| {d} > bound {bound} (perturbed cell)", S::TYPE);
        }
    }
    seen / bound
}

#[test]
fn det_j_bounds_hold_at_random_points() {
    let eff = [
        ("tetra", check_det_j_bound::<Tetra>(&tetra(), 1)),
        ("hexahedron", check_det_j_bound::<Hexahedron>(&hexahedron(), 2)),
        ("wedge", check_det_j_bound::<Wedge>(&wedge(), 3)),
        ("pyramid", check_det_j_bound::<Pyramid>(&pyramid(), 4)),
        ("quadratic tetra", check_det_j_bound::<QuadraticTetra>(&quadratic_tetra(), 5)),
        ("quadratic hexahedron", check_det_j_bound::<QuadraticHexahedron>(&quadratic_hexahedron(), 6)),
    ];
    for (name, e) in eff {
        eprintln!("det J bound, {name}: max sampled |det J| / bound = {e:.3}");
        // The Bernstein bounds of the new types are tight on these cells (the candidates the
        // exact sampler rejects for the bound's slack are under 10%).
        if name != "hexahedron" {
            assert!(e > 0.9, "{name}: bound efficiency {e}");
        }
    }
}

/// Interpolated values at POINTS random points lie within scalar_bounds, for random nodal
/// fields (for quadratic cells with edge values far off the corner average, so the interpolant
/// overshoots its nodal range). Returns the largest overshoot beyond the nodal range seen
/// (relative to the nodal spread) and the bound's slack beyond the sampled range.
fn check_scalar_bounds<S: Shape>(edge_noise: f64, seed: u64) -> (f64, f64) {
    let mut rng = Stream::new(seed, 2, 0);
    let (mut overshoot, mut slack): (f64, f64) = (0.0, 0.0);
    for _ in 0..5 {
        let mut s: Vec<f64> = (0..S::NODES).map(|_| rng.uniform()).collect();
        if edge_noise > 0.0 {
            // Edge nodes: the mean of their corners plus noise (corners come first).
            let edges: &[(usize, usize)] = if S::NODES == 10 {
                &pbvr_core::cell::quadratic_tetra::EDGES
            } else {
                &pbvr_core::cell::quadratic_hexahedron::EDGES
            };
            let corners = S::NODES - edges.len();
            for (e, &(a, b)) in edges.iter().enumerate() {
                s[corners + e] = 0.5 * (s[a] + s[b]) + edge_noise * (2.0 * rng.uniform() - 1.0);
            }
        }
        let (lo, hi) = S::scalar_bounds(&s);
        let nlo = s.iter().copied().fold(f64::INFINITY, f64::min);
        let nhi = s.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (mut vlo, mut vhi) = (f64::INFINITY, f64::NEG_INFINITY);
        for _ in 0..POINTS {
            let xi = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
            let v = interpolate::<S>(&s, xi);
            assert!(v >= lo && v <= hi, "{:?}: {v} outside [{lo}, {hi}]", S::TYPE);
            vlo = vlo.min(v);
            vhi = vhi.max(v);
        }
        overshoot = overshoot.max((nlo - vlo).max(vhi - nhi) / (nhi - nlo));
        slack = slack.max(((vlo - lo).max(hi - vhi)) / (nhi - nlo));
    }
    (overshoot, slack)
}

#[test]
fn scalar_bounds_hold_at_random_points() {
    for (name, (over, slack)) in [
        ("tetra", check_scalar_bounds::<Tetra>(0.0, 1)),
        ("hexahedron", check_scalar_bounds::<Hexahedron>(0.0, 2)),
        ("wedge", check_scalar_bounds::<Wedge>(0.0, 3)),
        ("pyramid", check_scalar_bounds::<Pyramid>(0.0, 4)),
        ("quadratic tetra", check_scalar_bounds::<QuadraticTetra>(0.4, 5)),
        ("quadratic hexahedron", check_scalar_bounds::<QuadraticHexahedron>(0.4, 6)),
    ] {
        eprintln!("scalar bounds, {name}: overshoot of the nodal range {over:.3}, slack of the bound {slack:.3} (of the nodal spread)");
        if name.starts_with("quadratic") {
            // The fields do overshoot: the nodal range would not be a bound.
            assert!(over > 0.01, "{name}: no overshoot, the test proves nothing");
        } else {
            assert!(over <= 1e-12, "{name}: a linear cell left its nodal range");
        }
    }
}

/// xi -> X(xi) -> local_from_world recovers xi; points outside are not reported inside.
fn check_round_trip<S: Shape>(x: &[Vec3], seed: u64) {
    let mut rng = Stream::new(seed, 3, 0);
    let h = x.iter().map(|&q| (0..3).map(|k| (q[k] - x[0][k]).powi(2)).sum::<f64>().sqrt()).fold(0.0, f64::max);
    for _ in 0..2000 {
        let xi = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
        let p = world_from_local::<S>(x, xi);
        let back = local_from_world::<S>(x, p).unwrap_or_else(|| panic!("{:?}: no inverse at {xi:?}", S::TYPE));
        let q = world_from_local::<S>(x, back);
        let miss = (0..3).map(|k| (q[k] - p[k]).powi(2)).sum::<f64>().sqrt();
        assert!(miss <= 1e-10 * h + 1e-14, "{:?}: |X(xi) - p| = {miss}", S::TYPE);
        // Pyramid: r and s lose their meaning at the apex (t = 1); elsewhere xi is recovered.
        let conditioning = if S::TYPE == cell::CellType::Pyramid { 1.0 / (1.0 - xi[2]) } else { 1.0 };
        for k in 0..3 {
            assert!((back[k] - xi[k]).abs() < 1e-8 * conditioning, "{:?}: {back:?} vs {xi:?}", S::TYPE);
        }
    }
    // Outside: points beyond the bounding box are never located inside the cell.
    let (lo, hi) = bounds(x);
    for _ in 0..200 {
        let mut p = [0.0; 3];
        for k in 0..3 {
            p[k] = lo[k] + (hi[k] - lo[k]) * (3.0 * rng.uniform() - 1.0);
        }
        if (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]) {
            continue;
        }
        if let Some(xi) = local_from_world::<S>(x, p) {
            assert!(!S::contains(xi, 1e-9), "{:?}: outside point {p:?} located at {xi:?}", S::TYPE);
        }
    }
}

#[test]
fn world_to_local_round_trips() {
    check_round_trip::<Tetra>(&tetra(), 1);
    check_round_trip::<Hexahedron>(&hexahedron(), 2);
    check_round_trip::<Wedge>(&wedge(), 3);
    check_round_trip::<Pyramid>(&pyramid(), 4);
    check_round_trip::<QuadraticTetra>(&quadratic_tetra(), 5);
    check_round_trip::<QuadraticHexahedron>(&quadratic_hexahedron(), 6);
    // The apex itself.
    let x = pyramid();
    let xi = local_from_world::<Pyramid>(&x, x[4]).unwrap();
    assert!((xi[2] - 1.0).abs() < 1e-9, "{xi:?}");
}

/// Quadrature volume against the stratified world-space estimate (64^3 points over the grown
/// bounding box; its standard error is about 1e-3 relative here, dominated by the strata that
/// the cell's boundary cuts).
fn check_volume<S: Shape>(x: &[Vec3], seed: u64) -> (f64, f64) {
    assert_eq!(cell::validity::<S>(x), Validity::Valid);
    let (lo, hi) = grown_bounds(x, 0.1);
    let (v, _) = stratified::<S>(x, lo, hi, 64, 1, |_| Some(0), |_| 1.0, seed);
    let q = cell::volume::<S>(x);
    assert!((v[0] - q).abs() < 4e-3 * q, "{:?}: quadrature {q} vs Monte Carlo {}", S::TYPE, v[0]);
    (q, v[0])
}

#[test]
fn curved_cell_volumes_match_world_space_monte_carlo() {
    for (name, (q, mc)) in [
        ("hexahedron", check_volume::<Hexahedron>(&hexahedron(), 1)),
        ("wedge", check_volume::<Wedge>(&wedge(), 2)),
        ("pyramid", check_volume::<Pyramid>(&pyramid(), 3)),
        ("quadratic tetra", check_volume::<QuadraticTetra>(&quadratic_tetra(), 4)),
        ("quadratic hexahedron", check_volume::<QuadraticHexahedron>(&quadratic_hexahedron(), 5)),
    ] {
        eprintln!("volume, {name}: quadrature {q:.5}, world-space Monte Carlo {mc:.5} ({:+.2e})", mc / q - 1.0);
    }
}

/// Straight-sided quadratic cells are their linear cells, for any edge-node placement along the
/// edges that keeps det J positive (the image is the same solid).
#[test]
fn edge_nodes_moved_along_straight_edges_keep_the_linear_volume() {
    let c = [[0.1, -0.2, 0.3], [2.0, 0.1, 0.0], [0.4, 1.7, 0.2], [0.3, 0.5, 1.9]];
    let mut x = c.to_vec();
    let along = [0.6, 0.4, 0.55, 0.35, 0.5, 0.62];
    for (e, &(a, b)) in pbvr_core::cell::quadratic_tetra::EDGES.iter().enumerate() {
        x.push([0, 1, 2].map(|k| c[a][k] + along[e] * (c[b][k] - c[a][k])));
    }
    let v = cell::volume::<Tetra>(&c);
    assert!((cell::volume::<QuadraticTetra>(&x) - v).abs() < 1e-13 * v);
    let (dmin, dmax) = det_j_range::<QuadraticTetra>(&x, 2000, 1);
    assert!(dmin > 0.0 && dmax / dmin > 1.5, "the parametrisation should be non-uniform: {dmin} {dmax}");

    let mut h: Vec<Vec3> = UNIT_HEX.iter().map(|p| [2.0 * p[0], p[1] + 0.3 * p[2], 1.5 * p[2]]).collect();
    let along = [0.6, 0.4, 0.55, 0.35, 0.5, 0.62, 0.45, 0.4, 0.6, 0.55, 0.38, 0.5];
    let corners = h.clone();
    for (e, &(a, b)) in pbvr_core::cell::quadratic_hexahedron::EDGES.iter().enumerate() {
        h.push([0, 1, 2].map(|k| corners[a][k] + along[e] * (corners[b][k] - corners[a][k])));
    }
    // The parallelepiped 2 x 1 x 1.5: the image of the serendipity map is the same box when the
    // edge nodes slide along straight edges of a box whose faces stay planar.
    let got = cell::volume::<QuadraticHexahedron>(&h);
    assert!((got - 3.0).abs() < 1e-12, "{got}");
}

/// The sampler's combined check (Bernstein positivity first) classifies cells exactly as the
/// pointwise validity check does, and its bound is a valid |det J| bound, on the fixtures and on
/// randomly perturbed copies of them, folded ones included.
#[test]
fn combined_validity_check_agrees_with_the_pointwise_one() {
    fn agree<S: Shape>(x: &[Vec3], seed: u64) -> (usize, usize) {
        let mut rng = Stream::new(seed, 0, 0);
        let (mut valid, mut invalid) = (0, 0);
        for k in 0..300 {
            let amp = 0.02 + 0.6 * k as f64 / 300.0;
            let y: Vec<Vec3> = x.iter().map(|p| [p[0] + amp * (rng.uniform() - 0.5), p[1] + amp * (rng.uniform() - 0.5), p[2] + amp * (rng.uniform() - 0.5)]).collect();
            let (v, bound) = cell::validity_and_det_j_bound::<S>(&y);
            assert_eq!(v, cell::validity::<S>(&y), "{:?} perturbed by {amp}", S::TYPE);
            if v == Validity::Valid {
                valid += 1;
                let (_, hi) = det_j_range::<S>(&y, 2000, seed + k);
                assert!(hi <= bound, "{:?}: sampled |det J| {hi} above the bound {bound}", S::TYPE);
            } else {
                invalid += 1;
            }
        }
        (valid, invalid)
    }
    for (name, (valid, invalid)) in [
        ("quadratic tetra", agree::<QuadraticTetra>(&quadratic_tetra(), 1)),
        ("quadratic hexahedron", agree::<QuadraticHexahedron>(&quadratic_hexahedron(), 2)),
        ("tetra", agree::<Tetra>(&tetra(), 3)),
    ] {
        // Both outcomes occur, so both branches of the check are exercised.
        assert!(valid > 20 && invalid > 0 || name == "tetra", "{name}: {valid} valid, {invalid} invalid");
    }
}
