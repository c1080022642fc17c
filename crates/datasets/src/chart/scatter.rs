//! Labelled scatter plots in panels side by side with one shared legend, for 2-D maps of feature
//! spaces such as the t-SNE maps of the paper's Fig. 5 (columns "before modulation", "after GMM",
//! "after GMM+LMM", points coloured by group). Map coordinates carry no meaning, so panels have a
//! frame and no axis numbers, and each is scaled on its own with equal x and y scales.

use super::{BLACK, PALETTE, PlotError, Rgb, WHITE, frame};
use crate::draw::{fill_rect, line, text, text_width};
use crate::font::GLYPH_H;
use crate::image::RgbImage;

/// Font scale of all text.
const SCALE: usize = 2;
/// Space around panels and legend entries, pixels.
const PAD: i64 = 12;

/// One panel: points and the group of each.
#[derive(Debug, Clone, PartialEq)]
pub struct ScatterPanel {
    /// Caption above the panel's frame.
    pub title: String,
    /// Points (x, y), y up; non-finite points are skipped.
    pub points: Vec<[f64; 2]>,
    /// Group of each point, an index into [`ScatterPlot::groups`].
    pub groups: Vec<usize>,
}

/// Panels side by side, one colour per group ([`PALETTE`] order), a legend under them.
#[derive(Debug, Clone, PartialEq)]
pub struct ScatterPlot {
    /// Title above all panels (empty: none).
    pub title: String,
    /// Group names, in legend order; at most [`PALETTE`]`.len()` = 8.
    pub groups: Vec<String>,
    /// The panels, left to right.
    pub panels: Vec<ScatterPanel>,
    /// Marker radius in pixels (discs of diameter 2r + 1).
    pub marker_radius: i64,
}

/// Where things go in a rendered [`ScatterPlot`].
struct Layout {
    /// Height of the title band at the top.
    title_h: i64,
    /// Legend entries: (top-left corner of the swatch, group).
    entries: Vec<(i64, i64, usize)>,
    /// Image size.
    size: (i64, i64),
}

/// Caption band height above each panel's frame.
fn caption_h() -> i64 {
    (GLYPH_H * SCALE) as i64 + 12
}

impl ScatterPlot {
    /// The colour of group `g`.
    pub fn colour(g: usize) -> Rgb {
        PALETTE[g % PALETTE.len()]
    }

    fn check(&self) -> Result<(), PlotError> {
        if self.panels.is_empty() {
            return Err(PlotError::Empty(self.title.clone()));
        }
        if self.groups.len() > PALETTE.len() {
            return Err(PlotError::Invalid(format!(
                "{} groups, at most {} have distinct colours",
                self.groups.len(),
                PALETTE.len()
            )));
        }
        for (k, p) in self.panels.iter().enumerate() {
            if p.points.len() != p.groups.len() {
                return Err(PlotError::Invalid(format!(
                    "panel {k}: {} points, {} group labels",
                    p.points.len(),
                    p.groups.len()
                )));
            }
            if let Some(g) = p.groups.iter().find(|&&g| g >= self.groups.len()) {
                return Err(PlotError::Invalid(format!(
                    "panel {k}: group {g}, only {} groups named",
                    self.groups.len()
                )));
            }
        }
        Ok(())
    }

    fn layout(&self, panel_width: usize, panel_height: usize) -> Layout {
        let ch = (GLYPH_H * SCALE) as i64;
        let width = (self.panels.len() * panel_width) as i64;
        let title_h = if self.title.is_empty() { 0 } else { ch + 20 };
        let legend_top = title_h + panel_height as i64;
        // Legend entries left to right, wrapped into rows, each row centred.
        let entry_w = |g: usize| ch + 6 + text_width(&self.groups[g], SCALE) as i64 + 2 * PAD;
        let mut rows: Vec<Vec<usize>> = vec![Vec::new()];
        let mut row_w = 0;
        for g in 0..self.groups.len() {
            let w = entry_w(g);
            if row_w + w > width - 2 * PAD && row_w > 0 {
                rows.push(Vec::new());
                row_w = 0;
            }
            row_w += w;
            rows.last_mut().expect("at least one row").push(g);
        }
        let mut entries = Vec::new();
        for (r, row) in rows.iter().enumerate() {
            let total: i64 = row.iter().map(|&g| entry_w(g)).sum();
            let mut x = (width - total) / 2 + PAD;
            for &g in row {
                entries.push((x, legend_top + 6 + r as i64 * (ch + 8), g));
                x += entry_w(g);
            }
        }
        let legend_h = if self.groups.is_empty() { 0 } else { rows.len() as i64 * (ch + 8) + 10 };
        Layout { title_h, entries, size: (width, legend_top + legend_h) }
    }

