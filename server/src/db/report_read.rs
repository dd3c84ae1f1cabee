//! A report's parts, on a read-only connection of its own (kept between reports, so the pages it
//! read stay in its cache: [`ReadConns`]). Over a range, each series' sums are its
//! cumulative rollups at the range's end less those at its start (`super::cumulative`: two rows a
//! series). By day, whole days are the day rollups' rows and the days at the edges such
//! differences. When a difference would lose precision, the range is read from the tiers
//! ([`Tiers`]: whole days, whole hours, edge minutes), one primary-key search per range, each row
//! added to its part with [`Rollup::merge`]. SQLite's `GROUP BY` of the same rows cost about ten
//! times as much (its sort and its aggregate functions, measured in BENCHMARKS.md).

use super::cumulative::{self, Activities};
use super::queries::{ReportPart, ReportRow};
use super::rollup::{ROLLUP_COLUMNS, ROLLUP_KEY, Rollup, Tiers};
use super::{Db, DbError};
use std::collections::HashMap;
use std::path::Path;

/// A part's place in a report: its robot's rank by name, its activity's rank, its day.
type ReportOrder = (usize, usize, Option<i64>);

/// Read-only connections kept for reports: at most [`KEPT_READERS`], each with its own page cache
/// of [`READER_CACHE_KIB`].
#[derive(Debug, Clone, Default)]
pub struct ReadConns(std::sync::Arc<std::sync::Mutex<Vec<rusqlite::Connection>>>);

const KEPT_READERS: usize = 4;
const READER_CACHE_KIB: i64 = 65_536;

impl ReadConns {
    fn take(&self, path: &Path) -> Result<rusqlite::Connection, DbError> {
        if let Some(conn) = self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).pop() {
            return Ok(conn);
        }
        let conn = rusqlite::Connection::open_with_flags(
            path,
            rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY | rusqlite::OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )?;
        conn.busy_timeout(std::time::Duration::from_secs(5))?;
        conn.pragma_update(None, "cache_size", -READER_CACHE_KIB)?;
        Ok(conn)
    }

    /// Keeps `conn` for the next report (only one that ended its read transaction).
    fn give(&self, conn: rusqlite::Connection) {
        let mut kept = self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if kept.len() < KEPT_READERS && conn.is_autocommit() {
            kept.push(conn);
        }
    }
}

/// The parts of `[from, to)` (rounded out to whole minutes) in the database at `path`, per robot,
/// app, environment, controller, phase, and day when `by_day`; sorted by those.
pub fn report_parts(
    readers: &ReadConns,
    path: &Path,
    from: i64,
    to: i64,
    by_day: bool,
) -> Result<Vec<ReportPart>, DbError> {
    let conn = readers.take(path)?;
    // A connection that failed is dropped (its transaction with it), not kept.
    let parts = parts_on(&conn, readers, path, from, to, by_day)?;
    readers.give(conn);
    Ok(parts)
}

/// A second reader on the snapshot `conn` reads, when `series` are enough to share the searches
/// of; none when SQLite cannot share it (the report then searches on `conn` alone).
fn second_reader(
    readers: &ReadConns,
    path: &Path,
    conn: &rusqlite::Connection,
    series: usize,
) -> Option<rusqlite::Connection> {
    if series * 2 < cumulative::SHARED_SEARCHES {
        return None;
    }
    let second = readers.take(path).ok()?;
    match super::snapshot::share(conn, &second) {
        Ok(()) => Some(second),
        Err(e) => {
            tracing::debug!(error = %e, "a report searches on one connection");
            readers.give(second);
            None
        }
    }
}

