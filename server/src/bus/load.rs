//! Synthetic robots for the ingest benchmark: one Zenoh session publishing telemetry for many
//! robot ids, with the agents' advanced publishers (cache, miss detection) or plain ones.

use proto::wire;
use session::{BusError, ZenohMode, ZenohOptions, zerr};
use std::time::Duration;
use zenoh::Session;
use zenoh::qos::CongestionControl;
use zenoh_ext::{AdvancedPublisher, AdvancedPublisherBuilderExt, MissDetectionConfig};

enum Publisher {
    Plain(zenoh::pubsub::Publisher<'static>),
    Advanced(AdvancedPublisher<'static>),
}

/// One session's robots.
pub struct LoadSession {
    session: Session,
    robots: Vec<(String, Publisher)>,
}

impl std::fmt::Debug for LoadSession {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoadSession").field("robots", &self.robots.len()).finish()
    }
}

impl LoadSession {
    /// Joins as `joins` says (the server's endpoint, a TLS identity) and declares a telemetry
    /// publisher for each robot. Publishers block when the network is congested (as the agents'
    /// do), so a slow server slows them down.
    pub async fn connect(
        joins: ZenohOptions,
        robots: &[String],
        plain: bool,
        mode: Option<ZenohMode>,
    ) -> Result<LoadSession, BusError> {
        let session = ZenohOptions { mode, ..joins }.open().await?;
        let mut out = Vec::with_capacity(robots.len());
        for robot in robots {
            let builder = session
                .declare_publisher(wire::key(robot, "telemetry"))
                .congestion_control(CongestionControl::Block)
                .priority(session::BLOCKING_PRIORITY);
            let p = if plain {
                Publisher::Plain(builder.await.map_err(zerr("declaring a publisher"))?)
            } else {
                Publisher::Advanced(
                    builder
                        .cache(session::cache(10))
                        .sample_miss_detection(MissDetectionConfig::default().heartbeat(Duration::from_secs(1)))
                        .publisher_detection()
                        .await
                        .map_err(zerr("declaring an advanced publisher"))?,
                )
            };
            out.push((robot.clone(), p));
        }
        Ok(LoadSession { session, robots: out })
    }

    /// The robots of this session.
    pub fn robots(&self) -> impl Iterator<Item = &str> {
        self.robots.iter().map(|(r, _)| r.as_str())
    }

    /// Publishes one sample of robot `i` of this session.
    pub async fn put(&self, i: usize, bytes: Vec<u8>) -> Result<(), BusError> {
        let Some((_, p)) = self.robots.get(i) else { return Ok(()) };
        match p {
            Publisher::Plain(p) => p.put(bytes).await,
            Publisher::Advanced(p) => p.put(bytes).await,
        }
        .map_err(zerr("publishing"))
    }

    /// Whether the session has a transport to a peer or router (false once Zenoh closed it).
    pub async fn connected(&self) -> bool {
        self.session.info().peers_zid().await.count() + self.session.info().routers_zid().await.count() > 0
    }

    /// Undeclares the publishers and closes the session.
    pub async fn close(self) {
        drop(self.robots);
        if let Err(e) = self.session.close().await {
            tracing::warn!(error = %e, "closing a load session");
        }
    }
}
