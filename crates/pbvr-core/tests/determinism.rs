//! Reproducibility: the particle set and the image depend on the seed and nothing else — not
//! on the thread count, not on the order of the cells — and the level-of-detail option draws
//! exactly the first members.

mod common;

use common::{box_hexahedra, split_to_tetrahedra, OwnedMesh};
use pbvr_core::particles::{ParticleSet, ParticleView};
use pbvr_core::render::{ColourMap, Image};
use pbvr_core::{render, sample, Raster, with_threads, Camera, DensityFunction, RenderOptions, Sampler, SamplingOptions, SamplingStats};

const LO: [f64; 3] = [0.0; 3];
const HI: [f64; 3] = [2.0, 1.5, 1.2];
const HEIGHT: u32 = 96;
const WIDTH: u32 = 120;

fn field(p: [f64; 3]) -> f64 {
    (3.0 * p[0]).sin() * (2.5 * p[1]).cos() + 0.4 * p[2]
}

/// 20 x 15 x 12 = 3600 hexahedra and 21600 tetrahedra: several of the sampler's work chunks
/// (2048 cells), so that two threads really share the cells.
fn hexahedra() -> OwnedMesh {
    box_hexahedra([20, 15, 12], HI, field)
}

fn meshes() -> [(&'static str, OwnedMesh); 2] {
    let hex = hexahedra();
    let tet = split_to_tetrahedra(&hex);
    [("hexahedra", hex), ("tetrahedra", tet)]
}

/// An oblique perspective view of the box.
fn camera() -> Camera {
    let mut cam = Camera::framing(LO, HI, false);
    cam.azimuth(35.0);
    cam.elevation(25.0);
    cam
}

fn density() -> DensityFunction {
    // A ramp with a bump, over the field's range [-1, 1.48].
    let opacity: Vec<f32> = (0..64)
        .map(|i| {
            let t = i as f32 / 63.0;
            0.02 + 0.15 * t * t + 0.25 * (-((t - 0.4) / 0.08).powi(2)).exp()
        })
        .collect();
    let sigma = camera().pixel_width_at([1.0, 0.75, 0.6], HEIGHT);
    DensityFunction::new(&opacity, -1.0, 1.5, sigma, 0.05).unwrap()
}

const COLOURS: [[f32; 3]; 4] = [[0.1, 0.2, 0.9], [0.2, 0.8, 0.3], [0.9, 0.9, 0.1], [0.9, 0.1, 0.1]];

fn colours() -> ColourMap<'static> {
    ColourMap { table: &COLOURS, smin: -1.0, smax: 1.5 }
}

fn run_sampler(mesh: &OwnedMesh, sampler: Sampler, repetitions: u32, seed: u64, threads: usize) -> (ParticleSet, SamplingStats) {
    let density = density();
    let opts = SamplingOptions::new(sampler, repetitions, seed);
    let view = mesh.view();
    with_threads(threads, || sample(&view, &density, &opts)).unwrap().unwrap()
}

fn draw(view: &ParticleView, opts: &RenderOptions, threads: usize) -> Image {
    let cam = camera();
    with_threads(threads, || render(view, &colours(), &cam, opts)).unwrap().unwrap()
}

fn options(subpixel: u32, members: Option<usize>) -> RenderOptions {
    RenderOptions {
        width: WIDTH,
        height: HEIGHT,
        subpixel,
        background: [0.05, 0.1, 0.15],
        shading: Default::default(),
        members,
        raster: Raster::Auto,
    }
}

/// One particle as comparable bits: position, scalar, normal.
type Bits = ([u32; 3], u32, u32);

fn particle_bits(set: &ParticleSet, range: std::ops::Range<usize>) -> Vec<Bits> {
    range
        .map(|i| {
            let p = set.positions[i];
            ([p[0].to_bits(), p[1].to_bits(), p[2].to_bits()], set.scalars[i].to_bits(), set.normals[i])
        })
        .collect()
}

fn same_particles(a: &ParticleSet, b: &ParticleSet) -> bool {
    a.member_offsets == b.member_offsets
        && a.sigma.to_bits() == b.sigma.to_bits()
        && particle_bits(a, 0..a.len()) == particle_bits(b, 0..b.len())
}

