//! The simulated robot: profiles, environments, physics, the oracle.

mod oracle;
pub mod physics;
mod profile;
mod robot;

pub use oracle::{Oracle, optimum};
pub use profile::{
    App, CameraModel, CpuModel, Environment, MotorModel, Profile, ProfileError, Segment, SensorModel,
    UtilisationReading, builtin_environments, environments_to_toml, load_environments,
};
pub use robot::{SimRobot, Truth};
