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

use super::{clamp, quantise, ColourMap, QUANTUM};
use crate::particles::{decode_normal, octahedral_unit, NO_NORMAL};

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

/// A [`Shading`] prepared for one view: the specular factor `k_s x^shininess` is tabulated
/// over `x = |n.v|` (linear between 1024 entries; error below 1e-4 for shininess up to 100),
/// which keeps `powf` out of the per-particle loop.
pub(crate) struct Shader {
    enabled: bool,
    view_dir: [f32; 3],
    ambient: f32,
    diffuse: f32,
    spec: Box<[f32; TABLE + 1]>,
    /// The colour map, each entry packed like a colour code (three channels of 2^-20 in one
    /// u64: one SIMD gather per entry instead of three), and `t = (s - smin) (N - 1) /
    /// (smax - smin)` as one multiply-add.
    colours: Vec<u64>,
    offset: f32,
    scale: f32,
}

impl Shader {
    pub(crate) fn new(shading: &Shading, view_dir: [f32; 3], colours: &ColourMap) -> Self {
        let scale = (colours.table.len() - 1) as f64 / (colours.smax - colours.smin);
        Shader {
            enabled: shading.enabled,
            view_dir,
            colours: colours.table.iter().map(|c| pack(quantise(c[0]), quantise(c[1]), quantise(c[2]))).collect(),
            offset: (-colours.smin * scale) as f32,
            scale: scale as f32,
            ambient: shading.ambient,
            diffuse: shading.diffuse,
            spec: Box::new(std::array::from_fn(|i| shading.specular * (i as f32 / TABLE as f32).powf(shading.shininess))),
        }
    }

