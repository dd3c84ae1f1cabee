//! The ingest bench, small, over the fleet's secure path: straight to the server and through two
//! site routers (real Zenoh sessions over QUIC with mutual TLS and the PKI's access control, a
//! real SQLite file). Every sample published is stored and no transport closes.

use server::bench::{IngestBench, IngestReport, run};
use std::time::Duration;

fn small(routers: usize, new_fleet: bool) -> IngestBench {
    IngestBench {
        robots: 40,
        rate_hz: 5.0,
        seconds: 2.0,
        publisher_sessions: 4,
        plain: false,
        mode: None,
        server_mode: None,
        secure: Some("quic"),
        prune_rows: 0,
        prune: true,
        routers,
        // As `fleet-server bench ingest` runs them: processes of the binary.
        router_exe: Some(env!("CARGO_BIN_EXE_fleet-server").into()),
        new_fleet,
    }
}

async fn bench(cfg: IngestBench) -> IngestReport {
    let dir = tempfile::tempdir().expect("dir");
    match tokio::time::timeout(Duration::from_secs(180), run(&cfg, dir.path())).await {
        Ok(report) => report.unwrap_or_else(|e| panic!("{cfg:?}: {e}")),
        Err(_) => panic!("{cfg:?}: the bench did not end within 180 s"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_secure_bench_stores_every_sample_straight_and_through_two_site_routers() {
    for (routers, new_fleet) in [(0, false), (2, true), (2, false)] {
        let report = bench(small(routers, new_fleet)).await;
        let text = serde_json::to_string_pretty(&report).unwrap_or_default();
        assert_eq!(report.published, 40 * 10, "{text}");
        assert_eq!((report.lost, report.stored), (0, report.published), "{text}");
        assert_eq!(report.transport_closed, 0, "{text}");
        // A fleet the server knows has every key of each robot declared; a new one only the keys
        // its robots published on (telemetry).
        assert_eq!(report.declared_keys, if new_fleet { 40 } else { 40 * 3 }, "{text}");
    }
}
