//! `fleet-server bench api`: a generated fleet's history served by the real server, and the
//! latency of real HTTP requests to the routes operators and planners use most.

use super::{BenchError, err};
use crate::db::Db;
use crate::ingest::IngestOptions;
use proto::clock::now_ms;
use proto::wire::SCHEMA_VERSION;
use serde::Serialize;
use session::ZenohOptions;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

/// `bench api`: what to generate and measure.
#[derive(Debug, Clone)]
pub struct ApiBench {
    /// Telemetry rows of the last day (spread evenly over it).
    pub rows: usize,
    pub robots: usize,
    /// Days of history in the rollups (the last of them also as raw rows).
    pub days: usize,
    pub requests: usize,
    /// Keep the database at this file: generated there when absent, served as it is when present
    /// (so the same history can be served, pruned and served again).
    pub db: Option<std::path::PathBuf>,
}

/// Latency of one route.
#[derive(Debug, Clone, Serialize)]
pub struct RouteLatency {
    pub route: String,
    pub requests: usize,
    /// The answer's size.
    pub bytes: usize,
    /// The route's first request (its pages not yet in any cache), before the timed ones.
    pub first_ms: f64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

/// The API bench's figures.
#[derive(Debug, Clone, Serialize)]
pub struct ApiReport {
    pub telemetry_rows: usize,
    pub robots: usize,
    pub days: usize,
    /// The database file's size, bytes, and whether this run generated it.
    pub db_bytes: u64,
    pub generated: bool,
    pub generate_s: f64,
    pub routes: Vec<RouteLatency>,
}

/// Generates the history (`rows` telemetry rows over the last day, rollups for `days` days)
/// in a fresh database in `dir` (or at `cfg.db`, kept; served as it is if it exists), serves
/// it, and times real HTTP requests.
pub async fn api(cfg: &ApiBench, dir: &Path) -> Result<ApiReport, BenchError> {
    let path = cfg.db.clone().unwrap_or_else(|| dir.join("api.db"));
    let generated = !path.exists();
    let url = format!("sqlite://{}?mode=rwc", path.display());
    // The schema comes from the migrations, applied by the server's own code.
    Db::open(&url).await.map_err(err)?.close().await;
    let started = Instant::now();
    let end_ms = now_ms() - now_ms() % 1000;
    let info = move |name: &str| info_json(name, end_ms);
    let period_ms = (86_400_000 * cfg.robots as i64 / cfg.rows.max(1) as i64).max(10);
    let fleet = crate::db::bench::GeneratedFleet {
        robots: cfg.robots,
        period_ms,
        days: cfg.days.max(1) as i64,
        raw_days: 1,
        end_ms,
    };
    if generated {
        let gen_path = path.clone();
        tokio::task::spawn_blocking(move || fleet.write(&gen_path, info)).await.map_err(err)?.map_err(err)?;
    }
    let generate_s = started.elapsed().as_secs_f64();
    let db_bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);

