//! The samplers in the cell types beyond the tetrahedron and hexahedron: chi-square tests that
//! `poisson` is an exact Poisson process of density rho(S(x)) in WORLD space inside strongly
//! curved quadratic cells (expected bin counts from the stratified world-space Monte Carlo of
//! tests/cells_fixtures.rs, which uses neither det J nor quadrature) and in the non-affine
//! pyramid and wedge (analytic cross-sections), including a density that lives only where a
//! quadratic interpolant overshoots its nodal values; the measured bias of the local-coordinate
//! samplers `uniform` and `metropolis` in the same cells; and a mesh mixing all six types.
//! Fixed seeds; a test of exactness fails when p < 1e-4.

mod common;
#[path = "cells_fixtures.rs"]
mod fixtures;

use common::{chi_square_p, OwnedMesh};
use fixtures::*;
use pbvr_core::cell::{self, interpolate, CellType, QuadraticHexahedron, QuadraticTetra, Shape};
use pbvr_core::geometry::Vec3;
use pbvr_core::random::Stream;
use pbvr_core::{sample, DensityFunction, Sampler, SamplingOptions};

const P_MIN: f64 = 1e-4;

fn one_cell(ty: CellType, x: &[Vec3], s: &[f64]) -> OwnedMesh {
    OwnedMesh::from_cells(x.to_vec(), vec![(ty as u8, (0..x.len() as i64).collect())], s.to_vec())
}

fn run(mesh: &OwnedMesh, d: &DensityFunction, sampler: Sampler, reps: u32, seed: u64) -> pbvr_core::ParticleSet {
    sample(&mesh.view(), d, &SamplingOptions::new(sampler, reps, seed)).unwrap().0
}

/// Bins: `NB x NB` over the grown bounding box in world (x, z); each bin is `M x M` strata of
/// the Monte Carlo grid (which is `NB M` along y too), so bin edges add no error to it.
const NB: usize = 6;
const M: usize = 8;

struct Bins {
    lo: Vec3,
    hi: Vec3,
}

impl Bins {
    fn new(x: &[Vec3]) -> Self {
        let (lo, hi) = grown_bounds(x, 0.1);
        Bins { lo, hi }
    }
    fn index(&self, p: Vec3) -> Option<usize> {
        let f = |k: usize| ((p[k] - self.lo[k]) / (self.hi[k] - self.lo[k]) * NB as f64).floor();
        let (i, j) = (f(0), f(2));
        (i >= 0.0 && j >= 0.0 && i < NB as f64 && j < NB as f64).then(|| i as usize + NB * j as usize)
    }
    fn observed(&self, positions: &[[f32; 3]]) -> Vec<f64> {
        let mut h = vec![0.0; NB * NB];
        for p in positions {
            let b = self.index([p[0] as f64, p[1] as f64, p[2] as f64]).expect("particle outside the bins");
            h[b] += 1.0;
        }
        h
    }
    fn expected<S: Shape>(&self, x: &[Vec3], weight: impl Fn(Vec3) -> f64, seed: u64) -> Vec<f64> {
        stratified::<S>(x, self.lo, self.hi, NB * M, NB * NB, |p| self.index(p), weight, seed).0
    }
}

/// Chi-square of observed counts against expected masses scaled to the observed total, with the
/// bins expecting fewer than 5 pooled into one.
fn chi_square(obs: &[f64], mass: &[f64]) -> (f64, f64) {
    let total: f64 = obs.iter().sum();
    let msum: f64 = mass.iter().sum();
    let (mut o, mut e) = (vec![], vec![]);
    let (mut po, mut pe) = (0.0, 0.0);
    for (&ob, &m) in obs.iter().zip(mass) {
        let ex = m / msum * total;
        if ex >= 5.0 {
            o.push(ob);
            e.push(ex);
        } else {
            po += ob;
            pe += ex;
        }
    }
    if pe > 0.0 {
        o.push(po);
        e.push(pe);
    }
    chi_square_p(&o, &e)
}

