//! The particle renderer: projection with the footprint rule, a Z-buffer per ensemble member,
//! deferred shading, and the ensemble (and sub-pixel) average.
//!
//! Footprint rule (docs/CONVENTIONS.md item 3): a particle of size sigma at view depth z
//! projects to a square of side `w = sigma * ppu(z)` pixels centred on its projected centre
//! `(cx, cy)`; it covers exactly the pixels whose centres lie in
//! `[cx - w/2, cx + w/2) x [cy - w/2, cy + w/2)`, i.e. columns
//! `ceil(cx - w/2 - 1/2) .. ceil(cx + w/2 - 1/2)` (end exclusive), so that the expected number
//! of pixels covered is `w^2` for any `w`, including `w < 1`.
//!
//! Every particle is shaded once per frame (deferred shading needs only the winner's colour,
//! and at PBVR densities nearly every particle wins its pixel) into a colour code: the shaded
//! colour rounded to multiples of 2^-20 per channel, packed in 63 bits (shading.rs). Each
//! member keeps, per pixel, its nearest particle (smallest depth; ties go to the smaller code,
//! so the result does not depend on the particle order), and the winner's code is added to the
//! pixel's integer sums. Integer sums are exact, so the image is bit-identical for any thread
//! count and either rasteriser ([`Raster`]). The image is `(sum + background * (L - hits)) / L`
//! per pixel, with `L = L_R L_S^2` (the sub-pixel box filter is part of the sum).

mod direct;
mod film;
mod grid;
mod projection;
mod renderer;
mod shading;
mod stream;
mod surfaces;
mod tiles;

pub use film::Film;
pub use renderer::Renderer;
pub use surfaces::Layers;

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::particles::ParticleView;
pub use projection::MAX_FOOTPRINT;
pub use shading::Shading;

#[derive(Clone, Debug)]
pub struct RenderOptions {
    pub width: u32,
    pub height: u32,
    /// Sub-pixel level L_S: render at L_S times the resolution and box-filter (paper sec. 5.1).
    pub subpixel: u32,
    pub background: [f32; 3],
    pub shading: Shading,
    /// Draw only the first `k` members (level of detail); `None` draws all.
    pub members: Option<usize>,
    /// Which rasteriser draws the frame; every choice gives the same image, bit for bit.
    pub raster: Raster,
}

/// The rasterisers (same image, bit for bit; two independent implementations of the same
/// rule, each a check on the other):
/// - `Tiled`: particles are binned into screen tiles and each tile draws every member with
///   its Z-buffer and sums in cache (`tiles.rs`): parallel over particles and over tiles, so
///   a single member uses every thread, and the sub-pixel average needs no sub-pixel frame
///   buffer. The fastest for every case measured (bench/README.md).
/// - `Direct`: each thread draws whole members into a frame-sized Z-buffer (`direct.rs`):
///   the simplest form, parallel over members only; sub-pixel level 1 only.
/// - `Auto` (default): `Tiled`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Raster {
    #[default]
    Auto,
    Direct,
    Tiled,
}

/// The largest sub-pixel level (a tile then covers one output pixel of 32 x 32 sub-pixels).
pub const MAX_SUBPIXEL: u32 = 32;

/// Frame-sized buffers at most this large are kept for the next frame (larger ones, from
/// one-off huge images, are freed).
pub(crate) const POOL_BYTES: usize = 64 << 20;

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            width: 512,
            height: 512,
            subpixel: 1,
            background: [0.0; 3],
            shading: Shading::default(),
            members: None,
            raster: Raster::Auto,
        }
    }
}

/// The colour map as the renderer reads it: a table over `[smin, smax]`, linear between entries.
#[derive(Clone, Copy, Debug)]
pub struct ColourMap<'a> {
    pub table: &'a [[f32; 3]],
    pub smin: f64,
    pub smax: f64,
}


/// `v` clamped to `[lo, hi]`, NaN mapped to `lo`: two compare-selects (maxss/minss), unlike
/// `f32::clamp`/`max`/`min`, whose NaN rules cost several instructions in the hot loops.
#[inline(always)]
pub(crate) fn clamp(v: f32, lo: f32, hi: f32) -> f32 {
    let v = if v > lo { v } else { lo };
    if v < hi { v } else { hi }
}

