//! The GR-1 student policy: shapes and loss terms, the action sent to a simulator, training on
//! the CALVIN fixture through the trainer's machinery (bit-exact resume, best checkpoint,
//! metrics), distillation from an Exo2EgoPose teacher run (and the refusal of one trained on other
//! encoders), and the trained policy served over the harness protocol.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use burn::tensor::{Device, Distribution, Tensor};
use robot::calvin::Split;
use robot::features::{EncodersConfig, FrameEncoder};
use robot::policy::{PolicyConfig, PolicyInputs, PolicyOutput, PolicyTargets, action_at};
use robot::protocol::{Header, ImageRef, read_frame, serve, write_frame};
use robot::train::{RobotTrainOptions, resolve_experiment, train};
use train::config::Layer;
use train::progress::ProgressMode;

/// The device's random generator is shared by every thread: the tests that seed it and draw from
/// it (model initialisation, dropout, random inputs) hold this lock so that a concurrent test does
/// not consume their draws.
static RNG_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn rng_lock() -> std::sync::MutexGuard<'static, ()> {
    RNG_LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/calvin")
}

fn rand<const D: usize>(shape: [usize; D], d: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Normal(0.0, 1.0), d)
}

fn inputs(cfg: &PolicyConfig, b: usize, d: &Device) -> PolicyInputs {
    let c = &cfg.backbone;
    let l = c.seq_len;
    let mut step = vec![1f32; b * l];
    step[b * l - 1] = 0.0; // the last timestep of the last window is padding
    PolicyInputs {
        text: rand([b, l, c.text_dim], d),
        static_tokens: rand([b, l, 1 + c.mae_patches, c.vision_dim], d),
        gripper_tokens: rand([b, l, 1 + c.mae_patches, c.vision_dim], d),
        arm_state: rand([b, l, 6], d),
        gripper_state: Tensor::zeros([b, l, 2], d),
        step_mask: Tensor::from_data(burn::tensor::TensorData::new(step, [b, l]), d),
    }
}

fn targets(cfg: &PolicyConfig, b: usize, teacher: bool, d: &Device) -> PolicyTargets {
    let c = &cfg.backbone;
    let (l, k, g) = (c.seq_len, cfg.chunk(), c.ego_grid);
    PolicyTargets {
        arm: rand([b, l, k, 6], d).clamp(-1.0, 1.0),
        gripper: rand([b, l, k], d).greater_elem(0.0).float(),
        action_mask: Tensor::ones([b, l, k], d),
        static_patches: rand([b, l, g * g, c.ego_patch_values()], d),
        teacher: teacher.then(|| rand([b, l, cfg.teacher_dim.max(1)], d)),
    }
}

#[test]
fn forward_shapes_and_loss_terms() {
    let _rng = rng_lock();
    let d = Device::flex();
    d.seed(0);
    let cfg = PolicyConfig::preset("tiny").expect("preset");
    let p = cfg.init(&d).expect("init");
    let x = inputs(&cfg, 2, &d);
    let out = p.forward(&x, true).expect("forward");
    let c = &cfg.backbone;
    assert_eq!(out.arm.dims(), [2, c.seq_len, 1, 6]);
    assert_eq!(out.gripper.dims(), [2, c.seq_len, 1]);
    assert_eq!(out.features.dims(), [2, c.seq_len, 1, c.hidden]);
    let frames = out.frames.as_ref().expect("frame prediction with aux");
    assert_eq!(frames.dims(), [2, c.seq_len - 3, c.ego_grid * c.ego_grid, c.ego_patch_values()]);
    // Without aux no frame is predicted, and the actions are the same (queries do not see one another).
    let plain = p.forward(&x, false).expect("forward");
    assert!(plain.frames.is_none());
    let diff = (plain.arm - out.arm.clone()).abs().max().into_scalar::<f32>();
    assert!(diff < 1e-5, "actions changed with the frame queries: {diff}");

    let rep = p.loss(&x, &targets(&cfg, 2, false, &d), &out).expect("loss");
    let v: BTreeMap<&str, f64> = rep.values().into_iter().collect();
    for k in ["loss", "loss_arm", "loss_gripper", "loss_frame"] {
        assert!(v[k].is_finite() && v[k] > 0.0, "{k} = {}", v[k]);
    }
    assert_eq!(v["loss_distill"], 0.0);
    assert!((0.0..=1.0).contains(&v["gripper_accuracy"]));
    let w = cfg.loss;
    let sum = w.arm * v["loss_arm"] + w.gripper * v["loss_gripper"] + w.frame * v["loss_frame"];
    assert!((v["loss"] - sum).abs() < 1e-5 * sum.max(1.0), "{} vs {sum}", v["loss"]);
    // Teacher features need a policy built for them, and such a policy needs them.
    assert!(p.loss(&x, &targets(&cfg, 2, true, &d), &out).is_err());
    let with = PolicyConfig { teacher_dim: 48, ..cfg.clone() };
    let pt = with.init(&d).expect("init");
    let out = pt.forward(&x, true).expect("forward");
    assert!(pt.loss(&x, &targets(&with, 2, false, &d), &out).is_err());
    let rep = pt.loss(&x, &targets(&with, 2, true, &d), &out).expect("loss");
    let dist = rep.distill.into_scalar::<f32>();
    assert!(dist > 0.0 && dist <= 4.0, "distill = {dist} (between unit vectors: in (0, 4])");
}

