//! End-to-end tests of `train`, `eval` and `forecast` through the binary, on a small synthetic
//! benchmark: resume after `kill -9` reaches bit-identical weights, two identical runs write
//! byte-identical files (but for the documented wall-clock fields), and bad config keys, a missing
//! data directory, a stale feature cache and a NaN loss are clear errors.

mod common;
use common::*;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// A 6-episode 32 px benchmark with its tiny feature cache, made once per test binary.
fn fixture() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir =
            PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("train-cli-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("mkdir");
        let data = dir.join("data");
        ok(
            bin()
                .args(["synth", "--episodes", "6", "--seed", "3", "--image-size", "32", "--out"])
                .arg(&data)
                .output()
                .expect("synth"),
            "synth",
        );
        ok(
            bin()
                .args(["extract", "--preset", "tiny", "--data"])
                .arg(&data)
                .arg("--out")
                .arg(dir.join("features"))
                .output()
                .expect("extract"),
            "extract",
        );
        dir
    })
}

/// Every entry below `run` with the project's temporary-name pattern.
fn temp_entries(run: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut stack = vec![run.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if e.file_name().to_str().is_some_and(util::fsio::is_temp_name) {
                found.push(p);
            } else if p.is_dir() {
                stack.push(p);
            }
        }
    }
    found
}

/// Train args of a short run: 8 steps of batch 2, a checkpoint after every step.
fn train_cmd(run: &Path) -> Command {
    let f = fixture();
    let mut c = bin();
    c.args(["train", "--preset", "tiny", "--data"])
        .arg(f.join("data"))
        .arg("--features")
        .arg(f.join("features"))
        .arg("--out")
        .arg(run)
        .args([
            "--set",
            "train.max_steps=8",
            "--set",
            "data.batch_size=2",
            "--set",
            "train.checkpoint_every_steps=1",
        ])
        .args(["--set", "train.eval_every=0", "--set", "train.log_every=1", "--set", "data.workers=2"]);
    c
}

/// The tensors of `checkpoints/last/model.safetensors` by name, as raw bytes.
fn weights(run: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let b = std::fs::read(run.join("checkpoints/last/model.safetensors")).expect("weights");
    let n = u64::from_le_bytes(b[..8].try_into().expect("header length")) as usize;
    let header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&b[8..8 + n]).expect("header");
    let data = &b[8 + n..];
    header
        .into_iter()
        .filter(|(k, _)| k != "__metadata__")
        .map(|(k, v)| {
            let o = &v["data_offsets"];
            let (s, e) = (o[0].as_u64().expect("offset") as usize, o[1].as_u64().expect("offset") as usize);
            (k, data[s..e].to_vec())
        })
        .collect()
}

fn step_of(run: &Path) -> usize {
    let Ok(text) = std::fs::read_to_string(run.join("checkpoints/last/state.json")) else { return 0 };
    let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
    v["progress"]["global_step"].as_u64().unwrap_or(0) as usize
}

