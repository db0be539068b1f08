//! Quadratic (20-node serendipity) hexahedron (VTK_QUADRATIC_HEXAHEDRON = 25).
//!
//! Reference domain: the unit cube `[0, 1]^3` (volume 1), as vtkQuadraticHexahedron. Nodes (VTK
//! order): the 8 corners of the trilinear hexahedron, 0 = (0,0,0), 1 = (1,0,0), 2 = (1,1,0),
//! 3 = (0,1,0), 4 = (0,0,1), 5 = (1,0,1), 6 = (1,1,1), 7 = (0,1,1), then the 12 edge midpoints
//! 8 = (0,1), 9 = (1,2), 10 = (2,3), 11 = (3,0), 12 = (4,5), 13 = (5,6), 14 = (6,7), 15 = (7,4),
//! 16 = (0,4), 17 = (1,5), 18 = (2,6), 19 = (3,7) (pairs of corners).
//!
//! Shape functions, in `u = 2 xi - 1 in [-1, 1]^3` with node coordinates `u_i in {-1, 0, 1}^3`:
//! corners `N = 1/8 (1 + u_0 u_i0)(1 + u_1 u_i1)(1 + u_2 u_i2)(u . u_i - 2)`; an edge node with
//! `u_ia = 0` has `N = 1/4 (1 - u_a^2)` times `(1 + u_b u_ib)` for the other two axes `b`.
//! They span the serendipity space: the 20 monomials `r^a s^b t^c` with every exponent at most 2
//! and at most one exponent equal to 2 (all quadratics, `rst`, the six cubics `r^2 s, r^2 t,
//! s^2 r, s^2 t, t^2 r, t^2 s` and `r^2 st, r s^2 t, r s t^2`). Derivatives:
//! `d[i] = [dN_i/dr, dN_i/ds, dN_i/dt] = 2 dN_i/du`.
//!
//! Each exponent is at most 2, so `X` is a triquadratic and its Bernstein form of degree
//! (2, 2, 2) follows from its values on the grid `{0, 1/2, 1}^3` (the nodes plus the face and
//! cell centres, evaluated with the shape functions). `det J = X_r . (X_s x X_t)` then has
//! degree at most 5 in each variable: the 3x3x3 Gauss rule (exact to degree 5 per variable) is
//! exact for it.
//!
//! Scalar bounds: the interpolant is a triquadratic too; the 27 coefficients of its Bernstein
//! form bound it (the basis is non-negative with unit sum), overshoot included.

use super::bernstein::{self, Tensor};
use super::{CellType, Shape};
use crate::geometry::Vec3;

pub struct QuadraticHexahedron;

/// Corner pairs of the edge nodes 8..19.
pub const EDGES: [(usize, usize); 12] =
    [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)];

/// Local coordinates of the nodes.
pub const NODES: [[f64; 3]; 20] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [1.0, 1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, 1.0],
    [1.0, 0.0, 1.0],
    [1.0, 1.0, 1.0],
    [0.0, 1.0, 1.0],
    [0.5, 0.0, 0.0],
    [1.0, 0.5, 0.0],
    [0.5, 1.0, 0.0],
    [0.0, 0.5, 0.0],
    [0.5, 0.0, 1.0],
    [1.0, 0.5, 1.0],
    [0.5, 1.0, 1.0],
    [0.0, 0.5, 1.0],
    [0.0, 0.0, 0.5],
    [1.0, 0.0, 0.5],
    [1.0, 1.0, 0.5],
    [0.0, 1.0, 0.5],
];

/// Node coordinates in `[-1, 1]^3`.
pub(crate) const U: [[f64; 3]; 20] = {
    let mut u = [[0.0; 3]; 20];
    let mut i = 0;
    while i < 20 {
        let mut a = 0;
        while a < 3 {
            u[i][a] = 2.0 * NODES[i][a] - 1.0;
            a += 1;
        }
        i += 1;
    }
    u
};

const GL: f64 = 0.5 - 0.387_298_334_620_741_7; // 0.5 -+ 0.5 sqrt(3/5)
const GH: f64 = 0.5 + 0.387_298_334_620_741_7;
const GP: [f64; 3] = [GL, 0.5, GH];
const GW: [f64; 3] = [5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0];
const QUAD: [(Vec3, f64); 27] = {
    let mut q = [([0.0; 3], 0.0); 27];
    let mut n = 0;
    while n < 27 {
        let (i, j, k) = (n % 3, (n / 3) % 3, n / 9);
        q[n] = ([GP[i], GP[j], GP[k]], GW[i] * GW[j] * GW[k]);
        n += 1;
    }
    q
};

/// The node at each point `g / 2` of the grid `{0, 1/2, 1}^3` (index `g0 + 3 g1 + 9 g2`), if any:
/// the 20 nodes; the 6 face centres and the cell centre have none.
const GRID_NODES: [Option<usize>; 27] = {
    let mut g = [None; 27];
    let mut i = 0;
    while i < 20 {
        let c = NODES[i];
        g[(2.0 * c[0]) as usize + 3 * (2.0 * c[1]) as usize + 9 * (2.0 * c[2]) as usize] = Some(i);
        i += 1;
    }
    g
};

