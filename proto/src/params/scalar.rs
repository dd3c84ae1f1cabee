//! What a scalar parameter of the table is made of: its raw value as JSON carries it (`f64`, or a
//! whole `u64`), the range that raw value must lie in, and the typed value the controller reads
//! (a unit, a `Duration`). The table (`super::table`) names one of each per parameter; validation,
//! the form's range text, the OpenAPI bounds and the property tests' values all come from them.

use super::ParamError;
use crate::units::{Bits, JoulesPerMetre};
use serde::{Deserialize, Deserializer};
use std::time::Duration;

/// A raw parameter value as JSON carries it.
pub trait Raw: Copy + PartialEq + std::fmt::Debug + serde::Serialize + Sized {
    /// Reads it (whole numbers accept `71.0`, as JSON Schema clients may write them).
    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error>;
}

impl Raw for f64 {
    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        f64::deserialize(d)
    }
}

impl Raw for u64 {
    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        super::whole::value(d)
    }
}

/// `Option<R>` through [`Raw::read`] (serde's `deserialize_with` for the table's fields).
pub fn read_option<'de, D: Deserializer<'de>, R: Raw>(d: D) -> Result<Option<R>, D::Error> {
    struct Some_<R>(R);
    impl<'de, R: Raw> Deserialize<'de> for Some_<R> {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            R::read(d).map(Some_)
        }
    }
    Ok(Option::<Some_<R>>::deserialize(d)?.map(|s| s.0))
}

/// The typed value a controller reads, and its raw form.
pub trait Typed: Copy {
    type Raw: Raw;
    fn from_raw(raw: Self::Raw) -> Self;
    fn to_raw(self) -> Self::Raw;
}

impl Typed for f64 {
    type Raw = f64;
    fn from_raw(raw: f64) -> Self {
        raw
    }
    fn to_raw(self) -> f64 {
        self
    }
}

impl Typed for Bits {
    type Raw = f64;
    fn from_raw(raw: f64) -> Self {
        Bits(raw)
    }
    fn to_raw(self) -> f64 {
        self.0
    }
}

impl Typed for JoulesPerMetre {
    type Raw = f64;
    fn from_raw(raw: f64) -> Self {
        JoulesPerMetre(raw)
    }
    fn to_raw(self) -> f64 {
        self.0
    }
}

/// Milliseconds on the wire.
impl Typed for Duration {
    type Raw = u64;
    fn from_raw(raw: u64) -> Self {
        Duration::from_millis(raw)
    }
    fn to_raw(self) -> u64 {
        self.as_millis() as u64
    }
}

/// The range a parameter's raw value must lie in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Range {
    /// A finite number in `(lo, hi]` (`lo_open`) or `[lo, hi]`.
    Number { lo: f64, hi: f64, lo_open: bool, unit: &'static str },
    /// A whole number in `[lo, hi]`.
    Whole { lo: u64, hi: u64, unit: &'static str },
}

impl Range {
    /// The range in words, as a form shows it: "0.01 to 8 bits", "above 0, at most 1".
    pub fn words(&self) -> String {
        let unit = |u: &str| if u.is_empty() { String::new() } else { format!(" {u}") };
        match *self {
            Range::Number { lo, hi, lo_open: true, unit: u } => format!("above {lo}, at most {hi}{}", unit(u)),
            Range::Number { lo, hi, lo_open: false, unit: u } => format!("{lo} to {hi}{}", unit(u)),
            Range::Whole { lo, hi, unit: u } => format!("{lo} to {hi}{}", unit(u)),
        }
    }

    /// A value at `t` of the way through the range, `t` in [0, 1] (an open end is never reached):
    /// what a property test draws from.
    pub fn at(&self, t: f64) -> serde_json::Value {
        let t = t.clamp(0.0, 1.0);
        match *self {
            Range::Number { lo, hi, lo_open, .. } => {
                let v = lo + (hi - lo) * t;
                let v = if lo_open && v <= lo { lo + (hi - lo) * 1e-9 } else { v };
                serde_json::Value::from(v.min(hi))
            }
            Range::Whole { lo, hi, .. } => serde_json::Value::from(lo + ((hi - lo) as f64 * t).round() as u64),
        }
    }
}

/// A raw value checked against its range.
pub trait Checked: Raw {
    fn check(self, field: &'static str, range: &Range) -> Result<Self, ParamError>;
}

impl Checked for f64 {
    fn check(self, field: &'static str, range: &Range) -> Result<f64, ParamError> {
        let Range::Number { lo, hi, lo_open, unit } = *range else {
            return Err(super::out_of_range(field, self, "a whole number"));
        };
        let open = if lo_open { '(' } else { '[' };
        let allowed = format!("a number in {open}{lo}, {hi}]{}{unit}", if unit.is_empty() { "" } else { " " });
        let low_ok = if lo_open { self > lo } else { self >= lo };
        if self.is_finite() && low_ok && self <= hi { Ok(self) } else { Err(super::out_of_range(field, self, allowed)) }
    }
}

impl Checked for u64 {
    fn check(self, field: &'static str, range: &Range) -> Result<u64, ParamError> {
        let Range::Whole { lo, hi, unit } = *range else {
            return Err(super::out_of_range(field, self, "a number"));
        };
        if (lo..=hi).contains(&self) {
            Ok(self)
        } else {
            Err(super::out_of_range(field, self, format!("an integer in [{lo}, {hi}] {unit}")))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// (range, words)
    #[test]
    fn ranges_say_themselves() {
        let cases = [
            (Range::Number { lo: 0.01, hi: 8.0, lo_open: false, unit: "bits" }, "0.01 to 8 bits"),
            (Range::Number { lo: 0.0, hi: 1.0, lo_open: true, unit: "" }, "above 0, at most 1"),
            (Range::Whole { lo: 100, hi: 60_000, unit: "ms" }, "100 to 60000 ms"),
        ];
        for (range, words) in cases {
            assert_eq!(range.words(), words);
        }
    }

    #[test]
    fn values_drawn_from_a_range_are_in_it() {
        let open = Range::Number { lo: 0.0, hi: 1.0, lo_open: true, unit: "" };
        for t in [0.0, 0.5, 1.0] {
            let v = open.at(t).as_f64().expect("number");
            assert!(v.check("x", &open).is_ok(), "{v}");
        }
        let whole = Range::Whole { lo: 100, hi: 600_000, unit: "ms" };
        for t in [0.0, 0.3, 1.0] {
            let v = whole.at(t).as_u64().expect("whole");
            assert!(v.check("x", &whole).is_ok(), "{v}");
        }
    }
}
