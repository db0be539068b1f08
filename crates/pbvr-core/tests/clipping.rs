//! Clipping and the colour field in the samplers (docs/CONVENTIONS.md items 21 and 23).
//!
//! - A clipped set is the unclipped set (same seed) less its particles outside the region, in
//!   the same order, for every sampler and cell type, batched and cell by cell, member ranges.
//! - Cells wholly outside are skipped (counted in the stats); the Bernstein bound of a curved
//!   quadratic cell keeps a cell whose nodes are all outside but whose edge bulges inside.
//! - The count in a clipped constant-density box is the clipped volume times rho (4 sigma).
//! - Colour values are the colour field at the particles (a linear point field, exact at any
//!   cell type; a cell field, the cell's value), the rest of the set unchanged; the reuse
//!   top-up evaluates them and honours the clip region.

mod common;

use common::{box_hexahedra, split_to_pyramids, split_to_tetrahedra, split_to_wedges, to_quadratic_hexahedra, to_quadratic_tetrahedra, OwnedMesh};
use pbvr_core::sampling::reuse;
use pbvr_core::{sample, sample_with, CellTable, ClipRegion, DensityFunction, Field, ParticleSet, Plane, Sampler, SamplingOptions};

fn field(p: [f64; 3]) -> f64 {
    (2.5 * p[0]).sin() * p[1] + 0.4 * p[2] * p[2] - 0.3
}

fn meshes() -> Vec<(&'static str, OwnedMesh)> {
    let hexes = box_hexahedra([5, 4, 3], [2.0, 1.5, 1.2], field);
    vec![
        ("hexahedra", hexes.clone()),
        ("tetrahedra", split_to_tetrahedra(&hexes)),
        ("wedges", split_to_wedges(&hexes)),
        ("pyramids", split_to_pyramids(&hexes)),
        ("quadratic tetrahedra", to_quadratic_tetrahedra(&hexes, 0.08)),
        ("quadratic hexahedra", to_quadratic_hexahedra(&hexes, 0.08)),
    ]
}

fn density(sigma: f64) -> DensityFunction {
    let table: Vec<f32> = (0..128).map(|i| 0.05 + 0.3 * (i as f32 / 127.0)).collect();
    DensityFunction::new(&table, -1.4, 1.3, sigma, 0.05).unwrap()
}

/// An oblique plane through the box and a box clip.
fn regions() -> Vec<(&'static str, ClipRegion)> {
    let plane = ClipRegion { planes: vec![Plane::new([1.0, 0.7, 0.5], [1.0, -0.6, 0.3]).unwrap()] };
    let mut boxed = ClipRegion::default();
    boxed.add_box([0.35, 0.2, -1.0], [1.45, 1.1, 0.9]).unwrap();
    vec![("plane", plane), ("box", boxed)]
}

type Bits = ([u32; 3], u32, u32);

fn bits(set: &ParticleSet, i: usize) -> Bits {
    (set.positions[i].map(f32::to_bits), set.scalars[i].to_bits(), set.normals[i])
}

/// The signed distance of a float32 position to the region's boundary (positive: inside).
fn depth(region: &ClipRegion, p: [f32; 3]) -> f64 {
    let x = [p[0] as f64, p[1] as f64, p[2] as f64];
    region.planes.iter().map(|q| q.distance(x)).fold(f64::INFINITY, f64::min)
}

/// Rounding a position to f32 moves it by less than this (coordinates below 4).
const ROUNDING: f64 = 1e-6;

