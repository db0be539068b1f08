//! Transfer-function edits without resampling, exactly (docs/CONVENTIONS.md item 18).
//!
//! A `poisson` set of density `rho` is, member by member, an inhomogeneous Poisson process of
//! intensity `rho(S(x))`, and every particle keeps its scalar `s = S(x)`. For a new density
//! `rho'` on the same table (same scalar range, particle size and unit distance):
//!
//! ```text
//! thinning:  keep each particle with probability  min(rho'(s), rho(s)) / rho(s)
//!            -> a Poisson process of intensity min(rho', rho)          (independent thinning)
//! top-up:    sample (rho' - rho)+ in the cells whose interval meets it, from streams
//!            independent of the set's, and add it to each member
//!            -> min(rho', rho) + (rho' - rho)+ = rho'                  (superposition)
//! ```
//!
//! Random numbers, all Philox4x32-10 ([`crate::random`]), keyed so that the result depends
//! neither on the thread count nor on the order the particles are visited in, nor on which
//! members a call holds (a set of members `a..b` edits to that slice of the whole set's edit):
//!
//! ```text
//! edit         a 64-bit digest naming the edit in the set's history (the caller's; the
//!              Python package chains BLAKE2b digests of the opacity tables, see item 18)
//! K_thin       = words 0, 1 of philox([edit lo, edit hi, THIN, 0], key = seed)
//! K_top        = words 0, 1 of philox([edit lo, edit hi, TOP_UP, 0], key = seed)
//! K_m          = words 0, 1 of philox([m, 0, MEMBER, 0], key = K_thin)     per member m
//! u(particle)  = (word 0 of philox([bits x, bits y, bits z, bits s], key = K_m) + 1/2) 2^-32
//!              kept if rho' >= rho at both entries of its table cell (then on all of it),
//!              else if u rho(s) < rho'(s)
//! top-up       the poisson sampler with seed K_top (streams (K_top, cell id, 2^31 | group))
//! ```
//!
//! The thinning number is a function of the particle's own bits: independent of the process
//! that placed it (another key), and the same every time the same edit is applied to it. A
//! second edit of the result must use another `edit` (a chained digest does), or its
//! thinning would reuse the first one's numbers.
//!
//! Clipping and colours: the thinning keeps a subset, so a clipped set stays clipped; the
//! top-up samples with the set's options, clip region included, so it drops the particles
//! outside as the set's sampling did. A set's colour values (a colour field) move with their
//! particles, and the top-up evaluates them for its new particles (the mesh view then carries
//! the colour field).

use std::time::Instant;

use rayon::prelude::*;

use super::{sample_with, CellTable, MemberRange, Sampler, SamplingOptions, SamplingStats, ScalarBounds};
use crate::density::DensityFunction;
use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::particles::{ParticleSet, ParticleView};
use crate::random::{philox4x32_10, unit, Lanes};

/// Stream words of the derived keys (no sampler's: member words stay below the repetition
/// cap, group words have bit 31 set).
const THIN: u32 = 0x7448_494E; // "tHIN"
const TOP_UP: u32 = 0x7455_5021; // "tUP!"
const MEMBER: u32 = 0x744D_4252; // "tMBR"

/// Particles per work item of the thinning.
const BLOCK: usize = 1 << 14;

fn key(seed: u64) -> [u32; 2] {
    [seed as u32, (seed >> 32) as u32]
}

fn derive(seed: u64, ctr: [u32; 4]) -> u64 {
    let w = philox4x32_10(ctr, key(seed));
    w[0] as u64 | (w[1] as u64) << 32
}

/// The keys of edit `edit` of a set sampled with `seed`: `(K_thin, K_top)` (module notes).
pub fn edit_keys(seed: u64, edit: u64) -> (u64, u64) {
    let (lo, hi) = (edit as u32, (edit >> 32) as u32);
    (derive(seed, [lo, hi, THIN, 0]), derive(seed, [lo, hi, TOP_UP, 0]))
}

/// The thinning key of member `m` (its ensemble index).
pub fn member_key(thin: u64, m: u32) -> u64 {
    derive(thin, [m, 0, MEMBER, 0])
}

/// The thinning number of a particle of the member whose key is `member_key`.
#[inline]
pub fn thinning_uniform(member_key: u64, position: [f32; 3], scalar: f32) -> f64 {
    unit(philox4x32_10([position[0].to_bits(), position[1].to_bits(), position[2].to_bits(), scalar.to_bits()], key(member_key))[0])
}

/// What an edit did.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReuseStats {
    pub kept: u64,
    pub dropped: u64,
    pub added: u64,
    /// Thinning, top-up sampling, and assembling the new arrays (seconds).
    pub thin_seconds: f64,
    pub top_up_seconds: f64,
    pub assemble_seconds: f64,
    /// The top-up pass's sampling stats (zero when nothing was added).
    pub top_up: SamplingStats,
}

/// The rates of a thinning from `old` to `new` (both on one table): per table cell (between
/// entries `i` and `i + 1`) the coefficients `old_i, old_{i+1} - old_i, new_i,
/// new_{i+1} - new_i` (both densities at a scalar computed as [`DensityFunction::rho`]
/// computes them: the same operations, the same bits), and whether the cell lowers the
/// density (`new < old` at one of its entries; elsewhere `new >= old` on the whole cell, both
/// being linear on it, and every particle stays).
struct Rates {
    cols: [Vec<f64>; 4],
    lowering: Vec<u32>,
    /// The first and the last lowering cell (none: nothing is dropped).
    hull: Option<(u32, u32)>,
    /// Scalars outside `[lo, hi]` (half a table cell beyond the hull, rounded outwards) are
    /// in cells that do not lower the density.
    near: (f32, f32),
    smin: f64,
    per_unit: f64,
    top: f64,
}

impl Rates {
    fn new(old: &DensityFunction, new: &DensityFunction) -> Self {
        let (a, b) = (old.entries(), new.entries());
        let cells = a.len() - 1;
        let cols = [
            (0..cells).map(|i| a[i]).collect(),
            (0..cells).map(|i| a[i + 1] - a[i]).collect(),
            (0..cells).map(|i| b[i]).collect(),
            (0..cells).map(|i| b[i + 1] - b[i]).collect(),
        ];
        let lowering: Vec<u32> = (0..cells).map(|i| u32::from(b[i] < a[i] || b[i + 1] < a[i + 1])).collect();
        let first = lowering.iter().position(|&l| l != 0);
        let last = lowering.iter().rposition(|&l| l != 0);
        let (smin, smax) = old.scalar_range();
        let per_unit = cells as f64 / (smax - smin);
        let hull = first.zip(last).map(|(f, l)| (f as u32, l as u32));
        // Below cell 0 and above the last cell the scalars clamp into them.
        let near = hull.map_or((0.0, 0.0), |(f, l)| {
            let lo = if f == 0 { f32::NEG_INFINITY } else { ((smin + (f as f64 - 0.5) / per_unit) as f32).next_down() };
            let hi = if l as usize == cells - 1 { f32::INFINITY } else { ((smin + (l as f64 + 1.5) / per_unit) as f32).next_up() };
            (lo, hi)
        });
        Rates { cols, lowering, hull, near, smin, per_unit, top: cells as f64 }
    }

