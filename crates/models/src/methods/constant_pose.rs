//! Constant pose (docs/design.md §5): repeats each joint's last valid value in the window
//! (`anchor::LastValid`, with its documented fallback for joints not seen yet) over the horizon;
//! validity logits ±10 from the observed validity. No parameters.

use burn::tensor::Tensor;

use crate::Inputs;
use crate::anchor::LastValid;
use crate::error::ModelError;

lengths_only_method!(
    /// Repeats each joint's last valid value.
    ConstantPose,
    ConstantPoseConfig,
    "constant-pose"
);

impl ConstantPose {
    /// Each joint's last valid value, repeated over the horizon.
    ///
    /// # Shapes
    /// - inputs.pose `[batch, time, 42, 3]` → `[batch, time, horizon, 42, 3]`
    fn forecast_poses(&self, inputs: &Inputs, [b, l, h, j]: [usize; 4]) -> Result<Tensor<5>, ModelError> {
        let anchor = LastValid::of(inputs)?.value_tensor(&inputs.pose.device());
        Ok(anchor.reshape([b, l, 1, j, 3]).expand([b, l, h, j, 3]))
    }
}
