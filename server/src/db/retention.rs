//! Retention and backup. Raw rows older than what the fleet keeps are deleted in small
//! transactions, paced, and written by the ingest's own writer between its batches when `serve`
//! runs (see [`Writes`]); the rollups
//! (what reports read) and the configuration audit are kept for ever, so a report over a pruned
//! period is the report it was. Each family's horizon is recorded (`pruned`): the writer refuses
//! rows older than it, and a telemetry series before it is read from the rollups. A backup is
//! `VACUUM INTO` a temporary file beside the target, checked, then renamed over it.

use super::DbError;
use super::writer::{WriteConn, WriteGate};
use rusqlite::OptionalExtension;
use rusqlite::types::Value;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A day in ms.
const DAY_MS: i64 = 86_400_000;

/// Rows one pruning transaction deletes at first; then as many as take about [`CHUNK_TIME`]
/// (halved after a longer one, doubled after one under a quarter of it), within
/// [`CHUNK_ROWS_LEAST`] and [`CHUNK_ROWS`].
pub const CHUNK_ROWS: i64 = 500;
const CHUNK_ROWS_LEAST: i64 = 25;

/// What one pruning transaction aims to take: the ingest's writer waits at most about this for
/// its turn (a transaction of 500 rows took up to 294 ms beside 1,000 robots at 10 Hz).
pub const CHUNK_TIME: Duration = Duration::from_millis(20);

/// The least pause between two pruning transactions; each pause is also at least twice as long
/// as the transaction before it, so pruning holds the file at most a third of the time.
pub const MIN_PAUSE: Duration = Duration::from_millis(10);

/// How long one pruning transaction waits for the lock (its busy timeout) before it pauses and
/// tries again, and how long it tries before pruning fails.
const BUSY_FOR: Duration = Duration::from_secs(5);
const GIVE_UP: Duration = Duration::from_secs(600);

/// How long a family of rows is kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Keep {
    Days(u32),
    Forever,
}

impl Keep {
    /// The oldest time kept at `now_ms` (`None`: everything is).
    pub fn cutoff(self, now_ms: i64) -> Option<i64> {
        match self {
            Keep::Days(d) => Some(now_ms - i64::from(d) * DAY_MS),
            Keep::Forever => None,
        }
    }
}

impl FromStr for Keep {
    type Err = String;

    fn from_str(s: &str) -> Result<Keep, String> {
        if s == "forever" {
            return Ok(Keep::Forever);
        }
        match s.parse::<u32>() {
            Ok(d) if (1..=36_500).contains(&d) => Ok(Keep::Days(d)),
            _ => Err(format!("expected a number of days from 1 to 36500, or `forever`, got {s:?}")),
        }
    }
}

impl std::fmt::Display for Keep {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Keep::Days(d) => write!(f, "{d}"),
            Keep::Forever => f.write_str("forever"),
        }
    }
}

/// What the fleet keeps of its raw rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Retention {
    /// Telemetry rows.
    pub raw: Keep,
    /// Probes, events, presence transitions and the messages the ingest set aside.
    pub events: Keep,
}

impl Default for Retention {
    fn default() -> Self {
        Retention { raw: Keep::Days(14), events: Keep::Days(90) }
    }
}

impl Retention {
    /// Refuses a retention shorter than the oldest message the ingest takes (`max_age`): a robot's
    /// cache replayed after its rows were pruned would be stored, and summed, a second time.
    pub fn check(&self, max_age: Duration) -> Result<(), String> {
        let age_ms = max_age.as_millis().min(i64::MAX as u128) as i64;
        for (flag, keep) in [("--retain-raw", self.raw), ("--retain-events", self.events)] {
            if let Keep::Days(d) = keep
                && i64::from(d) * DAY_MS <= age_ms
            {
                return Err(format!(
                    "{flag} {d} days must be longer than the oldest message the ingest takes ({} s, \
                     --max-sample-age-s): a replayed message older than what is kept would be stored twice",
                    max_age.as_secs()
                ));
            }
        }
        Ok(())
    }
}

