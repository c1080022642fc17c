//! EgoMe-pose (`prepare egome`): EgoMe's paired exo/ego videos with their fine-level step
//! annotations, and 3D hand poses that an external labeler produced for the ego videos.
//!
//! EgoMe (Qiu et al., arXiv 2501.19061) pairs an *exo* video, in which the imitator watches a
//! demonstrator, with an *ego* video of the imitator repeating the task afterwards. The two are
//! asynchronous, not synchronised views. EgoMe has no 3D hand annotation: the paper labels the ego
//! videos with a hand detector, InterHand (relative 3D pose) and RootNet (absolute root depth).
//! Those networks are not run here; this reader takes their output in the pose file format below.
//!
//! # Input layout
//!
//! ```text
//! SRC/annotations/train.json, val.json, test.json   EgoMe's annotation files (total.json is not read)
//! SRC/poses/<video>.json                            the labeler's hand poses, one per ego video
//!                                                   (another directory: `Options::poses`)
//! SRC/videos/<video>.mp4                            ego and exo videos, decoded by ffmpeg when no
//!                                                   extracted frames are given (`Options::videos`)
//! EGO_FRAMES/<video>/<frame:06>.jpg|png             extracted ego frames (`Options::ego_frames`)
//! EXO_FRAMES/<video>/<frame:06>.jpg|png             extracted exo frames (`Options::exo_frames`)
//! ```
//!
//! `<video>` is the annotation key without a video file extension (`.mp4`, `.mov`, `.avi`,
//! `.mkv`, `.webm`, any case), as SAVAX's converter takes the key's stem. Frame numbers count
//! from 0 at the video's own rate (the pose file's `fps`), in decoding order; extracted frame
//! files are named by that number (6 digits are the convention, any digit count is read). A video
//! is decoded with ffmpeg only for the frames an episode needs; without ffmpeg, give extracted
//! frames.
//!
//! # Annotation files
//!
//! Each of `train.json`, `val.json`, `test.json` that exists is read (at least one must):
//!
//! ```json
//! {"annotations": {
//!   "JS3-R3-20240827_TRUE_240827161617_ego": {
//!     "View": "Ego", "Match video": "JS3-R3-20240827_TRUE_240827161617_exo", "Duration": 11.5,
//!     "Coarse-level": "I pour water into a cup and stir it.",
//!     "Fine-level": [
//!       {"Step order": 1, "Step timestamp": [0.5, 5.0],
//!        "Step discription": "T: pick up the kettle and pour water into the cup"},
//!       {"Step order": 2, "Step timestamp": [5.0, 10.8], "Step discription": "T: stir the water with a spoon"}],
//!     "Video type": "ego", "Scene": "kitchen", "Action": "make a drink", "Split": "train"},
//!   "JS3-R3-20240827_TRUE_240827161617_exo": {"View": "Exo", "…": "…"}}}
//! ```
//!
//! Read: `View` (`Ego`/`Exo`, any case), `Match video`, `Duration` (seconds, the unit of the step
//! timestamps), `Fine-level` (`Step order` an integer, `Step timestamp` `[start, end]`, `Step
//! discription` — EgoMe's spelling; `Step description` is accepted too) and `Split` (optional;
//! where present it must name the file it is in). Other keys are ignored. Checked, each error
//! naming the file and the key path (`annotations.<key>.Fine-level[1].Step timestamp`):
//! `Duration > 0`; `0 ≤ start ≤ end ≤ Duration + 0.5 s` ([`TIME_TOLERANCE_S`]); step orders
//! unique, and in time order (sorted by `Step order`, the starts do not decrease); a step label
//! prefix, if any, is `T:` or `F:`; a key is in one file only; `Match video` names a key of the
//! other view in the same split whose own `Match video` points back.
//!
//! # The labeler's pose files
//!
//! One JSON file per ego video, `poses/<video>.json`:
//!
//! ```json
//! {
//!   "video": "JS3-R3-20240827_TRUE_240827161617_ego",
//!   "fps": 30.0,
//!   "num_frames": 345,
//!   "width": 1920, "height": 1080,
//!   "intrinsics": {"fx": 1400.0, "fy": 1400.0, "cx": 960.0, "cy": 540.0},
//!   "frames": [
//!     {"frame": 15, "hands": [
//!       {"side": "right", "score": 0.93,
//!        "joints_mm": [[31.5, 52.0, 402.5], "… 21 joints, InterHand order …", [12.0, 80.5, 420.0]],
//!        "joint_valid": [1, 1, 0, "… 21 flags …"]},
//!       {"side": "left", "score": 0.41, "joints_mm": ["… 21 joints …"]}]},
//!     {"frame": 16, "hands": []}
//!   ]
//! }
//! ```
//!
//! - `video`: the ego video (its key, with or without extension); `fps`: the video's frame rate;
//!   `num_frames`: its number of frames (`num_frames / fps` must agree with the annotation's
//!   `Duration` within 0.5 s plus one frame, which catches a wrong `fps`); `width`, `height`: its
//!   frame size in pixels, the size of the frames this reader stores (the writer checks every
//!   frame against it).
//! - `intrinsics`: the pinhole of the ego camera for frames of that size, pixels (the camera the
//!   3D poses are expressed in).
//! - `frames`: the frames with detections, in any order, each frame once; a frame that is not
//!   listed, or lists no hands, has no hands. `frame` is `0 ≤ frame < num_frames`.
//! - a hand: `side` `right` or `left` (at most one of each per frame); `score` in `[0, 1]`, the
//!   confidence the paper thresholds (the labeler decides which network's confidence it writes
//!   here); `joints_mm`: 21 joints `[x, y, z]` in the InterHand2.6M order of one hand (per finger
//!   tip → base: thumb, index, middle, ring, pinky; the wrist last), absolute coordinates in the
//!   ego camera of that frame (OpenCV axes: x right, y down, z forward), millimetres;
//!   `joint_valid` (optional, all valid when absent): 21 flags `1`/`0` (or `true`/`false`). A
//!   coordinate must be a finite number; `null` (a bare `NaN` or `Infinity` token reads as `null`)
//!   is accepted only for a joint whose `joint_valid` flag is 0.
//! - Other keys are ignored, so a labeler may add its own (boxes, root depths).
//!
//! An ego video without a pose file is not an error: its steps are dropped and counted in the
//! report (the labeler may have failed on it). A missing pose directory is an error.
//!
//! Errors name the pose file, the key path (`frames[3].hands[0].joints_mm[5][1]`) and, for a frame
//! entry, the frame number.
//!
//! # The paper's construction (§4.1.1) and what this reader does
//!
//! 1. *Keep correctly following Ego-Exo pairs, exclude false imitations.* A pair is an Ego video
//!    and the Exo video its `Match video` names. A pair is an erroneous imitation, and all of its
//!    steps are dropped, when either key contains `FALSE` (any case, as SAVAX tests it) or any
//!    step of either video is marked `F:`. The `T:` prefix is stripped from the instruction text.
//! 2. *Hand detection, threshold 0.5*: done by the labeler, which writes only detections above
//!    its threshold; a lower-scored hand in the file is filtered by step 4 anyway.
//! 3. *InterHand relative pose + RootNet root depth → absolute camera coordinates*: done by the
//!    labeler; `joints_mm` holds the result.
//! 4. *Keep hand confidence ≥ 0.6 and episodes with more than 95 % of frames validly annotated.* A
//!    hand with `score < min_score` (0.6) is invalid in its frame (all 21 joints); a kept hand's
//!    joints are valid where `joint_valid` says so. A frame is *validly annotated* when at least
//!    one of its joints is valid (a hand passed the threshold and has a valid joint). An episode is
//!    kept when the fraction of its stored (15 fps) frames that are validly annotated is at least
//!    `min_valid_fraction` (0.95); the paper says "more than 95 %", which differs only when exactly
//!    95 % of the frames are annotated.
//!
//! The paper's splits have 6067 / 1344 / 2648 episodes (train / val / test).
//!
//! # Episodes
//!
//! One episode per fine-level step of an ego video, id `<video>_step<order:02>`:
//!
//! - ego frames: the source frames `floor(start·fps) … min(ceil(end·fps), num_frames − 1)` (with a
//!   1e-6 margin against rounding of `time × fps`), sampled at `Options::fps` (15) by
//!   [`super::resample`]: the first frame, then every `fps_src / fps`-th; the ratio must be a
//!   whole number. Poses of frames without hands are invalid.
//! - instruction: the step's text over the whole episode.
//! - cameras: ego intrinsics from the pose file; per-frame extrinsics are `Rigid::IDENTITY`. The
//!   labels are already in the camera of each frame, and EgoMe's head-mounted camera moves with
//!   unknown extrinsics, so world-frame quantities are not available for EgoMe.
//! - exo view (named by its video): the frames of the exo video's step with the same `Step order`,
//!   computed as for the ego video at the exo rate (`Options::exo_fps`, default the ego pose file's
//!   `fps`) and sampled at 15 fps. The exo video's frame count is the number of its extracted
//!   frames (one past the highest frame number) or, when decoded, `round(Duration · exo_fps)`. The
//!   exo frame size is `Options::exo_size` or that of the episode's first extracted exo frame
//!   (decoded exo frames must all have the size of the first one). Intrinsics and extrinsic are unknown (`None`).
//!   Alignment is linear, mapping the ego step onto the exo step by relative position: `exo =
//!   round(scale · ego)`, `scale = (N_exo − 1) / (N_ego − 1)` (0 for a one-frame episode), offset
//!   0, both counted at 15 fps; the ego step's last frame maps to the exo step's last frame.
//! - dropped, with the reason in the report: the steps of erroneous pairs; steps of an ego video
//!   without a pose file; a step with an empty text; a step whose exo video has no step of the
//!   same order; an episode of fewer than `min_frames` frames; an episode that fails the 95 % rule.
//!   The report also counts the hands below `min_score` and the frames without a valid hand in the
//!   kept episodes.
//!
//! # Splits
//!
//! The split is the annotation file's. If there is no `test.json` but a `val.json`, the val pairs
//! are split by ego video with [`super::seeded_half`] (`Options::seed`): the first half stays val,
//! the second becomes test (the report counts the moved pairs). EgoMe ships a test split, so this
//! applies only to a partial download. Steps of one video never end up in two splits.

