//! Data loading (issue 5, item 2): episodes and their frozen features → typed `models::Batch`es.
//!
//! A [`SplitData`] holds the episodes of one split in memory: poses and validity (from the
//! benchmark, DESIGN.md §2), the frozen encoder features (from the feature cache written by
//! `exo2egopose extract`, or computed on the fly for small runs with `data.features =
//! "on-the-fly"`), and each ego frame resized to the ego decoder's input as raw pixels (the L_E
//! target). Windows follow DESIGN.md §3 exactly (`datasets::window`).
//!
//! Per window position i (frame f = start + i) the batch holds:
//! - inputs: MAE / DINOv2 tokens of frame f, the pose of frame f in metres (invalid joints
//!   zeroed), its validity, the timestep mask; the text is the CLIP embedding of the instruction
//!   of the window's **last real frame** (`Episode::instruction_index_at`; zeros when the
//!   episode has none), so that an evaluation sample uses the instruction active at its time t;
//! - pose targets: frames f+1..f+T̄ (masked past the episode end);
//! - Exo targets (DESIGN.md §4, first exo view): v_exo = mean MAE CLS of the exo frames aligned to
//!   the ego frames [start, f+T̄] ∩ episode (T' = i+1, so t−T'+1 = start), f_exo[k] = MAE CLS of the
//!   exo frame aligned to f+1+k, masked past the episode end; both masked when there is no exo
//!   view;
//! - ego patches: the raw pixels (0..1) of frame f as `grid²` patches of `p·p·3` values (MAE
//!   patch order); the model's loss compares its prediction at i with position i+3.
//!
//! Batches are built on the host by `workers` threads ([`for_each_batch`]), in a fixed order, so
//! the result does not depend on the thread count; only the tensor upload runs on the caller.

use std::path::{Path, PathBuf};
use std::sync::mpsc;

use burn::tensor::{Device, Tensor, TensorData};
use datasets::window::{Window, WindowSpec, training_windows, window_poses};
use datasets::{Benchmark, Episode};
use encoders::{EpisodeFeatures, FeatureCache};
use models::{Batch, Exo2EgoPoseConfig, Inputs, JOINTS, Targets};

/// The value of `data.features` that runs the tiny encoders on the fly instead of reading a cache.
pub const ON_THE_FLY: &str = "on-the-fly";

