//! Checkpoint checking: a missing, unexpected or wrongly-shaped tensor and a corrupted file each
//! give an error naming the tensor (and both shapes); parameter counts of the paper configs;
//! random initialisation is deterministic in the seed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::tensor::{Device, Distribution, Tensor};
use encoders::loader::{RawTensor, read_checkpoint};
use encoders::{ClipTextConfig, Dinov2Config, EncoderError, MaeConfig};
use safetensors::tensor::{Dtype, TensorView};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// The tiny HF MAE fixture's config (32 px, patch 8, width 32, 2 blocks).
fn mae_tiny_fixture_cfg() -> MaeConfig {
    MaeConfig::new()
        .with_image_size(32)
        .with_patch_size(8)
        .with_hidden_size(32)
        .with_num_hidden_layers(2)
        .with_num_attention_heads(4)
        .with_intermediate_size(64)
}

fn write_safetensors(path: &Path, tensors: &BTreeMap<String, RawTensor>) {
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(k, t)| (k.clone(), t.shape.clone(), t.data.iter().flat_map(|v| v.to_le_bytes()).collect()))
        .collect();
    let views: Vec<(String, TensorView<'_>)> = bytes
        .iter()
        .map(|(k, s, b)| (k.clone(), TensorView::new(Dtype::F32, s.clone(), b).expect("view")))
        .collect();
    std::fs::write(path, safetensors::serialize(views, None).expect("serialize")).expect("write");
}

fn load_modified(edit: impl FnOnce(&mut BTreeMap<String, RawTensor>)) -> EncoderError {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut t = read_checkpoint(&fixture("mae_tiny.safetensors")).expect("fixture");
    edit(&mut t);
    let path = dir.path().join("edited.safetensors");
    write_safetensors(&path, &t);
    match mae_tiny_fixture_cfg().load(&path, None, &Device::flex()) {
        Ok(_) => panic!("the edited checkpoint loaded"),
        Err(e) => e,
    }
}

#[test]
fn missing_tensor_is_named() {
    let e = load_modified(|t| {
        t.remove("vit.encoder.layer.1.attention.attention.key.weight");
    });
    let msg = e.to_string();
    assert!(matches!(e, EncoderError::MissingTensor { .. }), "{msg}");
    assert!(
        msg.contains("encoder.layer.1.attention.attention.key.weight") && msg.contains("[32, 32]"),
        "{msg}"
    );
}

#[test]
fn wrong_shape_names_both_shapes() {
    let e = load_modified(|t| {
        t.insert(
            "vit.encoder.layer.0.intermediate.dense.weight".into(),
            RawTensor::new(vec![48, 32], vec![0.0; 48 * 32]),
        );
    });
    let msg = e.to_string();
    assert!(matches!(e, EncoderError::ShapeMismatch { .. }), "{msg}");
    assert!(
        msg.contains("encoder.layer.0.intermediate.dense.weight")
            && msg.contains("[48, 32]")
            && msg.contains("[64, 32]"),
        "{msg}"
    );
}

#[test]
fn unexpected_tensor_is_named_but_known_extras_are_not() {
    // The fixture already carries 30+ decoder tensors, which are known extras and load fine;
    // an unknown tensor is an error.
    let e = load_modified(|t| {
        t.insert(
            "vit.encoder.layer.2.layernorm_before.weight".into(),
            RawTensor::new(vec![32], vec![1.0; 32]),
        );
    });
    let msg = e.to_string();
    assert!(matches!(e, EncoderError::UnexpectedTensor { .. }), "{msg}");
    assert!(msg.contains("encoder.layer.2.layernorm_before.weight") && msg.contains("[32]"), "{msg}");
}

#[test]
fn corrupted_and_absent_files_are_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bytes = std::fs::read(fixture("mae_tiny.safetensors")).expect("fixture");
    let cut = dir.path().join("truncated.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("write");
    let e = mae_tiny_fixture_cfg().load(&cut, None, &Device::flex()).expect_err("truncated file loaded");
    assert!(matches!(e, EncoderError::CheckpointFormat { .. }), "{e}");
    assert!(e.to_string().contains("truncated.safetensors"));

    let junk = dir.path().join("junk.pth");
    std::fs::write(&junk, b"this is not a pytorch file").expect("write");
    let e = mae_tiny_fixture_cfg().load(&junk, None, &Device::flex()).expect_err("junk loaded");
    assert!(matches!(e, EncoderError::CheckpointFormat { .. }), "{e}");

    let e = mae_tiny_fixture_cfg()
        .load(&dir.path().join("nope.safetensors"), None, &Device::flex())
        .expect_err("absent file loaded");
    assert!(matches!(e, EncoderError::Io { .. }), "{e}");
}

