//! Remote configuration: desired, reported and pending per robot, fleet defaults, the audit.

use super::AppState;
use super::error::{ApiError, ErrorBody, FieldError};
use super::extract::{ApiJson, ApiQuery, Operator, Reader};
use super::robots::{find, info};
use crate::push::{self, PushError};
use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use proto::clock::now_ms;
use proto::wire::{ConfigProposal, ConfigReply, ConfigWire, PinnedWire, SCHEMA_VERSION};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

/// A configuration change: any subset of the thresholds, safe values, controller and pin.
#[derive(Debug, Clone, Default, Deserialize, Serialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ConfigChange {
    pub controller: Option<String>,
    pub entropy_threshold: Option<f64>,
    pub energy_threshold: Option<f64>,
    pub settle_ms: Option<u64>,
    pub measure_ms: Option<u64>,
    pub grace_ms: Option<u64>,
    pub throughput_min: Option<f64>,
    pub safe_freq_khz: Option<u32>,
    pub safe_speed_mps: Option<f64>,
    /// `{"freq_khz", "speed_mps"}` to pin, `null` to unpin, absent to leave as is.
    #[serde(default, with = "proto::wire::double_option", skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub pinned: Option<Option<PinnedWire>>,
}

impl ConfigChange {
    fn proposal(&self, actor: &str) -> ConfigProposal {
        ConfigProposal {
            schema: SCHEMA_VERSION,
            actor: Some(actor.to_owned()),
            controller: self.controller.clone(),
            entropy_threshold: self.entropy_threshold,
            energy_threshold: self.energy_threshold,
            settle_ms: self.settle_ms,
            measure_ms: self.measure_ms,
            grace_ms: self.grace_ms,
            throughput_min: self.throughput_min,
            safe_freq_khz: self.safe_freq_khz,
            safe_speed_mps: self.safe_speed_mps,
            pinned: self.pinned,
        }
    }
}

/// A robot's configuration state.
#[derive(Debug, Serialize, ToSchema)]
pub struct ConfigState {
    pub robot: String,
    /// What the robot last reported.
    #[schema(value_type = Option<Object>)]
    pub reported: Option<ConfigWire>,
    /// What an operator asked for last.
    #[schema(value_type = Option<Object>)]
    pub desired: Option<serde_json::Value>,
    /// Asked for and not yet confirmed (the robot is offline).
    pub pending: bool,
    pub desired_by: Option<String>,
    pub desired_at_ms: Option<i64>,
}

async fn state_of(s: &AppState, id: &str) -> Result<ConfigState, ApiError> {
    let r = find(s, id).await?;
    let d = s.db.desired(r.id).await?;
    Ok(ConfigState {
        robot: r.name.clone(),
        reported: info(&r).map(|i| i.config),
        desired: d.as_ref().and_then(|d| serde_json::from_str(&d.proposal).ok()),
        pending: d.as_ref().is_some_and(|d| d.pending),
        desired_by: d.as_ref().map(|d| d.actor.clone()),
        desired_at_ms: d.as_ref().map(|d| d.t_ms),
    })
}

/// Desired, reported and pending configuration of a robot.
#[utoipa::path(get, path = "/robots/{id}/config", tag = "configuration", params(("id" = String, Path)), responses(
    (status = 200, body = ConfigState), (status = 404, body = ErrorBody)))]
pub async fn get_robot(
    State(s): State<AppState>,
    _r: Reader,
    Path(id): Path<String>,
) -> Result<Json<ConfigState>, ApiError> {
    Ok(Json(state_of(&s, &id).await?))
}

/// Validates a change against the robot's grid and reported configuration (every bad field named).
fn validate(change: &ConfigChange, reported: &ConfigWire, grid: &proto::grid::Grid) -> Result<(), ApiError> {
    let base = reported.to_params(grid).map_err(|e| ApiError::Internal(format!("reported configuration: {e}")))?;
    let proposal = change.proposal("check");
    let input = proposal.to_input();
    // Field by field, so that every invalid field is reported at once.
    let mut fields = Vec::new();
    let single = |f: &dyn Fn(&mut proto::params::ParamsInput)| {
        let mut one = proto::params::ParamsInput::default();
        f(&mut one);
        base.with(&one, grid).err()
    };
    let checks: [Option<proto::params::ParamError>; 10] = [
        single(&|i| i.controller = input.controller.clone()),
        single(&|i| i.entropy_threshold = input.entropy_threshold),
        single(&|i| i.energy_threshold = input.energy_threshold),
        single(&|i| i.settle_ms = input.settle_ms),
        single(&|i| i.measure_ms = input.measure_ms),
        single(&|i| i.grace_ms = input.grace_ms),
        single(&|i| i.throughput_min = input.throughput_min),
        single(&|i| i.safe_freq_khz = input.safe_freq_khz),
        single(&|i| i.safe_speed_mps = input.safe_speed_mps),
        single(&|i| i.pinned = input.pinned),
    ];
    for e in checks.into_iter().flatten() {
        fields.push(FieldError { field: e.field().to_owned(), message: e.to_string() });
    }
    if change.controller.as_deref() == Some("oracle") && !fields.iter().any(|f| f.field == "controller") {
        fields.push(FieldError {
            field: "controller".into(),
            message: "oracle reads the simulator's model and cannot be chosen remotely".into(),
        });
    }
    if fields.is_empty() { Ok(()) } else { Err(ApiError::Invalid(fields)) }
}

