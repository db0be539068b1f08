//! Bernstein forms on the unit cube: proven bounds of polynomials without sampling.
//!
//! A tensor-product polynomial of degree `n = (n0, n1, n2)` is written
//!
//! ```text
//! p(r, s, t) = sum_{ijk} b_ijk B^n0_i(r) B^n1_j(s) B^n2_k(t),   B^n_i(u) = C(n, i) u^i (1 - u)^(n - i)
//! ```
//!
//! The basis functions are non-negative on `[0, 1]^3` and sum to one, so `p` lies in the convex
//! hull of its coefficients: `min b <= p <= max b`, and for vector coefficients (control points)
//! `|p| <= max |b|` since the norm is convex. Exact arithmetic on these forms:
//!
//! - derivative: `d/du sum_i b_i B^n_i(u) = n sum_i (b_(i+1) - b_i) B^(n-1)_i(u)`;
//! - product: `B^m_i B^n_j = C(m, i) C(n, j) / C(m + n, i + j) B^(m+n)_(i+j)` in each variable, so
//!   the coefficients of a product (a cross or dot product of vector forms included) are
//!   weighted sums of products of the factors' coefficients;
//! - a triquadratic given by its values on the 3x3x3 grid `{0, 1/2, 1}^3`: in each variable the
//!   quadratic through `f(0), f(1/2), f(1)` has Bernstein coefficients
//!   `f(0), 2 f(1/2) - (f(0) + f(1)) / 2, f(1)`.

use crate::geometry::{add, scale, Vec3};

/// A coefficient type: scalars and vectors.
pub(crate) trait Coef: Copy {
    const ZERO: Self;
    fn plus(self, o: Self) -> Self;
    fn times(self, w: f64) -> Self;
}

impl Coef for f64 {
    const ZERO: f64 = 0.0;
    #[inline]
    fn plus(self, o: f64) -> f64 {
        self + o
    }
    #[inline]
    fn times(self, w: f64) -> f64 {
        self * w
    }
}

impl Coef for Vec3 {
    const ZERO: Vec3 = [0.0; 3];
    #[inline]
    fn plus(self, o: Vec3) -> Vec3 {
        add(self, o)
    }
    #[inline]
    fn times(self, w: f64) -> Vec3 {
        scale(self, w)
    }
}

/// The largest degree per variable the forms here reach (det J of the quadratic hexahedron).
const MAX_DEGREE: usize = 6;

/// `C(n, k)` for `n <= MAX_DEGREE`.
const fn binomials() -> [[f64; MAX_DEGREE + 1]; MAX_DEGREE + 1] {
    let mut c = [[0.0; MAX_DEGREE + 1]; MAX_DEGREE + 1];
    let mut n = 0;
    while n <= MAX_DEGREE {
        c[n][0] = 1.0;
        let mut k = 1;
        while k <= n {
            c[n][k] = c[n - 1][k - 1] + if k < n { c[n - 1][k] } else { 0.0 };
            k += 1;
        }
        n += 1;
    }
    c
}
const BINOMIAL: [[f64; MAX_DEGREE + 1]; MAX_DEGREE + 1] = binomials();

/// A tensor-product Bernstein form on `[0, 1]^3`; coefficient `(i, j, k)` is stored at
/// `i + (n0 + 1) (j + (n1 + 1) k)`.
#[derive(Clone, Debug)]
pub(crate) struct Tensor<T> {
    deg: [usize; 3],
    c: Vec<T>,
}

impl<T: Coef> Tensor<T> {
    /// The form with coefficients `f(i, j, k)`.
    pub fn from_fn(deg: [usize; 3], mut f: impl FnMut([usize; 3]) -> T) -> Self {
        assert!(deg.iter().all(|&n| n <= MAX_DEGREE));
        let mut c = Vec::with_capacity((deg[0] + 1) * (deg[1] + 1) * (deg[2] + 1));
        for k in 0..=deg[2] {
            for j in 0..=deg[1] {
                for i in 0..=deg[0] {
                    c.push(f([i, j, k]));
                }
            }
        }
        Tensor { deg, c }
    }

