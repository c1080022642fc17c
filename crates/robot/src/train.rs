//! `robot train`: the GR-1 student policy trained on a split in CALVIN's format through the
//! project's training machinery (docs/robot.md): the experiment config and its merge
//! (`train::config`, `[model]` = [`RobotModelConfig`]), the run directory, `metrics.jsonl`,
//! TensorBoard, the progress display, AdamW with the warm-up + cosine schedule, global-norm
//! clipping, the non-finite guard, the seed plan (data order per epoch, dropout per step) and
//! atomic checkpoints with bit-exact resume (`train::checkpoint`). What differs from the
//! forecasting loop is the data (windows of CALVIN's loader, [`crate::calvin`]) and the
//! validation, which keeps `checkpoints/best` by the action loss on the validation split.
//!
//! With `model.teacher = RUN` a frozen Exo2EgoPose run is loaded once and run (no autodiff, no
//! dropout) on every batch: its refined pose-query features are the distillation targets
//! ([`crate::policy`]).

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use models::{Exo2EgoPose, Exo2EgoPoseConfig, Inputs, ModelError};
use serde::{Deserialize, Serialize};
use train::checkpoint::{
    TrainProgress, WeightsIo, load_checkpoint, number_param_ids, read_checkpoint_state, save_checkpoint,
};
use train::config::{ConfigError, ExperimentConfig, Layer, Resolved, resolve};
use train::guard::{BatchId, check_losses};
use train::progress::ProgressMode;
use train::rundir::{ResumeEntry, RunDir, RunDirError, RunMeta, git_commit, utc_now};
use train::schedule::LrSchedule;
use train::seeds::{EpochOrder, SeedPlan, sub_seed};
use train::trainer::{Loggers, TrainError, Which, load_run_model, optimizer};

use crate::calvin::{Lookup, Split, WindowConfig};
use crate::features::{EncodersConfig, FrameEncoder, SplitFeatures};
use crate::policy::{ARM_DIM, Gr1Policy, POLICY_TERMS, PolicyConfig, PolicyInputs, PolicyTargets};

/// The `method` of a robot policy run's `config.toml`.
pub const METHOD: &str = "gr1-policy";

/// `[model]` of a robot policy run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotModelConfig {
    /// The student.
    pub policy: PolicyConfig,
    /// The frozen encoders frames and instructions are read through.
    pub encoders: EncodersConfig,
    /// Shortest window of CALVIN's loader (the longest is `policy.backbone.seq_len`).
    pub min_window: usize,
    /// Every K-th language window start (CALVIN's `skip_frames`).
    pub skip_frames: usize,
    /// A trained Exo2EgoPose run to distil from; empty = no teacher.
    pub teacher: String,
    /// Its checkpoint: `best` or `last`.
    pub teacher_checkpoint: String,
}

impl RobotModelConfig {
    /// The windows of CALVIN's loader this config cuts.
    pub fn windows(&self) -> WindowConfig {
        WindowConfig {
            min_window: self.min_window,
            max_window: self.policy.backbone.seq_len,
            skip_frames: self.skip_frames,
        }
    }
}

/// The policy's weights as the project's model checkpoints are written (`models::checkpoint`):
/// safetensors with PyTorch-style names, the method and the policy config in the metadata, and a
/// canonical header, so the same weights give the same bytes; loading is strict.
#[derive(Debug, Clone, Copy, Default)]
pub struct PolicyWeights;

impl WeightsIo<Gr1Policy> for PolicyWeights {
    fn save(&self, model: &Gr1Policy, path: &Path) -> std::result::Result<(), String> {
        use burn::store::{BurnToPyTorchAdapter, ModuleSnapshot, SafetensorsStore};
        let cfg = serde_json::to_string(model.config()).map_err(|e| e.to_string())?;
        let mut store = SafetensorsStore::from_file(path)
            .with_to_adapter(BurnToPyTorchAdapter)
            .metadata(models::checkpoint::METHOD_KEY, METHOD)
            .metadata(models::checkpoint::CONFIG_KEY, cfg)
            .overwrite(true);
        model.save_into(&mut store).map_err(|e| e.to_string())?;
        models::checkpoint::canonicalise_header(path).map_err(|e| e.to_string())
    }

    fn load(&self, mut model: Gr1Policy, path: &Path) -> std::result::Result<Gr1Policy, String> {
        use burn::store::{ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};
        let mut store = SafetensorsStore::from_file(path).with_from_adapter(PyTorchToBurnAdapter);
        let r = model.load_from(&mut store).map_err(|e| e.to_string())?;
        if !r.missing.is_empty() || !r.unused.is_empty() || !r.errors.is_empty() {
            return Err(format!(
                "does not match the policy: missing {:?}, unexpected {:?}, errors {:?}",
                r.missing, r.unused, r.errors
            ));
        }
        Ok(model)
    }
}

