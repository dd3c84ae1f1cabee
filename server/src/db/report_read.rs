//! A report's parts, on read-only connections kept between reports (so the pages they read stay
//! in their caches: [`ReadConns`]). Over a range, each series' sums are its cumulative rollups at
//! the range's end less those at its start (`super::cumulative`: two rows a series). By day, whole
//! days are the day rollups' rows (by the fleet's days, the fleet's rows of them, and of each
//! series only its day weights: `super::day_weights`) and the days at the edges such differences. When a difference
//! would lose precision, the range is read from the tiers ([`Tiers`]: whole days, whole hours,
//! edge minutes), one primary-key search per range. Every piece is summed into its part once the
//! pieces are sorted, in the order read. With enough series or buckets, a second connection on
//! the same snapshot (`super::snapshot`) takes half the searches, or half a tier's buckets, on a
//! thread of its own. SQLite's `GROUP BY` of the same rows cost about ten times as much (its sort
//! and its aggregate functions, measured in BENCHMARKS.md).

use super::cumulative::{self, Activities};
use super::day_weights::Weights;
use super::queries::{ReportPart, ReportRow};
use super::rollup::{ROLLUP_COLUMNS, ROLLUP_KEY, Rollup, Tiers};
use super::{Db, DbError};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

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
        conn.busy_timeout(super::snapshot::READ_BUSY)?;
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

/// How a report's parts are cut: over the whole range, or by day with a robot's own parts of each
/// day, or by day with the fleet's sums of each whole day ([`super::fleet_day`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cut {
    Range,
    RobotDays,
    FleetDays,
}

/// A report's parts ([`report_parts`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Parts {
    /// What the report sums.
    pub sums: Vec<ReportPart>,
    /// By [`Cut::FleetDays`], what each series' HS baseline weighs of the whole days (`sums`
    /// has the fleet's sums of those, and each robot's own parts of the edges).
    pub weights: Option<DayWeights>,
}

/// Each series' day weights of whole days ([`super::day_weights`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DayWeights {
    /// The series weighed, by their index.
    pub series: Vec<WeighedSeries>,
    /// Per day (`YYYY-MM-DD`, in day order), each series' weights of it, in the series' order.
    pub days: Vec<(Arc<str>, Vec<DayWeight>)>,
}

/// A series' names, as its report parts carry them.
#[derive(Debug, Clone, PartialEq)]
pub struct WeighedSeries {
    pub robot: Arc<str>,
    pub app: Arc<str>,
    pub environment: Arc<str>,
    pub controller: proto::params::ControllerKind,
    pub phase: proto::vocab::Phase,
}

/// A series' (its index in [`DayWeights::series`]) weights of a day.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DayWeight {
    pub series: usize,
    pub weights: Weights,
}

