//! Lists come in pages: newest first (by time, then row id), or by name for robots, with an
//! opaque cursor that continues where a page ended. A page's size has a default and a maximum,
//! defined here once for every list.

use super::ReadError;
use crate::db::queries::Before;

/// Rows a page holds when the client does not say.
pub const DEFAULT_PAGE: u32 = 1000;
/// Most rows a page holds.
pub const MAX_PAGE: u32 = 10_000;

/// What a client asks of a list: where to continue and how many.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PageArgs {
    /// The `next` of the previous page.
    pub cursor: Option<String>,
    pub limit: Option<u32>,
}

impl PageArgs {
    /// The first page of the default size.
    pub fn first() -> PageArgs {
        PageArgs::default()
    }

    /// The first page of `limit` rows.
    pub fn newest(limit: u32) -> PageArgs {
        PageArgs { cursor: None, limit: Some(limit) }
    }

    /// The rows asked for, checked against the maximum.
    pub(super) fn limit(&self) -> Result<u32, ReadError> {
        self.limit_within(DEFAULT_PAGE, MAX_PAGE)
    }

    /// The rows asked for (`default` when not said), checked against `max`.
    pub(super) fn limit_within(&self, default: u32, max: u32) -> Result<u32, ReadError> {
        match self.limit.unwrap_or(default) {
            n if (1..=max).contains(&n) => Ok(n),
            n => Err(ReadError::invalid("limit", format!("must be 1 to {max} rows, got {n}"))),
        }
    }

    /// A newest-first list's cursor: where the rows continue.
    pub(super) fn before(&self) -> Result<Option<Before>, ReadError> {
        let Some(c) = self.cursor.as_deref() else { return Ok(None) };
        let shown: String = c.chars().take(32).collect();
        let bad = || ReadError::invalid("cursor", format!("is not a cursor this list gave: {shown:?}"));
        let (t, id) = c.split_once('.').ok_or_else(bad)?;
        // Digits only, as a list writes them (no sign, no padding beyond what the pattern allows).
        let digits = |s: &str, max: usize| !s.is_empty() && s.len() <= max && s.bytes().all(|b| b.is_ascii_digit());
        if !(digits(t, 13) && digits(id, 19)) {
            return Err(bad());
        }
        let (t_ms, id) = (t.parse().map_err(|_| bad())?, id.parse().map_err(|_| bad())?);
        Ok(Some(Before { t_ms, id }))
    }
}

/// Rows to ask the store for a page of `limit`: one more tells whether another page follows.
pub(super) fn fetch(limit: u32) -> i64 {
    i64::from(limit) + 1
}

/// Cuts what the store returned for a page of `limit` (see [`fetch`]) to the page, and the cursor
/// after it, made by `cursor` of its last row: `None` when nothing follows.
pub(super) fn cut<T>(mut rows: Vec<T>, limit: u32, cursor: impl Fn(&T) -> String) -> (Vec<T>, Option<String>) {
    let more = rows.len() > limit as usize;
    rows.truncate(limit as usize);
    let next = rows.last().filter(|_| more).map(cursor);
    (rows, next)
}

/// A newest-first list's cursor after a row of time `t_ms` and id `id`.
pub(super) fn before_cursor(t_ms: i64, id: i64) -> String {
    format!("{t_ms}.{id}")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// (cursor, accepted)
    #[test]
    fn cursors_are_only_what_a_page_gave() {
        let cases = [
            ("1700000000000.42", true),
            ("0.0", true),
            ("", false),
            ("17", false),
            ("a.b", false),
            ("1.2.3", false),
            ("-1.2", false),
            ("+1.2", false),
            ("99999999999999.1", false),
            ("1.99999999999999999999", false),
        ];
        for (c, ok) in cases {
            let args = PageArgs { cursor: Some(c.into()), limit: None };
            assert_eq!(args.before().is_ok(), ok, "{c:?}");
        }
        let rows = |n: i64| (0..n).map(|i| (100 - i, i)).collect::<Vec<_>>();
        let (page, next) = cut(rows(3), 2, |r| before_cursor(r.0, r.1));
        assert_eq!((page.len(), next.as_deref()), (2, Some("99.1")), "a row beyond the page: a next page");
        assert_eq!(cut(rows(2), 2, |r| before_cursor(r.0, r.1)).1, None, "a full page with nothing after is the last");
        assert_eq!(cut(rows(1), 2, |r| before_cursor(r.0, r.1)).1, None, "a short page is the last");
        let round = PageArgs { cursor: Some(before_cursor(9, 11)), limit: None };
        assert_eq!(round.before().expect("its own cursor"), Some(Before { t_ms: 9, id: 11 }));
    }

    #[test]
    fn page_sizes_are_bounded() {
        assert_eq!(PageArgs::first().limit().expect("default"), DEFAULT_PAGE);
        assert!(PageArgs::newest(0).limit().is_err());
        assert!(PageArgs::newest(MAX_PAGE + 1).limit().is_err());
        assert_eq!(PageArgs::newest(MAX_PAGE).limit().expect("max"), MAX_PAGE);
    }
}
