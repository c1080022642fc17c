#![allow(missing_docs, dead_code, clippy::all)]
use hands::metrics::*;
use hands::metrics::breakdown::VALIDITY_THRESHOLD;
use serde::{Serialize};
use serde_json::Value;
use std::fmt::Write as _;
use std::io::Write;
/// What `score` reports on a set of forecasts: the fixed metrics of docs/design.md §3 and the
/// breakdowns (docs/forecast-format.md). Serialises as one flat object, the [`Scores`] keys first.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FileScores {
    /// The paper's figures and the per-horizon row.
    #[serde(flatten)]
    pub scores: Scores,
    /// Wrist ADE/FDE, in view / out of view, validity precision / recall / F1.
    #[serde(flatten)]
    pub breakdown: Breakdown,
}

/// Scores forecasts of `horizon` steps: one pass over the samples feeds both accumulators
/// (`score` and `eval` share it). A sample of another horizon is an error naming its index.
pub fn score_forecasts(horizon: usize, samples: &[ForecastSample]) -> Result<FileScores, String> {
    let mut acc = MetricsAccumulator::new(horizon);
    let mut breakdown = BreakdownAccumulator::new(horizon);
    for (index, s) in samples.iter().enumerate() {
        acc.add_sample(s).map_err(|e| format!("{index}: {e}"))?;
        breakdown.add_sample(s).map_err(|e| format!("{index}: {e}"))?;
    }
    Ok(FileScores { scores: acc.finish(), breakdown: breakdown.finish() })
}

/// The `score --json` object (a figure with nothing counted is `null`). As a [`Value`] its keys
/// are sorted; [`scores_json_line`] keeps the documented order.
pub fn scores_json(scores: &FileScores) -> Value {
    // A flat struct of numbers: converting it cannot fail.
    serde_json::to_value(scores).expect("scores convert to JSON")
}

/// The `score --json` line: `{"samples", "mpjpe_mm", "mpjve_mm", "mpjpe_abs_mm", "final_mm",
/// "per_horizon_mm", "wrist_ade_mm", "wrist_fde_mm", "in_view", "out_of_view",
/// "validity_precision", "validity_recall", "validity_f1"}` in that order, `{"mpjpe_mm",
/// "mpjve_mm", "hands"}` inside `in_view` / `out_of_view`.
pub fn scores_json_line(scores: &FileScores) -> String {
    json_line(scores)
}

/// `value` as one JSON line in its field order, with a space after each `:` and `,`.
pub fn json_line<T: Serialize + ?Sized>(value: &T) -> String {
    let mut out = Vec::new();
    let mut ser = serde_json::Serializer::with_formatter(&mut out, Spaced);
    // Plain structs of numbers and strings into memory: serialising cannot fail.
    value.serialize(&mut ser).expect("serialising scores to memory");
    String::from_utf8(out).expect("serde_json writes UTF-8")
}

/// serde_json's compact layout with `": "` and `", "`.
struct Spaced;

impl serde_json::ser::Formatter for Spaced {
    fn begin_array_value<W: ?Sized + Write>(&mut self, w: &mut W, first: bool) -> std::io::Result<()> {
        if first { Ok(()) } else { w.write_all(b", ") }
    }
    fn begin_object_key<W: ?Sized + Write>(&mut self, w: &mut W, first: bool) -> std::io::Result<()> {
        if first { Ok(()) } else { w.write_all(b", ") }
    }
    fn begin_object_value<W: ?Sized + Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        w.write_all(b": ")
    }
}

fn fmt_mm(x: Option<f64>) -> String {
    x.map_or_else(|| "—".to_string(), |v| format!("{v:.2}"))
}

fn fmt_ratio(x: Option<f64>) -> String {
    x.map_or_else(|| "—".to_string(), |v| format!("{v:.3}"))
}

