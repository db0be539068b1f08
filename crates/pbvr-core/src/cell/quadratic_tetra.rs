//! Quadratic tetrahedron (VTK_QUADRATIC_TETRA = 24, 10 nodes).
//!
//! Reference domain: `r, s, t >= 0, r + s + t <= 1` (volume 1/6), with barycentrics
//! `L = (1 - r - s - t, r, s, t)`. Nodes (VTK order): the corners 0 = (0,0,0), 1 = (1,0,0),
//! 2 = (0,1,0), 3 = (0,0,1), then the edge midpoints 4 = (0,1), 5 = (1,2), 6 = (2,0), 7 = (0,3),
//! 8 = (1,3), 9 = (2,3) (pairs of corners).
//!
//! Shape functions: `N_i = L_i (2 L_i - 1)` at corner `i`, `N = 4 L_a L_b` at the midpoint of edge
//! `(a, b)`; they span all quadratics in `(r, s, t)`. Derivatives:
//! `d[i] = [dN_i/dr, dN_i/ds, dN_i/dt]`, from `dL/dxi = (-1,-1,-1), e_r, e_s, e_t`.
//! A cell whose midpoint nodes sit at the middle of straight edges is the linear tetrahedron;
//! moving them curves the cell and makes the map non-affine.
//!
//! `det J` is a cubic (each column `X_a = dX/dxi_a` is linear), so the quadrature is the
//! symmetric 14-point rule of degree 5 with positive weights (Walkington's, also in Keast
//! 1986), exact for `det J` with margin.
//!
//! Scalar bounds: in the degree-2 Bernstein basis of the simplex (`L_i^2`, `2 L_a L_b`) the
//! interpolant has the coefficients `S_i` at the corners and `2 S_ab - (S_a + S_b) / 2` on the
//! edges; these bound it (the basis is non-negative with unit sum), including the overshoot of
//! a curved field beyond its nodal values.

use super::tetra::Tetra;
use super::{CellType, Shape};
use crate::geometry::{det3, Mat3, Vec3};

pub struct QuadraticTetra;

/// Corner pairs of the edge nodes 4..9.
pub const EDGES: [(usize, usize); 6] = [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)];

/// Local coordinates of the nodes.
pub const NODES: [[f64; 3]; 10] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.5, 0.0, 0.0],
    [0.5, 0.5, 0.0],
    [0.0, 0.5, 0.0],
    [0.0, 0.0, 0.5],
    [0.5, 0.0, 0.5],
    [0.0, 0.5, 0.5],
];

