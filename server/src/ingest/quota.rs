//! What one robot identity may make the ingest take: messages and bytes per second, each a token
//! bucket that holds a few seconds' worth (a robot that was briefly slow catches up). A message
//! over either is refused before it is parsed and counted against that robot, so a flood costs
//! the server one map lookup per message and cannot crowd out the other robots.
//!
//! The robot is the one its key names: with the fleet's access control, the one its certificate
//! names. Answers to the server's own queries (cache replays, info) are not counted here: the
//! server decides when to ask (see `bus`).

use std::collections::HashMap;
use std::sync::Mutex;

/// The rates one robot identity is held to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quota {
    /// Messages per second, sustained.
    pub messages_per_s: f64,
    /// Payload bytes per second, sustained.
    pub bytes_per_s: f64,
    /// Seconds of either rate a robot may send at once after being quiet.
    pub burst_s: f64,
}

impl Default for Quota {
    /// Ten times what a busy agent sends: 10 Hz telemetry with a survey's probes and events is
    /// about 20 messages and 20 kB a second.
    fn default() -> Self {
        Quota { messages_per_s: 200.0, bytes_per_s: 200_000.0, burst_s: 10.0 }
    }
}

/// A message over a robot's quota.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("over the robot's quota of {limit} (refused until it sends slower)")]
pub struct OverQuota {
    limit: String,
}

/// Robot identities remembered at most; past it, the ones whose buckets are full are forgotten
/// (they are as they would be anew), then the rest share one bucket.
const MAX_ROBOTS: usize = 100_000;
/// The bucket robots share when the table is full of busy ones.
const SHARED: &str = "";

#[derive(Debug, Clone, Copy)]
struct Bucket {
    messages: f64,
    bytes: f64,
    at_ms: i64,
}

/// Every robot's buckets.
#[derive(Debug)]
pub struct Quotas {
    quota: Quota,
    buckets: Mutex<HashMap<String, Bucket>>,
}

impl Quotas {
    pub fn new(quota: Quota) -> Self {
        Quotas { quota, buckets: Mutex::new(HashMap::new()) }
    }

    fn full(&self, at_ms: i64) -> Bucket {
        let q = &self.quota;
        Bucket { messages: q.messages_per_s * q.burst_s, bytes: q.bytes_per_s * q.burst_s, at_ms }
    }

    /// Takes one message of `bytes` from `robot`'s buckets at `now_ms`, or refuses it.
    pub fn admit(&self, robot: &str, bytes: usize, now_ms: i64) -> Result<(), OverQuota> {
        let q = self.quota;
        let mut buckets = self.buckets.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if !buckets.contains_key(robot) && buckets.len() >= MAX_ROBOTS {
            let refilled = |b: &Bucket| {
                let s = (now_ms - b.at_ms).max(0) as f64 / 1000.0;
                s >= q.burst_s
            };
            buckets.retain(|_, b| !refilled(b));
        }
        let key = if buckets.contains_key(robot) || buckets.len() < MAX_ROBOTS { robot } else { SHARED };
        let full = self.full(now_ms);
        let b = buckets.entry(key.to_owned()).or_insert(full);
        // Refill for the time since the last message (a clock that went back refills nothing).
        let elapsed_s = (now_ms - b.at_ms).max(0) as f64 / 1000.0;
        b.messages = (b.messages + elapsed_s * q.messages_per_s).min(full.messages);
        b.bytes = (b.bytes + elapsed_s * q.bytes_per_s).min(full.bytes);
        b.at_ms = b.at_ms.max(now_ms);
        let size = bytes as f64;
        if b.messages < 1.0 {
            return Err(OverQuota { limit: format!("{} messages/s", q.messages_per_s) });
        }
        if b.bytes < size {
            return Err(OverQuota { limit: format!("{} bytes/s", q.bytes_per_s) });
        }
        b.messages -= 1.0;
        b.bytes -= size;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_robot_is_held_to_its_rate_after_its_burst_and_others_are_not() {
        let q = Quota { messages_per_s: 10.0, bytes_per_s: 1_000.0, burst_s: 2.0 };
        let quotas = Quotas::new(q);
        // (robot, bytes, at ms, admitted)
        let table = [
            ("r1", 10, 0, 20usize), // the burst: 2 s of 10/s
            ("r1", 10, 0, 0),       // nothing left at the same instant
            ("r2", 10, 0, 20),      // another robot has its own
            ("r1", 10, 1_000, 10),  // a second later: one second's worth
            ("r1", 600, 10_000, 3), // bytes: 2,000 a burst, 600 each
        ];
        for (robot, bytes, at, admitted) in table {
            let n = (0..100).filter(|_| quotas.admit(robot, bytes, at).is_ok()).count();
            assert_eq!(n, admitted, "{robot} at {at} ms, {bytes} bytes each");
        }
        let refused = quotas.admit("r1", 600, 10_000).expect_err("over");
        assert!(refused.to_string().contains("1000 bytes/s"), "{refused}");
        // A clock that goes back refills nothing.
        assert!(quotas.admit("r2", 10, -5_000).is_err());
    }

    #[test]
    fn the_table_is_bounded() {
        let quotas = Quotas::new(Quota::default());
        for i in 0..(MAX_ROBOTS + 10) {
            let _ = quotas.admit(&format!("r{i}"), 1, 0);
        }
        assert!(quotas.buckets.lock().expect("lock").len() <= MAX_ROBOTS + 1);
    }
}
