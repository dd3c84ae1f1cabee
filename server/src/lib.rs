//! The fleet-energy server: Zenoh ingest into SQLite, REST API, dashboard, reports.
//!
//! `bus` is the only Zenoh code, `db` holds all SQL, `http` is the only axum code; `ingest` (queue
//! and writer) and `service` (configuration, surveys) are transport-free, reached by the bus and
//! by HTTP. `serve` and `bench` compose them into the binary's jobs (the demo, which adds the
//! agent's simulated robots, is the `demo` crate).

pub mod analysis;
pub mod auth;
pub mod bench;
pub mod bus;
pub mod clock;
pub mod db;
pub mod files;
pub mod http;
pub mod ingest;
pub mod logging;
pub mod pki;
pub mod reload;
pub mod serve;
pub mod service;

/// The server's version, as reported by `fleet-server --version`.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