#[test]
fn resume_after_kill_reaches_the_same_weights() {
    let dir = fixture().join("resume");
    let full = dir.join("full");
    ok(train_cmd(&full).output().expect("train"), "uninterrupted train");
    assert_eq!(step_of(&full), 8);

    // Stopped cleanly after 3 steps, then resumed.
    let stopped = dir.join("stopped");
    ok(
        train_cmd(&stopped).args(["--stop-after-steps", "3"]).output().expect("train"),
        "train --stop-after-steps",
    );
    assert_eq!(step_of(&stopped), 3);
    assert_ne!(weights(&stopped), weights(&full));
    ok(train_cmd(&stopped).arg("--resume").output().expect("resume"), "resume");
    assert_eq!(step_of(&stopped), 8);
    assert!(weights(&stopped) == weights(&full), "resumed weights differ from the uninterrupted run");

    // Killed with SIGKILL at some point after the second checkpoint, then resumed.
    let killed = dir.join("killed");
    let mut child = train_cmd(&killed)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawn");
    loop {
        if step_of(&killed) >= 2 {
            break;
        }
        if let Ok(Some(_)) = child.try_wait() {
            break; // finished before we could kill it: still a valid (degenerate) resume test
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let _ = child.kill(); // SIGKILL on Unix
    let _ = child.wait();
    let out = ok(train_cmd(&killed).arg("--resume").output().expect("resume"), "resume after kill");
    assert_eq!(step_of(&killed), 8, "{out}");
    assert!(
        weights(&killed) == weights(&full),
        "weights after kill + resume differ from the uninterrupted run"
    );
    assert_eq!(temp_entries(&killed), Vec::<PathBuf>::new());

    // Killed while a checkpoint is being written (its staged directory exists, the swap has not
    // happened): first at step 3's checkpoint, then, after a resume, at step 6's; the last resume
    // removes the leftover, says so, and finishes with the unbroken run's weights.
    let mid = dir.join("mid-checkpoint");
    for (kill_at, resume) in [(3usize, false), (6, true)] {
        let mut cmd = train_cmd(&mid);
        if resume {
            cmd.arg("--resume");
        }
        let mut child = cmd
            .env("EXO2EGOPOSE_TEST_CHECKPOINT_PAUSE", format!("{kill_at}:60000"))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("spawn");
        let t0 = std::time::Instant::now();
        while step_of(&mid) != kill_at - 1 || temp_entries(&mid).is_empty() {
            assert!(t0.elapsed().as_secs() < 120, "no staged checkpoint of step {kill_at} appeared");
            assert!(child.try_wait().expect("wait").is_none(), "the run ended before the kill");
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let _ = child.kill();
        let _ = child.wait();
        assert!(!temp_entries(&mid).is_empty(), "the kill left a staged checkpoint behind");
    }
    let out = ok(train_cmd(&mid).arg("--resume").output().expect("resume"), "resume mid-checkpoint");
    assert!(out.contains("removed 1 temporary entry"), "{out}");
    assert_eq!(step_of(&mid), 8);
    assert!(weights(&mid) == weights(&full), "weights after mid-checkpoint kills differ");
    assert_eq!(temp_entries(&mid), Vec::<PathBuf>::new());

    // metrics.jsonl holds each step once.
    let lines = std::fs::read_to_string(killed.join("metrics.jsonl")).expect("metrics");
    let steps: Vec<u64> = lines
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["split"] == "train")
        .filter_map(|v| v["step"].as_u64())
        .collect();
    assert_eq!(steps, (1..=8).collect::<Vec<u64>>(), "{lines}");

    // eval and forecast on the finished run.
    let text =
        ok(bin().args(["eval", "--split", "test", "--run"]).arg(&full).output().expect("eval"), "eval");
    assert!(text.contains("| Exo2EgoPose |"), "{text}");
    assert!(text.contains("| out of view in 3-5 observed frames | "), "{text}");
    let eval_line = std::fs::read_to_string(full.join("eval/test.json")).expect("scores");
    let mut scores: serde_json::Value = serde_json::from_str(&eval_line).expect("json");
    let json = ok(
        bin().args(["score", "--json"]).arg(full.join("eval/test.forecast.json")).output().expect("score"),
        "score",
    );
    // eval writes the keys of `score --json`, in the same order, then its history split.
    assert!(eval_line.starts_with(json.trim().trim_end_matches('}')), "{eval_line}\n{json}");
    let rescored: serde_json::Value = serde_json::from_str(json.trim()).expect("score json");
    let history = scores
        .as_object_mut()
        .and_then(|m| m.remove("by_frames_out_of_view"))
        .expect("eval's split by frames out of view");
    assert_eq!(scores, rescored, "eval's scores and score's differ");
    let buckets = history.as_object().expect("buckets");
    assert_eq!(buckets.keys().collect::<Vec<_>>(), ["0", "1-2", "3-5", "6+"]);
    for group in ["in_view", "out_of_view"] {
        let hands: u64 = buckets.values().map(|b| b[group]["hands"].as_u64().expect("hands")).sum();
        assert_eq!(Some(hands), rescored[group]["hands"].as_u64(), "{group}: {history}");
    }
    assert_eq!(buckets["0"]["out_of_view"]["hands"], 0, "out of view at t is out of view in a frame");
    // eval on another benchmark with its own cache: files named after it, the run's own kept.
    let other = dir.join("other-bench");
    let mut synth = bin();
    synth.args(["synth", "--episodes", "6", "--seed", "4", "--image-size", "32", "--out"]).arg(&other);
    ok(synth.output().expect("synth"), "synth other");
    let mut extract = bin();
    extract.args(["extract", "--preset", "tiny", "--data"]).arg(&other).arg("--out").arg(other.join("f"));
    ok(extract.output().expect("extract"), "extract other");
    let eval_other = bin()
        .args(["eval", "--split", "test", "--run"])
        .arg(&full)
        .arg("--data")
        .arg(&other)
        .arg("--features")
        .arg(other.join("f"))
        .output()
        .expect("eval other");
    let text = ok(eval_other, "eval on another benchmark");
    assert!(text.contains("test.other-bench.json"), "{text}");
    assert_eq!(std::fs::read_to_string(full.join("eval/test.json")).expect("scores"), eval_line, "kept");
    let theirs = std::fs::read_to_string(full.join("eval/test.other-bench.json")).expect("other scores");
    assert_ne!(theirs, eval_line, "scored on the other benchmark");
    assert!(full.join("eval/test.other-bench.forecast.json").is_file());
    let ep = fixture().join("data/episodes");
    let first = std::fs::read_dir(&ep)
        .expect("episodes")
        .filter_map(Result::ok)
        .map(|e| e.path())
        .min()
        .expect("an episode");
    let png = dir.join("forecast.png");
    let text = ok(
        bin()
            .args(["forecast", "--t", "12", "--run"])
            .arg(&full)
            .arg("--episode")
            .arg(&first)
            .arg("--png")
            .arg(&png)
            .output()
            .expect("forecast"),
        "forecast",
    );
    assert!(text.contains("t+10"), "{text}");
    assert!(png.is_file());
}

/// Every file below `root`, by path relative to it.
fn files_below(root: &Path) -> std::collections::BTreeMap<PathBuf, PathBuf> {
    let mut out = std::collections::BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("read_dir").flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(root).expect("below root").to_path_buf(), p);
            }
        }
    }
    out
}

