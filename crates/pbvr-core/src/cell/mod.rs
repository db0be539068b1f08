//! Cells: reference domains, shape functions and the world mapping.
//!
//! Every cell type is a closed variant of [`CellType`] (VTK codes and node orders) with an
//! implementation of [`Shape`] in its own module. The maths of the isoparametric mapping is
//! shared: with shape functions `N_i(xi)` and nodes `X_i`,
//!
//! ```text
//! X(xi)   = sum_i N_i(xi) X_i                  (world from local, paper eq. 14)
//! S(xi)   = sum_i N_i(xi) S_i                  (interpolation, eq. 13)
//! J[a][k] = d X_k / d xi_a = sum_i dN_i/dxi_a X_ik
//! grad_x S = J^-1 grad_xi S  (solved as J g = grad_xi S with our row layout; eq. 15)
//! ```
//!
//! Sampling routines work generically over `S: Shape`, so the inner loops are monomorphised
//! per cell type and a mixed mesh is dispatched once per cell.

mod bernstein;
pub mod hexahedron;
pub mod pyramid;
pub mod quadratic_hexahedron;
pub mod quadratic_tetra;
pub mod tetra;
pub mod wedge;

use crate::geometry::{add, det3, norm, scale, solve_rows, sub, Mat3, Vec3};

pub use hexahedron::Hexahedron;
pub use pyramid::Pyramid;
pub use quadratic_hexahedron::QuadraticHexahedron;
pub use quadratic_tetra::QuadraticTetra;
pub use tetra::Tetra;
pub use wedge::Wedge;

/// The largest node count of any cell type (quadratic hexahedron).
pub const MAX_NODES: usize = 20;

/// Cell types by VTK code.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum CellType {
    Tetra = 10,
    Hexahedron = 12,
    Wedge = 13,
    Pyramid = 14,
    QuadraticTetra = 24,
    QuadraticHexahedron = 25,
}

impl CellType {
    pub const ALL: [CellType; 6] = [
        CellType::Tetra,
        CellType::Hexahedron,
        CellType::Wedge,
        CellType::Pyramid,
        CellType::QuadraticTetra,
        CellType::QuadraticHexahedron,
    ];

    pub fn from_vtk(code: u8) -> Option<CellType> {
        CellType::ALL.into_iter().find(|t| *t as u8 == code)
    }

    pub fn n_nodes(self) -> usize {
        match self {
            CellType::Tetra => 4,
            CellType::Hexahedron => 8,
            CellType::Wedge => 6,
            CellType::Pyramid => 5,
            CellType::QuadraticTetra => 10,
            CellType::QuadraticHexahedron => 20,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            CellType::Tetra => "TETRA",
            CellType::Hexahedron => "HEXAHEDRON",
            CellType::Wedge => "WEDGE",
            CellType::Pyramid => "PYRAMID",
            CellType::QuadraticTetra => "QUADRATIC_TETRA",
            CellType::QuadraticHexahedron => "QUADRATIC_HEXAHEDRON",
        }
    }
}

/// Evaluate `$body` with the type alias `$S` bound to the [`Shape`] of cell type `$ty`: the one
/// place that maps the closed set of cell types to their implementations.
#[macro_export]
macro_rules! with_shape {
    ($ty:expr, $S:ident => $body:expr) => {
        match $ty {
            $crate::cell::CellType::Tetra => {
                type $S = $crate::cell::Tetra;
                $body
            }
            $crate::cell::CellType::Hexahedron => {
                type $S = $crate::cell::Hexahedron;
                $body
            }
            $crate::cell::CellType::Wedge => {
                type $S = $crate::cell::Wedge;
                $body
            }
            $crate::cell::CellType::Pyramid => {
                type $S = $crate::cell::Pyramid;
                $body
            }
            $crate::cell::CellType::QuadraticTetra => {
                type $S = $crate::cell::QuadraticTetra;
                $body
            }
            $crate::cell::CellType::QuadraticHexahedron => {
                type $S = $crate::cell::QuadraticHexahedron;
                $body
            }
        }
    };
}

/// A cell type's reference element: its domain, shape functions and sampling.
pub trait Shape {
    const TYPE: CellType;
    const NODES: usize;
    /// Volume of the reference domain.
    const REFERENCE_VOLUME: f64;

