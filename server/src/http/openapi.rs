//! The OpenAPI document: what utoipa derives from the handlers, completed with what is the same on
//! every route (the error answers each kind of route can give, the robot id, the request timeout),
//! the live streams' events, and the parameters' bounds from the protocol crate, so a generated
//! client or a fuzzer sees exactly what the server accepts and answers.

use proto::params::Range;
use utoipa::openapi::path::{Operation, ParameterIn};
use utoipa::openapi::response::ResponseBuilder;
use utoipa::openapi::schema::{Object, ObjectBuilder, OneOfBuilder, Schema, Type};
use utoipa::openapi::{Content, OpenApi, Ref, RefOr};

#[derive(utoipa::OpenApi)]
#[openapi(
    info(title = "fleet-energy", description = "Fleet state, energy surfaces, remote configuration, mission-planner estimates and energy reports of robots that tune CPU frequency and motor speed together."),
    servers((url = "/", description = "the server that serves this document")),
    modifiers(&BearerAuth),
    security(("bearer" = [])),
    components(schemas(super::error::ErrorBody, crate::service::fleet_page::FleetPageView, super::live::FleetChanges)),
    tags(
        (name = "fleet", description = "Robots, their samples, probes, events and energy surfaces, and the live streams of them"),
        (name = "configuration", description = "Each robot's desired and reported configuration (versioned by `ETag`, changed with `If-Match`), the fleet's defaults, surveys and the audit"),
        (name = "planning", description = "What a mission leg would cost a robot, from its own measurements"),
        (name = "reports", description = "Energy, distance and savings against the HS baseline over any range, as JSON or CSV"),
        (name = "operations", description = "Health, readiness, metrics and the ingest's counters")
    )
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

/// What an error status means wherever a route answers it without saying more (a route's own
/// meaning of a status, as 409 or 412, is written at the route).
fn error_meaning(status: &str) -> Option<String> {
    Some(match status {
        "400" => "the request is malformed (a body that is not one JSON value, an `If-Match` that is not a version); the body says what".to_owned(),
        "401" => "no token, or an unknown one".to_owned(),
        "403" => "the token's role may not do this (or a change signed in by the dashboard's cookie came from another origin)".to_owned(),
        "404" => "no such robot (or, where the route needs it, one that has not reported its grid yet)".to_owned(),
        "408" => format!("the request took longer than {} s (no body)", super::REQUEST_TIMEOUT.as_secs()),
        "413" => format!("the body is over {} KiB", super::BODY_LIMIT / 1024),
        "415" => "the body is not sent as application/json".to_owned(),
        "422" => "an argument is out of bounds or not understood; the body names each".to_owned(),
        "500" => "the server failed; the body points to its log (no internal detail)".to_owned(),
        "503" => "the server cannot take this now; the body says why".to_owned(),
        _ => return None,
    })
}

/// Adds the error answers, their meanings, the robot id, the live streams' events and the
/// parameters' bounds.
pub fn complete(doc: &mut OpenApi) {
    for (path, item) in doc.paths.paths.iter_mut() {
        let methods = [(&mut item.get, false), (&mut item.put, true), (&mut item.post, true), (&mut item.delete, true)];
        for (op, changes) in methods {
            if let Some(op) = op.as_mut() {
                summarise(op);
                add_error_answers(op, changes);
                describe_robot_id(op);
                if let Some(events) = super::live::events_of(path) {
                    document_stream(op, events);
                }
                describe_errors(op);
            }
        }
    }
    bound_params_input(doc);
}

/// A route's doc comment, which utoipa gives whole as its summary when its first paragraph runs
/// over lines: the first sentence as the summary (the list a reader scans, a generated call's
/// first line), the whole as the description.
fn summarise(op: &mut Operation) {
    let Some(text) = op.summary.take() else { return };
    let whole = match op.description.take() {
        Some(rest) => format!("{text}\n\n{rest}"),
        None => text,
    };
    let unwrapped = whole.split("\n\n").map(|p| p.split_whitespace().collect::<Vec<_>>().join(" "));
    let whole: Vec<String> = unwrapped.collect();
    let first = &whole[0];
    let sentence = match first.find(". ") {
        Some(end) => &first[..end],
        None => first.trim_end_matches('.'),
    };
    op.summary = Some(sentence.to_owned());
    op.description = Some(whole.join("\n\n"));
}

/// Every answer a route declares without a description gets its status's meaning.
fn describe_errors(op: &mut Operation) {
    for (status, answer) in op.responses.responses.iter_mut() {
        let RefOr::T(answer) = answer else { continue };
        if answer.description.is_empty()
            && let Some(meaning) = error_meaning(status)
        {
            answer.description = meaning;
        }
    }
}

