//! Helpers for the end-to-end tests under `tests/tests/`: they run whole missions and explain a
//! failure with the full table, not just the number that missed.

use agent::bench::{self, BenchOptions, BenchReport, RunReport};
use agent::control::ControllerKind;
use agent::plant::sim::{self, Profile};
use std::path::PathBuf;

/// The repository root (the tests crate lives one level below it).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ has a parent").to_path_buf()
}

/// A fixture profile from `tests/fixtures/profiles/`.
pub fn fixture_profile(name: &str) -> Profile {
    let path = repo_root().join("tests/fixtures/profiles").join(name);
    Profile::load(path.to_str().expect("utf-8 path")).unwrap_or_else(|e| panic!("fixture {name}: {e}"))
}

/// Runs the bench on `profile` over every built-in environment and app.
pub fn bench_all(profile: Profile, controllers: &[ControllerKind], noise: Option<f64>, seed: u64) -> BenchReport {
    bench_on(profile, sim::builtin_environments(), controllers, noise, seed)
}

/// Runs the bench on `profile` over `environments` and every app of the profile.
pub fn bench_on(
    profile: Profile,
    environments: Vec<sim::Environment>,
    controllers: &[ControllerKind],
    noise: Option<f64>,
    seed: u64,
) -> BenchReport {
    let apps = profile.apps.iter().map(|a| a.name.clone()).collect();
    let opts =
        BenchOptions { profile, environments, apps, controllers: controllers.to_vec(), seed, noise, trace: false };
    bench::run(&opts).expect("bench runs")
}

/// The environments of a fixture file under `tests/fixtures/environments/`.
pub fn fixture_environments(name: &str) -> Vec<sim::Environment> {
    let path = repo_root().join("tests/fixtures/environments").join(name);
    sim::load_environments(path.to_str().expect("utf-8 path")).unwrap_or_else(|e| panic!("fixture {name}: {e}"))
}

/// Prints `controller`'s worst figures over `report` (stationary environments only for below-throughput
/// ticks and changes), for the record: `cargo test -p fleet-tests --test controller_bench -- --nocapture`.
pub fn print_worst(report: &BenchReport, controller: &str, case: &str) {
    let runs: Vec<&RunReport> = report.runs.iter().filter(|r| r.controller == controller).collect();
    let stationary = |r: &&&RunReport| ["low", "medium", "high"].contains(&r.environment.as_str());
    let worst = runs.iter().max_by(|a, b| a.ratio_to_oracle.total_cmp(&b.ratio_to_oracle));
    let below = runs.iter().map(|r| r.below_throughput_fraction).fold(0.0, f64::max);
    let below_stationary = runs.iter().filter(stationary).map(|r| r.below_throughput_fraction).fold(0.0, f64::max);
    let changes = runs.iter().filter(stationary).map(|r| r.config_changes_after_converge).max().unwrap_or(0);
    if let Some(w) = worst {
        println!(
            "{case}: {controller} worst ratio {:.4} ({} {}), below-throughput ticks {:.2} % ({:.2} % stationary), changes after converging {changes} (stationary)",
            w.ratio_to_oracle,
            w.environment,
            w.app,
            100.0 * below,
            100.0 * below_stationary
        );
    }
}

/// Checks that `frontier` has a lower mission J/m than `paper` on every environment and app.
pub fn check_frontier_beats_paper(report: &BenchReport, what: &str) {
    let bad: Vec<String> = report
        .runs
        .iter()
        .filter(|r| r.controller == "frontier")
        .filter_map(|ours| {
            let theirs = find(report, "paper", &ours.environment, &ours.app);
            (ours.ratio_to_oracle >= theirs.ratio_to_oracle).then(|| {
                format!(
                    "{} {}: frontier {:.4} x oracle, paper {:.4}",
                    ours.environment, ours.app, ours.ratio_to_oracle, theirs.ratio_to_oracle
                )
            })
        })
        .collect();
    assert!(bad.is_empty(), "{what}: frontier does not beat paper on\n{}\n\n{}", bad.join("\n"), bench::table(report));
}

/// The run of `controller` on `environment` x `app`.
pub fn find<'a>(report: &'a BenchReport, controller: &str, environment: &str, app: &str) -> &'a RunReport {
    report
        .runs
        .iter()
        .find(|r| r.controller == controller && r.environment == environment && r.app == app)
        .unwrap_or_else(|| panic!("no run {controller} {environment} {app}\n{}", bench::table(report)))
}

