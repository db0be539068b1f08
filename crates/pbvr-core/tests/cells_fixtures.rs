//! Cells shared by the `cells_*` tests (included with `#[path]`), and an independent estimate of
//! how a cell's volume (or any integral over it) falls into world-space bins: a stratified
//! Monte Carlo over the cell's bounding box that locates each point with Newton's method. It uses
//! neither det J nor the quadrature rules, only the map X and its inversion.
#![allow(dead_code)]

use pbvr_core::cell::{self, Shape};
use pbvr_core::geometry::Vec3;
use pbvr_core::random::Stream;

pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub fn mid(a: Vec3, b: Vec3) -> Vec3 {
    [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), 0.5 * (a[2] + b[2])]
}

pub const UNIT_HEX: [Vec3; 8] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [1.0, 1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, 1.0],
    [1.0, 0.0, 1.0],
    [1.0, 1.0, 1.0],
    [0.0, 1.0, 1.0],
];

/// A distorted tetrahedron.
pub fn tetra() -> Vec<Vec3> {
    vec![[0.1, -0.2, 0.3], [2.0, 0.1, 0.0], [0.4, 1.7, 0.2], [0.3, 0.5, 1.9]]
}

/// A distorted (non-affine) hexahedron.
pub fn hexahedron() -> Vec<Vec3> {
    let mut x = UNIT_HEX.to_vec();
    x[1] = [1.2, 0.2, -0.1];
    x[6] = [1.4, 1.2, 1.3];
    x[7] = [-0.2, 0.9, 1.1];
    x
}

/// A wedge with a sheared, tilted, shrunk top (non-affine).
pub fn wedge() -> Vec<Vec3> {
    vec![[0.0, 0.0, 0.0], [0.2, 1.4, 0.1], [1.6, 0.1, 0.0], [0.3, 0.2, 1.0], [0.4, 1.0, 0.9], [1.2, 0.3, 1.3]]
}

/// A pyramid over a non-planar quadrilateral, apex off-centre.
pub fn pyramid() -> Vec<Vec3> {
    vec![[0.0, 0.0, 0.0], [1.5, 0.1, 0.1], [1.4, 1.3, -0.2], [-0.1, 1.1, 0.0], [0.5, 0.8, 1.4]]
}

/// A strongly curved quadratic tetrahedron on the unit corners: every edge bowed and the edge
/// nodes moved along their edges; det J varies by a factor of 3.4 over the cell.
pub fn quadratic_tetra() -> Vec<Vec3> {
    vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.72, -0.12, -0.08], // (0, 1)
        [0.62, 0.62, -0.05],  // (1, 2)
        [-0.1, 0.38, -0.06],  // (2, 0)
        [-0.08, -0.08, 0.66], // (0, 3)
        [0.6, -0.1, 0.6],     // (1, 3)
        [0.0, 0.55, 0.6],     // (2, 3)
    ]
}

/// A strongly curved quadratic hexahedron on the unit cube's corners: six edges bowed, two
/// edge nodes moved far along their edges; det J varies by a factor of 7.7 over the cell.
pub fn quadratic_hexahedron() -> Vec<Vec3> {
    let c = UNIT_HEX;
    let edges = pbvr_core::cell::quadratic_hexahedron::EDGES;
    let mut x = c.to_vec();
    x.extend(edges.iter().map(|&(a, b)| mid(c[a], c[b])));
    x[8] = [0.68, -0.12, -0.1]; // (0, 1): moved along the edge and bowed out
    x[10] = [0.5, 1.15, -0.08]; // (2, 3)
    x[13] = [1.12, 0.5, 1.1]; // (5, 6)
    x[16] = [-0.14, -0.1, 0.34]; // (0, 4): moved towards 0
    x[18] = [1.1, 1.1, 0.55]; // (2, 6)
    x[15] = [-0.1, 0.62, 1.1]; // (7, 4)
    x
}

/// The cell's bounding box.
pub fn bounds(x: &[Vec3]) -> (Vec3, Vec3) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in x {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// A box that surely holds a curved cell: its bounding box grown by `margin` of its size.
pub fn grown_bounds(x: &[Vec3], margin: f64) -> (Vec3, Vec3) {
    let (mut lo, mut hi) = bounds(x);
    for k in 0..3 {
        let d = hi[k] - lo[k];
        lo[k] -= margin * d;
        hi[k] += margin * d;
    }
    (lo, hi)
}

/// Stratified Monte Carlo over the box `[lo, hi]` cut into `n^3` strata (one uniform point in
/// each): the sum of `weight(xi) * stratum volume` over the points inside the cell, per bin
/// `bin(p)` (`None`: no bin). Returns the per-bin sums and the number of points whose location
/// failed (Newton returned `None`).
#[allow(clippy::too_many_arguments)]
pub fn stratified<S: Shape>(
    x: &[Vec3],
    lo: Vec3,
    hi: Vec3,
    n: usize,
    bins: usize,
    bin: impl Fn(Vec3) -> Option<usize>,
    weight: impl Fn(Vec3) -> f64,
    seed: u64,
) -> (Vec<f64>, usize) {
    let mut out = vec![0.0; bins];
    let mut failed = 0;
    let h = [(hi[0] - lo[0]) / n as f64, (hi[1] - lo[1]) / n as f64, (hi[2] - lo[2]) / n as f64];
    let dv = h[0] * h[1] * h[2];
    let mut rng = Stream::new(seed, 0, 0);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = [
                    lo[0] + (i as f64 + rng.uniform()) * h[0],
                    lo[1] + (j as f64 + rng.uniform()) * h[1],
                    lo[2] + (k as f64 + rng.uniform()) * h[2],
                ];
                match cell::local_from_world::<S>(x, p) {
                    Some(xi) if S::contains(xi, 0.0) => {
                        if let Some(b) = bin(p) {
                            out[b] += weight(xi) * dv;
                        }
                    }
                    Some(_) => {}
                    None => failed += 1,
                }
            }
        }
    }
    (out, failed)
}

/// Sample-based extremes of |det J| over the reference domain.
pub fn det_j_range<S: Shape>(x: &[Vec3], samples: usize, seed: u64) -> (f64, f64) {
    let mut rng = Stream::new(seed, 0, 0);
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for _ in 0..samples {
        let xi = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
        let d = cell::det_j::<S>(x, xi);
        lo = lo.min(d);
        hi = hi.max(d);
    }
    (lo, hi)
}
