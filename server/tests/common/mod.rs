//! Helpers of the server's end-to-end tests: a real SQLite file, the ingest's real writer, the
//! router called directly, and messages as a robot (or an attacker) would publish them.
#![allow(dead_code)] // each test file uses some of them

use axum::body::Body;
use axum::http::{Request, StatusCode};
use futures::future::BoxFuture;
use http_body_util::BodyExt;
use proto::grid::Grid;
use proto::params::{ControlParams, ControllerKind};
use proto::units::{Khz, MetresPerSecond};
use proto::wire::{
    self, CommandReply, ConfigProposal, ConfigReply, ConfigWire, Info, Phase, SCHEMA_VERSION, Telemetry,
};
use server::auth::Tokens;
use server::db::Db;
use server::http::{AppState, app};
use server::ingest::Stats;
use server::service::{Fleet, FleetLink, LinkError, SystemClock};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tower::ServiceExt;

/// A fresh database file in a temporary directory (kept as long as the directory).
pub async fn temp_db() -> (Db, tempfile::TempDir) {
    let dir = tempfile::tempdir().expect("temporary directory");
    let db = Db::open(&format!("sqlite://{}?mode=rwc", dir.path().join("fleet.db").display())).await.expect("db");
    (db, dir)
}

pub fn grid() -> Grid {
    Grid {
        freqs: vec![Khz(345_600), Khz(1_267_200), Khz(2_035_200)],
        speeds: vec![MetresPerSecond(0.2), MetresPerSecond(0.5)],
    }
}

/// A valid telemetry sample of `robot`, dated now.
pub fn telemetry(robot: &str, boot: &str, seq: u64) -> Telemetry {
    Telemetry {
        schema: SCHEMA_VERSION,
        robot: robot.into(),
        boot: boot.into(),
        seq,
        t_ms: proto::clock::now_ms(),
        period_ms: 1000,
        freq_khz: 345_600,
        speed_target_mps: 0.2,
        cpu_w: Some(1.0),
        motor_w: Some(2.0),
        base_w: Some(0.5),
        speed_mps: Some(0.2),
        throughput_mean: Some(1.0),
        throughput_min: Some(1.0),
        entropy_bits: Some(6.5),
        event_rate: Some(1e5),
        controller: proto::params::ControllerKind::Frontier,
        phase: Phase::Converged,
        energy_j: Some(3.5),
        distance_m: 0.2,
        energy_total_j: 3.5,
        distance_total_m: 0.2,
    }
}

/// A valid info of `robot` running `app` on [`grid`].
pub fn info(robot: &str, app: &str) -> Info {
    let params = ControlParams::defaults(&grid(), ControllerKind::Frontier);
    Info {
        schema: SCHEMA_VERSION,
        robot: robot.into(),
        boot: "b1".into(),
        t_ms: proto::clock::now_ms(),
        agent_version: "test".into(),
        plant: "sim".into(),
        profile: "tx2".into(),
        app: app.into(),
        freqs_khz: grid().freqs.iter().map(|f| f.0).collect(),
        speeds_mps: grid().speeds.iter().map(|s| s.0).collect(),
        telemetry_period_ms: 1000,
        config: ConfigWire::from_params(&params, &grid()),
    }
}

/// JSON bytes of a message, as the wire carries it.
pub fn bytes<T: serde::Serialize>(msg: &T) -> Vec<u8> {
    wire::encode(msg)
}

/// A link to robots that never answer (these tests do not configure robots).
#[derive(Debug)]
pub struct NoRobots;

impl FleetLink for NoRobots {
    fn push_config(&self, robot: &str, _p: &ConfigProposal) -> BoxFuture<'static, Result<ConfigReply, LinkError>> {
        let key = wire::key(robot, "config");
        Box::pin(async move { Err(LinkError::NoReply(key)) })
    }
    fn survey(&self, robot: &str, _actor: &str) -> BoxFuture<'static, Result<CommandReply, LinkError>> {
        let key = wire::key(robot, "command");
        Box::pin(async move { Err(LinkError::NoReply(key)) })
    }
}

/// The router's state over `db` and an ingest's counters, reads open to all.
pub fn state(db: &Db, stats: Arc<Stats>, tokens: Tokens) -> AppState {
    AppState {
        stats,
        fleet: Fleet::new(db.clone(), Arc::new(NoRobots), Arc::new(SystemClock)),
        tokens: Arc::new(tokens),
        public_read: true,
        web: Default::default(),
    }
}

/// What a request answered.
#[derive(Debug)]
pub struct Answer {
    pub status: StatusCode,
    pub headers: axum::http::HeaderMap,
    pub body: String,
}

impl Answer {
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_str(&self.body).unwrap_or_else(|e| panic!("not JSON ({e}): {}", self.body))
    }

    /// The fields a 422 names.
    pub fn fields(&self) -> Vec<String> {
        let body = self.json();
        let fields = body["fields"].as_array().unwrap_or_else(|| panic!("no fields: {}", self.body));
        fields.iter().map(|f| f["field"].as_str().unwrap_or("").to_owned()).collect()
    }
}

/// Calls the router once; `token` as a bearer, `body` as JSON.
pub async fn call(state: &AppState, method: &str, uri: &str, token: Option<&str>, body: Option<&str>) -> Answer {
    let mut req = Request::builder().method(method).uri(uri);
    if let Some(t) = token {
        req = req.header("authorization", format!("Bearer {t}"));
    }
    if body.is_some() {
        req = req.header("content-type", "application/json");
    }
    let req = req.body(Body::from(body.unwrap_or_default().to_owned())).expect("request");
    let res = tokio::time::timeout(Duration::from_secs(10), app(state.clone()).oneshot(req))
        .await
        .unwrap_or_else(|_| panic!("{method} {uri} not answered within 10 s"))
        .expect("infallible");
    let (status, headers) = (res.status(), res.headers().clone());
    let body = res.into_body().collect().await.expect("body").to_bytes();
    Answer { status, headers, body: String::from_utf8_lossy(&body).into_owned() }
}

/// Waits (polling every 10 ms, at most `timeout`) until `done` holds; panics with `what` if not.
pub async fn wait_until(timeout: Duration, what: &str, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < timeout, "timed out after {timeout:?} waiting for {what}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// This process's resident memory (Linux), bytes.
pub fn rss_bytes() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").expect("/proc/self/status");
    let kb: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .expect("VmRSS in /proc/self/status");
    kb * 1024
}

/// A `fleet-server serve` process (reads open to all, no tokens), killed when dropped so a
/// failing test leaves none behind.
pub struct ServeProcess {
    pub child: std::process::Child,
    pub http: u16,
}

impl Drop for ServeProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `serve` on the database `db` listening for Zenoh on `zenoh`, and waits (at most a
/// minute) until `/readyz` answers 200.
pub fn serve_process(db: &str, zenoh: &str) -> ServeProcess {
    use std::process::{Command, Stdio};
    let timeout = Duration::from_secs(60);
    let http = testkit::port();
    let child = Command::new(env!("CARGO_BIN_EXE_fleet-server"))
        .args(["serve", "--public-read", "--db", db, "--http", &format!("127.0.0.1:{http}"), "--listen", zenoh])
        .env("FLEET_TOKENS", "/nonexistent/fleet-tokens.jsonl")
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("server starts");
    let start = Instant::now();
    while !matches!(testkit::http_get(http, "/readyz"), Ok((200, _))) {
        assert!(start.elapsed() < timeout, "server on {db} not ready within {timeout:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
    ServeProcess { child, http }
}