/// A robot policy experiment.
pub type RobotExperiment = ExperimentConfig<RobotModelConfig>;

/// Errors of robot training.
#[derive(Debug, thiserror::Error)]
pub enum RobotTrainError {
    /// The shared machinery (config, run directory, checkpoints, model, guard).
    #[error(transparent)]
    Train(#[from] TrainError),
    /// The robot data or the encoders.
    #[error("{0}")]
    Data(String),
}

impl From<ModelError> for RobotTrainError {
    fn from(e: ModelError) -> Self {
        RobotTrainError::Train(e.into())
    }
}

impl From<ConfigError> for RobotTrainError {
    fn from(e: ConfigError) -> Self {
        RobotTrainError::Train(e.into())
    }
}

impl From<RunDirError> for RobotTrainError {
    fn from(e: RunDirError) -> Self {
        RobotTrainError::Train(e.into())
    }
}

impl From<train::checkpoint::CheckpointError> for RobotTrainError {
    fn from(e: train::checkpoint::CheckpointError) -> Self {
        RobotTrainError::Train(e.into())
    }
}

type Result<T> = std::result::Result<T, RobotTrainError>;

/// The base experiment of `preset` (`tiny` or `paper`) on the data directory `data`
/// (`training/` and `validation/` in CALVIN's layout).
///
/// Recipe: the preset's (AdamW, warm-up + cosine, clipping), with GR-1's window of 10 and
/// CALVIN's full-length windows (`min_window` = 10, as GRMG trains); the `tiny` preset runs
/// 10 epochs of batch 16 (a Meta-World suite of 7 tasks × 10 demonstrations is about 2,000
/// windows).
pub fn base_experiment(preset: &str, data: &Path) -> Result<RobotExperiment> {
    let policy = PolicyConfig::preset(preset)?;
    let encoders = if preset == "tiny" {
        EncodersConfig::tiny()
    } else {
        EncodersConfig {
            preset: "paper".into(),
            mae: String::new(),
            dinov2: String::new(),
            clip: String::new(),
        }
    };
    let min_window = policy.backbone.seq_len;
    let model = RobotModelConfig {
        policy,
        encoders,
        min_window,
        skip_frames: 1,
        teacher: String::new(),
        teacher_checkpoint: "best".into(),
    };
    let mut e = ExperimentConfig::preset(preset, model)?;
    e.preset = preset.into();
    e.method = METHOD.into();
    e.data.benchmark = data.display().to_string();
    e.data.train_split = "training".into();
    e.data.val_split = "validation".into();
    if preset == "tiny" {
        e.data.batch_size = 16;
        e.train.epochs = 10;
        e.train.checkpoint_every_steps = 100;
        e.train.log_every = 20;
    }
    Ok(e)
}

/// Checks a robot experiment beyond its sections' own checks.
pub fn validate(e: &RobotExperiment) -> Result<()> {
    e.validate()?;
    let bad = |key: &str, message: String| -> Result<()> {
        Err(ConfigError::Invalid { key: key.into(), message }.into())
    };
    if e.method != METHOD {
        return bad("method", format!("`{}` given where a `{METHOD}` config is read", e.method));
    }
    e.model.policy.validate()?;
    let m = &e.model;
    if m.min_window == 0 || m.min_window > m.policy.backbone.seq_len {
        return bad(
            "model.min_window",
            format!("must be in 1..={} (model.policy.backbone.seq_len)", m.policy.backbone.seq_len),
        );
    }
    if m.skip_frames == 0 {
        return bad("model.skip_frames", "must be at least 1".into());
    }
    if !["best", "last"].contains(&m.teacher_checkpoint.as_str()) {
        return bad("model.teacher_checkpoint", format!("`{}`: best or last", m.teacher_checkpoint));
    }
    if m.teacher.is_empty() != (m.policy.teacher_dim == 0) {
        return bad(
            "model.policy.teacher_dim",
            "is the teacher's width with a teacher and 0 without one (set by `robot train --teacher`)".into(),
        );
    }
    Ok(())
}

/// Preset → layers → a validated experiment; with a teacher (`model.teacher`), the student's
/// projection width `model.policy.teacher_dim` is read from the teacher's config.
pub fn resolve_experiment(preset: &str, data: &Path, layers: &[Layer]) -> Result<Resolved<RobotExperiment>> {
    let base = base_experiment(preset, data)?;
    let mut r = resolve(&base, layers)?;
    let teacher = r.config.model.teacher.clone();
    if !teacher.is_empty() {
        let rd = RunDir::open_existing(&teacher)?;
        let text = rd.read_config()?;
        let t = train::trainer::parse_experiment::<Exo2EgoPoseConfig>(&text, &rd.config_path())?;
        r.config.model.policy.teacher_dim = t.model.hidden;
        r.toml = toml::to_string(&r.config).map_err(|e| ConfigError::Serialize(e.to_string()))?;
    }
    validate(&r.config)?;
    Ok(r)
}

/// What [`train()`] is asked to do.
#[derive(Debug, Clone)]
pub struct RobotTrainOptions {
    /// The run directory.
    pub run: PathBuf,
    /// The resolved config of a new run (with `resume`, it must equal the run's).
    pub config: Option<Resolved<RobotExperiment>>,
    /// Continue from `checkpoints/last`.
    pub resume: bool,
    /// Progress display.
    pub progress: ProgressMode,
    /// Stop (after writing `checkpoints/last`) after this many steps in this call.
    pub stop_after_steps: Option<usize>,
}

/// What a call did.
#[derive(Debug, Clone)]
pub struct RobotTrainOutcome {
    /// The run directory.
    pub run: PathBuf,
    /// Steps done in total.
    pub global_step: usize,
    /// Whether the schedule was completed.
    pub finished: bool,
    /// Best validation action loss so far.
    pub best_val_loss: Option<f64>,
    /// The last validation's terms.
    pub last_val: Vec<(&'static str, f64)>,
    /// Wall time of this call, seconds.
    pub seconds: f64,
}

/// The frozen teacher.
pub struct Teacher {
    /// The Exo2EgoPose (no autodiff).
    pub model: Exo2EgoPose,
    /// Its run.
    pub run: PathBuf,
}

impl Teacher {
    /// Loads `which` checkpoint of the Exo2EgoPose run `run` on the CPU and checks that it reads
    /// what the student's encoders produce.
    pub fn load(run: &Path, which: &str, student: &RobotModelConfig, enc: &FrameEncoder) -> Result<Self> {
        let dims = enc.dims;
        let which = if which == "last" { Which::Last } else { Which::Best };
        let rm = load_run_model::<Exo2EgoPoseConfig>(run, which, &Device::flex())?;
        // The teacher must read frames through the encoders it was trained on: compare the
        // encoder specs (config, checkpoint hash, preprocessing) of its feature cache.
        let d = &rm.config.data;
        if d.features != "on-the-fly" {
            let dir = if d.features.is_empty() {
                Path::new(&d.benchmark).join("features")
            } else {
                PathBuf::from(&d.features)
            };
            let cache = encoders::FeatureCache::open_unchecked(&dir).map_err(|e| {
                RobotTrainError::Data(format!(
                    "teacher {}: its feature cache {} (to check its encoders): {e}",
                    run.display(),
                    dir.display()
                ))
            })?;
            let theirs = cache.spec();
            let ours = enc.set.cache_spec(theirs.dataset.clone());
            for (name, a, b) in [
                ("MAE", &theirs.mae, &ours.mae),
                ("DINOv2", &theirs.dinov2, &ours.dinov2),
                ("CLIP", &theirs.clip, &ours.clip),
            ] {
                if a != b {
                    return Err(RobotTrainError::Data(format!(
                        "teacher {}: it was trained on {name} features of other weights or preprocessing than \
                         model.encoders gives ({} {:?} against {:?}); set model.encoders to the teacher's encoders",
                        run.display(),
                        dir.display(),
                        a.checkpoint,
                        b.checkpoint
                    )));
                }
            }
        }
        let t = &rm.config.model;
        let s = &student.policy.backbone;
        let want = [
            ("seq_len", t.seq_len, s.seq_len),
            ("text_dim", t.text_dim, dims.text_dim),
            ("vision_dim", t.vision_dim, dims.vision_dim),
            ("mae_patches", t.mae_patches + 1, dims.mae_tokens),
            ("dino_patches", t.dino_patches + 1, dims.dino_tokens),
        ];
        for (k, tv, sv) in want {
            if tv != sv {
                return Err(RobotTrainError::Data(format!(
                    "teacher {}: its {k} ({}) does not match the student's encoders and window ({}); \
                     train the teacher on features of the same encoders (model.encoders)",
                    run.display(),
                    if k.ends_with("patches") { tv - 1 } else { tv },
                    if k.ends_with("patches") { sv - 1 } else { sv },
                )));
            }
        }
        Ok(Teacher { model: rm.model, run: run.to_path_buf() })
    }

