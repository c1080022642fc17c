//! Heat maps of a value over a grid of two hyper-parameters, for sensitivity studies such as the
//! paper's Fig. 6 (MPJPE over λ_F × λ_V): one cell per pair, coloured by a sequential colour map
//! (low = dark), the value printed in the cell, a colour bar with the minimum and maximum, and
//! missing cells grey with a dash.

use super::{BLACK, PlotError, Rgb, WHITE, frame, luminance};
use crate::draw::{fill_rect, text, text_vertical, text_width};
use crate::font::GLYPH_H;
use crate::image::RgbImage;

/// Fill of a missing cell.
const MISSING: Rgb = [200, 200, 200];
/// Font scale of titles.
const SCALE: usize = 2;
/// Width of the colour bar, pixels.
const BAR_W: i64 = 18;

/// Viridis (van der Walt & Smith, matplotlib 2015) sampled at 0, ¼, ½, ¾, 1; linear in between.
const VIRIDIS: [Rgb; 5] = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];

/// A viridis-like sequential colour map: `t` in [0, 1] (clamped; NaN as 0) from dark purple (0)
/// through blue and green to yellow (1), luminance rising throughout.
pub fn viridis(t: f64) -> Rgb {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let x = t * (VIRIDIS.len() - 1) as f64;
    let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    [0, 1, 2].map(|k| (f64::from(a[k]) + f * (f64::from(b[k]) - f64::from(a[k]))).round() as u8)
}

/// A grid of values, `values[row][col]` for `y_labels[row]` (drawn top to bottom in that order)
/// and `x_labels[col]` (left to right); `None` or non-finite is a missing cell.
#[derive(Debug, Clone, PartialEq)]
pub struct HeatMap {
    /// Title above the grid.
    pub title: String,
    /// X axis title, under the column labels.
    pub x_title: String,
    /// Y axis title, left of the row labels, reading upwards.
    pub y_title: String,
    /// One label per column.
    pub x_labels: Vec<String>,
    /// One label per row.
    pub y_labels: Vec<String>,
    /// `[rows][cols]`.
    pub values: Vec<Vec<Option<f64>>>,
    /// Decimals of the printed values and colour-bar labels.
    pub decimals: usize,
}

/// Where things go in a rendered [`HeatMap`].
struct Layout {
    /// Top-left corner of the grid.
    grid: (i64, i64),
    /// Cell size.
    cell: (i64, i64),
    /// Top-left corner of the colour bar (its height is the grid's).
    bar: (i64, i64),
    /// Font scale of the column labels (2, or 1 where 2 does not fit a cell).
    x_label_scale: usize,
    /// Font scale of the cell values (likewise).
    value_scale: usize,
}

impl HeatMap {
    /// The value of a cell, `None` where missing or non-finite.
    fn value(&self, r: usize, c: usize) -> Option<f64> {
        self.values[r][c].filter(|v| v.is_finite())
    }

    /// (min, max) over the present cells.
    fn range(&self) -> Option<(f64, f64)> {
        let vals = self.values.iter().flatten().filter_map(|v| v.filter(|v| v.is_finite()));
        vals.fold(None, |acc, v| Some(acc.map_or((v, v), |(lo, hi): (f64, f64)| (lo.min(v), hi.max(v)))))
    }

    /// The colour of `v` on this map's range: `viridis((v − min) / (max − min))`, the middle for a
    /// single value.
    pub fn colour(&self, v: f64) -> Option<Rgb> {
        let (lo, hi) = self.range()?;
        Some(viridis(if hi > lo { (v - lo) / (hi - lo) } else { 0.5 }))
    }

    fn label(&self, v: f64) -> String {
        let d = self.decimals;
        format!("{v:.d$}")
    }

    fn check(&self) -> Result<(), PlotError> {
        if self.values.len() != self.y_labels.len() {
            return Err(PlotError::Invalid(format!(
                "{} rows of values, {} y labels",
                self.values.len(),
                self.y_labels.len()
            )));
        }
        if let Some((r, row)) =
            self.values.iter().enumerate().find(|(_, row)| row.len() != self.x_labels.len())
        {
            return Err(PlotError::Invalid(format!(
                "row {r} has {} values, {} x labels",
                row.len(),
                self.x_labels.len()
            )));
        }
        if self.range().is_none() {
            return Err(PlotError::Empty(self.title.clone()));
        }
        Ok(())
    }

