//! Fleet state over REST: robots, their series, probes, events, the energy surface, surveys,
//! estimates. Each handler parses its arguments, asks the service one question and serialises
//! the view it answers.

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extract::{ApiQuery, Operator, Reader};
use super::time_arg::{TimeArg, ms};
use crate::service::page::PageArgs;
use crate::service::robots::{DEFAULT_SPAN_MS, EventPage, Point, ProbePage, RobotPage, RobotView};
use crate::service::surface::{FleetEstimate, Leg, RobotEstimate, Surface, SurfaceArgs};
use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

/// Which page of the robots.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct RobotListQuery {
    /// The `next` of the previous page (opaque); default the first page.
    #[param(max_length = 64)]
    pub cursor: Option<String>,
    /// Robots per page: default 100, at most 1000.
    #[param(minimum = 1, maximum = 1000)]
    pub limit: Option<u32>,
}

/// Robots in name order, a page at a time (100 by default).
#[utoipa::path(get, path = "/robots", operation_id = "list_robots", tag = "fleet", params(RobotListQuery), responses(
    (status = 200, body = RobotPage, description = "a page of robots in name order; `next` is the cursor of the next page, `null` on the last"), (status = 401, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn list(
    State(s): State<AppState>,
    _r: Reader,
    ApiQuery(q): ApiQuery<RobotListQuery>,
) -> Result<Json<RobotPage>, ApiError> {
    Ok(Json(s.fleet.robots(&PageArgs { cursor: q.cursor, limit: q.limit }).await?))
}

/// One robot.
#[utoipa::path(get, path = "/robots/{id}", operation_id = "get_robot", tag = "fleet", params(("id" = String, Path)), responses(
    (status = 200, body = RobotView, description = "the robot: its state, configuration, today's energy and presence"), (status = 404, body = ErrorBody)))]
pub async fn one(State(s): State<AppState>, _r: Reader, Path(id): Path<String>) -> Result<Json<RobotView>, ApiError> {
    Ok(Json(s.fleet.robot(&id).await?))
}

/// A time range in Unix milliseconds.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct Range {
    /// Start (inclusive), Unix ms or RFC 3339; default an hour before `to`.
    #[param(inline, example = "2026-12-16T00:00:00Z")]
    pub from: Option<TimeArg>,
    /// End (exclusive), Unix ms or RFC 3339; default now.
    #[param(inline, example = "2026-12-17T00:00:00Z")]
    pub to: Option<TimeArg>,
    /// Bucket width in ms (telemetry only); default so that at most 500 points come back.
    #[param(minimum = 1, maximum = 4_102_444_800_000_i64)]
    pub step: Option<i64>,
}

/// A time range in Unix milliseconds and a page of what it holds, newest first.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct Span {
    /// Start (inclusive), Unix ms or RFC 3339; default an hour before `to`.
    #[param(inline, example = "2026-12-16T00:00:00Z")]
    pub from: Option<TimeArg>,
    /// End (exclusive), Unix ms or RFC 3339; default now.
    #[param(inline, example = "2026-12-17T00:00:00Z")]
    pub to: Option<TimeArg>,
    /// The `next` of the previous page (opaque); default the newest rows.
    #[param(max_length = 33, pattern = r"^[0-9]{1,13}\.[0-9]{1,19}$")]
    pub cursor: Option<String>,
    /// Rows per page: default 1000, at most 10,000.
    #[param(minimum = 1, maximum = 10_000)]
    pub limit: Option<u32>,
}

/// Telemetry over a range, averaged by the server into at most 5000 buckets.
#[utoipa::path(get, path = "/robots/{id}/telemetry", operation_id = "get_telemetry", tag = "fleet", params(("id" = String, Path), Range), responses(
    (status = 200, body = [Point], description = "the samples over the range, averaged into buckets of `step` ms (`resolution_ms` says the resolution where raw rows were pruned)"), (status = 422, body = ErrorBody), (status = 404, body = ErrorBody)))]
