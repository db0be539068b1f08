//! The reference renderer: the emission-absorption integral that PBVR images converge to
//! (the test oracle; docs/CONVENTIONS.md items 2-3 give the optical model and the footprint
//! rule it integrates).
//!
//! For each pixel the expected PBVR image is
//!
//! ```text
//! E[B] = integral <c' tau>(z) T(z) dz + T(inf) background,   T(z) = exp(-integral_0^z <tau> dz')
//! ```
//!
//! where `z` is **view depth** and `<.>` is the mean over the `sigma x sigma` square around the
//! pixel's ray in the plane of constant depth `z`: under the footprint rule a particle covers
//! the pixel centre exactly when its centre lies in that square, so the particles that can
//! show in the pixel fill a tube of cross-section `sigma^2` in planes of constant depth, and a
//! member's first hit is the first particle of a Poisson process of rate `<tau>` per unit of
//! view depth. `tau = rho sigma^2` is [`DensityFunction::tau`] (the very table the sampler
//! realises, with its cap), `c'` the colour of the colour table at the scalar, shaded as the
//! renderer shades it (deferred: the gradient normal, a headlight along the camera's view
//! direction; cell fields unshaded). For a perspective camera the optical depth is measured
//! along view depth, not ray length (at a ray angle theta the two differ by cos theta).
//!
//! The integrator:
//! - **Footprint**: `K x K` parallel lines per pixel (`supersample = K`, default 4) through the
//!   centres of a `K x K` grid over the footprint square, all parametrised by view depth
//!   (`p(z) = eye + a right + b up + z d` with `d . forward = 1`). At `w = 1` the square is the
//!   pixel. The mean `<.>` is taken per depth step over the `K^2` lines, before compositing,
//!   as the Poisson model requires (averaging `K^2` separate ray images would differ at second
//!   order in the variation of `tau` across the footprint).
//! - **Cells**: each line walks a BVH of the valid cells' bounding boxes (median split, up to 8
//!   cells per leaf) once, and collects the depth interval it spends in each cell it crosses
//!   (exact plane clipping for linear tetrahedra, a bracketed search on `local_from_world` for
//!   the other types; see `cells.rs`). Intervals are sorted by entry depth and made disjoint:
//!   where two overlap (a line running in a face two cells share) the overlap is counted once,
//!   for the cell entered first. Degenerate and inverted cells are skipped, as sampling skips
//!   them.
//! - **Steps**: depth is cut into steps of length `step` on the grid `k step` (default
//!   `step = dt / 4`). Inside a cell of size `h` (the largest node distance from node 0) a
//!   step is further cut into pieces of at most `step min(dt, h) / dt`: by default
//!   `dz = min(dt, h) / 4`, a quarter of the opacity unit distance or of the cell crossed,
//!   whichever is smaller. Cell boundaries always end pieces, so a piece never straddles the
//!   jump of a gradient (normal) between cells. Each piece is integrated by the midpoint rule
//!   (`tau` and `c' tau` at its centre times its depth length); their means over the `K^2`
//!   lines give the step's optical depth `A` and emission `E`, composited with the exact
//!   transmittance of a homogeneous step: `C += T E (1 - exp(-A)) / A`, `T *= exp(-A)`.
//!   Marching stops once `T < 1e-9` (what is left can change the pixel by less than that).
//!   The error is second order in the step; `tests/reference.rs` bounds the change when the
//!   step is halved.
//! - **Perspective near plane**: depths below the renderer's near plane (where footprints
//!   would exceed [`MAX_FOOTPRINT`] pixels) are not integrated, as the renderer drops the
//!   particles there.
//! - **Clipping** ([`ReferenceOptions::clip`], a convex [`ClipRegion`]): `tau = 0` outside the
//!   region, so each line's depth range is cut to [`ClipRegion::line_interval`] before its
//!   cells are found. Cell intervals then end exactly at the clip planes, and a piece never
//!   straddles a plane.
//! - **Colour field** (`mesh.colour`): `c` is the colour table at the colour field's value
//!   (interpolated with the cell's shape functions at the sample point), `tau` and the shading
//!   normal come from the field.
//! - **Surfaces** ([`ReferenceOptions::surfaces`]): each surface is an opacity step on the
//!   pixel's central ray, the ray the renderer draws surfaces on (`surfaces.rs`). At a
//!   crossing at depth `z_s` with opacity `alpha` and shaded colour `c'_s`,
//!   `C += T(z_s) alpha c'_s`, `T *= 1 - alpha`, where `T(z_s)` is the transmittance of the
//!   volume and of the surfaces in front. The depth steps are split at the crossings (the
//!   volume is integrated piecewise between them); crossings are taken in depth order, and
//!   those in front of the near plane are ignored, as the renderer ignores them.
//!
//! Pixels are computed independently, in parallel over rows: the image does not depend on
//! the thread count.

