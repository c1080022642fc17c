//! Running the three frozen encoders over episodes — the encoder settings
//! (preset, checkpoints, seed), the loaded [`EncoderSet`] with batched per-frame and per-text
//! encoding, and [`extract_episode`], which turns one episode's frame files and instructions into
//! [`EpisodeFeatures`] for the cache. Reading the episode directory is the caller's business
//! (the `exo2egopose extract` command uses the `datasets` crate), so this module needs only
//! paths and a frame decoder: [`Frame::read`] for frame files, anything else in tests.

use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::cache::{CacheSpec, CheckpointId, DatasetId, EncoderSpec, EpisodeFeatures, FeatureArray};
use crate::clip_text::{ClipTextConfig, ClipTextModel, l2_normalize};
use crate::dinov2::{Dinov2Config, Dinov2Model};
use crate::error::{EncoderError, Result};
use crate::loader::{self, ModelKind, Naming};
use crate::mae::{MaeConfig, MaeEncoder};
use crate::preprocess::{PreprocessConfig, RgbView, preprocess_into};
use crate::tokenizer::ClipTokenizer;

/// Size preset of the three encoders.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// The real sizes (CLIP B/32 text 512, MAE B/16 768 at 224, DINOv2 B/14 768 at 224).
    Paper,
    /// Same architectures, width 64, 2 blocks, 64 px (MAE) / 56 px (DINOv2): untrained stand-ins.
    Tiny,
}

impl std::str::FromStr for Preset {
    type Err = EncoderError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "paper" => Ok(Preset::Paper),
            "tiny" => Ok(Preset::Tiny),
            other => Err(EncoderError::Config(format!("unknown encoder preset `{other}` (paper or tiny)"))),
        }
    }
}

/// What to run: the preset, optional checkpoints (random stand-ins from `seed` otherwise) and
/// the DINOv2 input size.
#[derive(Debug, Clone, PartialEq)]
pub struct EncoderSettings {
    /// Sizes.
    pub preset: Preset,
    /// MAE checkpoint (HF safetensors or `mae_pretrain_vit_base.pth`).
    pub mae: Option<PathBuf>,
    /// DINOv2 checkpoint (HF safetensors or torch-hub `.pth`).
    pub dinov2: Option<PathBuf>,
    /// CLIP checkpoint (HF safetensors or an OpenAI state dict).
    pub clip: Option<PathBuf>,
    /// Seed of the random stand-ins (sub-seeds per encoder).
    pub seed: u64,
    /// DINOv2 input side (default: the preset's, 224 for `paper`; 196 gives 196 patches).
    pub dinov2_input: Option<usize>,
}

impl EncoderSettings {
    /// `preset` with random weights from `seed`.
    pub fn new(preset: Preset, seed: u64) -> Self {
        EncoderSettings { preset, mae: None, dinov2: None, clip: None, seed, dinov2_input: None }
    }

    fn configs(&self) -> (MaeConfig, Dinov2Config, ClipTextConfig) {
        let (mae, mut dino, clip) = match self.preset {
            Preset::Paper => (MaeConfig::paper(), Dinov2Config::paper(), ClipTextConfig::paper()),
            Preset::Tiny => (MaeConfig::tiny(), Dinov2Config::tiny(), ClipTextConfig::tiny()),
        };
        if let Some(s) = self.dinov2_input {
            dino = dino.with_input_size(s);
        }
        (mae, dino, clip)
    }
}

/// Sub-seeds per encoder (one seed drives everything, STYLE §12).
const SEED_MAE: u64 = 0x6d61_6500;
const SEED_DINO: u64 = 0x6469_6e6f;
const SEED_CLIP: u64 = 0x636c_6970;

/// The three loaded encoders, their preprocessing and the cache spec they produce.
pub struct EncoderSet {
    /// MAE encoder.
    pub mae: MaeEncoder,
    /// DINOv2.
    pub dinov2: Dinov2Model,
    /// CLIP text tower.
    pub clip: ClipTextModel,
    /// CLIP tokenizer (context 77).
    pub tokenizer: ClipTokenizer,
    /// MAE preprocessing.
    pub mae_pre: PreprocessConfig,
    /// DINOv2 preprocessing.
    pub dinov2_pre: PreprocessConfig,
    mae_spec: EncoderSpec,
    dinov2_spec: EncoderSpec,
    clip_spec: EncoderSpec,
    device: Device,
}

impl std::fmt::Debug for EncoderSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EncoderSet")
            .field("mae", &self.mae_spec)
            .field("dinov2", &self.dinov2_spec)
            .field("clip", &self.clip_spec)
            .finish()
    }
}

