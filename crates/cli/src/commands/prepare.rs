//! `exo2egopose prepare <dataset>`: turn a real benchmark's download into the episode format
//! (docs/datasets.md), with a report of what each filter dropped; `prepare merge` joins the
//! shards of a `--shard K/N` run.

use anyhow::Context;
use datasets::prepare::{self, BenchmarkWriter, Draft, Prepared, ReadSummary, Shard, WriteOptions, Written};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;

/// Arguments of `prepare`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    dataset: Dataset,
}

#[derive(clap::Subcommand, Debug)]
enum Dataset {
    /// AssemblyHands 3D hand poses with Assembly101's fine-grained actions as instructions.
    Assemblyhands(AssemblyHandsArgs),
    /// Ego-Exo4D hand poses (EgoPose benchmark) with atomic descriptions as instructions.
    Egoexo4d(EgoExo4dArgs),
    /// EgoMe-pose: EgoMe's fine-level steps with an external labeler's 3D hand poses.
    Egome(EgoMeArgs),
    /// Join the shard results of `--shard K/N` runs into one benchmark (checks every checksum).
    Merge(MergeArgs),
}

/// Flags every dataset shares.
#[derive(clap::Args, Debug)]
struct Common {
    /// The dataset's download directory.
    #[arg(long)]
    src: PathBuf,
    /// The benchmark directory to write (created; a rerun only writes what changed).
    #[arg(long)]
    out: PathBuf,
    /// Seed of the exo-view choice and of the val/test halves.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write only the episodes of shard K of N (then `prepare merge --out DIR`).
    #[arg(long, value_parser = parse_shard)]
    shard: Option<Shard>,
    /// Episodes written at the same time.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// Episodes shorter than this many frames are dropped (and reported).
    #[arg(long, default_value_t = 1)]
    min_frames: usize,
}

fn parse_shard(s: &str) -> Result<Shard, String> {
    s.parse()
}

#[derive(clap::Args, Debug)]
struct AssemblyHandsArgs {
    #[command(flatten)]
    common: Common,
    /// Directory of Assembly101's fine-grained `train.csv` and `validation.csv` (default
    /// `SRC/fine-grained-annotations`).
    #[arg(long)]
    actions: Option<PathBuf>,
    /// Output frame rate (must divide the 60 fps annotation rate).
    #[arg(long, default_value_t = 15.0)]
    fps: f64,
    /// Ego camera: e1…e4 or an HMC_ serial.
    #[arg(long, default_value = "e4")]
    ego_camera: String,
    /// Exo camera (e.g. C10119_rgb); default: one per sequence, chosen with the seed.
    #[arg(long)]
    exo_view: Option<String>,
    /// Extracted exo frames `DIR/<seq>/<camera>/<video frame:06>.jpg` (default: decode the
    /// rectified exo videos with ffmpeg).
    #[arg(long)]
    exo_frames: Option<PathBuf>,
    /// 60 fps frames added to 2 × an Assembly101 frame number.
    #[arg(long, default_value_t = 0, allow_hyphen_values = true)]
    action_offset: i64,
    /// Valid joints a hand needs in a frame (with a valid wrist), else it is removed there.
    #[arg(long, default_value_t = 11)]
    min_hand_joints: usize,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("`{s}` is not WxH"))?;
    let w: u32 = w.trim().parse().map_err(|_| format!("`{w}` is not a width"))?;
    let h: u32 = h.trim().parse().map_err(|_| format!("`{h}` is not a height"))?;
    Ok((w, h))
}

