//! What the ingest has done, for `/api/v1/ingest`, `/metrics` and the benchmarks: counters,
//! per-robot counters, latency histograms and each robot's newest sample.

use super::Item;
use crate::clock::Clock;
use proto::wire::Telemetry;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Counters of one robot.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct RobotCounters {
    pub stored: u64,
    pub rejected: u64,
    /// Sequence numbers skipped and not (yet) recovered.
    pub gaps_open: u64,
    /// Sequence numbers found missing since the server started.
    pub gaps_detected: u64,
    /// Last committed telemetry: boot and sequence number.
    pub last_boot: Option<String>,
    pub last_seq: Option<u64>,
    /// Last refusal, for the operator.
    pub last_error: Option<String>,
    /// Messages refused over the robot's quota (counted in `rejected` too).
    pub over_quota: u64,
    /// Energy and distance stored since the server started (for `_total` counters).
    pub energy_j: f64,
    pub distance_m: f64,
}

/// Latency histogram, publish to commit, 1 ms buckets up to 60 s.
#[derive(Debug)]
pub(super) struct Latency {
    buckets: Vec<AtomicU64>,
}

impl Latency {
    const MAX_MS: usize = 60_000;

    fn new() -> Self {
        Self { buckets: (0..=Self::MAX_MS).map(|_| AtomicU64::new(0)).collect() }
    }

    pub(super) fn record(&self, ms: i64) {
        let i = (ms.max(0) as usize).min(Self::MAX_MS);
        self.buckets[i].fetch_add(1, Ordering::Relaxed);
    }

    fn quantile(&self, q: f64) -> Option<f64> {
        let counts: Vec<u64> = self.buckets.iter().map(|b| b.load(Ordering::Relaxed)).collect();
        let total: u64 = counts.iter().sum();
        if total == 0 {
            return None;
        }
        let rank = (q * total as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (ms, c) in counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Some(ms as f64);
            }
        }
        None
    }

    fn reset(&self) {
        for b in &self.buckets {
            b.store(0, Ordering::Relaxed);
        }
    }
}

/// What the ingest has done, shared with the API.
#[derive(Debug)]
pub struct Stats {
    clock: Arc<dyn Clock>,
    pub received: AtomicU64,
    pub stored: AtomicU64,
    pub duplicates: AtomicU64,
    pub rejected: AtomicU64,
    /// Messages refused over their robot's quota (counted in `rejected` too).
    pub over_quota: AtomicU64,
    /// Times the queue was full and a Zenoh thread had to wait.
    pub backpressure: AtomicU64,
    pub batches: AtomicU64,
    pub write_errors: AtomicU64,
    robots: Mutex<HashMap<String, RobotCounters>>,
    pub(super) latency: Latency,
    pub(super) arrival: Latency,
    /// The newest telemetry of each robot (power gauges, current state).
    pub latest: Mutex<HashMap<String, Telemetry>>,
    /// Refusals not attributed to a robot: the key held no valid robot id, or one that has stored
    /// nothing (counting those per id would let any peer mint series).
    pub unattributed_rejected: AtomicU64,
    /// Messages the writer could not store because of what they hold, kept in `ingest_set_aside`.
    pub set_aside: AtomicU64,
    writer_failure: Mutex<Option<WriterFailure>>,
    bus: Mutex<BusStatus>,
    recent_refusals: Mutex<std::collections::VecDeque<Refusal>>,
    last_log: Mutex<HashMap<String, Instant>>,
}

/// The Zenoh session that feeds the ingest: its configuration reloads and what it exposes.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct BusStatus {
    /// Times the session was reopened with a changed configuration (robots enrolled or revoked).
    pub reloads: u64,
    /// When the configuration in force was loaded (ms since the epoch).
    pub loaded_ms: Option<i64>,
    /// Why the newest configuration file was not taken (the previous one stays in force).
    pub reload_error: Option<String>,
    /// Listeners without mutual TLS off loopback, allowed by `--insecure`: anyone who reaches them is
    /// trusted as any robot.
    pub insecure_listeners: Vec<String>,
}

/// Why the writer cannot commit, while it cannot.
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct WriterFailure {
    pub error: String,
    pub since_ms: i64,
    pub attempts: u64,
}

/// The most recent refusals kept for the operator.
pub const RECENT_REFUSALS: usize = 32;

/// One refused message, as the operator sees it (key and reason cut to a sane length).
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct Refusal {
    pub key: String,
    pub error: String,
    pub t_ms: i64,
}

/// The label refusals are counted under when they name no robot that stored anything (not a valid
/// robot id, so it cannot collide with one).
pub const UNATTRIBUTED: &str = "(unattributed)";

