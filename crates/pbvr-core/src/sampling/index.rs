//! The interval index: which cells can hold a particle of a given density, found without
//! visiting the others.
//!
//! A cell can hold a particle only where its density bound `rho_hat = max rho over [lo, hi]`
//! (its interpolated scalar's interval, [`super::ScalarBounds`]) is positive; every sampler
//! skips the other cells before drawing a random number (`poisson` tests `rho_hat > 0`,
//! `metropolis` and `uniform` `rho(S(centroid)) > 0`). With a narrow transfer function most
//! cells are such, and a pass spends most of its time reading their bounds. The index answers
//! "which table positions can meet a non-zero density" for any density of the field:
//!
//! - per mesh and field (built with the scalar bounds, once): the field's range
//!   `[fmin, fmax]` over the valid cells cut into [`BINS`] equal bins; per table position the
//!   pair of bins `(first, last)` that `[lo, hi]` falls in (4 bytes a cell; invalid cells get
//!   an empty pair, so that no density selects them), and per block of [`BLOCK`] positions the
//!   smallest first and the largest last bin of its cells and whether all its cells are valid;
//! - per density (each pass): a flag per bin, set when rho can be non-zero within the bin
//!   widened on either side by a margin far above rounding ([`IntervalIndex::margin`]:
//!   `1e-9` of the largest magnitude among the field's and the density's range ends), and the
//!   prefix sums of the flags;
//!   a cell is selected when its pair of bins holds a flagged bin (two lookups), a block is
//!   skipped whole when its pair holds none and taken whole when every bin of its pair is
//!   flagged and it holds no invalid cell. The selection is a list of runs of consecutive
//!   positions, in table (spatial) order.
//!
//! The widening makes the selection a superset of the cells any sampler would sample: a value
//! within rounding of a cell's interval (the centroid's scalar the local samplers evaluate,
//! bins rounded at their edges) meets a non-zero table entry only if a flagged bin does. The
//! samplers still test each selected cell as before, so a pass over the selection gives the
//! particles of a pass over every cell, bit for bit, for any sampler and thread count: the
//! random streams are keyed by `(seed, global cell id, stream word)`, not by position, and
//! skipped cells drew nothing (`tests/determinism.rs`, `tests/test_interval_index.py`).

use rayon::prelude::*;

use super::table::{CellTable, DEGENERATE, INVERTED};
use crate::density::DensityFunction;

/// Bins over the field's range (the codes are `u16`).
pub const BINS: usize = 1 << 16;
/// Table positions summarised together (a block whose bins meet no flag is skipped whole).
pub const BLOCK: usize = 64;
/// The code pair of a position no density selects (an invalid cell).
const NEVER: [u16; 2] = [u16::MAX, 0];
/// Positions per task of the index's passes.
const TASK: usize = 1 << 16;

/// See the module notes.
pub struct IntervalIndex {
    /// Bin `b` covers `[base + b width, base + (b + 1) width)`.
    base: f64,
    width: f64,
    codes: Vec<[u16; 2]>,
    blocks: Vec<[u16; 2]>,
    /// Whether a block holds no invalid cell (it may then be taken whole).
    clean: Vec<bool>,
    /// Invalid cells of the table (never selected; counted in every pass's stats).
    pub(crate) degenerate: u64,
    pub(crate) inverted: u64,
}

/// Consecutive table positions `start..end`.
pub type Run = std::ops::Range<u32>;

