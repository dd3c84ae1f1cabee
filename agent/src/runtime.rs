//! The loop that owns the clock: read sensors, ask the controller, actuate, report.
//!
//! [`Agent::step`] is one tick and knows nothing of time; the caller decides whether ticks follow a
//! simulated clock (benchmarks: a 100 m mission in milliseconds) or the wall clock (`service::run`).
//! The controller cannot tell the difference.

use crate::control::{Cell, ControlEvent, Controller, Decision, Observation, Probe};
use crate::plant::{Plant, PlantError};
use std::time::{Duration, Instant};

/// What one tick did.
#[derive(Debug, Clone)]
pub struct TickReport {
    /// The readings the controller saw.
    pub observation: Observation,
    /// What it decided.
    pub decision: Decision,
    /// The configuration in force after actuation.
    pub applied: Cell,
    /// Whether actuation changed the configuration this tick.
    pub changed: bool,
    /// A knob that refused the controller's choice.
    pub actuation_error: Option<String>,
    /// Wall time the controller's decision took.
    pub decide_time: Duration,
}

impl TickReport {
    /// The probe finished this tick, if any.
    pub fn probe(&self) -> Option<&Probe> {
        self.decision.probe.as_ref()
    }

    /// The controller's events this tick.
    pub fn events(&self) -> &[ControlEvent] {
        &self.decision.events
    }
}

/// One robot's control loop.
pub struct Agent<P: Plant> {
    plant: P,
    controller: Box<dyn Controller>,
    tick: Duration,
    applied: Cell,
    target: Cell,
    deferred_for: Duration,
    /// Slowing down for a busier scene: the slowest level is commanded until the speed is down.
    braking: bool,
}

impl<P: Plant> std::fmt::Debug for Agent<P> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Agent")
            .field("controller", &self.controller.kind())
            .field("applied", &self.applied)
            .field("target", &self.target)
            .finish()
    }
}

/// Longest a frequency drop waits for the robot to slow down.
const MAX_DEFER: Duration = Duration::from_secs(1);

impl<P: Plant> Agent<P> {
    /// Applies the controller's initial configuration to `plant`.
    pub fn new(mut plant: P, controller: Box<dyn Controller>, tick: Duration) -> Result<Self, PlantError> {
        let initial = controller.initial();
        plant.apply(initial)?;
        Ok(Self {
            plant,
            controller,
            tick,
            applied: initial,
            target: initial,
            deferred_for: Duration::ZERO,
            braking: false,
        })
    }

    /// The robot.
    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// The robot, mutably (for configuration changes by the caller).
    pub fn plant_mut(&mut self) -> &mut P {
        &mut self.plant
    }

    /// The controller.
    pub fn controller(&self) -> &dyn Controller {
        self.controller.as_ref()
    }

    /// Replaces the controller (a new configuration); its initial cell is applied at once.
    pub fn replace_controller(&mut self, controller: Box<dyn Controller>) -> Result<(), PlantError> {
        let initial = controller.initial();
        self.plant.apply(initial)?;
        self.controller = controller;
        self.applied = initial;
        self.target = initial;
        Ok(())
    }

    /// The configuration in force.
    pub fn applied(&self) -> Cell {
        self.applied
    }

    /// The tick length.
    pub fn tick(&self) -> Duration {
        self.tick
    }

    /// One tick: let time pass, observe, decide, actuate.
    pub fn step(&mut self) -> TickReport {
        self.plant.advance(self.tick);
        let mut observation = self.plant.observe(self.tick);
        observation.cell = self.applied;
        let started = Instant::now();
        let decision = self.controller.decide(&observation);
        let decide_time = started.elapsed();
        self.target = decision.target;
        let before = self.applied;
        let actuation_error = self.actuate(&observation).err().map(|e| e.to_string());
        TickReport {
            observation,
            decision,
            applied: self.applied,
            changed: self.applied != before,
            actuation_error,
            decide_time,
        }
    }