    /// The colour map at scalar `s`, linear between table entries.
    #[inline(always)]
    pub(crate) fn colour(&self, s: f32) -> [f32; 3] {
        // 32-bit index arithmetic throughout (cheaper SIMD gathers than 64-bit).
        let last = self.colours.len() as u32 - 1;
        // The clamp maps NaN to 0, so the unchecked conversion below is in range.
        let t = clamp(s * self.scale + self.offset, 0.0, last as f32);
        // SAFETY: t is finite and in [0, N - 1].
        let i = unsafe { t.to_int_unchecked::<i32>() }.min(last as i32 - 1);
        let f = t - i as f32;
        // A signed 32-bit offset, which SIMD gathers take as it is (no widening).
        let p = self.colours.as_ptr();
        // SAFETY: 0 <= i <= N - 2, so entries i and i + 1 are in the table.
        let (a, b) = unsafe { (*p.offset(i as isize), *p.offset(i as isize + 1)) };
        let channel = |e: u64, k: u32| ((e >> (k * CODE_BITS)) & CODE_MASK) as i32 as f32 * (1.0 / QUANTUM);
        let (a, b) = ([channel(a, 0), channel(a, 1), channel(a, 2)], [channel(b, 0), channel(b, 1), channel(b, 2)]);
        [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])]
    }

    /// The factors `(k_a + k_d x, k_s x^shininess)` at `x = |n.v|` for a normal code, or
    /// `(1, 0)` (unshaded) without shading or without a normal. Branch-free, so that a block
    /// of particles vectorises.
    #[inline(always)]
    fn factors(&self, normal: u32) -> (f32, f32) {
        let n = octahedral_unit(normal);
        let v = self.view_dir;
        let ndv = (n[0] * v[0] + n[1] * v[1] + n[2] * v[2]).abs();
        let t = clamp(ndv, 0.0, 1.0) * TABLE as f32;
        // SAFETY: t is finite and in [0, TABLE].
        let i = (unsafe { t.to_int_unchecked::<i32>() } as u32).min(TABLE as u32 - 1);
        let f = t - i as f32;
        // SAFETY: i + 1 <= TABLE, and the table has TABLE + 1 entries.
        let (s0, s1) = unsafe { (*self.spec.get_unchecked(i as usize), *self.spec.get_unchecked(i as usize + 1)) };
        let lit = self.ambient + self.diffuse * ndv;
        let spec = s0 + f * (s1 - s0);
        let shaded = self.enabled & (normal != NO_NORMAL);
        (if shaded { lit } else { 1.0 }, if shaded { spec } else { 0.0 })
    }

    /// The shaded colour, clamped to [0, 1].
    #[inline(always)]
    pub(crate) fn shade(&self, c: [f32; 3], normal: u32) -> [f32; 3] {
        let (lit, spec) = self.factors(normal);
        [clamp(c[0] * lit + spec, 0.0, 1.0), clamp(c[1] * lit + spec, 0.0, 1.0), clamp(c[2] * lit + spec, 0.0, 1.0)]
    }

    /// The shaded colour of a particle as a colour code (see [`pack`]).
    #[inline(always)]
    pub(crate) fn code(&self, scalar: f32, normal: u32) -> u64 {
        let [r, g, b] = self.shade(self.colour(scalar), normal);
        pack(quantise(r), quantise(g), quantise(b))
    }

    /// [`Shader::code`] of each particle of a block, with the widest SIMD the CPU has (the
    /// same bits on every path: only IEEE operations without contraction are used).
    pub(crate) fn codes(&self, scalars: &[f32], normals: &[u32], out: &mut [u64]) {
        match crate::simd::level() {
            // SAFETY: level() found the features the wrappers are compiled for.
            #[cfg(target_arch = "x86_64")]
            crate::simd::Level::Avx512 => unsafe { self.codes_avx512(scalars, normals, out) },
            #[cfg(target_arch = "x86_64")]
            crate::simd::Level::Avx2 => unsafe { self.codes_avx2(scalars, normals, out) },
            _ => self.codes_portable(scalars, normals, out),
        }
    }

    #[inline(always)]
    fn codes_portable(&self, scalars: &[f32], normals: &[u32], out: &mut [u64]) {
        for ((o, &s), &n) in out.iter_mut().zip(scalars).zip(normals) {
            *o = self.code(s, n);
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")] // as simd::level checks
    unsafe fn codes_avx512(&self, scalars: &[f32], normals: &[u32], out: &mut [u64]) {
        self.codes_portable(scalars, normals, out)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")] // as simd::level checks
    unsafe fn codes_avx2(&self, scalars: &[f32], normals: &[u32], out: &mut [u64]) {
        self.codes_portable(scalars, normals, out)
    }
}

/// Bits per channel of a colour code.
const CODE_BITS: u32 = 21;
const CODE_MASK: u64 = (1 << CODE_BITS) - 1;

/// A shaded colour as one integer: three quantised channels (each at most 2^20, in 21 bits),
/// red in the low bits. Codes order colours totally, which the Z-buffers use to break depth
/// ties independently of the particle order.
#[inline(always)]
pub(crate) fn pack(r: u32, g: u32, b: u32) -> u64 {
    r as u64 | (g as u64) << CODE_BITS | (b as u64) << (2 * CODE_BITS)
}

/// The channels of a colour code.
#[inline(always)]
pub(crate) fn unpack(code: u64) -> [u32; 3] {
    [(code & CODE_MASK) as u32, ((code >> CODE_BITS) & CODE_MASK) as u32, (code >> (2 * CODE_BITS)) as u32]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The SIMD block path gives the bits of the one-particle path, NaN, out-of-range
    /// scalars and missing normals included, with shading on and off.
    #[test]
    fn block_codes_equal_single_codes() {
        let table: Vec<[f32; 3]> = (0..7).map(|i| [i as f32 / 6.0, 1.0 - i as f32 / 6.0, (i % 3) as f32 / 2.0]).collect();
        let cm = ColourMap { table: &table, smin: -1.0, smax: 2.0 };
        let mut rng = crate::random::Stream::new(9, 9, 9);
        let n = 1000;
        let mut scalars: Vec<f32> = (0..n).map(|_| (rng.uniform() * 5.0 - 2.0) as f32).collect();
        let mut normals: Vec<u32> = (0..n).map(|_| rng.next_u32()).collect();
        scalars[3] = f32::NAN;
        scalars[4] = f32::INFINITY;
        scalars[5] = f32::NEG_INFINITY;
        normals[6] = NO_NORMAL;
        normals[7] = 0xFFFF_FFFF;
        for shading in [Shading::default(), Shading::off(), Shading { specular: 0.9, shininess: 3.0, ..Shading::default() }] {
            let shader = Shader::new(&shading, [0.6, -0.48, 0.64], &cm);
            let mut codes = vec![0u64; n];
            shader.codes(&scalars, &normals, &mut codes);
            for i in 0..n {
                assert_eq!(codes[i], shader.code(scalars[i], normals[i]), "particle {i}");
                let [r, g, b] = unpack(codes[i]);
                assert!(r <= 1 << 20 && g <= 1 << 20 && b <= 1 << 20);
            }
        }
    }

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
        assert_eq!(shader.shade([0.3, 0.4, 0.5], NO_NORMAL), [0.3, 0.4, 0.5]);
        for s in [-1.0f32, 0.0, 0.25, 0.5, 1.0, 2.0] {
            let c = shader.colour(s);
            assert!((c[0] - s.clamp(0.0, 1.0)).abs() < 1e-6, "{s}: {c:?}");
        }
    }
}
