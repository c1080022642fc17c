//! Data loading: episodes and their frozen features → typed `models::Batch`es (docs/design.md §3).
//!
//! One job per file:
//! - [`cache`]: where the frozen features come from ([`FeatureSource`]: a feature cache written by
//!   `exo2egopose extract`, checked against the benchmark, or the tiny encoders run on the fly);
//! - [`episode`]: one episode with everything a batch reads ([`EpisodeData`]) and the episodes of
//!   a split ([`SplitData`]);
//! - [`batch`]: the host arrays of a batch of windows ([`HostBatch`]) and their upload;
//! - [`iter`]: building batches on worker threads in a fixed order ([`for_each_batch`]).
//!
//! What a method needs (`models::DataNeeds`) decides what is loaded: methods that read poses only
//! need no feature cache.

pub mod batch;
pub mod cache;
pub mod episode;
pub mod iter;

use std::path::{Path, PathBuf};

use datasets::Benchmark;
use datasets::window::WindowSpec;
use models::{DataNeeds, FeatureDims};

pub use batch::HostBatch;
pub use cache::{FeatureSource, ON_THE_FLY, open_cache};
pub use episode::{EpisodeData, SplitData};
pub use iter::for_each_batch;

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
    #[error(transparent)]
    Encoder(#[from] encoders::EncoderError),
    /// A frame could not be read.
    #[error(transparent)]
    Dataset(#[from] datasets::DatasetError),
    /// A loader thread failed.
    #[error("data loader: {0}")]
    Loader(String),
}

/// Sizes shared by every episode of a split (from the method's [`DataNeeds`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// Window and horizon.
    pub spec: WindowSpec,
    /// Frozen-feature sizes, or `None` when the method reads poses only.
    pub features: Option<FeatureDims>,
    /// Entries of the retrieval bank `train_stats` builds (`DataNeeds::exo_bank`).
    pub exo_bank: Option<usize>,
}

/// The feature sizes of a batch of a method that reads none: one zero per entry.
const NO_FEATURES: FeatureDims = FeatureDims {
    text_dim: 1,
    vision_dim: 1,
    mae_tokens: 1,
    dino_tokens: 1,
    ego_grid: 1,
    ego_patch: 1,
    exo_target: models::ExoTarget::Cls,
};

impl Dims {
    /// The sizes a method needs.
    pub fn of(needs: DataNeeds) -> Self {
        Dims {
            spec: WindowSpec { len: needs.seq_len, horizon: needs.horizon },
            features: needs.features,
            exo_bank: needs.exo_bank,
        }
    }
    /// The feature sizes of a batch (one zero per entry when the method reads no features).
    pub fn batch_features(&self) -> FeatureDims {
        self.features.unwrap_or(NO_FEATURES)
    }
}

/// Ego-frame side in pixels of the L_E target.
pub(crate) fn ego_side(f: &FeatureDims) -> usize {
    f.ego_grid * f.ego_patch
}

/// Values per ego patch (patch²·3).
pub(crate) fn patch_values(f: &FeatureDims) -> usize {
    f.ego_patch * f.ego_patch * 3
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
