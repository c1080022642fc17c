//! The EgoMe annotation file and a labeler's pose file: the example pair of docs/datasets.md
//! with a pose file labelling every frame, one of the two files edited, then the whole reader run.
#![no_main]

use datasets::image::{RgbImage, write_png};
use datasets::prepare::egome::{Options, read};
use libfuzzer_sys::fuzz_target;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const EGO: &str = "JS3-R3-20240827_TRUE_240827161617_ego";
const EXO: &str = "JS3-R3-20240827_TRUE_240827161617_exo";

struct Fx {
    src: PathBuf,
    frames: PathBuf,
    paths: Vec<PathBuf>,
    bases: Vec<Vec<u8>>,
}

fn frames(dir: &Path, n: usize) {
    std::fs::create_dir_all(dir).expect("dir");
    for f in 0..n {
        write_png(&dir.join(format!("{f:06}.png")), &RgbImage::filled(8, 6, [5, 5, 5])).expect("png");
    }
}

fn fixture() -> &'static Fx {
    static F: OnceLock<Fx> = OnceLock::new();
    F.get_or_init(|| {
        let root = exo2egopose_fuzz::scratch("egome");
        let src = root.join("src");
        let step = |order: i64, span: [f64; 2], text: &str| {
            json!({"Step order": order, "Step timestamp": span, "Step discription": text})
        };
        let annotations = json!({"annotations": {
            EXO: {"View": "Exo", "Match video": EGO, "Duration": 14.2,
                  "Coarse-level": "The person pours water into a cup and stirs it.",
                  "Fine-level": [step(1, [0.8, 6.1], "pick up the kettle and pour water into the cup"),
                                 step(2, [6.1, 12.9], "stir the water with a spoon")],
                  "Video type": "exo", "Scene": "kitchen", "Action": "make a drink", "Split": "train"},
            EGO: {"View": "Ego", "Match video": EXO, "Duration": 11.5,
                  "Coarse-level": "I pour water into a cup and stir it.",
                  "Fine-level": [step(1, [0.5, 5.0], "T: pick up the kettle and pour water into the cup"),
                                 step(2, [5.0, 10.8], "T: stir the water with a spoon")],
                  "Video type": "ego", "Scene": "kitchen", "Action": "make a drink", "Split": "train"}}});
        let hand: Vec<[f64; 3]> = (0..21).map(|j| [j as f64, 10.0, 400.0]).collect();
        let poses = json!({"video": EGO, "fps": 30.0, "num_frames": 345, "width": 8, "height": 6,
            "intrinsics": {"fx": 10.0, "fy": 10.0, "cx": 4.0, "cy": 3.0},
            "frames": (0..345).map(|f| json!({"frame": f, "hands": [
                {"side": "right", "score": 0.9, "joints_mm": hand, "joint_valid": vec![1; 21]}]})).collect::<Vec<_>>()});
        let paths = vec![src.join("annotations/train.json"), src.join(format!("poses/{EGO}.json"))];
        for (p, v) in paths.iter().zip([&annotations, &poses]) {
            std::fs::create_dir_all(p.parent().expect("parent")).expect("dir");
            std::fs::write(p, serde_json::to_vec(v).expect("json")).expect("write");
        }
        let fr = root.join("frames");
        frames(&fr.join(EGO), 345);
        frames(&fr.join(EXO), 426);
        let bases = paths.iter().map(|p| std::fs::read(p).expect("read")).collect();
        Fx { src, frames: fr, paths, bases }
    })
}

fuzz_target!(|data: &[u8]| {
    let f = fixture();
    let Some((which, bytes)) = exo2egopose_fuzz::edit(data, &f.bases) else { return };
    std::fs::write(&f.paths[which], &bytes).expect("write");
    let opts = Options { ego_frames: Some(f.frames.clone()), exo_frames: Some(f.frames.clone()), ..Options::default() };
    let _ = read(&f.src, &opts);
    std::fs::write(&f.paths[which], &f.bases[which]).expect("restore");
});
