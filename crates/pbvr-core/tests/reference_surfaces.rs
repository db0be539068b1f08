//! The reference renderer's clipping, colour field and surfaces against closed forms.
//!
//! The volume is a constant slab `[0, 1]^2 x [0, L]` of extinction `tau` and colour `c`, seen
//! orthographically down `-z` over a background `bg`; its own image is
//! `c (1 - e^{-tau L}) + e^{-tau L} bg` (exactly: a constant colour telescopes through the
//! step compositing). A surface of opacity `a` and colour `s` is an opacity step on the
//! pixel's central ray: `C += T a s`, `T *= 1 - a`.

mod common;

use common::{box_hexahedra, split_to_tetrahedra, OwnedMesh};
use pbvr_core::reference::{reference_render, ReferenceImage, ReferenceOptions};
use pbvr_core::render::ColourMap;
use pbvr_core::{Camera, ClipRegion, DensityFunction, Field, Mesh, Plane, Shading, Surface, SurfaceColour, SurfaceMesh};

const DT: f64 = 0.1;
const ALPHA: f64 = 0.05;
const L: f64 = 0.8;
const SIZE: u32 = 24;
const C: [f64; 3] = [0.8, 0.6, 0.4];
const BG: [f32; 3] = [0.2, 0.3, 0.4];
const GREY: [[f32; 3]; 2] = [[0.0; 3], [1.0; 3]];

fn colour_table() -> Vec<[f32; 3]> {
    vec![C.map(|v| v as f32); 2]
}

/// Looking down -z at the centre of `[0, 1]^2 x [0, L]`, 1.2 units across.
fn camera() -> Camera {
    Camera {
        position: [0.5, 0.5, L + 3.0],
        focal_point: [0.5, 0.5, 0.5 * L],
        view_up: [0.0, 1.0, 0.0],
        view_angle: 30.0,
        parallel_scale: 0.6,
        parallel_projection: true,
    }
}

fn sigma() -> f64 {
    1.2 / SIZE as f64
}

fn density() -> DensityFunction {
    DensityFunction::new(&[ALPHA as f32; 2], 0.0, 1.0, sigma(), DT).unwrap()
}

fn tau() -> f64 {
    density().tau(0.5)
}

fn slab() -> OwnedMesh {
    box_hexahedra([3, 3, 2], [1.0, 1.0, L], |_| 0.5)
}

fn draw(mesh: &Mesh, table: &[[f32; 3]], range: (f64, f64), opts: ReferenceOptions) -> ReferenceImage {
    let colours = ColourMap { table, smin: range.0, smax: range.1 };
    let opts = ReferenceOptions { width: SIZE, height: SIZE, background: BG, ..opts };
    reference_render(mesh, &density(), &colours, &camera(), &opts).unwrap()
}

fn unshaded() -> ReferenceOptions {
    ReferenceOptions { shading: Shading::off(), ..ReferenceOptions::default() }
}

/// The world x (or y, by symmetry) of pixel column `i`'s centre.
fn centre(i: usize) -> f64 {
    0.5 + (i as f64 + 0.5 - 0.5 * SIZE as f64) * 1.2 / SIZE as f64
}

/// Pixels whose footprint lies inside `[0, 1]^2`.
fn interior() -> Vec<usize> {
    let inside = |i: usize| centre(i) - 0.5 * sigma() > 1e-9 && centre(i) + 0.5 * sigma() < 1.0 - 1e-9;
    let n = SIZE as usize;
    (0..n * n).filter(|&p| inside(p % n) && inside(p / n)).collect()
}

/// The largest difference over `pixels` from `expected(pixel)`.
fn max_error(img: &ReferenceImage, pixels: &[usize], expected: impl Fn(usize) -> [f64; 3]) -> f64 {
    let mut worst = 0.0f64;
    for &p in pixels {
        let e = expected(p);
        for c in 0..3 {
            worst = worst.max((img.rgb[3 * p + c] as f64 - e[c]).abs());
        }
    }
    worst
}

/// The square `[-0.5, 1.5]^2` at height `z` (two triangles: pixel centres lie on their shared
/// diagonal), covering the whole view.
fn square(z: f64, alpha: f32, colour: [f32; 3]) -> Surface {
    Surface {
        mesh: SurfaceMesh {
            positions: vec![[-0.5, -0.5, z], [1.5, -0.5, z], [1.5, 1.5, z], [-0.5, 1.5, z]],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            normals: None,
            scalars: None,
        },
        alpha,
        colour: SurfaceColour::Fixed(colour),
    }
}

