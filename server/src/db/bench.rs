//! Databases for the benchmarks, written straight with rusqlite: the raw SQLite ceiling the ingest
//! is compared with, and a generated fleet's history for the API bench (its rollups summed with
//! the ingest's own formula, [`Rollup::add`]).

use super::rollup::{Inserted, ROLLUP_COLUMNS, ROLLUP_KEY, Rollup, RollupKey};
use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

/// A fleet's history to generate: each robot a sample every `period_ms` over `days` days ending
/// at `end_ms`; the last `raw_days` days' samples stored as telemetry rows, every day's summed
/// into the rollups (minutes, hours, days) with the ingest's formula.
#[derive(Debug, Clone, Copy)]
pub struct GeneratedFleet {
    pub robots: usize,
    pub period_ms: i64,
    pub days: i64,
    pub raw_days: i64,
    pub end_ms: i64,
}

/// The paper's three scenes, in bits: a generated robot changes scene every 20 minutes.
const SCENES: [f64; 3] = [5.73, 6.54, 7.39];
const DAY_MS: i64 = 86_400_000;

/// Writes the robots `bench-0` .. `bench-{robots - 1}` (as if each had published in a boot of
/// its own, at `seen_ms`) into the database at `path`, for a bench of a fleet the server knows;
/// robots and boots already there are left as they are.
pub fn known_robots(path: &Path, robots: usize, seen_ms: i64) -> Result<(), super::DbError> {
    let mut conn = rusqlite::Connection::open(path)?;
    conn.busy_timeout(std::time::Duration::from_secs(5))?;
    let tx = conn.transaction()?;
    for r in 0..robots {
        let name = format!("bench-{r}");
        tx.execute(
            "INSERT INTO robots (name, last_seen_ms) VALUES (?, ?) ON CONFLICT (name) DO NOTHING",
            rusqlite::params![name, seen_ms],
        )?;
        tx.execute(
            "INSERT INTO boots (robot_id, boot, first_ms) SELECT id, 'before', ? FROM robots WHERE name = ? \
             ON CONFLICT (robot_id, boot) DO NOTHING",
            rusqlite::params![seen_ms, name],
        )?;
    }
    tx.commit()?;
    Ok(())
}

