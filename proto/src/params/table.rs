//! The parameters, defined once. Each scalar parameter is one entry of the table below: its name
//! on the wire and in REST, the field the controller reads with its type, the form's label, its
//! range and its default. From the table follow the REST body and the wire proposal
//! ([`ParamsInput`]), the reported configuration ([`ConfigWire`], where a parameter a robot does
//! not send reads as its default, so robots of another build still talk to this one), the
//! validated [`ControlParams`], the validation with its bounds, the form ([`fields`]) and the
//! values property tests draw ([`SCALARS`]). The controller, the safe configuration and the pin are
//! tied to the robot's grid and written beside the table once.

use super::scalar::{Checked, Range, Typed, read_option};
use super::{ControllerKind, FieldKind, FieldSpec, ParamError, PinnedInput};
use crate::grid::{Cell, Grid};
use crate::units::{Bits, JoulesPerMetre};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// One scalar parameter as the table defines it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScalarSpec {
    /// Its name on the wire and in REST.
    pub name: &'static str,
    pub label: &'static str,
    pub range: Range,
}

macro_rules! parameters {
    ($(
        $(#[doc = $doc:literal])+
        $name:ident: $raw:ty => $field:ident: $typed:ty, $label:literal, $range:expr, default $default:expr;
    )+) => {
        /// A proposed change, in raw numbers as they arrive from a command line or the network: the
        /// REST API's request body, the wire's proposal and the agent's flags. Absent (`None`)
        /// leaves a value as it is; `pinned: null` (`Some(None)`) removes the pin. Unknown fields are
        /// refused.
        #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
        #[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
        #[serde(deny_unknown_fields)]
        pub struct ParamsInput {
            /// Which policy runs: frontier, paper, ondemand, hs, as, as-star.
            #[serde(default, skip_serializing_if = "Option::is_none")]
            pub controller: Option<String>,
            $(
                $(#[doc = $doc])+
                #[serde(default, deserialize_with = "read_option", skip_serializing_if = "Option::is_none")]
                pub $name: Option<$raw>,
            )+
            /// Frequency applied at start and on fallback (kHz, from the robot's table).
            #[serde(default, deserialize_with = "super::whole::option", skip_serializing_if = "Option::is_none")]
            pub safe_freq_khz: Option<u32>,
            /// Speed applied at start and on fallback (m/s, one of the robot's levels).
            #[serde(default, skip_serializing_if = "Option::is_none")]
            pub safe_speed_mps: Option<f64>,
            /// `{"freq_khz", "speed_mps"}` to hold a configuration, `null` to unpin, absent to leave as is.
            #[serde(default, with = "crate::wire::double_option", skip_serializing_if = "Option::is_none")]
            #[cfg_attr(feature = "openapi", schema(value_type = Option<PinnedInput>))]
            pub pinned: Option<Option<PinnedInput>>,
        }

        impl ParamsInput {
            /// The names of the values this change sets (a pin removed included).
            pub fn names(&self) -> Vec<&'static str> {
                let mut names = Vec::new();
                if self.controller.is_some() {
                    names.push("controller");
                }
                $( if self.$name.is_some() { names.push(stringify!($name)); } )+
                if self.safe_freq_khz.is_some() {
                    names.push("safe_freq_khz");
                }
                if self.safe_speed_mps.is_some() {
                    names.push("safe_speed_mps");
                }
                if self.pinned.is_some() {
                    names.push("pinned");
                }
                names
            }
        }

        /// Validated thresholds and safe initial values.
        #[derive(Debug, Clone, PartialEq)]
        pub struct ControlParams {
            /// Which policy runs.
            pub controller: ControllerKind,
            $(
                $(#[doc = $doc])+
                pub $field: $typed,
            )+
            /// The configuration applied at start and on fallback.
            pub safe: Cell,
            /// Operator override: hold this configuration.
            pub pinned: Option<Cell>,
        }

        /// The configuration a robot reports: thresholds, safe values, controller, pin. A scalar
        /// parameter it does not send (a robot of a build without it) reads as its default.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(from = "ConfigWireIn")]
        pub struct ConfigWire {
            pub controller: ControllerKind,
            $( pub $name: $raw, )+
            pub safe_freq_khz: u32,
            pub safe_speed_mps: f64,
            pub pinned: Option<PinnedInput>,
        }

        /// [`ConfigWire`] as read, before the defaults of what was not sent.
        #[derive(Deserialize)]
        struct ConfigWireIn {
            controller: ControllerKind,
            $(
                #[serde(default, deserialize_with = "read_option")]
                $name: Option<$raw>,
            )+
            safe_freq_khz: u32,
            safe_speed_mps: f64,
            pinned: Option<PinnedInput>,
        }

        impl From<ConfigWireIn> for ConfigWire {
            fn from(w: ConfigWireIn) -> ConfigWire {
                ConfigWire {
                    controller: w.controller,
                    $( $name: w.$name.unwrap_or_else(|| <$typed as Typed>::to_raw($default)), )+
                    safe_freq_khz: w.safe_freq_khz,
                    safe_speed_mps: w.safe_speed_mps,
                    pinned: w.pinned,
                }
            }
        }

        /// Every scalar parameter, in table order.
        pub const SCALARS: [ScalarSpec; [$(stringify!($name)),+].len()] = [
            $(
                ScalarSpec {
                    name: stringify!($name),
                    label: $label,
                    range: $range,
                },
            )+
        ];

        impl ControlParams {
            /// The defaults for a grid: safe values are the maximum frequency and the slowest level,
            /// the one configuration that keeps every app and environment of the paper lossless.
            pub fn defaults(grid: &Grid, controller: ControllerKind) -> Self {
                Self {
                    controller,
                    $( $field: $default, )+
                    safe: Cell::new(grid.max_freq(), 0),
                    pinned: None,
                }
            }

            /// Applies the scalar parameters `input` sets to `next`, each checked against its range;
            /// a refused one is reported to `check` and leaves `next` as it was.
            pub(super) fn apply_scalars(input: &ParamsInput, next: &mut ControlParams, check: &mut impl FnMut(Result<(), ParamError>)) {
                let mut i = 0;
                $(
                    if let Some(v) = input.$name {
                        let range = SCALARS[i].range;
                        check(v.check(stringify!($name), &range).map(|v: $raw| next.$field = <$typed as Typed>::from_raw(v)));
                    }
                    i += 1;
                )+
                let _ = i;
            }
        }

        impl ConfigWire {
            /// The wire form of validated parameters.
            pub fn from_params(p: &ControlParams, grid: &Grid) -> Self {
                Self {
                    controller: p.controller,
                    $( $name: <$typed as Typed>::to_raw(p.$field), )+
                    safe_freq_khz: grid.freq(p.safe).0,
                    safe_speed_mps: grid.speed(p.safe).0,
                    pinned: p.pinned.map(|c| PinnedInput { freq_khz: grid.freq(c).0, speed_mps: grid.speed(c).0 }),
                }
            }

            /// The names of the values on which `other` differs from this one, in the table's order
            /// (the controller first, the pin last): a desired configuration against what a robot
            /// reports is its drift.
            pub fn differing(&self, other: &ConfigWire) -> Vec<&'static str> {
                let mut names = Vec::new();
                if self.controller != other.controller {
                    names.push("controller");
                }
                $( if self.$name != other.$name { names.push(stringify!($name)); } )+
                if self.safe_freq_khz != other.safe_freq_khz {
                    names.push("safe_freq_khz");
                }
                if self.safe_speed_mps != other.safe_speed_mps {
                    names.push("safe_speed_mps");
                }
                if self.pinned != other.pinned {
                    names.push("pinned");
                }
                names
            }

            /// Every value as a change (what a robot reports, applied on defaults, is itself).
            pub fn to_input(&self) -> ParamsInput {
                ParamsInput {
                    controller: None,
                    $( $name: Some(self.$name), )+
                    safe_freq_khz: Some(self.safe_freq_khz),
                    safe_speed_mps: Some(self.safe_speed_mps),
                    pinned: Some(self.pinned),
                }
            }
        }
    };
}

parameters! {
    /// Retune when the (filtered) entropy moves more than this from the value of the last tuning
    /// (bits).
    entropy_threshold: f64 => entropy_threshold: Bits, "Entropy threshold",
        Range::Number { lo: 0.01, hi: 8.0, lo_open: true, unit: "bits" }, default Bits(0.25);
    /// A candidate replaces the best only if it improves J/m by more than this (J/m).
    energy_threshold: f64 => energy_threshold: JoulesPerMetre, "Energy threshold",
        Range::Number { lo: 0.0, hi: 100.0, lo_open: false, unit: "J/m" }, default JoulesPerMetre(0.02);
    /// Wait after applying a configuration before measuring it (ms).
    settle_ms: u64 => settle: Duration, "Settle delay",
        Range::Whole { lo: 100, hi: 60_000, unit: "ms" }, default Duration::from_millis(500);
    /// Length of the window a measurement averages over (ms).
    measure_ms: u64 => measure: Duration, "Measurement window",
        Range::Whole { lo: 100, hi: 60_000, unit: "ms" }, default Duration::from_millis(1000);
    /// How long throughput may stay below the minimum (or a sensor stay silent) before falling
    /// back (ms).
    grace_ms: u64 => grace: Duration, "Grace period",
        Range::Whole { lo: 100, hi: 600_000, unit: "ms" }, default Duration::from_millis(2000);
    /// Minimum acceptable throughput, in (0, 1].
    throughput_min: f64 => throughput_min: f64, "Minimum throughput",
        Range::Number { lo: 0.0, hi: 1.0, lo_open: true, unit: "" }, default 1.0;
}

/// Every settable parameter but the pin, in form order: the controller, the table's scalars, the
/// safe configuration.
pub fn fields() -> Vec<FieldSpec> {
    let controller = FieldSpec {
        name: "controller",
        label: "Controller",
        kind: FieldKind::Controller,
        range: "frontier is ours; paper is the paper's".into(),
    };
    let scalars = SCALARS.iter().map(|s| FieldSpec {
        name: s.name,
        label: s.label,
        kind: match s.range {
            Range::Number { .. } => FieldKind::Number,
            Range::Whole { .. } => FieldKind::Integer,
        },
        range: s.range.words(),
    });
    let safe = [
        FieldSpec {
            name: "safe_freq_khz",
            label: "Safe frequency",
            kind: FieldKind::Frequency,
            range: "from the robot's table".into(),
        },
        FieldSpec {
            name: "safe_speed_mps",
            label: "Safe speed (m/s)",
            kind: FieldKind::Speed,
            range: "one of the robot's motor levels".into(),
        },
    ];
    std::iter::once(controller).chain(scalars).chain(safe).collect()
}

/// A change setting each scalar parameter to the value `ts[i]` of the way through its range (what
/// property tests draw, so a new parameter is drawn by itself); parameters past `ts` are left out.
pub fn scalars_at(ts: &[f64]) -> Result<ParamsInput, serde_json::Error> {
    let values = SCALARS.iter().zip(ts).map(|(s, t)| (s.name.to_owned(), s.range.at(*t)));
    serde_json::from_value(serde_json::Value::Object(values.collect()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::{Khz, MetresPerSecond};

    fn grid() -> Grid {
        Grid { freqs: vec![Khz(1000), Khz(2000)], speeds: vec![MetresPerSecond(0.1), MetresPerSecond(0.2)] }
    }

    /// A value past a range's end: what validation must refuse.
    fn outside(range: &Range) -> serde_json::Value {
        match *range {
            Range::Number { hi, .. } => serde_json::Value::from(hi * 2.0 + 1.0),
            Range::Whole { hi, .. } => serde_json::Value::from(hi + 1),
        }
    }

    /// Every entry of the table is, by itself, a field of the REST body and the wire proposal, a
    /// value of the reported configuration, validated with its range, a field of the form, drawn
    /// by the property tests, and optional on the wire with its default.
    #[test]
    fn each_table_entry_is_everywhere_a_parameter_is() {
        let grid = grid();
        let defaults = ControlParams::defaults(&grid, ControllerKind::Frontier);
        let form = fields();
        for spec in SCALARS {
            let name = spec.name;
            let value = spec.range.at(0.37);
            // The REST body and the wire proposal.
            let body = serde_json::json!({ name: value });
            let input: ParamsInput = serde_json::from_value(body.clone()).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(serde_json::to_value(&input).expect("json"), body, "{name} round-trips");
            let proposal: crate::wire::ConfigProposal =
                serde_json::from_value(serde_json::json!({ "schema": 2, name: value })).expect("proposal");
            assert_eq!(proposal.change, input, "{name}: the wire's proposal is the REST body");
            assert_eq!(input.names(), [name], "{name}: the change names what it sets");
            // Validation, and the reported configuration.
            let applied = defaults.with(&input, &grid).unwrap_or_else(|e| panic!("{name}: {e}"));
            let reported = serde_json::to_value(ConfigWire::from_params(&applied, &grid)).expect("json");
            assert_eq!(reported[name].as_f64(), value.as_f64(), "{name} reported as applied");
            let bad: ParamsInput =
                serde_json::from_value(serde_json::json!({ name: outside(&spec.range) })).expect("json");
            let err = defaults.with(&bad, &grid).expect_err(name);
            assert_eq!(err.field(), name, "{err}");
            // The form.
            let field = form.iter().find(|f| f.name == name).unwrap_or_else(|| panic!("{name} in the form"));
            assert_eq!((field.label, field.range.clone()), (spec.label, spec.range.words()));
            // Optional on the wire: a robot of a build without it reports its default.
            let mut older = serde_json::to_value(ConfigWire::from_params(&defaults, &grid)).expect("json");
            older.as_object_mut().expect("object").remove(name);
            let read: ConfigWire = serde_json::from_value(older).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(read, ConfigWire::from_params(&defaults, &grid), "{name} absent reads as its default");
        }
        // Drift: a configuration differs from itself nowhere and from one changed value there only.
        let base = ConfigWire::from_params(&defaults, &grid);
        assert!(base.differing(&base).is_empty());
        for spec in SCALARS {
            let input: ParamsInput =
                serde_json::from_value(serde_json::json!({ spec.name: spec.range.at(0.37) })).expect("input");
            let changed = ConfigWire::from_params(&defaults.with(&input, &grid).expect("valid"), &grid);
            assert_eq!(base.differing(&changed), [spec.name], "{}", spec.name);
        }
        // The property tests' values: every parameter drawn, each within its range.
        let drawn = scalars_at(&vec![0.5; SCALARS.len()]).expect("drawn");
        let drawn = serde_json::to_value(&drawn).expect("json");
        assert_eq!(drawn.as_object().map(|o| o.len()), Some(SCALARS.len()), "{drawn}");
        assert_eq!(form.len(), SCALARS.len() + 3, "controller, the table, the safe frequency and speed");
    }

    /// A proposal naming a parameter this build does not know is refused whole (an older robot
    /// asked for a newer parameter says so, and changes nothing).
    #[test]
    fn an_unknown_parameter_is_refused() {
        let err = serde_json::from_str::<ParamsInput>(r#"{"settle_ms": 600, "density_threshold": 0.2}"#)
            .expect_err("unknown");
        assert!(err.to_string().contains("density_threshold"), "{err}");
    }
}