/// `clipped` is `full` less the particles outside `region`: per member a subsequence, every
/// particle dropped outside (up to the f32 rounding of its position), every one kept inside.
/// Returns the number dropped.
fn check_subset(full: &ParticleSet, clipped: &ParticleSet, region: &ClipRegion, what: &str) -> usize {
    assert_eq!(full.repetitions(), clipped.repetitions(), "{what}");
    assert_eq!(full.first_member, clipped.first_member, "{what}");
    let mut dropped = 0;
    for m in 0..full.repetitions() {
        let mut j = clipped.member_offsets[m];
        let end = clipped.member_offsets[m + 1];
        for i in full.member_offsets[m]..full.member_offsets[m + 1] {
            let d = depth(region, full.positions[i]);
            if j < end && bits(clipped, j) == bits(full, i) {
                assert!(d > -ROUNDING, "{what}: member {m} keeps particle {i} at depth {d}");
                j += 1;
            } else {
                assert!(d < ROUNDING, "{what}: member {m} drops particle {i} at depth {d}");
                dropped += 1;
            }
        }
        assert_eq!(j, end, "{what}: member {m} holds particles the unclipped set has not");
    }
    dropped
}

#[test]
fn a_clipped_set_is_the_unclipped_set_less_the_particles_outside() {
    for (name, mesh) in meshes() {
        let view = mesh.view();
        let table = CellTable::new(&view);
        let bounds = table.scalar_bounds(&view).unwrap();
        let d = density(0.04);
        for (region_name, region) in regions() {
            for sampler in [Sampler::Poisson, Sampler::Metropolis, Sampler::Uniform] {
                // 40 members: the batched poisson path; 20..37 of 40 a member range; 3 the
                // cell-by-cell path.
                for (reps, range, unbatched) in [(40u32, 0..40u32, false), (40, 20..37, false), (3, 0..3, false), (40, 0..40, true)] {
                    if sampler != Sampler::Poisson && unbatched {
                        continue;
                    }
                    let what = format!("{name}, {region_name}, {sampler:?}, {range:?} of {reps}, unbatched {unbatched}");
                    let opts = SamplingOptions { unbatched, ..SamplingOptions::new(sampler, reps, 11).with_members(range.clone()) };
                    let clipped_opts = opts.with_clip(&region).unwrap();
                    let (full, fs) = sample_with(&view, &table, &bounds, &d, &opts).unwrap();
                    let (clipped, cs) = sample_with(&view, &table, &bounds, &d, &clipped_opts).unwrap();
                    let dropped = check_subset(&full, &clipped, &region, &what);
                    assert!(dropped > 0 && !clipped.is_empty(), "{what}: {dropped} dropped of {}", full.len());
                    assert_eq!((fs.clipped_cells, fs.clipped_particles), (0, 0), "{what}");
                    assert!(cs.clipped_cells > 0 && cs.clipped_particles > 0, "{what}: {cs:?}");
                    // The particles dropped one by one, plus those of the cells skipped.
                    assert!(dropped as u64 >= cs.clipped_particles, "{what}: {dropped} < {cs:?}");
                    assert_eq!(cs.particles, clipped.len() as u64, "{what}");
                    if sampler == Sampler::Poisson && range.len() == 40 {
                        // Every cell of the box is hit with 40 members: some cells skipped whole.
                        assert!(cs.clipped_cells < table.n_cells() as u64, "{what}");
                    }
                }
            }
        }
    }
}

/// A cell wholly outside is skipped and counted; a cell across the plane keeps its particles
/// inside only.
#[test]
fn cells_wholly_outside_are_skipped_and_a_straddling_cell_is_partly_sampled() {
    // Two unit hexahedra side by side along x: [0, 1] and [1, 2]; keep x >= 1.25.
    let mesh = box_hexahedra([2, 1, 1], [2.0, 1.0, 1.0], |_| 0.5);
    let view = mesh.view();
    let d = density(0.05);
    let region = ClipRegion { planes: vec![Plane::new([1.25, 0.0, 0.0], [2.0, 0.0, 0.0]).unwrap()] };
    let opts = SamplingOptions::new(Sampler::Poisson, 16, 3);
    let (full, _) = sample(&view, &d, &opts).unwrap();
    let (clipped, stats) = sample(&view, &d, &opts.with_clip(&region).unwrap()).unwrap();
    assert_eq!(stats.clipped_cells, 1, "{stats:?}");
    let left = full.positions.iter().filter(|p| p[0] < 1.0).count();
    let straddling_outside = full.positions.iter().filter(|p| (1.0..1.25).contains(&p[0])).count();
    assert!(left > 100 && straddling_outside > 100, "{left} {straddling_outside}");
    assert_eq!(stats.clipped_particles, straddling_outside as u64);
    assert_eq!(clipped.len(), full.positions.iter().filter(|p| p[0] >= 1.25).count());
    assert!(clipped.positions.iter().all(|p| p[0] >= 1.25));
    check_subset(&full, &clipped, &region, "two cells");
}