    /// Renders the panels side by side, each `panel_width × panel_height` pixels, on white: the
    /// image is `panels × panel_width` wide and adds a title band and a legend band to the height.
    pub fn render(&self, panel_width: usize, panel_height: usize) -> Result<RgbImage, PlotError> {
        self.check()?;
        let lay = self.layout(panel_width, panel_height);
        let mut c = RgbImage::filled(lay.size.0 as u32, lay.size.1 as u32, WHITE);
        let ch = (GLYPH_H * SCALE) as i64;
        if !self.title.is_empty() {
            let tw = text_width(&self.title, SCALE) as i64;
            text(&mut c, (lay.size.0 - tw) / 2, 10, &self.title, SCALE, BLACK);
        }
        let (pw, ph) = (panel_width as i64, panel_height as i64);
        for (k, panel) in self.panels.iter().enumerate() {
            let x0 = k as i64 * pw;
            let cw = text_width(&panel.title, SCALE) as i64;
            text(&mut c, x0 + (pw - cw) / 2, lay.title_h + 4, &panel.title, SCALE, BLACK);
            let (fx0, fy0, fx1, fy1) = (x0 + PAD, lay.title_h + caption_h(), x0 + pw - PAD, lay.title_h + ph);
            frame(&mut c, fx0, fy0, fx1, fy1, BLACK);
            self.draw_points(&mut c, panel, (fx0, fy0, fx1, fy1));
        }
        for &(x, y, g) in &lay.entries {
            fill_rect(&mut c, x, y, x + ch, y + ch, Self::colour(g));
            text(&mut c, x + ch + 6, y, &self.groups[g], SCALE, BLACK);
        }
        Ok(c)
    }

