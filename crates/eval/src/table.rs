//! The Markdown tables of `score`, `eval` and the demo: the paper's layout (Table 1: method |
//! MPJPE ↓ | MPJVE ↓, mm, two decimals) with absolute and final-step MPJPE, the per-horizon row,
//! the camera-stabilised MPJVE, the validity F1 per step against repeating the last validity, and
//! the breakdowns. A figure with nothing counted is `—`.

use std::fmt::Write as _;

use hands::metrics::breakdown::VALIDITY_THRESHOLD;
use hands::metrics::{GroupScores, JointGroup, Scores};

use crate::report::Report;

/// A figure in mm with two decimals, `—` when missing.
fn mm(x: Option<f64>) -> String {
    x.map_or_else(|| "—".to_string(), |v| format!("{v:.2}"))
}

/// A ratio with three decimals, `—` when missing.
fn ratio(x: Option<f64>) -> String {
    x.map_or_else(|| "—".to_string(), |v| format!("{v:.3}"))
}

/// What the camera-stabilised tables say about the two MPJPEs they leave out.
const STABILISED_NOTE: &str = "camera-stabilised MPJPE and abs. MPJPE equal the per-frame ones: one rigid move per step keeps distances";

/// The report of one method as `score` prints it: the paper's table with the extra figures, the
/// per-horizon rows (one column per step k: root-aligned MPJPE, validity F1, the F1 of repeating
/// the last validity), the camera-stabilised MPJVE, then [`format_breakdown`].
pub fn format_scores_table(method: &str, report: &Report) -> String {
    let scores = &report.scores;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| Method | MPJPE ↓ (mm) | MPJVE ↓ (mm) | abs. MPJPE (mm) | final-step MPJPE (mm) | samples |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|");
    let _ = writeln!(
        s,
        "| {method} | {} | {} | {} | {} | {} |",
        mm(scores.mpjpe_mm),
        mm(scores.mpjve_mm),
        mm(scores.mpjpe_abs_mm),
        mm(scores.final_mm),
        scores.samples
    );
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "Per horizon step k: root-aligned MPJPE (mm), validity F1 (pred_valid ≥ {VALIDITY_THRESHOLD}) and the F1 of repeating the last validity:"
    );
    let _ = writeln!(s);
    let b = &report.breakdown;
    let ks: Vec<String> = (1..=scores.per_horizon_mm.len()).map(|k| k.to_string()).collect();
    let _ = writeln!(s, "| k | {} |", ks.join(" | "));
    let _ = writeln!(s, "|---|{}", "---:|".repeat(ks.len()));
    let _ = writeln!(s, "| MPJPE | {} |", join(&scores.per_horizon_mm, mm));
    let _ = writeln!(s, "| validity F1 | {} |", join(&b.validity_f1_per_step, ratio));
    let _ =
        writeln!(s, "| F1, repeat last validity | {} |", join(&b.repeat_last_validity_f1_per_step, ratio));
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "Camera-stabilised MPJVE (every step in the ego camera of frame t): {}, per frame {} mm ({STABILISED_NOTE}).",
        stabilised_mm(report.stabilised.stabilised_mpjve_mm),
        mm(scores.mpjve_mm)
    );
    let _ = writeln!(s);
    s.push_str(&format_breakdown(report));
    s
}

/// Figures joined by ` | `.
fn join(v: &[Option<f64>], f: fn(Option<f64>) -> String) -> String {
    v.iter().map(|x| f(*x)).collect::<Vec<_>>().join(" | ")
}

/// A camera-stabilised figure in mm: `—` with the reason when missing.
fn stabilised_mm(x: Option<f64>) -> String {
    x.map_or_else(|| "— (needs every sample's ego_extrinsics)".to_string(), |v| format!("{v:.2} mm"))
}

/// The breakdowns: a line of wrist figures, a line of validity figures beside those of repeating
/// the last validity, the in-view / out-of-view table (a row `all`, then one row per bucket of
/// frames out of view when the report has them — `eval` has them, `score` not), then the table of
/// the ego visibility groups.
pub fn format_breakdown(report: &Report) -> String {
    let b = &report.breakdown;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Wrist (not root-aligned): ADE {} mm, FDE {} mm.",
        mm(b.wrist_ade_mm),
        mm(b.wrist_fde_mm)
    );
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "Validity (pred_valid ≥ {VALIDITY_THRESHOLD}): precision {}, recall {}, F1 {} (repeat last validity: precision {}, recall {}, F1 {})",
        ratio(b.validity_precision),
        ratio(b.validity_recall),
        ratio(b.validity_f1),
        ratio(b.repeat_last_validity_precision),
        ratio(b.repeat_last_validity_recall),
        ratio(b.repeat_last_validity_f1)
    );
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "| Hands (wrist at t) | in view: MPJPE (mm) | MPJVE (mm) | hands | out of view: MPJPE (mm) | MPJVE (mm) | hands |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|");
    let group = |g: &GroupScores| format!("{} | {} | {}", mm(g.mpjpe_mm), mm(g.mpjve_mm), g.hands);
    let _ = writeln!(s, "| all | {} | {} |", group(&b.in_view), group(&b.out_of_view));
    for h in report.by_frames_out_of_view.as_deref().unwrap_or_default() {
        let _ = writeln!(
            s,
            "| out of view in {} observed frames | {} | {} |",
            h.frames,
            group(&h.in_view),
            group(&h.out_of_view)
        );
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "| Joints by ego view at t | root-aligned MPJPE (mm) | entries |");
    let _ = writeln!(s, "|---|---:|---:|");
    let v = &b.by_ego_visibility;
    let joints = |label: &str, g: &JointGroup| format!("| {label} | {} | {} |", mm(g.mpjpe_mm), g.entries);
    let _ = writeln!(s, "{}", joints("visible", &v.visible));
    let _ = writeln!(s, "{}", joints("hidden, hand in view", &v.hidden_hand_in_view));
    let _ = writeln!(s, "{}", joints("hand out of view", &v.hand_out_of_view));
    s
}

