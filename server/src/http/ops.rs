//! Operations: health, readiness, ingest counters, Prometheus metrics.

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extract::Reader;
use crate::ingest::StatsSnapshot;
use axum::Json;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use std::fmt::Write as _;

/// Liveness.
#[utoipa::path(get, path = "/healthz", operation_id = "healthz", tag = "operations", security(()), responses(
    (status = 200, body = String, content_type = "text/plain", description = "the process answers (`ok`)")))]
pub async fn health() -> &'static str {
    "ok"
}

/// How long readiness waits for a database connection.
const READY_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(2);

/// Readiness, cheap enough to probe every second: the database hands out a connection that answers,
/// and the ingest's writer commits. 503 says which is not so. The file's full integrity check runs
/// at start (`fleet-server db check` runs it on demand).
#[utoipa::path(get, path = "/readyz", operation_id = "readyz", tag = "operations", security(()), responses(
    (status = 200, body = String, content_type = "text/plain", description = "the database answers and the ingest commits (`ready`)"),
    (status = 503, body = ErrorBody, description = "not ready, and why")))]
pub async fn ready(State(s): State<AppState>) -> Response {
    let unavailable = |detail: String| {
        let body = ErrorBody { error: "unavailable".into(), detail, fields: vec![] };
        (StatusCode::SERVICE_UNAVAILABLE, Json(body)).into_response()
    };
    if let Some(f) = s.stats.writer_failure() {
        return unavailable(format!(
            "the ingest cannot commit since {} ({} attempts): {}; messages wait in the queue",
            f.since_ms, f.attempts, f.error
        ));
    }
    match tokio::time::timeout(READY_TIMEOUT, s.fleet.ping()).await {
        Ok(Ok(())) => ready_text(&s.stats.bus()).into_response(),
        Ok(Err(e)) => {
            tracing::error!(error = %e, "not ready");
            unavailable("the database does not answer".into())
        }
        Err(_) => unavailable(format!("the database did not answer within {} s", READY_TIMEOUT.as_secs())),
    }
}

/// `ready`, and what an operator must know while it is: listeners anyone can use, a Zenoh
/// configuration file that was refused.
fn ready_text(bus: &crate::ingest::BusStatus) -> String {
    let mut text = String::from("ready");
    if !bus.insecure_listeners.is_empty() {
        text += &format!(
            "\nwarning: --insecure: zenoh listens without mutual TLS on {}; anyone who reaches it is trusted as any robot",
            bus.insecure_listeners.join(", ")
        );
    }
    if let Some(e) = &bus.reload_error {
        text +=
            &format!("\nwarning: the changed zenoh configuration was not taken (the previous one is in force): {e}");
    }
    text
}

/// The ingest's counters and what it set aside.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct IngestView {
    #[serde(flatten)]
    pub counters: StatsSnapshot,
    /// Messages kept in `ingest_set_aside` (all time), and the newest of them.
    pub set_aside_kept: i64,
    pub set_aside_newest: Vec<crate::service::ops::SetAsideEntry>,
}

/// Ingest counters: received, stored, duplicates, rejected (and the newest refusals), back-pressure,
/// latency, per robot; whether the writer commits; messages set aside; the Zenoh session (`bus`:
/// configuration reloads, a refused file, listeners open without mutual TLS).
#[utoipa::path(get, path = "/ingest", operation_id = "get_ingest", tag = "operations", responses(
    (status = 200, body = IngestView, description = "the ingest's counters and the newest messages it set aside"), (status = 401, body = ErrorBody)))]
pub async fn ingest(State(s): State<AppState>, _r: Reader) -> Result<Json<IngestView>, ApiError> {
    let set_aside = s.fleet.set_aside(20).await?;
    let (set_aside_kept, set_aside_newest) = (set_aside.kept, set_aside.newest);
    Ok(Json(IngestView { counters: s.stats.snapshot(), set_aside_kept, set_aside_newest }))
}

fn label(v: &str) -> String {
    v.replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n")
}

/// Which robots `/metrics` writes series of their own for: those seen in the last
/// [`MetricsScope::SEEN_WITHIN_MS`], as long as there are at most `max_robots` of them (a
/// scrape stays under a megabyte); beyond, and with `max_robots` 0, each per-robot metric is
/// one series labelled `robot="(fleet)"`: the sum of the counters, the mean of the gauges.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MetricsScope {
    pub max_robots: usize,
}

impl MetricsScope {
    /// A robot keeps its own series while its newest sample is this recent.
    pub const SEEN_WITHIN_MS: i64 = 3_600_000;
    /// The label of the fleet-wide series.
    pub const FLEET: &str = "(fleet)";
}

impl Default for MetricsScope {
    fn default() -> Self {
        MetricsScope { max_robots: 1000 }
    }
}

/// How the per-robot values of a metric fold into its fleet-wide series.
#[derive(Debug, Clone, Copy)]
enum Fold {
    Sum,
    Mean,
    /// The oldest: a timestamp's fleet-wide series is its stalest robot's.
    Min,
}

