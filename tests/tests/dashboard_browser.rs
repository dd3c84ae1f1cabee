//! The dashboard in a real browser: Debian's headless Chromium driven over WebDriver.
//!
//! Without Chromium the test says so and passes, unless `FLEET_REQUIRE_BROWSER=1` (set by
//! `.ci/run`), where a missing browser fails it. Screenshots go to `target/screenshots/`.

use agent::bus::ZenohOptions;
use fantoccini::{Client, Locator};
use fleet_tests::browser::{browser, no_page_errors, screenshot, sign_in, text};
use fleet_tests::fleet::{db_url, endpoint, eventually, fast, robot, server_with};
use fleet_tests::http::request;
use server::auth::{Role, Tokens};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(40);
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_works_in_a_real_browser() {
    let dir = tempfile::tempdir().expect("dir");
    let Some((_driver, c)) = browser(&dir.path().join("chromium-profile"), false).await else { return };
    let ep = endpoint();
    let mut store = Tokens::in_memory();
    let op = store.add("olivia", Role::Operator).expect("token");
    let viewer = store.add("victor", Role::Viewer).expect("token");
    let srv = server_with(&db_url(dir.path()), &[], std::slice::from_ref(&ep), store, false).await;
    let base = format!("http://{}", srv.http_addr);
    let r = robot(fast("r-ui"), ZenohOptions { connect: vec![ep.clone()], ..ZenohOptions::default() }).await;
    eventually(T, "probes to draw", || async {
        let p = request(srv.http_addr, "GET", "/api/v1/robots/r-ui/probes", Some(&viewer), None).await;
        if p.json()["items"].as_array().is_some_and(|a| a.len() >= 4) { Ok(()) } else { Err(p.body) }
    })
    .await;

    // Fleet overview as a viewer.
    sign_in(&c, &base, &viewer).await;
    c.find(Locator::Css("tr[data-robot=\"r-ui\"]")).await.expect("the robot is listed");
    no_page_errors(&c, "fleet").await;
    screenshot(&c, "fleet").await;

    // The live trace grows by server push, without a reload (a marker set on the page survives).
    c.goto(&format!("{base}/robots/r-ui")).await.expect("robot page");
    let attr = |name: &'static str| {
        let c = &c;
        async move { c.find(Locator::Id("traces")).await.ok()?.attr(name).await.ok()??.parse::<u64>().ok() }
    };
    eventually(T, "the first points", || async { attr("data-points").await.filter(|n| *n > 0).ok_or(()) }).await;
    c.execute("window.__sameDocument = true", vec![]).await.expect("mark the document");
    let first = attr("data-pushed").await.unwrap_or(0);
    eventually(T, "points pushed by the server", || async {
        attr("data-pushed").await.filter(|n| *n > first + 2).ok_or(first)
    })
    .await;
    let same = c.execute("return window.__sameDocument === true", vec![]).await.expect("script");
    assert_eq!(same, serde_json::json!(true), "the page was not reloaded");
    let connection = c.execute("return document.body.dataset.connection", vec![]).await.expect("script");
    assert_eq!(connection, serde_json::json!("live"));
    for chart in ["freq", "power", "jpm", "throughput", "entropy", "speed"] {
        assert!(c.find(Locator::Css(&format!("#chart-{chart} canvas"))).await.is_ok(), "uPlot drew {chart}");
    }
    let legend = text(&c, "#chart-power .u-legend").await;
    assert!(legend.contains("base W") && legend.contains("total W"), "CPU + motor + base = total: {legend}");
    // A range picked: the history reloads from the server, downsampled.
    c.find(Locator::Css("button[data-range=\"3600000\"]")).await.expect("1 h").click().await.expect("click");
    eventually(T, "the 1 h range drawn", || async { attr("data-points").await.filter(|n| *n > 0).ok_or(()) }).await;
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
    let frontier = c.execute(FRONTIER_ONLY_ON_SEARCHED_ROWS, vec![]).await.expect("script");
    assert_eq!(frontier["bad"], serde_json::json!([]), "frontier cells without a lossy cell below them: {frontier}");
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

    // The pin in the form: applied, and the robot reports it.
    let pick = |id: &'static str, index: usize| {
        format!(
            "const s = document.getElementById('{id}'); s.selectedIndex = {index}; s.dispatchEvent(new Event('change'));"
        )
    };
    c.execute(&pick("pinned_freq", 1), vec![]).await.expect("pin frequency");
    c.execute(&pick("pinned_speed", 1), vec![]).await.expect("pin speed");
    c.find(Locator::Id("apply")).await.expect("apply").click().await.expect("click");
    eventually(T, "the pin applied", || async {
        let reported = request(srv.http_addr, "GET", "/api/v1/robots/r-ui/config", Some(&viewer), None).await.json();
        if reported["reported"]["pinned"].is_object() { Ok(()) } else { Err(reported) }
    })
    .await;
    // Unpinned from the surface page's button.
    c.goto(&format!("{base}/robots/r-ui/surface")).await.expect("surface page");
    c.find(Locator::Id("unpin")).await.expect("unpin").click().await.expect("click");
    eventually(T, "unpinned", || async {
        let reported = request(srv.http_addr, "GET", "/api/v1/robots/r-ui/config", Some(&viewer), None).await.json();
        if reported["reported"]["pinned"].is_null() { Ok(()) } else { Err(reported) }
    })
    .await;
    no_page_errors(&c, "surface, unpinned").await;

    // Reports.
    c.goto(&format!("{base}/reports")).await.expect("reports page");
    c.find(Locator::Id("report-operation")).await.expect("report table");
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

    // A survey from the surface page: the grid fills in without a reload, with its progress.
    c.goto(&format!("{base}/robots/r-ui/surface")).await.expect("surface page");
    let measured = || async { text(&c, "#measured").await.parse::<u64>().unwrap_or(0) };
    let before = measured().await;
    c.execute("window.__sameDocument = true", vec![]).await.expect("mark the document");
    c.find(Locator::Id("survey")).await.expect("survey button").click().await.expect("click");
    let during = eventually(T, "survey cells filling in", || async {
        let (n, progress) = (measured().await, text(&c, "#survey-progress").await);
        if n > before + 2 && !progress.is_empty() { Ok((n, progress)) } else { Err((n, progress)) }
    })
    .await;
    eprintln!("survey under way: {before} -> {during:?}");
    let same = c.execute("return window.__sameDocument === true", vec![]).await.expect("script");
    assert_eq!(same, serde_json::json!(true), "the surface refreshed in place");
    no_page_errors(&c, "surface, surveying").await;
    screenshot(&c, "surface-surveying").await;

    // The Swagger UI runs under its own Content-Security-Policy: its scripts render the operations.
    c.goto(&format!("{base}/api/v1/docs/")).await.expect("swagger ui");
    let operations = eventually(T, "the Swagger UI rendered the operations", || async {
        let n = c.execute("return document.querySelectorAll('.opblock').length", vec![]).await.ok();
        match n.as_ref().and_then(serde_json::Value::as_u64) {
            Some(n) if n > 0 => Ok(n),
            _ => Err(n),
        }
    })
    .await;
    assert!(operations >= 20, "{operations} operations shown");
    screenshot(&c, "swagger-ui").await;

    // The server stops: the live page says so within 10 s, and stops claiming "online".
    c.goto(&format!("{base}/robots/r-ui")).await.expect("robot page");
    eventually(T, "the stream connected", || async {
        let state = c.execute("return document.body.dataset.connection", vec![]).await.ok();
        if state == Some(serde_json::json!("live")) { Ok(()) } else { Err(state) }
    })
    .await;
    srv.stop().await;
    let stopped = Instant::now();
    let banner = eventually(Duration::from_secs(10), "the stale banner within 10 s of the stop", || async {
        let state = c.execute("return document.body.dataset.connection", vec![]).await.ok();
        let shown = c.execute("return !document.getElementById('connection').hidden", vec![]).await.ok();
        match (state, shown) {
            (Some(s), Some(serde_json::Value::Bool(true))) if s == "lost" || s == "stale" => {
                Ok(text(&c, "#connection").await)
            }
            other => Err(other),
        }
    })
    .await;
    eprintln!("stale banner {:?} after the stop: {banner}", stopped.elapsed());
    assert!(banner.contains("stale"), "{banner}");
    let badge = c.find(Locator::Id("online")).await.expect("badge").attr("class").await.expect("class");
    assert!(badge.is_some_and(|b| !b.split(' ').any(|c| c == "on")), "no longer shown as online");
    screenshot(&c, "robot-connection-lost").await;

    c.close().await.expect("close the browser");
    r.stop().await;
}

