//! Forecasting metrics (docs/design.md §3), all validity-aware and in millimetres.
//!
//! Every figure is a **pooled mean**: the sum of per-joint errors over all counted
//! (sample, step, joint) entries divided by their number.
//!
//! - **MPJPE** (root-aligned, the paper's metric): for hand h with wrist w_h and step k where
//!   `gt_valid_k[w_h]`, every joint j of h with `gt_valid_k[j]` counts with
//!   `‖(pred_k[j] − pred_k[w_h]) − (gt_k[j] − gt_k[w_h])‖`. The wrist itself counts (error 0), as in
//!   the InterHand2.6M / AssemblyHands evaluation; a hand whose GT wrist is invalid is skipped.
//! - **MPJVE**: displacements `d_k = s_k − s_{k−1}` with `pred_0 = gt_0 = s_0` (the last
//!   observation); joint j at step k counts where `gt_valid_k[j]` and `gt_valid_{k−1}[j]` (for k = 1
//!   the last observation's validity); not root-aligned.
//! - **Absolute MPJPE**: no alignment, every joint with `gt_valid_k[j]`.
//! - **Final-step MPJPE**: root-aligned, k = T̄ only; **per-horizon**: root-aligned, one per k.
//!
//! The camera-stabilised figures (the same three with every future pose moved into the ego camera
//! of frame t) are in [`stabilised`]; the breakdowns (wrist ADE/FDE, in view / out of view, ego
//! visibility groups, validity precision/recall/F1 against repeating the last validity, by frames
//! out of view) in [`breakdown`]; both use the same per-hand error definitions.

use crate::camera::Rigid;
use crate::joints::{Hand, NUM_JOINTS, Pose, Validity};
use serde::{Deserialize, Serialize};

pub mod breakdown;
pub mod stabilised;

pub use breakdown::{
    Breakdown, BreakdownAccumulator, Confusion, GroupScores, HistoryAccumulator, HistoryBucket, JointGroup,
    OUT_OF_VIEW_BUCKETS, VisibilityGroups,
};
pub use stabilised::{StabilisedAccumulator, StabilisedScores};

/// One forecast with its ground truth, with the fields of a forecast-file sample (docs/design.md §3).
/// (The file reader/writer is `datasets::forecast_file`; it validates every field.)
#[derive(Debug, Clone, PartialEq)]
pub struct ForecastSample {
    /// Episode id.
    pub episode: String,
    /// Index of the last observed frame.
    pub t: usize,
    /// Predicted poses, `[horizon][42][3]`, mm.
    pub pred: Vec<Pose>,
    /// Predicted validity probabilities, `[horizon][42]` (optional; scored only by the validity
    /// precision / recall of [`Breakdown`]).
    pub pred_valid: Option<Vec<[f32; NUM_JOINTS]>>,
    /// Ground-truth poses, `[horizon][42][3]`, mm.
    pub gt: Vec<Pose>,
    /// Ground-truth validity, `[horizon][42]`.
    pub gt_valid: Vec<Validity>,
    /// The last observed pose, `[42][3]`, mm.
    pub last_obs: Pose,
    /// Validity of the last observed pose.
    pub last_obs_valid: Validity,
    /// World→ego-camera transforms `[R | t]` (mm) of frame t, then of frames t+1..t+T̄
    /// (`[horizon + 1]`; optional). The camera-stabilised figures ([`stabilised`]) need them.
    pub ego_extrinsics: Option<Vec<Rigid>>,
    /// Which joints the ego camera sees at frame t (optional). Under the `ego` validity rule it
    /// equals `last_obs_valid`; under a multi-view rule a joint outside the ego view can be valid.
    /// The ego-visibility groups of [`Breakdown`] read it, `last_obs_valid` when absent.
    pub last_obs_ego_visible: Option<Validity>,
}

/// Final scores of a set of forecasts. A figure with no counted entry is `None`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    /// Number of samples scored.
    pub samples: usize,
    /// Root-aligned MPJPE, mm.
    pub mpjpe_mm: Option<f64>,
    /// MPJVE, mm.
    pub mpjve_mm: Option<f64>,
    /// Absolute (unaligned) MPJPE, mm.
    pub mpjpe_abs_mm: Option<f64>,
    /// Root-aligned MPJPE at the last horizon step, mm.
    pub final_mm: Option<f64>,
    /// Root-aligned MPJPE per horizon step k = 1..T̄, mm.
    pub per_horizon_mm: Vec<Option<f64>>,
}

