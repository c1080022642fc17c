//! `exo2egopose demo [--out DIR]`: the main job, end to end on two CPU cores (`docs/demo.md`).
//!
//! 1. `synth`: the synthetic ego-exo benchmark → `DIR/data` (48 episodes, 64 px);
//! 2. `extract`: tiny frozen encoders → `DIR/features`;
//! 3. `train`: Exo2EgoPose `tiny` → `DIR/runs/exo2egopose` (resumed if it exists);
//! 4. evaluation on `test` with the fixed protocol of docs/design.md §3 → `DIR/runs/exo2egopose/eval/`,
//!    and the random, constant-pose and constant-velocity baselines → `DIR/baselines/<name>/`;
//! 5. the table (Exo2EgoPose against the baselines) → stdout and `DIR/table.md`;
//! 6. overlay figures of test forecasts → `DIR/overlays/*.png`.
//!
//! A stage whose output exists is not redone (a cache resumes, a finished run is only evaluated).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use models::methods::{ConstantPose, ConstantVelocity, Lengths, RandomUniformConfig};
use models::{Exo2EgoPoseConfig, Forecaster, Method, MethodConfig};
use train::config::Layer;
use train::data::{Dims, FeatureSource, SplitData, open_benchmark};
use train::evaluate::{forecast_split, format_comparison, score_samples, write_eval_files};
use train::forecast::{forecast_at, overlay_figure};
use train::progress::ProgressMode;
use train::trainer::{TrainOptions, Which, load_run_model, resolve_experiment, train};

use super::train::toml_string;

/// Arguments of `demo`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output directory.
    #[arg(long, default_value = "runs/demo")]
    pub out: PathBuf,
    /// Episodes of the synthetic benchmark.
    #[arg(long, default_value_t = 48)]
    pub episodes: usize,
    /// Frame size of the synthetic benchmark, pixels.
    #[arg(long, default_value_t = 64)]
    pub image_size: u32,
    /// Seed of the benchmark and of training.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// `key=value` overrides of the training config (e.g. `train.epochs=1`).
    #[arg(long = "set")]
    pub set: Vec<String>,
    /// Number of overlay figures.
    #[arg(long, default_value_t = 3)]
    pub overlays: usize,
}

fn stage(name: &str, t: Instant) {
    println!("[demo] {name} done in {:.1} s", t.elapsed().as_secs_f64());
}

