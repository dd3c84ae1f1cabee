//! A time in a query: Unix milliseconds, an RFC 3339 date-time (`2026-12-16T08:00:00Z`,
//! `2026-12-16T09:00:00+01:00`) or a day (`2026-12-16`, midnight UTC). Anything else is refused
//! with what was expected, by the query's field name.

use serde::de::{self, Deserializer, Visitor};
use time::format_description::well_known::Rfc3339;

/// A time as Unix milliseconds, however the query wrote it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimeArg(pub i64);

/// What a query time may be, for error messages and the OpenAPI document.
pub const EXPECTED: &str = "Unix ms, an RFC 3339 time such as 2026-12-16T08:00:00Z, or a day such as 2026-12-16";

impl TimeArg {
    /// Parses one query value.
    pub fn parse(v: &str) -> Result<TimeArg, String> {
        let v = v.trim();
        if let Ok(ms) = v.parse::<i64>() {
            return Ok(TimeArg(ms));
        }
        let day = format!("{v}T00:00:00Z");
        let parsed = time::OffsetDateTime::parse(v, &Rfc3339)
            .or_else(|_| time::OffsetDateTime::parse(&day, &Rfc3339))
            .map_err(|_| format!("must be {EXPECTED}, got {v:?}"))?;
        i64::try_from(parsed.unix_timestamp_nanos() / 1_000_000)
            .map(TimeArg)
            .map_err(|_| format!("out of range: {v:?}"))
    }
}

/// Optional query times, as `Option<TimeArg>` fields use them.
pub fn ms(t: Option<TimeArg>) -> Option<i64> {
    t.map(|t| t.0)
}

impl<'de> serde::Deserialize<'de> for TimeArg {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<TimeArg, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = TimeArg;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(EXPECTED)
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<TimeArg, E> {
                Ok(TimeArg(v))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<TimeArg, E> {
                i64::try_from(v).map(TimeArg).map_err(|_| E::custom(format!("out of range: {v}")))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<TimeArg, E> {
                TimeArg::parse(v).map_err(E::custom)
            }
        }
        d.deserialize_any(V)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// (written, Unix ms or None when refused)
    #[test]
    fn times_are_ms_rfc_3339_or_days() {
        let cases = [
            ("1797379200000", Some(1_797_379_200_000)),
            ("2026-12-16T00:00:00Z", Some(1_797_379_200_000)),
            ("2026-12-16T01:00:00+01:00", Some(1_797_379_200_000)),
            ("2026-12-16T00:00:00.250Z", Some(1_797_379_200_250)),
            ("2026-12-16", Some(1_797_379_200_000)),
            ("-5", Some(-5)),
            ("yesterday", None),
            ("2026-13-01", None),
            ("2026-12-16 00:00", None),
        ];
        for (v, ms) in cases {
            assert_eq!(TimeArg::parse(v).ok().map(|t| t.0), ms, "{v}");
        }
        let err = TimeArg::parse("soon").expect_err("refused");
        assert!(err.contains("RFC 3339") && err.contains("\"soon\""), "{err}");
    }
}
