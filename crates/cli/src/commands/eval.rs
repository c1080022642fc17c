//! `exo2egopose eval`: evaluates a trained run on a split with the fixed protocol of DESIGN.md §3
//! and writes `RUN/eval/<split>.forecast.json` (the forecast file, `docs/forecast-format.md`) and
//! its scores. The forecast file I/O and scoring are in `train::forecast_file` (`score` uses
//! them today); the model-driven evaluation loop is not wired in yet.

use std::path::PathBuf;

/// Arguments of `eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run directory (from `train`).
    #[arg(long)]
    pub run: PathBuf,
    /// Split to evaluate.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Checkpoint to use: `best` or `last`.
    #[arg(long, default_value = "best")]
    pub checkpoint: String,
    /// Device (`cpu`, `cuda:N`, `wgpu`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

/// Runs `eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    args.device.parse::<train::device::DeviceSpec>()?;
    anyhow::ensure!(
        matches!(args.checkpoint.as_str(), "best" | "last"),
        "--checkpoint must be `best` or `last`, not {:?}",
        args.checkpoint
    );
    anyhow::bail!(
        "model evaluation is not built yet (needs the training loop of issue 5); \
         to score an existing forecast file use `exo2egopose score FILE`"
    )
}
