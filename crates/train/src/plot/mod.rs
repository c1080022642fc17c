//! Plots as PNG with no system fonts (the built-in 5×7 bitmap font of [`datasets::font`]), drawn
//! on the workspace's one raster type, [`RgbImage`], with [`datasets::draw`]: the per-horizon
//! error curve (MPJPE against the forecast step k, one line per method), the training curves
//! (loss terms and validation MPJPE against the step, from `metrics.jsonl`), labelled scatter
//! plots in side-by-side panels ([`ScatterPlot`], the t-SNE maps of the paper's Fig. 5) and heat
//! maps over two hyper-parameters ([`HeatMap`], the λ grid of Fig. 6).

mod heatmap;
mod scatter;

pub use heatmap::{HeatMap, viridis};
pub use scatter::{ScatterPanel, ScatterPlot};

use crate::metrics_log::MetricsRecord;
use datasets::draw::{fill_rect, line_square, text, text_vertical, text_width};
use datasets::font::GLYPH_H;
use datasets::fsio::write_atomic;
use datasets::image::{PngCompression, RgbImage, encode_png_with};
use std::path::Path;

/// An RGB colour.
pub type Rgb = [u8; 3];

/// Line colours, in order (Tableau 10).
pub const PALETTE: [Rgb; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
];

const WHITE: Rgb = [255, 255, 255];
const BLACK: Rgb = [0, 0, 0];
const GRID: Rgb = [225, 225, 225];

/// Errors of plotting.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Writing the file.
    #[error("{path}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// Nothing to plot.
    #[error("nothing to plot: {0}")]
    Empty(String),
    /// Data that does not fit the plot (lengths, group indices).
    #[error("cannot plot: {0}")]
    Invalid(String),
}

/// Writes `img` as a PNG file, atomically (figures use [`PngCompression::Balanced`]).
pub fn save_png(img: &RgbImage, path: &Path) -> Result<(), PlotError> {
    let bytes = encode_png_with(img, PngCompression::Balanced);
    write_atomic(path, &bytes).map_err(|source| PlotError::Io { path: path.to_path_buf(), source })
}

/// Draws the one-pixel outline of the rectangle `[x0, x1) × [y0, y1)`.
pub(crate) fn frame(img: &mut RgbImage, x0: i64, y0: i64, x1: i64, y1: i64, rgb: Rgb) {
    fill_rect(img, x0, y0, x1, y0 + 1, rgb);
    fill_rect(img, x0, y1 - 1, x1, y1, rgb);
    fill_rect(img, x0, y0, x0 + 1, y1, rgb);
    fill_rect(img, x1 - 1, y0, x1, y1, rgb);
}

/// Relative luminance (Rec. 709 weights) of a colour, 0 (black) to 1 (white).
pub(crate) fn luminance(c: Rgb) -> f64 {
    (0.2126 * f64::from(c[0]) + 0.7152 * f64::from(c[1]) + 0.0722 * f64::from(c[2])) / 255.0
}

/// One line of a plot.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// Points (x, y); non-finite values break the line.
    pub points: Vec<(f64, f64)>,
    /// Line colour (default: the series' place in [`PALETTE`]).
    pub color: Option<Rgb>,
}

impl Series {
    /// The colour of the `i`-th series of a plot.
    fn rgb(&self, i: usize) -> Rgb {
        self.color.unwrap_or(PALETTE[i % PALETTE.len()])
    }
}

/// A line chart.
#[derive(Debug, Clone, PartialEq)]
pub struct LinePlot {
    /// Title, above the chart.
    pub title: String,
    /// X axis label.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series>,
    /// Start the y axis at 0 (errors, losses).
    pub y_from_zero: bool,
    /// Draw a marker at every point.
    pub markers: bool,
    /// Integer x ticks only (horizon steps).
    pub integer_x: bool,
    /// Logarithmic y axis (loss terms that differ by decades); values ≤ 0 break the line.
    pub log_y: bool,
}

