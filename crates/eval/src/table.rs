//! The Markdown tables of `score`, `eval` and the demo: the paper's layout (Table 1: method |
//! MPJPE ↓ | MPJVE ↓, mm, two decimals) with absolute and final-step MPJPE, the per-horizon row,
//! and the breakdowns. A figure with nothing counted is `—`.

use std::fmt::Write as _;

use hands::metrics::breakdown::VALIDITY_THRESHOLD;
use hands::metrics::{GroupScores, Scores};

use crate::report::Report;

/// A figure in mm with two decimals, `—` when missing.
fn mm(x: Option<f64>) -> String {
    x.map_or_else(|| "—".to_string(), |v| format!("{v:.2}"))
}

/// A ratio with three decimals, `—` when missing.
fn ratio(x: Option<f64>) -> String {
    x.map_or_else(|| "—".to_string(), |v| format!("{v:.3}"))
}

/// The report of one method as `score` prints it: the paper's table with the extra figures, the
/// per-horizon row (one column per step k), then [`format_breakdown`].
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
    let _ = writeln!(s, "Root-aligned MPJPE per horizon step k (mm):");
    let _ = writeln!(s);
    let ks: Vec<String> = (1..=scores.per_horizon_mm.len()).map(|k| k.to_string()).collect();
    let _ = writeln!(s, "| k | {} |", ks.join(" | "));
    let _ = writeln!(s, "|---|{}", "---:|".repeat(ks.len()));
    let vals: Vec<String> = scores.per_horizon_mm.iter().map(|v| mm(*v)).collect();
    let _ = writeln!(s, "| MPJPE | {} |", vals.join(" | "));
    let _ = writeln!(s);
    s.push_str(&format_breakdown(report));
    s
}

/// The breakdowns: one line of wrist and validity figures, then the in-view / out-of-view table
/// (a row `all`, then one row per bucket of frames out of view when the report has them — `eval`
/// has them, `score` not).
pub fn format_breakdown(report: &Report) -> String {
    let b = &report.breakdown;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Wrist (not root-aligned): ADE {} mm, FDE {} mm. Validity (pred_valid ≥ {VALIDITY_THRESHOLD}): precision {}, recall {}, F1 {}",
        mm(b.wrist_ade_mm),
        mm(b.wrist_fde_mm),
        ratio(b.validity_precision),
        ratio(b.validity_recall),
        ratio(b.validity_f1)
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
