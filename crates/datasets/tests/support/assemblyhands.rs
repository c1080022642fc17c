//! A small AssemblyHands + Assembly101 download in the real schemas (the example records of the
//! toolkit's JSON files and Assembly101's CSVs, extended to two sequences and several segments),
//! shared by the reader's tests and the `prepare` command's tests.

#![allow(dead_code)]

use datasets::image::RgbImage;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

pub const TRAIN_SEQ: &str = "nusar-2021_action_both_9014-a23_9014_user_id_2021-02-02_142800";
pub const VAL_SEQ: &str = "nusar-2021_action_both_9081-c11b_9081_user_id_2021-02-12_161433";
pub const CAM: &str = "HMC_21179183";
pub const W: u32 = 64;
pub const H: u32 = 48;

/// The canonical right hand of the reference records (InterHand order, wrist last), mm.
pub const HAND: [[f64; 3]; 21] = [
    [32.0, 0.0, 12.0],
    [25.0, -15.0, 10.0],
    [15.0, -30.0, 8.0],
    [0.0, -45.0, 5.0],
    [11.0, 100.0, 0.0],
    [10.0, 82.0, 0.0],
    [8.0, 60.0, 0.0],
    [5.0, 25.0, 0.0],
    [-15.0, 112.0, 0.0],
    [-15.0, 92.0, 0.0],
    [-15.0, 68.0, 0.0],
    [-15.0, 30.0, 0.0],
    [-37.0, 98.0, 0.0],
    [-36.0, 80.0, 0.0],
    [-35.0, 58.0, 0.0],
    [-33.0, 25.0, 0.0],
    [-56.0, 70.0, 0.0],
    [-54.0, 55.0, 0.0],
    [-52.0, 40.0, 0.0],
    [-48.0, 15.0, 0.0],
    [-20.0, -60.0, 0.0],
];

/// World coordinates of joint `j` at 60 fps frame `f`: the hand moves +1 mm in x per frame.
pub fn world(j: usize, f: usize) -> [f64; 3] {
    let h = HAND[j];
    [h[0] + (f as f64 - 554.0), h[1], h[2]]
}

/// The world→camera extrinsic of a sequence at frame `f`: the train sequence is rotated 90° about
/// z, and the camera moves 0.5 mm forward per frame.
pub fn extrinsic(seq: &str, f: usize) -> [[f64; 4]; 3] {
    let tz = 400.0 + (f as f64 - 554.0) / 2.0;
    if seq == TRAIN_SEQ {
        [[0.0, -1.0, 0.0, 10.0], [1.0, 0.0, 0.0, -5.0], [0.0, 0.0, 1.0, tz]]
    } else {
        [[1.0, 0.0, 0.0, 10.0], [0.0, 1.0, 0.0, -5.0], [0.0, 0.0, 1.0, tz]]
    }
}

/// Annotated 60 fps frames of both sequences (every second frame).
pub fn frames() -> impl Iterator<Item = usize> {
    frames_upto(800)
}

fn frames_upto(last: usize) -> impl Iterator<Item = usize> {
    (540..=last).step_by(2)
}

pub struct Fixture {
    pub src: PathBuf,
    pub exo: PathBuf,
    pub root: PathBuf,
}

