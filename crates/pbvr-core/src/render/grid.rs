//! The tile layout of a frame ([`Grid`]: tiles of about 32 x 32 sub-pixels, their sums
//! stored tile by tile) and where a frame's members are drawn ([`Target`]): shared by the
//! tiled and direct rasterisers, the film and the surfaces.

use rayon::prelude::*;

use super::surfaces::Layers;

/// Output pixels per tile side at sub-pixel level 1.
pub(crate) const TILE_OUT: usize = 32;

/// The tile layout of a frame.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Grid {
    /// Sub-pixel level.
    pub(crate) ls: usize,
    /// Tile side in output pixels and in sub-pixels.
    pub(crate) out: usize,
    pub(crate) sub: usize,
    /// Frame size in sub-pixels and output pixels.
    pub(crate) w: usize,
    pub(crate) h: usize,
    pub(crate) out_w: usize,
    pub(crate) out_h: usize,
    pub(crate) tiles_x: usize,
    pub(crate) tiles_y: usize,
}

impl Grid {
    pub(crate) fn new(out_w: usize, out_h: usize, ls: usize) -> Self {
        // Tiles of about 32 x 32 sub-pixels; from L_S = 8 on, 32 would leave tiles of a few
        // output pixels (more records over tile borders, more tiles), so those levels take up
        // to 64 x 64 sub-pixels (a 64 KB Z-buffer, in L2).
        let out = if ls < 8 { TILE_OUT / ls } else { (2 * TILE_OUT / ls).max(1) };
        let sub = out * ls;
        let (w, h) = (out_w * ls, out_h * ls);
        Grid { ls, out, sub, w, h, out_w, out_h, tiles_x: w.div_ceil(sub), tiles_y: h.div_ceil(sub) }
    }

    /// Output pixel (within the tile) of each sub-pixel of a tile.
    pub(crate) fn out_of_sub(&self) -> Vec<u16> {
        (0..self.sub * self.sub).map(|i| ((i / self.sub) / self.ls * self.out + (i % self.sub) / self.ls) as u16).collect()
    }

    pub(crate) fn tiles(&self) -> usize {
        self.tiles_x * self.tiles_y
    }

    /// Entries of the tile-major sums: `out^2` per tile.
    pub(crate) fn sum_len(&self) -> usize {
        self.tiles() * self.out * self.out
    }

    /// Visit every output pixel of the tile-major `sums` (and `squares`), in parallel over
    /// tiles: `add(i, sum, square)` with `i = y out_w + x` the pixel's raster index (for
    /// sources laid out as the image is). Returns per tile whether any call returned true.
    pub(crate) fn par_pixels(
        &self,
        sums: &mut [[u64; 4]],
        squares: Option<&mut [u64]>,
        add: impl Fn(usize, &mut [u64; 4], Option<&mut u64>) -> bool + Sync,
    ) -> Vec<bool> {
        let (out, w, h) = (self.out, self.out_w, self.out_h);
        let mut tile_sq: Vec<Option<&mut [u64]>> = match squares {
            Some(q) => q.chunks_mut(out * out).map(Some).collect(),
            None => (0..self.tiles()).map(|_| None).collect(),
        };
        sums.par_chunks_mut(out * out)
            .zip(tile_sq.par_iter_mut())
            .enumerate()
            .map(|(t, (tile, tile_sq))| {
                let (ox, oy) = ((t % self.tiles_x) * out, (t / self.tiles_x) * out);
                let mut any = false;
                for (k, s) in tile.iter_mut().enumerate() {
                    let (x, y) = (ox + k % out, oy + k / out);
                    if x < w && y < h {
                        any |= add(y * w + x, s, tile_sq.as_deref_mut().map(|q| &mut q[k]));
                    }
                }
                any
            })
            .collect()
    }
}

/// Where a frame's members go: the film's tile-major sums (`[r, g, b, hits]` per output
/// pixel), its squared sums when it tracks noise, and its marks of the tiles with records.
pub(crate) struct Target<'a> {
    pub(crate) sums: &'a mut [[u64; 4]],
    pub(crate) squares: Option<&'a mut [u64]>,
    pub(crate) drawn: &'a mut [bool],
    /// The surfaces' steps per output pixel, composited with each member's winner of every
    /// sub-pixel.
    pub(crate) layers: Option<&'a Layers>,
}
