//! `trocarctl`: the trocar tools binary.
//!
//! One binary with subcommands, in the spirit of `ros2 <verb>`: each subcommand lives in
//! its own module with an `Args` struct (clap) and a `run(args) -> anyhow::Result<()>`.

use clap::{Parser, Subcommand};

mod model;

#[derive(Debug, Parser)]
#[command(
    name = "trocarctl",
    version,
    about = "trocar tools: models, experiments, gain synthesis, daemon control, recording"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    // subcommands: one variant per module
    /// Inspect a URDF model and evaluate its dynamics at a state.
    Model(model::Args),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        // dispatch: one arm per module
        Command::Model(args) => model::run(args),
    }
}
