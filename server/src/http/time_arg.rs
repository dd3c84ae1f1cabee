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

/// A date from 1970 to 2099 (one not in its month, such as `2026-02-30`, is refused by the parser).
macro_rules! date_1970_2099 {
    () => {
        "(19[7-9][0-9]|20[0-9]{2})-(0[1-9]|1[0-2])-(0[1-9]|[12][0-9]|3[01])"
    };
}

/// A day from 1970-01-01 to 2100-01-01 as `YYYY-MM-DD`: what the parser and the bounds admit.
pub const DAY_PATTERN: &str = concat!("^(", date_1970_2099!(), "|2100-01-01)$");

/// An RFC 3339 date-time from 1970 to 2100-01-01T00:00:00Z with its offset, as the parser reads
/// it (a leap second only as 23:59:60 UTC). An offset that moves it outside, such as
/// `1970-01-01T00:30:00+01:00`, is refused by the bounds, which no pattern says.
pub const DATE_TIME_PATTERN: &str = concat!(
    "^(",
    date_1970_2099!(),
    "[Tt](([01][0-9]|2[0-3]):[0-5][0-9]:[0-5][0-9](\\.[0-9]+)?([Zz]|[+-]([01][0-9]|2[0-3]):[0-5][0-9])",
    "|23:59:60(\\.[0-9]+)?([Zz]|\\+00:00))",
    "|2100-01-01[Tt]00:00:00(\\.0+)?([Zz]|\\+00:00))$"
);

/// The query's three forms, as the OpenAPI document gives them: a generated client takes an
/// integer, a date-time or a date.
impl utoipa::PartialSchema for TimeArg {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{KnownFormat, ObjectBuilder, OneOfBuilder, SchemaFormat, Type};
        let ms = ObjectBuilder::new()
            .schema_type(Type::Integer)
            .format(Some(SchemaFormat::KnownFormat(KnownFormat::Int64)))
            .minimum(Some(0))
            .maximum(Some(crate::service::bounds::MAX_UNIX_MS))
            .description(Some("Unix ms"));
        let text = |format: KnownFormat, pattern: &str, description: &str| {
            ObjectBuilder::new()
                .schema_type(Type::String)
                .format(Some(SchemaFormat::KnownFormat(format)))
                .pattern(Some(pattern))
                .description(Some(description))
        };
        OneOfBuilder::new()
            .item(ms)
            .item(text(KnownFormat::DateTime, DATE_TIME_PATTERN, "RFC 3339, with its offset, from 1970 to 2100 UTC"))
            .item(text(KnownFormat::Date, DAY_PATTERN, "a day, from its midnight UTC"))
            .description(Some(EXPECTED))
            .into()
    }
}

impl utoipa::ToSchema for TimeArg {}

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

    /// What the document's patterns admit, the parser reads (and what they refuse is refused).
    #[test]
    fn the_documented_patterns_agree_with_the_parser() {
        let day = regex::Regex::new(DAY_PATTERN).expect("day pattern");
        let date_time = regex::Regex::new(DATE_TIME_PATTERN).expect("date-time pattern");
        for v in ["1970-01-01", "2026-12-16", "2099-12-31", "2024-02-29", "2100-01-01"] {
            assert!(day.is_match(v) && TimeArg::parse(v).is_ok(), "{v}");
        }
        for v in ["2214-84-86", "2026-13-01", "2026-00-10", "2026-12-32", "1969-12-31", "2100-01-02", "26-12-16"] {
            assert!(!day.is_match(v), "{v}");
        }
        for v in [
            "2026-12-16T08:00:00Z",
            "2026-12-16t08:00:00z",
            "2026-12-16T08:00:00.123456789+01:00",
            "2026-12-16T23:59:59-05:30",
        ] {
            assert!(date_time.is_match(v) && TimeArg::parse(v).is_ok(), "{v}");
        }
        for v in [
            "2026-12-16T24:00:00Z",
            "2026-12-16T08:60:00Z",
            "2026-12-16T08:00:00",
            "2026-12-16 08:00:00Z",
            "2214-84-86T08:00:00Z",
        ] {
            assert!(!date_time.is_match(v), "{v}");
        }
        // Leap seconds as the parser takes them: at 23:59:60 UTC only.
        assert!(date_time.is_match("2016-12-31T23:59:60Z") && TimeArg::parse("2016-12-31T23:59:60Z").is_ok());
        for v in ["2016-12-31T23:59:60+01:00", "2016-12-31T12:59:60Z"] {
            assert!(!date_time.is_match(v) && TimeArg::parse(v).is_err(), "{v}");
        }
    }

    #[test]
    fn parse_errors_name_the_value() {
        let err = TimeArg::parse("soon").expect_err("refused");
        assert!(err.contains("RFC 3339") && err.contains("\"soon\""), "{err}");
    }
}