/// What one pruning pass deleted, and how it held the file.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Pruned {
    pub telemetry: u64,
    pub probes: u64,
    pub events: u64,
    pub presence: u64,
    pub set_aside: u64,
    /// Pruning transactions, and the longest of them.
    pub transactions: u64,
    pub longest_transaction_ms: f64,
    /// Times a transaction found the database locked past its busy timeout (a writer of another
    /// process: this one's take turns) and was tried again after a pause.
    pub busy_retries: u64,
    /// Times a transaction waited for the ingest's queue to drain first.
    pub yielded: u64,
    pub seconds: f64,
}

/// The horizons recorded: (telemetry, events) — rows older than them may have been pruned.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Horizons {
    pub telemetry: Option<i64>,
    pub events: Option<i64>,
}

/// The horizons' table, as read by either connection.
const HORIZONS: &str = "SELECT what, before_ms FROM pruned";

impl Horizons {
    /// The horizons of the `pruned` table's rows (`what`, `before_ms`).
    fn of(rows: impl IntoIterator<Item = (String, i64)>) -> Horizons {
        let mut h = Horizons::default();
        for (what, t) in rows {
            match what.as_str() {
                "telemetry" => h.telemetry = Some(t),
                _ => h.events = Some(t),
            }
        }
        h
    }
}

/// Reads the horizons through `conn`.
pub fn horizons(conn: &rusqlite::Connection) -> Result<Horizons, DbError> {
    let mut st = conn.prepare_cached(HORIZONS)?;
    let rows = st.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?.collect::<Result<Vec<_>, _>>()?;
    Ok(Horizons::of(rows))
}

fn open(path: &Path) -> Result<rusqlite::Connection, DbError> {
    let conn = rusqlite::Connection::open(path)?;
    conn.busy_timeout(BUSY_FOR)?;
    Ok(conn)
}

/// Which connection writes what pruning deletes.
#[derive(Debug, Clone)]
pub enum Writes {
    /// Pruning's own, in turns of the gate: no ingest writes in this process (`db prune`).
    Own(WriteGate),
    /// The ingest's writer, between its batches, after its queue drained (see
    /// [`crate::ingest::Ingest::prune_writes`]). Another connection's commit empties the writer's
    /// page cache (SQLite drops it when the WAL changed under it), and pruning on its own
    /// connection committed about 45 times a second beside the ingest.
    Ingest(flume::Sender<PruneWrite>),
}

/// One statement of pruning, handed to the ingest's writer.
#[derive(Debug)]
pub struct PruneWrite {
    sql: Arc<str>,
    args: Vec<Value>,
    asked: Instant,
    /// Whether the writer held it back for its queue.
    deferred: bool,
    reply: flume::Sender<Result<Written, DbError>>,
}

/// What one statement of pruning changed, and how long its transaction took.
#[derive(Debug, Clone, Copy)]
pub struct Written {
    rows: usize,
    took: Duration,
    deferred: bool,
}

impl PruneWrite {
    /// How long it has waited for the writer.
    pub fn waited(&self) -> Duration {
        self.asked.elapsed()
    }

    /// Notes that the writer held it back for the ingest's queue.
    pub fn defer(&mut self) {
        self.deferred = true;
    }

    /// Writes it through `conn`, in a transaction of its own, and answers pruning.
    pub fn write(self, conn: &mut WriteConn) {
        let done = conn.execute_alone(&self.sql, &self.args);
        if let Ok((rows, took)) = &done {
            tracing::debug!(
                rows,
                ms = took.as_secs_f64() * 1000.0,
                waited_ms = self.waited().as_millis() as u64,
                "pruning's write"
            );
        }
        let _ = self.reply.send(done.map(|(rows, took)| Written { rows, took, deferred: self.deferred }));
    }
}

/// Where pruning writes, with its statements: its own connection or the ingest writer's.
enum Writer<'c> {
    Own { conn: &'c rusqlite::Connection, gate: WriteGate },
    Ingest(flume::Sender<PruneWrite>),
}

