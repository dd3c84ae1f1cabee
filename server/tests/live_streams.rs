//! The live pages' server push over the real router and a real SQLite file: a robot's stream sends
//! the samples stored after it opened (and only those), its state and its new events; streams are
//! bounded (the one past the limit is a 503, and a closed one frees its place); closing them ends
//! every open stream, so a graceful stop does not wait on them.

mod common;

use axum::body::Body;
use axum::http::Request;
use common::*;
use http_body_util::BodyExt;
use proto::wire::{EventKind, EventMsg, SCHEMA_VERSION};
use server::http::live::MAX_STREAMS;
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
async fn streams_are_bounded_and_end_when_the_server_stops() {
    let (db, _dir) = temp_db().await;
    let (ingest, _sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let state = state(&db, ingest.stats(), Default::default());
    let mut open_streams = Vec::new();
    for _ in 0..MAX_STREAMS {
        let res = open(&state, "/api/v1/stream/fleet").await;
        assert_eq!(res.status(), 200);
        open_streams.push(res.into_body());
    }
    let refused = open(&state, "/api/v1/stream/fleet").await;
    assert_eq!(refused.status(), 503, "stream {} of {MAX_STREAMS}", MAX_STREAMS + 1);
    let body = refused.into_body().collect().await.expect("body").to_bytes();
    assert!(String::from_utf8_lossy(&body).contains("live streams are open"), "{body:?}");
    // One closed: its place is free again (the permit goes with the stream's task).
    drop(open_streams.pop());
    let again = tokio::time::timeout(T, async {
        loop {
            let res = open(&state, "/api/v1/stream/fleet").await;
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
    assert_eq!(open(&state, "/api/v1/stream/fleet").await.status(), 503, "no new stream once closed");
}
