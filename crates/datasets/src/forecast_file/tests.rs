//! Tests of the forecast file: hand-computed scores and one test per malformed case.

use super::*;
use serde_json::json;

const H: usize = 2;

fn zeros() -> Vec<Vec<f32>> {
    vec![vec![0.0; 3]; NUM_JOINTS]
}

fn ones() -> Vec<u8> {
    vec![1; NUM_JOINTS]
}

/// Sample A (all valid, GT at rest at the origin): step 1 has joint 5 off by (3, 4, 0); step 2 is
/// the whole GT shifted by (0, 0, 12).
fn sample_a() -> Value {
    let mut p1 = zeros();
    p1[5] = vec![3.0, 4.0, 0.0];
    let p2 = vec![vec![0.0, 0.0, 12.0]; NUM_JOINTS];
    json!({"episode": "ep_a", "t": 3, "pred": [p1, p2], "gt": [zeros(), zeros()],
           "gt_valid": [ones(), ones()], "last_obs": zeros(), "last_obs_valid": ones()})
}

/// Sample B: invalid joints, an invalid GT left wrist at step 1, invalid last-observation joints.
fn sample_b() -> Value {
    let mut p1 = zeros();
    for p in p1.iter_mut().skip(21) {
        *p = vec![1000.0, 0.0, 0.0]; // left hand far off, but its GT wrist (41) is invalid at k=1
    }
    p1[0] = vec![50.0, 0.0, 0.0]; // invalid in GT: never read
    p1[1] = vec![0.0, 6.0, 8.0]; // 10 mm off
    let mut p2 = zeros();
    p2[30] = vec![0.0, 0.0, 2.0];
    let mut v1: Vec<Value> = ones().into_iter().map(Value::from).collect();
    v1[41] = json!(false); // booleans and 0/1 mixed on purpose
    v1[0] = json!(0);
    let mut last_valid = ones();
    last_valid[1] = 0;
    last_valid[2] = 0;
    json!({"episode": "ep_b", "t": 0, "pred": [p1, p2], "gt": [zeros(), zeros()],
           "gt_valid": [v1, vec![true; NUM_JOINTS]], "last_obs": zeros(), "last_obs_valid": last_valid})
}

fn file(samples: Vec<Value>) -> Value {
    json!({"format": FORMAT, "version": 1, "units": "mm", "horizon": H, "samples": samples})
}

fn parse(v: &Value) -> Result<ForecastFile, ForecastFileError> {
    parse_forecast_str(&v.to_string(), "test.json")
}

fn close(a: Option<f64>, b: f64) {
    let a = a.expect("a figure");
    assert!((a - b).abs() < 1e-9, "{a} != {b}");
}

fn score(f: &ForecastFile) -> FileScores {
    score_file(f, "test.json").expect("score")
}

#[test]
fn sample_a_scores_by_hand() {
    let f = parse(&file(vec![sample_a()])).expect("valid");
    let FileScores { scores: s, breakdown: b } = score(&f);
    assert_eq!(s.samples, 1);
    // Root-aligned: step 1 joint 5 at 5 mm over 42 entries; step 2 a rigid shift, 0 over 42.
    close(s.per_horizon_mm[0], 5.0 / 42.0);
    close(s.per_horizon_mm[1], 0.0);
    close(s.final_mm, 0.0);
    close(s.mpjpe_mm, 5.0 / 84.0);
    // Absolute: 5 at step 1, 42 × 12 at step 2.
    close(s.mpjpe_abs_mm, (5.0 + 42.0 * 12.0) / 84.0);
    // Velocity: step 1 joint 5 moved (3,4,0) → 5; step 2 joint 5 moved (-3,-4,12) → 13, the
    // other 41 moved 12.
    close(s.mpjve_mm, (5.0 + 13.0 + 41.0 * 12.0) / 84.0);
    // Wrists, not aligned: exact at step 1, 12 mm off at step 2 (both hands).
    close(b.wrist_ade_mm, (0.0 + 0.0 + 12.0 + 12.0) / 4.0);
    close(b.wrist_fde_mm, 12.0);
    // Both wrists valid in the last observation: both hands in view, nothing out of view.
    assert_eq!((b.in_view.hands, b.out_of_view.hands), (1 + 1, 0));
    close(b.in_view.mpjpe_mm, 5.0 / 84.0);
    close(b.in_view.mpjve_mm, (5.0 + 13.0 + 41.0 * 12.0) / 84.0);
    assert_eq!((b.out_of_view.mpjpe_mm, b.out_of_view.mpjve_mm), (None, None));
    // No pred_valid in the file.
    assert_eq!((b.validity_precision, b.validity_recall, b.validity_f1), (None, None, None));
}

