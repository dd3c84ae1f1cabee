//! The fleet's day sums: per UTC day and activity (app, controller, phase, environment), the day
//! rollups of every robot summed (`rollup_fleet_day`). A month by day at 1,000 robots is 93,000
//! day rollup rows of fourteen sums; here it is a row a day and activity, and each robot's part
//! of a day is read only for the three sums its own HS baseline weighs (`super::day_weights`).
//!
//! The day rollups stay the definition: the writer adds to these, in the same transaction, each
//! batch's day sums summed across robots ([`fleet_days_of`]), and a day summed again from its
//! hours (a set-aside message taken back) is summed again here from its day rollups
//! ([`sum_again`]). A report therefore equals the rows as the day rollups do, to the rounding of
//! a different order of addition.

use super::rollup::{Environment, ROLLUP_COLUMNS, Rollup, RollupKey};
use proto::params::ControllerKind;
use proto::vocab::Phase;
use std::collections::HashMap;
use std::sync::LazyLock;

/// A row's key: a day and an activity.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct FleetDayKey {
    pub day: i64,
    pub app: String,
    pub controller: ControllerKind,
    pub phase: Phase,
    pub environment: Environment,
}

impl FleetDayKey {
    /// The key columns, in [`FleetDayKey::row`]'s order.
    pub const COLUMNS: [&str; 5] = ["day", "app", "controller", "phase", "environment"];

    /// One row: the key, then [`ROLLUP_COLUMNS`].
    fn row(&self, sums: &Rollup) -> impl Iterator<Item = rusqlite::types::Value> {
        use rusqlite::types::Value::{Integer, Text};
        [
            Integer(self.day),
            Text(self.app.clone()),
            Text(self.controller.as_str().to_owned()),
            Text(self.phase.as_str().to_owned()),
            Text(self.environment.as_str().to_owned()),
        ]
        .into_iter()
        .chain(sums.sums())
    }
}

/// The fleet's sums of a batch's day rollups, each key's robots added in robot order (so the
/// order of addition is the robots', not a hash map's).
fn fleet_days_of(days: &HashMap<RollupKey, Rollup>) -> HashMap<FleetDayKey, Rollup> {
    let mut by_robot: Vec<(&RollupKey, &Rollup)> = days.iter().collect();
    by_robot.sort_unstable_by_key(|(k, _)| k.robot_id);
    let mut out: HashMap<FleetDayKey, Rollup> = HashMap::new();
    for (k, r) in by_robot {
        let key = FleetDayKey {
            day: k.bucket,
            app: k.app.clone(),
            controller: k.controller,
            phase: k.phase,
            environment: k.environment,
        };
        out.entry(key).or_default().merge(r);
    }
    out
}

/// The statements, built once from [`ROLLUP_COLUMNS`].
struct Sql {
    /// Adds a row's sums to its day and activity.
    add: String,
    /// Deletes day ?1.
    delete: String,
    /// Day ?1 summed from its day rollups.
    sum_day: String,
    /// Days `[?1, ?2)`: the key's text columns (day, app, controller, phase, environment), then
    /// [`ROLLUP_COLUMNS`].
    read: String,
}

static SQL: LazyLock<Sql> = LazyLock::new(|| {
    let keys = FleetDayKey::COLUMNS.join(", ");
    let cols = ROLLUP_COLUMNS.join(", ");
    let marks = vec!["?"; FleetDayKey::COLUMNS.len() + ROLLUP_COLUMNS.len()].join(", ");
    let updates = ROLLUP_COLUMNS.map(|c| format!("{c} = {c} + excluded.{c}")).join(", ");
    let sums = ROLLUP_COLUMNS.map(|c| format!("SUM({c})")).join(", ");
    Sql {
        add: format!(
            "INSERT INTO rollup_fleet_day ({keys}, {cols}) VALUES ({marks}) ON CONFLICT ({keys}) DO UPDATE SET {updates}"
        ),
        delete: "DELETE FROM rollup_fleet_day WHERE day = ?1".into(),
        sum_day: format!(
            "INSERT INTO rollup_fleet_day ({keys}, {cols}) SELECT {keys}, {sums} FROM rollup_day WHERE day = ?1 \
             GROUP BY app, controller, phase, environment"
        ),
        read: format!("SELECT {keys}, {cols} FROM rollup_fleet_day WHERE day >= ?1 AND day < ?2"),
    }
});

/// Adds a batch's day rollups (`days`, as the writer adds them to `rollup_day`) to the fleet's.
pub fn add(tx: &rusqlite::Transaction<'_>, days: &HashMap<RollupKey, Rollup>) -> rusqlite::Result<()> {
    let mut st = tx.prepare_cached(&SQL.add)?;
    for (key, sums) in fleet_days_of(days) {
        st.execute(rusqlite::params_from_iter(key.row(&sums)))?;
    }
    Ok(())
}

/// Sums `days` again from their day rollups (after those were summed again from their hours).
pub fn sum_again(tx: &rusqlite::Transaction<'_>, days: impl IntoIterator<Item = i64>) -> rusqlite::Result<()> {
    let (mut delete, mut insert) = (tx.prepare_cached(&SQL.delete)?, tx.prepare_cached(&SQL.sum_day)?);
    for day in days {
        delete.execute([day])?;
        insert.execute([day])?;
    }
    Ok(())
}

/// The fleet's rows of days `[d0, d1)`: (day, activity as [`super::cumulative::Activities`]
/// indexes it, sums), in the table's order.
pub fn read(
    conn: &rusqlite::Connection,
    (d0, d1): (i64, i64),
    activities: &mut super::cumulative::Activities,
) -> rusqlite::Result<Vec<(i64, usize, Rollup)>> {
    let mut st = conn.prepare_cached(&SQL.read)?;
    let mut rows = st.query([d0, d1])?;
    let mut out = Vec::new();
    while let Some(r) = rows.next()? {
        let text = |i: usize| r.get_ref(i).map(|v| v.as_str().unwrap_or(""));
        let at = activities.index([text(1)?, text(4)?, text(2)?, text(3)?]);
        out.push((r.get(0)?, at, Rollup::read(r, FleetDayKey::COLUMNS.len())?));
    }
    Ok(out)
}