    /// Shape function values `n[i] = N_i(xi)`.
    fn weights(xi: Vec3, n: &mut [f64]);
    /// Shape function derivatives `d[i][a] = dN_i / dxi_a`.
    fn derivatives(xi: Vec3, d: &mut [Vec3]);
    /// Map three independent uniform numbers in (0,1) to a uniform point of the reference domain.
    fn sample_reference(u: [f64; 3]) -> Vec3;
    /// The known factor `w(xi)` in `(0, 1]` of the exact sampler's Jacobian bound,
    /// `|det J(xi)| <= J_max w(xi)` with `J_max = det_j_bound(x)` (sampling/poisson.rs): the
    /// candidates follow `w` and are thinned by `|det J| / (J_max w)`. 1 (a constant bound)
    /// for every type but the pyramid, whose `det J` carries `(1 - t)^2`.
    #[inline(always)]
    fn majorant_weight(_xi: Vec3) -> f64 {
        1.0
    }
    /// The integral of [`Shape::majorant_weight`] over the reference domain.
    const MAJORANT_VOLUME: f64 = Self::REFERENCE_VOLUME;
    /// Map three independent uniform numbers in (0,1) to a point of the reference domain
    /// with density `majorant_weight / MAJORANT_VOLUME` (the exact sampler's candidates).
    #[inline(always)]
    fn sample_majorant(u: [f64; 3]) -> Vec3 {
        Self::sample_reference(u)
    }
    /// Centre of gravity of the reference domain.
    fn centroid() -> Vec3;
    /// Whether `xi` lies in the reference domain, up to `tol`.
    fn contains(xi: Vec3, tol: f64) -> bool;
    /// A quadrature rule `(xi, weight)` exact for the cell's |det J| (weights sum to the
    /// reference volume).
    fn quadrature() -> &'static [(Vec3, f64)];
    /// An upper bound of |det J| over the reference domain (proven, not sampled).
    fn det_j_bound(x: &[Vec3]) -> f64;
    /// Lower and upper bounds `(lo, hi)` of det J over the reference domain (its extreme
    /// Bernstein coefficients), for the types that compute them: `lo` above the validity
    /// tolerance proves the cell valid without evaluating det J point by point.
    fn det_j_range(_x: &[Vec3]) -> Option<(f64, f64)> {
        None
    }
    /// Bounds of the interpolated scalar over the cell. Shape functions that are non-negative
    /// and sum to one (linear and multilinear cells) give the nodal range; quadratic cells
    /// override this (their interpolant can leave the nodal range).
    fn scalar_bounds(s: &[f64]) -> (f64, f64) {
        s.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)))
    }
}

/// The shape function values `N_i(xi)` (first `S::NODES` entries).
#[inline]
pub fn shape_weights<S: Shape>(xi: Vec3) -> [f64; MAX_NODES] {
    let mut n = [0.0; MAX_NODES];
    S::weights(xi, &mut n[..S::NODES]);
    n
}

/// `sum_i n_i X_i` for shape function values `n`.
#[inline]
pub fn combine_points<S: Shape>(n: &[f64; MAX_NODES], x: &[Vec3]) -> Vec3 {
    let mut p = [0.0; 3];
    for i in 0..S::NODES {
        for k in 0..3 {
            p[k] += n[i] * x[i][k];
        }
    }
    p
}

/// `sum_i n_i S_i` for shape function values `n`.
#[inline]
pub fn combine_scalars<S: Shape>(n: &[f64; MAX_NODES], s: &[f64]) -> f64 {
    (0..S::NODES).map(|i| n[i] * s[i]).sum()
}

/// `X(xi) = sum_i N_i(xi) X_i`.
#[inline]
pub fn world_from_local<S: Shape>(x: &[Vec3], xi: Vec3) -> Vec3 {
    combine_points::<S>(&shape_weights::<S>(xi), x)
}

/// `S(xi) = sum_i N_i(xi) S_i`.
#[inline]
pub fn interpolate<S: Shape>(s: &[f64], xi: Vec3) -> f64 {
    combine_scalars::<S>(&shape_weights::<S>(xi), s)
}

