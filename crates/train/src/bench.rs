//! Speed and memory of the model on this machine (`exo2egopose bench`; docs/performance.md).
//!
//! Every figure is the median of repeated runs after warm-up, on inputs of the preset's shapes
//! (`models::Batch::random`), with random weights (speed does not depend on their values):
//! - **training step**, split into forward (with the auxiliary heads) + loss, backward, and
//!   global-norm clipping + AdamW, as the trainer does it; samples/s of the whole step;
//! - **forward latency** at batch 1 without the auxiliary heads (inference);
//! - **streaming latency** per new frame (`models::streaming`), while the window grows and once
//!   it slides;
//! - **encoder throughput** of the preset's frozen MAE and DINOv2 image towers (frames/s);
//! - **peak memory** (resident set) of each phase, from the kernel's high-water mark, which is
//!   reset before each phase (`/proc/self/clear_refs`; Linux only, `None` elsewhere).
//!
//! burn's CPU backend computes eagerly, so a phase's time ends when its result exists; a scalar
//! read back closes the forward and the loss to be sure.

use std::time::Instant;

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Distribution, Tensor};
use models::streaming::{StepKind, Stream};
use models::{Batch, Exo2EgoPose, Exo2EgoPoseConfig, Forecaster, Inputs};
use serde::Serialize;

/// What to measure.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Model preset: `tiny` or `paper`.
    pub preset: String,
    /// Training batch size.
    pub batch: usize,
    /// Timed repetitions of each measurement (after one warm-up run).
    pub repeats: usize,
    /// Frames pushed through the stream (at least 2·L so that both paths are timed).
    pub stream_frames: usize,
    /// Frames through each encoder (batch 1).
    pub encoder_frames: usize,
    /// Skip the encoders (they dominate the `paper` run time).
    pub skip_encoders: bool,
    /// The `--device` string of the device measured (the report's `device`).
    pub device: String,
}

/// Median and spread of repeated timings, milliseconds.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Timing {
    /// Median.
    pub median_ms: f64,
    /// Fastest run.
    pub min_ms: f64,
    /// Slowest run.
    pub max_ms: f64,
    /// Runs.
    pub runs: usize,
}

impl Timing {
    /// Summary of `ms` (at least one value).
    pub fn of(ms: &[f64]) -> Timing {
        let mut v = ms.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n == 0 {
            f64::NAN
        } else if n % 2 == 1 {
            v[n / 2]
        } else {
            (v[n / 2 - 1] + v[n / 2]) / 2.0
        };
        Timing {
            median_ms: median,
            min_ms: v.first().copied().unwrap_or(f64::NAN),
            max_ms: v.last().copied().unwrap_or(f64::NAN),
            runs: n,
        }
    }
}

/// One matrix product of the model's shapes.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MatmulTiming {
    /// What it is in the model.
    pub what: String,
    /// `[m, k] · [k, n]`.
    pub mkn: [usize; 3],
    /// Median time.
    pub median_ms: f64,
    /// 2·m·k·n / median time.
    pub gflops: f64,
}

