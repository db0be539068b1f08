//! Small fixed-size vector and matrix helpers in f64 (the sampler's working precision).

pub type Vec3 = [f64; 3];
/// A 3x3 matrix stored by rows: `m[row][col]`.
pub type Mat3 = [[f64; 3]; 3];

#[inline]
pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline]
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
pub fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline]
pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
#[inline]
pub fn norm(a: Vec3) -> f64 {
    dot(a, a).sqrt()
}
#[inline]
pub fn normalize(a: Vec3) -> Vec3 {
    let n = norm(a);
    if n > 0.0 {
        scale(a, 1.0 / n)
    } else {
        a
    }
}

/// Determinant of a row-major 3x3 matrix.
#[inline]
pub fn det3(m: &Mat3) -> f64 {
    dot(m[0], cross(m[1], m[2]))
}

/// Solve `m g = b` for g (`sum_i m[a][i] g_i = b_a`, Cramer's rule). Returns zeros if singular.
///
/// With `m = J` where `J[a][i] = d x_i / d xi_a` (rows are the derivatives of the world position
/// along each local axis), the chain rule `dS/dxi_a = sum_i J[a][i] dS/dx_i` makes
/// `J g = grad_xi S`, so this gives the world gradient `g = grad_x S` (the paper's eq. 15; in
/// the column convention of the paper's J this is `J^-T grad_xi S`).
#[inline]
pub fn solve_rows(m: &Mat3, b: Vec3) -> Vec3 {
    // Solve sum_i m[a][i] g_i = b_a for a = 0..3.
    let det = det3(m);
    if det == 0.0 || !det.is_finite() {
        return [0.0; 3];
    }
    let inv = 1.0 / det;
    let c0 = cross(m[1], m[2]);
    let c1 = cross(m[2], m[0]);
    let c2 = cross(m[0], m[1]);
    // The inverse of m has columns c0, c1, c2 (scaled by 1/det): g = (b0 c0 + b1 c1 + b2 c2)/det.
    [
        (b[0] * c0[0] + b[1] * c1[0] + b[2] * c2[0]) * inv,
        (b[0] * c0[1] + b[1] * c1[1] + b[2] * c2[1]) * inv,
        (b[0] * c0[2] + b[1] * c1[2] + b[2] * c2[2]) * inv,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solve_rows_inverts_the_jacobian() {
        let m: Mat3 = [[2.0, 0.5, 0.1], [0.3, 1.5, -0.2], [0.0, 0.4, 3.0]];
        let g = [0.7, -1.1, 0.25];
        // b_a = sum_i m[a][i] g_i
        let b = [dot(m[0], g), dot(m[1], g), dot(m[2], g)];
        let r = solve_rows(&m, b);
        for i in 0..3 {
            assert!((r[i] - g[i]).abs() < 1e-12);
        }
    }
}