/// Errors of the metric code: inputs whose lengths do not match the horizon.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    /// A per-step array has the wrong number of steps.
    #[error("field `{field}` has {got} steps, expected the horizon {expected}")]
    Horizon {
        /// The field's name.
        field: &'static str,
        /// Its length.
        got: usize,
        /// The horizon.
        expected: usize,
    },
    /// `ego_extrinsics` does not hold one transform for frame t and one per future step.
    #[error(
        "field `ego_extrinsics` has {got} transforms, expected {expected} (frame t and the horizon's steps)"
    )]
    Extrinsics {
        /// Its length.
        got: usize,
        /// The horizon + 1.
        expected: usize,
    },
}

impl MetricsError {
    /// The sample field at fault.
    pub fn field(&self) -> &'static str {
        match self {
            MetricsError::Horizon { field, .. } => field,
            MetricsError::Extrinsics { .. } => "ego_extrinsics",
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Mean {
    sum: f64,
    count: u64,
}

impl Mean {
    fn push(&mut self, e: f64) {
        self.sum += e;
        self.count += 1;
    }
    fn merge(&mut self, other: &Mean) {
        self.sum += other.sum;
        self.count += other.count;
    }
    fn get(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum / self.count as f64)
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn p64(p: &[f32; 3]) -> [f64; 3] {
    [p[0] as f64, p[1] as f64, p[2] as f64]
}

fn minus(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// A pose in f64 (the camera-stabilised poses of [`stabilised`]).
type Pose64 = [[f64; 3]; NUM_JOINTS];

/// Joint coordinates as f64, from a stored pose (f32) or a transformed one (f64).
trait Joints {
    fn joint(&self, j: usize) -> [f64; 3];
}

impl Joints for Pose {
    fn joint(&self, j: usize) -> [f64; 3] {
        p64(&self[j])
    }
}

impl Joints for Pose64 {
    fn joint(&self, j: usize) -> [f64; 3] {
        self[j]
    }
}

/// One step of a forecast: (pred, gt, gt validity).
type Step<'a, P = Pose> = (&'a P, &'a P, &'a Validity);

/// The arrays of one forecast, checked against the horizon.
#[derive(Clone, Copy)]
struct Forecast<'a> {
    pred: &'a [Pose],
    gt: &'a [Pose],
    gt_valid: &'a [Validity],
    last_obs: &'a Pose,
    last_obs_valid: &'a Validity,
}

impl<'a> Forecast<'a> {
    fn new(
        horizon: usize,
        pred: &'a [Pose],
        gt: &'a [Pose],
        gt_valid: &'a [Validity],
        last_obs: &'a Pose,
        last_obs_valid: &'a Validity,
    ) -> Result<Self, MetricsError> {
        for (field, got) in [("pred", pred.len()), ("gt", gt.len()), ("gt_valid", gt_valid.len())] {
            if got != horizon {
                return Err(MetricsError::Horizon { field, got, expected: horizon });
            }
        }
        Ok(Forecast { pred, gt, gt_valid, last_obs, last_obs_valid })
    }

    fn horizon(&self) -> usize {
        self.pred.len()
    }

    /// Future step `k` (0-based).
    fn step(&self, k: usize) -> Step<'a> {
        (&self.pred[k], &self.gt[k], &self.gt_valid[k])
    }

    /// The step before future step `k`: the last observation (pred_0 = gt_0 = s_0) for k = 0.
    fn previous(&self, k: usize) -> Step<'a> {
        if k == 0 { (self.last_obs, self.last_obs, self.last_obs_valid) } else { self.step(k - 1) }
    }
}

/// Root-aligned errors of `hand` at one step: `f` gets the joint and the error of every counted
/// joint (the wrist included, with 0); nothing when the GT wrist is invalid.
fn aligned_errors<P: Joints>(hand: Hand, (p, g, v): Step<'_, P>, mut f: impl FnMut(usize, f64)) {
    let w = hand.wrist();
    if !v[w] {
        return;
    }
    let (pw, gw) = (p.joint(w), g.joint(w));
    for j in hand.joints() {
        if v[j] {
            f(j, dist(minus(p.joint(j), pw), minus(g.joint(j), gw)));
        }
    }
}

/// Unaligned errors at one step: `f` gets the error of every joint valid at this step.
fn absolute_errors<P: Joints>((p, g, v): Step<'_, P>, mut f: impl FnMut(f64)) {
    for j in (0..NUM_JOINTS).filter(|&j| v[j]) {
        f(dist(p.joint(j), g.joint(j)));
    }
}

/// Velocity errors of `joints` at one step: `f` gets the error of every joint valid at this step
/// and at the previous one.
fn velocity_errors<P: Joints>(
    joints: std::ops::Range<usize>,
    (p, g, v): Step<'_, P>,
    (pp, gp, vp): Step<'_, P>,
    mut f: impl FnMut(f64),
) {
    for j in joints {
        if v[j] && vp[j] {
            let dp = minus(p.joint(j), pp.joint(j));
            let dg = minus(g.joint(j), gp.joint(j));
            f(dist(dp, dg));
        }
    }
}