/// Checks `ok` for every run of `controller`, collecting every failure with the table.
pub fn check_runs(report: &BenchReport, controller: &str, what: &str, ok: impl Fn(&RunReport) -> bool) {
    let bad: Vec<String> = report
        .runs
        .iter()
        .filter(|r| r.controller == controller && !ok(r))
        .map(|r| format!("{} {}: {r:?}", r.environment, r.app))
        .collect();
    assert!(bad.is_empty(), "{controller}: {what} fails on\n{}\n\n{}", bad.join("\n"), bench::table(report));
}

pub mod browser;

pub mod fleet {
    //! A fleet on loopback: an in-process server and simulated robots, each with its own Zenoh
    //! session on 127.0.0.1, multicast scouting off, every wait under a timeout.

    use agent::bus::ZenohOptions;
    use agent::simrobot::{self, SimSetup};
    use server::db::Db;
    use server::ingest::IngestOptions;
    use server::serve::{self, Running, ServeOptions};
    use std::future::Future;
    use std::path::Path;
    use std::time::{Duration, Instant};
    use tokio::sync::watch;

    pub use testkit::port;

    /// A fresh endpoint `tcp/127.0.0.1:<port>`, the port reserved for this test process
    /// ([`testkit::port`]: no other test, process or connection takes it).
    pub fn endpoint() -> String {
        format!("tcp/127.0.0.1:{}", port())
    }