/// The parts of `[from, to)` (rounded out to whole minutes) in the database at `path`, per robot,
/// app, environment, controller, phase, and day when cut by day; sorted by those (the fleet's
/// parts of whole days after the robots', by day and activity).
pub fn report_parts(readers: &ReadConns, path: &Path, from: i64, to: i64, cut: Cut) -> Result<Parts, DbError> {
    let conn = readers.take(path)?;
    // A connection that failed is dropped (its transaction with it), not kept.
    let parts = parts_on(&conn, readers, path, from, to, cut)?;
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

/// A part as read, before its names: robot id, activity (its index in the report's
/// [`Activities`]), day when by day, sums. A part may be read in pieces (edges and whole days, or
/// the tiers' buckets): the pieces are summed once sorted.
type Piece = (i64, usize, Option<i64>, Rollup);

fn parts_on(
    conn: &rusqlite::Connection,
    readers: &ReadConns,
    path: &Path,
    from: i64,
    to: i64,
    cut: Cut,
) -> Result<Parts, DbError> {
    let by_day = cut != Cut::Range;
    let mut activities = Activities::default();
    let mut pieces: Vec<Piece> = Vec::new();
    // By the fleet's days: each robot's part of the whole days, for its baseline alone, and the
    // fleet's (day, activity, sums).
    let (mut weights, mut fleet_days): (Vec<SeriesDay>, Vec<(i64, usize, Rollup)>) = (Vec::new(), Vec::new());
    // One read transaction (and its snapshot on the second reader): every range sees the same
    // committed state.
    conn.execute_batch("BEGIN")?;
    let (m0, m1) = (from.div_euclid(60_000), (to + 59_999).div_euclid(60_000));
    // By day, whole days are the day rollups' rows, and the edges are differences of cumulative
    // rows like a range; without, the whole range is one difference.
    let ((d0, d1), edges) = match by_day {
        true => whole_edges(conn, super::rollup::by_day(m0, m1))?,
        false => ((0, 0), vec![(m0, m1)]),
    };
    let series = cumulative::series_in(conn, m0, m1, &mut activities)?;
    let mut helper = second_reader(readers, path, conn, series.len());
    let mut read_tiers = false;
    for (lo, hi) in edges {
        let Some(sums) = cumulative::range(conn, &mut helper, &series, lo, hi)? else {
            read_tiers = true;
            break;
        };
        let day = by_day.then(|| lo.div_euclid(1440));
        pieces.extend(sums.into_iter().map(|(i, sums)| (series[i].robot_id, series[i].activity, day, sums)));
    }
    // A difference that would have lost precision: the whole range from the tiers.
    let tiers = match read_tiers {
        true => {
            pieces.clear();
            Tiers::of(m0, m1)
        }
        false => Tiers { days: (d0 < d1).then_some((d0, d1)).into_iter().collect(), ..Tiers::default() },
    };
    for &(lo, hi) in &tiers.days {
        if cut == Cut::FleetDays {
            fleet_days.extend(super::fleet_day::read(conn, (lo, hi), &mut activities)?);
            read_weights(conn, &mut helper, &series, (lo, hi), &mut weights)?;
        } else {
            read_tier(conn, &mut helper, Tier::Day, (lo, hi), by_day, &mut activities, &mut pieces)?;
        }
    }
    for (tier, ranges) in [(Tier::Hour, &tiers.hours), (Tier::Minute, &tiers.minutes)] {
        for &(lo, hi) in ranges {
            read_tier(conn, &mut helper, tier, (lo, hi), by_day, &mut activities, &mut pieces)?;
        }
    }
    if let Some(second) = helper {
        second.execute_batch("COMMIT")?;
        readers.give(second);
    }
    conn.execute_batch("COMMIT")?;
    let names: HashMap<i64, Arc<str>> = {
        let mut st = conn.prepare("SELECT id, name FROM robots")?;
        st.query_map([], |r| Ok((r.get(0)?, Arc::from(r.get_ref(1)?.as_str()?))))?.collect::<Result<_, _>>()?
    };
    let named = Named::all(&activities)?;
    if cut != Cut::FleetDays {
        return Ok(Parts { sums: parts_of(pieces, &named, &names), weights: None });
    }
    let mut sums = parts_of(pieces, &named, &names);
    sums.extend(fleet_parts(fleet_days, &named));
    Ok(Parts { sums, weights: Some(day_weights(&series, weights, &named, &names)) })
}

/// The weights read (series index, day, sums), each series named, by day.
fn day_weights(
    series: &[cumulative::Series],
    weights: Vec<SeriesDay>,
    named: &[Named],
    names: &HashMap<i64, Arc<str>>,
) -> DayWeights {
    let no_robot: Arc<str> = Arc::from("");
    let series = series
        .iter()
        .map(|s| {
            let n = &named[s.activity];
            WeighedSeries {
                robot: names.get(&s.robot_id).cloned().unwrap_or_else(|| no_robot.clone()),
                app: n.app.clone(),
                environment: n.environment.clone(),
                controller: n.controller,
                phase: n.phase,
            }
        })
        .collect();
    let mut days: std::collections::BTreeMap<i64, Vec<DayWeight>> = std::collections::BTreeMap::new();
    for (i, day, w) in weights {
        days.entry(day).or_default().push(DayWeight { series: i, weights: w });
    }
    let mut day_names = HashMap::new();
    DayWeights { series, days: days.into_iter().map(|(d, rows)| (day_name(&mut day_names, Some(d)), rows)).collect() }
}

/// A range by day: whole days `[d0, d1)`, and edges `[lo, hi)` minutes each within a day.
type ByDay = ((i64, i64), Vec<(i64, i64)>);

/// A series' (its index in the report's series) weights of a day.
type SeriesDay = (usize, i64, Weights);

/// Whole days `(d0, d1)` and edges as [`super::rollup::by_day`] cuts them, with each edge that
/// holds all of its day's rows read as that whole day: a report up to now ends after every
/// series' last minute, so its last day's rollups are its last edge's sums, one row a series
/// where the difference searched two.
fn whole_edges(conn: &rusqlite::Connection, ((d0, d1), edges): ByDay) -> Result<ByDay, DbError> {
    // Whether a series' span meets day `?3` before `?1` or from `?2` on (each part of the day
    // that is not empty): it may have a minute there.
    let mut outside = conn.prepare_cached(
        "SELECT EXISTS (SELECT 1 FROM rollup_series WHERE \
         (?1 > ?3 * 1440 AND first_minute < ?1 AND last_minute >= ?3 * 1440) \
         OR (?2 < (?3 + 1) * 1440 AND last_minute >= ?2 AND first_minute < (?3 + 1) * 1440))",
    )?;
    let (mut days, mut kept) = ((d0 < d1).then_some((d0, d1)), Vec::new());
    for (lo, hi) in edges {
        let day = lo.div_euclid(1440);
        // A whole day stays one range with the others: the edges are the days just before and
        // after them.
        let joins = match days {
            None => true,
            Some((a, b)) => day == a - 1 || day == b,
        };
        if joins && !outside.query_row(rusqlite::params![lo, hi, day], |r| r.get::<_, bool>(0))? {
            days = Some(match days {
                None => (day, day + 1),
                Some((a, b)) => (a.min(day), b.max(day + 1)),
            });
        } else {
            kept.push((lo, hi));
        }
    }
    Ok((days.unwrap_or((0, 0)), kept))
}

/// A tier of the rollups: its table, its bucket's column and minutes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Tier {
    Day,
    Hour,
    Minute,
}

