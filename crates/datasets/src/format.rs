//! The episode format: the one on-disk layout that every reader and the synthetic generator write
//! and every later stage reads (documented in `docs/episode-format.md`).
//!
//! ```text
//! DIR/manifest.json                       benchmark name, fps, splits, episode list, counts
//! DIR/episodes/<id>/episode.json          cameras, exo views + time alignment, instructions
//! DIR/episodes/<id>/arrays.safetensors    pose_mm [N,42,3] f32, pose_valid [N,42] u8,
//!                                         ego_extrinsics [N,3,4] f64 (world→ego camera)
//! DIR/episodes/<id>/<ego.frames>/000000.png …           ego frames
//! DIR/episodes/<id>/<exo[v].frames>/000000.png …        frames of exo view v
//! ```
//!
//! Poses are in the ego camera coordinates of their own frame, millimetres (docs/design.md §2). Invalid
//! joints are stored as zeros and are zeroed again on load, whatever the file holds.

use crate::error::{DatasetError, Result};
use hands::{Intrinsics, NUM_JOINTS, Pose, Rigid, Validity};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use util::fsio::write_atomic;

/// The `format` string of a manifest.
pub const MANIFEST_FORMAT: &str = "exo2egopose-episodes";
/// The format version this crate reads and writes.
pub const FORMAT_VERSION: u32 = 1;
/// File name of the manifest.
pub const MANIFEST_FILE: &str = "manifest.json";
/// File name of an episode's metadata.
pub const EPISODE_FILE: &str = "episode.json";
/// File name of an episode's dense arrays.
pub const ARRAYS_FILE: &str = "arrays.safetensors";

/// `manifest.json`: what a benchmark directory holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`MANIFEST_FORMAT`].
    pub format: String,
    /// Always [`FORMAT_VERSION`].
    pub version: u32,
    /// Benchmark name (`synthetic`, `assemblyhands`, `egoexo4d`, `egome`).
    pub benchmark: String,
    /// Sample rate of the stored frames, frames per second.
    pub fps: f64,
    /// Split name → episode ids.
    pub splits: BTreeMap<String, Vec<String>>,
    /// Every episode, in storage order.
    pub episodes: Vec<EpisodeEntry>,
    /// Totals, checked against the episode list.
    pub counts: Counts,
    /// Free-form provenance (generator parameters, source files of a reader).
    #[serde(default)]
    pub source: serde_json::Value,
}

/// One episode in the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeEntry {
    /// Episode id, also its directory name under `episodes/`.
    pub id: String,
    /// The split it belongs to.
    pub split: String,
    /// Number of ego frames.
    pub num_frames: usize,
}

/// Totals of a manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Counts {
    /// Number of episodes.
    pub episodes: usize,
    /// Number of ego frames over all episodes.
    pub frames: usize,
}

/// The ego (head-mounted) camera of an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EgoCamera {
    /// Frame directory, relative to the episode directory.
    pub frames: String,
    /// Frame file extension (`png` or `jpg`).
    pub ext: String,
    /// Intrinsics (fixed over the episode); per-frame extrinsics are in the arrays file.
    pub intrinsics: Intrinsics,
}

/// How an exo frame index follows from an ego frame index.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Alignment {
    /// Same index (synchronised capture).
    Identity,
    /// `exo = round(scale · ego + offset)`, clamped to the exo frames (asynchronous pairs such as
    /// EgoMe map by relative position).
    Linear {
        /// Exo frames per ego frame.
        scale: f64,
        /// Exo index of ego frame 0.
        offset: f64,
    },
}

/// One exocentric (third-person) view of an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExoCamera {
    /// View name (e.g. `exo0`, `cam01`).
    pub name: String,
    /// Frame directory, relative to the episode directory.
    pub frames: String,
    /// Frame file extension.
    pub ext: String,
    /// Number of frames of this view.
    pub num_frames: usize,
    /// Intrinsics, where known.
    pub intrinsics: Option<Intrinsics>,
    /// World→camera extrinsic `[R | t]` of this static camera, where known.
    pub extrinsic: Option<[[f64; 4]; 3]>,
    /// Ego→exo time alignment.
    pub alignment: Alignment,
}

