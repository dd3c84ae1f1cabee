//! The dashboard in a real browser: Debian's headless Chromium driven over WebDriver.
//!
//! Without Chromium the test says so and passes, unless `FLEET_REQUIRE_BROWSER=1` (set by
//! `.ci/run`), where a missing browser fails it. Screenshots go to `target/screenshots/`.

use agent::bus::ZenohOptions;
use fantoccini::{Client, ClientBuilder, Locator};
use fleet_tests::fleet::{db_url, endpoint, eventually, fast, free_port, robot, server_with, within};
use fleet_tests::http::request;
use fleet_tests::repo_root;
use server::auth::{Role, Tokens};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(40);
const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";

struct Driver(Child);

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

async fn browser(profile: &std::path::Path) -> Option<(Driver, Client)> {
    let present = std::path::Path::new(CHROMIUM).exists() && std::path::Path::new(CHROMEDRIVER).exists();
    if !present {
        assert!(
            std::env::var("FLEET_REQUIRE_BROWSER").as_deref() != Ok("1"),
            "FLEET_REQUIRE_BROWSER=1 but {CHROMIUM} or {CHROMEDRIVER} is missing (apt-get install chromium chromium-driver)"
        );
        eprintln!("skipped: {CHROMIUM} or {CHROMEDRIVER} not installed");
        return None;
    }
    let port = free_port();
    let child = Command::new(CHROMEDRIVER)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("chromedriver starts");
    let driver = Driver(child);
    let start = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(start.elapsed() < T, "chromedriver did not listen within {T:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        serde_json::json!({
            "binary": CHROMIUM,
            "args": ["--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--disable-quic",
                     "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync",
                     "--window-size=1280,1000", format!("--user-data-dir={}", profile.display())]
        }),
    );
    let connector = hyper_util::client::legacy::connect::HttpConnector::new();
    let client = within(
        T,
        "a browser session",
        ClientBuilder::new(connector).capabilities(caps).connect(&format!("http://127.0.0.1:{port}")),
    )
    .await
    .expect("webdriver session");
    Some((driver, client))
}

