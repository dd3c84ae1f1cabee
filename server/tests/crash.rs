//! Crash safety: SIGKILL the server process mid-ingest, restart it, and find the database sound and
//! every sample it reported committed still there; then the robots' caches fill what the outage
//! missed, and the rollups the reports read still equal the rows.

use proto::wire::{self, SCHEMA_VERSION, Telemetry};
use server::db::Db;
use session::ZenohOptions;
use std::time::{Duration, Instant};
use testkit::http_get;
use zenoh::qos::CongestionControl;
use zenoh_ext::{AdvancedPublisherBuilderExt, CacheConfig, MissDetectionConfig};

mod common;

use common::serve_process as start_server;

const T: Duration = Duration::from_secs(60);

fn sample(robot: &str, seq: u64) -> Telemetry {
    Telemetry {
        schema: SCHEMA_VERSION,
        robot: robot.into(),
        boot: "crash".into(),
        seq,
        t_ms: proto::clock::now_ms(),
        period_ms: 20,
        freq_khz: 960_000,
        speed_target_mps: 0.3,
        cpu_w: Some(1.2),
        motor_w: Some(1.9),
        base_w: Some(0.5),
        speed_mps: Some(0.3),
        throughput_mean: Some(1.0),
        throughput_min: Some(1.0),
        entropy_bits: Some(6.5),
        event_rate: Some(50_000.0),
        controller: proto::params::ControllerKind::Frontier,
        phase: proto::wire::Phase::Converged,
        energy_j: Some(0.07),
        distance_m: 0.006,
        energy_total_j: 0.07 * (seq + 1) as f64,
        distance_total_m: 0.006 * (seq + 1) as f64,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_mid_ingest_loses_no_committed_sample_and_the_file_stays_sound() {
    let dir = tempfile::tempdir().expect("dir");
    let db_url = format!("sqlite://{}?mode=rwc", dir.path().join("fleet.db").display());
    let zenoh_ep = format!("tcp/127.0.0.1:{}", testkit::port());
    let mut srv = start_server(&db_url, &zenoh_ep);

    // Twenty robots at 50 Hz publish with a cache big enough for the whole test.
    let robots: Vec<String> = (0..20).map(|i| format!("crash-{i}")).collect();
    let session =
        ZenohOptions { connect: vec![zenoh_ep.clone()], ..ZenohOptions::default() }.open().await.expect("session");
    let mut pubs = Vec::new();
    for r in &robots {
        pubs.push(
            session
                .declare_publisher(wire::key(r, "telemetry"))
                .congestion_control(CongestionControl::Block)
                .cache(CacheConfig::default().max_samples(100_000))
                .sample_miss_detection(MissDetectionConfig::default().heartbeat(Duration::from_millis(200)))
                .publisher_detection()
                .await
                .expect("publisher"),
        );
    }
    let (stop_tx, mut stop_rx) = tokio::sync::watch::channel(false);
    let names = robots.clone();
    let publisher = tokio::spawn(async move {
        let mut seq = 0u64;
        let mut tick = tokio::time::interval(Duration::from_millis(20));
        while !*stop_rx.borrow_and_update() {
            tick.tick().await;
            for (r, p) in names.iter().zip(&pubs) {
                p.put(wire::encode(&sample(r, seq))).await.expect("put");
            }
            seq += 1;
        }
        (seq, pubs)
    });

    // Wait until a good amount is committed, read what the server says it committed, kill it.
    let http = srv.http;
    let committed = tokio::task::spawn_blocking(move || {
        let start = Instant::now();
        loop {
            assert!(start.elapsed() < T, "not enough committed within {T:?}");
            if let Ok((200, body)) = http_get(http, "/api/v1/ingest") {
                let v: serde_json::Value = serde_json::from_str(&body).expect("json");
                if v["stored"].as_u64().unwrap_or(0) >= 3000 {
                    return v;
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    })
    .await
    .expect("poll");
    srv.child.kill().expect("SIGKILL");
    srv.child.wait().expect("reaped");
    let reported: Vec<(String, u64)> =
        robots.iter().filter_map(|r| committed["robots"][r]["last_seq"].as_u64().map(|s| (r.clone(), s))).collect();
    assert!(!reported.is_empty(), "{committed}");

    // The file opens, is sound, and holds everything reported committed.
    let db = Db::open(&db_url).await.expect("opens after SIGKILL");
    assert_eq!(db.integrity_check().await.expect("check"), "ok");
    for (robot, last) in &reported {
        let rows = db.telemetry_of(robot).await.expect("rows");
        let seqs: Vec<i64> = rows.iter().map(|r| r.seq).take_while(|s| *s <= *last as i64).collect();
        let expected: Vec<i64> = (0..=*last as i64).collect();
        assert_eq!(seqs, expected, "{robot}: every sample up to the reported {last} is there");
    }
    db.close().await;

    // Restarted, the server recovers from the robots' caches what it never committed.
    let srv = start_server(&db_url, &zenoh_ep);
    tokio::time::sleep(Duration::from_millis(500)).await; // robots keep publishing across the restart
    let _ = stop_tx.send(true);
    let (sent, pubs) = publisher.await.expect("publisher");
    let db = Db::open(&db_url).await.expect("db");
    let start = Instant::now();
    loop {
        let n = db.telemetry_count().await.expect("count");
        if n as u64 == sent * robots.len() as u64 {
            break;
        }
        assert!(start.elapsed() < T, "{n} of {} stored after the restart", sent * robots.len() as u64);
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    for robot in &robots {
        let seqs: Vec<i64> = db.telemetry_of(robot).await.expect("rows").iter().map(|r| r.seq).collect();
        assert_eq!(seqs, (0..sent as i64).collect::<Vec<_>>(), "{robot}: no gap, no duplicate");
    }
    // The rollups the reports read sum exactly the rows, across the kill and the recovery.
    let now = proto::clock::now_ms();
    let parts = db.report_parts(now - 3_600_000, now + 3_600_000, true).await.expect("report");
    for robot in &robots {
        let (n, energy, distance) = db.row_sums(robot).await.expect("sums");
        let of: Vec<_> = parts.iter().filter(|p| *p.robot == **robot).map(|p| p.sums.clone()).collect();
        assert!(!of.is_empty(), "{robot} not in {parts:?}");
        let g = server::db::queries::ReportRow::total(robot, &of);
        assert_eq!(g.samples, n, "{robot}: report samples vs rows");
        assert!((g.energy_j - energy).abs() < 1e-6, "{robot}: report {} J vs rows {energy} J", g.energy_j);
        assert!((g.distance_m - distance).abs() < 1e-6, "{robot}: report {} m vs rows {distance} m", g.distance_m);
    }
    db.close().await;
    drop(pubs);
    let _ = session.close().await;
    drop(srv);
}
