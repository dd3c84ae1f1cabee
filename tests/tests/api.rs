//! The REST API end to end: a real server (SQLite file, Zenoh on 127.0.0.1) with real or
//! protocol-level robots, over real HTTP.

use agent::bus::ZenohOptions;
use agent::wire::{self, ConfigReply, ConfigWire, Info, SCHEMA_VERSION, Telemetry};
use fleet_tests::fleet::{db_url, endpoint, eventually, fast, robot, server_with, within};
use fleet_tests::http::{Response, request};
use server::auth::{Role, Tokens};
use std::net::SocketAddr;
use std::time::Duration;

const T: Duration = Duration::from_secs(40);

fn peer(connect: &[String]) -> ZenohOptions {
    ZenohOptions { connect: connect.to_vec(), ..ZenohOptions::default() }
}

struct Keys {
    operator: String,
    viewer: String,
}

fn tokens() -> (Tokens, Keys) {
    let mut t = Tokens::in_memory();
    let operator = t.add("olivia", Role::Operator).expect("token");
    let viewer = t.add("victor", Role::Viewer).expect("token");
    (t, Keys { operator, viewer })
}

async fn get(addr: SocketAddr, path: &str, token: &str) -> Response {
    request(addr, "GET", path, Some(token), None).await
}

fn assert_error(r: &Response, status: u16, field: Option<&str>) {
    assert_eq!(r.status, status, "{r:?}");
    let v = r.json();
    assert!(v["error"].is_string() && v["detail"].is_string(), "error body: {}", r.body);
    if let Some(f) = field {
        let named = v["fields"].as_array().is_some_and(|fs| fs.iter().any(|x| x["field"] == f));
        assert!(named || v["detail"].as_str().is_some_and(|d| d.contains(f)), "field {f} named: {}", r.body);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_route_answers_and_every_bad_request_is_refused_with_the_reason() {
    let dir = tempfile::tempdir().expect("dir");
    let ep = endpoint();
    let (store, keys) = tokens();
    let srv = server_with(&db_url(dir.path()), &[], std::slice::from_ref(&ep), store, false).await;
    let addr = srv.http_addr;
    let r = robot(fast("r-api"), peer(std::slice::from_ref(&ep))).await;
    eventually(T, "robot online with telemetry and probes", || async {
        let v = get(addr, "/api/v1/robots/r-api", &keys.viewer).await;
        let probes = get(addr, "/api/v1/robots/r-api/probes", &keys.viewer).await;
        let ok = v.status == 200
            && v.json()["online"] == true
            && v.json()["freq_khz"].is_number()
            && probes.json()["items"].as_array().is_some_and(|a| a.len() >= 3);
        if ok { Ok(()) } else { Err((v.body, probes.body)) }
    })
    .await;

    // Authentication and roles.
    let anon = request(addr, "GET", "/api/v1/robots", None, None).await;
    assert_error(&anon, 401, None);
    assert_eq!(anon.header("www-authenticate"), Some("Bearer"));
    assert_error(&get(addr, "/api/v1/robots", "fe_wrong").await, 401, None);
    let put_as_viewer =
        request(addr, "PUT", "/api/v1/robots/r-api/config", Some(&keys.viewer), Some(r#"{"settle_ms": 600}"#)).await;
    assert_error(&put_as_viewer, 403, None);
    assert_error(&request(addr, "POST", "/api/v1/robots/r-api/survey", Some(&keys.viewer), None).await, 403, None);

    // Fleet state.
    let list = get(addr, "/api/v1/robots", &keys.viewer).await;
    assert_eq!(list.status, 200);
    let mine = list.json()["items"]
        .as_array()
        .expect("list")
        .iter()
        .find(|r| r["id"] == "r-api")
        .cloned()
        .expect("r-api listed");
    for key in
        ["online", "last_seen_ms", "app", "profile", "config", "entropy_bits", "throughput", "j_per_m_last_minute"]
    {
        assert!(!mine[key].is_null(), "{key} in {mine}");
    }
    assert_error(&get(addr, "/api/v1/robots/nope", &keys.viewer).await, 404, None);

    // Series.
    let series = get(addr, "/api/v1/robots/r-api/telemetry?step=1000", &keys.viewer).await;
    assert_eq!(series.status, 200, "{}", series.body);
    let points = series.json();
    let points = points.as_array().expect("points");
    assert!(!points.is_empty() && points.len() <= 3600, "{} points", points.len());
    assert_error(&get(addr, "/api/v1/robots/r-api/telemetry?step=1", &keys.viewer).await, 422, Some("step"));
    assert_error(&get(addr, "/api/v1/robots/r-api/telemetry?from=10&to=5", &keys.viewer).await, 422, Some("from"));
    assert_error(&get(addr, "/api/v1/robots/r-api/telemetry?colour=red", &keys.viewer).await, 422, Some("colour"));
    assert_error(&get(addr, "/api/v1/robots/r-api/telemetry?from=soon", &keys.viewer).await, 422, Some("from"));
    let events = get(addr, "/api/v1/robots/r-api/events", &keys.viewer).await.json();
    assert!(events["items"].as_array().expect("events").iter().any(|e| e["kind"] == "retune_started"), "{events}");

    // Surface.
    let surface = get(addr, "/api/v1/robots/r-api/surface", &keys.viewer).await;
    assert_eq!(surface.status, 200, "{}", surface.body);
    let s = surface.json();
    assert_eq!(s["cells"].as_array().expect("cells").len(), 12 * 13);
    assert!(
        s["cells"]
            .as_array()
            .expect("cells")
            .iter()
            .any(|c| c["samples"].as_i64() > Some(0) && c["j_per_m"].is_number())
    );
    assert!(s["optimum"]["feasible"] == true, "the optimum loses no events: {}", s["optimum"]);
    assert!(!s["scenes"].as_array().expect("scenes").is_empty(), "the scenes seen: {s}");
    assert_error(&get(addr, "/api/v1/robots/r-api/surface?entropy=abc", &keys.viewer).await, 422, Some("entropy"));
    assert_error(&get(addr, "/api/v1/robots/r-api/surface?entropy=-3", &keys.viewer).await, 422, Some("entropy"));

    // Mission planner.
    let e = get(addr, "/api/v1/robots/r-api/estimate?entropy=5.73&distance_m=100", &keys.viewer).await;
    assert_eq!(e.status, 200, "{}", e.body);
    let est = &e.json()["estimate"];
    assert!(est["j_per_m"].as_f64() > Some(0.0), "{est}");
    assert!((est["energy_j"].as_f64().expect("energy") - 100.0 * est["j_per_m"].as_f64().expect("jpm")).abs() < 1e-6);
    assert_eq!(est["source"], "measured_optimum", "{est}");
    assert!(est["samples"].as_i64() > Some(0) && est["confidence"].is_string(), "{est}");
    assert_error(
        &get(addr, "/api/v1/robots/r-api/estimate?entropy=5.7&distance_m=-1", &keys.viewer).await,
        422,
        Some("distance_m"),
    );
    assert_error(&get(addr, "/api/v1/robots/r-api/estimate?distance_m=10", &keys.viewer).await, 422, Some("entropy"));
    let ranked = get(addr, "/api/v1/fleet/estimate?entropy=5.73&distance_m=50", &keys.viewer).await;
    assert_eq!(ranked.status, 200, "{}", ranked.body);
    assert_eq!(ranked.json()["ranked"][0]["robot"], "r-api");

    // Configuration: invalid values are refused field by field and change nothing.
    let before = get(addr, "/api/v1/robots/r-api/config", &keys.viewer).await.json();
    assert_eq!(before["reported"]["controller"], "frontier", "{before}");
    let bad = request(
        addr,
        "PUT",
        "/api/v1/robots/r-api/config",
        Some(&keys.operator),
        Some(r#"{"entropy_threshold": -1, "safe_freq_khz": 123, "settle_ms": 700}"#),
    )
    .await;
    assert_error(&bad, 422, Some("entropy_threshold"));
    assert_error(&bad, 422, Some("safe_freq_khz"));
    let unknown =
        request(addr, "PUT", "/api/v1/robots/r-api/config", Some(&keys.operator), Some(r#"{"speed": 3}"#)).await;
    assert_error(&unknown, 422, Some("speed"));
    let huge = format!(r#"{{"controller": "{}"}}"#, "x".repeat(100_000));
    assert_error(
        &request(addr, "PUT", "/api/v1/robots/r-api/config", Some(&keys.operator), Some(&huge)).await,
        413,
        None,
    );
    let syntax = request(addr, "PUT", "/api/v1/robots/r-api/config", Some(&keys.operator), Some("{not json")).await;
    assert_error(&syntax, 400, None);
    for not_finite in
        [r#"{"entropy_threshold": NaN}"#, r#"{"entropy_threshold": 1e999}"#, r#"{"energy_threshold": Infinity}"#]
    {
        let r = request(addr, "PUT", "/api/v1/robots/r-api/config", Some(&keys.operator), Some(not_finite)).await;
        let field = if not_finite.contains("energy") { "energy_threshold" } else { "entropy_threshold" };
        assert_error(&r, 422, Some(field));
    }
    let oracle =
        request(addr, "PUT", "/api/v1/robots/r-api/config", Some(&keys.operator), Some(r#"{"controller": "oracle"}"#))
            .await;
    assert_error(&oracle, 422, Some("controller"));
    let after = get(addr, "/api/v1/robots/r-api/config", &keys.viewer).await.json();
    assert_eq!(after, before, "a refused change changes nothing");

    // A valid change is applied by the robot and shows in the next telemetry and the audit.
    let ok = request(
        addr,
        "PUT",
        "/api/v1/robots/r-api/config",
        Some(&keys.operator),
        Some(r#"{"controller": "paper", "settle_ms": 700}"#),
    )
    .await;
    assert_eq!(ok.status, 200, "{}", ok.body);
    assert_eq!(ok.json()["config"]["controller"], "paper");
    assert_eq!(ok.json()["config"]["settle_ms"], 700);
    eventually(T, "telemetry from the paper controller", || async {
        let v = get(addr, "/api/v1/robots/r-api", &keys.viewer).await.json();
        if v["controller"] == "paper" { Ok(()) } else { Err(v["controller"].clone()) }
    })
    .await;
    // The applied row is the robot's own account (its event): the robot the bus authenticated is
    // the actor, the operator it names only a claim. The invalid one is the server's, verified.
    let audit = eventually(T, "the robot's account of the change in the audit", || async {
        let audit = get(addr, "/api/v1/audit?robot=r-api", &keys.viewer).await.json();
        let applied = audit["items"].as_array().into_iter().flatten().any(|a| a["outcome"] == "applied");
        if applied { Ok(audit) } else { Err(audit) }
    })
    .await;
    let rows = audit["items"].as_array().expect("audit");
    let row =
        |outcome: &str| rows.iter().find(|a| a["outcome"] == outcome).unwrap_or_else(|| panic!("{outcome}: {audit}"));
    let provenance = |a: &serde_json::Value| (a["source"].clone(), a["actor"].clone(), a["claimed_actor"].clone());
    assert_eq!(provenance(row("applied")), ("robot".into(), "r-api".into(), "olivia".into()), "{audit}");
    assert_eq!(provenance(row("invalid")), ("server".into(), "olivia".into(), serde_json::Value::Null), "{audit}");

    // Survey.
    let survey = request(addr, "POST", "/api/v1/robots/r-api/survey", Some(&keys.operator), None).await;
    assert_eq!(survey.status, 202, "{}", survey.body);
    eventually(T, "survey progress events", || async {
        let ev = get(addr, "/api/v1/robots/r-api/events?limit=10000", &keys.viewer).await.json();
        let kinds: Vec<String> = ev["items"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|e| e["kind"].as_str().map(str::to_owned))
            .collect();
        if kinds.contains(&"survey_started".to_owned()) && kinds.contains(&"survey_progress".to_owned()) {
            Ok(())
        } else {
            Err(kinds)
        }
    })
    .await;
    // The robot tags its survey's telemetry, and the report keeps it apart from operation.
    eventually(T, "the survey apart in the report", || async {
        let r = get(addr, "/api/v1/reports/energy?group_by=robot", &keys.viewer).await.json();
        let surveyed = r["surveys"].as_array().and_then(|g| g.first()).cloned();
        match surveyed {
            Some(g) if g["key"] == "r-api" && g["activity_s"]["surveying"].as_f64() > Some(0.0) => Ok(()),
            _ => Err(r["surveys"].clone()),
        }
    })
    .await;
    let operation = get(addr, "/api/v1/reports/energy?group_by=activity", &keys.viewer).await.json();
    let activities: Vec<&str> =
        operation["groups"].as_array().expect("groups").iter().filter_map(|g| g["key"].as_str()).collect();
    assert!(!activities.contains(&"surveying"), "{operation}");

    // Fleet defaults.
    let fleet =
        request(addr, "PUT", "/api/v1/fleet/config", Some(&keys.operator), Some(r#"{"entropy_threshold": 0.4}"#)).await;
    assert_eq!(fleet.status, 200, "{}", fleet.body);
    assert_eq!(get(addr, "/api/v1/fleet/config", &keys.viewer).await.json()["defaults"]["entropy_threshold"], 0.4);
    let bad_fleet =
        request(addr, "PUT", "/api/v1/fleet/config", Some(&keys.operator), Some(r#"{"throughput_min": 2}"#)).await;
    assert_error(&bad_fleet, 422, Some("throughput_min"));

    // Reports and metrics.
    let report = get(addr, "/api/v1/reports/energy?group_by=robot", &keys.viewer).await;
    assert_eq!(report.status, 200, "{}", report.body);
    assert_eq!(report.json()["groups"][0]["key"], "r-api");
    for g in ["app", "environment", "controller", "activity", "day"] {
        assert_eq!(get(addr, &format!("/api/v1/reports/energy?group_by={g}"), &keys.viewer).await.status, 200, "{g}");
    }
    let csv = get(addr, "/api/v1/reports/energy?format=csv", &keys.viewer).await;
    assert_eq!(csv.status, 200);
    assert!(csv.header("content-type").is_some_and(|c| c.starts_with("text/csv")));
    assert!(csv.body.starts_with("section,group,energy_j,distance_m,duration_s,j_per_m"), "{}", csv.body);
    assert_error(&get(addr, "/api/v1/reports/energy?group_by=colour", &keys.viewer).await, 422, Some("group_by"));
    assert_error(&get(addr, "/api/v1/reports/energy?format=xml", &keys.viewer).await, 422, Some("format"));
    let metrics = get(addr, "/metrics", &keys.viewer).await;
    assert_eq!(metrics.status, 200);
    for family in [
        "fleet_energy_joules_total{robot=\"r-api\"}",
        "fleet_distance_metres_total{robot=\"r-api\"}",
        "fleet_cpu_power_watts{robot=\"r-api\"}",
        "fleet_ingest_rejected_messages_total",
        "fleet_ingest_received_total",
        // What the shipped alerts read (packaging/prometheus/alerts.yml).
        "fleet_robot_last_seen_timestamp_seconds{robot=\"r-api\"}",
        "fleet_robot_fallback{robot=\"r-api\"} 0",
        "fleet_database_size_bytes ",
        "fleet_database_disk_available_bytes ",
    ] {
        assert!(metrics.body.contains(family), "{family} in\n{}", metrics.body);
    }
    assert_eq!(request(addr, "GET", "/healthz", None, None).await.status, 200);
    assert_eq!(request(addr, "GET", "/readyz", None, None).await.status, 200);
    assert_eq!(get(addr, "/api/v1/ingest", &keys.viewer).await.status, 200);

    r.stop().await;
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_openapi_document_lists_every_route_and_the_docs_work_offline() {
    let (_, doc) = server::http::api();
    let v = serde_json::to_value(&doc).expect("json");
    assert!(v["openapi"].as_str().is_some_and(|s| s.starts_with("3.")), "{}", v["openapi"]);
    assert!(v["info"]["title"].is_string() && v["info"]["version"].is_string());
    let paths = v["paths"].as_object().expect("paths");
    let expected = [
        ("/api/v1/robots", "get"),
        ("/api/v1/robots/{id}", "get"),
        ("/api/v1/robots/{id}/telemetry", "get"),
        ("/api/v1/robots/{id}/probes", "get"),
        ("/api/v1/robots/{id}/events", "get"),
        ("/api/v1/robots/{id}/surface", "get"),
        ("/api/v1/robots/{id}/survey", "post"),
        ("/api/v1/robots/{id}/config", "get"),
        ("/api/v1/robots/{id}/config", "put"),
        ("/api/v1/robots/{id}/config/accept", "post"),
        ("/api/v1/robots/{id}/estimate", "get"),
        ("/api/v1/fleet/estimate", "get"),
        ("/api/v1/fleet/config", "get"),
        ("/api/v1/fleet/config", "put"),
        ("/api/v1/reports/energy", "get"),
        ("/api/v1/reports/energy.csv", "get"),
        ("/api/v1/reports/policies", "get"),
        ("/api/v1/stream/fleet", "get"),
        ("/api/v1/robots/{id}/stream", "get"),
        ("/api/v1/audit", "get"),
        ("/api/v1/ingest", "get"),
        ("/api/v1/robots/{id}/set-aside", "post"),
        ("/metrics", "get"),
        ("/healthz", "get"),
        ("/readyz", "get"),
    ];
    for (path, method) in expected {
        let op = &paths.get(path).unwrap_or_else(|| panic!("{path} missing from {:?}", paths.keys()))[method];
        assert!(op["responses"].as_object().is_some_and(|r| !r.is_empty()), "{method} {path} has responses");
    }
    assert_eq!(paths.len(), 23, "no undocumented extra: {:?}", paths.keys());
    // Every reference resolves.
    let text = v.to_string();
    for r in text.split("\"$ref\":\"#/components/schemas/").skip(1) {
        let name = r.split('"').next().expect("name");
        assert!(v["components"]["schemas"][name].is_object(), "dangling $ref {name}");
    }

    // The Swagger UI is served from the binary.
    let dir = tempfile::tempdir().expect("dir");
    let srv = server_with(&db_url(dir.path()), &[], &[endpoint()], Tokens::in_memory(), true).await;
    let page = request(srv.http_addr, "GET", "/api/v1/docs/", None, None).await;
    assert_eq!(page.status, 200);
    assert!(page.body.contains("swagger"), "{}", page.body);
    let csp = page.header("content-security-policy").unwrap_or_default();
    assert!(csp.contains("script-src 'self'") && csp.contains("frame-ancestors 'none'"), "{csp:?}");
    let css = request(srv.http_addr, "GET", "/api/v1/docs/swagger-ui.css", None, None).await;
    assert_eq!(css.status, 200, "vendored assets");
    let json = request(srv.http_addr, "GET", "/api/v1/openapi.json", None, None).await;
    assert_eq!(json.json()["openapi"], v["openapi"]);
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_change_for_an_offline_robot_is_kept_and_applied_when_it_returns() {
    let dir = tempfile::tempdir().expect("dir");
    let ep = endpoint();
    let (store, keys) = tokens();
    let srv = server_with(&db_url(dir.path()), &[], std::slice::from_ref(&ep), store, false).await;
    let addr = srv.http_addr;
    let r = robot(fast("r-away"), peer(std::slice::from_ref(&ep))).await;
    let viewer = keys.viewer.clone();
    let online = |want: bool| {
        let viewer = viewer.clone();
        async move {
            let v = get(addr, "/api/v1/robots/r-away", &viewer).await;
            if v.status == 200 && v.json()["online"] == want && v.json()["config"].is_object() {
                Ok(v.json())
            } else {
                Err(v.body)
            }
        }
    };
    eventually(T, "online", || online(true)).await;
    r.stop().await;
    eventually(T, "offline", || online(false)).await;
    let put = request(
        addr,
        "PUT",
        "/api/v1/robots/r-away/config",
        Some(&keys.operator),
        Some(r#"{"entropy_threshold": 0.6}"#),
    )
    .await;
    assert_eq!(put.status, 202, "{}", put.body);
    let state = get(addr, "/api/v1/robots/r-away/config", &keys.viewer).await.json();
    assert_eq!(state["pending"], true, "{state}");
    let r = robot(fast("r-away"), peer(std::slice::from_ref(&ep))).await;
    eventually(T, "applied when back", || async {
        let s = get(addr, "/api/v1/robots/r-away/config", &keys.viewer).await.json();
        if s["pending"] == false && s["reported"]["entropy_threshold"] == 0.6 { Ok(()) } else { Err(s) }
    })
    .await;
    // One row per happening: the server kept the change (pending), and the robot applied it (its
    // own report, the one `applied` row, not a second copy from the server's side of the push).
    let audit = eventually(T, "the robot's report in the audit", || async {
        let audit = get(addr, "/api/v1/audit?robot=r-away", &keys.viewer).await.json();
        let mut outcomes: Vec<String> = audit["items"]
            .as_array()
            .expect("audit")
            .iter()
            .filter_map(|a| a["outcome"].as_str().map(str::to_owned))
            .collect();
        outcomes.sort();
        if outcomes.contains(&"applied".to_owned()) { Ok((outcomes, audit)) } else { Err(audit) }
    })
    .await;
    assert_eq!(audit.0, ["applied", "pending"], "{}", audit.1);
    r.stop().await;
    srv.stop().await;
}

fn info(robot: &str) -> Info {
    let grid = agent::control::Grid {
        freqs: vec![agent::units::Khz(1_000_000), agent::units::Khz(2_000_000)],
        speeds: vec![agent::units::MetresPerSecond(0.5), agent::units::MetresPerSecond(1.0)],
    };
    let params = agent::control::ControlParams::defaults(&grid, agent::control::ControllerKind::Frontier);
    Info {
        schema: SCHEMA_VERSION,
        robot: robot.into(),
        boot: "b".into(),
        t_ms: agent::service::now_ms(),
        agent_version: "test".into(),
        plant: "fixture".into(),
        profile: "fixture".into(),
        app: "corners".into(),
        freqs_khz: vec![1_000_000, 2_000_000],
        speeds_mps: vec![0.5, 1.0],
        telemetry_period_ms: 1000,
        config: ConfigWire::from_params(&params, &grid),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn report_figures_match_a_hand_computed_fixture_and_robot_refusals_are_409() {
    let dir = tempfile::tempdir().expect("dir");
    let ep = endpoint();
    let (store, keys) = tokens();
    let srv = server_with(&db_url(dir.path()), &[], std::slice::from_ref(&ep), store, false).await;
    let addr = srv.http_addr;
    // A robot at the protocol level: it publishes known numbers and refuses every change.
    let s = within(T, "fixture session", peer(std::slice::from_ref(&ep)).open()).await.expect("session");
    let _alive = s.liveliness().declare_token("fleet/fx/alive").await.expect("token");
    let refuse = s.declare_queryable("fleet/fx/config").await.expect("queryable");
    let refuser = tokio::spawn(async move {
        while let Ok(q) = refuse.recv_async().await {
            let reply = ConfigReply::Rejected {
                schema: SCHEMA_VERSION,
                field: "settle_ms".into(),
                reason: "motor lag is 900 ms".into(),
            };
            let key = q.key_expr().clone();
            let _ = q.reply(key, wire::encode(&reply)).await;
        }
    });
    let publisher = |k: &'static str| s.declare_publisher(format!("fleet/fx/{k}"));
    let info_pub = publisher("info").await.expect("publisher");
    let tel = publisher("telemetry").await.expect("publisher");
    let probe = publisher("probe").await.expect("publisher");
    for p in [&info_pub, &tel, &probe] {
        eventually(T, "the server subscribes", || async {
            if p.matching_status().await.is_ok_and(|m| m.matching()) { Ok(()) } else { Err(()) }
        })
        .await;
    }
    info_pub.put(wire::encode(&info("fx"))).await.expect("info");
    eventually(T, "info stored", || async {
        let v = get(addr, "/api/v1/robots/fx", &keys.viewer).await;
        if v.status == 200 && v.json()["config"].is_object() { Ok(()) } else { Err(v.body) }
    })
    .await;
    // Five periods: energy 10, 20, 30, 40, 50 J over 1, 1, 2, 2, 4 m; one period below throughput.
    let now = agent::service::now_ms();
    let (energies, distances) = ([10.0, 20.0, 30.0, 40.0, 50.0], [1.0, 1.0, 2.0, 2.0, 4.0]);
    let (mut e_total, mut d_total) = (0.0, 0.0);
    for seq in 0..5 {
        e_total += energies[seq];
        d_total += distances[seq];
        let t = Telemetry {
            schema: SCHEMA_VERSION,
            robot: "fx".into(),
            boot: "b".into(),
            seq: seq as u64,
            t_ms: now - 10_000 + seq as i64 * 1000,
            period_ms: 1000,
            freq_khz: 1_000_000,
            speed_target_mps: 0.5,
            cpu_w: Some(1.0),
            motor_w: Some(2.0),
            base_w: Some(0.5),
            speed_mps: Some(0.5),
            throughput_mean: Some(if seq == 2 { 0.9 } else { 1.0 }),
            throughput_min: Some(if seq == 2 { 0.8 } else { 1.0 }),
            entropy_bits: Some(5.7),
            event_rate: Some(1000.0),
            controller: proto::params::ControllerKind::Frontier,
            phase: agent::wire::Phase::Converged,
            energy_j: Some(energies[seq]),
            distance_m: distances[seq],
            energy_total_j: e_total,
            distance_total_m: d_total,
        };
        tel.put(wire::encode(&t)).await.expect("telemetry");
    }
    // The HS baseline: two probes at (2 GHz, 1 m/s) of 40 and 60 J/m.
    for (seq, j) in [(0u64, 40.0), (1, 60.0)] {
        let p = wire::ProbeMsg {
            schema: SCHEMA_VERSION,
            robot: "fx".into(),
            boot: "b".into(),
            seq,
            t_ms: now - 5000,
            app: "corners".into(),
            freq_khz: 2_000_000,
            speed_mps: 1.0,
            entropy_bits: Some(5.7),
            j_per_m: Some(j),
            throughput: Some(0.5),
            feasible: false,
            accepted: false,
        };
        probe.put(wire::encode(&p)).await.expect("probe");
    }
    // Both probes stored before the report is read: the baseline is their mean.
    eventually(T, "both HS probes stored", || async {
        let n = srv.db.probe_count_of("fx").await.expect("probes");
        if n >= 2 { Ok(()) } else { Err(n) }
    })
    .await;
    let from = now - 120_000;
    let report = eventually(T, "the fixture in the report", || async {
        let r = get(addr, &format!("/api/v1/reports/energy?group_by=robot&from={from}"), &keys.viewer).await.json();
        let g = r["groups"].as_array().and_then(|g| g.iter().find(|g| g["key"] == "fx").cloned());
        match g {
            Some(g) if g["energy_j"] == 150.0 && g["baseline_hs"].is_object() => Ok(g),
            other => Err(other),
        }
    })
    .await;
    // Hand-computed: 150 J over 10 m; HS 50 J/m over 10 m = 500 J; savings 70 %.
    assert_eq!(report["energy_j"], 150.0);
    assert_eq!(report["distance_m"], 10.0);
    assert_eq!(report["j_per_m"], 15.0);
    assert_eq!(report["baseline_hs"]["energy_j"], 500.0);
    assert_eq!(report["baseline_hs"]["throughput"], 0.5, "HS drops half its events: {report}");
    assert!((report["savings_pct"].as_f64().expect("savings") - 70.0).abs() < 1e-9, "{report}");
    assert!((report["mean_throughput"].as_f64().expect("throughput") - 0.98).abs() < 1e-9);
    assert_eq!(report["time_below_throughput_s"], 1.0);
    let csv = get(addr, &format!("/api/v1/reports/energy?group_by=robot&from={from}&format=csv"), &keys.viewer).await;
    assert!(csv.body.lines().any(|l| l.starts_with("operation,fx,150.000000,10.000000,")), "{}", csv.body);

    // The robot refuses: 409 with its reason, recorded in the audit.
    let refused =
        request(addr, "PUT", "/api/v1/robots/fx/config", Some(&keys.operator), Some(r#"{"settle_ms": 600}"#)).await;
    assert_error(&refused, 409, Some("settle_ms"));
    assert!(refused.json()["detail"].as_str().is_some_and(|d| d.contains("motor lag")), "{}", refused.body);
    let audit = get(addr, "/api/v1/audit?robot=fx", &keys.viewer).await.json();
    assert!(audit["items"].as_array().expect("audit").iter().any(|a| a["outcome"] == "rejected"), "{audit}");
    refuser.abort();
    let _ = s.close().await;
    srv.stop().await;
}
