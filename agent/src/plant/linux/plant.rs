//! The Linux plant: the cpufreq knob and a CPU power rail on sysfs, the motors and the vision app
//! as signals on Zenoh (`robot/<id>/motor/{cmd,state}`, `robot/<id>/vision/state`). A signal older
//! than the staleness limit reads as "not measured": the controller's guard then falls back to the
//! safe values and says why, and the agent keeps running.

use super::cpufreq::Knob;
use super::power::Rail;
use crate::control::{Cell, Grid, Observation};
use crate::plant::{FrequencyKnob, MotorDrive, Plant, PlantError, Sensors};
use crate::units::{Bits, EventsPerSecond, Metres, MetresPerSecond, Watts};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The latest peripheral readings, written by the Zenoh subscribers.
#[derive(Debug, Default)]
pub struct Signals {
    pub motor: Option<(Instant, f64, f64)>,
    pub vision: Option<VisionReading>,
}

/// The vision app's latest state and when it arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisionReading {
    pub at: Instant,
    pub throughput: f64,
    pub entropy_bits: f64,
    pub event_rate: f64,
    /// What the state was measured over, ending at `at` (zero when the app did not say).
    pub window: Duration,
}

/// After a frequency change, a vision window must also begin this much later to count as the new
/// frequency's: the kernel's switch and the app's own reading of it.
const FREQUENCY_SETTLE: Duration = Duration::from_millis(30);

/// Where speed commands go (the Zenoh publisher's side of a channel).
pub type MotorSink = tokio::sync::watch::Sender<f64>;

/// A real robot.
#[derive(Debug)]
pub struct LinuxPlant {
    grid: Grid,
    knob: Knob,
    cpu_rail: Rail,
    signals: Arc<Mutex<Signals>>,
    motor: MotorSink,
    stale_after: Duration,
    cell: Cell,
    /// When the frequency last changed: a vision window that began before it mixes two
    /// configurations, and its throughput is neither's.
    freq_changed: Option<Instant>,
    odometer: f64,
    last_error: Option<String>,
}

impl LinuxPlant {
    /// A plant over `knob` and `cpu_rail`, with motor levels `speeds`.
    pub fn new(
        knob: Knob,
        cpu_rail: Rail,
        speeds: Vec<MetresPerSecond>,
        signals: Arc<Mutex<Signals>>,
        motor: MotorSink,
        stale_after: Duration,
    ) -> Self {
        let grid = Grid { freqs: knob.frequencies().to_vec(), speeds };
        let cell = Cell::new(grid.max_freq(), 0);
        Self {
            grid,
            knob,
            cpu_rail,
            signals,
            motor,
            stale_after,
            cell,
            freq_changed: None,
            odometer: 0.0,
            last_error: None,
        }
    }

    /// The last sensor error, if any (for the log).
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    /// Puts the original governor and limits back.
    pub fn restore(&mut self) -> Result<(), super::SysfsError> {
        self.knob.restore()
    }
}

impl FrequencyKnob for LinuxPlant {
    fn set_frequency(&mut self, freq: usize) -> Result<(), PlantError> {
        let f = *self.grid.freqs.get(freq).ok_or_else(|| PlantError::Refused {
            knob: "cpu frequency",
            value: format!("index {freq}"),
            reason: "outside the policy's table".into(),
        })?;
        match self.knob.set(f) {
            Ok(None) => {}
            Ok(Some(actual)) => {
                tracing::warn!(asked = f.0, actual = actual.0, "scaling_cur_freq differs from the request")
            }
            Err(e) => {
                return Err(PlantError::Refused { knob: "cpu frequency", value: f.to_string(), reason: e.to_string() });
            }
        }
        if self.cell.freq != freq {
            self.freq_changed = Some(Instant::now());
        }
        self.cell.freq = freq;
        Ok(())
    }
}

impl MotorDrive for LinuxPlant {
    fn set_level(&mut self, level: usize) -> Result<(), PlantError> {
        let v = self.grid.speeds.get(level).ok_or_else(|| PlantError::Refused {
            knob: "motor level",
            value: format!("index {level}"),
            reason: "outside the motor's levels".into(),
        })?;
        let _ = self.motor.send(v.0);
        self.cell.level = level;
        Ok(())
    }
}

