//! Failed sign-ins per client address: after [`FAILURES`] in [`WINDOW`] that address's wrong
//! tokens are answered 429 until the window passes, so a token cannot be guessed through the
//! login form at speed. A correct token always signs in, locked or not: behind a shared proxy one
//! person's typos must not lock everyone out.
//!
//! The table is bounded, and what a flood of other addresses evicts is never a lock: expired
//! entries go first, then the oldest address that is not locked. Once it holds nothing but locks,
//! addresses it cannot remember are treated as locked too (they can still sign in correctly).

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

/// Failures of one address: how many, since when.
#[derive(Debug, Clone, Copy)]
struct Failures {
    count: u32,
    since: Instant,
}

impl Failures {
    fn expired(&self, now: Instant) -> bool {
        now.duration_since(self.since) >= WINDOW
    }

    /// How long it stays locked, if it is.
    fn locked(&self, now: Instant) -> Option<Duration> {
        (self.count >= FAILURES && !self.expired(now)).then(|| WINDOW - now.duration_since(self.since))
    }
}

/// Failed sign-ins by client address (`None`: the address is unknown, counted together).
#[derive(Debug, Default)]
pub struct LoginThrottle {
    failures: Mutex<HashMap<Option<IpAddr>, Failures>>,
}

impl LoginThrottle {
    fn map(&self) -> std::sync::MutexGuard<'_, HashMap<Option<IpAddr>, Failures>> {
        self.failures.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// `Err(wait)` when a wrong token from `addr` must wait before it is tried again.
    pub fn check(&self, addr: Option<IpAddr>, now: Instant) -> Result<(), Duration> {
        let map = self.map();
        match map.get(&addr) {
            Some(f) => f.locked(now).map_or(Ok(()), Err),
            // Full of locks: an address it cannot count waits for the first lock to end.
            None if map.len() >= ADDRESSES => {
                let soonest = map.values().map(|f| f.locked(now)).try_fold(WINDOW, |w, l| l.map(|l| w.min(l)));
                soonest.map_or(Ok(()), Err)
            }
            None => Ok(()),
        }
    }

    /// Counts a failed attempt from `addr`.
    pub fn failed(&self, addr: Option<IpAddr>, now: Instant) {
        let mut map = self.map();
        if !map.contains_key(&addr) && map.len() >= ADDRESSES {
            map.retain(|_, f| !f.expired(now));
            if map.len() >= ADDRESSES {
                let oldest_unlocked =
                    map.iter().filter(|(_, f)| f.locked(now).is_none()).min_by_key(|(_, f)| f.since).map(|(a, _)| *a);
                match oldest_unlocked {
                    Some(a) => {
                        map.remove(&a);
                    }
                    None => return,
                }
            }
        }
        let f = map.entry(addr).or_insert(Failures { count: 0, since: now });
        if f.expired(now) {
            *f = Failures { count: 0, since: now };
        }
        f.count = f.count.saturating_add(1);
    }

    /// Forgets `addr`'s failures (it signed in), unless it is locked: a lock runs its window
    /// out, so one valid token does not reset the count for whoever else shares the address.
    pub fn succeeded(&self, addr: Option<IpAddr>, now: Instant) {
        let mut map = self.map();
        if map.get(&addr).is_some_and(|f| f.locked(now).is_none()) {
            map.remove(&addr);
        }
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
    fn a_flood_of_other_addresses_never_evicts_a_lock() {
        let t = LoginThrottle::default();
        let locked = Some("10.0.0.1".parse().expect("ip"));
        let t0 = Instant::now();
        for _ in 0..FAILURES {
            t.failed(locked, t0);
        }
        for i in 0..4100u32 {
            t.failed(Some(IpAddr::from((0x7f00_0000 + i).to_be_bytes())), t0 + Duration::from_millis(1));
        }
        assert!(t.check(locked, t0 + Duration::from_secs(1)).is_err(), "still locked");
        t.succeeded(locked, t0 + Duration::from_secs(1));
        assert!(t.check(locked, t0 + Duration::from_secs(2)).is_err(), "a sign-in does not lift a lock");
        assert!(t.map().len() <= ADDRESSES);
        // Only locks left: an address it cannot remember waits too.
        let t = LoginThrottle::default();
        for i in 0..ADDRESSES as u32 {
            for _ in 0..FAILURES {
                t.failed(Some(IpAddr::from(i.to_be_bytes())), t0);
            }
        }
        let stranger = Some("192.0.2.1".parse().expect("ip"));
        t.failed(stranger, t0);
        assert_eq!(t.check(stranger, t0 + Duration::from_secs(20)), Err(WINDOW - Duration::from_secs(20)));
        assert_eq!(t.check(stranger, t0 + WINDOW), Ok(()), "the locks end");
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
