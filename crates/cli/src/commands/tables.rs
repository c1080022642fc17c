//! `exo2egopose table1|table2 --data DIR --out DIR [--preset tiny] [--seeds N] [--jobs J]`: every
//! method of the paper's Table 1 (or every row of Table 2) trained and evaluated with the same
//! data, recipe, budget and seeds, printed in the paper's layout with mean ± std over seeds next
//! to the paper's numbers (`docs/results.md`).
//!
//! - One run directory per row and seed: `OUT/runs/<row>/seed<S>`, trained by `exo2egopose train`
//!   and evaluated by `exo2egopose eval` as child processes (their output in
//!   `OUT/logs/<row>-seed<S>.log`), so that `--jobs 2` runs two at a time: burn's random state is
//!   process-wide, and one training keeps about one core busy.
//! - Resumable: a run whose evaluation file exists is not retrained; an interrupted training
//!   resumes from its last checkpoint.
//! - Table 1 evaluates on `test` with each run's best-val checkpoint (as `demo`); Table 2, which
//!   the paper reports on `val`, evaluates on `val` with the last checkpoint, so no row is
//!   selected on the split it is scored on.
//! - The parameterless methods (random, constant pose, constant velocity) take one trainer step,
//!   which fits the random baseline's range and changes nothing else; the random baseline's draw
//!   is seeded by the row's seed.
//! - Features: `--features DIR`, else the tiny frozen encoders' cache in `OUT/features`
//!   (extracted once, as `demo` does).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::Context;
use models::MethodConfig;
use models::methods::{ConstantPoseConfig, ConstantVelocityConfig, RandomUniformConfig};
use serde_json::Value;
use train::config::{leaf_table, merge_tables};

/// Which table.
#[derive(Clone, Debug, PartialEq)]
pub enum Table {
    /// Table 1: the comparison methods.
    One,
    /// Table 2: the ablations of Exo2EgoPose.
    Two,
    /// Fig. 6: Exo2EgoPose over a λ_V × λ_F grid.
    Sweep {
        /// λ_V values (rows of the heat map).
        video: Vec<f64>,
        /// λ_F values (columns).
        frame: Vec<f64>,
    },
}

/// Arguments of `table1` / `table2`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Benchmark directory (e.g. the demo's `runs/demo/data`).
    #[arg(long)]
    pub data: PathBuf,
    /// Output directory (run directories, logs, the table).
    #[arg(long)]
    pub out: PathBuf,
    /// Model and training preset size (`tiny` or `paper`).
    #[arg(long, default_value = "tiny")]
    pub preset: String,
    /// Training seeds 0 … N−1.
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// Trainings run at the same time (child processes).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Feature cache (default: `OUT/features`, extracted with the tiny encoders).
    #[arg(long)]
    pub features: Option<PathBuf>,
    /// `key=value` overrides of every run's config (e.g. `train.epochs=1`; the budget of every
    /// row alike).
    #[arg(long = "set")]
    pub set: Vec<String>,
    /// Only these rows (comma-separated keys, e.g. `gcbc,mcil`).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
}

/// Arguments of `sweep` (Fig. 6).
#[derive(clap::Args, Debug)]
pub struct SweepArgs {
    /// Data, output, preset, seeds, jobs, features, overrides as `table2`.
    #[command(flatten)]
    pub common: Args,
    /// λ_V values (the paper: 0.5 … 2.5).
    #[arg(long, value_delimiter = ',', default_values_t = [0.5, 1.0, 1.5, 2.0, 2.5])]
    pub lambda_v: Vec<f64>,
    /// λ_F values (the paper: 0.05 … 0.25).
    #[arg(long, value_delimiter = ',', default_values_t = [0.05, 0.1, 0.15, 0.2, 0.25])]
    pub lambda_f: Vec<f64>,
}

/// Runs `sweep`: the λ_V × λ_F grid, its table, and heat maps of MPJPE and MPJVE.
pub fn sweep(args: SweepArgs) -> anyhow::Result<()> {
    run(Table::Sweep { video: args.lambda_v, frame: args.lambda_f }, args.common)
}

