//! `frontier`: our controller. It uses what the physics gives away.
//!
//! - Capacity scales with frequency and the event rate with speed, and both are observed, so every
//!   configuration's throughput is predicted before it is applied ([`CapacityModel`]); a probe
//!   predicted to lose events is never tried.
//! - For a given speed the cheapest feasible configuration is the lowest feasible frequency, so the
//!   optimum lies on the frontier of the feasible plateau, and along the frontier J/m has a single
//!   minimum (the paper's observation). The search is a walk along the frontier by speed level, not a
//!   climb over the whole grid.
//! - Capacity belongs to the app and the CPU, not to the scene, so what was learned survives an
//!   environment change: a retune only re-estimates events per metre.
//! - The best configuration seen for a similar entropy is a warm start, verified by one measurement.
//! - Readings are noisy: a move needs an improvement above `energy_threshold`, and a measured
//!   infeasible cell corrects the model instead of being retried.

use super::density::{EventDensity, MARGIN_FLOOR};
use super::{
    CapacityModel, Cell, ControlEvent, ControlParams, Controller, ControllerKind, Decision, EntropyWatch, Grid, Guard,
    Measurement, Meter, Observation, Phase, Probe, Reading, Trigger,
};
use crate::units::{Bits, JoulesPerMetre};
use std::time::Duration;

/// A cell one frequency step under the frontier is worth one probe if predicted this close to feasible.
const REFINE_WINDOW: f64 = 0.10;
/// A warm start is kept if it measures within this fraction of its remembered J/m.
const WARM_TOLERANCE: f64 = 0.03;
/// Consecutive lossy ticks that make a held configuration retune.
const LOSS_TICKS: u32 = 1;
/// Remembered optima.
const MEMORY: usize = 16;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Direction {
    Up,
    Down,
}

#[derive(Debug)]
struct Search {
    trigger: Trigger,
    measured: Vec<(Cell, Measurement, bool)>,
    position: Option<usize>,
    direction: Option<Direction>,
    warm: Option<(Cell, Measurement)>,
    refined: bool,
    probes: u32,
}

impl Search {
    /// The cheapest feasible configuration measured so far.
    fn best(&self) -> Option<(Cell, JoulesPerMetre)> {
        self.measured
            .iter()
            .filter(|(_, _, f)| *f)
            .min_by(|a, b| a.1.j_per_m.0.total_cmp(&b.1.j_per_m.0))
            .map(|(c, m, _)| (*c, m.j_per_m))
    }
}

#[derive(Debug)]
enum State {
    /// Waiting for a valid reading before the first search.
    Starting(Meter),
    Measuring {
        cell: Cell,
        meter: Meter,
    },
    /// Holding a configuration; until `arriving` reports, the robot is still on its way there.
    Holding {
        arriving: Option<Meter>,
    },
    /// The entropy moved while holding: measuring the held configuration again, to tell a new scene
    /// (its events per metre moved) from noise or an entropy that does not track the load.
    Verifying {
        meter: Meter,
        from: Bits,
        to: Bits,
    },
}

#[derive(Debug, Clone, Copy)]
struct Memory {
    entropy: Bits,
    cell: Cell,
    /// What the optimum measured: its J/m and the scene's events per metre.
    measurement: Measurement,
}

/// Our model-guided frontier walker.
#[derive(Debug)]
pub struct Frontier {
    grid: Grid,
    params: ControlParams,
    watch: EntropyWatch,
    guard: Guard,
    capacity: CapacityModel,
    density: EventDensity,
    memory: Vec<Memory>,
    state: State,
    search: Option<Search>,
    applied: Cell,
    phase: Phase,
    lossy_ticks: u32,
    /// The configuration converged on and its last measurement.
    held: Option<(Cell, Measurement)>,
}

