//! What a robot's liveliness makes the server do (ask its info, replay its caches) happens once
//! per [`PERIOD`] per robot at most: a robot that churns its tokens gets one more query at the end
//! of the period, with everything it asked for meanwhile coalesced into it, instead of a query
//! per token.

use std::collections::{HashMap, HashSet};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The shortest time between two queries the same key triggers.
pub const PERIOD: Duration = Duration::from_secs(5);
/// Keys remembered at most (the ones whose period has passed are forgotten first), and keys with
/// a query due at most (past it, what more keys ask is dropped and they are served when asked
/// again).
const MAX_KEYS: usize = 100_000;

/// When to do what a key asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// Now.
    Now,
    /// After this long, once (then call [`Pacer::done`]).
    Later(Duration),
    /// Nothing: one is already due (or too many are: see [`MAX_KEYS`]).
    Coalesced,
}

/// The last time each key was served, and the keys with one due.
#[derive(Debug, Default)]
pub struct Pacer {
    last: Mutex<HashMap<String, Instant>>,
    due: Mutex<HashSet<String>>,
}

impl Pacer {
    /// When to serve `key`, asked at `now`.
    pub fn ask(&self, key: &str, now: Instant) -> Pace {
        let mut due = self.due.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if due.contains(key) || due.len() >= MAX_KEYS {
            return Pace::Coalesced;
        }
        let mut last = self.last.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if last.len() >= MAX_KEYS && !last.contains_key(key) {
            last.retain(|_, at| now.saturating_duration_since(*at) < PERIOD);
            if last.len() >= MAX_KEYS {
                // Full of keys served within the period: this one waits its own period.
                due.insert(key.to_owned());
                return Pace::Later(PERIOD);
            }
        }
        match last.get(key) {
            Some(at) if now.saturating_duration_since(*at) < PERIOD => {
                let wait = PERIOD - now.saturating_duration_since(*at);
                last.insert(key.to_owned(), now + wait);
                due.insert(key.to_owned());
                Pace::Later(wait)
            }
            _ => {
                last.insert(key.to_owned(), now);
                Pace::Now
            }
        }
    }

    /// The due query of `key` is being served: what it asks for from now on is paced anew.
    pub fn done(&self, key: &str) {
        self.due.lock().unwrap_or_else(std::sync::PoisonError::into_inner).remove(key);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_key_is_served_once_a_period_and_what_it_asks_meanwhile_coalesces() {
        let p = Pacer::default();
        let t0 = Instant::now();
        let s = Duration::from_secs;
        // (key, seconds after t0, pace, done before asking)
        let table = [
            ("r1", 0, Pace::Now, false),
            ("r1", 1, Pace::Later(s(4)), false),
            ("r1", 2, Pace::Coalesced, false),
            ("r2", 2, Pace::Now, false),
            ("r1", 3, Pace::Coalesced, false),
            // The due query ran at 5 s: the next waits for 10 s.
            ("r1", 6, Pace::Later(s(4)), true),
            ("r1", 20, Pace::Coalesced, false),
            ("r1", 21, Pace::Now, true),
        ];
        for (key, at, pace, done) in table {
            if done {
                p.done(key);
            }
            assert_eq!(p.ask(key, t0 + s(at)), pace, "{key} at {at} s");
        }
    }
}
