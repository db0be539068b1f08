//! The camera, with VTK's conventions so that a ParaView/VTK camera file means the same here.
//!
//! `position`, `focal_point`, `view_up`; perspective with `view_angle` (vertical, degrees) or
//! orthographic with `parallel_scale` (half the image height in world units). View space:
//! `forward = normalize(focal - position)`, `right = normalize(forward x view_up)`,
//! `up = right x forward`; a point's view depth is `z = (p - position) . forward`.
//! Screen space: pixel `(i, j)` covers `[i, i+1] x [j, j+1]`, `i` to the right, `j` downwards
//! (row 0 is the top row of the PNG); the view axis passes through the image centre.
//! Pixels per world unit at depth z: perspective `H / (2 z tan(view_angle / 2))`,
//! orthographic `H / (2 parallel_scale)`.

use crate::error::{Error, Result};
use crate::geometry::{add, cross, dot, norm, normalize, scale, sub, Vec3};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub position: Vec3,
    pub focal_point: Vec3,
    pub view_up: Vec3,
    /// Vertical field of view in degrees (perspective).
    pub view_angle: f64,
    /// Half the viewport height in world units (orthographic).
    pub parallel_scale: f64,
    pub parallel_projection: bool,
}

/// The default vertical field of view (VTK's).
pub const DEFAULT_VIEW_ANGLE: f64 = 30.0;

impl Camera {
    /// The default view of a bounding box: looking down -z at its centre from a distance at
    /// which its bounding sphere (radius r) just fits the view angle, view up +y;
    /// `parallel_scale = r`.
    pub fn framing(lo: Vec3, hi: Vec3, parallel: bool) -> Camera {
        let centre = scale(add(lo, hi), 0.5);
        let centre_size = centre.iter().fold(1.0f64, |m, c| m.max(c.abs()));
        // A bounding sphere of zero radius (one point) still gets a usable view.
        let r = (0.5 * norm(sub(hi, lo))).max(1e-9 * centre_size);
        let half = (DEFAULT_VIEW_ANGLE * 0.5).to_radians();
        let distance = r / half.sin();
        Camera {
            position: add(centre, [0.0, 0.0, distance]),
            focal_point: centre,
            view_up: [0.0, 1.0, 0.0],
            view_angle: DEFAULT_VIEW_ANGLE,
            parallel_scale: r,
            parallel_projection: parallel,
        }
    }

    pub fn validate(&self) -> Result<()> {
        let finite = |v: Vec3| v.iter().all(|c| c.is_finite());
        if !finite(self.position) || !finite(self.focal_point) || !finite(self.view_up) {
            return Err(Error::Invalid("camera vectors must be finite".into()));
        }
        let f = sub(self.focal_point, self.position);
        if norm(f) == 0.0 {
            return Err(Error::Invalid("camera position equals its focal point".into()));
        }
        if norm(cross(f, self.view_up)) <= 1e-12 * norm(f) * norm(self.view_up) {
            return Err(Error::Invalid("camera view_up is parallel to the view direction".into()));
        }
        if self.parallel_projection {
            if !(self.parallel_scale > 0.0 && self.parallel_scale.is_finite()) {
                return Err(Error::Invalid("parallel_scale must be positive".into()));
            }
        } else if !(self.view_angle > 0.0 && self.view_angle < 180.0) {
            return Err(Error::Invalid("view_angle must be in (0, 180) degrees".into()));
        }
        Ok(())
    }

    /// `(right, up, forward)`, orthonormal.
    pub fn basis(&self) -> (Vec3, Vec3, Vec3) {
        let f = normalize(sub(self.focal_point, self.position));
        let r = normalize(cross(f, self.view_up));
        let u = cross(r, f);
        (r, u, f)
    }

    /// Rotate the position about the view-up axis through the focal point (VTK's Azimuth).
    pub fn azimuth(&mut self, degrees: f64) {
        let (_, u, _) = self.basis();
        self.position = add(self.focal_point, rotate(sub(self.position, self.focal_point), u, degrees));
    }

