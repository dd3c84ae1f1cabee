//! The fleet-energy server: Zenoh ingest into SQLite, REST API, dashboard, reports.
//!
//! It grows in the next issues; for now it only names the product and its version.

/// The server's version, as reported by `fleet-server --version`.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
