//! A robot that opens a far sequence gap in boot after boot (400 messages over 200 boots, each
//! boot jumping 100,000 numbers ahead) costs the server a bounded amount of memory: only the
//! newest boot's gaps are kept, as ranges. Alone in its file, so its RSS figure is its own.
//! Beside it, sequence numbers at and above 2^63 are stored exactly and their gap counters
//! saturate.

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

#[tokio::test]
async fn sequence_numbers_are_stored_exactly_over_their_whole_range_and_counters_saturate() {
    let (db, _dir) = temp_db().await;
    let (ingest, sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let stats = ingest.stats();
    let top = 1u64 << 63;
    // Sent out of order: the ingest sorts each batch by (robot, boot, seq) as numbers, not as SQL integers.
    let first = [u64::MAX, 0, top, top - 1, u64::MAX - 1];
    for seq in first {
        sink.message("fleet/r1/telemetry", Kind::Telemetry, &bytes(&telemetry("r1", "boot-a", seq)));
    }
    wait_until(Duration::from_secs(30), "boot a stored", || stats.stored.load(Ordering::Relaxed) == 5).await;
    // A second boot whose one hole alone is u64::MAX - 1 numbers: the fleet total cannot hold it.
    for seq in [0, u64::MAX] {
        sink.message("fleet/r1/telemetry", Kind::Telemetry, &bytes(&telemetry("r1", "boot-b", seq)));
    }
    wait_until(Duration::from_secs(30), "boot b stored", || stats.stored.load(Ordering::Relaxed) == 7).await;
    let stored: Vec<(String, u64)> = db
        .telemetry_of("r1")
        .await
        .expect("rows")
        .into_iter()
        .map(|r| (r.boot, server::db::seq_from_sql(r.seq)))
        .collect();
    let expected: Vec<(String, u64)> = [0, top - 1, top, u64::MAX - 1, u64::MAX]
        .into_iter()
        .map(|s| ("boot-a".to_owned(), s))
        .chain([0, u64::MAX].into_iter().map(|s| ("boot-b".to_owned(), s)))
        .collect();
    assert_eq!(stored, expected, "every number exactly, in numeric order");
    let r1 = &stats.snapshot().robots["r1"];
    println!("gap counters after holes of 2^63 - 2, 2^63 - 2 and 2^64 - 2: {r1:?}");
    assert_eq!(r1.gaps_detected, u64::MAX, "saturated, not wrapped: {r1:?}");
    assert_eq!(r1.gaps_open, u64::MAX - 1, "boot b's one hole: {r1:?}");
    assert_eq!(r1.last_seq, Some(u64::MAX), "{r1:?}");
    // A restart finds the highest number of a boot whose numbers passed 2^63 (stored below 0 in
    // SQL): the next number after it opens no hole, and a re-sent one is a duplicate.
    for seq in [0, top + 5] {
        sink.message("fleet/r1/telemetry", Kind::Telemetry, &bytes(&telemetry("r1", "boot-c", seq)));
    }
    wait_until(Duration::from_secs(30), "boot c stored", || stats.stored.load(Ordering::Relaxed) == 9).await;
    drop(sink);
    ingest.shutdown().await;
    let (ingest, sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest again");
    let stats = ingest.stats();
    for seq in [top + 5, top + 6] {
        sink.message("fleet/r1/telemetry", Kind::Telemetry, &bytes(&telemetry("r1", "boot-c", seq)));
    }
    wait_until(Duration::from_secs(30), "boot c's next sample stored", || stats.stored.load(Ordering::Relaxed) == 1)
        .await;
    assert_eq!(stats.duplicates.load(Ordering::Relaxed), 1, "the re-sent one");
    let r1 = &stats.snapshot().robots["r1"];
    assert_eq!((r1.gaps_detected, r1.gaps_open), (0, 0), "top + 6 follows top + 5: {r1:?}");
}