impl Writer<'_> {
    fn write(&mut self, sql: &Arc<str>, args: &[Value]) -> Result<Written, DbError> {
        match self {
            Writer::Own { conn, gate } => {
                let _turn = gate.enter();
                let started = Instant::now();
                let rows = conn.prepare_cached(sql)?.execute(rusqlite::params_from_iter(args))?;
                Ok(Written { rows, took: started.elapsed(), deferred: false })
            }
            Writer::Ingest(lane) => {
                let (reply, answer) = flume::bounded(1);
                let write =
                    PruneWrite { sql: sql.clone(), args: args.to_vec(), asked: Instant::now(), deferred: false, reply };
                let stopped = || DbError::Task("the ingest's writer stopped while pruning".into());
                lane.send(write).map_err(|_| stopped())?;
                answer.recv().map_err(|_| stopped())?
            }
        }
    }
}

/// Deletes what `retention` no longer keeps at `now_ms` from the database at `path` (migrated),
/// written by `writes`. Each robot keeps its newest sample whatever its age (the overview shows a
/// silent robot's last state). The horizon is recorded first, so the writer refuses older rows
/// from then on. What is deleted is looked for on pruning's own connection, which only reads
/// when the ingest's writer writes.
pub fn prune(path: &Path, writes: Writes, now_ms: i64, retention: &Retention) -> Result<Pruned, DbError> {
    use rusqlite::types::Value::Integer;
    let started = Instant::now();
    let mut conn = open(path)?;
    // Its own commits' checkpoints off its thread too: pruning never holds the turn through a copy.
    let _checkpointer = match &writes {
        Writes::Own(gate) => {
            let checkpointer = super::checkpoint::Checkpointer::start(path, gate.clone())?;
            checkpointer.hook(&mut conn)?;
            Some(checkpointer)
        }
        Writes::Ingest(_) => None,
    };
    let mut writer = match writes {
        Writes::Own(gate) => Writer::Own { conn: &conn, gate },
        Writes::Ingest(lane) => Writer::Ingest(lane),
    };
    let mut out = Pruned::default();
    let robots: Vec<i64> = {
        let mut st = conn.prepare("SELECT id FROM robots ORDER BY id")?;
        st.query_map([], |r| r.get(0))?.collect::<Result<_, _>>()?
    };
    let per_robot = |cut: i64| robots.iter().map(|&id| vec![Integer(id), Integer(cut), Integer(CHUNK_ROWS)]).collect();
    if let Some(cut) = retention.raw.cutoff(now_ms) {
        record_horizon(&mut writer, "telemetry", cut)?;
        let oldest = "SELECT robot_id, boot_id, seq FROM telemetry WHERE robot_id = ?1 AND t_ms < ?2 \
                      AND t_ms < (SELECT MAX(t_ms) FROM telemetry WHERE robot_id = ?1) ORDER BY t_ms LIMIT ?3";
        out.telemetry =
            chunked(&conn, &mut writer, &mut out, ("telemetry", "(robot_id, boot_id, seq)"), oldest, per_robot(cut))?;
    }
    if let Some(cut) = retention.events.cutoff(now_ms) {
        record_horizon(&mut writer, "events", cut)?;
        for table in ["probes", "events", "presence"] {
            let oldest = format!("SELECT id FROM {table} WHERE robot_id = ?1 AND t_ms < ?2 ORDER BY t_ms LIMIT ?3");
            let n = chunked(&conn, &mut writer, &mut out, (table, "id"), &oldest, per_robot(cut))?;
            match table {
                "probes" => out.probes = n,
                "events" => out.events = n,
                _ => out.presence = n,
            }
        }
        let oldest = "SELECT id FROM ingest_set_aside WHERE t_ms < ?1 ORDER BY t_ms LIMIT ?2";
        let args = vec![vec![Integer(cut), Integer(CHUNK_ROWS)]];
        out.set_aside = chunked(&conn, &mut writer, &mut out, ("ingest_set_aside", "id"), oldest, args)?;
    }
    out.seconds = started.elapsed().as_secs_f64();
    Ok(out)
}

