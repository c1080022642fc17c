//! The comparison methods of Table 1 on the shared backbone: each one's own mechanism (tiny
//! preset, CPU).

#![allow(clippy::unwrap_used)]

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Distribution, Tensor, TensorData};
use models::methods::shared::{categorical_kl, gaussian_kl, straight_through_sample};
use models::methods::usst::{depth_weights, uncertainty_loss};
use models::methods::{
    ArVrmConfig, ExoBank, GcbcConfig, Gr1Config, HulcConfig, McilConfig, UsstConfig, episode_key,
};
use models::{Batch, Forecaster, Inputs, JOINTS, Method, MethodConfig, TrainStats};

fn device(seed: u64) -> Device {
    let d = Device::flex();
    d.seed(seed);
    d
}

fn scalar(t: Tensor<1>) -> f64 {
    t.into_scalar::<f32>() as f64
}

fn max_diff<const D: usize>(a: &Tensor<D>, b: &Tensor<D>) -> f32 {
    (a.clone() - b.clone()).abs().max().into_scalar::<f32>()
}

#[test]
fn gaussian_kl_is_zero_for_equal_distributions_and_matches_the_closed_form() {
    let d = device(1);
    let mu = Tensor::<2>::random([3, 5], Distribution::Normal(0.0, 1.0), &d);
    let sd = Tensor::<2>::random([3, 5], Distribution::Uniform(0.5, 2.0), &d);
    let same = gaussian_kl(mu.clone(), sd.clone(), mu.clone(), sd.clone());
    assert!(same.abs().max().into_scalar::<f32>() < 1e-6);
    // KL(N(0, 1) ‖ N(1, 2²)) = ln 2 + (1 + 1) / 8 − 1/2 per dimension.
    let one = |v: f32| Tensor::<2>::full([1, 2], v, &d);
    let kl = gaussian_kl(one(0.0), one(1.0), one(1.0), one(2.0)).reshape([1]);
    let expected = 2.0 * (2f64.ln() + 2.0 / 8.0 - 0.5);
    assert!((scalar(kl) - expected).abs() < 1e-5);
}

#[test]
fn categorical_kl_is_zero_for_equal_logits_and_matches_the_closed_form() {
    let d = device(2);
    let logits = Tensor::<3>::random([4, 3, 6], Distribution::Normal(0.0, 2.0), &d);
    assert!(categorical_kl(logits.clone(), logits.clone()).abs().max().into_scalar::<f32>() < 1e-6);
    // q = (1/2, 1/2), p = (1/4, 3/4): KL = ½ ln 2 + ½ ln(2/3) = ½ ln(4/3).
    let q = Tensor::<3>::from_floats([[[0.0, 0.0]]], &d);
    let p = Tensor::<3>::from_floats([[[0.0, 3f32.ln()]]], &d);
    assert!((scalar(categorical_kl(q, p)) - 0.5 * (4.0f64 / 3.0).ln()).abs() < 1e-5);
}

#[test]
fn mcil_and_hulc_kl_vanish_only_when_prior_equals_posterior() {
    let d = device(3);
    let mcil = McilConfig::preset("tiny").unwrap().init(&d).unwrap();
    let g = |s: f64| {
        (
            Tensor::<3>::random([2, 3, 256], Distribution::Normal(0.0, s), &d),
            Tensor::<3>::random([2, 3, 256], Distribution::Uniform(0.5, 1.5), &d),
        )
    };
    let q = g(1.0);
    assert!(mcil.kl(&q, &q).abs().max().into_scalar::<f32>() < 1e-4);
    let p = g(1.0);
    assert!(mcil.kl(&q, &p).min().into_scalar::<f32>() > 0.0);
    let hulc = HulcConfig::preset("tiny").unwrap().init(&d).unwrap();
    let lq = Tensor::<3>::random([6, 32, 32], Distribution::Normal(0.0, 1.0), &d);
    assert!(hulc.kl(lq.clone(), lq.clone(), 2, 3).abs().max().into_scalar::<f32>() < 1e-5);
    let lp = lq.random_like(Distribution::Normal(0.0, 1.0));
    assert!(hulc.kl(lq, lp, 2, 3).min().into_scalar::<f32>() > 0.0);
}

#[test]
fn straight_through_sample_is_one_hot_forward_with_gradient_to_the_logits() {
    let d = device(4).autodiff();
    let logits = Tensor::<3>::random([5, 4, 7], Distribution::Normal(0.0, 1.0), &d).require_grad();
    let z = straight_through_sample(logits.clone());
    let v = z.clone().into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
    for row in v.chunks(7) {
        assert!(row.iter().all(|x| x.abs() < 1e-6 || (x - 1.0).abs() < 1e-6), "{row:?}");
        assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    }
    let w = Tensor::<3>::random([5, 4, 7], Distribution::Normal(0.0, 1.0), &d);
    let grads = (z * w).sum().backward();
    let g = logits.grad(&grads).expect("gradient reaches the logits");
    assert!(g.abs().max().into_scalar::<f32>() > 1e-4);
}

