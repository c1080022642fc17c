//! A small deterministic random number generator (SplitMix64), so that the same seed gives the
//! same benchmark bytes on every platform and with every dependency version.

/// SplitMix64 (Steele, Lea, Flood 2014): 64-bit state, passes BigCrush, trivially seedable.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
}

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Rng { state: seed }
    }

    /// A generator for sub-stream `stream` of `seed` (e.g. one per episode).
    pub fn substream(seed: u64, stream: u64) -> Self {
        let mut r = Rng::new(seed ^ stream.wrapping_mul(0xA24B_AED4_963E_E407));
        r.next_u64();
        Rng::new(r.next_u64() ^ stream)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.f64()
    }

    /// Uniform integer in [0, n).
    ///
    /// # Panics
    /// If `n == 0`.
    pub fn below(&mut self, n: usize) -> usize {
        assert!(n > 0, "Rng::below(0)");
        (self.next_u64() % n as u64) as usize
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.f64() < p
    }

    /// A standard normal sample (Box–Muller).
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

/// Smooth 1-D noise: a sum of sinusoids with random frequencies in `[f_lo, f_hi]` Hz and phases,
/// of unit RMS amplitude. Used for tremor, head sway and camera shake.
#[derive(Debug, Clone)]
pub struct Smooth {
    parts: Vec<(f64, f64, f64)>,
}

impl Smooth {
    /// Draws a noise function with `n` components.
    pub fn new(rng: &mut Rng, n: usize, f_lo: f64, f_hi: f64) -> Self {
        let amp = (2.0 / n as f64).sqrt();
        let parts = (0..n)
            .map(|_| {
                (std::f64::consts::TAU * rng.range(f_lo, f_hi), rng.range(0.0, std::f64::consts::TAU), amp)
            })
            .collect();
        Smooth { parts }
    }

    /// The value at time `t` seconds.
    pub fn at(&self, t: f64) -> f64 {
        self.parts.iter().map(|(w, p, a)| a * (w * t + p).sin()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream_and_streams_differ() {
        let a: Vec<u64> = (0..4)
            .map({
                let mut r = Rng::new(7);
                move |_| r.next_u64()
            })
            .collect();
        let mut r = Rng::new(7);
        assert_eq!(a, (0..4).map(|_| r.next_u64()).collect::<Vec<_>>());
        assert_ne!(Rng::substream(7, 0).next_u64(), Rng::substream(7, 1).next_u64());
        let mut r = Rng::new(1);
        let mean = (0..20000).map(|_| r.f64()).sum::<f64>() / 20000.0;
        assert!((mean - 0.5).abs() < 0.01);
    }
}
