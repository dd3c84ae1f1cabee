//! Ports for tests that no other test, process or connection can take.
//!
//! Binding port 0 and closing the socket again (the usual "free port") races: the kernel may hand
//! the same port to the next `bind(0)` or to an outgoing connection's source before the test
//! binds it, and a Zenoh endpoint has to be written into configuration files, handed to other
//! processes and bound again after a restart, so it cannot stay a held socket. A port here is
//! taken below the kernel's ephemeral range (`net.ipv4.ip_local_port_range`), where the kernel
//! never picks one by itself, and is held by an exclusive lock on a file named after it for the
//! rest of the test process (released by the kernel when the process ends, however it ends), so
//! two test processes never share one. It is also checked free for TCP and UDP (QUIC) when taken.

use std::fs::{File, OpenOptions, TryLockError};
use std::net::{TcpListener, UdpSocket};
use std::path::PathBuf;
use std::sync::Mutex;

/// Ports below the ephemeral range are taken from this many below its start.
const SPAN: u16 = 12_000;

/// The locks held by this process: a port stays reserved until the process exits.
static HELD: Mutex<Vec<(u16, File)>> = Mutex::new(Vec::new());

/// A port on 127.0.0.1, free for TCP and UDP, reserved for this process's life.
///
/// # Panics
///
/// When no port of the span is free (the message says where the locks are).
pub fn port() -> u16 {
    let low = ephemeral_low();
    let first = low.saturating_sub(SPAN).max(1024);
    let span = low - first;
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
    panic!("no free port in {first}..{low} (locks in {})", dir.display())
}

/// The first port of the kernel's ephemeral range (32768 when it cannot be read).
fn ephemeral_low() -> u16 {
    std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|l| l.parse().ok()))
        .filter(|l| *l > 1024 + 1000)
        .unwrap_or(32_768)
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
    fn ports_are_distinct_below_the_ephemeral_range_and_locked() {
        let ports: Vec<u16> = (0..20).map(|_| port()).collect();
        let mut unique = ports.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), ports.len(), "{ports:?}");
        assert!(ports.iter().all(|p| *p < ephemeral_low()), "{ports:?}");
        // Another holder (here a second open file description, as another process has) cannot
        // take a port this process holds.
        for p in &ports {
            assert!(try_lock(&lock_dir(), *p).is_none(), "port {p} could be locked twice");
        }
    }
}
