use super::*;
use crate::density::DensityFunction;
use crate::sampling::{Sampler, SamplingOptions};

/// Computing a cell's random blocks in small batches gives the same particles (the same
/// blocks in the same order), over many member groups and a partial last group.
#[test]
fn block_batches_change_nothing() {
    let x = [[0.0, 0.0, 0.0], [1.0, 0.1, 0.0], [0.2, 1.0, 0.1], [0.1, 0.3, 1.2]];
    let s = [0.0, 1.0, 0.5, 0.8];
    // About 3 candidates per member: one-part group counts, the batched path.
    let opacity: Vec<f32> = (0..64).map(|i| 0.01 + 0.04 * i as f32 / 63.0).collect();
    let density = DensityFunction::new(&opacity, 0.0, 1.0, 0.08, 0.5).unwrap();
    let opts = SamplingOptions::new(Sampler::Poisson, 1000, 5);
    let (validity, j_max) = crate::cell::validity_and_det_j_bound::<crate::cell::Tetra>(&x);
    assert_eq!(validity, crate::cell::Validity::Valid);
    let mesh = crate::Mesh::new(&x, &[10], &[0, 4], &[0, 1, 2, 3], &[77], crate::Field::Point(&s)).unwrap();
    let (lo, hi) = <crate::cell::Tetra as Shape>::scalar_bounds(&s);
    let cell = CellRef { id: 77, j_max, lo, hi, cell_field: false, density: &density, opts: &opts, clip: crate::sampling::CellClip::Inside };
    let lambda = density.max_over(0.0, 1.0) * j_max * <crate::cell::Tetra as Shape>::REFERENCE_VOLUME;
    assert!(Poisson::new(lambda * MEMBER_GROUP as f64).single_part(), "lambda {lambda}");
    let run = |lanes_max: usize| {
        let mut sink = Sink::new(opts.members, false);
        let mut nodes = Nodes::new(&mesh);
        nodes.reset(0);
        sample_in::<crate::cell::Tetra>(&cell, &mut nodes, &mut sink, lanes_max);
        let bits: Vec<([u32; 3], u32, u32, u32)> = sink
            .particles
            .iter()
            .zip(&sink.members)
            .map(|(p, &m)| (p.position.map(f32::to_bits), p.scalar.to_bits(), p.normal, m))
            .collect();
        (bits, sink.stats.candidates)
    };
    let (whole, candidates) = run(lanes());
    assert!(candidates > 3 * 7 && whole.len() > 100, "{candidates} candidates, {} particles", whole.len());
    assert_eq!(run(7), (whole.clone(), candidates));
    assert_eq!(run(1), (whole.clone(), candidates));
    // The scalar candidates give the same particles as the SIMD lanes of tetrahedra.
    lanes::SCALAR_ONLY.with(|f| f.set(true));
    let scalar = (run(lanes()), run(7));
    lanes::SCALAR_ONLY.with(|f| f.set(false));
    assert_eq!(scalar.0, (whole.clone(), candidates));
    assert_eq!(scalar.1, (whole, candidates));
}

/// The lanes' cube root (the pyramid's sampling) is the scalar one, bit for bit, on every
/// path this CPU has: unit numbers, their ends, powers of two and their neighbours.
#[test]
fn the_lanes_cube_root_is_the_scalar_one() {
    let mut rng = crate::random::Stream::new(6, 6, 6);
    let mut values: Vec<f64> = (0..4000).map(|_| crate::random::unit(rng.next_u32())).collect();
    values.extend([0.5 / 4_294_967_296.0, 1.0 - 0.5 / 4_294_967_296.0, 0.125, 0.25, 0.5, 1e-300, 1e300]);
    values.extend((-40..0).flat_map(|k| {
        let p = 2f64.powi(k);
        [p, p * (1.0 + f64::EPSILON), p * (1.0 - f64::EPSILON / 2.0)]
    }));
    for chunk in values.chunks(8) {
        let mut v = [chunk[0]; 8];
        v[..chunk.len()].copy_from_slice(chunk);
        let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        for level in crate::simd::supported() {
            let (_, out) = lanes::normal_codes_and_cube_roots_on(level, &[id; 8], &[[1.0, 0.0, 0.0]; 8], &v);
            for (a, b) in v.iter().zip(out) {
                assert_eq!(crate::cell::pyramid::cube_root(*a).to_bits(), b.to_bits(), "{level:?}: cube root of {a:e}");
            }
        }
    }
}

