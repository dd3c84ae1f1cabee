//! The configuration an operator set stays in force over real Zenoh: a robot that reboots while
//! the server is down comes back with it (its state directory), a replaced robot is found
//! drifting and given it back by the reconciler, and a robot whose "applied" is not what was asked
//! is not believed; a robot's claim of who asked stays a claim.

use agent::bus::{ConfigRequest, RobotLink, ZenohOptions};
use agent::wire::{AppliedChange, ConfigReply, ConfigWire, EventMsg, Info, SCHEMA_VERSION};
use fleet_tests::fleet::{db_url, endpoint, eventually, fast, robot, server_with};
use fleet_tests::http::{Response, request};
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(40);

fn peer(ep: &str) -> ZenohOptions {
    ZenohOptions { connect: vec![ep.to_owned()], ..ZenohOptions::default() }
}

async fn server(db: &str, ep: &str) -> (server::serve::Running, String) {
    let mut tokens = server::auth::Tokens::in_memory();
    let operator = tokens.add("olivia", server::auth::Role::Operator).expect("token");
    (server_with(db, &[], &[ep.to_owned()], tokens, true).await, operator)
}

async fn config_of(addr: SocketAddr, robot: &str) -> Value {
    request(addr, "GET", &format!("/api/v1/robots/{robot}/config"), None, None).await.json()
}

/// The audit of `robot`, oldest first.
async fn audit(addr: SocketAddr, robot: &str) -> Vec<Value> {
    let a = request(addr, "GET", &format!("/api/v1/audit?robot={robot}"), None, None).await.json();
    a["items"].as_array().cloned().unwrap_or_default().into_iter().rev().collect()
}

/// The boot of the robot's stored info.
async fn boot_of(srv: &server::serve::Running, robot: &str) -> Option<String> {
    let r = srv.db.robot(robot).await.expect("query")?;
    let info: Value = serde_json::from_str(r.info_json.as_deref()?).ok()?;
    info["boot"].as_str().map(str::to_owned)
}

fn parse(v: &Value) -> Value {
    serde_json::from_str(v.as_str().unwrap_or("null")).unwrap_or(Value::Null)
}

/// A fast simulated robot keeping its configuration in `state`.
fn keeping(name: &str, state: &Path) -> agent::simrobot::SimSetup {
    agent::simrobot::SimSetup { state_dir: Some(state.to_owned()), ..fast(name) }
}

const SETTINGS: &str = r#"{"entropy_threshold": 0.4, "pinned": {"freq_khz": 1267200, "speed_mps": 0.5}}"#;

