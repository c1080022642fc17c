//! The PyTorch parity fixture (`tests/fixtures/torch_parity/`): a small, seeded Exo2EgoPose
//! model with every weight perturbed away from its initialisation (so that the zero-initialised
//! parts — AMUs, the anchored pose Linear, the query offsets, the anchor templates — take part
//! too), a batch of two windows with padded timesteps and invalid joints, and our forward's
//! outputs on it, plus training targets for that batch and our loss terms
//! (`Exo2EgoPose::loss` of `forward(inputs, aux = true)`). `scripts/pytorch_model.py parity`
//! checks the PyTorch port against these files; this test checks that our own forward and loss
//! still reproduce them, so the two sides cannot drift.
//!
//! - Check (always): `cargo test --workspace --test torch_parity`
//! - Rewrite the fixture (after a deliberate change of the forward):
//!   `EXO2EGOPOSE_WRITE_TORCH_PARITY=1 cargo test --workspace --test torch_parity`, then rerun
//!   `python3 scripts/pytorch_model.py parity crates/models/tests/fixtures/torch_parity`.
//!
//! Files (all safetensors written canonically, so the same model and inputs give the same bytes):
//! - `config.json`: the [`Exo2EgoPoseConfig`] (JSON, as in a checkpoint's metadata);
//! - `model.safetensors`: the weights, written by `models::checkpoint::save` (PyTorch names);
//! - `inputs.safetensors`: `text`, `mae`, `dino`, `pose`, `pose_valid`, `step_mask` (f32);
//! - `outputs.safetensors`: `pose`, `validity_logits`, `exo_video`, `exo_frames` of
//!   `forward(inputs, aux = false)` and `ego_frames` of `forward(inputs, aux = true)` (f32);
//! - `targets.safetensors`: the [`Targets`] of the batch (`future_pose`, `future_valid`,
//!   `future_mask`, `exo_video`, `exo_video_mask`, `exo_frames`, `exo_frames_mask`,
//!   `ego_patches`; f32), see [`fixture_targets`];
//! - `losses.json`: `total`, `pose`, `validity`, `video`, `frame`, `ego` of
//!   `loss(batch, forward(inputs, aux = true))` (the config's `loss` weights), f32 values
//!   written as f64.

// The fixture builders index several parallel arrays by batch row and timestep.
#![allow(clippy::needless_range_loop, clippy::manual_is_multiple_of, clippy::type_complexity)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{Device, Distribution, Tensor, TensorData};
use models::{
    Batch, Exo2EgoPose, Exo2EgoPoseConfig, ForecastOutput, Forecaster, Inputs, JOINTS, LossValues, Targets,
};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

/// Set to `1` to rewrite the fixture.
const WRITE_VAR: &str = "EXO2EGOPOSE_WRITE_TORCH_PARITY";
/// Largest allowed difference between our forward now and the committed outputs.
const TOLERANCE: f32 = 1e-5;
/// Largest allowed relative difference between our loss terms now and the committed ones.
const LOSS_TOLERANCE: f64 = 1e-5;
/// Frames of each window's episode from the window start (future frame t+k+1 exists when it is
/// below this): window 0 ends 2 frames after its last timestep, window 1 right after its 4 real
/// timesteps (so its last real timestep has one existing future frame).
const EPISODE_FRAMES: [usize; 2] = [8, 5];
/// The loss terms in `losses.json`.
const LOSS_TERMS: [&str; 6] = ["total", "pose", "validity", "video", "frame", "ego"];
/// Batch size and real timesteps of each window of the fixture batch (the rest is padding).
const REAL_STEPS: [usize; 2] = [6, 4];
/// Seed of the model's initialisation and of its perturbation.
const SEED: u64 = 20_260_501;
/// Standard deviation of the noise added to every weight.
const PERTURB_STD: f64 = 0.05;

fn fixture_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/torch_parity")
}

