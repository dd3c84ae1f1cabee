//! A robot that opens a far sequence gap in boot after boot (400 messages over 200 boots, each
//! boot jumping 100,000 numbers ahead) costs the server a bounded amount of memory: only the
//! newest boot's gaps are kept, as ranges. Alone in its file, so its RSS figure is its own.

mod common;

use common::*;
use server::ingest::{Ingest, IngestOptions, Kind};
use std::sync::atomic::Ordering;
use std::time::Duration;

#[tokio::test]
async fn a_gap_flood_over_200_boots_keeps_memory_flat() {
    let (db, _dir) = temp_db().await;
    let (ingest, sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let stats = ingest.stats();
    let flood = |boots: std::ops::Range<u64>| {
        for boot in boots {
            for seq in [0, 100_000] {
                sink.message(
                    "fleet/r1/telemetry",
                    Kind::Telemetry,
                    &bytes(&telemetry("r1", &format!("boot-{boot}"), seq)),
                );
            }
        }
    };
    // Warm-up (allocator, statement cache, SQLite's pages), then the measured flood.
    flood(0..20);
    wait_until(Duration::from_secs(30), "the warm-up stored", || stats.stored.load(Ordering::Relaxed) == 40).await;
    let before = rss_bytes();
    flood(20..220);
    wait_until(Duration::from_secs(30), "the flood stored", || stats.stored.load(Ordering::Relaxed) == 440).await;
    let after = rss_bytes();
    let grown = after.saturating_sub(before) as f64 / 1e6;
    println!(
        "gap flood: RSS {:.1} MB before, {:.1} MB after 400 messages over 200 boots: +{grown:.2} MB",
        before as f64 / 1e6,
        after as f64 / 1e6
    );
    let r1 = &stats.snapshot().robots["r1"];
    assert_eq!(r1.gaps_detected, 220 * 99_999, "every hole is counted: {r1:?}");
    assert_eq!(r1.gaps_open, 99_999, "only the newest boot's holes are open: {r1:?}");
    assert!(grown < 4.0, "memory grew {grown:.2} MB over the flood");
}