/// A quadratic tetrahedron whose ten nodes all lie at x <= -0.01 but whose curved edge 0-1
/// bulges to x > 0 (the interpolant leaves the nodal range): the Bernstein coefficients of the
/// distance keep it for the plane x = -0.009 (a nodal range would skip it and lose the
/// particles beyond), and skip it for x = 0.2, above every coefficient.
#[test]
fn a_curved_cell_is_bounded_by_its_bernstein_coefficients() {
    let corners = [[-0.3, 0.0, 0.0], [-0.05, 1.0, 0.0], [-0.3, 0.0, 1.0], [-1.0, 0.0, 0.0]];
    let edges = [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)];
    let mut points: Vec<[f64; 3]> = corners.to_vec();
    for (a, b) in edges {
        let (p, q): ([f64; 3], [f64; 3]) = (corners[a], corners[b]);
        points.push([(p[0] + q[0]) / 2.0, (p[1] + q[1]) / 2.0, (p[2] + q[2]) / 2.0]);
    }
    // Edge 0-1: x from -0.3 to -0.05 through -0.01 at its middle: x(t) peaks near 0.008 at
    // t = 0.6 (Bernstein coefficient 2 (-0.01) - (-0.3 - 0.05) / 2 = 0.155).
    points[4][0] = -0.01;
    // The plane just above every node: x = -0.009.
    assert!(points.iter().all(|p| p[0] <= -0.01));
    let mut mesh = OwnedMesh::from_cells(points, vec![(24, (0..10).collect())], vec![0.5; 10]);
    let d = density(0.005);
    let opts = SamplingOptions::new(Sampler::Poisson, 16, 5);
    let (full, fs) = sample(&mesh.view(), &d, &opts).unwrap();
    if fs.inverted > 0 {
        // Orient the tetrahedron positively (corners 2 and 3 swapped, with their edges).
        mesh = OwnedMesh::from_cells(mesh.points.clone(), vec![(24, vec![0, 1, 3, 2, 4, 8, 7, 6, 5, 9])], vec![0.5; 10]);
    }
    let (full, fs) = if fs.inverted > 0 { sample(&mesh.view(), &d, &opts).unwrap() } else { (full, fs) };
    assert_eq!((fs.inverted, fs.degenerate), (0, 0), "the test cell must be valid");
    let inside = full.positions.iter().filter(|p| p[0] as f64 >= -0.009).count();
    assert!(inside > 10, "{inside} particles of {} at x >= -0.009", full.len());
    let at_zero = ClipRegion { planes: vec![Plane::new([-0.009, 0.0, 0.0], [1.0, 0.0, 0.0]).unwrap()] };
    let (clipped, cs) = sample(&mesh.view(), &d, &opts.with_clip(&at_zero).unwrap()).unwrap();
    assert_eq!(cs.clipped_cells, 0);
    assert_eq!(clipped.len(), inside);
    check_subset(&full, &clipped, &at_zero, "curved cell");
    let beyond = ClipRegion { planes: vec![Plane::new([0.2, 0.0, 0.0], [1.0, 0.0, 0.0]).unwrap()] };
    let (none, ns) = sample(&mesh.view(), &d, &opts.with_clip(&beyond).unwrap()).unwrap();
    assert_eq!((ns.clipped_cells, none.len()), (1, 0));
}

