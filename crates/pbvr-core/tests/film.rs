//! The streaming engine: member ranges of the samplers, the renderer fed batch by batch, and
//! films merged across disjoint members, each against the one-shot path, bit for bit; the
//! film's noise estimate against the deviation measured over seeds.

mod common;

use common::{box_hexahedra, split_to_tetrahedra, OwnedMesh};
use pbvr_core::particles::{ParticleSet, ParticleView};
use pbvr_core::render::{ColourMap, Image};
use pbvr_core::{render, sample, with_threads, Camera, DensityFunction, Raster, RenderOptions, Renderer, Sampler, SamplingOptions, Shading};

const HI: [f64; 3] = [2.0, 1.5, 1.2];
const WIDTH: u32 = 100;
const HEIGHT: u32 = 80;
const BACKGROUND: [f32; 3] = [0.05, 0.1, 0.15];

fn field(p: [f64; 3]) -> f64 {
    (3.0 * p[0]).sin() * (2.5 * p[1]).cos() + 0.4 * p[2]
}

fn hexahedra() -> OwnedMesh {
    box_hexahedra([12, 9, 7], HI, field)
}

fn camera() -> Camera {
    let mut cam = Camera::framing([0.0; 3], HI, false);
    cam.azimuth(35.0);
    cam.elevation(25.0);
    cam
}

fn density(scale: f32) -> DensityFunction {
    let opacity: Vec<f32> = (0..64).map(|i| scale * (0.02 + 0.2 * (i as f32 / 63.0).powi(2))).collect();
    let sigma = camera().pixel_width_at([1.0, 0.75, 0.6], HEIGHT);
    DensityFunction::new(&opacity, -1.0, 1.5, sigma, 0.05).unwrap()
}

const COLOURS: [[f32; 3]; 3] = [[0.1, 0.2, 0.9], [0.9, 0.9, 0.1], [0.9, 0.1, 0.1]];

fn colours() -> ColourMap<'static> {
    ColourMap { table: &COLOURS, smin: -1.0, smax: 1.5 }
}

fn run(mesh: &OwnedMesh, opts: SamplingOptions) -> ParticleSet {
    with_threads(2, || sample(&mesh.view(), &density(1.0), &opts)).unwrap().unwrap().0
}

type Bits = ([u32; 3], u32, u32);

fn bits(set: &ParticleSet, range: std::ops::Range<usize>) -> Vec<Bits> {
    range.map(|i| (set.positions[i].map(f32::to_bits), set.scalars[i].to_bits(), set.normals[i])).collect()
}

fn image_bits(img: &Image) -> Vec<u32> {
    img.rgb.iter().map(|v| v.to_bits()).collect()
}

fn renderer(track_noise: bool) -> Renderer {
    Renderer::new(2, &camera(), (WIDTH, HEIGHT, 1), &colours(), Shading::default(), track_noise).unwrap()
}

/// Members `a..b` sampled alone are that slice of the full 144-member set, array for array
/// (the same particles in the same order), for ranges aligned to the Poisson sampler's groups
/// of 16 and not, and for every sampler.
#[test]
fn member_ranges_are_slices_of_the_full_ensemble() {
    let hex = hexahedra();
    let tet = split_to_tetrahedra(&hex);
    for (name, mesh) in [("hexahedra", &hex), ("tetrahedra", &tet)] {
        for sampler in [Sampler::Poisson, Sampler::Metropolis, Sampler::Uniform] {
            let reps = 144;
            let full = run(mesh, SamplingOptions::new(sampler, reps, 3));
            assert!(full.len() > 20_000, "{name} {sampler:?}: {} particles", full.len());
            for (a, b) in [(16u32, 48u32), (0, 1), (5, 23), (17, 18), (31, 33), (140, 144), (0, 144)] {
                let part = run(mesh, SamplingOptions::new(sampler, reps, 3).with_members(a..b));
                assert_eq!(part.first_member, a as usize);
                assert_eq!(part.repetitions(), (b - a) as usize, "{name} {sampler:?} {a}..{b}");
                let base = full.member_offsets[a as usize];
                let expected_offsets: Vec<usize> = full.member_offsets[a as usize..=b as usize].iter().map(|o| o - base).collect();
                assert_eq!(part.member_offsets, expected_offsets, "{name} {sampler:?} {a}..{b}: member sizes");
                let slice = full.member_offsets[a as usize]..full.member_offsets[b as usize];
                assert!(bits(&part, 0..part.len()) == bits(&full, slice), "{name} {sampler:?} {a}..{b}: other particles");
            }
        }
    }
    // A range outside the ensemble is refused.
    let opts = SamplingOptions::new(Sampler::Poisson, 8, 0).with_members(4..9);
    assert!(sample(&hex.view(), &density(1.0), &opts).is_err());
    let opts = SamplingOptions::new(Sampler::Poisson, 8, 0).with_members(4..4);
    assert!(sample(&hex.view(), &density(1.0), &opts).is_err());
}

