//! The host arrays of a batch of windows and their upload to a device.
//!
//! Per window position i (frame f = start + i) the batch holds:
//! - inputs: MAE / DINOv2 tokens of frame f, the pose of frame f in metres (invalid joints
//!   zeroed), its validity, the timestep mask, and the CLIP embedding of the instruction active at
//!   frame f (`Episode::instruction_index_at(f)`; zeros where none is), so no position sees an
//!   instruction before its frame does — as at test time;
//! - pose targets: frames f+1..f+T̄ (masked past the episode end);
//! - Exo targets (docs/design.md §4, first exo view): v_exo = mean MAE CLS of the exo frames
//!   aligned to the ego frames `[start, f+T̄] ∩ episode` (T' = i+1, so t−T'+1 = start), `f_exo[k]` =
//!   MAE CLS of the exo frame aligned to f+1+k, masked past the episode end; both masked when
//!   there is no exo view;
//! - ego patches: the raw pixels (0..1) of frame f as `grid²` patches of `p·p·3` values (MAE
//!   patch order); the model's loss compares its prediction at i with position i+3.
//!
//! For a method that reads no features (`Dims::features` is `None`) the feature inputs and
//! targets are one zero per entry.

use burn::tensor::{Device, Tensor, TensorData};
use datasets::window::{Window, window_poses};
use models::{Batch, Inputs, JOINTS, Targets};

use super::episode::SplitData;
use super::{Dims, ego_side, patch_values};

