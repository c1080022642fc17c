//! `exo2egopose demo [--out DIR]`: the main job, end to end on two CPU cores (`docs/demo.md`).
//!
//! 1. `synth`: the synthetic ego-exo benchmark → `DIR/data` (48 episodes, 64 px);
//! 2. `extract`: tiny frozen encoders → `DIR/features`;
//! 3. `train`: Exo2EgoPose `tiny` → `DIR/runs/exo2egopose` (resumed if it exists); with
//!    `--ablations` also the `tiny-no-exo` row of Table 2 (no Exo supervision, no GLMM: GR-1 with
//!    the pose head) → `DIR/runs/no-exo` and the Exo upper bound `tiny-exo-input` (the Exo
//!    targets also given as inputs) → `DIR/runs/exo-input`, with the same budget and seed; with `--seeds 0,1,2` every
//!    run once per training seed (`DIR/runs/<name>-seed<S>`; the run of `--seed` keeps the plain
//!    name, so an earlier demo is reused), and a mean ± std table;
//! 4. evaluation on `test` with the fixed protocol of docs/design.md §3 → `DIR/runs/exo2egopose/eval/`,
//!    and the random, constant-pose and constant-velocity baselines → `DIR/baselines/<name>/`;
//! 5. the table (Exo2EgoPose against the baselines) → stdout and `DIR/table.md`;
//! 6. overlay figures of test forecasts → `DIR/overlays/*.png`.
//!
//! A stage whose output exists is not redone (a cache resumes, a finished run is only evaluated).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use burn::tensor::Device;
use eval::protocol::{Evaluation, write_eval_files};
use eval::report::Report;
use eval::table::format_report_comparison;
use models::methods::{ConstantPose, ConstantVelocity, Lengths, RandomUniformConfig};
use models::{Exo2EgoPoseConfig, Forecaster, Method, MethodConfig};
use train::config::Layer;
use train::data::{Dims, FeatureSource, SplitData, open_benchmark};
use train::forecast::{forecast_at, overlay_figure};
use train::progress::ProgressMode;
use train::trainer::{RunModel, TrainError, TrainOptions, Which, load_run_model, resolve_experiment, train};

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
    /// The benchmark's validity rule (`synth --validity`): `ego` or `multi-view`.
    #[arg(long, default_value = "ego")]
    pub validity: datasets::synth::ValidityRule,
    /// `key=value` overrides of the training config (e.g. `train.epochs=1`).
    #[arg(long = "set")]
    pub set: Vec<String>,
    /// Number of overlay figures.
    #[arg(long, default_value_t = 3)]
    pub overlays: usize,
    /// Extract with the tiny encoders' seeded random stand-ins instead of the committed
    /// pretrained tiny MAE, DINOv2 and CLIP text.
    #[arg(long)]
    pub random_encoders: bool,
    /// Also train the `tiny-no-exo` preset (Table 2's last row) and the Exo upper bound
    /// `tiny-exo-input` with the same budget and seed.
    #[arg(long)]
    pub ablations: bool,
    /// Training seeds (comma-separated): every run once per seed, and a mean ± std table over
    /// them (default: `--seed` alone). The benchmark always comes from `--seed`.
    #[arg(long, value_delimiter = ',')]
    pub seeds: Vec<u64>,
}

/// A trained run of the demo.
struct Trained {
    /// Table label.
    label: String,
    /// Training seed.
    seed: u64,
    /// Run directory.
    dir: PathBuf,
}

fn stage(name: &str, t: Instant) {
    println!("[demo] {name} done in {:.1} s", t.elapsed().as_secs_f64());
}