/// A language instruction over an inclusive frame range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Instruction {
    /// The instruction text.
    pub text: String,
    /// First ego frame (inclusive).
    pub start: usize,
    /// Last ego frame (inclusive).
    pub end: usize,
}

/// `episode.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeMeta {
    /// Episode id (equals its directory name and its manifest entry).
    pub id: String,
    /// Frames per second (equals the manifest's).
    pub fps: f64,
    /// Number of ego frames.
    pub num_frames: usize,
    /// The ego camera.
    pub ego: EgoCamera,
    /// The exo views (at least one for training with DERM; may be empty at inference).
    pub exo: Vec<ExoCamera>,
    /// Instruction segments, ordered by start frame.
    pub instructions: Vec<Instruction>,
}

/// A loaded, validated episode.
#[derive(Debug, Clone)]
pub struct Episode {
    /// The episode directory.
    pub dir: PathBuf,
    /// Its metadata.
    pub meta: EpisodeMeta,
    /// Per-frame poses, mm, ego camera of each frame; invalid joints are zero.
    pub poses: Vec<Pose>,
    /// Per-frame joint validity.
    pub valid: Vec<Validity>,
    /// Per-frame ego visibility: which joints the ego camera sees (array `ego_visible`; equal to
    /// `valid` when the file has none, the per-image rule of AssemblyHands). It differs from
    /// `valid` under a multi-view annotation rule, where a joint the ego camera misses can be
    /// valid; the evaluation's visibility breakdowns read it, inputs, losses and scoring read
    /// `valid`.
    pub ego_visible: Vec<Validity>,
    /// Per-frame world→ego-camera transforms.
    pub ego_extrinsics: Vec<Rigid>,
}

impl Episode {
    /// The episode id.
    pub fn id(&self) -> &str {
        &self.meta.id
    }

    /// Number of ego frames.
    pub fn num_frames(&self) -> usize {
        self.meta.num_frames
    }

    /// Path of ego frame `t`.
    pub fn ego_frame_path(&self, t: usize) -> PathBuf {
        frame_path(&self.dir, &self.meta.ego.frames, t, &self.meta.ego.ext)
    }

    /// Path of frame `t_exo` of exo view `view`.
    ///
    /// # Panics
    /// If `view` is out of range (callers iterate over `meta.exo`).
    pub fn exo_frame_path(&self, view: usize, t_exo: usize) -> PathBuf {
        let v = &self.meta.exo[view];
        frame_path(&self.dir, &v.frames, t_exo, &v.ext)
    }

    /// The exo frame index of view `view` aligned to ego frame `t`.
    ///
    /// # Panics
    /// If `view` is out of range.
    pub fn exo_time(&self, view: usize, t: usize) -> usize {
        let v = &self.meta.exo[view];
        let last = v.num_frames.saturating_sub(1);
        match v.alignment {
            Alignment::Identity => t.min(last),
            Alignment::Linear { scale, offset } => {
                let x = (scale * t as f64 + offset).round();
                if x <= 0.0 { 0 } else { (x as usize).min(last) }
            }
        }
    }

    /// The instruction active at frame `t` (the last one starting at or before `t` if segments
    /// overlap), or `None` between segments.
    pub fn instruction_at(&self, t: usize) -> Option<&Instruction> {
        self.meta.instructions.iter().rev().find(|s| s.start <= t && t <= s.end)
    }