/// Members giving about `particles` particles at `per_member` particles per member.
fn members_for(particles: f64, per_member: f64) -> u32 {
    (particles / per_member).ceil().max(1.0) as u32
}

fn constant_density() -> DensityFunction {
    DensityFunction::new(&[0.3, 0.3], 0.0, 1.0, 0.05, 0.1).unwrap()
}

/// alpha(t) = 0.6 t^3 on 256 entries over [smin, smax].
fn steep_density(smin: f64, smax: f64) -> DensityFunction {
    let table: Vec<f32> = (0..256).map(|i| 0.6 * (i as f32 / 255.0).powi(3)).collect();
    DensityFunction::new(&table, smin, smax, 0.05, 0.1).unwrap()
}

/// A field for the quadratic cells: world x at the corners, raised by 0.15 at the edge nodes,
/// so it is not linear in world space and its scalar bound exceeds the nodal range.
fn bulging_field(x: &[Vec3], corners: usize) -> Vec<f64> {
    x.iter().enumerate().map(|(i, p)| p[0] + if i >= corners { 0.15 } else { 0.0 }).collect()
}

fn check_poisson_in_a_curved_cell<S: Shape>(x: &[Vec3], corners: usize, steep_reps: u32, seed: u64) {
    let bins = Bins::new(x);
    let v = cell::volume::<S>(x);
    // Constant density: uniform in world space, count L_R rho V.
    let d = constant_density();
    let s = vec![0.5; x.len()];
    let reps = members_for(40_000.0, d.rho(0.5) * v);
    let set = run(&one_cell(S::TYPE, x, &s), &d, Sampler::Poisson, reps, seed);
    let obs = bins.observed(&set.positions);
    let total: f64 = obs.iter().sum();
    let mean = reps as f64 * d.rho(0.5) * v;
    assert!((total - mean).abs() < 4.0 * mean.sqrt(), "{:?}: count {total} vs {mean}", S::TYPE);
    let mass = bins.expected::<S>(x, |_| 1.0, seed + 100);
    let (chi2, p) = chi_square(&obs, &mass);
    eprintln!("{:?} poisson, constant density: {total} particles, chi2 {chi2:.4}, p {p:.4}", S::TYPE);
    assert!(p > P_MIN, "{:?}: not uniform in world space: chi2 {chi2}, p {p}", S::TYPE);

    // A steep density of a field that is curved in world space: rho(S(x)).
    let s = bulging_field(x, corners);
    let (lo, hi) = S::scalar_bounds(&s);
    let nodal_hi = s.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!(hi > nodal_hi);
    let d = steep_density(-0.2, 1.4);
    let reps = steep_reps;
    let set = run(&one_cell(S::TYPE, x, &s), &d, Sampler::Poisson, reps, seed + 1);
    let obs = bins.observed(&set.positions);
    let total: f64 = obs.iter().sum();
    let rho = |xi: Vec3| d.rho(interpolate::<S>(&s, xi));
    let mass = bins.expected::<S>(x, rho, seed + 200);
    let mean = reps as f64 * mass.iter().sum::<f64>();
    assert!(total > 5000.0, "{total} particles: too few for the test");
    assert!((total - mean).abs() < 4.0 * mean.sqrt() + 2e-3 * mean, "{:?}: count {total} vs {mean}", S::TYPE);
    let (chi2, p) = chi_square(&obs, &mass);
    eprintln!(
        "{:?} poisson, rho(S(x)) (scalar bounds [{lo:.3}, {hi:.3}]): {total} particles, chi2 {chi2:.1}, p {p:.3}",
        S::TYPE
    );
    assert!(p > P_MIN, "{:?}: does not follow rho(S(x)): chi2 {chi2}, p {p}", S::TYPE);

    // A density that vanishes up to the largest nodal value: every particle lies where the
    // interpolant overshoots all its nodes, which a sampler bounding the scalar by its nodal
    // range would never visit.
    let s: Vec<f64> =
        x.iter().enumerate().map(|(i, p)| if i < corners { 0.2 * p[0] } else { 0.5 + 0.1 * p[0] }).collect();
    let nodal_hi = s.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let table: Vec<f32> = (0..256).map(|i| 0.6 * i as f32 / 255.0).collect();
    let d = DensityFunction::new(&table, nodal_hi, nodal_hi + 1.0, 0.05, 0.1).unwrap();
    let rho = |xi: Vec3| d.rho(interpolate::<S>(&s, xi));
    let mass = bins.expected::<S>(x, rho, seed + 300);
    let per_member = mass.iter().sum::<f64>();
    assert!(per_member > 0.0);
    let reps = members_for(20_000.0, per_member);
    let set = run(&one_cell(S::TYPE, x, &s), &d, Sampler::Poisson, reps, seed + 2);
    let obs = bins.observed(&set.positions);
    let total: f64 = obs.iter().sum();
    let mean = reps as f64 * per_member;
    assert!((total - mean).abs() < 4.0 * mean.sqrt() + 2e-3 * mean, "{:?}: count {total} vs {mean}", S::TYPE);
    assert!(set.scalars.iter().all(|&v| v as f64 > nodal_hi - 1e-6));
    let (chi2, p) = chi_square(&obs, &mass);
    eprintln!(
        "{:?} poisson, density only above the nodal maximum {nodal_hi:.3}: {total} particles ({reps} members), \
         chi2 {chi2:.1}, p {p:.3}",
        S::TYPE
    );
    assert!(p > P_MIN, "{:?}: overshoot region not sampled exactly: chi2 {chi2}, p {p}", S::TYPE);
}

