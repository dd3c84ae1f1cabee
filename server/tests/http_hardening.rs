//! The HTTP surface against a hostile client: integers out of range are 422 (never a 500 or a
//! wrapped value), report cells cannot run as spreadsheet formulas, fleet defaults are checked
//! against every robot's grid, pages carry security headers, sign-in is throttled, and a token
//! removed from the file stops working without a restart. Real router, real SQLite file.

mod common;

use common::*;
use server::auth::{Role, Tokens};
use server::ingest::{BatchWriter, Ingest, IngestOptions, Item};
use std::time::Duration;

async fn fleet_with_one_robot(app: &str) -> (server::http::AppState, tempfile::TempDir, String) {
    let (db, dir) = temp_db().await;
    let (ingest, _sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let info = info("r1", app);
    let json = serde_json::to_string(&info).expect("json");
    let mut writer = BatchWriter::new(&db).expect("writer");
    let samples: Vec<Item> = (0..3).map(|seq| Item::Telemetry(telemetry("r1", "b1", seq))).collect();
    writer.write(&[Item::Info(info, json)]).expect("info");
    writer.write(&samples).expect("samples");
    let mut tokens = Tokens::in_memory();
    let token = tokens.add("olivia", Role::Operator).expect("token");
    (state(&db, ingest.stats(), tokens), dir, token)
}

#[tokio::test]
async fn integers_out_of_range_are_422_naming_the_parameter() {
    let (state, _dir, _) = fleet_with_one_robot("corners").await;
    let extremes = "from=-9223372036854775808&to=9223372036854775807";
    for (uri, field) in [
        (format!("/api/v1/robots/r1/telemetry?{extremes}"), "from"),
        (format!("/api/v1/robots/r1/probes?{extremes}"), "from"),
        (format!("/api/v1/robots/r1/events?{extremes}"), "from"),
        (format!("/api/v1/reports/energy?{extremes}"), "from"),
        (format!("/api/v1/audit?{extremes}"), "from"),
        ("/api/v1/robots/r1/telemetry?from=0&to=10&step=0".into(), "step"),
        ("/api/v1/robots/r1/telemetry?from=0&to=10&step=-5".into(), "step"),
        ("/api/v1/robots/r1/telemetry?to=99999999999999999999".into(), "to"),
        ("/api/v1/fleet/estimate?entropy=6&distance_m=1e308".into(), "distance_m"),
        ("/api/v1/fleet/estimate?entropy=NaN&distance_m=10".into(), "entropy"),
        ("/api/v1/robots/r1/surface?since=-1".into(), "since"),
        ("/api/v1/reports/energy?group_by=robot%00".into(), "group_by"),
    ] {
        let a = call(&state, "GET", &uri, None, None).await;
        assert_eq!(a.status, 422, "{uri}: {}", a.body);
        let fields = a.fields();
        assert!(fields.iter().any(|f| f == field), "{uri} names {field}: {}", a.body);
    }
}

#[tokio::test]
async fn reports_are_honest_when_empty_and_safe_as_csv() {
    let (state, _dir, _) = fleet_with_one_robot("=HYPERLINK(\"http://evil\",\"x\")").await;
    // An empty window: zero totals, no baseline (not -0.0).
    let empty = call(&state, "GET", "/api/v1/reports/energy?from=0&to=60000", None, None).await.json();
    assert_eq!(empty["groups"].as_array().map(Vec::len), Some(0), "{empty}");
    assert!(empty["total"]["baseline_hs"].is_null() && empty["total"]["no_baseline"].is_null(), "{empty}");
    assert_eq!(empty["total"]["energy_j"].to_string(), "0.0", "{empty}");
    let csv = call(&state, "GET", "/api/v1/reports/energy?group_by=app&format=csv", None, None).await;
    assert_eq!(csv.status, 200, "{}", csv.body);
    let row = csv.body.lines().nth(1).expect("a group row");
    assert!(row.starts_with("operation,\"'=HYPERLINK("), "the formula is neutralised: {}", csv.body);
    assert!(!csv.body.split([',', '\n']).any(|cell| cell.starts_with('=')), "{}", csv.body);
}

#[tokio::test]
async fn fleet_defaults_are_checked_against_every_grid() {
    let (state, _dir, token) = fleet_with_one_robot("corners").await;
    let put = |body: &'static str| call(&state, "PUT", "/api/v1/fleet/config", Some(&token), Some(body));
    let a = put(r#"{"pinned": {"freq_khz": 5, "speed_mps": -1}}"#).await;
    assert_eq!(a.status, 422, "{}", a.body);
    let fields = a.fields();
    assert!(fields.contains(&"pinned.speed_mps".to_owned()), "{}", a.body);
    // On the grid's ranges but not one of r1's values.
    let a = put(r#"{"safe_freq_khz": 345601}"#).await;
    assert_eq!(a.status, 422, "{}", a.body);
    assert!(a.body.contains("robot r1's grid"), "names the robot: {}", a.body);
    // One ULP above the maximum is above it (numbers are parsed correctly rounded).
    let a = put(r#"{"energy_threshold": 100.00000000000001}"#).await;
    assert_eq!(a.status, 422, "{}", a.body);
    let a = put(r#"{"safe_freq_khz": 1267200, "settle_ms": 800}"#).await;
    assert_eq!(a.status, 200, "{}", a.body);
    // A body that is not an object is refused (serde would read a struct from an array).
    let a = put("[null, null]").await;
    assert_eq!(a.status, 400, "{}", a.body);
    let get = call(&state, "GET", "/api/v1/fleet/config", None, None).await.json();
    assert_eq!(get["defaults"]["settle_ms"], 800, "only the valid change landed: {get}");
}

#[tokio::test]
async fn pages_carry_security_headers_and_sign_in_is_throttled() {
    let (state, _dir, token) = fleet_with_one_robot("corners").await;
    let page = call(&state, "GET", "/", None, None).await;
    assert_eq!(page.status, 200);
    let header = |a: &Answer, name: &str| a.headers.get(name).and_then(|v| v.to_str().ok()).unwrap_or("").to_owned();
    assert!(header(&page, "content-security-policy").contains("script-src 'self'"), "{:?}", page.headers);
    assert_eq!(header(&page, "x-frame-options"), "DENY");
    assert_eq!(header(&page, "x-content-type-options"), "nosniff");
    assert!(!page.body.contains("<script>"), "no inline script for the policy to block");
    let api = call(&state, "GET", "/api/v1/robots", None, None).await;
    assert_eq!(header(&api, "x-frame-options"), "DENY");

    let login = |t: String| {
        let state = state.clone();
        async move {
            let req = axum::http::Request::post("/login")
                .header("content-type", "application/x-www-form-urlencoded")
                .body(axum::body::Body::from(format!("token={t}")))
                .expect("request");
            use tower::ServiceExt;
            let res = server::http::app(state).oneshot(req).await.expect("infallible");
            (res.status(), res.headers().clone())
        }
    };
    for _ in 0..server::http::throttle::FAILURES {
        assert_eq!(login("fe_wrong".into()).await.0, 401);
    }
    let (status, headers) = login("fe_wrong".into()).await;
    assert_eq!(status, 429, "a wrong token waits once the address is locked");
    assert!(headers.get("retry-after").is_some());
    assert_eq!(login(token.clone()).await.0, 303, "the right token still signs in");
    // Secure cookies when served over TLS.
    let mut secure = state.clone();
    secure.web = server::http::WebSettings { secure_cookie: true, ..Default::default() };
    let req = axum::http::Request::post("/login")
        .header("content-type", "application/x-www-form-urlencoded")
        .body(axum::body::Body::from(format!("token={token}")))
        .expect("request");
    use tower::ServiceExt;
    let res = server::http::app(secure).oneshot(req).await.expect("infallible");
    let cookie = res.headers().get("set-cookie").and_then(|v| v.to_str().ok()).unwrap_or("");
    assert!(cookie.contains("HttpOnly") && cookie.contains("Secure"), "{cookie}");
}

#[tokio::test]
async fn a_removed_token_stops_working_without_a_restart() {
    let (db, dir) = temp_db().await;
    let (ingest, _sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let path = dir.path().join("tokens.jsonl");
    let mut cli = Tokens::load(&path).expect("tokens");
    let alice = cli.add("alice", Role::Viewer).expect("add");
    let tokens = std::sync::Arc::new(Tokens::load(&path).expect("tokens"));
    let watch = tokio::spawn(tokens.clone().watch());
    let mut state = state(&db, ingest.stats(), Tokens::in_memory());
    state.tokens = tokens;
    state.public_read = false;
    assert_eq!(call(&state, "GET", "/api/v1/robots", Some(&alice), None).await.status, 200);
    cli.remove("alice").expect("remove");
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        let status = call(&state, "GET", "/api/v1/robots", Some(&alice), None).await.status;
        if status == 401 {
            break;
        }
        assert!(std::time::Instant::now() < deadline, "still {status} 10 s after the token was removed");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    watch.abort();
}

/// A robot whose first command query finds no queryable (as during a route change), then answers.
#[derive(Debug, Default)]
struct SecondTime(std::sync::atomic::AtomicUsize);

impl server::service::FleetLink for SecondTime {
    fn push_config(
        &self,
        robot: &str,
        p: &proto::wire::ConfigProposal,
    ) -> futures::future::BoxFuture<'static, Result<proto::wire::ConfigReply, server::service::LinkError>> {
        NoRobots.push_config(robot, p)
    }
    fn survey(
        &self,
        robot: &str,
        _actor: &str,
    ) -> futures::future::BoxFuture<'static, Result<proto::wire::CommandReply, server::service::LinkError>> {
        let first = self.0.fetch_add(1, std::sync::atomic::Ordering::SeqCst) == 0;
        let key = proto::wire::key(robot, "command");
        Box::pin(async move {
            if first {
                Err(server::service::LinkError::NoReply(key))
            } else {
                Ok(proto::wire::CommandReply::Accepted {
                    schema: proto::wire::SCHEMA_VERSION,
                    detail: "6 cells".into(),
                })
            }
        })
    }
}

#[tokio::test]
async fn a_survey_whose_query_found_no_robot_is_asked_once_more() {
    let (mut state, dir, token) = fleet_with_one_robot("corners").await;
    let db = server::db::Db::open(&format!("sqlite://{}", dir.path().join("fleet.db").display()))
        .await
        .expect("the same file");
    let mut writer = BatchWriter::new(&db).expect("writer");
    writer.write(&[Item::Presence { robot: "r1".into(), online: true, t_ms: 1 }]).expect("online");
    let link = std::sync::Arc::new(SecondTime::default());
    state.fleet = state.fleet.with_link(link.clone());
    let a = call(&state, "POST", "/api/v1/robots/r1/survey", Some(&token), None).await;
    assert_eq!(a.status, 202, "{}", a.body);
    assert_eq!(link.0.load(std::sync::atomic::Ordering::SeqCst), 2, "asked twice");
    // A robot that never answers is still a 504 after the second try.
    state.fleet = state.fleet.with_link(std::sync::Arc::new(NoRobots));
    let a = call(&state, "POST", "/api/v1/robots/r1/survey", Some(&token), None).await;
    assert_eq!(a.status, 504, "{}", a.body);
}
