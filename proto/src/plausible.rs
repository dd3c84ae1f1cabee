//! What a robot's readings can physically be: finite is not enough, since two rows of 1e308 J
//! make every sum over them infinite. Each bound is one field of [`Plausible`] (defaults generous
//! for a rover; a fleet sets its own), and a message outside them is refused, naming the field,
//! the value and the bound, like any other bad input.

use crate::wire::{ProbeMsg, Telemetry, WireError};
use serde::Deserialize;

/// The physical ranges of readings, per fleet.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Plausible {
    /// Largest power of one rail (CPU, motors, the rest of the board), and of their sum, W.
    pub max_power_w: f64,
    /// Largest speed, measured or asked for, m/s.
    pub max_speed_mps: f64,
    /// Longest telemetry period, ms.
    pub max_period_ms: u32,
    /// How much longer than its nominal period a period may really have run (a robot's loop
    /// that stalled): a period's energy is at most `max_power_w` for `(1 + this)` periods, and its
    /// distance at most `max_speed_mps` for as long.
    pub period_overrun: f64,
    /// Largest camera event rate, events/s.
    pub max_event_rate: f64,
    /// Largest frame entropy, bits.
    pub max_entropy_bits: f64,
    /// Largest energy per metre a probe can report, J/m.
    pub max_j_per_m: f64,
    /// Largest running totals of one boot: energy J, distance m.
    pub max_energy_total_j: f64,
    pub max_distance_total_m: f64,
}

impl Default for Plausible {
    fn default() -> Self {
        Plausible {
            max_power_w: 2_000.0,
            max_speed_mps: 20.0,
            max_period_ms: 3_600_000,
            period_overrun: 4.0,
            max_event_rate: 2e9,
            max_entropy_bits: 32.0,
            max_j_per_m: 1e6,
            // Two kilowatts for ten years; twenty metres a second for as long.
            max_energy_total_j: 6.4e11,
            max_distance_total_m: 6.4e9,
        }
    }
}

/// A bound's name in a refusal (the field of [`Plausible`] that sets it).
fn at_most(field: &'static str, v: f64, max: f64, bound: &str) -> Result<(), WireError> {
    if v <= max {
        Ok(())
    } else {
        Err(WireError::Invalid {
            field,
            problem: format!("{} is above the plausible maximum {max} ({bound})", short(v)),
        })
    }
}

/// A number as a person reads it: 1e308, not its 309 digits.
fn short(v: f64) -> String {
    if v.abs() >= 1e15 { format!("{v:e}") } else { v.to_string() }
}

impl Plausible {
    /// Checks every reading of a telemetry period (already checked finite and non-negative).
    pub fn telemetry(&self, t: &Telemetry) -> Result<(), WireError> {
        for (field, v) in [("cpu_w", t.cpu_w), ("motor_w", t.motor_w), ("base_w", t.base_w)] {
            if let Some(v) = v {
                at_most(field, v, self.max_power_w, "max_power_w")?;
            }
        }
        let total_w = t.cpu_w.unwrap_or(0.0) + t.motor_w.unwrap_or(0.0) + t.base_w.unwrap_or(0.0);
        at_most("cpu_w + motor_w + base_w", total_w, self.max_power_w, "max_power_w")?;
        at_most("speed_target_mps", t.speed_target_mps, self.max_speed_mps, "max_speed_mps")?;
        if let Some(v) = t.speed_mps {
            at_most("speed_mps", v, self.max_speed_mps, "max_speed_mps")?;
        }
        if t.period_ms > self.max_period_ms {
            return Err(WireError::Invalid {
                field: "period_ms",
                problem: format!(
                    "{} is above the plausible maximum {} (max_period_ms)",
                    t.period_ms, self.max_period_ms
                ),
            });
        }
        let longest_s = f64::from(t.period_ms) / 1000.0 * (1.0 + self.period_overrun);
        if let Some(e) = t.energy_j {
            at_most("energy_j", e, self.max_power_w * longest_s, "max_power_w over the period")?;
        }
        at_most("distance_m", t.distance_m, self.max_speed_mps * longest_s, "max_speed_mps over the period")?;
        if let Some(v) = t.event_rate {
            at_most("event_rate", v, self.max_event_rate, "max_event_rate")?;
        }
        if let Some(v) = t.entropy_bits {
            at_most("entropy_bits", v, self.max_entropy_bits, "max_entropy_bits")?;
        }
        at_most("energy_total_j", t.energy_total_j, self.max_energy_total_j, "max_energy_total_j")?;
        at_most("distance_total_m", t.distance_total_m, self.max_distance_total_m, "max_distance_total_m")
    }

