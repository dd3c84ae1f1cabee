//! Server push for the live pages (Server-Sent Events): the fleet overview, and one robot's new
//! samples, state and controller events, read from the database once a second. Every message is a
//! view of the stored rows, as the REST answers are; a heartbeat each second lets a page tell a
//! stale connection from a quiet robot. Streams end when the server stops, so a graceful stop
//! never waits on them.
//!
//! Streams are shared fairly: [`MAX_STREAMS`] at once, at most [`PER_HOLDER`] per token (or per
//! address, read without one), and the last [`OPERATOR_RESERVE`] for operators, so no viewer or
//! anonymous reader can hold them all. A stream whose token is revoked ends as soon as the server
//! takes the revocation; a client that reads slower than it is sent is dropped after
//! [`SLOW_CLIENT`], never buffered for.

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extract::Reader;
use crate::service::fleet_page::FleetQuery;
use crate::service::robots::Followed;
use axum::extract::{Path, State};
use axum::response::sse::{Event, KeepAlive, Sse};
use futures::Stream;
use std::collections::HashMap;
use std::convert::Infallible;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{OwnedSemaphorePermit, Semaphore, watch};

/// Most live streams open at once (each reads the database once a second).
pub const MAX_STREAMS: usize = 64;
/// Most streams one token, or one address without a token, holds open (a person's tabs).
pub const PER_HOLDER: usize = 8;
/// Streams only an operator may open: the last ones when viewers hold the rest.
pub const OPERATOR_RESERVE: usize = 16;
/// How long a message may wait for a client that is not reading before the stream is dropped.
pub const SLOW_CLIENT: Duration = Duration::from_secs(5);
/// Messages queued per stream ahead of the client.
const QUEUED: usize = 4;
/// How often a stream reads and sends.
pub const TICK: Duration = Duration::from_secs(1);
/// Most samples or events one message carries (a robot that floods waits for the next tick).
const BATCH: i64 = 500;
/// A stream ends after this long; the browser reconnects by itself (no connection held forever).
const LIFETIME: Duration = Duration::from_secs(600);

/// Who holds a stream, for [`PER_HOLDER`].
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
enum Holder {
    Token(String),
    Address(Option<std::net::IpAddr>),
}

/// The open streams: their permits, who holds them, and the signal that ends them all.
#[derive(Debug)]
pub struct Streams {
    permits: Arc<Semaphore>,
    held: Arc<Mutex<HashMap<Holder, usize>>>,
    closing: watch::Sender<bool>,
}

impl Default for Streams {
    fn default() -> Self {
        Streams {
            permits: Arc::new(Semaphore::new(MAX_STREAMS)),
            held: Arc::default(),
            closing: watch::channel(false).0,
        }
    }
}

/// One open stream's share: its permit and its holder's count, both given back when it ends.
#[derive(Debug)]
struct Lease {
    _permit: OwnedSemaphorePermit,
    holder: Holder,
    held: Arc<Mutex<HashMap<Holder, usize>>>,
}

impl Drop for Lease {
    fn drop(&mut self) {
        let mut held = self.held.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(n) = held.get_mut(&self.holder) {
            *n -= 1;
            if *n == 0 {
                held.remove(&self.holder);
            }
        }
    }
}

impl Streams {
    /// Ends every open stream (the server is stopping) and refuses new ones.
    pub fn close(&self) {
        let _ = self.closing.send(true);
        self.permits.close();
    }

    /// Streams open now.
    pub fn in_use(&self) -> usize {
        MAX_STREAMS - self.permits.available_permits()
    }

    fn open(&self, who: &StreamReader) -> Result<(Lease, watch::Receiver<bool>), ApiError> {
        let holder = match &who.principal {
            Some(p) => Holder::Token(p.name.clone()),
            None => Holder::Address(who.address),
        };
        let mut held = self.held.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let mine = held.get(&holder).copied().unwrap_or(0);
        if mine >= PER_HOLDER {
            return Err(ApiError::Unavailable(format!(
                "you hold {PER_HOLDER} live streams already; close one (another tab) first"
            )));
        }
        let operator = who.principal.as_ref().is_some_and(|p| p.role == crate::auth::Role::Operator);
        let free = self.permits.available_permits();
        if !operator && free <= OPERATOR_RESERVE {
            return Err(ApiError::Unavailable(format!(
                "{} live streams are open; the last {OPERATOR_RESERVE} are kept for operators; try again later",
                MAX_STREAMS - free
            )));
        }
        let permit = self
            .permits
            .clone()
            .try_acquire_owned()
            .map_err(|_| ApiError::Unavailable(format!("{MAX_STREAMS} live streams are open; try again later")))?;
        *held.entry(holder.clone()).or_default() += 1;
        Ok((Lease { _permit: permit, holder, held: self.held.clone() }, self.closing.subscribe()))
    }
}

