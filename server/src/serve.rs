//! `fleet-server serve`: the database, the ingest and the HTTP server together, with a graceful stop
//! that flushes the ingest queue before the database closes.

use crate::db::{Db, DbError};
use crate::http::{self, AppState};
use crate::ingest::{Ingest, IngestError, IngestOptions};
use proto::zenoh_options::{BusError, ZenohOptions};
use std::net::SocketAddr;
use tokio::sync::oneshot;
use zenoh::Session;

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
}

/// A server that could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error(transparent)]
    Db(#[from] DbError),
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    Ingest(#[from] IngestError),
    #[error("cannot listen on {addr}: {source}")]
    Http { addr: SocketAddr, source: std::io::Error },
}

/// A running server.
#[derive(Debug)]
pub struct Running {
    pub db: Db,
    pub session: Session,
    pub http_addr: SocketAddr,
    ingest: Ingest,
    http_stop: oneshot::Sender<()>,
    http_task: tokio::task::JoinHandle<()>,
    reconciler: tokio::task::JoinHandle<()>,
}

/// Starts everything; returns once the ingest is subscribed and the HTTP port is bound.
pub async fn start(opts: &ServeOptions) -> Result<Running, ServeError> {
    let db = Db::open(&opts.db_url).await?;
    let session = opts.zenoh.open().await?;
    if !opts.zenoh.connect.is_empty() {
        wait_for_a_peer(&session).await;
    }
    let ingest = Ingest::start(&session, db.clone(), opts.ingest.clone()).await?;
    let listener = tokio::net::TcpListener::bind(opts.http)
        .await
        .map_err(|source| ServeError::Http { addr: opts.http, source })?;
    let http_addr = listener.local_addr().map_err(|source| ServeError::Http { addr: opts.http, source })?;
    let app = http::app(AppState {
        db: db.clone(),
        stats: ingest.stats(),
        session: session.clone(),
        tokens: opts.tokens.clone(),
        public_read: opts.public_read,
    });
    let reconciler = tokio::spawn(crate::push::reconcile(db.clone(), session.clone()));
    let (http_stop, stopped) = oneshot::channel::<()>();
    let http_task = tokio::spawn(async move {
        let serve = axum::serve(listener, app).with_graceful_shutdown(async {
            let _ = stopped.await;
        });
        if let Err(e) = serve.await {
            tracing::error!(error = %e, "http server stopped");
        }
    });
    tracing::info!(%http_addr, db = %opts.db_url, "fleet-server serving");
    Ok(Running { db, session, http_addr, ingest, http_stop, http_task, reconciler })
}

impl Running {
    /// The ingest counters.
    pub fn stats(&self) -> std::sync::Arc<crate::ingest::Stats> {
        self.ingest.stats()
    }

    /// Stops taking requests and messages, writes what is queued, closes the database.
    pub async fn stop(self) {
        let _ = self.http_stop.send(());
        let _ = self.http_task.await;
        self.reconciler.abort();
        self.ingest.shutdown().await;
        if let Err(e) = self.session.close().await {
            tracing::warn!(error = %e, "closing the zenoh session");
        }
        self.db.close().await;
        tracing::info!("fleet-server stopped");
    }
}

/// How long the server waits for the endpoints it connects to before subscribing.
const PEER_WAIT: std::time::Duration = std::time::Duration::from_secs(5);

/// Waits (bounded) until the session is connected to a peer or router: the subscribers' history
/// query at declaration asks whoever is connected then, so declaring before the connection is up
/// would miss what the robots cached while the server was down. Robots that connect later are
/// found by late-publisher detection anyway.
async fn wait_for_a_peer(session: &Session) {
    let deadline = tokio::time::Instant::now() + PEER_WAIT;
    loop {
        let peers = session.info().peers_zid().await.count() + session.info().routers_zid().await.count();
        if peers > 0 {
            return;
        }
        if tokio::time::Instant::now() >= deadline {
            tracing::warn!(wait = ?PEER_WAIT, "no zenoh peer reached yet; subscribing anyway");
            return;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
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
