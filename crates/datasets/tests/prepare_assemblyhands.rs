//! `prepare assemblyhands` on a fixture in the real schemas (docs/datasets.md; the example
//! records of the toolkit's JSON files and Assembly101's CSVs, extended to two sequences and
//! several segments): episodes that the benchmark reader accepts, poses equal to independently
//! computed world→camera values, the filters and their report, resumption, and precise errors on
//! malformed input.

use datasets::Benchmark;
use datasets::prepare::assemblyhands::{Options, read};
use datasets::prepare::{Shard, WriteOptions, Written, merge_shards, write_benchmark};
use serde_json::{Value, json};
use std::path::Path;

mod support;
use support::assemblyhands::*;
use support::copy_dir;

fn opts(f: &Fixture) -> Options {
    Options { exo_frames: Some(f.exo.clone()), ..Options::default() }
}

fn write(out: &Path, p: datasets::prepare::Prepared, shard: Shard) -> datasets::Result<Written> {
    write_benchmark(
        out,
        &p.benchmark,
        p.fps,
        p.drafts,
        p.report,
        p.source,
        &WriteOptions { shard, workers: 2, progress: &|_, _| {} },
    )
}

#[test]
fn prepares_episodes_with_camera_poses_instructions_exo_and_a_report() {
    let f = write_fixture("ok");
    let p = read(&f.src, &opts(&f)).expect("reads");
    let report = p.report.clone();
    let out = f.root.join("out");
    let w = write(&out, p, Shard::ALL).expect("writes");
    assert_eq!((w.written, w.unchanged, w.manifest_written), (7, 0, true), "{report:?}");

    let b = Benchmark::open(&out).expect("opens");
    assert_eq!(b.manifest.benchmark, "assemblyhands");
    assert_eq!(b.manifest.fps, 15.0);
    assert_eq!(b.split("train").len(), 1);
    assert_eq!(b.split("val").len() + b.split("test").len(), 6);
    // Test is a seeded half of the val *sequences*: the fixture's one val sequence goes whole.
    assert_eq!(b.split("test").len(), 6, "no sequence has episodes in two splits");
    assert_eq!(report.counts.get("val sequences moved to test"), Some(&1), "{:?}", report.counts);
    for split in ["train", "val", "test"] {
        b.load_split(split).expect("episodes load");
    }
    // Expected vs found, and the dropped segment with its reason.
    assert_eq!(report.splits["train"].expected, 2);
    assert_eq!(report.splits["val"].expected, 6);
    assert_eq!(
        report.dropped.get("no frame of the segment has a valid hand"),
        Some(&1),
        "{:?}",
        report.dropped
    );
    let written: Value =
        serde_json::from_slice(&std::fs::read(out.join("prepare-report.json")).expect("report"))
            .expect("json");
    assert_eq!(written["splits"]["train"]["found"], 1);
    assert_eq!(
        written["splits"]["val"]["found"].as_u64().unwrap_or(0)
            + written["splits"]["test"]["found"].as_u64().unwrap_or(0),
        6
    );

    // Train: segment [270, 300] at 30 fps → 60 fps 540…601 → every 4th frame: 540, 544, …, 600.
    let id = format!("{TRAIN_SEQ}_000270-000300_a3");
    let ep = b.load_episode(&id).expect("train episode");
    assert_eq!(ep.num_frames(), 16);
    assert_eq!(ep.meta.instructions.len(), 1);
    assert_eq!(ep.meta.instructions[0].text, "pick up screwdriver");
    assert_eq!((ep.meta.instructions[0].start, ep.meta.instructions[0].end), (0, 15));
    // Independent world→camera: frame 3 is 60 fps frame 552; wrist world = (−20 − 2, −60, 0);
    // R = 90° about z: (x, y, z) → (−y, x, z); t = (10, −5, 400 − 1).
    let (wx, wy, wz) = (-22.0f32, -60.0f32, 0.0f32);
    let want = [-wy + 10.0, wx - 5.0, wz + 399.0];
    assert_eq!(ep.poses[3][20], want);
    assert!(ep.valid[3][..21].iter().all(|&v| v) && ep.valid[3][21..].iter().all(|&v| !v));
    assert_eq!(ep.meta.ego.intrinsics.fx, 40.0);
    assert_eq!((ep.meta.ego.intrinsics.width, ep.meta.ego.intrinsics.height), (W, H));
    // One exo view with its calibration, frame-synchronous with the ego frames.
    assert_eq!(ep.meta.exo.len(), 1);
    let x = &ep.meta.exo[0];
    assert!(["C10119_rgb", "C10404_rgb"].contains(&x.name.as_str()));
    assert_eq!(x.num_frames, 16);
    assert_eq!(x.extrinsic.expect("calib.txt")[2][3], 1500.0);
    assert_eq!(x.intrinsics.expect("size known").width, 32);
    // Exo frame t is video frame (f − 540) / 2: frame 3 = 552 → video frame 6 (red = 6).
    let img = datasets::image::read_image(&ep.exo_frame_path(0, 3)).expect("exo frame");
    assert_eq!(img.get(0, 0), [6, 0, 0]);

    // Val segment [277, 284] → 60 fps 554…569 → frames 554, 558, 562, 566: 558 has no image
    // (held), 562 has no extrinsic (invalid, nearest transform), 566 has 9 valid joints (hand
    // removed).
    let id = format!("{VAL_SEQ}_000277-000284_a3");
    let ep = b.load_episode(&id).expect("val/test episode");
    assert_eq!(ep.num_frames(), 4);
    // The reference record's check: wrist of frame 554 = world (−20, −60, 0) → camera (−10, −65, 400).
    assert_eq!(ep.poses[0][20], [-10.0, -65.0, 400.0]);
    assert!(ep.valid[0][20]);
    assert!(ep.valid[2].iter().all(|&v| !v), "no extrinsic at 562");
    assert_eq!(ep.ego_extrinsics[2].t, ep.ego_extrinsics[1].t, "the nearest earlier transform");
    assert!(ep.valid[3].iter().all(|&v| !v), "9 valid joints at 566: hand removed");
    assert_eq!(
        std::fs::read(ep.ego_frame_path(1)).expect("held"),
        std::fs::read(ep.ego_frame_path(0)).expect("frame 0"),
        "558 has no image: the earlier one is shown"
    );
    // Instruction text with a quoted comma, and the 13-column zero-padded row.
    let texts: Vec<String> = b
        .manifest
        .episodes
        .iter()
        .filter_map(|e| b.load_episode(&e.id).ok())
        .map(|e| e.meta.instructions[0].text.clone())
        .collect();
    assert!(texts.contains(&"attach wheel, front".to_string()), "{texts:?}");
    assert!(texts.contains(&"clap hand".to_string()), "{texts:?}");
    assert!(report.counts["hands removed by the >10 valid joints + valid wrist filter"] >= 1);

    // A rerun on the same input writes nothing.
    let p = read(&f.src, &opts(&f)).expect("reads again");
    let before = std::fs::read(out.join("manifest.json")).expect("manifest");
    let w = write(&out, p, Shard::ALL).expect("rewrites");
    assert_eq!((w.written, w.unchanged, w.manifest_written), (0, 7, false));
    assert_eq!(std::fs::read(out.join("manifest.json")).expect("manifest"), before);
}

