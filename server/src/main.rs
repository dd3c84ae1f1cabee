//! `fleet-server`: serves the fleet (the ingest, API and dashboard arrive in the next issues).

use clap::Parser;

/// The fleet-energy server.
#[derive(Debug, Parser)]
#[command(version = server::VERSION, about)]
struct Cli {}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt().init();
    let _cli = Cli::parse();
    tracing::info!("fleet-server {}: nothing to serve yet", server::VERSION);
    Ok(())
}
