//! Breakdowns of the forecasting metrics (docs/forecast-format.md, "Breakdowns"), beyond the
//! paper's figures; pooled means like the rest of [`crate::metrics`], a figure with nothing counted
//! is `None`.
//!
//! - **Wrist ADE / FDE**: `‖pred_k[w_h] − gt_k[w_h]‖`, not root-aligned, over every
//!   (sample, step, hand) with `gt_valid_k[w_h]`; FDE at k = T̄ only.
//! - **In view / out of view**: a (sample, hand) is in view when its wrist is valid in the last
//!   observation; the root-aligned MPJPE and the MPJVE (the definitions of [`crate::metrics`])
//!   restricted to that hand's joints, pooled per group.
//! - **Validity precision / recall / F1**: over every (sample, step, joint) of the samples that
//!   carry `pred_valid`; positive = GT valid, predicted positive = `pred_valid ≥ 0.5`; F1 also per
//!   horizon step. **Repeat last validity**, the trivial baseline of the validity head: the same
//!   figures over every sample with each joint predicted valid at every step iff it is valid in
//!   the last observation.
//! - **Ego visibility groups**: the root-aligned MPJPE entries (sample, step, joint) split by what
//!   the ego camera sees of the joint at t (`last_obs_ego_visible`, else `last_obs_valid`): the
//!   joint visible; the joint hidden but its hand seen (some of its joints visible); the hand out
//!   of the ego view (none of its joints visible).
//! - **By frames out of view** (needs the observed window, so only `eval` has it): the in-view /
//!   out-of-view split again within buckets of the number of observed frames in which the hand's
//!   wrist was invalid ([`OUT_OF_VIEW_BUCKETS`]).

use super::{Forecast, ForecastSample, Mean, MetricsError, aligned_errors, dist, p64, velocity_errors};
use crate::joints::{Hand, NUM_JOINTS, Pose, Validity};
use serde::{Deserialize, Serialize};

/// A predicted validity probability at or above this counts as predicted valid.
pub const VALIDITY_THRESHOLD: f32 = 0.5;

/// Root-aligned MPJPE and MPJVE of one group of (sample, hand) pairs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GroupScores {
    /// Root-aligned MPJPE over the group's hands, mm.
    pub mpjpe_mm: Option<f64>,
    /// MPJVE over the group's hands' joints, mm.
    pub mpjve_mm: Option<f64>,
    /// Number of (sample, hand) pairs in the group.
    pub hands: usize,
}

/// (sample, step, joint) entries counted by ground-truth validity (positive = valid) against the
/// predicted validity (positive = probability ≥ [`VALIDITY_THRESHOLD`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Confusion {
    /// Valid, predicted valid.
    pub true_pos: u64,
    /// Invalid, predicted valid.
    pub false_pos: u64,
    /// Valid, predicted invalid.
    pub false_neg: u64,
    /// Invalid, predicted invalid.
    pub true_neg: u64,
}

impl Confusion {
    /// Counts one entry.
    pub fn push(&mut self, gt: bool, predicted: bool) {
        match (gt, predicted) {
            (true, true) => self.true_pos += 1,
            (false, true) => self.false_pos += 1,
            (true, false) => self.false_neg += 1,
            (false, false) => self.true_neg += 1,
        }
    }

    fn merge(&mut self, o: &Confusion) {
        self.true_pos += o.true_pos;
        self.false_pos += o.false_pos;
        self.false_neg += o.false_neg;
        self.true_neg += o.true_neg;
    }

    /// TP / (TP + FP); `None` without a predicted positive.
    pub fn precision(&self) -> Option<f64> {
        let d = self.true_pos + self.false_pos;
        (d > 0).then(|| self.true_pos as f64 / d as f64)
    }

    /// TP / (TP + FN); `None` without a positive.
    pub fn recall(&self) -> Option<f64> {
        let d = self.true_pos + self.false_neg;
        (d > 0).then(|| self.true_pos as f64 / d as f64)
    }