#[test]
fn shards_merge_into_the_same_benchmark() {
    let f = write_fixture("shard");
    let whole = f.root.join("whole");
    write(&whole, read(&f.src, &opts(&f)).expect("reads"), Shard::ALL).expect("writes");
    let out = f.root.join("sharded");
    let e = merge_shards(&out).expect_err("nothing to merge yet");
    assert!(e.to_string().contains("shards"), "{e}");
    write(&out, read(&f.src, &opts(&f)).expect("reads"), "1/2".parse().expect("shard")).expect("shard 1");
    let e = merge_shards(&out).expect_err("shard 2 missing");
    assert!(e.message.contains("2-of-2.json is missing"), "{e}");
    write(&out, read(&f.src, &opts(&f)).expect("reads"), "2/2".parse().expect("shard")).expect("shard 2");
    merge_shards(&out).expect("merges");
    assert_eq!(
        std::fs::read(out.join("manifest.json")).expect("merged"),
        std::fs::read(whole.join("manifest.json")).expect("whole"),
    );
    assert_eq!(
        std::fs::read(out.join("checksums.json")).expect("merged"),
        std::fs::read(whole.join("checksums.json")).expect("whole"),
    );
    // A file changed after its shard was written is caught by the checksums.
    let m = Benchmark::open(&out).expect("opens");
    let id = &m.manifest.episodes[0].id;
    std::fs::write(out.join("episodes").join(id).join("ego/000000.jpg"), b"tampered").expect("tamper");
    let e = merge_shards(&out).expect_err("checksum");
    assert!(e.message.contains("checksum"), "{e}");
}

