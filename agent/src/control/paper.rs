//! `paper`: Algorithm 1 of the paper, implemented as its text describes it.
//!
//! Start on the safe values with the reference entropy at zero. When the entropy moves more than
//! `entropy_threshold` from the reference, take it as the new reference and hill-climb: measure the
//! current state (the listing never initialises E; this is its intent), then apply each of the up to
//! eight neighbours in turn, wait the settle delay, measure J/m and throughput, and remember the best
//! neighbour that meets the throughput minimum and improves J/m by more than `energy_threshold`. Move
//! there and repeat until no neighbour improves; then hold. (The printed listing assigns `et_current`
//! the wrong way round on line 6; the reference takes the new entropy, as the text says.)

use super::{
    Cell, ControlEvent, ControlParams, Controller, ControllerKind, Decision, EntropyWatch, Grid, Guard, Measurement,
    Meter, Observation, Phase, Probe, Reading, Trigger,
};
use crate::units::{Bits, JoulesPerMetre};

#[derive(Debug)]
enum State {
    /// Holding `current`, watching entropy (the reference starts at zero, so the first reading triggers).
    Holding,
    /// Measuring `current` to initialise E.
    MeasureCurrent(Meter),
    /// Trying `neighbours[next]`; `uphill` is the neighbour of highest throughput measured so far.
    Neighbour { neighbours: Vec<Cell>, next: usize, meter: Meter, uphill: Option<(Cell, f64)> },
}

/// The paper's hill-climbing controller.
#[derive(Debug)]
pub struct Paper {
    grid: Grid,
    params: ControlParams,
    watch: EntropyWatch,
    guard: Guard,
    state: State,
    current: Cell,
    best: (Cell, JoulesPerMetre),
    /// Measured throughput of `current`.
    current_throughput: f64,
    phase: Phase,
    probes: u32,
}

impl Paper {
    /// A paper controller on `grid`, starting on the safe values.
    pub fn new(grid: Grid, params: ControlParams) -> Self {
        let watch = EntropyWatch::new(params.measure, params.settle, Bits(0.0));
        let safe = params.safe;
        Self {
            grid,
            params,
            watch,
            guard: Guard::default(),
            state: State::Holding,
            current: safe,
            best: (safe, JoulesPerMetre(f64::INFINITY)),
            current_throughput: 0.0,
            phase: Phase::Starting,
            probes: 0,
        }
    }

    /// A probe's meter. It stops at the first lossy tick: the listing measures each neighbour for the
    /// whole delay, losing events all along on an infeasible one, to learn only that it is infeasible.
    fn meter(&self, cell: Cell) -> Meter {
        Meter::new(cell, self.grid.speed(cell), self.params.settle, self.params.measure)
            .abort_below(self.params.throughput_min)
    }

    fn feasible(&self, m: &Measurement) -> bool {
        m.throughput >= self.params.throughput_min && m.j_per_m.0.is_finite()
    }

    fn start_climb(&mut self, trigger: Trigger, events: &mut Vec<ControlEvent>) {
        events.push(ControlEvent::RetuneStarted { trigger });
        self.watch.rebase();
        self.probes = 0;
        self.phase = Phase::Searching;
        self.state = State::MeasureCurrent(self.meter(self.current));
    }

    fn begin_neighbours(&mut self) -> Cell {
        let neighbours = self.grid.neighbours(self.current);
        let first = neighbours[0];
        self.state = State::Neighbour { neighbours, next: 0, meter: self.meter(first), uphill: None };
        first
    }

    /// Nothing here or around is feasible: there is no energy to compare, so climb the throughput
    /// instead (towards the plateau) while it rises, and fall back to the safe values when it does
    /// not. The listing would stop here and hold a cell that loses events.
    fn off_the_slope(&mut self, uphill: Option<(Cell, f64)>, events: &mut Vec<ControlEvent>) -> Cell {
        match uphill {
            Some((cell, throughput)) if throughput > self.current_throughput + 1e-6 => {
                self.current = cell;
                self.best = (cell, JoulesPerMetre(f64::INFINITY));
                self.current_throughput = throughput;
                self.begin_neighbours()
            }
            _ => {
                let trigger = Trigger::ThroughputLoss { throughput: self.current_throughput };
                events.push(ControlEvent::SafetyFallback { trigger });
                self.current = self.params.safe;
                self.phase = Phase::Fallback;
                self.state = State::Holding;
                self.guard.reset();
                self.current
            }
        }
    }
}

