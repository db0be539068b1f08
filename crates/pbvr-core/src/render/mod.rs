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
mod projection;
mod shading;
mod tiles;

use rayon::prelude::*;

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::particles::ParticleView;
pub use projection::MAX_FOOTPRINT;
use projection::Projector;
use shading::Shader;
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

/// The frame's sums, kept zeroed between frames (taken by a frame, given back at its end; a
/// frame drawn meanwhile on another thread allocates its own).
static SUMS: std::sync::Mutex<Vec<[u64; 4]>> = std::sync::Mutex::new(Vec::new());

/// Render the ensemble average of `particles` on the current thread pool.
pub fn render(particles: &ParticleView, colours: &ColourMap, camera: &Camera, opts: &RenderOptions) -> Result<Image> {
    camera.validate()?;
    if opts.width == 0 || opts.height == 0 || opts.width > 16384 || opts.height > 16384 {
        return Err(Error::Invalid(format!("image size {}x{} is outside 1..16384", opts.width, opts.height)));
    }
    if opts.subpixel == 0 || opts.subpixel > MAX_SUBPIXEL {
        return Err(Error::Invalid(format!("sub-pixel level {} is outside 1..{MAX_SUBPIXEL}", opts.subpixel)));
    }
    if colours.table.len() < 2 || !(colours.smax > colours.smin) {
        return Err(Error::Invalid("the colour map needs 2+ entries and a non-empty range".into()));
    }
    let n = particles.positions.len();
    if particles.scalars.len() != n || particles.normals.len() != n {
        return Err(Error::Invalid("particle arrays differ in length".into()));
    }
    let reps = particles.repetitions();
    if reps == 0 || particles.member_offsets[0] != 0 || particles.member_offsets[reps] != n
        || particles.member_offsets.windows(2).any(|w| w[0] > w[1])
    {
        return Err(Error::Invalid("member offsets must run from 0 to the particle count".into()));
    }
    if particles.member_offsets.windows(2).any(|w| w[1] - w[0] > u32::MAX as usize) {
        return Err(Error::Invalid(format!("a member holds more than {} particles; raise the repetition level", u32::MAX)));
    }
    let members = opts.members.unwrap_or(reps).clamp(1, reps);
    let ls = opts.subpixel as usize;
    let (ow, oh) = (opts.width as usize, opts.height as usize);
    let grid = tiles::Grid::new(ow, oh, ls);
    let proj = Projector::new(camera, (ow * ls) as u32, (oh * ls) as u32, particles.sigma);
    if camera.parallel_projection {
        let w = particles.sigma * camera.pixels_per_unit(0.0, (oh * ls) as u32);
        if w > MAX_FOOTPRINT as f64 {
            return Err(Error::Invalid(format!(
                "particles would cover {w:.0} pixels each (at most {MAX_FOOTPRINT}); lower the zoom or the particle size"
            )));
        }
    }
    let shader = Shader::new(&opts.shading, proj.forward, colours);
    // Per output pixel, tile by tile (tiles.rs): the summed quantised colours and the number
    // of (member, sub-pixel) hits.
    let mut sums = std::mem::take(&mut *SUMS.lock().unwrap_or_else(|e| e.into_inner()));
    sums.resize(grid.sum_len(), [0; 4]);
    let direct = match opts.raster {
        Raster::Direct => ls == 1,
        Raster::Auto | Raster::Tiled => false,
    };
    // Tiles that got particles; the others' sums are zero (the image shows the background).
    let mut drawn = vec![false; grid.tiles()];
    if direct {
        direct::draw(particles, 0..members, &grid, &proj, &shader, &mut sums);
        drawn.fill(true);
    } else {
        tiles::draw(particles, 0..members, &grid, &proj, &shader, &mut sums, &mut drawn);
    }
    // Average over the members and the L_S x L_S sub-pixels; uncovered ones show the
    // background: (sum / 2^20 + background (L - hits)) / L. In bands of one tile row, which
    // own contiguous runs of both the image and the tile-major sums; the sums are zeroed
    // on the way for the next frame.
    let total = (members * ls * ls) as f64;
    let (scale, bg) = (1.0 / (QUANTUM as f64 * total), opts.background.map(|b| b as f64 / total));
    let out = grid.out;
    let mut rgb: Vec<f32> = Vec::with_capacity(ow * oh * 3);
    let image = rgb.spare_capacity_mut();
    let band_tiles = grid.tiles_x;
    image.par_chunks_mut(3 * ow * out).zip(sums.par_chunks_mut(band_tiles * out * out)).enumerate().for_each(|(ty, (band, band_sums))| {
        for (row, line) in band.chunks_exact_mut(3 * ow).enumerate() {
            for (tx, run) in line.chunks_mut(3 * out).enumerate() {
                if !drawn[ty * band_tiles + tx] {
                    // The formula below with zero sums and hits (the same bits).
                    for px in run.chunks_exact_mut(3) {
                        for k in 0..3 {
                            px[k].write((bg[k] * total) as f32);
                        }
                    }
                    continue;
                }
                let tile = &mut band_sums[tx * out * out + row * out..][..run.len() / 3];
                for (px, s) in run.chunks_exact_mut(3).zip(tile.iter_mut()) {
                    // Signed conversions (one instruction each; the sums are below 2^63).
                    let miss = total - s[3] as i64 as f64;
                    for k in 0..3 {
                        px[k].write((s[k] as i64 as f64 * scale + bg[k] * miss) as f32);
                    }
                    *s = [0; 4];
                }
            }
        }
    });
    // SAFETY: every pixel of every row was written above (each band covers its rows whole).
    unsafe { rgb.set_len(ow * oh * 3) };
    if sums.len() * std::mem::size_of::<[u64; 4]>() <= POOL_BYTES {
        *SUMS.lock().unwrap_or_else(|e| e.into_inner()) = sums;
    }
    Ok(Image { width: opts.width, height: opts.height, rgb, members })
}