    /// 2·TP / (2·TP + FP + FN) (= 2PR / (P + R), 0 when P = R = 0); `None` when the precision or
    /// the recall is.
    pub fn f1(&self) -> Option<f64> {
        self.precision()?;
        self.recall()?;
        let tp2 = 2 * self.true_pos;
        Some(tp2 as f64 / (tp2 + self.false_pos + self.false_neg) as f64)
    }

    /// The counts of several steps together.
    pub fn total(steps: &[Confusion]) -> Confusion {
        let mut c = Confusion::default();
        for s in steps {
            c.merge(s);
        }
        c
    }
}

/// Root-aligned MPJPE of one group of (sample, step, joint) entries.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointGroup {
    /// Root-aligned MPJPE over the group's entries, mm.
    pub mpjpe_mm: Option<f64>,
    /// Number of (sample, step, joint) entries counted.
    pub entries: u64,
}

/// The root-aligned MPJPE entries split by the ego visibility of the joint at frame t (see
/// [`ego_visibility_group`]); the three groups partition the entries of the overall MPJPE.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VisibilityGroups {
    /// The joint is visible in the ego view at t.
    pub visible: JointGroup,
    /// The joint is hidden at t, but its hand has a visible joint.
    pub hidden_hand_in_view: JointGroup,
    /// No joint of the hand is visible at t.
    pub hand_out_of_view: JointGroup,
}

/// The ego-visibility group of joint `j` given what the ego camera sees at t: 0 = visible,
/// 1 = hidden with its hand in view (some joint of the hand visible), 2 = hand out of view.
pub fn ego_visibility_group(j: usize, visible: &Validity) -> usize {
    if visible[j] {
        0
    } else if Hand::of_joint(j).joints().any(|i| visible[i]) {
        1
    } else {
        2
    }
}

/// The breakdowns of a set of forecasts, computed from the forecast file alone. The field order is
/// the order of the keys after the [`super::Scores`] ones in `score --json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Breakdown {
    /// Wrist ADE: unaligned wrist error over every (sample, step, hand) with a valid GT wrist, mm.
    pub wrist_ade_mm: Option<f64>,
    /// Wrist FDE: the same at the last step only, mm.
    pub wrist_fde_mm: Option<f64>,
    /// Hands whose wrist is valid in the last observation.
    pub in_view: GroupScores,
    /// Hands whose wrist is invalid in the last observation.
    pub out_of_view: GroupScores,
    /// Validity precision; `None` without `pred_valid` or without a predicted positive.
    pub validity_precision: Option<f64>,
    /// Validity recall; `None` without `pred_valid` or without a GT-valid entry.
    pub validity_recall: Option<f64>,
    /// Validity F1; `None` when the precision or the recall is.
    pub validity_f1: Option<f64>,
    /// Validity F1 per horizon step k = 1..T̄ (each `None` as [`Breakdown::validity_f1`]).
    pub validity_f1_per_step: Vec<Option<f64>>,
    /// Validity precision of repeating the last validity (every sample, `pred_valid` or not).
    pub repeat_last_validity_precision: Option<f64>,
    /// Validity recall of repeating the last validity.
    pub repeat_last_validity_recall: Option<f64>,
    /// Validity F1 of repeating the last validity.
    pub repeat_last_validity_f1: Option<f64>,
    /// Validity F1 of repeating the last validity per horizon step k = 1..T̄.
    pub repeat_last_validity_f1_per_step: Vec<Option<f64>>,
    /// Root-aligned MPJPE by the ego visibility of the joint at t.
    pub by_ego_visibility: VisibilityGroups,
}

/// Pooled MPJPE / MPJVE sums of a group of (sample, hand) pairs.
#[derive(Debug, Clone, Copy, Default)]
struct HandGroup {
    mpjpe: Mean,
    mpjve: Mean,
    hands: usize,
}

impl HandGroup {
    fn add(&mut self, hand: Hand, f: &Forecast<'_>) {
        self.hands += 1;
        for k in 0..f.horizon() {
            let step = f.step(k);
            aligned_errors(hand, step, |_, e| self.mpjpe.push(e));
            velocity_errors(hand.joints(), step, f.previous(k), |e| self.mpjve.push(e));
        }
    }