    /// A telemetry sample of `robot`, of a boot named `forged` (what a hostile session sends).
    pub fn forged_telemetry(robot: &str, seq: u64) -> Vec<u8> {
        agent::wire::encode(&agent::wire::Telemetry {
            schema: agent::wire::SCHEMA_VERSION,
            robot: robot.into(),
            boot: "forged".into(),
            seq,
            t_ms: std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).expect("clock").as_millis() as i64,
            period_ms: 100,
            freq_khz: 960_000,
            speed_target_mps: 0.3,
            cpu_w: Some(1.0),
            motor_w: Some(1.0),
            base_w: Some(0.5),
            speed_mps: Some(0.3),
            throughput_mean: Some(1.0),
            throughput_min: Some(1.0),
            entropy_bits: Some(6.0),
            event_rate: Some(10_000.0),
            controller: proto::params::ControllerKind::Frontier,
            phase: agent::wire::Phase::Converged,
            energy_j: Some(0.1),
            distance_m: 0.03,
            energy_total_j: 0.1,
            distance_total_m: 0.03,
        })
    }

    /// A Zenoh client of `endpoint` that trusts the CA `ca` and presents `identity` (certificate
    /// and key files), if any, with no access control of its own (as a compromised robot's
    /// would be).
    pub fn tls_client(endpoint: &str, ca: &Path, identity: Option<(&Path, &Path)>) -> zenoh::Config {
        let mut tls = serde_json::json!({ "root_ca_certificate": ca.display().to_string() });
        if let Some((cert, key)) = identity {
            tls["connect_certificate"] = cert.display().to_string().into();
            tls["connect_private_key"] = key.display().to_string().into();
            tls["enable_mtls"] = true.into();
        }
        let text = serde_json::json!({
            "mode": "client",
            "connect": { "endpoints": [endpoint] },
            "scouting": { "multicast": { "enabled": false } },
            "transport": { "link": { "tls": tls } },
        });
        zenoh::Config::from_json5(&text.to_string()).expect("client config")
    }

    /// The certificate and key an enrolled robot's `file` embeds, written as `STEM.pem` and
    /// `STEM.key` in `dir` (to present that identity from a session of the test's own).
    pub fn identity_of(file: &Path, dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
        use base64::Engine as _;
        let text = std::fs::read_to_string(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let v: serde_json::Value = serde_json::from_str(&text).expect("json");
        let tls = &v["transport"]["link"]["tls"];
        let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or("robot").to_owned();
        let pem = |field: &str, ext: &str| {
            let b64 = tls[field].as_str().unwrap_or_else(|| panic!("{field} in {}", file.display()));
            let path = dir.join(format!("{stem}.{ext}"));
            let bytes = base64::engine::general_purpose::STANDARD.decode(b64).expect("base64");
            std::fs::write(&path, bytes).expect("write");
            path
        };
        (pem("connect_certificate_base64", "pem"), pem("connect_private_key_base64", "key"))
    }

    /// The database URL of a file in `dir`.
    pub fn db_url(dir: &Path) -> String {
        format!("sqlite://{}?mode=rwc", dir.join("fleet.db").display())
    }

    /// Starts an in-process server on `db_url`, connecting to `connect` and listening on `listen`,
    /// readable without a token.
    pub async fn server(db_url: &str, connect: &[String], listen: &[String]) -> Running {
        server_with(db_url, connect, listen, server::auth::Tokens::in_memory(), true).await
    }

    /// Starts an in-process server on `db_url` joining Zenoh as `zenoh` says, readable without a
    /// token.
    pub async fn server_zenoh(db_url: &str, zenoh: ZenohOptions) -> Running {
        start(db_url, zenoh, server::auth::Tokens::in_memory(), true).await
    }

    /// Starts an in-process server with these tokens.
    pub async fn server_with(
        db_url: &str,
        connect: &[String],
        listen: &[String],
        tokens: server::auth::Tokens,
        public_read: bool,
    ) -> Running {
        let zenoh = ZenohOptions { connect: connect.to_vec(), listen: listen.to_vec(), ..ZenohOptions::default() };
        start(db_url, zenoh, tokens, public_read).await
    }

    async fn start(db_url: &str, zenoh: ZenohOptions, tokens: server::auth::Tokens, public_read: bool) -> Running {
        let opts = ServeOptions {
            tokens: std::sync::Arc::new(tokens),
            public_read,
            db_url: db_url.to_owned(),
            http: "127.0.0.1:0".parse().expect("addr"),
            zenoh,
            ingest: IngestOptions { batch_age: Duration::from_millis(10), ..IngestOptions::default() },
            secure_cookie: false,
            insecure: false,
            http_limits: server::http::HttpLimits::default(),
            retention: server::db::retention::Retention::default(),
            metrics: server::http::ops::MetricsScope::default(),
        };
        within(Duration::from_secs(20), "the server starts", serve::start(&opts)).await.expect("server starts")
    }

    /// A simulated robot running in a task until stopped.
    #[derive(Debug)]
    pub struct Robot {
        pub name: String,
        stop: watch::Sender<bool>,
        task: tokio::task::JoinHandle<agent::service::Summary>,
    }

    /// A fast robot for tests: 100 ms telemetry, 5x real time.
    pub fn fast(name: &str) -> SimSetup {
        SimSetup { environment: "low".into(), period: Duration::from_millis(100), speedup: 5.0, ..SimSetup::new(name) }
    }

    /// Starts `setup` on its own session.
    pub async fn robot(setup: SimSetup, zenoh: ZenohOptions) -> Robot {
        let name = setup.robot.clone();
        let (stop, mut rx) = watch::channel(false);
        let session = within(Duration::from_secs(20), "a robot session opens", zenoh.open()).await.expect("session");
        let task = tokio::spawn(async move {
            let shutdown = async move {
                let _ = rx.wait_for(|s| *s).await;
            };
            let summary = simrobot::run(&session, setup, shutdown).await.expect("robot runs");
            session.close().await.expect("session closes");
            summary
        });
        Robot { name, stop, task }
    }

    impl Robot {
        /// Stops the robot cleanly (its liveliness token goes at once) and returns what it sent.
        pub async fn stop(self) -> agent::service::Summary {
            let _ = self.stop.send(true);
            within(Duration::from_secs(20), "the robot stops", self.task).await.expect("robot task")
        }
    }

    /// Awaits `f`, failing the test with `what` after `timeout`.
    pub async fn within<T>(timeout: Duration, what: &str, f: impl Future<Output = T>) -> T {
        match tokio::time::timeout(timeout, f).await {
            Ok(v) => v,
            Err(_) => panic!("timed out after {timeout:?} waiting for: {what}"),
        }
    }

    /// Re-checks `cond` every 20 ms until it returns `Some`, failing with `what` and the last
    /// state seen after `timeout`.
    pub async fn eventually<T, S: std::fmt::Debug, F, Fut>(timeout: Duration, what: &str, mut cond: F) -> T
    where
        F: FnMut() -> Fut,
        Fut: Future<Output = Result<T, S>>,
    {
        let start = Instant::now();
        loop {
            match cond().await {
                Ok(v) => return v,
                Err(state) if start.elapsed() > timeout => {
                    panic!("timed out after {timeout:?} waiting for: {what}\nlast state: {state:#?}")
                }
                Err(_) => tokio::time::sleep(Duration::from_millis(20)).await,
            }
        }
    }

    /// Rows of `robot`, as (boot, seq) pairs.
    pub async fn seqs(db: &Db, robot: &str) -> Vec<(String, i64)> {
        db.telemetry_of(robot).await.expect("query").into_iter().map(|r| (r.boot, r.seq)).collect()
    }
}

