//! The feature cache: what `exo2egopose extract` writes and the training data
//! loader reads. Layout (also in `docs/encoders.md`):
//!
//! ```text
//! <cache>/manifest.json                 CacheManifest: format, version, the CacheSpec
//!                                       (encoders, checkpoint sha256, preprocessing, data),
//!                                       and the episodes written so far
//! <cache>/episodes/<episode>.safetensors one file per episode, written atomically:
//!     ego.mae        f16 [T, 1 + Nm, Dm]   MAE CLS + patch tokens per ego frame
//!     ego.dinov2     f16 [T, 1 + Nd, Dd]   DINOv2 CLS + patch tokens per ego frame
//!     exo.<v>.mae    f16 [T_v, 1 + Nm, Dm] MAE CLS + patch tokens per frame of exo view v (v = 0, 1, ...)
//!     text.clip      f32 [I, Dt]           L2-normalised CLIP text embedding per instruction
//!     text.clip_raw  f32 [I, Dt]           the same before normalisation
//!   metadata: "spec_sha256", "episode", "instructions" (JSON list of strings)
//! ```
//!
//! A cache whose spec differs from the one asked for is refused ([`EncoderError::StaleCache`]),
//! naming every field that differs. An episode file exists only once complete (written to a
//! temporary name and renamed), so an interrupted extraction resumes by skipping them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use half::f16;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use util::fsio::{sha256_file, sha256_hex, write_atomic};

use crate::error::{EncoderError, Result};

/// Format tag of `manifest.json`.
pub const CACHE_FORMAT: &str = "exo2egopose-features";
/// Version of the layout above.
pub const CACHE_VERSION: u32 = 2;

/// Where an encoder's weights came from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum CheckpointId {
    /// Untrained stand-in drawn from a seed.
    Random {
        /// The seed.
        seed: u64,
    },
    /// A checkpoint file.
    File {
        /// File name (informational; the hash decides).
        file_name: String,
        /// sha256 of the file, hex.
        sha256: String,
    },
}

impl CheckpointId {
    /// Hashes a checkpoint file.
    pub fn from_file(path: &Path) -> Result<Self> {
        Ok(CheckpointId::File {
            file_name: path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
            sha256: sha256_file(path).map_err(|e| EncoderError::io(path, e))?,
        })
    }
}

/// One encoder as recorded in the cache.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EncoderSpec {
    /// `clip-vit-b32-text`, `mae-vit-b16` or `dinov2-vit-b14`.
    pub name: String,
    /// Its config (serialised `*Config`).
    pub config: serde_json::Value,
    /// Its weights.
    pub checkpoint: CheckpointId,
    /// Image preprocessing (serialised `PreprocessConfig`; `null` for text).
    pub preprocess: serde_json::Value,
    /// Tokens per image (CLS + patches) or 1 for text.
    pub tokens: usize,
    /// Feature width.
    pub dim: usize,
}

/// The data a cache was extracted from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DatasetId {
    /// Benchmark name from its manifest.
    pub name: String,
    /// sha256 of the benchmark manifest file.
    pub fingerprint: String,
}

/// Everything that decides the cache's content; equality means the cache is fresh.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CacheSpec {
    /// MAE encoder.
    pub mae: EncoderSpec,
    /// DINOv2 encoder.
    pub dinov2: EncoderSpec,
    /// CLIP text encoder.
    pub clip: EncoderSpec,
    /// Source data.
    pub dataset: DatasetId,
    /// Storage type of the token arrays (`f16`).
    pub token_dtype: String,
}

impl CacheSpec {
    /// sha256 of the canonical JSON form (stored in every episode file).
    pub fn digest(&self) -> String {
        let json = serde_json::to_vec(self).unwrap_or_default();
        sha256_hex(&json)
    }

    /// The differences to `other` as `field: cache has X, expected Y` lines (empty when equal).
    pub fn differences(&self, other: &CacheSpec) -> Vec<String> {
        let a = serde_json::to_value(self).unwrap_or_default();
        let b = serde_json::to_value(other).unwrap_or_default();
        let mut out = Vec::new();
        diff_json("", &a, &b, &mut out);
        out
    }
}