/// A renderer fed the members in three batches (and from three separately sampled member
/// ranges) gives the same bits as one `render` of them all; films holding members 0..64
/// and 64..144, merged in either order, too.
#[test]
fn batches_and_merged_films_give_the_one_shot_image() {
    let mesh = hexahedra();
    let reps = 144;
    let full = run(&mesh, SamplingOptions::new(Sampler::Poisson, reps, 9));
    let opts = RenderOptions { width: WIDTH, height: HEIGHT, background: BACKGROUND, ..Default::default() };
    let one_shot = with_threads(2, || render(&full.view(), &colours(), &camera(), &opts)).unwrap().unwrap();
    assert_eq!(one_shot.members, 144);
    let expected = image_bits(&one_shot);
    for raster in [Raster::Tiled, Raster::Direct] {
        let mut r = renderer(false);
        r.raster = raster;
        for batch in [0..1, 1..50, 50..144] {
            r.add(&full.view(), batch).unwrap();
        }
        assert_eq!(r.members(), 144);
        assert!(image_bits(&r.image(BACKGROUND)) == expected, "{raster:?}: three batches differ from one render");
        // The same members again are refused, and the image is unchanged.
        assert!(r.add(&full.view(), 10..12).is_err());
        assert!(image_bits(&r.image(BACKGROUND)) == expected);
    }
    // Member ranges sampled apart, drawn into one renderer.
    let mut r = renderer(false);
    for (a, b) in [(0u32, 7u32), (7, 100), (100, 144)] {
        let part = run(&mesh, SamplingOptions::new(Sampler::Poisson, reps, 9).with_members(a..b));
        r.add(&part.view(), 0..part.repetitions()).unwrap();
    }
    assert!(image_bits(&r.image(BACKGROUND)) == expected, "sampled member ranges differ from the full set");
    // Films of disjoint members merge exactly, in any order.
    let (mut low, mut high) = (renderer(false), renderer(false));
    low.add(&full.view(), 0..64).unwrap();
    high.add(&full.view(), 64..144).unwrap();
    let partial = image_bits(&low.image(BACKGROUND));
    assert!(partial != expected, "64 members give the 144-member image: the comparison cannot fail");
    let mut a = renderer(false);
    a.merge(low.film()).unwrap();
    a.merge(high.film()).unwrap();
    let mut b = renderer(false);
    b.merge(high.film()).unwrap();
    b.merge(low.film()).unwrap();
    assert!(image_bits(&a.image(BACKGROUND)) == expected, "merged films differ from one render");
    assert!(image_bits(&b.image(BACKGROUND)) == expected, "merge order changes the image");
    // Overlapping members, another view or another size are refused.
    assert!(a.merge(low.film()).is_err(), "a film merged twice");
    let mut moved = renderer(false);
    let mut cam = camera();
    cam.azimuth(10.0);
    moved.set_camera(&cam).unwrap();
    moved.add(&full.view(), 0..4).unwrap();
    let mut c = renderer(false);
    c.add(&full.view(), 10..20).unwrap();
    assert!(c.merge(moved.film()).is_err(), "films of two cameras merged");
    let small = Renderer::new(2, &camera(), (WIDTH / 2, HEIGHT, 1), &colours(), Shading::default(), false).unwrap();
    assert!(c.merge(small.film()).is_err(), "films of two sizes merged");
}