/// The robot id a path names: the protocol's rule, so an id that can never exist is refused by
/// a client before it asks.
fn describe_robot_id(op: &mut Operation) {
    for p in op.parameters.iter_mut().flatten() {
        let RefOr::T(p) = p else { continue };
        if p.name == "id" && p.parameter_in == ParameterIn::Path {
            p.description = Some("the robot's id".to_owned());
            p.schema = Some(
                ObjectBuilder::new()
                    .schema_type(Type::String)
                    .min_length(Some(1))
                    .max_length(Some(proto::wire::MAX_ID_LEN))
                    .pattern(Some(proto::wire::ROBOT_ID_PATTERN))
                    .examples(["robot-1"])
                    .into(),
            );
        }
    }
}

/// One Server-Sent Event a live stream sends: its `event` name, what it carries, and the schema
/// of its `data` (JSON, or plain text when `None`).
pub struct StreamEvent {
    pub name: &'static str,
    pub description: &'static str,
    pub data: Option<RefOr<Schema>>,
}

impl std::fmt::Debug for StreamEvent {
    // utoipa's schemas implement `Debug` only with its `debug` feature.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StreamEvent").field("name", &self.name).field("json", &self.data.is_some()).finish()
    }
}

/// A stream's answer as one event each (OpenAPI 3.1 gives an event stream's `schema` to each
/// event): `{event, data}` with `data` a string whose JSON is described by `contentSchema`.
fn document_stream(op: &mut Operation, events: Vec<StreamEvent>) {
    let Some(RefOr::T(ok)) = op.responses.responses.get_mut("200") else { return };
    let mut one_of = OneOfBuilder::new().description(Some("one event of the stream"));
    for e in events {
        let mut data = ObjectBuilder::new().schema_type(Type::String);
        if let Some(schema) = e.data {
            data = data.content_media_type("application/json").content_schema(Some(schema));
        }
        one_of = one_of.item(
            ObjectBuilder::new()
                .title(Some(e.name))
                .description(Some(e.description))
                .property("event", ObjectBuilder::new().schema_type(Type::String).enum_values(Some([e.name])))
                .property("data", data)
                .property("id", ObjectBuilder::new().schema_type(Type::String))
                .property("retry", ObjectBuilder::new().schema_type(Type::Integer).minimum(Some(0)))
                .required("event")
                .required("data"),
        );
    }
    ok.content.insert("text/event-stream".to_owned(), RefOr::T(Content::new(Some(RefOr::T(one_of.build().into())))));
}

/// A reference to a component schema, for a stream's event data.
pub fn schema_ref(name: &str) -> RefOr<Schema> {
    RefOr::Ref(Ref::from_schema_name(name))
}

/// An array of a component schema.
pub fn array_of(name: &str) -> RefOr<Schema> {
    RefOr::T(Schema::Array(utoipa::openapi::schema::ArrayBuilder::new().items(schema_ref(name)).build()))
}

/// An error answer with the JSON error body (its description is its status's meaning).
fn error(op: &mut Operation, status: &str) {
    op.responses.responses.entry(status.to_owned()).or_insert_with(|| {
        let body = Content::new(Some(RefOr::Ref(Ref::from_schema_name("ErrorBody"))));
        RefOr::T(ResponseBuilder::new().content("application/json", body).build())
    });
}