/// The trained presets: (preset, run name, table label).
type Preset = (&'static str, &'static str, &'static str);

/// One evaluated row of the table: its label and its report.
type Row = (String, Report);

/// Runs `demo`: the six stages of the module docs in order, each timed.
pub fn run(args: Args) -> anyhow::Result<()> {
    let t_all = Instant::now();
    let dir = &args.out;
    let data = dir.join("data");
    let features = dir.join("features");
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut times = Vec::new();

    // 1. Synthetic benchmark.
    let t = Instant::now();
    synth_stage(&args, &data)?;
    stage("synth", t);
    times.push(("synth", t.elapsed().as_secs_f64()));

    // 2. Features (tiny encoders; an existing cache of the same spec resumes).
    let t = Instant::now();
    super::extract::run(super::extract::Args::tiny(data.clone(), features.clone(), args.random_encoders))?;
    stage("extract", t);
    times.push(("extract", t.elapsed().as_secs_f64()));

    // 3. Train Exo2EgoPose tiny (and the no-Exo row), once per training seed.
    let t = Instant::now();
    let seeds = if args.seeds.is_empty() { vec![args.seed] } else { args.seeds.clone() };
    let mut presets: Vec<Preset> = vec![("tiny", "exo2egopose", "Exo2EgoPose (tiny)")];
    if args.ablations {
        presets.push(("tiny-no-exo", "no-exo", "No Exo (tiny-no-exo)"));
        presets.push(("tiny-exo-input", "exo-input", "Exo upper bound (tiny-exo-input)"));
    }
    let trained = train_stage(&args, &data, &features, &seeds, &presets)?;
    stage("train", t);
    times.push(("train", t.elapsed().as_secs_f64()));

    // 4. Evaluate on test: Exo2EgoPose and the baselines.
    let t = Instant::now();
    let device = train::device::DeviceSpec::Cpu.device()?;
    let rm = load_run_model::<Exo2EgoPoseConfig>(&trained[0].dir, Which::Best, &device)?;
    let ev = eval_stage(&args, &data, &features, &device, &rm, &trained, seeds[0])?;
    stage("eval", t);
    times.push(("eval", t.elapsed().as_secs_f64()));

    // 5. Tables.
    write_tables(&args, &ev, &presets, &seeds, rm.step)?;

    // 6. Overlays: test samples spread over the episodes, with both hands valid at t.
    let t = Instant::now();
    let h = rm.config.horizon();
    let written = write_overlays(dir, &ev.test, &rm, &device, args.overlays, h)?;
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
    println!("[demo] per-horizon curves: {}", dir.join("per_horizon.png").display());
    for p in &written {
        println!("[demo] overlay: {}", p.display());
    }
    check_margin(&ev.rows, dir)?;
    Ok(())
}

/// Stage 1: the synthetic benchmark in `data`, unless a complete one is there (an incomplete
/// one is removed first).
fn synth_stage(args: &Args, data: &Path) -> anyhow::Result<()> {
    if data.join("manifest.json").is_file() {
        let bench = datasets::Benchmark::open(data)?;
        let rule = bench.manifest.source.get("validity").and_then(|v| v.as_str()).unwrap_or("ego");
        if rule != args.validity.name() {
            anyhow::bail!(
                "{} holds a benchmark with validity `{rule}`, not `{}`; choose another --out",
                data.display(),
                args.validity.name()
            );
        }
        println!("[demo] benchmark {} exists; reusing it", data.display());
    } else {
        if data.exists() {
            std::fs::remove_dir_all(data)
                .with_context(|| format!("removing the incomplete {}", data.display()))?;
        }
        super::synth::run(super::synth::Args {
            out: data.to_path_buf(),
            episodes: args.episodes,
            seed: args.seed,
            image_size: args.image_size,
            fps: datasets::synth::SynthConfig::default().fps,
            exo_views: 1,
            validity: args.validity,
        })?;
    }
    Ok(())
}

/// Stage 3: trains every preset once per training seed (resuming a run that exists); the first
/// run returned is `--seed`'s first preset, the one the table and overlays use.
fn train_stage(
    args: &Args,
    data: &Path,
    features: &Path,
    seeds: &[u64],
    presets: &[Preset],
) -> anyhow::Result<Vec<Trained>> {
    let dir = &args.out;
    let mut trained = Vec::new();
    for &seed in seeds {
        for (preset, name, label) in presets {
            let run = if seed == args.seed {
                dir.join("runs").join(name)
            } else {
                dir.join("runs").join(format!("{name}-seed{seed}"))
            };
            let mut layers = vec![
                Layer::Set(format!("data.benchmark={}", toml_string(&data.display().to_string()))),
                Layer::Set(format!("data.features={}", toml_string(&features.display().to_string()))),
                Layer::Set(format!("seed={seed}")),
            ];
            layers.extend(args.set.iter().cloned().map(Layer::Set));
            let resolved = resolve_experiment::<Exo2EgoPoseConfig>(preset, &layers)?;
            let resume = run.join("config.toml").is_file();
            let out = match train(&TrainOptions {
                run: run.clone(),
                config: Some(resolved),
                resume,
                progress: ProgressMode::auto(),
                stop_after_steps: None,
            }) {
                Ok(out) => out,
                Err(e @ TrainError::ConfigChanged { .. }) => {
                    return Err(anyhow::Error::new(e).context(format!(
                        "{} holds a run of an earlier demo with another config: remove it, or use --out for a new demo directory",
                        run.display()
                    )));
                }
                Err(e) => return Err(anyhow::Error::new(e).context(format!("training {}", run.display()))),
            };
            println!(
                "[demo] {label} seed {seed}: {} steps ({} per epoch)",
                out.global_step, out.steps_per_epoch
            );
            trained.push(Trained { label: label.to_string(), seed, dir: run });
        }
    }
    Ok(trained)
}

/// What stage 4 leaves for the tables and overlays.
struct Evaluated {
    /// The benchmark.
    bench: datasets::Benchmark,
    /// Its test split.
    test: SplitData,
    /// The main table: the baselines, then every trained row of the first seed.
    rows: Vec<Row>,
    /// Every trained run: (label, training seed, report).
    per_seed: Vec<(String, u64, Report)>,
}

/// Stage 4: evaluates the random, constant-pose and constant-velocity baselines and every
/// trained run on the test split with the fixed protocol, writing each one's eval files.
/// `rm` is the first trained run, already loaded; `first_seed` picks the main table's rows.
fn eval_stage(
    args: &Args,
    data: &Path,
    features: &Path,
    device: &Device,
    rm: &RunModel<Exo2EgoPoseConfig>,
    trained: &[Trained],
    first_seed: u64,
) -> anyhow::Result<Evaluated> {
    let dir = &args.out;
    let run_dir = &trained[0].dir;
    let cfg = &rm.config;
    let bench = open_benchmark(data)?;
    let source = FeatureSource::Cache(features.to_path_buf());
    let test = SplitData::load(&bench, "test", &source, Dims::of(cfg.model.data_needs()))?;
    // The random baseline's range: the poses of the training split (no features needed).
    let lengths = Lengths { seq_len: cfg.window(), horizon: cfg.horizon() };
    let random_cfg = RandomUniformConfig { lengths, seed: args.seed };
    let train_poses =
        SplitData::load(&bench, &cfg.data.train_split, &source, Dims::of(random_cfg.data_needs()))?;
    let h = cfg.horizon();
    let random = random_cfg.init(device)?.fit(&train_poses.train_stats());
    let constant = ConstantPose::new(h);
    let velocity = ConstantVelocity::new(h);
    let methods: Vec<(&str, &dyn Forecaster, PathBuf)> = vec![
        ("Random", &random, dir.join("baselines").join("random")),
        ("Constant pose (last valid)", &constant, dir.join("baselines").join("constant-pose")),
        ("Constant velocity (last two valid)", &velocity, dir.join("baselines").join("constant-velocity")),
    ];
    let workers = cfg.data.workers;
    let evaluate = |name: &str, m: &dyn Forecaster, out_dir: &Path| -> anyhow::Result<Report> {
        let Evaluation { samples, report } = eval::protocol::evaluate(m, &test, device, 64, workers)?;
        let meta = serde_json::json!({"demo": dir.display().to_string()});
        write_eval_files(out_dir, "test", name, h, &samples, &report, meta)?;
        Ok(report)
    };
    let mut rows = Vec::new();
    for (name, m, out_dir) in &methods {
        rows.push((name.to_string(), evaluate(name, *m, out_dir)?));
    }
    // Every trained run; the first seed's rows go into the main table.
    let mut per_seed: Vec<(String, u64, Report)> = Vec::new();
    for tr in trained {
        let report = if tr.dir == *run_dir {
            evaluate(&tr.label, &rm.model, &rm.run.eval_dir())?
        } else {
            let other = load_run_model::<Exo2EgoPoseConfig>(&tr.dir, Which::Best, device)?;
            evaluate(&tr.label, &other.model, &other.run.eval_dir())?
        };
        per_seed.push((tr.label.clone(), tr.seed, report.clone()));
        if tr.seed == first_seed {
            rows.push((tr.label.clone(), report));
        }
    }
    Ok(Evaluated { bench, test, rows, per_seed })
}

/// Stage 5: the comparison table (and, over several seeds, the mean ± std table) → stdout and
/// `DIR/table.md`; the per-horizon curves → `DIR/per_horizon.png`. `best_step` is the step of
/// the Exo2EgoPose checkpoint evaluated.
fn write_tables(
    args: &Args,
    ev: &Evaluated,
    presets: &[Preset],
    seeds: &[u64],
    best_step: usize,
) -> anyhow::Result<()> {
    let dir = &args.out;
    let rows = &ev.rows;
    let mut table = format_report_comparison(rows);
    if seeds.len() > 1 {
        let reference = rows.iter().find(|r| r.0.starts_with("Constant pose")).map(|r| &r.1);
        let labels: Vec<&str> = presets.iter().map(|p| p.2).collect();
        table.push_str(&seed_table(&labels, seeds, &ev.per_seed, reference));
    }
    let header = format!(
        "Synthetic benchmark ({} episodes, {} px), test split, {} samples; trained runs: tiny recipe, training seed {}, the checkpoint with the best val MPJPE (step {} for Exo2EgoPose). Baselines: each joint's last valid value in the observed window (constant pose), the velocity of its last two valid values (constant velocity).\n\n",
        ev.bench.manifest.episodes.len(),
        args.image_size,
        rows.first().map_or(0, |r| r.1.scores.samples),
        seeds[0],
        best_step
    );
    println!();
    print!("{header}{table}");
    std::fs::write(dir.join("table.md"), format!("{header}{table}"))
        .with_context(|| format!("writing {}", dir.join("table.md").display()))?;
    // The per-horizon curves of every row but Random (hundreds of mm: it would flatten the rest).
    let curves: Vec<(&str, &[Option<f64>])> = rows
        .iter()
        .filter(|r| r.0 != "Random")
        .map(|r| (r.0.as_str(), r.1.scores.per_horizon_mm.as_slice()))
        .collect();
    let mut plot = eval::plot::per_horizon_plot(&curves);
    plot.title = "MPJPE per forecast step, test split (Random left out)".into();
    datasets::chart::save_png(&plot.render(900, 560)?, &dir.join("per_horizon.png"))?;
    Ok(())
}

/// Stage 6: overlay figures of `n` test forecasts of `rm` at steps 1, ⌈h/2⌉ and h →
/// `DIR/overlays/<episode>_t<t>.png`; returns the files written.
fn write_overlays(
    dir: &Path,
    test: &SplitData,
    rm: &RunModel<Exo2EgoPoseConfig>,
    device: &Device,
    n: usize,
    h: usize,
) -> anyhow::Result<Vec<PathBuf>> {
    let ov_dir = dir.join("overlays");
    std::fs::create_dir_all(&ov_dir).with_context(|| format!("creating {}", ov_dir.display()))?;
    let mut written = Vec::new();
    for (e, pick) in super::showcase_samples(test, n, h) {
        let ep = &test.episodes[e].episode;
        let f = forecast_at(&rm.model, test, e, pick, device)?;
        let img = overlay_figure(test, e, &f, &[1, h.div_ceil(2), h], 4)?;
        let p = ov_dir.join(format!("{}_t{:03}.png", ep.id(), pick));
        datasets::image::write_png(&p, &img)?;
        written.push(p);
    }
    Ok(written)
}

/// Prints, for every trained row, its MPJPE against the last-valid constant pose and the horizon
/// steps at which it is better.
fn check_margin(rows: &[Row], dir: &Path) -> anyhow::Result<()> {
    let Some(c) = rows.iter().find(|r| r.0.starts_with("Constant pose")).map(|r| &r.1.scores) else {
        return Ok(());
    };
    for (name, m, b) in rows
        .iter()
        .filter(|r| !r.0.starts_with("Random") && !r.0.starts_with("Constant"))
        .map(|r| (&r.0, &r.1.scores, &r.1.breakdown))
    {
        let (Some(mm), Some(cm)) = (m.mpjpe_mm, c.mpjpe_mm) else { continue };
        let better: Vec<String> = m
            .per_horizon_mm
            .iter()
            .zip(&c.per_horizon_mm)
            .enumerate()
            .filter(|(_, (a, b))| matches!((a, b), (Some(a), Some(b)) if a < b))
            .map(|(k, _)| (k + 1).to_string())
            .collect();
        println!(
            "[demo] {name}: test MPJPE {mm:.2} mm vs constant pose (last valid) {cm:.2} mm ({:+.1}%); better at horizon steps [{}] of {} ({})",
            (mm - cm) / cm * 100.0,
            better.join(", "),
            m.per_horizon_mm.len(),
            dir.join("table.md").display()
        );
        let above: Vec<String> = b
            .validity_f1_per_step
            .iter()
            .zip(&b.repeat_last_validity_f1_per_step)
            .enumerate()
            .filter(|(_, (a, r))| matches!((a, r), (Some(a), Some(r)) if a > r))
            .map(|(k, _)| (k + 1).to_string())
            .collect();
        if let (Some(f), Some(r)) = (b.validity_f1, b.repeat_last_validity_f1) {
            println!(
                "[demo] {name}: validity F1 {f:.3} vs repeat last validity {r:.3}; above it at horizon steps [{}] of {}",
                above.join(", "),
                b.validity_f1_per_step.len()
            );
        }
    }
    Ok(())
}

/// Mean ± sample standard deviation over training seeds of each trained row, with the
/// last-valid constant pose (`reference`, deterministic) on the same samples: the overall
/// figures, the MPJPE of the joints the ego camera does not see at t (hidden joints of a hand in
/// view; hands out of the ego view), the camera-stabilised MPJVE and the validity F1.
fn seed_table(
    labels: &[&str],
    seeds: &[u64],
    per_seed: &[(String, u64, Report)],
    reference: Option<&Report>,
) -> String {
    use std::fmt::Write as _;
    type Figure = fn(&Report) -> Option<f64>;
    let figures: [(&str, Figure); 8] = [
        ("MPJPE ↓", |r| r.scores.mpjpe_mm),
        ("MPJVE ↓", |r| r.scores.mpjve_mm),
        ("step 1", |r| r.scores.per_horizon_mm.first().copied().flatten()),
        ("step 10", |r| r.scores.per_horizon_mm.last().copied().flatten()),
        ("hidden joints", |r| r.breakdown.by_ego_visibility.hidden_hand_in_view.mpjpe_mm),
        ("hand out of view", |r| r.breakdown.by_ego_visibility.hand_out_of_view.mpjpe_mm),
        ("stabilised MPJVE", |r| r.stabilised.stabilised_mpjve_mm),
        ("validity F1", |r| r.breakdown.validity_f1),
    ];
    let stats = |v: &[f64], digits: usize| -> String {
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let sd = if v.len() > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        } else {
            0.0
        };
        format!("{mean:.digits$} ± {sd:.digits$}")
    };
    let digits = |name: &str| if name == "validity F1" { 3 } else { 2 };
    let seeds_text: Vec<String> = seeds.iter().map(u64::to_string).collect();
    let mut s = String::new();
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "Over training seeds {} (mean ± sample std; mm, validity F1 without unit). Hidden joints: joints the ego camera does not see at t whose hand it sees; hand out of view: joints of a hand it does not see at all (root-aligned MPJPE of each group):",
        seeds_text.join(", ")
    );
    let _ = writeln!(s);
    let names: Vec<&str> = figures.iter().map(|f| f.0).collect();
    let _ = writeln!(s, "| Method | {} |", names.join(" | "));
    let _ = writeln!(s, "|---|{}", "---:|".repeat(figures.len()));
    if let Some(r) = reference {
        let cells: Vec<String> = figures
            .iter()
            .map(|(name, f)| f(r).map_or("—".into(), |x| format!("{x:.prec$}", prec = digits(name))))
            .collect();
        let _ = writeln!(s, "| Constant pose (last valid) | {} |", cells.join(" | "));
    }
    for label in labels {
        let rows: Vec<&Report> = per_seed.iter().filter(|r| r.0 == *label).map(|r| &r.2).collect();
        let cells: Vec<String> = figures
            .iter()
            .map(|(name, f)| {
                let v: Vec<f64> = rows.iter().filter_map(|r| f(r)).collect();
                if v.is_empty() { "—".into() } else { stats(&v, digits(name)) }
            })
            .collect();
        let _ = writeln!(s, "| {label} | {} |", cells.join(" | "));
    }
    s
}
