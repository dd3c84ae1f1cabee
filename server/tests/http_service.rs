//! HTTP over the service layer without Zenoh: `app(state).oneshot(...)` on a real SQLite file, with
//! robots reached through a test [`FleetLink`] that validates like an agent (the protocol crate's
//! `ControlParams::with_all`) and can be told to stay silent. Shows the configuration state
//! machine's outcomes, the audit of every step, and the reconciler retrying a silent robot with
//! its failures audited. The test robot stores its `config_applied` event through the ingest's
//! writer before it answers, as an agent's outbox would deliver it: that event is the audit's
//! `applied` row, so each change the robot applied is there exactly once.

use axum::body::Body;
use axum::http::{Request, StatusCode};
use futures::future::BoxFuture;
use http_body_util::BodyExt;
use proto::grid::Grid;
use proto::params::{ControlParams, ControllerKind};
use proto::units::{Khz, MetresPerSecond};
use proto::vocab::EventKind;
use proto::wire::{
    AppliedChange, CommandReply, ConfigProposal, ConfigReply, ConfigWire, EventMsg, Info, SCHEMA_VERSION,
};
use server::auth::{Role, Tokens};
use server::db::Db;
use server::http::{AppState, app};
use server::ingest::{BatchWriter, Ingest, IngestOptions, Item};
use server::service::{Clock, Fleet, FleetLink, LinkError};
use std::sync::atomic::{AtomicBool, AtomicI64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tower::ServiceExt;

fn grid() -> Grid {
    Grid {
        freqs: vec![Khz(345_600), Khz(1_267_200), Khz(2_035_200)],
        speeds: vec![MetresPerSecond(0.2), MetresPerSecond(0.5)],
    }
}

/// A robot at the other end of the link: applies what validates and reports it as an agent
/// does (an event with who asked, before and after), or says nothing.
struct TestRobot {
    params: Mutex<ControlParams>,
    silent: AtomicBool,
    /// Answers "applied" and changes nothing.
    lies: AtomicBool,
    /// Refuses every change.
    refuses: AtomicBool,
    /// The last change pushed to it.
    last: Mutex<Option<ConfigProposal>>,
    pushes: AtomicUsize,
    events: Mutex<BatchWriter>,
    clock: Arc<TestClock>,
}

impl std::fmt::Debug for TestRobot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TestRobot").field("pushes", &self.pushes).field("silent", &self.silent).finish()
    }
}

impl TestRobot {
    fn report(&self, seq: usize, actor: &str, old: &ControlParams, new: &ControlParams) {
        let event = EventMsg {
            schema: SCHEMA_VERSION,
            robot: "r1".into(),
            boot: "b1".into(),
            seq: seq as u64,
            t_ms: self.clock.now_ms(),
            kind: EventKind::ConfigApplied,
            detail: format!("by {actor}"),
            change: Some(AppliedChange {
                actor: actor.into(),
                old: ConfigWire::from_params(old, &grid()),
                new: ConfigWire::from_params(new, &grid()),
            }),
        };
        self.events.lock().expect("lock").write(&[Item::Event(event)]).expect("event stored");
    }
}

impl FleetLink for TestRobot {
    fn push_config(
        &self,
        _robot: &str,
        proposal: &ConfigProposal,
    ) -> BoxFuture<'static, Result<ConfigReply, LinkError>> {
        let seq = self.pushes.fetch_add(1, Ordering::SeqCst);
        *self.last.lock().expect("lock") = Some(proposal.clone());
        let answer = if self.silent.load(Ordering::SeqCst) {
            Err(LinkError::Timeout(Duration::from_millis(1)))
        } else if self.refuses.load(Ordering::SeqCst) {
            Ok(ConfigReply::Rejected {
                schema: SCHEMA_VERSION,
                field: "pinned".into(),
                reason: "not on this robot's grid".into(),
            })
        } else if self.lies.load(Ordering::SeqCst) {
            let params = self.params.lock().expect("lock");
            Ok(ConfigReply::Applied { schema: SCHEMA_VERSION, config: ConfigWire::from_params(&params, &grid()) })
        } else {
            let mut params = self.params.lock().expect("lock");
            match params.with(&proposal.to_input(), &grid()) {
                Ok(next) => {
                    self.report(seq, proposal.actor.as_deref().unwrap_or("unknown"), &params, &next);
                    *params = next;
                    Ok(ConfigReply::Applied {
                        schema: SCHEMA_VERSION,
                        config: ConfigWire::from_params(&params, &grid()),
                    })
                }
                Err(e) => Ok(ConfigReply::rejected(&e)),
            }
        };
        Box::pin(async move { answer })
    }

    fn survey(&self, _robot: &str, _actor: &str) -> BoxFuture<'static, Result<CommandReply, LinkError>> {
        Box::pin(async { Ok(CommandReply::Accepted { schema: SCHEMA_VERSION, detail: "test".into() }) })
    }
}

