//! Replays what robots cached while the server could not hear them. Every advanced publisher
//! (each robot's telemetry, probes and events) declares a liveliness token on the key of its
//! cache; when a token appears (at start for robots already up, and on every reconnection) the
//! server asks that cache for everything it holds and hands it to the ingest, which stores what
//! it lacks and counts the rest as duplicates.
//!
//! zenoh-ext's own late-joiner history is not used for this: once its initial query is done it
//! delivers a source's first live sample at once, so a robot that reconnects after a server
//! restart has a live sample delivered before its history arrives, and the history (older
//! sequence numbers) is then dropped as past. The outage's samples were lost that way whenever
//! the data outran the query, which a router makes the rule (the crash test).

use crate::ingest::{Kind, Sink};
use proto::wire;
use session::{BusError, zerr};
use std::sync::Arc;
use std::time::Duration;
use zenoh::Session;
use zenoh::query::{ConsolidationMode, ReplyKeyExpr};
use zenoh::sample::SampleKind;

/// How long one cache query waits for its answers.
const REPLAY_TIMEOUT: Duration = Duration::from_secs(10);
/// Cache queries in flight at once: a fleet reconnecting after a restart is asked in turn.
const MAX_IN_FLIGHT: usize = 16;
/// Caches waiting to be asked; beyond this, a token's replay is dropped and logged (a peer
/// declaring tokens by the million cannot grow our memory).
const MAX_WAITING: usize = 65_536;
/// Samples taken from one cache; the agents cache far fewer.
const MAX_SAMPLES_PER_CACHE: usize = 100_000;

/// The liveliness subscription that triggers replays of `kind`'s caches, and the task that runs
/// them (ends when the subscription is dropped).
pub struct Replayer {
    _tokens: zenoh::pubsub::Subscriber<()>,
}

impl Replayer {
    /// Watches the caches of every robot's `kind` publisher on `session`.
    pub async fn declare(session: &Session, kind: Kind, sink: Sink) -> Result<Replayer, BusError> {
        let (tx, rx) = flume::bounded::<(String, String)>(MAX_WAITING);
        let tokens = session
            .liveliness()
            .declare_subscriber(format!("fleet/*/{}/@adv/pub/**", kind.segment()))
            .history(true)
            .callback(move |sample| {
                if sample.kind() != SampleKind::Put {
                    return;
                }
                let token = sample.key_expr().as_str();
                // Only a valid robot's own key is asked, and only replies on that key are taken.
                let Some(robot) = token.split('/').nth(1).filter(|r| wire::valid_robot_id(r)) else { return };
                if tx.try_send((token.to_owned(), wire::key(robot, kind.segment()))).is_err() {
                    tracing::warn!(token, "too many caches waiting to be replayed: this one is skipped");
                }
            })
            .await
            .map_err(zerr(format!("watching the {} caches", kind.segment())))?;
        tokio::spawn(run(session.clone(), kind, sink, rx));
        Ok(Replayer { _tokens: tokens })
    }
}

async fn run(session: Session, kind: Kind, sink: Sink, rx: flume::Receiver<(String, String)>) {
    let slots = Arc::new(tokio::sync::Semaphore::new(MAX_IN_FLIGHT));
    // A robot's caches of this kind are asked once per period at most, whatever the tokens they
    // declare (their names are the robot's to choose): one that churns gets one more replay at
    // the end of the period, of the newest token it declared (its cache holds what it published
    // meanwhile).
    let pacer = Arc::new(super::pace::Pacer::default());
    let newest: Arc<std::sync::Mutex<std::collections::HashMap<String, String>>> = Arc::default();
    while let Ok((token, key)) = rx.recv_async().await {
        let wait = match pacer.ask(&key, std::time::Instant::now()) {
            super::pace::Pace::Now => None,
            super::pace::Pace::Later(wait) => Some(wait),
            super::pace::Pace::Coalesced => {
                // Only keys with a replay due are held (as many as the pacer holds due).
                if let Some(t) = newest.lock().unwrap_or_else(std::sync::PoisonError::into_inner).get_mut(&key) {
                    *t = token;
                }
                continue;
            }
        };
        if wait.is_none() {
            // In turn: a fleet reconnecting after a restart is asked MAX_IN_FLIGHT at a time.
            let Ok(permit) = slots.clone().acquire_owned().await else { return };
            let (session, sink) = (session.clone(), sink.clone());
            tokio::spawn(async move {
                replay(&session, kind, &sink, &token, &key).await;
                drop(permit);
            });
            continue;
        }
        newest.lock().unwrap_or_else(std::sync::PoisonError::into_inner).insert(key.clone(), token);
        let (session, sink, slots, pacer, newest) =
            (session.clone(), sink.clone(), slots.clone(), pacer.clone(), newest.clone());
        tokio::spawn(async move {
            tokio::time::sleep(wait.unwrap_or_default()).await;
            pacer.done(&key);
            let token = newest.lock().unwrap_or_else(std::sync::PoisonError::into_inner).remove(&key);
            let Some(token) = token else { return };
            let Ok(_permit) = slots.acquire_owned().await else { return };
            replay(&session, kind, &sink, &token, &key).await;
        });
    }
}

/// Asks the cache behind `token` for everything it holds; hands the samples on `key` to the ingest.
async fn replay(session: &Session, kind: Kind, sink: &Sink, token: &str, key: &str) {
    let replies = match session
        .get(token)
        // Answered from the cache at its own priority; the query itself waits as a sample does.
        .priority(session::BLOCKING_PRIORITY)
        .consolidation(ConsolidationMode::None)
        .accept_replies(ReplyKeyExpr::Any)
        .timeout(REPLAY_TIMEOUT)
        .await
    {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!(token, error = %e, "cannot ask a robot's cache");
            return;
        }
    };
    let mut taken = 0usize;
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        if sample.key_expr().as_str() != key {
            continue;
        }
        sink.message_async(key, kind, &sample.payload().to_bytes()).await;
        taken += 1;
        if taken >= MAX_SAMPLES_PER_CACHE {
            tracing::warn!(token, taken, "a cache answered more samples than any agent keeps: the rest is ignored");
            break;
        }
    }
    tracing::debug!(token, taken, "replayed a robot's cache");
}
