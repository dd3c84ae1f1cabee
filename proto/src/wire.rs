//! What crosses the network: versioned JSON messages on the `fleet/<robot>/...` keys.
//!
//! Every message carries `schema`; a reader refuses a version it does not know. Only this module
//! defines wire types (domain types do not derive `Serialize`), and its validation is the one both
//! ends use, so a message the agent publishes is by construction one the server accepts.

use crate::grid::Grid;
pub use crate::params::ConfigWire;
use crate::params::{ControlParams, ControllerKind, ParamError, ParamsInput, PinnedInput};
pub use crate::vocab::{CommandKind, EventKind, Phase};
use serde::{Deserialize, Serialize};

/// The schema version of every message defined here. Version 2 made a reading that was not
/// measured `null` (telemetry), where version 1 had no way to say so.
pub const SCHEMA_VERSION: u32 = 2;

/// The oldest schema version still accepted. A version-1 sender's numbers are taken as measured
/// (it could not say otherwise); every other message kind is the same in both versions.
pub const OLDEST_SCHEMA_VERSION: u32 = 1;

/// Longest id (robot, boot) in bytes.
pub const MAX_ID_LEN: usize = 64;
/// Longest name (controller, app, profile, plant, agent version) in bytes.
pub const MAX_NAME_LEN: usize = 64;
/// Longest event detail in bytes.
pub const MAX_DETAIL_LEN: usize = 1024;
/// Largest message in bytes: anything bigger is refused before it is parsed.
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024;
/// Most frequencies, and most motor levels, a grid may have.
pub const MAX_GRID_POINTS: usize = 256;

/// Key of one robot's message kind: `fleet/<robot>/<kind>`.
pub fn key(robot: &str, kind: &str) -> String {
    format!("fleet/{robot}/{kind}")
}

/// [`valid_robot_id`] as a regular expression, for documents that describe it (OpenAPI).
pub const ROBOT_ID_PATTERN: &str = "^[a-z0-9-]{1,64}$";

/// Whether `id` is a valid robot id: `[a-z0-9-]{1,64}`.
pub fn valid_robot_id(id: &str) -> bool {
    (1..=64).contains(&id.len()) && id.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
}

/// The robot id in a `fleet/<robot>/<kind>` key, if the key has that shape.
pub fn robot_of_key<'a>(key: &'a str, kind: &str) -> Option<&'a str> {
    let rest = key.strip_prefix("fleet/")?;
    let (robot, k) = rest.split_once('/')?;
    (k == kind).then_some(robot)
}

/// A message that must not be stored.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// Not JSON, or not the message's shape.
    #[error("malformed payload: {0}")]
    Malformed(String),
    /// A schema version this build does not know.
    #[error("unknown schema version {found} (this build speaks {OLDEST_SCHEMA_VERSION} to {SCHEMA_VERSION})")]
    Schema { found: u32 },
    /// The robot id inside differs from the one in the key, or is not a valid id.
    #[error("robot id {inside:?} does not match the key's {in_key:?}")]
    RobotMismatch { inside: String, in_key: String },
    /// A value outside its physical range, or a string longer than its limit.
    #[error("{field} {problem}")]
    Invalid { field: &'static str, problem: String },
    /// Bigger than [`MAX_MESSAGE_BYTES`]: refused unread.
    #[error("message of {bytes} bytes is over the limit of {MAX_MESSAGE_BYTES}")]
    TooLarge { bytes: usize },
    /// Dated too far from the receiver's clock to be believed.
    #[error(
        "t_ms {t_ms} is {skew_ms} ms from the server's clock (accepted: {max_behind_ms} ms behind to {max_ahead_ms} ms ahead)"
    )]
    Clock { t_ms: i64, skew_ms: i64, max_behind_ms: i64, max_ahead_ms: i64 },
}

/// Parses a message of type `T` and checks its schema version.
pub fn decode<T: for<'de> Deserialize<'de> + Versioned>(bytes: &[u8]) -> Result<T, WireError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(WireError::TooLarge { bytes: bytes.len() });
    }
    #[derive(Deserialize)]
    struct Header {
        schema: u32,
    }
    let header: Header = serde_json::from_slice(bytes).map_err(|e| WireError::Malformed(e.to_string()))?;
    if !(OLDEST_SCHEMA_VERSION..=SCHEMA_VERSION).contains(&header.schema) {
        return Err(WireError::Schema { found: header.schema });
    }
    serde_json::from_slice(bytes).map_err(|e| WireError::Malformed(e.to_string()))
}