/// Errors of loading data.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The benchmark directory is missing or malformed.
    #[error("benchmark {dir}: {message}")]
    Benchmark {
        /// The directory.
        dir: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A split has no episodes.
    #[error("benchmark {dir}: split `{split}` has no episodes")]
    EmptySplit {
        /// The benchmark.
        dir: PathBuf,
        /// The split.
        split: String,
    },
    /// No feature cache where one is expected.
    #[error(
        "no feature cache at {dir} (missing manifest.json); run `exo2egopose extract --data {data} --out {dir} --preset tiny` first, or set data.features = \"on-the-fly\""
    )]
    MissingCache {
        /// The cache directory.
        dir: PathBuf,
        /// The benchmark.
        data: PathBuf,
    },
    /// The cache was extracted from other data (the benchmark was regenerated or edited).
    #[error(
        "stale feature cache {dir}: {reason}; re-run `exo2egopose extract --data {data} --out {dir}` (into an empty directory)"
    )]
    StaleCache {
        /// The cache directory.
        dir: PathBuf,
        /// The benchmark.
        data: PathBuf,
        /// What differs.
        reason: String,
    },
    /// The features do not fit the model config.
    #[error("feature cache {dir}: {message}")]
    Mismatch {
        /// The cache directory.
        dir: PathBuf,
        /// What does not fit.
        message: String,
    },
    /// An encoder or cache error.
    #[error("{0}")]
    Encoder(#[from] encoders::EncoderError),
    /// A frame could not be read.
    #[error("{0}")]
    Dataset(#[from] datasets::DatasetError),
    /// A loader thread failed.
    #[error("data loader: {0}")]
    Loader(String),
}

/// Where the frozen features come from.
#[derive(Debug, Clone)]
pub enum FeatureSource {
    /// A feature cache directory (checked against the benchmark's manifest hash).
    Cache(PathBuf),
    /// The tiny encoders with random stand-in weights of this seed, run while loading.
    OnTheFly {
        /// Seed of the stand-in weights (`extract --seed`).
        seed: u64,
    },
}

impl FeatureSource {
    /// The source `data.features` names: empty = `<benchmark>/features`, `on-the-fly`, or a path.
    pub fn from_config(features: &str, benchmark: &Path) -> Self {
        match features {
            "" => FeatureSource::Cache(benchmark.join("features")),
            ON_THE_FLY => FeatureSource::OnTheFly { seed: 0 },
            p => FeatureSource::Cache(PathBuf::from(p)),
        }
    }
}

/// One episode with everything a batch needs.
#[derive(Debug, Clone)]
pub struct EpisodeData {
    /// The episode (poses in mm, cameras, instructions).
    pub episode: Episode,
    /// MAE tokens `[T, 1 + Pm, Cv]`.
    mae: Vec<f32>,
    /// DINOv2 tokens `[T, 1 + Pd, Cv]`.
    dino: Vec<f32>,
    /// MAE CLS of the first exo view `[T_exo, Cv]`, if there is one.
    exo_cls: Option<Vec<f32>>,
    /// CLIP text embedding per instruction `[I, Dt]`.
    text: Vec<f32>,
    /// Ego frames resized to the decoder input, RGB8 `[T, side, side, 3]`.
    ego_pixels: Vec<u8>,
}

/// Sizes shared by every episode of a split (from the model config).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// Window and horizon.
    pub spec: WindowSpec,
    /// Text embedding width.
    pub text_dim: usize,
    /// Visual feature width.
    pub vision_dim: usize,
    /// MAE tokens per frame (1 + patches).
    pub mae_tokens: usize,
    /// DINOv2 tokens per frame (1 + patches).
    pub dino_tokens: usize,
    /// Ego patches per side.
    pub ego_grid: usize,
    /// Ego patch size, pixels.
    pub ego_patch: usize,
}

impl Dims {
    /// The sizes a model config expects.
    pub fn of(cfg: &Exo2EgoPoseConfig) -> Self {
        Dims {
            spec: WindowSpec { len: cfg.seq_len, horizon: cfg.horizon },
            text_dim: cfg.text_dim,
            vision_dim: cfg.vision_dim,
            mae_tokens: 1 + cfg.mae_patches,
            dino_tokens: 1 + cfg.dino_patches,
            ego_grid: cfg.ego_grid,
            ego_patch: cfg.ego_patch_size,
        }
    }
    fn side(&self) -> usize {
        self.ego_grid * self.ego_patch
    }
    fn patch_values(&self) -> usize {
        self.ego_patch * self.ego_patch * 3
    }
}

/// The episodes of one split, in manifest order, ready for batching.
#[derive(Debug, Clone)]
pub struct SplitData {
    /// Split name.
    pub split: String,
    /// Sizes.
    pub dims: Dims,
    /// The episodes.
    pub episodes: Vec<EpisodeData>,
}

/// Opens the benchmark at `dir` with an error that says what is missing.
pub fn open_benchmark(dir: &Path) -> Result<Benchmark, DataError> {
    if !dir.is_dir() {
        return Err(DataError::Benchmark {
            dir: dir.to_path_buf(),
            message: "no such directory (generate one with `exo2egopose synth --out DIR`)".into(),
        });
    }
    Benchmark::open(dir).map_err(|e| DataError::Benchmark { dir: dir.to_path_buf(), message: e.to_string() })
}

