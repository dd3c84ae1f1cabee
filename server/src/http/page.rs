//! The dashboard: server-rendered askama pages (templates in `web/templates`), the login cookie,
//! and the static assets compiled into the binary (nothing is fetched at run time).

use super::AppState;
use super::error::ApiError;
use super::extract::COOKIE;
use super::robots::info;
use crate::analysis;
use crate::auth::{Principal, Role};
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

struct Bin {
    value: String,
    label: String,
    selected: bool,
}

struct GridCell {
    class: String,
    style: String,
    title: String,
    text: String,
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
    entropy_from: String,
    entropy_to: String,
    bins: Vec<Bin>,
    freqs_mhz: Vec<u32>,
    rows: Vec<GridRow>,
    frontier_json: String,
}

#[derive(serde::Deserialize)]
struct SurfaceParams {
    entropy: Option<f64>,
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
    let entropy = q.entropy.filter(|e| e.is_finite()).or(latest.as_ref().and_then(|l| l.entropy_bits)).unwrap_or(0.0);
    let bin = analysis::entropy_bin(entropy);
    let rows = s.db.surface(r.id, &inf.app, bin, 0).await?;
    let tmin = inf.config.throughput_min;
    let cells = analysis::surface(&inf.freqs_khz, &inf.speeds_mps, &rows, tmin);
    let mut bins: Vec<f64> =
        s.db.probe_entropies(r.id, &inf.app).await?.into_iter().map(|e| analysis::entropy_bin(e).0).collect();
    bins.push(bin.0);
    bins.sort_by(f64::total_cmp);
    bins.dedup();
    let current = latest.as_ref().map(|l| (l.freq_khz as u32, l.speed_target_mps));
    let mut grid_rows = Vec::new();
    for &speed in inf.speeds_mps.iter().rev() {
        let row = cells
            .iter()
            .filter(|c| (c.speed_mps - speed).abs() < 1e-9)
            .map(|c| {
                let is_current = current.is_some_and(|(f, v)| f == c.freq_khz && (v - speed).abs() < 1e-9);
                let (style, text) = match (c.throughput, c.j_per_m) {
                    (Some(t), Some(j)) if t >= tmin - 1e-9 => {
                        ("background:#5b2c6f;color:#fff".to_owned(), format!("{j:.1}"))
                    }
                    (Some(t), _) => {
                        // Lighter the more events are lost.
                        let light = 55 + (40.0 * (1.0 - t)).round() as i32;
                        (format!("background:hsl(6,70%,{light}%)"), format!("{:.0}%", t * 100.0))
                    }
                    _ => (String::new(), String::new()),
                };
                let marks = format!("{}{}", if c.optimum { "★" } else { "" }, if is_current { "●" } else { "" });
                GridCell {
                    class: format!(
                        "{}{}{}",
                        if c.frontier { "frontier " } else { "" },
                        if c.optimum { "optimum " } else { "" },
                        if c.samples > 0 { "measured" } else { "" }
                    ),
                    style,
                    title: format!("{} MHz, {speed} m/s, {} samples", c.freq_khz / 1000, c.samples),
                    text: format!("{text}{marks}"),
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
    Ok(SurfacePage {
        signed_in: v.0.is_some(),
        user: v.name(),
        operator: v.operator(),
        id: r.name.clone(),
        app: inf.app.clone(),
        entropy_from: format!("{:.1}", bin.0),
        entropy_to: format!("{:.1}", bin.1),
        bins: bins
            .into_iter()
            .map(|b| Bin {
                value: format!("{:.2}", b + analysis::ENTROPY_BIN / 2.0),
                label: format!("{:.1}–{:.1} bits", b, b + analysis::ENTROPY_BIN),
                selected: (b - bin.0).abs() < 1e-9,
            })
            .collect(),
        freqs_mhz: inf.freqs_khz.iter().map(|f| f / 1000).collect(),
        rows: grid_rows,
        frontier_json,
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
    energy_kj: String,
    distance: String,
    j_per_m: String,
    hs_j_per_m: String,
    has_baseline: bool,
    ours_pct: u32,
    hs_pct: u32,
    throughput: String,
    savings: String,
}

struct ReportTable {
    by: &'static str,
    groups: Vec<ReportRowView>,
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
    tables: Vec<ReportTable>,
}

#[derive(serde::Deserialize)]
struct ReportParams {
    from: Option<String>,
    to: Option<String>,
}

fn day_ms(date: &str) -> Option<i64> {
    let mut it = date.split('-').map(|p| p.parse::<i64>().ok());
    let (y, m, d) = (it.next()??, it.next()??, it.next()??);
    // Days from the civil date (Howard Hinnant's algorithm).
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * (m + if m > 2 { -3 } else { 9 }) + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    Some((era * 146_097 + doe - 719_468) * 86_400_000)
}

fn date_of(ms: i64) -> String {
    let days = ms.div_euclid(86_400_000);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + if m <= 2 { 1 } else { 0 };
    format!("{y:04}-{m:02}-{d:02}")
}

async fn reports(
    State(s): State<AppState>,
    v: Visitor,
    Query(q): Query<ReportParams>,
) -> Result<ReportsPage, ApiError> {
    let today = now_ms() - now_ms().rem_euclid(86_400_000);
    let from_ms = q.from.as_deref().and_then(day_ms).unwrap_or(today - 6 * 86_400_000);
    let to_ms = q.to.as_deref().and_then(day_ms).unwrap_or(today) + 86_400_000;
    let mut tables = Vec::new();
    for (by, group) in [("robot", GroupBy::Robot), ("environment", GroupBy::Environment)] {
        let report = s.fleet.energy_report(from_ms, to_ms, group).await?;
        let mut groups = report.groups;
        if !groups.is_empty() {
            groups.push(report.total);
        }
        let max = groups
            .iter()
            .flat_map(|g| [g.j_per_m, g.baseline_hs_energy_j.map(|b| b / g.distance_m.max(1e-9))])
            .flatten()
            .fold(0.0, f64::max);
        let pct = |x: Option<f64>| x.map_or(0, |x| if max > 0.0 { (100.0 * x / max).round() as u32 } else { 0 });
        tables.push(ReportTable {
            by,
            groups: groups
                .iter()
                .map(|g| {
                    let hs = g.baseline_hs_energy_j.map(|b| b / g.distance_m.max(1e-9));
                    ReportRowView {
                        key: g.key.clone(),
                        energy_kj: format!("{:.2}", g.energy_j / 1000.0),
                        distance: format!("{:.1}", g.distance_m),
                        j_per_m: or_dash(g.j_per_m.map(|j| format!("{j:.2} J/m"))),
                        hs_j_per_m: or_dash(hs.map(|j| format!("{j:.2}"))),
                        has_baseline: hs.is_some(),
                        ours_pct: pct(g.j_per_m).max(8),
                        hs_pct: pct(hs).max(8),
                        throughput: or_dash(g.mean_throughput.map(|t| format!("{t:.3}"))),
                        savings: or_dash(g.savings_pct.map(|p| format!("{p:.1} %"))),
                    }
                })
                .collect(),
        });
    }
    Ok(ReportsPage {
        signed_in: v.0.is_some(),
        user: v.name(),
        from: date_of(from_ms),
        to: date_of(to_ms - 86_400_000),
        from_ms,
        to_ms,
        tables,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_round_trip() {
        for ms in [0, 86_400_000 * 365, 1_797_176_307_551 - 1_797_176_307_551 % 86_400_000] {
            assert_eq!(day_ms(&date_of(ms)), Some(ms), "{}", date_of(ms));
        }
        assert_eq!(date_of(0), "1970-01-01");
        assert_eq!(day_ms("2026-12-13"), Some(1_797_120_000_000));
        assert_eq!(day_ms("soon"), None);
    }
}
