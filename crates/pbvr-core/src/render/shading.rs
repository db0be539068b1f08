//! Deferred shading of a pixel's nearest particle (docs/CONVENTIONS.md item 8).
//!
//! Two-sided Lambert plus Blinn-Phong with a headlight: the light and the eye both lie along
//! the view direction v, so the half vector is v and
//!
//! ```text
//! c' = c (k_a + k_d |n.v|) + k_s |n.v|^shininess     (white highlight), clamped to [0, 1]
//! ```
//!
//! A particle without a normal (zero gradient, or a cell field) shows its unshaded colour c.

use crate::particles::decode_normal;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shading {
    pub enabled: bool,
    pub ambient: f32,
    pub diffuse: f32,
    pub specular: f32,
    pub shininess: f32,
}

impl Default for Shading {
    fn default() -> Self {
        Shading { enabled: true, ambient: 0.3, diffuse: 0.7, specular: 0.2, shininess: 20.0 }
    }
}

impl Shading {
    pub fn off() -> Self {
        Shading { enabled: false, ..Shading::default() }
    }

    #[inline]
    pub fn shade(&self, c: [f32; 3], normal: u32, view_dir: [f32; 3]) -> [f32; 3] {
        if !self.enabled {
            return c;
        }
        let Some(n) = decode_normal(normal) else { return c };
        let ndv = (n[0] * view_dir[0] + n[1] * view_dir[1] + n[2] * view_dir[2]).abs();
        let lit = self.ambient + self.diffuse * ndv;
        let spec = self.specular * ndv.powf(self.shininess);
        [c[0] * lit + spec, c[1] * lit + spec, c[2] * lit + spec]
    }
}