impl Frontier {
    /// A frontier controller on `grid`, starting on the safe values.
    pub fn new(grid: Grid, params: ControlParams) -> Self {
        let watch = EntropyWatch::new(params.measure, params.settle, Bits(0.0));
        let capacity = CapacityModel::new(&grid);
        let safe = params.safe;
        let meter = Meter::new(safe, grid.speed(safe), params.settle, params.measure);
        Self {
            grid,
            params,
            watch,
            guard: Guard::default(),
            capacity,
            density: EventDensity::default(),
            memory: Vec::new(),
            state: State::Starting(meter),
            search: None,
            applied: safe,
            phase: Phase::Starting,
            lossy_ticks: 0,
            held: None,
        }
    }

    /// A meter for a probe: it stops at the first lossy tick.
    fn meter_for(&self, cell: Cell) -> Meter {
        self.meter(cell).abort_below(self.params.throughput_min)
    }

    fn meter(&self, cell: Cell) -> Meter {
        Meter::new(cell, self.grid.speed(cell), self.params.settle, self.params.measure)
    }

    fn feasible(&self, m: &Measurement) -> bool {
        m.throughput >= self.params.throughput_min - 1e-9 && m.j_per_m.0.is_finite()
    }

    /// Events per second a cell must handle, with the margin.
    fn need(&self, cell: Cell, epm: f64) -> f64 {
        epm * self.grid.speed(cell).0 * self.params.throughput_min * (1.0 + self.density.margin())
    }

    fn predicted_feasible(&self, cell: Cell) -> Option<bool> {
        let epm = self.density.value?;
        let cap = self.capacity.capacity(cell.freq)?;
        Some(cap >= self.need(cell, epm))
    }

    /// The frontier: per motor level, the lowest frequency measured or predicted feasible.
    fn frontier(&self, s: &Search) -> Vec<Option<Cell>> {
        (0..self.grid.speeds.len())
            .map(|level| {
                (0..self.grid.freqs.len()).map(|freq| Cell::new(freq, level)).find(|&c| {
                    match s.measured.iter().find(|(m, _, _)| *m == c) {
                        Some((_, _, feasible)) => *feasible,
                        // Unknown physics: every cell is worth a measurement.
                        None => self.predicted_feasible(c).unwrap_or(true),
                    }
                })
            })
            .collect()
    }

    fn measured_j(s: &Search, c: Cell) -> Option<Option<JoulesPerMetre>> {
        s.measured.iter().find(|(m, _, _)| *m == c).map(|(_, m, f)| f.then_some(m.j_per_m))
    }

    fn start_search(&mut self, trigger: Trigger, events: &mut Vec<ControlEvent>) -> Cell {
        self.open_search(trigger, events);
        self.next_step(events)
    }

    fn open_search(&mut self, trigger: Trigger, events: &mut Vec<ControlEvent>) {
        match trigger {
            Trigger::Start => {}
            // The lossy ticks that triggered are the only ones known to be on the new path.
            Trigger::ThroughputLoss { .. } => self.density.refresh(LOSS_TICKS as usize),
            _ => self.density.refresh(5),
        }
        events.push(ControlEvent::RetuneStarted { trigger });
        self.watch.rebase();
        let entropy = self.watch.recent();
        let warm = entropy.and_then(|h| {
            self.memory
                .iter()
                .filter(|m| (m.entropy.0 - h.0).abs() <= self.params.entropy_threshold.0)
                .min_by(|a, b| (a.entropy.0 - h.0).abs().total_cmp(&(b.entropy.0 - h.0).abs()))
                .map(|m| (m.cell, m.measurement))
        });
        // After a loss the walk starts at the current speed (or the fastest feasible below it):
        // raising the frequency takes effect at once, slowing down only as fast as the motors do.
        let position = matches!(trigger, Trigger::ThroughputLoss { .. }).then_some(self.applied.level);
        self.search =
            Some(Search { trigger, measured: Vec::new(), position, direction: None, warm, refined: false, probes: 0 });
        self.phase = Phase::Searching;
    }

