//! `exo2egopose stream --run RUN --episode ID|DIR [--compare] [--json]`: feeds an episode to the
//! streaming forecaster (`models::streaming`) one frame at a time, as a live system would, and
//! prints each frame's latency (features precomputed: encoders excluded). `--compare` also runs
//! the full-window forward at every frame and prints the largest difference of the two.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use datasets::window::EvalSample;
use models::streaming::{StepKind, Stream};
use models::{Exo2EgoPoseConfig, Forecaster};
use train::data::for_each_batch;
use train::trainer::{Which, load_run_model, run_method};

/// Arguments of `stream`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run directory of an Exo2EgoPose run (from `train`).
    #[arg(long)]
    pub run: PathBuf,
    /// Episode directory, or an episode id of the run's benchmark.
    #[arg(long)]
    pub episode: PathBuf,
    /// Also run the full-window forward at every frame: its latency and the largest difference.
    #[arg(long)]
    pub compare: bool,
    /// Print one JSON object per frame, then a summary object.
    #[arg(long)]
    pub json: bool,
}

fn median(v: &mut [f64]) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    (!v.is_empty()).then(|| v[v.len() / 2])
}

/// Runs `stream`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let method = run_method(&args.run)?;
    anyhow::ensure!(
        method == <Exo2EgoPoseConfig as models::MethodConfig>::NAME,
        "{}: streaming is implemented for Exo2EgoPose runs; this run trains `{method}`",
        args.run.display()
    );
    let device = train::device::DeviceSpec::Cpu.device()?;
    let rm = load_run_model::<Exo2EgoPoseConfig>(&args.run, Which::Best, &device)
        .with_context(|| format!("loading run {}", args.run.display()))?;
    let data = super::forecast::episode_data(&rm.config, &args.episode)?;
    let spec = data.dims.spec;
    let n = data.episodes[0].episode.num_frames();
    let windows: Vec<_> = (0..n).map(|t| vec![EvalSample { episode: 0, t }.window(n, spec)]).collect();
    let mut stream = Stream::new(&rm.model, &device);
    let (mut grow, mut slide, mut full_ms) = (Vec::new(), Vec::new(), Vec::new());
    let mut worst = 0.0f32;
    for_each_batch(&data, &windows, 1, |t, hb| -> anyhow::Result<()> {
        let inputs = hb.to_batch(&device).inputs;
        let p = EvalSample { episode: 0, t }.position(spec);
        let frame = inputs.frame(0, p);
        let t0 = Instant::now();
        let (out, kind) = stream.push(&frame)?;
        let pose = host(out.pose)?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        match kind {
            StepKind::Grow => grow.push(ms),
            StepKind::Slide => slide.push(ms),
        }
        let mut line = format!(
            "frame {t:4}  window {:2}  {:5}  {ms:8.2} ms",
            stream.window_len(),
            format!("{kind:?}").to_lowercase()
        );
        let mut diff = None;
        if args.compare {
            let t1 = Instant::now();
            let full = rm.model.forward(&inputs, false)?;
            let fp = host(full.pose.narrow(1, p, 1))?;
            let fm = t1.elapsed().as_secs_f64() * 1e3;
            full_ms.push(fm);
            let d = fp.iter().zip(&pose).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            worst = worst.max(d);
            diff = Some(d);
            line.push_str(&format!("   full forward {fm:8.2} ms   max |Δ pose| {d:.2e} m"));
        }
        if args.json {
            let v = serde_json::json!({"frame": t, "window": stream.window_len(), "kind": format!("{kind:?}").to_lowercase(), "ms": ms, "full_ms": full_ms.last().filter(|_| args.compare), "max_abs_diff_m": diff});
            println!("{v}");
        } else {
            println!("{line}");
        }
        Ok(())
    })?;
    let (g, s, f) = (median(&mut grow), median(&mut slide), median(&mut full_ms));
    let fmt = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.2} ms"));
    if args.json {
        let v = serde_json::json!({"summary": true, "frames": n, "grow_median_ms": g, "slide_median_ms": s, "full_median_ms": f, "max_abs_diff_m": args.compare.then_some(worst)});
        println!("{v}");
    } else {
        println!();
        println!(
            "{n} frames: median per new frame {} while the window grows ({} frames), {} once it slides ({} frames){}",
            fmt(g),
            grow.len(),
            fmt(s),
            slide.len(),
            if args.compare {
                format!("; full-window forward {}; largest difference {worst:.2e} m", fmt(f))
            } else {
                String::new()
            }
        );
    }
    Ok(())
}

/// A tensor's values on the host.
fn host<const D: usize>(t: burn::tensor::Tensor<D>) -> anyhow::Result<Vec<f32>> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("reading the forecast: {e:?}"))
}
