//! The episode format on generated data: round trip, determinism, camera/rendering consistency,
//! and one test per kind of malformed input (each error must name the file and the field).

use datasets::format::{ARRAYS_FILE, EPISODE_FILE, MANIFEST_FILE, read_episode};
use datasets::synth::{JOINT_RGB, SynthConfig, generate};
use datasets::{Benchmark, DatasetError};
use safetensors::{Dtype, SafeTensors};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("exo2egopose-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn small(episodes: usize, seed: u64) -> SynthConfig {
    SynthConfig { episodes, seed, image_size: 32, ..SynthConfig::default() }
}

fn make(name: &str, episodes: usize, seed: u64) -> PathBuf {
    let d = tmp(name);
    generate(&d, &small(episodes, seed), &|_, _| {}).expect("generate");
    d
}

fn hashes(root: &Path) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("read_dir") {
            let p = e.expect("entry").path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(root).expect("prefix").to_string_lossy().into_owned();
                out.insert(rel, util::fsio::sha256_file(&p).expect("read"));
            }
        }
    }
    out
}

#[test]
fn generated_benchmark_round_trips_through_the_reader() {
    let d = make("roundtrip", 3, 5);
    let b = Benchmark::open(&d).expect("open");
    assert_eq!(b.manifest.benchmark, "synthetic");
    assert_eq!(b.manifest.counts.episodes, 3);
    assert_eq!((b.split("train").len(), b.split("val").len(), b.split("test").len()), (1, 1, 1));
    let mut frames = 0;
    for e in &b.manifest.episodes {
        let ep = b.load_episode(&e.id).expect("load");
        frames += ep.num_frames();
        assert_eq!(ep.poses.len(), ep.num_frames());
        assert!(!ep.meta.instructions.is_empty());
        assert_eq!(ep.meta.exo.len(), 1);
        // Invalid joints are zero.
        for (p, v) in ep.poses.iter().zip(&ep.valid) {
            for j in 0..42 {
                if !v[j] {
                    assert_eq!(p[j], [0.0; 3]);
                }
            }
        }
    }
    assert_eq!(frames, b.manifest.counts.frames);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn same_seed_gives_identical_bytes_and_another_seed_does_not() {
    let a = make("det-a", 2, 11);
    let b = make("det-b", 2, 11);
    let c = make("det-c", 2, 12);
    let (ha, hb, hc) = (hashes(&a), hashes(&b), hashes(&c));
    assert!(ha.len() > 10);
    assert_eq!(ha, hb);
    assert_ne!(ha.get(MANIFEST_FILE), None);
    assert_ne!(ha, hc);
    for d in [a, b, c] {
        std::fs::remove_dir_all(&d).ok();
    }
}

#[test]
fn a_joint_projection_lands_on_its_drawn_pixel() {
    let d = make("pixels", 1, 3);
    let b = Benchmark::open(&d).expect("open");
    let ep = b.load_episode(&b.manifest.episodes[0].id).expect("load");
    let k = ep.meta.ego.intrinsics;
    let (mut hit, mut total) = (0, 0);
    for t in 0..ep.num_frames() {
        let img = datasets::image::read_image(&ep.ego_frame_path(t)).expect("frame");
        for j in 0..42 {
            if !ep.valid[t][j] {
                continue;
            }
            let [u, v] = k.project(ep.poses[t][j].map(f64::from)).expect("valid joints are in front");
            total += 1;
            let px = img.get(u.floor() as u32, v.floor() as u32);
            // A joint marker may be covered by a joint of the other hand or by a bone more than
            // 40 mm nearer (self-occlusion does not make a joint invalid, as in multi-view
            // annotation); everything else must show the marker colour.
            if JOINT_RGB.contains(&px) {
                hit += 1;
            }
        }
    }
    assert!(total > 100, "too few valid joints: {total}");
    assert!(hit as f64 >= 0.93 * total as f64, "{hit}/{total} valid joints on a joint-coloured pixel");
    std::fs::remove_dir_all(&d).ok();
}

/// One episode directory to corrupt.
fn corrupt_case(name: &str) -> (PathBuf, PathBuf) {
    let d = make(name, 1, 9);
    let ep = d.join("episodes").join("ep0000");
    (d, ep)
}

fn expect_err(r: Result<datasets::Episode, DatasetError>) -> DatasetError {
    match r {
        Ok(_) => panic!("malformed episode was accepted"),
        Err(e) => e,
    }
}

/// Rewrites `arrays.safetensors` with `f` applied to the raw tensors.
fn rewrite_arrays(ep: &Path, f: impl Fn(&str, Vec<usize>, Vec<u8>) -> (Vec<usize>, Vec<u8>)) {
    struct T(Dtype, Vec<usize>, Vec<u8>);
    impl safetensors::View for &T {
        fn dtype(&self) -> Dtype {
            self.0
        }
        fn shape(&self) -> &[usize] {
            &self.1
        }
        fn data(&self) -> std::borrow::Cow<'_, [u8]> {
            std::borrow::Cow::Borrowed(&self.2)
        }
        fn data_len(&self) -> usize {
            self.2.len()
        }
    }
    let path = ep.join(ARRAYS_FILE);
    let bytes = std::fs::read(&path).expect("read arrays");
    let st = SafeTensors::deserialize(&bytes).expect("arrays");
    let mut out = Vec::new();
    for (name, view) in st.tensors() {
        let (shape, data) = f(&name, view.shape().to_vec(), view.data().to_vec());
        out.push((name, T(view.dtype(), shape, data)));
    }
    let new = safetensors::serialize(out.iter().map(|(k, v)| (k.as_str(), v)), None).expect("serialise");
    std::fs::write(&path, new).expect("write arrays");
}

