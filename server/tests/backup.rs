//! Online backup: `fleet-server db backup` while 100 robots stream into a running `serve`. The
//! copy passes SQLite's integrity check, holds every row committed before the backup began, and
//! `serve` starts on it (the restore). A second backup replaces the first whole.

mod common;

use common::serve_process as start_server;
use proto::wire;
use std::collections::BTreeSet;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};
use testkit::http_get;

const T: Duration = Duration::from_secs(60);
const ROBOTS: usize = 100;

/// A robot's sample at 10 Hz, dated now.
fn sample(robot: &str, seq: u64) -> proto::wire::Telemetry {
    proto::wire::Telemetry { period_ms: 100, boot: "backup".into(), ..common::telemetry(robot, "backup", seq) }
}

/// Every telemetry key in the file at `path`: (robot, boot, seq).
fn keys(path: &Path) -> BTreeSet<(String, String, i64)> {
    let conn = rusqlite::Connection::open_with_flags(path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY).expect("opens");
    let mut st = conn
        .prepare("SELECT r.name, b.boot, t.seq FROM telemetry t JOIN robots r ON r.id = t.robot_id JOIN boots b ON b.id = t.boot_id")
        .expect("query");
    st.query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?))).expect("rows").collect::<Result<_, _>>().expect("keys")
}

fn backup(db: &str, to: &Path) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_fleet-server"))
        .args(["db", "backup", "--db", db, "--to"])
        .arg(to)
        .env("RUST_LOG", "warn")
        .output()
        .expect("backup runs");
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "backup failed: {stdout}\n{stderr}");
    serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("not JSON ({e}): {stdout}\n{stderr}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_backup_taken_while_robots_stream_holds_every_committed_row_and_serves() {
    let dir = tempfile::tempdir().expect("dir");
    let live = dir.path().join("fleet.db");
    let db_url = format!("sqlite://{}?mode=rwc", live.display());
    let zenoh_ep = format!("tcp/127.0.0.1:{}", testkit::port());
    let _srv = start_server(&db_url, &zenoh_ep);

    // A hundred robots at 10 Hz on one session.
    let robots: Vec<String> = (0..ROBOTS).map(|i| format!("bk-{i}")).collect();
    let session =
        session::ZenohOptions { connect: vec![zenoh_ep.clone()], ..Default::default() }.open().await.expect("session");
    let mut pubs = Vec::new();
    for r in &robots {
        pubs.push(session.declare_publisher(wire::key(r, "telemetry")).await.expect("publisher"));
    }
    let (stop_tx, mut stop_rx) = tokio::sync::watch::channel(false);
    let names = robots.clone();
    let publisher = tokio::spawn(async move {
        let mut seq = 0u64;
        let mut tick = tokio::time::interval(Duration::from_millis(100));
        while !*stop_rx.borrow_and_update() {
            tick.tick().await;
            for (r, p) in names.iter().zip(&pubs) {
                p.put(wire::encode(&sample(r, seq))).await.expect("put");
            }
            seq += 1;
        }
        seq
    });

    // Once a good amount is stored, what is committed now must be in the backup.
    let path = live.clone();
    let committed = tokio::task::spawn_blocking(move || {
        let start = Instant::now();
        loop {
            let k = keys(&path);
            if k.len() >= 20 * ROBOTS {
                return k;
            }
            assert!(start.elapsed() < T, "only {} rows stored within {T:?}", k.len());
            std::thread::sleep(Duration::from_millis(50));
        }
    })
    .await
    .expect("poll");
    let copy = dir.path().join("nightly.db");
    let (u, c) = (db_url.clone(), copy.clone());
    let made = tokio::task::spawn_blocking(move || backup(&u, &c)).await.expect("backup");
    let in_copy = keys(&copy);
    let missing: Vec<_> = committed.difference(&in_copy).take(5).collect();
    assert!(missing.is_empty(), "committed before the backup, not in it: {missing:?} (of {})", committed.len());
    assert_eq!(made["telemetry_rows"].as_u64(), Some(in_copy.len() as u64), "{made}");
    assert_eq!(made["robots"].as_u64(), Some(ROBOTS as u64), "{made}");
    let conn = rusqlite::Connection::open(&copy).expect("copy opens");
    let check: String = conn.query_row("PRAGMA integrity_check", [], |r| r.get(0)).expect("check");
    assert_eq!(check, "ok");
    drop(conn);

    // Streaming went on during the backup; a second one replaces the first whole, with more.
    let (u, c) = (db_url.clone(), copy.clone());
    let again = tokio::task::spawn_blocking(move || backup(&u, &c)).await.expect("backup");
    assert!(again["telemetry_rows"].as_u64() >= made["telemetry_rows"].as_u64(), "{again} after {made}");
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .expect("dir")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("partial"))
        .collect();
    assert!(leftovers.is_empty(), "no temporary copy left behind: {leftovers:?}");
    stop_tx.send(true).expect("stop");
    let published = tokio::time::timeout(T, publisher).await.expect("publisher stops").expect("publisher");
    assert!(published > 20, "published {published} rounds");

    // The restore is serving the copy.
    let restored_url = format!("sqlite://{}", copy.display());
    let restored = start_server(&restored_url, &format!("tcp/127.0.0.1:{}", testkit::port()));
    let (status, body) = http_get(restored.http, "/api/v1/robots/bk-42").expect("robot");
    assert_eq!(status, 200, "{body}");
    let robot: serde_json::Value = serde_json::from_str(&body).expect("json");
    assert!(robot["energy_total_j"].as_f64().is_some_and(|e| e > 0.0), "the copy serves its rows: {robot}");

    // A missing database is refused by name, and creates nothing.
    let absent = dir.path().join("absent.db");
    let out = Command::new(env!("CARGO_BIN_EXE_fleet-server"))
        .args(["db", "backup", "--db", &format!("sqlite://{}?mode=rwc", absent.display()), "--to"])
        .arg(dir.path().join("x.db"))
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("no database at"), "{stderr}");
    assert!(!absent.exists() && !dir.path().join("x.db").exists(), "nothing created");
}
