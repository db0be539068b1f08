//! Trilinear hexahedron (VTK_HEXAHEDRON = 12).
//!
//! Reference domain: the unit cube `[0,1]^3` (volume 1), as in the paper and VTK. Nodes (VTK
//! order): 0 = (0,0,0), 1 = (1,0,0), 2 = (1,1,0), 3 = (0,1,0), 4 = (0,0,1), 5 = (1,0,1),
//! 6 = (1,1,1), 7 = (0,1,1).
//! Shape functions: `N_i = f(r; r_i) f(s; s_i) f(t; t_i)` with `f(u; 0) = 1 - u, f(u; 1) = u`.
//! `det J` is a polynomial of degree 2 in each variable, so the 2x2x2 Gauss rule integrates it
//! exactly.

use super::{CellType, Shape};
use crate::geometry::Vec3;

pub struct Hexahedron;

/// Local coordinates of the nodes.
pub const NODES: [[f64; 3]; 8] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [1.0, 1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, 1.0],
    [1.0, 0.0, 1.0],
    [1.0, 1.0, 1.0],
    [0.0, 1.0, 1.0],
];

const G0: f64 = 0.5 - 0.288_675_134_594_812_9; // 0.5 -+ 0.5 / sqrt(3)
const G1: f64 = 0.5 + 0.288_675_134_594_812_9;
const QUAD: [(Vec3, f64); 8] = [
    ([G0, G0, G0], 0.125),
    ([G1, G0, G0], 0.125),
    ([G0, G1, G0], 0.125),
    ([G1, G1, G0], 0.125),
    ([G0, G0, G1], 0.125),
    ([G1, G0, G1], 0.125),
    ([G0, G1, G1], 0.125),
    ([G1, G1, G1], 0.125),
];

/// `det J` at the eight points of the 2 x 2 x 2 Gauss rule ([`Shape::quadrature`]'s, in the
/// order `r` fastest), in about a fifth of the operations of [`super::det_j`] at each. The
/// Jacobian rows are bilinear in the other two coordinates,
///
/// ```text
/// dX/dr = (1-s)(1-t) (x1 - x0) + s (1-t) (x2 - x3) + (1-s) t (x5 - x4) + s t (x6 - x7)
/// dX/ds = (1-r)(1-t) (x3 - x0) + r (1-t) (x2 - x1) + (1-r) t (x7 - x4) + r t (x6 - x5)
/// dX/dt = (1-r)(1-s) (x4 - x0) + r (1-s) (x5 - x1) + (1-r) s (x7 - x3) + r s (x6 - x2)
/// ```
///
/// so each row takes four values over the Gauss points (one per pair of the other two
/// coordinates), and the eight determinants combine them.
pub fn gauss_dets(x: &[Vec3]) -> [f64; 8] {
    use crate::geometry::{det3, sub};
    let g = [G0, G1];
    // Row a at the Gauss pair (p, q) of the other two coordinates (in order), from the edge
    // vectors e[a][k] along axis a: weights (1-p)(1-q), p(1-q), (1-p)q, pq.
    let e = [
        [sub(x[1], x[0]), sub(x[2], x[3]), sub(x[5], x[4]), sub(x[6], x[7])],
        [sub(x[3], x[0]), sub(x[2], x[1]), sub(x[7], x[4]), sub(x[6], x[5])],
        [sub(x[4], x[0]), sub(x[5], x[1]), sub(x[7], x[3]), sub(x[6], x[2])],
    ];
    let mut rows = [[[[0.0; 3]; 2]; 2]; 3];
    for (a, ea) in e.iter().enumerate() {
        for (i, &p) in g.iter().enumerate() {
            for (j, &q) in g.iter().enumerate() {
                let w = [(1.0 - p) * (1.0 - q), p * (1.0 - q), (1.0 - p) * q, p * q];
                rows[a][i][j] = std::array::from_fn(|k| w[0] * ea[0][k] + w[1] * ea[1][k] + w[2] * ea[2][k] + w[3] * ea[3][k]);
            }
        }
    }
    std::array::from_fn(|n| {
        let (r, s, t) = (n & 1, (n >> 1) & 1, n >> 2);
        det3(&[rows[0][s][t], rows[1][r][t], rows[2][r][s]])
    })
}

/// `integral |det J|` by the 2 x 2 x 2 Gauss rule (exact for a valid cell; what
/// [`super::volume`] computes), from [`gauss_dets`].
pub fn quadrature_volume(x: &[Vec3]) -> f64 {
    gauss_dets(x).iter().map(|d| 0.125 * d.abs()).sum()
}

#[inline(always)]
fn f(u: f64, node: f64) -> f64 {
    if node == 0.0 {
        1.0 - u
    } else {
        u
    }
}

#[inline(always)]
fn df(node: f64) -> f64 {
    if node == 0.0 {
        -1.0
    } else {
        1.0
    }
}

impl Shape for Hexahedron {
    const TYPE: CellType = CellType::Hexahedron;
    const NODES: usize = 8;
    const REFERENCE_VOLUME: f64 = 1.0;

