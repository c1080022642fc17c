//! Setting a run up: the experiment config, a new run directory or a resume from
//! `checkpoints/last`, the data, the model, the optimiser and the loggers ([`Session::open`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::tensor::Device;
use datasets::window::Window;
use models::{Method, MethodConfig};

use crate::adamw::AdamW;
use crate::checkpoint::{TrainProgress, WeightsIo, load_checkpoint, read_checkpoint_state, save_checkpoint};
use crate::config::{ConfigError, ExperimentConfig, Layer, Resolved, lookup, resolve};
use crate::data::{Dims, FeatureSource, SplitData, open_benchmark};
use crate::device::{DeviceSpec, parse_devices};
use crate::rundir::{ResumeEntry, RunDir, RunDirError, RunMeta, git_commit, utc_now};
use crate::schedule::LrSchedule;
use crate::seeds::{EpochOrder, SeedPlan};

use super::parallel::DataParallel;
use super::{Experiment, Loggers, TrainError, TrainOptions};

/// The base config of a preset name: `paper`, `tiny`, or a method preset with a row
/// (`tiny-no-gmm`: the `tiny` training recipe with the `tiny-no-gmm` model).
pub fn base_experiment<C: MethodConfig>(preset: &str) -> Result<Experiment<C>, TrainError> {
    let size = crate::bench::preset_size(preset);
    let model = C::preset(preset)?;
    let mut e = ExperimentConfig::preset(size, model)?;
    e.preset = preset.to_string();
    e.method = C::NAME.to_string();
    Ok(e)
}

/// Checks an experiment beyond the per-section checks: the method's name and the model's own
/// constraints (the window length and horizon are the model's: `model.seq_len`, `model.horizon`).
pub fn validate_experiment<C: MethodConfig>(e: &Experiment<C>) -> Result<(), TrainError> {
    e.validate()?;
    if e.method != C::NAME {
        return Err(ConfigError::Invalid {
            key: "method".into(),
            message: format!("`{}` given where a `{}` config is read", e.method, C::NAME),
        }
        .into());
    }
    e.model.validate()?;
    Ok(())
}

/// Preset → layers (files, `--set`) → validated experiment.
pub fn resolve_experiment<C: MethodConfig>(
    preset: &str,
    layers: &[Layer],
) -> Result<Resolved<Experiment<C>>, TrainError> {
    let base = base_experiment::<C>(preset)?;
    let r = resolve(&base, layers)?;
    validate_experiment(&r.config)?;
    Ok(r)
}

/// Config keys added after runs were written whose presets do not take the value that
/// reproduces such runs, with that value (the behaviour of the code before the key existed).
pub const ADDED_KEYS: &[(&str, &str)] = &[("model.exo_input_scale", "\"raw\"")];

/// Parses a run's `config.toml`.
///
/// A run written before a config key existed lacks that key: its keys are then merged over its
/// own `preset` (as `train --config` merges a file), so the key takes the preset's value, which
/// is the behaviour of the code that wrote the run for most added keys (e.g.
/// `model.positions = "absolute"`); the keys of [`ADDED_KEYS`] take the value listed there
/// instead. Any other error is the strict parse's.
pub fn parse_experiment<C: MethodConfig>(text: &str, origin: &Path) -> Result<Experiment<C>, TrainError> {
    match toml::from_str::<Experiment<C>>(text) {
        Ok(e) => {
            validate_experiment(&e)?;
            Ok(e)
        }
        Err(strict) => {
            let run = text.parse::<toml::Table>().ok().map(toml::Value::Table);
            let preset =
                run.as_ref().and_then(|t| lookup(t, "preset")).and_then(|p| p.as_str()).map(str::to_string);
            let layers = |p: &str| -> Vec<Layer> {
                let known = base_experiment::<C>(p).ok().and_then(|b| toml::Value::try_from(&b).ok());
                let mut layers: Vec<Layer> = ADDED_KEYS
                    .iter()
                    .filter(|(k, _)| {
                        known.as_ref().is_some_and(|t| lookup(t, k).is_some())
                            && run.as_ref().is_none_or(|t| lookup(t, k).is_none())
                    })
                    .map(|(k, v)| Layer::Set(format!("{k}={v}")))
                    .collect();
                layers.push(Layer::File(origin.to_path_buf()));
                layers
            };
            match preset.map(|p| resolve_experiment::<C>(&p, &layers(&p))) {
                Some(Ok(r)) if strict.message().starts_with("missing field") => Ok(r.config),
                _ => Err(ConfigError::Deserialize {
                    message: format!("{}: {}", origin.display(), strict.message()),
                }
                .into()),
            }
        }
    }
}

