//! Everything a training run reports, written together: `metrics.jsonl` (the record kept in the
//! checkpoint for resume), TensorBoard scalars under `<split>/<name>`, and the progress display.

use std::path::{Path, PathBuf};

use crate::checkpoint::TrainProgress;
use crate::metrics_log::{MetricsLog, MetricsRecord};
use crate::progress::{Progress, ProgressMode};
use crate::tensorboard::EventWriter;

use super::TrainError;

/// The run's three outputs of a logged value.
pub struct Loggers {
    metrics: MetricsLog,
    tensorboard: EventWriter,
    /// The progress display (bar, lines or quiet).
    pub progress: Progress,
}

impl Loggers {
    /// Opens the loggers of a run: `metrics.jsonl` rewritten to the records of `progress` (so a
    /// resumed run has exactly the lines an unbroken run has up to its checkpoint), a new
    /// TensorBoard event file in `tb_dir`, and a display starting at the progress' step.
    pub fn open(
        metrics_path: &Path,
        tb_dir: &Path,
        mode: ProgressMode,
        progress: &TrainProgress,
        total_steps: usize,
        log_every: usize,
    ) -> Result<Self, TrainError> {
        let metrics = MetricsLog::restart_from(metrics_path, &progress.metrics)?;
        let tensorboard = EventWriter::create(tb_dir).map_err(|source| io(tb_dir, source))?;
        let progress = Progress::new(mode, progress.global_step as u64, total_steps as u64, log_every as u64);
        Ok(Loggers { metrics, tensorboard, progress })
    }

    /// Logs `values` of `split` (`train`, `val`) at `step`: a `metrics.jsonl` line (also kept in
    /// `progress.metrics`, which the checkpoint stores) and TensorBoard scalars `split/name`.
    pub fn record(
        &mut self,
        progress: &mut TrainProgress,
        epoch: usize,
        split: &str,
        values: &[(&str, f64)],
    ) -> Result<(), TrainError> {
        let step = progress.global_step as u64;
        let rec = MetricsRecord::new(step, epoch as u64, split, values);
        self.metrics.append(&rec)?;
        progress.metrics.push(rec);
        let tags: Vec<(String, f32)> =
            values.iter().map(|(k, x)| (format!("{split}/{k}"), *x as f32)).collect();
        let tags: Vec<(&str, f32)> = tags.iter().map(|(k, x)| (k.as_str(), *x)).collect();
        let path = self.tensorboard.path().to_path_buf();
        self.tensorboard.scalars(step, &tags).map_err(|source| io(&path, source))
    }

    /// Prints a line above the progress display.
    pub fn println(&self, line: &str) {
        self.progress.println(line);
    }
}

fn io(path: &Path, source: std::io::Error) -> TrainError {
    TrainError::Io { path: PathBuf::from(path), source }
}
