//! Statistical tests of the samplers inside single cells, against densities computed
//! independently by quadrature of rho(S(x)) times the cell's cross-section area.
//! Fixed seeds; a test fails when p < 1e-4 (a correct sampler fails one in 10^4 seeds).

mod common;

use common::{chi_square_p, OwnedMesh};
use pbvr_core::{sample, DensityFunction, Sampler, SamplingOptions};

const P_MIN: f64 = 1e-4;

/// A strongly varying opacity: alpha(t) = 0.6 t^3 on 256 entries.
fn steep_opacity() -> Vec<f32> {
    (0..256).map(|i| 0.6 * (i as f32 / 255.0).powi(3)).collect()
}

/// Counts of `coord(particle)` in `bins` equal bins of `[lo, hi]`.
fn histogram(positions: &[[f32; 3]], axis: usize, lo: f64, hi: f64, bins: usize) -> Vec<f64> {
    let mut h = vec![0.0; bins];
    for p in positions {
        let t = ((p[axis] as f64 - lo) / (hi - lo) * bins as f64).floor() as isize;
        assert!(t >= 0 && (t as usize) < bins, "particle {p:?} outside the cell");
        h[t as usize] += 1.0;
    }
    h
}

/// Expected counts per bin of `density(u) * area(u)` over `[lo, hi]` (Simpson, 64 panels per bin),
/// scaled to `total`.
fn expected(density: impl Fn(f64) -> f64, lo: f64, hi: f64, bins: usize, total: f64) -> Vec<f64> {
    let w = (hi - lo) / bins as f64;
    let mass: Vec<f64> = (0..bins)
        .map(|b| {
            let (a, n) = (lo + b as f64 * w, 64);
            let h = w / n as f64;
            (0..=n)
                .map(|k| {
                    let c = if k == 0 || k == n { 1.0 } else if k % 2 == 1 { 4.0 } else { 2.0 };
                    c * density(a + k as f64 * h)
                })
                .sum::<f64>()
                * h
                / 3.0
        })
        .collect();
    let sum: f64 = mass.iter().sum();
    mass.iter().map(|m| m / sum * total).collect()
}

fn run(mesh: &OwnedMesh, density: &DensityFunction, sampler: Sampler, reps: u32, seed: u64) -> pbvr_core::ParticleSet {
    let opts = SamplingOptions::new(sampler, reps, seed);
    sample(&mesh.view(), density, &opts).unwrap().0
}

fn unit_box(size: [f64; 3], f: impl Fn([f64; 3]) -> f64) -> OwnedMesh {
    common::box_hexahedra([1, 1, 1], size, f)
}

fn unit_tet(f: impl Fn([f64; 3]) -> f64) -> OwnedMesh {
    let pts = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let s = pts.iter().map(|&p| f(p)).collect();
    OwnedMesh::from_cells(pts, vec![(10, vec![0, 1, 2, 3])], s)
}

/// The frustum hexahedron: bottom square of side 1 at z = 0, top of side 2 at z = 1. Its
/// trilinear map is not affine (det J = (1 + t)^2); the cross-section at height z is (1 + z)^2.
fn frustum(f: impl Fn([f64; 3]) -> f64) -> OwnedMesh {
    let pts = vec![
        [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0],
        [-0.5, -0.5, 1.0], [1.5, -0.5, 1.0], [1.5, 1.5, 1.0], [-0.5, 1.5, 1.0],
    ];
    let s = pts.iter().map(|&p| f(p)).collect();
    OwnedMesh::from_cells(pts, vec![(12, (0..8).collect())], s)
}

