//! Databases for the benchmarks, written straight with rusqlite: the raw SQLite ceiling the ingest
//! is compared with, and a generated fleet's history for the API bench (its rollups summed with
//! the ingest's own formula, [`Rollup::add`]).

use super::rollup::{Inserted, ROLLUP_COLUMNS, ROLLUP_KEY, Rollup, RollupKey, days_of, hours_of};
use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

/// A fleet's history to generate: 1 Hz per robot, `per_robot` samples each, ending at `end_ms`.
#[derive(Debug, Clone, Copy)]
pub struct GeneratedFleet {
    pub robots: usize,
    pub per_robot: i64,
    pub end_ms: i64,
}

impl GeneratedFleet {
    /// Writes robots (with `info(name)` as their info), boots, telemetry and rollups into the
    /// database at `path`, whose schema the server's migrations made.
    pub fn write(&self, path: &Path, info: impl Fn(&str) -> String) -> Result<(), rusqlite::Error> {
        let (per_robot, end_ms) = (self.per_robot, self.end_ms);
        let start_ms = end_ms - per_robot * 1000;
        let mut conn = rusqlite::Connection::open(path)?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "NORMAL")?;
        let tx = conn.transaction()?;
        for r in 0..self.robots {
            let name = format!("bench-{r}");
            tx.execute(
                    "INSERT INTO robots (id, name, online, last_seen_ms, info_json, app, profile) VALUES (?, ?, 1, ?, ?, 'corners', 'tx2')",
                    rusqlite::params![r as i64 + 1, name, end_ms, info(&name)],
                )
                ?;
            tx.execute(
                "INSERT INTO boots (id, robot_id, boot, first_ms) VALUES (?, ?, 'bench', ?)",
                rusqlite::params![r as i64 + 1, r as i64 + 1, start_ms],
            )?;
        }
        tx.commit()?;
        // Time-major, as a fleet produces it: every robot's sample of second s, then s + 1. The
        // rollups are summed with the ingest's own formula (`Rollup::add`) from the rows written.
        let mut minutes: HashMap<RollupKey, Rollup> = HashMap::new();
        let mut s = 0i64;
        while s < per_robot {
            let tx = conn.transaction()?;
            {
                let mut st = tx
                        .prepare("INSERT INTO telemetry VALUES (?, ?, ?, ?, 1000, 1267200, 0.5, ?, 2.5, 0.5, 0.49, 1.0, 1.0, ?, 84000.0, 'frontier', 'converged', ?, 0.49, ?, ?)")
                        ?;
                for _ in 0..(20_000 / self.robots.max(1)).max(1) {
                    if s >= per_robot {
                        break;
                    }
                    for r in 0..self.robots as i64 {
                        let e = 4.0 + (s % 17) as f64 * 0.1;
                        let row = Inserted {
                            robot_id: r + 1,
                            boot_id: r + 1,
                            seq: s.cast_unsigned(),
                            t_ms: start_ms + s * 1000,
                            period_ms: 1000,
                            energy_j: Some(e),
                            distance_m: 0.49,
                            throughput_mean: Some(1.0),
                            throughput_min: Some(1.0),
                            entropy_bits: Some(5.5 + (s % 400) as f64 * 0.005),
                            event_rate: Some(84_000.0),
                            controller: proto::params::ControllerKind::Frontier,
                            phase: proto::vocab::Phase::Converged,
                        };
                        st.execute(rusqlite::params![
                            row.robot_id,
                            row.boot_id,
                            super::seq_to_sql(row.seq),
                            row.t_ms,
                            1.5 + (s % 7) as f64 * 0.1,
                            row.entropy_bits,
                            row.energy_j,
                            e * s as f64,
                            0.49 * s as f64
                        ])?;
                        minutes.entry(RollupKey::minute_of(&row, "corners")).or_default().add(&row);
                    }
                    s += 1;
                }
            }
            tx.commit()?;
        }
        let (hours, days) = (hours_of(&minutes), days_of(&minutes));
        let tx = conn.transaction()?;
        for (table, key, rows) in
            [("rollup_minute", "minute", &minutes), ("rollup_hour", "hour", &hours), ("rollup_day", "day", &days)]
        {
            let marks = vec!["?"; 1 + ROLLUP_KEY.len() + ROLLUP_COLUMNS.len()].join(", ");
            let sql = format!(
                "INSERT INTO {table} ({key}, {}, {}) VALUES ({marks})",
                ROLLUP_KEY.join(", "),
                ROLLUP_COLUMNS.join(", ")
            );
            let mut st = tx.prepare(&sql)?;
            for (row_key, r) in rows {
                st.execute(rusqlite::params_from_iter(r.row(row_key)))?;
            }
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