/// Serialises a message (infallible for these types: no maps with non-string keys, no NaN allowed
/// through validation).
pub fn encode<T: Serialize>(msg: &T) -> Vec<u8> {
    serde_json::to_vec(msg).unwrap_or_default()
}

/// A message type with a schema version.
pub trait Versioned {}

fn finite(field: &'static str, v: f64) -> Result<f64, WireError> {
    if v.is_finite() { Ok(v) } else { Err(WireError::Invalid { field, problem: format!("must be finite, got {v}") }) }
}

fn non_negative(field: &'static str, v: f64) -> Result<f64, WireError> {
    finite(field, v)?;
    if v >= 0.0 { Ok(v) } else { Err(WireError::Invalid { field, problem: format!("must be >= 0, got {v}") }) }
}

fn fraction(field: &'static str, v: f64) -> Result<f64, WireError> {
    finite(field, v)?;
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(WireError::Invalid { field, problem: format!("must be in [0, 1], got {v}") })
    }
}

fn bounded(field: &'static str, v: &str, max: usize) -> Result<(), WireError> {
    if v.len() > max {
        Err(WireError::Invalid { field, problem: format!("must be at most {max} bytes, got {}", v.len()) })
    } else {
        Ok(())
    }
}

fn id(field: &'static str, v: &str) -> Result<(), WireError> {
    if v.is_empty() {
        return Err(WireError::Invalid { field, problem: "must not be empty".into() });
    }
    bounded(field, v, MAX_ID_LEN)
}

/// `detail` cut to [`MAX_DETAIL_LEN`] bytes on a character boundary, so a sender never makes an
/// event the receiver refuses.
pub fn truncate_detail(mut detail: String) -> String {
    if detail.len() > MAX_DETAIL_LEN {
        let mut end = MAX_DETAIL_LEN - '…'.len_utf8();
        while !detail.is_char_boundary(end) {
            end -= 1;
        }
        detail.truncate(end);
        detail.push('…');
    }
    detail
}

fn same_robot(inside: &str, in_key: &str) -> Result<(), WireError> {
    if inside == in_key && valid_robot_id(inside) {
        Ok(())
    } else {
        Err(WireError::RobotMismatch { inside: inside.to_owned(), in_key: in_key.to_owned() })
    }
}

/// One telemetry period of one robot (`fleet/<robot>/telemetry`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    pub schema: u32,
    pub robot: String,
    /// A new id every time the agent starts, so sequence numbers restart safely.
    pub boot: String,
    /// Starts at 0 for each boot, +1 per period.
    pub seq: u64,
    /// End of the period, Unix milliseconds.
    pub t_ms: i64,
    pub period_ms: u32,
    /// Configuration in force at the end of the period.
    pub freq_khz: u32,
    pub speed_target_mps: f64,
    /// Means over the period of the ticks that measured them; `null` when no tick did.
    pub cpu_w: Option<f64>,
    pub motor_w: Option<f64>,
    /// Board power besides CPU and motors, where a rail measures it.
    pub base_w: Option<f64>,
    pub speed_mps: Option<f64>,
    pub throughput_mean: Option<f64>,
    pub throughput_min: Option<f64>,
    pub entropy_bits: Option<f64>,
    pub event_rate: Option<f64>,
    pub controller: ControllerKind,
    pub phase: Phase,
    /// Energy of this period: `null` unless CPU and motor power were measured on every tick (a
    /// partial sum would understate it).
    pub energy_j: Option<f64>,
    /// Distance of this period (odometry).
    pub distance_m: f64,
    /// Running totals since boot (energy: of the periods that measured it), so totals survive a
    /// lost sample.
    pub energy_total_j: f64,
    pub distance_total_m: f64,
}

impl Versioned for Telemetry {}

impl Telemetry {
    /// Checks every value; `key_robot` is the robot id taken from the key it arrived on.
    pub fn validate(&self, key_robot: &str) -> Result<(), WireError> {
        same_robot(&self.robot, key_robot)?;
        id("boot", &self.boot)?;
        for (field, v) in [
            ("cpu_w", self.cpu_w),
            ("motor_w", self.motor_w),
            ("base_w", self.base_w),
            ("speed_mps", self.speed_mps),
            ("speed_target_mps", Some(self.speed_target_mps)),
            ("entropy_bits", self.entropy_bits),
            ("event_rate", self.event_rate),
            ("energy_j", self.energy_j),
            ("distance_m", Some(self.distance_m)),
            ("energy_total_j", Some(self.energy_total_j)),
            ("distance_total_m", Some(self.distance_total_m)),
        ] {
            if let Some(v) = v {
                non_negative(field, v)?;
            }
        }
        for (field, v) in [("throughput_mean", self.throughput_mean), ("throughput_min", self.throughput_min)] {
            if let Some(v) = v {
                fraction(field, v)?;
            }
        }
        if self.period_ms == 0 {
            return Err(WireError::Invalid { field: "period_ms", problem: "must be above 0".into() });
        }
        Ok(())
    }
}

