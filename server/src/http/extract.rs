//! Extractors that answer bad input with [`ApiError`]: bearer or cookie authentication with
//! roles, JSON bodies (unknown fields and bad values are 422 naming the field), query strings.
//!
//! A change authenticated by the dashboard's cookie must also say it comes from this server's
//! own pages (`Origin`, or `Referer`, naming the request's `Host`): `SameSite=Strict` alone is
//! one browser setting away from a cross-site request forgery. A bearer token is never sent by a
//! browser on its own, so it needs no such check.

use super::AppState;
use super::error::ApiError;
use crate::auth::{Principal, Role};
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::request::Parts;
use axum::http::{HeaderMap, header};
use serde::de::DeserializeOwned;

/// The cookie the dashboard's login sets.
pub const COOKIE: &str = "fe_token";

/// How a request carried its token.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Carried {
    Bearer,
    Cookie,
}

fn token(parts: &Parts) -> Option<(String, Carried)> {
    if let Some(v) = parts.headers.get(header::AUTHORIZATION).and_then(|v| v.to_str().ok())
        && let Some(t) = v.strip_prefix("Bearer ")
    {
        return Some((t.trim().to_owned(), Carried::Bearer));
    }
    let cookies = parts.headers.get_all(header::COOKIE);
    cookies
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|c| c.trim().split_once('='))
        .find(|(k, _)| *k == COOKIE)
        .map(|(_, v)| (v.to_owned(), Carried::Cookie))
}

/// The token a request carries, however it carries it.
pub fn token_of(parts: &Parts) -> Option<String> {
    token(parts).map(|(t, _)| t)
}

fn principal(parts: &Parts, state: &AppState) -> Result<Option<(Principal, Carried)>, ApiError> {
    match token(parts) {
        None => Ok(None),
        Some((t, carried)) => state.tokens.verify(&t).map(|p| Some((p, carried))).ok_or(ApiError::Unauthorized),
    }
}

/// The authority (`host[:port]`) of an `Origin` or `Referer` value; `None` for `null` or junk.
fn authority_of(url: &str) -> Option<&str> {
    let (scheme, rest) = url.split_once("://")?;
    if !matches!(scheme, "http" | "https") {
        return None;
    }
    let authority = rest.split(['/', '?', '#']).next()?;
    (!authority.is_empty() && !authority.contains('@')).then_some(authority)
}

/// What the request's `Origin` (else `Referer`) says about where it was sent from: `Some(true)`
/// this server's pages, `Some(false)` anywhere else (or `Origin: null`), `None` not said.
fn from_this_origin(headers: &HeaderMap) -> Option<bool> {
    let host = headers.get(header::HOST).and_then(|v| v.to_str().ok());
    let said = headers.get(header::ORIGIN).or_else(|| headers.get(header::REFERER))?;
    let authority = said.to_str().ok().and_then(authority_of);
    Some(matches!((authority, host), (Some(a), Some(h)) if a.eq_ignore_ascii_case(h)))
}

/// Not sent from another site: same-origin, or a client that did not say (not a browser).
pub fn same_origin_or_unsaid(headers: &HeaderMap) -> bool {
    from_this_origin(headers) != Some(false)
}

/// A request allowed to read: a viewer or operator token, or anyone with `--public-read`.
#[derive(Debug)]
pub struct Reader(pub Option<Principal>);

