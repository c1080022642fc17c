//! The training loop (issue 5, item 3; DESIGN.md §4 recipe, §9 reliability) for Exo2EgoPose.
//!
//! One step: reseed the backend with the step's dropout seed (`seeds`), build the batch (host
//! threads, `data`), `forward(aux = true)` through the model's observation-only split backbone
//! (DESIGN.md §8: the `Forecaster::forward` of `models::Exo2EgoPose` is the fast path), the
//! model's loss, a non-finite check naming the batch (`guard`), backward, AdamW with the
//! step's learning rate (`schedule`). Every `log_every` steps a line goes to the progress display,
//! `metrics.jsonl` and TensorBoard; every `checkpoint_every_steps` steps and at the end of every
//! `checkpoint_every_epochs` epochs `checkpoints/last` is written atomically; validation runs
//! every `eval_every` epochs (the evaluation protocol of `evaluate` on the validation split) and
//! keeps `checkpoints/best` by the lowest MPJPE.
//!
//! Resume (`--resume`): the run's `config.toml` is the config, `checkpoints/last` gives model,
//! optimiser and [`TrainProgress`]; data order and dropout are pure functions of (seed, epoch)
//! and (seed, step), so a resumed run reaches the weights an uninterrupted one reaches, bit for
//! bit on CPU with the same thread count (tested in `tests/resume.rs`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::Device;
use datasets::window::Window;
use hands::metrics::Scores;
use models::{Exo2EgoPose, Exo2EgoPoseConfig, Forecaster, ModelError};

use crate::checkpoint::{
    CheckpointError, TrainProgress, WeightsIo, load_checkpoint, read_checkpoint_state, save_checkpoint,
};
use crate::config::{ConfigError, ExperimentConfig, Layer, Resolved, resolve};
use crate::data::{DataError, Dims, FeatureSource, SplitData, for_each_batch, open_benchmark};
use crate::device::{DeviceError, DeviceSpec};
use crate::evaluate::{EvalError, forecast_split, score_samples};
use crate::guard::{BatchId, NonFiniteLoss, check_losses};
use crate::metrics_log::{MetricsLog, MetricsLogError, MetricsRecord};
use crate::progress::{Progress, ProgressMode};
use crate::rundir::{ResumeEntry, RunDir, RunDirError, RunMeta, git_commit, utc_now};
use crate::schedule::LrSchedule;
use crate::seeds::{EpochOrder, SeedPlan};
use crate::tensorboard::EventWriter;

/// The experiment config with the Exo2EgoPose model section.
pub type Experiment = ExperimentConfig<Exo2EgoPoseConfig>;