/// One configuration measured during a search (`fleet/<robot>/probe`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProbeMsg {
    pub schema: u32,
    pub robot: String,
    pub boot: String,
    /// Starts at 0 for each boot: with (robot, boot) the deduplication key.
    pub seq: u64,
    pub t_ms: i64,
    pub app: String,
    pub freq_khz: u32,
    pub speed_mps: f64,
    /// What the probe measured; `null` when it did not (a sensor dropout), never 0.
    pub entropy_bits: Option<f64>,
    pub j_per_m: Option<f64>,
    pub throughput: Option<f64>,
    pub feasible: bool,
    pub accepted: bool,
}

impl Versioned for ProbeMsg {}

impl ProbeMsg {
    /// Checks every value against the key's robot id.
    pub fn validate(&self, key_robot: &str) -> Result<(), WireError> {
        same_robot(&self.robot, key_robot)?;
        id("boot", &self.boot)?;
        bounded("app", &self.app, MAX_NAME_LEN)?;
        non_negative("speed_mps", self.speed_mps)?;
        self.entropy_bits.map(|v| non_negative("entropy_bits", v)).transpose()?;
        self.j_per_m.map(|v| non_negative("j_per_m", v)).transpose()?;
        self.throughput.map(|v| fraction("throughput", v)).transpose()?;
        Ok(())
    }
}

/// A controller or agent event (`fleet/<robot>/event`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventMsg {
    pub schema: u32,
    pub robot: String,
    pub boot: String,
    /// Starts at 0 for each boot: with (robot, boot) the deduplication key.
    pub seq: u64,
    pub t_ms: i64,
    pub kind: EventKind,
    /// Human-readable detail.
    pub detail: String,
    /// For a change the robot applied (`config_applied`, `survey_started`): who asked, and the
    /// configuration before and after. The server records it in the audit, so the audit holds
    /// every change a robot made, not only the ones the server asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub change: Option<AppliedChange>,
}

impl Versioned for EventMsg {}

/// A configuration change as the robot applied it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AppliedChange {
    /// Who the request named (the server puts the signed-in user's name there).
    pub actor: String,
    pub old: ConfigWire,
    pub new: ConfigWire,
}

impl EventMsg {
    /// Checks the robot id and the lengths.
    pub fn validate(&self, key_robot: &str) -> Result<(), WireError> {
        same_robot(&self.robot, key_robot)?;
        id("boot", &self.boot)?;
        bounded("detail", &self.detail, MAX_DETAIL_LEN)?;
        if let Some(c) = &self.change {
            if !matches!(self.kind, EventKind::ConfigApplied | EventKind::SurveyStarted) {
                return Err(WireError::Invalid {
                    field: "change",
                    problem: format!(
                        "is carried only by config_applied and survey_started, not {}",
                        self.kind.as_str()
                    ),
                });
            }
            bounded("change.actor", &c.actor, MAX_NAME_LEN)?;
        }
        Ok(())
    }
}

impl ConfigWire {
    /// Validated parameters from a reported configuration, on the robot's grid.
    pub fn to_params(&self, grid: &Grid) -> Result<ControlParams, ParamError> {
        ControlParams::defaults(grid, self.controller).with(&self.to_input(), grid)
    }
}

impl Info {
    /// The robot's grid.
    pub fn grid(&self) -> Grid {
        Grid {
            freqs: self.freqs_khz.iter().map(|&f| crate::units::Khz(f)).collect(),
            speeds: self.speeds_mps.iter().map(|&s| crate::units::MetresPerSecond(s)).collect(),
        }
    }
}

/// A pinned configuration on the wire: the parameters' own type.
pub type PinnedWire = PinnedInput;

/// A proposed change on the wire: `schema`, who asks, and any subset of the parameters
/// ([`ParamsInput`], flat beside them); `pinned: null` removes a pin. Unknown fields are refused.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ConfigProposal {
    pub schema: u32,
    /// Who asks (recorded in the agent's event).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actor: Option<String>,
    #[serde(flatten)]
    pub change: ParamsInput,
}

