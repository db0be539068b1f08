//! Counter-based random streams (Philox4x32-10, Salmon et al., SC 2011).
//!
//! A stream is keyed by `(seed, global cell id, ensemble member)`: the numbers a cell draws for a
//! member do not depend on which thread, process or order visits the cell, so the particle set
//! (and the image) is identical for any thread count, cell order or partition of the cells.
//!
//! Philox maps a 128-bit counter and a 64-bit key to 128 random bits through ten rounds of
//! multiply-xor; we use key = seed and counter = (cell id low, cell id high, member, block), and
//! hand out the four 32-bit words of each block in turn.

const M0: u32 = 0xD251_1F53;
const M1: u32 = 0xCD9E_8D57;
const W0: u32 = 0x9E37_79B9;
const W1: u32 = 0xBB67_AE85;

#[inline(always)]
fn mulhilo(a: u32, b: u32) -> (u32, u32) {
    let p = (a as u64) * (b as u64);
    ((p >> 32) as u32, p as u32)
}

/// The Philox4x32 bijection with ten rounds.
#[inline(always)]
pub fn philox4x32_10(mut ctr: [u32; 4], mut key: [u32; 2]) -> [u32; 4] {
    for round in 0..10 {
        if round > 0 {
            key[0] = key[0].wrapping_add(W0);
            key[1] = key[1].wrapping_add(W1);
        }
        let (hi0, lo0) = mulhilo(M0, ctr[0]);
        let (hi1, lo1) = mulhilo(M1, ctr[2]);
        ctr = [hi1 ^ ctr[1] ^ key[0], lo1, hi0 ^ ctr[3] ^ key[1], lo0];
    }
    ctr
}

/// The random stream of one (seed, cell, member) triple.
#[derive(Clone, Debug)]
pub struct Stream {
    key: [u32; 2],
    ctr: [u32; 4],
    buf: [u32; 4],
    next: usize,
}

impl Stream {
    pub fn new(seed: u64, cell_id: u64, member: u32) -> Self {
        Stream {
            key: [seed as u32, (seed >> 32) as u32],
            ctr: [cell_id as u32, (cell_id >> 32) as u32, member, 0],
            buf: [0; 4],
            next: 4,
        }
    }

    /// The stream of [`Stream::new`] whose first block, `first`, was computed elsewhere (in
    /// SIMD lanes, [`Lanes::philox`]): the same numbers.
    #[inline]
    pub fn resume(seed: u64, cell_id: u64, member: u32, first: [u32; 4]) -> Self {
        Stream {
            key: [seed as u32, (seed >> 32) as u32],
            ctr: [cell_id as u32, (cell_id >> 32) as u32, member, 1],
            buf: first,
            next: 0,
        }
    }

    #[inline(always)]
    pub fn next_u32(&mut self) -> u32 {
        if self.next == 4 {
            self.buf = philox4x32_10(self.ctr, self.key);
            self.ctr[3] = self.ctr[3].wrapping_add(1);
            self.next = 0;
        }
        let v = self.buf[self.next];
        self.next += 1;
        v
    }

    /// A uniform number in the open interval (0, 1), on a grid of 2^-32.
    #[inline(always)]
    pub fn uniform(&mut self) -> f64 {
        unit(self.next_u32())
    }

    /// The next whole block of four words (the words left of the current block are skipped).
    #[inline(always)]
    pub fn block(&mut self) -> [u32; 4] {
        let b = philox4x32_10(self.ctr, self.key);
        self.ctr[3] = self.ctr[3].wrapping_add(1);
        self.next = 4;
        b
    }

    /// A Poisson variate of mean `lambda` (exact up to floating point).
    pub fn poisson(&mut self, lambda: f64) -> u64 {
        self.poisson_with(&Poisson::new(lambda))
    }

    /// A variate of a prepared [`Poisson`] distribution.
    pub fn poisson_with(&mut self, d: &Poisson) -> u64 {
        (0..d.parts).map(|_| d.search(self.uniform())).sum()
    }
}

/// Philox blocks of many counters at once, in place: lane `i` holds the counter
/// `(c[0][i], c[1][i], c[2][i], c[3][i])` and receives its four words, the same as
/// [`philox4x32_10`] gives (structure of arrays, so that the lanes vectorise; the widest SIMD
/// the CPU has is used).
#[derive(Clone, Debug, Default)]
pub struct Lanes {
    pub c: [Vec<u32>; 4],
}

impl Lanes {
    /// `n` lanes, contents unspecified until written.
    pub fn resize(&mut self, n: usize) {
        for v in &mut self.c {
            v.resize(n, 0);
        }
    }

    pub fn len(&self) -> usize {
        self.c[0].len()
    }

    pub fn is_empty(&self) -> bool {
        self.c[0].is_empty()
    }

    #[inline(always)]
    pub fn set(&mut self, i: usize, ctr: [u32; 4]) {
        for (lane, word) in self.c.iter_mut().zip(ctr) {
            lane[i] = word;
        }
    }