impl IntervalIndex {
    /// The index of `bounds` (per position of `table`).
    pub(crate) fn new(table: &CellTable, bounds: &[[f64; 2]]) -> Self {
        let valid = |k: usize| table.j_max[k] != DEGENERATE && table.j_max[k] != INVERTED;
        let (fmin, fmax) = (0..bounds.len())
            .into_par_iter()
            .filter(|&k| valid(k))
            .map(|k| bounds[k])
            .filter(|b| b[0].is_finite() && b[1].is_finite())
            .fold(|| (f64::INFINITY, f64::NEG_INFINITY), |(a, b), [lo, hi]| (a.min(lo), b.max(hi)))
            .reduce(|| (f64::INFINITY, f64::NEG_INFINITY), |(a, b), (c, d)| (a.min(c), b.max(d)));
        let (base, width) = if fmin <= fmax {
            let span = fmax - fmin;
            (fmin, if span > 0.0 { span / BINS as f64 } else { 1.0 })
        } else {
            (0.0, 1.0)
        };
        let bin = |s: f64| (((s - base) / width).floor().max(0.0) as usize).min(BINS - 1) as u16;
        let codes: Vec<[u16; 2]> = (0..bounds.len())
            .into_par_iter()
            .map(|k| {
                let [lo, hi] = bounds[k];
                if !valid(k) {
                    NEVER
                } else if lo.is_finite() && hi.is_finite() {
                    [bin(lo), bin(hi)]
                } else {
                    // Not a number to bin: always selected (the samplers decide).
                    [0, (BINS - 1) as u16]
                }
            })
            .collect();
        let blocks = codes
            .par_chunks(BLOCK)
            .map(|c| c.iter().fold(NEVER, |[a, b], &[lo, hi]| if lo > hi { [a, b] } else { [a.min(lo), b.max(hi)] }))
            .collect();
        let clean = codes.par_chunks(BLOCK).map(|c| c.iter().all(|&[lo, hi]| lo <= hi)).collect();
        let degenerate = table.j_max.par_iter().filter(|&&j| j == DEGENERATE).count() as u64;
        let inverted = table.j_max.par_iter().filter(|&&j| j == INVERTED).count() as u64;
        IntervalIndex { base, width, codes, blocks, clean, degenerate, inverted }
    }

    pub fn n_cells(&self) -> usize {
        self.codes.len()
    }

    /// Bytes held (4 per cell and 5 per block).
    pub fn nbytes(&self) -> usize {
        (self.codes.len() + self.blocks.len()) * 4 + self.clean.len()
    }

    /// The widening of the bins: `1e-9` of the largest magnitude among the ends of the
    /// field's range and of the density's (rounding in a cell's interpolated scalar, in the
    /// centroid's and in the bins' edges is below `1e-15` of it).
    pub fn margin(&self, density: &DensityFunction) -> f64 {
        let (smin, smax) = density.scalar_range();
        let top = self.base + BINS as f64 * self.width;
        1e-9 * [self.base, top, smin, smax].iter().fold(f64::MIN_POSITIVE, |m, v| m.max(v.abs()))
    }

    /// `counts[b]`: flagged bins before bin `b` (`BINS + 1` entries); a bin is flagged when
    /// rho can be non-zero within it, widened by [`IntervalIndex::margin`] on each side.
    fn prefix(&self, density: &DensityFunction) -> Vec<u32> {
        let margin = self.margin(density);
        let mut counts = Vec::with_capacity(BINS + 1);
        let mut n = 0u32;
        counts.push(0);
        for b in 0..BINS {
            let lo = self.base + b as f64 * self.width - margin;
            let hi = self.base + (b + 1) as f64 * self.width + margin;
            n += u32::from(density.max_over(lo, hi) > 0.0);
            counts.push(n);
        }
        counts
    }