fn parts_on(
    conn: &rusqlite::Connection,
    readers: &ReadConns,
    path: &Path,
    from: i64,
    to: i64,
    by_day: bool,
) -> Result<Vec<ReportPart>, DbError> {
    let columns = format!("{}, {}", ROLLUP_KEY.join(", "), ROLLUP_COLUMNS.join(", "));
    let mut activities = Activities::default();
    let mut parts: HashMap<(i64, usize, Option<i64>), Rollup> = HashMap::new();
    // One read transaction: every range sees the same committed state.
    conn.execute_batch("BEGIN")?;
    let (m0, m1) = (from.div_euclid(60_000), (to + 59_999).div_euclid(60_000));
    // By day, whole days are the day rollups' rows, and the edges are differences of cumulative
    // rows like a range; without, the whole range is one difference.
    let ((d0, d1), edges) = if by_day { super::rollup::by_day(m0, m1) } else { ((0, 0), vec![(m0, m1)]) };
    let series = cumulative::series_in(conn, m0, m1, &mut activities)?;
    let mut helper = second_reader(readers, path, conn, series.len());
    let mut read_tiers = false;
    for (lo, hi) in edges {
        let Some(sums) = cumulative::range(conn, &mut helper, &series, lo, hi)? else {
            read_tiers = true;
            break;
        };
        let day = by_day.then(|| lo.div_euclid(1440));
        for (i, sums) in sums {
            parts.entry((series[i].robot_id, series[i].activity, day)).or_default().merge(&sums);
        }
    }
    if let Some(second) = helper {
        second.execute_batch("COMMIT")?;
        readers.give(second);
    }
    // A difference that would have lost precision: the whole range from the tiers.
    let tiers = match read_tiers {
        true => {
            parts.clear();
            Tiers::of(m0, m1)
        }
        false => Tiers { days: (d0 < d1).then_some((d0, d1)).into_iter().collect(), ..Tiers::default() },
    };
    for (table, key, per, ranges) in [
        ("rollup_day", "day", 1440, &tiers.days),
        ("rollup_hour", "hour", 60, &tiers.hours),
        ("rollup_minute", "minute", 1, &tiers.minutes),
    ] {
        let mut st =
            conn.prepare_cached(&format!("SELECT {key}, {columns} FROM {table} WHERE {key} >= ? AND {key} < ?"))?;
        for &(lo, hi) in ranges {
            let mut rows = st.query([lo, hi])?;
            while let Some(r) = rows.next()? {
                let text = |i: usize| r.get_ref(i).map(|v| v.as_str().unwrap_or(""));
                let at = activities.index([text(2)?, text(5)?, text(3)?, text(4)?]);
                let day = by_day.then(|| r.get::<_, i64>(0).map(|b| (b * per).div_euclid(1440))).transpose()?;
                let sums = Rollup::read(r, 6)?;
                parts.entry((r.get(1)?, at, day)).or_default().merge(&sums);
            }
        }
    }
    conn.execute_batch("COMMIT")?;
    let names: HashMap<i64, String> = {
        let mut st = conn.prepare("SELECT id, name FROM robots")?;
        st.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?.collect::<Result<_, _>>()?
    };
    // Sorted by robot name, activity and day before any name is copied: a month by day is 93,000
    // parts at 1,000 robots, and comparing their names cost more than reading their rows.
    let mut by_name: Vec<(&String, i64)> = names.iter().map(|(id, name)| (name, *id)).collect();
    by_name.sort_unstable();
    let robot_rank: HashMap<i64, usize> = by_name.iter().enumerate().map(|(rank, (_, id))| (*id, rank)).collect();
    let activities = activities.0;
    let mut activity_rank = vec![0; activities.len()];
    let mut order: Vec<usize> = (0..activities.len()).collect();
    order.sort_unstable_by(|&a, &b| activities[a].cmp(&activities[b]));
    for (rank, at) in order.into_iter().enumerate() {
        activity_rank[at] = rank;
    }
    let mut parts: Vec<(ReportOrder, usize, Rollup)> = parts
        .into_iter()
        .filter_map(|((robot_id, at, day), s)| Some(((*robot_rank.get(&robot_id)?, activity_rank[at], day), at, s)))
        .collect();
    parts.sort_unstable_by_key(|(key, _, _)| *key);
    let mut out = Vec::with_capacity(parts.len());
    let mut day_names: HashMap<i64, String> = HashMap::new();
    for ((robot, _, day), at, s) in parts {
        let (robot, [app, env, controller, phase]) = (by_name[robot].0, &activities[at]);
        // As stored: a survey's periods name the `survey` controller. A name this build does not
        // know was refused at ingest, so one here is a fault to report, not a row to drop.
        let unknown = |what: &str, name: &str| DbError::Task(format!("a rollup row names the {what} {name:?}"));
        let controller =
            proto::params::ControllerKind::named(controller).map_err(|_| unknown("controller", controller))?;
        let phase = phase.parse().map_err(|_| unknown("phase", phase))?;
        let day = day.map(|d| day_names.entry(d).or_insert_with(|| utc_day(d)).clone()).unwrap_or_default();
        out.push(ReportPart {
            robot: robot.clone(),
            app: app.clone(),
            environment: env.clone(),
            controller,
            phase,
            day,
            sums: ReportRow {
                key: String::new(),
                samples: s.samples,
                distance_m: s.distance_m,
                duration_ms: s.duration_ms,
                energy_j: s.energy_j,
                energy_distance_m: s.energy_distance_m,
                throughput_sum: s.throughput_sum,
                throughput_samples: s.throughput_samples,
                below_ms: s.below_ms,
                throughput_ms: s.throughput_ms,
                events_captured: s.events_captured,
                events_processed: s.events_processed,
                events_distance_m: s.events_distance_m,
            },
        });
    }
    Ok(out)
}

/// `YYYY-MM-DD` of the UTC day `d` days after 1970-01-01.
fn utc_day(d: i64) -> String {
    match time::Date::from_julian_day((d + 2_440_588).clamp(i32::MIN as i64, i32::MAX as i64) as i32) {
        Ok(date) => format!("{:04}-{:02}-{:02}", date.year(), u8::from(date.month()), date.day()),
        Err(_) => String::new(),
    }
}

impl Db {
    /// The rollups in `[from, to)` (rounded out to whole minutes) summed per robot, app,
    /// environment, controller, phase, and day when `by_day` (without, `day` is empty: a month is
    /// one part per robot and activity, not thirty). Whole UTC days come from the day rollups,
    /// whole hours of what is left from the hour rollups, the minutes at the edges from the
    /// minute ones ([`Tiers`]); each row's environment is its periods' own, so the tiers agree.
    pub async fn report_parts(&self, from: i64, to: i64, by_day: bool) -> Result<Vec<ReportPart>, DbError> {
        let (path, readers) = (self.path.clone(), self.readers.clone());
        tokio::task::spawn_blocking(move || report_parts(&readers, &path, from, to, by_day))
            .await
            .map_err(|e| DbError::Task(e.to_string()))?
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn days_are_utc_dates() {
        assert_eq!(super::utc_day(0), "1970-01-01");
        assert_eq!(super::utc_day(20_804), "2026-12-17");
        assert_eq!(super::utc_day(-1), "1969-12-31");
    }
}