#[test]
fn config_checks_name_the_key() {
    let mut cfg = PolicyConfig::preset("tiny").expect("preset");
    cfg.backbone.dino_patches += 1;
    let e = cfg.validate().expect_err("dino_patches").to_string();
    assert!(e.contains("dino_patches"), "{e}");
    let mut cfg = PolicyConfig::preset("tiny").expect("preset");
    cfg.loss.frame = -1.0;
    assert!(cfg.validate().expect_err("weight").to_string().contains("loss.frame"));
}

#[test]
fn the_action_is_clamped_with_a_binary_gripper() {
    let d = Device::flex();
    let arm = Tensor::<1>::from_floats([0.5, -3.0, 2.0, 0.0, 0.1, -0.2, 9.0, 9.0, 9.0, 9.0, 9.0, 9.0], &d)
        .reshape([1, 2, 1, 6]);
    let out = PolicyOutput {
        arm,
        gripper: Tensor::<1>::from_floats([-0.3, 4.0], &d).reshape([1, 2, 1]),
        features: Tensor::zeros([1, 2, 1, 4], &d),
        frames: None,
    };
    assert_eq!(action_at(&out, 0).expect("action"), [0.5, -1.0, 1.0, 0.0, 0.1, -0.2, -1.0]);
    assert_eq!(action_at(&out, 1).expect("action"), [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]);
}

/// The fixture's windows are 4–8 frames: the policy's window is 8.
fn layers(extra: &[&str]) -> Vec<Layer> {
    let mut v: Vec<Layer> = [
        "model.policy.backbone.seq_len=8",
        "model.min_window=4",
        "data.batch_size=2",
        "train.epochs=2",
        "train.checkpoint_every_steps=0",
        "train.log_every=1",
    ]
    .iter()
    .map(|s| Layer::Set(s.to_string()))
    .collect();
    v.extend(extra.iter().map(|s| Layer::Set(s.to_string())));
    v
}

fn opts(run: &Path, extra: &[&str], stop: Option<usize>) -> RobotTrainOptions {
    RobotTrainOptions {
        run: run.to_path_buf(),
        config: Some(resolve_experiment("tiny", &fixture(), &layers(extra)).expect("config")),
        resume: false,
        progress: ProgressMode::Quiet,
        stop_after_steps: stop,
    }
}

