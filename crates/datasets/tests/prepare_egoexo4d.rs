//! The Ego-Exo4D reader on fixtures in the real schemas: the committed example of
//! the example records of docs/datasets.md (manual labels, and the processed GT of the same frames), and generated takes
//! with dense automatic labels, train and val, written by the tests. Checks the episodes the
//! benchmark reader accepts, the world→camera poses in mm and the joint permutation computed by
//! hand, the window and drop rules, the seeded exo view and val/test half, a no-op rerun, and one
//! precise error per kind of malformed input.

use datasets::image::{RgbImage, encode_png};
use datasets::prepare::egoexo4d::{Annotations, Options, read};
use datasets::prepare::frames::FrameSrc;
use datasets::prepare::{Prepared, Shard, WriteOptions, Written, seeded_half, write_benchmark};
use datasets::{Alignment, Benchmark, DatasetError};
use serde_json::{Value, json};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

mod support;
use support::copy_dir;

/// A scratch directory, removed when the test is done with it.
struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = PathBuf;
    fn deref(&self) -> &PathBuf {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn tmp(name: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("exo2egopose-egoexo4d-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    Scratch(d)
}

fn write(out: &Path, p: Prepared) -> datasets::Result<Written> {
    let opts = WriteOptions { shard: Shard::ALL, workers: 2, progress: &|_, _| {} };
    write_benchmark(out, &p.benchmark, p.fps, p.drafts, p.report, p.source, &opts)
}

fn put_json(path: &Path, v: &Value) {
    std::fs::create_dir_all(path.parent().expect("parent")).expect("dirs");
    std::fs::write(path, serde_json::to_vec_pretty(v).expect("json")).expect("write");
}

fn fill_frames(dir: &Path, frames: impl Iterator<Item = usize>, w: u32, h: u32, rgb: [u8; 3]) {
    std::fs::create_dir_all(dir).expect("frame dir");
    let png = encode_png(&RgbImage::filled(w, h, rgb));
    for f in frames {
        std::fs::write(dir.join(format!("{f:06}.png")), &png).expect("frame");
    }
}

fn close(a: [f32; 3], b: [f64; 3], tol: f64) -> bool {
    (0..3).all(|i| (a[i] as f64 - b[i]).abs() < tol)
}

fn near(a: [f64; 3], b: [f64; 3]) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() < 1e-9)
}

// ---------------------------------------------------------------------------------------------
// The committed example records of docs/datasets.md.

const EX_UID: &str = "0df55687-74be-4dbf-aebe-fe0951b17ecf";
const EX_TAKE: &str = "upenn_0710_Guitar_1_6";

fn example_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/egoexo4d")
}

/// Frames for the example's take: ego 512×512, exo `cam01` 64×48, take frames 3460–3480.
fn example_frames(name: &str) -> (Scratch, PathBuf, PathBuf) {
    let d = tmp(name);
    let ego = d.join("ego");
    let exo = d.join("exo");
    fill_frames(&ego.join(EX_TAKE), 3460..3481, 512, 512, [40, 60, 80]);
    fill_frames(&exo.join(EX_TAKE).join("cam01"), 3460..3481, 64, 48, [90, 30, 10]);
    (d, ego, exo)
}

fn example_options(ego: &Path, exo: &Path) -> Options {
    Options {
        annotations: Annotations::Manual,
        before_s: 0.0,
        after_s: 0.1,
        ego_frames: Some(ego.to_path_buf()),
        exo_frames: Some(exo.to_path_buf()),
        ..Options::default()
    }
}