#[test]
fn poisson_is_exact_in_world_space_in_a_curved_quadratic_tetra() {
    check_poisson_in_a_curved_cell::<QuadraticTetra>(&quadratic_tetra(), 4, 256, 11);
}

#[test]
fn poisson_is_exact_in_world_space_in_a_curved_quadratic_hexahedron() {
    check_poisson_in_a_curved_cell::<QuadraticHexahedron>(&quadratic_hexahedron(), 8, 64, 21);
}

/// A pyramid whose base is neither planar nor a parallelogram and whose apex leans off it:
/// `g(r, s)` of `det J = (1 - t)^2 g` varies, so the sampler's candidates (density
/// `3 (1 - t)^2` in t) are thinned by `|g| / J_max` as well as by the density. World-space
/// chi-square against the stratified Monte Carlo, for a constant density and for a steep one
/// of a field varying along x and z.
#[test]
fn poisson_is_exact_in_world_space_in_a_distorted_pyramid() {
    let x: Vec<Vec3> = vec![[0.0, 0.0, 0.0], [2.0, 0.1, 0.2], [1.7, 1.8, -0.3], [-0.2, 1.2, 0.1], [1.4, 0.3, 1.7]];
    let g = |r: f64, s: f64| cell::det_j::<cell::Pyramid>(&x, [r, s, 0.0]);
    assert!(g(0.1, 0.1) > 0.0 && g(0.9, 0.9) > 0.0 && (g(0.1, 0.1) / g(0.9, 0.9) - 1.0).abs() > 0.2, "g barely varies");
    let bins = Bins::new(&x);
    let v = cell::volume::<cell::Pyramid>(&x);
    let d = constant_density();
    let s = vec![0.5; x.len()];
    let reps = members_for(40_000.0, d.rho(0.5) * v);
    let set = run(&one_cell(CellType::Pyramid, &x, &s), &d, Sampler::Poisson, reps, 70);
    let obs = bins.observed(&set.positions);
    let total: f64 = obs.iter().sum();
    let mean = reps as f64 * d.rho(0.5) * v;
    assert!((total - mean).abs() < 4.0 * mean.sqrt(), "count {total} vs {mean}");
    let (chi2, p) = chi_square(&obs, &bins.expected::<cell::Pyramid>(&x, |_| 1.0, 170));
    eprintln!("distorted pyramid, constant density: {total} particles, chi2 {chi2:.1}, p {p:.3}");
    assert!(p > P_MIN, "not uniform in world space: chi2 {chi2}, p {p}");

    let s: Vec<f64> = x.iter().map(|q| 0.4 * q[0] + 0.5 * q[2]).collect();
    let d = steep_density(-0.2, 1.7);
    let rho = |xi: Vec3| d.rho(interpolate::<cell::Pyramid>(&s, xi));
    let mass = bins.expected::<cell::Pyramid>(&x, rho, 171);
    let reps = members_for(30_000.0, mass.iter().sum::<f64>());
    let set = run(&one_cell(CellType::Pyramid, &x, &s), &d, Sampler::Poisson, reps, 71);
    let obs = bins.observed(&set.positions);
    let total: f64 = obs.iter().sum();
    let mean = reps as f64 * mass.iter().sum::<f64>();
    assert!(total > 5000.0, "{total} particles: too few for the test");
    assert!((total - mean).abs() < 4.0 * mean.sqrt() + 2e-3 * mean, "count {total} vs {mean}");
    let (chi2, p) = chi_square(&obs, &mass);
    eprintln!("distorted pyramid, rho(S(x)): {total} particles ({reps} members), chi2 {chi2:.1}, p {p:.3}");
    assert!(p > P_MIN, "does not follow rho(S(x)): chi2 {chi2}, p {p}");
}

