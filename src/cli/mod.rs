//! The `coordigraph` command line.

mod archive;
mod bench;
mod bench_policy;
mod envs;
mod gen;
mod graph;
mod plot;
mod python_bench;
mod regress;
mod render;
mod replay;
mod reproduce;
mod rollout;
mod sweep;
mod table;
mod train;
mod video;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "coordigraph",
    version,
    about = "Graph policies for MuJoCo agents: CoordiGraph, NerveNet and MLP"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// List the environments: name, observation and action sizes, control period, model file.
    Envs(envs::EnvsArgs),
    /// Show an agent's morphology graph: nodes, node types, tree edges and feature sizes (or DOT, JSON).
    Graph(graph::GraphArgs),
    /// Replay a trajectory from a state and a list of actions, printing one JSON line per step.
    Replay(replay::ReplayArgs),
    /// Render a trained policy's deterministic episodes, or a trajectory, offscreen to MP4, GIF or PNG frames.
    Render(render::RenderArgs),
    /// Run episodes with a simple policy and print their returns and the stepping rate.
    Rollout(rollout::RolloutArgs),
    /// Train a policy with PPO from a JSON config, or resume a run.
    Train(train::TrainArgs),
    /// Evaluate a trained run's latest checkpoint (optionally at several headings, the body turned alike).
    Eval(train::EvalArgs),
    /// Print a trained run's policy output (action means, log σ, value) on a given state, as one JSON line.
    Act(train::ActArgs),
    /// Results table (the paper's Table 2 shape) from finished run directories.
    Table(table::TableArgs),
    /// Train a finished run or record again from its own config and compare the new metrics.csv with its own.
    Reproduce(reproduce::ReproduceArgs),
    /// Copy finished runs' records (config, command, build, metrics, summary; no checkpoints) into a directory.
    Archive(archive::ArchiveArgs),
    /// Train many runs from a sweep file (grid or random sample × seeds), locally or on Slurm.
    Sweep(sweep::SweepArgs),
    /// Learning curves (evaluation return against steps) over seeds, a panel per agent, as SVG or PNG.
    Plot(plot::PlotArgs),
    /// Reward regression: train the short fixed-seed configs and compare each cell with its reference.
    Regress(regress::RegressArgs),
    /// Generate a model file.
    #[command(subcommand)]
    Gen(gen::GenCommand),
    /// Benchmarks that print a ratio against a baseline timed in the same run.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

/// Parses the command line and runs the command.
pub fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Envs(args) => envs::run(args),
        Command::Graph(args) => graph::run(args),
        Command::Replay(args) => replay::run(args),
        Command::Render(args) => render::run(args),
        Command::Rollout(args) => rollout::run(args),
        Command::Train(args) => train::run(args),
        Command::Eval(args) => train::eval(args),
        Command::Act(args) => train::act(args),
        Command::Table(args) => table::run(args),
        Command::Archive(args) => archive::run(args),
        Command::Reproduce(args) => reproduce::run(args),
        Command::Sweep(args) => sweep::run(args),
        Command::Plot(args) => plot::run(args),
        Command::Regress(args) => regress::run(args),
        Command::Gen(command) => gen::run(command),
        Command::Bench(command) => bench::run(command),
    }
}

/// Parses a `--env-config` JSON object (or none).
fn parse_env_config(text: Option<&str>) -> anyhow::Result<serde_json::Value> {
    match text {
        None => Ok(serde_json::Value::Null),
        Some(text) => serde_json::from_str(text)
            .map_err(|e| anyhow::anyhow!("--env-config is not valid JSON: {e}")),
    }
}
