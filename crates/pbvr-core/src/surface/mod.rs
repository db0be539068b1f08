//! Surfaces drawn in the same ensemble as the particles (the paper's Fig. 8): triangle meshes
//! with an opacity and a colour (fixed, or the colour map of a per-vertex scalar).
//!
//! A surface of opacity `alpha` is an opacity step on every ray that crosses it: the ray's
//! colour gains `T alpha c'` (with `T` the transmittance in front of it and `c'` the shaded
//! colour) and its transmittance is multiplied by `1 - alpha` (docs/CONVENTIONS.md item 22).
//! The renderer draws it per pixel, whatever the particle size and the zoom
//! (`render/surfaces.rs`); the reference renderer crosses it on the pixel's central ray.
//!
//! The geometry comes from the mesh (its boundary, `boundary.rs`; isosurfaces of the field,
//! `isosurface.rs`) or from files (read in Python).

pub mod boundary;
pub mod isosurface;

pub use boundary::{boundary, external_faces, face_corner_keys, local_faces, tessellate_faces, FaceTriangles};
pub use isosurface::{isosurface, plane_section};

use crate::error::{Error, Result};
use crate::geometry::Vec3;

/// What colours a surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SurfaceColour {
    /// One RGB colour in `[0, 1]`.
    Fixed([f32; 3]),
    /// The renderer's colour map of the per-vertex scalars (interpolated over each triangle).
    Scalars,
}

/// A triangle mesh with per-vertex normals and scalars when it has them.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceMesh {
    pub positions: Vec<Vec3>,
    pub triangles: Vec<[u32; 3]>,
    /// Per-vertex normals (any length; zero = unshaded); without them each triangle is shaded
    /// with its own plane's normal.
    pub normals: Option<Vec<[f32; 3]>>,
    /// Per-vertex scalars (the field, or the colour field), for [`SurfaceColour::Scalars`].
    pub scalars: Option<Vec<f32>>,
}

impl SurfaceMesh {
    pub fn check(&self) -> Result<()> {
        let n = self.positions.len();
        if let Some(t) = self.triangles.iter().find(|t| t.iter().any(|&i| i as usize >= n)) {
            return Err(Error::Invalid(format!("surface triangle {t:?} indexes past its {n} vertices")));
        }
        if self.positions.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(Error::Invalid("surface vertices hold NaN or Inf coordinates".into()));
        }
        if self.normals.as_ref().is_some_and(|v| v.len() != n) || self.scalars.as_ref().is_some_and(|v| v.len() != n) {
            return Err(Error::Invalid(format!("surface normals and scalars need one value per vertex ({n})")));
        }
        if self.scalars.as_ref().is_some_and(|v| v.iter().any(|s| !s.is_finite())) {
            return Err(Error::Invalid("surface scalars hold NaN or Inf".into()));
        }
        Ok(())
    }
}

/// A surface as drawn: its mesh, opacity and colour.
#[derive(Clone, Debug, PartialEq)]
pub struct Surface {
    pub mesh: SurfaceMesh,
    /// Opacity in `[0, 1]`: the fraction of the light behind that it blocks.
    pub alpha: f32,
    pub colour: SurfaceColour,
}

impl Surface {
    pub fn check(&self) -> Result<()> {
        self.mesh.check()?;
        if !(0.0..=1.0).contains(&self.alpha) {
            return Err(Error::Invalid(format!("a surface opacity must be in [0, 1], got {}", self.alpha)));
        }
        match self.colour {
            SurfaceColour::Fixed(c) if !c.iter().all(|v| (0.0..=1.0).contains(v)) => {
                Err(Error::Invalid(format!("a surface colour must be RGB in [0, 1], got {c:?}")))
            }
            SurfaceColour::Scalars if self.mesh.scalars.is_none() => {
                Err(Error::Invalid("a surface coloured by the field needs per-vertex scalars".into()))
            }
            _ => Ok(()),
        }
    }

    /// A digest of everything that changes the surface's pixels (films of different surfaces
    /// do not merge).
    pub fn digest(&self) -> u64 {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        let mut eat = |v: u64| h = (h ^ v).wrapping_mul(0x100_0000_01b3).rotate_left(7);
        eat(self.alpha.to_bits() as u64);
        match self.colour {
            SurfaceColour::Fixed(c) => c.iter().for_each(|v| eat(v.to_bits() as u64)),
            SurfaceColour::Scalars => eat(u64::MAX),
        }
        self.mesh.positions.iter().flatten().for_each(|v| eat(v.to_bits()));
        self.mesh.triangles.iter().flatten().for_each(|&v| eat(v as u64));
        if let Some(n) = &self.mesh.normals {
            n.iter().flatten().for_each(|v| eat(v.to_bits() as u64));
        }
        if let Some(s) = &self.mesh.scalars {
            s.iter().for_each(|v| eat(v.to_bits() as u64));
        }
        h
    }
}