/// The scores as Markdown tables in the paper's layout (Table 1: method | MPJPE ↓ | MPJVE ↓, mm,
/// two decimals), followed by the extra figures, the per-horizon row and the breakdowns.
pub fn format_scores_table(method: &str, file: &FileScores) -> String {
    let scores = &file.scores;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| Method | MPJPE ↓ (mm) | MPJVE ↓ (mm) | abs. MPJPE (mm) | final-step MPJPE (mm) | samples |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|");
    let _ = writeln!(
        s,
        "| {method} | {} | {} | {} | {} | {} |",
        fmt_mm(scores.mpjpe_mm),
        fmt_mm(scores.mpjve_mm),
        fmt_mm(scores.mpjpe_abs_mm),
        fmt_mm(scores.final_mm),
        scores.samples
    );
    let _ = writeln!(s);
    let _ = writeln!(s, "Root-aligned MPJPE per horizon step k (mm):");
    let _ = writeln!(s);
    let ks: Vec<String> = (1..=scores.per_horizon_mm.len()).map(|k| k.to_string()).collect();
    let _ = writeln!(s, "| k | {} |", ks.join(" | "));
    let _ = writeln!(s, "|---|{}", "---:|".repeat(ks.len()));
    let vals: Vec<String> = scores.per_horizon_mm.iter().map(|v| fmt_mm(*v)).collect();
    let _ = writeln!(s, "| MPJPE | {} |", vals.join(" | "));
    let _ = writeln!(s);
    s.push_str(&format_breakdown(&file.breakdown, &[]));
    s
}

/// The breakdowns: one line of wrist and validity figures, then the in-view / out-of-view table
/// (a row `all`, then one row per bucket of `history` when given — `eval` has them, `score` not).
pub fn format_breakdown(b: &Breakdown, history: &[HistoryBucket]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Wrist (not root-aligned): ADE {} mm, FDE {} mm. Validity (pred_valid ≥ {VALIDITY_THRESHOLD}): precision {}, recall {}, F1 {}",
        fmt_mm(b.wrist_ade_mm),
        fmt_mm(b.wrist_fde_mm),
        fmt_ratio(b.validity_precision),
        fmt_ratio(b.validity_recall),
        fmt_ratio(b.validity_f1)
    );
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "| Hands (wrist at t) | in view: MPJPE (mm) | MPJVE (mm) | hands | out of view: MPJPE (mm) | MPJVE (mm) | hands |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|");
    let group = |g: &GroupScores| format!("{} | {} | {}", fmt_mm(g.mpjpe_mm), fmt_mm(g.mpjve_mm), g.hands);
    let _ = writeln!(s, "| all | {} | {} |", group(&b.in_view), group(&b.out_of_view));
    for h in history {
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

/// What `eval` reports: the `score --json` figures of the forecasts and their split by the
/// number of observed frames in which each hand was out of view. Serialises as the `score --json`
/// object with one more key, `by_frames_out_of_view`: `{"0": {"in_view", "out_of_view"}, "1-2":
/// ..., "3-5": ..., "6+": ...}` (the buckets of `hands::metrics::OUT_OF_VIEW_BUCKETS`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EvalReport {
    /// The figures `score` computes from the forecast file.
    #[serde(flatten)]
    pub file: FileScores,
    /// One entry per bucket, in bucket order.
    #[serde(serialize_with = "buckets_by_label")]
    pub by_frames_out_of_view: Vec<HistoryBucket>,
}

fn buckets_by_label<S: serde::Serializer>(b: &[HistoryBucket], s: S) -> Result<S::Ok, S::Error> {
    s.collect_map(b.iter().map(|x| (x.frames, x)))
}

/// The `eval --json` line and the content of `<split>.json`: the `score --json` keys in their
/// order, then `by_frames_out_of_view`.
pub fn report_json_line(report: &EvalReport) -> String {
    json_line(report)
}

/// The breakdowns of `score` with one row per history bucket.
pub fn format_report_breakdown(report: &EvalReport) -> String {
    format_breakdown(&report.file.breakdown, &report.by_frames_out_of_view)
}

fn mm(x: Option<f64>) -> String {
    x.map_or_else(|| "—".to_string(), |v| format!("{v:.2}"))
}

/// Several methods in the paper's layout (Table 1: MPJPE ↓, MPJVE ↓ in mm) with absolute and
/// final-step MPJPE, then one per-horizon row per method.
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
