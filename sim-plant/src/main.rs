//! `trocar-sim`: see `trocar-sim --help` and `docs/protocol.md`.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use clap::Parser;
use trocar_sim_plant::config::{Cli, SimConfig};

fn main() -> anyhow::Result<()> {
    trocar_protocol::init_iceoryx2_logging();
    let cli = Cli::parse();
    let cfg = SimConfig::load(&cli).context("trocar-sim configuration")?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .with_context(|| format!("install handler for signal {sig}"))?;
    }
    let summary = trocar_sim_plant::run::run(&cfg, &stop).context("trocar-sim")?;
    println!("{}", summary.one_line());
    if let Some(path) = &cfg.summary {
        summary.write_json(path)?;
    }
    std::process::exit(summary.exit_code());
}
