//! Remote configuration against real robots: concurrent changes apply one at a time and every view
//! agrees (the robot, the server's desired value, the audit, whose `old` values chain); a stale
//! `If-Match` is 412; a robot that starts with the server, or a server restarted on an empty
//! database while robots run, learns every grid within seconds and can configure it.

use agent::bus::ZenohOptions;
use fleet_tests::fleet::{db_url, endpoint, eventually, fast, robot, server_with};
use fleet_tests::http::{Response, raw, request};
use serde_json::Value;
use std::net::SocketAddr;
use std::time::Duration;

const T: Duration = Duration::from_secs(40);

fn peer(connect: &[String]) -> ZenohOptions {
    ZenohOptions { connect: connect.to_vec(), ..ZenohOptions::default() }
}

async fn config_of(addr: SocketAddr, robot: &str) -> Response {
    request(addr, "GET", &format!("/api/v1/robots/{robot}/config"), None, None).await
}

/// Waits until the server knows the robot's grid (its reported configuration is there).
async fn grid_known(addr: SocketAddr, robot: &str, timeout: Duration) {
    eventually(timeout, &format!("{robot}'s grid known to the server"), || async {
        let r = config_of(addr, robot).await;
        if r.status == 200 && r.json()["reported"].is_object() { Ok(()) } else { Err(r) }
    })
    .await
}

fn parse(s: &Value) -> Value {
    serde_json::from_str(s.as_str().unwrap_or("null")).unwrap_or(Value::Null)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_changes_apply_one_at_a_time_and_every_view_agrees() {
    let dir = tempfile::tempdir().expect("dir");
    let ep = endpoint();
    let (srv, token) = server(&db_url(dir.path()), std::slice::from_ref(&ep)).await;
    let addr = srv.http_addr;
    let _r = robot(fast("r-serial"), peer(std::slice::from_ref(&ep))).await;
    grid_known(addr, "r-serial", T).await;

    let puts = (0..10u64).map(|i| {
        let token = token.clone();
        async move {
            let body = format!(r#"{{"settle_ms": {}}}"#, 1000 + 100 * i);
            request(addr, "PUT", "/api/v1/robots/r-serial/config", Some(&token), Some(&body)).await
        }
    });
    let answers = futures::future::join_all(puts).await;
    for a in &answers {
        assert_eq!(a.status, 200, "every change applies: {a:?}");
    }
    let versions: std::collections::BTreeSet<i64> =
        answers.iter().map(|a| a.json()["version"].as_i64().expect("version")).collect();
    assert_eq!(versions.len(), 10, "each change got its own version: {versions:?}");

    // The robot's reported value, the desired value and the last audit row agree.
    let audit = eventually(T, "robot, desired and audit agree", || async {
        let c = config_of(addr, "r-serial").await.json();
        let audit = request(addr, "GET", "/api/v1/audit?robot=r-serial", None, None).await.json();
        let applied: Vec<Value> =
            // Newest first: reversed, the changes in the order they applied.
            audit["items"].as_array().expect("audit").iter().rev().filter(|a| a["outcome"] == "applied").cloned().collect();
        let last = applied.last().map(|a| parse(&a["new"])["settle_ms"].clone());
        let (reported, desired) = (c["reported"]["settle_ms"].clone(), c["desired"]["settle_ms"].clone());
        if applied.len() == 10 && Some(&reported) == last.as_ref() && reported == desired {
            Ok(applied)
        } else {
            Err((c, applied.len(), last))
        }
    })
    .await;
    // Each change's `old` is what the previous one applied: a chain without repeats.
    let olds: Vec<Value> = audit.iter().map(|a| parse(&a["old"])["settle_ms"].clone()).collect();
    let news: Vec<Value> = audit.iter().map(|a| parse(&a["new"])["settle_ms"].clone()).collect();
    for i in 1..audit.len() {
        assert_eq!(olds[i], news[i - 1], "audit row {i}: old is the value it replaced\nolds {olds:?}\nnews {news:?}");
    }
    let distinct: std::collections::BTreeSet<String> = olds.iter().map(Value::to_string).collect();
    assert_eq!(distinct.len(), olds.len(), "no two changes replaced the same value: {olds:?}");

    // A stale If-Match is refused and changes nothing; the current one applies.
    let current = config_of(addr, "r-serial").await;
    let tag = current.header("etag").expect("ETag").to_owned();
    let ok = raw(
        addr,
        "PUT",
        "/api/v1/robots/r-serial/config",
        Some(&token),
        Some(r#"{"settle_ms": 2500}"#),
        &[("If-Match", &tag)],
    )
    .await;
    assert_eq!(ok.status, 200, "{ok:?}");
    assert_ne!(ok.header("etag"), Some(tag.as_str()), "a change moves the version");
    let stale = raw(
        addr,
        "PUT",
        "/api/v1/robots/r-serial/config",
        Some(&token),
        Some(r#"{"settle_ms": 2600}"#),
        &[("If-Match", &tag)],
    )
    .await;
    assert_eq!(stale.status, 412, "{stale:?}");
    assert_eq!(stale.json()["error"], "stale_version");
    let after = config_of(addr, "r-serial").await.json();
    assert_eq!(after["desired"]["settle_ms"], 2500, "the stale change stored nothing: {after}");
    srv.stop().await;
}

/// A server readable without a token, with one operator token.
async fn server(db: &str, listen: &[String]) -> (server::serve::Running, String) {
    let mut tokens = server::auth::Tokens::in_memory();
    let operator = tokens.add("olivia", server::auth::Role::Operator).expect("token");
    (server_with(db, &[], listen, tokens, true).await, operator)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_started_with_the_server_and_a_server_restarted_empty_both_learn_the_grid() {
    let dir = tempfile::tempdir().expect("dir");
    let ep = endpoint();
    // Server and robot at the same moment.
    // Separate tasks: a robot's session retries its connection until the server listens.
    let (url, listen) = (db_url(dir.path()), vec![ep.clone()]);
    let starting = tokio::spawn(async move { server(&url, &listen).await });
    let r = robot(fast("r-together"), peer(std::slice::from_ref(&ep))).await;
    let (srv, token) = starting.await.expect("server task");
    grid_known(srv.http_addr, "r-together", Duration::from_secs(10)).await;
    let put =
        request(srv.http_addr, "PUT", "/api/v1/robots/r-together/config", Some(&token), Some(r#"{"settle_ms": 800}"#))
            .await;
    assert_eq!(put.status, 200, "{put:?}");
    srv.stop().await;

    // The server comes back on an empty database while the robot keeps running.
    let fresh = tempfile::tempdir().expect("dir");
    let (srv, token) = server(&db_url(fresh.path()), std::slice::from_ref(&ep)).await;
    grid_known(srv.http_addr, "r-together", Duration::from_secs(15)).await;
    let put =
        request(srv.http_addr, "PUT", "/api/v1/robots/r-together/config", Some(&token), Some(r#"{"settle_ms": 900}"#))
            .await;
    assert_eq!(put.status, 200, "{put:?}");
    assert_eq!(put.json()["config"]["settle_ms"], 900);
    r.stop().await;
    srv.stop().await;
}
