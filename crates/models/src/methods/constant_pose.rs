//! Constant pose (docs/design.md §5): repeats each joint's last valid value in the window
//! (`anchor::LastValid`, with its documented fallback for joints not seen yet) over the horizon;
//! validity logits ±10 from the observed validity. No parameters.

use super::{baseline_loss, check_pose, observed_validity_logits};
use crate::MethodConfig;
use crate::anchor::LastValid;
use crate::error::ModelError;
use crate::{AuxOutput, Batch, ForecastOutput, Forecaster, Inputs, LossReport};

lengths_only_method!(
    /// Repeats each joint's last valid value.
    ConstantPose,
    ConstantPoseConfig,
    "constant-pose"
);

impl Forecaster for ConstantPose {
    fn name(&self) -> &str {
        ConstantPoseConfig::NAME
    }

    /// # Shapes
    /// - inputs.pose `[batch, time, 42, 3]` → pose `[batch, time, horizon, 42, 3]`
    fn forward(&self, inputs: &Inputs, _aux: bool) -> Result<ForecastOutput, ModelError> {
        let [b, l, j, _] = check_pose(inputs)?;
        let h = self.horizon;
        let anchor = LastValid::of(inputs)?.value_tensor(&inputs.pose.device());
        let pose = anchor.reshape([b, l, 1, j, 3]).expand([b, l, h, j, 3]);
        Ok(ForecastOutput {
            pose,
            validity_logits: observed_validity_logits(inputs, h),
            aux: AuxOutput::default(),
        })
    }

    fn loss(&self, batch: &Batch, out: &ForecastOutput) -> Result<LossReport, ModelError> {
        baseline_loss(batch, out)
    }
}
