//! The constant-density analysis of Kawamura et al. (JCST 2010, eq. 18-24), end to end: sample a
//! box of constant scalar and constant opacity alpha, render it with white particles on a
//! background, and compare the image with the brightness the conventions predict.
//!
//! With rho = -ln(1 - alpha) / (sigma^2 dt) and the footprint rule (a particle covers the pixels
//! whose centres lie in its projected square of side w = sigma ppu(z)), the particles that can
//! cover a pixel's centre fill a prism of cross-section sigma^2 around its ray. Their count is
//! Poisson with mean rho sigma^2 dz = -ln(1 - alpha) dz / dt, where dz is the depth extent of
//! the ray inside the box, so one member hits the pixel with probability
//!
//! ```text
//! a = 1 - (1 - alpha)^(dz / dt)
//! ```
//!
//! independently per member: the image of L_R members has mean `a` (times white, plus
//! `(1 - a)` times the background) and standard deviation `sqrt(a (1 - a) / L_R)`.
//! The paper's convention, a disc of radius r with rho = -ln(1 - alpha) / (pi r^2 dt) and
//! sigma = 2r, puts 4/pi times as many particles in the box; the tests check that the images
//! tell the two conventions apart.
//!
//! The same holds for every cell type: the box is also built from wedges, pyramids, 10-node
//! tetrahedra and 20-node hexahedra, and from all of them at once. The quadratic cells have
//! their edge nodes slid along their straight edges, so the box keeps its shape but det J varies
//! inside each cell: only a sampler that weights the local coordinates by |det J| fills the box
//! uniformly, and the uniform-in-local-coordinates sampler is measurably too dark there.
//!
//! Fixed seeds; the statistical checks are 3-standard-error (or 10 %) bands.

mod common;

use common::{
    box_hexahedra, mean_std, mixed_box, split_to_pyramids, split_to_tetrahedra, split_to_wedges,
    to_quadratic_hexahedra, to_quadratic_tetrahedra, OwnedMesh,
};
use pbvr_core::cell::{det_j, QuadraticHexahedron, QuadraticTetra, Shape};
use pbvr_core::particles::{ParticleSet, ParticleView};
use pbvr_core::render::{ColourMap, Image};
use pbvr_core::{
    render, sample, Camera, CellType, DensityFunction, RenderOptions, Sampler, SamplingOptions, SamplingStats, Shading,
};

const ALPHA: f32 = 0.05;
const DT: f64 = 0.1;
/// Box height (depth along the view axis); the box is 1 x 1 x L.
const L: f64 = 1.0;
const SIZE: u32 = 96;
const MEMBERS: u32 = 64;
const WHITE: [[f32; 3]; 2] = [[1.0; 3]; 2];
const BLACK: [f32; 3] = [0.0; 3];
/// How far the quadratic cells' edge nodes are slid from the midpoints, in edge lengths.
const SLIDE: f64 = 0.15;

/// Brightness of a ray with depth extent `depth` under the square-footprint convention.
fn square_brightness(depth: f64) -> f64 {
    1.0 - (1.0 - ALPHA as f64).powf(depth / DT)
}

/// The same under the paper's pi r^2 convention (4/pi times the density).
fn disc_brightness(depth: f64) -> f64 {
    1.0 - (1.0 - ALPHA as f64).powf(depth / DT * 4.0 / std::f64::consts::PI)
}

/// A camera looking down -z at the centre of the box, and the particle size of one pixel there.
struct Scene {
    camera: Camera,
    sigma: f64,
}

const CENTRE: [f64; 3] = [0.5, 0.5, 0.5 * L];

/// Orthographic: 1.2 world units over the image height, so the box covers 80 of 96 pixels.
fn orthographic() -> Scene {
    let parallel_scale = 0.6;
    let camera = Camera {
        position: [CENTRE[0], CENTRE[1], CENTRE[2] + 3.0],
        focal_point: CENTRE,
        view_up: [0.0, 1.0, 0.0],
        view_angle: 30.0,
        parallel_scale,
        parallel_projection: true,
    };
    Scene { camera, sigma: 2.0 * parallel_scale / SIZE as f64 }
}

/// Perspective: 20 degrees from 4 box sizes away; sigma is the pixel width at the box centre,
/// so footprints span 4 / 3.5 = 1.14 pixels at the top face and 4 / 4.5 = 0.89 at the bottom.
fn perspective() -> Scene {
    let camera = Camera {
        position: [CENTRE[0], CENTRE[1], CENTRE[2] + 4.0],
        focal_point: CENTRE,
        view_up: [0.0, 1.0, 0.0],
        view_angle: 20.0,
        parallel_scale: 1.0,
        parallel_projection: false,
    };
    let sigma = camera.pixel_width_at(CENTRE, SIZE);
    Scene { camera, sigma }
}

