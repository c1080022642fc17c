//! The forecast-file reader (`datasets::forecast_file`), on edits of a valid file; what it accepts
//! goes through the metric accumulators of `hands::metrics`, as `eval::report::score_file` scores
//! it (the `eval` crate itself needs the tensor library, which the fuzz build leaves out).
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn base() -> &'static Vec<Vec<u8>> {
    static B: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    B.get_or_init(|| {
        let pose: Vec<Vec<f64>> = (0..42).map(|j| vec![j as f64, 2.0, 400.0]).collect();
        let valid: Vec<u8> = (0..42).map(|j| (j % 5 != 0) as u8).collect();
        let sample = serde_json::json!({
            "episode": "ep0000", "t": 3,
            "pred": vec![pose.clone(); 10], "pred_valid": vec![vec![0.9; 42]; 10],
            "gt": vec![pose.clone(); 10], "gt_valid": vec![valid.clone(); 10],
            "last_obs": pose, "last_obs_valid": valid,
        });
        let file = serde_json::json!({"format": "exo2egopose-forecast", "version": 1, "units": "mm",
            "horizon": 10, "meta": {"method": "fuzz"}, "samples": [sample]});
        vec![serde_json::to_vec(&file).expect("json")]
    })
}

fuzz_target!(|data: &[u8]| {
    if let Some((_, bytes)) = exo2egopose_fuzz::edit(data, base())
        && let Ok(text) = std::str::from_utf8(&bytes)
        && let Ok(f) = datasets::forecast_file::parse_forecast_str(text, "fuzz.json")
    {
        let mut scores = hands::metrics::MetricsAccumulator::new(f.horizon);
        let mut breakdown = hands::metrics::BreakdownAccumulator::new(f.horizon);
        for s in &f.samples {
            let _ = scores.add_sample(s);
            let _ = breakdown.add_sample(s);
        }
        let _ = (scores.finish(), breakdown.finish());
    }
    // Raw input too, for what edits of one base never reach.
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = datasets::forecast_file::parse_forecast_str(text, "fuzz.json");
    }
});