#[test]
fn usst_loss_equals_the_hand_computed_value() {
    let d = device(5);
    let (h, j) = (2, JOINTS);
    let mut gt = vec![0f32; h * j * 3];
    let mut pred = vec![0f32; h * j * 3];
    let at = |k: usize, jj: usize, c: usize| (k * j + jj) * 3 + c;
    gt[at(0, 0, 2)] = 0.5;
    gt[at(1, 0, 2)] = 0.6;
    pred[at(0, 0, 0)] = 0.02; // x error 20 mm: SmoothL1(β = 10 mm) = 15
    pred[at(0, 0, 2)] = 0.505; // z error 5 mm: 0.5·25/10 = 1.25
    pred[at(1, 0, 2)] = 0.63; // z error 30 mm: 25
    let t5 = |v: Vec<f32>| Tensor::<5>::from_data(TensorData::new(v, [1, 1, h, j, 3]), &d);
    let mut s = vec![0f32; h * j * 2];
    for p in s.chunks_mut(2) {
        p[0] = 1.0;
        p[1] = 0.5;
    }
    let s = Tensor::<5>::from_data(TensorData::new(s, [1, 1, h, j, 2]), &d);
    let mut mask = vec![0f32; h * j];
    mask[0] = 1.0;
    mask[j] = 1.0;
    let mask = Tensor::<4>::from_data(TensorData::new(mask, [1, 1, h, j]), &d);
    let got = scalar(uncertainty_loss(t5(pred), t5(gt), s, mask, 10.0, 0.1));
    // w = 2·softmax(−[0, 0.1] / 0.1) = 2·[1, e⁻¹] / (1 + e⁻¹).
    let e1 = (-1f64).exp();
    let (w0, w1) = (2.0 / (1.0 + e1), 2.0 * e1 / (1.0 + e1));
    let step0 = (-1f64).exp() * 15.0 + 2.0 + w0 * ((-0.5f64).exp() * 1.25 + 0.5);
    let step1 = 2.0 + w1 * ((-0.5f64).exp() * 25.0 + 0.5);
    let expected = (step0 + step1) / 2.0;
    assert!((got - expected).abs() < 1e-3 * expected, "{got} vs {expected}");
    // The depth weights of a constant depth are all 1.
    let flat = depth_weights(Tensor::<4>::full([1, 1, 4, j], 0.4, &d), 0.1);
    assert!((flat - 1.0).abs().max().into_scalar::<f32>() < 1e-6);
}

#[test]
fn usst_ignores_the_instruction_and_gcbc_reads_it() {
    let d = device(6);
    let usst = UsstConfig::preset("tiny").unwrap().init(&d).unwrap();
    let gcbc = GcbcConfig::preset("tiny").unwrap().init(&d).unwrap();
    let batch = Batch::random(&usst.config.backbone, 2, &d);
    let x = &batch.inputs;
    let other = Inputs { text: x.text.random_like(Distribution::Normal(0.0, 1.0)), ..x.clone() };
    let a = usst.forward(x, false).unwrap().pose;
    let b = usst.forward(&other, false).unwrap().pose;
    assert_eq!(max_diff(&a, &b), 0.0);
    // The anchored head starts at zero, so compare the pose features the head reads.
    let fa = gcbc.forward(x, true).unwrap().aux.pose_features.unwrap();
    let fb = gcbc.forward(&other, true).unwrap().aux.pose_features.unwrap();
    assert!(max_diff(&fa, &fb) > 1e-4);
}

#[test]
fn plan_posteriors_read_the_future_and_test_forecasts_do_not() {
    let d = device(7);
    let mcil = McilConfig::preset("tiny").unwrap();
    let hulc = HulcConfig::preset("tiny").unwrap();
    let cfg = mcil.backbone.clone().with_dropout(0.0);
    let mcil = McilConfig { backbone: cfg.clone(), ..mcil }.init(&d).unwrap();
    let hulc = HulcConfig { backbone: cfg.clone(), ..hulc }.init(&d).unwrap();
    let batch = Batch::random(&cfg, 2, &d);
    let mut moved = batch.clone();
    moved.targets.future_pose = moved.targets.future_pose.add_scalar(0.05);
    for m in [&mcil as &dyn Forecaster, &hulc] {
        let a = m.forward(&batch.inputs, true).unwrap().aux.pose_features.unwrap();
        let b = m.forward(&moved.inputs, true).unwrap().aux.pose_features.unwrap();
        assert_eq!(max_diff(&a, &b), 0.0, "{}: the test forecast reads no target", m.name());
        d.seed(11);
        let a = m.forward_train(&batch).unwrap();
        d.seed(11);
        let b = m.forward_train(&moved).unwrap();
        let (fa, fb) = (a.aux.pose_features.unwrap(), b.aux.pose_features.unwrap());
        assert!(max_diff(&fa, &fb) > 1e-5, "{}: the posterior reads the future", m.name());
        let kl = a.aux.plan_kl.expect("training forward returns the KL");
        assert_eq!(kl.dims(), [2, cfg.seq_len]);
        assert!(kl.min().into_scalar::<f32>() >= -1e-5);
    }
}

