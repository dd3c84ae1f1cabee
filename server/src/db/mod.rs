//! The only code that holds SQL: the SQLite store of the fleet (sqlx, WAL, migrations at start).

pub mod bench;
pub mod config;
pub mod queries;
pub mod rollup;

use proto::wire::{EventMsg, ProbeMsg};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{QueryBuilder, Sqlite, SqliteConnection, SqlitePool};
use std::str::FromStr;
use std::time::Duration;

/// A database failure.
#[derive(Debug, thiserror::Error)]
pub enum DbError {
    #[error("cannot open database {url}: {source}")]
    Open { url: String, source: sqlx::Error },
    #[error("cannot migrate the database: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("database: {0}")]
    Sql(#[from] sqlx::Error),
}

/// The default database URL.
pub const DEFAULT_URL: &str = "sqlite://fleet.db?mode=rwc";

/// The pool over one SQLite file.
#[derive(Debug, Clone)]
pub struct Db {
    pool: SqlitePool,
}

/// A telemetry row as stored.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct TelemetryRow {
    pub robot: String,
    pub boot: String,
    pub seq: i64,
    pub t_ms: i64,
    pub freq_khz: i64,
    pub speed_target_mps: f64,
    pub cpu_w: Option<f64>,
    pub motor_w: Option<f64>,
    pub speed_mps: Option<f64>,
    pub throughput_mean: Option<f64>,
    pub throughput_min: Option<f64>,
    pub entropy_bits: Option<f64>,
    pub controller: String,
    pub phase: String,
    pub energy_j: Option<f64>,
    pub distance_m: f64,
    pub energy_total_j: f64,
}

impl Db {
    /// Opens (creating if the URL allows) and migrates the database; WAL, NORMAL sync, busy timeout.
    pub async fn open(url: &str) -> Result<Db, DbError> {
        let open_err = |source| DbError::Open { url: url.to_owned(), source };
        let options = SqliteConnectOptions::from_str(url)
            .map_err(open_err)?
            .journal_mode(SqliteJournalMode::Wal)
            // WAL + NORMAL: a committed transaction survives a process crash (the WAL is written
            // before commit returns); only an OS crash or power cut can lose the last commits.
            .synchronous(SqliteSynchronous::Normal)
            .busy_timeout(Duration::from_secs(5))
            .foreign_keys(true)
            .pragma("cache_size", "-65536")
            .pragma("temp_store", "memory");
        let pool = SqlitePoolOptions::new().max_connections(4).connect_with(options).await.map_err(open_err)?;
        sqlx::migrate!("../migrations").run(&pool).await?;
        Ok(Db { pool })
    }

    /// The connection pool (readers use it directly).
    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    /// Closes every connection.
    pub async fn close(&self) {
        self.pool.close().await;
    }

    /// `PRAGMA integrity_check`: "ok" for a sound file.
    pub async fn integrity_check(&self) -> Result<String, DbError> {
        Ok(sqlx::query_scalar("PRAGMA integrity_check").fetch_one(&self.pool).await?)
    }

    /// Every robot marked offline (at start: liveliness will say who is back).
    pub async fn mark_all_offline(&self) -> Result<(), DbError> {
        sqlx::query("UPDATE robots SET online = 0").execute(&self.pool).await?;
        Ok(())
    }

