//! Constant-pose sanity baseline (DESIGN.md §5): repeats the last observation over the horizon.
//! No parameters; shows how parameterless methods implement [`Forecaster`].

use crate::error::ModelError;
use crate::losses::{LossReport, bce_with_logits, masked_mean, smooth_l1};
use crate::{AuxOutput, Batch, ForecastOutput, Forecaster, Inputs, JOINTS};
use burn::tensor::Tensor;

/// The dims `[batch, time, 42, 3]` of `inputs.pose`, or a shape error (shared by the
/// parameterless baselines).
pub fn check_pose(inputs: &Inputs) -> Result<[usize; 4], ModelError> {
    let [b, l, j, c] = inputs.pose.dims();
    if j != JOINTS || c != 3 {
        return Err(ModelError::Shape {
            name: "pose",
            got: vec![b, l, j, c],
            expected: vec![b, l, JOINTS, 3],
        });
    }
    Ok([b, l, j, c])
}

/// Validity logits ±10 from the observed validity, repeated over `horizon` steps.
///
/// # Shapes
/// - inputs.pose_valid `[batch, time, 42]` → `[batch, time, horizon, 42]`
pub fn observed_validity_logits(inputs: &Inputs, horizon: usize) -> Tensor<4> {
    let [b, l, j] = inputs.pose_valid.dims();
    inputs
        .pose_valid
        .clone()
        .mul_scalar(20.0)
        .sub_scalar(10.0)
        .reshape([b, l, 1, j])
        .expand([b, l, horizon, j])
}

/// Repeats the pose observed at each window position for all `horizon` future steps; validity
/// logits are ±10 from the observed validity.
#[derive(Debug, Clone, Copy)]
pub struct ConstantPose {
    /// Forecast horizon T̄.
    pub horizon: usize,
}

impl Forecaster for ConstantPose {
    fn name(&self) -> &str {
        "constant-pose"
    }

    /// # Shapes
    /// - inputs.pose `[batch, time, 42, 3]` → pose `[batch, time, horizon, 42, 3]`
    fn forward(&self, inputs: &Inputs, _aux: bool) -> Result<ForecastOutput, ModelError> {
        let [b, l, j, _] = check_pose(inputs)?;
        let h = self.horizon;
        let pose = inputs.pose.clone().reshape([b, l, 1, j, 3]).expand([b, l, h, j, 3]);
        Ok(ForecastOutput {
            pose,
            validity_logits: observed_validity_logits(inputs, h),
            aux: AuxOutput::default(),
        })
    }

    fn loss(&self, batch: &Batch, out: &ForecastOutput) -> Result<LossReport, ModelError> {
        let (x, y) = (&batch.inputs, &batch.targets);
        let [b, l, h, j] = y.future_valid.dims();
        let step = x.step_mask.clone();
        let joint_mask =
            (y.future_valid.clone() * step.clone().reshape([b, l, 1, 1])).reshape([b, l, h, j, 1]);
        let pose = masked_mean(smooth_l1(out.pose.clone(), y.future_pose.clone(), 1.0), joint_mask);
        let m = (y.future_mask.clone() * step.reshape([b, l, 1])).reshape([b, l, h, 1]);
        let validity = masked_mean(bce_with_logits(out.validity_logits.clone(), y.future_valid.clone()), m);
        let zero = pose.zeros_like();
        Ok(LossReport {
            total: pose.clone() + validity.clone(),
            pose,
            validity,
            video: zero.clone(),
            frame: zero.clone(),
            ego: zero,
        })
    }
}
