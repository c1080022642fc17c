//! Helpers the trainer's integration tests share.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::tensor::Tensor;

/// A 4-episode 32 px synthetic benchmark (seed 5) under `DIR/data`, made once per test binary.
pub fn benchmark() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let name = format!("{}-{}", env!("CARGO_CRATE_NAME"), std::process::id());
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = datasets::synth::SynthConfig { episodes: 4, seed: 5, image_size: 32, ..Default::default() };
        datasets::synth::generate(&dir.join("data"), &cfg, &|_, _| {}).expect("synth");
        dir
    })
}

/// Trains `config` into `run` with the progress display off.
pub fn train_quiet<C: models::MethodConfig>(
    run: &Path,
    config: train::config::Resolved<train::trainer::Experiment<C>>,
) -> Result<train::trainer::TrainOutcome, train::trainer::TrainError> {
    train::trainer::train(&train::trainer::TrainOptions {
        run: run.to_path_buf(),
        config: Some(config),
        resume: false,
        progress: train::progress::ProgressMode::Quiet,
        stop_after_steps: None,
    })
}

/// The values of a tensor, flattened, as f32.
pub fn flat<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.flatten::<1>(0, D - 1).into_data().convert::<f32>().try_into_vec::<f32>().expect("f32")
}

/// Every float parameter of `m` in visit order: its id and its values.
pub fn param_values<M: Module>(m: &M) -> Vec<(ParamId, Vec<f32>)> {
    #[derive(Default)]
    struct Params(Vec<(ParamId, Vec<f32>)>);
    impl ModuleVisitor for Params {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0.push((param.id, flat(param.val())));
        }
    }
    let mut p = Params::default();
    m.visit(&mut p);
    p.0
}