/// A small config through the same type as the presets, with every size distinct where the
/// code keeps them apart (C = 32, C_v = 24, text 16, 6 MAE and 8 DINOv2 patches, …) so that a
/// swapped axis or weight in the port cannot go unnoticed, and two layers wherever a stack is a
/// `Vec` (backbone, perceiver, pose encoder). Everything else (GLMM = GMM + LMM, VER, CFER, ego
/// reconstruction, anchored output) is the default.
fn fixture_config() -> Exo2EgoPoseConfig {
    Exo2EgoPoseConfig::new()
        .with_seq_len(6)
        .with_horizon(4)
        .with_hidden(32)
        .with_layers(2)
        .with_heads(4)
        .with_mlp_hidden(48)
        .with_text_dim(16)
        .with_vision_dim(24)
        .with_mae_patches(6)
        .with_dino_patches(8)
        .with_num_latents(3)
        .with_perceiver_depth(2)
        .with_perceiver_heads(2)
        .with_perceiver_dim_head(8)
        .with_perceiver_ff_mult(2)
        .with_pose_window(3)
        .with_pose_dim(20)
        .with_pose_joint_dim(16)
        .with_pose_layers(2)
        .with_pose_heads(2)
        .with_ego_grid(2)
        .with_ego_patch_size(4)
        .with_ego_decoder_dim(16)
        .with_ego_decoder_depth(1)
        .with_ego_decoder_heads(2)
        .with_glmm_heads(4)
        .with_head_hidden(24)
        // The fixture's reference outputs were computed with the free validity head; the anchored
        // one adds a_k·(2v_t − 1) to its logits (tests/model.rs checks that at initialisation).
        .with_validity_output(models::ValidityOutput::Free)
}

/// Adds N(0, PERTURB_STD) to every float parameter.
struct Perturb;

impl ModuleMapper for Perturb {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        param.map(|t| t.clone() + t.random_like(Distribution::Normal(0.0, PERTURB_STD)))
    }
}

/// SplitMix64: host-side deterministic numbers for the inputs (independent of burn's RNG).
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [lo, hi).
    fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        let u = (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        lo + (hi - lo) * u
    }
    /// Approximately N(0, 1) (sum of 4 uniforms, rescaled).
    fn normal(&mut self) -> f32 {
        let s: f32 = (0..4).map(|_| self.uniform(-1.0, 1.0)).sum();
        s * (3.0f32 / 4.0).sqrt()
    }
    fn normals(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.normal()).collect()
    }
}

