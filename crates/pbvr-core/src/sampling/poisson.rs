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
//!
//! Members are drawn in groups of [`MEMBER_GROUP`]: the group's stream, keyed by
//! `(seed, cell id, GROUP_STREAM | group)`, draws one Poisson process of mean `k lambda` for its
//! `k` members and assigns each candidate to one of them uniformly. By Poisson splitting the
//! members are independent Poisson processes of mean `lambda`, exactly as if each had its own
//! stream, while the per-(cell, member) cost (a stream and a count for every member of every
//! cell, most of them zero on fine meshes) is paid once per group. A member's particles depend
//! only on the seed, the cell id and its group's size, so the first `16 floor(L_R / 16)`
//! members are the same for any larger repetition level.

use super::{CellSample, Sink};
use crate::cell::{self, Shape};
use crate::geometry::{det3, solve_rows};
use crate::particles::{encode_normal, NO_NORMAL};
use crate::random::Stream;

/// Members sampled together from one stream.
pub const MEMBER_GROUP: u32 = 16;
/// Marks group streams apart from the per-member streams of the other samplers.
const GROUP_STREAM: u32 = 1 << 31;

pub(super) fn sample<S: Shape>(c: &CellSample, sink: &mut Sink) {
    let (lo, hi) = if c.cell_field { (c.s[0], c.s[0]) } else { S::scalar_bounds(c.s) };
    let rho_hat = c.density.max_over(lo, hi);
    if !(rho_hat > 0.0) {
        return;
    }
    let affine = S::TYPE == crate::CellType::Tetra;
    let j_max = c.j_max;
    let lambda = rho_hat * j_max * S::REFERENCE_VOLUME;
    // In an affine cell det J is constant (no Jacobian factor in the acceptance) and the
    // gradient of a linear field is constant: encode its normal once.
    let constant_normal = if !affine {
        None
    } else if c.cell_field {
        Some(NO_NORMAL)
    } else {
        Some(encode_normal(cell::world_gradient::<S>(c.x, c.s, S::centroid())))
    };
    let reps = c.opts.repetitions;
    for group in 0..reps.div_ceil(MEMBER_GROUP) {
        let first = group * MEMBER_GROUP;
        let k = (reps - first).min(MEMBER_GROUP);
        let mut rng = Stream::new(c.opts.seed, c.id, GROUP_STREAM | group);
        let n = rng.poisson(lambda * k as f64);
        sink.count_candidates(n);
        for _ in 0..n {
            // Poisson splitting: each candidate of the group's process goes to one of its k
            // members uniformly, which gives k independent Poisson processes of mean lambda.
            let m = (first + ((rng.next_u32() as u64 * k as u64) >> 32) as u32) as usize;
            let xi = S::sample_reference([rng.uniform(), rng.uniform(), rng.uniform()]);
            // The shape functions at xi serve the scalar and, if kept, the position.
            let w = cell::shape_weights::<S>(xi);
            let s = if c.cell_field { c.s[0] } else { cell::combine_scalars::<S>(&w, c.s) };
            let u = rng.uniform();
            // keep = rho / rho_hat (times |det J| / J_max <= 1 in non-affine cells): a candidate
            // with u >= rho / rho_hat is rejected without computing the Jacobian.
            let keep = c.density.rho(s) / rho_hat;
            if u >= keep {
                continue;
            }
            match constant_normal {
                Some(normal) => sink.push(m, cell::combine_points::<S>(&w, c.x), s, normal),
                None => {
                    // One Jacobian serves the acceptance test and the normal.
                    let (j, g) = cell::jacobian_and_local_gradient::<S>(c.x, c.s, xi);
                    if !affine && u >= keep * (det3(&j).abs() / j_max) {
                        continue;
                    }
                    let normal = if c.cell_field { NO_NORMAL } else { encode_normal(solve_rows(&j, g)) };
                    sink.push(m, cell::combine_points::<S>(&w, c.x), s, normal);
                }
            }
        }
    }
}