    /// Chooses what to measure next, or converges. Returns the cell to apply.
    fn next_step(&mut self, events: &mut Vec<ControlEvent>) -> Cell {
        let Some(mut s) = self.search.take() else { return self.applied };
        let step = self.plan(&mut s, events);
        let cell = match step {
            Some(cell) => {
                self.state = State::Measuring { cell, meter: self.meter_for(cell) };
                cell
            }
            None => {
                match s.best() {
                    Some((cell, j)) => {
                        events.push(ControlEvent::Converged { cell, j_per_m: j, probes: s.probes });
                        self.held = s.measured.iter().rev().find(|(c, _, _)| *c == cell).map(|(c, m, _)| (*c, *m));
                        if let (Some(entropy), Some((_, measurement))) = (self.watch.recent(), self.held) {
                            self.remember(Memory { entropy, cell, measurement });
                        }
                        self.watch.rebase();
                        self.guard.reset();
                        self.lossy_ticks = 0;
                        self.phase = Phase::Converged;
                        let arriving = Meter::new(cell, self.grid.speed(cell), self.params.settle, Duration::ZERO);
                        self.state = State::Holding { arriving: Some(arriving) };
                        cell
                    }
                    None => {
                        // Nothing measured feasible: the safe values, and the guard takes it from there.
                        let trigger = s.trigger;
                        events.push(ControlEvent::SafetyFallback { trigger });
                        self.phase = Phase::Fallback;
                        self.state = State::Holding { arriving: None };
                        self.params.safe
                    }
                }
            }
        };
        self.search = Some(s);
        cell
    }

    fn plan(&self, s: &mut Search, events: &mut Vec<ControlEvent>) -> Option<Cell> {
        if let Some((cell, remembered)) = s.warm {
            let now = s.measured.iter().find(|(c, _, feasible)| *c == cell && *feasible).map(|(_, m, _)| m);
            match Self::measured_j(s, cell) {
                None if self.predicted_feasible(cell).unwrap_or(true) => return Some(cell),
                // The same cost in the same scene: entropy alone may match another scene.
                Some(Some(j))
                    if j.0 <= remembered.j_per_m.0 * (1.0 + WARM_TOLERANCE) + self.params.energy_threshold.0
                        && now.is_some_and(|m| self.density.same_scene(&remembered, m)) =>
                {
                    return None;
                }
                _ => {
                    s.warm = None;
                    s.position = Some(cell.level);
                }
            }
        }
        let front = self.frontier(s);
        let levels: Vec<usize> = (0..front.len()).filter(|&l| front[l].is_some()).collect();
        let (&lowest, &highest) = (levels.first()?, levels.last()?);
        let mut p = s.position.unwrap_or((lowest + highest) / 2).clamp(lowest, highest);
        if front[p].is_none() {
            p = levels.iter().copied().filter(|&l| l <= p).max().unwrap_or(lowest);
        }
        s.position = Some(p);
        let eth = self.params.energy_threshold.0;
        loop {
            let here = front[p]?;
            let j_here = match Self::measured_j(s, here) {
                None => return Some(here),
                Some(j) => j.unwrap_or(JoulesPerMetre(f64::INFINITY)).0,
            };
            let step = |d: Direction| -> Option<usize> {
                let next = match d {
                    Direction::Up => p.checked_add(1)?,
                    Direction::Down => p.checked_sub(1)?,
                };
                front.get(next).copied().flatten().map(|_| next)
            };
            let order: &[Direction] = match s.direction {
                None => &[Direction::Up, Direction::Down],
                Some(Direction::Up) => &[Direction::Up],
                Some(Direction::Down) => &[Direction::Down],
            };
            let mut moved = false;
            for &d in order {
                let Some(next) = step(d) else { continue };
                let cell = front[next]?;
                match Self::measured_j(s, cell) {
                    None => return Some(cell),
                    Some(Some(j)) if j.0 < j_here - eth => {
                        p = next;
                        s.position = Some(p);
                        s.direction = Some(d);
                        moved = true;
                        break;
                    }
                    _ => {}
                }
            }
            if !moved {
                break;
            }
        }
        // One step under the frontier, if the model is unsure (it extrapolates capacity).
        if !s.refined {
            s.refined = true;
            let here = front[p]?;
            if here.freq > 0 {
                let below = Cell::new(here.freq - 1, here.level);
                let close = match (self.density.value, self.capacity.capacity(below.freq)) {
                    // Interpolated capacity is exact for noiseless readings; under noise the
                    // margin may hide a feasible cell, and a lossy probe ends at once.
                    (Some(epm), Some(cap))
                        if !self.capacity.is_bracketed(below.freq) || self.density.margin() > 2.0 * MARGIN_FLOOR =>
                    {
                        cap >= self.need(below, epm) * (1.0 - REFINE_WINDOW)
                    }
                    _ => false,
                };
                if close && Self::measured_j(s, below).is_none() {
                    return Some(below);
                } else if !close {
                    events.push(ControlEvent::SkippedInfeasible { cell: below });
                }
            }
        }
        None
    }

