//! The particle set: L_R ensemble members, each an independent set of opaque particles.
//!
//! Storage is structure-of-arrays, grouped by member: member `m` owns indices
//! `member_offsets[m]..member_offsets[m + 1]`. Each particle takes 20 bytes: position
//! (3 x f32, world units), scalar (f32, the field value, so colour maps change without
//! resampling) and normal (u32, octahedral encoding of grad S / |grad S|, two 16-bit halves;
//! 0 means "no normal": zero gradient or a cell field). A set sampled with a colour field
//! also keeps each particle's colour value (f32, the colour field at the particle): 24 bytes
//! per particle then.

use crate::geometry::Vec3;

pub const BYTES_PER_PARTICLE: usize = 12 + 4 + 4;
/// Bytes of a particle's colour value, when the set has them.
pub const BYTES_PER_COLOUR: usize = 4;

/// Normal code meaning "no normal" (the shading then uses the unshaded colour).
pub const NO_NORMAL: u32 = 0;

#[derive(Clone, Debug, Default)]
pub struct ParticleSet {
    pub positions: Vec<[f32; 3]>,
    pub scalars: Vec<f32>,
    pub normals: Vec<u32>,
    /// The colour field's value at each particle (sampled with a colour field), else `None`:
    /// the scalars colour the particles.
    pub colours: Option<Vec<f32>>,
    pub member_offsets: Vec<usize>,
    /// Particle size sigma in world units.
    pub sigma: f64,
    /// The ensemble index of member 0 of this set (a set may hold members `a..b` of a larger
    /// ensemble: member `m` here is member `first_member + m` there).
    pub first_member: usize,
}

/// Borrowed particle arrays (e.g. from numpy), what the renderer reads.
#[derive(Clone, Copy, Debug)]
pub struct ParticleView<'a> {
    pub positions: &'a [[f32; 3]],
    pub scalars: &'a [f32],
    pub normals: &'a [u32],
    pub member_offsets: &'a [usize],
    pub sigma: f64,
    /// See [`ParticleSet::first_member`].
    pub first_member: usize,
}

impl ParticleSet {
    pub fn view(&self) -> ParticleView<'_> {
        ParticleView {
            positions: &self.positions,
            scalars: &self.scalars,
            normals: &self.normals,
            member_offsets: &self.member_offsets,
            sigma: self.sigma,
            first_member: self.first_member,
        }
    }
    pub fn len(&self) -> usize {
        self.positions.len()
    }
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
    pub fn repetitions(&self) -> usize {
        self.member_offsets.len().saturating_sub(1)
    }
    pub fn nbytes(&self) -> usize {
        self.len() * BYTES_PER_PARTICLE + self.colours.as_ref().map_or(0, |c| c.len() * BYTES_PER_COLOUR)
    }

    /// The view the renderer reads, coloured by the colour values when the set has them
    /// (they take the scalars' place: the colour map and range apply to them).
    pub fn coloured_view(&self) -> ParticleView<'_> {
        ParticleView { scalars: self.colours.as_deref().unwrap_or(&self.scalars), ..self.view() }
    }
}

impl<'a> ParticleView<'a> {
    pub fn repetitions(&self) -> usize {
        self.member_offsets.len().saturating_sub(1)
    }
    pub fn member(&self, m: usize) -> std::ops::Range<usize> {
        self.member_offsets[m]..self.member_offsets[m + 1]
    }
}