/// Every frontier cell of the surface grid loses no events and has, to its left (the next lower
/// frequency), a measured cell that does, or is the lowest frequency: the row was searched.
const FRONTIER_ONLY_ON_SEARCHED_ROWS: &str = "
    const bad = [];
    let frontier = 0;
    document.querySelectorAll('#surface tbody tr').forEach((tr) => {
      const cells = [...tr.querySelectorAll('td.cell')];
      cells.forEach((td, i) => {
        if (!td.classList.contains('frontier')) return;
        frontier += 1;
        if (!td.hasAttribute('data-pinnable')) bad.push('infeasible ' + td.title);
        const left = cells[i - 1];
        if (left && !(left.classList.contains('measured') && !left.hasAttribute('data-pinnable'))) bad.push(td.title);
      });
    });
    return { bad, frontier };";

/// A robot with everything as long as the protocol allows: a 64-character id and app, a 1 KiB
/// event detail without a space, a change by a 64-character actor; and a surface with one searched
/// row (0.2 m/s, down to a lossy cell) and one that was not (0.5 m/s, top frequency only).
/// The fleet page's cards are the server's totals, as rendered and after the first push alike, and
/// equal what `GET /robots` says of each robot: one robot's distance was driven with its energy
/// unmeasured, so "distance today" (all of it) and J/m (over the measured distance) differ from
/// a sum made the other way.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_fleet_pages_figures_are_the_servers_before_and_after_the_first_push() {
    let dir = tempfile::tempdir().expect("dir");
    let Some((_driver, c)) = browser(&dir.path().join("chromium-profile"), false).await else { return };
    let ep = endpoint();
    let srv = server_with(&db_url(dir.path()), &[], std::slice::from_ref(&ep), Tokens::in_memory(), true).await;
    let base = format!("http://{}", srv.http_addr);
    let mut writer = server::ingest::BatchWriter::new(&srv.db).expect("writer");
    writer.write(&long_robot("r-measured")).expect("written");
    let unmeasured: Vec<server::ingest::Item> = long_robot("r-unmeasured")
        .into_iter()
        .map(|item| match item {
            server::ingest::Item::Telemetry(mut t) => {
                t.energy_j = if t.seq % 2 == 0 { None } else { Some(1250.0) };
                t.distance_m = 0.35;
                server::ingest::Item::Telemetry(t)
            }
            other => other,
        })
        .collect();
    writer.write(&unmeasured).expect("written");

    // What the REST API says of each robot, summed as the cards say it.
    let list = request(srv.http_addr, "GET", "/api/v1/robots", None, None).await.json();
    let robots = list["items"].as_array().expect("robots").clone();
    assert_eq!(robots.len(), 2, "{list}");
    let sum = |k: &str| robots.iter().map(|r| r[k].as_f64().unwrap_or_else(|| panic!("{k} in {r}"))).sum::<f64>();
    let (energy, distance, measured) = (sum("energy_today_j"), sum("distance_today_m"), sum("energy_distance_today_m"));
    assert!(distance > measured + 0.1, "the case needs unmeasured distance: {distance} vs {measured}");
    let online = robots.iter().filter(|r| r["online"] == true).count();
    let expected = serde_json::json!({
        "online": format!("{online} / 2"),
        "energy": format!("{:.1} kJ", energy / 1000.0),
        "distance": format!("{distance:.1} m"),
        "jpm": format!("{:.2}", energy / measured),
    });

    // As the server renders the page (no script run).
    let html = request(srv.http_addr, "GET", "/", None, None).await.body;
    let card = |id: &str| {
        let at = html.find(&format!("id=\"{id}\">")).unwrap_or_else(|| panic!("#{id} in the page"));
        let rest = &html[at + id.len() + 6..];
        rest[..rest.find('<').expect("closing tag")].to_owned()
    };
    let rendered = serde_json::json!({
        "online": card("online-count"), "energy": card("energy-today"),
        "distance": card("distance-today"), "jpm": card("jpm-today"),
    });
    assert_eq!(rendered, expected, "the rendered cards against GET /robots");

    // After the first push, in the browser.
    c.goto(&format!("{base}/")).await.expect("fleet page");
    let pushed = eventually(T, "the first fleet push", || async {
        let v = c
            .execute(
                "const t = (id) => document.getElementById(id).textContent; \
                 return { updates: Number(document.getElementById('fleet').dataset.updates || 0), \
                 online: t('online-count'), energy: t('energy-today'), distance: t('distance-today'), jpm: t('jpm-today') };",
                vec![],
            )
            .await
            .expect("script");
        if v["updates"].as_u64().unwrap_or(0) >= 1 { Ok(v) } else { Err(v) }
    })
    .await;
    let pushed = serde_json::json!({
        "online": pushed["online"], "energy": pushed["energy"], "distance": pushed["distance"], "jpm": pushed["jpm"],
    });
    assert_eq!(pushed, expected, "the cards after the first push against GET /robots");
    no_page_errors(&c, "fleet").await;

    // A robot that appears later arrives in a `fleet_changes` push, in its place by name.
    writer.write(&long_robot("r-middle")).expect("written");
    let rows = eventually(T, "the new robot's row", || async {
        let v = c
            .execute(
                "return { rows: [...document.querySelectorAll('#fleet tbody tr')].map((tr) => tr.dataset.robot), \
                 online: document.getElementById('online-count').textContent };",
                vec![],
            )
            .await
            .expect("script");
        if v["rows"].as_array().map(Vec::len) == Some(3) && v["online"].as_str().is_some_and(|o| o.ends_with("/ 3")) {
            Ok(v)
        } else {
            Err(v)
        }
    })
    .await;
    assert_eq!(rows["rows"], serde_json::json!(["r-measured", "r-middle", "r-unmeasured"]), "{rows}");
    no_page_errors(&c, "fleet, after a change").await;
    srv.stop().await;
}