    /// Moves towards the target. Lowering both frequency and speed at once would leave the robot
    /// fast on a slow CPU while the motors lag, so then the speed goes first and the frequency
    /// follows once the measured speed has come down (or after [`MAX_DEFER`]). Raising the
    /// frequency while slowing down (a busier scene) brakes, for the same reason: the slowest level
    /// on the maximum frequency until the speed is down.
    fn actuate(&mut self, obs: &Observation) -> Result<(), PlantError> {
        let t = self.target;
        if t == self.applied {
            self.deferred_for = Duration::ZERO;
            return Ok(());
        }
        let target_speed = self.plant.grid().speed(t).0;
        let decelerating = obs.speed.is_some_and(|v| v.0 > target_speed * 1.02);
        // A busier scene (a higher frequency for a lower speed): every tick still too fast loses
        // events, so the slowest level is commanded until the speed is down, then the target's.
        if t.freq > self.applied.freq && decelerating {
            self.braking = true;
        }
        self.braking &= decelerating && self.deferred_for < MAX_DEFER;
        let level = if self.braking { 0 } else { t.level };
        if level != self.applied.level {
            self.plant.set_level(level)?;
            self.applied.level = level;
        }
        if t.freq != self.applied.freq {
            let slowing = t.freq < self.applied.freq;
            // A higher frequency chosen for a lower speed is too low for the speed the robot still
            // has: the maximum carries it until it has slowed, then the drop below waits as usual.
            let max = self.plant.grid().max_freq();
            if !slowing && decelerating && self.deferred_for < MAX_DEFER && self.applied.freq != max {
                self.plant.set_frequency(max)?;
                self.applied.freq = max;
                self.deferred_for += self.tick;
                return Ok(());
            }
            let slow_enough = obs.speed.is_none_or(|v| v.0.is_nan() || v.0 <= target_speed * 1.02);
            if slowing && !slow_enough && self.deferred_for < MAX_DEFER {
                self.deferred_for += self.tick;
                return Ok(());
            }
            self.plant.set_frequency(t.freq)?;
            self.applied.freq = t.freq;
        }
        self.deferred_for = Duration::ZERO;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{ControllerKind, Decision, Phase};
    use crate::plant::Plant;
    use crate::plant::sim::{Profile, SimRobot, builtin_environments};
    use proto::params::ControlParams;

    /// Goes to `first`, then after `switch_after` ticks to `second`.
    struct Script {
        first: Cell,
        second: Cell,
        switch_after: u32,
        ticks: u32,
    }

    impl Controller for Script {
        fn kind(&self) -> ControllerKind {
            ControllerKind::Hs
        }
        fn initial(&self) -> Cell {
            self.first
        }
        fn decide(&mut self, _: &Observation) -> Decision {
            self.ticks += 1;
            let target = if self.ticks > self.switch_after { self.second } else { self.first };
            Decision::hold(target, Phase::Fixed)
        }
    }

    fn agent(first: Cell, second: Cell) -> Agent<SimRobot> {
        let p = Profile::tx2();
        let app = p.app("corners").expect("app").clone();
        let robot = SimRobot::new(p, app, builtin_environments()[0].clone(), 1, false);
        let script = Script { first, second, switch_after: 20, ticks: 0 };
        Agent::new(robot, Box::new(script), Duration::from_millis(100)).expect("applies")
    }

    #[test]
    fn lowering_speed_and_frequency_together_slows_down_first() {
        // At 0.4 m/s frequency 3 would lose events; at 0.2 m/s it keeps up.
        let mut a = agent(Cell::new(11, 5), Cell::new(3, 2));
        let mut order = Vec::new();
        for _ in 0..40 {
            let r = a.step();
            if r.changed {
                order.push(r.applied);
            }
            assert!(a.plant().truth().throughput >= 1.0, "no event lost on the way down: {r:?}");
        }
        assert_eq!(order, [Cell::new(11, 2), Cell::new(3, 2)]);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(48))]
        /// The control core cannot fail: every controller, under any configuration the protocol
        /// accepts, drives the simulated robot for two simulated minutes without a panic and only
        /// ever onto the grid. (The API fuzzer once found `measure_ms` above 8 s panicking it.)
        #[test]
        fn every_accepted_configuration_runs_without_a_panic(
            kind in proptest::sample::select(vec![
                ControllerKind::Paper, ControllerKind::Frontier, ControllerKind::Survey, ControllerKind::Ondemand,
            ]),
            // Where each of the table's parameters lies in its range: a new one is drawn by itself.
            ranges in proptest::collection::vec(0.0f64..=1.0, proto::params::SCALARS.len()),
            safe in (0usize..12, 0usize..13),
            seed in 0u64..1000,
        ) {
            let p = Profile::tx2();
            let app = p.app("corners").expect("app").clone();
            let environments = builtin_environments();
            let environment = environments[seed as usize % environments.len()].clone();
            let robot = SimRobot::new(p, app, environment, seed, true);
            let grid = robot.grid().clone();
            let drawn = proto::params::scalars_at(&ranges).expect("the table's values are its types");
            let safe = Cell::new(safe.0.min(grid.max_freq()), safe.1.min(grid.max_level()));
            let params = ControlParams { safe, ..ControlParams::defaults(&grid, kind) }
                .with(&drawn, &grid)
                .expect("every value drawn lies in its range");
            let controller = crate::control::build(&params, &grid).expect("not the oracle");
            let mut a = Agent::new(robot, controller, Duration::from_millis(100)).expect("applies");
            for tick in 0..1200 {
                let r = a.step();
                proptest::prop_assert!(grid.contains(r.applied), "tick {}: {:?} is off the grid", tick, r.applied);
            }
        }
    }

    #[test]
    fn every_probe_measures_its_configuration_not_the_way_there() {
        // A slow speed loop (0.25 s) and the deferred frequency drops: a settle clock started at the
        // choice measured the way there (the optimum read 61.3 J/m against 54.4 true, and lost).
        for controller in [ControllerKind::Frontier, ControllerKind::Paper] {
            let mut p = Profile::tx2();
            p.motor.lag_s = 0.25;
            let app = p.app("corners").expect("app").clone();
            let env = builtin_environments()[1].clone();
            let params = ControlParams::defaults(&p.grid, controller);
            let c = crate::control::build(&params, &p.grid).expect("built");
            let robot = SimRobot::new(p.clone(), app.clone(), env.clone(), 1, false);
            let mut a = Agent::new(robot, c, Duration::from_millis(100)).expect("applies");
            let mut checked = 0;
            for _ in 0..3000 {
                let r = a.step();
                let Some(probe) = r.probe().filter(|p| p.feasible) else { continue };
                let epm = env.segments[0].events_per_metre;
                let (_, truth) = crate::plant::sim::physics::steady(&p, &app, probe.cell, epm);
                let measured = probe.measurement.j_per_m.0;
                assert!(
                    (measured / truth - 1.0).abs() < 0.01,
                    "{controller}: {:?} measured {measured:.3} J/m, true {truth:.3}",
                    probe.cell
                );
                checked += 1;
            }
            assert!(checked >= 3, "{controller}: {checked} feasible probes");
        }
    }

    #[test]
    fn raising_the_frequency_while_slowing_down_brakes_on_the_maximum_frequency() {
        // Frequency 8 keeps up at 0.2 m/s on the corners app but not at 0.6 m/s, where the robot
        // was (on frequency 3, which loses events there: a busier scene).
        let mut a = agent(Cell::new(3, 7), Cell::new(8, 2));
        let mut order = Vec::new();
        for tick in 0..40 {
            let r = a.step();
            if r.changed {
                order.push(r.applied);
            }
            if tick > 21 {
                assert!(a.plant().truth().throughput >= 1.0, "tick {tick}: no event lost once switched: {r:?}");
            }
        }
        // Braking on the slowest level and the maximum frequency, then the target.
        assert_eq!(order.first(), Some(&Cell::new(11, 0)), "{order:?}");
        assert_eq!(order.last(), Some(&Cell::new(8, 2)), "{order:?}");
        assert!(order.iter().all(|c| c.freq == 11 || *c == Cell::new(8, 2)), "{order:?}");
    }

    #[test]
    fn raising_both_applies_both_at_once() {
        let mut a = agent(Cell::new(6, 4), Cell::new(11, 8));
        let changes: Vec<_> = (0..40).map(|_| a.step()).filter(|r| r.changed).map(|r| r.applied).collect();
        assert_eq!(changes, [Cell::new(11, 8)]);
    }
}