#[test]
fn section_7_3_example_with_manual_labels() {
    let (d, ego, exo) = example_frames("example");
    let p = read(&example_root(), &example_options(&ego, &exo)).expect("reads");
    assert_eq!(p.benchmark, "egoexo4d");
    assert_eq!(p.fps, 10.0, "manual labels are on every 3rd 30 fps frame");
    // 115.6 s → frames 3468..=3471, both labelled; 115.7 s → 3471..=3474, and 3474 has no label.
    assert_eq!(p.drafts.len(), 1, "{:?}", p.report);
    assert_eq!(p.report.dropped.get("window has a frame without a valid hand annotation"), Some(&1));
    assert_eq!(p.report.splits["train"].expected, 2);
    let dr = &p.drafts[0];
    assert_eq!(dr.id, format!("{EX_TAKE}-0-0"));
    assert_eq!(dr.split, "train");
    assert_eq!(dr.num_frames(), 2);
    assert_eq!(
        (dr.intrinsics.fx, dr.intrinsics.fy, dr.intrinsics.cx, dr.intrinsics.cy),
        (150.0, 150.0, 255.5, 255.5)
    );
    assert_eq!((dr.intrinsics.width, dr.intrinsics.height), (512, 512));
    // right_wrist (1.2, −0.4, 0.95) m through [I | (−1.25, 0.35, −0.6)] → (−50, −50, 350) mm.
    assert!(close(dr.poses[0][20], [-50.0, -50.0, 350.0], 1e-3), "{:?}", dr.poses[0][20]);
    // Frame 3471: right_wrist (1.203, −0.4, 0.95), t = (−1.25, 0.35, −0.597) → (−47, −50, 353).
    assert!(close(dr.poses[1][20], [-47.0, -50.0, 353.0], 1e-3), "{:?}", dr.poses[1][20]);
    // right_thumb_4 (1.252, −0.34, 0.962) → protocol index 0: (2, 10, 362) mm.
    assert!(close(dr.poses[0][0], [2.0, 10.0, 362.0], 1e-3), "{:?}", dr.poses[0][0]);
    // right_index_1 (1.225, −0.315, 0.95) → index 7: (−25, 35, 350) mm.
    assert!(close(dr.poses[0][7], [-25.0, 35.0, 350.0], 1e-3), "{:?}", dr.poses[0][7]);
    // right_pinky_4 is absent in 3471 → index 16 invalid there; the left hand is absent.
    assert!(dr.valid[0][16] && !dr.valid[1][16]);
    assert_eq!(dr.valid[0][..21].iter().filter(|v| **v).count(), 21);
    assert!(dr.valid.iter().all(|v| v[21..].iter().all(|x| !x)));
    assert!(near(dr.extrinsics[0].t, [-1250.0, 350.0, -600.0]), "{:?}", dr.extrinsics[0]);
    assert!(near(dr.extrinsics[1].t, [-1250.0, 350.0, -597.0]), "{:?}", dr.extrinsics[1]);
    assert_eq!(dr.extrinsics[0].r, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
    assert_eq!(dr.ego_frames[1], FrameSrc::File(ego.join(EX_TAKE).join("003471.png")));
    assert_eq!(dr.instructions.len(), 1);
    assert_eq!(dr.instructions[0].text, "C picks a guitar pick with his right hand.");
    assert_eq!((dr.instructions[0].start, dr.instructions[0].end), (0, 1));
    let x = &dr.exo[0];
    assert_eq!((x.name.as_str(), x.size, x.alignment), ("cam01", (64, 48), Alignment::Identity));
    assert!(x.intrinsics.is_none() && x.extrinsic.is_none());

    let out = d.join("bench");
    let w = write(&out, p).expect("writes");
    assert_eq!(w.written, 1);
    let b = Benchmark::open(&out).expect("opens");
    assert_eq!(b.manifest.fps, 10.0);
    let eps = b.load_split("train").expect("loads");
    assert_eq!(eps.len(), 1);
    assert!(close(eps[0].poses[0][20], [-50.0, -50.0, 350.0], 1e-3));
    assert_eq!(eps[0].meta.exo[0].name, "cam01");
}

#[test]
fn section_7_3_processed_gt_matches_the_raw_labels() {
    let (_d, ego, exo) = example_frames("processed");
    let raw = read(&example_root(), &example_options(&ego, &exo)).expect("raw");
    let opts = Options { processed: Some(example_root().join("processed")), ..example_options(&ego, &exo) };
    let pro = read(&example_root(), &opts).expect("processed");
    assert_eq!(pro.drafts.len(), 1);
    let (a, b) = (&raw.drafts[0], &pro.drafts[0]);
    assert_eq!(a.valid, b.valid, "the NaN pinky tip of 3471 and the empty left hand are invalid");
    for t in 0..2 {
        for j in 0..42 {
            if a.valid[t][j] {
                let p = b.poses[t][j];
                assert!(close(a.poses[t][j], [p[0] as f64, p[1] as f64, p[2] as f64], 1e-3), "t{t} j{j}");
            }
        }
    }
    assert_eq!(a.extrinsics, b.extrinsics);
}

#[test]
fn a_boxes_only_file_as_processed_gt_says_what_it_is_and_what_was_expected() {
    let (_d, ego, exo) = example_frames("processed-boxes");
    let dir = tempfile::tempdir().expect("tempdir");
    // The layout of the public test file: 2D boxes and metadata, no 3D.
    let boxes = r#"{"0df55687-74be-4dbf-aebe-fe0951b17ecf": {"3468": {
        "right_hand_bbox": [198.64, 214.07, 276.33, 327.79], "left_hand_bbox": [],
        "metadata": {"take_uid": "0df55687-74be-4dbf-aebe-fe0951b17ecf", "take_name": "x", "frame_number": 3468}}}}"#;
    std::fs::write(dir.path().join("ego_pose_gt_anno_train_public.json"), boxes).expect("write");
    std::fs::write(dir.path().join("ego_pose_gt_anno_val_public.json"), "{}").expect("write");
    let opts = Options { processed: Some(dir.path().to_path_buf()), ..example_options(&ego, &exo) };
    let msg = err_of(read(&example_root(), &opts)).to_string();
    for part in [
        "ego_pose_gt_anno_train_public.json",
        "0df55687-74be-4dbf-aebe-fe0951b17ecf.3468.right_hand_3d",
        "2D hand boxes only",
        "ego_pose_gt_anno_test_public.json",
        "{right,left}_hand_3d",
    ] {
        assert!(msg.contains(part), "`{part}` missing from: {msg}");
    }
    // A file of neither kind.
    std::fs::write(
        dir.path().join("ego_pose_gt_anno_train_public.json"),
        r#"{"0df55687-74be-4dbf-aebe-fe0951b17ecf": {"3468": {"annotation3D": {}}}}"#,
    )
    .expect("write");
    let msg = err_of(read(&example_root(), &opts)).to_string();
    assert!(msg.contains("not a processed Ego-Exo4D hand file") && msg.contains("right_hand_3d"), "{msg}");
}

// ---------------------------------------------------------------------------------------------
// Generated takes with dense automatic labels.

struct TakeSpec {
    uid: &'static str,
    name: &'static str,
    split: &'static str,
    frames: usize,
    /// Annotations (rejected, [timestamps]).
    descriptions: Vec<(bool, Vec<f64>)>,
}

const T1: &str = "11111111-0000-4000-8000-000000000001";
const T2: &str = "11111111-0000-4000-8000-000000000002";
const T3: &str = "11111111-0000-4000-8000-000000000003";
const T4: &str = "11111111-0000-4000-8000-000000000004";
const T5: &str = "11111111-0000-4000-8000-000000000005";
const N1: &str = "georgiatech_cooking_01_2";
const N2: &str = "iiith_cooking_02_1";
const N3: &str = "sfu_basketball_03_1";
const N4: &str = "upenn_dance_04_1";
const N5: &str = "cmu_bike_05_1";
const EXO_CAMS: [&str; 4] = ["cam01", "cam02", "cam03", "cam04"];
const FINGERS: [&str; 5] = ["thumb", "index", "middle", "ring", "pinky"];
/// T2's frame whose right wrist is missing (and whose left hand is absent).
const T2_BAD_FRAME: usize = 40;
/// T2's frame without an extrinsic.
const T2_NO_POSE: usize = 70;

fn specs() -> Vec<TakeSpec> {
    vec![
        // Kept: 1.0 s → 15..=60 and 1.5 s → 30..=75. Dropped: 0.2 s starts before frame 0, 2.5 s
        // ends after the 3 s take; the rejected annotation.
        TakeSpec {
            uid: T1,
            name: N1,
            split: "train",
            frames: 90,
            descriptions: vec![(false, vec![1.0, 1.5, 0.2, 2.5]), (true, vec![1.2])],
        },
        // 1.2 s → 21..=66 has frame 40 without a valid hand; 2.2 s → 51..=96 has frame 70 without a
        // camera pose; 2.9 s → 72..=117 is kept.
        TakeSpec {
            uid: T2,
            name: N2,
            split: "train",
            frames: 120,
            descriptions: vec![(false, vec![1.2, 2.2, 2.9])],
        },
        TakeSpec {
            uid: T3,
            name: N3,
            split: "val",
            frames: 120,
            descriptions: vec![(false, vec![1.0, 1.5, 2.0, 2.5])],
        },
        // No hand annotation file.
        TakeSpec { uid: T4, name: N4, split: "train", frames: 90, descriptions: vec![(false, vec![1.0])] },
        // Not in the ego-pose benchmark.
        TakeSpec { uid: T5, name: N5, split: "train", frames: 90, descriptions: vec![(false, vec![1.0])] },
    ]
}

/// World position (m) of a joint at take frame `f`; `finger` is `None` for the wrist.
fn world(side: &str, finger: Option<(usize, usize)>, f: usize) -> [f64; 3] {
    let x0 = if side == "right" { 1.2 } else { 0.9 };
    let w = [x0 + 0.002 * f as f64, -0.4, 0.95];
    match finger {
        None => w,
        Some((fi, k)) => [w[0] + 0.015 * fi as f64, w[1] + 0.02 * k as f64, w[2] + 0.001 * (fi * k) as f64],
    }
}