/// Weights of any method through `models::checkpoint` (PyTorch-style names, method name and
/// config in the metadata).
#[derive(Debug, Clone, Copy, Default)]
pub struct MethodWeights;

impl<M: Method> WeightsIo<M> for MethodWeights {
    fn save(&self, model: &M, path: &Path) -> Result<(), String> {
        models::checkpoint::save(model, path).map_err(|e| e.to_string())
    }
    fn load(&self, model: M, path: &Path) -> Result<M, String> {
        models::checkpoint::load(model, path).map_err(|e| e.to_string())
    }
}

/// A resume refuses a config (`given`, resolved TOML) that differs from the run's `config.toml`
/// (`text`), naming the first differing line.
pub fn check_resume_config(run: &Path, given: Option<&str>, text: &str) -> Result<(), TrainError> {
    match given {
        Some(g) if g != text => {
            let key = g
                .lines()
                .zip(text.lines())
                .find(|(a, b)| a != b)
                .map_or_else(|| "length".to_string(), |(a, b)| format!("given `{a}`, run has `{b}`"));
            Err(TrainError::ConfigChanged { run: run.to_path_buf(), key })
        }
        _ => Ok(()),
    }
}

/// AdamW of the config (docs/design.md §4: weight decay 1e-4): burn's update, one pass per
/// parameter on the CPU backend (`crate::adamw`). Clipping is not burn's (which clips each
/// parameter tensor by its own norm): the step clips by the global norm (`crate::clip`) before
/// the update.
pub fn optimizer<C>(e: &Experiment<C>) -> ModuleOptimizer {
    ModuleOptimizer::from(AdamW::from_config(&e.optim))
}

/// A run in progress: everything the steps, the validation and the checkpoints share.
pub struct Session<C: MethodConfig> {
    /// The experiment.
    pub cfg: Experiment<C>,
    /// Its resolved TOML (stored in every checkpoint).
    pub cfg_text: String,
    /// The run directory.
    pub run: RunDir,
    /// The device without autodiff (validation).
    pub base_device: Device,
    /// The autodiff device (training).
    pub device: Device,
    /// The training split.
    pub train_data: Arc<SplitData>,
    /// The validation split.
    pub val_data: SplitData,
    /// Every training window.
    pub windows: Vec<Window>,
    /// The named sub-seeds.
    pub plan: SeedPlan,
    /// The learning-rate schedule.
    pub sched: LrSchedule,
    /// Steps per epoch.
    pub steps_per_epoch: usize,
    /// Steps of the whole run (`train.max_steps` if smaller than the schedule).
    pub total_steps: usize,
    /// The model (taken out during a step: always `Some` between steps).
    pub(crate) model: Option<C::Method>,
    /// The optimiser.
    pub opt: ModuleOptimizer,
    /// The workers of data-parallel training (`train.device` lists several devices).
    pub(crate) parallel: Option<DataParallel<C::Method>>,
    /// Where training stands.
    pub progress: TrainProgress,
    /// metrics.jsonl, TensorBoard, progress display.
    pub loggers: Loggers,
    /// `checkpoints/last`.
    last_dir: PathBuf,
    /// When the last training line was logged (samples/s).
    pub(crate) log_clock: std::time::Instant,
}

