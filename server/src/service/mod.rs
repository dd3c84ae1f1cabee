//! The server's service layer, transport-free: what HTTP, the pages and the reconciler call. Robots
//! are reached through a [`FleetLink`] and time through a [`Clock`], both injected, so the layer
//! (and HTTP above it) is tested without Zenoh.

pub mod audit;
pub mod bounds;
pub mod config;
mod error;
pub mod fleet_page;
pub mod ops;
pub mod page;
pub mod reports;
pub mod robots;
pub mod surface;

pub use error::{Problem, ReadError};

use crate::db::Db;
use futures::future::BoxFuture;
use proto::wire::{CommandReply, ConfigProposal, ConfigReply};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// A robot that could not be reached or answered nonsense.
#[derive(Debug, Clone, thiserror::Error)]
pub enum LinkError {
    #[error("transport: {0}")]
    Transport(String),
    #[error("the robot did not answer within {0:?}")]
    Timeout(Duration),
    /// The query ended without an answer (nothing answers on the key, or the robot dropped it).
    #[error("nothing answered on {0}")]
    NoReply(String),
    #[error("the robot answered something unreadable: {0}")]
    Garbled(String),
}

/// How the service reaches robots (Zenoh queries in production, see `crate::bus`).
pub trait FleetLink: Send + Sync + std::fmt::Debug {
    /// Sends a configuration proposal; the robot's answer.
    fn push_config(&self, robot: &str, proposal: &ConfigProposal)
    -> BoxFuture<'static, Result<ConfigReply, LinkError>>;
    /// Asks the robot to survey its grid.
    fn survey(&self, robot: &str, actor: &str) -> BoxFuture<'static, Result<CommandReply, LinkError>>;
}

pub use crate::clock::{Clock, SystemClock};

/// One async lock per robot: configuration changes to one robot happen one at a time.
#[derive(Debug, Default)]
struct RobotLocks {
    locks: Mutex<HashMap<i64, Arc<tokio::sync::Mutex<()>>>>,
}

impl RobotLocks {
    /// The lock of robot `id` (robots are rows of the database, so the map is bounded by them).
    fn of(&self, id: i64) -> Arc<tokio::sync::Mutex<()>> {
        let mut map = self.locks.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        map.entry(id).or_default().clone()
    }
}

/// The fleet as the service layer sees it: the store, the link to the robots, the clock.
#[derive(Debug, Clone)]
pub struct Fleet {
    // The store is the service's own: callers ask questions, they never reach around it.
    db: Db,
    link: Arc<dyn FleetLink>,
    clock: Arc<dyn Clock>,
    locks: Arc<RobotLocks>,
    backoff: Arc<config::Backoff>,
}

impl Fleet {
    /// The service over `db`, reaching robots through `link`.
    pub fn new(db: Db, link: Arc<dyn FleetLink>, clock: Arc<dyn Clock>) -> Self {
        Self { db, link, clock, locks: Arc::new(RobotLocks::default()), backoff: Arc::default() }
    }

    /// The same fleet reaching its robots through another link (a fresh service: no locks or
    /// back-offs carried over).
    pub fn with_link(&self, link: Arc<dyn FleetLink>) -> Self {
        Self::new(self.db.clone(), link, self.clock.clone())
    }

    /// Asks an online robot to survey its grid.
    pub async fn survey(&self, name: &str, actor: &str) -> Result<String, SurveyError> {
        let r = self.db.robot(name).await?.ok_or_else(|| SurveyError::UnknownRobot(name.to_owned()))?;
        if !r.online {
            return Err(SurveyError::Offline);
        }
        // A query that ended with no answer at all never reached the robot's command queryable:
        // asked once more (a survey it did receive would answer, accepted or rejected).
        let mut answer = self.link.survey(&r.name, actor).await;
        if matches!(answer, Err(LinkError::NoReply(_))) {
            answer = self.link.survey(&r.name, actor).await;
        }
        match answer {
            Ok(CommandReply::Accepted { detail, .. }) => Ok(detail),
            Ok(CommandReply::Rejected { reason, .. }) => Err(SurveyError::Rejected(reason)),
            Err(e) => Err(SurveyError::NoAnswer(e)),
        }
    }
}

/// Why a survey did not start.
#[derive(Debug, thiserror::Error)]
pub enum SurveyError {
    #[error("no robot {0:?}")]
    UnknownRobot(String),
    #[error("the robot is offline")]
    Offline,
    #[error("the robot refused: {0}")]
    Rejected(String),
    #[error(transparent)]
    NoAnswer(LinkError),
    #[error(transparent)]
    Db(#[from] crate::db::DbError),
}
