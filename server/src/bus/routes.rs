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

/// Keys declared at most: three (telemetry, probes, events) for each of 10,000 robots the server
/// knows at start ([`KNOWN_SHARE`]) and as many again for robots new to it. Beyond it a key is
/// routed as before, by matching (only slower). Bounded because each costs Zenoh's tables on
/// every declaration after it and again when the session closes (a reload: enrolling a robot is
/// one), and without access control anyone can make up robot ids; only keys of robots that the
/// ingest stored a sample of are declared.
pub const MAX_DECLARED_KEYS: usize = 60_000;

/// The part of [`MAX_DECLARED_KEYS`] the robots known at start may take, so that robots new to
/// the server still have their keys declared.
pub const KNOWN_SHARE: usize = MAX_DECLARED_KEYS / 2;

/// Keys waiting for the declaring task; a key that finds it full is tried again with its next
/// sample.
const PENDING: usize = 1024;

/// The pause after each declaration. A declaration takes the session's lock that every sample's
/// delivery reads, scans the keys declared before it and matches the new key against every
/// declaration in Zenoh's tables; 10,000 made at once while samples flowed broke a 10,000-robot
/// run (transports closed, BENCHMARKS.md). Paced, with the declaration's own 1.6-3.9 ms (at
/// 2,000-10,000 robots), 10,000 keys take about a minute.
const DECLARE_EVERY: Duration = Duration::from_millis(2);

/// The keys taken to be declared, in the order they were taken.
#[derive(Debug, Default)]
struct Taken {
    set: HashSet<String>,
    order: Vec<String>,
}

impl Taken {
    fn take(&mut self, key: &str) -> bool {
        if self.set.contains(key) {
            return false;
        }
        self.set.insert(key.to_owned());
        self.order.push(key.to_owned());
        true
    }
}

/// The keys declared (or on their way) on one session. Dropping every handle (the subscriptions'
/// callbacks hold them) ends the task that declares them, which undeclares them as it ends.
#[derive(Debug)]
pub struct DeclaredKeys {
    taken: Arc<RwLock<Taken>>,
    /// The known keys (within the cap), and how many of them the task has not taken yet: the cap
    /// counts those.
    known: HashSet<String>,
    known_left: Arc<AtomicUsize>,
    pending: flume::Sender<String>,
    declared: Arc<AtomicUsize>,
    /// Declarations made or failed.
    tried: Arc<AtomicUsize>,
    cap: usize,
}

