//! The simulated robot of DESIGN.md section 4: profiles, environments, physics, the oracle.

mod oracle;
pub mod physics;
mod profile;
mod robot;

pub use oracle::{Oracle, optimum};
pub use profile::{
    App, CpuModel, Environment, MotorModel, Profile, ProfileError, Segment, builtin_environments, load_environments,
};
pub use robot::{SimRobot, Truth};