impl Tier {
    /// The tier's rows of buckets `[?1, ?2)`: bucket, [`ROLLUP_KEY`], then the sums.
    fn sql(self) -> &'static str {
        static SQL: std::sync::LazyLock<[String; 3]> = std::sync::LazyLock::new(|| {
            let columns = format!("{}, {}", ROLLUP_KEY.join(", "), ROLLUP_COLUMNS.join(", "));
            [("rollup_day", "day"), ("rollup_hour", "hour"), ("rollup_minute", "minute")]
                .map(|(table, key)| format!("SELECT {key}, {columns} FROM {table} WHERE {key} >= ? AND {key} < ?"))
        });
        match self {
            Tier::Day => &SQL[0],
            Tier::Hour => &SQL[1],
            Tier::Minute => &SQL[2],
        }
    }

    fn minutes(self) -> i64 {
        match self {
            Tier::Day => 1440,
            Tier::Hour => 60,
            Tier::Minute => 1,
        }
    }
}

/// Each of `series`' day weights of days `[d0, d1)` ([`super::day_weights`]), half of
/// the series on the second reader when there is one and they are enough to share.
fn read_weights(
    conn: &rusqlite::Connection,
    helper: &mut Option<rusqlite::Connection>,
    series: &[cumulative::Series],
    days: (i64, i64),
    weights: &mut Vec<SeriesDay>,
) -> Result<(), DbError> {
    let found = super::snapshot::halved(conn, helper, (series.len(), cumulative::SHARED_SEARCHES), |conn, half| {
        Ok(super::day_weights::read(conn, series, half, days)?)
    })?;
    weights.extend(found);
    Ok(())
}

/// Buckets a tier's range spans before the second reader takes half of them.
const SHARED_BUCKETS: i64 = 4;

