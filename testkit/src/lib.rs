//! Test helpers every crate's tests share, so that each exists once: a port no one else gets
//! ([`port`]), a child process that cannot outlive its test ([`Killed`]), and a plain HTTP GET
//! ([`http_get`]) with its poll ([`http_until`]).

mod ports;

pub use ports::port;

use std::io::{Read, Write};
use std::process::Child;
use std::time::{Duration, Instant};

/// A child process killed (and reaped) when the test ends, however it ends.
#[derive(Debug)]
pub struct Killed(pub Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A plain HTTP/1.0 GET of `path` on `127.0.0.1:port`, read to the end (5 s at most per read):
/// (status, body).
pub fn http_get(port: u16, path: &str) -> std::io::Result<(u16, String)> {
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port))?;
    s.set_read_timeout(Some(Duration::from_secs(5)))?;
    write!(s, "GET {path} HTTP/1.0\r\nHost: localhost\r\n\r\n")?;
    let mut text = String::new();
    s.read_to_string(&mut text)?;
    let status = text.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    let body = text.split_once("\r\n\r\n").map(|(_, b)| b.to_owned()).unwrap_or_default();
    Ok((status, body))
}

/// Polls `GET path` on `127.0.0.1:port` every 100 ms until `done(status, body)`, for `timeout`
/// at most; returns the body, or fails naming `what` with the last answer.
pub fn http_until(port: u16, timeout: Duration, path: &str, what: &str, done: impl Fn(u16, &str) -> bool) -> String {
    let start = Instant::now();
    loop {
        let last = http_get(port, path);
        if let Ok((status, body)) = &last
            && done(*status, body)
        {
            return body.clone();
        }
        assert!(start.elapsed() < timeout, "timed out after {timeout:?} waiting for {what}; last answer: {last:?}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The words of a command line as a POSIX shell splits them, for the quoting a program prints
/// (plain words, and single quotes with `'\''` inside).
pub fn shell_words(line: &str) -> Vec<String> {
    let (mut words, mut word, mut quoted, mut any) = (Vec::new(), String::new(), false, false);
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\'' => (quoted, any) = (!quoted, true),
            '\\' if !quoted => word.extend(chars.next()),
            c if c.is_whitespace() && !quoted => {
                if any || !word.is_empty() {
                    words.push(std::mem::take(&mut word));
                }
                any = false;
            }
            c => word.push(c),
        }
    }
    if any || !word.is_empty() {
        words.push(word);
    }
    words
}

/// Fails unless `example` (a packaged configuration file) is what `bin` writes today: its first
/// line names the command that wrote it (`--print-config=example ...`), which is run again.
pub fn assert_example_current(bin: &str, example: &std::path::Path) {
    let text = std::fs::read_to_string(example).unwrap_or_else(|e| panic!("reading {}: {e}", example.display()));
    let command = text
        .lines()
        .next()
        .and_then(|l| l.strip_prefix("# Written by `"))
        .and_then(|l| l.strip_suffix("`."))
        .unwrap_or_else(|| panic!("{} does not open with the command that wrote it", example.display()));
    let words = shell_words(command);
    let out = std::process::Command::new(bin).args(&words[1..]).output().expect("the binary runs");
    assert!(out.status.success(), "{command}: {}", String::from_utf8_lossy(&out.stderr));
    let now = String::from_utf8_lossy(&out.stdout);
    assert!(
        now == text,
        "{} is not what `{command}` writes now (a flag or its help changed): write it again with\n  \
         cargo run -p {} -- {} > {}",
        example.display(),
        if words[0] == "fleet-agent" { "agent" } else { "server" },
        words[1..]
            .iter()
            .map(|w| if w.contains(['?', ' ', '\'']) { format!("'{w}'") } else { w.clone() })
            .collect::<Vec<_>>()
            .join(" "),
        example.display()
    );
}
