//! The ingest's own connection: one synchronous SQLite connection (rusqlite, statements prepared
//! once and cached) on the same file the pool reads, used only by the writer thread. WAL lets the
//! API's readers go on while it writes.
//!
//! Whether a sample counts in the rollups is what SQLite says: `INSERT OR IGNORE` changes one row
//! or none, and only the rows it stored are summed into the rollups, in the same transaction.

use super::checkpoint::Checkpointer;
use super::config::{AuditOutcome, AuditSource};
use super::rollup::{Inserted, ROLLUP_COLUMNS, ROLLUP_KEY, Rollup, RollupKey, days_of, hours_of};
use super::{Db, DbError};
use proto::vocab::EventKind;
use proto::wire::{EventMsg, ProbeMsg, Telemetry};
use rusqlite::{OptionalExtension, params};
use std::collections::HashMap;
use std::time::Duration;

/// Prepared statements kept per connection: the handful the writer uses and pruning's, with room
/// to spare.
const STATEMENT_CACHE: usize = 48;

/// Turns at writing, for the writers of one process. SQLite's own lock is polled: a writer that
/// finds it taken sleeps, up to 100 ms at a time, and one committing back to back can keep it for
/// seconds (pruning beside a busy ingest waited 4.9 s, and the ingest up to hundreds of ms after
/// each of pruning's transactions). Taken for every transaction (the ingest's batches and what it
/// writes for pruning, the checkpoints' second passes, `db prune`'s own connection), this hands
/// the turn over the moment it is free; SQLite's lock still guards against other processes.
#[derive(Debug, Clone, Default)]
pub struct WriteGate {
    turn: std::sync::Arc<std::sync::Mutex<()>>,
}

impl WriteGate {
    /// Waits for the turn; it is held until the guard drops.
    pub fn enter(&self) -> std::sync::MutexGuard<'_, ()> {
        // Nothing is kept under the lock: a writer that panicked left no state to distrust.
        self.turn.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// The writer's connection.
#[derive(Debug)]
pub struct WriteConn {
    conn: rusqlite::Connection,
    gate: WriteGate,
    rollup_sql: [String; 3],
    /// Held for its thread, which checkpoints what this connection commits.
    _checkpointer: Checkpointer,
}

/// A row to insert: robot id, boot id, the sample.
pub type NewRow<'a> = (i64, i64, &'a Telemetry);