/// The outcome of a change.
#[derive(Debug, Serialize, ToSchema)]
pub struct ConfigOutcome {
    /// `applied` (200) or `pending` (202, the robot is offline).
    pub outcome: String,
    #[schema(value_type = Option<Object>)]
    pub config: Option<ConfigWire>,
    pub detail: String,
}

/// Changes a robot's thresholds, safe values, controller or pin. 200 with the applied values once
/// the robot confirms; 202 when it is offline (pushed when it returns); 422 when invalid (nothing
/// stored, nothing pushed); 409 when the robot refuses; 504 when it does not answer.
#[utoipa::path(put, path = "/robots/{id}/config", tag = "configuration", params(("id" = String, Path)),
    request_body = ConfigChange, responses(
    (status = 200, body = ConfigOutcome), (status = 202, body = ConfigOutcome), (status = 422, body = ErrorBody),
    (status = 409, body = ErrorBody), (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
    (status = 504, body = ErrorBody)))]
pub async fn put_robot(
    State(s): State<AppState>,
    Operator(op): Operator,
    Path(id): Path<String>,
    ApiJson(change): ApiJson<ConfigChange>,
) -> Result<(StatusCode, Json<ConfigOutcome>), ApiError> {
    let r = find(&s, &id).await?;
    let info = info(&r).ok_or_else(|| ApiError::Conflict {
        field: "robot".into(),
        reason: "the robot has not reported its grid yet".into(),
    })?;
    let grid = info.grid();
    // Stored as the wire proposal, so the reconciler can push it as it is.
    let new = serde_json::to_string(&change.proposal(&op.name)).unwrap_or_default();
    let old = serde_json::to_string(&info.config).ok();
    if let Err(e) = validate(&change, &info.config, &grid) {
        let detail = match &e {
            ApiError::Invalid(f) => f.iter().map(|f| f.message.clone()).collect::<Vec<_>>().join("; "),
            _ => String::new(),
        };
        s.db.audit(Some(r.id), now_ms(), &op.name, old.as_deref(), &new, "invalid", &detail).await?;
        return Err(e);
    }
    if !r.online {
        s.db.set_desired(r.id, &new, &op.name, now_ms(), true).await?;
        s.db.audit(
            Some(r.id),
            now_ms(),
            &op.name,
            old.as_deref(),
            &new,
            "pending",
            "robot offline: pushed when it returns",
        )
        .await?;
        return Ok((
            StatusCode::ACCEPTED,
            Json(ConfigOutcome {
                outcome: "pending".into(),
                config: None,
                detail: "the robot is offline; the change is kept and pushed when it returns".into(),
            }),
        ));
    }
    match push::push(&s.session, &r.name, &change.proposal(&op.name)).await {
        Ok(ConfigReply::Applied { config, .. }) => {
            s.db.set_desired(r.id, &new, &op.name, now_ms(), false).await?;
            let applied = serde_json::to_string(&config).unwrap_or_default();
            s.db.audit(Some(r.id), now_ms(), &op.name, old.as_deref(), &applied, "applied", "confirmed by the robot")
                .await?;
            Ok((
                StatusCode::OK,
                Json(ConfigOutcome {
                    outcome: "applied".into(),
                    config: Some(config),
                    detail: "confirmed by the robot".into(),
                }),
            ))
        }
        Ok(ConfigReply::Rejected { field, reason, .. }) => {
            s.db.audit(Some(r.id), now_ms(), &op.name, old.as_deref(), &new, "rejected", &format!("{field}: {reason}"))
                .await?;
            Err(ApiError::Conflict { field, reason })
        }
        Err(PushError::Timeout(t)) => {
            // Kept as desired: the reconciler retries.
            s.db.set_desired(r.id, &new, &op.name, now_ms(), true).await?;
            s.db.audit(
                Some(r.id),
                now_ms(),
                &op.name,
                old.as_deref(),
                &new,
                "pending",
                "the robot did not answer; retried",
            )
            .await?;
            Err(ApiError::Timeout(format!("the robot did not answer within {t:?}; the change is kept and retried")))
        }
        Err(e) => Err(ApiError::Internal(e.to_string())),
    }
}

