//! Data-parallel training on several devices through burn-train's multi-device step
//! (`burn_train::train::MultiDevicesTrainStep`, the engine of its `MultiDevice` strategy with the
//! optimiser on the main device).
//!
//! A step splits the host batch into one contiguous shard per device (sizes differ by at most
//! one, [`HostBatch::split`]). burn-train sends the model to one worker thread per device, which
//! forks it onto its device and runs [`Replica`]'s `TrainStep`: upload the shard, forward with the
//! auxiliary heads, the method's loss, backward. The main thread moves every shard's gradients to
//! the first device, sums them in shard order (burn-optim's `GradientsAccumulator`), clips and
//! steps AdamW there.
//!
//! Every loss term is a masked mean (`models::losses::masked_mean`: valid joints, real future
//! steps, exo frames present), so the shards' own means would weigh their entries differently
//! from the whole batch's. The workers' losses run inside `models::sharded::with_sharded_means`
//! with an [`Exchange`]: at each masked mean a shard posts its mask sum, waits for the others',
//! and divides by the whole batch's. The shards' terms and gradients then add up to the
//! one-device loss and gradient of the same global batch, for every method.
//!
//! Dropout: shard k reseeds the backend with a sub-seed of the step's seed (shard 0 with the
//! step's own seed), and the forwards, where the random draws happen, run one at a time, because
//! burn-flex keeps one random state for the whole process: runs stay reproducible. The losses
//! (which meet at the exchange) and the backwards run concurrently.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};

use burn::module::Module;
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::tensor::Device;
use burn_train::train::MultiDevicesTrainStep;
use burn_train::{InferenceStep, ItemLazy, TrainOutput, TrainStep};
use models::sharded::{ShardedMeans, with_sharded_means};
use models::{LossValues, Method};

use crate::data::HostBatch;
use crate::seeds::sub_seed;

use super::TrainError;

/// The forwards of all replicas run one at a time (see the module docs).
static FORWARD: Mutex<()> = Mutex::new(());

/// A method as a burn-train model: one shard's forward, loss and backward.
#[derive(Module, Debug)]
pub struct Replica<M> {
    /// The method.
    pub method: M,
}

/// The input of one worker.
pub struct ShardInput {
    /// Its shard of the batch.
    pub batch: HostBatch,
    /// Its index.
    pub shard: usize,
    /// The backend seed of its forward.
    pub seed: u64,
    /// Its worker's device (a method without parameters has no device of its own).
    pub device: Device,
    /// Where the shards meet at each masked mean.
    pub exchange: Arc<Exchange>,
}

/// What one worker reports.
pub struct ShardOutput {
    /// Its index.
    pub shard: usize,
    /// Its loss terms (its parts of the whole batch's), or the error of its forward or loss.
    pub values: Result<LossValues, String>,
    /// Whether the loss had a gradient (methods without parameters have none).
    pub tracked: bool,
}

impl ItemLazy for ShardOutput {
    fn sync(self) -> Result<Self, burn::tensor::ExecutionError> {
        Ok(self)
    }
}

impl<M: Method + 'static> TrainStep for Replica<M> {
    type Input = ShardInput;
    type Output = ShardOutput;

    fn step(&self, x: ShardInput) -> TrainOutput<ShardOutput> {
        let (shard, exchange) = (x.shard, Arc::clone(&x.exchange));
        // Whatever happens below, the other shards stop waiting for this one.
        let _done = Finished { exchange: &exchange, shard };
        let report = |values, tracked| ShardOutput { shard, values, tracked };
        let fail = |e: String| {
            let e = exchange.fail(format!("shard {shard} of the batch: {e}"));
            TrainOutput { grads: GradientsParams::new(), item: report(Err(e), false) }
        };
        let device = x.device;
        let (batch, out) = {
            let _one_at_a_time = FORWARD.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            device.seed(x.seed);
            let batch = x.batch.to_batch(&device);
            let out = self.method.forward_train(&batch);
            (batch, out)
        };
        let means: Arc<dyn ShardedMeans> =
            Arc::new(ShardMeans { exchange: Arc::clone(&exchange), shard, calls: AtomicUsize::new(0) });
        let rep = match out.and_then(|out| with_sharded_means(means, || self.method.loss(&batch, &out))) {
            Ok(r) => r,
            Err(e) => return fail(e.to_string()),
        };
        let values = rep.values();
        if let Some(e) = exchange.failure() {
            return TrainOutput { grads: GradientsParams::new(), item: report(Err(e), false) };
        }
        let tracked = rep.total.is_tracked();
        let grads = if tracked {
            GradientsParams::from_grads(rep.total.backward(), self)
        } else {
            GradientsParams::new()
        };
        TrainOutput { grads, item: report(Ok(values), tracked) }
    }
}

