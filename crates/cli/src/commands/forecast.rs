//! `exo2egopose forecast`: forecasts the next poses of one episode at one time from a trained run
//! and prints or writes them as a one-sample forecast file (`docs/forecast-format.md`). The model
//! wiring is not built yet.

use std::path::PathBuf;

/// Arguments of `forecast`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run directory (from `train`).
    #[arg(long)]
    pub run: PathBuf,
    /// Episode id.
    #[arg(long)]
    pub episode: String,
    /// Index of the last observed frame.
    #[arg(long)]
    pub t: usize,
    /// Write the forecast file here instead of printing it.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Device (`cpu`, `cuda:N`, `wgpu`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

/// Runs `forecast`.
pub fn run(args: Args) -> anyhow::Result<()> {
    args.device.parse::<train::device::DeviceSpec>()?;
    anyhow::bail!("forecasting from a run is not built yet (needs the trained-model wiring of issue 5)")
}