#[test]
fn poisson_follows_rho_in_a_box_with_a_steep_field() {
    let mesh = unit_box([2.0, 1.0, 1.0], |p| p[0] / 2.0);
    let d = DensityFunction::new(&steep_opacity(), 0.0, 1.0, 0.05, 0.1).unwrap();
    let set = run(&mesh, &d, Sampler::Poisson, 64, 1);
    let obs = histogram(&set.positions, 0, 0.0, 2.0, 20);
    let total: f64 = obs.iter().sum();
    // Total count: Poisson with mean L_R * integral rho dV (area 1 cross-section).
    let n = 20_000;
    let mean = 64.0 * 2.0 * (0..n).map(|k| d.rho((k as f64 + 0.5) / n as f64)).sum::<f64>() / n as f64;
    assert!((total - mean).abs() < 4.0 * mean.sqrt(), "count {total} vs {mean}");
    let exp = expected(|x| d.rho(x / 2.0), 0.0, 2.0, 20, total);
    let (bins_obs, bins_exp): (Vec<f64>, Vec<f64>) = obs.iter().zip(&exp).filter(|(_, e)| **e >= 5.0).map(|(o, e)| (*o, *e)).unzip();
    let (chi2, p) = chi_square_p(&bins_obs, &bins_exp);
    assert!(p > P_MIN, "chi2 {chi2}, p {p}");
}

#[test]
fn poisson_follows_rho_in_a_tetrahedron() {
    let mesh = unit_tet(|p| p[0]);
    let d = DensityFunction::new(&steep_opacity(), 0.0, 1.0, 0.02, 0.1).unwrap();
    let set = run(&mesh, &d, Sampler::Poisson, 256, 2);
    let obs = histogram(&set.positions, 0, 0.0, 1.0, 16);
    let total: f64 = obs.iter().sum();
    assert!(total > 5_000.0, "{total} particles: too few for the test");
    let exp = expected(|x| d.rho(x) * (1.0 - x) * (1.0 - x) / 2.0, 0.0, 1.0, 16, total);
    let (o, e): (Vec<f64>, Vec<f64>) = obs.iter().zip(&exp).filter(|(_, e)| **e >= 5.0).map(|(o, e)| (*o, *e)).unzip();
    let (chi2, p) = chi_square_p(&o, &e);
    assert!(p > P_MIN, "chi2 {chi2}, p {p}");
}

#[test]
fn poisson_is_uniform_in_world_space_in_a_non_affine_hexahedron() {
    let mesh = frustum(|_| 0.5);
    let d = DensityFunction::new(&[0.3, 0.3], 0.0, 1.0, 0.05, 0.1).unwrap();
    let set = run(&mesh, &d, Sampler::Poisson, 16, 3);
    let obs = histogram(&set.positions, 2, 0.0, 1.0, 20);
    let total: f64 = obs.iter().sum();
    // Expected count: rho * volume (7/3) per member.
    let mean = 16.0 * d.rho(0.5) * 7.0 / 3.0;
    assert!((total - mean).abs() < 4.0 * mean.sqrt(), "count {total} vs {mean}");
    let exp = expected(|z| (1.0 + z) * (1.0 + z), 0.0, 1.0, 20, total);
    let (chi2, p) = chi_square_p(&obs, &exp);
    assert!(p > P_MIN, "chi2 {chi2}, p {p}");
}

#[test]
fn poisson_follows_rho_in_a_non_affine_hexahedron() {
    let mesh = frustum(|p| p[2]);
    let d = DensityFunction::new(&steep_opacity(), 0.0, 1.0, 0.05, 0.1).unwrap();
    let set = run(&mesh, &d, Sampler::Poisson, 64, 4);
    let obs = histogram(&set.positions, 2, 0.0, 1.0, 20);
    let total: f64 = obs.iter().sum();
    let exp = expected(|z| d.rho(z) * (1.0 + z) * (1.0 + z), 0.0, 1.0, 20, total);
    let (o, e): (Vec<f64>, Vec<f64>) = obs.iter().zip(&exp).filter(|(_, e)| **e >= 5.0).map(|(o, e)| (*o, *e)).unzip();
    let (chi2, p) = chi_square_p(&o, &e);
    assert!(p > P_MIN, "chi2 {chi2}, p {p}");
}

