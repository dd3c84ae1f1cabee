//! `fleet-server serve`: the database, the ingest and the HTTP server together, with a graceful stop
//! that flushes the ingest queue before the database closes.

use crate::bus::{Bus, Reload};
use crate::db::retention::{Retention, Writes};
use crate::db::{Db, DbError};
use crate::http::{self, AppState};
use crate::ingest::{Ingest, IngestError, IngestOptions};
use crate::service::Fleet;
use session::{BusError, ZenohOptions};
use std::net::SocketAddr;
use std::sync::Arc;
use tokio::sync::oneshot;

/// How to run the server.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    pub db_url: String,
    /// Bearer tokens.
    pub tokens: std::sync::Arc<crate::auth::Tokens>,
    /// Reads without a token.
    pub public_read: bool,
    pub http: SocketAddr,
    pub zenoh: ZenohOptions,
    pub ingest: IngestOptions,
    /// Mark the login cookie `Secure`.
    pub secure_cookie: bool,
    /// Allow Zenoh listeners without mutual TLS off loopback (anyone who reaches them is trusted).
    pub insecure: bool,
    /// Open connections and timeouts of the HTTP listener.
    pub http_limits: http::HttpLimits,
    /// What is kept of the raw rows; pruned in the background every [`PRUNE_EVERY`].
    pub retention: Retention,
    /// Which robots `/metrics` gives series of their own.
    pub metrics: http::ops::MetricsScope,
}

/// How often the background pruning runs (and once at start).
pub const PRUNE_EVERY: std::time::Duration = std::time::Duration::from_secs(3600);

/// A server that could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error(transparent)]
    Db(#[from] DbError),
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    Ingest(#[from] IngestError),
    #[error("the database failed its integrity check: {0}")]
    Corrupt(String),
    #[error("{0}")]
    Retention(String),
    #[error("cannot listen on {addr}: {source}")]
    Http { addr: SocketAddr, source: std::io::Error },
    #[error(
        "refusing to listen without mutual TLS on {}: anyone who reaches it could publish as any robot; \
         listen on loopback, use the fleet's configuration (fleet-server pki init: TLS that requires \
         client certificates, and access control), or give --insecure",
        .0.join(", ")
    )]
    Insecure(Vec<String>),
}

/// A running server.
#[derive(Debug)]
pub struct Running {
    pub db: Db,
    pub http_addr: SocketAddr,
    /// The service layer (what HTTP calls), for tests and the demo.
    pub fleet: Fleet,
    bus: Arc<tokio::sync::Mutex<Bus>>,
    ingest: Ingest,
    /// The live streams, ended first on a stop (a graceful stop would wait on them).
    streams: Arc<http::live::Streams>,
    http_stop: oneshot::Sender<()>,
    http_task: tokio::task::JoinHandle<()>,
    reconciler: tokio::task::JoinHandle<()>,
    token_watch: tokio::task::JoinHandle<()>,
    bus_watch: tokio::task::JoinHandle<()>,
    pruner: tokio::task::JoinHandle<()>,
}

/// Starts everything; returns once the ingest is subscribed and the HTTP port is bound.
pub async fn start(opts: &ServeOptions) -> Result<Running, ServeError> {
    // Checked before anything is opened: a refused configuration creates no file, opens no port.
    let open = Bus::open_listeners_for(&opts.zenoh)?;
    if !open.is_empty() {
        if !opts.insecure {
            return Err(ServeError::Insecure(open));
        }
        tracing::warn!(listeners = ?open, "--insecure: zenoh listens without mutual TLS off loopback; anyone who reaches it is trusted");
    }
    opts.retention.check(opts.ingest.window.max_behind).map_err(ServeError::Retention)?;
    let db = Db::open(&opts.db_url).await?;
    // The full scan runs here, once: `/readyz` stays cheap.
    let checked = std::time::Instant::now();
    let integrity = db.integrity_check().await?;
    if integrity != "ok" {
        return Err(ServeError::Corrupt(integrity));
    }
    tracing::info!(ms = checked.elapsed().as_millis() as u64, "database integrity check passed");
    let mut bus = Bus::open(&opts.zenoh).await?;
    let (ingest, sink) = Ingest::start(db.clone(), opts.ingest.clone()).await?;
    ingest.stats().bus_loaded(ingest.stats().now_ms(), false, open);
    // The robots that will be back: their keys are declared before their samples arrive.
    bus.know_robots_in(&db).await?;
    bus.subscribe(sink).await?;
    let listener = tokio::net::TcpListener::bind(opts.http)
        .await
        .map_err(|source| ServeError::Http { addr: opts.http, source })?;
    let http_addr = listener.local_addr().map_err(|source| ServeError::Http { addr: opts.http, source })?;
    // One clock for the whole server: the ingest's and the service's are the same.
    let fleet = Fleet::new(db.clone(), Arc::new(bus.link()), opts.ingest.clock.clone());
    let watched = http::watched::Watched {
        db_file: crate::db::path_of(&opts.db_url).ok().filter(|p| !p.as_os_str().is_empty() && p != ":memory:"),
        max_db_bytes: opts.ingest.max_db_bytes,
        zenoh_file: opts.zenoh.config_file.clone(),
    };
    let web = http::WebSettings {
        secure_cookie: opts.secure_cookie,
        metrics: opts.metrics,
        watched: Arc::new(watched),
        ..Default::default()
    };
    let streams = web.streams.clone();
    let app = http::app(AppState {
        stats: ingest.stats(),
        fleet: fleet.clone(),
        tokens: opts.tokens.clone(),
        public_read: opts.public_read,
        web,
    });
    let reconciler = tokio::spawn(fleet.clone().reconcile());
    let token_watch = tokio::spawn(opts.tokens.clone().watch());
    let bus = Arc::new(tokio::sync::Mutex::new(bus));
    let bus_watch = tokio::spawn(watch_zenoh_config(bus.clone(), ingest.stats(), opts.insecure));
    let pruner =
        tokio::spawn(prune_every(db.clone(), ingest.prune_writes(), opts.ingest.clock.clone(), opts.retention));
    let (http_stop, stopped) = oneshot::channel::<()>();
    tracing::info!(
        max_connections = opts.http_limits.max_connections,
        header_read_timeout_s = opts.http_limits.header_read_timeout.as_secs_f64(),
        "http limits"
    );
    let http_task = tokio::spawn(http::serve(listener, app, opts.http_limits, async {
        let _ = stopped.await;
    }));
    tracing::info!(%http_addr, db = %opts.db_url, "fleet-server serving");
    Ok(Running {
        db,
        http_addr,
        fleet,
        bus,
        ingest,
        streams,
        http_stop,
        http_task,
        reconciler,
        token_watch,
        bus_watch,
        pruner,
    })
}