/// Accumulates pooled sums over samples; [`MetricsAccumulator::finish`] gives the [`Scores`].
#[derive(Debug, Clone)]
pub struct MetricsAccumulator {
    horizon: usize,
    samples: usize,
    mpjpe: Mean,
    mpjve: Mean,
    abs: Mean,
    per_horizon: Vec<Mean>,
}

impl MetricsAccumulator {
    /// An empty accumulator for forecasts of `horizon` steps.
    pub fn new(horizon: usize) -> Self {
        MetricsAccumulator {
            horizon,
            samples: 0,
            mpjpe: Mean::default(),
            mpjve: Mean::default(),
            abs: Mean::default(),
            per_horizon: vec![Mean::default(); horizon],
        }
    }

    /// The horizon this accumulator scores.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Adds one stored forecast sample.
    pub fn add_sample(&mut self, s: &ForecastSample) -> Result<(), MetricsError> {
        self.add(&s.pred, &s.gt, &s.gt_valid, &s.last_obs, &s.last_obs_valid)
    }

    /// Adds one forecast: `pred`, `gt`, `gt_valid` have one entry per future step.
    pub fn add(
        &mut self,
        pred: &[Pose],
        gt: &[Pose],
        gt_valid: &[Validity],
        last_obs: &Pose,
        last_obs_valid: &Validity,
    ) -> Result<(), MetricsError> {
        let f = Forecast::new(self.horizon, pred, gt, gt_valid, last_obs, last_obs_valid)?;
        self.samples += 1;
        for k in 0..f.horizon() {
            let step = f.step(k);
            for hand in Hand::BOTH {
                aligned_errors(hand, step, |_, e| {
                    self.mpjpe.push(e);
                    self.per_horizon[k].push(e);
                });
            }
            absolute_errors(step, |e| self.abs.push(e));
            velocity_errors(0..NUM_JOINTS, step, f.previous(k), |e| self.mpjve.push(e));
        }
        Ok(())
    }

    /// Merges another accumulator of the same horizon (e.g. from another thread).
    ///
    /// # Panics
    /// If the horizons differ (an internal invariant).
    pub fn merge(&mut self, other: &MetricsAccumulator) {
        assert_eq!(self.horizon, other.horizon, "merging accumulators of different horizons");
        self.samples += other.samples;
        self.mpjpe.merge(&other.mpjpe);
        self.mpjve.merge(&other.mpjve);
        self.abs.merge(&other.abs);
        for (a, b) in self.per_horizon.iter_mut().zip(&other.per_horizon) {
            a.merge(b);
        }
    }