/// `uniform` and `metropolis` place particles uniformly in local coordinates (with a constant
/// density every Metropolis proposal is accepted), so in a curved cell they follow
/// 1/|det J| relative to world-uniform. Measured here: the chi-square against world-uniform
/// and the mean world position, which matches the local-uniform prediction (the mean of X(xi)
/// over uniform xi) rather than the cell's centroid.
fn check_local_sampler_bias<S: Shape>(x: &[Vec3], seed: u64) {
    let bins = Bins::new(x);
    let d = constant_density();
    let s = vec![0.5; x.len()];
    let mass = bins.expected::<S>(x, |_| 1.0, seed + 100);
    let v = cell::volume::<S>(x);
    // The world centroid (the mean of world-uniform samples) and the mean of local-uniform
    // samples, both by a fine Monte Carlo in local coordinates (the centroid weighted by |det J|).
    let mut centroid = [0.0; 3];
    let mut rng = Stream::new(seed, 9, 0);
    let (mut wsum, mut local) = (0.0, [0.0; 3]);
    let n = 400_000;
    for _ in 0..n {
        let xi = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
        let p = cell::world_from_local::<S>(x, xi);
        let w = cell::det_j::<S>(x, xi).abs();
        for k in 0..3 {
            centroid[k] += w * p[k];
            local[k] += p[k];
        }
        wsum += w;
    }
    for k in 0..3 {
        centroid[k] /= wsum;
        local[k] /= n as f64;
    }
    for sampler in [Sampler::Uniform, Sampler::Metropolis] {
        let reps = members_for(40_000.0, d.rho(0.5) * v);
        let set = run(&one_cell(S::TYPE, x, &s), &d, sampler, reps, seed + 1);
        let obs = bins.observed(&set.positions);
        let total: f64 = obs.iter().sum();
        let (chi2, p) = chi_square(&obs, &mass);
        assert!(p < 1e-12, "{:?} {sampler:?} unexpectedly uniform in world space: p {p}", S::TYPE);
        // Count: V rho(S(centroid)), exact for a constant density.
        let want = reps as f64 * v * d.rho(0.5);
        assert!((total - want).abs() < 4.0 * want.sqrt(), "{total} vs {want}");
        let (mut mean, mut sq) = ([0.0; 3], [0.0; 3]);
        for q in &set.positions {
            for k in 0..3 {
                mean[k] += q[k] as f64 / total;
                sq[k] += (q[k] as f64).powi(2) / total;
            }
        }
        let shift: f64 = (0..3).map(|k| (centroid[k] - local[k]).powi(2)).sum::<f64>().sqrt();
        let mut se_max: f64 = 0.0;
        for k in 0..3 {
            let se = ((sq[k] - mean[k] * mean[k]) / total).sqrt();
            se_max = se_max.max(se);
            assert!(
                (mean[k] - local[k]).abs() < 5.0 * se,
                "{:?} {sampler:?}: mean {mean:?} vs local-uniform {local:?}",
                S::TYPE
            );
        }
        assert!(shift > 20.0 * se_max, "bias too small to measure: {shift}");
        eprintln!(
            "{:?} {sampler:?}, constant density: chi2 {chi2:.0} on {} bins (p {p:.1e}); mean position \
             [{:.4}, {:.4}, {:.4}] vs world centroid [{:.4}, {:.4}, {:.4}] (off by {shift:.4})",
            S::TYPE,
            obs.len(),
            mean[0],
            mean[1],
            mean[2],
            centroid[0],
            centroid[1],
            centroid[2]
        );
    }
}

