//! The reference renderer against closed forms: a constant slab, a linear ramp of extinction
//! (white and grey emission), every cell type and a mixed mesh, optical depth over view depth
//! in perspective, the footprint average inside the exponent (checked against PBVR itself),
//! the step rule's convergence, and independence of the thread count.

mod common;

use common::{box_hexahedra, mixed_box, split_hexahedra, HexSplit, OwnedMesh};
use pbvr_core::reference::{reference_render, ReferenceImage, ReferenceOptions};
use pbvr_core::render::ColourMap;
use pbvr_core::{
    render, sample, with_threads, Camera, DensityFunction, RenderOptions, Sampler, SamplingOptions, Shading,
};

const DT: f64 = 0.1;
const ALPHA: f64 = 0.05;
const WHITE: [[f32; 3]; 2] = [[1.0; 3]; 2];
const GREY: [[f32; 3]; 2] = [[0.0; 3], [1.0; 3]];

/// Every hexahedron of a box rebuilt as one cell type (edge nodes slid by 0.1 for the
/// quadratic types, so their parametrisation is curved while the box is filled exactly).
const KINDS: [(&str, HexSplit); 6] = [
    ("hexahedra", HexSplit::Hexahedron),
    ("tetrahedra", HexSplit::Tetrahedra),
    ("wedges", HexSplit::Wedges),
    ("pyramids", HexSplit::Pyramids),
    ("quadratic tetrahedra", HexSplit::QuadraticTetrahedra),
    ("quadratic hexahedra", HexSplit::QuadraticHexahedron),
];

fn as_kind(hexes: &OwnedMesh, kind: HexSplit) -> OwnedMesh {
    if kind == HexSplit::Hexahedron {
        hexes.clone()
    } else {
        split_hexahedra(hexes, 0.1, |_| kind)
    }
}

/// Looking down -z at the centre of `[0, 1]^2 x [0, depth]`, `size` pixels over 1.2 units.
fn orthographic(depth: f64) -> Camera {
    Camera {
        position: [0.5, 0.5, depth + 3.0],
        focal_point: [0.5, 0.5, 0.5 * depth],
        view_up: [0.0, 1.0, 0.0],
        view_angle: 30.0,
        parallel_scale: 0.6,
        parallel_projection: true,
    }
}

fn constant_density(sigma: f64) -> DensityFunction {
    DensityFunction::new(&[ALPHA as f32; 2], 0.0, 1.0, sigma, DT).unwrap()
}

fn draw(
    mesh: &OwnedMesh,
    density: &DensityFunction,
    table: &[[f32; 3]],
    camera: &Camera,
    size: u32,
    opts: ReferenceOptions,
) -> ReferenceImage {
    let (smin, smax) = density.scalar_range();
    let colours = ColourMap { table, smin, smax };
    let opts = ReferenceOptions { width: size, height: size, ..opts };
    reference_render(&mesh.view(), density, &colours, camera, &opts).unwrap()
}

fn unshaded() -> ReferenceOptions {
    ReferenceOptions { shading: Shading::off(), ..ReferenceOptions::default() }
}

/// Orthographic pixels (of `size` over 1.2 units centred on x = y = 0.5) whose footprint lies
/// inside `[0, 1]^2`.
fn interior(size: u32, sigma: f64) -> Vec<usize> {
    let w = 1.2 / size as f64;
    let inside = |i: usize| {
        let x = 0.5 + (i as f64 + 0.5 - 0.5 * size as f64) * w;
        x - 0.5 * sigma > 1e-9 && x + 0.5 * sigma < 1.0 - 1e-9
    };
    let n = size as usize;
    (0..n * n).filter(|&p| inside(p % n) && inside(p / n)).collect()
}

fn max_error(img: &ReferenceImage, pixels: &[usize], expected: f64) -> f64 {
    pixels.iter().flat_map(|&p| (0..3).map(move |c| (img.rgb[3 * p + c] as f64 - expected).abs())).fold(0.0, f64::max)
}

#[test]
fn constant_slab_is_one_minus_exp_of_tau_l_on_every_cell_type() {
    let size = 24;
    let sigma = 1.2 / size as f64;
    let depth = 0.8;
    let expected = 1.0 - (1.0 - ALPHA).powf(depth / DT);
    let density = constant_density(sigma);
    let hexes = box_hexahedra([3, 3, 2], [1.0, 1.0, depth], |_| 0.5);
    let pixels = interior(size, sigma);
    let mut meshes: Vec<(String, OwnedMesh)> =
        KINDS.iter().map(|&(name, k)| (name.to_string(), as_kind(&hexes, k))).collect();
    meshes.push(("mixed".into(), mixed_box([6, 6, 4], [1.0, 1.0, depth], 0.1, |_| 0.5)));
    let mut cell_field = box_hexahedra([3, 3, 2], [1.0, 1.0, depth], |_| 0.5);
    cell_field.scalars = vec![0.5; 18];
    cell_field.cell_field = true;
    meshes.push(("cell field".into(), cell_field));
    for (name, mesh) in &meshes {
        let img = draw(mesh, &density, &WHITE, &orthographic(depth), size, unshaded());
        let err = max_error(&img, &pixels, expected);
        assert!(err < 1e-4, "{name}: max error {err:.2e} from {expected:.6}");
        assert_eq!((img.stats.degenerate, img.stats.inverted), (0, 0), "{name}");
        // Outside the box's footprint the background shows.
        assert_eq!(img.rgb[0], 0.0, "{name}");
    }
}