fn diff_json(path: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            for k in keys {
                let p = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                diff_json(&p, x.get(k).unwrap_or(&Value::Null), y.get(k).unwrap_or(&Value::Null), out);
            }
        }
        _ if a != b => out.push(format!("{path}: cache has {a}, expected {b}")),
        _ => {}
    }
}

/// Per-episode entry of the manifest.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EpisodeEntry {
    /// Ego frames.
    pub ego_frames: usize,
    /// Frames per exo view.
    pub exo_frames: Vec<usize>,
    /// Instructions.
    pub instructions: usize,
}

/// `manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CacheManifest {
    /// [`CACHE_FORMAT`].
    pub format: String,
    /// [`CACHE_VERSION`].
    pub version: u32,
    /// What was extracted with what.
    pub spec: CacheSpec,
    /// Completed episodes by id.
    pub episodes: BTreeMap<String, EpisodeEntry>,
}

/// A feature array read back from the cache, as f32.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureArray {
    /// Shape.
    pub shape: Vec<usize>,
    /// Row-major values.
    pub data: Vec<f32>,
}

impl FeatureArray {
    /// Values `start..start + len` of every row along the first axis (a row is one frame's
    /// tokens, flattened): `[rows, len]`.
    ///
    /// # Panics
    /// If the range is outside a row (callers take it from the layout above).
    pub fn row_range(&self, start: usize, len: usize) -> FeatureArray {
        let rows = self.shape.first().copied().unwrap_or(0);
        let width = self.shape[1..].iter().product::<usize>();
        assert!(start + len <= width, "values {start}..{} of rows of {width}", start + len);
        let data =
            (0..rows).flat_map(|i| self.data[i * width + start..i * width + start + len].iter().copied());
        FeatureArray { shape: vec![rows, len], data: data.collect() }
    }

    /// As a burn tensor of rank `D`.
    ///
    /// # Panics
    /// If the rank is not `D` (the layout above fixes the rank of every array).
    pub fn to_tensor<const D: usize>(&self, device: &Device) -> Tensor<D> {
        let shape: [usize; D] =
            self.shape.clone().try_into().unwrap_or_else(|s: Vec<usize>| {
                panic!("feature array of rank {}, asked for rank {D}", s.len())
            });
        Tensor::from_data(TensorData::new(self.data.clone(), shape), device)
    }
}

/// The features of one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeFeatures {
    /// Episode id.
    pub episode: String,
    /// `[T, 1 + Nm, Dm]` MAE tokens of the ego frames (row 0 of each frame = CLS).
    pub ego_mae: FeatureArray,
    /// `[T, 1 + Nd, Dd]` DINOv2 tokens of the ego frames.
    pub ego_dinov2: FeatureArray,
    /// Per exo view, `[T_v, 1 + Nm, Dm]` MAE tokens (row 0 of each frame = CLS).
    pub exo_mae: Vec<FeatureArray>,
    /// `[I, Dt]` L2-normalised CLIP embeddings, one per instruction.
    pub text: FeatureArray,
    /// `[I, Dt]` before normalisation.
    pub text_raw: FeatureArray,
    /// The instruction texts, in order.
    pub instructions: Vec<String>,
}

impl EpisodeFeatures {
    /// The MAE CLS of exo view `v` per frame, `[T_v, Dm]` (`None` without that view).
    pub fn exo_cls(&self, v: usize) -> Option<FeatureArray> {
        let a = self.exo_mae.get(v)?;
        Some(a.row_range(0, a.shape[2]))
    }
}

/// Reader of a feature cache.
#[derive(Debug, Clone)]
pub struct FeatureCache {
    dir: PathBuf,
    manifest: CacheManifest,
}

impl FeatureCache {
    /// Opens `dir`, refusing it when its spec differs from `expected`.
    pub fn open(dir: &Path, expected: &CacheSpec) -> Result<Self> {
        let cache = Self::open_unchecked(dir)?;
        let diffs = cache.manifest.spec.differences(expected);
        if !diffs.is_empty() {
            return Err(EncoderError::StaleCache { dir: dir.to_path_buf(), reasons: diffs.join("; ") });
        }
        Ok(cache)
    }

