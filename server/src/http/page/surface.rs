//! The energy surface page: one scene's grid, its frontier and optimum, a survey's progress.

use super::{PageError, Visitor};
use crate::analysis;
use crate::http::AppState;
use crate::http::error::ApiError;
use crate::service::surface::SurfaceArgs;
use askama::Template;
use askama_web::WebTemplate;
use axum::extract::{Path, Query, State};

struct SceneChoice {
    value: String,
    label: String,
    selected: bool,
}

struct GridCell {
    class: String,
    style: String,
    title: String,
    text: String,
    freq_khz: u32,
    speed: f64,
    pinnable: bool,
}

struct GridRow {
    speed: String,
    cells: Vec<GridCell>,
}

#[derive(Template, WebTemplate)]
#[template(path = "surface.html")]
pub(super) struct SurfacePage {
    signed_in: bool,
    user: String,
    operator: bool,
    id: String,
    app: String,
    range: String,
    custom_from: String,
    custom_to: String,
    scenes: Vec<SceneChoice>,
    freqs_mhz: Vec<u32>,
    rows: Vec<GridRow>,
    frontier_json: String,
    scale_low: String,
    scale_high: String,
    measured: usize,
    cells_total: usize,
    progress: String,
    pinned: String,
}

#[derive(serde::Deserialize)]
pub(super) struct SurfaceParams {
    entropy: Option<String>,
    entropy_from: Option<String>,
    entropy_to: Option<String>,
}

/// A colour from a sequential scale, `t` in [0, 1]: dark violet (cheapest) to yellow (dearest),
/// as viridis runs; readable text on both ends.
fn viridis(t: f64) -> (String, &'static str) {
    const STOPS: [(f64, f64, f64); 5] =
        [(68.0, 1.0, 84.0), (59.0, 82.0, 139.0), (33.0, 145.0, 140.0), (94.0, 201.0, 98.0), (253.0, 231.0, 37.0)];
    let t = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let i = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - i as f64;
    let mix = |a: f64, b: f64| (a + (b - a) * f).round() as u8;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let text = if t > 2.2 { "#111" } else { "#fff" };
    (format!("rgb({}, {}, {})", mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2)), text)
}

/// A lossy cell's colour: the more events lost, the deeper the red.
fn loss_colour(throughput: f64) -> String {
    let lost = (1.0 - throughput).clamp(0.0, 1.0);
    // 1 % lost is pale, half or more lost is deep red.
    let depth = (lost / 0.5).sqrt().min(1.0);
    format!("hsl(4, 75%, {}%)", (88.0 - 50.0 * depth).round())
}

/// A throughput below 1 as a percentage that never rounds up to 100 %.
fn lossy_pct(t: f64) -> String {
    format!("{:.1}%", (t * 1000.0).floor() / 10.0)
}

/// A number typed into the page's form: empty is "not given"; the service checks its range.
fn number_param(v: &Option<String>, field: &str) -> Result<Option<f64>, ApiError> {
    match v.as_deref().map(str::trim).filter(|v| !v.is_empty()) {
        None => Ok(None),
        Some(v) => v
            .parse::<f64>()
            .map(Some)
            .map_err(|_| ApiError::invalid(field, format!("must be a number of bits from 0 to 64, got {v:?}"))),
    }
}