    fn remember(&mut self, m: Memory) {
        let near = self.params.entropy_threshold.0 / 2.0;
        self.memory.retain(|old| (old.entropy.0 - m.entropy.0).abs() > near);
        if self.memory.len() == MEMORY {
            self.memory.remove(0);
        }
        self.memory.push(m);
    }
}

impl Controller for Frontier {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Frontier
    }

    fn initial(&self) -> Cell {
        self.params.safe
    }

    fn decide(&mut self, obs: &Observation) -> Decision {
        let mut events = Vec::new();
        let r = Reading::sanitise(obs, &mut events);
        let shift = self.watch.update(r.entropy, obs.dt, self.params.entropy_threshold);
        self.density.update(&r);
        let mut probe = None;
        let mut target = self.applied;
        match &mut self.state {
            State::Starting(meter) => {
                if let Some(m) = meter.feed(&r, obs.dt) {
                    // The safe values measured: the first facts of the model.
                    let cell = self.applied;
                    self.capacity.learn(cell.freq, &m);
                    self.density.set(&m);
                    let feasible = self.feasible(&m);
                    self.open_search(Trigger::Start, &mut events);
                    if let Some(s) = &mut self.search {
                        s.measured.push((cell, m, feasible));
                        s.probes += 1;
                    }
                    target = self.next_step(&mut events);
                    probe = Some(Probe { cell, measurement: m, feasible, accepted: feasible && target == cell });
                }
            }
            State::Measuring { .. } if self.guard.check_blind(&r, obs.dt, self.params.grace).is_some() => {
                let trigger = Trigger::SensorFault { field: "sensors" };
                events.push(ControlEvent::SafetyFallback { trigger });
                self.search = None;
                self.applied = self.params.safe;
                self.phase = Phase::Fallback;
                self.state = State::Starting(self.meter(self.params.safe));
                target = self.applied;
            }
            State::Measuring { cell, meter } => {
                let cell = *cell;
                target = cell;
                if let Some(m) = meter.feed(&r, obs.dt) {
                    self.capacity.learn(cell.freq, &m);
                    self.density.set(&m);
                    let feasible = self.feasible(&m);
                    let mut accepted = false;
                    if let Some(s) = &mut self.search {
                        let best = s.best().map_or(f64::INFINITY, |(_, j)| j.0);
                        accepted = feasible && m.j_per_m.0 < best - self.params.energy_threshold.0;
                        s.measured.push((cell, m, feasible));
                        s.probes += 1;
                    }
                    target = self.next_step(&mut events);
                    probe = Some(Probe { cell, measurement: m, feasible, accepted });
                }
            }
            State::Verifying { .. } if self.guard.check_blind(&r, obs.dt, self.params.grace).is_some() => {
                let trigger = Trigger::SensorFault { field: "sensors" };
                events.push(ControlEvent::SafetyFallback { trigger });
                self.applied = self.params.safe;
                self.phase = Phase::Fallback;
                self.state = State::Starting(self.meter(self.params.safe));
                target = self.applied;
            }
            State::Verifying { meter, from, to } => {
                let (from, to) = (*from, *to);
                if let Some(m) = meter.feed(&r, obs.dt) {
                    let cell = self.applied;
                    let feasible = self.feasible(&m);
                    let same_scene = self.held.is_some_and(|(_, before)| self.density.same_scene(&before, &m));
                    self.capacity.learn(cell.freq, &m);
                    if feasible && same_scene {
                        // Same load: the entropy moved without the scene; tuned for the new reading.
                        self.watch.rebase();
                        self.held = Some((cell, m));
                        self.state = State::Holding { arriving: None };
                    } else {
                        self.open_search(Trigger::EntropyShift { from, to }, &mut events);
                        self.density.set(&m);
                        if let Some(s) = &mut self.search {
                            s.measured.push((cell, m, feasible));
                            s.probes += 1;
                        }
                        target = self.next_step(&mut events);
                    }
                    probe = Some(Probe { cell, measurement: m, feasible, accepted: feasible && same_scene });
                }
            }
            State::Holding { arriving } => {
                // Events lost on the way to the configuration (the motors lag, the frequency drops
                // when the speed is within 2 %) are not the configuration's: they do not retune.
                if arriving.as_mut().is_some_and(|m| m.feed(&r, obs.dt).is_some()) {
                    *arriving = None;
                }
                let settled = arriving.is_none();
                let lossy = settled && r.throughput.is_some_and(|t| t < self.params.throughput_min - 1e-9);
                self.lossy_ticks = if lossy { self.lossy_ticks + 1 } else { 0 };
                if let Some(trigger) = self.guard.check(&r, obs.dt, self.params.throughput_min, self.params.grace) {
                    events.push(ControlEvent::SafetyFallback { trigger });
                    self.applied = self.params.safe;
                    self.phase = Phase::Fallback;
                    self.state = State::Starting(self.meter(self.params.safe));
                    target = self.applied;
                } else if let Some((from, to)) = shift {
                    if self.held.is_some_and(|(cell, _)| cell == self.applied) && self.phase == Phase::Converged {
                        self.state = State::Verifying { meter: self.meter_for(self.applied), from, to };
                    } else {
                        target = self.start_search(Trigger::EntropyShift { from, to }, &mut events);
                    }
                } else if self.lossy_ticks >= LOSS_TICKS && self.phase == Phase::Converged {
                    let throughput = r.throughput.unwrap_or(0.0);
                    target = self.start_search(Trigger::ThroughputLoss { throughput }, &mut events);
                }
            }
        }
        self.applied = target;
        Decision { target, phase: self.phase, probe, events }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testkit::{Surface, drive, drive_more, params};

    #[test]
    fn converges_to_the_exhaustive_optimum_on_synthetic_frontiers() {
        // Loads from light to heavy move the optimum along the frontier.
        for load in [0.4, 0.7, 1.0, 1.3, 1.6] {
            let s = Surface::frontier(load);
            let grid = s.grid();
            let mut c = Frontier::new(grid.clone(), params(&grid, ControllerKind::Frontier));
            let run = drive(&mut c, &s, 3000);
            let opt = s.optimum();
            let ratio = s.j_per_m(run.final_cell) / s.j_per_m(opt);
            assert!(run.converged, "load {load}: {run:?}");
            assert!(ratio <= 1.01, "load {load}: {:?} vs optimum {opt:?}, ratio {ratio}", run.final_cell);
            assert_eq!(run.applied_infeasible_ticks, 0, "load {load}: {run:?}");
            assert!(run.probed.iter().all(|&p| s.feasible(p)), "load {load} probed infeasible: {run:?}");
        }
    }

    #[test]
    fn converges_on_a_bowl_without_a_frontier() {
        let s = Surface::bowl(Cell::new(4, 7));
        let grid = s.grid();
        let mut c = Frontier::new(grid.clone(), params(&grid, ControllerKind::Frontier));
        let run = drive(&mut c, &s, 4000);
        // With everything feasible the frontier is the lowest frequency row; the walk finds its best.
        assert!(run.converged);
        assert_eq!(run.final_cell.freq, 0);
        assert_eq!(run.final_cell.level, 7);
    }

    #[test]
    fn retunes_when_entropy_moves_more_than_the_threshold_and_the_load_moved_with_it() {
        // (entropy step, events per metre factor, probes after the step, expect a retune)
        let table = [
            (0.1, 1.0, 0, false),
            (0.2, 1.0, 0, false),
            // The entropy moved but the load did not: one measurement of the held cell says so.
            (0.4, 1.0, 1, false),
            (-0.6, 1.0, 1, false),
            (0.4, 0.8, 2, true),
            (-0.6, 0.6, 2, true),
        ];
        for (step, factor, probes, expect) in table {
            let mut s = Surface::frontier(1.0);
            let grid = s.grid();
            let mut c = Frontier::new(grid.clone(), params(&grid, ControllerKind::Frontier));
            let mut run = drive(&mut c, &s, 2000);
            assert_eq!(run.retunes, 1);
            let (held, before) = (run.final_cell, run.probed.len());
            s.entropy += step;
            s.epm *= factor;
            drive_more(&mut c, &s, 500, &mut run);
            assert_eq!(run.retunes == 2, expect, "step {step} x{factor}: {run:?}");
            assert!(run.converged);
            assert_eq!(run.final_cell == held, !expect, "step {step} x{factor}: {run:?}");
            assert!(run.probed.len() - before >= probes, "step {step} x{factor}: {run:?}");
            if !expect {
                assert_eq!(run.probed.len() - before, probes, "step {step} x{factor}: {run:?}");
            }
        }
    }

    #[test]
    fn an_environment_change_moves_to_the_new_optimum_and_warm_starts_on_return() {
        let mut s = Surface::frontier(0.7);
        let grid = s.grid();
        let mut c = Frontier::new(grid.clone(), params(&grid, ControllerKind::Frontier));
        let mut run = drive(&mut c, &s, 2000);
        let first = run.final_cell;
        let first_probes = run.probed.len();
        s = Surface { entropy: 7.4, ..Surface::frontier(1.6) };
        drive_more(&mut c, &s, 2000, &mut run);
        assert_eq!(run.final_cell, s.optimum(), "{run:?}");
        s = Surface::frontier(0.7);
        let before = run.probed.len();
        drive_more(&mut c, &s, 2000, &mut run);
        assert_eq!(run.final_cell, first);
        // The held cell's check (the load moved), then the warm start.
        assert_eq!(run.probed.len() - before, 2, "a return costs two probes, the first search {first_probes}");
    }

    #[test]
    fn odd_readings_do_not_panic_and_a_silent_sensor_falls_back_to_safe_values() {
        let s = Surface::frontier(1.0);
        let grid = s.grid();
        let p = params(&grid, ControllerKind::Frontier);
        let mut c = Frontier::new(grid.clone(), p.clone());
        let mut run = drive(&mut c, &s, 2000);
        let mut fell_back = false;
        for i in 0..100 {
            let mut obs = s.observe(run.final_cell);
            obs.cpu_power = Some(crate::units::Watts(f64::NAN));
            obs.speed = if i % 2 == 0 { Some(crate::units::MetresPerSecond(0.0)) } else { None };
            obs.throughput = None;
            let d = c.decide(&obs);
            fell_back |= d.events.iter().any(|e| matches!(e, ControlEvent::SafetyFallback { .. }));
            run.final_cell = d.target;
        }
        assert!(fell_back);
        assert_eq!(run.final_cell, p.safe);
        // Readings come back: the controller tunes again.
        drive_more(&mut c, &s, 2000, &mut run);
        assert!(run.converged);
    }
}