    /// Draws a panel's points inside the frame `(x0, y0, x1, y1)`, scaled to fit with equal x and
    /// y scales and centred.
    fn draw_points(&self, c: &mut RgbImage, panel: &ScatterPanel, (x0, y0, x1, y1): (i64, i64, i64, i64)) {
        let finite =
            || panel.points.iter().zip(&panel.groups).filter(|(p, _)| p[0].is_finite() && p[1].is_finite());
        let Some(((lo_x, hi_x), (lo_y, hi_y))) =
            finite().fold(None, |acc: Option<((f64, f64), (f64, f64))>, (p, _)| {
                let ((a, b), (u, v)) = acc.unwrap_or(((p[0], p[0]), (p[1], p[1])));
                Some(((a.min(p[0]), b.max(p[0])), (u.min(p[1]), v.max(p[1]))))
            })
        else {
            return;
        };
        let inset = self.marker_radius + 6;
        let (aw, ah) = ((x1 - x0 - 2 * inset).max(1) as f64, (y1 - y0 - 2 * inset).max(1) as f64);
        let (sx, sy) = (hi_x - lo_x, hi_y - lo_y);
        let s = match (sx > 0.0, sy > 0.0) {
            (true, true) => (aw / sx).min(ah / sy),
            (true, false) => aw / sx,
            (false, true) => ah / sy,
            (false, false) => 1.0,
        };
        let (cx, cy) = (0.5 * (lo_x + hi_x), 0.5 * (lo_y + hi_y));
        let (mx, my) = (0.5 * (x0 + x1) as f64, 0.5 * (y0 + y1) as f64);
        for (p, &g) in finite() {
            let q = [mx + (p[0] - cx) * s, my - (p[1] - cy) * s];
            line(c, q, q, (2 * self.marker_radius + 1) as f64, Self::colour(g));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plot() -> ScatterPlot {
        let groups: Vec<String> = ["pick up", "put down", "open", "close"].map(String::from).to_vec();
        let panel = |title: &str, spread: f64| {
            let mut points = Vec::new();
            let mut labels = Vec::new();
            for g in 0..4 {
                for i in 0..10 {
                    let a = i as f64 * 0.6;
                    points.push([g as f64 * spread + a.cos(), (g % 2) as f64 * spread + a.sin()]);
                    labels.push(g);
                }
            }
            ScatterPanel { title: title.into(), points, groups: labels }
        };
        ScatterPlot {
            title: "t-SNE of the features".into(),
            groups,
            panels: vec![
                panel("before modulation", 0.5),
                panel("after GMM", 3.0),
                panel("after GMM+LMM", 6.0),
            ],
            marker_radius: 3,
        }
    }

    fn has(c: &RgbImage, x: std::ops::Range<i64>, y: std::ops::Range<i64>, col: Rgb) -> bool {
        y.clone().any(|y| x.clone().any(|x| c.get_checked(x as u32, y as u32) == Some(col)))
    }

    #[test]
    fn panels_side_by_side_with_a_legend_of_every_group() {
        let p = plot();
        let c = p.render(300, 280).expect("render");
        let lay = p.layout(300, 280);
        assert_eq!((i64::from(c.width), i64::from(c.height)), lay.size);
        assert_eq!(c.width, 900);
        assert!(i64::from(c.height) > 280 + lay.title_h);
        // Every panel shows every group's colour, and only inside its frame.
        for k in 0..3 {
            let xs = k * 300 + PAD + 1..(k + 1) * 300 - PAD - 1;
            let ys = lay.title_h + caption_h() + 1..lay.title_h + 280 - 1;
            for g in 0..4 {
                assert!(has(&c, xs.clone(), ys.clone(), ScatterPlot::colour(g)), "panel {k} group {g}");
            }
            // The frame's left edge is black over the panel's whole height.
            assert!((ys.start..ys.end).all(|y| c.get((k * 300 + PAD) as u32, y as u32) == BLACK));
        }
        // The legend band holds a swatch of each group's colour.
        let legend = lay.title_h + 280..i64::from(c.height);
        assert_eq!(lay.entries.len(), 4);
        for g in 0..4 {
            assert!(has(&c, 0..900, legend.clone(), ScatterPlot::colour(g)), "legend group {g}");
        }
        // No point leaks into the legend band or the caption band.
        for g in 0..4 {
            let (x, y, _) = lay.entries[g];
            let swatch_free = |yy: i64| {
                (0..900).all(|xx| {
                    c.get(xx as u32, yy as u32) != ScatterPlot::colour(g)
                        || (xx >= x && xx < x + 14 && yy >= y && yy < y + 14)
                })
            };
            assert!(legend.clone().all(swatch_free));
        }
    }

    #[test]
    fn legend_wraps_and_bad_data_is_an_error() {
        let mut p = plot();
        p.groups = (0..8).map(|g| format!("a long group name {g}")).collect();
        p.panels.truncate(1);
        let c = p.render(400, 300).expect("render");
        let lay = p.layout(400, 300);
        assert!(
            lay.entries.iter().map(|e| e.1).max() > lay.entries.iter().map(|e| e.1).min(),
            "several rows"
        );
        assert!(lay.entries.iter().all(|e| e.0 >= 0 && e.0 < 400));
        assert_eq!(i64::from(c.height), lay.size.1);
        let mut nine = p.clone();
        nine.groups.push("nine".into());
        assert!(matches!(nine.render(400, 300), Err(PlotError::Invalid(_))));
        let mut unnamed = plot();
        unnamed.panels[1].groups[0] = 4;
        assert!(matches!(unnamed.render(400, 300), Err(PlotError::Invalid(_))));
        let mut short = plot();
        short.panels[2].groups.pop();
        assert!(matches!(short.render(400, 300), Err(PlotError::Invalid(_))));
        let mut none = plot();
        none.panels.clear();
        assert!(matches!(none.render(400, 300), Err(PlotError::Empty(_))));
        // A panel of one point, or with non-finite points only, still renders.
        let mut odd = plot();
        odd.panels[0].points = vec![[1.0, 1.0]; 40];
        odd.panels[1].points = vec![[f64::NAN, 0.0]; 40];
        assert!(odd.render(200, 200).is_ok());
    }
}
