//! AssemblyHands with Assembly101's fine-grained actions → the episode format.
//!
//! # Input
//! `--src` is the AssemblyHands data directory of the official toolkit
//! (`facebookresearch/assemblyhands-toolkit`, README "Dataset preparation"):
//!
//! ```text
//! SRC/annotations/{train,val}/assemblyhands_{split}_ego_data_v1-1.json    images + per-image joint_valid
//! SRC/annotations/{train,val}/assemblyhands_{split}_joint_3d_v1-1.json    world_coord (mm), per 60 fps frame
//! SRC/annotations/{train,val}/assemblyhands_{split}_ego_calib_v1-1.json   K per camera, [R|t] per frame
//! SRC/images/ego_images_rectified/{split}/<seq>/<camera>_mono10bit/<frame:06>.jpg
//! SRC/videos/exo_videos_rectified/<seq>/<exo camera>.mp4 (+ calib.txt)   or --exo-frames DIR
//! ACTIONS/train.csv, ACTIONS/validation.csv   Assembly101 fine-grained segments (30 fps)
//! ```
//!
//! The test split of AssemblyHands has no public 3D annotation, so it is not read; as in the
//! paper, a seeded 50 % of the val episodes form the test set.
//!
//! # Steps (the paper's appendix B, in order)
//! 1. **Filter unreliable hands.** A hand keeps its joints in a frame only if it has more than
//!    10 valid joints (`min_hand_joints = 11`) and a valid wrist (joints 20 / 41); otherwise all
//!    21 joints of that hand are marked invalid in that frame. Validity is the per-image
//!    `joint_valid` of `ego_data` for the chosen camera (the toolkit's authority), else the
//!    optional `joint_valid` of `joint_3d`, else the frame counts as unannotated.
//! 2. **World → ego camera** with the extrinsic of *that frame* of the chosen ego camera
//!    (`x_cam = R·x_world + t`, mm). A frame without an extrinsic keeps the nearest frame's
//!    transform for the episode's camera track, and its pose is marked invalid (counted).
//! 3. **Instructions by frame.** Each fine-grained segment `[s, e]` (30 fps) covers the 60 fps
//!    frames `2s + offset … 2e + 1 + offset` (`--action-offset`, default 0: no source documents
//!    an offset, so it stays configurable). A segment is listed once per view in Assembly101;
//!    rows are deduplicated on (sequence, start, end, action), so each segment is read once.
//!    Both column layouts are read: the official 14 columns (`video` = `<seq>/<view>.mp4`) and the
//!    13-column zero-padded copy without `is_RGB` (`video` = `<seq>`).
//! 4. **Ego–exo pairs.** One exo camera per sequence, chosen with the seed among the cameras whose
//!    video (or extracted frames) exist, unless `--exo-view` names one. The rectified exo video
//!    starts at the sequence's first annotated frame and runs at 30 fps, so annotation frame `f`
//!    is video frame `(f − first) / 2` (`video_visualizer.py` of the toolkit).
//! 5. **Episodes and splits.** One episode per segment: every sampled frame of the segment, its
//!    poses and its action text as the instruction. Frames are resampled from the 60 fps
//!    timeline to `--fps` (default 15: every 4th frame from the segment's first). Train sequences
//!    give train episodes; val sequences give val and test, a seeded half of the sequences each
//!    (so no sequence has episodes in two splits).
//!
//! Ego images exist only for frames with hands ("we only compressed valid images"): a sampled
//! frame without an image shows the nearest earlier image of the episode (the first later one at
//! its start), and the report counts such frames. A segment without any ego image, extrinsic or
//! valid hand is dropped with its reason.

use super::csv::{Record, read_csv};
use super::frames::FrameSrc;
use super::json::{Elements, Entries, FlatNumbers, NoStream, stream_json};
use super::{Draft, ExoDraft, Prepared, ReadSummary, Report, resample, seeded_half};
use crate::error::{DatasetError, Result};
use crate::format::{Alignment, Instruction};
use hands::{Hand, Intrinsics, NUM_JOINTS, Pose, Rigid, Validity};
use serde::Deserialize;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use util::rng::{SplitMix64, fnv1a};

/// Frame rate of the AssemblyHands annotation timeline.
pub const ANNOT_FPS: f64 = 60.0;
/// The toolkit's annotation version suffix.
pub const VERSION: &str = "v1-1";
/// The ego views and their two headset serials each (Assembly101 download scripts' mapping).
pub const EGO_VIEWS: [(&str, [&str; 2]); 4] = [
    ("e1", ["HMC_84346135", "HMC_21176875"]),
    ("e2", ["HMC_84347414", "HMC_21176623"]),
    ("e3", ["HMC_84355350", "HMC_21110305"]),
    ("e4", ["HMC_84358933", "HMC_21179183"]),
];
/// The eight static exo cameras.
pub const EXO_CAMERAS: [&str; 8] = [
    "C10095_rgb",
    "C10115_rgb",
    "C10118_rgb",
    "C10119_rgb",
    "C10379_rgb",
    "C10390_rgb",
    "C10395_rgb",
    "C10404_rgb",
];

