//! The footprint rule on single particles: exact pixel sets for any side, across tile borders,
//! and the limits that keep a frame's cost bounded.

use pbvr_core::particles::ParticleView;
use pbvr_core::render::{ColourMap, RenderOptions, MAX_FOOTPRINT};
use pbvr_core::{render, Camera, Shading};

const WHITE: [[f32; 3]; 2] = [[1.0; 3], [1.0; 3]];

fn ortho(height_world: f64) -> Camera {
    Camera {
        position: [0.0, 0.0, 10.0],
        focal_point: [0.0, 0.0, 0.0],
        view_up: [0.0, 1.0, 0.0],
        view_angle: 30.0,
        parallel_scale: height_world / 2.0,
        parallel_projection: true,
    }
}

/// Pixels lit by particles at `points` (one member), image `n x n` over a world square of side 1.
fn lit(points: &[[f32; 3]], sigma: f64, n: u32, camera: &Camera) -> Vec<(usize, usize)> {
    let scalars = vec![0.5f32; points.len()];
    let normals = vec![0u32; points.len()];
    let offsets = [0, points.len()];
    let view = ParticleView { positions: points, scalars: &scalars, normals: &normals, member_offsets: &offsets, sigma, first_member: 0 };
    let opts = RenderOptions { width: n, height: n, shading: Shading::off(), ..RenderOptions::default() };
    let img = render(&view, &ColourMap { table: &WHITE, smin: 0.0, smax: 1.0 }, camera, &opts).unwrap();
    let mut out = vec![];
    for j in 0..n as usize {
        for i in 0..n as usize {
            if img.rgb[(j * n as usize + i) * 3] > 0.0 {
                out.push((i, j));
            }
        }
    }
    out
}

/// The pixels whose centres lie in [c - w/2, c + w/2) on each axis, by brute force.
fn expected(cx: f64, cy: f64, w: f64, n: usize) -> Vec<(usize, usize)> {
    let inside = |c: f64, p: usize| {
        let centre = p as f64 + 0.5;
        centre >= c - w / 2.0 && centre < c + w / 2.0
    };
    let mut out = vec![];
    for j in 0..n {
        for i in 0..n {
            if inside(cx, i) && inside(cy, j) {
                out.push((i, j));
            }
        }
    }
    out
}

#[test]
fn footprints_cover_exactly_the_pixels_whose_centres_they_contain() {
    let n = 100u32;
    let cam = ortho(1.0);
    // World x maps to pixel x = 50 + 100 x; world y to pixel y = 50 - 100 y.
    let mut rng = pbvr_core::random::Stream::new(8, 8, 8);
    for _ in 0..200 {
        let w = 0.2 + 60.0 * rng.uniform().powi(2);
        let (px, py) = (100.0 * rng.uniform(), 100.0 * rng.uniform());
        let p = [((px - 50.0) / 100.0) as f32, ((50.0 - py) / 100.0) as f32, 0.0];
        // Recompute the centre from the f32 position, as the renderer sees it.
        let (cx, cy) = (50.0 + 100.0 * p[0] as f64, 50.0 - 100.0 * p[1] as f64);
        let got = lit(&[p], w / 100.0, n, &cam);
        let want = expected(cx, cy, w, n as usize);
        // Exact up to f32 rounding of pixel-centre comparisons: allow edge pixels to differ
        // only where a centre lies within 1e-3 pixel of the square's border.
        let border = |&(i, j): &(usize, usize)| {
            let d = |c: f64, p: usize| ((p as f64 + 0.5) - (c - w / 2.0)).abs().min(((p as f64 + 0.5) - (c + w / 2.0)).abs());
            d(cx, i) < 1e-3 || d(cy, j) < 1e-3
        };
        let extra: Vec<_> = got.iter().filter(|p| !want.contains(p) && !border(p)).collect();
        let missing: Vec<_> = want.iter().filter(|p| !got.contains(p) && !border(p)).collect();
        assert!(extra.is_empty() && missing.is_empty(), "w {w}, centre ({cx}, {cy}): extra {extra:?}, missing {missing:?}");
    }
}

#[test]
fn a_footprint_may_fill_whole_tiles() {
    // 64 x 64 pixels around the centre: several 32-pixel tiles, each covered completely.
    let got = lit(&[[0.0, 0.0, 0.0]], 0.64, 100, &ortho(1.0));
    assert_eq!(got.len(), 64 * 64);
}

#[test]
fn orthographic_footprints_beyond_the_limit_are_refused() {
    let points = [[0.0f32; 3]];
    let view = ParticleView { positions: &points, scalars: &[0.5], normals: &[0], member_offsets: &[0, 1], sigma: 0.7, first_member: 0 };
    let opts = RenderOptions { width: 100, height: 100, ..RenderOptions::default() };
    let err = render(&view, &ColourMap { table: &WHITE, smin: 0.0, smax: 1.0 }, &ortho(1.0), &opts).unwrap_err();
    assert!(err.to_string().contains("pixels each"), "{err}");
    assert!(MAX_FOOTPRINT >= 64.0);
}

#[test]
fn perspective_particles_nearer_than_the_clip_plane_are_dropped() {
    // A camera inside a cloud of particles: the nearest ones would cover the whole image.
    let mut rng = pbvr_core::random::Stream::new(9, 9, 9);
    let points: Vec<[f32; 3]> = (0..20_000).map(|_| [rng.uniform() as f32 - 0.5, rng.uniform() as f32 - 0.5, rng.uniform() as f32 - 0.5]).collect();
    let cam = Camera { position: [0.0, 0.0, 0.0], focal_point: [0.0, 0.0, -1.0], ..ortho(1.0) };
    let cam = Camera { parallel_projection: false, ..cam };
    let sigma = 0.01;
    let scalars = vec![0.5f32; points.len()];
    let normals = vec![0u32; points.len()];
    let view = ParticleView { positions: &points, scalars: &scalars, normals: &normals, member_offsets: &[0, points.len()], sigma, first_member: 0 };
    let opts = RenderOptions { width: 200, height: 200, shading: Shading::off(), ..RenderOptions::default() };
    let img = render(&view, &ColourMap { table: &WHITE, smin: 0.0, smax: 1.0 }, &cam, &opts).unwrap();
    let lit = img.rgb.iter().filter(|&&v| v > 0.0).count() / 3;
    // Without the clip, a particle at depth 1e-4 would light every pixel.
    assert!(lit > 0 && lit < 200 * 200, "{lit} pixels lit");
    // The nearest kept particle has a footprint of at most MAX_FOOTPRINT pixels.
    let k = cam.pixels_per_unit(1.0, 200);
    let z_near = sigma * k / MAX_FOOTPRINT as f64;
    assert!(z_near > 0.0 && z_near < 0.5);
}
