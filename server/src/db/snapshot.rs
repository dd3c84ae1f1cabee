//! One read snapshot on two connections: SQLite's snapshot API (built in by `LIBSQLITE3_FLAGS` in
//! `.cargo/config.toml`) opens on a second connection the very snapshot a first one reads, so a
//! report can search on two cores and still see one committed state, never two.

// The one module of the workspace with `unsafe`: rusqlite wraps no snapshot API.
#![allow(unsafe_code)]

use rusqlite::{Connection, ffi};

/// The report readers' busy timeout ([`super::report_read`]), set again after the snapshot opened
/// (or did not).
pub const READ_BUSY: std::time::Duration = std::time::Duration::from_secs(5);

/// Why a snapshot could not be shared: the caller then reads on one connection.
#[derive(Debug, thiserror::Error)]
#[error("sqlite snapshot {what} failed with code {code}")]
pub struct SnapshotError {
    what: &'static str,
    code: i32,
}

/// Puts `to` (in autocommit mode) into a read transaction on the snapshot `from` reads: `from`
/// must be inside a read transaction that has read (a WAL database; a journal mode without a WAL
/// has no snapshots). Usually `to` opens it; it cannot while a checkpoint holds its lock (opening
/// does not wait for it), nor when `from` reads the database file alone (its WAL was copied whole
/// when it began). On any error `to` is left in autocommit mode and the caller reads on `from`.
pub fn share(from: &Connection, to: &Connection) -> Result<(), SnapshotError> {
    const MAIN: &std::ffi::CStr = c"main";
    let fail = |what, code| SnapshotError { what, code };
    let mut snapshot: *mut ffi::sqlite3_snapshot = std::ptr::null_mut();
    // SAFETY: both handles are open connections this thread holds (`&Connection`, which is not
    // `Sync`); the snapshot is freed on every path after its one use.
    unsafe {
        let rc = ffi::sqlite3_snapshot_get(from.handle(), MAIN.as_ptr(), &mut snapshot);
        if rc != ffi::SQLITE_OK {
            return Err(fail("get", rc));
        }
        // A connection opens the WAL at its first read, and a snapshot opens only on an open WAL.
        let wal_open = to.query_row("PRAGMA schema_version", [], |_| Ok(()));
        let opened = wal_open
            .and_then(|()| to.execute_batch("BEGIN"))
            // Opening takes the checkpoint's lock without waiting: behind a checkpoint the report
            // reads on one connection rather than wait out the busy timeout.
            .and_then(|()| to.busy_timeout(std::time::Duration::ZERO))
            .map_err(|_| fail("begin", ffi::SQLITE_ERROR))
            .and_then(|()| match ffi::sqlite3_snapshot_open(to.handle(), MAIN.as_ptr(), snapshot) {
                ffi::SQLITE_OK => Ok(()),
                rc => Err(fail("open", rc)),
            });
        ffi::sqlite3_snapshot_free(snapshot);
        let _ = to.busy_timeout(READ_BUSY);
        if opened.is_err() && !to.is_autocommit() {
            let _ = to.execute_batch("ROLLBACK");
        }
        opened
    }
}

/// Runs `theirs` on `second` on a thread of its own while `mine` runs on this one, and hands
/// `second` back with what `theirs` gave; `None` when `theirs` panicked (its connection is lost).
pub fn beside<T: Send, U>(
    second: Connection,
    theirs: impl FnOnce(&Connection) -> T + Send,
    mine: impl FnOnce() -> U,
) -> (Option<(T, Connection)>, U) {
    std::thread::scope(|scope| {
        let thread = scope.spawn(move || (theirs(&second), second));
        let mine = mine();
        (thread.join().ok(), mine)
    })
}

/// What `read` gives of the items `0..n`, in their order: all of them on `conn`, or, when
/// `helper` holds a second reader on `conn`'s snapshot and `n` is at least `share_from`, the
/// first half on `conn` and the second beside it on the second reader, which is handed back.
pub fn halved<T: Send>(
    conn: &Connection,
    helper: &mut Option<Connection>,
    (n, share_from): (usize, usize),
    read: impl Fn(&Connection, std::ops::Range<usize>) -> Result<Vec<T>, super::DbError> + Sync,
) -> Result<Vec<T>, super::DbError> {
    match helper.take() {
        Some(second) if n >= share_from => {
            let mid = n / 2;
            let (theirs, mine) = beside(second, |second| read(second, mid..n), || read(conn, 0..mid));
            let Some((theirs, second)) = theirs else {
                return Err(super::DbError::Task("a report's read panicked".into()));
            };
            *helper = Some(second);
            let mut found = mine?;
            found.extend(theirs?);
            Ok(found)
        }
        kept => {
            *helper = kept;
            read(conn, 0..n)
        }
    }
}

#[cfg(test)]
mod tests {
    use rusqlite::Connection;

    fn wal_db(dir: &std::path::Path) -> (std::path::PathBuf, Connection) {
        let path = dir.join("snap.db");
        let w = Connection::open(&path).expect("open");
        w.pragma_update(None, "journal_mode", "wal").expect("wal");
        w.execute_batch("CREATE TABLE t (v INTEGER); INSERT INTO t VALUES (1)").expect("schema");
        (path, w)
    }

    fn count(c: &Connection) -> i64 {
        c.query_row("SELECT COUNT(*) FROM t", [], |r| r.get(0)).expect("count")
    }

    #[test]
    fn the_second_connection_reads_the_first_ones_snapshot_not_a_later_commit() {
        let dir = tempfile::tempdir().expect("dir");
        let (path, writer) = wal_db(dir.path());
        let (a, b) = (Connection::open(&path).expect("a"), Connection::open(&path).expect("b"));
        a.execute_batch("BEGIN").expect("begin");
        assert_eq!(count(&a), 1);
        writer.execute("INSERT INTO t VALUES (2)", []).expect("a later commit");
        super::share(&a, &b).expect("share");
        assert_eq!(count(&b), 1, "b reads a's snapshot, before the later commit");
        b.execute_batch("COMMIT").expect("end b");
        assert_eq!(count(&b), 2, "outside it, b reads the newest commit");
        a.execute_batch("COMMIT").expect("end a");
    }

    #[test]
    fn without_a_read_transaction_there_is_nothing_to_share_and_nothing_is_left_open() {
        let dir = tempfile::tempdir().expect("dir");
        let (path, _writer) = wal_db(dir.path());
        let (a, b) = (Connection::open(&path).expect("a"), Connection::open(&path).expect("b"));
        let err = super::share(&a, &b).expect_err("a reads nothing");
        assert!(err.to_string().contains("snapshot get"), "{err}");
        assert!(b.is_autocommit());
    }
}