/// The Aria extrinsic (world→camera, m) at take frame `f`: a rotation about z by 0.01·f rad.
fn extrinsic(f: usize) -> [[f64; 4]; 3] {
    let (s, c) = (0.01 * f as f64).sin_cos();
    [[c, -s, 0.0, -1.25], [s, c, 0.0, 0.35], [0.0, 0.0, 1.0, -0.6 + 0.001 * f as f64]]
}

/// The camera position (mm) of a world point (m) at frame `f`, by hand.
fn expected_cam(p: [f64; 3], f: usize) -> [f64; 3] {
    let e = extrinsic(f);
    std::array::from_fn(|i| 1000.0 * (e[i][0] * p[0] + e[i][1] * p[1] + e[i][2] * p[2] + e[i][3]))
}

/// A raw joint key with its side and (finger, k), `None` for the wrist.
type JointKey = (String, &'static str, Option<(usize, usize)>);

fn joint_names() -> Vec<JointKey> {
    let mut out = Vec::new();
    for side in ["right", "left"] {
        out.push((format!("{side}_wrist"), side, None));
        for (fi, finger) in FINGERS.iter().enumerate() {
            for k in 1..=4 {
                out.push((format!("{side}_{finger}_{k}"), side, Some((fi, k))));
            }
        }
    }
    out
}

fn hand_file(s: &TakeSpec) -> Value {
    let mut frames = serde_json::Map::new();
    for f in 0..s.frames {
        let mut a3 = serde_json::Map::new();
        let mut a2 = serde_json::Map::new();
        for (name, side, finger) in joint_names() {
            if s.uid == T2 && f == T2_BAD_FRAME && (side == "left" || finger.is_none()) {
                continue;
            }
            // T3 frame 50: a left hand of 5 joints only, dropped by the 10-joint rule.
            if s.uid == T3 && f == 50 && side == "left" && finger.is_some_and(|(fi, _)| fi > 0) {
                continue;
            }
            let p = world(side, finger, f);
            let mut j = json!({"x": p[0], "y": p[1], "z": p[2]});
            if f % 2 == 0 {
                j["num_views_for_3d"] = json!(if f == 10 { 2 } else { 4 });
            }
            a3.insert(name.clone(), j);
            a2.insert(name, json!({"x": 250.0, "y": 260.0, "placement": "auto"}));
        }
        frames.insert(
            f.to_string(),
            json!([{
                "metadata": {"take_uid": s.uid, "take_name": s.name, "frame_number": f},
                "annotation2D": {"aria01": a2},
                "annotation3D": a3,
            }]),
        );
    }
    Value::Object(frames)
}

fn camera_file(s: &TakeSpec) -> Value {
    let mut ext = serde_json::Map::new();
    for f in 0..s.frames {
        if s.uid == T2 && f == T2_NO_POSE {
            continue;
        }
        ext.insert(f.to_string(), json!(extrinsic(f)));
    }
    json!({
        "metadata": {"take_uid": s.uid, "take_name": s.name},
        "aria01": {
            "camera_intrinsics": [[150.0, 0.0, 255.5], [0.0, 150.0, 255.5], [0.0, 0.0, 1.0]],
            "camera_extrinsics": ext,
        },
        // An exo entry of another shape: not read.
        "cam01": {"camera_intrinsics": [1, 2, 3], "camera_extrinsics": [[1.0, 0.0, 0.0, 0.0]]},
    })
}

/// All files of the generated dataset, editable before they are written.
struct Fixture {
    takes: Value,
    splits: Value,
    hands: BTreeMap<&'static str, Value>,
    cameras: BTreeMap<&'static str, Value>,
    atomic: BTreeMap<&'static str, Value>,
}

impl Fixture {
    fn new() -> Self {
        let specs = specs();
        let takes: Vec<Value> = specs
            .iter()
            .map(|s| {
                let mut cams = vec![json!({"cam_id": "aria01", "is_ego": true})];
                let mut videos = serde_json::Map::new();
                videos.insert(
                    "aria01".into(),
                    json!({"rgb": {"relative_path": "frame_aligned_videos/aria01_214-1.mp4"},
                           "slam-left": {"relative_path": "frame_aligned_videos/aria01_1201-1.mp4"}}),
                );
                for c in EXO_CAMS {
                    cams.push(json!({"cam_id": c, "is_ego": "False"}));
                    videos.insert(
                        c.into(),
                        json!({"0": {"relative_path": format!("frame_aligned_videos/{c}.mp4")}}),
                    );
                }
                json!({
                    "take_uid": s.uid, "take_name": s.name, "root_dir": format!("takes/{}", s.name),
                    "duration_sec": s.frames as f64 / 30.0,
                    "capture": {"cameras": cams},
                    "frame_aligned_videos": videos,
                })
            })
            .collect();
        let mut split_uids: BTreeMap<&str, Vec<&str>> =
            [("train", vec![]), ("val", vec![]), ("test", vec![])].into_iter().collect();
        let mut bench = serde_json::Map::new();
        for s in &specs {
            split_uids.get_mut(s.split).expect("split").push(s.uid);
            let b = if s.uid == T5 { json!(["keystep"]) } else { json!(["ego_pose", "keystep"]) };
            bench.insert(s.uid.into(), b);
        }
        let splits = json!({"split_to_take_uids": split_uids, "take_uid_to_benchmark": bench});
        let mut atomic: BTreeMap<&'static str, Value> =
            [("train", json!({"annotations": {}})), ("val", json!({"annotations": {}}))]
                .into_iter()
                .collect();
        let mut hands = BTreeMap::new();
        let mut cameras = BTreeMap::new();
        for s in &specs {
            let anns: Vec<Value> = s
                .descriptions
                .iter()
                .enumerate()
                .map(|(ai, (rejected, ts))| {
                    let ds: Vec<Value> = ts
                        .iter()
                        .enumerate()
                        .map(|(di, t)| {
                            // The real files mix booleans and strings in these flags.
                            let (visible, unsure) = if di % 2 == 0 {
                                (json!(true), json!(false))
                            } else {
                                (json!("1"), json!("0"))
                            };
                            json!({
                                "text": format!("C does step {di} of pass {ai} in {}.", s.name),
                                "timestamp": t,
                                "narration_subject": "C",
                                "ego_visible": visible,
                                "best_exo": {"raw_cam_id": "2", "cam_id": "cam02"},
                                "unsure": unsure,
                            })
                        })
                        .collect();
                    let reason = if *rejected { json!("poor quality") } else { Value::Null };
                    json!({
                        "annotation_uid": format!("{}-{ai}", s.uid),
                        "annotator_id": "1234567890123456",
                        "rejected": rejected,
                        "reject_reason": reason,
                        "descriptions": ds,
                    })
                })
                .collect();
            atomic.get_mut(s.split).expect("split")["annotations"][s.uid] = json!(anns);
            if s.uid != T4 {
                hands.insert(s.uid, hand_file(s));
            }
            cameras.insert(s.uid, camera_file(s));
        }
        Fixture { takes: json!(takes), splits, hands, cameras, atomic }
    }

    fn split_of(uid: &str) -> &'static str {
        specs().into_iter().find(|s| s.uid == uid).map(|s| s.split).expect("known take")
    }

    fn hand_path(root: &Path, uid: &str) -> PathBuf {
        root.join(format!("annotations/ego_pose/{}/hand/automatic/{uid}.json", Self::split_of(uid)))
    }

    fn camera_path(root: &Path, uid: &str) -> PathBuf {
        root.join(format!("annotations/ego_pose/{}/camera_pose/{uid}.json", Self::split_of(uid)))
    }

    fn atomic_path(root: &Path, split: &str) -> PathBuf {
        root.join(format!("annotations/atomic_descriptions_{split}.json"))
    }

    fn write(&self, root: &Path) {
        put_json(&root.join("takes.json"), &self.takes);
        put_json(&root.join("annotations/splits.json"), &self.splits);
        for (uid, v) in &self.hands {
            put_json(&Self::hand_path(root, uid), v);
        }
        for (uid, v) in &self.cameras {
            put_json(&Self::camera_path(root, uid), v);
        }
        for (split, v) in &self.atomic {
            put_json(&Self::atomic_path(root, split), v);
        }
    }
}

