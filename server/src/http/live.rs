//! Server push for the live pages (Server-Sent Events): the fleet overview, and one robot's new
//! samples, state and controller events, read from the database once a second. Every message is a
//! view of the stored rows, as the REST answers are; a heartbeat each second lets a page tell a
//! stale connection from a quiet robot. Streams are bounded ([`MAX_STREAMS`]) and end when the
//! server stops, so a graceful stop never waits on them.

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extract::Reader;
use crate::service::robots::Followed;
use axum::extract::{Path, State};
use axum::response::sse::{Event, KeepAlive, Sse};
use futures::Stream;
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{OwnedSemaphorePermit, Semaphore, watch};

/// Most live streams open at once (each reads the database once a second).
pub const MAX_STREAMS: usize = 64;
/// How often a stream reads and sends.
pub const TICK: Duration = Duration::from_secs(1);
/// Most samples or events one message carries (a robot that floods waits for the next tick).
const BATCH: i64 = 500;
/// A stream ends after this long; the browser reconnects by itself (no connection held forever).
const LIFETIME: Duration = Duration::from_secs(600);

/// The open streams: their permits and the signal that ends them all.
#[derive(Debug)]
pub struct Streams {
    permits: Arc<Semaphore>,
    closing: watch::Sender<bool>,
}

impl Default for Streams {
    fn default() -> Self {
        Streams { permits: Arc::new(Semaphore::new(MAX_STREAMS)), closing: watch::channel(false).0 }
    }
}

impl Streams {
    /// Ends every open stream (the server is stopping) and refuses new ones.
    pub fn close(&self) {
        let _ = self.closing.send(true);
        self.permits.close();
    }

    fn open(&self) -> Result<(OwnedSemaphorePermit, watch::Receiver<bool>), ApiError> {
        let permit = self
            .permits
            .clone()
            .try_acquire_owned()
            .map_err(|_| ApiError::Unavailable(format!("{MAX_STREAMS} live streams are open; try again later")))?;
        Ok((permit, self.closing.subscribe()))
    }
}

fn json_event(name: &str, value: &impl serde::Serialize) -> Event {
    Event::default().event(name).data(serde_json::to_string(value).unwrap_or_else(|_| "null".into()))
}

fn heartbeat(now_ms: i64) -> Event {
    Event::default().event("heartbeat").data(now_ms.to_string())
}

/// What one stream sends per tick, given its own cursor.
trait Feed: Send + 'static {
    fn next(&mut self, s: &AppState) -> impl Future<Output = Result<Vec<Event>, ApiError>> + Send;
}

/// Ticks `feed` once a second until the server stops or the stream's lifetime ends.
fn stream(
    s: AppState,
    mut feed: impl Feed,
    permit: OwnedSemaphorePermit,
    mut closing: watch::Receiver<bool>,
) -> impl Stream<Item = Result<Event, Infallible>> {
    async_stream(move |tx| async move {
        let _permit = permit;
        let end = tokio::time::Instant::now() + LIFETIME;
        let mut tick = tokio::time::interval(TICK);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                _ = tick.tick() => {}
                _ = closing.wait_for(|c| *c) => return,
                _ = tokio::time::sleep_until(end) => return,
            }
            let events = match feed.next(&s).await {
                Ok(events) => events,
                Err(e) => {
                    tracing::warn!(error = ?e, "live stream read failed");
                    vec![Event::default().event("failure").data("the server could not read the database")]
                }
            };
            for e in events.into_iter().chain(std::iter::once(heartbeat(s.fleet.now_ms()))) {
                if tx.send(Ok(e)).await.is_err() {
                    return;
                }
            }
        }
    })
}

/// A stream fed by a task through a small channel (the client's pace bounds what is queued).
fn async_stream<F, Fut>(body: F) -> impl Stream<Item = Result<Event, Infallible>>
where
    F: FnOnce(tokio::sync::mpsc::Sender<Result<Event, Infallible>>) -> Fut,
    Fut: Future<Output = ()> + Send + 'static,
{
    let (tx, rx) = tokio::sync::mpsc::channel(16);
    tokio::spawn(body(tx));
    futures::stream::unfold(rx, |mut rx| async move { rx.recv().await.map(|e| (e, rx)) })
}