pub(super) async fn surface(
    State(s): State<AppState>,
    v: Visitor,
    Path(id): Path<String>,
    Query(q): Query<SurfaceParams>,
) -> Result<SurfacePage, PageError> {
    // The question `GET /robots/{id}/surface` asks, with the same checks.
    let args = SurfaceArgs {
        entropy: number_param(&q.entropy, "entropy")?,
        entropy_from: number_param(&q.entropy_from, "entropy_from")?,
        entropy_to: number_param(&q.entropy_to, "entropy_to")?,
        ..SurfaceArgs::default()
    };
    let surface = s.fleet.surface(&id, &args).await?;
    let robot = s.fleet.robot(&id).await?;
    let cells = &surface.cells;
    let range = (surface.entropy_from, surface.entropy_to);
    // The current configuration is marked only where it was measured in the scene shown, and only
    // when the robot is in that scene now.
    let here = robot
        .entropy_bits
        .is_some_and(|e| e >= range.0 - analysis::SCENE_MARGIN && e <= range.1 + analysis::SCENE_MARGIN);
    let current = match (robot.freq_khz, robot.speed_mps) {
        (Some(f), Some(v)) if here => Some((f as u32, v)),
        _ => None,
    };
    let feasible: Vec<f64> = cells.iter().filter(|c| c.feasible == Some(true)).filter_map(|c| c.j_per_m).collect();
    let (lo, hi) = feasible.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &j| (a.min(j), b.max(j)));
    let mut grid_rows = Vec::new();
    for &speed in surface.speeds_mps.iter().rev() {
        let row = cells
            .iter()
            .filter(|c| (c.speed_mps - speed).abs() < 1e-9)
            .map(|c| {
                let is_current =
                    c.samples > 0 && current.is_some_and(|(f, v)| f == c.freq_khz && (v - speed).abs() < 1e-9);
                let (style, text) = match (c.throughput, c.j_per_m, c.feasible) {
                    (Some(_), Some(j), Some(true)) => {
                        let t = if hi > lo { (j - lo) / (hi - lo) } else { 0.0 };
                        let (bg, fg) = viridis(t);
                        (format!("background:{bg};color:{fg}"), format!("{j:.1}"))
                    }
                    (Some(t), _, _) => (format!("background:{};color:#111", loss_colour(t)), lossy_pct(t)),
                    _ => (String::new(), String::new()),
                };
                let marks = format!("{}{}", if c.optimum { "★" } else { "" }, if is_current { "●" } else { "" });
                let thr = c.throughput.map(|t| format!(", throughput {t:.4}")).unwrap_or_default();
                GridCell {
                    class: format!(
                        "{}{}{}{}",
                        if c.frontier { "frontier " } else { "" },
                        if c.optimum { "optimum " } else { "" },
                        if is_current { "current " } else { "" },
                        if c.samples > 0 { "measured" } else { "" }
                    ),
                    style,
                    title: format!("{} MHz, {speed} m/s, {} samples{thr}", c.freq_khz / 1000, c.samples),
                    text: format!("{text}{marks}"),
                    freq_khz: c.freq_khz,
                    speed,
                    pinnable: c.feasible == Some(true),
                }
            })
            .collect();
        grid_rows.push(GridRow { speed: format!("{speed:.2}"), cells: row });
    }
    let mut frontier: Vec<(f64, f64)> =
        cells.iter().filter(|c| c.frontier).filter_map(|c| c.j_per_m.map(|j| (c.speed_mps, j))).collect();
    frontier.sort_by(|a, b| a.0.total_cmp(&b.0));
    let frontier_json = serde_json::to_string(&[
        frontier.iter().map(|p| p.0).collect::<Vec<_>>(),
        frontier.iter().map(|p| p.1).collect(),
    ])
    .unwrap_or_default();
    let progress = s.fleet.survey_progress(&id).await?.unwrap_or_default();
    let pinned = robot
        .config
        .as_ref()
        .and_then(|c| c.pinned.as_ref())
        .map(|p| format!("pinned at {} MHz, {} m/s", p.freq_khz / 1000, p.speed_mps))
        .unwrap_or_default();
    let custom = surface.custom.then_some(range);
    let selected = analysis::scene_of(&surface.scenes, surface.entropy).filter(|_| custom.is_none());
    Ok(SurfacePage {
        signed_in: v.0.is_some(),
        user: v.name(),
        operator: v.operator(),
        id: surface.robot.clone(),
        app: surface.app.clone(),
        range: format!("{:.2}–{:.2} bits", range.0, range.1),
        custom_from: custom.map(|c| format!("{:.2}", c.0)).unwrap_or_default(),
        custom_to: custom.map(|c| format!("{:.2}", c.1)).unwrap_or_default(),
        scenes: surface
            .scenes
            .iter()
            .map(|c| SceneChoice {
                value: format!("{:.3}", 0.5 * (c.from + c.to)),
                label: format!("{:.2}–{:.2} bits ({} probes)", c.from, c.to, c.probes),
                selected: selected.is_some_and(|x| x == *c),
            })
            .collect(),
        freqs_mhz: surface.freqs_khz.iter().map(|f| f / 1000).collect(),
        measured: cells.iter().filter(|c| c.samples > 0).count(),
        cells_total: cells.len(),
        rows: grid_rows,
        frontier_json,
        scale_low: if feasible.is_empty() { "–".into() } else { format!("{lo:.1}") },
        scale_high: if feasible.is_empty() { "–".into() } else { format!("{hi:.1}") },
        progress,
        pinned,
    })
}