/// Extinction linear in the scalar, `tau(s) = TAU_MAX s / depth` over `s in [0, depth]`
/// (opacity entries `1 - exp(-tau dt)`, so `tau` is exactly linear between them).
const TAU_MAX: f64 = 3.0;

fn ramp_density(sigma: f64, depth: f64) -> DensityFunction {
    let n = 1024;
    let opacity: Vec<f32> = (0..n).map(|i| (1.0 - (-TAU_MAX * i as f64 / (n - 1) as f64 * DT).exp()) as f32).collect();
    DensityFunction::new(&opacity, 0.0, depth, sigma, DT).unwrap()
}

/// Grey emission `c = z / depth` through `tau = TAU_MAX z / depth`, entering at `z = depth`:
/// `B = integral_0^depth c tau exp(-integral_z^depth tau) dz`, by composite Simpson.
fn grey_ramp_brightness(depth: f64) -> f64 {
    let n = 20_000;
    let h = depth / n as f64;
    let f = |z: f64| {
        let u = z / depth;
        let optical = TAU_MAX * (depth * depth - z * z) / (2.0 * depth);
        u * TAU_MAX * u * (-optical).exp()
    };
    let mut sum = f(0.0) + f(depth);
    for i in 1..n {
        sum += f(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    sum * h / 3.0
}

#[test]
fn linear_ramp_matches_the_closed_form_on_every_cell_type() {
    let size = 16;
    let sigma = 1.2 / size as f64;
    let depth = 1.0;
    let density = ramp_density(sigma, depth);
    // White emission: B = 1 - T = 1 - exp(-TAU_MAX depth / 2), whatever the step.
    let white = 1.0 - (-TAU_MAX * depth / 2.0).exp();
    let grey = grey_ramp_brightness(depth);
    let hexes = box_hexahedra([2, 2, 3], [1.0, 1.0, depth], |p| p[2]);
    let pixels = interior(size, sigma);
    let mut meshes: Vec<(String, OwnedMesh)> =
        KINDS.iter().map(|&(name, k)| (name.to_string(), as_kind(&hexes, k))).collect();
    meshes.push(("mixed".into(), mixed_box([6, 6, 6], [1.0, 1.0, depth], 0.1, |p| p[2])));
    for (name, mesh) in &meshes {
        let img = draw(mesh, &density, &WHITE, &orthographic(depth), size, unshaded());
        let err = max_error(&img, &pixels, white);
        assert!(err < 1e-4, "{name}, white: max error {err:.2e} from {white:.6}");
        // Grey: the error is second order in the step: 1.4e-4 at the default dt / 4 (where
        // tau changes by 0.075 per step), 3.2e-5 at dt / 8.
        let img = draw(mesh, &density, &GREY, &orthographic(depth), size, unshaded());
        let err = max_error(&img, &pixels, grey);
        assert!(err < 2e-4, "{name}, grey: max error {err:.2e} from {grey:.6}");
        let fine = ReferenceOptions { step: Some(DT / 8.0), ..unshaded() };
        let img = draw(mesh, &density, &GREY, &orthographic(depth), size, fine);
        let err = max_error(&img, &pixels, grey);
        assert!(err < 1e-4, "{name}, grey at dt / 8: max error {err:.2e} from {grey:.6}");
    }
}

#[test]
fn perspective_integrates_optical_depth_over_view_depth() {
    // A slab 8 x 8 x 0.8 seen from 1 unit above its top face with a 60 degree view: corner
    // rays run at up to 39 degrees to the view axis. The optical depth along view depth gives
    // 1 - (1 - alpha)^(0.8 / dt) for every pixel; along ray length it would give more at the
    // corners (by the factor 1 / cos(theta) in the exponent).
    let depth = 0.8;
    let mesh = split_hexahedra(&box_hexahedra([4, 4, 2], [8.0, 8.0, depth], |_| 0.5), 0.0, |_| HexSplit::Tetrahedra);
    let camera = Camera {
        position: [4.0, 4.0, depth + 1.0],
        focal_point: [4.0, 4.0, 0.0],
        view_up: [0.0, 1.0, 0.0],
        view_angle: 60.0,
        parallel_scale: 1.0,
        parallel_projection: false,
    };
    let size = 20;
    let sigma = camera.pixel_width_at([4.0, 4.0, 0.5 * depth], size);
    let img = draw(&mesh, &constant_density(sigma), &WHITE, &camera, size, unshaded());
    let expected = 1.0 - (1.0 - ALPHA).powf(depth / DT);
    let all: Vec<usize> = (0..(size * size) as usize).collect();
    let err = max_error(&img, &all, expected);
    assert!(err < 1e-6, "max error {err:.2e}");
    // The corner ray: 1 / cos(theta) = |d| for d = forward + x right + y up.
    let ppu = camera.pixels_per_unit(1.0, size);
    let x = (0.5 - 0.5 * size as f64) / ppu;
    let along_ray = 1.0 - (1.0 - ALPHA).powf(depth / DT * (1.0 + 2.0 * x * x).sqrt());
    assert!(along_ray - expected > 0.05, "{along_ray} vs {expected}");
}

#[test]
fn footprint_average_enters_the_exponent_as_in_pbvr() {
    // A pixel whose footprint is half inside a constant slab: the particles that can cover it
    // fill half its tube, so PBVR's expected brightness is 1 - exp(-tau L / 2), not the mean
    // (1 - exp(-tau L)) / 2 of a ray inside and a ray outside. Odd width: the centre column's
    // pixel centres lie on the slab's edge x = 0.
    let size = 33u32;
    let depth = 1.0;
    let camera = Camera { focal_point: [0.0, 0.5, 0.5], position: [0.0, 0.5, 4.0], ..orthographic(depth) };
    let sigma = 1.2 / size as f64;
    let mesh = box_hexahedra([2, 2, 2], [1.0, 1.0, depth], |_| 0.5);
    let density = constant_density(sigma);
    let img = draw(&mesh, &density, &WHITE, &camera, size, unshaded());
    let centre = size as usize / 2;
    let rows: Vec<usize> = (4..29).collect();
    let tau_l = -(1.0 - ALPHA).ln() * depth / DT;
    let half_tube = 1.0 - (-0.5 * tau_l).exp();
    let mean_of_rays = 0.5 * (1.0 - (-tau_l).exp());
    for &j in &rows {
        let v = img.rgb[3 * (j * size as usize + centre)] as f64;
        assert!((v - half_tube).abs() < 1e-6, "row {j}: {v} vs {half_tube}");
    }
    // PBVR itself: 2000 members, the mean over the column's 25 pixels (standard error 0.0019).
    let members = 2000;
    let set =
        sample(&mesh.view(), &density, &SamplingOptions::new(Sampler::Poisson, members, 0))
            .unwrap()
            .0;
    let colours = ColourMap { table: &WHITE, smin: 0.0, smax: 1.0 };
    let opts = RenderOptions { width: size, height: size, shading: Shading::off(), ..RenderOptions::default() };
    let pbvr = render(&set.view(), &colours, &camera, &opts).unwrap();
    let mean = rows.iter().map(|&j| pbvr.rgb[3 * (j * size as usize + centre)] as f64).sum::<f64>() / rows.len() as f64;
    let se = (half_tube * (1.0 - half_tube) / (members as f64 * rows.len() as f64)).sqrt();
    assert!((mean - half_tube).abs() < 4.0 * se, "PBVR {mean} vs {half_tube} (se {se:.4})");
    assert!((mean - mean_of_rays).abs() > 8.0 * se, "PBVR {mean} is not clearly away from {mean_of_rays}");
}

/// A smooth field on a 10^3 grid of every cell type (curved quadratic cells included), shaded,
/// with a colour ramp, in perspective.
fn blob_scene() -> (OwnedMesh, DensityFunction, Vec<[f32; 3]>, Camera) {
    let mesh = mixed_box([10, 10, 10], [2.0, 2.0, 2.0], 0.1, |p| {
        let r2 = (p[0] - 1.0).powi(2) + (p[1] - 0.9).powi(2) + (p[2] - 1.1).powi(2);
        (-1.5 * r2).exp() + 0.3 * (3.0 * p[0]).sin() * p[1]
    });
    let mut camera = Camera::framing([0.0; 3], [2.0; 3], false);
    camera.azimuth(30.0);
    camera.elevation(20.0);
    let size = 40;
    let sigma = camera.pixel_width_at([1.0; 3], size);
    let dt = 12f64.sqrt() / 100.0 * 4.0;
    let opacity: Vec<f32> = (0..256).map(|i| 0.8 * (i as f32 / 255.0).powi(2)).collect();
    let density = DensityFunction::new(&opacity, -0.3, 1.2, sigma, dt).unwrap();
    let colours: Vec<[f32; 3]> = (0..256)
        .map(|i| {
            let t = i as f32 / 255.0;
            [t, 1.0 - t, 0.5 + 0.5 * t]
        })
        .collect();
    (mesh, density, colours, camera)
}

fn mean_abs_difference(a: &ReferenceImage, b: &ReferenceImage) -> f64 {
    a.rgb.iter().zip(&b.rgb).map(|(x, y)| (x - y).abs() as f64).sum::<f64>() / a.rgb.len() as f64
}

#[test]
fn halving_the_step_changes_the_image_by_less_than_the_bound() {
    // Bound on the mean absolute difference (RGB in [0, 1]) between the default step dt / 4
    // and dt / 8 (measured 1.4e-5 on an image of mean 0.1); the differences shrink by about 4
    // per halving (second order).
    const BOUND: f64 = 5e-5;
    let (mesh, density, colours, camera) = blob_scene();
    let dt = density.unit_distance();
    let at = |fraction: f64| {
        let opts = ReferenceOptions { supersample: 2, step: Some(fraction * dt), ..ReferenceOptions::default() };
        draw(&mesh, &density, &colours, &camera, 40, opts)
    };
    let (quarter, eighth, sixteenth) = (at(0.25), at(0.125), at(0.0625));
    let d1 = mean_abs_difference(&quarter, &eighth);
    let d2 = mean_abs_difference(&eighth, &sixteenth);
    let mean = quarter.rgb.iter().map(|&v| v as f64).sum::<f64>() / quarter.rgb.len() as f64;
    eprintln!("mean brightness {mean:.4}; step dt/4 -> dt/8: {d1:.2e}; dt/8 -> dt/16: {d2:.2e}");
    assert!(mean > 0.05, "the test image is too dark to test anything ({mean})");
    assert!(d1 < BOUND, "halving the default step changed the image by {d1:.2e}");
    assert!(d2 < 0.5 * d1, "no convergence: {d1:.2e} then {d2:.2e}");
    // The default (None) is dt / 4.
    let default = draw(
        &mesh,
        &density,
        &colours,
        &camera,
        40,
        ReferenceOptions { supersample: 2, ..ReferenceOptions::default() },
    );
    assert_eq!(default.rgb, quarter.rgb);
    assert!((default.stats.step - 0.25 * dt).abs() < 1e-15);
}

#[test]
fn the_image_does_not_depend_on_the_thread_count() {
    let (mesh, density, colours, camera) = blob_scene();
    let run = |threads| {
        with_threads(threads, || draw(&mesh, &density, &colours, &camera, 24, ReferenceOptions::default())).unwrap()
    };
    let (one, two, three) = (run(1), run(2), run(3));
    assert_eq!(one.rgb, two.rgb);
    assert_eq!(one.rgb, three.rgb);
    assert_eq!(one.stats, two.stats);
}

#[test]
fn invalid_cells_are_skipped_and_counted() {
    let size = 16;
    let sigma = 1.2 / size as f64;
    let density = constant_density(sigma);
    let mesh = box_hexahedra([2, 2, 2], [1.0, 1.0, 1.0], |_| 0.5);
    let clean = draw(&mesh, &density, &WHITE, &orthographic(1.0), size, unshaded());
    // Append a degenerate cell (every node the same point) and an inverted one (a mirrored
    // copy of cell 0, overlapping the box).
    let mut bad = mesh.clone();
    let first: Vec<i64> = bad.connectivity[0..8].to_vec();
    let mirrored = [first[4], first[5], first[6], first[7], first[0], first[1], first[2], first[3]];
    for nodes in [[first[0]; 8], mirrored] {
        bad.connectivity.extend(nodes);
        bad.cell_types.push(12);
        bad.offsets.push(bad.connectivity.len() as i64);
        bad.cell_ids.push(bad.cell_ids.len() as u64);
    }
    let img = draw(&bad, &density, &WHITE, &orthographic(1.0), size, unshaded());
    assert_eq!((img.stats.degenerate, img.stats.inverted), (1, 1));
    assert_eq!(img.rgb, clean.rgb);
}

#[test]
fn rejects_bad_options() {
    let mesh = box_hexahedra([1, 1, 1], [1.0, 1.0, 1.0], |_| 0.5);
    let density = constant_density(0.05);
    let colours = ColourMap { table: &WHITE, smin: 0.0, smax: 1.0 };
    let camera = orthographic(1.0);
    for opts in [
        ReferenceOptions { supersample: 0, ..ReferenceOptions::default() },
        ReferenceOptions { step: Some(0.0), ..ReferenceOptions::default() },
        ReferenceOptions { step: Some(1e-8), ..ReferenceOptions::default() },
        ReferenceOptions { width: 0, ..ReferenceOptions::default() },
    ] {
        assert!(reference_render(&mesh.view(), &density, &colours, &camera, &opts).is_err());
    }
}
