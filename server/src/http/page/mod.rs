//! The dashboard: server-rendered askama pages (templates in `web/templates`), the login cookie,
//! and the static assets compiled into the binary (nothing is fetched at run time).

use super::AppState;
use super::error::ApiError;
use super::extract::COOKIE;
use crate::auth::{Principal, Role};
use askama::Template;
use askama_web::WebTemplate;
use axum::Extension;
use axum::Router;
use axum::extract::{ConnectInfo, Form, FromRequestParts, Path, State};
use axum::http::request::Parts;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Redirect, Response};
use axum::routing::get;

mod config;
mod live;
mod reports;
mod surface;

/// The dashboard's Content-Security-Policy: scripts, styles, images and requests from this server
/// only, no inline script, no framing. Inline `style` attributes stay allowed (the reports' bars
/// and the surface's cells are sized by them; no script can be injected through a style).
pub const CONTENT_SECURITY_POLICY: &str = "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; \
     img-src 'self' data:; connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; \
     frame-ancestors 'none'";

/// Page routes and assets.
pub fn routes() -> Router<AppState> {
    Router::new()
        .route("/", get(live::fleet))
        .route("/login", get(login_form).post(login))
        .route("/logout", get(logout))
        .route("/robots/{id}", get(live::robot))
        .route("/robots/{id}/surface", get(surface::surface))
        .route("/robots/{id}/config", get(config::config))
        .route("/reports", get(reports::reports))
        .route("/policies", get(reports::policies))
        .route("/static/{*path}", get(asset))
        .layer(tower_http::set_header::SetResponseHeaderLayer::if_not_present(
            header::CONTENT_SECURITY_POLICY,
            header::HeaderValue::from_static(CONTENT_SECURITY_POLICY),
        ))
}

const ASSETS: [(&str, &str, &[u8]); 5] = [
    ("errors.js", "text/javascript; charset=utf-8", include_bytes!("../../../../web/static/errors.js")),
    ("app.js", "text/javascript; charset=utf-8", include_bytes!("../../../../web/static/app.js")),
    ("app.css", "text/css; charset=utf-8", include_bytes!("../../../../web/static/app.css")),
    (
        "vendor/uplot/uPlot.iife.min.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../../../web/static/vendor/uplot/uPlot.iife.min.js"),
    ),
    (
        "vendor/uplot/uPlot.min.css",
        "text/css; charset=utf-8",
        include_bytes!("../../../../web/static/vendor/uplot/uPlot.min.css"),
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

/// An error as a page: the status, what went wrong and a way back, in the dashboard's layout
/// (5xx details are logged, not shown).
#[derive(Template, WebTemplate)]
#[template(path = "error.html")]
struct ErrorPage {
    signed_in: bool,
    user: String,
    status: u16,
    reason: String,
    detail: String,
}

/// What a page handler fails with: rendered as [`ErrorPage`].
pub struct PageError(ApiError);

impl<E: Into<ApiError>> From<E> for PageError {
    fn from(e: E) -> Self {
        PageError(e.into())
    }
}

impl IntoResponse for PageError {
    fn into_response(self) -> Response {
        let (status, _, detail, _) = self.0.parts();
        error_page(status, detail)
    }
}

fn error_page(status: StatusCode, detail: String) -> Response {
    let reason = status.canonical_reason().unwrap_or("Error").to_owned();
    let page = ErrorPage { signed_in: false, user: String::new(), status: status.as_u16(), reason, detail };
    (status, page).into_response()
}

/// What answers a path nothing else serves: JSON under `/api/`, a page elsewhere.
pub async fn not_found(uri: axum::http::Uri) -> Response {
    let detail = format!("nothing at {}", uri.path());
    if uri.path().starts_with("/api/") {
        ApiError::NotFound(detail).into_response()
    } else {
        error_page(StatusCode::NOT_FOUND, detail)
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

/// What a sign-in posted from another site is told.
const CROSS_ORIGIN: &str = "Sign in from this server's own login page.";

async fn login(
    State(s): State<AppState>,
    peer: Option<Extension<ConnectInfo<std::net::SocketAddr>>>,
    headers: axum::http::HeaderMap,
    Form(f): Form<LoginForm>,
) -> Response {
    let addr = peer.map(|Extension(ConnectInfo(a))| a.ip());
    let throttle = &s.web.login_throttle;
    let now = std::time::Instant::now();
    if !super::extract::same_origin_or_unsaid(&headers) {
        let page = LoginPage { signed_in: false, user: String::new(), error: Some(CROSS_ORIGIN.into()) };
        return (StatusCode::FORBIDDEN, page).into_response();
    }
    let token = f.token.trim();
    // A correct token signs in even from a locked address: the lock slows guessing, it must not
    // lock out whoever shares the address.
    if s.tokens.verify(token).is_none() {
        if let Err(wait) = throttle.check(addr, now) {
            let error = format!("Too many failed sign-ins from your address: try again in {} s.", wait.as_secs() + 1);
            let page = LoginPage { signed_in: false, user: String::new(), error: Some(error) };
            let retry = (header::RETRY_AFTER, (wait.as_secs() + 1).to_string());
            return (StatusCode::TOO_MANY_REQUESTS, [retry], page).into_response();
        }
        throttle.failed(addr, now);
        let page = LoginPage { signed_in: false, user: String::new(), error: Some("That token is not valid.".into()) };
        return (StatusCode::UNAUTHORIZED, page).into_response();
    }
    throttle.succeeded(addr, now);
    let secure = if s.web.secure_cookie { "; Secure" } else { "" };
    let cookie = format!("{COOKIE}={token}; HttpOnly; SameSite=Strict; Path=/; Max-Age=604800{secure}");
    ([(header::SET_COOKIE, cookie)], Redirect::to("/")).into_response()
}

async fn logout(State(s): State<AppState>) -> Response {
    let secure = if s.web.secure_cookie { "; Secure" } else { "" };
    let cookie = format!("{COOKIE}=; HttpOnly; SameSite=Strict; Path=/; Max-Age=0{secure}");
    ([(header::SET_COOKIE, cookie)], Redirect::to("/login")).into_response()
}

/// A reading, or a dash when there is none.
fn or_dash(v: Option<String>) -> String {
    v.unwrap_or_else(|| "–".into())
}
