//! The paper's comparison sampler: the count of Algorithm 2, positions uniform in local
//! coordinates (uniform in world space only for affine cells).

use super::metropolis::{expected_count, member_streams, random_round};
use super::{CellSample, Sink};
use crate::cell::{self, Shape};

pub(super) fn sample<S: Shape>(c: &CellSample, sink: &mut Sink) {
    let r = expected_count::<S>(c.x, c.s, c.density);
    if !(r > 0.0) {
        return;
    }
    let mut lanes = std::mem::take(&mut sink.lanes);
    let mut normal = None;
    for (m, mut rng) in member_streams(c, &mut lanes) {
        let n = random_round(r, &mut rng);
        sink.count_candidates(n);
        for _ in 0..n {
            let xi = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
            let s = if c.cell_field { c.s[0] } else { cell::interpolate::<S>(c.s, xi) };
            sink.emit_cached::<S>(c, m as usize, xi, s, &mut normal);
        }
    }
    sink.lanes = lanes;
}
