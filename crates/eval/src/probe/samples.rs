//! The samples of the probes: every frame of every episode of a split, with one feature vector
//! per token family (read from the feature cache, or the exo frame's pixels) and the wrist targets
//! (the pose of the frame, and its projection into exo view 0).

use std::path::{Path, PathBuf};

use datasets::Episode;
use datasets::image::{box_resample, read_image};
use encoders::{CacheSpec, EpisodeFeatures, FeatureArray, FeatureCache};
use hands::camera::Vec3;
use hands::joints::Hand;
use hands::{Intrinsics, Rigid};

use super::ProbeError;
use super::ridge::Matrix;

/// A token family: one feature vector per ego frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    /// Ego MAE CLS token (`ego.mae` row 0).
    EgoMaeCls,
    /// Mean of the ego MAE patch tokens (`ego.mae` rows 1..).
    EgoMaePatchMean,
    /// All ego MAE patch tokens, concatenated in patch order.
    EgoMaePatches,
    /// Ego DINOv2 CLS token (`ego.dinov2` row 0).
    EgoDinoCls,
    /// Mean of the ego DINOv2 patch tokens.
    EgoDinoPatchMean,
    /// MAE CLS of exo view v at the aligned exo frame.
    ExoMaeCls(usize),
    /// Mean of the MAE patch tokens of exo view v at the aligned exo frame.
    ExoMaePatchMean(usize),
    /// All MAE patch tokens of exo view v at the aligned exo frame, concatenated.
    ExoMaePatches(usize),
    /// CLIP text embedding (L2-normalised) of the instruction used at the frame
    /// (`Episode::instruction_index_at`).
    Text,
    /// The aligned frame of exo view v box-filtered to `s × s` RGB, values in [0, 1].
    ExoPixels(usize),
}

impl Family {
    /// Stable key (JSON, `--json`).
    pub fn key(&self) -> String {
        match self {
            Family::EgoMaeCls => "ego.mae.cls".into(),
            Family::EgoMaePatchMean => "ego.mae.patch_mean".into(),
            Family::EgoMaePatches => "ego.mae.patches".into(),
            Family::EgoDinoCls => "ego.dinov2.cls".into(),
            Family::EgoDinoPatchMean => "ego.dinov2.patch_mean".into(),
            Family::ExoMaeCls(v) => format!("exo.{v}.mae.cls"),
            Family::ExoMaePatchMean(v) => format!("exo.{v}.mae.patch_mean"),
            Family::ExoMaePatches(v) => format!("exo.{v}.mae.patches"),
            Family::Text => "text.clip".into(),
            Family::ExoPixels(v) => format!("exo.{v}.pixels"),
        }
    }

    /// Name in the table.
    pub fn label(&self, pixels: u32) -> String {
        match self {
            Family::EgoMaeCls => "ego MAE CLS".into(),
            Family::EgoMaePatchMean => "ego MAE patch mean".into(),
            Family::EgoMaePatches => "ego MAE patches (all)".into(),
            Family::EgoDinoCls => "ego DINOv2 CLS".into(),
            Family::EgoDinoPatchMean => "ego DINOv2 patch mean".into(),
            Family::ExoMaeCls(v) => format!("exo{v} MAE CLS"),
            Family::ExoMaePatchMean(v) => format!("exo{v} MAE patch mean"),
            Family::ExoMaePatches(v) => format!("exo{v} MAE patches (all)"),
            Family::Text => "text (CLIP)".into(),
            Family::ExoPixels(v) => format!("exo{v} pixels {pixels}×{pixels}"),
        }
    }

    /// Width of the feature vector.
    pub fn dim(&self, spec: &CacheSpec, pixels: u32) -> usize {
        match self {
            Family::EgoMaeCls
            | Family::EgoMaePatchMean
            | Family::ExoMaeCls(_)
            | Family::ExoMaePatchMean(_) => spec.mae.dim,
            Family::EgoMaePatches | Family::ExoMaePatches(_) => {
                spec.mae.tokens.saturating_sub(1) * spec.mae.dim
            }
            Family::EgoDinoCls | Family::EgoDinoPatchMean => spec.dinov2.dim,
            Family::Text => spec.clip.dim,
            Family::ExoPixels(_) => (pixels * pixels * 3) as usize,
        }
    }

