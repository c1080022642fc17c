//! The feature cache: extraction with the tiny encoders, write/read round trip, stale-cache
//! refusal, resume after an interruption.

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use encoders::cache::CacheManifest;
use encoders::{
    CacheWriter, DatasetId, EncoderError, EncoderSettings, EpisodeFrames, FeatureCache, Frame, Preset,
    extract_episode,
};

/// A synthetic frame whose content depends on the file name (no files needed).
fn decode(path: &Path) -> encoders::Result<Frame> {
    let seed =
        path.to_string_lossy().bytes().fold(7u32, |h, b| h.wrapping_mul(31).wrapping_add(u32::from(b)));
    let (w, h) = (80usize, 64usize);
    let data = (0..w * h * 3).map(|i| ((i as u32).wrapping_mul(seed) >> 7) as u8).collect();
    Ok(Frame { width: w, height: h, data })
}

fn episode(id: &str, t: usize) -> EpisodeFrames {
    EpisodeFrames {
        id: id.into(),
        ego: (0..t).map(|i| PathBuf::from(format!("{id}/ego/{i:06}.png"))).collect(),
        exo: vec![(0..t + 2).map(|i| PathBuf::from(format!("{id}/exo0/{i:06}.png"))).collect()],
        instructions: vec![
            "grasp the red cube with the right hand".into(),
            "place it on the blue plate".into(),
        ],
    }
}

fn dataset() -> DatasetId {
    DatasetId { name: "synthetic".into(), fingerprint: "abc".into() }
}

#[test]
fn extract_write_read_round_trip() {
    let dev = Device::flex();
    let settings = EncoderSettings::new(Preset::Tiny, 3);
    let set = settings.load(&dev).expect("tiny encoders");
    let spec = set.cache_spec(dataset());
    assert_eq!(spec, settings.cache_spec(dataset()).expect("spec without building"));
    let dir = tempfile::tempdir().expect("tempdir");
    let mut w = CacheWriter::create_or_resume(dir.path(), spec.clone()).expect("writer");
    let ep = episode("ep0", 5);
    let mut done = 0;
    let f = extract_episode(&set, &ep, 4, &decode, &mut |n| done += n).expect("extract");
    assert_eq!(done, ep.num_frames());
    assert_eq!(f.ego_mae.shape, vec![5, 17, 64]);
    assert_eq!(f.ego_dinov2.shape, vec![5, 17, 64]);
    assert_eq!(f.exo_mae[0].shape, vec![7, 17, 64]);
    assert_eq!(f.exo_cls(0).expect("view 0").shape, vec![7, 64]);
    assert_eq!(f.text.shape, vec![2, 64]);
    // The exo tokens equal the ego MAE tokens of the same image.
    let same = episode("ep0", 1);
    let g = extract_episode(
        &set,
        &EpisodeFrames { exo: vec![same.ego.clone()], ..same },
        4,
        &decode,
        &mut |_| {},
    )
    .expect("extract");
    let d = g.ego_mae.data[..17 * 64]
        .iter()
        .zip(&g.exo_mae[0].data)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(d < 1e-5, "{d}");
    // Batching does not change the result.
    let f1 = extract_episode(&set, &ep, 1, &decode, &mut |_| {}).expect("extract batch 1");
    let d =
        f.ego_dinov2.data.iter().zip(&f1.ego_dinov2.data).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    assert!(d < 1e-4, "{d}");
    // Text rows are unit length.
    for row in f.text.data.chunks(64) {
        let n: f32 = row.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((n - 1.0).abs() < 1e-4, "{n}");
    }
    w.write_episode(&f).expect("write");
    let c = FeatureCache::open(dir.path(), &spec).expect("open");
    assert_eq!(c.episode_ids(), vec!["ep0".to_string()]);
    let r = c.load_episode("ep0").expect("load");
    assert_eq!(r.ego_mae.shape, f.ego_mae.shape);
    assert_eq!(r.instructions, ep.instructions);
    // Tokens are stored as f16: relative error ≤ 2^-11.
    for (a, b) in r.ego_mae.data.iter().zip(&f.ego_mae.data) {
        assert!((a - b).abs() <= 1e-3 * b.abs().max(1.0), "{a} vs {b}");
    }
    assert_eq!(r.text.data, f.text.data, "text embeddings are stored as f32");
    let t = r.ego_dinov2.to_tensor::<3>(&dev);
    assert_eq!(t.dims(), [5, 17, 64]);
}

