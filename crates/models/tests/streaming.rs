//! The streaming forecaster equals the full-window forward at every frame of an episode, through
//! the growing window and after it slides (`tiny` preset with perturbed weights, CPU).

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{Device, Distribution, Tensor, TensorData};
use models::streaming::{StepKind, Stream};
use models::{Exo2EgoPoseConfig, Forecaster, Inputs};

/// Adds N(0, 0.05) to every float parameter, so that the zero-initialised output layers matter.
struct Perturb;

impl ModuleMapper for Perturb {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        param.map(|t| t.clone() + t.random_like(Distribution::Normal(0.0, 0.05)))
    }
}

/// Per-frame inputs of an episode of `n` frames: features, and a drifting pose with gaps (every
/// fifth joint invalid at odd frames, the left hand unseen for the first 4 frames).
struct Episode {
    text: Tensor<3>,
    mae: Tensor<4>,
    dino: Tensor<4>,
    pose: Tensor<4>,
    valid: Tensor<3>,
}

fn episode(cfg: &Exo2EgoPoseConfig, n: usize, dev: &Device) -> Episode {
    let normal = Distribution::Normal(0.0, 1.0);
    let (cv, j) = (cfg.vision_dim, 42);
    let base = Tensor::<3>::random([1, j, 3], Distribution::Uniform(-0.2, 0.2), dev);
    let vel = Tensor::<3>::random([1, j, 3], Distribution::Uniform(-0.01, 0.01), dev);
    let steps: Vec<f32> = (0..n).map(|t| t as f32).collect();
    let t = Tensor::<1>::from_floats(steps.as_slice(), dev).reshape([n, 1, 1]);
    let v: Vec<f32> = (0..n * j)
        .map(|i| {
            let (f, jj) = (i / j, i % j);
            if (f < 4 && jj >= 21) || (f % 2 == 1 && jj % 5 == 0) { 0.0 } else { 1.0 }
        })
        .collect();
    let valid = Tensor::<2>::from_data(TensorData::new(v, [n, j]), dev);
    let pose = (base + vel * t) * valid.clone().unsqueeze_dim::<3>(2);
    Episode {
        text: Tensor::<2>::random([n, cfg.text_dim], normal, dev).unsqueeze_dim(0),
        mae: Tensor::<3>::random([n, 1 + cfg.mae_patches, cv], normal, dev).unsqueeze_dim(0),
        dino: Tensor::<3>::random([n, 1 + cfg.dino_patches, cv], normal, dev).unsqueeze_dim(0),
        pose: pose.unsqueeze_dim::<4>(0),
        valid: valid.unsqueeze_dim::<3>(0),
    }
}

/// Frames `start .. start + len` of `x` (`[1, n, ...]`), right-padded with zeros to `l`.
fn window<const D: usize>(x: &Tensor<D>, start: usize, len: usize, l: usize) -> Tensor<D> {
    let part = x.clone().narrow(1, start, len);
    if len == l {
        return part;
    }
    let mut dims = x.dims();
    dims[1] = l - len;
    Tensor::cat(vec![part, Tensor::zeros(dims, &x.device())], 1)
}

fn inputs(ep: &Episode, start: usize, len: usize, l: usize, dev: &Device) -> Inputs {
    let mask: Vec<f32> = (0..l).map(|i| if i < len { 1.0 } else { 0.0 }).collect();
    Inputs {
        text: window(&ep.text, start, len, l),
        mae: window(&ep.mae, start, len, l),
        dino: window(&ep.dino, start, len, l),
        pose: window(&ep.pose, start, len, l),
        pose_valid: window(&ep.valid, start, len, l),
        step_mask: Tensor::from_data(TensorData::new(mask, [1, l]), dev),
        episodes: Vec::new(),
        privileged: None,
    }
}

fn max_diff<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
    (a - b).abs().max().into_scalar::<f32>()
}

#[test]
fn streaming_equals_the_full_window_forward_over_an_episode() {
    streaming_equals_the_full_window_forward(Exo2EgoPoseConfig::tiny().with_dropout(0.0));
}

/// With relative positions the stream keeps every frame's keys and values (a slide recomputes
/// nothing) and still gives the full-window forward's forecast.
#[test]
fn relative_streaming_equals_the_full_window_forward_over_an_episode() {
    streaming_equals_the_full_window_forward(
        Exo2EgoPoseConfig::tiny().relative_positions().with_dropout(0.0),
    );
}

fn streaming_equals_the_full_window_forward(cfg: Exo2EgoPoseConfig) {
    let dev = Device::flex();
    dev.seed(7);
    let model = cfg.init(&dev).expect("tiny config").map(&mut Perturb);
    let l = cfg.seq_len;
    let n = 2 * l + 5;
    let ep = episode(&cfg, n, &dev);
    let mut stream = Stream::new(&model, &dev);
    let mut kinds = Vec::new();
    let mut worst = (0.0f32, 0.0f32);
    for t in 0..n {
        let h = (t + 1).min(l);
        let full = model.forward(&inputs(&ep, t + 1 - h, h, l, &dev), false).expect("forward");
        let (out, kind) = stream.push(&inputs(&ep, t, 1, 1, &dev)).expect("push");
        kinds.push(kind);
        assert_eq!(stream.window_len(), h);
        let dp = max_diff(full.pose.narrow(1, h - 1, 1), out.pose.clone());
        let dv = max_diff(full.validity_logits.narrow(1, h - 1, 1), out.validity_logits.clone());
        assert!(dp <= 1e-5 && dv <= 1e-5, "frame {t}: pose differs by {dp}, validity logits by {dv}");
        worst = (worst.0.max(dp), worst.1.max(dv));
        // Not trivially equal: the forecast moves from frame to frame.
        assert!(out.pose.abs().max().into_scalar::<f32>() > 1e-3);
    }
    assert!(kinds[..l].iter().all(|k| *k == StepKind::Grow), "{kinds:?}");
    assert!(kinds[l..].iter().all(|k| *k == StepKind::Slide), "{kinds:?}");
    eprintln!("largest difference over {n} frames: pose {:.2e} m, validity logits {:.2e}", worst.0, worst.1);
    // A reset starts a new sequence: the first frame again gives the first forecast.
    stream.reset();
    let (again, _) = stream.push(&inputs(&ep, 0, 1, 1, &dev)).expect("push");
    let first = model.forward(&inputs(&ep, 0, 1, l, &dev), false).expect("forward");
    assert!(max_diff(first.pose.narrow(1, 0, 1), again.pose) <= 1e-5);
}

#[test]
fn streaming_rejects_a_batch_of_frames() {
    let dev = Device::flex();
    let cfg = Exo2EgoPoseConfig::tiny();
    let model = cfg.init(&dev).expect("tiny config");
    let ep = episode(&cfg, 3, &dev);
    let mut stream = Stream::new(&model, &dev);
    let e = stream.push(&inputs(&ep, 0, 2, 2, &dev)).expect_err("two frames at once");
    assert!(e.to_string().contains("text"), "{e}");
}