fn bytes(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn trains_on_the_fixture_and_resumes_bit_exact() {
    let _rng = rng_lock();
    let tmp = tempdir();
    let (a, b) = (tmp.join("a"), tmp.join("b"));
    let oa = train(&opts(&a, &[], None)).expect("train");
    assert!(oa.finished);
    assert!(oa.global_step >= 2, "{} steps", oa.global_step);
    assert!(oa.best_val_loss.is_some_and(f64::is_finite));
    assert!(a.join("checkpoints/best/model.safetensors").is_file());
    let metrics = std::fs::read_to_string(a.join("metrics.jsonl")).expect("metrics");
    assert!(metrics.contains("\"loss_arm\"") && metrics.contains("\"action_loss\""), "{metrics}");
    // Stopped after one step, then resumed: the same weights.
    let ob = train(&opts(&b, &[], Some(1))).expect("train");
    assert!(!ob.finished && ob.global_step == 1);
    let resumed = RobotTrainOptions { config: None, resume: true, ..opts(&b, &[], None) };
    let ob = train(&resumed).expect("resume");
    assert!(ob.finished && ob.global_step == oa.global_step);
    let w = "checkpoints/last/model.safetensors";
    assert!(bytes(&a.join(w)) == bytes(&b.join(w)), "resumed weights differ");
    // The run refuses a second start in the same directory.
    assert!(train(&opts(&a, &[], None)).is_err());
}

/// An Exo2EgoPose run (untrained, tiny) whose feature cache was written by `encoders` (or, with
/// `other_mae`, by a randomly initialised MAE).
fn teacher_run(dir: &Path, encoders: &EncodersConfig, other_mae: bool) -> PathBuf {
    let run = dir.join("teacher");
    let cache = dir.join("teacher-features");
    let enc = FrameEncoder::load(encoders).expect("encoders");
    let mut spec =
        enc.set.cache_spec(encoders::DatasetId { name: "synthetic".into(), fingerprint: "0".into() });
    if other_mae {
        spec.mae.checkpoint = encoders::CheckpointId::Random { seed: 7 };
    }
    drop(encoders::CacheWriter::create_or_resume(&cache, spec).expect("cache"));
    let mut e = train::trainer::base_experiment::<models::Exo2EgoPoseConfig>("tiny").expect("experiment");
    e.data.features = cache.display().to_string();
    e.model.seq_len = 8;
    let rd = train::rundir::RunDir::create(&run).expect("run");
    rd.write_config(&toml::to_string(&e).expect("toml")).expect("config");
    let d = Device::flex();
    let model = train::checkpoint::number_param_ids(e.model.init(&d).expect("init"));
    let opt = train::trainer::optimizer(&e);
    let progress = train::checkpoint::TrainProgress::start(0);
    let text = rd.read_config().expect("config");
    train::checkpoint::save_checkpoint(
        &rd.last_checkpoint(),
        &model,
        &opt,
        &train::trainer::setup::MethodWeights,
        &progress,
        &text,
    )
    .expect("checkpoint");
    run
}

#[test]
fn distils_from_a_teacher_run_with_the_same_encoders() {
    let _rng = rng_lock();
    let tmp = tempdir();
    let teacher = teacher_run(&tmp, &EncodersConfig::tiny(), false);
    let t = format!("model.teacher={:?}", teacher.display().to_string());
    let o =
        train(&opts(&tmp.join("student"), &[&t, "train.max_steps=2"], None)).expect("train with a teacher");
    assert!(o.finished);
    let distill = o.last_val.iter().find(|(k, _)| *k == "loss_distill").map(|(_, v)| *v).expect("distill");
    assert!(distill > 0.0 && distill.is_finite(), "distill {distill}");
    let cfg = robot::train::read_run_config(&tmp.join("student")).expect("config");
    assert_eq!(cfg.model.policy.teacher_dim, 64);

    // A teacher whose features came from other encoder weights is refused, naming them.
    let other = tempdir();
    let bad = teacher_run(&other, &EncodersConfig::tiny(), true);
    let t = format!("model.teacher={:?}", bad.display().to_string());
    let e = match train(&opts(&other.join("student"), &[&t, "train.max_steps=1"], None)) {
        Ok(_) => panic!("a teacher of other encoders was accepted"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("teacher") && e.contains("MAE"), "{e}");
}

#[test]
fn a_trained_policy_is_served() {
    let _rng = rng_lock();
    let tmp = tempdir();
    let run = tmp.join("run");
    train(&opts(&run, &["train.max_steps=1"], None)).expect("train");
    let mut p = robot::serve::ServedPolicy::load(&run, train::trainer::Which::Best).expect("load");
    let split = Split::open(&fixture().join("training")).expect("split");
    let (start, _) = split.recordings[0];
    let frames: Vec<_> = (0..10).map(|k| split.read_frame(start + k).expect("frame")).collect();
    let (s, g) = (&frames[0].rgb_static, &frames[0].rgb_gripper);
    let cameras: BTreeMap<String, [usize; 2]> =
        [("rgb_static".to_string(), [s.height, s.width]), ("rgb_gripper".to_string(), [g.height, g.width])]
            .into();
    let mut input = Vec::new();
    let hello =
        Header::Hello { protocol: 1, suite: "calvin".into(), action_dim: 7, robot_obs_dim: 15, cameras };
    write_frame(&mut input, &hello, &[]).expect("write");
    let reset = Header::Reset { instruction: "open the drawer".into(), task: "open_drawer".into() };
    write_frame(&mut input, &reset, &[]).expect("write");
    // More steps than the window: the history slides.
    for (t, f) in frames.iter().enumerate() {
        let n = f.rgb_static.data.len();
        let images = vec![
            ImageRef { name: "rgb_static".into(), height: s.height, width: s.width, offset: 0 },
            ImageRef { name: "rgb_gripper".into(), height: g.height, width: g.width, offset: n },
        ];
        let mut payload = f.rgb_static.data.clone();
        payload.extend(&f.rgb_gripper.data);
        write_frame(&mut input, &Header::Step { t, robot_obs: f.robot_obs.clone(), images }, &payload)
            .expect("write");
    }
    write_frame(&mut input, &Header::Close, &[]).expect("write");
    let mut out = Vec::new();
    let served = serve(&mut Cursor::new(input), &mut out, &mut p).expect("serve");
    assert_eq!((served.resets, served.steps), (1, 10));
    let mut r = Cursor::new(out);
    let mut actions = Vec::new();
    while let Some((h, _)) = read_frame(&mut r).expect("frame") {
        if let Header::Action { action } = h {
            actions.push(action);
        }
    }
    assert_eq!(actions.len(), 10);
    for a in &actions {
        assert_eq!(a.len(), 7);
        assert!(a[..6].iter().all(|v| (-1.0..=1.0).contains(v)), "{a:?}");
        assert!(a[6] == 1.0 || a[6] == -1.0, "{a:?}");
    }
    // The actions follow the observations.
    assert!(actions.windows(2).any(|w| w[0] != w[1]), "every action is the same: {actions:?}");
}

fn tempdir() -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "robot-policy-{}-{}",
        std::process::id(),
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0)
    ));
    std::fs::create_dir_all(&d).expect("tempdir");
    d
}
