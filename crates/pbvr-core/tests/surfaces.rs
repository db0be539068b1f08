//! Surfaces in the ensemble (render/surfaces.rs, docs/CONVENTIONS.md item 22) against closed
//! forms: a slab of particles with a surface in front of it, behind it and inside it, at zoom
//! 1 and 4; the headlight shading of a tilted plane; a closed box drawn without holes or
//! double edges; and the same bits from both rasterisers, any thread count and the streamed
//! path.

use pbvr_core::particles::ParticleView;
use pbvr_core::random::Stream;
use pbvr_core::render::ColourMap;
use pbvr_core::{Camera, Raster, Renderer, Shading, Surface, SurfaceColour, SurfaceMesh};

const SLAB: f64 = 1.0; // thickness along z, from z = 0 (far) to z = 1 (near the camera)
const SIDE: f64 = 2.0; // the slab covers [-1, 1]^2 in x, y
const PIX: u32 = 64;
const PARTICLE: [f32; 3] = [0.9, 0.6, 0.2];
const SURFACE: [f32; 3] = [0.2, 0.4, 1.0];
const BACKGROUND: [f32; 3] = [0.1, 0.1, 0.1];

/// An orthographic camera looking down -z at the slab; the view is `[-1.25, 1.25]^2 / zoom`.
fn camera(zoom: f64) -> Camera {
    Camera {
        position: [0.0, 0.0, 10.0],
        focal_point: [0.0, 0.0, 0.0],
        view_up: [0.0, 1.0, 0.0],
        view_angle: 30.0,
        parallel_scale: 1.25 / zoom,
        parallel_projection: true,
    }
}

const TABLE: [[f32; 3]; 2] = [PARTICLE, PARTICLE];

fn colours() -> ColourMap<'static> {
    ColourMap { table: &TABLE, smin: 0.0, smax: 1.0 }
}

/// A square `[-h, h]^2` at height `z`, as two triangles.
fn square(z: f64, h: f64, alpha: f32, colour: [f32; 3]) -> Surface {
    Surface {
        mesh: SurfaceMesh {
            positions: vec![[-h, -h, z], [h, -h, z], [h, h, z], [-h, h, z]],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            normals: None,
            scalars: None,
        },
        alpha,
        colour: SurfaceColour::Fixed(colour),
    }
}

/// `members` Poisson sets of density `rho` in the slab, particles of size `sigma`, unshaded
/// (no normal).
struct Particles {
    positions: Vec<[f32; 3]>,
    scalars: Vec<f32>,
    normals: Vec<u32>,
    offsets: Vec<usize>,
    sigma: f64,
}

fn slab_particles(members: usize, rho: f64, sigma: f64, seed: u64) -> Particles {
    let mut rng = Stream::new(seed, 1, 2);
    let volume = SIDE * SIDE * SLAB;
    let mut positions = vec![];
    let mut offsets = vec![0];
    for _ in 0..members {
        let n = rng.poisson(rho * volume);
        for _ in 0..n {
            let p = [(rng.uniform() - 0.5) * SIDE, (rng.uniform() - 0.5) * SIDE, rng.uniform() * SLAB];
            positions.push(p.map(|v| v as f32));
        }
        offsets.push(positions.len());
    }
    let n = positions.len();
    Particles { positions, scalars: vec![0.5; n], normals: vec![0; n], offsets, sigma }
}

impl Particles {
    fn view(&self) -> ParticleView<'_> {
        ParticleView { positions: &self.positions, scalars: &self.scalars, normals: &self.normals, member_offsets: &self.offsets, sigma: self.sigma, first_member: 0 }
    }
}

fn renderer(zoom: f64, surfaces: Vec<Surface>, threads: usize) -> Renderer {
    let mut r = Renderer::new(threads, &camera(zoom), (PIX, PIX, 1), &colours(), Shading::off(), false).unwrap();
    r.set_surfaces(surfaces).unwrap();
    r
}

