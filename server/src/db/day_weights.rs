//! What each series' HS baseline weighs of each UTC day (`rollup_day_weights`): its measured
//! energy's distance, its camera events and their distance, one narrow row a series and day keyed
//! as the cumulative rollups are ([`super::cumulative::key_sql`], the day in place of the minute).
//! A month by the fleet's days reads the fleet's sums from `super::fleet_day` and, per robot, only
//! these: a search and 31 rows of three reals a series, where the day rollups gave the same three
//! sums in rows of six key columns and fourteen sums.
//!
//! The day rollups stay the definition: the writer adds to these, in the same transaction, each
//! batch's day sums ([`add`]), and a day summed again from its hours (a set-aside message taken
//! back) is summed again here from its day rollups ([`sum_again`]).

use super::DbError;
use super::cumulative::{self, Series, key_sql};
use super::rollup::{Rollup, RollupKey};
use rusqlite::params;
use std::collections::HashMap;
use std::sync::LazyLock;

/// The statements, built once.
struct Sql {
    /// Adds ?3.. to the series ?1's day ?2.
    add: String,
    /// Deletes robot ?1's rows of day ?2.
    delete_day: String,
    /// Robot ?1's day ?2 from its day rollups.
    sum_day: String,
    /// The series ?1's days `[?2, ?3)`: key, then the three sums.
    read: String,
}

const SUMS: &str = "energy_distance_m, events_captured, events_distance_m";

/// What a baseline weighs of a period: its measured energy's distance, its camera events
/// captured and their distance.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Weights {
    pub energy_distance_m: f64,
    pub events_captured: f64,
    pub events_distance_m: f64,
}

static SQL: LazyLock<Sql> = LazyLock::new(|| Sql {
    add: format!(
        "INSERT INTO rollup_day_weights (key, {SUMS}) VALUES ({}, ?3, ?4, ?5) ON CONFLICT (key) DO UPDATE SET \
         energy_distance_m = energy_distance_m + excluded.energy_distance_m, \
         events_captured = events_captured + excluded.events_captured, \
         events_distance_m = events_distance_m + excluded.events_distance_m",
        key_sql("?1", "?2"),
    ),
    delete_day: format!(
        "DELETE FROM rollup_day_weights WHERE key IN (SELECT {} FROM rollup_series s WHERE s.robot_id = ?1)",
        key_sql("s.id", "?2"),
    ),
    sum_day: format!(
        "INSERT INTO rollup_day_weights (key, {SUMS}) SELECT {}, d.energy_distance_m, d.events_captured, \
         d.events_distance_m FROM rollup_day d JOIN rollup_series s ON s.robot_id = d.robot_id AND s.app = d.app \
         AND s.controller = d.controller AND s.phase = d.phase AND s.environment = d.environment \
         WHERE d.robot_id = ?1 AND d.day = ?2",
        key_sql("s.id", "d.day"),
    ),
    // The key, not its virtual day: SQLite would compute the day for each row.
    read: format!(
        "SELECT key, {SUMS} FROM rollup_day_weights WHERE key >= {} AND key < {}",
        key_sql("?1", "?2"),
        key_sql("?1", "?3"),
    ),
});

/// Adds a batch's day rollups (`days`, as the writer adds them to `rollup_day`), after the
/// cumulative rollups were given its minutes (which made each of its series).
pub fn add(tx: &rusqlite::Transaction<'_>, days: &HashMap<RollupKey, Rollup>) -> Result<(), DbError> {
    let mut st = tx.prepare_cached(&SQL.add)?;
    for (k, r) in days {
        let names = [k.app.as_str(), k.controller.as_str(), k.phase.as_str(), k.environment.as_str()];
        let day = cumulative::keyed(k.bucket, "day")?;
        let id = cumulative::series_of(tx, k.robot_id, names)?
            .ok_or_else(|| DbError::Task(format!("robot {}'s day {day} has no series", k.robot_id)))?;
        st.execute(params![id, k.bucket, r.energy_distance_m, r.events_captured, r.events_distance_m])?;
    }
    Ok(())
}

/// Sums `robot_id`'s `days` again from their day rollups (after those were summed again from
/// their hours).
pub fn sum_again(
    tx: &rusqlite::Transaction<'_>,
    robot_id: i64,
    days: impl IntoIterator<Item = i64>,
) -> rusqlite::Result<()> {
    let (mut delete, mut insert) = (tx.prepare_cached(&SQL.delete_day)?, tx.prepare_cached(&SQL.sum_day)?);
    for day in days {
        delete.execute(params![robot_id, day])?;
        insert.execute(params![robot_id, day])?;
    }
    Ok(())
}

/// The rows of days `[d0, d1)` of each of `series` (its index there, the day, its weights), a
/// series after another in the order given, each in day order.
pub fn read(
    conn: &rusqlite::Connection,
    series: &[Series],
    of: impl IntoIterator<Item = usize>,
    (d0, d1): (i64, i64),
) -> rusqlite::Result<Vec<(usize, i64, Weights)>> {
    let mut st = conn.prepare_cached(&SQL.read)?;
    let mut out = Vec::new();
    for i in of {
        let mut rows = st.query(params![series[i].id, d0, d1])?;
        while let Some(r) = rows.next()? {
            let weights =
                Weights { energy_distance_m: r.get(1)?, events_captured: r.get(2)?, events_distance_m: r.get(3)? };
            out.push((i, cumulative::bucket_of(r.get(0)?), weights));
        }
    }
    Ok(out)
}
