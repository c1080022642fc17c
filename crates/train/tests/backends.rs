//! The GPU code paths executed: Exo2EgoPose `tiny` on another backend against the CPU backend
//! (flex). The other device is `EXO2EGOPOSE_TEST_DEVICE` (a `--device` string: `wgpu`,
//! `libtorch`, `libtorch-cuda:0`, `cuda:0`), by default `wgpu` in a build with that feature and
//! `libtorch` otherwise. Where the machine has no GPU, wgpu runs on Mesa's software Vulkan
//! (lavapipe) and LibTorch on its CPU kernels: `scripts/backends-check.sh` sets up either and runs
//! this file:
//!
//! ```text
//! bash scripts/backends-check.sh wgpu       # or libtorch; with the backend ready:
//! cargo test -p train --features wgpu --test backends -- --test-threads=1
//! ```
//!
//! What is compared (docs/performance.md, "The GPU code path"):
//! - the training forward (forecast, validity logits), every loss term and every parameter's
//!   gradient, for one batch of the synthetic benchmark with the same weights on both backends;
//! - two optimiser steps through the trainer (`train.device` set to that device): the logged losses and the
//!   weights after them;
//! - a checkpoint written on one backend and evaluated on the other: the validation MPJPE the other
//!   backend's trainer logged.
//!
//! Tolerances are relative to each tensor's own scale (its largest magnitude): the two backends
//! sum in different orders in f32, so agreement to ~1e-6 of the scale per operation, compounded
//! over the backbone's depth, is what a correct kernel gives.
#![cfg(any(feature = "wgpu", feature = "libtorch", feature = "cuda"))]

use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor};
use hands::metrics::MetricsAccumulator;
use models::{Exo2EgoPoseConfig, Forecaster, MethodConfig};
use train::config::Layer;
use train::data::{Dims, FeatureSource, SplitData, open_benchmark};
use train::forecast::forecast_split;
use train::metrics_log::read_metrics;
use train::trainer::{Which, load_run_model, named_terms, resolve_experiment};

mod common;
use common::{benchmark, flat, param_values, train_quiet};

/// Forward outputs and loss terms: relative to the tensor's scale.
const FORWARD_TOL: f64 = 1e-4;
/// Gradients, which go through the whole backward: relative to each parameter gradient's scale.
const GRAD_TOL: f64 = 1e-3;
/// Weights after two AdamW steps at the `tiny` learning rate: absolute (seen: 6.5e-6 on lavapipe).
const WEIGHT_TOL: f64 = 5e-5;
/// A validation MPJPE (mm) recomputed on the other backend.
const MPJPE_TOL_MM: f64 = 1e-3;

/// The `--device` string of the backend under test.
fn other() -> String {
    std::env::var("EXO2EGOPOSE_TEST_DEVICE")
        .unwrap_or_else(|_| if cfg!(feature = "wgpu") { "wgpu" } else { "libtorch" }.to_string())
}

fn gpu() -> Device {
    let spec: train::device::DeviceSpec = other().parse().expect("EXO2EGOPOSE_TEST_DEVICE");
    spec.device().unwrap_or_else(|e| panic!("{e}"))
}

fn layers(device: &str) -> Vec<Layer> {
    let data = benchmark().join("data").display().to_string();
    [
        format!("data.benchmark={data:?}"),
        "data.features=\"on-the-fly\"".to_string(),
        "data.batch_size=4".to_string(),
        "model.dropout=0.0".to_string(),
        "train.max_steps=2".to_string(),
        "train.log_every=1".to_string(),
        format!("train.device={device:?}"),
    ]
    .into_iter()
    .map(Layer::Set)
    .collect()
}

/// max |a − b| / max(max |a|, floor).
fn rel_diff(a: &[f32], b: &[f32], floor: f64) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = a.iter().fold(0f64, |m, x| m.max(x.abs() as f64)).max(floor);
    let diff = a.iter().zip(b).fold(0f64, |m, (x, y)| m.max((*x as f64 - *y as f64).abs()));
    diff / scale
}