/// Who opens a stream: a reader as [`Reader`] admits it, with the token it came with (checked
/// again whenever the tokens change) and its address (the holder of an anonymous stream).
#[derive(Debug)]
pub struct StreamReader {
    principal: Option<crate::auth::Principal>,
    token: Option<String>,
    address: Option<std::net::IpAddr>,
}

impl axum::extract::FromRequestParts<AppState> for StreamReader {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut axum::http::request::Parts, s: &AppState) -> Result<Self, ApiError> {
        let Reader(principal) = Reader::from_request_parts(parts, s).await?;
        let token = principal.as_ref().and_then(|_| super::extract::token_of(parts));
        let address = parts.extensions.get::<axum::extract::ConnectInfo<std::net::SocketAddr>>().map(|c| c.0.ip());
        Ok(StreamReader { principal, token, address })
    }
}

impl StreamReader {
    /// Whether the token this stream was opened with still names the same holder and role.
    fn still_admitted(&self, s: &AppState) -> bool {
        match (&self.token, &self.principal) {
            (Some(t), Some(p)) => s.tokens.verify(t).is_some_and(|now| now == *p),
            _ => true,
        }
    }
}

fn json_event(name: &str, value: &impl serde::Serialize) -> Event {
    Event::default().event(name).data(serde_json::to_string(value).unwrap_or_else(|_| "null".into()))
}

fn heartbeat(now_ms: i64) -> Event {
    Event::default().event(HEARTBEAT).data(now_ms.to_string())
}

const HEARTBEAT: &str = "heartbeat";
const FAILURE: &str = "failure";
/// What a stream sends when a tick could not read the database (the stream goes on).
const FAILURE_TEXT: &str = "the server could not read the database";

/// The events of the stream at `path` (as the OpenAPI document names it), for the document: a
/// stream's events are named once, here and where they are sent (the CI's fuzzer reads each event
/// it receives against these schemas).
pub fn events_of(path: &str) -> Option<Vec<super::openapi::StreamEvent>> {
    use super::openapi::{StreamEvent, array_of, schema_ref};
    let unix_ms = utoipa::openapi::schema::ObjectBuilder::new()
        .schema_type(utoipa::openapi::schema::Type::Integer)
        .format(Some(utoipa::openapi::SchemaFormat::KnownFormat(utoipa::openapi::KnownFormat::Int64)))
        .minimum(Some(0))
        .into();
    let common = [
        StreamEvent { name: HEARTBEAT, description: "every second: the server's clock, Unix ms", data: Some(unix_ms) },
        StreamEvent {
            name: FAILURE,
            description: "a tick could not read the database (plain text); the stream goes on",
            data: None,
        },
    ];
    let own = match path {
        "/api/v1/stream/fleet" => vec![
            StreamEvent {
                name: FLEET,
                description: "first: the page of the fleet, as the fleet page shows it",
                data: Some(schema_ref("FleetPageView")),
            },
            StreamEvent {
                name: FLEET_CHANGES,
                description: "what changed since the last message",
                data: Some(schema_ref("FleetChanges")),
            },
        ],
        "/api/v1/robots/{id}/stream" => vec![
            StreamEvent { name: TELEMETRY, description: "new samples, one point each", data: Some(array_of("Point")) },
            StreamEvent {
                name: STATE,
                description: "the robot as `GET /robots/{id}` shows it, when it changed",
                data: Some(schema_ref("RobotView")),
            },
            StreamEvent { name: EVENTS, description: "new controller events", data: Some(array_of("EventView")) },
        ],
        _ => return None,
    };
    Some(own.into_iter().chain(common).collect())
}

const FLEET: &str = "fleet";
const FLEET_CHANGES: &str = "fleet_changes";
const TELEMETRY: &str = "telemetry";
const STATE: &str = "state";
const EVENTS: &str = "events";

