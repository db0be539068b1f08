//! The cells as the ray integrator reads them: where a line crosses a cell, and the scalar and
//! shaded colour at a point inside it.
//!
//! - Linear tetrahedra are affine: their faces are planes, so a line's interval inside one is
//!   found exactly by clipping against the four face planes, and the scalar is linear along it.
//!   Each face plane is computed from its three nodes in ascending point-index order (then
//!   oriented inwards by an exact negation), so two tetrahedra sharing a face evaluate the same
//!   plane to the same bits with opposite signs: their intervals along a line meet exactly.
//! - Every other type: the interval is bracketed by sampling the cell's *margin* (how far the
//!   local coordinates `local_from_world(p)` lie inside the reference domain; positive inside)
//!   along the line within the cell's bounding box, and its ends are refined by regula falsi
//!   (Illinois) on the margin. A line that only grazes a corner between two samples is found by
//!   a golden-section search for the margin's maximum (the margin is concave along a line for
//!   convex cells). Each line is assumed to meet a cell in one interval (true for convex
//!   cells and for the mildly curved cells the validity check admits).
//!
//! With a colour field (`Mesh::colour`) the colour scalar is interpolated from its nodal
//! values with the same shape functions (linear in a tetrahedron: `C(x) = c_centre +
//! colour_gradient . (x - centre)`), while the density and the shading normal stay those of
//! the field.
//!
//! Shading follows the renderer (docs/CONVENTIONS.md item 7): `c' = c (k_a + k_d |n.v|) +
//! k_s |n.v|^shininess`, clamped to `[0, 1]`, `n = grad S / |grad S|`, `v` the camera's view
//! direction; cell fields and zero gradients are unshaded. The renderer reads normals from
//! their 16-bit octahedral codes and tabulates the factors; the reference uses the exact
//! normal and formula (the two differ by less than 1e-3).

use crate::cell::{
    self, CellType, Hexahedron, Pyramid, QuadraticHexahedron, QuadraticTetra, Shape, Tetra, Validity, Wedge, MAX_NODES,
};
use crate::geometry::{cross, dot, norm, sub, Vec3};
use crate::mesh::Mesh;
use crate::render::Shading;

use super::bvh::{Aabb, Line};

/// How far `xi` lies inside a cell type's reference domain: positive inside, zero on the
/// boundary, negative outside (the smallest slack of the domain's inequalities).
pub trait Domain: Shape {
    fn margin(xi: Vec3) -> f64;
}

fn simplex_margin(xi: Vec3) -> f64 {
    xi[0].min(xi[1]).min(xi[2]).min(1.0 - xi[0] - xi[1] - xi[2])
}

fn cube_margin(xi: Vec3) -> f64 {
    xi.iter().fold(f64::INFINITY, |m, &v| m.min(v).min(1.0 - v))
}

impl Domain for Tetra {
    fn margin(xi: Vec3) -> f64 {
        simplex_margin(xi)
    }
}
impl Domain for QuadraticTetra {
    fn margin(xi: Vec3) -> f64 {
        simplex_margin(xi)
    }
}
impl Domain for Hexahedron {
    fn margin(xi: Vec3) -> f64 {
        cube_margin(xi)
    }
}
impl Domain for QuadraticHexahedron {
    fn margin(xi: Vec3) -> f64 {
        cube_margin(xi)
    }
}
impl Domain for Pyramid {
    fn margin(xi: Vec3) -> f64 {
        cube_margin(xi)
    }
}
impl Domain for Wedge {
    /// Triangle `r, s >= 0, r + s <= 1` times `t in [0, 1]`.
    fn margin(xi: Vec3) -> f64 {
        xi[0].min(xi[1]).min(1.0 - xi[0] - xi[1]).min(xi[2]).min(1.0 - xi[2])
    }
}

/// The shading factors of one normal: `c' = clamp(c lit + spec, 0, 1)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    pub lit: f64,
    pub spec: f64,
}

impl Light {
    pub const UNSHADED: Light = Light { lit: 1.0, spec: 0.0 };