    /// The triquadratic taking the values `f(g)` at the grid points `g / 2`, `g in {0, 1, 2}^3`.
    pub fn quadratic_from_grid(mut f: impl FnMut([usize; 3]) -> T) -> Self {
        let mut t = Tensor::from_fn([2, 2, 2], &mut f);
        // Per variable: (f0, fh, f1) -> (f0, 2 fh - (f0 + f1) / 2, f1).
        for axis in 0..3 {
            let stride = [1, 3, 9][axis];
            for base in 0..27 {
                let along = (base / stride) % 3;
                if along != 0 {
                    continue;
                }
                let (f0, fh, f1) = (t.c[base], t.c[base + stride], t.c[base + 2 * stride]);
                t.c[base + stride] = fh.times(2.0).plus(f0.plus(f1).times(-0.5));
            }
        }
        t
    }

    #[inline]
    fn index(&self, i: [usize; 3]) -> usize {
        i[0] + (self.deg[0] + 1) * (i[1] + (self.deg[1] + 1) * i[2])
    }

    /// The derivative along `axis` (degree one less in that variable).
    pub fn derivative(&self, axis: usize) -> Tensor<T> {
        let n = self.deg[axis];
        assert!(n >= 1, "derivative of a constant direction");
        let mut deg = self.deg;
        deg[axis] = n - 1;
        Tensor::from_fn(deg, |i| {
            let mut up = i;
            up[axis] += 1;
            self.c[self.index(up)].plus(self.c[self.index(i)].times(-1.0)).times(n as f64)
        })
    }

    /// Coefficient `(i, j, k)` (for tests).
    #[cfg(test)]
    pub fn coefficient(&self, i: [usize; 3]) -> T {
        self.c[self.index(i)]
    }

    /// Value at `xi` by direct summation (for tests).
    #[cfg(test)]
    pub fn eval(&self, xi: Vec3) -> T {
        let basis = |n: usize, i: usize, u: f64| BINOMIAL[n][i] * u.powi(i as i32) * (1.0 - u).powi((n - i) as i32);
        let mut v = T::ZERO;
        for k in 0..=self.deg[2] {
            for j in 0..=self.deg[1] {
                for i in 0..=self.deg[0] {
                    let w = basis(self.deg[0], i, xi[0]) * basis(self.deg[1], j, xi[1]) * basis(self.deg[2], k, xi[2]);
                    v = v.plus(self.c[self.index([i, j, k])].times(w));
                }
            }
        }
        v
    }
}

/// The Bernstein form of `f(p, q)` for a bilinear `f` (a product, a dot or a cross product):
/// degree `deg(p) + deg(q)`, coefficients by the product rule of the module documentation.
pub(crate) fn product<A: Coef, B: Coef, C: Coef>(p: &Tensor<A>, q: &Tensor<B>, f: impl Fn(A, B) -> C) -> Tensor<C> {
    let deg = [p.deg[0] + q.deg[0], p.deg[1] + q.deg[1], p.deg[2] + q.deg[2]];
    // Work in the scaled basis u^i (1 - u)^(n - i), where a product is a plain convolution.
    let a = p.scaled();
    let b = q.scaled();
    let mut out = Tensor::from_fn(deg, |_| C::ZERO);
    let (sj, sk) = (deg[0] + 1, (deg[0] + 1) * (deg[1] + 1));
    let mut ia = 0;
    for pk in 0..=p.deg[2] {
        for pj in 0..=p.deg[1] {
            for pi in 0..=p.deg[0] {
                let ca = a[ia];
                ia += 1;
                let mut ib = 0;
                for qk in 0..=q.deg[2] {
                    for qj in 0..=q.deg[1] {
                        let row = pi + sj * (pj + qj) + sk * (pk + qk);
                        for qi in 0..=q.deg[0] {
                            out.c[row + qi] = out.c[row + qi].plus(f(ca, b[ib]));
                            ib += 1;
                        }
                    }
                }
            }
        }
    }
    let inverse = Tensor::from_fn(deg, |i| 1.0 / scale_factor(deg, i));
    for (c, w) in out.c.iter_mut().zip(&inverse.c) {
        *c = c.times(*w);
    }
    out
}