impl Scene {
    /// Half the box's width (0.5 world units) in pixels at view depth z.
    fn half_box_pixels(&self, z: f64) -> f64 {
        0.5 * self.camera.pixels_per_unit(z, SIZE)
    }
    fn depth_of(&self, world_z: f64) -> f64 {
        self.camera.position[2] - world_z
    }
    /// Pixels whose ray passes through the top and the bottom face, more than 2 pixels inside
    /// the edges of the bottom face's projection (the smaller one: rays diverge). Orthographic
    /// projections of both faces coincide.
    fn interior(&self) -> Vec<usize> {
        let half = self.half_box_pixels(self.depth_of(0.0)) - 2.0;
        pixels_where(|dx, dy| dx.abs() < half && dy.abs() < half)
    }
    /// Pixels whose centre lies more than 1 pixel outside the projection of the top face (the
    /// box's silhouette from above; a footprint reaches at most 0.57 pixels beyond its centre).
    fn outside(&self) -> Vec<usize> {
        let half = self.half_box_pixels(self.depth_of(L)) + 1.0;
        pixels_where(|dx, dy| dx.abs() > half || dy.abs() > half)
    }
}

/// Pixels whose centre, relative to the image centre (in pixels), satisfies `keep`.
fn pixels_where(keep: impl Fn(f64, f64) -> bool) -> Vec<usize> {
    let c = 0.5 * SIZE as f64;
    let mut out = vec![];
    for j in 0..SIZE as usize {
        for i in 0..SIZE as usize {
            if keep(i as f64 + 0.5 - c, j as f64 + 0.5 - c) {
                out.push(j * SIZE as usize + i);
            }
        }
    }
    out
}

fn unit_box(n: [usize; 3]) -> OwnedMesh {
    box_hexahedra(n, [1.0, 1.0, L], |_| 0.5)
}

fn sample_with(
    mesh: &OwnedMesh,
    sigma: f64,
    members: u32,
    seed: u64,
    sampler: Sampler,
) -> (ParticleSet, SamplingStats) {
    let density = DensityFunction::new(&[ALPHA, ALPHA], 0.0, 1.0, sigma, DT).unwrap();
    let opts = SamplingOptions::new(sampler, members, seed);
    sample(&mesh.view(), &density, &opts).unwrap()
}

fn sample_box(mesh: &OwnedMesh, sigma: f64, members: u32, seed: u64) -> ParticleSet {
    sample_with(mesh, sigma, members, seed, Sampler::Poisson).0
}

/// Every cell was sampled (none skipped as degenerate or inverted) and every particle lies in
/// the box, up to the rounding of its f32 position.
fn check_sampled(name: &str, mesh: &OwnedMesh, set: &ParticleSet, stats: &SamplingStats) {
    assert_eq!(stats.cells, mesh.cell_types.len() as u64, "{name}: cells sampled");
    assert_eq!((stats.degenerate, stats.inverted), (0, 0), "{name}: degenerate and inverted cells");
    assert_eq!(stats.particles, set.len() as u64);
    let hi = [1.0, 1.0, L as f32];
    for p in &set.positions {
        assert!((0..3).all(|k| p[k] >= -1e-6 && p[k] <= hi[k] + 1e-6), "{name}: particle {p:?} outside the box");
    }
}

fn draw(view: &ParticleView, scene: &Scene, background: [f32; 3]) -> Image {
    let colours = ColourMap { table: &WHITE, smin: 0.0, smax: 1.0 };
    let opts = RenderOptions {
        width: SIZE,
        height: SIZE,
        subpixel: 1,
        background,
        shading: Shading::off(),
        members: None,
        ..RenderOptions::default()
    };
    render(view, &colours, &scene.camera, &opts).unwrap()
}

fn channel_mean(img: &Image, pixels: &[usize], c: usize) -> f64 {
    pixels.iter().map(|&p| img.rgb[3 * p + c] as f64).sum::<f64>() / pixels.len() as f64
}