    /// The positions whose cells can hold a particle of `density`, as runs in table order.
    pub fn select(&self, density: &DensityFunction) -> Vec<Run> {
        let counts = self.prefix(density);
        if counts[BINS] == 0 {
            return Vec::new();
        }
        let meets = |[lo, hi]: [u16; 2]| lo <= hi && counts[hi as usize + 1] > counts[lo as usize];
        // Every bin of the pair flagged: every cell of a block so summarised is selected.
        let within = |[lo, hi]: [u16; 2]| lo <= hi && counts[hi as usize + 1] - counts[lo as usize] == (hi - lo) as u32 + 1;
        let n = self.codes.len();
        let parts: Vec<Vec<Run>> = (0..n.div_ceil(TASK))
            .into_par_iter()
            .map(|t| {
                let mut runs: Vec<Run> = Vec::new();
                let end = ((t + 1) * TASK).min(n);
                for b in t * TASK / BLOCK..end.div_ceil(BLOCK) {
                    if !meets(self.blocks[b]) {
                        continue;
                    }
                    let (first, last) = (b * BLOCK, ((b + 1) * BLOCK).min(n));
                    if self.clean[b] && within(self.blocks[b]) {
                        match runs.last_mut() {
                            Some(r) if r.end as usize == first => r.end = last as u32,
                            _ => runs.push(first as u32..last as u32),
                        }
                        continue;
                    }
                    for k in first..last {
                        if meets(self.codes[k]) {
                            match runs.last_mut() {
                                Some(r) if r.end as usize == k => r.end += 1,
                                _ => runs.push(k as u32..k as u32 + 1),
                            }
                        }
                    }
                }
                runs
            })
            .collect();
        let mut runs: Vec<Run> = Vec::with_capacity(parts.iter().map(Vec::len).sum());
        for part in parts {
            for r in part {
                match runs.last_mut() {
                    Some(last) if last.end == r.start => last.end = r.end,
                    _ => runs.push(r),
                }
            }
        }
        runs
    }
}