/// Writes the generated dataset under `<tmp>/src` with extracted frames (ego 512×512 PNGs in
/// `<tmp>/ego/<split>/<take>/` for the val take, `<tmp>/ego/<take>/` otherwise; exo 64×48 PNGs of
/// every camera), and returns (tmp, src, options reading those frames).
fn generated(name: &str, fixture: &Fixture, frames: bool) -> (Scratch, PathBuf, Options) {
    let d = tmp(name);
    let src = d.join("src");
    fixture.write(&src);
    let (ego, exo) = (d.join("ego"), d.join("exo"));
    std::fs::create_dir_all(&ego).expect("ego");
    std::fs::create_dir_all(&exo).expect("exo");
    if frames {
        for (i, s) in specs().iter().enumerate() {
            let shade = 40 * i as u8;
            let ego_dir = if s.split == "val" { ego.join("val").join(s.name) } else { ego.join(s.name) };
            fill_frames(&ego_dir, 0..s.frames, 512, 512, [shade, 100, 200]);
            for c in EXO_CAMS {
                fill_frames(&exo.join(s.name).join(c), 0..s.frames, 64, 48, [200, shade, 50]);
            }
        }
    }
    let opts = Options { ego_frames: Some(ego), exo_frames: Some(exo), ..Options::default() };
    (d, src, opts)
}

fn err_of(r: datasets::Result<Prepared>) -> DatasetError {
    match r {
        Ok(p) => panic!("expected an error, got {} episodes", p.drafts.len()),
        Err(e) => e,
    }
}

fn ends_with(e: &DatasetError, tail: &str) -> bool {
    e.file.to_string_lossy().replace('\\', "/").ends_with(tail)
}

#[test]
fn generated_takes_give_episodes_the_benchmark_reader_accepts() {
    let (d, src, opts) = generated("main", &Fixture::new(), true);
    let p = read(&src, &opts).expect("reads");
    assert_eq!(p.fps, 30.0);
    let ids: Vec<&str> = p.drafts.iter().map(|d| d.id.as_str()).collect();
    let want = [
        format!("{N1}-0-0"),
        format!("{N1}-0-1"),
        format!("{N2}-0-2"),
        format!("{N3}-0-0"),
        format!("{N3}-0-1"),
        format!("{N3}-0-2"),
        format!("{N3}-0-3"),
    ];
    assert_eq!(ids, want.iter().map(String::as_str).collect::<Vec<_>>(), "{:#?}", p.report);
    let dropped: BTreeMap<&str, usize> = p.report.dropped.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    let want_dropped: BTreeMap<&str, usize> = [
        ("rejected annotation", 1),
        ("window starts before the take's first frame", 1),
        ("window ends after the take's end (duration_sec)", 1),
        ("window has a frame without a valid hand annotation", 1),
        ("window has a frame without an ego camera pose (extrinsics)", 1),
        ("take has no hand annotation file", 1),
    ]
    .into_iter()
    .collect();
    assert_eq!(dropped, want_dropped);
    let expected: usize = p.report.splits.values().map(|c| c.expected).sum();
    assert_eq!(expected, 13, "every description of the ego-pose train/val takes is a candidate");
    assert_eq!(p.report.splits["train"].expected, 9);
    assert_eq!(
        p.report
            .counts
            .get("atomic descriptions of takes outside the ego-pose train/val splits (not candidates)"),
        Some(&1)
    );
    assert_eq!(p.report.counts.get("hands dropped: fewer than 10 valid joints"), Some(&1));
    assert_eq!(p.report.counts.get("hands dropped: wrist missing"), Some(&1));
    assert!(
        !p.report.counts.contains_key("hand joints dropped: num_views_for_3d < 3"),
        "automatic labels keep them"
    );

    // Episode N1-0-0: timestamp 1.0 s → take frames 15..=60.
    let e = &p.drafts[0];
    assert_eq!((e.split.as_str(), e.num_frames()), ("train", 46));
    for (t, f) in [(0usize, 15usize), (17, 32), (45, 60)] {
        assert!(close(e.poses[t][20], expected_cam(world("right", None, f), f), 1e-3), "t{t}");
        assert!(close(e.poses[t][41], expected_cam(world("left", None, f), f), 1e-3), "t{t}");
        // Raw key → protocol index: base + 4·finger + (4 − k).
        for (side, base) in [("right", 0), ("left", 21)] {
            for fi in 0..5 {
                for k in 1..=4 {
                    let j = base + 4 * fi + (4 - k);
                    assert!(
                        close(e.poses[t][j], expected_cam(world(side, Some((fi, k)), f), f), 1e-3),
                        "{side} {fi} {k}"
                    );
                }
            }
        }
        assert!(near(e.extrinsics[t].t, [-1250.0, 350.0, 1000.0 * (-0.6 + 0.001 * f as f64)]));
    }
    assert!(
        close(e.poses[0][0], expected_cam(world("right", Some((0, 4)), 15), 15), 1e-3),
        "right_thumb_4 → 0"
    );
    assert!(
        close(e.poses[0][7], expected_cam(world("right", Some((1, 1)), 15), 15), 1e-3),
        "right_index_1 → 7"
    );
    assert!(e.valid.iter().all(|v| v.iter().all(|x| *x)));
    assert_eq!(e.ego_frames[0], FrameSrc::File(d.join("ego").join(N1).join("000015.png")));
    assert_eq!(e.instructions[0].text, format!("C does step 0 of pass 0 in {N1}."));
    assert_eq!((e.instructions[0].start, e.instructions[0].end), (0, 45));
    // The val take's frames are found under `<dir>/val/<take>/`; frame 50's 5-joint left hand is
    // invalid while its right hand stays.
    let v = p.drafts.iter().find(|d| d.id == format!("{N3}-0-1")).expect("N3-0-1");
    assert_eq!(v.ego_frames[0], FrameSrc::File(d.join("ego/val").join(N3).join("000030.png")));
    assert!(v.valid[20].iter().take(21).all(|x| *x) && v.valid[20][21..].iter().all(|x| !x));
    assert!(v.valid[19].iter().all(|x| *x));

    let out = d.join("bench");
    let w = write(&out, p).expect("writes");
    assert_eq!(w.written, 7);
    let b = Benchmark::open(&out).expect("opens");
    assert_eq!(b.manifest.benchmark, "egoexo4d");
    assert_eq!(b.split("train").len(), 3);
    assert_eq!(b.split("val").len() + b.split("test").len(), 4);
    let mut n = 0;
    for split in ["train", "val", "test"] {
        for ep in b.load_split(split).expect("loads") {
            n += 1;
            assert_eq!(ep.meta.exo.len(), 1);
            assert!(EXO_CAMS.contains(&ep.meta.exo[0].name.as_str()));
            assert_eq!(ep.meta.exo[0].num_frames, ep.num_frames());
            assert_eq!(ep.meta.ego.intrinsics.width, 512);
            assert_eq!(ep.meta.instructions.len(), 1);
        }
    }
    assert_eq!(n, 7);
    let ep = b.load_episode(&format!("{N2}-0-2")).expect("N2-0-2");
    assert!(close(ep.poses[0][20], expected_cam(world("right", None, 72), 72), 1e-2));
}

