//! Progress display: a progress bar with the loss terms, samples/s and the ETA on a terminal
//! (indicatif, drawn on stderr), plain log lines on stdout when stdout is not a terminal (CI,
//! `nohup ... > train.log`).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// How progress is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProgressMode {
    /// A live bar (terminals).
    Bar,
    /// One line every `log_every` steps.
    Lines,
    /// Nothing.
    Quiet,
}

impl ProgressMode {
    /// `Bar` when stdout is a terminal, else `Lines`.
    pub fn auto() -> Self {
        if std::io::stdout().is_terminal() { ProgressMode::Bar } else { ProgressMode::Lines }
    }
}

/// Shows the progress of a run of `total_steps` optimiser steps.
#[derive(Debug)]
pub struct Progress {
    mode: ProgressMode,
    bar: Option<ProgressBar>,
    total: u64,
    log_every: u64,
    start_step: u64,
    started: Instant,
    samples: u64,
}

/// Formats a duration as `1h02m`, `3m07s` or `42s`.
pub fn format_duration(d: Duration) -> String {
    let s = d.as_secs();
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, s % 3600 / 60)
    } else if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

/// Formats loss terms as `loss 0.1234 pose 0.1000 va 0.0234`.
pub fn format_terms(terms: &[(&str, f64)]) -> String {
    terms.iter().map(|(k, v)| format!("{k} {v:.4}")).collect::<Vec<_>>().join(" ")
}

impl Progress {
    /// Starts the display at `start_step` (non-zero when resuming) of `total_steps`.
    pub fn new(mode: ProgressMode, start_step: u64, total_steps: u64, log_every: u64) -> Self {
        let bar = (mode == ProgressMode::Bar).then(|| {
            let b = ProgressBar::with_draw_target(Some(total_steps), ProgressDrawTarget::stderr());
            let style = ProgressStyle::with_template("{bar:30} {pos}/{len} {msg} ETA {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar());
            b.set_style(style);
            b.set_position(start_step);
            b
        });
        Progress {
            mode,
            bar,
            total: total_steps,
            log_every: log_every.max(1),
            start_step,
            started: Instant::now(),
            samples: 0,
        }
    }

    /// Reports that step `step` (1-based count of steps done) finished after `batch` samples, in
    /// `epoch` (0-based) of `epochs`, with loss terms `terms` and learning rate `lr`.
    pub fn step(
        &mut self,
        step: u64,
        epoch: usize,
        epochs: usize,
        batch: usize,
        lr: f64,
        terms: &[(&str, f64)],
    ) {
        self.samples += batch as u64;
        let elapsed = self.started.elapsed().as_secs_f64().max(1e-9);
        let rate = self.samples as f64 / elapsed;
        let done_here = step.saturating_sub(self.start_step).max(1) as f64;
        let eta = Duration::from_secs_f64(elapsed / done_here * self.total.saturating_sub(step) as f64);
        let msg =
            format!("epoch {}/{epochs} {} lr {lr:.2e} {rate:.1} samples/s", epoch + 1, format_terms(terms));
        match self.mode {
            ProgressMode::Bar => {
                if let Some(b) = &self.bar {
                    b.set_position(step);
                    b.set_message(msg);
                }
            }
            ProgressMode::Lines => {
                if step.is_multiple_of(self.log_every) || step == self.total {
                    println!("step {step}/{} {msg} ETA {}", self.total, format_duration(eta));
                }
            }
            ProgressMode::Quiet => {}
        }
    }

    /// Prints a line (above the bar on a terminal).
    pub fn println(&self, line: &str) {
        match (&self.bar, self.mode) {
            (Some(b), _) => b.println(line),
            (None, ProgressMode::Quiet) => {}
            (None, _) => println!("{line}"),
        }
    }

    /// Ends the display.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_and_terms_format() {
        assert_eq!(format_duration(Duration::from_secs(42)), "42s");
        assert_eq!(format_duration(Duration::from_secs(187)), "3m07s");
        assert_eq!(format_duration(Duration::from_secs(3720)), "1h02m");
        assert_eq!(format_terms(&[("loss", 0.12345), ("pose", 1.0)]), "loss 0.1235 pose 1.0000");
    }

    #[test]
    fn quiet_progress_accepts_steps() {
        let mut p = Progress::new(ProgressMode::Quiet, 3, 10, 2);
        p.step(4, 0, 2, 8, 1e-4, &[("loss", 1.0)]);
        assert_eq!(p.samples, 8);
        p.finish();
    }
}
