//! Retention: thirty days of a fleet's history written by the ingest's real writer, every report
//! taken, the raw rows older than what is kept pruned (through the ingest's writer while a robot
//! streams into it, as `serve` prunes), and every report taken again: the same
//! bytes, to the last bit of every sum. The series of a pruned range comes from the rollups and
//! says its resolution; a replayed sample older than the horizon is not stored again; a set-aside
//! cannot reach before the horizon.

mod common;

use common::*;
use proto::vocab::EventKind;
use proto::wire::{EventMsg, Phase, ProbeMsg, SCHEMA_VERSION, Telemetry};
use server::auth::{Role, Tokens};
use server::db::retention::{Keep, Retention, Writes, prune};
use server::ingest::{BatchWriter, Ingest, IngestOptions, Item, Kind, Stats};

const DAY: i64 = 86_400_000;
const MINUTE: i64 = 60_000;
const ROBOTS: [(&str, &str); 3] = [("ra", "corners"), ("rb", "reconstruction"), ("rc", "corners")];
/// The paper's three scenes, in bits.
const SCENES: [f64; 3] = [5.73, 6.54, 7.39];

/// The history's end: a whole minute, a minute ago (the writer takes any time; the clock that
/// moves is the one pruning is given).
fn end_ms() -> i64 {
    let now = proto::clock::now_ms() - MINUTE;
    now - now.rem_euclid(MINUTE)
}

/// Sample `k` (one a minute, each robot offset by a few seconds) of robot `r`: energies, scenes,
/// controllers and phases that vary, so every grouping has several groups and the sums are not
/// round numbers.
fn sample(r: usize, k: i64, start: i64) -> Telemetry {
    let (robot, _) = ROBOTS[r];
    let mut s = telemetry(robot, "b1", k as u64);
    s.t_ms = start + k * MINUTE + r as i64 * 7_000;
    s.period_ms = 60_000;
    s.energy_j = (k % 97 != 5).then(|| 2.0 + ((k * 7 + r as i64) % 13) as f64 * 0.137);
    s.distance_m = 0.3 + (k % 5) as f64 * 0.011;
    s.entropy_bits = Some(SCENES[((k / 360) % 3) as usize] + (k % 11) as f64 * 0.003);
    s.throughput_min = Some(if k % 17 == 0 { 0.93 } else { 1.0 });
    s.controller = if r == 1 { "paper".parse().expect("controller") } else { s.controller };
    // A survey's periods, as an agent sends them: the `survey` controller, surveying.
    if (600..630).contains(&(k % 1440)) {
        (s.controller, s.phase) = (proto::params::ControllerKind::Survey, Phase::Surveying);
    }
    s
}

fn probe(r: usize, seq: u64, t_ms: i64, (freq_khz, speed): (u32, f64), entropy: f64) -> ProbeMsg {
    let (robot, app) = ROBOTS[r];
    ProbeMsg {
        schema: SCHEMA_VERSION,
        robot: robot.into(),
        boot: "b1".into(),
        seq,
        t_ms,
        app: app.into(),
        freq_khz,
        speed_mps: speed,
        entropy_bits: Some(entropy),
        j_per_m: Some(9.0 + (seq % 7) as f64 * 0.31 + freq_khz as f64 / 1e6),
        throughput: Some(if freq_khz < 1_000_000 { 0.8 } else { 1.0 }),
        feasible: true,
        accepted: false,
    }
}

fn event(r: usize, seq: u64, t_ms: i64) -> EventMsg {
    EventMsg {
        schema: SCHEMA_VERSION,
        robot: ROBOTS[r].0.into(),
        boot: "b1".into(),
        seq,
        t_ms,
        kind: EventKind::RetuneStarted,
        detail: format!("scene change {seq}"),
        change: None,
    }
}

/// Writes thirty days ending at `end` through the ingest's writer: a sample a minute per robot, a
/// probe every two hours (at the robot's HS cell and another), an event every six hours.
fn write_history(writer: &mut BatchWriter, start: i64, end: i64) -> usize {
    let minutes = (end - start) / MINUTE;
    let mut batch: Vec<Item> = ROBOTS
        .iter()
        .map(|(robot, app)| {
            let i = info(robot, app);
            let json = serde_json::to_string(&i).expect("json");
            Item::Info(i, json)
        })
        .collect();
    let mut written = 0;
    for k in 0..minutes {
        for r in 0..ROBOTS.len() {
            batch.push(Item::Telemetry(sample(r, k, start)));
            let t = start + k * MINUTE + 1_000;
            if k % 120 == 0 {
                let scene = SCENES[((k / 360) % 3) as usize];
                batch.push(Item::Probe(probe(r, 2 * (k / 120) as u64, t, (2_035_200, 0.5), scene)));
                batch.push(Item::Probe(probe(r, 2 * (k / 120) as u64 + 1, t, (345_600, 0.2), scene)));
            }
            if k % 360 == 0 {
                batch.push(Item::Event(event(r, (k / 360) as u64, t)));
            }
        }
        if batch.len() >= 5_000 || k == minutes - 1 {
            let committed = writer.write(&batch).expect("history written");
            written += committed.telemetry.len();
            batch.clear();
        }
    }
    written
}

