//! Rendering throughput on synthetic particles (uniform in a unit cube, no spatial coherence:
//! the renderer's worst case for locality), without Python in the way:
//!
//!     cargo run -p pbvr-core --release --example render_synthetic -- THREADS
//!
//! `PROBE_N` sets the particle count (default 4,000,000, in 144 members).
use pbvr_core::particles::ParticleView;
use pbvr_core::render::{ColourMap, RenderOptions};
use pbvr_core::{Camera, Shading};
fn main() {
    let n: usize = std::env::var("PROBE_N").ok().map(|v| v.parse().unwrap()).unwrap_or(4_000_000);
    let reps = 144;
    let mut s = pbvr_core::random::Stream::new(1, 2, 3);
    let positions: Vec<[f32; 3]> = (0..n).map(|_| [s.uniform() as f32, s.uniform() as f32, s.uniform() as f32]).collect();
    let scalars: Vec<f32> = (0..n).map(|_| s.uniform() as f32).collect();
    let normals: Vec<u32> = (0..n).map(|_| s.next_u32() | 1).collect();
    let offsets: Vec<usize> = (0..=reps).map(|m| m * n / reps).collect();
    let cam = Camera::framing([0.0; 3], [1.0; 3], false);
    let sigma = cam.pixel_width_at([0.5; 3], 512);
    let view = ParticleView { positions: &positions, scalars: &scalars, normals: &normals, member_offsets: &offsets, sigma, first_member: 0 };
    let table = vec![[0.2f32, 0.4, 0.6], [0.9, 0.5, 0.1]];
    let cm = ColourMap { table: &table, smin: 0.0, smax: 1.0 };
    let threads: usize = std::env::args().nth(1).map(|a| a.parse().unwrap()).unwrap_or(1);
    for shading in [true, false] {
        let opts = RenderOptions { shading: if shading { Shading::default() } else { Shading::off() }, ..RenderOptions::default() };
        for _ in 0..3 {
            let t = std::time::Instant::now();
            let img = pbvr_core::with_threads(threads, || pbvr_core::render(&view, &cm, &cam, &opts)).unwrap().unwrap();
            let dt = t.elapsed().as_secs_f64();
            println!("shading {shading} threads {threads}: {:.4} s, {:.1} M/s (mean {})", dt, n as f64 / dt / 1e6, img.rgb.iter().sum::<f32>() / img.rgb.len() as f32);
        }
    }
}
