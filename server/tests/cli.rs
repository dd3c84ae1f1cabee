//! The `fleet-server` command line: tokens are printed once and stored hashed; bad input is named.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(60);

fn server_cmd() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fleet-server"))
}

#[test]
fn token_add_prints_a_token_once_and_stores_only_its_hash() {
    let dir = tempfile::tempdir().expect("dir");
    let file = dir.path().join("tokens.jsonl");
    let out = server_cmd()
        .args(["token", "add", "alice", "--role", "operator", "--tokens"])
        .arg(&file)
        .output()
        .expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let token = String::from_utf8_lossy(&out.stdout).trim().to_owned();
    assert!(token.starts_with("fe_") && token.len() > 40, "{token}");
    let stored = std::fs::read_to_string(&file).expect("file");
    assert!(!stored.contains(&token), "the token itself is not stored");
    let tokens = server::auth::Tokens::load(&file).expect("loads");
    assert_eq!(tokens.verify(&token).map(|p| p.name), Some("alice".to_owned()));
    // (arguments, error text)
    let table: [(&[&str], &str); 3] = [
        (&["token", "add", "alice", "--role", "viewer"], "exists already"),
        (&["token", "add", "bob", "--role", "admin"], "role must be viewer or operator"),
        (&["token", "add", "b o b", "--role", "viewer"], "token name must be"),
    ];
    for (args, text) in table {
        let out = server_cmd().args(args).arg("--tokens").arg(&file).output().expect("runs");
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(text), "{args:?}: {stderr}");
    }
}

#[test]
fn pki_init_and_robot_enroll_make_private_files_and_name_bad_input() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().expect("dir");
    let pki = dir.path().join("pki");
    let out = server_cmd().args(["pki", "init", "--dir"]).arg(&pki).output().expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("serve with: fleet-server serve --zenoh-config"));
    let robot = dir.path().join("r1.json5");
    let out = server_cmd()
        .args(["robot", "enroll", "r1", "--dir"])
        .arg(&pki)
        .arg("--out")
        .arg(&robot)
        .output()
        .expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::metadata(&robot).expect("file").permissions().mode() & 0o777, 0o600);
    let acl = std::fs::read_to_string(pki.join("server.json5")).expect("server config");
    assert!(acl.contains("fleet/r1/**"), "the enrolled robot is in the server's access control: {acl}");
    // (arguments, error text)
    let table: [(Vec<&str>, &str); 3] = [
        (vec!["pki", "init", "--dir"], "a fleet CA is never overwritten"),
        (vec!["robot", "enroll", "R 1", "--out", "/dev/null", "--dir"], "robot id must match"),
        (
            vec!["robot", "enroll", "r2", "--connect", "tcp/10.0.0.1:7447", "--out", "/dev/null", "--dir"],
            "endpoint must be tls/",
        ),
    ];
    for (args, text) in table {
        let out = server_cmd().args(&args).arg(&pki).output().expect("runs");
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(text), "{args:?}: {stderr}");
    }
    // Revoked: out of the access control, and never enrolled again.
    let out = server_cmd().args(["robot", "revoke", "r1", "--dir"]).arg(&pki).output().expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let acl = std::fs::read_to_string(pki.join("server.json5")).expect("server config");
    assert!(!acl.contains("fleet/r1/**"), "a revoked robot is out of the access control: {acl}");
    let table: [(Vec<&str>, &str); 3] = [
        (vec!["robot", "revoke", "r1", "--dir"], "r1 is not enrolled"),
        (vec!["robot", "revoke", "r9", "--dir"], "r9 is not enrolled"),
        (vec!["robot", "enroll", "r1", "--out", "/dev/null", "--dir"], "r1 was revoked"),
    ];
    for (args, text) in table {
        let out = server_cmd().args(&args).arg(&pki).output().expect("runs");
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(text), "{args:?}: {stderr}");
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").expect("bind").local_addr().expect("addr").port()
}

