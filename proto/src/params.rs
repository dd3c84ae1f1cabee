//! The thresholds and safe initial values of a controller: one validated struct.
//!
//! Every change goes through [`ControlParams::with`], which validates the whole result against the
//! robot's grid before anything is replaced, so a rejected proposal changes nothing.

use crate::grid::{Cell, Grid};
use crate::units::{Bits, JoulesPerMetre, Khz, MetresPerSecond};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;
use std::time::Duration;

/// Names of the controllers, as chosen on the command line and over the API.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ControllerKind {
    /// The paper's Algorithm 1: hill climbing over all neighbours.
    Paper,
    /// Ours: model-predicted feasibility, a walk along the frontier, warm starts.
    Frontier,
    /// Maximum speed, maximum frequency.
    Hs,
    /// Medium speed, maximum frequency.
    As,
    /// Medium speed, medium frequency.
    AsStar,
    /// Medium speed, frequency following utilisation like Linux's ondemand governor.
    Ondemand,
    /// Exhaustive search of the noiseless model (simulation only).
    Oracle,
    /// Measure every cell once (an operator's request to fill the energy surface).
    Survey,
}

impl ControllerKind {
    /// Every controller, in the order tables print them.
    pub const ALL: [ControllerKind; 7] = [
        ControllerKind::Oracle,
        ControllerKind::Frontier,
        ControllerKind::Paper,
        ControllerKind::Ondemand,
        ControllerKind::Hs,
        ControllerKind::As,
        ControllerKind::AsStar,
    ];

    /// The name on the command line and on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            ControllerKind::Paper => "paper",
            ControllerKind::Frontier => "frontier",
            ControllerKind::Hs => "hs",
            ControllerKind::As => "as",
            ControllerKind::AsStar => "as-star",
            ControllerKind::Ondemand => "ondemand",
            ControllerKind::Oracle => "oracle",
            ControllerKind::Survey => "survey",
        }
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for ControllerKind {
    type Err = ParamError;
    fn from_str(s: &str) -> Result<Self, ParamError> {
        // A survey is a command, not a controller to run: it is not accepted as one.
        Self::ALL.into_iter().find(|k| k.as_str() == s).ok_or_else(|| ParamError::UnknownController {
            name: s.to_owned(),
            allowed: Self::ALL.iter().map(|k| k.as_str()).collect::<Vec<_>>().join(", "),
        })
    }
}

/// A value that was refused, naming the field and what it allows.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// A number outside its allowed range (NaN and infinities included).
    #[error("{field} must be {allowed}, got {value}")]
    OutOfRange { field: &'static str, value: String, allowed: String },
    /// A frequency or speed that is not one of the robot's grid values.
    #[error("{field} must be one of the robot's values ({allowed}), got {value}")]
    NotInGrid { field: &'static str, value: String, allowed: String },
    /// A controller name nobody knows.
    #[error("controller must be one of {allowed}, got {name:?}")]
    UnknownController { name: String, allowed: String },
}

impl ParamError {
    /// The field the error is about.
    pub fn field(&self) -> &'static str {
        match self {
            ParamError::OutOfRange { field, .. } | ParamError::NotInGrid { field, .. } => field,
            ParamError::UnknownController { .. } => "controller",
        }
    }
}

/// A manual override: hold this configuration instead of searching.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct PinnedInput {
    /// Frequency from the robot's table.
    #[serde(deserialize_with = "whole::value")]
    pub freq_khz: u32,
    /// Speed of one of the robot's motor levels.
    pub speed_mps: f64,
}

