//! Linear pyramid (VTK_PYRAMID = 14), as a collapsed hexahedron.
//!
//! Reference domain: the unit cube `[0, 1]^3` (volume 1), mapped with its top face collapsed
//! onto the apex; this is vtkPyramid's parametrisation. Nodes (VTK order): the base
//! quadrilateral 0 = (0,0,0), 1 = (1,0,0), 2 = (1,1,0), 3 = (0,1,0), wound so that its normal
//! (right-hand rule) points to the apex, and the apex 4, which is the whole face `t = 1`
//! (VTK lists it at (0,0,1)).
//!
//! Shape functions: `N_0 = (1-r)(1-s)(1-t)`, `N_1 = r(1-s)(1-t)`, `N_2 = r s (1-t)`,
//! `N_3 = (1-r) s (1-t)`, `N_4 = t`, i.e. `X = (1 - t) B(r, s) + t X_4` with `B` the bilinear base.
//! They are non-negative and sum to one (the scalar stays in the nodal range), and they
//! reproduce linear world fields exactly. Derivatives: `d[i] = [dN_i/dr, dN_i/ds, dN_i/dt]`.
//!
//! The map is well defined everywhere in the cube, but `det J = (1 - t)^2 g(r, s)` with
//! `g = B_r . (B_s x (X_4 - B))` vanishes on the face `t = 1` (integrable, and met with
//! probability zero by samples in the open cube). World-space uniformity is therefore not
//! uniformity in the cube: the exact sampler weights by `|det J|` (for a right pyramid it keeps
//! a third of its candidates on average), while local-uniform samplers crowd the apex.
//! `g` has degree 2 in `r` and in `s`, so `det J` has degree (2, 2, 2): the 2x2x2 Gauss rule is
//! exact.
//!
//! `centroid()` is `(1/2, 1/2, 1/4)`, the centre of gravity of the cube under the weight
//! `(1 - t)^2` (the reference pyramid's own centre of gravity): it maps to the world centroid of
//! any pyramid with a parallelogram base, where the density of a centroid-count sampler is
//! meant to be read.

use super::{CellType, Shape};
use crate::geometry::{det3, sub, Vec3};

pub struct Pyramid;

/// Local coordinates of the nodes (the apex stands for the whole face `t = 1`).
pub const NODES: [[f64; 3]; 5] = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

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

impl Shape for Pyramid {
    const TYPE: CellType = CellType::Pyramid;
    const NODES: usize = 5;
    const REFERENCE_VOLUME: f64 = 1.0;

    #[inline]
    fn weights(xi: Vec3, n: &mut [f64]) {
        let [r, s, t] = xi;
        let (rm, sm, tm) = (1.0 - r, 1.0 - s, 1.0 - t);
        n[0] = rm * sm * tm;
        n[1] = r * sm * tm;
        n[2] = r * s * tm;
        n[3] = rm * s * tm;
        n[4] = t;
    }

    #[inline]
    fn derivatives(xi: Vec3, d: &mut [Vec3]) {
        let [r, s, t] = xi;
        let (rm, sm, tm) = (1.0 - r, 1.0 - s, 1.0 - t);
        d[0] = [-sm * tm, -rm * tm, -rm * sm];
        d[1] = [sm * tm, -r * tm, -r * sm];
        d[2] = [s * tm, r * tm, -r * s];
        d[3] = [-s * tm, rm * tm, -rm * s];
        d[4] = [0.0, 0.0, 1.0];
    }

    #[inline]
    fn sample_reference(u: [f64; 3]) -> Vec3 {
        u
    }

    fn centroid() -> Vec3 {
        [0.5, 0.5, 0.25]
    }

    fn contains(xi: Vec3, tol: f64) -> bool {
        xi.iter().all(|&v| v >= -tol && v <= 1.0 + tol)
    }