impl GeneratedFleet {
    /// Writes robots (with `info(name)` as their info), boots, the last days' telemetry and every
    /// day's rollups into the database at `path`, whose schema the server's migrations made.
    pub fn write(&self, path: &Path, info: impl Fn(&str) -> String) -> Result<(), super::DbError> {
        let (period, end_ms) = (self.period_ms.max(1), self.end_ms);
        let start_ms = end_ms - self.days * DAY_MS;
        let raw_from = end_ms - self.raw_days.min(self.days) * DAY_MS;
        let mut conn = rusqlite::Connection::open(path)?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "NORMAL")?;
        let tx = conn.transaction()?;
        for r in 0..self.robots {
            let name = format!("bench-{r}");
            tx.execute(
                "INSERT INTO robots (id, name, online, last_seen_ms, info_json, app, profile) VALUES (?, ?, 1, ?, ?, 'corners', 'tx2')",
                rusqlite::params![r as i64 + 1, name, end_ms, info(&name)],
            )?;
            tx.execute(
                "INSERT INTO boots (id, robot_id, boot, first_ms) VALUES (?, ?, 'history', ?)",
                rusqlite::params![r as i64 + 1, r as i64 + 1, start_ms],
            )?;
        }
        tx.commit()?;
        let marks = vec!["?"; 1 + ROLLUP_KEY.len() + ROLLUP_COLUMNS.len()].join(", ");
        let insert_rollup = |table: &str, key: &str| {
            format!(
                "INSERT INTO {table} ({key}, {}, {}) VALUES ({marks})",
                ROLLUP_KEY.join(", "),
                ROLLUP_COLUMNS.join(", ")
            )
        };
        let rollup_sql = [
            insert_rollup("rollup_minute", "minute"),
            insert_rollup("rollup_hour", "hour"),
            insert_rollup("rollup_day", "day"),
        ];
        // Time-major, as a fleet produces it: every robot's sample k, then k + 1. Each minute's
        // rollups are written when the next minute starts, hours and days likewise.
        let mut minutes: HashMap<RollupKey, Rollup> = HashMap::new();
        let mut hours: HashMap<RollupKey, Rollup> = HashMap::new();
        let mut days: HashMap<RollupKey, Rollup> = HashMap::new();
        let (mut minute, mut hour, mut day) =
            (start_ms.div_euclid(60_000), start_ms.div_euclid(3_600_000), start_ms.div_euclid(DAY_MS));
        let flush = |tx: &rusqlite::Transaction<'_>, sql: &str, rows: &mut HashMap<RollupKey, Rollup>| {
            let mut st = tx.prepare_cached(sql)?;
            for (k, r) in rows.drain() {
                st.execute(rusqlite::params_from_iter(r.row(&k)))?;
            }
            Ok::<(), rusqlite::Error>(())
        };
        let mut tx = conn.transaction()?;
        let mut in_tx = 0usize;
        let mut k = 0i64;
        loop {
            let t = start_ms + k * period;
            let done = t >= end_ms;
            let (m, h, d) = (t.div_euclid(60_000), t.div_euclid(3_600_000), t.div_euclid(DAY_MS));
            if done || m != minute {
                for (key, r) in &minutes {
                    hours.entry(RollupKey { bucket: minute.div_euclid(60), ..key.clone() }).or_default().merge(r);
                }
                in_tx += 2 * minutes.len();
                super::cumulative::add(&tx, &minutes)?;
                flush(&tx, &rollup_sql[0], &mut minutes)?;
                minute = m;
            }
            if done || h != hour {
                for (key, r) in &hours {
                    days.entry(RollupKey { bucket: hour.div_euclid(24), ..key.clone() }).or_default().merge(r);
                }
                flush(&tx, &rollup_sql[1], &mut hours)?;
                hour = h;
            }
            if done || d != day {
                super::fleet_day::add(&tx, &days)?;
                // After the cumulative rollups, which made the day's series.
                super::day_weights::add(&tx, &days)?;
                flush(&tx, &rollup_sql[2], &mut days)?;
                day = d;
            }
            if in_tx >= 200_000 || done {
                tx.commit()?;
                tx = conn.transaction()?;
                in_tx = 0;
            }
            if done {
                break;
            }
            let mut st = tx.prepare_cached(
                "INSERT INTO telemetry VALUES (?, ?, ?, ?, ?, 1267200, 0.5, ?, 2.5, 0.5, 0.49, 1.0, 1.0, ?, 84000.0, 'frontier', 'converged', ?, ?, ?, ?)",
            )?;
            for r in 0..self.robots as i64 {
                let e = (4.0 + (k % 17) as f64 * 0.1) * period as f64 / 1000.0;
                let distance = 0.49 * period as f64 / 1000.0;
                let scene = SCENES[((t / 1_200_000 + r) % 3) as usize];
                let row = Inserted {
                    robot_id: r + 1,
                    boot_id: r + 1,
                    seq: k.cast_unsigned(),
                    t_ms: t,
                    period_ms: period,
                    energy_j: Some(e),
                    distance_m: distance,
                    throughput_mean: Some(1.0),
                    throughput_min: Some(1.0),
                    entropy_bits: Some(scene + (k % 11) as f64 * 0.003),
                    event_rate: Some(84_000.0),
                    controller: proto::params::ControllerKind::Frontier,
                    phase: proto::vocab::Phase::Converged,
                };
                if t >= raw_from {
                    st.execute(rusqlite::params![
                        row.robot_id,
                        row.boot_id,
                        super::seq_to_sql(row.seq),
                        row.t_ms,
                        row.period_ms,
                        1.5 + (k % 7) as f64 * 0.1,
                        row.entropy_bits,
                        row.energy_j,
                        row.distance_m,
                        e * k as f64,
                        distance * k as f64
                    ])?;
                    in_tx += 1;
                }
                minutes.entry(RollupKey::minute_of(&row, "corners")).or_default().add(&row);
            }
            k += 1;
        }
        tx.commit()?;
        Ok(())
    }
}

/// Rows per transaction of the raw ceiling.
const BATCH: usize = 20_000;

