//! Tests of the scoring: hand-computed scores of small forecast files, the `score --json` key
//! order, the tables and the history split's place in the JSON line.
//! (The samples are those of the forecast file's own tests in `datasets`.)

use super::*;
use crate::table::{format_breakdown, format_report_comparison, format_scores_table};
use datasets::forecast_file::{
    FORMAT, ForecastFile, ForecastFileError, parse_forecast_str, read_forecast_file, write_forecast_file,
};
use hands::NUM_JOINTS;
use hands::metrics::{HistoryAccumulator, OUT_OF_VIEW_BUCKETS};
use serde_json::{Value, json};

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

fn score(f: &ForecastFile) -> Report {
    score_file(f, "test.json").expect("score")
}

#[test]
fn sample_a_scores_by_hand() {
    let f = parse(&file(vec![sample_a()])).expect("valid");
    let Report { scores: s, breakdown: b, .. } = score(&f);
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
    assert_eq!(b.validity_f1_per_step, vec![None, None]);
    // Everything valid at t and at both steps: repeating the last validity is exact.
    close(b.repeat_last_validity_f1, 1.0);
    assert_eq!(b.repeat_last_validity_f1_per_step, vec![Some(1.0), Some(1.0)]);
    // No mask: the ego camera sees what is valid at t, every joint.
    assert_eq!(b.by_ego_visibility.visible.entries, 84);
    close(b.by_ego_visibility.visible.mpjpe_mm, 5.0 / 84.0);
    // No extrinsics: no camera-stabilised figure.
    assert_eq!(score(&f).stabilised.stabilised_mpjve_mm, None);
}

#[test]
fn sample_b_invalid_joints_wrist_and_last_observation_by_hand() {
    let f = parse(&file(vec![sample_b()])).expect("valid");
    assert!(!f.samples[0].gt_valid[0][41] && !f.samples[0].gt_valid[0][0] && f.samples[0].gt_valid[0][40]);
    let Report { scores: s, breakdown: b, .. } = score(&f);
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
    // Repeating the last validity (all but joints 1, 2): at k=1 against GT all but 0, 41: TP 38,
    // FP 2 (0, 41), FN 2 (1, 2); at k=2 against all valid: TP 40, FN 2.
    close(b.repeat_last_validity_f1_per_step[0], 76.0 / 80.0);
    close(b.repeat_last_validity_f1_per_step[1], 80.0 / 82.0);
    close(b.repeat_last_validity_precision, 78.0 / 80.0);
    close(b.repeat_last_validity_recall, 78.0 / 82.0);
    close(b.repeat_last_validity_f1, 156.0 / 162.0);
}

/// Sample A with the ego camera: E_t = E_{t+1} = identity, E_{t+2} a quarter turn about x
/// ((x, y, z) ↦ (x, −z, y)); the left hand outside the ego view at t though valid.
fn sample_a_with_camera() -> Value {
    let id = json!([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]);
    let rx90 = json!([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0]]);
    let mut a = sample_a();
    a["ego_extrinsics"] = json!([id, id, rx90]);
    let mut seen = ones();
    seen[21..].fill(0);
    a["last_obs_ego_visible"] = json!(seen);
    a
}

