//! The film: the exact integer sums of the ensemble members drawn so far.
//!
//! Per output pixel the film holds `S_c = sum over (member, sub-pixel) of q_c`, the quantised
//! colour (multiples of 2^-20) of the nearest particle, and `h`, the number of
//! (member, sub-pixel) pairs that had a particle. It normalises only when read
//! ([`Film::resolve`]):
//!
//! ```text
//! B = (S / 2^20 + background (L - h)) / L,     L = (members held) L_S^2
//! ```
//!
//! so the background is chosen at read time and two films add up exactly. With noise
//! tracking (sub-pixel level 1) it also holds `Q = sum over members of |q|^2` (the three
//! channels together), from which [`Film::noise_estimate`] computes the standard error of
//! the ensemble mean (docs/CONVENTIONS.md item 15).
//!
//! Films merge only when they hold *disjoint members* of the same view: a member's pixel
//! shows its nearest particle over all cells, a minimum, and minima of disjoint cell sets do
//! not add up. Members are independent draws, so their sums do. The film records which
//! (global) members it holds and refuses to take one twice.
//!
//! The sums are stored in 32 bits while they cannot overflow ([`Sums::Narrow`]: at most
//! `4095 / L_S^2` members held, as a member adds at most `L_S^2 2^20` quanta per channel and
//! `L_S^2` hits to a pixel, and without noise tracking) and in 64 bits beyond
//! ([`Sums::Wide`]; the film widens once, when a call would pass the bound). The narrow film is
//! a third of the memory of a wide one with its staging film (16 bytes a pixel against 48)
//! and the tiled rasteriser adds into it directly, without a fold; both give the same image.

use rayon::prelude::*;

use super::surfaces::Layers;
use super::grid::{Grid, TILE_OUT};
use super::{Image, QUANTUM};
use crate::camera::Camera;
use crate::error::{Error, Result};

/// What a film's sums depend on besides the particles: camera, particle size, shading and
/// colour map (as bits). Two films merge only if these are equal.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct ViewKey {
    pub(crate) camera: [u64; 11],
    pub(crate) parallel: bool,
    pub(crate) sigma: u64,
    pub(crate) colours: u64,
}

impl ViewKey {
    pub(crate) fn new(camera: &Camera, sigma: f64, colours: u64) -> Self {
        let c = camera;
        let v = [
            c.position[0], c.position[1], c.position[2], c.focal_point[0], c.focal_point[1], c.focal_point[2],
            c.view_up[0], c.view_up[1], c.view_up[2], c.view_angle, c.parallel_scale,
        ];
        ViewKey { camera: v.map(f64::to_bits), parallel: c.parallel_projection, sigma: sigma.to_bits(), colours }
    }
}

/// The most members times `L_S^2` a narrow film holds: `(4095 + 1) 2^20 = 2^32` would overflow.
pub(crate) const NARROW_MEMBERS: u64 = 4095;

/// `[S_r, S_g, S_b, h]` per output pixel, tile-major (each tile a contiguous run).
#[derive(Clone, Debug)]
pub(crate) enum Sums {
    Narrow(Vec<[u32; 4]>),
    Wide(Vec<[u64; 4]>),
}

/// A film's sums as a rasteriser adds into them (a narrow film's with its stale marks).
pub(crate) enum SumsMut<'a> {
    Narrow(&'a mut [[u32; 4]], &'a mut [bool]),
    Wide(&'a mut [[u64; 4]]),
}

#[derive(Clone, Debug)]
pub struct Film {
    pub(crate) grid: Grid,
    width: u32,
    height: u32,
    subpixel: u32,
    /// `[S_r, S_g, S_b, h]` per output pixel, tile-major (each tile a contiguous run).
    pub(crate) sums: Sums,
    /// `Q` per output pixel (same layout), when noise is tracked.
    pub(crate) squares: Option<Vec<u64>>,
    /// Tiles that got particles (the others' sums are zero, or stale in a narrow film).
    pub(crate) drawn: Vec<bool>,
    /// Tiles of a narrow film whose sums are left over from before a [`Film::clear`] (never
    /// drawn ones): undrawn, so every reader skips them, and zeroed by the first writer (the
    /// tiled rasteriser zeroes a tile it draws into, in cache). A clear then costs nothing
    /// instead of a pass over the film: a coarse frame is a clear, a draw and an image.
    pub(crate) stale: Vec<bool>,
    /// Global member ids held: sorted, disjoint, non-adjacent half-open ranges.
    held: Vec<(u64, u64)>,
    /// Fixed by the first member drawn; `None` while the film is empty.
    pub(crate) view: Option<ViewKey>,
}