    /// Opens `dir` whatever it was extracted with (inspection tools).
    pub fn open_unchecked(dir: &Path) -> Result<Self> {
        let path = dir.join("manifest.json");
        let text = std::fs::read_to_string(&path).map_err(|e| EncoderError::io(&path, e))?;
        let manifest: CacheManifest = serde_json::from_str(&text).map_err(|e| EncoderError::Cache {
            path: path.clone(),
            message: format!("not a feature-cache manifest: {e}"),
        })?;
        if manifest.format != CACHE_FORMAT || manifest.version != CACHE_VERSION {
            return Err(EncoderError::Cache {
                path,
                message: format!(
                    "format {} v{}, this build reads {CACHE_FORMAT} v{CACHE_VERSION}",
                    manifest.format, manifest.version
                ),
            });
        }
        Ok(FeatureCache { dir: dir.to_path_buf(), manifest })
    }

    /// The manifest.
    pub fn manifest(&self) -> &CacheManifest {
        &self.manifest
    }

    /// The recorded spec.
    pub fn spec(&self) -> &CacheSpec {
        &self.manifest.spec
    }

    /// Completed episode ids, sorted.
    pub fn episode_ids(&self) -> Vec<String> {
        self.manifest.episodes.keys().cloned().collect()
    }

    /// Path of an episode's file.
    pub fn episode_path(&self, id: &str) -> PathBuf {
        episode_path(&self.dir, id)
    }

    /// Reads one episode (tokens converted to f32).
    pub fn load_episode(&self, id: &str) -> Result<EpisodeFeatures> {
        let entry = self.manifest.episodes.get(id).ok_or_else(|| EncoderError::Cache {
            path: self.dir.join("manifest.json"),
            message: format!("no episode `{id}` in the cache"),
        })?;
        let path = self.episode_path(id);
        let bytes = std::fs::read(&path).map_err(|e| EncoderError::io(&path, e))?;
        let bad = |m: String| EncoderError::Cache { path: path.clone(), message: m };
        let (_, meta) =
            SafeTensors::read_metadata(&bytes).map_err(|e| bad(format!("not a safetensors file: {e}")))?;
        let st = SafeTensors::deserialize(&bytes).map_err(|e| bad(format!("not a safetensors file: {e}")))?;
        let md = meta.metadata().clone().unwrap_or_default();
        let digest = self.manifest.spec.digest();
        if md.get("spec_sha256") != Some(&digest) {
            return Err(bad(format!(
                "written with another spec (spec_sha256 {:?}, manifest {digest})",
                md.get("spec_sha256")
            )));
        }
        let get = |name: &str| -> Result<FeatureArray> {
            let v = st.tensor(name).map_err(|e| bad(format!("tensor `{name}`: {e}")))?;
            let data = match v.dtype() {
                Dtype::F16 => {
                    v.data().chunks_exact(2).map(|c| f16::from_le_bytes([c[0], c[1]]).to_f32()).collect()
                }
                Dtype::F32 => {
                    v.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
                }
                other => return Err(bad(format!("tensor `{name}` has dtype {other:?}"))),
            };
            Ok(FeatureArray { shape: v.shape().to_vec(), data })
        };
        let instructions: Vec<String> = match md.get("instructions") {
            Some(s) => serde_json::from_str(s).map_err(|e| bad(format!("metadata `instructions`: {e}")))?,
            None => Vec::new(),
        };
        let ego_mae = get("ego.mae")?;
        if ego_mae.shape.first() != Some(&entry.ego_frames) {
            return Err(bad(format!(
                "ego.mae has shape {:?}, manifest says {} frames",
                ego_mae.shape, entry.ego_frames
            )));
        }
        Ok(EpisodeFeatures {
            episode: id.to_string(),
            ego_mae,
            ego_dinov2: get("ego.dinov2")?,
            exo_mae: (0..entry.exo_frames.len())
                .map(|v| get(&format!("exo.{v}.mae")))
                .collect::<Result<_>>()?,
            text: get("text.clip")?,
            text_raw: get("text.clip_raw")?,
            instructions,
        })
    }
}