/// A JSON document (or JSON Lines) without the fields docs/training.md lists as wall-clock ones:
/// `created_utc` and `samples_per_s` anywhere, and in `meta.json` the command line (it names the
/// run directory).
fn without_clock_fields(text: &str) -> Vec<serde_json::Value> {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                m.remove("created_utc");
                m.remove("samples_per_s");
                m.remove("command");
                m.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let docs: Vec<serde_json::Value> = match serde_json::from_str(text) {
        Ok(v) => vec![v],
        Err(_) => text.lines().map(|l| serde_json::from_str(l).expect("a JSON line")).collect(),
    };
    docs.into_iter()
        .map(|mut v| {
            strip(&mut v);
            v
        })
        .collect()
}

#[test]
fn identical_runs_write_identical_files() {
    let dir = fixture().join("twice");
    let runs = [dir.join("a"), dir.join("b")];
    for run in &runs {
        ok(train_cmd(run).args(["--set", "train.eval_every=1"]).output().expect("train"), "train");
        ok(bin().args(["eval", "--split", "val", "--run"]).arg(run).output().expect("eval"), "eval");
    }
    // The checkpoints, by hash.
    for which in ["last", "best"] {
        let hash = |run: &Path| {
            util::fsio::sha256_file(&run.join("checkpoints").join(which).join("model.safetensors"))
                .expect("hash")
        };
        assert_eq!(hash(&runs[0]), hash(&runs[1]), "checkpoints/{which}/model.safetensors differ");
    }
    // Every file: the same set, and the same bytes but for the documented wall-clock parts.
    let (a, b) = (files_below(&runs[0]), files_below(&runs[1]));
    let names = |m: &std::collections::BTreeMap<PathBuf, PathBuf>| -> Vec<PathBuf> {
        m.keys().filter(|k| !k.starts_with("tb")).cloned().collect()
    };
    assert_eq!(names(&a), names(&b));
    for n in ["plots/train_loss.png", "plots/val_error.png", "plots/per_horizon_val.png", "eval/val.json"] {
        assert!(a.contains_key(Path::new(n)), "{n} was not written");
    }
    // TensorBoard event files carry wall times by format: one per run, named after its start.
    assert_eq!(a.keys().filter(|k| k.starts_with("tb")).count(), 1);
    let run_names: Vec<String> = runs.iter().map(|r| r.display().to_string()).collect();
    for name in names(&a) {
        let (x, y) = (std::fs::read(&a[&name]).expect("read"), std::fs::read(&b[&name]).expect("read"));
        let ext = name.extension().and_then(|e| e.to_str()).unwrap_or("");
        if ext == "json" || ext == "jsonl" {
            // Forecast and score files name their run; the rest must match as written.
            let (x, y) = (String::from_utf8(x).expect("utf-8"), String::from_utf8(y).expect("utf-8"));
            let (x, y) = (x.replace(&run_names[0], "RUN"), y.replace(&run_names[1], "RUN"));
            assert_eq!(without_clock_fields(&x), without_clock_fields(&y), "{} differs", name.display());
        } else {
            assert!(x == y, "{} differs between two identical runs", name.display());
        }
    }
}