/// `C(n0, i) C(n1, j) C(n2, k)`: the factor between the Bernstein and the scaled basis.
#[inline]
fn scale_factor(deg: [usize; 3], i: [usize; 3]) -> f64 {
    BINOMIAL[deg[0]][i[0]] * BINOMIAL[deg[1]][i[1]] * BINOMIAL[deg[2]][i[2]]
}

impl<T: Coef> Tensor<T> {
    /// Coefficients in the scaled basis `u^i (1 - u)^(n - i)` (storage order).
    fn scaled(&self) -> Vec<T> {
        let mut n = 0;
        Tensor::from_fn(self.deg, |i| {
            let v = self.c[n].times(scale_factor(self.deg, i));
            n += 1;
            v
        })
        .c
    }
}

impl Tensor<f64> {
    /// `(min b, max b)`: bounds of the polynomial over the cube.
    pub fn range(&self) -> (f64, f64) {
        self.c.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)))
    }
    /// `max |b|`: a bound of `|p|` over the cube.
    pub fn max_abs(&self) -> f64 {
        self.c.iter().fold(0.0, |m, &v| m.max(v.abs()))
    }
}

/// A bound of `|det J|` over the cube for a map `X` given by its Bernstein control points:
/// the Bernstein coefficients of `det J = X_r . (X_s x X_t)`, computed exactly (up to rounding)
/// from the derivatives of `X` and the product rule, bound its absolute value.
pub(crate) fn det_j_bound(map: &Tensor<Vec3>) -> f64 {
    // Rounding: each coefficient is a short sum of products of the control points; a relative
    // margin of 1e-12 covers it for any cell that the validity check accepts.
    det_j(map).max_abs() * (1.0 + 1e-12)
}

/// The Bernstein coefficients of `det J = X_r . (X_s x X_t)` for a map `X` given by its
/// Bernstein control points (exact up to rounding: derivatives and the product rule).
pub(crate) fn det_j(map: &Tensor<Vec3>) -> Tensor<f64> {
    let (xr, xs, xt) = (map.derivative(0), map.derivative(1), map.derivative(2));
    let st = product(&xs, &xt, crate::geometry::cross);
    product(&xr, &st, crate::geometry::dot)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::Stream;

    #[test]
    fn products_derivatives_and_grid_interpolation_are_exact() {
        // p = 1 + r s^2 - 2 t r^2 + s t (degree (2, 2, 1)) from its values on the grid.
        let p = |x: Vec3| 1.0 + x[0] * x[1] * x[1] - 2.0 * x[2] * x[0] * x[0] + x[1] * x[2];
        let g = |i: [usize; 3]| [i[0] as f64 / 2.0, i[1] as f64 / 2.0, i[2] as f64 / 2.0];
        let tp = Tensor::quadratic_from_grid(|i| p(g(i)));
        let q = |x: Vec3| [x[0] - x[2], 2.0 * x[1] * x[1], 1.0 + x[0] * x[1] * x[2]];
        let tq = Tensor::quadratic_from_grid(|i| q(g(i)));
        let prod = product(&tp, &tq, |a: f64, b: Vec3| scale(b, a));
        let dq = tq.derivative(1);
        let mut rng = Stream::new(11, 0, 0);
        for _ in 0..200 {
            let x = [rng.uniform(), rng.uniform(), rng.uniform()];
            assert!((tp.eval(x) - p(x)).abs() < 1e-13);
            let (want, got) = (scale(q(x), p(x)), prod.eval(x));
            for k in 0..3 {
                assert!((want[k] - got[k]).abs() < 1e-12);
            }
            let dqs = [0.0, 4.0 * x[1], x[0] * x[2]];
            let got = dq.eval(x);
            for k in 0..3 {
                assert!((dqs[k] - got[k]).abs() < 1e-12);
            }
            let (lo, hi) = tp.range();
            assert!(lo <= p(x) && p(x) <= hi);
        }
    }
}
