//! Remote configuration: desired, reported and pending per robot, fleet defaults, the audit.

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extract::{ApiJson, ApiQuery, Operator, Reader};
use super::time_arg::{TimeArg, ms};
use crate::service::audit::{AuditPage, FleetConfig};
use crate::service::config::{ChangeOutcome, ConfigView};
use crate::service::page::PageArgs;
use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderName, StatusCode, header};
use axum::response::IntoResponse;
use proto::params::ParamsInput;
use proto::wire::{ConfigProposal, ConfigWire};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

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

/// Desired beside reported configuration of a robot, its drift (fields where the robot runs other
/// values than desired), whether a change is pending, and its version as `ETag`.
#[utoipa::path(get, path = "/robots/{id}/config", operation_id = "get_robot_config", tag = "configuration", params(("id" = String, Path)), responses(
    (status = 200, body = ConfigView, description = "desired beside reported configuration, drift and version", headers(("ETag" = String, description = "the configuration's version, for `If-Match`"))),
    (status = 404, body = ErrorBody)))]
pub async fn get_robot(
    State(s): State<AppState>,
    _r: Reader,
    Path(id): Path<String>,
) -> Result<impl IntoResponse, ApiError> {
    let v = s.fleet.config_of(&id).await?;
    Ok((etag(v.version), Json(v)))
}

/// Makes what the robot runs now its desired configuration ("accept what the robot runs"): its
/// drift ends without a push, audited as `accepted_reported`. `If-Match` as for a change.
#[utoipa::path(post, path = "/robots/{id}/config/accept", operation_id = "accept_reported_config", tag = "configuration", params(("id" = String, Path),
    ("If-Match" = Option<String>, Header, nullable = false, pattern = r#"^(\*|(W/)?"[0-9]{1,18}"|[0-9]{1,18})$"#, description = "the version read from ETag, or `*`")),
    responses(
    (status = 200, body = ConfigView, description = "what the robot runs is now its desired configuration", headers(("ETag" = String, description = "the configuration's new version"))),
    (status = 400, body = ErrorBody), (status = 404, body = ErrorBody),
    (status = 409, body = ErrorBody, description = "the robot has reported no grid or no usable configuration yet; the body says which"),
    (status = 412, body = ErrorBody, description = "the configuration changed since the version in `If-Match`"), (status = 401, body = ErrorBody), (status = 403, body = ErrorBody)))]
pub async fn accept_reported(
    State(s): State<AppState>,
    Operator(op): Operator,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<impl IntoResponse, ApiError> {
    let v = s.fleet.accept_reported(&id, &op.name, if_match(&headers)?).await?;
    Ok((etag(v.version), Json(v)))
}

/// The outcome of a change.
#[derive(Debug, Serialize, ToSchema)]
pub struct ConfigOutcome {
    /// `applied` (200), `pending` (202: the robot is offline or did not answer) or `drift` (202:
    /// it answered "applied" but runs other values; kept and pushed again).
    pub outcome: String,
    /// What the robot says it runs (none while pending).
    #[schema(value_type = Option<Object>)]
    pub config: Option<ConfigWire>,
    pub detail: String,
    /// The fields the robot does not run as asked (`drift` only).
    pub drift: Vec<&'static str>,
    /// The configuration's version after the change (also the `ETag` header).
    pub version: i64,
}

/// Changes a robot's thresholds, safe values, controller or pin, one change at a time per robot.
/// With `If-Match` (a version from `ETag`) a change is refused (412) if another landed since.
/// 200 with the applied values once the robot confirms and runs every value as asked; 202 when it
/// is offline or does not answer, or answers with other values (`drift`): kept, and pushed until
/// it runs them (`detail` says which); 422 when invalid, every bad field named
/// (nothing stored, nothing pushed); 409 when the robot refuses.
#[utoipa::path(put, path = "/robots/{id}/config", operation_id = "put_robot_config", tag = "configuration", params(("id" = String, Path),
    ("If-Match" = Option<String>, Header, nullable = false, pattern = r#"^(\*|(W/)?"[0-9]{1,18}"|[0-9]{1,18})$"#, description = "the version read from ETag, or `*`")),
    request_body(content = ParamsInput, description = "the values to change; those absent stay as they are",
        example = json!({"controller": "frontier", "throughput_min": 0.95})),
    responses(
    (status = 200, body = ConfigOutcome, description = "applied: the robot confirmed and runs every value as asked", headers(("ETag" = String, description = "the configuration's new version"))),
    (status = 202, body = ConfigOutcome, description = "kept and pushed until the robot runs it: it is offline, did not answer, or runs other values (`outcome`, `detail`)", headers(("ETag" = String, description = "the configuration's new version"))),
    (status = 422, body = ErrorBody), (status = 400, body = ErrorBody), (status = 404, body = ErrorBody),
    (status = 412, body = ErrorBody, description = "another change landed since the version in `If-Match`; read the configuration again"),
    (status = 415, body = ErrorBody), (status = 409, body = ErrorBody, description = "the robot refused the change, or has reported no grid yet; the body names the field and why"), (status = 401, body = ErrorBody),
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
                detail: "confirmed by the robot, every value as asked".into(),
                drift: Vec::new(),
                version,
            }),
        )),
        ChangeOutcome::Pending { version, detail } => Ok((
            StatusCode::ACCEPTED,
            etag(version),
            Json(ConfigOutcome { outcome: "pending".into(), config: None, detail, drift: Vec::new(), version }),
        )),
        ChangeOutcome::Drift { version, config, fields, detail } => Ok((
            StatusCode::ACCEPTED,
            etag(version),
            Json(ConfigOutcome { outcome: "drift".into(), config: Some(config), detail, drift: fields, version }),
        )),
    }
}

