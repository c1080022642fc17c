//! The Ego-Exo4D files (takes, splits, raw hand annotation, camera pose, atomic descriptions,
//! processed GT): the committed example of docs/datasets.md with one file edited, then the
//! whole reader run (on the raw labels, or on the processed GT for that file).
#![no_main]

use datasets::image::{RgbImage, write_png};
use datasets::prepare::egoexo4d::{Annotations, Options, read};
use libfuzzer_sys::fuzz_target;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const TAKE: &str = "upenn_0710_Guitar_1_6";
const UID: &str = "0df55687-74be-4dbf-aebe-fe0951b17ecf";

struct Fx {
    src: PathBuf,
    ego: PathBuf,
    exo: PathBuf,
    paths: Vec<PathBuf>,
    bases: Vec<Vec<u8>>,
}

fn frames(dir: &Path, w: u32, h: u32) {
    std::fs::create_dir_all(dir).expect("dir");
    for f in 3460..3481 {
        write_png(&dir.join(format!("{f:06}.png")), &RgbImage::filled(w, h, [9, 9, 9])).expect("png");
    }
}

fn fixture() -> &'static Fx {
    static F: OnceLock<Fx> = OnceLock::new();
    F.get_or_init(|| {
        let root = exo2egopose_fuzz::scratch("egoexo4d");
        let src = root.join("src");
        let committed = Path::new(env!("CARGO_MANIFEST_DIR")).join("../crates/datasets/tests/fixtures/egoexo4d");
        exo2egopose_fuzz::copy_tree(&committed, &src);
        let (ego, exo) = (root.join("ego"), root.join("exo"));
        frames(&ego.join(TAKE), 512, 512);
        frames(&exo.join(TAKE).join("cam01"), 64, 48);
        let paths = vec![
            src.join("takes.json"),
            src.join("annotations/splits.json"),
            src.join(format!("annotations/ego_pose/train/hand/annotation/{UID}.json")),
            src.join(format!("annotations/ego_pose/train/camera_pose/{UID}.json")),
            src.join("annotations/atomic_descriptions_train.json"),
            src.join("processed/ego_pose_gt_anno_train_public.json"),
        ];
        let bases = paths.iter().map(|p| std::fs::read(p).expect("read")).collect();
        Fx { src, ego, exo, paths, bases }
    })
}

fuzz_target!(|data: &[u8]| {
    let f = fixture();
    let Some((which, bytes)) = exo2egopose_fuzz::edit(data, &f.bases) else { return };
    std::fs::write(&f.paths[which], &bytes).expect("write");
    let opts = Options {
        annotations: Annotations::Manual,
        before_s: 0.0,
        after_s: 0.1,
        ego_frames: Some(f.ego.clone()),
        exo_frames: Some(f.exo.clone()),
        processed: (which == 5).then(|| f.src.join("processed")),
        ..Options::default()
    };
    let _ = read(&f.src, &opts);
    std::fs::write(&f.paths[which], &f.bases[which]).expect("restore");
});
