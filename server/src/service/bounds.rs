//! Bounds of what a question may ask for, shared by the service, HTTP and its OpenAPI document: a
//! value outside them is refused naming the argument (a 422), never arithmetic that overflows into
//! a 500.

use super::{Problem, ReadError};

/// Latest time a query may name: 2100-01-01T00:00:00Z in Unix milliseconds.
pub const MAX_UNIX_MS: i64 = 4_102_444_800_000;
/// Longest leg a planner may ask about, metres (ten thousand kilometres).
pub const MAX_LEG_M: f64 = 1e7;
/// Highest entropy of an 8-bit histogram is 8 bits; 64 leaves room for other signals.
pub const MAX_ENTROPY_BITS: f64 = 64.0;

/// A time range `[from, to)` in Unix ms, within bounds and not empty.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Span {
    pub from: i64,
    pub to: i64,
}

impl Span {
    /// As the store takes it.
    pub fn pair(self) -> (i64, i64) {
        (self.from, self.to)
    }
}

/// Collects every out-of-bounds parameter of one request, so a 422 names them all.
#[derive(Debug, Default)]
pub struct Check(Vec<Problem>);

impl Check {
    /// A Unix time in ms within `[0, MAX_UNIX_MS]`.
    pub fn time(&mut self, field: &str, v: Option<i64>) -> &mut Self {
        if let Some(v) = v
            && !(0..=MAX_UNIX_MS).contains(&v)
        {
            self.fail(field, format!("must be a Unix time in ms from 0 to {MAX_UNIX_MS} (1970 to 2100), got {v}"));
        }
        self
    }

    /// A finite number in `[lo, hi]` (`lo` excluded when `open_lo`).
    pub fn number(&mut self, field: &str, v: Option<f64>, lo: f64, hi: f64, open_lo: bool, unit: &str) -> &mut Self {
        if let Some(v) = v {
            let above = if open_lo { v > lo } else { v >= lo };
            if !(v.is_finite() && above && v <= hi) {
                let left = if open_lo { "(" } else { "[" };
                self.fail(field, format!("must be a number in {left}{lo}, {hi}] {unit}, got {v}"));
            }
        }
        self
    }

    /// A string of at most `max` characters (JSON Schema's `maxLength` counts characters).
    pub fn text(&mut self, field: &str, v: Option<&str>, max: usize) -> &mut Self {
        if let Some(n) = v.map(|v| v.chars().count())
            && n > max
        {
            self.fail(field, format!("must be at most {max} characters, got {n}"));
        }
        self
    }

    /// Adds a problem.
    pub fn fail(&mut self, field: &str, message: String) -> &mut Self {
        self.0.push(Problem { field: field.to_owned(), message });
        self
    }

    /// `Ok` when nothing failed, else every problem.
    pub fn done(&mut self) -> Result<(), ReadError> {
        if self.0.is_empty() { Ok(()) } else { Err(ReadError::Invalid(std::mem::take(&mut self.0))) }
    }
}

/// `[from, to)` with defaults (`to`: `now`; `from`: `span_ms` before `to`), both within bounds and
/// `from < to`.
pub fn time_range(from: Option<i64>, to: Option<i64>, span_ms: i64, now: i64) -> Result<Span, ReadError> {
    Check::default().time("from", from).time("to", to).done()?;
    let to = to.unwrap_or_else(|| now.clamp(0, MAX_UNIX_MS));
    let from = from.unwrap_or((to - span_ms).max(0));
    if from >= to {
        return Err(ReadError::invalid("from", format!("must be before to ({from} >= {to})")));
    }
    Ok(Span { from, to })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// (from, to, accepted)
    #[test]
    fn time_ranges_are_bounded_and_ordered() {
        let cases = [
            (Some(0), Some(1), true),
            (Some(i64::MIN), Some(i64::MAX), false),
            (Some(-1), Some(10), false),
            (Some(10), Some(10), false),
            (None, Some(MAX_UNIX_MS), true),
            (None, Some(MAX_UNIX_MS + 1), false),
            (None, Some(1), true),
        ];
        for (from, to, ok) in cases {
            assert_eq!(time_range(from, to, 3_600_000, 1_800_000_000_000).is_ok(), ok, "{from:?} {to:?}");
        }
    }

    #[test]
    fn every_problem_is_named() {
        let err = Check::default()
            .number("entropy", Some(f64::NAN), 0.0, 64.0, false, "bits")
            .number("distance_m", Some(0.0), 0.0, MAX_LEG_M, true, "m")
            .text("app", Some(&"x".repeat(65)), 64)
            .done()
            .expect_err("three problems");
        let ReadError::Invalid(fields) = err else { panic!("not a refusal: {err:?}") };
        let names: Vec<&str> = fields.iter().map(|f| f.field.as_str()).collect();
        assert_eq!(names, ["entropy", "distance_m", "app"]);
    }
}