/// The defaults pushed to robots that join.
#[utoipa::path(get, path = "/fleet/config", operation_id = "get_fleet_config", tag = "configuration", responses((status = 200, body = FleetConfig, description = "the defaults a robot that joins is given")))]
pub async fn get_fleet(State(s): State<AppState>, _r: Reader) -> Result<Json<FleetConfig>, ApiError> {
    Ok(Json(s.fleet.fleet_config().await?))
}

/// Sets the defaults for robots that join. Checked against ranges that hold for any robot; values
/// tied to a grid (safe frequency and speed, pin) are checked by each robot when it joins.
#[utoipa::path(put, path = "/fleet/config", operation_id = "put_fleet_config", tag = "configuration",
    request_body(content = ParamsInput, description = "the defaults to change; those absent stay as they are",
        example = json!({"controller": "frontier"})),
    responses(
    (status = 200, body = FleetConfig, description = "the new defaults (robots already in the fleet keep their own)"), (status = 422, body = ErrorBody), (status = 400, body = ErrorBody),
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
    #[param(inline, example = "2026-12-16T00:00:00Z")]
    pub from: Option<TimeArg>,
    /// End (exclusive), Unix ms or RFC 3339; default no end.
    #[param(inline, example = "2026-12-17T00:00:00Z")]
    pub to: Option<TimeArg>,
    /// The `next` of the previous page (opaque); default the newest rows.
    #[param(max_length = 33, pattern = r"^[0-9]{1,13}\.[0-9]{1,19}$")]
    pub cursor: Option<String>,
    /// Rows per page: default 1000, at most 10,000.
    #[param(minimum = 1, maximum = 10_000)]
    pub limit: Option<u32>,
}

/// Configuration changes and rejections with actor, time, old, new and outcome, newest first, a
/// page at a time.
#[utoipa::path(get, path = "/audit", operation_id = "list_audit", tag = "configuration", params(AuditQuery), responses(
    (status = 200, body = AuditPage, description = "a page of the audit, newest first"), (status = 401, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn audit(
    State(s): State<AppState>,
    _r: Reader,
    ApiQuery(q): ApiQuery<AuditQuery>,
) -> Result<Json<AuditPage>, ApiError> {
    // Default: the whole history (its newest rows first).
    let span = s.fleet.span(
        Some(ms(q.from).unwrap_or(0)),
        Some(ms(q.to).unwrap_or(crate::service::bounds::MAX_UNIX_MS)),
        0,
    )?;
    let page = PageArgs { cursor: q.cursor, limit: q.limit };
    Ok(Json(s.fleet.audit(q.robot.as_deref(), span, &page).await?))
}
