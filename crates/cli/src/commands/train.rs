//! `exo2egopose train`: resolves the experiment config (preset → `--config` files → `--set`),
//! prints it, and prepares the run directory (`config.toml`, `meta.json`) — see
//! `docs/training.md`.
//!
//! The training loop itself (model + feature cache + the `train` crate's schedule, seeds,
//! checkpoints and logs) is not wired in yet; `--dry-run` checks a config without a run.

use anyhow::Context;
use std::path::PathBuf;
use train::config::{ExperimentConfig, Layer, resolve};
use train::device::DeviceSpec;

/// Arguments of `train`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Preset: `paper` or `tiny`, optionally with a model-ablation suffix (`tiny-no-gmm`,
    /// `paper-glmm-transformer`, ... see `model-info --help`).
    #[arg(long, default_value = "paper")]
    pub preset: String,
    /// TOML experiment file(s), merged over the preset in order.
    #[arg(long = "config", value_name = "FILE")]
    pub configs: Vec<PathBuf>,
    /// Override one key, e.g. `--set optim.lr=3e-4 --set train.device=cuda:0` (repeatable,
    /// dotted keys, values as TOML literals; a value that is not one is taken as a string).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Shorthand for `--set train.device=...` (`cpu`, `cuda:N`, `wgpu`).
    #[arg(long)]
    pub device: Option<String>,
    /// Shorthand for `--set seed=...`.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run directory (default `runs/<preset>`).
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// Continue the run in `--run` from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Print the resolved config and exit.
    #[arg(long)]
    pub dry_run: bool,
}

/// The full experiment config type of the binary: the training sections plus the Exo2EgoPose
/// model config as `[model]`.
pub type Experiment = ExperimentConfig<models::Exo2EgoPoseConfig>;

/// Builds the preset `name` (`paper`, `tiny`, or either with a model-ablation suffix).
pub fn preset(name: &str) -> anyhow::Result<Experiment> {
    let base = name.split('-').next().unwrap_or(name);
    let model = models::Exo2EgoPoseConfig::preset(name).with_context(|| format!("preset `{name}`"))?;
    let mut c = ExperimentConfig::preset(base, model)?;
    c.preset = name.to_string();
    Ok(c)
}

/// Resolves the config of `args` (preset → files → `--set`, then the shorthands).
pub fn resolve_args(args: &Args) -> anyhow::Result<train::config::Resolved<Experiment>> {
    let base = preset(&args.preset)?;
    let mut layers: Vec<Layer> = args.configs.iter().cloned().map(Layer::File).collect();
    layers.extend(args.sets.iter().cloned().map(Layer::Set));
    if let Some(d) = &args.device {
        layers.push(Layer::Set(format!("train.device=\"{d}\"")));
    }
    if let Some(s) = args.seed {
        layers.push(Layer::Set(format!("seed={s}")));
    }
    let resolved = resolve(&base, &layers)?;
    resolved.config.validate()?;
    resolved.config.train.device.parse::<DeviceSpec>()?;
    anyhow::ensure!(
        resolved.config.data.horizon == resolved.config.model.horizon
            && resolved.config.data.window == resolved.config.model.seq_len,
        "data.horizon/data.window ({}/{}) must equal model.horizon/model.seq_len ({}/{})",
        resolved.config.data.horizon,
        resolved.config.data.window,
        resolved.config.model.horizon,
        resolved.config.model.seq_len
    );
    Ok(resolved)
}

/// Runs `train`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let resolved = resolve_args(&args)?;
    println!("# resolved config (preset `{}`)", args.preset);
    for (key, origin) in &resolved.origins {
        println!("#   {key} from {origin}");
    }
    print!("{}", resolved.toml);
    if args.dry_run {
        return Ok(());
    }
    let run_dir = args.run.clone().unwrap_or_else(|| PathBuf::from("runs").join(&args.preset));
    anyhow::bail!(
        "the training loop is not built yet (the model and feature-cache wiring of issue 5 is pending); \
         the config above is valid and would train into {} — use --dry-run to only check a config",
        run_dir.display()
    )
}
