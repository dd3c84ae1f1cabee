//! Simulated robot profiles and environments: TOML files, validated into domain types.

use crate::control::Grid;
use crate::units::{Bits, Khz, Metres, MetresPerSecond, Watts};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The built-in profile's TOML text.
pub const TX2_TOML: &str = include_str!("../../../profiles/tx2.toml");
/// The `paper-fit` profile's TOML text (`fleet-agent calibrate --to-paper` writes it).
pub const PAPER_FIT_TOML: &str = include_str!("../../../profiles/paper-fit.toml");
/// The `tx2-rust` profile's apps (the rest is `tx2`'s): the costs of our own vision apps.
pub const TX2_RUST_APPS_TOML: &str = include_str!("../../../profiles/tx2-rust-apps.toml");
/// The built-in environments' TOML text.
pub const ENVIRONMENTS_TOML: &str = include_str!("../../../profiles/environments.toml");

/// A profile or environment file that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read { path: String, source: std::io::Error },
    /// The file is not valid TOML of the expected shape.
    #[error("{origin}: {source}")]
    Parse { origin: String, source: Box<toml::de::Error> },
    /// A value is outside what the simulator accepts.
    #[error("{origin}: {field} {problem}")]
    Invalid { origin: String, field: String, problem: String },
    /// A name that is neither built in nor a file.
    #[error("unknown {what} {name:?} (built in: {known})")]
    Unknown { what: &'static str, name: String, known: String },
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct ProfileFile {
    name: String,
    tick_s: f64,
    base_power_w: f64,
    #[serde(default)]
    noise: f64,
    cpu: CpuFile,
    motor: MotorFile,
    #[serde(default)]
    camera: CameraFile,
    #[serde(default)]
    sensors: SensorsFile,
    apps: Vec<AppFile>,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct CameraFile {
    #[serde(default = "one")]
    speed_exponent: f64,
    max_events_per_s: Option<f64>,
}

impl Default for CameraFile {
    fn default() -> Self {
        Self { speed_exponent: 1.0, max_events_per_s: None }
    }
}

#[derive(Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct SensorsFile {
    #[serde(default)]
    utilisation: UtilisationReading,
    #[serde(default)]
    noise_correlation: f64,
    #[serde(default)]
    entropy_scatter_bits: f64,
}

fn one() -> f64 {
    1.0
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct CpuFile {
    freqs_khz: Vec<u32>,
    volts: Vec<f64>,
    idle_w: f64,
    capacitance_f: f64,
    leakage_w_per_v3: f64,
    ipc: Option<Vec<f64>>,
    #[serde(default)]
    stall_us_per_event: f64,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct MotorFile {
    speeds_mps: Vec<f64>,
    p0_w: f64,
    a_w_per_mps: f64,
    b_w_per_mps2: f64,
    lag_s: f64,
    #[serde(default)]
    mass_kg: f64,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct AppFile {
    name: String,
    cycles_per_event: f64,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct EnvironmentsFile {
    environments: Vec<EnvironmentFile>,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct EnvironmentFile {
    name: String,
    segments: Vec<SegmentFile>,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct SegmentFile {
    length_m: f64,
    entropy_bits: f64,
    events: f64,
}

/// CPU power and capacity model: P = idle + C V^2 f u + k V^3. An event takes
/// `cycles / (f x ipc) + stall_s` seconds: the stall (memory) does not shrink with the clock, so
/// capacity saturates with frequency when it is not zero.
#[derive(Debug, Clone, PartialEq)]
pub struct CpuModel {
    pub volts: Vec<f64>,
    pub ipc: Vec<f64>,
    pub idle: Watts,
    pub capacitance_f: f64,
    pub leakage_w_per_v3: f64,
    pub stall_s: f64,
}

/// Motor power P = p0 + a v + b v^2 with a first-order speed lag; speeding up also pays the kinetic
/// energy of `mass_kg` (braking gives nothing back).
#[derive(Debug, Clone, PartialEq)]
pub struct MotorModel {
    pub p0: Watts,
    pub a: f64,
    pub b: f64,
    pub lag_s: f64,
    pub mass_kg: f64,
}

/// Events arriving per second at speed v: `events_per_metre x v^speed_exponent` (v in m/s, so
/// events per metre is the density at 1 m/s), then limited by the camera's bus as
/// `r / (1 + r / max_rate)`. The defaults (1, no limit) make the rate proportional to speed.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    pub speed_exponent: f64,
    pub max_rate: Option<f64>,
}

/// How the robot reports its vision app's CPU load.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum UtilisationReading {
    /// The true busy fraction (the simple model).
    #[default]
    Exact,
    /// With the profile's reading noise, like every other reading.
    Noisy,
    /// Not reported (the Linux plant has no per-app busy fraction).
    Absent,
}

/// How the sensors depart from the truth beyond white noise.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorModel {
    pub utilisation: UtilisationReading,
    /// AR(1) coefficient of every reading's noise, in [0, 1): 0 is white noise.
    pub noise_correlation: f64,
    /// Standard deviation of a per-segment offset of the entropy reading, so that entropy maps to
    /// event density with scatter: equal entropies may hide different densities.
    pub entropy_scatter: Bits,
}

/// A vision app by its cost per event.
#[derive(Debug, Clone, PartialEq)]
pub struct App {
    pub name: String,
    pub cycles_per_event: f64,
}

/// A simulated robot.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    pub name: String,
    pub tick_s: f64,
    pub base_power: Watts,
    pub noise: f64,
    pub grid: Grid,
    pub cpu: CpuModel,
    pub motor: MotorModel,
    pub camera: CameraModel,
    pub sensors: SensorModel,
    pub apps: Vec<App>,
}

/// A stretch of path with constant complexity.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    pub length: Metres,
    pub entropy: Bits,
    pub events_per_metre: f64,
}

/// A path: segments driven in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Environment {
    pub name: String,
    pub segments: Vec<Segment>,
}

impl Environment {
    /// Total path length.
    pub fn length(&self) -> Metres {
        Metres(self.segments.iter().map(|s| s.length.0).sum())
    }

    /// The segment at distance `d` from the start (the last one past the end), and where it ends.
    pub fn segment_at(&self, d: Metres) -> (&Segment, Metres) {
        let (i, end) = self.index_at(d);
        (&self.segments[i], end)
    }

    /// The index of the segment at distance `d` (the last one past the end), and where it ends.
    pub fn index_at(&self, d: Metres) -> (usize, Metres) {
        let mut end = 0.0;
        for (i, s) in self.segments.iter().enumerate() {
            end += s.length.0;
            if d.0 < end {
                return (i, Metres(end));
            }
        }
        (self.segments.len().saturating_sub(1), Metres(end))
    }
}

struct Check<'a> {
    origin: &'a str,
}

