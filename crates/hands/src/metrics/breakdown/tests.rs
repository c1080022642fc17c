//! Breakdowns on hand-made forecasts, every expected figure computed by hand.

use super::*;
use crate::metrics::MetricsAccumulator;

const ALL: Validity = [true; NUM_JOINTS];
const ZERO: Pose = [[0.0; 3]; NUM_JOINTS];

fn close(a: Option<f64>, b: f64) {
    let a = a.expect("a figure");
    assert!((a - b).abs() < 1e-9, "{a} != {b}");
}

fn shifted(by: [f32; 3], joints: std::ops::Range<usize>) -> Pose {
    let mut p = ZERO;
    for j in joints {
        p[j] = by;
    }
    p
}

#[test]
fn wrist_ade_and_fde_are_unaligned_and_skip_invalid_gt_wrists() {
    // Step 1: the right hand shifted rigidly by (3, 4, 0), the left by (0, 0, 12).
    // Step 2: the right hand shifted by (6, 8, 0); the left far off but its GT wrist invalid.
    let mut p1 = shifted([3.0, 4.0, 0.0], Hand::Right.joints());
    p1[21..].fill([0.0, 0.0, 12.0]);
    let mut p2 = shifted([6.0, 8.0, 0.0], Hand::Right.joints());
    p2[21..].fill([500.0, 0.0, 0.0]);
    let mut v2 = ALL;
    v2[41] = false;
    let mut acc = BreakdownAccumulator::new(2);
    acc.add(&[p1, p2], None, &[ZERO, ZERO], &[ALL, v2], &ZERO, &ALL).expect("horizon");
    let b = acc.finish();
    // (sample, step, hand) with a valid GT wrist: 5, 12 at step 1; 10 at step 2.
    close(b.wrist_ade_mm, (5.0 + 12.0 + 10.0) / 3.0);
    close(b.wrist_fde_mm, 10.0);
    // The shifts are rigid per hand: nothing left after root alignment.
    close(b.in_view.mpjpe_mm, 0.0);

    // No valid GT wrist at the last step: FDE has nothing counted.
    let mut none = ALL;
    none[20] = false;
    none[41] = false;
    let mut acc = BreakdownAccumulator::new(2);
    acc.add(&[p1, p2], None, &[ZERO, ZERO], &[ALL, none], &ZERO, &ALL).expect("horizon");
    let b = acc.finish();
    close(b.wrist_ade_mm, (5.0 + 12.0) / 2.0);
    assert_eq!(b.wrist_fde_mm, None);
}

#[test]
fn one_hand_in_view_one_out_of_view() {
    // Horizon 1, GT and last observation at the origin. Right hand in view (wrist 20 valid in
    // the last observation), joint 5 off by (3, 4, 0). Left hand out of view (wrist 41 invalid
    // in the last observation, its other joints valid), joint 30 off by (0, 0, 2).
    let mut pred = ZERO;
    pred[5] = [3.0, 4.0, 0.0];
    pred[30] = [0.0, 0.0, 2.0];
    let mut last_valid = ALL;
    last_valid[41] = false;
    let mut acc = BreakdownAccumulator::new(1);
    acc.add(&[pred], None, &[ZERO], &[ALL], &ZERO, &last_valid).expect("horizon");
    let b = acc.finish();
    assert_eq!((b.in_view.hands, b.out_of_view.hands), (1, 1));
    // Root-aligned: 21 entries per hand (wrist included).
    close(b.in_view.mpjpe_mm, 5.0 / 21.0);
    close(b.out_of_view.mpjpe_mm, 2.0 / 21.0);
    // Velocity: right joints all valid in the last observation (21 entries); left joints valid
    // at k = 1 and in the last observation: 20 (not the wrist).
    close(b.in_view.mpjve_mm, 5.0 / 21.0);
    close(b.out_of_view.mpjve_mm, 2.0 / 20.0);
    // The two groups pool to the overall figures.
    let mut all = MetricsAccumulator::new(1);
    all.add(&[pred], &[ZERO], &[ALL], &ZERO, &last_valid).expect("horizon");
    let s = all.finish();
    close(s.mpjpe_mm, 7.0 / 42.0);
    close(s.mpjve_mm, 7.0 / 41.0);

    // A second sample with both hands in view and exact: three hands in view, one out.
    acc.add(&[ZERO], None, &[ZERO], &[ALL], &ZERO, &ALL).expect("horizon");
    let b = acc.finish();
    assert_eq!((b.in_view.hands, b.out_of_view.hands), (3, 1));
    close(b.in_view.mpjpe_mm, 5.0 / 63.0);
    close(b.out_of_view.mpjpe_mm, 2.0 / 21.0);
}

