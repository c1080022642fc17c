//! The Ego-Exo4D reader: 3D hand pose of the EgoPose hand benchmark with the atomic action
//! descriptions as instructions, one ego (Aria) view and one exo view per episode.
//!
//! # What is read
//!
//! Under the download root `SRC` (layout in `docs/datasets.md`, from
//! `facebookresearch/Ego4d:ego4d/internal/download/manifest_gen.py` and the loaders of
//! `EGO4D/ego-exo4d-egopose`):
//!
//! - `takes.json`: a list of takes; `take_uid`, `take_name`, `duration_sec`, `capture.cameras[]`
//!   (`cam_id`, `is_ego`: the ego camera is the Aria glasses, e.g. `aria01`; the others are the
//!   exo cameras) and `frame_aligned_videos.<cam>.<stream>.relative_path`.
//! - `annotations/splits.json`: `split_to_take_uids.{train,val}` and `take_uid_to_benchmark`; a
//!   take is used when it is in `train` or `val` and its benchmarks contain `"ego_pose"`
//!   (`handpose/data_preparation/utils/utils.py`). The `test` hand annotations
//!   are private, so the takes of `test` are not read.
//! - `annotations/ego_pose/<split>/hand/{annotation|automatic}/<take_uid>.json` :
//!   a dict frame number → a list holding one object whose `annotation3D` maps a joint name
//!   (`right_wrist`, `left_index_2`, …) to `{x, y, z, num_views_for_3d}` in world coordinates,
//!   metres. A missing joint is an absent key; a frame without `annotation3D` has no annotation.
//! - `annotations/ego_pose/<split>/camera_pose/<take_uid>.json` (the camera-first
//!   layout every loader reads, not the frame-first one of the docs): for the Aria camera a 3×3
//!   `camera_intrinsics` of the undistorted 512×512 image and `camera_extrinsics`, frame → 3×4
//!   world→camera `[R | t]` (metres). The exo entries are not read (their layout is unverified).
//! - `annotations/atomic_descriptions_{train,val}.json` : per take a list of
//!   annotations (one annotator's pass), each with `rejected` and `descriptions[]` of `text` and
//!   `timestamp` (seconds from the start of the take).
//! - Optionally the processed `ego_pose_gt_anno_{train,val}_public.json` of the egopose data
//!   preparation (`handpose/data_preparation/main.py --steps gt_anno`) instead
//!   of the raw hand files ([`Options::processed`]): take → frame → `{right,left}_hand_3d` (21×3,
//!   Aria camera, metres, wrist first, bare `NaN` for an invalid joint, `[]` for an absent hand)
//!   and `{right,left}_hand_valid_3d`. A joint counts when it is flagged valid; the file is read
//!   whole, which suits the manual labels (68K frames) rather than the automatic ones.
//!
//! Every file is parsed into typed records through [`super::json`], so a value of the wrong type,
//! a missing key or an array of the wrong length names the file and its key path
//! (`aria01.camera_extrinsics.3468[0]`); a bare `NaN` reads as `null` and is refused where a number
//! is needed. The values are then checked: frame keys are integers, joint names are known,
//! extrinsics are finite rotations (`‖RᵀR − I‖∞ < 1e-4`, `det R ≈ 1`), intrinsics positive with the
//! principal point inside the image, timestamps finite and not negative, and a requested exo view
//! exists.
//!
//! # Preprocessing (the paper's appendix B) and the choices made here
//!
//! 1. **Undistortion is not done here.** The Aria frames of the hand benchmark are the 512×512
//!    pinhole undistortion (f = 150 px, landscape) of the fisheye RGB stream, which needs the
//!    take's Fisheye624 calibration from its VRS file; this reader does not implement that model.
//!    Give the undistorted frames the egopose data preparation writes (`main.py --steps
//!    raw_image undistorted_image`, `<gt_output_dir>/image/undistorted/<split>/<take_name>/
//!    <frame:06>.jpg`) through [`Options::ego_frames`]; both `<dir>/<take_name>/` and
//!    `<dir>/<split>/<take_name>/` are looked up. Without it the frames are decoded from
//!    `takes/<take_name>/frame_aligned_videos/<aria>_214-1.mp4` (the path `takes.json` gives, else
//!    this default) at the take's frame numbers; that video holds the raw fisheye frames
//!    (1408×1408, and a quarter turn from the landscape view: `main.py` rotates them with
//!    `np.rot90` before undistorting), which the writer refuses against the 512×512 intrinsics,
//!    naming the frame, so that path only serves a video that already holds undistorted,
//!    landscape 512×512 frames.
//! 2. **World → camera.** Each joint goes through the Aria extrinsic of its own frame,
//!    `x_cam = R·x_world + t`, and is stored in millimetres (both the joints and the translation
//!    are multiplied by 1000; the stored per-frame extrinsics are in mm).
//! 3. **Joint order.** Raw joint keys map to the protocol order (`hands::joints`): per hand tip →
//!    base per finger and the wrist last, right 0–20 then left 21–41 (`right_thumb_4` → 0,
//!    `right_index_1` → 7, `right_wrist` → 20); the processed files' wrist-first order goes through
//!    `hands::joints::from_egoexo_order`.
//! 4. **Which joints and hands count.** For manual annotations a joint triangulated from fewer than
//!    3 views (`num_views_for_3d < 3`) is missing, as in the egopose loader (`dataloader.py`); the
//!    automatic annotations have no such check. A hand whose wrist is missing is dropped entirely,
//!    and so is a hand with fewer than [`Options::min_hand_joints`] valid joints (default 10, the
//!    egopose `valid_kpts_num_thresh`). A frame has a valid pose annotation when at least one hand
//!    remains (the egopose rule for keeping a frame); the other hand is then invalid in that frame.
//! 5. **Episodes: atomic descriptions with their window.** Every description of an annotation that
//!    is not rejected is one candidate episode over the take frames `round((ts − 0.5 s)·30)` …
//!    `round((ts + 1.0 s)·30)` ([`Options::before_s`], [`Options::after_s`]), with the description
//!    text as its one instruction over all of its frames. It is kept only when every frame of the
//!    window has a valid pose annotation and an Aria extrinsic: a frame without an extrinsic drops
//!    the episode (`KanokphanL/PCIE_EgoExo4D_Pose` fills such gaps from neighbouring frames, which
//!    would invent a camera pose and the poses expressed in it). A window that starts before
//!    frame 0 or ends after the take's `duration_sec` is dropped. The episode id is
//!    `<take_name>-<annotation index>-<description index>`.
//! 6. **Annotation type and frame rate.** [`Annotations::Automatic`] (the default; the paper uses
//!    the automatic plus manual labels, and a 1.5 s window whose every 30 fps frame is annotated
//!    exists only in the dense automatic labels) gives 30 fps episodes with every frame of the
//!    window required. [`Annotations::Manual`] labels every 3rd frame (10 Hz), but the phase of
//!    that grid (frame number modulo 3) changes inside a take (in the public test file a quarter
//!    of the labelled frames lie off their take's most common phase): each window takes the phase
//!    on which every one of its frames is labelled and valid, preferring the take's most common
//!    phase, then the smallest; a window with no fully labelled phase is dropped. The benchmark is
//!    at 10 fps. The report counts the labelled frames inside kept windows that no episode uses
//!    (off the phase chosen). [`Options::step`] sets another grid.
//! 7. **One exo view per take**, drawn with the seed among the take's non-ego cameras (those with a
//!    frame-aligned video where `takes.json` lists them), or the one [`Options::exo_view`] names.
//!    The frame-aligned videos share frame indices, so the exo view has the ego frame numbers and
//!    an identity alignment. Its intrinsics and extrinsic are left out (the exo entries of the
//!    camera-pose files are unverified).
//! 8. **Splits.** The take's split from `splits.json` (`train`, `val`); the public test hand labels
//!    are private, so test is a seeded half of the val *takes* ([`super::seeded_half`] over the
//!    uids of the val takes with descriptions, before any filter, so a take's split does not
//!    depend on which candidates the filters drop): every episode of a take is in one split, and
//!    overlapping windows of one take never land in both val and test. The report counts the
//!    takes per split.
//!
//! The report counts per split the candidates and the episodes kept, why each dropped candidate
//! was dropped, and what the per-frame filters removed (joints seen in fewer than 3 views, null
//! coordinates, hands without a wrist or with too few joints, labelled frames of kept windows off
//! their phase).
//!
//! Frames come from the extracted directories when given: a take without its directory is dropped
//! with a reason (a download often covers only some takes), but a missing frame file of a kept
//! episode inside an existing directory is an error naming the episode, the frame and the file.
//! A take whose frame-aligned video is missing is dropped likewise.

