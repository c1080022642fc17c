//! The CALVIN reader on a fixture written in CALVIN's own format by numpy
//! (`scripts/calvin_fixture.py`): the files read back as written, and the windows are those of
//! CALVIN's loader as `reference.json` states them.

use robot::calvin::{Lookup, Split, WindowConfig, fnv1_32};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/calvin")
}

fn reference() -> Value {
    serde_json::from_slice(&std::fs::read(fixture().join("reference.json")).expect("reference"))
        .expect("json")
}

fn usizes(v: &Value) -> Vec<usize> {
    v.as_array().expect("array").iter().map(|x| x.as_u64().expect("int") as usize).collect()
}

fn cfg(r: &Value) -> WindowConfig {
    WindowConfig {
        min_window: r["min_window"].as_u64().expect("min") as usize,
        max_window: r["max_window"].as_u64().expect("max") as usize,
        skip_frames: r["skip_frames"].as_u64().expect("skip") as usize,
    }
}

#[test]
fn the_fixture_reads_back_as_calvins_loader_reads_it() {
    let r = reference();
    let cfg = cfg(&r);
    for split in ["training", "validation"] {
        let want = &r["splits"][split];
        let s = Split::open(&fixture().join(split)).expect("opens");
        assert_eq!(s.validation, split == "validation");
        let recs: Vec<(usize, usize)> = want["recordings"]
            .as_array()
            .expect("recordings")
            .iter()
            .map(|p| (p[0].as_u64().expect("s") as usize, p[1].as_u64().expect("e") as usize))
            .collect();
        assert_eq!(s.recordings, recs, "{split}: ep_start_end_ids.npy");
        let texts: Vec<&str> = s.lang.iter().map(|a| a.text.as_str()).collect();
        let tasks: Vec<&str> = s.lang.iter().map(|a| a.task.as_str()).collect();
        let want_texts: Vec<&str> =
            want["ann"].as_array().expect("ann").iter().map(|v| v.as_str().expect("s")).collect();
        let want_tasks: Vec<&str> =
            want["tasks"].as_array().expect("t").iter().map(|v| v.as_str().expect("s")).collect();
        assert_eq!((texts, tasks), (want_texts, want_tasks), "{split}: language.ann / language.task");
        let ranges: Vec<usize> = s.lang.iter().flat_map(|a| [a.start, a.end]).collect();
        let want_ranges: Vec<usize> =
            want["indx"].as_array().expect("indx").iter().flat_map(usizes).collect();
        assert_eq!(ranges, want_ranges, "{split}: info.indx");
        let emb = s.lang_emb.as_ref().expect("embeddings converted");
        assert_eq!(emb.shape, [s.lang.len(), 384]);
        let emb = emb.to_f32().expect("f32");
        for (i, w) in want["emb_first"].as_array().expect("emb").iter().enumerate() {
            assert_eq!(emb[i * 384], w.as_f64().expect("f") as f32, "{split}: emb[{i}, 0, 0]");
        }
        assert!(
            s.statistics
                .as_ref()
                .is_some_and(|v| v["act_min_bound"].as_array().is_some_and(|a| a.len() == 7))
        );

        let lang = s.lang_lookup(&cfg).expect("lang lookup");
        assert_eq!(lang.episode, usizes(&want["episode_lookup"]), "{split}: episode_lookup");
        assert_eq!(lang.lang.clone().expect("lang"), usizes(&want["lang_lookup"]), "{split}: lang_lookup");
        let vision = s.vision_lookup(&cfg).expect("vision lookup");
        assert_eq!(vision.episode, usizes(&want["vision_lookup"]), "{split}: vision lookup");
        let limits: Vec<usize> = (0..lang.len()).map(|i| lang.max_window(i, &cfg)).collect();
        assert_eq!(limits, usizes(&want["lang_max_windows"]), "{split}: window limits");
        let mut never = |_: usize| -> usize { panic!("validation sizes are not drawn") };
        let sizes = |l: &Lookup, never: &mut dyn FnMut(usize) -> usize| -> Vec<usize> {
            (0..l.len()).map(|i| l.window_size(i, &cfg, true, never)).collect()
        };
        assert_eq!(sizes(&lang, &mut never), usizes(&want["lang_validation_sizes"]), "{split}: lang sizes");
        assert_eq!(
            sizes(&vision, &mut never),
            usizes(&want["vision_validation_sizes"]),
            "{split}: vision sizes"
        );

        let f = s.read_frame(recs[0].0).expect("first frame");
        assert_eq!((f.rgb_static.height, f.rgb_static.width, f.rgb_static.channels), (200, 200, 3));
        assert_eq!((f.rgb_gripper.height, f.rgb_gripper.width), (84, 84));
        assert_eq!((f.robot_obs.len(), f.scene_obs.len()), (15, 24));
        let sums = &want["first_frame"];
        let close = |got: f64, key: &str| {
            let w = sums[key].as_f64().expect("sum");
            assert!((got - w).abs() <= 1e-4 * w.abs().max(1.0), "{split}: sum of {key} {got} vs {w}");
        };
        close(f.rgb_static.data.iter().map(|&b| b as f64).sum(), "rgb_static");
        close(f.rgb_gripper.data.iter().map(|&b| b as f64).sum(), "rgb_gripper");
        close(f.robot_obs.iter().map(|&x| x as f64).sum(), "robot_obs");
        close(f.scene_obs.iter().map(|&x| x as f64).sum(), "scene_obs");
        close(f.actions.iter().map(|&x| x as f64).sum(), "actions");
        close(f.rel_actions.iter().map(|&x| x as f64).sum(), "rel_actions");
    }
}