#[test]
fn a_group_without_hands_is_null_not_zero() {
    let mut acc = BreakdownAccumulator::new(1);
    acc.add(&[ZERO], None, &[ZERO], &[ALL], &ZERO, &ALL).expect("horizon");
    let b = acc.finish();
    assert_eq!(b.out_of_view, GroupScores { mpjpe_mm: None, mpjve_mm: None, hands: 0 });
    close(b.in_view.mpjpe_mm, 0.0);
}

#[test]
fn validity_precision_recall_f1_from_a_known_confusion_matrix() {
    // GT: joints 0..30 valid (30 positives), 30..42 invalid (12 negatives).
    // Predicted: 0..20 at 0.9 (TP 20), 20..30 at 0.2 (FN 10), 30..34 at exactly 0.5 (FP 4, the
    // threshold counts as valid), 34..42 at 0.49 (TN 8).
    let mut gt_valid = ALL;
    gt_valid[30..].fill(false);
    let mut probs = [0.0f32; NUM_JOINTS];
    probs[..20].fill(0.9);
    probs[20..30].fill(0.2);
    probs[30..34].fill(0.5);
    probs[34..].fill(0.49);
    let mut acc = BreakdownAccumulator::new(1);
    acc.add(&[ZERO], Some(&[probs]), &[ZERO], &[gt_valid], &ZERO, &ALL).expect("horizon");
    assert_eq!(acc.validity(), Some(Confusion { true_pos: 20, false_pos: 4, false_neg: 10, true_neg: 8 }));
    let b = acc.finish();
    close(b.validity_precision, 20.0 / 24.0);
    close(b.validity_recall, 20.0 / 30.0);
    // 2PR / (P + R) = 2·(5/6)·(2/3) / (5/6 + 2/3) = 20/27.
    close(b.validity_f1, 20.0 / 27.0);

    // A sample without pred_valid adds nothing to the counts.
    acc.add(&[ZERO], None, &[ZERO], &[ALL], &ZERO, &ALL).expect("horizon");
    assert_eq!(acc.finish().validity_precision, b.validity_precision);
    assert_eq!(acc.finish().validity_recall, b.validity_recall);
}

#[test]
fn validity_is_null_without_pred_valid_or_when_undefined() {
    let mut acc = BreakdownAccumulator::new(1);
    acc.add(&[ZERO], None, &[ZERO], &[ALL], &ZERO, &ALL).expect("horizon");
    let b = acc.finish();
    assert_eq!(acc.validity(), None);
    assert_eq!((b.validity_precision, b.validity_recall, b.validity_f1), (None, None, None));

    // No predicted positive: precision undefined, recall 0, F1 undefined.
    let mut acc = BreakdownAccumulator::new(1);
    acc.add(&[ZERO], Some(&[[0.1; NUM_JOINTS]]), &[ZERO], &[ALL], &ZERO, &ALL).expect("horizon");
    let b = acc.finish();
    assert_eq!(b.validity_precision, None);
    close(b.validity_recall, 0.0);
    assert_eq!(b.validity_f1, None);

    // No GT positive: precision 0, recall undefined.
    let mut acc = BreakdownAccumulator::new(1);
    let none = [false; NUM_JOINTS];
    acc.add(&[ZERO], Some(&[[0.9; NUM_JOINTS]]), &[ZERO], &[none], &ZERO, &ALL).expect("horizon");
    let b = acc.finish();
    close(b.validity_precision, 0.0);
    assert_eq!((b.validity_recall, b.validity_f1), (None, None));

    // Predicted positives and GT positives but no overlap: P = R = 0, F1 = 0.
    let c = Confusion { true_pos: 0, false_pos: 3, false_neg: 2, true_neg: 0 };
    assert_eq!((c.precision(), c.recall(), c.f1()), (Some(0.0), Some(0.0), Some(0.0)));
}

