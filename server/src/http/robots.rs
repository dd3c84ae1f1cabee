//! Fleet state: robots, their series, probes, events, the energy surface, surveys, estimates.

use super::AppState;
use super::bounds;
use super::error::{ApiError, ErrorBody};
use super::extract::{ApiQuery, Operator, Reader};
use super::time_arg::{TimeArg, ms};
use crate::analysis::{self, Estimate, Scene, SurfaceCell};
use crate::db::overview::OverviewRow;
use crate::db::queries::Robot;
use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use proto::clock::now_ms;
use proto::wire::{ConfigWire, Info};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

/// The most points a series returns.
pub const MAX_POINTS: i64 = 5000;

/// A robot as the fleet overview shows it.
#[derive(Debug, Serialize, ToSchema)]
pub struct RobotView {
    pub id: String,
    pub online: bool,
    pub last_seen_ms: Option<i64>,
    pub app: Option<String>,
    pub profile: Option<String>,
    pub controller: Option<String>,
    pub phase: Option<String>,
    /// Configuration in force: CPU frequency and target speed.
    pub freq_khz: Option<i64>,
    pub speed_mps: Option<f64>,
    pub entropy_bits: Option<f64>,
    pub throughput: Option<f64>,
    pub cpu_w: Option<f64>,
    pub motor_w: Option<f64>,
    pub base_w: Option<f64>,
    /// Time of the newest sample.
    pub t_ms: Option<i64>,
    /// Energy over distance of the last minute of telemetry.
    pub j_per_m_last_minute: Option<f64>,
    /// Energy since midnight UTC, the distance of the samples that measured it, and all distance.
    pub energy_today_j: f64,
    pub energy_distance_today_m: f64,
    pub distance_today_m: f64,
    pub energy_total_j: Option<f64>,
    pub distance_total_m: Option<f64>,
    /// Reported thresholds and safe values.
    #[schema(value_type = Object)]
    pub config: Option<ConfigWire>,
    pub freqs_khz: Vec<u32>,
    pub speeds_mps: Vec<f64>,
}

pub(super) fn info(r: &Robot) -> Option<Info> {
    r.info_json.as_deref().and_then(|j| serde_json::from_str(j).ok())
}

pub(super) async fn find(state: &AppState, id: &str) -> Result<Robot, ApiError> {
    state.db.robot(id).await?.ok_or_else(|| ApiError::NotFound(format!("no robot {id:?}")))
}

pub(super) fn view(o: OverviewRow) -> RobotView {
    let info = info(&o.robot);
    let r = o.robot;
    let (e, d) = (o.minute_energy_j.unwrap_or(0.0), o.minute_energy_distance_m.unwrap_or(0.0));
    RobotView {
        id: r.name,
        online: r.online,
        last_seen_ms: r.last_seen_ms,
        app: r.app,
        profile: r.profile,
        controller: o.controller,
        phase: o.phase,
        freq_khz: o.freq_khz,
        speed_mps: o.speed_target_mps,
        entropy_bits: o.entropy_bits,
        throughput: o.throughput_mean,
        cpu_w: o.cpu_w,
        motor_w: o.motor_w,
        base_w: o.base_w,
        t_ms: o.t_ms,
        j_per_m_last_minute: (d > 0.0).then(|| e / d),
        energy_today_j: o.day_energy_j.unwrap_or(0.0),
        energy_distance_today_m: o.day_energy_distance_m.unwrap_or(0.0),
        distance_today_m: o.day_distance_m.unwrap_or(0.0),
        energy_total_j: o.energy_total_j,
        distance_total_m: o.distance_total_m,
        config: info.as_ref().map(|i| i.config.clone()),
        freqs_khz: info.as_ref().map(|i| i.freqs_khz.clone()).unwrap_or_default(),
        speeds_mps: info.as_ref().map(|i| i.speeds_mps.clone()).unwrap_or_default(),
    }
}

/// The fleet overview (one query): every robot, or the one named.
pub(super) async fn overview(state: &AppState, name: Option<&str>) -> Result<Vec<OverviewRow>, ApiError> {
    let now = now_ms();
    Ok(state.db.overview(name, now - 60_000, now - now.rem_euclid(86_400_000)).await?)
}

/// Every robot of the fleet.
#[utoipa::path(get, path = "/robots", tag = "fleet", responses(
    (status = 200, body = [RobotView]), (status = 401, body = ErrorBody)))]
pub async fn list(State(s): State<AppState>, _r: Reader) -> Result<Json<Vec<RobotView>>, ApiError> {
    Ok(Json(overview(&s, None).await?.into_iter().map(view).collect()))
}