/// Several methods in the paper's layout (Table 1: MPJPE ↓, MPJVE ↓ in mm) with absolute and
/// final-step MPJPE, then one per-horizon row per method (`eval` with one row, the demo's table).
pub fn format_comparison(rows: &[(String, Scores)]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| Method | MPJPE ↓ (mm) | MPJVE ↓ (mm) | abs. MPJPE (mm) | final-step MPJPE (mm) | samples |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|");
    for (name, sc) in rows {
        let _ = writeln!(
            s,
            "| {name} | {} | {} | {} | {} | {} |",
            mm(sc.mpjpe_mm),
            mm(sc.mpjve_mm),
            mm(sc.mpjpe_abs_mm),
            mm(sc.final_mm),
            sc.samples
        );
    }
    let h = rows.iter().map(|(_, s)| s.per_horizon_mm.len()).max().unwrap_or(0);
    let _ = writeln!(s);
    let _ = writeln!(s, "Root-aligned MPJPE per horizon step k (mm):");
    let _ = writeln!(s);
    let ks: Vec<String> = (1..=h).map(|k| k.to_string()).collect();
    let _ = writeln!(s, "| Method | {} |", ks.join(" | "));
    let _ = writeln!(s, "|---|{}", "---:|".repeat(h));
    for (name, sc) in rows {
        let v: Vec<String> = sc.per_horizon_mm.iter().map(|x| mm(*x)).collect();
        let _ = writeln!(s, "| {name} | {} |", v.join(" | "));
    }
    s
}

/// Several methods' reports (`eval` with one row, the demo's table): [`format_comparison`] of
/// their scores, then the camera-stabilised MPJVE beside the per-frame one, then the validity F1
/// overall and per horizon step k with the rows of repeating the last validity (one row when every
/// report has the same, as on one split; else one per method).
pub fn format_report_comparison(rows: &[(String, Report)]) -> String {
    let scores: Vec<(String, Scores)> = rows.iter().map(|(n, r)| (n.clone(), r.scores.clone())).collect();
    let mut s = format_comparison(&scores);
    let _ = writeln!(s);
    let _ =
        writeln!(s, "Camera-stabilised MPJVE: every step in the ego camera of frame t ({STABILISED_NOTE}):");
    let _ = writeln!(s);
    let _ = writeln!(s, "| Method | stabilised MPJVE ↓ (mm) | per-frame MPJVE (mm) |");
    let _ = writeln!(s, "|---|---:|---:|");
    for (name, r) in rows {
        let _ =
            writeln!(s, "| {name} | {} | {} |", mm(r.stabilised.stabilised_mpjve_mm), mm(r.scores.mpjve_mm));
    }
    let h = rows.iter().map(|(_, r)| r.breakdown.validity_f1_per_step.len()).max().unwrap_or(0);
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "Validity F1 (pred_valid ≥ {VALIDITY_THRESHOLD}), over all steps and per horizon step k; repeat last validity: each joint valid at every step iff valid at t:"
    );
    let _ = writeln!(s);
    let ks: Vec<String> = (1..=h).map(|k| k.to_string()).collect();
    let _ = writeln!(s, "| Method | all | {} |", ks.join(" | "));
    let _ = writeln!(s, "|---|---:|{}", "---:|".repeat(h));
    for (name, r) in rows {
        let b = &r.breakdown;
        let _ =
            writeln!(s, "| {name} | {} | {} |", ratio(b.validity_f1), join(&b.validity_f1_per_step, ratio));
    }
    let repeat = |r: &Report| {
        (r.breakdown.repeat_last_validity_f1, r.breakdown.repeat_last_validity_f1_per_step.clone())
    };
    let shared = rows.windows(2).all(|w| repeat(&w[0].1) == repeat(&w[1].1));
    for (name, r) in rows.iter().take(if shared { 1 } else { rows.len() }) {
        let label = if shared {
            "Repeat last validity".to_string()
        } else {
            format!("Repeat last validity ({name})")
        };
        let (all, steps) = repeat(r);
        let _ = writeln!(s, "| {label} | {} | {} |", ratio(all), join(&steps, ratio));
    }
    s
}
