//! Cumulative rollups: per series (a robot's app, controller, phase and environment), the minute
//! rollups summed from the series' start up to the end of each minute it was active in. Any range
//! of whole minutes is then two rows a series (what was summed before its end, less what was
//! summed before its start), where the minute, hour and day tiers read a row per bucket: about 130
//! rows a robot for a day and 217 for a month at 1,000 robots (BENCHMARKS.md).
//!
//! The minute rollups stay the definition ([`Rollup::add`]); the writer adds to these in the same
//! transaction what it adds to those, and a set-aside adds what it changed in them (new sums less
//! old), so nothing here reads the minute rollups of other robots. Each series' row also keeps its
//! newest sums (its last cumulative row's, added to by the same additions): a range that ends
//! after a series' last minute, as every report up to now does, searches only its start.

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
    /// Adds ?3.. to the series ?1's newest sums (kept in its `rollup_series` row).
    newest: String,
    /// The row of minute ?2 when it has none yet: the sums before it plus ?3...
    at: String,
    /// The series active in `[?1, ?2)`: id, key, first and last minute, newest sums.
    series: String,
    /// A series' (?1) sums before minute ?2: its latest row before it.
    before: String,
    /// Sets the series ?1's newest sums to its last row's (after a rebuild).
    newest_again: String,
}

/// Bits of a cumulative row's key below its series: the minute, offset by [`MINUTE_OFFSET`]
/// (migrations `0015` and `0016`, whose day weights are keyed the same way by day, pack and
/// unpack so). A series id past 2^31 has no key: its
/// insert fails as a datatype (a data error, set aside), as a fleet's few thousand never reach.
const MINUTE_BITS: u32 = 32;
const MINUTE_OFFSET: i64 = 1 << (MINUTE_BITS - 1);

/// SQL for the key of `series`' row of `minute` (each an SQL expression).
pub(super) fn key_sql(series: &str, minute: &str) -> String {
    format!("(({series}) * {} + ({minute}) + {MINUTE_OFFSET})", 1_i64 << MINUTE_BITS)
}

/// The minute (or day) of a key.
pub(super) fn bucket_of(key: i64) -> i64 {
    (key & ((1 << MINUTE_BITS) - 1)) - MINUTE_OFFSET
}

/// SQL for the first key after every row of `series`.
fn series_end_sql(series: &str) -> String {
    format!("((({series}) + 1) * {})", 1_i64 << MINUTE_BITS)
}

/// SQL for the key range of `series`' rows from `minute` on.
fn from_minute_sql(series: &str, minute: &str) -> String {
    format!("key >= {} AND key < {}", key_sql(series, minute), series_end_sql(series))
}

/// Whether `minute` (or a day) has a key (any minute within 4,000 years of 1970 does).
fn has_key(minute: i64) -> bool {
    (-MINUTE_OFFSET..MINUTE_OFFSET).contains(&minute)
}

/// `bucket` (a minute, or a day: `what`) if it has a key; refused as data otherwise (set aside,
/// never retried: no sample dated within 4,000 years of 1970 is refused).
pub(super) fn keyed(bucket: i64, what: &str) -> Result<i64, DbError> {
    match has_key(bucket) {
        true => Ok(bucket),
        false => {
            let out_of_range = format!("{what} {bucket} is outside the range a rollup's key holds");
            Err(DbError::Write(rusqlite::Error::ToSqlConversionFailure(out_of_range.into())))
        }
    }
}

/// SQL for the key range of all of `series`' rows.
fn series_rows_sql(series: &str) -> String {
    from_minute_sql(series, &(-MINUTE_OFFSET).to_string())
}

/// `columns` of a series' (?1) latest row before minute ?2: what it had summed before that minute.
fn latest_before(columns: &str) -> String {
    format!(
        "SELECT {columns} FROM rollup_cumulative WHERE key >= {} AND key < {} ORDER BY key DESC LIMIT 1",
        key_sql("?1", &(-MINUTE_OFFSET).to_string()),
        key_sql("?1", "?2"),
    )
}