/// One robot.
#[utoipa::path(get, path = "/robots/{id}", tag = "fleet", params(("id" = String, Path)), responses(
    (status = 200, body = RobotView), (status = 404, body = ErrorBody)))]
pub async fn one(State(s): State<AppState>, _r: Reader, Path(id): Path<String>) -> Result<Json<RobotView>, ApiError> {
    let row = overview(&s, Some(&id)).await?.pop().ok_or_else(|| ApiError::NotFound(format!("no robot {id:?}")))?;
    Ok(Json(view(row)))
}

/// A time range in Unix milliseconds.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct Range {
    /// Start (inclusive), Unix ms or RFC 3339; default an hour before `to`.
    #[param(value_type = Option<String>, example = "2026-12-16T08:00:00Z", pattern = r"^([0-9]{1,13}|[0-9]{4}-[0-9]{2}-[0-9]{2}([Tt][0-9]{2}:[0-9]{2}:[0-9]{2}(\.[0-9]{1,9})?([Zz]|[+-][0-9]{2}:[0-9]{2}))?)$")]
    pub from: Option<TimeArg>,
    /// End (exclusive), Unix ms or RFC 3339; default now.
    #[param(value_type = Option<String>, example = "2026-12-16T08:00:00Z", pattern = r"^([0-9]{1,13}|[0-9]{4}-[0-9]{2}-[0-9]{2}([Tt][0-9]{2}:[0-9]{2}:[0-9]{2}(\.[0-9]{1,9})?([Zz]|[+-][0-9]{2}:[0-9]{2}))?)$")]
    pub to: Option<TimeArg>,
    /// Bucket width in ms (telemetry only); default so that at most 500 points come back.
    #[param(minimum = 1, maximum = 4_102_444_800_000_i64)]
    pub step: Option<i64>,
}

/// A time range in Unix milliseconds, without buckets.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct Span {
    /// Start (inclusive), Unix ms or RFC 3339; default an hour before `to`.
    #[param(value_type = Option<String>, example = "2026-12-16T08:00:00Z", pattern = r"^([0-9]{1,13}|[0-9]{4}-[0-9]{2}-[0-9]{2}([Tt][0-9]{2}:[0-9]{2}:[0-9]{2}(\.[0-9]{1,9})?([Zz]|[+-][0-9]{2}:[0-9]{2}))?)$")]
    pub from: Option<TimeArg>,
    /// End (exclusive), Unix ms or RFC 3339; default now.
    #[param(value_type = Option<String>, example = "2026-12-16T08:00:00Z", pattern = r"^([0-9]{1,13}|[0-9]{4}-[0-9]{2}-[0-9]{2}([Tt][0-9]{2}:[0-9]{2}:[0-9]{2}(\.[0-9]{1,9})?([Zz]|[+-][0-9]{2}:[0-9]{2}))?)$")]
    pub to: Option<TimeArg>,
}

fn span(q: &Span) -> Result<(i64, i64), ApiError> {
    range(&Range { from: q.from, to: q.to, step: None })
}

fn range(q: &Range) -> Result<(i64, i64), ApiError> {
    let to = ms(q.to).unwrap_or_else(|| (now_ms() + 1).min(bounds::MAX_UNIX_MS));
    bounds::time_range(ms(q.from), Some(to), 3_600_000)
}

/// A downsampled telemetry point.
#[derive(Debug, Serialize, ToSchema)]
pub struct Point {
    pub t_ms: i64,
    pub samples: i64,
    /// Means of the bucket's samples that measured them; `null` when none did.
    pub cpu_w: Option<f64>,
    pub motor_w: Option<f64>,
    pub base_w: Option<f64>,
    pub speed_mps: Option<f64>,
    pub throughput: Option<f64>,
    pub throughput_min: Option<f64>,
    pub entropy_bits: Option<f64>,
    pub freq_khz: f64,
    /// Energy of the bucket's samples that measured it; `null` when none did.
    pub energy_j: Option<f64>,
    pub distance_m: f64,
    /// Energy over the distance of the samples that measured it.
    pub j_per_m: Option<f64>,
}

impl From<crate::db::queries::SeriesPoint> for Point {
    fn from(p: crate::db::queries::SeriesPoint) -> Point {
        Point {
            t_ms: p.t_ms,
            samples: p.samples,
            cpu_w: p.cpu_w,
            motor_w: p.motor_w,
            base_w: p.base_w,
            speed_mps: p.speed_mps,
            throughput: p.throughput,
            throughput_min: p.throughput_min,
            entropy_bits: p.entropy_bits,
            freq_khz: p.freq_khz,
            energy_j: p.energy_j,
            distance_m: p.distance_m,
            j_per_m: match (p.energy_j, p.energy_distance_m) {
                (Some(e), Some(d)) if d > 0.0 => Some(e / d),
                _ => None,
            },
        }
    }
}

