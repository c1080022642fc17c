//! `prepare assemblyhands` through the binary on a fixture in the real schemas: the report it
//! prints, a rerun that writes nothing, and a prepared benchmark that `extract`, `train` and
//! `eval` accept like any other.

mod common;
use common::*;

#[path = "../../datasets/tests/support/assemblyhands.rs"]
mod assemblyhands;

#[test]
fn prepared_assemblyhands_trains_and_evaluates() {
    let f = assemblyhands::write_fixture("cli");
    let out = f.root.join("bench");
    let prepare = || {
        bin()
            .args(["prepare", "assemblyhands", "--src"])
            .arg(&f.src)
            .arg("--out")
            .arg(&out)
            .arg("--exo-frames")
            .arg(&f.exo)
            .output()
            .expect("prepare")
    };
    let text = ok(prepare(), "prepare");
    assert!(text.contains("7 episodes written, 0 unchanged"), "{text}");
    assert!(text.contains("dropped      1: no frame of the segment has a valid hand"), "{text}");
    let text = ok(prepare(), "prepare again");
    assert!(text.contains("0 episodes written, 7 unchanged"), "{text}");

    // The long val segments [310, 345] and [350, 385] have 18 frames each, enough for evaluation
    // samples; they are of one sequence, so they share a split (test: the fixture's one val
    // sequence is the seeded half that goes to test).
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).expect("manifest")).expect("json");
    let split_of = |span: &str| {
        let e = manifest["episodes"]
            .as_array()
            .expect("episodes")
            .iter()
            .find(|e| e["id"].as_str().is_some_and(|id| id.contains(span)));
        e.expect("the long segment")["split"].as_str().expect("split").to_string()
    };
    let splits = [split_of("_000310-000345_"), split_of("_000350-000385_")];
    assert!(splits.iter().all(|s| s == "test"), "{splits:?}");
    let split = "test";
    let features = f.root.join("features");
    ok(
        bin()
            .args(["extract", "--preset", "tiny", "--data"])
            .arg(&out)
            .arg("--out")
            .arg(&features)
            .output()
            .expect("extract"),
        "extract",
    );
    let run = f.root.join("run");
    ok(
        bin()
            .args(["train", "--preset", "tiny", "--data"])
            .arg(&out)
            .arg("--features")
            .arg(&features)
            .arg("--out")
            .arg(&run)
            // The fixture's one val sequence went whole to test; validate there.
            .args(["--set", "train.max_steps=2", "--set", "data.batch_size=2", "--set", "train.eval_every=0"])
            .args(["--set", "data.val_split=test"])
            .output()
            .expect("train"),
        "train",
    );
    let text =
        ok(bin().args(["eval", "--run"]).arg(&run).args(["--split", split]).output().expect("eval"), "eval");
    let scores: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("eval").join("test.json")).expect("scores"))
            .expect("json");
    assert!(scores["samples"].as_u64().expect("samples") >= 8, "{text}");
    assert!(scores["mpjpe_mm"].as_f64().expect("mpjpe").is_finite(), "{text}");
}

#[test]
fn extract_shards_into_separate_caches_merge_by_copying() {
    let f = assemblyhands::write_fixture("cli-shards");
    let data = f.root.join("bench");
    ok(
        bin()
            .args(["prepare", "assemblyhands", "--src"])
            .arg(&f.src)
            .arg("--out")
            .arg(&data)
            .arg("--exo-frames")
            .arg(&f.exo)
            .output()
            .expect("prepare"),
        "prepare",
    );
    let extract = |out: &std::path::Path, shard: Option<&str>| {
        let mut c = bin();
        c.args(["extract", "--preset", "tiny", "--data"]).arg(&data).arg("--out").arg(out);
        if let Some(s) = shard {
            c.args(["--shard", s]);
        }
        ok(c.output().expect("extract"), "extract")
    };
    let (a, b, whole) = (f.root.join("cache-a"), f.root.join("cache-b"), f.root.join("cache-whole"));
    let ta = extract(&a, Some("1/2"));
    let tb = extract(&b, Some("2/2"));
    let count = |t: &str| {
        t.split("extracted ").nth(1).and_then(|r| r.split(' ').next()).and_then(|n| n.parse::<usize>().ok())
    };
    assert_eq!(count(&ta).expect("count") + count(&tb).expect("count"), 7, "{ta}\n{tb}");
    for e in std::fs::read_dir(b.join("episodes")).expect("episodes").flatten() {
        std::fs::copy(e.path(), a.join("episodes").join(e.file_name())).expect("copy");
    }
    let t = extract(&a, None);
    assert!(t.contains("extracted 0 episodes (7 already in the cache)"), "{t}");
    extract(&whole, None);
    let manifest = |d: &std::path::Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(d.join("manifest.json")).expect("manifest")).expect("json")
    };
    assert_eq!(manifest(&a), manifest(&whole));
    // The same tensors (the files' metadata maps are not in a fixed order, so bytes may differ).
    for e in std::fs::read_dir(whole.join("episodes")).expect("episodes").flatten() {
        let (x, y) = (
            std::fs::read(e.path()).expect("whole"),
            std::fs::read(a.join("episodes").join(e.file_name())).expect("merged"),
        );
        let (x, y) = (
            safetensors::SafeTensors::deserialize(&x).expect("st"),
            safetensors::SafeTensors::deserialize(&y).expect("st"),
        );
        let mut names = x.names();
        names.sort();
        assert_eq!(names.len(), y.names().len());
        for n in names {
            assert_eq!(
                x.tensor(n).expect("x").data(),
                y.tensor(n).expect("y").data(),
                "{n} of {:?}",
                e.file_name()
            );
        }
    }
}
