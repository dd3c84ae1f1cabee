//! `oracle`: exhaustive search of the noiseless model for the true path, segment by segment.
//! Simulation only: it reads the model, which no real controller can.

use super::{App, Environment, Profile, physics};
use crate::control::{Cell, ControlEvent, Controller, ControllerKind, Decision, Observation, Phase};
use crate::units::Metres;

/// The best feasible cell of the model for one event density, by steady-state J/m.
pub fn optimum(p: &Profile, app: &App, events_per_metre: f64, throughput_min: f64) -> Cell {
    let mut best = (Cell::new(p.grid.max_freq(), 0), f64::INFINITY);
    for freq in 0..p.grid.freqs.len() {
        for level in 0..p.grid.speeds.len() {
            let cell = Cell::new(freq, level);
            let (thr, j) = physics::steady(p, app, cell, events_per_metre);
            if thr >= throughput_min && j < best.1 {
                best = (cell, j);
            }
        }
    }
    best.0
}

/// Follows the per-segment optimum by odometry.
#[derive(Debug, Clone)]
pub struct Oracle {
    plan: Vec<(Metres, Cell)>,
    length: Metres,
    looping: bool,
}

impl Oracle {
    /// The plan for `env` with `app` on `p`.
    pub fn new(p: &Profile, app: &App, env: &Environment, throughput_min: f64, looping: bool) -> Self {
        let mut end = 0.0;
        let plan = env
            .segments
            .iter()
            .map(|s| {
                end += s.length.0;
                (Metres(end), optimum(p, app, s.events_per_metre, throughput_min))
            })
            .collect();
        Self { plan, length: env.length(), looping }
    }

    fn cell_at(&self, d: Metres) -> Cell {
        let d = if self.looping && self.length.0 > 0.0 { d.0 % self.length.0 } else { d.0 };
        self.plan.iter().find(|(end, _)| d < end.0).or(self.plan.last()).map(|(_, c)| *c).unwrap_or_default()
    }
}

impl Controller for Oracle {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Oracle
    }

    fn initial(&self) -> Cell {
        self.cell_at(Metres::ZERO)
    }

    fn decide(&mut self, obs: &Observation) -> Decision {
        let events: Vec<ControlEvent> = Vec::new();
        Decision { target: self.cell_at(obs.odometer), phase: Phase::Converged, probe: None, events }
    }
}
