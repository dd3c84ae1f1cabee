//! The simulator's ground truth: throughput and power of a configuration at a speed and event
//! density. Shared by the simulated robot and the oracle, and read by nothing else.

use super::{App, Profile};
use crate::control::Cell;

/// What the model says about one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    pub throughput: f64,
    pub utilisation: f64,
    pub event_rate: f64,
    pub cpu_w: f64,
    pub motor_w: f64,
    pub base_w: f64,
}

impl State {
    /// Total power drawn from the battery.
    pub fn total_w(&self) -> f64 {
        self.cpu_w + self.motor_w + self.base_w
    }
}

/// Events per second the app can process at frequency index `freq`.
pub fn capacity(p: &Profile, app: &App, freq: usize) -> f64 {
    let seconds_per_event = app.cycles_per_event / (p.grid.freqs[freq].hz() * p.cpu.ipc[freq]) + p.cpu.stall_s;
    1.0 / seconds_per_event
}

/// Events per second arriving from the camera at speed `v` (m/s) on a path of `events_per_metre`.
pub fn event_rate(p: &Profile, v: f64, events_per_metre: f64) -> f64 {
    let v = v.max(0.0);
    let exp = p.camera.speed_exponent;
    let raw = events_per_metre * if exp == 1.0 { v } else { v.powf(exp) };
    match p.camera.max_rate {
        Some(max) => raw / (1.0 + raw / max),
        None => raw,
    }
}

/// Kinetic energy the motors spend to go from `v0` to `v1` (m/s); slowing down costs nothing.
pub fn acceleration_energy(p: &Profile, v0: f64, v1: f64) -> f64 {
    (0.5 * p.motor.mass_kg * (v1 * v1 - v0 * v0)).max(0.0)
}

/// The model at frequency index `freq`, actual speed `v` (m/s) and `events_per_metre`.
pub fn state(p: &Profile, app: &App, freq: usize, v: f64, events_per_metre: f64) -> State {
    let rate = event_rate(p, v, events_per_metre);
    let cap = capacity(p, app, freq);
    let (throughput, utilisation) =
        if rate <= 0.0 { (1.0, 0.0) } else { ((cap / rate).min(1.0), (rate / cap).min(1.0)) };
    let volts = p.cpu.volts[freq];
    let f = p.grid.freqs[freq].hz();
    let cpu_w =
        p.cpu.idle.0 + p.cpu.capacitance_f * volts * volts * f * utilisation + p.cpu.leakage_w_per_v3 * volts.powi(3);
    let m = &p.motor;
    let motor_w = m.p0.0 + m.a * v + m.b * v * v;
    State { throughput, utilisation, event_rate: rate, cpu_w, motor_w, base_w: p.base_power.0 }
}

/// Steady-state (throughput, J/m) of a cell.
pub fn steady(p: &Profile, app: &App, cell: Cell, events_per_metre: f64) -> (f64, f64) {
    let v = p.grid.speed(cell).0;
    let s = state(p, app, cell.freq, v, events_per_metre);
    (s.throughput, s.total_w() / v)
}
