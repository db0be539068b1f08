//! The paper's comparison sampler: the count of Algorithm 2, positions uniform in local
//! coordinates (uniform in world space only for affine cells).

use super::metropolis::{expected_count, random_round};
use super::{CellSample, Sink};
use crate::cell::{self, Shape};
use crate::random::Stream;

pub(super) fn sample<S: Shape>(c: &CellSample, sink: &mut Sink) {
    let r = expected_count::<S>(c.x, c.s, c.density);
    if !(r > 0.0) {
        return;
    }
    for m in c.opts.members.start..c.opts.members.end {
        let mut rng = Stream::new(c.opts.seed, c.id, m);
        let n = random_round(r, &mut rng);
        sink.count_candidates(n);
        for _ in 0..n {
            let xi = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
            let s = if c.cell_field { c.s[0] } else { cell::interpolate::<S>(c.s, xi) };
            sink.emit::<S>(c, m as usize, xi, s);
        }
    }
}