fn checkpoint_id(path: Option<&Path>, seed: u64) -> Result<CheckpointId> {
    match path {
        None => Ok(CheckpointId::Random { seed }),
        Some(p) => CheckpointId::from_file(p),
    }
}

fn to_json<T: Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or(serde_json::Value::Null)
}

/// The MAE config with the epsilon of its checkpoint's family (HF 1e-12, original 1e-6).
fn mae_config_for(
    cfg: MaeConfig,
    path: Option<&Path>,
) -> Result<(MaeConfig, Option<(Naming, loader::Weights)>)> {
    let Some(p) = path else { return Ok((cfg, None)) };
    let raw = loader::read_checkpoint(p)?;
    let naming = loader::detect_naming(ModelKind::Mae, &raw);
    let cfg = cfg.for_naming(naming);
    let w = loader::canonicalize(ModelKind::Mae, naming, &p.display().to_string(), raw)?;
    Ok((cfg, Some((naming, w))))
}

impl EncoderSettings {
    /// The cache spec these settings produce on `dataset` (hashes the checkpoint files; builds
    /// no model). The training loader passes it to [`crate::FeatureCache::open`].
    pub fn cache_spec(&self, dataset: DatasetId) -> Result<CacheSpec> {
        let (mae, dino, clip) = self.configs();
        let mae = match &self.mae {
            None => mae,
            Some(p) => {
                let raw = loader::read_checkpoint(p)?;
                mae.for_naming(loader::detect_naming(ModelKind::Mae, &raw))
            }
        };
        Ok(CacheSpec {
            mae: mae_spec(&mae, checkpoint_id(self.mae.as_deref(), self.seed ^ SEED_MAE)?),
            dinov2: dino_spec(&dino, checkpoint_id(self.dinov2.as_deref(), self.seed ^ SEED_DINO)?),
            clip: clip_spec(&clip, checkpoint_id(self.clip.as_deref(), self.seed ^ SEED_CLIP)?),
            dataset,
            token_dtype: "f16".into(),
        })
    }

    /// Loads (or randomly initialises) the three encoders on `device`.
    pub fn load(&self, device: &Device) -> Result<EncoderSet> {
        let (mae_cfg, dino_cfg, clip_cfg) = self.configs();
        let (mae_cfg, mae_w) = mae_config_for(mae_cfg, self.mae.as_deref())?;
        let mae = match mae_w {
            None => mae_cfg.init(self.seed ^ SEED_MAE, device)?,
            Some((_, w)) => mae_cfg.build(w, device)?,
        };
        let dinov2 = match &self.dinov2 {
            None => dino_cfg.init(self.seed ^ SEED_DINO, device)?,
            Some(p) => dino_cfg.load(p, None, device)?,
        };
        let clip = match &self.clip {
            None => clip_cfg.init(self.seed ^ SEED_CLIP, device)?,
            Some(p) => clip_cfg.load(p, None, device)?,
        };
        Ok(EncoderSet {
            mae,
            dinov2,
            clip,
            tokenizer: ClipTokenizer::new(clip_cfg.max_position_embeddings),
            mae_pre: mae_preprocess(&mae_cfg),
            dinov2_pre: dino_preprocess(&dino_cfg),
            mae_spec: mae_spec(&mae_cfg, checkpoint_id(self.mae.as_deref(), self.seed ^ SEED_MAE)?),
            dinov2_spec: dino_spec(&dino_cfg, checkpoint_id(self.dinov2.as_deref(), self.seed ^ SEED_DINO)?),
            clip_spec: clip_spec(&clip_cfg, checkpoint_id(self.clip.as_deref(), self.seed ^ SEED_CLIP)?),
            device: device.clone(),
        })
    }
}

fn mae_preprocess(c: &MaeConfig) -> PreprocessConfig {
    PreprocessConfig::imagenet_eval(c.image_size)
}

fn dino_preprocess(c: &Dinov2Config) -> PreprocessConfig {
    PreprocessConfig::imagenet_eval(c.input_size)
}

fn mae_spec(c: &MaeConfig, ck: CheckpointId) -> EncoderSpec {
    EncoderSpec {
        name: "mae-vit-b16".into(),
        config: to_json(c),
        checkpoint: ck,
        preprocess: to_json(&mae_preprocess(c)),
        tokens: c.num_tokens(),
        dim: c.hidden_size,
    }
}

fn dino_spec(c: &Dinov2Config, ck: CheckpointId) -> EncoderSpec {
    EncoderSpec {
        name: "dinov2-vit-b14".into(),
        config: to_json(c),
        checkpoint: ck,
        preprocess: to_json(&dino_preprocess(c)),
        tokens: c.num_tokens(),
        dim: c.hidden_size,
    }
}

