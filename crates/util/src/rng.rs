//! The workspace's one deterministic random number generator (SplitMix64) and its one string
//! hash (FNV-1a): the same seed gives the same numbers on every platform and with every dependency
//! version. Synthetic benchmarks, the random stand-in weights of the encoders, data order and
//! sub-seeds are all drawn from here, and their bytes are compared in tests, so the output
//! sequence of every method below is fixed: change one and those results change.
//!
//! Not for cryptography.

/// SplitMix64's increment (the golden-ratio "gamma").
const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// 2⁻⁵³: scales 53 random bits into [0, 1).
const UNIT: f64 = 1.0 / (1u64 << 53) as f64;

/// SplitMix64's output function applied to `z + γ`: a bijective 64-bit mix, equal to the first
/// output of [`SplitMix64::new`]`(z)`.
pub fn mix64(z: u64) -> u64 {
    let mut z = z.wrapping_add(GAMMA);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// 64-bit FNV-1a hash of `bytes` (e.g. a name turned into a sub-seed).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3))
}

/// SplitMix64 (Steele, Lea, Flood 2014): 64-bit state, passes BigCrush, trivially seedable.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator started at `seed`.
    pub fn new(seed: u64) -> Self {
        SplitMix64 { state: seed }
    }

    /// A generator for sub-stream `stream` of `seed` (e.g. one per episode).
    pub fn substream(seed: u64, stream: u64) -> Self {
        let mut r = SplitMix64::new(seed ^ stream.wrapping_mul(0xA24B_AED4_963E_E407));
        r.next_u64();
        SplitMix64::new(r.next_u64() ^ stream)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let z = self.state;
        self.state = z.wrapping_add(GAMMA);
        mix64(z)
    }

    /// Uniform in [0, 1), from the top 53 bits.
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * UNIT
    }

    /// Uniform in (0, 1], from the top 53 bits (safe to take the logarithm of).
    pub fn f64_nonzero(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 * UNIT
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.f64()
    }

    /// Uniform integer in [0, n), by reducing 64 bits modulo `n`.
    ///
    /// # Panics
    /// If `n == 0`.
    pub fn below(&mut self, n: usize) -> usize {
        assert!(n > 0, "SplitMix64::below(0)");
        (self.next_u64() % n as u64) as usize
    }

    /// Uniform integer in [0, n), from the high word of `n × 64 bits` (multiply-shift; bias
    /// below 2⁻³² for n < 2³²). Returns 0 for `n == 0`.
    pub fn below_mul_shift(&mut self, n: usize) -> usize {
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.f64() < p
    }

    /// A standard normal sample (Box–Muller, one sample per two uniforms).
    pub fn normal(&mut self) -> f64 {
        let u = self.f64().max(1e-300);
        let v = self.f64();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    /// One element of a non-empty slice.
    ///
    /// # Panics
    /// If `items` is empty.
    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream_and_streams_differ() {
        let a: Vec<u64> = (0..4)
            .map({
                let mut r = SplitMix64::new(7);
                move |_| r.next_u64()
            })
            .collect();
        let mut r = SplitMix64::new(7);
        assert_eq!(a, (0..4).map(|_| r.next_u64()).collect::<Vec<_>>());
        assert_ne!(SplitMix64::substream(7, 0).next_u64(), SplitMix64::substream(7, 1).next_u64());
        let mut r = SplitMix64::new(1);
        let mean = (0..20000).map(|_| r.f64()).sum::<f64>() / 20000.0;
        assert!((mean - 0.5).abs() < 0.01);
    }

    #[test]
    fn golden_values() {
        // A change here changes every synthetic benchmark, random init, data order and sub-seed.
        assert_eq!(mix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(mix64(12345), 2_454_886_589_211_414_944);
        let mut r = SplitMix64::new(11);
        let mut got = Vec::new();
        for _ in 0..3 {
            got.push(r.next_u64());
            got.push(r.below_mul_shift(17) as u64);
        }
        assert_eq!(
            got,
            [5_833_679_380_957_638_813, 4, 11_769_803_791_402_734_189, 8, 3_047_264_704_176_347_588, 9]
        );
        assert_eq!(SplitMix64::new(5).next_u64(), mix64(5));
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
    }

    #[test]
    fn reductions_stay_in_range_and_unit_intervals_hold() {
        let mut r = SplitMix64::new(3);
        let (mut seen_mod, mut seen_mul) = ([false; 5], [false; 5]);
        for _ in 0..200 {
            seen_mod[r.below(5)] = true;
            seen_mul[r.below_mul_shift(5)] = true;
            let (a, b) = (r.f64(), r.f64_nonzero());
            assert!((0.0..1.0).contains(&a) && b > 0.0 && b <= 1.0);
        }
        assert!(seen_mod.iter().chain(&seen_mul).all(|&s| s));
    }
}
