//! Remote configuration: desired, reported and pending per robot, fleet defaults, the audit.

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extract::{ApiJson, ApiQuery, Operator, Reader};
use super::time_arg::{TimeArg, ms};
use crate::db::config::AuditOutcome;
use crate::service::config::ChangeOutcome;
use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderName, StatusCode, header};
use axum::response::IntoResponse;
use proto::params::ParamsInput;
use proto::wire::{ConfigProposal, ConfigWire};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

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
    /// +1 per accepted change; also the `ETag` header, to send back as `If-Match`.
    pub version: i64,
}

fn etag(version: i64) -> [(HeaderName, String); 1] {
    [(header::ETAG, format!("\"{version}\""))]
}

/// The version an `If-Match` header names: `"3"` (or `W/"3"`); `*` matches any.
fn if_match(headers: &HeaderMap) -> Result<Option<i64>, ApiError> {
    let Some(v) = headers.get(header::IF_MATCH) else { return Ok(None) };
    let text = v.to_str().map_err(|_| ApiError::BadRequest("If-Match is not text".into()))?.trim();
    if text == "*" {
        return Ok(None);
    }
    let quoted = text.strip_prefix("W/").unwrap_or(text);
    let digits = quoted.strip_prefix('"').and_then(|q| q.strip_suffix('"')).unwrap_or(text);
    let bad = || ApiError::BadRequest(format!("If-Match must be a version from an ETag, like \"3\", got {text}"));
    if digits.is_empty() || digits.len() > 18 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad());
    }
    digits.parse().map(Some).map_err(|_| bad())
}

/// Desired, reported and pending configuration of a robot, with its version as `ETag`.
#[utoipa::path(get, path = "/robots/{id}/config", tag = "configuration", params(("id" = String, Path)), responses(
    (status = 200, body = ConfigState, headers(("ETag" = String, description = "the configuration's version"))),
    (status = 404, body = ErrorBody)))]
pub async fn get_robot(
    State(s): State<AppState>,
    _r: Reader,
    Path(id): Path<String>,
) -> Result<impl IntoResponse, ApiError> {
    let v = s.fleet.config_of(&id).await?;
    let version = v.version;
    let state = ConfigState {
        robot: v.robot,
        reported: v.reported,
        desired: v.desired,
        pending: v.pending,
        desired_by: v.desired_by,
        desired_at_ms: v.desired_at_ms,
        version,
    };
    Ok((etag(version), Json(state)))
}

/// The outcome of a change.
#[derive(Debug, Serialize, ToSchema)]
pub struct ConfigOutcome {
    /// `applied` (200) or `pending` (202, the robot is offline).
    pub outcome: String,
    #[schema(value_type = Option<Object>)]
    pub config: Option<ConfigWire>,
    pub detail: String,
    /// The configuration's version after the change (also the `ETag` header).
    pub version: i64,
}

/// Changes a robot's thresholds, safe values, controller or pin, one change at a time per robot.
/// With `If-Match` (a version from `ETag`) a change is refused (412) if another landed since.
/// 200 with the applied values once the robot confirms; 202 when it is offline or does not answer
/// (kept, and pushed until it does; `detail` says which); 422 when invalid, every bad field named
/// (nothing stored, nothing pushed); 409 when the robot refuses.
#[utoipa::path(put, path = "/robots/{id}/config", tag = "configuration", params(("id" = String, Path),
    ("If-Match" = Option<String>, Header, nullable = false, pattern = r#"^(\*|(W/)?"[0-9]{1,18}"|[0-9]{1,18})$"#, description = "the version read from ETag, or `*`")),
    request_body = ParamsInput, responses(
    (status = 200, body = ConfigOutcome), (status = 202, body = ConfigOutcome), (status = 422, body = ErrorBody),
    (status = 400, body = ErrorBody), (status = 404, body = ErrorBody), (status = 412, body = ErrorBody),
    (status = 415, body = ErrorBody), (status = 409, body = ErrorBody), (status = 401, body = ErrorBody),
    (status = 403, body = ErrorBody)))]