fn cut(s: &str, max: usize) -> String {
    s.chars().take(max).collect()
}

/// A snapshot of [`Stats`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct StatsSnapshot {
    pub received: u64,
    pub stored: u64,
    pub duplicates: u64,
    pub rejected: u64,
    pub over_quota: u64,
    pub backpressure: u64,
    pub batches: u64,
    pub write_errors: u64,
    pub latency_ms_p50: Option<f64>,
    pub latency_ms_p99: Option<f64>,
    /// Publish to arrival at the server (before queueing and writing).
    pub arrival_ms_p50: Option<f64>,
    pub arrival_ms_p99: Option<f64>,
    pub robots: HashMap<String, RobotCounters>,
    pub unattributed_rejected: u64,
    pub set_aside: u64,
    /// Set while the writer's commits fail (it retries; nothing is dropped).
    pub writer_failure: Option<WriterFailure>,
    /// The newest refusals, newest last.
    pub recent_refusals: Vec<Refusal>,
    pub bus: BusStatus,
}

impl Stats {
    /// Counters at zero, timed by `clock`.
    pub fn new(clock: Arc<dyn Clock>) -> Self {
        Self {
            clock,
            received: AtomicU64::new(0),
            stored: AtomicU64::new(0),
            duplicates: AtomicU64::new(0),
            rejected: AtomicU64::new(0),
            over_quota: AtomicU64::new(0),
            backpressure: AtomicU64::new(0),
            batches: AtomicU64::new(0),
            write_errors: AtomicU64::new(0),
            robots: Mutex::new(HashMap::new()),
            latency: Latency::new(),
            arrival: Latency::new(),
            latest: Mutex::new(HashMap::new()),
            unattributed_rejected: AtomicU64::new(0),
            set_aside: AtomicU64::new(0),
            writer_failure: Mutex::new(None),
            bus: Mutex::new(BusStatus::default()),
            recent_refusals: Mutex::new(std::collections::VecDeque::with_capacity(RECENT_REFUSALS)),
            last_log: Mutex::new(HashMap::new()),
        }
    }

    /// Now, by the server's clock.
    pub fn now_ms(&self) -> i64 {
        self.clock.now_ms()
    }

    /// A copy for reporting. Counters are read one after the other while the ingest runs, so two of
    /// them may differ by what arrived in between; the latency quantiles are computed last.
    pub fn snapshot(&self) -> StatsSnapshot {
        let robots = lock(&self.robots).clone();
        StatsSnapshot {
            received: self.received.load(Ordering::Relaxed),
            stored: self.stored.load(Ordering::Relaxed),
            duplicates: self.duplicates.load(Ordering::Relaxed),
            rejected: self.rejected.load(Ordering::Relaxed),
            over_quota: self.over_quota.load(Ordering::Relaxed),
            backpressure: self.backpressure.load(Ordering::Relaxed),
            batches: self.batches.load(Ordering::Relaxed),
            write_errors: self.write_errors.load(Ordering::Relaxed),
            latency_ms_p50: self.latency.quantile(0.50),
            latency_ms_p99: self.latency.quantile(0.99),
            arrival_ms_p50: self.arrival.quantile(0.50),
            arrival_ms_p99: self.arrival.quantile(0.99),
            robots,
            unattributed_rejected: self.unattributed_rejected.load(Ordering::Relaxed),
            set_aside: self.set_aside.load(Ordering::Relaxed),
            writer_failure: self.writer_failure(),
            recent_refusals: lock(&self.recent_refusals).iter().cloned().collect(),
            bus: self.bus(),
        }
    }

    /// The Zenoh session's state.
    pub fn bus(&self) -> BusStatus {
        lock(&self.bus).clone()
    }

    /// Records a configuration taken (at start: `reloaded` false) with the listeners it leaves open.
    pub fn bus_loaded(&self, t_ms: i64, reloaded: bool, insecure_listeners: Vec<String>) {
        let mut b = lock(&self.bus);
        b.reloads += u64::from(reloaded);
        b.loaded_ms = Some(t_ms);
        b.reload_error = None;
        b.insecure_listeners = insecure_listeners;
    }

    /// Records a configuration file that was refused.
    pub fn bus_reload_failed(&self, error: String) {
        lock(&self.bus).reload_error = Some(error);
    }

    /// Why the writer cannot commit, if it cannot.
    pub fn writer_failure(&self) -> Option<WriterFailure> {
        lock(&self.writer_failure).clone()
    }

