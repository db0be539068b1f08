//! The particle density function rho(s) derived from the transfer function's opacity.
//!
//! With opacity `alpha(s)` per unit distance `dt` and particles of square cross-section `sigma^2`
//! (docs/CONVENTIONS.md, items 1-2):
//!
//! ```text
//! tau(s) = -ln(1 - alpha(s)) / dt                 extinction per unit length
//! rho(s) = min(tau(s) / sigma^2, 1 / sigma^3)     particles per unit volume
//! ```
//!
//! The transfer function is a table of `N` entries at normalised scalars `t_i = i / (N - 1)`
//! over `[smin, smax]` (clamped outside). `rho` is tabulated at the entries and linearly
//! interpolated between them; the reference ray caster integrates the same piecewise-linear
//! extinction `tau = rho sigma^2`. A sparse table answers range-maximum queries in O(1): the
//! maximum of a piecewise-linear function over an interval is at most the largest entry of the
//! table cells the interval touches, which is the bound the exact sampler needs.
//!
//! A density can also be given by its table directly ([`DensityFunction::from_table`]): any
//! finite entries, negative ones included, with `rho(s) = max(0, linear interpolation)`. That
//! is how a transfer-function edit samples the density it adds, `(rho' - rho)+`
//! ([`DensityFunction::excess`]): the difference of two piecewise-linear tables on the same
//! entries is piecewise linear on them, so interpolating the signed differences and then
//! clamping is exactly `max(0, rho'(s) - rho(s))`, also inside a table cell where the sign
//! changes (clamping the entries first would not be). Its bound over an interval is the
//! largest clamped entry the interval touches, exact as for an opacity table.

use crate::error::{Error, Result};

#[derive(Clone, Debug)]
pub struct DensityFunction {
    smin: f64,
    smax: f64,
    sigma: f64,
    dt: f64,
    /// rho at the table entries (a table given directly may hold negative entries: rho is
    /// the positive part of their interpolation).
    rho: Vec<f64>,
    /// `levels[k][i] = max(0, rho[i .. i + 2^k])`.
    levels: Vec<Vec<f64>>,
    /// `(N - 1) / (smax - smin)`.
    entries_per_unit: f64,
}

impl DensityFunction {
    /// `opacity[i]` is alpha at `t_i`; `sigma` is the particle size and `dt` the opacity unit
    /// distance, both in world units.
    pub fn new(opacity: &[f32], smin: f64, smax: f64, sigma: f64, dt: f64) -> Result<Self> {
        if opacity.len() < 2 {
            return Err(Error::Invalid("the opacity table needs at least 2 entries".into()));
        }
        Self::check(opacity.len(), smin, smax, sigma, dt)?;
        let rho_max = 1.0 / (sigma * sigma * sigma);
        let mut rho = Vec::with_capacity(opacity.len());
        for &a in opacity {
            if !(0.0..=1.0).contains(&a) {
                return Err(Error::Invalid(format!("opacity {a} is outside [0, 1]")));
            }
            let a = a as f64;
            let tau = if a >= 1.0 { f64::INFINITY } else { -(1.0 - a).ln() / dt };
            rho.push((tau / (sigma * sigma)).min(rho_max));
        }
        Ok(Self::with_entries(rho, smin, smax, sigma, dt))
    }

    /// A density given by its entries `rho[i]` at `t_i = i / (N - 1)` over `[smin, smax]`:
    /// `rho(s) = max(0, rho[i] + f (rho[i + 1] - rho[i]))`. Entries must be finite; they may
    /// be negative (see the module notes). `sigma` and `dt` are recorded, not used.
    pub fn from_table(rho: &[f64], smin: f64, smax: f64, sigma: f64, dt: f64) -> Result<Self> {
        Self::check(rho.len(), smin, smax, sigma, dt)?;
        if let Some(r) = rho.iter().find(|r| !r.is_finite()) {
            return Err(Error::Invalid(format!("density table entry {r} is not finite")));
        }
        Ok(Self::with_entries(rho.to_vec(), smin, smax, sigma, dt))
    }

