//! `exo2egopose bench [--preset tiny|paper|<size>-<row>] [--batch B] [--repeats N] [--json]`: training-step
//! time (forward / backward / optimiser), samples/s, forward latency at batch 1, streaming latency
//! per new frame, encoder throughput and peak memory on this machine (`train::bench`,
//! docs/performance.md). Speed is measured here, never in tests.

/// Arguments of `bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Model preset (`tiny`, `paper`, or a `<size>-<row>` variant such as `paper-relative`).
    #[arg(long, default_value = "tiny")]
    pub preset: String,
    /// Training batch size (default: 8 for tiny sizes, 2 for paper ones).
    #[arg(long)]
    pub batch: Option<usize>,
    /// Timed repetitions of each measurement, after one warm-up.
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Frames through the streaming forecaster (at least 2·L + 1).
    #[arg(long, default_value_t = 40)]
    pub stream_frames: usize,
    /// Frames through each encoder.
    #[arg(long, default_value_t = 4)]
    pub encoder_frames: usize,
    /// Skip the encoders.
    #[arg(long)]
    pub skip_encoders: bool,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Device measured: `cpu`, or a GPU backend compiled in (`cuda:N`, `wgpu`, `libtorch`,
    /// `libtorch-cuda:N`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

/// Runs `bench` on `--device`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let batch = args.batch.unwrap_or(if train::bench::preset_size(&args.preset) == "paper" { 2 } else { 8 });
    let opts = train::bench::BenchOptions {
        preset: args.preset.clone(),
        batch,
        repeats: args.repeats,
        stream_frames: args.stream_frames,
        encoder_frames: args.encoder_frames,
        skip_encoders: args.skip_encoders,
        device: args.device.clone(),
    };
    let spec: train::device::DeviceSpec = args.device.parse()?;
    let device = spec.device()?;
    let report = train::bench::run_bench(&opts, &device)?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", train::bench::format_report(&report));
    }
    Ok(())
}
