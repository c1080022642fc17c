//! Pose and validity head (§3.4, last paragraph): "an MLP layer" per refined pose query →
//! 42×3 coordinates (metres) and 42 validity logits.
//!
//! Choice (docs/model.md): GR-1's action head is `Linear(C→C/2) → Linear(C/2→C/2)` with no
//! non-linearity; here a GELU follows each of the two hidden layers so the "MLP" is one.

use burn::config::Config;
use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::{Device, Tensor};
use kernels::gelu;

use crate::JOINTS;
use crate::layers::{linear_default, linear_zero};

/// Config of [`PoseHead`].
#[derive(Config, Debug)]
pub struct PoseHeadConfig {
    /// Input width C (384).
    #[config(default = 384)]
    pub d_input: usize,
    /// Hidden width (GR-1 action head: 192).
    #[config(default = 192)]
    pub hidden: usize,
    /// Zero-initialise the coordinate Linear, so the head outputs 0 before training (the anchored
    /// pose output: the forecast then starts exactly at the anchor).
    #[config(default = false)]
    pub zero_init_pose: bool,
    /// Zero-initialise the validity Linear (the anchored validity output: the logits then start
    /// at the copy of the last observed validity).
    #[config(default = false)]
    pub zero_init_valid: bool,
}

/// The head.
#[derive(Module, Debug)]
pub struct PoseHead {
    /// `C → hidden`.
    pub fc1: Linear,
    /// `hidden → hidden`.
    pub fc2: Linear,
    /// `hidden → 42·3`.
    pub pose: Linear,
    /// `hidden → 42`.
    pub valid: Linear,
}

impl PoseHeadConfig {
    /// Builds the head.
    pub fn init(&self, device: &Device) -> PoseHead {
        PoseHead {
            fc1: linear_default(self.d_input, self.hidden, true, device),
            fc2: linear_default(self.hidden, self.hidden, true, device),
            pose: if self.zero_init_pose {
                linear_zero(self.hidden, JOINTS * 3, device)
            } else {
                linear_default(self.hidden, JOINTS * 3, true, device)
            },
            valid: if self.zero_init_valid {
                linear_zero(self.hidden, JOINTS, device)
            } else {
                linear_default(self.hidden, JOINTS, true, device)
            },
        }
    }
}

impl PoseHead {
    /// # Shapes
    /// - x: `[batch, time, horizon, C]`
    /// - output: (poses `[batch, time, horizon, joints=42, xyz=3]`, logits `[batch, time, horizon, 42]`)
    pub fn forward(&self, x: Tensor<4>) -> (Tensor<5>, Tensor<4>) {
        let [b, l, h, _] = x.dims();
        let z = gelu(self.fc2.forward(gelu(self.fc1.forward(x))));
        let pose = self.pose.forward(z.clone()).reshape([b, l, h, JOINTS, 3]);
        (pose, self.valid.forward(z))
    }
}
