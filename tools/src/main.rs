//! `trocarctl`: the trocar tools binary.
//!
//! One binary with subcommands, in the spirit of `ros2 <verb>`: each subcommand lives in
//! its own module with an `Args` struct (clap) and a `run(args) -> anyhow::Result<()>`.

use clap::{Parser, Subcommand};

mod bench;
mod ctl;
mod experiment;
mod inspect;
mod model;
mod plot;
mod record;
mod replay;
mod synthesize;
mod synthesize_sweep;
mod view;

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
// Parsed once per process: the size of the largest variant does not matter.
#[allow(clippy::large_enum_variant)]
enum Command {
    // subcommands: one variant per module
    /// Inspect a URDF model and evaluate its dynamics at a state.
    Model(model::Args),
    /// Closed-loop simulation of a mechanism on the plant (the paper's eight curve), metrics and plots.
    Experiment(experiment::Args),
    /// Record telemetry, joint state, torque, events and status to an MCAP file.
    Record(record::Args),
    /// Summarise an MCAP recording: channels, counts, gaps, events, metrics.
    Inspect(inspect::Args),
    /// PNG time series of an MCAP recording (tip error, RCM distance, torques, energy, timing).
    Plot(plot::Args),
    /// Serve a running daemon to Foxglove over its WebSocket protocol (3D scene, plots).
    View(view::Args),
    /// Closed-loop latency, jitter and CPU of trocard against a no-work echo baseline.
    Bench(Box<bench::Args>),
    /// Baseline controller of `bench` (answers every state at once).
    #[command(hide = true)]
    BenchEcho(bench::echo::EchoArgs),
    /// Synthesize certified stiffness/damping gains by LMIs at a task's design poses.
    Synthesize(Box<synthesize::Args>),
    /// Daemon control (status, gains, mechanism, reference, arm, disarm, watch).
    #[command(flatten)]
    Ctl(ctl::Command),
}

/// Exit status of an error before or outside the daemon's answer (bad input, no daemon,
/// no access); a rejected command exits 1 too, a daemon of another protocol version 2.
const EXIT_ERROR: i32 = 1;

fn main() {
    restore_sigpipe();
    trocar_protocol::init_iceoryx2_logging();
    let cli = Cli::parse();
    let json = match &cli.command {
        Command::Ctl(c) => c.json(),
        _ => false,
    };
    if let Err(e) = run(cli) {
        if json {
            // Scripts reading `--json` output get the error in the same form.
            let v = serde_json::json!({ "error": format!("{e:#}") });
            println!("{v:#}");
        } else {
            eprintln!("Error: {e:?}");
        }
        std::process::exit(EXIT_ERROR);
    }
}

/// Lets a closed pipe end the process quietly (`trocarctl status | head -1`), as for
/// other command-line tools: the Rust runtime ignores SIGPIPE, which turns every later
/// write into an error (and `println!` into a panic).
fn restore_sigpipe() {
    // SAFETY: signal(2) with the default disposition, before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        // dispatch: one arm per module
        Command::Model(args) => model::run(args),
        Command::Experiment(args) => experiment::run(args),
        Command::Record(args) => record::run(args),
        Command::Inspect(args) => inspect::run(args),
        Command::Plot(args) => plot::run(args),
        Command::View(args) => view::run(args),
        Command::Bench(args) => bench::run(*args),
        Command::BenchEcho(args) => bench::echo::run(args),
        Command::Synthesize(args) => synthesize::run(*args),
        Command::Ctl(cmd) => ctl::run(cmd),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use clap::Parser;

    use super::{Cli, Command};

    fn parses(args: &[&str]) -> Result<Cli, clap::Error> {
        Cli::try_parse_from(std::iter::once("trocarctl").chain(args.iter().copied()))
    }

    #[test]
    fn reference_point_takes_options_after_the_position() {
        for args in [
            &["reference", "point", "0.45,0,0.15", "--prefix", "p"][..],
            &["reference", "point", "--prefix", "p", "0.45,0,0.15"][..],
            &[
                "reference",
                "point",
                "-0.1,0.02,0.15",
                "--prefix",
                "p",
                "--json",
            ][..],
            &["reference", "eight", "--prefix", "p"][..],
        ] {
            let cli = parses(args).unwrap_or_else(|e| panic!("{args:?}: {e}"));
            let Command::Ctl(c) = cli.command else {
                panic!("{args:?}: not a daemon-control command");
            };
            let text = format!("{c:?}");
            assert!(text.contains("prefix: \"p\""), "{args:?}: {text}");
            if args[1] == "point" {
                assert!(text.contains(",0.15\""), "{args:?}: {text}");
            }
        }
    }

    #[test]
    fn json_flag_is_seen_by_every_daemon_command() {
        for args in [
            &["status", "--json"][..],
            &["arm", "--json"][..],
            &["gains", "get", "--json"][..],
            &["gains", "set", "g.toml", "--json"][..],
            &["mechanism", "swap", "joint_hold", "--json"][..],
            &["reference", "hold", "--json"][..],
            &["watch", "--json"][..],
        ] {
            let Command::Ctl(c) = parses(args).unwrap().command else {
                panic!("{args:?}");
            };
            assert!(c.json(), "{args:?}");
        }
        let Command::Ctl(c) = parses(&["status"]).unwrap().command else {
            panic!("status");
        };
        assert!(!c.json());
    }
}
