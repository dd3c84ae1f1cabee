//! The fleet-energy robot agent: a controller that tunes CPU frequency and motor speed together to
//! minimise energy per metre without losing camera events, the robots it runs on (simulated or real),
//! and the loop that owns the clock.
//!
//! See `ARCHITECTURE.md` at the repository root for the code map and the invariants.

pub mod bench;
pub mod bus;
pub mod calibrate;
pub mod control;
pub mod figures;
pub mod peripherals;
pub mod plant;
pub mod recording;
pub mod runtime;
pub mod service;
pub mod simrobot;
pub mod state;
pub mod vision;
pub mod vision_bench;
pub mod vision_process;

pub use proto::{units, wire};
