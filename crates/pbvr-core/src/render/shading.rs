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

use super::{clamp, ColourMap};
use crate::particles::decode_normal;

/// Entries of the shading tables over |n.v| in [0, 1].
const TABLE: usize = 1024;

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

/// A [`Shading`] prepared for one view: the factors `k_a + k_d x` and `k_s x^shininess` are
/// tabulated over `x = |n.v|` (linear between 1024 entries; error below 1e-4 for shininess
/// up to 100), which keeps `powf` out of the per-pixel loop.
pub(crate) struct Shader {
    enabled: bool,
    view_dir: [f32; 3],
    lit: Box<[f32; TABLE + 1]>,
    spec: Box<[f32; TABLE + 1]>,
    /// The colour map and `t = (s - smin) (N - 1) / (smax - smin)` as one multiply-add.
    colours: Vec<[f32; 3]>,
    offset: f32,
    scale: f32,
}

impl Shader {
    pub(crate) fn new(shading: &Shading, view_dir: [f32; 3], colours: &ColourMap) -> Self {
        let scale = (colours.table.len() - 1) as f64 / (colours.smax - colours.smin);
        Shader {
            enabled: shading.enabled,
            view_dir,
            colours: colours.table.to_vec(),
            offset: (-colours.smin * scale) as f32,
            scale: scale as f32,
            lit: Box::new(std::array::from_fn(|i| shading.ambient + shading.diffuse * (i as f32 / TABLE as f32))),
            spec: Box::new(std::array::from_fn(|i| shading.specular * (i as f32 / TABLE as f32).powf(shading.shininess))),
        }
    }

    /// The colour map at scalar `s`, linear between table entries.
    #[inline]
    pub(crate) fn colour(&self, s: f32) -> [f32; 3] {
        let last = (self.colours.len() - 1) as f32;
        // max/min map NaN to 0, so the unchecked conversion below is in range.
        let t = clamp(s * self.scale + self.offset, 0.0, last);
        // SAFETY: t is finite and in [0, N - 1].
        let i = (unsafe { t.to_int_unchecked::<u32>() } as usize).min(self.colours.len() - 2);
        let f = t - i as f32;
        let (a, b) = (self.colours[i], self.colours[i + 1]);
        [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])]
    }

    /// The shaded colour, clamped to [0, 1].
    #[inline]
    pub(crate) fn shade(&self, c: [f32; 3], normal: u32) -> [f32; 3] {
        let clamp01 = |c: [f32; 3]| [clamp(c[0], 0.0, 1.0), clamp(c[1], 0.0, 1.0), clamp(c[2], 0.0, 1.0)];
        if !self.enabled {
            return clamp01(c);
        }
        let Some(n) = decode_normal(normal) else { return clamp01(c) };
        let v = self.view_dir;
        let x = clamp((n[0] * v[0] + n[1] * v[1] + n[2] * v[2]).abs(), 0.0, 1.0) * TABLE as f32;
        // SAFETY: x is finite and in [0, TABLE].
        let i = (unsafe { x.to_int_unchecked::<u32>() } as usize).min(TABLE - 1);
        let f = x - i as f32;
        let lit = self.lit[i] + f * (self.lit[i + 1] - self.lit[i]);
        let spec = self.spec[i] + f * (self.spec[i + 1] - self.spec[i]);
        clamp01([c[0] * lit + spec, c[1] * lit + spec, c[2] * lit + spec])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tabulated_shading_matches_the_formula() {
        let s = Shading::default();
        let table = [[0.0f32; 3], [1.0; 3]];
        let cm = ColourMap { table: &table, smin: 0.0, smax: 1.0 };
        let shader = Shader::new(&s, [0.0, 0.0, 1.0], &cm);
        let mut rng = crate::random::Stream::new(3, 3, 3);
        for _ in 0..2000 {
            let g = [rng.uniform() - 0.5, rng.uniform() - 0.5, rng.uniform() - 0.5];
            let code = crate::particles::encode_normal(g);
            let c = [0.2, 0.5, 0.9];
            let exact = s.shade(c, code, [0.0, 0.0, 1.0]);
            let got = shader.shade(c, code);
            for k in 0..3 {
                assert!((exact[k].clamp(0.0, 1.0) - got[k]).abs() < 2e-4, "{exact:?} {got:?}");
            }
        }
        assert_eq!(Shader::new(&Shading::off(), [0.0, 0.0, 1.0], &cm).shade([0.3, 0.4, 0.5], 77), [0.3, 0.4, 0.5]);
        for s in [-1.0f32, 0.0, 0.25, 0.5, 1.0, 2.0] {
            let c = shader.colour(s);
            assert!((c[0] - s.clamp(0.0, 1.0)).abs() < 1e-6, "{s}: {c:?}");
        }
    }
}