/// `ceil(v)` clamped to `[lo, hi]` (NaN gives `lo`), without a libm call on baseline x86-64
/// and without the range checks of a saturating `as` cast.
#[inline(always)]
pub(crate) fn ceil_clamped(v: f32, lo: i32, hi: i32) -> i32 {
    let v = clamp(v, lo as f32, hi as f32);
    // SAFETY: v is finite and within [lo, hi], which i32 represents.
    let t: i32 = unsafe { v.to_int_unchecked() };
    t + i32::from((t as f32) < v)
}

/// Per-member colour quantum: every shaded colour is rounded to a multiple of 2^-20 (at most
/// 5e-7 off, far below what 8-bit output shows) and summed as an integer (exact for up to
/// 2^43 members), so the sums, and the image, do not depend on the order of the additions:
/// not on the thread count, nor on the rasteriser. The quantum lets a whole colour fit in one
/// 64-bit code (shading.rs).
pub(crate) const QUANTUM: f32 = 1_048_576.0; // 2^20

/// `c` (in [0, 1]) as a count of quanta, in [0, 2^20].
#[inline(always)]
pub(crate) fn quantise(c: f32) -> u32 {
    let q = clamp(c * QUANTUM + 0.5, 0.0, QUANTUM + 0.5);
    // SAFETY: q is finite and in [0, 2^20 + 1/2].
    unsafe { q.to_int_unchecked::<i32>() as u32 }
}

/// An RGB float image, row 0 at the top, `rgb[(j * width + i) * 3 + c]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<f32>,
    /// Members drawn.
    pub members: usize,
}

/// The largest image side.
pub const MAX_SIZE: u32 = 16384;

/// Checks shared by the renderer and the reference: an image of `1..=MAX_SIZE` pixels a side,
/// a sub-pixel level in `1..=MAX_SUBPIXEL`.
pub(crate) fn check_size(width: u32, height: u32, subpixel: u32) -> Result<()> {
    if width == 0 || height == 0 || width > MAX_SIZE || height > MAX_SIZE {
        return Err(Error::Invalid(format!("image size {width}x{height} is outside 1..{MAX_SIZE}")));
    }
    if subpixel == 0 || subpixel > MAX_SUBPIXEL {
        return Err(Error::Invalid(format!("sub-pixel level {subpixel} is outside 1..{MAX_SUBPIXEL}")));
    }
    Ok(())
}

impl ColourMap<'_> {
    /// At least two entries over a non-empty, finite scalar range.
    pub(crate) fn validate(&self) -> Result<()> {
        if self.table.len() < 2 || !(self.smax > self.smin) || !self.smin.is_finite() || !self.smax.is_finite() {
            return Err(Error::Invalid("the colour map needs 2+ entries and a non-empty range".into()));
        }
        Ok(())
    }

    /// A 64-bit digest of the entries and the range (FNV-1a over their bits), which tells
    /// films of different colour maps apart.
    pub(crate) fn digest(&self) -> u64 {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        let mut eat = |v: u64| {
            h ^= v;
            h = h.wrapping_mul(0x0100_0000_01b3);
        };
        for c in self.table {
            for v in c {
                eat(v.to_bits() as u64);
            }
        }
        eat(self.smin.to_bits());
        eat(self.smax.to_bits());
        h
    }
}

/// Render the ensemble average of `particles` (its first `opts.members` members, or all) on
/// the current thread pool: a [`Renderer`] used once.
pub fn render(particles: &ParticleView, colours: &ColourMap, camera: &Camera, opts: &RenderOptions) -> Result<Image> {
    let mut renderer = Renderer::new(
        rayon::current_num_threads(),
        camera,
        (opts.width, opts.height, opts.subpixel),
        colours,
        opts.shading,
        false,
    )?;
    renderer.raster = opts.raster;
    let reps = particles.repetitions();
    let members = opts.members.unwrap_or(reps).clamp(1, reps.max(1));
    renderer.add(particles, 0..members)?;
    Ok(renderer.image(opts.background))
}
