//! Linear wedge, or triangular prism (VTK_WEDGE = 13).
//!
//! Reference domain: the triangle `r, s >= 0, r + s <= 1` times `t in [0, 1]` (volume 1/2).
//! Nodes (VTK order): the triangle 0 = (0,0,0), 1 = (0,1,0), 2 = (1,0,0) and the triangle
//! 3 = (0,0,1), 4 = (0,1,1), 5 = (1,0,1). This is VTK's documented orientation, the one solver
//! files, meshio, AVS UCD and KVS use: "(0,1,2) ... forms a triangle whose normal points
//! outward (away from the triangular face (3,4,5))" by the right-hand rule. (vtkWedge's own
//! parametric coordinates swap nodes 1 and 2, which makes every such wedge's det J negative;
//! VTK takes absolute values.) So a wedge as files write it has `det J > 0`, and one listed the
//! other way round is reported as inverted.
//!
//! Shape functions: `N_i = L_i(r, s) f_i(t)` with the triangle's barycentrics
//! `L = (1 - r - s, s, r)` for the node pairs (0, 3), (1, 4), (2, 5) and `f = 1 - t` on the bottom,
//! `f = t` on the top. They are non-negative and sum to one, so the interpolated scalar stays in
//! the nodal range. Derivatives: `d[i] = [dN_i/dr, dN_i/ds, dN_i/dt]`.
//!
//! With `a_k = X_k - X_0`, `b_k = X_(k+3) - X_3` (k = 1, 2) and `d_i = X_(i+3) - X_i`:
//! `X_r = (1 - t) a_2 + t b_2`, `X_s = (1 - t) a_1 + t b_1`, `X_t = sum_i L_i d_i`, so `det J` has
//! degree 1 in `(r, s)` and 2 in `t`. Quadrature: the 3-point rule of degree 2 on the triangle
//! (points (1/6, 1/6), (2/3, 1/6), (1/6, 2/3)) times the 2-point Gauss rule in `t` (degree 3):
//! 6 points, exact for `det J`.

use super::{CellType, Shape};
use crate::geometry::{cross, dot, sub, Vec3};

pub struct Wedge;

/// Local coordinates of the nodes.
pub const NODES: [[f64; 3]; 6] =
    [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 1.0], [1.0, 0.0, 1.0]];

const T1: f64 = 1.0 / 6.0;
const T2: f64 = 2.0 / 3.0;
const G0: f64 = 0.5 - 0.288_675_134_594_812_9; // 0.5 -+ 0.5 / sqrt(3)
const G1: f64 = 0.5 + 0.288_675_134_594_812_9;
const W: f64 = 1.0 / 12.0; // (1/6 triangle weight) x (1/2 Gauss weight)
const QUAD: [(Vec3, f64); 6] =
    [([T1, T1, G0], W), ([T2, T1, G0], W), ([T1, T2, G0], W), ([T1, T1, G1], W), ([T2, T1, G1], W), ([T1, T2, G1], W)];

impl Shape for Wedge {
    const TYPE: CellType = CellType::Wedge;
    const NODES: usize = 6;
    const REFERENCE_VOLUME: f64 = 0.5;

    #[inline]
    fn weights(xi: Vec3, n: &mut [f64]) {
        let l = [1.0 - xi[0] - xi[1], xi[1], xi[0]];
        let (b, t) = (1.0 - xi[2], xi[2]);
        for i in 0..3 {
            n[i] = l[i] * b;
            n[i + 3] = l[i] * t;
        }
    }

    #[inline]
    fn derivatives(xi: Vec3, d: &mut [Vec3]) {
        let l = [1.0 - xi[0] - xi[1], xi[1], xi[0]];
        // dL_i / d(r, s)
        const DL: [[f64; 2]; 3] = [[-1.0, -1.0], [0.0, 1.0], [1.0, 0.0]];
        let (b, t) = (1.0 - xi[2], xi[2]);
        for i in 0..3 {
            d[i] = [DL[i][0] * b, DL[i][1] * b, -l[i]];
            d[i + 3] = [DL[i][0] * t, DL[i][1] * t, l[i]];
        }
    }

    /// Uniform on the triangle by folding the unit square along `r + s = 1`; `t` uniform.
    #[inline]
    fn sample_reference(u: [f64; 3]) -> Vec3 {
        let (r, s) = if u[0] + u[1] > 1.0 { (1.0 - u[0], 1.0 - u[1]) } else { (u[0], u[1]) };
        [r, s, u[2]]
    }

    fn centroid() -> Vec3 {
        [1.0 / 3.0, 1.0 / 3.0, 0.5]
    }

    fn contains(xi: Vec3, tol: f64) -> bool {
        xi[0] >= -tol && xi[1] >= -tol && xi[0] + xi[1] <= 1.0 + tol && xi[2] >= -tol && xi[2] <= 1.0 + tol
    }