/// Options of the AssemblyHands reader.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Directory with Assembly101's `train.csv` and `validation.csv` (default
    /// `SRC/fine-grained-annotations`).
    pub actions: Option<PathBuf>,
    /// Output frame rate; must divide 60.
    pub fps: f64,
    /// Seed of the exo-view choice and of the val/test halves.
    pub seed: u64,
    /// Ego camera: a view `e1`…`e4` (either of its serials) or a serial `HMC_…`.
    pub ego_camera: String,
    /// Exo camera (e.g. `C10119_rgb`); `None` picks one per sequence with the seed.
    pub exo_view: Option<String>,
    /// Extracted exo frames, `DIR/<seq>/<camera>/<video frame:06>.jpg|png`; `None` decodes the
    /// rectified exo videos with ffmpeg.
    pub exo_frames: Option<PathBuf>,
    /// 60 fps frames added to `2 · start_frame` when mapping Assembly101 segments.
    pub action_offset: i64,
    /// A hand needs at least this many valid joints (and a valid wrist) in a frame.
    pub min_hand_joints: usize,
    /// Episodes with fewer frames are dropped.
    pub min_frames: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            actions: None,
            fps: 15.0,
            seed: 0,
            ego_camera: "e4".into(),
            exo_view: None,
            exo_frames: None,
            action_offset: 0,
            min_hand_joints: 11,
            min_frames: 1,
        }
    }
}

#[derive(Deserialize)]
struct ImageRec {
    id: u64,
    width: u32,
    height: u32,
    seq_name: String,
    camera: String,
    frame_idx: u64,
}

#[derive(Deserialize)]
struct AnnRec {
    image_id: u64,
    joint_valid: FlatNumbers,
}

#[derive(Deserialize)]
struct Frame3d {
    /// `null` (a bare `NaN` in the file) is accepted for joints that are not valid.
    world_coord: Vec<[Option<f64>; 3]>,
    #[serde(default)]
    joint_valid: Option<FlatNumbers>,
}

#[derive(Deserialize)]
struct SeqCalib {
    intrinsics: BTreeMap<String, [[f64; 3]; 3]>,
    extrinsics: BTreeMap<String, BTreeMap<String, [[f64; 4]; 3]>>,
}

/// One fine-grained segment of Assembly101.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct Segment {
    seq: String,
    start: usize,
    end: usize,
    action_id: usize,
    text: String,
}

fn annotation_file(src: &Path, split: &str, what: &str) -> PathBuf {
    src.join("annotations").join(split).join(format!("assemblyhands_{split}_{what}_{VERSION}.json"))
}

/// Reads Assembly101 segments of one CSV (either column layout), deduplicated.
fn read_segments(path: &Path) -> Result<BTreeSet<Segment>> {
    let records = read_csv(path)?;
    let mut out = BTreeSet::new();
    for (i, r) in records.iter().enumerate() {
        if i == 0 && r.fields.first().is_some_and(|f| f.trim().parse::<u64>().is_err()) {
            continue; // the header
        }
        out.insert(segment(path, r)?);
    }
    Ok(out)
}

fn segment(path: &Path, r: &Record) -> Result<Segment> {
    // 14 columns: id, video, start_frame, end_frame, action_id, verb_id, noun_id, action_cls,
    // verb_cls, noun_cls, toy_id, toy_name, is_shared, is_RGB; 13 without is_RGB.
    if r.fields.len() != 14 && r.fields.len() != 13 {
        return Err(DatasetError::new(
            path,
            format!(
                "line {}: {} columns; fine-grained annotations have 14 (or 13 without is_RGB)",
                r.line,
                r.fields.len()
            ),
        ));
    }
    let video = r.get(path, 1, "video")?;
    let seq = video.split('/').next().unwrap_or_default().trim().to_string();
    if seq.is_empty() {
        return Err(DatasetError::new(path, format!("line {}: empty video name", r.line)).field("video"));
    }
    let start = r.int(path, 2, "start_frame")?;
    let end = r.int(path, 3, "end_frame")?;
    if end < start {
        return Err(DatasetError::new(
            path,
            format!("line {}: end_frame {end} is before start_frame {start}", r.line),
        )
        .field("end_frame"));
    }
    let action_id = r.int(path, 4, "action_id")?;
    let text = r.get(path, 7, "action_cls")?.trim().to_string();
    if text.is_empty() {
        return Err(DatasetError::new(path, format!("line {}: empty action_cls", r.line)).field("action_cls"));
    }
    Ok(Segment { seq, start, end, action_id, text })
}

