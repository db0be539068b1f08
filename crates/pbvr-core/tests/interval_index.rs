//! The interval index changes no particle: a pass over the cells it selects gives the bits of
//! a pass over every cell, for every sampler, cell type, thread count and member range, point
//! and cell fields, with degenerate and inverted cells about (docs/CONVENTIONS.md item 18).

mod common;

use common::{mixed_box, OwnedMesh};
use pbvr_core::{sample_with, with_threads, CellTable, DensityFunction, ParticleSet, Sampler, SamplingOptions};

fn field(p: [f64; 3]) -> f64 {
    (2.5 * p[0]).sin() * p[1] + 0.4 * p[2] * p[2] - 0.3
}

/// Every cell type, edge nodes slid (curved quadratic cells), and three invalid cells: a
/// degenerate one (a repeated node) and two inverted (two nodes swapped).
fn mesh() -> OwnedMesh {
    let mut m = mixed_box([9, 6, 5], [2.0, 1.5, 1.2], 0.08, field);
    let tet = (0..m.cell_types.len()).filter(|&c| m.cell_types[c] == 10).take(3).collect::<Vec<_>>();
    let (a, b, c) = (m.offsets[tet[0]] as usize, m.offsets[tet[1]] as usize, m.offsets[tet[2]] as usize);
    m.connectivity[a + 1] = m.connectivity[a];
    m.connectivity.swap(b, b + 1);
    m.connectivity.swap(c + 2, c + 3);
    m
}

/// Densities: over the whole range, on a narrow band, on a band below most values, and zero.
fn densities(sigma: f64) -> Vec<(&'static str, DensityFunction)> {
    let table = |f: &dyn Fn(f64) -> f64| -> Vec<f32> { (0..200).map(|i| f(i as f64 / 199.0) as f32).collect() };
    vec![
        ("full", DensityFunction::new(&table(&|t| 0.02 + 0.2 * t), -1.4, 1.3, sigma, 0.05).unwrap()),
        ("narrow", DensityFunction::new(&table(&|t| if (0.55..0.6).contains(&t) { 0.3 } else { 0.0 }), -1.4, 1.3, sigma, 0.05).unwrap()),
        ("low", DensityFunction::new(&table(&|t| if t < 0.08 { 0.4 } else { 0.0 }), -1.4, 1.3, sigma, 0.05).unwrap()),
        ("zero", DensityFunction::new(&[0.0; 4], -1.4, 1.3, sigma, 0.05).unwrap()),
    ]
}

type Bits = Vec<([u32; 3], u32, u32)>;

fn bits(set: &ParticleSet) -> Bits {
    (0..set.len()).map(|i| (set.positions[i].map(f32::to_bits), set.scalars[i].to_bits(), set.normals[i])).collect()
}

#[test]
fn the_index_changes_no_particle() {
    let point = mesh();
    let cells = OwnedMesh { scalars: (0..point.cell_types.len()).map(|c| ((c * 37) % 101) as f64 / 50.0 - 1.0).collect(), cell_field: true, ..point.clone() };
    let mut particles = 0;
    for (kind, m) in [("point field", &point), ("cell field", &cells)] {
        let view = m.view();
        let table = CellTable::new(&view);
        let bounds = table.scalar_bounds(&view).unwrap();
        for (name, density) in densities(0.04) {
            for sampler in [Sampler::Poisson, Sampler::Metropolis, Sampler::Uniform] {
                for (reps, range) in [(20u32, 0..20u32), (144, 0..144), (144, 20..37), (3, 1..3)] {
                    if sampler != Sampler::Poisson && reps == 144 {
                        continue;
                    }
                    let indexed = SamplingOptions::new(sampler, reps, 5).with_members(range.clone());
                    let unindexed = SamplingOptions { unindexed: true, ..indexed };
                    let (a, sa) = with_threads(1, || sample_with(&view, &table, &bounds, &density, &indexed)).unwrap().unwrap();
                    let (b, sb) = with_threads(2, || sample_with(&view, &table, &bounds, &density, &unindexed)).unwrap().unwrap();
                    let (c, _) = with_threads(3, || sample_with(&view, &table, &bounds, &density, &indexed)).unwrap().unwrap();
                    let what = format!("{kind}, {name}, {sampler:?}, {reps} {range:?}");
                    assert_eq!(a.member_offsets, b.member_offsets, "{what}");
                    assert!(bits(&a) == bits(&b) && bits(&a) == bits(&c), "{what}");
                    // The same stats, but the cells visited.
                    assert_eq!((sa.cells, sa.degenerate, sa.inverted, sa.candidates, sa.particles, sa.truncated_chains), (sb.cells, sb.degenerate, sb.inverted, sb.candidates, sb.particles, sb.truncated_chains), "{what}");
                    assert_eq!((sb.degenerate, sb.inverted), (1, 2), "{what}");
                    assert_eq!(sb.visited, sb.cells);
                    match name {
                        "zero" => assert_eq!((sa.visited, a.len()), (0, 0), "{what}"),
                        "narrow" | "low" => assert!(sa.visited < sa.cells / 2, "{what}: {} of {}", sa.visited, sa.cells),
                        _ => assert!(!a.is_empty(), "{what}"),
                    }
                    particles += a.len();
                }
            }
        }
    }
    assert!(particles > 200_000, "{particles}");
}