use super::frames::FrameSrc;
use super::json::{LooseBool, nan_hint, read_json};
use super::{Draft, ExoDraft, Prepared, ReadSummary, Report, seeded_half};
use crate::error::{DatasetError, Result};
use crate::format::{Alignment, Instruction};
use hands::joints::{from_egoexo_order, index_of_egoexo_key};
use hands::{Hand, Intrinsics, NUM_HAND_JOINTS, NUM_JOINTS, Pose, Rigid, Validity};
use serde::Deserialize;
use serde::de::DeserializeOwned;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use util::rng::{SplitMix64, fnv1a};

/// The benchmark name written into the manifest.
pub const BENCHMARK: &str = "egoexo4d";
/// Frame rate of the frame-aligned videos and of the frame numbers of every annotation.
pub const SOURCE_FPS: f64 = 30.0;
/// Width and height of the undistorted Aria image the camera-pose intrinsics belong to.
pub const UNDISTORTED_SIZE: u32 = 512;
/// Manual joints triangulated from fewer views than this are missing.
pub const MIN_VIEWS_FOR_3D: f64 = 3.0;

/// Which hand annotations to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Annotations {
    /// `hand/annotation/`: manual labels, every 3rd frame (10 Hz).
    Manual,
    /// `hand/automatic/`: the automatic labels.
    #[default]
    Automatic,
}

impl Annotations {
    /// The directory under `annotations/ego_pose/<split>/hand/`.
    pub fn dir_name(self) -> &'static str {
        match self {
            Annotations::Manual => "annotation",
            Annotations::Automatic => "automatic",
        }
    }

    /// The frame grid of the labels, in 30 fps frames: 3 for manual, 1 for automatic.
    pub fn default_step(self) -> usize {
        match self {
            Annotations::Manual => 3,
            Annotations::Automatic => 1,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Annotations::Manual => "manual",
            Annotations::Automatic => "automatic",
        }
    }
}

/// Options of [`read`].
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Manual or automatic hand labels.
    pub annotations: Annotations,
    /// Seed of the exo view choice and of the val/test half.
    pub seed: u64,
    /// The exo camera of every take (e.g. `cam01`); `None` draws one per take with the seed.
    pub exo_view: Option<String>,
    /// Seconds of the window before a description's timestamp.
    pub before_s: f64,
    /// Seconds of the window after a description's timestamp.
    pub after_s: f64,
    /// Directory of extracted, undistorted ego frames `<dir>/[<split>/]<take_name>/<frame:06>.jpg`
    /// (or `.png`); `None` decodes the frame-aligned Aria video.
    pub ego_frames: Option<PathBuf>,
    /// Directory of extracted exo frames `<dir>/[<split>/]<take_name>/<cam>/<frame:06>.jpg`;
    /// `None` decodes the camera's frame-aligned video.
    pub exo_frames: Option<PathBuf>,
    /// Size (width, height) of the exo frames; `None` reads it from the first extracted frame, and
    /// leaves it unstated for a video (every frame must then have the size of the first).
    pub exo_size: Option<(u32, u32)>,
    /// Episodes with fewer frames are dropped.
    pub min_frames: usize,
    /// A hand with fewer valid joints (wrist included) is dropped from its frame.
    pub min_hand_joints: usize,
    /// The label grid in 30 fps frames; `None` takes [`Annotations::default_step`]. The
    /// benchmark's frame rate is `30 / step`.
    pub step: Option<usize>,
    /// A directory holding the processed `ego_pose_gt_anno_{train,val}_public.json`, read instead
    /// of the raw hand files (the camera-pose files still give the extrinsics).
    pub processed: Option<PathBuf>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            annotations: Annotations::Automatic,
            seed: 0,
            exo_view: None,
            before_s: 0.5,
            after_s: 1.0,
            ego_frames: None,
            exo_frames: None,
            exo_size: None,
            min_frames: 1,
            min_hand_joints: 10,
            step: None,
            processed: None,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The files' records.

#[derive(Deserialize)]
struct TakeEntry {
    take_uid: String,
    take_name: String,
    #[serde(default)]
    duration_sec: Option<f64>,
    #[serde(default)]
    capture: Option<Capture>,
    #[serde(default)]
    frame_aligned_videos: Option<BTreeMap<String, serde_json::Value>>,
}

#[derive(Deserialize)]
struct Capture {
    #[serde(default)]
    cameras: Vec<CameraEntry>,
}

#[derive(Deserialize)]
struct CameraEntry {
    cam_id: String,
    #[serde(default)]
    is_ego: Option<LooseBool>,
}

#[derive(Deserialize)]
struct Stream {
    relative_path: String,
}

#[derive(Deserialize)]
struct SplitsFile {
    split_to_take_uids: BTreeMap<String, Vec<String>>,
    #[serde(default)]
    take_uid_to_benchmark: BTreeMap<String, Vec<String>>,
}

#[derive(Deserialize)]
struct AtomicFile {
    annotations: BTreeMap<String, Vec<AtomicAnnotation>>,
}

#[derive(Deserialize)]
struct AtomicAnnotation {
    #[serde(default)]
    rejected: Option<LooseBool>,
    #[serde(default)]
    descriptions: Vec<Description>,
}

#[derive(Deserialize)]
struct Description {
    text: String,
    timestamp: f64,
}

#[derive(Deserialize)]
struct HandFrame {
    #[serde(default, rename = "annotation3D")]
    annotation_3d: Option<BTreeMap<String, Joint3d>>,
}

#[derive(Deserialize)]
struct Joint3d {
    #[serde(deserialize_with = "nullable")]
    x: Option<f64>,
    #[serde(deserialize_with = "nullable")]
    y: Option<f64>,
    #[serde(deserialize_with = "nullable")]
    z: Option<f64>,
    #[serde(default)]
    num_views_for_3d: Option<f64>,
}

/// A required key whose value may be `null` (a `NaN` token).
fn nullable<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Option<f64>, D::Error> {
    Option::<f64>::deserialize(d)
}