    #[inline]
    pub fn apply(&self, c: [f64; 3]) -> [f64; 3] {
        c.map(|v| (v * self.lit + self.spec).clamp(0.0, 1.0))
    }
}

/// [`Shading`] with the headlight of one view.
#[derive(Clone, Copy, Debug)]
pub struct Lighting {
    pub shading: Shading,
    /// The camera's view direction (unit).
    pub view: Vec3,
}

impl Lighting {
    /// The factors for world gradient `g` (unshaded when shading is off or `g` is zero).
    #[inline]
    pub fn of_gradient(&self, g: Vec3) -> Light {
        let n = norm(g);
        if !self.shading.enabled || !(n > 0.0) || !n.is_finite() {
            return Light::UNSHADED;
        }
        let ndv = (dot(g, self.view) / n).abs().min(1.0);
        let s = &self.shading;
        Light { lit: s.ambient as f64 + s.diffuse as f64 * ndv, spec: s.specular as f64 * ndv.powf(s.shininess as f64) }
    }
}

/// What the integrator keeps of a valid cell (by value, in one vector of cells: boxing the
/// large tetrahedron variant would cost an allocation per cell).
#[derive(Clone, Copy, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum Geometry {
    /// A linear tetrahedron: inward face planes `n.x + d >= 0` as `[n, d]`, the scalar
    /// `S(x) = s_centre + gradient . (x - centre)`, the colour scalar `C(x) = c_centre +
    /// colour_gradient . (x - centre)` (`S` itself without a colour field), and its (constant)
    /// shading.
    Tetra {
        planes: [[f64; 4]; 4],
        centre: Vec3,
        s_centre: f64,
        gradient: Vec3,
        c_centre: f64,
        colour_gradient: Vec3,
        light: Light,
    },
    /// Any other type, read from the mesh when it is crossed.
    General { ty: CellType },
}

#[derive(Clone, Copy, Debug)]
pub struct Prepared {
    /// The mesh's cell index.
    pub cell: u32,
    pub bounds: Aabb,
    /// The integration step in view depth inside this cell.
    pub step: f64,
    pub geometry: Geometry,
}

/// Prepare cell `c`, or report why it is skipped (the sampler's validity check).
pub fn prepare(mesh: &Mesh, c: usize, lighting: &Lighting, step: f64, dt: f64) -> Result<Prepared, Validity> {
    let ty = mesh.cell_type(c);
    let mut x = [[0.0; 3]; MAX_NODES];
    let mut s = [0.0; MAX_NODES];
    let n = mesh.gather(c, &mut x, &mut s);
    let (x, s) = (&x[..n], &s[..n]);
    let validity = crate::with_shape!(ty, S => cell::validity::<S>(x));
    if validity != Validity::Valid {
        return Err(validity);
    }
    // The cell size of the validity check: the largest node distance from node 0.
    let size = x.iter().map(|&p| norm(sub(p, x[0]))).fold(0.0, f64::max);
    let geometry = match ty {
        CellType::Tetra => {
            let ids = &mesh.connectivity[mesh.offsets[c] as usize..mesh.offsets[c + 1] as usize];
            let mut planes = [[0.0; 4]; 4];
            for (opposite, plane) in planes.iter_mut().enumerate() {
                let mut face: Vec<i64> = (0..4).filter(|&k| k != opposite).map(|k| ids[k]).collect();
                face.sort_unstable();
                let p = |i: i64| mesh.points[i as usize];
                let nrm = cross(sub(p(face[1]), p(face[0])), sub(p(face[2]), p(face[0])));
                let d = -dot(nrm, p(face[0]));
                let inward = dot(nrm, x[opposite]) + d >= 0.0;
                let sign = if inward { 1.0 } else { -1.0 };
                *plane = [sign * nrm[0], sign * nrm[1], sign * nrm[2], sign * d];
            }
            let centre = Tetra::centroid();
            let gradient = cell::world_gradient::<Tetra>(x, s, centre);
            let light = if mesh.is_cell_field() { Light::UNSHADED } else { lighting.of_gradient(gradient) };
            let s_centre = cell::interpolate::<Tetra>(s, centre);
            let gradient = if mesh.is_cell_field() { [0.0; 3] } else { gradient };
            let (c_centre, colour_gradient) = match mesh.colour {
                Some(colour) => {
                    let mut cs = [0.0; MAX_NODES];
                    mesh.gather_colour(c, &mut cs);
                    let cs = &cs[..n];
                    let g = match colour {
                        crate::mesh::Field::Cell(_) => [0.0; 3],
                        crate::mesh::Field::Point(_) => cell::world_gradient::<Tetra>(x, cs, centre),
                    };
                    (cell::interpolate::<Tetra>(cs, centre), g)
                }
                None => (s_centre, gradient),
            };
            Geometry::Tetra {
                planes,
                centre: cell::world_from_local::<Tetra>(x, centre),
                s_centre,
                gradient,
                c_centre,
                colour_gradient,
                light,
            }
        }
        _ => Geometry::General { ty },
    };
    Ok(Prepared { cell: c as u32, bounds: Aabb::of_points(x), step: step * dt.min(size) / dt, geometry })
}

