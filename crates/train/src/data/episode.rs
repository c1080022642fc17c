//! The episodes of a split in memory: poses and validity (from the benchmark, docs/design.md §2),
//! the frozen encoder features, and each ego frame resized to the ego decoder's input as raw
//! pixels (the L_E target). Methods that read poses only get the poses alone.

use std::path::Path;

use datasets::window::{Window, training_windows};
use datasets::{Benchmark, Episode};
use models::{FeatureDims, TrainStats};

use super::cache::{FeatureSource, Features};
use super::{DataError, Dims, ego_side};

/// One episode with everything a batch needs.
#[derive(Debug, Clone)]
pub struct EpisodeData {
    /// The episode (poses in mm, cameras, instructions).
    pub episode: Episode,
    /// MAE tokens `[T, 1 + Pm, Cv]` (empty when the method reads no features).
    pub(crate) mae: Vec<f32>,
    /// DINOv2 tokens `[T, 1 + Pd, Cv]`.
    pub(crate) dino: Vec<f32>,
    /// MAE CLS of the first exo view `[T_exo, Cv]`, if there is one.
    pub(crate) exo_cls: Option<Vec<f32>>,
    /// CLIP text embedding per instruction `[I, Dt]`.
    pub(crate) text: Vec<f32>,
    /// Ego frames resized to the decoder input, RGB8 `[T, side, side, 3]`.
    pub(crate) ego_pixels: Vec<u8>,
}

impl EpisodeData {
    /// Whether the frozen features were loaded.
    pub fn has_features(&self) -> bool {
        !self.mae.is_empty()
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

/// Box/nearest resize of an RGB8 image to `side × side` (area average when shrinking by an
/// integer factor, nearest otherwise).
pub(crate) fn resize_rgb(img: &datasets::image::RgbImage, side: usize) -> Vec<u8> {
    let (w, h) = (img.width as usize, img.height as usize);
    if w == side && h == side {
        return img.data.clone();
    }
    let mut out = vec![0u8; side * side * 3];
    let (fx, fy) = (w / side.max(1), h / side.max(1));
    let integer = fx >= 1 && fy >= 1 && w == fx * side && h == fy * side;
    for y in 0..side {
        for x in 0..side {
            for c in 0..3 {
                let v = if integer {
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

fn load_episode_data(
    ep: Episode,
    features: &Features,
    dims: Option<&FeatureDims>,
) -> Result<EpisodeData, DataError> {
    let mut data = EpisodeData {
        mae: vec![],
        dino: vec![],
        exo_cls: None,
        text: vec![],
        ego_pixels: vec![],
        episode: ep,
    };
    let Some(fd) = dims else { return Ok(data) };
    let ep = &data.episode;
    if let Some(feats) = features.episode(ep, fd)? {
        let side = ego_side(fd);
        let mut ego_pixels = Vec::with_capacity(ep.num_frames() * side * side * 3);
        for t in 0..ep.num_frames() {
            let img = datasets::image::read_image(&ep.ego_frame_path(t))?;
            ego_pixels.extend(resize_rgb(&img, side));
        }
        data.mae = feats.ego_mae.data;
        data.dino = feats.ego_dinov2.data;
        data.exo_cls = feats.exo_mae_cls.into_iter().next().map(|a| a.data);
        data.text = feats.text.data;
        data.ego_pixels = ego_pixels;
    }
    Ok(data)
}

impl SplitData {
    /// Loads the episodes of `split` with the features `dims` asks for from `source`.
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
        let episodes = ids.iter().map(|id| bench.load_episode(id)).collect::<Result<Vec<_>, _>>()?;
        Self::from_episodes(split, episodes, source, &bench.root, dims)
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
        let features = Features::open(source, benchmark, &dims)?;
        let episodes = episodes
            .into_iter()
            .map(|ep| load_episode_data(ep, &features, dims.features.as_ref()))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(SplitData { split: name.to_string(), dims, episodes })
    }

    /// Frames per episode.
    pub fn num_frames(&self) -> Vec<usize> {
        self.episodes.iter().map(|e| e.episode.num_frames()).collect()
    }

    /// Every training window of the split (docs/design.md §3).
    pub fn training_windows(&self) -> Vec<Window> {
        training_windows(&self.num_frames(), self.dims.spec)
    }

    /// The statistics a method may fit before training (`models::Method::fit`).
    pub fn train_stats(&self) -> TrainStats {
        TrainStats::from_poses(
            self.episodes.iter().flat_map(|e| e.episode.poses.iter().zip(&e.episode.valid)),
        )
    }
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
