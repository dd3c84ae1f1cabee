//! Measuring one configuration: wait for the settle delay, then average over a window.

use super::{Cell, Reading};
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
    /// Valid ticks averaged.
    pub samples: u32,
    /// Relative standard error of the window's events per metre (event rate over speed), allowing
    /// for correlated noise; `None` without event-rate readings.
    pub density_error: Option<f64>,
}

/// Longest a meter waits for the robot to reach its configuration before it settles anyway: a
/// speed reading that never comes within the band (a loaded robot, a biased encoder) must not stall
/// the search.
pub const MAX_ARRIVAL: Duration = Duration::from_secs(3);
/// A speed reading this close to the target (relative) counts as arrived.
const ARRIVAL_BAND: f64 = 0.02;
/// A loss this large at a speed this close to the target (relative) is the configuration's own.
const LOSS_BAND: f64 = 0.005;
/// A window is extended until the standard error of its J/m is this fraction of the mean...
const TARGET_RELATIVE_ERROR: f64 = 0.01;
/// ...or it has lasted this many windows. Noiseless readings end at one window.
const MAX_WINDOWS: u32 = 8;

/// Accumulates readings for one configuration; ticks with missing values are skipped.
///
/// The settle delay starts when the robot is on the configuration, not when it was chosen: the
/// runtime applies a lower frequency only once the motors have slowed, and the motors lag the
/// command, so a clock started at the choice would measure the way there. Arrived means the
/// configuration in force is the target and the measured speed is within 2 % of the target speed
/// (or has crossed it, as a noisy reading does), or [`MAX_ARRIVAL`] has passed.
#[derive(Debug, Clone, Default)]
pub struct Meter {
    target: Cell,
    target_speed: f64,
    settle: Duration,
    window: Duration,
    waited: Duration,
    first_gap: Option<f64>,
    arrived: bool,
    on_target_ticks: u32,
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
    /// Each valid tick's J/m and events per metre, for the window's standard errors.
    per_tick: Vec<f64>,
    per_tick_density: Vec<f64>,
    abort_below: Option<f64>,
}

impl Meter {
    /// A meter for `target` (whose steady speed is `speed`) that settles for `settle` once the robot
    /// is there, then averages `window` of valid readings.
    pub fn new(target: Cell, speed: MetresPerSecond, settle: Duration, window: Duration) -> Self {
        Self { target, target_speed: speed.0, settle, window, thr_min: 1.0, ..Self::default() }
    }

    /// Ends the measurement at the first tick whose throughput is below `min` once the robot is on
    /// the configuration and has come down to its speed: the configuration is infeasible, and every
    /// further tick on it would lose events. Lossy ticks while the robot is still faster than the new
    /// speed say nothing of the new configuration (the motors lag), so they do not abort.
    pub fn abort_below(mut self, min: f64) -> Self {
        self.abort_below = Some(min);
        self
    }

    /// Whether this tick finds the robot on the target (see the type's documentation).
    fn arrival(&mut self, r: &Reading) -> bool {
        if r.cell != self.target {
            return self.waited >= MAX_ARRIVAL;
        }
        let Some(v) = r.speed else { return true };
        let gap = v.0 - self.target_speed;
        let crossed = self.first_gap.is_some_and(|first| first * gap <= 0.0);
        self.first_gap.get_or_insert(gap);
        gap.abs() <= ARRIVAL_BAND * self.target_speed || crossed || self.waited >= MAX_ARRIVAL
    }

