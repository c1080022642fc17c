//! Behavioural tests of the Exo2EgoPose model (CPU, `tiny` preset unless noted).

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor};
use models::exo2egopose::count_params;
use models::glmm::{GlmmConfig, Guidance};
use models::{Batch, Exo2EgoPose, Exo2EgoPoseConfig, ForecastOutput, Forecaster, Inputs};

fn device(seed: u64) -> Device {
    let d = Device::flex();
    d.seed(seed);
    d
}

fn max_diff<const D: usize>(a: &Tensor<D>, b: &Tensor<D>) -> f32 {
    (a.clone() - b.clone()).abs().max().into_scalar::<f32>()
}

fn tiny_model(cfg: &Exo2EgoPoseConfig, dev: &Device) -> Exo2EgoPose {
    cfg.init(dev).expect("valid tiny config")
}

/// `model` saved to a checkpoint and loaded into a fresh model of `cfg` (a temporary file
/// named after `name`, removed afterwards).
fn reloaded(model: &Exo2EgoPose, cfg: &Exo2EgoPoseConfig, dev: &Device, name: &str) -> Exo2EgoPose {
    let dir = std::env::temp_dir().join(format!("models-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(format!("{name}.safetensors"));
    models::checkpoint::save(model, &path).expect("save");
    let loaded = models::checkpoint::load(tiny_model(cfg, dev), &path).expect("load");
    std::fs::remove_dir_all(&dir).ok();
    loaded
}

/// Replaces timesteps > i of a `[batch, time, ...]` tensor by fresh random values.
/// `batch` with observation gaps: every third joint-position invalid (its coordinates zeroed), and
/// in the second window joint 0 never seen and the left hand never seen, so that both fallbacks of
/// the anchored output are used.
fn with_gaps(mut batch: Batch) -> Batch {
    let dev = batch.inputs.pose.device();
    let [b, l, j] = batch.inputs.pose_valid.dims();
    let v: Vec<f32> = (0..b * l * j)
        .map(|i| {
            let (bi, jj) = (i / (l * j), i % j);
            if (bi == 1 && (jj >= 21 || jj == 0)) || i % 3 == 0 { 0.0 } else { 1.0 }
        })
        .collect();
    let valid = Tensor::<3>::from_data(burn::tensor::TensorData::new(v, [b, l, j]), &dev);
    batch.inputs.pose = batch.inputs.pose.clone() * valid.clone().unsqueeze_dim::<4>(3);
    batch.inputs.pose_valid = valid;
    batch
}

fn perturb_after<const D: usize>(x: &Tensor<D>, i: usize) -> Tensor<D> {
    let l = x.dims()[1];
    let keep = x.clone().narrow(1, 0, i + 1);
    let fresh = x.clone().narrow(1, i + 1, l - i - 1);
    let fresh = fresh.random_like(Distribution::Normal(0.0, 1.0));
    Tensor::cat(vec![keep, fresh], 1)
}

fn prefix<const D: usize>(x: &Tensor<D>, n: usize) -> Tensor<D> {
    x.clone().narrow(1, 0, n)
}

fn assert_prefix_equal(a: &ForecastOutput, b: &ForecastOutput, n: usize, tol: f32) {
    assert!(max_diff(&prefix(&a.pose, n), &prefix(&b.pose, n)) <= tol, "pose changed");
    assert!(
        max_diff(&prefix(&a.validity_logits, n), &prefix(&b.validity_logits, n)) <= tol,
        "validity changed"
    );
    let (av, bv) = (a.aux.exo_video.as_ref().expect("ver"), b.aux.exo_video.as_ref().expect("ver"));
    assert!(max_diff(&prefix(av, n), &prefix(bv, n)) <= tol, "exo_video changed");
    let (af, bf) = (a.aux.exo_frames.as_ref().expect("cfer"), b.aux.exo_frames.as_ref().expect("cfer"));
    assert!(max_diff(&prefix(af, n), &prefix(bf, n)) <= tol, "exo_frames changed");
    let (ae, be) = (a.aux.ego_frames.as_ref().expect("ego"), b.aux.ego_frames.as_ref().expect("ego"));
    let ne = n.min(ae.dims()[1]);
    assert!(max_diff(&prefix(ae, ne), &prefix(be, ne)) <= tol, "ego_frames changed");
}

#[test]
fn paper_parameter_counts_match_table_4() {
    let cfg = Exo2EgoPoseConfig::paper();
    let c = count_params(&cfg).expect("paper config");
    assert_eq!(c.gmm, 2_068_992);
    assert_eq!(c.lmm, 1_774_080);
    assert_eq!(c.ver, 295_680);
    assert_eq!(c.cfer, 295_680);
    // Query embeddings (pose base 384 + offsets 3840, q_v 384, q_f 3840, q_e 3840), counted apart.
    assert_eq!(c.queries, 384 + 3840 + 384 + 3840 + 3840);
    assert_eq!(c.text_proj, 512 * 384 + 384);
    assert_eq!(cfg.obs_tokens(), 22);
    assert_eq!(cfg.query_tokens(), 31);
    assert_eq!(cfg.tokens_per_step(), 53);
    let sum = c.text_proj
        + c.pose_encoder
        + c.perceivers
        + c.backbone
        + c.queries
        + c.gmm
        + c.lmm
        + c.ver
        + c.cfer
        + c.ego_decoder
        + c.heads;
    assert_eq!(sum, c.total_trainable);
}

#[test]
fn ablation_presets_build_only_enabled_modules() {
    let t = Exo2EgoPoseConfig::tiny();
    let rows = [
        ("full", t.clone(), [true, true, true, true]),
        ("glmm-transformer", t.clone().glmm_transformer(), [true, true, true, true]),
        ("no-gmm", t.clone().no_gmm(), [false, true, true, true]),
        ("no-lmm", t.clone().no_lmm(), [true, false, true, true]),
        ("no-glmm", t.clone().no_glmm(), [false, false, true, true]),
        ("cfer-only", t.clone().cfer_only(), [false, false, false, true]),
        ("ver-only", t.clone().ver_only(), [false, false, true, false]),
        ("no-exo", t.clone().no_exo(), [false, false, false, false]),
    ];
    for (name, cfg, [gmm, lmm, ver, cfer]) in rows {
        let by_name = Exo2EgoPoseConfig::preset(&format!("tiny-{name}")).expect("preset");
        assert_eq!(by_name, cfg, "{name}");
        let c = count_params(&cfg).expect("valid");
        assert_eq!(c.gmm > 0, gmm, "{name} gmm");
        assert_eq!(c.lmm > 0, lmm, "{name} lmm");
        assert_eq!(c.ver > 0, ver, "{name} ver");
        assert_eq!(c.cfer > 0, cfer, "{name} cfer");
    }
    assert!(Exo2EgoPoseConfig::tiny().with_ver(false).validate().is_err(), "gmm without ver");
}

/// The two position schemes of the backbone (`positions`): GR-1's timestep embedding and the
/// relative variant.
fn both_positions() -> [Exo2EgoPoseConfig; 2] {
    [Exo2EgoPoseConfig::tiny(), Exo2EgoPoseConfig::tiny().relative_positions()]
}

#[test]
fn split_backbone_equals_masked_reference() {
    for cfg in both_positions() {
        split_backbone_equals_masked_reference_for(&cfg);
    }
}

fn split_backbone_equals_masked_reference_for(cfg: &Exo2EgoPoseConfig) {
    let dev = device(1);
    let model = tiny_model(cfg, &dev);
    let mut batch = Batch::random(cfg, 2, &dev);
    // Second window right-padded after 7 steps.
    let mask = Tensor::<2>::from_floats([[1.0; 10], [1., 1., 1., 1., 1., 1., 1., 0., 0., 0.]], &dev);
    batch.inputs.step_mask = mask;
    let (obs, q) = model.tokens(&batch.inputs).expect("shapes");
    // The decoded queries read every layer's observation keys and values, so they check the
    // observation stream of every layer the split form computes.
    let q1 = model.backbone.forward(obs.clone(), q.clone(), &batch.inputs.step_mask);
    let (_, q2) = model.backbone.forward_reference(obs, q, &batch.inputs.step_mask);
    let dq = max_diff(&q1, &q2);
    assert!(dq <= 1e-5, "{:?}: split vs reference: q {dq}", cfg.positions);
    let a = model.forward(&batch.inputs, true).expect("forward");
    let b = model.forward_reference(&batch.inputs, true).expect("forward");
    assert_prefix_equal(&a, &b, 10, 1e-5);
}

#[test]
fn outputs_are_causal_in_time() {
    for cfg in both_positions() {
        outputs_are_causal_in_time_for(&cfg);
    }
}

fn outputs_are_causal_in_time_for(cfg: &Exo2EgoPoseConfig) {
    let dev = device(2);
    let model = tiny_model(cfg, &dev);
    let batch = Batch::random(cfg, 1, &dev);
    let base = model.forward(&batch.inputs, true).expect("forward");
    for i in [0usize, 4, 8] {
        let x = &batch.inputs;
        let changed = Inputs {
            mae: perturb_after(&x.mae, i),
            dino: perturb_after(&x.dino, i),
            pose: perturb_after(&x.pose, i),
            pose_valid: x.pose_valid.clone(),
            ..x.clone()
        };
        let out = model.forward(&changed, true).expect("forward");
        assert_prefix_equal(&base, &out, i + 1, 1e-6);
        let later = max_diff(&base.pose.clone().narrow(1, i + 1, 1), &out.pose.clone().narrow(1, i + 1, 1));
        assert!(later > 1e-6, "changing inputs at t = {} must change its forecast", i + 1);
    }
    // The instruction reaches the forecast (the pose features the heads read: both anchored
    // heads' output Linears are zero at initialisation, so the outputs are the anchors').
    let other_text = Inputs {
        text: batch.inputs.text.random_like(Distribution::Normal(0.0, 1.0)),
        ..batch.inputs.clone()
    };
    let out = model.forward(&other_text, true).expect("forward");
    let features = |o: &models::ForecastOutput| o.aux.pose_features.clone().expect("aux features");
    assert!(max_diff(&prefix(&features(&base), 1), &prefix(&features(&out), 1)) > 1e-6);
}

#[test]
fn removing_non_pose_queries_keeps_pose_outputs() {
    let dev = device(3);
    let cfg = Exo2EgoPoseConfig::tiny();
    let model = tiny_model(&cfg, &dev);
    let batch = Batch::random(&cfg, 1, &dev);
    let (obs, q) = model.tokens(&batch.inputs).expect("shapes");
    let h = cfg.horizon;
    let step = &batch.inputs.step_mask;
    let (_, all) = model.backbone.forward_reference(obs.clone(), q.clone(), step);
    let (_, pose_only) = model.backbone.forward_reference(obs.clone(), q.clone().narrow(2, 0, h), step);
    assert!(max_diff(&all.narrow(2, 0, h), &pose_only) <= 1e-5);
    let split_pose_only = model.backbone.forward(obs, q.narrow(2, 0, h), step);
    assert!(max_diff(&split_pose_only, &pose_only) <= 1e-5);
}

/// Inference leaves the ego queries out (only the auxiliary ego decoder reads them): the
/// forecast and the Exo reconstructions equal those of the forward that decodes every query.
#[test]
fn inference_without_ego_queries_keeps_every_other_output() {
    let dev = device(9);
    let cfg = Exo2EgoPoseConfig::tiny();
    let model = tiny_model(&cfg, &dev);
    let batch = with_gaps(Batch::random(&cfg, 2, &dev));
    let (_, q) = model.tokens(&batch.inputs).expect("shapes");
    assert_eq!(model.without_ego_queries(q).dims()[2], cfg.query_tokens() - cfg.ego_queries());
    let all = model.forward(&batch.inputs, true).expect("forward");
    let inference = model.forward(&batch.inputs, false).expect("forward");
    assert!(max_diff(&all.pose, &inference.pose) <= 1e-6, "pose changed");
    assert!(max_diff(&all.validity_logits, &inference.validity_logits) <= 1e-6, "validity changed");
    assert!(all.aux.ego_frames.is_some() && inference.aux.ego_frames.is_none());
    let (Some(va), Some(vb)) = (&all.aux.exo_video, &inference.aux.exo_video) else { panic!("VER is on") };
    assert!(max_diff(va, vb) <= 1e-6);
    let (Some(fa), Some(fb)) = (&all.aux.exo_frames, &inference.aux.exo_frames) else { panic!("CFER is on") };
    assert!(max_diff(fa, fb) <= 1e-6);
}

#[test]
fn padded_timesteps_do_not_change_valid_outputs() {
    for cfg in both_positions() {
        padded_timesteps_do_not_change_valid_outputs_for(&cfg);
    }
}

fn padded_timesteps_do_not_change_valid_outputs_for(cfg: &Exo2EgoPoseConfig) {
    let dev = device(4);
    let model = tiny_model(cfg, &dev);
    let mut batch = Batch::random(cfg, 1, &dev);
    batch.inputs.step_mask = Tensor::from_floats([[1., 1., 1., 1., 1., 1., 0., 0., 0., 0.]], &dev);
    let base = model.forward(&batch.inputs, true).expect("forward");
    let x = &batch.inputs;
    let changed = Inputs {
        mae: perturb_after(&x.mae, 5),
        dino: perturb_after(&x.dino, 5),
        pose: perturb_after(&x.pose, 5),
        ..x.clone()
    };
    let out = model.forward(&changed, true).expect("forward");
    assert_prefix_equal(&base, &out, 6, 1e-6);
}

#[test]
fn glmm_is_identity_at_init_and_not_after_one_step() {
    let dev = device(5).autodiff();
    let (c, cv, h, n) = (32, 48, 10, 3);
    let glmm = GlmmConfig::new().with_dim(c).with_exo_dim(cv).with_heads(4).init(&dev);
    let normal = Distribution::Normal(0.0, 1.0);
    let x = Tensor::<3>::random([n, h, c], normal, &dev);
    let guide = Guidance {
        video_query: Some(Tensor::random([n, 1, c], normal, &dev)),
        video: Some(Tensor::random([n, 1, cv], normal, &dev)),
        frames: Some(Tensor::random([n, h, cv], normal, &dev)),
    };
    let out = glmm.forward(x.clone(), &guide);
    assert!(max_diff(&out, &x) <= 1e-6, "GLMM must start as the identity");
    let target = x.random_like(normal);
    let loss = (out - target).powi_scalar(2).mean();
    let grads = GradientsParams::from_grads(loss.backward(), &glmm);
    let mut opt = AdamWConfig::new().init();
    let glmm = opt.step(1e-3, glmm, grads);
    let out = glmm.forward(x.clone(), &guide);
    assert!(max_diff(&out, &x) > 1e-5, "GLMM must move after one step");
}

/// Collects, for every trainable float parameter, its path and whether its gradient is non-zero
/// (`zero`); for every fixed one (no `require_grad`: the fitted validity prior, the Exo moments)
/// its path if a gradient reached it anyway (`moved`). Integer tensors are only counted.
struct GradCheck<'a> {
    grads: &'a GradientsParams,
    path: Vec<String>,
    zero: Vec<String>,
    moved: Vec<String>,
    seen: usize,
}

impl ModuleVisitor for GradCheck<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.seen += 1;
        let nonzero =
            self.grads.get::<D>(param.id).map(|g| g.abs().max().into_scalar::<f32>() > 0.0).unwrap_or(false);
        if !param.is_require_grad() {
            if self.grads.get::<D>(param.id).is_some() {
                self.moved.push(self.path.join("."));
            }
        } else if !nonzero {
            self.zero.push(self.path.join("."));
        }
    }
    fn visit_int<const D: usize>(&mut self, _param: &Param<Tensor<D, burn::tensor::Int>>) {
        self.seen += 1;
    }
}