/// Octahedral encoding of the direction of `g` (Meyer et al. 2010) into two 16-bit unorms.
/// A zero or non-finite gradient gives [`NO_NORMAL`].
#[inline]
pub fn encode_normal(g: Vec3) -> u32 {
    let l1 = g[0].abs() + g[1].abs() + g[2].abs();
    if !(l1 > 0.0) || !l1.is_finite() {
        return NO_NORMAL;
    }
    let (mut x, mut y) = (g[0] / l1, g[1] / l1);
    if g[2] < 0.0 {
        let (ox, oy) = (x, y);
        x = (1.0 - oy.abs()) * if ox >= 0.0 { 1.0 } else { -1.0 };
        y = (1.0 - ox.abs()) * if oy >= 0.0 { 1.0 } else { -1.0 };
    }
    let q = |v: f64| ((v * 0.5 + 0.5) * 65535.0).round().clamp(0.0, 65535.0) as u32;
    let code = q(x) | (q(y) << 16);
    // (0, 0) is the corner (-1, -1), i.e. direction -z, which (1, 1) also encodes.
    if code == NO_NORMAL {
        0xFFFF_FFFF
    } else {
        code
    }
}

/// Inverse of [`encode_normal`]: a unit vector, or `None` for [`NO_NORMAL`].
#[inline]
pub fn decode_normal(code: u32) -> Option<[f32; 3]> {
    (code != NO_NORMAL).then(|| octahedral_unit(code))
}

/// The unit vector of an octahedral code (any code; [`NO_NORMAL`] decodes to a direction too,
/// which callers must set apart). Branch-free (the lower hemisphere is unfolded with selects),
/// so that the renderer's shading loop vectorises; the one decoder of the crate.
#[inline(always)]
pub(crate) fn octahedral_unit(code: u32) -> [f32; 3] {
    const SCALE: f32 = 2.0 / 65535.0;
    let x = (code & 0xFFFF) as f32 * SCALE - 1.0;
    let y = (code >> 16) as f32 * SCALE - 1.0;
    let z = 1.0 - x.abs() - y.abs();
    let fold = z < 0.0;
    let (fx, fy) = ((1.0 - y.abs()).copysign(x), (1.0 - x.abs()).copysign(y));
    let (x, y) = (if fold { fx } else { x }, if fold { fy } else { y });
    let inv = 1.0 / (x * x + y * y + z * z).sqrt();
    [x * inv, y * inv, z * inv]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::Stream;

    /// The arrays of a set take BYTES_PER_PARTICLE (20) bytes per particle, as `nbytes`
    /// reports: a change of a field's type shows here.
    #[test]
    fn particles_take_twenty_bytes() {
        let n = 1000;
        let set = ParticleSet {
            positions: vec![[0.0; 3]; n],
            scalars: vec![0.0; n],
            normals: vec![0; n],
            colours: None,
            member_offsets: vec![0, n],
            sigma: 1.0,
            first_member: 0,
        };
        let held = std::mem::size_of_val(&set.positions[..]) + std::mem::size_of_val(&set.scalars[..]) + std::mem::size_of_val(&set.normals[..]);
        assert_eq!(held, set.nbytes());
        assert_eq!(set.nbytes(), 20 * n);
        let coloured = ParticleSet { colours: Some(vec![0.0; n]), ..set };
        assert_eq!(coloured.nbytes(), 24 * n);
    }

    #[test]
    fn normal_round_trip_within_a_thousandth() {
        let mut rng = Stream::new(5, 5, 5);
        for _ in 0..20_000 {
            let g = [rng.uniform() - 0.5, rng.uniform() - 0.5, rng.uniform() - 0.5];
            let n = crate::geometry::normalize(g);
            let d = decode_normal(encode_normal(g)).unwrap();
            let err = ((d[0] as f64 - n[0]).powi(2) + (d[1] as f64 - n[1]).powi(2) + (d[2] as f64 - n[2]).powi(2)).sqrt();
            assert!(err < 1e-3, "{g:?} -> {d:?}");
        }
        for axis in [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]] {
            let d = decode_normal(encode_normal(axis)).unwrap();
            for k in 0..3 {
                assert!((d[k] as f64 - axis[k]).abs() < 1e-4);
            }
        }
        assert_eq!(encode_normal([0.0; 3]), NO_NORMAL);
        assert_eq!(decode_normal(NO_NORMAL), None);
    }
}