/// Edits one JSON file of the fixture.
fn edit(path: &Path, f: impl FnOnce(&mut Value)) {
    let mut v: Value = serde_json::from_slice(&std::fs::read(path).expect("read")).expect("json");
    f(&mut v);
    std::fs::write(path, serde_json::to_vec(&v).expect("json")).expect("write");
}

/// Reads the fixture after `break_it`, expecting an error whose text contains every `want`.
fn fails(name: &str, break_it: impl FnOnce(&Fixture), o: impl FnOnce(&Fixture) -> Options, want: &[&str]) {
    let f = write_fixture(name);
    break_it(&f);
    let e = match read(&f.src, &o(&f)) {
        Err(e) => e,
        Ok(p) => write(&f.root.join("out"), p, Shard::ALL).expect_err("the writer refuses it"),
    };
    let text = e.to_string();
    for w in want {
        assert!(text.contains(w), "{name}: `{text}` lacks `{w}`");
    }
}

#[test]
fn a_missing_key_is_named() {
    fails(
        "missing-key",
        |f| {
            edit(&ann(&f.src, "val", "ego_data"), |v| {
                v.as_object_mut().expect("object").remove("images");
            })
        },
        opts,
        &["assemblyhands_val_ego_data_v1-1.json", "missing field `images`"],
    );
}

#[test]
fn a_short_coordinate_names_its_key_path() {
    fails(
        "short-coord",
        |f| {
            edit(&ann(&f.src, "val", "joint_3d"), |v| {
                v["annotations"][VAL_SEQ]["000554"]["world_coord"][3] = json!([1.0, 2.0]);
            })
        },
        opts,
        &[
            "assemblyhands_val_joint_3d_v1-1.json",
            &format!("field `annotations.{VAL_SEQ}.000554.world_coord[3]`"),
        ],
    );
}

#[test]
fn a_wrong_type_names_its_key_path() {
    fails(
        "wrong-type",
        |f| {
            edit(&ann(&f.src, "train", "ego_data"), |v| {
                v["images"][0]["frame_idx"] = json!("540");
            })
        },
        opts,
        &["assemblyhands_train_ego_data_v1-1.json", "field `images[0].frame_idx`", "invalid type"],
    );
}

#[test]
fn a_validity_flag_out_of_range_is_named() {
    fails(
        "valid-range",
        |f| {
            edit(&ann(&f.src, "val", "ego_data"), |v| {
                v["annotations"][0]["joint_valid"][5] = json!(2);
            })
        },
        opts,
        &["field `annotations[0].joint_valid[5]`", "expected 0 or 1"],
    );
}

#[test]
fn a_validity_list_of_the_wrong_length_is_named() {
    fails(
        "valid-len",
        |f| {
            edit(&ann(&f.src, "val", "ego_data"), |v| {
                v["annotations"][0]["joint_valid"].as_array_mut().expect("array").pop();
            })
        },
        opts,
        &["field `annotations[0].joint_valid`", "41 values, expected 42"],
    );
}

#[test]
fn a_non_rotation_extrinsic_is_named() {
    fails(
        "non-rotation",
        |f| {
            edit(&ann(&f.src, "val", "ego_calib"), |v| {
                v["calibration"][VAL_SEQ]["extrinsics"]["000554"][format!("{CAM}_mono10bit")][0][0] =
                    json!(2.0);
            })
        },
        opts,
        &[&format!("field `calibration.{VAL_SEQ}.extrinsics.000554.{CAM}_mono10bit`"), "not a rotation"],
    );
}

#[test]
fn a_nan_token_in_an_extrinsic_is_named() {
    fails(
        "nan",
        |f| {
            let p = ann(&f.src, "val", "ego_calib");
            let text = std::fs::read_to_string(&p).expect("read");
            // The first translation of the file: `10.0` → bare `NaN`, as Python's json.dump writes it.
            std::fs::write(&p, text.replacen("10.0", "NaN", 1)).expect("write");
        },
        opts,
        &["assemblyhands_val_ego_calib_v1-1.json", &format!("calibration.{VAL_SEQ}.extrinsics."), "null"],
    );
}