/// The interval of `line` inside the tetrahedron with these planes, within `[z0, z1]`.
#[inline]
pub fn tetra_interval(planes: &[[f64; 4]; 4], line: &Line, mut z0: f64, mut z1: f64) -> Option<(f64, f64)> {
    let (o, d) = (line.origin, line.direction);
    for p in planes {
        let v = p[0] * o[0] + p[1] * o[1] + p[2] * o[2] + p[3];
        let s = p[0] * d[0] + p[1] * d[1] + p[2] * d[2];
        // Inside where v + z s >= 0.
        if s > 0.0 {
            z0 = z0.max(-v / s);
        } else if s < 0.0 {
            z1 = z1.min(-v / s);
        } else if v < 0.0 {
            return None;
        }
    }
    (z0 < z1).then_some((z0, z1))
}

/// Margins above `-MARGIN_SLACK` count as inside: well above the rounding of local coordinates
/// (Newton stops at `1e-10 h` in world space, and loses more near a pyramid's apex), well below
/// any length that matters (a cell claims about `1e-6 h` beyond its faces, more along lines
/// that cross a face at a shallow angle; inside the mesh the overlap with its neighbour's
/// interval is counted once).
const MARGIN_SLACK: f64 = 1e-6;
/// Samples along the bounding-box chord that bracket a general cell's interval.
const SCAN: usize = 8;
/// Iterations of the golden-section search for a grazing line's inside point.
const GOLDEN_ITERATIONS: usize = 40;
/// Iteration limit of the end-point refinement.
const REFINE_ITERATIONS: usize = 60;

