//! Linear tetrahedron (VTK_TETRA = 10).
//!
//! Reference domain: `r, s, t >= 0, r + s + t <= 1` (volume 1/6). Nodes (VTK order):
//! 0 = (0,0,0), 1 = (1,0,0), 2 = (0,1,0), 3 = (0,0,1).
//! Shape functions: `N0 = 1 - r - s - t, N1 = r, N2 = s, N3 = t`; derivatives are constant.
//! `det J = 6 V` is constant, so the world mapping is affine and uniform local samples are
//! uniform in world space.

use super::{CellType, Shape};
use crate::geometry::{det3, sub, Vec3};

pub struct Tetra;

const QUAD: [(Vec3, f64); 1] = [([0.25, 0.25, 0.25], 1.0 / 6.0)];

impl Shape for Tetra {
    const TYPE: CellType = CellType::Tetra;
    const NODES: usize = 4;
    const REFERENCE_VOLUME: f64 = 1.0 / 6.0;

    #[inline]
    fn weights(xi: Vec3, n: &mut [f64]) {
        n[0] = 1.0 - xi[0] - xi[1] - xi[2];
        n[1] = xi[0];
        n[2] = xi[1];
        n[3] = xi[2];
    }

    #[inline]
    fn derivatives(_xi: Vec3, d: &mut [Vec3]) {
        d[0] = [-1.0, -1.0, -1.0];
        d[1] = [1.0, 0.0, 0.0];
        d[2] = [0.0, 1.0, 0.0];
        d[3] = [0.0, 0.0, 1.0];
    }

    /// Uniform on the simplex: the spacings of three sorted uniforms are Dirichlet(1,1,1,1).
    #[inline]
    fn sample_reference(u: [f64; 3]) -> Vec3 {
        let [mut a, mut b, mut c] = u;
        if a > b {
            std::mem::swap(&mut a, &mut b);
        }
        if b > c {
            std::mem::swap(&mut b, &mut c);
        }
        if a > b {
            std::mem::swap(&mut a, &mut b);
        }
        [a, b - a, c - b]
    }

    fn centroid() -> Vec3 {
        [0.25; 3]
    }

    fn contains(xi: Vec3, tol: f64) -> bool {
        xi.iter().all(|&v| v >= -tol) && xi[0] + xi[1] + xi[2] <= 1.0 + tol
    }

    fn quadrature() -> &'static [(Vec3, f64)] {
        &QUAD
    }

    fn det_j_bound(x: &[Vec3]) -> f64 {
        det3(&[sub(x[1], x[0]), sub(x[2], x[0]), sub(x[3], x[0])]).abs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cell::{test_support::*, volume};

    fn distorted() -> Vec<Vec3> {
        vec![[0.1, -0.2, 0.3], [2.0, 0.1, 0.0], [0.4, 1.7, 0.2], [0.3, 0.5, 1.9]]
    }

    #[test]
    fn partition_of_unity() {
        check_partition_of_unity::<Tetra>();
    }

    #[test]
    fn reproduces_linear_fields() {
        check_linear_reproduction::<Tetra>(&distorted());
    }

    #[test]
    fn gradients_match_finite_differences() {
        let x = distorted();
        let s: Vec<f64> = x.iter().map(|p| (p[0] * 3.0).sin() + p[1] * p[2]).collect();
        check_gradients::<Tetra>(&x, &s);
    }

    #[test]
    fn volume_is_the_triple_product() {
        let x = distorted();
        let a = sub(x[1], x[0]);
        let b = sub(x[2], x[0]);
        let c = sub(x[3], x[0]);
        let v = crate::geometry::dot(a, crate::geometry::cross(b, c)).abs() / 6.0;
        assert!((volume::<Tetra>(&x) - v).abs() < 1e-14);
        check_reference_sampling_domain::<Tetra>();
    }
}