    /// The instruction index used as language input at frame `t`: the active one, else the most
    /// recent one that ended before `t`, else the first one.
    pub fn instruction_index_at(&self, t: usize) -> Option<usize> {
        let ins = &self.meta.instructions;
        if ins.is_empty() {
            return None;
        }
        if let Some(i) = ins.iter().rposition(|s| s.start <= t && t <= s.end) {
            return Some(i);
        }
        Some(ins.iter().rposition(|s| s.end < t).unwrap_or(0))
    }
}

/// The ego visibility of a pose from its projection: a joint is visible iff it is valid, in front
/// of the camera and projects inside the image (what `prepare` stores for the real benchmarks, whose
/// labels carry no per-view occlusion; occlusion by objects is not modelled).
pub fn projected_visibility(pose: &Pose, valid: &Validity, k: &Intrinsics) -> Validity {
    std::array::from_fn(|j| valid[j] && k.sees(pose[j].map(f64::from)))
}

/// Path of frame `t` in `frames` under `dir`: `dir/frames/000123.ext`.
pub fn frame_path(dir: &Path, frames: &str, t: usize, ext: &str) -> PathBuf {
    dir.join(frames).join(format!("{t:06}.{ext}"))
}

/// An opened benchmark directory with its validated manifest.
#[derive(Debug, Clone)]
pub struct Benchmark {
    /// The benchmark directory.
    pub root: PathBuf,
    /// Its manifest.
    pub manifest: Manifest,
}

impl Benchmark {
    /// Opens `root` and validates `manifest.json` (episodes themselves are validated on load).
    pub fn open(root: &Path) -> Result<Self> {
        let path = root.join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| DatasetError::io(&path, e))?;
        let manifest: Manifest = parse_json(&path, &text)?;
        validate_manifest(&path, &manifest)?;
        Ok(Benchmark { root: root.to_path_buf(), manifest })
    }

    /// The ids of a split, in manifest order (empty if the split does not exist).
    pub fn split(&self, name: &str) -> &[String] {
        self.manifest.splits.get(name).map(Vec::as_slice).unwrap_or(&[])
    }

    /// The directory of an episode.
    pub fn episode_dir(&self, id: &str) -> PathBuf {
        self.root.join("episodes").join(id)
    }

    /// Loads and validates one episode (metadata, arrays, and the presence of every frame file).
    pub fn load_episode(&self, id: &str) -> Result<Episode> {
        let entry = self.manifest.episodes.iter().find(|e| e.id == id).ok_or_else(|| {
            DatasetError::new(self.root.join(MANIFEST_FILE), "no such episode in the manifest").episode(id)
        })?;
        let ep = read_episode(&self.episode_dir(id))?;
        let meta_path = ep.dir.join(EPISODE_FILE);
        if ep.meta.id != entry.id {
            return Err(DatasetError::new(
                &meta_path,
                format!("id `{}` differs from its directory", ep.meta.id),
            )
            .episode(id)
            .field("id"));
        }
        if ep.meta.num_frames != entry.num_frames {
            return Err(DatasetError::new(
                &meta_path,
                format!("{} frames, the manifest says {}", ep.meta.num_frames, entry.num_frames),
            )
            .episode(id)
            .field("num_frames"));
        }
        if (ep.meta.fps - self.manifest.fps).abs() > 1e-9 {
            return Err(DatasetError::new(
                &meta_path,
                format!("fps {} differs from the manifest's {}", ep.meta.fps, self.manifest.fps),
            )
            .episode(id)
            .field("fps"));
        }
        Ok(ep)
    }

    /// Loads every episode of a split.
    pub fn load_split(&self, name: &str) -> Result<Vec<Episode>> {
        self.split(name).iter().map(|id| self.load_episode(id)).collect()
    }
}

/// Parses a metadata file; an error names the key path of the offending value
/// (`ego.intrinsics.width`, `instructions[2].start`), never only a line and column.
fn parse_json<T: serde::de::DeserializeOwned>(path: &Path, text: &str) -> Result<T> {
    crate::prepare::json::parse_json(path, text.as_bytes())
}

