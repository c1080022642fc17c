//! Tests of the forecast file: the writer and reader round trip, and one test per malformed case.
//! (The hand-computed scores of these samples are tested with the scoring, in `eval`.)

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

/// Rotation by 90° about z, then a translation: a world→camera `[R | t]`.
fn turned(t: [f64; 3]) -> Value {
    json!([[0.0, -1.0, 0.0, t[0]], [1.0, 0.0, 0.0, t[1]], [0.0, 0.0, 1.0, t[2]]])
}

/// Sample A with the ego camera's extrinsics of frames t..t+2 and its visibility mask at t
/// (the left hand outside the ego view, though valid: a multi-view rule).
fn sample_a_with_camera() -> Value {
    let mut a = sample_a();
    a["ego_extrinsics"] =
        json!([turned([0.1, -2.5, 1e-3]), turned([100.0, 0.0, 0.0]), turned([1.0 / 3.0, 0.0, 7.0])]);
    let mut seen = ones();
    seen[21..].fill(0);
    a["last_obs_ego_visible"] = json!(seen);
    a
}

#[test]
fn extrinsics_and_ego_visibility_round_trip_exactly() {
    let f = parse(&file(vec![sample_a_with_camera(), sample_b()])).expect("valid");
    let e = f.samples[0].ego_extrinsics.as_ref().expect("extrinsics");
    assert_eq!(e.len(), H + 1);
    assert_eq!(e[2].t, [1.0 / 3.0, 0.0, 7.0]);
    assert_eq!(e[0].r[0], [0.0, -1.0, 0.0]);
    let seen = f.samples[0].last_obs_ego_visible.expect("mask");
    assert!(seen[20] && !seen[21] && !seen[41]);
    assert_eq!((f.samples[1].ego_extrinsics.as_ref(), f.samples[1].last_obs_ego_visible), (None, None));
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("f.json");
    write_forecast_file(&path, H, None, &f.samples).expect("write");
    assert_eq!(read_forecast_file(&path).expect("read").samples, f.samples);
    // Booleans are accepted for the mask, as for every validity.
    let mut a = sample_a_with_camera();
    a["last_obs_ego_visible"] = json!(vec![true; NUM_JOINTS]);
    assert_eq!(
        parse(&file(vec![a])).expect("valid").samples[0].last_obs_ego_visible,
        Some([true; NUM_JOINTS])
    );
}

