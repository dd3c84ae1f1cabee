//! Cleaning of raw observations: bad readings become "not measured", entropy is filtered.

use super::{Cell, ControlEvent, Observation};
use crate::units::{Bits, EventsPerSecond, MetresPerSecond, Watts};
use std::time::Duration;

/// An observation whose every present value is finite and inside its physical range.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reading {
    /// The configuration in force during the tick.
    pub cell: Cell,
    pub cpu_power: Option<Watts>,
    pub motor_power: Option<Watts>,
    pub base_power: Option<Watts>,
    pub speed: Option<MetresPerSecond>,
    pub throughput: Option<f64>,
    pub entropy: Option<Bits>,
    pub event_rate: Option<EventsPerSecond>,
    pub utilisation: Option<f64>,
}

fn in_range(v: Option<f64>, lo: f64, hi: f64) -> Result<Option<f64>, ()> {
    match v {
        None => Ok(None),
        Some(x) if x.is_finite() && x >= lo && x <= hi => Ok(Some(x)),
        Some(_) => Err(()),
    }
}

impl Reading {
    /// Keeps the valid values of `obs`; each invalid one is dropped and reported in `events`.
    pub fn sanitise(obs: &Observation, events: &mut Vec<ControlEvent>) -> Reading {
        let mut check = |field: &'static str, v: Option<f64>, lo: f64, hi: f64| match in_range(v, lo, hi) {
            Ok(x) => x,
            Err(()) => {
                events.push(ControlEvent::InvalidReading { field });
                None
            }
        };
        Reading {
            cell: obs.cell,
            cpu_power: check("cpu_power", obs.cpu_power.map(|w| w.0), 0.0, f64::MAX).map(Watts),
            motor_power: check("motor_power", obs.motor_power.map(|w| w.0), 0.0, f64::MAX).map(Watts),
            base_power: check("base_power", obs.base_power.map(|w| w.0), 0.0, f64::MAX).map(Watts),
            speed: check("speed", obs.speed.map(|v| v.0), 0.0, f64::MAX).map(MetresPerSecond),
            throughput: check("throughput", obs.throughput, 0.0, 1.0),
            entropy: check("entropy", obs.entropy.map(|b| b.0), 0.0, 64.0).map(Bits),
            event_rate: check("event_rate", obs.event_rate.map(|r| r.0), 0.0, f64::MAX).map(EventsPerSecond),
            utilisation: check("utilisation", obs.utilisation, 0.0, 1.0),
        }
    }

    /// Total measured power, when the rails the objective needs (CPU and motor) both read.
    pub fn total_power(&self) -> Option<Watts> {
        Some(self.cpu_power? + self.motor_power? + self.base_power.unwrap_or(Watts::ZERO))
    }
}

/// Watches the entropy for a lasting move away from the value the last tuning was made for.
///
/// Raw entropy is noisy, so it is smoothed (exponential) and a shift counts only once it has lasted
/// `persist`. The smoothing adapts to the noise it measures: its time constant is at least `tau` and
/// grows (up to [`MAX_TAU`]) until the smoothed value's noise is a seventh of the threshold, so that
/// noise alone does not retune while a real change of the scene still does within seconds.
#[derive(Debug, Clone)]
pub struct EntropyWatch {
    tau: Duration,
    persist: Duration,
    filtered: Option<f64>,
    reference: f64,
    outside_for: Duration,
    recent: [f64; RECENT],
    seen: usize,
    /// The last readings, for differences `LAG` ticks apart.
    history: [f64; LAG + 1],
    /// The last absolute differences one and `LAG` ticks apart (rings of [`DIFFS`]).
    short: Vec<f64>,
    long: Vec<f64>,
    /// The smoothing constant in force, and the threshold it was chosen for.
    smoothing: Duration,
    tau_threshold: f64,
}

/// Raw readings kept for [`EntropyWatch::recent`].
const RECENT: usize = 5;
/// Differences kept for the noise estimate: medians over half a minute of ticks are robust to a
/// change of scene (a few large differences) and see enough of a slowly correlated noise.
const DIFFS: usize = 300;
/// Readings between two estimates of the noise.
const RETAU: usize = 10;
/// Ticks between the readings of a long difference: correlated noise shows as long differences
/// much larger than consecutive ones.
const LAG: usize = 10;
/// Longest smoothing time constant.
pub const MAX_TAU: Duration = Duration::from_secs(20);