fn frame_key(f: usize) -> String {
    format!("{f:06}")
}

/// The serial of the chosen ego view present in a sequence's calibration (without `_mono10bit`).
fn ego_serial(opts: &Options, calib_path: &Path, seq: &str, cal: &SeqCalib) -> Result<String> {
    let candidates = ego_serials(opts);
    for s in &candidates {
        if cal.intrinsics.contains_key(&format!("{s}_mono10bit")) {
            return Ok(s.to_string());
        }
    }
    let have: Vec<&String> = cal.intrinsics.keys().collect();
    Err(DatasetError::new(
        calib_path,
        format!(
            "no ego camera `{}` ({}) in this sequence; it has {have:?}",
            opts.ego_camera,
            candidates.join(" / ")
        ),
    )
    .field(format!("calibration.{seq}.intrinsics")))
}

fn intrinsics_of(path: &Path, key: &str, k: &[[f64; 3]; 3], size: (u32, u32)) -> Result<Intrinsics> {
    let ok = k.iter().flatten().all(|v| v.is_finite())
        && k[0][0] > 0.0
        && k[1][1] > 0.0
        && k[2] == [0.0, 0.0, 1.0];
    if !ok {
        return Err(
            DatasetError::new(path, format!("not a pinhole intrinsic matrix: {k:?}")).field(key.to_string())
        );
    }
    Ok(Intrinsics { fx: k[0][0], fy: k[1][1], cx: k[0][2], cy: k[1][2], width: size.0, height: size.1 })
}

fn rigid_of(path: &Path, key: &str, m: &[[f64; 4]; 3]) -> Result<Rigid> {
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return Err(DatasetError::new(path, "extrinsic has a non-finite value").field(key.to_string()));
    }
    let r = Rigid::from_3x4(m);
    if r.orthonormality_error() >= 1e-4 {
        return Err(
            DatasetError::new(path, "extrinsic's rotation part is not a rotation").field(key.to_string())
        );
    }
    Ok(r)
}

/// The exo cameras of a sequence whose frames can be read, each with its frame source kind.
fn exo_cameras(src: &Path, opts: &Options, seq: &str) -> Vec<String> {
    EXO_CAMERAS
        .iter()
        .filter(|c| match &opts.exo_frames {
            Some(dir) => dir.join(seq).join(c).is_dir(),
            None => src.join("videos/exo_videos_rectified").join(seq).join(format!("{c}.mp4")).is_file(),
        })
        .map(|c| c.to_string())
        .collect()
}

/// Parses an exo `calib.txt` of the toolkit: repeated 8-line blocks (blank lines ignored) of a
/// camera name, 3 lines of K, one line the toolkit ignores, 3 lines of `[R | t]`.
/// An exo camera's intrinsic matrix and world→camera `[R | t]`.
type ExoCalib = ([[f64; 3]; 3], [[f64; 4]; 3]);

fn read_exo_calib(path: &Path) -> Result<HashMap<String, ExoCalib>> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
    let lines: Vec<&str> = text.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    if !lines.len().is_multiple_of(8) {
        return Err(DatasetError::new(
            path,
            format!("{} non-empty lines, expected blocks of 8", lines.len()),
        ));
    }
    let nums = |l: &str, n: usize, at: usize| -> Result<Vec<f64>> {
        let v: Vec<f64> = l
            .split_whitespace()
            .map(|x| x.parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| {
                DatasetError::new(path, format!("line {at} of the non-empty lines: `{l}` is not {n} numbers"))
            })?;
        if v.len() != n || v.iter().any(|x| !x.is_finite()) {
            return Err(DatasetError::new(
                path,
                format!("line {at} of the non-empty lines: `{l}` is not {n} finite numbers"),
            ));
        }
        Ok(v)
    };
    let mut out = HashMap::new();
    for (b, block) in lines.chunks(8).enumerate() {
        let at = b * 8;
        let mut k = [[0.0; 3]; 3];
        for i in 0..3 {
            let v = nums(block[1 + i], 3, at + 2 + i)?;
            k[i] = [v[0], v[1], v[2]];
        }
        let mut rt = [[0.0; 4]; 3];
        for i in 0..3 {
            let v = nums(block[5 + i], 4, at + 6 + i)?;
            rt[i] = [v[0], v[1], v[2], v[3]];
        }
        out.insert(block[0].to_string(), (k, rt));
    }
    Ok(out)
}

/// The chosen ego camera of one sequence's calibration: all the reader keeps of the sequence's
/// `ego_calib` entry.
struct CamCalib {
    /// The chosen ego camera's serial's position in [`ego_serials`] (a key part of [`SplitIndex::images`]).
    serial_idx: u8,
    /// `<serial>_mono10bit`, the camera's key in the calibration and its image directory.
    cam: String,
    /// Its intrinsic matrix.
    k: [[f64; 3]; 3],
    /// Its world→camera `[R | t]` by annotation frame, sorted by frame (104 bytes a frame).
    extrinsics: Vec<(usize, [[f64; 4]; 3])>,
}