    fn merge(&mut self, o: &HandGroup) {
        self.mpjpe.merge(&o.mpjpe);
        self.mpjve.merge(&o.mpjve);
        self.hands += o.hands;
    }

    fn finish(&self) -> GroupScores {
        GroupScores { mpjpe_mm: self.mpjpe.get(), mpjve_mm: self.mpjve.get(), hands: self.hands }
    }
}

/// The in-view and out-of-view groups (by the hand's wrist in the last observation).
#[derive(Debug, Clone, Copy, Default)]
struct ViewSplit {
    in_view: HandGroup,
    out_of_view: HandGroup,
}

impl ViewSplit {
    fn add(&mut self, hand: Hand, f: &Forecast<'_>) {
        let group = if f.last_obs_valid[hand.wrist()] { &mut self.in_view } else { &mut self.out_of_view };
        group.add(hand, f);
    }

    fn merge(&mut self, o: &ViewSplit) {
        self.in_view.merge(&o.in_view);
        self.out_of_view.merge(&o.out_of_view);
    }
}

/// Accumulates the [`Breakdown`] over samples.
#[derive(Debug, Clone)]
pub struct BreakdownAccumulator {
    horizon: usize,
    wrist_ade: Mean,
    wrist_fde: Mean,
    view: ViewSplit,
    /// Per step; `None` until a sample with `pred_valid` is added.
    validity: Option<Vec<Confusion>>,
    /// Per step: the last observation's validity repeated, over every sample.
    repeat_last: Vec<Confusion>,
    /// Per [`ego_visibility_group`]: the root-aligned errors.
    visibility: [Mean; 3],
}

impl BreakdownAccumulator {
    /// An empty accumulator for forecasts of `horizon` steps.
    pub fn new(horizon: usize) -> Self {
        BreakdownAccumulator {
            horizon,
            wrist_ade: Mean::default(),
            wrist_fde: Mean::default(),
            view: ViewSplit::default(),
            validity: None,
            repeat_last: vec![Confusion::default(); horizon],
            visibility: [Mean::default(); 3],
        }
    }

    /// Adds one stored forecast sample; its ego visibility at t is `last_obs_ego_visible`, else
    /// `last_obs_valid`.
    pub fn add_sample(&mut self, s: &ForecastSample) -> Result<(), MetricsError> {
        let f = Forecast::new(self.horizon, &s.pred, &s.gt, &s.gt_valid, &s.last_obs, &s.last_obs_valid)?;
        let ego_visible = s.last_obs_ego_visible.as_ref().unwrap_or(&s.last_obs_valid);
        self.add_forecast(&f, s.pred_valid.as_deref(), ego_visible)
    }

    /// Adds one forecast: `pred`, `pred_valid` (when given), `gt`, `gt_valid` have one entry per
    /// future step; the ego camera sees at t what is valid at t (`last_obs_valid`).
    pub fn add(
        &mut self,
        pred: &[Pose],
        pred_valid: Option<&[[f32; NUM_JOINTS]]>,
        gt: &[Pose],
        gt_valid: &[Validity],
        last_obs: &Pose,
        last_obs_valid: &Validity,
    ) -> Result<(), MetricsError> {
        let f = Forecast::new(self.horizon, pred, gt, gt_valid, last_obs, last_obs_valid)?;
        self.add_forecast(&f, pred_valid, last_obs_valid)
    }