#[test]
fn a_window_is_padded_as_calvin_pads_it() {
    let r = reference();
    let cfg = cfg(&r);
    let want = &r["splits"]["training"]["padded_window"];
    let s = Split::open(&fixture().join("training")).expect("opens");
    let lookup = s.lang_lookup(&cfg).expect("lookup");
    let idx = want["lookup_index"].as_u64().expect("idx") as usize;
    let size = want["window_size"].as_u64().expect("size") as usize;
    let w = s.load_window(&lookup, idx, size, &cfg).expect("window");
    assert_eq!((w.len, w.frames.len(), w.rel_actions.len(), w.robot_obs.len()), (size, size, 8, 8));
    let rows = |v: &Value| -> Vec<Vec<f32>> {
        v.as_array()
            .expect("rows")
            .iter()
            .map(|r| r.as_array().expect("row").iter().map(|x| x.as_f64().expect("f") as f32).collect())
            .collect()
    };
    let rel: Vec<Vec<f32>> = w.rel_actions.iter().map(|a| a.to_vec()).collect();
    assert_eq!(rel, rows(&want["rel_actions"]), "motion zero-padded, gripper repeated");
    assert_eq!(w.robot_obs, rows(&want["robot_obs"]), "robot_obs repeated");
    assert_eq!(w.actions[7], w.actions[size - 1], "absolute actions repeated");
    assert_eq!(s.lang[w.lang.expect("a language window")].text, want["language"].as_str().expect("text"));
}

#[test]
fn training_window_sizes_stay_within_the_limit() {
    let r = reference();
    let cfg = cfg(&r);
    let s = Split::open(&fixture().join("training")).expect("opens");
    let lookup = s.lang_lookup(&cfg).expect("lookup");
    let mut rng = util::rng::SplitMix64::new(7);
    let mut seen = std::collections::BTreeSet::new();
    for i in 0..lookup.len() {
        for _ in 0..20 {
            let n = lookup.window_size(i, &cfg, false, &mut |n| rng.below(n));
            assert!((cfg.min_window..=lookup.max_window(i, &cfg)).contains(&n), "window {i}: size {n}");
            seen.insert(n);
        }
    }
    assert_eq!(seen.len(), cfg.max_window - cfg.min_window + 1, "every size is drawn somewhere: {seen:?}");
}

#[test]
fn fnv1_32_matches_the_published_test_vectors() {
    assert_eq!(fnv1_32(b""), 0x811c_9dc5);
    assert_eq!(fnv1_32(b"a"), 0x050c_5d7e);
    assert_eq!(fnv1_32(b"foobar"), 0x31f0_b262);
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("dirs");
    for e in std::fs::read_dir(from).expect("read") {
        let e = e.expect("entry");
        if e.path().is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).expect("copy");
        }
    }
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("exo2egopose-calvin-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn bad_input_is_refused_naming_the_file_and_what_to_do() {
    let root = scratch("bad");
    let split = root.join("training");
    copy_dir(&fixture().join("training"), &split);
    // Only the pickle: the conversion step is named.
    std::fs::remove_file(split.join("lang_annotations/auto_lang_ann.json")).expect("rm");
    let e = Split::open(&split).expect_err("pickle only");
    assert!(e.to_string().contains("calvin_to_json.py"), "{e}");
    assert!(e.file.ends_with("lang_annotations/auto_lang_ann.npy"), "{e}");
    copy_dir(&fixture().join("training"), &split);
    // A missing frame file, inside a window.
    std::fs::remove_file(split.join("episode_0358485.npz")).expect("rm");
    let s = Split::open(&split).expect("opens");
    let cfg = WindowConfig { min_window: 4, max_window: 8, skip_frames: 1 };
    let lookup = s.lang_lookup(&cfg).expect("lookup");
    let e = s.load_window(&lookup, 0, 8, &cfg).expect_err("missing frame");
    assert_eq!(e.frame, Some(358485), "{e}");
    assert!(e.to_string().contains("frame file is missing"), "{e}");
    // A frame that is not an npz archive.
    std::fs::write(split.join("episode_0358485.npz"), b"not a zip").expect("write");
    let e = s.read_frame(358485).expect_err("not npz");
    assert!(e.to_string().contains("not an .npz archive"), "{e}");
    // Window parameters CALVIN would divide by zero on.
    let e = s.lang_lookup(&WindowConfig { skip_frames: 0, ..cfg }).expect_err("skip 0");
    assert!(e.to_string().contains("skip_frames"), "{e}");
    // A directory that names neither split.
    let other = root.join("frames");
    copy_dir(&fixture().join("validation"), &other);
    let e = Split::open(&other).expect_err("no split name");
    assert!(e.to_string().contains("`training` or `validation`"), "{e}");
    std::fs::remove_dir_all(&root).ok();
}