/// The headset serials the chosen ego camera may have (a view's two, or the one named).
fn ego_serials(opts: &Options) -> Vec<String> {
    match EGO_VIEWS.iter().find(|(v, _)| *v == opts.ego_camera) {
        Some((_, serials)) => serials.iter().map(|s| s.to_string()).collect(),
        None => vec![opts.ego_camera.clone()],
    }
}

/// What the reader keeps of a sequence's calibration: the chosen ego camera's intrinsics and
/// its extrinsic of every frame (other cameras are dropped as the file is read).
fn cam_calib(opts: &Options, calib_path: &Path, seq: &str, mut cal: SeqCalib) -> Result<CamCalib> {
    let serial = ego_serial(opts, calib_path, seq, &cal)?;
    let serial_idx = ego_serials(opts).iter().position(|s| *s == serial).unwrap_or(0) as u8;
    let cam = format!("{serial}_mono10bit");
    let k = cal.intrinsics.remove(&cam).unwrap_or_default();
    let mut extrinsics = Vec::new();
    for (key, mut cams) in std::mem::take(&mut cal.extrinsics) {
        // Frames are looked up by number; a key that is not a frame number in the file's
        // six-digit form can never be looked up, as before.
        if let Some(m) = cams.remove(&cam)
            && let Ok(f) = key.parse::<usize>()
            && frame_key(f) == key
        {
            extrinsics.push((f, m));
        }
    }
    extrinsics.sort_unstable_by_key(|(f, _)| *f);
    extrinsics.shrink_to_fit();
    Ok(CamCalib { serial_idx, cam, k, extrinsics })
}

/// (sequence number, serial position, frame) of an ego image.
type ImageKey = (u32, u8, u64);

/// One annotation split except its 3D poses, which [`read_into`] streams a sequence at a time:
/// the chosen ego camera's images, their validity and its calibration, indexed as the files are
/// read (the other cameras' entries are never kept).
struct SplitIndex {
    ego_path: PathBuf,
    joints_path: PathBuf,
    calib_path: PathBuf,
    /// Sequence name → its number in the keys of `images`.
    seq_ids: HashMap<String, u32>,
    /// (sequence number, serial position, frame) → (image id, (width, height)).
    images: HashMap<ImageKey, (u64, (u32, u32))>,
    /// Image id → the per-image `joint_valid` of `ego_data`, for the images of `images`.
    image_valid: HashMap<u64, Validity>,
    /// Sequence → its chosen ego camera, or the error of a sequence that lacks it (returned when
    /// one of its segments is read).
    calib: BTreeMap<String, std::result::Result<CamCalib, DatasetError>>,
}

impl SplitIndex {
    /// Streams the split's `ego_data` and `ego_calib` files into the index.
    fn read(src: &Path, opts: &Options, split: &str) -> Result<Self> {
        let ego_path = annotation_file(src, split, "ego_data");
        let joints_path = annotation_file(src, split, "joint_3d");
        let calib_path = annotation_file(src, split, "ego_calib");
        let serials = ego_serials(opts);
        let mut seq_ids: HashMap<String, u32> = HashMap::new();
        let mut images = HashMap::new();
        // Flags of every annotation as a bit mask until the images tell which are kept (the file
        // may list annotations before images).
        let mut bits: HashMap<u64, u64> = HashMap::new();
        {
            let mut ims = Elements::new("images", |i, im: ImageRec| {
                if im.width == 0 || im.height == 0 {
                    return Err(
                        DatasetError::new(&ego_path, "image size is zero").field(format!("images[{i}]"))
                    );
                }
                if let Some(c) = serials.iter().position(|s| *s == im.camera) {
                    let n = seq_ids.len() as u32;
                    let sid = *seq_ids.entry(im.seq_name).or_insert(n);
                    images.insert((sid, c as u8, im.frame_idx), (im.id, (im.width, im.height)));
                }
                Ok(())
            });
            let mut anns = Elements::new("annotations", |i, a: AnnRec| {
                let v = validity(&ego_path, &format!("annotations[{i}].joint_valid"), &a.joint_valid)?;
                bits.insert(a.image_id, v.iter().enumerate().fold(0u64, |b, (j, &x)| b | ((x as u64) << j)));
                Ok(())
            });
            stream_json(&ego_path, &mut ims, &mut anns)?;
        }
        let mut image_valid = HashMap::with_capacity(images.len());
        for (id, _) in images.values() {
            if let Some(b) = bits.get(id) {
                image_valid.insert(*id, std::array::from_fn(|j| b >> j & 1 == 1));
            }
        }
        drop(bits);
        let mut calib = BTreeMap::new();
        {
            let mut cals = Entries::new("calibration", |seq: String, cal: SeqCalib| {
                let c = cam_calib(opts, &calib_path, &seq, cal);
                calib.insert(seq, c);
                Ok(())
            });
            stream_json(&calib_path, &mut cals, &mut NoStream)?;
        }
        Ok(SplitIndex { ego_path, joints_path, calib_path, seq_ids, images, image_valid, calib })
    }
}