impl<M: Method + 'static> InferenceStep for Replica<M> {
    type Input = ShardInput;
    type Output = ShardOutput;

    fn step(&self, x: ShardInput) -> ShardOutput {
        let batch = x.batch.to_batch(&x.device);
        let values = self
            .method
            .forward_train(&batch)
            .and_then(|out| self.method.loss(&batch, &out))
            .map(|r| r.values())
            .map_err(|e| e.to_string());
        ShardOutput { shard: x.shard, values, tracked: false }
    }
}

/// Where the shards of one step meet at each masked mean of their losses: shard k posts its
/// mask sum of the i-th masked mean and receives the sum over all shards (added in shard order,
/// so the result does not depend on which thread came first).
pub struct Exchange {
    shards: usize,
    state: Mutex<ExchangeState>,
    wake: Condvar,
}

#[derive(Default)]
struct ExchangeState {
    /// Per masked mean, each shard's mask sum once posted.
    posted: Vec<Vec<Option<f64>>>,
    /// Per shard, the number of masked means it computed, once it has finished.
    finished: Vec<Option<usize>>,
    /// The first failure.
    failure: Option<String>,
}

impl Exchange {
    fn new(shards: usize) -> Self {
        Exchange {
            shards,
            state: Mutex::new(ExchangeState { finished: vec![None; shards], ..Default::default() }),
            wake: Condvar::new(),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, ExchangeState> {
        self.state.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Shard `shard`'s `call`-th mask sum is `local`: waits for every shard's and returns
    /// their sum.
    fn meet(&self, shard: usize, call: usize, local: f64) -> Result<f64, String> {
        let mut st = self.lock();
        while st.posted.len() <= call {
            st.posted.push(vec![None; self.shards]);
        }
        st.posted[call][shard] = Some(local);
        self.wake.notify_all();
        loop {
            if let Some(e) = &st.failure {
                return Err(e.clone());
            }
            if st.posted[call].iter().all(Option::is_some) {
                return Ok(st.posted[call].iter().flatten().sum());
            }
            if let Some(k) = (0..self.shards).find(|&k| st.finished[k].is_some_and(|n| n <= call)) {
                let e = format!(
                    "shard {k}'s loss computed {} masked means, shard {shard}'s more",
                    st.finished[k].unwrap_or(0)
                );
                st.failure = Some(e.clone());
                self.wake.notify_all();
                return Err(e);
            }
            st = self.wake.wait(st).unwrap_or_else(std::sync::PoisonError::into_inner);
        }
    }

    /// Records a shard's failure (unless one came first) and wakes the waiting shards; returns
    /// the failure that stands.
    fn fail(&self, e: String) -> String {
        let mut st = self.lock();
        let e = st.failure.get_or_insert(e).clone();
        self.wake.notify_all();
        e
    }

    /// The first failure of any shard.
    fn failure(&self) -> Option<String> {
        self.lock().failure.clone()
    }
}

/// Marks a shard finished when its step ends, however it ends.
struct Finished<'a> {
    exchange: &'a Exchange,
    shard: usize,
}

impl Drop for Finished<'_> {
    fn drop(&mut self) {
        let mut st = self.exchange.lock();
        let calls = st.posted.iter().filter(|c| c[self.shard].is_some()).count();
        st.finished[self.shard] = Some(calls);
        self.exchange.wake.notify_all();
    }
}

/// One shard's side of the exchange, counting its masked means.
struct ShardMeans {
    exchange: Arc<Exchange>,
    shard: usize,
    calls: AtomicUsize,
}

impl ShardedMeans for ShardMeans {
    fn global(&self, local: f64) -> Result<f64, String> {
        self.exchange.meet(self.shard, self.calls.fetch_add(1, Ordering::Relaxed), local)
    }
}

/// One shard for one worker: burn-train's step reads one item from each device's loader.
struct OneShard(Option<ShardInput>);

impl Iterator for OneShard {
    type Item = Result<ShardInput, burn::data::dataset::DatasetError>;
    fn next(&mut self) -> Option<Self::Item> {
        self.0.take().map(Ok)
    }
}

impl burn::data::dataloader::DataLoaderIterator<ShardInput> for OneShard {
    fn progress(&self) -> burn::data::dataloader::Progress {
        burn::data::dataloader::Progress::new(usize::from(self.0.is_none()), 1, None)
    }
}

/// The gradients of one data-parallel step, summed on the main device.
pub struct ParallelGrads {
    /// The whole batch's gradient (the sum of the shards'), on the first device; `None` when
    /// the loss has no gradient.
    pub grads: Option<GradientsParams>,
    /// The whole batch's loss terms (the sums of the shards').
    pub values: LossValues,
}

/// The multi-device step of a run (one worker thread per device).
pub struct DataParallel<M: Method + 'static> {
    devices: Vec<Device>,
    step: MultiDevicesTrainStep<Replica<M>>,
}

