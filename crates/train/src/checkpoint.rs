//! Checkpoints and bit-exact resume (docs/design.md §9), independent of the model's internals.
//!
//! Layout of one checkpoint directory (`checkpoints/last/`, `checkpoints/best/`):
//!
//! ```text
//! model.safetensors   weights, through a [`WeightsIo`] (default: burn-store safetensors)
//! optimizer.bpk       the optimiser's state (burn `ModuleOptimizer::into_bytes`, burnpack)
//! config.toml         the resolved config the run was started with
//! state.json          epoch / step / schedule position, seed, best score, metrics so far,
//!                     the parameter table and the SHA-256 of every file above; written last
//! ```
//!
//! A checkpoint is built in a temporary sibling directory and swapped in with two renames
//! ([`util::fsio::replace_dir`]); a kill at any point leaves a complete old or new checkpoint.
//!
//! **Parameter ids.** burn keys optimiser state by `ParamId`, and safetensors does not store ids:
//! a model loaded from safetensors has fresh ids, and the optimiser state would silently not
//! apply. `state.json` therefore records every float parameter (visit order, path, id, shape), and
//! loading gives the loaded model's parameters the saved ids back, checking that the structure
//! matches.
//!
//! **Random state.** Data order and dropout are pure functions of (seed, epoch) and (seed, step)
//! (see `seeds`); the trainer reseeds the backend before each step, so the counters in
//! `state.json` are the whole random state.

use crate::metrics_log::MetricsRecord;
use crate::rundir::utc_now;
use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::ModuleOptimizer;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Bytes, Tensor};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use util::fsio::{recover_dir, replace_dir, sha256_file, sha256_hex, temp_sibling, write_atomic};

/// The `format` of `state.json`.
pub const CHECKPOINT_FORMAT: &str = "exo2egopose-checkpoint";
/// The version of the checkpoint layout.
pub const CHECKPOINT_VERSION: u32 = 1;

const MODEL_FILE: &str = "model.safetensors";
const OPTIM_FILE: &str = "optimizer.bpk";
const CONFIG_FILE: &str = "config.toml";
const STATE_FILE: &str = "state.json";

/// Errors of saving or loading a checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// I/O on a path.
    #[error("{path}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The weights could not be saved or loaded.
    #[error("{path}: weights: {message}")]
    Weights {
        /// The file.
        path: PathBuf,
        /// The store's message.
        message: String,
    },
    /// The optimiser state could not be saved or loaded.
    #[error("{path}: optimiser state: {message}")]
    Optimizer {
        /// The file.
        path: PathBuf,
        /// burn's message.
        message: String,
    },
    /// `state.json` is unreadable or of another format.
    #[error("{path}: {message}")]
    State {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A file's content does not match its recorded hash.
    #[error("{path}: SHA-256 mismatch (checkpoint corrupted or edited)")]
    Hash {
        /// The file.
        path: PathBuf,
    },
    /// The model's parameters do not match the checkpoint's.
    #[error("{dir}: the checkpoint does not match the model: {message}")]
    Structure {
        /// The checkpoint.
        dir: PathBuf,
        /// The first difference.
        message: String,
    },
    /// There is no checkpoint at this path.
    #[error("{path}: no checkpoint (missing state.json)")]
    Missing {
        /// The directory.
        path: PathBuf,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io { path: path.to_path_buf(), source }
}

/// Saves and loads a model's weights to one file. The models crate may provide its own (e.g. with
/// PyTorch key names); [`SafetensorsWeights`] works for any burn module.
pub trait WeightsIo<M> {
    /// Writes the weights of `model` to `path` (a fresh file in a staging directory).
    fn save(&self, model: &M, path: &Path) -> Result<(), String>;
    /// Loads weights from `path` into `model`.
    fn load(&self, model: M, path: &Path) -> Result<M, String>;
}

/// Weights as safetensors through burn-store, with burn's parameter paths as keys. Loading is
/// strict: a missing or unused tensor is an error.
#[derive(Debug, Clone, Copy, Default)]
pub struct SafetensorsWeights;

impl<M: Module> WeightsIo<M> for SafetensorsWeights {
    fn save(&self, model: &M, path: &Path) -> Result<(), String> {
        model.save_into(&mut SafetensorsStore::from_file(path)).map_err(|e| e.to_string())
    }

    fn load(&self, mut model: M, path: &Path) -> Result<M, String> {
        let r = model.load_from(&mut SafetensorsStore::from_file(path)).map_err(|e| e.to_string())?;
        if !r.missing.is_empty() || !r.unused.is_empty() || !r.errors.is_empty() {
            return Err(format!(
                "missing tensors {:?}, unused tensors {:?}, errors {:?}",
                r.missing, r.unused, r.errors
            ));
        }
        Ok(model)
    }
}

/// Where training stands: everything besides weights and optimiser state that a resume needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainProgress {
    /// Epoch of the next step (0-based).
    pub epoch: usize,
    /// Batches of `epoch` already done.
    pub step_in_epoch: usize,
    /// Optimiser steps done in total = the schedule's position.
    pub global_step: usize,
    /// The experiment seed (all random streams derive from it and the counters above).
    pub seed: u64,
    /// Best validation MPJPE so far (mm), and the step it was reached at.
    pub best_val_mpjpe_mm: Option<f64>,
    /// Step of `best_val_mpjpe_mm` (or of `best_val_loss`).
    pub best_step: Option<usize>,
    /// Best validation loss so far, for runs that keep `best` by a loss instead of MPJPE (the
    /// robot policy's action loss, docs/robot.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_val_loss: Option<f64>,
    /// The `metrics.jsonl` lines logged up to this checkpoint.
    pub metrics: Vec<MetricsRecord>,
}