impl EntropyWatch {
    /// A watch whose reference is `reference` (the paper starts from zero entropy).
    pub fn new(tau: Duration, persist: Duration, reference: Bits) -> Self {
        Self {
            tau,
            persist,
            filtered: None,
            reference: reference.0,
            outside_for: Duration::ZERO,
            recent: [0.0; RECENT],
            seen: 0,
            history: [0.0; LAG + 1],
            short: Vec::new(),
            long: Vec::new(),
            smoothing: tau,
            tau_threshold: f64::NAN,
        }
    }

    /// Mean of the last few raw readings: noisier than [`Self::filtered`] but without its lag, for
    /// recognising a scene right after it changed.
    pub fn recent(&self) -> Option<Bits> {
        let n = self.seen.min(RECENT);
        (n > 0).then(|| Bits(self.recent[..n].iter().sum::<f64>() / n as f64))
    }

    /// The smoothed entropy, once a reading has arrived.
    pub fn filtered(&self) -> Option<Bits> {
        self.filtered.map(Bits)
    }

    /// The entropy the current configuration was tuned for.
    pub fn reference(&self) -> Bits {
        Bits(self.reference)
    }

    /// Makes the current smoothed value the reference.
    pub fn rebase(&mut self) {
        if let Some(f) = self.filtered {
            self.reference = f;
        }
        self.outside_for = Duration::ZERO;
    }

    /// The noise seen so far: sqrt 2 times its standard deviation, and its tick-to-tick (AR(1))
    /// correlation.
    ///
    /// The median |difference| of Gaussian noise is 0.954 of its standard deviation; one tick apart
    /// an AR(1) noise shows sqrt(2 (1 - rho)) sigma, `LAG` ticks apart sqrt(2 (1 - rho^LAG)) sigma:
    /// correlated noise hides from the first, and the ratio of the two gives rho.
    fn noise(&self) -> Option<(f64, f64)> {
        let median = |values: &[f64]| {
            let mut d = values.to_vec();
            let mid = d.len() / 2;
            *d.select_nth_unstable_by(mid, f64::total_cmp).1
        };
        if self.short.len() < 3 {
            return None;
        }
        // In the units the smoothing rule was set in: the spread of a difference of two
        // independent readings (sqrt 2 sigma).
        let near = median(&self.short) / 0.954;
        if self.long.len() < 3 {
            return Some((near, 0.0));
        }
        let far = median(&self.long) / 0.954;
        // (near / far)^2 = (1 - rho) / (1 - rho^LAG), which falls from 1 (white) as rho grows.
        let ratio = (near / far).powi(2);
        let at = |rho: f64| (1.0 - rho) / (1.0 - rho.powi(LAG as i32));
        let rho = if !ratio.is_finite() || ratio >= 1.0 {
            0.0
        } else {
            let (mut lo, mut hi) = (0.0, 0.99);
            for _ in 0..40 {
                let mid = 0.5 * (lo + hi);
                if at(mid) > ratio { lo = mid } else { hi = mid }
            }
            0.5 * (lo + hi)
        };
        Some((far / (1.0 - rho.powi(LAG as i32)).sqrt(), rho))
    }

    /// The smoothing time constant for the noise seen so far.
    fn tau_for(&self, dt: Duration, threshold: Bits) -> Duration {
        let Some((sigma, rho)) = self.noise() else { return self.tau };
        if threshold.0 <= 0.0 {
            return self.tau;
        }
        // An exponential filter leaves sigma^2 dt / (2 tau) (1 + rho) / (1 - rho) of variance:
        // solve for sigma_f = threshold / 7.
        let correlation = (1.0 + rho) / (1.0 - rho);
        let needed = dt.as_secs_f64() / 2.0 * (7.0 * sigma / threshold.0).powi(2) * correlation;
        // A configured window longer than MAX_TAU is itself the ceiling: never smooth less than
        // asked. An unknowable noise (NaN) keeps the configured constant.
        let ceiling = MAX_TAU.max(self.tau);
        Duration::try_from_secs_f64(needed.clamp(self.tau.as_secs_f64(), ceiling.as_secs_f64())).unwrap_or(self.tau)
    }