const A: f64 = 0.6;
const S: [f32; 3] = [0.1, 0.9, 0.3];

fn with_surfaces(surfaces: Vec<Surface>) -> ReferenceOptions {
    ReferenceOptions { surfaces, ..unshaded() }
}

fn bg(c: usize) -> f64 {
    BG[c] as f64
}

#[test]
fn a_surface_in_front_of_the_slab() {
    let mesh = slab();
    let img = draw(&mesh.view(), &colour_table(), (0.0, 1.0), with_surfaces(vec![square(L + 0.5, A as f32, S)]));
    let e = (-tau() * L).exp();
    let err = max_error(&img, &interior(), |_| {
        [0, 1, 2].map(|c| A * S[c] as f64 + (1.0 - A) * C[c] * (1.0 - e) + (1.0 - A) * e * bg(c))
    });
    assert!(err < 1e-6, "max error {err:.2e}");
    // Outside the slab: the surface over the background.
    let p = 0;
    for c in 0..3 {
        let expected = A * S[c] as f64 + (1.0 - A) * bg(c);
        assert!((img.rgb[3 * p + c] as f64 - expected).abs() < 1e-6);
    }
    // One crossing per pixel, the shared diagonal included.
    assert_eq!(img.stats.crossings, (SIZE * SIZE) as u64);
}

#[test]
fn a_surface_behind_the_slab() {
    let mesh = slab();
    let img = draw(&mesh.view(), &colour_table(), (0.0, 1.0), with_surfaces(vec![square(-0.5, A as f32, S)]));
    let e = (-tau() * L).exp();
    let err = max_error(&img, &interior(), |_| {
        [0, 1, 2].map(|c| C[c] * (1.0 - e) + e * (A * S[c] as f64 + (1.0 - A) * bg(c)))
    });
    assert!(err < 1e-6, "max error {err:.2e}");
}

#[test]
fn a_surface_in_the_middle_of_the_slab_splits_it() {
    // On the hexahedra and on tetrahedra (the exact linear path); the plane z = L / 2 is not a
    // step boundary of the depth grid (the camera is at L + 3 and steps are dt / 4 = 0.025).
    let hexes = slab();
    for mesh in [hexes.clone(), split_to_tetrahedra(&hexes)] {
        let img = draw(&mesh.view(), &colour_table(), (0.0, 1.0), with_surfaces(vec![square(0.5 * L + 0.013, A as f32, S)]));
        let (front, back) = ((-tau() * (0.5 * L - 0.013)).exp(), (-tau() * (0.5 * L + 0.013)).exp());
        let err = max_error(&img, &interior(), |_| {
            [0, 1, 2].map(|c| {
                C[c] * (1.0 - front)
                    + front * (A * S[c] as f64 + (1.0 - A) * (C[c] * (1.0 - back) + back * bg(c)))
            })
        });
        assert!(err < 1e-6, "max error {err:.2e}");
    }
}

#[test]
fn two_surfaces_composite_in_depth_order() {
    let (a1, s1) = (0.3, [1.0f32, 0.2, 0.0]);
    let (a2, s2) = (0.7, [0.0f32, 0.4, 1.0]);
    let mesh = slab();
    let e = (-tau() * L).exp();
    let expected = |_| {
        [0, 1, 2].map(|c| {
            a1 * s1[c] as f64
                + (1.0 - a1) * (C[c] * (1.0 - e) + e * (a2 * s2[c] as f64 + (1.0 - a2) * bg(c)))
        })
    };
    // The order they are given in does not matter.
    for order in [[0, 1], [1, 0]] {
        let both = [square(L + 0.2, a1 as f32, s1), square(-0.2, a2 as f32, s2)];
        let surfaces = order.iter().map(|&i| both[i].clone()).collect();
        let img = draw(&mesh.view(), &colour_table(), (0.0, 1.0), with_surfaces(surfaces));
        let err = max_error(&img, &interior(), expected);
        assert!(err < 1e-6, "order {order:?}: max error {err:.2e}");
    }
    // Both in front: a1 s1 + (1 - a1)(a2 s2 + (1 - a2) B_slab).
    let img = draw(
        &mesh.view(),
        &colour_table(),
        (0.0, 1.0),
        with_surfaces(vec![square(L + 0.4, a2 as f32, s2), square(L + 0.6, a1 as f32, s1)]),
    );
    let err = max_error(&img, &interior(), |_| {
        [0, 1, 2].map(|c| {
            a1 * s1[c] as f64
                + (1.0 - a1) * (a2 * s2[c] as f64 + (1.0 - a2) * (C[c] * (1.0 - e) + e * bg(c)))
        })
    });
    assert!(err < 1e-6, "both in front: max error {err:.2e}");
}