#[derive(Deserialize)]
struct AriaPose {
    camera_intrinsics: [[f64; 3]; 3],
    camera_extrinsics: BTreeMap<String, [[f64; 4]; 3]>,
}

/// One frame of a processed file. The 3D fields are optional only so that a file of another
/// kind (the boxes-only public test file) is recognised and named instead of failing on a key.
#[derive(Deserialize)]
struct ProcessedFrame {
    right_hand_3d: Option<Vec<[Option<f64>; 3]>>,
    right_hand_valid_3d: Option<Vec<LooseBool>>,
    left_hand_3d: Option<Vec<[Option<f64>; 3]>>,
    left_hand_valid_3d: Option<Vec<LooseBool>>,
    right_hand_bbox: Option<serde::de::IgnoredAny>,
    left_hand_bbox: Option<serde::de::IgnoredAny>,
}

/// One hand of a processed frame: its side, coordinates and validity flags.
type HandLabels<'a> = (&'static str, &'a [[Option<f64>; 3]], &'a [LooseBool]);

/// The 3D fields of `fr` (frame `field` of the processed file `path`), or an error that says
/// what kind of file it is when they are missing.
fn processed_hands<'a>(path: &Path, field: &str, fr: &'a ProcessedFrame) -> Result<[HandLabels<'a>; 2]> {
    let boxes = fr.right_hand_bbox.is_some() || fr.left_hand_bbox.is_some();
    let hand = |side: &'static str,
                coords: &'a Option<Vec<[Option<f64>; 3]>>,
                flags: &'a Option<Vec<LooseBool>>| {
        match (coords, flags) {
            (Some(c), Some(f)) => Ok((side, c.as_slice(), f.as_slice())),
            (None, _) if boxes => Err(DatasetError::new(
                path,
                format!(
                    "this file holds 2D hand boxes only (`{side}_hand_bbox`, no `{side}_hand_3d`), like the public \
                     test file `ego_pose_gt_anno_test_public.json`, whose 3D poses are not published; \
                     --processed needs `ego_pose_gt_anno_{{train,val}}_public.json`, which have \
                     `{{right,left}}_hand_3d`"
                ),
            )
            .field(format!("{field}.{side}_hand_3d"))),
            (None, _) => Err(DatasetError::new(
                path,
                format!(
                    "missing `{side}_hand_3d`: not a processed Ego-Exo4D hand file (take → frame → \
                     `{{right,left}}_hand_3d`, `{{right,left}}_hand_valid_3d`); raw hand files go in \
                     the download's `annotations/ego_pose/<split>/hand/`, without --processed"
                ),
            )
            .field(format!("{field}.{side}_hand_3d"))),
            (Some(_), None) => Err(DatasetError::new(path, format!("`{side}_hand_3d` without `{side}_hand_valid_3d`"))
                .field(format!("{field}.{side}_hand_valid_3d"))),
        }
    };
    Ok([
        hand("right", &fr.right_hand_3d, &fr.right_hand_valid_3d)?,
        hand("left", &fr.left_hand_3d, &fr.left_hand_valid_3d)?,
    ])
}

// ---------------------------------------------------------------------------------------------
// Parsing helpers.

/// `prefix` followed by a key path of serde_path_to_error.
fn join_path(prefix: &str, sub: &str) -> String {
    if sub.is_empty() || sub == "." {
        prefix.to_string()
    } else if prefix.is_empty() {
        sub.to_string()
    } else if sub.starts_with('[') {
        format!("{prefix}{sub}")
    } else {
        format!("{prefix}.{sub}")
    }
}

/// Deserialises a part of a file (`prefix` is its key path there) into a typed record.
fn from_value<T: DeserializeOwned>(file: &Path, prefix: &str, v: serde_json::Value) -> Result<T> {
    serde_path_to_error::deserialize(v).map_err(|e| {
        let key = join_path(prefix, &e.path().to_string());
        let inner = e.into_inner();
        let err = DatasetError::new(file, format!("invalid value: {inner}"));
        nan_hint(if key.is_empty() { err } else { err.field(key) })
    })
}

fn frame_number(file: &Path, field: &str, key: &str) -> Result<usize> {
    key.trim().parse::<usize>().map_err(|_| {
        DatasetError::new(file, format!("frame key `{key}` is not a non-negative integer frame number"))
            .field(field)
    })
}

// ---------------------------------------------------------------------------------------------
// One take.

/// A take as the reader uses it.
struct Take {
    uid: String,
    name: String,
    /// Index in `takes.json`, for error paths.
    index: usize,
    duration: Option<f64>,
    ego_cam: String,
    /// Non-ego cameras, sorted.
    exo_cams: Vec<String>,
    videos: BTreeMap<String, serde_json::Value>,
}

/// One frame's joints in world coordinates (mm, protocol order) and their validity.
type WorldPose = (Box<[[f64; 3]; NUM_JOINTS]>, Validity);

/// The hand labels of one take: frames with a valid pose (world, mm) and the label grid.
struct HandTrack {
    frames: BTreeMap<usize, WorldPose>,
    /// The residue modulo the step that most labelled frames share.
    residue: usize,
}

/// The Aria camera of one take: intrinsics and per-frame world→camera (mm).
struct CameraTrack {
    intrinsics: Intrinsics,
    extrinsics: BTreeMap<usize, Rigid>,
}

/// Where a camera's frames of one take come from.
#[derive(Clone)]
enum Source {
    Dir(PathBuf),
    Video(PathBuf),
}

/// Counts shared by the per-frame filters.
#[derive(Default)]
struct Tally {
    views: u64,
    null_coords: u64,
    no_wrist: u64,
    few_joints: u64,
    off_phase: u64,
    several_objects: u64,
    empty_frames: u64,
}

impl Tally {
    fn into_report(self, report: &mut Report, opts: &Options, step: usize) {
        let mut put = |k: String, n: u64| {
            if n > 0 {
                report.count(k, n);
            }
        };
        put("hand joints dropped: num_views_for_3d < 3".into(), self.views);
        put("hand joints dropped: null or NaN coordinate".into(), self.null_coords);
        put("hands dropped: wrist missing".into(), self.no_wrist);
        put(format!("hands dropped: fewer than {} valid joints", opts.min_hand_joints), self.few_joints);
        put(
            format!(
                "labelled frames inside a kept episode's window but off its {step}-frame phase (not used)"
            ),
            self.off_phase,
        );
        put("labelled frames with several annotation objects (the first used)".into(), self.several_objects);
        put("labelled frames without any 3D joint".into(), self.empty_frames);
    }
}

/// Keeps a hand only when its wrist is valid and it has enough valid joints; returns whether any
/// hand remains.
fn filter_hands(valid: &mut Validity, min_joints: usize, tally: &mut Tally) -> bool {
    let mut any = false;
    for hand in Hand::BOTH {
        let joints = hand.joints();
        let n = valid[joints.clone()].iter().filter(|v| **v).count();
        if n == 0 {
            continue;
        }
        if !valid[hand.wrist()] {
            tally.no_wrist += 1;
            valid[joints].iter_mut().for_each(|v| *v = false);
        } else if n < min_joints {
            tally.few_joints += 1;
            valid[joints].iter_mut().for_each(|v| *v = false);
        } else {
            any = true;
        }
    }
    any
}