#[test]
fn pred_valid_of_the_wrong_horizon_is_an_error() {
    let mut acc = BreakdownAccumulator::new(2);
    let e = acc.add(&[ZERO; 2], Some(&[[0.5; NUM_JOINTS]]), &[ZERO; 2], &[ALL; 2], &ZERO, &ALL);
    assert_eq!(e, Err(MetricsError::Horizon { field: "pred_valid", got: 1, expected: 2 }));
}

#[test]
fn merge_equals_adding_to_one_accumulator() {
    let mut pred = ZERO;
    pred[20] = [3.0, 4.0, 0.0];
    let mut last_valid = ALL;
    last_valid[20] = false;
    let mut one = BreakdownAccumulator::new(1);
    let mut a = BreakdownAccumulator::new(1);
    let mut b = BreakdownAccumulator::new(1);
    one.add(&[pred], Some(&[[0.7; NUM_JOINTS]]), &[ZERO], &[ALL], &ZERO, &last_valid).expect("h");
    one.add(&[ZERO], None, &[ZERO], &[ALL], &ZERO, &ALL).expect("h");
    a.add(&[pred], Some(&[[0.7; NUM_JOINTS]]), &[ZERO], &[ALL], &ZERO, &last_valid).expect("h");
    b.add(&[ZERO], None, &[ZERO], &[ALL], &ZERO, &ALL).expect("h");
    b.merge(&a);
    assert_eq!(b.finish(), one.finish());
    // Right wrist 5 mm off: wrist errors 5 and 0, 0, 0 over four (sample, hand) at k = 1.
    close(one.finish().wrist_ade_mm, 5.0 / 4.0);
}

#[test]
fn out_of_view_buckets_and_counts() {
    let labels: Vec<&str> =
        [0, 1, 2, 3, 5, 6, 10].map(|n| OUT_OF_VIEW_BUCKETS[out_of_view_bucket(n)]).to_vec();
    assert_eq!(labels, ["0", "1-2", "1-2", "3-5", "3-5", "6+", "6+"]);
    // Four observed frames: the right wrist invalid in frames 1 and 2, the left in all four, one
    // left finger joint invalid everywhere (not a wrist: not counted).
    let mut history = [ALL; 4];
    for v in &mut history[1..3] {
        v[20] = false;
    }
    for v in &mut history {
        v[41] = false;
        v[30] = false;
    }
    assert_eq!(frames_out_of_view(&history), [2, 4]);
    assert_eq!(frames_out_of_view(&[]), [0, 0]);
}

