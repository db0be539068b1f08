//! Clipping in the samplers (docs/CONVENTIONS.md item 21).
//!
//! The region is a [`ClipRegion`] (half-spaces `(x - p) . n >= 0`, the normal pointing into
//! the kept side); the samplers hold it as [`ClipPlanes`], a copy of at most
//! [`MAX_CLIP_PLANES`] planes that keeps [`super::SamplingOptions`] `Copy`.
//!
//! - **Cells.** Over a cell the signed distance to a plane is `d(xi) = (X(xi) - p) . n =
//!   sum_i N_i(xi) d_i` with `d_i = (X_i - p) . n` (the shape functions sum to one): the
//!   interpolant of the nodal distances, a polynomial of the cell's geometric degree. The
//!   type's `Shape::scalar_bounds` of the `d_i` bounds it over the cell (the nodal range for
//!   linear and multilinear cells, the Bernstein coefficients for quadratic ones). A cell whose
//!   upper bound is below 0 for one plane is wholly outside: it is skipped before any random
//!   number is drawn ([`CellClip::Outside`]). A cell whose lower bound is at least 0 for every
//!   plane is wholly inside ([`CellClip::Inside`]): its particles need no test. The others
//!   ([`CellClip::Straddles`]) test each particle.
//! - **Particles.** A particle of a straddling cell is kept when `clip.contains(x)` at its
//!   world position `x`, computed in f64 before rounding to f32.
//! - **Exactness.** A Poisson process of intensity `rho` restricted to a region is the Poisson
//!   process of intensity `rho 1_region` (restriction is independent thinning with keep
//!   probability 1 inside, 0 outside), so a clipped `poisson` set is an exact sample of the
//!   clipped volume. The random streams are keyed by `(seed, cell id, stream word)` and a
//!   rejection draws nothing more: the clipped set is the unclipped set less its particles
//!   outside, in the same order, for every sampler (`metropolis` and `uniform` keep their
//!   counts `R = V rho(S(centroid))` and their chains; an outside particle is dropped where it
//!   would have been emitted, the chain moving on as without the clip).

use crate::cell::{Shape, MAX_NODES};
use crate::clip::{ClipRegion, Plane};
use crate::error::{Error, Result};
use crate::geometry::Vec3;
use crate::mesh::Mesh;

/// The most planes a sampling pass takes (a box is six).
pub const MAX_CLIP_PLANES: usize = 16;

/// The planes of a clip region, held by value (see the module notes); empty: no clipping.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClipPlanes {
    planes: [Plane; MAX_CLIP_PLANES],
    n: u8,
}

impl Default for ClipPlanes {
    fn default() -> Self {
        ClipPlanes { planes: [Plane { point: [0.0; 3], normal: [0.0, 0.0, 1.0] }; MAX_CLIP_PLANES], n: 0 }
    }
}

impl ClipPlanes {
    /// The planes of `region` (at most [`MAX_CLIP_PLANES`]).
    pub fn new(region: &ClipRegion) -> Result<Self> {
        if region.planes.len() > MAX_CLIP_PLANES {
            return Err(Error::Invalid(format!(
                "a clip region of {} planes: sampling takes at most {MAX_CLIP_PLANES} (a box counts six)",
                region.planes.len()
            )));
        }
        let mut c = ClipPlanes::default();
        c.planes[..region.planes.len()].copy_from_slice(&region.planes);
        c.n = region.planes.len() as u8;
        Ok(c)
    }

    pub fn planes(&self) -> &[Plane] {
        &self.planes[..self.n as usize]
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The region as a [`ClipRegion`].
    pub fn region(&self) -> ClipRegion {
        ClipRegion { planes: self.planes().to_vec() }
    }

    /// Whether `x` is kept (on the kept side of every plane, boundary included).
    #[inline]
    pub fn contains(&self, x: Vec3) -> bool {
        self.planes().iter().all(|p| p.distance(x) >= 0.0)
    }

    /// Where cell `c` of `mesh` (of shape `S`) lies with respect to the region (module notes).
    pub(crate) fn cell<S: Shape>(&self, mesh: &Mesh, c: usize) -> CellClip {
        if self.is_empty() {
            return CellClip::Inside;
        }
        let (a, b) = (mesh.offsets[c] as usize, mesh.offsets[c + 1] as usize);
        let nodes = &mesh.connectivity[a..b];
        let mut d = [0.0; MAX_NODES];
        let mut inside = true;
        for p in self.planes() {
            for (k, &i) in nodes.iter().enumerate() {
                d[k] = p.distance(mesh.points[i as usize]);
            }
            let (lo, hi) = S::scalar_bounds(&d[..nodes.len()]);
            if hi < 0.0 {
                return CellClip::Outside;
            }
            inside &= lo >= 0.0;
        }
        if inside {
            CellClip::Inside
        } else {
            CellClip::Straddles
        }
    }
}

/// A cell against the clip region.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum CellClip {
    /// Wholly inside (or no region): every particle is kept.
    Inside,
    /// Wholly outside one plane: skipped.
    Outside,
    /// Possibly both: each particle is tested.
    Straddles,
}
