//! The live pages: the fleet and one robot (their figures arrive by server push).

use super::{PageError, Visitor, or_dash};
use crate::http::AppState;
use crate::service::robots::FleetOverview;
use askama::Template;
use askama_web::WebTemplate;
use axum::extract::{Path, State};

struct FleetRow {
    id: String,
    online: bool,
    phase: String,
    app: String,
    entropy: String,
    freq: String,
    speed: String,
    j_per_m: String,
    throughput: String,
    energy_today: String,
    /// Newest contact, Unix ms (0: never).
    last_seen_ms: i64,
    /// Runs other values than its desired configuration.
    drift: bool,
}

#[derive(Template, WebTemplate)]
#[template(path = "fleet.html")]
pub(super) struct FleetPage {
    signed_in: bool,
    user: String,
    robots: Vec<FleetRow>,
    online: usize,
    total_energy_kj: f64,
    total_distance_m: f64,
    total_j_per_m: Option<f64>,
}

pub(super) async fn fleet(State(s): State<AppState>, v: Visitor) -> Result<FleetPage, PageError> {
    // The same view the `fleet` push sends: the page's first figures are the push's.
    let FleetOverview { totals, robots } = s.fleet.fleet_overview().await?;
    let rows = robots
        .into_iter()
        .map(|r| FleetRow {
            online: r.online,
            phase: r.phase.map(|p| p.as_str().to_owned()).unwrap_or_default(),
            app: r.app.unwrap_or_default(),
            entropy: or_dash(r.entropy_bits.map(|h| format!("{h:.2} bit"))),
            freq: or_dash(r.freq_khz.map(|f| format!("{} MHz", f / 1000))),
            speed: or_dash(r.speed_mps.map(|v| format!("{v:.2} m/s"))),
            j_per_m: or_dash(r.j_per_m_last_minute.map(|j| format!("{j:.2}"))),
            throughput: or_dash(r.throughput.map(|t| format!("{t:.3}"))),
            energy_today: format!("{:.1} kJ", r.energy_today_j / 1000.0),
            last_seen_ms: r.last_seen_ms.unwrap_or(0),
            drift: !r.drift.is_empty(),
            id: r.id,
        })
        .collect();
    Ok(FleetPage {
        signed_in: v.0.is_some(),
        user: v.name(),
        online: totals.online,
        robots: rows,
        total_energy_kj: totals.energy_today_j / 1000.0,
        total_distance_m: totals.distance_today_m,
        total_j_per_m: totals.j_per_m_today,
    })
}

#[derive(Template, WebTemplate)]
#[template(path = "robot.html")]
pub(super) struct RobotPage {
    signed_in: bool,
    user: String,
    id: String,
    online: bool,
    controller: String,
    phase: String,
    current: String,
    app: String,
    /// Newest sample, Unix ms (0: none).
    latest_ms: i64,
}

pub(super) async fn robot(
    State(s): State<AppState>,
    v: Visitor,
    Path(id): Path<String>,
) -> Result<RobotPage, PageError> {
    let r = s.fleet.robot(&id).await?;
    let current = match (r.freq_khz, r.speed_mps) {
        (Some(f), Some(v)) => Some(format!("{} MHz, {v:.2} m/s", f / 1000)),
        _ => None,
    };
    Ok(RobotPage {
        signed_in: v.0.is_some(),
        user: v.name(),
        online: r.online,
        controller: or_dash(r.controller.map(|c| c.as_str().to_owned())),
        phase: or_dash(r.phase.map(|p| p.as_str().to_owned())),
        current: or_dash(current),
        app: r.app.unwrap_or_default(),
        latest_ms: r.t_ms.unwrap_or(0),
        id: r.id,
    })
}
