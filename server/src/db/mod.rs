//! The only code that holds SQL: the SQLite store of the fleet (sqlx, WAL, migrations at start).

pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod cumulative;
pub mod day_weights;
pub mod fleet_day;
pub mod overview;
pub mod queries;
pub mod report_read;
pub mod retention;
pub mod rollup;
pub mod set_aside;
pub mod snapshot;
pub mod writer;

use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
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
    #[error("database: {0}")]
    Write(#[from] rusqlite::Error),
    #[error("database task failed: {0}")]
    Task(String),
}

impl DbError {
    /// Whether the failure comes from the data written (a constraint, a type, a value too big),
    /// so retrying the same rows fails again, rather than from the database (busy, full, I/O).
    pub fn is_data_error(&self) -> bool {
        use rusqlite::ErrorCode as C;
        match self {
            DbError::Write(rusqlite::Error::SqliteFailure(e, _)) => {
                matches!(e.code, C::ConstraintViolation | C::TypeMismatch | C::TooBig)
            }
            DbError::Write(rusqlite::Error::ToSqlConversionFailure(_)) => true,
            _ => false,
        }
    }
}

/// A message the writer set aside, as stored.
#[derive(Debug, Clone, PartialEq, serde::Serialize, sqlx::FromRow)]
pub struct SetAside {
    pub id: i64,
    pub t_ms: i64,
    pub kind: String,
    pub robot: String,
    pub error: String,
}

/// The default database URL.
pub const DEFAULT_URL: &str = "sqlite://fleet.db?mode=rwc";

/// The pool over one SQLite file.
#[derive(Debug, Clone)]
pub struct Db {
    pool: SqlitePool,
    /// The file, for the ingest's own writing connection.
    path: std::path::PathBuf,
    /// Taken by this process's rusqlite writers (the ingest, pruning, a set-aside) for each of
    /// their transactions.
    writes: writer::WriteGate,
    /// The reports' own read-only connections.
    readers: report_read::ReadConns,
}

/// A sequence number as SQLite holds it: its 64 bits, as SQLite's signed integer. Every number a
/// robot can send is stored exactly; one of 2^63 or more reads below 0 in SQL (`seq_from_sql`
/// gives it back), and ordering by sequence puts those last (`ORDER BY seq < 0, seq`).
pub fn seq_to_sql(seq: u64) -> i64 {
    seq.cast_signed()
}

/// The sequence number a stored `seq` column holds.
pub fn seq_from_sql(stored: i64) -> u64 {
    stored.cast_unsigned()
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

/// The file a database URL names (`sqlite://PATH?...`).
pub fn path_of(url: &str) -> Result<std::path::PathBuf, DbError> {
    let options =
        SqliteConnectOptions::from_str(url).map_err(|source| DbError::Open { url: url.to_owned(), source })?;
    Ok(options.get_filename().to_owned())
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
        let path = options.get_filename().to_owned();
        let pool = SqlitePoolOptions::new().max_connections(4).connect_with(options).await.map_err(open_err)?;
        sqlx::migrate!("../migrations").run(&pool).await?;
        Ok(Db { pool, path, writes: writer::WriteGate::default(), readers: report_read::ReadConns::default() })
    }

    /// The gate this process's rusqlite writers take turns through.
    pub fn write_gate(&self) -> &writer::WriteGate {
        &self.writes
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

    /// A cheap readiness probe: the pool hands out a connection that answers.
    pub async fn ping(&self) -> Result<(), DbError> {
        sqlx::query("SELECT 1").execute(&self.pool).await?;
        Ok(())
    }

    /// How many messages were set aside, and the newest `limit` of them (without their payload).
    pub async fn set_aside(&self, limit: i64) -> Result<(i64, Vec<SetAside>), DbError> {
        let n = sqlx::query_scalar("SELECT COUNT(*) FROM ingest_set_aside").fetch_one(&self.pool).await?;
        let rows = sqlx::query_as("SELECT id, t_ms, kind, robot, error FROM ingest_set_aside ORDER BY id DESC LIMIT ?")
            .bind(limit)
            .fetch_all(&self.pool)
            .await?;
        Ok((n, rows))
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
             WHERE r.name = ? ORDER BY b.id, t.seq < 0, t.seq",
        )
        .bind(robot)
        .fetch_all(&self.pool)
        .await?)
    }

    /// The newest telemetry sample's time (`None`: there is none).
    pub async fn newest_sample_ms(&self) -> Result<Option<i64>, DbError> {
        Ok(sqlx::query_scalar("SELECT MAX(t_ms) FROM telemetry").fetch_one(&self.pool).await?)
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

/// A database file in a new temporary directory, migrated by the server's own code and closed:
/// for unit tests that then open it with rusqlite. The directory goes when the guard drops.
#[cfg(test)]
pub(crate) fn migrated_file(name: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join(name);
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime");
    rt.block_on(async {
        let db = Db::open(&format!("sqlite://{}?mode=rwc", path.display())).await.expect("db");
        db.close().await;
    });
    (dir, path)
}