impl Check<'_> {
    fn fail(&self, field: impl Into<String>, problem: impl Into<String>) -> ProfileError {
        ProfileError::Invalid { origin: self.origin.to_owned(), field: field.into(), problem: problem.into() }
    }

    fn positive(&self, field: &str, v: f64) -> Result<f64, ProfileError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.fail(field, format!("must be a positive number, got {v}")))
        }
    }

    fn non_negative(&self, field: &str, v: f64) -> Result<f64, ProfileError> {
        if v.is_finite() && v >= 0.0 { Ok(v) } else { Err(self.fail(field, format!("must be >= 0, got {v}"))) }
    }

    fn ascending(&self, field: &str, v: &[f64]) -> Result<(), ProfileError> {
        if v.is_empty() {
            return Err(self.fail(field, "must not be empty"));
        }
        if v.windows(2).any(|w| w[0].partial_cmp(&w[1]) != Some(std::cmp::Ordering::Less)) {
            return Err(self.fail(field, "must be strictly increasing"));
        }
        Ok(())
    }
}

impl Profile {
    /// The built-in `tx2` profile.
    pub fn tx2() -> Profile {
        Self::from_toml(TX2_TOML, "built-in tx2").expect("the built-in profile is valid")
    }

    /// The built-in `tx2-rust` profile: `tx2` with the costs per event of our own vision apps.
    pub fn tx2_rust() -> Profile {
        #[derive(Deserialize)]
        struct Apps {
            apps: Vec<AppFile>,
        }
        let apps: Apps = toml::from_str(TX2_RUST_APPS_TOML).expect("the built-in apps are valid");
        let apps = apps.apps.into_iter().map(|a| App { name: a.name, cycles_per_event: a.cycles_per_event }).collect();
        Profile { name: "tx2-rust".into(), apps, ..Self::tx2() }
    }

