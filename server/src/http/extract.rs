//! Extractors that answer bad input with [`ApiError`]: bearer or cookie authentication with
//! roles, JSON bodies (unknown fields and bad values are 422 naming the field), query strings.

use super::AppState;
use super::error::ApiError;
use crate::auth::{Principal, Role};
use axum::extract::rejection::{JsonRejection, QueryRejection};
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::header;
use axum::http::request::Parts;
use serde::de::DeserializeOwned;

/// The cookie the dashboard's login sets.
pub const COOKIE: &str = "fe_token";

fn token(parts: &Parts) -> Option<String> {
    if let Some(v) = parts.headers.get(header::AUTHORIZATION).and_then(|v| v.to_str().ok())
        && let Some(t) = v.strip_prefix("Bearer ")
    {
        return Some(t.trim().to_owned());
    }
    let cookies = parts.headers.get_all(header::COOKIE);
    cookies
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|c| c.trim().split_once('='))
        .find(|(k, _)| *k == COOKIE)
        .map(|(_, v)| v.to_owned())
}

fn principal(parts: &Parts, state: &AppState) -> Result<Option<Principal>, ApiError> {
    match token(parts) {
        None => Ok(None),
        Some(t) => state.tokens.verify(&t).map(Some).ok_or(ApiError::Unauthorized),
    }
}

/// A request allowed to read: a viewer or operator token, or anyone with `--public-read`.
#[derive(Debug)]
pub struct Reader(pub Option<Principal>);

impl FromRequestParts<AppState> for Reader {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        match principal(parts, state)? {
            Some(p) => Ok(Reader(Some(p))),
            None if state.public_read => Ok(Reader(None)),
            None => Err(ApiError::Unauthorized),
        }
    }
}

/// A request allowed to change things: an operator token.
#[derive(Debug)]
pub struct Operator(pub Principal);

impl FromRequestParts<AppState> for Operator {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        match principal(parts, state)? {
            Some(p) if p.role == Role::Operator => Ok(Operator(p)),
            Some(_) => Err(ApiError::Forbidden("operator")),
            None => Err(ApiError::Unauthorized),
        }
    }
}

/// A JSON body whose rejections are [`ApiError`]s.
#[derive(Debug)]
pub struct ApiJson<T>(pub T);

/// The field a serde error names, if any.
fn serde_field(message: &str) -> String {
    if let Some(rest) = message.split("unknown field `").nth(1) {
        return rest.split('`').next().unwrap_or("body").to_owned();
    }
    if let Some(rest) = message.split("missing field `").nth(1) {
        return rest.split('`').next().unwrap_or("body").to_owned();
    }
    message.split_once(": ").map(|(path, _)| path.to_owned()).filter(|p| !p.contains(' ')).unwrap_or("body".into())
}

impl<T: DeserializeOwned, S: Send + Sync> FromRequest<S> for ApiJson<T> {
    type Rejection = ApiError;
    async fn from_request(req: Request, state: &S) -> Result<Self, ApiError> {
        match axum::Json::<T>::from_request(req, state).await {
            Ok(axum::Json(v)) => Ok(ApiJson(v)),
            Err(JsonRejection::JsonDataError(e)) => {
                let message = e.body_text();
                let message = message
                    .strip_prefix("Failed to deserialize the JSON body into the target type: ")
                    .unwrap_or(&message)
                    .to_owned();
                Err(ApiError::invalid(serde_field(&message), message))
            }
            Err(JsonRejection::JsonSyntaxError(e)) => {
                // A value JSON cannot hold (NaN, Infinity, 1e999) fails as syntax, but the parser
                // knows which field it was in: that is an invalid value, named.
                let message = e.body_text();
                let message =
                    message.strip_prefix("Failed to parse the request body as JSON: ").unwrap_or(&message).to_owned();
                match message.split_once(": ") {
                    Some((path, _)) if !path.is_empty() && !path.contains(' ') => {
                        Err(ApiError::invalid(path, format!("{message} (numbers must be finite JSON numbers)")))
                    }
                    _ => Err(ApiError::BadRequest(message)),
                }
            }
            Err(JsonRejection::MissingJsonContentType(_)) => {
                Err(ApiError::Unsupported("send the body as Content-Type: application/json".into()))
            }
            Err(JsonRejection::BytesRejection(e)) if e.status() == axum::http::StatusCode::PAYLOAD_TOO_LARGE => {
                Err(ApiError::TooLarge)
            }
            Err(e) => Err(ApiError::BadRequest(e.body_text())),
        }
    }
}

/// A query string whose rejections are [`ApiError`]s.
#[derive(Debug)]
pub struct ApiQuery<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequestParts<S> for ApiQuery<T> {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        match axum::extract::Query::<T>::from_request_parts(parts, state).await {
            Ok(axum::extract::Query(v)) => Ok(ApiQuery(v)),
            Err(QueryRejection::FailedToDeserializeQueryString(e)) => {
                let message = e.body_text();
                let message =
                    message.strip_prefix("Failed to deserialize query string: ").unwrap_or(&message).to_owned();
                Err(ApiError::invalid(serde_field(&message), message))
            }
            Err(e) => Err(ApiError::BadRequest(e.body_text())),
        }
    }
}