impl<M: Method + 'static> DataParallel<M> {
    /// Workers on `devices` (autodiff devices; the first is the main device).
    pub fn new(devices: Vec<Device>) -> Self {
        let step = MultiDevicesTrainStep::new(&devices);
        DataParallel { devices, step }
    }

    /// Forward, loss and backward of `hb` split over the devices; `seed` is the step's backend
    /// seed. `model` is on the main device and is not changed.
    pub fn grads(&self, model: &M, hb: &HostBatch, seed: u64) -> Result<ParallelGrads, TrainError> {
        let shards = hb.split(self.devices.len());
        let exchange = Arc::new(Exchange::new(shards.len()));
        let mut loaders: Vec<Box<dyn burn::data::dataloader::DataLoaderIterator<ShardInput>>> = shards
            .into_iter()
            .enumerate()
            .map(|(k, batch)| {
                let seed = if k == 0 { seed } else { sub_seed(seed, "shard", k as u64) };
                let (exchange, device) = (Arc::clone(&exchange), self.devices[k].clone());
                Box::new(OneShard(Some(ShardInput { batch, shard: k, seed, device, exchange })))
                    as Box<dyn burn::data::dataloader::DataLoaderIterator<ShardInput>>
            })
            .collect();
        // A batch smaller than the device list leaves the last workers without a shard.
        while loaders.len() < self.devices.len() {
            loaders.push(Box::new(OneShard(None)));
        }
        let replica = Replica { method: model.clone() };
        let (items, _) = self
            .step
            .step(&mut loaders, &replica)
            .map_err(|e| TrainError::Parallel { message: e.to_string() })?;
        let mut items: Vec<TrainOutput<ShardOutput>> = items.into_iter().map(|o| o.output).collect();
        items.sort_by_key(|o| o.item.shard);
        if let Some(message) = exchange.failure() {
            return Err(TrainError::Parallel { message });
        }
        let mut acc = GradientsAccumulator::<Replica<M>>::new();
        let mut values = LossValues::default();
        let mut tracked = false;
        for o in items {
            values += o.item.values.map_err(|message| TrainError::Parallel { message })?;
            tracked |= o.item.tracked;
            if o.item.tracked {
                acc.accumulate(&replica, o.grads.to_device(&self.devices[0], &replica));
            }
        }
        let grads = tracked.then(|| acc.grads());
        Ok(ParallelGrads { grads, values })
    }
}

#[cfg(test)]
mod tests {
    use burn::module::{ModuleVisitor, Param};
    use burn::tensor::Tensor;
    use models::{Exo2EgoPoseConfig, Forecaster, MethodConfig};

    use super::*;
    use crate::data::{Dims, FeatureSource, SplitData, open_benchmark};
    use crate::trainer::named_terms;

