//! World to screen: view depth, projected centre and footprint side (docs/CONVENTIONS.md
//! item 3), in f32 like the particle positions (the subtraction of the camera position loses
//! no more than the positions' own rounding).

use super::ceil_clamped;
use crate::camera::Camera;
use crate::geometry::{norm, sub};

/// The largest footprint side in pixels: perspective views clip particles nearer than the
/// depth where it is reached (a near plane); orthographic views refuse larger footprints.
pub const MAX_FOOTPRINT: f32 = 64.0;

/// The view depth below which nothing is drawn: for perspective views, where footprints of
/// size `sigma` would exceed [`MAX_FOOTPRINT`] pixels, or 1e-4 of the focal distance,
/// whichever is farther; `-inf` for orthographic views.
pub(crate) fn near_plane(camera: &Camera, height: u32, sigma: f64) -> f64 {
    if camera.parallel_projection {
        return f64::NEG_INFINITY;
    }
    let distance = norm(sub(camera.focal_point, camera.position));
    (1e-4 * distance).max(sigma * camera.pixels_per_unit(1.0, height) / MAX_FOOTPRINT as f64)
}

/// Projection of world points to the screen in f32 (particle positions are f32).
#[derive(Clone, Copy)]
pub(crate) struct Projector {
    origin: [f32; 3],
    right: [f32; 3],
    up: [f32; 3],
    pub(crate) forward: [f32; 3],
    half_w: f32,
    half_h: f32,
    /// Orthographic: pixels per unit; perspective: pixels per unit at depth 1.
    k: f32,
    perspective: bool,
    near: f32,
    sigma: f32,
}

impl Projector {
    pub(crate) fn new(camera: &Camera, width: u32, height: u32, sigma: f64) -> Self {
        let (r, u, f) = camera.basis();
        let c = |v: [f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
        let perspective = !camera.parallel_projection;
        Projector {
            origin: c(camera.position),
            right: c(r),
            up: c(u),
            forward: c(f),
            half_w: width as f32 * 0.5,
            half_h: height as f32 * 0.5,
            k: if perspective { camera.pixels_per_unit(1.0, height) as f32 } else { camera.pixels_per_unit(0.0, height) as f32 },
            perspective,
            // Near clipping plane: where footprints would exceed MAX_FOOTPRINT pixels (or at
            // 1e-4 of the focal distance, whichever is farther).
            near: near_plane(camera, height, sigma) as f32,
            sigma: sigma as f32,
        }
    }

    /// The footprint of a particle in a `w x h` frame, `[x0, x1) x [y0, y1)` (docs/CONVENTIONS.md
    /// item 3: the pixels whose centres lie in `[cx - w/2, cx + w/2)`, i.e. columns
    /// `ceil(cx - w/2 - 1/2) .. ceil(cx + w/2 - 1/2)`), empty (`x1 = 0`) where the particle is not
    /// visible, and its depth as bits (`z > 0` where visible, so they order like the value).
    /// Branch-free, for SIMD loops; both rasterisers use it.
    #[inline(always)]
    pub(crate) fn footprint(&self, p: [f32; 3], w: i32, h: i32) -> ([u32; 4], u32) {
        let (cx, cy, z, side, visible) = self.project_lanes(p);
        let half = 0.5 * side;
        let x0 = ceil_clamped(cx - half - 0.5, 0, w) as u32;
        let x1 = ceil_clamped(cx + half - 0.5, 0, w) as u32;
        let y0 = ceil_clamped(cy - half - 0.5, 0, h) as u32;
        let y1 = ceil_clamped(cy + half - 0.5, 0, h) as u32;
        ([x0, if visible { x1 } else { 0 }, y0, y1], z.to_bits())
    }

    /// `(cx, cy, depth, w, visible)` of a particle (`visible`: in front of the near plane),
    /// without a branch (for SIMD loops): the values are meaningless (possibly infinite or
    /// NaN) where `visible` is false.
    #[inline(always)]
    pub(crate) fn project_lanes(&self, p: [f32; 3]) -> (f32, f32, f32, f32, bool) {
        let d = [p[0] - self.origin[0], p[1] - self.origin[1], p[2] - self.origin[2]];
        let dot = |a: [f32; 3]| a[0] * d[0] + a[1] * d[1] + a[2] * d[2];
        let z = dot(self.forward);
        let ppu = if self.perspective { self.k / z } else { self.k };
        (self.half_w + dot(self.right) * ppu, self.half_h - dot(self.up) * ppu, z, self.sigma * ppu, z > self.near)
    }
}
