//! CALVIN's dataset on disk (mees/calvin, `task_*` directories; docs/robot.md) and the windows its
//! loader (`calvin_agent.datasets.disk_dataset.DiskDataset` over `BaseDataset`) cuts from it.
//!
//! A split directory (`task_ABC_D/training`, `…/validation`) holds one `episode_%07d.npz` per
//! 30 Hz frame, named by a global frame id; `ep_start_end_ids.npy` lists the inclusive frame-id
//! ranges of contiguous recordings; `lang_annotations/auto_lang_ann.npy` (a pickled dict) the
//! language annotations, each an instruction, a task name and an inclusive frame range;
//! `statistics.yaml` the normalisation statistics. The pickle and the YAML are converted once by
//! `scripts/calvin_to_json.py` into `lang_annotations/auto_lang_ann.json`,
//! `lang_annotations/auto_lang_ann_emb.npy` and `statistics.json`, which this reader reads.
//!
//! Windows follow CALVIN's loader exactly (tested against `scripts/calvin_fixture.py`):
//! - language windows ([`Split::lang_lookup`]): for annotation `i` with range `[s, e]`, a window
//!   may start at every frame `s ≤ idx < e + 1 − min_window` (every `skip_frames`-th);
//! - vision windows ([`Split::vision_lookup`]): the same over every recording of
//!   `ep_start_end_ids`;
//! - a window's length ([`Lookup::window_size`]) lies in `[min_window, limit]`, where the limit is
//!   `max_window` unless the next lookup entries leave the recording (or the lookup ends); in
//!   training it is drawn uniformly, in validation it is `min_window + fnv1_32(str(idx)) % range`
//!   so that every epoch sees the same sizes;
//! - padding to `max_window` ([`Split::load_window`]) repeats the last observation, and for
//!   relative actions pads the six motion dimensions with zeros and repeats the gripper's.

use crate::npy::{Array, Dtype, read_npy, read_npz};
use crate::{DatasetError, Result};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The directory of the language annotations inside a split.
pub const LANG_DIR: &str = "lang_annotations";
/// Dimensions of CALVIN's actions (absolute and relative): xyz, Euler xyz, gripper.
pub const ACTION_DIM: usize = 7;

/// An image of a frame, `[height, width, channels]` bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// Channels (3 for RGB).
    pub channels: usize,
    /// Row-major `[height, width, channels]`.
    pub data: Vec<u8>,
}

/// What a policy reads and predicts of one frame (`episode_%07d.npz`; depth and tactile arrays
/// are not read).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// The static camera, `rgb_static` (200 × 200 in CALVIN).
    pub rgb_static: Image,
    /// The wrist camera, `rgb_gripper` (84 × 84 in CALVIN).
    pub rgb_gripper: Image,
    /// `actions`: absolute TCP position (3, world), Euler angles (3), gripper (−1 close, +1 open).
    pub actions: [f32; ACTION_DIM],
    /// `rel_actions`: position and Euler deltas scaled to [−1, 1] (×50, ×20, clipped), gripper.
    pub rel_actions: [f32; ACTION_DIM],
    /// `robot_obs`: TCP position, Euler angles, gripper width, 7 arm joints, gripper action (15).
    pub robot_obs: Vec<f32>,
    /// `scene_obs`: the articulated objects and the blocks (24).
    pub scene_obs: Vec<f32>,
}

/// One language annotation.
#[derive(Debug, Clone, PartialEq)]
pub struct LangAnnotation {
    /// The instruction (`language.ann`).
    pub text: String,
    /// The task name (`language.task`, one of CALVIN's 34).
    pub task: String,
    /// First frame id (inclusive).
    pub start: usize,
    /// Last frame id (inclusive).
    pub end: usize,
}

/// The window parameters of CALVIN's loader (its `lang` dataset config: 16–32 frames in HULC's,
/// a fixed length in GR-1's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowConfig {
    /// Shortest window.
    pub min_window: usize,
    /// Longest window, and the padded length.
    pub max_window: usize,
    /// Every `skip_frames`-th start of a language annotation is kept (≥ 1).
    pub skip_frames: usize,
}