    // Nobody publishes: the server listens on a port of its own choosing, on loopback.
    let zenoh = ZenohOptions { listen: vec!["tcp/127.0.0.1:0".into()], ..ZenohOptions::default() };
    let opts = crate::serve::ServeOptions {
        db_url: url,
        http: "127.0.0.1:0".parse().map_err(err)?,
        zenoh,
        ingest: IngestOptions::default(),
        tokens: Arc::new(crate::auth::Tokens::in_memory()),
        public_read: true,
        secure_cookie: false,
        insecure: false,
        http_limits: crate::http::HttpLimits::default(),
        retention: crate::db::retention::Retention::default(),
        metrics: crate::http::ops::MetricsScope::default(),
    };
    let running = crate::serve::start(&opts).await.map_err(err)?;
    let addr = running.http_addr;
    // A history kept from an earlier run ends when that run did: its robots' newest hour.
    let end_ms = match generated {
        true => end_ms,
        false => running.db.newest_sample_ms().await.map_err(err)?.map_or(end_ms, |t| t + 1),
    };
    let hour_from = end_ms - 3_600_000;
    let day_from = end_ms - 86_400_000;
    let span_from = end_ms - cfg.days.max(1) as i64 * 86_400_000;
    let days = cfg.days.max(1);
    type PathOf = Box<dyn Fn(usize) -> String + Send>;
    let report = |from: i64, to: i64, group: &'static str, csv: bool| -> PathOf {
        let format = if csv { "&format=csv" } else { "" };
        Box::new(move |_| format!("/api/v1/reports/energy?from={from}&to={to}&group_by={group}{format}"))
    };
    let robots = cfg.robots;
    let routes: Vec<(String, PathOf)> = vec![
        ("GET /readyz".into(), Box::new(|_| "/readyz".into())),
        ("GET /api/v1/robots (first page)".into(), Box::new(|_| "/api/v1/robots".into())),
        (
            "GET /api/v1/robots/{id}/telemetry (one hour)".into(),
            Box::new(move |i| format!("/api/v1/robots/bench-{}/telemetry?from={hour_from}&to={end_ms}", i % robots)),
        ),
        ("GET /api/v1/reports/energy (one day, by robot)".into(), report(day_from, end_ms, "robot", false)),
        ("GET /api/v1/reports/energy (one day, by environment)".into(), report(day_from, end_ms, "environment", false)),
        (
            "GET /api/v1/reports/energy (one day, by controller, CSV)".into(),
            report(day_from, end_ms, "controller", true),
        ),
        (format!("GET /api/v1/reports/energy ({days} days, by robot)"), report(span_from, end_ms, "robot", false)),
        (format!("GET /api/v1/reports/energy ({days} days, by day, CSV)"), report(span_from, end_ms, "day", true)),
        (
            "GET /api/v1/reports/policies (one day)".into(),
            Box::new(move |_| format!("/api/v1/reports/policies?from={day_from}&to={end_ms}")),
        ),
        (
            format!("GET /api/v1/reports/policies ({days} days)"),
            Box::new(move |_| format!("/api/v1/reports/policies?from={span_from}&to={end_ms}")),
        ),
        ("GET /metrics".into(), Box::new(|_| "/metrics".into())),
    ];
    let mut out = Vec::new();
    for (name, path) in routes {
        let mut ms = Vec::with_capacity(cfg.requests + WARM_UP);
        let mut bytes = 0;
        // The first requests warm the caches a running server has warm (its read connections',
        // the disk's): timed apart, the first reported as `first_ms`.
        for i in 0..cfg.requests + WARM_UP {
            let p = path(i);
            let t = Instant::now();
            let (status, size) =
                tokio::task::spawn_blocking(move || http_status(addr, &p)).await.map_err(err)?.map_err(err)?;
            if status != 200 {
                return Err(BenchError::Setup(format!("{name}: status {status}")));
            }
            ms.push(t.elapsed().as_secs_f64() * 1000.0);
            bytes = size;
        }
        let first_ms = ms[0];
        let mut ms = ms.split_off(WARM_UP);
        ms.sort_by(f64::total_cmp);
        let q = |x: f64| ms[((ms.len() - 1) as f64 * x).round() as usize];
        out.push(RouteLatency {
            route: name,
            requests: ms.len(),
            bytes,
            first_ms,
            p50_ms: q(0.5),
            p99_ms: q(0.99),
            max_ms: q(1.0),
        });
    }
    let telemetry_rows = running.db.telemetry_count().await.map_err(err)? as usize;
    running.stop().await;
    Ok(ApiReport { telemetry_rows, robots: cfg.robots, days, db_bytes, generated, generate_s, routes: out })
}

/// Requests a route is sent before the timed ones.
const WARM_UP: usize = 3;

/// The status and the size of the whole answer (head and body) of `GET path`.
fn http_status(addr: std::net::SocketAddr, path: &str) -> std::io::Result<(u16, usize)> {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr)?;
    write!(s, "GET {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n")?;
    let mut body = Vec::new();
    s.read_to_end(&mut body)?;
    let text = String::from_utf8_lossy(&body[..body.len().min(64)]);
    Ok((text.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or(0), body.len()))
}

/// The info of a generated robot `name`, sent at `t_ms`: a TX2 running `corners` under
/// `frontier` with its defaults.
pub(super) fn info_json(name: &str, t_ms: i64) -> String {
    let grid = tx2_grid();
    let params = proto::params::ControlParams::defaults(&grid, proto::params::ControllerKind::Frontier);
    serde_json::json!({
        "schema": SCHEMA_VERSION, "robot": name, "boot": "bench", "t_ms": t_ms, "agent_version": "bench",
        "plant": "sim", "profile": "tx2", "app": "corners",
        "freqs_khz": grid.freqs.iter().map(|f| f.0).collect::<Vec<_>>(),
        "speeds_mps": grid.speeds.iter().map(|s| s.0).collect::<Vec<_>>(),
        "telemetry_period_ms": 1000,
        "config": serde_json::to_value(proto::wire::ConfigWire::from_params(&params, &grid)).unwrap_or_default(),
    })
    .to_string()
}

/// A Jetson TX2's grid (its 12 A57 OPPs, a small rover's 13 speeds: the agent's `tx2` profile),
/// the shape whose reports the bench times.
fn tx2_grid() -> proto::grid::Grid {
    const FREQS_KHZ: [u32; 12] = [
        345_600, 499_200, 652_800, 806_400, 960_000, 1_113_600, 1_267_200, 1_420_800, 1_574_400, 1_728_000, 1_881_600,
        2_035_200,
    ];
    const SPEEDS_MPS: [f64; 13] = [0.10, 0.15, 0.20, 0.25, 0.30, 0.40, 0.50, 0.60, 0.75, 0.90, 1.10, 1.30, 1.50];
    proto::grid::Grid {
        freqs: FREQS_KHZ.into_iter().map(proto::units::Khz).collect(),
        speeds: SPEEDS_MPS.into_iter().map(proto::units::MetresPerSecond).collect(),
    }
}