/// The tier's rows of buckets `[lo, hi)` as pieces, half of the buckets on the second reader
/// when there is one and they are enough.
fn read_tier(
    conn: &rusqlite::Connection,
    helper: &mut Option<rusqlite::Connection>,
    tier: Tier,
    (lo, hi): (i64, i64),
    by_day: bool,
    activities: &mut Activities,
    pieces: &mut Vec<Piece>,
) -> Result<(), DbError> {
    // A range too short to share keeps the second reader for the next one.
    let second = match helper.take() {
        Some(second) if hi - lo >= SHARED_BUCKETS => second,
        kept => {
            *helper = kept;
            return rows_of(conn, tier, (lo, hi), by_day, activities, pieces);
        }
    };
    let mid = lo + (hi - lo) / 2;
    let (theirs, mine) = super::snapshot::beside(
        second,
        |second| {
            let (mut acts, mut found) = (Activities::default(), Vec::new());
            rows_of(second, tier, (mid, hi), by_day, &mut acts, &mut found).map(|()| (acts, found))
        },
        || rows_of(conn, tier, (lo, mid), by_day, activities, pieces),
    );
    let ((acts, found), second) = match theirs {
        Some((found, second)) => (found?, second),
        None => return Err(DbError::Task("a report's read panicked".into())),
    };
    *helper = Some(second);
    mine?;
    // The second reader's activities, indexed as this report indexes them.
    let at: Vec<usize> = acts.0.iter().map(|a| activities.index(a.each_ref().map(String::as_str))).collect();
    pieces.extend(found.into_iter().map(|(robot, a, day, sums)| (robot, at[a], day, sums)));
    Ok(())
}

/// The tier's rows of buckets `[lo, hi)`, each a piece.
fn rows_of(
    conn: &rusqlite::Connection,
    tier: Tier,
    (lo, hi): (i64, i64),
    by_day: bool,
    activities: &mut Activities,
    pieces: &mut Vec<Piece>,
) -> Result<(), DbError> {
    let mut st = conn.prepare_cached(tier.sql())?;
    let mut rows = st.query([lo, hi])?;
    while let Some(r) = rows.next()? {
        let text = |i: usize| r.get_ref(i).map(|v| v.as_str().unwrap_or(""));
        let at = activities.index([text(2)?, text(5)?, text(3)?, text(4)?]);
        let day = by_day.then(|| r.get::<_, i64>(0).map(|b| (b * tier.minutes()).div_euclid(1440))).transpose()?;
        pieces.push((r.get(1)?, at, day, Rollup::read(r, 1 + ROLLUP_KEY.len())?));
    }
    Ok(())
}

/// An activity's names as a part carries them, parsed once per report.
struct Named {
    app: Arc<str>,
    environment: Arc<str>,
    controller: proto::params::ControllerKind,
    phase: proto::vocab::Phase,
    /// The activity's rank among the report's, by its names.
    rank: usize,
}

impl Named {
    /// Each of `activities`, in their order. As stored: a survey's periods name the `survey`
    /// controller. A name this build does not know was refused at ingest, so one here is a fault
    /// to report, not a row to drop.
    fn all(activities: &Activities) -> Result<Vec<Named>, DbError> {
        let activities = &activities.0;
        let mut rank = vec![0; activities.len()];
        let mut order: Vec<usize> = (0..activities.len()).collect();
        order.sort_unstable_by(|&a, &b| activities[a].cmp(&activities[b]));
        for (r, at) in order.into_iter().enumerate() {
            rank[at] = r;
        }
        let unknown = |what: &str, name: &str| DbError::Task(format!("a rollup row names the {what} {name:?}"));
        activities
            .iter()
            .zip(rank)
            .map(|([app, env, controller, phase], rank)| {
                Ok(Named {
                    app: Arc::from(app.as_str()),
                    environment: Arc::from(env.as_str()),
                    controller: proto::params::ControllerKind::named(controller)
                        .map_err(|_| unknown("controller", controller))?,
                    phase: phase.parse().map_err(|_| unknown("phase", phase))?,
                    rank,
                })
            })
            .collect()
    }

    /// A part of this activity.
    fn part(&self, robot: Arc<str>, day: Arc<str>, sums: ReportRow) -> ReportPart {
        ReportPart {
            robot,
            app: self.app.clone(),
            environment: self.environment.clone(),
            controller: self.controller,
            phase: self.phase,
            day,
            sums,
        }
    }
}

