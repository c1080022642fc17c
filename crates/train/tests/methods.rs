//! Every method through the one trainer code path (`train::trainer::train`): one optimiser step
//! of Exo2EgoPose `tiny`, and the parameterless baselines, whose "step" computes and logs their
//! loss without an update, then the validation of the schedule's end, the checkpoints, and the
//! method loaded back from its run directory for evaluation.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::tensor::Device;
use hands::metrics::MetricsAccumulator;
use models::methods::{ConstantPoseConfig, ConstantVelocityConfig, RandomUniformConfig};
use models::{Exo2EgoPoseConfig, MethodConfig};
use train::config::Layer;
use train::data::{Dims, FeatureSource, SplitData, open_benchmark};
use train::forecast::forecast_split;
use train::metrics_log::read_metrics;
use train::trainer::{Which, load_run_model, parse_experiment, resolve_experiment};

mod common;
use common::{benchmark, train_quiet};

/// Trains one step of method `C` (`tiny` recipe, batch 2, features computed on the fly) and
/// returns the run directory.
fn train_one_step<C: MethodConfig>() -> PathBuf {
    let root = benchmark();
    let run = root.join("runs").join(C::NAME);
    let data = root.join("data").display().to_string();
    let layers: Vec<Layer> = [
        format!("data.benchmark={data:?}"),
        "data.features=\"on-the-fly\"".to_string(),
        "data.batch_size=2".to_string(),
        "train.max_steps=1".to_string(),
        "train.log_every=1".to_string(),
    ]
    .into_iter()
    .map(Layer::Set)
    .collect();
    let config = resolve_experiment::<C>("tiny", &layers).expect("config");
    assert_eq!(config.config.method, C::NAME);
    let out = train_quiet(&run, config).expect("train");
    assert_eq!(out.global_step, 1, "{}", C::NAME);
    assert!(out.finished, "{}", C::NAME);
    let val = out.last_val.expect("validation at the end of the schedule");
    assert!(val.samples > 0 && val.mpjpe_mm.is_some_and(f64::is_finite), "{}: {val:?}", C::NAME);
    // One train record with a finite loss, one validation record, both checkpoints.
    let recs = read_metrics(&run.join("metrics.jsonl")).expect("metrics");
    let train_rec = recs.iter().find(|r| r.split == "train").expect("train record");
    assert!(train_rec.get("loss").is_some_and(f64::is_finite), "{}", C::NAME);
    assert!(recs.iter().any(|r| r.split == "val"), "{}", C::NAME);
    assert!(run.join("checkpoints/last/state.json").is_file());
    assert!(run.join("checkpoints/best/state.json").is_file());
    run
}

/// Loads the run's method and evaluates it on `val`: the same scores as the trainer's validation.
fn evaluate_loaded<C: MethodConfig>(run: &Path) -> f64 {
    let device = Device::flex();
    let rm = load_run_model::<C>(run, Which::Last, &device).expect("load");
    let bench = open_benchmark(&benchmark().join("data")).expect("bench");
    let source = FeatureSource::OnTheFly { seed: 0 };
    let val = SplitData::load(&bench, "val", &source, Dims::of(rm.config.model.data_needs())).expect("val");
    let samples = forecast_split(&rm.model, &val, &device, 64, 1).expect("forecast");
    let mut acc = MetricsAccumulator::new(rm.config.horizon());
    for s in &samples {
        acc.add_sample(s).expect("horizon");
    }
    acc.finish().mpjpe_mm.expect("mpjpe")
}

fn val_mpjpe(run: &Path) -> f64 {
    let recs = read_metrics(&run.join("metrics.jsonl")).expect("metrics");
    recs.iter().rev().find(|r| r.split == "val").and_then(|r| r.get("mpjpe_mm")).expect("val mpjpe")
}

