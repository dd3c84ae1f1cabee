//! The HTTP listener against clients that only hold connections: a real `fleet-server serve`
//! under a 1024 open-file limit, real sockets. Idle and half-sent connections beyond the cap
//! close the oldest idle ones instead of exhausting descriptors, so `/healthz` still answers at
//! once and a live stream (busy, not idle) keeps streaming; a request head sent too slowly, and
//! a keep-alive left idle, are closed after the header-read timeout.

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
            .env("FLEET_TOKENS", dir.join("no-tokens.jsonl"))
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
