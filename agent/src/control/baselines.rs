//! Baselines: fixed configurations (`hs`, `as`, `as-star`, an operator pin) and `ondemand`, the
//! Linux governor's rule at a fixed medium speed.

use super::{Cell, ControlEvent, Controller, ControllerKind, Decision, Grid, Observation, Phase, Reading};

/// Holds one configuration forever.
#[derive(Debug, Clone)]
pub struct Fixed {
    kind: ControllerKind,
    cell: Cell,
}

impl Fixed {
    /// Holds `cell`, reporting itself as `kind`.
    pub fn new(kind: ControllerKind, cell: Cell) -> Self {
        Self { kind, cell }
    }
}

impl Controller for Fixed {
    fn kind(&self) -> ControllerKind {
        self.kind
    }

    fn initial(&self) -> Cell {
        self.cell
    }

    fn decide(&mut self, obs: &Observation) -> Decision {
        let mut events: Vec<ControlEvent> = Vec::new();
        Reading::sanitise(obs, &mut events);
        Decision { target: self.cell, phase: Phase::Fixed, probe: None, events }
    }
}

/// Linux `ondemand` at the medium motor level: above 80 % load jump to the maximum frequency,
/// otherwise pick the lowest frequency at or above `min + load x (max - min)` (the kernel's formula,
/// with load measured at the current frequency).
#[derive(Debug, Clone)]
pub struct Ondemand {
    grid: Grid,
    cell: Cell,
}

impl Ondemand {
    /// The kernel's default `up_threshold`.
    pub const UP_THRESHOLD: f64 = 0.80;

    /// Starts at the maximum frequency and the medium level.
    pub fn new(grid: Grid) -> Self {
        let cell = Cell::new(grid.max_freq(), grid.mid_level());
        Self { grid, cell }
    }
}

impl Controller for Ondemand {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Ondemand
    }

    fn initial(&self) -> Cell {
        self.cell
    }

    fn decide(&mut self, obs: &Observation) -> Decision {
        let mut events = Vec::new();
        let r = Reading::sanitise(obs, &mut events);
        // Lost events mean the cores were saturated whatever the utilisation sensor says.
        let load = match (r.utilisation, r.throughput) {
            (_, Some(t)) if t < 1.0 => Some(1.0),
            (u, _) => u,
        };
        if let Some(load) = load {
            self.cell.freq = if load > Self::UP_THRESHOLD {
                self.grid.max_freq()
            } else {
                let min = self.grid.freqs[0].hz();
                let max = self.grid.freqs[self.grid.max_freq()].hz();
                let wanted = min + load * (max - min);
                self.grid.freqs.iter().position(|f| f.hz() >= wanted).unwrap_or(self.grid.max_freq())
            };
        }
        Decision { target: self.cell, phase: Phase::Fixed, probe: None, events }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testkit::{Surface, TICK};

    #[test]
    fn ondemand_follows_load() {
        let s = Surface::frontier(1.0);
        let grid = s.grid();
        let mut c = Ondemand::new(grid.clone());
        // (utilisation, throughput, expected frequency index)
        let table = [
            (Some(0.95), Some(1.0), grid.max_freq()),
            (Some(0.0), Some(1.0), 0),
            (Some(0.5), Some(1.0), 6),
            (Some(0.1), Some(0.7), grid.max_freq()),
            (None, None, grid.max_freq()),
        ];
        for (u, thr, want) in table {
            let obs = Observation { dt: TICK, utilisation: u, throughput: thr, ..Observation::default() };
            let d = c.decide(&obs);
            assert_eq!(d.target.freq, want, "load {u:?} thr {thr:?}");
            assert_eq!(d.target.level, grid.mid_level());
        }
    }
}