#[test]
fn sample_b_invalid_joints_wrist_and_last_observation_by_hand() {
    let f = parse(&file(vec![sample_b()])).expect("valid");
    assert!(!f.samples[0].gt_valid[0][41] && !f.samples[0].gt_valid[0][0] && f.samples[0].gt_valid[0][40]);
    let FileScores { scores: s, breakdown: b } = score(&f);
    // k=1: left hand skipped (wrist invalid), right joints 1..=20 count (0 invalid): 10 over 20.
    // k=2: all 42 count, joint 30 at 2 mm.
    close(s.per_horizon_mm[0], 10.0 / 20.0);
    close(s.per_horizon_mm[1], 2.0 / 42.0);
    close(s.final_mm, 2.0 / 42.0);
    close(s.mpjpe_mm, 12.0 / 62.0);
    // Absolute k=1: 40 valid joints (not 0, 41): joint 1 at 10, joints 21..=40 at 1000.
    close(s.mpjpe_abs_mm, (10.0 + 20.0 * 1000.0 + 2.0) / (40.0 + 42.0));
    // Velocity k=1: joints valid at k=1 and in the last observation: 42 − {0, 41, 1, 2} = 38;
    // joints 21..=40 moved 1000. k=2: joints valid at k=1 and k=2: 40; joint 30 moved
    // (-1000, 0, 2), the other 19 left joints 1000, joint 1 moved back 10.
    let k2 = 19.0 * 1000.0 + (1000.0f64 * 1000.0 + 4.0).sqrt() + 10.0;
    close(s.mpjve_mm, (20.0 * 1000.0 + k2) / (38.0 + 40.0));
    // Wrists: the right exact at both steps, the left skipped at k=1 (GT invalid), exact at k=2.
    close(b.wrist_ade_mm, 0.0);
    close(b.wrist_fde_mm, 0.0);
    // Both wrists valid in the last observation (only joints 1 and 2 are not): all in view.
    assert_eq!((b.in_view.hands, b.out_of_view.hands), (2, 0));
    close(b.in_view.mpjpe_mm, 12.0 / 62.0);
    close(b.in_view.mpjve_mm, (20.0 * 1000.0 + k2) / (38.0 + 40.0));
}

/// Sample C: the left hand out of view in the last observation (wrist 41 invalid there), joint 30
/// off by (0, 0, 2) at both steps; `pred_valid` 0.9 everywhere but joint 3 at step 1 (0.2) and
/// the GT-invalid joint 7 at step 2 (0.6).
fn sample_c() -> Value {
    let mut p = zeros();
    p[30] = vec![0.0, 0.0, 2.0];
    let mut last_valid = ones();
    last_valid[41] = 0;
    let mut v2 = ones();
    v2[7] = 0;
    let mut pv1 = vec![0.9f32; NUM_JOINTS];
    pv1[3] = 0.2;
    let mut pv2 = vec![0.9f32; NUM_JOINTS];
    pv2[7] = 0.6;
    json!({"episode": "ep_c", "t": 5, "pred": [p.clone(), p], "pred_valid": [pv1, pv2],
           "gt": [zeros(), zeros()], "gt_valid": [ones(), v2], "last_obs": zeros(),
           "last_obs_valid": last_valid})
}