    pub(super) fn writer_failing(&self, error: &str) {
        let mut f = lock(&self.writer_failure);
        match f.as_mut() {
            Some(f) => {
                f.attempts += 1;
                f.error = cut(error, 256);
            }
            None => *f = Some(WriterFailure { error: cut(error, 256), since_ms: self.clock.now_ms(), attempts: 1 }),
        }
    }

    pub(super) fn writer_recovered(&self) {
        let mut f = lock(&self.writer_failure);
        if f.take().is_some() {
            tracing::info!("the writer commits again");
        }
    }

    /// Forgets the latency histogram (benchmarks measure a steady window).
    pub fn reset_latency(&self) {
        self.latency.reset();
        self.arrival.reset();
    }

    fn robot<R>(&self, robot: &str, f: impl FnOnce(&mut RobotCounters) -> R) -> R {
        f(lock(&self.robots).entry(robot.to_owned()).or_default())
    }

    /// Refuses a message over `robot`'s quota: counted as a refusal and apart.
    pub(super) fn refuse_over_quota(&self, key: &str, robot: &str, e: &super::quota::OverQuota) {
        self.over_quota.fetch_add(1, Ordering::Relaxed);
        self.refusal(key, Some(robot), e, true);
    }

    pub(super) fn refuse(&self, key: &str, robot: Option<&str>, e: &dyn std::fmt::Display) {
        self.refusal(key, robot, e, false);
    }

    fn refusal(&self, key: &str, robot: Option<&str>, e: &dyn std::fmt::Display, over_quota: bool) {
        self.rejected.fetch_add(1, Ordering::Relaxed);
        let reason = cut(&e.to_string(), 256);
        // Counted per robot only for robots that stored something; any other id, valid or not,
        // goes under one label, so no peer can grow the counters or the metrics' series.
        let attributed = robot.is_some_and(|r| {
            lock(&self.robots)
                .get_mut(r)
                .map(|c| {
                    // Under one lock: a snapshot's `over_quota` never exceeds its `rejected`.
                    c.rejected += 1;
                    c.over_quota += u64::from(over_quota);
                    c.last_error = Some(reason.clone());
                })
                .is_some()
        });
        if !attributed {
            self.unattributed_rejected.fetch_add(1, Ordering::Relaxed);
        }
        let who = robot.filter(|_| attributed).unwrap_or(UNATTRIBUTED);
        let now = Instant::now();
        let logged = {
            let mut last = lock(&self.last_log);
            let due = last.get(who).is_none_or(|t| now.duration_since(*t) >= Duration::from_secs(10));
            if due {
                last.insert(who.to_owned(), now);
            }
            due
        };
        // A flood over quota is one refusal in the newest ones per log period, so it cannot push
        // every other robot's refusals out of them.
        if !over_quota || logged {
            let mut recent = lock(&self.recent_refusals);
            if recent.len() == RECENT_REFUSALS {
                recent.pop_front();
            }
            recent.push_back(Refusal { key: cut(key, 128), error: reason.clone(), t_ms: self.clock.now_ms() });
        }
        if logged {
            tracing::warn!(key = %cut(key, 128), robot = %who, error = %reason, "refused a message (logged at most every 10 s per robot)");
        }
    }
}

/// What one batch changed for one robot.
#[derive(Debug, Default)]
pub(super) struct Delta {
    pub stored: u64,
    pub energy_j: f64,
    pub distance_m: f64,
    pub gaps_opened: u64,
    /// Gaps open in the robot's newest boot after the batch, when it is tracked.
    pub gaps_open: Option<u64>,
    /// Newest (boot id, seq, boot) stored.
    pub last: Option<(i64, u64, String)>,
}

impl Stats {
    pub(super) fn apply(&self, robot: &str, d: Delta) {
        self.robot(robot, |c| {
            c.stored += d.stored;
            c.energy_j += d.energy_j;
            c.distance_m += d.distance_m;
            c.gaps_detected = c.gaps_detected.saturating_add(d.gaps_opened);
            if let Some(open) = d.gaps_open {
                c.gaps_open = open;
            }
            if let Some((_, seq, boot)) = d.last {
                c.last_boot = Some(boot);
                c.last_seq = Some(seq);
            }
        });
    }

    /// Keeps each robot's newest telemetry (by its time) for the gauges.
    pub(super) fn note_latest(&self, batch: &[Item]) {
        let mut latest = lock(&self.latest);
        for item in batch {
            if let Item::Telemetry(t) = item {
                match latest.get(&t.robot) {
                    Some(old) if old.t_ms > t.t_ms => {}
                    _ => {
                        latest.insert(t.robot.clone(), t.clone());
                    }
                }
            }
        }
    }
}

pub(super) fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}