/// The mean colour over the pixels whose centres lie within `[-0.8, 0.8]^2` (world), inside
/// the slab and the surfaces.
fn interior_mean(rgb: &[f32], zoom: f64) -> [f64; 3] {
    let scale = 1.25 / zoom;
    let (mut acc, mut n) = ([0.0; 3], 0usize);
    for y in 0..PIX as usize {
        for x in 0..PIX as usize {
            let wx = ((x as f64 + 0.5) / PIX as f64 * 2.0 - 1.0) * scale;
            let wy = (1.0 - (y as f64 + 0.5) / PIX as f64 * 2.0) * scale;
            if wx.abs() < 0.8 && wy.abs() < 0.8 {
                for k in 0..3 {
                    acc[k] += rgb[(y * PIX as usize + x) * 3 + k] as f64;
                }
                n += 1;
            }
        }
    }
    acc.map(|v| v / n as f64)
}

/// The expected colour of a ray through the slab (optical depth `tau L`) with surfaces at
/// normalised heights `h` in [0, 1] (1 = the slab's near face), front to back composited.
fn expected(tau_l: f64, surfaces: &[(f64, f64, [f32; 3])]) -> [f64; 3] {
    // March from the near face (height 1) to the far one (0), stepping over the surfaces.
    let mut steps: Vec<(f64, f64, [f32; 3])> = surfaces.to_vec();
    steps.sort_by(|a, b| b.0.partial_cmp(&a.0).unwrap());
    let (mut c, mut t, mut at) = ([0.0f64; 3], 1.0f64, 1.0f64);
    let volume = |from: f64, to: f64, c: &mut [f64; 3], t: &mut f64| {
        let e = (-tau_l * (from - to).max(0.0)).exp();
        for k in 0..3 {
            c[k] += *t * (1.0 - e) * PARTICLE[k] as f64;
        }
        *t *= e;
    };
    for (h, a, s) in steps {
        let h = h.clamp(0.0, 1.0);
        volume(at, h, &mut c, &mut t);
        at = h;
        for k in 0..3 {
            c[k] += t * a * s[k] as f64;
        }
        t *= 1.0 - a;
    }
    volume(at, 0.0, &mut c, &mut t);
    for k in 0..3 {
        c[k] += t * BACKGROUND[k] as f64;
    }
    c
}

/// Surfaces in front of the slab, behind it, inside it and two at once, at zoom 1 and 4: the
/// interior mean against the closed form within 0.004 (the standard error of a mean over 256
/// members and about 1500 pixels is below 6e-4).
#[test]
fn a_slab_with_surfaces_in_front_behind_and_inside_matches_the_closed_form() {
    let members = 256;
    for zoom in [1.0, 4.0] {
        // Particle size: one pixel at zoom 1 (four at zoom 4: the same world size).
        let sigma = 2.5 / PIX as f64;
        let tau_l = 1.2;
        let rho = tau_l / (sigma * sigma * SLAB);
        let particles = slab_particles(members, rho, sigma, 11);
        let cases: Vec<Vec<(f64, f64, [f32; 3])>> = vec![
            vec![],
            vec![(1.5, 0.4, SURFACE)],
            vec![(-0.5, 0.7, SURFACE)],
            vec![(0.5, 0.5, SURFACE)],
            vec![(0.75, 0.3, SURFACE), (0.25, 0.6, [1.0, 1.0, 1.0])],
            vec![(0.5, 1.0, SURFACE)],
        ];
        for case in cases {
            let surfaces = case.iter().map(|&(h, a, c)| square(h * SLAB, 1.0, a as f32, c)).collect();
            let mut r = renderer(zoom, surfaces, 2);
            r.add(&particles.view(), 0..members).unwrap();
            let img = r.image(BACKGROUND);
            let got = interior_mean(&img.rgb, zoom);
            let want = expected(tau_l, &case);
            for k in 0..3 {
                assert!((got[k] - want[k]).abs() < 0.004, "zoom {zoom}, surfaces {case:?}: channel {k} {} against {}", got[k], want[k]);
            }
        }
    }
}