impl FromRequestParts<AppState> for Reader {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        match principal(parts, state)? {
            Some((p, _)) => Ok(Reader(Some(p))),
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
            Some((p, Carried::Cookie)) if from_this_origin(&parts.headers) != Some(true) => {
                tracing::warn!(who = %p.name, origin = ?parts.headers.get(header::ORIGIN), "cross-origin change refused");
                Err(ApiError::CrossOrigin)
            }
            Some((p, _)) if p.role == Role::Operator => Ok(Operator(p)),
            Some(_) => Err(ApiError::Forbidden("operator")),
            None => Err(ApiError::Unauthorized),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_this_servers_own_pages_are_its_origin() {
        // (Host, Origin, Referer, verdict)
        type Row<'a> = (Option<&'a str>, Option<&'a str>, Option<&'a str>, Option<bool>);
        let table: [Row; 10] = [
            (Some("fleet:8080"), Some("http://fleet:8080"), None, Some(true)),
            (Some("fleet:8080"), Some("https://FLEET:8080"), None, Some(true)),
            (Some("fleet:8080"), None, Some("http://fleet:8080/robots/r1/config"), Some(true)),
            (Some("fleet:8080"), Some("http://evil.example"), Some("http://fleet:8080/"), Some(false)),
            (Some("fleet:8080"), Some("http://fleet:8081"), None, Some(false)),
            (Some("fleet:8080"), Some("null"), None, Some(false)),
            (Some("fleet:8080"), Some("http://user@fleet:8080"), None, Some(false)),
            (Some("fleet:8080"), Some("file://fleet:8080"), None, Some(false)),
            (None, Some("http://fleet:8080"), None, Some(false)),
            (Some("fleet:8080"), None, None, None),
        ];
        for (host, origin, referer, verdict) in table {
            let mut h = HeaderMap::new();
            for (name, value) in [(header::HOST, host), (header::ORIGIN, origin), (header::REFERER, referer)] {
                if let Some(v) = value {
                    h.insert(name, v.parse().expect("header"));
                }
            }
            assert_eq!(from_this_origin(&h), verdict, "host {host:?} origin {origin:?} referer {referer:?}");
        }
    }
}

/// A JSON body whose rejections are [`ApiError`]s.
#[derive(Debug)]
pub struct ApiJson<T>(pub T);

/// A deserialisation error as a response: the path of the field that failed (from
/// serde_path_to_error, never parsed out of a message), what was wrong with it.
fn refused(e: serde_path_to_error::Error<impl std::fmt::Display>, syntax: bool) -> ApiError {
    let path = e.path().to_string();
    // "." is the root; "?" a place the parser had not named yet (not JSON at all).
    let field = if path == "." || path.contains('?') { "body".to_owned() } else { path };
    let message = e.into_inner().to_string();
    if syntax {
        // A value JSON cannot hold (NaN, Infinity, 1e999) fails as syntax inside a field: that is
        // an invalid value, named. A body that is not JSON at all is a bad request.
        if field == "body" {
            ApiError::BadRequest(format!("the body is not JSON: {message}"))
        } else {
            ApiError::invalid(field, format!("{message} (numbers must be finite JSON numbers)"))
        }
    } else {
        ApiError::invalid(field, message)
    }
}

fn is_json(req: &Request) -> bool {
    req.headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|ct| ct.split(';').next())
        .map(|m| m.trim().to_ascii_lowercase())
        .is_some_and(|m| m == "application/json" || (m.starts_with("application/") && m.ends_with("+json")))
}

impl<T: DeserializeOwned, S: Send + Sync> FromRequest<S> for ApiJson<T> {
    type Rejection = ApiError;
    async fn from_request(req: Request, state: &S) -> Result<Self, ApiError> {
        if !is_json(&req) {
            return Err(ApiError::Unsupported("send the body as Content-Type: application/json".into()));
        }
        let bytes = axum::body::Bytes::from_request(req, state).await.map_err(|e| {
            if e.status() == axum::http::StatusCode::PAYLOAD_TOO_LARGE {
                ApiError::TooLarge
            } else {
                ApiError::BadRequest(e.body_text())
            }
        })?;
        // Every body is a JSON object: serde would also read a struct from an array of its fields.
        if bytes.iter().find(|b| !b.is_ascii_whitespace()) != Some(&b'{') {
            return Err(ApiError::BadRequest("the body must be one JSON object".into()));
        }
        let mut de = serde_json::Deserializer::from_slice(&bytes);
        match serde_path_to_error::deserialize::<_, T>(&mut de) {
            Ok(v) => match de.end() {
                Ok(()) => Ok(ApiJson(v)),
                Err(e) => Err(ApiError::BadRequest(format!("the body is not one JSON value: {e}"))),
            },
            Err(e) => {
                let syntax = !matches!(e.inner().classify(), serde_json::error::Category::Data);
                Err(refused(e, syntax))
            }
        }
    }
}

/// A query string whose rejections are [`ApiError`]s.
#[derive(Debug)]
pub struct ApiQuery<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequestParts<S> for ApiQuery<T> {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, ApiError> {
        let query = parts.uri.query().unwrap_or_default();
        let de = serde_urlencoded::Deserializer::new(form_urlencoded::parse(query.as_bytes()));
        serde_path_to_error::deserialize::<_, T>(de).map(ApiQuery).map_err(|e| refused(e, false))
    }
}