fn bank(cfg: &ArVrmConfig, entries: usize, episodes: &[u64], d: &Device) -> ExoBank {
    let b = &cfg.backbone;
    let (cv, dt, h) = (b.vision_dim, b.text_dim, b.horizon);
    let rand = |n: usize| {
        Tensor::<1>::random([n], Distribution::Normal(0.0, 1.0), d).into_data().try_into_vec::<f32>().unwrap()
    };
    ExoBank {
        entries,
        vision_keys: rand(entries * cv),
        text_keys: rand(entries * dt),
        values: rand(entries * h * cv),
        value_mask: vec![1.0; entries * h],
        episodes: (0..entries).map(|i| episodes[i % episodes.len()]).collect(),
    }
}

#[test]
fn ar_vrm_retrieval_leaves_the_own_episode_out_and_its_balance_gets_gradient() {
    let d = device(8).autodiff();
    let mut cfg = ArVrmConfig { bank_size: 32, ..ArVrmConfig::preset("tiny").unwrap() };
    // Both output Linears of the anchored heads start at zero, so at initialisation no gradient
    // reaches the features; the free validity head lets it through.
    cfg.backbone.validity_output = models::ValidityOutput::Free;
    let (own, other) = (episode_key("ep-a"), episode_key("ep-b"));
    let stats = TrainStats { exo_bank: Some(bank(&cfg, 24, &[own, other], &d)), ..TrainStats::default() };
    let model = cfg.init(&d).unwrap().fit(&stats);
    let mut batch = Batch::random(&cfg.backbone, 2, &d);
    batch.inputs.episodes = vec![own, own];
    let idx = model.retrieve(&batch.inputs).into_data().convert::<i64>().try_into_vec::<i64>().unwrap();
    assert_eq!(idx.len(), 2 * cfg.backbone.seq_len * cfg.retrieve_k);
    // Entries alternate own/other and 24..32 are empty: only odd entries < 24 may be retrieved.
    assert!(idx.iter().all(|&i| i % 2 == 1 && i < 24), "{idx:?}");
    let out = model.forward_train(&batch).unwrap();
    let loss = model.loss(&batch, &out).unwrap();
    let grads = GradientsParams::from_grads(loss.total.backward(), &model);
    let g = grads.get::<1>(model.balance.id).expect("λ gets a gradient");
    assert!(g.abs().max().into_scalar::<f32>() > 0.0);
    assert!(grads.get::<2>(model.bank_values.id).is_none(), "the bank is not trained");
    let _ = model.num_params();
}

#[test]
fn gr1_is_the_shared_backbone_with_ego_reconstruction() {
    let d = device(9);
    let cfg = Gr1Config::preset("tiny").unwrap();
    assert!(cfg.backbone.ego_recon && !cfg.backbone.ver && !cfg.backbone.cfer);
    let gr1 = cfg.init(&d).unwrap();
    let batch = Batch::random(&cfg.backbone, 2, &d);
    let out = gr1.forward_train(&batch).unwrap();
    assert!(out.aux.ego_frames.is_some());
    let rep = gr1.loss(&batch, &out).unwrap().values();
    assert!(rep.ego > 0.0 && rep.video == 0.0 && rep.frame == 0.0);
    let bad = Gr1Config { backbone: cfg.backbone.clone().with_ver(true) };
    assert!(bad.validate().is_err(), "Exo modules are Exo2EgoPose's own");
}

#[test]
fn invalid_configs_name_the_field() {
    let mcil = McilConfig { posterior_hidden: 0, ..McilConfig::preset("tiny").unwrap() };
    let e = mcil.validate().unwrap_err().to_string();
    assert!(e.contains("mcil: posterior_hidden must be > 0"), "{e}");
    let hulc = HulcConfig { plan_heads: 3, ..HulcConfig::preset("tiny").unwrap() };
    assert!(hulc.validate().unwrap_err().to_string().contains("plan_heads"));
    let ar = ArVrmConfig { bank_size: 4, ..ArVrmConfig::preset("tiny").unwrap() };
    assert!(ar.validate().unwrap_err().to_string().contains("retrieve_k"));
    let kl = McilConfig { kl_balance: 1.5, ..McilConfig::preset("tiny").unwrap() };
    assert!(kl.validate().unwrap_err().to_string().contains("kl_balance"));
    assert!(GcbcConfig::preset("huge").is_err());
}