    #[inline]
    fn weights(xi: Vec3, n: &mut [f64]) {
        for (i, c) in NODES.iter().enumerate() {
            n[i] = f(xi[0], c[0]) * f(xi[1], c[1]) * f(xi[2], c[2]);
        }
    }

    #[inline]
    fn derivatives(xi: Vec3, d: &mut [Vec3]) {
        for (i, c) in NODES.iter().enumerate() {
            let (fr, fs, ft) = (f(xi[0], c[0]), f(xi[1], c[1]), f(xi[2], c[2]));
            d[i] = [df(c[0]) * fs * ft, fr * df(c[1]) * ft, fr * fs * df(c[2])];
        }
    }

    #[inline]
    fn sample_reference(u: [f64; 3]) -> Vec3 {
        u
    }

    fn centroid() -> Vec3 {
        [0.5; 3]
    }

    fn contains(xi: Vec3, tol: f64) -> bool {
        xi.iter().all(|&v| v >= -tol && v <= 1.0 + tol)
    }

    fn quadrature() -> &'static [(Vec3, f64)] {
        &QUAD
    }

    /// Bernstein bound: the trilinear map's control points are its nodes, so the Bernstein
    /// coefficients of `det J` (degree (2, 2, 2)), computed exactly by the product rule, bound
    /// `|det J|`. Exact for parallelepipeds (det J constant); tighter than Hadamard's
    /// inequality on the product of the longest edges for sheared cells.
    fn det_j_bound(x: &[Vec3]) -> f64 {
        let (lo, hi) = Self::det_j_range(x).expect("computed for this type");
        lo.abs().max(hi.abs()) * (1.0 + 1e-12)
    }

    fn det_j_range(x: &[Vec3]) -> Option<(f64, f64)> {
        let c = det_j_coefficients(x);
        Some(c.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v))))
    }
}

/// Node (i, j, k) of the unit cube is VTK node `NODE_OF[i + 2 j + 4 k]`.
const NODE_OF: [usize; 8] = [0, 1, 3, 2, 4, 5, 7, 6];

