//! The only agent code that knows Zenoh: session set-up and one robot's link to the fleet.
//!
//! A robot publishes `fleet/<id>/telemetry` (advanced publisher: a cache of at least ten minutes of
//! samples and sample-miss detection, so a server that restarts or reconnects recovers what it
//! missed), `probe`, `event` and `info`, holds the liveliness token `fleet/<id>/alive`, and answers
//! queries on `fleet/<id>/config` (a get returns the reported configuration; a get with a payload
//! proposes a new one) and `fleet/<id>/info`.

use crate::wire::{
    self, Command, CommandReply, ConfigProposal, ConfigReply, ConfigWire, EventMsg, Info, ProbeMsg, SCHEMA_VERSION,
    Telemetry,
};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{mpsc, oneshot};
use zenoh::Session;
use zenoh::bytes::Encoding;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh_ext::{AdvancedPublisher, AdvancedPublisherBuilderExt, MissDetectionConfig};

use session::{BLOCKING_PRIORITY, cache, zerr};
pub use session::{BusError, ZenohArgs, ZenohOptions};

/// A configuration proposal handed to the control loop, with where to send the answer.
#[derive(Debug)]
pub struct ConfigRequest {
    pub proposal: ConfigProposal,
    pub reply: oneshot::Sender<ConfigReply>,
}

/// A command handed to the control loop.
#[derive(Debug)]
pub struct CommandRequest {
    pub command: Command,
    pub reply: oneshot::Sender<CommandReply>,
}

/// How long a configuration query waits for the control loop.
pub const CONFIG_ANSWER_TIMEOUT: Duration = Duration::from_secs(5);

/// Probes and events kept for late or returning subscribers.
pub const EVENT_CACHE: usize = 1000;

/// Telemetry samples kept for late or returning subscribers.
pub fn cache_samples(period: Duration) -> usize {
    // Ten minutes at the configured period, and never fewer than 600.
    ((600.0 / period.as_secs_f64().max(1e-3)).ceil() as usize).max(600)
}

/// Messages waiting for the publishers: enough for a minute of 10 Hz telemetry with its probes and
/// events. The control loop never waits for the network: when this is full, a message is dropped
/// and counted (the publishers' caches still hold what was sent for recovery).
pub const OUTBOX: usize = 1024;

/// A message on its way from the control loop to its advanced publisher.
#[derive(Debug)]
enum Outgoing {
    Telemetry(Vec<u8>),
    Probe(Vec<u8>),
    Event(Vec<u8>),
}

/// The publishing side of a link: a thread of its own owns the advanced publishers, since a put
/// that Zenoh's congestion control blocks waits synchronously, and it must not hold up a control
/// tick or a runtime thread.
struct Outbox {
    tx: Option<mpsc::Sender<Outgoing>>,
    thread: Option<tokio::task::JoinHandle<()>>,
    dropped: Arc<std::sync::atomic::AtomicU64>,
}

impl Outbox {
    fn start(
        telemetry: AdvancedPublisher<'static>,
        probe: AdvancedPublisher<'static>,
        event: AdvancedPublisher<'static>,
    ) -> Outbox {
        use zenoh::Wait;
        let (tx, mut rx) = mpsc::channel::<Outgoing>(OUTBOX);
        let thread = tokio::task::spawn_blocking(move || {
            while let Some(msg) = rx.blocking_recv() {
                let (what, result) = match msg {
                    Outgoing::Telemetry(b) => ("telemetry", telemetry.put(b).wait()),
                    Outgoing::Probe(b) => ("probe", probe.put(b).wait()),
                    Outgoing::Event(b) => ("event", event.put(b).wait()),
                };
                if let Err(e) = result {
                    tracing::warn!(what, error = %e, "not published");
                }
            }
        });
        Outbox { tx: Some(tx), thread: Some(thread), dropped: Arc::default() }
    }

    fn send(&self, msg: Outgoing) -> Result<(), BusError> {
        let Some(tx) = &self.tx else {
            return Err(BusError::Zenoh { what: "publishing".into(), reason: "closed".into() });
        };
        tx.try_send(msg).map_err(|e| {
            let n = self.dropped.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            let reason = match e {
                mpsc::error::TrySendError::Full(_) => format!("the outbox is full ({OUTBOX} waiting; {n} dropped)"),
                mpsc::error::TrySendError::Closed(_) => "the publisher thread is gone".into(),
            };
            BusError::Zenoh { what: "publishing".into(), reason }
        })
    }
}

