//! Zenoh ingest into SQLite: subscribe to the fleet, refuse what is malformed, queue the rest
//! (bounded, with counted back-pressure), write it in batched transactions, track sequence gaps.
//!
//! Zenoh callbacks decode and validate on Zenoh's threads; one writer task owns the database
//! writes, so robot and boot ids are assigned without races and batches stay large under load.

mod gaps;
mod stats;
mod writer;

pub use stats::{RobotCounters, Stats, StatsSnapshot};
pub use writer::{BatchWriter, Committed};

use crate::db::{Db, DbError};
use proto::wire::{self, EventMsg, Info, ProbeMsg, Telemetry, WireError};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;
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

/// One decoded message on its way to the writer.
#[derive(Debug, Clone)]
pub enum Item {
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

/// Asks `key` (one robot's info, or every robot's) and queues the answers like published info.
async fn ask_info(session: Session, key: String, tx: flume::Sender<Item>, stats: Arc<Stats>) {
    let replies = match session.get(&key).timeout(INFO_QUERY_TIMEOUT).await {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!(key, error = %e, "cannot ask for robots' info");
            return;
        }
    };
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            match decode(sample, "info") {
                Ok(item) => send_async(&tx, &stats, item).await,
                Err((robot, e)) => stats.refuse(sample.key_expr().as_str(), &robot, &e),
            }
        }
    }
}

/// How long a query for robots' info waits for answers.
const INFO_QUERY_TIMEOUT: Duration = Duration::from_secs(5);

async fn send_async(tx: &flume::Sender<Item>, stats: &Stats, item: Item) {
    if tx.is_full() {
        stats.backpressure.fetch_add(1, Ordering::Relaxed);
    }
    if tx.send_async(item).await.is_err() {
        tracing::error!("ingest queue closed: a message arrived during shutdown and was not stored");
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
        let batch_writer = BatchWriter::new(db).await?;
        let loop_opts = writer::LoopOptions { batch_max: opts.batch_max, batch_age: opts.batch_age };
        let writer = tokio::spawn(writer::write_loop(batch_writer, rx, stats.clone(), loop_opts));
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
                            s.arrival.record(proto::clock::now_ms() - tm.t_ms);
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
        let (asker, runtime) = (session.clone(), tokio::runtime::Handle::current());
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
                send(&t, &s, Item::Presence { robot: robot.to_owned(), online, t_ms: proto::clock::now_ms() });
                // A robot that (re)appears may have published its info before our subscriber
                // matched it: ask for it rather than hope to have caught it.
                if online {
                    runtime.spawn(ask_info(asker.clone(), wire::key(robot, "info"), t.clone(), s.clone()));
                }
            })
            .await
            .map_err(zerr("subscribing to liveliness"))?;
        subscribers.push(Box::new(alive));

        // Robots already running published their info before we listened: ask them all.
        tokio::spawn(ask_info(session.clone(), "fleet/*/info".into(), tx.clone(), stats.clone()));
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