/// adaLN-Zero makes the modulated branches' gradients exactly zero at initialisation (DiT), so
/// the check runs after two optimisation steps, from which on every parameter is reached.
#[test]
fn every_parameter_gets_a_gradient_in_every_ablation() {
    let t = Exo2EgoPoseConfig::tiny();
    let rows = [
        t.clone(),
        t.clone().glmm_transformer(),
        t.clone().no_gmm(),
        t.clone().no_lmm(),
        t.clone().cfer_only(),
        t.clone().no_exo(),
        t.clone().relative_positions(),
    ];
    for cfg in rows {
        let dev = device(6).autodiff();
        let mut model = tiny_model(&cfg, &dev);
        let batch = with_gaps(Batch::random(&cfg, 2, &dev));
        let mut opt = AdamWConfig::new().init();
        for step in 0..3 {
            let out = model.forward(&batch.inputs, true).expect("forward");
            let report = model.loss(&batch, &out).expect("loss");
            let v = report.values();
            assert!(v.total.is_finite() && v.pose > 0.0 && v.validity > 0.0, "{v:?}");
            let grads = GradientsParams::from_grads(report.total.backward(), &model);
            if step == 2 {
                let mut check =
                    GradCheck { grads: &grads, path: vec![], zero: vec![], moved: vec![], seen: 0 };
                model.visit(&mut check);
                assert_eq!(check.seen, model.num_params_tensors(), "visited every tensor");
                // GMM attends to a single key (q''_v), so its softmax is 1 whatever q and k are:
                // W_q^g and W_k^g (eq. 18, counted in Table 4) can never receive a gradient.
                // The same holds for the transformer variant's global cross-attention (and its
                // norm2, which only feeds that query).
                let single_key = [
                    "glmm.gmm.attn.q_proj.weight",
                    "glmm.gmm.attn.q_proj.bias",
                    "glmm.gmm.attn.k_proj.weight",
                    "glmm.gmm.attn.k_proj.bias",
                    "glmm.global_layer.norm2.gamma",
                    "glmm.global_layer.norm2.beta",
                    "glmm.global_layer.cross_attn.q_proj.weight",
                    "glmm.global_layer.cross_attn.q_proj.bias",
                    "glmm.global_layer.cross_attn.k_proj.weight",
                    "glmm.global_layer.cross_attn.k_proj.bias",
                ];
                let zero: Vec<&String> =
                    check.zero.iter().filter(|p| !single_key.contains(&p.as_str())).collect();
                assert!(zero.is_empty(), "{:?}: zero gradient for {:?}", cfg.glmm, zero);
                assert!(check.moved.is_empty(), "gradient into fixed parameters {:?}", check.moved);
            }
            model = opt.step(1e-3, model, grads);
        }
    }
}