fn image_bits(img: &Image) -> Vec<u32> {
    img.rgb.iter().map(|v| v.to_bits()).collect()
}

/// Pixels that differ from the background: the images compared are not trivially equal.
fn covered(img: &Image, background: [f32; 3]) -> usize {
    img.rgb.chunks(3).filter(|c| c != &background).count()
}

#[test]
fn sampling_is_bit_identical_for_any_thread_count() {
    for (name, mesh) in meshes() {
        for sampler in [Sampler::Poisson, Sampler::Metropolis, Sampler::Uniform] {
            // 20 members: more than one group of the Poisson sampler's members, one partial.
            let (one, stats_one) = run_sampler(&mesh, sampler, 20, 7, 1);
            assert!(one.len() > 100_000, "{name} {sampler:?}: only {} particles", one.len());
            assert_eq!(one.repetitions(), 20);
            for threads in [2, 3] {
                let (many, stats_many) = run_sampler(&mesh, sampler, 20, 7, threads);
                assert!(same_particles(&one, &many), "{name} {sampler:?}: 1 and {threads} threads sample different particles");
                assert_eq!(stats_one, stats_many, "{name} {sampler:?}, {threads} threads");
            }
            let (other, _) = run_sampler(&mesh, sampler, 20, 8, 2);
            assert!(!same_particles(&one, &other), "{name} {sampler:?}: seeds 7 and 8 sample the same particles");
            if sampler == Sampler::Poisson {
                eprintln!("{name}: {} cells, {} particles in 20 members", mesh.cell_types.len(), one.len());
            }
        }
    }
}

#[test]
fn rendering_is_bit_identical_for_any_thread_count() {
    let (set, _) = run_sampler(&hexahedra(), Sampler::Poisson, 8, 11, 0);
    let bg = options(1, None).background;
    for subpixel in [1, 2] {
        let opts = options(subpixel, None);
        let one = draw(&set.view(), &opts, 1);
        assert_eq!(one.members, 8);
        let n = covered(&one, bg);
        assert!(n > (WIDTH * HEIGHT / 4) as usize, "subpixel {subpixel}: only {n} pixels show the box");
        for threads in [2, 3] {
            let many = draw(&set.view(), &opts, threads);
            assert!(
                image_bits(&one) == image_bits(&many),
                "subpixel {subpixel}: 1 and {threads} threads render different images"
            );
        }
        // A different particle set gives a different image: the comparison can fail.
        let (other, _) = run_sampler(&hexahedra(), Sampler::Poisson, 8, 12, 0);
        assert!(image_bits(&one) != image_bits(&draw(&other.view(), &opts, 2)), "subpixel {subpixel}");
    }
}

/// A fixed pseudo-random permutation of `0..n` (Fisher-Yates with a 64-bit LCG).
fn permutation(n: usize, mut state: u64) -> Vec<usize> {
    let mut perm: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let j = ((state >> 33) % (i as u64 + 1)) as usize;
        perm.swap(i, j);
    }
    perm
}

#[test]
fn cell_order_changes_neither_the_particles_nor_the_image() {
    for ((name, mesh), sampler) in meshes().into_iter().flat_map(|m| [Sampler::Poisson, Sampler::Metropolis, Sampler::Uniform].map(|s| (m.clone(), s))) {
        let perm = permutation(mesh.cell_types.len(), 2024);
        assert!(perm.iter().enumerate().filter(|(i, &c)| *i != c).count() > mesh.cell_types.len() / 2);
        let shuffled = mesh.permuted(&perm);
        assert!(shuffled.cell_ids != mesh.cell_ids && shuffled.connectivity != mesh.connectivity);
        let name = format!("{name} {sampler:?}");
        let (a, _) = run_sampler(&mesh, sampler, 20, 21, 0);
        let (b, _) = run_sampler(&shuffled, sampler, 20, 21, 0);
        assert_eq!(a.member_offsets, b.member_offsets, "{name}: members differ in size");
        // The order of the particles inside a member is not part of the contract: compare the
        // members as multisets.
        for m in 0..20 {
            let range = a.member_offsets[m]..a.member_offsets[m + 1];
            let mut pa = particle_bits(&a, range.clone());
            let mut pb = particle_bits(&b, range);
            pa.sort_unstable();
            pb.sort_unstable();
            assert!(pa == pb, "{name}: member {m} holds different particles after reordering the cells");
        }
        let opts = options(1, None);
        let ia = draw(&a.view(), &opts, 2);
        let ib = draw(&b.view(), &opts, 2);
        assert!(image_bits(&ia) == image_bits(&ib), "{name}: reordering the cells changes the image");
    }
}

