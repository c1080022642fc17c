//! Projective validity refinement (`validity_output = "projected"`, not a block of the paper;
//! docs/model.md). Under an ego-visibility annotation (AssemblyHands' per-image validity, the
//! synthetic benchmark's `--validity ego`), joint j is annotated at t + k when the ego camera of
//! t + k sees it, and the pose head already forecasts that joint *in that camera*. Whether the
//! forecast lies inside the image is then the strongest evidence about the future validity that
//! the model has, yet a Linear on the pose-query features cannot read it off (it is a threshold
//! on a ratio of the outputs). This block reads it off: a small MLP, shared by all joints and
//! steps, maps each forecast joint's normalised image coordinates (x/z, y/z, which need no
//! intrinsics: the image border is a constant of the benchmark that the MLP learns), its depth,
//! the same at t, the validity at t and the step to a logit added to the anchored validity. Its
//! output Linear is zero-initialised, so training starts at the anchored output, and the forecast
//! pose enters detached: the validity loss does not move the pose.

use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::{Device, Tensor};
use kernels::gelu;

use crate::layers::{linear_default, linear_zero};

/// Per-joint features: x/z, y/z, z of the forecast and of the anchor at t, 2v_t − 1, k / T̄.
pub const FEATURES: usize = 8;
/// Smallest depth used in the ratios (metres); points behind or at the camera get this depth.
const MIN_DEPTH: f64 = 0.05;
/// Normalised image coordinates are clamped to ±this (a joint far outside the view).
const MAX_RATIO: f64 = 4.0;

/// The refinement MLP.
#[derive(Module, Debug)]
pub struct ProjectiveValidity {
    /// `FEATURES → hidden`.
    pub fc1: Linear,
    /// `hidden → 1`, zero-initialised.
    pub fc2: Linear,
}

impl ProjectiveValidity {
    /// A new block with `hidden` units.
    pub fn new(hidden: usize, device: &Device) -> Self {
        ProjectiveValidity {
            fc1: linear_default(FEATURES, hidden, true, device),
            fc2: linear_zero(hidden, 1, device),
        }
    }

    /// The logit change of every forecast joint.
    ///
    /// # Shapes
    /// - pose: `[batch, time, horizon, 42, 3]` (metres, each step in its own ego camera)
    /// - anchor: `[batch, time, 42, 3]` (the pose anchor at t, metres)
    /// - valid_now: `[batch, time, 42]` (validity at t, 0/1)
    /// - output: `[batch, time, horizon, 42]`
    pub fn forward(&self, pose: Tensor<5>, anchor: Tensor<4>, valid_now: Tensor<3>) -> Tensor<4> {
        let [b, l, h, j, _] = pose.dims();
        let device = pose.device();
        let forecast = projective(pose.detach()); // [b, l, h, 42, 3]
        let now = projective(anchor.detach().unsqueeze_dim::<5>(2)).expand([b, l, h, j, 3]);
        let sign = valid_now
            .detach()
            .mul_scalar(2.0)
            .sub_scalar(1.0)
            .reshape([b, l, 1, j, 1])
            .expand([b, l, h, j, 1]);
        let steps: Vec<f32> = (1..=h).map(|k| k as f32 / h as f32).collect();
        let step = Tensor::<1>::from_data(burn::tensor::TensorData::new(steps, [h]), &device)
            .reshape([1, 1, h, 1, 1])
            .expand([b, l, h, j, 1]);
        let x = Tensor::cat(vec![forecast, now, sign, step], 4); // [b, l, h, 42, FEATURES]
        self.fc2.forward(gelu(self.fc1.forward(x))).reshape([b, l, h, j])
    }
}

/// `(x/z, y/z, z)` of camera-frame points, with z at least [`MIN_DEPTH`] and the ratios clamped.
///
/// # Shapes
/// - p: `[.., 3]` → `[.., 3]`
fn projective(p: Tensor<5>) -> Tensor<5> {
    let [b, l, h, j, _] = p.dims();
    let z = p.clone().narrow(4, 2, 1).clamp_min(MIN_DEPTH); // [b, l, h, j, 1]
    let xy = (p.narrow(4, 0, 2) / z.clone().expand([b, l, h, j, 2])).clamp(-MAX_RATIO, MAX_RATIO);
    Tensor::cat(vec![xy, z], 4)
}