use super::frames::FrameSrc;
use super::json::{LooseBool, read_json};
use super::{Draft, ExoDraft, Prepared, Report, resample, seeded_half};
use crate::error::{DatasetError, Result};
use crate::format::{Alignment, Instruction};
use hands::{Intrinsics, NUM_HAND_JOINTS, NUM_JOINTS, Pose, Rigid, Validity};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The benchmark name written into the manifest.
pub const BENCHMARK: &str = "egome";
/// The annotation files read, in this order (also the order of the episodes).
pub const SPLITS: [&str; 3] = ["train", "val", "test"];
/// How far a step may end after the video's `Duration`, and how far `num_frames / fps` may differ
/// from it, in seconds.
pub const TIME_TOLERANCE_S: f64 = 0.5;
/// Drop reason: a key of the pair contains `FALSE`.
pub const DROP_FALSE_KEY: &str = "erroneous imitation: a key of the pair contains FALSE";
/// Drop reason: a step of the pair is marked `F:`.
pub const DROP_FALSE_STEP: &str = "erroneous imitation: a step of the pair is marked F:";
/// Drop reason: the ego video has no pose file.
pub const DROP_NO_POSES: &str = "the ego video has no pose file";
/// Drop reason: the step's text is empty.
pub const DROP_NO_TEXT: &str = "the step has no description";
/// Drop reason: the exo video has no step of the same order.
pub const DROP_NO_EXO_STEP: &str = "the exo video has no step of the same order";