/// The 27 Bernstein coefficients of `det J` (degree (2, 2, 2)) of the trilinear map with control
/// points `x`, index `I + 3 J + 9 K`: the product rule of `bernstein.rs` written out for this
/// one case (the cell tables compute it for every hexahedron; the general form allocates and
/// goes through closures). With `P_ijk` the node at corner (i, j, k), the derivatives are the
/// bilinear forms of the edge vectors `R_jk = P_1jk - P_0jk`, `S_ik = P_i1k - P_i0k`,
/// `T_ij = P_ij1 - P_ij0`, and
///
/// ```text
/// b_IJK = w_I w_J w_K  sum over i + i' = I, j + j' = J, k + k' = K of  R_jk . (S_ik' x T_i'j')
/// ```
///
/// with `w_0 = w_2 = 1, w_1 = 1/2` (the factor `C(1, a) C(1, b) / C(2, a + b)` of a product of
/// two linear Bernstein polynomials). Tested against the general form.
pub(crate) fn det_j_coefficients(x: &[Vec3]) -> [f64; 27] {
    use crate::geometry::{cross, dot, sub};
    let p = |i: usize, j: usize, k: usize| x[NODE_OF[i + 2 * j + 4 * k]];
    let mut r = [[[0.0; 3]; 2]; 2];
    let mut s = [[[0.0; 3]; 2]; 2];
    let mut t = [[[0.0; 3]; 2]; 2];
    for a in 0..2 {
        for b in 0..2 {
            r[a][b] = sub(p(1, a, b), p(0, a, b)); // R_jk: [j][k]
            s[a][b] = sub(p(a, 1, b), p(a, 0, b)); // S_ik: [i][k]
            t[a][b] = sub(p(a, b, 1), p(a, b, 0)); // T_ij: [i][j]
        }
    }
    const W: [f64; 3] = [1.0, 0.5, 1.0];
    let mut c = [0.0; 27];
    for i in 0..2 {
        for i2 in 0..2 {
            for j in 0..2 {
                for j2 in 0..2 {
                    let st = [cross(s[i][0], t[i2][j2]), cross(s[i][1], t[i2][j2])];
                    for k in 0..2 {
                        for k2 in 0..2 {
                            // R_jk . (S_ik2 x T_i2j2)
                            c[(i + i2) + 3 * (j + j2) + 9 * (k + k2)] += dot(r[j][k], st[k2]);
                        }
                    }
                }
            }
        }
    }
    for kk in 0..3 {
        for jj in 0..3 {
            for ii in 0..3 {
                c[ii + 3 * jj + 9 * kk] *= W[ii] * W[jj] * W[kk];
            }
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The written-out coefficients are the general product rule's (bernstein.rs), for
    /// random, sheared and inverted hexahedra.
    #[test]
    fn det_j_coefficients_are_the_general_forms() {
        let mut rng = Stream::new(31, 0, 0);
        for case in 0..300 {
            let mut x = frustum();
            for p in x.iter_mut() {
                for v in p.iter_mut() {
                    *v += (rng.uniform() - 0.5) * if case % 3 == 0 { 1.5 } else { 0.4 };
                }
            }
            let map = crate::cell::bernstein::Tensor::from_fn([1, 1, 1], |g| x[NODE_OF[g[0] + 2 * g[1] + 4 * g[2]]]);
            let general = crate::cell::bernstein::det_j(&map);
            let fast = det_j_coefficients(&x);
            let scale = general.max_abs().max(1e-300);
            for (n, &v) in fast.iter().enumerate() {
                let g = general.coefficient([n % 3, (n / 3) % 3, n / 9]);
                assert!((v - g).abs() <= 1e-13 * scale, "case {case}, coefficient {n}: {v} vs {g}");
            }
        }
    }
    use crate::cell::{det_j, test_support::*, volume};
    use crate::random::Stream;

    /// A frustum of a square pyramid: bottom side 1 at z = 0, top side 2 at z = 1, twisted nodes.
    fn frustum() -> Vec<Vec3> {
        vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
            [-0.5, -0.5, 1.0],
            [1.5, -0.5, 1.0],
            [1.5, 1.5, 1.0],
            [-0.5, 1.5, 1.0],
        ]
    }

    fn distorted() -> Vec<Vec3> {
        let mut x = frustum();
        x[6] = [1.9, 1.2, 1.4];
        x[1] = [1.2, 0.2, -0.1];
        x
    }

    #[test]
    fn partition_of_unity() {
        check_partition_of_unity::<Hexahedron>();
        check_reference_sampling_domain::<Hexahedron>();
    }

    #[test]
    fn reproduces_linear_fields() {
        check_linear_reproduction::<Hexahedron>(&distorted());
    }

    #[test]
    fn reproduces_trilinear_fields_at_nodes_and_inside() {
        // S = 1 + r + 2 s t + 3 r s t in local coordinates is in the span of the shape functions.
        let f = |xi: Vec3| 1.0 + xi[0] + 2.0 * xi[1] * xi[2] + 3.0 * xi[0] * xi[1] * xi[2];
        let s: Vec<f64> = NODES.iter().map(|&c| f(c)).collect();
        let mut rng = Stream::new(9, 0, 0);
        for _ in 0..100 {
            let xi = [rng.uniform(), rng.uniform(), rng.uniform()];
            assert!((crate::cell::interpolate::<Hexahedron>(&s, xi) - f(xi)).abs() < 1e-13);
        }
    }

    #[test]
    fn gradients_match_finite_differences() {
        let x = distorted();
        let s: Vec<f64> = x.iter().map(|p| (p[0] * 2.0).cos() + p[1] * p[2] * p[2]).collect();
        check_gradients::<Hexahedron>(&x, &s);
    }

    #[test]
    fn frustum_volume_is_analytic() {
        // V = h/3 (A1 + A2 + sqrt(A1 A2)) = (1 + 4 + 2) / 3
        assert!((volume::<Hexahedron>(&frustum()) - 7.0 / 3.0).abs() < 1e-13);
    }

    #[test]
    fn det_j_bound_holds() {
        let x = distorted();
        let bound = Hexahedron::det_j_bound(&x);
        let mut rng = Stream::new(5, 0, 0);
        for _ in 0..5000 {
            let xi = [rng.uniform(), rng.uniform(), rng.uniform()];
            assert!(det_j::<Hexahedron>(&x, xi).abs() <= bound);
        }
        let cube: Vec<Vec3> = NODES.iter().map(|c| [2.0 * c[0], 3.0 * c[1], 0.5 * c[2]]).collect();
        assert!((Hexahedron::det_j_bound(&cube) - 3.0).abs() < 1e-11);
    }

    /// The Gauss determinants from the bilinear rows equal det J at the rule's points, and
    /// their volume the generic quadrature of |det J|, on warped and folded cells.
    #[test]
    fn gauss_determinants_match_the_generic_rule() {
        let mut rng = crate::random::Stream::new(5, 5, 5);
        for trial in 0..500 {
            let warp = [0.1, 0.6, 1.5][trial % 3];
            let x: Vec<Vec3> = NODES.iter().map(|c| [0, 1, 2].map(|k| 2.0 * c[k] + warp * (rng.uniform() - 0.5))).collect();
            let scale = 8.0; // |det J| of the undisturbed cell of side 2
            for (d, &(xi, _)) in gauss_dets(&x).iter().zip(QUAD.iter()) {
                let generic = crate::cell::det_j::<Hexahedron>(&x, xi);
                assert!((d - generic).abs() <= 1e-13 * scale, "trial {trial} at {xi:?}: {d} vs {generic}");
            }
            let (fast, generic) = (quadrature_volume(&x), crate::cell::volume::<Hexahedron>(&x));
            assert!((fast - generic).abs() <= 1e-13 * generic.max(1e-300), "trial {trial}: {fast} vs {generic}");
        }
    }
}
