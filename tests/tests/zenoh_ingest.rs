//! Robots publish over Zenoh, the server stores in SQLite: values, presence, restarts, bad input,
//! and the configuration round trip. Everything on 127.0.0.1 with its own ports.

use agent::bus::ZenohOptions;
use agent::wire::{self, ConfigProposal, ConfigReply, SCHEMA_VERSION, Telemetry};
use fleet_tests::fleet::{db_url, endpoint, eventually, fast, robot, seqs, server, within};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

const T: Duration = Duration::from_secs(30);

fn peer(connect: &[String], listen: &[String]) -> ZenohOptions {
    ZenohOptions { connect: connect.to_vec(), listen: listen.to_vec(), ..ZenohOptions::default() }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn telemetry_rows_arrive_with_the_published_values() {
    let dir = tempfile::tempdir().expect("dir");
    let ep = endpoint();
    let srv = server(&db_url(dir.path()), &[], std::slice::from_ref(&ep)).await;
    // A third party listening to the fleet sees exactly what the robot published.
    let spy = within(T, "spy session", peer(std::slice::from_ref(&ep), &[]).open()).await.expect("spy");
    let seen: Arc<Mutex<HashMap<u64, Telemetry>>> = Arc::default();
    let sink = seen.clone();
    let _sub = spy
        .declare_subscriber("fleet/r-values/telemetry")
        .callback(move |s| {
            if let Ok(t) = wire::decode::<Telemetry>(&s.payload().to_bytes()) {
                sink.lock().expect("lock").insert(t.seq, t);
            }
        })
        .await
        .expect("subscriber");
    let r = robot(fast("r-values"), peer(std::slice::from_ref(&ep), &[])).await;
    let rows = eventually(T, "ten telemetry rows stored", || async {
        let rows = srv.db.telemetry_of("r-values").await.expect("query");
        if rows.len() >= 10 { Ok(rows) } else { Err(rows.len()) }
    })
    .await;
    eventually(T, "probes stored too", || async {
        let n = srv.db.probe_count_of("r-values").await.expect("probes");
        if n > 0 { Ok(()) } else { Err((n, srv.stats().snapshot())) }
    })
    .await;
    r.stop().await;
    let seen = seen.lock().expect("lock").clone();
    let mut compared = 0;
    for row in &rows {
        let Some(t) = seen.get(&(row.seq as u64)) else { continue };
        compared += 1;
        assert_eq!(row.boot, t.boot);
        assert_eq!(row.t_ms, t.t_ms);
        assert_eq!(row.freq_khz, i64::from(t.freq_khz));
        assert_eq!(row.speed_target_mps, t.speed_target_mps);
        assert_eq!(row.cpu_w, t.cpu_w);
        assert_eq!(row.motor_w, t.motor_w);
        assert_eq!(row.speed_mps, t.speed_mps);
        assert_eq!(row.throughput_mean, t.throughput_mean);
        assert_eq!(row.entropy_bits, t.entropy_bits);
        assert_eq!(row.controller, t.controller.as_str());
        assert_eq!(row.phase, t.phase.as_str());
        assert_eq!(row.energy_j, t.energy_j);
        assert_eq!(row.distance_m, t.distance_m);
        assert_eq!(row.energy_total_j, t.energy_total_j);
        assert!(row.cpu_w > Some(0.0) && row.energy_j > Some(0.0), "a real robot's values: {row:?}");
    }
    assert!(compared >= 8, "compared {compared} rows of {}", rows.len());
    // Totals are the running sum of the deltas.
    let sum: f64 = rows.iter().filter_map(|r| r.energy_j).sum();
    let last = rows.last().expect("rows").energy_total_j;
    assert!((sum - last).abs() < 1e-6 * last.max(1.0), "sum of deltas {sum} vs total {last}");
    let kinds: Vec<String> =
        srv.db.event_kinds_of("r-values").await.expect("events").into_iter().map(|(k, _)| k).collect();
    assert!(kinds.contains(&"retune_started".to_owned()), "{kinds:?}");
    let _ = spy.close().await;
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_goes_online_then_offline_when_its_agent_stops() {
    let dir = tempfile::tempdir().expect("dir");
    let ep = endpoint();
    let srv = server(&db_url(dir.path()), &[], std::slice::from_ref(&ep)).await;
    let r = robot(fast("r-presence"), peer(std::slice::from_ref(&ep), &[])).await;
    let online = |want: bool| {
        let db = srv.db.clone();
        async move {
            let robots = db.robots_full().await.expect("robots");
            // Online with its info: the presence and the info it is asked for arrive apart.
            match robots.iter().find(|r| r.name == "r-presence") {
                Some(r) if r.online == want && (!want || r.info_json.is_some()) => Ok(r.clone()),
                other => Err(other.cloned()),
            }
        }
    };
    let row = eventually(T, "the robot online with its info", || online(true)).await;
    assert_eq!(row.app.as_deref(), Some("reconstruction"), "info stored: {row:?}");
    r.stop().await;
    eventually(T, "the robot offline", || online(false)).await;
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_restart_loses_nothing_and_duplicates_nothing() {
    let dir = tempfile::tempdir().expect("dir");
    let url = db_url(dir.path());
    let robot_ep = endpoint();
    // The robot listens, the server connects: the robot does not care that the server goes away.
    let r = robot(fast("r-restart"), peer(&[], std::slice::from_ref(&robot_ep))).await;
    let srv = server(&url, std::slice::from_ref(&robot_ep), &[]).await;
    eventually(T, "five rows before the restart", || async {
        let n = seqs(&srv.db, "r-restart").await.len();
        if n >= 5 { Ok(()) } else { Err(n) }
    })
    .await;
    srv.stop().await;
    // The robot keeps publishing with nobody listening; it caches the samples.
    let cached_from = {
        let db = server::db::Db::open(&url).await.expect("db");
        let n = seqs(&db, "r-restart").await.len();
        db.close().await;
        n
    };
    tokio::time::sleep(Duration::from_millis(1500)).await; // time passes with the server down
    let srv = server(&url, std::slice::from_ref(&robot_ep), &[]).await;
    let summary_at_least = cached_from + 20;
    eventually(T, "rows past the outage", || async {
        let n = seqs(&srv.db, "r-restart").await.len();
        if n >= summary_at_least { Ok(()) } else { Err(n) }
    })
    .await;
    let summary = r.stop().await;
    // The rows once every published sample is stored: a live sample may be stored before the
    // cache's replay fills the gap under it, so an earlier read can hold a gap that closes later.
    let rows = eventually(T, "every published sample stored", || async {
        let s = seqs(&srv.db, "r-restart").await;
        if s.len() as u64 >= summary.telemetry_sent { Ok(s) } else { Err((s.len(), summary.telemetry_sent)) }
    })
    .await;
    let boots: std::collections::HashSet<_> = rows.iter().map(|(b, _)| b.clone()).collect();
    assert_eq!(boots.len(), 1);
    let seq: Vec<i64> = rows.iter().map(|(_, s)| *s).collect();
    let expected: Vec<i64> = (0..summary.telemetry_sent as i64).collect();
    assert_eq!(seq, expected, "no gap, no duplicate (stored before the outage: {cached_from})");
    let stats = srv.stats().snapshot();
    assert_eq!(stats.robots["r-restart"].gaps_open, 0, "{stats:?}");
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_agent_is_a_new_boot_not_a_duplicate() {
    let dir = tempfile::tempdir().expect("dir");
    let ep = endpoint();
    let srv = server(&db_url(dir.path()), &[], std::slice::from_ref(&ep)).await;
    for round in 1..=2 {
        let r = robot(fast("r-reboot"), peer(std::slice::from_ref(&ep), &[])).await;
        eventually(T, "rows of this boot", || async {
            let s = seqs(&srv.db, "r-reboot").await;
            let boots: std::collections::HashSet<_> = s.iter().map(|(b, _)| b.clone()).collect();
            if boots.len() == round && s.iter().filter(|(_, q)| *q == 0).count() == round { Ok(()) } else { Err(s) }
        })
        .await;
        r.stop().await;
    }
    let rows = seqs(&srv.db, "r-reboot").await;
    let zeros = rows.iter().filter(|(_, q)| *q == 0).count();
    assert_eq!(zeros, 2, "both boots start at sequence 0 and both are stored: {rows:?}");
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_payloads_are_counted_and_refused_while_good_data_flows() {
    let dir = tempfile::tempdir().expect("dir");
    let ep = endpoint();
    let srv = server(&db_url(dir.path()), &[], std::slice::from_ref(&ep)).await;
    let good = robot(fast("r-good"), peer(std::slice::from_ref(&ep), &[])).await;
    let before = eventually(T, "good rows", || async {
        let n = seqs(&srv.db, "r-good").await.len();
        if n >= 3 { Ok(n) } else { Err(n) }
    })
    .await;
    let bad = within(T, "bad session", peer(std::slice::from_ref(&ep), &[]).open()).await.expect("session");
    let publisher = bad.declare_publisher("fleet/x/telemetry").await.expect("publisher");
    eventually(T, "the server's subscriber is matched", || async {
        match publisher.matching_status().await {
            Ok(m) if m.matching() => Ok(()),
            other => Err(format!("{:?}", other.map(|m| m.matching()))),
        }
    })
    .await;
    let valid = wire::encode(&serde_json::json!({"schema": SCHEMA_VERSION}));
    let template = {
        let mut v: serde_json::Value = serde_json::from_slice(&wire::encode(&Telemetry {
            schema: SCHEMA_VERSION,
            robot: "x".into(),
            boot: "b".into(),
            seq: 0,
            t_ms: 1,
            period_ms: 100,
            freq_khz: 345_600,
            speed_target_mps: 0.1,
            cpu_w: Some(1.0),
            motor_w: Some(1.0),
            base_w: Some(0.0),
            speed_mps: Some(0.1),
            throughput_mean: Some(1.0),
            throughput_min: Some(1.0),
            entropy_bits: Some(6.0),
            event_rate: Some(1.0),
            controller: proto::params::ControllerKind::Frontier,
            phase: agent::wire::Phase::Converged,
            energy_j: Some(1.0),
            distance_m: 0.1,
            energy_total_j: 1.0,
            distance_total_m: 0.1,
        }))
        .expect("json");
        v["seq"] = 1.into();
        v
    };
    let nan_power = || {
        let text = template.to_string();
        assert!(text.contains("\"cpu_w\":1.0"), "{text}");
        text.replace("\"cpu_w\":1.0", "\"cpu_w\":NaN").into_bytes()
    };
    let with = |field: &str, value: serde_json::Value| {
        let mut v = template.clone();
        v[field] = value;
        v.to_string().into_bytes()
    };
    let payloads: Vec<Vec<u8>> = vec![
        b"not json at all".to_vec(),
        valid,                               // schema only: missing fields
        with("schema", 99.into()),           // unknown version
        with("cpu_w", (-3.0).into()),        // negative power
        with("throughput_mean", 1.5.into()), // throughput out of range
        with("robot", "y".into()),           // robot id does not match the key
        nan_power(),                         // NaN is not JSON
        vec![b' '; 70 * 1024],               // over the 64 KiB limit: refused unread
    ];
    let n_bad = payloads.len() as u64;
    // Over the 1 MiB Zenoh reassembles: dropped by the server's session before any copy, so never
    // counted (published first: what follows on the same key arrives after it would have).
    publisher.put(vec![b'x'; 2 * 1024 * 1024]).await.expect("put");
    for p in payloads {
        publisher.put(p).await.expect("put");
    }
    // Robot x never stored anything: its refusals are counted under one label (no peer can mint
    // per-key counters), and the newest refusals name the key and the reason.
    let stats = eventually(T, "every bad payload counted", || async {
        let s = srv.stats().snapshot();
        if s.unattributed_rejected == n_bad && s.rejected == n_bad { Ok(s) } else { Err(s) }
    })
    .await;
    assert!(!stats.robots.contains_key("x"), "{stats:#?}");
    assert_eq!(stats.recent_refusals.len() as u64, n_bad, "{stats:#?}");
    assert!(stats.recent_refusals.iter().all(|r| r.key == "fleet/x/telemetry"), "{stats:#?}");
    assert!(stats.recent_refusals.iter().any(|r| r.error.contains("does not match")), "{stats:#?}");
    assert!(stats.recent_refusals.iter().any(|r| r.error.contains("71680 bytes")), "{stats:#?}");
    assert!(!stats.recent_refusals.iter().any(|r| r.error.contains("2097152")), "{stats:#?}");
    eventually(T, "good data keeps flowing", || async {
        let n = seqs(&srv.db, "r-good").await.len();
        if n >= before + 5 { Ok(()) } else { Err(n) }
    })
    .await;
    assert!(seqs(&srv.db, "x").await.is_empty(), "nothing of x is stored");
    assert!(seqs(&srv.db, "y").await.is_empty(), "nothing of y is stored");
    good.stop().await;
    let _ = bad.close().await;
    srv.stop().await;
}

async fn try_ask(
    session: &zenoh::Session,
    robot: &str,
    payload: Option<serde_json::Value>,
) -> Result<ConfigReply, String> {
    let key = wire::key(robot, "config");
    let mut get = session.get(&key).timeout(Duration::from_secs(10));
    if let Some(p) = payload {
        get = get.payload(p.to_string());
    }
    let replies = get.await.map_err(|e| e.to_string())?;
    let reply = within(T, "a config reply", replies.recv_async()).await.map_err(|e| format!("no reply: {e}"))?;
    let sample = reply.into_result().map_err(|e| format!("error reply: {e:?}"))?;
    wire::decode::<ConfigReply>(&sample.payload().to_bytes()).map_err(|e| e.to_string())
}

async fn ask(session: &zenoh::Session, robot: &str, payload: Option<serde_json::Value>) -> ConfigReply {
    try_ask(session, robot, payload).await.expect("a config reply")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn configuration_round_trip_applied_or_rejected_with_nothing_changed() {
    let dir = tempfile::tempdir().expect("dir");
    let ep = endpoint();
    let srv = server(&db_url(dir.path()), &[], std::slice::from_ref(&ep)).await;
    let r = robot(fast("r-config"), peer(std::slice::from_ref(&ep), &[])).await;
    let op = within(T, "operator session", peer(std::slice::from_ref(&ep), &[]).open()).await.expect("session");
    eventually(T, "the robot answers", || async {
        match try_ask(&op, "r-config", None).await {
            Ok(ConfigReply::Applied { config, .. }) => Ok(config),
            other => Err(format!("{other:?}")),
        }
    })
    .await;
    let before = match ask(&op, "r-config", None).await {
        ConfigReply::Applied { config, .. } => config,
        other => panic!("{other:?}"),
    };
    assert_eq!(before.controller, proto::params::ControllerKind::Frontier);

    // Rejected: a negative threshold, with a valid change beside it that must not be half-applied.
    let bad = serde_json::json!({"schema": 1, "actor": "test", "controller": "paper", "entropy_threshold": -1.0});
    match ask(&op, "r-config", Some(bad)).await {
        ConfigReply::Rejected { field, reason, .. } => {
            assert_eq!(field, "entropy_threshold");
            assert!(reason.contains("must be"), "{reason}");
        }
        other => panic!("expected a rejection, got {other:?}"),
    }
    match ask(&op, "r-config", None).await {
        ConfigReply::Applied { config, .. } => assert_eq!(config, before, "nothing changed"),
        other => panic!("{other:?}"),
    }
    // Unknown fields are refused too.
    let unknown = serde_json::json!({"schema": 1, "max_speed": 3.0});
    assert!(matches!(ask(&op, "r-config", Some(unknown)).await, ConfigReply::Rejected { .. }));

    // Applied: the next telemetry shows it.
    let good = ConfigProposal::new(
        "test",
        agent::control::ParamsInput { controller: Some("paper".into()), settle_ms: Some(600), ..Default::default() },
    );
    match ask(&op, "r-config", Some(serde_json::to_value(&good).expect("json"))).await {
        ConfigReply::Applied { config, .. } => {
            assert_eq!(config.controller, proto::params::ControllerKind::Paper);
            assert_eq!(config.settle_ms, 600);
        }
        other => panic!("expected applied, got {other:?}"),
    }
    eventually(T, "telemetry from the new controller", || async {
        let rows = srv.db.telemetry_of("r-config").await.expect("rows");
        match rows.last() {
            Some(last) if last.controller == "paper" => Ok(()),
            last => Err(last.cloned()),
        }
    })
    .await;
    eventually(T, "the outcome events", || async {
        let kinds: Vec<String> =
            srv.db.event_kinds_of("r-config").await.expect("events").into_iter().map(|e| e.0).collect();
        if kinds.contains(&"config_applied".to_owned()) && kinds.contains(&"config_rejected".to_owned()) {
            Ok(())
        } else {
            Err(kinds)
        }
    })
    .await;
    // The change did not come through the server, yet the audit holds it, from the robot's own
    // report: who asked, the configuration before and after. The refusals changed nothing and
    // are not there.
    let audit = eventually(T, "the robot's change in /api/v1/audit", || async {
        let r = fleet_tests::http::request(srv.http_addr, "GET", "/api/v1/audit?robot=r-config", None, None).await;
        let rows = r.json()["items"].as_array().cloned().unwrap_or_default();
        if rows.iter().any(|a| a["outcome"] == "applied") { Ok(rows) } else { Err(r.body) }
    })
    .await;
    assert_eq!(audit.len(), 1, "one change was applied: {audit:?}");
    let row = &audit[0];
    // The robot the bus authenticated is who acted; who it says asked is a claim.
    assert_eq!(
        (&row["actor"], &row["claimed_actor"], &row["source"]),
        (&"r-config".into(), &"test".into(), &"robot".into()),
        "{row}"
    );
    let config = |field: &str| -> serde_json::Value {
        serde_json::from_str(row[field].as_str().unwrap_or_else(|| panic!("{field} in {row}"))).expect("json")
    };
    assert_eq!(
        (config("old")["controller"].clone(), config("old")["settle_ms"].clone()),
        ("frontier".into(), before.settle_ms.into()),
        "{row}"
    );
    assert_eq!(
        (config("new")["controller"].clone(), config("new")["settle_ms"].clone()),
        ("paper".into(), 600.into()),
        "{row}"
    );
    r.stop().await;
    let _ = op.close().await;
    srv.stop().await;
}
