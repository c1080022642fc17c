//! Writes example figures (per-horizon curve, training curves, a three-panel scatter plot, a heat
//! map) into a directory, to look at the plot code's output:
//! `cargo run -p eval --example plots -- OUT_DIR`. The chart primitives are `datasets::chart`, the
//! training curves `train::curves`, the per-horizon curve `eval::plot`.

use datasets::chart::{HeatMap, ScatterPanel, ScatterPlot, save_png};
use eval::plot::per_horizon_plot;
use train::curves::write_training_plots;
use train::metrics_log::MetricsRecord;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::path::PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "plots".into()));
    std::fs::create_dir_all(&out)?;
    let constant: Vec<Option<f64>> = (1..=10).map(|k| Some(8.0 + 4.5 * k as f64)).collect();
    let velocity: Vec<Option<f64>> = (1..=10).map(|k| Some(6.0 + 0.4 * (k * k) as f64)).collect();
    let model: Vec<Option<f64>> = (1..=10).map(|k| Some(5.0 + 2.1 * k as f64)).collect();
    let plot = per_horizon_plot(&[
        ("constant pose", &constant),
        ("constant velocity", &velocity),
        ("Exo2EgoPose", &model),
    ]);
    save_png(&plot.render(800, 500)?, &out.join("per_horizon.png"))?;
    let mut recs = Vec::new();
    for step in (0..=600).step_by(10) {
        let s = step as f64;
        recs.push(MetricsRecord::new(
            step,
            step / 200,
            "train",
            &[
                ("loss", 2.0 * (-s / 150.0).exp() + 0.3 + 0.05 * (s / 7.0).sin()),
                ("loss_pose", 1.5 * (-s / 150.0).exp() + 0.2),
            ],
        ));
        if step % 200 == 0 && step > 0 {
            recs.push(MetricsRecord::new(
                step,
                step / 200 - 1,
                "val",
                &[("mpjpe_mm", 60.0 - s / 20.0), ("mpjve_mm", 12.0 - s / 100.0)],
            ));
        }
    }
    for p in write_training_plots(&out, &recs, &["loss", "loss_pose"])? {
        println!("{}", p.display());
    }
    println!("{}", out.join("per_horizon.png").display());
    // Three panels of four groups drawing apart, as in a before/after t-SNE comparison.
    let groups: Vec<String> = ["pick up", "put down", "open", "close"].map(String::from).to_vec();
    let panel = |title: &str, gap: f64| {
        let (mut points, mut labels) = (Vec::new(), Vec::new());
        for g in 0..4 {
            let (cx, cy) = ((g % 2) as f64 * gap, (g / 2) as f64 * gap);
            for i in 0..60 {
                let (a, r) = (i as f64 * 2.39996, (i as f64 / 60.0).sqrt());
                points.push([cx + r * a.cos(), cy + r * a.sin()]);
                labels.push(g);
            }
        }
        ScatterPanel { title: title.into(), points, groups: labels }
    };
    let scatter = ScatterPlot {
        title: "t-SNE of the fused tokens".into(),
        groups,
        panels: vec![panel("before modulation", 0.8), panel("after GMM", 2.0), panel("after GMM+LMM", 3.5)],
        marker_radius: 3,
    };
    save_png(&scatter.render(360, 340)?, &out.join("scatter.png"))?;
    println!("{}", out.join("scatter.png").display());
    let (lf, lv) = ([0.05, 0.10, 0.15, 0.20, 0.25], [0.5, 1.0, 1.5, 2.0, 2.5]);
    let heat = HeatMap {
        title: "MPJPE (mm)".into(),
        x_title: "λ_F".into(),
        y_title: "λ_V".into(),
        x_labels: lf.iter().map(|f| format!("{f:.2}")).collect(),
        y_labels: lv.iter().map(|v| format!("{v:.1}")).collect(),
        values: lv
            .iter()
            .map(|v| {
                lf.iter()
                    .map(|f| {
                        (*v != 2.5 || *f != 0.05).then(|| 40.0 + 3000.0 * (f - 0.15f64).powi(2) + 2.0 * v)
                    })
                    .collect()
            })
            .collect(),
        decimals: 1,
    };
    save_png(&heat.render(720, 520)?, &out.join("heatmap.png"))?;
    println!("{}", out.join("heatmap.png").display());
    Ok(())
}