/// The frames of the window `first..=last` on the label grid of `step` frames: on the phase
/// (residue modulo `step`) whose every frame in the window is labelled, preferring the take's
/// majority phase `residue`, then the smallest; when no phase is fully labelled, the majority
/// phase (the caller then drops the window and says why). Manual Ego-Exo4D labels change phase
/// inside a take (a run of frames every third frame on one phase, the next run on another), so
/// the phase is chosen per window, not per take.
fn window_frames(
    first: usize,
    last: usize,
    step: usize,
    residue: usize,
    labelled: impl Fn(usize) -> bool,
) -> Vec<usize> {
    let on = |r: usize| -> Vec<usize> { (first..=last).filter(|f| f % step == r).collect() };
    std::iter::once(residue)
        .chain((0..step).filter(|&r| r != residue))
        .map(on)
        .find(|fr| !fr.is_empty() && fr.iter().all(|&f| labelled(f)))
        .unwrap_or_else(|| on(residue))
}

/// The residue modulo `step` that most of `frames` share (the smallest on a tie).
fn grid_residue(frames: impl Iterator<Item = usize>, step: usize) -> usize {
    let mut n = vec![0usize; step];
    for f in frames {
        n[f % step] += 1;
    }
    let best = n.iter().copied().max().unwrap_or(0);
    n.iter().position(|c| *c == best).unwrap_or(0)
}

fn read_hand_file(path: &Path, opts: &Options, step: usize, tally: &mut Tally) -> Result<HandTrack> {
    let raw: BTreeMap<String, Vec<HandFrame>> = read_json(path)?;
    let mut keyed = Vec::with_capacity(raw.len());
    for (key, objects) in raw {
        let f = frame_number(path, &key, &key)?;
        keyed.push((f, key, objects));
    }
    let residue = grid_residue(keyed.iter().map(|k| k.0), step);
    let mut frames = BTreeMap::new();
    for (f, key, objects) in keyed {
        if objects.len() > 1 {
            tally.several_objects += 1;
        }
        let Some(joints) = objects.into_iter().next().and_then(|o| o.annotation_3d) else {
            tally.empty_frames += 1;
            continue;
        };
        if joints.is_empty() {
            tally.empty_frames += 1;
            continue;
        }
        let mut world = Box::new([[0.0f64; 3]; NUM_JOINTS]);
        let mut valid: Validity = [false; NUM_JOINTS];
        for (name, j) in &joints {
            let field = format!("{key}[0].annotation3D.{name}");
            let idx = index_of_egoexo_key(name).ok_or_else(|| {
                DatasetError::new(
                    path,
                    format!(
                        "unknown joint `{name}` (expected left_ or right_, then wrist or \
                         thumb|index|middle|ring|pinky_1..4)"
                    ),
                )
                .field(field.as_str())
            })?;
            if opts.annotations == Annotations::Manual {
                let views = j.num_views_for_3d.ok_or_else(|| {
                    DatasetError::new(
                        path,
                        "a manual joint needs `num_views_for_3d`; automatic labels have none \
                         (is this an automatic file? they are read with --annotations automatic)",
                    )
                    .field(format!("{field}.num_views_for_3d"))
                })?;
                if views < MIN_VIEWS_FOR_3D {
                    tally.views += 1;
                    continue;
                }
            }
            let (Some(x), Some(y), Some(z)) = (j.x, j.y, j.z) else {
                tally.null_coords += 1;
                continue;
            };
            if ![x, y, z].iter().all(|v| v.is_finite()) {
                tally.null_coords += 1;
                continue;
            }
            world[idx] = [x * 1000.0, y * 1000.0, z * 1000.0];
            valid[idx] = true;
        }
        if filter_hands(&mut valid, opts.min_hand_joints, tally) {
            frames.insert(f, (world, valid));
        }
    }
    Ok(HandTrack { frames, residue })
}

/// The processed files of the egopose preparation, one per split, read on first use: take uid →
/// frame → pose in the Aria camera (mm, protocol order) and validity.
type ProcessedTake = BTreeMap<usize, (Pose, Validity)>;

fn read_processed(path: &Path, opts: &Options, tally: &mut Tally) -> Result<BTreeMap<String, ProcessedTake>> {
    let raw: BTreeMap<String, BTreeMap<String, ProcessedFrame>> = read_json(path)?;
    let mut out = BTreeMap::new();
    for (uid, frames) in raw {
        let mut take = BTreeMap::new();
        for (key, fr) in frames {
            let field = format!("{uid}.{key}");
            let f = frame_number(path, &field, &key)?;
            let mut ee: [[f64; 3]; NUM_JOINTS] = [[0.0; 3]; NUM_JOINTS];
            let mut ee_valid = [false; NUM_JOINTS];
            let hands = processed_hands(path, &field, &fr)?;
            for (h, (side, coords, flags)) in hands.into_iter().enumerate() {
                if coords.is_empty() {
                    continue;
                }
                if coords.len() != NUM_HAND_JOINTS {
                    return Err(DatasetError::new(
                        path,
                        format!("{} joints; a hand has 21, or none (`[]`)", coords.len()),
                    )
                    .field(format!("{field}.{side}_hand_3d")));
                }
                if flags.len() != NUM_HAND_JOINTS {
                    return Err(DatasetError::new(
                        path,
                        format!("{} flags for the 21 joints of `{side}_hand_3d`", flags.len()),
                    )
                    .field(format!("{field}.{side}_hand_valid_3d")));
                }
                for k in 0..NUM_HAND_JOINTS {
                    let j = h * NUM_HAND_JOINTS + k;
                    match coords[k] {
                        [Some(x), Some(y), Some(z)] if flags[k].0 => {
                            ee[j] = [x * 1000.0, y * 1000.0, z * 1000.0];
                            ee_valid[j] = true;
                        }
                        [Some(_), Some(_), Some(_)] => {}
                        _ if flags[k].0 => {
                            return Err(DatasetError::new(
                                path,
                                "a joint flagged valid has a NaN or null coordinate",
                            )
                            .field(format!("{field}.{side}_hand_3d[{k}]")));
                        }
                        _ => tally.null_coords += 1,
                    }
                }
            }
            let cam = from_egoexo_order(&ee);
            let mut valid = from_egoexo_order(&ee_valid);
            if filter_hands(&mut valid, opts.min_hand_joints, tally) {
                let pose: Pose = std::array::from_fn(|j| {
                    if valid[j] { [cam[j][0] as f32, cam[j][1] as f32, cam[j][2] as f32] } else { [0.0; 3] }
                });
                take.insert(f, (pose, valid));
            }
        }
        out.insert(uid, take);
    }
    Ok(out)
}