#[test]
fn stale_cache_is_refused_with_reasons() {
    let dir = tempfile::tempdir().expect("tempdir");
    let spec = EncoderSettings::new(Preset::Tiny, 3).cache_spec(dataset()).expect("spec");
    CacheWriter::create_or_resume(dir.path(), spec.clone()).expect("writer");
    // Other seed → other random weights.
    let other = EncoderSettings::new(Preset::Tiny, 4).cache_spec(dataset()).expect("spec");
    let e = FeatureCache::open(dir.path(), &other).expect_err("stale cache opened");
    let msg = e.to_string();
    assert!(matches!(e, EncoderError::StaleCache { .. }), "{msg}");
    assert!(msg.contains("mae.checkpoint.seed") && msg.contains("clip.checkpoint.seed"), "{msg}");
    // The writer refuses it too.
    assert!(matches!(CacheWriter::create_or_resume(dir.path(), other), Err(EncoderError::StaleCache { .. })));
    // Other preprocessing / data.
    let mut moved = spec.clone();
    moved.dataset.fingerprint = "def".into();
    let msg = FeatureCache::open(dir.path(), &moved).expect_err("stale").to_string();
    assert!(msg.contains("dataset.fingerprint"), "{msg}");
    let paper = EncoderSettings::new(Preset::Paper, 3).cache_spec(dataset()).expect("spec");
    let msg = FeatureCache::open(dir.path(), &paper).expect_err("stale").to_string();
    assert!(msg.contains("mae.preprocess.crop") && msg.contains("mae.config.hidden_size"), "{msg}");
    // The same spec opens.
    assert!(FeatureCache::open(dir.path(), &spec).is_ok());
}

#[test]
fn checkpoint_hash_is_part_of_the_spec() {
    let dir = tempfile::tempdir().expect("tempdir");
    let fixtures = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let a = dir.path().join("clip.safetensors");
    std::fs::copy(fixtures.join("clip_text_tiny.safetensors"), &a).expect("copy");
    let mut s = EncoderSettings::new(Preset::Tiny, 3);
    s.clip = Some(a.clone());
    let spec1 = s.cache_spec(dataset()).expect("spec");
    let mut bytes = std::fs::read(&a).expect("read");
    let last = bytes.len() - 1;
    bytes[last] ^= 1; // one weight changes
    std::fs::write(&a, bytes).expect("write");
    let spec2 = s.cache_spec(dataset()).expect("spec");
    let diffs = spec1.differences(&spec2);
    assert_eq!(diffs.len(), 1, "{diffs:?}");
    assert!(diffs[0].starts_with("clip.checkpoint.sha256"), "{diffs:?}");
}

#[test]
fn interrupted_extraction_resumes() {
    let dev = Device::flex();
    let set = EncoderSettings::new(Preset::Tiny, 3).load(&dev).expect("tiny encoders");
    let spec = set.cache_spec(dataset());
    let dir = tempfile::tempdir().expect("tempdir");
    {
        let mut w = CacheWriter::create_or_resume(dir.path(), spec.clone()).expect("writer");
        let f = extract_episode(&set, &episode("ep0", 2), 8, &decode, &mut |_| {}).expect("extract");
        w.write_episode(&f).expect("write");
        // "Killed" while writing ep1: its temporary file is left behind.
        let target = dir.path().join("episodes/ep1.safetensors");
        std::fs::write(util::fsio::temp_sibling(&target), b"partial").expect("write");
    }
    let w = CacheWriter::create_or_resume(dir.path(), spec.clone()).expect("resume");
    assert_eq!(w.removed_temporaries().len(), 1, "the leftover is removed on resume");
    let left: Vec<_> = std::fs::read_dir(dir.path().join("episodes"))
        .expect("dir")
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(left, vec![std::ffi::OsString::from("ep0.safetensors")]);
    assert!(w.has_episode("ep0"));
    assert!(!w.has_episode("ep1"));
    let m: CacheManifest = w.manifest().clone();
    assert_eq!(m.episodes.len(), 1);
    // A damaged episode file is an error naming the file, not garbage.
    std::fs::write(dir.path().join("episodes/ep0.safetensors"), b"garbage").expect("write");
    let e =
        FeatureCache::open(dir.path(), &spec).expect("open").load_episode("ep0").expect_err("garbage loaded");
    assert!(e.to_string().contains("ep0.safetensors"), "{e}");
}