/// Deletes from `table` the rows whose `key` the select `oldest` finds (at most its last argument,
/// set to the chunk's rows: see [`CHUNK_ROWS`]),
/// with each of `args`, until it finds none: one transaction each, then a pause twice as long as
/// it took (at least [`MIN_PAUSE`]). Whether there is anything to delete is read first, on
/// pruning's connection: most robots of an hourly pass have one chunk or none. Returns the rows
/// deleted.
fn chunked(
    conn: &rusqlite::Connection,
    writer: &mut Writer<'_>,
    out: &mut Pruned,
    (table, key): (&str, &str),
    oldest: &str,
    args: Vec<Vec<Value>>,
) -> Result<u64, DbError> {
    let mut any = conn.prepare(&format!("SELECT EXISTS ({oldest})"))?;
    let delete: Arc<str> = format!("DELETE FROM {table} WHERE {key} IN ({oldest})").into();
    let mut total = 0u64;
    let mut rows = CHUNK_ROWS;
    for mut a in args {
        while any.query_row(rusqlite::params_from_iter(a.iter()), |r| r.get::<_, bool>(0))? {
            // The limit is each select's last argument.
            if let Some(limit) = a.last_mut() {
                *limit = Value::Integer(rows);
            }
            let waiting = Instant::now();
            let written = loop {
                match writer.write(&delete, &a) {
                    // Another process's writer (SQLite's lock is not fair) can hold the lock
                    // through the busy timeout: pruning waits its turn rather than give up.
                    Err(DbError::Write(rusqlite::Error::SqliteFailure(e, _)))
                        if e.code == rusqlite::ErrorCode::DatabaseBusy && waiting.elapsed() < GIVE_UP =>
                    {
                        out.busy_retries += 1;
                        std::thread::sleep(MIN_PAUSE);
                    }
                    done => break done?,
                }
            };
            let (n, took) = (written.rows, written.took);
            out.transactions += 1;
            out.yielded += u64::from(written.deferred);
            out.longest_transaction_ms = out.longest_transaction_ms.max(took.as_secs_f64() * 1000.0);
            total += n as u64;
            rows = match took {
                t if t > CHUNK_TIME => (rows / 2).max(CHUNK_ROWS_LEAST),
                t if t < CHUNK_TIME / 4 => (rows * 2).min(CHUNK_ROWS),
                _ => rows,
            };
            std::thread::sleep((took * 2).max(MIN_PAUSE));
            if n == 0 {
                break;
            }
        }
    }
    Ok(total)
}

/// Moves `what`'s horizon forward to `before_ms` (never back).
fn record_horizon(writer: &mut Writer<'_>, what: &str, before_ms: i64) -> Result<(), DbError> {
    let sql: Arc<str> = "INSERT INTO pruned (what, before_ms) VALUES (?, ?) \
                         ON CONFLICT (what) DO UPDATE SET before_ms = MAX(before_ms, excluded.before_ms)"
        .into();
    writer.write(&sql, &[Value::Text(what.into()), Value::Integer(before_ms)])?;
    Ok(())
}

/// What a backup holds.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Backup {
    pub file: PathBuf,
    pub bytes: u64,
    pub telemetry_rows: i64,
    pub robots: i64,
    pub seconds: f64,
}

