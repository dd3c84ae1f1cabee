//! The read side of configuration: the audit (newest first, paged, whatever its length) and the
//! fleet defaults.

use super::bounds::{Check, Span};
use super::page::{PageArgs, before_cursor, cut, fetch};
use super::{Fleet, ReadError};
use serde::Serialize;
use utoipa::ToSchema;

pub use crate::db::config::{AuditOutcome, AuditSource};

/// One configuration change or rejection.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct AuditEntry {
    pub robot: Option<String>,
    pub t_ms: i64,
    /// Who is known to have acted: the operator the server authenticated (`source: server`;
    /// `reconciler` for its own re-applies), or the robot the bus authenticated (`source: robot`).
    pub actor: String,
    pub old: Option<String>,
    pub new: String,
    /// applied, rejected, invalid, pending, push_failed, fleet_default, drift, accepted_reported,
    /// set_aside
    #[schema(value_type = String)]
    pub outcome: AuditOutcome,
    pub detail: String,
    /// `server` or `robot`: who wrote the row.
    pub source: AuditSource,
    /// For a robot's row, who the robot says asked for the change: its claim, not verified.
    pub claimed_actor: Option<String>,
}

/// A page of the audit, newest first.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct AuditPage {
    pub items: Vec<AuditEntry>,
    /// Pass as `cursor` for older rows; `null` on the last page.
    pub next: Option<String>,
}

/// The defaults pushed to robots that join.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct FleetConfig {
    #[schema(value_type = Option<Object>)]
    pub defaults: Option<serde_json::Value>,
    pub set_by: Option<String>,
    pub set_at_ms: Option<i64>,
}

impl Fleet {
    /// The audit over `span`, of one robot (by name) or all, newest first.
    pub async fn audit(&self, robot: Option<&str>, span: Span, page: &PageArgs) -> Result<AuditPage, ReadError> {
        Check::default().text("robot", robot, proto::wire::MAX_ID_LEN).done()?;
        let (limit, before) = (page.limit()?, page.before()?);
        let rows = self.db.audit_rows(robot, span.pair(), before, fetch(limit)).await?;
        let (rows, next) = cut(rows, limit, |a| before_cursor(a.t_ms, a.id));
        let items = rows
            .into_iter()
            .map(|a| AuditEntry {
                robot: a.robot,
                t_ms: a.t_ms,
                actor: a.actor,
                old: a.old,
                new: a.new,
                outcome: a.outcome,
                detail: a.detail,
                source: a.source,
                claimed_actor: a.claimed_actor,
            })
            .collect();
        Ok(AuditPage { items, next })
    }

    /// The fleet defaults and who set them.
    pub async fn fleet_config(&self) -> Result<FleetConfig, ReadError> {
        let f = self.db.fleet_config().await?;
        Ok(FleetConfig {
            defaults: f.as_ref().and_then(|f| serde_json::from_str(&f.proposal).ok()),
            set_by: f.as_ref().map(|f| f.actor.clone()),
            set_at_ms: f.as_ref().map(|f| f.t_ms),
        })
    }
}
