//! The EgoMe-pose reader on a small fixture in EgoMe's annotation schema (the example record of docs/datasets.md, four
//! pairs over train/val/test, one of them a FALSE imitation, one step too sparsely labelled) with
//! pose files in the reader's documented format and PNG frames written here: the benchmark it
//! writes opens and loads, the stored values are the fixture's, a rerun writes nothing, and each
//! kind of malformed input is refused with the file, the key path and, where they apply, the
//! episode and the frame.

use datasets::image::{RgbImage, encode_png, read_image, write_png};
use datasets::prepare::egome::{
    self, DROP_FALSE_KEY, DROP_FALSE_STEP, DROP_NO_EXO_STEP, DROP_NO_POSES, Options,
};
use datasets::prepare::frames::FrameSrc;
use datasets::prepare::{Prepared, Report, Shard, WriteOptions, Written, write_benchmark};
use datasets::{Alignment, Benchmark, DatasetError};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const SRC_FPS: f64 = 30.0;
const W: u32 = 32;
const H: u32 = 24;

/// The example pair of docs/datasets.md, in train; its second step is labelled on half of its frames.
const A: &str = "JS3-R3-20240827_TRUE_240827161617";
/// An erroneous imitation, in train.
const B: &str = "JS3-R3-20240827_FALSE_240827170000";
/// A pair in val whose left hand is confident, with one frame without hands.
const C: &str = "KT1-R2-20240901_TRUE_240901093000";
/// A pair in test.
const D: &str = "LB2-R1-20240903_TRUE_240903150000";

const SPARSE: &str = "fewer than 95% of the frames have a hand with score ≥ 0.6";

