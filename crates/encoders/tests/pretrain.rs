//! MAE pretraining of the tiny encoder on synthetic frames: the loss falls, the written file
//! loads through the same loader as official checkpoints, and a seed reproduces the weights.

use std::path::PathBuf;

use burn::tensor::{Device, Tensor, TensorData};
use encoders::Frame;
use encoders::dinov2::Dinov2Config;
use encoders::mae::MaeConfig;
use encoders::pretrain::{
    CaptionedFrames, ClipTextPretrainConfig, DinoPretrainConfig, MaePretrainConfig, pretrain_clip_text,
    pretrain_dinov2, pretrain_mae,
};

/// burn's random state is process-wide and the decoder and head layers draw from it, so the two
/// tests (which run on parallel threads) take turns to stay reproducible.
static BURN_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn frames() -> Vec<PathBuf> {
    let dir = tempfile::tempdir().expect("tempdir").keep();
    let cfg = datasets::synth::SynthConfig { episodes: 3, seed: 4, image_size: 64, ..Default::default() };
    datasets::synth::generate(&dir, &cfg, &|_, _| {}).expect("synth");
    let bench = datasets::Benchmark::open(&dir).expect("bench");
    let mut paths = Vec::new();
    for id in bench.split("train") {
        let ep = bench.load_episode(id).expect("episode");
        paths.extend((0..ep.num_frames()).map(|t| ep.ego_frame_path(t)));
        paths.extend((0..ep.meta.exo[0].num_frames).map(|t| ep.exo_frame_path(0, t)));
    }
    paths
}

/// The ego frames of every episode and, per instruction, the frames it is active on.
fn captioned() -> (Vec<PathBuf>, Vec<CaptionedFrames>) {
    let dir = tempfile::tempdir().expect("tempdir").keep();
    let cfg = datasets::synth::SynthConfig { episodes: 3, seed: 4, image_size: 64, ..Default::default() };
    datasets::synth::generate(&dir, &cfg, &|_, _| {}).expect("synth");
    let bench = datasets::Benchmark::open(&dir).expect("bench");
    let (mut paths, mut captions) = (Vec::new(), Vec::new());
    let ids: Vec<String> =
        ["train", "val", "test"].iter().flat_map(|s| bench.split(s)).map(|id| id.to_string()).collect();
    for id in &ids {
        let ep = bench.load_episode(id).expect("episode");
        let first = paths.len();
        paths.extend((0..ep.num_frames()).map(|t| ep.ego_frame_path(t)));
        captions.extend(ep.meta.instructions.iter().map(|ins| CaptionedFrames {
            text: ins.text.clone(),
            frames: (ins.start..=ins.end).map(|t| first + t).collect(),
        }));
    }
    (paths, captions)
}

fn run(paths: &[PathBuf], seed: u64, out: &std::path::Path) -> Vec<f64> {
    let cfg = MaePretrainConfig { steps: 40, batch: 8, seed, ..MaePretrainConfig::default() };
    let read = |i: usize| Frame::read(&paths[i]);
    pretrain_mae(&cfg, paths.len(), &read, out, &mut |_, _| {}).expect("pretrain").losses
}

fn tensors(path: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let bytes = std::fs::read(path).expect("read");
    let st = safetensors::SafeTensors::deserialize(&bytes).expect("safetensors");
    let mut v: Vec<(String, Vec<u8>)> =
        st.tensors().into_iter().map(|(name, t)| (name, t.data().to_vec())).collect();
    v.sort();
    v
}

#[test]
fn pretraining_lowers_the_loss_loads_and_reproduces() {
    let _turn = BURN_RNG.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let paths = frames();
    let dir = tempfile::tempdir().expect("tempdir");
    let (a, b, c) = (
        dir.path().join("a.safetensors"),
        dir.path().join("b.safetensors"),
        dir.path().join("c.safetensors"),
    );
    let losses = run(&paths, 1, &a);
    let first: f64 = losses[..5].iter().sum::<f64>() / 5.0;
    let last: f64 = losses[losses.len() - 5..].iter().sum::<f64>() / 5.0;
    assert!(last < 0.9 * first, "loss did not fall: {first} → {last}");
    // The same seed gives the same weights, another seed others.
    run(&paths, 1, &b);
    run(&paths, 2, &c);
    assert_eq!(tensors(&a), tensors(&b));
    assert_ne!(tensors(&a), tensors(&c));
    // The file loads like an official Hugging Face MAE checkpoint and differs from the stand-in.
    let dev = Device::flex();
    let cfg = MaeConfig::tiny();
    let trained = cfg.load(&a, None, &dev).expect("load the pretrained checkpoint");
    let random = cfg.init(1, &dev).expect("stand-in");
    let x = Tensor::<4>::from_data(TensorData::new(vec![0.1f32; 3 * 64 * 64], [1, 3, 64, 64]), &dev);
    let d = (trained.forward(x.clone()) - random.forward(x)).abs().max().into_scalar::<f32>();
    assert!(d > 1e-3, "the loaded weights are the stand-in's");
}

