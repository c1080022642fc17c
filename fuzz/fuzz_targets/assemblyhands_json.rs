//! The AssemblyHands JSON files (`ego_data`, `joint_3d`, `ego_calib`) and the exo `calib.txt`:
//! one of them edited, then the whole reader run on the fixture.
#![no_main]

use exo2egopose_fuzz::assemblyhands::{Fixture, VAL_SEQ, ann, write_fixture_upto};
use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::OnceLock;

fn fixture() -> &'static (Fixture, Vec<PathBuf>, Vec<Vec<u8>>) {
    static F: OnceLock<(Fixture, Vec<PathBuf>, Vec<Vec<u8>>)> = OnceLock::new();
    F.get_or_init(|| {
        let f = write_fixture_upto("fuzz-json", 580);
        exo2egopose_fuzz::compact_json(&f.src.join("annotations"));
        let paths = vec![
            ann(&f.src, "val", "ego_data"),
            ann(&f.src, "val", "joint_3d"),
            ann(&f.src, "val", "ego_calib"),
            f.src.join("videos/exo_videos_rectified").join(VAL_SEQ).join("calib.txt"),
        ];
        let bases = paths.iter().map(|p| std::fs::read(p).expect("read")).collect();
        (f, paths, bases)
    })
}

fuzz_target!(|data: &[u8]| {
    let (f, paths, bases) = fixture();
    let Some((which, bytes)) = exo2egopose_fuzz::edit(data, bases) else { return };
    std::fs::write(&paths[which], &bytes).expect("write");
    let opts = datasets::prepare::assemblyhands::Options { exo_frames: Some(f.exo.clone()), ..Default::default() };
    let _ = datasets::prepare::assemblyhands::read(&f.src, &opts);
    std::fs::write(&paths[which], &bases[which]).expect("restore");
});
