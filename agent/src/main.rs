//! `fleet-agent`: one robot's agent, and the controller benchmark.

use agent::bench::{self, BenchOptions};
use agent::bus::ZenohOptions;
use agent::control::ControllerKind;
use agent::plant::sim::{self, Profile};
use agent::simrobot::{self, SimSetup};
use agent::wire;
use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use std::time::Duration;

/// The fleet-energy robot agent: tunes CPU frequency and motor speed together for the least energy
/// per metre without losing camera events.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run controllers x environments x apps in simulated time and print a table.
    Bench(BenchArgs),
    /// Run one robot's control loop in real time (or faster).
    Run(RunArgs),
    /// Show what this machine offers: cpufreq policies and power rails. Run it first on a new robot.
    ProbeHw(ProbeHwArgs),
}

#[derive(Debug, clap::Args)]
struct ProbeHwArgs {
    /// Root of the sysfs tree (a fake tree for tests; `/` on a robot).
    #[arg(long, default_value = "/")]
    sysfs_root: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
struct BenchArgs {
    /// Profile: `tx2` or a TOML file.
    #[arg(long, default_value = "tx2")]
    profile: String,
    /// Environment: a built-in name (low, medium, high, mixed) or a TOML file; repeatable. Default: all built-ins.
    #[arg(long = "environment")]
    environments: Vec<String>,
    /// App of the profile; repeatable. Default: every app of the profile.
    #[arg(long = "app")]
    apps: Vec<String>,
    /// Controller; repeatable. Default: all.
    #[arg(long = "controller")]
    controllers: Vec<String>,
    /// Seed of the simulated sensors.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Relative standard deviation of the readings (overrides the profile's).
    #[arg(long)]
    noise: Option<f64>,
    /// Also write the report as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Print every controller event and probe of the chosen controllers to stderr.
    #[arg(long)]
    trace: bool,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum PlantKind {
    /// The simulated robot.
    Sim,
}

#[derive(Debug, clap::Args)]
struct RunArgs {
    /// Robot id, `[a-z0-9-]{1,64}`.
    #[arg(long, env = "FLEET_ROBOT_ID")]
    robot_id: String,
    /// Which robot to drive.
    #[arg(long, value_enum, default_value = "sim")]
    plant: PlantKind,
    /// Simulated profile: `tx2` or a TOML file.
    #[arg(long, default_value = "tx2")]
    profile: String,
    /// Simulated environment (built-in name or TOML file); the path repeats.
    #[arg(long, default_value = "mixed")]
    environment: String,
    /// Vision app of the profile.
    #[arg(long, default_value = "reconstruction")]
    app: String,
    /// Controller.
    #[arg(long, default_value = "frontier")]
    controller: String,
    /// Run this many times faster than real time (simulation only).
    #[arg(long, default_value_t = 1.0)]
    speedup: f64,
    /// Seed of the simulated sensors.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Relative standard deviation of the simulated readings.
    #[arg(long)]
    noise: Option<f64>,
    /// Telemetry period in milliseconds (100 to 60000).
    #[arg(long, default_value_t = 1000, env = "FLEET_TELEMETRY_PERIOD_MS")]
    telemetry_period_ms: u64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// How to join the Zenoh network.
#[derive(Debug, clap::Args)]
struct ZenohArgs {
    /// Zenoh endpoint to connect to, e.g. `tcp/192.168.1.10:7447` (repeatable).
    #[arg(long, env = "FLEET_ZENOH_CONNECT", value_delimiter = ',')]
    connect: Vec<String>,
    /// Zenoh endpoint to listen on, e.g. `tcp/0.0.0.0:7448` (repeatable).
    #[arg(long, env = "FLEET_ZENOH_LISTEN", value_delimiter = ',')]
    listen: Vec<String>,
    /// Zenoh json5 configuration file, passed through (routers, TLS, user/password auth).
    #[arg(long, env = "FLEET_ZENOH_CONFIG")]
    zenoh_config: Option<PathBuf>,
    /// Discover peers by UDP multicast.
    #[arg(long)]
    multicast_scouting: bool,
}

impl ZenohArgs {
    fn options(&self) -> ZenohOptions {
        ZenohOptions {
            connect: self.connect.clone(),
            listen: self.listen.clone(),
            config_file: self.zenoh_config.clone(),
            multicast_scouting: self.multicast_scouting,
        }
    }
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    match Cli::parse().command {
        Command::Bench(args) => bench_command(args),
        Command::Run(args) => run_command(args),
        Command::ProbeHw(args) => probe_hw(args),
    }
}

fn bench_command(args: BenchArgs) -> Result<()> {
    let profile = Profile::load(&args.profile).context("loading the profile")?;
    let environments = if args.environments.is_empty() {
        sim::builtin_environments()
    } else {
        let mut all = Vec::new();
        for e in &args.environments {
            all.extend(sim::load_environments(e).with_context(|| format!("loading environment {e}"))?);
        }
        all
    };
    let apps = if args.apps.is_empty() { profile.apps.iter().map(|a| a.name.clone()).collect() } else { args.apps };
    for a in &apps {
        profile.app(a)?;
    }
    let controllers = if args.controllers.is_empty() {
        ControllerKind::ALL.to_vec()
    } else {
        args.controllers.iter().map(|c| c.parse()).collect::<Result<_, _>>()?
    };
    if let Some(n) = args.noise
        && !(0.0..=0.5).contains(&n)
    {
        bail!("--noise must be in [0, 0.5], got {n}");
    }
    let opts = BenchOptions {
        profile,
        environments,
        apps,
        controllers,
        seed: args.seed,
        noise: args.noise,
        trace: args.trace,
    };
    let report = bench::run(&opts)?;
    print!("{}", bench::table(&report));
    if let Some(path) = args.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn probe_hw(args: ProbeHwArgs) -> Result<()> {
    use agent::plant::linux::{cpufreq, power};
    let policies = match cpufreq::discover(&args.sysfs_root) {
        Ok(p) => p,
        Err(e) => {
            tracing::warn!(error = %e, "no cpufreq policies");
            Vec::new()
        }
    };
    let mut rails = power::discover(&args.sysfs_root);
    // RAPL needs two readings: prime, wait, read.
    for r in &mut rails {
        let _ = r.read(Duration::ZERO);
    }
    let wait = Duration::from_millis(200);
    std::thread::sleep(wait);
    let readings: Vec<(String, String, Option<f64>)> = rails
        .iter_mut()
        .map(|r| (r.source.kind().to_owned(), r.label.clone(), r.read(wait).ok().flatten().map(|w| w.0)))
        .collect();
    if args.json {
        let v = serde_json::json!({
            "cpu_policies": policies.iter().map(|p| serde_json::json!({
                "policy": p.id, "cpus": p.cpus, "frequencies_khz": p.frequencies.iter().map(|f| f.0).collect::<Vec<_>>(),
                "governor": p.governor, "userspace": p.userspace(),
            })).collect::<Vec<_>>(),
            "power_rails": readings.iter().map(|(s, l, w)| serde_json::json!({"source": s, "label": l, "power_w": w})).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!("cpufreq policies under {}:", args.sysfs_root.display());
    for p in &policies {
        let (lo, hi) = (p.frequencies.first().map_or(0, |f| f.0), p.frequencies.last().map_or(0, |f| f.0));
        println!(
            "  policy{} cpus {:?}: {} frequencies {lo}..{hi} kHz, governor {}, userspace {}",
            p.id,
            p.cpus,
            p.frequencies.len(),
            p.governor,
            if p.userspace() { "yes" } else { "no (min/max pinning)" }
        );
    }
    println!("power rails:");
    for (s, l, w) in &readings {
        println!("  {l:<20} {s:<14} {}", w.map_or("unreadable".to_owned(), |w| format!("{w:.3} W")));
    }
    Ok(())
}

fn run_command(args: RunArgs) -> Result<()> {
    if !wire::valid_robot_id(&args.robot_id) {
        bail!("--robot-id must match [a-z0-9-]{{1,64}}, got {:?}", args.robot_id);
    }
    if !(args.speedup.is_finite() && args.speedup > 0.0) {
        bail!("--speedup must be a positive number, got {}", args.speedup);
    }
    if !(100..=60_000).contains(&args.telemetry_period_ms) {
        bail!("--telemetry-period-ms must be in [100, 60000], got {}", args.telemetry_period_ms);
    }
    let PlantKind::Sim = args.plant;
    let setup = SimSetup {
        robot: args.robot_id.clone(),
        profile: args.profile,
        environment: args.environment,
        app: args.app,
        controller: args.controller.parse()?,
        seed: args.seed,
        noise: args.noise,
        period: Duration::from_millis(args.telemetry_period_ms),
        speedup: args.speedup,
    };
    let zenoh = args.zenoh.options();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async move {
        let session = zenoh.open().await.context("joining the zenoh network")?;
        let shutdown = async {
            let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending().await } } => {}
            }
        };
        let summary = simrobot::run(&session, setup, shutdown).await.context("running the robot")?;
        tracing::info!(
            robot = %args.robot_id,
            telemetry = summary.telemetry_sent,
            energy_j = summary.energy_total_j,
            distance_m = summary.distance_total_m,
            "agent stopped"
        );
        session.close().await.map_err(|e| anyhow::anyhow!("closing the zenoh session: {e}"))?;
        Ok(())
    })
}
