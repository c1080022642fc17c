//! Random batches of the right shapes for a config (tests, examples, benchmarks). Poses move
//! smoothly so that future targets are consistent with the observations.

use burn::tensor::{Device, Distribution, Tensor};

use crate::exo2egopose::Exo2EgoPoseConfig;
use crate::{Batch, Inputs, JOINTS, Privileged, Targets};

impl Batch {
    /// A batch of `batch` full windows (no padding, every joint valid) with random features
    /// drawn on `device` (seed it with `device.seed(…)` for reproducibility).
    pub fn random(cfg: &Exo2EgoPoseConfig, batch: usize, device: &Device) -> Self {
        let (b, l, h, cv) = (batch, cfg.seq_len, cfg.horizon, cfg.vision_dim);
        let n = Distribution::Normal(0.0, 1.0);
        // Pose track of l + h frames: base pose + linear drift, in metres.
        let base = Tensor::<4>::random([b, 1, JOINTS, 3], Distribution::Uniform(-0.2, 0.2), device)
            .add(Tensor::<4>::from_floats([[[[0.0, 0.0, 0.4]]]], device));
        let vel = Tensor::<4>::random([b, 1, JOINTS, 3], Distribution::Uniform(-0.01, 0.01), device);
        let steps: Vec<f32> = (0..l + h).map(|t| t as f32).collect();
        let t = Tensor::<1>::from_floats(steps.as_slice(), device).reshape([1, l + h, 1, 1]);
        let track = base + vel * t; // [b, l+h, 42, 3]
        let future: Vec<Tensor<4>> = (0..l).map(|i| track.clone().narrow(1, i + 1, h)).collect();
        let future_pose = Tensor::stack(future, 1); // [b, l, h, 42, 3]
        let ones = |shape: [usize; 3]| Tensor::<3>::ones(shape, device);
        let p = cfg.ego_grid * cfg.ego_grid;
        let mut batch = Batch {
            inputs: Inputs {
                text: Tensor::random([b, l, cfg.text_dim], n, device),
                mae: Tensor::random([b, l, 1 + cfg.mae_patches, cv], n, device),
                dino: Tensor::random([b, l, 1 + cfg.dino_patches, cv], n, device),
                pose: track.narrow(1, 0, l),
                pose_valid: ones([b, l, JOINTS]),
                step_mask: Tensor::ones([b, l], device),
                episodes: (0..b as u64).collect(),
                privileged: None,
            },
            targets: Targets {
                future_pose,
                future_valid: Tensor::ones([b, l, h, JOINTS], device),
                future_mask: ones([b, l, h]),
                exo_video: Tensor::random([b, l, cfg.exo_dim()], n, device),
                exo_video_mask: Tensor::ones([b, l], device),
                exo_frames: Tensor::random([b, l, h, cfg.exo_dim()], n, device),
                exo_frames_mask: ones([b, l, h]),
                ego_patches: Tensor::random(
                    [b, l, p, cfg.ego_patch_values()],
                    Distribution::Uniform(0.0, 1.0),
                    device,
                ),
            },
        };
        batch.inputs.privileged = Some(Privileged::of(&batch.targets));
        batch
    }
}
