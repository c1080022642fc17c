//! `robot info` on the CALVIN fixture; `robot collect`, `robot train` and a `robot eval` rollout
//! on the Meta-World suite where a Python with its requirements is present
//! (`EXO2EGOPOSE_ROBOT_PYTHON`); and `robot eval --suite calvin` on CALVIN's own simulator
//! (scripted subtask, idle policy, a trained policy) where a Python with
//! scripts/robot/requirements-calvin.txt (`EXO2EGOPOSE_CALVIN_PYTHON`) and the calvin_env and
//! calvin checkouts (`EXO2EGOPOSE_CALVIN_VENDOR`, holding `calvin_env/` and `calvin_eval/`) are
//! given. Each is skipped with a message otherwise.

mod common;
use common::*;
use std::path::Path;

fn calvin_fixture() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../robot/tests/fixtures/calvin/training")
}

#[test]
fn info_reports_what_the_calvin_reader_sees() {
    let out = bin()
        .args(["robot", "info", "--data"])
        .arg(calvin_fixture())
        .args(["--min-window", "4", "--max-window", "8"])
        .output()
        .expect("runs");
    let text = ok(out, "robot info");
    assert!(text.contains("(training): 2 recordings, 28 frames"), "{text}");
    assert!(text.contains("3 language annotations over 3 tasks"), "{text}");
    assert!(text.contains("20 vision") && text.contains("19 language"), "{text}");
    assert!(text.contains("rgb_static 200×200, rgb_gripper 84×84, robot_obs 15, scene_obs 24"), "{text}");
    let out = bin().args(["robot", "info", "--data", "/nonexistent/training"]).output().expect("runs");
    let text = err(out, "robot info on nothing");
    assert!(text.contains("/nonexistent/training"), "{text}");
}

#[test]
fn collect_writes_a_suite_that_info_reads() {
    let Ok(py) = std::env::var("EXO2EGOPOSE_ROBOT_PYTHON") else {
        eprintln!("skipped: set EXO2EGOPOSE_ROBOT_PYTHON to a Python with scripts/robot/requirements.txt");
        return;
    };
    let dir = std::env::temp_dir().join(format!("exo2egopose-robot-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = bin()
        .args(["robot", "collect", "--python", &py, "--out"])
        .arg(&dir)
        .args(["--demos", "1", "--val-demos", "1", "--size", "32", "--tasks", "reach"])
        .output()
        .expect("runs");
    let text = ok(out, "robot collect");
    assert!(
        text.contains("training: 1 demonstrations") && text.contains("validation: 1 demonstrations"),
        "{text}"
    );
    let out = bin().args(["robot", "info", "--data"]).arg(dir.join("validation")).output().expect("runs");
    let text = ok(out, "robot info");
    assert!(text.contains("reach_goal"), "{text}");
    assert!(text.contains("rgb_static 32×32"), "{text}");

    // Two steps of the policy on it, then one chain of rollouts through the protocol.
    let run = dir.join("run");
    let out = bin()
        .args(["robot", "train", "--data"])
        .arg(&dir)
        .arg("--out")
        .arg(&run)
        .args(["--set", "train.max_steps=2", "--set", "data.batch_size=2"])
        .output()
        .expect("runs");
    let text = ok(out, "robot train");
    assert!(text.contains("2 steps"), "{text}");
    let eval = dir.join("eval");
    let out = bin()
        .args(["robot", "eval", "--suite", "metaworld", "--python", &py, "--run"])
        .arg(&run)
        .arg("--out")
        .arg(&eval)
        .args(["--chains", "1", "--max-steps", "5", "--size", "32", "--tasks", "reach", "--record"])
        .output()
        .expect("runs");
    let text = ok(out, "robot eval");
    assert!(text.contains("| Avg.L. |"), "{text}");
    let rollouts: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(eval.join("rollouts.json")).expect("rollouts"))
            .expect("json");
    let chain = &rollouts["chains"][0];
    assert_eq!(chain["tasks"], serde_json::json!(["reach_goal"]), "{rollouts}");
    assert_eq!(chain["steps"].as_array().map(Vec::len), Some(1), "{rollouts}");
    let row: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(eval.join("table3_row.json")).expect("row"))
            .expect("json");
    assert_eq!(row["chains"], 1);
    assert!(eval.join("videos/chain_0000.png").is_file());
    std::fs::remove_dir_all(&dir).ok();
}

fn calvin_setup() -> Option<(String, std::path::PathBuf)> {
    let (Ok(py), Ok(vendor)) =
        (std::env::var("EXO2EGOPOSE_CALVIN_PYTHON"), std::env::var("EXO2EGOPOSE_CALVIN_VENDOR"))
    else {
        eprintln!(
            "skipped: set EXO2EGOPOSE_CALVIN_PYTHON (a Python with scripts/robot/requirements-calvin.txt) and \
             EXO2EGOPOSE_CALVIN_VENDOR (a folder with calvin_env/ and calvin_eval/: checkouts of mees/calvin_env and mees/calvin)"
        );
        return None;
    };
    Some((py, std::path::PathBuf::from(vendor)))
}