mod bvh;
mod cells;
mod surfaces;

pub use bvh::{Aabb, Bvh, Line};

use rayon::prelude::*;

use crate::camera::Camera;
use crate::cell::{Validity, MAX_NODES};
use crate::clip::ClipRegion;
use crate::density::DensityFunction;
use crate::error::{Error, Result};
use crate::geometry::{add, norm, scale, sub};
use crate::mesh::Mesh;
use crate::render::{ColourMap, Shading, MAX_FOOTPRINT};
use crate::surface::Surface;

use cells::{Geometry, Light, Lighting, Prepared};
use surfaces::{Crossing, Surfaces};

/// The default footprint supersampling: `K x K` lines per pixel.
pub const DEFAULT_SUPERSAMPLE: u32 = 4;
/// The default step in view depth as a fraction of the opacity unit distance `dt`.
pub const DEFAULT_STEP_FRACTION: f64 = 0.25;
/// The largest supported `K`.
pub const MAX_SUPERSAMPLE: u32 = 16;
/// The smallest step allowed, as steps per bounding-box diagonal.
pub const MAX_STEPS_PER_DIAGONAL: f64 = 1e7;
/// Marching stops once the transmittance falls below this.
pub const MIN_TRANSMITTANCE: f64 = 1e-9;

#[derive(Clone, Debug)]
pub struct ReferenceOptions {
    pub width: u32,
    pub height: u32,
    pub background: [f32; 3],
    pub shading: Shading,
    /// `K`: the footprint is sampled by `K x K` lines.
    pub supersample: u32,
    /// The step in view depth (world units) where cells are at least `dt` in size;
    /// `None`: `dt / 4`. In a cell of size `h < dt` the step is `step h / dt`.
    pub step: Option<f64>,
    /// The volume is integrated inside this region only (empty: everywhere).
    pub clip: ClipRegion,
    /// Surfaces composited with the volume on each pixel's central ray.
    pub surfaces: Vec<Surface>,
}

impl Default for ReferenceOptions {
    fn default() -> Self {
        ReferenceOptions {
            width: 512,
            height: 512,
            background: [0.0; 3],
            shading: Shading::default(),
            supersample: DEFAULT_SUPERSAMPLE,
            step: None,
            clip: ClipRegion::default(),
            surfaces: Vec::new(),
        }
    }
}

/// What the integrator did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ReferenceStats {
    pub cells: u64,
    pub degenerate: u64,
    pub inverted: u64,
    /// The step used (world units of view depth).
    pub step: f64,
    /// Lines integrated (`K^2` per pixel).
    pub lines: u64,
    /// Cell intervals the lines crossed.
    pub intervals: u64,
    /// Midpoint samples evaluated.
    pub samples: u64,
    /// Surface crossings composited (over all central rays).
    pub crossings: u64,
}

/// An RGB float image, row 0 at the top, `rgb[(j * width + i) * 3 + c]`.
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceImage {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<f32>,
    pub stats: ReferenceStats,
}

/// The colour table in f64, linear between entries (as the renderer reads it).
struct Palette {
    table: Vec<[f64; 3]>,
    smin: f64,
    scale: f64,
}

impl Palette {
    fn new(c: &ColourMap) -> Palette {
        Palette {
            table: c.table.iter().map(|v| v.map(|x| x as f64)).collect(),
            smin: c.smin,
            scale: (c.table.len() - 1) as f64 / (c.smax - c.smin),
        }
    }