static SQL: LazyLock<Sql> = LazyLock::new(|| {
    let cols = ROLLUP_COLUMNS.join(", ");
    let plus = ROLLUP_COLUMNS.iter().enumerate().map(|(i, c)| format!("{c} = {c} + ?{}", i + 3)).collect::<Vec<_>>();
    let base = ROLLUP_COLUMNS.iter().enumerate().map(|(i, c)| format!("IFNULL(p.{c}, 0) + ?{}", i + 3));
    Sql {
        later: format!("UPDATE rollup_cumulative SET {} WHERE {}", plus.join(", "), from_minute_sql("?1", "?2")),
        // ?2 unused: the same arguments as `later`.
        newest: format!("UPDATE rollup_series SET {} WHERE id = ?1", plus.join(", ")),
        at: format!(
            "INSERT OR IGNORE INTO rollup_cumulative (key, {cols}) SELECT {}, {} \
             FROM (SELECT 1) LEFT JOIN ({}) p ON 1",
            key_sql("?1", "?2"),
            base.collect::<Vec<_>>().join(", "),
            latest_before(&cols),
        ),
        series: format!(
            "SELECT id, robot_id, app, controller, phase, environment, first_minute, last_minute, {cols} \
             FROM rollup_series WHERE first_minute < ?2 AND last_minute >= ?1"
        ),
        before: latest_before(&cols),
        // A subquery (one search of the primary key): as a join, SQLite scanned the whole table.
        newest_again: format!(
            "UPDATE rollup_series SET ({cols}) = ({LAST_ROW}) WHERE id = ?1 AND EXISTS ({LAST_ROW})",
            LAST_ROW = format_args!(
                "SELECT {cols} FROM rollup_cumulative c WHERE c.key = {}",
                key_sql("?1", "rollup_series.last_minute")
            ),
        ),
    }
});

/// A series (robot id; app, controller, phase and environment as stored) at one minute.
pub type SeriesMinute<'a> = (i64, [&'a str; 4], i64);

/// The id of the series of `robot_id` and `names` (app, controller, phase, environment), if any.
pub(super) fn series_of(conn: &rusqlite::Connection, robot_id: i64, names: [&str; 4]) -> Result<Option<i64>, DbError> {
    Ok(series_span(conn, robot_id, names)?.map(|(id, _, _)| id))
}

