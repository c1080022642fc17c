//! `train::bench` on the tiny preset: every phase runs and is reported (timings are not checked:
//! speed is measured by `exo2egopose bench`, never in tests). Its own test binary, because the
//! bench seeds the CPU backend's global generator.

use burn::tensor::Device;
use models::Exo2EgoPoseConfig;
use train::bench::{BenchError, BenchOptions, format_report, preset_config, preset_size, run_bench};

#[test]
fn a_tiny_bench_measures_every_phase() {
    let opts = BenchOptions {
        preset: "tiny".into(),
        batch: 2,
        repeats: 1,
        stream_frames: 0,
        encoder_frames: 1,
        skip_encoders: false,
        device: "cpu".into(),
    };
    let r = run_bench(&opts, &Device::flex()).expect("bench");
    assert_eq!(r.train_step_ms.runs, 1);
    assert_eq!(r.device, "cpu");
    // Both streaming paths ran: L frames growing, at least L + 1 sliding.
    let l = Exo2EgoPoseConfig::tiny().seq_len;
    assert_eq!(r.stream_grow_ms.runs, l);
    assert!(r.stream_slide_ms.runs > l);
    assert!(r.mae_frames_per_s.is_some_and(|v| v > 0.0));
    assert!(r.clip_text_per_s.is_some_and(|v| v > 0.0));
    assert!(format_report(&r).contains("window sliding"));
    assert!(matches!(preset_config("huge"), Err(BenchError::Preset(_))));
    // Every model preset, the relative-position option included, and its size.
    assert_eq!(
        preset_config("paper-relative").expect("preset"),
        Exo2EgoPoseConfig::paper().relative_positions()
    );
    assert_eq!((preset_size("paper-relative"), preset_size("tiny")), ("paper", "tiny"));
}