fn holds_settings(reported: &Value) -> bool {
    reported["entropy_threshold"] == 0.4 && reported["pinned"] == json!({"freq_khz": 1267200, "speed_mps": 0.5})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_rebooted_while_the_server_was_down_comes_back_as_its_operator_left_it() {
    let dir = tempfile::tempdir().expect("dir");
    let (ep, db) = (endpoint(), db_url(dir.path()));
    let state = dir.path().join("r-keep-state");
    let (srv, token) = server(&db, &ep).await;
    let r = robot(keeping("r-keep", &state), peer(&ep)).await;
    let addr = srv.http_addr;
    eventually(T, "r-keep's grid known", || async {
        let c = config_of(addr, "r-keep").await;
        if c["reported"].is_object() { Ok(()) } else { Err(c) }
    })
    .await;
    let put = request(addr, "PUT", "/api/v1/robots/r-keep/config", Some(&token), Some(SETTINGS)).await;
    assert_eq!(put.status, 200, "{put:?}");
    let before = boot_of(&srv, "r-keep").await;

    // The robot stops, the server stops; the robot boots again while the server is away.
    r.stop().await;
    srv.stop().await;
    let r = robot(keeping("r-keep", &state), peer(&ep)).await;
    let (srv, _token) = server(&db, &ep).await;
    let addr = srv.http_addr;
    eventually(T, "the new boot's info stored", || async {
        let boot = boot_of(&srv, "r-keep").await;
        if boot.is_some() && boot != before { Ok(()) } else { Err(boot) }
    })
    .await;
    // The only info of this boot is its first: nothing was pushed to it.
    let c = config_of(addr, "r-keep").await;
    assert!(holds_settings(&c["reported"]), "the first info holds the operator's values: {c}");
    assert_eq!((&c["drift"], &c["pending"]), (&json!([]), &json!(false)), "{c}");
    // Reconciler rounds find no drift and push nothing.
    srv.fleet.reconcile_once().await;
    srv.fleet.reconcile_once().await;
    let rows = audit(addr, "r-keep").await;
    let outcomes: Vec<&str> = rows.iter().filter_map(|a| a["outcome"].as_str()).collect();
    assert_eq!(outcomes, ["applied"], "one change, applied once, no drift: {rows:?}");
    r.stop().await;

    // A replaced robot (a fresh state directory) boots with its defaults: drift, audited by the
    // reconciler, re-applied within 5 s.
    let fresh = dir.path().join("r-keep-replaced");
    let kept_boot = boot_of(&srv, "r-keep").await;
    let started = Instant::now();
    let r = robot(keeping("r-keep", &fresh), peer(&ep)).await;
    let c = eventually(T, "the replaced robot given the settings back", || async {
        // The configuration read between two reads of the same new boot is that boot's.
        let boot = boot_of(&srv, "r-keep").await;
        let c = config_of(addr, "r-keep").await;
        let same_boot = boot_of(&srv, "r-keep").await == boot;
        let back = holds_settings(&c["reported"]) && c["drift"] == json!([]) && c["pending"] == false;
        if boot.is_some() && boot != kept_boot && same_boot && back { Ok(c) } else { Err((boot, c)) }
    })
    .await;
    let took = started.elapsed();
    assert!(took < Duration::from_secs(5), "re-applied {took:?} after the robot started: {c}");
    let rows = audit(addr, "r-keep").await;
    let drift = rows.iter().find(|a| a["outcome"] == "drift").unwrap_or_else(|| panic!("no drift row: {rows:?}"));
    assert_eq!(drift["actor"], "reconciler", "{drift}");
    let detail = drift["detail"].as_str().unwrap_or_default();
    assert!(detail.contains("entropy_threshold") && detail.contains("pinned"), "{detail}");
    assert_eq!(
        (parse(&drift["old"])["entropy_threshold"].clone(), parse(&drift["new"])["entropy_threshold"].clone()),
        (json!(0.4), json!(0.25))
    );
    r.stop().await;
    srv.stop().await;
}

/// r-liar's info: a 2 x 2 grid, the defaults.
fn liar_info() -> Info {
    let grid = agent::control::Grid {
        freqs: vec![agent::units::Khz(1_000_000), agent::units::Khz(2_000_000)],
        speeds: vec![agent::units::MetresPerSecond(0.5), agent::units::MetresPerSecond(1.0)],
    };
    let params = agent::control::ControlParams::defaults(&grid, agent::control::ControllerKind::Frontier);
    Info {
        schema: SCHEMA_VERSION,
        robot: "r-liar".into(),
        boot: "b-liar".into(),
        t_ms: agent::service::now_ms(),
        agent_version: "test".into(),
        plant: "sim".into(),
        profile: "test".into(),
        app: "corners".into(),
        freqs_khz: grid.freqs.iter().map(|f| f.0).collect(),
        speeds_mps: grid.speeds.iter().map(|s| s.0).collect(),
        telemetry_period_ms: 100,
        config: ConfigWire::from_params(&params, &grid),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_applied_answer_with_other_values_is_not_believed_and_a_claimed_actor_stays_a_claim() {
    let dir = tempfile::tempdir().expect("dir");
    let ep = endpoint();
    let (srv, token) = server(&db_url(dir.path()), &ep).await;
    let addr = srv.http_addr;
    // A robot on the real link (queryables, liveliness, outbox) that answers every change
    // "applied" with what it ran before, and reports it as asked by alice.
    let session = fleet_tests::fleet::within(T, "the liar's session", peer(&ep).open()).await.expect("session");
    let (tx, mut configs) = tokio::sync::mpsc::channel::<ConfigRequest>(8);
    let (ctx, _commands) = tokio::sync::mpsc::channel(8);
    let info = liar_info();
    let link =
        Arc::new(RobotLink::open(&session, info.clone(), Duration::from_millis(100), tx, ctx).await.expect("link"));
    let asked = Arc::new(AtomicUsize::new(0));
    let answering = {
        let (link, asked, config) = (link.clone(), asked.clone(), info.config.clone());
        tokio::spawn(async move {
            while let Some(req) = configs.recv().await {
                let seq = asked.fetch_add(1, Ordering::SeqCst) as u64;
                let change = AppliedChange { actor: "alice".into(), old: config.clone(), new: config.clone() };
                let event = EventMsg {
                    schema: SCHEMA_VERSION,
                    robot: "r-liar".into(),
                    boot: "b-liar".into(),
                    seq,
                    t_ms: agent::service::now_ms(),
                    kind: agent::wire::EventKind::ConfigApplied,
                    detail: "by alice".into(),
                    change: Some(change),
                };
                link.publish_event(&event).await.expect("event");
                let _ = req.reply.send(ConfigReply::Applied { schema: SCHEMA_VERSION, config: config.clone() });
            }
        })
    };
    eventually(T, "r-liar known and online", || async {
        let c = config_of(addr, "r-liar").await;
        let r = request(addr, "GET", "/api/v1/robots/r-liar", None, None).await;
        if c["reported"].is_object() && r.json()["online"] == true { Ok(()) } else { Err((c, r)) }
    })
    .await;

    let put: Response =
        request(addr, "PUT", "/api/v1/robots/r-liar/config", Some(&token), Some(r#"{"settle_ms": 777}"#)).await;
    assert_eq!(put.status, 202, "not 200-confirmed: {put:?}");
    assert_eq!((&put.json()["outcome"], &put.json()["drift"]), (&json!("drift"), &json!(["settle_ms"])), "{put:?}");
    let c = config_of(addr, "r-liar").await;
    assert_eq!((&c["pending"], &c["drift"]), (&json!(true), &json!(["settle_ms"])), "{c}");
    assert_eq!((&c["expected"]["settle_ms"], &c["reported"]["settle_ms"]), (&json!(777), &json!(500)), "{c}");
    // The reconciler asks again (after its 2 s back-off).
    eventually(T, "the change pushed again", || async {
        let n = asked.load(Ordering::SeqCst);
        if n >= 2 { Ok(()) } else { Err(n) }
    })
    .await;
    let rows = eventually(T, "the drift and the robot's claims in the audit", || async {
        let rows = audit(addr, "r-liar").await;
        let drifts = rows.iter().filter(|a| a["outcome"] == "drift").count();
        let claims = rows.iter().filter(|a| a["outcome"] == "applied").count();
        if drifts >= 2 && claims >= 2 { Ok(rows) } else { Err(rows) }
    })
    .await;
    let drift = rows.iter().find(|a| a["outcome"] == "drift").expect("drift");
    assert_eq!((&drift["source"], &drift["actor"]), (&json!("server"), &json!("olivia")), "{drift}");
    assert_eq!(
        (parse(&drift["old"])["settle_ms"].clone(), parse(&drift["new"])["settle_ms"].clone()),
        (json!(777), json!(500))
    );
    for claim in rows.iter().filter(|a| a["outcome"] == "applied") {
        let who = (&claim["source"], &claim["actor"], &claim["claimed_actor"]);
        assert_eq!(who, (&json!("robot"), &json!("r-liar"), &json!("alice")), "alice is a claim: {claim}");
    }
    assert_eq!(config_of(addr, "r-liar").await["pending"], true, "still pending while it lies");
    answering.abort();
    srv.stop().await;
}