/// Reads AssemblyHands + Assembly101 under `src` into draft episodes (all in memory; `prepare`
/// streams them with [`read_into`]).
pub fn read(src: &Path, opts: &Options) -> Result<Prepared> {
    Prepared::collect(|sink| read_into(src, opts, sink))
}

/// Reads AssemblyHands + Assembly101 under `src`, handing each draft episode to `sink` as soon
/// as it is complete: the 3D poses are read one sequence at a time, so memory holds one
/// sequence's annotation, the chosen ego camera's index and calibration, and what `sink` keeps.
pub fn read_into(
    src: &Path,
    opts: &Options,
    sink: &mut dyn FnMut(Draft) -> Result<()>,
) -> Result<ReadSummary> {
    resample(0, 0, ANNOT_FPS, opts.fps).map_err(|m| DatasetError::new(src, m).field("fps"))?;
    if opts.exo_view.as_ref().is_some_and(|v| !EXO_CAMERAS.contains(&v.as_str())) {
        return Err(DatasetError::new(
            src,
            format!(
                "unknown exo camera `{}`; AssemblyHands has {}",
                opts.exo_view.as_deref().unwrap_or(""),
                EXO_CAMERAS.join(", ")
            ),
        )
        .field("exo_view"));
    }
    if !EGO_VIEWS.iter().any(|(v, s)| *v == opts.ego_camera || s.contains(&opts.ego_camera.as_str())) {
        return Err(DatasetError::new(
            src,
            format!("unknown ego camera `{}`; use e1…e4 or an HMC_ serial", opts.ego_camera),
        )
        .field("ego_camera"));
    }
    let actions = opts.actions.clone().unwrap_or_else(|| src.join("fine-grained-annotations"));
    let mut report = Report::new("assemblyhands");
    let mut inputs = Vec::new();
    for (split, csv) in [("train", "train.csv"), ("val", "validation.csv")] {
        let index = SplitIndex::read(src, opts, split)?;
        let csv_path = actions.join(csv);
        let segments = read_segments(&csv_path)?;
        inputs.extend(
            [&index.ego_path, &index.joints_path, &index.calib_path, &csv_path]
                .map(|p| p.display().to_string()),
        );
        read_split(src, opts, split, &index, &segments, &mut report, sink)?;
    }
    let source = serde_json::json!({
        "reader": "exo2egopose prepare assemblyhands",
        "inputs": inputs,
        "fps": opts.fps,
        "seed": opts.seed,
        "ego_camera": opts.ego_camera,
        "exo_view": opts.exo_view,
        "action_offset": opts.action_offset,
        "min_hand_joints": opts.min_hand_joints,
        "min_frames": opts.min_frames,
    });
    Ok(ReadSummary { benchmark: "assemblyhands".into(), fps: opts.fps, report, source })
}

/// The episodes of one annotation split: its `joint_3d` is streamed sequence by sequence, and
/// each sequence's segments become drafts while its poses are in memory.
#[allow(clippy::too_many_arguments)]
fn read_split(
    src: &Path,
    opts: &Options,
    split: &str,
    index: &SplitIndex,
    segments: &BTreeSet<Segment>,
    report: &mut Report,
    sink: &mut dyn FnMut(Draft) -> Result<()>,
) -> Result<()> {
    let mut by_seq: BTreeMap<&str, Vec<&Segment>> = BTreeMap::new();
    for s in segments {
        by_seq.entry(s.seq.as_str()).or_default().push(s);
    }
    // The paper's test set: a seeded half of the val *sequences* (their candidates counted on
    // val), so that no sequence has episodes in both val and test. The sequences are those with
    // 3D annotation, calibration and action segments, known from a first pass over the keys of
    // `joint_3d` (its values are skipped), so that each episode's split is final when written.
    let test: BTreeSet<String> = if split == "val" {
        let mut candidates = BTreeSet::new();
        let mut keys = Entries::new("annotations", |seq: String, _: serde::de::IgnoredAny| {
            if by_seq.contains_key(seq.as_str()) && index.calib.contains_key(&seq) {
                candidates.insert(seq);
            }
            Ok(())
        });
        stream_json(&index.joints_path, &mut keys, &mut NoStream)?;
        let (_, test) = seeded_half(&candidates.into_iter().collect::<Vec<_>>(), opts.seed);
        report.count("val sequences moved to test", test.len() as u64);
        test.into_iter().collect()
    } else {
        BTreeSet::new()
    };
    let mut reader = SplitReader { src, opts, split, index, exo_choice: HashMap::new() };
    let mut annotated: BTreeSet<String> = BTreeSet::new();
    {
        let mut seqs = Entries::new("annotations", |seq: String, frames3d: BTreeMap<String, Frame3d>| {
            for seg in by_seq.get(seq.as_str()).into_iter().flatten() {
                report.expect(split);
                match reader.segment(seg, &frames3d, report)? {
                    Ok(mut draft) => {
                        if test.contains(&seq) {
                            draft.split = "test".into();
                        }
                        sink(draft)?;
                    }
                    Err(why) => report.drop(why),
                }
            }
            annotated.insert(seq);
            Ok(())
        });
        stream_json(&index.joints_path, &mut seqs, &mut NoStream)?;
    }
    for seq in index.calib.keys() {
        if !annotated.contains(seq) {
            report.count(format!("{split}: sequences with calibration but no 3D annotation"), 1);
        }
    }
    let outside = segments.iter().filter(|s| !annotated.contains(&s.seq)).count() as u64;
    if outside > 0 {
        report.count(
            format!("{split}: action segments of sequences without AssemblyHands annotation"),
            outside,
        );
    }
    Ok(())
}