/// A proposed change, in raw numbers as they arrive from a command line or the network: the one
/// definition of the parameters' names and types, used by the wire's proposal, the REST API's
/// request body and the agent's flags. Absent (`None`) leaves a value as it is; `pinned: null`
/// (`Some(None)`) removes the pin. Unknown fields are refused.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ParamsInput {
    /// Which policy runs: frontier, paper, ondemand, hs, as, as-star.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<String>,
    /// Retune when the filtered entropy moves more than this (bits).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub entropy_threshold: Option<f64>,
    /// A candidate replaces the best only if it improves J/m by more than this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub energy_threshold: Option<f64>,
    /// Wait after applying a configuration before measuring it (ms).
    #[serde(default, deserialize_with = "whole::option", skip_serializing_if = "Option::is_none")]
    pub settle_ms: Option<u64>,
    /// Length of a measurement window (ms).
    #[serde(default, deserialize_with = "whole::option", skip_serializing_if = "Option::is_none")]
    pub measure_ms: Option<u64>,
    /// How long throughput may stay low or a sensor silent before falling back (ms).
    #[serde(default, deserialize_with = "whole::option", skip_serializing_if = "Option::is_none")]
    pub grace_ms: Option<u64>,
    /// Minimum acceptable throughput, in (0, 1].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub throughput_min: Option<f64>,
    /// Frequency applied at start and on fallback (kHz, from the robot's table).
    #[serde(default, deserialize_with = "whole::option", skip_serializing_if = "Option::is_none")]
    pub safe_freq_khz: Option<u32>,
    /// Speed applied at start and on fallback (m/s, one of the robot's levels).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safe_speed_mps: Option<f64>,
    /// `{"freq_khz", "speed_mps"}` to hold a configuration, `null` to unpin, absent to leave as is.
    #[serde(default, with = "crate::wire::double_option", skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<PinnedInput>))]
    pub pinned: Option<Option<PinnedInput>>,
}

/// Whole numbers as JSON may write them: `71` or `71.0` (JSON Schema calls both integers, so a
/// client generated from the API's schema may send either); `71.5`, negatives and values out of
/// the type's range are refused by name.
mod whole {
    use serde::de::{Deserializer, Error, Visitor};
    use std::fmt;
    use std::marker::PhantomData;

    struct Whole<T>(PhantomData<T>);

    impl<T: TryFrom<u64>> Visitor<'_> for Whole<T> {
        type Value = T;
        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            write!(f, "a whole number that fits {}", std::any::type_name::<T>())
        }
        fn visit_u64<E: Error>(self, v: u64) -> Result<T, E> {
            T::try_from(v).map_err(|_| E::custom(format!("{v} is too large")))
        }
        fn visit_i64<E: Error>(self, v: i64) -> Result<T, E> {
            u64::try_from(v).map_err(|_| E::custom(format!("{v} is negative"))).and_then(|v| self.visit_u64(v))
        }
        fn visit_f64<E: Error>(self, v: f64) -> Result<T, E> {
            if v.fract() == 0.0 && (0.0..=u64::MAX as f64).contains(&v) {
                self.visit_u64(v as u64)
            } else {
                Err(E::custom(format!("{v} is not a whole number >= 0")))
            }
        }
    }

    pub fn value<'de, D: Deserializer<'de>, T: TryFrom<u64>>(d: D) -> Result<T, D::Error> {
        d.deserialize_any(Whole(PhantomData))
    }

    pub fn option<'de, D: Deserializer<'de>, T: TryFrom<u64>>(d: D) -> Result<Option<T>, D::Error> {
        struct Maybe<T>(PhantomData<T>);
        impl<'de, T: TryFrom<u64>> Visitor<'de> for Maybe<T> {
            type Value = Option<T>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a whole number or null")
            }
            fn visit_none<E: Error>(self) -> Result<Option<T>, E> {
                Ok(None)
            }
            fn visit_unit<E: Error>(self) -> Result<Option<T>, E> {
                Ok(None)
            }
            fn visit_some<D2: Deserializer<'de>>(self, d: D2) -> Result<Option<T>, D2::Error> {
                value(d).map(Some)
            }
        }
        d.deserialize_option(Maybe(PhantomData))
    }
}

