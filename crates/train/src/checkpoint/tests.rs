//! Bit-exact resume of a small self-contained burn module: an uninterrupted run against one that
//! stops after k steps, saves, loads into freshly built objects and continues.

use super::*;
use crate::schedule::LrSchedule;
use crate::seeds::{EpochOrder, SeedPlan};
use burn::nn::{Dropout, DropoutConfig, Linear, LinearConfig};
use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::activation::relu;
use burn::tensor::{Device, TensorData};

/// burn's backend RNG (`Device::seed`) is process-wide: tests that train and compare weights bit for
/// bit must not interleave their seeded draws with another test's, so they take this lock.
static RNG_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn rng_lock() -> std::sync::MutexGuard<'static, ()> {
    RNG_LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

#[derive(Module, Debug)]
struct Mlp {
    fc1: Linear,
    drop: Dropout,
    fc2: Linear,
}

impl Mlp {
    fn new(device: &Device, hidden: usize) -> Self {
        Mlp {
            fc1: LinearConfig::new(4, hidden).init(device),
            drop: DropoutConfig::new(0.2).init(),
            fc2: LinearConfig::new(hidden, 2).init(device),
        }
    }

    /// `[batch, 4]` → `[batch, 2]`.
    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.fc2.forward(self.drop.forward(relu(self.fc1.forward(x))))
    }
}

const N: usize = 24;
const BATCH: usize = 6; // 4 steps per epoch
const EPOCHS: usize = 2;

fn row(i: usize) -> ([f32; 4], [f32; 2]) {
    let a = i as f32 / N as f32;
    ([a, 1.0 - a, a * a, (3.0 * a).sin()], [2.0 * a - 0.5, (a * 5.0).cos()])
}

fn optimizer() -> ModuleOptimizer {
    AdamWConfig::new()
        .with_weight_decay(1e-2)
        .with_grad_clipping(Some(GradientClippingConfig::Norm(1.0)))
        .init()
}

fn schedule() -> LrSchedule {
    LrSchedule { peak: 1e-2, final_lr: 1e-3, warmup_steps: 2, total_steps: EPOCHS * N / BATCH }
}

/// Runs up to `max_steps` more steps from `progress`, the way the trainer will.
fn train(
    mut model: Mlp,
    opt: &mut ModuleOptimizer,
    progress: &mut TrainProgress,
    max_steps: usize,
    device: &Device,
) -> Mlp {
    let plan = SeedPlan::new(progress.seed);
    let sched = schedule();
    let mut done = 0;
    while progress.epoch < EPOCHS {
        let order = EpochOrder::new(&plan, progress.epoch, N, BATCH, false);
        for batch in order.batches_from(progress.step_in_epoch) {
            if done == max_steps {
                return model;
            }
            device.seed(plan.dropout(progress.global_step));
            let (xs, ys): (Vec<[f32; 4]>, Vec<[f32; 2]>) = batch.iter().map(|&i| row(i)).unzip();
            let x = Tensor::<2>::from_data(TensorData::new(xs.concat(), [batch.len(), 4]), device);
            let y = Tensor::<2>::from_data(TensorData::new(ys.concat(), [batch.len(), 2]), device);
            let loss = (model.forward(x) - y).powi_scalar(2).mean();
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = opt.step(sched.lr(progress.global_step), model, grads);
            progress.global_step += 1;
            progress.step_in_epoch += 1;
            done += 1;
        }
        progress.epoch += 1;
        progress.step_in_epoch = 0;
    }
    model
}

#[derive(Default)]
struct Bits(Vec<Vec<u32>>);
impl ModuleVisitor for Bits {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let v: Vec<f32> = param.val().into_data().try_to_vec().expect("f32 data");
        self.0.push(v.into_iter().map(f32::to_bits).collect());
    }
}

fn bits(m: &Mlp) -> Vec<Vec<u32>> {
    let mut b = Bits::default();
    m.visit(&mut b);
    b.0
}

fn fresh(device: &Device, seed: u64) -> Mlp {
    device.seed(seed);
    Mlp::new(device, 8)
}

struct Setup {
    device: Device,
    reference: Vec<Vec<u32>>,
    dir: tempfile::TempDir,
}

/// The uninterrupted run, and a run interrupted after `k` steps with its checkpoint saved.
fn setup(k: usize) -> Setup {
    let device = Device::flex().autodiff();
    let seed = 5;
    let plan = SeedPlan::new(seed);
    let mut opt = optimizer();
    let mut p = TrainProgress::start(seed);
    let full = train(fresh(&device, plan.init()), &mut opt, &mut p, usize::MAX, &device);
    assert_eq!(p.global_step, EPOCHS * N / BATCH);

    let mut opt = optimizer();
    let mut p = TrainProgress::start(seed);
    let part = train(fresh(&device, plan.init()), &mut opt, &mut p, k, &device);
    assert_eq!(p.global_step, k);
    let dir = tempfile::tempdir().expect("tempdir");
    save_checkpoint(&dir.path().join("last"), &part, &opt, &SafetensorsWeights, &p, "seed = 5\n")
        .expect("save");
    Setup { device, reference: bits(&full), dir }
}

fn finish(s: &Setup, model: Mlp, mut opt: ModuleOptimizer, mut p: TrainProgress) -> Vec<Vec<u32>> {
    let m = train(model, &mut opt, &mut p, usize::MAX, &s.device);
    assert_eq!(p.global_step, EPOCHS * N / BATCH);
    bits(&m)
}

