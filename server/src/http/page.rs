//! The dashboard: server-rendered askama pages (templates in `web/templates`), the login cookie,
//! and the static assets compiled into the binary (nothing is fetched at run time).

use super::AppState;
use super::error::ApiError;
use super::extract::COOKIE;
use super::robots::info;
use crate::analysis;
use crate::auth::{Principal, Role};
use crate::analysis::ReportGroup;
use crate::db::queries::GroupBy;
use askama::Template;
use askama_web::WebTemplate;
use axum::Extension;
use axum::Router;
use axum::extract::{ConnectInfo, Form, FromRequestParts, Path, Query, State};
use axum::http::request::Parts;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Redirect, Response};
use axum::routing::get;
use proto::clock::now_ms;

/// Page routes and assets.
/// The dashboard's Content-Security-Policy: scripts, styles, images and requests from this server
/// only, no inline script, no framing. Inline `style` attributes stay allowed (the reports' bars
/// and the surface's cells are sized by them; no script can be injected through a style).
pub const CONTENT_SECURITY_POLICY: &str = "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; \
     img-src 'self' data:; connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; \
     frame-ancestors 'none'";

pub fn routes() -> Router<AppState> {
    Router::new()
        .route("/", get(fleet))
        .route("/login", get(login_form).post(login))
        .route("/logout", get(logout))
        .route("/robots/{id}", get(robot))
        .route("/robots/{id}/surface", get(surface))
        .route("/robots/{id}/config", get(config))
        .route("/reports", get(reports))
        .route("/static/{*path}", get(asset))
        .layer(tower_http::set_header::SetResponseHeaderLayer::if_not_present(
            header::CONTENT_SECURITY_POLICY,
            header::HeaderValue::from_static(CONTENT_SECURITY_POLICY),
        ))
}

const ASSETS: [(&str, &str, &[u8]); 5] = [
    ("errors.js", "text/javascript; charset=utf-8", include_bytes!("../../../web/static/errors.js")),
    ("app.js", "text/javascript; charset=utf-8", include_bytes!("../../../web/static/app.js")),
    ("app.css", "text/css; charset=utf-8", include_bytes!("../../../web/static/app.css")),
    (
        "vendor/uplot/uPlot.iife.min.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../web/static/vendor/uplot/uPlot.iife.min.js"),
    ),
    (
        "vendor/uplot/uPlot.min.css",
        "text/css; charset=utf-8",
        include_bytes!("../../../web/static/vendor/uplot/uPlot.min.css"),
    ),
];

async fn asset(Path(path): Path<String>) -> Response {
    match ASSETS.iter().find(|(p, ..)| *p == path) {
        Some((_, mime, body)) => {
            ([(header::CONTENT_TYPE, *mime), (header::CACHE_CONTROL, "public, max-age=300")], *body).into_response()
        }
        None => (StatusCode::NOT_FOUND, "no such asset").into_response(),
    }
}

/// A signed-in page visitor (or anyone with `--public-read`); otherwise a redirect to the login.
struct Visitor(Option<Principal>);

impl Visitor {
    fn operator(&self) -> bool {
        self.0.as_ref().is_some_and(|p| p.role == Role::Operator)
    }
    fn name(&self) -> String {
        self.0.as_ref().map(|p| p.name.clone()).unwrap_or_default()
    }
}

impl FromRequestParts<AppState> for Visitor {
    type Rejection = Response;
    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, Response> {
        match super::extract::Reader::from_request_parts(parts, state).await {
            Ok(super::extract::Reader(p)) => Ok(Visitor(p)),
            Err(_) => Err(Redirect::to("/login").into_response()),
        }
    }
}

#[derive(Template, WebTemplate)]
#[template(path = "login.html")]
struct LoginPage {
    signed_in: bool,
    user: String,
    error: Option<String>,
}

async fn login_form() -> LoginPage {
    LoginPage { signed_in: false, user: String::new(), error: None }
}

#[derive(serde::Deserialize)]
struct LoginForm {
    token: String,
}