#[derive(clap::Args, Debug)]
struct EgoExo4dArgs {
    #[command(flatten)]
    common: Common,
    /// Hand labels: `automatic` (dense) or `manual` (every third frame, 10 fps episodes).
    #[arg(long, default_value = "automatic", value_parser = ["automatic", "manual"])]
    annotations: String,
    /// Exo camera of every take (e.g. cam01); default: one per take, chosen with the seed.
    #[arg(long)]
    exo_view: Option<String>,
    /// Seconds of the window before an atomic description's timestamp.
    #[arg(long, default_value_t = 0.5)]
    before_s: f64,
    /// Seconds of the window after it.
    #[arg(long, default_value_t = 1.0)]
    after_s: f64,
    /// Extracted, undistorted 512×512 ego frames `DIR/[<split>/]<take_name>/<frame:06>.jpg`
    /// (default: decode the frame-aligned Aria video, which is not undistorted and is refused).
    #[arg(long)]
    ego_frames: Option<PathBuf>,
    /// Extracted exo frames `DIR/[<split>/]<take_name>/<cam>/<frame:06>.jpg` (default: decode the
    /// frame-aligned videos with ffmpeg).
    #[arg(long)]
    exo_frames: Option<PathBuf>,
    /// Exo frame size WxH (default: the first frame's).
    #[arg(long, value_parser = parse_size)]
    exo_size: Option<(u32, u32)>,
    /// Valid joints a hand needs in a frame (wrist included), else it is removed there.
    #[arg(long, default_value_t = 10)]
    min_hand_joints: usize,
    /// Label grid in 30 fps frames (default 1 for automatic, 3 for manual); fps = 30 / step.
    #[arg(long)]
    step: Option<usize>,
    /// Directory with the processed `ego_pose_gt_anno_{train,val}_public.json`, read instead of
    /// the raw hand files.
    #[arg(long)]
    processed: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
struct EgoMeArgs {
    #[command(flatten)]
    common: Common,
    /// The labeler's pose files `<video>.json` (default `SRC/poses`; format in docs/datasets.md).
    #[arg(long)]
    poses: Option<PathBuf>,
    /// Videos `<video>.mp4` (default `SRC/videos`), decoded when no frames are given.
    #[arg(long)]
    videos: Option<PathBuf>,
    /// Extracted ego frames `DIR/<video>/<frame:06>.jpg` at the source rate.
    #[arg(long)]
    ego_frames: Option<PathBuf>,
    /// Extracted exo frames, as `--ego-frames`.
    #[arg(long)]
    exo_frames: Option<PathBuf>,
    /// Output frame rate (must divide the source rates).
    #[arg(long, default_value_t = 15.0)]
    fps: f64,
    /// Exo videos' frame rate (default: the paired ego pose file's).
    #[arg(long)]
    exo_fps: Option<f64>,
    /// Exo frame size WxH (default: the first frame's).
    #[arg(long, value_parser = parse_size)]
    exo_size: Option<(u32, u32)>,
    /// A hand with a lower detector score is invalid in its frame (the paper: 0.6).
    #[arg(long, default_value_t = 0.6)]
    min_score: f64,
    /// An episode needs at least this fraction of validly annotated frames (the paper: 95 %).
    #[arg(long, default_value_t = 0.95)]
    min_valid_fraction: f64,
}

#[derive(clap::Args, Debug)]
struct MergeArgs {
    /// The benchmark directory the shards wrote into.
    #[arg(long)]
    out: PathBuf,
}

/// Runs `prepare`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.dataset {
        Dataset::Assemblyhands(a) => {
            let opts = prepare::assemblyhands::Options {
                actions: a.actions,
                fps: a.fps,
                seed: a.common.seed,
                ego_camera: a.ego_camera,
                exo_view: a.exo_view,
                exo_frames: a.exo_frames,
                action_offset: a.action_offset,
                min_hand_joints: a.min_hand_joints,
                min_frames: a.common.min_frames,
            };
            let src = a.common.src.clone();
            write_streamed(&a.common, "assemblyhands", opts.fps, |sink| {
                prepare::assemblyhands::read_into(&src, &opts, sink)
            })
        }
        Dataset::Egoexo4d(a) => {
            use prepare::egoexo4d::{Annotations, Options};
            let opts = Options {
                annotations: if a.annotations == "manual" {
                    Annotations::Manual
                } else {
                    Annotations::Automatic
                },
                seed: a.common.seed,
                exo_view: a.exo_view,
                before_s: a.before_s,
                after_s: a.after_s,
                ego_frames: a.ego_frames,
                exo_frames: a.exo_frames,
                exo_size: a.exo_size,
                min_frames: a.common.min_frames,
                min_hand_joints: a.min_hand_joints,
                step: a.step,
                processed: a.processed,
            };
            let src = a.common.src.clone();
            let fps = prepare::egoexo4d::output_fps(&src, &opts)
                .with_context(|| format!("reading {}", src.display()))?;
            write_streamed(&a.common, prepare::egoexo4d::BENCHMARK, fps, |sink| {
                prepare::egoexo4d::read_into(&src, &opts, sink)
            })
        }
        Dataset::Egome(a) => {
            let opts = prepare::egome::Options {
                poses: a.poses,
                videos: a.videos,
                ego_frames: a.ego_frames,
                exo_frames: a.exo_frames,
                fps: a.fps,
                exo_fps: a.exo_fps,
                exo_size: a.exo_size,
                min_score: a.min_score,
                min_valid_fraction: a.min_valid_fraction,
                min_frames: a.common.min_frames,
                seed: a.common.seed,
            };
            let src = a.common.src.clone();
            write(&a.common, || prepare::egome::read(&src, &opts))
        }
        Dataset::Merge(m) => {
            let report = prepare::merge_shards(&m.out)
                .with_context(|| format!("merging shards in {}", m.out.display()))?;
            report.lines().iter().for_each(|l| println!("{l}"));
            println!("merged → {}", m.out.display());
            Ok(())
        }
    }
}