    /// The teacher's refined pose-query features averaged over its horizon.
    ///
    /// # Shapes
    /// - output: `[batch, time, C_teacher]`
    pub fn features(&self, x: &Inputs) -> Result<Tensor<3>> {
        use models::Forecaster;
        let out = self.model.forward(x, true)?;
        let f = out.aux.pose_features.ok_or(ModelError::MissingOutput("aux.pose_features"))?;
        let [b, l, _, c] = f.dims();
        Ok(f.mean_dim(2).reshape([b, l, c]))
    }
}

/// One window: lookup index and length.
pub type WindowRef = (usize, usize);

/// A split ready for batching: its lookup, the encoded frames, fixed validation sizes.
pub struct RobotSplit {
    /// The split.
    pub split: Split,
    /// CALVIN's language windows.
    pub lookup: Lookup,
    /// The encoded frames.
    pub features: SplitFeatures,
}

impl RobotSplit {
    /// Opens `dir` and encodes every frame of its language windows.
    pub fn open(dir: &Path, cfg: &RobotModelConfig, enc: &FrameEncoder, say: &dyn Fn(&str)) -> Result<Self> {
        let data = |e: crate::DatasetError| RobotTrainError::Data(e.to_string());
        let split = Split::open(dir).map_err(data)?;
        let wc = cfg.windows();
        let lookup = split.lang_lookup(&wc).map_err(data)?;
        if lookup.is_empty() {
            return Err(RobotTrainError::Data(format!(
                "{}: no language window of {} frames",
                dir.display(),
                wc.min_window
            )));
        }
        let b = &cfg.policy.backbone;
        let t0 = Instant::now();
        let features = SplitFeatures::encode(
            &split,
            &lookup,
            &wc,
            enc,
            !cfg.teacher.is_empty(),
            b.ego_grid,
            b.ego_patch_size,
            32,
            &mut |_, _| {},
        )
        .map_err(RobotTrainError::Data)?;
        say(&format!(
            "{}: {} language windows, {} frames encoded in {:.1} s",
            dir.display(),
            lookup.len(),
            features.len(),
            t0.elapsed().as_secs_f64()
        ));
        Ok(RobotSplit { split, lookup, features })
    }