#[test]
fn bad_config_key_is_an_error_naming_it() {
    let dir = fixture().join("badkey");
    let cfg = fixture().join("bad.toml");
    std::fs::write(&cfg, "[optim]\nlr_max = 1e-3\n").expect("write");
    let e = err(train_cmd(&dir).arg("--config").arg(&cfg).output().expect("train"), "bad key");
    assert!(e.contains("unknown key `optim.lr_max`") && e.contains("bad.toml"), "{e}");
    let e = err(train_cmd(&dir).args(["--set", "model.widht=3"]).output().expect("train"), "bad key");
    assert!(e.contains("unknown key `model.widht` (from --set)"), "{e}");
    assert!(!dir.join("config.toml").exists());
}

#[test]
fn missing_data_dir_is_an_error() {
    let dir = fixture().join("nodata");
    let e = err(
        bin()
            .args(["train", "--preset", "tiny", "--data", "/nonexistent/bench", "--out"])
            .arg(&dir)
            .output()
            .expect("train"),
        "missing data",
    );
    assert!(e.contains("/nonexistent/bench") && e.contains("no such directory"), "{e}");
    assert!(!dir.join("config.toml").exists(), "a failed start must not leave a run behind");
}

#[test]
fn stale_feature_cache_is_an_error() {
    // Another benchmark (other seed) with the fixture's cache.
    let f = fixture();
    let other = f.join("other-data");
    if !other.join("manifest.json").exists() {
        ok(
            bin()
                .args(["synth", "--episodes", "3", "--seed", "9", "--image-size", "32", "--out"])
                .arg(&other)
                .output()
                .expect("synth"),
            "synth",
        );
    }
    let run = f.join("stale");
    let e = err(
        bin()
            .args(["train", "--preset", "tiny", "--data"])
            .arg(&other)
            .arg("--features")
            .arg(f.join("features"))
            .arg("--out")
            .arg(&run)
            .output()
            .expect("train"),
        "stale cache",
    );
    assert!(e.contains("stale feature cache") && e.contains("re-run `exo2egopose extract"), "{e}");
    // And no cache at all.
    let e = err(
        bin()
            .args(["train", "--preset", "tiny", "--data"])
            .arg(&other)
            .arg("--out")
            .arg(f.join("nocache"))
            .output()
            .expect("train"),
        "no cache",
    );
    assert!(e.contains("no feature cache") && e.contains("exo2egopose extract"), "{e}");
}

#[test]
fn nan_loss_stops_with_an_error_naming_the_batch() {
    let dir = fixture().join("nan");
    let e = err(train_cmd(&dir).args(["--set", "model.loss.pose=nan"]).output().expect("train"), "nan");
    assert!(
        e.contains("non-finite loss `loss` = NaN at epoch 0 batch 0 (step 0)") && e.contains("windows ["),
        "{e}"
    );
}

#[test]
fn model_info_reads_the_model_section_of_an_experiment_file() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("model-info-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("mkdir");
    let file = dir.join("exp.toml");
    std::fs::write(&file, "preset = \"tiny\"\n[train]\nepochs = 2\n[model]\nhidden = 128\n").expect("write");
    let json = |args: &[&str]| -> serde_json::Value {
        let out =
            ok(bin().args(["model-info", "--json"]).args(args).output().expect("model-info"), "model-info");
        serde_json::from_str(out.trim()).expect("json")
    };
    let base = json(&["--preset", "tiny"]);
    let wider = json(&["--config", file.to_str().expect("utf-8 path")]);
    // text_proj is Linear(text_dim 64 → hidden): its size follows the file's model.hidden.
    assert_eq!(base["text_proj"], 64 * 64 + 64);
    assert_eq!(wider["text_proj"], 64 * 128 + 128);
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[model]\nhiden = 3\n").expect("write");
    let e = err(bin().args(["model-info", "--config"]).arg(&bad).output().expect("model-info"), "bad key");
    assert!(e.contains("unknown key `model.hiden`"), "{e}");
}