#[test]
fn a_rerun_writes_nothing() {
    let (d, src, opts) = generated("rerun", &Fixture::new(), true);
    let out = d.join("bench");
    let first = write(&out, read(&src, &opts).expect("reads")).expect("writes");
    assert_eq!((first.written, first.manifest_written), (7, true));
    let manifest = std::fs::read(out.join("manifest.json")).expect("manifest");
    let again = write(&out, read(&src, &opts).expect("reads again")).expect("rewrites");
    assert_eq!((again.written, again.unchanged, again.manifest_written), (0, 7, false));
    assert_eq!(again.report, first.report);
    assert_eq!(std::fs::read(out.join("manifest.json")).expect("manifest"), manifest);
}

#[test]
fn the_exo_view_is_seeded_per_take_or_named() {
    let (_d, src, opts) = generated("exo", &Fixture::new(), true);
    let views = |seed: u64| -> BTreeMap<String, String> {
        let p = read(&src, &Options { seed, ..opts.clone() }).expect("reads");
        let mut per_take: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for d in &p.drafts {
            let take = d.id.rsplitn(3, '-').nth(2).expect("take name").to_string();
            per_take.entry(take).or_default().insert(d.exo[0].name.clone());
        }
        per_take
            .into_iter()
            .map(|(t, v)| {
                assert_eq!(v.len(), 1, "one exo view per take");
                (t, v.into_iter().next().expect("one"))
            })
            .collect()
    };
    let a = views(7);
    assert_eq!(a, views(7), "the same seed picks the same views");
    let mut seen = BTreeSet::new();
    for seed in 0..12 {
        seen.extend(views(seed).into_values());
    }
    assert!(seen.len() >= 3, "the seed changes the choice: {seen:?}");
    assert!(seen.iter().all(|c| EXO_CAMS.contains(&c.as_str())));
    let named = read(&src, &Options { exo_view: Some("cam03".into()), ..opts.clone() }).expect("named view");
    assert!(named.drafts.iter().all(|d| d.exo[0].name == "cam03" && d.exo[0].size == (64, 48)));
}

#[test]
fn test_is_a_seeded_half_of_the_val_takes_and_a_take_stays_whole() {
    let (_d, src, opts) = generated("half", &Fixture::new(), true);
    let val_ids: BTreeSet<String> = (0..4).map(|i| format!("{N3}-0-{i}")).collect();
    for seed in [0u64, 1, 2] {
        let p = read(&src, &Options { seed, ..opts.clone() }).expect("reads");
        // The fixture's one val take: `seeded_half` gives the second half, here the whole take,
        // to test, whatever the seed; none of its episodes stays in val.
        let (val, test) = seeded_half(&[T3.to_string()], seed);
        assert!(val.is_empty() && test == [T3.to_string()]);
        let got = |s: &str| -> BTreeSet<String> {
            p.drafts.iter().filter(|d| d.split == s).map(|d| d.id.clone()).collect()
        };
        assert_eq!(got("test"), val_ids, "every episode of the take in one split");
        assert!(got("val").is_empty());
        // `expected` counts the test candidates under val, their source.
        assert_eq!(p.report.splits["val"].expected, 4, "{:?}", p.report.splits);
        assert!(p.report.splits.get("test").is_none_or(|c| c.expected == 0), "{:?}", p.report.splits);
        assert_eq!(p.report.counts.get("takes with descriptions, test"), Some(&1), "{:?}", p.report.counts);
        assert_eq!(p.report.counts.get("takes with descriptions, val"), None, "{:?}", p.report.counts);
    }
}

#[test]
fn two_val_takes_go_one_to_val_and_one_to_test_whole() {
    let (d, src, opts) = generated("two-val", &Fixture::new(), true);
    // Move train take T2 to val in every file: the split lists, its label and camera files, its
    // descriptions and its ego frames.
    let splits = src.join("annotations/splits.json");
    let mut v: Value = serde_json::from_slice(&std::fs::read(&splits).expect("read")).expect("json");
    v["split_to_take_uids"]["train"].as_array_mut().expect("train").retain(|u| u != T2);
    v["split_to_take_uids"]["val"].as_array_mut().expect("val").push(json!(T2));
    put_json(&splits, &v);
    for what in ["hand/automatic", "camera_pose"] {
        let to = src.join(format!("annotations/ego_pose/val/{what}/{T2}.json"));
        std::fs::create_dir_all(to.parent().expect("parent")).expect("dirs");
        std::fs::rename(src.join(format!("annotations/ego_pose/train/{what}/{T2}.json")), &to).expect("move");
    }
    let (train_atomic, val_atomic) = (Fixture::atomic_path(&src, "train"), Fixture::atomic_path(&src, "val"));
    let mut t: Value = serde_json::from_slice(&std::fs::read(&train_atomic).expect("read")).expect("json");
    let mut va: Value = serde_json::from_slice(&std::fs::read(&val_atomic).expect("read")).expect("json");
    let moved = t["annotations"].as_object_mut().expect("object").remove(T2).expect("T2 described");
    va["annotations"][T2] = moved;
    put_json(&train_atomic, &t);
    put_json(&val_atomic, &va);
    std::fs::rename(d.join("ego").join(N2), d.join("ego/val").join(N2)).expect("move frames");
    for seed in [0u64, 1, 2, 3] {
        let p = read(&src, &Options { seed, ..opts.clone() }).expect("reads");
        let splits_of = |name: &str| -> BTreeSet<String> {
            p.drafts
                .iter()
                .filter(|d| d.id.starts_with(&format!("{name}-")))
                .map(|d| d.split.clone())
                .collect()
        };
        let (a, b) = (splits_of(N2), splits_of(N3));
        assert_eq!(a.len(), 1, "seed {seed}: every episode of {N2} in one split: {a:?}");
        assert_eq!(b.len(), 1, "seed {seed}: every episode of {N3} in one split: {b:?}");
        let both: BTreeSet<String> = a.union(&b).cloned().collect();
        assert_eq!(both, ["test".to_string(), "val".to_string()].into(), "seed {seed}");
        for s in ["val", "test"] {
            assert_eq!(
                p.report.counts.get(&format!("takes with descriptions, {s}")),
                Some(&1),
                "seed {seed}: {:?}",
                p.report.counts
            );
        }
    }
}