/// Constant density in the box [0, 2]^3 of every cell type, clipped to the corner simplex
/// x + y + z <= 1.5 (volume 1.5^3 / 6) or to a box: the count over all members is Poisson of
/// mean `L V rho`, within 4 standard deviations.
#[test]
fn the_count_in_a_clipped_box_is_the_clipped_volume_times_rho() {
    let hexes = box_hexahedra([4, 4, 4], [2.0, 2.0, 2.0], |_| 0.5);
    let d = DensityFunction::new(&[0.2; 16], 0.0, 1.0, 0.02, 0.05).unwrap();
    let rho = d.rho(0.5);
    let corner = ClipRegion { planes: vec![Plane::new([0.5, 0.5, 0.5], [-1.0, -1.0, -1.0]).unwrap()] };
    let mut boxed = ClipRegion::default();
    boxed.add_box([0.3, 0.25, -1.0], [1.7, 1.15, 1.1]).unwrap();
    let cases = [("corner", corner, 1.5f64.powi(3) / 6.0), ("box", boxed, 1.4 * 0.9 * 1.1)];
    let members = 16u32;
    for (name, mesh) in [
        ("hexahedra", hexes.clone()),
        ("tetrahedra", split_to_tetrahedra(&hexes)),
        ("wedges", split_to_wedges(&hexes)),
        ("pyramids", split_to_pyramids(&hexes)),
        ("quadratic tetrahedra", to_quadratic_tetrahedra(&hexes, 0.0)),
        ("quadratic hexahedra", to_quadratic_hexahedra(&hexes, 0.0)),
    ] {
        for (region_name, region, volume) in &cases {
            let opts = SamplingOptions::new(Sampler::Poisson, members, 21).with_clip(region).unwrap();
            let (set, _) = sample(&mesh.view(), &d, &opts).unwrap();
            let expected = members as f64 * volume * rho;
            let z = (set.len() as f64 - expected) / expected.sqrt();
            assert!(expected > 2000.0, "{expected}");
            assert!(z.abs() < 4.0, "{name}, {region_name}: {} particles, expected {expected:.1} (z = {z:.2})", set.len());
        }
    }
}

/// A linear colour field `x + 2y` is reproduced exactly by every cell type's shape functions:
/// each particle's colour value is `x + 2y` at its float32 position (within 1e-5 relative);
/// positions, scalars and normals are those of a pass without the colour field.
#[test]
fn colour_values_are_the_colour_field_at_the_particles() {
    for (name, mesh) in meshes() {
        let colour: Vec<f64> = mesh.points.iter().map(|p| p[0] + 2.0 * p[1]).collect();
        let plain = mesh.view();
        let coloured = plain.with_colour(Field::Point(&colour)).unwrap();
        for sampler in [Sampler::Poisson, Sampler::Metropolis, Sampler::Uniform] {
            for reps in [3u32, 40] {
                let opts = SamplingOptions::new(sampler, reps, 4);
                let (a, _) = sample(&plain, &density(0.03), &opts).unwrap();
                let (b, _) = sample(&coloured, &density(0.03), &opts).unwrap();
                assert!(a.colours.is_none(), "{name}");
                let c = b.colours.as_ref().expect("colour values");
                assert_eq!(c.len(), b.len());
                assert!(b.len() > 100, "{name}: {}", b.len());
                assert_eq!(a.member_offsets, b.member_offsets, "{name}");
                assert!((0..a.len()).all(|i| bits(&a, i) == bits(&b, i)), "{name}, {sampler:?}: the colour field changed the particles");
                for (i, p) in b.positions.iter().enumerate() {
                    let want = p[0] as f64 + 2.0 * p[1] as f64;
                    assert!((c[i] as f64 - want).abs() <= 1e-5 * want.abs().max(1.0), "{name}, {sampler:?}: {} against {want}", c[i]);
                }
            }
        }
    }
}