    /// Whether the family reads exo frame files instead of the cache.
    fn reads_frames(&self) -> bool {
        matches!(self, Family::ExoPixels(_))
    }
}

/// Whether the cache stores the exo patch tokens (then [`Family::ExoMaePatchMean`] and
/// [`Family::ExoMaePatches`] are probed).
///
/// This is the one place that knows how the cache lays out the exo views: `exo.<v>.mae`
/// `[T_v, 1 + Nm, Dm]`, CLS then patches (an older layout stored the CLS alone).
pub fn cache_has_exo_patches(spec: &CacheSpec) -> bool {
    spec.mae.tokens > 1
}

/// The MAE CLS and patch tokens (`1 + Nm` rows of `Dm`, CLS first) of frame `t` of exo view `v`.
fn exo_tokens(f: &EpisodeFeatures, v: usize, t: usize) -> Option<&[f32]> {
    frame_rows(f.exo_mae.get(v)?, t)
}

/// Frame `t` of a `[T, tokens, D]` (or `[T, D]`) array, as one slice.
fn frame_rows(a: &FeatureArray, t: usize) -> Option<&[f32]> {
    let per: usize = a.shape.iter().skip(1).product();
    a.data.get(t * per..(t + 1) * per)
}

/// Mean of the rows 1.. of `tokens` (`[1 + N, d]`) into `out` (`d`).
fn patch_mean(tokens: &[f32], d: usize, out: &mut [f64]) {
    let n = (tokens.len() / d).saturating_sub(1).max(1) as f64;
    out.fill(0.0);
    for row in tokens.chunks(d).skip(1) {
        for (o, v) in out.iter_mut().zip(row) {
            *o += f64::from(*v) / n;
        }
    }
}

/// A wrist target of the probes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// The wrist in the ego camera of the frame, mm (3D).
    EgoWrist(Hand),
    /// The wrist in pixels of exo view 0 (2D).
    ExoWrist(Hand),
}

impl Target {
    /// The four targets: right and left wrist, ego 3D then exo 2D.
    pub const ALL: [Target; 4] = [
        Target::EgoWrist(Hand::Right),
        Target::EgoWrist(Hand::Left),
        Target::ExoWrist(Hand::Right),
        Target::ExoWrist(Hand::Left),
    ];

    /// Stable key (`right_wrist.ego_mm`, `left_wrist.exo0_px`).
    pub fn key(&self) -> String {
        match self {
            Target::EgoWrist(h) => format!("{}_wrist.ego_mm", h.name()),
            Target::ExoWrist(h) => format!("{}_wrist.exo0_px", h.name()),
        }
    }

    /// Name in the table.
    pub fn label(&self) -> String {
        match self {
            Target::EgoWrist(h) => format!("{} wrist, ego 3D", h.name()),
            Target::ExoWrist(h) => format!("{} wrist, exo0 2D", h.name()),
        }
    }

    /// Unit of its error.
    pub fn unit(&self) -> &'static str {
        match self {
            Target::EgoWrist(_) => "mm",
            Target::ExoWrist(_) => "px",
        }
    }

    /// Its dimensions.
    pub fn dims(&self) -> usize {
        match self {
            Target::EgoWrist(_) => 3,
            Target::ExoWrist(_) => 2,
        }
    }
}

/// How many frames of a split a target uses, and why the others were left out.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct TargetCounts {
    /// Frames with the target.
    pub used: usize,
    /// Frames whose wrist joint is not valid.
    pub wrist_invalid: usize,
    /// Frames of episodes whose exo view 0 is missing or has no intrinsics or extrinsic.
    pub no_calibration: usize,
    /// Frames whose wrist is not in front of the exo camera.
    pub behind_camera: usize,
}