pub async fn telemetry(
    State(s): State<AppState>,
    _r: Reader,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<Range>,
) -> Result<Json<Vec<Point>>, ApiError> {
    // `to` is exclusive: by default the newest sample (stamped now) is in.
    let to = ms(q.to).or_else(|| Some((s.fleet.now_ms() + 1).min(crate::service::bounds::MAX_UNIX_MS)));
    let span = s.fleet.span(ms(q.from), to, DEFAULT_SPAN_MS)?;
    Ok(Json(s.fleet.telemetry(&id, span, q.step).await?))
}

/// Probes over a range, newest first, a page at a time.
#[utoipa::path(get, path = "/robots/{id}/probes", operation_id = "list_probes", tag = "fleet", params(("id" = String, Path), Span), responses(
    (status = 200, body = ProbePage, description = "a page of the probes, newest first"), (status = 404, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn probes(
    State(s): State<AppState>,
    _r: Reader,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<Span>,
) -> Result<Json<ProbePage>, ApiError> {
    let span = s.fleet.span(ms(q.from), span_end(&s, q.to), DEFAULT_SPAN_MS)?;
    Ok(Json(s.fleet.probes(&id, span, &PageArgs { cursor: q.cursor, limit: q.limit }).await?))
}

/// Events over a range, newest first, a page at a time.
#[utoipa::path(get, path = "/robots/{id}/events", operation_id = "list_events", tag = "fleet", params(("id" = String, Path), Span), responses(
    (status = 200, body = EventPage, description = "a page of the events, newest first"), (status = 404, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn events(
    State(s): State<AppState>,
    _r: Reader,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<Span>,
) -> Result<Json<EventPage>, ApiError> {
    let span = s.fleet.span(ms(q.from), span_end(&s, q.to), DEFAULT_SPAN_MS)?;
    Ok(Json(s.fleet.events(&id, span, &PageArgs { cursor: q.cursor, limit: q.limit }).await?))
}

/// A list's end: the one asked, or just after now (what was stored this millisecond is in).
fn span_end(s: &AppState, to: Option<TimeArg>) -> Option<i64> {
    ms(to).or_else(|| Some((s.fleet.now_ms() + 1).min(crate::service::bounds::MAX_UNIX_MS)))
}

/// Which part of the surface.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct SurfaceQuery {
    /// Entropy in bits: the scene (the range of probe entropies the robot saw) that holds it is
    /// served. Default: the robot's current entropy.
    #[param(minimum = 0, maximum = 64)]
    pub entropy: Option<f64>,
    /// Or an entropy range of your own, bits (both ends, inclusive).
    #[param(minimum = 0, maximum = 64)]
    pub entropy_from: Option<f64>,
    #[param(minimum = 0, maximum = 64)]
    pub entropy_to: Option<f64>,
    /// App; default the robot's.
    #[param(max_length = 64)]
    pub app: Option<String>,
    /// Only probes since this Unix ms.
    #[param(minimum = 0, maximum = 4_102_444_800_000_i64)]
    pub since: Option<i64>,
}

impl From<SurfaceQuery> for SurfaceArgs {
    fn from(q: SurfaceQuery) -> SurfaceArgs {
        SurfaceArgs {
            entropy: q.entropy,
            entropy_from: q.entropy_from,
            entropy_to: q.entropy_to,
            app: q.app,
            since: q.since,
        }
    }
}

/// The energy surface: every grid cell with mean J/m, throughput and sample count, the frontier and
/// the optimum.
#[utoipa::path(get, path = "/robots/{id}/surface", operation_id = "get_surface", tag = "fleet", params(("id" = String, Path), SurfaceQuery), responses(
    (status = 200, body = Surface, description = "the measured cells, the lossless frontier and the optimum"), (status = 404, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn surface(
    State(s): State<AppState>,
    _r: Reader,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<SurfaceQuery>,
) -> Result<Json<Surface>, ApiError> {
    Ok(Json(s.fleet.surface(&id, &q.into()).await?))
}

/// A survey accepted by the robot.
#[derive(Debug, Serialize, ToSchema)]
pub struct SurveyStarted {
    pub robot: String,
    pub detail: String,
}

/// Asks the robot to sweep its whole grid (progress arrives as `survey_progress` events).
#[utoipa::path(post, path = "/robots/{id}/survey", operation_id = "start_survey", tag = "configuration", params(("id" = String, Path)), responses(
    (status = 202, body = SurveyStarted, description = "the robot started its survey"),
    (status = 409, body = ErrorBody, description = "the robot is offline or refused the survey; the body says why"),
    (status = 403, body = ErrorBody), (status = 504, body = ErrorBody, description = "the robot did not answer")))]