    #[inline]
    fn colour(&self, s: f64) -> [f64; 3] {
        let last = (self.table.len() - 1) as f64;
        let t = ((s - self.smin) * self.scale).clamp(0.0, last);
        let t = if t.is_nan() { 0.0 } else { t };
        let i = (t as usize).min(self.table.len() - 2);
        let f = t - i as f64;
        let (a, b) = (self.table[i], self.table[i + 1]);
        [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])]
    }
}

/// The time a line spends in one cell: view depths `[z0, z1]`; for tetrahedra the scalar
/// along the line is `s0 + ds z` and the colour scalar `c0 + dc z`.
#[derive(Clone, Copy, Debug)]
struct Interval {
    z0: f64,
    z1: f64,
    /// Index into the prepared cells.
    cell: u32,
    s0: f64,
    ds: f64,
    c0: f64,
    dc: f64,
}

/// Everything the per-pixel work reads.
struct Scene<'a> {
    mesh: &'a Mesh<'a>,
    density: &'a DensityFunction,
    palette: Palette,
    lighting: Lighting,
    cells: Vec<Prepared>,
    bvh: Bvh,
    step: f64,
    surfaces: Surfaces<'a>,
}

/// Per-thread scratch space.
struct Scratch {
    lines: Vec<Line>,
    intervals: Vec<Vec<Interval>>,
    cursor: Vec<usize>,
    stack: Vec<u32>,
    crossings: Vec<Crossing>,
}

#[derive(Clone, Copy, Default)]
struct Counts {
    intervals: u64,
    samples: u64,
    crossings: u64,
}