    /// Adds a checked forecast with its `pred_valid` and `ego_visible`, the joints the ego camera
    /// sees at t.
    fn add_forecast(
        &mut self,
        f: &Forecast<'_>,
        pred_valid: Option<&[[f32; NUM_JOINTS]]>,
        ego_visible: &Validity,
    ) -> Result<(), MetricsError> {
        if let Some(pv) = pred_valid
            && pv.len() != self.horizon
        {
            return Err(MetricsError::Horizon { field: "pred_valid", got: pv.len(), expected: self.horizon });
        }
        for k in 0..f.horizon() {
            let (p, g, v) = f.step(k);
            for hand in Hand::BOTH {
                let w = hand.wrist();
                if v[w] {
                    let e = dist(p64(&p[w]), p64(&g[w]));
                    self.wrist_ade.push(e);
                    if k + 1 == f.horizon() {
                        self.wrist_fde.push(e);
                    }
                }
            }
        }
        for hand in Hand::BOTH {
            self.view.add(hand, f);
        }
        let group: [usize; NUM_JOINTS] = std::array::from_fn(|j| ego_visibility_group(j, ego_visible));
        for k in 0..f.horizon() {
            for hand in Hand::BOTH {
                aligned_errors(hand, f.step(k), |j, e| self.visibility[group[j]].push(e));
            }
        }
        if let Some(pv) = pred_valid {
            let steps = self.validity.get_or_insert_with(|| vec![Confusion::default(); self.horizon]);
            for ((c, probs), valid) in steps.iter_mut().zip(pv).zip(f.gt_valid) {
                for (&p, &v) in probs.iter().zip(valid) {
                    c.push(v, p >= VALIDITY_THRESHOLD);
                }
            }
        }
        for (c, valid) in self.repeat_last.iter_mut().zip(f.gt_valid) {
            for (&last, &v) in f.last_obs_valid.iter().zip(valid) {
                c.push(v, last);
            }
        }
        Ok(())
    }

    /// Merges another accumulator of the same horizon.
    ///
    /// # Panics
    /// If the horizons differ (an internal invariant).
    pub fn merge(&mut self, other: &BreakdownAccumulator) {
        assert_eq!(self.horizon, other.horizon, "merging accumulators of different horizons");
        self.wrist_ade.merge(&other.wrist_ade);
        self.wrist_fde.merge(&other.wrist_fde);
        self.view.merge(&other.view);
        if let Some(o) = &other.validity {
            let steps = self.validity.get_or_insert_with(|| vec![Confusion::default(); self.horizon]);
            for (a, b) in steps.iter_mut().zip(o) {
                a.merge(b);
            }
        }
        for (a, b) in self.repeat_last.iter_mut().zip(&other.repeat_last) {
            a.merge(b);
        }
        for (a, b) in self.visibility.iter_mut().zip(&other.visibility) {
            a.merge(b);
        }
    }

    /// The validity confusion counts over every step; `None` when no sample carried `pred_valid`.
    pub fn validity(&self) -> Option<Confusion> {
        self.validity.as_deref().map(Confusion::total)
    }

    /// The confusion counts of repeating the last validity, over every step.
    pub fn repeat_last_validity(&self) -> Confusion {
        Confusion::total(&self.repeat_last)
    }

    /// The pooled figures.
    pub fn finish(&self) -> Breakdown {
        let c = self.validity();
        let c = c.as_ref();
        let r = self.repeat_last_validity();
        let f1_per_step = |steps: Option<&[Confusion]>| -> Vec<Option<f64>> {
            match steps {
                Some(steps) => steps.iter().map(Confusion::f1).collect(),
                None => vec![None; self.horizon],
            }
        };
        let joints = |m: &Mean| JointGroup { mpjpe_mm: m.get(), entries: m.count };
        Breakdown {
            wrist_ade_mm: self.wrist_ade.get(),
            wrist_fde_mm: self.wrist_fde.get(),
            in_view: self.view.in_view.finish(),
            out_of_view: self.view.out_of_view.finish(),
            validity_precision: c.and_then(Confusion::precision),
            validity_recall: c.and_then(Confusion::recall),
            validity_f1: c.and_then(Confusion::f1),
            validity_f1_per_step: f1_per_step(self.validity.as_deref()),
            repeat_last_validity_precision: r.precision(),
            repeat_last_validity_recall: r.recall(),
            repeat_last_validity_f1: r.f1(),
            repeat_last_validity_f1_per_step: f1_per_step(Some(&self.repeat_last)),
            by_ego_visibility: VisibilityGroups {
                visible: joints(&self.visibility[0]),
                hidden_hand_in_view: joints(&self.visibility[1]),
                hand_out_of_view: joints(&self.visibility[2]),
            },
        }
    }
}