impl Running {
    /// The ingest counters.
    pub fn stats(&self) -> std::sync::Arc<crate::ingest::Stats> {
        self.ingest.stats()
    }

    /// Stops taking requests and messages, writes what is queued, closes the database.
    pub async fn stop(self) {
        self.streams.close();
        let _ = self.http_stop.send(());
        let _ = self.http_task.await;
        self.reconciler.abort();
        self.token_watch.abort();
        self.bus_watch.abort();
        // A pass in progress finishes its current transaction (it runs on a blocking thread).
        self.pruner.abort();
        // Unsubscribing drops the bus's sinks, so the ingest's queue closes once it is written.
        self.bus.lock().await.close().await;
        self.ingest.shutdown().await;
        self.db.close().await;
        tracing::info!("fleet-server stopped");
    }
}

/// Reopens the Zenoh session whenever its configuration file changes (checked every
/// [`crate::auth::RELOAD_EVERY`]) or on SIGHUP: enrolling or revoking a robot rewrites the
/// server's file, and this is how it takes effect without a restart. A file that is refused, or
/// that would open a listener without mutual TLS off loopback when `--insecure` was not given, leaves the
/// configuration in force, and the error shows on `/api/v1/ingest`.
async fn watch_zenoh_config(bus: Arc<tokio::sync::Mutex<Bus>>, stats: Arc<crate::ingest::Stats>, insecure: bool) {
    let mut looks = crate::reload::Looks::new();
    loop {
        let force = looks.next().await;
        let started = std::time::Instant::now();
        let mut bus = bus.lock().await;
        match bus.reload(force, insecure).await {
            Ok(Reload::Unchanged) => {}
            Ok(Reload::Reopened) => {
                let open = bus.open_listeners();
                stats.bus_loaded(stats.now_ms(), true, open);
                tracing::info!(
                    ms = started.elapsed().as_millis() as u64,
                    "zenoh configuration reloaded: session reopened"
                );
            }
            Err(e) => {
                tracing::error!(error = %e, "zenoh configuration not reloaded: the one in force stays");
                stats.bus_reload_failed(e.to_string());
            }
        }
    }
}

/// Prunes what `retention` no longer keeps, at start and every [`PRUNE_EVERY`], by the server's
/// clock, through the ingest's writer (`writes`). A failed pass is logged and tried again at the next.
async fn prune_every(db: Db, writes: Writes, clock: Arc<dyn crate::clock::Clock>, retention: Retention) {
    let mut tick = tokio::time::interval(PRUNE_EVERY);
    loop {
        tick.tick().await;
        let (path, writes, now) = (db.path().to_owned(), writes.clone(), clock.now_ms());
        match tokio::task::spawn_blocking(move || crate::db::retention::prune(&path, writes, now, &retention)).await {
            Ok(Ok(p)) => tracing::info!(
                telemetry = p.telemetry,
                probes = p.probes,
                events = p.events,
                presence = p.presence,
                set_aside = p.set_aside,
                transactions = p.transactions,
                longest_transaction_ms = p.longest_transaction_ms,
                seconds = p.seconds,
                "pruned what retention no longer keeps"
            ),
            Ok(Err(e)) => tracing::error!(error = %e, "pruning failed; trying again in an hour"),
            Err(e) => tracing::error!(error = %e, "pruning task failed"),
        }
    }
}

/// Resolves on SIGINT or SIGTERM.
pub async fn signal() {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = async {
            match term.as_mut() {
                Some(t) => { t.recv().await; }
                None => std::future::pending::<()>().await,
            }
        } => {}
    }
}