/// The loader's index: the start frame of every window and, for language windows, its
/// annotation.
#[derive(Debug, Clone, PartialEq)]
pub struct Lookup {
    /// Start frame id of each window (`episode_lookup`).
    pub episode: Vec<usize>,
    /// Annotation index of each window (`lang_lookup`; `None` for vision windows).
    pub lang: Option<Vec<usize>>,
}

/// A loaded window, padded to `max_window`.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// The frames read (`len` of them, unpadded).
    pub frames: Vec<Frame>,
    /// Relative actions, `max_window` rows: the motion part zero-padded, the gripper repeated.
    pub rel_actions: Vec<[f32; ACTION_DIM]>,
    /// Absolute actions, `max_window` rows, the last repeated.
    pub actions: Vec<[f32; ACTION_DIM]>,
    /// `robot_obs`, `max_window` rows, the last repeated.
    pub robot_obs: Vec<Vec<f32>>,
    /// Frames before padding.
    pub len: usize,
    /// The window's annotation, for a language window.
    pub lang: Option<usize>,
}

/// FNV-1 32-bit (multiply by the prime, then xor each byte), as `pyhash.fnv1_32`, which CALVIN
/// uses for the validation window sizes.
pub fn fnv1_32(bytes: &[u8]) -> u32 {
    let mut h: u32 = 2_166_136_261;
    for &b in bytes {
        h = h.wrapping_mul(16_777_619);
        h ^= b as u32;
    }
    h
}

/// One split directory of a CALVIN dataset.
#[derive(Debug, Clone)]
pub struct Split {
    dir: PathBuf,
    /// Digits of the frame ids in the file names (7 in CALVIN).
    digits: usize,
    /// Whether this is a validation split (its path names `validation`), which fixes the window
    /// sizes by hash.
    pub validation: bool,
    /// Inclusive frame-id ranges of the contiguous recordings (`ep_start_end_ids.npy`).
    pub recordings: Vec<(usize, usize)>,
    /// The language annotations (empty for a split without them).
    pub lang: Vec<LangAnnotation>,
    /// CALVIN's sentence embeddings of the annotations, `[N, dim]` float32, where converted.
    pub lang_emb: Option<Array>,
    /// `statistics.json` (the converted `statistics.yaml`), where present.
    pub statistics: Option<serde_json::Value>,
}

#[derive(Deserialize)]
struct LangFile {
    language: LangPart,
    info: InfoPart,
}

#[derive(Deserialize)]
struct LangPart {
    ann: Vec<String>,
    task: Vec<String>,
}

#[derive(Deserialize)]
struct InfoPart {
    indx: Vec<(usize, usize)>,
}

impl Split {
    /// Opens a split directory: its recordings, its converted language annotations and
    /// statistics, and the digits of its frame file names. The path must name `training` or
    /// `validation`, as CALVIN's loader requires.
    pub fn open(dir: &Path) -> Result<Split> {
        let text = dir.to_string_lossy();
        let validation = text.contains("validation");
        if !validation && !text.contains("training") {
            return Err(DatasetError::new(
                dir,
                "a CALVIN split directory's path names `training` or `validation` (CALVIN's loader \
                 tells them apart by it)",
            ));
        }
        if !dir.is_dir() {
            return Err(DatasetError::new(dir, "not a directory"));
        }
        let ids_path = dir.join("ep_start_end_ids.npy");
        let ids = read_npy(&ids_path)?;
        if ids.shape.len() != 2 || ids.shape[1] != 2 {
            return Err(DatasetError::new(&ids_path, format!("shape {:?}, expected (E, 2)", ids.shape)));
        }
        let flat = ids.to_i64().map_err(|m| DatasetError::new(&ids_path, m))?;
        let mut recordings = Vec::with_capacity(flat.len() / 2);
        for (e, pair) in flat.chunks_exact(2).enumerate() {
            if pair[0] < 0 || pair[1] < pair[0] {
                return Err(DatasetError::new(
                    &ids_path,
                    format!(
                        "recording {e}: [{}, {}] is not an inclusive range of frame ids",
                        pair[0], pair[1]
                    ),
                )
                .field(format!("[{e}]")));
            }
            recordings.push((pair[0] as usize, pair[1] as usize));
        }
        let digits = frame_digits(dir)?;
        let (lang, lang_emb) = read_lang(dir)?;
        let stats_path = dir.join("statistics.json");
        let statistics = if stats_path.is_file() {
            Some(datasets::prepare::json::read_json::<serde_json::Value>(&stats_path)?)
        } else {
            None
        };
        Ok(Split { dir: dir.to_path_buf(), digits, validation, recordings, lang, lang_emb, statistics })
    }