pub mod http {
    //! A minimal HTTP/1.1 client for the end-to-end tests (one request per connection).

    use std::io::{Read, Write};
    use std::net::SocketAddr;
    use std::time::Duration;

    /// A response.
    #[derive(Debug, Clone)]
    pub struct Response {
        pub status: u16,
        pub headers: Vec<(String, String)>,
        pub body: String,
    }

    impl Response {
        /// The body as JSON (panics with the body when it is not).
        pub fn json(&self) -> serde_json::Value {
            serde_json::from_str(&self.body).unwrap_or_else(|e| panic!("not JSON ({e}): {}", self.body))
        }

        /// A header's value.
        pub fn header(&self, name: &str) -> Option<&str> {
            self.headers.iter().find(|(k, _)| k.eq_ignore_ascii_case(name)).map(|(_, v)| v.as_str())
        }
    }

    /// Sends one request; `token` goes in `Authorization: Bearer`, `body` as JSON.
    pub async fn request(
        addr: SocketAddr,
        method: &str,
        path: &str,
        token: Option<&str>,
        body: Option<&str>,
    ) -> Response {
        raw(addr, method, path, token, body, &[]).await
    }

    /// Sends one request with extra headers (a `Content-Type` among them replaces JSON).
    pub async fn raw(
        addr: SocketAddr,
        method: &str,
        path: &str,
        token: Option<&str>,
        body: Option<&str>,
        extra: &[(&str, &str)],
    ) -> Response {
        let extra: Vec<(String, String)> = extra.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        let (method, path, token, body) =
            (method.to_owned(), path.to_owned(), token.map(str::to_owned), body.map(str::to_owned));
        tokio::task::spawn_blocking(move || {
            let mut s = std::net::TcpStream::connect(addr).expect("connect");
            s.set_read_timeout(Some(Duration::from_secs(30))).expect("timeout");
            let mut req = format!("{method} {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n");
            if let Some(t) = &token {
                req.push_str(&format!("Authorization: Bearer {t}\r\n"));
            }
            let body = body.unwrap_or_default();
            for (k, v) in &extra {
                req.push_str(&format!("{k}: {v}\r\n"));
            }
            if !body.is_empty() || method == "PUT" || method == "POST" {
                if !extra.iter().any(|(k, _)| k.eq_ignore_ascii_case("content-type")) {
                    req.push_str("Content-Type: application/json\r\n");
                }
                req.push_str(&format!("Content-Length: {}\r\n", body.len()));
            }
            req.push_str("\r\n");
            s.write_all(req.as_bytes()).expect("write");
            s.write_all(body.as_bytes()).expect("write body");
            let mut raw = Vec::new();
            s.read_to_end(&mut raw).expect("read");
            let text = String::from_utf8_lossy(&raw).into_owned();
            let (head, rest) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
            let mut lines = head.lines();
            let status =
                lines.next().and_then(|l| l.split_whitespace().nth(1)).and_then(|c| c.parse().ok()).unwrap_or(0);
            let headers: Vec<(String, String)> = lines
                .filter_map(|l| l.split_once(':'))
                .map(|(k, v)| (k.trim().to_owned(), v.trim().to_owned()))
                .collect();
            let chunked =
                headers.iter().any(|(k, v)| k.eq_ignore_ascii_case("transfer-encoding") && v.contains("chunked"));
            let body = if chunked { dechunk(rest) } else { rest.to_owned() };
            Response { status, headers, body }
        })
        .await
        .expect("request task")
    }

    fn dechunk(mut s: &str) -> String {
        let mut out = String::new();
        while let Some((size, rest)) = s.split_once("\r\n") {
            let Ok(n) = usize::from_str_radix(size.trim(), 16) else { break };
            if n == 0 || rest.len() < n {
                break;
            }
            out.push_str(&rest[..n]);
            s = rest[n..].trim_start_matches("\r\n");
        }
        out
    }
}
