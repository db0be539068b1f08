//! The exact sampler: thinning of a homogeneous Poisson process (Lewis and Shedler 1979).
//!
//! For a cell with local domain D (reference volume |D|), density bound
//! `rho_hat >= rho(S(xi))` over the cell and Jacobian bound `J_max >= |det J(xi)|`:
//!
//! ```text
//! n ~ Poisson(rho_hat J_max |D|)                 candidates, uniform in D
//! keep xi with probability rho(S(xi)) |det J(xi)| / (rho_hat J_max)
//! ```
//!
//! The kept points form a Poisson process of intensity `rho(S(xi)) |det J(xi)|` in local
//! coordinates, i.e. `rho(S(x))` in world space: exact for any cell shape, no count rounding.

use super::{CellSample, Sink};
use crate::cell::{self, Shape};
use crate::random::Stream;

pub(super) fn sample<S: Shape>(c: &CellSample, sink: &mut Sink) {
    let (lo, hi) = if c.cell_field { (c.s[0], c.s[0]) } else { S::scalar_bounds(c.s) };
    let rho_hat = c.density.max_over(lo, hi);
    if !(rho_hat > 0.0) {
        return;
    }
    let affine = S::TYPE == crate::CellType::Tetra;
    let j_max = S::det_j_bound(c.x);
    let lambda = rho_hat * j_max * S::REFERENCE_VOLUME;
    // In an affine cell the gradient of a linear field is constant: encode its normal once.
    let constant_normal = if affine && !c.cell_field {
        Some(crate::particles::encode_normal(cell::world_gradient::<S>(c.x, c.s, S::centroid())))
    } else if c.cell_field {
        Some(crate::particles::NO_NORMAL)
    } else {
        None
    };
    for m in 0..c.opts.repetitions {
        let mut rng = Stream::new(c.opts.seed, c.id, m);
        let n = rng.poisson(lambda);
        sink.count_candidates(n);
        for _ in 0..n {
            let xi = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
            let s = if c.cell_field { c.s[0] } else { cell::interpolate::<S>(c.s, xi) };
            let mut keep = c.density.rho(s) / rho_hat;
            if !affine {
                keep *= cell::det_j::<S>(c.x, xi).abs() / j_max;
            }
            if rng.uniform() < keep {
                match constant_normal {
                    Some(normal) => sink.push(m as usize, cell::world_from_local::<S>(c.x, xi), s, normal),
                    None => sink.emit::<S>(c, m as usize, xi, s),
                }
            }
        }
    }
}