/// The lanes' normal codes against `encode_normal(solve_rows(J, g))` where random
/// gradients seldom go: near -z (the code that rounds to 0, kept apart from NO_NORMAL),
/// the axes, zero, signed zeros, NaN and infinite gradients, singular and non-finite
/// Jacobians, tiny and huge magnitudes, half-way roundings.
#[test]
fn the_lanes_normal_codes_are_the_scalar_ones() {
    let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let skew = [[2.0, 0.3, -0.1], [0.2, 1.5, 0.4], [-0.3, 0.1, 0.9]];
    let singular = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 0.0]];
    let infinite = [[f64::INFINITY, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let h = 0.5 / 65535.0; // a half-way point of the 16-bit grid
    let gradients = [
        [-1e-7, -1e-7, -1.0], [-1e-9, -2e-9, -3.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0],
        [0.0, 0.0, 0.0], [-0.0, -0.0, -0.0], [f64::NAN, 0.0, 1.0], [f64::INFINITY, 1.0, 0.0], [1e-300, 2e-300, -1e-300],
        [1e300, -1e300, 1e300], [h, 0.0, 1.0 - h], [-h, h, -(1.0 - 2.0 * h)], [0.3, -0.2, -0.5], [-0.0, 0.5, -0.5],
    ];
    let mut cases: Vec<(crate::geometry::Mat3, [f64; 3])> = Vec::new();
    for m in [id, skew, singular, infinite] {
        for g in gradients {
            cases.push((m, g));
        }
    }
    for chunk in cases.chunks(8) {
        let mut jm = [id; 8];
        let mut g = [[0.0; 3]; 8];
        for (l, (m, b)) in chunk.iter().enumerate() {
            jm[l] = *m;
            g[l] = *b;
        }
        for level in crate::simd::supported() {
            let (got, _) = lanes::normal_codes_and_cube_roots_on(level, &jm, &g, &[1.0; 8]);
            for l in 0..chunk.len() {
                assert_eq!(got[l], encode_normal(solve_rows(&jm[l], g[l])), "{level:?}: J {:?}, g {:?}", jm[l], g[l]);
            }
        }
    }
    assert_eq!(encode_normal(solve_rows(&id, [-1e-7, -1e-7, -1.0])), 0xFFFF_FFFF, "the case that rounds to code 0");
}

/// The SIMD acceptance tests of tetrahedra and hexahedra keep exactly the candidates of
/// the scalar definition, with the same member, local point, scalar (and Jacobian and
/// gradient) bits: random blocks, full and partial groups, member ranges, node scalars
/// inside, outside and at the ends of the table's range, infinite and NaN ones, a cell
/// field, and warped and inverted hexahedra (the Jacobian test).
#[test]
fn lanes_equal_the_scalar_test() {
    for level in crate::simd::supported() {
        lanes_equal_the_scalar_test_on(level);
    }
}

fn lanes_equal_the_scalar_test_on(level: crate::simd::Level) {
    let tet = [[0.0, 0.0, 0.0], [1.0, 0.1, 0.0], [0.2, 1.0, 0.1], [0.1, 0.3, 1.2]];
    let opacity: Vec<f32> = (0..64).map(|i| (0.9 * ((i as f32) * 0.37).sin().abs()).min(0.95)).collect();
    let density = DensityFunction::new(&opacity, -1.0, 2.0, 0.08, 0.5).unwrap();
    let mut rng = crate::random::Stream::new(4, 4, 4);
    let mut checked = [[0usize; 2]; 6];
    let mut normals = [0usize; 2];
    let special = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -1.0, 2.0, -0.0, 0.0, 1e300];
    for trial in 0..3000 {
        // 0: tetrahedron, 1: hexahedron, 2: quadratic tetrahedron, 3: wedge, 4: pyramid,
        // 5: quadratic hexahedron.
        let kind = trial % 6;
        let n = [4, 8, 10, 6, 5, 20][kind];
        // A unit cube with its nodes moved (strongly in some trials: folded cells).
        let warp = [0.05, 0.3, 0.9][trial % 3];
        let hex: Vec<[f64; 3]> = crate::cell::hexahedron::NODES.iter().map(|c| [c[0] + warp * (rng.uniform() - 0.5), c[1] + warp * (rng.uniform() - 0.5), c[2] + warp * (rng.uniform() - 0.5)]).collect();
        let qtet: Vec<[f64; 3]> = crate::cell::quadratic_tetra::NODES.iter().map(|c| [c[0] + 0.3 * warp * (rng.uniform() - 0.5), c[1] + 0.3 * warp * (rng.uniform() - 0.5), c[2] + 0.3 * warp * (rng.uniform() - 0.5)]).collect();
        let moved = |nodes: &[[f64; 3]], rng: &mut crate::random::Stream| -> Vec<[f64; 3]> {
            nodes.iter().map(|c| [0, 1, 2].map(|k| c[k] + 0.5 * warp * (rng.uniform() - 0.5))).collect()
        };
        let wedge = moved(&crate::cell::wedge::NODES, &mut rng);
        let pyramid = moved(&crate::cell::pyramid::NODES, &mut rng);
        let qhex = moved(&crate::cell::quadratic_hexahedron::NODES, &mut rng);
        let x: &[[f64; 3]] = [&tet[..], &hex[..], &qtet[..], &wedge[..], &pyramid[..], &qhex[..]][kind];
        let mut s = [0.0f64; 20];
        for v in &mut s[..n] {
            *v = if rng.uniform() < 0.1 { special[(rng.uniform() * 8.0) as usize % 8] } else { rng.uniform() * 4.0 - 1.5 };
        }
        let cell_field = trial % 5 == 0;
        let (reps, lo, hi) = [(144u32, 0u32, 144u32), (144, 17, 40), (20, 16, 20), (7, 0, 7)][(trial / 6) % 4];
        let opts = SamplingOptions::new(Sampler::Poisson, reps, 5).with_members(lo..hi);
        use crate::cell::{validity_and_det_j_bound as bound, Hexahedron, Pyramid, QuadraticHexahedron, QuadraticTetra, Tetra, Wedge};
        let j_max = match kind {
            1 => bound::<Hexahedron>(x).1,
            2 => bound::<QuadraticTetra>(x).1,
            3 => bound::<Wedge>(x).1,
            4 => bound::<Pyramid>(x).1,
            5 => bound::<QuadraticHexahedron>(x).1,
            _ => 1.0,
        }
        .max(1e-3);
        let cs = CellSample { x, s: &s[..n], cell_field, id: 1, j_max, density: &density, opts: &opts, clip: crate::sampling::CellClip::Inside, colour: None };
        let groups = Groups::new(&opts);
        let mut step = lanes::Step { count: groups.count, last_k: groups.last_k, ..Default::default() };
        for j in 0..8 {
            for w in 0..4 {
                step.words[w][j] = rng.next_u32();
            }
            step.groups[j] = groups.lo + (rng.next_u32() % (groups.hi - groups.lo));
        }
        // Some points on the faces, edges and corners of the reference cell.
        if trial % 7 < 2 {
            step.words[1] = [0, u32::MAX, 0, 7, 7, u32::MAX, 1 << 31, 0];
            step.words[2] = [0, u32::MAX, u32::MAX, 7, 8, 0, 1 << 31, 0];
        }
        let rho_hat = density.max_over(-1.0, 2.0) * [1.0, 0.5, 0.05][trial % 3];
        let mut kept = lanes::Kept::default();
        let (r, w, l) = (rho_hat, opts.members, level);
        match kind {
            1 => lanes::accept_on::<Hexahedron>(l, &cs, r, w, &step, &mut kept),
            2 => lanes::accept_on::<QuadraticTetra>(l, &cs, r, w, &step, &mut kept),
            3 => lanes::accept_on::<Wedge>(l, &cs, r, w, &step, &mut kept),
            4 => lanes::accept_on::<Pyramid>(l, &cs, r, w, &step, &mut kept),
            5 => lanes::accept_on::<QuadraticHexahedron>(l, &cs, r, w, &step, &mut kept),
            _ => lanes::accept_on::<Tetra>(l, &cs, r, w, &step, &mut kept),
        }
        for j in 0..8 {
            let (r, w) = (rho_hat, opts.members);
            let want = match kind {
                1 => lanes::accept_lane::<Hexahedron>(&cs, r, w, &step, j),
                2 => lanes::accept_lane::<QuadraticTetra>(&cs, r, w, &step, j),
                3 => lanes::accept_lane::<Wedge>(&cs, r, w, &step, j),
                4 => lanes::accept_lane::<Pyramid>(&cs, r, w, &step, j),
                5 => lanes::accept_lane::<QuadraticHexahedron>(&cs, r, w, &step, j),
                _ => lanes::accept_lane::<Tetra>(&cs, r, w, &step, j),
            };
            let got = (kept.mask >> j & 1 == 1).then(|| {
                let jg = (kind > 0).then(|| {
                    let r = |a: usize| [kept.j[3 * a][j], kept.j[3 * a + 1][j], kept.j[3 * a + 2][j]];
                    ([r(0), r(1), r(2)], [kept.g[0][j], kept.g[1][j], kept.g[2][j]])
                });
                (kept.member[j], [kept.xi[0][j], kept.xi[1][j], kept.xi[2][j]], kept.s[j], jg)
            });
            type Lane = Option<(u32, [f64; 3], f64, Option<(crate::geometry::Mat3, [f64; 3])>)>;
            // Bits, with every NaN as one: NaN payloads are not reproducible across
            // operand orders (and a NaN gradient encodes no normal on either path).
            let b = |x: f64| if x.is_nan() { f64::NAN.to_bits() } else { x.to_bits() };
            let bits = |v: Lane| v.map(|(m, xi, s, jg)| (m, xi.map(b), b(s), jg.map(|(jm, g)| (jm.map(|r| r.map(b)), g.map(b)))));
            assert_eq!(bits(got), bits(want), "{level:?} trial {trial} lane {j}: scalars {s:?}");
            // A kept lane of a non-affine cell: its position and normal code as placing
            // it from the scalar definitions gives them.
            if let (Some((_, xi, _, None)), 0) = (want, kind) {
                let p = crate::cell::combine_points::<Tetra>(&crate::cell::shape_weights::<Tetra>(xi), x);
                assert_eq!([kept.p[0][j], kept.p[1][j], kept.p[2][j]].map(f64::to_bits), p.map(f64::to_bits), "trial {trial} lane {j}: position");
            }
            if let (Some((_, xi, _, Some((jm, g)))), true) = (want, kind > 0) {
                let w = match kind {
                    1 => crate::cell::shape_weights::<Hexahedron>(xi),
                    2 => crate::cell::shape_weights::<QuadraticTetra>(xi),
                    3 => crate::cell::shape_weights::<Wedge>(xi),
                    4 => crate::cell::shape_weights::<Pyramid>(xi),
                    _ => crate::cell::shape_weights::<QuadraticHexahedron>(xi),
                };
                let p = match kind {
                    1 => crate::cell::combine_points::<Hexahedron>(&w, x),
                    2 => crate::cell::combine_points::<QuadraticTetra>(&w, x),
                    3 => crate::cell::combine_points::<Wedge>(&w, x),
                    4 => crate::cell::combine_points::<Pyramid>(&w, x),
                    _ => crate::cell::combine_points::<QuadraticHexahedron>(&w, x),
                };
                let code = if cell_field { NO_NORMAL } else { encode_normal(solve_rows(&jm, g)) };
                assert_eq!([kept.p[0][j], kept.p[1][j], kept.p[2][j]].map(f64::to_bits), p.map(f64::to_bits), "trial {trial} lane {j}: position");
                assert_eq!(kept.normal[j], code, "trial {trial} lane {j}: normal code");
                normals[usize::from(code != NO_NORMAL)] += 1;
            }
            checked[kind][usize::from(want.is_some())] += 1;
        }
    }
    for c in checked {
        assert!(c[0] > 200 && c[1] > 200, "kept / rejected lanes: {checked:?}");
    }
    assert!(normals[0] > 100 && normals[1] > 1000, "kept lanes without / with a normal: {normals:?}");
}

