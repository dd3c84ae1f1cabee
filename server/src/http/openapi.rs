//! The OpenAPI document: what utoipa derives from the handlers, completed with what is the same on
//! every route (the error answers each kind of route can give) and with the parameters' bounds
//! from the protocol crate, so a generated client or a fuzzer sees exactly what the server accepts.

use proto::params::Range;
use utoipa::openapi::path::{Operation, ParameterIn};
use utoipa::openapi::response::ResponseBuilder;
use utoipa::openapi::schema::{Object, Schema};
use utoipa::openapi::{Content, OpenApi, Ref, RefOr};

#[derive(utoipa::OpenApi)]
#[openapi(
    info(title = "fleet-energy", description = "Fleet state, energy surfaces, remote configuration, mission-planner estimates and energy reports of robots that tune CPU frequency and motor speed together."),
    modifiers(&BearerAuth),
    security(("bearer" = [])),
    components(schemas(super::error::ErrorBody)),
    tags((name = "fleet"), (name = "configuration"), (name = "planning"), (name = "reports"), (name = "operations"))
)]
pub struct ApiDoc;

struct BearerAuth;

impl utoipa::Modify for BearerAuth {
    fn modify(&self, openapi: &mut OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).bearer_format("token").build()),
        );
    }
}

/// Adds the error answers and the parameters' bounds.
pub fn complete(doc: &mut OpenApi) {
    for item in doc.paths.paths.values_mut() {
        let methods = [(&mut item.get, false), (&mut item.put, true), (&mut item.post, true), (&mut item.delete, true)];
        for (op, changes) in methods {
            if let Some(op) = op.as_mut() {
                add_error_answers(op, changes);
            }
        }
    }
    bound_params_input(doc);
}

fn error(op: &mut Operation, status: &str, description: &str) {
    op.responses.responses.entry(status.to_owned()).or_insert_with(|| {
        let body = Content::new(Some(RefOr::Ref(Ref::from_schema_name("ErrorBody"))));
        RefOr::T(ResponseBuilder::new().description(description).content("application/json", body).build())
    });
}

/// The errors the extractors answer, by what a route takes: a token (401), an operator's token
/// (403), a path id (404), a query string (422), a JSON body (400, 413, 415, 422).
fn add_error_answers(op: &mut Operation, changes: bool) {
    // An operation that declares `security(())` is open; the rest inherit the bearer requirement.
    let open = op.security.as_ref().is_some_and(|s| s.iter().all(|r| r == &Default::default()));
    if !open {
        error(op, "401", "no token, or an unknown one");
        if changes {
            error(op, "403", "the token's role may not do this");
        }
    }
    let params = op.parameters.iter().flatten().filter_map(|p| match p {
        RefOr::T(p) => Some(p.parameter_in.clone()),
        RefOr::Ref(_) => None,
    });
    let (mut path, mut query) = (false, false);
    for place in params {
        path |= place == ParameterIn::Path;
        query |= place == ParameterIn::Query;
    }
    if path {
        error(op, "404", "no such robot");
    }
    if query {
        error(op, "422", "a query parameter is out of bounds or not understood; the body names it");
    }
    if op.request_body.is_some() {
        error(op, "400", "the body is not one JSON value");
        error(op, "413", "the body is over 64 KiB");
        error(op, "415", "the body is not sent as application/json");
        error(op, "422", "a field is invalid; the body names each");
    }
}

fn object<'a>(doc: &'a mut OpenApi, schema: &str, field: &str) -> Option<&'a mut Object> {
    let components = doc.components.as_mut()?;
    let RefOr::T(Schema::Object(o)) = components.schemas.get_mut(schema)? else { return None };
    match o.properties.get_mut(field)? {
        RefOr::T(Schema::Object(p)) => Some(p),
        _ => None,
    }
}

/// The ranges [`ControlParams::with_all`](proto::params::ControlParams::with_all) enforces, in the
/// request body's schema (the grid-bound values can only be said to be positive: each robot's grid
/// decides the rest, and the answer names the values it allows).
fn bound_params_input(doc: &mut OpenApi) {
    let f = |v: f64| Some(utoipa::Number::Float(v));
    let u = |v: u64| Some(utoipa::Number::UInt(v as usize));
    let mut set = |schema: &str, field: &str, edit: &dyn Fn(&mut Object)| {
        if let Some(o) = object(doc, schema, field) {
            edit(o);
        } else {
            tracing::warn!(schema, field, "OpenAPI: no such property to bound");
        }
    };
    // The table's ranges: a new parameter is bounded here by itself.
    for spec in proto::params::SCALARS {
        set("ParamsInput", spec.name, &|o| match spec.range {
            Range::Number { lo, hi, lo_open: true, .. } => (o.exclusive_minimum, o.maximum) = (f(lo), f(hi)),
            Range::Number { lo, hi, lo_open: false, .. } => (o.minimum, o.maximum) = (f(lo), f(hi)),
            Range::Whole { lo, hi, .. } => (o.minimum, o.maximum) = (u(lo), u(hi)),
        });
    }
    set("ParamsInput", "controller", &|o| {
        let remote = proto::params::ControllerKind::ALL
            .iter()
            .filter(|k| **k != proto::params::ControllerKind::Oracle)
            .map(|k| serde_json::Value::from(k.as_str()));
        o.enum_values = Some(remote.chain([serde_json::Value::Null]).collect());
    });
    set("ParamsInput", "safe_freq_khz", &|o| o.minimum = u(1));
    set("ParamsInput", "safe_speed_mps", &|o| o.minimum = f(0.0));
    set("PinnedInput", "freq_khz", &|o| o.minimum = u(1));
    set("PinnedInput", "speed_mps", &|o| o.minimum = f(0.0));
}