#[test]
fn checkpoint_of_another_model_is_rejected() {
    // A DINOv2 file given as MAE: names and shapes do not fit.
    let e = mae_tiny_fixture_cfg()
        .load(&fixture("dinov2_tiny.safetensors"), None, &Device::flex())
        .expect_err("loaded");
    assert!(
        matches!(
            e,
            EncoderError::MissingTensor { .. }
                | EncoderError::ShapeMismatch { .. }
                | EncoderError::UnexpectedTensor { .. }
        ),
        "{e}"
    );
}

#[test]
fn paper_parameter_counts() {
    let clip = ClipTextConfig::paper().num_params();
    let mae = MaeConfig::paper().num_params();
    let dino = Dinov2Config::paper().num_params();
    println!("CLIP ViT-B/32 text tower: {clip} ({:.1} M)", clip as f64 / 1e6);
    println!("MAE ViT-B/16 encoder:     {mae} ({:.1} M)", mae as f64 / 1e6);
    println!(
        "DINOv2 ViT-B/14:          {dino} ({:.1} M; + {} for the unused mask_token in the file)",
        dino as f64 / 1e6,
        768
    );
    // transformers 5.27.1: CLIPTextModelWithProjection 63,428,096; ViTMAEModel 85,798,656;
    // Dinov2Model 86,580,480 including mask_token [1, 768].
    assert_eq!(clip, 63_428_096);
    assert_eq!(mae, 85_798_656);
    assert_eq!(dino + 768, 86_580_480);
    assert_eq!(format!("{:.1}", clip as f64 / 1e6), "63.4");
    assert_eq!(format!("{:.1}", mae as f64 / 1e6), "85.8");
    assert_eq!(format!("{:.1}", dino as f64 / 1e6), "86.6");
}

#[test]
fn module_parameter_count_matches_the_spec_list() {
    use burn::module::Module;
    let dev = Device::flex();
    assert_eq!(
        ClipTextConfig::tiny().init(1, &dev).expect("clip").num_params(),
        ClipTextConfig::tiny().num_params()
    );
    assert_eq!(MaeConfig::tiny().init(1, &dev).expect("mae").num_params(), MaeConfig::tiny().num_params());
    assert_eq!(
        Dinov2Config::tiny().init(1, &dev).expect("dino").num_params(),
        Dinov2Config::tiny().num_params()
    );
}

#[test]
fn random_init_is_deterministic_in_the_seed() {
    let dev = Device::flex();
    let c = MaeConfig::tiny();
    let x = Tensor::<4>::random([2, 3, c.image_size, c.image_size], Distribution::Normal(0.0, 1.0), &dev);
    let run = |seed| -> Vec<f32> {
        c.init(seed, &dev)
            .expect("init")
            .forward(x.clone())
            .into_data()
            .try_into_vec_as::<f32>()
            .expect("f32")
    };
    let (a, b, other) = (run(7), run(7), run(8));
    assert_eq!(a, b);
    assert_ne!(a, other);
    let y = Dinov2Config::tiny().init(7, &dev).expect("dino").forward(Tensor::random(
        [1, 3, 56, 56],
        Distribution::Normal(0.0, 1.0),
        &dev,
    ));
    assert_eq!(y.dims(), [1, 17, 64]);
}

#[test]
fn full_size_models_build_and_count() {
    // Building the full-size models is ~1 GB of f32 and tens of seconds; only the spec lists
    // are checked here. `cargo test -p encoders --release --test checkpoints -- --ignored`
    // builds them.
    let c = Dinov2Config::paper().with_input_size(196);
    assert_eq!(c.num_tokens(), 197);
    assert_eq!(Dinov2Config::paper().num_tokens(), 257);
    assert_eq!(MaeConfig::paper().num_tokens(), 197);
}

/// Builds the three full-size models with random weights and checks burn's own parameter count.
/// `cargo test -p encoders --release --test checkpoints -- --ignored --nocapture`
#[test]
#[ignore = "allocates ~1 GB and takes tens of seconds"]
fn full_size_models_module_params() {
    use burn::module::Module;
    let dev = Device::flex();
    let clip = ClipTextConfig::paper().init(0, &dev).expect("clip").num_params();
    let mae = MaeConfig::paper().init(0, &dev).expect("mae").num_params();
    let dino = Dinov2Config::paper().with_input_size(518).init(0, &dev).expect("dino").num_params();
    println!("burn num_params: CLIP text {clip}, MAE {mae}, DINOv2 (518 grid) {dino}");
    assert_eq!((clip, mae, dino), (63_428_096, 85_798_656, 86_579_712));
}