/// The generated takes with their labels as manual ones (every joint with `num_views_for_3d`),
/// after `edit`, written with frame-aligned video stand-ins; options for `--annotations manual`.
fn manual_fixture(name: &str, edit: impl FnOnce(&mut Fixture)) -> (Scratch, PathBuf, Options) {
    let mut fx = Fixture::new();
    for v in fx.hands.values_mut() {
        for (_, objs) in v.as_object_mut().expect("frames").iter_mut() {
            for (_, j) in objs[0]["annotation3D"].as_object_mut().expect("joints").iter_mut() {
                if j.get("num_views_for_3d").is_none() {
                    j["num_views_for_3d"] = json!(3);
                }
            }
        }
    }
    edit(&mut fx);
    let d = tmp(name);
    let src = d.join("src");
    fx.write(&src);
    for (uid, v) in &fx.hands {
        let auto = Fixture::hand_path(&src, uid);
        let manual = PathBuf::from(auto.to_string_lossy().replace("/automatic/", "/annotation/"));
        put_json(&manual, v);
        std::fs::remove_file(&auto).expect("remove automatic");
    }
    let opts = Options { annotations: Annotations::Manual, exo_size: Some((64, 48)), ..Options::default() };
    for take in [N1, N2, N3] {
        let dir = src.join("takes").join(take).join("frame_aligned_videos");
        std::fs::create_dir_all(&dir).expect("dir");
        for v in ["aria01_214-1.mp4", "cam01.mp4", "cam02.mp4", "cam03.mp4", "cam04.mp4"] {
            std::fs::write(dir.join(v), b"video").expect("video");
        }
    }
    (d, src, opts)
}

#[test]
fn manual_labels_keep_the_three_frame_grid_and_drop_joints_seen_in_few_views() {
    let (_d, src, opts) = manual_fixture("manual", |_| {});
    let p = read(&src, &opts).expect("reads");
    assert_eq!(p.fps, 10.0);
    // Frame 10 of each of the three takes has all 42 joints seen in 2 views only.
    assert_eq!(p.report.counts.get("hand joints dropped: num_views_for_3d < 3"), Some(&126));
    // T2's frames 40 (no valid hand) and 70 (no camera pose) are off the grid 0, 3, 6, …, so the
    // windows over them are kept.
    let kept: BTreeSet<&str> = p.drafts.iter().map(|d| d.id.as_str()).collect();
    for i in 0..3 {
        assert!(kept.contains(format!("{N2}-0-{i}").as_str()), "{kept:?}");
    }
    let e = p.drafts.iter().find(|d| d.id == format!("{N1}-0-1")).expect("1.5 s → 30..=75");
    assert_eq!(e.num_frames(), 16);
    // Frames come from the frame-aligned videos at the take's frame numbers.
    let video = src.join("takes").join(N1).join("frame_aligned_videos/aria01_214-1.mp4");
    assert_eq!(e.ego_frames[0], FrameSrc::Video { path: video.clone(), index: 30 });
    assert_eq!(e.ego_frames[15], FrameSrc::Video { path: video, index: 75 });
    assert!(matches!(&e.exo[0].frames[1], FrameSrc::Video { index: 33, .. }));
    assert!(close(e.poses[1][20], expected_cam(world("right", None, 33), 33), 1e-3));
    assert_eq!(p.drafts.len(), 9, "{kept:?}");
}

#[test]
fn a_take_whose_label_phase_changes_keeps_every_fully_labelled_window() {
    // T3 (val; windows 15..=60, 30..=75, 45..=90, 60..=105) labelled every third frame on phase 0
    // up to frame 61 and on phase 2 from frame 62, plus a stray frame 81 on phase 0: the majority
    // phase is 0 (22 frames against 20).
    // The other takes labelled on phase 0 only, as real manual labels are.
    let (_d, src, opts) = manual_fixture("phase", |fx| {
        for t in [T1, T2] {
            let frames = fx.hands.get_mut(t).expect("take").as_object_mut().expect("frames");
            frames.retain(|k, _| k.parse::<usize>().expect("frame key") % 3 == 0);
        }
        let frames = fx.hands.get_mut(T3).expect("T3").as_object_mut().expect("frames");
        frames.retain(|k, _| {
            let f: usize = k.parse().expect("frame key");
            if f <= 61 { f.is_multiple_of(3) } else { f % 3 == 2 || f == 81 }
        });
    });
    let p = read(&src, &opts).expect("reads");
    let get = |i: usize| p.drafts.iter().find(|d| d.id == format!("{N3}-0-{i}"));
    // 15..=60 on phase 0, and 60..=105 on phase 2 (the old rule, the take's majority phase
    // alone, dropped it).
    let first = get(0).expect("the phase-0 window");
    assert_eq!(first.num_frames(), 16);
    assert!(matches!(&first.ego_frames[0], FrameSrc::Video { index: 15, .. }));
    let last = get(3).expect("the phase-2 window");
    assert_eq!(last.num_frames(), 15, "62, 65, …, 104");
    assert!(matches!(&last.ego_frames[0], FrameSrc::Video { index: 62, .. }));
    assert!(close(last.poses[0][20], expected_cam(world("right", None, 62), 62), 1e-3));
    // The windows across the change have no fully labelled phase.
    assert!(get(1).is_none() && get(2).is_none());
    assert!(
        p.report.dropped["window has a frame without a valid hand annotation"] >= 2,
        "{:?}",
        p.report.dropped
    );
    // Frame 60 (phase 0) lies in the phase-2 window but the phase-0 window uses it; the stray
    // frame 81 is the one labelled frame of a kept window that no episode uses.
    assert_eq!(
        p.report
            .counts
            .get("labelled frames inside a kept episode's window but off its 3-frame phase (not used)"),
        Some(&1),
        "{:?}",
        p.report.counts
    );
}

// ---------------------------------------------------------------------------------------------
// Malformed input: each error names the file and the key path (or episode and frame).