/// A "nice" tick step (1, 2 or 5 × 10^k) giving about `target` ticks over `span`.
pub fn nice_step(span: f64, target: usize) -> f64 {
    if !(span.is_finite() && span > 0.0) {
        return 1.0;
    }
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    let nice = if f <= 1.0 {
        1.0
    } else if f <= 2.0 {
        2.0
    } else if f <= 5.0 {
        5.0
    } else {
        10.0
    };
    nice * mag
}

/// Tick values from `lo` to `hi` with `step`.
pub fn ticks(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let first = (lo / step).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

/// A tick label with as many decimals as `step` needs.
pub fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 { 0 } else { (-step.log10().floor()) as usize };
    let s = format!("{v:.decimals$}");
    if s == "-0" { "0".into() } else { s }
}

/// Ticks of a log10 axis from decade `lo` to decade `hi` (exponents), as (exponent, label): every
/// decade, and 2 and 5 times it when the axis spans at most two decades.
pub fn log_ticks(lo: f64, hi: f64) -> Vec<(f64, String)> {
    let (lo, hi) = (lo.floor() as i32, hi.ceil() as i32);
    let mults: &[f64] = if hi - lo <= 2 { &[1.0, 2.0, 5.0] } else { &[1.0] };
    let mut out = Vec::new();
    for e in lo..=hi {
        for &m in mults {
            let v = m * 10f64.powi(e);
            if v.log10() <= f64::from(hi) + 1e-9 {
                out.push((v.log10(), log_label(m, e)));
            }
        }
    }
    out
}

/// `m × 10^e` as a short label: plain from 0.001 to 10,000, else `m`e`e`.
fn log_label(m: f64, e: i32) -> String {
    if (-3..=4).contains(&e) {
        let v = m * 10f64.powi(e);
        let decimals = (-e).max(0) as usize;
        format!("{v:.decimals$}")
    } else {
        format!("{m}e{e}")
    }
}