impl<C: MethodConfig> Session<C> {
    /// Sets the run up: config (a resume reads the run's `config.toml` and refuses a different
    /// one), data (checked before a new run directory is made, so a bad start leaves nothing
    /// behind), the run directory, model and optimiser (fresh, fitted to the training split's
    /// statistics, or from `checkpoints/last`), loggers.
    pub fn open(opts: &TrainOptions<C>) -> Result<Self, TrainError> {
        let (existing, cfg, cfg_text) = Self::config(opts)?;
        let specs = parse_devices(&cfg.train.device)?;
        let bases = specs.iter().map(DeviceSpec::device).collect::<Result<Vec<_>, _>>()?;
        let base_device = bases[0].clone();
        let device = base_device.clone().autodiff();
        let parallel = (bases.len() > 1)
            .then(|| DataParallel::new(bases.iter().map(|d| d.clone().autodiff()).collect()));

        let bench_dir = PathBuf::from(&cfg.data.benchmark);
        let bench = open_benchmark(&bench_dir)?;
        let source = FeatureSource::from_config(&cfg.data.features, &bench_dir);
        let dims = Dims::of(cfg.model.data_needs());
        let train_data = SplitData::load(&bench, &cfg.data.train_split, &source, dims)?;
        let val_data = SplitData::load(&bench, &cfg.data.val_split, &source, dims)?;
        let run = match existing {
            Some(rd) => rd,
            None => {
                let rd = RunDir::create(&opts.run)?;
                rd.write_config(&cfg_text)?;
                rd.write_meta(&RunMeta::collect(cfg.seed, &cfg.train.device, &bench_dir))?;
                rd
            }
        };
        // Leftovers of an earlier process of this run killed while writing (temporary files and
        // half-written checkpoint directories; only the project's temporary-name pattern).
        let removed = util::fsio::remove_temp_entries(run.root())
            .map_err(|source| TrainError::Io { path: run.root().to_path_buf(), source })?;
        let windows = train_data.training_windows();
        let plan = SeedPlan::new(cfg.seed);
        let steps_per_epoch =
            EpochOrder::new(&plan, 0, windows.len(), cfg.data.batch_size, false).num_batches();
        let sched = LrSchedule::from_config(&cfg, steps_per_epoch);
        let total_steps = if cfg.train.max_steps > 0 {
            sched.total_steps.min(cfg.train.max_steps)
        } else {
            sched.total_steps
        };

        let last_dir = run.last_checkpoint();
        // The initial weights are drawn on the CPU backend whatever the device, from the init
        // seed, in visit order, then moved: one seed gives the same weights on every backend
        // (each backend has its own generator). burn initialises parameters lazily, at first
        // use, from whatever its generator holds then; `materialise` draws them here instead.
        let fresh = |d: &Device| -> Result<C::Method, TrainError> {
            let host = Device::flex().autodiff();
            host.seed(plan.init());
            let model = materialise(cfg.model.init(&host)?);
            Ok(if host == *d { model } else { model.fork(d) })
        };
        let have_ckpt = opts.resume && read_checkpoint_state(&last_dir).is_ok();
        let (model, opt, progress) = if have_ckpt {
            let l = load_checkpoint(&last_dir, fresh(&device)?, optimizer(&cfg), &MethodWeights)?;
            let mut meta = run.read_meta()?;
            meta.resumes.push(ResumeEntry {
                at_utc: utc_now(),
                from_step: l.progress.global_step as u64,
                git_commit: git_commit(),
            });
            run.write_meta(&meta)?;
            (l.model, l.optimizer, l.progress)
        } else {
            let model = crate::checkpoint::number_param_ids(fresh(&device)?.fit(&train_data.train_stats()));
            (model, optimizer(&cfg), TrainProgress::start(cfg.seed))
        };
        let loggers = Loggers::open(
            &run.metrics_path(),
            &run.tb_dir(),
            opts.progress,
            &progress,
            total_steps,
            cfg.train.log_every,
        )?;
        if !removed.is_empty() {
            let names: Vec<String> = removed
                .iter()
                .map(|p| p.strip_prefix(run.root()).unwrap_or(p).display().to_string())
                .collect();
            loggers.println(&format!(
                "{}: removed {} temporary entr{} left by an earlier, interrupted process: {}",
                run.root().display(),
                removed.len(),
                if removed.len() == 1 { "y" } else { "ies" },
                names.join(", ")
            ));
        }
        loggers.println(&format!(
            "{}: {} train windows, {} steps/epoch, {} epochs, {} steps{}; {} parameters",
            run.root().display(),
            windows.len(),
            steps_per_epoch,
            cfg.train.epochs,
            total_steps,
            if have_ckpt { format!(", resuming at step {}", progress.global_step) } else { String::new() },
            model.num_params()
        ));
        Ok(Session {
            cfg,
            cfg_text,
            run,
            base_device,
            device,
            train_data: Arc::new(train_data),
            val_data,
            windows,
            plan,
            sched,
            steps_per_epoch,
            total_steps,
            model: Some(model),
            opt,
            parallel,
            progress,
            loggers,
            last_dir,
            log_clock: std::time::Instant::now(),
        })
    }