/// What one stream sends per tick, given its own cursor.
trait Feed: Send + 'static {
    fn next(&mut self, s: &AppState) -> impl Future<Output = Result<Vec<Event>, ApiError>> + Send;
}

/// Ticks `feed` once a second until the server stops, the stream's lifetime ends, its token is
/// revoked, or its client stops reading.
fn stream(
    s: AppState,
    mut feed: impl Feed,
    who: StreamReader,
    lease: Lease,
    mut closing: watch::Receiver<bool>,
) -> impl Stream<Item = Result<Event, Infallible>> {
    let mut tokens_changed = s.tokens.changes();
    async_stream(move |tx| async move {
        let _lease = lease;
        let end = tokio::time::Instant::now() + LIFETIME;
        let mut tick = tokio::time::interval(TICK);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                _ = tick.tick() => {}
                _ = closing.wait_for(|c| *c) => return,
                _ = tokio::time::sleep_until(end) => return,
                changed = tokens_changed.changed() => {
                    if changed.is_err() || !who.still_admitted(&s) {
                        tracing::info!(who = ?who.principal.as_ref().map(|p| &p.name), "live stream ended: its token was revoked");
                        return;
                    }
                    continue;
                }
            }
            let events = match feed.next(&s).await {
                Ok(events) => events,
                Err(e) => {
                    tracing::warn!(error = ?e, "live stream read failed");
                    vec![Event::default().event(FAILURE).data(FAILURE_TEXT)]
                }
            };
            for e in events.into_iter().chain(std::iter::once(heartbeat(s.fleet.now_ms()))) {
                match tx.send_timeout(Ok(e), SLOW_CLIENT).await {
                    Ok(()) => {}
                    Err(tokio::sync::mpsc::error::SendTimeoutError::Timeout(_)) => {
                        tracing::warn!(who = ?who.principal.as_ref().map(|p| &p.name), address = ?who.address, "live stream dropped: its client reads slower than it is sent");
                        return;
                    }
                    Err(tokio::sync::mpsc::error::SendTimeoutError::Closed(_)) => return,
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
    let (tx, rx) = tokio::sync::mpsc::channel(QUEUED);
    tokio::spawn(body(tx));
    futures::stream::unfold(rx, |mut rx| async move { rx.recv().await.map(|e| (e, rx)) })
}

/// A page of the fleet (its query as the fleet page's): whole first, then what changed (a hash of
/// each robot's view is what a stream remembers, not the views).
#[derive(Default)]
struct FleetFeed {
    query: FleetQuery,
    sent: Option<(u64, HashMap<String, u64>, Vec<String>)>,
}

fn hash_of(json: &str) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    json.hash(&mut h);
    h.finish()
}

/// What changed in the page since the last message: the fleet's totals and attention, what the
/// query matches, the robots whose view changed (or that came onto the page), the ids that left
/// it, and the page's order when it moved.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct FleetChanges<'a> {
    totals: &'a crate::service::robots::FleetTotals,
    attention: &'a crate::service::fleet_page::AttentionCounts,
    matched: usize,
    page: u32,
    pages: u32,
    changed: Vec<&'a crate::service::robots::RobotView>,
    removed: Vec<String>,
    /// The page's robots in order, when it is not the order sent before.
    #[serde(skip_serializing_if = "Option::is_none")]
    order: Option<Vec<String>>,
}

impl Feed for FleetFeed {
    async fn next(&mut self, s: &AppState) -> Result<Vec<Event>, ApiError> {
        let view = s.fleet.fleet_page(&self.query).await?;
        let summary = (&view.totals, &view.attention, view.matched, view.page, view.pages);
        let totals = hash_of(&serde_json::to_string(&summary).unwrap_or_default());
        let robots: Vec<(u64, &crate::service::robots::RobotView)> =
            view.robots.iter().map(|r| (hash_of(&serde_json::to_string(r).unwrap_or_default()), r)).collect();
        let hashes: HashMap<String, u64> = robots.iter().map(|(h, r)| (r.id.clone(), *h)).collect();
        let order: Vec<String> = view.robots.iter().map(|r| r.id.clone()).collect();
        let event = match &self.sent {
            None => json_event(FLEET, &view),
            Some((sent_totals, sent, sent_order)) => {
                let changed: Vec<_> =
                    robots.iter().filter(|(h, r)| sent.get(&r.id) != Some(h)).map(|(_, r)| *r).collect();
                let removed: Vec<String> = sent.keys().filter(|id| !hashes.contains_key(*id)).cloned().collect();
                let moved = *sent_order != order;
                if changed.is_empty() && removed.is_empty() && !moved && *sent_totals == totals {
                    return Ok(vec![]);
                }
                let changes = FleetChanges {
                    totals: &view.totals,
                    attention: &view.attention,
                    matched: view.matched,
                    page: view.page,
                    pages: view.pages,
                    changed,
                    removed,
                    order: moved.then(|| order.clone()),
                };
                json_event(FLEET_CHANGES, &changes)
            }
        };
        self.sent = Some((totals, hashes, order));
        Ok(vec![event])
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
            out.push(json_event(TELEMETRY, &points));
        }
        let json = serde_json::to_string(&s.fleet.robot(&self.robot.name).await?).unwrap_or_default();
        if json != self.last_state {
            self.last_state = json.clone();
            out.push(Event::default().event(STATE).data(json));
        }
        let events = s.fleet.events_after(&mut self.robot, BATCH).await?;
        if !events.is_empty() {
            out.push(json_event(EVENTS, &events));
        }
        Ok(out)
    }
}