#[test]
fn history_split_puts_each_hand_in_its_bucket_and_view() {
    // Sample 1: right hand never out of view (bucket 0, in view), joint 5 off by (3, 4, 0); left
    // hand out of view in all 4 observed frames (bucket 3-5, out of view), joint 30 off by
    // (0, 0, 2).
    let mut pred = ZERO;
    pred[5] = [3.0, 4.0, 0.0];
    pred[30] = [0.0, 0.0, 2.0];
    let mut left_out = ALL;
    left_out[41] = false;
    let history1 = [left_out; 4];
    // Sample 2: both hands exact; the right hand out of view in one earlier frame but back in
    // view at the last one (bucket 1-2, in view); the left always in view (bucket 0).
    let mut right_out = ALL;
    right_out[20] = false;
    let history2 = [ALL, right_out, ALL];
    let mut acc = HistoryAccumulator::new(1);
    acc.add(&[pred], &[ZERO], &[ALL], &ZERO, &left_out, &history1).expect("horizon");
    acc.add(&[ZERO], &[ZERO], &[ALL], &ZERO, &ALL, &history2).expect("horizon");
    let b = acc.finish();
    let labels: Vec<&str> = b.iter().map(|x| x.frames).collect();
    assert_eq!(labels, OUT_OF_VIEW_BUCKETS);
    let hands: Vec<(usize, usize)> = b.iter().map(|x| (x.in_view.hands, x.out_of_view.hands)).collect();
    assert_eq!(hands, [(2, 0), (1, 0), (0, 1), (0, 0)]);
    // Bucket 0 in view: sample 1's right hand (5 mm on one of 21) and sample 2's left (exact).
    close(b[0].in_view.mpjpe_mm, 5.0 / 42.0);
    close(b[0].in_view.mpjve_mm, 5.0 / 42.0);
    close(b[1].in_view.mpjpe_mm, 0.0);
    // Bucket 3-5 out of view: sample 1's left hand; MPJVE without the wrist (invalid at s_0).
    close(b[2].out_of_view.mpjpe_mm, 2.0 / 21.0);
    close(b[2].out_of_view.mpjve_mm, 2.0 / 20.0);
    assert_eq!(b[0].out_of_view, GroupScores { mpjpe_mm: None, mpjve_mm: None, hands: 0 });
    assert_eq!(b[3].in_view.mpjpe_mm, None);

    // Over the buckets, the groups add up to the file-only split.
    let mut whole = BreakdownAccumulator::new(1);
    whole.add(&[pred], None, &[ZERO], &[ALL], &ZERO, &left_out).expect("horizon");
    whole.add(&[ZERO], None, &[ZERO], &[ALL], &ZERO, &ALL).expect("horizon");
    let w = whole.finish();
    assert_eq!(b.iter().map(|x| x.in_view.hands).sum::<usize>(), w.in_view.hands);
    assert_eq!(b.iter().map(|x| x.out_of_view.hands).sum::<usize>(), w.out_of_view.hands);
    close(w.in_view.mpjpe_mm, 5.0 / 63.0);
}

fn sample(pred: Pose, last_obs_valid: Validity, ego_visible: Option<Validity>) -> ForecastSample {
    ForecastSample {
        episode: "ep".into(),
        t: 0,
        pred: vec![pred],
        pred_valid: None,
        gt: vec![ZERO],
        gt_valid: vec![ALL],
        last_obs: ZERO,
        last_obs_valid,
        ego_extrinsics: None,
        last_obs_ego_visible: ego_visible,
    }
}

#[test]
fn ego_visibility_groups_split_the_root_aligned_entries_three_ways() {
    // Horizon 1, every joint valid (a multi-view rule), GT at the origin. The ego camera sees
    // right joints 0..10 at t; right joints 10..=20 (the wrist too) are hidden, but their hand is
    // in view; no left joint is seen: the left hand is out of view. One error per group: joint 3
    // (visible) 5 mm, joint 12 (hidden) 2 mm, joint 30 (hand out of view) 10 mm.
    let mut pred = ZERO;
    pred[3] = [3.0, 4.0, 0.0];
    pred[12] = [0.0, 0.0, 2.0];
    pred[30] = [0.0, 6.0, 8.0];
    let mut seen = [false; NUM_JOINTS];
    seen[..10].fill(true);
    assert_eq!([3, 12, 20, 30, 41].map(|j| ego_visibility_group(j, &seen)), [0, 1, 1, 2, 2]);
    let mut acc = BreakdownAccumulator::new(1);
    acc.add_sample(&sample(pred, ALL, Some(seen))).expect("horizon");
    let g = acc.finish().by_ego_visibility;
    assert_eq!((g.visible.entries, g.hidden_hand_in_view.entries, g.hand_out_of_view.entries), (10, 11, 21));
    close(g.visible.mpjpe_mm, 5.0 / 10.0);
    close(g.hidden_hand_in_view.mpjpe_mm, 2.0 / 11.0);
    close(g.hand_out_of_view.mpjpe_mm, 10.0 / 21.0);
    // The groups pool back to the overall MPJPE: 17 mm over 42 entries.
    let mut all = MetricsAccumulator::new(1);
    all.add(&[pred], &[ZERO], &[ALL], &ZERO, &ALL).expect("horizon");
    close(all.finish().mpjpe_mm, 17.0 / 42.0);

    // Without a mask the ego camera sees what is valid at t: every joint here, one group.
    let mut acc = BreakdownAccumulator::new(1);
    acc.add_sample(&sample(pred, ALL, None)).expect("horizon");
    let g = acc.finish().by_ego_visibility;
    assert_eq!(g.visible, JointGroup { mpjpe_mm: Some(17.0 / 42.0), entries: 42 });
    assert_eq!(g.hand_out_of_view, JointGroup { mpjpe_mm: None, entries: 0 });
    // Under the ego rule (mask = validity), an invalid left hand at t is out of view; GT-invalid
    // entries and hands with an invalid GT wrist are not scored in any group.
    let mut left_out = ALL;
    left_out[21..].fill(false);
    let mut acc = BreakdownAccumulator::new(1);
    let mut gv = ALL;
    gv[3] = false;
    acc.add(&[pred], None, &[ZERO], &[gv], &ZERO, &left_out).expect("horizon");
    let g = acc.finish().by_ego_visibility;
    assert_eq!((g.visible.entries, g.hidden_hand_in_view.entries, g.hand_out_of_view.entries), (20, 0, 21));
    close(g.visible.mpjpe_mm, 2.0 / 20.0);
}