/// Render the reference image of `mesh` on the current thread pool.
pub fn reference_render(
    mesh: &Mesh,
    density: &DensityFunction,
    colours: &ColourMap,
    camera: &Camera,
    opts: &ReferenceOptions,
) -> Result<ReferenceImage> {
    camera.validate()?;
    crate::render::check_size(opts.width, opts.height, 1)?;
    if opts.supersample == 0 || opts.supersample > MAX_SUPERSAMPLE {
        return Err(Error::Invalid(format!("supersampling {} is outside 1..{MAX_SUPERSAMPLE}", opts.supersample)));
    }
    colours.validate()?;
    let dt = density.unit_distance();
    let step = opts.step.unwrap_or(DEFAULT_STEP_FRACTION * dt);
    if !(step > 0.0 && step.is_finite()) {
        return Err(Error::Invalid(format!("the reference step must be positive, got {step}")));
    }
    let (right, up, forward) = camera.basis();
    let lighting = Lighting { shading: opts.shading, view: forward };

    // Valid cells, their integration data and the BVH over their boxes.
    let prepared: Vec<std::result::Result<Prepared, Validity>> =
        (0..mesh.n_cells()).into_par_iter().map(|c| cells::prepare(mesh, c, &lighting, step, dt)).collect();
    let mut stats = ReferenceStats { cells: mesh.n_cells() as u64, step, ..Default::default() };
    let mut valid = Vec::with_capacity(prepared.len());
    for p in prepared {
        match p {
            Ok(p) => valid.push(p),
            Err(Validity::Degenerate) => stats.degenerate += 1,
            Err(_) => stats.inverted += 1,
        }
    }
    let boxes: Vec<Aabb> = valid.iter().map(|p| p.bounds).collect();
    let extent = boxes.iter().fold(Aabb::EMPTY, |b, c| b.union(c));
    let diagonal = norm(sub(extent.hi, extent.lo));
    if !boxes.is_empty() && diagonal / step > MAX_STEPS_PER_DIAGONAL {
        return Err(Error::Invalid(format!(
            "the reference step {step:.3e} would take more than {MAX_STEPS_PER_DIAGONAL:.0e} steps across the mesh; \
             give a larger step"
        )));
    }
    let surfaces = Surfaces::new(&opts.surfaces)?;
    let scene = Scene {
        mesh,
        density,
        palette: Palette::new(colours),
        lighting,
        bvh: Bvh::build(&boxes),
        cells: valid,
        step,
        surfaces,
    };

    // The pixel lines: perspective lines share the direction of the pixel centre's ray;
    // orthographic ones run along the view axis from the pixel centre's point.
    let (w, h) = (opts.width as usize, opts.height as usize);
    let k = opts.supersample as usize;
    let perspective = !camera.parallel_projection;
    let ppu = camera.pixels_per_unit(1.0, opts.height);
    let sigma = density.sigma();
    let near = if perspective {
        let distance = norm(sub(camera.focal_point, camera.position));
        (1e-4 * distance).max(sigma * ppu / MAX_FOOTPRINT as f64)
    } else {
        f64::NEG_INFINITY
    };
    let offsets: Vec<(f64, f64)> = (0..k * k)
        .map(|q| {
            let (a, b) = (q % k, q / k);
            (sigma * ((a as f64 + 0.5) / k as f64 - 0.5), sigma * ((b as f64 + 0.5) / k as f64 - 0.5))
        })
        .collect();
    let background = opts.background.map(|c| c as f64);

    let mut rgb = vec![0.0f32; w * h * 3];
    let counts = rgb
        .par_chunks_mut(w * 3)
        .enumerate()
        .map_init(
            || Scratch {
                lines: Vec::with_capacity(k * k),
                intervals: vec![Vec::new(); k * k],
                cursor: vec![0; k * k],
                stack: Vec::new(),
                crossings: Vec::new(),
            },
            |scratch, (j, row)| {
                let mut counts = Counts::default();
                for i in 0..w {
                    let x = (i as f64 + 0.5 - 0.5 * w as f64) / ppu;
                    let y = (0.5 * h as f64 - (j as f64 + 0.5)) / ppu;
                    let screen = add(scale(right, x), scale(up, y));
                    let (base, direction) = if perspective {
                        (camera.position, add(forward, screen))
                    } else {
                        (add(camera.position, screen), forward)
                    };
                    let mut lines = std::mem::take(&mut scratch.lines);
                    lines.clear();
                    lines.extend(offsets.iter().map(|&(a, b)| {
                        let origin = add(base, add(scale(right, a), scale(up, b)));
                        match opts.clip.line_interval(origin, direction, near, f64::INFINITY) {
                            Some((z0, z1)) => Line::new(origin, direction, z0, z1),
                            None => Line::new(origin, direction, f64::INFINITY, f64::NEG_INFINITY),
                        }
                    }));
                    let central = Line::new(base, direction, near, f64::INFINITY);
                    let mut crossings = std::mem::take(&mut scratch.crossings);
                    scene.surfaces.crossings(&central, &scene.palette, &scene.lighting, &mut scratch.stack, &mut crossings);
                    let c = scene.pixel(&lines, &crossings, background, scratch, &mut counts);
                    scratch.crossings = crossings;
                    scratch.lines = lines;
                    for q in 0..3 {
                        row[3 * i + q] = c[q] as f32;
                    }
                }
                counts
            },
        )
        .reduce(Counts::default, |a, b| Counts {
            intervals: a.intervals + b.intervals,
            samples: a.samples + b.samples,
            crossings: a.crossings + b.crossings,
        });
    stats.lines = (w * h * k * k) as u64;
    stats.intervals = counts.intervals;
    stats.samples = counts.samples;
    stats.crossings = counts.crossings;
    Ok(ReferenceImage { width: opts.width, height: opts.height, rgb, stats })
}

