//! Cumulative rollups: per series (a robot's app, controller, phase and environment), the minute
//! rollups summed from the series' start up to the end of each minute it was active in. Any range
//! of whole minutes is then two rows a series (what was summed before its end, less what was
//! summed before its start), where the minute, hour and day tiers read a row per bucket: about 130
//! rows a robot for a day and 217 for a month at 1,000 robots (BENCHMARKS.md).
//!
//! The minute rollups stay the definition ([`Rollup::add`]); the writer adds to these in the same
//! transaction what it adds to those, and a set-aside sums them again from the minutes.

use super::DbError;
use super::rollup::{ROLLUP_COLUMNS, Rollup, RollupKey};
use rusqlite::params;
use rusqlite::types::Value;
use std::collections::HashMap;
use std::sync::LazyLock;

/// The statements, built once from [`ROLLUP_COLUMNS`].
struct Sql {
    /// Adds ?3.. to the series ?1's rows from minute ?2 on (a late minute moves every later sum).
    later: String,
    /// The row of minute ?2 when it has none yet: the sums before it plus ?3...
    at: String,
    /// A series' rows from minute ?2 on summed again from its minute rollups.
    rebuild: String,
    /// The series active in `[?1, ?2)`: id, key, first and last minute.
    series: String,
    /// A series' (?1) sums before minute ?2: its latest row before it.
    before: String,
}

static SQL: LazyLock<Sql> = LazyLock::new(|| {
    let cols = ROLLUP_COLUMNS.join(", ");
    let plus = ROLLUP_COLUMNS.iter().enumerate().map(|(i, c)| format!("{c} = {c} + ?{}", i + 3)).collect::<Vec<_>>();
    let base = ROLLUP_COLUMNS.iter().enumerate().map(|(i, c)| format!("IFNULL(p.{c}, 0) + ?{}", i + 3));
    let running = ROLLUP_COLUMNS.iter().map(|c| format!("IFNULL(p.{c}, 0) + SUM(m.{c}) OVER w"));
    let before = |m: &str| {
        format!(
            "(SELECT * FROM rollup_cumulative WHERE series_id = {{id}} AND minute < {m} ORDER BY minute DESC LIMIT 1)"
        )
    };
    Sql {
        later: format!("UPDATE rollup_cumulative SET {} WHERE series_id = ?1 AND minute >= ?2", plus.join(", ")),
        at: format!(
            "INSERT OR IGNORE INTO rollup_cumulative (series_id, minute, {cols}) SELECT ?1, ?2, {} \
             FROM (SELECT 1) LEFT JOIN {} p ON 1",
            base.collect::<Vec<_>>().join(", "),
            before("?2").replace("{id}", "?1"),
        ),
        rebuild: format!(
            "INSERT INTO rollup_cumulative (series_id, minute, {cols}) SELECT s.id, m.minute, {} \
             FROM rollup_series s JOIN rollup_minute m ON m.robot_id = s.robot_id AND m.app = s.app \
             AND m.controller = s.controller AND m.phase = s.phase AND m.environment = s.environment \
             LEFT JOIN {} p ON 1 \
             WHERE s.id = ?1 AND m.minute >= ?2 \
             WINDOW w AS (ORDER BY m.minute ROWS UNBOUNDED PRECEDING)",
            running.collect::<Vec<_>>().join(", "),
            before("?2").replace("{id}", "?1"),
        ),
        series: "SELECT id, robot_id, app, controller, phase, environment, first_minute, last_minute \
                 FROM rollup_series WHERE first_minute < ?2 AND last_minute >= ?1"
            .to_owned(),
        before: format!(
            "SELECT {cols} FROM rollup_cumulative WHERE series_id = ?1 AND minute < ?2 ORDER BY minute DESC LIMIT 1"
        ),
    }
});