impl TrainProgress {
    /// The state at the start of a run.
    pub fn start(seed: u64) -> Self {
        TrainProgress {
            epoch: 0,
            step_in_epoch: 0,
            global_step: 0,
            seed,
            best_val_mpjpe_mm: None,
            best_step: None,
            best_val_loss: None,
            metrics: Vec::new(),
        }
    }
}

/// One float parameter of the model, in visit order.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ParamEntry {
    /// Module path (diagnostic).
    pub path: String,
    /// burn's `ParamId` when saved.
    pub id: u64,
    /// Shape.
    pub shape: Vec<usize>,
}

/// `state.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointState {
    /// [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// [`CHECKPOINT_VERSION`].
    pub version: u32,
    /// When it was written, UTC.
    pub created_utc: String,
    /// Where training stands.
    pub progress: TrainProgress,
    /// SHA-256 of `config.toml`'s text.
    pub config_sha256: String,
    /// SHA-256 of every other file of the checkpoint.
    pub files: BTreeMap<String, String>,
    /// The model's float parameters.
    pub params: Vec<ParamEntry>,
}

/// What [`load_checkpoint`] gives back.
pub struct Loaded<M> {
    /// The model with the checkpoint's weights and parameter ids.
    pub model: M,
    /// The optimiser with its state.
    pub optimizer: ModuleOptimizer,
    /// Where training stands.
    pub progress: TrainProgress,
    /// The config text stored in the checkpoint.
    pub config_toml: String,
}

#[derive(Default)]
struct ParamCollector {
    stack: Vec<String>,
    params: Vec<ParamEntry>,
}

impl ModuleVisitor for ParamCollector {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.stack.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.stack.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.params.push(ParamEntry {
            path: self.stack.join("."),
            id: param.id.val(),
            shape: param.lazy_shape().to_vec(),
        });
    }
}

/// The float parameters of `model` in visit order (path, id, shape).
pub fn param_table<M: Module>(model: &M) -> Vec<ParamEntry> {
    let mut c = ParamCollector::default();
    model.visit(&mut c);
    c.params
}

struct IdRestorer<'a> {
    saved: &'a [ParamEntry],
    next: usize,
}

impl ModuleMapper for IdRestorer<'_> {
    fn map_float<const D: usize>(&mut self, mut param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if let Some(e) = self.saved.get(self.next) {
            param.id = ParamId::from(e.id);
        }
        self.next += 1;
        param
    }
}

/// Numbers the float parameters of `model` 1, 2, … in visit order. burn draws parameter ids at
/// random, and the optimiser state is keyed by them: a new run numbers its model, so that two
/// identical runs write identical optimiser files (a resumed run takes the ids of its checkpoint,
/// [`restore_param_ids`]).
pub fn number_param_ids<M: Module>(model: M) -> M {
    struct Numberer(u64);
    impl ModuleMapper for Numberer {
        fn map_float<const D: usize>(&mut self, mut param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            self.0 += 1;
            param.id = ParamId::from(self.0);
            param
        }
    }
    model.map(&mut Numberer(0))
}

