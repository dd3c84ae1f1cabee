//! All of the server's Zenoh: the session, the fleet subscriptions that feed the ingest, the
//! queries that ask robots for their info, and [`ZenohLink`], the [`FleetLink`] that pushes
//! configuration and surveys. Nothing else in the server names `zenoh`.

pub mod certificates;
pub mod load;
pub mod pace;
mod replay;
pub mod router;
pub mod routes;

use crate::ingest::{Kind, Sink};
use crate::service::{FleetLink, LinkError};
use futures::future::BoxFuture;
use proto::wire::{self, Command, CommandKind, CommandReply, ConfigProposal, ConfigReply, SCHEMA_VERSION};
use session::{BusError, ZenohMode, ZenohOptions, zerr};
use std::sync::{Arc, PoisonError, RwLock};
use std::time::Duration;
use zenoh::sample::SampleKind;
use zenoh::{Config, Session};
use zenoh_ext::{AdvancedSubscriberBuilderExt, RecoveryConfig};

/// How long a push or a survey command waits for the robot.
pub const QUERY_TIMEOUT: Duration = Duration::from_secs(5);
/// How long a query for robots' info waits for answers.
const INFO_QUERY_TIMEOUT: Duration = Duration::from_secs(5);
/// How long the server waits for the endpoints it connects to before subscribing.
const PEER_WAIT: Duration = Duration::from_secs(5);

/// The session in force: [`Bus::reload`] replaces it under the links that use it.
type SharedSession = Arc<RwLock<Session>>;

fn current(session: &SharedSession) -> Session {
    session.read().unwrap_or_else(PoisonError::into_inner).clone()
}

/// The server's Zenoh session and its subscriptions.
pub struct Bus {
    session: SharedSession,
    opts: ZenohOptions,
    /// The configuration the session in force was opened with, and the file's bytes it came from.
    config: Config,
    file_bytes: Option<Vec<u8>>,
    subscribers: Vec<Box<dyn std::any::Any + Send>>,
    /// What the subscriptions feed, kept to subscribe again after a reload.
    sink: Option<Sink>,
    /// Robots' keys to declare as the subscriptions are made ([`routes`]): the known robots'
    /// at first, then after a reload those the session before had declared.
    known_keys: Vec<String>,
    keys: Option<Arc<routes::DeclaredKeys>>,
}

impl std::fmt::Debug for Bus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bus").field("zid", &current(&self.session).zid()).finish()
    }
}

/// What a reload of the Zenoh configuration did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reload {
    /// The file is as it was: nothing done.
    Unchanged,
    /// The session was reopened with the file as it is now.
    Reopened,
}

impl Bus {
    /// Opens the session; when it connects somewhere, waits (bounded) for a peer first.
    ///
    /// The server is a Zenoh router unless the options or the file say otherwise: robots connect
    /// to it, and a router routes their samples from cached routes, where a peer recomputed each
    /// sample's route among a thousand robots' declarations (p99 commit 600-800 ms and closed
    /// transports against 18 ms; BENCHMARKS.md).
    pub async fn open(opts: &ZenohOptions) -> Result<Bus, BusError> {
        let opts = server_options(opts);
        let file_bytes = read_config_file(&opts)?;
        let config = opts.to_config()?;
        let session = open_config(&opts, config.clone()).await?;
        warn_of_tls_over_tcp(&config);
        Ok(Bus {
            session: Arc::new(RwLock::new(session)),
            opts,
            config,
            file_bytes,
            subscribers: Vec::new(),
            sink: None,
            known_keys: Vec::new(),
            keys: None,
        })
    }

    /// The listeners without mutual TLS off loopback that [`Bus::open`] would open with `opts`, to
    /// check before anything listens.
    pub fn open_listeners_for(opts: &ZenohOptions) -> Result<Vec<String>, BusError> {
        Ok(session::open_listeners(&server_options(opts).to_config()?))
    }

    /// The listeners without mutual TLS off loopback of the session in force.
    pub fn open_listeners(&self) -> Vec<String> {
        session::open_listeners(&self.config)
    }

    /// The endpoints the session in force listens on, as bound: a listener asked for on port 0
    /// has its port here, so a caller binds once and hands the address over (no free-port race).
    pub async fn locators(&self) -> Vec<String> {
        current(&self.session).info().locators().await.iter().map(ToString::to_string).collect()
    }

    /// The link that reaches robots through this session (and through the next, after a reload).
    pub fn link(&self) -> ZenohLink {
        ZenohLink { session: self.session.clone() }
    }

