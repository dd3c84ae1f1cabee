//! Ingest into SQLite, transport-free: decode and validate what the bus hands over, refuse what is
//! malformed (counted), queue the rest (bounded, with counted back-pressure), and write it in
//! batched transactions from one writer task.
//!
//! The bus (`crate::bus`) calls [`Sink`] from Zenoh's threads; nothing here knows Zenoh, so the
//! writer is tested on a real SQLite file without a network.

mod gaps;
pub mod quota;
mod stats;
mod writer;

pub use stats::{
    BusStatus, RECENT_REFUSALS, Refusal, RobotCounters, Stats, StatsSnapshot, UNATTRIBUTED, WriterFailure,
};
pub use writer::{BatchWriter, Committed};

use crate::clock::Clock;
use crate::db::{Db, DbError};
use proto::plausible::Plausible;
use proto::wire::{self, EventMsg, Info, ProbeMsg, Telemetry, WireError};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// Tuning of the queue and the batches.
#[derive(Debug, Clone)]
pub struct IngestOptions {
    /// Messages the queue holds before back-pressure.
    pub queue_capacity: usize,
    /// Largest batch (one transaction).
    pub batch_max: usize,
    /// After the first message of a batch, wait this long for more before writing what is there.
    pub batch_age: Duration,
    /// Which message times are believed, around the server's clock.
    pub window: ClockWindow,
    /// Largest database the writer lets SQLite grow to (bytes; `None`: the disk is the limit).
    /// Past it writes fail as on a full disk: nothing is lost, `/readyz` says why.
    pub max_db_bytes: Option<u64>,
    /// The server's clock: the clock window, refusal and failure times, latencies.
    pub clock: Arc<dyn Clock>,
    /// The physical ranges of readings: a message outside them is refused and counted.
    pub plausible: Plausible,
    /// What one robot identity may send: beyond it, messages are refused and counted.
    pub quota: quota::Quota,
}

/// How far a message's `t_ms` may be from the server's clock. Older samples are a robot's cache
/// replayed after an outage (a day covers a night offline); newer ones a clock that is wrong,
/// which would otherwise stay the robot's "latest" for good.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClockWindow {
    pub max_behind: Duration,
    pub max_ahead: Duration,
}

impl Default for ClockWindow {
    fn default() -> Self {
        Self { max_behind: Duration::from_secs(86_400), max_ahead: Duration::from_secs(300) }
    }
}

impl ClockWindow {
    /// `Ok` when `t_ms` lies in the window around `now_ms`.
    pub fn check(&self, t_ms: i64, now_ms: i64) -> Result<(), WireError> {
        let (behind, ahead) = (self.max_behind.as_millis() as i64, self.max_ahead.as_millis() as i64);
        let skew_ms = t_ms.saturating_sub(now_ms);
        if (-behind..=ahead).contains(&skew_ms) {
            Ok(())
        } else {
            Err(WireError::Clock { t_ms, skew_ms, max_behind_ms: behind, max_ahead_ms: ahead })
        }
    }
}

impl Default for IngestOptions {
    fn default() -> Self {
        // Group commit: the writer takes whatever has arrived (after a short pause to coalesce a
        // burst) and writes it in one transaction; under load, messages pile up while it writes,
        // so commits grow by themselves (SQLite's WAL rewrites every page a commit touches).
        Self {
            queue_capacity: 200_000,
            batch_max: 50_000,
            batch_age: Duration::from_millis(5),
            window: ClockWindow::default(),
            plausible: Plausible::default(),
            quota: quota::Quota::default(),
            max_db_bytes: None,
            clock: crate::clock::system(),
        }
    }
}

/// An ingest failure.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    #[error(transparent)]
    Db(#[from] DbError),
}

/// The kinds of message a robot publishes, by the last segment of their key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kind {
    Telemetry,
    Probe,
    Event,
    Info,
}

impl Kind {
    /// The kinds a robot streams with sequence numbers and a cache, most frequent first.
    pub const STREAMS: [Kind; 3] = [Kind::Telemetry, Kind::Probe, Kind::Event];