/// A clock the test moves by hand.
#[derive(Debug)]
struct TestClock(AtomicI64);

impl Clock for TestClock {
    fn now_ms(&self) -> i64 {
        self.0.load(Ordering::SeqCst)
    }
}

struct Harness {
    state: AppState,
    clock: Arc<TestClock>,
    robot: Arc<TestRobot>,
    token: String,
    db: Db,
    _dir: tempfile::TempDir,
}

async fn harness() -> Harness {
    let dir = tempfile::tempdir().expect("dir");
    let db = Db::open(&format!("sqlite://{}?mode=rwc", dir.path().join("http.db").display())).await.expect("db");
    let (ingest, _sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let params = ControlParams::defaults(&grid(), ControllerKind::Frontier);
    let info = info("b1", &params);
    let json = serde_json::to_string(&info).expect("json");
    let mut writer = BatchWriter::new(&db).expect("writer");
    writer
        .write(&[Item::Info(info, json), Item::Presence { robot: "r1".into(), online: true, t_ms: 1 }])
        .expect("robot known");
    let clock = Arc::new(TestClock(AtomicI64::new(1_780_000_000_000)));
    let robot = Arc::new(TestRobot {
        params: Mutex::new(params),
        silent: AtomicBool::new(false),
        lies: AtomicBool::new(false),
        refuses: AtomicBool::new(false),
        last: Mutex::new(None),
        pushes: AtomicUsize::new(0),
        events: Mutex::new(BatchWriter::new(&db).expect("event writer")),
        clock: clock.clone(),
    });
    let mut tokens = Tokens::in_memory();
    let token = tokens.add("olivia", Role::Operator).expect("token");
    let state = AppState {
        stats: ingest.stats(),
        fleet: Fleet::new(db.clone(), robot.clone(), clock.clone()),
        tokens: Arc::new(tokens),
        public_read: true,
        web: Default::default(),
    };
    Harness { state, clock, robot, token, db, _dir: dir }
}

struct Answer {
    status: StatusCode,
    etag: Option<String>,
    body: serde_json::Value,
}

async fn call(h: &Harness, method: &str, uri: &str, body: Option<&str>, if_match: Option<&str>) -> Answer {
    let mut req = Request::builder().method(method).uri(uri).header("authorization", format!("Bearer {}", h.token));
    if body.is_some() {
        req = req.header("content-type", "application/json");
    }
    if let Some(tag) = if_match {
        req = req.header("if-match", tag);
    }
    let req = req.body(Body::from(body.unwrap_or_default().to_owned())).expect("request");
    let res = tokio::time::timeout(Duration::from_secs(10), app(h.state.clone()).oneshot(req))
        .await
        .expect("answered within 10 s")
        .expect("infallible");
    let status = res.status();
    let etag = res.headers().get("etag").and_then(|v| v.to_str().ok()).map(str::to_owned);
    let bytes = res.into_body().collect().await.expect("body").to_bytes();
    let body = serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::Null);
    Answer { status, etag, body }
}

async fn outcomes(h: &Harness) -> Vec<String> {
    let a = call(h, "GET", "/api/v1/audit?robot=r1", None, None).await;
    // Newest first: reversed, the history reads in the order it happened.
    let rows = a.body["items"].as_array().expect("audit");
    rows.iter().rev().map(|r| r["outcome"].as_str().unwrap_or("?").to_owned()).collect()
}