trait CountTensors {
    fn num_params_tensors(&self) -> usize;
}
impl CountTensors for Exo2EgoPose {
    fn num_params_tensors(&self) -> usize {
        models::checkpoint::tensor_names(self).len()
    }
}

/// Overfits one fixed batch; L_P must fall by ≥ 100×.
#[test]
fn overfits_one_batch() {
    let dev = device(8).autodiff();
    let cfg = Exo2EgoPoseConfig::tiny().with_dropout(0.0);
    let mut model = tiny_model(&cfg, &dev);
    let batch = Batch::random(&cfg, 2, &dev);
    let mut opt = AdamWConfig::new().with_weight_decay(1e-4).init();
    let mut first = None;
    let mut last = f64::INFINITY;
    for step in 0..400 {
        let out = model.forward(&batch.inputs, true).expect("forward");
        let report = model.loss(&batch, &out).expect("loss");
        let lp = report.values().pose;
        first.get_or_insert(lp);
        last = lp;
        if step % 10 == 0 {
            eprintln!("step {step}: L_P = {lp:.3e}");
        }
        if lp * 100.0 <= first.unwrap_or(f64::INFINITY) {
            eprintln!("step {step}: L_P = {lp:.3e} (100x below the start)");
            break;
        }
        let grads = GradientsParams::from_grads(report.total.backward(), &model);
        model = opt.step(2e-3, model, grads);
    }
    let first = first.unwrap_or(f64::NAN);
    assert!(last * 100.0 <= first, "L_P {first:.3e} -> {last:.3e}");
}

