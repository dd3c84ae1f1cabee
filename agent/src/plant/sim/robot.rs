//! The simulated robot: drives a path, turns knob settings into readings, keeps the ground truth.

use super::{App, Environment, Profile, physics};
use crate::control::{Cell, Grid, Observation};
use crate::plant::{FrequencyKnob, MotorDrive, Plant, PlantError, Sensors};
use crate::units::{Bits, EventsPerSecond, Joules, Metres, MetresPerSecond, Watts};
use rand::SeedableRng;
use rand::rngs::SmallRng;
use rand_distr::{Distribution, Normal};
use std::time::Duration;

/// What really happened over one tick (the controller never sees it).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Truth {
    pub energy: Joules,
    pub distance: Metres,
    pub throughput: f64,
    pub state: Option<physics::State>,
    pub speed: MetresPerSecond,
    pub entropy: Bits,
}

/// A simulated robot on a path. Seeded: the same seed, profile and commands give the same readings.
#[derive(Debug)]
pub struct SimRobot {
    profile: Profile,
    app: App,
    env: Environment,
    looping: bool,
    cell: Cell,
    speed: f64,
    odometer: f64,
    noise: f64,
    rng: SmallRng,
    last: Truth,
    total_energy: Joules,
}

impl SimRobot {
    /// A robot at rest at the start of `env`. With `looping` the path repeats forever (the demo).
    pub fn new(profile: Profile, app: App, env: Environment, seed: u64, looping: bool) -> Self {
        let noise = profile.noise;
        Self {
            cell: Cell::new(profile.grid.max_freq(), 0),
            profile,
            app,
            env,
            looping,
            speed: 0.0,
            odometer: 0.0,
            noise,
            rng: SmallRng::seed_from_u64(seed),
            last: Truth::default(),
            total_energy: Joules::ZERO,
        }
    }

    /// Overrides the profile's reading noise (relative standard deviation).
    pub fn with_noise(mut self, noise: f64) -> Self {
        self.noise = noise.max(0.0);
        self
    }

    /// The profile the robot was built from.
    pub fn profile(&self) -> &Profile {
        &self.profile
    }

    /// The app it runs.
    pub fn app(&self) -> &App {
        &self.app
    }

    /// The path it drives.
    pub fn environment(&self) -> &Environment {
        &self.env
    }

    /// Distance driven.
    pub fn odometer(&self) -> Metres {
        Metres(self.odometer)
    }

    /// The truth of the last tick.
    pub fn truth(&self) -> Truth {
        self.last
    }

    /// Energy drawn since the start.
    pub fn total_energy(&self) -> Joules {
        self.total_energy
    }

    fn position(&self) -> Metres {
        let len = self.env.length().0;
        if self.looping && len > 0.0 { Metres(self.odometer % len) } else { Metres(self.odometer) }
    }

    fn noisy(&mut self, x: f64) -> f64 {
        if self.noise == 0.0 {
            return x;
        }
        let n = Normal::new(0.0, self.noise).expect("noise is finite and >= 0");
        (x * (1.0 + n.sample(&mut self.rng))).max(0.0)
    }
}

impl FrequencyKnob for SimRobot {
    fn set_frequency(&mut self, freq: usize) -> Result<(), PlantError> {
        if freq >= self.profile.grid.freqs.len() {
            return Err(PlantError::Refused {
                knob: "cpu frequency",
                value: format!("index {freq}"),
                reason: format!("the table has {} frequencies", self.profile.grid.freqs.len()),
            });
        }
        self.cell.freq = freq;
        Ok(())
    }
}

impl MotorDrive for SimRobot {
    fn set_level(&mut self, level: usize) -> Result<(), PlantError> {
        if level >= self.profile.grid.speeds.len() {
            return Err(PlantError::Refused {
                knob: "motor level",
                value: format!("index {level}"),
                reason: format!("the motor has {} levels", self.profile.grid.speeds.len()),
            });
        }
        self.cell.level = level;
        Ok(())
    }
}