/// The same schema and rows, inserted straight into SQLite (rusqlite, prepared statement, WAL,
/// synchronous=NORMAL, [`BATCH`] rows per transaction sorted by key as the ingest sorts them): the
/// ceiling, in rows per second.
pub fn raw_ceiling(path: &Path, rows: usize, robots: usize) -> Result<f64, rusqlite::Error> {
    let _ = std::fs::remove_file(path);
    let mut conn = rusqlite::Connection::open(path)?;
    conn.pragma_update(None, "journal_mode", "WAL")?;
    conn.pragma_update(None, "synchronous", "NORMAL")?;
    let schema = include_str!("../../../migrations/0001_fleet.sql");
    conn.execute_batch(schema)?;
    let start = Instant::now();
    let mut done = 0;
    while done < rows {
        let tx = conn.transaction()?;
        {
            let mut st = tx.prepare(
                "INSERT OR IGNORE INTO telemetry VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            )?;
            // The same order the ingest writes in: each transaction sorted by key.
            let end = (done + BATCH).min(rows);
            let mut keys: Vec<(i64, i64)> = (done..end).map(|i| ((i % robots) as i64, (i / robots) as i64)).collect();
            keys.sort_unstable();
            for (robot, seq) in keys {
                st.execute(rusqlite::params![
                    robot,
                    1,
                    seq,
                    seq * 100,
                    100,
                    1_267_200,
                    0.5,
                    1.7,
                    2.5,
                    0.5,
                    0.49,
                    1.0,
                    1.0,
                    6.54,
                    84_000.0,
                    "frontier",
                    "converged",
                    0.47,
                    0.049,
                    0.47,
                    0.049
                ])?;
            }
        }
        tx.commit()?;
        done = (done + BATCH).min(rows);
    }
    Ok(rows as f64 / start.elapsed().as_secs_f64())
}

/// Appends `n` audit rows for the robot named `robot` (which must exist) to the database at
/// `path`, three to a millisecond from `t0_ms` on, so a page boundary falls between rows of the
/// same time; row `i` says `change {i}` in its detail. For tests and benches of a long history.
pub fn write_audit_history(path: &Path, robot: &str, n: u32, t0_ms: i64) -> Result<(), rusqlite::Error> {
    let mut conn = rusqlite::Connection::open(path)?;
    let tx = conn.transaction()?;
    let robot_id: i64 = tx.query_row("SELECT id FROM robots WHERE name = ?", [robot], |r| r.get(0))?;
    {
        let mut insert = tx.prepare(
            "INSERT INTO config_audit (robot_id, t_ms, actor, old, new, outcome, detail) \
             VALUES (?, ?, 'history', NULL, '{}', 'pending', ?)",
        )?;
        for i in 0..n {
            insert.execute(rusqlite::params![robot_id, t0_ms + i64::from(i / 3), format!("change {i}")])?;
        }
    }
    tx.commit()
}

#[cfg(test)]
mod tests {
    /// A generated history has every rollup the ingest would have written: each series' day
    /// weights are its day rollups' sums, and the fleet's days sum the robots'.
    #[test]
    fn a_generated_history_has_the_day_weights_and_fleet_days_of_its_day_rollups() {
        let (_dir, path) = super::super::migrated_file("g.db");
        let end_ms = 1_797_520_440_000;
        let fleet = super::GeneratedFleet { robots: 3, period_ms: 600_000, days: 3, raw_days: 1, end_ms };
        fleet.write(&path, |_| "{}".into()).expect("history");
        let conn = rusqlite::Connection::open(&path).expect("open");
        let count = |sql: &str| conn.query_row(sql, [], |r| r.get::<_, i64>(0)).expect(sql);
        let day_rows = count("SELECT COUNT(*) FROM rollup_day");
        assert!(day_rows >= 3 * 3, "{day_rows} day rollups");
        assert_eq!(count("SELECT COUNT(*) FROM rollup_day_weights"), day_rows);
        let differing = count(
            "SELECT COUNT(*) FROM rollup_day d JOIN rollup_series s ON s.robot_id = d.robot_id AND s.app = d.app \
             AND s.controller = d.controller AND s.phase = d.phase AND s.environment = d.environment \
             LEFT JOIN rollup_day_weights w ON w.series_id = s.id AND w.day = d.day \
             WHERE w.key IS NULL OR w.energy_distance_m IS NOT d.energy_distance_m \
             OR w.events_captured IS NOT d.events_captured OR w.events_distance_m IS NOT d.events_distance_m",
        );
        assert_eq!(differing, 0);
        assert_eq!(
            count("SELECT SUM(samples) FROM rollup_fleet_day"),
            count("SELECT SUM(samples) FROM rollup_day"),
            "the fleet's days"
        );
    }
}