    /// The key segment: `fleet/<robot>/<segment>`.
    pub fn segment(self) -> &'static str {
        match self {
            Kind::Telemetry => "telemetry",
            Kind::Probe => "probe",
            Kind::Event => "event",
            Kind::Info => "info",
        }
    }
}

/// One decoded message on its way to the writer.
#[derive(Debug, Clone)]
pub enum Item {
    Telemetry(Telemetry),
    Probe(ProbeMsg),
    Event(EventMsg),
    Info(Info, String),
    Presence { robot: String, online: bool, t_ms: i64 },
}

/// Decodes and validates a message that arrived on `key`; a refusal names the key's robot id
/// (`None` when the key holds no valid one).
fn decode(
    key: &str,
    kind: Kind,
    bytes: &[u8],
    window: &ClockWindow,
    plausible: &Plausible,
    now: i64,
) -> Result<Item, (Option<String>, WireError)> {
    let robot = wire::robot_of_key(key, kind.segment()).filter(|r| wire::valid_robot_id(r));
    let fail = |e| (robot.map(str::to_owned), e);
    let key_robot = robot.unwrap_or("");
    match kind {
        Kind::Telemetry => {
            let t: Telemetry = wire::decode(bytes).map_err(fail)?;
            t.validate(key_robot)
                .and_then(|()| plausible.telemetry(&t))
                .and_then(|()| window.check(t.t_ms, now))
                .map_err(fail)?;
            Ok(Item::Telemetry(t))
        }
        Kind::Probe => {
            let p: ProbeMsg = wire::decode(bytes).map_err(fail)?;
            p.validate(key_robot)
                .and_then(|()| plausible.probe(&p))
                .and_then(|()| window.check(p.t_ms, now))
                .map_err(fail)?;
            Ok(Item::Probe(p))
        }
        Kind::Event => {
            let e: EventMsg = wire::decode(bytes).map_err(fail)?;
            e.validate(key_robot).and_then(|()| window.check(e.t_ms, now)).map_err(fail)?;
            Ok(Item::Event(e))
        }
        Kind::Info => {
            let i: Info = wire::decode(bytes).map_err(fail)?;
            i.validate(key_robot).and_then(|()| window.check(i.t_ms, now)).map_err(fail)?;
            let json = String::from_utf8_lossy(bytes).into_owned();
            Ok(Item::Info(i, json))
        }
    }
}

/// Where the bus hands what arrives: decoded, validated, counted, queued.
#[derive(Debug, Clone)]
pub struct Sink {
    tx: flume::Sender<Item>,
    stats: Arc<Stats>,
    window: ClockWindow,
    plausible: Plausible,
    quotas: Arc<quota::Quotas>,
}

impl Sink {
    /// A message on `key`, from a Zenoh thread: refused (counted) or queued; waits while the queue
    /// is full (counted as back-pressure). Whether it was queued.
    pub fn message(&self, key: &str, kind: Kind, bytes: &[u8]) -> bool {
        if kind == Kind::Telemetry {
            self.stats.received.fetch_add(1, Ordering::Relaxed);
        }
        let now = self.stats.now_ms();
        // Before it is parsed: a flood costs a lookup per message.
        if let Some(robot) = wire::robot_of_key(key, kind.segment()).filter(|r| wire::valid_robot_id(r))
            && let Err(e) = self.quotas.admit(robot, bytes.len(), now)
        {
            self.stats.refuse_over_quota(key, robot, &e);
            return false;
        }
        match decode(key, kind, bytes, &self.window, &self.plausible, now) {
            Ok(item) => {
                if let Item::Telemetry(t) = &item {
                    self.stats.arrival.record(now - t.t_ms);
                }
                self.send(item)
            }
            Err((robot, e)) => {
                self.stats.refuse(key, robot.as_deref(), &e);
                false
            }
        }
    }

    /// The same from an async task (answers to a query).
    pub async fn message_async(&self, key: &str, kind: Kind, bytes: &[u8]) {
        match decode(key, kind, bytes, &self.window, &self.plausible, self.stats.now_ms()) {
            Ok(item) => {
                if self.tx.is_full() {
                    self.stats.backpressure.fetch_add(1, Ordering::Relaxed);
                }
                if self.tx.send_async(item).await.is_err() {
                    tracing::error!("ingest queue closed: a message arrived during shutdown and was not stored");
                }
            }
            Err((robot, e)) => self.stats.refuse(key, robot.as_deref(), &e),
        }
    }

