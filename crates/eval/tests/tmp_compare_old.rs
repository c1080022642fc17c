//! TEMPORARY (removed before hand-back): the new scoring against the code before the refactor.
#![allow(missing_docs)]
#[path = "old_impl.rs"]
mod old;

use eval::report::{Report, score_forecasts};
use eval::table::{format_breakdown, format_comparison, format_scores_table};
use hands::metrics::{ForecastSample, HistoryAccumulator};
use hands::{NUM_JOINTS, Pose, Validity};
use util::rng::SplitMix64;

fn pose(r: &mut SplitMix64, scale: f64) -> Pose {
    std::array::from_fn(|_| std::array::from_fn(|_| (r.normal() * scale) as f32))
}
fn validity(r: &mut SplitMix64, p: f64) -> Validity {
    std::array::from_fn(|_| r.chance(p))
}

#[test]
fn new_equals_old_byte_for_byte() {
    for (seed, p_valid, with_pv, n) in
        [(1u64, 0.9, true, 50usize), (2, 0.5, false, 30), (3, 0.0, true, 3), (4, 0.97, true, 400), (5, 0.7, false, 1)]
    {
        let mut r = SplitMix64::new(seed);
        let h = 10;
        let mut samples = Vec::new();
        let mut hist = Vec::new();
        for i in 0..n {
            let s = ForecastSample {
                episode: format!("ep{}", i % 7),
                t: i,
                pred: (0..h).map(|_| pose(&mut r, 300.0)).collect(),
                pred_valid: with_pv
                    .then(|| (0..h).map(|_| std::array::from_fn(|_| r.f64() as f32)).collect::<Vec<[f32; NUM_JOINTS]>>()),
                gt: (0..h).map(|_| pose(&mut r, 300.0)).collect(),
                gt_valid: (0..h).map(|_| validity(&mut r, p_valid)).collect(),
                last_obs: pose(&mut r, 300.0),
                last_obs_valid: validity(&mut r, p_valid),
            };
            let hl = 1 + r.below(10);
            hist.push((0..hl).map(|_| validity(&mut r, p_valid)).collect::<Vec<_>>());
            samples.push(s);
        }
        let old_fs = old::score_forecasts(h, &samples).expect("old");
        let new = score_forecasts(h, &samples).expect("new");
        assert_eq!(old::scores_json_line(&old_fs), new.json_line());
        assert_eq!(old::format_scores_table("M x", &old_fs), format_scores_table("M x", &new));
        let mut acc = HistoryAccumulator::new(h);
        for (s, hv) in samples.iter().zip(&hist) {
            acc.add_sample(s, hv).expect("h");
        }
        let buckets = acc.finish();
        let old_rep = old::EvalReport { file: old_fs.clone(), by_frames_out_of_view: buckets.clone() };
        let new_rep = Report { by_frames_out_of_view: Some(buckets), ..new.clone() };
        assert_eq!(old::report_json_line(&old_rep), new_rep.json_line());
        assert_eq!(old::format_report_breakdown(&old_rep), format_breakdown(&new_rep));
        assert_eq!(old::format_breakdown(&old_fs.breakdown, &[]), format_breakdown(&new));
        let rows = vec![("A".to_string(), old_fs.scores.clone()), ("B b".to_string(), new.scores.clone())];
        assert_eq!(old::format_comparison(&rows), format_comparison(&rows));
        println!("{}", new_rep.json_line());
    }
}