#[test]
fn a_transparent_surface_changes_nothing_and_an_opaque_one_hides_the_volume() {
    let mesh = slab();
    let plain = draw(&mesh.view(), &colour_table(), (0.0, 1.0), unshaded());
    let clear = draw(&mesh.view(), &colour_table(), (0.0, 1.0), with_surfaces(vec![square(0.3 * L, 0.0, S)]));
    assert_eq!(plain.rgb, clear.rgb);
    let opaque = draw(&mesh.view(), &colour_table(), (0.0, 1.0), with_surfaces(vec![square(L + 0.1, 1.0, S)]));
    for p in 0..(SIZE * SIZE) as usize {
        assert_eq!([0, 1, 2].map(|c| opaque.rgb[3 * p + c]), S, "pixel {p}");
    }
}

#[test]
fn a_surface_coloured_by_its_scalars_shows_the_colour_table_at_the_interpolated_scalar() {
    // Scalars = x on the square, a grey table over [0, 1]: the pixel shows x at its centre.
    let mut surface = square(L + 0.5, 1.0, [0.0; 3]);
    surface.mesh.scalars = Some(surface.mesh.positions.iter().map(|p| p[0] as f32).collect());
    surface.colour = SurfaceColour::Scalars;
    let mesh = slab();
    let img = draw(&mesh.view(), &GREY, (0.0, 1.0), with_surfaces(vec![surface]));
    let n = SIZE as usize;
    let all: Vec<usize> = (0..n * n).collect();
    let err = max_error(&img, &all, |p| [centre(p % n).clamp(0.0, 1.0); 3]);
    assert!(err < 1e-6, "max error {err:.2e}");
}

/// The square tilted by `theta` about the x axis through the view centre (its plane normal
/// `(0, -sin theta, cos theta)` makes the angle theta with the view direction).
fn tilted(theta: f64, colour: [f32; 3]) -> Surface {
    let (s, c) = theta.sin_cos();
    let at = |x: f64, v: f64| [x, 0.5 + v * c, L + 0.5 + v * s];
    Surface {
        mesh: SurfaceMesh {
            positions: vec![at(-0.5, -1.0), at(1.5, -1.0), at(1.5, 1.0), at(-0.5, 1.0)],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            normals: None,
            scalars: None,
        },
        alpha: 1.0,
        colour: SurfaceColour::Fixed(colour),
    }
}

#[test]
fn a_tilted_surface_is_shaded_as_particles_are() {
    let colour = [0.5f32, 0.3, 0.1];
    let theta = 40f64.to_radians();
    let sh = Shading::default();
    let cos = theta.cos();
    let lit = |c: f32| {
        (c as f64 * (sh.ambient as f64 + sh.diffuse as f64 * cos) + sh.specular as f64 * cos.powf(sh.shininess as f64))
            .clamp(0.0, 1.0)
    };
    let expected = colour.map(lit);
    let mesh = slab();
    let n = SIZE as usize;
    let all: Vec<usize> = (0..n * n).collect();
    let shaded = |s: Surface| ReferenceOptions { surfaces: vec![s], ..ReferenceOptions::default() };

    // The plane normal, either winding (two-sided).
    let mut flipped = tilted(theta, colour);
    flipped.mesh.triangles = vec![[0, 2, 1], [0, 3, 2]];
    for s in [tilted(theta, colour), flipped] {
        let img = draw(&mesh.view(), &colour_table(), (0.0, 1.0), shaded(s));
        let err = max_error(&img, &all, |_| expected);
        assert!(err < 1e-6, "max error {err:.2e}");
    }
    // Vertex normals replace the plane's: a flat square with normals tilted by theta, of any
    // length, shades the same; zero normals fall back to the plane normal (here |n.v| = 1).
    let mut flat = square(L + 0.5, 1.0, colour);
    let (s, c) = theta.sin_cos();
    flat.mesh.normals = Some(vec![[0.0, 3.0 * s as f32, 3.0 * c as f32]; 4]);
    let img = draw(&mesh.view(), &colour_table(), (0.0, 1.0), shaded(flat.clone()));
    assert!(max_error(&img, &all, |_| expected) < 1e-6);
    flat.mesh.normals = Some(vec![[0.0; 3]; 4]);
    let img = draw(&mesh.view(), &colour_table(), (0.0, 1.0), shaded(flat.clone()));
    let facing = colour.map(|v| (v as f64 * (sh.ambient + sh.diffuse) as f64 + sh.specular as f64).clamp(0.0, 1.0));
    assert!(max_error(&img, &all, |_| facing) < 1e-6);
    // Without shading: the colour itself.
    let img = draw(&mesh.view(), &colour_table(), (0.0, 1.0), with_surfaces(vec![tilted(theta, colour)]));
    assert!(max_error(&img, &all, |_| colour.map(|v| v as f64)) < 1e-6);
}

