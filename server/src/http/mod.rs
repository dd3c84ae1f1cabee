//! The only axum code: the REST API under `/api/v1`, its OpenAPI document and Swagger UI, metrics,
//! health, and the dashboard pages.
//!
//! `app()` builds the router so that tests call it directly. Every API route is declared with
//! utoipa, so it appears in `/api/v1/openapi.json` by construction.

mod config;
pub mod error;
pub mod extract;
pub mod listener;
pub mod live;
mod openapi;
pub mod ops;
mod page;
pub mod reports;
mod robots;
pub mod throttle;
mod time_arg;
pub mod watched;

use crate::auth::Tokens;
use crate::ingest::Stats;
use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::{HeaderValue, header};
use std::sync::Arc;
use std::time::Duration;
use tower_http::set_header::SetResponseHeaderLayer;
use tower_http::timeout::TimeoutLayer;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;
use utoipa_swagger_ui::SwaggerUi;

/// What every handler can reach.
#[derive(Debug, Clone)]
pub struct AppState {
    pub stats: Arc<Stats>,
    /// The service layer: every read and every change (robots reached through its link, time
    /// through its clock).
    pub fleet: crate::service::Fleet,
    pub tokens: Arc<Tokens>,
    /// Reads without a token.
    pub public_read: bool,
    /// The dashboard's sign-in.
    pub web: WebSettings,
}

/// How the dashboard signs people in, and what the operations routes show.
#[derive(Debug, Clone, Default)]
pub struct WebSettings {
    /// Mark the login cookie `Secure` (served over HTTPS).
    pub secure_cookie: bool,
    /// Which robots `/metrics` gives series of their own.
    pub metrics: ops::MetricsScope,
    /// The database's disk and the certificates' expiry, for `/metrics`.
    pub watched: Arc<watched::Watched>,
    pub login_throttle: Arc<throttle::LoginThrottle>,
    /// The live pages' server-push streams.
    pub streams: Arc<live::Streams>,
}

/// Largest request body.
pub const BODY_LIMIT: usize = 64 * 1024;
/// Longest a request may take.
pub const REQUEST_TIMEOUT: Duration = Duration::from_secs(15);

/// The API routes and their OpenAPI document.
pub fn api() -> (Router<AppState>, utoipa::openapi::OpenApi) {
    let v1 = OpenApiRouter::new()
        .routes(routes!(robots::list))
        .routes(routes!(robots::one))
        .routes(routes!(robots::telemetry))
        .routes(routes!(robots::probes))
        .routes(routes!(robots::events))
        .routes(routes!(robots::surface))
        .routes(routes!(robots::survey))
        .routes(routes!(robots::estimate))
        .routes(routes!(robots::fleet_estimate))
        .routes(routes!(live::fleet_stream))
        .routes(routes!(live::robot_stream))
        .routes(routes!(config::get_robot, config::put_robot))
        .routes(routes!(config::accept_reported))
        .routes(routes!(config::get_fleet, config::put_fleet))
        .routes(routes!(config::audit))
        .routes(routes!(reports::energy))
        .routes(routes!(reports::energy_csv))
        .routes(routes!(reports::policies))
        .routes(routes!(ops::ingest))
        .routes(routes!(ops::set_aside));
    let ops =
        OpenApiRouter::new().routes(routes!(ops::health)).routes(routes!(ops::ready)).routes(routes!(ops::metrics));
    let (router, mut doc) =
        OpenApiRouter::with_openapi(openapi::ApiDoc::openapi()).nest("/api/v1", v1).merge(ops).split_for_parts();
    openapi::complete(&mut doc);
    (router, doc)
}

/// The whole router.
pub fn app(state: AppState) -> Router {
    let (api, doc) = api();
    api.merge(page::routes())
        .merge(
            // The Swagger UI is this server's files and scripts only, as the dashboard is.
            Router::<AppState>::from(SwaggerUi::new("/api/v1/docs").url("/api/v1/openapi.json", doc)).layer(
                SetResponseHeaderLayer::if_not_present(
                    header::CONTENT_SECURITY_POLICY,
                    HeaderValue::from_static(page::CONTENT_SECURITY_POLICY),
                ),
            ),
        )
        .fallback(page::not_found)
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .layer(SetResponseHeaderLayer::if_not_present(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY")))
        .layer(SetResponseHeaderLayer::if_not_present(
            header::X_CONTENT_TYPE_OPTIONS,
            HeaderValue::from_static("nosniff"),
        ))
        // `same-origin`, not `no-referrer`: under `no-referrer` a page's own changes would carry
        // `Origin: null`, and the cookie's changes are checked against their Origin.
        .layer(SetResponseHeaderLayer::if_not_present(header::REFERRER_POLICY, HeaderValue::from_static("same-origin")))
        .layer(TimeoutLayer::with_status_code(axum::http::StatusCode::REQUEST_TIMEOUT, REQUEST_TIMEOUT))
        .layer(tower_http::trace::TraceLayer::new_for_http())
        .with_state(state)
}

pub use listener::{HttpLimits, serve};