    /// Feeds one tick; returns the measurement when the window is full (or the probe was aborted).
    pub fn feed(&mut self, r: &Reading, dt: Duration) -> Option<Measurement> {
        self.waited += dt;
        if r.cell == self.target {
            self.on_target_ticks += 1;
        }
        if !self.arrived {
            self.arrived = self.arrival(r);
        }
        // The first tick on the configuration may still carry the previous one's readings, and a
        // robot still 1 % too fast loses events on a cell with less headroom than that: before the
        // settle delay has passed only a clear loss (over LOSS_BAND, at a speed within LOSS_BAND)
        // condemns the configuration; after it, any loss does.
        let settled = self.arrived && self.elapsed + dt > self.settle;
        let lossy = match (self.abort_below, r.throughput, r.speed) {
            (Some(min), Some(t), Some(v)) => {
                t < min - 1e-9
                    && self.on_target_ticks >= 2
                    && (settled || (v.0 <= self.target_speed * (1.0 + LOSS_BAND) && t < min - LOSS_BAND))
            }
            _ => false,
        };
        if !self.arrived && !lossy {
            return None;
        }
        self.elapsed += dt;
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
            *self = Meter {
                abort_below: None,
                ..Meter::new(self.target, MetresPerSecond(self.target_speed), self.settle, self.window)
            };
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
        if v.0 > 1e-3 {
            self.per_tick.push(total.0 / v.0);
            if let Some(rate) = r.event_rate {
                self.per_tick_density.push(rate.0 / v.0);
            }
        }
        let full = self.measured >= self.window
            && (relative_error(&self.per_tick) <= TARGET_RELATIVE_ERROR || self.measured >= self.window * MAX_WINDOWS);
        (full || lossy).then(|| self.result())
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
            samples: self.n,
            density_error: (!self.per_tick_density.is_empty()).then(|| relative_error(&self.per_tick_density)),
        }
    }
}

/// Standard error of the mean of `x` over the mean; the lag-1 autocorrelation of `x` shrinks the
/// effective sample (correlated noise averages out slower). 0 with fewer than three values.
fn relative_error(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    if x.len() < 3 {
        // Nothing to estimate from (the robot stands, or the window is short): do not extend.
        return 0.0;
    }
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>();
    if var <= 0.0 || mean <= 0.0 {
        return 0.0;
    }
    let lag1 = x.windows(2).map(|w| (w[0] - mean) * (w[1] - mean)).sum::<f64>() / var;
    let rho = lag1.clamp(0.0, 0.95);
    let effective = n * (1.0 - rho) / (1.0 + rho);
    (var / (n - 1.0)).sqrt() / effective.sqrt() / mean
}

#[cfg(test)]
mod tests {
    use super::*;

    const TICK: Duration = Duration::from_millis(100);
    const ON: Cell = Cell { freq: 3, level: 2 };

    fn reading(p_cpu: f64, p_motor: f64, v: f64, thr: f64) -> Reading {
        Reading {
            cell: ON,
            cpu_power: Some(Watts(p_cpu)),
            motor_power: Some(Watts(p_motor)),
            speed: Some(MetresPerSecond(v)),
            throughput: Some(thr),
            ..Reading::default()
        }
    }

    fn meter(settle_ms: u64, window_ms: u64, speed: f64) -> Meter {
        Meter::new(ON, MetresPerSecond(speed), Duration::from_millis(settle_ms), Duration::from_millis(window_ms))
    }

    #[test]
    fn settle_ticks_are_ignored_and_the_window_is_averaged() {
        let mut m = meter(300, 400, 0.5);
        // Settle ticks carry wild values that must not show in the result.
        for _ in 0..3 {
            assert!(m.feed(&reading(100.0, 100.0, 0.5, 0.0), TICK).is_none());
        }
        let mut out = None;
        for thr in [1.0, 0.9, 1.0, 1.0] {
            out = m.feed(&reading(2.0, 2.0, 0.5, thr), TICK);
        }
        let out = out.expect("window full after 4 valid ticks");
        assert!((out.j_per_m.0 - 8.0).abs() < 1e-9);
        assert!((out.throughput - 0.975).abs() < 1e-9);
        assert_eq!(out.throughput_min, 0.9);
    }

