//! The live pages' server push over the real router and a real SQLite file: a robot's stream sends
//! the samples stored after it opened (and only those), its state and its new events; streams are
//! shared fairly (a holder's cap, an operators' reserve, the one past the limit is a 503, and a
//! closed one frees its place); a revoked token's stream ends; the fleet stream sends what changed;
//! a client that does not read is dropped; closing them ends every open stream, so a graceful stop
//! does not wait on them.

mod common;

use axum::body::Body;
use axum::http::Request;
use common::*;
use http_body_util::BodyExt;
use proto::wire::{EventKind, EventMsg, SCHEMA_VERSION};
use server::auth::Role;
use server::http::live::{MAX_STREAMS, OPERATOR_RESERVE, PER_HOLDER};
use server::http::{AppState, app};
use server::ingest::{BatchWriter, Ingest, IngestOptions, Item};
use std::time::Duration;
use tower::ServiceExt;

const T: Duration = Duration::from_secs(10);

async fn open(state: &AppState, uri: &str) -> axum::response::Response {
    let req = Request::builder().uri(uri).body(Body::empty()).expect("request");
    tokio::time::timeout(T, app(state.clone()).oneshot(req)).await.expect("answered").expect("infallible")
}

/// Reads the stream until an event named `name` arrives; its data as JSON.
async fn next_event(body: &mut Body, name: &str) -> serde_json::Value {
    let mut text = String::new();
    let deadline = tokio::time::Instant::now() + T;
    loop {
        let frame = tokio::time::timeout_at(deadline, body.frame())
            .await
            .unwrap_or_else(|_| panic!("no {name} event within {T:?}; got:\n{text}"))
            .expect("the stream is open")
            .expect("a frame");
        if let Some(data) = frame.data_ref() {
            text.push_str(&String::from_utf8_lossy(data));
        }
        for block in text.split("\n\n") {
            let mut lines = block.lines();
            if lines.next() == Some(&format!("event: {name}")) {
                let data: String = lines.filter_map(|l| l.strip_prefix("data: ")).collect();
                return serde_json::from_str(&data).unwrap_or_else(|e| panic!("{name} data is not JSON ({e}): {data}"));
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_stream_pushes_what_is_stored_after_it_opened() {
    let (db, _dir) = temp_db().await;
    let (ingest, _sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let state = state(&db, ingest.stats(), Default::default());
    let mut w = BatchWriter::new(&db).expect("writer");
    let i = info("r1", "corners");
    let json = serde_json::to_string(&i).expect("json");
    let mut old = telemetry("r1", "b1", 0);
    old.t_ms -= 60_000;
    w.write(&[Item::Info(i, json), Item::Telemetry(old)]).expect("history");
    let res = open(&state, "/api/v1/robots/r1/stream").await;
    assert_eq!(res.status(), 200);
    assert_eq!(res.headers()["content-type"], "text/event-stream");
    let mut body = res.into_body();
    let robot = next_event(&mut body, "state").await;
    assert_eq!(robot["id"], "r1", "{robot}");
    next_event(&mut body, "heartbeat").await;
    // A sample and an event stored now arrive; the minute-old one is history, not pushed.
    let mut fresh = telemetry("r1", "b1", 1);
    fresh.t_ms += 500;
    fresh.cpu_w = Some(1.25);
    let event = EventMsg {
        schema: SCHEMA_VERSION,
        robot: "r1".into(),
        boot: "b1".into(),
        seq: 0,
        t_ms: fresh.t_ms,
        kind: EventKind::RetuneStarted,
        detail: "EntropyShift".into(),
        change: None,
    };
    w.write(&[Item::Telemetry(fresh.clone()), Item::Event(event)]).expect("fresh");
    let points = next_event(&mut body, "telemetry").await;
    let points = points.as_array().expect("points");
    assert_eq!(points.len(), 1, "only what came after the stream opened: {points:?}");
    assert_eq!((points[0]["t_ms"].as_i64(), points[0]["cpu_w"].as_f64()), (Some(fresh.t_ms), Some(1.25)));
    assert_eq!(points[0]["j_per_m"], 3.5 / 0.2, "{points:?}");
    let events = next_event(&mut body, "events").await;
    assert_eq!(events[0]["kind"], "retune_started", "{events}");
    // An unknown robot is a 404, a bad cursor a 422.
    assert_eq!(open(&state, "/api/v1/robots/nobody/stream").await.status(), 404);
    assert_eq!(open(&state, "/api/v1/robots/r1/stream?after_ms=-1").await.status(), 422);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn streams_are_shared_fairly_and_end_when_the_server_stops() {
    let (db, _dir) = temp_db().await;
    let (ingest, _sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let mut tokens = server::auth::Tokens::in_memory();
    let viewers: Vec<String> =
        (0..9).map(|i| tokens.add(&format!("viewer-{i}"), Role::Viewer).expect("viewer")).collect();
    let operators: Vec<String> =
        (0..3).map(|i| tokens.add(&format!("operator-{i}"), Role::Operator).expect("operator")).collect();
    let state = state(&db, ingest.stats(), tokens);
    let mut open_streams = Vec::new();
    // One viewer holds PER_HOLDER at most (a person's tabs).
    for _ in 0..PER_HOLDER {
        open_streams.push(expect_open(&state, Some(&viewers[0])).await);
    }
    expect_refused(&state, Some(&viewers[0]), &format!("you hold {PER_HOLDER} live streams")).await;
    // Viewers together, anonymous readers too, stop short of the operators' reserve.
    'viewers: for v in &viewers[1..] {
        for _ in 0..PER_HOLDER {
            if state.web.streams.in_use() == MAX_STREAMS - OPERATOR_RESERVE {
                break 'viewers;
            }
            open_streams.push(expect_open(&state, Some(v)).await);
        }
    }
    assert_eq!(state.web.streams.in_use(), MAX_STREAMS - OPERATOR_RESERVE);
    expect_refused(&state, Some(&viewers[8]), "kept for operators").await;
    expect_refused(&state, None, "kept for operators").await;
    // The operators' reserve: an operator's stream opens, up to the whole limit.
    for o in &operators[..2] {
        for _ in 0..PER_HOLDER {
            open_streams.push(expect_open(&state, Some(o)).await);
        }
    }
    assert_eq!(state.web.streams.in_use(), MAX_STREAMS);
    expect_refused(&state, Some(&operators[2]), &format!("{MAX_STREAMS} live streams are open")).await;
    // One closed: its place is free again (the permit goes with the stream's task).
    drop(open_streams.pop());
    let again = tokio::time::timeout(T, async {
        loop {
            let res = open_as(&state, "/api/v1/stream/fleet", Some(&operators[2])).await;
            if res.status() == 200 {
                return res.into_body();
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await
    .expect("a place freed within 10 s");
    open_streams.push(again);
    // Closing ends every stream: each body reaches its end.
    state.web.streams.close();
    for mut body in open_streams {
        let end = tokio::time::timeout(T, async {
            while let Some(frame) = body.frame().await {
                frame.expect("a frame");
            }
        })
        .await;
        assert!(end.is_ok(), "a stream still open {T:?} after the close");
    }
    assert_eq!(open_as(&state, "/api/v1/stream/fleet", Some(&operators[2])).await.status(), 503, "none once closed");
}

async fn open_as(state: &AppState, uri: &str, token: Option<&str>) -> axum::response::Response {
    let mut req = Request::builder().uri(uri);
    if let Some(t) = token {
        req = req.header("authorization", format!("Bearer {t}"));
    }
    let req = req.body(Body::empty()).expect("request");
    tokio::time::timeout(T, app(state.clone()).oneshot(req)).await.expect("answered").expect("infallible")
}

async fn expect_open(state: &AppState, token: Option<&str>) -> Body {
    let res = open_as(state, "/api/v1/stream/fleet", token).await;
    assert_eq!(res.status(), 200, "stream {} refused", state.web.streams.in_use() + 1);
    res.into_body()
}

async fn expect_refused(state: &AppState, token: Option<&str>, why: &str) {
    let res = open_as(state, "/api/v1/stream/fleet", token).await;
    assert_eq!(res.status(), 503, "with {} open", state.web.streams.in_use());
    let body = res.into_body().collect().await.expect("body").to_bytes();
    assert!(String::from_utf8_lossy(&body).contains(why), "{why}: {body:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_revoked_tokens_stream_ends_within_a_second_of_the_revocation() {
    let (db, dir) = temp_db().await;
    let (ingest, _sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let path = dir.path().join("tokens.jsonl");
    let mut cli = server::auth::Tokens::load(&path).expect("tokens");
    let alice = cli.add("alice", Role::Viewer).expect("add");
    let tokens = std::sync::Arc::new(server::auth::Tokens::load(&path).expect("tokens"));
    let watch = tokio::spawn(tokens.clone().watch());
    let mut taken = tokens.changes();
    let mut state = state(&db, ingest.stats(), server::auth::Tokens::in_memory());
    state.tokens = tokens;
    state.public_read = false;
    let mut body = expect_open(&state, Some(&alice)).await;
    next_event(&mut body, "heartbeat").await;
    let revoked = tokio::time::Instant::now();
    cli.remove("alice").expect("remove");
    let reloaded = tokio::spawn(async move {
        taken.changed().await.expect("the server takes the new file");
        tokio::time::Instant::now()
    });
    // The stream is read meanwhile (a client that reads), so what ends it is the revocation.
    let ended = tokio::time::timeout(T, async {
        while let Some(frame) = body.frame().await {
            frame.expect("a frame");
        }
        tokio::time::Instant::now()
    })
    .await
    .expect("the stream ended");
    let reloaded = tokio::time::timeout(T, reloaded).await.expect("reloaded").expect("task");
    let refused = open_as(&state, "/api/v1/robots", Some(&alice)).await.status();
    assert_eq!(refused, 401, "the revoked token is refused");
    let (after, taken) = (ended - revoked, ended.saturating_duration_since(reloaded));
    println!(
        "a revoked token's stream ended {after:?} after the file changed, {taken:?} after the server took it \
         (it reads the file every {:?})",
        server::auth::RELOAD_EVERY
    );
    assert!(taken < Duration::from_secs(1), "{taken:?} after the revocation took effect");
    assert!(after < server::auth::RELOAD_EVERY + Duration::from_secs(1), "{after:?}");
    watch.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_fleet_stream_sends_what_changed_and_drops_a_client_that_does_not_read() {
    let (db, _dir) = temp_db().await;
    let (ingest, _sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let state = state(&db, ingest.stats(), Default::default());
    let mut w = BatchWriter::new(&db).expect("writer");
    for r in ["r1", "r2"] {
        let i = info(r, "corners");
        let json = serde_json::to_string(&i).expect("json");
        w.write(&[Item::Info(i, json), Item::Telemetry(telemetry(r, "b1", 0))]).expect("rows");
    }
    let mut body = expect_open(&state, None).await;
    let whole = next_event(&mut body, "fleet").await;
    assert_eq!(whole["robots"].as_array().map(Vec::len), Some(2), "{whole}");
    let mut fresh = telemetry("r1", "b1", 1);
    fresh.t_ms += 500;
    fresh.cpu_w = Some(1.75);
    w.write(&[Item::Telemetry(fresh)]).expect("a new sample of r1");
    let changes = next_event(&mut body, "fleet_changes").await;
    let changed: Vec<&str> =
        changes["changed"].as_array().into_iter().flatten().filter_map(|r| r["id"].as_str()).collect();
    assert_eq!(changed, ["r1"], "only r1 changed: {changes}");
    assert!(changes["totals"]["robots"] == 2 && changes["removed"] == serde_json::json!([]), "{changes}");
    // A client that never reads: its messages wait SLOW_CLIENT at most, then the stream is dropped
    // and its place freed.
    let unread = expect_open(&state, None).await;
    assert_eq!(state.web.streams.in_use(), 2);
    tokio::time::timeout(T + server::http::live::SLOW_CLIENT, async {
        while state.web.streams.in_use() > 1 {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await
    .expect("the unread stream was dropped");
    drop(unread);
    next_event(&mut body, "heartbeat").await;
}
