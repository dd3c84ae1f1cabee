//! The only axum code: the HTTP surface of the server.
//!
//! `app()` builds the router so that tests call it directly. The REST API and the dashboard grow
//! here; for now: health, readiness, the robots, the ingest counters, and a fleet page.

use crate::db::Db;
use crate::ingest::Stats;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use std::sync::Arc;

/// What every handler can reach.
#[derive(Debug, Clone)]
pub struct AppState {
    pub db: Db,
    pub stats: Arc<Stats>,
}

/// The router.
pub fn app(state: AppState) -> Router {
    Router::new()
        .route("/", get(fleet_page))
        .route("/healthz", get(|| async { "ok" }))
        .route("/readyz", get(ready))
        .route("/api/v1/robots", get(robots))
        .route("/api/v1/ingest", get(ingest_stats))
        .with_state(state)
        .layer(tower_http::trace::TraceLayer::new_for_http())
}

/// A JSON error body; 5xx details are logged, not sent.
fn internal(e: impl std::fmt::Display) -> Response {
    tracing::error!(error = %e, "request failed");
    (StatusCode::INTERNAL_SERVER_ERROR, Json(serde_json::json!({"error": "internal", "detail": "see the server log"})))
        .into_response()
}

async fn ready(State(s): State<AppState>) -> Response {
    match s.db.integrity_check().await {
        Ok(_) => "ready".into_response(),
        Err(e) => {
            tracing::error!(error = %e, "not ready");
            (StatusCode::SERVICE_UNAVAILABLE, Json(serde_json::json!({"error": "unavailable", "detail": "database"})))
                .into_response()
        }
    }
}

#[derive(Debug, serde::Serialize)]
struct RobotSummary {
    id: String,
    online: bool,
    last_seen_ms: Option<i64>,
    app: Option<String>,
    profile: Option<String>,
}

async fn robots(State(s): State<AppState>) -> Response {
    match s.db.robots().await {
        Ok(rows) => Json(
            rows.into_iter()
                .map(|r| RobotSummary {
                    id: r.name,
                    online: r.online,
                    last_seen_ms: r.last_seen_ms,
                    app: r.app,
                    profile: r.profile,
                })
                .collect::<Vec<_>>(),
        )
        .into_response(),
        Err(e) => internal(e),
    }
}

async fn ingest_stats(State(s): State<AppState>) -> Json<crate::ingest::StatsSnapshot> {
    Json(s.stats.snapshot())
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

async fn fleet_page(State(s): State<AppState>) -> Response {
    let rows = match s.db.robots().await {
        Ok(rows) => rows,
        Err(e) => return internal(e),
    };
    let stats = s.stats.snapshot();
    let mut body = String::from(
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><meta http-equiv=\"refresh\" content=\"2\">\
         <title>fleet-energy</title></head><body><h1>fleet-energy</h1><table><tr><th>robot</th><th>online</th>\
         <th>app</th><th>stored samples</th></tr>",
    );
    for r in rows {
        let stored = stats.robots.get(&r.name).map_or(0, |c| c.stored);
        body.push_str(&format!(
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{stored}</td></tr>",
            escape(&r.name),
            if r.online { "online" } else { "offline" },
            escape(r.app.as_deref().unwrap_or("")),
        ));
    }
    body.push_str("</table></body></html>");
    Html(body).into_response()
}