/// How a parameter's value is chosen in a form.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldKind {
    /// One of the controllers that may be chosen remotely.
    Controller,
    /// A number in a range.
    Number,
    /// A whole number in a range.
    Integer,
    /// One of the robot's frequencies.
    Frequency,
    /// One of the robot's motor speeds.
    Speed,
}

/// A parameter as a form shows it: the names of [`ParamsInput`] (and of the reported configuration),
/// in order, with a label and the allowed values. `pinned` is set on its own (a pair of values).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldSpec {
    pub name: &'static str,
    pub label: &'static str,
    pub kind: FieldKind,
    /// The allowed values in words (grid-bound fields list the robot's values instead).
    pub range: &'static str,
}

/// Every settable parameter but the pin, in form order.
pub const FIELDS: [FieldSpec; 9] = [
    FieldSpec {
        name: "controller",
        label: "Controller",
        kind: FieldKind::Controller,
        range: "frontier is ours; paper is the paper's",
    },
    FieldSpec {
        name: "entropy_threshold",
        label: "Entropy threshold",
        kind: FieldKind::Number,
        range: "0.01 to 8 bits",
    },
    FieldSpec { name: "energy_threshold", label: "Energy threshold", kind: FieldKind::Number, range: "0 to 100 J/m" },
    FieldSpec { name: "settle_ms", label: "Settle delay", kind: FieldKind::Integer, range: "100 to 60000 ms" },
    FieldSpec { name: "measure_ms", label: "Measurement window", kind: FieldKind::Integer, range: "100 to 60000 ms" },
    FieldSpec { name: "grace_ms", label: "Grace period", kind: FieldKind::Integer, range: "100 to 600000 ms" },
    FieldSpec {
        name: "throughput_min",
        label: "Minimum throughput",
        kind: FieldKind::Number,
        range: "above 0, at most 1",
    },
    FieldSpec {
        name: "safe_freq_khz",
        label: "Safe frequency",
        kind: FieldKind::Frequency,
        range: "from the robot's table",
    },
    FieldSpec {
        name: "safe_speed_mps",
        label: "Safe speed (m/s)",
        kind: FieldKind::Speed,
        range: "one of the robot's motor levels",
    },
];

/// Validated thresholds and safe initial values.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlParams {
    /// Which policy runs.
    pub controller: ControllerKind,
    /// Retune when the (filtered) entropy moves more than this from the value of the last tuning.
    pub entropy_threshold: Bits,
    /// A candidate replaces the best only if it improves J/m by more than this.
    pub energy_threshold: JoulesPerMetre,
    /// Wait after applying a configuration before measuring it.
    pub settle: Duration,
    /// Length of the window a measurement averages over.
    pub measure: Duration,
    /// How long throughput may stay below the minimum (or a sensor stay silent) before falling back.
    pub grace: Duration,
    /// Minimum acceptable throughput, in (0, 1].
    pub throughput_min: f64,
    /// The configuration applied at start and on fallback.
    pub safe: Cell,
    /// Operator override: hold this configuration.
    pub pinned: Option<Cell>,
}

/// Allowed ranges, shared by validation and by whoever documents them (API, dashboard).
pub mod limits {
    /// Entropy threshold range in bits (entropy of an 8-bit frame is at most 8 bits).
    pub const ENTROPY_THRESHOLD: (f64, f64) = (0.01, 8.0);
    /// Energy threshold range in J/m.
    pub const ENERGY_THRESHOLD: (f64, f64) = (0.0, 100.0);
    /// Settle delay range in ms.
    pub const SETTLE_MS: (u64, u64) = (100, 60_000);
    /// Measurement window range in ms.
    pub const MEASURE_MS: (u64, u64) = (100, 60_000);
    /// Grace period range in ms.
    pub const GRACE_MS: (u64, u64) = (100, 600_000);
    /// Minimum throughput range (lower bound exclusive).
    pub const THROUGHPUT_MIN: (f64, f64) = (0.0, 1.0);
}