/// The name of the method whose rows Table 2 and the sweep vary.
const EXO2EGOPOSE: &str = models::Exo2EgoPoseConfig::NAME;

/// One row of a table.
struct Row {
    /// Directory name and `--only` key.
    key: String,
    /// Method name.
    method: &'static str,
    /// Preset suffix (`no-gmm`) after the size.
    suffix: &'static str,
    /// The row's own settings (nested tables, e.g. `model.loss.video`), merged as one more
    /// config file after the preset (`OUT/runs/<key>/seed<k>.toml`).
    settings: toml::Table,
    /// Printed label.
    label: String,
    /// The paper's (MPJPE, MPJVE) per benchmark: Table 1 AssemblyHands, Ego-Exo4D, EgoMe-pose;
    /// Table 2 AssemblyHands val.
    paper: &'static [(f64, f64)],
}

fn row(key: &str, method: &'static str, label: &str, paper: &'static [(f64, f64)]) -> Row {
    Row { key: key.into(), method, suffix: "", settings: toml::Table::new(), label: label.into(), paper }
}

fn ablation(key: &'static str, label: &str, paper: &'static [(f64, f64)]) -> Row {
    Row {
        key: key.into(),
        method: EXO2EGOPOSE,
        suffix: key,
        settings: toml::Table::new(),
        label: label.into(),
        paper,
    }
}

/// Table 1: every method of the registry (`models::methods::REGISTRY`), the paper's rows, then
/// the two sanity baselines it lacks.
fn table1() -> Vec<Row> {
    models::methods::REGISTRY.iter().map(|m| row(m.name, m.name, m.table1_label, m.paper)).collect()
}

/// Table 2 (GMM, LMM, VER, CFER marks as the paper's), plus eqs. 19/22 taken literally.
fn table2() -> Vec<Row> {
    vec![
        Row { suffix: "", ..ablation("full", "✓ ✓ ✓ ✓ (full)", &[(25.37, 6.29)]) },
        ablation("glmm-transformer", "T T ✓ ✓", &[(26.44, 6.57)]),
        ablation("no-gmm", "· ✓ ✓ ✓", &[(27.03, 6.56)]),
        ablation("no-lmm", "✓ · ✓ ✓", &[(27.26, 6.48)]),
        ablation("no-glmm", "· · ✓ ✓", &[(30.11, 7.76)]),
        ablation("cfer-only", "· · · ✓", &[(32.94, 8.07)]),
        ablation("ver-only", "· · ✓ ·", &[(33.22, 8.06)]),
        ablation("no-exo", "· · · · (no Exo)", &[(39.70, 8.87)]),
        Row {
            key: "eq21-literal".into(),
            method: EXO2EGOPOSE,
            suffix: "",
            settings: leaf_table(&["model", "glmm_mlp_residual"], false.into()),
            label: "✓ ✓ ✓ ✓, eqs. 19/22 literal (no MLP residual)".into(),
            paper: &[],
        },
    ]
}

/// The λ_V × λ_F grid of Fig. 6: one Exo2EgoPose row per cell.
fn sweep_rows(lv: &[f64], lf: &[f64]) -> Vec<Row> {
    lv.iter()
        .flat_map(|v| lf.iter().map(move |f| (*v, *f)))
        .map(|(v, f)| Row {
            key: format!("lv{v}-lf{f}"),
            method: EXO2EGOPOSE,
            suffix: "",
            settings: merge_tables(
                leaf_table(&["model", "loss", "video"], v.into()),
                leaf_table(&["model", "loss", "frame"], f.into()),
            ),
            label: format!("λ_V = {v}, λ_F = {f}"),
            paper: &[],
        })
        .collect()
}