/// Every report the API gives over each range, JSON and CSV: (request, status, body).
async fn every_report(state: &server::http::AppState, ranges: &[(i64, i64)]) -> Vec<(String, u16, String)> {
    let mut out = Vec::new();
    for &(from, to) in ranges {
        let mut uris = vec![format!("/api/v1/reports/policies?from={from}&to={to}")];
        for group in ["robot", "app", "environment", "controller", "activity", "day"] {
            for format in ["json", "csv"] {
                uris.push(format!("/api/v1/reports/energy?from={from}&to={to}&group_by={group}&format={format}"));
            }
        }
        for uri in uris {
            let a = call(state, "GET", &uri, None, None).await;
            out.push((uri, a.status.as_u16(), a.body));
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_month_pruned_leaves_every_report_as_it_was() {
    let (db, _dir) = temp_db().await;
    let (end, keep_raw, keep_events) = (end_ms(), 14, 20);
    let start = end - 30 * DAY;
    let mut writer = BatchWriter::new(&db).expect("writer");
    let written = write_history(&mut writer, start, end);
    assert_eq!(written as i64, 30 * 1440 * ROBOTS.len() as i64, "every sample stored");
    let horizon = end - keep_raw * DAY;

    let mut tokens = Tokens::in_memory();
    let olivia = tokens.add("olivia", Role::Operator).expect("operator");
    let state = state(&db, std::sync::Arc::new(Stats::new(server::clock::system())), tokens);
    // The whole month; a day and a bit, unaligned, long pruned; ten days across the horizon.
    let ranges = [
        (start, end),
        (start + 3 * DAY + 17 * MINUTE + 5_000, start + 4 * DAY + 3 * 3_600_000 + 41 * MINUTE),
        (end - 20 * DAY + 123_456, end - 10 * DAY - 654_321),
    ];
    // A robot streaming now, through the ingest: its first sample is stored before the reports
    // are taken (a series running on past a range's last day changes how that day is read).
    let (ingest, sink) = Ingest::start(db.clone(), IngestOptions::default()).await.expect("ingest");
    let stats = ingest.stats();
    let stored = || stats.stored.load(std::sync::atomic::Ordering::Relaxed);
    sink.message("fleet/rd/telemetry", Kind::Telemetry, &bytes(&telemetry("rd", "b1", 0)));
    wait_until(std::time::Duration::from_secs(30), "rd's first sample stored", || stored() == 1).await;
    let before = every_report(&state, &ranges).await;
    for (uri, status, body) in &before {
        assert_eq!(*status, 200, "{uri}: {body}");
    }
    let by_robot = &before.iter().find(|(u, ..)| u.contains("group_by=robot&format=json")).expect("report").2;
    assert!(by_robot.contains("\"ra\"") && by_robot.contains("\"rc\""), "the month has its robots: {by_robot}");
    let surveys: serde_json::Value = serde_json::from_str(by_robot).expect("json");
    assert_eq!(surveys["surveys"].as_array().map(Vec::len), Some(3), "each robot's surveys, apart: {by_robot}");
    // A pruned stretch's series, minute by minute, from the raw rows.
    let series_uri =
        format!("/api/v1/robots/ra/telemetry?from={}&to={}&step=60000", start + DAY, start + DAY + 3 * 3_600_000);
    let raw_series = call(&state, "GET", &series_uri, None, None).await.json();

    // Pruned as `serve` prunes, through the ingest's writer, while rd streams into it: every
    // sample it sends is stored meanwhile.
    let retention = Retention { raw: Keep::Days(keep_raw as u32), events: Keep::Days(keep_events as u32) };
    let (path, writes) = (db.path().to_owned(), ingest.prune_writes());
    let pruning = tokio::task::spawn_blocking(move || prune(&path, writes, end, &retention));
    let mut streamed = 1u64;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(300);
    while !pruning.is_finished() {
        assert!(std::time::Instant::now() < deadline, "pruning did not end within 300 s");
        sink.message("fleet/rd/telemetry", Kind::Telemetry, &bytes(&telemetry("rd", "b1", streamed)));
        streamed += 1;
        tokio::time::sleep(std::time::Duration::from_millis(2)).await;
    }
    let pruned = pruning.await.expect("task").expect("pruned");
    wait_until(std::time::Duration::from_secs(30), "the streamed samples stored", || stored() == streamed).await;
    assert!(streamed > 10, "the robot streamed while pruning ran: {streamed} samples");
    drop(sink);
    ingest.shutdown().await;
    let streamed = streamed as usize;
    let rows_before_horizon = |r: usize| (0..30 * 1440).filter(|&k| sample(r, k, start).t_ms < horizon).count();
    let expected: usize = (0..ROBOTS.len()).map(rows_before_horizon).sum();
    assert_eq!(pruned.telemetry as usize, expected, "every raw row older than {keep_raw} days: {pruned:?}");
    assert!(pruned.probes > 0 && pruned.events > 0, "{pruned:?}");
    assert!(pruned.transactions > 1, "pruned in small transactions: {pruned:?}");
    assert_eq!(db.telemetry_count().await.expect("count"), (written + streamed - expected) as i64);

    let after = every_report(&state, &ranges).await;
    for ((uri, s0, b0), (_, s1, b1)) in before.iter().zip(&after) {
        assert_eq!(s0, s1, "{uri}");
        assert_eq!(b0, b1, "{uri}: the report changed with pruning");
    }

    // The pruned stretch's series now comes from the minute rollups, and says so; its sums are
    // the raw rows' (each minute held one sample of ra).
    let rolled = call(&state, "GET", &series_uri, None, None).await.json();
    let (raw, rolled) = (raw_series.as_array().expect("points"), rolled.as_array().expect("points"));
    assert_eq!(raw.len(), rolled.len(), "one point a minute both ways");
    for (a, b) in raw.iter().zip(rolled) {
        assert_eq!(b["resolution_ms"], 60_000, "{b}");
        assert!(b["cpu_w"].is_null() && b["freq_khz"].is_null(), "what the rollups do not keep is unknown: {b}");
        for field in ["t_ms", "samples", "distance_m", "energy_j", "entropy_bits", "j_per_m"] {
            let (x, y) = (a[field].as_f64(), b[field].as_f64());
            let same = match (x, y) {
                (Some(x), Some(y)) => (x - y).abs() <= 1e-9 * x.abs().max(1.0),
                (None, None) => true,
                _ => false,
            };
            assert!(same, "{field}: raw {a} vs rollups {b}");
        }
    }
    // Across the horizon: rollup minutes, then the raw rows at the step asked.
    let across = format!("/api/v1/robots/ra/telemetry?from={}&to={}&step=30000", horizon - 600_000, horizon + 600_000);
    let across = call(&state, "GET", &across, None, None).await.json();
    let res: Vec<i64> = across.as_array().expect("points").iter().filter_map(|p| p["resolution_ms"].as_i64()).collect();
    assert!(res.contains(&60_000) && res.contains(&30_000), "{across}");

    // A robot's cache replaying a sample older than the horizon: not stored again, counted.
    let old = sample(0, 10, start);
    let replay = writer.write(&[Item::Telemetry(old)]).expect("written");
    assert!(replay.telemetry.is_empty() && replay.duplicates == 1, "{replay:?}");
    let again = every_report(&state, &ranges[..1]).await;
    assert_eq!(again[1].2, before[1].2, "the replay changed nothing");

    // Setting aside a range before the horizon would sum rollups from rows that are gone.
    let body = serde_json::json!({ "from_ms": horizon - DAY, "to_ms": horizon + DAY, "reason": "bad sensor" });
    let refused = call(&state, "POST", "/api/v1/robots/ra/set-aside", Some(&olivia), Some(&body.to_string())).await;
    assert_eq!(refused.status, 422, "{}", refused.body);
    assert_eq!(refused.fields(), ["from_ms"], "{}", refused.body);
    assert!(refused.body.contains("pruned"), "{}", refused.body);

    // Pruning again at the same time, on its own connection as `db prune` does, deletes nothing
    // more.
    let (path, writes) = (db.path().to_owned(), Writes::Own(db.write_gate().clone()));
    let twice = tokio::task::spawn_blocking(move || prune(&path, writes, end, &retention))
        .await
        .expect("task")
        .expect("pruned");
    assert_eq!((twice.telemetry, twice.probes, twice.events), (0, 0, 0), "{twice:?}");
    db.close().await;
}