/// Opens a feature cache and checks that it was extracted from this benchmark (same manifest
/// hash) and fits `dims`.
pub fn open_cache(cache: &Path, benchmark: &Path, dims: &Dims) -> Result<FeatureCache, DataError> {
    if !cache.join("manifest.json").is_file() {
        return Err(DataError::MissingCache { dir: cache.to_path_buf(), data: benchmark.to_path_buf() });
    }
    let fc = FeatureCache::open_unchecked(cache)?;
    let now = encoders::dataset_id(benchmark)?;
    let spec = fc.spec();
    if spec.dataset != now {
        return Err(DataError::StaleCache {
            dir: cache.to_path_buf(),
            data: benchmark.to_path_buf(),
            reason: format!(
                "extracted from benchmark `{}` with manifest sha256 {}, the benchmark now has `{}` {}",
                spec.dataset.name, spec.dataset.fingerprint, now.name, now.fingerprint
            ),
        });
    }
    let mismatch = |message: String| Err(DataError::Mismatch { dir: cache.to_path_buf(), message });
    if spec.mae.tokens != dims.mae_tokens || spec.mae.dim != dims.vision_dim {
        return mismatch(format!(
            "MAE features are {} tokens × {}, the model expects {} × {} (model.mae_patches, model.vision_dim)",
            spec.mae.tokens, spec.mae.dim, dims.mae_tokens, dims.vision_dim
        ));
    }
    if spec.dinov2.tokens != dims.dino_tokens || spec.dinov2.dim != dims.vision_dim {
        return mismatch(format!(
            "DINOv2 features are {} tokens × {}, the model expects {} × {} (model.dino_patches, model.vision_dim)",
            spec.dinov2.tokens, spec.dinov2.dim, dims.dino_tokens, dims.vision_dim
        ));
    }
    if spec.clip.dim != dims.text_dim {
        return mismatch(format!(
            "CLIP text features are {} wide, the model expects {} (model.text_dim)",
            spec.clip.dim, dims.text_dim
        ));
    }
    Ok(fc)
}

fn decode_frame(path: &Path) -> encoders::Result<encoders::Frame> {
    let img = datasets::image::read_image(path)
        .map_err(|e| encoders::EncoderError::Image { path: path.to_path_buf(), message: e.to_string() })?;
    Ok(encoders::Frame { width: img.width as usize, height: img.height as usize, data: img.data })
}

/// Box/nearest resize of an RGB8 image to `side × side` (area average when shrinking by an
/// integer factor, nearest otherwise).
fn resize_rgb(img: &datasets::image::RgbImage, side: usize) -> Vec<u8> {
    let (w, h) = (img.width as usize, img.height as usize);
    if w == side && h == side {
        return img.data.clone();
    }
    let mut out = vec![0u8; side * side * 3];
    let (fx, fy) = (w / side.max(1), h / side.max(1));
    for y in 0..side {
        for x in 0..side {
            for c in 0..3 {
                let v = if fx >= 1 && fy >= 1 && w == fx * side && h == fy * side {
                    let mut s = 0u32;
                    for dy in 0..fy {
                        for dx in 0..fx {
                            s += u32::from(img.data[((y * fy + dy) * w + x * fx + dx) * 3 + c]);
                        }
                    }
                    (s / (fx * fy) as u32) as u8
                } else {
                    let sx = (x * w / side).min(w - 1);
                    let sy = (y * h / side).min(h - 1);
                    img.data[(sy * w + sx) * 3 + c]
                };
                out[(y * side + x) * 3 + c] = v;
            }
        }
    }
    out
}

fn check_features(f: &EpisodeFeatures, ep: &Episode, dims: &Dims, dir: &Path) -> Result<(), DataError> {
    let n = ep.num_frames();
    let bad = |m: String| {
        Err(DataError::Mismatch { dir: dir.to_path_buf(), message: format!("episode {}: {m}", ep.id()) })
    };
    if f.ego_mae.shape != [n, dims.mae_tokens, dims.vision_dim] {
        return bad(format!(
            "ego.mae has shape {:?}, expected [{n}, {}, {}]",
            f.ego_mae.shape, dims.mae_tokens, dims.vision_dim
        ));
    }
    if f.ego_dinov2.shape != [n, dims.dino_tokens, dims.vision_dim] {
        return bad(format!(
            "ego.dinov2 has shape {:?}, expected [{n}, {}, {}]",
            f.ego_dinov2.shape, dims.dino_tokens, dims.vision_dim
        ));
    }
    if f.text.shape != [ep.meta.instructions.len(), dims.text_dim] {
        return bad(format!(
            "text.clip has shape {:?}, expected [{}, {}]",
            f.text.shape,
            ep.meta.instructions.len(),
            dims.text_dim
        ));
    }
    if let (Some(x), Some(v)) = (f.exo_mae_cls.first(), ep.meta.exo.first()) {
        if x.shape != [v.num_frames, dims.vision_dim] {
            return bad(format!(
                "exo.0.mae_cls has shape {:?}, expected [{}, {}]",
                x.shape, v.num_frames, dims.vision_dim
            ));
        }
    }
    Ok(())
}