/// One robot's publishers, token and queryables.
pub struct RobotLink {
    robot: String,
    outbox: Outbox,
    info: Publisher<'static>,
    info_msg: Arc<Mutex<Info>>,
    reported: Arc<Mutex<ConfigWire>>,
    _alive: LivelinessToken,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl std::fmt::Debug for RobotLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotLink").field("robot", &self.robot).finish()
    }
}

impl RobotLink {
    /// Declares everything for robot `info.robot` on `session`; configuration proposals go to `configs`.
    pub async fn open(
        session: &Session,
        info: Info,
        period: Duration,
        configs: mpsc::Sender<ConfigRequest>,
        commands: mpsc::Sender<CommandRequest>,
    ) -> Result<RobotLink, BusError> {
        let robot = info.robot.clone();
        let json = || Encoding::APPLICATION_JSON;
        let telemetry = session
            .declare_publisher(wire::key(&robot, "telemetry"))
            .encoding(json())
            .congestion_control(CongestionControl::Block)
            .priority(BLOCKING_PRIORITY)
            .cache(cache(cache_samples(period)))
            .sample_miss_detection(MissDetectionConfig::default().heartbeat(period.max(Duration::from_millis(100))))
            .publisher_detection()
            .await
            .map_err(zerr("declaring the telemetry publisher"))?;
        // Probes and events are rarer and must not be lost either: cached and recoverable too.
        let recoverable = |kind: &str| {
            session
                .declare_publisher(wire::key(&robot, kind))
                .encoding(json())
                .congestion_control(CongestionControl::Block)
                .priority(BLOCKING_PRIORITY)
                .cache(cache(EVENT_CACHE))
                .sample_miss_detection(MissDetectionConfig::default().heartbeat(Duration::from_secs(1)))
                .publisher_detection()
        };
        let probe = recoverable("probe").await.map_err(zerr("declaring the probe publisher"))?;
        let event = recoverable("event").await.map_err(zerr("declaring the event publisher"))?;
        let info_pub = session
            .declare_publisher(wire::key(&robot, "info"))
            .encoding(json())
            .congestion_control(CongestionControl::Block)
            .priority(BLOCKING_PRIORITY)
            .await
            .map_err(zerr("declaring the info publisher"))?;
        let reported = Arc::new(Mutex::new(info.config.clone()));
        let info_msg = Arc::new(Mutex::new(info));

        let config_q = session
            .declare_queryable(wire::key(&robot, "config"))
            .await
            .map_err(zerr("declaring the config queryable"))?;
        let reported_q = reported.clone();
        let config_task = tokio::spawn(async move {
            while let Ok(query) = config_q.recv_async().await {
                let answer = match query.payload() {
                    None => ConfigReply::Applied { schema: SCHEMA_VERSION, config: lock(&reported_q).clone() },
                    Some(p) => match wire::decode::<ConfigProposal>(&p.to_bytes()) {
                        Err(e) => ConfigReply::Rejected {
                            schema: SCHEMA_VERSION,
                            field: "payload".into(),
                            reason: e.to_string(),
                        },
                        Ok(proposal) => ask(&configs, proposal).await,
                    },
                };
                let key = query.key_expr().clone();
                if let Err(e) = query.reply(key, wire::encode(&answer)).encoding(Encoding::APPLICATION_JSON).await {
                    tracing::warn!(%e, "cannot answer a config query");
                }
            }
        });
        let command_q = session
            .declare_queryable(wire::key(&robot, "command"))
            .await
            .map_err(zerr("declaring the command queryable"))?;
        let command_task = tokio::spawn(async move {
            while let Ok(query) = command_q.recv_async().await {
                let rejected = |reason: String| CommandReply::Rejected { schema: SCHEMA_VERSION, reason };
                let answer = match query.payload().map(|p| wire::decode::<Command>(&p.to_bytes())) {
                    None => rejected("a command needs a payload".into()),
                    Some(Err(e)) => rejected(e.to_string()),
                    Some(Ok(command)) => {
                        let (tx, rx) = oneshot::channel();
                        if commands.send(CommandRequest { command, reply: tx }).await.is_err() {
                            rejected("the control loop is gone".into())
                        } else {
                            match tokio::time::timeout(CONFIG_ANSWER_TIMEOUT, rx).await {
                                Ok(Ok(reply)) => reply,
                                _ => rejected("the control loop did not answer in time".into()),
                            }
                        }
                    }
                };
                let key = query.key_expr().clone();
                if let Err(e) = query.reply(key, wire::encode(&answer)).encoding(Encoding::APPLICATION_JSON).await {
                    tracing::warn!(%e, "cannot answer a command");
                }
            }
        });
        let info_q =
            session.declare_queryable(wire::key(&robot, "info")).await.map_err(zerr("declaring the info queryable"))?;
        let info_for_q = info_msg.clone();
        // Answered on the robot's own key, not the query's: a query for `fleet/*/info` must learn
        // whose info each answer is.
        let info_key = wire::key(&robot, "info");
        let info_task = tokio::spawn(async move {
            while let Ok(query) = info_q.recv_async().await {
                let body = wire::encode(&*lock(&info_for_q));
                if let Err(e) = query.reply(info_key.clone(), body).encoding(Encoding::APPLICATION_JSON).await {
                    tracing::warn!(%e, "cannot answer an info query");
                }
            }
        });
        // The token last: a server that sees the robot appear can ask it for its info at once.
        let alive = session
            .liveliness()
            .declare_token(wire::key(&robot, "alive"))
            .await
            .map_err(zerr("declaring the liveliness token"))?;
        let link = RobotLink {
            robot,
            outbox: Outbox::start(telemetry, probe, event),
            info: info_pub,
            info_msg,
            reported,
            _alive: alive,
            tasks: vec![config_task, command_task, info_task],
        };
        link.publish_info().await?;
        Ok(link)
    }