fn validate_manifest(path: &Path, m: &Manifest) -> Result<()> {
    let bad = |field: &str, msg: String| Err(DatasetError::new(path, msg).field(field));
    if m.format != MANIFEST_FORMAT {
        return bad("format", format!("is `{}`, expected `{MANIFEST_FORMAT}`", m.format));
    }
    if m.version != FORMAT_VERSION {
        return bad("version", format!("is {}, this build reads version {FORMAT_VERSION}", m.version));
    }
    if !(m.fps.is_finite() && m.fps > 0.0) {
        return bad("fps", format!("must be a positive number, is {}", m.fps));
    }
    let mut ids = BTreeSet::new();
    for (i, e) in m.episodes.iter().enumerate() {
        if !is_simple_name(&e.id) {
            return bad(&format!("episodes[{i}].id"), format!("`{}` is not a plain directory name", e.id));
        }
        if !ids.insert(e.id.as_str()) {
            return bad(&format!("episodes[{i}].id"), format!("duplicate episode id `{}`", e.id));
        }
        match m.splits.get(&e.split) {
            Some(list) if list.contains(&e.id) => {}
            _ => {
                return bad(
                    &format!("episodes[{i}].split"),
                    format!("episode `{}` is not listed in split `{}`", e.id, e.split),
                );
            }
        }
    }
    for (name, list) in &m.splits {
        for id in list {
            if !m.episodes.iter().any(|e| &e.id == id && &e.split == name) {
                return bad(&format!("splits.{name}"), format!("episode `{id}` has no entry of this split"));
            }
        }
    }
    let frames: usize = m.episodes.iter().map(|e| e.num_frames).sum();
    if m.counts.episodes != m.episodes.len() {
        return bad(
            "counts.episodes",
            format!("is {}, the list has {}", m.counts.episodes, m.episodes.len()),
        );
    }
    if m.counts.frames != frames {
        return bad("counts.frames", format!("is {}, the episodes have {frames}", m.counts.frames));
    }
    Ok(())
}

/// Whether a 3×4 `[R | t]` is finite with `R` a rotation (`‖RᵀR − I‖∞ < 1e-4`, `det R ≈ 1`).
fn is_rotation(m: &[[f64; 4]; 3]) -> bool {
    m.iter().flatten().all(|v| v.is_finite()) && Rigid::from_3x4(m).orthonormality_error() < 1e-4
}

fn is_simple_name(s: &str) -> bool {
    !s.is_empty() && s != "." && s != ".." && !s.contains(['/', '\\'])
}

fn check_intrinsics(path: &Path, id: &str, field: &str, k: &Intrinsics) -> Result<()> {
    let ok = [k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite())
        && k.fx > 0.0
        && k.fy > 0.0
        && k.width > 0
        && k.height > 0;
    if ok {
        Ok(())
    } else {
        Err(DatasetError::new(path, format!("invalid intrinsics {k:?}")).episode(id).field(field))
    }
}

fn tensor<'a>(
    st: &'a SafeTensors<'a>,
    path: &Path,
    id: &str,
    name: &str,
    dtype: Dtype,
    shape: &[usize],
) -> Result<TensorView<'a>> {
    let t =
        st.tensor(name).map_err(|_| DatasetError::new(path, "array is missing").episode(id).field(name))?;
    if t.dtype() != dtype {
        return Err(DatasetError::new(path, format!("dtype {:?}, expected {dtype:?}", t.dtype()))
            .episode(id)
            .field(name));
    }
    if t.shape() != shape {
        let what = if t.shape().len() == shape.len() && t.shape()[0] != shape[0] {
            format!(
                "shape {:?}, expected {:?}: {} frames, but episode.json says {}",
                t.shape(),
                shape,
                t.shape()[0],
                shape[0]
            )
        } else if t.shape().len() >= 2
            && shape.len() >= 2
            && t.shape()[1] != shape[1]
            && shape[1] == NUM_JOINTS
        {
            format!(
                "shape {:?}, expected {:?}: {} joints, the protocol has 42",
                t.shape(),
                shape,
                t.shape()[1]
            )
        } else {
            format!("shape {:?}, expected {:?}", t.shape(), shape)
        };
        return Err(DatasetError::new(path, what).episode(id).field(name));
    }
    Ok(t)
}