/// The buckets of the number of observed frames (of the window's history, at most L = 10) in
/// which a hand's wrist was invalid: `0`, `1-2`, `3-5`, `6+`. The frame t itself counts, so a hand
/// out of view at t is never in bucket `0`.
pub const OUT_OF_VIEW_BUCKETS: [&str; 4] = ["0", "1-2", "3-5", "6+"];

/// The index in [`OUT_OF_VIEW_BUCKETS`] of a hand out of view in `frames` observed frames.
pub fn out_of_view_bucket(frames: usize) -> usize {
    match frames {
        0 => 0,
        1..=2 => 1,
        3..=5 => 2,
        _ => 3,
    }
}

/// For each hand (in [`Hand::BOTH`] order: right, left), the number of frames of `history_valid`
/// (the validity of the observed frames) in which its wrist is invalid.
pub fn frames_out_of_view(history_valid: &[Validity]) -> [usize; 2] {
    Hand::BOTH.map(|hand| history_valid.iter().filter(|v| !v[hand.wrist()]).count())
}

/// The in-view / out-of-view split of one [`OUT_OF_VIEW_BUCKETS`] bucket.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HistoryBucket {
    /// The bucket's label, from [`OUT_OF_VIEW_BUCKETS`] (the key of the bucket in `eval`'s JSON).
    #[serde(skip)]
    pub frames: &'static str,
    /// Hands of the bucket whose wrist is valid in the last observation.
    pub in_view: GroupScores,
    /// Hands of the bucket whose wrist is invalid in the last observation.
    pub out_of_view: GroupScores,
}

/// Accumulates the in-view / out-of-view split per [`OUT_OF_VIEW_BUCKETS`] bucket; each sample
/// comes with the validity of its observed frames.
#[derive(Debug, Clone)]
pub struct HistoryAccumulator {
    horizon: usize,
    buckets: [ViewSplit; OUT_OF_VIEW_BUCKETS.len()],
}

impl HistoryAccumulator {
    /// An empty accumulator for forecasts of `horizon` steps.
    pub fn new(horizon: usize) -> Self {
        HistoryAccumulator { horizon, buckets: [ViewSplit::default(); OUT_OF_VIEW_BUCKETS.len()] }
    }

    /// Adds one stored forecast sample with the validity of its observed frames.
    pub fn add_sample(&mut self, s: &ForecastSample, history_valid: &[Validity]) -> Result<(), MetricsError> {
        self.add(&s.pred, &s.gt, &s.gt_valid, &s.last_obs, &s.last_obs_valid, history_valid)
    }

    /// Adds one forecast (`pred`, `gt`, `gt_valid` per future step) with `history_valid`, the
    /// validity of each observed frame of its window (the last one is `last_obs_valid`'s frame).
    pub fn add(
        &mut self,
        pred: &[Pose],
        gt: &[Pose],
        gt_valid: &[Validity],
        last_obs: &Pose,
        last_obs_valid: &Validity,
        history_valid: &[Validity],
    ) -> Result<(), MetricsError> {
        let f = Forecast::new(self.horizon, pred, gt, gt_valid, last_obs, last_obs_valid)?;
        let unseen = frames_out_of_view(history_valid);
        for (hand, n) in Hand::BOTH.into_iter().zip(unseen) {
            self.buckets[out_of_view_bucket(n)].add(hand, &f);
        }
        Ok(())
    }

    /// Merges another accumulator of the same horizon.
    ///
    /// # Panics
    /// If the horizons differ (an internal invariant).
    pub fn merge(&mut self, other: &HistoryAccumulator) {
        assert_eq!(self.horizon, other.horizon, "merging accumulators of different horizons");
        for (a, b) in self.buckets.iter_mut().zip(&other.buckets) {
            a.merge(b);
        }
    }

    /// One entry per bucket, in [`OUT_OF_VIEW_BUCKETS`] order.
    pub fn finish(&self) -> Vec<HistoryBucket> {
        OUT_OF_VIEW_BUCKETS
            .iter()
            .zip(&self.buckets)
            .map(|(&frames, b)| HistoryBucket {
                frames,
                in_view: b.in_view.finish(),
                out_of_view: b.out_of_view.finish(),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests;
