//! The episodes of a split in memory: poses and validity (from the benchmark, docs/design.md §2),
//! the frozen encoder features, and each ego frame resized to the ego decoder's input as raw
//! pixels (the L_E target). Methods that read poses only get the poses alone.

use std::path::Path;

use datasets::window::{Window, training_windows};
use datasets::{Benchmark, Episode};
use models::methods::ExoBank;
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
    /// MAE CLS of the first exo view `[T_exo, Cv]`, if there is one (the retrieval bank's values).
    pub(crate) exo_cls: Option<Vec<f32>>,
    /// The Exo target of each frame of the first exo view `[T_exo, FeatureDims::exo_dim]`: its
    /// MAE CLS or its MAE patch tokens (`FeatureDims::exo_target`).
    pub(crate) exo_target: Option<Vec<f32>>,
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

/// The Exo target rows `[T_exo, exo_dim]` of an exo view's MAE tokens `[T_exo, 1 + Nm, Cv]`.
fn exo_target(tokens: &encoders::FeatureArray, fd: &FeatureDims) -> Vec<f32> {
    let (row, cv) = (tokens.shape[1] * tokens.shape[2], tokens.shape[2]);
    let (from, len) = match fd.exo_target {
        models::ExoTarget::Cls => (0, cv),
        models::ExoTarget::Patches => (cv, row - cv),
    };
    tokens.row_range(from, len).data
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
        exo_target: None,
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
        data.exo_cls = feats.exo_cls(0).map(|a| a.data);
        data.exo_target = feats.exo_mae.first().map(|a| exo_target(a, fd));
        data.mae = feats.ego_mae.data;
        data.dino = feats.ego_dinov2.data;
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

    /// The statistics a method may fit before training (`models::Method::fit`), with the
    /// retrieval bank when the method asks for one (`Dims::exo_bank`).
    pub fn train_stats(&self) -> TrainStats {
        let mut stats = TrainStats::from_poses(
            self.episodes.iter().flat_map(|e| e.episode.poses.iter().zip(&e.episode.valid)),
        );
        stats.exo_bank = self.dims.exo_bank.map(|n| self.exo_bank(n));
        stats.validity_kept = TrainStats::validity_kept(
            self.episodes.iter().map(|e| e.episode.valid.as_slice()),
            self.dims.spec.horizon,
        );
        stats.validity_history = Some(models::validity_history::ValidityHistory::count(
            self.episodes.iter().map(|e| e.episode.valid.as_slice()),
            self.dims.spec.len,
            self.dims.spec.horizon,
        ));
        stats.exo_moments = self.dims.features.and_then(|d| {
            models::ExoMoments::of(self.episodes.iter().filter_map(|e| e.exo_target.as_deref()), d.exo_dim())
        });
        stats
    }

    /// The retrieval bank (`models::ExoBank`) of at most `max_entries` entries, evenly spaced over
    /// every (episode, frame t) of the split whose episode has features and an exo view and
    /// whose frame t has a successor (a fixed stride over that list, so it is deterministic).
    pub fn exo_bank(&self, max_entries: usize) -> ExoBank {
        let mut bank = ExoBank::default();
        let Some(d) = self.dims.features else { return bank };
        let (l, h, cv, dt) = (self.dims.spec.len, self.dims.spec.horizon, d.vision_dim, d.text_dim);
        let candidates: Vec<(usize, usize)> = self
            .episodes
            .iter()
            .enumerate()
            .filter(|(_, e)| e.has_features() && e.exo_cls.is_some())
            .flat_map(|(i, e)| (0..e.episode.num_frames().saturating_sub(1)).map(move |t| (i, t)))
            .collect();
        if candidates.is_empty() || max_entries == 0 {
            return bank;
        }
        let stride = candidates.len().div_ceil(max_entries);
        let tok = d.mae_tokens * cv;
        for &(i, t) in candidates.iter().step_by(stride) {
            let e = &self.episodes[i];
            let ep = &e.episode;
            let n = ep.num_frames();
            let lo = (t + 1).saturating_sub(l);
            let mut key = vec![0f32; cv];
            for f in lo..=t {
                for (k, v) in key.iter_mut().zip(&e.mae[f * tok..f * tok + cv]) {
                    *k += v / (t + 1 - lo) as f32;
                }
            }
            bank.vision_keys.extend(key);
            match ep.instruction_index_at(t) {
                Some(ii) => bank.text_keys.extend_from_slice(&e.text[ii * dt..(ii + 1) * dt]),
                None => bank.text_keys.extend(std::iter::repeat_n(0.0, dt)),
            }
            let cls = e.exo_cls.as_deref().unwrap_or_default();
            for k in 0..h {
                let g = t + 1 + k;
                if g < n {
                    let te = ep.exo_time(0, g);
                    bank.values.extend_from_slice(&cls[te * cv..(te + 1) * cv]);
                    bank.value_mask.push(1.0);
                } else {
                    bank.values.extend(std::iter::repeat_n(0.0, cv));
                    bank.value_mask.push(0.0);
                }
            }
            bank.episodes.push(models::methods::episode_key(ep.id()));
            bank.entries += 1;
        }
        bank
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