fn le_f32(b: &[u8]) -> impl Iterator<Item = f32> + '_ {
    b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}

fn le_f64(b: &[u8]) -> impl Iterator<Item = f64> + '_ {
    b.chunks_exact(8).map(|c| f64::from_le_bytes(std::array::from_fn(|i| c[i])))
}

/// Reads and validates one episode directory (without a manifest; [`Benchmark::load_episode`]
/// also checks it against the manifest).
pub fn read_episode(dir: &Path) -> Result<Episode> {
    let meta_path = dir.join(EPISODE_FILE);
    let text = std::fs::read_to_string(&meta_path).map_err(|e| DatasetError::io(&meta_path, e))?;
    let meta: EpisodeMeta = parse_json(&meta_path, &text)?;
    validate_meta(&meta_path, &meta)?;
    let arrays = read_arrays(&dir.join(ARRAYS_FILE), &meta.id, meta.num_frames)?;
    let ep = Episode {
        dir: dir.to_path_buf(),
        meta,
        poses: arrays.poses,
        valid: arrays.valid,
        ego_visible: arrays.ego_visible,
        ego_extrinsics: arrays.ego_extrinsics,
    };
    check_frame_files(&ep)?;
    Ok(ep)
}

/// Checks `episode.json` at `meta_path`: the frame count and rate, the cameras, the frame
/// directories, the exo views and the instructions.
fn validate_meta(meta_path: &Path, meta: &EpisodeMeta) -> Result<()> {
    let id = &meta.id;
    let n = meta.num_frames;
    let err = |field: &str, msg: String| DatasetError::new(meta_path, msg).episode(id).field(field);
    if n == 0 {
        return Err(err("num_frames", "an episode needs at least one frame".into()));
    }
    if !(meta.fps.is_finite() && meta.fps > 0.0) {
        return Err(err("fps", format!("must be a positive number, is {}", meta.fps)));
    }
    check_intrinsics(meta_path, id, "ego.intrinsics", &meta.ego.intrinsics)?;
    let dirs = std::iter::once(("ego.frames".to_string(), &meta.ego.frames))
        .chain(meta.exo.iter().enumerate().map(|(v, x)| (format!("exo[{v}].frames"), &x.frames)));
    for (field, d) in dirs {
        if !is_simple_name(d) {
            return Err(err(&field, format!("`{d}` is not a plain directory name")));
        }
    }
    for (v, x) in meta.exo.iter().enumerate() {
        if x.num_frames == 0 {
            return Err(err(&format!("exo[{v}].num_frames"), "an exo view needs at least one frame".into()));
        }
        if let Some(k) = &x.intrinsics {
            check_intrinsics(meta_path, id, &format!("exo[{v}].intrinsics"), k)?;
        }
        if let Some(m) = &x.extrinsic
            && !is_rotation(m)
        {
            return Err(err(&format!("exo[{v}].extrinsic"), "rotation part is not a rotation".into()));
        }
        if let Alignment::Linear { scale, offset } = x.alignment
            && !(scale.is_finite() && offset.is_finite() && scale > 0.0)
        {
            return Err(err(
                &format!("exo[{v}].alignment"),
                format!("scale {scale} / offset {offset} invalid"),
            ));
        }
    }
    for (i, s) in meta.instructions.iter().enumerate() {
        if s.start > s.end || s.end >= n {
            return Err(err(
                &format!("instructions[{i}]"),
                format!("frames {}..={} are not inside 0..{n}", s.start, s.end),
            ));
        }
        if s.text.trim().is_empty() {
            return Err(err(&format!("instructions[{i}].text"), "empty instruction".into()));
        }
    }
    Ok(())
}

