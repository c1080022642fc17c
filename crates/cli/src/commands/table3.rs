//! `exo2egopose table3 --teacher RUN --python PY --out DIR [--data DIR] [--preset tiny|smoke]
//! [--seeds N] [--jobs J]`: the paper's Table 3 on the Meta-World suite (docs/robot.md): the GR-1
//! student without a teacher and distilled from an Exo2EgoPose run, each trained (`robot train`)
//! and scored over chains of five subtasks (`robot eval`) with the same data, budget, seeds and
//! chains, mean ± std over seeds next to the paper's CALVIN figures.
//!
//! Every run is a child process writing to `OUT/logs/<row>-seed<S>.log`; a finished evaluation
//! (`OUT/runs/<row>/seed<S>/eval/table3_row.json`) is not redone, an unfinished training resumes,
//! so an interrupted table continues where it stopped. Without `--data` the suite is collected
//! first into `OUT/data` (resumable too). Seed S trains with seed S and scores the chains of seed S
//! for both rows, so the rows face the same chains.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::Context;
use serde_json::{Value, json};

use super::tables::child;

/// Arguments of `table3`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A trained Exo2EgoPose run: the teacher (e.g. the demo's).
    #[arg(long)]
    pub teacher: PathBuf,
    /// A Python with scripts/robot/requirements.txt (collection and rollouts).
    #[arg(long, default_value = "python3")]
    pub python: String,
    /// Output directory (data, runs, logs, table3.md, table3.json).
    #[arg(long)]
    pub out: PathBuf,
    /// A collected suite (`training/`, `validation/`); default: collect into OUT/data.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// `tiny` (10 demos a task, the `tiny` recipe, 20 chains) or `smoke` (3 demos, 150 steps,
    /// 3 chains: the whole pipeline in a few minutes).
    #[arg(long, default_value = "tiny")]
    pub preset: String,
    /// Seeds 0 … N−1.
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// Runs at a time.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Chains per run (default: the preset's).
    #[arg(long)]
    pub chains: Option<usize>,
    /// `key=value` overrides for every `robot train`.
    #[arg(long = "set")]
    pub set: Vec<String>,
}

/// What a preset fixes.
struct Budget {
    demos: usize,
    val_demos: usize,
    chains: usize,
    train: Vec<String>,
}

fn budget(preset: &str) -> anyhow::Result<Budget> {
    match preset {
        "tiny" => Ok(Budget { demos: 10, val_demos: 2, chains: 20, train: vec![] }),
        "smoke" => Ok(Budget {
            demos: 3,
            val_demos: 1,
            chains: 3,
            train: vec!["train.max_steps=150".into(), "train.log_every=50".into()],
        }),
        o => anyhow::bail!("unknown table3 preset `{o}` (tiny, smoke)"),
    }
}

/// The rows, in table order: key, label, whether the teacher is used.
const ROWS: [(&str, &str, bool); 2] =
    [("gr1", "GR-1 (no teacher)", false), ("gr1-exo2egopose", "GR-1 distilled from Exo2EgoPose", true)];

/// The paper's Table 3 (CALVIN ABC→D): success of 1 … 5 in a row, Avg.L., Avg.R.
const PAPER: [(&str, [f64; 7]); 7] = [
    ("MCIL", [0.304, 0.013, 0.002, 0.000, 0.000, 0.31, 0.064]),
    ("RT-1", [0.533, 0.222, 0.094, 0.038, 0.013, 0.90, 0.180]),
    ("HULC", [0.418, 0.165, 0.057, 0.019, 0.011, 0.67, 0.134]),
    ("MT-R3M", [0.529, 0.234, 0.105, 0.043, 0.018, 0.93, 0.186]),
    ("GR-1", [0.854, 0.712, 0.596, 0.497, 0.401, 3.06, 0.612]),
    ("AR-VRM", [0.901, 0.759, 0.642, 0.531, 0.461, 3.29, 0.659]),
    ("Exo2EgoPose", [0.859, 0.762, 0.669, 0.589, 0.498, 3.38, 0.675]),
];

/// A row's key, label and figures per seed.
type RowResults<'a> = (&'a str, &'a str, Vec<(u64, [f64; 7])>);

struct Job {
    row: usize,
    seed: u64,
    dir: PathBuf,
    log: PathBuf,
}

