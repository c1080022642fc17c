//! `exo2egopose eval --run RUN [--split val|test] [--json]`: the fixed protocol of docs/design.md §3 on
//! a trained run; writes `RUN/eval/<split>.json` (the scores: the keys of `score --json`, then
//! `by_frames_out_of_view`) and `RUN/eval/<split>.forecast.json` (the forecast file, with the ego
//! camera's extrinsics and visibility mask), prints the paper's table, the camera-stabilised
//! MPJVE, the validity F1 per step against repeating the last validity, and the breakdowns.

use std::path::PathBuf;

use anyhow::Context;
use eval::protocol::{Evaluation, evaluate, write_eval_files};
use eval::table::{format_breakdown, format_report_comparison};
use models::MethodConfig;
use train::data::{Dims, FeatureSource, SplitData, open_benchmark};
use train::trainer::{Which, load_run_model, run_method};

use super::with_method;

/// Arguments of `eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run directory (from `train`).
    #[arg(long)]
    pub run: PathBuf,
    /// Split to evaluate.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Print the scores as one JSON object (the `score --json` keys, then `by_frames_out_of_view`).
    #[arg(long)]
    pub json: bool,
    /// Checkpoint to use: `best` (falls back to `last` when the run has none) or `last`.
    #[arg(long, default_value = "best")]
    pub checkpoint: String,
    /// Device (`cpu`, `cuda:N`, `wgpu`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Benchmark directory (default: the run's `data.benchmark`). Scored on another benchmark
    /// than the run's, the files are named after it (`eval/<split>.<benchmark dir name>.json`),
    /// so the run's own evaluation is kept.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Feature cache of that benchmark (default: the run's `data.features`).
    #[arg(long)]
    pub features: Option<PathBuf>,
    /// Also write rerun recordings of a few test samples into this directory (`<episode>_t<t>.rrd`:
    /// the observed window, the forecast and the ground truth; needs a build with `--features
    /// rerun`, docs/viewer.md).
    #[arg(long)]
    pub rrd: Option<PathBuf>,
    /// Samples to record with `--rrd`, spread over the split's episodes.
    #[arg(long, default_value_t = 3)]
    pub rrd_samples: usize,
    /// Windows per forward pass.
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
}

/// Runs `eval` with the method of the run's config.
pub fn run(args: Args) -> anyhow::Result<()> {
    let method = run_method(&args.run)?;
    with_method!(method.as_str(), run_with(args))
}

fn run_with<C: MethodConfig>(args: Args) -> anyhow::Result<()> {
    if let Some(dir) = &args.rrd {
        anyhow::ensure!(
            cfg!(feature = "rerun"),
            "--rrd {}: this binary was built without rerun recordings; build it with `cargo build --release -p exo2egopose --features rerun` (docs/viewer.md)",
            dir.display()
        );
    }
    let device = args.device.parse::<train::device::DeviceSpec>()?.device()?;
    let which = match args.checkpoint.as_str() {
        "best" => Which::Best,
        "last" => Which::Last,
        other => anyhow::bail!("--checkpoint must be `best` or `last`, not {other:?}"),
    };
    let rm = load_run_model::<C>(&args.run, which, &device)
        .with_context(|| format!("loading run {}", args.run.display()))?;
    let cfg = &rm.config;
    let bench_dir = args.data.clone().unwrap_or_else(|| PathBuf::from(&cfg.data.benchmark));
    let bench = open_benchmark(&bench_dir)?;
    let features =
        args.features.as_ref().map_or_else(|| cfg.data.features.clone(), |p| p.display().to_string());
    let source = FeatureSource::from_config(&features, &bench_dir);
    // Files named after the benchmark when it is not the run's own.
    let own = |p: &std::path::Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let stem = match &args.data {
        Some(d) if own(d) != own(std::path::Path::new(&cfg.data.benchmark)) => {
            let name =
                own(d).file_name().map_or_else(|| "other".to_string(), |n| n.to_string_lossy().into_owned());
            format!("{}.{name}", args.split)
        }
        _ => args.split.clone(),
    };
    let data = SplitData::load(&bench, &args.split, &source, Dims::of(cfg.model.data_needs()))?;
    let Evaluation { samples, report } = evaluate(&rm.model, &data, &device, args.batch, cfg.data.workers)?;
    let label = models::methods::label(C::NAME);
    let meta = serde_json::json!({"run": args.run.display().to_string(), "checkpoint": rm.checkpoint.display().to_string(), "step": rm.step, "benchmark": bench_dir.display().to_string()});
    let (sp, fp) =
        write_eval_files(&rm.run.eval_dir(), &stem, label, cfg.horizon(), &samples, &report, meta)?;
    // The per-horizon curve, against each joint's last valid value (constant pose) on the same split.
    let mut curves = vec![(label.to_string(), report.scores.per_horizon_mm.clone())];
    if C::NAME != models::methods::ConstantPoseConfig::NAME {
        let reference =
            eval::baseline::constant_pose(&data, cfg.horizon(), &device, args.batch, cfg.data.workers)?;
        curves.push((eval::baseline::CONSTANT_POSE_LABEL.to_string(), reference.scores.per_horizon_mm));
    }
    let pairs: Vec<(&str, &[Option<f64>])> = curves.iter().map(|(n, v)| (n.as_str(), v.as_slice())).collect();
    let hp = rm.run.plots_dir().join(format!("per_horizon_{stem}.png"));
    std::fs::create_dir_all(rm.run.plots_dir())
        .with_context(|| format!("creating {}", rm.run.plots_dir().display()))?;
    let mut plot = eval::plot::per_horizon_plot(&pairs);
    plot.title = format!("MPJPE per forecast step, split {}", args.split);
    datasets::chart::save_png(&plot.render(800, 500)?, &hp)?;
    if let Some(dir) = &args.rrd {
        for (e, t) in super::showcase_samples(&data, args.rrd_samples, cfg.horizon()) {
            let ep = &data.episodes[e].episode;
            let f = train::forecast::forecast_at(&rm.model, &data, e, t, &device)?;
            let path = dir.join(format!("{}_t{:03}.rrd", ep.id(), t));
            let last = (t + f.pred.len()).min(ep.num_frames() - 1);
            super::write_recording(&path, ep, t + 1 - f.history.max(1)..=last, Some(&f))?;
        }
    }
    if args.json {
        println!("{}", report.json_line());
        return Ok(());
    }
    let scores = &report.scores;
    println!(
        "{} on split `{}` ({} samples, checkpoint {} at step {}):",
        args.run.display(),
        args.split,
        scores.samples,
        rm.checkpoint.display(),
        rm.step
    );
    println!();
    print!("{}", format_report_comparison(&[(label.to_string(), report.clone())]));
    println!();
    print!("{}", format_breakdown(&report));
    println!();
    println!("wrote {}, {} and {}", sp.display(), fp.display(), hp.display());
    Ok(())
}