    /// A robot's liveliness appeared or went.
    pub fn presence(&self, robot: &str, online: bool) {
        // A liveliness change is a message of the robot's quota: churning tokens cannot fill the
        // presence history faster than anything else.
        let now = self.stats.now_ms();
        if wire::valid_robot_id(robot) {
            // Going offline is always taken: it follows a coming online that was admitted, so it
            // doubles the bound at most, and a robot cannot stay "online" by refusing its own end.
            if online && let Err(e) = self.quotas.admit(robot, 0, now) {
                return self.stats.refuse_over_quota(&wire::key(robot, "alive"), robot, &e);
            }
            self.send(Item::Presence { robot: robot.to_owned(), online, t_ms: self.stats.now_ms() });
        }
    }

    /// Queues `item`, waiting while the queue is full; whether it was queued.
    fn send(&self, item: Item) -> bool {
        match self.tx.try_send(item) {
            Ok(()) => true,
            Err(flume::TrySendError::Full(item)) => {
                // Back-pressure: this Zenoh thread waits for the writer, so the network slows the
                // publishers (their congestion control blocks) instead of anything being dropped.
                self.stats.backpressure.fetch_add(1, Ordering::Relaxed);
                let queued = self.tx.send(item).is_ok();
                if !queued {
                    tracing::error!("ingest queue closed while a message waited: it was not stored");
                }
                queued
            }
            Err(flume::TrySendError::Disconnected(_)) => {
                tracing::error!("ingest queue closed: a message arrived during shutdown and was not stored");
                false
            }
        }
    }
}

/// A running ingest: the queue and its writer.
#[derive(Debug)]
pub struct Ingest {
    stats: Arc<Stats>,
    tx: Option<flume::Sender<Item>>,
    /// Pruning's writes, for the writer to make between its batches.
    prunes: flume::Sender<crate::db::retention::PruneWrite>,
    writer: Option<tokio::task::JoinHandle<()>>,
}

impl Ingest {
    /// Starts the writer on `db`; what arrives goes to the returned [`Sink`].
    pub async fn start(db: Db, opts: IngestOptions) -> Result<(Ingest, Sink), IngestError> {
        db.mark_all_offline().await?;
        let stats = Arc::new(Stats::new(opts.clock.clone()));
        let (tx, rx) = flume::bounded::<Item>(opts.queue_capacity.max(1));
        let batch_writer = BatchWriter::new(&db)?;
        if let Some(bytes) = opts.max_db_bytes {
            batch_writer.limit_size(bytes)?;
        }
        let loop_opts = writer::LoopOptions { batch_max: opts.batch_max, batch_age: opts.batch_age };
        let (s, tracing_span) = (stats.clone(), tracing::Span::current());
        // Each pruning pass waits for its write's answer: one at a time.
        let (prunes, pruned) = flume::bounded(1);
        let writer = tokio::task::spawn_blocking(move || {
            let _span = tracing_span.enter();
            writer::write_loop(batch_writer, rx, pruned, s, loop_opts)
        });
        let sink = Sink {
            tx: tx.clone(),
            stats: stats.clone(),
            window: opts.window,
            plausible: opts.plausible,
            quotas: Arc::new(quota::Quotas::new(opts.quota)),
        };
        Ok((Ingest { stats, tx: Some(tx), prunes, writer: Some(writer) }, sink))
    }

    /// Where pruning writes, so that this ingest's writer makes its deletes between batches
    /// (see [`crate::db::retention::Writes`]).
    pub fn prune_writes(&self) -> crate::db::retention::Writes {
        crate::db::retention::Writes::Ingest(self.prunes.clone())
    }

    /// The counters.
    pub fn stats(&self) -> Arc<Stats> {
        self.stats.clone()
    }

    /// Writes everything queued and returns, once every [`Sink`] is gone (the bus unsubscribed).
    pub async fn shutdown(mut self) {
        self.tx.take();
        if let Some(w) = self.writer.take() {
            let _ = w.await;
        }
    }
}