/// Host copy of the fixture inputs (row-major f32 with shapes).
struct HostInputs(Vec<(&'static str, Vec<usize>, Vec<f32>)>);

/// The fixture batch: two windows; the second right-padded after 4 of 6 steps. Padded steps hold
/// random features (they must not reach real timesteps) and no valid joint. Joints: in window 0
/// every third (time, joint) invalid and the right wrist never valid (unseen right joints fall
/// back to the mean of their hand); in window 1 joint 0 and the whole left hand never valid
/// (fallbacks to the wrist + learned offset and to the learned absolute position) and a sparse
/// pattern invalid. Invalid joints hold garbage coordinates (they must be masked). Window 0
/// has no instruction at timestep 2 (zero text embedding).
fn fixture_inputs(cfg: &Exo2EgoPoseConfig) -> HostInputs {
    let mut rng = Rng(SEED);
    let b = REAL_STEPS.len();
    let (l, cv) = (cfg.seq_len, cfg.vision_dim);
    let mut text = rng.normals(b * l * cfg.text_dim);
    let t0 = 2 * cfg.text_dim;
    text[t0..t0 + cfg.text_dim].fill(0.0);
    let mae = rng.normals(b * l * (1 + cfg.mae_patches) * cv);
    let dino = rng.normals(b * l * (1 + cfg.dino_patches) * cv);
    let mut pose = vec![0f32; b * l * JOINTS * 3];
    let mut valid = vec![0f32; b * l * JOINTS];
    for bi in 0..b {
        let base: Vec<f32> =
            (0..JOINTS * 3).map(|k| rng.uniform(-0.2, 0.2) + if k % 3 == 2 { 0.4 } else { 0.0 }).collect();
        let vel: Vec<f32> = (0..JOINTS * 3).map(|_| rng.uniform(-0.01, 0.01)).collect();
        for t in 0..l {
            for j in 0..JOINTS {
                let at = (bi * l + t) * JOINTS + j;
                let ok = t < REAL_STEPS[bi]
                    && match bi {
                        0 => j != 20 && (t * JOINTS + j) % 3 != 0,
                        _ => j != 0 && j < 21 && (t + j) % 5 != 0,
                    };
                valid[at] = if ok { 1.0 } else { 0.0 };
                for c in 0..3 {
                    let k = j * 3 + c;
                    pose[at * 3 + c] = if ok { base[k] + vel[k] * t as f32 } else { rng.uniform(-1.0, 1.0) };
                }
            }
        }
    }
    let step: Vec<f32> = (0..b * l).map(|i| if i % l < REAL_STEPS[i / l] { 1.0 } else { 0.0 }).collect();
    HostInputs(vec![
        ("text", vec![b, l, cfg.text_dim], text),
        ("mae", vec![b, l, 1 + cfg.mae_patches, cv], mae),
        ("dino", vec![b, l, 1 + cfg.dino_patches, cv], dino),
        ("pose", vec![b, l, JOINTS, 3], pose),
        ("pose_valid", vec![b, l, JOINTS], valid),
        ("step_mask", vec![b, l], step),
    ])
}

/// Targets for the fixture batch that make every mask of the loss matter: future steps past the
/// episode end ([`EPISODE_FRAMES`]; `future_mask` 0), about a quarter of the future joints invalid
/// and the whole left hand of window 1 out of view in the future, some Exo video / frame targets
/// missing, and the padded timestep 5 of window 1 with masks 1 and garbage targets (only the step
/// mask removes it). Valid future poses are `forecast + offset` with offsets within ±8 mm for
/// every third coordinate (the quadratic branch of SmoothL1, β = 10 mm) and within ±0.3 m
/// otherwise (the linear branch); masked entries hold garbage. `forecast` is our `pose` output.
fn fixture_targets(cfg: &Exo2EgoPoseConfig, forecast: &[f32]) -> HostInputs {
    let mut rng = Rng(SEED ^ 0x5441_5247); // "TARG": independent of the inputs' stream
    let b = REAL_STEPS.len();
    let (l, h, cv) = (cfg.seq_len, cfg.horizon, cfg.vision_dim);
    let dirty = |bi: usize, t: usize| bi == 1 && t == 5; // padded, but with masks set
    let mut future_mask = vec![0f32; b * l * h];
    let mut future_valid = vec![0f32; b * l * h * JOINTS];
    let mut future_pose = vec![0f32; b * l * h * JOINTS * 3];
    for bi in 0..b {
        for t in 0..l {
            for k in 0..h {
                let at = (bi * l + t) * h + k;
                let exists = t + k + 1 < EPISODE_FRAMES[bi] || dirty(bi, t);
                future_mask[at] = if exists { 1.0 } else { 0.0 };
                for j in 0..JOINTS {
                    let aj = at * JOINTS + j;
                    let ok = exists && rng.uniform(0.0, 1.0) >= 0.25 && !(bi == 1 && j >= 21);
                    future_valid[aj] = if ok { 1.0 } else { 0.0 };
                    for c in 0..3 {
                        let i = aj * 3 + c;
                        let off =
                            if i % 3 == 0 { rng.uniform(-0.008, 0.008) } else { rng.uniform(-0.3, 0.3) };
                        future_pose[i] =
                            if ok && !dirty(bi, t) { forecast[i] + off } else { rng.uniform(-1.0, 1.0) };
                    }
                }
            }
        }
    }
    let exo_video = rng.normals(b * l * cv);
    let exo_video_mask: Vec<f32> = (0..b * l)
        .map(|i| {
            let (bi, t) = (i / l, i % l);
            let ok = t != 1 && (t < REAL_STEPS[bi] || dirty(bi, t));
            if ok { 1.0 } else { 0.0 }
        })
        .collect();
    let exo_frames = rng.normals(b * l * h * cv);
    let exo_frames_mask: Vec<f32> = (0..b * l * h)
        .map(|i| {
            let (bi, t) = (i / (l * h), i / h % l);
            let ok = i % 4 != 1 && (t < REAL_STEPS[bi] || dirty(bi, t));
            if ok { 1.0 } else { 0.0 }
        })
        .collect();
    let p = cfg.ego_grid * cfg.ego_grid;
    let pv = cfg.ego_patch_values();
    let ego_patches: Vec<f32> = (0..b * l * p * pv).map(|_| rng.uniform(0.0, 1.0)).collect();
    HostInputs(vec![
        ("future_pose", vec![b, l, h, JOINTS, 3], future_pose),
        ("future_valid", vec![b, l, h, JOINTS], future_valid),
        ("future_mask", vec![b, l, h], future_mask),
        ("exo_video", vec![b, l, cv], exo_video),
        ("exo_video_mask", vec![b, l], exo_video_mask),
        ("exo_frames", vec![b, l, h, cv], exo_frames),
        ("exo_frames_mask", vec![b, l, h], exo_frames_mask),
        ("ego_patches", vec![b, l, p, pv], ego_patches),
    ])
}

fn tensor<const D: usize>(
    data: &HashMap<String, (Vec<usize>, Vec<f32>)>,
    name: &str,
    dev: &Device,
) -> Tensor<D> {
    let (shape, v) = data.get(name).unwrap_or_else(|| panic!("fixture input `{name}` missing"));
    Tensor::from_data(TensorData::new(v.clone(), shape.clone()), dev)
}

fn to_inputs(data: &HashMap<String, (Vec<usize>, Vec<f32>)>, dev: &Device) -> Inputs {
    Inputs {
        text: tensor(data, "text", dev),
        mae: tensor(data, "mae", dev),
        dino: tensor(data, "dino", dev),
        pose: tensor(data, "pose", dev),
        pose_valid: tensor(data, "pose_valid", dev),
        step_mask: tensor(data, "step_mask", dev),
        episodes: Vec::new(),
        privileged: None,
    }
}

fn to_targets(data: &HashMap<String, (Vec<usize>, Vec<f32>)>, dev: &Device) -> Targets {
    Targets {
        future_pose: tensor(data, "future_pose", dev),
        future_valid: tensor(data, "future_valid", dev),
        future_mask: tensor(data, "future_mask", dev),
        exo_video: tensor(data, "exo_video", dev),
        exo_video_mask: tensor(data, "exo_video_mask", dev),
        exo_frames: tensor(data, "exo_frames", dev),
        exo_frames_mask: tensor(data, "exo_frames_mask", dev),
        ego_patches: tensor(data, "ego_patches", dev),
    }
}

/// Our loss terms of the batch (the training forward with aux heads, then `loss`).
fn losses(model: &Exo2EgoPose, batch: &Batch) -> Vec<(&'static str, f64)> {
    let out = model.forward(&batch.inputs, true).expect("forward with aux");
    let v: LossValues = model.loss(batch, &out).expect("loss").values();
    let all = [v.total, v.pose, v.validity, v.video, v.frame, v.ego];
    LOSS_TERMS.into_iter().zip(all).collect()
}

fn host<const D: usize>(t: &Tensor<D>) -> (Vec<usize>, Vec<f32>) {
    (t.dims().to_vec(), t.clone().into_data().convert::<f32>().try_to_vec::<f32>().expect("f32 tensor"))
}

/// The compared outputs by name: forward without aux, plus the ego frames of the aux forward.
fn outputs(model: &Exo2EgoPose, x: &Inputs) -> Vec<(&'static str, (Vec<usize>, Vec<f32>))> {
    let out: ForecastOutput = model.forward(x, false).expect("forward");
    let aux = model.forward(x, true).expect("forward with aux");
    vec![
        ("pose", host(&out.pose)),
        ("validity_logits", host(&out.validity_logits)),
        ("exo_video", host(out.aux.exo_video.as_ref().expect("ver"))),
        ("exo_frames", host(out.aux.exo_frames.as_ref().expect("cfer"))),
        ("ego_frames", host(aux.aux.ego_frames.as_ref().expect("ego reconstruction"))),
    ]
}

/// Canonical safetensors bytes of f32 arrays (the header sorted as in our checkpoints).
fn safetensors_bytes(arrays: &[(&str, Vec<usize>, Vec<f32>)], about: &str) -> Vec<u8> {
    let bytes: Vec<Vec<u8>> =
        arrays.iter().map(|(_, _, v)| v.iter().flat_map(|x| x.to_le_bytes()).collect()).collect();
    let views: Vec<(String, TensorView<'_>)> = arrays
        .iter()
        .zip(&bytes)
        .map(|((name, shape, _), b)| {
            (name.to_string(), TensorView::new(Dtype::F32, shape.clone(), b).expect("tensor view"))
        })
        .collect();
    let meta = HashMap::from([("about".to_string(), about.to_string())]);
    let raw = safetensors::serialize(views, Some(meta)).expect("serialise");
    util::fsio::canonical_safetensors(&raw).expect("canonical")
}

fn read_safetensors(path: &Path) -> HashMap<String, (Vec<usize>, Vec<f32>)> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let st = SafeTensors::deserialize(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    st.tensors()
        .into_iter()
        .map(|(name, view)| {
            assert_eq!(view.dtype(), Dtype::F32, "{name}: f32 expected");
            let v =
                view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
            (name, (view.shape().to_vec(), v))
        })
        .collect()
}

fn write_fixture(dir: &Path) {
    let cfg = fixture_config();
    let dev = Device::flex();
    dev.seed(SEED);
    let model = cfg.init(&dev).expect("valid fixture config").map(&mut Perturb);
    std::fs::create_dir_all(dir).expect("fixture dir");
    let mut json = serde_json::to_string_pretty(&cfg).expect("config json");
    json.push('\n');
    std::fs::write(dir.join("config.json"), json).expect("write config");
    models::checkpoint::save(&model, &dir.join("model.safetensors")).expect("save model");
    let inputs = fixture_inputs(&cfg);
    std::fs::write(
        dir.join("inputs.safetensors"),
        safetensors_bytes(&inputs.0, "Exo2EgoPose inputs (models::Inputs), batch 2"),
    )
    .expect("write inputs");
    let data: HashMap<String, (Vec<usize>, Vec<f32>)> =
        inputs.0.into_iter().map(|(n, s, v)| (n.to_string(), (s, v))).collect();
    let outs: Vec<(&str, Vec<usize>, Vec<f32>)> =
        outputs(&model, &to_inputs(&data, &dev)).into_iter().map(|(n, (s, v))| (n, s, v)).collect();
    std::fs::write(
        dir.join("outputs.safetensors"),
        safetensors_bytes(&outs, "forward(inputs, aux=false); ego_frames from forward(inputs, aux=true)"),
    )
    .expect("write outputs");
    let forecast = &outs.iter().find(|(n, _, _)| *n == "pose").expect("pose output").2;
    let targets = fixture_targets(&cfg, forecast);
    std::fs::write(
        dir.join("targets.safetensors"),
        safetensors_bytes(&targets.0, "Exo2EgoPose training targets (models::Targets) of the fixture inputs"),
    )
    .expect("write targets");
    let tdata: HashMap<String, (Vec<usize>, Vec<f32>)> =
        targets.0.into_iter().map(|(n, s, v)| (n.to_string(), (s, v))).collect();
    let batch = Batch { inputs: to_inputs(&data, &dev), targets: to_targets(&tdata, &dev) };
    let mut terms = serde_json::Map::new();
    terms.insert(
        "about".into(),
        "Exo2EgoPose::loss(batch, forward(inputs, aux = true)) of inputs/targets.safetensors; f32 values"
            .into(),
    );
    for (name, v) in losses(&model, &batch) {
        terms.insert(name.into(), v.into());
    }
    let mut json = serde_json::to_string_pretty(&terms).expect("losses json");
    json.push('\n');
    std::fs::write(dir.join("losses.json"), json).expect("write losses");
}

#[test]
fn forward_reproduces_the_torch_parity_fixture() {
    let dir = fixture_dir();
    if std::env::var(WRITE_VAR).as_deref() == Ok("1") {
        write_fixture(&dir);
        eprintln!("wrote {}", dir.display());
    }
    let json = std::fs::read_to_string(dir.join("config.json")).expect("fixture config.json");
    let cfg: Exo2EgoPoseConfig = serde_json::from_str(&json).expect("fixture config");
    assert_eq!(
        cfg,
        fixture_config(),
        "fixture config differs from this test's: rewrite the fixture ({WRITE_VAR}=1)"
    );
    let dev = Device::flex();
    dev.seed(1); // any init: the checkpoint overwrites every weight
    let model =
        models::checkpoint::load(cfg.init(&dev).expect("valid config"), &dir.join("model.safetensors"))
            .expect("fixture model loads strictly");
    let inputs = to_inputs(&read_safetensors(&dir.join("inputs.safetensors")), &dev);
    let want = read_safetensors(&dir.join("outputs.safetensors"));
    assert_eq!(want.len(), 5, "outputs: {:?}", want.keys().collect::<Vec<_>>());
    for (name, (shape, got)) in outputs(&model, &inputs) {
        let (wshape, w) = want.get(name).unwrap_or_else(|| panic!("fixture output `{name}` missing"));
        assert_eq!(&shape, wshape, "{name}: shape");
        assert!(got.iter().all(|v| v.is_finite()), "{name}: non-finite values");
        let diff = got.iter().zip(w).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(diff <= TOLERANCE, "{name}: max |ours − fixture| = {diff:e} > {TOLERANCE:e}");
    }
    let targets = to_targets(&read_safetensors(&dir.join("targets.safetensors")), &dev);
    let json = std::fs::read_to_string(dir.join("losses.json")).expect("fixture losses.json");
    let want: serde_json::Value = serde_json::from_str(&json).expect("losses json");
    let batch = Batch { inputs, targets };
    for (name, got) in losses(&model, &batch) {
        let w = want[name].as_f64().unwrap_or_else(|| panic!("losses.json: `{name}` missing"));
        assert!(got.is_finite() && w > 0.0, "{name}: ours {got}, fixture {w} (a fixture term must be > 0)");
        let rel = (got - w).abs() / w;
        assert!(
            rel <= LOSS_TOLERANCE,
            "{name}: ours {got}, fixture {w}: relative {rel:e} > {LOSS_TOLERANCE:e}"
        );
    }
}
