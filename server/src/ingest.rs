//! Zenoh ingest into SQLite: subscribe to the fleet, refuse what is malformed, queue the rest
//! (bounded, with counted back-pressure), write it in batched transactions, track sequence gaps.
//!
//! Zenoh callbacks decode and validate on Zenoh's threads; one writer task owns the database
//! writes, so robot and boot ids are assigned without races and batches stay large under load.

use crate::db::{Db, DbError, Writer};
use agent::wire::{self, EventMsg, Info, ProbeMsg, Telemetry, WireError};
use std::collections::{BTreeSet, HashMap};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Session;
use zenoh::sample::{Sample, SampleKind};
use zenoh_ext::{AdvancedSubscriberBuilderExt, HistoryConfig, RecoveryConfig};

/// Tuning of the queue and the batches.
#[derive(Debug, Clone)]
pub struct IngestOptions {
    /// Messages the queue holds before back-pressure.
    pub queue_capacity: usize,
    /// Largest batch (one transaction).
    pub batch_max: usize,
    /// After the first message of a batch, wait this long for more before writing what is there.
    pub batch_age: Duration,
}

impl Default for IngestOptions {
    fn default() -> Self {
        // Group commit: the writer takes whatever has arrived (after a short pause to coalesce a
        // burst) and writes it in one transaction; under load, messages pile up while it writes,
        // so commits grow by themselves (SQLite's WAL rewrites every page a commit touches).
        Self { queue_capacity: 200_000, batch_max: 50_000, batch_age: Duration::from_millis(5) }
    }
}

/// An ingest failure.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    #[error("zenoh: {what}: {reason}")]
    Zenoh { what: &'static str, reason: String },
    #[error(transparent)]
    Db(#[from] DbError),
}

/// Counters of one robot.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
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
    /// Energy and distance stored since the server started (for `_total` counters).
    pub energy_j: f64,
    pub distance_m: f64,
}

/// Latency histogram, publish to commit, 1 ms buckets up to 60 s.
#[derive(Debug)]
struct Latency {
    buckets: Vec<AtomicU64>,
}

impl Latency {
    const MAX_MS: usize = 60_000;

    fn new() -> Self {
        Self { buckets: (0..=Self::MAX_MS).map(|_| AtomicU64::new(0)).collect() }
    }

    fn record(&self, ms: i64) {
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
    pub received: AtomicU64,
    pub stored: AtomicU64,
    pub duplicates: AtomicU64,
    pub rejected: AtomicU64,
    /// Times the queue was full and a Zenoh thread had to wait.
    pub backpressure: AtomicU64,
    pub batches: AtomicU64,
    pub write_errors: AtomicU64,
    robots: Mutex<HashMap<String, RobotCounters>>,
    latency: Latency,
    arrival: Latency,
    /// The newest telemetry of each robot (power gauges, current state).
    pub latest: Mutex<HashMap<String, Telemetry>>,
    last_log: Mutex<HashMap<String, Instant>>,
}

/// A snapshot of [`Stats`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StatsSnapshot {
    pub received: u64,
    pub stored: u64,
    pub duplicates: u64,
    pub rejected: u64,
    pub backpressure: u64,
    pub batches: u64,
    pub write_errors: u64,
    pub latency_ms_p50: Option<f64>,
    pub latency_ms_p99: Option<f64>,
    /// Publish to arrival at the server (before queueing and writing).
    pub arrival_ms_p50: Option<f64>,
    pub arrival_ms_p99: Option<f64>,
    pub robots: HashMap<String, RobotCounters>,
}