    /// Reopens the session when the Zenoh configuration file changed (`force`: even if not), so
    /// that its access control (the robots enrolled or revoked) and TLS files take effect without
    /// a restart: Zenoh reads them only when a session opens. The new file is checked whole
    /// first; if it is refused, or the session it describes cannot open, the session in force
    /// stays (or is opened again as it was) and the error says why. The robots' links drop and
    /// they connect again; what they published meanwhile comes back from their caches (replay).
    /// Unless `insecure`, a file that opens a listener without mutual TLS off loopback is refused.
    pub async fn reload(&mut self, force: bool, insecure: bool) -> Result<Reload, BusError> {
        // Without a file there is nothing to take: a SIGHUP (for the tokens) must not drop every
        // robot's link for nothing.
        if self.opts.config_file.is_none() {
            return Ok(Reload::Unchanged);
        }
        let file_bytes = read_config_file(&self.opts)?;
        if file_bytes == self.file_bytes && !force {
            return Ok(Reload::Unchanged);
        }
        let config = self.opts.to_config()?;
        let open = session::open_listeners(&config);
        if !open.is_empty() && !insecure {
            return Err(BusError::Config(format!(
                "the new file listens without mutual TLS on {} (give --insecure to allow it)",
                open.join(", ")
            )));
        }
        self.subscribers.clear();
        close(&current(&self.session)).await;
        let opened = match open_config(&self.opts, config.clone()).await {
            Ok(session) => Ok((session, config)),
            Err(refused) => match open_config(&self.opts, self.config.clone()).await {
                Ok(session) => Err((session, refused)),
                Err(again) => return Err(BusError::Config(format!("{refused}; and the previous one: {again}"))),
            },
        };
        let (session, outcome) = match opened {
            Ok((session, config)) => {
                warn_of_tls_over_tcp(&config);
                self.config = config;
                self.file_bytes = file_bytes;
                (session, Ok(Reload::Reopened))
            }
            Err((session, refused)) => (session, Err(refused)),
        };
        *self.session.write().unwrap_or_else(PoisonError::into_inner) = session;
        if let Some(sink) = self.sink.clone() {
            self.declare(sink).await?;
        }
        outcome
    }

    /// The robots `db` knows (with a stored boot, most recently seen first): their keys (at most
    /// [`routes::KNOWN_SHARE`]) are declared as soon as [`Bus::subscribe`] first subscribes,
    /// rather than at each one's first sample.
    pub async fn know_robots_in(&mut self, db: &crate::db::Db) -> Result<(), crate::db::DbError> {
        let robots = db.robot_names_by_recency(routes::KNOWN_SHARE).await?;
        let mut keys = routes::DeclaredKeys::of_robots(robots.iter().map(String::as_str));
        keys.truncate(routes::KNOWN_SHARE);
        self.known_keys = keys;
        Ok(())
    }

    /// Robots' keys declared on the session in force so far.
    pub fn declared_keys(&self) -> usize {
        self.keys.as_ref().map_or(0, |k| k.declared())
    }

    /// Whether the keys known when the session was subscribed, and those noted since, have all
    /// been tried (declared or failed).
    pub fn keys_settled(&self) -> bool {
        self.keys.as_ref().is_none_or(|k| k.progress() == (k.noted(), 0))
    }

    /// Subscribes to the fleet and hands everything to `sink`: telemetry, probes and events with
    /// recovery of gaps and a replay of each robot's cache when it (re)appears, info, liveliness (asking each robot that appears for its info), and
    /// once at start every running robot's info.
    pub async fn subscribe(&mut self, sink: Sink) -> Result<(), BusError> {
        self.subscribers.clear();
        self.sink = Some(sink.clone());
        self.declare(sink).await
    }