impl Controller for Paper {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Paper
    }

    fn initial(&self) -> Cell {
        self.params.safe
    }

    fn decide(&mut self, obs: &Observation) -> Decision {
        let mut events = Vec::new();
        let r = Reading::sanitise(obs, &mut events);
        let shift = self.watch.update(r.entropy, obs.dt, self.params.entropy_threshold);
        let mut probe = None;
        let mut target = self.current;
        if !matches!(self.state, State::Holding) && self.guard.check_blind(&r, obs.dt, self.params.grace).is_some() {
            let trigger = Trigger::SensorFault { field: "sensors" };
            events.push(ControlEvent::SafetyFallback { trigger });
            self.current = self.params.safe;
            self.phase = Phase::Fallback;
            self.state = State::Holding;
            self.watch = EntropyWatch::new(self.params.measure, self.params.settle, Bits(0.0));
            return Decision { target: self.current, phase: self.phase, probe: None, events };
        }
        match &mut self.state {
            State::Holding => {
                if let Some(trigger) = self.guard.check(&r, obs.dt, self.params.throughput_min, self.params.grace) {
                    events.push(ControlEvent::SafetyFallback { trigger });
                    self.current = self.params.safe;
                    target = self.current;
                    self.start_climb(trigger, &mut events);
                } else if let Some((from, to)) = shift {
                    self.start_climb(Trigger::EntropyShift { from, to }, &mut events);
                }
            }
            State::MeasureCurrent(meter) => {
                if let Some(m) = meter.feed(&r, obs.dt) {
                    self.probes += 1;
                    let feasible = self.feasible(&m);
                    let e = if feasible { m.j_per_m } else { JoulesPerMetre(f64::INFINITY) };
                    self.best = (self.current, e);
                    self.current_throughput = m.throughput;
                    probe = Some(Probe { cell: self.current, measurement: m, feasible, accepted: feasible });
                    target = self.begin_neighbours();
                }
            }
            State::Neighbour { neighbours, next, meter, uphill } => {
                target = neighbours[*next];
                if let Some(m) = meter.feed(&r, obs.dt) {
                    self.probes += 1;
                    let cell = neighbours[*next];
                    let feasible = m.throughput >= self.params.throughput_min && m.j_per_m.0.is_finite();
                    let accepted = feasible && m.j_per_m.0 < self.best.1.0 - self.params.energy_threshold.0;
                    if accepted {
                        self.best = (cell, m.j_per_m);
                        self.current_throughput = m.throughput;
                    }
                    if uphill.is_none_or(|(_, t)| m.throughput > t) {
                        *uphill = Some((cell, m.throughput));
                    }
                    probe = Some(Probe { cell, measurement: m, feasible, accepted });
                    *next += 1;
                    let uphill = *uphill;
                    if *next < neighbours.len() {
                        target = neighbours[*next];
                        *meter = Meter::new(target, self.grid.speed(target), self.params.settle, self.params.measure)
                            .abort_below(self.params.throughput_min);
                    } else if self.best.0 != self.current {
                        self.current = self.best.0;
                        target = self.begin_neighbours();
                    } else if self.best.1.0.is_finite() {
                        target = self.current;
                        self.watch.rebase();
                        self.guard.reset();
                        self.phase = Phase::Converged;
                        self.state = State::Holding;
                        events.push(ControlEvent::Converged {
                            cell: self.current,
                            j_per_m: self.best.1,
                            probes: self.probes,
                        });
                    } else {
                        target = self.off_the_slope(uphill, &mut events);
                    }
                }
            }
        }
        Decision { target, phase: self.phase, probe, events }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testkit::{Surface, drive, params};

    #[test]
    fn climbs_to_the_optimum_of_a_single_minimum_surface() {
        let s = Surface::bowl(Cell::new(5, 6));
        let grid = s.grid();
        let mut c = Paper::new(grid.clone(), params(&grid, ControllerKind::Paper));
        let run = drive(&mut c, &s, 4000);
        assert_eq!(run.final_cell, Cell::new(5, 6), "{run:?}");
        assert!(run.converged, "{run:?}");
    }

    #[test]
    fn never_accepts_an_infeasible_cell() {
        let s = Surface::frontier(0.8);
        let grid = s.grid();
        let mut c = Paper::new(grid.clone(), params(&grid, ControllerKind::Paper));
        let run = drive(&mut c, &s, 6000);
        assert!(run.accepted.iter().all(|&cell| s.feasible(cell)), "{run:?}");
        assert!(s.feasible(run.final_cell), "{run:?}");
        // An infeasible neighbour costs the tick that may carry the last cell and the lossy one.
        let infeasible_probes = run.probed.iter().filter(|&&c| !s.feasible(c)).count() as u32;
        assert!(infeasible_probes > 0, "the frontier is in reach: {run:?}");
        assert!(run.applied_infeasible_ticks <= 2 * infeasible_probes, "{run:?}");
    }

    #[test]
    fn starting_off_the_plateau_climbs_the_throughput_and_never_holds_a_lossy_cell() {
        // (load, safe cell): low frequency and high speed lose events, and so does every neighbour.
        for (load, safe) in [(1.0, Cell::new(2, 12)), (1.6, Cell::new(0, 9)), (0.7, Cell::new(1, 11))] {
            let s = Surface::frontier(load);
            let grid = s.grid();
            assert!(!s.feasible(safe) && grid.neighbours(safe).iter().all(|&c| !s.feasible(c)), "{load}");
            let p = ControlParams { safe, ..params(&grid, ControllerKind::Paper) };
            let mut c = Paper::new(grid.clone(), p);
            let run = drive(&mut c, &s, 8000);
            assert!(run.converged, "load {load}: {run:?}");
            assert!(s.feasible(run.final_cell), "load {load}: {run:?}");
        }
    }
}
