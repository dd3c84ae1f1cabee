//! `fleet-server bench ingest`: N simulated publishers over loopback Zenoh into a server with a fresh
//! database, beside a raw SQLite ceiling measured in the same run.

use crate::bus::Bus;
use crate::db::Db;
use crate::db::rollup::{Inserted, ROLLUP_COLUMNS, Rollup, RollupKey, RollupValue, hours_of};
use crate::ingest::{Ingest, IngestOptions};
use proto::clock::now_ms;
use proto::wire::{self, SCHEMA_VERSION, Telemetry};
use proto::zenoh_options::ZenohOptions;
use serde::Serialize;
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;
use zenoh_ext::{AdvancedPublisherBuilderExt, CacheConfig, MissDetectionConfig};

/// What to run.
#[derive(Debug, Clone)]
pub struct IngestBench {
    pub robots: usize,
    pub rate_hz: f64,
    pub seconds: f64,
    /// Zenoh sessions the publishers are spread over.
    pub publisher_sessions: usize,
    /// Plain publishers instead of the agents' advanced ones (no cache, no miss detection).
    pub plain: bool,
}

/// Latency quantiles, publish to committed.
#[derive(Debug, Clone, Serialize)]
pub struct LatencyMs {
    pub p50: Option<f64>,
    pub p99: Option<f64>,
}

/// The figures.
#[derive(Debug, Clone, Serialize)]
pub struct IngestReport {
    pub robots: usize,
    pub rate_hz: f64,
    pub seconds: f64,
    pub published: u64,
    pub stored: u64,
    pub lost: u64,
    pub duplicates: u64,
    pub samples_per_s: f64,
    pub latency_ms: LatencyMs,
    /// Publish to arrival at the server, before the queue and the writer.
    pub arrival_ms: LatencyMs,
    pub raw_sqlite_rows_per_s: f64,
    pub ratio_to_raw: f64,
    pub backpressure: u64,
    pub batches: u64,
}

/// A bench failure.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("bench: {0}")]
    Setup(String),
}

fn err(e: impl std::fmt::Display) -> BenchError {
    BenchError::Setup(e.to_string())
}

fn sample(robot: &str, seq: u64, period_ms: u32) -> Telemetry {
    Telemetry {
        schema: SCHEMA_VERSION,
        robot: robot.to_owned(),
        boot: "bench".into(),
        seq,
        t_ms: now_ms(),
        period_ms,
        freq_khz: 1_267_200,
        speed_target_mps: 0.5,
        cpu_w: Some(1.7),
        motor_w: Some(2.5),
        base_w: Some(0.5),
        speed_mps: Some(0.49),
        throughput_mean: Some(1.0),
        throughput_min: Some(1.0),
        entropy_bits: Some(6.54),
        event_rate: Some(84_000.0),
        controller: "frontier".into(),
        phase: proto::wire::Phase::Converged,
        energy_j: Some(0.47),
        distance_m: 0.049,
        energy_total_j: seq as f64 * 0.47,
        distance_total_m: seq as f64 * 0.049,
    }
}

