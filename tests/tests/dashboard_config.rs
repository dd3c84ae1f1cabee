//! The configuration page in a real browser after a robot rebooted without its settings:
//! desired beside reported, the drifting values marked, at 1400 and 390 px; the fleet page marks
//! the robot; "accept what the robot runs" ends the drift.

use fantoccini::Locator;
use fleet_tests::browser::{browser, no_page_errors, screenshot, sign_in, text};
use fleet_tests::fleet::{db_url, endpoint, eventually, server_with};
use fleet_tests::http::request;
use proto::grid::Grid;
use proto::params::{ControlParams, ControllerKind};
use proto::units::{Khz, MetresPerSecond};
use proto::wire::{ConfigWire, Info, SCHEMA_VERSION};
use server::auth::{Role, Tokens};
use server::ingest::{BatchWriter, Item};
use std::time::Duration;

const T: Duration = Duration::from_secs(40);

/// r-boot's info in `boot`, on its defaults.
fn info(boot: &str) -> Item {
    let grid = Grid {
        freqs: vec![Khz(345_600), Khz(1_267_200), Khz(2_035_200)],
        speeds: vec![MetresPerSecond(0.2), MetresPerSecond(0.5)],
    };
    let params = ControlParams::defaults(&grid, ControllerKind::Frontier);
    let info = Info {
        schema: SCHEMA_VERSION,
        robot: "r-boot".into(),
        boot: boot.into(),
        t_ms: proto::clock::now_ms(),
        agent_version: "test".into(),
        plant: "sim".into(),
        profile: "tx2".into(),
        app: "corners".into(),
        freqs_khz: grid.freqs.iter().map(|f| f.0).collect(),
        speeds_mps: grid.speeds.iter().map(|s| s.0).collect(),
        telemetry_period_ms: 1000,
        config: ConfigWire::from_params(&params, &grid),
    };
    let json = serde_json::to_string(&info).expect("json");
    Item::Info(info, json)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn after_a_reboot_the_configuration_page_shows_desired_beside_reported_with_the_drift_marked() {
    let dir = tempfile::tempdir().expect("dir");
    let mut store = Tokens::in_memory();
    let op = store.add("olivia", Role::Operator).expect("token");
    let srv = server_with(&db_url(dir.path()), &[], &[endpoint()], store, false).await;
    let base = format!("http://{}", srv.http_addr);
    // The robot is known but away: the operator's change waits for it (pending).
    let mut writer = BatchWriter::new(&srv.db).expect("writer");
    writer.write(&[info("b1")]).expect("info");
    let put = request(
        srv.http_addr,
        "PUT",
        "/api/v1/robots/r-boot/config",
        Some(&op),
        Some(r#"{"entropy_threshold": 0.4, "pinned": {"freq_khz": 1267200, "speed_mps": 0.5}}"#),
    )
    .await;
    assert_eq!(put.status, 202, "{put:?}");
    // It rebooted on its defaults (its info says so).
    writer.write(&[info("b2")]).expect("new boot");
    let c = request(srv.http_addr, "GET", "/api/v1/robots/r-boot/config", Some(&op), None).await.json();
    assert_eq!(c["drift"], serde_json::json!(["entropy_threshold", "pinned"]), "{c}");

    let Some((_driver, b)) = browser(&dir.path().join("chromium"), false).await else {
        srv.stop().await;
        return;
    };
    sign_in(&b, &base, &op).await;
    for width in [1400u32, 390] {
        b.set_window_size(width, if width > 1000 { 1000 } else { 844 }).await.expect("window size");
        b.goto(&format!("{base}/robots/r-boot/config")).await.expect("config page");
        let seen = b
            .execute(
                "const rows = [...document.querySelectorAll('#compare tbody tr')]; \
                 const cell = (r, l) => r.querySelector(`td[data-label=${l}]`).textContent.trim(); \
                 return { state: document.getElementById('config-state').textContent, \
                   drift: rows.filter((r) => r.classList.contains('drift')).map((r) => ({ \
                     value: cell(r, 'value'), desired: cell(r, 'desired'), reported: cell(r, 'reported'), \
                     visible: r.getBoundingClientRect().width > 0 })), \
                   rows: rows.length, form: document.getElementById('entropy_threshold').value, \
                   scroll: document.documentElement.scrollWidth, inner: innerWidth };",
                vec![],
            )
            .await
            .expect("script");
        eprintln!("config at {width} px: {seen}");
        assert_eq!(seen["state"], "drift", "{seen}");
        let drift = seen["drift"].as_array().expect("rows");
        let values: Vec<&str> = drift.iter().filter_map(|d| d["value"].as_str()).collect();
        assert_eq!(values, ["Entropy threshold", "Pinned configuration"], "{seen}");
        assert_eq!((&drift[0]["desired"], &drift[0]["reported"]), (&"0.4".into(), &"0.25 drift".into()), "{seen}");
        assert_eq!(drift[1]["desired"], "1267.2 MHz, 0.5 m/s", "{seen}");
        assert!(drift.iter().all(|d| d["visible"] == true), "{seen}");
        assert!(seen["rows"].as_u64().unwrap_or(0) > 2, "every value compared: {seen}");
        assert_eq!(seen["form"], "0.4", "the form holds what the operator set: {seen}");
        assert!(seen["scroll"].as_u64() <= seen["inner"].as_u64(), "the page overflows at {width} px: {seen}");
        no_page_errors(&b, "config").await;
        screenshot(&b, &format!("config-drift-{width}")).await;
    }
    // The fleet page marks the robot, rendered and pushed alike.
    b.goto(&format!("{base}/")).await.expect("fleet page");
    eventually(T, "the drift badge after the first push", || async {
        let v = b
            .execute(
                "return { updates: Number(document.getElementById('fleet').dataset.updates || 0), \
                 badge: !!document.querySelector('tr[data-robot=\"r-boot\"] .badge.drift') };",
                vec![],
            )
            .await
            .expect("script");
        if v["updates"].as_u64().unwrap_or(0) >= 1 && v["badge"] == true { Ok(()) } else { Err(v) }
    })
    .await;
    // Accepting what the robot runs ends the drift.
    b.goto(&format!("{base}/robots/r-boot/config")).await.expect("config page");
    b.find(Locator::Id("accept-reported")).await.expect("the accept button").click().await.expect("click");
    eventually(T, "the page reloaded without drift", || async {
        let state = text(&b, "#config-state").await;
        if state != "drift" && !state.is_empty() { Ok(state) } else { Err(state) }
    })
    .await;
    let c = request(srv.http_addr, "GET", "/api/v1/robots/r-boot/config", Some(&op), None).await.json();
    assert_eq!(c["drift"], serde_json::json!([]), "{c}");
    assert_eq!(c["expected"]["entropy_threshold"], 0.25, "{c}");
    no_page_errors(&b, "config after accept").await;
    srv.stop().await;
}
