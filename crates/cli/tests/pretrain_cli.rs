//! `exo2egopose pretrain-encoders` on the demo's benchmark reproduces the committed tiny
//! checkpoints (`crates/encoders/weights/`) tensor for tensor, and they load through the same
//! loader as official checkpoints.

mod common;
use common::*;

use std::path::{Path, PathBuf};

fn tensors(path: &Path) -> Vec<(String, Vec<usize>, Vec<u8>)> {
    let bytes = std::fs::read(path).expect("read");
    let st = safetensors::SafeTensors::deserialize(&bytes).expect("safetensors");
    let mut v: Vec<_> =
        st.tensors().into_iter().map(|(n, t)| (n, t.shape().to_vec(), t.data().to_vec())).collect();
    v.sort();
    v
}

/// Bit-exact only on a CPU whose matrix kernels round as those of the machine that made the
/// committed files (an AVX-512 x86-64): the gemm crate picks its SIMD kernel by CPU feature, so on
/// an AVX2-only CPU the losses differ from the 4th step in the 7th digit and the weights diverge.
/// Run with `cargo test -p exo2egopose --test pretrain_cli -- --ignored` (≈ 1–4 min).
#[test]
#[ignore = "bit-exact reproduction depends on the CPU's SIMD kernels; see the doc comment"]
fn pretrain_encoders_reproduces_the_committed_tiny_checkpoints() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("pretrain-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = dir.join("data");
    let synth = bin()
        .args(["synth", "--episodes", "48", "--image-size", "64", "--seed", "0", "--out"])
        .arg(&data)
        .output()
        .expect("synth");
    assert!(synth.status.success(), "{}", String::from_utf8_lossy(&synth.stderr));
    let out = dir.join("weights");
    let run =
        bin().args(["pretrain-encoders", "--data"]).arg(&data).arg("--out").arg(&out).output().expect("run");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let committed = Path::new(env!("CARGO_MANIFEST_DIR")).join("../encoders/weights");
    for name in ["mae_tiny.safetensors", "dinov2_tiny.safetensors", "clip_text_tiny.safetensors"] {
        let (a, b) = (tensors(&out.join(name)), tensors(&committed.join(name)));
        assert!(!a.is_empty());
        assert!(a == b, "{name}: the command's tensors differ from the committed ones");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The committed files load as the extractor loads official checkpoints.
#[test]
fn committed_tiny_checkpoints_load_as_official_ones() {
    let committed = Path::new(env!("CARGO_MANIFEST_DIR")).join("../encoders/weights");
    let dev = encoders::Device::flex();
    encoders::mae::MaeConfig::tiny().load(&committed.join("mae_tiny.safetensors"), None, &dev).expect("MAE");
    encoders::dinov2::Dinov2Config::tiny()
        .load(&committed.join("dinov2_tiny.safetensors"), None, &dev)
        .expect("DINOv2");
    encoders::ClipTextConfig::tiny()
        .load(&committed.join("clip_text_tiny.safetensors"), None, &dev)
        .expect("CLIP text");
}
