//! A real `fleet-server serve` (under a 1024 open-file limit) against clients that abuse HTTP,
//! over real sockets:
//! - idle and half-sent connections beyond the cap close the oldest idle ones instead of
//!   exhausting descriptors, so `/healthz` still answers at once and a live stream (busy, not
//!   idle) keeps streaming; a request head sent too slowly, and a keep-alive left idle, are closed
//!   after the header-read timeout;
//! - failed sign-ins from thousands of other addresses do not unlock a locked one, and the right
//!   token signs in from a locked address;
//! - a change carried by the dashboard's cookie from another origin is 403.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use testkit::{Killed, http_until};

const T: Duration = Duration::from_secs(30);

/// A `fleet-server serve` on a port of its own, its log in `dir/serve.log`.
struct Serve {
    port: u16,
    log: PathBuf,
    _child: Killed,
}

impl Serve {
    /// Under `prlimit --nofile=FDS:FDS` (soft and hard, so `serve` cannot raise it), with `extra` flags.
    fn start(dir: &Path, fds: u32, extra: &[&str]) -> Self {
        let (port, zenoh) = (testkit::port(), testkit::port());
        let log = dir.join("serve.log");
        let db = format!("sqlite://{}?mode=rwc", dir.join("fleet.db").display());
        let child = Command::new("prlimit")
            .arg(format!("--nofile={fds}:{fds}"))
            .arg("--")
            .arg(env!("CARGO_BIN_EXE_fleet-server"))
            .args(["serve", "--public-read", "--db", &db, "--http", &format!("127.0.0.1:{port}")])
            .args(["--listen", &format!("tcp/127.0.0.1:{zenoh}")])
            .args(extra)
            .env("FLEET_TOKENS", dir.join("tokens.jsonl"))
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).expect("log file"))
            .spawn()
            .expect("prlimit runs fleet-server (util-linux)");
        let serve = Serve { port, log, _child: Killed(child) };
        http_until(port, T, "/readyz", "the server to be ready", |s, _| s == 200);
        serve
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    fn connect(&self) -> TcpStream {
        let s = TcpStream::connect(("127.0.0.1", self.port)).expect("connect");
        s.set_read_timeout(Some(Duration::from_secs(5))).expect("timeout");
        s
    }

    /// `GET /healthz` on a new connection: its status and how long it took.
    fn health(&self) -> (u16, Duration) {
        let start = Instant::now();
        let (status, _) = testkit::http_get(self.port, "/healthz").expect("healthz answers");
        (status, start.elapsed())
    }
}

/// Reads until the peer closes; how long that took (panics if it stays open past the read timeout).
fn closed_after(mut s: TcpStream) -> Duration {
    let start = Instant::now();
    let mut buf = [0u8; 4096];
    loop {
        match s.read(&mut buf) {
            Ok(0) => return start.elapsed(),
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => return start.elapsed(),
            Err(e) => panic!("the server kept the connection open for {:?}: {e}", start.elapsed()),
        }
    }
}

#[test]
fn idle_clients_past_the_cap_cannot_keep_health_or_a_stream_out() {
    let dir = tempfile::tempdir().expect("dir");
    let serve = Serve::start(dir.path(), 1024, &[]);
    let log = serve.log();
    assert!(log.contains("max_connections=512"), "half of 1024 descriptors: {log}");
    // A live stream first: busy for as long as it streams, so never the one closed to make room.
    let mut stream = serve.connect();
    write!(stream, "GET /api/v1/stream/fleet HTTP/1.1\r\nHost: localhost\r\n\r\n").expect("send");
    let mut stream = BufReader::new(stream);
    let heartbeat = |reader: &mut BufReader<TcpStream>| {
        let mut line = String::new();
        loop {
            line.clear();
            let n = reader.read_line(&mut line).expect("the stream is still open");
            assert!(n > 0, "the stream was closed");
            if line.starts_with("event: heartbeat") {
                return;
            }
        }
    };
    heartbeat(&mut stream);
    // The test itself needs more than 1024 descriptors.
    rlimit::increase_nofile_limit(4096).expect("raise the test's limit");
    let mut idle = Vec::new();
    for i in 0..1100 {
        let mut s = TcpStream::connect(("127.0.0.1", serve.port)).expect("connect");
        if i % 2 == 0 {
            // Half of them send half a request head and stop.
            let _ = s.write_all(b"GET /healthz HTTP/1.1\r\nHost: loc");
        }
        idle.push(s);
    }
    let tries: Vec<(u16, Duration)> = (0..5).map(|_| serve.health()).collect();
    let mut times: Vec<Duration> = tries.iter().map(|t| t.1).collect();
    times.sort();
    println!("/healthz with 1,100 idle connections open: {tries:?}");
    assert!(tries.iter().all(|t| t.0 == 200), "{tries:?}");
    assert!(times[2] < Duration::from_millis(100), "median {:?} of {tries:?}", times[2]);
    heartbeat(&mut stream);
    let (status, _) = testkit::http_get(serve.port, "/readyz").expect("readyz");
    assert_eq!(status, 200);
    let log = serve.log();
    assert!(!log.contains("Too many open files"), "{log}");
    drop(idle);
}