/// A new camera, colour map or shading drops the members; the same ones do not; the
/// background is applied when the film is read.
#[test]
fn view_changes_drop_the_accumulation() {
    let mesh = hexahedra();
    let set = run(&mesh, SamplingOptions::new(Sampler::Poisson, 8, 1));
    let mut r = renderer(false);
    r.add(&set.view(), 0..8).unwrap();
    let before = image_bits(&r.image(BACKGROUND));
    r.set_camera(&camera()).unwrap();
    r.set_colours(&colours()).unwrap();
    r.set_shading(Shading::default());
    assert_eq!(r.members(), 8, "an unchanged view dropped the members");
    assert!(image_bits(&r.image(BACKGROUND)) == before);
    assert!(image_bits(&r.image([0.0; 3])) != before, "the background is not applied at read time");
    r.set_shading(Shading::off());
    assert_eq!(r.members(), 0);
    assert!(r.image(BACKGROUND).rgb.chunks(3).all(|c| c == BACKGROUND), "an empty film shows the background");
    r.set_shading(Shading::default());
    r.add(&set.view(), 0..8).unwrap();
    assert!(image_bits(&r.image(BACKGROUND)) == before, "the renderer does not redraw the same image");
    let mut cam = camera();
    cam.elevation(5.0);
    r.set_camera(&cam).unwrap();
    assert_eq!(r.members(), 0);
    r.add(&set.view(), 0..8).unwrap();
    r.set_colours(&ColourMap { table: &COLOURS, smin: -1.0, smax: 2.0 }).unwrap();
    assert_eq!(r.members(), 0);
    r.add(&set.view(), 0..8).unwrap();
    r.set_size(WIDTH, HEIGHT + 1, 1).unwrap();
    assert_eq!(r.members(), 0);
}

/// The squared sums of both rasterisers agree (the estimate has the same bits), and the
/// estimate follows sqrt(a (1 - a) / L): on the same members it scales as 1 / sqrt(L).
#[test]
fn noise_estimate_is_rasteriser_independent_and_falls_as_one_over_root_l() {
    let mesh = hexahedra();
    let set = run(&mesh, SamplingOptions::new(Sampler::Poisson, 64, 4));
    let mut estimates = vec![];
    for raster in [Raster::Tiled, Raster::Direct] {
        let mut r = renderer(true);
        r.raster = raster;
        r.add(&set.view(), 0..1).unwrap();
        assert_eq!(r.noise_estimate(BACKGROUND), None, "one member has no variance estimate");
        r.add(&set.view(), 1..16).unwrap();
        let e16 = r.noise_estimate(BACKGROUND).unwrap();
        r.add(&set.view(), 16..64).unwrap();
        let e64 = r.noise_estimate(BACKGROUND).unwrap();
        // s^2 is about the same at 16 and 64 members: the error halves (loosely: s^2 is
        // itself an estimate).
        assert!((e16 / e64 - 2.0).abs() < 0.2, "{raster:?}: {e16} at 16 members, {e64} at 64");
        estimates.push((e16.to_bits(), e64.to_bits()));
    }
    assert_eq!(estimates[0], estimates[1], "tiled and direct squared sums differ");
    // Without noise tracking there is no estimate.
    let mut r = renderer(false);
    r.add(&set.view(), 0..64).unwrap();
    assert_eq!(r.noise_estimate(BACKGROUND), None);
    // Noise tracking needs sub-pixel level 1.
    assert!(Renderer::new(2, &camera(), (WIDTH, HEIGHT, 2), &colours(), Shading::default(), true).is_err());
}

