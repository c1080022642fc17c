//! The baseline `eval` compares a method with: constant pose — each joint's last valid value in
//! the observed window (`models::methods::ConstantPose`) — run through the same protocol on the
//! same split, whose per-horizon curve `eval` draws beside the method's.
//! (The demo's table compares with all three non-learned baselines; docs/demo.md.)

use burn::tensor::Device;
use models::methods::ConstantPose;
use train::data::SplitData;

use crate::error::EvalError;
use crate::protocol::evaluate;
use crate::report::Report;

/// The legend entry of the constant-pose curve.
pub const CONSTANT_POSE_LABEL: &str = "constant pose (last valid)";

/// Constant pose's report on `data` for forecasts of `horizon` steps, run as [`evaluate`] runs a
/// method (batches of `batch_size` windows built by `workers` threads).
pub fn constant_pose(
    data: &SplitData,
    horizon: usize,
    device: &Device,
    batch_size: usize,
    workers: usize,
) -> Result<Report, EvalError> {
    let constant = ConstantPose::new(horizon);
    Ok(evaluate(&constant, data, device, batch_size, workers)?.report)
}