/// One target over the frames of a split.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetValues {
    /// `[frames, dims]`, zeros where absent.
    pub values: Matrix,
    /// Per frame: whether the target is there.
    pub present: Vec<bool>,
    /// The counts.
    pub counts: TargetCounts,
}

/// Every frame of the episodes of one split, ready for the probes.
#[derive(Debug, Clone, PartialEq)]
pub struct SplitSamples {
    /// The split's name.
    pub split: String,
    /// Its episode ids, in manifest order.
    pub episodes: Vec<String>,
    /// Per frame (row): index into `episodes`.
    pub episode_of: Vec<usize>,
    /// Per frame: its ego frame index.
    pub frame_of: Vec<usize>,
    /// Per family of the list it was loaded with, `[frames, dim]`.
    pub features: Vec<Matrix>,
    /// Per target of [`Target::ALL`].
    pub targets: Vec<TargetValues>,
}

/// A point in the ego camera of a frame (mm) in pixels of a calibrated exo view: ego → world with
/// the inverse of the frame's world→ego extrinsic, world → exo with the exo view's world→camera
/// extrinsic, then its intrinsics. `None` when the point is not in front of the exo camera.
pub fn ego_to_exo_pixels(
    p_ego: Vec3,
    ego_extrinsic: &Rigid,
    exo_extrinsic: &Rigid,
    k: &Intrinsics,
) -> Option<[f64; 2]> {
    let world = ego_extrinsic.inverse().apply(p_ego);
    k.project(exo_extrinsic.apply(world))
}

/// The calibration of exo view 0 of an episode, where it has one.
fn exo0_calibration(ep: &Episode) -> Option<(Rigid, Intrinsics)> {
    let v = ep.meta.exo.first()?;
    Some((Rigid::from_3x4(v.extrinsic.as_ref()?), v.intrinsics?))
}

/// The value of `target` at frame `t`, or why it is absent.
fn target_at(
    ep: &Episode,
    t: usize,
    target: Target,
    calib: Option<&(Rigid, Intrinsics)>,
) -> Result<Vec<f64>, Absent> {
    let (Target::EgoWrist(h) | Target::ExoWrist(h)) = target;
    let j = h.wrist();
    if !ep.valid[t][j] {
        return Err(Absent::WristInvalid);
    }
    let p = ep.poses[t][j].map(f64::from);
    match target {
        Target::EgoWrist(_) => Ok(p.to_vec()),
        Target::ExoWrist(_) => {
            let (ext, k) = calib.ok_or(Absent::NoCalibration)?;
            ego_to_exo_pixels(p, &ep.ego_extrinsics[t], ext, k)
                .map(|uv| uv.to_vec())
                .ok_or(Absent::BehindCamera)
        }
    }
}

enum Absent {
    WristInvalid,
    NoCalibration,
    BehindCamera,
}

/// Where the probes read from: the benchmark's episodes and the cache checked against them.
pub struct Source<'a> {
    /// The feature cache.
    pub cache: &'a FeatureCache,
    /// Its directory (for messages).
    pub cache_dir: &'a Path,
    /// Side of the pixel family's frames.
    pub pixels: u32,
}

