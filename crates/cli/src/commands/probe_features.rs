//! `exo2egopose probe-features --data DIR --cache CACHE [--json OUT] [--lambda 1e-4,…]`: linear
//! (ridge) probes of what each cached token family carries about the hands — the wrist positions
//! in the ego camera (mm) and in exo view 0 (px), fitted on `train`, scored on `val` with R², the
//! within-episode R² and the mean error (`eval::probe`, docs/encoders.md).

use std::path::PathBuf;

use anyhow::Context;
use eval::probe::{ProbeConfig, RidgeConfig, probe_features};

/// Arguments of `probe-features`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Benchmark directory (with `manifest.json`); the probes fit on `train` and score on `val`.
    #[arg(long)]
    pub data: PathBuf,
    /// Its feature cache (`exo2egopose extract --data DIR --out CACHE`).
    #[arg(long)]
    pub cache: PathBuf,
    /// Also write the figures as JSON to this file (atomically).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// The λ grid, comma-separated (penalty per sample on standardised features); one value fits
    /// without cross-validation. Default: 1e-4,1e-3,…,1e2.
    #[arg(long, value_delimiter = ',')]
    pub lambda: Option<Vec<f64>>,
    /// Folds of the cross-validation over the train episodes.
    #[arg(long, default_value_t = 5)]
    pub folds: usize,
    /// Leave out families wider than this (the closed form solves a dim × dim system).
    #[arg(long, default_value_t = 4096)]
    pub max_dim: usize,
    /// Side of the box-filtered exo frames of the raw-pixel family.
    #[arg(long, default_value_t = 16)]
    pub pixels: u32,
}

/// Runs `probe-features`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut cfg = ProbeConfig { max_dim: args.max_dim, pixels: args.pixels, ..ProbeConfig::default() };
    cfg.ridge = RidgeConfig { lambdas: args.lambda.unwrap_or(cfg.ridge.lambdas), folds: args.folds };
    let t = std::time::Instant::now();
    let report = probe_features(&args.data, &args.cache, &cfg).with_context(|| {
        format!("probing the features of {} in {}", args.data.display(), args.cache.display())
    })?;
    let fitted = report.results.len();
    println!("{}", report.markdown());
    if let Some(path) = &args.json {
        report.write_json(path)?;
        eprintln!("[probe-features] wrote {}", path.display());
    }
    eprintln!("[probe-features] {fitted} probes in {:.1} s", t.elapsed().as_secs_f64());
    Ok(())
}