#[test]
fn an_invalid_joint_may_hold_nan_but_a_valid_one_may_not() {
    let f = write_fixture("nan-joint");
    let p = ann(&f.src, "val", "joint_3d");
    edit(&p, |v| v["annotations"][VAL_SEQ]["000554"]["world_coord"][30] = json!([null, null, null]));
    read(&f.src, &opts(&f)).expect("an invalid joint's coordinates are never used");
    edit(&p, |v| v["annotations"][VAL_SEQ]["000554"]["world_coord"][4] = json!([null, 1.0, 2.0]));
    let e = read(&f.src, &opts(&f)).expect_err("valid joint 4 has no coordinate");
    assert_eq!(
        e.field.as_deref(),
        Some(format!("annotations.{VAL_SEQ}.000554.world_coord[4]").as_str()),
        "{e}"
    );
}

#[test]
fn an_unknown_ego_camera_is_refused() {
    fails(
        "ego-unknown",
        |_| {},
        |f| Options { ego_camera: "e9".into(), ..opts(f) },
        &["unknown ego camera `e9`", "ego_camera"],
    );
}

#[test]
fn an_ego_camera_missing_from_a_sequence_is_named() {
    fails(
        "ego-missing",
        |_| {},
        |f| Options { ego_camera: "e1".into(), ..opts(f) },
        &["no ego camera `e1`", &format!("field `calibration.{TRAIN_SEQ}.intrinsics`")],
    );
}

#[test]
fn an_unknown_exo_view_is_refused() {
    fails(
        "exo-unknown",
        |_| {},
        |f| Options { exo_view: Some("C99999_rgb".into()), ..opts(f) },
        &["unknown exo camera", "exo_view"],
    );
}

#[test]
fn a_csv_row_with_the_wrong_column_count_names_the_line() {
    fails(
        "csv-cols",
        |f| {
            let p = f.src.join("fine-grained-annotations/train.csv");
            let mut text = std::fs::read_to_string(&p).expect("read");
            text.push_str("9,x/C10119_rgb.mp4,1,2,3,4,5,a,b,c,d,e\n");
            std::fs::write(&p, text).expect("write");
        },
        opts,
        &["train.csv", "line 5: 12 columns"],
    );
}

#[test]
fn a_csv_segment_ending_before_it_starts_is_named() {
    fails(
        "csv-order",
        |f| {
            let p = f.src.join("fine-grained-annotations/validation.csv");
            let text = std::fs::read_to_string(&p).expect("read").replacen(",277,284,", ",284,277,", 1);
            std::fs::write(&p, text).expect("write");
        },
        opts,
        &["validation.csv", "line 2", "field `end_frame`"],
    );
}

#[test]
fn a_csv_frame_that_is_not_a_number_is_named() {
    fails(
        "csv-int",
        |f| {
            let p = f.src.join("fine-grained-annotations/validation.csv");
            let text = std::fs::read_to_string(&p).expect("read").replacen(",277,", ",2x7,", 1);
            std::fs::write(&p, text).expect("write");
        },
        opts,
        &["validation.csv", "`2x7` is not a non-negative integer", "field `start_frame`"],
    );
}

#[test]
fn an_ego_frame_of_the_wrong_size_is_refused_naming_the_frame() {
    fails(
        "frame-size",
        |f| {
            let p =
                f.src.join(format!("images/ego_images_rectified/val/{VAL_SEQ}/{CAM}_mono10bit/000566.jpg"));
            jpeg(&p, W + 2, H, 7);
        },
        opts,
        &["000566.jpg", "frame 3", "field `ego.frames`", "66×48", "64×48"],
    );
}

#[test]
fn a_missing_annotation_file_is_named() {
    fails(
        "missing-file",
        |f| {
            std::fs::remove_file(ann(&f.src, "train", "joint_3d")).expect("remove");
        },
        opts,
        &["assemblyhands_train_joint_3d_v1-1.json"],
    );
}

#[test]
fn an_fps_that_does_not_divide_60_is_refused() {
    fails("fps", |_| {}, |f| Options { fps: 25.0, ..opts(f) }, &["--fps 25 must divide the source rate 60"]);
}