impl<'de> Deserialize<'de> for ConfigProposal {
    // serde cannot refuse unknown fields beside a flattened struct, so the envelope is taken off
    // by hand and the rest must be exactly a `ParamsInput` (which refuses what it does not know).
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let mut map = serde_json::Map::<String, serde_json::Value>::deserialize(d)?;
        let schema = map.remove("schema").ok_or_else(|| D::Error::missing_field("schema"))?;
        let schema = u32::deserialize(schema).map_err(D::Error::custom)?;
        let actor = match map.remove("actor") {
            None | Some(serde_json::Value::Null) => None,
            Some(a) => Some(String::deserialize(a).map_err(D::Error::custom)?),
        };
        let change = ParamsInput::deserialize(serde_json::Value::Object(map)).map_err(D::Error::custom)?;
        Ok(ConfigProposal { schema, actor, change })
    }
}

impl Versioned for ConfigProposal {}

impl ConfigProposal {
    /// A proposal of `change` by `actor`.
    pub fn new(actor: &str, change: ParamsInput) -> Self {
        ConfigProposal { schema: SCHEMA_VERSION, actor: Some(actor.to_owned()), change }
    }

    /// The proposal as controller input.
    pub fn to_input(&self) -> ParamsInput {
        self.change.clone()
    }
}

/// Serde for `Option<Option<T>>` fields where absent, `null` and a value mean three things.
pub mod double_option {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    /// Writes `None` and `Some(None)` as `null` (skip `None` with `skip_serializing_if`).
    pub fn serialize<S: Serializer, T: Serialize>(v: &Option<Option<T>>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            None => s.serialize_none(),
            Some(inner) => inner.serialize(s),
        }
    }

    /// A present field (value or `null`) is `Some`; with `#[serde(default)]` an absent one is `None`.
    pub fn deserialize<'de, D: Deserializer<'de>, T: Deserialize<'de>>(d: D) -> Result<Option<Option<T>>, D::Error> {
        Option::<T>::deserialize(d).map(Some)
    }
}

/// The agent's answer to a configuration query.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum ConfigReply {
    /// The reported configuration (a get without payload, or after an applied proposal).
    Applied { schema: u32, config: ConfigWire },
    /// Nothing changed.
    Rejected { schema: u32, field: String, reason: String },
}

impl Versioned for ConfigReply {}

impl ConfigReply {
    /// A rejection from a parameter error.
    pub fn rejected(e: &ParamError) -> Self {
        ConfigReply::Rejected { schema: SCHEMA_VERSION, field: e.field().to_owned(), reason: e.to_string() }
    }
}

/// A command to a robot (`fleet/<robot>/command` queryable): `survey` sweeps the whole grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Command {
    pub schema: u32,
    pub command: CommandKind,
    #[serde(default)]
    pub actor: Option<String>,
}

impl Versioned for Command {}

/// The answer to a command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum CommandReply {
    Accepted { schema: u32, detail: String },
    Rejected { schema: u32, reason: String },
}

impl Versioned for CommandReply {}

/// A robot's hardware profile and versions (`fleet/<robot>/info`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Info {
    pub schema: u32,
    pub robot: String,
    pub boot: String,
    pub t_ms: i64,
    pub agent_version: String,
    pub plant: String,
    pub profile: String,
    pub app: String,
    pub freqs_khz: Vec<u32>,
    pub speeds_mps: Vec<f64>,
    pub telemetry_period_ms: u32,
    pub config: ConfigWire,
}

impl Versioned for Info {}