    /// The split directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The file of frame `id`.
    pub fn frame_path(&self, id: usize) -> PathBuf {
        self.dir.join(format!("episode_{id:0width$}.npz", width = self.digits))
    }

    /// Reads frame `id`, checking every key it uses: dtype and shape.
    pub fn read_frame(&self, id: usize) -> Result<Frame> {
        let path = self.frame_path(id);
        if !path.is_file() {
            return Err(DatasetError::new(&path, "frame file is missing").frame(id));
        }
        let arrays = read_npz(&path)?;
        let get = |key: &str| -> Result<&Array> {
            arrays.get(key).ok_or_else(|| {
                DatasetError::new(
                    &path,
                    format!("no array `{key}` (it has {:?})", arrays.keys().collect::<Vec<_>>()),
                )
                .frame(id)
                .field(key)
            })
        };
        let bad = |key: &str, m: String| DatasetError::new(&path, m).frame(id).field(key);
        let image = |key: &str| -> Result<Image> {
            let a = get(key)?;
            if a.dtype != Dtype::U8 || a.shape.len() != 3 || a.shape[2] != 3 {
                return Err(bad(key, format!("{:?} {:?}, expected uint8 (H, W, 3)", a.dtype, a.shape)));
            }
            Ok(Image { height: a.shape[0], width: a.shape[1], channels: 3, data: a.data.clone() })
        };
        let vector = |key: &str, len: Option<usize>| -> Result<Vec<f32>> {
            let a = get(key)?;
            let v = a.to_f32().map_err(|m| bad(key, m))?;
            if a.shape.len() != 1 || len.is_some_and(|n| n != v.len()) {
                let want = len.map_or("(N,)".to_string(), |n| format!("({n},)"));
                return Err(bad(key, format!("shape {:?}, expected {want}", a.shape)));
            }
            if let Some(j) = v.iter().position(|x| !x.is_finite()) {
                return Err(bad(key, format!("entry {j} is not finite ({})", v[j])));
            }
            Ok(v)
        };
        let action = |key: &str| -> Result<[f32; ACTION_DIM]> {
            let v = vector(key, Some(ACTION_DIM))?;
            Ok(std::array::from_fn(|i| v[i]))
        };
        Ok(Frame {
            rgb_static: image("rgb_static")?,
            rgb_gripper: image("rgb_gripper")?,
            actions: action("actions")?,
            rel_actions: action("rel_actions")?,
            robot_obs: vector("robot_obs", None)?,
            scene_obs: vector("scene_obs", None)?,
        })
    }

    /// The language windows of CALVIN's loader (`_build_file_indices_lang`, not pretraining).
    pub fn lang_lookup(&self, cfg: &WindowConfig) -> Result<Lookup> {
        check_config(&self.dir, cfg)?;
        if self.lang.is_empty() {
            return Err(DatasetError::new(
                self.dir.join(LANG_DIR),
                "this split has no language annotations (lang_annotations/auto_lang_ann.json)",
            ));
        }
        let (mut episode, mut lang) = (Vec::new(), Vec::new());
        for (i, a) in self.lang.iter().enumerate() {
            if a.end < cfg.max_window {
                return Err(DatasetError::new(
                    self.dir.join(LANG_DIR),
                    format!("annotation {i} ends at frame {} < max_window {}", a.end, cfg.max_window),
                )
                .field(format!("info.indx[{i}]")));
            }
            for (cnt, idx) in (a.start..(a.end + 1).saturating_sub(cfg.min_window)).enumerate() {
                if cnt % cfg.skip_frames == 0 {
                    lang.push(i);
                    episode.push(idx);
                }
            }
        }
        Ok(Lookup { episode, lang: Some(lang) })
    }