enum Publisher {
    Plain(zenoh::pubsub::Publisher<'static>),
    Advanced(zenoh_ext::AdvancedPublisher<'static>),
}

impl Publisher {
    async fn put(&self, bytes: Vec<u8>) -> zenoh::Result<()> {
        match self {
            Publisher::Plain(p) => p.put(bytes).await,
            Publisher::Advanced(p) => p.put(bytes).await,
        }
    }
}

fn free_port() -> Result<u16, BenchError> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0").map_err(err)?.local_addr().map_err(err)?.port())
}

/// Runs the bench in `dir` (a fresh database is created there).
pub async fn run(cfg: &IngestBench, dir: &Path) -> Result<IngestReport, BenchError> {
    let url = format!("sqlite://{}?mode=rwc", dir.join("bench.db").display());
    let db = Db::open(&url).await.map_err(err)?;
    let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
    let mut server =
        Bus::open(&ZenohOptions { listen: vec![endpoint.clone()], ..ZenohOptions::default() }).await.map_err(err)?;
    let (ingest, sink) = Ingest::start(db.clone(), IngestOptions::default()).await.map_err(err)?;
    server.subscribe(sink).await.map_err(err)?;
    let stats = ingest.stats();

    let published = Arc::new(AtomicU64::new(0));
    let sessions = cfg.publisher_sessions.clamp(1, cfg.robots.max(1));
    let period = Duration::from_secs_f64(1.0 / cfg.rate_hz.max(0.001));
    let ticks = (cfg.seconds * cfg.rate_hz).round().max(1.0) as u64;
    let period_ms = period.as_millis().max(1) as u32;
    let mut groups = Vec::new();
    for s in 0..sessions {
        let client =
            ZenohOptions { connect: vec![endpoint.clone()], ..ZenohOptions::default() }.open().await.map_err(err)?;
        let mine: Vec<String> = (0..cfg.robots).filter(|i| i % sessions == s).map(|i| format!("bench-{i}")).collect();
        let mut pubs = Vec::new();
        for robot in &mine {
            let builder =
                client.declare_publisher(wire::key(robot, "telemetry")).congestion_control(CongestionControl::Block);
            let p = if cfg.plain {
                Publisher::Plain(builder.await.map_err(err)?)
            } else {
                Publisher::Advanced(
                    builder
                        .cache(CacheConfig::default().max_samples(10))
                        .sample_miss_detection(MissDetectionConfig::default())
                        .publisher_detection()
                        .await
                        .map_err(err)?,
                )
            };
            pubs.push((robot.clone(), p));
        }
        groups.push((client, pubs));
    }
    // Warm-up: every robot publishes its first sample and the server has stored them all, so that
    // joining (discovery, the history queries to each new robot's cache) is not measured as load.
    for (_, pubs) in &groups {
        for (robot, p) in pubs {
            p.put(wire::encode(&sample(robot, 0, period_ms))).await.map_err(err)?;
        }
    }
    let warm = Instant::now();
    while stats.stored.load(Ordering::Relaxed) < cfg.robots as u64 {
        if warm.elapsed() > Duration::from_secs(120) {
            return Err(BenchError::Setup(format!(
                "warm-up: {} of {} robots stored after 120 s",
                stats.stored.load(Ordering::Relaxed),
                cfg.robots
            )));
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let warm_up = warm.elapsed();
    stats.reset_latency();
    let stored_before = stats.stored.load(Ordering::Relaxed);
    let mut tasks = Vec::new();
    for (client, pubs) in groups {
        let published = published.clone();
        tasks.push(tokio::spawn(async move {
            // Robots are not synchronised: each slot of the period publishes its share of them.
            let slots = (period.as_millis() as usize / 5).clamp(1, pubs.len().max(1));
            let mut interval = tokio::time::interval(period / slots as u32);
            interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
            for seq in 1..=ticks {
                for slot in 0..slots {
                    interval.tick().await;
                    for (robot, p) in pubs.iter().skip(slot).step_by(slots) {
                        if p.put(wire::encode(&sample(robot, seq, period_ms))).await.is_ok() {
                            published.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
            }
            drop(pubs);
            client
        }));
    }
    let started = Instant::now();
    let mut clients = Vec::new();
    for t in tasks {
        clients.push(t.await.map_err(err)?);
    }
    let publishing = started.elapsed();
    let total = published.load(Ordering::Relaxed);
    let stored = || stats.stored.load(Ordering::Relaxed) - stored_before;
    // Wait for the queue to drain (bounded).
    let deadline = Instant::now() + Duration::from_secs(60);
    while stored() < total && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let elapsed = started.elapsed();
    let snap = stats.snapshot();
    let stored_n = stored();
    for c in clients {
        let _ = c.close().await;
    }
    server.close().await;
    ingest.shutdown().await;
    db.close().await;
    tracing::info!(warm_up_s = warm_up.as_secs_f64(), publishing_s = publishing.as_secs_f64(), "bench phases");

    let rows = total.max(1) as usize;
    let raw = raw_ceiling(&dir.join("raw.db"), rows.min(2_000_000), cfg.robots.max(1)).map_err(err)?;
    let samples_per_s = stored_n as f64 / elapsed.as_secs_f64().max(1e-9);
    Ok(IngestReport {
        robots: cfg.robots,
        rate_hz: cfg.rate_hz,
        seconds: cfg.seconds,
        published: total,
        stored: stored_n,
        lost: total.saturating_sub(stored_n),
        duplicates: snap.duplicates,
        samples_per_s,
        latency_ms: LatencyMs { p50: snap.latency_ms_p50, p99: snap.latency_ms_p99 },
        arrival_ms: LatencyMs { p50: snap.arrival_ms_p50, p99: snap.arrival_ms_p99 },
        raw_sqlite_rows_per_s: raw,
        ratio_to_raw: samples_per_s / raw,
        backpressure: snap.backpressure,
        batches: snap.batches,
    })
}

/// The same schema and rows, inserted straight into SQLite (rusqlite, prepared statement, WAL,
/// synchronous=NORMAL, 20,000 rows per transaction sorted by key as the ingest sorts them): the
/// ceiling.
fn raw_ceiling(path: &Path, rows: usize, robots: usize) -> Result<f64, rusqlite::Error> {
    let _ = std::fs::remove_file(path);
    let mut conn = rusqlite::Connection::open(path)?;
    conn.pragma_update(None, "journal_mode", "WAL")?;
    conn.pragma_update(None, "synchronous", "NORMAL")?;
    let schema = include_str!("../../migrations/0001_fleet.sql");
    conn.execute_batch(schema)?;
    let start = Instant::now();
    let mut done = 0;
    while done < rows {
        let tx = conn.transaction()?;
        {
            let mut st = tx.prepare(
                "INSERT OR IGNORE INTO telemetry VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            )?;
            // The same order the ingest writes in: each transaction sorted by key.
            let end = (done + 20_000).min(rows);
            let mut keys: Vec<(i64, i64)> = (done..end).map(|i| ((i % robots) as i64, (i / robots) as i64)).collect();
            keys.sort_unstable();
            for (robot, seq) in keys {
                st.execute(rusqlite::params![
                    robot,
                    1,
                    seq,
                    seq * 100,
                    100,
                    1_267_200,
                    0.5,
                    1.7,
                    2.5,
                    0.5,
                    0.49,
                    1.0,
                    1.0,
                    6.54,
                    84_000.0,
                    "frontier",
                    "converged",
                    0.47,
                    0.049,
                    0.47,
                    0.049
                ])?;
            }
        }
        tx.commit()?;
        done = (done + 20_000).min(rows);
    }
    Ok(rows as f64 / start.elapsed().as_secs_f64())
}

/// `bench api`: what to generate and measure.
#[derive(Debug, Clone)]
pub struct ApiBench {
    pub rows: usize,
    pub robots: usize,
    pub requests: usize,
}

/// Latency of one route.
#[derive(Debug, Clone, Serialize)]
pub struct RouteLatency {
    pub route: String,
    pub requests: usize,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

/// The API bench's figures.
#[derive(Debug, Clone, Serialize)]
pub struct ApiReport {
    pub telemetry_rows: usize,
    pub robots: usize,
    pub generate_s: f64,
    pub routes: Vec<RouteLatency>,
}

/// Generates `rows` telemetry rows (1 Hz per robot, ending now) with their rollups in a fresh
/// database in `dir`, serves it, and times real HTTP requests.
pub async fn api(cfg: &ApiBench, dir: &Path) -> Result<ApiReport, BenchError> {
    let path = dir.join("api.db");
    let url = format!("sqlite://{}?mode=rwc", path.display());
    // The schema comes from the migrations, applied by the server's own code.
    Db::open(&url).await.map_err(err)?.close().await;
    let started = Instant::now();
    let per_robot = cfg.rows.div_ceil(cfg.robots.max(1)) as i64;
    let end_ms = now_ms() - now_ms() % 1000;
    let start_ms = end_ms - per_robot * 1000;
    {
        let mut conn = rusqlite::Connection::open(&path).map_err(err)?;
        conn.pragma_update(None, "journal_mode", "WAL").map_err(err)?;
        conn.pragma_update(None, "synchronous", "NORMAL").map_err(err)?;
        let info = |name: &str| {
            let grid = agent::plant::sim::Profile::tx2().grid;
            let params = proto::params::ControlParams::defaults(&grid, proto::params::ControllerKind::Frontier);
            serde_json::json!({
                "schema": SCHEMA_VERSION, "robot": name, "boot": "bench", "t_ms": end_ms, "agent_version": "bench",
                "plant": "sim", "profile": "tx2", "app": "corners",
                "freqs_khz": grid.freqs.iter().map(|f| f.0).collect::<Vec<_>>(),
                "speeds_mps": grid.speeds.iter().map(|s| s.0).collect::<Vec<_>>(),
                "telemetry_period_ms": 1000,
                "config": serde_json::to_value(proto::wire::ConfigWire::from_params(&params, &grid)).unwrap_or_default(),
            })
            .to_string()
        };
        let tx = conn.transaction().map_err(err)?;
        for r in 0..cfg.robots {
            let name = format!("bench-{r}");
            tx.execute(
                "INSERT INTO robots (id, name, online, last_seen_ms, info_json, app, profile) VALUES (?, ?, 1, ?, ?, 'corners', 'tx2')",
                rusqlite::params![r as i64 + 1, name, end_ms, info(&name)],
            )
            .map_err(err)?;
            tx.execute(
                "INSERT INTO boots (id, robot_id, boot, first_ms) VALUES (?, ?, 'bench', ?)",
                rusqlite::params![r as i64 + 1, r as i64 + 1, start_ms],
            )
            .map_err(err)?;
        }
        tx.commit().map_err(err)?;
        // Time-major, as a fleet produces it: every robot's sample of second s, then s + 1. The
        // rollups are summed with the ingest's own formula (`Rollup::add`) from the rows written.
        let mut minutes: HashMap<RollupKey, Rollup> = HashMap::new();
        let mut s = 0i64;
        while s < per_robot {
            let tx = conn.transaction().map_err(err)?;
            {
                let mut st = tx
                    .prepare("INSERT INTO telemetry VALUES (?, ?, ?, ?, 1000, 1267200, 0.5, ?, 2.5, 0.5, 0.49, 1.0, 1.0, ?, 84000.0, 'frontier', 'converged', ?, 0.49, ?, ?)")
                    .map_err(err)?;
                for _ in 0..(20_000 / cfg.robots.max(1)).max(1) {
                    if s >= per_robot {
                        break;
                    }
                    for r in 0..cfg.robots as i64 {
                        let e = 4.0 + (s % 17) as f64 * 0.1;
                        let row = Inserted {
                            robot_id: r + 1,
                            boot_id: r + 1,
                            seq: s,
                            t_ms: start_ms + s * 1000,
                            period_ms: 1000,
                            energy_j: Some(e),
                            distance_m: 0.49,
                            throughput_mean: Some(1.0),
                            throughput_min: Some(1.0),
                            entropy_bits: Some(5.5 + (s % 400) as f64 * 0.005),
                        };
                        st.execute(rusqlite::params![
                            row.robot_id,
                            row.boot_id,
                            row.seq,
                            row.t_ms,
                            1.5 + (s % 7) as f64 * 0.1,
                            row.entropy_bits,
                            row.energy_j,
                            e * s as f64,
                            0.49 * s as f64
                        ])
                        .map_err(err)?;
                        minutes
                            .entry((row.t_ms.div_euclid(60_000), row.robot_id, "corners".into()))
                            .or_default()
                            .add(&row);
                    }
                    s += 1;
                }
            }
            tx.commit().map_err(err)?;
        }
        let hours = hours_of(&minutes);
        let tx = conn.transaction().map_err(err)?;
        for (table, key, rows) in [("rollup_minute", "minute", &minutes), ("rollup_hour", "hour", &hours)] {
            let marks = vec!["?"; ROLLUP_COLUMNS.len() + 3].join(", ");
            let sql =
                format!("INSERT INTO {table} ({key}, robot_id, app, {}) VALUES ({marks})", ROLLUP_COLUMNS.join(", "));
            let mut st = tx.prepare(&sql).map_err(err)?;
            for ((k, robot, app), r) in rows {
                let mut values: Vec<rusqlite::types::Value> = vec![(*k).into(), (*robot).into(), app.clone().into()];
                values.extend(r.binds().map(|v| match v {
                    RollupValue::Int(i) => rusqlite::types::Value::from(i),
                    RollupValue::Real(x) => rusqlite::types::Value::from(x),
                }));
                st.execute(rusqlite::params_from_iter(values)).map_err(err)?;
            }
        }
        tx.commit().map_err(err)?;
    }
    let generate_s = started.elapsed().as_secs_f64();

    let zenoh = ZenohOptions { listen: vec![format!("tcp/127.0.0.1:{}", free_port()?)], ..ZenohOptions::default() };
    let opts = crate::serve::ServeOptions {
        db_url: url,
        http: "127.0.0.1:0".parse().map_err(err)?,
        zenoh,
        ingest: IngestOptions::default(),
        tokens: Arc::new(crate::auth::Tokens::in_memory()),
        public_read: true,
    };
    let running = crate::serve::start(&opts).await.map_err(err)?;
    let addr = running.http_addr;
    let hour_from = end_ms - 3_600_000;
    let day_from = end_ms - 86_400_000;
    type PathOf = Box<dyn Fn(usize) -> String + Send>;
    let routes: Vec<(String, PathOf)> = vec![
        (
            "GET /api/v1/robots/{id}/telemetry (one hour)".into(),
            Box::new(move |i| format!("/api/v1/robots/bench-{}/telemetry?from={hour_from}&to={end_ms}", i % 7)),
        ),
        (
            "GET /api/v1/reports/energy (one day, by robot)".into(),
            Box::new(move |_| format!("/api/v1/reports/energy?from={day_from}&to={end_ms}&group_by=robot")),
        ),
        (
            "GET /api/v1/reports/energy (one day, by environment)".into(),
            Box::new(move |_| format!("/api/v1/reports/energy?from={day_from}&to={end_ms}&group_by=environment")),
        ),
    ];
    let mut out = Vec::new();
    for (name, path) in routes {
        let mut ms = Vec::with_capacity(cfg.requests);
        for i in 0..cfg.requests {
            let p = path(i);
            let t = Instant::now();
            let status = tokio::task::spawn_blocking(move || http_status(addr, &p)).await.map_err(err)?.map_err(err)?;
            if status != 200 {
                return Err(BenchError::Setup(format!("{name}: status {status}")));
            }
            ms.push(t.elapsed().as_secs_f64() * 1000.0);
        }
        ms.sort_by(f64::total_cmp);
        let q = |x: f64| ms[((ms.len() - 1) as f64 * x).round() as usize];
        out.push(RouteLatency { route: name, requests: ms.len(), p50_ms: q(0.5), p99_ms: q(0.99), max_ms: q(1.0) });
    }
    running.stop().await;
    Ok(ApiReport { telemetry_rows: per_robot as usize * cfg.robots, robots: cfg.robots, generate_s, routes: out })
}

fn http_status(addr: std::net::SocketAddr, path: &str) -> std::io::Result<u16> {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr)?;
    write!(s, "GET {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n")?;
    let mut body = Vec::new();
    s.read_to_end(&mut body)?;
    let text = String::from_utf8_lossy(&body);
    Ok(text.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or(0))
}