#[test]
fn a_missing_key_names_its_path() {
    let mut fx = Fixture::new();
    fx.atomic.get_mut("train").expect("train")["annotations"][T1][0]["descriptions"][2]
        .as_object_mut()
        .expect("description")
        .remove("timestamp");
    let (_d, src, opts) = generated("missing-key", &fx, false);
    let e = err_of(read(&src, &opts));
    assert!(ends_with(&e, "annotations/atomic_descriptions_train.json"), "{e}");
    assert_eq!(
        e.field.as_deref(),
        Some(format!("annotations.{T1}[0].descriptions[2].timestamp").as_str()),
        "{e}"
    );
    assert!(e.message.contains("missing field `timestamp`"), "{e}");

    let mut fx = Fixture::new();
    fx.cameras.get_mut(T2).expect("T2")["aria01"].as_object_mut().expect("aria").remove("camera_extrinsics");
    let (_d, src, opts) = generated("missing-key-2", &fx, false);
    let e = err_of(read(&src, &opts));
    assert!(ends_with(&e, &format!("train/camera_pose/{T2}.json")), "{e}");
    assert_eq!(e.field.as_deref(), Some("aria01"), "{e}");
    assert!(e.message.contains("missing field `camera_extrinsics`"), "{e}");
}

#[test]
fn a_wrong_type_names_its_path() {
    let mut fx = Fixture::new();
    fx.takes[2]["take_name"] = json!(7);
    let (_d, src, opts) = generated("wrong-type", &fx, false);
    let e = err_of(read(&src, &opts));
    assert!(ends_with(&e, "takes.json"), "{e}");
    assert_eq!(e.field.as_deref(), Some("[2].take_name"), "{e}");
    assert!(e.message.contains("invalid type: integer `7`"), "{e}");

    let mut fx = Fixture::new();
    fx.atomic.get_mut("val").expect("val")["annotations"][T3][0]["rejected"] = json!("maybe");
    let (_d, src, opts) = generated("wrong-type-2", &fx, false);
    let e = err_of(read(&src, &opts));
    assert!(ends_with(&e, "atomic_descriptions_val.json"), "{e}");
    assert_eq!(e.field.as_deref(), Some(format!("annotations.{T3}[0].rejected").as_str()), "{e}");
}

#[test]
fn an_extrinsic_of_the_wrong_length_names_its_row() {
    let mut fx = Fixture::new();
    fx.cameras.get_mut(T1).expect("T1")["aria01"]["camera_extrinsics"]["12"][1] = json!([0.0, 1.0, 0.0]);
    let (_d, src, opts) = generated("short-row", &fx, false);
    let e = err_of(read(&src, &opts));
    assert!(ends_with(&e, &format!("camera_pose/{T1}.json")), "{e}");
    assert_eq!(e.field.as_deref(), Some("aria01.camera_extrinsics.12[1]"), "{e}");
    assert!(e.message.contains("invalid length 3"), "{e}");

    let mut fx = Fixture::new();
    fx.cameras.get_mut(T1).expect("T1")["aria01"]["camera_extrinsics"]["13"] = json!([[1.0, 0.0, 0.0, 0.0]]);
    let (_d, src, opts) = generated("short-matrix", &fx, false);
    let e = err_of(read(&src, &opts));
    assert_eq!(e.field.as_deref(), Some("aria01.camera_extrinsics.13"), "{e}");
    assert!(e.message.contains("invalid length 1"), "{e}");
}

#[test]
fn a_nan_in_an_extrinsic_names_the_entry() {
    let mut fx = Fixture::new();
    fx.cameras.get_mut(T1).expect("T1")["aria01"]["camera_extrinsics"]["20"][2][3] = json!(98765.25);
    let (_d, src, opts) = generated("nan-extrinsic", &fx, false);
    let path = Fixture::camera_path(&src, T1);
    let text = std::fs::read_to_string(&path).expect("read").replace("98765.25", "NaN");
    std::fs::write(&path, text).expect("write");
    let e = err_of(read(&src, &opts));
    assert_eq!(e.file, path, "{e}");
    assert_eq!(e.field.as_deref(), Some("aria01.camera_extrinsics.20[2][3]"), "{e}");
    assert!(e.message.contains("NaN"), "{e}");
}