fn clipped(planes: Vec<Plane>) -> ReferenceOptions {
    ReferenceOptions { clip: ClipRegion { planes }, ..unshaded() }
}

#[test]
fn clipping_a_slab_at_half_its_thickness_halves_its_optical_depth() {
    let hexes = slab();
    let keep_top = Plane::new([0.0, 0.0, 0.5 * L], [0.0, 0.0, 1.0]).unwrap();
    let keep_bottom = Plane::new([0.0, 0.0, 0.5 * L], [0.0, 0.0, -1.0]).unwrap();
    let e = (-tau() * 0.5 * L).exp();
    for mesh in [hexes.clone(), split_to_tetrahedra(&hexes)] {
        for plane in [keep_top, keep_bottom] {
            let img = draw(&mesh.view(), &colour_table(), (0.0, 1.0), clipped(vec![plane]));
            let err = max_error(&img, &interior(), |_| [0, 1, 2].map(|c| C[c] * (1.0 - e) + e * bg(c)));
            assert!(err < 1e-6, "{plane:?}: max error {err:.2e}");
        }
        // Both: nothing is left.
        let img = draw(&mesh.view(), &colour_table(), (0.0, 1.0), clipped(vec![keep_top, keep_bottom]));
        assert!(img.rgb.chunks(3).all(|p| p == BG), "an empty region shows the background");
    }
}

#[test]
fn a_clip_plane_oblique_to_the_view() {
    // Keeps (x - 0.5) + (z - L/2) >= 0: the kept thickness at x is L/2 + (x - 0.5), linear in
    // x, so the footprint's mean optical depth is that at the pixel centre.
    let hexes = slab();
    let plane = Plane::new([0.5, 0.5, 0.5 * L], [1.0, 0.0, 1.0]).unwrap();
    let n = SIZE as usize;
    let pixels: Vec<usize> = interior().into_iter().filter(|&p| (centre(p % n) - 0.5).abs() + 0.5 * sigma() < 0.5 * L).collect();
    assert!(pixels.len() > 100);
    for mesh in [hexes.clone(), split_to_tetrahedra(&hexes)] {
        let img = draw(&mesh.view(), &colour_table(), (0.0, 1.0), clipped(vec![plane]));
        let err = max_error(&img, &pixels, |p| {
            let e = (-tau() * (0.5 * L + centre(p % n) - 0.5)).exp();
            [0, 1, 2].map(|c| C[c] * (1.0 - e) + e * bg(c))
        });
        assert!(err < 1e-6, "max error {err:.2e}");
    }
}

#[test]
fn a_colour_field_colours_the_slab_while_the_field_sets_its_opacity() {
    // Field 0.5 everywhere (constant tau); colour field = x through a grey table over [0, 1]:
    // the pixel shows x (the footprint mean of a linear colour is that at its centre) times
    // the slab's opacity, over the background.
    let hexes = slab();
    let e = (-tau() * L).exp();
    let n = SIZE as usize;
    for mesh in [hexes.clone(), split_to_tetrahedra(&hexes)] {
        let colour: Vec<f64> = mesh.points.iter().map(|p| p[0]).collect();
        let view = mesh.view().with_colour(Field::Point(&colour)).unwrap();
        let img = draw(&view, &GREY, (0.0, 1.0), unshaded());
        let err = max_error(&img, &interior(), |p| [0, 1, 2].map(|c| centre(p % n) * (1.0 - e) + e * bg(c)));
        assert!(err < 1e-6, "max error {err:.2e}");
    }
}