/// Render every member on its own; per channel, the mean over `pixels` of each member's image.
fn member_means(set: &ParticleSet, scene: &Scene, background: [f32; 3], pixels: &[usize]) -> [Vec<f64>; 3] {
    let mut means: [Vec<f64>; 3] = Default::default();
    for m in 0..set.repetitions() {
        let range = set.member_offsets[m]..set.member_offsets[m + 1];
        let offsets = [0, range.len()];
        let view = ParticleView {
            positions: &set.positions[range.clone()],
            scalars: &set.scalars[range.clone()],
            normals: &set.normals[range],
            member_offsets: &offsets,
            sigma: set.sigma,
            first_member: 0,
        };
        let img = draw(&view, scene, background);
        for (c, channel) in means.iter_mut().enumerate() {
            channel.push(channel_mean(&img, pixels, c));
        }
    }
    means
}

/// Sample and render the box; check the interior against the square-footprint brightness and
/// against the pi r^2 one, and the outside against the (black) background. Returns (mean, SE).
fn check_brightness(name: &str, mesh: &OwnedMesh, scene: &Scene, seed: u64) -> (f64, f64) {
    let (set, stats) = sample_with(mesh, scene.sigma, MEMBERS, seed, Sampler::Poisson);
    check_sampled(name, mesh, &set, &stats);
    let interior = scene.interior();
    let outside = scene.outside();
    assert!(interior.len() > 2000 && outside.len() > 1000, "{} interior, {} outside pixels", interior.len(), outside.len());

    let (mean, se) = interior_mean(&set, scene, &interior);
    let expected = square_brightness(L);
    let disc = disc_brightness(L);
    eprintln!(
        "{name}: {} particles/member, {} interior pixels: mean {mean:.5} +- {se:.5} (SE); \
         square footprint {expected:.5} ({:+.2} SE), pi r^2 {disc:.5} ({:+.1} SE)",
        set.len() / MEMBERS as usize,
        interior.len(),
        (mean - expected) / se,
        (mean - disc) / se
    );
    assert!((mean - expected).abs() < 3.0 * se, "{name}: interior mean {mean} vs {expected} (SE {se})");
    // The test separates the conventions: their gap is many standard errors wide.
    assert!(disc - expected > 10.0 * se, "{name}: SE {se} too large to tell the conventions apart");
    assert!((mean - disc).abs() > 3.0 * se, "{name}: interior mean {mean} matches the pi r^2 brightness {disc}");

    // The ensemble image is the mean of the members' images: white, grey per channel.
    let img = draw(&set.view(), scene, BLACK);
    assert_eq!(img.members, MEMBERS as usize);
    let whole = channel_mean(&img, &interior, 0);
    assert!((whole - mean).abs() < 1e-6, "{name}: ensemble image {whole} vs mean of members {mean}");
    for p in &interior {
        let [r, g, b] = [img.rgb[3 * p], img.rgb[3 * p + 1], img.rgb[3 * p + 2]];
        assert!(r == g && g == b, "{name}: pixel {p} is not grey: {r} {g} {b}");
    }
    for &p in &outside {
        assert_eq!(&img.rgb[3 * p..3 * p + 3], &BLACK, "{name}: pixel {p} outside the box is not the background");
    }
    (mean, se)
}

/// The mean over the members of their mean brightness over `pixels` (on black), and its
/// standard error from the spread of the members' means.
fn interior_mean(set: &ParticleSet, scene: &Scene, pixels: &[usize]) -> (f64, f64) {
    let per_member = member_means(set, scene, BLACK, pixels);
    let (mean, spread) = mean_std(&per_member[0]);
    (mean, spread / (set.repetitions() as f64).sqrt())
}

/// Over the cells of `mesh` of type `S`: the smallest det J and the smallest ratio
/// max det J / min det J within one cell, on a lattice of 5^3 points of the reference domain
/// that includes its corners (where a slid cell's det J is smallest).
fn det_j_spread<S: Shape>(mesh: &OwnedMesh) -> (f64, f64) {
    let grid = [0.0, 0.25, 0.5, 0.75, 1.0];
    let (mut min_det, mut min_ratio) = (f64::INFINITY, f64::INFINITY);
    let mut cells = 0;
    for c in 0..mesh.cell_types.len() {
        if mesh.cell_types[c] != S::TYPE as u8 {
            continue;
        }
        cells += 1;
        let (a, b) = (mesh.offsets[c] as usize, mesh.offsets[c + 1] as usize);
        let x: Vec<[f64; 3]> = mesh.connectivity[a..b].iter().map(|&k| mesh.points[k as usize]).collect();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for u in grid {
            for v in grid {
                for w in grid {
                    let d = det_j::<S>(&x, S::sample_reference([u, v, w]));
                    lo = lo.min(d);
                    hi = hi.max(d);
                }
            }
        }
        min_det = min_det.min(lo);
        min_ratio = min_ratio.min(hi / lo);
    }
    assert!(cells > 0, "no {:?} cells", S::TYPE);
    (min_det, min_ratio)
}