#[test]
fn validity_f1_per_step_against_repeating_the_last_validity() {
    // Horizon 2. Valid at t: joints 0..30. GT valid at step 1: 0..30; at step 2: 0..20 and 30..34.
    // Repeating the last validity predicts 0..30 at both steps: step 1 TP 30, TN 12 (F1 1); step 2
    // TP 20, FP 10 (20..30), FN 4 (30..34), TN 8 (F1 40/54). Together TP 50, FP 10, FN 4.
    // The forecast predicts every joint valid at step 1 (TP 30, FP 12: F1 60/72) and exactly the
    // GT at step 2 (F1 1). Together TP 54, FP 12, FN 0.
    let mut last_valid = ALL;
    last_valid[30..].fill(false);
    let mut v2 = [false; NUM_JOINTS];
    v2[..20].fill(true);
    v2[30..34].fill(true);
    let probs2: [f32; NUM_JOINTS] = std::array::from_fn(|j| if v2[j] { 0.9 } else { 0.1 });
    let mut acc = BreakdownAccumulator::new(2);
    let pv = [[0.9; NUM_JOINTS], probs2];
    acc.add(&[ZERO; 2], Some(&pv), &[ZERO; 2], &[last_valid, v2], &ZERO, &last_valid).expect("horizon");
    assert_eq!(
        acc.repeat_last_validity(),
        Confusion { true_pos: 50, false_pos: 10, false_neg: 4, true_neg: 20 }
    );
    let b = acc.finish();
    assert_eq!(b.repeat_last_validity_f1_per_step.len(), 2);
    close(b.repeat_last_validity_f1_per_step[0], 1.0);
    close(b.repeat_last_validity_f1_per_step[1], 40.0 / 54.0);
    close(b.repeat_last_validity_precision, 50.0 / 60.0);
    close(b.repeat_last_validity_recall, 50.0 / 54.0);
    close(b.repeat_last_validity_f1, 100.0 / 114.0);
    close(b.validity_f1_per_step[0], 60.0 / 72.0);
    close(b.validity_f1_per_step[1], 1.0);
    close(b.validity_precision, 54.0 / 66.0);
    close(b.validity_recall, 1.0);
    close(b.validity_f1, 108.0 / 120.0);

    // Without pred_valid the baseline is still there; the forecast's figures are null per step.
    let mut acc = BreakdownAccumulator::new(2);
    acc.add(&[ZERO; 2], None, &[ZERO; 2], &[last_valid, v2], &ZERO, &last_valid).expect("horizon");
    let c = acc.finish();
    assert_eq!(c.validity_f1_per_step, vec![None, None]);
    assert_eq!(c.repeat_last_validity_f1, b.repeat_last_validity_f1);
    assert_eq!(c.repeat_last_validity_f1_per_step, b.repeat_last_validity_f1_per_step);
}
