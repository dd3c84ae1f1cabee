//! The control core: observations in, decisions out.
//!
//! Pure code: no tokio, no zenoh, no filesystem, no clock and no randomness of its own. Time reaches a
//! controller only as the `dt` of each observation. A controller never panics on odd input: a NaN,
//! negative or missing reading is "not measured" and the decision says so.

mod baselines;
mod capacity;
mod density;
mod frontier;
mod guard;
mod measure;
mod paper;
mod signal;
mod survey;

pub use baselines::{Fixed, Ondemand};
pub use capacity::CapacityModel;
pub use frontier::Frontier;
pub use guard::Guard;
pub use measure::{Measurement, Meter};
pub use paper::Paper;
pub use proto::grid::{Cell, Grid};
pub use proto::params::{ControlParams, ControllerKind, ParamError, ParamsInput, PinnedInput};
pub use proto::vocab::Phase;
pub use signal::{EntropyWatch, Reading};
pub use survey::Survey;

use crate::units::{Bits, EventsPerSecond, JoulesPerMetre, Metres, MetresPerSecond, Watts};
use std::time::Duration;

/// What the robot's sensors reported over one control tick. `None` means the sensor gave nothing.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Observation {
    /// Length of the tick the readings average over.
    pub dt: Duration,
    /// The configuration in force during the tick.
    pub cell: Cell,
    /// Mean CPU rail power.
    pub cpu_power: Option<Watts>,
    /// Mean motor power.
    pub motor_power: Option<Watts>,
    /// Mean power of the rest of the board (camera, SoC, memory), where a rail measures it.
    pub base_power: Option<Watts>,
    /// Measured speed.
    pub speed: Option<MetresPerSecond>,
    /// Processed over arrived events during the tick, in [0, 1].
    pub throughput: Option<f64>,
    /// Entropy of the camera frame.
    pub entropy: Option<Bits>,
    /// Camera events arriving per second.
    pub event_rate: Option<EventsPerSecond>,
    /// Busy fraction of the cores the vision app runs on, in [0, 1].
    pub utilisation: Option<f64>,
    /// Distance driven since the mission started (wheel odometry).
    pub odometer: Metres,
}

/// Why a retune or a fallback happened.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Trigger {
    /// First tuning of the mission.
    Start,
    /// Entropy moved from the reference by more than the threshold.
    EntropyShift { from: Bits, to: Bits },
    /// Throughput fell below the minimum while holding a configuration.
    ThroughputLoss { throughput: f64 },
    /// A sensor gave no valid reading for longer than the grace period.
    SensorFault { field: &'static str },
}

/// Something a controller wants recorded (logged, published as an event).
#[derive(Debug, Clone, PartialEq)]
pub enum ControlEvent {
    /// A search started.
    RetuneStarted { trigger: Trigger },
    /// A search ended on `cell`.
    Converged { cell: Cell, j_per_m: JoulesPerMetre, probes: u32 },
    /// The controller returned to the safe values.
    SafetyFallback { trigger: Trigger },
    /// A reading was not usable this tick (NaN, negative, out of range).
    InvalidReading { field: &'static str },
    /// A probe was skipped because the model predicts it loses events.
    SkippedInfeasible { cell: Cell },
    /// A survey measured its `measured`-th cell of `total`.
    SurveyProgress { measured: usize, total: usize },
}

/// One configuration measured during a search: the raw material of the energy surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Probe {
    /// The measured configuration.
    pub cell: Cell,
    /// What was measured there.
    pub measurement: Measurement,
    /// Throughput met the minimum.
    pub feasible: bool,
    /// The controller took it as its new best.
    pub accepted: bool,
}

/// A controller's answer to one observation.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// The configuration to apply (unchanged when holding).
    pub target: Cell,
    /// The controller's phase after this tick.
    pub phase: Phase,
    /// A probe finished this tick.
    pub probe: Option<Probe>,
    /// Events to record; empty on most ticks.
    pub events: Vec<ControlEvent>,
}

impl Decision {
    /// Hold `target` with nothing to report.
    pub fn hold(target: Cell, phase: Phase) -> Self {
        Self { target, phase, probe: None, events: Vec::new() }
    }
}

/// A run-time policy over the (frequency x motor level) grid.
pub trait Controller: Send + Sync {
    /// The controller's name as chosen on the command line.
    fn kind(&self) -> ControllerKind;
    /// The configuration to apply before the first observation.
    fn initial(&self) -> Cell;
    /// One control tick.
    fn decide(&mut self, obs: &Observation) -> Decision;
}

/// Builds the controller named in `params` for `grid`.
///
/// `oracle` is not built here: it needs the simulator's model (see `plant::sim::oracle`), so this
/// returns `None` for it.
pub fn build(params: &ControlParams, grid: &Grid) -> Option<Box<dyn Controller>> {
    if let Some(pin) = params.pinned {
        return Some(Box::new(Fixed::new(params.controller, pin)));
    }
    let c: Box<dyn Controller> = match params.controller {
        ControllerKind::Paper => Box::new(Paper::new(grid.clone(), params.clone())),
        ControllerKind::Frontier => Box::new(Frontier::new(grid.clone(), params.clone())),
        ControllerKind::Hs => Box::new(Fixed::new(ControllerKind::Hs, Cell::new(grid.max_freq(), grid.max_level()))),
        ControllerKind::As => Box::new(Fixed::new(ControllerKind::As, Cell::new(grid.max_freq(), grid.mid_level()))),
        ControllerKind::AsStar => {
            Box::new(Fixed::new(ControllerKind::AsStar, Cell::new(grid.mid_freq(), grid.mid_level())))
        }
        ControllerKind::Ondemand => Box::new(Ondemand::new(grid.clone())),
        ControllerKind::Oracle => return None,
        ControllerKind::Survey => {
            Box::new(Survey::new(grid, params.settle, params.measure, params.throughput_min, params.safe))
        }
    };
    Some(c)
}

#[cfg(test)]
pub(crate) mod testkit;
