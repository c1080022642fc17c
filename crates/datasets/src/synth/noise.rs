//! Smooth noise for the synthetic benchmark (tremor, head sway, camera shake), drawn from the
//! workspace generator [`util::rng::SplitMix64`].

use util::rng::SplitMix64;

/// Smooth 1-D noise: a sum of sinusoids with random frequencies in `[f_lo, f_hi]` Hz and phases,
/// of unit RMS amplitude. Used for tremor, head sway and camera shake.
#[derive(Debug, Clone)]
pub struct Smooth {
    parts: Vec<(f64, f64, f64)>,
}

impl Smooth {
    /// Draws a noise function with `n` components.
    pub fn new(rng: &mut SplitMix64, n: usize, f_lo: f64, f_hi: f64) -> Self {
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