#[test]
fn exo2egopose_trains_one_step_and_reloads() {
    let run = train_one_step::<Exo2EgoPoseConfig>();
    let rm = load_run_model::<Exo2EgoPoseConfig>(&run, Which::Last, &Device::flex()).expect("load");
    assert!(rm.model.num_params() > 0);
    assert_eq!(rm.step, 1);
    // The reloaded weights give the trainer's validation figure.
    let m = evaluate_loaded::<Exo2EgoPoseConfig>(&run);
    assert!((m - val_mpjpe(&run)).abs() < 1e-3, "{m} vs {}", val_mpjpe(&run));
    // A run written before `model.positions` existed reads with its preset's value (the
    // behaviour of the code that wrote it), one written before `model.exo_input_scale` with the
    // value of `train::trainer::ADDED_KEYS` ("raw", the code before it); a misspelt key is still refused.
    let text = std::fs::read_to_string(run.join("config.toml")).expect("config.toml");
    assert!(text.contains("exo_input_scale = \"standardised\""), "{text}");
    let older: String =
        text.lines().filter(|l| !l.starts_with("positions = ")).map(|l| format!("{l}\n")).collect();
    assert_ne!(older, text);
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("config.toml");
    std::fs::write(&path, &older).expect("write");
    let read = parse_experiment::<Exo2EgoPoseConfig>(&older, &path).expect("an older run's config");
    assert_eq!(read.model, rm.config.model);
    let oldest: String =
        older.lines().filter(|l| !l.starts_with("exo_input_scale = ")).map(|l| format!("{l}\n")).collect();
    assert_ne!(oldest, older);
    std::fs::write(&path, &oldest).expect("write");
    let read = parse_experiment::<Exo2EgoPoseConfig>(&oldest, &path).expect("an older run's config");
    assert_eq!(read.model.exo_input_scale, models::ExoScale::Raw);
    assert_eq!(
        Exo2EgoPoseConfig { exo_input_scale: models::ExoScale::Standardised, ..read.model },
        rm.config.model
    );
    let typo = older.replace("pose_window = ", "pose_windw = ");
    std::fs::write(&path, &typo).expect("write");
    let e = parse_experiment::<Exo2EgoPoseConfig>(&typo, &path).expect_err("misspelt key");
    assert!(e.to_string().contains("pose_window"), "{e}");
}

#[test]
fn parameterless_baselines_go_through_the_same_trainer() {
    for run in [train_one_step::<ConstantPoseConfig>(), train_one_step::<ConstantVelocityConfig>()] {
        let m = evaluate_from(&run);
        assert!((m - val_mpjpe(&run)).abs() < 1e-9, "{}: {m} vs {}", run.display(), val_mpjpe(&run));
    }
}

fn evaluate_from(run: &Path) -> f64 {
    if run.ends_with(ConstantPoseConfig::NAME) {
        evaluate_loaded::<ConstantPoseConfig>(run)
    } else {
        evaluate_loaded::<ConstantVelocityConfig>(run)
    }
}

#[test]
fn random_fits_the_training_range_before_its_step() {
    let run = train_one_step::<RandomUniformConfig>();
    let rm = load_run_model::<RandomUniformConfig>(&run, Which::Last, &Device::flex()).expect("load");
    let (lo, hi) = rm.model.bounds().expect("bounds");
    let bench = open_benchmark(&benchmark().join("data")).expect("bench");
    let train = SplitData::load(
        &bench,
        "train",
        &FeatureSource::OnTheFly { seed: 0 },
        Dims::of(rm.config.model.data_needs()),
    )
    .expect("train split");
    let stats = train.train_stats();
    assert_eq!((lo, hi), (stats.joints_min_m, stats.joints_max_m));
    assert!(lo.iter().zip(&hi).all(|(a, b)| a < b), "{lo:?} {hi:?}");
}

/// One step of every comparison method of Table 1 through the same trainer, each reloaded from
/// its run directory with the trainer's validation figure (for AR-VRM this includes its
/// retrieval bank, fitted before the step and kept in the checkpoint).
#[test]
fn comparison_methods_train_one_step_and_reload() {
    use models::methods::{ArVrmConfig, GcbcConfig, Gr1Config, HulcConfig, McilConfig, UsstConfig};
    fn check<C: MethodConfig>() {
        let run = train_one_step::<C>();
        let m = evaluate_loaded::<C>(&run);
        assert!((m - val_mpjpe(&run)).abs() < 1e-3, "{}: {m} vs {}", C::NAME, val_mpjpe(&run));
        let recs = read_metrics(&run.join("metrics.jsonl")).expect("metrics");
        let rec = recs.iter().find(|r| r.split == "train").expect("train record");
        let method_term = rec.get("loss_method").expect("loss_method logged");
        let own_term = matches!(C::NAME, "usst" | "mcil" | "hulc");
        assert_eq!(method_term > 0.0, own_term, "{}: loss_method {method_term}", C::NAME);
    }
    check::<UsstConfig>();
    check::<GcbcConfig>();
    check::<McilConfig>();
    check::<HulcConfig>();
    check::<Gr1Config>();
    check::<ArVrmConfig>();
}