/// The selection `runs` cut into work items of about `chunk` positions each: consecutive
/// pieces of runs, in order.
pub(crate) fn work_items(runs: &[Run], chunk: usize) -> Vec<Vec<Run>> {
    let mut items = Vec::new();
    let mut item: Vec<Run> = Vec::new();
    let mut held = 0usize;
    for r in runs {
        let mut start = r.start;
        while start < r.end {
            let take = ((r.end - start) as usize).min(chunk - held) as u32;
            item.push(start..start + take);
            held += take as usize;
            start += take;
            if held == chunk {
                items.push(std::mem::take(&mut item));
                held = 0;
            }
        }
    }
    if !item.is_empty() {
        items.push(item);
    }
    items
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{Field, Mesh};
    use crate::random::Stream;

    /// Points, types, offsets, connectivity, ids and point values of a mesh.
    type Arrays = (Vec<[f64; 3]>, Vec<u8>, Vec<i64>, Vec<i64>, Vec<u64>, Vec<f64>);

    /// A tetrahedral box of `n^3 * 6` cells with a field of steep and flat parts.
    fn box_mesh(n: usize, values: impl Fn([f64; 3]) -> f64) -> Arrays {
        let p = n + 1;
        let idx = |i: usize, j: usize, k: usize| (i + p * (j + p * k)) as i64;
        let points: Vec<[f64; 3]> = (0..p * p * p).map(|q| [(q % p) as f64 / n as f64, (q / p % p) as f64 / n as f64, (q / (p * p)) as f64 / n as f64]).collect();
        const SPLIT: [[usize; 4]; 6] = [[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]];
        let mut conn = Vec::new();
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let v = [idx(i, j, k), idx(i + 1, j, k), idx(i + 1, j + 1, k), idx(i, j + 1, k), idx(i, j, k + 1), idx(i + 1, j, k + 1), idx(i + 1, j + 1, k + 1), idx(i, j + 1, k + 1)];
                    for t in SPLIT {
                        conn.extend(t.iter().map(|&c| v[c]));
                    }
                }
            }
        }
        let cells = conn.len() / 4;
        let values = points.iter().map(|&x| values(x)).collect();
        (points, vec![10u8; cells], (0..=cells as i64).map(|c| 4 * c).collect(), conn, (0..cells as u64).collect(), values)
    }

    /// Every position with `rho_hat > 0` is selected, in order, each once, for random narrow
    /// and wide densities over ranges inside, across and beyond the field's; and the
    /// selection is tight (few cells with `rho_hat = 0` selected).
    #[test]
    fn selection_holds_every_cell_of_positive_bound() {
        let (points, types, offsets, conn, ids, values) = box_mesh(12, |x| (5.0 * x[0]).sin() * x[1] + 0.3 * x[2] * x[2]);
        let mesh = Mesh::new(&points, &types, &offsets, &conn, &ids, Field::Point(&values)).unwrap();
        let table = CellTable::new(&mesh);
        let bounds = table.scalar_bounds(&mesh).unwrap();
        let index = &bounds.index;
        let mut rng = Stream::new(3, 0, 0);
        let mut extra = 0usize;
        let mut wanted_total = 0usize;
        for trial in 0..60 {
            // A range around the field's [-1, 1.3], and a band of 1-40% of it.
            let (smin, smax) = (-1.2 + 0.6 * rng.uniform(), 0.9 + 0.6 * rng.uniform());
            let n = [2usize, 17, 256, 1024][trial % 4];
            let (a, w) = (rng.uniform(), 0.01 + 0.39 * rng.uniform());
            let opacity: Vec<f32> = (0..n)
                .map(|i| {
                    let t = i as f64 / (n - 1) as f64;
                    if (a..a + w).contains(&t) { 0.05 + 0.1 * rng.uniform() as f32 } else { 0.0 }
                })
                .collect();
            let density = DensityFunction::new(&opacity, smin, smax, 0.05, 0.1).unwrap();
            let runs = index.select(&density);
            let selected: Vec<usize> = runs.iter().flat_map(|r| r.start as usize..r.end as usize).collect();
            assert!(selected.windows(2).all(|w| w[0] < w[1]), "in order, once each");
            let wanted: Vec<usize> = (0..table.n_cells()).filter(|&k| density.max_over(bounds.bounds[k][0], bounds.bounds[k][1]) > 0.0).collect();
            let mut it = selected.iter().peekable();
            for k in &wanted {
                while it.peek().is_some_and(|&&s| s < *k) {
                    it.next();
                }
                assert_eq!(it.peek(), Some(&k), "trial {trial}: position {k} (bound > 0) not selected");
            }
            extra += selected.len() - wanted.len();
            wanted_total += wanted.len();
            // The runs are maximal (merged across tasks and blocks).
            assert!(runs.windows(2).all(|w| w[0].end < w[1].start));
        }
        assert!(wanted_total > 10_000, "{wanted_total}");
        // The bins and the margin select a few more: at most 2% here.
        assert!((extra as f64) < 0.02 * wanted_total as f64, "{extra} extra of {wanted_total}");
    }

    /// A density zero everywhere selects nothing; one positive everywhere every valid cell.
    #[test]
    fn empty_and_full_selections() {
        let (points, types, offsets, conn, ids, values) = box_mesh(5, |x| x[0]);
        let mesh = Mesh::new(&points, &types, &offsets, &conn, &ids, Field::Point(&values)).unwrap();
        let table = CellTable::new(&mesh);
        let bounds = table.scalar_bounds(&mesh).unwrap();
        let zero = DensityFunction::new(&[0.0, 0.0, 0.0], 0.0, 1.0, 0.1, 1.0).unwrap();
        assert!(bounds.index.select(&zero).is_empty());
        let full = DensityFunction::new(&[0.1, 0.1], 0.0, 1.0, 0.1, 1.0).unwrap();
        assert_eq!(bounds.index.select(&full), vec![0..table.n_cells() as u32]);
    }

    #[test]
    fn work_items_cut_runs_in_order() {
        let runs = vec![0..5u32, 7..20, 30..31];
        let items = work_items(&runs, 4);
        let flat: Vec<u32> = items.iter().flatten().flat_map(|r| r.clone()).collect();
        let want: Vec<u32> = runs.iter().flat_map(|r| r.clone()).collect();
        assert_eq!(flat, want);
        assert!(items[..items.len() - 1].iter().all(|i| i.iter().map(|r| r.len()).sum::<usize>() == 4));
    }
}