impl Table {
    fn rows(&self) -> Vec<Row> {
        match self {
            Table::One => table1(),
            Table::Two => table2(),
            Table::Sweep { video, frame } => sweep_rows(video, frame),
        }
    }
    fn name(&self) -> &'static str {
        match self {
            Table::One => "table1",
            Table::Two => "table2",
            Table::Sweep { .. } => "sweep",
        }
    }
    /// Split scored and checkpoint used.
    fn eval(&self) -> (&'static str, &'static str) {
        match self {
            Table::One => ("test", "best"),
            Table::Two | Table::Sweep { .. } => ("val", "last"),
        }
    }
}

/// A (row, seed) run.
struct Job<'a> {
    row: &'a Row,
    seed: u64,
    dir: PathBuf,
    log: PathBuf,
}

fn parameterless(method: &str) -> bool {
    [RandomUniformConfig::NAME, ConstantPoseConfig::NAME, ConstantVelocityConfig::NAME].contains(&method)
}

/// Runs `table1`, `table2` or `sweep`: trains and evaluates every (row, seed) run that has no
/// scores yet, then writes the table over every run that has.
pub fn run(table: Table, args: Args) -> anyhow::Result<()> {
    let t_all = Instant::now();
    let name = table.name();
    let out = &args.out;
    std::fs::create_dir_all(out.join("logs")).with_context(|| format!("creating {}", out.display()))?;
    anyhow::ensure!(
        args.data.join("manifest.json").is_file(),
        "{} is not a benchmark directory (no manifest.json); generate one with `exo2egopose synth` or `demo`",
        args.data.display()
    );
    let all_rows = table.rows();
    let rows = selected_rows(name, &all_rows, &args.only)?;
    let features = features_dir(&args)?;
    let (split, checkpoint) = table.eval();
    let jobs: Vec<Job> = rows
        .iter()
        .flat_map(|r| (0..args.seeds.max(1)).map(move |s| (*r, s)))
        .map(|(row, seed)| Job {
            row,
            seed,
            dir: out.join("runs").join(&row.key).join(format!("seed{seed}")),
            log: out.join("logs").join(format!("{}-seed{seed}.log", row.key)),
        })
        .collect();
    let todo: Vec<&Job> = jobs.iter().filter(|j| !scores_path(j, split).is_file()).collect();
    println!(
        "[{name}] {} rows × {} seeds: {} runs, {} to train and evaluate ({} at a time)",
        rows.len(),
        args.seeds.max(1),
        jobs.len(),
        todo.len(),
        args.jobs.max(1)
    );
    let failures = run_jobs(name, todo, &args, &features, split, checkpoint)?;
    // The table over every run that has its scores.
    let mut results = Vec::new();
    for r in &rows {
        let mut per_seed = Vec::new();
        for j in jobs.iter().filter(|j| std::ptr::eq(j.row, *r)) {
            if let Ok(v) = read_scores(&scores_path(j, split)) {
                per_seed.push((j.seed, v));
            }
        }
        results.push((*r, per_seed));
    }
    let text = format_table(&table, &args, split, checkpoint, &results);
    println!();
    print!("{text}");
    let json = table_json(&table, &args, split, checkpoint, &results);
    util::fsio::write_atomic(&out.join(format!("{name}.md")), text.as_bytes())
        .with_context(|| format!("writing {}", out.join(format!("{name}.md")).display()))?;
    let json = serde_json::to_string_pretty(&json)? + "\n";
    util::fsio::write_atomic(&out.join(format!("{name}.json")), json.as_bytes())
        .with_context(|| format!("writing {}", out.join(format!("{name}.json")).display()))?;
    if let Table::Sweep { video, frame } = &table {
        sweep_heat_maps(name, out, split, video, frame, &results)?;
    }
    println!(
        "[{name}] wall time {:.1} s; {}",
        t_all.elapsed().as_secs_f64(),
        out.join(format!("{name}.md")).display()
    );
    if !failures.is_empty() {
        anyhow::bail!("{} runs failed: {}", failures.len(), failures.join("; "));
    }
    Ok(())
}