fn read_camera_file(path: &Path, cam: &str) -> Result<CameraTrack> {
    let mut top: BTreeMap<String, serde_json::Value> = read_json(path)?;
    let entry = top.remove(cam).ok_or_else(|| {
        let have: Vec<&String> = top.keys().filter(|k| k.as_str() != "metadata").collect();
        DatasetError::new(path, format!("no entry for the take's ego camera `{cam}` (entries: {have:?})"))
            .field(cam)
    })?;
    let pose: AriaPose = from_value(path, cam, entry)?;
    let k = pose.camera_intrinsics;
    let kfield = format!("{cam}.camera_intrinsics");
    let size = UNDISTORTED_SIZE as f64;
    if !(k.iter().flatten().all(|v| v.is_finite()) && k[0][0] > 0.0 && k[1][1] > 0.0) {
        return Err(DatasetError::new(
            path,
            format!("focal lengths must be positive and finite, the matrix is {k:?}"),
        )
        .field(kfield));
    }
    if k[0][1].abs() > 1e-9 || k[1][0].abs() > 1e-9 || k[2] != [0.0, 0.0, 1.0] {
        return Err(DatasetError::new(
            path,
            format!("not a pinhole matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]: {k:?}"),
        )
        .field(kfield));
    }
    if !(0.0..size).contains(&k[0][2]) || !(0.0..size).contains(&k[1][2]) {
        return Err(DatasetError::new(
            path,
            format!(
                "principal point ({}, {}) lies outside the {UNDISTORTED_SIZE}×{UNDISTORTED_SIZE} \
                 undistorted Aria image",
                k[0][2], k[1][2]
            ),
        )
        .field(kfield));
    }
    let intrinsics = Intrinsics {
        fx: k[0][0],
        fy: k[1][1],
        cx: k[0][2],
        cy: k[1][2],
        width: UNDISTORTED_SIZE,
        height: UNDISTORTED_SIZE,
    };
    let mut extrinsics = BTreeMap::new();
    for (key, m) in pose.camera_extrinsics {
        let field = format!("{cam}.camera_extrinsics.{key}");
        let f = frame_number(path, &field, &key)?;
        if !m.iter().flatten().all(|v| v.is_finite()) {
            return Err(DatasetError::new(path, "extrinsic has a non-finite entry").field(field));
        }
        let err = Rigid::from_3x4(&m).orthonormality_error();
        if err >= 1e-4 {
            return Err(DatasetError::new(
                path,
                format!("rotation part is not a rotation (‖RᵀR − I‖∞ or |det R − 1| = {err:.3e})"),
            )
            .field(field));
        }
        let mut mm = m;
        for row in &mut mm {
            row[3] *= 1000.0;
        }
        extrinsics.insert(f, Rigid::from_3x4(&mm));
    }
    Ok(CameraTrack { intrinsics, extrinsics })
}

fn read_takes(path: &Path) -> Result<BTreeMap<String, Take>> {
    let raw: Vec<TakeEntry> = read_json(path)?;
    let mut out = BTreeMap::new();
    for (i, t) in raw.into_iter().enumerate() {
        let cameras = t.capture.map(|c| c.cameras).unwrap_or_default();
        let mut ego: Vec<String> =
            cameras.iter().filter(|c| c.is_ego.is_some_and(|b| b.0)).map(|c| c.cam_id.clone()).collect();
        if ego.len() > 1 {
            let aria: Vec<String> =
                ego.iter().filter(|c| c.to_ascii_lowercase().contains("aria")).cloned().collect();
            if !aria.is_empty() {
                ego = aria;
            }
        }
        ego.sort();
        let videos = t.frame_aligned_videos.unwrap_or_default();
        let mut exo: Vec<String> = cameras
            .iter()
            .filter(|c| !c.is_ego.is_some_and(|b| b.0))
            .map(|c| c.cam_id.clone())
            .filter(|c| videos.is_empty() || videos.contains_key(c))
            .collect();
        exo.sort();
        exo.dedup();
        let take = Take {
            uid: t.take_uid.clone(),
            name: t.take_name,
            index: i,
            duration: t.duration_sec,
            ego_cam: ego.into_iter().next().unwrap_or_default(),
            exo_cams: exo,
            videos,
        };
        if out.insert(t.take_uid.clone(), take).is_some() {
            return Err(DatasetError::new(path, format!("take `{}` is listed twice", t.take_uid))
                .field(format!("[{i}].take_uid")));
        }
    }
    Ok(out)
}

/// The video of `cam` that `takes.json` names (`frame_aligned_videos.<cam>.<stream>`), else
/// `default` under the take's `frame_aligned_videos/`.
fn video_path(
    src: &Path,
    takes_json: &Path,
    take: &Take,
    cam: &str,
    stream: &str,
    default: &str,
) -> Result<PathBuf> {
    let dir = src.join("takes").join(&take.name);
    let Some(entry) = take.videos.get(cam) else {
        return Ok(dir.join("frame_aligned_videos").join(default));
    };
    let prefix = format!("[{}].frame_aligned_videos.{cam}", take.index);
    let mut streams: BTreeMap<String, serde_json::Value> = from_value(takes_json, &prefix, entry.clone())?;
    let key =
        if streams.contains_key(stream) { Some(stream.to_string()) } else { streams.keys().next().cloned() };
    let Some((key, value)) = key.and_then(|k| streams.remove_entry(&k)) else {
        return Ok(dir.join("frame_aligned_videos").join(default));
    };
    let s: Stream = from_value(takes_json, &format!("{prefix}.{key}"), value)?;
    Ok(dir.join(s.relative_path))
}

/// The first of `<dir>/<take_name>/<sub>` and `<dir>/<split>/<take_name>/<sub>` that exists.
fn frame_dir(dir: &Path, split: &str, take: &str, sub: &str) -> Option<PathBuf> {
    [dir.join(take).join(sub), dir.join(split).join(take).join(sub)].into_iter().find(|d| d.is_dir())
}

/// The extracted frame `f` in `dir`, as `.jpg`, `.jpeg` or `.png`.
fn frame_file(dir: &Path, f: usize) -> Option<PathBuf> {
    ["jpg", "jpeg", "png"].iter().map(|e| dir.join(format!("{f:06}.{e}"))).find(|p| p.is_file())
}

/// One candidate description.
struct Candidate {
    id: String,
    split: String,
    rejected: bool,
    text: String,
    timestamp: f64,
}

/// Everything one take's episodes need, read on first use.
struct TakeData {
    hands: std::result::Result<TakeHands, &'static str>,
    cams: std::result::Result<CameraTrack, &'static str>,
    ego: std::result::Result<Source, &'static str>,
    exo_cam: String,
    exo: std::result::Result<Source, &'static str>,
    exo_size: Option<(u32, u32)>,
    /// Take frames of the episodes kept so far.
    used: BTreeSet<usize>,
    /// Labelled take frames inside the windows of the episodes kept so far.
    covered: BTreeSet<usize>,
}

enum TakeHands {
    Raw(HandTrack),
    Processed(ProcessedTake),
}

impl TakeHands {
    fn residue(&self, step: usize) -> usize {
        match self {
            TakeHands::Raw(h) => h.residue,
            TakeHands::Processed(p) => grid_residue(p.keys().copied(), step),
        }
    }

    fn has(&self, f: usize) -> bool {
        match self {
            TakeHands::Raw(h) => h.frames.contains_key(&f),
            TakeHands::Processed(p) => p.contains_key(&f),
        }
    }

    /// The pose of frame `f` in the camera `cam` (world → camera for raw labels; processed labels
    /// are in the camera already).
    fn pose(&self, f: usize, cam: &Rigid) -> Option<(Pose, Validity)> {
        match self {
            TakeHands::Raw(h) => {
                let (world, valid) = h.frames.get(&f)?;
                let pose: Pose = std::array::from_fn(|j| {
                    if valid[j] {
                        let p = cam.apply(world[j]);
                        [p[0] as f32, p[1] as f32, p[2] as f32]
                    } else {
                        [0.0; 3]
                    }
                });
                Some((pose, *valid))
            }
            TakeHands::Processed(p) => p.get(&f).copied(),
        }
    }
}