/// Reads with `read`, then writes the benchmark with progress and the report.
fn write(common: &Common, read: impl FnOnce() -> datasets::Result<Prepared>) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let p = read().with_context(|| format!("reading {}", common.src.display()))?;
    let name = p.benchmark.clone();
    eprintln!(
        "[prepare {name}] read {} episodes from {} in {:.1} s",
        p.drafts.len(),
        common.src.display(),
        t0.elapsed().as_secs_f64()
    );
    let progress = progress_line(name);
    let shard = common.shard.unwrap_or(Shard::ALL);
    let opts = WriteOptions { shard, workers: common.jobs.max(1), progress: &progress };
    let w = prepare::write_benchmark(&common.out, &p.benchmark, p.fps, p.drafts, p.report, p.source, &opts)
        .with_context(|| format!("writing {}", common.out.display()))?;
    print_written(common, shard, &w, t0)
}

/// Reads and writes at once: `read` hands each episode to the writer as soon as it is complete,
/// so memory holds a few episodes rather than the dataset (AssemblyHands, docs/datasets.md).
fn write_streamed(
    common: &Common,
    benchmark: &str,
    fps: f64,
    read: impl FnOnce(&mut dyn FnMut(Draft) -> datasets::Result<()>) -> datasets::Result<ReadSummary>,
) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let progress = progress_line(benchmark.to_string());
    let shard = common.shard.unwrap_or(Shard::ALL);
    let opts = WriteOptions { shard, workers: common.jobs.max(1), progress: &progress };
    let mut writer = BenchmarkWriter::new(&common.out, benchmark, fps, &opts)
        .with_context(|| format!("writing {}", common.out.display()))?;
    // A writer's error reaches here through the reader; it is named as one.
    let mut write_failed = false;
    let s = read(&mut |d| writer.put(d).inspect_err(|_| write_failed = true)).with_context(|| {
        if write_failed {
            format!("writing {}", common.out.display())
        } else {
            format!("reading {}", common.src.display())
        }
    })?;
    let w = writer.finish(s.report, s.source).with_context(|| format!("writing {}", common.out.display()))?;
    print_written(common, shard, &w, t0)
}

/// The progress line of the writer: `done/total` (or `done` where the total is not known yet),
/// redrawn on a terminal, every 100 episodes in a log.
fn progress_line(name: String) -> impl Fn(usize, Option<usize>) + Sync {
    let tty = std::io::stderr().is_terminal();
    move |done: usize, total: Option<usize>| {
        let of = total.map(|t| format!("/{t}")).unwrap_or_default();
        if tty {
            eprint!("\r[prepare {name}] {done}{of} episodes");
            let _ = std::io::stderr().flush();
        } else if Some(done) == total || done.is_multiple_of(100) {
            eprintln!("[prepare {name}] {done}{of} episodes");
        }
    }
}

/// Prints the report and what was written.
fn print_written(common: &Common, shard: Shard, w: &Written, t0: std::time::Instant) -> anyhow::Result<()> {
    if std::io::stderr().is_terminal() {
        eprintln!();
    }
    for l in w.report.lines() {
        println!("{l}");
    }
    println!(
        "{} episodes written, {} unchanged{} → {} ({:.1} s)",
        w.written,
        w.unchanged,
        if shard.count > 1 {
            format!(
                " (shard {}/{}; run `prepare merge --out {}` after every shard)",
                shard.index,
                shard.count,
                common.out.display()
            )
        } else {
            String::new()
        },
        common.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
