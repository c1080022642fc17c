//! `exo2egopose robot …`: robot data for the human-to-robot experiment (docs/robot.md).
//!
//! - `robot collect --suite metaworld --out DIR`: records Meta-World's scripted experts in
//!   CALVIN's format with the suite's Python script (embedded in the binary, so an installed
//!   binary needs no checkout; it runs under `--python`, a Python with
//!   `scripts/robot/requirements.txt`).
//! - `robot info --data SPLIT_DIR`: what the CALVIN reader sees in a split (a CALVIN download or
//!   a collected suite): recordings, frames, annotations per task, the windows of CALVIN's
//!   loader, and the first frame's arrays.
//! - `robot train --data DIR --out RUN [--teacher RUN] [--preset tiny|paper]`: the GR-1 student
//!   policy (`robot::train`), optionally distilled from a trained Exo2EgoPose run.
//! - `robot serve --run RUN` (or `--idle`): a policy on stdin/stdout for a simulator harness
//!   (`robot::protocol`).
//! - `robot eval --run RUN --suite metaworld --python PY --out DIR [--chains N]`: runs the
//!   suite's chains with the served policy and writes the Table 3 row.

use anyhow::Context;
use robot::calvin::{Split, WindowConfig};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// The suite's collection script and the conversion it calls, embedded.
const SUITE_SCRIPT: &str = include_str!("../../../../scripts/robot/metaworld_suite.py");
const CONVERT_SCRIPT: &str = include_str!("../../../../scripts/calvin_to_json.py");
/// The Meta-World rollout harness and the protocol module it imports, embedded.
const EVAL_SCRIPT: &str = include_str!("../../../../scripts/robot/metaworld_eval.py");
const PROTOCOL_SCRIPT: &str = include_str!("../../../../scripts/robot/protocol.py");
/// The harness for CALVIN's own simulator, chain generator and oracle, embedded.
const CALVIN_SCRIPT: &str = include_str!("../../../../scripts/robot/calvin_eval.py");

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
    /// Train the GR-1 student policy on CALVIN-format data (optionally with a teacher).
    Train(TrainArgs),
    /// Serve a trained policy (or the idle policy) over the harness protocol on stdin/stdout.
    Serve(ServeArgs),
    /// Run a suite's chains with a trained policy and write the Table 3 row.
    Eval(EvalArgs),
}

/// Arguments of `robot train`.
#[derive(clap::Args, Debug)]
struct TrainArgs {
    /// Data directory with `training/` and `validation/` in CALVIN's layout.
    #[arg(long)]
    data: Option<PathBuf>,
    /// Run directory (created; with `--resume` an existing run).
    #[arg(long, visible_alias = "run")]
    out: PathBuf,
    /// A trained Exo2EgoPose run to distil from (sets `model.teacher`).
    #[arg(long)]
    teacher: Option<PathBuf>,
    /// `tiny` or `paper`.
    #[arg(long, default_value = "tiny")]
    preset: String,
    /// Config file(s) (TOML), merged in order over the preset.
    #[arg(long)]
    config: Vec<PathBuf>,
    /// `key=value` overrides (TOML literals), applied after the files.
    #[arg(long = "set")]
    set: Vec<String>,
    /// Shorthand for `--set seed=...`.
    #[arg(long)]
    seed: Option<u64>,
    /// Continue the run in `--out` from its last checkpoint.
    #[arg(long)]
    resume: bool,
    /// Print the resolved config and exit.
    #[arg(long)]
    dry_run: bool,
    /// Stop after this many steps (writing a checkpoint); resume later with `--resume`.
    #[arg(long, hide = true)]
    stop_after_steps: Option<usize>,
}

/// Arguments of `robot serve`.
#[derive(clap::Args, Debug)]
struct ServeArgs {
    /// A `robot train` run.
    #[arg(long, required_unless_present = "idle")]
    run: Option<PathBuf>,
    /// `best` or `last` checkpoint.
    #[arg(long, default_value = "best")]
    checkpoint: String,
    /// Serve the idle policy (zero motion, gripper open) instead of a run.
    #[arg(long, conflicts_with = "run")]
    idle: bool,
}