#[test]
fn stream_equals_the_full_forward_and_plots_redraw() {
    let run = fixture().join("stream");
    ok(train_cmd(&run).output().expect("train"), "train");
    let out = ok(
        bin()
            .args(["stream", "--episode", "ep0000", "--compare", "--json", "--run"])
            .arg(&run)
            .output()
            .expect("stream"),
        "stream",
    );
    let lines: Vec<serde_json::Value> =
        out.lines().filter(|l| l.starts_with('{')).map(|l| serde_json::from_str(l).expect("json")).collect();
    let summary = lines.last().expect("a summary line");
    let frames = summary["frames"].as_u64().expect("frames") as usize;
    assert_eq!(lines.len(), frames + 1, "one line per frame, then the summary");
    assert!(lines.iter().any(|l| l["kind"] == "slide") && lines.iter().any(|l| l["kind"] == "grow"));
    let diff = summary["max_abs_diff_m"].as_f64().expect("difference");
    assert!(diff <= 1e-5, "stream differs from the full-window forward by {diff} m");
    // `plots` redraws the training figures of the run from its metrics.jsonl.
    let png = run.join("plots/train_loss.png");
    std::fs::remove_file(&png).ok();
    ok(bin().args(["plots", "--run"]).arg(&run).output().expect("plots"), "plots");
    assert_eq!(&std::fs::read(&png).expect("train_loss.png")[..4], b"\x89PNG");
}

#[cfg(not(feature = "rerun"))]
#[test]
fn a_recording_without_the_rerun_feature_is_a_clear_error() {
    let data = fixture().join("data");
    let rrd = fixture().join("no-feature.rrd");
    let e = err(
        bin()
            .args(["viz", "--episode", "ep0000", "--data"])
            .arg(&data)
            .arg("--rrd")
            .arg(&rrd)
            .output()
            .expect("viz"),
        "viz --rrd",
    );
    assert!(e.contains("--features rerun") && e.contains("no-feature.rrd"), "{e}");
    assert!(!rrd.exists());
}

/// `--devices cpu,cpu` trains data-parallel on two CPU workers (burn-train's multi-device step),
/// reproducibly: two runs write the same weights, with dropout on, and so does a run stopped
/// and resumed; a parameterless method runs on it too. Its gradients equal one device's
/// (`train::trainer::parallel` tests).
#[test]
fn two_cpu_workers_train_reproducibly() {
    let dir = fixture().join("two-workers");
    let runs = [dir.join("a"), dir.join("b"), dir.join("stopped")];
    let two = ["--devices", "cpu,cpu", "--set", "model.dropout=0.1"];
    for run in &runs[..2] {
        ok(train_cmd(run).args(two).output().expect("train"), "train on two workers");
    }
    assert_eq!(step_of(&runs[0]), 8);
    assert_eq!(weights(&runs[0]), weights(&runs[1]), "two identical two-worker runs differ");
    // Stopped after 3 steps and resumed: the weights of the unbroken run.
    ok(train_cmd(&runs[2]).args(two).args(["--stop-after-steps", "3"]).output().expect("train"), "stop");
    assert_eq!(step_of(&runs[2]), 3);
    ok(train_cmd(&runs[2]).args(two).arg("--resume").output().expect("resume"), "resume on two workers");
    assert_eq!(step_of(&runs[2]), 8);
    assert_eq!(weights(&runs[0]), weights(&runs[2]), "a resumed two-worker run differs from an unbroken one");
    // A method without parameters goes through the same path (its loss is logged, nothing updated).
    let baseline = dir.join("constant-pose");
    ok(
        train_cmd(&baseline)
            .args(["--method", "constant-pose", "--devices", "cpu,cpu"])
            .output()
            .expect("train"),
        "a parameterless method on two workers",
    );
    let log = std::fs::read_to_string(baseline.join("metrics.jsonl")).expect("metrics");
    let first: serde_json::Value = serde_json::from_str(log.lines().next().expect("a line")).expect("json");
    assert!(first["loss_pose"].as_f64().is_some_and(|v| v.is_finite() && v > 0.0), "{first}");
    let e = err(
        train_cmd(&dir.join("bad")).args(["--devices", "cpu,gpu"]).output().expect("train"),
        "bad device",
    );
    assert!(e.contains("unknown device \"gpu\""), "{e}");
}
