//! Validation during training: the evaluation protocol (`crate::evaluate`) on the validation
//! split, logged, and `checkpoints/best` kept by the lowest MPJPE.

use burn::module::Module;
use hands::metrics::Scores;
use models::MethodConfig;

use crate::evaluate::{forecast_split, score_samples};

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
        let sc = score_samples(self.cfg.data.horizon, &samples)?;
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