    /// The windows of an epoch: every lookup index with its length (drawn from `seed` in
    /// training, CALVIN's fixed hash in validation).
    pub fn windows(&self, cfg: &WindowConfig, validation: bool, seed: u64) -> Vec<WindowRef> {
        (0..self.lookup.len())
            .map(|i| {
                let mut draw = |n: usize| (sub_seed(seed, "robot-window", i as u64) % n as u64) as usize;
                (i, self.lookup.window_size(i, cfg, validation, &mut draw))
            })
            .collect()
    }

    /// The batch of `windows`, on `device`; with `teacher` the teacher's inputs on the CPU too.
    pub fn batch(
        &self,
        windows: &[WindowRef],
        cfg: &RobotModelConfig,
        device: &Device,
        teacher: bool,
    ) -> Result<(PolicyInputs, PolicyTargets, Option<Inputs>)> {
        let f = &self.features;
        let d = f.dims;
        let b = windows.len();
        let l = cfg.policy.backbone.seq_len;
        let k = cfg.policy.chunk();
        let tok = d.mae_tokens * d.vision_dim;
        let tokd = d.dino_tokens * d.vision_dim;
        let mut text = vec![0f32; b * l * d.text_dim];
        let mut stat = vec![0f32; b * l * tok];
        let mut grip = vec![0f32; b * l * tok];
        let mut dino = if teacher { vec![0f32; b * l * tokd] } else { Vec::new() };
        let mut patches = vec![0f32; b * l * f.patch_len];
        let mut arm_state = vec![0f32; b * l * ARM_DIM];
        let mut grip_state = vec![0f32; b * l * 2];
        let mut step = vec![0f32; b * l];
        let mut arm = vec![0f32; b * l * k * ARM_DIM];
        let mut gripper = vec![0f32; b * l * k];
        let mut amask = vec![0f32; b * l * k];
        let widen = |dst: &mut [f32], src: &[half::f16]| {
            for (o, v) in dst.iter_mut().zip(src) {
                *o = v.to_f32();
            }
        };
        for (bi, &(idx, size)) in windows.iter().enumerate() {
            let start = self.lookup.episode[idx];
            let lang = self.lookup.lang.as_ref().map(|v| v[idx]);
            let rows: Vec<usize> = (start..start + size)
                .map(|id| {
                    f.rows.get(&id).copied().ok_or_else(|| {
                        RobotTrainError::Data(format!("frame {id} of window {idx} was not encoded"))
                    })
                })
                .collect::<Result<_>>()?;
            for (t, &r) in rows.iter().enumerate() {
                let at = bi * l + t;
                if let Some(a) = lang {
                    text[at * d.text_dim..(at + 1) * d.text_dim].copy_from_slice(&f.texts[a]);
                }
                widen(&mut stat[at * tok..(at + 1) * tok], &f.static_mae[r * tok..(r + 1) * tok]);
                widen(&mut grip[at * tok..(at + 1) * tok], &f.gripper_mae[r * tok..(r + 1) * tok]);
                if let (true, Some(all)) = (teacher, &f.static_dino) {
                    widen(&mut dino[at * tokd..(at + 1) * tokd], &all[r * tokd..(r + 1) * tokd]);
                }
                let pl = f.patch_len;
                widen(&mut patches[at * pl..(at + 1) * pl], &f.static_patches[r * pl..(r + 1) * pl]);
                let s = &f.states[r];
                arm_state[at * ARM_DIM..(at + 1) * ARM_DIM].copy_from_slice(&s.arm);
                grip_state[at * 2 + usize::from(s.gripper > 0.0)] = 1.0;
                step[at] = 1.0;
                for j in 0..k {
                    let Some(&rj) = rows.get(t + j) else { break };
                    let a = &f.states[rj].rel_action;
                    let o = at * k + j;
                    arm[o * ARM_DIM..(o + 1) * ARM_DIM].copy_from_slice(&a[..ARM_DIM]);
                    gripper[o] = if a[ARM_DIM] > 0.0 { 1.0 } else { 0.0 };
                    amask[o] = 1.0;
                }
            }
            // Padding (GR-1's evaluation pads the same way): zero state, gripper one-hot [1, 0].
            for t in size..l {
                grip_state[(bi * l + t) * 2] = 1.0;
            }
        }
        let t3 =
            |v: Vec<f32>, s: [usize; 3], dev: &Device| Tensor::<3>::from_data(TensorData::new(v, s), dev);
        let t4 =
            |v: Vec<f32>, s: [usize; 4], dev: &Device| Tensor::<4>::from_data(TensorData::new(v, s), dev);
        let cpu = Device::flex();
        let teacher_inputs = teacher.then(|| Inputs {
            text: t3(text.clone(), [b, l, d.text_dim], &cpu),
            mae: t4(stat.clone(), [b, l, d.mae_tokens, d.vision_dim], &cpu),
            dino: t4(dino, [b, l, d.dino_tokens, d.vision_dim], &cpu),
            pose: Tensor::zeros([b, l, models::JOINTS, 3], &cpu),
            pose_valid: Tensor::zeros([b, l, models::JOINTS], &cpu),
            step_mask: Tensor::from_data(TensorData::new(step.clone(), [b, l]), &cpu),
            episodes: Vec::new(),
            privileged: None,
        });
        let g = cfg.policy.backbone.ego_grid;
        let x = PolicyInputs {
            text: t3(text, [b, l, d.text_dim], device),
            static_tokens: t4(stat, [b, l, d.mae_tokens, d.vision_dim], device),
            gripper_tokens: t4(grip, [b, l, d.mae_tokens, d.vision_dim], device),
            arm_state: t3(arm_state, [b, l, ARM_DIM], device),
            gripper_state: t3(grip_state, [b, l, 2], device),
            step_mask: Tensor::from_data(TensorData::new(step, [b, l]), device),
        };
        let y = PolicyTargets {
            arm: t4(arm, [b, l, k, ARM_DIM], device),
            gripper: t3(gripper, [b, l, k], device),
            action_mask: t3(amask, [b, l, k], device),
            static_patches: t4(patches, [b, l, g * g, f.patch_len / (g * g)], device),
            teacher: None,
        };
        Ok((x, y, teacher_inputs))
    }
}

/// Moves a CPU tensor onto `device`.
fn to_device(t: Tensor<3>, device: &Device) -> Tensor<3> {
    Tensor::from_data(t.into_data(), device)
}

fn parse(text: &str, origin: &Path) -> Result<RobotExperiment> {
    let e: RobotExperiment = toml::from_str(text).map_err(|e| ConfigError::Deserialize {
        message: format!("{}: {}", origin.display(), e.message()),
    })?;
    validate(&e)?;
    Ok(e)
}

/// Reads a robot policy run's config.
pub fn read_run_config(run: &Path) -> Result<RobotExperiment> {
    let rd = RunDir::open_existing(run)?;
    let text = rd.read_config()?;
    parse(&text, &rd.config_path())
}

/// Loads a trained policy (no autodiff) from `which` checkpoint of `run`.
pub fn load_policy(run: &Path, which: Which) -> Result<(RobotExperiment, Gr1Policy, usize)> {
    let cfg = read_run_config(run)?;
    let rd = RunDir::open_existing(run)?;
    let dir = match which {
        Which::Best if read_checkpoint_state(&rd.best_checkpoint()).is_ok() => rd.best_checkpoint(),
        _ => rd.last_checkpoint(),
    };
    let device = Device::flex();
    device.seed(0);
    let fresh = cfg.model.policy.init(&device)?;
    let l = load_checkpoint(&dir, fresh, optimizer(&cfg), &PolicyWeights)?;
    Ok((cfg, l.model, l.progress.global_step))
}

/// A run in progress.
struct Session {
    cfg: RobotExperiment,
    cfg_text: String,
    run: RunDir,
    device: Device,
    train: RobotSplit,
    val: RobotSplit,
    teacher: Option<Teacher>,
    plan: SeedPlan,
    sched: LrSchedule,
    steps_per_epoch: usize,
    total_steps: usize,
    model: Option<Gr1Policy>,
    opt: ModuleOptimizer,
    progress: TrainProgress,
    loggers: Loggers,
    log_clock: Instant,
}

impl Session {
    fn open(opts: &RobotTrainOptions) -> Result<Self> {
        let (existing, cfg, cfg_text) = if opts.resume {
            let rd = RunDir::open_existing(&opts.run)?;
            let text = rd.read_config()?;
            train::trainer::check_resume_config(
                &opts.run,
                opts.config.as_ref().map(|r| r.toml.as_str()),
                &text,
            )?;
            let cfg = parse(&text, &rd.config_path())?;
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
        let specs = train::device::parse_devices(&cfg.train.device).map_err(TrainError::from)?;
        if specs.len() != 1 {
            return Err(ConfigError::Invalid {
                key: "train.device".into(),
                message: "robot training runs on one device".into(),
            }
            .into());
        }
        let base = specs[0].device().map_err(TrainError::from)?;
        let device = base.autodiff();
        let say = |s: &str| eprintln!("{s}");
        let enc = FrameEncoder::load(&cfg.model.encoders).map_err(RobotTrainError::Data)?;
        let data = PathBuf::from(&cfg.data.benchmark);
        let train = RobotSplit::open(&data.join(&cfg.data.train_split), &cfg.model, &enc, &say)?;
        let val = RobotSplit::open(&data.join(&cfg.data.val_split), &cfg.model, &enc, &say)?;
        let teacher = match cfg.model.teacher.as_str() {
            "" => None,
            t => Some(Teacher::load(Path::new(t), &cfg.model.teacher_checkpoint, &cfg.model, &enc)?),
        };
        let run = match existing {
            Some(rd) => rd,
            None => {
                let rd = RunDir::create(&opts.run)?;
                rd.write_config(&cfg_text)?;
                rd.write_meta(&RunMeta::collect(cfg.seed, &cfg.train.device, &data))?;
                rd
            }
        };
        util::fsio::remove_temp_entries(run.root())
            .map_err(|source| TrainError::Io { path: run.root().to_path_buf(), source })?;
        let plan = SeedPlan::new(cfg.seed);
        let steps_per_epoch =
            EpochOrder::new(&plan, 0, train.lookup.len(), cfg.data.batch_size, false).num_batches();
        let sched = LrSchedule::from_config(&cfg, steps_per_epoch);
        let total_steps = if cfg.train.max_steps > 0 {
            sched.total_steps.min(cfg.train.max_steps)
        } else {
            sched.total_steps
        };
        let last = run.last_checkpoint();
        let fresh = || -> Result<Gr1Policy> {
            device.seed(plan.init());
            Ok(cfg.model.policy.init(&device)?)
        };
        let resumed = opts.resume && read_checkpoint_state(&last).is_ok();
        let (model, opt, progress) = if resumed {
            let l = load_checkpoint(&last, fresh()?, optimizer(&cfg), &PolicyWeights)?;
            let mut meta = run.read_meta()?;
            meta.resumes.push(ResumeEntry {
                at_utc: utc_now(),
                from_step: l.progress.global_step as u64,
                git_commit: git_commit(),
            });
            run.write_meta(&meta)?;
            (l.model, l.optimizer, l.progress)
        } else {
            (number_param_ids(fresh()?), optimizer(&cfg), TrainProgress::start(cfg.seed))
        };
        let loggers = Loggers::open(
            &run.metrics_path(),
            &run.tb_dir(),
            opts.progress,
            &progress,
            total_steps,
            cfg.train.log_every,
        )?;
        let pc = model.param_counts();
        loggers.println(&format!(
            "{}: {} train windows, {} steps/epoch, {} epochs, {} steps{}; {} parameters ({} in the backbone's \
             hand-only parts, unused){}",
            run.root().display(),
            train.lookup.len(),
            steps_per_epoch,
            cfg.train.epochs,
            total_steps,
            if resumed { format!(", resuming at step {}", progress.global_step) } else { String::new() },
            pc.total,
            pc.unused,
            teacher.as_ref().map_or(String::new(), |t| format!("; teacher {}", t.run.display())),
        ));
        Ok(Session {
            cfg,
            cfg_text,
            run,
            device,
            train,
            val,
            teacher,
            plan,
            sched,
            steps_per_epoch,
            total_steps,
            model: Some(model),
            opt,
            progress,
            loggers,
            log_clock: Instant::now(),
        })
    }

    fn finished(&self) -> bool {
        self.progress.global_step >= self.total_steps
    }

    fn model(&self) -> &Gr1Policy {
        self.model.as_ref().unwrap_or_else(|| unreachable!("the model is put back after every step"))
    }

    fn save(&self, dir: &Path) -> Result<()> {
        save_checkpoint(dir, self.model(), &self.opt, &PolicyWeights, &self.progress, &self.cfg_text)?;
        Ok(())
    }

    /// Targets with the teacher's features filled in.
    fn with_teacher(
        &self,
        mut y: PolicyTargets,
        tx: Option<Inputs>,
        device: &Device,
    ) -> Result<PolicyTargets> {
        if let (Some(t), Some(tx)) = (&self.teacher, tx) {
            y.teacher = Some(to_device(t.features(&tx)?, device));
        }
        Ok(y)
    }

    fn step(&mut self, epoch: usize, windows: &[WindowRef]) -> Result<()> {
        let step = self.progress.global_step;
        let (x, y, tx) = self.train.batch(windows, &self.cfg.model, &self.device, self.teacher.is_some())?;
        let y = self.with_teacher(y, tx, &self.device.clone())?;
        self.device.seed(self.plan.dropout(step));
        let Some(model) = self.model.take() else { unreachable!("the model is put back after every step") };
        let computed = (|| -> Result<(Vec<(&'static str, f64)>, GradientsParams)> {
            let out = model.forward(&x, true)?;
            let rep = model.loss(&x, &y, &out)?;
            let vals = rep.values();
            let id = BatchId {
                epoch,
                batch: self.progress.step_in_epoch,
                step,
                windows: windows.iter().map(|(i, s)| format!("window {i} ({s} frames)")).collect(),
            };
            check_losses(&vals, &id).map_err(TrainError::from)?;
            let mut grads = GradientsParams::from_grads(rep.total.backward(), &model);
            train::clip::clip_global_norm(&model, &mut grads, self.cfg.optim.grad_clip_norm);
            Ok((vals, grads))
        })();
        let (vals, grads) = match computed {
            Ok(c) => c,
            Err(e) => {
                self.model = Some(model);
                return Err(e);
            }
        };
        let lr = self.sched.lr(step);
        self.model = Some(self.opt.step(lr, model, grads));
        self.progress.global_step += 1;
        self.progress.step_in_epoch += 1;
        let done = self.progress.global_step;
        self.loggers.progress.step(done as u64, epoch, self.cfg.train.epochs, windows.len(), lr, &vals);
        let every = self.cfg.train.log_every.max(1);
        if done.is_multiple_of(every) || done == self.total_steps {
            let secs = self.log_clock.elapsed().as_secs_f64().max(1e-9);
            self.log_clock = Instant::now();
            let mut v = vals.clone();
            v.push(("lr", lr));
            v.push(("samples_per_s", (every * self.cfg.data.batch_size) as f64 / secs));
            self.loggers.record(&mut self.progress, epoch, "train", &v)?;
        }
        let ck = self.cfg.train.checkpoint_every_steps;
        if ck > 0 && done.is_multiple_of(ck) {
            self.save(&self.run.last_checkpoint())?;
        }
        Ok(())
    }

    /// The loss terms on the validation split (no autodiff, no dropout), logged; `best` kept by
    /// the action loss λ_arm·arm + λ_grip·gripper.
    fn validate(&mut self, epoch: usize) -> Result<Vec<(&'static str, f64)>> {
        let valid = self.model().valid();
        let cpu = Device::flex();
        let wc = self.cfg.model.windows();
        let windows = self.val.windows(&wc, true, 0);
        let mut sums = vec![0f64; POLICY_TERMS.len()];
        let mut n = 0f64;
        for chunk in windows.chunks(32) {
            let (x, y, tx) = self.val.batch(chunk, &self.cfg.model, &cpu, self.teacher.is_some())?;
            let y = self.with_teacher(y, tx, &cpu)?;
            let out = valid.forward(&x, true)?;
            let rep = valid.loss(&x, &y, &out)?;
            let w = chunk.len() as f64;
            for (s, (_, v)) in sums.iter_mut().zip(rep.values()) {
                *s += v * w;
            }
            n += w;
        }
        let vals: Vec<(&'static str, f64)> =
            POLICY_TERMS.iter().copied().zip(sums.iter().map(|s| s / n)).collect();
        let lw = &self.cfg.model.policy.loss;
        let action = lw.arm * vals[1].1 + lw.gripper * vals[2].1;
        let mut logged = vals.clone();
        logged.push(("action_loss", action));
        self.loggers.record(&mut self.progress, epoch, "val", &logged)?;
        self.loggers.println(&format!(
            "epoch {} step {}: val arm {:.4}, gripper BCE {:.4} (accuracy {:.3}), frame {:.4}{} ({} windows)",
            epoch + 1,
            self.progress.global_step,
            vals[1].1,
            vals[2].1,
            vals[5].1,
            vals[3].1,
            if self.teacher.is_some() { format!(", distill {:.4}", vals[4].1) } else { String::new() },
            windows.len()
        ));
        if self.cfg.train.keep_best && self.progress.best_val_loss.is_none_or(|b| action < b) {
            self.progress.best_val_loss = Some(action);
            self.progress.best_step = Some(self.progress.global_step);
            self.save(&self.run.best_checkpoint())?;
        }
        Ok(logged)
    }
}

/// Trains (or resumes) a robot policy run. See the module docs.
pub fn train(opts: &RobotTrainOptions) -> Result<RobotTrainOutcome> {
    let t0 = Instant::now();
    let mut s = Session::open(opts)?;
    let mut here = 0usize;
    let mut last_val = Vec::new();
    let wc = s.cfg.model.windows();
    while s.progress.epoch < s.cfg.train.epochs && !s.finished() {
        let epoch = s.progress.epoch;
        let windows = s.train.windows(&wc, false, s.plan.named("robot-window-size", epoch as u64));
        let order = EpochOrder::new(&s.plan, epoch, windows.len(), s.cfg.data.batch_size, false);
        let batches: Vec<Vec<WindowRef>> = order
            .batches_from(s.progress.step_in_epoch)
            .map(|b| b.iter().map(|&i| windows[i]).collect())
            .collect();
        let mut stopped = false;
        for b in &batches {
            if opts.stop_after_steps.is_some_and(|n| here >= n) || s.finished() {
                stopped = true;
                break;
            }
            s.step(epoch, b)?;
            here += 1;
        }
        if stopped && !s.finished() {
            s.save(&s.run.last_checkpoint())?;
            break;
        }
        let epoch_done = s.progress.step_in_epoch >= s.steps_per_epoch;
        if epoch_done {
            s.progress.epoch += 1;
            s.progress.step_in_epoch = 0;
        }
        let ev = s.cfg.train.eval_every;
        if s.finished() || (epoch_done && ev > 0 && s.progress.epoch % ev == 0) {
            last_val = s.validate(epoch)?;
        }
        if s.finished() || (epoch_done && s.progress.epoch % s.cfg.train.checkpoint_every_epochs == 0) {
            s.save(&s.run.last_checkpoint())?;
        }
    }
    s.loggers.progress.finish();
    if s.finished() {
        train::curves::write_training_plots(&s.run.plots_dir(), &s.progress.metrics, &POLICY_TERMS[..5])
            .map_err(TrainError::from)?;
    }
    Ok(RobotTrainOutcome {
        run: s.run.root().to_path_buf(),
        global_step: s.progress.global_step,
        finished: s.finished(),
        best_val_loss: s.progress.best_val_loss,
        last_val,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// The inputs of a served policy's history (the last `seq_len` frames, right-padded as GR-1's
/// evaluation pads): used by [`crate::serve`].
pub fn history_inputs(
    frames: &[(crate::features::FrameTokens, crate::features::FrameState)],
    text: &[f32],
    cfg: &RobotModelConfig,
    dims: crate::features::TokenDims,
    device: &Device,
) -> PolicyInputs {
    let l = cfg.policy.backbone.seq_len;
    let tok = dims.mae_tokens * dims.vision_dim;
    let mut t = vec![0f32; l * dims.text_dim];
    let mut stat = vec![0f32; l * tok];
    let mut grip = vec![0f32; l * tok];
    let mut arm = vec![0f32; l * ARM_DIM];
    let mut gs = vec![0f32; l * 2];
    let mut step = vec![0f32; l];
    for i in 0..l {
        match frames.get(i) {
            Some((tk, st)) => {
                t[i * dims.text_dim..(i + 1) * dims.text_dim].copy_from_slice(text);
                stat[i * tok..(i + 1) * tok].copy_from_slice(&tk.static_mae);
                grip[i * tok..(i + 1) * tok].copy_from_slice(&tk.gripper_mae);
                arm[i * ARM_DIM..(i + 1) * ARM_DIM].copy_from_slice(&st.arm);
                gs[i * 2 + usize::from(st.gripper > 0.0)] = 1.0;
                step[i] = 1.0;
            }
            None => gs[i * 2] = 1.0,
        }
    }
    let t3 = |v: Vec<f32>, s: [usize; 3]| Tensor::<3>::from_data(TensorData::new(v, s), device);
    let t4 = |v: Vec<f32>, s: [usize; 4]| Tensor::<4>::from_data(TensorData::new(v, s), device);
    PolicyInputs {
        text: t3(t, [1, l, dims.text_dim]),
        static_tokens: t4(stat, [1, l, dims.mae_tokens, dims.vision_dim]),
        gripper_tokens: t4(grip, [1, l, dims.mae_tokens, dims.vision_dim]),
        arm_state: t3(arm, [1, l, ARM_DIM]),
        gripper_state: t3(gs, [1, l, 2]),
        step_mask: Tensor::from_data(TensorData::new(step, [1, l]), device),
    }
}
