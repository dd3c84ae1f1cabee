//! Reads that stay bounded at fleet scale: `/metrics` over 10,000 robots, through the real ingest,
//! stays under a megabyte by default (one robot="(fleet)" series per metric, its counters the sums
//! of the stored rows), keeps a series per robot below the limit, and only for robots seen in the
//! last hour.

mod common;

use common::*;
use server::ingest::{Ingest, IngestOptions, Kind};
use std::sync::atomic::Ordering;
use std::time::Duration;

/// Sends one sample of each of `n` robots named `prefix-i`, dated `age_ms` ago, and waits until
/// the ingest stored them all (plus `already`).
async fn flood(
    sink: &server::ingest::Sink,
    stats: &server::ingest::Stats,
    prefix: &str,
    n: usize,
    age_ms: i64,
    already: u64,
) {
    for i in 0..n {
        let mut t = telemetry(&format!("{prefix}-{i:05}"), "b1", 0);
        t.t_ms -= age_ms;
        t.energy_j = Some(1.0 + (i % 7) as f64 * 0.25);
        sink.message(&format!("fleet/{prefix}-{i:05}/telemetry"), Kind::Telemetry, &bytes(&t));
    }
    let want = already + n as u64;
    wait_until(Duration::from_secs(60), "the flood stored", || stats.stored.load(Ordering::Relaxed) == want).await;
}

fn series<'a>(text: &'a str, name: &str) -> Vec<&'a str> {
    text.lines().filter(|l| l.starts_with(&format!("{name}{{"))).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_stay_under_a_megabyte_at_ten_thousand_robots() {
    let (db, _dir) = temp_db().await;
    let (ingest, sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let stats = ingest.stats();
    // Two robots last heard from two hours ago, then 10,000 reporting now.
    flood(&sink, &stats, "old", 2, 2 * 3_600_000, 0).await;
    flood(&sink, &stats, "r", 10_000, 0, 2).await;
    let state = state(&db, stats.clone(), server::auth::Tokens::in_memory());

    let fleet = call(&state, "GET", "/metrics", None, None).await;
    assert_eq!(fleet.status, 200);
    let bytes = fleet.body.len();
    println!("/metrics at 10,000 robots, default: {bytes} bytes");
    assert!(bytes < 1_000_000, "{bytes} bytes");
    assert!(fleet.body.contains("fleet_metrics_per_robot 0"), "{}", &fleet.body[..2000.min(bytes)]);
    let reporting = fleet.body.lines().find(|l| l.starts_with("fleet_robots_reporting ")).unwrap_or("none");
    assert_eq!(reporting, "fleet_robots_reporting 10000", "the two silent robots are not reporting");
    let energy = series(&fleet.body, "fleet_energy_joules_total");
    assert_eq!(energy.len(), 1, "one fleet-wide series: {energy:?}");
    let summed: f64 = energy[0].rsplit(' ').next().and_then(|v| v.parse().ok()).expect("a value");
    // A counter's fleet-wide series sums every robot, the silent ones too (it must not go back).
    let of = |n: usize| (0..n).map(|i| 1.0 + (i % 7) as f64 * 0.25).sum::<f64>();
    let rows = of(10_000) + of(2);
    assert!(energy[0].contains("robot=\"(fleet)\"") && (summed - rows).abs() < 1e-6 * rows, "{energy:?} vs {rows}");

    // Raised above the fleet: a series per robot reporting, none for the silent ones.
    let mut per_robot = state.clone();
    per_robot.web.metrics = server::http::ops::MetricsScope { max_robots: 20_000 };
    let all = call(&per_robot, "GET", "/metrics", None, None).await;
    println!("/metrics at 10,000 robots, --metrics-max-robots 20000: {} bytes", all.body.len());
    assert!(all.body.contains("fleet_metrics_per_robot 1"));
    let energy = series(&all.body, "fleet_energy_joules_total");
    assert_eq!(energy.len(), 10_000, "one per robot seen in the last hour");
    // A robot silent for two hours has no series of its own but when it was last seen, which the
    // offline alert reads (for a day of silence).
    let old: Vec<&str> = all.body.lines().filter(|l| l.contains("old-00000")).collect();
    assert_eq!(old.len(), 1, "{old:?}");
    assert!(old[0].starts_with("fleet_robot_last_seen_timestamp_seconds{robot=\"old-00000\"} "), "{old:?}");
    assert_eq!(series(&all.body, "fleet_robot_last_seen_timestamp_seconds").len(), 10_002);
    assert!(energy.contains(&"fleet_energy_joules_total{robot=\"r-04243\"} 1.25"), "{:?}", &energy[..3]);

    // Zero: always fleet-wide, even for one robot.
    let mut none = state.clone();
    none.web.metrics = server::http::ops::MetricsScope { max_robots: 0 };
    let folded = call(&none, "GET", "/metrics", None, None).await;
    assert_eq!(series(&folded.body, "fleet_throughput_ratio"), ["fleet_throughput_ratio{robot=\"(fleet)\"} 1"]);
    drop(sink);
    ingest.shutdown().await;
}