#[test]
fn in_view_split_and_validity_from_a_file_by_hand() {
    // Sample A (no pred_valid, both hands in view) and sample C.
    let f = parse(&file(vec![sample_a(), sample_c()])).expect("valid");
    let b = score(&f).breakdown;
    // In view: A's two hands (5 mm over 84 entries, see sample A) and C's right hand (exact, 21
    // entries at step 1, 20 at step 2 without joint 7).
    assert_eq!((b.in_view.hands, b.out_of_view.hands), (3, 1));
    close(b.in_view.mpjpe_mm, 5.0 / (84.0 + 41.0));
    // Out of view: C's left hand, joint 30 at 2 mm in each step's 21 entries.
    close(b.out_of_view.mpjpe_mm, 4.0 / 42.0);
    // Its velocity: k=1 from the last observation without the wrist (20 entries, joint 30 moved
    // 2 mm), k=2 all 21 entries still (joint 30 stays put).
    close(b.out_of_view.mpjve_mm, 2.0 / 41.0);
    // Validity, only over sample C's 84 entries: 83 GT valid, joint 3 at step 1 missed (FN 1),
    // joint 7 at step 2 predicted valid (FP 1): TP 82.
    close(b.validity_precision, 82.0 / 83.0);
    close(b.validity_recall, 82.0 / 83.0);
    close(b.validity_f1, 164.0 / 166.0);
}

#[test]
fn a_file_without_samples_is_an_error_naming_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("empty.forecast.json");
    write_forecast_file(&path, H, None, &[]).expect("write");
    let f = read_forecast_file(&path).expect("an empty file is well-formed");
    let name = path.display().to_string();
    let e = score_file(&f, &name).expect_err("nothing to score");
    assert!(matches!(e, ForecastFileError::NoSamples { .. }), "{e}");
    assert_eq!(e.to_string(), format!("{name}: no samples to score (`samples` is empty)"));
}

#[test]
fn scoring_a_sample_of_another_horizon_names_the_file_and_field() {
    let mut f = parse(&file(vec![sample_a(), sample_b()])).expect("valid");
    f.samples[1].gt.pop();
    let e = score_file(&f, "edited.json").expect_err("horizon");
    assert_eq!(
        e.to_string(),
        "edited.json: sample 1 (episode \"ep_b\"), field gt: has 1 steps, expected the horizon 2"
    );
}

/// The top-level keys of a JSON object in the order of the text.
fn keys_in_order(line: &str) -> Vec<String> {
    struct Keys(Vec<String>);
    impl<'de> serde::Deserialize<'de> for Keys {
        fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            struct V;
            impl<'de> serde::de::Visitor<'de> for V {
                type Value = Keys;
                fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                    f.write_str("an object")
                }
                fn visit_map<A: serde::de::MapAccess<'de>>(self, mut m: A) -> Result<Keys, A::Error> {
                    let mut keys = Vec::new();
                    while let Some((k, _)) = m.next_entry::<String, serde::de::IgnoredAny>()? {
                        keys.push(k);
                    }
                    Ok(Keys(keys))
                }
            }
            d.deserialize_map(V)
        }
    }
    serde_json::from_str::<Keys>(line).expect("a JSON object").0
}

/// The documented `score --json` keys: the original six, then the breakdowns.
const SCORE_KEYS: [&str; 13] = [
    "samples",
    "mpjpe_mm",
    "mpjve_mm",
    "mpjpe_abs_mm",
    "final_mm",
    "per_horizon_mm",
    "wrist_ade_mm",
    "wrist_fde_mm",
    "in_view",
    "out_of_view",
    "validity_precision",
    "validity_recall",
    "validity_f1",
];