/// A day's name, shared by the parts of that day.
fn day_name(day_names: &mut HashMap<i64, Arc<str>>, day: Option<i64>) -> Arc<str> {
    match day {
        Some(d) => day_names.entry(d).or_insert_with(|| Arc::from(utc_day(d))).clone(),
        None => Arc::from(""),
    }
}

/// The pieces summed into parts, sorted by robot name, activity and day before any name is
/// shared: a month by day is 93,000 parts at 1,000 robots, and comparing or copying their names
/// cost more than reading their rows. A piece of a robot without a name (none: a robot's row is
/// never deleted) is left out.
fn parts_of(pieces: Vec<Piece>, named: &[Named], names: &HashMap<i64, Arc<str>>) -> Vec<ReportPart> {
    let mut by_name: Vec<(&Arc<str>, i64)> = names.iter().map(|(id, name)| (name, *id)).collect();
    by_name.sort_unstable();
    let robot_rank: HashMap<i64, usize> = by_name.iter().enumerate().map(|(rank, (_, id))| (*id, rank)).collect();
    let mut order: Vec<(ReportOrder, usize)> = pieces
        .iter()
        .enumerate()
        .filter_map(|(i, (robot_id, at, day, _))| Some(((*robot_rank.get(robot_id)?, named[*at].rank, *day), i)))
        .collect();
    order.sort_unstable();
    let mut out: Vec<ReportPart> = Vec::with_capacity(order.len());
    let mut day_names: HashMap<i64, Arc<str>> = HashMap::new();
    let mut last: Option<ReportOrder> = None;
    for (key, i) in order {
        let (_, at, day, s) = &pieces[i];
        if last == Some(key) {
            if let Some(part) = out.last_mut() {
                part.sums.add(&ReportRow::from(s));
            }
            continue;
        }
        last = Some(key);
        // Summed from zero, as every later piece is added (a -0.0 reads as 0, as a sum would).
        let mut sums = ReportRow::default();
        sums.add(&ReportRow::from(s));
        out.push(named[*at].part(by_name[key.0].0.clone(), day_name(&mut day_names, *day), sums));
    }
    out
}

/// The fleet's rows of whole days as parts without a robot, by day and activity (a row is one
/// day and activity: none is summed with another).
fn fleet_parts(mut rows: Vec<(i64, usize, Rollup)>, named: &[Named]) -> Vec<ReportPart> {
    rows.sort_unstable_by_key(|(day, at, _)| (*day, named[*at].rank));
    let (mut day_names, no_robot): (HashMap<i64, Arc<str>>, Arc<str>) = (HashMap::new(), Arc::from(""));
    rows.into_iter()
        .map(|(day, at, s)| {
            let mut sums = ReportRow::default();
            sums.add(&ReportRow::from(&s));
            named[at].part(no_robot.clone(), day_name(&mut day_names, Some(day)), sums)
        })
        .collect()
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
        Ok(self.report_parts_cut(from, to, if by_day { Cut::RobotDays } else { Cut::Range }).await?.sums)
    }

    /// [`Db::report_parts`] cut as `cut` says: by [`Cut::FleetDays`], a whole day is the fleet's
    /// sums of it per activity, and each robot's part of it is read for its baseline alone.
    pub async fn report_parts_cut(&self, from: i64, to: i64, cut: Cut) -> Result<Parts, DbError> {
        let (path, readers) = (self.path.clone(), self.readers.clone());
        tokio::task::spawn_blocking(move || report_parts(&readers, &path, from, to, cut))
            .await
            .map_err(|e| DbError::Task(e.to_string()))?
    }
}

#[cfg(test)]
mod tests {
    use super::{Activities, Tier, read_tier};

