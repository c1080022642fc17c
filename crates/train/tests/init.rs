//! The trainer's initial weights come from the init seed alone: `materialise` draws every lazily
//! initialised parameter at once, so what the device's generator holds afterwards (the first
//! step's dropout seed, another test) cannot shift them (docs/training.md, "Initial weights").
//! One test per binary: the generator is shared by the process's threads.

use burn::module::Module;
use burn::tensor::Device;
use models::Exo2EgoPoseConfig;
use train::trainer::setup::materialise;

mod common;

fn values<M: Module>(m: &M) -> Vec<Vec<f32>> {
    common::param_values(m).into_iter().map(|(_, v)| v).collect()
}

#[test]
fn materialised_weights_depend_on_the_init_seed_only() {
    let d = Device::flex().autodiff();
    let cfg = Exo2EgoPoseConfig::tiny();
    let drawn = |reseed: Option<u64>, draw: bool| {
        d.seed(1);
        let m = cfg.init(&d).expect("init");
        let m = if draw { materialise(m) } else { m };
        if let Some(s) = reseed {
            d.seed(s);
        }
        values(&m)
    };
    let reference = drawn(None, true);
    assert_eq!(drawn(Some(2), true), reference, "reseeding after materialise moved the weights");
    assert_eq!(drawn(Some(3), true), reference);
    // Without it, burn draws at first use: the later seed decides (the rule this replaces).
    assert_ne!(drawn(Some(2), false), reference);
}
