//! The WAL's checkpoints, off the writer's thread. SQLite's own autocheckpoint runs on the
//! connection that committed, inside its commit: the ingest writer copied the WAL into the
//! database and waited for its `fsync` every few megabytes, and samples queued meanwhile (at 1,000
//! robots x 10 Hz the writer spent nine tenths of its time there, BENCHMARKS.md). Here the
//! writer's commit only notes the WAL's length; a thread of its own, on its own connection, runs a
//! `PASSIVE` checkpoint, which never blocks the writer or a reader. Only a long WAL's second pass
//! runs in the writers' turn (see [`CEILING_FRAMES`], [`RESTART_FRAMES`]).

use super::DbError;
use super::writer::WriteGate;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// WAL frames (pages) after a commit that ask for a checkpoint: SQLite's own default threshold.
pub const CHECKPOINT_FRAMES: i32 = 1000;

/// WAL frames past which a checkpoint ends with a second pass during the process's turn at
/// writing ([`WriteGate`]): a writer committing every few milliseconds never lets a concurrent
/// checkpoint reach the WAL's end, and SQLite starts the WAL over only once one has (at 1,000
/// robots x 10 Hz the WAL grew by 130 MB a second). The first pass copies the bulk beside the
/// writer; the second only what was committed meanwhile.
pub const CEILING_FRAMES: i32 = 10 * CHECKPOINT_FRAMES;

/// WAL frames (400 MB of 4 KB pages) past which that second pass is a `RESTART`: a WAL copied to
/// its end still starts over only when no reader reads it, and readers beside the writer (pruning
/// among them) kept it from doing so. Below, the wait for readers would cost the writer more
/// than the WAL's length (each restart in the writers' turn at 10,000 frames took the ingest's
/// p99 from 77 to 110 ms).
pub const RESTART_FRAMES: i32 = 10 * CEILING_FRAMES;

/// How long a checkpoint waits for the lock it needs; and, when it starts the WAL over, for each
/// lock the WAL's readers (a report, a backup) still hold: the writers wait that long for them, on
/// top of the copy itself, and a reader still there leaves the WAL to grow until a later
/// checkpoint.
const BUSY_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);
const RESTART_WAIT: std::time::Duration = std::time::Duration::from_millis(20);

/// A checkpointing thread; dropping it (with every connection it hooked) ends the thread.
#[derive(Debug)]
pub struct Checkpointer {
    wake: flume::Sender<()>,
    done: Arc<AtomicU64>,
}