/// Prometheus text format: energy and distance as `_total` counters per robot, power gauges in
/// watts, throughput, and the ingest's counters; per robot for the robots seen in the last hour
/// (see [`MetricsScope`]), else fleet-wide. `fleet_metrics_per_robot` says which.
#[utoipa::path(get, path = "/metrics", operation_id = "metrics", tag = "operations", responses(
    (status = 200, body = String, content_type = "text/plain", description = "Prometheus text exposition (version 0.0.4)"), (status = 401, body = ErrorBody)))]
pub async fn metrics(State(s): State<AppState>, _r: Reader) -> Response {
    let snap = s.stats.snapshot();
    let latest = s.stats.latest.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone();
    let now = s.stats.now_ms();
    let recent: std::collections::HashSet<&str> =
        latest.iter().filter(|(_, t)| t.t_ms >= now - MetricsScope::SEEN_WITHIN_MS).map(|(r, _)| r.as_str()).collect();
    let per_robot = s.web.metrics.max_robots > 0 && recent.len() <= s.web.metrics.max_robots;
    let mut out = String::new();
    // `recent_only`: a robot's series only while it reports (drift is kept for every robot an
    // operator gave a desired configuration, reporting or not).
    let write =
        |out: &mut String, name: &str, kind: &str, help: &str, values: Vec<(String, f64)>, recent_only: bool| {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} {kind}");
            // A figure that is not a finite number is left out (Prometheus reads the series as
            // absent) rather than written as `inf` or `NaN`.
            let values = values.into_iter().filter(|(_, v)| v.is_finite());
            if per_robot {
                for (robot, v) in values.filter(|(r, _)| !recent_only || recent.contains(r.as_str())) {
                    let _ = writeln!(out, "{name}{{robot=\"{}\"}} {v}", label(&robot));
                }
                return;
            }
            // Counters and counts sum over every robot (a counter must not go back); the gauges'
            // mean is over the robots reporting.
            let fold = if name.ends_with("_timestamp_seconds") {
                Fold::Min
            } else if kind == "counter" || !recent_only || name.ends_with("_open") {
                Fold::Sum
            } else {
                Fold::Mean
            };
            let values = values.filter(|(r, _)| !matches!(fold, Fold::Mean) || recent.contains(r.as_str()));
            let (n, sum, min) =
                values.fold((0usize, 0.0, f64::INFINITY), |(n, sum, min), (_, v)| (n + 1, sum + v, min.min(v)));
            let v = match fold {
                Fold::Sum => Some(sum),
                Fold::Mean => (n > 0).then(|| sum / n as f64),
                Fold::Min => (n > 0).then_some(min),
            };
            if let Some(v) = v.filter(|v| v.is_finite()) {
                let _ = writeln!(out, "{name}{{robot=\"{}\"}} {v}", MetricsScope::FLEET);
            }
        };
    let section = |out: &mut String, name: &str, kind: &str, help: &str, values: Vec<(String, f64)>| {
        write(out, name, kind, help, values, true)
    };
    let _ = writeln!(
        out,
        "# HELP fleet_robots_reporting Robots whose newest sample is less than an hour old.\n# TYPE fleet_robots_reporting gauge\nfleet_robots_reporting {}",
        recent.len()
    );
    let _ = writeln!(
        out,
        "# HELP fleet_metrics_per_robot 1 when the per-robot metrics have a series per robot seen in the last hour, 0 when they are one robot=\"(fleet)\" series (more robots than --metrics-max-robots).\n# TYPE fleet_metrics_per_robot gauge\nfleet_metrics_per_robot {}",
        u8::from(per_robot)
    );
    // From the database, reporting or not, across restarts: the alert on a robot gone silent
    // needs its series to stay (fleet-wide: the stalest robot's).
    match s.fleet.last_seen_by_robot().await {
        Ok(seen) => write(
            &mut out,
            "fleet_robot_last_seen_timestamp_seconds",
            "gauge",
            "When the robot was last heard from (a sample, or its presence changing), Unix time; robots silent for a day are left out.",
            seen.into_iter().map(|(r, t)| (r, t as f64 / 1000.0)).collect(),
            false,
        ),
        Err(e) => tracing::error!(error = %e, "metrics: robots' last seen not read"),
    }
    section(
        &mut out,
        "fleet_robot_fallback",
        "gauge",
        "1 while the robot's newest sample is in safety fallback (robot=\"(fleet)\": the share of robots reporting).",
        latest
            .iter()
            .map(|(r, t)| (r.clone(), f64::from(u8::from(t.phase == proto::vocab::Phase::Fallback))))
            .collect(),
    );
    section(
        &mut out,
        "fleet_energy_joules_total",
        "counter",
        "Energy drawn by each robot, stored since the server started.",
        snap.robots.iter().map(|(r, c)| (r.clone(), c.energy_j)).collect(),
    );
    section(
        &mut out,
        "fleet_distance_metres_total",
        "counter",
        "Distance driven by each robot, stored since the server started.",
        snap.robots.iter().map(|(r, c)| (r.clone(), c.distance_m)).collect(),
    );
    section(
        &mut out,
        "fleet_cpu_power_watts",
        "gauge",
        "Mean CPU rail power of the last telemetry period (absent when not measured).",
        latest.iter().filter_map(|(r, t)| t.cpu_w.map(|v| (r.clone(), v))).collect(),
    );
    section(
        &mut out,
        "fleet_motor_power_watts",
        "gauge",
        "Mean motor power of the last telemetry period.",
        latest.iter().filter_map(|(r, t)| t.motor_w.map(|v| (r.clone(), v))).collect(),
    );
    section(
        &mut out,
        "fleet_speed_metres_per_second",
        "gauge",
        "Mean speed of the last telemetry period.",
        latest.iter().filter_map(|(r, t)| t.speed_mps.map(|v| (r.clone(), v))).collect(),
    );
    section(
        &mut out,
        "fleet_throughput_ratio",
        "gauge",
        "Mean vision throughput of the last telemetry period (1 = no event lost).",
        latest.iter().filter_map(|(r, t)| t.throughput_mean.map(|v| (r.clone(), v))).collect(),
    );
    match s.fleet.drift_by_robot().await {
        Ok(drift) => write(
            &mut out,
            "fleet_config_drift_fields",
            "gauge",
            "Values a robot runs other than its desired configuration (0: in force; robots with nothing desired absent; robot=\"(fleet)\": their sum).",
            drift.into_iter().map(|(r, n)| (r, n as f64)).collect(),
            false,
        ),
        Err(e) => tracing::error!(error = %e, "metrics: configuration drift not read"),
    }
    section(
        &mut out,
        "fleet_ingest_stored_samples_total",
        "counter",
        "Telemetry samples stored, per robot.",
        snap.robots.iter().map(|(r, c)| (r.clone(), c.stored as f64)).collect(),
    );
    section(
        &mut out,
        "fleet_ingest_rejected_messages_total",
        "counter",
        "Messages refused, per robot that has stored something; every other key under robot=\"(unattributed)\".",
        snap.robots.iter().map(|(r, c)| (r.clone(), c.rejected as f64)).collect(),
    );
    let _ = writeln!(
        out,
        "fleet_ingest_rejected_messages_total{{robot=\"{}\"}} {}",
        crate::ingest::UNATTRIBUTED,
        snap.unattributed_rejected
    );
    section(
        &mut out,
        "fleet_ingest_over_quota_total",
        "counter",
        "Messages refused over their robot's quota (also in fleet_ingest_rejected_messages_total), per robot that has stored something.",
        snap.robots.iter().map(|(r, c)| (r.clone(), c.over_quota as f64)).collect(),
    );
    section(
        &mut out,
        "fleet_ingest_sequence_gaps_open",
        "gauge",
        "Telemetry sequence numbers missing and not yet recovered.",
        snap.robots.iter().map(|(r, c)| (r.clone(), c.gaps_open as f64)).collect(),
    );
    for (name, help, v) in [
        ("fleet_ingest_received_total", "Telemetry messages received.", snap.received),
        ("fleet_ingest_duplicates_total", "Telemetry samples received again and ignored.", snap.duplicates),
        ("fleet_ingest_backpressure_total", "Times the ingest queue was full and Zenoh waited.", snap.backpressure),
        ("fleet_ingest_batches_total", "Transactions written.", snap.batches),
        ("fleet_ingest_write_errors_total", "Failed (and retried) transactions.", snap.write_errors),
        ("fleet_ingest_set_aside_total", "Messages that could not be stored and were kept aside.", snap.set_aside),
    ] {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} counter\n{name} {v}");
    }
    let failing = u8::from(snap.writer_failure.is_some());
    let _ = writeln!(
        out,
        "# HELP fleet_ingest_writer_failing 1 while the writer's commits fail (it retries).\n# TYPE fleet_ingest_writer_failing gauge\nfleet_ingest_writer_failing {failing}"
    );
    s.web.watched.write(&mut out);
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4; charset=utf-8")], out).into_response()
}

/// Sets a robot's telemetry and probes of `[from_ms, to_ms)` aside: out of every report and
/// rollup (the minutes and hours they were in are summed again from the rows left), kept whole in
/// the set-aside table with who did it and why, and audited (`set_aside`). For readings that got
/// in before a plausible bound existed. Operators only.
#[utoipa::path(post, path = "/robots/{id}/set-aside", operation_id = "set_aside", tag = "operations", params(("id" = String, Path)),
    request_body = crate::service::ops::SetAsideRequest,
    responses((status = 200, body = crate::service::ops::SetAsideCounts, description = "what was set aside, and the rollups summed again"), (status = 401, body = ErrorBody),
        (status = 403, body = ErrorBody), (status = 404, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn set_aside(
    State(s): State<AppState>,
    super::extract::Operator(op): super::extract::Operator,
    axum::extract::Path(id): axum::extract::Path<String>,
    super::extract::ApiJson(req): super::extract::ApiJson<crate::service::ops::SetAsideRequest>,
) -> Result<Json<crate::service::ops::SetAsideCounts>, ApiError> {
    Ok(Json(s.fleet.set_aside_rows(&id, &req, &op.name).await?))
}
