//! The training loop for any method (docs/design.md §4 training recipe, §9 reliability).
//!
//! [`train`] is generic over the method's config ([`MethodConfig`]): burn's optimiser step takes
//! the module by value (`ModuleOptimizer::step<M: Module>`), so the loop needs the concrete type;
//! evaluation only calls `forward` and takes a `&dyn Forecaster`. One file per job:
//! - [`setup`]: the experiment config (preset → files → `--set`), a new run or a resume — run
//!   directory, data, model (fitted to the training split's statistics on a new run), optimiser,
//!   progress;
//! - [`step`]: one optimiser step — reseed the backend with the step's dropout seed (`seeds`),
//!   upload the batch, `forward(aux = true)`, the method's loss, a non-finite check naming the
//!   batch (`guard`), backward and AdamW with the step's learning rate (`schedule`); a method
//!   without parameters (its loss has no gradient) computes and logs its loss and is not updated;
//! - [`validate`]: the evaluation protocol on the validation split, keeping `checkpoints/best`
//!   by the lowest MPJPE;
//! - [`loggers`]: `metrics.jsonl`, TensorBoard and the progress display, written together;
//! - [`run_model`]: a trained method loaded back from its run directory;
//! - [`parallel`]: data-parallel steps on several devices (`train.device = "cuda:0,cuda:1"`)
//!   through burn-train's multi-device step.
//!
//! Every `log_every` steps a line goes to the loggers; every `checkpoint_every_steps` steps and at
//! the end of every `checkpoint_every_epochs` epochs `checkpoints/last` is written atomically;
//! validation runs every `eval_every` epochs and at the end. Data order and dropout are pure
//! functions of (seed, epoch) and (seed, step), so a resumed run reaches the weights an unbroken
//! one reaches, bit for bit on CPU with the same thread count (`crates/cli/tests/train_cli.rs`).

pub mod loggers;
pub mod parallel;
pub mod run_model;
pub mod setup;
pub mod step;
pub mod validate;

use std::path::PathBuf;
use std::time::Instant;

use datasets::window::Window;
use hands::metrics::Scores;
use models::{Exo2EgoPoseConfig, MethodConfig, ModelError};

use crate::checkpoint::CheckpointError;
use crate::config::{ConfigError, ExperimentConfig, Resolved};
use crate::data::{DataError, for_each_batch};
use crate::device::DeviceError;
use crate::forecast::ForecastError;
use crate::guard::NonFiniteLoss;
use crate::metrics_log::MetricsLogError;
use crate::progress::ProgressMode;
use crate::rundir::{RunDir, RunDirError};
use crate::seeds::EpochOrder;

pub use loggers::Loggers;
pub use run_model::{RunModel, Which, load_run_model, run_method};
pub use setup::{
    ADDED_KEYS, Session, base_experiment, check_resume_config, optimizer, parse_experiment,
    resolve_experiment, validate_experiment,
};

/// An experiment config with the `[model]` section of method config `C` (Exo2EgoPose by default).
pub type Experiment<C = Exo2EgoPoseConfig> = ExperimentConfig<C>;