fn episode_path(dir: &Path, id: &str) -> PathBuf {
    dir.join("episodes").join(format!("{id}.safetensors"))
}

/// The manifest entry of an episode file written with the spec `digest` for episode `id`, or
/// `None` when the file belongs to another spec or episode (it is then left alone, and rewritten
/// if that episode is extracted). A file that is not a readable feature file is an error.
fn adoptable(path: &Path, id: &str, digest: &str) -> Result<Option<EpisodeEntry>> {
    let bytes = std::fs::read(path).map_err(|e| EncoderError::io(path, e))?;
    let bad = |m: String| EncoderError::Cache { path: path.to_path_buf(), message: m };
    let (_, meta) =
        SafeTensors::read_metadata(&bytes).map_err(|e| bad(format!("not a safetensors file: {e}")))?;
    let md = meta.metadata().clone().unwrap_or_default();
    if md.get("spec_sha256").map(String::as_str) != Some(digest)
        || md.get("episode").map(String::as_str) != Some(id)
    {
        return Ok(None);
    }
    let st = SafeTensors::deserialize(&bytes).map_err(|e| bad(format!("not a safetensors file: {e}")))?;
    let frames = |name: &str| -> Result<usize> {
        let t = st.tensor(name).map_err(|e| bad(format!("tensor `{name}`: {e}")))?;
        Ok(t.shape().first().copied().unwrap_or(0))
    };
    let views = st.names().iter().filter(|n| n.starts_with("exo.") && n.ends_with(".mae")).count();
    Ok(Some(EpisodeEntry {
        ego_frames: frames("ego.mae")?,
        exo_frames: (0..views).map(|v| frames(&format!("exo.{v}.mae"))).collect::<Result<_>>()?,
        instructions: frames("text.clip")?,
    }))
}

/// Writer side: creates or reopens a cache for `spec` and writes episodes atomically.
#[derive(Debug)]
pub struct CacheWriter {
    dir: PathBuf,
    manifest: CacheManifest,
    removed: Vec<PathBuf>,
}

impl CacheWriter {
    /// Creates `dir` or reopens it to resume. An existing cache with another spec is an error
    /// ([`EncoderError::StaleCache`]); episode files of this spec that the manifest does not list
    /// (an interrupted run, or another `extract --shard` into the same directory) are adopted; temporary files an interrupted write left (the project's
    /// temporary-name pattern, `util::fsio::is_temp_name`) are removed
    /// ([`CacheWriter::removed_temporaries`]).
    pub fn create_or_resume(dir: &Path, spec: CacheSpec) -> Result<Self> {
        let manifest_path = dir.join("manifest.json");
        let mut manifest = if manifest_path.exists() {
            let c = FeatureCache::open(dir, &spec)?;
            c.manifest
        } else {
            CacheManifest {
                format: CACHE_FORMAT.into(),
                version: CACHE_VERSION,
                spec,
                episodes: BTreeMap::new(),
            }
        };
        let ep_dir = dir.join("episodes");
        std::fs::create_dir_all(&ep_dir).map_err(|e| EncoderError::io(&ep_dir, e))?;
        let removed = util::fsio::remove_temp_entries(dir).map_err(|e| EncoderError::io(dir, e))?;
        // Drop manifest entries whose file vanished.
        manifest.episodes.retain(|id, _| episode_path(dir, id).exists());
        // Adopt complete episode files of this spec that the manifest does not list (written by a
        // run killed before its manifest update, or by another shard into the same directory).
        let digest = manifest.spec.digest();
        for entry in std::fs::read_dir(&ep_dir).map_err(|e| EncoderError::io(&ep_dir, e))? {
            let path = entry.map_err(|e| EncoderError::io(&ep_dir, e))?.path();
            let Some(id) =
                path.file_name().and_then(|n| n.to_str()).and_then(|n| n.strip_suffix(".safetensors"))
            else {
                continue;
            };
            if manifest.episodes.contains_key(id) {
                continue;
            }
            if let Some(e) = adoptable(&path, id, &digest)? {
                manifest.episodes.insert(id.to_string(), e);
            }
        }
        let w = CacheWriter { dir: dir.to_path_buf(), manifest, removed };
        w.save_manifest()?;
        Ok(w)
    }

