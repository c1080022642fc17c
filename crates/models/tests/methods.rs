//! The parameterless baselines and random forecasting (`models::methods`).

use burn::tensor::{Device, Tensor, TensorData};
use models::methods::{ConstantPose, ConstantVelocity, RandomUniform, RandomUniformConfig};
use models::{Forecaster, Inputs, JOINTS, Method, MethodConfig, TrainStats};

fn inputs(pose: Vec<f32>, valid: Vec<f32>, l: usize) -> Inputs {
    let d = Device::flex();
    Inputs {
        text: Tensor::zeros([1, l, 4], &d),
        mae: Tensor::zeros([1, l, 1, 1], &d),
        dino: Tensor::zeros([1, l, 1, 1], &d),
        pose: Tensor::from_data(TensorData::new(pose, [1, l, JOINTS, 3]), &d),
        pose_valid: Tensor::from_data(TensorData::new(valid, [1, l, JOINTS]), &d),
        step_mask: Tensor::ones([1, l], &d),
        episodes: vec![],
        privileged: None,
    }
}

fn values(t: Tensor<5>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32")
}

#[test]
fn constant_pose_repeats_each_position() {
    let pose: Vec<f32> = (0..2 * JOINTS * 3).map(|i| i as f32).collect();
    let out = ConstantPose::new(3)
        .forward(&inputs(pose.clone(), vec![1.0; 2 * JOINTS], 2), false)
        .expect("forward");
    assert_eq!(out.pose.dims(), [1, 2, 3, JOINTS, 3]);
    let p = values(out.pose);
    for t in 0..2 {
        for k in 0..3 {
            let at = ((t * 3 + k) * JOINTS) * 3;
            assert_eq!(&p[at..at + JOINTS * 3], &pose[t * JOINTS * 3..(t + 1) * JOINTS * 3]);
        }
    }
}

#[test]
fn constant_velocity_extrapolates_and_falls_back() {
    // Two steps: joint j at x = j at t0 and x = j + 1 at t1; joint 5 invalid at t0.
    let mut pose = vec![0f32; 2 * JOINTS * 3];
    let mut valid = vec![1f32; 2 * JOINTS];
    for j in 0..JOINTS {
        pose[j * 3] = j as f32;
        pose[(JOINTS + j) * 3] = j as f32 + 1.0;
    }
    valid[5] = 0.0;
    let out = ConstantVelocity::new(3).forward(&inputs(pose, valid, 2), false).expect("forward");
    let p = values(out.pose);
    let at = |t: usize, k: usize, j: usize| p[((t * 3 + k) * JOINTS + j) * 3];
    // Position 1, step k (0-based): x = j + 1 + (k + 1).
    assert_eq!(at(1, 0, 0), 2.0);
    assert_eq!(at(1, 2, 7), 11.0);
    // Joint 5: invalid previous observation → constant pose.
    assert_eq!(at(1, 2, 5), 6.0);
    // Position 0 has no previous observation → constant pose.
    assert_eq!(at(0, 2, 7), 7.0);
}

fn random(seed: u64) -> RandomUniform {
    let cfg = RandomUniformConfig { seed, ..RandomUniformConfig::default() };
    let stats = TrainStats {
        joints_min_m: [-1.0, 0.0, 0.5],
        joints_max_m: [1.0, 0.1, 0.6],
        valid_joints: 2,
        exo_bank: None,
        validity_kept: vec![],
        exo_moments: None,
        validity_history: None,
    };
    cfg.init(&Device::flex()).expect("init").fit(&stats)
}

#[test]
fn random_stays_in_the_fitted_range_and_is_seeded() {
    let x = inputs(vec![0.0; JOINTS * 3], vec![1.0; JOINTS], 1);
    let a = values(random(3).forward(&x, false).expect("fwd").pose);
    assert!(
        a.chunks(3).all(|p| (-1.0..=1.0).contains(&p[0])
            && (0.0..=0.1).contains(&p[1])
            && (0.5..=0.6).contains(&p[2]))
    );
    assert_eq!(a, values(random(3).forward(&x, false).expect("fwd").pose));
    assert_ne!(a, values(random(4).forward(&x, false).expect("fwd").pose));
}

