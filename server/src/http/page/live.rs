//! The live pages: the fleet and one robot (their figures arrive by server push).

use super::{PageError, Visitor, or_dash};
use crate::http::AppState;
use crate::service::fleet_page::{Attention, FleetQuery, Show, Sort};
use askama::Template;
use askama_web::WebTemplate;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};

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
    /// Why it needs attention beyond being offline or drifted (shown as badges).
    losing: bool,
    fallback: bool,
}

/// A choice of a select, and whether it is the one in force.
struct Choice {
    value: &'static str,
    label: &'static str,
    selected: bool,
}

/// A link of the attention summary: how many robots, and the filter showing them.
struct AttentionLink {
    /// The count's name in the stream's `attention` (`any` for all reasons).
    key: &'static str,
    label: &'static str,
    count: usize,
    href: String,
}

#[derive(Template, WebTemplate)]
#[template(path = "fleet.html")]
pub(super) struct FleetPage {
    signed_in: bool,
    user: String,
    robots: Vec<FleetRow>,
    online: usize,
    fleet_size: usize,
    total_energy_kj: f64,
    total_distance_m: f64,
    total_j_per_m: Option<f64>,
    q: String,
    shows: Vec<Choice>,
    sorts: Vec<Choice>,
    attention: Vec<AttentionLink>,
    matched: usize,
    page: u32,
    pages: u32,
    /// Query strings of the previous and next pages (`None` at either end).
    prev: Option<String>,
    next: Option<String>,
    /// This page's query string, which its live stream repeats.
    query: String,
}

pub(super) async fn fleet(
    State(s): State<AppState>,
    v: Visitor,
    q: Result<Query<FleetQuery>, QueryRejection>,
) -> Result<FleetPage, PageError> {
    let Query(q) = q.map_err(|e| crate::http::error::ApiError::invalid("query", e.body_text()))?;
    // The same view the `fleet` push sends: the page's first figures are the push's.
    let view = s.fleet.fleet_page(&q).await?;
    let rows = view
        .robots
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
            losing: r.attention.contains(&Attention::LosingEvents),
            fallback: r.attention.contains(&Attention::Fallback),
            id: r.id,
        })
        .collect();
    let (show, sort) = (q.show.unwrap_or_default(), q.sort.unwrap_or_default());
    let link = |show: Show| FleetQuery { show: Some(show), page: None, ..q.clone() }.on_page(1);
    let a = &view.attention;
    let attention = [
        (Show::Attention, "any", "need attention", a.any),
        (Show::Offline, "offline", Attention::Offline.label(), a.offline),
        (Show::Fallback, "fallback", Attention::Fallback.label(), a.fallback),
        (Show::LosingEvents, "losing_events", Attention::LosingEvents.label(), a.losing_events),
        (Show::Drift, "drift", Attention::Drift.label(), a.drift),
    ]
    .into_iter()
    .map(|(s, key, label, count)| AttentionLink { key, label, count, href: format!("/?{}", link(s)) })
    .collect();
    Ok(FleetPage {
        signed_in: v.0.is_some(),
        user: v.name(),
        online: view.totals.online,
        fleet_size: view.totals.robots,
        robots: rows,
        total_energy_kj: view.totals.energy_today_j / 1000.0,
        total_distance_m: view.totals.distance_today_m,
        total_j_per_m: view.totals.j_per_m_today,
        q: q.q.clone().unwrap_or_default(),
        shows: Show::ALL.map(|s| Choice { value: s.as_str(), label: s.label(), selected: s == show }).into(),
        sorts: Sort::ALL.map(|s| Choice { value: s.as_str(), label: s.label(), selected: s == sort }).into(),
        attention,
        matched: view.matched,
        page: view.page,
        pages: view.pages,
        prev: (view.page > 1).then(|| q.on_page(view.page - 1)),
        next: (view.page < view.pages).then(|| q.on_page(view.page + 1)),
        query: FleetQuery { page: Some(view.page), ..q.clone() }.on_page(view.page),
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