    /// Checks a probe's readings.
    pub fn probe(&self, p: &ProbeMsg) -> Result<(), WireError> {
        at_most("speed_mps", p.speed_mps, self.max_speed_mps, "max_speed_mps")?;
        if let Some(v) = p.entropy_bits {
            at_most("entropy_bits", v, self.max_entropy_bits, "max_entropy_bits")?;
        }
        if let Some(v) = p.j_per_m {
            at_most("j_per_m", v, self.max_j_per_m, "max_j_per_m")?;
        }
        Ok(())
    }

    /// Checks the bounds themselves: each finite and above 0.
    pub fn check(&self) -> Result<(), String> {
        let bounds = [
            ("max_power_w", self.max_power_w),
            ("max_speed_mps", self.max_speed_mps),
            ("max_period_ms", f64::from(self.max_period_ms)),
            ("max_event_rate", self.max_event_rate),
            ("max_entropy_bits", self.max_entropy_bits),
            ("max_j_per_m", self.max_j_per_m),
            ("max_energy_total_j", self.max_energy_total_j),
            ("max_distance_total_m", self.max_distance_total_m),
        ];
        for (name, v) in bounds {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be a finite number above 0, got {v}"));
            }
        }
        if !(self.period_overrun.is_finite() && self.period_overrun >= 0.0) {
            return Err(format!("period_overrun must be a finite number >= 0, got {}", self.period_overrun));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn telemetry() -> Telemetry {
        crate::wire::tests::telemetry("r1")
    }

    #[test]
    fn readings_outside_the_physical_ranges_are_refused_by_name() {
        let p = Plausible::default();
        assert_eq!(p.telemetry(&telemetry()), Ok(()), "the agent's own sample");
        // (what is changed, the field named)
        type Edit = fn(&mut Telemetry);
        let table: [(Edit, &str); 12] = [
            (|t| t.energy_j = Some(1e308), "energy_j"),
            (|t| t.cpu_w = Some(2_000.5), "cpu_w"),
            (|t| t.motor_w = Some(1e9), "motor_w"),
            (|t| (t.cpu_w, t.motor_w) = (Some(1_500.0), Some(1_500.0)), "cpu_w + motor_w + base_w"),
            (|t| t.speed_mps = Some(20.5), "speed_mps"),
            (|t| t.speed_target_mps = 1e300, "speed_target_mps"),
            (|t| t.period_ms = 3_600_001, "period_ms"),
            (|t| t.distance_m = 1e308, "distance_m"),
            (|t| t.event_rate = Some(1e12), "event_rate"),
            (|t| t.entropy_bits = Some(33.0), "entropy_bits"),
            (|t| t.energy_total_j = 1e308, "energy_total_j"),
            (|t| t.distance_total_m = 1e308, "distance_total_m"),
        ];
        for (edit, field) in table {
            let mut t = telemetry();
            edit(&mut t);
            match p.telemetry(&t) {
                Err(WireError::Invalid { field: f, problem }) => {
                    assert_eq!(f, field, "{problem}");
                    assert!(problem.contains("plausible maximum"), "{problem}");
                }
                other => panic!("{field}: {other:?}"),
            }
        }
        // A period that ran long (a stalled loop) at full power is still plausible.
        let mut t = telemetry();
        (t.cpu_w, t.motor_w, t.energy_j) = (Some(900.0), Some(900.0), Some(1_800.0 * 4.0));
        assert_eq!(p.telemetry(&t), Ok(()));
    }

    #[test]
    fn a_fleets_bounds_are_read_whole_and_checked() {
        let p: Plausible = toml::from_str("max_power_w = 50.0\nmax_speed_mps = 2.0").expect("toml");
        assert_eq!((p.max_power_w, p.max_speed_mps), (50.0, 2.0));
        assert_eq!(p.max_event_rate, Plausible::default().max_event_rate, "the rest are the defaults");
        assert!(toml::from_str::<Plausible>("max_powr_w = 50.0").is_err(), "a misspelt bound is refused");
        let zero = Plausible { max_power_w: 0.0, ..Plausible::default() };
        assert!(zero.check().expect_err("zero").contains("max_power_w"));
    }
}
