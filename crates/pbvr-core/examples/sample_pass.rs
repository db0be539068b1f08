//! The cost of one sampling pass over a tetrahedral box, without Python in the way: a pass
//! for one member, for one group of 16 and for all 144 members, on the cell table:
//!
//!     cargo run -p pbvr-core --release --example sample_pass -- THREADS
//!
//! `PROBE_N` sets the box's hexahedra per side (default 47: 622,938 tetrahedra, about the LOx
//! post's 616,050); `PROBE_SIGMA` the particle size (default 1/160: about the post's 80,000
//! particles a member).
use pbvr_core::{CellTable, DensityFunction, Field, Mesh, Sampler, SamplingOptions};

fn main() {
    let n: usize = std::env::var("PROBE_N").ok().map(|v| v.parse().unwrap()).unwrap_or(47);
    let threads: usize = std::env::args().nth(1).map(|a| a.parse().unwrap()).unwrap_or(1);
    let p = n + 1;
    let idx = |i: usize, j: usize, k: usize| (i + p * (j + p * k)) as i64;
    let points: Vec<[f64; 3]> = (0..p * p * p).map(|q| [(q % p) as f64 / n as f64, (q / p % p) as f64 / n as f64, (q / (p * p)) as f64 / n as f64]).collect();
    let values: Vec<f64> = points.iter().map(|x| (4.0 * x[0]).sin() * (3.0 * x[1]).cos() + x[2]).collect();
    // Six tetrahedra per hexahedron along the diagonal 0-6 (VTK's hexahedron numbering).
    const SPLIT: [[usize; 4]; 6] = [[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]];
    let mut conn = Vec::new();
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let v = [idx(i, j, k), idx(i + 1, j, k), idx(i + 1, j + 1, k), idx(i, j + 1, k), idx(i, j, k + 1), idx(i + 1, j, k + 1), idx(i + 1, j + 1, k + 1), idx(i, j + 1, k + 1)];
                for t in SPLIT {
                    conn.extend(t.iter().map(|&c| v[c]));
                }
            }
        }
    }
    let cells = conn.len() / 4;
    let types = vec![10u8; cells];
    let offsets: Vec<i64> = (0..=cells as i64).map(|c| 4 * c).collect();
    let ids: Vec<u64> = (0..cells as u64).collect();
    let mesh = Mesh::new(&points, &types, &offsets, &conn, &ids, Field::Point(&values)).unwrap();
    let opacity: Vec<f32> = (0..256).map(|i| 0.1 * i as f32 / 255.0).collect();
    // One pixel of a 512-pixel view of the unit box, dt = diagonal / 100.
    let sigma: f64 = std::env::var("PROBE_SIGMA").ok().map(|v| v.parse().unwrap()).unwrap_or(1.0 / 160.0);
    let density = DensityFunction::new(&opacity, -1.0, 2.0, sigma, 3f64.sqrt() / 100.0).unwrap();
    let (table, bounds) = pbvr_core::with_threads(threads, || {
        let t = CellTable::new(&mesh);
        let b = t.scalar_bounds(&mesh).unwrap();
        (t, b)
    })
    .unwrap();
    // `PROBE_MEMBERS=A..B` measures only that range (for a profiler).
    let only: Option<std::ops::Range<u32>> = std::env::var("PROBE_MEMBERS").ok().map(|v| {
        let (a, b) = v.split_once("..").expect("PROBE_MEMBERS=A..B");
        a.parse().unwrap()..b.parse().unwrap()
    });
    let ranges = match &only {
        Some(r) => vec![("range", r.clone())],
        None => vec![("1 member", 0..1u32), ("16 members", 0..16), ("144 members", 0..144)],
    };
    for (label, range) in ranges {
        for batched in [true, false] {
            // (ranges within two groups take the cell-by-cell path either way)
            let opts = SamplingOptions { unbatched: !batched, ..SamplingOptions::new(Sampler::Poisson, 144, 0).with_members(range.clone()) };
            let mut times = vec![];
            let mut count = 0;
            for _ in 0..5 {
                let t = std::time::Instant::now();
                let (set, _) = pbvr_core::with_threads(threads, || pbvr_core::sample_with(&mesh, &table, &bounds, &density, &opts)).unwrap().unwrap();
                times.push(t.elapsed().as_secs_f64());
                count = set.len();
            }
            times.sort_by(f64::total_cmp);
            println!("{cells} tets, {label:12} {}: median {:.1} ms, {count} particles", if batched { "batched" } else { "cell by cell" }, times[2] * 1e3);
        }
    }
}