    /// The robot id.
    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// Hands one telemetry sample to the publisher thread; never waits for the network.
    pub async fn publish_telemetry(&self, t: &Telemetry) -> Result<(), BusError> {
        self.outbox.send(Outgoing::Telemetry(wire::encode(t)))
    }

    /// Hands one probe to the publisher thread.
    pub async fn publish_probe(&self, p: &ProbeMsg) -> Result<(), BusError> {
        self.outbox.send(Outgoing::Probe(wire::encode(p)))
    }

    /// Hands one event to the publisher thread.
    pub async fn publish_event(&self, e: &EventMsg) -> Result<(), BusError> {
        self.outbox.send(Outgoing::Event(wire::encode(e)))
    }

    /// Messages dropped because the outbox was full.
    pub fn dropped(&self) -> u64 {
        self.outbox.dropped.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Publishes what is still in the outbox (waiting at most `timeout`), then closes the link.
    pub async fn close(mut self, timeout: Duration) {
        self.outbox.tx.take();
        if let Some(thread) = self.outbox.thread.take()
            && tokio::time::timeout(timeout, thread).await.is_err()
        {
            tracing::warn!(?timeout, "the outbox did not empty in time");
        }
    }

    /// Publishes the robot's info (at start and whenever the configuration changes).
    pub async fn publish_info(&self) -> Result<(), BusError> {
        let body = wire::encode(&*lock(&self.info_msg));
        self.info.put(body).await.map_err(zerr("publishing info"))
    }

    /// Records the configuration in force (answered to gets, carried in info).
    pub fn set_reported(&self, config: ConfigWire) {
        lock(&self.info_msg).config = config.clone();
        *lock(&self.reported) = config;
    }
}

impl Drop for RobotLink {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

async fn ask(configs: &mpsc::Sender<ConfigRequest>, proposal: ConfigProposal) -> ConfigReply {
    let (tx, rx) = oneshot::channel();
    let busy = || ConfigReply::Rejected {
        schema: SCHEMA_VERSION,
        field: "agent".into(),
        reason: "the control loop did not answer in time; nothing changed".into(),
    };
    if configs.send(ConfigRequest { proposal, reply: tx }).await.is_err() {
        return busy();
    }
    match tokio::time::timeout(CONFIG_ANSWER_TIMEOUT, rx).await {
        Ok(Ok(reply)) => reply,
        _ => busy(),
    }
}

/// A robot's motor and vision signals on Zenoh, for robots whose motor driver and vision app are
/// separate processes (or ROS 2 nodes bridged to Zenoh).
pub struct Peripherals {
    _motor_sub: zenoh::pubsub::Subscriber<()>,
    _vision_sub: zenoh::pubsub::Subscriber<()>,
    task: tokio::task::JoinHandle<()>,
}

impl std::fmt::Debug for Peripherals {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Peripherals").finish()
    }
}

impl Drop for Peripherals {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl Peripherals {
    /// Subscribes to `robot/<id>/motor/state` and `robot/<id>/vision/state` into `signals`, and
    /// publishes every speed command of `commands` on `robot/<id>/motor/cmd` (again every second,
    /// so a restarted driver gets it).
    pub async fn open(
        session: &Session,
        robot: &str,
        signals: Arc<Mutex<crate::plant::linux::plant::Signals>>,
        mut commands: tokio::sync::watch::Receiver<f64>,
    ) -> Result<Peripherals, BusError> {
        use crate::wire::{MotorCommand, MotorState, VisionState, peripheral_key};
        let s = signals.clone();
        let motor_sub = session
            .declare_subscriber(peripheral_key(robot, "motor/state"))
            .callback(move |sample| match wire::decode::<MotorState>(&sample.payload().to_bytes()) {
                Ok(m) if m.speed_mps.is_finite() && m.power_w.is_finite() => {
                    lock(&s).motor = Some((std::time::Instant::now(), m.speed_mps, m.power_w));
                }
                other => tracing::warn!(?other, "motor state refused"),
            })
            .await
            .map_err(zerr("subscribing to the motor state"))?;
        let s = signals;
        let vision_sub = session
            .declare_subscriber(peripheral_key(robot, "vision/state"))
            .callback(move |sample| match wire::decode::<VisionState>(&sample.payload().to_bytes()) {
                Ok(v) if v.throughput.is_finite() && v.entropy_bits.is_finite() && v.event_rate.is_finite() => {
                    lock(&s).vision = Some(crate::plant::linux::plant::VisionReading {
                        at: std::time::Instant::now(),
                        throughput: v.throughput,
                        entropy_bits: v.entropy_bits,
                        event_rate: v.event_rate,
                        window: Duration::from_millis(v.window_ms.map_or(0, u64::from)),
                    });
                }
                other => tracing::warn!(?other, "vision state refused"),
            })
            .await
            .map_err(zerr("subscribing to the vision state"))?;
        let cmd = session
            .declare_publisher(peripheral_key(robot, "motor/cmd"))
            .encoding(Encoding::APPLICATION_JSON)
            .await
            .map_err(zerr("declaring the motor command publisher"))?;
        let task = tokio::spawn(async move {
            let mut every = tokio::time::interval(Duration::from_secs(1));
            loop {
                tokio::select! {
                    changed = commands.changed() => if changed.is_err() { return },
                    _ = every.tick() => {}
                }
                let speed = *commands.borrow_and_update();
                let msg = MotorCommand { schema: SCHEMA_VERSION, speed_mps: speed };
                if let Err(e) = cmd.put(wire::encode(&msg)).await {
                    tracing::warn!(%e, "motor command not published");
                }
            }
        });
        Ok(Peripherals { _motor_sub: motor_sub, _vision_sub: vision_sub, task })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cache_holds_ten_minutes_at_any_period() {
        assert_eq!(cache_samples(Duration::from_secs(1)), 600);
        assert_eq!(cache_samples(Duration::from_millis(100)), 6000);
        assert_eq!(cache_samples(Duration::from_secs(5)), 600);
    }

    #[test]
    fn options_become_a_config_and_bad_endpoints_are_refused() {
        let ok = ZenohOptions { listen: vec!["tcp/127.0.0.1:7447".into()], ..ZenohOptions::default() };
        assert!(ok.to_config().is_ok());
        let bad = ZenohOptions { connect: vec!["nonsense".into()], ..ZenohOptions::default() };
        let err = bad.to_config().expect_err("bad endpoint").to_string();
        assert!(err.contains("connect/endpoints"), "{err}");
        let missing = ZenohOptions { config_file: Some("/nonexistent.json5".into()), ..ZenohOptions::default() };
        let err = missing.to_config().expect_err("missing file").to_string();
        assert!(err.contains("/nonexistent.json5"), "{err}");
    }
}