fn clip_spec(c: &ClipTextConfig, ck: CheckpointId) -> EncoderSpec {
    EncoderSpec {
        name: "clip-vit-b32-text".into(),
        config: to_json(c),
        checkpoint: ck,
        preprocess: serde_json::json!({"tokenizer": "clip-bpe-49408", "context": c.max_position_embeddings, "lowercase": true}),
        tokens: 1,
        dim: c.projection_dim,
    }
}

/// Preprocesses images into one `[n, 3, s, s]` buffer, splitting the work over two threads.
fn preprocess_batch(images: &[RgbView<'_>], cfg: &PreprocessConfig) -> Result<Vec<f32>> {
    let per = cfg.output_len();
    let mut buf = vec![0f32; images.len() * per];
    let half = images.len().div_ceil(2).max(1);
    std::thread::scope(|s| -> Result<()> {
        let mut handles = Vec::new();
        for (imgs, out) in images.chunks(half).zip(buf.chunks_mut(half * per)) {
            handles.push(s.spawn(move || -> Result<()> {
                for (img, o) in imgs.iter().zip(out.chunks_mut(per)) {
                    preprocess_into(*img, cfg, o)?;
                }
                Ok(())
            }));
        }
        for h in handles {
            h.join().map_err(|_| EncoderError::Input("preprocessing thread panicked".into()))??;
        }
        Ok(())
    })?;
    Ok(buf)
}

impl EncoderSet {
    /// The cache spec of these encoders on `dataset`.
    pub fn cache_spec(&self, dataset: DatasetId) -> CacheSpec {
        CacheSpec {
            mae: self.mae_spec.clone(),
            dinov2: self.dinov2_spec.clone(),
            clip: self.clip_spec.clone(),
            dataset,
            token_dtype: "f16".into(),
        }
    }

    fn pixels(&self, images: &[RgbView<'_>], cfg: &PreprocessConfig) -> Result<Tensor<4>> {
        let data = preprocess_batch(images, cfg)?;
        Ok(Tensor::from_data(TensorData::new(data, [images.len(), 3, cfg.crop, cfg.crop]), &self.device))
    }

    /// MAE tokens of a batch of frames.
    ///
    /// # Shapes
    /// - output: `[n, 1 + Nm, Dm]` flattened
    pub fn mae_tokens(&self, images: &[RgbView<'_>]) -> Result<Vec<f32>> {
        if images.is_empty() {
            return Ok(Vec::new());
        }
        let y = self.mae.forward(self.pixels(images, &self.mae_pre)?);
        to_vec(y)
    }

    /// DINOv2 tokens of a batch of frames.
    ///
    /// # Shapes
    /// - output: `[n, 1 + Nd, Dd]` flattened
    pub fn dinov2_tokens(&self, images: &[RgbView<'_>]) -> Result<Vec<f32>> {
        if images.is_empty() {
            return Ok(Vec::new());
        }
        to_vec(self.dinov2.forward(self.pixels(images, &self.dinov2_pre)?))
    }

    /// CLIP text embeddings of instructions: `(L2-normalised, raw)`, each `[n, Dt]` flattened.
    pub fn texts(&self, texts: &[&str]) -> Result<(Vec<f32>, Vec<f32>)> {
        if texts.is_empty() {
            return Ok((Vec::new(), Vec::new()));
        }
        let ids = self.tokenizer.encode_batch(texts);
        let out = self.clip.forward(&ids, &self.device)?;
        Ok((to_vec(l2_normalize(out.text_embeds.clone()))?, to_vec(out.text_embeds)?))
    }
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data()
        .try_into_vec_as::<f32>()
        .map_err(|e| EncoderError::Input(format!("reading back a tensor: {e:?}")))
}

/// An RGB8 frame, as a frame decoder returns it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// `height · width · 3` bytes.
    pub data: Vec<u8>,
}

impl Frame {
    /// Reads a PNG or JPEG frame file as RGB8 ([`datasets::image::read_image`]): the frame decoder
    /// of [`extract_episode`] for frames on disk.
    pub fn read(path: &Path) -> Result<Frame> {
        let img = datasets::image::read_image(path)?;
        Ok(Frame { width: img.width as usize, height: img.height as usize, data: img.data })
    }

    fn view(&self) -> RgbView<'_> {
        RgbView { width: self.width, height: self.height, data: &self.data }
    }
}

/// One episode as the extractor needs it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EpisodeFrames {
    /// Episode id.
    pub id: String,
    /// Ego frame files in time order.
    pub ego: Vec<PathBuf>,
    /// Per exo view, its frame files in time order.
    pub exo: Vec<Vec<PathBuf>>,
    /// Instruction texts in order.
    pub instructions: Vec<String>,
}

impl EpisodeFrames {
    /// Frames in the episode (ego + all exo views).
    pub fn num_frames(&self) -> usize {
        self.ego.len() + self.exo.iter().map(Vec::len).sum::<usize>()
    }
}

/// Encodes one episode in batches of `batch` frames; `decode` reads a frame file (normally
/// [`Frame::read`]), `progress` is told how many frames were just done.
pub fn extract_episode(
    set: &EncoderSet,
    ep: &EpisodeFrames,
    batch: usize,
    decode: &(dyn Fn(&Path) -> Result<Frame> + Sync),
    progress: &mut dyn FnMut(usize),
) -> Result<EpisodeFeatures> {
    let batch = batch.max(1);
    let read = |paths: &[PathBuf]| -> Result<Vec<Frame>> {
        // Decode on two threads.
        let half = paths.len().div_ceil(2).max(1);
        std::thread::scope(|s| {
            let hs: Vec<_> = paths
                .chunks(half)
                .map(|c| s.spawn(move || c.iter().map(|p| decode(p)).collect::<Result<Vec<_>>>()))
                .collect();
            let mut out = Vec::with_capacity(paths.len());
            for h in hs {
                out.extend(
                    h.join().map_err(|_| EncoderError::Input("frame decoding thread panicked".into()))??,
                );
            }
            Ok(out)
        })
    };
    let (mae_tok, mae_dim) = (set.mae_spec.tokens, set.mae_spec.dim);
    let (dino_tok, dino_dim) = (set.dinov2_spec.tokens, set.dinov2_spec.dim);
    let mut ego_mae = Vec::with_capacity(ep.ego.len() * mae_tok * mae_dim);
    let mut ego_dino = Vec::with_capacity(ep.ego.len() * dino_tok * dino_dim);
    for chunk in ep.ego.chunks(batch) {
        let frames = read(chunk)?;
        let views: Vec<RgbView<'_>> = frames.iter().map(Frame::view).collect();
        ego_mae.extend(set.mae_tokens(&views)?);
        ego_dino.extend(set.dinov2_tokens(&views)?);
        progress(chunk.len());
    }
    let mut exo = Vec::with_capacity(ep.exo.len());
    for view in &ep.exo {
        let mut tokens = Vec::with_capacity(view.len() * mae_tok * mae_dim);
        for chunk in view.chunks(batch) {
            let frames = read(chunk)?;
            let views: Vec<RgbView<'_>> = frames.iter().map(Frame::view).collect();
            tokens.extend(set.mae_tokens(&views)?);
            progress(chunk.len());
        }
        exo.push(FeatureArray { shape: vec![view.len(), mae_tok, mae_dim], data: tokens });
    }
    let texts: Vec<&str> = ep.instructions.iter().map(String::as_str).collect();
    let (text, text_raw) = set.texts(&texts)?;
    let dt = set.clip_spec.dim;
    Ok(EpisodeFeatures {
        episode: ep.id.clone(),
        ego_mae: FeatureArray { shape: vec![ep.ego.len(), mae_tok, mae_dim], data: ego_mae },
        ego_dinov2: FeatureArray { shape: vec![ep.ego.len(), dino_tok, dino_dim], data: ego_dino },
        exo_mae: exo,
        text: FeatureArray { shape: vec![texts.len(), dt], data: text },
        text_raw: FeatureArray { shape: vec![texts.len(), dt], data: text_raw },
        instructions: ep.instructions.clone(),
    })
}

/// The dataset identity of a benchmark directory: the `benchmark` field of its `manifest.json`
/// and the file's sha256 (a regenerated or edited benchmark makes the cache stale).
pub fn dataset_id(data_root: &Path) -> Result<DatasetId> {
    let path = data_root.join("manifest.json");
    let text = std::fs::read_to_string(&path).map_err(|e| EncoderError::io(&path, e))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| datasets::DatasetError::new(&path, format!("not valid JSON: {e}")))?;
    let name = v.get("benchmark").and_then(|b| b.as_str()).unwrap_or("unknown").to_string();
    let fingerprint = util::fsio::sha256_file(&path).map_err(|e| EncoderError::io(&path, e))?;
    Ok(DatasetId { name, fingerprint })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_read_decodes_a_png_and_names_a_missing_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("000000.png");
        let mut img = datasets::image::RgbImage::filled(3, 2, [10, 20, 30]);
        img.put(2, 1, [200, 100, 0]);
        datasets::image::write_png(&path, &img).expect("write png");
        let f = Frame::read(&path).expect("read");
        assert_eq!((f.width, f.height), (3, 2));
        assert_eq!(f.data, img.data);
        let missing = dir.path().join("nope.png");
        let e = Frame::read(&missing).expect_err("missing file read");
        assert!(matches!(e, EncoderError::Dataset(_)), "{e:?}");
        assert!(e.to_string().contains("nope.png"), "{e}");
    }
}
