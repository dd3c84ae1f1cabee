//! Failed sign-ins per client address: after [`FAILURES`] in [`WINDOW`] that address is answered
//! 429 until the window passes, so a token cannot be guessed through the login form at speed.
//! The table is bounded: a flood of addresses empties it rather than growing it.

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Failed attempts allowed per address and window.
pub const FAILURES: u32 = 5;
/// The window failures are counted over.
pub const WINDOW: Duration = Duration::from_secs(60);
/// Addresses remembered at most.
const ADDRESSES: usize = 4096;

/// Failed sign-ins by client address (`None`: the address is unknown, counted together).
#[derive(Debug, Default)]
pub struct LoginThrottle {
    failures: Mutex<HashMap<Option<IpAddr>, (u32, Instant)>>,
}

impl LoginThrottle {
    fn map(&self) -> std::sync::MutexGuard<'_, HashMap<Option<IpAddr>, (u32, Instant)>> {
        self.failures.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// `Err(wait)` when `addr` must wait before trying again.
    pub fn check(&self, addr: Option<IpAddr>, now: Instant) -> Result<(), Duration> {
        match self.map().get(&addr) {
            Some(&(n, since)) if n >= FAILURES && now.duration_since(since) < WINDOW => {
                Err(WINDOW - now.duration_since(since))
            }
            _ => Ok(()),
        }
    }

    /// Counts a failed attempt from `addr`.
    pub fn failed(&self, addr: Option<IpAddr>, now: Instant) {
        let mut map = self.map();
        if map.len() >= ADDRESSES {
            map.retain(|_, (_, since)| now.duration_since(*since) < WINDOW);
            if map.len() >= ADDRESSES {
                map.clear();
            }
        }
        let e = map.entry(addr).or_insert((0, now));
        if now.duration_since(e.1) >= WINDOW {
            *e = (0, now);
        }
        e.0 += 1;
    }

    /// Forgets `addr`'s failures (it signed in).
    pub fn succeeded(&self, addr: Option<IpAddr>) {
        self.map().remove(&addr);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn five_failures_lock_an_address_for_the_rest_of_the_window() {
        let t = LoginThrottle::default();
        let (a, b) = (Some("10.0.0.1".parse().expect("ip")), Some("10.0.0.2".parse().expect("ip")));
        let t0 = Instant::now();
        for _ in 0..FAILURES {
            assert_eq!(t.check(a, t0), Ok(()));
            t.failed(a, t0);
        }
        let wait = t.check(a, t0 + Duration::from_secs(10)).expect_err("locked");
        assert_eq!(wait, WINDOW - Duration::from_secs(10));
        assert_eq!(t.check(b, t0), Ok(()), "other addresses are not locked");
        assert_eq!(t.check(a, t0 + WINDOW), Ok(()), "the window passes");
        t.failed(a, t0 + WINDOW);
        assert_eq!(t.check(a, t0 + WINDOW), Ok(()), "a new window starts from one failure");
    }

    #[test]
    fn the_table_is_bounded() {
        let t = LoginThrottle::default();
        let now = Instant::now();
        for i in 0..(ADDRESSES as u32 * 3) {
            t.failed(Some(IpAddr::from(i.to_be_bytes())), now);
        }
        assert!(t.map().len() <= ADDRESSES);
    }
}