/// The dense arrays of an episode, per frame.
struct Arrays {
    poses: Vec<Pose>,
    valid: Vec<Validity>,
    ego_visible: Vec<Validity>,
    ego_extrinsics: Vec<Rigid>,
}

/// Reads and checks `arrays.safetensors` at `arr_path` of the episode `id` of `n` frames: every
/// array is there with its dtype and shape before any is decoded.
fn read_arrays(arr_path: &Path, id: &str, n: usize) -> Result<Arrays> {
    let bytes = std::fs::read(arr_path).map_err(|e| DatasetError::io(arr_path, e).episode(id))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| DatasetError::new(arr_path, format!("not a safetensors file: {e}")).episode(id))?;
    let pose_t = tensor(&st, arr_path, id, "pose_mm", Dtype::F32, &[n, NUM_JOINTS, 3])?;
    let valid_t = tensor(&st, arr_path, id, "pose_valid", Dtype::U8, &[n, NUM_JOINTS])?;
    let ext_t = tensor(&st, arr_path, id, "ego_extrinsics", Dtype::F64, &[n, 3, 4])?;
    let (poses, valid) = decode_poses(arr_path, id, n, pose_t.data(), valid_t.data())?;
    let ego_extrinsics = decode_extrinsics(arr_path, id, n, ext_t.data())?;
    let ego_visible = match st.names().contains(&"ego_visible") {
        true => {
            let t = tensor(&st, arr_path, id, "ego_visible", Dtype::U8, &[n, NUM_JOINTS])?;
            decode_flags(arr_path, id, n, t.data(), "ego_visible")?
        }
        false => valid.clone(),
    };
    Ok(Arrays { poses, valid, ego_visible, ego_extrinsics })
}

/// The poses and validity of `n` frames from the bytes of `pose_mm` and `pose_valid`: a flag is
/// 0 or 1, a valid joint is finite, an invalid one is zeroed whatever the file holds.
fn decode_poses(
    arr_path: &Path,
    id: &str,
    n: usize,
    pose_bytes: &[u8],
    vbytes: &[u8],
) -> Result<(Vec<Pose>, Vec<Validity>)> {
    let coords: Vec<f32> = le_f32(pose_bytes).collect();
    let valid = decode_flags(arr_path, id, n, vbytes, "pose_valid")?;
    let mut poses = Vec::with_capacity(n);
    for (t, v) in valid.iter().enumerate() {
        let mut p: Pose = [[0.0; 3]; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            if v[j] {
                let c = &coords[(t * NUM_JOINTS + j) * 3..][..3];
                if c.iter().any(|x| !x.is_finite()) {
                    return Err(DatasetError::new(
                        arr_path,
                        format!(
                            "joint {j} ({}) is valid but has a non-finite coordinate {c:?}",
                            hands::joints::joint_name(j)
                        ),
                    )
                    .episode(id)
                    .frame(t)
                    .field("pose_mm"));
                }
                p[j] = [c[0], c[1], c[2]];
            }
        }
        poses.push(p);
    }
    Ok((poses, valid))
}

/// The per-joint flags of `n` frames from the bytes of the U8 array `field`: each 0 or 1.
fn decode_flags(arr_path: &Path, id: &str, n: usize, bytes: &[u8], field: &str) -> Result<Vec<Validity>> {
    (0..n)
        .map(|t| {
            let mut v: Validity = [false; NUM_JOINTS];
            for (j, flag) in v.iter_mut().enumerate() {
                *flag = match bytes[t * NUM_JOINTS + j] {
                    0 => false,
                    1 => true,
                    x => {
                        return Err(DatasetError::new(
                            arr_path,
                            format!("joint {j} has {x}, expected 0 or 1"),
                        )
                        .episode(id)
                        .frame(t)
                        .field(field));
                    }
                };
            }
            Ok(v)
        })
        .collect()
}

