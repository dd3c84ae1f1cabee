//! The report equals the rows: random interleavings of duplicates, reordering, gaps, far jumps and
//! writer restarts, written by the real writer into a real SQLite file; for every robot the
//! report the server serves (`GET /api/v1/reports/energy`, operation and surveys together) has the
//! duration, energy and distance of the sums over its stored rows, under every grouping, and no
//! sample is stored twice.

mod common;

use proptest::prelude::*;
use proto::params::ControllerKind;
use proto::wire::{SCHEMA_VERSION, Telemetry};
use server::auth::Tokens;
use server::db::Db;
use server::db::report_read::Cut;
use server::ingest::{BatchWriter, Item, Stats};
use server::service::reports::GroupBy;
use std::collections::BTreeSet;
use std::sync::Arc;

/// A served report's groups of operation and of surveys, each as (key, duration s, energy J,
/// distance m).
async fn served(db: &Db, from: i64, to: i64, group: GroupBy) -> Vec<(String, f64, f64, f64)> {
    let state = common::state(db, Arc::new(Stats::new(server::clock::system())), Tokens::in_memory());
    let uri = format!("/api/v1/reports/energy?from={from}&to={to}&group_by={}", group.as_str());
    let answer = common::call(&state, "GET", &uri, None, None).await;
    assert_eq!(answer.status, 200, "{uri}: {}", answer.body);
    let body = answer.json();
    let groups = body["groups"].as_array().into_iter().chain(body["surveys"].as_array()).flatten();
    groups
        .map(|g| {
            let num = |k: &str| g[k].as_f64().unwrap_or_else(|| panic!("{k} of {g}"));
            (g["key"].as_str().unwrap_or_default().to_owned(), num("duration_s"), num("energy_j"), num("distance_m"))
        })
        .collect()
}

/// A runtime for one test on this thread.
fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime")
}

/// A new, migrated database `file` in `dir`.
async fn fresh_db(dir: &tempfile::TempDir, file: &str) -> Db {
    let url = format!("sqlite://{}?mode=rwc", dir.path().join(file).display());
    Db::open(&url).await.unwrap_or_else(|e| panic!("{url}: {e}"))
}

/// Start of the test's clock: a fixed Unix time, so minutes and hours fall where the case says.
const T0: i64 = 1_780_000_000_000;
const ROBOTS: [&str; 3] = ["truth-0", "truth-1", "truth-2"];

#[derive(Debug, Clone)]
enum Op {
    /// A sample: robot, boot, sequence number, time offset (ms), energy (J), distance (m).
    Sample { robot: usize, boot: usize, seq: u64, dt_ms: i64, energy_j: Option<f64>, distance_m: f64 },
    /// Write what is queued as one batch.
    Commit,
    /// Write what is queued, then drop the writer and the pool and open them again.
    Restart,
}

fn op() -> impl Strategy<Value = Op> {
    let seq = prop_oneof![8 => 0u64..40, 1 => 1_000_000u64..1_000_040];
    prop_oneof![
        12 => (0..ROBOTS.len(), 0usize..2, seq, 0i64..(3 * 3_600_000), proptest::option::weighted(0.8, 0.0f64..10.0), 0.0f64..2.0).prop_map(
            |(robot, boot, seq, dt_ms, energy_j, distance_m)| Op::Sample { robot, boot, seq, dt_ms, energy_j, distance_m }
        ),
        2 => Just(Op::Commit),
        1 => Just(Op::Restart),
    ]
}

