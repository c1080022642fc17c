//! Parity of the burn encoders with the PyTorch reference implementations, on the committed tiny
//! fixtures written by `scripts/encoders_parity.py` (transformers 5.27.1 for the Hugging Face
//! layout, OpenAI's `clip/model.py` for the OpenAI layout, converted state dicts for the timm /
//! torch-hub layouts). Tolerance: max abs error ≤ 1e-4.

use std::collections::BTreeMap;
use std::path::PathBuf;

use burn::tensor::{Device, Tensor, TensorData};
use encoders::loader::{RawTensor, read_checkpoint};
use encoders::{ClipTextConfig, Dinov2Config, MaeConfig, Naming, PosInterpolation};

const TOL: f32 = 1e-4;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

fn io(name: &str) -> BTreeMap<String, RawTensor> {
    read_checkpoint(&fixture(&format!("{name}_io.safetensors"))).expect("fixture io file")
}

fn cfg(name: &str) -> serde_json::Value {
    let text = std::fs::read_to_string(fixture(&format!("{name}.json"))).expect("fixture config");
    serde_json::from_str(&text).expect("fixture config json")
}

fn u(v: &serde_json::Value, k: &str) -> usize {
    v[k].as_u64().unwrap_or_else(|| panic!("config field {k}")) as usize
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec_as::<f32>().expect("f32 output")
}

fn pixels(t: &RawTensor, device: &Device) -> Tensor<4> {
    let s: [usize; 4] = t.shape.clone().try_into().expect("rank-4 pixels");
    Tensor::from_data(TensorData::new(t.data.clone(), s), device)
}

fn ids(t: &RawTensor) -> Vec<Vec<u32>> {
    let l = t.shape[1];
    t.data.chunks(l).map(|r| r.iter().map(|&v| v as u32).collect()).collect()
}

fn clip_cfg(c: &serde_json::Value) -> ClipTextConfig {
    ClipTextConfig::new()
        .with_vocab_size(u(c, "vocab_size"))
        .with_hidden_size(u(c, "hidden_size"))
        .with_intermediate_size(u(c, "intermediate_size"))
        .with_num_hidden_layers(u(c, "num_hidden_layers"))
        .with_num_attention_heads(u(c, "num_attention_heads"))
        .with_max_position_embeddings(u(c, "max_position_embeddings"))
        .with_projection_dim(u(c, "projection_dim"))
}

fn mae_cfg(c: &serde_json::Value) -> MaeConfig {
    MaeConfig::new()
        .with_image_size(u(c, "image_size"))
        .with_patch_size(u(c, "patch_size"))
        .with_hidden_size(u(c, "hidden_size"))
        .with_num_hidden_layers(u(c, "num_hidden_layers"))
        .with_num_attention_heads(u(c, "num_attention_heads"))
        .with_intermediate_size(u(c, "intermediate_size"))
}

fn dino_cfg(c: &serde_json::Value, input: usize) -> Dinov2Config {
    let d = u(c, "hidden_size");
    Dinov2Config::new()
        .with_image_size(u(c, "image_size"))
        .with_input_size(input)
        .with_patch_size(u(c, "patch_size"))
        .with_hidden_size(d)
        .with_num_hidden_layers(u(c, "num_hidden_layers"))
        .with_num_attention_heads(u(c, "num_attention_heads"))
        .with_intermediate_size(d * u(c, "mlp_ratio"))
}

#[test]
fn clip_text_tiny_hf() {
    let dev = Device::flex();
    let c = clip_cfg(&cfg("clip_text_tiny"));
    let model = c.load(&fixture("clip_text_tiny.safetensors"), None, &dev).expect("load HF CLIP");
    let io = io("clip_text_tiny");
    let out = model.forward(&ids(&io["input.ids"]), &dev).expect("forward");
    let e1 = max_abs(&values(out.last_hidden_state), &io["output.last_hidden_state"].data);
    let e2 = max_abs(&values(out.pooled), &io["output.pooled"].data);
    let e3 = max_abs(&values(out.text_embeds), &io["output.text_embeds"].data);
    println!("clip_text_tiny (HF): max abs err hidden {e1:.2e} pooled {e2:.2e} text_embeds {e3:.2e}");
    assert!(e1 <= TOL && e2 <= TOL && e3 <= TOL, "{e1} {e2} {e3}");
}

