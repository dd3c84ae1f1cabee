//! Each robot's keys declared on the server's session, so that Zenoh routes the robot's samples
//! from a cached route. Zenoh keeps a sample's route only on a key declared in its routing
//! tables, and computes it otherwise by matching the key against every declaration it holds. A
//! robot connected to the server declares its publishers' keys itself; through a site router its
//! samples arrive under keys that nobody declared here, and at 2,000 robots through two routers
//! that matching took half the server's CPU and seconds of latency (BENCHMARKS.md). The server
//! declares the keys of the robots it already knows as it subscribes (those the database holds,
//! most recently seen first, and those a reopened session had declared), and the key of the first
//! sample it hears on any other, paced, for at most [`MAX_DECLARED_KEYS`] keys.

use crate::ingest::Kind;
use proto::wire;
use std::collections::HashSet;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, PoisonError, RwLock};
use std::time::Duration;
use zenoh::Session;

/// Keys declared at most: three (telemetry, probes, events) for each of 10,000 robots, the
/// largest fleet measured here. Beyond it a key is routed as before, by matching (only slower).
/// Bounded because each costs Zenoh's tables on every declaration after it and again when the
/// session closes (a reload: enrolling a robot is one), and without access control anyone can
/// make up robot ids; only keys of samples the ingest took are declared.
pub const MAX_DECLARED_KEYS: usize = 30_000;

/// Keys waiting for the declaring task; a key that finds it full is tried again with its next
/// sample.
const PENDING: usize = 1024;

/// The pause after each declaration. A declaration takes the session's lock that every sample's
/// delivery reads, scans the keys declared before it and matches the new key against every
/// declaration in Zenoh's tables; 10,000 made at once while samples flowed broke a 10,000-robot
/// run (transports closed, BENCHMARKS.md). Paced, a site of 10,000 new robots is declared within 20 s.
const DECLARE_EVERY: Duration = Duration::from_millis(2);

/// The keys declared (or on their way) on one session. Dropping every handle (the subscriptions'
/// callbacks hold them) ends the task that declares them, which undeclares them as it ends.
#[derive(Debug)]
pub struct DeclaredKeys {
    seen: RwLock<HashSet<String>>,
    pending: flume::Sender<String>,
    declared: Arc<AtomicUsize>,
    cap: usize,
}

impl DeclaredKeys {
    /// Starts declaring on `session`, on the current Tokio runtime, at most `cap` keys: first
    /// `known` (in order, the cap counting them), each paced as a sample's, and a key noted while
    /// they are declared goes before the rest of them, since its robot is publishing now.
    pub fn start(session: Session, cap: usize, known: Vec<String>) -> Arc<DeclaredKeys> {
        let (pending, keys) = flume::bounded::<String>(PENDING);
        let declared = Arc::new(AtomicUsize::new(0));
        let count = declared.clone();
        let mut seen = HashSet::new();
        let mut known: std::collections::VecDeque<String> =
            known.into_iter().filter(|k| seen.len() < cap && seen.insert(k.clone())).collect();
        tokio::spawn(async move {
            // Held for the session's life: dropping a declared key undeclares it.
            let mut held = Vec::new();
            loop {
                let key = match keys.try_recv() {
                    Ok(key) => key,
                    Err(flume::TryRecvError::Disconnected) => break,
                    Err(flume::TryRecvError::Empty) => match known.pop_front() {
                        Some(key) => key,
                        None => match keys.recv_async().await {
                            Ok(key) => key,
                            Err(_) => break,
                        },
                    },
                };
                match session.declare_keyexpr(key).await {
                    Ok(k) => {
                        held.push(k);
                        count.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) => {
                        tracing::debug!(error = %e, "cannot declare a robot's key; its samples are routed by matching")
                    }
                }
                tokio::time::sleep(DECLARE_EVERY).await;
            }
        });
        Arc::new(DeclaredKeys { seen: RwLock::new(seen), pending, declared, cap })
    }