    /// Feeds one reading; returns `(reference, filtered)` when the shift exceeds `threshold` and has
    /// lasted long enough. The first reading seeds the filter.
    pub fn update(&mut self, entropy: Option<Bits>, dt: Duration, threshold: Bits) -> Option<(Bits, Bits)> {
        // A reading that is not a number says nothing about the scene and would poison the filter.
        let e = entropy.map(|b| b.0).filter(|e| e.is_finite())?;
        let keep = |ring: &mut Vec<f64>, at: usize, x: f64| {
            if ring.len() < DIFFS { ring.push(x) } else { ring[at % DIFFS] = x }
        };
        if self.seen > 0 {
            let prev = self.recent[(self.seen - 1) % RECENT];
            keep(&mut self.short, self.seen - 1, (e - prev).abs());
        }
        if self.seen >= LAG {
            let then = self.history[(self.seen - LAG) % (LAG + 1)];
            keep(&mut self.long, self.seen - LAG, (e - then).abs());
        }
        self.history[self.seen % (LAG + 1)] = e;
        self.recent[self.seen % RECENT] = e;
        self.seen += 1;
        // The noise changes slowly: its medians are refreshed every RETAU readings.
        if self.seen % RETAU == 1 || self.seen < RETAU || self.tau_threshold != threshold.0 {
            self.smoothing = self.tau_for(dt, threshold);
            self.tau_threshold = threshold.0;
        }
        let tau = self.smoothing;
        let f = match self.filtered {
            None => e,
            Some(prev) => {
                // A plain running mean until the filter has seen enough to be trusted.
                let alpha = (dt.as_secs_f64() / (tau.as_secs_f64() + dt.as_secs_f64())).max(1.0 / self.seen as f64);
                prev + alpha * (e - prev)
            }
        };
        self.filtered = Some(f);
        if (f - self.reference).abs() > threshold.0 {
            self.outside_for += dt;
            if self.outside_for >= self.persist {
                return Some((Bits(self.reference), Bits(f)));
            }
        } else {
            self.outside_for = Duration::ZERO;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TICK: Duration = Duration::from_millis(100);

    fn watch() -> EntropyWatch {
        let mut w = EntropyWatch::new(Duration::from_secs(1), Duration::from_millis(300), Bits(0.0));
        for _ in 0..50 {
            w.update(Some(Bits(6.0)), TICK, Bits(100.0));
        }
        w.rebase();
        w
    }

    #[test]
    fn shifts_larger_than_the_threshold_trigger_and_smaller_ones_do_not() {
        // (step in bits, threshold, expect a trigger within 5 s)
        let table = [(0.8, 0.25, true), (0.3, 0.25, true), (0.2, 0.25, false), (-0.8, 0.25, true), (0.5, 1.0, false)];
        for (step, threshold, expect) in table {
            let mut w = watch();
            let fired = (0..50).any(|_| w.update(Some(Bits(6.0 + step)), TICK, Bits(threshold)).is_some());
            assert_eq!(fired, expect, "step {step} threshold {threshold}");
        }
    }

    #[test]
    fn noise_alone_does_not_trigger_but_a_real_shift_still_does() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        // (relative noise on 7.4 bits, AR(1) coefficient): white, and correlated from tick to tick
        // (consecutive differences see only sqrt(1 - rho) of such noise).
        for (relative, rho) in [(0.05, 0.0), (0.03, 0.8), (0.02, 0.9)] {
            let mut rng = rand::rngs::SmallRng::seed_from_u64(3);
            let white = Normal::new(0.0, 7.4 * relative).expect("finite");
            let mut drift = 0.0;
            let mut noise = move || {
                drift = rho * drift + (1.0f64 - rho * rho).sqrt() * white.sample(&mut rng);
                drift
            };
            let mut w = EntropyWatch::new(Duration::from_secs(1), Duration::from_millis(500), Bits(0.0));
            for _ in 0..100 {
                w.update(Some(Bits(7.4 + noise())), TICK, Bits(0.25));
            }
            w.rebase();
            // Ten minutes of noise: no trigger.
            for i in 0..6000 {
                let t = w.update(Some(Bits(7.4 + noise())), TICK, Bits(0.25));
                assert!(
                    t.is_none(),
                    "noise {relative} rho {rho}, tick {i}: {t:?}, tau {:?}",
                    w.tau_for(TICK, Bits(0.25))
                );
            }
            // The scene changes by 0.8 bits: a trigger within twenty seconds.
            let fired = (0..200).any(|_| w.update(Some(Bits(6.6 + noise())), TICK, Bits(0.25)).is_some());
            assert!(fired, "noise {relative} rho {rho}");
        }
    }

    #[test]
    fn a_window_longer_than_the_ceiling_or_a_vanishing_threshold_is_smoothed_not_a_panic() {
        // (window, threshold): found by the API fuzzer, a measure_ms above 8 s once made
        // `clamp(min > max)` panic the robot.
        let table = [(8_489, 0.25), (60_000, 0.25), (100, f64::MIN_POSITIVE), (100, 5e-324), (60_000, 1e300)];
        for (window_ms, threshold) in table {
            let tau = Duration::from_millis(window_ms);
            let mut w = EntropyWatch::new(tau, Duration::from_millis(500), Bits(0.0));
            for i in 0..40 {
                w.update(Some(Bits(6.0 + f64::from(i % 3) * 0.4)), TICK, Bits(threshold));
            }
            let got = w.tau_for(TICK, Bits(threshold));
            assert!(got >= tau && got <= MAX_TAU.max(tau), "window {window_ms} ms, threshold {threshold}: tau {got:?}");
        }
    }

    proptest::proptest! {
        /// Whatever a valid configuration and a finite scene feed it, the filter answers and its
        /// time constant stays between the configured window and the ceiling.
        #[test]
        fn any_window_threshold_and_scene_keep_the_filter_bounded(
            window_ms in 100u64..=60_000,
            threshold in proptest::num::f64::POSITIVE,
            readings in proptest::collection::vec(0.0f64..64.0, 1..60),
        ) {
            let tau = Duration::from_millis(window_ms);
            let mut w = EntropyWatch::new(tau, Duration::from_millis(100), Bits(0.0));
            for r in &readings {
                w.update(Some(Bits(*r)), TICK, Bits(threshold));
            }
            let got = w.tau_for(TICK, Bits(threshold));
            proptest::prop_assert!(got >= tau && got <= MAX_TAU.max(tau), "tau {:?}", got);
            let f = w.filtered().map(|b| b.0);
            proptest::prop_assert!(f.is_some_and(|f| (0.0..64.0).contains(&f)), "filtered {:?}", f);
        }
    }

    #[test]
    fn a_non_finite_reading_leaves_the_filter_as_it_was() {
        let mut w = watch();
        let before = w.filtered();
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(w.update(Some(Bits(bad)), TICK, Bits(0.25)).is_none());
            assert_eq!(w.filtered(), before, "after {bad}");
        }
    }