/// The series of `robot_id` and `names`, if any: its id, first and last minute.
fn series_span(
    conn: &rusqlite::Connection,
    robot_id: i64,
    [app, controller, phase, environment]: [&str; 4],
) -> Result<Option<(i64, i64, i64)>, DbError> {
    use rusqlite::OptionalExtension;
    Ok(conn
        .prepare_cached(
            "SELECT id, first_minute, last_minute FROM rollup_series \
             WHERE robot_id = ? AND app = ? AND controller = ? AND phase = ? AND environment = ?",
        )?
        .query_row(params![robot_id, app, controller, phase, environment], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
        .optional()?)
}

/// The series of `key`, created if new, its span stretched to the key's minute.
fn series_id(conn: &rusqlite::Connection, (robot_id, names, minute): SeriesMinute<'_>) -> Result<i64, DbError> {
    let [app, controller, phase, environment] = names;
    let found = series_span(conn, robot_id, names)?;
    match found {
        // Most batches add to a minute inside the span: the series' row is only read.
        Some((id, first, last)) if (first..=last).contains(&minute) => Ok(id),
        Some((id, _, _)) => {
            conn.prepare_cached(
                "UPDATE rollup_series SET first_minute = MIN(first_minute, ?2), last_minute = MAX(last_minute, ?2) \
                 WHERE id = ?1",
            )?
            .execute(params![id, minute])?;
            Ok(id)
        }
        None => {
            conn.prepare_cached(
                "INSERT INTO rollup_series (robot_id, app, controller, phase, environment, first_minute, last_minute) \
                 VALUES (?, ?, ?, ?, ?, ?6, ?6)",
            )?
            .execute(params![robot_id, app, controller, phase, environment, minute])?;
            Ok(conn.last_insert_rowid())
        }
    }
}

/// Adds per-minute sums (key -> sums, the key's bucket a minute) to the cumulative rollups, in
/// the caller's transaction: what the minute rollups were just given.
pub fn add(conn: &rusqlite::Connection, minutes: &HashMap<RollupKey, Rollup>) -> Result<(), DbError> {
    add_all(
        conn,
        minutes.iter().map(|(k, r)| {
            let names = [k.app.as_str(), k.controller.as_str(), k.phase.as_str(), k.environment.as_str()];
            ((k.robot_id, names, k.bucket), r)
        }),
    )
}

/// Adds each sum (which may be negative: what a set-aside took away) at its series and minute.
pub fn add_all<'a>(
    conn: &rusqlite::Connection,
    sums: impl Iterator<Item = (SeriesMinute<'a>, &'a Rollup)>,
) -> Result<(), DbError> {
    let mut sums: Vec<(SeriesMinute<'a>, &Rollup)> = sums.collect();
    // Each series in minute order: a batch's later minutes build on its earlier ones.
    sums.sort_by_key(|(key, _)| *key);
    let mut later = conn.prepare_cached(&SQL.later)?;
    let mut at = conn.prepare_cached(&SQL.at)?;
    let mut newest = conn.prepare_cached(&SQL.newest)?;
    for (key, r) in sums {
        keyed(key.2, "minute")?;
        let id = series_id(conn, key)?;
        let values = r.sums();
        let args = || [Value::Integer(id), Value::Integer(key.2)].into_iter().chain(values.iter().cloned());
        // The minute's own row (when it has one) and every later one move by the sums; a minute
        // without a row gets one: the sums before it plus these.
        later.execute(rusqlite::params_from_iter(args()))?;
        at.execute(rusqlite::params_from_iter(args()))?;
        // The series' last row moved by the sums, whichever minute they are at: so do its newest
        // sums, by the same addition (they stay equal to the last bit).
        newest.execute(rusqlite::params_from_iter(args()))?;
    }
    Ok(())
}

/// Sums `robot_id`'s cumulative rollups again from its minute rollups, from `from_minute` on: the
/// repair of a series whose sums a difference cannot mend (an absurd or non-finite minute set
/// aside). Its minutes are copied once (the minute rollups are keyed by time first, so this reads
/// every robot's minutes since `from_minute`), then each series is summed again from the copy. A
/// series left without a minute is removed.
pub fn rebuild(conn: &rusqlite::Connection, robot_id: i64, from_minute: i64) -> Result<(), DbError> {
    let cols = ROLLUP_COLUMNS.join(", ");
    conn.execute_batch(&format!(
        "DROP TABLE IF EXISTS temp.robot_minutes; \
         CREATE TEMP TABLE robot_minutes AS SELECT minute, app, controller, phase, environment, {cols} \
         FROM rollup_minute WHERE 0"
    ))?;
    conn.execute(
        &format!(
            "INSERT INTO temp.robot_minutes SELECT minute, app, controller, phase, environment, {cols} \
             FROM rollup_minute WHERE robot_id = ?1 AND minute >= ?2"
        ),
        params![robot_id, from_minute],
    )?;
    // A minute summed under a key the robot had no series for yet gets one.
    conn.execute(
        "INSERT INTO rollup_series (robot_id, app, controller, phase, environment, first_minute, last_minute) \
         SELECT ?1, app, controller, phase, environment, MIN(minute), MAX(minute) FROM temp.robot_minutes \
         GROUP BY app, controller, phase, environment ON CONFLICT DO NOTHING",
        [robot_id],
    )?;
    let ids: Vec<i64> = conn
        .prepare("SELECT id FROM rollup_series WHERE robot_id = ?")?
        .query_map([robot_id], |r| r.get(0))?
        .collect::<Result<_, _>>()?;
    let running = ROLLUP_COLUMNS.map(|c| format!("IFNULL(p.{c}, 0) + SUM(m.{c}) OVER w")).join(", ");
    let rebuild = format!(
        "INSERT INTO rollup_cumulative (key, {cols}) SELECT {}, {running} \
         FROM rollup_series s JOIN temp.robot_minutes m ON m.app = s.app AND m.controller = s.controller \
         AND m.phase = s.phase AND m.environment = s.environment \
         LEFT JOIN ({}) p ON 1 WHERE s.id = ?1 WINDOW w AS (ORDER BY m.minute ROWS UNBOUNDED PRECEDING)",
        key_sql("s.id", "m.minute"),
        latest_before("*"),
    );
    // The series' rows, by their key's range (the virtual `series_id` has no index).
    let all = series_rows_sql("?1");
    let delete_from = format!("DELETE FROM rollup_cumulative WHERE {}", from_minute_sql("?1", "?2"));
    for id in ids {
        conn.execute(&delete_from, params![id, from_minute])?;
        conn.execute(&rebuild, params![id, from_minute])?;
        conn.execute(
            &format!(
                "UPDATE rollup_series SET \
                 first_minute = IFNULL((SELECT minute FROM rollup_cumulative WHERE {all} ORDER BY key LIMIT 1), first_minute), \
                 last_minute = IFNULL((SELECT minute FROM rollup_cumulative WHERE {all} ORDER BY key DESC LIMIT 1), last_minute) \
                 WHERE id = ?1"
            ),
            [id],
        )?;
        conn.execute(&SQL.newest_again, [id])?;
    }
    // A series left without a minute goes, and its day weights with it (a later series may be
    // given its id).
    let emptied: Vec<i64> = conn
        .prepare(&format!(
            "SELECT id FROM rollup_series WHERE robot_id = ?1 AND NOT EXISTS (SELECT 1 FROM rollup_cumulative WHERE {})",
            series_rows_sql("rollup_series.id")
        ))?
        .query_map([robot_id], |r| r.get(0))?
        .collect::<Result<_, _>>()?;
    for id in emptied {
        conn.execute(&format!("DELETE FROM rollup_day_weights WHERE {all}"), [id])?;
        conn.execute("DELETE FROM rollup_series WHERE id = ?1", [id])?;
    }
    conn.execute_batch("DROP TABLE temp.robot_minutes")?;
    Ok(())
}

/// What a sum may have lost to rounding, in units of the last place of its magnitude: at least
/// this many, and more the more additions it took (each minute of each batch is one; rounding
/// errors add up as a random walk, about their number's square root, counted here four times).
const ROUNDING_ULPS: f64 = 1024.0;

/// The error a range's sum may carry: a millionth of it, or [`ABSOLUTE`] of its unit when that is
/// more. A larger one (an absurd reading earlier in the series) reads the range from the tiers.
const RELATIVE: f64 = 1e-6;

/// Per unit: a hundredth of a joule or a metre (of a sample's throughput or entropy bits), a
/// hundred camera events. A sum of 4.4e10 J, m or samples (decades of a robot) or 4.4e14 events
/// can still be told apart at that.
const ABSOLUTE: f64 = 0.01;
const ABSOLUTE_EVENTS: f64 = 100.0;

/// A series a report reads: its robot, its activity's index in the report's [`Activities`], its
/// span and its newest sums.
#[derive(Debug, Clone)]
pub struct Series {
    pub robot_id: i64,
    pub activity: usize,
    pub(super) id: i64,
    first: i64,
    last: i64,
    newest: Rollup,
}

/// The activities (app, environment, controller, phase, as stored) a report meets, each indexed
/// once: a fleet has a few, found by comparing a row's text rather than allocating it.
#[derive(Debug, Clone, Default)]
pub struct Activities(pub Vec<[String; 4]>);

impl Activities {
    /// The index of `(app, environment, controller, phase)`, added when new.
    pub fn index(&mut self, key: [&str; 4]) -> usize {
        match self.0.iter().position(|a| a.iter().map(String::as_str).eq(key)) {
            Some(i) => i,
            None => {
                self.0.push(key.map(str::to_owned));
                self.0.len() - 1
            }
        }
    }
}

/// The series with a cumulative row in `[m0, m1)`'s span (active in it or before and after it).
pub fn series_in(
    conn: &rusqlite::Connection,
    m0: i64,
    m1: i64,
    activities: &mut Activities,
) -> Result<Vec<Series>, DbError> {
    let mut st = conn.prepare_cached(&SQL.series)?;
    let mut rows = st.query(params![m0, m1])?;
    let mut out = Vec::new();
    while let Some(r) = rows.next()? {
        let text = |i: usize| r.get_ref(i).map(|v| v.as_str().unwrap_or(""));
        let activity = activities.index([text(2)?, text(5)?, text(3)?, text(4)?]);
        out.push(Series {
            robot_id: r.get(1)?,
            activity,
            id: r.get(0)?,
            first: r.get(6)?,
            last: r.get(7)?,
            newest: Rollup::read(r, 8)?,
        });
    }
    Ok(out)
}

/// Searches at least this many a range before a second connection shares them: below it, taking
/// the connection and a thread costs more than the searches it would halve.
pub const SHARED_SEARCHES: usize = 256;

/// Each series' sums before each minute asked (a series' index in `series`, the minute), one
/// primary-key search each, in the order asked.
fn search(conn: &rusqlite::Connection, series: &[Series], asked: &[(usize, i64)]) -> Result<Vec<Rollup>, DbError> {
    use rusqlite::OptionalExtension;
    let mut before = conn.prepare_cached(&SQL.before)?;
    asked
        .iter()
        .map(|&(i, m)| {
            Ok(before.query_row(params![series[i].id, m], |r| Rollup::read(r, 0)).optional()?.unwrap_or_default())
        })
        .collect()
}

/// Each series' sums over the whole minutes `[m0, m1)` (its index in `series`, the sums), for the
/// series with a sample in them; `None` when a difference could be less precise than
/// [`RELATIVE`] and [`ABSOLUTE`] allow. `helper`, when given, is a second connection on the
/// snapshot `conn` reads ([`super::snapshot::share`]): it takes half the searches, on a thread of
/// its own, and is handed back.
pub fn range(
    conn: &rusqlite::Connection,
    helper: &mut Option<rusqlite::Connection>,
    series: &[Series],
    m0: i64,
    m1: i64,
) -> Result<Option<Vec<(usize, Rollup)>>, DbError> {
    // One search of the primary key per side, none before a series' first minute nor after its
    // last (its newest sums come with it): a statement run per series costs less than SQLite's
    // correlated subqueries for the same searches.
    let within: Vec<usize> = (0..series.len()).filter(|&i| series[i].first < m1 && series[i].last >= m0).collect();
    let mut asked: Vec<(usize, i64)> = Vec::new();
    for &i in &within {
        let s = &series[i];
        if m1 <= s.last {
            asked.push((i, m1));
        }
        if s.first < m0 {
            asked.push((i, m0));
        }
    }
    let found = super::snapshot::halved(conn, helper, (asked.len(), SHARED_SEARCHES), |conn, half| {
        search(conn, series, &asked[half])
    })?;
    let mut found = found.into_iter();
    let mut out = Vec::with_capacity(within.len());
    for i in within {
        let s = &series[i];
        let end = if m1 <= s.last { found.next().unwrap_or_default() } else { s.newest.clone() };
        let start = if s.first < m0 { found.next().unwrap_or_default() } else { Rollup::default() };
        let sums = end.less(&start);
        // Active before and after the range but not in it.
        if sums.samples == 0 {
            continue;
        }
        if !sums.trusted_from(&end) {
            return Ok(None);
        }
        out.push((i, sums));
    }
    Ok(Some(out))
}

/// Sums a difference can add or take back without losing another's digits: finite and below
/// this (no plausible reading comes near: 1e12 J is a 2 kW robot running for 16 years).
const MENDABLE: f64 = 1e12;

impl Rollup {
    /// Whether adding these to cumulative sums, or taking them away, leaves the sums exact to
    /// rounding (see [`MENDABLE`]; camera events are counted up to 1e18).
    pub fn mendable(&self) -> bool {
        let small = |v: &f64, most: f64| v.is_finite() && v.abs() < most;
        [self.distance_m, self.energy_j, self.energy_distance_m, self.throughput_sum, self.entropy_sum]
            .iter()
            .chain([&self.events_distance_m])
            .all(|v| small(v, MENDABLE))
            && [self.events_captured, self.events_processed].iter().all(|v| small(v, 1e18))
    }

    /// Whether these sums, a difference whose later side is `end`, are as precise as
    /// [`RELATIVE`] or the column's absolute floor say, with `end` rounded as [`ROUNDING_ULPS`]
    /// says.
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
        // Samples bound the additions: every one added at least one sample.
        let ulps = ROUNDING_ULPS.max(4.0 * (end.samples.max(0) as f64).sqrt());
        pairs.iter().all(|&(d, e, floor)| {
            d.is_finite() && e.is_finite() && e.abs() * f64::EPSILON * ulps <= (d.abs() * RELATIVE).max(floor)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::{MINUTE_OFFSET, key_sql};

    /// The key packs as migration `0015` unpacks (its virtual columns), in (series, minute) order,
    /// at the ends of the minutes it holds.
    #[test]
    fn keys_unpack_as_the_migration_says_in_series_then_minute_order() {
        let (_dir, path) = super::super::migrated_file("k.db");
        let conn = rusqlite::Connection::open(&path).expect("open");
        let zeros = super::ROLLUP_COLUMNS.map(|_| "0").join(", ");
        let insert = format!(
            "INSERT INTO rollup_cumulative (key, {}) VALUES ({}, {zeros})",
            super::ROLLUP_COLUMNS.join(", "),
            key_sql("?1", "?2")
        );
        let asked = [
            (1, -MINUTE_OFFSET),
            (1, -1),
            (1, 0),
            (1, 29_960_000),
            (1, MINUTE_OFFSET - 1),
            (2, -MINUTE_OFFSET),
            (2, 7),
            (i64::from(i32::MAX), MINUTE_OFFSET - 1),
        ];
        for (series, minute) in asked {
            assert!(super::has_key(minute), "minute {minute}");
            conn.execute(&insert, [series, minute]).expect("insert");
        }
        let read: Vec<(i64, i64)> = conn
            .prepare("SELECT series_id, minute FROM rollup_cumulative ORDER BY key")
            .expect("prepare")
            .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
            .expect("query")
            .collect::<Result<_, _>>()
            .expect("rows");
        assert_eq!(read, asked);
        let keys: Vec<i64> = conn
            .prepare("SELECT key FROM rollup_cumulative ORDER BY key")
            .expect("prepare")
            .query_map([], |r| r.get(0))
            .expect("query")
            .collect::<Result<_, _>>()
            .expect("keys");
        assert_eq!(keys.into_iter().map(super::bucket_of).collect::<Vec<_>>(), asked.map(|(_, m)| m));
        assert!(!super::has_key(MINUTE_OFFSET) && !super::has_key(-MINUTE_OFFSET - 1));
        // A series past 2^31 has no key: refused, as a datatype, never stored under another's.
        let past = conn.execute(&insert, [i64::from(i32::MAX) + 1, 0]).expect_err("no key");
        assert_eq!(past.sqlite_error_code(), Some(rusqlite::ErrorCode::TypeMismatch), "{past}");
    }
}