/// Without particles, a tilted plane shows `c (k_a + k_d cos theta) + k_s cos^n theta` over
/// the background, for both projections, and an empty film shows the surfaces.
#[test]
fn a_tilted_plane_is_shaded_with_the_headlight() {
    let theta: f64 = 0.6;
    let (s, c) = (theta.sin(), theta.cos());
    // The square tilted by theta about the x axis.
    let corners = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]].map(|[x, y]: [f64; 2]| [x, y * c, y * s]);
    let alpha = 0.8;
    let surface = Surface {
        mesh: SurfaceMesh { positions: corners.to_vec(), triangles: vec![[0, 1, 2], [0, 2, 3]], normals: None, scalars: None },
        alpha,
        colour: SurfaceColour::Fixed(SURFACE),
    };
    let sh = Shading::default();
    let lit = sh.ambient as f64 + sh.diffuse as f64 * c;
    let spec = sh.specular as f64 * c.powf(sh.shininess as f64);
    for parallel in [true, false] {
        let mut cam = camera(1.0);
        cam.parallel_projection = parallel;
        cam.view_angle = 14.0;
        let mut r = Renderer::new(1, &cam, (PIX, PIX, 1), &colours(), sh, false).unwrap();
        r.set_surfaces(vec![surface.clone()]).unwrap();
        let img = r.image(BACKGROUND);
        let centre = ((PIX / 2) * PIX + PIX / 2) as usize * 3;
        for k in 0..3 {
            let shaded = (SURFACE[k] as f64 * lit + spec).clamp(0.0, 1.0);
            let want = alpha as f64 * shaded + (1.0 - alpha as f64) * BACKGROUND[k] as f64;
            // Perspective: the centre ray is the view axis, so the angle is theta there too.
            assert!((img.rgb[centre + k] as f64 - want).abs() < 2e-6, "parallel {parallel}: {} against {want}", img.rgb[centre + k]);
        }
        // A corner pixel misses the plane: the background.
        assert_eq!(&img.rgb[..3], &BACKGROUND);
    }
}

/// A closed box of 12 triangles seen from an oblique direction: every pixel inside its
/// silhouette crosses exactly two faces (no hole at a shared edge, none drawn twice), so with
/// opacity 1/2, white and unshaded over black it is 3/4 or 0.
#[test]
fn a_closed_box_has_no_holes_and_no_double_edges() {
    let p: Vec<[f64; 3]> = (0..8).map(|i| [(i & 1) as f64 - 0.5, ((i >> 1) & 1) as f64 - 0.5, ((i >> 2) & 1) as f64 - 0.5]).collect();
    let quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]];
    let triangles = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
    let surface = Surface { mesh: SurfaceMesh { positions: p, triangles, normals: None, scalars: None }, alpha: 0.5, colour: SurfaceColour::Fixed([1.0; 3]) };
    for (az, el, parallel) in [(31.0, 23.0, true), (-57.0, 41.0, false), (12.0, -70.0, true)] {
        let mut cam = Camera::framing([-0.9; 3], [0.9; 3], parallel);
        cam.azimuth(az);
        cam.elevation(el);
        let mut r = Renderer::new(2, &cam, (97, 83, 1), &colours(), Shading::off(), false).unwrap();
        r.set_surfaces(vec![surface.clone()]).unwrap();
        let img = r.image([0.0; 3]);
        let inside = img.rgb.chunks(3).filter(|c| c[0] > 0.0).count();
        assert!(inside > 500, "the box covers {inside} pixels");
        for (i, c) in img.rgb.chunks(3).enumerate() {
            assert!(c[0] == 0.0 || (c[0] - 0.75).abs() < 1e-6, "pixel {i}: {} (a hole gives 0.5, a double edge 0.875)", c[0]);
        }
    }
}