    /// The config of a new run, or of the run to resume (with its directory).
    #[allow(clippy::type_complexity)]
    fn config(opts: &TrainOptions<C>) -> Result<(Option<RunDir>, Experiment<C>, String), TrainError> {
        if opts.resume {
            let rd = RunDir::open_existing(&opts.run)?;
            let text = rd.read_config()?;
            check_resume_config(&opts.run, opts.config.as_ref().map(|r| r.toml.as_str()), &text)?;
            let cfg = parse_experiment(&text, &rd.config_path())?;
            return Ok((Some(rd), cfg, text));
        }
        let r = opts.config.clone().ok_or_else(|| ConfigError::Invalid {
            key: "config".into(),
            message: "a new run needs a config".into(),
        })?;
        if RunDir::at(&opts.run).config_path().exists() {
            return Err(RunDirError::Exists { path: opts.run.clone() }.into());
        }
        Ok((None, r.config, r.toml))
    }

    /// Whether the run reached its last step.
    pub fn finished(&self) -> bool {
        self.progress.global_step >= self.total_steps
    }

    /// The model between steps.
    pub fn model(&self) -> &C::Method {
        self.model.as_ref().unwrap_or_else(|| unreachable!("the model is put back after every step"))
    }

    /// Writes `checkpoints/last` (model, optimiser, progress, config).
    pub fn save_last(&self) -> Result<(), TrainError> {
        save_checkpoint(
            &self.last_dir,
            self.model(),
            &self.opt,
            &MethodWeights,
            &self.progress,
            &self.cfg_text,
        )?;
        Ok(())
    }

    /// Writes `checkpoints/best`.
    pub fn save_best(&self) -> Result<(), TrainError> {
        let dir = self.run.best_checkpoint();
        save_checkpoint(&dir, self.model(), &self.opt, &MethodWeights, &self.progress, &self.cfg_text)?;
        Ok(())
    }
}

/// `model` with every lazily initialised parameter drawn now, in visit order, on the device it
/// was created for (burn otherwise draws each one at its first use).
pub fn materialise<M: Module>(model: M) -> M {
    struct Draw;
    impl burn::module::ModuleVisitor for Draw {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<burn::tensor::Tensor<D>>) {
            let _ = param.val();
        }
        fn visit_int<const D: usize>(
            &mut self,
            param: &burn::module::Param<burn::tensor::Tensor<D, burn::tensor::Int>>,
        ) {
            let _ = param.val();
        }
        fn visit_bool<const D: usize>(
            &mut self,
            param: &burn::module::Param<burn::tensor::Tensor<D, burn::tensor::Bool>>,
        ) {
            let _ = param.val();
        }
    }
    model.visit(&mut Draw);
    model
}