#[test]
fn a_sample_without_the_new_fields_writes_the_same_bytes_as_before() {
    // The writer's line for sample A: exactly the fields of version 1 before `ego_extrinsics` and
    // `last_obs_ego_visible`, in their order.
    let f = parse(&file(vec![sample_a()])).expect("valid");
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("f.json");
    write_forecast_file(&path, H, None, &f.samples).expect("write");
    let text = std::fs::read_to_string(&path).expect("read");
    let line = text.lines().nth(1).expect("the sample's line");
    let keys: Vec<String> =
        serde_json::from_str::<serde_json::Map<String, Value>>(line).expect("json").keys().cloned().collect();
    let mut old =
        ["episode", "t", "pred", "gt", "gt_valid", "last_obs", "last_obs_valid"].map(String::from).to_vec();
    old.sort();
    assert_eq!(keys, old);
    assert!(line.starts_with(r#"{"episode":"ep_a","t":3,"pred":[[[0.0,0.0,0.0],"#), "{line}");
    assert!(line.ends_with(r#"],"last_obs_valid":[1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1]}"#), "{line}");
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
    let f = parse(&file(vec![sample_a_with_camera()])).expect("valid");
    let mut s = f.samples.clone();
    s[0].ego_extrinsics.as_mut().expect("extrinsics").pop();
    let e = write_forecast_file(&path, H, None, &s).expect_err("extrinsics");
    assert!(
        matches!(
            e,
            ForecastFileError::Shape { index: 0, source: MetricsError::Extrinsics { got: 2, expected: 3 } }
        ),
        "{e}"
    );
    let mut s = f.samples.clone();
    s[0].ego_extrinsics.as_mut().expect("extrinsics")[1].t[2] = f64::NAN;
    let e = write_forecast_file(&path, H, None, &s).expect_err("NaN");
    assert!(e.to_string().contains("field ego_extrinsics"), "{e}");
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

fn with_camera(edit: impl FnOnce(&mut Value)) -> Value {
    let mut a = sample_a_with_camera();
    edit(&mut a);
    file(vec![sample_b(), a])
}

#[test]
fn ego_extrinsics_of_the_wrong_length_or_shape() {
    // One transform per future step is not enough: frame t's comes first.
    let f = with_camera(|a| {
        a["ego_extrinsics"].as_array_mut().expect("array").pop();
    });
    let e = parse(&f).expect_err("length");
    assert_eq!(
        e.to_string(),
        "test.json: sample 1 (episode \"ep_a\"), field ego_extrinsics: has length 2, expected 3 transforms (frame t, then one per horizon step)"
    );
    let f = with_camera(|a| {
        a["ego_extrinsics"][1].as_array_mut().expect("array").pop();
    });
    assert_eq!(sample_error(&f).1, "ego_extrinsics[1]");
    let f = with_camera(|a| {
        a["ego_extrinsics"][2][0].as_array_mut().expect("array").pop();
    });
    assert_eq!(sample_error(&f).1, "ego_extrinsics[2][0]");
    let f = with_camera(|a| a["ego_extrinsics"] = json!({}));
    assert_eq!(
        sample_error(&f),
        (
            1,
            "ego_extrinsics".to_string(),
            "expected an array of 3 transforms (frame t, then one per horizon step), found an object"
                .to_string()
        )
    );
}

#[test]
fn ego_extrinsics_with_a_bad_number_or_not_a_rotation() {
    let f = with_camera(|a| a["ego_extrinsics"][1][2][3] = json!("7"));
    let (i, field, msg) = sample_error(&f);
    assert_eq!((i, field.as_str()), (1, "ego_extrinsics[1][2][3]"));
    assert!(msg.contains("expected a number"), "{msg}");
    // A bare NaN token is reported at its element.
    let mut v = with_camera(|a| a["ego_extrinsics"][0][1][1] = json!("__NAN__"));
    let text = v.to_string().replace("\"__NAN__\"", "NaN");
    match parse_forecast_str(&text, "py.json") {
        Err(ForecastFileError::Sample { index: 1, field, message, .. }) => {
            assert_eq!(field, "ego_extrinsics[0][1][1]");
            assert!(message.contains("NaN"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    // A scaled rotation (2·R) is not a rotation; neither is a reflection (det −1).
    v = with_camera(|a| {
        a["ego_extrinsics"][2] = json!([[0.0, -2.0, 0.0, 0.0], [2.0, 0.0, 0.0, 0.0], [0.0, 0.0, 2.0, 0.0]])
    });
    // RᵀR = 4·I is off by 3, det = 8 by 7.
    let (_, field, msg) = sample_error(&v);
    assert_eq!(field, "ego_extrinsics[2]");
    assert_eq!(msg, "its 3×3 part is not a rotation (RᵀR or det R off by 7.000e0)");
    let f = with_camera(|a| a["ego_extrinsics"][0][2][2] = json!(-1.0));
    assert_eq!(sample_error(&f).1, "ego_extrinsics[0]");
}

#[test]
fn ego_visibility_of_the_wrong_length_or_value() {
    let f = with_camera(|a| {
        a["last_obs_ego_visible"].as_array_mut().expect("array").pop();
    });
    let (i, field, msg) = sample_error(&f);
    assert_eq!((i, field.as_str()), (1, "last_obs_ego_visible"));
    assert!(msg.contains("length 41, expected 42"), "{msg}");
    let f = with_camera(|a| a["last_obs_ego_visible"][9] = json!(2));
    let e = parse(&f).expect_err("value");
    assert_eq!(
        e.to_string(),
        "test.json: sample 1 (episode \"ep_a\"), field last_obs_ego_visible[9]: expected 0/1 or a boolean, found 2"
    );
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
    let chain = util::error_chain(&e);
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
    assert_eq!(util::error_chain(&e), format!("/nonexistent/forecast.json: {io}"));
}