fn long_robot(id: &str) -> Vec<server::ingest::Item> {
    use agent::wire::{
        AppliedChange, ConfigWire, EventKind, EventMsg, Info, Phase, ProbeMsg, SCHEMA_VERSION, Telemetry,
    };
    use proto::grid::Grid;
    use proto::params::{ControlParams, ControllerKind};
    use proto::units::{Khz, MetresPerSecond};
    use server::ingest::Item;
    let grid = Grid {
        freqs: vec![Khz(345_600), Khz(1_267_200), Khz(2_035_200)],
        speeds: vec![MetresPerSecond(0.2), MetresPerSecond(0.5)],
    };
    let params = ControlParams::defaults(&grid, ControllerKind::Frontier);
    let app = "a".repeat(64);
    let now = proto::clock::now_ms();
    let info = Info {
        schema: SCHEMA_VERSION,
        robot: id.into(),
        boot: "b1".into(),
        t_ms: now,
        agent_version: "test".into(),
        plant: "sim".into(),
        profile: "tx2".into(),
        app: app.clone(),
        freqs_khz: grid.freqs.iter().map(|f| f.0).collect(),
        speeds_mps: grid.speeds.iter().map(|s| s.0).collect(),
        telemetry_period_ms: 1000,
        config: ConfigWire::from_params(&params, &grid),
    };
    let json = serde_json::to_string(&info).expect("json");
    let mut items = vec![Item::Info(info, json), Item::Presence { robot: id.into(), online: true, t_ms: now }];
    for seq in 0..5u64 {
        items.push(Item::Telemetry(Telemetry {
            schema: SCHEMA_VERSION,
            robot: id.into(),
            boot: "b1".into(),
            seq,
            t_ms: now - 5000 + seq as i64 * 1000,
            period_ms: 1000,
            freq_khz: 1_267_200,
            speed_target_mps: 0.2,
            cpu_w: Some(1.0),
            motor_w: Some(2.0),
            base_w: Some(0.5),
            speed_mps: Some(0.2),
            throughput_mean: Some(1.0),
            throughput_min: Some(1.0),
            entropy_bits: Some(6.5),
            event_rate: Some(1e5),
            controller: proto::params::ControllerKind::AsStar,
            phase: Phase::Converged,
            energy_j: Some(3.5),
            distance_m: 0.2,
            energy_total_j: 3.5 * (seq + 1) as f64,
            distance_total_m: 0.2 * (seq + 1) as f64,
        }));
    }
    let probe = |seq: u64, freq_khz: u32, speed_mps: f64, throughput: f64| {
        Item::Probe(ProbeMsg {
            schema: SCHEMA_VERSION,
            robot: id.into(),
            boot: "b1".into(),
            seq,
            t_ms: now - 4000,
            app: app.clone(),
            freq_khz,
            speed_mps,
            entropy_bits: Some(6.5),
            j_per_m: Some(10.0 + seq as f64),
            throughput: Some(throughput),
            feasible: throughput >= 1.0,
            accepted: false,
        })
    };
    items.extend([probe(0, 345_600, 0.2, 0.7), probe(1, 1_267_200, 0.2, 1.0), probe(2, 2_035_200, 0.5, 1.0)]);
    let mut changed = params.clone();
    changed.entropy_threshold = proto::units::Bits(0.5);
    items.push(Item::Event(EventMsg {
        schema: SCHEMA_VERSION,
        robot: id.into(),
        boot: "b1".into(),
        seq: 0,
        t_ms: now - 3000,
        kind: EventKind::ConfigApplied,
        detail: "d".repeat(proto::wire::MAX_DETAIL_LEN),
        change: Some(AppliedChange {
            actor: "x".repeat(64),
            old: ConfigWire::from_params(&params, &grid),
            new: ConfigWire::from_params(&changed, &grid),
        }),
    }));
    items
}