/// One annotation split being turned into episodes, one segment at a time: its index and the
/// exo camera chosen per sequence.
struct SplitReader<'a> {
    src: &'a Path,
    opts: &'a Options,
    split: &'a str,
    index: &'a SplitIndex,
    /// The exo camera of each sequence, chosen on first use (`None`: the sequence has none).
    exo_choice: HashMap<String, Option<String>>,
}

/// The ego camera of one sequence, as a segment reads it.
struct SeqCam<'a> {
    seq: &'a str,
    cal: &'a CamCalib,
    /// The sequence's 3D annotation by frame key.
    frames3d: &'a BTreeMap<String, Frame3d>,
    /// The sequence's number in the image index (`None`: it has no ego image).
    sid: Option<u32>,
}

/// The sampled frames of one segment: poses in the ego camera and their validity, and per frame
/// its extrinsic and ego image where it has one; `size` is the first known image size.
struct SegmentFrames {
    poses: Vec<Pose>,
    valid: Vec<Validity>,
    rigid: Vec<Option<Rigid>>,
    image: Vec<Option<PathBuf>>,
    size: Option<(u32, u32)>,
}

impl<'a> SplitReader<'a> {
    /// The draft episode of one segment (of a sequence with 3D annotation), or the reason it is
    /// dropped.
    fn segment(
        &mut self,
        seg: &Segment,
        frames3d: &BTreeMap<String, Frame3d>,
        report: &mut Report,
    ) -> Result<std::result::Result<Draft, String>> {
        let (src, opts, index) = (self.src, self.opts, self.index);
        let seq = seg.seq.as_str();
        let cal = match index.calib.get(seq) {
            None => return Ok(Err("sequence has no ego calibration".into())),
            Some(Err(e)) => return Err(e.clone()),
            Some(Ok(c)) => c,
        };
        let sc = SeqCam { seq, cal, frames3d, sid: index.seq_ids.get(seq).copied() };
        // The 60 fps frames of the segment, resampled.
        let first = 2 * seg.start as i64 + opts.action_offset;
        let last = 2 * seg.end as i64 + 1 + opts.action_offset;
        if last < 0 {
            return Ok(Err("segment lies before the annotation timeline (action offset)".into()));
        }
        let sampled = resample(first.max(0) as usize, last as usize, ANNOT_FPS, opts.fps)
            .map_err(|m| DatasetError::new(src, m).field("fps"))?;
        if sampled.len() < opts.min_frames {
            return Ok(Err(format!(
                "segment is shorter than {} frames at {} fps",
                opts.min_frames, opts.fps
            )));
        }
        let id = format!("{seq}_{:06}-{:06}_a{}", seg.start, seg.end, seg.action_id);
        let image_dir = src.join("images/ego_images_rectified").join(self.split).join(seq).join(&sc.cal.cam);
        let frames = self.read_frames(&sc, &sampled, &image_dir, report)?;
        if !frames.valid.iter().any(|v| v.iter().any(|&x| x)) {
            return Ok(Err("no frame of the segment has a valid hand".into()));
        }
        let Some(extrinsics) = fill_nearest(&frames.rigid) else {
            return Ok(Err("no frame of the segment has an ego extrinsic".into()));
        };
        let Some(held) = fill_nearest(&frames.image) else {
            return Ok(Err("no frame of the segment has an ego image".into()));
        };
        report.count(
            "ego frames shown by the nearest earlier image (no image of their own)",
            frames.image.iter().filter(|i| i.is_none()).count() as u64,
        );
        let size = match frames.size {
            Some(s) => s,
            None => ::image::image_dimensions(&held[0]).map_err(|e| {
                DatasetError::new(&held[0], format!("not a readable image: {e}")).episode(&id)
            })?,
        };
        let intrinsics = intrinsics_of(
            &index.calib_path,
            &format!("calibration.{seq}.intrinsics.{}", cal.cam),
            &cal.k,
            size,
        )?;
        // Exo view.
        let choice =
            self.exo_choice.entry(seq.to_string()).or_insert_with(|| pick_exo_camera(src, opts, seq));
        let Some(exo_cam) = choice.clone() else {
            return Ok(Err(match &opts.exo_view {
                Some(v) => format!("sequence has no exo video or frames of {v}"),
                None => "sequence has no exo video or frames".to_string(),
            }));
        };
        let first_annotated = frames3d.keys().filter_map(|k| k.parse::<usize>().ok()).min().unwrap_or(0);
        let exo = exo_draft(src, opts, seq, exo_cam, &sampled, first_annotated)?;
        let n = sampled.len();
        Ok(Ok(Draft {
            id,
            split: self.split.into(),
            intrinsics,
            poses: frames.poses,
            valid: frames.valid,
            extrinsics,
            ego_frames: held.into_iter().map(FrameSrc::File).collect(),
            exo: vec![exo],
            instructions: vec![Instruction { text: seg.text.clone(), start: 0, end: n - 1 }],
        }))
    }