/// Video file extensions stripped from annotation keys.
const VIDEO_EXTENSIONS: [&str; 5] = ["mp4", "mov", "avi", "mkv", "webm"];
/// Margin against rounding when a time is turned into a frame number.
const FRAME_EPS: f64 = 1e-6;

/// Options of [`read`].
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Directory of the labeler's pose files `<video>.json` (default `SRC/poses`).
    pub poses: Option<PathBuf>,
    /// Directory of the videos `<video>.mp4`, decoded when no extracted frames are given (default
    /// `SRC/videos`).
    pub videos: Option<PathBuf>,
    /// Directory of extracted ego frames `<video>/<frame:06>.jpg|png` at the source rate; `None`
    /// decodes the videos.
    pub ego_frames: Option<PathBuf>,
    /// Directory of extracted exo frames, as `ego_frames`.
    pub exo_frames: Option<PathBuf>,
    /// The episodes' frame rate; it must divide the source rates.
    pub fps: f64,
    /// The exo videos' frame rate (`None`: the paired ego pose file's `fps`).
    pub exo_fps: Option<f64>,
    /// The exo frames' size (width, height); `None` reads it from the first extracted exo frame
    /// of each episode (decoded frames must all have the size of the first one).
    pub exo_size: Option<(u32, u32)>,
    /// A hand with a lower score is invalid in its frame.
    pub min_score: f64,
    /// An episode needs at least this fraction of validly annotated frames.
    pub min_valid_fraction: f64,
    /// An episode needs at least this many frames.
    pub min_frames: usize,
    /// Seed of the val → val/test division when there is no `test.json`.
    pub seed: u64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            poses: None,
            videos: None,
            ego_frames: None,
            exo_frames: None,
            fps: 15.0,
            exo_fps: None,
            exo_size: None,
            min_score: 0.6,
            min_valid_fraction: 0.95,
            min_frames: 1,
            seed: 0,
        }
    }
}

#[derive(Deserialize)]
struct AnnotationFile {
    annotations: BTreeMap<String, RawEntry>,
}

#[derive(Deserialize)]
struct RawEntry {
    #[serde(rename = "View")]
    view: String,
    #[serde(rename = "Match video")]
    match_video: String,
    #[serde(rename = "Duration")]
    duration: f64,
    #[serde(rename = "Fine-level")]
    fine: Vec<RawStep>,
    #[serde(rename = "Split", default)]
    split: Option<String>,
}

#[derive(Deserialize)]
struct RawStep {
    #[serde(rename = "Step order")]
    order: i64,
    #[serde(rename = "Step timestamp")]
    timestamp: [f64; 2],
    #[serde(rename = "Step discription", alias = "Step description")]
    text: String,
}

#[derive(Deserialize)]
struct PoseFile {
    video: String,
    fps: f64,
    num_frames: usize,
    width: u32,
    height: u32,
    intrinsics: RawIntrinsics,
    #[serde(default)]
    frames: Vec<RawFrame>,
}

#[derive(Deserialize)]
struct RawIntrinsics {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
}

#[derive(Deserialize)]
struct RawFrame {
    frame: usize,
    #[serde(default)]
    hands: Vec<RawHand>,
}

#[derive(Deserialize)]
struct RawHand {
    side: String,
    score: f64,
    joints_mm: Vec<[Option<f64>; 3]>,
    #[serde(default)]
    joint_valid: Option<Vec<LooseBool>>,
}

/// One checked annotation entry.
#[derive(Debug, Clone)]
struct Video {
    key: String,
    name: String,
    file: PathBuf,
    split: String,
    ego: bool,
    partner: String,
    duration: f64,
    /// Sorted by order.
    steps: Vec<Step>,
}

#[derive(Debug, Clone)]
struct Step {
    order: i64,
    /// Index in the entry's `Fine-level` list.
    index: usize,
    start: f64,
    end: f64,
    text: String,
    erroneous: bool,
}

/// The labels of one frame.
#[derive(Clone)]
struct FrameLabels {
    pose: Pose,
    valid: Validity,
    /// Hands below the score threshold.
    low: u64,
}

/// A checked pose file.
struct Track {
    path: PathBuf,
    fps: f64,
    num_frames: usize,
    intrinsics: Intrinsics,
    frames: BTreeMap<usize, FrameLabels>,
}

/// The extracted frame files of one video, by frame number.
struct FrameFiles {
    dir: PathBuf,
    files: BTreeMap<usize, PathBuf>,
}

/// Reads EgoMe under `src` with the labeler's poses into episode drafts (see the module docs).
pub fn read(src: &Path, opts: &Options) -> Result<Prepared> {
    check_options(src, opts)?;
    let poses = opts.poses.clone().unwrap_or_else(|| src.join("poses"));
    let videos_dir = opts.videos.clone().unwrap_or_else(|| src.join("videos"));
    if !poses.is_dir() {
        return Err(DatasetError::new(
            &poses,
            "the directory of pose files is missing (one `<video>.json` per ego video)",
        )
        .field("poses"));
    }
    let (videos, files) = load_annotations(src)?;
    check_pairs(&videos)?;

    let mut report = Report::new(BENCHMARK);
    let mut split_of: BTreeMap<&str, String> =
        videos.values().filter(|v| v.ego).map(|v| (v.name.as_str(), v.split.clone())).collect();
    let has = |s: &str| files.iter().any(|(split, _)| split == s);
    let test_from_val = !has("test") && has("val");
    if test_from_val {
        let val: Vec<String> =
            split_of.iter().filter(|(_, s)| s.as_str() == "val").map(|(n, _)| n.to_string()).collect();
        let (_, moved) = seeded_half(&val, opts.seed);
        for name in &moved {
            if let Some(s) = split_of.get_mut(name.as_str()) {
                *s = "test".into();
            }
        }
        report.count("pairs moved from val to test (no test.json)", moved.len() as u64);
    }

    let mut drafts = Vec::new();
    for split in SPLITS {
        for (name, s) in &split_of {
            if s != split {
                continue;
            }
            let ego = &videos[*name];
            let exo = &videos[&ego.partner];
            read_pair(ego, exo, split, &poses, &videos_dir, opts, &mut report, &mut drafts)?;
        }
    }

    let source = serde_json::json!({
        "reader": BENCHMARK,
        "src": src,
        "annotations": files.iter().map(|(_, p)| p).collect::<Vec<_>>(),
        "poses": poses,
        "videos": videos_dir,
        "ego_frames": opts.ego_frames,
        "exo_frames": opts.exo_frames,
        "fps": opts.fps,
        "exo_fps": opts.exo_fps,
        "exo_size": opts.exo_size,
        "min_score": opts.min_score,
        "min_valid_fraction": opts.min_valid_fraction,
        "min_frames": opts.min_frames,
        "seed": opts.seed,
        "test_from_val": test_from_val,
    });
    Ok(Prepared { benchmark: BENCHMARK.into(), fps: opts.fps, drafts, report, source })
}