fn check_options(src: &Path, opts: &Options) -> Result<usize> {
    let bad = |field: &str, msg: String| Err(DatasetError::new(src, msg).field(field));
    for (name, v) in [("before_s", opts.before_s), ("after_s", opts.after_s)] {
        if !(v.is_finite() && v >= 0.0) {
            return bad(name, format!("must be a finite number of seconds ≥ 0, is {v}"));
        }
    }
    let step = opts.step.unwrap_or(opts.annotations.default_step());
    if step == 0 || 30 % step != 0 {
        return bad("step", format!("{step} must divide 30 (the frame-aligned videos' rate)"));
    }
    if let Some((w, h)) = opts.exo_size
        && (w == 0 || h == 0)
    {
        return bad("exo_size", format!("{w}×{h} is not an image size"));
    }
    Ok(step)
}

/// Reads the Ego-Exo4D hand benchmark under `src` into draft episodes (see the module docs), in
/// id order (all in memory; `prepare` streams them with [`read_into`]).
pub fn read(src: &Path, opts: &Options) -> Result<Prepared> {
    let mut p = Prepared::collect(|sink| read_into(src, opts, sink))?;
    p.drafts.sort_by(|a, b| a.id.cmp(&b.id));
    Ok(p)
}

/// The episodes' frame rate with these options (the source's 30 fps over `--step`).
pub fn output_fps(src: &Path, opts: &Options) -> Result<f64> {
    Ok(SOURCE_FPS / check_options(src, opts)? as f64)
}

/// Reads the Ego-Exo4D hand benchmark under `src`, one take at a time, handing each draft
/// episode to `sink` as soon as its take is read: memory holds one take's annotation and camera
/// poses (and, with `--processed`, the processed file), not the benchmark's episodes.
pub fn read_into(
    src: &Path,
    opts: &Options,
    sink: &mut dyn FnMut(Draft) -> Result<()>,
) -> Result<ReadSummary> {
    let step = check_options(src, opts)?;
    let fps = SOURCE_FPS / step as f64;
    let mut report = Report::new(BENCHMARK);
    let mut tally = Tally::default();

    let takes_path = src.join("takes.json");
    let splits_path = src.join("annotations").join("splits.json");
    let takes = read_takes(&takes_path)?;
    let splits: SplitsFile = read_json(&splits_path)?;
    let used = hand_takes(&takes, &splits, &takes_path, &splits_path)?;
    let atomic = read_atomic(src)?;
    let used_uids: BTreeSet<&str> = used.iter().map(|(t, _)| t.uid.as_str()).collect();
    let outside: usize = atomic
        .iter()
        .filter(|(uid, _)| !used_uids.contains(uid.as_str()))
        .map(|(_, (_, anns))| anns.iter().map(|a| a.descriptions.len()).sum::<usize>())
        .sum();
    if outside > 0 {
        report.count(
            "atomic descriptions of takes outside the ego-pose train/val splits (not candidates)",
            outside as u64,
        );
    }
    let (per_take, undescribed) = candidates(&used, &atomic, &takes_path, opts.seed)?;

    let mut processed: BTreeMap<&'static str, BTreeMap<String, ProcessedTake>> = BTreeMap::new();
    let mut takes_read = 0u64;
    for (take, split, cands) in per_take {
        // `expected` counts a test candidate under val, its source, as every reader does.
        for _ in &cands {
            report.expect(split);
        }
        let goes_to = cands.first().map_or(split, |c| c.split.as_str());
        report.count(format!("takes with descriptions, {goes_to}"), 1);
        if cands.iter().all(|c| c.rejected) {
            cands.iter().for_each(|_| report.drop("rejected annotation"));
            continue;
        }
        if take.ego_cam.is_empty() {
            return Err(DatasetError::new(
                &takes_path,
                format!("take `{}` has no ego camera (`is_ego: true`)", take.uid),
            )
            .field(format!("[{}].capture.cameras", take.index)));
        }
        let mut data = load_take(src, &takes_path, take, split, opts, step, &mut processed, &mut tally)?;
        takes_read += 1;
        for c in cands {
            match episode(take, &c, &mut data, opts, step)? {
                Ok(d) => sink(d)?,
                Err(why) => report.drop(why),
            }
        }
        tally.off_phase += data.covered.difference(&data.used).count() as u64;
    }
    report.count("takes read", takes_read);
    if undescribed > 0 {
        report.count("ego-pose takes without atomic descriptions", undescribed);
    }
    tally.into_report(&mut report, opts, step);
    let source = source_record(src, opts, step);
    Ok(ReadSummary { benchmark: BENCHMARK.into(), fps, report, source })
}