fn load_episode_data(
    ep: Episode,
    cache: Option<(&FeatureCache, &Path)>,
    encoders: Option<&encoders::EncoderSet>,
    dims: &Dims,
) -> Result<EpisodeData, DataError> {
    let id = ep.id().to_string();
    let (feats, dir) = match (cache, encoders) {
        (Some((fc, dir)), _) => {
            if !fc.manifest().episodes.contains_key(&id) {
                return Err(DataError::Mismatch {
                    dir: dir.to_path_buf(),
                    message: format!("episode `{id}` is not in the cache"),
                });
            }
            (fc.load_episode(&id)?, dir.to_path_buf())
        }
        (None, Some(set)) => {
            let frames = encoders::EpisodeFrames {
                id: id.clone(),
                ego: (0..ep.num_frames()).map(|t| ep.ego_frame_path(t)).collect(),
                exo: (0..ep.meta.exo.len())
                    .map(|v| (0..ep.meta.exo[v].num_frames).map(|t| ep.exo_frame_path(v, t)).collect())
                    .collect(),
                instructions: ep.meta.instructions.iter().map(|i| i.text.clone()).collect(),
            };
            (
                encoders::extract_episode(set, &frames, 32, &decode_frame, &mut |_| {})?,
                PathBuf::from(ON_THE_FLY),
            )
        }
        (None, None) => {
            return Err(DataError::Loader("no feature source (internal: neither cache nor encoders)".into()));
        }
    };
    check_features(&feats, &ep, dims, &dir)?;
    let side = dims.side();
    let mut ego_pixels = Vec::with_capacity(ep.num_frames() * side * side * 3);
    for t in 0..ep.num_frames() {
        let img = datasets::image::read_image(&ep.ego_frame_path(t))?;
        ego_pixels.extend(resize_rgb(&img, side));
    }
    Ok(EpisodeData {
        mae: feats.ego_mae.data,
        dino: feats.ego_dinov2.data,
        exo_cls: feats.exo_mae_cls.into_iter().next().map(|a| a.data),
        text: feats.text.data,
        ego_pixels,
        episode: ep,
    })
}

impl SplitData {
    /// Loads the episodes of `split` with their features from `source`.
    pub fn load(
        bench: &Benchmark,
        split: &str,
        source: &FeatureSource,
        dims: Dims,
    ) -> Result<Self, DataError> {
        let ids = bench.split(split);
        if ids.is_empty() {
            return Err(DataError::EmptySplit { dir: bench.root.clone(), split: split.to_string() });
        }
        let cache = match source {
            FeatureSource::Cache(dir) => Some((open_cache(dir, &bench.root, &dims)?, dir.clone())),
            FeatureSource::OnTheFly { .. } => None,
        };
        let encoders = match source {
            FeatureSource::OnTheFly { seed } => {
                let set =
                    encoders::EncoderSettings::new(encoders::Preset::Tiny, *seed).load(&Device::flex())?;
                Some(set)
            }
            FeatureSource::Cache(_) => None,
        };
        let mut episodes = Vec::with_capacity(ids.len());
        for id in ids {
            let ep = bench.load_episode(id)?;
            if let Some((fc, dir)) = &cache {
                if !fc.manifest().episodes.contains_key(id) {
                    return Err(DataError::StaleCache {
                        dir: dir.clone(),
                        data: bench.root.clone(),
                        reason: format!(
                            "episode `{id}` of split `{split}` is not in the cache (extraction incomplete?)"
                        ),
                    });
                }
            }
            episodes.push(load_episode_data(
                ep,
                cache.as_ref().map(|(c, d)| (c, d.as_path())),
                encoders.as_ref(),
                &dims,
            )?);
        }
        Ok(SplitData { split: split.to_string(), dims, episodes })
    }

