//! The HTTP listener: hyper's HTTP/1 connections under the limits a reverse proxy would set, so
//! that no client, signed in or not, can hold the server's file descriptors or its accept loop.
//!
//! - **A cap on open connections**, sized from the process's file limit ([`HttpLimits::for_fd_limit`]).
//!   At the cap a new connection is taken by closing the longest-open connection that has no
//!   request in flight (an idle keep-alive, or a client still sending its request head), so a
//!   thousand idle clients cannot keep `/healthz` out; when every connection is busy, new ones
//!   wait in the kernel's backlog.
//! - **A header-read timeout**: hyper's timer starts whenever a connection waits for a request
//!   head, on a new connection and between keep-alive requests alike, so it is also the idle
//!   keep-alive timeout.
//! - The request timeout is the router's ([`super::REQUEST_TIMEOUT`]).
//!
//! A connection is busy from the moment its request reaches the router until its response body
//! ends (a live stream is busy as long as it streams; the stream caps bound those).

use axum::Router;
use axum::body::Body;
use axum::extract::ConnectInfo;
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use std::collections::BTreeMap;
use std::pin::Pin;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::sync::{Notify, watch};
use tower::ServiceExt as _;

/// How many connections and for how long.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HttpLimits {
    /// Connections open at once.
    pub max_connections: usize,
    /// Longest a connection may take to send a request head, or stay idle between requests.
    pub header_read_timeout: Duration,
}

/// Connections at most, whatever the file limit: each holds hyper's buffers.
pub const MAX_CONNECTIONS: usize = 4096;
/// The header-read (and keep-alive idle) timeout unless told.
pub const HEADER_READ_TIMEOUT: Duration = Duration::from_secs(10);

impl HttpLimits {
    /// Half the descriptors `fd_limit` allows (the rest are the database's, Zenoh's sessions' and
    /// the files'), at most [`MAX_CONNECTIONS`], at least 16.
    pub fn for_fd_limit(fd_limit: u64) -> Self {
        let half = usize::try_from(fd_limit / 2).unwrap_or(usize::MAX);
        Self { max_connections: half.clamp(16, MAX_CONNECTIONS), header_read_timeout: HEADER_READ_TIMEOUT }
    }
}

impl Default for HttpLimits {
    fn default() -> Self {
        Self { max_connections: 1024, header_read_timeout: HEADER_READ_TIMEOUT }
    }
}

/// Raises the soft limit on open files to the hard one (a service's soft limit is often 1024
/// while its hard one is far higher) and returns the limit in force.
pub fn raise_fd_limit() -> std::io::Result<u64> {
    rlimit::increase_nofile_limit(u64::MAX)
}

/// The open connections, oldest first.
#[derive(Debug, Default)]
struct Connections {
    open: Mutex<BTreeMap<u64, Open>>,
    /// Signalled when a connection ends or becomes idle: room, or something to evict.
    changed: Notify,
}

#[derive(Debug)]
struct Open {
    busy: Arc<AtomicUsize>,
    evict: Arc<Notify>,
}

impl Connections {
    fn len(&self) -> usize {
        self.open.lock().map(|o| o.len()).unwrap_or_default()
    }

    /// Closes the longest-open connection with nothing in flight; false if every one is busy.
    fn evict_oldest_idle(&self) -> bool {
        let Ok(mut open) = self.open.lock() else { return false };
        let Some(id) = open.iter().find(|(_, c)| c.busy.load(Ordering::Acquire) == 0).map(|(id, _)| *id) else {
            return false;
        };
        // Out of the count at once: its socket closes as soon as its task wakes.
        if let Some(c) = open.remove(&id) {
            c.evict.notify_one();
        }
        true
    }

    fn has_idle(&self) -> bool {
        self.open.lock().is_ok_and(|o| o.values().any(|c| c.busy.load(Ordering::Acquire) == 0))
    }

    fn insert(&self, id: u64, open: Open) {
        if let Ok(mut o) = self.open.lock() {
            o.insert(id, open);
        }
    }

    fn remove(&self, id: u64) {
        if let Ok(mut o) = self.open.lock() {
            o.remove(&id);
        }
        self.changed.notify_waiters();
    }
}

/// Counts a request in flight on its connection until its response body is dropped.
#[derive(Debug)]
struct InFlight {
    busy: Arc<AtomicUsize>,
    connections: Arc<Connections>,
}

impl InFlight {
    fn enter(busy: &Arc<AtomicUsize>, connections: &Arc<Connections>) -> Self {
        busy.fetch_add(1, Ordering::AcqRel);
        Self { busy: busy.clone(), connections: connections.clone() }
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        if self.busy.fetch_sub(1, Ordering::AcqRel) == 1 {
            self.connections.changed.notify_waiters();
        }
    }
}