fn check_options(src: &Path, opts: &Options) -> Result<()> {
    let bad = |field: &str, msg: String| Err(DatasetError::new(src, msg).field(field));
    if !(opts.fps.is_finite() && opts.fps > 0.0) {
        return bad("fps", format!("must be a positive number, is {}", opts.fps));
    }
    if let Some(x) = opts.exo_fps
        && let Err(m) = resample(0, 0, x, opts.fps)
    {
        return bad("exo_fps", m);
    }
    if !(0.0..=1.0).contains(&opts.min_score) {
        return bad("min_score", format!("must be in [0, 1], is {}", opts.min_score));
    }
    if !(0.0..=1.0).contains(&opts.min_valid_fraction) {
        return bad("min_valid_fraction", format!("must be in [0, 1], is {}", opts.min_valid_fraction));
    }
    if opts.exo_size.is_some_and(|(w, h)| w == 0 || h == 0) {
        return bad("exo_size", "width and height must be positive".into());
    }
    Ok(())
}

/// The annotation key without a video file extension.
fn video_name(key: &str) -> &str {
    let key = key.trim();
    match key.rsplit_once('.') {
        Some((stem, ext)) if VIDEO_EXTENSIONS.iter().any(|e| e.eq_ignore_ascii_case(ext)) => stem,
        _ => key,
    }
}

/// Splits a step's label prefix off its text: `(text, erroneous)`. `T:` marks a correct step and
/// `F:` an erroneous one; any other single capital letter before a colon is refused, as SAVAX
/// refuses it.
fn parse_prefix(text: &str) -> std::result::Result<(String, bool), String> {
    let t = text.trim();
    let b = t.as_bytes();
    if b.len() >= 2 && b[0].is_ascii_uppercase() && b[1] == b':' {
        let rest = t[2..].trim().to_string();
        match b[0] {
            b'T' => Ok((rest, false)),
            b'F' => Ok((rest, true)),
            c => Err(format!(
                "has the label prefix `{}:`; a step is marked `T:` (correct), `F:` (erroneous) or not at all",
                c as char
            )),
        }
    } else {
        Ok((t.to_string(), false))
    }
}

/// Reads the annotation files that exist: the videos by name, and (split, file) of each file.
/// The videos by key, and the annotation files read (split, path).
type Annotations = (BTreeMap<String, Video>, Vec<(String, PathBuf)>);

fn load_annotations(src: &Path) -> Result<Annotations> {
    let dir = src.join("annotations");
    let mut videos: BTreeMap<String, Video> = BTreeMap::new();
    let mut files = Vec::new();
    for split in SPLITS {
        let path = dir.join(format!("{split}.json"));
        if !path.is_file() {
            continue;
        }
        let file: AnnotationFile = read_json(&path)?;
        for (key, entry) in file.annotations {
            let v = check_entry(&path, split, &key, entry)?;
            if let Some(old) = videos.get(&v.name) {
                return Err(DatasetError::new(
                    &path,
                    format!("video `{}` is also the key `{}` of {}", v.name, old.key, old.file.display()),
                )
                .field(format!("annotations.{key}")));
            }
            videos.insert(v.name.clone(), v);
        }
        files.push((split.to_string(), path));
    }
    if files.is_empty() {
        return Err(DatasetError::new(
            &dir,
            "no annotation file: expected train.json, val.json and/or test.json",
        ));
    }
    Ok((videos, files))
}

fn check_entry(path: &Path, split: &str, key: &str, e: RawEntry) -> Result<Video> {
    let bad =
        |field: &str, msg: String| DatasetError::new(path, msg).field(format!("annotations.{key}{field}"));
    let name = video_name(key);
    if name.is_empty() || name.starts_with('.') || name.contains(['/', '\\']) {
        return Err(bad("", format!("`{key}` cannot name a video file")));
    }
    let ego = match e.view.trim().to_ascii_lowercase().as_str() {
        "ego" => true,
        "exo" => false,
        _ => return Err(bad(".View", format!("is `{}`, expected `Ego` or `Exo`", e.view))),
    };
    if let Some(s) = &e.split
        && !s.trim().eq_ignore_ascii_case(split)
    {
        return Err(bad(".Split", format!("is `{s}`, but the entry is in {split}.json")));
    }
    if !(e.duration.is_finite() && e.duration > 0.0) {
        return Err(bad(".Duration", format!("must be a positive number of seconds, is {}", e.duration)));
    }
    let mut steps = Vec::with_capacity(e.fine.len());
    for (i, s) in e.fine.into_iter().enumerate() {
        let ts = format!(".Fine-level[{i}].Step timestamp");
        let [start, end] = s.timestamp;
        if start < 0.0 {
            return Err(bad(&ts, format!("starts at {start} s, before the video")));
        }
        if start > end {
            return Err(bad(&ts, format!("starts at {start} s, after its end at {end} s")));
        }
        if end > e.duration + TIME_TOLERANCE_S {
            return Err(bad(
                &ts,
                format!(
                    "ends at {end} s, after the video's Duration {} s (tolerance {TIME_TOLERANCE_S} s)",
                    e.duration
                ),
            ));
        }
        let (text, erroneous) =
            parse_prefix(&s.text).map_err(|m| bad(&format!(".Fine-level[{i}].Step discription"), m))?;
        steps.push(Step { order: s.order, index: i, start, end, text, erroneous });
    }
    steps.sort_by_key(|s| (s.order, s.index));
    for w in steps.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if a.order == b.order {
            return Err(bad(
                &format!(".Fine-level[{}].Step order", b.index),
                format!("repeats the order {} of Fine-level[{}]", b.order, a.index),
            ));
        }
        if b.start < a.start {
            return Err(bad(
                &format!(".Fine-level[{}].Step timestamp", b.index),
                format!(
                    "step {} starts at {} s, before step {} (Fine-level[{}]) at {} s: the steps are not in time order",
                    b.order, b.start, a.order, a.index, a.start
                ),
            ));
        }
    }
    Ok(Video {
        key: key.to_string(),
        name: name.to_string(),
        file: path.to_path_buf(),
        split: split.to_string(),
        ego,
        partner: video_name(&e.match_video).to_string(),
        duration: e.duration,
        steps,
    })
}

