//! Synthetic surfaces and a tiny driver for the controllers' unit tests.

use super::*;
use crate::units::{Bits, EventsPerSecond, Khz, Metres, MetresPerSecond, Watts};

pub const TICK: Duration = Duration::from_millis(100);

/// A 4 x 4 grid for parameter tests: 1000..4000 kHz, 0.1..0.4 m/s.
pub fn grid_4x4() -> Grid {
    Grid {
        freqs: vec![Khz(1000), Khz(2000), Khz(3000), Khz(4000)],
        speeds: (1..=4).map(|i| MetresPerSecond(f64::from(i) / 10.0)).collect(),
    }
}

/// Default parameters for `kind` on `grid`.
pub fn params(grid: &Grid, kind: ControllerKind) -> ControlParams {
    ControlParams::defaults(grid, kind)
}

/// How a surface computes power.
#[derive(Debug, Clone, Copy)]
pub enum Shape {
    /// J/m = 10 + (df^2 + dl^2) / 2 around `opt`; everything feasible.
    Bowl(Cell),
    /// Event-camera physics: capacity proportional to frequency, event rate to speed.
    Physics,
}

/// A noiseless synthetic robot.
#[derive(Debug, Clone)]
pub struct Surface {
    pub shape: Shape,
    /// Events per metre.
    pub epm: f64,
    /// Processed events per second per Hz.
    pub per_hz: f64,
    pub entropy: f64,
}

impl Surface {
    pub fn bowl(opt: Cell) -> Self {
        Self { shape: Shape::Bowl(opt), epm: 1.0, per_hz: 1.0, entropy: 6.0 }
    }

    /// Physics with events per metre scaled by `load` (1.0 is medium).
    pub fn frontier(load: f64) -> Self {
        Self { shape: Shape::Physics, epm: 173_000.0 * load, per_hz: 1.0 / 22_000.0, entropy: 6.5 }
    }

    pub fn grid(&self) -> Grid {
        Grid {
            freqs: [
                345_600, 499_200, 652_800, 806_400, 960_000, 1_113_600, 1_267_200, 1_420_800, 1_574_400, 1_728_000,
                1_881_600, 2_035_200,
            ]
            .into_iter()
            .map(Khz)
            .collect(),
            speeds: [0.10, 0.15, 0.20, 0.25, 0.30, 0.40, 0.50, 0.60, 0.75, 0.90, 1.10, 1.30, 1.50]
                .into_iter()
                .map(MetresPerSecond)
                .collect(),
        }
    }

    fn volts(i: usize) -> f64 {
        [0.80, 0.80, 0.80, 0.81, 0.83, 0.86, 0.90, 0.94, 0.99, 1.04, 1.10, 1.17][i]
    }

    /// Throughput, utilisation, CPU power, motor power at a cell, in steady state.
    pub fn at(&self, c: Cell) -> (f64, f64, f64, f64) {
        let g = self.grid();
        let v = g.speed(c).0;
        let f = g.freq(c).hz();
        match self.shape {
            Shape::Bowl(opt) => {
                let d = |a: usize, b: usize| (a as f64 - b as f64).powi(2);
                let j = 10.0 + (d(c.freq, opt.freq) + d(c.level, opt.level)) / 2.0;
                let p = j * v;
                (1.0, 0.5, 0.4 * p, 0.6 * p)
            }
            Shape::Physics => {
                let rate = self.epm * v;
                let cap = f * self.per_hz;
                let thr = (cap / rate).min(1.0);
                let u = (rate / cap).min(1.0);
                let volts = Self::volts(c.freq);
                let cpu = 0.25 + 1e-9 * volts * volts * f * u + 0.25 * volts.powi(3) + 0.5;
                let motor = 0.5 + v + 6.0 * v * v;
                (thr, u, cpu, motor)
            }
        }
    }

    pub fn feasible(&self, c: Cell) -> bool {
        self.at(c).0 >= 1.0
    }

    pub fn j_per_m(&self, c: Cell) -> f64 {
        let (_, _, cpu, motor) = self.at(c);
        (cpu + motor) / self.grid().speed(c).0
    }

    /// Exhaustive optimum over the feasible cells.
    pub fn optimum(&self) -> Cell {
        let g = self.grid();
        let mut best = (Cell::new(g.max_freq(), 0), f64::INFINITY);
        for freq in 0..g.freqs.len() {
            for level in 0..g.speeds.len() {
                let c = Cell::new(freq, level);
                if self.feasible(c) && self.j_per_m(c) < best.1 {
                    best = (c, self.j_per_m(c));
                }
            }
        }
        best.0
    }

    pub fn observe(&self, c: Cell) -> Observation {
        let (thr, u, cpu, motor) = self.at(c);
        let v = self.grid().speed(c);
        Observation {
            dt: TICK,
            cell: c,
            cpu_power: Some(Watts(cpu)),
            motor_power: Some(Watts(motor)),
            base_power: None,
            speed: Some(v),
            throughput: Some(thr),
            entropy: Some(Bits(self.entropy)),
            event_rate: Some(EventsPerSecond(self.epm * v.0)),
            utilisation: Some(u),
            odometer: Metres::ZERO,
        }
    }
}

/// What happened while driving a controller over a surface.
#[derive(Debug, Default)]
pub struct Run {
    pub final_cell: Cell,
    pub converged: bool,
    pub accepted: Vec<Cell>,
    pub probed: Vec<Cell>,
    pub retunes: u32,
    pub applied_infeasible_ticks: u32,
}

/// Drives `c` over `s` for `ticks` ticks, from the controller's initial cell.
pub fn drive(c: &mut dyn Controller, s: &Surface, ticks: usize) -> Run {
    let mut run = Run { final_cell: c.initial(), ..Run::default() };
    drive_more(c, s, ticks, &mut run);
    run
}

/// Continues a run on a (possibly changed) surface.
pub fn drive_more(c: &mut dyn Controller, s: &Surface, ticks: usize, run: &mut Run) {
    for _ in 0..ticks {
        if !s.feasible(run.final_cell) {
            run.applied_infeasible_ticks += 1;
        }
        let d = c.decide(&s.observe(run.final_cell));
        if let Some(p) = d.probe {
            run.probed.push(p.cell);
            if p.accepted {
                run.accepted.push(p.cell);
            }
        }
        run.retunes += d.events.iter().filter(|e| matches!(e, ControlEvent::RetuneStarted { .. })).count() as u32;
        run.final_cell = d.target;
        run.converged = d.phase == Phase::Converged;
    }
}