    /// The vision windows of CALVIN's loader (`_build_file_indices`).
    pub fn vision_lookup(&self, cfg: &WindowConfig) -> Result<Lookup> {
        check_config(&self.dir, cfg)?;
        let mut episode = Vec::new();
        for (e, &(start, end)) in self.recordings.iter().enumerate() {
            if end <= cfg.max_window {
                return Err(DatasetError::new(
                    self.dir.join("ep_start_end_ids.npy"),
                    format!("recording {e} ends at frame {end} ≤ max_window {}", cfg.max_window),
                )
                .field(format!("[{e}]")));
            }
            episode.extend(start..(end + 1).saturating_sub(cfg.min_window));
        }
        Ok(Lookup { episode, lang: None })
    }

    /// Reads window `idx` of `lookup` with `size` frames (from [`Lookup::window_size`]), padded
    /// to `cfg.max_window` as CALVIN pads it.
    pub fn load_window(
        &self,
        lookup: &Lookup,
        idx: usize,
        size: usize,
        cfg: &WindowConfig,
    ) -> Result<Window> {
        let start = *lookup.episode.get(idx).ok_or_else(|| {
            DatasetError::new(&self.dir, format!("window {idx} of a lookup of {}", lookup.episode.len()))
        })?;
        if size == 0 || size > cfg.max_window {
            return Err(DatasetError::new(
                &self.dir,
                format!("window size {size} outside 1..={}", cfg.max_window),
            ));
        }
        let frames: Vec<Frame> =
            (start..start + size).map(|id| self.read_frame(id)).collect::<Result<_>>()?;
        // np.stack in CALVIN's loader needs equal shapes.
        let first = &frames[0];
        for (k, f) in frames.iter().enumerate().skip(1) {
            let same = |a: &Image, b: &Image| (a.height, a.width) == (b.height, b.width);
            if !same(&f.rgb_static, &first.rgb_static)
                || !same(&f.rgb_gripper, &first.rgb_gripper)
                || f.robot_obs.len() != first.robot_obs.len()
                || f.scene_obs.len() != first.scene_obs.len()
            {
                return Err(DatasetError::new(
                    self.frame_path(start + k),
                    format!("array shapes differ from those of frame {start} in the same window"),
                )
                .frame(start + k));
            }
        }
        let pad = cfg.max_window - size;
        let last = &frames[size - 1];
        let mut rel_actions: Vec<[f32; ACTION_DIM]> = frames.iter().map(|f| f.rel_actions).collect();
        let mut rel_pad = [0.0; ACTION_DIM];
        rel_pad[ACTION_DIM - 1] = last.rel_actions[ACTION_DIM - 1];
        rel_actions.extend(std::iter::repeat_n(rel_pad, pad));
        let mut actions: Vec<[f32; ACTION_DIM]> = frames.iter().map(|f| f.actions).collect();
        actions.extend(std::iter::repeat_n(last.actions, pad));
        let mut robot_obs: Vec<Vec<f32>> = frames.iter().map(|f| f.robot_obs.clone()).collect();
        robot_obs.extend(std::iter::repeat_n(last.robot_obs.clone(), pad));
        let lang = lookup.lang.as_ref().map(|l| l[idx]);
        Ok(Window { frames, rel_actions, actions, robot_obs, len: size, lang })
    }
}

impl Lookup {
    /// Number of windows.
    pub fn len(&self) -> usize {
        self.episode.len()
    }

    /// Whether there is no window.
    pub fn is_empty(&self) -> bool {
        self.episode.is_empty()
    }

    /// The longest window that may start at lookup index `idx` (`_get_window_size`'s limit):
    /// `max_window`, unless the lookup ends or its next entries stop being consecutive frames
    /// within `max_window − min_window` of it.
    pub fn max_window(&self, idx: usize, cfg: &WindowConfig) -> usize {
        let diff = cfg.max_window - cfg.min_window;
        let n = self.episode.len();
        if n <= idx + diff {
            return cfg.min_window + n - idx - 1;
        }
        if self.episode[idx + diff] != self.episode[idx] + diff {
            let steps = (0..=diff).find(|&k| self.episode[idx + k] != self.episode[idx] + k).unwrap_or(diff);
            return cfg.max_window.min(cfg.min_window + steps - 1);
        }
        cfg.max_window
    }