/// Whole passes over meshes of every shape with lanes (the batched path of many groups,
/// member ranges, a colour field) give the same particles with the SIMD lanes, on every
/// path this CPU has, as without.
#[test]
fn lanes_change_no_particle_of_a_pass() {
    for kind in 0..6 {
        pass_with_and_without_lanes(kind);
    }
}

/// `kind`: 0 tetrahedra, 1 hexahedra, 2 quadratic tetrahedra, and scattered moved copies
/// of the reference wedge (3), pyramid (4) and quadratic hexahedron (5).
fn pass_with_and_without_lanes(kind: usize) {
    let hexa = kind == 1;
    let mut rng = crate::random::Stream::new(8, 8, 8);
    let (mut points, mut connectivity, mut types) = (Vec::new(), Vec::new(), Vec::new());
    if kind >= 3 {
        let (nodes, vtk): (&[[f64; 3]], u8) = match kind {
            3 => (&crate::cell::wedge::NODES, 13),
            4 => (&crate::cell::pyramid::NODES, 14),
            _ => (&crate::cell::quadratic_hexahedron::NODES, 25),
        };
        for _ in 0..150 {
            let at = [rng.uniform(), rng.uniform(), rng.uniform()];
            for c in nodes {
                connectivity.push(points.len() as i64);
                points.push([0, 1, 2].map(|k| at[k] + 0.15 * c[k] + 0.01 * (rng.uniform() - 0.5)));
            }
            types.push(vtk);
        }
    } else if hexa {
        let q = 7usize; // nodes per side of a warped grid of 6^3 hexahedra
        for k in 0..q {
            for j in 0..q {
                for i in 0..q {
                    let h = 1.0 / (q - 1) as f64;
                    points.push([(i as f64 + 0.3 * (rng.uniform() - 0.5)) * h, (j as f64 + 0.3 * (rng.uniform() - 0.5)) * h, (k as f64 + 0.3 * (rng.uniform() - 0.5)) * h]);
                }
            }
        }
        let at = |i: usize, j: usize, k: usize| ((k * q + j) * q + i) as i64;
        for k in 0..q - 1 {
            for j in 0..q - 1 {
                for i in 0..q - 1 {
                    connectivity.extend([at(i, j, k), at(i + 1, j, k), at(i + 1, j + 1, k), at(i, j + 1, k), at(i, j, k + 1), at(i + 1, j, k + 1), at(i + 1, j + 1, k + 1), at(i, j + 1, k + 1)]);
                    types.push(12u8);
                }
            }
        }
    } else {
        points = (0..60).map(|_| [rng.uniform(), rng.uniform(), rng.uniform()]).collect();
        for c in 0..300 {
            let base = (c * 7) % 56;
            let corners = [base, base + 1, base + 2, base + 3];
            connectivity.extend(corners.map(|v| v as i64));
            if kind == 2 {
                // Edge midpoints of this cell, moved a little: a curved cell.
                for (a, b) in crate::cell::quadratic_tetra::EDGES {
                    let (p, q) = (points[corners[a]], points[corners[b]]);
                    connectivity.push(points.len() as i64);
                    points.push([0, 1, 2].map(|k| 0.5 * (p[k] + q[k]) + 0.01 * (rng.uniform() - 0.5)));
                }
            }
            types.push(if kind == 2 { 24u8 } else { 10u8 });
        }
    }
    let s: Vec<f64> = points.iter().map(|p| p[0] + 0.5 * p[1] * p[2]).collect();
    let n = types.len();
    let per = [4, 8, 10, 6, 5, 20][kind];
    let offsets: Vec<i64> = (0..=n as i64).map(|c| per * c).collect();
    let ids: Vec<u64> = (0..n as u64).map(|c| 1000 + c).collect();
    let mesh = crate::Mesh::new(&points, &types, &offsets, &connectivity, &ids, crate::Field::Point(&s)).unwrap();
    let mesh = mesh.with_colour(crate::Field::Point(&s)).unwrap();
    let table = crate::CellTable::new(&mesh);
    let bounds = table.scalar_bounds(&mesh).unwrap();
    let opacity: Vec<f32> = (0..64).map(|i| 0.02 + 0.3 * i as f32 / 63.0).collect();
    let density = DensityFunction::new(&opacity, 0.0, 1.5, [0.03, 0.05, 0.03, 0.03, 0.03, 0.03][kind], 0.05).unwrap();
    let all = [0..table.n_cells() as u32];
    let mut compared = 0;
    for (reps, range) in [(144u32, 0..144u32), (144, 20..70), (50, 0..50)] {
        let opts = SamplingOptions::new(Sampler::Poisson, reps, 3).with_members(range);
        let run = |scalar: bool, level: crate::simd::Level| {
            lanes::SCALAR_ONLY.with(|f| f.set(scalar));
            let sink = crate::simd::on_level(level, || crate::sampling::sample_chunk(&mesh, &table, &bounds, &all, &density, &opts));
            lanes::SCALAR_ONLY.with(|f| f.set(false));
            let bits: Vec<_> = sink.particles.iter().zip(&sink.members).map(|(p, &m)| (p.position.map(f32::to_bits), p.scalar.to_bits(), p.normal, m)).collect();
            (bits, sink.colours.clone().map(|c| c.iter().map(|v| v.to_bits()).collect::<Vec<_>>()), sink.stats.particles)
        };
        let scalar = run(true, crate::simd::Level::Portable);
        assert!(scalar.0.len() > 1000, "{} particles", scalar.0.len());
        for level in crate::simd::supported() {
            let simd = run(false, level);
            assert!(simd == scalar, "cell kind {kind}, members {reps}, {level:?}: the lanes changed the particles");
            compared += simd.0.len();
        }
    }
    assert!(compared > 5000);
}