/// The takes of the hand benchmark, in split order: those of `train` and `val` whose benchmarks
/// include `ego_pose`. A take missing from `takes.json`, or listed in both splits, is an error.
fn hand_takes<'t>(
    takes: &'t BTreeMap<String, Take>,
    splits: &SplitsFile,
    takes_path: &Path,
    splits_path: &Path,
) -> Result<Vec<(&'t Take, &'static str)>> {
    let mut used: Vec<(&Take, &'static str)> = Vec::new();
    let mut seen: BTreeMap<&str, &str> = BTreeMap::new();
    for split in ["train", "val"] {
        let Some(uids) = splits.split_to_take_uids.get(split) else { continue };
        for (i, uid) in uids.iter().enumerate() {
            let ego_pose =
                splits.take_uid_to_benchmark.get(uid).is_some_and(|b| b.iter().any(|x| x == "ego_pose"));
            if !ego_pose {
                continue;
            }
            let field = format!("split_to_take_uids.{split}[{i}]");
            let take = takes.get(uid).ok_or_else(|| {
                DatasetError::new(splits_path, format!("take `{uid}` is not in {}", takes_path.display()))
                    .field(&field)
            })?;
            if let Some(other) = seen.insert(uid.as_str(), split) {
                return Err(DatasetError::new(
                    splits_path,
                    format!("take `{uid}` is listed in both `{other}` and `{split}`"),
                )
                .field(field));
            }
            used.push((take, split));
        }
    }
    Ok(used)
}

/// The atomic descriptions of both splits by take uid, with the file each came from. A take
/// described in both files is an error.
fn read_atomic(src: &Path) -> Result<BTreeMap<String, (PathBuf, Vec<AtomicAnnotation>)>> {
    let mut atomic: BTreeMap<String, (PathBuf, Vec<AtomicAnnotation>)> = BTreeMap::new();
    for split in ["train", "val"] {
        let path = src.join("annotations").join(format!("atomic_descriptions_{split}.json"));
        let file: AtomicFile = read_json(&path)?;
        for (uid, anns) in file.annotations {
            if atomic.contains_key(&uid) {
                return Err(DatasetError::new(
                    &path,
                    format!("take `{uid}` also has atomic descriptions in the other split's file"),
                )
                .field(format!("annotations.{uid}")));
            }
            atomic.insert(uid, (path.clone(), anns));
        }
    }
    Ok(atomic)
}

/// Each used take with descriptions: the take, its split and its candidates.
type PerTake<'t> = Vec<(&'t Take, &'static str, Vec<Candidate>)>;

/// The candidate episodes of each used take — one per atomic description — with a seeded half
/// of the val candidates moved to test; and the number of used takes without descriptions.
fn candidates<'t>(
    used: &[(&'t Take, &'static str)],
    atomic: &BTreeMap<String, (PathBuf, Vec<AtomicAnnotation>)>,
    takes_path: &Path,
    seed: u64,
) -> Result<(PerTake<'t>, u64)> {
    let mut per_take: PerTake<'t> = Vec::new();
    let mut ids = BTreeSet::new();
    let mut val_takes = Vec::new();
    let mut undescribed = 0u64;
    for &(take, split) in used {
        let Some((path, anns)) = atomic.get(&take.uid) else {
            undescribed += 1;
            continue;
        };
        if take.name.is_empty() || take.name.contains(['/', '\\']) || take.name.starts_with('.') {
            return Err(DatasetError::new(
                takes_path,
                format!("take name `{}` is not a plain directory name", take.name),
            )
            .field(format!("[{}].take_name", take.index)));
        }
        let mut cands = Vec::new();
        for (ai, ann) in anns.iter().enumerate() {
            let rejected = ann.rejected.is_some_and(|b| b.0);
            for (di, d) in ann.descriptions.iter().enumerate() {
                let in_take = d.timestamp.is_finite() && d.timestamp >= 0.0;
                if !rejected && !in_take {
                    return Err(DatasetError::new(
                        path,
                        format!("timestamp {} is not a time in the take (finite seconds ≥ 0)", d.timestamp),
                    )
                    .field(format!("annotations.{}[{ai}].descriptions[{di}].timestamp", take.uid)));
                }
                let id = format!("{}-{ai}-{di}", take.name);
                if !ids.insert(id.clone()) {
                    return Err(DatasetError::new(
                        takes_path,
                        format!("two takes give the episode id `{id}`"),
                    )
                    .field(format!("[{}].take_name", take.index)));
                }
                cands.push(Candidate {
                    id,
                    split: split.into(),
                    rejected,
                    text: d.text.trim().to_string(),
                    timestamp: d.timestamp,
                });
            }
        }
        if split == "val" {
            val_takes.push(take.uid.clone());
        }
        per_take.push((take, split, cands));
    }
    // Whole takes move, so that no take has windows in two splits.
    let test: BTreeSet<String> = seeded_half(&val_takes, seed).1.into_iter().collect();
    for (take, _, cands) in &mut per_take {
        if test.contains(&take.uid) {
            cands.iter_mut().for_each(|c| c.split = "test".into());
        }
    }
    Ok((per_take, undescribed))
}

/// The `source` record of the manifest: the files read and the options.
fn source_record(src: &Path, opts: &Options, step: usize) -> serde_json::Value {
    let hand_dir = |s: &str| format!("annotations/ego_pose/{s}/hand/{}", opts.annotations.dir_name());
    serde_json::json!({
        "reader": "egoexo4d",
        "root": src.display().to_string(),
        "files": {
            "takes": "takes.json",
            "splits": "annotations/splits.json",
            "hand": [hand_dir("train"), hand_dir("val")],
            "camera_pose": ["annotations/ego_pose/train/camera_pose", "annotations/ego_pose/val/camera_pose"],
            "atomic_descriptions": [
                "annotations/atomic_descriptions_train.json",
                "annotations/atomic_descriptions_val.json",
            ],
            "processed": opts.processed.as_ref().map(|p| p.display().to_string()),
        },
        "options": {
            "annotations": opts.annotations.name(),
            "step": step,
            "seed": opts.seed,
            "exo_view": opts.exo_view,
            "before_s": opts.before_s,
            "after_s": opts.after_s,
            "min_frames": opts.min_frames,
            "min_hand_joints": opts.min_hand_joints,
            "ego_frames": opts.ego_frames.as_ref().map(|p| p.display().to_string()),
            "exo_frames": opts.exo_frames.as_ref().map(|p| p.display().to_string()),
            "exo_size": opts.exo_size,
        },
        "test_split": "a seeded half of the val candidates",
    })
}

/// Reads a take's labels, camera pose and frame sources, and picks its exo view.
#[allow(clippy::too_many_arguments)]
fn load_take(
    src: &Path,
    takes_path: &Path,
    take: &Take,
    split: &'static str,
    opts: &Options,
    step: usize,
    processed: &mut BTreeMap<&'static str, BTreeMap<String, ProcessedTake>>,
    tally: &mut Tally,
) -> Result<TakeData> {
    let pose_dir = src.join("annotations").join("ego_pose").join(split);
    let hands = match &opts.processed {
        Some(dir) => {
            if !processed.contains_key(split) {
                let path = dir.join(format!("ego_pose_gt_anno_{split}_public.json"));
                processed.insert(split, read_processed(&path, opts, tally)?);
            }
            match processed.get_mut(split).and_then(|m| m.remove(&take.uid)) {
                Some(p) => Ok(TakeHands::Processed(p)),
                None => Err("take is not in the processed hand annotation file"),
            }
        }
        None => {
            let path =
                pose_dir.join("hand").join(opts.annotations.dir_name()).join(format!("{}.json", take.uid));
            if path.is_file() {
                Ok(TakeHands::Raw(read_hand_file(&path, opts, step, tally)?))
            } else {
                Err("take has no hand annotation file")
            }
        }
    };
    let cam_path = pose_dir.join("camera_pose").join(format!("{}.json", take.uid));
    let cams = if cam_path.is_file() {
        Ok(read_camera_file(&cam_path, &take.ego_cam)?)
    } else {
        Err("take has no camera pose file")
    };

    let exo_cam = match &opts.exo_view {
        Some(v) => {
            if !take.exo_cams.contains(v) {
                return Err(DatasetError::new(
                    takes_path,
                    format!("take `{}` has no exo camera `{v}` (it has {:?})", take.name, take.exo_cams),
                )
                .field(format!("[{}].capture.cameras", take.index)));
            }
            v.clone()
        }
        None => {
            if take.exo_cams.is_empty() {
                String::new()
            } else {
                let mut rng = SplitMix64::substream(opts.seed, fnv1a(take.uid.as_bytes()));
                take.exo_cams[rng.below(take.exo_cams.len())].clone()
            }
        }
    };

    let ego = match &opts.ego_frames {
        Some(dir) => {
            frame_dir(dir, split, &take.name, "").map(Source::Dir).ok_or("take has no extracted ego frames")
        }
        None => {
            let v = video_path(
                src,
                takes_path,
                take,
                &take.ego_cam,
                "rgb",
                &format!("{}_214-1.mp4", take.ego_cam),
            )?;
            if v.is_file() { Ok(Source::Video(v)) } else { Err("take has no frame-aligned ego video") }
        }
    };
    let exo = if exo_cam.is_empty() {
        Err("take has no exo camera")
    } else {
        match &opts.exo_frames {
            Some(dir) => frame_dir(dir, split, &take.name, &exo_cam)
                .map(Source::Dir)
                .ok_or("take has no extracted exo frames"),
            None => {
                let v = video_path(src, takes_path, take, &exo_cam, "0", &format!("{exo_cam}.mp4"))?;
                if v.is_file() { Ok(Source::Video(v)) } else { Err("take has no frame-aligned exo video") }
            }
        }
    };
    Ok(TakeData {
        hands,
        cams,
        ego,
        exo_cam,
        exo,
        exo_size: opts.exo_size,
        used: BTreeSet::new(),
        covered: BTreeSet::new(),
    })
}