#[test]
fn a_slow_request_head_and_an_idle_keep_alive_are_closed_after_the_timeout() {
    let dir = tempfile::tempdir().expect("dir");
    let serve = Serve::start(dir.path(), 1024, &["--http-header-timeout-s", "1"]);
    let mut slow = serve.connect();
    slow.write_all(b"GET /healthz HTTP/1.1\r\nHost: loc").expect("half a head");
    let after = closed_after(slow);
    assert!(after >= Duration::from_millis(900), "closed before the timeout: {after:?}");
    // One whole request, then nothing: the connection is kept alive, then closed.
    let mut kept = serve.connect();
    kept.write_all(b"GET /healthz HTTP/1.1\r\nHost: localhost\r\n\r\n").expect("request");
    let mut head = [0u8; 12];
    kept.read_exact(&mut head).expect("an answer");
    assert_eq!(&head, b"HTTP/1.1 200", "{}", String::from_utf8_lossy(&head));
    let after = closed_after(kept);
    assert!(after >= Duration::from_millis(900), "closed before the timeout: {after:?}");
}

/// An operator token in `dir/tokens.jsonl`, where [`Serve`] reads them.
fn operator_token(dir: &Path) -> String {
    server::auth::Tokens::load(&dir.join("tokens.jsonl"))
        .and_then(|mut t| t.add("olivia", server::auth::Role::Operator))
        .expect("token")
}

/// One HTTP/1.1 exchange on a new connection from `from` (a loopback address of the test's
/// choosing): the status and the whole answer.
async fn exchange(port: u16, from: std::net::Ipv4Addr, request: &str) -> (u16, String) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let socket = tokio::net::TcpSocket::new_v4().expect("socket");
    socket.bind((from, 0).into()).expect("bind the source address");
    let answer = tokio::time::timeout(T, async {
        let mut s = socket.connect(([127, 0, 0, 1], port).into()).await.expect("connect");
        s.write_all(request.as_bytes()).await.expect("send");
        let mut text = String::new();
        s.read_to_string(&mut text).await.expect("read");
        text
    })
    .await
    .unwrap_or_else(|_| panic!("no answer within {T:?} to {request}"));
    let status = answer.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    (status, answer)
}

fn login(token: &str) -> String {
    let body = format!("token={token}");
    format!(
        "POST /login HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\
         Content-Type: application/x-www-form-urlencoded\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    )
}

#[tokio::test]
async fn other_addresses_cannot_flush_a_lock_and_the_right_token_signs_in_through_it() {
    let dir = tempfile::tempdir().expect("dir");
    let token = operator_token(dir.path());
    let serve = Serve::start(dir.path(), 1024, &[]);
    let locked = std::net::Ipv4Addr::new(127, 0, 0, 1);
    for _ in 0..server::http::throttle::FAILURES {
        assert_eq!(exchange(serve.port, locked, &login("fe_wrong")).await.0, 401);
    }
    assert_eq!(exchange(serve.port, locked, &login("fe_wrong")).await.0, 429, "locked");
    // 4,100 failures, each from another loopback address.
    for i in 0..4100u32 {
        let [_, _, b, c] = (0x0002_0000 + i).to_be_bytes();
        let from = std::net::Ipv4Addr::new(127, 1, b, c);
        let (status, answer) = exchange(serve.port, from, &login("fe_wrong")).await;
        assert_eq!(status, 401, "from {from}: {answer}");
    }
    let (status, answer) = exchange(serve.port, locked, &login("fe_wrong")).await;
    assert_eq!(status, 429, "the lock survived the flood: {answer}");
    assert!(answer.to_ascii_lowercase().contains("retry-after"), "{answer}");
    let (status, answer) = exchange(serve.port, locked, &login(&token)).await;
    assert_eq!(status, 303, "the right token signs in from a locked address: {answer}");
    assert!(answer.contains("fe_token="), "{answer}");
}

#[tokio::test]
async fn a_cookie_change_from_another_origin_is_refused() {
    let dir = tempfile::tempdir().expect("dir");
    let token = operator_token(dir.path());
    let serve = Serve::start(dir.path(), 1024, &[]);
    let me = std::net::Ipv4Addr::LOCALHOST;
    let host = format!("127.0.0.1:{}", serve.port);
    let put = |auth: String, origin: Option<String>| {
        let body = r#"{"settle_ms": 800}"#;
        let origin = origin.map(|o| format!("{o}\r\n")).unwrap_or_default();
        format!(
            "PUT /api/v1/fleet/config HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n{auth}\r\n{origin}\
             Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
            body.len()
        )
    };
    let cookie = format!("Cookie: fe_token={token}");
    // (how it is signed in, where it says it comes from, status)
    let table = [
        (cookie.clone(), Some("Origin: http://evil.example".to_owned()), 403),
        (cookie.clone(), Some("Origin: null".to_owned()), 403),
        (cookie.clone(), Some("Referer: http://evil.example/form".to_owned()), 403),
        (cookie.clone(), None, 403),
        (cookie.clone(), Some(format!("Origin: http://{host}")), 200),
        (cookie.clone(), Some(format!("Referer: http://{host}/robots/r1/config")), 200),
        (format!("Authorization: Bearer {token}"), None, 200),
    ];
    for (auth, origin, expected) in table {
        let (status, answer) = exchange(serve.port, me, &put(auth.clone(), origin.clone())).await;
        assert_eq!(status, expected, "{auth:.20} {origin:?}: {answer}");
        if expected == 403 {
            assert!(answer.contains("cross_origin"), "{answer}");
        }
    }
    // A sign-in posted from another site's page is refused too.
    let (status, answer) = exchange(
        serve.port,
        me,
        &login(&token).replace("Host: localhost", "Host: localhost\r\nOrigin: http://evil.example"),
    )
    .await;
    assert_eq!(status, 403, "{answer}");
}
