//! Operations: health, readiness, ingest counters, Prometheus metrics.

use super::AppState;
use super::extract::Reader;
use crate::ingest::StatsSnapshot;
use axum::Json;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use std::fmt::Write as _;

/// Liveness.
#[utoipa::path(get, path = "/healthz", tag = "operations", responses((status = 200, body = String)))]
pub async fn health() -> &'static str {
    "ok"
}

/// Readiness: the database answers and is sound.
#[utoipa::path(get, path = "/readyz", tag = "operations", responses((status = 200, body = String), (status = 503)))]
pub async fn ready(State(s): State<AppState>) -> Response {
    match s.db.integrity_check().await {
        Ok(ok) if ok == "ok" => "ready".into_response(),
        other => {
            tracing::error!(result = ?other.map_err(|e| e.to_string()), "not ready");
            let body = serde_json::json!({"error": "unavailable", "detail": "the database is not ready"});
            (StatusCode::SERVICE_UNAVAILABLE, Json(body)).into_response()
        }
    }
}

/// Ingest counters: received, stored, duplicates, rejected, back-pressure, latency, per robot.
#[utoipa::path(get, path = "/ingest", tag = "operations", responses((status = 200, body = Object)))]
pub async fn ingest(State(s): State<AppState>, _r: Reader) -> Json<StatsSnapshot> {
    Json(s.stats.snapshot())
}

fn label(v: &str) -> String {
    v.replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n")
}

/// Prometheus text format: energy and distance as `_total` counters per robot, power gauges in
/// watts, throughput, and the ingest's counters.
#[utoipa::path(get, path = "/metrics", tag = "operations", responses((status = 200, body = String)))]
pub async fn metrics(State(s): State<AppState>, _r: Reader) -> Response {
    let snap = s.stats.snapshot();
    let latest = s.stats.latest.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone();
    let mut out = String::new();
    let section = |out: &mut String, name: &str, kind: &str, help: &str, values: Vec<(String, f64)>| {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} {kind}");
        for (robot, v) in values {
            let _ = writeln!(out, "{name}{{robot=\"{}\"}} {v}", label(&robot));
        }
    };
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
        "Malformed messages refused, per robot id of the key.",
        snap.robots.iter().map(|(r, c)| (r.clone(), c.rejected as f64)).collect(),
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
    ] {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} counter\n{name} {v}");
    }
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4; charset=utf-8")], out).into_response()
}