    /// The length of window `idx`: `min_window` when it equals `max_window`; else, in a
    /// validation split, `min_window + fnv1_32(decimal idx) % (limit − min_window + 1)`, and in
    /// training a uniform draw in `[min_window, limit]` from `draw(n)` (a number below n).
    pub fn window_size(
        &self,
        idx: usize,
        cfg: &WindowConfig,
        validation: bool,
        draw: &mut dyn FnMut(usize) -> usize,
    ) -> usize {
        if cfg.min_window == cfg.max_window {
            return cfg.max_window;
        }
        let limit = self.max_window(idx, cfg);
        let range = limit + 1 - cfg.min_window;
        if validation {
            cfg.min_window + fnv1_32(idx.to_string().as_bytes()) as usize % range
        } else {
            cfg.min_window + draw(range)
        }
    }
}

fn check_config(dir: &Path, cfg: &WindowConfig) -> Result<()> {
    if cfg.min_window == 0 || cfg.min_window > cfg.max_window || cfg.skip_frames == 0 {
        return Err(DatasetError::new(
            dir,
            format!(
                "window sizes {}..={} with skip_frames {}: need 1 ≤ min ≤ max and skip_frames ≥ 1",
                cfg.min_window, cfg.max_window, cfg.skip_frames
            ),
        ));
    }
    Ok(())
}

/// The digits of the frame ids in a split's file names, from its first `episode_<digits>.npz`
/// (CALVIN's `lookup_naming_pattern`).
fn frame_digits(dir: &Path) -> Result<usize> {
    let entries = std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))?;
    let mut first: Option<String> = None;
    for e in entries {
        let name = e.map_err(|e| DatasetError::io(dir, e))?.file_name().to_string_lossy().into_owned();
        if let Some(digits) = name.strip_prefix("episode_").and_then(|n| n.strip_suffix(".npz"))
            && !digits.is_empty()
            && digits.bytes().all(|b| b.is_ascii_digit())
            && first.as_ref().is_none_or(|f| name < *f)
        {
            first = Some(name);
        }
    }
    let name =
        first.ok_or_else(|| DatasetError::new(dir, "no frame file `episode_<id>.npz` in this directory"))?;
    Ok(name.len() - "episode_".len() - ".npz".len())
}

/// The converted language annotations and embeddings of a split (none where it has no
/// `lang_annotations`).
fn read_lang(dir: &Path) -> Result<(Vec<LangAnnotation>, Option<Array>)> {
    let lang_dir = dir.join(LANG_DIR);
    let json_path = lang_dir.join("auto_lang_ann.json");
    if !json_path.is_file() {
        let pickled = lang_dir.join("auto_lang_ann.npy");
        if pickled.is_file() {
            return Err(DatasetError::new(
                &pickled,
                format!(
                    "CALVIN's annotations are a pickle, which only Python reads: convert them once \
                     with `python3 scripts/calvin_to_json.py {}` (writes auto_lang_ann.json)",
                    dir.display()
                ),
            ));
        }
        return Ok((Vec::new(), None));
    }
    let file: LangFile = datasets::prepare::json::read_json(&json_path)?;
    let n = file.language.ann.len();
    for (what, len) in [("language.task", file.language.task.len()), ("info.indx", file.info.indx.len())] {
        if len != n {
            return Err(
                DatasetError::new(&json_path, format!("{len} entries, language.ann has {n}")).field(what)
            );
        }
    }
    let mut out = Vec::with_capacity(n);
    for (i, ((text, task), (start, end))) in
        file.language.ann.into_iter().zip(file.language.task).zip(file.info.indx).enumerate()
    {
        if end < start {
            return Err(DatasetError::new(
                &json_path,
                format!("range [{start}, {end}] ends before it starts"),
            )
            .field(format!("info.indx[{i}]")));
        }
        out.push(LangAnnotation { text, task, start, end });
    }
    let emb_path = lang_dir.join("auto_lang_ann_emb.npy");
    let emb = if emb_path.is_file() {
        let a = read_npy(&emb_path)?;
        if a.dtype != Dtype::F32 || a.shape.len() != 2 || a.shape[0] != n {
            return Err(DatasetError::new(
                &emb_path,
                format!("{:?} {:?}, expected float32 ({n}, dim)", a.dtype, a.shape),
            ));
        }
        Some(a)
    } else {
        None
    };
    Ok((out, emb))
}
