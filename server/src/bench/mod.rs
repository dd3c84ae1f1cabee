//! `fleet-server bench ingest`: N simulated publishers over loopback Zenoh into a server with a fresh
//! database, beside a raw SQLite ceiling measured in the same run; `api` is the API bench.

pub mod api;
mod fleet_pki;

pub use api::{ApiBench, ApiReport, RouteLatency, api};

use crate::bus::Bus;
use crate::bus::load::LoadSession;
use crate::db::Db;
use crate::ingest::{BatchWriter, Ingest, IngestOptions, Item};
use proto::clock::now_ms;
use proto::wire::{self, SCHEMA_VERSION, Telemetry};
use serde::Serialize;
use session::ZenohOptions;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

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
    /// The robots' Zenoh mode (`None`: peer, the agents' default).
    pub mode: Option<session::ZenohMode>,
    /// The server's Zenoh mode (`None`: router, `serve`'s default).
    pub server_mode: Option<session::ZenohMode>,
    /// Mutual TLS with the fleet's PKI and access control, as `serve --zenoh-config` runs it:
    /// `Some("tls")` over TCP, `Some("quic")` over QUIC; `None` is plain TCP.
    pub secure: Option<&'static str>,
    /// Raw telemetry rows of a 30-day history older than the retention (ending 15 days ago),
    /// written first and pruned while the robots publish (0: none).
    pub prune_rows: usize,
    /// Whether that history is pruned (`false`: the same ingest beside it, unpruned).
    pub prune: bool,
    /// Site routers the publishing sessions connect through, in turn (0: straight to the
    /// server). Only with `secure`: a site is the PKI's.
    pub routers: usize,
    /// The `fleet-server` the routers run as processes of their own (needed with `routers`).
    pub router_exe: Option<std::path::PathBuf>,
    /// Robots the server has never heard of, as a fleet's first start (`false`: robots already in
    /// its database, as after the server's restart, so that their keys are declared as it
    /// subscribes).
    pub new_fleet: bool,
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
    pub plain: bool,
    /// The robots' Zenoh mode.
    pub mode: String,
    /// The server's Zenoh mode.
    pub server_mode: String,
    /// `tls` or `quic` (mutual TLS, access control), or `tcp`.
    pub transport: String,
    /// Site routers between the robots and the server.
    pub routers: usize,
    /// Whether the server had never heard of the robots (their keys declared at their first
    /// samples) or knew them (declared as it subscribed).
    pub new_fleet: bool,
    /// Robots' keys the server had declared when the queue drained.
    pub declared_keys: usize,
    /// Seconds the server took to declare the keys of the robots it knew, before they connected
    /// (0 for a new fleet).
    pub declare_s: f64,
    /// CPU seconds over the run: this process (the server and the simulated robots), and each
    /// router process.
    pub cpu_s: f64,
    pub router_cpu_s: Vec<f64>,
    pub published: u64,
    /// Telemetry messages the server's subscriber handed to the ingest.
    pub received: u64,
    pub stored: u64,
    /// Published and never stored: must be 0.
    pub lost: u64,
    pub duplicates: u64,
    /// Stored over the time from the first publish to the last commit.
    pub samples_per_s: f64,
    /// Publishing took this much longer than offered (the publishers were slowed).
    pub late_s: f64,
    pub latency_ms: LatencyMs,
    /// Publish to arrival at the server, before the queue and the writer.
    pub arrival_ms: LatencyMs,
    /// Times the server's queue was full and a Zenoh thread waited for the writer.
    pub backpressure: u64,
    /// Publishes that blocked longer than 10 ms (congestion control slowing a robot down).
    pub publisher_blocked: u64,
    /// Times a publishing session lost its transport to the server: must be 0.
    pub transport_closed: u64,
    /// What pruning deleted beside the ingest (with `prune_rows`), and whether it ended before
    /// the robots stopped publishing.
    pub pruned: Option<crate::db::retention::Pruned>,
    pub pruned_while_publishing: Option<bool>,
    pub batches: u64,
    /// The writer alone (rows and rollups, the ingest's code on a fresh file, no network), rows/s.
    pub writer_rows_per_s: f64,
    /// Raw SQLite on the same schema (telemetry rows only), rows/s.
    pub raw_sqlite_rows_per_s: f64,
    pub writer_ratio_to_raw: f64,
    pub ratio_to_raw: f64,
}

impl IngestReport {
    /// Whether the run lost a sample or a transport (the bench then exits non-zero).
    pub fn failed(&self) -> bool {
        self.lost > 0 || self.transport_closed > 0
    }
}

/// A bench failure.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("bench: {0}")]
    Setup(String),
}

pub(crate) fn err(e: impl std::fmt::Display) -> BenchError {
    BenchError::Setup(e.to_string())
}