/// The estimate from one run's members against the deviation measured over 20 seeds: the
/// root mean square over covered pixels of the per-pixel standard deviation of the 20
/// images, within 15%.
#[test]
fn noise_estimate_matches_the_deviation_over_seeds() {
    let mesh = hexahedra();
    let reps = 16;
    let seeds = 20;
    let mut images: Vec<Vec<f32>> = vec![];
    let mut estimates = vec![];
    let mut covered = vec![false; (WIDTH * HEIGHT) as usize];
    for seed in 0..seeds {
        let set = with_threads(2, || sample(&mesh.view(), &density(0.5), &SamplingOptions::new(Sampler::Poisson, reps, 100 + seed)))
            .unwrap()
            .unwrap()
            .0;
        let mut r = renderer(true);
        r.add(&set.view(), 0..reps as usize).unwrap();
        estimates.push(r.noise_estimate(BACKGROUND).unwrap());
        let img = r.image(BACKGROUND);
        for (i, px) in img.rgb.chunks(3).enumerate() {
            covered[i] |= px != BACKGROUND;
        }
        images.push(img.rgb);
    }
    let n = covered.iter().filter(|&&c| c).count();
    assert!(n > (WIDTH * HEIGHT / 4) as usize, "only {n} pixels covered");
    // Per pixel and channel, the unbiased variance over the seeds; averaged over channels
    // and covered pixels.
    let mut sum = 0.0;
    for (i, _) in covered.iter().enumerate().filter(|(_, &c)| c) {
        for k in 0..3 {
            let v: Vec<f64> = images.iter().map(|img| img[3 * i + k] as f64).collect();
            let mean = v.iter().sum::<f64>() / seeds as f64;
            sum += v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (seeds as f64 - 1.0) / 3.0;
        }
    }
    let measured = (sum / n as f64).sqrt();
    let mean_estimate = estimates.iter().sum::<f64>() / seeds as f64;
    let ratio = mean_estimate / measured;
    eprintln!("noise: estimate {mean_estimate:.5} (one run: {:.5}), measured over {seeds} seeds {measured:.5}, ratio {ratio:.3}", estimates[0]);
    assert!((ratio - 1.0).abs() < 0.15, "estimate {mean_estimate} vs measured {measured}");
    assert!((estimates[0] / measured - 1.0).abs() < 0.15, "a single run's estimate {} vs measured {measured}", estimates[0]);
}

/// Particles of another size than those drawn before, and members outside the set, are
/// refused.
#[test]
fn bad_additions_are_refused() {
    let mesh = hexahedra();
    let set = run(&mesh, SamplingOptions::new(Sampler::Poisson, 4, 1));
    let mut r = renderer(false);
    assert!(r.add(&set.view(), 2..5).is_err());
    r.add(&set.view(), 0..2).unwrap();
    let other = ParticleView { sigma: set.sigma * 2.0, ..set.view() };
    assert!(r.add(&other, 2..4).is_err(), "particles of two sizes in one film");
    let shifted = ParticleView { first_member: 4, ..set.view() };
    r.add(&shifted, 0..4).unwrap();
    assert_eq!(r.members(), 6);
    assert_eq!(r.film().member_ranges(), vec![0..2, 4..8]);
}

