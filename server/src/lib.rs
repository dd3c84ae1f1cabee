//! The fleet-energy server: Zenoh ingest into SQLite, REST API, dashboard, reports.
//!
//! `db` holds all SQL, `ingest` (and later the config push) touches Zenoh, `http` is the only axum
//! code; `serve`, `demo` and `bench` compose them into the binary's jobs.

pub mod analysis;
pub mod auth;
pub mod bench;
pub mod db;
pub mod demo;
pub mod http;
pub mod ingest;
pub mod push;
pub mod serve;

/// The server's version, as reported by `fleet-server --version`.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