impl Film {
    /// An empty film of `width x height` output pixels at sub-pixel level `subpixel`;
    /// `track_noise` keeps the squared sums (sub-pixel level 1 only).
    pub fn new(width: u32, height: u32, subpixel: u32, track_noise: bool) -> Result<Self> {
        super::check_size(width, height, subpixel)?;
        if track_noise && subpixel != 1 {
            return Err(Error::Invalid("the noise estimate needs sub-pixel level 1 (ensemble averaging)".into()));
        }
        let grid = Grid::new(width as usize, height as usize, subpixel as usize);
        Ok(Film {
            grid,
            width,
            height,
            subpixel,
            // Noise tracking reads 64-bit sums beside its squares: wide from the start.
            sums: if track_noise { Sums::Wide(vec![[0; 4]; grid.sum_len()]) } else { Sums::Narrow(vec![[0; 4]; grid.sum_len()]) },
            squares: track_noise.then(|| vec![0; grid.sum_len()]),
            drawn: vec![false; grid.tiles()],
            stale: vec![false; grid.tiles()],
            held: Vec::new(),
            view: None,
        })
    }

    /// Whether the sums are narrow and may stay so with the members held.
    fn narrow_holds(&self) -> bool {
        let ls2 = (self.subpixel * self.subpixel) as u64;
        matches!(self.sums, Sums::Narrow(_)) && self.members() * ls2 <= NARROW_MEMBERS
    }

    /// The sums in 64 bits (a narrow film widens, once), the squared sums and the marks of
    /// the tiles drawn: what the direct and streaming rasterisers and merges add into.
    pub(crate) fn wide_targets(&mut self) -> (&mut [[u64; 4]], Option<&mut [u64]>, &mut [bool]) {
        if let Sums::Narrow(_) = &self.sums {
            self.sums = Sums::Wide(self.wide_copy());
            self.stale.fill(false);
        }
        let Film { sums, squares, drawn, .. } = self;
        let Sums::Wide(wide) = sums else { unreachable!("widened above") };
        (wide, squares.as_deref_mut(), drawn)
    }

    /// The sums as 64-bit numbers, stale tiles as zeros.
    fn wide_copy(&self) -> Vec<[u64; 4]> {
        match &self.sums {
            Sums::Narrow(n) => {
                let tile = self.grid.out * self.grid.out;
                let mut out = vec![[0u64; 4]; n.len()];
                out.par_chunks_mut(tile).zip(n.par_chunks(tile)).zip(self.stale.par_iter()).for_each(|((o, n), &stale)| {
                    if !stale {
                        for (o, n) in o.iter_mut().zip(n) {
                            *o = n.map(u64::from);
                        }
                    }
                });
                out
            }
            Sums::Wide(w) => w.clone(),
        }
    }

    /// What a rasteriser adds the members just held into: the sums, narrow where `narrow`
    /// allows it and they stay narrow with those members (with the marks of their stale
    /// tiles, which the rasteriser zeroes before adding into them), else widened
    /// ([`Film::wide_targets`]).
    pub(crate) fn targets(&mut self, narrow: bool) -> (SumsMut<'_>, Option<&mut [u64]>, &mut [bool]) {
        if narrow && self.narrow_holds() {
            if let Film { sums: Sums::Narrow(n), squares, drawn, stale, .. } = self {
                return (SumsMut::Narrow(n, stale), squares.as_deref_mut(), drawn);
            }
        }
        let (wide, squares, drawn) = self.wide_targets();
        (SumsMut::Wide(wide), squares, drawn)
    }

    /// Zero the stale tiles (before adding another film into this one).
    fn zero_stale(&mut self) {
        let tile = self.grid.out * self.grid.out;
        if let Sums::Narrow(n) = &mut self.sums {
            n.par_chunks_mut(tile).zip(self.stale.par_iter_mut()).for_each(|(n, stale)| {
                if *stale {
                    n.fill([0; 4]);
                    *stale = false;
                }
            });
        }
    }