    /// Reads the sampled annotation frames of a segment: extrinsic, ego image and pose of each.
    fn read_frames(
        &self,
        sc: &SeqCam,
        sampled: &[usize],
        image_dir: &Path,
        report: &mut Report,
    ) -> Result<SegmentFrames> {
        let mut out = SegmentFrames {
            poses: Vec::with_capacity(sampled.len()),
            valid: Vec::with_capacity(sampled.len()),
            rigid: Vec::with_capacity(sampled.len()),
            image: Vec::with_capacity(sampled.len()),
            size: None,
        };
        let (seq, cam) = (sc.seq, sc.cal.cam.as_str());
        for &f in sampled {
            let key = frame_key(f);
            let ext = match sc.cal.extrinsics.binary_search_by_key(&f, |(g, _)| *g).ok() {
                Some(i) => Some(rigid_of(
                    &self.index.calib_path,
                    &format!("calibration.{seq}.extrinsics.{key}.{cam}"),
                    &sc.cal.extrinsics[i].1,
                )?),
                None => None,
            };
            let path = image_dir.join(format!("{key}.jpg"));
            let img = sc.sid.and_then(|sid| self.index.images.get(&(sid, sc.cal.serial_idx, f as u64)));
            if let Some((_, s)) = img {
                out.size.get_or_insert(*s);
            }
            out.image.push(path.is_file().then_some(path));
            let (mut p, mut v): (Pose, Validity) = ([[0.0; 3]; NUM_JOINTS], [false; NUM_JOINTS]);
            if let (Some(fr), Some(r)) = (sc.frames3d.get(&key), ext) {
                let from_image = img.and_then(|(id, _)| self.index.image_valid.get(id)).copied();
                (p, v) = self.frame_pose(seq, &key, fr, &r, from_image, report)?;
            } else if ext.is_none() {
                report.count("annotated frames without an ego extrinsic, before segment selection (pose marked invalid)", 1);
            } else {
                report.count("frames without a 3D annotation", 1);
            }
            out.poses.push(p);
            out.valid.push(v);
            out.rigid.push(ext);
        }
        Ok(out)
    }

    /// Step 1 and 2 of the module docs for one annotated frame `key` with extrinsic `r`: the
    /// validity flags (the image's, else the frame's own `joint_valid`), the valid joints in the
    /// ego camera, and the hand filter. Without any flags the frame stays unannotated (counted).
    fn frame_pose(
        &self,
        seq: &str,
        key: &str,
        fr: &Frame3d,
        r: &Rigid,
        from_image: Option<Validity>,
        report: &mut Report,
    ) -> Result<(Pose, Validity)> {
        let joints_path = &self.index.joints_path;
        let (mut p, mut v): (Pose, Validity) = ([[0.0; 3]; NUM_JOINTS], [false; NUM_JOINTS]);
        let at = format!("annotations.{seq}.{key}");
        if fr.world_coord.len() != NUM_JOINTS {
            return Err(DatasetError::new(
                joints_path,
                format!("{} joints, expected 42", fr.world_coord.len()),
            )
            .field(format!("{at}.world_coord")));
        }
        let flags = match (from_image, &fr.joint_valid) {
            (Some(v), _) => Some(v),
            (None, Some(jv)) => Some(validity(joints_path, &format!("{at}.joint_valid"), jv)?),
            (None, None) => None,
        };
        let Some(flags) = flags else {
            report.count("frames with world coordinates but no joint_valid", 1);
            return Ok((p, v));
        };
        for j in 0..NUM_JOINTS {
            let w = fr.world_coord[j].map(|x| x.unwrap_or(f64::NAN));
            if flags[j] && w.iter().any(|x| !x.is_finite()) {
                return Err(DatasetError::new(
                    joints_path,
                    format!("valid joint {j} has a non-finite coordinate"),
                )
                .field(format!("{at}.world_coord[{j}]")));
            }
            if flags[j] {
                let c = r.apply(w);
                p[j] = [c[0] as f32, c[1] as f32, c[2] as f32];
                v[j] = true;
            }
        }
        for hand in Hand::BOTH {
            let n = hand.joints().filter(|&j| v[j]).count();
            if n > 0 && (n < self.opts.min_hand_joints || !v[hand.wrist()]) {
                hand.joints().for_each(|j| v[j] = false);
                report.count("hands removed by the >10 valid joints + valid wrist filter", 1);
            }
        }
        Ok((p, v))
    }
}

