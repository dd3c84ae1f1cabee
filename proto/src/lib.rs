//! The fleet-energy protocol, shared by the agent and the server: what crosses the network
//! ([`wire`]), the typed units at every edge ([`units`]), a robot's configuration space ([`grid`])
//! and the one validated set of controller parameters ([`params`]), the Zenoh options
//! ([`zenoh_options`]) and the wire's clock ([`clock`]).
//!
//! Pure apart from opening a Zenoh session: no tokio tasks, no filesystem beyond a Zenoh config file.

pub mod clock;
pub mod grid;
pub mod params;
pub mod units;
pub mod vocab;
pub mod wire;
pub mod zenoh_options;