    /// The keys of `robots` (valid ids only): every telemetry key first, then probes, then
    /// events, so that the keys that carry most samples are declared first.
    pub fn of_robots<'a>(robots: impl IntoIterator<Item = &'a str> + Clone) -> Vec<String> {
        Kind::STREAMS
            .into_iter()
            .flat_map(|kind| {
                let robots = robots.clone().into_iter().filter(|r| wire::valid_robot_id(r));
                robots.map(move |r| wire::key(r, kind.segment()))
            })
            .collect()
    }

    /// Every key taken to be declared, for a session that replaces this one: telemetry first, as
    /// [`DeclaredKeys::of_robots`] orders them.
    pub fn keys(&self) -> Vec<String> {
        let mut keys: Vec<String> = self.seen.read().unwrap_or_else(PoisonError::into_inner).iter().cloned().collect();
        let rank = |key: &str| Kind::STREAMS.iter().position(|k| key.ends_with(k.segment()));
        keys.sort_by(|a, b| (rank(a), a).cmp(&(rank(b), b)));
        keys
    }

    /// A sample arrived on `key` (of messages of `segment`): its key is declared unless it is,
    /// or is not a robot's key, or the cap is reached.
    pub fn note(&self, key: &str, segment: &str) {
        {
            let seen = self.seen.read().unwrap_or_else(PoisonError::into_inner);
            if seen.len() >= self.cap || seen.contains(key) {
                return;
            }
        }
        if !wire::robot_of_key(key, segment).is_some_and(wire::valid_robot_id) {
            return;
        }
        let mut seen = self.seen.write().unwrap_or_else(PoisonError::into_inner);
        if seen.len() < self.cap && !seen.contains(key) && self.pending.try_send(key.to_owned()).is_ok() {
            seen.insert(key.to_owned());
        }
    }

    /// Keys taken to be declared (declared, or waiting for the task).
    pub fn noted(&self) -> usize {
        self.seen.read().unwrap_or_else(PoisonError::into_inner).len()
    }

    /// Keys declared so far.
    pub fn declared(&self) -> usize {
        self.declared.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    async fn local_session() -> Session {
        let opened = tokio::time::timeout(Duration::from_secs(30), session::ZenohOptions::default().open()).await;
        opened.expect("opens in time").expect("session")
    }

    /// Waits (at most 30 s) until every noted key is declared.
    async fn declared(keys: &DeclaredKeys) -> usize {
        let deadline = Instant::now() + Duration::from_secs(30);
        while keys.declared() < keys.noted() {
            assert!(Instant::now() < deadline, "{} of {} keys declared in 30 s", keys.declared(), keys.noted());
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        keys.declared()
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn each_robot_key_is_declared_once_and_nothing_else_is() {
        let keys = DeclaredKeys::start(local_session().await, 100, Vec::new());
        for _ in 0..3 {
            keys.note("fleet/r1/telemetry", "telemetry");
            keys.note("fleet/r2/telemetry", "telemetry");
            keys.note("fleet/r1/probe", "probe");
        }
        // Not a robot's key for its kind, or not a robot id.
        keys.note("fleet/r1/telemetry", "probe");
        keys.note("fleet/a b/telemetry", "telemetry");
        keys.note("fleet/*/telemetry", "telemetry");
        keys.note("other/r1/telemetry", "telemetry");
        assert_eq!(keys.noted(), 3, "r1 and r2's telemetry and r1's probes, once each");
        assert_eq!(declared(&keys).await, 3);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn no_more_keys_are_declared_than_the_cap() {
        let keys = DeclaredKeys::start(local_session().await, 5, Vec::new());
        for r in 0..50 {
            keys.note(&format!("fleet/r{r}/telemetry"), "telemetry");
        }
        assert_eq!(keys.noted(), 5);
        assert_eq!(declared(&keys).await, 5);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn known_robots_are_declared_up_to_the_cap_telemetry_first() {
        let known = DeclaredKeys::of_robots(["r1", "r2", "a b", "r1"]);
        assert_eq!(
            &known[..4],
            ["fleet/r1/telemetry", "fleet/r2/telemetry", "fleet/r1/telemetry", "fleet/r1/probe"],
            "telemetry keys first, invalid ids left out"
        );
        let keys = DeclaredKeys::start(local_session().await, 4, known);
        // Known already: noting them again declares nothing more, and the cap counts them.
        keys.note("fleet/r2/telemetry", "telemetry");
        keys.note("fleet/r9/telemetry", "telemetry");
        assert_eq!(keys.noted(), 4, "r1, r2 telemetry, r1 and r2 probes; r9 is past the cap");
        assert_eq!(declared(&keys).await, 4);
        let mut declared_keys = keys.keys();
        declared_keys.sort();
        assert_eq!(declared_keys, ["fleet/r1/probe", "fleet/r1/telemetry", "fleet/r2/probe", "fleet/r2/telemetry"]);
    }
}
