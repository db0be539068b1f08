//! Clipping: a convex region, the intersection of half-spaces, that the volume is restricted to.
//!
//! A plane `(p, n)` keeps the points `x` with `(x - p) . n >= 0`: its normal points into the
//! kept half-space (as OpenGL's clip planes and VTK's clip filters without `InsideOut`). A box
//! `[x0, x1] x [y0, y1] x [z0, z1]` is the six planes that keep its inside. The density is
//! `rho(S(x))` inside the region and 0 outside, so a clipped particle set is an exact sample of
//! the clipped volume and the reference renderer integrates only inside it
//! (docs/CONVENTIONS.md item 21).

use crate::error::{Error, Result};
use crate::geometry::{dot, norm, scale, sub, Vec3};

/// One clip plane: keeps `(x - point) . normal >= 0`; `normal` has unit length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    pub point: Vec3,
    pub normal: Vec3,
}

impl Plane {
    /// A plane through `point` keeping the side `normal` points to (any non-zero length).
    pub fn new(point: Vec3, normal: Vec3) -> Result<Self> {
        let l = norm(normal);
        if !(l > 0.0 && l.is_finite() && point.iter().all(|v| v.is_finite())) {
            return Err(Error::Invalid(format!("a clip plane needs a finite point and a non-zero normal, got {point:?}, {normal:?}")));
        }
        Ok(Plane { point, normal: scale(normal, 1.0 / l) })
    }

    /// The signed distance of `x` to the plane, positive on the kept side.
    #[inline]
    pub fn distance(&self, x: Vec3) -> f64 {
        dot(sub(x, self.point), self.normal)
    }
}

/// The kept region: the points on the kept side of every plane (all space when there is none).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClipRegion {
    pub planes: Vec<Plane>,
}

impl ClipRegion {
    pub fn is_empty(&self) -> bool {
        self.planes.is_empty()
    }

    /// Add the six planes keeping the inside of the box `lo..hi`.
    pub fn add_box(&mut self, lo: Vec3, hi: Vec3) -> Result<()> {
        if (0..3).any(|k| !(lo[k] <= hi[k]) || !lo[k].is_finite() || !hi[k].is_finite()) {
            return Err(Error::Invalid(format!("a clip box needs finite min <= max per axis, got {lo:?} .. {hi:?}")));
        }
        for k in 0..3 {
            let mut n = [0.0; 3];
            n[k] = 1.0;
            self.planes.push(Plane::new(lo, n)?);
            n[k] = -1.0;
            self.planes.push(Plane::new(hi, n)?);
        }
        Ok(())
    }

    /// Whether `x` is kept (on the kept side of every plane, boundary included).
    #[inline]
    pub fn contains(&self, x: Vec3) -> bool {
        self.planes.iter().all(|p| p.distance(x) >= 0.0)
    }

    /// The parameters `[t0, t1]` of the line `origin + t dir` inside the region, intersected
    /// with `[t0, t1]` as given; `None` when that part of the line is wholly outside.
    pub fn line_interval(&self, origin: Vec3, dir: Vec3, mut t0: f64, mut t1: f64) -> Option<(f64, f64)> {
        for p in &self.planes {
            // d(t) = d0 + t dn must stay >= 0.
            let (d0, dn) = (p.distance(origin), dot(dir, p.normal));
            if dn == 0.0 {
                if d0 < 0.0 {
                    return None;
                }
            } else if dn > 0.0 {
                t0 = t0.max(-d0 / dn);
            } else {
                t1 = t1.min(-d0 / dn);
            }
        }
        (t0 <= t1).then_some((t0, t1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_keeps_its_inside_and_a_line_crosses_it_where_expected() {
        let mut r = ClipRegion::default();
        r.add_box([0.0, 0.0, 0.0], [1.0, 2.0, 3.0]).unwrap();
        assert!(r.contains([0.5, 1.0, 1.5]) && r.contains([0.0, 0.0, 0.0]));
        assert!(!r.contains([1.1, 1.0, 1.0]) && !r.contains([0.5, -0.01, 1.0]));
        let (a, b) = r.line_interval([-1.0, 1.0, 1.0], [1.0, 0.0, 0.0], f64::NEG_INFINITY, f64::INFINITY).unwrap();
        assert_eq!((a, b), (1.0, 2.0));
        assert!(r.line_interval([-1.0, 5.0, 1.0], [1.0, 0.0, 0.0], -10.0, 10.0).is_none());
        assert!(ClipRegion::default().add_box([1.0; 3], [0.0; 3]).is_err());
        assert!(Plane::new([0.0; 3], [0.0; 3]).is_err());
    }
}
