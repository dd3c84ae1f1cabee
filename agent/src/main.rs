//! `fleet-agent`: one robot's agent, and the controller benchmark.

use agent::bench::{self, BenchOptions};
use agent::control::{self, ControlEvent, ControlParams, ControllerKind};
use agent::plant::sim::{self, Oracle, Profile, SimRobot};
use agent::runtime::{self, Agent};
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
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().command {
        Command::Bench(args) => bench_command(args),
        Command::Run(args) => run_command(args),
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

fn valid_robot_id(id: &str) -> bool {
    (1..=64).contains(&id.len()) && id.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
}

fn run_command(args: RunArgs) -> Result<()> {
    if !valid_robot_id(&args.robot_id) {
        bail!("--robot-id must match [a-z0-9-]{{1,64}}, got {:?}", args.robot_id);
    }
    if !(args.speedup.is_finite() && args.speedup > 0.0) {
        bail!("--speedup must be a positive number, got {}", args.speedup);
    }
    let PlantKind::Sim = args.plant;
    let profile = Profile::load(&args.profile).context("loading the profile")?;
    let env = sim::load_environments(&args.environment)?.into_iter().next().context("the environment file is empty")?;
    let app = profile.app(&args.app)?.clone();
    let kind: ControllerKind = args.controller.parse()?;
    let params = ControlParams::defaults(&profile.grid, kind);
    let controller: Box<dyn control::Controller> = match kind {
        ControllerKind::Oracle => Box::new(Oracle::new(&profile, &app, &env, params.throughput_min, true)),
        _ => control::build(&params, &profile.grid).context("building the controller")?,
    };
    let tick = Duration::from_secs_f64(profile.tick_s);
    let grid = profile.grid.clone();
    let mut robot = SimRobot::new(profile, app, env, args.seed, true);
    if let Some(n) = args.noise {
        robot = robot.with_noise(n);
    }
    let mut agent = Agent::new(robot, controller, tick)?;
    tracing::info!(robot = %args.robot_id, controller = %kind, "agent started");
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(runtime::run_realtime(&mut agent, args.speedup, |r| {
        for e in r.events() {
            match e {
                ControlEvent::InvalidReading { .. } => tracing::debug!(event = ?e, "reading dropped"),
                _ => tracing::info!(event = ?e, "controller"),
            }
        }
        if let Some(p) = r.probe() {
            tracing::info!(
                freq = %grid.freq(p.cell),
                speed = %grid.speed(p.cell),
                j_per_m = %p.measurement.j_per_m,
                throughput = p.measurement.throughput,
                feasible = p.feasible,
                accepted = p.accepted,
                "probe"
            );
        }
        if let Some(err) = &r.actuation_error {
            tracing::warn!(%err, "actuation refused");
        }
        true
    }));
    tracing::info!(robot = %args.robot_id, "agent stopped");
    Ok(())
}