async fn login(
    State(s): State<AppState>,
    peer: Option<Extension<ConnectInfo<std::net::SocketAddr>>>,
    Form(f): Form<LoginForm>,
) -> Response {
    let addr = peer.map(|Extension(ConnectInfo(a))| a.ip());
    let throttle = &s.web.login_throttle;
    let now = std::time::Instant::now();
    if let Err(wait) = throttle.check(addr, now) {
        let error = format!("Too many failed sign-ins from your address: try again in {} s.", wait.as_secs() + 1);
        let page = LoginPage { signed_in: false, user: String::new(), error: Some(error) };
        let retry = (header::RETRY_AFTER, (wait.as_secs() + 1).to_string());
        return (StatusCode::TOO_MANY_REQUESTS, [retry], page).into_response();
    }
    let token = f.token.trim();
    if s.tokens.verify(token).is_none() {
        throttle.failed(addr, now);
        let page = LoginPage { signed_in: false, user: String::new(), error: Some("That token is not valid.".into()) };
        return (StatusCode::UNAUTHORIZED, page).into_response();
    }
    throttle.succeeded(addr);
    let secure = if s.web.secure_cookie { "; Secure" } else { "" };
    let cookie = format!("{COOKIE}={token}; HttpOnly; SameSite=Strict; Path=/; Max-Age=604800{secure}");
    ([(header::SET_COOKIE, cookie)], Redirect::to("/")).into_response()
}

async fn logout(State(s): State<AppState>) -> Response {
    let secure = if s.web.secure_cookie { "; Secure" } else { "" };
    let cookie = format!("{COOKIE}=; HttpOnly; SameSite=Strict; Path=/; Max-Age=0{secure}");
    ([(header::SET_COOKIE, cookie)], Redirect::to("/login")).into_response()
}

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
}

#[derive(Template, WebTemplate)]
#[template(path = "fleet.html")]
struct FleetPage {
    signed_in: bool,
    user: String,
    robots: Vec<FleetRow>,
    online: usize,
    total_energy_kj: f64,
    total_distance_m: f64,
    total_j_per_m: Option<f64>,
}

fn or_dash(v: Option<String>) -> String {
    v.unwrap_or_else(|| "–".into())
}

