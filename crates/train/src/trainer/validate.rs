//! Validation during training: the evaluation protocol (`crate::forecast::forecast_split`) on the
//! validation split, scored with `hands::metrics` (the paper's figures only; the breakdowns of
//! `eval` are not needed to pick a checkpoint), logged, and `checkpoints/best` kept by the lowest
//! MPJPE.

use burn::module::Module;
use hands::metrics::{ForecastSample, MetricsAccumulator, Scores};
use models::MethodConfig;

use crate::forecast::{ForecastError, forecast_split};

use super::{Session, TrainError};

/// Windows per forward pass during validation.
const VAL_BATCH: usize = 64;

impl<C: MethodConfig> Session<C> {
    /// Validates the current model (without autodiff), logs the scores of `epoch` and writes
    /// `checkpoints/best` when MPJPE improved (and `train.keep_best` is on).
    pub fn validate(&mut self, epoch: usize) -> Result<Scores, TrainError> {
        let valid = self.model().valid();
        let samples =
            forecast_split(&valid, &self.val_data, &self.base_device, VAL_BATCH, self.cfg.data.workers)?;
        let sc = score_samples(self.cfg.horizon(), &samples)?;
        let m = sc.mpjpe_mm.unwrap_or(f64::INFINITY);
        let vals = [
            ("mpjpe_mm", m),
            ("mpjve_mm", sc.mpjve_mm.unwrap_or(f64::NAN)),
            ("mpjpe_abs_mm", sc.mpjpe_abs_mm.unwrap_or(f64::NAN)),
            ("final_mm", sc.final_mm.unwrap_or(f64::NAN)),
        ];
        self.loggers.record(&mut self.progress, epoch, "val", &vals)?;
        self.loggers.println(&format!(
            "epoch {} step {}: val MPJPE {:.2} mm, MPJVE {:.2} mm ({} samples)",
            epoch + 1,
            self.progress.global_step,
            m,
            sc.mpjve_mm.unwrap_or(f64::NAN),
            sc.samples
        ));
        let better = self.progress.best_val_mpjpe_mm.is_none_or(|b| m < b);
        if better && self.cfg.train.keep_best {
            self.progress.best_val_mpjpe_mm = Some(m);
            self.progress.best_step = Some(self.progress.global_step);
            self.save_best()?;
        }
        Ok(sc)
    }
}

/// Scores forecasts with the fixed metrics (`hands::metrics`); a sample whose horizon is not
/// `horizon` is an error naming it.
fn score_samples(horizon: usize, samples: &[ForecastSample]) -> Result<Scores, ForecastError> {
    let mut acc = MetricsAccumulator::new(horizon);
    for (i, s) in samples.iter().enumerate() {
        acc.add_sample(s).map_err(|e| ForecastError::Output {
            method: format!("sample {i} (episode {} t {})", s.episode, s.t),
            message: e.to_string(),
        })?;
    }
    Ok(acc.finish())
}
