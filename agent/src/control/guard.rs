//! The safety rule shared by the searching controllers: while holding a configuration, throughput
//! below the minimum or a silent sensor for longer than the grace period means "back to safe values".

use super::{Reading, Trigger};
use std::time::Duration;

/// Tracks how long the holding configuration has been losing events or flying blind.
#[derive(Debug, Clone, Default)]
pub struct Guard {
    below_for: Duration,
    blind_for: Duration,
    worst: f64,
}

impl Guard {
    /// Forgets the history (after a new configuration is applied).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Feeds one tick while searching: only silent sensors count (a probe may lose events on
    /// purpose), and their silence outlasting `grace` is the trigger.
    pub fn check_blind(&mut self, r: &Reading, dt: Duration, grace: Duration) -> Option<Trigger> {
        let missing = [
            ("throughput", r.throughput.is_none()),
            ("cpu_power", r.cpu_power.is_none()),
            ("motor_power", r.motor_power.is_none()),
            ("speed", r.speed.is_none()),
        ]
        .into_iter()
        .find(|(_, m)| *m);
        match missing {
            Some((field, _)) => {
                self.blind_for += dt;
                if self.blind_for > grace {
                    self.reset();
                    return Some(Trigger::SensorFault { field });
                }
            }
            None => self.blind_for = Duration::ZERO,
        }
        None
    }

    /// Feeds one tick; returns the trigger once a condition outlasts `grace`.
    pub fn check(&mut self, r: &Reading, dt: Duration, throughput_min: f64, grace: Duration) -> Option<Trigger> {
        if let Some(t) = self.check_blind(r, dt, grace) {
            return Some(t);
        }
        match r.throughput {
            Some(t) if t < throughput_min => {
                self.below_for += dt;
                self.worst = if self.below_for == dt { t } else { self.worst.min(t) };
                if self.below_for > grace {
                    let worst = self.worst;
                    self.reset();
                    return Some(Trigger::ThroughputLoss { throughput: worst });
                }
            }
            Some(_) => self.below_for = Duration::ZERO,
            None => {}
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::{MetresPerSecond, Watts};

    fn reading(thr: Option<f64>) -> Reading {
        Reading {
            cpu_power: Some(Watts(1.0)),
            motor_power: Some(Watts(1.0)),
            speed: Some(MetresPerSecond(0.3)),
            throughput: thr,
            ..Reading::default()
        }
    }

    #[test]
    fn fires_only_after_the_grace_period() {
        let tick = Duration::from_millis(100);
        let grace = Duration::from_millis(500);
        // (throughput per tick, ticks, expect trigger)
        let table: [(Option<f64>, usize, bool); 4] =
            [(Some(0.9), 5, false), (Some(0.9), 6, true), (Some(1.0), 100, false), (None, 6, true)];
        for (thr, ticks, expect) in table {
            let mut g = Guard::default();
            let fired = (0..ticks).filter_map(|_| g.check(&reading(thr), tick, 1.0, grace)).next();
            assert_eq!(fired.is_some(), expect, "{thr:?} x {ticks}");
            if let Some(t) = fired {
                match (thr, t) {
                    (Some(x), Trigger::ThroughputLoss { throughput }) => assert_eq!(x, throughput),
                    (None, Trigger::SensorFault { field }) => assert_eq!(field, "throughput"),
                    other => panic!("unexpected {other:?}"),
                }
            }
        }
    }

    #[test]
    fn a_good_tick_restarts_the_count() {
        let tick = Duration::from_millis(100);
        let mut g = Guard::default();
        for i in 0..40 {
            let thr = if i % 4 == 3 { 1.0 } else { 0.5 };
            assert!(g.check(&reading(Some(thr)), tick, 1.0, Duration::from_millis(500)).is_none());
        }
    }
}
