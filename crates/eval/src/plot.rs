//! The evaluation figures: the per-horizon error curve (root-aligned MPJPE against the forecast
//! step k, one line per method) that `eval` writes to `RUN/plots/per_horizon_<split>.png` and the
//! demo to `per_horizon.png`, drawn with the chart primitives of `datasets::chart`. (The t-SNE
//! maps of Fig. 5 are [`crate::tsne`] drawn as a `datasets::chart::ScatterPlot`; the heat maps of
//! Fig. 6 a `datasets::chart::HeatMap`.)

use datasets::chart::{LinePlot, Series};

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

#[cfg(test)]
mod tests {
    use super::*;
    use datasets::chart::{PALETTE, PlotError, Rgb, save_png};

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
    fn empty_plot_is_an_error() {
        let e = per_horizon_plot(&[("x", &[None, None])]).render(100, 100);
        assert!(matches!(e, Err(PlotError::Empty(_))));
    }
}
