//! Charts as PNG with no system fonts (the built-in 5×7 bitmap font of [`crate::font`]), drawn on
//! the workspace's one raster type, [`RgbImage`], with [`crate::draw`]: line charts ([`LinePlot`]
//! with linear or log axes and "nice" ticks), labelled scatter plots in side-by-side panels
//! ([`ScatterPlot`], the t-SNE maps of the paper's Fig. 5) and heat maps over two
//! hyper-parameters ([`HeatMap`], the λ grid of Fig. 6), written atomically ([`save_png`]).
//!
//! These are the drawing primitives only, with no knowledge of what is drawn: the training curves
//! are `train::curves` (the trainer writes them at the end of a run), the per-horizon error curve
//! is `eval::plot`. They live here, beside [`crate::draw`] and [`crate::image`], so that both
//! crates draw with them and the crate graph keeps pointing down.

mod heatmap;
mod scatter;

pub use heatmap::{HeatMap, viridis};
pub use scatter::{ScatterPanel, ScatterPlot};

use crate::draw::{fill_rect, line_square, text, text_vertical, text_width};
use crate::font::GLYPH_H;
use crate::image::{PngCompression, RgbImage, encode_png_with};
use std::path::Path;
use util::fsio::write_atomic;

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

/// The background of every chart.
pub const WHITE: Rgb = [255, 255, 255];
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
    pub fn rgb(&self, i: usize) -> Rgb {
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

/// Where a line chart's data land on its canvas: the plot area (`left`, `top`, `pw` × `ph`
/// pixels) and the data range it spans (`x0..x1`, `y0..y1`, y in plot space).
struct Frame {
    left: i64,
    top: i64,
    pw: i64,
    ph: i64,
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl Frame {
    /// The canvas column of data x.
    fn px(&self, x: f64) -> f64 {
        self.left as f64 + (x - self.x0) / (self.x1 - self.x0) * self.pw as f64
    }
    /// The canvas row of plot-space y.
    fn py(&self, y: f64) -> f64 {
        (self.top + self.ph) as f64 - (y - self.y0) / (self.y1 - self.y0) * self.ph as f64
    }
}

/// The font scale of the charts.
const SCALE: usize = 2;

impl LinePlot {
    /// Renders the plot on a white `width × height` image.
    pub fn render(&self, width: usize, height: usize) -> Result<RgbImage, PlotError> {
        let pts: Vec<(f64, f64)> = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|&(x, y)| (x, self.plot_y(y))))
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        if pts.is_empty() {
            return Err(PlotError::Empty(self.title.clone()));
        }
        let ([x0, x1], [y0, y1], yticks) = self.ranges(&pts);
        let xstep = if self.integer_x { nice_step(x1 - x0, 10).max(1.0) } else { nice_step(x1 - x0, 6) };

        let mut c = RgbImage::filled(width as u32, height as u32, WHITE);
        let ch = (GLYPH_H * SCALE) as i64;
        let (left, right, top, bottom) = (30 + 7 * 12 * SCALE as i64 / 2, 24i64, 20 + 2 * ch, 34 + 2 * ch);
        let (pw, ph) = ((width as i64 - left - right).max(10), (height as i64 - top - bottom).max(10));
        let frame = Frame { left, top, pw, ph, x0, x1, y0, y1 };
        self.draw_axes(&mut c, &frame, &yticks, xstep, width as i64);
        self.draw_lines(&mut c, &frame);
        if self.series.len() > 1 || self.series.first().is_some_and(|s| !s.name.is_empty()) {
            self.draw_legend(&mut c, &frame, &pts);
        }
        Ok(c)
    }

    /// y in plot space: log10(y) on a log axis, where y ≤ 0 has no place (NaN).
    fn plot_y(&self, y: f64) -> f64 {
        if !self.log_y {
            y
        } else if y > 0.0 {
            y.log10()
        } else {
            f64::NAN
        }
    }

    /// The x and y ranges of the points (plot space) and the y ticks, as (position, label).
    fn ranges(&self, pts: &[(f64, f64)]) -> ([f64; 2], [f64; 2], Vec<(f64, String)>) {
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
        ([x0, x1], [y0, y1], yticks)
    }

    /// Title, grid, ticks with their labels, axes and axis labels.
    fn draw_axes(&self, c: &mut RgbImage, f: &Frame, yticks: &[(f64, String)], xstep: f64, width: i64) {
        let sc = SCALE;
        let ch = (GLYPH_H * sc) as i64;
        let (left, top, pw, ph) = (f.left, f.top, f.pw, f.ph);
        let tw = text_width(&self.title, sc) as i64;
        text(c, (width - tw) / 2, 10, &self.title, sc, BLACK);
        for (v, label) in yticks {
            let y = f.py(*v).round() as i64;
            fill_rect(c, left, y, left + pw, y + 1, GRID);
            let lw = text_width(label, sc) as i64;
            text(c, left - 8 - lw, y - ch / 2, label, sc, BLACK);
        }
        for v in ticks(f.x0, f.x1, xstep) {
            let x = f.px(v).round() as i64;
            fill_rect(c, x, top, x + 1, top + ph, GRID);
            fill_rect(c, x, top + ph, x + 1, top + ph + 5, BLACK);
            let label = tick_label(v, xstep);
            let lw = text_width(&label, sc) as i64;
            text(c, x - lw / 2, top + ph + 8, &label, sc, BLACK);
        }
        fill_rect(c, left, top, left + 1, top + ph + 1, BLACK);
        fill_rect(c, left, top + ph, left + pw + 1, top + ph + 1, BLACK);
        let xw = text_width(&self.x_label, sc) as i64;
        text(c, left + (pw - xw) / 2, top + ph + 16 + ch, &self.x_label, sc, BLACK);
        let yw = text_width(&self.y_label, sc) as i64;
        text_vertical(c, 6, top + (ph + yw) / 2, &self.y_label, sc, BLACK);
    }

    /// Every series as a line (broken where a value has no place), with markers if asked.
    fn draw_lines(&self, c: &mut RgbImage, f: &Frame) {
        for (i, s) in self.series.iter().enumerate() {
            let col = s.rgb(i);
            let mut prev: Option<[f64; 2]> = None;
            for &(x, y) in &s.points {
                let y = self.plot_y(y);
                if !(x.is_finite() && y.is_finite()) {
                    prev = None;
                    continue;
                }
                let p = [f.px(x), f.py(y)];
                if let Some(q) = prev {
                    line_square(c, q, p, 2, col);
                }
                if self.markers {
                    fill_rect(c, p[0] as i64 - 3, p[1] as i64 - 3, p[0] as i64 + 4, p[1] as i64 + 4, col);
                }
                prev = Some(p);
            }
        }
    }

    /// The legend, in the corner of the plot area that covers the fewest data points `pts`.
    fn draw_legend(&self, c: &mut RgbImage, f: &Frame, pts: &[(f64, f64)]) {
        let sc = SCALE;
        let ch = (GLYPH_H * sc) as i64;
        let (left, top, pw, ph) = (f.left, f.top, f.pw, f.ph);
        let lw = self.series.iter().map(|s| text_width(&s.name, sc)).max().unwrap_or(0) as i64;
        let (bw, bh) = (lw + 40, 8 + self.series.len() as i64 * (ch + 6));
        let corners = [
            (left + pw - 8 - bw, top + 8),
            (left + 8, top + 8),
            (left + pw - 8 - bw, top + ph - 8 - bh),
            (left + 8, top + ph - 8 - bh),
        ];
        let covered = |(x, y): (i64, i64)| {
            pts.iter()
                .filter(|p| {
                    let (u, v) = (f.px(p.0), f.py(p.1));
                    u >= (x - 6) as f64
                        && u <= (x + bw + 6) as f64
                        && v >= (y - 6) as f64
                        && v <= (y + bh + 6) as f64
                })
                .count()
        };
        let (bx0, by0) = corners.iter().copied().min_by_key(|&c| covered(c)).unwrap_or(corners[0]);
        let (bx1, by1) = (bx0 + bw, by0 + bh);
        fill_rect(c, bx0, by0, bx1, by1, WHITE);
        for (x, y) in [(bx0, by0), (bx0, by1)] {
            fill_rect(c, x, y, bx1, y + 1, GRID);
        }
        for (i, s) in self.series.iter().enumerate() {
            let y = by0 + 6 + i as i64 * (ch + 6);
            let col = s.rgb(i);
            fill_rect(c, bx0 + 6, y + ch / 2 - 1, bx0 + 28, y + ch / 2 + 2, col);
            text(c, bx0 + 34, y, &s.name, sc, BLACK);
        }
    }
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
    fn log_ticks_cover_the_decades() {
        let t = log_ticks(-3.0, 0.0);
        let labels: Vec<&str> = t.iter().map(|(_, l)| l.as_str()).collect();
        assert_eq!(labels, ["0.001", "0.01", "0.1", "1"]);
        assert!((t[0].0 + 3.0).abs() < 1e-12);
        let fine: Vec<String> = log_ticks(0.0, 1.0).into_iter().map(|t| t.1).collect();
        assert_eq!(fine, ["1", "2", "5", "10"]);
        assert_eq!(log_ticks(-6.0, -5.0)[0].1, "1e-6");
    }
}
