//! Reports and estimates against hand-computed fixtures, through the real router on a real SQLite
//! file written by the ingest's own writer: a survey does not change operational J/m (it is
//! reported apart), each robot is compared only with its own HS measurement in the same app and
//! environment (none: "no baseline", never another robot's), the work done stands beside J/m,
//! every grouping has its CSV, times may be RFC 3339; an estimate uses only measurements of the
//! same app and scene, states its source, samples and confidence, leaves offline robots out unless
//! asked, and is a 422 with the reason when nothing applies.

mod common;

use common::*;
use proto::wire::{Phase, ProbeMsg, SCHEMA_VERSION, Telemetry};
use serde_json::Value;
use server::ingest::{BatchWriter, Ingest, IngestOptions, Item};

/// The fixture's clock: two hours ago, on a whole minute.
fn t0() -> i64 {
    let now = proto::clock::now_ms() - 2 * 3_600_000;
    now - now.rem_euclid(60_000)
}

/// `n` samples of `robot` from `t`, one a second, each `energy` J over `distance` m at `entropy`
/// bits, 1000 events/s captured at throughput `thr`.
#[allow(clippy::too_many_arguments)]
fn samples(
    robot: &str,
    seq0: u64,
    t: i64,
    n: u64,
    energy: f64,
    distance: f64,
    entropy: f64,
    thr: f64,
    controller: &str,
    phase: Phase,
) -> Vec<Item> {
    (0..n)
        .map(|i| {
            let mut s: Telemetry = telemetry(robot, "b1", seq0 + i);
            s.t_ms = t + i as i64 * 1000;
            (s.energy_j, s.distance_m, s.entropy_bits) = (Some(energy), distance, Some(entropy));
            (s.throughput_mean, s.throughput_min, s.event_rate) = (Some(thr), Some(thr), Some(1000.0));
            (s.controller, s.phase) = (controller.parse().expect("a controller"), phase);
            Item::Telemetry(s)
        })
        .collect()
}

/// A probe of `robot` in `app` at `(freq_khz, speed)` and `entropy`, measuring `(J/m, throughput)`.
fn probe(robot: &str, seq: u64, app: &str, (freq_khz, speed): (u32, f64), entropy: f64, (j, thr): (f64, f64)) -> Item {
    Item::Probe(ProbeMsg {
        schema: SCHEMA_VERSION,
        robot: robot.into(),
        boot: "b1".into(),
        seq,
        t_ms: t0(),
        app: app.into(),
        freq_khz,
        speed_mps: speed,
        entropy_bits: Some(entropy),
        j_per_m: Some(j),
        throughput: Some(thr),
        feasible: thr >= 1.0,
        accepted: false,
    })
}

fn robot_info(robot: &str, app: &str) -> Item {
    let i = info(robot, app);
    let json = serde_json::to_string(&i).expect("json");
    Item::Info(i, json)
}

/// The HS cell of [`common::grid`]: its top frequency and speed.
const HS: (u32, f64) = (2_035_200, 0.5);

fn group<'a>(report: &'a Value, section: &str, key: &str) -> &'a Value {
    report[section]
        .as_array()
        .and_then(|g| g.iter().find(|g| g["key"] == key))
        .unwrap_or_else(|| panic!("no {section} group {key:?} in {report:#}"))
}

fn close(a: &Value, b: f64) -> bool {
    a.as_f64().is_some_and(|a| (a - b).abs() <= 1e-9 * b.abs().max(1.0))
}