fn calvin_eval(py: &str, vendor: &Path, out: &Path, args: &[&str]) -> (String, serde_json::Value) {
    let o = bin()
        .args(["robot", "eval", "--suite", "calvin", "--python", py, "--calvin-env"])
        .arg(vendor.join("calvin_env"))
        .arg("--calvin")
        .arg(vendor.join("calvin_eval"))
        .arg("--out")
        .arg(out)
        .args(["--size", "64"])
        .args(args)
        .output()
        .expect("runs");
    let text = ok(o, "robot eval --suite calvin");
    let row = serde_json::from_str(&std::fs::read_to_string(out.join("table3_row.json")).expect("row"))
        .expect("json");
    (text, row)
}

#[test]
fn calvin_simulator_scores_a_scripted_subtask_and_the_idle_policy() {
    let Some((py, vendor)) = calvin_setup() else { return };
    let dir = std::env::temp_dir().join(format!("exo2egopose-calvin-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // Pressing the button from the simulator's state: CALVIN's oracle reports turn_on_led.
    let (_, row) =
        calvin_eval(&py, &vendor, &dir.join("scripted"), &["--scripted", "turn_on_led", "--chains", "1"]);
    assert_eq!(row["success"][0], 1.0, "{row}");
    // The idle policy over the protocol, on a chain of CALVIN's generator with its 360 steps.
    let (_, row) = calvin_eval(&py, &vendor, &dir.join("idle"), &["--idle", "--chains", "1"]);
    assert_eq!(row["avg_len"], 0.0, "{row}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("idle/rollouts.json")).expect("rollouts"))
            .expect("json");
    assert_eq!(r["chains"][0]["tasks"].as_array().map(Vec::len), Some(5), "{r}");
    assert_eq!(r["chains"][0]["steps"], serde_json::json!([360]), "{r}");
    // A trained policy (one step on the CALVIN fixture) served through the protocol.
    let run = dir.join("run");
    let out = bin()
        .args(["robot", "train", "--data"])
        .arg(calvin_fixture().parent().expect("fixture"))
        .arg("--out")
        .arg(&run)
        .args(["--set", "model.policy.backbone.seq_len=8", "--set", "model.min_window=4"])
        .args(["--set", "train.max_steps=1", "--set", "data.batch_size=2"])
        .output()
        .expect("runs");
    ok(out, "robot train on the CALVIN fixture");
    let (text, row) = calvin_eval(
        &py,
        &vendor,
        &dir.join("policy"),
        &["--run", run.to_str().expect("utf-8"), "--chains", "1", "--max-steps", "12"],
    );
    assert_eq!(row["chains"], 1, "{row}");
    assert!(text.contains("gr1-policy"), "{text}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn table3_refuses_a_teacher_that_is_not_a_run() {
    let dir = std::env::temp_dir().join(format!("exo2egopose-table3-cli-{}", std::process::id()));
    let out =
        bin().args(["table3", "--teacher", "/nonexistent/run", "--out"]).arg(&dir).output().expect("runs");
    let text = err(out, "table3 without a teacher run");
    assert!(text.contains("/nonexistent/run") && text.contains("config.toml"), "{text}");
    let out = bin()
        .args(["table3", "--preset", "huge", "--teacher", "/nonexistent/run", "--out"])
        .arg(&dir)
        .output()
        .expect("runs");
    assert!(err(out, "table3 with an unknown preset").contains("unknown table3 preset `huge`"));
    std::fs::remove_dir_all(&dir).ok();
}

/// The whole smoke table (collect, two rows × three seeds, rollouts): minutes, so on request:
/// `EXO2EGOPOSE_ROBOT_PYTHON=PY EXO2EGOPOSE_TEACHER=RUN cargo test --release -p exo2egopose --test robot_cli -- --ignored table3_smoke`.
#[test]
#[ignore]
fn table3_smoke_runs_end_to_end() {
    let (Ok(py), Ok(teacher)) =
        (std::env::var("EXO2EGOPOSE_ROBOT_PYTHON"), std::env::var("EXO2EGOPOSE_TEACHER"))
    else {
        eprintln!(
            "skipped: set EXO2EGOPOSE_ROBOT_PYTHON and EXO2EGOPOSE_TEACHER (a trained Exo2EgoPose run)"
        );
        return;
    };
    let dir = std::env::temp_dir().join(format!("exo2egopose-table3-smoke-{}", std::process::id()));
    let out = bin()
        .args([
            "table3",
            "--preset",
            "smoke",
            "--seeds",
            "1",
            "--python",
            &py,
            "--teacher",
            &teacher,
            "--out",
        ])
        .arg(&dir)
        .output()
        .expect("runs");
    let text = ok(out, "table3 --preset smoke");
    assert!(
        text.contains("| GR-1 (no teacher) | 1 |")
            && text.contains("| GR-1 distilled from Exo2EgoPose | 1 |"),
        "{text}"
    );
    let js: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("table3.json")).expect("json")).expect("json");
    assert_eq!(js["rows"][1]["seeds"].as_array().map(Vec::len), Some(1), "{js}");
    std::fs::remove_dir_all(&dir).ok();
}