/// Every video's `Match video` names a video of the other view, in the same split, that points
/// back.
fn check_pairs(videos: &BTreeMap<String, Video>) -> Result<()> {
    for v in videos.values() {
        let bad =
            |msg: String| DatasetError::new(&v.file, msg).field(format!("annotations.{}.Match video", v.key));
        let Some(p) = videos.get(&v.partner) else {
            return Err(bad(format!("`{}` is not a video of any annotation file", v.partner)));
        };
        let view = |ego: bool| if ego { "Ego" } else { "Exo" };
        if p.ego == v.ego {
            return Err(bad(format!(
                "`{}` is an {} video too; a pair is one Ego and one Exo",
                p.key,
                view(p.ego)
            )));
        }
        if p.partner != v.name {
            return Err(bad(format!("`{}` is matched to `{}`, not back to this video", p.key, p.partner)));
        }
        if p.split != v.split {
            return Err(bad(format!("`{}` is in {}.json, this video in {}.json", p.key, p.split, v.split)));
        }
    }
    Ok(())
}

/// The source frames `[floor(start·fps), min(ceil(end·fps), n − 1)]` of a step.
fn span(start: f64, end: f64, fps: f64, n: usize) -> std::result::Result<(usize, usize), String> {
    let first = (start * fps + FRAME_EPS).floor().max(0.0) as usize;
    let last = ((end * fps - FRAME_EPS).ceil().max(0.0) as usize).min(n.saturating_sub(1));
    if n == 0 || first > last {
        return Err(format!(
            "starts at frame {first} ({start} s at {fps} fps), but the video has {n} frames"
        ));
    }
    Ok((first, last))
}

/// Reads the steps of one ego–exo pair into `drafts`: each step is expected in `split`, and a
/// pair or step that is not kept is dropped in `report` with its reason.
#[allow(clippy::too_many_arguments)]
fn read_pair(
    ego: &Video,
    exo: &Video,
    split: &str,
    poses: &Path,
    videos_dir: &Path,
    opts: &Options,
    report: &mut Report,
    drafts: &mut Vec<Draft>,
) -> Result<()> {
    let n = ego.steps.len();
    for _ in 0..n {
        report.expect(split);
    }
    let drop_all = |report: &mut Report, why: &str| (0..n).for_each(|_| report.drop(why));
    if [ego, exo].iter().any(|v| v.name.to_ascii_uppercase().contains("FALSE")) {
        drop_all(report, DROP_FALSE_KEY);
        return Ok(());
    }
    if [ego, exo].iter().any(|v| v.steps.iter().any(|s| s.erroneous)) {
        drop_all(report, DROP_FALSE_STEP);
        return Ok(());
    }
    let pose_path = poses.join(format!("{}.json", ego.name));
    if !pose_path.is_file() {
        drop_all(report, DROP_NO_POSES);
        return Ok(());
    }
    let track = read_track(&pose_path, ego, opts.min_score)?;
    let mut pair = PairSteps::new(ego, exo, split, videos_dir, opts, track);
    for step in &ego.steps {
        if let Some(draft) = pair.read_step(step, report)? {
            drafts.push(draft);
        }
    }
    Ok(())
}

/// The steps of one kept pair, read in order: the ego video's pose track, the videos, the
/// extracted frame files (listed on the first step that needs them, then kept for the pair) and
/// the drop reasons that depend on the options.
struct PairSteps<'a> {
    ego: &'a Video,
    exo: &'a Video,
    split: &'a str,
    opts: &'a Options,
    track: Track,
    /// The exo video's frame rate: `opts.exo_fps`, else the pose file's.
    exo_fps: f64,
    ego_video: PathBuf,
    exo_video: PathBuf,
    ego_files: Option<FrameFiles>,
    exo_files: Option<FrameFiles>,
    /// Why a step with too few frames with a valid hand is dropped.
    sparse: String,
    /// Why a step with fewer than `min_frames` frames is dropped.
    short: String,
}

/// The labels of a step's ego frames.
struct StepLabels {
    poses: Vec<Pose>,
    valid: Vec<Validity>,
    /// Frames with a valid joint.
    annotated: usize,
    /// Hands below the score threshold.
    low: u64,
}

impl<'a> PairSteps<'a> {
    /// The reader of the steps of `ego` and `exo` with `track`, the checked pose file of `ego`.
    fn new(
        ego: &'a Video,
        exo: &'a Video,
        split: &'a str,
        videos_dir: &Path,
        opts: &'a Options,
        track: Track,
    ) -> Self {
        let exo_fps = opts.exo_fps.unwrap_or(track.fps);
        let ego_video = videos_dir.join(format!("{}.mp4", ego.name));
        let exo_video = videos_dir.join(format!("{}.mp4", exo.name));
        let sparse = format!(
            "fewer than {}% of the frames have a hand with score ≥ {}",
            opts.min_valid_fraction * 100.0,
            opts.min_score
        );
        let short = format!("fewer than {} frames at {} fps", opts.min_frames, opts.fps);
        PairSteps {
            ego,
            exo,
            split,
            opts,
            track,
            exo_fps,
            ego_video,
            exo_video,
            ego_files: None,
            exo_files: None,
            sparse,
            short,
        }
    }