    #[inline(always)]
    pub fn get(&self, i: usize) -> [u32; 4] {
        [self.c[0][i], self.c[1][i], self.c[2][i], self.c[3][i]]
    }

    /// Replace each lane's counter by its block under the stream key of `seed`.
    pub fn philox(&mut self, seed: u64) {
        let key = [seed as u32, (seed >> 32) as u32];
        let [a, b, c, d] = &mut self.c;
        let n = a.len().min(b.len()).min(c.len()).min(d.len());
        let (a, b, c, d) = (&mut a[..n], &mut b[..n], &mut c[..n], &mut d[..n]);
        if n < SIMD_LANES_FROM {
            // A few lanes (a cell's group counts, a sparse cell's candidates): the SIMD
            // dispatch would cost more than it saves.
            return philox_lanes(a, b, c, d, key);
        }
        match crate::simd::level() {
            // SAFETY: level() found the features the wrappers are compiled for.
            #[cfg(target_arch = "x86_64")]
            crate::simd::Level::Avx512 => unsafe { philox_lanes_avx512(a, b, c, d, key) },
            #[cfg(target_arch = "x86_64")]
            crate::simd::Level::Avx2 => unsafe { philox_lanes_avx2(a, b, c, d, key) },
            _ => philox_lanes(a, b, c, d, key),
        }
    }
}

/// Lanes below this count are computed one by one (the same numbers).
const SIMD_LANES_FROM: usize = 8;

