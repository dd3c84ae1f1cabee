//! Configuration intent and its audit: a robot's desired configuration with its version, what the
//! robot last confirmed, and the audit rows, each change written in one transaction.

use super::{Db, DbError};
use sqlx::FromRow;

/// What an audit row records as the result of a change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, sqlx::Type, serde::Serialize)]
#[sqlx(rename_all = "snake_case")]
#[serde(rename_all = "snake_case")]
pub enum AuditOutcome {
    /// The robot applied a change, in its own account (its `config_applied` or `survey_started`
    /// event, stored by the ingest): whoever asked for it, through this server or not.
    Applied,
    /// The robot refused it; nothing changed.
    Rejected,
    /// The server refused it (validation); nothing stored or pushed.
    Invalid,
    /// Kept for a robot that is offline or did not answer; pushed when it returns.
    Pending,
    /// A pending change could not be pushed this time (retried).
    PushFailed,
    /// New fleet defaults.
    FleetDefault,
    /// The robot runs other values than the desired configuration: it rebooted without them, or
    /// answered "applied" with others. Re-applied by the reconciler.
    Drift,
    /// An operator made what the robot runs the desired configuration.
    AcceptedReported,
    /// An operator set a robot's rows of a time range aside (out of reports and rollups).
    SetAside,
}

/// Who wrote an audit row, and so what its actor is known to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, sqlx::Type, serde::Serialize, utoipa::ToSchema)]
#[sqlx(rename_all = "snake_case")]
#[serde(rename_all = "snake_case")]
pub enum AuditSource {
    /// The server: the actor is the operator it authenticated (or the reconciler).
    Server,
    /// A robot's event: the actor is the robot the bus authenticated; who asked is its claim.
    Robot,
}

impl AuditSource {
    /// The name stored and shown.
    pub fn as_str(self) -> &'static str {
        match self {
            AuditSource::Server => "server",
            AuditSource::Robot => "robot",
        }
    }
}

impl AuditOutcome {
    /// The name stored and shown.
    pub fn as_str(self) -> &'static str {
        match self {
            AuditOutcome::Applied => "applied",
            AuditOutcome::Rejected => "rejected",
            AuditOutcome::Invalid => "invalid",
            AuditOutcome::Pending => "pending",
            AuditOutcome::PushFailed => "push_failed",
            AuditOutcome::FleetDefault => "fleet_default",
            AuditOutcome::Drift => "drift",
            AuditOutcome::AcceptedReported => "accepted_reported",
            AuditOutcome::SetAside => "set_aside",
        }
    }
}

/// A robot's configuration intent as stored.
#[derive(Debug, Clone, PartialEq, FromRow)]
pub struct ConfigRow {
    /// The change asked for last (a wire `ConfigProposal`, JSON).
    pub proposal: String,
    pub actor: String,
    pub t_ms: i64,
    /// Asked for and not yet confirmed.
    pub pending: bool,
    /// +1 per accepted change: the ETag.
    pub version: i64,
    /// The whole configuration the robot last confirmed (a wire `ConfigWire`, JSON), and its boot.
    pub confirmed: Option<String>,
    pub confirmed_boot: Option<String>,
    /// The whole configuration the robot must run (a wire `ConfigWire`, JSON): the desired state.
    pub expected: Option<String>,
}

/// One audit row to append.
#[derive(Debug, Clone, PartialEq)]
pub struct AuditRecord<'a> {
    pub robot_id: Option<i64>,
    pub t_ms: i64,
    pub actor: &'a str,
    pub old: Option<&'a str>,
    pub new: &'a str,
    pub outcome: AuditOutcome,
    pub detail: &'a str,
}

/// What a change stores besides its audit row.
#[derive(Debug, Clone, PartialEq)]
pub struct DesiredRecord<'a> {
    pub proposal: &'a str,
    pub actor: &'a str,
    pub t_ms: i64,
    pub pending: bool,
    pub version: i64,
    /// The whole configuration that follows (`ConfigWire` JSON), when it could be computed.
    pub expected: Option<&'a str>,
}