/// The slid edge nodes make every quadratic cell's map non-affine (det J varies by more than a
/// factor 1.5 inside each), still positively oriented; with the nodes at the midpoints the
/// cells are affine (det J constant), which the measure tells apart.
fn check_non_affine<S: Shape>(name: &str, slid: &OwnedMesh, straight: &OwnedMesh) {
    let (min_det, ratio) = det_j_spread::<S>(slid);
    let (_, straight_ratio) = det_j_spread::<S>(straight);
    eprintln!("{name}: det J > {min_det:.3e}, max/min det J within a cell >= {ratio:.3} (midpoint nodes: {straight_ratio:.6})");
    assert!(min_det > 0.0 && ratio > 1.5, "{name}: det J from {min_det}, ratio {ratio}");
    assert!((straight_ratio - 1.0).abs() < 1e-9, "{name}: midpoint nodes give ratio {straight_ratio}");
}

#[test]
fn hexahedral_box_brightness_follows_the_square_footprint() {
    check_brightness("hexahedra, orthographic", &unit_box([4, 4, 4]), &orthographic(), 1);
}

#[test]
fn tetrahedral_box_brightness_follows_the_square_footprint() {
    check_brightness("tetrahedra, orthographic", &split_to_tetrahedra(&unit_box([4, 4, 4])), &orthographic(), 2);
}

#[test]
fn wedge_box_brightness_follows_the_square_footprint() {
    check_brightness("wedges, orthographic", &split_to_wedges(&unit_box([4, 4, 4])), &orthographic(), 5);
}

#[test]
fn pyramid_box_brightness_follows_the_square_footprint() {
    check_brightness("pyramids, orthographic", &split_to_pyramids(&unit_box([4, 4, 4])), &orthographic(), 6);
}

#[test]
fn quadratic_tetrahedral_box_brightness_follows_the_square_footprint() {
    let hexes = unit_box([4, 4, 4]);
    let mesh = to_quadratic_tetrahedra(&hexes, SLIDE);
    check_non_affine::<QuadraticTetra>("quadratic tetrahedra", &mesh, &to_quadratic_tetrahedra(&hexes, 0.0));
    check_brightness("quadratic tetrahedra (slid edge nodes), orthographic", &mesh, &orthographic(), 7);
}

#[test]
fn quadratic_hexahedral_box_brightness_follows_the_square_footprint() {
    let hexes = unit_box([4, 4, 4]);
    let mesh = to_quadratic_hexahedra(&hexes, SLIDE);
    check_non_affine::<QuadraticHexahedron>("quadratic hexahedra", &mesh, &to_quadratic_hexahedra(&hexes, 0.0));
    check_brightness("quadratic hexahedra (slid edge nodes), orthographic", &mesh, &orthographic(), 8);
}

#[test]
fn mixed_box_brightness_follows_the_square_footprint() {
    let mesh = mixed_box([6, 4, 6], [1.0, 1.0, L], SLIDE, |_| 0.5);
    for t in CellType::ALL {
        assert!(mesh.cell_types.contains(&(t as u8)), "no {t:?} in the mixed box");
    }
    check_brightness("mixed cell types, orthographic", &mesh, &orthographic(), 9);
}

/// The uniform sampler draws the right count per cell but spreads it uniformly in local
/// coordinates: where det J varies, particles crowd where it is small, and the rays through the
/// crowded parts saturate. Brightness is concave in the count, so the box comes out darker
/// than the prediction, by many standard errors (about 9 at 64 members over seeds; the test
/// takes 256 members, about 18), where the exact sampler on the same mesh matches. With the
/// edge nodes at the midpoints (affine cells) the uniform sampler matches too.
#[test]
fn uniform_local_sampling_of_curved_parametrisations_is_biased_dark() {
    let scene = orthographic();
    let interior = scene.interior();
    let expected = square_brightness(L);
    let hexes = unit_box([4, 4, 4]);
    let mut z = vec![];
    for (name, slide, members) in [("midpoint", 0.0, MEMBERS), ("slid", SLIDE, 4 * MEMBERS)] {
        let mesh = to_quadratic_hexahedra(&hexes, slide);
        let (set, stats) = sample_with(&mesh, scene.sigma, members, 10, Sampler::Uniform);
        check_sampled("uniform sampler", &mesh, &set, &stats);
        let (mean, se) = interior_mean(&set, &scene, &interior);
        z.push((mean - expected) / se);
        eprintln!(
            "uniform sampler, quadratic hexahedra ({name} edge nodes), {members} members: {} particles/member: \
             mean {mean:.5} +- {se:.5} (SE); square footprint {expected:.5} ({:+.1} SE)",
            set.len() / members as usize,
            z[z.len() - 1]
        );
    }
    assert!(z[0].abs() < 3.0, "uniform sampler, affine cells: {:+.1} SE from the prediction", z[0]);
    assert!(z[1] < -6.0, "uniform sampler, curved parametrisation: {:+.1} SE: no bias to show", z[1]);
}