/// Loads `path` and checks it: nothing wider than the window, no script error, the colour scheme
/// asked for; then a screenshot named after the page, the width and the scheme.
async fn check_page(c: &Client, base: &str, path: &str, name: &str, width: u32, dark: bool) {
    c.goto(&format!("{base}{path}")).await.unwrap_or_else(|e| panic!("{path}: {e}"));
    if path.starts_with("/robots/r-ui") && !path.ends_with("config") && !path.ends_with("surface") {
        eventually(T, "the traces drawn", || async {
            let n = c.execute("return Number(document.getElementById('traces').dataset.points)", vec![]).await.ok();
            if n.as_ref().and_then(|n| n.as_u64()).is_some_and(|n| n > 0) { Ok(()) } else { Err(n) }
        })
        .await;
    }
    let fit = c
        .execute(
            "const d = document.documentElement; \
             const wide = [...document.querySelectorAll('body *')].filter((e) => e.getBoundingClientRect().right > innerWidth + 1 \
               && !e.closest('.scroll')).slice(0, 5).map((e) => e.tagName + '.' + e.className + ' ' + Math.round(e.getBoundingClientRect().right)); \
             const bg = getComputedStyle(document.body).backgroundColor.match(/\\d+/g).map(Number); \
             return { scroll: d.scrollWidth, inner: innerWidth, wide, dark: matchMedia('(prefers-color-scheme: dark)').matches, \
               luminance: (0.2126 * bg[0] + 0.7152 * bg[1] + 0.0722 * bg[2]) / 255 };",
            vec![],
        )
        .await
        .expect("layout script");
    eprintln!("{name} at {width} px{}: {fit}", if dark { ", dark" } else { "" });
    let (scroll, inner) = (fit["scroll"].as_u64().unwrap_or(u64::MAX), fit["inner"].as_u64().unwrap_or(0));
    assert!(scroll <= inner, "{path} at {width} px is {scroll} px wide (window {inner}): {fit}");
    assert_eq!(fit["dark"], serde_json::json!(dark), "{path}: prefers-color-scheme");
    let luminance = fit["luminance"].as_f64().unwrap_or(0.5);
    assert!(
        if dark { luminance < 0.25 } else { luminance > 0.75 },
        "{path}: background luminance {luminance}, dark {dark}"
    );
    no_page_errors(c, path).await;
    // The whole page in the screenshot: the window as tall as the document, then back.
    let height = c.execute("return document.documentElement.scrollHeight", vec![]).await.expect("height");
    let height = height.as_u64().unwrap_or(1000).clamp(600, 8000) as u32;
    let normal = if width > 1000 { 1000 } else { 844 };
    c.set_window_size(width, height).await.expect("tall window");
    screenshot(c, &format!("{name}-{width}{}", if dark { "-dark" } else { "" })).await;
    c.set_window_size(width, normal).await.expect("window back");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_page_fits_1400_and_390_px_with_long_strings_light_and_dark() {
    let dir = tempfile::tempdir().expect("dir");
    let ep = endpoint();
    let mut store = Tokens::in_memory();
    let op = store.add(&"o".repeat(64), Role::Operator).expect("token");
    let srv = server_with(&db_url(dir.path()), &[], std::slice::from_ref(&ep), store, false).await;
    let base = format!("http://{}", srv.http_addr);
    let r = robot(fast("r-ui"), ZenohOptions { connect: vec![ep.clone()], ..ZenohOptions::default() }).await;
    let long = format!("r-{}", "l".repeat(62));
    let mut writer = server::ingest::BatchWriter::new(&srv.db).expect("writer");
    writer.write(&long_robot(&long)).expect("the long robot written");
    eventually(T, "probes to draw", || async {
        let p = request(srv.http_addr, "GET", "/api/v1/robots/r-ui/probes", Some(&op), None).await;
        if p.json()["items"].as_array().is_some_and(|a| a.len() >= 4) { Ok(()) } else { Err(p.body) }
    })
    .await;
    let pages = [
        ("/", "fleet".to_owned()),
        ("/robots/r-ui", "robot".into()),
        ("/robots/r-ui/surface", "surface".into()),
        ("/robots/r-ui/config", "config".into()),
        ("/reports", "reports".into()),
        ("/reports?group_by=controller", "reports-by-controller".into()),
        ("/policies", "policies".into()),
        ("/no/such/page", "error-404".into()),
    ];
    let long_pages = [
        (format!("/robots/{long}"), "long-robot"),
        (format!("/robots/{long}/surface"), "long-surface"),
        (format!("/robots/{long}/config"), "long-config"),
    ];
    for dark in [false, true] {
        let profile = dir.path().join(format!("chromium-{dark}"));
        let Some((_driver, c)) = browser(&profile, dark).await else {
            r.stop().await;
            srv.stop().await;
            return;
        };
        sign_in(&c, &base, &op).await;
        for width in [1400u32, 390] {
            c.set_window_size(width, if width > 1000 { 1000 } else { 844 }).await.expect("window size");
            for (path, name) in &pages {
                check_page(&c, &base, path, name, width, dark).await;
            }
            for (path, name) in &long_pages {
                check_page(&c, &base, path, name, width, dark).await;
            }
            // The long robot's surface: the frontier only on the searched row.
            c.goto(&format!("{base}/robots/{long}/surface")).await.expect("surface");
            let frontier = c.execute(FRONTIER_ONLY_ON_SEARCHED_ROWS, vec![]).await.expect("script");
            assert_eq!(frontier, serde_json::json!({ "bad": [], "frontier": 1 }), "0.5 m/s was not searched");
            // The fleet table keeps J/m at 390 px: a labelled cell per figure.
            c.goto(&format!("{base}/")).await.expect("fleet");
            let jpm = c
                .execute(
                    "const td = document.querySelector('#fleet td[data-label=\"J/m (1 min)\"]'); \
                     const r = td && td.getBoundingClientRect(); return !!r && r.width > 0 && r.right <= innerWidth;",
                    vec![],
                )
                .await
                .expect("script");
            assert_eq!(jpm, serde_json::json!(true), "J/m visible at {width} px");
        }
        c.close().await.expect("close the browser");
    }
    r.stop().await;
    srv.stop().await;
}

/// A generated fleet of `n` robots, `fleet-0000` on: each with its info and one sample; every
/// 33rd offline, every 50th (from the 7th) losing events, every 97th (from the 3rd) in fallback.
fn generated_fleet(n: usize) -> Vec<server::ingest::Item> {
    use server::ingest::Item;
    let now = proto::clock::now_ms();
    let mut items = Vec::new();
    for i in 0..n {
        let id = format!("fleet-{i:04}");
        let mut robot = long_robot(&id);
        robot.retain(|item| matches!(item, Item::Info(..) | Item::Presence { .. } | Item::Telemetry(_)));
        for item in &mut robot {
            match item {
                Item::Presence { online, .. } => *online = i % 33 != 0,
                Item::Telemetry(t) => {
                    t.throughput_mean = Some(if i % 50 == 7 { 0.8 } else { 1.0 });
                    if i % 97 == 3 {
                        t.phase = agent::wire::Phase::Fallback;
                    }
                    t.energy_j = Some(1.0 + (i % 13) as f64);
                    t.t_ms = t.t_ms.min(now);
                }
                _ => {}
            }
        }
        items.extend(robot);
    }
    items
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_thousand_robots_page_sort_and_filter_with_attention_first() {
    let dir = tempfile::tempdir().expect("dir");
    let Some((_driver, c)) = browser(&dir.path().join("chromium-profile"), false).await else { return };
    let ep = endpoint();
    let srv = server_with(&db_url(dir.path()), &[], std::slice::from_ref(&ep), Tokens::in_memory(), true).await;
    let base = format!("http://{}", srv.http_addr);
    let mut writer = server::ingest::BatchWriter::new(&srv.db).expect("writer");
    writer.write(&generated_fleet(1000)).expect("the fleet written");
    let offline: Vec<String> = (0..1000).filter(|i| i % 33 == 0).map(|i| format!("fleet-{i:04}")).collect();

    // What the page weighs, as the browser loaded it: the document and what it fetched.
    for width in [1400, 390] {
        c.set_window_size(width, if width > 1000 { 1000 } else { 844 }).await.expect("window");
        check_page(&c, &base, "/", "fleet-1000", width, false).await;
        let weight = c
            .execute(
                "const n = performance.getEntriesByType('navigation')[0]; \
                 const r = performance.getEntriesByType('resource').filter((e) => !e.name.includes('/stream/')); \
                 return { document: n.decodedBodySize, resources: r.reduce((s, e) => s + e.decodedBodySize, 0), \
                   rows: document.querySelectorAll('#fleet tbody tr').length, \
                   first: [...document.querySelectorAll('#fleet tbody tr')].slice(0, 3).map((tr) => tr.dataset.robot), \
                   matched: document.getElementById('matched').textContent, \
                   attention: document.querySelector('#attention [data-attention=offline] .count').textContent };",
                vec![],
            )
            .await
            .expect("weight script");
        eprintln!("fleet page, 1000 robots, {width} px: {weight}");
        let bytes = weight["document"].as_u64().unwrap_or(u64::MAX) + weight["resources"].as_u64().unwrap_or(u64::MAX);
        assert!(bytes < 200_000, "the page weighs {bytes} bytes: {weight}");
        assert_eq!(weight["rows"], 50, "one page of robots: {weight}");
        assert_eq!(weight["matched"], "1000 robots, page 1 of 20", "{weight}");
        assert_eq!(weight["attention"], offline.len().to_string(), "{weight}");
        // Offline robots first (by name), as rendered and after the first push.
        assert_eq!(weight["first"], serde_json::json!(&offline[..3]), "attention first: {weight}");
    }
    let rows = || async {
        c.execute("return [...document.querySelectorAll('#fleet tbody tr')].map((tr) => tr.dataset.robot)", vec![])
            .await
            .expect("rows")
    };
    let pushed = || async {
        eventually(T, "the first push", || async {
            let n = c.execute("return Number(document.getElementById('fleet').dataset.updates || 0)", vec![]).await;
            if n.as_ref().ok().and_then(|n| n.as_u64()).is_some_and(|n| n >= 1) { Ok(()) } else { Err(n.ok()) }
        })
        .await
    };
    pushed().await;
    let first = rows().await;
    assert_eq!(first.as_array().map(Vec::len), Some(50), "the push keeps the page: {first}");
    assert_eq!(first[0], "fleet-0000", "{first}");
    // After the 31 offline, the robots in fallback, then those losing events.
    assert_eq!(first[31], "fleet-0003", "fallback after offline: {first}");

    // The next page, by its link.
    c.find(Locator::Css("#next")).await.expect("a next link").click().await.expect("click");
    let page2 = eventually(T, "page 2", || async {
        let m = text(&c, "#matched").await;
        if m.contains("page 2 of 20") { Ok(m) } else { Err(m) }
    })
    .await;
    assert_eq!(page2, "1000 robots, page 2 of 20");
    no_page_errors(&c, "fleet page 2").await;

    // Filtered to those losing events: 20 of them, each with its badge.
    c.goto(&format!("{base}/?show=losing_events")).await.expect("filtered");
    pushed().await;
    let losing = c
        .execute(
            "return [...document.querySelectorAll('#fleet tbody tr')].map((tr) => tr.querySelector('[data-label=state]').textContent)",
            vec![],
        )
        .await
        .expect("states");
    let losing = losing.as_array().expect("rows").clone();
    assert_eq!(losing.len(), 20, "{losing:?}");
    assert!(losing.iter().all(|s| s.as_str().is_some_and(|s| s.contains("losing events"))), "{losing:?}");
    assert_eq!(text(&c, "#matched").await, "20 robots of 1000, page 1 of 1");

    // The order menu and the name search, through the form.
    c.goto(&format!("{base}/")).await.expect("fleet");
    c.find(Locator::Css("#q")).await.expect("search").send_keys("FLEET-09").await.expect("typed");
    c.find(Locator::Css("#sort option[value=name]")).await.expect("sort by name").click().await.expect("chosen");
    c.find(Locator::Css("#fleet-filter button")).await.expect("apply").click().await.expect("applied");
    let named = eventually(T, "the search", || async {
        let m = text(&c, "#matched").await;
        if m.starts_with("100 robots") { Ok(rows().await) } else { Err(m) }
    })
    .await;
    assert_eq!(named[0], "fleet-0900", "by name: {named}");
    assert!(c.current_url().await.expect("url").as_str().contains("sort=name"), "the query is in the address");

    // A robot on page 2 that goes offline comes onto page 1 by push, in its place.
    c.goto(&format!("{base}/")).await.expect("fleet");
    pushed().await;
    let now = proto::clock::now_ms();
    writer
        .write(&[server::ingest::Item::Presence { robot: "fleet-0500".into(), online: false, t_ms: now }])
        .expect("offline");
    let moved = eventually(T, "fleet-0500 on page 1", || async {
        let r = rows().await;
        let ids: Vec<String> =
            r.as_array().into_iter().flatten().filter_map(|v| v.as_str().map(str::to_owned)).collect();
        if ids.iter().any(|id| id == "fleet-0500") { Ok(ids) } else { Err(r) }
    })
    .await;
    assert_eq!(moved.len(), 50, "{moved:?}");
    let at = moved.iter().position(|id| id == "fleet-0500").expect("there");
    assert_eq!((moved[at - 1].as_str(), moved[at + 1].as_str()), ("fleet-0495", "fleet-0528"), "{moved:?}");
    assert_eq!(text(&c, "#attention [data-attention=offline] .count").await, (offline.len() + 1).to_string());
    no_page_errors(&c, "fleet after a robot went offline").await;
    srv.stop().await;
}