#[test]
fn clip_text_tiny_openai_naming() {
    let dev = Device::flex();
    let c = clip_cfg(&cfg("clip_text_openai_tiny"));
    let path = fixture("clip_text_openai_tiny.pth");
    let model = c.load(&path, Some(Naming::Original), &dev).expect("load OpenAI CLIP");
    let io = io("clip_text_openai_tiny");
    let out = model.forward(&ids(&io["input.ids"]), &dev).expect("forward");
    let e = max_abs(&values(out.text_embeds), &io["output.text_embeds"].data);
    println!("clip_text_openai_tiny (OpenAI names, OpenAI encode_text): max abs err {e:.2e}");
    assert!(e <= TOL, "{e}");
    // The naming is detected when not given.
    assert!(c.load(&path, None, &dev).is_ok());
}

#[test]
fn mae_tiny_hf() {
    let dev = Device::flex();
    let c = mae_cfg(&cfg("mae_tiny"));
    // The file is a ViTMAEForPreTraining: `vit.` prefix and decoder tensors.
    let model = c.load(&fixture("mae_tiny.safetensors"), None, &dev).expect("load HF MAE");
    let io = io("mae_tiny");
    let y = model.forward(pixels(&io["input.pixels"], &dev));
    assert_eq!(y.dims(), [2, c.num_tokens(), c.hidden_size]);
    let e = max_abs(&values(y), &io["output.last_hidden_state"].data);
    println!("mae_tiny (HF): max abs err {e:.2e}");
    assert!(e <= TOL, "{e}");
    // The stored table is MAE's sin-cos; ours generates the same.
    let ours = nn::sincos_2d(c.hidden_size, c.grid(), true);
    let e = max_abs(&ours, &io["output.sincos"].data);
    assert!(e <= 1e-6, "sin-cos table differs by {e}");
}

#[test]
fn mae_tiny_timm_naming() {
    let dev = Device::flex();
    let c = mae_cfg(&cfg("mae_tiny")).for_naming(Naming::Original);
    assert_eq!(c.layer_norm_eps, 1e-6);
    let model = c.load(&fixture("mae_tiny.pth"), None, &dev).expect("load timm-named MAE {model: ...}");
    let io = io("mae_tiny");
    let e = max_abs(
        &values(model.forward(pixels(&io["input.pixels"], &dev))),
        &io["output.last_hidden_state_eps1e-6"].data,
    );
    println!("mae_tiny (timm names, qkv split, eps 1e-6): max abs err {e:.2e}");
    assert!(e <= TOL, "{e}");
}

#[test]
fn dinov2_tiny_hf_all_sizes() {
    let dev = Device::flex();
    let c = cfg("dinov2_tiny");
    let io = io("dinov2_tiny");
    for s in [70usize, 42, 56] {
        let dc = dino_cfg(&c, s);
        let model = dc.load(&fixture("dinov2_tiny.safetensors"), None, &dev).expect("load HF DINOv2");
        let y = model.forward(pixels(&io[&format!("input.pixels_{s}")], &dev));
        assert_eq!(y.dims(), [2, dc.num_tokens(), dc.hidden_size]);
        let e = max_abs(&values(y), &io[&format!("output.last_hidden_state_{s}")].data);
        println!("dinov2_tiny (HF) at {s}×{s} (grid 5 → {}): max abs err {e:.2e}", s / 14);
        assert!(e <= TOL, "size {s}: {e}");
    }
}

#[test]
fn dinov2_tiny_torch_hub_naming() {
    let dev = Device::flex();
    let c = cfg("dinov2_tiny");
    let io = io("dinov2_tiny");
    for s in [70usize, 42] {
        let model =
            dino_cfg(&c, s).load(&fixture("dinov2_tiny.pth"), None, &dev).expect("load torch-hub DINOv2");
        let e = max_abs(
            &values(model.forward(pixels(&io[&format!("input.pixels_{s}")], &dev))),
            &io[&format!("output.last_hidden_state_{s}")].data,
        );
        println!("dinov2_tiny (torch-hub names, qkv split) at {s}: max abs err {e:.2e}");
        assert!(e <= TOL, "size {s}: {e}");
    }
}

