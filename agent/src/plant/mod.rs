//! The robots a controller runs on, behind small traits: one per capability.
//!
//! `sim` is always built; the Linux backends (cpufreq, power rails) arrive beside it.

pub mod linux;
pub mod sim;

use crate::control::{Cell, Grid, Observation};
use std::time::Duration;

/// A failure of the hardware (or of the simulated hardware) to do what was asked.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    /// A knob refused a value.
    #[error("{knob} refused {value}: {reason}")]
    Refused { knob: &'static str, value: String, reason: String },
    /// A sensor could not be read.
    #[error("cannot read {sensor}: {reason}")]
    Unreadable { sensor: &'static str, reason: String },
}

/// Sets the CPU frequency of the cores the vision app runs on.
pub trait FrequencyKnob {
    /// Applies frequency index `freq` of the robot's table.
    fn set_frequency(&mut self, freq: usize) -> Result<(), PlantError>;
}

/// Commands the motors.
pub trait MotorDrive {
    /// Selects motor level `level` (its steady-state speed is in the grid).
    fn set_level(&mut self, level: usize) -> Result<(), PlantError>;
}

/// Everything the controller observes over one tick: power rails, motor state, vision-app signals.
pub trait Sensors {
    /// The readings averaged over the last `dt`; fields a sensor could not give are `None`.
    fn observe(&mut self, dt: Duration) -> Observation;
}

/// A whole robot: its grid, its knobs and its sensors.
pub trait Plant: FrequencyKnob + MotorDrive + Sensors {
    /// The robot's configuration space.
    fn grid(&self) -> &Grid;

    /// Lets `dt` of (simulated) time pass. Real hardware has nothing to do: time passes by itself.
    fn advance(&mut self, dt: Duration);

    /// Applies both halves of a configuration.
    fn apply(&mut self, cell: Cell) -> Result<(), PlantError> {
        self.set_frequency(cell.freq)?;
        self.set_level(cell.level)
    }
}