/// Why a backup was not made.
#[derive(Debug, thiserror::Error)]
pub enum BackupError {
    #[error("{0}")]
    Db(#[from] DbError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("the copy failed its integrity check ({0}); the previous backup, if any, is untouched")]
    Corrupt(String),
}

/// Copies the database at `path` to `to` while it is in use: `VACUUM INTO` reads one snapshot,
/// so the copy holds every row committed before it began, compacted. The copy is written beside
/// `to`, passes `integrity_check`, is synced, then renamed over `to`: a failed backup leaves the
/// previous one whole.
pub fn backup(path: &Path, to: &Path) -> Result<Backup, BackupError> {
    let started = Instant::now();
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| BackupError::Io { path, source }
    };
    let name = to.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "backup".into());
    let dir = match to.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
        _ => PathBuf::from("."),
    };
    let tmp = dir.join(format!(".{name}.{}.partial", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    let result = (|| {
        let conn = open(path).map_err(BackupError::Db)?;
        let target = tmp.to_str().ok_or_else(|| BackupError::Io {
            path: tmp.clone(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a UTF-8 path"),
        })?;
        conn.execute("VACUUM INTO ?1", [target]).map_err(|e| BackupError::Db(e.into()))?;
        drop(conn);
        let copy = rusqlite::Connection::open(&tmp).map_err(|e| BackupError::Db(e.into()))?;
        let check: String =
            copy.query_row("PRAGMA integrity_check", [], |r| r.get(0)).map_err(|e| BackupError::Db(e.into()))?;
        if check != "ok" {
            return Err(BackupError::Corrupt(check));
        }
        let count = |sql: &str| copy.query_row(sql, [], |r| r.get::<_, i64>(0)).optional();
        let telemetry_rows = count("SELECT COUNT(*) FROM telemetry").map_err(|e| BackupError::Db(e.into()))?;
        let robots = count("SELECT COUNT(*) FROM robots").map_err(|e| BackupError::Db(e.into()))?;
        drop(copy);
        std::fs::File::open(&tmp).and_then(|f| f.sync_all()).map_err(io(&tmp))?;
        Ok((telemetry_rows.unwrap_or(0), robots.unwrap_or(0)))
    })();
    let (telemetry_rows, robots) = match result {
        Ok(v) => v,
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            return Err(e);
        }
    };
    // A WAL left beside an earlier copy (a restore served from it) must not be replayed onto
    // this one.
    for suffix in ["-wal", "-shm"] {
        let mut side = to.as_os_str().to_owned();
        side.push(suffix);
        let _ = std::fs::remove_file(PathBuf::from(side));
    }
    if let Err(e) = std::fs::rename(&tmp, to) {
        let _ = std::fs::remove_file(&tmp);
        return Err(BackupError::Io { path: to.to_owned(), source: e });
    }
    std::fs::File::open(&dir).and_then(|d| d.sync_all()).map_err(io(&dir))?;
    let bytes = std::fs::metadata(to).map_err(io(to))?.len();
    Ok(Backup { file: to.to_owned(), bytes, telemetry_rows, robots, seconds: started.elapsed().as_secs_f64() })
}

impl super::Db {
    /// The horizons recorded by pruning.
    pub async fn horizons(&self) -> Result<Horizons, DbError> {
        Ok(Horizons::of(sqlx::query_as::<_, (String, i64)>(HORIZONS).fetch_all(&self.pool).await?))
    }

    /// The file this pool reads (for pruning and backups, which open their own connection).
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keep_parses_days_or_forever_and_names_what_is_wrong() {
        let cases: [(&str, Result<Keep, ()>); 6] = [
            ("14", Ok(Keep::Days(14))),
            ("forever", Ok(Keep::Forever)),
            ("0", Err(())),
            ("-1", Err(())),
            ("2w", Err(())),
            ("36501", Err(())),
        ];
        for (text, want) in cases {
            let got = text.parse::<Keep>();
            assert_eq!(got.clone().map_err(|_| ()), want, "{text}");
            if let Err(e) = got {
                assert!(e.contains(text), "the error names the value: {e}");
            }
        }
    }

    #[test]
    fn retention_must_outlast_the_oldest_message_taken() {
        let day = Duration::from_secs(86_400);
        let r = |raw, events| Retention { raw, events };
        assert!(Retention::default().check(day).is_ok());
        assert!(r(Keep::Forever, Keep::Forever).check(day * 1000).is_ok());
        let e = r(Keep::Days(1), Keep::Days(90)).check(day).expect_err("one day is not longer than one day");
        assert!(e.contains("--retain-raw 1") && e.contains("86400"), "{e}");
        let e = r(Keep::Days(30), Keep::Days(3)).check(day * 3).expect_err("events too");
        assert!(e.contains("--retain-events 3"), "{e}");
    }

    #[test]
    fn a_cutoff_is_now_less_the_days_kept() {
        assert_eq!(Keep::Days(2).cutoff(10 * DAY_MS), Some(8 * DAY_MS));
        assert_eq!(Keep::Forever.cutoff(10 * DAY_MS), None);
    }
}