/// The fixture's directory goes with it (tests would otherwise leave one per run in the temp dir).
impl Drop for Fixture {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

pub fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("e2e-ah-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

pub fn write_json(path: &Path, v: &Value) {
    std::fs::create_dir_all(path.parent().expect("parent")).expect("dirs");
    std::fs::write(path, serde_json::to_vec_pretty(v).expect("json")).expect("write");
}

pub fn jpeg(path: &Path, w: u32, h: u32, shade: u8) {
    std::fs::create_dir_all(path.parent().expect("parent")).expect("dirs");
    datasets::image::write_jpeg(path, &RgbImage::filled(w, h, [shade, 100, 50])).expect("jpeg");
}

pub fn ann(src: &Path, split: &str, what: &str) -> PathBuf {
    src.join("annotations").join(split).join(format!("assemblyhands_{split}_{what}_v1-1.json"))
}

/// Frame 566 of the val sequence keeps only 9 valid right-hand joints (the filter removes the
/// hand); frame 562 has no extrinsic; frame 558 has no ego image.
pub fn write_fixture(name: &str) -> Fixture {
    write_fixture_upto(name, 800)
}

/// The fixture with annotations up to 60 fps frame `last` only (segments beyond it have no valid
/// hand): smaller files, for fuzzing.
pub fn write_fixture_upto(name: &str, last: usize) -> Fixture {
    let root = tmp(name);
    let src = root.join("src");
    let exo = root.join("exo-frames");
    for (split, seq) in [("train", TRAIN_SEQ), ("val", VAL_SEQ)] {
        let mut images = Vec::new();
        let mut anns = Vec::new();
        let mut j3d = serde_json::Map::new();
        let mut ext = serde_json::Map::new();
        for (i, f) in frames_upto(last).enumerate() {
            let key = format!("{f:06}");
            let mut jv: Vec<u8> = [vec![1u8; 21], vec![0u8; 21]].concat();
            if seq == VAL_SEQ && f == 566 {
                jv[..12].iter_mut().for_each(|v| *v = 0);
            }
            let coords: Vec<[f64; 3]> =
                (0..42).map(|j| if j < 21 { world(j, f) } else { [0.0; 3] }).collect();
            j3d.insert(key.clone(), json!({"world_coord": coords, "joint_valid": jv}));
            if !(seq == VAL_SEQ && f == 562) {
                ext.insert(key.clone(), json!({ format!("{CAM}_mono10bit"): extrinsic(seq, f) }));
            }
            let file = format!("ego_images_rectified/{split}/{seq}/{CAM}_mono10bit/{key}.jpg");
            images.push(json!({"id": i, "file_name": file, "width": W, "height": H,
                "seq_name": seq, "camera": CAM, "frame_idx": f}));
            anns.push(json!({"id": i, "image_id": i,
                "bbox": {"right": [1.0, 2.0, 30.0, 40.0], "left": null}, "joint_valid": jv}));
            if !(seq == VAL_SEQ && f == 558) {
                jpeg(&src.join("images").join(&file), W, H, (f % 251) as u8);
            }
        }
        write_json(
            &ann(&src, split, "ego_data"),
            &json!({"images": images, "annotations": anns, "categories": [{"id": 1, "name": "hand"}]}),
        );
        write_json(&ann(&src, split, "joint_3d"), &json!({"annotations": { seq: j3d }}));
        write_json(
            &ann(&src, split, "ego_calib"),
            &json!({"calibration": { seq: {
                "intrinsics": { format!("{CAM}_mono10bit"): [[40.0, 0.0, 32.0], [0.0, 40.0, 24.0], [0.0, 0.0, 1.0]] },
                "extrinsics": ext }}}),
        );
        // Two exo cameras with extracted frames (video frame i = annotation frame 540 + 2i).
        for cam in ["C10119_rgb", "C10404_rgb"] {
            for i in 0..=(last - 540) / 2 {
                let p = exo.join(seq).join(cam).join(format!("{i:06}.png"));
                std::fs::create_dir_all(p.parent().expect("parent")).expect("dirs");
                datasets::image::write_png(&p, &RgbImage::filled(32, 18, [i as u8, 0, 0])).expect("png");
            }
        }
        let calib = src.join("videos/exo_videos_rectified").join(seq).join("calib.txt");
        std::fs::create_dir_all(calib.parent().expect("parent")).expect("dirs");
        let block =
            |name: &str| format!("{name}\n20 0 16\n0 20 9\n0 0 1\n0 0 0 0\n1 0 0 0\n0 1 0 0\n0 0 1 1500\n\n");
        std::fs::write(&calib, block("C10119_rgb") + &block("C10404_rgb")).expect("calib");
    }
    let actions = src.join("fine-grained-annotations");
    std::fs::create_dir_all(&actions).expect("dirs");
    let header = "id,video,start_frame,end_frame,action_id,verb_id,noun_id,action_cls,verb_cls,noun_cls,toy_id,toy_name,is_shared,is_RGB\n";
    // Train: one segment in two views (read once), and one beyond the annotated frames.
    let train = format!(
        "{header}0,{TRAIN_SEQ}/C10119_rgb.mp4,270,300,3,0,2,pick up screwdriver,pick up,screwdriver,a23,truck,1,1\n\
         1,{TRAIN_SEQ}/{CAM}_mono10bit.mp4,270,300,3,0,2,pick up screwdriver,pick up,screwdriver,a23,truck,1,0\n\
         2,{TRAIN_SEQ}/C10119_rgb.mp4,900,910,4,1,2,put down screwdriver,put down,screwdriver,a23,truck,1,1\n"
    );
    std::fs::write(actions.join("train.csv"), train).expect("csv");
    // Val: three segments in the official layout, one in the zero-padded 13-column layout, and
    // one of a sequence AssemblyHands does not annotate.
    let val = format!(
        "{header}0,{VAL_SEQ}/C10119_rgb.mp4,277,284,3,0,2,pick up screwdriver,pick up,screwdriver,c11b,dump truck,1,1\n\
         1,{VAL_SEQ}/C10119_rgb.mp4,285,292,5,2,2,screw with screwdriver,screw,screwdriver,c11b,dump truck,1,1\n\
         2,{VAL_SEQ}/C10119_rgb.mp4,293,300,6,3,7,\"attach wheel, front\",attach,wheel,c11b,dump truck,1,1\n\
         0000003,{VAL_SEQ},000000301,000000308,0010,0018,0027,clap hand,clap,hand,c11b,dump truck,1\n\
         4,{VAL_SEQ}/C10119_rgb.mp4,310,345,8,4,9,tighten bolt,tighten,bolt,c11b,dump truck,1,1\n\
         5,{VAL_SEQ}/C10119_rgb.mp4,350,385,9,4,9,loosen bolt,loosen,bolt,c11b,dump truck,1,1\n\
         6,nusar-2021_action_both_9999-x00_9999_user_id_2021-01-01_000000/C10119_rgb.mp4,1,5,3,0,2,pick up screwdriver,pick up,screwdriver,x00,car,1,1\n"
    );
    std::fs::write(actions.join("validation.csv"), val).expect("csv");
    Fixture { src, exo, root }
}