#[test]
fn missing_frame_file_names_the_file_and_frame() {
    let (d, ep) = corrupt_case("missing");
    std::fs::remove_file(ep.join("ego").join("000003.png")).expect("rm");
    let e = expect_err(read_episode(&ep));
    let msg = e.to_string();
    assert!(msg.contains("000003.png") && msg.contains("frame 3") && msg.contains("`ego.frames`"), "{msg}");
    std::fs::remove_file(ep.join(ARRAYS_FILE)).expect("rm");
    let msg = expect_err(read_episode(&ep)).to_string();
    assert!(msg.contains(ARRAYS_FILE) && msg.contains("ep0000"), "{msg}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_frame_of_another_size_names_the_file_the_frame_and_both_sizes() {
    let (d, ep) = corrupt_case("frame-size");
    // A valid PNG of another size in place of ego frame 4.
    let small = image::RgbImage::from_pixel(10, 7, image::Rgb([1, 2, 3]));
    small.save(ep.join("ego").join("000004.png")).expect("write png");
    let msg = expect_err(read_episode(&ep)).to_string();
    for part in ["000004.png", "ep0000", "frame 4", "`ego.frames`", "10×7", "32×32"] {
        assert!(msg.contains(part), "`{part}` missing from: {msg}");
    }
    // A file that is not an image at all.
    std::fs::write(ep.join("ego").join("000004.png"), b"not an image").expect("write");
    let msg = expect_err(read_episode(&ep)).to_string();
    assert!(msg.contains("000004.png") && msg.contains("not a readable ego image"), "{msg}");
    std::fs::remove_dir_all(&d).ok();
    // An exo frame of another size.
    let (d, ep) = corrupt_case("exo-frame-size");
    small.save(ep.join("exo0").join("000002.png")).expect("write png");
    let msg = expect_err(read_episode(&ep)).to_string();
    assert!(msg.contains("000002.png") && msg.contains("`exo[0].frames`") && msg.contains("10×7"), "{msg}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn wrong_array_shape_names_the_array() {
    let (d, ep) = corrupt_case("shape");
    rewrite_arrays(&ep, |name, shape, data| {
        if name == "ego_extrinsics" {
            // [N,3,4] → [N,12]
            (vec![shape[0], 12], data)
        } else {
            (shape, data)
        }
    });
    let msg = expect_err(read_episode(&ep)).to_string();
    assert!(
        msg.contains(ARRAYS_FILE) && msg.contains("`ego_extrinsics`") && msg.contains("[3, 4]")
            || msg.contains("3, 4]"),
        "{msg}"
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn nan_coordinate_of_a_valid_joint_names_frame_and_field() {
    let (d, ep) = corrupt_case("nan");
    let before = read_episode(&ep).expect("valid before");
    let (t, j) = (0..before.num_frames())
        .flat_map(|t| (0..42).map(move |j| (t, j)))
        .find(|&(t, j)| before.valid[t][j])
        .expect("some valid joint");
    rewrite_arrays(&ep, |name, shape, mut data| {
        if name == "pose_mm" {
            let i = ((t * 42 + j) * 3 + 1) * 4;
            data[i..i + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        }
        (shape, data)
    });
    let msg = expect_err(read_episode(&ep)).to_string();
    assert!(
        msg.contains(&format!("frame {t}")) && msg.contains("`pose_mm`") && msg.contains("non-finite"),
        "{msg}"
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn frame_count_mismatch_names_the_array_and_both_counts() {
    let (d, ep) = corrupt_case("count");
    let n = read_episode(&ep).expect("valid").num_frames();
    rewrite_arrays(&ep, |name, mut shape, data| {
        if name == "pose_valid" {
            shape[0] -= 1;
            let keep = shape.iter().product::<usize>();
            return (shape, data[..keep].to_vec());
        }
        (shape, data)
    });
    let msg = expect_err(read_episode(&ep)).to_string();
    assert!(
        msg.contains("`pose_valid`")
            && msg.contains(&format!("{} frames", n - 1))
            && msg.contains(&n.to_string()),
        "{msg}"
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn unknown_joint_count_is_refused() {
    let (d, ep) = corrupt_case("joints");
    rewrite_arrays(&ep, |name, shape, data| {
        if name == "pose_mm" {
            // Keep only the first 21 joints of each frame.
            let n = shape[0];
            let mut out = Vec::new();
            for t in 0..n {
                out.extend_from_slice(&data[t * 42 * 12..t * 42 * 12 + 21 * 12]);
            }
            return (vec![n, 21, 3], out);
        }
        (shape, data)
    });
    let msg = expect_err(read_episode(&ep)).to_string();
    assert!(msg.contains("`pose_mm`") && msg.contains("21 joints"), "{msg}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn bad_json_names_the_file_and_field() {
    let (d, ep) = corrupt_case("json");
    let path = ep.join(EPISODE_FILE);
    let text = std::fs::read_to_string(&path).expect("read");
    std::fs::write(&path, &text[..text.len() / 2]).expect("truncate");
    let msg = expect_err(read_episode(&ep)).to_string();
    assert!(msg.contains(EPISODE_FILE) && msg.contains("invalid JSON"), "{msg}");
    // A missing key is named.
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v.as_object_mut().expect("object").remove("fps");
    std::fs::write(&path, serde_json::to_string(&v).expect("json")).expect("write");
    let e = expect_err(read_episode(&ep));
    assert_eq!(e.field.as_deref(), Some("fps"), "{e}");
    // Manifest: counts that do not add up.
    std::fs::write(&path, &text).expect("restore");
    let mpath = d.join(MANIFEST_FILE);
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&mpath).expect("read")).expect("json");
    m["counts"]["frames"] = serde_json::json!(1);
    std::fs::write(&mpath, serde_json::to_string(&m).expect("json")).expect("write");
    let e = Benchmark::open(&d).expect_err("bad counts accepted");
    assert!(e.to_string().contains(MANIFEST_FILE) && e.field.as_deref() == Some("counts.frames"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn output_directory_with_content_is_never_overwritten() {
    let d = tmp("nooverwrite");
    std::fs::create_dir_all(&d).expect("mkdir");
    std::fs::write(d.join("mine.txt"), "user data").expect("write");
    let e = generate(&d, &small(1, 0), &|_, _| {}).expect_err("overwrote a non-empty directory");
    assert!(e.to_string().contains("not empty"));
    assert_eq!(std::fs::read_to_string(d.join("mine.txt")).expect("kept"), "user data");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn generation_into_an_empty_directory_leaves_no_temporary_sibling() {
    let d = tmp("emptyout");
    std::fs::create_dir_all(&d).expect("mkdir");
    generate(&d, &small(1, 3), &|_, _| {}).expect("generate into an empty directory");
    assert!(d.join(MANIFEST_FILE).is_file());
    let name = d.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let parent = d.parent().expect("parent");
    let leftovers: Vec<String> = std::fs::read_dir(parent)
        .expect("ls")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| util::fsio::is_temp_name(n) && n.starts_with(&format!(".{name}.")))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    assert!(!parent.join(format!("{name}.old")).exists());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn the_two_validity_rules_differ_only_where_the_ego_camera_misses_a_joint() {
    use datasets::synth::ValidityRule;
    let ego = tmp("rule-ego");
    let multi = tmp("rule-multi");
    generate(&ego, &small(3, 9), &|_, _| {}).expect("generate ego");
    let cfg = SynthConfig { validity: ValidityRule::MultiView, ..small(3, 9) };
    let summary = generate(&multi, &cfg, &|_, _| {}).expect("generate multi-view");
    assert!(summary.valid_unseen_joints > 0.05, "{summary}");
    let (be, bm) = (Benchmark::open(&ego).expect("open"), Benchmark::open(&multi).expect("open"));
    assert_eq!(bm.manifest.source["validity"], "multi-view");
    let (mut unseen_valid, mut total) = (0usize, 0usize);
    for e in &be.manifest.episodes {
        let (a, b) = (be.load_episode(&e.id).expect("ego"), bm.load_episode(&e.id).expect("multi"));
        // Same scene, same cameras, same ego visibility: only the rule differs.
        assert_eq!(a.ego_visible, b.ego_visible);
        for t in 0..a.num_frames() {
            for j in 0..42 {
                total += 1;
                // Under `ego` a valid joint is always seen by the ego camera.
                assert!(!a.valid[t][j] || a.ego_visible[t][j], "{} frame {t} joint {j}", e.id);
                // A joint valid under `ego` is valid under `multi-view`, with the same value.
                if a.valid[t][j] {
                    assert!(b.valid[t][j]);
                    assert_eq!(a.poses[t][j], b.poses[t][j]);
                }
                unseen_valid += (b.valid[t][j] && !b.ego_visible[t][j]) as usize;
            }
        }
    }
    assert!(unseen_valid * 20 > total, "{unseen_valid} of {total} valid joints outside the ego view");
}

#[test]
fn an_episode_without_the_visibility_array_reads_it_as_the_validity() {
    let d = make("novis", 3, 4);
    let ep_dir = d.join("episodes").join("ep0000");
    let before = read_episode(&ep_dir).expect("read");
    // Drop the array: the reader falls back to the validity.
    let path = ep_dir.join(ARRAYS_FILE);
    let bytes = std::fs::read(&path).expect("read");
    let st = SafeTensors::deserialize(&bytes).expect("safetensors");
    let kept: Vec<(String, safetensors::tensor::TensorView<'_>)> = st
        .names()
        .into_iter()
        .filter(|n| *n != "ego_visible")
        .map(|n| (n.to_string(), st.tensor(n).expect("tensor")))
        .collect();
    assert_eq!(kept.len(), 3);
    let out = safetensors::serialize(kept, None).expect("serialise");
    std::fs::write(&path, out).expect("write");
    let after = read_episode(&ep_dir).expect("read without ego_visible");
    assert_eq!(after.valid, before.valid);
    assert_eq!(after.ego_visible, after.valid);
}

#[test]
fn a_visibility_flag_other_than_0_or_1_names_the_array() {
    let d = make("badvis", 3, 4);
    let ep_dir = d.join("episodes").join("ep0000");
    rewrite_arrays(&ep_dir, |name, shape, mut data| {
        if name == "ego_visible" {
            data[5] = 7;
        }
        (shape, data)
    });
    let e = expect_err(read_episode(&ep_dir));
    let msg = e.to_string();
    assert!(msg.contains("ego_visible") && msg.contains("frame 0") && msg.contains("joint 5"), "{msg}");
}

#[test]
fn projected_visibility_keeps_the_valid_joints_inside_the_image() {
    let k = hands::Intrinsics::from_fov(64, 64, 60.0);
    let mut pose = [[0.0f32; 3]; 42];
    let mut valid = [true; 42];
    pose[0] = [0.0, 0.0, 500.0]; // centre
    pose[1] = [2000.0, 0.0, 500.0]; // right of the image
    pose[2] = [0.0, 0.0, -500.0]; // behind the camera
    pose[3] = [10.0, 10.0, 500.0];
    valid[3] = false; // inside but not valid
    let v = datasets::format::projected_visibility(&pose, &valid, &k);
    assert_eq!(&v[..4], &[true, false, false, false]);
}