impl LinePlot {
    /// Renders the plot on a white `width × height` image.
    pub fn render(&self, width: usize, height: usize) -> Result<RgbImage, PlotError> {
        // Points in plot space: y is log10(y) on a log axis, where y ≤ 0 has no place.
        let fy = |y: f64| {
            if !self.log_y {
                y
            } else if y > 0.0 {
                y.log10()
            } else {
                f64::NAN
            }
        };
        let pts: Vec<(f64, f64)> = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|&(x, y)| (x, fy(y))))
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        if pts.is_empty() {
            return Err(PlotError::Empty(self.title.clone()));
        }
        let (mut x0, mut x1) = pts.iter().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
        let (mut y0, mut y1) = pts.iter().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
        if x1 - x0 <= 0.0 {
            x0 -= 1.0;
            x1 += 1.0;
        }
        let yticks: Vec<(f64, String)> = if self.log_y {
            y0 = y0.floor();
            y1 = y1.ceil().max(y0 + 1.0);
            log_ticks(y0, y1)
        } else {
            if self.y_from_zero {
                y0 = y0.min(0.0);
            }
            if y1 - y0 <= 0.0 {
                y1 = y0 + if y0 == 0.0 { 1.0 } else { y0.abs() * 0.1 };
            }
            let ystep = nice_step(y1 - y0, 5);
            y1 = (y1 / ystep).ceil() * ystep;
            if !self.y_from_zero {
                y0 = (y0 / ystep).floor() * ystep;
            }
            ticks(y0, y1, ystep).into_iter().map(|v| (v, tick_label(v, ystep))).collect()
        };
        let xstep = if self.integer_x { nice_step(x1 - x0, 10).max(1.0) } else { nice_step(x1 - x0, 6) };

        let mut c = RgbImage::filled(width as u32, height as u32, WHITE);
        let sc = 2; // font scale
        let ch = (GLYPH_H * sc) as i64;
        let (left, right, top, bottom) = (30 + 7 * 12 * sc as i64 / 2, 24i64, 20 + 2 * ch, 34 + 2 * ch);
        let (pw, ph) = ((width as i64 - left - right).max(10), (height as i64 - top - bottom).max(10));
        let px = |x: f64| left as f64 + (x - x0) / (x1 - x0) * pw as f64;
        let py = |y: f64| (top + ph) as f64 - (y - y0) / (y1 - y0) * ph as f64;

        // Title.
        let tw = text_width(&self.title, sc) as i64;
        text(&mut c, (width as i64 - tw) / 2, 10, &self.title, sc, BLACK);
        // Grid, ticks, labels.
        for (v, label) in &yticks {
            let y = py(*v).round() as i64;
            fill_rect(&mut c, left, y, left + pw, y + 1, GRID);
            let lw = text_width(label, sc) as i64;
            text(&mut c, left - 8 - lw, y - ch / 2, label, sc, BLACK);
        }
        for v in ticks(x0, x1, xstep) {
            let x = px(v).round() as i64;
            fill_rect(&mut c, x, top, x + 1, top + ph, GRID);
            fill_rect(&mut c, x, top + ph, x + 1, top + ph + 5, BLACK);
            let label = tick_label(v, xstep);
            let lw = text_width(&label, sc) as i64;
            text(&mut c, x - lw / 2, top + ph + 8, &label, sc, BLACK);
        }
        // Axes.
        fill_rect(&mut c, left, top, left + 1, top + ph + 1, BLACK);
        fill_rect(&mut c, left, top + ph, left + pw + 1, top + ph + 1, BLACK);
        let xw = text_width(&self.x_label, sc) as i64;
        text(&mut c, left + (pw - xw) / 2, top + ph + 16 + ch, &self.x_label, sc, BLACK);
        let yw = text_width(&self.y_label, sc) as i64;
        text_vertical(&mut c, 6, top + (ph + yw) / 2, &self.y_label, sc, BLACK);
        // Lines.
        for (i, s) in self.series.iter().enumerate() {
            let col = s.rgb(i);
            let mut prev: Option<[f64; 2]> = None;
            for &(x, y) in &s.points {
                let y = fy(y);
                if !(x.is_finite() && y.is_finite()) {
                    prev = None;
                    continue;
                }
                let p = [px(x), py(y)];
                if let Some(q) = prev {
                    line_square(&mut c, q, p, 2, col);
                }
                if self.markers {
                    fill_rect(
                        &mut c,
                        p[0] as i64 - 3,
                        p[1] as i64 - 3,
                        p[0] as i64 + 4,
                        p[1] as i64 + 4,
                        col,
                    );
                }
                prev = Some(p);
            }
        }
        // Legend, top right inside the plot area.
        if self.series.len() > 1 || self.series.first().is_some_and(|s| !s.name.is_empty()) {
            let lw = self.series.iter().map(|s| text_width(&s.name, sc)).max().unwrap_or(0) as i64;
            let (bw, bh) = (lw + 40, 8 + self.series.len() as i64 * (ch + 6));
            // The corner of the plot area that covers the fewest data points.
            let corners = [
                (left + pw - 8 - bw, top + 8),
                (left + 8, top + 8),
                (left + pw - 8 - bw, top + ph - 8 - bh),
                (left + 8, top + ph - 8 - bh),
            ];
            let covered = |(x, y): (i64, i64)| {
                pts.iter()
                    .filter(|p| {
                        let (u, v) = (px(p.0), py(p.1));
                        u >= (x - 6) as f64
                            && u <= (x + bw + 6) as f64
                            && v >= (y - 6) as f64
                            && v <= (y + bh + 6) as f64
                    })
                    .count()
            };
            let (bx0, by0) = corners.iter().copied().min_by_key(|&c| covered(c)).unwrap_or(corners[0]);
            let (bx1, by1) = (bx0 + bw, by0 + bh);
            fill_rect(&mut c, bx0, by0, bx1, by1, WHITE);
            for (x, y) in [(bx0, by0), (bx0, by1)] {
                fill_rect(&mut c, x, y, bx1, y + 1, GRID);
            }
            for (i, s) in self.series.iter().enumerate() {
                let y = by0 + 6 + i as i64 * (ch + 6);
                let col = s.rgb(i);
                fill_rect(&mut c, bx0 + 6, y + ch / 2 - 1, bx0 + 28, y + ch / 2 + 2, col);
                text(&mut c, bx0 + 34, y, &s.name, sc, BLACK);
            }
        }
        Ok(c)
    }
}