#[test]
fn local_samplers_are_biased_in_curved_quadratic_cells() {
    check_local_sampler_bias::<QuadraticTetra>(&quadratic_tetra(), 31);
    check_local_sampler_bias::<QuadraticHexahedron>(&quadratic_hexahedron(), 41);
}

/// Counts of particle heights in `bins` equal bins of `[0, 1]`.
fn height_histogram(positions: &[[f32; 3]], bins: usize) -> Vec<f64> {
    let mut h = vec![0.0; bins];
    for p in positions {
        let t = (p[2] as f64 * bins as f64).floor() as isize;
        assert!(t >= 0 && (t as usize) < bins, "particle {p:?} outside the cell");
        h[t as usize] += 1.0;
    }
    h
}

/// Mass per bin of a cross-section `area(z)` on [0, 1] (Simpson, 64 panels per bin).
fn profile(area: impl Fn(f64) -> f64, bins: usize) -> Vec<f64> {
    let w = 1.0 / bins as f64;
    (0..bins)
        .map(|b| {
            let n = 64;
            let h = w / n as f64;
            (0..=n)
                .map(|k| {
                    let c = if k == 0 || k == n {
                        1.0
                    } else if k % 2 == 1 {
                        4.0
                    } else {
                        2.0
                    };
                    c * area(b as f64 * w + k as f64 * h)
                })
                .sum::<f64>()
                * h
                / 3.0
        })
        .collect()
}

/// A right pyramid (unit square base, apex at height 1): cross-section (1 - z)^2, volume 1/3,
/// det J = (1 - t)^2 in the collapsed cube. A wedge whose top is its bottom halved about a
/// point (a triangular frustum): cross-section A (1 - z/2)^2, volume 7/12 A. Both non-affine.
#[test]
fn poisson_is_uniform_in_world_space_in_a_pyramid_and_a_wedge() {
    let d = constant_density();
    let pyramid = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.3, 0.6, 1.0]];
    // Wound so that its normal points away from the top triangle (VTK files' orientation).
    let bottom = [[0.0, 0.0, 0.0], [0.2, 1.2, 0.0], [1.5, 0.0, 0.0]];
    let c = [0.6, 0.4];
    let mut wedge = bottom.to_vec();
    wedge.extend(bottom.iter().map(|p| [c[0] + 0.5 * (p[0] - c[0]), c[1] + 0.5 * (p[1] - c[1]), 1.0]));
    let area = 0.5 * 1.5 * 1.2;
    type Case = (CellType, Vec<Vec3>, f64, Box<dyn Fn(f64) -> f64>);
    let cases: [Case; 2] = [
        (CellType::Pyramid, pyramid, 1.0 / 3.0, Box::new(|z: f64| (1.0 - z) * (1.0 - z))),
        (CellType::Wedge, wedge, 7.0 / 12.0 * area, Box::new(|z: f64| (1.0 - 0.5 * z) * (1.0 - 0.5 * z))),
    ];
    for (k, (ty, x, v, a)) in cases.into_iter().enumerate() {
        let mesh = one_cell(ty, &x, &vec![0.5; x.len()]);
        let reps = 32;
        let set = run(&mesh, &d, Sampler::Poisson, reps, 50 + k as u64);
        let obs = height_histogram(&set.positions, 20);
        let total: f64 = obs.iter().sum();
        let mean = reps as f64 * d.rho(0.5) * v;
        assert!((total - mean).abs() < 4.0 * mean.sqrt(), "{ty:?}: count {total} vs {mean}");
        let (chi2, p) = chi_square(&obs, &profile(&a, 20));
        eprintln!("{ty:?} poisson, constant density: {total} particles, chi2 {chi2:.1}, p {p:.3}");
        assert!(p > P_MIN, "{ty:?}: chi2 {chi2}, p {p}");
        // The local-uniform sampler ignores det J: mean height 1/2 in the cube (pyramid) or in
        // t (wedge), against the world-space 1/4 (pyramid) and 11/28 (wedge).
        let set = run(&mesh, &d, Sampler::Uniform, reps, 60 + k as u64);
        let n = set.positions.len() as f64;
        let mean_z = set.positions.iter().map(|q| q[2] as f64).sum::<f64>() / n;
        let exact = if ty == CellType::Pyramid { 0.25 } else { 11.0 / 28.0 };
        assert!((mean_z - 0.5).abs() < 5.0 * 0.29 / n.sqrt(), "{ty:?}: uniform mean z {mean_z}");
        eprintln!("{ty:?} uniform, constant density: mean height {mean_z:.4} vs world-space {exact:.4}");
    }
}