    /// The draft of the ego step `step`, or `None` where it is dropped (the reason goes into
    /// `report`).
    fn read_step(&mut self, step: &Step, report: &mut Report) -> Result<Option<Draft>> {
        if step.text.is_empty() {
            report.drop(DROP_NO_TEXT);
            return Ok(None);
        }
        let Some(xstep) = self.exo.steps.iter().find(|s| s.order == step.order) else {
            report.drop(DROP_NO_EXO_STEP);
            return Ok(None);
        };
        let id = format!("{}_step{:02}", self.ego.name, step.order);
        let frames = self.ego_frames(step, &id)?;
        if frames.len() < self.opts.min_frames {
            report.drop(self.short.clone());
            return Ok(None);
        }
        let labels = self.labels(&frames);
        if (labels.annotated as f64 / frames.len() as f64) < self.opts.min_valid_fraction {
            report.drop(self.sparse.clone());
            return Ok(None);
        }

        self.list_frame_files()?;
        let exo_frames = self.exo_frames(xstep, &id)?;
        let ego_srcs = frame_sources(self.ego_files.as_ref(), &self.ego_video, &frames, &id, "ego.frames")?;
        let exo_srcs =
            frame_sources(self.exo_files.as_ref(), &self.exo_video, &exo_frames, &id, "exo[0].frames")?;
        let exo_size = self.exo_size(&exo_srcs[0], &id)?;
        let scale =
            if frames.len() > 1 { (exo_frames.len() - 1) as f64 / (frames.len() - 1) as f64 } else { 0.0 };
        report.count("hands below min_score in kept frames", labels.low);
        report.count("kept frames without a valid hand", (frames.len() - labels.annotated) as u64);
        let last_frame = frames.len() - 1;
        Ok(Some(Draft {
            id,
            split: self.split.to_string(),
            intrinsics: self.track.intrinsics,
            extrinsics: vec![Rigid::IDENTITY; frames.len()],
            poses: labels.poses,
            valid: labels.valid,
            ego_frames: ego_srcs,
            exo: vec![ExoDraft {
                name: self.exo.name.clone(),
                frames: exo_srcs,
                size: exo_size,
                intrinsics: None,
                extrinsic: None,
                alignment: Alignment::Linear { scale, offset: 0.0 },
            }],
            instructions: vec![Instruction { text: step.text.clone(), start: 0, end: last_frame }],
        }))
    }

    /// The pose track's frames of the ego step `step`, resampled to `opts.fps`.
    fn ego_frames(&self, step: &Step, id: &str) -> Result<Vec<usize>> {
        let track = &self.track;
        let (first, last) = span(step.start, step.end, track.fps, track.num_frames).map_err(|m| {
            DatasetError::new(&self.ego.file, format!("{m} (num_frames of {})", track.path.display()))
                .episode(id)
                .field(step_field(self.ego, step))
        })?;
        resample(first, last, track.fps, self.opts.fps)
            .map_err(|m| DatasetError::new(&track.path, m).field("fps"))
    }

    /// The labels of the track at `frames`; a frame the pose file does not list has no valid
    /// joint.
    fn labels(&self, frames: &[usize]) -> StepLabels {
        let mut poses = Vec::with_capacity(frames.len());
        let mut valid = Vec::with_capacity(frames.len());
        let mut annotated = 0usize;
        let mut low = 0u64;
        for &i in frames {
            let (p, v) = match self.track.frames.get(&i) {
                Some(l) => {
                    low += l.low;
                    (l.pose, l.valid)
                }
                None => ([[0.0; 3]; NUM_JOINTS], [false; NUM_JOINTS]),
            };
            annotated += v.iter().any(|&x| x) as usize;
            poses.push(p);
            valid.push(v);
        }
        StepLabels { poses, valid, annotated, low }
    }

    /// Lists the extracted frames of the ego and then the exo video, where the options name
    /// their roots and they are not listed yet.
    fn list_frame_files(&mut self) -> Result<()> {
        if self.ego_files.is_none()
            && let Some(root) = &self.opts.ego_frames
        {
            self.ego_files = Some(list_frames(root, &self.ego.name)?);
        }
        if self.exo_files.is_none()
            && let Some(root) = &self.opts.exo_frames
        {
            self.exo_files = Some(list_frames(root, &self.exo.name)?);
        }
        Ok(())
    }

    /// The exo video's frames of the exo step `xstep`, resampled to `opts.fps`. The video has
    /// as many frames as its last extracted file says, else its Duration at the exo frame rate.
    fn exo_frames(&self, xstep: &Step, id: &str) -> Result<Vec<usize>> {
        let exo_count = match &self.exo_files {
            Some(f) => f.files.last_key_value().map_or(0, |(k, _)| k + 1),
            None => (self.exo.duration * self.exo_fps).round() as usize,
        };
        let (xfirst, xlast) = span(xstep.start, xstep.end, self.exo_fps, exo_count).map_err(|m| {
            DatasetError::new(&self.exo.file, format!("{m} (the exo video)"))
                .episode(id)
                .field(step_field(self.exo, xstep))
        })?;
        resample(xfirst, xlast, self.exo_fps, self.opts.fps)
            .map_err(|m| DatasetError::new(&self.track.path, m).field("fps"))
    }

    /// The exo frames' size: `opts.exo_size`, else that of `first`, the first exo frame, where it
    /// is a file; `(0, 0)` where it is decoded from the video.
    fn exo_size(&self, first: &FrameSrc, id: &str) -> Result<(u32, u32)> {
        Ok(match (self.opts.exo_size, first) {
            (Some(s), _) => s,
            (None, FrameSrc::File(p)) => ::image::image_dimensions(p).map_err(|e| {
                DatasetError::new(p, format!("cannot read the exo frame's size: {e}"))
                    .episode(id)
                    .frame(0)
                    .field("exo[0].frames")
            })?,
            // Not stated: the writer takes the first decoded frame's size for every frame.
            (None, FrameSrc::Video { .. }) => (0, 0),
        })
    }
}