/// A cell colour field gives each particle its cell's value: here the x index of the cell's
/// column (`floor(x / h) + 0.5`, from the cell's centroid), which the particle's own
/// position must agree with.
#[test]
fn a_cell_colour_field_gives_the_cells_value() {
    let hexes = box_hexahedra([5, 2, 2], [2.5, 1.0, 1.0], field);
    for (name, mesh) in [("hexahedra", hexes.clone()), ("tetrahedra", split_to_tetrahedra(&hexes))] {
        let values: Vec<f64> = (0..mesh.cell_types.len())
            .map(|c| {
                let (a, b) = (mesh.offsets[c] as usize, mesh.offsets[c + 1] as usize);
                let x = mesh.connectivity[a..b].iter().map(|&i| mesh.points[i as usize][0]).sum::<f64>() / (b - a) as f64;
                // Column width 0.5; the centroid of a tetrahedron of the split lies inside its hexahedron's column.
                (x / 0.5).floor() + 0.5
            })
            .collect();
        let view = mesh.view().with_colour(Field::Cell(&values)).unwrap();
        for sampler in [Sampler::Poisson, Sampler::Metropolis, Sampler::Uniform] {
            let (set, _) = sample(&view, &density(0.03), &SamplingOptions::new(sampler, 8, 2)).unwrap();
            let c = set.colours.as_ref().unwrap();
            assert!(set.len() > 100);
            for (i, p) in set.positions.iter().enumerate() {
                let column = p[0] as f64 / 0.5;
                assert!(c[i].fract() == 0.5 && (c[i] as f64 - column).abs() <= 0.5 + ROUNDING, "{name}, {sampler:?}: {} at x = {}", c[i], p[0]);
            }
        }
    }
}

/// An edit of a clipped, coloured set: the thinned particles keep their colour values, the
/// top-up's new particles are inside the region and carry the colour field at their position.
#[test]
fn reuse_keeps_the_clip_and_the_colours() {
    let mesh = split_to_tetrahedra(&box_hexahedra([5, 4, 3], [2.0, 1.5, 1.2], field));
    let colour: Vec<f64> = mesh.points.iter().map(|p| p[0] + 2.0 * p[1]).collect();
    let view = mesh.view().with_colour(Field::Point(&colour)).unwrap();
    let table = CellTable::new(&view);
    let bounds = table.scalar_bounds(&view).unwrap();
    let region = &regions()[0].1;
    let opts = SamplingOptions::new(Sampler::Poisson, 16, 8).with_clip(region).unwrap();
    let table_of = |f: &dyn Fn(f64) -> f64| -> Vec<f32> { (0..128).map(|i| f(i as f64 / 127.0) as f32).collect() };
    let old = DensityFunction::new(&table_of(&|t| 0.05 + 0.3 * t), -1.4, 1.3, 0.02, 0.05).unwrap();
    let new = DensityFunction::new(&table_of(&|t| if t < 0.5 { 0.02 } else { 0.6 }), -1.4, 1.3, 0.02, 0.05).unwrap();
    let (set, _) = sample_with(&view, &table, &bounds, &old, &opts).unwrap();
    let (edited, stats) = reuse::reuse_coloured(&view, &table, &bounds, &set.view(), set.colours.as_deref(), &old, &new, &opts, 99).unwrap();
    assert!(stats.kept > 100 && stats.dropped > 100 && stats.added > 100, "{stats:?}");
    let c = edited.colours.as_ref().unwrap();
    for (i, p) in edited.positions.iter().enumerate() {
        assert!(depth(region, *p) > -ROUNDING, "particle {i} outside");
        let want = p[0] as f64 + 2.0 * p[1] as f64;
        assert!((c[i] as f64 - want).abs() <= 1e-5 * want.abs().max(1.0), "{} against {want}", c[i]);
    }
    // Without the colour field on the view, a coloured set is refused (its top-up would have none).
    assert!(reuse::reuse_coloured(&mesh.view(), &table, &bounds, &set.view(), set.colours.as_deref(), &old, &new, &opts, 99).is_err());
}