fn sample(robot: &str, seq: u64, period_ms: u32, t_ms: i64) -> Telemetry {
    Telemetry {
        schema: SCHEMA_VERSION,
        robot: robot.to_owned(),
        boot: "bench".into(),
        seq,
        t_ms,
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
        controller: proto::params::ControllerKind::Frontier,
        phase: proto::wire::Phase::Converged,
        energy_j: Some(0.47),
        distance_m: 0.049,
        energy_total_j: seq as f64 * 0.47,
        distance_total_m: seq as f64 * 0.049,
    }
}

/// Rows per transaction of the two ceilings (the same for both, so they compare).
const CEILING_BATCH: usize = 20_000;

/// The writer's own ceiling: `rows` samples of `robots` robots, time-major as a fleet sends them,
/// through [`BatchWriter`] (rows and rollups) on a fresh file in batches of [`CEILING_BATCH`].
async fn writer_ceiling(path: &Path, rows: usize, robots: usize) -> Result<f64, BenchError> {
    let db = Db::open(&format!("sqlite://{}?mode=rwc", path.display())).await.map_err(err)?;
    let mut writer = BatchWriter::new(&db).map_err(err)?;
    let names: Vec<String> = (0..robots).map(|i| format!("bench-{i}")).collect();
    let t0 = now_ms();
    let items: Vec<Item> = (0..rows)
        .map(|i| Item::Telemetry(sample(&names[i % robots], (i / robots) as u64, 100, t0 + (i / robots) as i64 * 100)))
        .collect();
    // Ids and boots first, as in a running server, so the figure is the steady state.
    writer.write(&items[..robots.min(items.len())]).map_err(err)?;
    let start = Instant::now();
    for chunk in items[robots.min(items.len())..].chunks(CEILING_BATCH) {
        writer.write(chunk).map_err(err)?;
    }
    let rate = rows.saturating_sub(robots) as f64 / start.elapsed().as_secs_f64().max(1e-9);
    db.close().await;
    Ok(rate)
}

