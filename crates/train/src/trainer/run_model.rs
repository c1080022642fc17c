//! A trained method loaded back from its run directory, for evaluation and forecasting.

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use models::{Exo2EgoPoseConfig, MethodConfig};

use crate::checkpoint::{CheckpointError, read_checkpoint_state};
use crate::rundir::RunDir;

use super::{Experiment, TrainError, parse_experiment};

/// Which checkpoint of a run to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    /// `checkpoints/best` if it exists, else `last`.
    Best,
    /// `checkpoints/last`.
    Last,
}

/// A trained method loaded from a run (no autodiff).
pub struct RunModel<C: MethodConfig = Exo2EgoPoseConfig> {
    /// The run.
    pub run: RunDir,
    /// Its config.
    pub config: Experiment<C>,
    /// The method.
    pub model: C::Method,
    /// The checkpoint directory used.
    pub checkpoint: PathBuf,
    /// Step of that checkpoint.
    pub step: usize,
    /// The device the model is on.
    pub device: Device,
}

/// Loads `which` checkpoint of the run at `run` onto `device` (after checking its hashes).
pub fn load_run_model<C: MethodConfig>(
    run: &Path,
    which: Which,
    device: &Device,
) -> Result<RunModel<C>, TrainError> {
    let rd = RunDir::open_existing(run)?;
    let text = rd.read_config()?;
    let config: Experiment<C> = parse_experiment(&text, &rd.config_path())?;
    let dir = match which {
        Which::Best if read_checkpoint_state(&rd.best_checkpoint()).is_ok() => rd.best_checkpoint(),
        _ => rd.last_checkpoint(),
    };
    let state = read_checkpoint_state(&dir)?;
    let model_file = dir.join("model.safetensors");
    if let Some(h) = state.files.get("model.safetensors") {
        let now = util::fsio::sha256_file(&model_file)
            .map_err(|source| TrainError::Io { path: model_file.clone(), source })?;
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

/// The method a run trains (the `method` key of its `config.toml`; `exo2egopose` when absent).
pub fn run_method(run: &Path) -> Result<String, TrainError> {
    let rd = RunDir::open_existing(run)?;
    let text = rd.read_config()?;
    let table: toml::Table =
        text.parse().map_err(|e: toml::de::Error| crate::config::ConfigError::Deserialize {
            message: format!("{}: {}", rd.config_path().display(), e.message()),
        })?;
    match table.get("method") {
        None => Ok(<models::Exo2EgoPoseConfig as models::MethodConfig>::NAME.into()),
        Some(toml::Value::String(m)) => Ok(m.clone()),
        Some(_) => Err(crate::config::ConfigError::Invalid {
            key: "method".into(),
            message: format!("{}: must be a string", rd.config_path().display()),
        }
        .into()),
    }
}
