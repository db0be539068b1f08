//! pbvr-core: particle-based volume rendering (PBVR) of irregular volume meshes.
//!
//! The data flow follows Kawamura, Sakamoto and Koyamada (JCST 2010) and the project's
//! conventions document (`docs/CONVENTIONS.md`):
//!
//! ```text
//! mesh -> transfer function -> density rho(s) -> per-cell sampling -> particle set (L_R members)
//!      -> renderer (camera, Z-buffer per member, deferred shading, exact accumulation) -> image
//! ```
//!
//! This crate is pure Rust (no Python); `pbvr-py` is a thin binding over it.

pub mod camera;
pub mod cell;
pub mod clip;
pub mod density;
pub mod error;
pub mod geometry;
pub mod machine;
pub mod mesh;
pub mod particles;
pub mod random;
pub mod reference;
pub mod render;
pub mod sampling;
pub mod surface;
pub mod simd;

pub use camera::Camera;
pub use cell::CellType;
pub use clip::{ClipRegion, Plane};
pub use density::DensityFunction;
pub use error::{Error, Result};
pub use mesh::{Field, Mesh};
pub use particles::ParticleSet;
pub use reference::{reference_render, ReferenceImage, ReferenceOptions};
pub use render::{render, Film, Raster, RenderOptions, Renderer, Shading};
pub use surface::{Surface, SurfaceColour, SurfaceMesh};
pub use sampling::{sample, sample_with, spatial_order, CellTable, MemberRange, Sampler, SamplingOptions, SamplingStats, ScalarBounds};

/// The rayon pool of exactly `threads` threads (0 = all cores) for sampling and the
/// reference. The thread count is explicit so that several processes per machine do not
/// oversubscribe it. Pools are kept per thread count for the life of the process: a call does
/// not pay for starting threads.
pub fn pool(threads: usize) -> Result<std::sync::Arc<rayon::ThreadPool>> {
    static POOLS: Pools = std::sync::Mutex::new(Vec::new());
    pool_in(&POOLS, threads, "pbvr")
}

/// The pool of [`Renderer`]s of `threads` threads: apart from the sampling pool, so that a
/// frame drawn while the next members are sampled (progressive rendering) shares the cores
/// with the sampling instead of waiting behind all of its tasks.
pub(crate) fn render_pool(threads: usize) -> Result<std::sync::Arc<rayon::ThreadPool>> {
    static POOLS: Pools = std::sync::Mutex::new(Vec::new());
    pool_in(&POOLS, threads, "pbvr-render")
}

type Pools = std::sync::Mutex<Vec<(usize, std::sync::Arc<rayon::ThreadPool>)>>;

fn pool_in(pools: &Pools, threads: usize, name: &'static str) -> Result<std::sync::Arc<rayon::ThreadPool>> {
    let mut pools = pools.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, p)) = pools.iter().find(|(n, _)| *n == threads) {
        return Ok(p.clone());
    }
    let p = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(move |i| format!("{name}-{i}"))
        .build()
        .map_err(|e| Error::Invalid(format!("cannot start {threads} threads: {e}")))?;
    let p = std::sync::Arc::new(p);
    pools.push((threads, p.clone()));
    Ok(p)
}

/// Run `f` on the pool of `threads` threads (see [`pool`]).
pub fn with_threads<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> Result<R> {
    Ok(pool(threads)?.install(f))
}
