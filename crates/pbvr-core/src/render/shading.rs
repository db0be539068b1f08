//! Shading (docs/CONVENTIONS.md item 7): a pixel shows its nearest particle's colour, shaded from
//! that particle's scalar and normal. The renderer computes each particle's shaded colour code
//! once, before the depth test (tiles.rs): the same pixel, and codes order the depth ties.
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
    /// The specular table at `x = i / TABLE` for `i = 0..TABLE`, each entry with its step to
    /// the next, `(spec_i, spec_(i+1) - spec_i)`: one 64-bit gather per lane in the 512-bit
    /// path, and the same two numbers for the one-particle path.
    spec: Vec<[f32; 2]>,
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
        let codes: Vec<u64> = colours.table.iter().map(|c| pack(quantise(c[0]), quantise(c[1]), quantise(c[2]))).collect();
        let values: Vec<f32> = (0..=TABLE).map(|i| shading.specular * (i as f32 / TABLE as f32).powf(shading.shininess)).collect();
        let spec = values.windows(2).map(|w| [w[0], w[1] - w[0]]).collect();
        Shader {
            enabled: shading.enabled,
            view_dir,
            colours: codes,
            offset: (-colours.smin * scale) as f32,
            scale: scale as f32,
            ambient: shading.ambient,
            diffuse: shading.diffuse,
            spec,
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
        let channel = code_channel;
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
        // SAFETY: i < TABLE, and the table has TABLE entries.
        let [s0, step] = unsafe { *self.spec.get_unchecked(i as usize) };
        let lit = self.ambient + self.diffuse * ndv;
        let spec = s0 + f * step;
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

    /// [`Shader::codes_portable`] in 16 lanes of 512-bit intrinsics: the same IEEE operations
    /// in the same order (no fused multiply-add; `max`/`min` as [`clamp`]'s selects, NaN
    /// included; truncating conversions), so the same bits. LLVM vectorises the portable loop
    /// only 8 lanes wide (the 64-bit codes and table entries set its width) with twice the
    /// instructions per particle; here the colour map is gathered as packed codes and the
    /// specular table as (entry, step) pairs, one 64-bit gather per 8 lanes each, and the codes
    /// packed at the end.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")] // as simd::level checks
    unsafe fn codes_avx512(&self, scalars: &[f32], normals: &[u32], out: &mut [u64]) {
        use std::arch::x86_64::*;
        let n = scalars.len().min(normals.len()).min(out.len());
        let blocks = n / 16;
        let ps = _mm512_set1_ps;
        let (zero, one) = (ps(0.0), ps(1.0));
        let last = self.colours.len() as i32 - 1;
        let (scale, offset, lastf) = (ps(self.scale), ps(self.offset), ps(last as f32));
        let last1 = _mm512_set1_epi32(last - 1);
        let oct = ps(2.0 / 65535.0);
        let low16 = _mm512_set1_epi32(0xFFFF);
        let abs_mask = _mm512_set1_epi32(0x7FFF_FFFF);
        let sign_mask = _mm512_set1_epi32(i32::MIN);
        let (v0, v1, v2) = (ps(self.view_dir[0]), ps(self.view_dir[1]), ps(self.view_dir[2]));
        let (table, table1) = (ps(TABLE as f32), _mm512_set1_epi32(TABLE as i32 - 1));
        let (ambient, diffuse) = (ps(self.ambient), ps(self.diffuse));
        let (quantum, half, top) = (ps(QUANTUM), ps(0.5), ps(QUANTUM + 0.5));
        let enabled: __mmask16 = if self.enabled { 0xFFFF } else { 0 };
        let abs = |v: __m512| _mm512_castsi512_ps(_mm512_and_si512(_mm512_castps_si512(v), abs_mask));
        // copysign(m, s) for a non-negative m: m with the sign bit of s.
        let with_sign = |m: __m512, s: __m512| _mm512_castsi512_ps(_mm512_or_si512(_mm512_castps_si512(m), _mm512_and_si512(_mm512_castps_si512(s), sign_mask)));
        let clamp = |v: __m512, lo: __m512, hi: __m512| _mm512_min_ps(_mm512_max_ps(v, lo), hi);
        let code_mask = _mm512_set1_epi64(CODE_MASK as i64);
        for k in 0..blocks {
            let at = 16 * k;
            // The inputs stream from memory: fetch their lines 4 KB ahead (a prefetch never
            // faults, wherever it points).
            _mm_prefetch::<_MM_HINT_T0>(scalars.as_ptr().wrapping_add(at + 1024) as *const i8);
            _mm_prefetch::<_MM_HINT_T0>(normals.as_ptr().wrapping_add(at + 1024) as *const i8);
            let s = _mm512_loadu_ps(scalars.as_ptr().add(at));
            let code = _mm512_loadu_si512(normals.as_ptr().add(at) as *const _);
            // Colour map: t = clamp(s scale + offset, 0, N - 1), entry i = min(t, N - 2), f = t - i.
            let t = clamp(_mm512_add_ps(_mm512_mul_ps(s, scale), offset), zero, lastf);
            let i = _mm512_min_epi32(_mm512_cvttps_epi32(t), last1);
            let f = _mm512_sub_ps(t, _mm512_cvtepi32_ps(i));
            // Entries i and i + 1 as packed codes (one 64-bit gather per 8 lanes brings all
            // three channels), unpacked to f32 as `code_channel` does.
            let (ilo, ihi) = (_mm512_castsi512_si256(i), _mm512_extracti64x4_epi64::<1>(i));
            let entries = self.colours.as_ptr() as *const i64;
            let (alo, ahi) = (_mm512_i32gather_epi64::<8>(ilo, entries), _mm512_i32gather_epi64::<8>(ihi, entries));
            let (blo, bhi) = (_mm512_i32gather_epi64::<8>(ilo, entries.add(1)), _mm512_i32gather_epi64::<8>(ihi, entries.add(1)));
            let channel = |lo: __m512i, hi: __m512i, k: i64| {
                let count = _mm_set1_epi64x(k * CODE_BITS as i64);
                let part = |v: __m512i| _mm512_cvtepi64_epi32(_mm512_and_si512(_mm512_srl_epi64(v, count), code_mask));
                let joined = _mm512_inserti64x4::<1>(_mm512_castsi256_si512(part(lo)), part(hi));
                _mm512_mul_ps(_mm512_cvtepi32_ps(joined), ps(1.0 / QUANTUM))
            };
            let lerp = |k: i64| {
                let (a, b) = (channel(alo, ahi, k), channel(blo, bhi, k));
                _mm512_add_ps(a, _mm512_mul_ps(f, _mm512_sub_ps(b, a)))
            };
            let (r, g, b) = (lerp(0), lerp(1), lerp(2));
            // The octahedral normal (particles::octahedral_unit).
            let x = _mm512_sub_ps(_mm512_mul_ps(_mm512_cvtepi32_ps(_mm512_and_si512(code, low16)), oct), one);
            let y = _mm512_sub_ps(_mm512_mul_ps(_mm512_cvtepi32_ps(_mm512_srli_epi32::<16>(code)), oct), one);
            let (ax, ay) = (abs(x), abs(y));
            let z = _mm512_sub_ps(_mm512_sub_ps(one, ax), ay);
            let fold = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(z, zero);
            let x = _mm512_mask_blend_ps(fold, x, with_sign(_mm512_sub_ps(one, ay), x));
            let y = _mm512_mask_blend_ps(fold, y, with_sign(_mm512_sub_ps(one, ax), y));
            let len2 = _mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(x, x), _mm512_mul_ps(y, y)), _mm512_mul_ps(z, z));
            let inv = _mm512_div_ps(one, _mm512_sqrt_ps(len2));
            let (nx, ny, nz) = (_mm512_mul_ps(x, inv), _mm512_mul_ps(y, inv), _mm512_mul_ps(z, inv));
            let ndv = abs(_mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(nx, v0), _mm512_mul_ps(ny, v1)), _mm512_mul_ps(nz, v2)));
            // Shading factors (Shader::factors).
            let tt = _mm512_mul_ps(clamp(ndv, zero, one), table);
            let j = _mm512_min_epu32(_mm512_cvttps_epi32(tt), table1);
            let fj = _mm512_sub_ps(tt, _mm512_cvtepi32_ps(j));
            // Entry j and its step as one 64-bit pair per lane.
            let pairs = self.spec.as_ptr() as *const i64;
            let (jlo, jhi) = (_mm512_castsi512_si256(j), _mm512_extracti64x4_epi64::<1>(j));
            let (plo, phi) = (_mm512_i32gather_epi64::<8>(jlo, pairs), _mm512_i32gather_epi64::<8>(jhi, pairs));
            let half_of = |shift: bool| {
                let part = |v: __m512i| _mm512_cvtepi64_epi32(if shift { _mm512_srli_epi64::<32>(v) } else { v });
                _mm512_castsi512_ps(_mm512_inserti64x4::<1>(_mm512_castsi256_si512(part(plo)), part(phi)))
            };
            let spec = _mm512_add_ps(half_of(false), _mm512_mul_ps(fj, half_of(true)));
            let lit = _mm512_add_ps(ambient, _mm512_mul_ps(diffuse, ndv));
            let shaded = enabled & _mm512_test_epi32_mask(code, code);
            let lit = _mm512_mask_blend_ps(shaded, one, lit);
            let spec = _mm512_maskz_mov_ps(shaded, spec);
            // Shade, clamp, quantise (Shader::shade, quantise).
            let q = |c: __m512| {
                let c = clamp(_mm512_add_ps(_mm512_mul_ps(c, lit), spec), zero, one);
                _mm512_cvttps_epi32(clamp(_mm512_add_ps(_mm512_mul_ps(c, quantum), half), zero, top))
            };
            let (qr, qg, qb) = (q(r), q(g), q(b));
            // Pack (pack): r | g << 21 | b << 42, 8 lanes of 64 bits at a time.
            let wide = |v: __m512i, hi: bool| _mm512_cvtepu32_epi64(if hi { _mm512_extracti64x4_epi64::<1>(v) } else { _mm512_castsi512_si256(v) });
            for (h, hi) in [false, true].into_iter().enumerate() {
                let c = _mm512_or_si512(
                    _mm512_or_si512(wide(qr, hi), _mm512_slli_epi64::<{ CODE_BITS }>(wide(qg, hi))),
                    _mm512_slli_epi64::<{ 2 * CODE_BITS }>(wide(qb, hi)),
                );
                _mm512_storeu_si512(out.as_mut_ptr().add(at + 8 * h) as *mut _, c);
            }
        }
        let rest = 16 * blocks;
        self.codes_portable(&scalars[rest..n], &normals[rest..n], &mut out[rest..n])
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")] // as simd::level checks
    unsafe fn codes_avx2(&self, scalars: &[f32], normals: &[u32], out: &mut [u64]) {
        self.codes_portable(scalars, normals, out)
    }
}

/// Channel `k` of a colour code as a colour value (exact: at most 2^20 quanta).
#[inline(always)]
fn code_channel(e: u64, k: u32) -> f32 {
    ((e >> (k * CODE_BITS)) & CODE_MASK) as i32 as f32 * (1.0 / QUANTUM)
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
        for entries in [2usize, 7, 256] {
            block_codes_equal_single_codes_for(entries);
        }
    }

    fn block_codes_equal_single_codes_for(entries: usize) {
        let d = (entries - 1) as f32;
        let table: Vec<[f32; 3]> = (0..entries).map(|i| [i as f32 / d, 1.0 - i as f32 / d, (i % 3) as f32 / 2.0]).collect();
        let cm = ColourMap { table: &table, smin: -1.0, smax: 2.0 };
        let mut rng = crate::random::Stream::new(9, 9, entries as u32);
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
                assert_eq!(codes[i], shader.code(scalars[i], normals[i]), "particle {i} of {n}, {entries} entries");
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