#[test]
fn camera_stabilised_figures_and_ego_visibility_from_a_file_by_hand() {
    let f = parse(&file(vec![sample_a_with_camera()])).expect("valid");
    let r = score(&f);
    // Step 2 in the camera of t: GT still at the origin, the forecast (0, 0, 12) turned to
    // (0, 12, 0). Velocity: k=1 as per frame (joint 5: 5); k=2 the forecast moves from step 1's
    // pose to (0, 12, 0): joint 5 by (−3, 8, 0) → √73, the other 41 by 12.
    close(r.stabilised.stabilised_mpjve_mm, (5.0 + 73f64.sqrt() + 41.0 * 12.0) / 84.0);
    close(r.scores.mpjve_mm, (5.0 + 13.0 + 41.0 * 12.0) / 84.0);
    // One rigid move per step: the MPJPEs are the per-frame ones.
    close(r.stabilised.stabilised_mpjpe_mm, 5.0 / 84.0);
    close(r.stabilised.stabilised_mpjpe_abs_mm, (5.0 + 42.0 * 12.0) / 84.0);
    // The right hand is seen at t (its 42 entries hold joint 5's 5 mm), the left hand is not.
    let g = &r.breakdown.by_ego_visibility;
    assert_eq!((g.visible.entries, g.hidden_hand_in_view.entries, g.hand_out_of_view.entries), (42, 0, 42));
    close(g.visible.mpjpe_mm, 5.0 / 42.0);
    close(g.hand_out_of_view.mpjpe_mm, 0.0);
    assert_eq!(g.hidden_hand_in_view.mpjpe_mm, None);
    // A second sample without extrinsics: the stabilised figures are null, not a partial mean.
    let r = score(&parse(&file(vec![sample_a_with_camera(), sample_b()])).expect("valid"));
    assert_eq!(r.stabilised.stabilised_mpjve_mm, None);
    let line = r.json_line();
    assert!(
        line.ends_with(
            r#""stabilised_mpjpe_mm": null, "stabilised_mpjpe_abs_mm": null, "stabilised_mpjve_mm": null}"#
        ),
        "{line}"
    );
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
    assert!(matches!(e, EvalError::EmptyFile { .. }), "{e}");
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

/// The documented `score --json` keys: the original six, then the breakdowns, then the
/// camera-stabilised figures.
const SCORE_KEYS: [&str; 22] = [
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
    "validity_f1_per_step",
    "repeat_last_validity_precision",
    "repeat_last_validity_recall",
    "repeat_last_validity_f1",
    "repeat_last_validity_f1_per_step",
    "by_ego_visibility",
    "stabilised_mpjpe_mm",
    "stabilised_mpjpe_abs_mm",
    "stabilised_mpjve_mm",
];

#[test]
fn score_json_line_keeps_the_key_order_with_the_breakdowns_appended() {
    let f = parse(&file(vec![sample_a(), sample_c()])).expect("valid");
    let s = score(&f);
    let line = s.json_line();
    assert_eq!(keys_in_order(&line), SCORE_KEYS);
    let v: Value = serde_json::from_str(&line).expect("json");
    assert!(line.contains(r#""in_view": {"mpjpe_mm": "#), "{line}");
    assert!(line.contains(r#", "hands": 3}, "out_of_view": {"mpjpe_mm": "#), "{line}");
    assert_eq!(v["out_of_view"]["hands"], 1);
    assert_eq!(v["validity_f1"].as_f64(), s.breakdown.validity_f1);
    // Inside the groups, the keys in their documented order (a `Value` would sort them).
    let groups = &line[line.find(r#""by_ego_visibility": "#).expect("the groups")..];
    let groups = &groups
        [r#""by_ego_visibility": "#.len()..groups.find(r#", "stabilised_mpjpe_mm""#).expect("next key")];
    assert_eq!(keys_in_order(groups), ["visible", "hidden_hand_in_view", "hand_out_of_view"]);
    // A's 84 entries and C's 83 are seen, but C's left wrist, invalid at t (so not seen), while
    // the rest of its hand is: hidden, hand in view, at both steps.
    assert!(groups.starts_with(r#"{"visible": {"mpjpe_mm": "#), "{groups}");
    assert!(groups.contains(r#", "entries": 165}, "hidden_hand_in_view": {"mpjpe_mm": 0.0, "entries": 2}, "hand_out_of_view": {"mpjpe_mm": null, "entries": 0}}"#), "{groups}");
    assert_eq!(v["validity_f1_per_step"].as_array().map(Vec::len), Some(H));
    // Without pred_valid the validity figures are null, not 0; repeating the last validity is
    // always there.
    let line = score(&parse(&file(vec![sample_a()])).expect("valid")).json_line();
    assert!(
        line.contains(r#""validity_precision": null, "validity_recall": null, "validity_f1": null, "validity_f1_per_step": [null, null], "repeat_last_validity_precision": 1.0, "#),
        "{line}"
    );
    assert!(line.contains(r#""repeat_last_validity_f1_per_step": [1.0, 1.0], "by_ego_visibility": {"visible": {"mpjpe_mm": "#), "{line}");
    assert!(
        line.contains(
            r#""hand_out_of_view": {"mpjpe_mm": null, "entries": 0}}, "stabilised_mpjpe_mm": null"#
        ),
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
    let json = serde_json::to_value(&fs).expect("json");
    let keys: Vec<&str> = json.as_object().expect("object").keys().map(String::as_str).collect();
    let mut expected = SCORE_KEYS.to_vec();
    expected.sort_unstable();
    assert_eq!(keys, expected);
    assert_eq!(json["per_horizon_mm"].as_array().map(Vec::len), Some(H));
    let line = fs.json_line();
    assert!(line.starts_with("{\"samples\": 2, \"mpjpe_mm\": "), "{line}");
    assert_eq!(serde_json::from_str::<Value>(&line).expect("json"), json);
    let table = format_scores_table("test", &fs);
    assert!(table.contains(&format!("| test | {:.2} |", 17.0 / 146.0)), "{table}");
    // Both samples have both wrists valid in the last observation: four hands in view.
    assert!(table.contains("| all | "), "{table}");
    assert!(table.contains(" | 4 | — | — | 0 |"), "{table}");
    assert!(
        table.contains(
            "precision —, recall —, F1 — (repeat last validity: precision 0.988, recall 0.976, F1 0.982)"
        ),
        "{table}"
    );
    // The per-step rows: sample A is exact, sample B as in its own test.
    assert!(table.contains("| validity F1 | — | — |\n"), "{table}");
    assert!(
        table.contains(&format!(
            "| F1, repeat last validity | {:.3} | {:.3} |\n",
            160.0 / 164.0,
            164.0 / 166.0
        )),
        "{table}"
    );
    assert!(table.contains("Camera-stabilised MPJVE (every step in the ego camera of frame t): — (needs every sample's ego_extrinsics), per frame "), "{table}");
    assert!(
        table.contains(
            "| Joints by ego view at t | root-aligned MPJPE (mm) | entries |\n|---|---:|---:|\n| visible | "
        ),
        "{table}"
    );
    assert!(table.contains("| hand out of view | — | 0 |"), "{table}");
}

#[test]
fn the_comparison_shows_stabilised_mpjve_and_validity_f1_per_step_with_one_repeat_row() {
    let with_camera = score(&parse(&file(vec![sample_a_with_camera()])).expect("valid"));
    let mut c = parse(&file(vec![sample_c()])).expect("valid");
    c.samples[0].ego_extrinsics = Some(vec![hands::Rigid::IDENTITY; H + 1]);
    let c = score(&c);
    let rows = vec![("A".to_string(), with_camera.clone()), ("C".to_string(), c.clone())];
    let t = format_report_comparison(&rows);
    // The paper's table first, unchanged.
    assert!(
        t.starts_with(
            "| Method | MPJPE ↓ (mm) | MPJVE ↓ (mm) | abs. MPJPE (mm) | final-step MPJPE (mm) | samples |\n"
        ),
        "{t}"
    );
    assert!(
        t.contains("| Method | stabilised MPJVE ↓ (mm) | per-frame MPJVE (mm) |\n|---|---:|---:|\n"),
        "{t}"
    );
    let (stab, per_frame) = ((5.0 + 73f64.sqrt() + 492.0) / 84.0, (5.0 + 13.0 + 492.0) / 84.0);
    assert!(t.contains(&format!("| A | {stab:.2} | {per_frame:.2} |\n")), "{t}");
    // Sample C: identity cameras change nothing.
    let mpjve_c = c.scores.mpjve_mm.expect("mpjve");
    assert!(t.contains(&format!("| C | {mpjve_c:.2} | {mpjve_c:.2} |\n")), "{t}");
    assert!(t.contains("| Method | all | 1 | 2 |\n|---|---:|---:|---:|\n| A | — | — | — |\n"), "{t}");
    // C's forecast: step 1 TP 41, FN 1 (joint 3) → 82/83; step 2 TP 41, FP 1 (joint 7) → 82/83.
    let f = format!("{:.3}", 82.0 / 83.0);
    assert!(t.contains(&format!("| C | {:.3} | {f} | {f} |\n", 164.0 / 166.0)), "{t}");
    // The two files' repeat-last figures differ (C's joint 7 turns invalid at step 2; its left
    // wrist is invalid at t): one row each.
    assert!(t.contains("| Repeat last validity (A) | 1.000 | 1.000 | 1.000 |\n"), "{t}");
    assert_eq!(t.matches("| Repeat last validity").count(), 2, "{t}");
    // The same report twice: one shared row.
    let t =
        format_report_comparison(&[("A".to_string(), with_camera.clone()), ("B".to_string(), with_camera)]);
    assert!(t.ends_with("| Repeat last validity | 1.000 | 1.000 | 1.000 |\n"), "{t}");
    assert_eq!(t.matches("| Repeat last validity").count(), 1, "{t}");
}

#[test]
fn the_history_split_comes_last_keyed_by_bucket() {
    let f = parse(&file(vec![sample_a(), sample_c()])).expect("valid");
    let mut report = score(&f);
    let without = report.json_line();
    // Sample A saw both wrists in its 3 observed frames; sample C lost the left wrist at t.
    let mut history = HistoryAccumulator::new(H);
    let all = [true; NUM_JOINTS];
    let mut left_out = all;
    left_out[41] = false;
    history.add_sample(&f.samples[0], &[all, all, all]).expect("horizon");
    history.add_sample(&f.samples[1], &[all, all, left_out]).expect("horizon");
    report.by_frames_out_of_view = Some(history.finish());
    let line = report.json_line();
    // The `score --json` object, then one more key.
    assert!(line.starts_with(&without[..without.len() - 1]), "{line}");
    let mut keys = SCORE_KEYS.to_vec();
    keys.push("by_frames_out_of_view");
    assert_eq!(keys_in_order(&line), keys);
    let v: Value = serde_json::from_str(&line).expect("json");
    let buckets = v["by_frames_out_of_view"].as_object().expect("object");
    assert_eq!(buckets.keys().map(String::as_str).collect::<Vec<_>>(), {
        let mut b = OUT_OF_VIEW_BUCKETS.to_vec();
        b.sort_unstable();
        b
    });
    assert_eq!(keys_in_order(&v["by_frames_out_of_view"].to_string()), OUT_OF_VIEW_BUCKETS);
    assert_eq!(v["by_frames_out_of_view"]["0"]["in_view"]["hands"], 3);
    assert_eq!(v["by_frames_out_of_view"]["1-2"]["out_of_view"]["hands"], 1);
    // The tables: `score`'s has no bucket rows, the breakdown of a report with history has one per
    // bucket.
    assert!(!format_scores_table("m", &score(&f)).contains("observed frames"));
    let b = format_breakdown(&report);
    assert_eq!(b.matches("| out of view in ").count(), OUT_OF_VIEW_BUCKETS.len(), "{b}");
    assert!(b.contains("| out of view in 1-2 observed frames | — | — | 0 | "), "{b}");
}