/// A page of the fleet as it changes (the fleet page's query: filter, order, page; default the
/// first 50 robots, those needing attention first): first `event: fleet` (the fleet's totals
/// and attention, what the query matched and the page's robots, each as `GET /robots` shows
/// it), then `event: fleet_changes` when something changed (the totals and attention, the
/// robots whose view changed or that came onto the page, the ids that left it, the page's order
/// when it moved), and a `heartbeat` each second.
#[utoipa::path(get, path = "/stream/fleet", operation_id = "stream_fleet", tag = "fleet", params(FleetQuery), responses(
    (status = 200, description = "Server-Sent Events: `fleet` (`{totals, attention, matched, page, pages, per_page, robots}`, each robot as `GET /robots` shows it) first, then `fleet_changes` (`{totals, attention, matched, page, pages, changed, removed, order?}`) when something changed, `heartbeat` every second, `failure` (text) when a tick could not read the database; the stream ends after ten minutes, when the server stops or the token is revoked (reconnect)", content_type = "text/event-stream"),
    (status = 401, body = ErrorBody), (status = 422, body = ErrorBody),
    (status = 503, body = ErrorBody, description = "too many live streams are open, or this token holds its share; the body says which")))]
pub async fn fleet_stream(
    State(s): State<AppState>,
    who: StreamReader,
    super::extract::ApiQuery(query): super::extract::ApiQuery<FleetQuery>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    query.check()?;
    let (lease, closing) = s.web.streams.open(&who)?;
    let feed = FleetFeed { query, sent: None };
    Ok(Sse::new(stream(s, feed, who, lease, closing)).keep_alive(KeepAlive::default()))
}

/// One robot live: `telemetry` (its samples after `after_ms`, default now, as
/// `GET /robots/{id}/telemetry` points of one sample each), `state` (as `GET /robots/{id}`) when
/// it changes, `events` (new controller events), and a `heartbeat` each second.
#[utoipa::path(get, path = "/robots/{id}/stream", operation_id = "stream_robot", tag = "fleet", params(("id" = String, Path), StreamQuery), responses(
    (status = 200, description = "Server-Sent Events: `telemetry`, `state`, `events`, `heartbeat` every second, `failure` (text) when a tick could not read the database; the stream ends after ten minutes, when the server stops or the token is revoked (reconnect with `after_ms` the newest sample's time)", content_type = "text/event-stream"),
    (status = 401, body = ErrorBody), (status = 404, body = ErrorBody),
    (status = 503, body = ErrorBody, description = "too many live streams are open, or this token holds its share; the body says which")))]
pub async fn robot_stream(
    State(s): State<AppState>,
    who: StreamReader,
    Path(id): Path<String>,
    super::extract::ApiQuery(q): super::extract::ApiQuery<StreamQuery>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    crate::service::bounds::Check::default().time("after_ms", q.after_ms).done()?;
    let robot = s.fleet.follow(&id).await?;
    let (lease, closing) = s.web.streams.open(&who)?;
    let feed = RobotFeed { robot, after_ms: q.after_ms.unwrap_or_else(|| s.fleet.now_ms()), last_state: String::new() };
    Ok(Sse::new(stream(s, feed, who, lease, closing)).keep_alive(KeepAlive::default()))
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