/// Errors of training.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The config.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The model config or the model.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The config of `--resume` differs from the run's.
    #[error(
        "{run}: --config/--set differ from the run's config.toml ({key}); resume without them or start a new run"
    )]
    ConfigChanged {
        /// The run.
        run: PathBuf,
        /// The first differing line.
        key: String,
    },
    /// The run directory.
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    /// A checkpoint.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// Data loading.
    #[error(transparent)]
    Data(#[from] DataError),
    /// Validation: running the method on the validation split.
    #[error(transparent)]
    Forecast(#[from] ForecastError),
    /// The device.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// A non-finite loss.
    #[error(transparent)]
    NonFinite(#[from] NonFiniteLoss),
    /// A worker of data-parallel training failed.
    #[error("data-parallel training: {message}")]
    Parallel {
        /// What failed, with the shard or device.
        message: String,
    },
    /// `metrics.jsonl`.
    #[error(transparent)]
    Metrics(#[from] MetricsLogError),
    /// Other I/O (TensorBoard, plots).
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The training plots.
    #[error("writing the training plots")]
    Plot(#[from] datasets::chart::PlotError),
}

/// What [`train`] is asked to do.
#[derive(Debug, Clone)]
pub struct TrainOptions<C: MethodConfig = Exo2EgoPoseConfig> {
    /// The run directory.
    pub run: PathBuf,
    /// The resolved config (a new run needs one; with `resume` it must equal the run's).
    pub config: Option<Resolved<Experiment<C>>>,
    /// Continue the run from `checkpoints/last`.
    pub resume: bool,
    /// Progress display.
    pub progress: ProgressMode,
    /// Stop (after writing `checkpoints/last`) once this many steps ran in this call: for tests
    /// of resume, and for budgeted runs.
    pub stop_after_steps: Option<usize>,
}

/// What a training call did.
#[derive(Debug, Clone)]
pub struct TrainOutcome {
    /// The run directory.
    pub run: RunDir,
    /// Steps done in total.
    pub global_step: usize,
    /// Whether the schedule (or `train.max_steps`) was completed.
    pub finished: bool,
    /// Best validation MPJPE (mm) so far.
    pub best_val_mpjpe_mm: Option<f64>,
    /// Scores of the last validation.
    pub last_val: Option<Scores>,
    /// Wall time of this call, seconds.
    pub seconds: f64,
    /// Steps per epoch.
    pub steps_per_epoch: usize,
}

/// Loss terms in log order.
pub const TERMS: [&str; 7] =
    ["loss", "loss_pose", "loss_validity", "loss_video", "loss_frame", "loss_ego", "loss_method"];

/// The loss terms of `v` with their log names, in log order ([`TERMS`]).
pub fn named_terms(v: &models::LossValues) -> Vec<(&'static str, f64)> {
    TERMS.iter().copied().zip([v.total, v.pose, v.validity, v.video, v.frame, v.ego, v.method]).collect()
}

/// Trains (or resumes) a run of any method. See the module docs.
pub fn train<C: MethodConfig>(opts: &TrainOptions<C>) -> Result<TrainOutcome, TrainError> {
    let t0 = Instant::now();
    let mut s = Session::<C>::open(opts)?;
    let mut steps_here = 0usize;
    let mut last_val = None;
    while s.progress.epoch < s.cfg.train.epochs && !s.finished() {
        let epoch = s.progress.epoch;
        let order = EpochOrder::new(&s.plan, epoch, s.windows.len(), s.cfg.data.batch_size, false);
        let batches: Vec<Vec<Window>> = order
            .batches_from(s.progress.step_in_epoch)
            .map(|b| b.iter().map(|&i| s.windows[i]).collect())
            .collect();
        let stop_at = opts.stop_after_steps;
        let train_data = std::sync::Arc::clone(&s.train_data);
        let result =
            for_each_batch(&train_data, &batches, s.cfg.data.workers, |_, hb| -> Result<(), step::Halt> {
                if stop_at.is_some_and(|n| steps_here >= n) || s.finished() {
                    return Err(step::Halt::Stop);
                }
                s.step(epoch, &hb)?;
                steps_here += 1;
                Ok(())
            });
        match result {
            Ok(()) => {}
            Err(step::Halt::Error(e)) => return Err(e),
            // Stopped by `stop_after_steps`: keep the position and end this call.
            Err(step::Halt::Stop) if !s.finished() => {
                s.save_last()?;
                break;
            }
            // `train.max_steps` reached inside the epoch: validate and checkpoint below.
            Err(step::Halt::Stop) => {}
        }
        let epoch_done = s.progress.step_in_epoch >= s.steps_per_epoch;
        if epoch_done {
            s.progress.epoch += 1;
            s.progress.step_in_epoch = 0;
        }
        let ev = s.cfg.train.eval_every;
        if s.finished() || (epoch_done && ev > 0 && s.progress.epoch % ev == 0) {
            last_val = Some(s.validate(epoch)?);
        }
        if s.finished() || (epoch_done && s.progress.epoch % s.cfg.train.checkpoint_every_epochs == 0) {
            s.save_last()?;
        }
    }
    s.loggers.progress.finish();
    if s.finished() {
        crate::curves::write_training_plots(&s.run.plots_dir(), &s.progress.metrics, &TERMS)?;
    }
    Ok(TrainOutcome {
        global_step: s.progress.global_step,
        finished: s.finished(),
        best_val_mpjpe_mm: s.progress.best_val_mpjpe_mm,
        last_val,
        seconds: t0.elapsed().as_secs_f64(),
        steps_per_epoch: s.steps_per_epoch,
        run: s.run,
    })
}