/// One cell of every type in one mesh: all are sampled (none unsupported, invalid or
/// inverted), the Poisson count matches L_R rho sum V, and the estimate is sum V rho.
#[test]
fn a_mesh_mixing_all_six_types_is_sampled() {
    let cells: Vec<(CellType, Vec<Vec3>)> = vec![
        (CellType::Tetra, tetra()),
        (CellType::Hexahedron, hexahedron()),
        (CellType::Wedge, wedge()),
        (CellType::Pyramid, pyramid()),
        (CellType::QuadraticTetra, quadratic_tetra()),
        (CellType::QuadraticHexahedron, quadratic_hexahedron()),
    ];
    let mut points = vec![];
    let mut conn = vec![];
    let mut total_volume = 0.0;
    for (k, (ty, x)) in cells.iter().enumerate() {
        let offset = [3.0 * k as f64, 0.0, 0.0];
        let first = points.len() as i64;
        points.extend(x.iter().map(|p| add(*p, offset)));
        conn.push((*ty as u8, (first..first + x.len() as i64).collect()));
        total_volume += match ty {
            CellType::Tetra => cell::volume::<cell::Tetra>(x),
            CellType::Hexahedron => cell::volume::<cell::Hexahedron>(x),
            CellType::Wedge => cell::volume::<cell::Wedge>(x),
            CellType::Pyramid => cell::volume::<cell::Pyramid>(x),
            CellType::QuadraticTetra => cell::volume::<QuadraticTetra>(x),
            CellType::QuadraticHexahedron => cell::volume::<QuadraticHexahedron>(x),
        };
    }
    let n = points.len();
    let mesh = OwnedMesh::from_cells(points, conn, vec![0.5; n]);
    let d = constant_density();
    let estimate = pbvr_core::sampling::estimate_particles_per_member(&mesh.view(), &d);
    assert!((estimate - d.rho(0.5) * total_volume).abs() < 1e-9 * estimate);
    let reps = 8;
    for sampler in [Sampler::Poisson, Sampler::Uniform, Sampler::Metropolis] {
        let (set, stats) = sample(&mesh.view(), &d, &SamplingOptions::new(sampler, reps, 7)).unwrap();
        assert_eq!((stats.cells, stats.degenerate, stats.inverted), (6, 0, 0));
        let mean = reps as f64 * estimate;
        let got = set.positions.len() as f64;
        assert!((got - mean).abs() < 4.0 * mean.sqrt(), "{sampler:?}: {got} vs {mean}");
    }
}