/// The rows `--only` keeps (all when it is empty); an unknown key is an error listing the rows.
fn selected_rows<'a>(name: &str, all_rows: &'a [Row], only: &[String]) -> anyhow::Result<Vec<&'a Row>> {
    if let Some(bad) = only.iter().find(|o| !all_rows.iter().any(|r| r.key == **o)) {
        let keys: Vec<&str> = all_rows.iter().map(|r| r.key.as_str()).collect();
        anyhow::bail!("{name}: unknown row `{bad}` (rows: {keys:?})");
    }
    Ok(all_rows.iter().filter(|r| only.is_empty() || only.contains(&r.key)).collect())
}

/// `--features`, else the tiny frozen encoders' cache in `OUT/features` (extracted once).
fn features_dir(args: &Args) -> anyhow::Result<PathBuf> {
    if let Some(f) = &args.features {
        return Ok(f.clone());
    }
    anyhow::ensure!(
        args.preset == "tiny",
        "the `{}` preset needs --features (a cache of the full-size encoders)",
        args.preset
    );
    let f = args.out.join("features");
    super::extract::run(super::extract::Args::tiny(args.data.clone(), f.clone(), false))?;
    Ok(f)
}

/// Runs `todo` on `--jobs` threads, each job a child process; the failures, one line each.
fn run_jobs(
    name: &str,
    todo: Vec<&Job>,
    args: &Args,
    features: &Path,
    split: &str,
    checkpoint: &str,
) -> anyhow::Result<Vec<String>> {
    let exe = std::env::current_exe().context("locating the exo2egopose executable")?;
    let queue = Mutex::new(todo.into_iter());
    let failures = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..args.jobs.max(1) {
            s.spawn(|| {
                while let Some(job) = queue.lock().map(|mut q| q.next()).unwrap_or(None) {
                    let t = Instant::now();
                    match run_job(&exe, job, args, features, split, checkpoint) {
                        Ok(()) => println!(
                            "[{name}] {} seed {}: done in {:.0} s",
                            job.row.key,
                            job.seed,
                            t.elapsed().as_secs_f64()
                        ),
                        Err(e) => {
                            println!("[{name}] {} seed {}: FAILED: {e:#}", job.row.key, job.seed);
                            if let Ok(mut f) = failures.lock() {
                                f.push(format!("{} seed {}: {e:#}", job.row.key, job.seed));
                            }
                        }
                    }
                }
            });
        }
    });
    Ok(failures.into_inner().unwrap_or_default())
}

/// Fig. 6's two heat maps (MPJPE, MPJVE; λ_V down, λ_F across, the mean over seeds per cell).
fn sweep_heat_maps(
    name: &str,
    out: &Path,
    split: &str,
    video: &[f64],
    frame: &[f64],
    results: &[(&Row, Vec<(u64, Figures)>)],
) -> anyhow::Result<()> {
    for (metric, pick) in [("mpjpe", 0usize), ("mpjve", 1)] {
        let values: Vec<Vec<Option<f64>>> = video
            .iter()
            .map(|v| {
                frame
                    .iter()
                    .map(|f| {
                        let key = format!("lv{v}-lf{f}");
                        let (_, per_seed) = results.iter().find(|(r, _)| r.key == key)?;
                        let xs: Vec<Option<f64>> =
                            per_seed.iter().map(|(_, x)| if pick == 0 { x.mpjpe } else { x.mpjve }).collect();
                        mean_std(&xs).map(|m| m.0)
                    })
                    .collect()
            })
            .collect();
        let map = datasets::chart::HeatMap {
            title: format!("{} (mm) on {split}, mean over seeds", metric.to_uppercase()),
            x_title: "λ_F".into(),
            y_title: "λ_V".into(),
            x_labels: frame.iter().map(|f| format!("{f}")).collect(),
            y_labels: video.iter().map(|v| format!("{v}")).collect(),
            values,
            decimals: 2,
        };
        let path = out.join(format!("sweep_{metric}.png"));
        datasets::chart::save_png(&map.render(640, 480)?, &path)?;
        println!("[{name}] heat map: {}", path.display());
    }
    Ok(())
}

fn scores_path(job: &Job, split: &str) -> PathBuf {
    job.dir.join("eval").join(format!("{split}.json"))
}