/// Telemetry over a range, averaged by the server into at most 5000 buckets.
#[utoipa::path(get, path = "/robots/{id}/telemetry", tag = "fleet", params(("id" = String, Path), Range), responses(
    (status = 200, body = [Point]), (status = 422, body = ErrorBody), (status = 404, body = ErrorBody)))]
pub async fn telemetry(
    State(s): State<AppState>,
    _r: Reader,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<Range>,
) -> Result<Json<Vec<Point>>, ApiError> {
    let (from, to) = range(&q)?;
    let step = q.step.unwrap_or(((to - from) / 500).max(1));
    if !(1..=bounds::MAX_UNIX_MS).contains(&step) {
        return Err(ApiError::invalid("step", format!("must be 1 to {} ms, got {step}", bounds::MAX_UNIX_MS)));
    }
    if (to - from) / step > MAX_POINTS {
        return Err(ApiError::invalid(
            "step",
            format!("gives more than {MAX_POINTS} points; use at least {} ms", (to - from) / MAX_POINTS + 1),
        ));
    }
    let r = find(&s, &id).await?;
    let rows = s.db.series(r.id, from, to, step).await?;
    Ok(Json(rows.into_iter().map(Point::from).collect()))
}

/// A measured configuration.
#[derive(Debug, Serialize, ToSchema)]
pub struct ProbeView {
    pub t_ms: i64,
    pub app: String,
    pub freq_khz: i64,
    pub speed_mps: f64,
    pub entropy_bits: f64,
    pub j_per_m: f64,
    pub throughput: f64,
    pub feasible: bool,
    pub accepted: bool,
}

/// Probes over a range (at most 10,000).
#[utoipa::path(get, path = "/robots/{id}/probes", tag = "fleet", params(("id" = String, Path), Span), responses(
    (status = 200, body = [ProbeView]), (status = 404, body = ErrorBody)))]
pub async fn probes(
    State(s): State<AppState>,
    _r: Reader,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<Span>,
) -> Result<Json<Vec<ProbeView>>, ApiError> {
    let (from, to) = span(&q)?;
    let r = find(&s, &id).await?;
    let rows = s.db.probes(r.id, from, to, 10_000).await?;
    Ok(Json(
        rows.into_iter()
            .map(|p| ProbeView {
                t_ms: p.t_ms,
                app: p.app,
                freq_khz: p.freq_khz,
                speed_mps: p.speed_mps,
                entropy_bits: p.entropy_bits,
                j_per_m: p.j_per_m,
                throughput: p.throughput,
                feasible: p.feasible,
                accepted: p.accepted,
            })
            .collect(),
    ))
}

/// A controller or agent event.
#[derive(Debug, Serialize, ToSchema)]
pub struct EventView {
    pub t_ms: i64,
    pub kind: String,
    pub detail: String,
}

/// Events over a range (at most 10,000).
#[utoipa::path(get, path = "/robots/{id}/events", tag = "fleet", params(("id" = String, Path), Span), responses(
    (status = 200, body = [EventView]), (status = 404, body = ErrorBody)))]