impl Scene<'_> {
    /// The cell intervals of `line`, sorted by entry depth (ties by cell) and disjoint.
    fn intervals(&self, line: &Line, out: &mut Vec<Interval>, stack: &mut Vec<u32>) {
        out.clear();
        if !(line.z_min <= line.z_max) {
            return; // clipped away
        }
        let mut x = [[0.0; 3]; MAX_NODES];
        let mut s = [0.0; MAX_NODES];
        self.bvh.for_each_candidate(line, stack, |item| {
            let cell = &self.cells[item as usize];
            let Some((za, zb)) = line.clip(&cell.bounds) else { return };
            match cell.geometry {
                Geometry::Tetra { ref planes, centre, s_centre, gradient, c_centre, colour_gradient, .. } => {
                    if let Some((z0, z1)) = cells::tetra_interval(planes, line, za, zb) {
                        // S(z) = s_centre + g . (origin - centre) + z g . d, and C(z) alike.
                        let offset = sub(line.origin, centre);
                        let s0 = s_centre + crate::geometry::dot(gradient, offset);
                        let ds = crate::geometry::dot(gradient, line.direction);
                        let c0 = c_centre + crate::geometry::dot(colour_gradient, offset);
                        let dc = crate::geometry::dot(colour_gradient, line.direction);
                        out.push(Interval { z0, z1, cell: item, s0, ds, c0, dc });
                    }
                }
                Geometry::General { ty } => {
                    let n = self.mesh.gather(cell.cell as usize, &mut x, &mut s);
                    let found = crate::with_shape!(ty, S => cells::general_interval::<S>(&x[..n], line, za, zb));
                    if let Some((z0, z1)) = found {
                        out.push(Interval { z0, z1, cell: item, s0: 0.0, ds: 0.0, c0: 0.0, dc: 0.0 });
                    }
                }
            }
        });
        out.sort_unstable_by(|a, b| a.z0.total_cmp(&b.z0).then(a.cell.cmp(&b.cell)));
        // Count every depth once: an interval starts where the ones before it end.
        let mut end = f64::NEG_INFINITY;
        out.retain_mut(|iv| {
            iv.z0 = iv.z0.max(end);
            end = end.max(iv.z1);
            iv.z0 < iv.z1
        });
    }

    /// Optical depth and emission of `line` over depths `[z0, z1]` inside `iv`, in `n` pieces.
    #[inline]
    fn piece(&self, iv: &Interval, line: &Line, z0: f64, z1: f64, counts: &mut Counts) -> (f64, [f64; 3]) {
        let cell = &self.cells[iv.cell as usize];
        let len = z1 - z0;
        let n = ((len / cell.step).ceil() as usize).max(1);
        let dz = len / n as f64;
        counts.samples += n as u64;
        let (mut tau_sum, mut e) = (0.0, [0.0; 3]);
        let mut add_sample = |scalar: f64, colour: f64, light: Light| {
            let tau = self.density.tau(scalar);
            if tau > 0.0 {
                let c = light.apply(self.palette.colour(colour));
                tau_sum += tau;
                for q in 0..3 {
                    e[q] += c[q] * tau;
                }
            }
        };
        match cell.geometry {
            Geometry::Tetra { light, .. } => {
                for m in 0..n {
                    let z = z0 + (m as f64 + 0.5) * dz;
                    add_sample(iv.s0 + iv.ds * z, iv.c0 + iv.dc * z, light);
                }
            }
            Geometry::General { ty } => {
                let mut x = [[0.0; 3]; MAX_NODES];
                let mut s = [0.0; MAX_NODES];
                let mut cs = [0.0; MAX_NODES];
                let nodes = self.mesh.gather(cell.cell as usize, &mut x, &mut s);
                let (x, s) = (&x[..nodes], &s[..nodes]);
                let colour = self.mesh.colour.map(|_| {
                    self.mesh.gather_colour(cell.cell as usize, &mut cs);
                    &cs[..nodes]
                });
                let cell_field = self.mesh.is_cell_field();
                for m in 0..n {
                    let p = line.at(z0 + (m as f64 + 0.5) * dz);
                    let found =
                        crate::with_shape!(ty, S => cells::evaluate::<S>(x, s, colour, p, cell_field, &self.lighting));
                    if let Some((scalar, colour, light)) = found {
                        add_sample(scalar, colour, light);
                    }
                }
            }
        }
        (tau_sum * dz, e.map(|v| v * dz))
    }

    /// Optical depth `A` and emission `E` of the `K^2` lines over depths `[lo, hi]` (their
    /// means), inside one step: the cursors point at each line's first interval ending after
    /// the step's start.
    fn segment(&self, lines: &[Line], scratch: &Scratch, lo: f64, hi: f64, counts: &mut Counts) -> (f64, [f64; 3]) {
        let (mut a, mut e) = (0.0, [0.0; 3]);
        for (q, line) in lines.iter().enumerate() {
            let ivs = &scratch.intervals[q];
            let mut cur = scratch.cursor[q];
            while cur < ivs.len() && ivs[cur].z0 < hi {
                let iv = &ivs[cur];
                let (z0, z1) = (iv.z0.max(lo), iv.z1.min(hi));
                if z1 > z0 {
                    let (da, de) = self.piece(iv, line, z0, z1, counts);
                    a += da;
                    for r in 0..3 {
                        e[r] += de[r];
                    }
                }
                if iv.z1 > hi {
                    break;
                }
                cur += 1;
            }
        }
        let inv = 1.0 / lines.len() as f64;
        (a * inv, e.map(|v| v * inv))
    }

    /// The expected colour of one pixel, from its `K^2` footprint lines and the surface
    /// crossings of its central ray (sorted by depth).
    fn pixel(
        &self,
        lines: &[Line],
        crossings: &[Crossing],
        background: [f64; 3],
        scratch: &mut Scratch,
        counts: &mut Counts,
    ) -> [f64; 3] {
        let kk = lines.len();
        for (q, line) in lines.iter().enumerate() {
            self.intervals(line, &mut scratch.intervals[q], &mut scratch.stack);
            counts.intervals += scratch.intervals[q].len() as u64;
            scratch.cursor[q] = 0;
        }
        let (mut t, mut c) = (1.0f64, [0.0f64; 3]);
        // A homogeneous piece of optical depth A and emission E: C += T E (1 - exp(-A)) / A,
        // T *= exp(-A) (the exact transmittance of the piece).
        let volume = |t: &mut f64, c: &mut [f64; 3], (a, e): (f64, [f64; 3])| {
            if a > 0.0 {
                let absorbed = -(-a).exp_m1();
                let f = *t * absorbed / a;
                for r in 0..3 {
                    c[r] += f * e[r];
                }
                *t *= 1.0 - absorbed;
            }
        };
        // A surface: C += T alpha c'_s, T *= 1 - alpha.
        let surface = |t: &mut f64, c: &mut [f64; 3], s: &Crossing| {
            for r in 0..3 {
                c[r] += *t * s.alpha * s.colour[r];
            }
            *t *= 1.0 - s.alpha;
        };
        let mut sc = 0; // the next crossing
        let mut k = i64::MIN;
        'march: loop {
            // The earliest depth any line has left to integrate.
            let lo = if k == i64::MIN { f64::NEG_INFINITY } else { k as f64 * self.step };
            let mut next = f64::INFINITY;
            for q in 0..kk {
                let ivs = &scratch.intervals[q];
                let mut cur = scratch.cursor[q];
                while cur < ivs.len() && ivs[cur].z1 <= lo {
                    cur += 1;
                }
                scratch.cursor[q] = cur;
                if cur < ivs.len() {
                    next = next.min(ivs[cur].z0.max(lo));
                }
            }
            if next == f64::INFINITY {
                break;
            }
            // Skip steps that no line spends inside the mesh.
            let first = (next / self.step).floor() as i64;
            if first > k {
                k = first;
            }
            let lo = k as f64 * self.step;
            let hi = (k + 1) as f64 * self.step;
            // Crossings in front of this step lie where no line has volume left.
            while sc < crossings.len() && crossings[sc].z < lo {
                surface(&mut t, &mut c, &crossings[sc]);
                sc += 1;
                counts.crossings += 1;
                if t < MIN_TRANSMITTANCE {
                    break 'march;
                }
            }
            // The step, split at the crossings inside it.
            let mut a = lo;
            loop {
                let inside = sc < crossings.len() && crossings[sc].z < hi;
                let b = if inside { crossings[sc].z } else { hi };
                if b > a {
                    volume(&mut t, &mut c, self.segment(lines, scratch, a, b, counts));
                }
                if !inside {
                    break;
                }
                surface(&mut t, &mut c, &crossings[sc]);
                sc += 1;
                counts.crossings += 1;
                a = a.max(b);
                if t < MIN_TRANSMITTANCE {
                    break 'march;
                }
            }
            if t < MIN_TRANSMITTANCE {
                break;
            }
            k += 1;
        }
        // Crossings behind the mesh.
        if t >= MIN_TRANSMITTANCE {
            for s in &crossings[sc..] {
                surface(&mut t, &mut c, s);
                counts.crossings += 1;
            }
        }
        [c[0] + t * background[0], c[1] + t * background[1], c[2] + t * background[2]]
    }
}