/// The poisson sampler's batched path (cells' random blocks in shared SIMD lanes) gives the
/// particles of the cell-by-cell path, for member ranges, every cell type, and cells dense
/// enough to leave the batch (more than 256 candidates per group; more than a quarter of the
/// lanes in all).
#[test]
fn batched_and_cell_by_cell_sampling_give_the_same_particles() {
    let hex = hexahedra();
    let coarse = box_hexahedra([3, 3, 2], HI, field);
    let cases = [
        ("hexahedra", hex.clone(), density(1.0)),
        ("tetrahedra", split_to_tetrahedra(&hex), density(1.0)),
        ("mixed", common::mixed_box([5, 4, 3], HI, 0.1, field), density(1.0)),
        // 18 cells of volume 0.2 at rho = 1/sigma^3: 400 candidates per group (one stream
        // per group), and 205 per group but 1,800 in all (alone for its many groups).
        ("dense groups", coarse.clone(), DensityFunction::new(&[0.3f32; 8], -1.0, 1.5, 0.2, 0.05).unwrap()),
        ("dense cells", coarse, DensityFunction::new(&[0.3f32; 8], -1.0, 1.5, 0.25, 0.05).unwrap()),
    ];
    for (name, mesh, d) in &cases {
        for (reps, range) in [(144u32, 0..144u32), (144, 17..18), (144, 3..40), (20, 16..20), (7, 0..7)] {
            let batched = SamplingOptions::new(Sampler::Poisson, reps, 11).with_members(range.clone());
            let unbatched = SamplingOptions { unbatched: true, ..batched };
            let (a, sa) = with_threads(2, || sample(&mesh.view(), d, &batched)).unwrap().unwrap();
            let (b, sb) = with_threads(2, || sample(&mesh.view(), d, &unbatched)).unwrap().unwrap();
            assert!(!a.is_empty(), "{name}: no particles");
            assert_eq!(a.member_offsets, b.member_offsets, "{name} {reps} {range:?}");
            assert!(bits(&a, 0..a.len()) == bits(&b, 0..b.len()), "{name} {reps} {range:?}");
            assert_eq!(sa, sb, "{name} {reps} {range:?}: stats");
            if reps == 144 && range == (0..144) {
                // The dense cases leave the batch as described (candidates per cell and group).
                let per_group = sa.candidates as f64 / (sa.cells * 9) as f64;
                match *name {
                    "dense groups" => assert!(per_group > 300.0, "{per_group}"),
                    "dense cells" => assert!(per_group < 240.0 && per_group * 9.0 > 1300.0, "{per_group}"),
                    "hexahedra" | "tetrahedra" => assert!(per_group < 256.0, "{name}: {per_group}"),
                    _ => {}
                }
            }
        }
    }
}

/// Members `members` of `set`, their particles cut into `parts` parts: part `j` holds, for
/// every member, the particles `i` of that member with `hash(i) % parts == j` (so parts mix
/// particles from all over the member, as cell chunks of a mesh do).
fn cut(set: &ParticleSet, members: std::ops::Range<usize>, parts: usize) -> Vec<ParticleSet> {
    (0..parts)
        .map(|j| {
            let mut out = ParticleSet {
                positions: vec![],
                scalars: vec![],
                normals: vec![],
                colours: None,
                member_offsets: vec![0],
                sigma: set.sigma,
                first_member: set.first_member + members.start,
            };
            for m in members.clone() {
                for i in set.member_offsets[m]..set.member_offsets[m + 1] {
                    let h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40;
                    if h as usize % parts == j {
                        out.positions.push(set.positions[i]);
                        out.scalars.push(set.scalars[i]);
                        out.normals.push(set.normals[i]);
                    }
                }
                out.member_offsets.push(out.positions.len());
            }
            out
        })
        .collect()
}

