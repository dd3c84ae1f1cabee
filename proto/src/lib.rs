//! The fleet-energy protocol, shared by the agent and the server: what crosses the network
//! ([`wire`]), the typed units at every edge ([`units`]), a robot's configuration space ([`grid`])
//! and the one validated set of controller parameters ([`params`]), the closed vocabularies
//! ([`vocab`]) and the wire's clock ([`clock`]).
//!
//! Pure: no network, no tasks, no filesystem. Sessions are the `session` crate's.

pub mod clock;
pub mod grid;
pub mod params;
pub mod plausible;
pub mod units;
pub mod vocab;
pub mod wire;
