//! Where the frozen features of a split come from: a feature cache (checked against the
//! benchmark it was extracted from and against the method's sizes) or the tiny encoders run on
//! the fly; methods that read poses only load none.

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use datasets::Episode;
use encoders::{EpisodeFeatures, FeatureCache};
use models::FeatureDims;

use super::{DataError, Dims};

/// The value of `data.features` that runs the tiny encoders on the fly instead of reading a cache.
pub const ON_THE_FLY: &str = "on-the-fly";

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

/// Opens a feature cache and checks that it was extracted from this benchmark (same manifest
/// hash) and fits `dims`.
pub fn open_cache(cache: &Path, benchmark: &Path, dims: &FeatureDims) -> Result<FeatureCache, DataError> {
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

/// An opened feature source, ready to give each episode's features.
#[allow(clippy::large_enum_variant)] // one value per loaded split
pub(crate) enum Features {
    /// The method reads no features.
    None,
    /// A checked cache.
    Cache {
        /// The cache.
        cache: FeatureCache,
        /// Its directory.
        dir: PathBuf,
        /// The benchmark it belongs to.
        benchmark: PathBuf,
    },
    /// The tiny encoders, run per episode.
    OnTheFly(Box<encoders::EncoderSet>),
}

impl Features {
    /// Opens `source` for `benchmark` with the sizes of `dims`.
    pub(crate) fn open(source: &FeatureSource, benchmark: &Path, dims: &Dims) -> Result<Self, DataError> {
        let Some(fd) = &dims.features else { return Ok(Features::None) };
        Ok(match source {
            FeatureSource::Cache(dir) => Features::Cache {
                cache: open_cache(dir, benchmark, fd)?,
                dir: dir.clone(),
                benchmark: benchmark.to_path_buf(),
            },
            FeatureSource::OnTheFly { seed } => Features::OnTheFly(Box::new(
                encoders::EncoderSettings::new(encoders::Preset::Tiny, *seed).load(&Device::flex())?,
            )),
        })
    }

    /// The features of `ep` (checked against `dims`), or `None` when the method reads none.
    pub(crate) fn episode(
        &self,
        ep: &Episode,
        dims: &FeatureDims,
    ) -> Result<Option<EpisodeFeatures>, DataError> {
        let id = ep.id();
        let (feats, dir) = match self {
            Features::None => return Ok(None),
            Features::Cache { cache, dir, benchmark } => {
                if !cache.manifest().episodes.contains_key(id) {
                    return Err(DataError::StaleCache {
                        dir: dir.clone(),
                        data: benchmark.clone(),
                        reason: format!("episode `{id}` is not in the cache (extraction incomplete?)"),
                    });
                }
                (cache.load_episode(id)?, dir.clone())
            }
            Features::OnTheFly(set) => {
                let frames = encoders::EpisodeFrames {
                    id: id.to_string(),
                    ego: (0..ep.num_frames()).map(|t| ep.ego_frame_path(t)).collect(),
                    exo: (0..ep.meta.exo.len())
                        .map(|v| (0..ep.meta.exo[v].num_frames).map(|t| ep.exo_frame_path(v, t)).collect())
                        .collect(),
                    instructions: ep.meta.instructions.iter().map(|i| i.text.clone()).collect(),
                };
                (
                    encoders::extract_episode(set, &frames, 32, &encoders::Frame::read, &mut |_| {})?,
                    PathBuf::from(ON_THE_FLY),
                )
            }
        };
        check_features(&feats, ep, dims, &dir)?;
        Ok(Some(feats))
    }
}

fn check_features(
    f: &EpisodeFeatures,
    ep: &Episode,
    dims: &FeatureDims,
    dir: &Path,
) -> Result<(), DataError> {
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
    if let (Some(x), Some(v)) = (f.exo_mae.first(), ep.meta.exo.first())
        && x.shape != [v.num_frames, dims.mae_tokens, dims.vision_dim]
    {
        return bad(format!(
            "exo.0.mae has shape {:?}, expected [{}, {}, {}]",
            x.shape, v.num_frames, dims.mae_tokens, dims.vision_dim
        ));
    }
    Ok(())
}