/// The paper's Metropolis sampler is biased where rho varies inside a cell: emitting accepted
/// moves only flattens the distribution towards uniform, and its count uses the centroid
/// density. This test measures both and fails if the bias disappears (or changes sign), so the
/// documentation in sampling/metropolis.rs stays true. With a constant density it is exact.
#[test]
fn metropolis_bias_is_documented() {
    let mesh = unit_box([2.0, 1.0, 1.0], |p| p[0] / 2.0);
    let d = DensityFunction::new(&steep_opacity(), 0.0, 1.0, 0.05, 0.1).unwrap();
    let reps = 64;
    let set = run(&mesh, &d, Sampler::Metropolis, reps, 5);
    let obs = histogram(&set.positions, 0, 0.0, 2.0, 20);
    let total: f64 = obs.iter().sum();
    let exp = expected(|x| d.rho(x / 2.0), 0.0, 2.0, 20, total);
    let (o, e): (Vec<f64>, Vec<f64>) = obs.iter().zip(&exp).filter(|(_, e)| **e >= 5.0).map(|(o, e)| (*o, *e)).unzip();
    let (chi2, p) = chi_square_p(&o, &e);
    assert!(p < 1e-12, "metropolis unexpectedly matches rho: chi2 {chi2}, p {p}");
    // Flattening: the mean position is pulled from the exact one towards the centre (x = 1).
    let mean_x = set.positions.iter().map(|q| q[0] as f64).sum::<f64>() / total;
    let n = 20_000;
    let xs: Vec<f64> = (0..n).map(|k| 2.0 * (k as f64 + 0.5) / n as f64).collect();
    let w: Vec<f64> = xs.iter().map(|&x| d.rho(x / 2.0)).collect();
    let exact_mean = xs.iter().zip(&w).map(|(x, w)| x * w).sum::<f64>() / w.iter().sum::<f64>();
    assert!(mean_x < exact_mean - 0.05 && mean_x > 1.0, "mean x {mean_x}, exact {exact_mean}");
    // Count: V rho(S(centroid)) per member, not the integral of rho (which is larger here).
    let centroid_count = 2.0 * d.rho(0.5) * reps as f64;
    let integral_count = w.iter().sum::<f64>() / n as f64 * 2.0 * reps as f64;
    assert!((total - centroid_count).abs() < 4.0 * centroid_count.sqrt(), "{total} vs {centroid_count}");
    assert!(integral_count > 1.5 * centroid_count);
    eprintln!(
        "metropolis bias (box, alpha = 0.6 t^3): mean x {mean_x:.3} vs exact {exact_mean:.3}; \
         count {total} vs exact {integral_count:.0} (ratio {:.3}); chi2 {chi2:.0}",
        total / integral_count
    );

    // Constant density: every proposal is accepted, so the chain is uniform and unbiased.
    let flat = unit_box([2.0, 1.0, 1.0], |_| 0.5);
    let set = run(&flat, &d, Sampler::Metropolis, 256, 6);
    let obs = histogram(&set.positions, 0, 0.0, 2.0, 20);
    let total: f64 = obs.iter().sum();
    let (chi2, p) = chi_square_p(&obs, &vec![total / 20.0; 20]);
    assert!(p > P_MIN, "constant density: chi2 {chi2}, p {p}");
}

/// The uniform sampler (and Metropolis) sample local coordinates: in a non-affine cell this
/// ignores |det J| and over-weights the small end of the frustum.
#[test]
fn local_uniform_sampling_is_biased_in_a_non_affine_cell() {
    let mesh = frustum(|_| 0.5);
    let d = DensityFunction::new(&[0.3, 0.3], 0.0, 1.0, 0.05, 0.1).unwrap();
    let set = run(&mesh, &d, Sampler::Uniform, 16, 7);
    let obs = histogram(&set.positions, 2, 0.0, 1.0, 20);
    let total: f64 = obs.iter().sum();
    let exp = expected(|z| (1.0 + z) * (1.0 + z), 0.0, 1.0, 20, total);
    let (_, p) = chi_square_p(&obs, &exp);
    assert!(p < 1e-12, "uniform sampling matched world space: p {p}");
    // In local coordinates it is uniform in t: the mean height is 1/2, world-space exact 0.607.
    let mean_z = set.positions.iter().map(|q| q[2] as f64).sum::<f64>() / total;
    assert!((mean_z - 0.5).abs() < 0.01, "mean z {mean_z}");
}