impl Info {
    /// Checks the robot id, the names, the grid, and the configuration against that grid (an
    /// info the server stores is one whose configuration it can build on).
    pub fn validate(&self, key_robot: &str) -> Result<(), WireError> {
        same_robot(&self.robot, key_robot)?;
        id("boot", &self.boot)?;
        for (field, v) in [
            ("agent_version", &self.agent_version),
            ("plant", &self.plant),
            ("profile", &self.profile),
            ("app", &self.app),
        ] {
            bounded(field, v, MAX_NAME_LEN)?;
        }
        let grid_problem = |field, problem: String| Err(WireError::Invalid { field, problem });
        for (field, len) in [("freqs_khz", self.freqs_khz.len()), ("speeds_mps", self.speeds_mps.len())] {
            if !(1..=MAX_GRID_POINTS).contains(&len) {
                return grid_problem(field, format!("must hold 1 to {MAX_GRID_POINTS} values, got {len}"));
            }
        }
        for &s in &self.speeds_mps {
            non_negative("speeds_mps", s)?;
        }
        if self.freqs_khz.contains(&0) || self.freqs_khz.windows(2).any(|w| w[0] >= w[1]) {
            return grid_problem("freqs_khz", "must be above 0 and strictly increasing".into());
        }
        if self.speeds_mps.windows(2).any(|w| w[0] >= w[1]) {
            return grid_problem("speeds_mps", "must be strictly increasing".into());
        }
        if self.telemetry_period_ms == 0 {
            return grid_problem("telemetry_period_ms", "must be above 0".into());
        }
        self.config
            .to_params(&self.grid())
            .map(|_| ())
            .map_err(|e| WireError::Invalid { field: "config", problem: e.to_string() })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn telemetry(robot: &str) -> Telemetry {
        Telemetry {
            schema: SCHEMA_VERSION,
            robot: robot.into(),
            boot: "b1".into(),
            seq: 0,
            t_ms: 1,
            period_ms: 1000,
            freq_khz: 345_600,
            speed_target_mps: 0.5,
            cpu_w: Some(1.0),
            motor_w: Some(2.0),
            base_w: Some(0.5),
            speed_mps: Some(0.5),
            throughput_mean: Some(1.0),
            throughput_min: Some(1.0),
            entropy_bits: Some(6.5),
            event_rate: Some(1e5),
            controller: ControllerKind::Frontier,
            phase: Phase::Converged,
            energy_j: Some(3.5),
            distance_m: 0.5,
            energy_total_j: 3.5,
            distance_total_m: 0.5,
        }
    }

    #[test]
    fn telemetry_round_trips_and_bad_values_are_named() {
        let t = telemetry("r1");
        let bytes = encode(&t);
        assert_eq!(decode::<Telemetry>(&bytes), Ok(t.clone()));
        assert_eq!(t.validate("r1"), Ok(()));
        // (edit, error text)
        type Edit = fn(&mut Telemetry);
        let cases: [(Edit, &str); 5] = [
            (|t| t.cpu_w = Some(-1.0), "cpu_w must be >= 0"),
            (|t| t.throughput_mean = Some(1.5), "throughput_mean must be in [0, 1]"),
            (|t| t.throughput_min = Some(-0.1), "throughput_min must be in [0, 1]"),
            (|t| t.robot = "r2".into(), "does not match"),
            (|t| t.motor_w = Some(f64::INFINITY), "motor_w must be finite"),
        ];
        for (edit, text) in cases {
            let mut bad = telemetry("r1");
            edit(&mut bad);
            let err = bad.validate("r1").expect_err(text).to_string();
            assert!(err.contains(text), "{err}");
        }
    }

    /// A controller is a closed vocabulary on the wire: a name this build does not know is refused
    /// when the message is decoded (`survey` is known: a robot sweeping its grid reports it).
    #[test]
    fn unknown_controllers_are_refused_on_decode() {
        for (name, ok) in [("frontier", true), ("as-star", true), ("survey", true), ("fastest", false), ("", false)] {
            let mut v = serde_json::to_value(telemetry("r1")).expect("json");
            v["controller"] = name.into();
            let got = decode::<Telemetry>(v.to_string().as_bytes());
            assert_eq!(got.is_ok(), ok, "{name:?}: {got:?}");
            if !ok {
                assert!(
                    matches!(got, Err(WireError::Malformed(ref m)) if m.contains("controller")),
                    "{name:?}: {got:?}"
                );
            }
        }
        assert_eq!(serde_json::to_value(ControllerKind::AsStar).expect("json"), "as-star");
    }

    #[test]
    fn malformed_and_unknown_versions_are_refused() {
        assert!(matches!(decode::<Telemetry>(b"not json"), Err(WireError::Malformed(_))));
        let mut v = serde_json::to_value(telemetry("r1")).expect("json");
        v["schema"] = 99.into();
        assert_eq!(decode::<Telemetry>(v.to_string().as_bytes()), Err(WireError::Schema { found: 99 }));
        // NaN is not JSON: a NaN power written as text is malformed (not measured is `null`).
        let text = encode(&telemetry("r1"));
        let nan = String::from_utf8(text).expect("utf-8").replace("\"cpu_w\":1.0", "\"cpu_w\":NaN");
        assert!(matches!(decode::<Telemetry>(nan.as_bytes()), Err(WireError::Malformed(_))));
    }

    #[test]
    fn not_measured_is_null_and_schema_1_is_read_as_measured() {
        let mut t = telemetry("r1");
        (t.entropy_bits, t.throughput_min, t.energy_j) = (None, None, None);
        let v = serde_json::to_value(&t).expect("json");
        assert!(v["entropy_bits"].is_null() && v["throughput_min"].is_null() && v["energy_j"].is_null(), "{v}");
        assert_eq!(decode::<Telemetry>(&encode(&t)), Ok(t.clone()));
        assert_eq!(t.validate("r1"), Ok(()));
        let mut old = serde_json::to_value(telemetry("r1")).expect("json");
        old["schema"] = 1.into();
        let read = decode::<Telemetry>(old.to_string().as_bytes()).expect("a version-1 sender is accepted");
        assert_eq!(read.cpu_w, telemetry("r1").cpu_w);
    }

    #[test]
    fn only_the_events_of_an_applied_change_carry_one() {
        let grid = crate::grid::Grid {
            freqs: vec![crate::units::Khz(1000)],
            speeds: vec![crate::units::MetresPerSecond(0.5)],
        };
        let config = ConfigWire::from_params(&ControlParams::defaults(&grid, ControllerKind::Frontier), &grid);
        let change = AppliedChange { actor: "alice".into(), old: config.clone(), new: config };
        for (kind, ok) in [
            (EventKind::ConfigApplied, true),
            (EventKind::SurveyStarted, true),
            (EventKind::Converged, false),
            (EventKind::ConfigRejected, false),
        ] {
            let e = EventMsg {
                schema: SCHEMA_VERSION,
                robot: "r1".into(),
                boot: "b1".into(),
                seq: 0,
                t_ms: 1,
                kind,
                detail: String::new(),
                change: Some(change.clone()),
            };
            match e.validate("r1") {
                Ok(()) => assert!(ok, "{kind:?} carried a change"),
                Err(err) => {
                    assert!(!ok, "{kind:?}: {err}");
                    assert!(err.to_string().starts_with("change is carried only by"), "{err}");
                }
            }
        }
    }

    #[test]
    fn keys_name_the_robot() {
        assert_eq!(key("r-1", "telemetry"), "fleet/r-1/telemetry");
        assert_eq!(robot_of_key("fleet/r-1/telemetry", "telemetry"), Some("r-1"));
        assert_eq!(robot_of_key("fleet/r-1/probe", "telemetry"), None);
        assert!(valid_robot_id("robot-07"));
        assert!(!valid_robot_id("Robot"));
        assert!(!valid_robot_id(""));
    }

    #[test]
    fn proposals_distinguish_absent_null_and_pinned() {
        let p: ConfigProposal = serde_json::from_str(r#"{"schema":1}"#).expect("json");
        assert_eq!(p.change.pinned, None);
        let p: ConfigProposal = serde_json::from_str(r#"{"schema":1,"pinned":null}"#).expect("json");
        assert_eq!(p.change.pinned, Some(None));
        let p: ConfigProposal =
            serde_json::from_str(r#"{"schema":1,"pinned":{"freq_khz":345600,"speed_mps":0.1}}"#).expect("json");
        assert_eq!(p.change.pinned, Some(Some(PinnedWire { freq_khz: 345_600, speed_mps: 0.1 })));
        assert!(serde_json::from_str::<ConfigProposal>(r#"{"schema":1,"speed":3}"#).is_err());
    }
}

/// A speed command to the motor driver (`robot/<id>/motor/cmd`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotorCommand {
    pub schema: u32,
    pub speed_mps: f64,
}

impl Versioned for MotorCommand {}

/// What the motor driver reports (`robot/<id>/motor/state`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotorState {
    pub schema: u32,
    pub speed_mps: f64,
    pub power_w: f64,
}

impl Versioned for MotorState {}

/// What the vision app reports (`robot/<id>/vision/state`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VisionState {
    pub schema: u32,
    pub throughput: f64,
    pub entropy_bits: f64,
    pub event_rate: f64,
    /// The span the throughput and event rate were measured over, ending when the state was
    /// published (ms). A reader that changes the CPU frequency takes a state as the new
    /// frequency's only once a whole window has passed since; without it, as instantaneous.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window_ms: Option<u32>,
}

impl Versioned for VisionState {}

/// Key of a robot's peripheral signal: `robot/<id>/<path>`.
pub fn peripheral_key(robot: &str, path: &str) -> String {
    format!("robot/{robot}/{path}")
}
