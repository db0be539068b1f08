//! The paper's sampler (Algorithms 1 and 2), reproduced faithfully.
//!
//! Count (Algorithm 2, eq. 10-11): `R = V rho(S(centroid))`, `n = floor(R) + 1` with
//! probability `R - floor(R)`, else `floor(R)`.
//! Positions (Algorithm 1): an independent-proposal Metropolis chain in local coordinates
//! starting at a uniform `x_0`; a proposal `x'` (uniform in the reference domain) is accepted
//! when `W = rho(S(x'))/rho(S(x_0)) >= 1` or `W >= R` for a uniform `R`; only accepted moves are
//! emitted, and the chain runs until `n` particles are emitted.
//!
//! Known bias (measured by the tests): the chain's samples are correlated and start from a
//! uniform point, which flattens the density inside a cell; proposals are uniform in local
//! coordinates, so |det J| is ignored in non-affine cells; the count uses the centroid only.
//! Where `rho(S(x_0)) = 0` the chain waits for a proposal of positive density (the paper leaves
//! `0/0` undefined), and a chain stops after `100 n + 1000` proposals so that it cannot hang.

use super::{CellSample, Sink};
use crate::cell::{self, Shape};
use crate::density::DensityFunction;
use crate::geometry::Vec3;
use crate::random::{Lanes, Stream};

/// `V rho(S(centroid))` (Algorithm 2, line 6).
pub(super) fn expected_count<S: Shape>(x: &[Vec3], s: &[f64], density: &DensityFunction) -> f64 {
    let v = cell::volume::<S>(x);
    v * density.rho(cell::interpolate::<S>(s, S::centroid()))
}

/// The streams of the members asked for, in order: their first blocks (counters
/// `(cell id, member, 0)`) computed together in SIMD lanes, the rest block by block as they
/// are read (the numbers of [`Stream::new`]). Each member's count takes the first word, so
/// every member costs at least one block: one by one they were most of the time of these
/// samplers at PBVR densities (a fraction of a particle per cell and member).
pub(super) fn member_streams<'l>(c: &CellSample, lanes: &'l mut Lanes) -> impl Iterator<Item = (u32, Stream)> + 'l {
    let members = c.opts.members.start..c.opts.members.end;
    lanes.resize(members.len());
    for (i, m) in members.clone().enumerate() {
        lanes.set(i, [c.id as u32, (c.id >> 32) as u32, m, 0]);
    }
    lanes.philox(c.opts.seed);
    let (seed, id) = (c.opts.seed, c.id);
    let lanes: &'l Lanes = lanes;
    members.enumerate().map(move |(i, m)| (m, Stream::resume(seed, id, m, lanes.get(i))))
}

/// Eq. 11: round `r` up with probability `r - floor(r)`.
pub(super) fn random_round(r: f64, rng: &mut Stream) -> u64 {
    let f = r.floor();
    f as u64 + u64::from(r - f > rng.uniform())
}

pub(super) fn sample<S: Shape>(c: &CellSample, sink: &mut Sink) {
    let r = expected_count::<S>(c.x, c.s, c.density);
    if !(r > 0.0) {
        return;
    }
    let scalar = |xi: Vec3| if c.cell_field { c.s[0] } else { cell::interpolate::<S>(c.s, xi) };
    let mut lanes = std::mem::take(&mut sink.lanes);
    let mut normal = None;
    for (m, mut rng) in member_streams(c, &mut lanes) {
        let n = random_round(r, &mut rng);
        if n == 0 {
            continue;
        }
        // The proposals are independent of the state, so the chain's state is its density.
        let x0 = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
        let mut rho0 = c.density.rho(scalar(x0));
        let limit = 100 * n + 1000;
        let (mut emitted, mut proposals) = (0u64, 0u64);
        while emitted < n && proposals < limit {
            proposals += 1;
            let xp = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
            let sp = scalar(xp);
            let rhop = c.density.rho(sp);
            let w = if rho0 > 0.0 { rhop / rho0 } else if rhop > 0.0 { f64::INFINITY } else { 0.0 };
            if w >= 1.0 || w >= rng.uniform() {
                sink.emit_cached::<S>(c, m as usize, xp, sp, &mut normal);
                rho0 = rhop;
                emitted += 1;
            }
        }
        sink.count_candidates(proposals);
        if emitted < n {
            sink.count_truncated_chain();
        }
    }
    sink.lanes = lanes;
}