async fn screenshot(c: &Client, name: &str) {
    let dir = std::env::var("CARGO_TARGET_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| repo_root().join("target"))
        .join("screenshots");
    std::fs::create_dir_all(&dir).expect("screenshot dir");
    let png = c.screenshot().await.expect("screenshot");
    std::fs::write(dir.join(format!("{name}.png")), png).expect("write screenshot");
}

async fn no_page_errors(c: &Client, page: &str) {
    let errors = c.execute("return window.__errors || ['no error collector']", vec![]).await.expect("script");
    assert_eq!(errors, serde_json::json!([]), "errors in the browser console on {page}");
}

async fn text(c: &Client, css: &str) -> String {
    match c.find(Locator::Css(css)).await {
        Ok(e) => e.text().await.unwrap_or_default(),
        Err(_) => String::new(),
    }
}

async fn sign_in(c: &Client, base: &str, token: &str) {
    c.goto(&format!("{base}/logout")).await.expect("logout");
    c.goto(&format!("{base}/login")).await.expect("login page");
    c.find(Locator::Id("token")).await.expect("token field").send_keys(token).await.expect("type");
    c.find(Locator::Css("button[type=submit]")).await.expect("button").click().await.expect("click");
    eventually(T, "the fleet page after login", || async {
        match c.find(Locator::Id("fleet")).await {
            Ok(_) => Ok(()),
            Err(e) => Err(e.to_string()),
        }
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_works_in_a_real_browser() {
    let dir = tempfile::tempdir().expect("dir");
    let Some((_driver, c)) = browser(&dir.path().join("chromium-profile")).await else { return };
    let ep = endpoint();
    let mut store = Tokens::in_memory();
    let op = store.add("olivia", Role::Operator).expect("token");
    let viewer = store.add("victor", Role::Viewer).expect("token");
    let srv = server_with(&db_url(dir.path()), &[], std::slice::from_ref(&ep), store, false).await;
    let base = format!("http://{}", srv.http_addr);
    let r = robot(fast("r-ui"), ZenohOptions { connect: vec![ep.clone()], ..ZenohOptions::default() }).await;
    eventually(T, "probes to draw", || async {
        let p = request(srv.http_addr, "GET", "/api/v1/robots/r-ui/probes", Some(&viewer), None).await;
        if p.json().as_array().is_some_and(|a| a.len() >= 4) { Ok(()) } else { Err(p.body) }
    })
    .await;

    // Fleet overview as a viewer.
    sign_in(&c, &base, &viewer).await;
    c.find(Locator::Css("tr[data-robot=\"r-ui\"]")).await.expect("the robot is listed");
    no_page_errors(&c, "fleet").await;
    screenshot(&c, "fleet").await;

    // The live trace grows without a reload.
    c.goto(&format!("{base}/robots/r-ui")).await.expect("robot page");
    let points =
        || async { c.find(Locator::Id("traces")).await.ok()?.attr("data-points").await.ok()??.parse::<u64>().ok() };
    let first = eventually(T, "the first points", || async { points().await.filter(|n| *n > 0).ok_or(()) }).await;
    eventually(T, "the trace gains points", || async { points().await.filter(|n| *n > first).ok_or(first) }).await;
    assert!(c.find(Locator::Css("#chart-power canvas")).await.is_ok(), "uPlot drew the chart");
    no_page_errors(&c, "robot").await;
    screenshot(&c, "robot").await;

    // The surface grid has cells with numbers; a viewer has no survey button.
    c.goto(&format!("{base}/robots/r-ui/surface")).await.expect("surface page");
    let cells = c.find_all(Locator::Css("td.cell.measured")).await.expect("cells");
    let mut numbers = 0;
    for cell in &cells {
        let t = cell.text().await.unwrap_or_default();
        if t.trim_end_matches(['★', '●']).parse::<f64>().is_ok() {
            numbers += 1;
        }
    }
    assert!(numbers >= 2, "{numbers} cells with J/m of {}", cells.len());
    assert!(c.find(Locator::Css("td.frontier")).await.is_ok(), "the frontier is outlined");
    assert!(c.find(Locator::Id("survey")).await.is_err());
    no_page_errors(&c, "surface").await;
    screenshot(&c, "surface").await;
    // Choosing an entropy bin reloads the page with it (a listener in app.js: the CSP forbids
    // inline handlers, and an inline one would show as a console error above).
    c.execute(
        "const s = document.getElementById('entropy'); s.selectedIndex = s.options.length - 1; \
         s.dispatchEvent(new Event('change'));",
        vec![],
    )
    .await
    .expect("choose a bin");
    eventually(T, "the surface reloaded for the chosen bin", || async {
        let url = c.current_url().await.map(|u| u.to_string()).unwrap_or_default();
        if url.contains("entropy=") { Ok(()) } else { Err(url) }
    })
    .await;
    no_page_errors(&c, "surface, bin chosen").await;

    // A viewer cannot submit the configuration.
    c.goto(&format!("{base}/robots/r-ui/config")).await.expect("config page");
    assert!(c.find(Locator::Id("apply")).await.is_err(), "no apply button for viewers");
    let disabled = c.find(Locator::Id("entropy_threshold")).await.expect("field").attr("disabled").await.expect("attr");
    assert!(disabled.is_some(), "fields are read-only for viewers");
    screenshot(&c, "config-viewer").await;

    // An operator: an invalid value shows the field's error and changes nothing.
    sign_in(&c, &base, &op).await;
    c.goto(&format!("{base}/robots/r-ui/config")).await.expect("config page");
    let field = c.find(Locator::Id("entropy_threshold")).await.expect("field");
    field.clear().await.expect("clear");
    field.send_keys("-1").await.expect("type");
    c.find(Locator::Id("apply")).await.expect("apply").click().await.expect("click");
    let message = eventually(T, "the field's error", || async {
        let t = text(&c, "#error-entropy_threshold").await;
        if t.is_empty() { Err(text(&c, "#config-state").await) } else { Ok(t) }
    })
    .await;
    assert!(message.contains("entropy_threshold must be"), "{message}");
    assert_eq!(text(&c, "#config-state").await, "invalid");
    let reported = request(srv.http_addr, "GET", "/api/v1/robots/r-ui/config", Some(&viewer), None).await.json();
    assert_eq!(reported["reported"]["entropy_threshold"], 0.25, "nothing changed: {reported}");
    screenshot(&c, "config-invalid").await;

    // A valid one ends applied.
    let field = c.find(Locator::Id("entropy_threshold")).await.expect("field");
    field.clear().await.expect("clear");
    field.send_keys("0.5").await.expect("type");
    c.find(Locator::Id("apply")).await.expect("apply").click().await.expect("click");
    eventually(T, "applied", || async {
        let t = text(&c, "#config-state").await;
        if t == "applied" { Ok(()) } else { Err(t) }
    })
    .await;
    let reported = request(srv.http_addr, "GET", "/api/v1/robots/r-ui/config", Some(&viewer), None).await.json();
    assert_eq!(reported["reported"]["entropy_threshold"], 0.5, "{reported}");
    no_page_errors(&c, "config").await;
    screenshot(&c, "config-applied").await;

    // Reports.
    c.goto(&format!("{base}/reports")).await.expect("reports page");
    c.find(Locator::Id("report-robot")).await.expect("report table");
    assert!(
        c.find(Locator::Id("csv"))
            .await
            .expect("csv link")
            .attr("href")
            .await
            .expect("href")
            .is_some_and(|h| h.contains("format=csv"))
    );
    no_page_errors(&c, "reports").await;
    screenshot(&c, "reports").await;

    c.close().await.expect("close the browser");
    r.stop().await;
    srv.stop().await;
}