impl QuadraticHexahedron {
    /// The Bernstein form of degree (2, 2, 2) of the interpolant with nodal values `node(i)`;
    /// `eval(xi)` interpolates them at the face and cell centres.
    fn bernstein<T: bernstein::Coef>(node: impl Fn(usize) -> T, eval: impl Fn(Vec3) -> T) -> Tensor<T> {
        Tensor::quadratic_from_grid(|g| match GRID_NODES[g[0] + 3 * g[1] + 9 * g[2]] {
            Some(i) => node(i),
            None => eval([g[0] as f64 * 0.5, g[1] as f64 * 0.5, g[2] as f64 * 0.5]),
        })
    }
}

impl Shape for QuadraticHexahedron {
    const TYPE: CellType = CellType::QuadraticHexahedron;
    const NODES: usize = 20;
    const REFERENCE_VOLUME: f64 = 1.0;

    #[inline]
    fn weights(xi: Vec3, n: &mut [f64]) {
        let u = [2.0 * xi[0] - 1.0, 2.0 * xi[1] - 1.0, 2.0 * xi[2] - 1.0];
        for (i, c) in U.iter().enumerate() {
            n[i] = if i < 8 {
                0.125
                    * (1.0 + u[0] * c[0])
                    * (1.0 + u[1] * c[1])
                    * (1.0 + u[2] * c[2])
                    * (u[0] * c[0] + u[1] * c[1] + u[2] * c[2] - 2.0)
            } else {
                let mut v = 0.25;
                for a in 0..3 {
                    v *= if c[a] == 0.0 { 1.0 - u[a] * u[a] } else { 1.0 + u[a] * c[a] };
                }
                v
            };
        }
    }

