//! The one error type of the HTTP layer: a status and a JSON body `{"error", "detail"}`. 5xx
//! details are logged, never sent.

use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

/// An error answered to a request.
#[derive(Debug)]
pub enum ApiError {
    /// 400: the request is not understood.
    BadRequest(String),
    /// 401: no token or an unknown one.
    Unauthorized,
    /// 403: the token's role may not do this.
    Forbidden(&'static str),
    /// 403: a change carried by the dashboard's cookie from another site's page.
    CrossOrigin,
    /// 404: no such thing.
    NotFound(String),
    /// 409: the robot refused.
    Conflict { field: String, reason: String },
    /// 412: `If-Match` names a version that is no longer current.
    PreconditionFailed(String),
    /// 409: the stored rows cannot be summed into a finite figure.
    NotFinite(String),
    /// 413: body too large.
    TooLarge,
    /// 415: not JSON.
    Unsupported(String),
    /// 422: invalid values, one entry per field.
    Invalid(Vec<FieldError>),
    /// 503: too busy for this now (a bounded resource is full).
    Unavailable(String),
    /// 504: the robot did not answer.
    Timeout(String),
    /// 500: logged here, hidden from the client.
    Internal(String),
}

/// One field's problem.
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct FieldError {
    pub field: String,
    pub message: String,
}

/// The error body.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    /// Short machine-readable kind.
    pub error: String,
    /// What was wrong, for a human.
    pub detail: String,
    /// Field-level errors of a 422.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub fields: Vec<FieldError>,
}

impl ApiError {
    /// A 422 for one field.
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> ApiError {
        ApiError::Invalid(vec![FieldError { field: field.into(), message: message.into() }])
    }
}

impl From<crate::service::ReadError> for ApiError {
    fn from(e: crate::service::ReadError) -> Self {
        use crate::service::ReadError as E;
        match e {
            E::UnknownRobot(_) | E::NoGrid(_) => ApiError::NotFound(e.to_string()),
            E::Invalid(problems) => ApiError::Invalid(
                problems.into_iter().map(|p| FieldError { field: p.field, message: p.message }).collect(),
            ),
            E::NotFinite(_) => ApiError::NotFinite(e.to_string()),
            E::Db(d) => ApiError::Internal(d.to_string()),
        }
    }
}

impl From<crate::service::config::ConfigError> for ApiError {
    fn from(e: crate::service::config::ConfigError) -> Self {
        use crate::service::config::ConfigError as E;
        match e {
            E::UnknownRobot(_) => ApiError::NotFound(e.to_string()),
            E::NoGrid => ApiError::Conflict { field: "robot".into(), reason: e.to_string() },
            E::Invalid(fields) => ApiError::Invalid(
                fields.into_iter().map(|f| FieldError { field: f.field, message: f.message }).collect(),
            ),
            E::Stale { .. } => ApiError::PreconditionFailed(e.to_string()),
            E::Rejected { field, reason } => ApiError::Conflict { field, reason },
            E::Reported(_) => ApiError::Conflict { field: "robot".into(), reason: e.to_string() },
            E::Db(d) => ApiError::Internal(d.to_string()),
        }
    }
}

impl From<crate::service::SurveyError> for ApiError {
    fn from(e: crate::service::SurveyError) -> Self {
        use crate::service::SurveyError as E;
        match e {
            E::UnknownRobot(_) => ApiError::NotFound(e.to_string()),
            E::Offline => ApiError::Conflict { field: "robot".into(), reason: e.to_string() },
            E::Rejected(reason) => ApiError::Conflict { field: "survey".into(), reason },
            E::NoAnswer(_) => ApiError::Timeout(e.to_string()),
            E::Db(d) => ApiError::Internal(d.to_string()),
        }
    }
}

impl ApiError {
    /// The status, the machine-readable kind, the human detail and the fields' problems (a 5xx
    /// detail is logged here and replaced by a pointer to the log).
    pub fn parts(self) -> (StatusCode, &'static str, String, Vec<FieldError>) {
        match self {
            ApiError::BadRequest(d) => (StatusCode::BAD_REQUEST, "bad_request", d, vec![]),
            ApiError::Unauthorized => {
                (StatusCode::UNAUTHORIZED, "unauthorized", "a valid bearer token is required".into(), vec![])
            }
            ApiError::Forbidden(what) => {
                (StatusCode::FORBIDDEN, "forbidden", format!("this needs the {what} role"), vec![])
            }
            ApiError::CrossOrigin => (
                StatusCode::FORBIDDEN,
                "cross_origin",
                "a change signed in by the dashboard's cookie must come from this server's pages \
                 (Origin or Referer naming its host); scripts send a bearer token"
                    .into(),
                vec![],
            ),
            ApiError::NotFound(d) => (StatusCode::NOT_FOUND, "not_found", d, vec![]),
            ApiError::Conflict { field, reason } => (
                StatusCode::CONFLICT,
                "rejected_by_robot",
                format!("{field}: {reason}"),
                vec![FieldError { field, message: reason }],
            ),
            ApiError::PreconditionFailed(d) => (StatusCode::PRECONDITION_FAILED, "stale_version", d, vec![]),
            ApiError::NotFinite(d) => (StatusCode::CONFLICT, "not_finite", d, vec![]),
            ApiError::TooLarge => (StatusCode::PAYLOAD_TOO_LARGE, "too_large", "the body is too large".into(), vec![]),
            ApiError::Unsupported(d) => (StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_media_type", d, vec![]),
            ApiError::Invalid(fields) => {
                let detail =
                    fields.iter().map(|f| format!("{}: {}", f.field, f.message)).collect::<Vec<_>>().join("; ");
                (StatusCode::UNPROCESSABLE_ENTITY, "invalid", detail, fields)
            }
            ApiError::Unavailable(d) => (StatusCode::SERVICE_UNAVAILABLE, "busy", d, vec![]),
            ApiError::Timeout(d) => (StatusCode::GATEWAY_TIMEOUT, "robot_timeout", d, vec![]),
            ApiError::Internal(d) => {
                tracing::error!(detail = %d, "internal error");
                (StatusCode::INTERNAL_SERVER_ERROR, "internal", "see the server log".into(), vec![])
            }
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let (status, error, detail, fields) = self.parts();
        let unauthorized = status == StatusCode::UNAUTHORIZED;
        let mut response = (status, Json(ErrorBody { error: error.into(), detail, fields })).into_response();
        if unauthorized {
            response.headers_mut().insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        response
    }
}