    /// The temporary files of an interrupted earlier write that opening removed.
    pub fn removed_temporaries(&self) -> &[PathBuf] {
        &self.removed
    }

    /// Whether an episode is already complete.
    pub fn has_episode(&self, id: &str) -> bool {
        self.manifest.episodes.contains_key(id) && episode_path(&self.dir, id).exists()
    }

    /// The manifest so far.
    pub fn manifest(&self) -> &CacheManifest {
        &self.manifest
    }

    fn save_manifest(&self) -> Result<()> {
        let path = self.dir.join("manifest.json");
        let json = serde_json::to_string_pretty(&self.manifest)
            .map_err(|e| EncoderError::Cache { path: path.clone(), message: e.to_string() })?;
        write_atomic(&path, json.as_bytes()).map_err(|e| EncoderError::io(&path, e))
    }

    /// Writes one episode's features and records it in the manifest.
    ///
    /// # Shapes
    /// - `ego_mae`: `[T, 1 + Nm, Dm]`, `ego_dinov2`: `[T, 1 + Nd, Dd]` (same T)
    /// - `exo_mae[v]`: `[T_v, 1 + Nm, Dm]`
    /// - `text`, `text_raw`: `[I, Dt]`
    pub fn write_episode(&mut self, f: &EpisodeFeatures) -> Result<()> {
        let path = episode_path(&self.dir, &f.episode);
        let bad = |m: String| EncoderError::Cache { path: path.clone(), message: m };
        let t = *f.ego_mae.shape.first().unwrap_or(&0);
        if f.ego_dinov2.shape.first() != Some(&t) {
            return Err(bad(format!(
                "ego.mae {:?} and ego.dinov2 {:?} disagree on frames",
                f.ego_mae.shape, f.ego_dinov2.shape
            )));
        }
        let mut blobs: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = vec![
            ("ego.mae".into(), Dtype::F16, f.ego_mae.shape.clone(), to_f16_bytes(&f.ego_mae.data)),
            ("ego.dinov2".into(), Dtype::F16, f.ego_dinov2.shape.clone(), to_f16_bytes(&f.ego_dinov2.data)),
            ("text.clip".into(), Dtype::F32, f.text.shape.clone(), to_f32_bytes(&f.text.data)),
            ("text.clip_raw".into(), Dtype::F32, f.text_raw.shape.clone(), to_f32_bytes(&f.text_raw.data)),
        ];
        for (v, a) in f.exo_mae.iter().enumerate() {
            blobs.push((format!("exo.{v}.mae"), Dtype::F16, a.shape.clone(), to_f16_bytes(&a.data)));
        }
        let mut views = Vec::with_capacity(blobs.len());
        for (name, dt, shape, bytes) in &blobs {
            let v = TensorView::new(*dt, shape.clone(), bytes)
                .map_err(|e| bad(format!("tensor `{name}`: {e}")))?;
            views.push((name.clone(), v));
        }
        let mut md = std::collections::HashMap::new();
        md.insert("spec_sha256".to_string(), self.manifest.spec.digest());
        md.insert("episode".to_string(), f.episode.clone());
        md.insert("instructions".to_string(), serde_json::to_string(&f.instructions).unwrap_or_default());
        let bytes = safetensors::serialize(views, Some(md)).map_err(|e| bad(e.to_string()))?;
        // Canonical header: the same features give the same bytes.
        let bytes = util::fsio::canonical_safetensors(&bytes).map_err(bad)?;
        write_atomic(&path, &bytes).map_err(|e| EncoderError::io(&path, e))?;
        self.manifest.episodes.insert(
            f.episode.clone(),
            EpisodeEntry {
                ego_frames: t,
                exo_frames: f.exo_mae.iter().map(|a| a.shape.first().copied().unwrap_or(0)).collect(),
                instructions: f.instructions.len(),
            },
        );
        self.save_manifest()
    }
}

fn to_f16_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| f16::from_f32(*x).to_le_bytes()).collect()
}

fn to_f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