/// Adds a second val sequence `seq`, a copy of the fixture's val sequence in every file.
fn add_val_sequence(f: &Fixture, seq: &str) {
    edit(&ann(&f.src, "val", "joint_3d"), |v| {
        let frames = v["annotations"][VAL_SEQ].clone();
        v["annotations"][seq] = frames;
    });
    edit(&ann(&f.src, "val", "ego_calib"), |v| {
        let cal = v["calibration"][VAL_SEQ].clone();
        v["calibration"][seq] = cal;
    });
    edit(&ann(&f.src, "val", "ego_data"), |v| {
        for what in ["images", "annotations"] {
            let copies: Vec<Value> = v[what]
                .as_array()
                .expect("array")
                .iter()
                .map(|x| {
                    let mut x = x.clone();
                    x["id"] = json!(x["id"].as_u64().expect("id") + 1_000_000);
                    if what == "images" {
                        x["seq_name"] = json!(seq);
                    } else {
                        x["image_id"] = json!(x["image_id"].as_u64().expect("image id") + 1_000_000);
                    }
                    x
                })
                .collect();
            v[what].as_array_mut().expect("array").extend(copies);
        }
    });
    let csv = f.src.join("fine-grained-annotations/validation.csv");
    let text = std::fs::read_to_string(&csv).expect("csv");
    let rows: String = text.lines().skip(1).map(|l| l.replace(VAL_SEQ, seq) + "\n").collect();
    std::fs::write(&csv, text + &rows).expect("csv");
    let images = f.src.join("images/ego_images_rectified/val");
    copy_dir(&images.join(VAL_SEQ), &images.join(seq));
    copy_dir(&f.exo.join(VAL_SEQ), &f.exo.join(seq));
    let videos = f.src.join("videos/exo_videos_rectified");
    copy_dir(&videos.join(VAL_SEQ), &videos.join(seq));
}

#[test]
fn val_sequences_go_whole_to_val_or_to_test() {
    let f = write_fixture("two-val-seqs");
    let other = "nusar-2021_action_both_9082-c11b_9082_user_id_2021-02-12_170000";
    add_val_sequence(&f, other);
    let p = read(&f.src, &opts(&f)).expect("reads");
    let split_of = |seq: &str| -> Vec<String> {
        let mut s: Vec<String> = p
            .drafts
            .iter()
            .filter(|d| d.id.starts_with(&format!("{seq}_")))
            .map(|d| d.split.clone())
            .collect();
        assert!(!s.is_empty(), "{seq} has episodes");
        s.dedup();
        s
    };
    let (a, b) = (split_of(VAL_SEQ), split_of(other));
    assert_eq!(a.len(), 1, "one split for {VAL_SEQ}: {a:?}");
    assert_eq!(b.len(), 1, "one split for {other}: {b:?}");
    let mut both = [a[0].clone(), b[0].clone()];
    both.sort();
    assert_eq!(both, ["test".to_string(), "val".to_string()]);
    assert_eq!(p.report.counts.get("val sequences moved to test"), Some(&1));
    // Every candidate of both sequences is expected under val, its source.
    let val_drafts = p.drafts.iter().filter(|d| d.split != "train").count();
    assert!(p.report.splits["val"].expected >= val_drafts, "{:?}", p.report.splits);
}

#[test]
fn streaming_into_the_writer_writes_the_same_benchmark_as_writing_at_once() {
    use datasets::prepare::BenchmarkWriter;
    use datasets::prepare::assemblyhands::read_into;
    let f = write_fixture("streamed");
    let whole = f.root.join("whole");
    write(&whole, read(&f.src, &opts(&f)).expect("reads"), Shard::ALL).expect("writes");
    let streamed = f.root.join("streamed");
    let wo = WriteOptions { shard: Shard::ALL, workers: 1, progress: &|_, _| {} };
    let mut w = BenchmarkWriter::new(&streamed, "assemblyhands", 15.0, &wo).expect("opens");
    let s = read_into(&f.src, &opts(&f), &mut |d| w.put(d)).expect("reads and writes");
    let written = w.finish(s.report, s.source).expect("finishes");
    assert!(written.written > 0);
    for file in ["manifest.json", "checksums.json", "prepare-report.json"] {
        assert_eq!(
            std::fs::read(streamed.join(file)).expect("streamed"),
            std::fs::read(whole.join(file)).expect("whole"),
            "{file}"
        );
    }
}

#[test]
fn the_streaming_writer_refuses_a_second_episode_with_the_same_id() {
    use datasets::prepare::BenchmarkWriter;
    let f = write_fixture("dup-id");
    let p = read(&f.src, &opts(&f)).expect("reads");
    let out = f.root.join("out");
    let wo = WriteOptions { shard: Shard::ALL, workers: 1, progress: &|_, _| {} };
    let mut w = BenchmarkWriter::new(&out, "assemblyhands", 15.0, &wo).expect("opens");
    w.put(p.drafts[0].clone()).expect("first");
    let e = w.put(p.drafts[0].clone()).expect_err("the same id again");
    assert!(e.to_string().contains("two episodes have the id"), "{e}");
}
