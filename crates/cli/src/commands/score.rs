//! `exo2egopose score FILE [--json]`: scores a forecast file (docs/design.md §3) without a model.
//!
//! Prints the paper's table (MPJPE, MPJVE in mm) with absolute MPJPE, the final-step error, the
//! per-horizon rows (MPJPE, validity F1, the F1 of repeating the last validity), the
//! camera-stabilised MPJVE and the breakdowns, or with `--json` exactly `{"samples", "mpjpe_mm",
//! "mpjve_mm", "mpjpe_abs_mm", "final_mm", "per_horizon_mm", "wrist_ade_mm", "wrist_fde_mm",
//! "in_view", "out_of_view", "validity_precision", "validity_recall", "validity_f1",
//! "validity_f1_per_step", "repeat_last_validity_precision", "repeat_last_validity_recall",
//! "repeat_last_validity_f1", "repeat_last_validity_f1_per_step", "by_ego_visibility",
//! "stabilised_mpjpe_mm", "stabilised_mpjpe_abs_mm", "stabilised_mpjve_mm"}` in that order
//! (docs/forecast-format.md). A malformed file, or one without samples, is an error naming it.

use datasets::forecast_file::read_forecast_file;
use eval::report::score_file;
use eval::table::format_scores_table;
use std::path::PathBuf;

/// Arguments of `score`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Forecast file (JSON, `docs/forecast-format.md`), as written by `eval`.
    pub file: PathBuf,
    /// Print the scores as one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Name of the method in the table (default: the file's `meta.method`, else its file name).
    #[arg(long)]
    pub name: Option<String>,
}

/// Runs `score`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let file = read_forecast_file(&args.file)?;
    let source = args.file.display().to_string();
    let report = score_file(&file, &source)?;
    if args.json {
        println!("{}", report.json_line());
        return Ok(());
    }
    let name = args
        .name
        .or_else(|| {
            file.meta.as_ref().and_then(|m| m.get("method")).and_then(|m| m.as_str()).map(str::to_string)
        })
        .unwrap_or_else(|| {
            args.file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
        });
    println!("{source} — {} samples, horizon {}", report.scores.samples, file.horizon);
    println!();
    print!("{}", format_scores_table(&name, &report));
    Ok(())
}