#[test]
fn an_extrinsic_that_is_not_a_rotation_is_refused() {
    let mut fx = Fixture::new();
    fx.cameras.get_mut(T2).expect("T2")["aria01"]["camera_extrinsics"]["33"] =
        json!([[1.0, 0.0, 0.0, 0.0], [0.0, 2.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]);
    let (_d, src, opts) = generated("not-rotation", &fx, false);
    let e = err_of(read(&src, &opts));
    assert!(ends_with(&e, &format!("camera_pose/{T2}.json")), "{e}");
    assert_eq!(e.field.as_deref(), Some("aria01.camera_extrinsics.33"), "{e}");
    assert!(e.message.contains("not a rotation"), "{e}");
}

#[test]
fn an_unknown_joint_name_is_refused() {
    let mut fx = Fixture::new();
    fx.hands.get_mut(T3).expect("T3")["17"][0]["annotation3D"]["right_thumb_5"] =
        json!({"x": 1.0, "y": 0.0, "z": 0.5});
    let (_d, src, opts) = generated("unknown-joint", &fx, false);
    let e = err_of(read(&src, &opts));
    assert!(ends_with(&e, &format!("val/hand/automatic/{T3}.json")), "{e}");
    assert_eq!(e.field.as_deref(), Some("17[0].annotation3D.right_thumb_5"), "{e}");
    assert!(e.message.contains("unknown joint `right_thumb_5`"), "{e}");
}

#[test]
fn an_unknown_exo_view_is_refused() {
    let (_d, src, opts) = generated("unknown-view", &Fixture::new(), false);
    let e = err_of(read(&src, &Options { exo_view: Some("cam09".into()), ..opts }));
    assert!(ends_with(&e, "takes.json"), "{e}");
    assert_eq!(e.field.as_deref(), Some("[0].capture.cameras"), "{e}");
    assert!(e.message.contains("no exo camera `cam09`") && e.message.contains("cam04"), "{e}");
}

#[test]
fn a_split_take_missing_from_takes_json_is_refused() {
    let mut fx = Fixture::new();
    fx.takes.as_array_mut().expect("list").remove(1);
    let (_d, src, opts) = generated("missing-take", &fx, false);
    let e = err_of(read(&src, &opts));
    assert!(ends_with(&e, "annotations/splits.json"), "{e}");
    assert_eq!(e.field.as_deref(), Some("split_to_take_uids.train[1]"), "{e}");
    assert!(e.message.contains(T2) && e.message.contains("takes.json"), "{e}");
}

#[test]
fn a_negative_or_nan_timestamp_is_refused() {
    let mut fx = Fixture::new();
    fx.atomic.get_mut("train").expect("train")["annotations"][T2][0]["descriptions"][1]["timestamp"] =
        json!(-3.5);
    let (_d, src, opts) = generated("negative-ts", &fx, false);
    let e = err_of(read(&src, &opts));
    assert!(ends_with(&e, "atomic_descriptions_train.json"), "{e}");
    assert_eq!(
        e.field.as_deref(),
        Some(format!("annotations.{T2}[0].descriptions[1].timestamp").as_str()),
        "{e}"
    );
    assert!(e.message.contains("-3.5"), "{e}");

    let mut fx = Fixture::new();
    fx.atomic.get_mut("val").expect("val")["annotations"][T3][0]["descriptions"][3]["timestamp"] =
        json!(55555.5);
    let (_d, src, opts) = generated("nan-ts", &fx, false);
    let path = Fixture::atomic_path(&src, "val");
    let text = std::fs::read_to_string(&path).expect("read").replace("55555.5", "NaN");
    std::fs::write(&path, text).expect("write");
    let e = err_of(read(&src, &opts));
    assert_eq!(e.file, path, "{e}");
    assert_eq!(
        e.field.as_deref(),
        Some(format!("annotations.{T3}[0].descriptions[3].timestamp").as_str()),
        "{e}"
    );
}

#[test]
fn a_frame_key_that_is_not_an_integer_is_refused() {
    let mut fx = Fixture::new();
    let frames = fx.hands.get_mut(T1).expect("T1").as_object_mut().expect("frames");
    let v = frames.remove("5").expect("frame 5");
    frames.insert("5a".into(), v);
    let (_d, src, opts) = generated("frame-key", &fx, false);
    let e = err_of(read(&src, &opts));
    assert!(ends_with(&e, &format!("hand/automatic/{T1}.json")), "{e}");
    assert_eq!(e.field.as_deref(), Some("5a"), "{e}");
    assert!(e.message.contains("not a non-negative integer"), "{e}");

    let mut fx = Fixture::new();
    let ext =
        fx.cameras.get_mut(T1).expect("T1")["aria01"]["camera_extrinsics"].as_object_mut().expect("ext");
    let v = ext.remove("8").expect("frame 8");
    ext.insert("-8".into(), v);
    let (_d, src, opts) = generated("frame-key-2", &fx, false);
    let e = err_of(read(&src, &opts));
    assert_eq!(e.field.as_deref(), Some("aria01.camera_extrinsics.-8"), "{e}");
}

#[test]
fn bad_intrinsics_or_a_missing_ego_camera_are_refused() {
    let mut fx = Fixture::new();
    fx.cameras.get_mut(T1).expect("T1")["aria01"]["camera_intrinsics"][1][1] = json!(-150.0);
    let (_d, src, opts) = generated("intrinsics", &fx, false);
    let e = err_of(read(&src, &opts));
    assert_eq!(e.field.as_deref(), Some("aria01.camera_intrinsics"), "{e}");
    assert!(e.message.contains("positive"), "{e}");

    let mut fx = Fixture::new();
    fx.cameras.get_mut(T1).expect("T1")["aria01"]["camera_intrinsics"][0][2] = json!(704.0);
    let (_d, src, opts) = generated("intrinsics-2", &fx, false);
    let e = err_of(read(&src, &opts));
    assert!(e.message.contains("outside the 512×512"), "{e}");

    let mut fx = Fixture::new();
    let cam = fx.cameras.get_mut(T1).expect("T1").as_object_mut().expect("cams");
    let v = cam.remove("aria01").expect("aria01");
    cam.insert("aria02".into(), v);
    let (_d, src, opts) = generated("no-aria", &fx, false);
    let e = err_of(read(&src, &opts));
    assert!(ends_with(&e, &format!("camera_pose/{T1}.json")), "{e}");
    assert_eq!(e.field.as_deref(), Some("aria01"), "{e}");
    assert!(e.message.contains("aria02"), "{e}");
}

#[test]
fn a_manual_joint_without_its_view_count_is_refused() {
    let (_d, ego, exo) = example_frames("manual-views");
    let d = tmp("manual-views-src");
    copy_dir(&example_root(), &d);
    let path = d.join(format!("annotations/ego_pose/train/hand/annotation/{EX_UID}.json"));
    let mut v: Value = serde_json::from_slice(&std::fs::read(&path).expect("read")).expect("json");
    v["3471"][0]["annotation3D"]["right_ring_2"].as_object_mut().expect("joint").remove("num_views_for_3d");
    put_json(&path, &v);
    let e = err_of(read(&d, &example_options(&ego, &exo)));
    assert_eq!(e.file, path, "{e}");
    assert_eq!(e.field.as_deref(), Some("3471[0].annotation3D.right_ring_2.num_views_for_3d"), "{e}");
    assert!(e.to_string().contains("--annotations automatic"), "says which kind of file lacks it: {e}");
}

#[test]
fn an_ego_frame_of_the_wrong_size_is_refused_by_the_writer() {
    let (d, src, opts) = generated("frame-size", &Fixture::new(), true);
    let bad = d.join("ego").join(N2).join("000080.png");
    std::fs::write(&bad, encode_png(&RgbImage::filled(256, 256, [1, 2, 3]))).expect("frame");
    let p = read(&src, &opts).expect("reads");
    let e = write(&d.join("bench"), p).expect_err("wrong size");
    assert_eq!(e.file, bad, "{e}");
    assert_eq!(e.episode.as_deref(), Some(format!("{N2}-0-2").as_str()), "{e}");
    assert_eq!(e.frame, Some(8), "take frame 80 is frame 8 of the episode starting at 72: {e}");
    assert_eq!(e.field.as_deref(), Some("ego.frames"), "{e}");
    assert!(e.message.contains("256×256") && e.message.contains("512×512"), "{e}");
}

#[test]
fn a_window_beyond_the_extracted_frames_is_refused() {
    let (d, src, opts) = generated("frames-range", &Fixture::new(), true);
    // The episode of T1 at 1.5 s covers take frames 30..=75; remove 70 and beyond.
    for f in 70..90 {
        std::fs::remove_file(d.join("ego").join(N1).join(format!("{f:06}.png"))).expect("remove");
    }
    let e = err_of(read(&src, &opts));
    assert_eq!(e.file, d.join("ego").join(N1).join("000070.jpg"), "{e}");
    assert_eq!(e.episode.as_deref(), Some(format!("{N1}-0-1").as_str()), "{e}");
    assert_eq!(e.frame, Some(40), "{e}");
    assert_eq!(e.field.as_deref(), Some("ego.frames"), "{e}");
    assert!(e.message.contains("take frame 70 is missing"), "{e}");
    // A take without any extracted frames is dropped, with its reason.
    std::fs::remove_dir_all(d.join("ego").join(N1)).expect("remove take");
    let p = read(&src, &opts).expect("reads");
    assert_eq!(p.report.dropped.get("take has no extracted ego frames"), Some(&2));
}