    /// Rotate the position about the right axis through the focal point (VTK's Elevation),
    /// then make view-up orthogonal to the new view direction.
    pub fn elevation(&mut self, degrees: f64) {
        let (r, _, _) = self.basis();
        let rel = rotate(sub(self.position, self.focal_point), r, -degrees);
        self.position = add(self.focal_point, rel);
        let up = rotate(self.view_up, r, -degrees);
        self.view_up = up;
        let (_, u, _) = self.basis();
        self.view_up = u;
    }

    /// Magnify by exactly `factor`: `parallel_scale / factor` (orthographic) or
    /// `tan(view_angle / 2) / factor` (perspective; VTK's Zoom divides the angle itself).
    pub fn zoom(&mut self, factor: f64) {
        if self.parallel_projection {
            self.parallel_scale /= factor;
        } else {
            let half = (self.view_angle * 0.5).to_radians();
            self.view_angle = 2.0 * (half.tan() / factor).atan().to_degrees();
        }
    }

    /// Pixels per world unit at view depth `z` for an image `height` pixels high.
    pub fn pixels_per_unit(&self, z: f64, height: u32) -> f64 {
        if self.parallel_projection {
            height as f64 / (2.0 * self.parallel_scale)
        } else {
            height as f64 / (2.0 * z * (self.view_angle * 0.5).to_radians().tan())
        }
    }

    /// The world size of one pixel at point `p` (docs/CONVENTIONS.md item 7 takes the default
    /// particle size from this at the mesh centre in the default view).
    pub fn pixel_width_at(&self, p: Vec3, height: u32) -> f64 {
        let (_, _, f) = self.basis();
        1.0 / self.pixels_per_unit(dot(sub(p, self.position), f), height)
    }
}

/// Rotate `v` about unit axis `k` by `degrees` (Rodrigues).
fn rotate(v: Vec3, k: Vec3, degrees: f64) -> Vec3 {
    let k = normalize(k);
    let (s, c) = degrees.to_radians().sin_cos();
    add(add(scale(v, c), scale(cross(k, v), s)), scale(k, dot(k, v) * (1.0 - c)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn framing_fits_the_bounding_sphere() {
        let cam = Camera::framing([0.0, 0.0, 0.0], [2.0, 2.0, 2.0], false);
        let r = 3f64.sqrt();
        let d = norm(sub(cam.position, cam.focal_point));
        assert!((r / d - (15f64).to_radians().sin()).abs() < 1e-12);
        let w = cam.pixel_width_at(cam.focal_point, 512);
        assert!((w - 2.0 * d * (15f64).to_radians().tan() / 512.0).abs() < 1e-12);
    }

    #[test]
    fn azimuth_and_elevation_rotate_about_the_focal_point() {
        let mut cam = Camera::framing([-1.0; 3], [1.0; 3], false);
        let d = norm(sub(cam.position, cam.focal_point));
        cam.azimuth(90.0);
        assert!((cam.position[0] - d).abs() < 1e-9 && cam.position[2].abs() < 1e-9);
        let mut cam = Camera::framing([-1.0; 3], [1.0; 3], false);
        cam.elevation(90.0);
        assert!((cam.position[1] - d).abs() < 1e-9, "{:?}", cam.position);
        assert!(dot(cam.view_up, normalize(sub(cam.focal_point, cam.position))).abs() < 1e-9);
    }

    #[test]
    fn zoom_scales_pixels_per_unit() {
        for parallel in [false, true] {
            let mut cam = Camera::framing([-1.0; 3], [1.0; 3], parallel);
            let before = cam.pixels_per_unit(3.0, 100);
            cam.zoom(2.0);
            assert!((cam.pixels_per_unit(3.0, 100) / before - 2.0).abs() < 1e-12);
        }
    }
}