    fn quadrature() -> &'static [(Vec3, f64)] {
        &QUAD
    }

    /// Bernstein bound. `X_r x X_s` is a quadratic in `t` with Bernstein coefficients
    /// `c_0 = a_1 x a_2`, `c_1 = (a_1 x b_2 + b_1 x a_2) / 2`, `c_2 = b_1 x b_2`, and `X_t` is linear on
    /// the triangle with values `d_i` at its corners, so
    /// `det J = X_t . (X_r x X_s) = sum_(i,k) L_i(r, s) B^2_k(t) (d_i . c_k)`.
    /// The products `L_i B^2_k` are non-negative and sum to one over the prism, hence
    /// `|det J| <= max_(i,k) |d_i . c_k|` (nine numbers). Exact when the top triangle is a
    /// translate of the bottom one (then all nine are `det J`).
    fn det_j_bound(x: &[Vec3]) -> f64 {
        let (a1, a2) = (sub(x[1], x[0]), sub(x[2], x[0]));
        let (b1, b2) = (sub(x[4], x[3]), sub(x[5], x[3]));
        let c1 = cross(a1, b2);
        let c2 = cross(b1, a2);
        let c = [cross(a1, a2), [0.5 * (c1[0] + c2[0]), 0.5 * (c1[1] + c2[1]), 0.5 * (c1[2] + c2[2])], cross(b1, b2)];
        let mut m: f64 = 0.0;
        for i in 0..3 {
            let di = sub(x[i + 3], x[i]);
            for ck in &c {
                m = m.max(dot(di, *ck).abs());
            }
        }
        m * (1.0 + 1e-12)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cell::{interpolate, test_support::*, volume};
    use crate::random::Stream;

    /// Bottom triangle in z = 0, top a sheared (translated), raised copy: V = area x height.
    fn sheared() -> Vec<Vec3> {
        let bottom = [[0.1, -0.2, 0.0], [2.0, 0.1, 0.0], [0.4, 1.7, 0.0]];
        let shift = [0.6, -0.3, 1.5];
        let mut x = bottom.to_vec();
        x.extend(bottom.iter().map(|p| crate::geometry::add(*p, shift)));
        x
    }

    fn distorted() -> Vec<Vec3> {
        let mut x = sheared();
        x[4] = [2.9, 0.0, 1.2];
        x[5] = [0.8, 1.2, 2.0];
        x[1] = [2.1, 0.3, 0.2];
        x
    }

    fn triangle_area(a: Vec3, b: Vec3, c: Vec3) -> f64 {
        0.5 * crate::geometry::norm(cross(sub(b, a), sub(c, a)))
    }

    #[test]
    fn partition_of_unity() {
        check_partition_of_unity::<Wedge>();
        check_reference_sampling_domain::<Wedge>();
    }

    #[test]
    fn reproduces_linear_fields() {
        check_linear_reproduction::<Wedge>(&distorted());
    }

    #[test]
    fn reproduces_its_local_polynomial_space() {
        // Span of the shape functions: 1, r, s, t, r t, s t.
        let f = |xi: Vec3| 0.3 - xi[0] + 2.0 * xi[1] + 0.5 * xi[2] + 1.5 * xi[0] * xi[2] - 0.7 * xi[1] * xi[2];
        check_local_reproduction::<Wedge>(&NODES, f);
    }

    #[test]
    fn gradients_match_finite_differences() {
        let x = distorted();
        let s: Vec<f64> = x.iter().map(|p| (p[0] * 2.0).cos() + p[1] * p[2] * p[2]).collect();
        check_gradients::<Wedge>(&x, &s);
    }

    #[test]
    fn volumes_are_analytic() {
        let x = sheared();
        let v = triangle_area(x[0], x[1], x[2]) * 1.5;
        assert!((volume::<Wedge>(&x) - v).abs() < 1e-13 * v);
        // A frustum of a triangular pyramid: the top is the bottom scaled by 1/2 about a point
        // and raised by h; V = h/3 (A1 + A2 + sqrt(A1 A2)).
        let bottom = [[0.0, 0.0, 0.0], [2.0, 0.2, 0.0], [0.3, 1.6, 0.0]];
        let centre = [0.9, 0.5, 0.0];
        let h = 1.3;
        let mut x = bottom.to_vec();
        x.extend(
            bottom.iter().map(|p| [centre[0] + 0.5 * (p[0] - centre[0]), centre[1] + 0.5 * (p[1] - centre[1]), h]),
        );
        let a1 = triangle_area(x[0], x[1], x[2]);
        let a2 = triangle_area(x[3], x[4], x[5]);
        let v = h / 3.0 * (a1 + a2 + (a1 * a2).sqrt());
        assert!((volume::<Wedge>(&x) - v).abs() < 1e-13 * v);
    }

    #[test]
    fn reference_nodes_have_unit_jacobian() {
        let x: Vec<Vec3> = NODES.to_vec();
        let mut rng = Stream::new(3, 0, 0);
        for _ in 0..50 {
            let xi = Wedge::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
            assert!((crate::cell::det_j::<Wedge>(&x, xi) - 1.0).abs() < 1e-14);
            let s: Vec<f64> = NODES.iter().map(|c| c[0] + 2.0 * c[2]).collect();
            assert!((interpolate::<Wedge>(&s, xi) - (xi[0] + 2.0 * xi[2])).abs() < 1e-14);
        }
        assert!((Wedge::det_j_bound(&x) - 1.0).abs() < 1e-11);
    }
}