    /// `(new - old)+`: the density a set sampled with `old` lacks to be one of `new`. Both must
    /// share the scalar range, particle size, unit distance and table size.
    pub fn excess(new: &DensityFunction, old: &DensityFunction) -> Result<Self> {
        new.check_compatible(old)?;
        let d: Vec<f64> = new.rho.iter().zip(&old.rho).map(|(a, b)| a - b).collect();
        Ok(Self::with_entries(d, new.smin, new.smax, new.sigma, new.dt))
    }

    /// Whether `other` is on the same table: scalar range, particle size, unit distance and
    /// table size (the edits of [`crate::sampling::reuse`] need it).
    pub fn check_compatible(&self, other: &DensityFunction) -> Result<()> {
        if self.rho.len() != other.rho.len() || self.smin != other.smin || self.smax != other.smax || self.sigma != other.sigma || self.dt != other.dt {
            return Err(Error::Invalid(format!(
                "the densities differ in table size, scalar range, particle size or unit distance ({} entries over [{}, {}], sigma {}, dt {} against {} over [{}, {}], sigma {}, dt {})",
                self.rho.len(), self.smin, self.smax, self.sigma, self.dt, other.rho.len(), other.smin, other.smax, other.sigma, other.dt
            )));
        }
        Ok(())
    }

