//! The read side of operations: whether the store answers, and what the ingest set aside.

use super::{Fleet, ReadError};
use serde::Serialize;
use utoipa::ToSchema;

/// A message the ingest's writer set aside (the database refused it for what it holds).
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct SetAsideEntry {
    pub id: i64,
    pub t_ms: i64,
    pub kind: String,
    pub robot: String,
    pub error: String,
}

/// Messages set aside: how many of all time, and the newest.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct SetAside {
    pub kept: i64,
    pub newest: Vec<SetAsideEntry>,
}

impl Fleet {
    /// A cheap readiness probe: the store hands out a connection that answers.
    pub async fn ping(&self) -> Result<(), ReadError> {
        Ok(self.db.ping().await?)
    }

    /// How many messages were set aside, and the newest `limit` of them.
    pub async fn set_aside(&self, limit: i64) -> Result<SetAside, ReadError> {
        let (kept, rows) = self.db.set_aside(limit).await?;
        let newest = rows
            .into_iter()
            .map(|r| SetAsideEntry { id: r.id, t_ms: r.t_ms, kind: r.kind, robot: r.robot, error: r.error })
            .collect();
        Ok(SetAside { kept, newest })
    }
}