/// Everything `bench` measured.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Model preset.
    pub preset: String,
    /// Parameters of the model.
    pub params: usize,
    /// Training batch size.
    pub batch: usize,
    /// Worker threads of the CPU backend (`RAYON_NUM_THREADS`, else the core count).
    pub threads: usize,
    /// The machine (`/proc/cpuinfo` model name and core count).
    pub machine: String,
    /// The device measured (`cpu`, `cuda:0`, `wgpu`, `libtorch-cuda:0`, …). On an asynchronous
    /// backend every timed phase ends with `Device::sync`.
    pub device: String,
    /// Forward (aux heads) + loss of a training step.
    pub train_forward_ms: Timing,
    /// Backward.
    pub train_backward_ms: Timing,
    /// Clipping + AdamW.
    pub train_optimizer_ms: Timing,
    /// The whole step.
    pub train_step_ms: Timing,
    /// Training samples per second (batch / median step).
    pub train_samples_per_s: f64,
    /// Peak resident memory during the training steps, bytes.
    pub train_peak_bytes: Option<u64>,
    /// Inference forward at batch 1 (no aux heads).
    pub forward_b1_ms: Timing,
    /// Streaming, per new frame while the window grows.
    pub stream_grow_ms: Timing,
    /// Streaming, per new frame once the window slides.
    pub stream_slide_ms: Timing,
    /// Peak resident memory during the inference phases, bytes.
    pub inference_peak_bytes: Option<u64>,
    /// MAE frames/s at batch 1 and the encoder's image size (`None` when skipped).
    pub mae_frames_per_s: Option<f64>,
    /// DINOv2 frames/s at batch 1.
    pub dino_frames_per_s: Option<f64>,
    /// CLIP text tower, instructions/s at batch 1 ([`BENCH_TEXT_TOKENS`] tokens).
    pub clip_text_per_s: Option<f64>,
    /// Encoder input sizes (px): MAE, DINOv2.
    pub encoder_image_px: [usize; 2],
    /// Inference forward at the training batch, split: tokenisation (perceivers, pose encoder,
    /// projections), the backbone, and the rest (DERM projections, GLMM, pose head, anchor).
    pub forward_phases_ms: [Timing; 3],
    /// The backbone's matrix products at the training batch (`scripts/pytorch_model.py matmul`
    /// times the same shapes).
    pub matmul: Vec<MatmulTiming>,
}

/// The backbone's three matrix products per layer over the observation tokens of a training
/// batch: rows = batch · L · (2N + 4); `c_attn` (C → 3C), `c_fc` (C → MLP), `c_proj` (MLP → C);
/// then the backward's weight gradient of `c_fc`, `xᵀ · dy` (`[C × rows] · [rows × MLP]`, the
/// left operand a transposed view), as the backward runs it.
pub fn matmul_shapes(cfg: &Exo2EgoPoseConfig, batch: usize) -> Vec<(String, [usize; 3])> {
    let rows = batch * cfg.seq_len * (2 * cfg.num_latents + 4);
    let (c, f) = (cfg.hidden, cfg.mlp_hidden);
    vec![
        ("backbone c_attn".to_string(), [rows, c, 3 * c]),
        ("backbone mlp c_fc".to_string(), [rows, c, f]),
        ("backbone mlp c_proj".to_string(), [rows, f, c]),
        ("c_fc weight gradient (transposed lhs)".to_string(), [c, rows, f]),
    ]
}

fn time_matmul(what: String, [m, k, n]: [usize; 3], reps: usize, base: &Device) -> MatmulTiming {
    // A transposed left operand is made as the backward makes it: a view of a `[k, m]` tensor.
    let transposed = what.contains("transposed");
    let a = if transposed {
        Tensor::<2>::random([k, m], Distribution::Normal(0.0, 1.0), base)
    } else {
        Tensor::<2>::random([m, k], Distribution::Normal(0.0, 1.0), base)
    };
    let b = Tensor::<2>::random([k, n], Distribution::Normal(0.0, 1.0), base);
    let mut v = Vec::new();
    for r in 0..=reps.max(3) * 4 {
        let t0 = Instant::now();
        let lhs = if transposed { a.clone().transpose() } else { a.clone() };
        let _ = lhs.matmul(b.clone()).into_data();
        if r > 0 {
            v.push(ms(t0));
        }
    }
    let median_ms = Timing::of(&v).median_ms;
    MatmulTiming { what, mkn: [m, k, n], median_ms, gflops: 2.0 * (m * k * n) as f64 / (median_ms * 1e6) }
}