#[inline(always)]
fn philox_lanes(a: &mut [u32], b: &mut [u32], c: &mut [u32], d: &mut [u32], key: [u32; 2]) {
    for (((a, b), c), d) in a.iter_mut().zip(b.iter_mut()).zip(c.iter_mut()).zip(d.iter_mut()) {
        [*a, *b, *c, *d] = philox4x32_10([*a, *b, *c, *d], key);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")] // as simd::level checks
unsafe fn philox_lanes_avx512(a: &mut [u32], b: &mut [u32], c: &mut [u32], d: &mut [u32], key: [u32; 2]) {
    philox_lanes(a, b, c, d, key)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")] // as simd::level checks
unsafe fn philox_lanes_avx2(a: &mut [u32], b: &mut [u32], c: &mut [u32], d: &mut [u32], key: [u32; 2]) {
    philox_lanes(a, b, c, d, key)
}

/// A word as a uniform number in the open interval (0, 1), on a grid of 2^-32.
#[inline(always)]
pub fn unit(word: u32) -> f64 {
    (word as f64 + 0.5) * (1.0 / 4_294_967_296.0)
}

/// A Poisson distribution prepared for repeated draws (its `e^-l` computed once).
///
/// Inversion by sequential search of the cumulative distribution, P(k) = e^-l l^k / k!.
/// Means above 256 are split into equal parts whose variates are summed (a sum of
/// independent Poisson variates is Poisson with the summed mean), which keeps e^-l far
/// from underflow.
#[derive(Clone, Copy, Debug)]
pub struct Poisson {
    parts: u64,
    l: f64,
    p0: f64,
}

impl Poisson {
    /// Whether a variate takes one uniform number (a mean of at most 256).
    pub fn single_part(&self) -> bool {
        self.parts <= 1
    }

    /// The variate of one part for the uniform number `u` (inversion).
    #[inline]
    pub fn search(&self, u: f64) -> u64 {
        let mut k = 0u64;
        let mut p = self.p0;
        let mut cdf = p;
        while u > cdf {
            k += 1;
            p *= self.l / k as f64;
            cdf += p;
            if p < 1e-300 && cdf < u {
                // Rounding left the cumulative sum short of u in the far tail.
                break;
            }
        }
        k
    }

    /// The variate for the uniform number `u`; only for distributions of one part
    /// ([`Poisson::single_part`]), whose variate takes exactly one uniform number.
    #[inline]
    pub fn draw_single(&self, u: f64) -> u64 {
        if self.parts == 0 {
            0
        } else {
            self.search(u)
        }
    }

    pub fn new(lambda: f64) -> Self {
        if !(lambda > 0.0) {
            return Poisson { parts: 0, l: 0.0, p0: 1.0 };
        }
        let parts = (lambda / 256.0).ceil().max(1.0);
        let l = lambda / parts;
        Poisson { parts: parts as u64, l, p0: (-l).exp() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stream resumed from its first block, computed in lanes, gives the numbers of the
    /// stream itself, word for word, blocks after the first included.
    #[test]
    fn a_resumed_stream_is_the_stream() {
        let (seed, id) = (0x1234_5678_9abc_def0u64, 0x0000_0042_0000_0007u64);
        let mut lanes = Lanes::default();
        lanes.resize(40);
        for m in 0..40u32 {
            lanes.set(m as usize, [id as u32, (id >> 32) as u32, m, 0]);
        }
        lanes.philox(seed);
        for m in 0..40u32 {
            let (mut a, mut b) = (Stream::new(seed, id, m), Stream::resume(seed, id, m, lanes.get(m as usize)));
            for k in 0..13 {
                assert_eq!(a.next_u32(), b.next_u32(), "member {m}, word {k}");
            }
            assert_eq!(a.block(), b.block());
        }
    }

    /// Every lane count, below and above the SIMD threshold, gives the streams' blocks.
    #[test]
    fn lanes_give_the_blocks_of_the_streams() {
        for n in [1u32, 2, 7, 8, 9, 37] {
            let mut lanes = Lanes::default();
            lanes.resize(n as usize);
            for i in 0..n {
                lanes.set(i as usize, [i * 7919, i, 0x8000_0000 | (i % 5), i % 3]);
            }
            lanes.philox(0xDEAD_BEEF_1234);
            for i in 0..n {
                let mut s = Stream::new(0xDEAD_BEEF_1234, ((i as u64) << 32) | (i * 7919) as u64, 0x8000_0000 | (i % 5));
                for _ in 0..i % 3 {
                    s.block();
                }
                assert_eq!(lanes.get(i as usize), s.block(), "lane {i} of {n}");
            }
        }
    }

    /// Known-answer vectors of the Random123 distribution (kat_vectors, philox4x32 10).
    #[test]
    fn philox_known_answers() {
        assert_eq!(philox4x32_10([0; 4], [0; 2]), [0x6627e8d5, 0xe169c58d, 0xbc57ac4c, 0x9b00dbd8]);
        assert_eq!(
            philox4x32_10([u32::MAX; 4], [u32::MAX; 2]),
            [0x408f276d, 0x41c83b0e, 0xa20bc7c6, 0x6d5451fd]
        );
        assert_eq!(
            philox4x32_10([0x243f6a88, 0x85a308d3, 0x13198a2e, 0x03707344], [0xa4093822, 0x299f31d0]),
            [0xd16cfe09, 0x94fdcceb, 0x5001e420, 0x24126ea1]
        );
    }

    #[test]
    fn streams_are_keyed_and_repeatable() {
        let draw = |s: &mut Stream| (0..9).map(|_| s.next_u32()).collect::<Vec<_>>();
        let a = draw(&mut Stream::new(7, 123, 4));
        assert_eq!(a, draw(&mut Stream::new(7, 123, 4)));
        assert_ne!(a, draw(&mut Stream::new(8, 123, 4)));
        assert_ne!(a, draw(&mut Stream::new(7, 124, 4)));
        assert_ne!(a, draw(&mut Stream::new(7, 123, 5)));
        assert_ne!(a, draw(&mut Stream::new(7, 123 + (1 << 32), 4)));
    }

    fn poisson_pmf(l: f64, k: u64) -> f64 {
        let mut lp = -l + k as f64 * l.ln();
        for i in 1..=k {
            lp -= (i as f64).ln();
        }
        lp.exp()
    }

    /// Chi-square goodness of fit of the Poisson variates for small and large means
    /// (large means take the split path). Fixed seed; the test fails if p < 1e-4.
    #[test]
    fn poisson_variates_follow_the_pmf() {
        use statrs::distribution::{ChiSquared, ContinuousCDF};
        for &lambda in &[0.3f64, 4.0, 40.0, 700.0] {
            let n = 40_000u64;
            let mut s = Stream::new(42, lambda.to_bits(), 0);
            let draws: Vec<u64> = (0..n).map(|_| s.poisson(lambda)).collect();
            let mean = draws.iter().sum::<u64>() as f64 / n as f64;
            assert!((mean - lambda).abs() < 5.0 * (lambda / n as f64).sqrt(), "mean {mean} vs {lambda}");
            // Bins of expected count >= 20 around the mode, tails pooled.
            let lo = (lambda - 5.0 * lambda.sqrt()).max(0.0).floor() as u64;
            let hi = (lambda + 5.0 * lambda.sqrt()).ceil() as u64 + 2;
            let mut edges = vec![];
            let mut acc = 0.0;
            let mut start = 0u64;
            for k in 0..=hi {
                acc += poisson_pmf(lambda, k) * n as f64;
                if acc >= 20.0 && k >= lo {
                    edges.push((start, k, acc));
                    start = k + 1;
                    acc = 0.0;
                }
            }
            let last = edges.last_mut().unwrap();
            last.1 = u64::MAX;
            last.2 += acc + (1.0 - (0..=hi).map(|k| poisson_pmf(lambda, k)).sum::<f64>()) * n as f64;
            let mut chi2 = 0.0;
            for &(a, b, e) in &edges {
                let o = draws.iter().filter(|&&d| d >= a && d <= b).count() as f64;
                chi2 += (o - e) * (o - e) / e;
            }
            let dof = (edges.len() - 1) as f64;
            let p = 1.0 - ChiSquared::new(dof).unwrap().cdf(chi2);
            assert!(p > 1e-4, "lambda {lambda}: chi2 {chi2} dof {dof} p {p}");
        }
    }
}
