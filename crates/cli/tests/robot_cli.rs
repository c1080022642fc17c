//! `robot info` on the CALVIN fixture, and `robot collect` of the Meta-World suite where a Python
//! with its requirements is present (`EXO2EGOPOSE_ROBOT_PYTHON`; skipped with a message
//! otherwise).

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
    std::fs::remove_dir_all(&dir).ok();
}