impl Stats {
    fn new() -> Self {
        Self {
            received: AtomicU64::new(0),
            stored: AtomicU64::new(0),
            duplicates: AtomicU64::new(0),
            rejected: AtomicU64::new(0),
            backpressure: AtomicU64::new(0),
            batches: AtomicU64::new(0),
            write_errors: AtomicU64::new(0),
            robots: Mutex::new(HashMap::new()),
            latency: Latency::new(),
            arrival: Latency::new(),
            latest: Mutex::new(HashMap::new()),
            last_log: Mutex::new(HashMap::new()),
        }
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
            backpressure: self.backpressure.load(Ordering::Relaxed),
            batches: self.batches.load(Ordering::Relaxed),
            write_errors: self.write_errors.load(Ordering::Relaxed),
            latency_ms_p50: self.latency.quantile(0.50),
            latency_ms_p99: self.latency.quantile(0.99),
            arrival_ms_p50: self.arrival.quantile(0.50),
            arrival_ms_p99: self.arrival.quantile(0.99),
            robots,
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

    fn refuse(&self, key: &str, robot: &str, e: &WireError) {
        self.rejected.fetch_add(1, Ordering::Relaxed);
        // Refusals are counted under the key's robot id, cut to a sane length.
        let who: String = robot.chars().take(64).collect();
        self.robot(&who, |c| {
            c.rejected += 1;
            c.last_error = Some(e.to_string());
        });
        let now = Instant::now();
        let mut last = lock(&self.last_log);
        if last.get(&who).is_none_or(|t| now.duration_since(*t) >= Duration::from_secs(10)) {
            last.insert(who.clone(), now);
            tracing::warn!(key, robot = %who, error = %e, "refused a message (logged at most every 10 s per robot)");
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

#[derive(Debug)]
enum Item {
    Telemetry(Telemetry),
    Probe(ProbeMsg),
    Event(EventMsg),
    Info(Info, String),
    Presence { robot: String, online: bool, t_ms: i64 },
}

/// Decodes and validates a sample on `fleet/<robot>/<kind>`.
fn decode(sample: &Sample, kind: &str) -> Result<Item, (String, WireError)> {
    let key = sample.key_expr().as_str();
    let robot = wire::robot_of_key(key, kind).unwrap_or("?").to_owned();
    let bytes = sample.payload().to_bytes();
    let fail = |e| (robot.clone(), e);
    match kind {
        "telemetry" => {
            let t: Telemetry = wire::decode(&bytes).map_err(fail)?;
            t.validate(&robot).map_err(fail)?;
            Ok(Item::Telemetry(t))
        }
        "probe" => {
            let p: ProbeMsg = wire::decode(&bytes).map_err(fail)?;
            p.validate(&robot).map_err(fail)?;
            Ok(Item::Probe(p))
        }
        "event" => {
            let e: EventMsg = wire::decode(&bytes).map_err(fail)?;
            e.validate(&robot).map_err(fail)?;
            Ok(Item::Event(e))
        }
        _ => {
            let i: Info = wire::decode(&bytes).map_err(fail)?;
            i.validate(&robot).map_err(fail)?;
            let json = String::from_utf8_lossy(&bytes).into_owned();
            Ok(Item::Info(i, json))
        }
    }
}

/// A running ingest.
pub struct Ingest {
    stats: Arc<Stats>,
    tx: Option<flume::Sender<Item>>,
    writer: Option<tokio::task::JoinHandle<()>>,
    subscribers: Vec<Box<dyn std::any::Any + Send>>,
}

impl std::fmt::Debug for Ingest {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ingest").field("stats", &self.stats.snapshot()).finish()
    }
}

fn send(tx: &flume::Sender<Item>, stats: &Stats, item: Item) {
    match tx.try_send(item) {
        Ok(()) => {}
        Err(flume::TrySendError::Full(item)) => {
            // Back-pressure: this Zenoh thread waits for the writer, so the network slows the
            // publishers (their congestion control blocks) instead of anything being dropped.
            stats.backpressure.fetch_add(1, Ordering::Relaxed);
            if tx.send(item).is_err() {
                tracing::error!("ingest queue closed while a message waited: it was not stored");
            }
        }
        Err(flume::TrySendError::Disconnected(_)) => {
            tracing::error!("ingest queue closed: a message arrived during shutdown and was not stored");
        }
    }
}

impl Ingest {
    /// Subscribes to the fleet on `session` and starts the writer.
    pub async fn start(session: &Session, db: Db, opts: IngestOptions) -> Result<Ingest, IngestError> {
        db.mark_all_offline().await?;
        let stats = Arc::new(Stats::new());
        let (tx, rx) = flume::bounded::<Item>(opts.queue_capacity.max(1));
        let writer = tokio::spawn(write_loop(db, rx, stats.clone(), opts));
        let mut subscribers: Vec<Box<dyn std::any::Any + Send>> = Vec::new();
        let zerr = |what: &'static str| move |e: zenoh::Error| IngestError::Zenoh { what, reason: e.to_string() };

        let (t, s) = (tx.clone(), stats.clone());
        let telemetry = session
            .declare_subscriber("fleet/*/telemetry")
            .history(HistoryConfig::default().detect_late_publishers())
            .recovery(RecoveryConfig::default().heartbeat())
            .subscriber_detection()
            .callback(move |sample| {
                s.received.fetch_add(1, Ordering::Relaxed);
                match decode(&sample, "telemetry") {
                    Ok(item) => {
                        if let Item::Telemetry(tm) = &item {
                            s.arrival.record(agent::service::now_ms() - tm.t_ms);
                        }
                        send(&t, &s, item)
                    }
                    Err((robot, e)) => s.refuse(sample.key_expr().as_str(), &robot, &e),
                }
            })
            .await
            .map_err(zerr("subscribing to telemetry"))?;
        subscribers.push(Box::new(telemetry));

        for kind in ["probe", "event"] {
            let (t, s) = (tx.clone(), stats.clone());
            let sub = session
                .declare_subscriber(format!("fleet/*/{kind}"))
                .history(HistoryConfig::default().detect_late_publishers())
                .recovery(RecoveryConfig::default().heartbeat())
                .subscriber_detection()
                .callback(move |sample| match decode(&sample, kind) {
                    Ok(item) => send(&t, &s, item),
                    Err((robot, e)) => s.refuse(sample.key_expr().as_str(), &robot, &e),
                })
                .await
                .map_err(zerr("subscribing to probes and events"))?;
            subscribers.push(Box::new(sub));
        }
        let (t, s) = (tx.clone(), stats.clone());
        let info = session
            .declare_subscriber("fleet/*/info")
            .callback(move |sample| match decode(&sample, "info") {
                Ok(item) => send(&t, &s, item),
                Err((robot, e)) => s.refuse(sample.key_expr().as_str(), &robot, &e),
            })
            .await
            .map_err(zerr("subscribing to info"))?;
        subscribers.push(Box::new(info));

        let (t, s) = (tx.clone(), stats.clone());
        let alive = session
            .liveliness()
            .declare_subscriber("fleet/*/alive")
            .history(true)
            .callback(move |sample| {
                let Some(robot) = wire::robot_of_key(sample.key_expr().as_str(), "alive") else { return };
                if !wire::valid_robot_id(robot) {
                    return;
                }
                let online = sample.kind() == SampleKind::Put;
                send(&t, &s, Item::Presence { robot: robot.to_owned(), online, t_ms: agent::service::now_ms() });
            })
            .await
            .map_err(zerr("subscribing to liveliness"))?;
        subscribers.push(Box::new(alive));

        // Robots already running published their info before we listened: ask them.
        let replies = session
            .get("fleet/*/info")
            .timeout(Duration::from_secs(2))
            .await
            .map_err(zerr("asking for robots' info"))?;
        let (t, s) = (tx.clone(), stats.clone());
        tokio::spawn(async move {
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.result() {
                    match decode(sample, "info") {
                        Ok(item) => send(&t, &s, item),
                        Err((robot, e)) => s.refuse(sample.key_expr().as_str(), &robot, &e),
                    }
                }
            }
        });
        Ok(Ingest { stats, tx: Some(tx), writer: Some(writer), subscribers })
    }

    /// The counters.
    pub fn stats(&self) -> Arc<Stats> {
        self.stats.clone()
    }

    /// Stops subscribing, writes everything queued, and returns.
    pub async fn shutdown(mut self) {
        self.subscribers.clear();
        self.tx.take();
        if let Some(w) = self.writer.take() {
            let _ = w.await;
        }
    }
}

/// Per boot: highest sequence seen and the holes below it.
#[derive(Debug, Default, Clone)]
struct Sequence {
    max: Option<u64>,
    missing: BTreeSet<u64>,
}

impl Sequence {
    /// Records `seq`: (whether it is new, holes opened, holes closed).
    fn observe(&mut self, seq: u64) -> (bool, u64, u64) {
        match self.max {
            None => {
                self.max = Some(seq);
                (true, 0, 0)
            }
            Some(max) if seq > max => {
                let holes = seq - max - 1;
                if self.missing.len() + (holes as usize) <= MAX_TRACKED_HOLES {
                    self.missing.extend(max + 1..seq);
                }
                self.max = Some(seq);
                (true, holes, 0)
            }
            Some(_) if self.missing.remove(&seq) => (true, 0, 1),
            Some(_) => (false, 0, 0),
        }
    }
}

/// One (minute, robot, app) of the rollup table, as the batch adds to it.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Rollup {
    pub samples: i64,
    pub energy_j: f64,
    pub distance_m: f64,
    pub throughput_sum: f64,
    pub below_ms: i64,
    pub duration_ms: i64,
    pub entropy_sum: f64,
}

impl Rollup {
    /// Adds another rollup's sums.
    pub fn merge(&mut self, o: &Rollup) {
        self.samples += o.samples;
        self.energy_j += o.energy_j;
        self.distance_m += o.distance_m;
        self.throughput_sum += o.throughput_sum;
        self.below_ms += o.below_ms;
        self.duration_ms += o.duration_ms;
        self.entropy_sum += o.entropy_sum;
    }