    fn layout(&self, width: usize, height: usize) -> Layout {
        let ch = (GLYPH_H * SCALE) as i64;
        let widest = |labels: &mut dyn Iterator<Item = String>, s: usize| {
            labels.map(|l| text_width(&l, s) as i64).max().unwrap_or(0)
        };
        let y_label_w = widest(&mut self.y_labels.iter().cloned(), SCALE);
        let left = 8 + ch + 12 + y_label_w + 8;
        let (lo, hi) = self.range().unwrap_or((0.0, 0.0));
        let bar_label_w = widest(&mut [lo, hi].into_iter().map(|v| self.label(v)), SCALE);
        let right = 20 + BAR_W + 6 + bar_label_w + 10;
        let top = 14 + ch + 14;
        let bottom = 8 + ch + 12 + ch + 12;
        let (cols, rows) = (self.x_labels.len().max(1) as i64, self.y_labels.len().max(1) as i64);
        let cell =
            (((width as i64 - left - right) / cols).max(4), ((height as i64 - top - bottom) / rows).max(4));
        let fits = |w: i64| w + 4 <= cell.0;
        let x_label_scale = if fits(widest(&mut self.x_labels.iter().cloned(), SCALE)) { SCALE } else { 1 };
        let value_w = widest(&mut self.values.iter().flatten().flatten().map(|v| self.label(*v)), SCALE);
        let value_scale = if fits(value_w) && cell.1 >= ch + 4 { SCALE } else { 1 };
        Layout { grid: (left, top), cell, bar: (left + cols * cell.0 + 20, top), x_label_scale, value_scale }
    }

