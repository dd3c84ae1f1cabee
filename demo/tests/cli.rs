//! `fleet-demo`: the production server and simulated robots over mutual TLS, joined by an agent
//! with the file the demo enrolled for its user.

use std::process::{Command, Stdio};
use std::time::Duration;
use testkit::{Killed, http_until};

const T: Duration = Duration::from_secs(60);

#[test]
fn the_demo_runs_over_mutual_tls_and_an_agent_with_its_enrolled_file_joins() {
    let dir = tempfile::tempdir().expect("dir");
    let (http, zenoh) = (testkit::port(), testkit::port());
    let demo_dir = dir.path().join("demo");
    let demo = Command::new(env!("CARGO_BIN_EXE_fleet-demo"))
        .args(["--robots", "2", "--http", &format!("127.0.0.1:{http}")])
        .args(["--listen", &format!("quic/127.0.0.1:{zenoh}")])
        .arg("--db")
        .arg(format!("sqlite://{}?mode=rwc", dir.path().join("demo.db").display()))
        .arg("--dir")
        .arg(&demo_dir)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .spawn()
        .expect("demo starts");
    let _demo = Killed(demo);
    http_until(http, T, "/api/v1/robots", "the demo's robots online with telemetry", |s, b| {
        let v: serde_json::Value = serde_json::from_str(b).unwrap_or_default();
        let live =
            |id: &str| v["items"].as_array().into_iter().flatten().any(|r| r["id"] == id && r["freq_khz"].is_i64());
        s == 200 && live("robot-1") && live("robot-2")
    });
    let ingest = http_until(http, T, "/api/v1/ingest", "the ingest's counters", |s, _| s == 200);
    let ingest: serde_json::Value = serde_json::from_str(&ingest).expect("json");
    assert_eq!(ingest["bus"]["insecure_listeners"], serde_json::json!([]), "{ingest}");
    // Mutual TLS: a client that trusts the demo's CA but shows no certificate cannot join.
    let mut stranger = zenoh::Config::default();
    stranger.insert_json5("mode", "\"client\"").expect("mode");
    stranger.insert_json5("connect/endpoints", &format!("[\"quic/127.0.0.1:{zenoh}\"]")).expect("endpoint");
    let ca = demo_dir.join("pki").join("ca.pem").display().to_string();
    stranger.insert_json5("transport/link/tls/root_ca_certificate", &format!("{ca:?}")).expect("ca");
    let rt = tokio::runtime::Runtime::new().expect("runtime");
    let joined = rt.block_on(async { tokio::time::timeout(T, zenoh::open(stranger).into_future()).await });
    assert!(matches!(joined, Ok(Err(_))), "a client without a certificate joined the demo (or hung)");
    // The robot the demo enrolled for its user, as the demo's start line says.
    let agent = std::path::Path::new(env!("CARGO_BIN_EXE_fleet-demo")).with_file_name("fleet-agent");
    assert!(agent.exists(), "{} is not built: cargo build -p agent", agent.display());
    let mine = Command::new(&agent)
        .args(["run", "--robot-id", "my-robot", "--speedup", "5", "--state-dir"])
        .arg(dir.path().join("my-robot-state"))
        .arg("--zenoh-config")
        .arg(demo_dir.join("robots").join("my-robot.json5"))
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .spawn()
        .expect("agent starts");
    let _mine = Killed(mine);
    http_until(http, T, "/api/v1/robots/my-robot", "my-robot online with telemetry", |s, b| {
        let v: serde_json::Value = serde_json::from_str(b).unwrap_or_default();
        s == 200 && v["online"] == true && v["freq_khz"].is_i64()
    });
}

#[test]
fn a_fleet_size_out_of_range_is_refused_by_name() {
    for robots in ["0", "101", "many"] {
        let out = Command::new(env!("CARGO_BIN_EXE_fleet-demo")).args(["--robots", robots]).output().expect("runs");
        assert!(!out.status.success(), "--robots {robots} accepted");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("--robots"), "--robots {robots}: {stderr}");
    }
}

#[test]
fn off_loopback_the_demo_needs_a_token_for_reads_and_says_so() {
    use std::io::{BufRead, BufReader, Read, Write};
    let dir = tempfile::tempdir().expect("dir");
    let (http, zenoh) = (testkit::port(), testkit::port());
    let mut demo = Command::new(env!("CARGO_BIN_EXE_fleet-demo"))
        .args(["--robots", "1", "--http", &format!("0.0.0.0:{http}")])
        .args(["--listen", &format!("quic/127.0.0.1:{zenoh}")])
        .arg("--db")
        .arg(format!("sqlite://{}?mode=rwc", dir.path().join("demo.db").display()))
        .arg("--dir")
        .arg(dir.path().join("demo"))
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .spawn()
        .expect("demo starts");
    let stdout = demo.stdout.take().expect("stdout");
    let _demo = Killed(demo);
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                return;
            }
        }
    });
    let (mut token, mut said) = (None, false);
    while token.is_none() || !said {
        let line = rx.recv_timeout(T).expect("the demo's start lines");
        if let Some(t) = line.strip_prefix("operator token (this run only): ") {
            token = Some(t.trim().to_owned());
        }
        said |= line.contains("not loopback") && line.contains("every read needs a token");
    }
    let token = token.expect("token");
    http_until(http, T, "/healthz", "the demo serving", |s, _| s == 200);
    let get = |auth: Option<&str>| {
        let mut s = std::net::TcpStream::connect(("127.0.0.1", http)).expect("connect");
        s.set_read_timeout(Some(Duration::from_secs(10))).expect("timeout");
        let auth = auth.map(|t| format!("Authorization: Bearer {t}\r\n")).unwrap_or_default();
        write!(s, "GET /api/v1/robots HTTP/1.0\r\nHost: localhost\r\n{auth}\r\n").expect("send");
        let mut text = String::new();
        s.read_to_string(&mut text).expect("read");
        text.split_whitespace().nth(1).and_then(|c| c.parse::<u16>().ok()).unwrap_or(0)
    };
    assert_eq!(get(None), 401, "a read without a token off loopback");
    assert_eq!(get(Some(&token)), 200, "the printed token reads");
}