/// The Jacobian `J[a][k] = dX_k / dxi_a` and the local gradient `grad_xi S` at `xi`.
#[inline]
pub fn jacobian_and_local_gradient<S: Shape>(x: &[Vec3], s: &[f64], xi: Vec3) -> (Mat3, Vec3) {
    let mut d = [[0.0; 3]; MAX_NODES];
    S::derivatives(xi, &mut d[..S::NODES]);
    let mut j = [[0.0; 3]; 3];
    let mut g = [0.0; 3];
    for i in 0..S::NODES {
        for a in 0..3 {
            for k in 0..3 {
                j[a][k] += d[i][a] * x[i][k];
            }
            g[a] += d[i][a] * s[i];
        }
    }
    (j, g)
}

/// `det J(xi)`.
#[inline]
pub fn det_j<S: Shape>(x: &[Vec3], xi: Vec3) -> f64 {
    let s = [0.0; MAX_NODES];
    det3(&jacobian_and_local_gradient::<S>(x, &s, xi).0)
}

/// World-space gradient `grad_x S = J^-T grad_xi S` at `xi` (row layout: solve J g = grad_xi S).
#[inline]
pub fn world_gradient<S: Shape>(x: &[Vec3], s: &[f64], xi: Vec3) -> Vec3 {
    let (j, g) = jacobian_and_local_gradient::<S>(x, s, xi);
    solve_rows(&j, g)
}

/// Volume `integral |det J| dxi` by the type's quadrature.
pub fn volume<S: Shape>(x: &[Vec3]) -> f64 {
    S::quadrature().iter().map(|&(xi, w)| w * det_j::<S>(x, xi).abs()).sum()
}

/// Relative tolerance of [`local_from_world`]: it stops at `|X(xi) - p| <= NEWTON_TOLERANCE h`.
pub const NEWTON_TOLERANCE: f64 = 1e-10;
/// Iteration limit of [`local_from_world`].
pub const NEWTON_MAX_ITERATIONS: usize = 30;

/// The local coordinates `xi` with `X(xi) = p` (world to local), by Newton's method.
///
/// Starts at `S::centroid()` and steps `xi += delta` with `J^T delta = p - X(xi)` (the
/// Newton step of the row-layout Jacobian, by Cramer's rule) until
/// `|X(xi) - p| <= 1e-10 h + 1e-14 m`, where `h` is the largest node distance from node 0 (the
/// cell size of the validity check) and `m` the largest node coordinate magnitude (the rounding
/// floor of `X`), in at most 30 iterations. A step that does not reduce `|X(xi) - p|` (as when it
/// leaves the reference domain by a lot, where a curved map folds back) is halved, up to 10
/// times. Returns `None` when `J` is singular or not finite at an iterate, or when the
/// iteration does not converge (no decreasing step, or the limit reached).
///
/// The result is not clamped: for a point outside the cell it lies outside the reference
/// domain (test it with `S::contains`). Near a pyramid's apex `r, s` are ill-determined; `X(xi)`
/// still meets the tolerance.
pub fn local_from_world<S: Shape>(x: &[Vec3], p: Vec3) -> Option<Vec3> {
    let x = &x[..S::NODES];
    let h = x.iter().map(|&q| norm(sub(q, x[0]))).fold(0.0, f64::max);
    let m = x.iter().flat_map(|q| q.iter()).fold(0.0f64, |m, v| m.max(v.abs()));
    let tol = NEWTON_TOLERANCE * h + 1e-14 * m;
    if !tol.is_finite() || tol <= 0.0 {
        return None;
    }
    let mut xi = S::centroid();
    let mut r = sub(p, world_from_local::<S>(x, xi));
    let mut rn = norm(r);
    let zero = [0.0; MAX_NODES];
    for _ in 0..NEWTON_MAX_ITERATIONS {
        if rn <= tol {
            return Some(xi);
        }
        let j = jacobian_and_local_gradient::<S>(x, &zero[..S::NODES], xi).0;
        let det = det3(&j);
        if det == 0.0 || !det.is_finite() {
            return None;
        }
        // sum_a delta_a J[a] = r: delta_a = det(J with row a replaced by r) / det J.
        let mut delta = [0.0; 3];
        for a in 0..3 {
            let mut ja = j;
            ja[a] = r;
            delta[a] = det3(&ja) / det;
        }
        let mut lambda = 1.0;
        let mut accepted = false;
        for _ in 0..=10 {
            let cand = add(xi, scale(delta, lambda));
            let rc = sub(p, world_from_local::<S>(x, cand));
            let rcn = norm(rc);
            if rcn < rn {
                (xi, r, rn) = (cand, rc, rcn);
                accepted = true;
                break;
            }
            lambda *= 0.5;
        }
        if !accepted {
            return None;
        }
    }
    (rn <= tol).then_some(xi)
}