/// The key path of the timestamp of `v`'s step `s` in its annotation file.
fn step_field(v: &Video, s: &Step) -> String {
    format!("annotations.{}.Fine-level[{}].Step timestamp", v.key, s.index)
}

/// The sources of a video's frames `frames`, in episode order (see [`frame_source`]).
fn frame_sources(
    files: Option<&FrameFiles>,
    video: &Path,
    frames: &[usize],
    episode: &str,
    field: &str,
) -> Result<Vec<FrameSrc>> {
    frames.iter().enumerate().map(|(t, &i)| frame_source(files, video, i, episode, t, field)).collect()
}

/// The frame files of `root/<name>/`.
fn list_frames(root: &Path, name: &str) -> Result<FrameFiles> {
    let dir = root.join(name);
    let entries = std::fs::read_dir(&dir)
        .map_err(|e| DatasetError::new(&dir, format!("cannot list the extracted frames of `{name}`: {e}")))?;
    let mut files = BTreeMap::new();
    for entry in entries {
        let entry = entry.map_err(|e| DatasetError::io(&dir, e))?;
        let file = entry.file_name();
        let Some((stem, ext)) = file.to_str().and_then(|f| f.rsplit_once('.')) else { continue };
        let image = ["jpg", "jpeg", "png"].iter().any(|e| e.eq_ignore_ascii_case(ext));
        if !image || stem.is_empty() || !stem.bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        let Ok(i) = stem.parse::<usize>() else { continue };
        if let Some(old) = files.insert(i, entry.path()) {
            return Err(DatasetError::new(
                &dir,
                format!("two files for frame {i}: {} and {}", old.display(), file.display()),
            )
            .frame(i));
        }
    }
    Ok(FrameFiles { dir, files })
}

/// The source of frame `i` of a video: its extracted file, or the video itself.
fn frame_source(
    files: Option<&FrameFiles>,
    video: &Path,
    i: usize,
    episode: &str,
    t: usize,
    field: &str,
) -> Result<FrameSrc> {
    let Some(f) = files else { return Ok(FrameSrc::Video { path: video.to_path_buf(), index: i }) };
    match f.files.get(&i) {
        Some(p) => Ok(FrameSrc::File(p.clone())),
        None => Err(DatasetError::new(
            &f.dir,
            format!("the video's frame {i} (file {i:06}.jpg or .png), episode frame {t}, is missing"),
        )
        .episode(episode)
        .frame(t)
        .field(field)),
    }
}

/// Reads and checks the pose file of `ego`.
fn read_track(path: &Path, ego: &Video, min_score: f64) -> Result<Track> {
    let file: PoseFile = read_json(path)?;
    let intrinsics = check_pose_header(path, &file, ego)?;
    let frames = read_pose_frames(path, &file, min_score)?;
    Ok(Track { path: path.to_path_buf(), fps: file.fps, num_frames: file.num_frames, intrinsics, frames })
}

/// Checks the video, frame rate, length, frame size and intrinsics of the pose file `file` of
/// `ego` at `path`: the camera.
fn check_pose_header(path: &Path, file: &PoseFile, ego: &Video) -> Result<Intrinsics> {
    let bad = |field: &str, msg: String| DatasetError::new(path, msg).field(field);
    if video_name(&file.video) != ego.name {
        return Err(bad("video", format!("is `{}`, the file is named for `{}`", file.video, ego.name)));
    }
    if !(file.fps.is_finite() && file.fps > 0.0) {
        return Err(bad("fps", format!("must be a positive number, is {}", file.fps)));
    }
    if file.num_frames == 0 {
        return Err(bad("num_frames", "must be positive".into()));
    }
    let seconds = file.num_frames as f64 / file.fps;
    if (seconds - ego.duration).abs() > TIME_TOLERANCE_S + 1.0 / file.fps {
        return Err(bad(
            "num_frames",
            format!(
                "{} frames at {} fps last {seconds} s, but the annotation's Duration is {} s",
                file.num_frames, file.fps, ego.duration
            ),
        ));
    }
    if file.width == 0 || file.height == 0 {
        return Err(bad("width", format!("the frame size {}×{} is empty", file.width, file.height)));
    }
    let k = &file.intrinsics;
    for (name, v, positive) in
        [("fx", k.fx, true), ("fy", k.fy, true), ("cx", k.cx, false), ("cy", k.cy, false)]
    {
        if !v.is_finite() || (positive && v <= 0.0) {
            let want = if positive { "a positive number" } else { "a finite number" };
            return Err(bad(&format!("intrinsics.{name}"), format!("must be {want}, is {v}")));
        }
    }
    Ok(Intrinsics { fx: k.fx, fy: k.fy, cx: k.cx, cy: k.cy, width: file.width, height: file.height })
}

/// The checked labels of the frames the pose file `file` at `path` lists, by frame number.
fn read_pose_frames(path: &Path, file: &PoseFile, min_score: f64) -> Result<BTreeMap<usize, FrameLabels>> {
    let bad = |field: &str, msg: String| DatasetError::new(path, msg).field(field);
    let mut frames: BTreeMap<usize, FrameLabels> = BTreeMap::new();
    let mut entry_of: BTreeMap<usize, usize> = BTreeMap::new();
    for (fi, fr) in file.frames.iter().enumerate() {
        let at = |field: &str| format!("frames[{fi}]{field}");
        let t = fr.frame;
        if t >= file.num_frames {
            return Err(bad(
                &at(".frame"),
                format!("frame {t} is beyond the video's {} frames", file.num_frames),
            )
            .frame(t));
        }
        if let Some(prev) = entry_of.insert(t, fi) {
            return Err(
                bad(&at(".frame"), format!("frame {t} is listed twice (also frames[{prev}])")).frame(t)
            );
        }
        let mut labels = FrameLabels { pose: [[0.0; 3]; NUM_JOINTS], valid: [false; NUM_JOINTS], low: 0 };
        let mut seen: [Option<usize>; 2] = [None, None];
        for (hi, h) in fr.hands.iter().enumerate() {
            let at = HandAt { path, fi, hi, t };
            read_hand(&at, h, min_score, &mut seen, &mut labels)?;
        }
        frames.insert(t, labels);
    }
    Ok(frames)
}

