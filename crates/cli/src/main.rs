//! `exo2egopose`: the command-line tool of the exo2egopose project.
//!
//! Every subcommand lives in its own module under `commands/`, with its clap argument struct and a
//! `run` function; this file only dispatches.

mod commands;
#[cfg(feature = "rerun")]
mod recording;

use clap::{Parser, Subcommand};

/// Vision-language guided egocentric 3D hand pose forecasting (Exo2EgoPose, ACM MM 2026).
#[derive(Parser, Debug)]
#[command(name = "exo2egopose", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Generate the synthetic ego-exo benchmark (deterministic from a seed).
    Synth(commands::synth::Args),
    /// Turn a real benchmark's download (AssemblyHands, Ego-Exo4D, EgoMe) into the episode format.
    Prepare(commands::prepare::Args),
    /// Run the frozen encoders over an episode directory and write a feature cache.
    Extract(commands::extract::Args),
    /// Train the tiny MAE and DINOv2 self-supervised and the tiny CLIP text tower contrastively on a benchmark's frames.
    PretrainEncoders(commands::pretrain::Args),
    /// Print parameter counts per component and tokens per timestep of a model config.
    ModelInfo(commands::model_info::Args),
    /// Train a model on a benchmark directory (and its feature cache) into a run directory.
    Train(commands::train::Args),
    /// Evaluate a trained run on a split with the fixed protocol; writes scores and forecasts.
    Eval(commands::eval::Args),
    /// Redraw a run's training figures (loss terms, validation error) from its metrics.jsonl.
    Plots(commands::plots::Args),
    /// Score a forecast file (no model needed).
    Score(commands::score::Args),
    /// Forecast the next poses of one episode at one time from a trained run.
    Forecast(commands::forecast::Args),
    /// Draw an episode frame (ego + exo views) with its ground-truth joints projected on top.
    Viz(commands::viz::Args),
    /// The main job: synthetic benchmark → features → train → evaluate → table and images.
    Demo(commands::demo::Args),
    /// Table 1: train and evaluate every comparison method (same data, budget, seeds).
    Table1(commands::tables::Args),
    /// Table 2: train and evaluate every ablation row of Exo2EgoPose.
    Table2(commands::tables::Args),
    /// Fig. 6: train and evaluate Exo2EgoPose over a λ_V × λ_F grid; heat maps.
    Sweep(commands::tables::SweepArgs),
    /// Table 3: the GR-1 student with and without an Exo2EgoPose teacher on the Meta-World suite.
    Table3(commands::table3::Args),
    /// Speed and memory on this machine: training step, forward, streaming, encoders.
    Bench(commands::bench::Args),
    /// Feed an episode to the streaming forecaster frame by frame; per-frame latency.
    Stream(commands::stream::Args),
    /// Fig. 5: t-SNE of the pose queries through GLMM with the Exo guidance of a trained run.
    Tsne(commands::tsne::Args),
    /// Linear probes: what each cached token family carries about the wrist positions.
    ProbeFeatures(commands::probe_features::Args),
    /// The human-to-robot experiment: collect the Meta-World suite, inspect a CALVIN split, train, serve and evaluate the student policy.
    Robot(commands::robot::Args),
}

/// Runs the command; an error prints once, as its chain of causes on one line
/// (`error: context: cause: cause`), and the exit status is 1.
fn main() -> std::process::ExitCode {
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Synth(a) => commands::synth::run(a),
        Command::Prepare(a) => commands::prepare::run(a),
        Command::Extract(a) => commands::extract::run(a),
        Command::ModelInfo(a) => commands::model_info::run(a),
        Command::PretrainEncoders(a) => commands::pretrain::run(a),
        Command::Train(a) => commands::train::run(a),
        Command::Eval(a) => commands::eval::run(a),
        Command::Plots(a) => commands::plots::run(a),
        Command::Score(a) => commands::score::run(a),
        Command::Forecast(a) => commands::forecast::run(a),
        Command::Demo(a) => commands::demo::run(a),
        Command::Viz(a) => commands::viz::run(a),
        Command::Table1(a) => commands::tables::run(commands::tables::Table::One, a),
        Command::Table2(a) => commands::tables::run(commands::tables::Table::Two, a),
        Command::Sweep(a) => commands::tables::sweep(a),
        Command::Table3(a) => commands::table3::run(a),
        Command::Tsne(a) => commands::tsne::run(a),
        Command::ProbeFeatures(a) => commands::probe_features::run(a),
        Command::Robot(a) => commands::robot::run(a),
        Command::Bench(a) => commands::bench::run(a),
        Command::Stream(a) => commands::stream::run(a),
    }
}