#[test]
fn resume_mid_epoch_is_bit_exact() {
    let _rng = rng_lock();
    let s = setup(5); // epoch 1, one batch in
    // Fresh objects, built from another seed: everything must come from the checkpoint.
    let loaded =
        load_checkpoint(&s.dir.path().join("last"), fresh(&s.device, 999), optimizer(), &SafetensorsWeights)
            .expect("load");
    assert_eq!(
        (loaded.progress.epoch, loaded.progress.step_in_epoch, loaded.progress.global_step),
        (1, 1, 5)
    );
    assert_eq!(loaded.config_toml, "seed = 5\n");
    let got = finish(&s, loaded.model, loaded.optimizer, loaded.progress);
    assert_eq!(got, s.reference);
}

#[test]
fn resume_at_an_epoch_boundary_is_bit_exact() {
    let _rng = rng_lock();
    let s = setup(4);
    let loaded =
        load_checkpoint(&s.dir.path().join("last"), fresh(&s.device, 1), optimizer(), &SafetensorsWeights)
            .expect("load");
    // The interrupted run finished epoch 0 (4 batches) and stopped before epoch 1's first.
    assert_eq!(
        (loaded.progress.epoch, loaded.progress.step_in_epoch, loaded.progress.global_step),
        (1, 0, 4)
    );
    assert_eq!(finish(&s, loaded.model, loaded.optimizer, loaded.progress), s.reference);
}

/// The comparison above can fail: dropping the optimiser state changes the result.
#[test]
fn resume_without_optimizer_state_differs() {
    let _rng = rng_lock();
    let s = setup(5);
    let loaded =
        load_checkpoint(&s.dir.path().join("last"), fresh(&s.device, 1), optimizer(), &SafetensorsWeights)
            .expect("load");
    let got = finish(&s, loaded.model, optimizer(), loaded.progress);
    assert_ne!(got, s.reference);
}

/// Why the parameter table exists: without restoring ids, burn's optimiser state (keyed by
/// `ParamId`) silently does not apply to a model loaded from safetensors.
#[test]
fn resume_without_restoring_param_ids_differs() {
    let _rng = rng_lock();
    let s = setup(5);
    let dir = s.dir.path().join("last");
    let state = read_checkpoint_state(&dir).expect("state");
    let model = WeightsIo::<Mlp>::load(&SafetensorsWeights, fresh(&s.device, 1), &dir.join(MODEL_FILE))
        .expect("weights");
    let bytes = std::fs::read(dir.join(OPTIM_FILE)).expect("read");
    let opt = optimizer().from_bytes(Bytes::from_bytes_vec(bytes)).expect("optim");
    assert_ne!(finish(&s, model, opt, state.progress), s.reference);
}

#[test]
fn a_corrupted_file_is_detected() {
    let _rng = rng_lock();
    let s = setup(2);
    let dir = s.dir.path().join("last");
    let p = dir.join(OPTIM_FILE);
    let mut b = std::fs::read(&p).expect("read");
    let n = b.len() / 2;
    b[n] ^= 0x40;
    std::fs::write(&p, b).expect("write");
    let e =
        load_checkpoint(&dir, fresh(&s.device, 1), optimizer(), &SafetensorsWeights).err().expect("corrupt");
    assert!(matches!(e, CheckpointError::Hash { .. }), "{e}");
}

#[test]
fn a_model_of_another_shape_is_rejected() {
    let _rng = rng_lock();
    let s = setup(2);
    let other = Mlp::new(&s.device, 16);
    assert!(load_checkpoint(&s.dir.path().join("last"), other, optimizer(), &SafetensorsWeights).is_err());
    let table = param_table(&fresh(&s.device, 1));
    let e = restore_param_ids(Mlp::new(&s.device, 16), &table, Path::new("x")).expect_err("mismatch");
    assert!(e.to_string().contains("shape [4, 16]"), "{e}");
}

#[test]
fn saving_again_replaces_and_an_interrupted_swap_recovers() {
    let _rng = rng_lock();
    let s = setup(2);
    let last = s.dir.path().join("last");
    let mut p = TrainProgress::start(5);
    p.global_step = 77;
    let m = fresh(&s.device, 3);
    save_checkpoint(&last, &m, &optimizer(), &SafetensorsWeights, &p, "seed = 5\n").expect("save");
    assert_eq!(read_checkpoint_state(&last).expect("state").progress.global_step, 77);
    copy_checkpoint(&last, &s.dir.path().join("best")).expect("copy");
    assert_eq!(read_checkpoint_state(&s.dir.path().join("best")).expect("state").progress.global_step, 77);
    // A crash between the two renames of a swap: only `last.old` exists.
    std::fs::rename(&last, s.dir.path().join("last.old")).expect("rename");
    let loaded =
        load_checkpoint(&last, fresh(&s.device, 1), optimizer(), &SafetensorsWeights).expect("recovered");
    assert_eq!(loaded.progress.global_step, 77);
    assert_eq!(bits(&loaded.model), bits(&m));
    let names: Vec<String> = std::fs::read_dir(s.dir.path())
        .expect("ls")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !util::fsio::is_temp_name(n)), "{names:?}");
}

#[test]
fn missing_checkpoint_is_reported() {
    let _rng = rng_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let e = read_checkpoint_state(&dir.path().join("last")).expect_err("missing");
    assert!(matches!(e, CheckpointError::Missing { .. }));
}