    /// A range too short to share leaves the second reader to the next one.
    #[test]
    fn a_short_range_keeps_the_second_reader() {
        let (_dir, path) = super::super::migrated_file("r.db");
        let open = || rusqlite::Connection::open(&path).expect("open");
        let (writer, conn, second) = (open(), open(), open());
        // A snapshot is of the WAL: one commit puts something in it.
        writer.execute_batch("CREATE TABLE warm (a); INSERT INTO warm VALUES (1)").expect("commit");
        conn.execute_batch("BEGIN; SELECT COUNT(*) FROM rollup_day").expect("read");
        super::super::snapshot::share(&conn, &second).expect("shared");
        let mut helper = Some(second);
        let (mut activities, mut pieces) = (Activities::default(), Vec::new());
        for range in [(10, 12), (10, 30)] {
            read_tier(&conn, &mut helper, Tier::Day, range, true, &mut activities, &mut pieces).expect("read");
            assert!(helper.is_some(), "{range:?}: the second reader was lost");
        }
    }

    /// An edge is read as its whole day only when no series' span meets the rest of that day.
    #[test]
    fn an_edge_is_its_whole_day_when_no_series_meets_the_rest_of_it() {
        const D: i64 = 1440;
        let (_dir, path) = super::super::migrated_file("e.db");
        type Case = (&'static [(i64, i64)], (i64, i64), ((i64, i64), Vec<(i64, i64)>));
        let cases: [Case; 9] = [
            // Noon of day 10 to 06:00 of day 13: both edges whole when nothing lies outside them.
            (&[(10 * D + 900, 13 * D + 100)], (10 * D + 720, 13 * D + 360), ((10, 14), vec![])),
            (&[(10 * D + 900, 13 * D + 100), (5 * D, 9 * D)], (10 * D + 720, 13 * D + 360), ((10, 14), vec![])),
            // A series that may have a minute in day 10's morning, or in day 13's afternoon.
            (
                &[(10 * D + 900, 13 * D + 100), (10 * D + 100, 10 * D + 200)],
                (10 * D + 720, 13 * D + 360),
                ((11, 14), vec![(10 * D + 720, 11 * D)]),
            ),
            (&[(9 * D, 13 * D + 100)], (10 * D + 720, 13 * D + 360), ((11, 14), vec![(10 * D + 720, 11 * D)])),
            (&[(10 * D + 900, 13 * D + 500)], (10 * D + 720, 13 * D + 360), ((10, 13), vec![(13 * D, 13 * D + 360)])),
            // Within one day.
            (&[(10 * D + 150, 10 * D + 160)], (10 * D + 100, 10 * D + 200), ((10, 11), vec![])),
            (
                &[(10 * D + 150, 10 * D + 300)],
                (10 * D + 100, 10 * D + 200),
                ((0, 0), vec![(10 * D + 100, 10 * D + 200)]),
            ),
            // Two edges and no whole day between them.
            (&[(10 * D + 800, 11 * D + 100)], (10 * D + 720, 11 * D + 360), ((10, 12), vec![])),
            (
                &[(10 * D + 800, 11 * D + 100), (10 * D, 10 * D + 1)],
                (10 * D + 720, 11 * D + 360),
                ((11, 12), vec![(10 * D + 720, 11 * D)]),
            ),
        ];
        for (spans, (m0, m1), want) in cases {
            let conn = rusqlite::Connection::open(&path).expect("open");
            conn.execute_batch("DELETE FROM rollup_series").expect("clear");
            for (robot, (first, last)) in spans.iter().enumerate() {
                conn.execute(
                    "INSERT INTO rollup_series (robot_id, app, controller, phase, environment, first_minute, last_minute) \
                     VALUES (?1, 'a', 'frontier', 'converged', 'low', ?2, ?3)",
                    rusqlite::params![robot as i64 + 1, first, last],
                )
                .expect("series");
            }
            let got = super::whole_edges(&conn, super::super::rollup::by_day(m0, m1)).expect("edges");
            assert_eq!(got, want, "spans {spans:?}, range [{m0}, {m1})");
        }
    }

    #[test]
    fn days_are_utc_dates() {
        assert_eq!(super::utc_day(0), "1970-01-01");
        assert_eq!(super::utc_day(20_804), "2026-12-17");
        assert_eq!(super::utc_day(-1), "1969-12-31");
    }
}