    /// `tx2`, `tx2-rust`, `paper-fit` or a profile file.
    pub fn load(name_or_path: &str) -> Result<Profile, ProfileError> {
        match name_or_path {
            "tx2" => return Ok(Self::tx2()),
            "tx2-rust" => return Ok(Self::tx2_rust()),
            "paper-fit" => return Self::from_toml(PAPER_FIT_TOML, "built-in paper-fit"),
            _ => {}
        }
        let text = read(Path::new(name_or_path))?;
        Self::from_toml(&text, name_or_path)
    }

    /// Parses and validates profile TOML; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Profile, ProfileError> {
        let f: ProfileFile =
            toml::from_str(text).map_err(|e| ProfileError::Parse { origin: origin.to_owned(), source: Box::new(e) })?;
        let c = Check { origin };
        let n = f.cpu.freqs_khz.len();
        let freqs: Vec<f64> = f.cpu.freqs_khz.iter().map(|&k| f64::from(k)).collect();
        c.ascending("cpu.freqs_khz", &freqs)?;
        if f.cpu.freqs_khz[0] == 0 {
            return Err(c.fail("cpu.freqs_khz", "must be above 0"));
        }
        if f.cpu.volts.len() != n {
            return Err(
                c.fail("cpu.volts", format!("needs one voltage per frequency ({n}), got {}", f.cpu.volts.len()))
            );
        }
        for (i, &v) in f.cpu.volts.iter().enumerate() {
            c.positive(&format!("cpu.volts[{i}]"), v)?;
        }
        let ipc = f.cpu.ipc.unwrap_or_else(|| vec![1.0; n]);
        if ipc.len() != n {
            return Err(c.fail("cpu.ipc", format!("needs one value per frequency ({n}), got {}", ipc.len())));
        }
        for (i, &v) in ipc.iter().enumerate() {
            c.positive(&format!("cpu.ipc[{i}]"), v)?;
        }
        c.ascending("motor.speeds_mps", &f.motor.speeds_mps)?;
        c.positive("motor.speeds_mps[0]", f.motor.speeds_mps[0])?;
        if f.apps.is_empty() {
            return Err(c.fail("apps", "must list at least one app"));
        }
        for (i, a) in f.apps.iter().enumerate() {
            c.positive(&format!("apps[{i}].cycles_per_event"), a.cycles_per_event)?;
        }
        let noise = c.non_negative("noise", f.noise)?;
        let correlation = c.non_negative("sensors.noise_correlation", f.sensors.noise_correlation)?;
        if correlation >= 1.0 {
            return Err(c.fail("sensors.noise_correlation", format!("must be below 1, got {correlation}")));
        }
        let max_rate = f.camera.max_events_per_s.map(|r| c.positive("camera.max_events_per_s", r)).transpose()?;
        if noise > 0.5 {
            return Err(c.fail("noise", format!("must be at most 0.5, got {noise}")));
        }
        Ok(Profile {
            name: f.name,
            tick_s: c.positive("tick_s", f.tick_s)?,
            base_power: Watts(c.non_negative("base_power_w", f.base_power_w)?),
            noise,
            grid: Grid {
                freqs: f.cpu.freqs_khz.into_iter().map(Khz).collect(),
                speeds: f.motor.speeds_mps.into_iter().map(MetresPerSecond).collect(),
            },
            cpu: CpuModel {
                volts: f.cpu.volts,
                ipc,
                idle: Watts(c.non_negative("cpu.idle_w", f.cpu.idle_w)?),
                capacitance_f: c.positive("cpu.capacitance_f", f.cpu.capacitance_f)?,
                leakage_w_per_v3: c.non_negative("cpu.leakage_w_per_v3", f.cpu.leakage_w_per_v3)?,
                stall_s: c.non_negative("cpu.stall_us_per_event", f.cpu.stall_us_per_event)? * 1e-6,
            },
            motor: MotorModel {
                p0: Watts(c.non_negative("motor.p0_w", f.motor.p0_w)?),
                a: c.non_negative("motor.a_w_per_mps", f.motor.a_w_per_mps)?,
                b: c.non_negative("motor.b_w_per_mps2", f.motor.b_w_per_mps2)?,
                lag_s: c.positive("motor.lag_s", f.motor.lag_s)?,
                mass_kg: c.non_negative("motor.mass_kg", f.motor.mass_kg)?,
            },
            camera: CameraModel {
                speed_exponent: c.positive("camera.speed_exponent", f.camera.speed_exponent)?,
                max_rate,
            },
            sensors: SensorModel {
                utilisation: f.sensors.utilisation,
                noise_correlation: correlation,
                entropy_scatter: Bits(c.non_negative("sensors.entropy_scatter_bits", f.sensors.entropy_scatter_bits)?),
            },
            apps: f.apps.into_iter().map(|a| App { name: a.name, cycles_per_event: a.cycles_per_event }).collect(),
        })
    }

    /// The profile as TOML that [`Profile::from_toml`] reads back to the same profile.
    pub fn to_toml(&self) -> String {
        let file = ProfileFile {
            name: self.name.clone(),
            tick_s: self.tick_s,
            base_power_w: self.base_power.0,
            noise: self.noise,
            cpu: CpuFile {
                freqs_khz: self.grid.freqs.iter().map(|f| f.0).collect(),
                volts: self.cpu.volts.clone(),
                idle_w: self.cpu.idle.0,
                capacitance_f: self.cpu.capacitance_f,
                leakage_w_per_v3: self.cpu.leakage_w_per_v3,
                ipc: Some(self.cpu.ipc.clone()),
                stall_us_per_event: self.cpu.stall_s * 1e6,
            },
            motor: MotorFile {
                speeds_mps: self.grid.speeds.iter().map(|v| v.0).collect(),
                p0_w: self.motor.p0.0,
                a_w_per_mps: self.motor.a,
                b_w_per_mps2: self.motor.b,
                lag_s: self.motor.lag_s,
                mass_kg: self.motor.mass_kg,
            },
            camera: CameraFile { speed_exponent: self.camera.speed_exponent, max_events_per_s: self.camera.max_rate },
            sensors: SensorsFile {
                utilisation: self.sensors.utilisation,
                noise_correlation: self.sensors.noise_correlation,
                entropy_scatter_bits: self.sensors.entropy_scatter.0,
            },
            apps: self
                .apps
                .iter()
                .map(|a| AppFile { name: a.name.clone(), cycles_per_event: a.cycles_per_event })
                .collect(),
        };
        toml::to_string(&file).expect("a profile is plain numbers and strings")
    }

    /// The app called `name`.
    pub fn app(&self, name: &str) -> Result<&App, ProfileError> {
        self.apps.iter().find(|a| a.name == name).ok_or_else(|| ProfileError::Unknown {
            what: "app",
            name: name.to_owned(),
            known: self.apps.iter().map(|a| a.name.as_str()).collect::<Vec<_>>().join(", "),
        })
    }
}