    /// The sums of entry `i` (tile-major).
    fn sum_at(&self, i: usize) -> [u64; 4] {
        match &self.sums {
            Sums::Narrow(s) => s[i].map(u64::from),
            Sums::Wide(s) => s[i],
        }
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    pub fn subpixel(&self) -> u32 {
        self.subpixel
    }

    pub fn tracks_noise(&self) -> bool {
        self.squares.is_some()
    }

    /// The number of members held.
    pub fn members(&self) -> u64 {
        self.held.iter().map(|(a, b)| b - a).sum()
    }

    /// The global member ids held, as sorted disjoint ranges.
    pub fn member_ranges(&self) -> Vec<std::ops::Range<u64>> {
        self.held.iter().map(|&(a, b)| a..b).collect()
    }

    /// Forget every member (the buffers stay allocated).
    pub fn clear(&mut self) {
        let drawn = &self.drawn;
        let tile = self.grid.out * self.grid.out;
        match &mut self.sums {
            // A film widened by many members goes back to 32 bits.
            Sums::Wide(_) if self.squares.is_none() => {
                self.sums = Sums::Narrow(vec![[0; 4]; self.grid.sum_len()]);
                self.stale.fill(false);
            }
            Sums::Wide(sums) => clear_drawn(sums, drawn, tile),
            // Left as they are: the drawn tiles become stale.
            Sums::Narrow(_) => {
                for (s, &d) in self.stale.iter_mut().zip(drawn) {
                    *s |= d;
                }
            }
        }
        if let Some(q) = &mut self.squares {
            q.par_chunks_mut(tile).zip(drawn.par_iter()).for_each(|(s, &d)| {
                if d {
                    s.fill(0);
                }
            });
        }
        self.drawn.fill(false);
        self.held.clear();
        self.view = None;
    }

    /// Record that members `ids` are about to be added; refuses ones already held.
    pub(crate) fn hold(&mut self, ids: std::ops::Range<u64>) -> Result<()> {
        if ids.is_empty() {
            return Ok(());
        }
        if let Some(&(a, b)) = self.held.iter().find(|&&(a, b)| ids.start < b && a < ids.end) {
            return Err(Error::Invalid(format!(
                "members {}..{} overlap the members {a}..{b} the film already holds (a member counted twice would bias the image)",
                ids.start, ids.end
            )));
        }
        self.held.push((ids.start, ids.end));
        self.held.sort_unstable();
        let mut merged: Vec<(u64, u64)> = Vec::with_capacity(self.held.len());
        for &(a, b) in &self.held {
            match merged.last_mut() {
                Some(last) if last.1 == a => last.1 = b,
                _ => merged.push((a, b)),
            }
        }
        self.held = merged;
        Ok(())
    }

    /// Add `other`, a film of the same view and size holding other members: exact, and the
    /// result does not depend on the order of merges.
    pub fn merge(&mut self, other: &Film) -> Result<()> {
        if (self.width, self.height, self.subpixel) != (other.width, other.height, other.subpixel) {
            return Err(Error::Invalid(format!(
                "cannot merge a {}x{} film (sub-pixel level {}) into a {}x{} one (level {})",
                other.width, other.height, other.subpixel, self.width, self.height, self.subpixel
            )));
        }
        if self.squares.is_some() != other.squares.is_some() {
            return Err(Error::Invalid("cannot merge a film that tracks noise with one that does not".into()));
        }
        if other.held.is_empty() {
            return Ok(());
        }
        if let (Some(a), Some(b)) = (&self.view, &other.view) {
            if a != b {
                return Err(Error::Invalid("cannot merge films of different views (camera, particle size, colour map or shading)".into()));
            }
        }
        let before = self.held.clone();
        for &(a, b) in &other.held {
            if let Err(e) = self.hold(a..b) {
                self.held = before;
                return Err(e);
            }
        }
        self.view = other.view.clone();
        let tile = self.grid.out * self.grid.out;
        // Both narrow, and the members held together (held already) still fit in 32 bits.
        let narrow = self.narrow_holds() && matches!(other.sums, Sums::Narrow(_));
        self.zero_stale();
        match (&mut self.sums, &other.sums) {
            (Sums::Narrow(s), Sums::Narrow(o)) if narrow => add_drawn(s, o, &other.drawn, tile),
            _ => {
                let s = self.wide_targets().0;
                match &other.sums {
                    Sums::Narrow(o) => add_drawn(s, o, &other.drawn, tile),
                    Sums::Wide(o) => add_drawn(s, o, &other.drawn, tile),
                }
            }
        }
        if let (Some(q), Some(oq)) = (&mut self.squares, &other.squares) {
            q.par_chunks_mut(tile).zip(oq.par_chunks(tile)).zip(other.drawn.par_iter()).for_each(|((s, o), &d)| {
                if d {
                    for (s, o) in s.iter_mut().zip(o) {
                        *s += o;
                    }
                }
            });
        }
        for (d, o) in self.drawn.iter_mut().zip(&other.drawn) {
            *d |= o;
        }
        Ok(())
    }

    /// The image: the mean over the members and the `L_S x L_S` sub-pixels, with uncovered
    /// ones showing `background`, seen through the surfaces' steps when there are `layers`
    /// (what a member without a particle at a pixel shows: `P_n + T_n background`). An empty
    /// film shows the background (through the surfaces).
    pub fn resolve(&self, background: [f32; 3], layers: Option<&Layers>) -> Image {
        if let Some(l) = layers.filter(|l| !l.is_empty()) {
            return self.resolve_layers(background, l);
        }
        let grid = &self.grid;
        let (ow, oh) = (grid.out_w, grid.out_h);
        let norm = self.norm(background);
        let mut rgb: Vec<f32> = Vec::with_capacity(ow * oh * 3);
        let image = rgb.spare_capacity_mut();
        match &self.sums {
            Sums::Narrow(sums) => normalise(sums, &self.drawn, grid, norm, image),
            Sums::Wide(sums) => normalise(sums, &self.drawn, grid, norm, image),
        }
        // SAFETY: every pixel of every row was written above (each band covers its rows whole).
        unsafe { rgb.set_len(ow * oh * 3) };
        Image { width: self.width, height: self.height, rgb, members: self.members() as usize }
    }

    /// [`Film::resolve`] as 8-bit values, `trunc(clamp(B, 0, 1) 255 + 1/2)` in f32 (the
    /// rounding `pbvr.to_uint8` does, the same bits), without the f32 image: what a viewer
    /// shows (at 1920 x 1080 numpy took 24 ms a frame over the 25 MB of floats).
    pub fn resolve_u8(&self, background: [f32; 3], layers: Option<&Layers>) -> Vec<u8> {
        if layers.is_some_and(|l| !l.is_empty()) {
            return self.resolve(background, layers).rgb.iter().map(|&v| to_u8(v)).collect();
        }
        let grid = &self.grid;
        let norm = self.norm(background);
        let mut rgb = vec![0u8; grid.out_w * grid.out_h * 3];
        match &self.sums {
            Sums::Narrow(sums) => normalise_u8(sums, &self.drawn, grid, norm, &mut rgb),
            Sums::Wide(sums) => normalise_u8(sums, &self.drawn, grid, norm, &mut rgb),
        }
        rgb
    }

    /// The normalisation of the members held (`L` = members `L_S^2`; an empty film as one
    /// member, which shows the background).
    fn norm(&self, background: [f32; 3]) -> Norm {
        let ls = self.subpixel as f64;
        let total = self.members().max(1) as f64 * ls * ls;
        Norm { total, scale: 1.0 / (QUANTUM as f64 * total), bg: background.map(|b| b as f64 / total) }
    }

    /// [`Film::resolve`] with surfaces: per pixel `(S / 2^20 + (L - h) (P_n + T_n
    /// background)) / L`, `L` = members `L_S^2` (the steps are the output pixel's, for each of
    /// its sub-pixels; an empty film as one member).
    fn resolve_layers(&self, background: [f32; 3], layers: &Layers) -> Image {
        let grid = &self.grid;
        let (ow, oh) = (grid.out_w, grid.out_h);
        let members = self.members();
        let per_member = (self.subpixel as u64).pow(2);
        let total = (members.max(1) * per_member) as f64;
        let q = QUANTUM as f64;
        let out = grid.out;
        let bg = background.map(|b| b as f64);
        let mut rgb = vec![0f32; ow * oh * 3];
        rgb.par_chunks_mut(3 * ow).enumerate().for_each(|(y, row)| {
            let (ty, r) = (y / out, y % out);
            for (x, px) in row.chunks_exact_mut(3).enumerate() {
                let t = ty * grid.tiles_x + x / out;
                let s = if self.drawn[t] { self.sum_at(t * out * out + r * out + x % out) } else { [0; 4] };
                let (p, tr) = layers.behind(layers.index(x, y));
                let miss = if members == 0 { per_member as f64 } else { (members * per_member - s[3]) as f64 };
                for k in 0..3 {
                    px[k] = ((s[k] as f64 / q + miss * (p[k] + tr * bg[k])) / total) as f32;
                }
            }
        });
        Image { width: self.width, height: self.height, rgb, members: members as usize }
    }

    /// The estimated standard error of the image against its expectation: the root mean
    /// square, over the pixels some member covers, of the per-pixel standard error of the
    /// ensemble mean (channels averaged), from the members held. With `L` members and member
    /// values `x_m` (the winner's colour, or the background) per pixel and channel:
    ///
    /// ```text
    /// s^2 = (sum_m |x_m|^2 - |sum_m x_m|^2 / L) / (L - 1)      unbiased, summed over channels
    /// E   = sqrt( mean over covered pixels of s^2 / (3 L) )
    /// ```
    ///
    /// `None` without noise tracking, with fewer than 2 members, or when no pixel is covered.
    pub fn noise_estimate(&self, background: [f32; 3], layers: Option<&Layers>) -> Option<f64> {
        let squares = self.squares.as_ref()?;
        let layers = layers.filter(|l| !l.is_empty());
        let l = self.members();
        if l < 2 {
            return None;
        }
        let lf = l as f64;
        let q = QUANTUM as f64;
        let bg = background.map(|b| b as f64);
        let bg2 = bg[0] * bg[0] + bg[1] * bg[1] + bg[2] * bg[2];
        let tile = self.grid.out * self.grid.out;
        // Noise tracking keeps the sums wide (Film::new, Film::clear).
        let Sums::Wide(sums) = &self.sums else { return None };
        let (sum, covered) = sums
            .par_chunks(tile)
            .zip(squares.par_chunks(tile))
            .zip(self.drawn.par_iter())
            .enumerate()
            .filter(|(_, (_, &d))| d)
            .map(|(t, ((s, sq), _))| {
                let (mut acc, mut n) = (0.0f64, 0u64);
                let out = self.grid.out;
                for (k, (s, &sq)) in s.iter().zip(sq).enumerate() {
                    if s[3] == 0 {
                        continue;
                    }
                    // What a member without a particle shows: the background, through the
                    // surfaces when there are any.
                    let (v, v2) = match layers {
                        None => (bg, bg2),
                        Some(lay) => {
                            let (p, tr) = lay.behind(t * out * out + k);
                            let v = [0, 1, 2].map(|c| p[c] + tr * bg[c]);
                            (v, v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
                        }
                    };
                    let miss = (l - s[3]) as f64;
                    let mut mean2 = 0.0;
                    for k in 0..3 {
                        let x = s[k] as f64 / q + v[k] * miss;
                        mean2 += x * x;
                    }
                    let x2 = sq as f64 / (q * q) + v2 * miss;
                    acc += ((x2 - mean2 / lf) / (lf - 1.0)).max(0.0);
                    n += 1;
                }
                (acc, n)
            })
            .reduce(|| (0.0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        (covered > 0).then(|| (sum / covered as f64 / (3.0 * lf)).sqrt())
    }

    /// The sums as they are stored (tile-major `[S_r, S_g, S_b, h]`), and the squared sums if
    /// tracked: what a distributed run reduces (element-wise integer sums of films of disjoint
    /// members, the same view and size, are the film of all their members).
    pub fn raw(&self) -> (std::borrow::Cow<'_, [[u64; 4]]>, Option<&[u64]>) {
        let sums = match &self.sums {
            Sums::Narrow(_) => std::borrow::Cow::Owned(self.wide_copy()),
            Sums::Wide(s) => std::borrow::Cow::Borrowed(&s[..]),
        };
        (sums, self.squares.as_deref())
    }

    /// Replace the members held by `held` (global member ranges) and the sums by `sums` (and
    /// `squares`), e.g. the reduction of the films of several processes that drew disjoint
    /// members of this film's view. Refuses overlapping ranges and arrays of another layout.
    pub fn set_raw(&mut self, sums: &[[u64; 4]], squares: Option<&[u64]>, held: &[(u64, u64)]) -> Result<()> {
        if sums.len() != self.grid.sum_len() || squares.map(<[u64]>::len) != self.squares.as_ref().map(Vec::len) {
            return Err(Error::Invalid("the sums do not have this film's layout (size, sub-pixel level, noise tracking)".into()));
        }
        let mut ranges = held.to_vec();
        ranges.sort_unstable();
        if ranges.iter().any(|&(a, b)| a >= b) || ranges.windows(2).any(|w| w[0].1 > w[1].0) {
            return Err(Error::Invalid("the member ranges overlap (a member counted twice would bias the image)".into()));
        }
        self.held.clear();
        for (a, b) in ranges {
            self.hold(a..b)?;
        }
        self.sums = Sums::Wide(sums.to_vec());
        self.stale.fill(false);
        if let (Some(q), Some(src)) = (&mut self.squares, squares) {
            q.copy_from_slice(src);
        }
        let tile = self.grid.out * self.grid.out;
        // A tile is drawn where any of its sums is non-zero: undrawn tiles hold zeros, which
        // the renderer relies on (tiles.rs stores into an undrawn tile instead of adding).
        for (t, d) in self.drawn.iter_mut().enumerate() {
            let nonzero_squares = self.squares.as_ref().is_some_and(|q| q[t * tile..(t + 1) * tile].iter().any(|&v| v != 0));
            *d = sums[t * tile..(t + 1) * tile].iter().any(|s| *s != [0; 4]) || nonzero_squares;
        }
        Ok(())
    }
}

/// Zero the tiles marked drawn.
fn clear_drawn<T: Copy + Default + Send>(sums: &mut [[T; 4]], drawn: &[bool], tile: usize) {
    sums.par_chunks_mut(tile).zip(drawn.par_iter()).for_each(|(s, &d)| {
        if d {
            s.fill([T::default(); 4]);
        }
    });
}

/// Add the tiles of `other` it marks drawn into `sums` (the caller keeps them from
/// overflowing: see [`NARROW_MEMBERS`]).
fn add_drawn<T, O>(sums: &mut [[T; 4]], other: &[[O; 4]], drawn: &[bool], tile: usize)
where
    T: Copy + Send + std::ops::AddAssign + From<O>,
    O: Copy + Sync,
{
    sums.par_chunks_mut(tile).zip(other.par_chunks(tile)).zip(drawn.par_iter()).for_each(|((s, o), &d)| {
        if d {
            for (s, o) in s.iter_mut().zip(o) {
                for k in 0..4 {
                    s[k] += T::from(o[k]);
                }
            }
        }
    });
}

/// The constants of `B = (S / 2^20 + background (L - h)) / L` computed as `S scale + bg (L -
/// h)`: `total = L`, `scale = 2^-20 / L`, `bg = background / L`.
#[derive(Clone, Copy)]
struct Norm {
    total: f64,
    scale: f64,
    bg: [f64; 3],
}

/// A film's sum type (32 or 64 bits) as the normalisation reads it.
pub(crate) trait FilmSum: Copy + Into<u64> + Send + Sync {
    /// The eight sums of two pixels at `p` as f64 (exact: below 2^53, or rounded as the
    /// scalar `as i64 as f64` does for 64-bit sums).
    #[cfg(target_arch = "x86_64")]
    unsafe fn two_pixels(p: *const [Self; 4]) -> std::arch::x86_64::__m512d;
}

impl FilmSum for u32 {
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn two_pixels(p: *const [u32; 4]) -> std::arch::x86_64::__m512d {
        use std::arch::x86_64::*;
        _mm512_cvtepu32_pd(_mm256_loadu_si256(p as *const __m256i))
    }
}

impl FilmSum for u64 {
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn two_pixels(p: *const [u64; 4]) -> std::arch::x86_64::__m512d {
        use std::arch::x86_64::*;
        // Signed: the sums are below 2^63 (as the scalar path's `as i64`).
        _mm512_cvtepi64_pd(_mm512_loadu_si512(p as *const _))
    }
}

/// [`Film::resolve`]'s normalisation into `image` (32- or 64-bit sums: the same bits).
fn normalise<T: FilmSum>(sums: &[[T; 4]], drawn: &[bool], grid: &Grid, norm: Norm, image: &mut [std::mem::MaybeUninit<f32>]) {
    // The formula with zero sums and hits (the same bits).
    let empty: Vec<std::mem::MaybeUninit<f32>> = (0..3 * grid.out).map(|i| std::mem::MaybeUninit::new((norm.bg[i % 3] * norm.total) as f32)).collect();
    for_each_run(sums, drawn, grid, image, &empty, |run, tile| normalise_run(run, tile, norm));
}

/// The runs of a tile-major film's rows and of a raster image of three values a pixel that
/// cover them, in parallel over bands of one tile row (which own contiguous runs of both):
/// an undrawn tile's runs get a copy of `empty` (a row of its value), a drawn one's `fill`.
fn for_each_run<T: Sync, P: Copy + Send + Sync>(sums: &[[T; 4]], drawn: &[bool], grid: &Grid, image: &mut [P], empty: &[P], fill: impl Fn(&mut [P], &[[T; 4]]) + Sync) {
    let (ow, out, band_tiles) = (grid.out_w, grid.out, grid.tiles_x);
    image.par_chunks_mut(3 * ow * out).zip(sums.par_chunks(band_tiles * out * out)).enumerate().for_each(|(ty, (band, band_sums))| {
        for (row, line) in band.chunks_exact_mut(3 * ow).enumerate() {
            for (tx, run) in line.chunks_mut(3 * out).enumerate() {
                if drawn[ty * band_tiles + tx] {
                    fill(run, &band_sums[tx * out * out + row * out..][..run.len() / 3]);
                } else {
                    run.copy_from_slice(&empty[..run.len()]);
                }
            }
        }
    });
}

/// One run of pixels: `B_c = S_c scale + bg_c (L - h)` in f64 (`scale = 2^-20 / L`, `bg_c =
/// background_c / L`), rounded once to f32; with the widest SIMD the CPU has (the same bits
/// on every path: the same conversions, one IEEE rounding per operation, no contraction).
fn normalise_run<T: FilmSum>(out: &mut [std::mem::MaybeUninit<f32>], sums: &[[T; 4]], norm: Norm) {
    match crate::simd::level() {
        // SAFETY: level() found the features the wrapper is compiled for.
        #[cfg(target_arch = "x86_64")]
        crate::simd::Level::Avx512 => unsafe { normalise_run_avx512(out, sums, norm) },
        #[cfg(target_arch = "x86_64")]
        crate::simd::Level::Avx2 => unsafe { normalise_run_avx2(out, sums, norm) },
        _ => normalise_run_portable(out, sums, norm),
    }
}

/// [`normalise_run_portable`] compiled for AVX2 (vectorised by the compiler).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")] // as simd::supported checks
unsafe fn normalise_run_avx2<T: FilmSum>(out: &mut [std::mem::MaybeUninit<f32>], sums: &[[T; 4]], norm: Norm) {
    normalise_run_portable(out, sums, norm)
}

#[inline(always)]
fn normalise_run_portable<T: FilmSum>(out: &mut [std::mem::MaybeUninit<f32>], sums: &[[T; 4]], norm: Norm) {
    let Norm { total, scale, bg } = norm;
    for (px, s) in out.chunks_exact_mut(3).zip(sums) {
        // Signed conversions (one instruction each; the sums are below 2^63).
        let miss = total - s[3].into() as i64 as f64;
        for k in 0..3 {
            px[k].write((s[k].into() as i64 as f64 * scale + bg[k] * miss) as f32);
        }
    }
}

/// [`normalise_run_portable`] four pixels at a time: their 16 sums as two vectors of eight
/// f64 (`[S_r, S_g, S_b, h]` twice), scaled and rounded as there, and the 12 channels
/// compressed out of the 16 lanes into one masked store.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")] // as simd::level checks
unsafe fn normalise_run_avx512<T: FilmSum>(out: &mut [std::mem::MaybeUninit<f32>], sums: &[[T; 4]], norm: Norm) {
    use std::arch::x86_64::*;
    let Norm { total, scale, bg } = norm;
    let n = sums.len().min(out.len() / 3);
    let quads = n / 4;
    let scalev = _mm512_set1_pd(scale);
    // Lanes [r, g, b, h] of two pixels: the background's channels (0 in the hits' lanes,
    // whose results are dropped).
    let bgv = _mm512_setr_pd(bg[0], bg[1], bg[2], 0.0, bg[0], bg[1], bg[2], 0.0);
    let totalv = _mm512_set1_pd(total);
    // Each pixel's hits (lanes 3 and 7) in its four lanes.
    let hits = _mm512_setr_epi64(3, 3, 3, 3, 7, 7, 7, 7);
    let src = sums.as_ptr();
    let dst = out.as_mut_ptr() as *mut f32;
    for q in 0..quads {
        let a = norm_lanes(T::two_pixels(src.add(4 * q)), scalev, bgv, totalv, hits);
        let b = norm_lanes(T::two_pixels(src.add(4 * q + 2)), scalev, bgv, totalv, hits);
        let all = _mm512_insertf32x8::<1>(_mm512_castps256_ps512(a), b);
        // Keep lanes 0-2, 4-6, 8-10, 12-14 (the channels), packed into the first 12.
        _mm512_mask_storeu_ps(dst.add(12 * q), 0x0FFF, _mm512_maskz_compress_ps(0x7777, all));
    }
    let rest = 4 * quads;
    normalise_run_portable(&mut out[3 * rest..3 * n], &sums[rest..n], norm)
}

/// Two pixels' lanes of [`normalise_run_avx512`]: `s scale + bg (total - h)`, rounded to f32.
/// A function, not a closure: closures do not inherit the caller's target features.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn norm_lanes(
    s: std::arch::x86_64::__m512d,
    scale: std::arch::x86_64::__m512d,
    bg: std::arch::x86_64::__m512d,
    total: std::arch::x86_64::__m512d,
    hits: std::arch::x86_64::__m512i,
) -> std::arch::x86_64::__m256 {
    use std::arch::x86_64::*;
    let miss = _mm512_sub_pd(total, _mm512_permutexvar_pd(hits, s));
    _mm512_cvtpd_ps(_mm512_add_pd(_mm512_mul_pd(s, scale), _mm512_mul_pd(bg, miss)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::MaybeUninit;

    /// The SIMD 8-bit conversion gives the one-value conversion's bytes: every f32 within
    /// the 256 rounding boundaries' neighbourhoods, ends, NaN and infinities, odd lengths.
    #[test]
    fn byte_runs_equal_the_one_value_conversion() {
        let mut values: Vec<f32> = vec![0.0, -0.0, 1.0, -1.0, 2.0, f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MIN_POSITIVE];
        for k in 0..=256u32 {
            // (k - 1/2) / 255: where the byte steps from k - 1 to k.
            let edge = (k as f32 - 0.5) / 255.0;
            let bits = edge.to_bits() as i64;
            values.extend((-40..=40).map(|d| f32::from_bits((bits + d).max(0) as u32)));
        }
        for len in [values.len(), values.len() - 7, 15, 16, 17] {
            let mut slow = vec![9u8; len];
            to_u8_run_portable(&mut slow, &values[..len]);
            for level in crate::simd::supported() {
                let mut fast = vec![7u8; len];
                crate::simd::on_level(level, || to_u8_run(&mut fast, &values[..len]));
                assert_eq!(fast, slow, "{level:?}: length {len}");
            }
            assert_eq!(slow, values[..len].iter().map(|&v| to_u8(v)).collect::<Vec<_>>());
        }
        assert_eq!([to_u8(0.5 / 255.0 - 1e-6), to_u8(0.5 / 255.0 + 1e-6), to_u8(1.0), to_u8(f32::NAN)], [0, 1, 255, 0]);
    }

    /// The SIMD normalisation gives the bits of the one-pixel loop and of the formula in f64,
    /// for 32- and 64-bit sums, every run length (the 4-pixel blocks and the rest), sums up to
    /// 2^62 and hits up to the total.
    #[test]
    fn normalised_runs_equal_the_formula() {
        let mut rng = crate::random::Stream::new(5, 5, 5);
        let mut next = move || (rng.next_u32() as u64) << 32 | rng.next_u32() as u64;
        for (members, ls) in [(1usize, 1usize), (144, 1), (3, 4), (1 << 20, 2)] {
            let total = (members * ls * ls) as f64;
            let scale = 1.0 / (QUANTUM as f64 * total);
            let bg = [0.25 / total, 1.0 / total, 0.0];
            for len in [0usize, 1, 3, 4, 5, 31, 32, 33] {
                let wide: Vec<[u64; 4]> = (0..len)
                    .map(|i| {
                        let h = next() % (members * ls * ls + 1) as u64;
                        let big = if i % 7 == 3 { 1u64 << 62 } else { h << 20 };
                        [next() % (big + 1), big, (next() % (h + 1)) << 20, h]
                    })
                    .collect();
                let narrow: Vec<[u32; 4]> = wide.iter().map(|s| s.map(|v| v as u32)).collect();
                let want = |s: [u64; 4], k: usize| (s[k] as f64 * scale + bg[k] * (total - s[3] as f64)) as f32;
                let norm = Norm { total, scale, bg };
                for level in crate::simd::supported() {
                    let mut got = vec![MaybeUninit::new(f32::NAN); 3 * len];
                    crate::simd::on_level(level, || normalise_run(&mut got, &wide, norm));
                    let mut got32 = vec![MaybeUninit::new(f32::NAN); 3 * len];
                    crate::simd::on_level(level, || normalise_run(&mut got32, &narrow, norm));
                    let mut slow = vec![MaybeUninit::new(f32::NAN); 3 * len];
                    normalise_run_portable(&mut slow, &wide, norm);
                    for i in 0..len {
                        for k in 0..3 {
                            // SAFETY: each loop writes every channel of every pixel.
                            let (g, g32, p) = unsafe { (got[3 * i + k].assume_init(), got32[3 * i + k].assume_init(), slow[3 * i + k].assume_init()) };
                            assert_eq!(g.to_bits(), want(wide[i], k).to_bits(), "{level:?} 64-bit: pixel {i} of {len}, channel {k}");
                            assert_eq!(p.to_bits(), want(wide[i], k).to_bits(), "portable: pixel {i} of {len}, channel {k}");
                            let w32 = narrow[i].map(u64::from);
                            assert_eq!(g32.to_bits(), want(w32, k).to_bits(), "{level:?} 32-bit: pixel {i} of {len}, channel {k}");
                        }
                    }
                }
            }
        }
    }
}

/// An image value as 8 bits: `trunc(clamp(v, 0, 1) 255 + 1/2)`, each step rounded to f32 as
/// numpy does it in `pbvr.to_uint8` (NaN gives 0).
#[inline(always)]
pub(crate) fn to_u8(v: f32) -> u8 {
    (super::clamp(v, 0.0, 1.0) * 255.0 + 0.5) as u8
}

/// [`normalise`] into 8-bit values: each run normalised into floats on the stack (a tile row
/// holds at most [`TILE_OUT`] pixels) and converted.
fn normalise_u8<T: FilmSum>(sums: &[[T; 4]], drawn: &[bool], grid: &Grid, norm: Norm, image: &mut [u8]) {
    let empty: Vec<u8> = (0..3 * grid.out).map(|i| to_u8((norm.bg[i % 3] * norm.total) as f32)).collect();
    for_each_run(sums, drawn, grid, image, &empty, |run, tile| {
        let mut floats = [std::mem::MaybeUninit::new(0f32); 3 * TILE_OUT];
        let f = &mut floats[..run.len()];
        normalise_run(f, tile, norm);
        // SAFETY: normalise_run wrote every value of `f`.
        to_u8_run(run, unsafe { &*(f as *const [std::mem::MaybeUninit<f32>] as *const [f32]) });
    });
}

/// [`to_u8`] of each value, with the widest SIMD the CPU has (the same bits on every path).
fn to_u8_run(out: &mut [u8], values: &[f32]) {
    match crate::simd::level() {
        // SAFETY: level() found the features the wrapper is compiled for.
        #[cfg(target_arch = "x86_64")]
        crate::simd::Level::Avx512 => unsafe { to_u8_run_avx512(out, values) },
        #[cfg(target_arch = "x86_64")]
        crate::simd::Level::Avx2 => unsafe { to_u8_run_avx2(out, values) },
        _ => to_u8_run_portable(out, values),
    }
}

/// [`to_u8_run_portable`] compiled for AVX2 (vectorised by the compiler).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")] // as simd::supported checks
unsafe fn to_u8_run_avx2(out: &mut [u8], values: &[f32]) {
    to_u8_run_portable(out, values)
}

#[inline(always)]
fn to_u8_run_portable(out: &mut [u8], values: &[f32]) {
    for (o, &v) in out.iter_mut().zip(values) {
        *o = to_u8(v);
    }
}

/// [`to_u8_run_portable`] 16 values at a time: the clamp as `min(max(v, 0), 1)` (NaN to 0, as
/// [`super::clamp`]), the multiply and add rounded to f32, truncated and narrowed to bytes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")] // as simd::level checks
unsafe fn to_u8_run_avx512(out: &mut [u8], values: &[f32]) {
    use std::arch::x86_64::*;
    let n = out.len().min(values.len());
    let (zero, one, c255, half) = (_mm512_set1_ps(0.0), _mm512_set1_ps(1.0), _mm512_set1_ps(255.0), _mm512_set1_ps(0.5));
    for b in 0..n / 16 {
        let v = _mm512_loadu_ps(values.as_ptr().add(16 * b));
        let c = _mm512_min_ps(_mm512_max_ps(v, zero), one);
        let u = _mm512_cvttps_epi32(_mm512_add_ps(_mm512_mul_ps(c, c255), half));
        _mm_storeu_si128(out.as_mut_ptr().add(16 * b) as *mut __m128i, _mm512_cvtepi32_epi8(u));
    }
    let rest = 16 * (n / 16);
    to_u8_run_portable(&mut out[rest..n], &values[rest..n])
}
