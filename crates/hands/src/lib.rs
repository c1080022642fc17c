//! Hand geometry for exo2egopose: the 42-joint two-hand protocol (docs/design.md §2), pinhole cameras
//! and rigid transforms, and the forecasting metrics of docs/design.md §3.
//!
//! This crate has no tensor library: geometry, metrics and readers build and test in seconds.

pub mod camera;
pub mod joints;
pub mod metrics;

pub use camera::{Intrinsics, Rigid};
pub use joints::{Hand, NUM_HAND_JOINTS, NUM_JOINTS, Pose, Validity};
pub use metrics::{ForecastSample, MetricsAccumulator, Scores};