impl ControlParams {
    /// The defaults for a grid: safe values are the maximum frequency and the slowest level, the one
    /// configuration that keeps every app and environment of the paper lossless.
    pub fn defaults(grid: &Grid, controller: ControllerKind) -> Self {
        Self {
            controller,
            entropy_threshold: Bits(0.25),
            energy_threshold: JoulesPerMetre(0.02),
            settle: Duration::from_millis(500),
            measure: Duration::from_millis(1000),
            grace: Duration::from_millis(2000),
            throughput_min: 1.0,
            safe: Cell::new(grid.max_freq(), 0),
            pinned: None,
        }
    }

    /// The safe frequency in kHz.
    pub fn safe_freq(&self, grid: &Grid) -> Khz {
        grid.freq(self.safe)
    }

    /// The safe speed.
    pub fn safe_speed(&self, grid: &Grid) -> MetresPerSecond {
        grid.speed(self.safe)
    }

    /// These parameters with `input` applied, or the first invalid field. `self` is never changed.
    pub fn with(&self, input: &ParamsInput, grid: &Grid) -> Result<ControlParams, ParamError> {
        self.with_all(input, grid).map_err(|mut errors| errors.swap_remove(0))
    }

    /// These parameters with `input` applied, or every invalid field (never an empty list).
    /// `self` is never changed.
    pub fn with_all(&self, input: &ParamsInput, grid: &Grid) -> Result<ControlParams, Vec<ParamError>> {
        let mut next = self.clone();
        let mut errors = Vec::new();
        let mut check = |r: Result<(), ParamError>| {
            if let Err(e) = r {
                errors.push(e);
            }
        };
        if let Some(name) = &input.controller {
            check(name.parse().map(|k| next.controller = k));
        }
        if let Some(v) = input.entropy_threshold {
            check(
                check_f64("entropy_threshold", v, limits::ENTROPY_THRESHOLD, "bits", false)
                    .map(|v| next.entropy_threshold = Bits(v)),
            );
        }
        if let Some(v) = input.energy_threshold {
            check(
                check_f64("energy_threshold", v, limits::ENERGY_THRESHOLD, "J/m", true)
                    .map(|v| next.energy_threshold = JoulesPerMetre(v)),
            );
        }
        if let Some(v) = input.settle_ms {
            check(check_u64("settle_ms", v, limits::SETTLE_MS).map(|v| next.settle = Duration::from_millis(v)));
        }
        if let Some(v) = input.measure_ms {
            check(check_u64("measure_ms", v, limits::MEASURE_MS).map(|v| next.measure = Duration::from_millis(v)));
        }
        if let Some(v) = input.grace_ms {
            check(check_u64("grace_ms", v, limits::GRACE_MS).map(|v| next.grace = Duration::from_millis(v)));
        }
        if let Some(v) = input.throughput_min {
            check(check_f64("throughput_min", v, limits::THROUGHPUT_MIN, "", false).map(|v| next.throughput_min = v));
        }
        if let Some(f) = input.safe_freq_khz {
            check(freq_in_grid("safe_freq_khz", f, grid).map(|i| next.safe.freq = i));
        }
        if let Some(v) = input.safe_speed_mps {
            check(speed_in_grid("safe_speed_mps", v, grid).map(|i| next.safe.level = i));
        }
        if let Some(pin) = input.pinned {
            match pin {
                None => next.pinned = None,
                Some(p) => {
                    let f = freq_in_grid("pinned.freq_khz", p.freq_khz, grid);
                    let l = speed_in_grid("pinned.speed_mps", p.speed_mps, grid);
                    match (f, l) {
                        (Ok(f), Ok(l)) => next.pinned = Some(Cell::new(f, l)),
                        (f, l) => {
                            check(f.map(|_| ()));
                            check(l.map(|_| ()));
                        }
                    }
                }
            }
        }
        if errors.is_empty() { Ok(next) } else { Err(errors) }
    }
}