/// Trains (or resumes) and evaluates one run, each as a child process writing to the job's log.
fn run_job(
    exe: &Path,
    job: &Job,
    args: &Args,
    features: &Path,
    split: &str,
    checkpoint: &str,
) -> anyhow::Result<()> {
    let preset = format!(
        "{}{}",
        args.preset,
        if job.row.suffix.is_empty() { String::new() } else { format!("-{}", job.row.suffix) }
    );
    let mut train = vec![
        "train".to_string(),
        "--method".into(),
        job.row.method.into(),
        "--preset".into(),
        preset,
        "--data".into(),
        args.data.display().to_string(),
        "--features".into(),
        features.display().to_string(),
        "--out".into(),
        job.dir.display().to_string(),
        "--seed".into(),
        job.seed.to_string(),
    ];
    if job.dir.join("config.toml").is_file() {
        train.push("--resume".into());
    }
    let mut settings = job.row.settings.clone();
    if parameterless(job.row.method) {
        settings = merge_tables(settings, leaf_table(&["train", "max_steps"], 1.into()));
    }
    if job.row.method == RandomUniformConfig::NAME {
        let seed = i64::try_from(job.seed).context("seed beyond TOML's integers")?;
        settings = merge_tables(settings, leaf_table(&["model", "seed"], seed.into()));
    }
    if !settings.is_empty() {
        let file = job.dir.with_extension("toml");
        if let Some(parent) = file.parent() {
            std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
        }
        let text = toml::to_string(&settings).context("row settings as TOML")?;
        util::fsio::write_atomic(&file, text.as_bytes())
            .with_context(|| format!("writing {}", file.display()))?;
        train.extend(["--config".into(), file.display().to_string()]);
    }
    for s in &args.set {
        train.extend(["--set".into(), s.clone()]);
    }
    child(exe, &train, &job.log)?;
    let eval =
        ["eval", "--run", &job.dir.display().to_string(), "--split", split, "--checkpoint", checkpoint]
            .map(String::from);
    child(exe, &eval, &job.log)
}

/// Runs this binary with `argv`, its output appended to `log` (also `table3`'s runner).
pub(super) fn child(exe: &Path, argv: &[String], log: &Path) -> anyhow::Result<()> {
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .with_context(|| format!("opening {}", log.display()))?;
    writeln!(f, "$ exo2egopose {}", argv.join(" ")).with_context(|| format!("writing {}", log.display()))?;
    let err = f.try_clone().with_context(|| format!("opening {}", log.display()))?;
    let status = Command::new(exe)
        .args(argv)
        .stdin(Stdio::null())
        .stdout(Stdio::from(f))
        .stderr(Stdio::from(err))
        .status()
        .with_context(|| format!("starting {}", exe.display()))?;
    let command = argv.iter().take_while(|a| !a.starts_with("--")).cloned().collect::<Vec<_>>().join(" ");
    anyhow::ensure!(status.success(), "`exo2egopose {command}` failed ({status}); see {}", log.display());
    Ok(())
}

/// The figures a table reads from an evaluation file.
#[derive(Debug, Clone, Copy)]
struct Figures {
    samples: f64,
    mpjpe: Option<f64>,
    mpjve: Option<f64>,
    final_mm: Option<f64>,
}

fn read_scores(path: &Path) -> anyhow::Result<Figures> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let v: Value = serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let f = |k: &str| v.get(k).and_then(Value::as_f64);
    Ok(Figures {
        samples: f("samples").unwrap_or(0.0),
        mpjpe: f("mpjpe_mm"),
        mpjve: f("mpjve_mm"),
        final_mm: f("final_mm"),
    })
}

/// Mean and sample standard deviation (0 for one value); `None` when a value is missing.
fn mean_std(xs: &[Option<f64>]) -> Option<(f64, f64)> {
    let v: Option<Vec<f64>> = xs.iter().copied().collect();
    let v = v?;
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 { v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    Some((mean, var.sqrt()))
}

fn pm(x: Option<(f64, f64)>) -> String {
    x.map_or_else(|| "—".into(), |(m, s)| format!("{m:.2} ± {s:.2}"))
}

type Results<'a> = [(&'a Row, Vec<(u64, Figures)>)];