    /// The pooled means.
    pub fn finish(&self) -> Scores {
        Scores {
            samples: self.samples,
            mpjpe_mm: self.mpjpe.get(),
            mpjve_mm: self.mpjve.get(),
            mpjpe_abs_mm: self.abs.get(),
            final_mm: self.per_horizon.last().and_then(Mean::get),
            per_horizon_mm: self.per_horizon.iter().map(Mean::get).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(f: impl Fn(usize) -> [f32; 3]) -> Pose {
        std::array::from_fn(f)
    }

    fn approx(a: Option<f64>, b: f64) -> bool {
        a.is_some_and(|a| (a - b).abs() < 1e-6)
    }

    #[test]
    fn constant_offset_is_invisible_to_root_aligned_error() {
        let gt = pose(|j| [j as f32, 2.0 * j as f32, 500.0]);
        let pred = pose(|j| [j as f32 + 30.0, 2.0 * j as f32 - 40.0, 500.0]);
        let mut acc = MetricsAccumulator::new(1);
        acc.add(&[pred], &[gt], &[[true; NUM_JOINTS]], &gt, &[true; NUM_JOINTS]).expect("horizon");
        let s = acc.finish();
        assert!(approx(s.mpjpe_mm, 0.0));
        assert!(approx(s.mpjpe_abs_mm, 50.0)); // 3-4-5 triangle
        // Displacement from the last observation (= gt) is 0 for gt and (30, -40, 0) for pred.
        assert!(approx(s.mpjve_mm, 50.0));
        assert_eq!(s.samples, 1);
    }

    #[test]
    fn one_joint_error_counts_over_all_valid_joints_including_the_wrist() {
        let gt = pose(|_| [0.0, 0.0, 0.0]);
        let mut pred = gt;
        pred[5] = [3.0, 4.0, 0.0]; // right index joint, 5 mm off
        let mut acc = MetricsAccumulator::new(2);
        let valid = [true; NUM_JOINTS];
        acc.add(&[pred, gt], &[gt, gt], &[valid, valid], &gt, &valid).expect("horizon");
        let s = acc.finish();
        // Step 1: 5 mm over 42 entries; step 2: 0 over 42.
        assert!(approx(s.per_horizon_mm[0], 5.0 / 42.0));
        assert!(approx(s.per_horizon_mm[1], 0.0));
        assert!(approx(s.final_mm, 0.0));
        assert!(approx(s.mpjpe_mm, 5.0 / 84.0));
        // Velocity: step 1 joint 5 moved 5 mm in pred, 0 in gt; step 2 it moved back.
        assert!(approx(s.mpjve_mm, 10.0 / 84.0));
    }

    #[test]
    fn invalid_wrist_skips_the_hand_and_invalid_joints_are_not_read() {
        let gt = pose(|_| [0.0, 0.0, 0.0]);
        let mut pred = pose(|_| [0.0, 0.0, 0.0]);
        // Left hand is wildly wrong but its GT wrist is invalid: skipped in root-aligned MPJPE.
        for j in Hand::Left.joints() {
            pred[j] = [1000.0, 0.0, 0.0];
        }
        // A right joint is wrong but invalid in GT.
        pred[0] = [f32::NAN, 0.0, 0.0];
        let mut valid = [true; NUM_JOINTS];
        valid[41] = false;
        valid[0] = false;
        let mut acc = MetricsAccumulator::new(1);
        acc.add(&[pred], &[gt], &[valid], &gt, &[true; NUM_JOINTS]).expect("horizon");
        let s = acc.finish();
        assert!(approx(s.mpjpe_mm, 0.0)); // 20 right joints, all exact
        // Absolute counts the 20 valid left joints at 1000 mm and 20 right joints at 0.
        assert!(approx(s.mpjpe_abs_mm, 20.0 * 1000.0 / 40.0));
    }

    #[test]
    fn invalid_last_observation_removes_first_step_velocity() {
        let gt = pose(|_| [0.0, 0.0, 0.0]);
        let pred = pose(|_| [1.0, 0.0, 0.0]);
        let last = pose(|_| [0.0, 0.0, 0.0]);
        let mut last_valid = [true; NUM_JOINTS];
        last_valid[3] = false;
        let mut acc = MetricsAccumulator::new(1);
        acc.add(&[pred], &[gt], &[[true; NUM_JOINTS]], &last, &last_valid).expect("horizon");
        let s = acc.finish();
        // 41 joints count at 1 mm each; joint 3 is skipped.
        assert!(approx(s.mpjve_mm, 1.0));
        let mut all_invalid = MetricsAccumulator::new(1);
        all_invalid.add(&[pred], &[gt], &[[false; NUM_JOINTS]], &last, &last_valid).expect("horizon");
        let s = all_invalid.finish();
        assert_eq!(s.mpjpe_mm, None);
        assert_eq!(s.mpjve_mm, None);
        assert_eq!(s.samples, 1);
    }

    #[test]
    fn pooled_mean_weights_entries_not_samples_and_merge_agrees() {
        let zero = pose(|_| [0.0, 0.0, 0.0]);
        let off = pose(|j| if j == 20 { [0.0; 3] } else { [0.0, 0.0, 6.0] });
        let all = [true; NUM_JOINTS];
        let mut only_wrist_right = [false; NUM_JOINTS];
        only_wrist_right[20] = true;
        only_wrist_right[0] = true;
        let mut a = MetricsAccumulator::new(1);
        a.add(&[off], &[zero], &[all], &zero, &all).expect("horizon");
        let mut b = MetricsAccumulator::new(1);
        b.add(&[off], &[zero], &[only_wrist_right], &zero, &all).expect("horizon"); // joints 0 (6) and 20 (0)
        let mut m = a.clone();
        m.merge(&b);
        // a: right hand 20×6 + wrist 0; left hand all offset by 6 incl. wrist → 0 root-aligned.
        let sa = a.finish();
        assert!(approx(sa.mpjpe_mm, 120.0 / 42.0));
        let sm = m.finish();
        assert!(approx(sm.mpjpe_mm, (120.0 + 6.0) / 44.0));
        assert_eq!(sm.samples, 2);
    }

    #[test]
    fn wrong_horizon_is_an_error() {
        let zero = pose(|_| [0.0; 3]);
        let mut acc = MetricsAccumulator::new(3);
        let e = acc.add(&[zero; 2], &[zero; 3], &[[true; NUM_JOINTS]; 3], &zero, &[true; NUM_JOINTS]);
        assert_eq!(e, Err(MetricsError::Horizon { field: "pred", got: 2, expected: 3 }));
    }
}