    /// Renders the heat map on a white `width × height` image; the grid fills what the title, the
    /// labels and the colour bar leave.
    pub fn render(&self, width: usize, height: usize) -> Result<RgbImage, PlotError> {
        self.check()?;
        let (lo, hi) = self.range().expect("checked: some value");
        let lay = self.layout(width, height);
        let mut img = RgbImage::filled(width as u32, height as u32, WHITE);
        let ch = (GLYPH_H * SCALE) as i64;
        let ((gx, gy), (cw, chh)) = (lay.grid, lay.cell);
        let (cols, rows) = (self.x_labels.len() as i64, self.y_labels.len() as i64);
        let (gw, gh) = (cols * cw, rows * chh);
        // Title, centred over the grid.
        let tw = text_width(&self.title, SCALE) as i64;
        text(&mut img, gx + (gw - tw) / 2, 14, &self.title, SCALE, BLACK);
        // Cells, a one-pixel white gap between them.
        for r in 0..self.y_labels.len() {
            for c in 0..self.x_labels.len() {
                let (x0, y0) = (gx + c as i64 * cw, gy + r as i64 * chh);
                let (fill, label) = match self.value(r, c) {
                    Some(v) => (self.colour(v).expect("checked: some value"), self.label(v)),
                    None => (MISSING, "-".to_string()),
                };
                fill_rect(&mut img, x0 + 1, y0 + 1, x0 + cw, y0 + chh, fill);
                let ink = if luminance(fill) < 0.5 { WHITE } else { BLACK };
                let s = lay.value_scale;
                let (lw, lh) = (text_width(&label, s) as i64, (GLYPH_H * s) as i64);
                text(&mut img, x0 + (cw - lw) / 2 + 1, y0 + (chh - lh) / 2 + 1, &label, s, ink);
            }
        }
        frame(&mut img, gx, gy, gx + gw + 1, gy + gh + 1, BLACK);
        // Row labels right-aligned left of the grid, column labels centred under it.
        for (r, l) in self.y_labels.iter().enumerate() {
            let lw = text_width(l, SCALE) as i64;
            text(&mut img, gx - 8 - lw, gy + r as i64 * chh + (chh - ch) / 2, l, SCALE, BLACK);
        }
        let s = lay.x_label_scale;
        for (c, l) in self.x_labels.iter().enumerate() {
            let lw = text_width(l, s) as i64;
            text(&mut img, gx + c as i64 * cw + (cw - lw) / 2, gy + gh + 8, l, s, BLACK);
        }
        // Axis titles.
        let xw = text_width(&self.x_title, SCALE) as i64;
        text(&mut img, gx + (gw - xw) / 2, gy + gh + 8 + ch + 12, &self.x_title, SCALE, BLACK);
        let yw = text_width(&self.y_title, SCALE) as i64;
        text_vertical(&mut img, 8, gy + (gh + yw) / 2, &self.y_title, SCALE, BLACK);
        // Colour bar: max at the top, min at the bottom.
        let (bx, by) = lay.bar;
        for y in 0..gh {
            let t = if gh > 1 { 1.0 - y as f64 / (gh - 1) as f64 } else { 0.5 };
            fill_rect(&mut img, bx, by + y, bx + BAR_W, by + y + 1, viridis(t));
        }
        frame(&mut img, bx - 1, by - 1, bx + BAR_W + 1, by + gh + 1, BLACK);
        text(&mut img, bx + BAR_W + 6, by, &self.label(hi), SCALE, BLACK);
        text(&mut img, bx + BAR_W + 6, by + gh - ch, &self.label(lo), SCALE, BLACK);
        Ok(img)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// MPJPE-like values over λ_F × λ_V, one cell missing.
    fn grid() -> HeatMap {
        let lf = [0.05, 0.10, 0.15, 0.20, 0.25];
        let lv = [0.5, 1.0, 1.5, 2.0, 2.5];
        let values = lv
            .iter()
            .enumerate()
            .map(|(r, v)| {
                lf.iter()
                    .enumerate()
                    .map(|(c, f)| {
                        (r != 4 || c != 0).then(|| 40.0 + 30.0 * (f - 0.15_f64).powi(2) * 100.0 + 3.0 * v)
                    })
                    .collect()
            })
            .collect();
        HeatMap {
            title: "MPJPE (mm)".into(),
            x_title: "λ_F".into(),
            y_title: "λ_V".into(),
            x_labels: lf.iter().map(|f| format!("λ_F = {f:.2}")).collect(),
            y_labels: lv.iter().map(|v| format!("{v:.1}")).collect(),
            values,
            decimals: 1,
        }
    }

    /// A pixel of cell (r, c) near its top-left corner, clear of the printed value.
    fn cell_pixel(img: &RgbImage, lay: &Layout, r: usize, c: usize) -> Rgb {
        let x = lay.grid.0 + c as i64 * lay.cell.0 + 3;
        let y = lay.grid.1 + r as i64 * lay.cell.1 + 3;
        img.get(x as u32, y as u32)
    }

    #[test]
    fn colour_map_is_dark_to_light() {
        assert_eq!(viridis(0.0), VIRIDIS[0]);
        assert_eq!(viridis(1.0), VIRIDIS[4]);
        assert_eq!(viridis(0.5), VIRIDIS[2]);
        assert_eq!(viridis(-3.0), viridis(0.0));
        assert_eq!(viridis(f64::NAN), viridis(0.0));
        let lum: Vec<f64> = (0..=20).map(|i| luminance(viridis(i as f64 / 20.0))).collect();
        assert!(lum.windows(2).all(|w| w[1] > w[0]), "{lum:?}");
    }

    #[test]
    fn cells_take_the_colour_of_their_value() {
        let h = grid();
        let img = h.render(900, 560).expect("render");
        assert_eq!((img.width, img.height), (900, 560));
        let lay = h.layout(900, 560);
        let (lo, hi) = h.range().expect("range");
        let (mut min_at, mut max_at) = ((0, 0), (0, 0));
        for r in 0..5 {
            for c in 0..5 {
                match h.values[r][c] {
                    Some(v) => {
                        let want = viridis((v - lo) / (hi - lo));
                        assert_eq!(cell_pixel(&img, &lay, r, c), want, "cell ({r}, {c}) = {v}");
                        if v == lo {
                            min_at = (r, c);
                        }
                        if v == hi {
                            max_at = (r, c);
                        }
                    }
                    None => assert_eq!(cell_pixel(&img, &lay, r, c), MISSING),
                }
            }
        }
        let (dark, light) =
            (cell_pixel(&img, &lay, min_at.0, min_at.1), cell_pixel(&img, &lay, max_at.0, max_at.1));
        assert!(luminance(dark) < luminance(light));
        assert_eq!(dark, VIRIDIS[0]);
        assert_eq!(light, VIRIDIS[4]);
        // The value is printed: the min cell (dark) holds white ink, the max cell (light) black.
        let ink = |(r, c): (usize, usize), col: Rgb| {
            let (x0, y0) = (lay.grid.0 + c as i64 * lay.cell.0, lay.grid.1 + r as i64 * lay.cell.1);
            (y0 + 2..y0 + lay.cell.1 - 1)
                .any(|y| (x0 + 2..x0 + lay.cell.0 - 1).any(|x| img.get(x as u32, y as u32) == col))
        };
        assert!(ink(min_at, WHITE) && ink(max_at, BLACK));
        // The missing cell is grey with a dash in it.
        assert!(ink((4, 0), BLACK));
        // The colour bar runs from the max colour at the top to the min colour at the bottom.
        let (bx, by) = lay.bar;
        let gh = 5 * lay.cell.1;
        assert_eq!(img.get((bx + 5) as u32, by as u32), VIRIDIS[4]);
        assert_eq!(img.get((bx + 5) as u32, (by + gh - 1) as u32), VIRIDIS[0]);
        assert!(bx + BAR_W < 900);
    }

    #[test]
    fn single_value_and_errors() {
        let mut h = grid();
        h.values = vec![vec![None; 5]; 5];
        assert!(matches!(h.render(600, 400), Err(PlotError::Empty(_))));
        h.values[2][3] = Some(7.0);
        h.values[0][0] = Some(f64::NAN);
        let img = h.render(600, 400).expect("render");
        let lay = h.layout(600, 400);
        assert_eq!(cell_pixel(&img, &lay, 2, 3), viridis(0.5));
        assert_eq!(cell_pixel(&img, &lay, 0, 0), MISSING);
        h.values.pop();
        assert!(matches!(h.render(600, 400), Err(PlotError::Invalid(_))));
        let mut h = grid();
        h.values[1].push(Some(1.0));
        assert!(matches!(h.render(600, 400), Err(PlotError::Invalid(_))));
    }
}