impl Db {
    /// A robot's configuration intent, if any change was ever asked for.
    pub async fn config_row(&self, robot_id: i64) -> Result<Option<ConfigRow>, DbError> {
        Ok(sqlx::query_as(
            "SELECT proposal, actor, t_ms, pending, version, confirmed, confirmed_boot, expected FROM desired_config \
             WHERE robot_id = ?",
        )
        .bind(robot_id)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// Every robot with a desired state: name, info, desired state, what it confirmed in which
    /// boot (the inputs of its drift).
    #[allow(clippy::type_complexity)]
    pub async fn drift_inputs(
        &self,
    ) -> Result<Vec<(String, Option<String>, String, Option<String>, Option<String>)>, DbError> {
        Ok(sqlx::query_as(
            "SELECT r.name, r.info_json, d.expected, d.confirmed, d.confirmed_boot FROM desired_config d \
             JOIN robots r ON r.id = d.robot_id WHERE d.expected IS NOT NULL ORDER BY r.name",
        )
        .fetch_all(&self.pool)
        .await?)
    }

    /// Online robots with a desired state that is not pending: those whose drift the reconciler
    /// checks, each with its row, in one query.
    pub async fn desired_online(&self) -> Result<Vec<(super::queries::Robot, ConfigRow)>, DbError> {
        #[derive(FromRow)]
        struct Joined {
            #[sqlx(flatten)]
            robot: super::queries::Robot,
            #[sqlx(flatten)]
            row: ConfigRow,
        }
        let rows: Vec<Joined> = sqlx::query_as(
            "SELECT r.id, r.name, r.online, r.last_seen_ms, r.app, r.profile, r.info_json, d.proposal, d.actor, \
             d.t_ms, d.pending, d.version, d.confirmed, d.confirmed_boot, d.expected FROM desired_config d \
             JOIN robots r ON r.id = d.robot_id WHERE r.online = 1 AND d.pending = 0 AND d.expected IS NOT NULL",
        )
        .fetch_all(&self.pool)
        .await?;
        Ok(rows.into_iter().map(|j| (j.robot, j.row)).collect())
    }

    /// Records a change to one robot in one transaction: the desired configuration (when given),
    /// what the robot confirmed (when it did: configuration JSON and boot), and the server's audit
    /// row (none when the robot applied it: its own event is the row, stored by the ingest).
    pub async fn record_change(
        &self,
        robot_id: i64,
        desired: Option<&DesiredRecord<'_>>,
        confirmed: Option<(&str, &str)>,
        pending: Option<bool>,
        audit: Option<&AuditRecord<'_>>,
    ) -> Result<(), DbError> {
        let mut tx = self.pool.begin().await?;
        if let Some(d) = desired {
            sqlx::query(
                "INSERT INTO desired_config (robot_id, proposal, actor, t_ms, pending, version, expected) \
                 VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (robot_id) DO UPDATE SET proposal = excluded.proposal, \
                 actor = excluded.actor, t_ms = excluded.t_ms, pending = excluded.pending, \
                 version = excluded.version, expected = excluded.expected",
            )
            .bind(robot_id)
            .bind(d.proposal)
            .bind(d.actor)
            .bind(d.t_ms)
            .bind(d.pending)
            .bind(d.version)
            .bind(d.expected)
            .execute(&mut *tx)
            .await?;
        }
        if let Some(p) = pending {
            sqlx::query("UPDATE desired_config SET pending = ? WHERE robot_id = ?")
                .bind(p)
                .bind(robot_id)
                .execute(&mut *tx)
                .await?;
        }
        if let Some((config, boot)) = confirmed {
            sqlx::query("UPDATE desired_config SET confirmed = ?, confirmed_boot = ? WHERE robot_id = ?")
                .bind(config)
                .bind(boot)
                .bind(robot_id)
                .execute(&mut *tx)
                .await?;
        }
        if let Some(audit) = audit {
            insert_audit(&mut tx, audit).await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Appends one audit row.
    pub async fn audit(&self, audit: &AuditRecord<'_>) -> Result<(), DbError> {
        let mut conn = self.pool.acquire().await?;
        insert_audit(&mut conn, audit).await
    }
}

async fn insert_audit(conn: &mut sqlx::SqliteConnection, a: &AuditRecord<'_>) -> Result<(), DbError> {
    sqlx::query(
        "INSERT INTO config_audit (robot_id, t_ms, actor, old, new, outcome, detail, source) \
         VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(a.robot_id)
    .bind(a.t_ms)
    .bind(a.actor)
    .bind(a.old)
    .bind(a.new)
    .bind(a.outcome)
    .bind(a.detail)
    .bind(AuditSource::Server)
    .execute(conn)
    .await?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Migration 0009 on a history written before it: each change the server pushed was there
    /// twice (the server's `applied` and the robot's `applied_on_robot`) and is there once after.
    #[tokio::test]
    async fn migration_0009_leaves_one_row_per_applied_change() {
        let dir = tempfile::tempdir().expect("dir");
        let db = Db::open(&format!("sqlite://{}?mode=rwc", dir.path().join("a.db").display())).await.expect("db");
        sqlx::query("INSERT INTO robots (id, name) VALUES (1, 'r1'), (2, 'r2')")
            .execute(db.pool())
            .await
            .expect("robots");
        // (robot, t_ms, outcome, new)
        let before: [(i64, i64, &str, &str); 7] = [
            (1, 1_000, "pending", "{\"a\":1}"),
            (1, 5_000, "applied", "{\"a\":1}"),          // the server's copy: goes
            (1, 4_990, "applied_on_robot", "{\"a\":1}"), // the robot's account: stays, renamed
            (1, 9_000, "applied", "{\"a\":2}"),          // no account from the robot: stays
            (1, 200_000, "applied", "{\"a\":1}"),        // the same configuration much later: stays
            (2, 5_000, "applied", "{\"a\":1}"),          // another robot: stays
            (2, 7_000, "applied_on_robot", "{\"b\":1}"), // a change not through the server: stays
        ];
        for (robot, t, outcome, new) in before {
            sqlx::query("INSERT INTO config_audit (robot_id, t_ms, actor, old, new, outcome, detail) VALUES (?, ?, 'x', NULL, ?, ?, '')")
                .bind(robot)
                .bind(t)
                .bind(new)
                .bind(outcome)
                .execute(db.pool())
                .await
                .expect("row");
        }
        sqlx::raw_sql(include_str!("../../../migrations/0009_one_audit_row_per_change.sql"))
            .execute(db.pool())
            .await
            .expect("migration");
        let after: Vec<(i64, i64, String)> =
            sqlx::query_as("SELECT robot_id, t_ms, outcome FROM config_audit ORDER BY robot_id, t_ms")
                .fetch_all(db.pool())
                .await
                .expect("rows");
        let expected = [
            (1, 1_000, "pending"),
            (1, 4_990, "applied"),
            (1, 9_000, "applied"),
            (1, 200_000, "applied"),
            (2, 5_000, "applied"),
            (2, 7_000, "applied"),
        ];
        let after: Vec<(i64, i64, &str)> = after.iter().map(|(r, t, o)| (*r, *t, o.as_str())).collect();
        assert_eq!(after, expected);
    }
}
