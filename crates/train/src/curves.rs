//! The training curves of a run, from its `metrics.jsonl` records: every loss term against the
//! step (a log-scale overview and one panel per term) and the validation MPJPE / MPJVE. The
//! trainer writes them at the end of a run (`RUN/plots/train_loss.png`, `val_error.png`) and
//! `exo2egopose plots` redraws them. Drawn with the chart primitives of `datasets::chart`.

use std::path::Path;

use datasets::chart::{LinePlot, PlotError, Series, WHITE, save_png};
use datasets::draw::{hcat, vcat};
use datasets::image::RgbImage;

use crate::metrics_log::MetricsRecord;

/// Training curves from `metrics.jsonl` records: every figure named in `figures` of the records of
/// `split` against the step (e.g. `split = "train"`, `figures = ["loss", "loss_pose"]`, or `"val"`
/// with `["mpjpe_mm"]`).
pub fn curves_plot(
    records: &[MetricsRecord],
    split: &str,
    figures: &[&str],
    title: &str,
    y_label: &str,
) -> LinePlot {
    let series = figures
        .iter()
        .map(|f| Series {
            name: (*f).to_string(),
            points: records
                .iter()
                .filter(|r| r.split == split)
                .filter_map(|r| r.get(f).map(|v| (r.step as f64, v)))
                .collect(),
            color: None,
        })
        .filter(|s| !s.points.is_empty())
        .collect();
    LinePlot {
        title: title.into(),
        x_label: "step".into(),
        y_label: y_label.into(),
        series,
        y_from_zero: true,
        markers: split != "train",
        integer_x: false,
        log_y: false,
    }
}

/// The training-loss figure: a first panel with every term of `loss_terms` that has a positive
/// value on one log axis (terms differ by decades, so a linear axis flattens all but the largest),
/// then one panel per such term on its own linear axis, two panels a row. A term that is zero at
/// every logged step (a method without it) is left out; an empty figure is [`PlotError::Empty`].
pub fn loss_panels(records: &[MetricsRecord], loss_terms: &[&str]) -> Result<RgbImage, PlotError> {
    let mut all = curves_plot(records, "train", loss_terms, "Training loss terms (log scale)", "loss");
    let series: Vec<Series> = std::mem::take(&mut all.series)
        .into_iter()
        .filter(|s| s.points.iter().any(|p| p.1 > 0.0 && p.1.is_finite()))
        .collect();
    if series.is_empty() {
        return Err(PlotError::Empty("training loss".into()));
    }
    let (pw, ph) = (640usize, 400usize);
    let series: Vec<Series> =
        series.into_iter().enumerate().map(|(i, s)| Series { color: Some(s.rgb(i)), ..s }).collect();
    let overview = LinePlot { series: series.clone(), log_y: true, ..all };
    let mut panels = vec![overview.render(pw, ph)?];
    for s in &series {
        let one = LinePlot {
            title: s.name.clone(),
            series: vec![Series { name: String::new(), ..s.clone() }],
            log_y: false,
            ..overview.clone()
        };
        panels.push(one.render(pw, ph)?);
    }
    if panels.len() % 2 == 1 {
        panels.push(RgbImage::filled(pw as u32, ph as u32, WHITE));
    }
    let rows: Vec<RgbImage> = panels.chunks(2).map(hcat).collect();
    Ok(vcat(&rows))
}

/// Writes the training figures of a run into `dir`, skipping a figure that has no data, and
/// returns the files written: `train_loss.png` ([`loss_panels`] of `loss_terms`) and
/// `val_error.png` (validation MPJPE and MPJVE against the step).
pub fn write_training_plots(
    dir: &Path,
    records: &[MetricsRecord],
    loss_terms: &[&str],
) -> Result<Vec<std::path::PathBuf>, PlotError> {
    let mut written = Vec::new();
    let mut save = |name: &str, img: &RgbImage| -> Result<(), PlotError> {
        let p = dir.join(name);
        save_png(img, &p)?;
        written.push(p);
        Ok(())
    };
    match loss_panels(records, loss_terms) {
        Ok(img) => save("train_loss.png", &img)?,
        Err(PlotError::Empty(_)) => {}
        Err(e) => return Err(e),
    }
    let val = curves_plot(records, "val", &["mpjpe_mm", "mpjve_mm"], "Validation error", "mm");
    if !val.series.is_empty() {
        save("val_error.png", &val.render(800, 500)?)?;
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use datasets::chart::{PALETTE, Rgb};

    #[test]
    fn training_plots_skip_missing_data() {
        let recs: Vec<MetricsRecord> = (0..20)
            .map(|i| {
                MetricsRecord::new(
                    i * 10,
                    i / 5,
                    "train",
                    &[("loss", 1.0 / (1.0 + i as f64)), ("loss_pose", 0.5)],
                )
            })
            .collect();
        let dir = tempfile::tempdir().expect("tempdir");
        let files = write_training_plots(dir.path(), &recs, &["loss", "loss_pose"]).expect("plots");
        assert_eq!(files.len(), 1);
        assert!(files[0].ends_with("train_loss.png"));
    }

    #[test]
    fn loss_panels_show_every_nonzero_term() {
        // Terms four decades apart, and one that is zero at every step (left out).
        let recs: Vec<MetricsRecord> = (1..40)
            .map(|i| {
                let d = 1.0 / f64::from(i);
                MetricsRecord::new(
                    u64::from(i as u32),
                    0,
                    "train",
                    &[("loss", 1.0 + d), ("loss_pose", 1e-4 * d), ("loss_ego", 0.0)],
                )
            })
            .collect();
        let img = loss_panels(&recs, &["loss", "loss_pose", "loss_ego"]).expect("panels");
        // Overview + two term panels, padded to two rows of two 640 × 400 panels.
        assert_eq!((img.width, img.height), (1280, 800));
        let count = |col: Rgb, x0: u32, y0: u32| {
            (y0..y0 + 400).map(|y| (x0..x0 + 640).filter(|&x| img.get(x, y) == col).count()).sum::<usize>()
        };
        // Both terms are drawn on the log overview; each term panel draws its own colour only.
        assert!(count(PALETTE[0], 0, 0) > 200 && count(PALETTE[1], 0, 0) > 200);
        assert!(count(PALETTE[0], 640, 0) > 200 && count(PALETTE[1], 640, 0) == 0);
        assert!(count(PALETTE[1], 0, 400) > 200 && count(PALETTE[0], 0, 400) == 0);
        // On the log overview the 1e-4 term lies wholly below the total (a linear axis would draw
        // it on the zero line); measured in a middle column band, away from the legend.
        let rows = |col: Rgb| {
            let ys: Vec<u32> = (0..400).filter(|&y| (300..340).any(|x| img.get(x, y) == col)).collect();
            (ys[0], ys[ys.len() - 1])
        };
        let (total, pose) = (rows(PALETTE[0]), rows(PALETTE[1]));
        assert!(pose.0 > total.1, "pose rows {pose:?} below total rows {total:?}");
        let zeros: Vec<MetricsRecord> =
            (0..3).map(|i| MetricsRecord::new(i, 0, "train", &[("loss_ego", 0.0)])).collect();
        assert!(matches!(loss_panels(&zeros, &["loss_ego"]), Err(PlotError::Empty(_))));
    }
}
