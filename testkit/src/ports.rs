//! Ports for tests that no other test, process or connection can take.
//!
//! Binding port 0 and closing the socket again (the usual "free port") races: the kernel may hand
//! the same port to the next `bind(0)` or to an outgoing connection's source before the test
//! binds it, and a Zenoh endpoint has to be written into configuration files, handed to other
//! processes and bound again after a restart, so it cannot stay a held socket. A port here is
//! taken outside the kernel's ephemeral range (`net.ipv4.ip_local_port_range`; below it, or above
//! it when it starts too low), where the kernel never picks one by itself, and is held by an exclusive lock on a file named after it for the
//! rest of the test process (released by the kernel when the process ends, however it ends), so
//! two test processes never share one. It is also checked free for TCP and UDP (QUIC) when taken.

use std::fs::{File, OpenOptions, TryLockError};
use std::net::{TcpListener, UdpSocket};
use std::path::PathBuf;
use std::sync::Mutex;

/// How many ports the test ports are taken from.
const SPAN: u16 = 12_000;

/// The locks held by this process: a port stays reserved until the process exits.
static HELD: Mutex<Vec<(u16, File)>> = Mutex::new(Vec::new());

/// A port on 127.0.0.1, free for TCP and UDP, reserved for this process's life.
///
/// # Panics
///
/// When no port outside the ephemeral range is free (the message says where the locks are).
pub fn port() -> u16 {
    let (first, end) = span();
    let span = end - first;
    let dir = lock_dir();
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("creating {}: {e}", dir.display()));
    // Each process starts at its own place in the span, so processes rarely contend.
    let start = (std::process::id() as u64).wrapping_mul(2_654_435_761) % u64::from(span);
    let mut held = HELD.lock().unwrap_or_else(|p| p.into_inner());
    for i in 0..u64::from(span) {
        let candidate = first + ((start + i) % u64::from(span)) as u16;
        if held.iter().any(|(p, _)| *p == candidate) {
            continue;
        }
        let Some(lock) = try_lock(&dir, candidate) else { continue };
        if TcpListener::bind(("127.0.0.1", candidate)).is_ok() && UdpSocket::bind(("127.0.0.1", candidate)).is_ok() {
            held.push((candidate, lock));
            return candidate;
        }
    }
    panic!("no free port in {first}..{end} (locks in {})", dir.display())
}

/// The ports taken from, `first..end`: below the kernel's ephemeral range where there is room,
/// else above it; never inside it.
fn span() -> (u16, u16) {
    let (low, high) = ephemeral_range();
    span_for(low, high)
}

fn span_for(low: u16, high: u16) -> (u16, u16) {
    const ROOM: u32 = 2_000;
    if u32::from(low) >= 1024 + ROOM {
        (low.saturating_sub(SPAN).max(1024), low)
    } else if 65_535 - u32::from(high) >= ROOM {
        (high + 1, high.saturating_add(SPAN))
    } else {
        panic!("the ephemeral range {low}-{high} leaves no room for test ports: narrow net.ipv4.ip_local_port_range")
    }
}

/// The kernel's ephemeral range (Linux's default 32768-60999 when it cannot be read).
fn ephemeral_range() -> (u16, u16) {
    std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range")
        .ok()
        .and_then(|s| {
            let mut it = s.split_whitespace().map(|v| v.parse::<u16>().ok());
            Some((it.next()??, it.next()??))
        })
        .unwrap_or((32_768, 60_999))
}

fn lock_dir() -> PathBuf {
    std::env::temp_dir().join("fleet-energy-test-ports")
}

/// The port's lock file, locked exclusively by this process; `None` when another holds it.
fn try_lock(dir: &std::path::Path, port: u16) -> Option<File> {
    let path = dir.join(format!("{port}.lock"));
    let file = OpenOptions::new().create(true).truncate(false).write(true).open(&path).ok()?;
    match file.try_lock() {
        Ok(()) => Some(file),
        Err(TryLockError::WouldBlock) => None,
        Err(TryLockError::Error(e)) => panic!("locking {}: {e}", path.display()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ports_are_distinct_outside_the_ephemeral_range_and_locked() {
        let ports: Vec<u16> = (0..20).map(|_| port()).collect();
        let mut unique = ports.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), ports.len(), "{ports:?}");
        let (low, high) = ephemeral_range();
        assert!(ports.iter().all(|p| *p < low || *p > high), "inside the ephemeral range: {ports:?}");
        // Another holder (here a second open file description, as another process has) cannot
        // take a port this process holds.
        for p in &ports {
            assert!(try_lock(&lock_dir(), *p).is_none(), "port {p} could be locked twice");
        }
    }

    #[test]
    fn the_span_is_below_the_ephemeral_range_or_above_it_never_inside() {
        // (ephemeral low, high, span)
        let table = [
            (32_768, 60_999, (20_768, 32_768)),
            (10_000, 60_999, (1_024, 10_000)),
            (1_024, 50_000, (50_001, 62_000)),
            (2_000, 60_000, (60_001, 65_535)),
        ];
        for (low, high, want) in table {
            assert_eq!(span_for(low, high), want, "{low}-{high}");
        }
        assert!(std::panic::catch_unwind(|| span_for(1_024, 65_000)).is_err(), "no room anywhere");
    }
}