/// The interval of `line` inside a general cell with nodes `x`, within its bounding-box chord
/// `[za, zb]` (see the module comment).
pub fn general_interval<S: Domain>(x: &[Vec3], line: &Line, za: f64, zb: f64) -> Option<(f64, f64)> {
    // Inside means a margin above -MARGIN_SLACK: a line running in a face shared by two cells
    // is then inside both (the caller counts the overlap once) rather than in neither.
    let margin = |z: f64| match cell::local_from_world::<S>(x, line.at(z)) {
        Some(xi) => S::margin(xi) + MARGIN_SLACK,
        None => f64::NEG_INFINITY,
    };
    let w = (zb - za) / SCAN as f64;
    if !(w > 0.0) {
        return None;
    }
    let z_at = |i: usize| if i == SCAN { zb } else { za + i as f64 * w };
    let mut m = [0.0; SCAN + 1];
    for (i, mi) in m.iter_mut().enumerate() {
        *mi = margin(z_at(i));
    }
    let tol = 1e-10 * (zb - za);
    let (first, last) = match (m.iter().position(|&v| v > 0.0), m.iter().rposition(|&v| v > 0.0)) {
        (Some(a), Some(b)) => (a, b),
        _ => {
            // No sample inside: search for the margin's maximum next to the best sample, if the
            // concave bound of its neighbours' secants allows a positive value there.
            let best = (0..=SCAN).max_by(|&a, &b| m[a].total_cmp(&m[b])).unwrap();
            if !m[best].is_finite() {
                return None;
            }
            let left = if best > 0 { m[best] - m[best - 1] } else { f64::INFINITY };
            let right = if best < SCAN { m[best] - m[best + 1] } else { f64::INFINITY };
            let slope = left.max(right);
            if m[best] + slope <= 0.0 && slope.is_finite() {
                return None;
            }
            let a = z_at(best.saturating_sub(1));
            let b = z_at((best + 1).min(SCAN));
            let (z, _) = golden_inside(&margin, a, b)?;
            let entry = refine(&margin, a, margin(a), z, tol);
            let exit = refine(&margin, b, margin(b), z, tol);
            return (entry < exit).then_some((entry, exit));
        }
    };
    let entry = if first == 0 { za } else { refine(&margin, z_at(first - 1), m[first - 1], z_at(first), tol) };
    let exit = if last == SCAN { zb } else { refine(&margin, z_at(last + 1), m[last + 1], z_at(last), tol) };
    (entry < exit).then_some((entry, exit))
}

/// A point of `[a, b]` where `f > 0`, by golden-section search for the maximum of `f`.
fn golden_inside(f: &impl Fn(f64) -> f64, mut a: f64, mut b: f64) -> Option<(f64, f64)> {
    const G: f64 = 0.618_033_988_749_894_9;
    let mut c = b - G * (b - a);
    let mut d = a + G * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..GOLDEN_ITERATIONS {
        if fc > 0.0 {
            return Some((c, fc));
        }
        if fd > 0.0 {
            return Some((d, fd));
        }
        if fc >= fd {
            b = d;
            (d, fd) = (c, fc);
            c = b - G * (b - a);
            fc = f(c);
        } else {
            a = c;
            (c, fc) = (d, fd);
            d = a + G * (b - a);
            fd = f(d);
        }
    }
    None
}

/// The boundary point between `z_out` (where `f = f_out <= 0`) and `z_in` (where `f > 0`), by
/// regula falsi with the Illinois modification (bisection where `f` is not finite), to `tol`.
fn refine(f: &impl Fn(f64) -> f64, mut z_out: f64, mut f_out: f64, mut z_in: f64, tol: f64) -> f64 {
    if f_out > 0.0 {
        return z_out;
    }
    let mut f_in = f(z_in);
    let mut side = 0i8;
    for _ in 0..REFINE_ITERATIONS {
        if (z_in - z_out).abs() <= tol {
            break;
        }
        let mid = 0.5 * (z_out + z_in);
        let mut z =
            if f_out.is_finite() && f_in.is_finite() { z_out + (z_in - z_out) * (f_out / (f_out - f_in)) } else { mid };
        let (lo, hi) = if z_out < z_in { (z_out, z_in) } else { (z_in, z_out) };
        if !(z > lo && z < hi) {
            z = mid;
        }
        let fz = f(z);
        if fz > 0.0 {
            (z_in, f_in) = (z, fz);
            if side == 1 {
                f_out *= 0.5;
            }
            side = 1;
        } else {
            (z_out, f_out) = (z, fz);
            if side == -1 {
                f_in *= 0.5;
            }
            side = -1;
        }
    }
    0.5 * (z_out + z_in)
}