    /// The largest gradient difference relative to the largest gradient, over every parameter;
    /// a parameter must have a gradient in both or in neither.
    struct Compare<'a> {
        a: &'a GradientsParams,
        b: &'a GradientsParams,
        max_diff: f64,
        max_abs: f64,
        with_grad: usize,
    }

    impl ModuleVisitor for Compare<'_> {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            let (ga, gb) = (self.a.get::<D>(p.id), self.b.get::<D>(p.id));
            assert_eq!(ga.is_some(), gb.is_some(), "parameter {:?}: a gradient on one side only", p.id);
            if let (Some(ga), Some(gb)) = (ga, gb) {
                let (va, vb) = (
                    ga.into_data().try_to_vec::<f32>().expect("f32"),
                    gb.into_data().try_to_vec::<f32>().expect("f32"),
                );
                for (x, y) in va.iter().zip(&vb) {
                    self.max_diff = self.max_diff.max(f64::from((x - y).abs()));
                    self.max_abs = self.max_abs.max(f64::from(x.abs()));
                }
                self.with_grad += 1;
            }
        }
    }

    fn compare<M: Module>(m: &M, a: &GradientsParams, b: &GradientsParams) -> (f64, usize) {
        let mut c = Compare { a, b, max_diff: 0.0, max_abs: 0.0, with_grad: 0 };
        m.visit(&mut c);
        assert!(c.max_abs > 0.0, "all gradients are zero");
        (c.max_diff / c.max_abs, c.with_grad)
    }

    /// A synthetic benchmark of `episodes` 32 px episodes in a temporary directory (removed by the
    /// caller) and its training split, read for `cfg`.
    fn split_data(
        name: &str,
        episodes: usize,
        seed: u64,
        cfg: &Exo2EgoPoseConfig,
    ) -> (std::path::PathBuf, SplitData) {
        let dir = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let synth = datasets::synth::SynthConfig { episodes, seed, image_size: 32, ..Default::default() };
        datasets::synth::generate(&dir, &synth, &|_, _| {}).expect("synth");
        let bench = open_benchmark(&dir).expect("bench");
        let data = SplitData::load(
            &bench,
            "train",
            &FeatureSource::OnTheFly { seed: 0 },
            Dims::of(cfg.data_needs()),
        )
        .expect("load");
        (dir, data)
    }

    /// A shard that stops before a masked mean the others wait at releases them with an error
    /// naming it, instead of leaving them waiting; sums come back in shard order.
    #[test]
    fn the_exchange_sums_in_shard_order_and_releases_on_failure() {
        let ex = Arc::new(Exchange::new(2));
        let other = {
            let ex = Arc::clone(&ex);
            std::thread::spawn(move || ex.meet(1, 0, 2.5))
        };
        assert_eq!(ex.meet(0, 0, 4.0), Ok(6.5));
        assert_eq!(other.join().expect("thread"), Ok(6.5));
        let waiting = {
            let ex = Arc::clone(&ex);
            std::thread::spawn(move || ex.meet(0, 1, 1.0))
        };
        drop(Finished { exchange: &ex, shard: 1 });
        let e = waiting.join().expect("thread").expect_err("shard 1 stopped after one masked mean");
        assert!(e.contains("shard 1's loss computed 1 masked means"), "{e}");
        assert_eq!(ex.failure().as_deref(), Some(e.as_str()));
        let ex = Exchange::new(2);
        ex.fail("shard 0 of the batch: a shape error".into());
        assert_eq!(ex.meet(1, 0, 1.0), Err("shard 0 of the batch: a shape error".into()));
    }

    /// Two CPU workers (burn-train's multi-device step on two flex devices) give the one-device
    /// gradient and loss terms of the same global batch, on batches as they come (partly valid
    /// joints, windows at episode ends): 1 window (the second worker idle), 5 (shards of 3 and 2)
    /// and 16 (8 and 8).
    #[test]
    fn two_cpu_workers_give_the_one_device_gradient() {
        let mut cfg = Exo2EgoPoseConfig::tiny();
        cfg.dropout = 0.0;
        let (dir, data) = split_data("parallel", 3, 5, &cfg);
        let windows = data.training_windows();
        let device = Device::flex().autodiff();
        device.seed(1);
        let model = cfg.init(&device).expect("init");
        let dp = DataParallel::<models::Exo2EgoPose>::new(vec![device.clone(), device.clone()]);
        let replica = Replica { method: model.clone() };
        for n in [1, 5, 16] {
            let picked: Vec<_> = windows.iter().step_by(windows.len() / n).take(n).copied().collect();
            let hb = data.host_batch(&picked);
            device.seed(7);
            let batch = hb.to_batch(&device);
            let min = |t: &Tensor<4>| t.clone().min().into_scalar::<f32>();
            assert_eq!(min(&batch.targets.future_valid), 0.0, "every joint is valid");
            let out = model.forward_train(&batch).expect("forward");
            let rep = model.loss(&batch, &out).expect("loss");
            let v1 = rep.values();
            let g1 = GradientsParams::from_grads(rep.total.backward(), &model);

            let pg = dp.grads(&model, &hb, 7).expect("parallel step");
            let (rel, params) = compare(&replica, &g1, &pg.grads.expect("gradients"));
            assert!(params > 50, "only {params} parameters have gradients");
            assert!(rel < 1e-5, "{n} windows: gradients differ by {rel:.2e} of the largest");
            let v2 = pg.values;
            for ((name, a), (_, b)) in named_terms(&v1).into_iter().zip(named_terms(&v2)) {
                assert!(
                    (a - b).abs() <= 1e-5 * a.abs().max(1e-9),
                    "{n} windows, {name}: {a} on one device, {b} on two"
                );
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A batch splits into contiguous shards of sizes differing by at most one, which join back
    /// to the batch.
    #[test]
    fn split_keeps_every_window_once() {
        let (dir, data) = split_data("split", 2, 1, &Exo2EgoPoseConfig::tiny());
        let w: Vec<_> = data.training_windows().into_iter().take(7).collect();
        let hb = data.host_batch(&w);
        let parts = hb.split(3);
        assert_eq!(parts.iter().map(|p| p.batch).collect::<Vec<_>>(), vec![3, 2, 2]);
        let labels: Vec<String> = parts.iter().flat_map(|p| p.labels.clone()).collect();
        assert_eq!(labels, hb.labels);
        for (k, p) in parts.iter().enumerate() {
            let start: usize = parts[..k].iter().map(|q| q.batch).sum();
            assert_eq!(*p, hb.slice(start..start + p.batch));
            assert_eq!(
                *p,
                data.host_batch(&w[start..start + p.batch]),
                "shard {k} is not its windows' batch"
            );
        }
        assert_eq!(hb.split(10).len(), 7);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