#[test]
fn members_option_draws_the_first_members() {
    let (set, _) = run_sampler(&hexahedra(), Sampler::Poisson, 8, 31, 0);
    let full = draw(&set.view(), &options(1, None), 2);
    for k in [1usize, 3, 5, 8] {
        let end = set.member_offsets[k];
        let truncated = ParticleView {
            positions: &set.positions[..end],
            scalars: &set.scalars[..end],
            normals: &set.normals[..end],
            member_offsets: &set.member_offsets[..=k],
            sigma: set.sigma,
            first_member: 0,
        };
        let lod = draw(&set.view(), &options(1, Some(k)), 2);
        let cut = draw(&truncated, &options(1, None), 2);
        assert_eq!(lod.members, k);
        assert_eq!(cut.members, k);
        assert!(image_bits(&lod) == image_bits(&cut), "members = {k}: differs from the first {k} members");
        if k < 8 {
            assert!(image_bits(&lod) != image_bits(&full), "members = {k}: equals the full ensemble");
        } else {
            assert!(image_bits(&lod) == image_bits(&full), "members = 8 of 8 differs from the full ensemble");
        }
    }
}

/// The direct and the tiled rasterisers give the same bits (and each is thread-independent).
#[test]
fn both_rasterisers_give_the_same_image() {
    for (name, mesh) in meshes() {
        let (set, _) = run_sampler(&mesh, Sampler::Poisson, 8, 31, 2);
        for members in [None, Some(5)] {
            let base = options(1, members);
            let direct = RenderOptions { raster: Raster::Direct, ..base.clone() };
            let tiled = RenderOptions { raster: Raster::Tiled, ..base.clone() };
            let a = image_bits(&draw(&set.view(), &direct, 1));
            assert_eq!(a, image_bits(&draw(&set.view(), &direct, 2)), "{name}: direct, 1 vs 2 threads");
            assert_eq!(a, image_bits(&draw(&set.view(), &tiled, 1)), "{name}: direct vs tiled");
            assert_eq!(a, image_bits(&draw(&set.view(), &tiled, 3)), "{name}: direct vs tiled, 3 threads");
            assert_eq!(a, image_bits(&draw(&set.view(), &base, 2)), "{name}: auto");
        }
    }
}

/// The cells split over 3 parts (as over processes), each part sampled alone with its global
/// ids: each member's particles over the parts are the member's particles of the whole.
#[test]
fn a_partition_of_the_cells_changes_no_member() {
    for ((name, mesh), sampler) in meshes().into_iter().flat_map(|m| [Sampler::Poisson, Sampler::Metropolis, Sampler::Uniform].map(|s| (m.clone(), s))) {
        let n = mesh.cell_types.len();
        let perm = permutation(n, 77);
        // Uneven parts of shuffled cells.
        let cuts = [0, n / 5, n / 2, n];
        let parts: Vec<OwnedMesh> = cuts.windows(2).map(|w| mesh.permuted(&perm[w[0]..w[1]])).collect();
        let name = format!("{name} {sampler:?}");
        let (whole, _) = run_sampler(&mesh, sampler, 20, 5, 0);
        let pieces: Vec<ParticleSet> = parts.iter().map(|p| run_sampler(p, sampler, 20, 5, 0).0).collect();
        assert!(pieces.iter().all(|p| p.len() > 1000), "{name}: a part holds almost no particles");
        for m in 0..20 {
            let mut joined: Vec<Bits> = pieces.iter().flat_map(|p| particle_bits(p, p.member_offsets[m]..p.member_offsets[m + 1])).collect();
            let mut expected = particle_bits(&whole, whole.member_offsets[m]..whole.member_offsets[m + 1]);
            joined.sort_unstable();
            expected.sort_unstable();
            assert!(joined == expected, "{name}: member {m} differs when the cells are split in 3 parts");
        }
    }
}