#[test]
fn dinov2_torch_hub_interpolation_convention() {
    let c = cfg("dinov2_tiny");
    let io = io("dinov2_tiny");
    let w = read_checkpoint(&fixture("dinov2_tiny.safetensors")).expect("weights");
    let stored = &w["embeddings.position_embeddings"].data;
    for s in [42usize, 56] {
        let hub = dino_cfg(&c, s).with_interpolation(PosInterpolation::TorchHub).resample_positions(stored);
        let e = max_abs(&hub, &io[&format!("output.pos_hub_{s}")].data);
        let hf = dino_cfg(&c, s).resample_positions(stored);
        let gap = max_abs(&hf, &hub);
        println!(
            "dinov2 pos-embedding resampling at {s}: torch-hub convention err {e:.2e}; HF vs torch-hub differ by {gap:.2e}"
        );
        assert!(e <= 1e-5, "{e}");
        assert!(gap > 1e-3, "the two conventions should differ");
    }
}

#[test]
fn clip_tokenizer_matches_openai() {
    let text = std::fs::read_to_string(fixture("clip_tokens.json")).expect("tokens fixture");
    let v: serde_json::Value = serde_json::from_str(&text).expect("json");
    let tok = encoders::ClipTokenizer::new(77);
    let cases = v["cases"].as_array().expect("cases");
    assert!(cases.len() >= 8);
    for case in cases {
        let t = case["text"].as_str().expect("text");
        let want: Vec<u32> =
            case["ids"].as_array().expect("ids").iter().map(|x| x.as_u64().expect("id") as u32).collect();
        assert_eq!(tok.encode(t), want, "text {t:?}");
        let padded = tok.encode_padded(t);
        assert_eq!(padded.len(), 77);
    }
}

/// Full-size configs with random weights. Needs the files of
/// `python scripts/encoders_parity.py --full DIR` (≈1.4 GB) and takes minutes:
/// `ENCODERS_FULL_FIXTURES=DIR cargo test -p encoders --release --test parity -- --ignored --nocapture`
#[test]
#[ignore = "needs ~1.4 GB of full-size fixtures from scripts/encoders_parity.py --full"]
fn full_size_parity() {
    let dir = PathBuf::from(std::env::var("ENCODERS_FULL_FIXTURES").expect("set ENCODERS_FULL_FIXTURES"));
    let dev = Device::flex();
    let rd = |n: &str| read_checkpoint(&dir.join(format!("{n}_io.safetensors"))).expect("io");
    let model =
        ClipTextConfig::paper().load(&dir.join("clip_text_full.safetensors"), None, &dev).expect("clip");
    let o = rd("clip_text_full");
    let out = model.forward(&ids(&o["input.ids"]), &dev).expect("forward");
    println!(
        "CLIP text B/32 full: text_embeds max abs err {:.2e}",
        max_abs(&values(out.text_embeds), &o["output.text_embeds"].data)
    );
    let model = MaeConfig::paper().load(&dir.join("mae_full.safetensors"), None, &dev).expect("mae");
    let o = rd("mae_full");
    println!(
        "MAE B/16 full: max abs err {:.2e}",
        max_abs(
            &values(model.forward(pixels(&o["input.pixels"], &dev))),
            &o["output.last_hidden_state"].data
        )
    );
    let o = rd("dinov2_full");
    for s in [224usize, 196] {
        let model = Dinov2Config::paper()
            .with_input_size(s)
            .load(&dir.join("dinov2_full.safetensors"), None, &dev)
            .expect("dinov2");
        let y = model.forward(pixels(&o[&format!("input.pixels_{s}")], &dev));
        println!(
            "DINOv2 B/14 full at {s}: max abs err {:.2e}",
            max_abs(&values(y), &o[&format!("output.last_hidden_state_{s}")].data)
        );
    }
}
