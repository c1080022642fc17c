//! `exo2egopose robot …`: robot data for the human-to-robot experiment (docs/robot.md).
//!
//! - `robot collect --suite metaworld --out DIR`: records Meta-World's scripted experts in
//!   CALVIN's format with the suite's Python script (embedded in the binary, so an installed
//!   binary needs no checkout; it runs under `--python`, a Python with
//!   `scripts/robot/requirements.txt`).
//! - `robot info --data SPLIT_DIR`: what the CALVIN reader sees in a split (a CALVIN download or
//!   a collected suite): recordings, frames, annotations per task, the windows of CALVIN's
//!   loader, and the first frame's arrays.

use anyhow::Context;
use robot::calvin::{Split, WindowConfig};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// The suite's collection script and the conversion it calls, embedded.
const SUITE_SCRIPT: &str = include_str!("../../../../scripts/robot/metaworld_suite.py");
const CONVERT_SCRIPT: &str = include_str!("../../../../scripts/calvin_to_json.py");

/// Arguments of `robot`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand, Debug)]
enum Command {
    /// Record a suite's scripted demonstrations in CALVIN's format (resumable).
    Collect(CollectArgs),
    /// Summarise a CALVIN split directory as the reader and CALVIN's loader see it.
    Info(InfoArgs),
}

/// Arguments of `robot collect`.
#[derive(clap::Args, Debug)]
struct CollectArgs {
    /// The suite (`metaworld`; CALVIN's own data is downloaded, not collected).
    #[arg(long, default_value = "metaworld")]
    suite: String,
    /// Output directory (`training/`, `validation/` in CALVIN's layout).
    #[arg(long)]
    out: PathBuf,
    /// A Python with scripts/robot/requirements.txt installed.
    #[arg(long, default_value = "python3")]
    python: String,
    /// Training demonstrations per task.
    #[arg(long, default_value_t = 10)]
    demos: usize,
    /// Validation demonstrations per task.
    #[arg(long, default_value_t = 2)]
    val_demos: usize,
    /// Seed of every reset.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Camera images are SIZE × SIZE pixels.
    #[arg(long, default_value_t = 64)]
    size: usize,
    /// Only these tasks (comma-separated Meta-World names, e.g. `drawer-open,push`).
    #[arg(long, default_value = "")]
    tasks: String,
}

/// Arguments of `robot info`.
#[derive(clap::Args, Debug)]
struct InfoArgs {
    /// A split directory (`…/training` or `…/validation`).
    #[arg(long)]
    data: PathBuf,
    /// Shortest window of the loader.
    #[arg(long, default_value_t = 10)]
    min_window: usize,
    /// Longest window of the loader.
    #[arg(long, default_value_t = 10)]
    max_window: usize,
    /// Every K-th language window start.
    #[arg(long, default_value_t = 1)]
    skip_frames: usize,
}

/// Runs `robot`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Collect(a) => collect(a),
        Command::Info(a) => info(a),
    }
}

fn collect(a: CollectArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.suite == "metaworld", "unknown suite `{}` (suites: metaworld)", a.suite);
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    // The scripts go beside the data, in the layout the suite expects (it calls
    // ../calvin_to_json.py), written atomically.
    let dir = a.out.join(".suite");
    std::fs::create_dir_all(dir.join("robot")).with_context(|| format!("creating {}", dir.display()))?;
    let script = dir.join("robot/metaworld_suite.py");
    for (path, text) in [(&script, SUITE_SCRIPT), (&dir.join("calvin_to_json.py"), CONVERT_SCRIPT)] {
        util::fsio::write_atomic(path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let mut cmd = std::process::Command::new(&a.python);
    cmd.arg(&script).arg("collect").arg("--out").arg(&a.out);
    cmd.args(["--demos", &a.demos.to_string(), "--val-demos", &a.val_demos.to_string()]);
    cmd.args(["--seed", &a.seed.to_string(), "--size", &a.size.to_string()]);
    if !a.tasks.is_empty() {
        cmd.args(["--tasks", &a.tasks]);
    }
    if std::env::var_os("MUJOCO_GL").is_none() {
        cmd.env("MUJOCO_GL", "egl");
    }
    let status = cmd.status().with_context(|| {
        format!("starting `{}` (a Python with scripts/robot/requirements.txt: --python PATH)", a.python)
    })?;
    anyhow::ensure!(
        status.success(),
        "the Meta-World suite failed ({status}); is `{}` a Python with scripts/robot/requirements.txt (metaworld, mujoco, numpy, pyyaml)?",
        a.python
    );
    for split in ["training", "validation"] {
        let s = Split::open(&a.out.join(split)).with_context(|| format!("reading back {split}"))?;
        let frames: usize = s.recordings.iter().map(|(b, e)| e + 1 - b).sum();
        println!("{split}: {} demonstrations, {frames} frames → {}", s.recordings.len(), s.dir().display());
    }
    Ok(())
}

fn info(a: InfoArgs) -> anyhow::Result<()> {
    let s = Split::open(&a.data).with_context(|| format!("reading {}", a.data.display()))?;
    let frames: usize = s.recordings.iter().map(|(b, e)| e + 1 - b).sum();
    println!(
        "{} ({}): {} recordings, {frames} frames",
        s.dir().display(),
        if s.validation { "validation" } else { "training" },
        s.recordings.len()
    );
    let mut tasks: BTreeMap<&str, usize> = BTreeMap::new();
    for l in &s.lang {
        *tasks.entry(l.task.as_str()).or_default() += 1;
    }
    println!("{} language annotations over {} tasks", s.lang.len(), tasks.len());
    for (t, n) in &tasks {
        println!("  {t:<28} {n}");
    }
    let cfg = WindowConfig { min_window: a.min_window, max_window: a.max_window, skip_frames: a.skip_frames };
    let vision = s.vision_lookup(&cfg).context("vision windows")?;
    println!("windows of {}–{} frames: {} vision", cfg.min_window, cfg.max_window, vision.len());
    if !s.lang.is_empty() {
        let lang = s.lang_lookup(&cfg).context("language windows")?;
        println!("windows of {}–{} frames: {} language", cfg.min_window, cfg.max_window, lang.len());
    }
    if let Some(&(first, _)) = s.recordings.first() {
        let f = s.read_frame(first)?;
        println!(
            "frame {first}: rgb_static {}×{}, rgb_gripper {}×{}, robot_obs {}, scene_obs {}, rel_actions {:?}",
            f.rgb_static.height,
            f.rgb_static.width,
            f.rgb_gripper.height,
            f.rgb_gripper.width,
            f.robot_obs.len(),
            f.scene_obs.len(),
            f.rel_actions
        );
    }
    Ok(())
}
