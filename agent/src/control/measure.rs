//! Measuring one configuration: wait for the settle delay, then average over a window.

use super::Reading;
use crate::units::{EventsPerSecond, JoulesPerMetre, MetresPerSecond, Watts};
use std::time::Duration;

/// The averaged readings of one configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Mean total power over mean speed. Infinite when the robot did not move.
    pub j_per_m: JoulesPerMetre,
    /// Mean throughput over the window.
    pub throughput: f64,
    /// Lowest tick throughput in the window.
    pub throughput_min: f64,
    /// Mean measured speed.
    pub speed: MetresPerSecond,
    /// Mean CPU power.
    pub cpu_power: Watts,
    /// Mean motor power.
    pub motor_power: Watts,
    /// Mean event rate, where the camera reports it.
    pub event_rate: Option<EventsPerSecond>,
    /// Mean utilisation, where reported.
    pub utilisation: Option<f64>,
}

/// Accumulates readings for one configuration; ticks with missing values are skipped.
#[derive(Debug, Clone, Default)]
pub struct Meter {
    settle: Duration,
    window: Duration,
    elapsed: Duration,
    measured: Duration,
    n: u32,
    power: f64,
    cpu: f64,
    motor: f64,
    speed: f64,
    thr: f64,
    thr_min: f64,
    rate: (f64, u32),
    util: (f64, u32),
    abort_below: Option<(f64, f64)>,
}

impl Meter {
    /// A meter that settles for `settle`, then averages `window` of valid readings.
    pub fn new(settle: Duration, window: Duration) -> Self {
        Self { settle, window, thr_min: 1.0, ..Self::default() }
    }

    /// Ends the measurement at the first tick whose throughput is below `min` once the robot has
    /// come down to `speed` (m/s): the configuration is infeasible, and every further tick on it
    /// would lose events. Lossy ticks while the robot is still faster than the new speed say nothing
    /// of the new configuration (the motors lag), so they do not abort.
    pub fn abort_below(mut self, min: f64, speed: f64) -> Self {
        self.abort_below = Some((min, speed));
        self
    }

    /// Feeds one tick; returns the measurement when the window is full (or the probe was aborted).
    pub fn feed(&mut self, r: &Reading, dt: Duration) -> Option<Measurement> {
        self.elapsed += dt;
        let lossy = match (self.abort_below, r.throughput, r.speed) {
            (Some((min, speed)), Some(t), Some(v)) => t < min - 1e-9 && self.elapsed > dt && v.0 <= speed * 1.02,
            _ => false,
        };
        if self.elapsed <= self.settle && !lossy {
            return None;
        }
        let (Some(total), Some(v), Some(thr), Some(cpu), Some(motor)) =
            (r.total_power(), r.speed, r.throughput, r.cpu_power, r.motor_power)
        else {
            return None;
        };
        if lossy {
            // Keep only this tick: it alone is known to be on the new configuration.
            *self = Meter { settle: self.settle, window: self.window, thr_min: 1.0, ..Meter::default() };
        }
        self.n += 1;
        self.measured += dt;
        self.power += total.0;
        self.cpu += cpu.0;
        self.motor += motor.0;
        self.speed += v.0;
        self.thr += thr;
        self.thr_min = self.thr_min.min(thr);
        if let Some(rate) = r.event_rate {
            self.rate.0 += rate.0;
            self.rate.1 += 1;
        }
        if let Some(u) = r.utilisation {
            self.util.0 += u;
            self.util.1 += 1;
        }
        (self.measured >= self.window || lossy).then(|| self.result())
    }

    fn result(&self) -> Measurement {
        let n = f64::from(self.n);
        let speed = self.speed / n;
        let j_per_m = if speed > 1e-3 { self.power / n / speed } else { f64::INFINITY };
        let mean = |(sum, k): (f64, u32)| (k > 0).then(|| sum / f64::from(k));
        Measurement {
            j_per_m: JoulesPerMetre(j_per_m),
            throughput: self.thr / n,
            throughput_min: self.thr_min,
            speed: MetresPerSecond(speed),
            cpu_power: Watts(self.cpu / n),
            motor_power: Watts(self.motor / n),
            event_rate: mean(self.rate).map(EventsPerSecond),
            utilisation: mean(self.util),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(p_cpu: f64, p_motor: f64, v: f64, thr: f64) -> Reading {
        Reading {
            cpu_power: Some(Watts(p_cpu)),
            motor_power: Some(Watts(p_motor)),
            speed: Some(MetresPerSecond(v)),
            throughput: Some(thr),
            ..Reading::default()
        }
    }

    #[test]
    fn settle_ticks_are_ignored_and_the_window_is_averaged() {
        let tick = Duration::from_millis(100);
        let mut m = Meter::new(Duration::from_millis(300), Duration::from_millis(400));
        // Settle ticks carry wild values that must not show in the result.
        for _ in 0..3 {
            assert!(m.feed(&reading(100.0, 100.0, 0.01, 0.0), tick).is_none());
        }
        let mut out = None;
        for thr in [1.0, 0.9, 1.0, 1.0] {
            out = m.feed(&reading(2.0, 2.0, 0.5, thr), tick);
        }
        let out = out.expect("window full after 4 valid ticks");
        assert!((out.j_per_m.0 - 8.0).abs() < 1e-9);
        assert!((out.throughput - 0.975).abs() < 1e-9);
        assert_eq!(out.throughput_min, 0.9);
    }

    #[test]
    fn an_aborting_meter_stops_at_the_first_lossy_tick() {
        let tick = Duration::from_millis(100);
        let mut m = Meter::new(Duration::from_millis(500), Duration::from_millis(1000)).abort_below(1.0, 0.3);
        // The first tick may still carry the previous configuration: ignored.
        assert!(m.feed(&reading(1.0, 1.0, 0.3, 0.5), tick).is_none());
        assert!(m.feed(&reading(1.0, 1.0, 0.3, 1.0), tick).is_none());
        // Still decelerating towards 0.3 m/s: the loss is the old speed's.
        assert!(m.feed(&reading(1.0, 1.0, 0.4, 0.7), tick).is_none());
        let out = m.feed(&reading(2.0, 1.0, 0.3, 0.8), tick).expect("aborted");
        assert_eq!(out.throughput, 0.8);
        assert!((out.j_per_m.0 - 10.0).abs() < 1e-9);
    }

    #[test]
    fn missing_readings_do_not_count_and_zero_speed_gives_infinite_cost() {
        let tick = Duration::from_millis(100);
        let mut m = Meter::new(Duration::ZERO, Duration::from_millis(200));
        assert!(m.feed(&Reading::default(), tick).is_none());
        assert!(m.feed(&Reading::default(), tick).is_none());
        assert!(m.feed(&reading(1.0, 1.0, 0.0, 1.0), tick).is_none());
        let out = m.feed(&reading(1.0, 1.0, 0.0, 1.0), tick).expect("two valid ticks");
        assert!(out.j_per_m.0.is_infinite());
    }
}