    #[inline]
    fn derivatives(xi: Vec3, d: &mut [Vec3]) {
        let u = [2.0 * xi[0] - 1.0, 2.0 * xi[1] - 1.0, 2.0 * xi[2] - 1.0];
        for (i, c) in U.iter().enumerate() {
            if i < 8 {
                let f = [1.0 + u[0] * c[0], 1.0 + u[1] * c[1], 1.0 + u[2] * c[2]];
                let g = u[0] * c[0] + u[1] * c[1] + u[2] * c[2] - 2.0;
                // d/du_a [f0 f1 f2 g] / 8 = c_a (f_b f_c) (g + f_a) / 8; times 2 for d/dxi_a.
                d[i] = [
                    0.25 * c[0] * f[1] * f[2] * (g + f[0]),
                    0.25 * c[1] * f[0] * f[2] * (g + f[1]),
                    0.25 * c[2] * f[0] * f[1] * (g + f[2]),
                ];
            } else {
                let mut f = [0.0; 3];
                let mut df = [0.0; 3];
                for a in 0..3 {
                    if c[a] == 0.0 {
                        f[a] = 1.0 - u[a] * u[a];
                        df[a] = -2.0 * u[a];
                    } else {
                        f[a] = 1.0 + u[a] * c[a];
                        df[a] = c[a];
                    }
                }
                // 1/4 times 2 for d/dxi.
                d[i] = [0.5 * df[0] * f[1] * f[2], 0.5 * f[0] * df[1] * f[2], 0.5 * f[0] * f[1] * df[2]];
            }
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

    /// Bernstein bound: the exact Bernstein coefficients (degree (5, 5, 5)) of
    /// `det J = X_r . (X_s x X_t)`, from the (2, 2, 2) control points of `X` by the derivative and
    /// product rules of [`bernstein`], bound `|det J|`. Exact for parallelepipeds with the edge
    /// nodes at the edge midpoints (`det J` constant).
    fn det_j_bound(x: &[Vec3]) -> f64 {
        bernstein::det_j_bound(&Self::bernstein(|i| x[i], |xi| super::world_from_local::<Self>(x, xi)))
    }

    fn det_j_range(x: &[Vec3]) -> Option<(f64, f64)> {
        Some(bernstein::det_j(&Self::bernstein(|i| x[i], |xi| super::world_from_local::<Self>(x, xi))).range())
    }

    fn scalar_bounds(s: &[f64]) -> (f64, f64) {
        Self::bernstein(|i| s[i], |xi| super::interpolate::<Self>(s, xi)).range()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cell::{det_j, interpolate, test_support::*, volume};
    use crate::geometry::{add, cross, dot, scale, sub};
    use crate::random::Stream;

    /// A parallelepiped with straight edges (edge nodes at the midpoints).
    fn parallelepiped() -> Vec<Vec3> {
        let (o, a, b, c) = ([0.2, -0.1, 0.3], [2.0, 0.3, 0.1], [0.4, 1.5, -0.2], [0.3, 0.2, 1.2]);
        let mut x: Vec<Vec3> =
            NODES[..8].iter().map(|n| add(o, add(add(scale(a, n[0]), scale(b, n[1])), scale(c, n[2])))).collect();
        for &(p, q) in &EDGES {
            x.push(scale(add(x[p], x[q]), 0.5));
        }
        x
    }

    fn curved() -> Vec<Vec3> {
        let mut x = parallelepiped();
        x[8] = add(x[8], [0.3, -0.2, 0.1]);
        x[13] = add(x[13], [0.2, 0.1, 0.25]);
        x[18] = add(x[18], [-0.1, 0.2, 0.1]);
        x[6] = add(x[6], [0.2, 0.1, -0.1]);
        x
    }

    #[test]
    fn partition_of_unity_and_kronecker_property() {
        check_partition_of_unity::<QuadraticHexahedron>();
        check_reference_sampling_domain::<QuadraticHexahedron>();
        for (j, &c) in NODES.iter().enumerate() {
            let mut n = [0.0; 20];
            QuadraticHexahedron::weights(c, &mut n);
            for (i, &v) in n.iter().enumerate() {
                assert_eq!(v, if i == j { 1.0 } else { 0.0 }, "N_{i} at node {j}");
            }
        }
    }

    #[test]
    fn reproduces_linear_world_fields_on_a_curved_cell() {
        check_linear_reproduction::<QuadraticHexahedron>(&curved());
    }

    #[test]
    fn reproduces_its_local_polynomial_space() {
        // All quadratics, plus cubic and quartic members of the serendipity space.
        let f = |xi: Vec3| {
            let [r, s, t] = xi;
            0.3 - r + 2.0 * s + 0.5 * t + 1.5 * r * r - 0.7 * s * s + 0.2 * t * t + r * s - 2.0 * s * t
                + 0.9 * r * t
                + 0.8 * r * s * t
                - 0.6 * r * r * s
                + 0.4 * t * t * s
                + 0.3 * r * s * t * t
        };
        check_local_reproduction::<QuadraticHexahedron>(&NODES, f);
    }

    #[test]
    fn gradients_match_finite_differences() {
        let x = curved();
        let s: Vec<f64> = x.iter().map(|p| (p[0] * 2.0).cos() + p[1] * p[2] * p[2]).collect();
        check_gradients::<QuadraticHexahedron>(&x, &s);
    }

    #[test]
    fn parallelepiped_volume_and_bound_are_exact() {
        let x = parallelepiped();
        let v = dot(sub(x[1], x[0]), cross(sub(x[3], x[0]), sub(x[4], x[0])));
        assert!((volume::<QuadraticHexahedron>(&x) - v).abs() < 1e-13 * v);
        assert!((QuadraticHexahedron::det_j_bound(&x) - v).abs() < 1e-11 * v);
        assert!((det_j::<QuadraticHexahedron>(&x, [0.2, 0.7, 0.4]) - v).abs() < 1e-13 * v);
    }

    /// One edge node moved by `d`: as for the quadratic tetrahedron, `det J` gains a rank-one
    /// term whose integral is `1/3 sum_F A_F d . n_F` over the two faces holding the edge (the
    /// edge function averages 1/3 over each of them and vanishes on the other faces).
    #[test]
    fn one_curved_edge_adds_a_third_of_the_flux_of_its_displacement() {
        let mut x = parallelepiped();
        let v0 = dot(sub(x[1], x[0]), cross(sub(x[3], x[0]), sub(x[4], x[0])));
        let d = [0.1, -0.3, 0.2];
        x[8] = add(x[8], d); // edge (0, 1): faces s = 0 (0, 1, 5, 4) and t = 0 (0, 1, 2, 3)
        let (a, b, c) = (sub(x[1], x[0]), sub(x[3], x[0]), sub(x[4], x[0]));
        // Outward area vectors: face s = 0 is -(c x a) ... oriented by the right-handed frame.
        let face_s0 = scale(cross(c, a), -1.0);
        let face_t0 = scale(cross(a, b), -1.0);
        let want = v0 + (dot(d, face_s0) + dot(d, face_t0)) / 3.0;
        let got = volume::<QuadraticHexahedron>(&x);
        assert!((got - want).abs() < 1e-13, "{got} vs {want}");
    }

    #[test]
    fn bernstein_form_reproduces_the_interpolant() {
        let x = curved();
        let s: Vec<f64> = x.iter().map(|p| p[0] * p[1] - p[2]).collect();
        let t = QuadraticHexahedron::bernstein(|i| s[i], |xi| interpolate::<QuadraticHexahedron>(&s, xi));
        let mut rng = Stream::new(4, 0, 0);
        for _ in 0..200 {
            let xi = [rng.uniform(), rng.uniform(), rng.uniform()];
            assert!((t.eval(xi) - interpolate::<QuadraticHexahedron>(&s, xi)).abs() < 1e-13);
        }
    }
}