pub async fn put_robot(
    State(s): State<AppState>,
    Operator(op): Operator,
    Path(id): Path<String>,
    headers: HeaderMap,
    ApiJson(change): ApiJson<ParamsInput>,
) -> Result<impl IntoResponse, ApiError> {
    let expected = if_match(&headers)?;
    match s.fleet.change_config(&id, &op.name, &ConfigProposal::new(&op.name, change), expected).await? {
        ChangeOutcome::Applied { config, version } => Ok((
            StatusCode::OK,
            etag(version),
            Json(ConfigOutcome {
                outcome: "applied".into(),
                config: Some(config),
                detail: "confirmed by the robot".into(),
                version,
            }),
        )),
        ChangeOutcome::Pending { version, detail } => Ok((
            StatusCode::ACCEPTED,
            etag(version),
            Json(ConfigOutcome { outcome: "pending".into(), config: None, detail, version }),
        )),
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
#[utoipa::path(put, path = "/fleet/config", tag = "configuration", request_body = ParamsInput, responses(
    (status = 200, body = FleetConfig), (status = 422, body = ErrorBody), (status = 400, body = ErrorBody),
    (status = 415, body = ErrorBody), (status = 401, body = ErrorBody), (status = 403, body = ErrorBody)))]
pub async fn put_fleet(
    State(s): State<AppState>,
    Operator(op): Operator,
    ApiJson(change): ApiJson<ParamsInput>,
) -> Result<Json<FleetConfig>, ApiError> {
    s.fleet.set_defaults(&op.name, &ConfigProposal::new(&op.name, change)).await?;
    get_fleet(State(s), Reader(None)).await
}

/// Which audit rows.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct AuditQuery {
    /// Only this robot's rows.
    #[param(max_length = 64)]
    pub robot: Option<String>,
    /// Start (inclusive), Unix ms or RFC 3339; default 0.
    #[param(value_type = Option<String>, example = "2026-12-16T08:00:00Z", pattern = r"^([0-9]{1,13}|[0-9]{4}-[0-9]{2}-[0-9]{2}([Tt][0-9]{2}:[0-9]{2}:[0-9]{2}(\.[0-9]{1,9})?([Zz]|[+-][0-9]{2}:[0-9]{2}))?)$")]
    pub from: Option<TimeArg>,
    /// End (exclusive), Unix ms or RFC 3339; default no end.
    #[param(value_type = Option<String>, example = "2026-12-16T08:00:00Z", pattern = r"^([0-9]{1,13}|[0-9]{4}-[0-9]{2}-[0-9]{2}([Tt][0-9]{2}:[0-9]{2}:[0-9]{2}(\.[0-9]{1,9})?([Zz]|[+-][0-9]{2}:[0-9]{2}))?)$")]
    pub to: Option<TimeArg>,
}

/// One configuration change or rejection.
#[derive(Debug, Serialize, ToSchema)]
pub struct AuditEntry {
    pub robot: Option<String>,
    pub t_ms: i64,
    pub actor: String,
    pub old: Option<String>,
    pub new: String,
    /// applied, rejected, invalid, pending, push_failed, fleet_default, applied_on_robot
    #[schema(value_type = String)]
    pub outcome: AuditOutcome,
    pub detail: String,
}

/// Every configuration change and rejection with actor, time, old, new and outcome.
#[utoipa::path(get, path = "/audit", tag = "configuration", params(AuditQuery), responses((status = 200, body = [AuditEntry])))]
pub async fn audit(
    State(s): State<AppState>,
    _r: Reader,
    ApiQuery(q): ApiQuery<AuditQuery>,
) -> Result<Json<Vec<AuditEntry>>, ApiError> {
    super::bounds::Check::default()
        .text("robot", q.robot.as_deref(), proto::wire::MAX_ID_LEN)
        .time("from", ms(q.from))
        .time("to", ms(q.to))
        .done()?;
    let to = ms(q.to).unwrap_or(i64::MAX);
    let rows = s.db.audit_rows(q.robot.as_deref(), ms(q.from).unwrap_or(0), to, 10_000).await?;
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