fn read(path: &Path) -> Result<String, ProfileError> {
    std::fs::read_to_string(path).map_err(|source| ProfileError::Read { path: path.display().to_string(), source })
}

fn environments_from_toml(text: &str, origin: &str) -> Result<Vec<Environment>, ProfileError> {
    let f: EnvironmentsFile =
        toml::from_str(text).map_err(|e| ProfileError::Parse { origin: origin.to_owned(), source: Box::new(e) })?;
    let c = Check { origin };
    f.environments
        .into_iter()
        .map(|e| {
            if e.segments.is_empty() {
                return Err(c.fail(format!("environment {}", e.name), "needs at least one segment"));
            }
            let segments = e
                .segments
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    let at = |f: &str| format!("{}.segments[{i}].{f}", e.name);
                    let length = c.positive(&at("length_m"), s.length_m)?;
                    Ok(Segment {
                        length: Metres(length),
                        entropy: Bits(c.non_negative(&at("entropy_bits"), s.entropy_bits)?),
                        events_per_metre: c.non_negative(&at("events"), s.events)? / length,
                    })
                })
                .collect::<Result<_, ProfileError>>()?;
            Ok(Environment { name: e.name, segments })
        })
        .collect()
}

/// Environments as TOML in the format [`load_environments`] reads.
pub fn environments_to_toml(environments: &[Environment]) -> String {
    let file = EnvironmentsFile {
        environments: environments
            .iter()
            .map(|e| EnvironmentFile {
                name: e.name.clone(),
                segments: e
                    .segments
                    .iter()
                    .map(|s| SegmentFile {
                        length_m: s.length.0,
                        entropy_bits: s.entropy.0,
                        events: s.events_per_metre * s.length.0,
                    })
                    .collect(),
            })
            .collect(),
    };
    toml::to_string(&file).expect("environments are plain numbers and strings")
}