/// The per-horizon error curve: root-aligned MPJPE (mm) against the forecast step k = 1..T̄, one
/// line per `(method, per_horizon_mm)`; steps without a value break the line.
pub fn per_horizon_plot(methods: &[(&str, &[Option<f64>])]) -> LinePlot {
    LinePlot {
        title: "MPJPE per forecast step".into(),
        x_label: "forecast step k".into(),
        y_label: "MPJPE (mm)".into(),
        series: methods
            .iter()
            .map(|(name, v)| Series {
                name: (*name).to_string(),
                points: v.iter().enumerate().map(|(k, e)| ((k + 1) as f64, e.unwrap_or(f64::NAN))).collect(),
                color: None,
            })
            .collect(),
        y_from_zero: true,
        markers: true,
        integer_x: true,
        log_y: false,
    }
}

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
    let rows: Vec<RgbImage> = panels.chunks(2).map(datasets::draw::hcat).collect();
    Ok(datasets::draw::vcat(&rows))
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

    #[test]
    fn nice_steps_and_ticks() {
        assert_eq!(nice_step(10.0, 5), 2.0);
        assert_eq!(nice_step(0.37, 5), 0.1);
        assert_eq!(nice_step(740.0, 5), 200.0);
        assert_eq!(ticks(0.0, 1.0, 0.25), vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        assert_eq!(tick_label(0.2, 0.1), "0.2");
        assert_eq!(tick_label(200.0, 200.0), "200");
    }

    #[test]
    fn per_horizon_plot_renders_and_encodes() {
        let a = [Some(10.0), Some(14.0), Some(19.0), None, Some(30.0)];
        let b = [Some(12.0), Some(15.0), Some(17.0), Some(20.0), Some(22.0)];
        let plot = per_horizon_plot(&[("constant pose", &a), ("Exo2EgoPose", &b)]);
        let c = plot.render(640, 400).expect("render");
        // Both line colours appear.
        let has = |col: Rgb| (0..c.height).any(|y| (0..c.width).any(|x| c.get(x, y) == col));
        assert!(has(PALETTE[0]) && has(PALETTE[1]));
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("h.png");
        save_png(&c, &p).expect("save");
        assert_eq!(&std::fs::read(&p).expect("read")[..8], b"\x89PNG\r\n\x1a\n");
        let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&p).expect("open")));
        let reader = decoder.read_info().expect("info");
        assert_eq!((reader.info().width, reader.info().height), (640, 400));
    }

    #[test]
    fn empty_plot_is_an_error_and_training_plots_skip_missing_data() {
        let e = per_horizon_plot(&[("x", &[None, None])]).render(100, 100);
        assert!(matches!(e, Err(PlotError::Empty(_))));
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
    fn log_ticks_cover_the_decades() {
        let t = log_ticks(-3.0, 0.0);
        let labels: Vec<&str> = t.iter().map(|(_, l)| l.as_str()).collect();
        assert_eq!(labels, ["0.001", "0.01", "0.1", "1"]);
        assert!((t[0].0 + 3.0).abs() < 1e-12);
        let fine: Vec<String> = log_ticks(0.0, 1.0).into_iter().map(|t| t.1).collect();
        assert_eq!(fine, ["1", "2", "5", "10"]);
        assert_eq!(log_ticks(-6.0, -5.0)[0].1, "1e-6");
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