async fn fleet(State(s): State<AppState>, v: Visitor) -> Result<FleetPage, ApiError> {
    // A view of the same one query as `GET /robots`.
    let (mut energy, mut distance) = (0.0, 0.0);
    let mut rows = Vec::new();
    for o in super::robots::overview(&s, None).await? {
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
struct RobotPage {
    signed_in: bool,
    user: String,
    id: String,
    online: bool,
    controller: String,
    phase: String,
    current: String,
    app: String,
}

async fn robot(State(s): State<AppState>, v: Visitor, Path(id): Path<String>) -> Result<RobotPage, ApiError> {
    let r = super::robots::find(&s, &id).await?;
    let latest = s.db.latest(r.id).await?;
    Ok(RobotPage {
        signed_in: v.0.is_some(),
        user: v.name(),
        id: r.name.clone(),
        online: r.online,
        controller: or_dash(latest.as_ref().map(|l| l.controller.clone())),
        phase: or_dash(latest.as_ref().map(|l| l.phase.clone())),
        current: or_dash(latest.as_ref().map(|l| format!("{} MHz, {} m/s", l.freq_khz / 1000, l.speed_target_mps))),
        app: r.app.clone().unwrap_or_default(),
    })
}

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
struct SurfacePage {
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
struct SurfaceParams {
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

fn number_param(v: &Option<String>, field: &str) -> Result<Option<f64>, ApiError> {
    match v.as_deref().map(str::trim).filter(|v| !v.is_empty()) {
        None => Ok(None),
        Some(v) => match v.parse::<f64>() {
            Ok(x) if x.is_finite() && (0.0..=64.0).contains(&x) => Ok(Some(x)),
            _ => Err(ApiError::invalid(field, format!("must be a number of bits from 0 to 64, got {v:?}"))),
        },
    }
}

async fn surface(
    State(s): State<AppState>,
    v: Visitor,
    Path(id): Path<String>,
    Query(q): Query<SurfaceParams>,
) -> Result<SurfacePage, ApiError> {
    let r = super::robots::find(&s, &id).await?;
    let inf = info(&r).ok_or_else(|| ApiError::NotFound(format!("robot {id:?} has not reported its grid yet")))?;
    let latest = s.db.latest(r.id).await?;
    let (custom_from, custom_to) = (number_param(&q.entropy_from, "entropy_from")?, number_param(&q.entropy_to, "entropy_to")?);
    let current_entropy = latest.as_ref().and_then(|l| l.entropy_bits);
    let entropy = number_param(&q.entropy, "entropy")?.or(current_entropy).unwrap_or(0.0);
    let scenes = analysis::scenes(&s.db.probe_entropies(r.id, &inf.app).await?);
    let custom = match (custom_from, custom_to) {
        (Some(a), Some(b)) if a <= b => Some((a, b)),
        _ => None,
    };
    let range = super::robots::surface_range(&scenes, entropy, custom.map(|c| c.0), custom.map(|c| c.1));
    let rows = s.db.surface(r.id, &inf.app, range, 0).await?;
    let tmin = inf.config.throughput_min;
    let cells = analysis::surface(&inf.freqs_khz, &inf.speeds_mps, &rows, tmin);
    // The current configuration is marked only where it was measured in the scene shown, and only
    // when the robot is in that scene now.
    let here = current_entropy.is_some_and(|e| e >= range.0 - analysis::SCENE_MARGIN && e <= range.1 + analysis::SCENE_MARGIN);
    let current = latest.as_ref().filter(|_| here).map(|l| (l.freq_khz as u32, l.speed_target_mps));
    let feasible: Vec<f64> = cells.iter().filter(|c| c.feasible == Some(true)).filter_map(|c| c.j_per_m).collect();
    let (lo, hi) = feasible.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &j| (a.min(j), b.max(j)));
    let mut grid_rows = Vec::new();
    for &speed in inf.speeds_mps.iter().rev() {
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
    let progress = s
        .db
        .events(r.id, now_ms() - 3_600_000, i64::MAX, 10_000)
        .await?
        .into_iter()
        .rev()
        .find(|e| e.kind.starts_with("survey_"))
        .map(|e| format!("{}: {}", e.kind.replace('_', " "), e.detail))
        .unwrap_or_default();
    let pinned = inf
        .config
        .pinned
        .as_ref()
        .map(|p| format!("pinned at {} MHz, {} m/s", p.freq_khz / 1000, p.speed_mps))
        .unwrap_or_default();
    let selected = analysis::scene_of(&scenes, entropy).filter(|_| custom.is_none());
    Ok(SurfacePage {
        signed_in: v.0.is_some(),
        user: v.name(),
        operator: v.operator(),
        id: r.name.clone(),
        app: inf.app.clone(),
        range: format!("{:.2}–{:.2} bits", range.0, range.1 - 1e-9),
        custom_from: custom.map(|c| format!("{:.2}", c.0)).unwrap_or_default(),
        custom_to: custom.map(|c| format!("{:.2}", c.1)).unwrap_or_default(),
        scenes: scenes
            .iter()
            .map(|c| SceneChoice {
                value: format!("{:.3}", 0.5 * (c.from + c.to)),
                label: format!("{:.2}–{:.2} bits ({} probes)", c.from, c.to, c.probes),
                selected: selected.is_some_and(|x| x == *c),
            })
            .collect(),
        freqs_mhz: inf.freqs_khz.iter().map(|f| f / 1000).collect(),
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

struct FieldView {
    name: &'static str,
    label: &'static str,
    value: String,
    range: String,
    choices: Vec<String>,
    /// How the page's script sends the value: `text`, `integer` or `number`.
    kind: &'static str,
}

struct AuditView {
    t_ms: i64,
    actor: String,
    outcome: String,
    detail: String,
}

#[derive(Template, WebTemplate)]
#[template(path = "config.html")]
struct ConfigPage {
    signed_in: bool,
    user: String,
    operator: bool,
    id: String,
    state: String,
    fields: Vec<FieldView>,
    audit: Vec<AuditView>,
}

async fn config(State(s): State<AppState>, v: Visitor, Path(id): Path<String>) -> Result<ConfigPage, ApiError> {
    use proto::params::{ControllerKind, FIELDS, FieldKind};
    let r = super::robots::find(&s, &id).await?;
    let inf = info(&r).ok_or_else(|| ApiError::NotFound(format!("robot {id:?} has not reported its grid yet")))?;
    let c = &inf.config;
    let view = s.fleet.config_of(&r.name).await?;
    let state = match (view.pending, view.desired.is_some()) {
        (true, _) => "pending",
        (false, true) => "applied",
        (false, false) => "reported",
    };
    // The form is the parameter list of the protocol crate: a new parameter appears here by itself.
    let reported = serde_json::to_value(c).unwrap_or_default();
    let text = |v: &serde_json::Value| match v {
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    let fields = FIELDS
        .iter()
        .map(|f| {
            let value = text(&reported[f.name]);
            let (choices, range, kind): (Vec<String>, String, &'static str) = match f.kind {
                FieldKind::Controller => (
                    ControllerKind::ALL
                        .iter()
                        .filter(|k| **k != ControllerKind::Oracle)
                        .map(|k| k.as_str().to_owned())
                        .collect(),
                    f.range.into(),
                    "text",
                ),
                FieldKind::Frequency => {
                    (inf.freqs_khz.iter().map(|k| k.to_string()).collect(), format!("{} (kHz)", f.range), "integer")
                }
                FieldKind::Speed => (inf.speeds_mps.iter().map(|v| v.to_string()).collect(), f.range.into(), "number"),
                FieldKind::Integer => (vec![], f.range.into(), "integer"),
                FieldKind::Number => (vec![], f.range.into(), "number"),
            };
            FieldView { name: f.name, label: f.label, value, range, choices, kind }
        })
        .collect();
    let audit = s
        .db
        .audit_rows(Some(&r.name), 0, i64::MAX, 10_000)
        .await?
        .into_iter()
        .rev()
        .take(50)
        .map(|a| AuditView { t_ms: a.t_ms, actor: a.actor, outcome: a.outcome.as_str().to_owned(), detail: a.detail })
        .collect();
    Ok(ConfigPage {
        signed_in: v.0.is_some(),
        user: v.name(),
        operator: v.operator(),
        id: r.name.clone(),
        state: state.into(),
        fields,
        audit,
    })
}

struct ReportRowView {
    key: String,
    total: bool,
    energy_kj: String,
    distance: String,
    j_per_m: String,
    hs_j_per_m: String,
    has_baseline: bool,
    ours_pct: u32,
    hs_pct: u32,
    throughput: String,
    hs_throughput: String,
    work: String,
    hs_work: String,
    savings: String,
    no_baseline: String,
}

struct ReportTable {
    id: &'static str,
    title: &'static str,
    groups: Vec<ReportRowView>,
}

struct Choice {
    value: &'static str,
    selected: bool,
}

#[derive(Template, WebTemplate)]
#[template(path = "reports.html")]
struct ReportsPage {
    signed_in: bool,
    user: String,
    from: String,
    to: String,
    from_ms: i64,
    to_ms: i64,
    group_by: &'static str,
    groupings: Vec<Choice>,
    tables: Vec<ReportTable>,
}

#[derive(serde::Deserialize)]
struct ReportParams {
    from: Option<String>,
    to: Option<String>,
    group_by: Option<String>,
}

/// The UTC day of a Unix time in ms, `YYYY-MM-DD`.
fn date_of(ms: i64) -> String {
    time::OffsetDateTime::from_unix_timestamp(ms.div_euclid(1000)).map(|t| t.date().to_string()).unwrap_or_default()
}

fn report_rows(groups: &[ReportGroup], total: &ReportGroup) -> Vec<ReportRowView> {
    let mut all: Vec<&ReportGroup> = groups.iter().collect();
    if !groups.is_empty() {
        all.push(total);
    }
    let max = all.iter().flat_map(|g| [g.j_per_m, g.baseline_hs.as_ref().map(|b| b.j_per_m)]).flatten().fold(0.0, f64::max);
    let pct = |x: Option<f64>| x.map_or(0, |x| if max > 0.0 { (100.0 * x / max).round() as u32 } else { 0 });
    let events = |x: Option<f64>| or_dash(x.map(|e| format!("{:.0}", e)));
    all.iter()
        .map(|g| {
            let hs = g.baseline_hs.as_ref();
            ReportRowView {
                key: g.key.clone(),
                total: std::ptr::eq(*g, total),
                energy_kj: format!("{:.2}", g.energy_j / 1000.0),
                distance: format!("{:.1}", g.distance_m),
                j_per_m: or_dash(g.j_per_m.map(|j| format!("{j:.2} J/m"))),
                hs_j_per_m: or_dash(hs.map(|b| format!("{:.2} J/m", b.j_per_m))),
                has_baseline: hs.is_some(),
                ours_pct: pct(g.j_per_m).max(8),
                hs_pct: pct(hs.map(|b| b.j_per_m)).max(8),
                throughput: or_dash(g.mean_throughput.map(|t| format!("{t:.3}"))),
                hs_throughput: or_dash(hs.map(|b| format!("{:.3}", b.throughput))),
                work: events(g.events_processed_per_m),
                hs_work: events(hs.and_then(|b| b.events_processed_per_m)),
                savings: or_dash(g.savings_pct.map(|p| format!("{p:.1} %"))),
                no_baseline: g.no_baseline.clone().unwrap_or_default(),
            }
        })
        .collect()
}

async fn reports(
    State(s): State<AppState>,
    v: Visitor,
    Query(q): Query<ReportParams>,
) -> Result<ReportsPage, ApiError> {
    let today = now_ms() - now_ms().rem_euclid(86_400_000);
    let day = |v: &Option<String>, field: &str| -> Result<Option<i64>, ApiError> {
        match v.as_deref().filter(|v| !v.is_empty()) {
            None => Ok(None),
            Some(v) => super::time_arg::TimeArg::parse(v).map(|t| Some(t.0)).map_err(|e| ApiError::invalid(field, e)),
        }
    };
    let from_ms = day(&q.from, "from")?.unwrap_or(today - 6 * 86_400_000);
    let to_ms = day(&q.to, "to")?.unwrap_or(today) + 86_400_000;
    let group = GroupBy::ALL
        .into_iter()
        .find(|g| Some(g.as_str()) == q.group_by.as_deref())
        .unwrap_or(GroupBy::Robot);
    let report = s.fleet.energy_report(from_ms, to_ms, group).await?;
    let mut tables = vec![ReportTable {
        id: "report-operation",
        title: "Operation (surveys excluded)",
        groups: report_rows(&report.groups, &report.total),
    }];
    if !report.surveys.is_empty() {
        tables.push(ReportTable {
            id: "report-surveys",
            title: "Surveys",
            groups: report_rows(&report.surveys, &report.surveys_total),
        });
    }
    Ok(ReportsPage {
        signed_in: v.0.is_some(),
        user: v.name(),
        from: date_of(from_ms),
        to: date_of(to_ms - 86_400_000),
        from_ms,
        to_ms,
        group_by: group.as_str(),
        groupings: GroupBy::ALL.iter().map(|g| Choice { value: g.as_str(), selected: *g == group }).collect(),
        tables,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn days_are_utc_dates() {
        assert_eq!(date_of(0), "1970-01-01");
        assert_eq!(date_of(1_797_120_000_000), "2026-12-13");
        assert_eq!(date_of(1_797_120_000_000 - 1), "2026-12-12");
    }
}