pub async fn survey(
    State(s): State<AppState>,
    Operator(op): Operator,
    Path(id): Path<String>,
) -> Result<(StatusCode, Json<SurveyStarted>), ApiError> {
    let detail = s.fleet.survey(&id, &op.name).await?;
    Ok((StatusCode::ACCEPTED, Json(SurveyStarted { robot: id, detail })))
}

/// A mission leg.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct LegQuery {
    /// Expected entropy of the leg (bits): only probes of the scene that holds it count.
    #[param(minimum = 0, maximum = 64, example = 6.5)]
    pub entropy: f64,
    /// Length of the leg (m).
    #[param(exclusive_minimum = 0, maximum = 10_000_000, example = 250.0)]
    pub distance_m: f64,
    /// App the robot will run; default its current one. Only probes of this app count.
    #[param(max_length = 64)]
    pub app: Option<String>,
    /// Rank offline robots too (fleet estimate); default false.
    pub include_offline: Option<bool>,
}

impl From<LegQuery> for Leg {
    fn from(q: LegQuery) -> Leg {
        Leg {
            entropy: q.entropy,
            distance_m: q.distance_m,
            app: q.app,
            include_offline: q.include_offline == Some(true),
        }
    }
}

/// The mission planner's estimate for one robot: the cheapest configuration it measured without
/// loss in the same app and scene, J/m, energy and time for the leg, the source, samples and a
/// confidence. 422 with the reason when it measured nothing that applies.
#[utoipa::path(get, path = "/robots/{id}/estimate", operation_id = "estimate_leg", tag = "planning", params(("id" = String, Path), LegQuery), responses(
    (status = 200, body = RobotEstimate, description = "the robot's cheapest lossless configuration for the leg, with its energy, time and confidence"),
    (status = 422, body = ErrorBody, description = "an argument is out of bounds, or nothing the robot measured applies to the leg; the body says which (and the scenes it measured)"),
    (status = 404, body = ErrorBody)))]
pub async fn estimate(
    State(s): State<AppState>,
    _r: Reader,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<LegQuery>,
) -> Result<Json<RobotEstimate>, ApiError> {
    Ok(Json(s.fleet.estimate(&id, &q.into()).await?))
}

/// Robots ranked for a leg, cheapest first, from each one's own measurements of the same app and
/// scene; offline robots only with `include_offline=true`. Robots without an estimate are listed
/// apart with the reason; 422 when no robot has one.
#[utoipa::path(get, path = "/fleet/estimate", operation_id = "estimate_fleet_leg", tag = "planning", params(LegQuery), responses(
    (status = 200, body = FleetEstimate, description = "the robots ranked for the leg, cheapest first, and those without an estimate with the reason"),
    (status = 422, body = ErrorBody, description = "an argument is out of bounds, or no robot has an estimate for the leg; the body says which")))]
pub async fn fleet_estimate(
    State(s): State<AppState>,
    _r: Reader,
    ApiQuery(q): ApiQuery<LegQuery>,
) -> Result<Json<FleetEstimate>, ApiError> {
    Ok(Json(s.fleet.fleet_estimate(&q.into()).await?))
}