/// Streaming rendering: members drawn part by part into their open Z-buffers give the film of
/// drawing them whole, bit for bit (sums, squared sums, image), for any cut and part order;
/// open members the film holds, sub-pixel levels above 1 and parts outside the group are
/// refused.
#[test]
fn streamed_groups_give_the_bits_of_whole_members() {
    let tet = split_to_tetrahedra(&hexahedra());
    let set = run(&tet, SamplingOptions::new(Sampler::Poisson, 24, 9));
    let mut whole = renderer(true);
    whole.add(&set.view(), 0..24).unwrap();
    for (groups, parts) in [(vec![0..24], 1), (vec![0..10, 10..24], 5), (vec![0..1, 1..7, 7..24], 17)] {
        let mut streamed = renderer(true);
        for g in &groups {
            streamed.begin_stream(g.start as u64..g.end as u64).unwrap();
            assert_eq!(streamed.stream_bytes(), g.len() * (WIDTH * HEIGHT) as usize * 12);
            let mut pieces = cut(&set, g.clone(), parts);
            pieces.reverse();
            for p in &pieces {
                streamed.stream_add(&p.view()).unwrap();
            }
            streamed.end_stream().unwrap();
        }
        assert_eq!(streamed.members(), 24);
        let (a, b) = (whole.film().raw(), streamed.film().raw());
        assert!(a.0 == b.0, "{groups:?} in {parts} parts: sums differ");
        assert!(a.1 == b.1, "{groups:?} in {parts} parts: squared sums differ");
        assert_eq!(image_bits(&whole.image(BACKGROUND)), image_bits(&streamed.image(BACKGROUND)));
        assert_eq!(whole.noise_estimate(BACKGROUND).map(f64::to_bits), streamed.noise_estimate(BACKGROUND).map(f64::to_bits));
    }
    // Refusals.
    let mut r = renderer(false);
    r.add(&set.view(), 0..4).unwrap();
    assert!(r.begin_stream(2..6).is_err(), "members the film holds");
    r.begin_stream(4..8).unwrap();
    let outside = cut(&set, 6..10, 1);
    assert!(r.stream_add(&outside[0].view()).is_err(), "members outside the group");
    assert!(r.end_stream().is_ok() && r.end_stream().is_err(), "no group open");
    let mut fine = Renderer::new(2, &camera(), (WIDTH, HEIGHT, 2), &colours(), Shading::default(), false).unwrap();
    assert!(fine.begin_stream(0..2).is_err(), "sub-pixel level 2");
}

/// The open group's keys of two renderers, each given half the parts, composited entry by
/// entry by the rasterisers' rule (the smaller (depth, code)) and set into a renderer that
/// drew nothing itself (it takes the particle size with them): the film of all the parts at
/// once, bit for bit (as a distributed run's ranks reduce them). Keys of another size of
/// group or of particles are refused.
#[test]
fn stream_keys_composited_elsewhere_give_the_whole_film() {
    let tet = split_to_tetrahedra(&hexahedra());
    let set = run(&tet, SamplingOptions::new(Sampler::Poisson, 8, 5));
    let mut whole = renderer(true);
    whole.add(&set.view(), 0..8).unwrap();
    let pieces = cut(&set, 0..8, 2);
    let mut halves: Vec<Renderer> = (0..2).map(|_| renderer(true)).collect();
    for (r, p) in halves.iter_mut().zip(&pieces) {
        r.begin_stream(0..8).unwrap();
        r.stream_add(&p.view()).unwrap();
    }
    let (d0, c0) = halves[0].stream_keys().unwrap();
    let (d1, c1) = halves[1].stream_keys().unwrap();
    let (mut depth, mut code) = (d0.to_vec(), c0.to_vec());
    for i in 0..depth.len() {
        if (d1[i], c1[i]) < (depth[i], code[i]) {
            (depth[i], code[i]) = (d1[i], c1[i]);
        }
    }
    let mut closer = renderer(true);
    closer.begin_stream(0..8).unwrap();
    assert!(closer.set_stream_keys(&depth[1..], &code[1..], set.sigma).is_err(), "keys of another group size");
    assert!(closer.set_stream_keys(&depth, &code, -1.0).is_err(), "no particle size");
    closer.set_stream_keys(&depth, &code, set.sigma).unwrap();
    closer.end_stream().unwrap();
    let (a, b) = (whole.film().raw(), closer.film().raw());
    assert!(a.0 == b.0 && a.1 == b.1, "composited keys: sums differ");
    assert_eq!(image_bits(&whole.image(BACKGROUND)), image_bits(&closer.image(BACKGROUND)));
    // One half alone is not the whole (the test can fail).
    halves[0].end_stream().unwrap();
    assert!(halves[0].film().raw().0 != a.0);
    let mut other = renderer(true);
    other.begin_stream(0..8).unwrap();
    other.stream_add(&pieces[0].view()).unwrap();
    assert!(other.set_stream_keys(&depth, &code, 2.0 * set.sigma).is_err(), "another particle size");
}