/// A response body that keeps its request counted in flight while it is sent.
struct Counted {
    body: Body,
    _in_flight: InFlight,
}

impl http_body::Body for Counted {
    type Data = axum::body::Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<http_body::Frame<Self::Data>, Self::Error>>> {
        Pin::new(&mut self.body).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.body.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.body.size_hint()
    }
}

/// Serves `app` on `listener` under `limits` until `shutdown` resolves, then lets the requests
/// under way finish (for [`super::REQUEST_TIMEOUT`] at most).
pub async fn serve(
    listener: tokio::net::TcpListener,
    app: Router,
    limits: HttpLimits,
    shutdown: impl Future<Output = ()> + Send + 'static,
) {
    let connections = Arc::new(Connections::default());
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut shutdown = std::pin::pin!(shutdown);
    let mut next_id = 0u64;
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder.timer(TokioTimer::new()).header_read_timeout(limits.header_read_timeout).keep_alive(true);
    loop {
        // At the cap with every connection busy, nothing is accepted: new ones wait in the backlog.
        let stopped = loop {
            let changed = connections.changed.notified();
            let mut changed = std::pin::pin!(changed);
            changed.as_mut().enable();
            if connections.len() < limits.max_connections || connections.has_idle() {
                break false;
            }
            tokio::select! {
                () = changed => {}
                () = &mut shutdown => break true,
            }
        };
        if stopped {
            return drain(stop_tx, connections).await;
        }
        let (stream, remote) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(a) => a,
                Err(e) => {
                    // Out of descriptors despite the cap (another part of the process holds them):
                    // free one, and do not spin.
                    tracing::warn!(error = %e, open = connections.len(), "http accept failed");
                    connections.evict_oldest_idle();
                    tokio::time::sleep(Duration::from_millis(20)).await;
                    continue;
                }
            },
            () = &mut shutdown => return drain(stop_tx, connections).await,
        };
        if connections.len() >= limits.max_connections && !connections.evict_oldest_idle() {
            // Every connection turned busy since the check: refuse this one rather than exceed the cap.
            drop(stream);
            continue;
        }
        let id = next_id;
        next_id += 1;
        let busy = Arc::new(AtomicUsize::new(0));
        let evict = Arc::new(Notify::new());
        connections.insert(id, Open { busy: busy.clone(), evict: evict.clone() });
        let router = app.clone();
        let counted_on = connections.clone();
        let service = hyper::service::service_fn(move |request: hyper::Request<Incoming>| {
            let in_flight = InFlight::enter(&busy, &counted_on);
            let mut request = request.map(Body::new);
            request.extensions_mut().insert(ConnectInfo(remote));
            let router = router.clone();
            async move {
                let response = router.oneshot(request).await.unwrap_or_else(|never| match never {});
                Ok::<_, std::convert::Infallible>(
                    response.map(|body| Body::new(Counted { body, _in_flight: in_flight })),
                )
            }
        });
        let connection = builder.serve_connection(TokioIo::new(stream), service);
        let mut stop = stop_rx.clone();
        let ended = connections.clone();
        tokio::spawn(async move {
            let mut connection = std::pin::pin!(connection);
            let mut stopping = *stop.borrow();
            if stopping {
                connection.as_mut().graceful_shutdown();
            }
            loop {
                tokio::select! {
                    result = connection.as_mut() => {
                        if let Err(e) = result {
                            tracing::debug!(%remote, error = %e, "http connection ended");
                        }
                        break;
                    }
                    () = evict.notified() => {
                        tracing::debug!(%remote, "idle http connection closed to make room");
                        break;
                    }
                    changed = stop.changed(), if !stopping => {
                        stopping = true;
                        if changed.is_ok() {
                            connection.as_mut().graceful_shutdown();
                        }
                    }
                }
            }
            ended.remove(id);
        });
    }
}

/// Tells every connection to finish what it is doing and close, and waits for them.
async fn drain(stop: watch::Sender<bool>, connections: Arc<Connections>) {
    let _ = stop.send(true);
    let deadline = tokio::time::Instant::now() + super::REQUEST_TIMEOUT;
    loop {
        let changed = connections.changed.notified();
        let mut changed = std::pin::pin!(changed);
        changed.as_mut().enable();
        if connections.len() == 0 {
            return;
        }
        if tokio::time::timeout_at(deadline, changed).await.is_err() {
            tracing::warn!(open = connections.len(), "http connections still open at the stop");
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cap_is_half_the_descriptors_within_bounds() {
        // (file limit, connections)
        let table = [(0, 16), (20, 16), (1024, 512), (65_536, MAX_CONNECTIONS), (u64::MAX, MAX_CONNECTIONS)];
        for (fds, cap) in table {
            assert_eq!(HttpLimits::for_fd_limit(fds).max_connections, cap, "{fds} descriptors");
        }
    }
}