fn sample(robot: usize, boot: usize, seq: u64, dt_ms: i64, energy_j: Option<f64>, distance_m: f64) -> Telemetry {
    Telemetry {
        schema: SCHEMA_VERSION,
        robot: ROBOTS[robot].into(),
        boot: format!("boot-{boot}"),
        seq,
        t_ms: T0 + dt_ms,
        period_ms: 1000,
        freq_khz: 960_000,
        speed_target_mps: 0.3,
        cpu_w: Some(1.2),
        motor_w: Some(1.9),
        base_w: Some(0.5),
        speed_mps: Some(0.3),
        throughput_mean: Some(1.0),
        // A sensor that did not measure is NULL, never 0: some samples lack these readings.
        throughput_min: (!seq.is_multiple_of(7)).then_some(if seq.is_multiple_of(3) { 0.9 } else { 1.0 }),
        entropy_bits: (!seq.is_multiple_of(11)).then_some(5.0 + (seq % 5) as f64 * 0.6),
        event_rate: Some(50_000.0),
        // Samples of several controllers and phases (a survey among them): every grouping, and
        // the split of surveys from operation, still sums exactly the rows.
        controller: if seq.is_multiple_of(4) { ControllerKind::Paper } else { ControllerKind::Frontier },
        phase: proto::wire::Phase::ALL[seq as usize % proto::wire::Phase::ALL.len()],
        energy_j,
        distance_m,
        energy_total_j: 0.0,
        distance_total_m: 0.0,
    }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

/// Ranges inside the history, whole minutes or not, read as two cumulative rows a series: each
/// robot's samples, energy and distance are those of its rows in the range (rounded out to whole
/// minutes), and the same by day (whole days from the day rollups, the edges as differences).
async fn ranges_match_rows(db: &Db, robots: &[&str]) -> Result<(), TestCaseError> {
    // Each series' newest sums are its last cumulative row's, to the last bit (a report up to now
    // reads them in place of that row).
    let differs = server::db::rollup::ROLLUP_COLUMNS.map(|c| format!("s.{c} IS NOT c.{c}")).join(" OR ");
    let (series, disagreeing): (i64, i64) = sqlx::query_as(sqlx::AssertSqlSafe(format!(
        "SELECT COUNT(*), COALESCE(SUM(c.series_id IS NULL OR {differs}), 0) FROM rollup_series s \
         LEFT JOIN rollup_cumulative c ON c.series_id = s.id AND c.minute = s.last_minute"
    )))
    .fetch_one(db.pool())
    .await
    .expect("series");
    prop_assert_eq!(disagreeing, 0, "of {} series, some newest sums are not their last row's", series);
    fleet_days_match_day_rollups(db).await?;
    day_weights_are_the_day_rollups(db).await?;
    // The last: days before and after the history, whole days among them.
    let ranges = [
        (0, 60_000),
        (59_999, 3_600_001),
        (1_234_567, 7_654_321),
        (3_600_000, 10_800_000),
        (90_000, 90_001),
        (-86_400_000 + 12_345, 6 * 86_400_000 + 777),
    ];
    for (a, b) in ranges {
        let (from, to) = (T0 + a, T0 + b);
        let (m0, m1) = (from.div_euclid(60_000) * 60_000, (to + 59_999).div_euclid(60_000) * 60_000);
        let parts = db.report_parts(from, to, false).await.expect("parts");
        let by_day = db.report_parts(from, to, true).await.expect("parts by day");
        let fleet = db.report_parts_cut(from, to, Cut::FleetDays).await.expect("parts by the fleet's days");
        let weights = fleet.weights.clone().unwrap_or_default();
        let (mut all_n, mut all_e, mut all_d) = (0i64, 0.0, 0.0);
        // In the order a report's groups and its "no baseline" names follow.
        for parts in [&parts, &by_day] {
            let order = |p: &server::db::queries::ReportPart| {
                (
                    p.robot.clone(),
                    p.app.clone(),
                    p.environment.clone(),
                    p.controller.as_str(),
                    p.phase.as_str(),
                    p.day.clone(),
                )
            };
            prop_assert!(
                parts.windows(2).all(|w| order(&w[0]) < order(&w[1])),
                "[{}, {}): parts out of order",
                from,
                to
            );
        }
        for &robot in robots {
            let rows = db.telemetry_of(robot).await.expect("rows");
            let inside = rows.iter().filter(|r| r.t_ms >= m0 && r.t_ms < m1);
            let (n, e, d) =
                inside.fold((0i64, 0.0, 0.0), |(n, e, d), r| (n + 1, e + r.energy_j.unwrap_or(0.0), d + r.distance_m));
            for (how, parts) in [("over the range", &parts), ("by day", &by_day)] {
                let of = parts.iter().filter(|p| *p.robot == *robot);
                let (pn, pe, pd) = of.fold((0i64, 0.0, 0.0), |(n, e, d), p| {
                    (n + p.sums.samples, e + p.sums.energy_j, d + p.sums.distance_m)
                });
                prop_assert_eq!(pn, n, "{} [{}, {}) {}: samples", robot, from, to, how);
                prop_assert!(
                    close(pe, e) && close(pd, d),
                    "{} [{}, {}) {}: {} J {} m vs rows {} J {} m",
                    robot,
                    from,
                    to,
                    how,
                    pe,
                    pd,
                    e,
                    d
                );
            }
            // What the robot's baseline weighs by the fleet's days: the distance of its rows
            // that measured energy.
            let measured: f64 =
                rows.iter().filter(|r| r.t_ms >= m0 && r.t_ms < m1 && r.energy_j.is_some()).map(|r| r.distance_m).sum();
            // Its series' weights of whole days, and its own parts of the edges.
            let of_days: f64 = weights
                .days
                .iter()
                .flat_map(|(_, rows)| rows)
                .filter(|r| *weights.series[r.series].robot == *robot)
                .map(|r| r.weights.energy_distance_m)
                .sum();
            let of_edges: f64 =
                fleet.sums.iter().filter(|p| *p.robot == *robot).map(|p| p.sums.energy_distance_m).sum();
            let weighs = of_days + of_edges;
            prop_assert!(
                close(weighs, measured),
                "{} [{}, {}): weighs {} m, rows {} m",
                robot,
                from,
                to,
                weighs,
                measured
            );
            (all_n, all_e, all_d) = (all_n + n, all_e + e, all_d + d);
        }
        // By the fleet's days, the sums are the whole fleet's rows.
        let (fn_, fe, fd) = fleet
            .sums
            .iter()
            .fold((0i64, 0.0, 0.0), |(n, e, d), p| (n + p.sums.samples, e + p.sums.energy_j, d + p.sums.distance_m));
        prop_assert_eq!(fn_, all_n, "[{}, {}) by the fleet's days: samples", from, to);
        prop_assert!(
            close(fe, all_e) && close(fd, all_d),
            "[{}, {}) by the fleet's days: {} J {} m vs rows {} J {} m",
            from,
            to,
            fe,
            fd,
            all_e,
            all_d
        );
        let keys = |parts: &[server::db::queries::ReportPart]| -> BTreeSet<[String; 5]> {
            parts
                .iter()
                .map(|p| {
                    [&*p.robot, &*p.app, &*p.environment, p.controller.as_str(), p.phase.as_str()].map(str::to_owned)
                })
                .collect()
        };
        prop_assert_eq!(keys(&parts), keys(&by_day), "[{}, {}): the same series either way", from, to);
    }
    Ok(())
}

/// The fleet's day sums are the day rollups summed across robots: counts exactly, reals to
/// rounding (another order of addition).
async fn fleet_days_match_day_rollups(db: &Db) -> Result<(), TestCaseError> {
    let columns = server::db::rollup::ROLLUP_COLUMNS;
    let key = "day || '/' || app || '/' || controller || '/' || phase || '/' || environment";
    let read = |sql: String| async move {
        let rows = sqlx::query(sqlx::AssertSqlSafe(sql)).fetch_all(db.pool()).await.expect("rows");
        rows.iter()
            .map(|r| {
                use sqlx::Row;
                let sums: Vec<f64> = (1..=columns.len()).map(|i| r.get::<f64, _>(i)).collect();
                (r.get::<String, _>(0), sums)
            })
            .collect::<Vec<_>>()
    };
    let cast = |c: &str| format!("CAST({c} AS REAL)");
    let fleet = read(format!("SELECT {key}, {} FROM rollup_fleet_day ORDER BY 1", columns.map(cast).join(", "))).await;
    let summed = read(format!(
        "SELECT {key}, {} FROM rollup_day GROUP BY day, app, controller, phase, environment ORDER BY 1",
        columns.map(|c| cast(&format!("SUM({c})"))).join(", ")
    ))
    .await;
    prop_assert_eq!(
        fleet.iter().map(|f| &f.0).collect::<Vec<_>>(),
        summed.iter().map(|f| &f.0).collect::<Vec<_>>(),
        "the fleet's days and activities are the day rollups'"
    );
    for ((key, f), (_, s)) in fleet.iter().zip(&summed) {
        let off = columns.iter().zip(f.iter().zip(s)).find(|(_, (a, b))| !close(**a, **b));
        prop_assert!(off.is_none(), "{}: the fleet's {:?} is not the robots' sum", key, off);
    }
    Ok(())
}

/// Each series' day weights are its day rollups' three sums, to the last bit (the same additions
/// in the same order), and there is a weights row for every day rollup and no other.
async fn day_weights_are_the_day_rollups(db: &Db) -> Result<(), TestCaseError> {
    let (rollups, weights, differing): (i64, i64, i64) = sqlx::query_as(
        "SELECT (SELECT COUNT(*) FROM rollup_day), (SELECT COUNT(*) FROM rollup_day_weights), \
         (SELECT COUNT(*) FROM rollup_day d JOIN rollup_series s ON s.robot_id = d.robot_id AND s.app = d.app \
          AND s.controller = d.controller AND s.phase = d.phase AND s.environment = d.environment \
          LEFT JOIN rollup_day_weights w ON w.series_id = s.id AND w.day = d.day \
          WHERE w.key IS NULL OR w.energy_distance_m IS NOT d.energy_distance_m \
          OR w.events_captured IS NOT d.events_captured OR w.events_distance_m IS NOT d.events_distance_m)",
    )
    .fetch_one(db.pool())
    .await
    .expect("weights");
    prop_assert_eq!((weights, differing), (rollups, 0), "day weights against {} day rollups", rollups);
    Ok(())
}

async fn check(ops: Vec<Op>) -> Result<(), TestCaseError> {
    let dir = tempfile::tempdir().expect("temp dir");
    let url = format!("sqlite://{}?mode=rwc", dir.path().join("truth.db").display());
    let mut db = Db::open(&url).await.expect("db");
    let mut writer = BatchWriter::new(&db).expect("writer");
    let mut batch = Vec::new();
    let mut keys = BTreeSet::new();
    for op in ops.into_iter().chain([Op::Commit]) {
        match op {
            Op::Sample { robot, boot, seq, dt_ms, energy_j, distance_m } => {
                keys.insert((robot, boot, seq));
                batch.push(Item::Telemetry(sample(robot, boot, seq, dt_ms, energy_j, distance_m)));
            }
            Op::Commit | Op::Restart => {
                let before = db.telemetry_count().await.expect("count");
                let committed = writer.write(&batch).expect("batch written");
                let after = db.telemetry_count().await.expect("count");
                prop_assert_eq!(committed.telemetry.len() as i64, after - before, "returned rows = new rows");
                prop_assert_eq!(committed.telemetry.len() as u64 + committed.duplicates, batch.len() as u64);
                batch.clear();
                if matches!(op, Op::Restart) {
                    drop(writer);
                    db.close().await;
                    db = Db::open(&url).await.expect("db reopens");
                    writer = BatchWriter::new(&db).expect("writer");
                }
            }
        }
    }
    prop_assert_eq!(db.telemetry_count().await.expect("count"), keys.len() as i64, "each sample stored once");
    let (from, to) = (T0 - 86_400_000, T0 + 86_400_000);
    let by_robot = served(&db, from, to, GroupBy::Robot).await;
    let (mut all_n, mut all_e, mut all_d) = (0i64, 0.0, 0.0);
    for robot in ROBOTS {
        let (n, e, d) = db.row_sums(robot).await.expect("sums");
        (all_n, all_e, all_d) = (all_n + n, all_e + e, all_d + d);
        // Operation and surveys of one robot: each sample lasts its period of one second.
        let of = by_robot.iter().filter(|g| g.0 == robot);
        let (gs, ge, gd) = of.fold((0.0, 0.0, 0.0), |(s, e, d), g| (s + g.1, e + g.2, d + g.3));
        prop_assert!(close(gs, n as f64), "{}: report {} s vs {} rows of 1 s; report {:?}", robot, gs, n, by_robot);
        prop_assert!(close(ge, e), "{}: report energy {} vs rows {}", robot, ge, e);
        prop_assert!(close(gd, d), "{}: report distance {} vs rows {}", robot, gd, d);
    }
    ranges_match_rows(&db, &ROBOTS).await?;
    for group in GroupBy::ALL {
        let rows = served(&db, from, to, group).await;
        let s: f64 = rows.iter().map(|g| g.1).sum();
        let e: f64 = rows.iter().map(|g| g.2).sum();
        let d: f64 = rows.iter().map(|g| g.3).sum();
        prop_assert!(close(s, all_n as f64), "{:?}: {} s vs {} rows", group, s, all_n);
        prop_assert!(close(e, all_e), "{:?}: energy {} vs rows {}", group, e, all_e);
        prop_assert!(close(d, all_d), "{:?}: distance {} vs rows {}", group, d, all_d);
    }
    db.close().await;
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn reports_equal_the_stored_rows(ops in proptest::collection::vec(op(), 1..120)) {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime");
        rt.block_on(check(ops))?;
    }
}

/// A set-aside of a robot's middle hour sums the cumulative rollups again from its minutes: the
/// ranges before, across and after it still equal the rows left.
#[test]
fn a_set_aside_leaves_every_range_equal_to_the_rows() {
    runtime().block_on(async {
        let dir = tempfile::tempdir().expect("temp dir");
        let db = fresh_db(&dir, "aside.db").await;
        let mut writer = BatchWriter::new(&db).expect("writer");
        // Three hours of each robot, one sample every 7 s, written an hour at a time, late ones last.
        let mut items: Vec<Item> = Vec::new();
        for (r, _) in ROBOTS.iter().enumerate() {
            for k in 0..(3 * 3600 / 7) {
                items.push(Item::Telemetry(sample(r, 0, k, k as i64 * 7000, Some(1.0 + k as f64 * 0.01), 0.25)));
            }
        }
        items.reverse();
        for chunk in items.chunks(400) {
            writer.write(chunk).expect("written");
        }
        ranges_match_rows(&db, &ROBOTS).await.expect("before the set-aside");
        let mut conn = server::db::writer::WriteConn::open(&db).expect("write connection");
        let tx = conn.transaction().expect("tx");
        let robot_id = tx.robot_id(ROBOTS[1]).expect("robot");
        let moved =
            tx.set_aside_range(robot_id, ROBOTS[1], (T0 + 3_600_000, T0 + 7_200_000), "test", T0).expect("aside");
        tx.commit().expect("commit");
        assert!(moved.telemetry > 500, "{moved:?}");
        ranges_match_rows(&db, &ROBOTS).await.expect("after the set-aside");
        db.close().await;
    });
}

/// A fleet with more series than one connection searches alone (the report's searches shared
/// with a second connection on the same snapshot): every range still equals the rows.
#[test]
fn a_report_searched_on_two_connections_equals_the_rows() {
    runtime().block_on(async {
        let dir = tempfile::tempdir().expect("temp dir");
        let db = fresh_db(&dir, "many.db").await;
        let mut writer = BatchWriter::new(&db).expect("writer");
        let names: Vec<String> = (0..40).map(|i| format!("many-{i:02}")).collect();
        // Three hours of each robot, one sample every 13 s, then one every 10 minutes for five
        // days (whole days, read on two connections by day): each robot in several series (its
        // samples' controllers, phases and scenes vary with their sequence numbers).
        let mut items: Vec<Item> = Vec::new();
        for (i, name) in names.iter().enumerate() {
            let dense = (0..3 * 3600 / 13).map(|k| k as i64 * 13_000);
            let sparse = (1..5 * 144).map(|k| 3 * 3_600_000 + k as i64 * 600_000);
            for (k, dt) in dense.chain(sparse).enumerate() {
                let mut s = sample(0, 0, k as u64 + i as u64, dt + i as i64 * 101, Some(1.5), 0.2);
                s.robot = name.clone();
                items.push(Item::Telemetry(s));
            }
        }
        for chunk in items.chunks(500) {
            writer.write(chunk).expect("written");
        }
        let series: i64 =
            sqlx::query_scalar("SELECT COUNT(*) FROM rollup_series").fetch_one(db.pool()).await.expect("series");
        assert!(
            series as usize * 2 >= server::db::cumulative::SHARED_SEARCHES,
            "{series} series: too few to share a report's searches"
        );
        let robots: Vec<&str> = names.iter().map(String::as_str).collect();
        ranges_match_rows(&db, &robots).await.expect("every range");
        db.close().await;
    });
}

/// A reading that swamps its series' sums (1e300 J, written by the writer itself: the ingest's
/// plausibility bounds refuse it on the wire) leaves a later range equal to its rows: the
/// difference of two such sums would be 0, so that range is read from the tiers.
#[test]
fn an_absurd_reading_does_not_swamp_later_ranges() {
    runtime().block_on(async {
        let dir = tempfile::tempdir().expect("temp dir");
        let db = fresh_db(&dir, "absurd.db").await;
        let mut writer = BatchWriter::new(&db).expect("writer");
        // One series: the same controller, phase and scene throughout.
        let one = |k: u64, energy: f64| {
            let mut s = sample(0, 0, k, k as i64 * 7000, Some(energy), 0.25);
            (s.controller, s.phase, s.entropy_bits) =
                (ControllerKind::Frontier, proto::wire::Phase::Converged, Some(6.5));
            Item::Telemetry(s)
        };
        let items: Vec<Item> = (0..200).map(|k| one(k, if k == 0 { 1e300 } else { 2.0 })).collect();
        writer.write(&items).expect("written");
        // Whole minutes, after the absurd one.
        let from = (T0 / 60_000 + 10) * 60_000;
        let to = from + 600_000;
        let parts = db.report_parts(from, to, false).await.expect("parts");
        let energy: f64 = parts.iter().map(|p| p.sums.energy_j).sum();
        let rows = db.telemetry_of(ROBOTS[0]).await.expect("rows");
        let by_hand: f64 = rows.iter().filter(|r| r.t_ms >= from && r.t_ms < to).filter_map(|r| r.energy_j).sum();
        assert!(by_hand > 100.0 && close(energy, by_hand), "report {energy} J, rows {by_hand} J: {parts:?}");
        db.close().await;
    });
}

/// The cases the issue reproduced, as fixed examples.
#[test]
fn reproduced_cases() {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime");
    let s = |seq, dt| Op::Sample { robot: 0, boot: 0, seq, dt_ms: dt, energy_j: Some(1.5), distance_m: 0.1 };
    // Out of order in separate batches.
    let mut ops = Vec::new();
    for (i, seq) in [10, 5, 3, 11, 2].into_iter().enumerate() {
        ops.push(s(seq, i as i64 * 1000));
        ops.push(Op::Commit);
    }
    rt.block_on(check(ops)).expect("reordered");
    // A gap open at a restart, filled after it.
    let mut ops: Vec<Op> = (0..5).map(|i| s(i, i as i64 * 1000)).collect();
    ops.extend([s(8, 8000), Op::Restart, s(5, 5000), s(6, 6000), s(7, 7000), Op::Commit, s(8, 8000)]);
    rt.block_on(check(ops)).expect("gap across a restart");
    // A far jump, then the numbers below it.
    let ops = vec![s(0, 0), s(1_000_001, 1000), Op::Commit, s(1, 2000), s(2, 3000), Op::Commit, s(1_000_001, 4000)];
    rt.block_on(check(ops)).expect("far jump");
}

/// A sensor dropout arrives as `null`, is stored as NULL, and neither a report nor the environment
/// bin treats it as 0: no energy, no lost events, no "low" environment.
#[test]
fn a_dropout_is_unknown_not_zero() {
    runtime().block_on(async {
        let dir = tempfile::tempdir().expect("temp dir");
        let db = fresh_db(&dir, "drop.db").await;
        let mut writer = BatchWriter::new(&db).expect("writer");
        let measured = sample(0, 0, 1, 0, Some(2.0), 0.5);
        let mut dropped = sample(0, 0, 2, 1000, None, 0.5);
        (dropped.entropy_bits, dropped.throughput_mean, dropped.throughput_min) = (None, None, None);
        let mut text = serde_json::to_value(&dropped).expect("json");
        assert!(text["entropy_bits"].is_null() && text["energy_j"].is_null(), "null on the wire: {text}");
        text["robot"] = ROBOTS[0].into();
        let decoded: Telemetry = proto::wire::decode(text.to_string().as_bytes()).expect("decodes");
        writer.write(&[Item::Telemetry(measured.clone()), Item::Telemetry(decoded)]).expect("written");
        let rows = db.telemetry_of(ROBOTS[0]).await.expect("rows");
        assert_eq!((rows[1].entropy_bits, rows[1].throughput_min, rows[1].energy_j), (None, None, None), "{rows:?}");
        let (from, to) = (T0 - 3_600_000, T0 + 3_600_000);
        let parts = db.report_parts(from, to, true).await.expect("report");
        let parts: Vec<_> = parts.iter().collect();
        let g = server::analysis::report_group(ROBOTS[0], &parts, &Default::default());
        assert_eq!(g.j_per_m, Some(2.0 / 0.5), "J/m over the distance whose energy was measured: {g:?}");
        assert_eq!(g.mean_throughput, Some(1.0), "the dropout is not a throughput of 0: {g:?}");
        assert_eq!(g.time_below_throughput_s, 0.0, "nor a period that lost events: {g:?}");
        assert_eq!(g.distance_m, 1.0, "distance is still all of it");
        let env = served(&db, from, to, GroupBy::Environment).await;
        // Each period is in its own scene: 5.6 bits measured is low; the dropout measured none,
        // so its scene is unknown (a 0 would have made it low), with its distance and no energy.
        let groups: Vec<(&str, f64, f64)> = env.iter().map(|r| (r.0.as_str(), r.2, r.3)).collect();
        assert_eq!(groups, [("low", 2.0, 0.5), ("unknown", 0.0, 0.5)], "{env:?}");
        let mut all_dropped = sample(1, 0, 1, 0, None, 0.5);
        all_dropped.entropy_bits = None;
        writer.write(&[Item::Telemetry(all_dropped)]).expect("written");
        let env = served(&db, from, to, GroupBy::Environment).await;
        let groups: Vec<(&str, f64)> = env.iter().map(|r| (r.0.as_str(), r.3)).collect();
        assert_eq!(groups, [("low", 0.5), ("unknown", 1.0)], "no entropy measured: unknown, not low: {env:?}");
        db.close().await;
    });
}