/// Runs `demo`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let t_all = Instant::now();
    let dir = &args.out;
    let data = dir.join("data");
    let features = dir.join("features");
    let run_dir = dir.join("runs").join("exo2egopose");
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut times = Vec::new();

    // 1. Synthetic benchmark.
    let t = Instant::now();
    if data.join("manifest.json").is_file() {
        println!("[demo] benchmark {} exists; reusing it", data.display());
    } else {
        if data.exists() {
            std::fs::remove_dir_all(&data)
                .with_context(|| format!("removing the incomplete {}", data.display()))?;
        }
        super::synth::run(super::synth::Args {
            out: data.clone(),
            episodes: args.episodes,
            seed: args.seed,
            image_size: args.image_size,
            fps: datasets::synth::SynthConfig::default().fps,
            exo_views: 1,
        })?;
    }
    stage("synth", t);
    times.push(("synth", t.elapsed().as_secs_f64()));

    // 2. Features (tiny encoders; an existing cache of the same spec resumes).
    let t = Instant::now();
    super::extract::run(super::extract::Args {
        data: data.clone(),
        out: features.clone(),
        preset: Some("tiny".into()),
        mae: None,
        dinov2: None,
        clip: None,
        dinov2_size: None,
        seed: 0,
        batch: 32,
        split: None,
    })?;
    stage("extract", t);
    times.push(("extract", t.elapsed().as_secs_f64()));

    // 3. Train Exo2EgoPose tiny.
    let t = Instant::now();
    let mut layers = vec![
        Layer::Set(format!("data.benchmark={}", toml_string(&data.display().to_string()))),
        Layer::Set(format!("data.features={}", toml_string(&features.display().to_string()))),
        Layer::Set(format!("seed={}", args.seed)),
    ];
    layers.extend(args.set.iter().cloned().map(Layer::Set));
    let resolved = resolve_experiment::<Exo2EgoPoseConfig>("tiny", &layers)?;
    let resume = run_dir.join("config.toml").is_file();
    let out = train(&TrainOptions {
        run: run_dir.clone(),
        config: Some(resolved),
        resume,
        progress: ProgressMode::auto(),
        stop_after_steps: None,
    })
    .with_context(|| format!("training {}", run_dir.display()))?;
    println!("[demo] trained {} steps ({} per epoch)", out.global_step, out.steps_per_epoch);
    stage("train", t);
    times.push(("train", t.elapsed().as_secs_f64()));

    // 4. Evaluate on test: Exo2EgoPose and the baselines.
    let t = Instant::now();
    let device = train::device::DeviceSpec::Cpu.device()?;
    let rm = load_run_model::<Exo2EgoPoseConfig>(&run_dir, Which::Best, &device)?;
    let cfg = &rm.config;
    let bench = open_benchmark(&data)?;
    let source = FeatureSource::Cache(features.clone());
    let test = SplitData::load(&bench, "test", &source, Dims::of(cfg.model.data_needs()))?;
    // The random baseline's range: the poses of the training split (no features needed).
    let lengths = Lengths { seq_len: cfg.data.window, horizon: cfg.data.horizon };
    let random_cfg = RandomUniformConfig { lengths, seed: args.seed };
    let train_poses = SplitData::load(&bench, &cfg.data.train_split, &source, Dims::of(random_cfg.data_needs()))?;
    let h = cfg.data.horizon;
    let random = random_cfg.init(&device)?.fit(&train_poses.train_stats());
    let constant = ConstantPose::new(h);
    let velocity = ConstantVelocity::new(h);
    let methods: Vec<(&str, &dyn Forecaster, PathBuf)> = vec![
        ("Random", &random, dir.join("baselines").join("random")),
        ("Constant pose", &constant, dir.join("baselines").join("constant-pose")),
        ("Constant velocity", &velocity, dir.join("baselines").join("constant-velocity")),
        ("Exo2EgoPose (tiny)", &rm.model, rm.run.eval_dir()),
    ];
    let mut rows = Vec::new();
    for (name, m, out_dir) in &methods {
        let samples = forecast_split(*m, &test, &device, 64, cfg.data.workers)?;
        let scores = score_samples(h, &samples)?;
        let meta = serde_json::json!({"demo": dir.display().to_string()});
        write_eval_files(out_dir, "test", name, h, &samples, &scores, meta)?;
        rows.push((name.to_string(), scores));
    }
    stage("eval", t);
    times.push(("eval", t.elapsed().as_secs_f64()));

    // 5. Table.
    let table = format_comparison(&rows);
    let header = format!(
        "Synthetic benchmark ({} episodes, {} px), test split, {} samples; Exo2EgoPose tiny after {} steps (checkpoint {}).\n\n",
        bench.manifest.episodes.len(),
        args.image_size,
        rows.first().map_or(0, |r| r.1.samples),
        rm.step,
        rm.checkpoint.display()
    );
    println!();
    print!("{header}{table}");
    std::fs::write(dir.join("table.md"), format!("{header}{table}"))
        .with_context(|| format!("writing {}", dir.join("table.md").display()))?;

    // 6. Overlays: test samples spread over the episodes, with both hands valid at t.
    let t = Instant::now();
    let ov_dir = dir.join("overlays");
    std::fs::create_dir_all(&ov_dir).with_context(|| format!("creating {}", ov_dir.display()))?;
    let mut written = Vec::new();
    let n_ep = test.episodes.len();
    for i in 0..args.overlays.min(n_ep) {
        let e = i * n_ep / args.overlays.max(1);
        let ep = &test.episodes[e].episode;
        let n = ep.num_frames();
        if n <= h {
            continue;
        }
        let pick = (0..n - h)
            .rev()
            .find(|&t| ep.valid[t].iter().filter(|v| **v).count() >= 30 && t >= 9)
            .unwrap_or(n / 2);
        let f = forecast_at(&rm.model, &test, e, pick, &device)?;
        let img = overlay_figure(&test, e, &f, &[1, h.div_ceil(2), h], 4)?;
        let p = ov_dir.join(format!("{}_t{:03}.png", ep.id(), pick));
        datasets::image::write_png(&p, &img)?;
        written.push(p);
    }
    stage("overlays", t);
    times.push(("overlays", t.elapsed().as_secs_f64()));
    let total = t_all.elapsed().as_secs_f64();
    println!();
    println!(
        "[demo] wall time {:.1} s ({})",
        total,
        times.iter().map(|(n, s)| format!("{n} {s:.1} s")).collect::<Vec<_>>().join(", ")
    );
    println!("[demo] forecast file: {}", rm.run.eval_dir().join("test.forecast.json").display());
    for p in &written {
        println!("[demo] overlay: {}", p.display());
    }
    check_margin(&rows, dir)?;
    Ok(())
}

/// Prints whether the trained model beats constant pose on test MPJPE.
fn check_margin(rows: &[(String, hands::metrics::Scores)], dir: &Path) -> anyhow::Result<()> {
    let get = |name: &str| rows.iter().find(|r| r.0.starts_with(name)).and_then(|r| r.1.mpjpe_mm);
    if let (Some(m), Some(c)) = (get("Exo2EgoPose"), get("Constant pose")) {
        println!(
            "[demo] Exo2EgoPose test MPJPE {m:.2} mm vs constant pose {c:.2} mm: {:+.1}% ({})",
            (m - c) / c * 100.0,
            dir.join("table.md").display()
        );
    }
    Ok(())
}