/// The `n` world→ego camera transforms from the bytes of `ego_extrinsics`, each checked to be a
/// rotation.
fn decode_extrinsics(arr_path: &Path, id: &str, n: usize, ext_bytes: &[u8]) -> Result<Vec<Rigid>> {
    let ext: Vec<f64> = le_f64(ext_bytes).collect();
    let mut ego_extrinsics = Vec::with_capacity(n);
    for t in 0..n {
        let m: [[f64; 4]; 3] = std::array::from_fn(|i| std::array::from_fn(|k| ext[t * 12 + i * 4 + k]));
        if !is_rotation(&m) {
            return Err(DatasetError::new(arr_path, "rotation part is not a rotation")
                .episode(id)
                .frame(t)
                .field("ego_extrinsics"));
        }
        ego_extrinsics.push(Rigid::from_3x4(&m));
    }
    Ok(ego_extrinsics)
}

/// Every frame file of the episode is there: the ego frames, then each exo view's.
fn check_frame_files(ep: &Episode) -> Result<()> {
    let id = &ep.meta.id;
    let ego = &ep.meta.ego.intrinsics;
    for t in 0..ep.meta.num_frames {
        check_frame(&ep.ego_frame_path(t), id, t, "ego", "ego.frames", (ego.width, ego.height))?;
    }
    for (v, x) in ep.meta.exo.iter().enumerate() {
        // An exo view without intrinsics (EgoMe) has no stated size: its first frame sets it.
        let mut size = x.intrinsics.as_ref().map(|k| (k.width, k.height));
        for t in 0..x.num_frames {
            let p = ep.exo_frame_path(v, t);
            let field = format!("exo[{v}].frames");
            let got = check_frame(&p, id, t, "exo", &field, size.unwrap_or((0, 0)))?;
            size.get_or_insert(got);
        }
    }
    Ok(())
}

/// Checks that frame file `p` (frame `t` of `kind` of episode `id`) exists and that its image
/// header gives `want` = (width, height) pixels; `(0, 0)` accepts any size. Returns the size
/// read. Only the header is decoded.
fn check_frame(
    p: &Path,
    id: &str,
    t: usize,
    kind: &str,
    field: &str,
    want: (u32, u32),
) -> Result<(u32, u32)> {
    let err = |msg: String| DatasetError::new(p, msg).episode(id).frame(t).field(field);
    if !p.is_file() {
        return Err(err(format!("{kind} frame file is missing")));
    }
    let got = ::image::image_dimensions(p).map_err(|e| err(format!("not a readable {kind} image: {e}")))?;
    if want != (0, 0) && got != want {
        return Err(err(format!(
            "{kind} frame is {}×{} px, the camera's intrinsics say {}×{}",
            got.0, got.1, want.0, want.1
        )));
    }
    Ok(got)
}

struct Owned {
    dtype: Dtype,
    shape: Vec<usize>,
    data: Vec<u8>,
}

impl safetensors::View for &Owned {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> std::borrow::Cow<'_, [u8]> {
        std::borrow::Cow::Borrowed(&self.data)
    }
    fn data_len(&self) -> usize {
        self.data.len()
    }
}

/// The dense per-frame arrays of an episode to write (each one entry per frame).
#[derive(Debug, Clone, Copy)]
pub struct EpisodeArrays<'a> {
    /// Poses, mm, ego camera of each frame.
    pub poses: &'a [Pose],
    /// Joint validity.
    pub valid: &'a [Validity],
    /// Ego visibility (`None`: not written, read back as `valid`).
    pub ego_visible: Option<&'a [Validity]>,
    /// World→ego-camera transforms.
    pub ego_extrinsics: &'a [Rigid],
}