    #[test]
    fn the_settle_clock_starts_when_the_robot_is_on_the_configuration() {
        // (ticks before arrival: configuration in force and measured speed, then ticks until a result)
        let other = Cell::new(9, 2);
        let table: [(&[(Cell, f64)], usize); 3] = [
            // Already there: settle (3 ticks) and the window (2 ticks).
            (&[], 5),
            // The runtime has not lowered the frequency yet: those ticks do not count.
            (&[(other, 0.5), (other, 0.5), (other, 0.5), (other, 0.5)], 5),
            // Slowing down from 1.0 m/s towards 0.5: the lag does not count.
            (&[(ON, 0.9), (ON, 0.7), (ON, 0.6), (ON, 0.52)], 5),
        ];
        for (before, after) in table {
            let mut m = meter(300, 200, 0.5);
            for &(cell, v) in before {
                let r = Reading { cell, ..reading(100.0, 100.0, v, 1.0) };
                assert!(m.feed(&r, TICK).is_none(), "{before:?}: still on the way");
            }
            let ticks = (1..=20).find(|_| m.feed(&reading(2.0, 2.0, 0.5, 1.0), TICK).is_some());
            assert_eq!(ticks, Some(after), "{before:?}");
        }
        // The crossing: the first reading above the target, the next below it.
        let mut m = meter(300, 200, 0.5);
        assert!(m.feed(&reading(1.0, 1.0, 0.6, 1.0), TICK).is_none());
        let crossed: usize = (1..=20).find(|_| m.feed(&reading(2.0, 2.0, 0.45, 1.0), TICK).is_some()).expect("done");
        assert_eq!(crossed, 5, "settled from the crossing tick");
        // Never in the band: the meter settles anyway after MAX_ARRIVAL (30 ticks), then 5 more.
        let mut m = meter(300, 200, 0.5);
        let stuck: usize = (1..=60).find(|_| m.feed(&reading(2.0, 2.0, 0.7, 1.0), TICK).is_some()).expect("done");
        assert_eq!(stuck, 34);
    }

    #[test]
    fn an_aborting_meter_stops_at_the_first_lossy_tick() {
        let mut m = meter(500, 1000, 0.3).abort_below(1.0);
        // The first tick may still carry the previous configuration: ignored.
        assert!(m.feed(&reading(1.0, 1.0, 0.3, 0.5), TICK).is_none());
        assert!(m.feed(&reading(1.0, 1.0, 0.3, 1.0), TICK).is_none());
        // Still decelerating towards 0.3 m/s: the loss is the old speed's.
        assert!(m.feed(&reading(1.0, 1.0, 0.4, 0.7), TICK).is_none());
        let out = m.feed(&reading(2.0, 1.0, 0.3, 0.8), TICK).expect("aborted");
        assert_eq!(out.throughput, 0.8);
        assert!((out.j_per_m.0 - 10.0).abs() < 1e-9);
        // A loss before the runtime applied the configuration is the old configuration's.
        let mut m = meter(500, 1000, 0.3).abort_below(1.0);
        for _ in 0..5 {
            let r = Reading { cell: Cell::new(9, 2), ..reading(1.0, 1.0, 0.3, 0.5) };
            assert!(m.feed(&r, TICK).is_none());
        }
    }

    #[test]
    fn noisy_readings_extend_the_window_until_the_mean_is_known_to_one_percent() {
        // (relative noise of the power reading, ticks until a result: settle 0, window 10 ticks, cap 80)
        use rand::SeedableRng;
        use rand_distr::Distribution;
        let table = [(0.0, 10..=10), (0.02, 10..=12), (0.05, 18..=40), (0.5, 80..=80)];
        for (swing, ticks) in table {
            let mut m = meter(0, 1000, 0.5);
            let mut rng = rand::rngs::SmallRng::seed_from_u64(1);
            let normal = rand_distr::Normal::new(0.0, swing).expect("finite");
            let done = (0..200).find_map(|i| {
                let p = 2.0 * (1.0 + normal.sample(&mut rng));
                m.feed(&reading(p, p, 0.5, 1.0), TICK).map(|out| (i + 1, out))
            });
            let (n, out) = done.expect("a result within 20 windows");
            assert!(ticks.contains(&n), "swing {swing}: {n} ticks");
            assert_eq!(out.samples as usize, n);
        }
    }

    #[test]
    fn missing_readings_do_not_count_and_zero_speed_gives_infinite_cost() {
        let mut m = meter(0, 200, 0.0);
        assert!(m.feed(&Reading { cell: ON, ..Reading::default() }, TICK).is_none());
        assert!(m.feed(&Reading { cell: ON, ..Reading::default() }, TICK).is_none());
        assert!(m.feed(&reading(1.0, 1.0, 0.0, 1.0), TICK).is_none());
        let out = m.feed(&reading(1.0, 1.0, 0.0, 1.0), TICK).expect("two valid ticks");
        assert!(out.j_per_m.0.is_infinite());
    }
}