    fn add(&mut self, t: &Telemetry) {
        self.samples += 1;
        self.energy_j += t.energy_j;
        self.distance_m += t.distance_m;
        self.throughput_sum += t.throughput_mean;
        self.duration_ms += i64::from(t.period_ms);
        // A period counts as below the minimum when some of it lost events.
        if t.throughput_min < 1.0 {
            self.below_ms += i64::from(t.period_ms);
        }
        self.entropy_sum += t.entropy_bits;
    }
}

/// Most holes remembered per boot; past that a gap is counted but not tracked for recovery.
const MAX_TRACKED_HOLES: usize = 100_000;

struct WriterState {
    apps: HashMap<i64, String>,
    robots: HashMap<String, i64>,
    boots: HashMap<(i64, String), i64>,
    sequences: HashMap<i64, Sequence>,
}

async fn write_loop(db: Db, rx: flume::Receiver<Item>, stats: Arc<Stats>, opts: IngestOptions) {
    let mut state = WriterState {
        apps: db.robot_apps().await.unwrap_or_default(),
        robots: HashMap::new(),
        boots: HashMap::new(),
        sequences: HashMap::new(),
    };
    let mut batch = Vec::with_capacity(opts.batch_max);
    while let Ok(first) = rx.recv_async().await {
        batch.push(first);
        if rx.is_empty() && !opts.batch_age.is_zero() {
            tokio::time::sleep(opts.batch_age).await;
        }
        batch.extend(rx.try_iter().take(opts.batch_max.saturating_sub(1)));
        // A failed batch is retried (the database may be busy); it is never dropped silently.
        let mut attempt = 0;
        let started = Instant::now();
        loop {
            match write_batch(&db, &mut state, &batch, &stats).await {
                Ok(()) => {
                    tracing::debug!(
                        rows = batch.len(),
                        ms = started.elapsed().as_millis() as u64,
                        queued = rx.len(),
                        "batch written"
                    );
                    break;
                }
                Err(e) => {
                    stats.write_errors.fetch_add(1, Ordering::Relaxed);
                    attempt += 1;
                    tracing::error!(error = %e, attempt, rows = batch.len(), "batch not written, retrying");
                    tokio::time::sleep(Duration::from_millis(100 * attempt.min(50))).await;
                }
            }
        }
        batch.clear();
    }
}

async fn robot_id(w: &mut Writer<'_>, state: &mut WriterState, name: &str) -> Result<i64, DbError> {
    if let Some(&id) = state.robots.get(name) {
        return Ok(id);
    }
    let id = w.robot_id(name).await?;
    state.robots.insert(name.to_owned(), id);
    Ok(id)
}

async fn boot_id(
    w: &mut Writer<'_>,
    state: &mut WriterState,
    robot: i64,
    boot: &str,
    t_ms: i64,
) -> Result<i64, DbError> {
    if let Some(&id) = state.boots.get(&(robot, boot.to_owned())) {
        return Ok(id);
    }
    let (id, max) = w.boot_id(robot, boot, t_ms).await?;
    state.boots.insert((robot, boot.to_owned()), id);
    state.sequences.entry(id).or_default().max = max.map(|m| m as u64);
    Ok(id)
}

async fn write_batch(db: &Db, state: &mut WriterState, batch: &[Item], stats: &Stats) -> Result<(), DbError> {
    let mut tx = db.pool().begin().await?;
    let mut w = Writer { conn: &mut tx };
    let mut rows: Vec<(i64, i64, &Telemetry)> = Vec::new();
    let mut last_seen: HashMap<i64, i64> = HashMap::new();
    for item in batch {
        match item {
            Item::Telemetry(t) => {
                let r = robot_id(&mut w, state, &t.robot).await?;
                let b = boot_id(&mut w, state, r, &t.boot, t.t_ms).await?;
                rows.push((r, b, t));
                let seen = last_seen.entry(r).or_insert(t.t_ms);
                *seen = (*seen).max(t.t_ms);
            }
            Item::Probe(p) => {
                let r = robot_id(&mut w, state, &p.robot).await?;
                let b = boot_id(&mut w, state, r, &p.boot, p.t_ms).await?;
                w.insert_probe(r, b, p).await?;
            }
            Item::Event(e) => {
                let r = robot_id(&mut w, state, &e.robot).await?;
                let b = boot_id(&mut w, state, r, &e.boot, e.t_ms).await?;
                w.insert_event(r, b, e).await?;
            }
            Item::Info(i, json) => {
                let r = robot_id(&mut w, state, &i.robot).await?;
                boot_id(&mut w, state, r, &i.boot, i.t_ms).await?;
                w.set_info(r, json, &i.app, &i.profile).await?;
                state.apps.insert(r, i.app.clone());
            }
            Item::Presence { robot, online, t_ms } => {
                let r = robot_id(&mut w, state, robot).await?;
                w.set_presence(r, *online, *t_ms).await?;
            }
        }
    }
    rows.sort_unstable_by_key(|(r, b, t)| (*r, *b, t.seq));
    // Sequence bookkeeping on copies: the writer's state changes only once the commit succeeded,
    // so a retried batch is judged the same way.
    let mut seqs: HashMap<i64, Sequence> = HashMap::new();
    let mut fresh = Vec::with_capacity(rows.len());
    let mut holes: HashMap<&str, (u64, u64)> = HashMap::new();
    for (_, b, t) in &rows {
        let seq = seqs.entry(*b).or_insert_with(|| state.sequences.get(b).cloned().unwrap_or_default());
        let (is_new, opened, closed) = seq.observe(t.seq);
        fresh.push(is_new);
        let h = holes.entry(&t.robot).or_default();
        h.0 += opened;
        h.1 += closed;
    }
    let inserted = w.insert_telemetry(&rows).await?;
    let mut rollups: HashMap<(i64, i64, String), Rollup> = HashMap::new();
    for ((r, _, t), is_new) in rows.iter().zip(&fresh) {
        if !*is_new {
            continue;
        }
        let app = state.apps.get(r).cloned().unwrap_or_else(|| "unknown".into());
        rollups.entry((t.t_ms.div_euclid(60_000), *r, app)).or_default().add(t);
    }
    let rollups: Vec<_> = rollups.into_iter().collect();
    w.upsert_rollups(&rollups).await?;
    let seen: Vec<(i64, i64)> = last_seen.into_iter().collect();
    w.touch(&seen).await?;
    tx.commit().await?;
    state.sequences.extend(seqs);
    let committed_at = agent::service::now_ms();
    stats.batches.fetch_add(1, Ordering::Relaxed);
    stats.stored.fetch_add(inserted, Ordering::Relaxed);
    stats.duplicates.fetch_add(rows.len() as u64 - inserted, Ordering::Relaxed);
    let mut per_robot: HashMap<&str, (u64, i64, u64, &str, f64, f64)> = HashMap::new();
    for ((_, b, t), is_new) in rows.iter().zip(&fresh) {
        stats.latency.record(committed_at - t.t_ms);
        let e = per_robot.entry(&t.robot).or_insert((0, *b, 0, &t.boot, 0.0, 0.0));
        e.0 += 1;
        if (*b, t.seq) >= (e.1, e.2) {
            (e.1, e.2, e.3) = (*b, t.seq, &t.boot);
        }
        if *is_new {
            e.4 += t.energy_j;
            e.5 += t.distance_m;
        }
    }
    for (robot, (n, _, seq, boot, energy, distance)) in per_robot {
        let (opened, closed) = holes.get(robot).copied().unwrap_or_default();
        stats.robot(robot, |c| {
            c.stored += n;
            c.last_boot = Some(boot.to_owned());
            c.last_seq = Some(seq);
            c.gaps_detected += opened;
            c.gaps_open = (c.gaps_open + opened).saturating_sub(closed);
            c.energy_j += energy;
            c.distance_m += distance;
        });
    }
    let mut latest = lock(&stats.latest);
    for (_, _, t) in &rows {
        match latest.get(&t.robot) {
            Some(old) if old.t_ms > t.t_ms => {}
            _ => {
                latest.insert(t.robot.clone(), (*t).clone());
            }
        }
    }
    Ok(())
}