impl WriteConn {
    /// Opens the writing connection on `db`'s file (already migrated by [`Db::open`]), with the
    /// same durability settings as the pool.
    pub fn open(db: &Db) -> Result<WriteConn, DbError> {
        let mut conn = rusqlite::Connection::open(&db.path)?;
        conn.busy_timeout(Duration::from_secs(5))?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "NORMAL")?;
        conn.pragma_update(None, "foreign_keys", "ON")?;
        conn.pragma_update(None, "cache_size", "-65536")?;
        conn.set_prepared_statement_cache_capacity(STATEMENT_CACHE);
        // In place of SQLite's autocheckpoint, which would copy the WAL inside this thread's commits.
        let checkpointer = Checkpointer::start(&db.path, db.write_gate().clone())?;
        checkpointer.hook(&mut conn)?;
        let columns = ROLLUP_COLUMNS.join(", ");
        let keys = ROLLUP_KEY.join(", ");
        let marks = vec!["?"; 1 + ROLLUP_KEY.len() + ROLLUP_COLUMNS.len()].join(", ");
        let updates = ROLLUP_COLUMNS.map(|c| format!("{c} = {c} + excluded.{c}")).join(", ");
        let sql = |table: &str, key: &str| {
            format!(
                "INSERT INTO {table} ({key}, {keys}, {columns}) VALUES ({marks}) \
                 ON CONFLICT ({key}, {keys}) DO UPDATE SET {updates}"
            )
        };
        Ok(WriteConn {
            conn,
            rollup_sql: [sql("rollup_minute", "minute"), sql("rollup_hour", "hour"), sql("rollup_day", "day")],
            gate: db.write_gate().clone(),
            _checkpointer: checkpointer,
        })
    }

    /// Lets the file grow to at most `bytes` (rounded down to whole pages) through this
    /// connection: past it SQLite answers "database or disk is full", as a full disk would.
    pub fn limit_size(&self, bytes: u64) -> Result<(), DbError> {
        let page: i64 = self.conn.query_row("PRAGMA page_size", [], |r| r.get(0))?;
        let pages = (bytes / page.max(1) as u64).max(1);
        self.conn.query_row(&format!("PRAGMA max_page_count = {pages}"), [], |_| Ok(()))?;
        Ok(())
    }

    /// Keeps a message the writer could not store (see [`DbError::is_data_error`]), in its own
    /// transaction.
    pub fn set_aside(&mut self, kind: &str, robot: &str, payload: &str, error: &str, t_ms: i64) -> Result<(), DbError> {
        let _turn = self.gate.enter();
        self.conn
            .prepare_cached("INSERT INTO ingest_set_aside (t_ms, kind, robot, payload, error) VALUES (?, ?, ?, ?, ?)")?
            .execute(params![t_ms, kind, robot, payload, error])?;
        Ok(())
    }

    /// Each robot's app, from its last info.
    pub fn robot_apps(&self) -> Result<HashMap<i64, String>, DbError> {
        let mut st = self.conn.prepare("SELECT id, app FROM robots WHERE app IS NOT NULL")?;
        let rows = st.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// Runs one statement of `sql` with `args` in a transaction of its own (pruning's, between
    /// the ingest's batches). Returns the rows it changed and how long the transaction took.
    pub fn execute_alone(
        &mut self,
        sql: &str,
        args: &[rusqlite::types::Value],
    ) -> Result<(usize, std::time::Duration), DbError> {
        let _turn = self.gate.enter();
        let started = std::time::Instant::now();
        let tx = self.conn.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
        let changed = tx.prepare_cached(sql)?.execute(rusqlite::params_from_iter(args))?;
        tx.commit()?;
        Ok((changed, started.elapsed()))
    }

    /// Starts a transaction (`BEGIN IMMEDIATE`: the writer is the only writer, and a reader never
    /// upgrades it).
    pub fn transaction(&mut self) -> Result<WriteTx<'_>, DbError> {
        let rollup_sql = &self.rollup_sql;
        let turn = self.gate.enter();
        let tx = self.conn.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
        Ok(WriteTx { tx, rollup_sql, _turn: turn })
    }
}

/// One batch's transaction. Dropped without [`WriteTx::commit`], nothing of it is stored.
#[derive(Debug)]
pub struct WriteTx<'c> {
    pub(super) tx: rusqlite::Transaction<'c>,
    /// The upserts of the minute, hour and day rollups.
    pub(super) rollup_sql: &'c [String; 3],
    /// This process's turn at writing, given back after the transaction ends (fields drop in
    /// order).
    _turn: std::sync::MutexGuard<'c, ()>,
}