/// Fleet defaults.
#[derive(Debug, Serialize, ToSchema)]
pub struct FleetConfig {
    #[schema(value_type = Option<Object>)]
    pub defaults: Option<serde_json::Value>,
    pub set_by: Option<String>,
    pub set_at_ms: Option<i64>,
}

/// The defaults pushed to robots that join.
#[utoipa::path(get, path = "/fleet/config", tag = "configuration", responses((status = 200, body = FleetConfig)))]
pub async fn get_fleet(State(s): State<AppState>, _r: Reader) -> Result<Json<FleetConfig>, ApiError> {
    let f = s.db.fleet_config().await?;
    Ok(Json(FleetConfig {
        defaults: f.as_ref().and_then(|f| serde_json::from_str(&f.proposal).ok()),
        set_by: f.as_ref().map(|f| f.actor.clone()),
        set_at_ms: f.as_ref().map(|f| f.t_ms),
    }))
}

/// Sets the defaults for robots that join. Checked against ranges that hold for any robot; values
/// tied to a grid (safe frequency and speed, pin) are checked by each robot when it joins.
#[utoipa::path(put, path = "/fleet/config", tag = "configuration", request_body = ConfigChange, responses(
    (status = 200, body = FleetConfig), (status = 422, body = ErrorBody), (status = 403, body = ErrorBody)))]
pub async fn put_fleet(
    State(s): State<AppState>,
    Operator(op): Operator,
    ApiJson(change): ApiJson<ConfigChange>,
) -> Result<Json<FleetConfig>, ApiError> {
    // A wide grid that accepts any frequency or speed a robot could have is not possible; so only
    // the grid-free fields are validated here, against a throwaway one-cell grid.
    let grid_free = ConfigChange { safe_freq_khz: None, safe_speed_mps: None, pinned: None, ..change.clone() };
    let grid =
        proto::grid::Grid { freqs: vec![proto::units::Khz(1)], speeds: vec![proto::units::MetresPerSecond(1.0)] };
    let base = ConfigWire::from_params(
        &proto::params::ControlParams::defaults(&grid, proto::params::ControllerKind::Frontier),
        &grid,
    );
    let new = serde_json::to_string(&change.proposal(&op.name)).unwrap_or_default();
    if let Err(e) = validate(&grid_free, &base, &grid) {
        s.db.audit(None, now_ms(), &op.name, None, &new, "invalid", "fleet defaults").await?;
        return Err(e);
    }
    s.db.set_fleet_config(&new, &op.name, now_ms()).await?;
    s.db.audit(None, now_ms(), &op.name, None, &new, "fleet_default", "defaults for robots that join").await?;
    get_fleet(State(s), Reader(None)).await
}

/// Which audit rows.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
pub struct AuditQuery {
    pub robot: Option<String>,
    pub from: Option<i64>,
    pub to: Option<i64>,
}

/// One configuration change or rejection.
#[derive(Debug, Serialize, ToSchema)]
pub struct AuditEntry {
    pub robot: Option<String>,
    pub t_ms: i64,
    pub actor: String,
    pub old: Option<String>,
    pub new: String,
    pub outcome: String,
    pub detail: String,
}

/// Every configuration change and rejection with actor, time, old, new and outcome.
#[utoipa::path(get, path = "/audit", tag = "configuration", params(AuditQuery), responses((status = 200, body = [AuditEntry])))]
pub async fn audit(
    State(s): State<AppState>,
    _r: Reader,
    ApiQuery(q): ApiQuery<AuditQuery>,
) -> Result<Json<Vec<AuditEntry>>, ApiError> {
    let to = q.to.unwrap_or(i64::MAX);
    let rows = s.db.audit_rows(q.robot.as_deref(), q.from.unwrap_or(0), to, 10_000).await?;
    Ok(Json(
        rows.into_iter()
            .map(|a| AuditEntry {
                robot: a.robot,
                t_ms: a.t_ms,
                actor: a.actor,
                old: a.old,
                new: a.new,
                outcome: a.outcome,
                detail: a.detail,
            })
            .collect(),
    ))
}