/// Arguments of `robot eval`.
#[derive(clap::Args, Debug)]
struct EvalArgs {
    /// A `robot train` run.
    #[arg(long, required_unless_present_any = ["idle", "scripted"])]
    run: Option<PathBuf>,
    /// Evaluate the idle policy instead (it must complete 0 subtasks).
    #[arg(long, conflicts_with = "run")]
    idle: bool,
    /// With `--suite calvin`: a scripted motion instead of a policy (`turn_on_led`, pressing the
    /// button from the simulator's state), to check the loop and the oracle.
    #[arg(long, conflicts_with_all = ["run", "idle"])]
    scripted: Option<String>,
    /// With `--suite calvin`: a checkout of github.com/mees/calvin_env (the simulator).
    #[arg(long)]
    calvin_env: Option<PathBuf>,
    /// With `--suite calvin`: a checkout of github.com/mees/calvin (its evaluation code).
    #[arg(long)]
    calvin: Option<PathBuf>,
    /// `best` or `last` checkpoint.
    #[arg(long, default_value = "best")]
    checkpoint: String,
    /// The suite: `metaworld` (chains of the Meta-World tasks) or `calvin` (CALVIN's simulator,
    /// scene D, its chains and oracle).
    #[arg(long, default_value = "metaworld")]
    suite: String,
    /// A Python with scripts/robot/requirements.txt installed.
    #[arg(long, default_value = "python3")]
    python: String,
    /// Output directory: `rollouts.json`, `table3_row.json`, recordings.
    #[arg(long)]
    out: PathBuf,
    /// Chains of five subtasks.
    #[arg(long, default_value_t = 20)]
    chains: usize,
    /// Seed of the chains and their resets.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Steps per subtask before it counts as failed (default: 150 on Meta-World, CALVIN's 360).
    #[arg(long)]
    max_steps: Option<usize>,
    /// Camera images are SIZE × SIZE pixels (default: 64, as collected; on CALVIN 0 keeps its
    /// 200 and 84 px cameras).
    #[arg(long, default_value_t = 64)]
    size: usize,
    /// Record each chain's static camera as an animated PNG (`OUT/videos/chain_NNNN.png`).
    #[arg(long)]
    record: bool,
    /// Only these tasks (comma-separated Meta-World names).
    #[arg(long, default_value = "")]
    tasks: String,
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
        Command::Train(a) => train_policy(a),
        Command::Serve(a) => serve(a),
        Command::Eval(a) => eval(a),
    }
}

fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

fn train_policy(a: TrainArgs) -> anyhow::Result<()> {
    use train::config::Layer;
    let mut layers: Vec<Layer> = a.config.iter().cloned().map(Layer::File).collect();
    if let Some(t) = &a.teacher {
        layers.push(Layer::Set(format!("model.teacher={}", toml_string(&t.display().to_string()))));
    }
    if let Some(s) = a.seed {
        layers.push(Layer::Set(format!("seed={s}")));
    }
    layers.extend(a.set.iter().cloned().map(Layer::Set));
    let config = if a.resume && a.out.join("config.toml").is_file() && layers.is_empty() {
        None
    } else {
        let data = match &a.data {
            Some(d) => d.clone(),
            None if a.resume => robot::train::read_run_config(&a.out)?.data.benchmark.into(),
            None => anyhow::bail!("robot train: --data DIR is needed for a new run"),
        };
        Some(robot::train::resolve_experiment(&a.preset, &data, &layers)?)
    };
    if a.dry_run {
        print!("{}", config.as_ref().map_or(String::new(), |c| c.toml.clone()));
        return Ok(());
    }
    let opts = robot::train::RobotTrainOptions {
        run: a.out.clone(),
        config,
        resume: a.resume,
        progress: train::progress::ProgressMode::auto(),
        stop_after_steps: a.stop_after_steps,
    };
    let o = robot::train::train(&opts)?;
    println!(
        "{}: {} steps{} in {:.0} s; best validation action loss {}",
        o.run.display(),
        o.global_step,
        if o.finished { "" } else { " (stopped early; --resume continues)" },
        o.seconds,
        o.best_val_loss.map_or("–".into(), |v| format!("{v:.4}"))
    );
    Ok(())
}