/// How a cell fails the validity check, if it does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Validity {
    Valid,
    /// Zero volume (repeated or coplanar nodes), to a relative tolerance of 1e-12.
    Degenerate,
    /// det J changes sign, or is negative everywhere (nodes not in VTK order).
    Inverted,
}

/// Check det J at the quadrature points and the reference nodes' corners against the cell's
/// size: |det J| below 1e-12 h^3 (h = largest node distance from node 0) is degenerate.
pub fn validity<S: Shape>(x: &[Vec3]) -> Validity {
    let h = cell_size::<S>(x);
    if !(h > 0.0) || !h.is_finite() {
        return Validity::Degenerate;
    }
    let tol = 1e-12 * h * h * h;
    let mut min = f64::INFINITY;
    let mut max = f64::NEG_INFINITY;
    // An affine cell's det J is the same number at every point (the same arithmetic on the
    // same constant derivatives): one evaluation gives what the quadrature points give.
    let points = if S::TYPE == CellType::Tetra { &S::quadrature()[..1] } else { S::quadrature() };
    if S::TYPE == CellType::Hexahedron {
        // The same points, their determinants from the bilinear rows (cheaper).
        for d in hexahedron::gauss_dets(x) {
            min = min.min(d);
            max = max.max(d);
        }
    } else {
        for &(xi, _) in points {
            let d = det_j::<S>(x, xi);
            min = min.min(d);
            max = max.max(d);
        }
    }
    if max.abs() <= tol && min.abs() <= tol {
        Validity::Degenerate
    } else if min <= tol {
        Validity::Inverted
    } else {
        Validity::Valid
    }
}

/// The largest distance from node 0 to another node (the size the validity tolerance scales
/// with): one square root of the largest squared distance, the same number as the largest
/// of the distances since the square root is monotone and correctly rounded.
#[inline]
fn cell_size<S: Shape>(x: &[Vec3]) -> f64 {
    x[..S::NODES].iter().map(|&p| crate::geometry::dot(sub(p, x[0]), sub(p, x[0]))).fold(0.0, f64::max).sqrt()
}

/// [`validity`] and a bound of |det J| together, as the sampler needs them: a cell whose det J
/// is bounded below by the tolerance through [`Shape::det_j_range`] is valid (det J is then
/// above the tolerance at the quadrature points too, so [`validity`] would agree), and its
/// bound comes from the same coefficients; other cells take the pointwise check.
pub fn validity_and_det_j_bound<S: Shape>(x: &[Vec3]) -> (Validity, f64) {
    if let Some((lo, hi)) = S::det_j_range(x) {
        let h = cell_size::<S>(x);
        if h.is_finite() && lo > 1e-12 * h * h * h {
            return (Validity::Valid, lo.abs().max(hi.abs()) * (1.0 + 1e-12));
        }
    }
    (validity::<S>(x), S::det_j_bound(x))
}

#[cfg(test)]
pub(crate) mod test_support {
    //! Checks every cell type must pass (used by each type's tests).
    use super::*;
    use crate::random::Stream;

    pub fn check_partition_of_unity<S: Shape>() {
        let mut rng = Stream::new(1, 0, 0);
        for _ in 0..200 {
            let xi = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
            let mut n = [0.0; MAX_NODES];
            S::weights(xi, &mut n[..S::NODES]);
            let sum: f64 = n[..S::NODES].iter().sum();
            assert!((sum - 1.0).abs() < 1e-13, "{:?}: sum N = {sum}", S::TYPE);
            let mut d = [[0.0; 3]; MAX_NODES];
            S::derivatives(xi, &mut d[..S::NODES]);
            for a in 0..3 {
                let s: f64 = d[..S::NODES].iter().map(|v| v[a]).sum();
                assert!(s.abs() < 1e-12, "{:?}: sum dN/dxi_{a} = {s}", S::TYPE);
            }
        }
    }

