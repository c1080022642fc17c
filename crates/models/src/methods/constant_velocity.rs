//! Constant velocity (docs/design.md §5), per joint from its last two valid values in the window:
//! with the last at position a (value x_a) and the one before at p (x_p), the velocity is
//! `(x_a − x_p) / (a − p)` per frame and the forecast for frame t + k is `x_a + (t + k − a) · v`.
//! A joint with fewer than two valid values falls back to constant pose (its last valid value,
//! or the documented fallback of `anchor::LastValid`). Validity logits ±10 from the observed
//! validity. No parameters.

use burn::tensor::{Tensor, TensorData};

use crate::Inputs;
use crate::anchor::LastValid;
use crate::error::ModelError;

lengths_only_method!(
    /// Extrapolates the velocity of each joint's last two valid values.
    ConstantVelocity,
    ConstantVelocityConfig,
    "constant-velocity"
);

impl ConstantVelocity {
    /// Each joint extrapolated with the velocity of its last two valid values.
    ///
    /// # Shapes
    /// - inputs.pose `[batch, time, 42, 3]` → `[batch, time, horizon, 42, 3]`
    fn forecast_poses(&self, inputs: &Inputs, [b, l, h, j]: [usize; 4]) -> Result<Tensor<5>, ModelError> {
        let lv = LastValid::of(inputs)?;
        let mut out = Vec::with_capacity(b * l * h * j * 3);
        for bi in 0..b {
            for t in 0..l {
                let row = (bi * l + t) * j;
                for k in 1..=h {
                    for jj in 0..j {
                        let q = row + jj;
                        let x = &lv.value[q * 3..q * 3 + 3];
                        if lv.seen[q] > 0.5 && lv.prev_seen[q] > 0.5 {
                            let (a, p) = (lv.last_pos[q], lv.prev_pos[q]);
                            let ahead = (t + k) as f32 - a;
                            for (xc, pc) in x.iter().zip(&lv.prev_value[q * 3..q * 3 + 3]) {
                                out.push(xc + ahead * ((xc - pc) / (a - p)));
                            }
                        } else {
                            out.extend_from_slice(x);
                        }
                    }
                }
            }
        }
        Ok(Tensor::from_data(TensorData::new(out, [b, l, h, j, 3]), &inputs.pose.device()))
    }
}