#[tokio::test]
async fn reports_exclude_surveys_and_compare_each_robot_with_its_own_baseline() {
    let (db, _dir) = temp_db().await;
    let (ingest, _sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let state = state(&db, ingest.stats(), Default::default());
    let mut w = BatchWriter::new(&db).expect("writer");
    let t = t0();
    w.write(&[robot_info("ra", "corners"), robot_info("rb", "corners")]).expect("infos");
    // ra: 10 s of frontier at 3 J per 0.2 m in the low environment: 30 J over 2 m, 15 J/m,
    // 10,000 events over 2 m, all processed: 5,000 per metre.
    w.write(&samples("ra", 0, t, 10, 3.0, 0.2, 5.7, 1.0, "frontier", Phase::Converged)).expect("ra");
    // ra's own HS, low environment: 40 and 60 J/m at throughputs 0.5 and 0.7: 50 J/m at 0.6.
    w.write(&[
        probe("ra", 0, "corners", (HS.0, HS.1), 5.71, (40.0, 0.5)),
        probe("ra", 1, "corners", (HS.0, HS.1), 5.69, (60.0, 0.7)),
    ])
    .expect("ra hs");
    // rb: the paper's controller in the medium environment, 20 J over 1 m; its only HS probe is
    // from the low environment, which is not where it worked.
    w.write(&samples("rb", 0, t, 5, 4.0, 0.2, 6.5, 0.9, "paper", Phase::Searching)).expect("rb");
    w.write(&[probe("rb", 0, "corners", (HS.0, HS.1), 5.7, (45.0, 0.6))]).expect("rb hs");
    let uri = |q: &str| format!("/api/v1/reports/energy?from={}&to={}&{q}", t - 60_000, t + 3_600_000);
    let before = call(&state, "GET", &uri("group_by=robot"), None, None).await.json();

    // Then ra surveys for 5 s: 10 J per 0.5 m. Operation does not change; the survey is apart.
    w.write(&samples("ra", 100, t + 20_000, 5, 10.0, 0.5, 5.7, 0.8, "frontier", Phase::Surveying)).expect("survey");
    let report = call(&state, "GET", &uri("group_by=robot"), None, None).await.json();
    let ra = group(&report, "groups", "ra");
    assert_eq!(ra, group(&before, "groups", "ra"), "a survey does not change operational figures");
    assert!(close(&ra["energy_j"], 30.0) && close(&ra["distance_m"], 2.0) && close(&ra["j_per_m"], 15.0), "{ra:#}");
    assert!(close(&ra["events_processed_per_m"], 5000.0), "{ra:#}");
    let hs = &ra["baseline_hs"];
    assert!(close(&hs["j_per_m"], 50.0) && close(&hs["energy_j"], 100.0), "{hs:#}");
    assert!(close(&hs["throughput"], 0.6) && close(&hs["events_processed_per_m"], 3000.0), "{hs:#}");
    assert_eq!(hs["probes"], 2);
    assert!(close(&ra["savings_pct"], 70.0), "{ra:#}");
    assert!(close(&ra["activity_s"]["converged"], 10.0), "{ra:#}");
    let survey = group(&report, "surveys", "ra");
    assert!(close(&survey["energy_j"], 50.0) && close(&survey["j_per_m"], 20.0), "{survey:#}");
    assert!(close(&survey["activity_s"]["surveying"], 5.0), "{survey:#}");

    // rb has no HS of its own in the medium environment: none, and it says what to survey.
    let rb = group(&report, "groups", "rb");
    assert!(rb["baseline_hs"].is_null() && rb["savings_pct"].is_null(), "{rb:#}");
    assert_eq!(rb["no_baseline"], "no baseline: survey rb (corners, medium)");
    assert!(close(&rb["j_per_m"], 20.0) && close(&rb["mean_throughput"], 0.9), "{rb:#}");
    assert!(close(&rb["events_processed_per_m"], 4500.0), "900 of 1,000 events a second over 0.2 m: {rb:#}");
    // The total has no baseline either: it would need rb's. Robots and environments agree.
    assert!(report["total"]["baseline_hs"].is_null(), "{:#}", report["total"]);
    let env = call(&state, "GET", &uri("group_by=environment"), None, None).await.json();
    assert!(close(&group(&env, "groups", "low")["savings_pct"], 70.0), "{env:#}");
    assert!(group(&env, "groups", "medium")["baseline_hs"].is_null(), "{env:#}");
    assert!(env["total"]["baseline_hs"].is_null() && env["total"]["no_baseline"].is_string(), "{env:#}");

    // By controller and by activity.
    let by_controller = call(&state, "GET", &uri("group_by=controller"), None, None).await.json();
    let keys: Vec<&str> =
        by_controller["groups"].as_array().expect("groups").iter().filter_map(|g| g["key"].as_str()).collect();
    assert_eq!(keys, ["frontier", "paper"], "{by_controller:#}");
    let by_activity = call(&state, "GET", &uri("group_by=activity"), None, None).await.json();
    let keys: Vec<&str> =
        by_activity["groups"].as_array().expect("groups").iter().filter_map(|g| g["key"].as_str()).collect();
    assert_eq!(keys, ["converged", "searching"], "surveys are not an operational activity: {by_activity:#}");

    // Every grouping has its CSV, with the same figures as the JSON.
    for g in ["robot", "app", "environment", "controller", "activity", "day"] {
        let csv = call(&state, "GET", &uri(&format!("group_by={g}&format=csv")), None, None).await;
        assert_eq!(csv.status, 200, "{g}: {}", csv.body);
        assert!(csv.headers["content-disposition"].to_str().unwrap_or("").contains(&format!("by-{g}")), "{g}");
        let json = call(&state, "GET", &uri(&format!("group_by={g}")), None, None).await.json();
        let lines: Vec<&str> = csv.body.lines().collect();
        let groups = json["groups"].as_array().map_or(0, Vec::len) + json["surveys"].as_array().map_or(0, Vec::len);
        assert_eq!(lines.len(), 1 + groups + 2, "{g}: header, groups, two totals: {}", csv.body);
        let total = lines.iter().find(|l| l.starts_with("operation,total,")).expect("total line");
        assert!(total.starts_with("operation,total,50.000000,3.000000,"), "{g}: {total}");
    }
    let robot_csv = call(&state, "GET", &uri("group_by=robot&format=csv"), None, None).await.body;
    assert!(robot_csv.contains("operation,ra,30.000000,2.000000,10.000,15.000000,1.000000,0.000,5000.000000,5000.000000,50.000000,100.000000,0.600000,3000.000000,70.000000,"), "{robot_csv}");
    assert!(robot_csv.contains(",\"no baseline: survey rb (corners, medium)\"\n"), "{robot_csv}");

    // RFC 3339 and days are the same range as milliseconds; a bad date names the parameter.
    let rfc = |ms: i64| {
        time::OffsetDateTime::from_unix_timestamp(ms / 1000)
            .expect("time")
            .format(&time::format_description::well_known::Rfc3339)
            .expect("rfc 3339")
    };
    let by_rfc = format!("/api/v1/reports/energy?from={}&to={}", rfc(t - 60_000), rfc(t + 3_600_000));
    assert_eq!(call(&state, "GET", &by_rfc, None, None).await.json()["groups"], report["groups"]);
    let bad = call(&state, "GET", "/api/v1/reports/energy?from=yesterday", None, None).await;
    assert_eq!(bad.status, 422, "{}", bad.body);
    assert_eq!(bad.fields(), ["from"], "{}", bad.body);
    assert!(bad.body.contains("RFC 3339"), "{}", bad.body);

    // The policy comparison is the fleet's operation by controller x app x environment.
    let policies =
        call(&state, "GET", &format!("/api/v1/reports/policies?from={}", t - 60_000), None, None).await.json();
    let rows = policies.as_array().expect("rows");
    assert_eq!(rows.len(), 2, "{policies:#}");
    let frontier = rows.iter().find(|r| r["controller"] == "frontier").expect("frontier row");
    assert!(close(&frontier["j_per_m"], 15.0) && frontier["environment"] == "low", "survey excluded: {frontier:#}");
}

#[tokio::test]
async fn estimates_use_only_the_same_app_and_scene_and_say_how_sure_they_are() {
    let (db, _dir) = temp_db().await;
    let (ingest, _sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let state = state(&db, ingest.stats(), Default::default());
    let mut w = BatchWriter::new(&db).expect("writer");
    let t = t0();
    w.write(&[robot_info("ra", "corners"), robot_info("rb", "corners"), robot_info("rc", "corners")]).expect("infos");
    w.write(&[
        Item::Presence { robot: "ra".into(), online: true, t_ms: t },
        Item::Presence { robot: "rb".into(), online: true, t_ms: t },
        Item::Presence { robot: "rc".into(), online: false, t_ms: t },
    ])
    .expect("presence");
    // ra, corners: a cheap low scene (5 J/m) that must not answer for 6.5 bits, a lossy cell that
    // is cheaper still, and the medium scene at 6.48-6.55 bits (12 J/m at 1267 MHz, 0.5 m/s, three
    // probes 11.9, 12.0, 12.1).
    let mut items = vec![
        probe("ra", 0, "corners", (345_600, 0.5), 5.72, (5.0, 1.0)),
        probe("ra", 1, "corners", (345_600, 0.2), 6.50, (9.0, 0.7)),
        probe("ra", 2, "corners", (1_267_200, 0.5), 6.48, (11.9, 1.0)),
        probe("ra", 3, "corners", (1_267_200, 0.5), 6.52, (12.0, 1.0)),
        probe("ra", 4, "corners", (1_267_200, 0.5), 6.55, (12.1, 1.0)),
        probe("ra", 5, "corners", (2_035_200, 0.5), 6.50, (15.0, 1.0)),
        // Another app, same scene, cheaper: not an answer for corners.
        probe("ra", 6, "reconstruction", (345_600, 0.5), 6.5, (3.0, 1.0)),
    ];
    // rc is offline, and cheaper than ra in the same app and scene.
    items.push(probe("rc", 0, "corners", (1_267_200, 0.2), 6.5, (8.0, 1.0)));
    w.write(&items).expect("probes");
    let get = |q: String| {
        let state = state.clone();
        async move { call(&state, "GET", &q, None, None).await }
    };

    let e = get("/api/v1/robots/ra/estimate?entropy=6.5&distance_m=100&app=corners".into()).await;
    assert_eq!(e.status, 200, "{}", e.body);
    let est = &e.json()["estimate"];
    assert_eq!((est["freq_khz"].as_u64(), est["speed_mps"].as_f64()), (Some(1_267_200), Some(0.5)), "{est:#}");
    assert!(
        close(&est["j_per_m"], 12.0) && close(&est["energy_j"], 1200.0) && close(&est["duration_s"], 200.0),
        "{est:#}"
    );
    assert_eq!(est["source"], "measured_optimum");
    assert_eq!((est["samples"].as_i64(), est["scene_probes"].as_u64()), (Some(3), Some(5)), "{est:#}");
    assert!(close(&est["entropy_from"], 6.48) && close(&est["entropy_to"], 6.55), "{est:#}");
    // Sample standard deviation 0.1 over 3 probes: standard error 0.0577, 0.48 %: high.
    assert!(close(&est["j_per_m_stderr"], 0.1 / 3f64.sqrt()), "{est:#}");
    assert_eq!(est["confidence"], "high");
    let other_app = get("/api/v1/robots/ra/estimate?entropy=6.5&distance_m=100&app=reconstruction".into()).await.json();
    assert!(close(&other_app["estimate"]["j_per_m"], 3.0), "{other_app:#}");
    assert_eq!(other_app["estimate"]["confidence"], "low", "one probe");
    // Between the scenes, nothing applies: 422 naming the entropy, with the scenes measured.
    let none = get("/api/v1/robots/ra/estimate?entropy=6.1&distance_m=100&app=corners".into()).await;
    assert_eq!(none.status, 422, "{}", none.body);
    assert_eq!(none.fields(), ["entropy"]);
    assert!(none.body.contains("5.72-5.72") && none.body.contains("6.48-6.55"), "{}", none.body);

    // The fleet: rc is offline and left out unless asked; rb has nothing and says why.
    let fleet = get("/api/v1/fleet/estimate?entropy=6.5&distance_m=100&app=corners".into()).await.json();
    let ranked: Vec<&str> =
        fleet["ranked"].as_array().expect("ranked").iter().filter_map(|r| r["robot"].as_str()).collect();
    assert_eq!(ranked, ["ra"], "{fleet:#}");
    let unavailable = fleet["unavailable"].as_array().expect("unavailable");
    let reason = |r: &str| {
        unavailable.iter().find(|u| u["robot"] == r).and_then(|u| u["reason"].as_str()).unwrap_or("").to_owned()
    };
    assert!(reason("rc").contains("offline"), "{fleet:#}");
    assert!(reason("rb").contains("no probes of app \"corners\""), "{fleet:#}");
    let with_offline =
        get("/api/v1/fleet/estimate?entropy=6.5&distance_m=100&app=corners&include_offline=true".into()).await.json();
    let ranked: Vec<&str> =
        with_offline["ranked"].as_array().expect("ranked").iter().filter_map(|r| r["robot"].as_str()).collect();
    assert_eq!(ranked, ["rc", "ra"], "cheapest first: {with_offline:#}");
    assert_eq!(with_offline["ranked"][0]["online"], false);
    let nothing = get("/api/v1/fleet/estimate?entropy=7.4&distance_m=100&app=corners".into()).await;
    assert_eq!(nothing.status, 422, "{}", nothing.body);
    assert!(nothing.body.contains("no robot has an estimate"), "{}", nothing.body);

    // Pinned at the lossy, cheaper-looking cell: the estimate is that cell, as measured (what a
    // pinned robot spends), not the optimum it will not move to.
    let pin = |freq_khz: u32, speed_mps: f64| {
        let mut i = info("ra", "corners");
        i.config.pinned = Some(proto::params::PinnedInput { freq_khz, speed_mps });
        let json = serde_json::to_string(&i).expect("json");
        Item::Info(i, json)
    };
    w.write(&[pin(345_600, 0.2)]).expect("pinned");
    let e = get("/api/v1/robots/ra/estimate?entropy=6.5&distance_m=100&app=corners".into()).await;
    assert_eq!(e.status, 200, "{}", e.body);
    let est = &e.json()["estimate"];
    assert_eq!((est["freq_khz"].as_u64(), est["speed_mps"].as_f64()), (Some(345_600), Some(0.2)), "{est:#}");
    assert!(close(&est["j_per_m"], 9.0) && close(&est["throughput"], 0.7), "{est:#}");
    assert_eq!((&est["source"], &est["pinned"]), (&"pinned_cell".into(), &true.into()), "{est:#}");
    // Pinned at a cell never measured in that scene: 422 saying so.
    w.write(&[pin(2_035_200, 0.2)]).expect("pinned elsewhere");
    let e = get("/api/v1/robots/ra/estimate?entropy=6.5&distance_m=100&app=corners".into()).await;
    assert_eq!(e.status, 422, "{}", e.body);
    assert!(e.body.contains("pinned at 2035200 kHz, 0.2 m/s, a cell never measured"), "{}", e.body);
}

#[tokio::test]
async fn the_surface_follows_the_scenes_seen_and_draws_the_frontier_only_on_searched_rows() {
    let (db, _dir) = temp_db().await;
    let (ingest, _sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let state = state(&db, ingest.stats(), Default::default());
    let mut w = BatchWriter::new(&db).expect("writer");
    w.write(&[robot_info("ra", "corners")]).expect("info");
    // One scene at 6.45-6.58 bits that a fixed 0.5-bit grid would cut at 6.5. Speed 0.2 searched
    // down to a lossy cell at 345.6 MHz; speed 0.5 measured only at the top frequency.
    w.write(&[
        probe("ra", 0, "corners", (345_600, 0.2), 6.45, (9.0, 0.8)),
        probe("ra", 1, "corners", (1_267_200, 0.2), 6.52, (10.0, 1.0)),
        probe("ra", 2, "corners", (2_035_200, 0.2), 6.58, (11.0, 1.0)),
        probe("ra", 3, "corners", (2_035_200, 0.5), 6.49, (13.0, 1.0)),
    ])
    .expect("probes");
    let s = call(&state, "GET", "/api/v1/robots/ra/surface?entropy=6.5", None, None).await.json();
    assert!(close(&s["entropy_from"], 6.45) && close(&s["entropy_to"], 6.58), "{s:#}");
    let cells = s["cells"].as_array().expect("cells");
    assert_eq!(cells.iter().filter(|c| c["samples"].as_i64() > Some(0)).count(), 4, "one scene, all four: {s:#}");
    let frontier: Vec<(u64, f64)> = cells
        .iter()
        .filter(|c| c["frontier"] == true)
        .map(|c| (c["freq_khz"].as_u64().unwrap_or(0), c["speed_mps"].as_f64().unwrap_or(0.0)))
        .collect();
    assert_eq!(frontier, [(1_267_200, 0.2)], "only the searched row: {s:#}");
    assert_eq!(s["scenes"].as_array().map(Vec::len), Some(1), "{s:#}");
    // A range of one's own.
    let own = call(&state, "GET", "/api/v1/robots/ra/surface?entropy_from=6.4&entropy_to=6.5", None, None).await.json();
    let measured = own["cells"].as_array().expect("cells").iter().filter(|c| c["samples"].as_i64() > Some(0)).count();
    assert_eq!(measured, 2, "6.45 and 6.49: {own:#}");
    let bad = call(&state, "GET", "/api/v1/robots/ra/surface?entropy_from=7&entropy_to=6", None, None).await;
    assert_eq!(bad.status, 422, "{}", bad.body);
    assert_eq!(bad.fields(), ["entropy_from"]);

    // Probes that did not measure something: stored and listed as null, and never read as 0 (a
    // scene at 0 bits, a free cell, a cell losing every event).
    let unmeasured = |seq, entropy: Option<f64>, j: Option<f64>, thr: Option<f64>| match probe(
        "ra",
        seq,
        "corners",
        (345_600, 0.5),
        6.5,
        (0.0, 0.0),
    ) {
        Item::Probe(p) => {
            Item::Probe(proto::wire::ProbeMsg { entropy_bits: entropy, j_per_m: j, throughput: thr, ..p })
        }
        other => other,
    };
    w.write(&[
        unmeasured(10, None, Some(1.0), Some(1.0)),
        unmeasured(11, Some(6.5), None, Some(1.0)),
        unmeasured(12, Some(6.5), Some(1.0), None),
    ])
    .expect("probes without a reading");
    let listed = call(&state, "GET", "/api/v1/robots/ra/probes?from=0", None, None).await.json();
    let nulls: Vec<(bool, bool, bool)> = listed["items"]
        .as_array()
        .expect("probes")
        .iter()
        .filter(|p| p["speed_mps"] == 0.5 && p["freq_khz"] == 345_600)
        .map(|p| (p["entropy_bits"].is_null(), p["j_per_m"].is_null(), p["throughput"].is_null()))
        .collect();
    assert_eq!(nulls, [(false, false, true), (false, true, false), (true, false, false)], "{listed:#}");
    let after = call(&state, "GET", "/api/v1/robots/ra/surface?entropy=6.5", None, None).await.json();
    assert_eq!(after["cells"], s["cells"], "the surface is what the measured probes make");
    // The two probes that measured entropy are the scene's; the one that did not is in none (not
    // in a scene at 0 bits).
    let scenes = after["scenes"].as_array().expect("scenes");
    assert_eq!(scenes.len(), 1, "{after:#}");
    assert_eq!((&scenes[0]["from"], &scenes[0]["to"]), (&s["scenes"][0]["from"], &s["scenes"][0]["to"]));
    assert_eq!(scenes[0]["probes"], 6, "{after:#}");
}

/// By day, whole days come from the fleet's day sums and each series' day weights, the edges from
/// each robot's own parts: every day still weighs each robot by its own baseline, surveys apart,
/// and a day with a robot that has none names it. The same with rows outside the range on its
/// first and last days (which are then edges) and without (which are then read as whole days).
#[tokio::test]
async fn by_day_each_whole_day_and_edge_weighs_each_robot_by_its_own_baseline() {
    for outside in [true, false] {
        by_day_fixture(outside).await;
    }
}

async fn by_day_fixture(outside: bool) {
    let (db, _dir) = temp_db().await;
    let (ingest, _sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let state = state(&db, ingest.stats(), Default::default());
    let mut w = BatchWriter::new(&db).expect("writer");
    const DAY: i64 = 86_400_000;
    let d0 = (proto::clock::now_ms() - 4 * DAY).div_euclid(DAY) * DAY;
    let at = |day: i64, hour: i64| d0 + day * DAY + hour * 3_600_000;
    w.write(&[robot_info("ra", "corners"), robot_info("rb", "corners"), robot_info("rc", "corners")]).expect("infos");
    // HS of ra (low: 50 J/m at 0.6 from two probes) and of rb (medium: 45 J/m at 0.6); rc none.
    w.write(&[
        probe("ra", 0, "corners", (HS.0, HS.1), 5.71, (40.0, 0.5)),
        probe("ra", 1, "corners", (HS.0, HS.1), 5.69, (60.0, 0.7)),
        probe("rb", 0, "corners", (HS.0, HS.1), 6.5, (45.0, 0.6)),
    ])
    .expect("hs");
    // ra, 5 s a day at 3 J per 0.2 m (low) on days 0 to 3; a survey on day 1 (10 J per 0.5 m);
    // rb 4 J per 0.2 m (medium) on days 1 and 2; rc (low, no baseline) on day 2.
    for (day, hour) in [(0, 20), (1, 5), (2, 3), (3, 1)] {
        w.write(&samples("ra", 10 * day as u64, at(day, hour), 5, 3.0, 0.2, 5.7, 1.0, "frontier", Phase::Converged))
            .expect("ra");
    }
    w.write(&samples("ra", 100, at(1, 9), 5, 10.0, 0.5, 5.7, 0.8, "frontier", Phase::Surveying)).expect("survey");
    for day in [1, 2] {
        w.write(&samples("rb", 10 * day as u64, at(day, 7), 5, 4.0, 0.2, 6.5, 0.9, "paper", Phase::Searching))
            .expect("rb");
    }
    w.write(&samples("rc", 0, at(2, 8), 5, 2.0, 0.2, 5.7, 1.0, "frontier", Phase::Converged)).expect("rc");
    if outside {
        for (seq, day, hour) in [(200, 0, 2), (300, 3, 10)] {
            w.write(&samples("ra", seq, at(day, hour), 5, 7.0, 0.1, 5.7, 1.0, "frontier", Phase::Converged))
                .expect("outside");
        }
    }
    // From noon of day 0 to 06:00 of day 3: days 1 and 2 whole, days 0 and 3 edges.
    let uri = format!("/api/v1/reports/energy?from={}&to={}&group_by=day", at(0, 12), at(3, 6));
    let report = call(&state, "GET", &uri, None, None).await.json();
    let name = |day: i64| {
        let date = time::OffsetDateTime::from_unix_timestamp(at(day, 0) / 1000).expect("time").date();
        format!("{:04}-{:02}-{:02}", date.year(), u8::from(date.month()), date.day())
    };
    // Days 0 and 3: ra alone, 15 J over 1 m against HS's 50 J.
    for day in [0, 3] {
        let g = group(&report, "groups", &name(day));
        assert!(close(&g["energy_j"], 15.0) && close(&g["baseline_hs"]["energy_j"], 50.0), "{outside} {day}: {g:#}");
        assert!(close(&g["savings_pct"], 70.0), "{outside} {day}: {g:#}");
    }
    // Day 1, whole: ra's 1 m at 50 J/m and rb's 1 m at 45; 6,000 of 10,000 events at HS.
    let day1 = group(&report, "groups", &name(1));
    assert!(close(&day1["energy_j"], 35.0) && close(&day1["baseline_hs"]["energy_j"], 95.0), "{outside} {day1:#}");
    assert!(close(&day1["baseline_hs"]["events_processed_per_m"], 3000.0), "{outside} {day1:#}");
    assert!(close(&day1["savings_pct"], 100.0 * (1.0 - 35.0 / 95.0)), "{outside} {day1:#}");
    // Day 2, whole: rc has no baseline, so neither has the day, nor the total; both name rc.
    let day2 = group(&report, "groups", &name(2));
    assert!(close(&day2["energy_j"], 45.0) && day2["baseline_hs"].is_null(), "{outside} {day2:#}");
    assert_eq!(day2["no_baseline"], "no baseline: survey rc (corners, low)", "{outside} {day2:#}");
    let total = &report["total"];
    assert!(total["baseline_hs"].is_null() && close(&total["energy_j"], 110.0), "{outside} {total:#}");
    assert_eq!(total["no_baseline"], "no baseline: survey rc (corners, low)", "{outside}");
    // The survey, apart: ra's 2.5 m at its own 50 J/m.
    let survey = group(&report, "surveys", &name(1));
    assert!(close(&survey["energy_j"], 50.0) && close(&survey["baseline_hs"]["energy_j"], 125.0), "{survey:#}");
    assert!(close(&report["surveys_total"]["baseline_hs"]["energy_j"], 125.0), "{outside} {report:#}");
}