/// Where a hand is in a pose file: the file, the index of its `frames` entry and of the hand in
/// that entry's `hands`, and the frame number.
struct HandAt<'a> {
    path: &'a Path,
    fi: usize,
    hi: usize,
    t: usize,
}

impl HandAt<'_> {
    /// The error `msg` about the hand's `field` (a key path below the hand), at its frame.
    fn bad(&self, field: &str, msg: String) -> DatasetError {
        DatasetError::new(self.path, msg)
            .field(format!("frames[{}].hands[{}]{field}", self.fi, self.hi))
            .frame(self.t)
    }
}

/// Checks the hand `h` at `at` and writes its joints into `labels`: the joints of a hand below
/// `min_score`, flagged invalid or without a coordinate are invalid zeros. `seen` holds the hand
/// already read for each side of the frame (right, left).
fn read_hand(
    at: &HandAt,
    h: &RawHand,
    min_score: f64,
    seen: &mut [Option<usize>; 2],
    labels: &mut FrameLabels,
) -> Result<()> {
    let (slot, base) = match h.side.trim().to_ascii_lowercase().as_str() {
        "right" => (0, 0),
        "left" => (1, NUM_HAND_JOINTS),
        _ => return Err(at.bad(".side", format!("is `{}`, expected `right` or `left`", h.side))),
    };
    if let Some(prev) = seen[slot].replace(at.hi) {
        return Err(at.bad(".side", format!("a second {} hand (also hands[{prev}])", h.side.trim())));
    }
    if !(0.0..=1.0).contains(&h.score) {
        return Err(at.bad(".score", format!("is {}, expected a confidence in [0, 1]", h.score)));
    }
    if h.joints_mm.len() != NUM_HAND_JOINTS {
        return Err(
            at.bad(".joints_mm", format!("has {} joints, expected {NUM_HAND_JOINTS}", h.joints_mm.len()))
        );
    }
    let flags: Vec<bool> = match &h.joint_valid {
        Some(v) if v.len() != NUM_HAND_JOINTS => {
            return Err(at.bad(".joint_valid", format!("has {} flags, expected {NUM_HAND_JOINTS}", v.len())));
        }
        Some(v) => v.iter().map(|b| b.0).collect(),
        None => vec![true; NUM_HAND_JOINTS],
    };
    let kept = h.score >= min_score;
    if !kept {
        labels.low += 1;
    }
    for (j, c) in h.joints_mm.iter().enumerate() {
        let xyz = joint_mm(at, j, c, flags[j])?;
        let ok = kept && flags[j] && c.iter().all(Option::is_some);
        labels.pose[base + j] = if ok { xyz } else { [0.0; 3] };
        labels.valid[base + j] = ok;
    }
    Ok(())
}

/// The coordinates of joint `j` of the hand at `at`, millimetres; a missing coordinate reads as
/// 0 and is refused unless the joint is flagged invalid (`valid` false).
fn joint_mm(at: &HandAt, j: usize, c: &[Option<f64>; 3], valid: bool) -> Result<[f32; 3]> {
    let mut xyz = [0.0f32; 3];
    for (k, v) in c.iter().enumerate() {
        match v {
            Some(x) if x.is_finite() && (*x as f32).is_finite() => xyz[k] = *x as f32,
            Some(x) => {
                return Err(
                    at.bad(&format!(".joints_mm[{j}][{k}]"), format!("{x} is out of range for millimetres"))
                );
            }
            None if !valid => {}
            None => {
                return Err(at.bad(
                    &format!(".joints_mm[{j}][{k}]"),
                    "is not a number (a bare NaN or Infinity reads as null); a joint without a \
                     coordinate needs joint_valid 0"
                        .to_string(),
                ));
            }
        }
    }
    Ok(xyz)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_prefixes() {
        assert_eq!(parse_prefix("T: stir the water").expect("T"), ("stir the water".to_string(), false));
        assert_eq!(parse_prefix(" F:pour ").expect("F"), ("pour".to_string(), true));
        assert_eq!(parse_prefix("stir: slowly").expect("none"), ("stir: slowly".to_string(), false));
        assert_eq!(parse_prefix("T:").expect("empty"), (String::new(), false));
        assert!(parse_prefix("X: stir").expect_err("X").contains("`X:`"));
    }

    #[test]
    fn keys_lose_a_video_extension_only() {
        assert_eq!(video_name("a_ego.mp4"), "a_ego");
        assert_eq!(video_name("a_ego.MP4"), "a_ego");
        assert_eq!(video_name("a_ego"), "a_ego");
        assert_eq!(video_name("v1.2_ego"), "v1.2_ego");
    }

    #[test]
    fn spans_cover_the_step_and_stay_in_the_video() {
        assert_eq!(span(5.0, 10.8, 30.0, 345), Ok((150, 324)));
        // 8.3 · 30 is 249.00000000000003 and 4.1 · 30 is 122.99999999999999 in floating point; the
        // margin keeps them at frames 249 and 123.
        assert_eq!(span(4.1, 8.3, 30.0, 345), Ok((123, 249)));
        assert_eq!(span(0.5, 5.0, 30.0, 345), Ok((15, 150)));
        assert_eq!(span(6.1, 12.9, 30.0, 426), Ok((183, 387)));
        assert_eq!(span(10.0, 11.5, 30.0, 345), Ok((300, 344)));
        assert_eq!(span(2.0, 2.0, 30.0, 100), Ok((60, 60)));
        assert!(span(12.0, 12.0, 30.0, 345).is_err());
    }
}
