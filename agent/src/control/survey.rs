//! `survey`: measure every cell of the grid once, in a serpentine order (neighbouring cells in turn,
//! so the motors never jump), to fill the energy surface on an operator's request. Cells that lose
//! events are measured too (that is what the surface shows), each for one window only.

use super::{
    Cell, ControlEvent, Controller, ControllerKind, Decision, Grid, Meter, Observation, Phase, Probe, Reading,
};
use std::time::Duration;

/// Sweeps the grid, then holds the safe cell and reports `Phase::Converged`.
#[derive(Debug)]
pub struct Survey {
    grid: Grid,
    order: Vec<Cell>,
    next: usize,
    meter: Meter,
    settle: Duration,
    window: Duration,
    throughput_min: f64,
    done_at: Cell,
}

impl Survey {
    /// A survey of `grid`, ending on `safe`.
    pub fn new(grid: &Grid, settle: Duration, window: Duration, throughput_min: f64, safe: Cell) -> Self {
        let mut order = Vec::with_capacity(grid.freqs.len() * grid.speeds.len());
        // Highest frequency first (the safe side), slow to fast and back on each row.
        for (row, freq) in (0..grid.freqs.len()).rev().enumerate() {
            let levels: Vec<usize> =
                if row % 2 == 0 { (0..grid.speeds.len()).collect() } else { (0..grid.speeds.len()).rev().collect() };
            order.extend(levels.into_iter().map(|l| Cell::new(freq, l)));
        }
        let first = order.first().copied().unwrap_or(safe);
        let meter = Meter::new(first, grid.speed(first), settle, window);
        Self { grid: grid.clone(), order, next: 0, meter, settle, window, throughput_min, done_at: safe }
    }

    /// Cells measured so far and in all.
    pub fn progress(&self) -> (usize, usize) {
        (self.next, self.order.len())
    }
}

impl Controller for Survey {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Survey
    }

    fn initial(&self) -> Cell {
        self.order.first().copied().unwrap_or(self.done_at)
    }

    fn decide(&mut self, obs: &Observation) -> Decision {
        let mut events = Vec::new();
        let r = Reading::sanitise(obs, &mut events);
        let Some(&cell) = self.order.get(self.next) else {
            return Decision { target: self.done_at, phase: Phase::Converged, probe: None, events };
        };
        let mut probe = None;
        let mut target = cell;
        if let Some(m) = self.meter.feed(&r, obs.dt) {
            let feasible = m.throughput >= self.throughput_min - 1e-9 && m.j_per_m.0.is_finite();
            probe = Some(Probe { cell, measurement: m, feasible, accepted: false });
            self.next += 1;
            events.push(ControlEvent::SurveyProgress { measured: self.next, total: self.order.len() });
            target = self.order.get(self.next).copied().unwrap_or(self.done_at);
            self.meter = Meter::new(target, self.grid.speed(target), self.settle, self.window);
        }
        let phase = if self.next >= self.order.len() { Phase::Converged } else { Phase::Searching };
        Decision { target, phase, probe, events }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testkit::{Surface, drive};

    #[test]
    fn visits_every_cell_once_moving_one_step_at_a_time() {
        let s = Surface::frontier(1.0);
        let grid = s.grid();
        let mut c = Survey::new(&grid, Duration::from_millis(300), Duration::from_millis(300), 1.0, Cell::new(11, 0));
        let run = drive(&mut c, &s, 10_000);
        let n = grid.freqs.len() * grid.speeds.len();
        assert_eq!(run.probed.len(), n);
        let mut unique = run.probed.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), n, "each cell once");
        for w in run.probed.windows(2) {
            let step = w[0].freq.abs_diff(w[1].freq) + w[0].level.abs_diff(w[1].level);
            assert_eq!(step, 1, "neighbours in turn: {w:?}");
        }
        assert!(run.converged);
        assert_eq!(run.final_cell, Cell::new(11, 0), "back on the safe cell");
    }
}