impl Checkpointer {
    /// Starts the thread on its own connection to the database at `path`; past
    /// [`CEILING_FRAMES`] it finishes a checkpoint during a turn of `gate`.
    pub fn start(path: &Path, gate: WriteGate) -> Result<Checkpointer, DbError> {
        let conn = rusqlite::Connection::open(path)?;
        conn.busy_timeout(std::time::Duration::from_secs(5))?;
        // A wake-up pending is enough: commits while a checkpoint runs ask for the next one once.
        let (wake, woken) = flume::bounded::<()>(1);
        let done = Arc::new(AtomicU64::new(0));
        let count = done.clone();
        std::thread::Builder::new()
            .name("wal-checkpoint".into())
            .spawn(move || {
                let checkpoint = |mode: &str| {
                    conn.query_row(&format!("PRAGMA wal_checkpoint({mode})"), [], |r| {
                        Ok((r.get::<_, i64>(0)? != 0, r.get::<_, i64>(1)?, r.get::<_, i64>(2)?))
                    })
                };
                while woken.recv().is_ok() {
                    let mut result = checkpoint("PASSIVE");
                    if let Ok((false, log, copied)) = result
                        && log >= i64::from(CEILING_FRAMES)
                    {
                        if log >= i64::from(RESTART_FRAMES) {
                            // Copied to its end or not, the WAL starts over only when no reader
                            // reads it: beside pruning's reads it grew to 3.4 GB, and every page
                            // a reader or the writer looked up searched its index. `RESTART`
                            // waits (at most RESTART_WAIT, in the writers' turn) for the readers.
                            let _turn = gate.enter();
                            let _ = conn.busy_timeout(RESTART_WAIT);
                            result = checkpoint("RESTART");
                            let _ = conn.busy_timeout(BUSY_TIMEOUT);
                        } else if copied < log {
                            let _turn = gate.enter();
                            result = checkpoint("PASSIVE");
                        }
                    }
                    match result {
                        // Another connection's checkpoint was running (it copies the same WAL), or
                        // a reader outlasted the restart's wait.
                        Ok((true, _, _)) => tracing::debug!("a checkpoint was blocked"),
                        Ok((false, log, copied)) => {
                            tracing::debug!(wal_frames = log, copied, "checkpoint");
                            count.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(e) => tracing::warn!(error = %e, "WAL checkpoint failed; the next commit asks again"),
                    }
                }
            })
            .map_err(|e| DbError::Task(format!("cannot start the checkpoint thread: {e}")))?;
        Ok(Checkpointer { wake, done })
    }

    /// Hands `conn`'s checkpoints to this thread: after each commit that leaves at least
    /// [`CHECKPOINT_FRAMES`] in the WAL, the thread is woken and the commit returns at once.
    pub fn hook(&self, conn: &mut rusqlite::Connection) -> Result<(), DbError> {
        let wake = self.wake.clone();
        conn.wal_hook(Some(move |_: &mut rusqlite::hooks::Wal, frames: std::ffi::c_int| {
            if frames >= CHECKPOINT_FRAMES {
                let _ = wake.try_send(());
            }
            Ok(())
        }))?;
        Ok(())
    }

    /// Checkpoints run so far.
    pub fn checkpoints(&self) -> u64 {
        self.done.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    fn commit_rows(conn: &mut rusqlite::Connection, k: &mut i64) {
        let tx = conn.transaction().expect("tx");
        for _ in 0..8 {
            tx.execute("INSERT INTO t VALUES (?, zeroblob(4000))", [*k]).expect("insert");
            *k += 1;
        }
        tx.commit().expect("commit");
    }

    /// A hooked writer's commit past the threshold wakes the thread, which copies the WAL into the
    /// database; the writer's next commits then reuse the WAL from its start instead of growing it.
    #[test]
    fn the_thread_checkpoints_what_the_hooked_writer_commits() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("w.db");
        let mut conn = rusqlite::Connection::open(&path).expect("open");
        conn.pragma_update(None, "journal_mode", "WAL").expect("wal");
        conn.execute_batch("CREATE TABLE t (k INTEGER PRIMARY KEY, v BLOB)").expect("schema");
        let checkpointer = Checkpointer::start(&path, WriteGate::default()).expect("thread");
        checkpointer.hook(&mut conn).expect("hooked");
        let wal = path.with_extension("db-wal");
        let wal_bytes = || std::fs::metadata(&wal).map(|m| m.len()).unwrap_or(0);
        let frame = 4096 + 24;
        let mut k = 0;
        // Up to the threshold, then nothing more until the thread has checkpointed.
        while wal_bytes() < CHECKPOINT_FRAMES as u64 * frame {
            commit_rows(&mut conn, &mut k);
        }
        let deadline = Instant::now() + Duration::from_secs(30);
        while checkpointer.checkpoints() == 0 {
            assert!(Instant::now() < deadline, "no checkpoint within 30 s of {k} rows committed");
            std::thread::sleep(Duration::from_millis(5));
        }
        let full = wal_bytes();
        // Half the threshold again: written over the start of the checkpointed WAL.
        for _ in 0..CHECKPOINT_FRAMES / 20 {
            commit_rows(&mut conn, &mut k);
        }
        assert_eq!(wal_bytes(), full, "the WAL was reused, not grown");
        let rows: i64 = conn.query_row("SELECT COUNT(*) FROM t", [], |r| r.get(0)).expect("count");
        assert_eq!(rows, k, "every committed row is in the database");
        let copied: i64 = rusqlite::Connection::open(&path)
            .and_then(|c| c.query_row("SELECT COUNT(*) FROM t", [], |r| r.get(0)))
            .expect("second connection");
        assert_eq!(copied, k, "and seen by another connection");
    }
}
