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
//! uniformity in the cube: the exact sampler weights by `|det J|`, while local-uniform samplers
//! crowd the apex. Since `|det J| <= (1 - t)^2 J_max` with `J_max >= max |g|` (the bound below),
//! the exact sampler draws its candidates with density `3 (1 - t)^2` in `t`
//! (`t = 1 - v^(1/3)` for a uniform `v`: the inverse of the distribution function
//! `1 - (1 - t)^3`) and thins them by `|g(r, s)| / J_max`: it keeps every candidate of a
//! pyramid with a parallelogram base (before the density's thinning), where drawing them
//! uniformly in the cube kept a third.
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

/// The initial guess of [`cube_root`]: `y^(1/3)` on `[1, 8]` to within 3.7% (a least-squares
/// fit of the relative error), `C0 + y (C1 + y C2)`.
pub const CUBE_ROOT_GUESS: [f64; 3] = [0.80169147, 0.24778609, -0.0127262];

/// `v^(1/3)` for a positive normal `v < 2^1022`, from IEEE operations only (the sampler's SIMD
/// lanes repeat them in the same order for the same bits; libm's `cbrt` is neither
/// vectorisable nor fast): `v = m 2^e` with `m` in `[1, 2)`, `e = 3 q + r` with `r` in
/// `0..3`, `y = m 2^r` in `[1, 8)` (exact), the guess above, three Halley steps
/// `x <- x (x^3 + 2 y) / (2 x^3 + y)` (cubic convergence: relative errors 3e-5, 2e-14, then
/// about one ulp), times `2^q` (exact).
#[inline(always)]
pub fn cube_root(v: f64) -> f64 {
    let bits = v.to_bits();
    let e = ((bits >> 52) & 0x7ff) as i32 - 1023;
    let m = f64::from_bits((bits & ((1u64 << 52) - 1)) | (1023u64 << 52));
    let q = e.div_euclid(3);
    let y = m * power_of_two(e - 3 * q);
    let [c0, c1, c2] = CUBE_ROOT_GUESS;
    let mut x = c0 + y * (c1 + y * c2);
    for _ in 0..3 {
        let x3 = x * x * x;
        x = x * (x3 + 2.0 * y) / (2.0 * x3 + y);
    }
    x * power_of_two(q)
}

/// `2^k` for `k` in `-1022..=1023`.
#[inline(always)]
fn power_of_two(k: i32) -> f64 {
    f64::from_bits(((k + 1023) as u64) << 52)
}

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

    #[inline(always)]
    fn majorant_weight(xi: Vec3) -> f64 {
        let tm = 1.0 - xi[2];
        tm * tm
    }

    /// `integral (1 - t)^2 dt` over `[0, 1]`.
    const MAJORANT_VOLUME: f64 = 1.0 / 3.0;

    /// `t = 1 - v^(1/3)`: density `3 (1 - t)^2` (see the module documentation).
    #[inline(always)]
    fn sample_majorant(u: [f64; 3]) -> Vec3 {
        [u[0], u[1], 1.0 - cube_root(u[2])]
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

    /// The cube root from IEEE operations against libm's, over `random::unit`'s range and
    /// around powers of two (exponents of every residue mod 3).
    #[test]
    fn cube_root_is_within_two_ulps() {
        let mut rng = Stream::new(32, 0, 0);
        let mut values: Vec<f64> = (0..100_000).map(|_| rng.uniform()).collect();
        values.extend([0.5 / 4_294_967_296.0, 1.0 - 0.5 / 4_294_967_296.0, 0.125, 0.25, 0.5, 1.0, 2.0, 27.0, 1e-300, 1e300]);
        values.extend((-40..0).flat_map(|k| {
            let p = 2f64.powi(k);
            [p, p * (1.0 + f64::EPSILON), p * (1.0 - f64::EPSILON / 2.0)]
        }));
        for v in values {
            let (a, b) = (cube_root(v), v.cbrt());
            assert!((a - b).abs() <= 2.0 * f64::EPSILON * b, "cube_root({v:e}) = {a:e}, libm {b:e}");
        }
    }

    /// The exact sampler's majorant: `|det J| <= J_max (1 - t)^2` at random points of random
    /// pyramids, `MAJORANT_VOLUME` is the weight's integral, and `sample_majorant` draws t
    /// with density `3 (1 - t)^2` (its distribution function `1 - (1 - t)^3` checked at ten
    /// points, 200,000 draws, 5 standard errors).
    #[test]
    fn the_majorant_bounds_det_j_and_its_samples_follow_it() {
        let mut rng = Stream::new(31, 0, 0);
        for _ in 0..200 {
            let x: Vec<Vec3> = (0..5).map(|_| [rng.uniform(), rng.uniform(), 2.0 * rng.uniform() - 0.5]).collect();
            let bound = Pyramid::det_j_bound(&x);
            for _ in 0..50 {
                let xi = Pyramid::sample_majorant([rng.uniform(), rng.uniform(), rng.uniform()]);
                assert!(det_j::<Pyramid>(&x, xi).abs() <= bound * Pyramid::majorant_weight(xi) * (1.0 + 1e-12));
            }
        }
        let integral: f64 = QUAD.iter().map(|&(xi, w)| w * Pyramid::majorant_weight(xi)).sum();
        assert!((integral - Pyramid::MAJORANT_VOLUME).abs() < 1e-15);
        let n = 200_000;
        let t: Vec<f64> = (0..n).map(|_| Pyramid::sample_majorant([0.5, 0.5, rng.uniform()])[2]).collect();
        for k in 1..=10 {
            let c = k as f64 / 11.0;
            let f = t.iter().filter(|&&v| v < c).count() as f64 / n as f64;
            let exact = 1.0 - (1.0 - c).powi(3);
            assert!((f - exact).abs() < 5.0 * (exact * (1.0 - exact) / n as f64).sqrt(), "F({c}) = {f}, exact {exact}");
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
