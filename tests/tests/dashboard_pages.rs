//! The dashboard's pages over real HTTP: login and its cookie, every page rendered from a live
//! robot's data, operator controls only for operators, assets served from the binary.
//! (Browser-driven tests are the next step: see the closing note.)

use agent::bus::ZenohOptions;
use fleet_tests::fleet::{db_url, endpoint, eventually, fast, robot, server_with};
use fleet_tests::http::{raw, request};
use server::auth::{Role, Tokens};
use std::time::Duration;

const T: Duration = Duration::from_secs(40);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pages_render_live_data_and_hide_operator_controls_from_viewers() {
    let dir = tempfile::tempdir().expect("dir");
    let ep = endpoint();
    let mut store = Tokens::in_memory();
    let op = store.add("olivia", Role::Operator).expect("token");
    let viewer = store.add("victor", Role::Viewer).expect("token");
    let srv = server_with(&db_url(dir.path()), &[], std::slice::from_ref(&ep), store, false).await;
    let addr = srv.http_addr;
    let r = robot(fast("r-page"), ZenohOptions { connect: vec![ep.clone()], ..ZenohOptions::default() }).await;
    eventually(T, "probes to draw", || async {
        let p = request(addr, "GET", "/api/v1/robots/r-page/probes", Some(&viewer), None).await;
        if p.json()["items"].as_array().is_some_and(|a| a.len() >= 3) { Ok(()) } else { Err(p.body) }
    })
    .await;

    // Not signed in: to the login page.
    let anon = request(addr, "GET", "/", None, None).await;
    assert_eq!(anon.status, 303, "{anon:?}");
    assert_eq!(anon.header("location"), Some("/login"));
    assert_eq!(request(addr, "GET", "/login", None, None).await.status, 200);
    let form = [("Content-Type", "application/x-www-form-urlencoded")];
    let bad = raw(addr, "POST", "/login", None, Some("token=fe_wrong"), &form).await;
    assert_eq!(bad.status, 401);
    assert!(bad.body.contains("login-error"), "{}", bad.body);
    let good = raw(addr, "POST", "/login", None, Some(&format!("token={viewer}")), &form).await;
    assert_eq!(good.status, 303);
    let cookie = good.header("set-cookie").expect("cookie").to_owned();
    assert!(cookie.contains("HttpOnly") && cookie.contains("SameSite=Strict"), "{cookie}");
    let cookie = cookie.split(';').next().expect("pair").to_owned();
    let page = |path: &'static str, token: Option<String>| {
        let cookie = cookie.clone();
        async move {
            let headers = [("Cookie", cookie.as_str())];
            raw(addr, "GET", path, token.as_deref(), None, if token.is_some() { &[] } else { &headers }).await
        }
    };

    let fleet = page("/", None).await;
    assert_eq!(fleet.status, 200, "{}", fleet.body);
    assert!(fleet.body.contains("data-robot=\"r-page\"") && fleet.body.contains("online"), "{}", fleet.body);
    let live = page("/robots/r-page", None).await;
    assert!(live.status == 200 && live.body.contains("id=\"traces\""), "{}", live.body);
    let surface = page("/robots/r-page/surface", None).await;
    assert_eq!(surface.status, 200, "{}", surface.body);
    assert!(
        surface.body.contains("row searched down to a lossy cell"),
        "the frontier's rule in the legend: {}",
        surface.body
    );
    assert!(surface.body.contains('★'), "the optimum is marked");
    assert!(!surface.body.contains("id=\"survey\""), "viewers get no survey button");
    let config = page("/robots/r-page/config", None).await;
    assert_eq!(config.status, 200);
    assert!(config.body.contains("disabled") && !config.body.contains("id=\"apply\""), "viewers cannot submit");
    assert!(
        config.body.contains("value=\"345600\" >345.6 MHz"),
        "frequencies from the robot's table, in MHz: {}",
        config.body
    );
    assert!(config.body.contains("id=\"pinned_freq\""), "the pin is in the form");
    let reports = page("/reports", None).await;
    assert!(reports.status == 200 && reports.body.contains("report-operation"), "{}", reports.body);
    let policies = page("/policies", None).await;
    assert!(policies.status == 200 && policies.body.contains("policy-table"), "{}", policies.body);
    assert!(policies.body.contains("<td data-label=\"controller\" class=\"key\">frontier</td>"), "{}", policies.body);
    // Errors on pages are pages; under the API they stay JSON.
    for path in ["/robots/nobody", "/no/such/page"] {
        let missing = page(path, None).await;
        assert_eq!(missing.status, 404, "{path}");
        assert!(missing.header("content-type").is_some_and(|c| c.starts_with("text/html")), "{path}: {missing:?}");
        assert!(missing.body.contains("id=\"error-status\">404"), "{path}: {}", missing.body);
    }
    let bad_day = page("/reports?from=soon", None).await;
    assert_eq!(bad_day.status, 422);
    assert!(bad_day.body.contains("RFC 3339") && bad_day.body.contains("<html"), "{}", bad_day.body);
    let api_missing = request(addr, "GET", "/api/v1/nothing", Some(&viewer), None).await;
    assert_eq!(api_missing.status, 404);
    assert_eq!(api_missing.json()["error"], "not_found", "{}", api_missing.body);

    // Operators see the controls.
    let config = page("/robots/r-page/config", Some(op.clone())).await;
    assert!(config.body.contains("id=\"apply\""));
    assert!(page("/robots/r-page/surface", Some(op.clone())).await.body.contains("id=\"survey\""));

    // Assets come from the binary.
    for path in [
        "/static/app.js",
        "/static/app.css",
        "/static/vendor/uplot/uPlot.iife.min.js",
        "/static/vendor/uplot/uPlot.min.css",
    ] {
        let a = request(addr, "GET", path, None, None).await;
        assert_eq!(a.status, 200, "{path}");
        assert!(a.body.len() > 500, "{path}");
    }
    assert_eq!(request(addr, "GET", "/static/nope.js", None, None).await.status, 404);
    let out = request(addr, "GET", "/logout", None, None).await;
    assert!(out.header("set-cookie").is_some_and(|c| c.contains("Max-Age=0")));
    r.stop().await;
    srv.stop().await;
}