impl Sensors for LinuxPlant {
    fn observe(&mut self, dt: Duration) -> Observation {
        let now = Instant::now();
        let cpu = match self.cpu_rail.read(dt) {
            Ok(w) => w,
            Err(e) => {
                self.last_error = Some(e.to_string());
                None
            }
        };
        let s = self.signals.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let fresh = |t: Instant| now.duration_since(t) <= self.stale_after;
        let motor = s.motor.filter(|m| fresh(m.0));
        let vision = s.vision.filter(|v| fresh(v.at));
        drop(s);
        // The scene is the scene whatever the frequency; the throughput and the event rate are
        // the configuration's only over a window that began after the frequency changed.
        // An app that does not say its window is taken as instantaneous.
        let of_this_frequency = vision.is_some_and(|v| match (self.freq_changed, v.at.checked_sub(v.window)) {
            (Some(changed), Some(began)) if !v.window.is_zero() => began >= changed + FREQUENCY_SETTLE,
            _ => true,
        });
        let measured = vision.filter(|_| of_this_frequency);
        if let Some((_, v, _)) = motor {
            self.odometer += v.max(0.0) * dt.as_secs_f64();
        }
        Observation {
            dt,
            cell: self.cell,
            cpu_power: cpu,
            motor_power: motor.map(|m| Watts(m.2)),
            base_power: None,
            speed: motor.map(|m| MetresPerSecond(m.1)),
            throughput: measured.map(|v| v.throughput),
            entropy: vision.map(|v| Bits(v.entropy_bits)),
            event_rate: measured.map(|v| EventsPerSecond(v.event_rate)),
            utilisation: None,
            odometer: Metres(self.odometer),
        }
    }
}

impl Plant for LinuxPlant {
    fn grid(&self) -> &Grid {
        &self.grid
    }

    fn advance(&mut self, _dt: Duration) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::linux::{cpufreq, power};

    #[test]
    fn missing_rails_and_stale_signals_read_as_not_measured() {
        let t = tempfile::tempdir().expect("dir");
        cpufreq::tests::fake_policy(t.path(), 0, Some(&[345_600, 2_035_200]), "userspace", "schedutil");
        let dev = t.path().join("sys/bus/i2c/drivers/ina3221x/0-0040/iio:device0");
        std::fs::create_dir_all(&dev).expect("dir");
        std::fs::write(dev.join("rail_name_1"), "VDD_SYS_CPU\n").expect("write");
        std::fs::write(dev.join("in_power1_input"), "2000\n").expect("write");
        let knob = cpufreq::Knob::open(cpufreq::discover(t.path()).expect("found").remove(0)).expect("knob");
        let rail = power::by_label(&power::discover(t.path()), "VDD_SYS_CPU").expect("rail");
        let signals = Arc::new(Mutex::new(Signals::default()));
        let (tx, rx) = tokio::sync::watch::channel(0.0);
        let mut p = LinuxPlant::new(
            knob,
            rail,
            vec![MetresPerSecond(0.2), MetresPerSecond(0.4)],
            signals.clone(),
            tx,
            Duration::from_millis(200),
        );
        signals.lock().expect("lock").motor = Some((Instant::now(), 0.2, 3.0));
        let reading = |at: Instant, window_ms: u64| VisionReading {
            at,
            throughput: 0.5,
            entropy_bits: 6.0,
            event_rate: 1e4,
            window: Duration::from_millis(window_ms),
        };
        signals.lock().expect("lock").vision = Some(reading(Instant::now() - Duration::from_secs(5), 0));
        let o = p.observe(Duration::from_millis(100));
        assert_eq!(o.cpu_power, Some(Watts(2.0)));
        assert_eq!(o.speed, Some(MetresPerSecond(0.2)));
        assert_eq!(o.throughput, None, "a stale vision signal is not measured");
        std::fs::remove_file(dev.join("in_power1_input")).expect("rm");
        let o = p.observe(Duration::from_millis(100));
        assert_eq!(o.cpu_power, None);
        assert!(p.last_error().is_some_and(|e| e.contains("in_power1_input")), "{:?}", p.last_error());
        p.set_level(1).expect("level");
        assert_eq!(*rx.borrow(), 0.4, "the speed command goes out");
        assert!(p.set_level(5).is_err());

        // A window that began before a frequency change measures neither frequency: its scene
        // counts, its throughput and rate do not, until a window that began after it arrives.
        signals.lock().expect("lock").vision = Some(reading(Instant::now(), 100));
        assert_eq!(p.observe(Duration::from_millis(100)).throughput, Some(0.5), "no change yet");
        p.set_frequency(0).expect("frequency");
        signals.lock().expect("lock").vision = Some(reading(Instant::now(), 100));
        let o = p.observe(Duration::from_millis(100));
        assert_eq!((o.throughput, o.event_rate, o.entropy), (None, None, Some(Bits(6.0))), "a mixed window");
        let later = Instant::now() + Duration::from_millis(200);
        signals.lock().expect("lock").vision = Some(reading(later, 100));
        assert_eq!(p.observe(Duration::from_millis(100)).throughput, Some(0.5), "a window wholly after it");
        p.set_frequency(0).expect("the same frequency");
        assert_eq!(
            p.observe(Duration::from_millis(100)).throughput,
            Some(0.5),
            "setting the same frequency is no change"
        );
        signals.lock().expect("lock").vision = Some(reading(Instant::now(), 0));
        assert_eq!(
            p.observe(Duration::from_millis(100)).throughput,
            Some(0.5),
            "an app without a window: instantaneous"
        );
    }
}
