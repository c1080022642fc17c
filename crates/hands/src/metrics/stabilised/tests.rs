//! Camera-stabilised figures on a hand-made head motion, every expected figure computed by hand.

use super::*;
use crate::metrics::MetricsAccumulator;

const NONE: Validity = [false; NUM_JOINTS];
const ZERO: Pose = [[0.0; 3]; NUM_JOINTS];

fn close(a: Option<f64>, b: f64) {
    let a = a.expect("a figure");
    assert!((a - b).abs() < 1e-9, "{a} != {b}");
}

fn close3(a: [f64; 3], b: [f64; 3]) {
    assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-12), "{a:?} != {b:?}");
}

/// Rotation by 90° about z: (x, y, z) ↦ (−y, x, z).
const RZ90: [[f64; 3]; 3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
const I3: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

#[test]
fn a_point_of_camera_k_lands_where_the_world_point_is_in_camera_t() {
    // E_t = [Rz90 | (5, 0, 0)], E_{t+k} = [I | (0, 0, 7)]. The point (1, 0, 7) of camera t+k is
    // the world point (1, 0, 0), which camera t sees at Rz90·(1, 0, 0) + (5, 0, 0) = (5, 1, 0).
    let ego_t = Rigid { r: RZ90, t: [5.0, 0.0, 0.0] };
    let ego_k = Rigid { r: I3, t: [0.0, 0.0, 7.0] };
    close3(camera_t_from_camera_k(&ego_t, &ego_k).apply([1.0, 0.0, 7.0]), [5.0, 1.0, 0.0]);
    close3(ego_t.apply(ego_k.inverse().apply([1.0, 0.0, 7.0])), [5.0, 1.0, 0.0]);
    // The same camera at both frames: nothing moves.
    close3(camera_t_from_camera_k(&ego_t, &ego_t).apply([1.0, 2.0, 3.0]), [1.0, 2.0, 3.0]);
}

/// The head-motion forecast: horizon 2, only the right wrist (20) and joint 5 valid.
///
/// World → ego camera: E_t = identity, E_{t+1} = [Rz90 | (100, 0, 0)], E_{t+2} = [I | (0, 50, 0)].
/// The hand (both joints at one point) is at world (0, 0, 500) at t, (10, 0, 500) at t+1 and
/// t+2, so its GT per frame is (0, 0, 500) = s_0, Rz90·(10, 0, 500) + (100, 0, 0) = (100, 10, 500)
/// and (10, 50, 500). The forecast keeps the pose of t in each frame's camera, joint 5 off by
/// (3, 4, 0) at step 1.
fn head_motion() -> (Vec<Pose>, Vec<Pose>, Vec<Validity>, Pose, Validity, Vec<Rigid>) {
    let mut valid = NONE;
    valid[5] = true;
    valid[20] = true;
    let at = |p: [f32; 3]| {
        let mut pose = ZERO;
        pose[5] = p;
        pose[20] = p;
        pose
    };
    let s0 = at([0.0, 0.0, 500.0]);
    let gt = vec![at([100.0, 10.0, 500.0]), at([10.0, 50.0, 500.0])];
    let mut p1 = s0;
    p1[5] = [3.0, 4.0, 500.0];
    let pred = vec![p1, s0];
    let extrinsics =
        vec![Rigid::IDENTITY, Rigid { r: RZ90, t: [100.0, 0.0, 0.0] }, Rigid { r: I3, t: [0.0, 50.0, 0.0] }];
    (pred, gt, vec![valid; 2], s0, valid, extrinsics)
}

#[test]
fn stabilised_mpjve_removes_the_head_motion_and_mpjpe_is_unchanged() {
    let (pred, gt, gv, s0, v0, ext) = head_motion();
    let mut per_frame = MetricsAccumulator::new(2);
    per_frame.add(&pred, &gt, &gv, &s0, &v0).expect("horizon");
    let mut stab = StabilisedAccumulator::new(2);
    stab.add(&pred, &gt, &gv, &s0, &v0, &ext).expect("horizon");
    let (f, s) = (per_frame.finish(), stab.finish());

    // Per frame, MPJVE: the wrist at step 1 moved 0 (pred) vs (100, 10, 0) (GT) → √10100, at
    // step 2 0 vs (−90, 40, 0) → √9700; joint 5 moved (3, 4, 0) vs (100, 10, 0) → √9445, then
    // (−3, −4, 0) vs (−90, 40, 0) → √9505.
    let sq = f64::sqrt;
    close(f.mpjve_mm, (sq(10100.0) + sq(9700.0) + sq(9445.0) + sq(9505.0)) / 4.0);
    // In camera t the GT is (10, 0, 500) at both steps; the forecast is
    // Rz90ᵀ·((0, 0, 500) − (100, 0, 0)) = (0, 100, 500) at step 1 ((4, 97, 500) for joint 5) and
    // (0, −50, 500) at step 2. Step 1 displacements start from s_0 in both, so they keep their
    // error (√10100, √9445); at step 2 the GT does not move and the forecast moves (0, −150, 0)
    // (wrist) and (−4, −147, 0) (joint 5): 150 and √21625.
    close(s.stabilised_mpjve_mm, (sq(10100.0) + 150.0 + sq(9445.0) + sq(21625.0)) / 4.0);
    assert!((s.stabilised_mpjve_mm.expect("mpjve") - f.mpjve_mm.expect("mpjve")).abs() > 10.0);

    // Root-aligned: joint 5 at 5 mm at step 1, the rest 0, four entries — per frame and
    // stabilised alike (one rigid transform per step keeps distances).
    close(f.mpjpe_mm, 5.0 / 4.0);
    close(s.stabilised_mpjpe_mm, 5.0 / 4.0);
    // Absolute: step 1 √10100 (wrist) and √9445 (joint 5), step 2 √2600 twice.
    let abs = (sq(10100.0) + sq(9445.0) + 2.0 * sq(2600.0)) / 4.0;
    close(f.mpjpe_abs_mm, abs);
    close(s.stabilised_mpjpe_abs_mm, abs);
}

#[test]
fn figures_need_the_extrinsics_of_every_sample() {
    let (pred, gt, gv, s0, v0, ext) = head_motion();
    let sample = |ego_extrinsics: Option<Vec<Rigid>>| ForecastSample {
        episode: "ep".into(),
        t: 4,
        pred: pred.clone(),
        pred_valid: None,
        gt: gt.clone(),
        gt_valid: gv.clone(),
        last_obs: s0,
        last_obs_valid: v0,
        ego_extrinsics,
        last_obs_ego_visible: None,
    };
    let mut with = StabilisedAccumulator::new(2);
    with.add_sample(&sample(Some(ext.clone()))).expect("horizon");
    close(with.finish().stabilised_mpjpe_mm, 5.0 / 4.0);
    // One sample without them: every figure is missing, not a partial mean.
    let mut without = StabilisedAccumulator::new(2);
    without.add_sample(&sample(None)).expect("horizon");
    let none = StabilisedScores {
        stabilised_mpjpe_mm: None,
        stabilised_mpjpe_abs_mm: None,
        stabilised_mpjve_mm: None,
    };
    assert_eq!(without.finish(), none);
    let mut both = with.clone();
    both.merge(&without);
    assert_eq!(both.finish(), none);
    // Merging agrees with adding to one accumulator.
    let mut two = StabilisedAccumulator::new(2);
    two.add_sample(&sample(Some(ext.clone()))).expect("horizon");
    two.merge(&with);
    assert_eq!(two.finish(), with.finish());
    // One transform per step and one for frame t.
    let e = StabilisedAccumulator::new(2).add_sample(&sample(Some(ext[..2].to_vec())));
    assert_eq!(e, Err(MetricsError::Extrinsics { got: 2, expected: 3 }));
    assert_eq!(e.expect_err("length").field(), "ego_extrinsics");
}
