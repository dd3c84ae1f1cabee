//! `fleet-demo`: the whole product in one command, the production server plus simulated robots.

use anyhow::{Context, Result};
use clap::Parser;
use server::ingest::IngestOptions;
use server::serve::ServeOptions;
use std::net::SocketAddr;
use std::path::PathBuf;

/// The fleet-energy server plus simulated robots on loopback Zenoh over mutual TLS.
#[derive(Debug, Parser)]
#[command(version = server::VERSION, about)]
struct Cli {
    /// Number of simulated robots.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u16).range(1..=100))]
    robots: u16,
    /// HTTP address to bind.
    #[arg(long, default_value = "127.0.0.1:8080")]
    http: SocketAddr,
    /// SQLite database URL.
    #[arg(long, default_value = "sqlite://fleet-demo.db?mode=rwc")]
    db: String,
    /// Zenoh endpoint the server listens on (mutual TLS over QUIC, or `tls/`); the robots (and
    /// yours) connect to it.
    #[arg(long, default_value = server::pki::DEFAULT_LISTEN)]
    listen: String,
    /// Where the demo keeps its throwaway fleet PKI (`pki/`) and the robots' enrolled Zenoh
    /// files (`robots/`); made on the first run, reused after.
    #[arg(long, default_value = "fleet-demo")]
    dir: PathBuf,
}

fn main() -> Result<()> {
    server::logging::init(&settings::log::LogArgs::from_env());
    let cli = Cli::parse();
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    rt.block_on(async move {
        let mut tokens = server::auth::Tokens::in_memory();
        let token = tokens.add("demo-operator", server::auth::Role::Operator)?;
        println!("operator token (this run only): {token}");
        let fleet = demo::secure_fleet(&cli.dir, &cli.listen, demo::robots(usize::from(cli.robots)))
            .with_context(|| format!("making the demo's fleet PKI in {}", cli.dir.display()))?;
        // Reads without a token only where nobody else can reach them.
        let public_read = cli.http.ip().is_loopback();
        if !public_read {
            println!("serving on {} (not loopback): every read needs a token, the one above", cli.http);
        }
        let opts = ServeOptions {
            tokens: std::sync::Arc::new(tokens),
            public_read,
            db_url: cli.db,
            http: cli.http,
            zenoh: fleet.server.clone(),
            ingest: IngestOptions::default(),
            secure_cookie: false,
            insecure: false,
            http_limits: server::http::HttpLimits::for_fd_limit(server::http::listener::raise_fd_limit()?),
            retention: server::db::retention::Retention::default(),
            metrics: server::http::ops::MetricsScope::default(),
        };
        demo::run(opts, fleet).await.context("running the demo")
    })
}
