//! Writes example figures (per-horizon curve, training curves) into a directory, to look at the
//! plot code's output: `cargo run -p train --example plots -- OUT_DIR`.

use train::metrics_log::MetricsRecord;
use train::plot::{per_horizon_plot, save_png, write_training_plots};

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
    Ok(())
}