    /// The table cell of `s` and the fraction within it (as [`DensityFunction::rho`] finds
    /// them; clamps as selects, the same for every scalar that is a number).
    #[inline(always)]
    fn cell(&self, s: f32) -> (u32, f64) {
        let p = (s as f64 - self.smin) * self.per_unit;
        let p = if p > 0.0 { p } else { 0.0 };
        let p = if p < self.top { p } else { self.top };
        let i = (p as u32).min(self.lowering.len() as u32 - 1);
        (i, p - i as f64)
    }

    /// `(rho(s), rho'(s))` in cell `i` at fraction `f`.
    #[inline(always)]
    fn at(&self, i: u32, f: f64) -> (f64, f64) {
        let i = i as usize;
        let [a0, a1, b0, b1] = &self.cols;
        ((a0[i] + f * a1[i]).max(0.0), (b0[i] + f * b1[i]).max(0.0))
    }
}

/// Per-thread scratch of the thinning.
#[derive(Default)]
struct Scratch {
    cell: Vec<u32>,
    old: Vec<f64>,
    new: Vec<f64>,
    lanes: Lanes,
    idx: Vec<u32>,
}

/// The keep bits (`mask[i / 64] >> (i % 64)`) of the particles `positions`, `scalars` of the
/// member whose thinning key is `key`: kept if their table cell does not lower the density,
/// else if `u rho(s) < rho'(s)` with `u` the particle's thinning number (probability
/// `min(1, rho'(s) / rho(s))`). Returns the count kept.
fn marks(rates: &Rates, key: u64, positions: &[[f32; 3]], scalars: &[f32], s: &mut Scratch, mask: &mut Vec<u64>) -> usize {
    let n = scalars.len();
    mask.clear();
    mask.resize(n.div_ceil(64), 0);
    if rates.hull.is_none() {
        fill_ones(mask, n);
        return n;
    }
    let level = crate::simd::level();
    // SAFETY (all the wrappers below): level() found the features they are compiled for.
    let near = match level {
        #[cfg(target_arch = "x86_64")]
        crate::simd::Level::Avx512 => unsafe { count_near_avx512(scalars, rates.near) },
        #[cfg(target_arch = "x86_64")]
        crate::simd::Level::Avx2 => unsafe { count_near_avx2(scalars, rates.near) },
        _ => count_near(scalars, rates.near),
    };
    if near == 0 {
        fill_ones(mask, n);
        return n;
    }
    let Scratch { cell, old, new, lanes, idx } = s;
    if 4 * near >= n {
        // Many near lowering cells: every particle's densities and number, in lanes.
        cell.resize(n, 0);
        new.resize(n, 0.0);
        old.resize(n, 0.0);
        match level {
            #[cfg(target_arch = "x86_64")]
            crate::simd::Level::Avx512 => unsafe { cells_avx512(rates, scalars, cell, new) },
            #[cfg(target_arch = "x86_64")]
            crate::simd::Level::Avx2 => unsafe { cells_avx2(rates, scalars, cell, new) },
            _ => cells(rates, scalars, cell, new),
        }
        lookups_on(level, rates, cell, old, new);
        counters_on(level, positions, scalars, lanes);
        lanes.philox(key);
        let words = &lanes.c[0][..n];
        match level {
            #[cfg(target_arch = "x86_64")]
            crate::simd::Level::Avx512 => unsafe { keep_bits_avx512(rates, cell, old, new, words, mask) },
            #[cfg(target_arch = "x86_64")]
            crate::simd::Level::Avx2 => unsafe { keep_bits_avx2(rates, cell, old, new, words, mask) },
            _ => keep_bits(rates, cell, old, new, words, mask),
        }
    } else {
        // A few: theirs only (those in lowering cells).
        fill_ones(mask, n);
        idx.clear();
        cell.clear();
        new.clear();
        let (lo, hi) = rates.near;
        for (i, &v) in scalars.iter().enumerate() {
            if v >= lo && v <= hi {
                let (c, f) = rates.cell(v);
                if rates.lowering[c as usize] != 0 {
                    idx.push(i as u32);
                    cell.push(c);
                    new.push(f);
                }
            }
        }
        lanes.resize(idx.len());
        for (j, &i) in idx.iter().enumerate() {
            let (p, v) = (positions[i as usize], scalars[i as usize]);
            lanes.set(j, [p[0].to_bits(), p[1].to_bits(), p[2].to_bits(), v.to_bits()]);
        }
        lanes.philox(key);
        for (j, &i) in idx.iter().enumerate() {
            let i = i as usize;
            let (o, w) = rates.at(cell[j], new[j]);
            if unit(lanes.c[0][j]) * o >= w {
                mask[i / 64] &= !(1u64 << (i % 64));
            }
        }
    }
    mask.iter().map(|w| w.count_ones() as usize).sum()
}

fn fill_ones(mask: &mut [u64], n: usize) {
    for (w, word) in mask.iter_mut().enumerate() {
        let bits = (n - 64 * w).min(64);
        *word = if bits == 64 { u64::MAX } else { (1u64 << bits) - 1 };
    }
}

/// The table cell and fraction of every scalar (the fraction into `frac`). Written for the
/// vectoriser.
#[inline(always)]
fn cells(rates: &Rates, scalars: &[f32], cell: &mut [u32], frac: &mut [f64]) {
    for ((&v, c), f) in scalars.iter().zip(cell.iter_mut()).zip(frac.iter_mut()) {
        let (i, x) = rates.cell(v);
        *c = i;
        *f = x;
    }
}