    fn quadrature() -> &'static [(Vec3, f64)] {
        &QUAD
    }

    /// Bernstein bound. `det J = (1 - t)^2 g(r, s)` with `g = det(B_r, B_s, X_4 - B)` (rows as
    /// in `J`), where `B_r = (1 - s) (X_1 - X_0) + s (X_2 - X_3)` is linear in `s`,
    /// `B_s = (1 - r) (X_3 - X_0) + r (X_2 - X_1)` linear in `r`, and `X_4 - B` bilinear with the
    /// corner values `X_4 - X_k`. By the product rule of Bernstein forms ([`super::bernstein`])
    /// `g` has the degree-(2, 2) coefficients
    /// `g_ij = 1 / (C(2, i) C(2, j)) sum det(B_r[j1], B_s[i2], (X_4 - B)[i3, j3])` over
    /// `i2 + i3 = i`, `j1 + j3 = j` (an average over the splits), and `0 <= (1 - t)^2 <= 1`, so
    /// `|det J| <= max |g_ij|` (nine numbers from sixteen determinants). Exact for a pyramid
    /// with a parallelogram base and its apex anywhere (then `g` is constant).
    fn det_j_bound(x: &[Vec3]) -> f64 {
        let br = [sub(x[1], x[0]), sub(x[2], x[3])]; // by s-index
        let bs = [sub(x[3], x[0]), sub(x[2], x[1])]; // by r-index
        let a = [[sub(x[4], x[0]), sub(x[4], x[3])], [sub(x[4], x[1]), sub(x[4], x[2])]]; // [r][s]
        let mut g = [[0.0; 3]; 3];
        for (j1, r_row) in br.iter().enumerate() {
            for (i2, s_row) in bs.iter().enumerate() {
                for (i3, a_r) in a.iter().enumerate() {
                    for (j3, t_row) in a_r.iter().enumerate() {
                        g[i2 + i3][j1 + j3] += det3(&[*r_row, *s_row, *t_row]);
                    }
                }
            }
        }
        const W: [f64; 3] = [1.0, 0.5, 1.0]; // 1 / C(2, i)
        let mut m: f64 = 0.0;
        for i in 0..3 {
            for j in 0..3 {
                m = m.max((g[i][j] * W[i] * W[j]).abs());
            }
        }
        m * (1.0 + 1e-12)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cell::{det_j, test_support::*, volume};
    use crate::geometry::{cross, norm, sub};
    use crate::random::Stream;

    /// A planar, non-parallelogram base in z = 0 and an apex off to the side at height 1.7.
    fn planar() -> Vec<Vec3> {
        vec![[0.0, 0.0, 0.0], [2.0, 0.1, 0.0], [1.6, 1.9, 0.0], [-0.2, 1.2, 0.0], [1.4, 0.3, 1.7]]
    }

    fn distorted() -> Vec<Vec3> {
        let mut x = planar();
        x[2] = [1.7, 1.8, 0.3];
        x
    }

    #[test]
    fn partition_of_unity() {
        check_partition_of_unity::<Pyramid>();
        check_reference_sampling_domain::<Pyramid>();
    }

    #[test]
    fn reproduces_linear_fields() {
        check_linear_reproduction::<Pyramid>(&distorted());
    }

    #[test]
    fn reproduces_its_local_polynomial_space() {
        // Span: (1 - t) (a + b r + c s + d r s) + e t.
        let f = |xi: Vec3| (1.0 - xi[2]) * (0.4 + xi[0] - 2.0 * xi[1] + 0.8 * xi[0] * xi[1]) + 1.3 * xi[2];
        check_local_reproduction::<Pyramid>(&NODES, f);
    }

    #[test]
    fn gradients_match_finite_differences() {
        let x = distorted();
        let s: Vec<f64> = x.iter().map(|p| (p[0] * 2.0).cos() + p[1] * p[2] * p[2]).collect();
        check_gradients::<Pyramid>(&x, &s);
    }

    #[test]
    fn volume_is_base_area_times_height_over_three() {
        let x = planar();
        let area = 0.5 * norm(cross(sub(x[2], x[0]), sub(x[3], x[1])));
        let v = area * 1.7 / 3.0;
        assert!((volume::<Pyramid>(&x) - v).abs() < 1e-13 * v);
    }

    /// The direct formula equals the general tensor-product computation of the Bernstein
    /// coefficients of det J (degree (2, 2, 2), control points the base nodes and the apex).
    #[test]
    fn bound_matches_the_tensor_product_bernstein_form() {
        let mut rng = Stream::new(12, 0, 0);
        for _ in 0..50 {
            let x: Vec<Vec3> = (0..5).map(|_| [rng.uniform(), rng.uniform(), 2.0 * rng.uniform() - 0.5]).collect();
            let map = crate::cell::bernstein::Tensor::from_fn([1, 1, 1], |i| {
                if i[2] == 1 {
                    x[4]
                } else {
                    x[[[0, 3], [1, 2]][i[0]][i[1]]]
                }
            });
            let (a, b) = (Pyramid::det_j_bound(&x), crate::cell::bernstein::det_j_bound(&map));
            assert!((a - b).abs() <= 1e-12 * b, "{a} vs {b}");
        }
    }

    #[test]
    fn jacobian_vanishes_only_at_the_apex() {
        let x = planar();
        let bound = Pyramid::det_j_bound(&x);
        let mut rng = Stream::new(8, 0, 0);
        for _ in 0..1000 {
            let xi = [rng.uniform(), rng.uniform(), rng.uniform()];
            let d = det_j::<Pyramid>(&x, xi);
            assert!(d > 0.0 && d <= bound);
            assert!(det_j::<Pyramid>(&x, [xi[0], xi[1], 1.0]).abs() < 1e-14);
        }
        // Right pyramid over the unit square: det J = (1 - t)^2 h exactly, and the bound is h.
        let right = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.5, 0.5, 2.0]];
        assert!((det_j::<Pyramid>(&right, [0.3, 0.8, 0.5]) - 0.5).abs() < 1e-14);
        assert!((Pyramid::det_j_bound(&right) - 2.0).abs() < 1e-10);
    }
}