/// The scalar, the colour scalar and the shading at world point `p` of a general cell with
/// nodes `x`, nodal scalars `s` and nodal colour scalars `colour` (`None`: the scalar colours),
/// or `None` where the world-to-local map does not converge.
#[inline]
pub fn evaluate<S: Shape>(
    x: &[Vec3],
    s: &[f64],
    colour: Option<&[f64]>,
    p: Vec3,
    cell_field: bool,
    lighting: &Lighting,
) -> Option<(f64, f64, Light)> {
    let xi = cell::local_from_world::<S>(x, p)?;
    let scalar = cell::interpolate::<S>(s, xi);
    let colour = colour.map_or(scalar, |c| cell::interpolate::<S>(c, xi));
    // A constant cell has no gradient (the sampler's rule: sampling::no_gradient).
    let flat = s.iter().all(|&v| v == s[0]);
    let light = if cell_field || flat { Light::UNSHADED } else { lighting.of_gradient(cell::world_gradient::<S>(x, s, xi)) };
    Some((scalar, colour, light))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::Stream;

    fn check_margin<S: Domain>() {
        let mut rng = Stream::new(9, 0, 0);
        for _ in 0..5000 {
            let xi = [rng.uniform() * 1.6 - 0.3, rng.uniform() * 1.6 - 0.3, rng.uniform() * 1.6 - 0.3];
            assert_eq!(S::margin(xi) >= 0.0, S::contains(xi, 0.0), "{:?} at {xi:?}", S::TYPE);
        }
        assert!(S::margin(S::centroid()) > 0.0);
    }

    #[test]
    fn margins_agree_with_the_reference_domains() {
        check_margin::<Tetra>();
        check_margin::<Hexahedron>();
        check_margin::<Wedge>();
        check_margin::<Pyramid>();
        check_margin::<QuadraticTetra>();
        check_margin::<QuadraticHexahedron>();
    }

    #[test]
    fn general_intervals_match_the_exact_ones_of_a_tetrahedron() {
        // The general search on a tetrahedron against its exact plane clip.
        let x = [[0.1, -0.2, 0.3], [2.0, 0.1, 0.0], [0.4, 1.7, 0.2], [0.3, 0.5, 1.9]];
        let mut planes = [[0.0; 4]; 4];
        for (k, plane) in planes.iter_mut().enumerate() {
            let f: Vec<Vec3> = (0..4).filter(|&i| i != k).map(|i| x[i]).collect();
            let n = cross(sub(f[1], f[0]), sub(f[2], f[0]));
            let d = -dot(n, f[0]);
            let sign = if dot(n, x[k]) + d >= 0.0 { 1.0 } else { -1.0 };
            *plane = [sign * n[0], sign * n[1], sign * n[2], sign * d];
        }
        let bounds = Aabb::of_points(&x);
        let mut rng = Stream::new(10, 0, 0);
        let (mut hits, mut grazes) = (0, 0);
        for _ in 0..3000 {
            let o = [rng.uniform() * 2.4 - 0.2, rng.uniform() * 2.4 - 0.2, -1.0];
            let d = [rng.uniform() - 0.5, rng.uniform() - 0.5, 1.0];
            let line = Line::new(o, d, f64::NEG_INFINITY, f64::INFINITY);
            let Some((za, zb)) = line.clip(&bounds) else { continue };
            let exact = tetra_interval(&planes, &line, za, zb);
            let found = general_interval::<Tetra>(&x, &line, za, zb);
            match (exact, found) {
                (Some(e), Some(f)) => {
                    // The general search widens the interval by the margin slack (1e-6 in local
                    // coordinates: more along lines that cross a face at a shallow angle).
                    assert!((e.0 - f.0).abs() < 1e-4 && (e.1 - f.1).abs() < 1e-4, "{e:?} vs {f:?}");
                    assert!(f.0 <= e.0 && f.1 >= e.1, "{f:?} inside {e:?}");
                    hits += 1;
                    if e.1 - e.0 < (zb - za) / SCAN as f64 {
                        grazes += 1;
                    }
                }
                (None, None) => {}
                (Some(e), None) => assert!(e.1 - e.0 < 1e-6, "missed {e:?} in [{za}, {zb}]"),
                (None, Some(f)) => assert!(f.1 - f.0 < 1e-4, "found {f:?} outside"),
            }
        }
        assert!(hits > 500 && grazes > 20, "{hits} hits, {grazes} grazing");
    }
}