fn out_of_range(field: &'static str, value: impl fmt::Display, allowed: impl Into<String>) -> ParamError {
    ParamError::OutOfRange { field, value: value.to_string(), allowed: allowed.into() }
}

fn check_f64(
    field: &'static str,
    v: f64,
    (lo, hi): (f64, f64),
    unit: &str,
    lo_inclusive: bool,
) -> Result<f64, ParamError> {
    let open = if lo_inclusive { '[' } else { '(' };
    let allowed = format!("a number in {open}{lo}, {hi}]{}{unit}", if unit.is_empty() { "" } else { " " });
    let low_ok = if lo_inclusive { v >= lo } else { v > lo };
    if v.is_finite() && low_ok && v <= hi { Ok(v) } else { Err(out_of_range(field, v, allowed)) }
}

fn check_u64(field: &'static str, v: u64, (lo, hi): (u64, u64)) -> Result<u64, ParamError> {
    if (lo..=hi).contains(&v) { Ok(v) } else { Err(out_of_range(field, v, format!("an integer in [{lo}, {hi}] ms"))) }
}

fn freq_in_grid(field: &'static str, f: u32, grid: &Grid) -> Result<usize, ParamError> {
    grid.freq_index(Khz(f)).ok_or_else(|| ParamError::NotInGrid {
        field,
        value: format!("{f} kHz"),
        allowed: grid.freqs.iter().map(|k| k.0.to_string()).collect::<Vec<_>>().join(", ") + " kHz",
    })
}

