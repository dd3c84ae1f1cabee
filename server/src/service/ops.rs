//! Operations: whether the store answers, what the ingest set aside, and an operator's setting
//! aside of a robot's rows over a time range (the repair of readings stored before a bound
//! existed).

use super::bounds::Check;
use super::{Fleet, ReadError};
pub use crate::db::set_aside::SetAsideCounts;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// A robot's rows to set aside: its telemetry and probes with `from_ms <= t_ms < to_ms`.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SetAsideRequest {
    #[schema(minimum = 0, maximum = 4_102_444_800_000_i64)]
    pub from_ms: i64,
    #[schema(minimum = 0, maximum = 4_102_444_800_000_i64)]
    pub to_ms: i64,
    /// Why: kept with the rows and in the audit.
    #[schema(min_length = 1, max_length = 256)]
    pub reason: String,
}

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

/// The first time a set-aside can start at, given the telemetry horizon `h`: the minute after the
/// one it falls in (`h` itself when it is a whole minute).
fn repairable_from(h: i64) -> i64 {
    (h + 59_999).div_euclid(60_000) * 60_000
}

fn pruned_before(h: i64) -> String {
    format!("the raw rows before {} were pruned (retention): a set-aside must start there or later", repairable_from(h))
}

impl Fleet {
    /// A cheap readiness probe: the store hands out a connection that answers.
    pub async fn ping(&self) -> Result<(), ReadError> {
        Ok(self.db.ping().await?)
    }

    /// Sets `robot`'s rows of `[from_ms, to_ms)` aside, as `actor`: out of the tables reports
    /// read, into the set-aside table whole, the rollups of their minutes and hours summed again
    /// from the rows left, audited; all in one transaction.
    pub async fn set_aside_rows(
        &self,
        robot: &str,
        req: &SetAsideRequest,
        actor: &str,
    ) -> Result<SetAsideCounts, ReadError> {
        let mut check = Check::default();
        check.time("from_ms", Some(req.from_ms)).time("to_ms", Some(req.to_ms)).text("reason", Some(&req.reason), 256);
        if req.from_ms >= req.to_ms {
            check.fail("to_ms", format!("must be after from_ms ({}), got {}", req.from_ms, req.to_ms));
        }
        if req.reason.trim().is_empty() {
            check.fail("reason", "say why: it is kept with the rows and in the audit".into());
        }
        // Before the horizon (its minute included: that minute's rollup holds pruned rows) the raw
        // rows may be gone, and the rollups could not be summed again. Checked again in the
        // transaction, where pruning cannot move it.
        if let Some(h) = self.db.horizons().await?.telemetry
            && req.from_ms < repairable_from(h)
        {
            check.fail("from_ms", pruned_before(h));
        }
        check.done()?;
        if self.db.robot(robot).await?.is_none() {
            return Err(ReadError::UnknownRobot(robot.to_owned()));
        }
        let (db, name, actor, reason) = (self.db.clone(), robot.to_owned(), actor.to_owned(), req.reason.clone());
        let (range, now) = ((req.from_ms, req.to_ms), self.now_ms());
        let counts = tokio::task::spawn_blocking(move || -> Result<Result<SetAsideCounts, i64>, crate::db::DbError> {
            let mut conn = crate::db::writer::WriteConn::open(&db)?;
            let tx = conn.transaction()?;
            if let Some(h) = tx.horizons()?.telemetry
                && range.0 < repairable_from(h)
            {
                return Ok(Err(h));
            }
            let robot_id = tx.robot_id(&name)?;
            let note = format!("set aside by {actor}: {reason}");
            let counts = tx.set_aside_range(robot_id, &name, range, &note, now)?;
            tx.audit_set_aside(robot_id, &actor, now, range, &counts, &reason)?;
            tx.commit()?;
            Ok(Ok(counts))
        })
        .await
        .map_err(|e| ReadError::Db(crate::db::DbError::Task(e.to_string())))??
        .map_err(|h| ReadError::invalid("from_ms", pruned_before(h)))?;
        tracing::info!(robot, ?counts, from_ms = range.0, to_ms = range.1, "rows set aside");
        Ok(counts)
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