#[test]
fn score_json_line_keeps_the_key_order_with_the_breakdowns_appended() {
    let f = parse(&file(vec![sample_a(), sample_c()])).expect("valid");
    let s = score(&f);
    let line = scores_json_line(&s);
    assert_eq!(keys_in_order(&line), SCORE_KEYS);
    let v: Value = serde_json::from_str(&line).expect("json");
    assert!(line.contains(r#""in_view": {"mpjpe_mm": "#), "{line}");
    assert!(line.contains(r#", "hands": 3}, "out_of_view": {"mpjpe_mm": "#), "{line}");
    assert_eq!(v["out_of_view"]["hands"], 1);
    assert_eq!(v["validity_f1"].as_f64(), s.breakdown.validity_f1);
    // Without pred_valid the validity figures are null, not 0.
    let line = scores_json_line(&score(&parse(&file(vec![sample_a()])).expect("valid")));
    assert!(
        line.ends_with(r#""validity_precision": null, "validity_recall": null, "validity_f1": null}"#),
        "{line}"
    );
}

#[test]
fn two_samples_pool_entries() {
    let f = parse(&file(vec![sample_a(), sample_b()])).expect("valid");
    let fs = score(&f);
    let s = &fs.scores;
    assert_eq!(s.samples, 2);
    close(s.mpjpe_mm, (5.0 + 12.0) / (84.0 + 62.0));
    close(s.per_horizon_mm[0], (5.0 + 10.0) / (42.0 + 20.0));
    let json = scores_json(&fs);
    let keys: Vec<&str> = json.as_object().expect("object").keys().map(String::as_str).collect();
    let mut expected = SCORE_KEYS.to_vec();
    expected.sort_unstable();
    assert_eq!(keys, expected);
    assert_eq!(json["per_horizon_mm"].as_array().map(Vec::len), Some(H));
    let line = scores_json_line(&fs);
    assert!(line.starts_with("{\"samples\": 2, \"mpjpe_mm\": "), "{line}");
    assert_eq!(serde_json::from_str::<Value>(&line).expect("json"), json);
    let table = format_scores_table("test", &fs);
    assert!(table.contains(&format!("| test | {:.2} |", 17.0 / 146.0)), "{table}");
    // Both samples have both wrists valid in the last observation: four hands in view.
    assert!(table.contains("| all | "), "{table}");
    assert!(table.contains(" | 4 | — | — | 0 |"), "{table}");
    assert!(table.contains("precision —, recall —, F1 —"), "{table}");
}

#[test]
fn write_then_read_round_trips_exactly() {
    let mut f = parse(&file(vec![sample_a(), sample_b()])).expect("valid");
    f.samples[0].pred[0][3] = [0.1, -1234.567, 1e-7];
    let mut pv = vec![[0.5f32; NUM_JOINTS]; H];
    pv[1][4] = 1.0;
    f.samples[1].pred_valid = Some(pv);
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("f.json");
    let meta = json!({"method": "constant-pose"});
    write_forecast_file(&path, H, Some(&meta), &f.samples).expect("write");
    let back = read_forecast_file(&path).expect("read");
    assert_eq!(back.samples, f.samples);
    assert_eq!(back.meta, Some(meta.clone()));
    // The in-memory serialiser produces the same document.
    let text = serde_json::to_string(&ForecastFileSer { horizon: H, meta: Some(&meta), samples: &f.samples })
        .expect("ser");
    assert_eq!(parse_forecast_str(&text, "mem").expect("parse"), back);
}

#[test]
fn writer_refuses_wrong_horizon_and_non_finite_values() {
    let f = parse(&file(vec![sample_a()])).expect("valid");
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("f.json");
    let e = write_forecast_file(&path, 3, None, &f.samples).expect_err("horizon");
    assert!(matches!(e, ForecastFileError::Shape { index: 0, .. }), "{e}");
    let mut s = f.samples.clone();
    s[0].gt[1][2][0] = f32::INFINITY;
    assert!(write_forecast_file(&path, H, None, &s).is_err());
    assert!(!path.exists());
}

// ----- malformed files: one test per case, each checking the index and the field named -----

fn sample_error(v: &Value) -> (usize, String, String) {
    match parse(v) {
        Err(ForecastFileError::Sample { index, field, message, .. }) => (index, field, message),
        other => panic!("expected a sample error, got {other:?}"),
    }
}

fn header_error(v: &Value) -> (String, String) {
    match parse(v) {
        Err(ForecastFileError::Header { field, message, .. }) => (field, message),
        other => panic!("expected a header error, got {other:?}"),
    }
}

fn with_b(edit: impl FnOnce(&mut Value)) -> Value {
    let mut b = sample_b();
    edit(&mut b);
    file(vec![sample_a(), b])
}

#[test]
fn wrong_format_string() {
    let mut f = file(vec![]);
    f["format"] = json!("exo2ego-forecast");
    assert_eq!(header_error(&f).0, "format");
}

#[test]
fn unsupported_version() {
    let mut f = file(vec![]);
    f["version"] = json!(2);
    let (field, msg) = header_error(&f);
    assert_eq!(field, "version");
    assert!(msg.contains("unsupported version 2"), "{msg}");
}

#[test]
fn units_must_be_millimetres() {
    let mut f = file(vec![]);
    f["units"] = json!("m");
    assert_eq!(header_error(&f).0, "units");
}

#[test]
fn horizon_missing_or_not_positive() {
    let mut f = file(vec![]);
    f["horizon"] = json!(0);
    assert_eq!(header_error(&f).0, "horizon");
    f.as_object_mut().expect("object").remove("horizon");
    assert_eq!(header_error(&f), ("horizon".to_string(), "missing".to_string()));
}

#[test]
fn unknown_top_level_field() {
    let mut f = file(vec![]);
    f["sample"] = json!([]);
    assert_eq!(header_error(&f).0, "sample");
}

#[test]
fn missing_sample_field() {
    let f = with_b(|b| {
        b.as_object_mut().expect("object").remove("gt_valid");
    });
    let e = parse(&f).expect_err("missing");
    assert_eq!(e.to_string(), "test.json: sample 1 (episode \"ep_b\"), field gt_valid: missing");
}

#[test]
fn unknown_sample_field() {
    let f = with_b(|b| b["gt_vaild"] = json!(1));
    assert_eq!(sample_error(&f).1, "gt_vaild");
}

#[test]
fn pred_length_differs_from_horizon() {
    let f = with_b(|b| {
        b["pred"].as_array_mut().expect("array").pop();
    });
    let (i, field, msg) = sample_error(&f);
    assert_eq!((i, field.as_str()), (1, "pred"));
    assert!(msg.contains("length 1, expected 2"), "{msg}");
}

#[test]
fn gt_length_differs_from_horizon() {
    let f = with_b(|b| b["gt"].as_array_mut().expect("array").push(json!(zeros())));
    assert_eq!(sample_error(&f).1, "gt");
}

#[test]
fn gt_valid_length_differs_from_horizon() {
    let f = with_b(|b| {
        b["gt_valid"].as_array_mut().expect("array").pop();
    });
    assert_eq!(sample_error(&f).1, "gt_valid");
}

#[test]
fn wrong_joint_count() {
    let f = with_b(|b| {
        b["gt"][1].as_array_mut().expect("array").pop();
    });
    let (i, field, msg) = sample_error(&f);
    assert_eq!((i, field.as_str()), (1, "gt[1]"));
    assert!(msg.contains("length 41, expected 42"), "{msg}");
    let f = with_b(|b| b["last_obs_valid"].as_array_mut().expect("array").push(json!(1)));
    assert_eq!(sample_error(&f).1, "last_obs_valid");
}

#[test]
fn wrong_coordinate_count() {
    let f = with_b(|b| b["pred"][0][3] = json!([1.0, 2.0]));
    assert_eq!(sample_error(&f).1, "pred[0][3]");
}

#[test]
fn nan_token_names_the_element() {
    let text = file(vec![sample_a(), sample_b()]).to_string();
    // Put a bare NaN (as Python's json.dump writes it) into sample 1, pred[0][5][1].
    let mut v: Value = serde_json::from_str(&text).expect("json");
    v["samples"][1]["pred"][0][5][1] = json!("__NAN__");
    let text = v.to_string().replace("\"__NAN__\"", "NaN");
    assert!(serde_json::from_str::<Value>(&text).is_err(), "NaN is not JSON");
    match parse_forecast_str(&text, "py.json") {
        Err(ForecastFileError::Sample { index: 1, field, message, .. }) => {
            assert_eq!(field, "pred[0][5][1]");
            assert!(message.contains("NaN"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    let text = v.to_string().replace("\"__NAN__\"", "-Infinity");
    assert!(matches!(parse_forecast_str(&text, "py.json"), Err(ForecastFileError::Sample { index: 1, .. })));
}

#[test]
fn nan_inside_a_string_is_not_a_number_token() {
    let mut b = sample_b();
    b["episode"] = json!("NaN Infinity");
    let f = parse(&file(vec![b])).expect("valid");
    assert_eq!(f.samples[0].episode, "NaN Infinity");
}

#[test]
fn number_beyond_f32_range() {
    let f = with_b(|b| b["last_obs"][7][2] = json!(1e39));
    let (_, field, msg) = sample_error(&f);
    assert_eq!(field, "last_obs[7][2]");
    assert!(msg.contains("out of range"), "{msg}");
}

#[test]
fn coordinate_not_a_number() {
    let f = with_b(|b| b["gt"][0][0][0] = json!(null));
    assert_eq!(sample_error(&f).1, "gt[0][0][0]");
}

#[test]
fn validity_not_zero_one_or_boolean() {
    let f = with_b(|b| b["gt_valid"][0][7] = json!(0.5));
    let (_, field, msg) = sample_error(&f);
    assert_eq!(field, "gt_valid[0][7]");
    assert!(msg.contains("0/1 or a boolean"), "{msg}");
    let f = with_b(|b| b["last_obs_valid"][3] = json!("yes"));
    assert_eq!(sample_error(&f).1, "last_obs_valid[3]");
}

#[test]
fn pred_valid_probability_outside_unit_interval() {
    let f = with_b(|b| b["pred_valid"] = json!(vec![vec![1.5f32; NUM_JOINTS]; H]));
    assert_eq!(sample_error(&f).1, "pred_valid[0][0]");
    let f = with_b(|b| b["pred_valid"] = json!([vec![0.5f32; NUM_JOINTS]]));
    assert_eq!(sample_error(&f).1, "pred_valid");
}

#[test]
fn negative_or_fractional_t() {
    let f = with_b(|b| b["t"] = json!(-1));
    assert_eq!(sample_error(&f).1, "t");
    let f = with_b(|b| b["t"] = json!(2.5));
    assert_eq!(sample_error(&f).1, "t");
}

#[test]
fn episode_not_a_string() {
    let f = with_b(|b| b["episode"] = json!(7));
    let (i, field, _) = sample_error(&f);
    assert_eq!((i, field.as_str()), (1, "episode"));
}

#[test]
fn sample_not_an_object_and_samples_not_an_array() {
    let f = file(vec![sample_a(), json!([1, 2])]);
    assert_eq!(sample_error(&f).0, 1);
    let mut f = file(vec![]);
    f["samples"] = json!({});
    assert_eq!(header_error(&f).0, "samples");
}

#[test]
fn truncated_file_is_a_syntax_error() {
    let text = file(vec![sample_a()]).to_string();
    let e = parse_forecast_str(&text[..text.len() / 2], "cut.json").expect_err("truncated");
    assert!(matches!(e, ForecastFileError::Syntax { .. }), "{e}");
    assert_eq!(e.to_string(), "cut.json: not valid JSON");
    let chain = crate::error_chain(&e);
    assert!(
        chain.starts_with("cut.json: not valid JSON: ") && chain.len() > e.to_string().len() + 2,
        "{chain}"
    );
}

#[test]
fn missing_file_is_an_io_error_naming_it() {
    let e = read_forecast_file(Path::new("/nonexistent/forecast.json")).expect_err("missing");
    assert!(e.to_string().contains("/nonexistent/forecast.json"), "{e}");
    // The cause is the error's source, shown once in the chain.
    let io = std::fs::read("/nonexistent/forecast.json").expect_err("missing").to_string();
    assert_eq!(crate::error_chain(&e), format!("/nonexistent/forecast.json: {io}"));
}