#[test]
fn dino_self_distillation_loads_and_reproduces() {
    let _turn = BURN_RNG.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let paths = frames();
    let dir = tempfile::tempdir().expect("tempdir");
    let go = |seed: u64, out: &std::path::Path| {
        let cfg = DinoPretrainConfig { steps: 20, batch: 8, seed, ..DinoPretrainConfig::default() };
        let read = |i: usize| Frame::read(&paths[i]);
        pretrain_dinov2(&cfg, paths.len(), &read, out, &mut |_, _| {}).expect("pretrain").losses
    };
    let (a, b) = (dir.path().join("a.safetensors"), dir.path().join("b.safetensors"));
    let losses = go(3, &a);
    assert!(losses.iter().all(|l| l.is_finite()));
    go(3, &b);
    assert_eq!(tensors(&a), tensors(&b));
    let dev = Device::flex();
    let cfg = Dinov2Config::tiny();
    let trained = cfg.load(&a, None, &dev).expect("load the pretrained checkpoint");
    let x = Tensor::<4>::from_data(TensorData::new(vec![0.1f32; 3 * 56 * 56], [1, 3, 56, 56]), &dev);
    let random = cfg.init(3, &dev).expect("stand-in");
    let d = (trained.forward(x.clone()) - random.forward(x)).abs().max().into_scalar::<f32>();
    assert!(d > 1e-4, "the loaded weights are the stand-in's");
}

#[test]
fn clip_text_contrastive_pretraining_lowers_the_loss_loads_and_reproduces() {
    let _turn = BURN_RNG.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let (paths, captions) = captioned();
    let distinct: std::collections::BTreeSet<&str> = captions.iter().map(|c| c.text.as_str()).collect();
    assert!(distinct.len() >= 4, "the fixture needs several instructions, has {}", distinct.len());
    let dev = Device::flex();
    let image = MaeConfig::tiny().init(7, &dev).expect("image encoder");
    let dir = tempfile::tempdir().expect("tempdir");
    let read = |i: usize| Frame::read(&paths[i]);
    let go = |seed: u64, out: &std::path::Path| {
        let cfg = ClipTextPretrainConfig { steps: 60, batch: 4, seed, ..ClipTextPretrainConfig::default() };
        pretrain_clip_text(&cfg, &captions, &read, &image, out, &mut |_, _| {}).expect("pretrain").losses
    };
    let (a, b, c) = (
        dir.path().join("a.safetensors"),
        dir.path().join("b.safetensors"),
        dir.path().join("c.safetensors"),
    );
    let losses = go(1, &a);
    let first: f64 = losses[..10].iter().sum::<f64>() / 10.0;
    let last: f64 = losses[losses.len() - 10..].iter().sum::<f64>() / 10.0;
    assert!(last < 0.8 * first, "loss did not fall: {first} → {last}");
    go(1, &b);
    go(2, &c);
    assert_eq!(tensors(&a), tensors(&b));
    assert_ne!(tensors(&a), tensors(&c));
    // Loads like an official checkpoint, and its embeddings are not the stand-in's.
    let cfg = encoders::ClipTextConfig::tiny();
    let trained = cfg.load(&a, None, &dev).expect("load the pretrained checkpoint");
    let random = cfg.init(1, &dev).expect("stand-in");
    let tok = encoders::ClipTokenizer::new(77);
    let ids = tok.encode_batch(&[captions[0].text.as_str()]);
    let (ta, tr) = (trained.forward(&ids, &dev).expect("fwd"), random.forward(&ids, &dev).expect("fwd"));
    let d = (ta.text_embeds - tr.text_embeds).abs().max().into_scalar::<f32>();
    assert!(d > 1e-3, "the loaded weights are the stand-in's");
}

#[test]
fn clip_text_pretraining_needs_two_distinct_instructions() {
    let dev = Device::flex();
    let image = MaeConfig::tiny().init(7, &dev).expect("image encoder");
    let same = vec![
        CaptionedFrames { text: "grasp the red cube".into(), frames: vec![0, 1] },
        CaptionedFrames { text: "grasp the red cube".into(), frames: vec![2] },
    ];
    let read = |_: usize| -> encoders::Result<Frame> { unreachable!("no step runs") };
    let out = tempfile::tempdir().expect("tempdir");
    let err = pretrain_clip_text(
        &ClipTextPretrainConfig::default(),
        &same,
        &read,
        &image,
        &out.path().join("x.safetensors"),
        &mut |_, _| {},
    )
    .expect_err("one distinct text");
    assert!(err.to_string().contains("two distinct instructions"), "{err}");
    assert!(!out.path().join("x.safetensors").exists());
}