/// Step 4 of the module docs: the exo camera of sequence `seq`, `--exo-view` if it has it, else
/// one seeded pick among the cameras with a video or frames; `None` if there is none.
fn pick_exo_camera(src: &Path, opts: &Options, seq: &str) -> Option<String> {
    let have = exo_cameras(src, opts, seq);
    match &opts.exo_view {
        Some(v) => have.contains(v).then(|| v.clone()),
        None if have.is_empty() => None,
        None => {
            let mut rng = SplitMix64::substream(opts.seed, fnv1a(seq.as_bytes()));
            Some(rng.pick(&have).clone())
        }
    }
}

/// The exo view of a segment: the frame (or video frame) of camera `exo_cam` for every sampled
/// annotation frame, and the camera's size and calibration where `calib.txt` has them.
fn exo_draft(
    src: &Path,
    opts: &Options,
    seq: &str,
    exo_cam: String,
    sampled: &[usize],
    first_annotated: usize,
) -> Result<ExoDraft> {
    let exo_frames: Vec<FrameSrc> = sampled
        .iter()
        .map(|&f| {
            let i = f.saturating_sub(first_annotated) / 2;
            match &opts.exo_frames {
                Some(dir) => {
                    let d = dir.join(seq).join(&exo_cam);
                    let jpg = d.join(format!("{i:06}.jpg"));
                    if jpg.is_file() {
                        FrameSrc::File(jpg)
                    } else {
                        FrameSrc::File(d.join(format!("{i:06}.png")))
                    }
                }
                None => FrameSrc::Video {
                    path: src.join("videos/exo_videos_rectified").join(seq).join(format!("{exo_cam}.mp4")),
                    index: i,
                },
            }
        })
        .collect();
    let calib_txt = src.join("videos/exo_videos_rectified").join(seq).join("calib.txt");
    let (mut xk, mut xrt) = (None, None);
    if calib_txt.is_file()
        && let Some((k, rt)) = read_exo_calib(&calib_txt)?.get(&exo_cam)
    {
        rigid_of(&calib_txt, &exo_cam, rt)?;
        xk = Some(*k);
        xrt = Some(*rt);
    }
    let exo_size = match exo_frames.first() {
        Some(FrameSrc::File(p)) if p.is_file() => ::image::image_dimensions(p).unwrap_or((0, 0)),
        _ => (0, 0),
    };
    let exo_intrinsics = match (xk, exo_size) {
        (Some(k), s) if s != (0, 0) => Some(intrinsics_of(&calib_txt, &exo_cam, &k, s)?),
        _ => None,
    };
    Ok(ExoDraft {
        name: exo_cam,
        frames: exo_frames,
        size: exo_size,
        intrinsics: exo_intrinsics,
        extrinsic: xrt,
        alignment: Alignment::Identity,
    })
}

/// 42 validity flags from `joint_valid` values (0 or 1).
fn validity(path: &Path, key: &str, v: &FlatNumbers) -> Result<Validity> {
    if v.0.len() != NUM_JOINTS {
        return Err(
            DatasetError::new(path, format!("{} values, expected 42", v.0.len())).field(key.to_string())
        );
    }
    let mut out = [false; NUM_JOINTS];
    for (j, &x) in v.0.iter().enumerate() {
        out[j] = match x {
            0.0 => false,
            1.0 => true,
            _ => {
                return Err(DatasetError::new(path, format!("value {x}, expected 0 or 1"))
                    .field(format!("{key}[{j}]")));
            }
        };
    }
    Ok(out)
}

/// Each missing entry takes the nearest earlier present one (the first present one before it).
fn fill_nearest<T: Clone>(xs: &[Option<T>]) -> Option<Vec<T>> {
    let first = xs.iter().flatten().next()?.clone();
    let mut last = first;
    Some(
        xs.iter()
            .map(|x| {
                if let Some(v) = x {
                    last = v.clone();
                }
                last.clone()
            })
            .collect(),
    )
}