fn format_table(table: &Table, args: &Args, split: &str, checkpoint: &str, results: &Results) -> String {
    let samples = results.iter().flat_map(|r| r.1.iter()).map(|(_, f)| f.samples).next().unwrap_or(0.0);
    let mut s = format!(
        "{}: {} split ({samples} samples), `{}` preset, {} training seed(s), {} checkpoint; ours = mean ± std over seeds, mm{}.\n\n",
        match table {
            Table::One => "Table 1 (comparison methods)",
            Table::Two => "Table 2 (ablations of Exo2EgoPose; marks: GMM LMM VER CFER)",
            Table::Sweep { .. } => "Fig. 6 (Exo2EgoPose over λ_V × λ_F)",
        },
        split,
        args.preset,
        args.seeds.max(1),
        checkpoint,
        if args.set.is_empty() { String::new() } else { format!("; overrides: {}", args.set.join(" ")) }
    );
    match table {
        Table::One => {
            s.push_str("| Method | MPJPE ↓ | MPJVE ↓ | final MPJPE | seeds | paper AssemblyHands | paper Ego-Exo4D | paper EgoMe-pose |\n");
            s.push_str("|---|---:|---:|---:|---:|---:|---:|---:|\n");
        }
        Table::Two | Table::Sweep { .. } => {
            s.push_str("| Row | MPJPE ↓ | MPJVE ↓ | final MPJPE | seeds | paper (AssemblyHands val) |\n");
            s.push_str("|---|---:|---:|---:|---:|---:|\n");
        }
    }
    for (row, per_seed) in results {
        let col = |f: fn(&Figures) -> Option<f64>| {
            pm(mean_std(&per_seed.iter().map(|(_, x)| f(x)).collect::<Vec<_>>()))
        };
        let paper: Vec<String> = row.paper.iter().map(|(a, b)| format!("{a:.2} / {b:.2}")).collect();
        let width = if *table == Table::One { 3 } else { 1 };
        let paper: Vec<String> =
            (0..width).map(|i| paper.get(i).cloned().unwrap_or_else(|| "—".into())).collect();
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            row.label,
            col(|f| f.mpjpe),
            col(|f| f.mpjve),
            col(|f| f.final_mm),
            per_seed.len(),
            paper.join(" | ")
        ));
    }
    s
}

fn table_json(table: &Table, args: &Args, split: &str, checkpoint: &str, results: &Results) -> Value {
    let rows: Vec<Value> = results
        .iter()
        .map(|(row, per_seed)| {
            let get = |f: fn(&Figures) -> Option<f64>| {
                mean_std(&per_seed.iter().map(|(_, x)| f(x)).collect::<Vec<_>>())
            };
            let ms = |x: Option<(f64, f64)>| {
                x.map_or(Value::Null, |(m, s)| serde_json::json!({"mean": m, "std": s}))
            };
            serde_json::json!({
                "row": row.key,
                "method": row.method,
                "label": row.label,
                "seeds": per_seed.iter().map(|(s, _)| *s).collect::<Vec<_>>(),
                "mpjpe_mm": per_seed.iter().map(|(_, f)| f.mpjpe).collect::<Vec<_>>(),
                "mpjve_mm": per_seed.iter().map(|(_, f)| f.mpjve).collect::<Vec<_>>(),
                "final_mm": per_seed.iter().map(|(_, f)| f.final_mm).collect::<Vec<_>>(),
                "mpjpe": ms(get(|f| f.mpjpe)),
                "mpjve": ms(get(|f| f.mpjve)),
                "paper": row.paper.iter().map(|(a, b)| serde_json::json!([a, b])).collect::<Vec<_>>(),
            })
        })
        .collect();
    serde_json::json!({
        "table": table.name(),
        "split": split,
        "checkpoint": checkpoint,
        "preset": args.preset,
        "overrides": args.set,
        "rows": rows,
    })
}