#[test]
fn train_stats_cover_valid_joints_only() {
    let mut p = [[0f32; 3]; JOINTS];
    let mut v = [false; JOINTS];
    p[0] = [1000.0, -2000.0, 500.0];
    p[1] = [-1000.0, 3000.0, 700.0];
    p[2] = [9000.0, 9000.0, 9000.0]; // invalid: ignored
    v[0] = true;
    v[1] = true;
    let s = TrainStats::from_poses([(&p, &v)]);
    assert_eq!(s.joints_min_m, [-1.0, -2.0, 0.5]);
    assert_eq!(s.joints_max_m, [1.0, 3.0, 0.7]);
    assert_eq!(s.valid_joints, 2);
    assert_eq!(TrainStats::from_poses([(&p, &[false; JOINTS])]).joints_max_m, [0.0; 3]);
}

#[test]
fn fitted_range_survives_a_checkpoint() {
    let dir = std::env::temp_dir().join(format!("methods-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("random.safetensors");
    let fitted = random(1);
    models::checkpoint::save(&fitted, &path).expect("save");
    let fresh = RandomUniformConfig { seed: 1, ..RandomUniformConfig::default() }
        .init(&Device::flex())
        .expect("init");
    let loaded = models::checkpoint::load(fresh, &path).expect("load");
    assert_eq!(loaded.bounds().expect("bounds"), fitted.bounds().expect("bounds"));
    // A parameterless method round-trips too (a file without tensors).
    let cp = dir.join("constant.safetensors");
    models::checkpoint::save(&ConstantPose::new(10), &cp).expect("save");
    assert_eq!(models::checkpoint::load(ConstantPose::new(10), &cp).expect("load").horizon, 10);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn baselines_use_the_last_valid_values_across_gaps() {
    // Three positions; joint 0 at x = 0 (t0), invalid (t1, stored as 0), x = 4 (t2); joint 1
    // valid only at t0 (x = 9); the right wrist valid throughout at x = 1.
    let l = 3;
    let mut pose = vec![0f32; l * JOINTS * 3];
    let mut valid = vec![0f32; l * JOINTS];
    for t in 0..l {
        valid[t * JOINTS + 20] = 1.0;
        pose[(t * JOINTS + 20) * 3] = 1.0;
    }
    valid[0] = 1.0;
    valid[2 * JOINTS] = 1.0;
    pose[2 * JOINTS * 3] = 4.0;
    valid[1] = 1.0;
    pose[3] = 9.0;
    let x = inputs(pose, valid, l);
    let cp = values(ConstantPose::new(2).forward(&x, false).expect("fwd").pose);
    let cv = values(ConstantVelocity::new(2).forward(&x, false).expect("fwd").pose);
    let at = |p: &[f32], t: usize, k: usize, j: usize| p[((t * 2 + k) * JOINTS + j) * 3];
    // Constant pose at t1 repeats joint 0's value of t0 (not the stored zero), joint 1's of t0.
    assert_eq!((at(&cp, 1, 0, 0), at(&cp, 2, 1, 1)), (0.0, 9.0));
    // Constant velocity at t2: (4 − 0) / 2 = 2 per frame, so t2+1 → 6, t2+2 → 8.
    assert_eq!((at(&cv, 2, 0, 0), at(&cv, 2, 1, 0)), (6.0, 8.0));
    // At t1 joint 0 has one valid value: constant; joint 1 has one: constant.
    assert_eq!((at(&cv, 1, 1, 0), at(&cv, 2, 1, 1)), (0.0, 9.0));
    // Joint 2, never seen, falls back to the right wrist.
    assert_eq!(at(&cp, 2, 0, 2), 1.0);
}

#[test]
fn exo_moments_are_per_value_with_a_floor_for_constant_values() {
    use models::ExoMoments;
    // Two episodes of [frames, 3] rows: value 0 takes 1, 2, 3, 4; value 1 is always 5; value 2 takes
    // -1, 1, -1, 1.
    let a = [1.0, 5.0, -1.0, 2.0, 5.0, 1.0];
    let b = [3.0, 5.0, -1.0, 4.0, 5.0, 1.0];
    let m = ExoMoments::of([a.as_slice(), b.as_slice()], 3).expect("moments");
    assert_eq!(m.frames, 4);
    assert_eq!(m.mean, vec![2.5, 5.0, 0.0]);
    assert!((m.std[0] - 1.25f32.sqrt()).abs() < 1e-6, "{:?}", m.std);
    assert!((m.std[2] - 1.0).abs() < 1e-6, "{:?}", m.std);
    // The constant value's deviation is 1 % of the root mean square deviation, not 0.
    let rms = ((1.25 + 0.0 + 1.0) / 3.0f32).sqrt();
    assert!((m.std[1] - 0.01 * rms).abs() < 1e-6, "{:?}", m.std);
    assert!(ExoMoments::of(std::iter::empty(), 3).is_none());
    assert!(ExoMoments::of([a.as_slice()], 0).is_none());
}
