//! Times an exact t-SNE of seeded Gaussian clusters and writes the map as a scatter plot:
//! `cargo run -p eval --release --example tsne -- OUT_DIR [POINTS=1000] [DIM=384] [ITERATIONS=1000]`.

use datasets::chart::{ScatterPanel, ScatterPlot, save_png};
use eval::tsne::{TsneConfig, tsne_flat};
use std::time::Instant;
use util::rng::SplitMix64;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out =
        std::path::PathBuf::from(args.first().ok_or("usage: tsne OUT_DIR [POINTS] [DIM] [ITERATIONS]")?);
    let n: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(1000);
    let dim: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(384);
    let iterations: usize = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(1000);
    std::fs::create_dir_all(&out)?;
    // Eight clusters of unit spread whose centres are drawn with the same spread.
    let groups = 8;
    let mut rng = SplitMix64::new(1);
    let centres: Vec<Vec<f64>> = (0..groups).map(|_| (0..dim).map(|_| rng.normal()).collect()).collect();
    let labels: Vec<usize> = (0..n).map(|i| i % groups).collect();
    let data: Vec<f32> = labels
        .iter()
        .flat_map(|&g| centres[g].iter().map(|m| (m + rng.normal()) as f32).collect::<Vec<_>>())
        .collect();
    let config = TsneConfig { iterations, ..TsneConfig::default() };
    let start = Instant::now();
    let result = tsne_flat(&data, dim, &config)?;
    let secs = start.elapsed().as_secs_f64();
    println!("t-SNE of {n} points in {dim}-D, {iterations} iterations: {secs:.2} s, KL {:.4}", result.kl);
    let plot = ScatterPlot {
        title: format!("t-SNE, {n} points in {dim}-D"),
        groups: (0..groups).map(|g| format!("cluster {g}")).collect(),
        panels: vec![ScatterPanel {
            title: format!("KL {:.3}", result.kl),
            points: result.embedding,
            groups: labels,
        }],
        marker_radius: 2,
    };
    let path = out.join("tsne.png");
    save_png(&plot.render(720, 640)?, &path)?;
    println!("{}", path.display());
    Ok(())
}