/// With surfaces, the tiled and the direct rasteriser, one and two threads, and the streamed
/// path give the same bits; the noise estimate sees the surfaces' composite.
#[test]
fn surfaces_change_no_bit_between_rasterisers_threads_and_streaming() {
    let members = 20;
    let sigma = 2.5 / PIX as f64;
    let particles = slab_particles(members, 0.8 / (sigma * sigma), sigma, 5);
    let surfaces = vec![square(0.5, 0.9, 0.5, SURFACE), square(1.2, 0.6, 0.3, [1.0, 0.0, 0.0])];
    let draw = |threads: usize, raster: Raster| {
        let mut r = renderer(1.0, surfaces.clone(), threads);
        r.raster = raster;
        r.add(&particles.view(), 0..members).unwrap();
        r.image(BACKGROUND).rgb.iter().map(|v| v.to_bits()).collect::<Vec<u32>>()
    };
    let tiled = draw(2, Raster::Tiled);
    assert!(tiled == draw(1, Raster::Tiled), "threads");
    assert!(tiled == draw(2, Raster::Direct), "direct rasteriser");
    let mut r = renderer(1.0, surfaces.clone(), 2);
    r.begin_stream(0..members as u64).unwrap();
    r.stream_add(&particles.view()).unwrap();
    r.end_stream().unwrap();
    assert!(tiled == r.image(BACKGROUND).rgb.iter().map(|v| v.to_bits()).collect::<Vec<u32>>(), "streamed");
    // A surface of opacity 0 draws nothing: the image of no surface, bit for bit.
    let mut none = renderer(1.0, vec![], 2);
    none.add(&particles.view(), 0..members).unwrap();
    let mut clear = renderer(1.0, vec![square(0.5, 0.9, 0.0, SURFACE)], 2);
    clear.add(&particles.view(), 0..members).unwrap();
    assert!(none.image(BACKGROUND).rgb == clear.image(BACKGROUND).rgb, "a surface of opacity 0 changed the image");
    // An opaque surface in front of everything: every member shows it, so no noise there.
    let mut opaque = Renderer::new(2, &camera(1.0), (PIX, PIX, 1), &colours(), Shading::off(), true).unwrap();
    opaque.set_surfaces(vec![square(2.0, 3.0, 1.0, SURFACE)]).unwrap();
    opaque.add(&particles.view(), 0..members).unwrap();
    assert!(opaque.noise_estimate(BACKGROUND).unwrap() < 1e-9);
    let mut plain = Renderer::new(2, &camera(1.0), (PIX, PIX, 1), &colours(), Shading::off(), true).unwrap();
    plain.add(&particles.view(), 0..members).unwrap();
    assert!(plain.noise_estimate(BACKGROUND).unwrap() > 1e-3);
}

/// A new set of surfaces drops the members; the same set keeps them.
#[test]
fn new_surfaces_drop_the_accumulation() {
    let sigma = 2.5 / PIX as f64;
    let particles = slab_particles(4, 0.5 / (sigma * sigma), sigma, 3);
    let mut r = renderer(1.0, vec![square(0.5, 0.9, 0.5, SURFACE)], 2);
    r.add(&particles.view(), 0..4).unwrap();
    r.set_surfaces(vec![square(0.5, 0.9, 0.5, SURFACE)]).unwrap();
    assert_eq!(r.members(), 4);
    r.set_surfaces(vec![square(0.5, 0.9, 0.6, SURFACE)]).unwrap();
    assert_eq!(r.members(), 0);
    let bad = Surface { alpha: 1.5, ..square(0.5, 0.9, 0.5, SURFACE) };
    assert!(r.set_surfaces(vec![bad]).is_err());
    // At sub-pixel level 2 too (each sub-pixel through its pixel's steps): the surface shows.
    let mut fine = Renderer::new(2, &camera(1.0), (PIX, PIX, 2), &colours(), Shading::off(), false).unwrap();
    let mut bare = Renderer::new(2, &camera(1.0), (PIX, PIX, 2), &colours(), Shading::off(), false).unwrap();
    fine.set_surfaces(vec![square(0.5, 0.9, 0.5, SURFACE)]).unwrap();
    fine.add(&particles.view(), 0..4).unwrap();
    bare.add(&particles.view(), 0..4).unwrap();
    assert!(fine.image(BACKGROUND).rgb != bare.image(BACKGROUND).rgb, "the surface is not drawn at sub-pixel level 2");
}