fn row_path(j: &Job) -> PathBuf {
    j.dir.join("eval").join("table3_row.json")
}

/// Runs `table3`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let b = budget(&args.preset)?;
    anyhow::ensure!(args.seeds > 0, "--seeds must be at least 1");
    anyhow::ensure!(
        args.teacher.join("config.toml").is_file(),
        "--teacher {}: not a run directory (no config.toml)",
        args.teacher.display()
    );
    let exe = std::env::current_exe().context("locating the exo2egopose executable")?;
    std::fs::create_dir_all(args.out.join("logs"))
        .with_context(|| format!("creating {}", args.out.display()))?;
    let t0 = Instant::now();
    let data = match &args.data {
        Some(d) => d.clone(),
        None => {
            let d = args.out.join("data");
            let argv: Vec<String> = [
                "robot",
                "collect",
                "--suite",
                "metaworld",
                "--python",
                &args.python,
                "--out",
                &d.display().to_string(),
                "--demos",
                &b.demos.to_string(),
                "--val-demos",
                &b.val_demos.to_string(),
            ]
            .map(String::from)
            .to_vec();
            println!("[table3] collecting the Meta-World suite into {}", d.display());
            child(&exe, &argv, &args.out.join("logs/collect.log"))?;
            d
        }
    };
    let chains = args.chains.unwrap_or(b.chains);
    let jobs: Vec<Job> = (0..args.seeds)
        .flat_map(|seed| {
            let out = args.out.clone();
            ROWS.iter().enumerate().map(move |(row, (key, _, _))| Job {
                row,
                seed,
                dir: out.join("runs").join(key).join(format!("seed{seed}")),
                log: out.join("logs").join(format!("{key}-seed{seed}.log")),
            })
        })
        .collect();
    let todo: Vec<&Job> = jobs.iter().filter(|j| !row_path(j).is_file()).collect();
    println!("[table3] {} runs, {} to do, {} at a time", jobs.len(), todo.len(), args.jobs.max(1));
    let queue = Mutex::new(todo.into_iter());
    let failures = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..args.jobs.max(1) {
            s.spawn(|| {
                while let Some(j) = queue.lock().map(|mut q| q.next()).unwrap_or(None) {
                    let t = Instant::now();
                    let key = ROWS[j.row].0;
                    match run_job(&exe, j, &args, &b, &data, chains) {
                        Ok(()) => println!(
                            "[table3] {key} seed {}: done in {:.0} s",
                            j.seed,
                            t.elapsed().as_secs_f64()
                        ),
                        Err(e) => {
                            println!("[table3] {key} seed {}: FAILED: {e:#}", j.seed);
                            if let Ok(mut f) = failures.lock() {
                                f.push(format!("{key} seed {}: {e:#}", j.seed));
                            }
                        }
                    }
                }
            });
        }
    });
    let failures = failures.into_inner().unwrap_or_default();
    let mut rows = Vec::new();
    for (r, (key, label, _)) in ROWS.iter().enumerate() {
        let mut per_seed = Vec::new();
        for j in jobs.iter().filter(|j| j.row == r) {
            let p = row_path(j);
            if let Ok(text) = std::fs::read_to_string(&p) {
                let v: Value =
                    serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?;
                per_seed.push((j.seed, figures(&v).with_context(|| format!("{}: figures", p.display()))?));
            }
        }
        rows.push((*key, *label, per_seed));
    }
    let md = format_table(&args, &data, chains, &rows);
    util::fsio::write_atomic(&args.out.join("table3.md"), md.as_bytes())
        .with_context(|| format!("writing {}", args.out.join("table3.md").display()))?;
    let js = json!({
        "suite": "metaworld",
        "preset": args.preset,
        "teacher": args.teacher.display().to_string(),
        "data": data.display().to_string(),
        "chains_per_run": chains,
        "rows": rows.iter().map(|(k, l, s)| json!({
            "key": k, "label": l,
            "seeds": s.iter().map(|(seed, f)| json!({"seed": seed, "figures": f})).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "paper_calvin_abc_d": PAPER.iter().map(|(m, f)| json!({"method": m, "figures": f})).collect::<Vec<_>>(),
    });
    util::fsio::write_atomic(&args.out.join("table3.json"), serde_json::to_string_pretty(&js)?.as_bytes())
        .with_context(|| format!("writing {}", args.out.join("table3.json").display()))?;
    print!("{md}");
    println!("[table3] {:.0} s; → {}", t0.elapsed().as_secs_f64(), args.out.join("table3.md").display());
    anyhow::ensure!(failures.is_empty(), "{} run(s) failed:\n{}", failures.len(), failures.join("\n"));
    Ok(())
}

/// The seven figures of a `table3_row.json`: success of 1 … 5, Avg.L., Avg.R.
fn figures(v: &Value) -> Option<[f64; 7]> {
    let s = v["success"].as_array()?;
    let mut f = [0f64; 7];
    for (o, x) in f.iter_mut().zip(s) {
        *o = x.as_f64()?;
    }
    f[5] = v["avg_len"].as_f64()?;
    f[6] = v["avg_rate"].as_f64()?;
    Some(f)
}

fn run_job(exe: &Path, j: &Job, args: &Args, b: &Budget, data: &Path, chains: usize) -> anyhow::Result<()> {
    let (key, _, teacher) = ROWS[j.row];
    // A new run, or a resume (which does nothing for a finished run).
    let mut train: Vec<String> =
        vec!["robot".into(), "train".into(), "--out".into(), j.dir.display().to_string()];
    if j.dir.join("config.toml").is_file() {
        train.push("--resume".into());
    } else {
        train.extend(["--data".into(), data.display().to_string(), "--seed".into(), j.seed.to_string()]);
        if teacher {
            train.extend(["--teacher".into(), args.teacher.display().to_string()]);
        }
        for s in b.train.iter().chain(&args.set) {
            train.extend(["--set".into(), s.clone()]);
        }
    }
    if let Some(parent) = j.dir.parent() {
        std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    }
    child(exe, &train, &j.log).with_context(|| format!("training {key} seed {}", j.seed))?;
    let eval: Vec<String> = [
        "robot",
        "eval",
        "--suite",
        "metaworld",
        "--python",
        &args.python,
        "--run",
        &j.dir.display().to_string(),
        "--out",
        &j.dir.join("eval").display().to_string(),
        "--chains",
        &chains.to_string(),
        "--seed",
        &j.seed.to_string(),
    ]
    .map(String::from)
    .to_vec();
    child(exe, &eval, &j.log).with_context(|| format!("evaluating {key} seed {}", j.seed))
}

fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let v = if xs.len() > 1 { xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    (m, v.sqrt())
}

fn format_table(args: &Args, data: &Path, chains: usize, rows: &[RowResults<'_>]) -> String {
    let mut s = format!(
        "Table 3 on the Meta-World suite ({}; preset `{}`, {chains} chains of five subtasks per run, \
         mean ± std over seeds; teacher {})\n\n",
        data.display(),
        args.preset,
        args.teacher.display()
    );
    s.push_str(
        "| method | seeds | 1 | 2 | 3 | 4 | 5 | Avg.L. | Avg.R. |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for (_, label, per_seed) in rows {
        if per_seed.is_empty() {
            s.push_str(&format!("| {label} | 0 | – | – | – | – | – | – | – |\n"));
            continue;
        }
        let cols: Vec<String> = (0..7)
            .map(|c| {
                let xs: Vec<f64> = per_seed.iter().map(|(_, f)| f[c]).collect();
                let (m, sd) = mean_std(&xs);
                match c {
                    5 => format!("{m:.2} ± {sd:.2}"),
                    _ => format!("{:.1} ± {:.1} %", 100.0 * m, 100.0 * sd),
                }
            })
            .collect();
        s.push_str(&format!("| {label} | {} | {} |\n", per_seed.len(), cols.join(" | ")));
    }
    s.push_str("\nThe paper's Table 3 (CALVIN ABC→D, 1,000 chains; not the same suite):\n\n");
    s.push_str("| method | 1 | 2 | 3 | 4 | 5 | Avg.L. | Avg.R. |\n|---|---|---|---|---|---|---|---|\n");
    for (m, f) in PAPER {
        let cols: Vec<String> = f
            .iter()
            .enumerate()
            .map(|(c, x)| if c == 5 { format!("{x:.2}") } else { format!("{:.1} %", 100.0 * x) })
            .collect();
        s.push_str(&format!("| {m} | {} |\n", cols.join(" | ")));
    }
    s
}