#[test]
fn perspective_box_brightness_follows_the_square_footprint() {
    let scene = perspective();
    // The footprints really do change size with depth (the rule is not a one-pixel special case).
    let w = |z: f64| scene.sigma * scene.camera.pixels_per_unit(z, SIZE);
    assert!(w(scene.depth_of(L)) > 1.1 && w(scene.depth_of(0.0)) < 0.9);
    check_brightness("hexahedra, perspective", &unit_box([4, 4, 4]), &scene, 3);
}

/// Each member hits an interior pixel with probability a, independently of the other members:
/// the pixel's value across seeds has standard deviation sqrt(a (1 - a) / L_R).
#[test]
fn fluctuation_falls_as_one_over_root_of_the_repetition_level() {
    let scene = orthographic();
    let mesh = unit_box([4, 4, 4]);
    let interior = scene.interior();
    let a = square_brightness(L);
    let seeds = 12;
    let mut rms = vec![];
    for (level, first_seed) in [(4u32, 100u64), (16, 200)] {
        let images: Vec<Image> =
            (0..seeds).map(|k| draw(&sample_box(&mesh, scene.sigma, level, first_seed + k).view(), &scene, BLACK)).collect();
        let (mut var_sum, mut std_sum, mut mean_sum) = (0.0, 0.0, 0.0);
        for &p in &interior {
            let values: Vec<f64> = images.iter().map(|img| img.rgb[3 * p] as f64).collect();
            let (m, s) = mean_std(&values);
            mean_sum += m;
            var_sum += s * s;
            std_sum += s;
        }
        let n = interior.len() as f64;
        // sqrt of the mean variance (unbiased for the variance; the mean of the per-pixel
        // standard deviations is biased low by about c4(12) = 0.978 and is only reported).
        let std = (var_sum / n).sqrt();
        let expected = (a * (1.0 - a) / level as f64).sqrt();
        eprintln!(
            "L_R = {level}, {seeds} seeds, {} pixels: mean {:.4} (a = {a:.4}), per-pixel std: rms {std:.4}, \
             mean {:.4}, expected sqrt(a(1-a)/L_R) = {expected:.4} (ratio {:.3})",
            interior.len(),
            mean_sum / n,
            std_sum / n,
            std / expected
        );
        assert!((std / expected - 1.0).abs() < 0.1, "L_R = {level}: std {std} vs {expected}");
        rms.push(std);
    }
    let ratio = rms[0] / rms[1];
    eprintln!("std(L_R = 4) / std(L_R = 16) = {ratio:.3} (expected 2)");
    assert!((ratio / 2.0 - 1.0).abs() < 0.1, "std ratio {ratio}");
}

/// Pixels no particle reaches show exactly the background; a pixel a member misses shows the
/// background in that member, so the interior blends to a + (1 - a) background per channel.
#[test]
fn background_fills_the_outside_and_blends_into_the_interior() {
    let bg = [0.2f32, 0.3, 0.4];
    let scene = orthographic();
    let set = sample_box(&unit_box([4, 4, 4]), scene.sigma, MEMBERS, 4);
    let interior = scene.interior();
    let outside = scene.outside();
    let a = square_brightness(L);
    let img = draw(&set.view(), &scene, bg);
    for &p in &outside {
        assert_eq!(&img.rgb[3 * p..3 * p + 3], &bg, "pixel {p} outside the box is not the background");
    }
    let per_member = member_means(&set, &scene, bg, &interior);
    for c in 0..3 {
        let (mean, spread) = mean_std(&per_member[c]);
        let se = spread / (MEMBERS as f64).sqrt();
        let expected = a + (1.0 - a) * bg[c] as f64;
        eprintln!("background {}: channel {c}: mean {mean:.5} +- {se:.5}, expected {expected:.5} ({:+.2} SE)", bg[c], (mean - expected) / se);
        assert!((mean - expected).abs() < 3.0 * se, "channel {c}: {mean} vs {expected} (SE {se})");
        let whole = channel_mean(&img, &interior, c);
        assert!((whole - mean).abs() < 1e-6, "channel {c}: ensemble image {whole} vs mean of members {mean}");
    }
}
