//! The dashboard's pages (a fleet page for now; the dashboard proper grows here).

use super::AppState;
use super::error::ApiError;
use super::extract::Reader;
use axum::Router;
use axum::extract::State;
use axum::response::Html;
use axum::routing::get;

/// Page routes.
pub fn routes() -> Router<AppState> {
    Router::new().route("/", get(fleet_page))
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

async fn fleet_page(State(s): State<AppState>, _r: Reader) -> Result<Html<String>, ApiError> {
    let rows = s.db.robots().await?;
    let stats = s.stats.snapshot();
    let mut body = String::from(
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><meta http-equiv=\"refresh\" content=\"2\">\
         <title>fleet-energy</title></head><body><h1>fleet-energy</h1><p><a href=\"/api/v1/docs/\">API</a></p>\
         <table><tr><th>robot</th><th>online</th><th>app</th><th>stored samples</th></tr>",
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
    Ok(Html(body))
}