    fn check(n: usize, smin: f64, smax: f64, sigma: f64, dt: f64) -> Result<()> {
        if n < 2 {
            return Err(Error::Invalid("the density table needs at least 2 entries".into()));
        }
        if !(smin.is_finite() && smax.is_finite() && smax > smin) {
            return Err(Error::Invalid(format!(
                "the scalar range [{smin}, {smax}] is empty; give a range with MIN < MAX"
            )));
        }
        if !(sigma > 0.0 && sigma.is_finite()) {
            return Err(Error::Invalid(format!("particle size must be positive, got {sigma}")));
        }
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(Error::Invalid(format!("opacity unit distance must be positive, got {dt}")));
        }
        Ok(())
    }

    fn with_entries(rho: Vec<f64>, smin: f64, smax: f64, sigma: f64, dt: f64) -> Self {
        let mut levels = vec![rho.iter().map(|&r| r.max(0.0)).collect::<Vec<f64>>()];
        let mut width = 1;
        while 2 * width <= rho.len() {
            let prev = levels.last().unwrap();
            let next: Vec<f64> = (0..=rho.len() - 2 * width)
                .map(|i| prev[i].max(prev[i + width]))
                .collect();
            levels.push(next);
            width *= 2;
        }
        DensityFunction { smin, smax, sigma, dt, entries_per_unit: (rho.len() - 1) as f64 / (smax - smin), rho, levels }
    }

    pub fn sigma(&self) -> f64 {
        self.sigma
    }
    pub fn unit_distance(&self) -> f64 {
        self.dt
    }
    pub fn scalar_range(&self) -> (f64, f64) {
        (self.smin, self.smax)
    }
    /// The cap `1 / sigma^3`: one particle per sigma-cube.
    pub fn rho_max(&self) -> f64 {
        1.0 / (self.sigma * self.sigma * self.sigma)
    }

    /// Table position of `s` in `[0, N - 1]` (clamped).
    #[inline]
    fn position(&self, s: f64) -> f64 {
        ((s - self.smin) * self.entries_per_unit).clamp(0.0, (self.rho.len() - 1) as f64)
    }

    /// `rho(s)`, linear between table entries (and never negative: the clamp changes no
    /// value of a table of non-negative entries).
    #[inline]
    pub fn rho(&self, s: f64) -> f64 {
        let p = self.position(s);
        let i = (p as usize).min(self.rho.len() - 2);
        let f = p - i as f64;
        (self.rho[i] + f * (self.rho[i + 1] - self.rho[i])).max(0.0)
    }

    /// What [`DensityFunction::rho`] reads: the table, `smin` and `(N - 1) / (smax - smin)`
    /// (for the samplers' SIMD lanes, which compute the same operations).
    pub(crate) fn table_parts(&self) -> (&[f64], f64, f64) {
        (&self.rho, self.smin, self.entries_per_unit)
    }

    /// The table entries (`N` of them, at `t_i = i / (N - 1)`).
    pub fn entries(&self) -> &[f64] {
        &self.rho
    }

    /// The width of a table cell in scalar units, `(smax - smin) / (N - 1)`.
    pub fn entry_width(&self) -> f64 {
        (self.smax - self.smin) / (self.rho.len() - 1) as f64
    }

    /// The largest value rho takes anywhere (0 for a density that is zero everywhere).
    pub fn max(&self) -> f64 {
        self.levels[0].iter().cloned().fold(0.0, f64::max)
    }

    /// Extinction `tau(s) = rho(s) sigma^2` (per unit length), as the sampler realises it.
    #[inline]
    pub fn tau(&self, s: f64) -> f64 {
        self.rho(s) * self.sigma * self.sigma
    }

    /// An upper bound of `rho` over scalars in `[lo, hi]` (exact maximum of the piecewise-linear
    /// function, since its maximum lies at an entry inside the interval or at an end).
    #[inline]
    pub fn max_over(&self, lo: f64, hi: f64) -> f64 {
        let a = self.position(lo).floor() as usize;
        let b = (self.position(hi).ceil() as usize).min(self.rho.len() - 1);
        let (a, b) = if a <= b { (a, b) } else { (b, a) };
        let len = b - a + 1;
        let k = (usize::BITS - 1 - len.leading_zeros()) as usize;
        self.levels[k][a].max(self.levels[k][b + 1 - (1 << k)])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn density_follows_the_convention() {
        let opacity = [0.0f32, 0.5, 0.999];
        let sigma = 0.1;
        let dt = 0.5;
        let d = DensityFunction::new(&opacity, 0.0, 2.0, sigma, dt).unwrap();
        let expected = -(1.0f64 - 0.5f32 as f64).ln() / (sigma * sigma * dt);
        assert!((d.rho(1.0) - expected).abs() < 1e-9 * expected);
        assert_eq!(d.rho(-5.0), 0.0);
        // alpha = 0.999 exceeds alpha_max = 1 - exp(-dt/sigma) = 0.9933: capped at 1/sigma^3.
        assert!((d.rho(2.0) - 1000.0).abs() < 1e-9);
        assert!((d.rho(0.5) - 0.5 * expected).abs() < 1e-9 * expected);
    }

    #[test]
    fn range_maximum_bounds_every_point() {
        let opacity: Vec<f32> = (0..300).map(|i| (0.5 + 0.45 * ((i as f32) * 0.37).sin()).abs()).collect();
        let d = DensityFunction::new(&opacity, -1.0, 3.0, 0.05, 0.2).unwrap();
        let mut rng = crate::random::Stream::new(11, 0, 0);
        for _ in 0..2000 {
            let a = -1.5 + 5.0 * rng.uniform();
            let b = a + 0.3 * rng.uniform();
            let m = d.max_over(a, b);
            let brute = (0..=200).map(|k| d.rho(a + (b - a) * k as f64 / 200.0)).fold(0.0, f64::max);
            assert!(m >= brute, "bound {m} below {brute}");
            // Tight: no larger than the largest entry of the table cells [a, b] touches.
            let (i0, i1) = (d.position(a).floor() as usize, (d.position(b).ceil() as usize).min(d.rho.len() - 1));
            let touched = d.rho[i0..=i1].iter().cloned().fold(0.0, f64::max);
            assert!(m <= touched, "bound {m} above the entries {i0}..={i1} it covers ({touched})");
        }
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(DensityFunction::new(&[0.0, 0.1], 1.0, 1.0, 0.1, 1.0).is_err());
        assert!(DensityFunction::new(&[0.0, 0.1], 0.0, 1.0, 0.0, 1.0).is_err());
        assert!(DensityFunction::new(&[0.0, 0.1], 0.0, 1.0, 0.1, -1.0).is_err());
        assert!(DensityFunction::new(&[0.0, 1.5], 0.0, 1.0, 0.1, 1.0).is_err());
    }
}