struct PairSpec {
    base: &'static str,
    split: &'static str,
    ego_duration: f64,
    exo_duration: f64,
    coarse: [&'static str; 2],
    scene: &'static str,
    action: &'static str,
    ego_steps: Vec<(i64, [f64; 2], &'static str)>,
    exo_steps: Vec<(i64, [f64; 2], &'static str)>,
}

fn pairs() -> Vec<PairSpec> {
    vec![
        PairSpec {
            base: A,
            split: "train",
            ego_duration: 11.5,
            exo_duration: 14.2,
            coarse: [
                "I pour water into a cup and stir it.",
                "The person pours water into a cup and stirs it.",
            ],
            scene: "kitchen",
            action: "make a drink",
            ego_steps: vec![
                (1, [0.5, 5.0], "T: pick up the kettle and pour water into the cup"),
                (2, [5.0, 10.8], "T: stir the water with a spoon"),
            ],
            exo_steps: vec![
                (1, [0.8, 6.1], "pick up the kettle and pour water into the cup"),
                (2, [6.1, 12.9], "stir the water with a spoon"),
            ],
        },
        PairSpec {
            base: B,
            split: "train",
            ego_duration: 6.0,
            exo_duration: 7.0,
            coarse: ["I wash a cup and dry it.", "The person washes a cup and dries it."],
            scene: "kitchen",
            action: "wash a cup",
            ego_steps: vec![
                (1, [0.5, 3.0], "T: wash the cup"),
                (2, [3.0, 5.5], "F: dry the cup with a towel"),
            ],
            exo_steps: vec![(1, [0.4, 3.5], "wash the cup"), (2, [3.5, 6.5], "dry the cup with a towel")],
        },
        PairSpec {
            base: C,
            split: "val",
            ego_duration: 4.0,
            exo_duration: 5.0,
            coarse: ["I take a fork out of the drawer.", "The person takes a fork out of the drawer."],
            scene: "dining room",
            action: "set the table",
            ego_steps: vec![(1, [0.2, 2.0], "T: open the drawer"), (2, [2.0, 3.8], "T: take out a fork")],
            exo_steps: vec![(1, [0.3, 2.5], "open the drawer"), (2, [2.5, 4.7], "take out a fork")],
        },
        PairSpec {
            base: D,
            split: "test",
            ego_duration: 2.5,
            exo_duration: 3.0,
            coarse: ["I switch on the lamp.", "The person switches on the lamp."],
            scene: "bedroom",
            action: "turn on a light",
            ego_steps: vec![(1, [0.2, 2.0], "T: switch on the lamp")],
            exo_steps: vec![(1, [0.4, 2.8], "switch on the lamp")],
        },
    ]
}

fn ego(base: &str) -> String {
    format!("{base}_ego")
}

fn exo(base: &str) -> String {
    format!("{base}_exo")
}

fn entry(
    view: &str,
    matched: &str,
    duration: f64,
    coarse: &str,
    steps: &[(i64, [f64; 2], &str)],
    p: &PairSpec,
) -> Value {
    let fine: Vec<Value> = steps
        .iter()
        .map(|(order, ts, text)| json!({"Step order": order, "Step timestamp": ts, "Step discription": text}))
        .collect();
    json!({
        "View": view,
        "Match video": matched,
        "Duration": duration,
        "Coarse-level": coarse,
        "Fine-level": fine,
        "Video type": view.to_lowercase(),
        "Scene": p.scene,
        "Action": p.action,
        "Split": p.split,
    })
}

/// The labeler's joint `j` of `hand` (0 right, 1 left) in source frame `f`, mm (exact in f32).
fn coord(f: usize, j: usize, hand: usize) -> [f64; 3] {
    let (f, j) = (f as f64, j as f64);
    [10.0 * j + 0.5 * f + 100.0 * hand as f64, -5.0 * j + 0.25 * f, 400.0 + j + f]
}

fn num_frames(duration: f64) -> usize {
    (duration * SRC_FPS).round() as usize
}

/// Whether source frame `f` of ego video `base` lists hands.
fn has_hands(base: &str, f: usize) -> bool {
    match base {
        // Step 2 (frames 150…324) is labelled on every other sampled frame only.
        A => !(150..=324).contains(&f) || (f / 2).is_multiple_of(2),
        C => f != 30,
        _ => true,
    }
}

fn hand(side: &str, score: f64, f: usize, idx: usize) -> Value {
    json!({"side": side, "score": score, "joints_mm": (0..21).map(|j| coord(f, j, idx)).collect::<Vec<_>>()})
}

fn pose_file(p: &PairSpec) -> Value {
    let n = num_frames(p.ego_duration);
    let frames: Vec<Value> = (0..n)
        .filter(|&f| has_hands(p.base, f))
        .map(|f| {
            let right = hand("right", 0.93, f, 0);
            let mut left = hand("left", if p.base == C { 0.8 } else { 0.55 }, f, 1);
            if p.base == C {
                let flags: Vec<u8> = (0..21).map(|j| u8::from(j != 5)).collect();
                left["joint_valid"] = json!(flags);
            }
            json!({"frame": f, "hands": [right, left]})
        })
        .collect();
    json!({
        "video": ego(p.base),
        "fps": SRC_FPS,
        "num_frames": n,
        "width": W,
        "height": H,
        "intrinsics": {"fx": 30.0, "fy": 30.5, "cx": 16.0, "cy": 12.0},
        "frames": frames,
    })
}

/// A frame whose pixels encode its video and frame number.
fn frame_image(f: usize, tag: u8, w: u32) -> RgbImage {
    RgbImage::filled(w, H, [(f % 256) as u8, (f / 256) as u8, tag])
}

fn decode_frame(path: &Path) -> (usize, u8) {
    let img = read_image(path).expect("frame reads");
    let [lo, hi, tag] = img.get(0, 0);
    (lo as usize + 256 * hi as usize, tag)
}

struct Fixture {
    root: PathBuf,
    /// Split → annotation file.
    annotations: BTreeMap<String, Value>,
    /// Ego video → pose file.
    poses: BTreeMap<String, Value>,
}

impl Fixture {
    fn new(name: &str) -> Self {
        let root = std::env::temp_dir().join(format!("exo2egopose-egome-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let mut annotations: BTreeMap<String, Value> = BTreeMap::new();
        let mut poses = BTreeMap::new();
        for p in pairs() {
            let file = annotations.entry(p.split.to_string()).or_insert_with(|| json!({"annotations": {}}));
            file["annotations"][exo(p.base)] =
                entry("Exo", &ego(p.base), p.exo_duration, p.coarse[1], &p.exo_steps, &p);
            file["annotations"][ego(p.base)] =
                entry("Ego", &exo(p.base), p.ego_duration, p.coarse[0], &p.ego_steps, &p);
            if p.base != B {
                poses.insert(ego(p.base), pose_file(&p));
            }
        }
        Fixture { root, annotations, poses }
    }

    fn src(&self) -> PathBuf {
        self.root.join("egome")
    }

    fn pose_path(&self, base: &str) -> PathBuf {
        self.src().join("poses").join(format!("{}.json", ego(base)))
    }

    fn frame_path(&self, view: &str, video: &str, f: usize) -> PathBuf {
        self.root.join(format!("{view}_frames")).join(video).join(format!("{f:06}.png"))
    }

    /// Writes the annotation and pose files, and with `frames` the PNG frames of every video.
    fn write(&self, frames: bool) -> PathBuf {
        let src = self.src();
        std::fs::create_dir_all(src.join("annotations")).expect("annotations dir");
        std::fs::create_dir_all(src.join("poses")).expect("poses dir");
        for (split, v) in &self.annotations {
            let text = serde_json::to_vec_pretty(v).expect("json");
            std::fs::write(src.join("annotations").join(format!("{split}.json")), text)
                .expect("annotation file");
        }
        for (video, v) in &self.poses {
            let text = serde_json::to_vec(v).expect("json");
            std::fs::write(src.join("poses").join(format!("{video}.json")), text).expect("pose file");
        }
        if frames {
            for p in pairs().iter().filter(|p| p.base != B) {
                for (view, video, duration, tag) in
                    [("ego", ego(p.base), p.ego_duration, 1), ("exo", exo(p.base), p.exo_duration, 2)]
                {
                    std::fs::create_dir_all(self.frame_path(view, &video, 0).parent().expect("dir"))
                        .expect("frames dir");
                    for f in 0..num_frames(duration) {
                        // Plain writes: the atomic, synced `write_png` is slow for a thousand frames.
                        std::fs::write(self.frame_path(view, &video, f), encode_png(&frame_image(f, tag, W)))
                            .expect("frame");
                    }
                }
            }
        }
        src
    }

    fn opts(&self) -> Options {
        Options {
            ego_frames: Some(self.root.join("ego_frames")),
            exo_frames: Some(self.root.join("exo_frames")),
            ..Options::default()
        }
    }

    fn ann(&mut self, split: &str, key: &str) -> &mut Value {
        &mut self.annotations.get_mut(split).expect("split")["annotations"][key]
    }

    fn pose(&mut self, base: &str) -> &mut Value {
        self.poses.get_mut(&ego(base)).expect("pose file")
    }

    /// Options that decode the videos, so that reading needs no frame files.
    fn video_opts(&self) -> Options {
        Options { exo_size: Some((W, H)), ..Options::default() }
    }

    /// Reads the fixture as written so far, expecting an error.
    fn error(&self) -> DatasetError {
        egome::read(&self.src(), &self.video_opts()).expect_err("the reader refuses the input")
    }
}

impl Drop for Fixture {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

fn write(out: &Path, p: Prepared) -> datasets::Result<Written> {
    let progress = |_: usize, _: Option<usize>| {};
    let w = WriteOptions { shard: Shard::ALL, workers: 2, progress: &progress };
    write_benchmark(out, &p.benchmark, p.fps, p.drafts, p.report, p.source, &w)
}

/// Asserts an error's file (its last components), key path and message.
#[track_caller]
fn check(e: &DatasetError, file: &str, field: &str, message: &str) {
    assert!(e.file.ends_with(file), "file should end in {file}: {e}");
    assert_eq!(e.field.as_deref(), Some(field), "{e}");
    assert!(e.message.contains(message), "message should contain `{message}`: {e}");
}

#[test]
fn fixture_becomes_a_benchmark_with_the_fixtures_values() {
    let fix = Fixture::new("full");
    let src = fix.write(true);
    let p = egome::read(&src, &fix.opts()).expect("read");
    let ids: Vec<&str> = p.drafts.iter().map(|d| d.id.as_str()).collect();
    let a1 = format!("{}_step01", ego(A));
    let (c1, c2, d1) =
        (format!("{}_step01", ego(C)), format!("{}_step02", ego(C)), format!("{}_step01", ego(D)));
    assert_eq!(ids, [a1.as_str(), c1.as_str(), c2.as_str(), d1.as_str()]);
    assert_eq!(p.report.dropped.get(DROP_FALSE_KEY), Some(&2), "{:?}", p.report.dropped);
    assert_eq!(p.report.dropped.get(SPARSE), Some(&1), "{:?}", p.report.dropped);
    assert_eq!(p.report.dropped.len(), 2, "{:?}", p.report.dropped);
    assert_eq!(p.source["reader"], "egome");

    let out = fix.root.join("bench");
    let w = write(&out, p).expect("write");
    assert_eq!((w.written, w.unchanged, w.manifest_written), (4, 0, true));

    let b = Benchmark::open(&out).expect("open");
    assert_eq!(b.manifest.benchmark, "egome");
    assert_eq!(b.manifest.fps, 15.0);
    let train = b.load_split("train").expect("train");
    let val = b.load_split("val").expect("val");
    let test = b.load_split("test").expect("test");
    assert_eq!((train.len(), val.len(), test.len()), (1, 2, 1));

    // Pair A, step 1: ego 0.5–5.0 s = source frames 15…150 at 30 fps, sampled every 2nd frame.
    let ep = &train[0];
    assert_eq!(ep.id(), a1);
    assert_eq!(ep.num_frames(), 68);
    let k = ep.meta.ego.intrinsics;
    assert_eq!((k.fx, k.fy, k.cx, k.cy, k.width, k.height), (30.0, 30.5, 16.0, 12.0, W, H));
    assert_eq!(ep.meta.instructions.len(), 1);
    let ins = &ep.meta.instructions[0];
    assert_eq!(
        (ins.text.as_str(), ins.start, ins.end),
        ("pick up the kettle and pour water into the cup", 0, 67)
    );
    for t in [0, 1, 40, 67] {
        let f = 15 + 2 * t;
        assert_eq!(decode_frame(&ep.ego_frame_path(t)), (f, 1), "ego frame {t}");
        for j in 0..21 {
            let c = coord(f, j, 0);
            assert_eq!(ep.poses[t][j], [c[0] as f32, c[1] as f32, c[2] as f32], "frame {t} joint {j}");
            assert!(ep.valid[t][j]);
            // The left hand scores 0.55 < 0.6: invalid, stored as zeros.
            assert!(!ep.valid[t][21 + j], "frame {t} joint {}", 21 + j);
            assert_eq!(ep.poses[t][21 + j], [0.0; 3]);
        }
        assert_eq!(ep.ego_extrinsics[t].to_3x4(), hands::Rigid::IDENTITY.to_3x4());
    }
    // The exo view: its step 1, 0.8–6.1 s = frames 24…183, sampled 24, 26, …, 182 (80 frames).
    assert_eq!(ep.meta.exo.len(), 1);
    let x = &ep.meta.exo[0];
    assert_eq!((x.name.as_str(), x.num_frames, x.intrinsics, x.extrinsic), (exo(A).as_str(), 80, None, None));
    assert_eq!(x.alignment, Alignment::Linear { scale: 79.0 / 67.0, offset: 0.0 });
    assert_eq!(ep.exo_time(0, 0), 0);
    assert_eq!(ep.exo_time(0, 67), 79, "the ego step's last frame is the exo step's last frame");
    assert_eq!(decode_frame(&ep.exo_frame_path(0, 0)), (24, 2));
    assert_eq!(decode_frame(&ep.exo_frame_path(0, ep.exo_time(0, 67))), (182, 2));

    // Pair C, step 1: frames 6…60; frame 30 (episode frame 12) has no hands; the left hand is
    // confident but its joint 5 is flagged invalid.
    let ep = val.iter().find(|e| e.id() == c1).expect("C step 1");
    assert_eq!(ep.num_frames(), 28);
    assert!(ep.valid[12].iter().all(|v| !v));
    assert!(ep.valid[11][21] && !ep.valid[11][26] && ep.valid[11][41]);
    let c = coord(6 + 2 * 11, 20, 1);
    assert_eq!(ep.poses[11][41], [c[0] as f32, c[1] as f32, c[2] as f32]);
    assert_eq!(ep.meta.instructions[0].text, "open the drawer");
    let ep = val.iter().find(|e| e.id() == c2).expect("C step 2");
    assert_eq!(ep.meta.instructions[0].text, "take out a fork");
    // Exo step 2 of C: 2.5–4.7 s = frames 75…141 → 75, 77, …, 141 (34 frames).
    assert_eq!(ep.meta.exo[0].num_frames, 34);
    assert_eq!(ep.exo_time(0, ep.num_frames() - 1), 33);
    assert_eq!(decode_frame(&ep.exo_frame_path(0, 33)), (141, 2));

    let ep = &test[0];
    assert_eq!(ep.id(), d1);
    assert!(ep.valid.iter().all(|v| v[..21].iter().all(|&x| x) && v[21..].iter().all(|&x| !x)));

    // Expected vs found, as written.
    let report: Report =
        serde_json::from_slice(&std::fs::read(out.join("prepare-report.json")).expect("report"))
            .expect("report json");
    let counts = |s: &str| {
        let c = &report.splits[s];
        (c.expected, c.found)
    };
    assert_eq!((counts("train"), counts("val"), counts("test")), ((4, 1), (2, 2), (1, 1)));
    assert_eq!(report.splits["train"].frames, 68);
    assert_eq!(report.counts["kept frames without a valid hand"], 1);
    assert!(report.counts["hands below min_score in kept frames"] >= 68);

    // A rerun on the same input writes nothing.
    let again = egome::read(&src, &fix.opts()).expect("read again");
    let w = write(&out, again).expect("rewrite");
    assert_eq!((w.written, w.unchanged, w.manifest_written), (0, 4, false));
}

#[test]
fn a_step_marked_f_drops_its_whole_pair() {
    let mut fix = Fixture::new("fstep");
    fix.ann("val", &ego(C))["Fine-level"][1]["Step discription"] = json!("F: take out a spoon");
    fix.write(true);
    let p = egome::read(&fix.src(), &fix.opts()).expect("read");
    assert_eq!(p.report.dropped.get(DROP_FALSE_STEP), Some(&2), "{:?}", p.report.dropped);
    assert_eq!(p.report.splits["val"].expected, 2);
    assert!(p.drafts.iter().all(|d| d.split != "val"));
}

#[test]
fn missing_pose_files_and_exo_steps_are_reported_drops() {
    let mut fix = Fixture::new("drops");
    fix.poses.remove(&ego(D));
    let exo_c = fix.ann("val", &exo(C));
    exo_c["Fine-level"].as_array_mut().expect("steps").pop();
    fix.write(true);
    let p = egome::read(&fix.src(), &fix.opts()).expect("read");
    assert_eq!(p.report.dropped.get(DROP_NO_POSES), Some(&1), "{:?}", p.report.dropped);
    assert_eq!(p.report.dropped.get(DROP_NO_EXO_STEP), Some(&1), "{:?}", p.report.dropped);
    assert_eq!(p.drafts.len(), 2);
}

#[test]
fn without_test_json_half_of_the_val_pairs_become_test() {
    let mut fix = Fixture::new("notest");
    let mut test = fix.annotations.remove("test").expect("test file");
    for (key, v) in test["annotations"].as_object_mut().expect("entries") {
        v["Split"] = json!("val");
        fix.annotations.get_mut("val").expect("val")["annotations"][key.as_str()] = v.clone();
    }
    fix.write(true);
    let p = egome::read(&fix.src(), &fix.opts()).expect("read");
    assert_eq!(p.report.counts["pairs moved from val to test (no test.json)"], 1);
    let splits: BTreeMap<&str, &str> = p.drafts.iter().map(|d| (d.id.as_str(), d.split.as_str())).collect();
    // Both steps of C stay together.
    assert_eq!(splits[format!("{}_step01", ego(C)).as_str()], splits[format!("{}_step02", ego(C)).as_str()]);
    let d = splits[format!("{}_step01", ego(D)).as_str()];
    assert_ne!(splits[format!("{}_step01", ego(C)).as_str()], d);
    assert_eq!(p.source["test_from_val"], true);
    let again = egome::read(&fix.src(), &fix.opts()).expect("read again");
    assert_eq!(
        again.drafts.iter().map(|d| d.split.clone()).collect::<Vec<_>>(),
        p.drafts.iter().map(|d| d.split.clone()).collect::<Vec<_>>()
    );
}

// ---- malformed input -------------------------------------------------------------------------

#[test]
fn missing_fine_level_names_the_entry() {
    let mut fix = Fixture::new("nofine");
    fix.ann("train", &ego(A)).as_object_mut().expect("entry").remove("Fine-level");
    fix.write(false);
    check(
        &fix.error(),
        "annotations/train.json",
        &format!("annotations.{}.Fine-level", ego(A)),
        "missing field `Fine-level`",
    );
}

#[test]
fn step_timestamp_of_three_numbers() {
    let mut fix = Fixture::new("ts3");
    fix.ann("train", &ego(A))["Fine-level"][0]["Step timestamp"] = json!([0.5, 5.0, 6.0]);
    fix.write(false);
    let e = fix.error();
    check(
        &e,
        "annotations/train.json",
        &format!("annotations.{}.Fine-level[0].Step timestamp", ego(A)),
        "invalid",
    );
}

#[test]
fn step_starting_after_its_end() {
    let mut fix = Fixture::new("reversed");
    fix.ann("val", &exo(C))["Fine-level"][1]["Step timestamp"] = json!([4.0, 2.5]);
    fix.write(false);
    check(
        &fix.error(),
        "annotations/val.json",
        &format!("annotations.{}.Fine-level[1].Step timestamp", exo(C)),
        "starts at 4 s, after its end at 2.5 s",
    );
}

#[test]
fn step_ending_after_the_video() {
    let mut fix = Fixture::new("late");
    fix.ann("train", &ego(A))["Fine-level"][1]["Step timestamp"] = json!([5.0, 12.5]);
    fix.write(false);
    check(
        &fix.error(),
        "annotations/train.json",
        &format!("annotations.{}.Fine-level[1].Step timestamp", ego(A)),
        "after the video's Duration 11.5 s",
    );
}

#[test]
fn steps_out_of_order_or_repeated() {
    let mut fix = Fixture::new("order");
    fix.ann("train", &ego(A))["Fine-level"][1]["Step order"] = json!(1);
    fix.write(false);
    check(
        &fix.error(),
        "annotations/train.json",
        &format!("annotations.{}.Fine-level[1].Step order", ego(A)),
        "repeats the order 1 of Fine-level[0]",
    );
    fix.ann("train", &ego(A))["Fine-level"][1]["Step order"] = json!(0);
    fix.write(false);
    check(
        &fix.error(),
        "annotations/train.json",
        &format!("annotations.{}.Fine-level[0].Step timestamp", ego(A)),
        "not in time order",
    );
}

#[test]
fn unknown_step_label_prefix() {
    let mut fix = Fixture::new("prefix");
    fix.ann("test", &ego(D))["Fine-level"][0]["Step discription"] = json!("X: switch on the lamp");
    fix.write(false);
    check(
        &fix.error(),
        "annotations/test.json",
        &format!("annotations.{}.Fine-level[0].Step discription", ego(D)),
        "`X:`",
    );
}

#[test]
fn match_video_pointing_to_a_missing_key() {
    let mut fix = Fixture::new("nomatch");
    fix.ann("train", &ego(A))["Match video"] = json!("JS3-R3-20240827_TRUE_000000000000_exo");
    fix.write(false);
    check(
        &fix.error(),
        "annotations/train.json",
        &format!("annotations.{}.Match video", ego(A)),
        "`JS3-R3-20240827_TRUE_000000000000_exo` is not a video of any annotation file",
    );
}

#[test]
fn match_video_that_does_not_point_back() {
    let mut fix = Fixture::new("oneway");
    fix.ann("val", &exo(C))["Match video"] = json!(ego(D));
    fix.write(false);
    check(
        &fix.error(),
        "annotations/val.json",
        &format!("annotations.{}.Match video", ego(C)),
        &format!("`{}` is matched to `{}`, not back to this video", exo(C), ego(D)),
    );
}

#[test]
fn duration_of_the_wrong_type() {
    let mut fix = Fixture::new("duration");
    fix.ann("train", &exo(A))["Duration"] = json!("14.2");
    fix.write(false);
    check(
        &fix.error(),
        "annotations/train.json",
        &format!("annotations.{}.Duration", exo(A)),
        "invalid type: string",
    );
    fix.ann("train", &exo(A))["Duration"] = json!(0.0);
    fix.write(false);
    check(&fix.error(), "annotations/train.json", &format!("annotations.{}.Duration", exo(A)), "positive");
}

#[test]
fn split_disagreeing_with_its_file() {
    let mut fix = Fixture::new("split");
    fix.ann("val", &ego(C))["Split"] = json!("train");
    fix.write(false);
    check(
        &fix.error(),
        "annotations/val.json",
        &format!("annotations.{}.Split", ego(C)),
        "is `train`, but the entry is in val.json",
    );
}

#[test]
fn unknown_view() {
    let mut fix = Fixture::new("view");
    fix.ann("test", &exo(D))["View"] = json!("Top");
    fix.write(false);
    check(
        &fix.error(),
        "annotations/test.json",
        &format!("annotations.{}.View", exo(D)),
        "expected `Ego` or `Exo`",
    );
}

#[test]
fn pose_file_with_20_joints() {
    let mut fix = Fixture::new("joints20");
    fix.pose(A)["frames"][0]["hands"][0]["joints_mm"].as_array_mut().expect("joints").pop();
    fix.write(false);
    let e = fix.error();
    check(
        &e,
        &format!("poses/{}.json", ego(A)),
        "frames[0].hands[0].joints_mm",
        "has 20 joints, expected 21",
    );
    assert_eq!(e.frame, Some(0));
}

#[test]
fn bare_nan_coordinate() {
    let mut fix = Fixture::new("nan");
    fix.pose(D)["frames"][2]["hands"][0]["joints_mm"][4][1] = json!(-12345.5);
    fix.write(false);
    let path = fix.pose_path(D);
    let text = std::fs::read_to_string(&path).expect("pose file");
    assert_eq!(text.matches("-12345.5").count(), 1);
    std::fs::write(&path, text.replace("-12345.5", "NaN")).expect("rewrite");
    let e = fix.error();
    check(&e, &format!("poses/{}.json", ego(D)), "frames[2].hands[0].joints_mm[4][1]", "NaN");
    assert_eq!(e.frame, Some(2));
}

#[test]
fn score_out_of_range() {
    let mut fix = Fixture::new("score");
    fix.pose(C)["frames"][1]["hands"][1]["score"] = json!(1.2);
    fix.write(false);
    let e = fix.error();
    check(
        &e,
        &format!("poses/{}.json", ego(C)),
        "frames[1].hands[1].score",
        "is 1.2, expected a confidence in [0, 1]",
    );
    assert_eq!(e.frame, Some(1));
}

#[test]
fn unknown_side() {
    let mut fix = Fixture::new("side");
    fix.pose(A)["frames"][3]["hands"][1]["side"] = json!("middle");
    fix.write(false);
    check(
        &fix.error(),
        &format!("poses/{}.json", ego(A)),
        "frames[3].hands[1].side",
        "is `middle`, expected `right` or `left`",
    );
    fix.pose(A)["frames"][3]["hands"][1]["side"] = json!("right");
    fix.write(false);
    check(&fix.error(), &format!("poses/{}.json", ego(A)), "frames[3].hands[1].side", "a second right hand");
}

#[test]
fn frame_index_beyond_the_video() {
    let mut fix = Fixture::new("beyond");
    let frames = fix.pose(D)["frames"].as_array_mut().expect("frames");
    let at = frames.len();
    frames.push(json!({"frame": 75, "hands": []}));
    fix.write(false);
    let e = fix.error();
    check(
        &e,
        &format!("poses/{}.json", ego(D)),
        &format!("frames[{at}].frame"),
        "frame 75 is beyond the video's 75 frames",
    );
    assert_eq!(e.frame, Some(75));
}

#[test]
fn pose_file_header_checks() {
    let mut fix = Fixture::new("header");
    fix.pose(D)["intrinsics"]["fx"] = json!(0.0);
    fix.write(false);
    check(&fix.error(), &format!("poses/{}.json", ego(D)), "intrinsics.fx", "must be a positive number");
    fix.pose(D)["intrinsics"]["fx"] = json!(30.0);
    fix.pose(D)["num_frames"] = json!(30);
    fix.write(false);
    check(
        &fix.error(),
        &format!("poses/{}.json", ego(D)),
        "num_frames",
        "the annotation's Duration is 2.5 s",
    );
    fix.pose(D)["num_frames"] = json!(75);
    fix.pose(D)["video"] = json!(ego(C));
    fix.write(false);
    check(&fix.error(), &format!("poses/{}.json", ego(D)), "video", "the file is named for");
}

#[test]
fn fps_that_does_not_divide_the_source_rate() {
    let fix = Fixture::new("fps");
    fix.write(false);
    let opts = Options { fps: 20.0, ..fix.video_opts() };
    let e = egome::read(&fix.src(), &opts).expect_err("30 fps is not a multiple of 20");
    check(&e, &format!("poses/{}.json", ego(A)), "fps", "must divide the source rate 30");
}

#[test]
fn missing_extracted_frame_names_the_episode_and_frame() {
    let fix = Fixture::new("noframe");
    fix.write(true);
    std::fs::remove_file(fix.frame_path("ego", &ego(A), 17)).expect("remove");
    let e = egome::read(&fix.src(), &fix.opts()).expect_err("a frame is missing");
    check(&e, &format!("ego_frames/{}", ego(A)), "ego.frames", "the video's frame 17");
    assert_eq!((e.episode.as_deref(), e.frame), (Some(format!("{}_step01", ego(A)).as_str()), Some(1)));
}

#[test]
fn ego_frame_of_the_wrong_size_is_refused_by_the_writer() {
    let fix = Fixture::new("size");
    fix.write(true);
    let bad = fix.frame_path("ego", &ego(A), 17);
    write_png(&bad, &frame_image(17, 1, W + 2)).expect("frame");
    let p = egome::read(&fix.src(), &fix.opts()).expect("read");
    let e = write(&fix.root.join("bench"), p).expect_err("wrong size");
    assert_eq!(e.file, bad, "{e}");
    assert_eq!((e.episode.as_deref(), e.frame), (Some(format!("{}_step01", ego(A)).as_str()), Some(1)));
    assert_eq!(e.field.as_deref(), Some("ego.frames"));
    assert!(e.message.contains("34×24") && e.message.contains("32×24"), "{e}");
}

#[test]
fn without_extracted_frames_the_videos_are_the_sources() {
    let fix = Fixture::new("videos");
    fix.write(false);
    let p = egome::read(&fix.src(), &fix.video_opts()).expect("read");
    let d = &p.drafts[0];
    let videos = fix.src().join("videos");
    assert_eq!(d.ego_frames[1], FrameSrc::Video { path: videos.join(format!("{}.mp4", ego(A))), index: 17 });
    let x = &d.exo[0];
    assert_eq!(x.frames[0], FrameSrc::Video { path: videos.join(format!("{}.mp4", exo(A))), index: 24 });
    assert_eq!((x.frames.len(), x.size), (80, (W, H)));
    let opts = Options { exo_size: None, ..fix.video_opts() };
    let p = egome::read(&fix.src(), &opts).expect("decoded frames state no size");
    assert_eq!(p.drafts[0].exo[0].size, (0, 0), "the writer takes the first decoded frame's size");
}