/// The errors the extractors answer, by what a route takes: a token (401), an operator's token
/// (403), a path id (404), a query string (422), a JSON body (400, 413, 415, 422).
fn add_error_answers(op: &mut Operation, changes: bool) {
    // An operation that declares `security(())` is open; the rest inherit the bearer requirement.
    let open = op.security.as_ref().is_some_and(|s| s.iter().all(|r| r == &Default::default()));
    // Every route runs under the request timeout, which answers with no body.
    op.responses.responses.entry("408".to_owned()).or_insert_with(|| RefOr::T(ResponseBuilder::new().build()));
    if !open {
        // The routes behind a token read the database, and a failed read is a 500.
        error(op, "500");
        error(op, "401");
        if changes {
            error(op, "403");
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
        error(op, "404");
    }
    if query {
        error(op, "422");
    }
    if op.request_body.is_some() {
        for status in ["400", "413", "415", "422"] {
            error(op, status);
        }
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

#[cfg(test)]
mod tests {
    use serde_json::Value;

    fn document() -> Value {
        serde_json::to_value(super::super::api().1).expect("the document as JSON")
    }

    fn operations(doc: &Value) -> Vec<(String, &Value)> {
        let paths = doc["paths"].as_object().expect("paths");
        paths
            .iter()
            .flat_map(|(path, item)| {
                item.as_object().expect("path item").iter().map(move |(method, op)| (format!("{method} {path}"), op))
            })
            .collect()
    }

    /// A generated client documents each answer from its description (and refuses to generate
    /// without one).
    #[test]
    fn every_answer_of_every_route_is_described() {
        let doc = document();
        for (route, op) in operations(&doc) {
            let answers = op["responses"].as_object().expect("responses");
            assert!(answers.contains_key("408"), "{route}: the request timeout's answer");
            for (status, answer) in answers {
                let text = answer["description"].as_str().unwrap_or_default();
                assert!(!text.trim().is_empty(), "{route} {status} has no description: {answer}");
            }
            assert!(
                op["operationId"].as_str().is_some_and(|id| id.chars().all(|c| c.is_ascii_lowercase() || c == '_')),
                "{route}"
            );
        }
    }

    /// A number a query takes has both bounds, so a fuzzer's (or a client's) extreme is refused
    /// by the schema as by the server.
    #[test]
    fn every_numeric_parameter_is_bounded() {
        let doc = document();
        for (route, op) in operations(&doc) {
            for p in op["parameters"].as_array().into_iter().flatten() {
                let schema = &p["schema"];
                let alternatives = schema["oneOf"].as_array().cloned().unwrap_or_else(|| vec![schema.clone()]);
                for s in alternatives {
                    let kind = s["type"].as_str().or_else(|| s["type"][0].as_str()).unwrap_or_default();
                    if kind == "integer" || kind == "number" {
                        let low = !s["minimum"].is_null() || !s["exclusiveMinimum"].is_null();
                        assert!(low && !s["maximum"].is_null(), "{route} {}: {s}", p["name"]);
                    }
                }
            }
        }
    }

    /// The fleet page's bounds in the document are the ones its query checks.
    #[test]
    fn the_fleet_pages_bounds_are_the_checked_ones() {
        use crate::service::fleet_page::{MAX_PAGE_NUMBER, MAX_PER_PAGE};
        let doc = document();
        let params = doc["paths"]["/api/v1/stream/fleet"]["get"]["parameters"].as_array().expect("parameters").clone();
        let max = |name: &str| params.iter().find(|p| p["name"] == name).and_then(|p| p["schema"]["maximum"].as_u64());
        assert_eq!((max("page"), max("per_page")), (Some(MAX_PAGE_NUMBER.into()), Some(MAX_PER_PAGE.into())));
    }

    /// The path's robot id pattern is the protocol's rule.
    #[test]
    fn the_robot_id_pattern_is_the_protocols_rule() {
        let pattern = regex::Regex::new(proto::wire::ROBOT_ID_PATTERN).expect("pattern");
        let long = "a".repeat(65);
        for id in ["robot-1", "a", "0-0", &long[..64], &long, "", "Robot", "robot_1", "robot/1", "röbot", "robot 1"] {
            assert_eq!(pattern.is_match(id), proto::wire::valid_robot_id(id), "{id:?}");
        }
        let doc = document();
        let param = &doc["paths"]["/api/v1/robots/{id}/config"]["put"]["parameters"][0];
        assert_eq!(
            (param["name"].as_str(), param["schema"]["pattern"].as_str()),
            (Some("id"), Some(proto::wire::ROBOT_ID_PATTERN))
        );
    }

    /// Each live stream documents every event it sends, each `data` with its schema.
    #[test]
    fn the_live_streams_document_each_event() {
        let doc = document();
        for (path, names) in [
            ("/api/v1/stream/fleet", &["fleet", "fleet_changes", "heartbeat", "failure"][..]),
            ("/api/v1/robots/{id}/stream", &["telemetry", "state", "events", "heartbeat", "failure"][..]),
        ] {
            let events =
                doc["paths"][path]["get"]["responses"]["200"]["content"]["text/event-stream"]["schema"]["oneOf"]
                    .as_array()
                    .unwrap_or_else(|| panic!("{path}: events"));
            let documented: Vec<&str> =
                events.iter().map(|e| e["properties"]["event"]["enum"][0].as_str().expect("name")).collect();
            assert_eq!(documented, names, "{path}");
            for e in events.iter().filter(|e| e["title"] != "failure") {
                let data = &e["properties"]["data"];
                assert_eq!(data["contentMediaType"], "application/json", "{path}: {e}");
                let schema = data["contentSchema"].to_string();
                for name in schema.split("#/components/schemas/").skip(1).map(|r| r.split('"').next().expect("name")) {
                    assert!(doc["components"]["schemas"][name].is_object(), "{path}: {name} is not a component");
                }
            }
        }
    }
}