/// Derivatives of the barycentrics `L_0..L_3` along `r, s, t`.
const DL: [Vec3; 4] = [[-1.0, -1.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

// The 14-point rule: orbits (a, a, a, 1 - 3a) of 4 points and (b, b, 1/2 - b, 1/2 - b) of 6.
const A1: f64 = 0.092_735_250_310_891_2;
const W1: f64 = 0.012_248_840_519_393_66;
const A2: f64 = 0.310_885_919_263_300_6;
const W2: f64 = 0.018_781_320_953_002_64;
const B3: f64 = 0.454_496_295_874_350_4;
const W3: f64 = 0.007_091_003_462_846_911;
const C1: f64 = 1.0 - 3.0 * A1;
const C2: f64 = 1.0 - 3.0 * A2;
const D3: f64 = 0.5 - B3;
/// Points as barycentrics `(L_1, L_2, L_3) = (r, s, t)`.
const QUAD: [(Vec3, f64); 14] = [
    ([A1, A1, A1], W1),
    ([C1, A1, A1], W1),
    ([A1, C1, A1], W1),
    ([A1, A1, C1], W1),
    ([A2, A2, A2], W2),
    ([C2, A2, A2], W2),
    ([A2, C2, A2], W2),
    ([A2, A2, C2], W2),
    // L_0 = b with one of L_1..L_3, the other two 1/2 - b; and L_0 = 1/2 - b likewise.
    ([B3, D3, D3], W3),
    ([D3, B3, D3], W3),
    ([D3, D3, B3], W3),
    ([D3, B3, B3], W3),
    ([B3, D3, B3], W3),
    ([B3, B3, D3], W3),
];

/// `integral |det J|` by the cell's 14-point rule (what [`super::volume`] computes, in
/// about half the operations): the Jacobian is affine in `xi` (each derivative of a
/// quadratic shape function is linear), so it is computed at the four corners of the
/// reference tetrahedron and interpolated to the rule's points by their barycentrics.
pub fn quadrature_volume(x: &[Vec3]) -> f64 {
    let zero = [0.0; 10];
    let corners: [Mat3; 4] = std::array::from_fn(|v| super::jacobian_and_local_gradient::<QuadraticTetra>(x, &zero, NODES[v]).0);
    QUAD.iter()
        .map(|&(xi, w)| {
            let l = barycentrics(xi);
            let j: Mat3 = std::array::from_fn(|a| std::array::from_fn(|k| l[0] * corners[0][a][k] + l[1] * corners[1][a][k] + l[2] * corners[2][a][k] + l[3] * corners[3][a][k]));
            w * det3(&j).abs()
        })
        .sum()
}

#[inline(always)]
fn barycentrics(xi: Vec3) -> [f64; 4] {
    [1.0 - xi[0] - xi[1] - xi[2], xi[0], xi[1], xi[2]]
}

impl Shape for QuadraticTetra {
    const TYPE: CellType = CellType::QuadraticTetra;
    const NODES: usize = 10;
    const REFERENCE_VOLUME: f64 = 1.0 / 6.0;

    #[inline]
    fn weights(xi: Vec3, n: &mut [f64]) {
        let l = barycentrics(xi);
        for i in 0..4 {
            n[i] = l[i] * (2.0 * l[i] - 1.0);
        }
        for (e, &(a, b)) in EDGES.iter().enumerate() {
            n[4 + e] = 4.0 * l[a] * l[b];
        }
    }

    #[inline]
    fn derivatives(xi: Vec3, d: &mut [Vec3]) {
        let l = barycentrics(xi);
        for i in 0..4 {
            let f = 4.0 * l[i] - 1.0;
            d[i] = [f * DL[i][0], f * DL[i][1], f * DL[i][2]];
        }
        for (e, &(a, b)) in EDGES.iter().enumerate() {
            let (la, lb) = (4.0 * l[a], 4.0 * l[b]);
            d[4 + e] = [la * DL[b][0] + lb * DL[a][0], la * DL[b][1] + lb * DL[a][1], la * DL[b][2] + lb * DL[a][2]];
        }
    }

    #[inline]
    fn sample_reference(u: [f64; 3]) -> Vec3 {
        Tetra::sample_reference(u)
    }

    fn centroid() -> Vec3 {
        [0.25; 3]
    }

    fn contains(xi: Vec3, tol: f64) -> bool {
        Tetra::contains(xi, tol)
    }

    fn quadrature() -> &'static [(Vec3, f64)] {
        &QUAD
    }

    /// Bernstein bound. Each column `X_a` is linear, so `X_a = sum_v L_v c_av` with `c_av` its
    /// value at corner `v`, and `det J = sum_(u,v,w) L_u L_v L_w det(c_ru, c_sv, c_tw)`. In the
    /// cubic Bernstein basis `3!/alpha! L^alpha` the coefficient of the multi-index `alpha` is the
    /// mean of `det(c_ru, c_sv, c_tw)` over the ordered triples `(u, v, w)` with that multiset;
    /// the 20 coefficients bound `|det J|`. Exact for straight-sided cells (all equal `6 V`).
    fn det_j_range(x: &[Vec3]) -> Option<(f64, f64)> {
        let mut c = [[[0.0; 3]; 4]; 3]; // c[a][v]
        for v in 0..4 {
            let j = super::jacobian_and_local_gradient::<Self>(x, &[0.0; 10], NODES[v]).0;
            for a in 0..3 {
                c[a][v] = j[a];
            }
        }
        let mut sum = [0.0; 64];
        let mut count = [0u32; 64];
        for u in 0..4 {
            for v in 0..4 {
                for w in 0..4 {
                    let mut k = [u, v, w];
                    k.sort_unstable();
                    let key = k[0] * 16 + k[1] * 4 + k[2];
                    sum[key] += det3(&[c[0][u], c[1][v], c[2][w]]);
                    count[key] += 1;
                }
            }
        }
        let (lo, hi) = (0..64)
            .filter(|&k| count[k] > 0)
            .map(|k| sum[k] / count[k] as f64)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), c| (lo.min(c), hi.max(c)));
        Some((lo, hi))
    }

    fn det_j_bound(x: &[Vec3]) -> f64 {
        let (lo, hi) = Self::det_j_range(x).expect("computed for this type");
        lo.abs().max(hi.abs()) * (1.0 + 1e-12)
    }

    fn scalar_bounds(s: &[f64]) -> (f64, f64) {
        let mut lo = s[..4].iter().copied().fold(f64::INFINITY, f64::min);
        let mut hi = s[..4].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        for (e, &(a, b)) in EDGES.iter().enumerate() {
            let c = 2.0 * s[4 + e] - 0.5 * (s[a] + s[b]);
            lo = lo.min(c);
            hi = hi.max(c);
        }
        (lo, hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cell::{det_j, interpolate, test_support::*, volume};
    use crate::geometry::{add, cross, dot, norm, scale, sub};

    fn straight() -> Vec<Vec3> {
        let c = [[0.1, -0.2, 0.3], [2.0, 0.1, 0.0], [0.4, 1.7, 0.2], [0.3, 0.5, 1.9]];
        let mut x = c.to_vec();
        for &(a, b) in &EDGES {
            x.push(scale(add(c[a], c[b]), 0.5));
        }
        x
    }

    /// Curved edges and midpoints moved along their edges.
    fn curved() -> Vec<Vec3> {
        let mut x = straight();
        x[4] = add(x[4], [0.25, -0.1, 0.05]);
        x[5] = add(x[5], [0.15, 0.2, -0.1]);
        x[9] = add(x[9], [-0.1, 0.05, 0.2]);
        x
    }

    fn linear_volume(x: &[Vec3]) -> f64 {
        dot(sub(x[1], x[0]), cross(sub(x[2], x[0]), sub(x[3], x[0]))).abs() / 6.0
    }

    #[test]
    fn quadrature_is_exact_to_degree_five() {
        let fact = |n: i32| (1..=n).map(|k| k as f64).product::<f64>();
        for p in 0..=5 {
            for q in 0..=5 - p {
                for r in 0..=5 - p - q {
                    let exact = fact(p) * fact(q) * fact(r) / fact(p + q + r + 3);
                    let got: f64 = QUAD.iter().map(|(xi, w)| w * xi[0].powi(p) * xi[1].powi(q) * xi[2].powi(r)).sum();
                    assert!((got - exact).abs() < 1e-15 + 1e-13 * exact, "{p} {q} {r}: {got} vs {exact}");
                }
            }
        }
    }

    #[test]
    fn partition_of_unity() {
        check_partition_of_unity::<QuadraticTetra>();
        check_reference_sampling_domain::<QuadraticTetra>();
    }

    #[test]
    fn reproduces_linear_world_fields_on_a_curved_cell() {
        check_linear_reproduction::<QuadraticTetra>(&curved());
    }

    #[test]
    fn reproduces_quadratic_local_fields() {
        let f = |xi: Vec3| {
            let [r, s, t] = xi;
            0.3 - r + 2.0 * s + 0.5 * t + 1.5 * r * r - 0.7 * s * s + 0.2 * t * t + r * s - 2.0 * s * t + 0.9 * r * t
        };
        check_local_reproduction::<QuadraticTetra>(&NODES, f);
    }

    #[test]
    fn gradients_match_finite_differences() {
        let x = curved();
        let s: Vec<f64> = x.iter().map(|p| (p[0] * 2.0).cos() + p[1] * p[2] * p[2]).collect();
        check_gradients::<QuadraticTetra>(&x, &s);
    }

    #[test]
    fn straight_cell_is_the_linear_tetrahedron() {
        let x = straight();
        let v = linear_volume(&x);
        assert!((volume::<QuadraticTetra>(&x) - v).abs() < 1e-14 * v);
        assert!((QuadraticTetra::det_j_bound(&x) - 6.0 * v).abs() < 1e-11 * v);
        let s: Vec<f64> = (0..4).map(|i| i as f64).collect::<Vec<_>>();
        let mut sq = s.clone();
        sq.extend(EDGES.iter().map(|&(a, b)| 0.5 * (s[a] + s[b])));
        assert_eq!(QuadraticTetra::scalar_bounds(&sq), (0.0, 3.0));
    }

    /// Moving one midpoint by `d` adds a rank-one term to J: det(A + u d^T) = det A (1 + d^T A^-1 u),
    /// which integrates (divergence theorem) to `V + 1/3 sum_F A_F d . n_F` over the two faces F
    /// that hold the edge (the edge function `4 L_a L_b` averages 1/3 over them).
    #[test]
    fn one_curved_edge_adds_a_third_of_the_flux_of_its_displacement() {
        let mut x = straight();
        let d = [0.2, -0.3, 0.25];
        x[5] = add(x[5], d); // edge (1, 2)
        let c = &x[..4];
        let centroid = scale(add(add(c[0], c[1]), add(c[2], c[3])), 0.25);
        let mut dv = 0.0;
        for opposite in [0usize, 3] {
            // Faces (1, 2, 3) and (0, 1, 2) hold the edge (1, 2).
            let f: Vec<Vec3> = (0..4).filter(|&k| k != opposite).map(|k| c[k]).collect();
            let mut n = cross(sub(f[1], f[0]), sub(f[2], f[0]));
            if dot(n, sub(f[0], centroid)) < 0.0 {
                n = scale(n, -1.0);
            }
            let area = 0.5 * norm(n);
            dv += area * dot(d, scale(n, 1.0 / norm(n))) / 3.0;
        }
        let want = linear_volume(&x) + dv;
        assert!((volume::<QuadraticTetra>(&x) - want).abs() < 1e-13, "{} vs {want}", volume::<QuadraticTetra>(&x));
        assert!(det_j::<QuadraticTetra>(&x, [0.3, 0.3, 0.1]) > 0.0);
    }

    #[test]
    fn scalar_bounds_contain_the_overshoot() {
        // Corner values 0 and 1 on edge (0, 1) with 0.9 at its midpoint: along the edge
        // S(u) = 2.6 u - 1.6 u^2 peaks at u = 13/16 with 1.05625, above every nodal value.
        let corners = [0.0, 1.0, 0.0, 0.0];
        let mut s = corners.to_vec();
        s.extend(EDGES.iter().map(|&(a, b)| 0.5 * (corners[a] + corners[b])));
        s[4] = 0.9;
        let peak = interpolate::<QuadraticTetra>(&s, [13.0 / 16.0, 0.0, 0.0]);
        assert!((peak - 1.05625).abs() < 1e-14);
        let (lo, hi) = QuadraticTetra::scalar_bounds(&s);
        assert!(lo == 0.0 && (hi - 1.3).abs() < 1e-15); // 2 (0.9) - (0 + 1) / 2
        assert!(peak > 1.0 && peak <= hi);
    }

    /// The interpolated-Jacobian volume equals the generic quadrature on curved cells.
    #[test]
    fn quadrature_volume_matches_the_generic_rule() {
        let mut rng = crate::random::Stream::new(6, 6, 6);
        for trial in 0..500 {
            let warp = [0.05, 0.2, 0.5][trial % 3];
            let x: Vec<Vec3> = NODES.iter().map(|c| [0, 1, 2].map(|k| 2.0 * c[k] + warp * (rng.uniform() - 0.5))).collect();
            let (fast, generic) = (quadrature_volume(&x), crate::cell::volume::<QuadraticTetra>(&x));
            assert!((fast - generic).abs() <= 1e-12 * generic.max(1e-300), "trial {trial}: {fast} vs {generic}");
        }
    }
}