impl Sensors for SimRobot {
    fn observe(&mut self, dt: Duration) -> Observation {
        let t = self.last;
        let Some(s) = t.state else {
            return Observation { dt, cell: self.cell, odometer: self.odometer(), ..Observation::default() };
        };
        Observation {
            dt,
            cell: self.cell,
            cpu_power: Some(Watts(self.noisy(s.cpu_w))),
            motor_power: Some(Watts(self.noisy(s.motor_w))),
            base_power: Some(Watts(self.noisy(s.base_w))),
            speed: Some(MetresPerSecond(self.noisy(t.speed.0))),
            throughput: Some(s.throughput),
            entropy: Some(Bits(self.noisy(t.entropy.0))),
            event_rate: Some(EventsPerSecond(self.noisy(s.event_rate))),
            utilisation: Some(s.utilisation),
            odometer: self.odometer(),
        }
    }
}

impl Plant for SimRobot {
    fn grid(&self) -> &Grid {
        &self.profile.grid
    }

    fn advance(&mut self, dt: Duration) {
        let h = dt.as_secs_f64();
        let target = self.profile.grid.speed(self.cell).0;
        let lag = self.profile.motor.lag_s;
        let v0 = self.speed;
        // Exact first-order response and its mean over the tick.
        let decay = (-h / lag).exp();
        self.speed = target + (v0 - target) * decay;
        let v_mean = if h > 0.0 { target + (v0 - target) * lag / h * (1.0 - decay) } else { v0 };
        let (segment, _) = self.env.segment_at(self.position());
        let (epm, entropy) = (segment.events_per_metre, segment.entropy);
        let s = physics::state(&self.profile, &self.app, self.cell.freq, v_mean, epm);
        let energy = Joules(s.total_w() * h);
        let distance = Metres(v_mean * h);
        self.odometer += distance.0;
        self.total_energy += energy;
        self.last = Truth {
            energy,
            distance,
            throughput: s.throughput,
            state: Some(s),
            speed: MetresPerSecond(v_mean),
            entropy,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::sim::builtin_environments;

    fn robot(env: usize, app: &str, seed: u64, noise: f64) -> SimRobot {
        let p = Profile::tx2();
        let a = p.app(app).expect("app").clone();
        SimRobot::new(p, a, builtin_environments()[env].clone(), seed, false).with_noise(noise)
    }

    #[test]
    fn speed_follows_the_level_with_a_first_order_lag() {
        let mut r = robot(0, "corners", 1, 0.0);
        r.apply(Cell::new(11, 6)).expect("in grid");
        let tick = Duration::from_millis(100);
        r.advance(tick);
        let first = r.truth().speed.0;
        for _ in 0..10 {
            r.advance(tick);
        }
        assert!(first > 0.0 && first < 0.5, "{first}");
        assert!((r.truth().speed.0 - 0.5).abs() < 1e-3);
    }

    #[test]
    fn the_same_seed_gives_the_same_readings_and_another_seed_others() {
        let run = |seed| {
            let mut r = robot(1, "corners", seed, 0.05);
            r.apply(Cell::new(8, 2)).expect("in grid");
            (0..20)
                .map(|_| {
                    r.advance(Duration::from_millis(100));
                    r.observe(Duration::from_millis(100)).cpu_power.expect("read").0
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
    }

    #[test]
    fn hs_loses_events_in_every_environment_and_app() {
        let p = Profile::tx2();
        let hs = Cell::new(p.grid.max_freq(), p.grid.max_level());
        for env in builtin_environments() {
            for app in &p.apps {
                for seg in &env.segments {
                    let (thr, _) = physics::steady(&p, app, hs, seg.events_per_metre);
                    assert!(thr < 1.0, "{} {}: {thr}", env.name, app.name);
                }
            }
        }
    }

    #[test]
    fn knobs_refuse_values_outside_the_grid() {
        let mut r = robot(0, "corners", 1, 0.0);
        assert!(r.set_frequency(12).is_err());
        assert!(r.set_level(13).is_err());
        assert!(r.apply(Cell::new(3, 3)).is_ok());
    }
}