/// Errors of `bench`.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// Unknown preset.
    #[error("unknown preset `{0}` (known: paper, tiny and their `<size>-<row>` variants, docs/model.md)")]
    Preset(String),
    /// The model.
    #[error(transparent)]
    Model(#[from] models::ModelError),
    /// The encoders.
    #[error(transparent)]
    Encoder(#[from] encoders::EncoderError),
    /// The device failed to finish its queued work.
    #[error("device execution failed: {0}")]
    Execution(String),
}

/// Waits for the work queued on `d` (a GPU backend runs asynchronously; flex returns at once).
fn sync(d: &Device) -> Result<(), BenchError> {
    d.sync().map_err(|e| BenchError::Execution(format!("{e:?}")))
}

/// Resets the kernel's peak-RSS mark of this process (Linux); false where unsupported.
fn reset_peak() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// The peak resident set since the last [`reset_peak`], bytes (Linux `VmHWM`).
fn peak_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{cpu}, {cores} cores")
}

fn threads() -> usize {
    std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// The model config of a preset.
pub fn preset_config(preset: &str) -> Result<Exo2EgoPoseConfig, BenchError> {
    Exo2EgoPoseConfig::preset(preset).map_err(|_| BenchError::Preset(preset.to_string()))
}

/// The size of a model preset (`paper` or `tiny`; `paper-relative` is `paper`), which picks the
/// encoders' sizes and the default batch.
pub fn preset_size(preset: &str) -> &str {
    preset.split_once('-').map_or(preset, |(size, _)| size)
}

/// Frames per second of an image encoder's `forward` at batch 1 on a random `px`-pixel image:
/// `n` timed runs after one warm-up.
fn frames_per_s(n: usize, px: usize, base: &Device, forward: impl Fn(Tensor<4>) -> Tensor<3>) -> f64 {
    let img = Tensor::<4>::random([1, 3, px, px], Distribution::Normal(0.0, 1.0), base);
    let _ = forward(img.clone()).into_data();
    let t0 = Instant::now();
    for _ in 0..n {
        let _ = forward(img.clone()).into_data();
    }
    n as f64 / t0.elapsed().as_secs_f64()
}

/// Runs every measurement of `opts` on the CPU device `base` (its autodiff form trains).
pub fn run_bench(opts: &BenchOptions, base: &Device) -> Result<BenchReport, BenchError> {
    let cfg = preset_config(&opts.preset)?;
    let reps = opts.repeats.max(1);
    base.seed(0);

    let train = time_training(&cfg, opts.batch.max(1), reps, base)?;
    let step_t = Timing::of(&train.step);
    let inference = time_inference(&cfg, opts, reps, base)?;
    let encoders = time_encoders(opts, base)?;

    let batch = opts.batch.max(1);
    let matmul = matmul_shapes(&cfg, batch).into_iter().map(|(w, s)| time_matmul(w, s, reps, base)).collect();

    Ok(BenchReport {
        forward_phases_ms: inference.phases,
        matmul,
        preset: opts.preset.clone(),
        params: train.params,
        batch: opts.batch.max(1),
        threads: threads(),
        machine: machine(),
        device: opts.device.clone(),
        train_forward_ms: Timing::of(&train.forward),
        train_backward_ms: Timing::of(&train.backward),
        train_optimizer_ms: Timing::of(&train.optimizer),
        train_samples_per_s: opts.batch.max(1) as f64 / (step_t.median_ms / 1e3),
        train_step_ms: step_t,
        train_peak_bytes: train.peak,
        forward_b1_ms: Timing::of(&inference.forward_b1),
        stream_grow_ms: Timing::of(&inference.grow),
        stream_slide_ms: Timing::of(&inference.slide),
        inference_peak_bytes: inference.peak,
        mae_frames_per_s: encoders.mae,
        clip_text_per_s: encoders.text,
        dino_frames_per_s: encoders.dino,
        encoder_image_px: encoders.px,
    })
}

/// The timed training steps, milliseconds per run.
struct TrainTimes {
    /// Parameters of the model.
    params: usize,
    /// Forward (aux heads) + loss.
    forward: Vec<f64>,
    backward: Vec<f64>,
    /// Clipping + AdamW.
    optimizer: Vec<f64>,
    /// The three together.
    step: Vec<f64>,
    /// Peak resident memory of the steps, bytes.
    peak: Option<u64>,
}

/// Times `reps` training steps (after one warm-up step) of a fresh model of `cfg` on the autodiff
/// form of `base`, on one random batch of `batch` samples, as the trainer steps.
fn time_training(
    cfg: &Exo2EgoPoseConfig,
    batch: usize,
    reps: usize,
    base: &Device,
) -> Result<TrainTimes, BenchError> {
    let ad = base.clone().autodiff();
    let mut model = cfg.init(&ad)?;
    let params = model.num_params();
    // The trainer's optimiser (`trainer::optimizer`) with the paper recipe's coefficients.
    let recipe = crate::config::ExperimentConfig::paper(cfg.clone()).optim;
    let mut opt = burn::optim::ModuleOptimizer::from(crate::adamw::AdamW::from_config(&recipe));
    let batch = Batch::random(cfg, batch, &ad);
    let (mut fwd, mut bwd, mut optim, mut step) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    reset_peak();
    for r in 0..=reps {
        let t0 = Instant::now();
        let out = model.forward_train(&batch)?;
        let rep = model.loss(&batch, &out)?;
        let _ = rep.total.clone().into_scalar::<f32>();
        let f = ms(t0);
        let t1 = Instant::now();
        let mut grads = GradientsParams::from_grads(rep.total.backward(), &model);
        sync(&ad)?;
        let b = ms(t1);
        let t2 = Instant::now();
        crate::clip::clip_global_norm(&model, &mut grads, 1.0);
        model = opt.step(1e-4, model, grads);
        sync(&ad)?;
        let o = ms(t2);
        if r > 0 {
            fwd.push(f);
            bwd.push(b);
            optim.push(o);
            step.push(f + b + o);
        }
    }
    let peak = peak_bytes();
    drop(model);
    Ok(TrainTimes { params, forward: fwd, backward: bwd, optimizer: optim, step, peak })
}

/// The timed inference runs, milliseconds per run.
struct InferenceTimes {
    /// Forward at batch 1.
    forward_b1: Vec<f64>,
    /// Forward at the training batch: tokens, backbone, heads.
    phases: [Timing; 3],
    /// Streaming, per new frame while the window grows.
    grow: Vec<f64>,
    /// Streaming, per new frame once the window slides.
    slide: Vec<f64>,
    /// Peak resident memory of the three, bytes.
    peak: Option<u64>,
}

/// Times the inference of a fresh model of `cfg` on `base`: the forward at batch 1, its phases
/// at the training batch, then streaming; `reps` runs after one warm-up each.
fn time_inference(
    cfg: &Exo2EgoPoseConfig,
    opts: &BenchOptions,
    reps: usize,
    base: &Device,
) -> Result<InferenceTimes, BenchError> {
    let model = cfg.init(base)?;
    let one = Batch::random(cfg, 1, base).inputs;
    reset_peak();
    let mut forward_b1 = Vec::new();
    for r in 0..=reps {
        let t0 = Instant::now();
        let out = model.forward(&one, false)?;
        let _ = out.pose.into_data();
        if r > 0 {
            forward_b1.push(ms(t0));
        }
    }
    let full = Batch::random(cfg, opts.batch.max(1), base).inputs;
    let phases = time_forward_phases(&model, &full, reps)?;
    let l = cfg.seq_len;
    let frames = opts.stream_frames.max(2 * l + 1);
    let mut stream = Stream::new(&model, base);
    let (grow, slide) = time_stream(&mut stream, &one, l, frames)?;
    let peak = peak_bytes();
    drop(stream);
    drop(model);
    Ok(InferenceTimes { forward_b1, phases, grow, slide, peak })
}

/// The inference forward of `model` on `full`, timed in three phases: tokenisation, the
/// backbone, and the heads; `reps` runs after one warm-up.
fn time_forward_phases(model: &Exo2EgoPose, full: &Inputs, reps: usize) -> Result<[Timing; 3], BenchError> {
    let (mut tok, mut bb, mut rest) = (Vec::new(), Vec::new(), Vec::new());
    for r in 0..=reps {
        let t0 = Instant::now();
        let (obs, q) = model.tokens(full)?;
        let _ = obs.clone().into_data();
        let t = ms(t0);
        let t1 = Instant::now();
        // As the inference forward: the ego queries, which only the auxiliary decoder reads, are
        // not decoded.
        let q = model.backbone.forward(obs, model.without_ego_queries(q), &full.step_mask);
        let _ = q.clone().into_data();
        let b = ms(t1);
        let t2 = Instant::now();
        let out = model.heads(q, false, model.anchor(full)?);
        let _ = out.pose.into_data();
        if r > 0 {
            tok.push(t);
            bb.push(b);
            rest.push(ms(t2));
        }
    }
    Ok([Timing::of(&tok), Timing::of(&bb), Timing::of(&rest)])
}

/// Per-frame latencies of `stream`: a warm-up pass over the `l` frames of `one`'s window, then
/// `frames` timed frames cycling through them; (window growing, window sliding).
fn time_stream(
    stream: &mut Stream<'_>,
    one: &Inputs,
    l: usize,
    frames: usize,
) -> Result<(Vec<f64>, Vec<f64>), BenchError> {
    let (mut grow, mut slide) = (Vec::new(), Vec::new());
    for i in 0..l {
        stream.push(&one.frame(0, i))?;
    }
    stream.reset();
    for i in 0..frames {
        let f = one.frame(0, i % l);
        let t0 = Instant::now();
        let (out, kind) = stream.push(&f)?;
        let _ = out.pose.into_data();
        match kind {
            StepKind::Grow => grow.push(ms(t0)),
            StepKind::Slide => slide.push(ms(t0)),
        }
    }
    Ok((grow, slide))
}

/// The image encoders' throughput.
struct EncoderTimes {
    /// Input sizes (px): MAE, DINOv2.
    px: [usize; 2],
    /// MAE frames/s (`None` when skipped).
    mae: Option<f64>,
    /// DINOv2 frames/s.
    dino: Option<f64>,
    /// CLIP text instructions/s.
    text: Option<f64>,
}

/// Tokens of the instruction `time_encoders` encodes: SOT, 14 word ids, EOT (a typical
/// instruction of the benchmarks tokenises to 8–20 ids).
pub const BENCH_TEXT_TOKENS: usize = 16;

/// Frames/s of the preset's MAE and then DINOv2 tower at batch 1, unless `opts` skips them.
fn time_encoders(opts: &BenchOptions, base: &Device) -> Result<EncoderTimes, BenchError> {
    let (mae_cfg, dino_cfg) = match preset_size(&opts.preset) {
        "paper" => (encoders::mae::MaeConfig::paper(), encoders::dinov2::Dinov2Config::paper()),
        _ => (encoders::mae::MaeConfig::tiny(), encoders::dinov2::Dinov2Config::tiny()),
    };
    let px = [mae_cfg.image_size, dino_cfg.input_size];
    let text_cfg = match preset_size(&opts.preset) {
        "paper" => encoders::ClipTextConfig::paper(),
        _ => encoders::ClipTextConfig::tiny(),
    };
    let (mut mae_fps, mut dino_fps, mut text_ps) = (None, None, None);
    if !opts.skip_encoders {
        let n = opts.encoder_frames.max(1);
        let mae = mae_cfg.init(1, base)?;
        mae_fps = Some(frames_per_s(n, px[0], base, |img| mae.forward(img)));
        drop(mae);
        let dino = dino_cfg.init(2, base)?;
        dino_fps = Some(frames_per_s(n, px[1], base, |img| dino.forward(img)));
        drop(dino);
        let text = text_cfg.init(3, base)?;
        let mut ids: Vec<u32> = (0..BENCH_TEXT_TOKENS as u32).map(|i| 320 + 37 * i).collect();
        ids[0] = 49406;
        ids[BENCH_TEXT_TOKENS - 1] = 49407;
        let rows = vec![ids];
        let _ = text.forward(&rows, base)?.pooled.into_data();
        let t0 = Instant::now();
        for _ in 0..n {
            let _ = text.forward(&rows, base)?.pooled.into_data();
        }
        text_ps = Some(n as f64 / t0.elapsed().as_secs_f64());
    }
    Ok(EncoderTimes { px, mae: mae_fps, dino: dino_fps, text: text_ps })
}

/// The report as a table.
pub fn format_report(r: &BenchReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let gb = |b: Option<u64>| b.map_or("—".to_string(), |b| format!("{:.2} GB", b as f64 / 1e9));
    let t = |t: &Timing| {
        format!("{:.2} ms (min {:.2}, max {:.2}, {} runs)", t.median_ms, t.min_ms, t.max_ms, t.runs)
    };
    let _ = writeln!(
        s,
        "exo2egopose bench: preset {}, {} parameters, device {}, {} threads, {}",
        r.preset, r.params, r.device, r.threads, r.machine
    );
    let _ = writeln!(s);
    let _ = writeln!(s, "| measurement | median |");
    let _ = writeln!(s, "|---|---|");
    let _ = writeln!(s, "| training step, batch {} | {} |", r.batch, t(&r.train_step_ms));
    let _ = writeln!(s, "| · forward (aux heads) + loss | {} |", t(&r.train_forward_ms));
    let _ = writeln!(s, "| · backward | {} |", t(&r.train_backward_ms));
    let _ = writeln!(s, "| · clipping + AdamW | {} |", t(&r.train_optimizer_ms));
    let _ = writeln!(s, "| training samples/s | {:.1} |", r.train_samples_per_s);
    let _ = writeln!(s, "| peak memory, training | {} |", gb(r.train_peak_bytes));
    let _ = writeln!(s, "| forward, batch 1 (no aux) | {} |", t(&r.forward_b1_ms));
    let [tk, bb, rest] = &r.forward_phases_ms;
    let _ = writeln!(s, "| forward, batch {} (no aux): tokens | {} |", r.batch, t(tk));
    let _ = writeln!(s, "| · backbone | {} |", t(bb));
    let _ = writeln!(s, "| · heads (DERM, GLMM, pose head, anchor) | {} |", t(rest));
    let _ = writeln!(s, "| streaming, per new frame, window growing | {} |", t(&r.stream_grow_ms));
    let _ = writeln!(s, "| streaming, per new frame, window sliding | {} |", t(&r.stream_slide_ms));
    let _ = writeln!(s, "| peak memory, inference | {} |", gb(r.inference_peak_bytes));
    let fps = |v: Option<f64>| v.map_or("skipped".to_string(), |v| format!("{v:.2} frames/s"));
    let _ = writeln!(s, "| MAE, {} px, batch 1 | {} |", r.encoder_image_px[0], fps(r.mae_frames_per_s));
    let _ = writeln!(s, "| DINOv2, {} px, batch 1 | {} |", r.encoder_image_px[1], fps(r.dino_frames_per_s));
    let _ = writeln!(
        s,
        "| CLIP text, {BENCH_TEXT_TOKENS} tokens, batch 1 | {} |",
        r.clip_text_per_s.map_or("skipped".to_string(), |v| format!("{v:.1} instructions/s"))
    );
    for m in &r.matmul {
        let [a, b, c] = m.mkn;
        let _ = writeln!(
            s,
            "| matmul {} [{a}×{b}]·[{b}×{c}] | {:.3} ms, {:.1} GFLOP/s |",
            m.what, m.median_ms, m.gflops
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timing_summarises_medians() {
        let t = Timing::of(&[3.0, 1.0, 2.0]);
        assert_eq!((t.median_ms, t.min_ms, t.max_ms, t.runs), (2.0, 1.0, 3.0, 3));
        assert_eq!(Timing::of(&[1.0, 4.0]).median_ms, 2.5);
    }
}
