//! The simulated robot: drives a path, turns knob settings into readings, keeps the ground truth.

use super::{App, Environment, Profile, UtilisationReading, physics};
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
    /// The AR(1) state of each reading's noise, by [`Channel`].
    drift: [f64; CHANNELS],
    /// Per segment: how far the entropy reading sits from the segment's entropy.
    entropy_offsets: Vec<f64>,
    last: Truth,
    total_energy: Joules,
}

/// The readings that carry noise, each with its own (possibly correlated) noise process.
#[derive(Debug, Clone, Copy)]
enum Channel {
    Cpu,
    Motor,
    Base,
    Speed,
    Entropy,
    EventRate,
    Utilisation,
}
const CHANNELS: usize = 7;

impl SimRobot {
    /// A robot at rest at the start of `env`. With `looping` the path repeats forever (the demo).
    pub fn new(profile: Profile, app: App, env: Environment, seed: u64, looping: bool) -> Self {
        let noise = profile.noise;
        // The scene's offsets come from their own stream, so that they do not depend on the noise.
        let scatter = profile.sensors.entropy_scatter.0;
        let mut scene = SmallRng::seed_from_u64(seed ^ 0x5eed_e7a0_5ca7_7e25);
        let normal = Normal::new(0.0, scatter.max(0.0)).expect("validated: finite and >= 0");
        let entropy_offsets =
            env.segments.iter().map(|_| if scatter > 0.0 { normal.sample(&mut scene) } else { 0.0 }).collect();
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
            drift: [0.0; CHANNELS],
            entropy_offsets,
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

    /// `x` read with relative noise: white by default, AR(1) with the profile's correlation (the
    /// stationary standard deviation stays the profile's noise).
    fn noisy(&mut self, channel: Channel, x: f64) -> f64 {
        if self.noise == 0.0 {
            return x;
        }
        let rho = self.profile.sensors.noise_correlation;
        let n = Normal::new(0.0, self.noise).expect("noise is finite and >= 0");
        let e = &mut self.drift[channel as usize];
        *e = rho * *e + (1.0 - rho * rho).sqrt() * n.sample(&mut self.rng);
        (x * (1.0 + *e)).max(0.0)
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
        let utilisation = match self.profile.sensors.utilisation {
            UtilisationReading::Exact => Some(s.utilisation),
            UtilisationReading::Noisy => Some(self.noisy(Channel::Utilisation, s.utilisation).min(1.0)),
            UtilisationReading::Absent => None,
        };
        let (segment, _) = self.env.index_at(self.position());
        let entropy = (t.entropy.0 + self.entropy_offsets.get(segment).copied().unwrap_or(0.0)).max(0.0);
        Observation {
            dt,
            cell: self.cell,
            cpu_power: Some(Watts(self.noisy(Channel::Cpu, s.cpu_w))),
            motor_power: Some(Watts(self.noisy(Channel::Motor, s.motor_w))),
            base_power: Some(Watts(self.noisy(Channel::Base, s.base_w))),
            speed: Some(MetresPerSecond(self.noisy(Channel::Speed, t.speed.0))),
            throughput: Some(s.throughput),
            entropy: Some(Bits(self.noisy(Channel::Entropy, entropy))),
            event_rate: Some(EventsPerSecond(self.noisy(Channel::EventRate, s.event_rate))),
            utilisation,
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
        let mut s = physics::state(&self.profile, &self.app, self.cell.freq, v_mean, epm);
        if h > 0.0 {
            s.motor_w += physics::acceleration_energy(&self.profile, v0, self.speed) / h;
        }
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
    fn the_departures_from_the_simple_model_show_in_the_readings_and_the_truth() {
        let tick = Duration::from_millis(100);
        let drive = |p: Profile, cell: Cell, ticks: usize| {
            let app = p.app("corners").expect("app").clone();
            let mut r = SimRobot::new(p, app, builtin_environments()[1].clone(), 1, false);
            r.apply(cell).expect("in grid");
            let mut last = Observation::default();
            for _ in 0..ticks {
                r.advance(tick);
                last = r.observe(tick);
            }
            (r, last)
        };
        // Kinetic energy: a heavier robot pays it once, on the way up to speed.
        let mut heavy = Profile::tx2();
        heavy.motor.mass_kg = 10.0;
        let cell = Cell::new(11, 12);
        let (light, _) = drive(Profile::tx2(), cell, 50);
        let (heavy_robot, obs) = drive(heavy, cell, 50);
        let extra = heavy_robot.total_energy().0 - light.total_energy().0;
        assert!((extra - 0.5 * 10.0 * 1.5 * 1.5).abs() < 0.05, "{extra} J");
        assert_eq!(obs.motor_power, light.truth().state.map(|s| Watts(s.motor_w)), "steady again");
        // No utilisation reading; a camera bus that saturates.
        let mut p = Profile::tx2();
        p.sensors.utilisation = UtilisationReading::Absent;
        p.camera.max_rate = Some(1e5);
        let (_, obs) = drive(p, Cell::new(11, 6), 30);
        assert_eq!(obs.utilisation, None);
        let rate = obs.event_rate.expect("read").0;
        let raw = 173_000.0 * 0.5;
        assert!((rate - raw / (1.0 + raw / 1e5)).abs() < 1.0, "{rate}");
        // Entropy off its segment's value by a seeded offset, the same for every policy.
        let mut p = Profile::tx2();
        p.sensors.entropy_scatter = Bits(0.3);
        let (_, a) = drive(p.clone(), Cell::new(11, 6), 5);
        let (_, b) = drive(p, Cell::new(3, 2), 5);
        let offset = a.entropy.expect("read").0 - 6.54;
        assert!(offset.abs() > 1e-6 && offset.abs() < 1.5, "{offset}");
        assert_eq!(a.entropy, b.entropy);
    }

    #[test]
    fn knobs_refuse_values_outside_the_grid() {
        let mut r = robot(0, "corners", 1, 0.0);
        assert!(r.set_frequency(12).is_err());
        assert!(r.set_level(13).is_err());
        assert!(r.apply(Cell::new(3, 3)).is_ok());
    }
}
