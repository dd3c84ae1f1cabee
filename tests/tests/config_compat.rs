//! Builds with different parameter tables talk over real Zenoh. A parameter is optional on the
//! wire with its default, and a robot refuses one it does not know, so:
//! - a robot of an older build (schema 2, without `grace_ms`, emulated here on raw Zenoh with the
//!   JSON such a build writes) joins this server: its report reads `grace_ms` as the default, a
//!   change of what it knows applies, and a change of `grace_ms` is refused by the robot (409,
//!   nothing stored as applied);
//! - this build's robot answers a server of an older build (its proposal without `grace_ms`, its
//!   reading of the reply ignoring the field it does not know).

use agent::bus::ZenohOptions;
use agent::wire::{self, ConfigReply};
use fleet_tests::fleet::{db_url, endpoint, eventually, fast, robot, server_with, within};
use fleet_tests::http::request;
use serde_json::{Value, json};
use server::auth::{Role, Tokens};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::bytes::Encoding;

const T: Duration = Duration::from_secs(30);
/// The parameter the older build does not have.
const NEWER: &str = "grace_ms";

fn peer(connect: &[String]) -> ZenohOptions {
    ZenohOptions { connect: connect.to_vec(), ..ZenohOptions::default() }
}

/// The configuration an older build reports: this build's, without [`NEWER`].
fn older_config() -> Value {
    let grid = proto::grid::Grid {
        freqs: vec![proto::units::Khz(345_600), proto::units::Khz(2_035_200)],
        speeds: vec![proto::units::MetresPerSecond(0.2), proto::units::MetresPerSecond(0.5)],
    };
    let params = proto::params::ControlParams::defaults(&grid, proto::params::ControllerKind::Frontier);
    let mut c = serde_json::to_value(proto::params::ConfigWire::from_params(&params, &grid)).expect("json");
    c.as_object_mut().expect("object").remove(NEWER);
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_older_robot_and_this_server_exchange_configurations() {
    let dir = tempfile::tempdir().expect("dir");
    let ep = endpoint();
    let mut tokens = Tokens::in_memory();
    let op = tokens.add("olivia", Role::Operator).expect("token");
    let srv = server_with(&db_url(dir.path()), &[], std::slice::from_ref(&ep), tokens, true).await;
    let old = within(T, "the older robot's session", peer(std::slice::from_ref(&ep)).open()).await.expect("session");
    let id = "r-older";
    let config = Arc::new(Mutex::new(older_config()));
    let info = move |config: &Value| {
        json!({
            "schema": 2, "robot": id, "boot": "b-old", "t_ms": proto::clock::now_ms(), "agent_version": "0.0.9",
            "plant": "sim", "profile": "tx2", "app": "corners", "freqs_khz": [345_600, 2_035_200],
            "speeds_mps": [0.2, 0.5], "telemetry_period_ms": 1000, "config": config,
        })
    };
    // The older robot: its info on query, its configuration queryable (refusing what it does not
    // know, as its build's `deny_unknown_fields` does), its liveliness token last.
    let info_q = old.declare_queryable(wire::key(id, "info")).await.expect("info queryable");
    let for_info = config.clone();
    let info_task = tokio::spawn(async move {
        while let Ok(q) = info_q.recv_async().await {
            let body = info(&for_info.lock().expect("lock")).to_string();
            let _ = q.reply(wire::key(id, "info"), body).encoding(Encoding::APPLICATION_JSON).await;
        }
    });
    let config_q = old.declare_queryable(wire::key(id, "config")).await.expect("config queryable");
    let held = config.clone();
    let asked: Arc<Mutex<Vec<Value>>> = Arc::default();
    let seen = asked.clone();
    let config_task = tokio::spawn(async move {
        while let Ok(q) = config_q.recv_async().await {
            let proposal: Option<Value> = q.payload().and_then(|p| serde_json::from_slice(&p.to_bytes()).ok());
            let answer = match proposal {
                None => json!({"outcome": "applied", "schema": 2, "config": *held.lock().expect("lock")}),
                Some(p) => {
                    seen.lock().expect("lock").push(p.clone());
                    let mut c = held.lock().expect("lock");
                    let unknown = p
                        .as_object()
                        .into_iter()
                        .flatten()
                        .map(|(k, _)| k.as_str())
                        .find(|k| !["schema", "actor"].contains(k) && c.get(*k).is_none());
                    match unknown {
                        Some(field) => json!({"outcome": "rejected", "schema": 2, "field": field,
                            "reason": format!("unknown field `{field}`")}),
                        None => {
                            for (k, v) in p.as_object().into_iter().flatten() {
                                if !["schema", "actor"].contains(&k.as_str()) {
                                    c[k] = v.clone();
                                }
                            }
                            json!({"outcome": "applied", "schema": 2, "config": *c})
                        }
                    }
                }
            };
            let _ = q.reply(wire::key(id, "config"), answer.to_string()).encoding(Encoding::APPLICATION_JSON).await;
        }
    });
    let _alive = old.liveliness().declare_token(wire::key(id, "alive")).await.expect("token");

    // Its report reads the parameter it does not have as the default.
    let state = eventually(T, "the older robot known, online, with its grid", || async {
        let r = request(srv.http_addr, "GET", &format!("/api/v1/robots/{id}/config"), None, None).await;
        let v = r.json();
        if r.status == 200 && v["reported"].is_object() { Ok(v) } else { Err(r.body) }
    })
    .await;
    assert_eq!(state["reported"][NEWER], 2000, "absent on the wire: the default: {state}");
    eventually(T, "the older robot online", || async {
        let v = request(srv.http_addr, "GET", &format!("/api/v1/robots/{id}"), None, None).await.json();
        if v["online"] == true { Ok(()) } else { Err(v) }
    })
    .await;

    // A change of what it knows applies; the proposal it got names only that.
    let path = format!("/api/v1/robots/{id}/config");
    let ok = request(srv.http_addr, "PUT", &path, Some(&op), Some(r#"{"settle_ms": 700}"#)).await;
    assert_eq!(ok.status, 200, "{}", ok.body);
    assert_eq!(ok.json()["config"]["settle_ms"], 700, "{}", ok.body);
    assert_eq!(ok.json()["config"][NEWER], 2000, "{}", ok.body);
    let last = asked.lock().expect("lock").last().cloned().expect("a proposal");
    assert!(last.get(NEWER).is_none(), "the server sent only the change: {last}");
    // A change of the parameter it does not know: refused by the robot, named, nothing applied.
    let refused = request(srv.http_addr, "PUT", &path, Some(&op), Some(&format!(r#"{{"{NEWER}": 3000}}"#))).await;
    assert_eq!(refused.status, 409, "{}", refused.body);
    assert!(refused.body.contains(NEWER), "{}", refused.body);
    assert!(config.lock().expect("lock").get(NEWER).is_none(), "the older robot changed nothing");
    let after = request(srv.http_addr, "GET", &path, None, None).await.json();
    // The refusal stored nothing: the desired configuration and its version are the applied change's.
    assert_eq!((after["desired"]["settle_ms"].clone(), after["version"].clone()), (json!(700), json!(1)), "{after}");
    assert!(after["desired"].get(NEWER).is_none(), "{after}");

    info_task.abort();
    config_task.abort();
    let _ = old.close().await;
    srv.stop().await;
}

/// What an older server's build reads of a reply: the configuration without [`NEWER`] (its struct
/// does not have it; serde skips what a struct does not name).
#[derive(Debug, serde::Deserialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
enum OlderReply {
    Applied { config: OlderConfig },
    Rejected { reason: String },
}

#[derive(Debug, serde::Deserialize)]
struct OlderConfig {
    controller: String,
    settle_ms: u64,
    measure_ms: u64,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn this_robot_answers_an_older_server() {
    let ep = endpoint();
    // The older server: a router session on the endpoint, asking as that build asks.
    let older = ZenohOptions { listen: vec![ep.clone()], mode: Some(session::ZenohMode::Router), ..Default::default() };
    let server = within(T, "the older server's session", older.open()).await.expect("session");
    let r = robot(fast("r-newer"), peer(std::slice::from_ref(&ep))).await;
    let ask = |payload: Option<Value>| {
        let server = &server;
        async move {
            let mut get = server.get(wire::key("r-newer", "config")).timeout(Duration::from_secs(10));
            if let Some(p) = payload {
                get = get.payload(p.to_string());
            }
            let replies = get.await.map_err(|e| e.to_string())?;
            let reply = within(T, "a reply", replies.recv_async()).await.map_err(|e| e.to_string())?;
            let bytes = reply.into_result().map_err(|e| format!("{e:?}"))?.payload().to_bytes().to_vec();
            let this_build: ConfigReply = wire::decode(&bytes).map_err(|e| e.to_string())?;
            let older: OlderReply = serde_json::from_slice(&bytes).map_err(|e| e.to_string())?;
            Ok::<_, String>((this_build, older))
        }
    };
    let (_, first) = eventually(T, "the robot answers", || ask(None)).await;
    assert!(matches!(first, OlderReply::Applied { .. }), "{first:?}");
    // A proposal as the older build writes it: schema 2, no field it does not have.
    let proposal = json!({"schema": 2, "actor": "older-server", "settle_ms": 800, "measure_ms": 1500});
    let (this_build, older) = ask(Some(proposal)).await.expect("a reply");
    match older {
        OlderReply::Applied { config } => {
            assert_eq!((config.settle_ms, config.measure_ms, config.controller.as_str()), (800, 1500, "frontier"));
        }
        other => panic!("the older server read {other:?}"),
    }
    match this_build {
        ConfigReply::Applied { config, .. } => assert_eq!(config.grace_ms, 2000, "the robot kept its own value"),
        other => panic!("{other:?}"),
    }
    // A change the robot refuses reads as a refusal on the older side too.
    let (_, refused) = ask(Some(json!({"schema": 2, "settle_ms": 5}))).await.expect("a reply");
    assert!(matches!(&refused, OlderReply::Rejected { reason } if reason.contains("settle_ms")), "{refused:?}");
    r.stop().await;
    let _ = server.close().await;
}
