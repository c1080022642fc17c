//! `table1` / `table2` through the binary on a small synthetic benchmark: every (row, seed) gets
//! its run directory and evaluation, the table holds mean ± std over the seeds, a rerun trains
//! nothing, and `tsne` draws Fig. 5 from a trained Exo2EgoPose run.

mod common;
use common::*;

use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn synth(dir: &Path) -> PathBuf {
    let data = dir.join("data");
    ok(
        bin()
            .args(["synth", "--episodes", "6", "--seed", "4", "--image-size", "32", "--out"])
            .arg(&data)
            .output()
            .expect("synth"),
        "synth",
    );
    data
}

#[test]
fn table1_trains_every_row_and_seed_once_and_reports_mean_and_std() {
    let dir = tmp("table1");
    let data = synth(&dir);
    let out = dir.join("t1");
    let run = || {
        bin()
            .args(["table1", "--only", "random,constant-pose,gcbc", "--seeds", "2", "--jobs", "2", "--data"])
            .arg(&data)
            .arg("--out")
            .arg(&out)
            .args(["--set", "train.max_steps=2", "--set", "data.batch_size=2"])
            .output()
            .expect("table1")
    };
    let text = ok(run(), "table1");
    assert!(text.contains("6 runs, 6 to train and evaluate"), "{text}");
    for row in ["random", "constant-pose", "gcbc"] {
        for s in 0..2 {
            let scores = out.join(format!("runs/{row}/seed{s}/eval/test.json"));
            assert!(scores.is_file(), "{}", scores.display());
        }
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table1.json")).expect("json"))
            .expect("parse");
    let rows = json["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 3);
    let row = |k: &str| rows.iter().find(|r| r["row"] == k).expect("row").clone();
    // The random baseline draws differently per seed; constant pose is deterministic.
    let random = row("random");
    assert_eq!(random["seeds"], serde_json::json!([0, 1]));
    assert!(random["mpjpe"]["std"].as_f64().expect("std") > 0.0);
    assert_eq!(row("constant-pose")["mpjpe"]["std"].as_f64(), Some(0.0));
    let gcbc = row("gcbc");
    let per_seed: Vec<f64> =
        gcbc["mpjpe_mm"].as_array().expect("per seed").iter().filter_map(|v| v.as_f64()).collect();
    assert_eq!(per_seed.len(), 2);
    let mean = (per_seed[0] + per_seed[1]) / 2.0;
    assert!((gcbc["mpjpe"]["mean"].as_f64().expect("mean") - mean).abs() < 1e-9);
    let md = std::fs::read_to_string(out.join("table1.md")).expect("md");
    assert!(md.contains("| GCBC |") && md.contains("45.38 / 12.13"), "{md}");
    // A rerun trains nothing and prints the same table.
    let again = ok(run(), "table1 again");
    assert!(again.contains("6 runs, 0 to train and evaluate"), "{again}");
    assert_eq!(std::fs::read_to_string(out.join("table1.md")).expect("md"), md);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn tsne_draws_fig5_from_a_trained_run_and_table2_rejects_unknown_rows() {
    let dir = tmp("tsne");
    let data = synth(&dir);
    let run = dir.join("run");
    ok(
        bin()
            .args(["train", "--preset", "tiny", "--data"])
            .arg(&data)
            .args(["--features", "on-the-fly", "--out"])
            .arg(&run)
            .args(["--set", "train.max_steps=2", "--set", "data.batch_size=2"])
            .output()
            .expect("train"),
        "train",
    );
    let png = dir.join("fig5.png");
    let text = ok(
        bin()
            .args(["tsne", "--samples", "40", "--run"])
            .arg(&run)
            .arg("--out")
            .arg(&png)
            .output()
            .expect("tsne"),
        "tsne",
    );
    assert!(text.contains("after GMM + LMM"), "{text}");
    let img = datasets::image::read_image(&png).expect("png");
    assert!(img.width > 1000 && img.height > 300, "{}×{}", img.width, img.height);
    let bad = bin()
        .args(["table2", "--only", "no-such-row", "--data"])
        .arg(&data)
        .arg("--out")
        .arg(dir.join("t2"))
        .output()
        .expect("table2");
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("unknown row `no-such-row`") && err.contains("no-gmm"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