fn speed_in_grid(field: &'static str, v: f64, grid: &Grid) -> Result<usize, ParamError> {
    let found = if v.is_finite() { grid.level_index(MetresPerSecond(v)) } else { None };
    found.ok_or_else(|| ParamError::NotInGrid {
        field,
        value: format!("{v} m/s"),
        allowed: grid.speeds.iter().map(|s| format!("{}", s.0)).collect::<Vec<_>>().join(", ") + " m/s",
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::{Khz, MetresPerSecond};

    fn grid_4x4() -> Grid {
        Grid {
            freqs: vec![Khz(1000), Khz(2000), Khz(3000), Khz(4000)],
            speeds: (1..=4).map(|i| MetresPerSecond(f64::from(i) / 10.0)).collect(),
        }
    }

    fn input() -> ParamsInput {
        ParamsInput::default()
    }

    /// (JSON body, settle_ms read, or the refusal's text)
    #[test]
    fn whole_numbers_may_be_written_as_integral_floats() {
        let cases: [(&str, Result<Option<u64>, &str>); 6] = [
            (r#"{"settle_ms": 500}"#, Ok(Some(500))),
            (r#"{"settle_ms": 500.0}"#, Ok(Some(500))),
            (r#"{"settle_ms": null}"#, Ok(None)),
            (r#"{}"#, Ok(None)),
            (r#"{"settle_ms": 500.5}"#, Err("500.5 is not a whole number")),
            (r#"{"settle_ms": -1}"#, Err("-1 is negative")),
        ];
        for (body, want) in cases {
            let got = serde_json::from_str::<ParamsInput>(body).map(|p| p.settle_ms).map_err(|e| e.to_string());
            match want {
                Ok(v) => assert_eq!(got, Ok(v), "{body}"),
                Err(text) => assert!(got.as_ref().is_err_and(|e| e.contains(text)), "{body}: {got:?}"),
            }
        }
        let pinned: ParamsInput =
            serde_json::from_str(r#"{"pinned": {"freq_khz": 71.0, "speed_mps": 1}}"#).expect("json");
        assert_eq!(pinned.pinned, Some(Some(PinnedInput { freq_khz: 71, speed_mps: 1.0 })));
        assert!(serde_json::from_str::<ParamsInput>(r#"{"safe_freq_khz": 5000000000}"#).is_err(), "over u32");
    }

    #[test]
    fn invalid_values_are_rejected_with_the_field_named_and_change_nothing() {
        let grid = grid_4x4();
        let base = ControlParams::defaults(&grid, ControllerKind::Frontier);
        let cases: Vec<(&str, ParamsInput)> = vec![
            ("entropy_threshold", ParamsInput { entropy_threshold: Some(f64::NAN), ..input() }),
            ("entropy_threshold", ParamsInput { entropy_threshold: Some(-1.0), ..input() }),
            ("entropy_threshold", ParamsInput { entropy_threshold: Some(0.0), ..input() }),
            ("energy_threshold", ParamsInput { energy_threshold: Some(f64::INFINITY), ..input() }),
            ("energy_threshold", ParamsInput { energy_threshold: Some(-0.1), ..input() }),
            ("settle_ms", ParamsInput { settle_ms: Some(10), ..input() }),
            ("measure_ms", ParamsInput { measure_ms: Some(0), ..input() }),
            ("grace_ms", ParamsInput { grace_ms: Some(10_000_000), ..input() }),
            ("throughput_min", ParamsInput { throughput_min: Some(1.5), ..input() }),
            ("throughput_min", ParamsInput { throughput_min: Some(0.0), ..input() }),
            ("safe_freq_khz", ParamsInput { safe_freq_khz: Some(123), ..input() }),
            ("safe_speed_mps", ParamsInput { safe_speed_mps: Some(9.0), ..input() }),
            ("safe_speed_mps", ParamsInput { safe_speed_mps: Some(f64::NAN), ..input() }),
            ("controller", ParamsInput { controller: Some("fastest".into()), ..input() }),
            (
                "pinned.speed_mps",
                ParamsInput { pinned: Some(Some(PinnedInput { freq_khz: 1000, speed_mps: 0.33 })), ..input() },
            ),
            // A valid field before an invalid one must not be half-applied.
            ("throughput_min", ParamsInput { entropy_threshold: Some(1.0), throughput_min: Some(-3.0), ..input() }),
        ];
        for (field, proposal) in cases {
            let before = base.clone();
            let err = base.with(&proposal, &grid).expect_err(field);
            assert_eq!(err.field(), field, "{err}");
            let msg = err.to_string();
            assert!(msg.starts_with(field) || field == "controller", "message names the field: {msg}");
            assert!(msg.contains("must be"), "message gives the allowed range: {msg}");
            assert_eq!(base, before);
        }
    }

    #[test]
    fn valid_values_are_applied() {
        let grid = grid_4x4();
        let base = ControlParams::defaults(&grid, ControllerKind::Paper);
        let next = base
            .with(
                &ParamsInput {
                    controller: Some("frontier".into()),
                    entropy_threshold: Some(0.5),
                    settle_ms: Some(800),
                    safe_freq_khz: Some(2000),
                    safe_speed_mps: Some(0.2),
                    pinned: Some(Some(PinnedInput { freq_khz: 1000, speed_mps: 0.4 })),
                    ..input()
                },
                &grid,
            )
            .expect("valid");
        assert_eq!(next.controller, ControllerKind::Frontier);
        assert_eq!(next.entropy_threshold, Bits(0.5));
        assert_eq!(next.settle, Duration::from_millis(800));
        assert_eq!(next.safe, Cell::new(1, 1));
        assert_eq!(next.pinned, Some(Cell::new(0, 3)));
        let unpinned = next.with(&ParamsInput { pinned: Some(None), ..input() }, &grid).expect("valid");
        assert_eq!(unpinned.pinned, None);
    }

    #[test]
    fn every_controller_name_round_trips() {
        for k in ControllerKind::ALL {
            assert_eq!(k.as_str().parse::<ControllerKind>(), Ok(k));
        }
    }
}