    /// One robot's telemetry in sequence order (all boots, oldest boot first).
    pub async fn telemetry_of(&self, robot: &str) -> Result<Vec<TelemetryRow>, DbError> {
        Ok(sqlx::query_as(
            "SELECT r.name AS robot, b.boot, t.seq, t.t_ms, t.freq_khz, t.speed_target_mps, t.cpu_w, t.motor_w, \
             t.speed_mps, t.throughput_mean, t.throughput_min, t.entropy_bits, t.controller, t.phase, t.energy_j, t.distance_m, \
             t.energy_total_j \
             FROM telemetry t JOIN robots r ON r.id = t.robot_id JOIN boots b ON b.id = t.boot_id \
             WHERE r.name = ? ORDER BY b.id, t.seq",
        )
        .bind(robot)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Number of telemetry rows.
    pub async fn telemetry_count(&self) -> Result<i64, DbError> {
        Ok(sqlx::query_scalar("SELECT COUNT(*) FROM telemetry").fetch_one(&self.pool).await?)
    }

    /// Event kinds of one robot, oldest first.
    pub async fn event_kinds_of(&self, robot: &str) -> Result<Vec<(String, String)>, DbError> {
        Ok(sqlx::query_as(
            "SELECT e.kind, e.detail FROM events e JOIN robots r ON r.id = e.robot_id WHERE r.name = ? ORDER BY e.id",
        )
        .bind(robot)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Samples, energy and distance summed over one robot's stored telemetry rows (what a report
    /// over all time must equal).
    pub async fn row_sums(&self, robot: &str) -> Result<(i64, f64, f64), DbError> {
        let (n, e, d): (i64, Option<f64>, Option<f64>) = sqlx::query_as(
            "SELECT COUNT(*), SUM(t.energy_j), SUM(t.distance_m) FROM telemetry t JOIN robots r ON r.id = t.robot_id \
             WHERE r.name = ?",
        )
        .bind(robot)
        .fetch_one(&self.pool)
        .await?;
        Ok((n, e.unwrap_or(0.0), d.unwrap_or(0.0)))
    }

    /// Number of probes of one robot.
    pub async fn probe_count_of(&self, robot: &str) -> Result<i64, DbError> {
        Ok(sqlx::query_scalar("SELECT COUNT(*) FROM probes p JOIN robots r ON r.id = p.robot_id WHERE r.name = ?")
            .bind(robot)
            .fetch_one(&self.pool)
            .await?)
    }
}

/// Writes of the ingest task, on one connection inside one transaction.
#[derive(Debug)]
pub struct Writer<'c> {
    pub conn: &'c mut SqliteConnection,
}

impl Writer<'_> {
    /// The id of robot `name`, created if new.
    pub async fn robot_id(&mut self, name: &str) -> Result<i64, DbError> {
        sqlx::query("INSERT INTO robots (name) VALUES (?) ON CONFLICT (name) DO NOTHING")
            .bind(name)
            .execute(&mut *self.conn)
            .await?;
        Ok(sqlx::query_scalar("SELECT id FROM robots WHERE name = ?").bind(name).fetch_one(&mut *self.conn).await?)
    }

    /// The id of `boot` of robot `robot_id`, created if new, and the highest sequence stored for it.
    pub async fn boot_id(&mut self, robot_id: i64, boot: &str, t_ms: i64) -> Result<(i64, Option<i64>), DbError> {
        sqlx::query("INSERT INTO boots (robot_id, boot, first_ms) VALUES (?, ?, ?) ON CONFLICT DO NOTHING")
            .bind(robot_id)
            .bind(boot)
            .bind(t_ms)
            .execute(&mut *self.conn)
            .await?;
        let id: i64 = sqlx::query_scalar("SELECT id FROM boots WHERE robot_id = ? AND boot = ?")
            .bind(robot_id)
            .bind(boot)
            .fetch_one(&mut *self.conn)
            .await?;
        let max: Option<i64> = sqlx::query_scalar("SELECT MAX(seq) FROM telemetry WHERE robot_id = ? AND boot_id = ?")
            .bind(robot_id)
            .bind(id)
            .fetch_one(&mut *self.conn)
            .await?;
        Ok((id, max))
    }

    /// Inserts one probe.
    pub async fn insert_probe(&mut self, robot_id: i64, boot_id: i64, p: &ProbeMsg) -> Result<(), DbError> {
        sqlx::query(
            "INSERT OR IGNORE INTO probes (robot_id, boot_id, seq, t_ms, app, freq_khz, speed_mps, entropy_bits, \
             j_per_m, throughput, feasible, accepted) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(robot_id)
        .bind(boot_id)
        .bind(p.seq as i64)
        .bind(p.t_ms)
        .bind(&p.app)
        .bind(i64::from(p.freq_khz))
        .bind(p.speed_mps)
        .bind(p.entropy_bits)
        .bind(p.j_per_m)
        .bind(p.throughput)
        .bind(p.feasible)
        .bind(p.accepted)
        .execute(&mut *self.conn)
        .await?;
        Ok(())
    }

    /// Inserts one event.
    pub async fn insert_event(&mut self, robot_id: i64, boot_id: i64, e: &EventMsg) -> Result<(), DbError> {
        sqlx::query(
            "INSERT OR IGNORE INTO events (robot_id, boot_id, seq, t_ms, kind, detail) VALUES (?, ?, ?, ?, ?, ?)",
        )
        .bind(robot_id)
        .bind(boot_id)
        .bind(e.seq as i64)
        .bind(e.t_ms)
        .bind(e.kind.as_str())
        .bind(&e.detail)
        .execute(&mut *self.conn)
        .await?;
        Ok(())
    }

    /// Records a robot's info message and what it says about the robot.
    pub async fn set_info(&mut self, robot_id: i64, json: &str, app: &str, profile: &str) -> Result<(), DbError> {
        sqlx::query("UPDATE robots SET info_json = ?, app = ?, profile = ? WHERE id = ?")
            .bind(json)
            .bind(app)
            .bind(profile)
            .bind(robot_id)
            .execute(&mut *self.conn)
            .await?;
        Ok(())
    }

    /// Records a liveliness transition.
    pub async fn set_presence(&mut self, robot_id: i64, online: bool, t_ms: i64) -> Result<(), DbError> {
        sqlx::query("UPDATE robots SET online = ?, last_seen_ms = ? WHERE id = ?")
            .bind(online)
            .bind(t_ms)
            .bind(robot_id)
            .execute(&mut *self.conn)
            .await?;
        sqlx::query("INSERT INTO presence (robot_id, t_ms, online) VALUES (?, ?, ?)")
            .bind(robot_id)
            .bind(t_ms)
            .bind(online)
            .execute(&mut *self.conn)
            .await?;
        Ok(())
    }

    /// Moves robots' last-seen times forward: `(robot_id, t_ms)` pairs, one statement per 10,000.
    pub async fn touch(&mut self, seen: &[(i64, i64)]) -> Result<(), DbError> {
        for chunk in seen.chunks(10_000) {
            let mut qb: QueryBuilder<Sqlite> = QueryBuilder::new("WITH v(id, t) AS (");
            qb.push_values(chunk, |mut b, (id, t)| {
                b.push_bind(*id).push_bind(*t);
            });
            qb.push(
                ") UPDATE robots SET last_seen_ms = MAX(COALESCE(last_seen_ms, 0), v.t) FROM v WHERE robots.id = v.id",
            );
            qb.build().execute(&mut *self.conn).await?;
        }
        Ok(())
    }
}

impl Db {
    /// Each robot's app, from its last info.
    pub async fn robot_apps(&self) -> Result<std::collections::HashMap<i64, String>, DbError> {
        let rows: Vec<(i64, Option<String>)> =
            sqlx::query_as("SELECT id, app FROM robots").fetch_all(&self.pool).await?;
        Ok(rows.into_iter().filter_map(|(id, app)| app.map(|a| (id, a))).collect())
    }
}
