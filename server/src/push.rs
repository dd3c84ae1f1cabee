//! The configuration push: the one place outside the ingest where the server talks Zenoh. It sends
//! proposals to a robot's `config` queryable, and a reconciler pushes what is pending (a robot was
//! offline, or just joined and gets the fleet defaults) when it comes back.

use crate::db::Db;
use proto::clock::now_ms;
use proto::wire::{self, Command, CommandReply, ConfigProposal, ConfigReply, SCHEMA_VERSION};
use std::time::Duration;
use zenoh::Session;

/// How long a push waits for the robot.
pub const PUSH_TIMEOUT: Duration = Duration::from_secs(5);

/// A push that did not get an answer.
#[derive(Debug, thiserror::Error)]
pub enum PushError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("the robot did not answer within {0:?}")]
    Timeout(Duration),
    #[error("the robot answered something unreadable: {0}")]
    Garbled(String),
}

async fn query<T: for<'de> serde::Deserialize<'de> + wire::Versioned>(
    session: &Session,
    key: String,
    body: Vec<u8>,
) -> Result<T, PushError> {
    let replies =
        session.get(&key).payload(body).timeout(PUSH_TIMEOUT).await.map_err(|e| PushError::Zenoh(e.to_string()))?;
    let reply = tokio::time::timeout(PUSH_TIMEOUT + Duration::from_secs(1), replies.recv_async())
        .await
        .map_err(|_| PushError::Timeout(PUSH_TIMEOUT))?
        .map_err(|_| PushError::Timeout(PUSH_TIMEOUT))?;
    let sample = reply.into_result().map_err(|e| PushError::Garbled(format!("{e:?}")))?;
    wire::decode::<T>(&sample.payload().to_bytes()).map_err(|e| PushError::Garbled(e.to_string()))
}

/// Sends a proposal to `robot` and returns its answer.
pub async fn push(session: &Session, robot: &str, proposal: &ConfigProposal) -> Result<ConfigReply, PushError> {
    query(session, wire::key(robot, "config"), wire::encode(proposal)).await
}

/// Asks `robot` to survey its grid.
pub async fn survey(session: &Session, robot: &str, actor: &str) -> Result<CommandReply, PushError> {
    let c = Command { schema: SCHEMA_VERSION, command: "survey".into(), actor: Some(actor.to_owned()) };
    query(session, wire::key(robot, "command"), wire::encode(&c)).await
}

/// Pushes one robot's pending configuration and records the outcome. Returns whether it was settled.
pub async fn push_pending(db: &Db, session: &Session, robot: &str) -> bool {
    let Ok(Some(r)) = db.robot(robot).await else { return false };
    let Ok(Some(desired)) = db.desired(r.id).await else { return false };
    if !desired.pending {
        return true;
    }
    let Ok(mut proposal) = serde_json::from_str::<ConfigProposal>(&desired.proposal) else {
        tracing::error!(robot, "stored desired configuration is unreadable");
        return false;
    };
    proposal.actor = Some(desired.actor.clone());
    match push(session, robot, &proposal).await {
        Ok(ConfigReply::Applied { config, .. }) => {
            let new = serde_json::to_string(&config).unwrap_or_default();
            let _ = db.set_desired(r.id, &desired.proposal, &desired.actor, desired.t_ms, false).await;
            let _ = db
                .audit(Some(r.id), now_ms(), &desired.actor, None, &new, "applied", "pushed when the robot returned")
                .await;
            true
        }
        Ok(ConfigReply::Rejected { field, reason, .. }) => {
            let _ = db.set_desired(r.id, &desired.proposal, &desired.actor, desired.t_ms, false).await;
            let detail = format!("{field}: {reason}");
            let _ = db.audit(Some(r.id), now_ms(), &desired.actor, None, &desired.proposal, "rejected", &detail).await;
            true
        }
        Err(e) => {
            tracing::warn!(robot, error = %e, "pending configuration not pushed yet");
            false
        }
    }
}

/// Runs until dropped: every second, gives new robots the fleet defaults and pushes what is pending
/// to robots that are online.
pub async fn reconcile(db: Db, session: Session) {
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    loop {
        tick.tick().await;
        if let Ok(Some(fleet)) = db.fleet_config().await
            && let Ok(robots) = db.robots_full().await
        {
            for r in robots.iter().filter(|r| r.online) {
                if let Ok(None) = db.desired(r.id).await {
                    let _ = db.set_desired(r.id, &fleet.proposal, &fleet.actor, now_ms(), true).await;
                    let _ = db
                        .audit(
                            Some(r.id),
                            now_ms(),
                            &fleet.actor,
                            None,
                            &fleet.proposal,
                            "pending",
                            "fleet defaults for a new robot",
                        )
                        .await;
                }
            }
        }
        if let Ok(robots) = db.pending_robots().await {
            for robot in robots {
                push_pending(&db, &session, &robot).await;
            }
        }
    }
}