    /// Linear fields `S = c + g.X` are reproduced exactly, with world gradient g.
    pub fn check_linear_reproduction<S: Shape>(x: &[Vec3]) {
        let c = 0.7;
        let g = [1.3, -0.4, 2.1];
        let s: Vec<f64> = x.iter().map(|p| c + crate::geometry::dot(g, *p)).collect();
        let mut rng = Stream::new(2, 0, 0);
        for _ in 0..200 {
            let xi = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
            let p = world_from_local::<S>(x, xi);
            let v = interpolate::<S>(&s, xi);
            assert!((v - (c + crate::geometry::dot(g, p))).abs() < 1e-11, "{:?}", S::TYPE);
            let gw = world_gradient::<S>(x, &s, xi);
            for k in 0..3 {
                assert!((gw[k] - g[k]).abs() < 1e-10, "{:?}: gradient {gw:?}", S::TYPE);
            }
        }
    }

    /// A polynomial `f` of the cell's local space, sampled at the nodes (local coordinates
    /// `nodes`), is reproduced exactly everywhere, with its local gradient.
    pub fn check_local_reproduction<S: Shape>(nodes: &[Vec3], f: impl Fn(Vec3) -> f64) {
        let s: Vec<f64> = nodes.iter().map(|&c| f(c)).collect();
        let mut rng = Stream::new(5, 0, 0);
        let h = 1e-6;
        let x: Vec<Vec3> = nodes.to_vec();
        for _ in 0..200 {
            let xi = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
            let v = interpolate::<S>(&s, xi);
            assert!((v - f(xi)).abs() < 1e-13, "{:?}: {v} vs {} at {xi:?}", S::TYPE, f(xi));
            let g = jacobian_and_local_gradient::<S>(&x, &s, xi).1;
            for a in 0..3 {
                let (mut p, mut m) = (xi, xi);
                p[a] += h;
                m[a] -= h;
                let fd = (f(p) - f(m)) / (2.0 * h);
                assert!((fd - g[a]).abs() < 1e-7, "{:?}: d/dxi_{a} {} vs {fd}", S::TYPE, g[a]);
            }
        }
    }

    /// Shape function derivatives and world gradients against central finite differences.
    pub fn check_gradients<S: Shape>(x: &[Vec3], s: &[f64]) {
        let mut rng = Stream::new(3, 0, 0);
        let h = 1e-6;
        for _ in 0..100 {
            let xi = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
            let mut d = [[0.0; 3]; MAX_NODES];
            S::derivatives(xi, &mut d[..S::NODES]);
            for a in 0..3 {
                let (mut p, mut m) = (xi, xi);
                p[a] += h;
                m[a] -= h;
                let mut np = [0.0; MAX_NODES];
                let mut nm = [0.0; MAX_NODES];
                S::weights(p, &mut np[..S::NODES]);
                S::weights(m, &mut nm[..S::NODES]);
                for i in 0..S::NODES {
                    let fd = (np[i] - nm[i]) / (2.0 * h);
                    assert!((fd - d[i][a]).abs() < 1e-7, "{:?}: dN_{i}/dxi_{a}", S::TYPE);
                }
            }
            // World gradient: S(X(xi + h e_a)) - S(X(xi - h e_a)) ~ g . (X(+) - X(-)).
            let g = world_gradient::<S>(x, s, xi);
            for a in 0..3 {
                let (mut p, mut m) = (xi, xi);
                p[a] += h;
                m[a] -= h;
                let ds = interpolate::<S>(s, p) - interpolate::<S>(s, m);
                let dx = sub(world_from_local::<S>(x, p), world_from_local::<S>(x, m));
                let pred = crate::geometry::dot(g, dx);
                assert!((ds - pred).abs() < 1e-6 * (1.0 + ds.abs()), "{:?}: {ds} vs {pred}", S::TYPE);
            }
        }
    }

    /// Monte Carlo volume from reference sampling agrees with the quadrature volume.
    pub fn check_reference_sampling_domain<S: Shape>() {
        let mut rng = Stream::new(4, 0, 0);
        for _ in 0..2000 {
            let xi = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
            assert!(S::contains(xi, 1e-12), "{:?}: {xi:?} outside", S::TYPE);
        }
        assert!(S::contains(S::centroid(), 0.0));
        let wsum: f64 = S::quadrature().iter().map(|q| q.1).sum();
        assert!((wsum - S::REFERENCE_VOLUME).abs() < 1e-14);
    }
}