#[test]
fn checkpoint_round_trip_with_pytorch_names() {
    let cfg = Exo2EgoPoseConfig::tiny();
    let dev = device(9);
    let model = tiny_model(&cfg, &dev);
    let dir = std::env::temp_dir().join(format!("models-ck-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("model.safetensors");
    models::checkpoint::save(&model, &path).expect("save");
    let first = std::fs::read(&path).expect("read");
    models::checkpoint::save(&model, &path).expect("overwrite");
    // The same weights give the same bytes (the header is canonical), and the file is still a
    // valid safetensors file with both metadata keys.
    for _ in 0..3 {
        models::checkpoint::save(&model, &path).expect("save again");
        assert!(std::fs::read(&path).expect("read") == first, "checkpoint bytes differ between saves");
    }
    let st = safetensors::SafeTensors::read_metadata(&first).expect("safetensors").1;
    let meta = st.metadata().as_ref().expect("metadata");
    assert_eq!(meta.get(models::checkpoint::METHOD_KEY).map(String::as_str), Some("exo2egopose"));
    assert!(meta.contains_key(models::checkpoint::CONFIG_KEY));
    let other = tiny_model(&cfg, &device(10));
    let loaded = models::checkpoint::load(other, &path).expect("load");
    let batch = Batch::random(&cfg, 1, &dev);
    let a = model.forward(&batch.inputs, false).expect("forward");
    let b = loaded.forward(&batch.inputs, false).expect("forward");
    assert_eq!(max_diff(&a.pose, &b.pose), 0.0);
    let names = models::checkpoint::tensor_names(&model);
    let find = |n: &str| names.iter().find(|(k, _)| k == n).map(|(_, s)| s.clone());
    assert_eq!(find("backbone.h.0.attn.c_attn.weight"), Some(vec![3 * 64, 64]), "PyTorch [out, in]");
    assert_eq!(find("backbone.ln_f.weight"), Some(vec![64]));
    assert_eq!(find("glmm.gmm.amu.linear.weight"), Some(vec![6 * 64, 64]));
    // A model of another config does not load.
    let wrong = tiny_model(&cfg.clone().no_exo(), &dev);
    assert!(models::checkpoint::load(wrong, &path).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn wrong_input_shape_is_an_error() {
    let dev = device(11);
    let cfg = Exo2EgoPoseConfig::tiny();
    let model = tiny_model(&cfg, &dev);
    let mut batch = Batch::random(&cfg, 1, &dev);
    batch.inputs.mae = Tensor::zeros([1, 10, 5, 64], &dev);
    assert!(matches!(
        model.forward(&batch.inputs, false),
        Err(models::ModelError::Shape { name: "mae", .. })
    ));
}

/// Paper preset, batch 2: forward + backward on CPU (shape check, peak memory).
/// Run: `cargo test -p models --test model paper_forward_backward -- --ignored --nocapture`
#[test]
#[ignore]
fn paper_forward_backward() {
    let dev = device(12).autodiff();
    let cfg = Exo2EgoPoseConfig::paper();
    let model = cfg.init(&dev).expect("paper");
    let batch = Batch::random(&cfg, 2, &dev);
    let out = model.forward(&batch.inputs, true).expect("forward");
    assert_eq!(out.pose.dims(), [2, 10, 10, 42, 3]);
    assert_eq!(out.validity_logits.dims(), [2, 10, 10, 42]);
    assert_eq!(out.aux.ego_frames.as_ref().map(|t| t.dims()), Some([2, 7, 196, 768]));
    let report = model.loss(&batch, &out).expect("loss");
    let grads = GradientsParams::from_grads(report.total.backward(), &model);
    let g = grads.get::<2>(model.backbone.h[0].attn.c_attn.weight.id).expect("grad");
    assert_eq!(g.dims(), [384, 1152]);
    eprintln!("losses {:?}", report.values());
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    for line in status.lines().filter(|l| l.starts_with("VmHWM") || l.starts_with("VmRSS")) {
        eprintln!("{line}");
    }
}

#[test]
fn constant_pose_baseline_implements_the_trait() {
    let dev = device(13);
    let cfg = Exo2EgoPoseConfig::tiny();
    let batch = Batch::random(&cfg, 1, &dev);
    let method: &dyn Forecaster = &models::methods::ConstantPose::new(cfg.horizon);
    let out = method.forward(&batch.inputs, false).expect("forward");
    assert_eq!(out.pose.dims(), [1, 10, 10, 42, 3]);
    assert_eq!(max_diff(&out.pose.clone().narrow(2, 3, 1).reshape([1, 10, 42, 3]), &batch.inputs.pose), 0.0);
    let v = method.loss(&batch, &out).expect("loss").values();
    assert!(v.pose > 0.0 && v.video == 0.0);
}

#[test]
fn anchored_head_starts_exactly_at_the_last_valid_baseline() {
    let dev = device(21);
    let cfg = Exo2EgoPoseConfig::tiny();
    assert_eq!(cfg.pose_output, models::PoseOutput::Anchored, "the default");
    let model = tiny_model(&cfg, &dev);
    let batch = with_gaps(Batch::random(&cfg, 2, &dev));
    let out = model.forward(&batch.inputs, false).expect("forward");
    let base =
        models::methods::ConstantPose::new(cfg.horizon).forward(&batch.inputs, false).expect("baseline");
    assert_eq!(max_diff(&out.pose, &base.pose), 0.0);
    // The absolute head does not.
    let abs = tiny_model(&cfg.clone().with_pose_output(models::PoseOutput::Absolute), &dev);
    assert!(max_diff(&abs.forward(&batch.inputs, false).expect("forward").pose, &base.pose) > 1e-3);
}

#[test]
fn the_untrained_anchored_validity_copies_the_validity_at_t() {
    let dev = device(21);
    let cfg = Exo2EgoPoseConfig::tiny();
    let model = tiny_model(&cfg, &dev);
    let batch = with_gaps(Batch::random(&cfg, 2, &dev));
    let out = model.forward(&batch.inputs, false).expect("forward");
    let [b, l, h, j] = out.validity_logits.dims();
    let logits = out.validity_logits.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32");
    let valid =
        batch.inputs.pose_valid.clone().into_data().convert::<f32>().try_into_vec::<f32>().expect("f32");
    let c = models::VALIDITY_COPY_LOGIT;
    for bi in 0..b {
        for t in 0..l {
            for k in 0..h {
                for jj in 0..j {
                    let v = valid[(bi * l + t) * j + jj];
                    let z = logits[((bi * l + t) * h + k) * j + jj];
                    let want = if v > 0.5 { c } else { -c };
                    assert!((z - want).abs() < 1e-5, "b {bi} t {t} k {k} j {jj}: {z} vs {want}");
                }
            }
        }
    }
    // A free head does not copy.
    let free = Exo2EgoPoseConfig { validity_output: models::ValidityOutput::Free, ..cfg };
    let out = tiny_model(&free, &dev).forward(&batch.inputs, false).expect("forward");
    assert!(out.validity_logits.abs().max().into_scalar::<f32>() < 2.0);
}

#[test]
fn patch_exo_targets_widen_the_reconstructions_to_every_patch() {
    let dev = device(22);
    let cfg = Exo2EgoPoseConfig::tiny();
    assert_eq!(cfg.exo_target, models::ExoTarget::Patches);
    assert_eq!(cfg.exo_dim(), cfg.mae_patches * cfg.vision_dim);
    let model = tiny_model(&cfg, &dev);
    let batch = Batch::random(&cfg, 2, &dev);
    let out = model.forward(&batch.inputs, true).expect("forward");
    assert_eq!(out.aux.exo_video.as_ref().expect("exo video").dims(), [2, cfg.seq_len, cfg.exo_dim()]);
    assert_eq!(
        out.aux.exo_frames.as_ref().expect("exo frames").dims(),
        [2, cfg.seq_len, cfg.horizon, cfg.exo_dim()]
    );
    let loss = model.loss(&batch, &out).expect("loss");
    assert!(loss.video.into_scalar::<f32>() > 0.0);
    let cls = Exo2EgoPoseConfig { exo_target: models::ExoTarget::Cls, ..cfg };
    assert_eq!(cls.exo_dim(), cls.vision_dim);
}

#[test]
fn the_exo_upper_bound_reads_the_exo_targets_and_nothing_else_does() {
    let dev = device(23);
    let cfg = Exo2EgoPoseConfig::preset("tiny-exo-input").expect("preset");
    assert!(cfg.exo_input);
    let model = tiny_model(&cfg, &dev);
    let batch = Batch::random(&cfg, 2, &dev);
    let features = |x: &Inputs, m: &Exo2EgoPose| {
        m.forward(x, true).expect("forward").aux.pose_features.expect("pose features")
    };
    let base = features(&batch.inputs, &model);
    let mut other = batch.inputs.clone();
    let p = other.privileged.as_mut().expect("random batches carry the privileged inputs");
    p.exo_frames = p.exo_frames.random_like(Distribution::Normal(0.0, 1.0));
    // Its input maps start at zero (training starts at the full model) ...
    assert!(max_diff(&base, &features(&other, &model)) < 1e-7, "zero-initialised input maps");
    // ... and once they are not, the upper bound reads f_exo.
    let mut trained = model.clone();
    trained.exo_input_frames = Some(burn::nn::LinearConfig::new(cfg.exo_dim(), cfg.hidden).init(&dev));
    let base = features(&batch.inputs, &trained);
    assert!(max_diff(&base, &features(&other, &trained)) > 1e-5, "the upper bound reads f_exo");
    let none = Inputs { privileged: None, ..batch.inputs.clone() };
    let err = model.forward(&none, false).expect_err("the upper bound needs its inputs");
    assert!(err.to_string().contains("privileged"), "{err}");
    // The full model ignores them.
    let full = tiny_model(&Exo2EgoPoseConfig::tiny(), &dev);
    assert!(max_diff(&features(&batch.inputs, &full), &features(&other, &full)) < 1e-7);
    assert!(full.forward(&none, false).is_ok());
}

#[test]
fn exo_tokens_are_standardised_with_the_training_moments_where_the_config_says() {
    use models::{ExoMoments, ExoScale, Method, TrainStats};
    let dev = device(25);
    let cfg = Exo2EgoPoseConfig::preset("tiny-exo-input").expect("preset");
    assert_eq!(cfg.exo_input_scale, ExoScale::Standardised);
    assert_eq!(cfg.exo_target_scale, ExoScale::Raw);
    let e = cfg.exo_dim();
    let mean: Vec<f32> = (0..e).map(|i| 0.5 + (i % 7) as f32).collect();
    let std: Vec<f32> = (0..e).map(|i| 0.2 + 0.1 * (i % 5) as f32).collect();
    let stats = TrainStats {
        exo_moments: Some(ExoMoments { frames: 10, mean: mean.clone(), std: std.clone() }),
        ..TrainStats::default()
    };
    let mut model = tiny_model(&cfg, &dev).fit(&stats);
    // Non-zero input maps, so that the privileged input matters.
    model.exo_input_video = Some(burn::nn::LinearConfig::new(e, cfg.hidden).init(&dev));
    model.exo_input_frames = Some(burn::nn::LinearConfig::new(e, cfg.hidden).init(&dev));
    let batch = Batch::random(&cfg, 2, &dev);
    // The pose queries' features (the anchored head starts at zero, so the pose would not show it).
    let pose = |m: &Exo2EgoPose, x: &Inputs| {
        m.forward(x, true).expect("forward").aux.pose_features.expect("pose features")
    };
    // The same weights reading raw tokens, given the tokens standardised by hand.
    let raw_cfg = Exo2EgoPoseConfig { exo_input_scale: ExoScale::Raw, ..cfg.clone() };
    assert!(tiny_model(&raw_cfg, &dev).exo_mean.is_none(), "a raw model holds no moments");
    let without_moments = |m: &Exo2EgoPose, c: &Exo2EgoPoseConfig| {
        let mut r = m.clone();
        (r.exo_mean, r.exo_inv_std, r.config) = (None, None, c.clone());
        r
    };
    let raw = without_moments(&model, &raw_cfg);
    let t1 = |v: &[f32]| Tensor::<1>::from_data(burn::tensor::TensorData::new(v.to_vec(), [e]), &dev);
    let (m4, s4) = (t1(&mean).reshape([1, 1, 1, e]), t1(&std).reshape([1, 1, 1, e]));
    let mut by_hand = batch.inputs.clone();
    let p = by_hand.privileged.as_mut().expect("privileged");
    p.exo_frames = (p.exo_frames.clone() - m4.clone()) / s4.clone();
    p.exo_video = (p.exo_video.clone() - m4.reshape([1, 1, e])) / s4.reshape([1, 1, e]);
    let d = max_diff(&pose(&model, &batch.inputs), &pose(&raw, &by_hand));
    assert!(d < 1e-5, "standardised input = raw input standardised by hand: {d}");
    assert!(max_diff(&pose(&model, &batch.inputs), &pose(&raw, &batch.inputs)) > 1e-4, "the scale matters");
    // The moments are fixed: no gradient reaches them; the checkpoint carries them.
    let fixed = model.exo_mean.as_ref().expect("moments");
    assert!(!fixed.is_require_grad());
    let loaded = reloaded(&model, &cfg, &dev, "ub");
    let moments = |m: &Exo2EgoPose| {
        let v = |p: &Option<Param<Tensor<1>>>| {
            p.as_ref().expect("moments").val().into_data().try_to_vec::<f32>().expect("f32")
        };
        (v(&m.exo_mean), v(&m.exo_inv_std))
    };
    assert_eq!(moments(&loaded), moments(&model));
    assert_eq!(moments(&loaded).0, mean);
    // DERM's targets: standardised only with `exo_target_scale = "standardised"`.
    let derm_cfg =
        Exo2EgoPoseConfig { exo_target_scale: ExoScale::Standardised, ..Exo2EgoPoseConfig::tiny() };
    let derm = tiny_model(&derm_cfg, &dev).fit(&stats);
    let plain = without_moments(&derm, &Exo2EgoPoseConfig::tiny());
    let out = derm.forward(&batch.inputs, true).expect("forward");
    let mut std_batch = batch.clone();
    let (m4, s4) = (t1(&mean).reshape([1, 1, 1, e]), t1(&std).reshape([1, 1, 1, e]));
    std_batch.targets.exo_frames = (std_batch.targets.exo_frames.clone() - m4.clone()) / s4.clone();
    std_batch.targets.exo_video =
        (std_batch.targets.exo_video.clone() - m4.reshape([1, 1, e])) / s4.reshape([1, 1, e]);
    let a = derm.loss(&batch, &out).expect("loss");
    let b = plain.loss(&std_batch, &out).expect("loss");
    let close = |x: Tensor<1>, y: Tensor<1>| (x.into_scalar::<f32>() - y.into_scalar::<f32>()).abs();
    assert!(close(a.frame.clone(), b.frame.clone()) < 1e-4 && close(a.video.clone(), b.video.clone()) < 1e-4);
    assert!(close(a.frame, plain.loss(&batch, &out).expect("loss").frame) > 1e-3, "raw targets differ");
}

#[test]
fn the_observed_exo_upper_bound_reads_no_exo_frame_after_its_window_position() {
    use models::ExoInputWindow;
    let dev = device(26);
    let cfg = Exo2EgoPoseConfig {
        exo_input_window: ExoInputWindow::Observed,
        ..Exo2EgoPoseConfig::preset("tiny-exo-input").expect("preset")
    };
    let (e, l, h) = (cfg.exo_dim(), cfg.seq_len, cfg.horizon);
    let mut model = tiny_model(&cfg, &dev);
    model.exo_input_video = Some(burn::nn::LinearConfig::new(e, cfg.hidden).init(&dev));
    model.exo_input_frames = Some(burn::nn::LinearConfig::new(e, cfg.hidden).init(&dev));
    let batch = Batch::random(&cfg, 2, &dev);
    let features = |x: &Inputs| model.forward(x, true).expect("forward").aux.pose_features.expect("features");
    let base = features(&batch.inputs);
    let i = 4;
    // Every Exo input of positions i.. (their f_exo holds frames i + 1 … ) and every v_exo: positions
    // up to i do not move.
    let mut later = batch.inputs.clone();
    let p = later.privileged.as_mut().expect("privileged");
    let fresh = p.exo_frames.clone().narrow(1, i, l - i).random_like(Distribution::Normal(0.0, 1.0));
    p.exo_frames = Tensor::cat(vec![p.exo_frames.clone().narrow(1, 0, i), fresh], 1);
    p.exo_video = p.exo_video.random_like(Distribution::Normal(0.0, 1.0));
    let moved = features(&later);
    let upto = |t: &Tensor<4>| t.clone().narrow(1, 0, i + 1);
    assert!(max_diff(&upto(&base), &upto(&moved)) < 1e-6, "a frame after position i reached it");
    assert!(max_diff(&base, &moved) > 1e-5, "later positions read them");
    // Frame i (the first f_exo frame of position i - 1) reaches position i; the rest of that
    // position's f_exo (frames after i) does not.
    let mut frame_i = batch.inputs.clone();
    let p = frame_i.privileged.as_mut().expect("privileged");
    let mut noise = vec![0f32; 2 * l * h * e];
    for bi in 0..2 {
        for k in 0..h {
            for v in 0..e {
                noise[((bi * l + (i - 1)) * h + k) * e + v] = if k == 0 { 1.0 } else { 0.5 };
            }
        }
    }
    p.exo_frames = p.exo_frames.clone()
        + Tensor::<4>::from_data(burn::tensor::TensorData::new(noise, [2, l, h, e]), &dev);
    let at = |t: &Tensor<4>, j: usize| t.clone().narrow(1, j, 1);
    assert!(max_diff(&at(&base, i), &at(&features(&frame_i), i)) > 1e-5, "frame i reaches position i");
    assert!(
        max_diff(&at(&base, i - 1), &at(&features(&frame_i), i - 1)) < 1e-6,
        "frame i is after position i - 1"
    );
}

/// The fitted validity copy's logits, one per horizon step.
fn validity_copy_logits(m: &Exo2EgoPose) -> Vec<f32> {
    let p = m.validity_copy.as_ref().expect("validity copy");
    p.val().into_data().convert::<f32>().try_into_vec::<f32>().expect("f32")
}

#[test]
fn fitting_calibrates_the_validity_copy_on_how_often_validity_persists() {
    use models::{Method, TrainStats};
    // Two joints over 4 frames: joint 0 always valid, joint 1 valid at frames 0 and 1 only; the
    // other 40 joints always invalid. k = 1: 3 pairs × 42 joints, 1 change (joint 1, 1 → 2).
    let mut valid = vec![[false; 42]; 4];
    for (t, v) in valid.iter_mut().enumerate() {
        v[0] = true;
        v[1] = t < 2;
    }
    let kept = TrainStats::validity_kept([valid.as_slice()], 2);
    assert!((kept[0] - (1.0 - 1.0 / 126.0)).abs() < 1e-12, "{kept:?}");
    assert!((kept[1] - (1.0 - 2.0 / 84.0)).abs() < 1e-12, "{kept:?}");
    let dev = device(24);
    let cfg = Exo2EgoPoseConfig::tiny();
    let h = cfg.horizon;
    let stats = TrainStats {
        validity_kept: (0..h).map(|k| 0.95 - 0.04 * k as f64).collect(),
        ..TrainStats::default()
    };
    let model = tiny_model(&cfg, &dev).fit(&stats);
    let a = validity_copy_logits(&model);
    for (k, &ak) in a.iter().enumerate() {
        let p = 0.95 - 0.04 * k as f64;
        assert!((f64::from(ak) - (p / (1.0 - p)).ln()).abs() < 1e-5, "k {k}: {ak}");
    }
    // The fitted copy still trains.
    let ad = device(25).autodiff();
    let model = tiny_model(&cfg, &ad).fit(&stats);
    let batch = Batch::random(&cfg, 1, &ad);
    let out = model.forward(&batch.inputs, true).expect("forward");
    let grads = GradientsParams::from_grads(model.loss(&batch, &out).expect("loss").total.backward(), &model);
    let id = model.validity_copy.as_ref().expect("validity copy").id;
    assert!(grads.get::<1>(id).is_some(), "the fitted validity copy gets a gradient");
    // Without statistics the copy keeps its default confidence.
    let unfitted = tiny_model(&cfg, &dev).fit(&TrainStats::default());
    let a = validity_copy_logits(&unfitted);
    assert!(a.iter().all(|&x| x == models::VALIDITY_COPY_LOGIT));
}

#[test]
fn the_projected_validity_reads_where_the_forecast_falls_without_moving_the_pose() {
    let dev = device(26).autodiff();
    let cfg = Exo2EgoPoseConfig::tiny().with_validity_output(models::ValidityOutput::Projected);
    let mut model = tiny_model(&cfg, &dev);
    // Untrained, the refinement adds exactly zero: the projected output starts at the copy.
    let batch = with_gaps(Batch::random(&cfg, 2, &dev));
    let untrained = model.forward(&batch.inputs, false).expect("forward");
    let copy = tiny_model(&Exo2EgoPoseConfig::tiny(), &dev).forward(&batch.inputs, false).expect("forward");
    assert_eq!(max_diff(&untrained.validity_logits, &copy.validity_logits), 0.0);
    // The pose head's coordinates and the refinement's output, no longer zero.
    model.pose_head.pose = burn::nn::LinearConfig::new(cfg.head_hidden, 42 * 3).init(&dev);
    let g = model.validity_geometry.as_mut().expect("the projected output has the refinement");
    g.fc2 = burn::nn::LinearConfig::new(models::VALIDITY_GEOMETRY_HIDDEN, 1).init(&dev);
    let out = model.forward(&batch.inputs, false).expect("forward");
    assert_eq!(Exo2EgoPoseConfig::tiny().validity_output, models::ValidityOutput::History, "the default");
    let anchored = Exo2EgoPoseConfig::tiny().with_validity_output(models::ValidityOutput::Anchored);
    let mut plain = tiny_model(&anchored, &dev);
    plain.pose_head.pose = model.pose_head.pose.clone();
    let base = plain.forward(&batch.inputs, false).expect("forward");
    assert!(
        max_diff(&out.validity_logits, &base.validity_logits) > 1e-4,
        "the refinement changes the logits"
    );
    // The validity logits do not send a gradient into the forecast coordinates.
    let grads = GradientsParams::from_grads(out.validity_logits.sum().backward(), &model);
    assert!(grads.get::<2>(model.pose_head.pose.weight.id).is_none(), "the forecast enters detached");
    let g = model.validity_geometry.as_ref().expect("refinement");
    assert!(grads.get::<2>(g.fc1.weight.id).is_some(), "the refinement trains");
    // It needs the anchored pose output.
    let bad = cfg.with_pose_output(models::PoseOutput::Absolute);
    let err = bad.validate().expect_err("projected validity without anchored poses");
    assert!(err.to_string().contains("projected"), "{err}");
}

/// `validity_output = "history"`: before fitting it is the plain copy; fitted, an untrained
/// model forecasts each joint's validity with the frequency its history code had in training,
/// and the checkpoint carries the prior.
#[test]
fn the_history_prior_starts_each_joint_at_its_codes_training_frequency() {
    use models::validity_history::{HistoryKey, MIN_CASES, ValidityHistory, window_keys};
    use models::{Method, TrainStats};
    let dev = device(27);
    let cfg = Exo2EgoPoseConfig::tiny().with_validity_output(models::ValidityOutput::History);
    let (l, h) = (cfg.seq_len, cfg.horizon);
    // Validity that changes: joint j invalid where (t + j) % 4 = 0, the right hand absent at
    // positions 5 and 6 (an annotation-gap look).
    let mut batch = Batch::random(&cfg, 2, &dev);
    let v: Vec<f32> = (0..2 * l * 42)
        .map(|i| {
            let (t, j) = ((i / 42) % l, i % 42);
            f32::from(u8::from((t + j) % 4 != 0 && !(j < 21 && (5..7).contains(&t))))
        })
        .collect();
    let mask = Tensor::<3>::from_data(burn::tensor::TensorData::new(v, [2, l, 42]), &dev);
    batch.inputs.pose = batch.inputs.pose.clone() * mask.clone().unsqueeze_dim::<4>(3);
    batch.inputs.pose_valid = mask;
    let anchored = Exo2EgoPoseConfig::tiny().with_validity_output(models::ValidityOutput::Anchored);
    let copy = tiny_model(&anchored, &dev).forward(&batch.inputs, false).expect("forward");
    let unfitted = tiny_model(&cfg, &dev).forward(&batch.inputs, false).expect("forward");
    assert_eq!(max_diff(&unfitted.validity_logits, &copy.validity_logits), 0.0, "unfitted: the copy");
    // Training episodes: the batch's first window three times in a row, repeated so that every
    // cell has enough cases.
    let valid: Vec<f32> = batch.inputs.pose_valid.clone().into_data().try_to_vec::<f32>().expect("f32");
    let window: Vec<[bool; 42]> = (0..l).map(|t| std::array::from_fn(|j| valid[t * 42 + j] > 0.5)).collect();
    let frames = [window.clone(), window.clone(), window].concat();
    let episodes = vec![frames.as_slice(); MIN_CASES as usize];
    let stats = TrainStats {
        validity_kept: TrainStats::validity_kept(episodes.iter().copied(), h),
        validity_history: Some(ValidityHistory::count(episodes.iter().copied(), l, h)),
        ..TrainStats::default()
    };
    let model = tiny_model(&cfg, &dev).fit(&stats);
    let copy_logit = validity_copy_logits(&model);
    let out = model.forward(&batch.inputs, false).expect("forward");
    // Position l − 1 of the first window reads frame l − 1's history as the protocol does.
    let hist = stats.validity_history.as_ref().expect("counted");
    let codes = &window_keys(&valid[..l * 42], l)[l - 1];
    let logits: Vec<f32> = out
        .validity_logits
        .clone()
        .narrow(0, 0, 1)
        .narrow(1, l - 1, 1)
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32");
    let mut checked = 0;
    for (j, &code) in codes.iter().enumerate() {
        let i = hist.codes.binary_search(&code).expect("counted code");
        for k in 0..h {
            let (n, v) = (hist.cases[i * h + k], hist.valid[i * h + k]);
            let p = 1.0 / (1.0 + (-logits[k * 42 + j]).exp());
            // The copy's probability, and the frequency shrunk towards it.
            let sign = if HistoryKey::valid_of(code) { 1.0 } else { -1.0 };
            let q = 1.0 / (1.0 + (-sign * copy_logit[k]).exp());
            let m = models::validity_history::PRIOR_PSEUDO_CASES as f32;
            let freq = ((v as f32 + m * q) / (n as f32 + m)).clamp(1e-3, 1.0 - 1e-3);
            assert!((p - freq).abs() < 1e-4, "joint {j} step {k}: {p} against {freq} ({v}/{n})");
            checked += usize::from(HistoryKey::valid_of(code) != (freq > 0.5));
        }
    }
    assert!(checked > 0, "some cells forecast a change from the validity at t");
    // The prior is fixed and the checkpoint carries it.
    let prior = model.validity_prior.as_ref().expect("prior");
    assert!(!prior.is_require_grad());
    let loaded = reloaded(&model, &cfg, &dev, "prior");
    let again = loaded.forward(&batch.inputs, false).expect("forward");
    assert_eq!(max_diff(&again.validity_logits, &out.validity_logits), 0.0);
}

/// With relative positions a frame's observation keys and values do not depend on the frames
/// before it (what lets a stream slide without recomputing), the time order still reaches the
/// forecast (through the distance bias), and a longer pose window is refused.
#[test]
fn relative_positions_keep_frames_independent_and_the_order_visible() {
    let dev = device(12);
    let cfg = Exo2EgoPoseConfig::tiny().relative_positions();
    let model = tiny_model(&cfg, &dev);
    assert!(model.timestep_embed.is_none());
    let bias = model.backbone.rel_bias.as_ref().expect("relative bias");
    assert_eq!(bias.dims(), [cfg.layers, cfg.heads, cfg.seq_len]);
    let batch = Batch::random(&cfg, 1, &dev);
    let (obs, _) = model.tokens(&batch.inputs).expect("shapes");
    let state = model.backbone.observe(obs.clone(), &batch.inputs.step_mask);
    let no = cfg.obs_tokens();
    let last = obs.clone().narrow(1, cfg.seq_len - 1, 1).reshape([1, no, cfg.hidden]);
    let alone = model.backbone.observe_frames(last);
    for ((k, v), (ka, va)) in state.kv.iter().zip(&alone) {
        let from = (cfg.seq_len - 1) * no;
        assert!(max_diff(&k.clone().narrow(2, from, no), ka) <= 1e-6);
        assert!(max_diff(&v.clone().narrow(2, from, no), va) <= 1e-6);
    }
    // Reversing the order of the first two frames changes the forecast at t = 1.
    let x = &batch.inputs;
    let swap = |t: &Tensor<4>| {
        let l = t.dims()[1];
        Tensor::cat(
            vec![t.clone().narrow(1, 1, 1), t.clone().narrow(1, 0, 1), t.clone().narrow(1, 2, l - 2)],
            1,
        )
    };
    let swapped = Inputs { mae: swap(&x.mae), dino: swap(&x.dino), pose: swap(&x.pose), ..x.clone() };
    let a = model.forward(x, true).expect("forward");
    let b = model.forward(&swapped, true).expect("forward");
    let features = |o: &ForecastOutput| o.aux.pose_features.clone().expect("aux features").narrow(1, 1, 1);
    assert!(max_diff(&features(&a), &features(&b)) > 1e-6, "the order of frames must matter");
    let e = Exo2EgoPoseConfig::tiny()
        .with_positions(models::Positions::Relative)
        .validate()
        .expect_err("relative with a five-state pose window");
    assert!(e.to_string().contains("pose_window"), "{e}");
}