    #[test]
    fn a_single_outlier_does_not_trigger() {
        let mut w = watch();
        assert!(w.update(Some(Bits(9.0)), TICK, Bits(0.25)).is_none());
        for _ in 0..20 {
            assert!(w.update(Some(Bits(6.0)), TICK, Bits(0.25)).is_none());
        }
    }

    #[test]
    fn invalid_readings_are_dropped_and_reported() {
        let obs = Observation {
            cpu_power: Some(Watts(f64::NAN)),
            motor_power: Some(Watts(-1.0)),
            speed: Some(MetresPerSecond(0.5)),
            throughput: Some(1.2),
            entropy: Some(Bits(f64::INFINITY)),
            utilisation: Some(0.5),
            ..Observation::default()
        };
        let mut events = Vec::new();
        let r = Reading::sanitise(&obs, &mut events);
        assert_eq!(r.cpu_power, None);
        assert_eq!(r.motor_power, None);
        assert_eq!(r.throughput, None);
        assert_eq!(r.entropy, None);
        assert_eq!(r.speed, Some(MetresPerSecond(0.5)));
        assert_eq!(r.utilisation, Some(0.5));
        let fields: Vec<_> = events
            .iter()
            .map(|e| match e {
                ControlEvent::InvalidReading { field } => *field,
                other => panic!("unexpected {other:?}"),
            })
            .collect();
        assert_eq!(fields, ["cpu_power", "motor_power", "throughput", "entropy"]);
        assert_eq!(r.total_power(), None);
    }
}