    async fn declare(&mut self, sink: Sink) -> Result<(), BusError> {
        let session = current(&self.session);
        let known = match &self.keys {
            Some(before) => before.keys(),
            None => std::mem::take(&mut self.known_keys),
        };
        let keys = routes::DeclaredKeys::start(session.clone(), routes::MAX_DECLARED_KEYS, known);
        self.keys = Some(keys.clone());
        for kind in Kind::STREAMS {
            // Samples of advanced publishers (the agents': sequence numbers, caches) go through an
            // advanced subscriber, which recovers what it missed. Samples without a sequence
            // number (a plain Zenoh publisher, any language) go through a plain subscriber: the
            // advanced one orders those by timestamp per clock and drops any that arrive behind
            // another from the same clock, which a router's clock makes every robot's.
            let (s, k) = (sink.clone(), keys.clone());
            let advanced = session
                .declare_subscriber(format!("fleet/*/{}", kind.segment()))
                .recovery(RecoveryConfig::default().heartbeat())
                .subscriber_detection()
                .callback(move |sample| {
                    // Only a sample the ingest took has its key declared: refused ones (over quota,
                    // malformed) take no place among the declared keys.
                    if sample.source_info().is_some()
                        && s.message(sample.key_expr().as_str(), kind, &sample.payload().to_bytes())
                    {
                        k.note(sample.key_expr().as_str(), kind.segment());
                    }
                })
                .await
                .map_err(zerr(format!("subscribing to {}", kind.segment())))?;
            self.subscribers.push(Box::new(advanced));
            let (s, k) = (sink.clone(), keys.clone());
            let plain = session
                .declare_subscriber(format!("fleet/*/{}", kind.segment()))
                .callback(move |sample| {
                    if sample.source_info().is_none()
                        && s.message(sample.key_expr().as_str(), kind, &sample.payload().to_bytes())
                    {
                        k.note(sample.key_expr().as_str(), kind.segment());
                    }
                })
                .await
                .map_err(zerr(format!("subscribing to {} from plain publishers", kind.segment())))?;
            self.subscribers.push(Box::new(plain));
            // What a robot published while we could not hear it comes from its cache: see replay.
            self.subscribers.push(Box::new(replay::Replayer::declare(&session, kind, sink.clone()).await?));
        }
        let s = sink.clone();
        let info = session
            .declare_subscriber("fleet/*/info")
            .callback(move |sample| {
                s.message(sample.key_expr().as_str(), Kind::Info, &sample.payload().to_bytes());
            })
            .await
            .map_err(zerr("subscribing to info"))?;
        self.subscribers.push(Box::new(info));

        let s = sink.clone();
        let (asker, runtime) = (session.clone(), tokio::runtime::Handle::current());
        let pacer = Arc::new(pace::Pacer::default());
        let alive = session
            .liveliness()
            .declare_subscriber("fleet/*/alive")
            .history(true)
            .callback(move |sample| {
                let Some(robot) = wire::robot_of_key(sample.key_expr().as_str(), "alive") else { return };
                let online = sample.kind() == SampleKind::Put;
                s.presence(robot, online);
                // A robot that (re)appears may have published its info before our subscriber
                // matched it: ask for it rather than hope to have caught it.
                // Once per period per robot at most, however often its token comes and goes.
                if online && wire::valid_robot_id(robot) {
                    let (key, asker, s, pacer) = (wire::key(robot, "info"), asker.clone(), s.clone(), pacer.clone());
                    match pacer.ask(robot, std::time::Instant::now()) {
                        pace::Pace::Now => {
                            runtime.spawn(ask_info(asker, key, s));
                        }
                        pace::Pace::Later(wait) => {
                            let robot = robot.to_owned();
                            runtime.spawn(async move {
                                tokio::time::sleep(wait).await;
                                pacer.done(&robot);
                                ask_info(asker, key, s).await;
                            });
                        }
                        pace::Pace::Coalesced => {}
                    }
                }
            })
            .await
            .map_err(zerr("subscribing to liveliness"))?;
        self.subscribers.push(Box::new(alive));

        // Robots already running published their info before we listened: ask them all.
        tokio::spawn(ask_info(session.clone(), "fleet/*/info".into(), sink));
        Ok(())
    }

    /// Unsubscribes (the ingest's sinks go with the callbacks) and closes the session.
    pub async fn close(&mut self) {
        self.subscribers.clear();
        self.sink = None;
        self.keys = None;
        close(&current(&self.session)).await;
    }
}

/// Zenoh 1.10's TLS link (TLS over TCP) is unsound under concurrent reading and writing
/// (eclipse-zenoh/zenoh#2557): under load it corrupted memory here. QUIC carries the same mutual
/// TLS without that flaw.
fn warn_of_tls_over_tcp(config: &Config) {
    let tls: Vec<String> = session::listen_endpoints(config).into_iter().filter(|e| e.starts_with("tls/")).collect();
    if !tls.is_empty() {
        tracing::warn!(listeners = ?tls, "zenoh's tls/ link is unsound under load (eclipse-zenoh/zenoh#2557): prefer quic/ with the same certificates");
    }
}

/// The server's session is a router unless the options or the file say otherwise.
fn server_options(opts: &ZenohOptions) -> ZenohOptions {
    ZenohOptions { fallback_mode: opts.fallback_mode.or(Some(ZenohMode::Router)), ..opts.clone() }
}

async fn close(session: &Session) {
    if let Err(e) = session.close().await {
        tracing::warn!(error = %e, "closing the zenoh session");
    }
}

