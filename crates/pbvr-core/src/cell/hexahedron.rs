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
        // Node (i, j, k) of the unit cube is VTK node NODE_OF[i + 2 j + 4 k].
        const NODE_OF: [usize; 8] = [0, 1, 3, 2, 4, 5, 7, 6];
        let map = super::bernstein::Tensor::from_fn([1, 1, 1], |g| x[NODE_OF[g[0] + 2 * g[1] + 4 * g[2]]]);
        Some(super::bernstein::det_j(&map).range())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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
}