/// Writes `episode.json` and `arrays.safetensors` of an episode into `dir` (created if needed),
/// each atomically. Frames are written by the caller into the directories `meta` names.
pub fn write_episode(dir: &Path, meta: &EpisodeMeta, a: EpisodeArrays<'_>) -> Result<()> {
    let EpisodeArrays { poses, valid, ego_visible, ego_extrinsics } = a;
    let n = meta.num_frames;
    let path = dir.join(ARRAYS_FILE);
    for (field, len) in [
        ("pose_mm", poses.len()),
        ("pose_valid", valid.len()),
        ("ego_visible", ego_visible.map_or(n, <[Validity]>::len)),
        ("ego_extrinsics", ego_extrinsics.len()),
    ] {
        if len != n {
            return Err(DatasetError::new(&path, format!("{len} frames, episode.json says {n}"))
                .episode(&meta.id)
                .field(field));
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
    let mut coords = Vec::with_capacity(n * NUM_JOINTS * 12);
    let mut flags = Vec::with_capacity(n * NUM_JOINTS);
    for (p, v) in poses.iter().zip(valid) {
        for j in 0..NUM_JOINTS {
            let c = if v[j] { p[j] } else { [0.0; 3] };
            c.iter().for_each(|x| coords.extend_from_slice(&x.to_le_bytes()));
            flags.push(v[j] as u8);
        }
    }
    let ext: Vec<u8> = ego_extrinsics
        .iter()
        .flat_map(|r| r.to_3x4().into_iter().flatten())
        .flat_map(f64::to_le_bytes)
        .collect();
    let mut arrays = vec![
        ("pose_mm", Owned { dtype: Dtype::F32, shape: vec![n, NUM_JOINTS, 3], data: coords }),
        ("pose_valid", Owned { dtype: Dtype::U8, shape: vec![n, NUM_JOINTS], data: flags }),
        ("ego_extrinsics", Owned { dtype: Dtype::F64, shape: vec![n, 3, 4], data: ext }),
    ];
    if let Some(vis) = ego_visible {
        let data = vis.iter().flat_map(|v| v.iter().map(|&x| x as u8)).collect();
        arrays.push(("ego_visible", Owned { dtype: Dtype::U8, shape: vec![n, NUM_JOINTS], data }));
    }
    let bytes = safetensors::serialize(arrays.iter().map(|(k, v)| (*k, v)), None)
        .map_err(|e| DatasetError::new(&path, format!("cannot serialise arrays: {e}")))?;
    write_atomic(&path, &bytes).map_err(|e| DatasetError::io(&path, e))?;
    let meta_path = dir.join(EPISODE_FILE);
    let json = serde_json::to_vec_pretty(meta).map_err(|e| DatasetError::new(&meta_path, e.to_string()))?;
    write_atomic(&meta_path, &json).map_err(|e| DatasetError::io(&meta_path, e))
}

/// Writes `manifest.json` into `root` atomically, after validating it.
pub fn write_manifest(root: &Path, manifest: &Manifest) -> Result<()> {
    let path = root.join(MANIFEST_FILE);
    validate_manifest(&path, manifest)?;
    let json = serde_json::to_vec_pretty(manifest).map_err(|e| DatasetError::new(&path, e.to_string()))?;
    write_atomic(&path, &json).map_err(|e| DatasetError::io(&path, e))
}

/// Builds a manifest (with its counts) from the episode entries.
pub fn make_manifest(
    benchmark: &str,
    fps: f64,
    episodes: Vec<EpisodeEntry>,
    source: serde_json::Value,
) -> Manifest {
    let mut splits: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for e in &episodes {
        splits.entry(e.split.clone()).or_default().push(e.id.clone());
    }
    let counts = Counts { episodes: episodes.len(), frames: episodes.iter().map(|e| e.num_frames).sum() };
    Manifest {
        format: MANIFEST_FORMAT.to_string(),
        version: FORMAT_VERSION,
        benchmark: benchmark.to_string(),
        fps,
        splits,
        episodes,
        counts,
        source,
    }
}