/// burn's optimiser record (burnpack) with its tensors in name order: the record lists them in
/// the order of a hash map, which differs between processes. Scalars and metadata are already
/// sorted maps.
fn canonical_burnpack(bytes: Bytes) -> Result<Bytes, String> {
    let reader = burn_pack::Reader::from_bytes(bytes).map_err(|e| format!("{e:?}"))?;
    let scalars = reader.scalars().clone();
    let metadata = reader.metadata().clone();
    let mut tensors = Vec::new();
    for t in reader.into_tensors().map_err(|e| format!("{e:?}"))? {
        let (name, dtype, shape, param_id, data) = t.into_parts().map_err(|e| format!("{e:?}"))?;
        tensors.push((name, dtype, shape, param_id, data));
    }
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    let tensors = tensors
        .into_iter()
        .map(|(name, dtype, shape, param_id, data)| {
            burn_pack::Tensor::new(name, dtype, shape, param_id, data)
        })
        .collect();
    let mut writer = burn_pack::Writer::new(tensors);
    for (k, v) in &scalars {
        writer = writer.with_scalar(k, *v);
    }
    for (k, v) in &metadata {
        writer = writer.with_metadata(k, v);
    }
    writer.into_bytes().map_err(|e| format!("{e:?}"))
}

/// Gives the parameters of `model` the ids of `saved` (same visit order), after checking that
/// count and shapes agree.
pub fn restore_param_ids<M: Module>(
    model: M,
    saved: &[ParamEntry],
    dir: &Path,
) -> Result<M, CheckpointError> {
    let now = param_table(&model);
    let mismatch = |message: String| CheckpointError::Structure { dir: dir.to_path_buf(), message };
    if now.len() != saved.len() {
        return Err(mismatch(format!(
            "the model has {} float parameters, the checkpoint {}",
            now.len(),
            saved.len()
        )));
    }
    for (i, (a, b)) in now.iter().zip(saved).enumerate() {
        if a.shape != b.shape {
            return Err(mismatch(format!(
                "parameter {i} (`{}`) has shape {:?}, the checkpoint's (`{}`) {:?}",
                a.path, a.shape, b.path, b.shape
            )));
        }
    }
    Ok(model.map(&mut IdRestorer { saved, next: 0 }))
}

/// Writes a checkpoint of `model` and `optimizer` at `target` (e.g. `RUN/checkpoints/last`),
/// atomically: staged in a temporary sibling, then swapped in.
pub fn save_checkpoint<M: Module, W: WeightsIo<M>>(
    target: &Path,
    model: &M,
    optimizer: &ModuleOptimizer,
    weights: &W,
    progress: &TrainProgress,
    config_toml: &str,
) -> Result<(), CheckpointError> {
    if let Some(parent) = target.parent() {
        std::fs::create_dir_all(parent).map_err(io_err(parent))?;
    }
    let staged = temp_sibling(target);
    std::fs::create_dir(&staged).map_err(io_err(&staged))?;
    let result = write_contents(&staged, model, optimizer, weights, progress, config_toml)
        .map(|()| pause_for_tests(progress.global_step))
        .and_then(|()| replace_dir(&staged, target).map_err(io_err(target)));
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&staged);
    }
    result
}

/// Environment variable of a test hook, `STEP:MS`: the staged checkpoint of global step STEP waits
/// MS milliseconds before it is swapped in, so that a test can kill the process while that
/// checkpoint is being written. Unset (or malformed) means no pause.
pub const PAUSE_ENV: &str = "EXO2EGOPOSE_TEST_CHECKPOINT_PAUSE";

fn pause_for_tests(step: usize) {
    let Ok(v) = std::env::var(PAUSE_ENV) else { return };
    let Some((at, ms)) = v.split_once(':') else { return };
    if let (Ok(at), Ok(ms)) = (at.parse::<usize>(), ms.parse::<u64>())
        && at == step
    {
        std::thread::sleep(std::time::Duration::from_millis(ms));
    }
}