impl DeclaredKeys {
    /// Starts declaring on `session`, on the current Tokio runtime, at most `cap` keys: `known`
    /// (the first `cap` of them, in order) unless a sample notes one first, and each noted key
    /// before the known ones left, since its robot is publishing now. Each is paced.
    pub fn start(session: Session, cap: usize, known: Vec<String>) -> Arc<DeclaredKeys> {
        let (pending, keys) = flume::bounded::<String>(PENDING);
        let mut unique = HashSet::new();
        let mut known: std::collections::VecDeque<String> =
            known.into_iter().filter(|k| unique.len() < cap && unique.insert(k.clone())).collect();
        let this = DeclaredKeys {
            taken: Arc::default(),
            known: unique,
            known_left: Arc::new(AtomicUsize::new(known.len())),
            pending,
            declared: Arc::default(),
            tried: Arc::default(),
            cap,
        };
        let (taken, known_left, declared, tried) =
            (this.taken.clone(), this.known_left.clone(), this.declared.clone(), this.tried.clone());
        tokio::spawn(async move {
            // Held for the session's life: dropping a declared key undeclares it.
            let mut held = Vec::new();
            loop {
                let key = match keys.try_recv() {
                    Ok(key) => key,
                    Err(flume::TryRecvError::Disconnected) => break,
                    Err(flume::TryRecvError::Empty) => match known.pop_front() {
                        Some(key) => {
                            let fresh = taken.write().unwrap_or_else(PoisonError::into_inner).take(&key);
                            known_left.fetch_sub(1, Ordering::Relaxed);
                            if !fresh {
                                // A sample noted it first: declared already, or queued.
                                continue;
                            }
                            key
                        }
                        None => match keys.recv_async().await {
                            Ok(key) => key,
                            Err(_) => break,
                        },
                    },
                };
                match session.declare_keyexpr(key).await {
                    Ok(k) => {
                        held.push(k);
                        declared.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) => {
                        tracing::debug!(error = %e, "cannot declare a robot's key; its samples are routed by matching")
                    }
                }
                tried.fetch_add(1, Ordering::Relaxed);
                tokio::time::sleep(DECLARE_EVERY).await;
            }
        });
        Arc::new(this)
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

    /// Every key taken to be declared, in the order taken, for a session that replaces this one.
    pub fn keys(&self) -> Vec<String> {
        self.taken.read().unwrap_or_else(PoisonError::into_inner).order.clone()
    }

    /// A sample arrived on `key` (of messages of `segment`): its key is declared unless it is,
    /// or is not a robot's key, or the cap is reached (a known key has its place already).
    pub fn note(&self, key: &str, segment: &str) {
        let full = |taken: &Taken| {
            !self.known.contains(key) && taken.set.len() + self.known_left.load(Ordering::Relaxed) >= self.cap
        };
        {
            let taken = self.taken.read().unwrap_or_else(PoisonError::into_inner);
            if taken.set.contains(key) || full(&taken) {
                return;
            }
        }
        if !wire::robot_of_key(key, segment).is_some_and(wire::valid_robot_id) {
            return;
        }
        let mut taken = self.taken.write().unwrap_or_else(PoisonError::into_inner);
        if !taken.set.contains(key) && !full(&taken) && self.pending.try_send(key.to_owned()).is_ok() {
            taken.take(key);
        }
    }

    /// Keys taken to be declared (declared, or waiting for the task), known ones not yet taken
    /// left out.
    pub fn noted(&self) -> usize {
        self.taken.read().unwrap_or_else(PoisonError::into_inner).set.len()
    }

    /// Keys declared so far.
    pub fn declared(&self) -> usize {
        self.declared.load(Ordering::Relaxed)
    }

    /// Declarations made or failed so far, and known keys not yet taken: the task is idle once
    /// the first equals [`DeclaredKeys::noted`] and the second is 0.
    pub fn progress(&self) -> (usize, usize) {
        (self.tried.load(Ordering::Relaxed), self.known_left.load(Ordering::Relaxed))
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

    /// Waits (at most 30 s) until the task is idle: every key it took tried, no known key left.
    async fn declared(keys: &DeclaredKeys) -> usize {
        let deadline = Instant::now() + Duration::from_secs(30);
        while keys.progress() != (keys.noted(), 0) {
            let (tried, left) = keys.progress();
            assert!(Instant::now() < deadline, "{tried} of {} keys tried, {left} known left, in 30 s", keys.noted());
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
    async fn known_robots_are_declared_in_order_within_the_cap() {
        let known = DeclaredKeys::of_robots(["r1", "r2", "a b", "r1", "r3"]);
        assert_eq!(
            &known[..5],
            ["fleet/r1/telemetry", "fleet/r2/telemetry", "fleet/r1/telemetry", "fleet/r3/telemetry", "fleet/r1/probe"],
            "telemetry keys first, invalid ids left out"
        );
        let keys = DeclaredKeys::start(local_session().await, 5, known);
        // The cap counts the known keys: a new robot finds no place; a known one is not taken twice.
        keys.note("fleet/r9/telemetry", "telemetry");
        keys.note("fleet/r3/telemetry", "telemetry");
        assert_eq!(declared(&keys).await, 5);
        let order = keys.keys();
        assert_eq!(order.len(), 5, "{order:?}");
        let mut sorted = order.clone();
        sorted.sort();
        let expected =
            ["fleet/r1/probe", "fleet/r1/telemetry", "fleet/r2/probe", "fleet/r2/telemetry", "fleet/r3/telemetry"];
        assert_eq!(sorted, expected, "the first five distinct known keys, r9 left out");
        // Unnoted known keys keep their order: r1's and r2's telemetry before their probes.
        let at = |k: &str| order.iter().position(|o| o == k).expect("taken");
        assert!(
            at("fleet/r1/telemetry") < at("fleet/r1/probe") && at("fleet/r2/telemetry") < at("fleet/r2/probe"),
            "{order:?}"
        );
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_robot_publishing_now_goes_before_the_known_ones_left() {
        let robots: Vec<String> = (0..100).map(|r| format!("k{r}")).collect();
        let keys = DeclaredKeys::start(
            local_session().await,
            1000,
            DeclaredKeys::of_robots(robots.iter().map(String::as_str)),
        );
        // Known keys take 2 ms each at least: 300 of them outlast the notes by far.
        keys.note("fleet/k99/event", "event");
        keys.note("fleet/new/telemetry", "telemetry");
        assert_eq!(declared(&keys).await, 301, "the 300 known keys and the new one, each once");
        let order = keys.keys();
        let at = |k: &str| order.iter().position(|o| o == k).expect("taken");
        assert!(at("fleet/k99/event") < 100 && at("fleet/new/telemetry") < 100, "noted keys went first: {order:?}");
    }
}