impl SplitData {
    /// Builds the host arrays of a batch of windows.
    pub fn host_batch(&self, windows: &[Window]) -> HostBatch {
        let dims = &self.dims;
        let d = dims.batch_features();
        let (l, h, cv) = (dims.spec.len, dims.spec.horizon, d.vision_dim);
        let (side, pv, np) = (ego_side(&d), patch_values(&d), d.ego_grid * d.ego_grid);
        let b = windows.len();
        let mut x = HostBatch::zeros(b, dims);
        for (bi, w) in windows.iter().enumerate() {
            let e = &self.episodes[w.episode];
            let ep = &e.episode;
            let n = ep.num_frames();
            let wp = window_poses(ep, w, dims.spec);
            x.labels.push(format!("{}@{}", ep.id(), w.start));
            x.episodes.push(models::methods::episode_key(ep.id()));
            for i in 0..w.valid_len {
                let f = w.start + i;
                let bl = bi * l + i;
                x.step_mask[bl] = 1.0;
                if let Some(ii) = ep.instruction_index_at(f).filter(|_| e.has_features()) {
                    let src = &e.text[ii * d.text_dim..(ii + 1) * d.text_dim];
                    x.text[bl * d.text_dim..(bl + 1) * d.text_dim].copy_from_slice(src);
                }
                if e.has_features() {
                    let m = d.mae_tokens * cv;
                    x.mae[bl * m..(bl + 1) * m].copy_from_slice(&e.mae[f * m..(f + 1) * m]);
                    let m = d.dino_tokens * cv;
                    x.dino[bl * m..(bl + 1) * m].copy_from_slice(&e.dino[f * m..(f + 1) * m]);
                }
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
                if let Some(exo) = &e.exo_target {
                    let ce = d.exo_dim();
                    let hi = (f + h).min(n - 1);
                    let mut acc = vec![0f32; ce];
                    for g in w.start..=hi {
                        let te = ep.exo_time(0, g);
                        for (a, v) in acc.iter_mut().zip(&exo[te * ce..(te + 1) * ce]) {
                            *a += v;
                        }
                    }
                    let cnt = (hi + 1 - w.start) as f32;
                    for (o, a) in x.exo_video[bl * ce..(bl + 1) * ce].iter_mut().zip(&acc) {
                        *o = a / cnt;
                    }
                    x.exo_video_mask[bl] = 1.0;
                    for k in 0..h {
                        let g = f + 1 + k;
                        if g < n {
                            let te = ep.exo_time(0, g);
                            let blk = bl * h + k;
                            x.exo_frames[blk * ce..(blk + 1) * ce]
                                .copy_from_slice(&exo[te * ce..(te + 1) * ce]);
                            x.exo_frames_mask[blk] = 1.0;
                        }
                    }
                }
                if !e.has_features() {
                    continue;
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
    /// `models::methods::episode_key` of each window's episode (`models::Inputs::episodes`).
    pub episodes: Vec<u64>,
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
    fn zeros(b: usize, dims: &Dims) -> Self {
        let d = dims.batch_features();
        let (l, h, cv) = (dims.spec.len, dims.spec.horizon, d.vision_dim);
        let z = |n: usize| vec![0f32; n];
        HostBatch {
            batch: b,
            dims: *dims,
            labels: Vec::with_capacity(b),
            episodes: Vec::with_capacity(b),
            text: z(b * l * d.text_dim),
            mae: z(b * l * d.mae_tokens * cv),
            dino: z(b * l * d.dino_tokens * cv),
            pose: z(b * l * JOINTS * 3),
            pose_valid: z(b * l * JOINTS),
            step_mask: z(b * l),
            future_pose: z(b * l * h * JOINTS * 3),
            future_valid: z(b * l * h * JOINTS),
            future_mask: z(b * l * h),
            exo_video: z(b * l * d.exo_dim()),
            exo_video_mask: z(b * l),
            exo_frames: z(b * l * h * d.exo_dim()),
            exo_frames_mask: z(b * l * h),
            ego_patches: z(b * l * d.ego_grid * d.ego_grid * patch_values(&d)),
        }
    }

    /// The windows `range` of the batch, in order.
    pub fn slice(&self, range: std::ops::Range<usize>) -> HostBatch {
        let b = self.batch.max(1);
        let rows = |v: &Vec<f32>| {
            let per = v.len() / b;
            v[range.start * per..range.end * per].to_vec()
        };
        HostBatch {
            batch: range.len(),
            dims: self.dims,
            labels: self.labels[range.clone()].to_vec(),
            episodes: self.episodes[range.clone()].to_vec(),
            text: rows(&self.text),
            mae: rows(&self.mae),
            dino: rows(&self.dino),
            pose: rows(&self.pose),
            pose_valid: rows(&self.pose_valid),
            step_mask: rows(&self.step_mask),
            future_pose: rows(&self.future_pose),
            future_valid: rows(&self.future_valid),
            future_mask: rows(&self.future_mask),
            exo_video: rows(&self.exo_video),
            exo_video_mask: rows(&self.exo_video_mask),
            exo_frames: rows(&self.exo_frames),
            exo_frames_mask: rows(&self.exo_frames_mask),
            ego_patches: rows(&self.ego_patches),
        }
    }

    /// `parts` contiguous shards, in order, whose sizes differ by at most one (the first
    /// `batch % parts` are one larger); no shard is empty, so a batch smaller than `parts` gives
    /// `batch` shards.
    pub fn split(&self, parts: usize) -> Vec<HostBatch> {
        let n = parts.clamp(1, self.batch.max(1));
        let (q, r) = (self.batch / n, self.batch % n);
        let mut start = 0;
        (0..n)
            .map(|k| {
                let len = q + usize::from(k < r);
                let s = self.slice(start..start + len);
                start += len;
                s
            })
            .collect()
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
        let d = self.dims.batch_features();
        let (b, l, h, cv) = (self.batch, self.dims.spec.len, self.dims.spec.horizon, d.vision_dim);
        let t = |v: &Vec<f32>, shape: Vec<usize>| TensorData::new(v.clone(), shape);
        let np = d.ego_grid * d.ego_grid;
        let mut batch = Batch {
            inputs: Inputs {
                text: Tensor::from_data(t(&self.text, vec![b, l, d.text_dim]), device),
                mae: Tensor::from_data(t(&self.mae, vec![b, l, d.mae_tokens, cv]), device),
                dino: Tensor::from_data(t(&self.dino, vec![b, l, d.dino_tokens, cv]), device),
                pose: Tensor::from_data(t(&self.pose, vec![b, l, JOINTS, 3]), device),
                episodes: self.episodes.clone(),
                pose_valid: Tensor::from_data(t(&self.pose_valid, vec![b, l, JOINTS]), device),
                step_mask: Tensor::from_data(t(&self.step_mask, vec![b, l]), device),
                privileged: None,
            },
            targets: Targets {
                future_pose: Tensor::from_data(t(&self.future_pose, vec![b, l, h, JOINTS, 3]), device),
                future_valid: Tensor::from_data(t(&self.future_valid, vec![b, l, h, JOINTS]), device),
                future_mask: Tensor::from_data(t(&self.future_mask, vec![b, l, h]), device),
                exo_video: Tensor::from_data(t(&self.exo_video, vec![b, l, d.exo_dim()]), device),
                exo_video_mask: Tensor::from_data(t(&self.exo_video_mask, vec![b, l]), device),
                exo_frames: Tensor::from_data(t(&self.exo_frames, vec![b, l, h, d.exo_dim()]), device),
                exo_frames_mask: Tensor::from_data(t(&self.exo_frames_mask, vec![b, l, h]), device),
                ego_patches: Tensor::from_data(
                    t(&self.ego_patches, vec![b, l, np, patch_values(&d)]),
                    device,
                ),
            },
        };
        // The Exo upper bound reads the Exo targets as inputs (tensor clones share storage).
        batch.inputs.privileged = Some(models::Privileged::of(&batch.targets));
        batch
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{FeatureSource, open_benchmark};

    /// Every window position carries the instruction active at its own frame: a window that
    /// spans an instruction change shows the earlier instruction before the change, never the
    /// later one.
    #[test]
    fn each_position_gets_the_instruction_of_its_own_frame() {
        let dir = std::env::temp_dir().join(format!("batch-instr-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = datasets::synth::SynthConfig { episodes: 3, seed: 2, image_size: 32, ..Default::default() };
        datasets::synth::generate(&dir, &cfg, &|_, _| {}).expect("synth");
        let bench = open_benchmark(&dir).expect("bench");
        let needs = <models::Exo2EgoPoseConfig as models::MethodConfig>::data_needs(
            &models::Exo2EgoPoseConfig::tiny(),
        );
        let data = SplitData::load(&bench, "train", &FeatureSource::OnTheFly { seed: 0 }, Dims::of(needs))
            .expect("load");
        let dt = data.dims.batch_features().text_dim;
        let windows = data.training_windows();
        let mut changes = 0;
        for w in &windows {
            let e = &data.episodes[w.episode];
            let ep = &e.episode;
            let idx: Vec<Option<usize>> =
                (0..w.valid_len).map(|i| ep.instruction_index_at(w.start + i)).collect();
            if idx.windows(2).all(|p| p[0] == p[1]) {
                continue;
            }
            changes += 1;
            let hb = data.host_batch(std::slice::from_ref(w));
            for (i, ii) in idx.iter().enumerate() {
                let row = &hb.text[i * dt..(i + 1) * dt];
                let own = ii.map_or_else(|| vec![0.0; dt], |k| e.text[k * dt..(k + 1) * dt].to_vec());
                assert_eq!(row, own.as_slice(), "window {}@{} position {i}", ep.id(), w.start);
                let last = idx[w.valid_len - 1];
                if last != *ii {
                    let later = last.map(|k| &e.text[k * dt..(k + 1) * dt]);
                    assert_ne!(Some(row), later, "position {i} sees the later instruction");
                }
            }
        }
        assert!(changes > 0, "no window spans an instruction change");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
