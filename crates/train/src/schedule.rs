//! The learning-rate schedule of docs/design.md §4: linear warm-up over the first epoch, then cosine
//! decay from the peak (1e-4) to the final rate (5e-6) at the last step. Step-indexed and a pure
//! function of the step, so a resumed run continues exactly where it stopped.

use crate::config::ExperimentConfig;

/// Warm-up + cosine schedule over `total_steps` optimiser steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LrSchedule {
    /// Peak rate (end of warm-up).
    pub peak: f64,
    /// Rate at the last step (`total_steps − 1`) and after.
    pub final_lr: f64,
    /// Number of warm-up steps W.
    pub warmup_steps: usize,
    /// Total number of steps T.
    pub total_steps: usize,
}

impl LrSchedule {
    /// The schedule of a config for `steps_per_epoch` optimiser steps per epoch: W =
    /// round(warmup_epochs × steps_per_epoch), T = epochs × steps_per_epoch.
    pub fn from_config<M>(c: &ExperimentConfig<M>, steps_per_epoch: usize) -> Self {
        let total_steps = c.train.epochs * steps_per_epoch;
        let warmup = (c.optim.warmup_epochs * steps_per_epoch as f64).round() as usize;
        LrSchedule {
            peak: c.optim.lr,
            final_lr: c.optim.final_lr,
            warmup_steps: warmup.min(total_steps),
            total_steps,
        }
    }

    /// The rate of step `step` (0-based).
    ///
    /// - warm-up, `step < W`: `peak · (step + 1) / W` (the last warm-up step reaches the peak);
    /// - decay, `W ≤ step < T`: `final + (peak − final) · ½(1 + cos(π p))` with
    ///   `p = (step − W) / (T − W − 1)`, so step W has the peak and step T − 1 the final rate;
    /// - `step ≥ T`: the final rate.
    pub fn lr(&self, step: usize) -> f64 {
        let (w, t) = (self.warmup_steps, self.total_steps);
        if step < w {
            return self.peak * (step + 1) as f64 / w as f64;
        }
        if step >= t {
            return self.final_lr;
        }
        let span = t.saturating_sub(w + 1);
        let p = if span == 0 { 1.0 } else { (step - w) as f64 / span as f64 };
        self.final_lr + (self.peak - self.final_lr) * 0.5 * (1.0 + (std::f64::consts::PI * p).cos())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) {
        assert!((a - b).abs() <= 1e-15 + 1e-12 * b.abs(), "{a} != {b}");
    }

    #[test]
    fn paper_schedule_key_points() {
        // 20 epochs of 100 steps, 1 warm-up epoch, 1e-4 → 5e-6.
        let s = LrSchedule { peak: 1e-4, final_lr: 5e-6, warmup_steps: 100, total_steps: 2000 };
        close(s.lr(0), 1e-6);
        close(s.lr(49), 0.5e-4);
        close(s.lr(99), 1e-4);
        close(s.lr(100), 1e-4);
        // Half-way through the decay (p = 0.5): the mean of peak and final.
        let mid = 100 + (2000 - 101) / 2; // p = 949.5/1899 is not exact; use an exact midpoint below
        assert!(s.lr(mid) < 1e-4 && s.lr(mid) > 5e-6);
        let s2 = LrSchedule { peak: 1e-4, final_lr: 5e-6, warmup_steps: 100, total_steps: 301 };
        close(s2.lr(200), (1e-4 + 5e-6) / 2.0);
        close(s.lr(1999), 5e-6);
        close(s.lr(5000), 5e-6);
    }

    #[test]
    fn decay_is_monotone_and_warmup_increases() {
        let s = LrSchedule { peak: 3e-4, final_lr: 1e-5, warmup_steps: 10, total_steps: 200 };
        for k in 1..10 {
            assert!(s.lr(k) > s.lr(k - 1));
        }
        for k in 11..200 {
            assert!(s.lr(k) <= s.lr(k - 1), "step {k}");
        }
    }

    #[test]
    fn from_config_counts_steps() {
        let c = ExperimentConfig::paper(());
        let s = LrSchedule::from_config(&c, 50);
        assert_eq!((s.warmup_steps, s.total_steps), (50, 1000));
        assert_eq!((s.peak, s.final_lr), (1e-4, 5e-6));
        let t = LrSchedule::from_config(&ExperimentConfig::tiny(()), 10);
        assert_eq!((t.warmup_steps, t.total_steps), (3, 30));
    }

    #[test]
    fn degenerate_schedules_do_not_divide_by_zero() {
        let s = LrSchedule { peak: 1e-3, final_lr: 1e-5, warmup_steps: 0, total_steps: 1 };
        close(s.lr(0), 1e-5);
        let s = LrSchedule { peak: 1e-3, final_lr: 1e-5, warmup_steps: 0, total_steps: 2 };
        close(s.lr(0), 1e-3);
        close(s.lr(1), 1e-5);
        assert!(s.lr(0).is_finite());
    }
}
