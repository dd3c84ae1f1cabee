//! One robot identity flooding the bus is held to its quota while another robot's samples are all
//! stored: real Zenoh sessions over loopback TCP into the server's bus, ingest and SQLite file.
//! The flood's excess is refused before it is parsed, counted against the flooding robot only.

mod common;

use common::*;
use server::bus::Bus;
use server::ingest::quota::Quota;
use server::ingest::{Ingest, IngestOptions};
use session::ZenohOptions;
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(30);

async fn client_of(endpoint: &str) -> zenoh::Session {
    let opts = ZenohOptions {
        connect: vec![endpoint.to_owned()],
        mode: Some(session::ZenohMode::Client),
        ..ZenohOptions::default()
    };
    tokio::time::timeout(T, opts.open()).await.expect("in time").expect("a client session")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_flooding_robot_is_held_to_its_quota_and_another_loses_nothing() {
    let (db, _dir) = temp_db().await;
    let quota = Quota::default();
    let (ingest, sink) =
        Ingest::start(db.clone(), IngestOptions { quota, ..IngestOptions::default() }).await.expect("ingest");
    let stats = ingest.stats();
    let endpoint = format!("tcp/127.0.0.1:{}", testkit::port());
    let opts = ZenohOptions { listen: vec![endpoint.clone()], ..ZenohOptions::default() };
    let mut bus = tokio::time::timeout(T, Bus::open(&opts)).await.expect("in time").expect("bus");
    tokio::time::timeout(T, bus.subscribe(sink)).await.expect("in time").expect("subscribed");
    let (flooder, good) = (client_of(&endpoint).await, client_of(&endpoint).await);

    // The well-behaved robot: 100 samples at 50 Hz, every one waited for by its publisher.
    let good_task = tokio::spawn(async move {
        let publisher = good
            .declare_publisher("fleet/r-good/telemetry")
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .await
            .expect("publisher");
        let mut tick = tokio::time::interval(Duration::from_millis(20));
        for seq in 0..100 {
            tick.tick().await;
            publisher.put(bytes(&telemetry("r-good", "b1", seq))).await.expect("put");
        }
        good
    });
    // The flood: as fast as one session puts, for two seconds (distinct samples, all valid,
    // encoded beforehand so that the flood runs at what Zenoh carries).
    let encoded: Vec<zenoh::bytes::ZBytes> =
        (0..50_000).map(|seq| bytes(&telemetry("r-flood", "b1", seq)).into()).collect();
    let publisher = flooder.declare_publisher("fleet/r-flood/telemetry").await.expect("publisher");
    let started = Instant::now();
    let mut sent = 0u64;
    for payload in encoded.iter().cycle() {
        if started.elapsed() >= Duration::from_secs(2) {
            break;
        }
        publisher.put(payload.clone()).await.expect("put");
        sent += 1;
    }
    let flood_s = started.elapsed().as_secs_f64();
    let good = tokio::time::timeout(T, good_task).await.expect("in time").expect("task");

    let deadline = Instant::now() + T;
    let good_stored = loop {
        let n = db.telemetry_of("r-good").await.expect("rows").len();
        if n == 100 || Instant::now() > deadline {
            break n;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    // Everything the flood got through is written by now (the queue is in order and r-good's last
    // sample came after the flood ended).
    let flood_stored = db.telemetry_of("r-flood").await.expect("rows").len() as f64;
    let snap = stats.snapshot();
    let (flood, kept) = (&snap.robots["r-flood"], &snap.robots["r-good"]);
    println!(
        "flood: {sent} messages in {flood_s:.2} s ({:.0}/s) from one robot: {flood_stored} stored, {} refused over \
         its quota of {}/s; the other robot: {good_stored} of 100 stored, {} refused",
        sent as f64 / flood_s,
        flood.over_quota,
        quota.messages_per_s,
        kept.rejected
    );
    assert_eq!(good_stored, 100, "the other robot lost samples to the flood");
    assert_eq!(kept.rejected, 0, "{kept:?}");
    let allowed = quota.messages_per_s * (quota.burst_s + flood_s + 1.0);
    assert!(flood_stored <= allowed, "{flood_stored} stored, {allowed} allowed");
    assert!(flood.over_quota > 0 && flood.over_quota <= flood.rejected, "{flood:?}");
    // The fleet's counter is read after the robots' (the flood's tail may still be arriving).
    assert!(snap.over_quota >= flood.over_quota, "{} fleet-wide, {flood:?}", snap.over_quota);
    assert_eq!(kept.over_quota, 0, "counted against the flooding robot only: {kept:?}");
    let state = state(&db, stats.clone(), server::auth::Tokens::in_memory());
    let metrics = call(&state, "GET", "/metrics", None, None).await.body;
    let shown = |robot: &str| {
        let prefix = format!("fleet_ingest_over_quota_total{{robot=\"{robot}\"}} ");
        metrics.lines().find_map(|l| l.strip_prefix(&prefix)?.parse::<u64>().ok())
    };
    // The flood's tail may still be arriving: at least what the snapshot counted.
    assert!(shown("r-flood").is_some_and(|n| n >= flood.over_quota), "{metrics}");
    assert_eq!(shown("r-good"), Some(0), "{metrics}");
    flooder.close().await.expect("close");
    good.close().await.expect("close");
    bus.close().await;
    ingest.shutdown().await;
}