/// The fleet overview, sent when it changed.
struct FleetFeed {
    last: String,
}

impl Feed for FleetFeed {
    async fn next(&mut self, s: &AppState) -> Result<Vec<Event>, ApiError> {
        let json = serde_json::to_string(&s.fleet.fleet_overview().await?).unwrap_or_default();
        if json == self.last {
            return Ok(vec![]);
        }
        self.last = json.clone();
        Ok(vec![Event::default().event("fleet").data(json)])
    }
}

/// One robot: its new samples, its state when it changed, its new events.
struct RobotFeed {
    robot: Followed,
    after_ms: i64,
    last_state: String,
}

impl Feed for RobotFeed {
    async fn next(&mut self, s: &AppState) -> Result<Vec<Event>, ApiError> {
        let mut out = Vec::new();
        let points = s.fleet.samples_after(&self.robot, self.after_ms, BATCH).await?;
        if let Some(last) = points.last() {
            self.after_ms = last.t_ms;
            out.push(json_event("telemetry", &points));
        }
        let json = serde_json::to_string(&s.fleet.robot(&self.robot.name).await?).unwrap_or_default();
        if json != self.last_state {
            self.last_state = json.clone();
            out.push(Event::default().event("state").data(json));
        }
        let events = s.fleet.events_after(&mut self.robot, BATCH).await?;
        if !events.is_empty() {
            out.push(json_event("events", &events));
        }
        Ok(out)
    }
}

/// The fleet overview as it changes (`event: fleet`: the totals of today and every robot, as
/// `GET /robots` shows it), and a `heartbeat` each second.
#[utoipa::path(get, path = "/stream/fleet", tag = "fleet", responses(
    (status = 200, description = "Server-Sent Events: `fleet` (`{totals, robots}`, each robot as `GET /robots` shows it) when it changes, `heartbeat` every second", content_type = "text/event-stream", body = String),
    (status = 401, body = ErrorBody), (status = 503, body = ErrorBody)))]
pub async fn fleet_stream(
    State(s): State<AppState>,
    _r: Reader,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    let (permit, closing) = s.web.streams.open()?;
    let feed = FleetFeed { last: String::new() };
    Ok(Sse::new(stream(s, feed, permit, closing)).keep_alive(KeepAlive::default()))
}

/// One robot live: `telemetry` (its samples after `after_ms`, default now, as
/// `GET /robots/{id}/telemetry` points of one sample each), `state` (as `GET /robots/{id}`) when
/// it changes, `events` (new controller events), and a `heartbeat` each second.
#[utoipa::path(get, path = "/robots/{id}/stream", tag = "fleet", params(("id" = String, Path), StreamQuery), responses(
    (status = 200, description = "Server-Sent Events: `telemetry`, `state`, `events`, `heartbeat`", content_type = "text/event-stream", body = String),
    (status = 401, body = ErrorBody), (status = 404, body = ErrorBody), (status = 503, body = ErrorBody)))]
pub async fn robot_stream(
    State(s): State<AppState>,
    _r: Reader,
    Path(id): Path<String>,
    super::extract::ApiQuery(q): super::extract::ApiQuery<StreamQuery>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    crate::service::bounds::Check::default().time("after_ms", q.after_ms).done()?;
    let robot = s.fleet.follow(&id).await?;
    let (permit, closing) = s.web.streams.open()?;
    let feed = RobotFeed { robot, after_ms: q.after_ms.unwrap_or_else(|| s.fleet.now_ms()), last_state: String::new() };
    Ok(Sse::new(stream(s, feed, permit, closing)).keep_alive(KeepAlive::default()))
}

/// Where a robot's stream starts.
#[derive(Debug, serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct StreamQuery {
    /// Send samples after this Unix ms (the newest one a page already has); default now.
    #[param(minimum = 0, maximum = 4_102_444_800_000_i64)]
    pub after_ms: Option<i64>,
}