/// Runs the bench in `dir` (fresh databases are created there).
pub async fn run(cfg: &IngestBench, dir: &Path) -> Result<IngestReport, BenchError> {
    let ticks = (cfg.seconds * cfg.rate_hz).round().max(1.0) as u64;
    let offered = ticks as usize * cfg.robots;
    let ceiling_rows = offered.clamp(cfg.robots + CEILING_BATCH, 1_000_000);
    let raw = {
        let (path, robots) = (dir.join("raw.db"), cfg.robots.max(1));
        tokio::task::spawn_blocking(move || crate::db::bench::raw_ceiling(&path, ceiling_rows, robots))
            .await
            .map_err(err)?
            .map_err(err)?
    };
    let writer_rate = writer_ceiling(&dir.join("writer.db"), ceiling_rows, cfg.robots.max(1)).await?;

    let url = format!("sqlite://{}?mode=rwc", dir.join("bench.db").display());
    let db = Db::open(&url).await.map_err(err)?;
    if cfg.prune_rows > 0 {
        // Thirty days of history, all older than the fourteen days kept.
        let days = 30;
        let period_ms = (days * 86_400_000 * cfg.robots as i64 / cfg.prune_rows as i64).max(10);
        let end_ms = now_ms() - 15 * 86_400_000;
        let old = crate::db::bench::GeneratedFleet { robots: cfg.robots, period_ms, days, raw_days: days, end_ms };
        let path = db.path().to_owned();
        tokio::task::spawn_blocking(move || old.write(&path, |name| api::info_json(name, end_ms)))
            .await
            .map_err(err)?
            .map_err(err)?;
    }
    let sessions = cfg.publisher_sessions.clamp(1, cfg.robots.max(1));
    let fleet = match (cfg.secure, cfg.routers) {
        (Some(protocol), routers) => {
            Some(fleet_pki::make(dir, sessions, protocol, routers, cfg.router_exe.as_deref()).await?)
        }
        (None, 0) => None,
        (None, _) => return Err(BenchError::Setup("site routers need --tls or --quic (a site is the PKI's)".into())),
    };
    let (server_opts, load_files) = match &fleet {
        Some(f) => (f.server.clone(), f.sessions.clone()),
        None => {
            let opts = ZenohOptions { listen: vec!["tcp/127.0.0.1:0".into()], ..ZenohOptions::default() };
            (opts, vec![(None, None); sessions])
        }
    };
    let mut server = Bus::open(&ZenohOptions { mode: cfg.server_mode, ..server_opts }).await.map_err(err)?;
    let endpoint = server.locators().await.into_iter().next().ok_or_else(|| err("the server listens nowhere"))?;
    // Each simulated robot is held to ten times its own rate, as `serve` holds an agent.
    let quota = crate::ingest::quota::Quota {
        messages_per_s: 10.0 * cfg.rate_hz.max(1.0),
        bytes_per_s: 10.0 * cfg.rate_hz.max(1.0) * 4096.0,
        ..Default::default()
    };
    let (ingest, sink) =
        Ingest::start(db.clone(), IngestOptions { quota, ..IngestOptions::default() }).await.map_err(err)?;
    // A fleet the server knows (`serve` reads it from the database as it starts) has its keys
    // declared before the robots are back: the declarations (each scans Zenoh's tables, paced)
    // are part of the server's start, not of the load. A new fleet's are declared at the robots'
    // first samples.
    let declaring = Instant::now();
    if !cfg.new_fleet {
        let (path, robots, seen_ms) = (db.path().to_owned(), cfg.robots, now_ms());
        tokio::task::spawn_blocking(move || crate::db::bench::known_robots(&path, robots, seen_ms))
            .await
            .map_err(err)?
            .map_err(err)?;
        server.know_robots_in(&db).await.map_err(err)?;
    }
    server.subscribe(sink).await.map_err(err)?;
    // Waited for while the declarations go on; a minute without one is a failure.
    let (mut progress, mut last_progress) = (0, Instant::now());
    while !server.keys_settled() {
        if server.declared_keys() != progress {
            (progress, last_progress) = (server.declared_keys(), Instant::now());
        } else if last_progress.elapsed() > Duration::from_secs(60) {
            return Err(BenchError::Setup(format!("no key declared in 60 s, {progress} declared")));
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let declare_s = if cfg.new_fleet { 0.0 } else { declaring.elapsed().as_secs_f64() };
    let stats = ingest.stats();

    let published = Arc::new(AtomicU64::new(0));
    let blocked = Arc::new(AtomicU64::new(0));
    let period = Duration::from_secs_f64(1.0 / cfg.rate_hz.max(0.001));
    let period_ms = period.as_millis().max(1) as u32;
    let mut groups = Vec::new();
    for (s, (identity, via)) in load_files.into_iter().enumerate() {
        let mine: Vec<String> = (0..cfg.robots).filter(|i| i % sessions == s).map(|i| format!("bench-{i}")).collect();
        let connect = vec![via.unwrap_or_else(|| endpoint.clone())];
        let joins = ZenohOptions { connect, config_file: identity, ..ZenohOptions::default() };
        groups.push(Arc::new(LoadSession::connect(joins, &mine, cfg.plain, cfg.mode).await.map_err(err)?));
    }
    // Warm-up: every robot publishes its first sample and the server has stored them all, so that
    // joining (discovery, the history queries to each new robot's cache) is not measured as load.
    for g in &groups {
        let names: Vec<String> = g.robots().map(str::to_owned).collect();
        for (i, robot) in names.iter().enumerate() {
            g.put(i, wire::encode(&sample(robot, 0, period_ms, now_ms()))).await.map_err(err)?;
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
    let received_before = stats.received.load(Ordering::Relaxed);
    let duplicates_before = stats.duplicates.load(Ordering::Relaxed);
    let backpressure_before = stats.backpressure.load(Ordering::Relaxed);
    let batches_before = stats.batches.load(Ordering::Relaxed);

    // Transports are watched while the robots publish: a closed one is counted, never hidden.
    let (done_tx, done_rx) = tokio::sync::watch::channel(false);
    let closed = Arc::new(AtomicU64::new(0));
    let mut watchers = Vec::new();
    for g in &groups {
        let (g, closed, mut done) = (g.clone(), closed.clone(), done_rx.clone());
        watchers.push(tokio::spawn(async move {
            let mut was_up = true;
            loop {
                let up = g.connected().await;
                if was_up && !up {
                    closed.fetch_add(1, Ordering::Relaxed);
                    tracing::error!("a publishing session lost its transport to the server");
                }
                was_up = up;
                tokio::select! {
                    _ = done.changed() => return,
                    _ = tokio::time::sleep(Duration::from_millis(100)) => {}
                }
            }
        }));
    }
    let mut tasks = Vec::new();
    for g in &groups {
        let (g, published, blocked) = (g.clone(), published.clone(), blocked.clone());
        tasks.push(tokio::spawn(async move {
            let names: Vec<String> = g.robots().map(str::to_owned).collect();
            // Robots are not synchronised: each slot of the period publishes its share of them.
            let slots = (period.as_millis() as usize / 5).clamp(1, names.len().max(1));
            let mut interval = tokio::time::interval(period / slots as u32);
            // A slowed publisher does not catch up in a burst: it is late, as a real robot is.
            interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            for seq in 1..=ticks {
                for slot in 0..slots {
                    interval.tick().await;
                    for (i, robot) in names.iter().enumerate().skip(slot).step_by(slots) {
                        let put = Instant::now();
                        if g.put(i, wire::encode(&sample(robot, seq, period_ms, now_ms()))).await.is_ok() {
                            published.fetch_add(1, Ordering::Relaxed);
                        }
                        if put.elapsed() > Duration::from_millis(10) {
                            blocked.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
            }
        }));
    }
    let started = Instant::now();
    let cpu_at_start = (fleet_pki::cpu_s("/proc/self/stat"), fleet.as_ref().map(fleet_pki::Fleet::router_cpu_s));
    // Pruning runs beside the publishing robots, as `serve`'s hourly pass would.
    let pruning = (cfg.prune_rows > 0 && cfg.prune).then(|| {
        let (path, writes, now) = (db.path().to_owned(), ingest.prune_writes(), now_ms());
        tokio::task::spawn_blocking(move || {
            let p = crate::db::retention::prune(&path, writes, now, &crate::db::retention::Retention::default());
            (p, Instant::now())
        })
    });
    for t in tasks {
        t.await.map_err(err)?;
    }
    let publishing = started.elapsed();
    let published_until = Instant::now();
    let total = published.load(Ordering::Relaxed);
    let stored = || stats.stored.load(Ordering::Relaxed) - stored_before;
    // Wait for the queue to drain: bounded, but generous, since a slowed run ends late. The rate
    // is taken at the last commit seen, not at the deadline.
    let deadline = Instant::now() + Duration::from_secs(60).max(publishing);
    let (mut last, mut elapsed) = (stored(), started.elapsed());
    while last < total && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(5)).await;
        let now = stored();
        if now != last {
            (last, elapsed) = (now, started.elapsed());
        }
    }
    // Pruning is waited for after the queue drained, so that the rate above is the ingest's.
    let (pruned, pruned_while_publishing) = match pruning {
        Some(task) => {
            let (p, ended) = task.await.map_err(err)?;
            (Some(p.map_err(err)?), Some(ended <= published_until))
        }
        None => (None, None),
    };
    let _ = done_tx.send(true);
    for w in watchers {
        let _ = w.await;
    }
    let snap = stats.snapshot();
    let stored_n = stored();
    let declared_keys = server.declared_keys();
    for g in groups {
        if let Ok(g) = Arc::try_unwrap(g) {
            g.close().await;
        }
    }
    let cpu_s = fleet_pki::cpu_s("/proc/self/stat").zip(cpu_at_start.0).map_or(0.0, |(end, start)| end - start);
    let router_cpu_s = match (&fleet, cpu_at_start.1) {
        (Some(f), Some(start)) => f.router_cpu_s().iter().zip(start).map(|(end, start)| end - start).collect(),
        _ => Vec::new(),
    };
    if let Some(f) = fleet {
        f.stop().await;
    }
    server.close().await;
    ingest.shutdown().await;
    db.close().await;
    tracing::info!(
        declare_s,
        warm_up_s = warm_up.as_secs_f64(),
        publishing_s = publishing.as_secs_f64(),
        "bench phases"
    );

    let samples_per_s = stored_n as f64 / elapsed.as_secs_f64().max(1e-9);
    Ok(IngestReport {
        robots: cfg.robots,
        rate_hz: cfg.rate_hz,
        seconds: cfg.seconds,
        plain: cfg.plain,
        mode: cfg.mode.map_or("peer", |m| m.as_str()).into(),
        server_mode: cfg.server_mode.map_or("router", |m| m.as_str()).into(),
        transport: cfg.secure.unwrap_or("tcp").into(),
        routers: cfg.routers,
        new_fleet: cfg.new_fleet,
        declared_keys,
        declare_s,
        cpu_s,
        router_cpu_s,
        published: total,
        received: snap.received - received_before,
        stored: stored_n,
        lost: total.saturating_sub(stored_n),
        duplicates: snap.duplicates - duplicates_before,
        samples_per_s,
        late_s: (publishing.as_secs_f64() - cfg.seconds).max(0.0),
        latency_ms: LatencyMs { p50: snap.latency_ms_p50, p99: snap.latency_ms_p99 },
        arrival_ms: LatencyMs { p50: snap.arrival_ms_p50, p99: snap.arrival_ms_p99 },
        backpressure: snap.backpressure - backpressure_before,
        publisher_blocked: blocked.load(Ordering::Relaxed),
        transport_closed: closed.load(Ordering::Relaxed),
        pruned,
        pruned_while_publishing,
        batches: snap.batches - batches_before,
        writer_rows_per_s: writer_rate,
        raw_sqlite_rows_per_s: raw,
        writer_ratio_to_raw: writer_rate / raw,
        ratio_to_raw: samples_per_s / raw,
    })
}