/// The gradient of every float parameter (`None` where the loss does not reach it).
struct Grads<'a>(&'a GradientsParams, Vec<(ParamId, Option<Vec<f32>>)>);
impl ModuleVisitor for Grads<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let g = self.0.get::<D>(param.id).map(flat);
        self.1.push((param.id, g));
    }
}

fn grads<M: Module>(m: &M, g: &GradientsParams) -> Vec<(ParamId, Option<Vec<f32>>)> {
    let mut v = Grads(g, Vec::new());
    m.visit(&mut v);
    v.1
}

#[test]
fn forward_loss_and_gradients_match_the_cpu() {
    let e = resolve_experiment::<Exo2EgoPoseConfig>("tiny", &layers("cpu")).expect("config").config;
    let bench = open_benchmark(&benchmark().join("data")).expect("bench");
    let source = FeatureSource::OnTheFly { seed: 0 };
    let data =
        SplitData::load(&bench, "train", &source, Dims::of(e.model.data_needs())).expect("train split");
    let windows = data.training_windows();
    assert!(windows.len() >= 4, "{} windows", windows.len());
    let hb = data.host_batch(&windows[..4]);

    let cpu = Device::flex().autodiff();
    cpu.seed(3);
    let model = e.model.init(&cpu).expect("init");
    let g = gpu().autodiff();
    let model_g = model.clone().fork(&g);

    let run = |m: &models::Exo2EgoPose, d: &Device| {
        let batch = hb.to_batch(d);
        let out = m.forward_train(&batch).expect("forward");
        let (pose, logits) = (flat(out.pose.clone()), flat(out.validity_logits.clone()));
        let aux = &out.aux;
        let features = [
            ("pose features (GLMM)", aux.pose_features.clone().map(flat)),
            ("exo video (DERM)", aux.exo_video.clone().map(flat)),
            ("exo frames (DERM)", aux.exo_frames.clone().map(flat)),
            ("ego frames (MAE head)", aux.ego_frames.clone().map(flat)),
        ];
        let rep = m.loss(&batch, &out).expect("loss");
        let v = rep.values();
        let gp = GradientsParams::from_grads(rep.total.backward(), m);
        (pose, logits, features, v, grads(m, &gp))
    };
    let (pose_c, logits_c, feat_c, v_c, g_c) = run(&model, &cpu);
    let (pose_g, logits_g, feat_g, v_g, g_g) = run(&model_g, &g);

    // At initialisation the forecast is the anchor (the heads start at zero), so the features
    // behind it are compared too.
    for ((name, a), (_, b)) in feat_c.iter().zip(&feat_g) {
        let (a, b) = (a.as_ref().expect(name), b.as_ref().expect(name));
        let d = rel_diff(a, b, 1e-6);
        println!("{name}: relative difference {d:.2e}");
        assert!(d < FORWARD_TOL, "{name} differs: {d:.2e}");
    }

    let d = rel_diff(&pose_c, &pose_g, 1e-3);
    println!("forecast: relative difference {d:.2e}");
    assert!(d < FORWARD_TOL, "forecast differs: {d:.2e}");
    let d = rel_diff(&logits_c, &logits_g, 1e-3);
    println!("validity logits: relative difference {d:.2e}");
    assert!(d < FORWARD_TOL, "validity logits differ: {d:.2e}");
    for ((name, a), (_, b)) in named_terms(&v_c).into_iter().zip(named_terms(&v_g)) {
        let d = (a - b).abs() / a.abs().max(1e-6);
        println!("{name}: cpu {a:.6e} device {b:.6e} relative difference {d:.2e}");
        assert!(d < FORWARD_TOL, "{name}: cpu {a} device {b}");
    }
    assert_eq!(g_c.len(), g_g.len());
    let (mut worst, mut reached) = (0f64, 0);
    for ((id, a), (_, b)) in g_c.iter().zip(&g_g) {
        match (a, b) {
            (Some(a), Some(b)) => {
                let d = rel_diff(a, b, 1e-8);
                assert!(d < GRAD_TOL, "gradient of parameter {id}: relative difference {d:.2e}");
                worst = worst.max(d);
                reached += 1;
            }
            (None, None) => {}
            _ => panic!("parameter {id} has a gradient on one backend only"),
        }
    }
    println!("gradients: {reached} parameters, worst relative difference {worst:.2e}");
    assert!(reached > 0);
}

