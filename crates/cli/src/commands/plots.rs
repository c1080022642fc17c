//! `exo2egopose plots --run RUN`: redraws a run's training figures from its `metrics.jsonl` —
//! `plots/train_loss.png` (every loss term on a log axis, then one panel per term) and
//! `plots/val_error.png` (validation MPJPE and MPJVE against the step). `train` draws them when a
//! run finishes; this command draws them for a run in progress or one trained by an older version.

use std::path::PathBuf;

use anyhow::Context;
use train::metrics_log::read_metrics;
use train::rundir::RunDir;

/// Arguments of `plots`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run directory (from `train`).
    #[arg(long)]
    pub run: PathBuf,
}

/// Runs `plots`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let run = RunDir::open_existing(&args.run)?;
    let records = read_metrics(&run.metrics_path())?;
    let written = train::curves::write_training_plots(&run.plots_dir(), &records, &train::trainer::TERMS)
        .with_context(|| format!("drawing the training plots of {}", args.run.display()))?;
    if written.is_empty() {
        anyhow::bail!("{}: no training records to plot", run.metrics_path().display());
    }
    for p in written {
        println!("wrote {}", p.display());
    }
    Ok(())
}