fn serve(a: ServeArgs) -> anyhow::Result<()> {
    let (mut r, mut w) = (std::io::stdin().lock(), std::io::stdout().lock());
    let served = match &a.run {
        Some(run) if !a.idle => {
            let which = match a.checkpoint.as_str() {
                "best" => train::trainer::Which::Best,
                "last" => train::trainer::Which::Last,
                o => anyhow::bail!("--checkpoint {o}: best or last"),
            };
            let mut p = robot::serve::ServedPolicy::load(run, which)?;
            eprintln!("serving {}", robot::protocol::Policy::name(&p));
            robot::protocol::serve(&mut r, &mut w, &mut p)
        }
        _ => robot::protocol::serve(&mut r, &mut w, &mut robot::protocol::Idle { action_dim: 7 }),
    }
    .map_err(|e| anyhow::anyhow!("robot serve: {}", e.0))?;
    eprintln!("served {} subtasks, {} steps", served.resets, served.steps);
    Ok(())
}

fn eval(a: EvalArgs) -> anyhow::Result<()> {
    let calvin = match a.suite.as_str() {
        "metaworld" => false,
        "calvin" => true,
        o => anyhow::bail!("unknown suite `{o}` (suites: metaworld, calvin)"),
    };
    anyhow::ensure!(a.chains > 0, "--chains must be at least 1");
    anyhow::ensure!(calvin || a.scripted.is_none(), "--scripted is for --suite calvin");
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let dir = a.out.join(".suite");
    std::fs::create_dir_all(dir.join("robot")).with_context(|| format!("creating {}", dir.display()))?;
    for (name, text) in [
        ("robot/metaworld_eval.py", EVAL_SCRIPT),
        ("robot/calvin_eval.py", CALVIN_SCRIPT),
        ("robot/metaworld_suite.py", SUITE_SCRIPT),
        ("robot/protocol.py", PROTOCOL_SCRIPT),
        ("calvin_to_json.py", CONVERT_SCRIPT),
    ] {
        let path = dir.join(name);
        util::fsio::write_atomic(&path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let exe = std::env::current_exe().context("locating this binary")?;
    let mut policy = vec![exe.display().to_string(), "robot".into(), "serve".into()];
    match &a.run {
        Some(run) if !a.idle => {
            // Fail here, not inside the harness, when the run cannot be served.
            robot::train::read_run_config(run)?;
            policy.extend([
                "--run".into(),
                run.display().to_string(),
                "--checkpoint".into(),
                a.checkpoint.clone(),
            ]);
        }
        _ => policy.push("--idle".into()),
    }
    let rollouts = a.out.join("rollouts.json");
    let record = a.out.join("recordings");
    let max_steps = a.max_steps.unwrap_or(if calvin { 360 } else { 150 });
    let mut cmd = std::process::Command::new(&a.python);
    if calvin {
        let (Some(env_dir), Some(calvin_dir)) = (&a.calvin_env, &a.calvin) else {
            anyhow::bail!(
                "--suite calvin needs --calvin-env DIR (github.com/mees/calvin_env) and --calvin DIR (github.com/mees/calvin)"
            );
        };
        cmd.arg(dir.join("robot/calvin_eval.py")).arg("eval");
        cmd.arg("--calvin-env").arg(env_dir).arg("--calvin").arg(calvin_dir);
        cmd.arg("--work").arg(a.out.join(".calvin"));
        match &a.scripted {
            Some(t) => cmd.args(["--scripted", t]),
            None => cmd.arg("--policy-json").arg(serde_json::to_string(&policy)?),
        };
    } else {
        cmd.arg(dir.join("robot/metaworld_eval.py")).arg("eval");
        cmd.arg("--policy-json").arg(serde_json::to_string(&policy)?);
        cmd.args(["--seed", &a.seed.to_string()]);
        if !a.tasks.is_empty() {
            cmd.args(["--tasks", &a.tasks]);
        }
        if std::env::var_os("MUJOCO_GL").is_none() {
            cmd.env("MUJOCO_GL", "egl");
        }
    }
    cmd.arg("--out").arg(&rollouts);
    cmd.args(["--chains", &a.chains.to_string()]);
    cmd.args(["--max-steps", &max_steps.to_string(), "--size", &a.size.to_string()]);
    if a.record {
        cmd.arg("--record").arg(&record);
    }
    let status = cmd.status().with_context(|| format!("starting `{}`", a.python))?;
    anyhow::ensure!(
        status.success(),
        "the {} harness failed ({status}); is `{}` a Python with scripts/robot/requirements.txt?",
        a.suite,
        a.python
    );
    let text =
        std::fs::read_to_string(&rollouts).with_context(|| format!("reading {}", rollouts.display()))?;
    let r: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", rollouts.display()))?;
    let chains = r["chains"].as_array().with_context(|| format!("{}: no `chains`", rollouts.display()))?;
    let completed = chains
        .iter()
        .enumerate()
        .map(|(i, c)| {
            c["completed"]
                .as_u64()
                .map(|n| n as usize)
                .with_context(|| format!("{}: chains[{i}].completed", rollouts.display()))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let sc =
        robot::score::score_chains(&completed).map_err(|e| anyhow::anyhow!("{}: {e}", rollouts.display()))?;
    let row = serde_json::json!({
        "suite": a.suite,
        "policy": r["policy"],
        "run": a.run.as_ref().map(|p| p.display().to_string()),
        "checkpoint": a.checkpoint,
        "chains": sc.chains,
        "seed": a.seed,
        "max_steps": max_steps,
        "success": sc.success,
        "avg_len": sc.avg_len,
        "avg_rate": sc.avg_rate,
    });
    let row_path = a.out.join("table3_row.json");
    util::fsio::write_atomic(&row_path, serde_json::to_string_pretty(&row)?.as_bytes())
        .with_context(|| format!("writing {}", row_path.display()))?;
    if a.record {
        let n = write_videos(&record, &a.out.join("videos"))?;
        println!("{n} recordings → {}", a.out.join("videos").display());
    }
    let pct: Vec<String> = sc.success.iter().map(|s| format!("{:.1}", 100.0 * s)).collect();
    println!(
        "{} on {} ({} chains, {max_steps} steps per subtask)",
        r["policy"].as_str().unwrap_or("policy"),
        a.suite,
        sc.chains
    );
    println!("| 1 | 2 | 3 | 4 | 5 | Avg.L. | Avg.R. |");
    println!("| {} | {:.2} | {:.1} % |", pct.join(" | "), sc.avg_len, 100.0 * sc.avg_rate);
    println!("→ {}", row_path.display());
    Ok(())
}

/// Each `chain_NNNN.npz` of the harness as an animated PNG (10 frames/s).
fn write_videos(from: &std::path::Path, to: &std::path::Path) -> anyhow::Result<usize> {
    std::fs::create_dir_all(to).with_context(|| format!("creating {}", to.display()))?;
    let mut n = 0;
    let mut entries: Vec<PathBuf> = std::fs::read_dir(from)
        .with_context(|| format!("reading {}", from.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "npz"))
        .collect();
    entries.sort();
    for p in entries {
        let arrays = robot::npy::read_npz(&p).with_context(|| format!("reading {}", p.display()))?;
        let frames = arrays.get("frames").with_context(|| format!("{}: no `frames`", p.display()))?;
        let &[t, h, w, 3] = frames.shape.as_slice() else {
            anyhow::bail!("{}: frames of shape {:?}, need [T, H, W, 3]", p.display(), frames.shape);
        };
        let bytes = frames.to_u8().map_err(|e| anyhow::anyhow!("{}: frames: {e}", p.display()))?;
        let stem = p.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
        let out = to.join(format!("{stem}.png"));
        let mut buf = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut buf, w as u32, h as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            enc.set_animated(t as u32, 0)?;
            enc.set_frame_delay(1, 10)?;
            let mut wr = enc.write_header()?;
            for k in 0..t {
                wr.write_image_data(&bytes[k * h * w * 3..(k + 1) * h * w * 3])?;
            }
            wr.finish()?;
        }
        util::fsio::write_atomic(&out, &buf).with_context(|| format!("writing {}", out.display()))?;
        n += 1;
    }
    Ok(n)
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
