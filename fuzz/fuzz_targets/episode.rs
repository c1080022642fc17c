//! The episode reader (`datasets::format`): a benchmark of one valid two-frame episode whose
//! `manifest.json` or `episode.json` is edited, then opened and loaded.
#![no_main]

use datasets::format::{EgoCamera, EpisodeEntry, EpisodeMeta, Instruction, make_manifest, write_episode, write_manifest};
use datasets::image::{RgbImage, write_png};
use hands::{Intrinsics, NUM_JOINTS, Rigid};
use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::OnceLock;

fn fixture() -> &'static (PathBuf, Vec<Vec<u8>>) {
    static F: OnceLock<(PathBuf, Vec<Vec<u8>>)> = OnceLock::new();
    F.get_or_init(|| {
        let root = exo2egopose_fuzz::scratch("episode");
        let dir = root.join("episodes/ep0");
        let meta = EpisodeMeta {
            id: "ep0".into(),
            fps: 15.0,
            num_frames: 2,
            ego: EgoCamera { frames: "ego".into(), ext: "png".into(), intrinsics: Intrinsics::from_fov(8, 6, 90.0) },
            exo: vec![],
            instructions: vec![Instruction { text: "pick up the cup".into(), start: 0, end: 1 }],
        };
        let pose = [[1.0f32, 2.0, 300.0]; NUM_JOINTS];
        write_episode(&dir, &meta, &[pose; 2], &[[true; NUM_JOINTS]; 2], &[Rigid::IDENTITY; 2]).expect("episode");
        for t in 0..2 {
            let p = datasets::format::frame_path(&dir, "ego", t, "png");
            std::fs::create_dir_all(p.parent().expect("parent")).expect("dir");
            write_png(&p, &RgbImage::filled(8, 6, [1, 2, 3])).expect("png");
        }
        let m = make_manifest("fuzz", 15.0, vec![EpisodeEntry { id: "ep0".into(), split: "train".into(), num_frames: 2 }], serde_json::json!({}));
        write_manifest(&root, &m).expect("manifest");
        let bases = vec![
            std::fs::read(root.join("manifest.json")).expect("read"),
            std::fs::read(dir.join("episode.json")).expect("read"),
        ];
        (root, bases)
    })
}

fuzz_target!(|data: &[u8]| {
    let (root, bases) = fixture();
    let Some((which, bytes)) = exo2egopose_fuzz::edit(data, bases) else { return };
    let path = if which == 0 { root.join("manifest.json") } else { root.join("episodes/ep0/episode.json") };
    std::fs::write(&path, &bytes).expect("write");
    if let Ok(b) = datasets::Benchmark::open(root) {
        for id in b.split("train").to_vec() {
            let _ = b.load_episode(&id);
        }
    }
    let _ = datasets::format::read_episode(&root.join("episodes/ep0"));
    std::fs::write(&path, &bases[which]).expect("restore");
});