impl Source<'_> {
    fn cache_error(&self, id: &str, field: &str, message: String) -> ProbeError {
        ProbeError::Cache {
            path: self.cache.episode_path(id),
            episode: Some(id.to_string()),
            field: Some(field.to_string()),
            message,
        }
    }

    /// The features of `ep`, checked against the cache's spec and the episode.
    fn episode_features(
        &self,
        ep: &Episode,
        split: &str,
        exo_views: usize,
    ) -> Result<EpisodeFeatures, ProbeError> {
        let id = ep.id();
        if !self.cache.manifest().episodes.contains_key(id) {
            return Err(ProbeError::Cache {
                path: self.cache_dir.join("manifest.json"),
                episode: Some(id.to_string()),
                field: None,
                message: format!(
                    "episode of split `{split}` is not in the cache (extracted from another benchmark, or the extraction is incomplete: rerun `exo2egopose extract`)"
                ),
            });
        }
        let f = self.cache.load_episode(id)?;
        let spec = self.cache.spec();
        let n = ep.num_frames();
        let want = |field: &str, got: &[usize], want: &[usize]| -> Result<(), ProbeError> {
            if got == want {
                Ok(())
            } else {
                Err(self.cache_error(
                    id,
                    field,
                    format!("shape {got:?}, expected {want:?} (episode.json and the cache manifest)"),
                ))
            }
        };
        want("ego.mae", &f.ego_mae.shape, &[n, spec.mae.tokens, spec.mae.dim])?;
        want("ego.dinov2", &f.ego_dinov2.shape, &[n, spec.dinov2.tokens, spec.dinov2.dim])?;
        want("text.clip", &f.text.shape, &[ep.meta.instructions.len(), spec.clip.dim])?;
        if f.exo_mae.len() < exo_views {
            return Err(self.cache_error(
                id,
                "exo",
                format!(
                    "{} exo view(s) in the cache, episode.json has {}",
                    f.exo_mae.len(),
                    ep.meta.exo.len()
                ),
            ));
        }
        for v in 0..exo_views {
            let name = format!("exo.{v}.mae");
            want(&name, &f.exo_mae[v].shape, &[ep.meta.exo[v].num_frames, spec.mae.tokens, spec.mae.dim])?;
        }
        Ok(f)
    }

    /// Loads the samples of the episodes `episodes` of split `split` for `families`.
    pub fn load(
        &self,
        split: &str,
        episodes: &[Episode],
        families: &[Family],
    ) -> Result<SplitSamples, ProbeError> {
        let spec = self.cache.spec();
        let dims: Vec<usize> = families.iter().map(|f| f.dim(spec, self.pixels)).collect();
        let exo_views = families
            .iter()
            .filter_map(|f| match f {
                Family::ExoMaeCls(v) | Family::ExoMaePatchMean(v) | Family::ExoMaePatches(v) => Some(v + 1),
                _ => None,
            })
            .max()
            .unwrap_or(0);
        let frames: usize = episodes.iter().map(Episode::num_frames).sum();
        let mut feats: Vec<Vec<f64>> = dims.iter().map(|d| Vec::with_capacity(frames * d)).collect();
        let mut targets: Vec<TargetValues> = Target::ALL
            .iter()
            .map(|t| TargetValues {
                values: Matrix::zeros(0, t.dims()),
                present: Vec::with_capacity(frames),
                counts: TargetCounts::default(),
            })
            .collect();
        let (mut episode_of, mut frame_of) = (Vec::with_capacity(frames), Vec::with_capacity(frames));
        for (e, ep) in episodes.iter().enumerate() {
            let f = self.episode_features(ep, split, exo_views)?;
            let mut pixels = PixelFrames::new(ep, self.pixels);
            let calib = exo0_calibration(ep);
            for t in 0..ep.num_frames() {
                episode_of.push(e);
                frame_of.push(t);
                for ((fam, d), out) in families.iter().zip(&dims).zip(feats.iter_mut()) {
                    let start = out.len();
                    out.resize(start + d, 0.0);
                    let row = &mut out[start..];
                    if fam.reads_frames() {
                        if let Family::ExoPixels(v) = fam {
                            row.copy_from_slice(pixels.get(*v, t)?);
                        }
                    } else {
                        self.fill(&f, ep, *fam, t, row)?;
                    }
                }
                for (target, tv) in Target::ALL.iter().zip(targets.iter_mut()) {
                    match target_at(ep, t, *target, calib.as_ref()) {
                        Ok(v) => {
                            tv.values.data.extend(v);
                            tv.present.push(true);
                            tv.counts.used += 1;
                        }
                        Err(why) => {
                            tv.values.data.extend(std::iter::repeat_n(0.0, target.dims()));
                            tv.present.push(false);
                            match why {
                                Absent::WristInvalid => tv.counts.wrist_invalid += 1,
                                Absent::NoCalibration => tv.counts.no_calibration += 1,
                                Absent::BehindCamera => tv.counts.behind_camera += 1,
                            }
                        }
                    }
                    tv.values.rows += 1;
                }
            }
        }
        let rows = episode_of.len();
        Ok(SplitSamples {
            split: split.to_string(),
            episodes: episodes.iter().map(|e| e.id().to_string()).collect(),
            episode_of,
            frame_of,
            features: feats.into_iter().zip(&dims).map(|(v, d)| Matrix::from_vec(rows, *d, v)).collect(),
            targets,
        })
    }

    /// Writes the cached features of `family` at ego frame `t` into `row`.
    fn fill(
        &self,
        f: &EpisodeFeatures,
        ep: &Episode,
        family: Family,
        t: usize,
        row: &mut [f64],
    ) -> Result<(), ProbeError> {
        let id = ep.id();
        let spec = self.cache.spec();
        let missing = |field: &str| self.cache_error(id, field, format!("no row for frame {t}"));
        let copy =
            |src: &[f32], row: &mut [f64]| row.iter_mut().zip(src).for_each(|(o, v)| *o = f64::from(*v));
        match family {
            Family::EgoMaeCls | Family::EgoMaePatchMean | Family::EgoMaePatches => {
                let tok = frame_rows(&f.ego_mae, t).ok_or_else(|| missing("ego.mae"))?;
                let d = spec.mae.dim;
                match family {
                    Family::EgoMaeCls => copy(&tok[..d], row),
                    Family::EgoMaePatchMean => patch_mean(tok, d, row),
                    _ => copy(&tok[d..], row),
                }
            }
            Family::EgoDinoCls | Family::EgoDinoPatchMean => {
                let tok = frame_rows(&f.ego_dinov2, t).ok_or_else(|| missing("ego.dinov2"))?;
                let d = spec.dinov2.dim;
                match family {
                    Family::EgoDinoCls => copy(&tok[..d], row),
                    _ => patch_mean(tok, d, row),
                }
            }
            Family::ExoMaeCls(v) | Family::ExoMaePatchMean(v) | Family::ExoMaePatches(v) => {
                let te = ep.exo_time(v, t);
                let field = format!("exo.{v}.mae");
                let tok = exo_tokens(f, v, te).ok_or_else(|| missing(&field))?;
                let d = spec.mae.dim;
                match family {
                    Family::ExoMaeCls(_) => copy(&tok[..d], row),
                    Family::ExoMaePatchMean(_) => patch_mean(tok, d, row),
                    _ => copy(&tok[d..], row),
                }
            }
            Family::Text => {
                let i = ep.instruction_index_at(t).ok_or_else(|| {
                    self.cache_error(id, "text.clip", "the episode has no instruction".into())
                })?;
                copy(frame_rows(&f.text, i).ok_or_else(|| missing("text.clip"))?, row);
            }
            Family::ExoPixels(_) => {}
        }
        Ok(())
    }
}

/// The box-filtered exo frames of one episode, each read once (several ego frames can map to one
/// exo frame).
struct PixelFrames<'a> {
    ep: &'a Episode,
    side: u32,
    frames: Vec<Vec<Option<Vec<f64>>>>,
}

impl<'a> PixelFrames<'a> {
    fn new(ep: &'a Episode, side: u32) -> Self {
        let frames = ep.meta.exo.iter().map(|v| vec![None; v.num_frames]).collect();
        PixelFrames { ep, side, frames }
    }

    /// The pixels of exo view `v` at ego frame `t`, in [0, 1].
    fn get(&mut self, v: usize, t: usize) -> Result<&[f64], ProbeError> {
        let te = self.ep.exo_time(v, t);
        let slot = &mut self.frames[v][te];
        if slot.is_none() {
            let path: PathBuf = self.ep.exo_frame_path(v, te);
            let img = read_image(&path).map_err(|e| e.episode(self.ep.id()).frame(te))?;
            let px = box_resample(&img, self.side, self.side);
            *slot = Some(px.iter().map(|p| f64::from(*p) / 255.0).collect());
        }
        Ok(slot.as_deref().unwrap_or(&[]))
    }
}