/// Builds one candidate's draft, or says why it is dropped.
fn episode(
    take: &Take,
    c: &Candidate,
    data: &mut TakeData,
    opts: &Options,
    step: usize,
) -> Result<std::result::Result<Draft, String>> {
    if c.rejected {
        return Ok(Err("rejected annotation".into()));
    }
    if c.text.is_empty() {
        return Ok(Err("description text is empty".into()));
    }
    let first = ((c.timestamp - opts.before_s) * SOURCE_FPS).round();
    let last = ((c.timestamp + opts.after_s) * SOURCE_FPS).round();
    if first < 0.0 {
        return Ok(Err("window starts before the take's first frame".into()));
    }
    if let Some(d) = take.duration
        && last / SOURCE_FPS > d
    {
        return Ok(Err("window ends after the take's end (duration_sec)".into()));
    }
    let hands = match &data.hands {
        Ok(h) => h,
        Err(why) => return Ok(Err((*why).into())),
    };
    let cams = match &data.cams {
        Ok(c) => c,
        Err(why) => return Ok(Err((*why).into())),
    };
    let ego = match &data.ego {
        Ok(s) => s.clone(),
        Err(why) => return Ok(Err((*why).into())),
    };
    let exo = match &data.exo {
        Ok(s) => s.clone(),
        Err(why) => return Ok(Err((*why).into())),
    };
    let (first, last) = (first as usize, last as usize);
    let frames = window_frames(first, last, step, hands.residue(step), |f| hands.has(f));
    if frames.iter().any(|f| !hands.has(*f)) {
        return Ok(Err("window has a frame without a valid hand annotation".into()));
    }
    if frames.iter().any(|f| !cams.extrinsics.contains_key(f)) {
        return Ok(Err("window has a frame without an ego camera pose (extrinsics)".into()));
    }
    if frames.len() < opts.min_frames.max(1) {
        return Ok(Err(format!("episode has fewer than {} frames", opts.min_frames.max(1))));
    }

    let n = frames.len();
    let mut poses = Vec::with_capacity(n);
    let mut valid = Vec::with_capacity(n);
    let mut extrinsics = Vec::with_capacity(n);
    let mut ego_frames = Vec::with_capacity(n);
    let mut exo_frames = Vec::with_capacity(n);
    for (t, &f) in frames.iter().enumerate() {
        let cam = cams.extrinsics[&f];
        let Some((p, v)) = hands.pose(f, &cam) else {
            return Ok(Err("window has a frame without a valid hand annotation".into()));
        };
        poses.push(p);
        valid.push(v);
        extrinsics.push(cam);
        ego_frames.push(frame_src(&ego, f, &c.id, t, "ego.frames", "ego")?);
        exo_frames.push(frame_src(&exo, f, &c.id, t, "exo[0].frames", "exo")?);
    }
    let size = match data.exo_size {
        Some(s) => s,
        None => {
            let s = match &exo_frames[0] {
                FrameSrc::File(p) => ::image::image_dimensions(p).map_err(|e| {
                    DatasetError::new(p, format!("not a readable image: {e}"))
                        .episode(&c.id)
                        .frame(0)
                        .field("exo[0].frames")
                })?,
                // Not stated: the writer holds every frame to the first one's size.
                FrameSrc::Video { .. } => (0, 0),
            };
            data.exo_size = Some(s);
            s
        }
    };
    data.used.extend(frames.iter().copied());
    data.covered.extend((first..=last).filter(|&f| hands.has(f)));
    Ok(Ok(Draft {
        id: c.id.clone(),
        split: c.split.clone(),
        intrinsics: cams.intrinsics,
        poses,
        valid,
        extrinsics,
        ego_frames,
        exo: vec![ExoDraft {
            name: data.exo_cam.clone(),
            frames: exo_frames,
            size,
            intrinsics: None,
            extrinsic: None,
            alignment: Alignment::Identity,
        }],
        instructions: vec![Instruction { text: c.text.clone(), start: 0, end: n - 1 }],
    }))
}

/// The source of take frame `f` (episode frame `t`); a missing file in an extracted directory is
/// an error.
fn frame_src(src: &Source, f: usize, id: &str, t: usize, field: &str, what: &str) -> Result<FrameSrc> {
    match src {
        Source::Video(p) => Ok(FrameSrc::Video { path: p.clone(), index: f }),
        Source::Dir(d) => frame_file(d, f).map(FrameSrc::File).ok_or_else(|| {
            DatasetError::new(
                d.join(format!("{f:06}.jpg")),
                format!("{what} frame of take frame {f} is missing (no .jpg, .jpeg or .png)"),
            )
            .episode(id)
            .frame(t)
            .field(field)
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_paths_join() {
        assert_eq!(join_path("aria01", "camera_extrinsics.12[0]"), "aria01.camera_extrinsics.12[0]");
        assert_eq!(join_path("[3].frame_aligned_videos.cam01", "[0]"), "[3].frame_aligned_videos.cam01[0]");
        assert_eq!(join_path("aria01", "."), "aria01");
        assert_eq!(join_path("", "a.b"), "a.b");
    }

    #[test]
    fn grid_residue_is_the_majority_residue() {
        assert_eq!(grid_residue([398, 401, 404, 410].into_iter(), 3), 2);
        assert_eq!(grid_residue([0, 1, 2].into_iter(), 1), 0);
        assert_eq!(grid_residue([4, 7, 5].into_iter(), 3), 1);
        assert_eq!(grid_residue(std::iter::empty(), 3), 0);
    }

    #[test]
    fn hands_without_wrist_or_with_few_joints_are_dropped() {
        let mut tally = Tally::default();
        let mut v: Validity = [false; NUM_JOINTS];
        v[..12].iter_mut().for_each(|x| *x = true);
        v[20] = true;
        v[21..41].iter_mut().for_each(|x| *x = true);
        assert!(filter_hands(&mut v, 10, &mut tally));
        assert!(v[..21].iter().filter(|x| **x).count() == 13 && v[21..].iter().all(|x| !x));
        assert_eq!((tally.no_wrist, tally.few_joints), (1, 0));
        let mut v: Validity = [false; NUM_JOINTS];
        v[20] = true;
        v[0] = true;
        assert!(!filter_hands(&mut v, 10, &mut tally));
        assert!(v.iter().all(|x| !x));
        assert_eq!(tally.few_joints, 1);
    }

    #[test]
    fn options_are_checked() {
        let src = Path::new("root");
        assert_eq!(check_options(src, &Options::default()).expect("defaults"), 1);
        let manual = Options { annotations: Annotations::Manual, ..Options::default() };
        assert_eq!(check_options(src, &manual).expect("manual"), 3);
        let e = check_options(src, &Options { before_s: f64::NAN, ..Options::default() }).expect_err("NaN");
        assert_eq!(e.field.as_deref(), Some("before_s"));
        let e = check_options(src, &Options { step: Some(4), ..Options::default() }).expect_err("4");
        assert_eq!(e.field.as_deref(), Some("step"));
    }
}