/// The built-in environments: `low`, `medium`, `high`, `mixed`.
pub fn builtin_environments() -> Vec<Environment> {
    environments_from_toml(ENVIRONMENTS_TOML, "built-in environments").expect("the built-in environments are valid")
}

/// A built-in environment by name, or every environment of a file (same format as the built-ins).
pub fn load_environments(name_or_path: &str) -> Result<Vec<Environment>, ProfileError> {
    if let Some(e) = builtin_environments().into_iter().find(|e| e.name == name_or_path) {
        return Ok(vec![e]);
    }
    let path = Path::new(name_or_path);
    if !path.exists() {
        return Err(ProfileError::Unknown {
            what: "environment",
            name: name_or_path.to_owned(),
            known: builtin_environments().iter().map(|e| e.name.clone()).collect::<Vec<_>>().join(", "),
        });
    }
    environments_from_toml(&read(path)?, name_or_path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tx2_rust_is_tx2_with_our_apps_costs() {
        let (tx2, rust) = (Profile::tx2(), Profile::load("tx2-rust").expect("built in"));
        assert_eq!(rust.name, "tx2-rust");
        assert_eq!((rust.grid.clone(), rust.motor.clone()), (tx2.grid.clone(), tx2.motor.clone()));
        let names = |p: &Profile| p.apps.iter().map(|a| a.name.clone()).collect::<Vec<_>>();
        assert_eq!(names(&rust), names(&tx2), "the same apps");
        for (r, t) in rust.apps.iter().zip(&tx2.apps) {
            assert!(r.cycles_per_event > 0.0 && r.cycles_per_event * 10.0 < t.cycles_per_event, "{r:?} vs {t:?}");
        }
    }

    #[test]
    fn the_builtins_load() {
        let p = Profile::tx2();
        assert_eq!(p.grid.freqs.len(), 12);
        assert_eq!(p.grid.freqs[0], Khz(345_600));
        assert_eq!(p.grid.freqs[11], Khz(2_035_200));
        let envs = builtin_environments();
        let names: Vec<_> = envs.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, ["low", "medium", "high", "mixed"]);
        assert_eq!(envs[0].segments[0].events_per_metre, 64_000.0);
        assert_eq!(envs[3].length(), Metres(300.0));
        assert_eq!(envs[3].segment_at(Metres(150.0)).0.entropy, Bits(7.39));
    }

    #[test]
    fn bad_profiles_name_the_field() {
        // (edit to the built-in text, field named in the error)
        let table = [
            ("volts = [0.80, 0.80,", "cpu.volts"),
            ("idle_w = 0.25", "cpu.idle_w"),
            ("speeds_mps = [0.10, 0.15, 0.20, 0.25, 0.30, 0.40, 0.50", "motor.speeds_mps"),
            ("cycles_per_event = 22000", "apps[0].cycles_per_event"),
            ("lag_s = 0.12", "motor.lag_s"),
        ];
        let replacements = [
            "volts = [0.80,",
            "idle_w = -1.0",
            "speeds_mps = [0.10, 0.15, 0.15, 0.25, 0.30, 0.40, 0.50",
            "cycles_per_event = nan",
            "lag_s = 0.0",
        ];
        for ((from, field), to) in table.into_iter().zip(replacements) {
            let text = TX2_TOML.replacen(from, to, 1);
            assert_ne!(text, TX2_TOML, "edit {from} applies");
            let err = Profile::from_toml(&text, "test").expect_err(field).to_string();
            assert!(err.contains(field), "{err}");
        }
        let err = Profile::from_toml("name = 3", "x.toml").expect_err("not a profile").to_string();
        assert!(err.starts_with("x.toml"), "{err}");
    }

    #[test]
    fn the_departures_from_the_simple_model_parse_and_bad_ones_name_the_field() {
        let extra = "\n[camera]\nspeed_exponent = 0.9\nmax_events_per_s = 3e6\n\n[sensors]\nutilisation = \"absent\"\nnoise_correlation = 0.8\nentropy_scatter_bits = 0.3\n";
        let text = TX2_TOML.replacen("[cpu]", "[cpu]\nstall_us_per_event = 2.0", 1).replacen(
            "lag_s = 0.12",
            "lag_s = 0.12\nmass_kg = 5.0",
            1,
        ) + extra;
        let p = Profile::from_toml(&text, "test").expect("valid");
        assert_eq!(p.cpu.stall_s, 2e-6);
        assert_eq!(p.motor.mass_kg, 5.0);
        assert_eq!(p.camera, CameraModel { speed_exponent: 0.9, max_rate: Some(3e6) });
        assert_eq!(p.sensors.utilisation, UtilisationReading::Absent);
        assert_eq!((p.sensors.noise_correlation, p.sensors.entropy_scatter), (0.8, Bits(0.3)));
        // The defaults are the simple model.
        let simple = Profile::tx2();
        assert_eq!((simple.cpu.stall_s, simple.motor.mass_kg, simple.camera.max_rate), (0.0, 0.0, None));
        assert_eq!(simple.sensors.utilisation, UtilisationReading::Exact);
        // (edit, field named in the error)
        let table = [
            ("noise_correlation = 0.8", "noise_correlation = 1.0", "sensors.noise_correlation"),
            ("speed_exponent = 0.9", "speed_exponent = 0.0", "camera.speed_exponent"),
            ("max_events_per_s = 3e6", "max_events_per_s = -1.0", "camera.max_events_per_s"),
            ("entropy_scatter_bits = 0.3", "entropy_scatter_bits = nan", "sensors.entropy_scatter_bits"),
            ("stall_us_per_event = 2.0", "stall_us_per_event = -2.0", "cpu.stall_us_per_event"),
            ("mass_kg = 5.0", "mass_kg = inf", "motor.mass_kg"),
            ("utilisation = \"absent\"", "utilisation = \"sometimes\"", "utilisation"),
        ];
        for (from, to, field) in table {
            let bad = text.replacen(from, to, 1);
            assert_ne!(bad, text, "edit {from} applies");
            let err = Profile::from_toml(&bad, "test").expect_err(field).to_string();
            assert!(err.contains(field), "{field}: {err}");
        }
    }

    #[test]
    fn profiles_and_environments_written_as_toml_read_back_the_same() {
        let p = Profile::tx2();
        assert_eq!(Profile::from_toml(&p.to_toml(), "written").expect("reads back"), p);
        let envs = builtin_environments();
        let back = environments_from_toml(&environments_to_toml(&envs), "written").expect("reads back");
        assert_eq!(back.len(), envs.len());
        for (a, b) in back.iter().zip(&envs) {
            assert_eq!(a.name, b.name);
            for (x, y) in a.segments.iter().zip(&b.segments) {
                assert!((x.events_per_metre / y.events_per_metre - 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn unknown_environment_lists_the_builtins() {
        let err = load_environments("moon").expect_err("unknown").to_string();
        assert!(err.contains("low, medium, high, mixed"), "{err}");
    }
}
