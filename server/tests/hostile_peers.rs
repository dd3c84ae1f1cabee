//! What a hostile or broken peer can make the server store, remember or emit is bounded: every
//! refusal below is counted, names what was wrong, stores nothing and leaves the ingest healthy.
//! Messages go through the ingest's real `Sink` and writer into a real SQLite file; HTTP through
//! the real router.

mod common;

use common::*;
use proto::wire::{EventKind, EventMsg, SCHEMA_VERSION};
use server::auth::{Role, Tokens};
use server::ingest::{Ingest, IngestOptions, Kind};
use std::sync::atomic::Ordering;
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(20);

/// An ingest into a new file with robot r1 known (its info and one sample stored), so refusals of
/// its own messages are attributed to it.
async fn ingest_with_r1()
-> (server::db::Db, tempfile::TempDir, Ingest, server::ingest::Sink, std::sync::Arc<server::ingest::Stats>) {
    let (db, dir) = temp_db().await;
    let (ingest, sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let stats = ingest.stats();
    sink.message("fleet/r1/info", Kind::Info, &bytes(&info("r1", "corners")));
    sink.message("fleet/r1/telemetry", Kind::Telemetry, &bytes(&telemetry("r1", "b1", 0)));
    wait_until(WAIT, "the first sample stored", || stats.stored.load(Ordering::Relaxed) == 1).await;
    (db, dir, ingest, sink, stats)
}

#[tokio::test]
async fn hostile_messages_are_refused_counted_and_store_nothing() {
    let (db, _dir, _ingest, sink, stats) = ingest_with_r1().await;

    let now = proto::clock::now_ms();
    let long = |n| "x".repeat(n);
    let mut cases: Vec<(&str, &str, Kind, Vec<u8>)> = Vec::new();
    // A controller is a closed vocabulary: a name this build does not know is refused and counted.
    for (what, name) in [("a 65-byte controller", long(65)), ("an unknown controller", "fastest".to_owned())] {
        let mut t = serde_json::to_value(telemetry("r1", "b1", 1)).expect("json");
        t["controller"] = name.into();
        cases.push((what, "fleet/r1/telemetry", Kind::Telemetry, t.to_string().into_bytes()));
    }
    let mut t = telemetry("r1", "b1", 2);
    t.t_ms = now + 100 * 365 * 86_400_000;
    cases.push(("a sample 100 years ahead", "fleet/r1/telemetry", Kind::Telemetry, bytes(&t)));
    let mut t = telemetry("r1", "b1", 3);
    t.t_ms = now - 2 * 86_400_000;
    cases.push(("a sample two days old", "fleet/r1/telemetry", Kind::Telemetry, bytes(&t)));
    let mut t = telemetry("r1", long(65).as_str(), 4);
    t.boot = long(65);
    cases.push(("a 65-byte boot id", "fleet/r1/telemetry", Kind::Telemetry, bytes(&t)));
    let event = EventMsg {
        schema: SCHEMA_VERSION,
        robot: "r1".into(),
        boot: "b1".into(),
        seq: 0,
        t_ms: now,
        kind: EventKind::Converged,
        detail: long(1025),
        change: None,
    };
    cases.push(("a 1025-byte event detail", "fleet/r1/event", Kind::Event, bytes(&event)));
    let mut big = serde_json::to_value(telemetry("r1", "b1", 5)).expect("json");
    big["padding"] = long(70 * 1024).into();
    cases.push(("a 70 KiB message", "fleet/r1/telemetry", Kind::Telemetry, big.to_string().into_bytes()));
    let mut i = info("r1", "corners");
    i.config.throughput_min = 3.0;
    cases.push(("an info whose configuration is invalid", "fleet/r1/info", Kind::Info, bytes(&i)));
    let mut i = info("r1", "corners");
    i.freqs_khz = vec![2_035_200, 345_600];
    cases.push(("an info whose frequencies decrease", "fleet/r1/info", Kind::Info, bytes(&i)));
    let mut i = info("r1", "corners");
    i.app = long(65);
    cases.push(("an info with a 65-byte app", "fleet/r1/info", Kind::Info, bytes(&i)));
    for (what, key, kind, payload) in &cases {
        let before = stats.rejected.load(Ordering::Relaxed);
        sink.message(key, *kind, payload);
        assert_eq!(stats.rejected.load(Ordering::Relaxed), before + 1, "{what} was not refused");
    }
    let snap = stats.snapshot();
    let r1 = &snap.robots["r1"];
    assert_eq!(r1.rejected, cases.len() as u64, "refusals of a known robot are its own: {r1:?}");
    let last = r1.last_error.as_deref().unwrap_or_default();
    assert!(last.contains("app must be at most 64 bytes"), "the last refusal is named: {last}");
    let reasons: Vec<&str> = snap.recent_refusals.iter().map(|r| r.error.as_str()).collect();
    // A refused name is quoted cut to 64 characters, whatever its length.
    assert!(
        reasons.iter().any(|r| r.contains(&format!("got \"{}\"", "x".repeat(64))) && !r.contains(&"x".repeat(65))),
        "{reasons:#?}"
    );
    for needle in [
        "controller must be one of",
        "from the server's clock",
        "detail must be at most 1024",
        "over the limit",
        "config throughput_min",
    ] {
        assert!(reasons.iter().any(|r| r.contains(needle)), "no refusal says {needle:?}: {reasons:#?}");
    }

    // 5,000 keys that name no robot, and 5,000 valid ids that never stored anything.
    for n in 0..5_000 {
        sink.message(&format!("fleet/GARBAGE-{n:05}/telemetry"), Kind::Telemetry, b"{\"schema\":2}");
        sink.message(&format!("fleet/ghost-{n:05}/telemetry"), Kind::Telemetry, b"not json");
    }
    let snap = stats.snapshot();
    assert_eq!(snap.unattributed_rejected, 10_000);
    assert_eq!(snap.robots.len(), 1, "no counters per bad key: {:?}", snap.robots.keys().take(5).collect::<Vec<_>>());
    assert!(snap.recent_refusals.len() <= server::ingest::RECENT_REFUSALS);

    // Still healthy: a valid sample after all that is stored; nothing refused was.
    sink.message("fleet/r1/telemetry", Kind::Telemetry, &bytes(&telemetry("r1", "b1", 6)));
    wait_until(WAIT, "the sample after the flood stored", || stats.stored.load(Ordering::Relaxed) == 2).await;
    assert_eq!(db.telemetry_count().await.expect("count"), 2);
    assert_eq!(db.robots_full().await.expect("robots").len(), 1, "no robot row for a refused key");
    let r = db.robot("r1").await.expect("db").expect("r1");
    assert!(
        r.info_json.as_deref().is_some_and(|j| j.contains("\"throughput_min\":1.0")),
        "the refused info replaced nothing"
    );
    assert!(db.event_kinds_of("r1").await.expect("events").is_empty());

    // /metrics stays small after 10,000 bad keys: a fixed number of series plus a few per robot.
    let state = state(&db, stats.clone(), Tokens::in_memory());
    let metrics = call(&state, "GET", "/metrics", None, None).await;
    let series = metrics.body.lines().filter(|l| !l.starts_with('#') && !l.is_empty()).count();
    assert!(series < 40, "{series} series:\n{}", metrics.body);
    assert!(
        metrics.body.contains("fleet_ingest_rejected_messages_total{robot=\"(unattributed)\"} 10000"),
        "{}",
        metrics.body
    );
    let ready = call(&state, "GET", "/readyz", None, None).await;
    assert_eq!(ready.status, 200, "{}", ready.body);
}

#[tokio::test]
async fn a_message_that_cannot_be_stored_is_set_aside_and_the_rest_flows() {
    let (db, _dir) = temp_db().await;
    // What makes a message unstorable here is the database's own refusal of its content (a
    // trigger, as a CHECK constraint added by a later migration would): a real SQLite error.
    sqlx::query(
        "CREATE TRIGGER poison BEFORE INSERT ON events WHEN NEW.detail = 'poison' \
         BEGIN SELECT RAISE(ABORT, 'poisoned row'); END",
    )
    .execute(db.pool())
    .await
    .expect("trigger");
    let (ingest, sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let stats = ingest.stats();
    let event = |seq, detail: &str| EventMsg {
        schema: SCHEMA_VERSION,
        robot: "r1".into(),
        boot: "b1".into(),
        seq,
        t_ms: proto::clock::now_ms(),
        kind: EventKind::Converged,
        detail: detail.into(),
        change: None,
    };
    sink.message("fleet/r1/event", Kind::Event, &bytes(&event(0, "fine")));
    sink.message("fleet/r1/event", Kind::Event, &bytes(&event(1, "poison")));
    for seq in 0..50 {
        sink.message("fleet/r1/telemetry", Kind::Telemetry, &bytes(&telemetry("r1", "b1", seq)));
    }
    sink.message("fleet/r1/event", Kind::Event, &bytes(&event(2, "fine too")));
    wait_until(WAIT, "the batch stored around the poisoned message", || {
        stats.stored.load(Ordering::Relaxed) == 50 && stats.set_aside.load(Ordering::Relaxed) == 1
    })
    .await;
    let kinds = db.event_kinds_of("r1").await.expect("events");
    assert_eq!(kinds.iter().map(|(_, d)| d.as_str()).collect::<Vec<_>>(), ["fine", "fine too"]);
    assert_eq!(db.telemetry_count().await.expect("count"), 50);
    let state = state(&db, stats.clone(), Tokens::in_memory());
    let view = call(&state, "GET", "/api/v1/ingest", None, None).await.json();
    assert_eq!(view["set_aside_kept"], 1, "{view}");
    let kept = &view["set_aside_newest"][0];
    assert_eq!((kept["kind"].as_str(), kept["robot"].as_str()), (Some("event"), Some("r1")), "{view}");
    assert!(kept["error"].as_str().is_some_and(|e| e.contains("poisoned row")), "{view}");
    let payload: String =
        sqlx::query_scalar("SELECT payload FROM ingest_set_aside").fetch_one(db.pool()).await.expect("row");
    assert!(payload.contains("\"detail\":\"poison\""), "kept whole: {payload}");
    assert!(view["writer_failure"].is_null(), "the writer is not failing: {view}");
}

#[test]
fn readiness_is_503_with_the_reason_while_the_database_is_full() {
    // The writer retries a full database for ever (nothing is dropped), so this test's runtime is
    // shut down in the background at the end instead of waiting for it.
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build().expect("runtime");
    let dir = rt.block_on(async {
        let (db, dir) = temp_db().await;
        let size: i64 =
            sqlx::query_scalar("SELECT page_count * page_size FROM pragma_page_count(), pragma_page_size()")
                .fetch_one(db.pool())
                .await
                .expect("size");
        // Room for a few samples only: past it SQLite answers SQLITE_FULL, as a full disk would.
        let opts = IngestOptions { max_db_bytes: Some(size as u64 + 8 * 4096), ..IngestOptions::default() };
        let (ingest, sink) = Ingest::start(db.clone(), opts).await.expect("ingest");
        let stats = ingest.stats();
        let state = state(&db, stats.clone(), Tokens::in_memory());
        assert_eq!(call(&state, "GET", "/readyz", None, None).await.status, 200);
        let mut seq = 0;
        let deadline = std::time::Instant::now() + WAIT;
        while stats.writer_failure().is_none() {
            assert!(std::time::Instant::now() < deadline, "the database never filled ({seq} samples sent)");
            for _ in 0..200 {
                sink.message("fleet/r1/telemetry", Kind::Telemetry, &bytes(&telemetry("r1", "b1", seq)));
                seq += 1;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        let ready = call(&state, "GET", "/readyz", None, None).await;
        assert_eq!(ready.status, 503, "{}", ready.body);
        assert!(ready.body.contains("database or disk is full"), "the reason is given: {}", ready.body);
        let snap = stats.snapshot();
        assert_eq!(snap.rejected, 0, "nothing refused: it waits");
        assert!(snap.stored < seq, "what did not fit is queued, not counted as stored");
        let metrics = call(&state, "GET", "/metrics", None, None).await;
        assert!(metrics.body.contains("fleet_ingest_writer_failing 1"), "{}", metrics.body);
        std::mem::forget(ingest);
        dir
    });
    rt.shutdown_background();
    drop(dir);
}

/// A clock a test moves by hand.
#[derive(Debug)]
struct HandClock(std::sync::atomic::AtomicI64);

impl server::clock::Clock for HandClock {
    fn now_ms(&self) -> i64 {
        self.0.load(Ordering::SeqCst)
    }
}

/// The ingest's clock window follows the injected clock, not the machine's: a sample stamped by
/// the test's clock is stored, one a day and a minute behind it is refused, and once the clock is
/// moved a day forward the sample that was current is refused in turn.
#[tokio::test]
async fn the_clock_window_is_the_injected_clocks() {
    let (db, _dir) = temp_db().await;
    // Ten years ago: the machine's clock would refuse every sample of this test.
    let t0 = proto::clock::now_ms() - 10 * 365 * 86_400_000;
    let clock = std::sync::Arc::new(HandClock(std::sync::atomic::AtomicI64::new(t0)));
    let opts = IngestOptions { clock: clock.clone(), ..IngestOptions::default() };
    let (ingest, sink) = Ingest::start(db.clone(), opts).await.expect("ingest");
    let stats = ingest.stats();
    let at = |seq: u64, t_ms: i64| {
        let mut t = telemetry("r-clock", "b1", seq);
        t.t_ms = t_ms;
        bytes(&t)
    };
    sink.message(
        "fleet/r-clock/info",
        Kind::Info,
        &bytes(&proto::wire::Info { t_ms: t0, ..info("r-clock", "corners") }),
    );
    sink.message("fleet/r-clock/telemetry", Kind::Telemetry, &at(0, t0));
    sink.message("fleet/r-clock/telemetry", Kind::Telemetry, &at(1, t0 - 86_400_000 - 60_000));
    wait_until(WAIT, "the current sample stored", || stats.stored.load(Ordering::Relaxed) == 1).await;
    assert_eq!(stats.rejected.load(Ordering::Relaxed), 1, "the sample a day and a minute behind the clock");
    clock.0.store(t0 + 86_400_000 + 60_000, Ordering::SeqCst);
    sink.message("fleet/r-clock/telemetry", Kind::Telemetry, &at(2, t0));
    wait_until(WAIT, "the old sample refused", || stats.rejected.load(Ordering::Relaxed) == 2).await;
    let newest = stats.snapshot().recent_refusals.last().map(|r| r.t_ms);
    assert_eq!(newest, Some(t0 + 86_400_000 + 60_000), "refusals are timed by the injected clock");
    drop(sink);
    ingest.shutdown().await;
    assert_eq!(db.telemetry_count().await.expect("count"), 1);
}

#[tokio::test]
async fn an_absurd_reading_is_refused_and_reports_stay_finite() {
    let (db, _dir, _ingest, sink, stats) = ingest_with_r1().await;
    // Finite, but no rover draws it: two such rows made every sum over them infinite.
    for seq in [1, 2] {
        let mut t = telemetry("r1", "b1", seq);
        t.energy_j = Some(1e308);
        sink.message("fleet/r1/telemetry", Kind::Telemetry, &bytes(&t));
    }
    wait_until(WAIT, "both refused", || stats.rejected.load(Ordering::Relaxed) == 2).await;
    let r1 = stats.snapshot().robots["r1"].clone();
    let reason = r1.last_error.clone().unwrap_or_default();
    assert!(reason.contains("energy_j") && reason.contains("plausible maximum"), "{reason}");
    assert_eq!((r1.rejected, r1.stored), (2, 1), "{r1:?}");
    let state = state(&db, stats.clone(), Tokens::in_memory());
    let report = call(&state, "GET", "/api/v1/reports/energy?group_by=robot", None, None).await;
    assert_eq!(report.status, 200, "{}", report.body);
    let energy = report.json()["total"]["energy_j"].as_f64();
    assert!(energy.is_some_and(|e| e.is_finite() && e < 1e6), "{}", report.body);
    for uri in ["/api/v1/reports/energy?group_by=robot&format=csv", "/metrics", "/reports"] {
        let a = call(&state, "GET", uri, None, None).await;
        assert_eq!(a.status, 200, "{uri}: {}", a.body);
        for bad in ["inf", "NaN"] {
            assert!(!a.body.contains(bad), "{uri} shows {bad}:\n{}", a.body);
        }
    }

    // Rows stored before the bound existed (written past the ingest's checks): the report says
    // it cannot sum them and what to do, rather than showing an infinite figure.
    let mut writer = server::ingest::BatchWriter::new(&db).expect("writer");
    let absurd: Vec<server::ingest::Item> = [3, 4]
        .into_iter()
        .map(|seq| {
            let mut t = telemetry("r1", "b1", seq);
            t.energy_j = Some(1e308);
            server::ingest::Item::Telemetry(t)
        })
        .collect();
    writer.write(&absurd).expect("written past the checks");
    let report = call(&state, "GET", "/api/v1/reports/energy?group_by=robot", None, None).await;
    assert_eq!(report.status, 409, "{}", report.body);
    assert_eq!(report.json()["error"], "not_finite", "{}", report.body);
    assert!(report.body.contains("plausible ranges") && report.body.contains("set-aside"), "{}", report.body);
    let page = call(&state, "GET", "/reports", None, None).await;
    assert!(!page.body.contains("inf") && !page.body.contains("NaN"), "{}", page.body);

    // The repair: an operator sets the robot's rows of that range aside (audited); the report
    // sums what is left, the same as summing the rows left by hand.
    let mut tokens = Tokens::in_memory();
    let (olivia, vera) =
        (tokens.add("olivia", Role::Operator).expect("op"), tokens.add("vera", Role::Viewer).expect("viewer"));
    let state = server::http::AppState { tokens: std::sync::Arc::new(tokens), ..state };
    let rows = db.telemetry_of("r1").await.expect("rows");
    let absurd_t: Vec<i64> = rows.iter().filter(|r| r.energy_j == Some(1e308)).map(|r| r.t_ms).collect();
    let (from, to) = (absurd_t.iter().min().copied().expect("rows"), absurd_t.iter().max().copied().expect("rows") + 1);
    let body = |from: i64, to: i64, reason: &str| {
        serde_json::json!({ "from_ms": from, "to_ms": to, "reason": reason }).to_string()
    };
    let uri = "/api/v1/robots/r1/set-aside";
    // Refused, naming what is wrong, changing nothing.
    for (token, body, status, named) in [
        (Some(vera.as_str()), body(from, to, "x"), 403, "operator"),
        (Some(olivia.as_str()), body(to, from, "x"), 422, "to_ms"),
        (Some(olivia.as_str()), body(from, to, " "), 422, "reason"),
        (Some(olivia.as_str()), body(-1, to, "x"), 422, "from_ms"),
    ] {
        let a = call(&state, "POST", uri, token, Some(&body)).await;
        assert_eq!(a.status, status, "{body}: {}", a.body);
        assert!(a.body.contains(named), "{body}: {}", a.body);
    }
    let a = call(&state, "POST", "/api/v1/robots/nobody/set-aside", Some(&olivia), Some(&body(from, to, "x"))).await;
    assert_eq!(a.status, 404, "{}", a.body);
    assert_eq!(db.telemetry_of("r1").await.expect("rows").len(), rows.len(), "nothing moved by a refusal");
    let a = call(&state, "POST", uri, Some(&olivia), Some(&body(from, to, "1e308 J before the bound"))).await;
    assert_eq!(a.status, 200, "{}", a.body);
    // A valid row stored in the same milliseconds is in the range too, and moves with them.
    let moved = a.json()["telemetry"].as_u64().expect("telemetry moved");
    assert!(moved >= 2, "{}", a.body);
    let left = db.telemetry_of("r1").await.expect("rows");
    assert!(left.iter().all(|r| r.energy_j != Some(1e308)), "no absurd row left");
    let report = call(&state, "GET", "/api/v1/reports/energy?group_by=robot", None, None).await;
    assert_eq!(report.status, 200, "{}", report.body);
    let by_hand: f64 = left.iter().filter_map(|r| r.energy_j).sum();
    let summed = report.json()["total"]["energy_j"].as_f64().expect("energy");
    assert!((summed - by_hand).abs() < 1e-9 * by_hand.max(1.0), "report {summed} J, rows {by_hand} J");
    // Today's figure (the day rollups, summed again from the hours) too.
    let day = proto::clock::now_ms().div_euclid(86_400_000) * 86_400_000;
    let today_by_hand: f64 = left.iter().filter(|r| r.t_ms >= day).filter_map(|r| r.energy_j).sum();
    let today = call(&state, "GET", "/api/v1/robots/r1", None, None).await.json();
    let today = today["energy_today_j"].as_f64().expect("energy today");
    assert!((today - today_by_hand).abs() < 1e-9 * today_by_hand.max(1.0), "today {today} J, rows {today_by_hand} J");
    let audit = call(&state, "GET", "/api/v1/audit?robot=r1", None, None).await.json();
    let entry = audit["items"].as_array().into_iter().flatten().find(|a| a["outcome"] == "set_aside").cloned();
    let entry = entry.unwrap_or_else(|| panic!("a set_aside audit row: {audit}"));
    assert_eq!(entry["actor"], "olivia", "{entry}");
    assert!(entry["detail"].as_str().is_some_and(|d| d.contains("1e308 J before the bound")), "{entry}");
    let ingest = call(&state, "GET", "/api/v1/ingest", None, None).await.json();
    assert!(ingest["set_aside_kept"].as_i64().is_some_and(|n| n >= moved as i64), "kept whole: {ingest}");
}