fn train_run(device: &str) -> PathBuf {
    let run = benchmark().join("runs").join(device.replace(':', "-"));
    let config = resolve_experiment::<Exo2EgoPoseConfig>("tiny", &layers(device)).expect("config");
    let out = train_quiet(&run, config).unwrap_or_else(|e| panic!("train on {device}: {e}"));
    assert!(out.finished && out.global_step == 2, "{device}");
    run
}

fn logged(run: &Path, split: &str, key: &str) -> Vec<f64> {
    let recs = read_metrics(&run.join("metrics.jsonl")).expect("metrics");
    recs.iter().filter(|r| r.split == split).filter_map(|r| r.get(key)).collect()
}

/// The validation MPJPE of `run`'s last checkpoint, evaluated on `device`.
fn val_mpjpe_on(run: &Path, device: &Device) -> f64 {
    let rm = load_run_model::<Exo2EgoPoseConfig>(run, Which::Last, device).expect("load");
    let bench = open_benchmark(&benchmark().join("data")).expect("bench");
    let source = FeatureSource::OnTheFly { seed: 0 };
    let val = SplitData::load(&bench, "val", &source, Dims::of(rm.config.model.data_needs())).expect("val");
    let samples = forecast_split(&rm.model, &val, device, 64, 1).expect("forecast");
    let mut acc = MetricsAccumulator::new(rm.config.horizon());
    for s in &samples {
        acc.add_sample(s).expect("horizon");
    }
    acc.finish().mpjpe_mm.expect("mpjpe")
}

#[test]
fn trains_on_the_device_and_checkpoints_cross_backends() {
    let (rc, rg) = (train_run("cpu"), train_run(&other()));
    for key in ["loss", "loss_pose", "loss_validity"] {
        let (a, b) = (logged(&rc, "train", key), logged(&rg, "train", key));
        assert_eq!(a.len(), 2, "{key}");
        for (step, (x, y)) in a.iter().zip(&b).enumerate() {
            let d = (x - y).abs() / x.abs().max(1e-6);
            println!("step {} {key}: cpu {x:.6e} device {y:.6e} relative difference {d:.2e}", step + 1);
            assert!(d < FORWARD_TOL * 10.0, "step {} {key}: cpu {x} device {y}", step + 1);
        }
    }
    let cpu = Device::flex();
    let wc = param_values(&load_run_model::<Exo2EgoPoseConfig>(&rc, Which::Last, &cpu).expect("load").model);
    let wg = param_values(&load_run_model::<Exo2EgoPoseConfig>(&rg, Which::Last, &cpu).expect("load").model);
    let per: Vec<f64> = wc
        .iter()
        .zip(&wg)
        .map(|((_, a), (_, b))| a.iter().zip(b).fold(0f64, |m, (x, y)| m.max((*x as f64 - *y as f64).abs())))
        .collect();
    for (i, d) in per.iter().enumerate().filter(|(_, d)| **d > WEIGHT_TOL) {
        println!("parameter {i} ({} values): worst absolute difference {d:.2e}", wc[i].1.len());
    }
    let worst = per.iter().fold(0f64, |m, d| m.max(*d));
    println!("weights after two steps: worst absolute difference {worst:.2e}");
    assert!(worst < WEIGHT_TOL, "weights after two steps differ by {worst:.2e}");

    // Each checkpoint evaluated on the other backend gives the figure its own trainer logged.
    for (run, other, name) in [(&rg, cpu.clone(), "device run on cpu"), (&rc, gpu(), "cpu run on the device")]
    {
        let logged_mm = *logged(run, "val", "mpjpe_mm").last().expect("val mpjpe");
        let m = val_mpjpe_on(run, &other);
        println!("{name}: logged {logged_mm:.4} mm, recomputed {m:.4} mm");
        assert!((m - logged_mm).abs() < MPJPE_TOL_MM, "{name}: {m} vs logged {logged_mm}");
    }
}