    /// A split made of given episodes (e.g. one episode directory for `forecast`), with features
    /// from `source` (a cache must hold every episode's id).
    pub fn from_episodes(
        name: &str,
        episodes: Vec<Episode>,
        source: &FeatureSource,
        benchmark: &Path,
        dims: Dims,
    ) -> Result<Self, DataError> {
        let cache = match source {
            FeatureSource::Cache(dir) => Some((open_cache(dir, benchmark, &dims)?, dir.clone())),
            FeatureSource::OnTheFly { .. } => None,
        };
        let encoders = match source {
            FeatureSource::OnTheFly { seed } => {
                Some(encoders::EncoderSettings::new(encoders::Preset::Tiny, *seed).load(&Device::flex())?)
            }
            FeatureSource::Cache(_) => None,
        };
        let episodes = episodes
            .into_iter()
            .map(|ep| {
                load_episode_data(ep, cache.as_ref().map(|(c, d)| (c, d.as_path())), encoders.as_ref(), &dims)
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(SplitData { split: name.to_string(), dims, episodes })
    }

    /// Frames per episode.
    pub fn num_frames(&self) -> Vec<usize> {
        self.episodes.iter().map(|e| e.episode.num_frames()).collect()
    }

    /// Every training window of the split (DESIGN.md §3).
    pub fn training_windows(&self) -> Vec<Window> {
        training_windows(&self.num_frames(), self.dims.spec)
    }

    /// Builds the host arrays of a batch of windows.
    pub fn host_batch(&self, windows: &[Window]) -> HostBatch {
        let d = &self.dims;
        let (l, h, cv) = (d.spec.len, d.spec.horizon, d.vision_dim);
        let (side, pv, np) = (d.side(), d.patch_values(), d.ego_grid * d.ego_grid);
        let b = windows.len();
        let mut x = HostBatch::zeros(b, d);
        for (bi, w) in windows.iter().enumerate() {
            let e = &self.episodes[w.episode];
            let ep = &e.episode;
            let n = ep.num_frames();
            let wp = window_poses(ep, w, d.spec);
            let last = w.start + w.valid_len - 1;
            if let Some(ii) = ep.instruction_index_at(last) {
                let src = &e.text[ii * d.text_dim..(ii + 1) * d.text_dim];
                x.text[bi * d.text_dim..(bi + 1) * d.text_dim].copy_from_slice(src);
            }
            x.labels.push(format!("{}@{}", ep.id(), w.start));
            for i in 0..w.valid_len {
                let f = w.start + i;
                let bl = bi * l + i;
                x.step_mask[bl] = 1.0;
                let m = d.mae_tokens * cv;
                x.mae[bl * m..(bl + 1) * m].copy_from_slice(&e.mae[f * m..(f + 1) * m]);
                let m = d.dino_tokens * cv;
                x.dino[bl * m..(bl + 1) * m].copy_from_slice(&e.dino[f * m..(f + 1) * m]);
                for j in 0..JOINTS {
                    if wp.obs_valid[i][j] {
                        x.pose_valid[bl * JOINTS + j] = 1.0;
                        for c in 0..3 {
                            x.pose[(bl * JOINTS + j) * 3 + c] = wp.obs[i][j][c] / 1000.0;
                        }
                    }
                }
                for k in 0..h {
                    let blk = bl * h + k;
                    if w.target(i, k).is_some() {
                        x.future_mask[blk] = 1.0;
                    }
                    for j in 0..JOINTS {
                        if wp.target_valid[i][k][j] {
                            x.future_valid[blk * JOINTS + j] = 1.0;
                            for c in 0..3 {
                                x.future_pose[(blk * JOINTS + j) * 3 + c] = wp.target[i][k][j][c] / 1000.0;
                            }
                        }
                    }
                }
                // Exo targets from the first exo view.
                if let Some(cls) = &e.exo_cls {
                    let hi = (f + h).min(n - 1);
                    let mut acc = vec![0f32; cv];
                    for g in w.start..=hi {
                        let te = ep.exo_time(0, g);
                        for (a, v) in acc.iter_mut().zip(&cls[te * cv..(te + 1) * cv]) {
                            *a += v;
                        }
                    }
                    let cnt = (hi + 1 - w.start) as f32;
                    for (o, a) in x.exo_video[bl * cv..(bl + 1) * cv].iter_mut().zip(&acc) {
                        *o = a / cnt;
                    }
                    x.exo_video_mask[bl] = 1.0;
                    for k in 0..h {
                        let g = f + 1 + k;
                        if g < n {
                            let te = ep.exo_time(0, g);
                            let blk = bl * h + k;
                            x.exo_frames[blk * cv..(blk + 1) * cv]
                                .copy_from_slice(&cls[te * cv..(te + 1) * cv]);
                            x.exo_frames_mask[blk] = 1.0;
                        }
                    }
                }
                // Ego pixels as patches: patch (r, c), then (row, col, channel) inside it.
                let px = &e.ego_pixels[f * side * side * 3..(f + 1) * side * side * 3];
                let p = d.ego_patch;
                for r in 0..d.ego_grid {
                    for c in 0..d.ego_grid {
                        let base = (bl * np + r * d.ego_grid + c) * pv;
                        let mut o = 0;
                        for yy in 0..p {
                            for xx in 0..p {
                                let src = ((r * p + yy) * side + c * p + xx) * 3;
                                for ch in 0..3 {
                                    x.ego_patches[base + o] = f32::from(px[src + ch]) / 255.0;
                                    o += 1;
                                }
                            }
                        }
                    }
                }
            }
        }
        x
    }
}

/// A batch on the host: flat row-major arrays with the shapes of `models::Inputs` / `Targets`.
#[derive(Debug, Clone, PartialEq)]
pub struct HostBatch {
    /// Windows in the batch.
    pub batch: usize,
    /// Sizes.
    pub dims: Dims,
    /// `episode@start` of each window (error messages).
    pub labels: Vec<String>,
    text: Vec<f32>,
    mae: Vec<f32>,
    dino: Vec<f32>,
    pose: Vec<f32>,
    pose_valid: Vec<f32>,
    step_mask: Vec<f32>,
    future_pose: Vec<f32>,
    future_valid: Vec<f32>,
    future_mask: Vec<f32>,
    exo_video: Vec<f32>,
    exo_video_mask: Vec<f32>,
    exo_frames: Vec<f32>,
    exo_frames_mask: Vec<f32>,
    ego_patches: Vec<f32>,
}

impl HostBatch {
    fn zeros(b: usize, d: &Dims) -> Self {
        let (l, h, cv) = (d.spec.len, d.spec.horizon, d.vision_dim);
        let z = |n: usize| vec![0f32; n];
        HostBatch {
            batch: b,
            dims: *d,
            labels: Vec::with_capacity(b),
            text: z(b * d.text_dim),
            mae: z(b * l * d.mae_tokens * cv),
            dino: z(b * l * d.dino_tokens * cv),
            pose: z(b * l * JOINTS * 3),
            pose_valid: z(b * l * JOINTS),
            step_mask: z(b * l),
            future_pose: z(b * l * h * JOINTS * 3),
            future_valid: z(b * l * h * JOINTS),
            future_mask: z(b * l * h),
            exo_video: z(b * l * cv),
            exo_video_mask: z(b * l),
            exo_frames: z(b * l * h * cv),
            exo_frames_mask: z(b * l * h),
            ego_patches: z(b * l * d.ego_grid * d.ego_grid * d.patch_values()),
        }
    }

    /// The observed poses in metres, `[batch][len][42][3]` flattened (for host-side baselines).
    pub fn pose_m(&self) -> &[f32] {
        &self.pose
    }

    /// Uploads the batch to `device`.
    ///
    /// # Shapes
    /// see `models::Inputs` and `models::Targets`
    pub fn to_batch(&self, device: &Device) -> Batch {
        let d = &self.dims;
        let (b, l, h, cv) = (self.batch, d.spec.len, d.spec.horizon, d.vision_dim);
        let t = |v: &Vec<f32>, shape: Vec<usize>| TensorData::new(v.clone(), shape);
        let np = d.ego_grid * d.ego_grid;
        Batch {
            inputs: Inputs {
                text: Tensor::from_data(t(&self.text, vec![b, d.text_dim]), device),
                mae: Tensor::from_data(t(&self.mae, vec![b, l, d.mae_tokens, cv]), device),
                dino: Tensor::from_data(t(&self.dino, vec![b, l, d.dino_tokens, cv]), device),
                pose: Tensor::from_data(t(&self.pose, vec![b, l, JOINTS, 3]), device),
                pose_valid: Tensor::from_data(t(&self.pose_valid, vec![b, l, JOINTS]), device),
                step_mask: Tensor::from_data(t(&self.step_mask, vec![b, l]), device),
            },
            targets: Targets {
                future_pose: Tensor::from_data(t(&self.future_pose, vec![b, l, h, JOINTS, 3]), device),
                future_valid: Tensor::from_data(t(&self.future_valid, vec![b, l, h, JOINTS]), device),
                future_mask: Tensor::from_data(t(&self.future_mask, vec![b, l, h]), device),
                exo_video: Tensor::from_data(t(&self.exo_video, vec![b, l, cv]), device),
                exo_video_mask: Tensor::from_data(t(&self.exo_video_mask, vec![b, l]), device),
                exo_frames: Tensor::from_data(t(&self.exo_frames, vec![b, l, h, cv]), device),
                exo_frames_mask: Tensor::from_data(t(&self.exo_frames_mask, vec![b, l, h]), device),
                ego_patches: Tensor::from_data(
                    t(&self.ego_patches, vec![b, l, np, d.patch_values()]),
                    device,
                ),
            },
        }
    }
}

/// Builds the host batches `batches` (lists of windows) on `workers` threads and hands them to
/// `consume` **in order** (batch i before batch i+1, whatever the thread count). Worker w builds
/// batches w, w+W, …, at most two ahead. Stops at the first error of `consume`.
pub fn for_each_batch<E: From<DataError>>(
    data: &SplitData,
    batches: &[Vec<Window>],
    workers: usize,
    mut consume: impl FnMut(usize, HostBatch) -> Result<(), E>,
) -> Result<(), E> {
    let workers = workers.max(1).min(batches.len().max(1));
    if workers == 1 {
        for (i, w) in batches.iter().enumerate() {
            consume(i, data.host_batch(w))?;
        }
        return Ok(());
    }
    std::thread::scope(|s| {
        let mut rxs = Vec::with_capacity(workers);
        for w in 0..workers {
            let (tx, rx) = mpsc::sync_channel::<HostBatch>(2);
            rxs.push(rx);
            s.spawn(move || {
                for i in (w..batches.len()).step_by(workers) {
                    if tx.send(data.host_batch(&batches[i])).is_err() {
                        return; // the consumer stopped
                    }
                }
            });
        }
        for i in 0..batches.len() {
            let hb = rxs[i % workers]
                .recv()
                .map_err(|_| DataError::Loader(format!("worker {} stopped before batch {i}", i % workers)))?;
            consume(i, hb)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resize_averages_integer_factors() {
        let img = datasets::image::RgbImage {
            width: 2,
            height: 2,
            data: vec![0, 0, 0, 100, 100, 100, 200, 200, 200, 100, 100, 100],
        };
        assert_eq!(resize_rgb(&img, 1), vec![100, 100, 100]);
        assert_eq!(resize_rgb(&img, 2), img.data);
    }
}