pub async fn events(
    State(s): State<AppState>,
    _r: Reader,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<Span>,
) -> Result<Json<Vec<EventView>>, ApiError> {
    let (from, to) = span(&q)?;
    let r = find(&s, &id).await?;
    let rows = s.db.events(r.id, from, to, 10_000).await?;
    Ok(Json(rows.into_iter().map(|e| EventView { t_ms: e.t_ms, kind: e.kind, detail: e.detail }).collect()))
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

/// The measured energy surface of one scene (or entropy range).
#[derive(Debug, Serialize, ToSchema)]
pub struct Surface {
    pub robot: String,
    pub app: String,
    pub entropy_from: f64,
    pub entropy_to: f64,
    pub throughput_min: f64,
    pub freqs_khz: Vec<u32>,
    pub speeds_mps: Vec<f64>,
    pub cells: Vec<SurfaceCell>,
    pub optimum: Option<SurfaceCell>,
    /// The scenes the robot's probes of this app saw, for a selector.
    pub scenes: Vec<Scene>,
}

/// The entropy range a surface query asks for: a range of the user's, the scene holding the
/// entropy asked (or the current one), or, in no scene, an empty range around it.
pub(super) fn surface_range(scenes: &[Scene], entropy: f64, from: Option<f64>, to: Option<f64>) -> (f64, f64) {
    match (from, to) {
        (Some(a), Some(b)) => (a, b + 1e-9),
        _ => analysis::scene_of(scenes, entropy).map_or((entropy, entropy), |s| s.range()),
    }
}

async fn surface_of(s: &AppState, r: &Robot, q: &SurfaceQuery) -> Result<Surface, ApiError> {
    let info =
        info(r).ok_or_else(|| ApiError::NotFound(format!("robot {:?} has not reported its grid yet", r.name)))?;
    let max = bounds::MAX_ENTROPY_BITS;
    let mut check = bounds::Check::default();
    check
        .number("entropy", q.entropy, 0.0, max, false, "bits")
        .number("entropy_from", q.entropy_from, 0.0, max, false, "bits")
        .number("entropy_to", q.entropy_to, 0.0, max, false, "bits")
        .text("app", q.app.as_deref(), proto::wire::MAX_NAME_LEN)
        .time("since", q.since);
    match (q.entropy_from, q.entropy_to) {
        (Some(a), Some(b)) if a > b => {
            check.fail("entropy_from", format!("must not be above entropy_to ({a} > {b})"));
        }
        (Some(_), None) => {
            check.fail("entropy_to", "must be given with entropy_from".into());
        }
        (None, Some(_)) => {
            check.fail("entropy_from", "must be given with entropy_to".into());
        }
        _ => {}
    }
    check.done()?;
    let entropy = match q.entropy {
        Some(e) => e,
        None => s.db.latest(r.id).await?.and_then(|l| l.entropy_bits).unwrap_or(0.0),
    };
    let app = q.app.clone().unwrap_or(info.app.clone());
    let scenes = analysis::scenes(&s.db.probe_entropies(r.id, &app).await?);
    let range = surface_range(&scenes, entropy, q.entropy_from, q.entropy_to);
    let rows = s.db.surface(r.id, &app, range, q.since.unwrap_or(0)).await?;
    let tmin = info.config.throughput_min;
    let cells = analysis::surface(&info.freqs_khz, &info.speeds_mps, &rows, tmin);
    Ok(Surface {
        robot: r.name.clone(),
        app,
        entropy_from: range.0,
        entropy_to: range.1 - 1e-9,
        throughput_min: tmin,
        freqs_khz: info.freqs_khz.clone(),
        speeds_mps: info.speeds_mps.clone(),
        optimum: cells.iter().find(|c| c.optimum).cloned(),
        cells,
        scenes,
    })
}

/// The energy surface: every grid cell with mean J/m, throughput and sample count, the frontier and
/// the optimum.
#[utoipa::path(get, path = "/robots/{id}/surface", tag = "fleet", params(("id" = String, Path), SurfaceQuery), responses(
    (status = 200, body = Surface), (status = 404, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn surface(
    State(s): State<AppState>,
    _r: Reader,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<SurfaceQuery>,
) -> Result<Json<Surface>, ApiError> {
    let r = find(&s, &id).await?;
    Ok(Json(surface_of(&s, &r, &q).await?))
}

/// A survey accepted by the robot.
#[derive(Debug, Serialize, ToSchema)]
pub struct SurveyStarted {
    pub robot: String,
    pub detail: String,
}

/// Asks the robot to sweep its whole grid (progress arrives as `survey_progress` events).
#[utoipa::path(post, path = "/robots/{id}/survey", tag = "configuration", params(("id" = String, Path)), responses(
    (status = 202, body = SurveyStarted), (status = 409, body = ErrorBody), (status = 403, body = ErrorBody),
    (status = 504, body = ErrorBody)))]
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
    #[param(minimum = 0, maximum = 64)]
    pub entropy: f64,
    /// Length of the leg (m).
    #[param(exclusive_minimum = 0, maximum = 10_000_000)]
    pub distance_m: f64,
    /// App the robot will run; default its current one. Only probes of this app count.
    #[param(max_length = 64)]
    pub app: Option<String>,
    /// Rank offline robots too (fleet estimate); default false.
    pub include_offline: Option<bool>,
}

fn check_leg(q: &LegQuery) -> Result<(), ApiError> {
    bounds::Check::default()
        .number("entropy", Some(q.entropy), 0.0, bounds::MAX_ENTROPY_BITS, false, "bits")
        .number("distance_m", Some(q.distance_m), 0.0, bounds::MAX_LEG_M, true, "m")
        .text("app", q.app.as_deref(), proto::wire::MAX_NAME_LEN)
        .done()
}

/// A robot's estimate for a leg.
#[derive(Debug, Serialize, ToSchema)]
pub struct RobotEstimate {
    pub robot: String,
    pub app: String,
    pub online: bool,
    pub estimate: Estimate,
}

