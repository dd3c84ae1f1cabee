//! The thresholds and safe initial values of a controller: one validated struct.
//!
//! The parameters are defined once, in [`table`]. Every change goes through
//! [`ControlParams::with`], which validates the whole result against the robot's grid before
//! anything is replaced, so a rejected proposal changes nothing.

mod scalar;
mod table;

pub use scalar::{Range, Typed};
pub use table::{ConfigWire, ControlParams, ParamsInput, SCALARS, ScalarSpec, fields, scalars_at};

use crate::grid::{Cell, Grid};
use crate::units::{Khz, MetresPerSecond};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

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

/// On the wire a controller is its name; a name this build does not know is refused when the
/// message is decoded. `survey` is known (a robot reports it while it sweeps its grid for an
/// operator), though it is not a controller one may choose ([`FromStr`] refuses it).
impl Serialize for ControllerKind {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl<'de> Deserialize<'de> for ControllerKind {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = <std::borrow::Cow<'de, str>>::deserialize(d)?;
        ControllerKind::named(&name).map_err(serde::de::Error::custom)
    }
}

impl ControllerKind {
    /// The controller a robot reports by `name` (`survey` included), as the wire reads it; a name
    /// to choose is parsed with [`FromStr`], which refuses `survey`.
    pub fn named(name: &str) -> Result<ControllerKind, ParamError> {
        if name == ControllerKind::Survey.as_str() { Ok(ControllerKind::Survey) } else { name.parse() }
    }
}

/// A controller as stored (the database's text column): a survey's periods included.
impl TryFrom<String> for ControllerKind {
    type Error = ParamError;
    fn try_from(s: String) -> Result<Self, ParamError> {
        ControllerKind::named(&s)
    }
}

impl FromStr for ControllerKind {
    type Err = ParamError;
    fn from_str(s: &str) -> Result<Self, ParamError> {
        // A survey is a command, not a controller to run: it is not accepted as one.
        Self::ALL.into_iter().find(|k| k.as_str() == s).ok_or_else(|| ParamError::UnknownController {
            // Quoted back bounded: a peer's name can be as long as a message.
            name: s.chars().take(64).collect(),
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

/// Whole numbers as JSON may write them: `71` or `71.0` (JSON Schema calls both integers, so a
/// client generated from the API's schema may send either); `71.5`, negatives and values out of
/// the type's range are refused by name.
pub(crate) mod whole {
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
#[derive(Debug, Clone, PartialEq)]
pub struct FieldSpec {
    pub name: &'static str,
    pub label: &'static str,
    pub kind: FieldKind,
    /// The allowed values in words (grid-bound fields list the robot's values instead).
    pub range: String,
}

impl ControlParams {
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
        ControlParams::apply_scalars(input, &mut next, &mut check);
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

pub(crate) fn out_of_range(field: &'static str, value: impl fmt::Display, allowed: impl Into<String>) -> ParamError {
    ParamError::OutOfRange { field, value: value.to_string(), allowed: allowed.into() }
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
    use crate::units::Bits;
    use crate::units::{Khz, MetresPerSecond};
    use std::time::Duration;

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
        // A robot reports `survey` while it sweeps; nobody may choose it.
        assert_eq!(ControllerKind::named("survey"), Ok(ControllerKind::Survey));
        assert!("survey".parse::<ControllerKind>().is_err());
        assert!(ControllerKind::named("fastest").is_err());
    }
}
