//! The live pages: the fleet and one robot (their figures arrive by server push).

use super::{PageError, Visitor, or_dash};
use crate::http::AppState;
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
    // A view of the same one query as `GET /robots`.
    let (mut energy, mut distance) = (0.0, 0.0);
    let mut rows = Vec::new();
    for o in crate::http::robots::overview(&s, None).await? {
        let (e1, d1) = (o.minute_energy_j.unwrap_or(0.0), o.minute_energy_distance_m.unwrap_or(0.0));
        let (e, d) = (o.day_energy_j.unwrap_or(0.0), o.day_energy_distance_m.unwrap_or(0.0));
        energy += e;
        distance += d;
        rows.push(FleetRow {
            id: o.robot.name.clone(),
            online: o.robot.online,
            phase: o.phase.clone().unwrap_or_default(),
            app: o.robot.app.clone().unwrap_or_default(),
            entropy: or_dash(o.entropy_bits.map(|h| format!("{h:.2} bit"))),
            freq: or_dash(o.freq_khz.map(|f| format!("{} MHz", f / 1000))),
            speed: or_dash(o.speed_target_mps.map(|v| format!("{v:.2} m/s"))),
            j_per_m: or_dash((d1 > 0.0).then(|| format!("{:.2}", e1 / d1))),
            throughput: or_dash(o.throughput_mean.map(|t| format!("{t:.3}"))),
            energy_today: format!("{:.1} kJ", e / 1000.0),
            last_seen_ms: o.robot.last_seen_ms.unwrap_or(0),
        });
    }
    Ok(FleetPage {
        signed_in: v.0.is_some(),
        user: v.name(),
        online: rows.iter().filter(|r| r.online).count(),
        robots: rows,
        total_energy_kj: energy / 1000.0,
        total_distance_m: distance,
        total_j_per_m: (distance > 0.0).then(|| energy / distance),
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
    let r = crate::http::robots::find(&s, &id).await?;
    let latest = s.db.latest(r.id).await?;
    Ok(RobotPage {
        signed_in: v.0.is_some(),
        user: v.name(),
        id: r.name.clone(),
        online: r.online,
        controller: or_dash(latest.as_ref().map(|l| l.controller.clone())),
        phase: or_dash(latest.as_ref().map(|l| l.phase.clone())),
        current: or_dash(latest.as_ref().map(|l| format!("{} MHz, {:.2} m/s", l.freq_khz / 1000, l.speed_target_mps))),
        app: r.app.clone().unwrap_or_default(),
        latest_ms: latest.as_ref().map_or(0, |l| l.t_ms),
    })
}