/// A plain HTTP/1.0 GET on loopback: (status, body).
fn http_get(port: u16, path: &str) -> std::io::Result<(u16, String)> {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port))?;
    s.set_read_timeout(Some(Duration::from_secs(5)))?;
    write!(s, "GET {path} HTTP/1.0\r\nHost: localhost\r\n\r\n")?;
    let mut text = String::new();
    s.read_to_string(&mut text)?;
    let status = text.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    let body = text.split_once("\r\n\r\n").map(|(_, b)| b.to_owned()).unwrap_or_default();
    Ok((status, body))
}

/// A child process killed when the test ends, however it ends.
struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Polls `GET path` until `done(status, body)` (every 100 ms, at most `T`); on time-out, fails
/// with the last answer.
fn until(port: u16, path: &str, what: &str, done: impl Fn(u16, &str) -> bool) -> String {
    let start = Instant::now();
    loop {
        let last = http_get(port, path);
        if let Ok((status, body)) = &last
            && done(*status, body)
        {
            return body.clone();
        }
        assert!(start.elapsed() < T, "timed out after {T:?} waiting for {what}; last answer: {last:?}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn the_demo_runs_over_mutual_tls_and_an_agent_with_its_enrolled_file_joins() {
    let dir = tempfile::tempdir().expect("dir");
    let (http, zenoh) = (free_port(), free_port());
    let demo_dir = dir.path().join("demo");
    let demo = server_cmd()
        .args(["demo", "--robots", "2", "--http", &format!("127.0.0.1:{http}")])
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
    until(http, "/api/v1/robots", "the demo's robots online with telemetry", |s, b| {
        let v: serde_json::Value = serde_json::from_str(b).unwrap_or_default();
        let live =
            |id: &str| v["items"].as_array().into_iter().flatten().any(|r| r["id"] == id && r["freq_khz"].is_i64());
        s == 200 && live("robot-1") && live("robot-2")
    });
    let ingest = until(http, "/api/v1/ingest", "the ingest's counters", |s, _| s == 200);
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
    let agent = std::path::Path::new(env!("CARGO_BIN_EXE_fleet-server")).with_file_name("fleet-agent");
    assert!(agent.exists(), "{} is not built: cargo build -p agent", agent.display());
    let mine = Command::new(&agent)
        .args(["run", "--robot-id", "my-robot", "--speedup", "5", "--zenoh-config"])
        .arg(demo_dir.join("robots").join("my-robot.json5"))
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .spawn()
        .expect("agent starts");
    let _mine = Killed(mine);
    until(http, "/api/v1/robots/my-robot", "my-robot online with telemetry", |s, b| {
        let v: serde_json::Value = serde_json::from_str(b).unwrap_or_default();
        s == 200 && v["online"] == true && v["freq_khz"].is_i64()
    });
}

#[test]
fn serve_refuses_a_plain_listener_off_loopback_unless_insecure() {
    let dir = tempfile::tempdir().expect("dir");
    let db = format!("sqlite://{}?mode=rwc", dir.path().join("fleet.db").display());
    let (http, zenoh) = (free_port(), free_port());
    let serve = |extra: &[&str]| {
        let mut c = server_cmd();
        c.args(["serve", "--public-read", "--db", &db, "--http", &format!("127.0.0.1:{http}")])
            .args(["--listen", &format!("tcp/0.0.0.0:{zenoh}")])
            .args(extra)
            .env("FLEET_TOKENS", "/nonexistent/fleet-tokens.jsonl")
            .env("RUST_LOG", "warn");
        c
    };
    let out = serve(&[]).output().expect("runs");
    assert!(!out.status.success(), "served a plain listener on every interface");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains(&format!("refusing to listen without TLS on tcp/0.0.0.0:{zenoh}")), "{stderr}");
    assert!(stderr.contains("--insecure"), "{stderr}");
    assert!(!dir.path().join("fleet.db").exists(), "a refused start created the database");
    let child = serve(&["--insecure"]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().expect("serve starts");
    let _serve = Killed(child);
    let ready = until(http, "/readyz", "readiness", |s, _| s == 200);
    assert!(ready.contains("warning: --insecure") && ready.contains(&format!("tcp/0.0.0.0:{zenoh}")), "{ready}");
}