impl WriteTx<'_> {
    /// The horizons pruning recorded: rows older than them are not taken again.
    pub fn horizons(&self) -> Result<super::retention::Horizons, DbError> {
        super::retention::horizons(&self.tx)
    }

    /// The id of robot `name`, created if new.
    pub fn robot_id(&self, name: &str) -> Result<i64, DbError> {
        self.tx
            .prepare_cached("INSERT INTO robots (name) VALUES (?) ON CONFLICT (name) DO NOTHING")?
            .execute([name])?;
        Ok(self.tx.prepare_cached("SELECT id FROM robots WHERE name = ?")?.query_row([name], |r| r.get(0))?)
    }

    /// The id of `boot` of robot `robot_id`, created if new, and the highest sequence stored for it.
    pub fn boot_id(&self, robot_id: i64, boot: &str, t_ms: i64) -> Result<(i64, Option<u64>), DbError> {
        self.tx
            .prepare_cached("INSERT INTO boots (robot_id, boot, first_ms) VALUES (?, ?, ?) ON CONFLICT DO NOTHING")?
            .execute(params![robot_id, boot, t_ms])?;
        let id: i64 = self
            .tx
            .prepare_cached("SELECT id FROM boots WHERE robot_id = ? AND boot = ?")?
            .query_row(params![robot_id, boot], |r| r.get(0))?;
        // The highest as u64: a stored value below 0 is a number of 2^63 or more (see
        // `super::seq_to_sql`), so it is looked for first. Each is one seek of the key's index.
        let mut max = None;
        for half in ["seq < 0", "seq >= 0"] {
            let sql = format!("SELECT MAX(seq) FROM telemetry WHERE robot_id = ? AND boot_id = ? AND {half}");
            let found: Option<i64> =
                self.tx.prepare_cached(&sql)?.query_row(params![robot_id, id], |r| r.get(0)).optional()?.flatten();
            if let Some(v) = found {
                max = Some(super::seq_from_sql(v));
                break;
            }
        }
        Ok((id, max))
    }

    /// Inserts telemetry rows, ignoring ones already stored, and adds exactly the rows stored to
    /// the rollups under their robot's app (`app_of`). Returns the rows stored.
    pub fn insert_telemetry(
        &self,
        rows: &[NewRow<'_>],
        app_of: impl Fn(i64) -> String,
    ) -> Result<Vec<Inserted>, DbError> {
        let mut st = self.tx.prepare_cached(
            "INSERT OR IGNORE INTO telemetry (robot_id, boot_id, seq, t_ms, period_ms, freq_khz, speed_target_mps, \
             cpu_w, motor_w, base_w, speed_mps, throughput_mean, throughput_min, entropy_bits, event_rate, controller, \
             phase, energy_j, distance_m, energy_total_j, distance_total_m) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )?;
        let mut inserted = Vec::with_capacity(rows.len());
        for &(robot_id, boot_id, t) in rows {
            let changed = st.execute(params![
                robot_id,
                boot_id,
                super::seq_to_sql(t.seq),
                t.t_ms,
                i64::from(t.period_ms),
                i64::from(t.freq_khz),
                t.speed_target_mps,
                t.cpu_w,
                t.motor_w,
                t.base_w,
                t.speed_mps,
                t.throughput_mean,
                t.throughput_min,
                t.entropy_bits,
                t.event_rate,
                t.controller.as_str(),
                t.phase.as_str(),
                t.energy_j,
                t.distance_m,
                t.energy_total_j,
                t.distance_total_m,
            ])?;
            // One row changed: SQLite stored this sample; none: the key was already there.
            if changed == 1 {
                inserted.push(Inserted {
                    robot_id,
                    boot_id,
                    seq: t.seq,
                    t_ms: t.t_ms,
                    period_ms: i64::from(t.period_ms),
                    energy_j: t.energy_j,
                    distance_m: t.distance_m,
                    throughput_mean: t.throughput_mean,
                    throughput_min: t.throughput_min,
                    entropy_bits: t.entropy_bits,
                    event_rate: t.event_rate,
                    controller: t.controller,
                    phase: t.phase,
                });
            }
        }
        let mut minutes: HashMap<RollupKey, Rollup> = HashMap::new();
        let mut apps: HashMap<i64, String> = HashMap::new();
        for row in &inserted {
            let app = apps.entry(row.robot_id).or_insert_with(|| app_of(row.robot_id)).clone();
            minutes.entry(RollupKey::minute_of(row, &app)).or_default().add(row);
        }
        self.upsert_rollups(&minutes)?;
        Ok(inserted)
    }

    /// Adds sums to the per-minute rollups, key -> sums, to the hourly and daily ones, to the
    /// fleet's day sums, the cumulative rollups and the day weights.
    fn upsert_rollups(&self, minutes: &HashMap<RollupKey, Rollup>) -> Result<(), DbError> {
        let (hours, days) = (hours_of(minutes), days_of(minutes));
        for (sql, rows) in self.rollup_sql.iter().zip([minutes, &hours, &days]) {
            let mut st = self.tx.prepare_cached(sql)?;
            for (key, r) in rows {
                st.execute(rusqlite::params_from_iter(r.row(key)))?;
            }
        }
        super::fleet_day::add(&self.tx, &days)?;
        super::cumulative::add(&self.tx, minutes)?;
        super::day_weights::add(&self.tx, &days)
    }

    /// Inserts one probe (a recovered duplicate is ignored) and adds a stored one that measured
    /// its cell's cost to the probe rollups.
    pub fn insert_probe(&self, robot_id: i64, boot_id: i64, p: &ProbeMsg) -> Result<(), DbError> {
        let stored = self
            .tx
            .prepare_cached(
                "INSERT OR IGNORE INTO probes (robot_id, boot_id, seq, t_ms, app, freq_khz, speed_mps, entropy_bits, \
                 j_per_m, throughput, feasible, accepted) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            )?
            .execute(params![
                robot_id,
                boot_id,
                super::seq_to_sql(p.seq),
                p.t_ms,
                p.app,
                i64::from(p.freq_khz),
                p.speed_mps,
                p.entropy_bits,
                p.j_per_m,
                p.throughput,
                p.feasible,
                p.accepted
            ])?;
        if let (1, Some(h), Some(j), Some(thr)) = (stored, p.entropy_bits, p.j_per_m, p.throughput) {
            self.tx
                .prepare_cached(
                    "INSERT INTO probe_cells (robot_id, app, freq_khz, speed_mps, environment, probes, j_per_m_sum, \
                     throughput_sum) VALUES (?, ?, ?, ?, ?, 1, ?, ?) ON CONFLICT DO UPDATE SET \
                     probes = probes + 1, j_per_m_sum = j_per_m_sum + excluded.j_per_m_sum, \
                     throughput_sum = throughput_sum + excluded.throughput_sum",
                )?
                .execute(params![
                    robot_id,
                    p.app,
                    i64::from(p.freq_khz),
                    p.speed_mps,
                    super::rollup::Environment::of(Some(h)).as_str(),
                    j,
                    thr
                ])?;
        }
        Ok(())
    }

    /// Inserts one event (a recovered duplicate is ignored); a change the robot applied is also
    /// its audit row, once, in the same transaction: the one path by which `applied` rows are
    /// written.
    pub fn insert_event(&self, robot_id: i64, boot_id: i64, e: &EventMsg) -> Result<(), DbError> {
        let inserted = self
            .tx
            .prepare_cached(
                "INSERT OR IGNORE INTO events (robot_id, boot_id, seq, t_ms, kind, detail) VALUES (?, ?, ?, ?, ?, ?)",
            )?
            .execute(params![robot_id, boot_id, super::seq_to_sql(e.seq), e.t_ms, e.kind.as_str(), e.detail])?;
        let applies = matches!(e.kind, EventKind::ConfigApplied | EventKind::SurveyStarted);
        if let (1, Some(change), true) = (inserted, &e.change, applies) {
            let json = |c| serde_json::to_string(c).unwrap_or_default();
            self.tx
                .prepare_cached(
                    "INSERT INTO config_audit (robot_id, t_ms, actor, old, new, outcome, detail, source, claimed_actor) \
                     VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                )?
                .execute(params![
                    robot_id,
                    e.t_ms,
                    // The robot the bus authenticated: its key is the only one its identity may
                    // publish on (the decoder checked the message names the key's robot).
                    e.robot,
                    json(&change.old),
                    json(&change.new),
                    AuditOutcome::Applied.as_str(),
                    format!("{} (event {} of boot {})", e.kind.as_str(), e.seq, e.boot),
                    AuditSource::Robot.as_str(),
                    change.actor,
                ])?;
        }
        Ok(())
    }

    /// Records a robot's info message and what it says about the robot. Its configuration is
    /// now the robot's newest report, so what it confirmed to a push before gives way to it.
    pub fn set_info(&self, robot_id: i64, json: &str, app: &str, profile: &str) -> Result<(), DbError> {
        self.tx
            .prepare_cached("UPDATE robots SET info_json = ?, app = ?, profile = ? WHERE id = ?")?
            .execute(params![json, app, profile, robot_id])?;
        self.tx
            .prepare_cached("UPDATE desired_config SET confirmed = NULL, confirmed_boot = NULL WHERE robot_id = ?")?
            .execute(params![robot_id])?;
        Ok(())
    }

    /// Records a liveliness transition.
    pub fn set_presence(&self, robot_id: i64, online: bool, t_ms: i64) -> Result<(), DbError> {
        self.tx
            .prepare_cached("UPDATE robots SET online = ?, last_seen_ms = ? WHERE id = ?")?
            .execute(params![online, t_ms, robot_id])?;
        self.tx
            .prepare_cached("INSERT INTO presence (robot_id, t_ms, online) VALUES (?, ?, ?)")?
            .execute(params![robot_id, t_ms, online])?;
        Ok(())
    }

    /// Moves robots' last-seen times forward: `(robot_id, t_ms)` pairs.
    pub fn touch(&self, seen: &[(i64, i64)]) -> Result<(), DbError> {
        let mut st = self.tx.prepare_cached(
            "UPDATE robots SET last_seen_ms = ?2 WHERE id = ?1 AND (last_seen_ms IS NULL OR last_seen_ms < ?2)",
        )?;
        for (id, t) in seen {
            st.execute(params![id, t])?;
        }
        Ok(())
    }

    /// Commits the batch.
    pub fn commit(self) -> Result<(), DbError> {
        Ok(self.tx.commit()?)
    }
}