fn write_contents<M: Module, W: WeightsIo<M>>(
    dir: &Path,
    model: &M,
    optimizer: &ModuleOptimizer,
    weights: &W,
    progress: &TrainProgress,
    config_toml: &str,
) -> Result<(), CheckpointError> {
    let model_path = dir.join(MODEL_FILE);
    weights
        .save(model, &model_path)
        .map_err(|message| CheckpointError::Weights { path: model_path.clone(), message })?;
    let optim_path = dir.join(OPTIM_FILE);
    let bytes = optimizer
        .into_bytes()
        .map_err(|e| format!("{e:?}"))
        .and_then(canonical_burnpack)
        .map_err(|message| CheckpointError::Optimizer { path: optim_path.clone(), message })?;
    write_atomic(&optim_path, &bytes).map_err(io_err(&optim_path))?;
    let config_path = dir.join(CONFIG_FILE);
    write_atomic(&config_path, config_toml.as_bytes()).map_err(io_err(&config_path))?;
    let mut files = BTreeMap::new();
    for name in [MODEL_FILE, OPTIM_FILE] {
        let p = dir.join(name);
        files.insert(name.to_string(), sha256_file(&p).map_err(io_err(&p))?);
    }
    let state = CheckpointState {
        format: CHECKPOINT_FORMAT.into(),
        version: CHECKPOINT_VERSION,
        created_utc: utc_now(),
        progress: progress.clone(),
        config_sha256: sha256_hex(config_toml.as_bytes()),
        files,
        params: param_table(model),
    };
    let state_path = dir.join(STATE_FILE);
    let text = serde_json::to_vec_pretty(&state)
        .map_err(|e| CheckpointError::State { path: state_path.clone(), message: e.to_string() })?;
    write_atomic(&state_path, &text).map_err(io_err(&state_path))
}

/// Reads and checks `state.json` of a checkpoint (recovering an interrupted swap first).
pub fn read_checkpoint_state(dir: &Path) -> Result<CheckpointState, CheckpointError> {
    recover_dir(dir).map_err(io_err(dir))?;
    let state_path = dir.join(STATE_FILE);
    if !state_path.is_file() {
        return Err(CheckpointError::Missing { path: dir.to_path_buf() });
    }
    let text = std::fs::read(&state_path).map_err(io_err(&state_path))?;
    let state: CheckpointState = serde_json::from_slice(&text)
        .map_err(|e| CheckpointError::State { path: state_path.clone(), message: e.to_string() })?;
    if state.format != CHECKPOINT_FORMAT || state.version != CHECKPOINT_VERSION {
        return Err(CheckpointError::State {
            path: state_path,
            message: format!(
                "format {:?} version {} (expected {CHECKPOINT_FORMAT:?} version {CHECKPOINT_VERSION})",
                state.format, state.version
            ),
        });
    }
    Ok(state)
}

/// Loads a checkpoint into a freshly built `model` (same config as when saved) and a fresh
/// `optimizer` (same optimiser config). Verifies every file's hash and the parameter structure.
pub fn load_checkpoint<M: Module, W: WeightsIo<M>>(
    dir: &Path,
    model: M,
    optimizer: ModuleOptimizer,
    weights: &W,
) -> Result<Loaded<M>, CheckpointError> {
    let state = read_checkpoint_state(dir)?;
    for (name, hash) in &state.files {
        let p = dir.join(name);
        if &sha256_file(&p).map_err(io_err(&p))? != hash {
            return Err(CheckpointError::Hash { path: p });
        }
    }
    let config_path = dir.join(CONFIG_FILE);
    let config_toml = std::fs::read_to_string(&config_path).map_err(io_err(&config_path))?;
    if sha256_hex(config_toml.as_bytes()) != state.config_sha256 {
        return Err(CheckpointError::Hash { path: config_path });
    }
    let model_path = dir.join(MODEL_FILE);
    let model = weights
        .load(model, &model_path)
        .map_err(|message| CheckpointError::Weights { path: model_path, message })?;
    let model = restore_param_ids(model, &state.params, dir)?;
    let optim_path = dir.join(OPTIM_FILE);
    let bytes = std::fs::read(&optim_path).map_err(io_err(&optim_path))?;
    let optimizer = optimizer
        .from_bytes(Bytes::from_bytes_vec(bytes))
        .map_err(|e| CheckpointError::Optimizer { path: optim_path, message: format!("{e:?}") })?;
    Ok(Loaded { model, optimizer, progress: state.progress, config_toml })
}

/// Copies the checkpoint `from` to `to` atomically (e.g. `last` → `best`).
pub fn copy_checkpoint(from: &Path, to: &Path) -> Result<(), CheckpointError> {
    read_checkpoint_state(from)?;
    let staged = temp_sibling(to);
    std::fs::create_dir(&staged).map_err(io_err(&staged))?;
    let result = (|| {
        for entry in std::fs::read_dir(from).map_err(io_err(from))? {
            let entry = entry.map_err(io_err(from))?;
            let dst = staged.join(entry.file_name());
            std::fs::copy(entry.path(), &dst).map_err(io_err(&dst))?;
        }
        replace_dir(&staged, to).map_err(io_err(to))
    })();
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&staged);
    }
    result
}

#[cfg(test)]
mod tests;