/// The series of `key`, created if new, its span stretched to the key's minute.
fn series_id(conn: &rusqlite::Connection, key: &RollupKey) -> Result<i64, DbError> {
    let names = params![key.robot_id, key.app, key.controller.as_str(), key.phase.as_str(), key.environment.as_str()];
    let found: Option<(i64, i64, i64)> = {
        use rusqlite::OptionalExtension;
        conn.prepare_cached(
            "SELECT id, first_minute, last_minute FROM rollup_series \
             WHERE robot_id = ? AND app = ? AND controller = ? AND phase = ? AND environment = ?",
        )?
        .query_row(names, |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
        .optional()?
    };
    match found {
        // Most batches add to a minute inside the span: the series' row is only read.
        Some((id, first, last)) if (first..=last).contains(&key.bucket) => Ok(id),
        Some((id, _, _)) => {
            conn.prepare_cached(
                "UPDATE rollup_series SET first_minute = MIN(first_minute, ?2), last_minute = MAX(last_minute, ?2) \
                 WHERE id = ?1",
            )?
            .execute(params![id, key.bucket])?;
            Ok(id)
        }
        None => {
            conn.prepare_cached(
                "INSERT INTO rollup_series (robot_id, app, controller, phase, environment, first_minute, last_minute) \
                 VALUES (?, ?, ?, ?, ?, ?6, ?6)",
            )?
            .execute(params![
                key.robot_id,
                key.app,
                key.controller.as_str(),
                key.phase.as_str(),
                key.environment.as_str(),
                key.bucket
            ])?;
            Ok(conn.last_insert_rowid())
        }
    }
}

/// Adds per-minute sums (key -> sums, the key's bucket a minute) to the cumulative rollups, in
/// the caller's transaction: what the minute rollups were just given.
pub fn add(conn: &rusqlite::Connection, minutes: &HashMap<RollupKey, Rollup>) -> Result<(), DbError> {
    let mut keys: Vec<&RollupKey> = minutes.keys().collect();
    // Each series in minute order: a batch's later minutes build on its earlier ones.
    keys.sort_by_key(|k| {
        (k.robot_id, k.app.as_str(), k.controller.as_str(), k.phase.as_str(), k.environment, k.bucket)
    });
    let mut later = conn.prepare_cached(&SQL.later)?;
    let mut at = conn.prepare_cached(&SQL.at)?;
    for key in keys {
        let id = series_id(conn, key)?;
        let sums = minutes[key].row(key);
        let args = || [Value::Integer(id), Value::Integer(key.bucket)].into_iter().chain(sums[6..].iter().cloned());
        // The minute's own row (when it has one) and every later one move by the sums; a minute
        // without a row gets one: the sums before it plus these.
        later.execute(rusqlite::params_from_iter(args()))?;
        at.execute(rusqlite::params_from_iter(args()))?;
    }
    Ok(())
}

/// Sums `robot_id`'s cumulative rollups again from its minute rollups, from `from_minute` on (a
/// set-aside changed its minutes there). A series left without a minute is removed.
pub fn rebuild(conn: &rusqlite::Connection, robot_id: i64, from_minute: i64) -> Result<(), DbError> {
    // A minute summed under a key the robot had no series for yet gets one.
    conn.execute(
        "INSERT INTO rollup_series (robot_id, app, controller, phase, environment, first_minute, last_minute) \
         SELECT robot_id, app, controller, phase, environment, MIN(minute), MAX(minute) FROM rollup_minute \
         WHERE robot_id = ?1 AND minute >= ?2 GROUP BY app, controller, phase, environment \
         ON CONFLICT DO NOTHING",
        params![robot_id, from_minute],
    )?;
    let ids: Vec<i64> = conn
        .prepare("SELECT id FROM rollup_series WHERE robot_id = ?")?
        .query_map([robot_id], |r| r.get(0))?
        .collect::<Result<_, _>>()?;
    for id in ids {
        conn.execute("DELETE FROM rollup_cumulative WHERE series_id = ? AND minute >= ?", params![id, from_minute])?;
        conn.execute(&SQL.rebuild, params![id, from_minute])?;
        conn.execute(
            "UPDATE rollup_series SET \
             first_minute = IFNULL((SELECT MIN(minute) FROM rollup_cumulative WHERE series_id = ?1), first_minute), \
             last_minute = IFNULL((SELECT MAX(minute) FROM rollup_cumulative WHERE series_id = ?1), last_minute) \
             WHERE id = ?1",
            [id],
        )?;
    }
    conn.execute(
        "DELETE FROM rollup_series WHERE robot_id = ? \
         AND NOT EXISTS (SELECT 1 FROM rollup_cumulative WHERE series_id = rollup_series.id)",
        [robot_id],
    )?;
    Ok(())
}

/// One series' sums over a range: its robot id, app, controller, phase and environment (as
/// stored), and the sums.
pub type SeriesSums = (i64, [String; 4], Rollup);

/// What a sum may have lost to rounding, as a fraction of its magnitude: 1,024 units of the last
/// place of an f64 (the sum's own additions and the difference's).
const ROUNDING: f64 = 1.0 / (1u64 << 42) as f64;

/// The error a range's sum may carry: a millionth of it, or [`ABSOLUTE`] of its unit when that is
/// more. A larger one (an absurd reading earlier in the series) reads the range from the tiers.
const RELATIVE: f64 = 1e-6;

/// Per unit: a hundredth of a joule or a metre (of a sample's throughput or entropy bits), a
/// hundred camera events. A sum of 4.4e10 J, m or samples (decades of a robot) or 4.4e14 events
/// can still be told apart at that.
const ABSOLUTE: f64 = 0.01;
const ABSOLUTE_EVENTS: f64 = 100.0;

/// Each series' sums over the whole minutes `[m0, m1)`, for the series with a sample in them;
/// `None` when a difference could be less precise than [`RELATIVE`] and [`ABSOLUTE`] allow.
pub fn range(conn: &rusqlite::Connection, m0: i64, m1: i64) -> Result<Option<Vec<SeriesSums>>, DbError> {
    use rusqlite::OptionalExtension;
    let mut series = conn.prepare_cached(&SQL.series)?;
    let mut before = conn.prepare_cached(&SQL.before)?;
    // One search of the primary key per side, none before a series' first minute: a statement
    // run per series costs less than SQLite's correlated subqueries for the same searches.
    let mut sums_before = |id: i64, m: i64| -> Result<Rollup, DbError> {
        Ok(before.query_row(params![id, m], |r| Rollup::read(r, 0)).optional()?.unwrap_or_default())
    };
    let mut rows = series.query(params![m0, m1])?;
    let mut out = Vec::new();
    while let Some(r) = rows.next()? {
        let (id, first, last): (i64, i64, i64) = (r.get(0)?, r.get(6)?, r.get(7)?);
        let end = sums_before(id, m1.min(last + 1))?;
        let start = if first >= m0 { Rollup::default() } else { sums_before(id, m0)? };
        let sums = end.less(&start);
        // Active before and after the range but not in it.
        if sums.samples == 0 {
            continue;
        }
        if !sums.trusted_from(&end) {
            return Ok(None);
        }
        let text = |i: usize| r.get::<_, String>(i);
        out.push((r.get(1)?, [text(2)?, text(3)?, text(4)?, text(5)?], sums));
    }
    Ok(Some(out))
}

impl Rollup {
    /// Whether these sums, a difference whose later side is `end`, are as precise as
    /// [`RELATIVE`] or the column's absolute floor say, with `end` rounded by at most
    /// [`ROUNDING`].
    fn trusted_from(&self, end: &Rollup) -> bool {
        let pairs = [
            (self.distance_m, end.distance_m, ABSOLUTE),
            (self.energy_j, end.energy_j, ABSOLUTE),
            (self.energy_distance_m, end.energy_distance_m, ABSOLUTE),
            (self.throughput_sum, end.throughput_sum, ABSOLUTE),
            (self.entropy_sum, end.entropy_sum, ABSOLUTE),
            (self.events_captured, end.events_captured, ABSOLUTE_EVENTS),
            (self.events_processed, end.events_processed, ABSOLUTE_EVENTS),
            (self.events_distance_m, end.events_distance_m, ABSOLUTE),
        ];
        pairs.iter().all(|&(d, e, floor)| {
            d.is_finite() && e.is_finite() && e.abs() * ROUNDING <= (d.abs() * RELATIVE).max(floor)
        })
    }
}