/// Errors of training.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The config.
    #[error("config: {0}")]
    Config(#[from] ConfigError),
    /// The model config or the model.
    #[error("model: {0}")]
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
    #[error("{0}")]
    RunDir(#[from] RunDirError),
    /// A checkpoint.
    #[error("{0}")]
    Checkpoint(#[from] CheckpointError),
    /// Data loading.
    #[error("{0}")]
    Data(#[from] DataError),
    /// Validation.
    #[error("{0}")]
    Eval(#[from] EvalError),
    /// The device.
    #[error("{0}")]
    Device(#[from] DeviceError),
    /// A non-finite loss.
    #[error("{0}")]
    NonFinite(#[from] NonFiniteLoss),
    /// `metrics.jsonl`.
    #[error("{0}")]
    Metrics(#[from] MetricsLogError),
    /// Other I/O (TensorBoard, plots).
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

/// The base config of a preset name: `paper`, `tiny`, or a model preset with a Table 2 row
/// (`tiny-no-gmm`: the `tiny` training recipe with the `tiny-no-gmm` model).
pub fn base_experiment(preset: &str) -> Result<Experiment, TrainError> {
    let size = preset.split_once('-').map_or(preset, |(s, _)| s);
    let model = Exo2EgoPoseConfig::preset(preset)?;
    let mut e = ExperimentConfig::preset(size, model)?;
    e.preset = preset.to_string();
    Ok(e)
}

/// Checks an experiment beyond the per-section checks: model validity and that the data window
/// and horizon are the model's.
pub fn validate_experiment(e: &Experiment) -> Result<(), TrainError> {
    e.validate()?;
    e.model.validate()?;
    if e.data.window != e.model.seq_len || e.data.horizon != e.model.horizon {
        return Err(ConfigError::Invalid {
            key: "data.window".into(),
            message: format!(
                "data.window = {} and data.horizon = {} must equal model.seq_len = {} and model.horizon = {}",
                e.data.window, e.data.horizon, e.model.seq_len, e.model.horizon
            ),
        }
        .into());
    }
    Ok(())
}

/// Preset → layers (files, `--set`) → validated experiment.
pub fn resolve_experiment(preset: &str, layers: &[Layer]) -> Result<Resolved<Experiment>, TrainError> {
    let base = base_experiment(preset)?;
    let r = resolve(&base, layers)?;
    validate_experiment(&r.config)?;
    Ok(r)
}

/// Parses a run's `config.toml`.
pub fn parse_experiment(text: &str, origin: &Path) -> Result<Experiment, TrainError> {
    let e: Experiment = toml::from_str(text).map_err(|e| ConfigError::Deserialize {
        message: format!("{}: {}", origin.display(), e.message()),
    })?;
    validate_experiment(&e)?;
    Ok(e)
}

/// Model weights through `models::checkpoint` (PyTorch-style names, config in the metadata).
#[derive(Debug, Clone, Copy, Default)]
pub struct ModelWeights;

impl WeightsIo<Exo2EgoPose> for ModelWeights {
    fn save(&self, model: &Exo2EgoPose, path: &Path) -> Result<(), String> {
        models::checkpoint::save(model, path).map_err(|e| e.to_string())
    }
    fn load(&self, model: Exo2EgoPose, path: &Path) -> Result<Exo2EgoPose, String> {
        models::checkpoint::load(model, path).map_err(|e| e.to_string())
    }
}

/// AdamW of the config (DESIGN.md §4: weight decay 1e-4; clipping optional). burn's norm
/// clipping applies per parameter tensor.
pub fn optimizer(e: &Experiment) -> ModuleOptimizer {
    let o = &e.optim;
    AdamWConfig::new()
        .with_beta_1(o.beta1 as f32)
        .with_beta_2(o.beta2 as f32)
        .with_epsilon(o.eps as f32)
        .with_weight_decay(o.weight_decay as f32)
        .with_grad_clipping(
            (o.grad_clip_norm > 0.0).then_some(GradientClippingConfig::Norm(o.grad_clip_norm as f32)),
        )
        .init()
}

/// What [`train`] is asked to do.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// The run directory.
    pub run: PathBuf,
    /// The resolved config (a new run needs one; with `resume` it must equal the run's).
    pub config: Option<Resolved<Experiment>>,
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

enum Halt {
    Error(TrainError),
    Stop,
}
impl From<DataError> for Halt {
    fn from(e: DataError) -> Self {
        Halt::Error(e.into())
    }
}
impl<T: Into<TrainError>> From<Wrap<T>> for Halt {
    fn from(w: Wrap<T>) -> Self {
        Halt::Error(w.0.into())
    }
}
struct Wrap<T>(T);

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |e| TrainError::Io { path: path.to_path_buf(), message: e.to_string() }
}

/// Loss terms in log order.
const TERMS: [&str; 6] = ["loss", "loss_pose", "loss_validity", "loss_video", "loss_frame", "loss_ego"];

/// Trains (or resumes) a run. See the module docs.
pub fn train(opts: &TrainOptions) -> Result<TrainOutcome, TrainError> {
    let t0 = Instant::now();
    // Config (and, for a resume, the run directory).
    let (existing, cfg, cfg_text) = if opts.resume {
        let rd = RunDir::open_existing(&opts.run)?;
        let text = rd.read_config()?;
        if let Some(r) = &opts.config {
            if r.toml != text {
                let key = r
                    .toml
                    .lines()
                    .zip(text.lines())
                    .find(|(a, b)| a != b)
                    .map_or_else(|| "length".to_string(), |(a, b)| format!("given `{a}`, run has `{b}`"));
                return Err(TrainError::ConfigChanged { run: opts.run.clone(), key });
            }
        }
        let cfg = parse_experiment(&text, &rd.config_path())?;
        (Some(rd), cfg, text)
    } else {
        let r = opts.config.clone().ok_or_else(|| ConfigError::Invalid {
            key: "config".into(),
            message: "a new run needs a config".into(),
        })?;
        if RunDir::at(&opts.run).config_path().exists() {
            return Err(RunDirError::Exists { path: opts.run.clone() }.into());
        }
        (None, r.config, r.toml)
    };
    let spec: DeviceSpec = cfg.train.device.parse()?;
    let base_device = spec.device()?;
    let device = base_device.clone().autodiff();

    // Data (checked before a new run directory is made, so a bad start leaves nothing behind).
    let bench_dir = PathBuf::from(&cfg.data.benchmark);
    let bench = open_benchmark(&bench_dir)?;
    let source = FeatureSource::from_config(&cfg.data.features, &bench_dir);
    let dims = Dims::of(&cfg.model);
    let train_data = SplitData::load(&bench, &cfg.data.train_split, &source, dims)?;
    let val_data = SplitData::load(&bench, &cfg.data.val_split, &source, dims)?;
    let rd = match existing {
        Some(rd) => rd,
        None => {
            let rd = RunDir::create(&opts.run)?;
            rd.write_config(&cfg_text)?;
            rd.write_meta(&RunMeta::collect(cfg.seed, &cfg.train.device, &bench_dir))?;
            rd
        }
    };
    let windows = train_data.training_windows();
    let plan = SeedPlan::new(cfg.seed);
    let bs = cfg.data.batch_size;
    let steps_per_epoch = EpochOrder::new(&plan, 0, windows.len(), bs, false).num_batches();
    let sched = LrSchedule::from_config(&cfg, steps_per_epoch);
    let total_steps =
        if cfg.train.max_steps > 0 { sched.total_steps.min(cfg.train.max_steps) } else { sched.total_steps };

    // Model, optimiser, progress.
    let last_dir = rd.last_checkpoint();
    let fresh = |d: &Device| -> Result<Exo2EgoPose, TrainError> {
        d.seed(plan.init());
        Ok(cfg.model.init(d)?)
    };
    let have_ckpt = opts.resume && read_checkpoint_state(&last_dir).is_ok();
    let (model, mut opt, mut progress, mut log) = if have_ckpt {
        let l = load_checkpoint(&last_dir, fresh(&device)?, optimizer(&cfg), &ModelWeights)?;
        let log = MetricsLog::restart_from(&rd.metrics_path(), &l.progress.metrics)?;
        let mut meta = rd.read_meta()?;
        meta.resumes.push(ResumeEntry {
            at_utc: utc_now(),
            from_step: l.progress.global_step as u64,
            git_commit: git_commit(),
        });
        rd.write_meta(&meta)?;
        (l.model, l.optimizer, l.progress, log)
    } else {
        let log = MetricsLog::restart_from(&rd.metrics_path(), &[])?;
        (fresh(&device)?, optimizer(&cfg), TrainProgress::start(cfg.seed), log)
    };
    let mut tb = EventWriter::create(&rd.tb_dir()).map_err(io_err(&rd.tb_dir()))?;
    let mut bar = Progress::new(
        opts.progress,
        progress.global_step as u64,
        total_steps as u64,
        cfg.train.log_every as u64,
    );
    bar.println(&format!(
        "{}: {} train windows, {} steps/epoch, {} epochs, {} steps{}; {} parameters",
        rd.root().display(),
        windows.len(),
        steps_per_epoch,
        cfg.train.epochs,
        total_steps,
        if have_ckpt { format!(", resuming at step {}", progress.global_step) } else { String::new() },
        model.num_params()
    ));

    let mut slot = Some(model);
    let mut steps_here = 0usize;
    let mut last_val = None;
    let mut finished = progress.global_step >= total_steps;
    let mut window_labels_time = Instant::now();
    let ck_steps = cfg.train.checkpoint_every_steps;
    let save_last = |m: &Exo2EgoPose, o: &ModuleOptimizer, p: &TrainProgress| -> Result<(), TrainError> {
        save_checkpoint(&last_dir, m, o, &ModelWeights, p, &cfg_text)?;
        Ok(())
    };

    'epochs: while progress.epoch < cfg.train.epochs && !finished {
        let epoch = progress.epoch;
        let order = EpochOrder::new(&plan, epoch, windows.len(), bs, false);
        let batches: Vec<Vec<Window>> = order
            .batches_from(progress.step_in_epoch)
            .map(|b| b.iter().map(|&i| windows[i]).collect())
            .collect();
        let result = for_each_batch(&train_data, &batches, cfg.data.workers, |_, hb| -> Result<(), Halt> {
            if opts.stop_after_steps.is_some_and(|n| steps_here >= n) || progress.global_step >= total_steps {
                return Err(Halt::Stop);
            }
            let step = progress.global_step;
            device.seed(plan.dropout(step));
            let batch = hb.to_batch(&device);
            let Some(model) = slot.take() else { unreachable!("the model is put back after every step") };
            let out = model.forward(&batch.inputs, true).map_err(Wrap)?;
            let rep = model.loss(&batch, &out).map_err(Wrap)?;
            let v = rep.values();
            let terms = [v.total, v.pose, v.validity, v.video, v.frame, v.ego];
            let named: Vec<(&str, f64)> = TERMS.iter().copied().zip(terms).collect();
            let id = BatchId { epoch, batch: progress.step_in_epoch, step, windows: hb.labels.clone() };
            check_losses(&named, &id).map_err(Wrap)?;
            let grads = GradientsParams::from_grads(rep.total.backward(), &model);
            let lr = sched.lr(step);
            slot = Some(opt.step(lr, model, grads));
            progress.global_step += 1;
            progress.step_in_epoch += 1;
            steps_here += 1;
            bar.step(progress.global_step as u64, epoch, cfg.train.epochs, hb.batch, lr, &named);
            if progress.global_step % cfg.train.log_every.max(1) == 0 || progress.global_step == total_steps {
                let secs = window_labels_time.elapsed().as_secs_f64().max(1e-9);
                window_labels_time = Instant::now();
                let mut vals = named.clone();
                vals.push(("lr", lr));
                vals.push(("samples_per_s", (cfg.train.log_every.max(1) * bs) as f64 / secs));
                let rec = MetricsRecord::new(progress.global_step as u64, epoch as u64, "train", &vals);
                log.append(&rec).map_err(Wrap)?;
                progress.metrics.push(rec);
                let tbv: Vec<(String, f32)> =
                    vals.iter().map(|(k, x)| (format!("train/{k}"), *x as f32)).collect();
                let tbr: Vec<(&str, f32)> = tbv.iter().map(|(k, x)| (k.as_str(), *x)).collect();
                tb.scalars(progress.global_step as u64, &tbr).map_err(|e| {
                    Wrap(TrainError::Io { path: tb.path().to_path_buf(), message: e.to_string() })
                })?;
            }
            if ck_steps > 0 && progress.global_step % ck_steps == 0 {
                if let Some(m) = &slot {
                    save_last(m, &opt, &progress).map_err(Wrap)?;
                }
            }
            Ok(())
        });
        match result {
            Ok(()) => {}
            Err(Halt::Error(e)) => return Err(e),
            Err(Halt::Stop) => {
                if progress.global_step >= total_steps {
                    finished = true;
                    // max_steps reached inside the epoch: validate and checkpoint below.
                } else {
                    if let Some(m) = &slot {
                        save_last(m, &opt, &progress)?;
                    }
                    break 'epochs;
                }
            }
        }
        let epoch_done = progress.step_in_epoch >= steps_per_epoch;
        if epoch_done {
            progress.epoch += 1;
            progress.step_in_epoch = 0;
        }
        if progress.global_step >= total_steps {
            finished = true;
        }
        let Some(model) = &slot else { unreachable!("the model is put back after every step") };
        let ev = cfg.train.eval_every;
        if finished || (epoch_done && ev > 0 && progress.epoch % ev == 0) {
            let valid = model.valid();
            let samples = forecast_split(&valid, &val_data, &base_device, 64, cfg.data.workers)?;
            let sc = score_samples(cfg.data.horizon, &samples);
            let m = sc.mpjpe_mm.unwrap_or(f64::INFINITY);
            let vals = [
                ("mpjpe_mm", m),
                ("mpjve_mm", sc.mpjve_mm.unwrap_or(f64::NAN)),
                ("mpjpe_abs_mm", sc.mpjpe_abs_mm.unwrap_or(f64::NAN)),
                ("final_mm", sc.final_mm.unwrap_or(f64::NAN)),
            ];
            let rec = MetricsRecord::new(progress.global_step as u64, epoch as u64, "val", &vals);
            log.append(&rec)?;
            progress.metrics.push(rec);
            let tbr: Vec<(String, f32)> = vals.iter().map(|(k, x)| (format!("val/{k}"), *x as f32)).collect();
            let tbr: Vec<(&str, f32)> = tbr.iter().map(|(k, x)| (k.as_str(), *x)).collect();
            tb.scalars(progress.global_step as u64, &tbr).map_err(io_err(&rd.tb_dir()))?;
            bar.println(&format!(
                "epoch {} step {}: val MPJPE {:.2} mm, MPJVE {:.2} mm ({} samples)",
                epoch + 1,
                progress.global_step,
                m,
                sc.mpjve_mm.unwrap_or(f64::NAN),
                sc.samples
            ));
            let better = progress.best_val_mpjpe_mm.is_none_or(|b| m < b);
            if better && cfg.train.keep_best {
                progress.best_val_mpjpe_mm = Some(m);
                progress.best_step = Some(progress.global_step);
                save_checkpoint(&rd.best_checkpoint(), model, &opt, &ModelWeights, &progress, &cfg_text)?;
            }
            last_val = Some(sc);
        }
        if finished || (epoch_done && progress.epoch % cfg.train.checkpoint_every_epochs == 0) {
            save_last(model, &opt, &progress)?;
        }
    }
    bar.finish();
    if finished {
        let _ = crate::plot::write_training_plots(&rd.plots_dir(), &progress.metrics, &TERMS[..3]);
    }
    Ok(TrainOutcome {
        run: rd,
        global_step: progress.global_step,
        finished,
        best_val_mpjpe_mm: progress.best_val_mpjpe_mm,
        last_val,
        seconds: t0.elapsed().as_secs_f64(),
        steps_per_epoch,
    })
}

/// Which checkpoint of a run to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    /// `checkpoints/best` if it exists, else `last`.
    Best,
    /// `checkpoints/last`.
    Last,
}

/// A trained model loaded from a run, for evaluation and forecasting (no autodiff).
pub struct RunModel {
    /// The run.
    pub run: RunDir,
    /// Its config.
    pub config: Experiment,
    /// The model.
    pub model: Exo2EgoPose,
    /// The checkpoint directory used.
    pub checkpoint: PathBuf,
    /// Step of that checkpoint.
    pub step: usize,
    /// The device the model is on.
    pub device: Device,
}

/// Loads `which` checkpoint of the run at `run` onto `device` (after checking its hashes).
pub fn load_run_model(run: &Path, which: Which, device: &Device) -> Result<RunModel, TrainError> {
    let rd = RunDir::open_existing(run)?;
    let text = rd.read_config()?;
    let config = parse_experiment(&text, &rd.config_path())?;
    let dir = match which {
        Which::Best if read_checkpoint_state(&rd.best_checkpoint()).is_ok() => rd.best_checkpoint(),
        _ => rd.last_checkpoint(),
    };
    let state = read_checkpoint_state(&dir)?;
    let model_file = dir.join("model.safetensors");
    if let Some(h) = state.files.get("model.safetensors") {
        let now = datasets::fsio::sha256_file(&model_file).map_err(io_err(&model_file))?;
        if &now != h {
            return Err(CheckpointError::Hash { path: model_file }.into());
        }
    }
    device.seed(0);
    let model = models::checkpoint::load(config.model.init(device)?, &model_file)?;
    Ok(RunModel {
        run: rd,
        config,
        model,
        checkpoint: dir,
        step: state.progress.global_step,
        device: device.clone(),
    })
}