#[tokio::test]
async fn the_configuration_state_machine_through_http_without_a_network() {
    let h = harness().await;
    let get = call(&h, "GET", "/api/v1/robots/r1/config", None, None).await;
    assert_eq!((get.status, get.etag.as_deref()), (StatusCode::OK, Some("\"0\"")), "{}", get.body);

    // Every bad field at once, nothing pushed.
    let bad = call(
        &h,
        "PUT",
        "/api/v1/robots/r1/config",
        Some(r#"{"settle_ms": 5, "throughput_min": 3, "safe_freq_khz": 7}"#),
        None,
    )
    .await;
    assert_eq!(bad.status, StatusCode::UNPROCESSABLE_ENTITY, "{}", bad.body);
    let fields: Vec<&str> =
        bad.body["fields"].as_array().expect("fields").iter().filter_map(|f| f["field"].as_str()).collect();
    assert_eq!(fields, ["settle_ms", "throughput_min", "safe_freq_khz"], "{}", bad.body);
    assert_eq!(h.robot.pushes.load(Ordering::SeqCst), 0, "an invalid change is never pushed");

    // Applied with the version it read; a second writer with the same version is 412.
    let ok = call(&h, "PUT", "/api/v1/robots/r1/config", Some(r#"{"settle_ms": 700}"#), Some("\"0\"")).await;
    assert_eq!((ok.status, ok.etag.as_deref()), (StatusCode::OK, Some("\"1\"")), "{}", ok.body);
    assert_eq!(ok.body["config"]["settle_ms"], 700);
    let stale = call(&h, "PUT", "/api/v1/robots/r1/config", Some(r#"{"settle_ms": 800}"#), Some("\"0\"")).await;
    assert_eq!(stale.status, StatusCode::PRECONDITION_FAILED, "{}", stale.body);
    // An If-Match that is no version is a 400, whatever the body.
    for bad_tag in ["\"0", "W/1", "null", "\"\""] {
        let odd = call(&h, "PUT", "/api/v1/robots/r1/config", Some(r#"{"settle_ms": 800}"#), Some(bad_tag)).await;
        assert_eq!(odd.status, StatusCode::BAD_REQUEST, "If-Match {bad_tag}: {}", odd.body);
    }
    assert_eq!(h.robot.pushes.load(Ordering::SeqCst), 1, "a stale change is never pushed");

    // A silent robot: 202, the change kept as pending (the answer says why); the reconciler's
    // failed attempt is audited, and once the robot answers the change applies.
    h.robot.silent.store(true, Ordering::SeqCst);
    let silent = call(&h, "PUT", "/api/v1/robots/r1/config", Some(r#"{"settle_ms": 900}"#), None).await;
    assert_eq!((silent.status, silent.etag.as_deref()), (StatusCode::ACCEPTED, Some("\"2\"")), "{}", silent.body);
    assert_eq!(silent.body["outcome"], "pending", "{}", silent.body);
    assert!(silent.body["detail"].as_str().is_some_and(|d| d.contains("did not answer")), "{}", silent.body);
    let pending = call(&h, "GET", "/api/v1/robots/r1/config", None, None).await;
    assert_eq!(pending.body["pending"], true, "{}", pending.body);
    h.state.fleet.reconcile_once().await;
    assert_eq!(outcomes(&h).await.last().map(String::as_str), Some("push_failed"));
    h.robot.silent.store(false, Ordering::SeqCst);
    // The failed attempt set a back-off; a reconciler round before it ends pushes nothing.
    let pushes = h.robot.pushes.load(Ordering::SeqCst);
    h.state.fleet.reconcile_once().await;
    assert_eq!(h.robot.pushes.load(Ordering::SeqCst), pushes, "back-off respected");
    h.clock.0.fetch_add(2_000, Ordering::SeqCst); // the first back-off is 2 s
    h.state.fleet.reconcile_once().await;
    let done = call(&h, "GET", "/api/v1/robots/r1/config", None, None).await;
    assert_eq!(done.body["pending"], false, "{}", done.body);
    assert_eq!(
        outcomes(&h).await,
        ["invalid", "applied", "pending", "push_failed", "applied"],
        "every step audited once (the 412 changed nothing)"
    );
    let audit = call(&h, "GET", "/api/v1/audit?robot=r1", None, None).await;
    let last = &audit.body["items"].as_array().expect("audit")[0];
    let old: serde_json::Value = serde_json::from_str(last["old"].as_str().expect("old")).expect("json");
    assert_eq!(old["settle_ms"], 700, "the reconciler's change replaced what the last one applied");
}

/// The audit's rows of r1, oldest first: (outcome, actor, old, new, detail).
async fn audit_rows(h: &Harness) -> Vec<(String, String, serde_json::Value, serde_json::Value, String)> {
    let a = call(h, "GET", "/api/v1/audit?robot=r1", None, None).await;
    let json = |v: &serde_json::Value| v.as_str().and_then(|s| serde_json::from_str(s).ok()).unwrap_or_default();
    let text = |v: &serde_json::Value| v.as_str().unwrap_or_default().to_owned();
    a.body["items"]
        .as_array()
        .expect("audit")
        .iter()
        .rev()
        .map(|r| (text(&r["outcome"]), text(&r["actor"]), json(&r["old"]), json(&r["new"]), text(&r["detail"])))
        .collect()
}

#[tokio::test]
async fn an_applied_answer_with_other_values_is_drift_kept_pending_and_pushed_again() {
    let h = harness().await;
    h.robot.lies.store(true, Ordering::SeqCst);
    let put = call(&h, "PUT", "/api/v1/robots/r1/config", Some(r#"{"settle_ms": 777}"#), None).await;
    assert_eq!((put.status, put.etag.as_deref()), (StatusCode::ACCEPTED, Some("\"1\"")), "{}", put.body);
    assert_eq!(
        (&put.body["outcome"], &put.body["drift"]),
        (&"drift".into(), &serde_json::json!(["settle_ms"])),
        "{}",
        put.body
    );
    assert_eq!(put.body["config"]["settle_ms"], 500, "what the robot says it runs: {}", put.body);
    let state = call(&h, "GET", "/api/v1/robots/r1/config", None, None).await;
    assert_eq!(
        (
            &state.body["pending"],
            &state.body["drift"],
            &state.body["expected"]["settle_ms"],
            &state.body["reported"]["settle_ms"]
        ),
        (&true.into(), &serde_json::json!(["settle_ms"]), &777.into(), &500.into()),
        "{}",
        state.body
    );
    let rows = audit_rows(&h).await;
    let (outcome, actor, old, new, detail) = rows.last().expect("a row");
    assert_eq!((outcome.as_str(), actor.as_str()), ("drift", "olivia"), "{rows:?}");
    assert_eq!((&old["settle_ms"], &new["settle_ms"]), (&777.into(), &500.into()), "both values: {rows:?}");
    assert!(detail.contains("settle_ms: runs 500 (desired 777)"), "{detail}");
    // Pushed again once the back-off (2 s) has passed, and not before.
    let pushes = h.robot.pushes.load(Ordering::SeqCst);
    h.state.fleet.reconcile_once().await;
    assert_eq!(h.robot.pushes.load(Ordering::SeqCst), pushes, "back-off respected");
    h.clock.0.fetch_add(2_000, Ordering::SeqCst);
    h.state.fleet.reconcile_once().await;
    assert_eq!(h.robot.pushes.load(Ordering::SeqCst), pushes + 1, "pushed again");
    assert_eq!(audit_rows(&h).await.iter().filter(|r| r.0 == "drift").count(), 2, "the reconciler's answer audited");
    // The same answer again is retried, not audited again.
    h.clock.0.fetch_add(4_000, Ordering::SeqCst);
    h.state.fleet.reconcile_once().await;
    assert_eq!(h.robot.pushes.load(Ordering::SeqCst), pushes + 2, "pushed again");
    assert_eq!(audit_rows(&h).await.iter().filter(|r| r.0 == "drift").count(), 2, "no row per attempt");
    // Once it runs what it says, the change is in force: no drift, nothing pending.
    h.robot.lies.store(false, Ordering::SeqCst);
    h.clock.0.fetch_add(8_000, Ordering::SeqCst);
    h.state.fleet.reconcile_once().await;
    let state = call(&h, "GET", "/api/v1/robots/r1/config", None, None).await;
    assert_eq!(
        (&state.body["pending"], &state.body["drift"]),
        (&false.into(), &serde_json::json!([])),
        "{}",
        state.body
    );
    assert_eq!(audit_rows(&h).await.last().map(|r| r.0.clone()).as_deref(), Some("applied"));
}

#[tokio::test]
async fn a_robot_that_rebooted_without_its_settings_is_found_drifting_and_given_them_back() {
    let h = harness().await;
    let put = call(
        &h,
        "PUT",
        "/api/v1/robots/r1/config",
        Some(r#"{"settle_ms": 700, "entropy_threshold": 0.4, "pinned": {"freq_khz": 1267200, "speed_mps": 0.5}}"#),
        None,
    )
    .await;
    assert_eq!(put.status, StatusCode::OK, "{}", put.body);
    h.state.fleet.reconcile_once().await;
    assert_eq!(audit_rows(&h).await.iter().filter(|r| r.0 == "drift").count(), 0, "no drift while in force");
    // A new boot reports the defaults (the robot forgot): drift, one row, then pushed whole.
    let defaults = ControlParams::defaults(&grid(), ControllerKind::Frontier);
    *h.robot.params.lock().expect("lock") = defaults.clone();
    reboot(&h, "b2", &defaults);
    let drifting = call(&h, "GET", "/api/v1/robots/r1/config", None, None).await;
    assert_eq!(
        drifting.body["drift"],
        serde_json::json!(["entropy_threshold", "settle_ms", "pinned"]),
        "{}",
        drifting.body
    );
    let robot = call(&h, "GET", "/api/v1/robots/r1", None, None).await;
    assert_eq!(robot.body["drift"], drifting.body["drift"], "the robot's view says so too");
    assert!(metrics(&h).await.contains("fleet_config_drift_fields{robot=\"r1\"} 3"), "{}", metrics(&h).await);
    h.state.fleet.reconcile_once().await;
    assert!(metrics(&h).await.contains("fleet_config_drift_fields{robot=\"r1\"} 0"), "{}", metrics(&h).await);
    let pushed = h.robot.last.lock().expect("lock").clone().expect("pushed");
    assert_eq!(
        pushed.change.names(),
        ["entropy_threshold", "settle_ms", "pinned"],
        "what drifted, not the whole configuration (an older robot refuses what it does not know)"
    );
    let rows = audit_rows(&h).await;
    let drift: Vec<_> = rows.iter().filter(|r| r.0 == "drift").collect();
    assert_eq!(drift.len(), 1, "{rows:?}");
    assert_eq!(drift[0].1, "reconciler", "{rows:?}");
    assert!(drift[0].4.contains("re-applying"), "{rows:?}");
    let state = call(&h, "GET", "/api/v1/robots/r1/config", None, None).await;
    assert_eq!(
        (&state.body["pending"], &state.body["drift"]),
        (&false.into(), &serde_json::json!([])),
        "{}",
        state.body
    );
    assert_eq!(state.body["reported"]["pinned"], serde_json::json!({"freq_khz": 1267200, "speed_mps": 0.5}));
    assert_eq!(rows.last().map(|r| r.0.as_str()), Some("applied"), "the robot's account of the re-apply: {rows:?}");
    // Another reboot, and the operator accepts what it runs: no drift, no push, audited.
    reboot(&h, "b3", &defaults);
    let pushes = h.robot.pushes.load(Ordering::SeqCst);
    let accept = call(&h, "POST", "/api/v1/robots/r1/config/accept", None, Some("\"1\"")).await;
    assert_eq!((accept.status, accept.etag.as_deref()), (StatusCode::OK, Some("\"2\"")), "{}", accept.body);
    assert_eq!((&accept.body["drift"], &accept.body["expected"]["settle_ms"]), (&serde_json::json!([]), &500.into()));
    h.state.fleet.reconcile_once().await;
    assert_eq!(h.robot.pushes.load(Ordering::SeqCst), pushes, "nothing pushed");
    assert_eq!(
        audit_rows(&h).await.last().map(|r| (r.0.clone(), r.1.clone())),
        Some(("accepted_reported".into(), "olivia".into()))
    );
    let stale = call(&h, "POST", "/api/v1/robots/r1/config/accept", None, Some("\"1\"")).await;
    assert_eq!(stale.status, StatusCode::PRECONDITION_FAILED, "{}", stale.body);
}

/// `/metrics` as text.
async fn metrics(h: &Harness) -> String {
    let req = Request::builder().uri("/metrics").header("authorization", format!("Bearer {}", h.token));
    let res = app(h.state.clone()).oneshot(req.body(Body::empty()).expect("request")).await.expect("infallible");
    String::from_utf8_lossy(&res.into_body().collect().await.expect("body").to_bytes()).into_owned()
}

/// The robot's new boot, with `params`, as its info reports it.
fn reboot(h: &Harness, boot: &str, params: &ControlParams) {
    let info = info(boot, params);
    let json = serde_json::to_string(&info).expect("json");
    BatchWriter::new(&h.db).expect("writer").write(&[Item::Info(info, json)]).expect("new boot");
}

/// r1's info in `boot`, running `params`.
fn info(boot: &str, params: &ControlParams) -> Info {
    Info {
        schema: SCHEMA_VERSION,
        robot: "r1".into(),
        boot: boot.into(),
        t_ms: proto::clock::now_ms(),
        agent_version: "test".into(),
        plant: "sim".into(),
        profile: "tx2".into(),
        app: "corners".into(),
        freqs_khz: grid().freqs.iter().map(|f| f.0).collect(),
        speeds_mps: grid().speeds.iter().map(|s| s.0).collect(),
        telemetry_period_ms: 1000,
        config: ConfigWire::from_params(params, &grid()),
    }
}

#[tokio::test]
async fn a_second_change_to_an_offline_robot_keeps_the_first() {
    let h = harness().await;
    offline(&h);
    for body in [r#"{"settle_ms": 777}"#, r#"{"entropy_threshold": 0.4}"#] {
        let put = call(&h, "PUT", "/api/v1/robots/r1/config", Some(body), None).await;
        assert_eq!(put.status, StatusCode::ACCEPTED, "{}", put.body);
    }
    let c = call(&h, "GET", "/api/v1/robots/r1/config", None, None).await;
    assert_eq!(
        (&c.body["expected"]["settle_ms"], &c.body["expected"]["entropy_threshold"]),
        (&777.into(), &0.4.into()),
        "{}",
        c.body
    );
    assert_eq!(c.body["drift"], serde_json::json!(["entropy_threshold", "settle_ms"]), "{}", c.body);
    // Back online: both pushed, in one change.
    BatchWriter::new(&h.db)
        .expect("writer")
        .write(&[Item::Presence { robot: "r1".into(), online: true, t_ms: 2 }])
        .expect("online");
    h.state.fleet.reconcile_once().await;
    let pushed = h.robot.last.lock().expect("lock").clone().expect("pushed");
    assert_eq!(pushed.change.names(), ["entropy_threshold", "settle_ms"]);
    let c = call(&h, "GET", "/api/v1/robots/r1/config", None, None).await;
    assert_eq!((&c.body["pending"], &c.body["drift"]), (&false.into(), &serde_json::json!([])), "{}", c.body);
}

#[tokio::test]
async fn a_desired_state_the_robot_refuses_is_not_pushed_again_until_something_changes() {
    let h = harness().await;
    let put = call(&h, "PUT", "/api/v1/robots/r1/config", Some(r#"{"settle_ms": 700}"#), None).await;
    assert_eq!(put.status, StatusCode::OK, "{}", put.body);
    let defaults = ControlParams::defaults(&grid(), ControllerKind::Frontier);
    *h.robot.params.lock().expect("lock") = defaults.clone();
    h.robot.refuses.store(true, Ordering::SeqCst);
    reboot(&h, "b2", &defaults);
    h.state.fleet.reconcile_once().await;
    let outcomes = |rows: Vec<(String, String, serde_json::Value, serde_json::Value, String)>| -> Vec<String> {
        rows.into_iter().map(|r| r.0).collect()
    };
    assert_eq!(outcomes(audit_rows(&h).await), ["applied", "drift", "rejected"]);
    let pushes = h.robot.pushes.load(Ordering::SeqCst);
    for _ in 0..3 {
        h.clock.0.fetch_add(120_000, Ordering::SeqCst);
        h.state.fleet.reconcile_once().await;
    }
    assert_eq!(h.robot.pushes.load(Ordering::SeqCst), pushes, "not pushed again");
    assert_eq!(outcomes(audit_rows(&h).await), ["applied", "drift", "rejected"], "no row per round");
    let c = call(&h, "GET", "/api/v1/robots/r1/config", None, None).await;
    assert_eq!(c.body["drift"], serde_json::json!(["settle_ms"]), "the drift stays shown: {}", c.body);
    // A new boot is tried once more.
    reboot(&h, "b3", &defaults);
    h.state.fleet.reconcile_once().await;
    assert_eq!(h.robot.pushes.load(Ordering::SeqCst), pushes + 1, "tried on the new boot");
}

/// Marks r1 offline.
fn offline(h: &Harness) {
    BatchWriter::new(&h.db)
        .expect("writer")
        .write(&[Item::Presence { robot: "r1".into(), online: false, t_ms: 1 }])
        .expect("offline");
}