/// How many scalars lie in `[lo, hi]`.
#[inline(always)]
fn count_near(scalars: &[f32], (lo, hi): (f32, f32)) -> usize {
    scalars.iter().map(|&v| u32::from(v >= lo && v <= hi)).sum::<u32>() as usize
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")] // as simd::level checks
unsafe fn count_near_avx512(scalars: &[f32], near: (f32, f32)) -> usize {
    count_near(scalars, near)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")] // as simd::level checks
unsafe fn count_near_avx2(scalars: &[f32], near: (f32, f32)) -> usize {
    count_near(scalars, near)
}

/// Both densities of every particle from its cell and fraction (`new` holds the fractions
/// and receives `rho'`).
#[inline(always)]
fn lookups(rates: &Rates, cell: &[u32], old: &mut [f64], new: &mut [f64]) {
    for ((&i, o), w) in cell.iter().zip(old.iter_mut()).zip(new.iter_mut()) {
        let (a, b) = rates.at(i, *w);
        *o = a;
        *w = b;
    }
}

/// The keep bits, 64 per word, of particles with densities `old`, `new` in cells `cell` and
/// thinning words `words`.
#[inline(always)]
fn keep_bits(rates: &Rates, cell: &[u32], old: &[f64], new: &[f64], words: &[u32], mask: &mut [u64]) {
    let lowering = &rates.lowering[..];
    for ((((m, c), o), w), u) in mask.iter_mut().zip(cell.chunks(64)).zip(old.chunks(64)).zip(new.chunks(64)).zip(words.chunks(64)) {
        let mut bits = 0u64;
        for (b, (((&c, &o), &w), &u)) in c.iter().zip(o).zip(w).zip(u).enumerate() {
            // SAFETY: cells are at most the last table cell.
            let stays = unsafe { *lowering.get_unchecked(c as usize) } == 0;
            let keep = stays | (unit(u) * o < w);
            bits |= (keep as u64) << b;
        }
        *m = bits;
    }
}

/// The thinning counters of particles: (x, y, z, scalar) bits, in lanes.
#[inline(always)]
fn counters(positions: &[[f32; 3]], scalars: &[f32], lanes: &mut Lanes) {
    lanes.resize(scalars.len());
    let [c0, c1, c2, c3] = &mut lanes.c;
    for ((((p, &v), a), b), (c, d)) in positions.iter().zip(scalars).zip(c0.iter_mut()).zip(c1.iter_mut()).zip(c2.iter_mut().zip(c3.iter_mut())) {
        *a = p[0].to_bits();
        *b = p[1].to_bits();
        *c = p[2].to_bits();
        *d = v.to_bits();
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")] // as simd::level checks
unsafe fn cells_avx512(rates: &Rates, scalars: &[f32], cell: &mut [u32], frac: &mut [f64]) {
    cells(rates, scalars, cell, frac)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")] // as simd::level checks
unsafe fn cells_avx2(rates: &Rates, scalars: &[f32], cell: &mut [u32], frac: &mut [f64]) {
    cells(rates, scalars, cell, frac)
}

/// [`lookups`] on the path `level` (the same bits on each).
fn lookups_on(level: crate::simd::Level, rates: &Rates, cell: &[u32], old: &mut [f64], new: &mut [f64]) {
    match level {
        // SAFETY: level() takes a path only where the CPU has its features.
        #[cfg(target_arch = "x86_64")]
        crate::simd::Level::Avx512 => unsafe { lookups_avx512(rates, cell, old, new) },
        #[cfg(target_arch = "x86_64")]
        crate::simd::Level::Avx2 => unsafe { lookups_avx2(rates, cell, old, new) },
        _ => lookups(rates, cell, old, new),
    }
}

/// [`counters`] on the path `level` (the same words on each).
fn counters_on(level: crate::simd::Level, positions: &[[f32; 3]], scalars: &[f32], lanes: &mut Lanes) {
    match level {
        // SAFETY: level() takes a path only where the CPU has its features.
        #[cfg(target_arch = "x86_64")]
        crate::simd::Level::Avx512 => unsafe { counters_avx512(positions, scalars, lanes) },
        #[cfg(target_arch = "x86_64")]
        crate::simd::Level::Avx2 => unsafe { counters_avx2(positions, scalars, lanes) },
        _ => counters(positions, scalars, lanes),
    }
}

/// [`lookups`] compiled for AVX2 (the compiler's gathers).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")] // as simd::supported checks
unsafe fn lookups_avx2(rates: &Rates, cell: &[u32], old: &mut [f64], new: &mut [f64]) {
    lookups(rates, cell, old, new)
}

/// [`counters`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")] // as simd::supported checks
unsafe fn counters_avx2(positions: &[[f32; 3]], scalars: &[f32], lanes: &mut Lanes) {
    counters(positions, scalars, lanes)
}

/// [`lookups`] as AVX-512 gathers, 8 lanes at a time (multiplications and additions apart, as
/// in [`DensityFunction::rho`]: the same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")] // as simd::level checks
unsafe fn lookups_avx512(rates: &Rates, cell: &[u32], old: &mut [f64], new: &mut [f64]) {
    use std::arch::x86_64::*;
    let n = cell.len().min(old.len()).min(new.len());
    let cols = [rates.cols[0].as_ptr(), rates.cols[1].as_ptr(), rates.cols[2].as_ptr(), rates.cols[3].as_ptr()];
    let zero = _mm512_setzero_pd();
    let whole = n / 8 * 8;
    for k in (0..whole).step_by(8) {
        // SAFETY: k + 8 <= n entries of each slice; the cells index every column.
        let idx = _mm256_loadu_si256(cell.as_ptr().add(k) as *const __m256i);
        let f = _mm512_loadu_pd(new.as_ptr().add(k));
        let x0 = _mm512_i32gather_pd::<8>(idx, cols[0]);
        let x1 = _mm512_i32gather_pd::<8>(idx, cols[1]);
        let y0 = _mm512_i32gather_pd::<8>(idx, cols[2]);
        let y1 = _mm512_i32gather_pd::<8>(idx, cols[3]);
        _mm512_storeu_pd(old.as_mut_ptr().add(k), _mm512_max_pd(_mm512_add_pd(x0, _mm512_mul_pd(f, x1)), zero));
        _mm512_storeu_pd(new.as_mut_ptr().add(k), _mm512_max_pd(_mm512_add_pd(y0, _mm512_mul_pd(f, y1)), zero));
    }
    lookups(rates, &cell[whole..n], &mut old[whole..n], &mut new[whole..n]);
}

/// [`counters`] with AVX-512 permutes: 16 particles' 48 coordinates deinterleaved at once.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")] // as simd::level checks
unsafe fn counters_avx512(positions: &[[f32; 3]], scalars: &[f32], lanes: &mut Lanes) {
    use std::arch::x86_64::*;
    let n = scalars.len().min(positions.len());
    lanes.resize(n);
    // Lane j of a component takes word 3 j + k of the 48: from the first two registers
    // (indices below 32), then the rest from the third (second operand: 16 + index - 32).
    let pick = |k: i32| -> (__m512i, __m512i) {
        let mut first = [0i32; 16];
        let mut second = [0i32; 16];
        for j in 0..16i32 {
            let w = 3 * j + k;
            first[j as usize] = if w < 32 { w } else { 0 };
            second[j as usize] = if w < 32 { j } else { 16 + w - 32 };
        }
        (_mm512_loadu_si512(first.as_ptr() as *const _), _mm512_loadu_si512(second.as_ptr() as *const _))
    };
    let picks = [pick(0), pick(1), pick(2)];
    let flat = positions.as_ptr() as *const i32;
    let whole = n / 16 * 16;
    for k in (0..whole).step_by(16) {
        // SAFETY: particles k..k + 16 exist (48 words) and every lane vector has n entries.
        let a = _mm512_loadu_si512(flat.add(3 * k) as *const _);
        let b = _mm512_loadu_si512(flat.add(3 * k + 16) as *const _);
        let c = _mm512_loadu_si512(flat.add(3 * k + 32) as *const _);
        for (d, (first, second)) in picks.iter().enumerate() {
            let v = _mm512_permutex2var_epi32(_mm512_permutex2var_epi32(a, *first, b), *second, c);
            _mm512_storeu_si512(lanes.c[d].as_mut_ptr().add(k) as *mut _, v);
        }
        let v = _mm512_loadu_si512(scalars.as_ptr().add(k) as *const _);
        _mm512_storeu_si512(lanes.c[3].as_mut_ptr().add(k) as *mut _, v);
    }
    for k in whole..n {
        let p = positions[k];
        lanes.set(k, [p[0].to_bits(), p[1].to_bits(), p[2].to_bits(), scalars[k].to_bits()]);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")] // as simd::level checks
unsafe fn keep_bits_avx512(rates: &Rates, cell: &[u32], old: &[f64], new: &[f64], words: &[u32], mask: &mut [u64]) {
    keep_bits(rates, cell, old, new, words, mask)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")] // as simd::level checks
unsafe fn keep_bits_avx2(rates: &Rates, cell: &[u32], old: &[f64], new: &[f64], words: &[u32], mask: &mut [u64]) {
    keep_bits(rates, cell, old, new, words, mask)
}

/// Which particles of `view` survive the thinning from `old` to `new`: a bit per particle
/// (in `u64` words per work item), and the count kept per work item.
struct Kept {
    /// Work items: (member index in the view, first particle, end).
    items: Vec<(usize, usize, usize)>,
    masks: Vec<Vec<u64>>,
    counts: Vec<usize>,
}

/// Work items of at most [`BLOCK`] particles, none across two members.
fn items_of(offsets: &[usize]) -> Vec<(usize, usize, usize)> {
    let mut items = Vec::new();
    for m in 0..offsets.len() - 1 {
        let mut a = offsets[m];
        while a < offsets[m + 1] {
            let b = (a + BLOCK).min(offsets[m + 1]);
            items.push((m, a, b));
            a = b;
        }
    }
    items
}

fn thin_marks(view: &ParticleView, old: &DensityFunction, new: &DensityFunction, thin_key: u64) -> Kept {
    let items = items_of(view.member_offsets);
    let rates = Rates::new(old, new);
    let keys: Vec<u64> = (0..view.repetitions()).map(|m| member_key(thin_key, (view.first_member + m) as u32)).collect();
    let results: Vec<(Vec<u64>, usize)> = items
        .par_iter()
        .map_init(Scratch::default, |s, &(m, a, b)| {
            let mut mask = Vec::new();
            let count = marks(&rates, keys[m], &view.positions[a..b], &view.scalars[a..b], s, &mut mask);
            (mask, count)
        })
        .collect();
    let (masks, counts) = results.into_iter().unzip();
    Kept { items, masks, counts }
}

/// Thin `view` (a set of density `old`) to `min(new, old)`: the kept particles, members in
/// order, each in its order. The keys are those of `edit_keys(seed, edit)`.
pub fn thin(view: &ParticleView, old: &DensityFunction, new: &DensityFunction, seed: u64, edit: u64) -> Result<ParticleSet> {
    thin_coloured(view, None, old, new, seed, edit)
}

/// [`thin`] of a set with colour values `colours` (one per particle), which the kept
/// particles keep.
pub fn thin_coloured(view: &ParticleView, colours: Option<&[f32]>, old: &DensityFunction, new: &DensityFunction, seed: u64, edit: u64) -> Result<ParticleSet> {
    old.check_compatible(new)?;
    check_colours(view, colours)?;
    let kept = thin_marks(view, old, new, edit_keys(seed, edit).0);
    Ok(assemble(view, colours, &kept, None))
}

fn check_colours(view: &ParticleView, colours: Option<&[f32]>) -> Result<()> {
    match colours {
        Some(c) if c.len() != view.positions.len() => {
            Err(Error::Invalid(format!("{} colour values for {} particles", c.len(), view.positions.len())))
        }
        _ => Ok(()),
    }
}

/// A set's arrays, written in place by [`thin_in_place`].
pub struct ArraysMut<'a> {
    pub positions: &'a mut [[f32; 3]],
    pub scalars: &'a mut [f32],
    pub normals: &'a mut [u32],
    /// The colour values, moved with their particles (a set sampled with a colour field).
    pub colours: Option<&'a mut [f32]>,
    pub member_offsets: &'a [usize],
    pub first_member: usize,
}

/// [`thin`] in place: the kept particles move to the front of the arrays (members in order,
/// each in its order, the same particles as [`thin`]); returns the new member offsets and the
/// count kept (the entries past it are left as they fall). No memory is allocated for
/// particles but a copy of the few that parallel moves would overwrite before they are read.
pub fn thin_in_place(set: ArraysMut, old: &DensityFunction, new: &DensityFunction, seed: u64, edit: u64) -> Result<(Vec<usize>, u64)> {
    old.check_compatible(new)?;
    let ArraysMut { positions, scalars, normals, mut colours, member_offsets, first_member } = set;
    let n = positions.len();
    if scalars.len() != n || normals.len() != n || colours.as_ref().is_some_and(|c| c.len() != n) || member_offsets.first() != Some(&0) || member_offsets.last() != Some(&n) || member_offsets.windows(2).any(|w| w[0] > w[1]) {
        return Err(Error::Invalid("the particle arrays and member offsets do not agree".into()));
    }
    if Rates::new(old, new).hull.is_none() {
        return Ok((member_offsets.to_vec(), n as u64));
    }
    let view = ParticleView { positions, scalars, normals, member_offsets, sigma: 0.0, first_member };
    let kept = thin_marks(&view, old, new, edit_keys(seed, edit).0);
    // Where each item's kept particles go, and the new member offsets.
    let reps = member_offsets.len() - 1;
    let mut dst = Vec::with_capacity(kept.items.len() + 1);
    let mut offsets = vec![0usize; reps + 1];
    let mut at = 0usize;
    for (it, &(m, _, _)) in kept.items.iter().enumerate() {
        dst.push(at);
        at += kept.counts[it];
        offsets[m + 1] = at;
    }
    dst.push(at);
    for m in 0..reps {
        offsets[m + 1] = offsets[m + 1].max(offsets[m]); // members without items
    }
    let total = at;
    // Groups of consecutive items moved in parallel. Every move goes left; a group's first
    // destination lies in the source of the group before (D_g >= A_(g-1): checked), whose
    // particles from D_g on are read from a copy taken first, so no group writes where
    // another still reads.
    // The most groups (of 4, 2 and 1 per thread) for which that holds: fewer, longer groups
    // allow longer moves.
    let threads = rayon::current_num_threads();
    let (groups, starts, parallel) = [4 * threads, 2 * threads, threads]
        .into_iter()
        .map(|count| {
            let groups = group_items(&kept.items, n, count);
            let starts: Vec<(usize, usize)> = groups.iter().map(|g| (kept.items[g.start].1, dst[g.start])).collect();
            let parallel = groups.len() > 1 && (1..groups.len()).all(|g| starts[g].1 >= starts[g - 1].0);
            (groups, starts, parallel)
        })
        .find(|c| c.2)
        .unwrap_or_default();
    let out = Out3(positions.as_mut_ptr(), scalars.as_mut_ptr(), normals.as_mut_ptr(), colours.as_mut().map(|c| c.as_mut_ptr()));
    if parallel {
        // The saved region of group g (g >= 1): sources [D_g, A_g), in group g - 1.
        let saved: Vec<Saved> = (1..groups.len())
            .into_par_iter()
            .map(|g| {
                let (a, d) = starts[g];
                Saved {
                    from: d,
                    positions: positions[d..a].to_vec(),
                    scalars: scalars[d..a].to_vec(),
                    normals: normals[d..a].to_vec(),
                    colours: colours.as_ref().map_or(Vec::new(), |c| c[d..a].to_vec()),
                }
            })
            .collect();
        groups.par_iter().enumerate().for_each(|(g, items)| {
            // SAFETY: this group writes only [D(first item), D(end)) and reads its sources
            // below the next group's saved region from the arrays (the next group writes from
            // that region's start on), the rest from the copy.
            unsafe { move_items(&out, &kept, &dst, items.clone(), saved.get(g), n) }
        });
    } else {
        // Moves too long for that (many dropped): each item's kept particles to its own
        // front, items in parallel (each within its own range), then the items' runs to
        // their places in order (whole runs, each to the left).
        let fronts: Vec<usize> = kept.items.iter().map(|&(_, a, _)| a).collect();
        (0..kept.items.len()).into_par_iter().for_each(|it| {
            // SAFETY: the item writes and reads only its own range.
            unsafe { move_items(&out, &kept, &fronts, it..it + 1, None, n) }
        });
        for (it, (&from, &to)) in fronts.iter().zip(&dst).enumerate() {
            let len = kept.counts[it];
            if from != to && len > 0 {
                positions.copy_within(from..from + len, to);
                scalars.copy_within(from..from + len, to);
                normals.copy_within(from..from + len, to);
                if let Some(c) = &mut colours {
                    c.copy_within(from..from + len, to);
                }
            }
        }
    }
    Ok((offsets, total as u64))
}

/// Particles of the arrays that a parallel move overwrites before their group reads them.
struct Saved {
    from: usize,
    positions: Vec<[f32; 3]>,
    scalars: Vec<f32>,
    normals: Vec<u32>,
    /// Empty without colour values.
    colours: Vec<f32>,
}

/// The arrays (and the colour values, if any) as pointers that several threads write
/// through at disjoint indices.
struct Out3(*mut [f32; 3], *mut f32, *mut u32, Option<*mut f32>);
// SAFETY: the writers never share an index, nor read where another writes (see
// `thin_in_place`).
unsafe impl Send for Out3 {}
unsafe impl Sync for Out3 {}

/// Consecutive items in about `groups` groups of equal particle counts.
fn group_items(items: &[(usize, usize, usize)], n: usize, groups: usize) -> Vec<std::ops::Range<usize>> {
    let per = n.div_ceil(groups.max(1)).max(1);
    let mut out = Vec::new();
    let mut first = 0usize;
    for (k, &(_, _, b)) in items.iter().enumerate() {
        if b - items[first].1 >= per || k + 1 == items.len() {
            out.push(first..k + 1);
            first = k + 1;
        }
    }
    out
}

/// Move the kept particles of `items` (their masks in `kept`) to their destinations `dst`:
/// runs of kept particles together, nothing before the first drop (it would stay); a source
/// at or past `saved.from` is read from `saved`.
///
/// # Safety
/// `out` points to arrays of `n` particles; no other thread writes the destinations of these
/// items nor, unless saved, their sources; each destination is at or left of its source.
unsafe fn move_items(out: &Out3, kept: &Kept, dst: &[usize], items: std::ops::Range<usize>, saved: Option<&Saved>, n: usize) {
    let limit = saved.map_or(n, |s| s.from);
    let run = |src: usize, len: usize, to: usize| {
        if src == to || len == 0 {
            return;
        }
        let split = limit.clamp(src, src + len);
        let here = split - src;
        // SAFETY: (the caller's) to + len <= n; the sources below `limit` are the arrays'.
        unsafe {
            if here == len && len < 8 {
                // A short run: element by element (to < src: forward is safe).
                for k in 0..len {
                    out.0.add(to + k).write(out.0.add(src + k).read());
                    out.1.add(to + k).write(out.1.add(src + k).read());
                    out.2.add(to + k).write(out.2.add(src + k).read());
                    if let Some(c) = out.3 {
                        c.add(to + k).write(c.add(src + k).read());
                    }
                }
                return;
            }
            if here > 0 {
                std::ptr::copy(out.0.add(src), out.0.add(to), here);
                std::ptr::copy(out.1.add(src), out.1.add(to), here);
                std::ptr::copy(out.2.add(src), out.2.add(to), here);
                if let Some(c) = out.3 {
                    std::ptr::copy(c.add(src), c.add(to), here);
                }
            }
            if here < len {
                let s = saved.expect("a source past the limit is saved");
                let (k, m) = (split - s.from, len - here);
                std::ptr::copy_nonoverlapping(s.positions.as_ptr().add(k), out.0.add(to + here), m);
                std::ptr::copy_nonoverlapping(s.scalars.as_ptr().add(k), out.1.add(to + here), m);
                std::ptr::copy_nonoverlapping(s.normals.as_ptr().add(k), out.2.add(to + here), m);
                if let Some(c) = out.3 {
                    std::ptr::copy_nonoverlapping(s.colours.as_ptr().add(k), c.add(to + here), m);
                }
            }
        }
    };
    for it in items {
        let (_, a, b) = kept.items[it];
        let mut w = dst[it];
        let mut pending: Option<(usize, usize)> = None; // a run of kept sources: (start, len)
        for (word_index, &word) in kept.masks[it].iter().enumerate() {
            let base = a + 64 * word_index;
            let len = (b - base).min(64);
            let full = if len == 64 { u64::MAX } else { (1u64 << len) - 1 };
            let mut bits = word & full;
            if bits == full {
                pending = match pending {
                    Some((s, l)) if s + l == base => Some((s, l + len)),
                    Some((s, l)) => {
                        run(s, l, w);
                        w += l;
                        Some((base, len))
                    }
                    None => Some((base, len)),
                };
                continue;
            }
            while bits != 0 {
                let start = bits.trailing_zeros() as usize;
                let ones = (bits >> start).trailing_ones() as usize;
                let i = base + start;
                pending = match pending {
                    Some((s, l)) if s + l == i => Some((s, l + ones)),
                    Some((s, l)) => {
                        run(s, l, w);
                        w += l;
                        Some((i, ones))
                    }
                    None => Some((i, ones)),
                };
                bits = if start + ones >= 64 { 0 } else { bits & !((1u64 << (start + ones)) - 1) };
            }
        }
        if let Some((s, l)) = pending {
            run(s, l, w);
        }
    }
}

/// The new set: per member, its kept particles, then (if any) the member's particles of
/// `extra` (a set of the same members).
fn assemble(view: &ParticleView, colours: Option<&[f32]>, kept: &Kept, extra: Option<&ParticleSet>) -> ParticleSet {
    let reps = view.repetitions();
    let mut member_offsets = vec![0usize; reps + 1];
    let mut item_at = vec![0usize; kept.items.len()];
    let mut extra_at = vec![0usize; reps];
    {
        let mut at = 0usize;
        let mut it = 0usize;
        for m in 0..reps {
            member_offsets[m] = at;
            while it < kept.items.len() && kept.items[it].0 == m {
                item_at[it] = at;
                at += kept.counts[it];
                it += 1;
            }
            extra_at[m] = at;
            if let Some(e) = extra {
                at += e.member_offsets[m + 1] - e.member_offsets[m];
            }
        }
        member_offsets[reps] = at;
    }
    let total = member_offsets[reps];
    let mut positions: Vec<[f32; 3]> = Vec::with_capacity(total);
    let mut scalars: Vec<f32> = Vec::with_capacity(total);
    let mut normals: Vec<u32> = Vec::with_capacity(total);
    let mut new_colours: Option<Vec<f32>> = colours.map(|_| Vec::with_capacity(total));
    let out = (Out(positions.as_mut_ptr()), Out(scalars.as_mut_ptr()), Out(normals.as_mut_ptr()));
    let colour_out = Out(new_colours.as_mut().map_or(std::ptr::null_mut(), |c| c.as_mut_ptr()));
    (0..kept.items.len()).into_par_iter().for_each(|it| {
        let out = &out;
        let colour_out = &colour_out;
        let (_, a, b) = kept.items[it];
        let mut slot = item_at[it];
        for (w, &word) in kept.masks[it].iter().enumerate() {
            let mut bits = word;
            if bits == u64::MAX && a + 64 * (w + 1) <= b {
                // A whole word kept: copy its 64 particles as slices.
                let i = a + 64 * w;
                // SAFETY: slots slot..slot + 64 lie in this item's range of the output (its
                // count, placed above), which no other item writes.
                unsafe {
                    std::ptr::copy_nonoverlapping(view.positions.as_ptr().add(i), out.0 .0.add(slot), 64);
                    std::ptr::copy_nonoverlapping(view.scalars.as_ptr().add(i), out.1 .0.add(slot), 64);
                    std::ptr::copy_nonoverlapping(view.normals.as_ptr().add(i), out.2 .0.add(slot), 64);
                    if let Some(c) = colours {
                        std::ptr::copy_nonoverlapping(c.as_ptr().add(i), colour_out.0.add(slot), 64);
                    }
                }
                slot += 64;
                continue;
            }
            while bits != 0 {
                let i = a + 64 * w + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                // SAFETY: as above, one slot per kept particle.
                unsafe {
                    out.0 .0.add(slot).write(view.positions[i]);
                    out.1 .0.add(slot).write(view.scalars[i]);
                    out.2 .0.add(slot).write(view.normals[i]);
                    if let Some(c) = colours {
                        colour_out.0.add(slot).write(c[i]);
                    }
                }
                slot += 1;
            }
        }
    });
    if let Some(e) = extra {
        (0..reps).into_par_iter().for_each(|m| {
            let out = &out;
            let colour_out = &colour_out;
            let r = e.member_offsets[m]..e.member_offsets[m + 1];
            // SAFETY: the member's extra slots, placed above after its kept ones.
            unsafe {
                std::ptr::copy_nonoverlapping(e.positions.as_ptr().add(r.start), out.0 .0.add(extra_at[m]), r.len());
                std::ptr::copy_nonoverlapping(e.scalars.as_ptr().add(r.start), out.1 .0.add(extra_at[m]), r.len());
                std::ptr::copy_nonoverlapping(e.normals.as_ptr().add(r.start), out.2 .0.add(extra_at[m]), r.len());
                // The extra set comes from the same mesh view: colours with the set's.
                if let (Some(_), Some(c)) = (colours, &e.colours) {
                    std::ptr::copy_nonoverlapping(c.as_ptr().add(r.start), colour_out.0.add(extra_at[m]), r.len());
                }
            }
        });
    }
    // SAFETY: every slot was written above (each item's kept particles, each member's extra).
    unsafe {
        positions.set_len(total);
        scalars.set_len(total);
        normals.set_len(total);
        if let Some(c) = &mut new_colours {
            c.set_len(total);
        }
    }
    ParticleSet { positions, scalars, normals, colours: new_colours, member_offsets, sigma: view.sigma, first_member: view.first_member }
}

/// A pointer that several threads write through at disjoint indices.
struct Out<T>(*mut T);
// SAFETY: the writers never share an index (see `assemble`).
unsafe impl<T> Send for Out<T> {}
unsafe impl<T> Sync for Out<T> {}

/// Whether an edit from `old` to `new` adds particles (`rho' > rho` somewhere): else it is a
/// pure thinning, which [`thin_in_place`] can do without new memory.
pub fn adds(old: &DensityFunction, new: &DensityFunction) -> Result<bool> {
    Ok(DensityFunction::excess(new, old)?.max() > 0.0)
}

/// The set of density `new` made from `view`, a `poisson` set of density `old` sampled with
/// `opts` (its members `opts.members`): thinned, topped up (module notes). `edit` names the
/// edit (the keys of [`edit_keys`]).
#[allow(clippy::too_many_arguments)]
pub fn reuse(
    mesh: &Mesh,
    table: &CellTable,
    bounds: &ScalarBounds,
    view: &ParticleView,
    old: &DensityFunction,
    new: &DensityFunction,
    opts: &SamplingOptions,
    edit: u64,
) -> Result<(ParticleSet, ReuseStats)> {
    reuse_coloured(mesh, table, bounds, view, None, old, new, opts, edit)
}

/// [`reuse`] of a set with colour values `colours` (sampled with the colour field of `mesh`,
/// which the top-up evaluates for its particles). `opts` are the set's, clip region included.
#[allow(clippy::too_many_arguments)]
pub fn reuse_coloured(
    mesh: &Mesh,
    table: &CellTable,
    bounds: &ScalarBounds,
    view: &ParticleView,
    colours: Option<&[f32]>,
    old: &DensityFunction,
    new: &DensityFunction,
    opts: &SamplingOptions,
    edit: u64,
) -> Result<(ParticleSet, ReuseStats)> {
    check_colours(view, colours)?;
    if colours.is_some() != mesh.colour.is_some() {
        return Err(Error::Invalid(if colours.is_some() {
            "the set has colour values: give the mesh view its colour field, or the top-up has none".into()
        } else {
            "the mesh view has a colour field but the set has no colour values: resample it".into()
        }));
    }
    if opts.sampler != Sampler::Poisson {
        return Err(Error::Invalid("only a poisson set can be edited without resampling".into()));
    }
    old.check_compatible(new)?;
    let MemberRange { start, end } = opts.members;
    if view.first_member != start as usize || view.repetitions() != (end - start) as usize {
        return Err(Error::Invalid(format!(
            "the set holds members {}..{}, the options name {start}..{end}",
            view.first_member,
            view.first_member + view.repetitions()
        )));
    }
    if view.sigma != old.sigma() {
        return Err(Error::Invalid(format!("the set's particle size {} is not the density's {}", view.sigma, old.sigma())));
    }
    let (thin_key, top_key) = edit_keys(opts.seed, edit);
    let t0 = Instant::now();
    let kept = thin_marks(view, old, new, thin_key);
    let t1 = Instant::now();
    let excess = DensityFunction::excess(new, old)?;
    let (extra, top_up) = if excess.max() > 0.0 {
        let o = SamplingOptions { seed: top_key, ..*opts };
        let (set, stats) = sample_with(mesh, table, bounds, &excess, &o)?;
        (Some(set), stats)
    } else {
        (None, SamplingStats::default())
    };
    let t2 = Instant::now();
    let set = assemble(view, colours, &kept, extra.as_ref());
    let t3 = Instant::now();
    let n_kept = kept.counts.iter().sum::<usize>() as u64;
    let stats = ReuseStats {
        kept: n_kept,
        dropped: view.positions.len() as u64 - n_kept,
        added: extra.as_ref().map_or(0, |e| e.len() as u64),
        thin_seconds: (t1 - t0).as_secs_f64(),
        top_up_seconds: (t2 - t1).as_secs_f64(),
        assemble_seconds: (t3 - t2).as_secs_f64(),
        top_up,
    };
    Ok((set, stats))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::Stream;

    /// A random set: members of `sizes` particles with scalars in [-0.2, 1.2] (beyond the
    /// density's range on both sides, where it clamps).
    fn set(sizes: &[usize], seed: u64) -> ParticleSet {
        let mut rng = Stream::new(seed, 1, 2);
        let n: usize = sizes.iter().sum();
        let positions = (0..n).map(|_| [rng.uniform() as f32, rng.uniform() as f32, rng.uniform() as f32]).collect();
        // Spatially coherent scalars (as a sampled set's): a slow walk with noise.
        let mut v = 0.5f64;
        let scalars = (0..n)
            .map(|_| {
                v = (v + 0.02 * (rng.uniform() - 0.5)).clamp(-0.2, 1.2);
                (v + 0.01 * rng.uniform()) as f32
            })
            .collect();
        let normals = (0..n as u32).collect();
        let mut member_offsets = vec![0usize];
        for s in sizes {
            member_offsets.push(member_offsets.last().unwrap() + s);
        }
        // Colour values that name their particle.
        let colours = Some((0..n).map(|i| i as f32 * 0.25).collect());
        ParticleSet { positions, scalars, normals, colours, member_offsets, sigma: 0.01, first_member: 3 }
    }

    fn density(f: impl Fn(f64) -> f64) -> DensityFunction {
        let opacity: Vec<f32> = (0..256).map(|i| f(i as f64 / 255.0) as f32).collect();
        DensityFunction::new(&opacity, 0.0, 1.0, 0.01, 0.02).unwrap()
    }

    /// The rule written out particle by particle, from `DensityFunction::rho` and the table
    /// entries (an independent form of the vectorised passes).
    fn reference(set: &ParticleSet, old: &DensityFunction, new: &DensityFunction, seed: u64, edit: u64) -> ParticleSet {
        let (a, b) = (old.entries(), new.entries());
        let (smin, smax) = old.scalar_range();
        let thin_key = edit_keys(seed, edit).0;
        let mut out = ParticleSet { sigma: set.sigma, first_member: set.first_member, member_offsets: vec![0], colours: set.colours.as_ref().map(|_| vec![]), ..Default::default() };
        for m in 0..set.repetitions() {
            let key = member_key(thin_key, (set.first_member + m) as u32);
            for i in set.member_offsets[m]..set.member_offsets[m + 1] {
                let s = set.scalars[i];
                let p = ((s as f64 - smin) * (a.len() - 1) as f64 / (smax - smin)).clamp(0.0, (a.len() - 1) as f64);
                let c = (p as usize).min(a.len() - 2);
                let lowering = b[c] < a[c] || b[c + 1] < a[c + 1];
                let u = thinning_uniform(key, set.positions[i], s);
                if !lowering || u * old.rho(s as f64) < new.rho(s as f64) {
                    out.positions.push(set.positions[i]);
                    out.scalars.push(s);
                    out.normals.push(set.normals[i]);
                    if let (Some(c), Some(d)) = (&mut out.colours, &set.colours) {
                        c.push(d[i]);
                    }
                }
            }
            out.member_offsets.push(out.positions.len());
        }
        out
    }

    fn same(a: &ParticleSet, b: &ParticleSet) -> bool {
        let bits = |s: &ParticleSet| -> Vec<([u32; 3], u32, u32)> { (0..s.len()).map(|i| (s.positions[i].map(f32::to_bits), s.scalars[i].to_bits(), s.normals[i])).collect() };
        let colours = |s: &ParticleSet| s.colours.as_ref().map(|c| c.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
        a.member_offsets == b.member_offsets && a.first_member == b.first_member && bits(a) == bits(b) && colours(a) == colours(b)
    }

    /// Thinning, copied or in place, for any thread count, keeps exactly the particles the
    /// rule keeps: edits lowering everywhere (the dense path), on a band (the sparse path),
    /// raising (nothing dropped), and both; members across work items and an empty one.
    #[test]
    fn thinning_keeps_what_the_rule_keeps() {
        let set = set(&[0, 40_000, 3, 70_001, 1000], 9);
        let old = density(|t| 0.02 + 0.1 * t);
        let edits = [
            ("half", density(|t| 0.5 * (0.02 + 0.1 * t))),
            ("band", density(|t| if (0.4..0.45).contains(&t) { 0.01 } else { 0.02 + 0.1 * t })),
            ("raise", density(|t| 0.03 + 0.1 * t)),
            ("both", density(|t| if t < 0.3 { 0.0 } else { 0.05 + 0.1 * t })),
            ("same", old.clone()),
        ];
        for (name, new) in &edits {
            let want = reference(&set, &old, new, 77, 123);
            for threads in [1, 3] {
                let copied = crate::with_threads(threads, || thin_coloured(&set.view(), set.colours.as_deref(), &old, new, 77, 123)).unwrap().unwrap();
                assert!(same(&copied, &want), "{name}, {threads} threads: copied");
                // Without colour values: the same particles, none coloured.
                let plain = crate::with_threads(threads, || thin(&set.view(), &old, new, 77, 123)).unwrap().unwrap();
                assert!(plain.colours.is_none() && same(&ParticleSet { colours: want.colours.clone(), ..plain }, &want), "{name}, {threads} threads: plain");
                let mut s = set.clone();
                let arrays = ArraysMut {
                    positions: &mut s.positions,
                    scalars: &mut s.scalars,
                    normals: &mut s.normals,
                    colours: s.colours.as_deref_mut(),
                    member_offsets: &set.member_offsets,
                    first_member: set.first_member,
                };
                let (offsets, kept) = crate::with_threads(threads, || thin_in_place(arrays, &old, new, 77, 123)).unwrap().unwrap();
                let k = kept as usize;
                let in_place = ParticleSet {
                    positions: s.positions[..k].to_vec(),
                    scalars: s.scalars[..k].to_vec(),
                    normals: s.normals[..k].to_vec(),
                    colours: s.colours.as_ref().map(|c| c[..k].to_vec()),
                    member_offsets: offsets,
                    ..want.clone()
                };
                assert!(same(&in_place, &want), "{name}, {threads} threads: in place");
            }
            let dropped = set.len() - want.len();
            match *name {
                "half" => assert!((dropped as f64) > 0.3 * set.len() as f64, "{dropped}"),
                "band" => assert!(dropped > 100 && (dropped as f64) < 0.1 * set.len() as f64, "{dropped}"),
                "raise" | "same" => assert_eq!(dropped, 0),
                _ => assert!(dropped > 1000, "{dropped}"),
            }
            // Another edit digest draws other numbers.
            if *name == "half" {
                assert!(!same(&want, &reference(&set, &old, new, 77, 124)));
            }
        }
    }

    /// Drops all at the front (the moves too long for parallel groups: each item to its own
    /// front, then the runs in order) and none behind, in place and copied.
    #[test]
    fn long_moves_keep_what_the_rule_keeps() {
        let mut s = set(&[60_000, 50_000], 3);
        for (i, v) in s.scalars.iter_mut().enumerate() {
            *v = if i < 45_000 { 0.1 } else { 0.9 };
        }
        let old = density(|t| 0.02 + 0.1 * t);
        let new = density(|t| if t < 0.5 { 0.0 } else { 0.02 + 0.1 * t });
        let want = reference(&s, &old, &new, 5, 6);
        assert_eq!(want.len(), 65_000);
        for threads in [1, 2, 3] {
            assert!(same(&crate::with_threads(threads, || thin_coloured(&s.view(), s.colours.as_deref(), &old, &new, 5, 6)).unwrap().unwrap(), &want));
            let mut t = s.clone();
            let arrays = ArraysMut {
                positions: &mut t.positions,
                scalars: &mut t.scalars,
                normals: &mut t.normals,
                colours: t.colours.as_deref_mut(),
                member_offsets: &s.member_offsets,
                first_member: s.first_member,
            };
            let (offsets, kept) = crate::with_threads(threads, || thin_in_place(arrays, &old, &new, 5, 6)).unwrap().unwrap();
            let k = kept as usize;
            let in_place = ParticleSet {
                positions: t.positions[..k].to_vec(),
                scalars: t.scalars[..k].to_vec(),
                normals: t.normals[..k].to_vec(),
                colours: t.colours.as_ref().map(|c| c[..k].to_vec()),
                member_offsets: offsets,
                ..want.clone()
            };
            assert!(same(&in_place, &want), "{threads} threads");
        }
    }

    /// The vectorised cell and density lookups give `DensityFunction::rho`'s bits.
    #[test]
    fn rates_are_the_densities() {
        let old = density(|t| 0.02 + 0.1 * t * t);
        let new = density(|t| (0.5 - t).abs() * 0.2);
        let rates = Rates::new(&old, &new);
        let mut rng = Stream::new(4, 4, 4);
        let scalars: Vec<f32> = (0..10_001).map(|_| (1.6 * rng.uniform() - 0.3) as f32).collect();
        let mut s = Scratch::default();
        s.cell.resize(scalars.len(), 0);
        s.new.resize(scalars.len(), 0.0);
        s.old.resize(scalars.len(), 0.0);
        let positions: Vec<[f32; 3]> = (0..scalars.len()).map(|i| [i as f32, 0.5 * i as f32, -(i as f32)]).collect();
        for level in crate::simd::supported() {
            cells(&rates, &scalars, &mut s.cell, &mut s.new);
            s.old.fill(f64::NAN);
            lookups_on(level, &rates, &s.cell, &mut s.old, &mut s.new);
            for (k, &v) in scalars.iter().enumerate() {
                assert_eq!(s.old[k].to_bits(), old.rho(v as f64).to_bits(), "{level:?}: {v}");
                assert_eq!(s.new[k].to_bits(), new.rho(v as f64).to_bits(), "{level:?}: {v}");
            }
            let mut lanes = Lanes::default();
            counters_on(level, &positions, &scalars, &mut lanes);
            for (k, p) in positions.iter().enumerate() {
                assert_eq!(lanes.get(k), [p[0].to_bits(), p[1].to_bits(), p[2].to_bits(), scalars[k].to_bits()], "{level:?}");
            }
        }
    }

    /// `(rho' - rho)+` is the positive part of the difference, also inside table cells where
    /// the sign changes, and thinned plus added is `rho'` everywhere.
    #[test]
    fn excess_completes_the_thinning() {
        let old = density(|t| 0.05 + 0.05 * (9.0 * t).sin());
        let new = density(|t| 0.05 + 0.05 * (7.0 * t).cos());
        let excess = DensityFunction::excess(&new, &old).unwrap();
        let mut rng = Stream::new(8, 8, 8);
        for _ in 0..20_000 {
            let s = 1.4 * rng.uniform() - 0.2;
            let (a, b) = (old.rho(s), new.rho(s));
            let e = excess.rho(s);
            assert!((e - (b - a).max(0.0)).abs() <= 1e-12 * b.max(a), "{s}: {e} against {}", (b - a).max(0.0));
            assert!((a.min(b) + e - b).abs() <= 1e-12 * b.max(a));
            let lo = s - 0.05 * rng.uniform();
            assert!(excess.max_over(lo, s) >= e && excess.max_over(lo, s) >= excess.rho(lo));
        }
        assert!(adds(&old, &new).unwrap() && !adds(&old, &old).unwrap());
    }
}