/// How long opening a session retries a listening port still held by the session just closed.
const PORT_RELEASE_WAIT: Duration = Duration::from_secs(5);

/// Opens a session; when it connects somewhere, waits (bounded) for a peer first.
///
/// A QUIC listener's UDP socket outlives its closed session for a moment (its connections
/// drain), so reopening on the same port (a reload, a restart in-process) retries while the
/// port is in use, for at most [`PORT_RELEASE_WAIT`]. Zenoh's error is opaque text: the one
/// case told apart is the system's own message.
async fn open_config(opts: &ZenohOptions, config: Config) -> Result<Session, BusError> {
    let session = open_retrying(config).await?;
    if !opts.connect.is_empty() {
        wait_for_a_peer(&session).await;
    }
    Ok(session)
}

/// Opens a session, retrying for at most [`PORT_RELEASE_WAIT`] while a listening port is still
/// held by the session just closed.
pub(crate) async fn open_retrying(config: Config) -> Result<Session, BusError> {
    let deadline = tokio::time::Instant::now() + PORT_RELEASE_WAIT;
    loop {
        match zenoh::open(config.clone()).await {
            Ok(session) => return Ok(session),
            Err(e) if e.to_string().contains("Address already in use") && tokio::time::Instant::now() < deadline => {
                tracing::debug!(error = %e, "a listening port is still held; retrying");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            Err(e) => return Err(zerr("opening the session")(e)),
        }
    }
}

fn read_config_file(opts: &ZenohOptions) -> Result<Option<Vec<u8>>, BusError> {
    let Some(path) = &opts.config_file else { return Ok(None) };
    std::fs::read(path).map(Some).map_err(|e| BusError::Config(format!("cannot read {}: {e}", path.display())))
}

/// Asks `key` (one robot's info, or every robot's) and hands the answers to the ingest.
async fn ask_info(session: Session, key: String, sink: Sink) {
    let replies = match session.get(&key).priority(session::BLOCKING_PRIORITY).timeout(INFO_QUERY_TIMEOUT).await {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!(key, error = %e, "cannot ask for robots' info");
            return;
        }
    };
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            sink.message_async(sample.key_expr().as_str(), Kind::Info, &sample.payload().to_bytes()).await;
        }
    }
}

/// Waits (bounded) until the session is connected to a peer or router, so that the subscriptions
/// are declared where the robots are. Robots that connect later are found by their caches'
/// liveliness tokens anyway (see replay).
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
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Reaches robots over Zenoh queries: `fleet/<robot>/config` and `fleet/<robot>/command`.
#[derive(Debug, Clone)]
pub struct ZenohLink {
    session: SharedSession,
}

async fn query<T: for<'de> serde::Deserialize<'de> + wire::Versioned>(
    session: Session,
    key: String,
    body: Vec<u8>,
) -> Result<T, LinkError> {
    let replies = session
        .get(&key)
        .payload(body)
        // A robot answers at its query's priority: with its samples, which may block.
        .priority(session::BLOCKING_PRIORITY)
        .timeout(QUERY_TIMEOUT)
        .await
        .map_err(|e| LinkError::Transport(e.to_string()))?;
    let started = std::time::Instant::now();
    let reply = tokio::time::timeout(QUERY_TIMEOUT + Duration::from_secs(1), replies.recv_async())
        .await
        .map_err(|_| LinkError::Timeout(QUERY_TIMEOUT))?
        // The replies end at the query's timeout, or earlier when no queryable took it.
        .map_err(|_| {
            if started.elapsed() >= QUERY_TIMEOUT {
                LinkError::Timeout(QUERY_TIMEOUT)
            } else {
                LinkError::NoReply(key.clone())
            }
        })?;
    let sample = reply.into_result().map_err(|e| LinkError::Garbled(format!("{e:?}")))?;
    wire::decode::<T>(&sample.payload().to_bytes()).map_err(|e| LinkError::Garbled(e.to_string()))
}

impl FleetLink for ZenohLink {
    fn push_config(
        &self,
        robot: &str,
        proposal: &ConfigProposal,
    ) -> BoxFuture<'static, Result<ConfigReply, LinkError>> {
        Box::pin(query(current(&self.session), wire::key(robot, "config"), wire::encode(proposal)))
    }

    fn survey(&self, robot: &str, actor: &str) -> BoxFuture<'static, Result<CommandReply, LinkError>> {
        let c = Command { schema: SCHEMA_VERSION, command: CommandKind::Survey, actor: Some(actor.to_owned()) };
        Box::pin(query(current(&self.session), wire::key(robot, "command"), wire::encode(&c)))
    }
}