/// A robot without an estimate, and why.
#[derive(Debug, Serialize, ToSchema)]
pub struct NoEstimate {
    pub robot: String,
    pub reason: String,
}

/// Robots ranked for a leg, and those left out with the reason.
#[derive(Debug, Serialize, ToSchema)]
pub struct FleetEstimate {
    /// Cheapest first.
    pub ranked: Vec<RobotEstimate>,
    pub unavailable: Vec<NoEstimate>,
}

/// A robot's estimate from its own probes of the same app and scene, or why there is none.
async fn estimate_for(s: &AppState, r: &Robot, q: &LegQuery) -> Result<Result<RobotEstimate, String>, ApiError> {
    let Some(info) = info(r) else { return Ok(Err("has not reported its grid yet".into())) };
    let app = q.app.clone().unwrap_or_else(|| info.app.clone());
    let scenes = analysis::scenes(&s.db.probe_entropies(r.id, &app).await?);
    let seen = || {
        let list: Vec<String> = scenes.iter().map(|c| format!("{:.2}-{:.2}", c.from, c.to)).collect();
        if list.is_empty() { "none".to_owned() } else { list.join(", ") }
    };
    let Some(scene) = analysis::scene_of(&scenes, q.entropy) else {
        return Ok(Err(format!(
            "no probes of app {app:?} within {} bits of {} bits (scenes measured: {})",
            analysis::SCENE_MARGIN,
            q.entropy,
            seen()
        )));
    };
    let rows = s.db.surface(r.id, &app, scene.range(), 0).await?;
    match analysis::estimate(q.distance_m, scene, &rows, info.config.throughput_min) {
        Some(estimate) => Ok(Ok(RobotEstimate { robot: r.name.clone(), app, online: r.online, estimate })),
        None => Ok(Err(format!(
            "no configuration of app {app:?} measured without loss in the scene {:.2}-{:.2} bits",
            scene.from, scene.to
        ))),
    }
}

/// The mission planner's estimate for one robot: the cheapest configuration it measured without
/// loss in the same app and scene, J/m, energy and time for the leg, the source, samples and a
/// confidence. 422 with the reason when it measured nothing that applies.
#[utoipa::path(get, path = "/robots/{id}/estimate", tag = "planning", params(("id" = String, Path), LegQuery), responses(
    (status = 200, body = RobotEstimate), (status = 422, body = ErrorBody), (status = 404, body = ErrorBody)))]
pub async fn estimate(
    State(s): State<AppState>,
    _r: Reader,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<LegQuery>,
) -> Result<Json<RobotEstimate>, ApiError> {
    check_leg(&q)?;
    let r = find(&s, &id).await?;
    match estimate_for(&s, &r, &q).await? {
        Ok(e) => Ok(Json(e)),
        Err(reason) => Err(ApiError::invalid("entropy", format!("robot {id}: {reason}"))),
    }
}

/// Robots ranked for a leg, cheapest first, from each one's own measurements of the same app and
/// scene; offline robots only with `include_offline=true`. Robots without an estimate are listed
/// apart with the reason; 422 when no robot has one.
#[utoipa::path(get, path = "/fleet/estimate", tag = "planning", params(LegQuery), responses(
    (status = 200, body = FleetEstimate), (status = 422, body = ErrorBody)))]
pub async fn fleet_estimate(
    State(s): State<AppState>,
    _r: Reader,
    ApiQuery(q): ApiQuery<LegQuery>,
) -> Result<Json<FleetEstimate>, ApiError> {
    check_leg(&q)?;
    let (mut ranked, mut unavailable) = (Vec::new(), Vec::new());
    for r in s.db.robots_full().await? {
        if !r.online && q.include_offline != Some(true) {
            unavailable
                .push(NoEstimate { robot: r.name.clone(), reason: "offline (include_offline=true ranks it)".into() });
            continue;
        }
        match estimate_for(&s, &r, &q).await? {
            Ok(e) => ranked.push(e),
            Err(reason) => unavailable.push(NoEstimate { robot: r.name.clone(), reason }),
        }
    }
    if ranked.is_empty() {
        let why: Vec<String> = unavailable.iter().take(5).map(|u| format!("{}: {}", u.robot, u.reason)).collect();
        let why = if why.is_empty() { "no robot has reported".to_owned() } else { why.join("; ") };
        return Err(ApiError::invalid("entropy", format!("no robot has an estimate for this leg ({why})")));
    }
    ranked.sort_by(|a, b| a.estimate.energy_j.total_cmp(&b.estimate.energy_j));
    Ok(Json(FleetEstimate { ranked, unavailable }))
}
