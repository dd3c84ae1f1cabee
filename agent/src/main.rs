//! `fleet-agent`: one robot's agent, and the controller benchmark.

use agent::bench::{self, BenchOptions};
use agent::bus::ZenohArgs;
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
#[command(name = "fleet-agent", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    #[command(flatten)]
    log: settings::log::LogArgs,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run controllers x environments x apps in simulated time and print a table.
    Bench(BenchArgs),
    /// Regenerate the paper's figures (SVG) and the savings table from simulated missions.
    Figures(FiguresArgs),
    /// Fit a simulator profile to a robot's energy surface as the server serves it.
    Calibrate(CalibrateArgs),
    /// Run one robot's control loop in real time (or faster).
    Run(RunArgs),
    /// Show what this machine offers: cpufreq policies and power rails. Run it first on a new robot.
    ProbeHw(ProbeHwArgs),
    /// A motor and vision simulator on the robot/<id>/... keys, for the Linux plant without a robot.
    SimPeripherals(SimPeripheralsArgs),
    /// The event-vision apps (reconstruction, corners, filtered corners) on a recording.
    #[command(subcommand)]
    Vision(VisionCommand),
    /// Prints the manual page (roff), as the package installs it.
    #[command(hide = true)]
    Manpage,
}

#[derive(Debug, Subcommand)]
enum VisionCommand {
    /// Be a robot's vision process: replay a recording in real time at the robot's speed, run an
    /// app on it and publish robot/<id>/vision/state (for `run --plant linux`).
    Run(VisionRunArgs),
    /// Time every app on one core over an AEDAT4 recording and print events/s, ns per event and
    /// sanity figures.
    Bench(VisionBenchArgs),
}

#[derive(Debug, clap::Args)]
struct VisionBenchArgs {
    /// The AEDAT4 recording (the `aedat` crate's package ships a DAVIS346 one: test_data.aedat4).
    #[arg(long, env = "FLEET_RECORDING")]
    recording: PathBuf,
    /// Also write the report as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
struct VisionRunArgs {
    /// Robot id whose camera this is, `[a-z0-9-]{1,64}`.
    #[arg(long, env = "FLEET_ROBOT_ID")]
    robot_id: String,
    /// The AEDAT4 recording to replay, looping (events and intensity frames).
    #[arg(long, env = "FLEET_RECORDING")]
    recording: PathBuf,
    /// The app: reconstruction, corners or filtered-corners.
    #[arg(long, default_value = "reconstruction")]
    app: String,
    /// The speed the camera moved at when the recording was made (m/s): at this motor speed the
    /// recording plays in real time, at twice it twice as fast.
    #[arg(long, default_value_t = 0.5)]
    recorded_speed_mps: f64,
    /// Events the queue between the camera and the app holds; an event that finds it full is lost.
    #[arg(long, default_value_t = 4096)]
    queue_events: usize,
    /// Period of each published state (ms, at least 10).
    #[arg(long, default_value_t = 100)]
    window_ms: u64,
    /// The fastest replay as a multiple of the recorded speed (faster motor readings replay at it).
    #[arg(long, default_value_t = 20.0)]
    max_speed_factor: f64,
    /// Pace the app as a CPU that spends this many cycles per event at the policy's
    /// scaling_cur_freq (for a fake cpufreq tree, whose frequency does not slow this CPU); unset,
    /// the app runs as fast as this CPU does.
    #[arg(long)]
    cycles_per_event: Option<f64>,
    /// Root of the sysfs tree whose cpufreq policy paces the emulated CPU.
    #[arg(long, default_value = "/")]
    sysfs_root: PathBuf,
    /// The cpufreq policy that paces the emulated CPU.
    #[arg(long, default_value_t = 0)]
    cpu_policy: u32,
    /// A motor driver silent this long stops the replay (ms).
    #[arg(long, default_value_t = 1000)]
    stale_ms: u64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[derive(Debug, clap::Args)]
struct SimPeripheralsArgs {
    /// Robot id whose peripherals to simulate.
    #[arg(long)]
    robot_id: String,
    /// Root of the (fake) sysfs tree: its cpufreq policy gives the CPU frequency.
    #[arg(long, default_value = "/")]
    sysfs_root: PathBuf,
    /// The cpufreq policy the agent drives.
    #[arg(long, default_value_t = 0)]
    cpu_policy: u32,
    /// Vision app (tx2 profile).
    #[arg(long, default_value = "reconstruction")]
    app: String,
    /// Scene entropy (bits).
    #[arg(long, default_value_t = 5.73)]
    entropy_bits: f64,
    /// Camera events per metre of path.
    #[arg(long, default_value_t = 64_000.0)]
    events_per_metre: f64,
    /// Simulate the motors only: the vision state comes from a real vision process (`vision run`).
    #[arg(long)]
    no_vision: bool,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("target").required(true).args(["surface", "to_paper"])))]
struct CalibrateArgs {
    /// The surface as JSON: `GET /api/v1/robots/{id}/surface?app=APP&entropy=BITS` on the server.
    #[arg(long)]
    surface: Option<PathBuf>,
    /// Fit the base profile's cycles per event and motor `b` to the paper's published numbers instead
    /// (writes `paper-fit.toml`).
    #[arg(long)]
    to_paper: bool,
    /// Profile whose frequency table, voltages and motor levels the robot shares: `tx2` or a TOML file.
    #[arg(long, default_value = "tx2")]
    base: String,
    /// Directory for `profile.toml` and `environment.toml`, or `paper-fit.toml` (created if missing).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Debug, clap::Args)]
struct FiguresArgs {
    /// Directory to write the figures into (created if missing); the repository's are in docs/figures.
    #[arg(long)]
    out: PathBuf,
    /// Profile: `tx2`, `tx2-rust` (our own apps' costs), `paper-fit` or a TOML file.
    #[arg(long, default_value = "tx2")]
    profile: String,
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
    /// Profile: `tx2`, `tx2-rust` (our own apps' costs), `paper-fit` or a TOML file.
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
    /// Real hardware: cpufreq and a power rail on sysfs, motors and vision over Zenoh.
    Linux,
}

#[derive(Debug, clap::Args)]
struct RunArgs {
    #[command(flatten)]
    settings: settings::ConfigArgs,
    /// Robot id, `[a-z0-9-]{1,64}`.
    #[arg(long, env = "FLEET_ROBOT_ID")]
    robot_id: String,
    /// Which robot to drive.
    #[arg(long, value_enum, default_value = "sim")]
    plant: PlantKind,
    /// Simulated profile: `tx2`, `tx2-rust`, `paper-fit` or a TOML file.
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
    /// Linux plant: root of the sysfs tree.
    #[arg(long, default_value = "/")]
    sysfs_root: PathBuf,
    /// Linux plant: the cpufreq policy of the cores the vision app runs on.
    #[arg(long, default_value_t = 0)]
    cpu_policy: u32,
    /// Linux plant: label of the CPU power rail (for example VDD_SYS_CPU or VDD_CPU_CV).
    #[arg(long, default_value = "VDD_SYS_CPU")]
    cpu_rail: String,
    /// Linux plant: steady-state speed of each motor level (m/s), ascending.
    #[arg(long, value_delimiter = ',', default_value = "0.1,0.15,0.2,0.25,0.3,0.4,0.5,0.6,0.75,0.9,1.1,1.3,1.5")]
    speeds: Vec<f64>,
    /// Linux plant: a motor or vision signal older than this is a sensor fault (ms).
    #[arg(long, default_value_t = 1000)]
    stale_ms: u64,
    /// Telemetry period in milliseconds (100 to 60000).
    #[arg(long, default_value_t = 1000, env = "FLEET_TELEMETRY_PERIOD_MS")]
    telemetry_period_ms: u64,
    /// Where the robot keeps the configuration it last applied, across reboots (default:
    /// systemd's `$STATE_DIRECTORY`, else /var/lib/fleet-agent).
    #[arg(long, env = "FLEET_STATE_DIR")]
    state_dir: Option<PathBuf>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

impl RunArgs {
    /// The state directory, opened: the flag, systemd's `$STATE_DIRECTORY` (its first entry),
    /// else /var/lib/fleet-agent; one that cannot be written is a refusal to start.
    fn state(&self) -> Result<agent::state::StateDir> {
        let dir = self.state_dir.clone().unwrap_or_else(|| {
            std::env::var_os("STATE_DIRECTORY")
                .and_then(|v| v.to_str().and_then(|s| s.split(':').next()).map(PathBuf::from))
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or_else(|| PathBuf::from("/var/lib/fleet-agent"))
        });
        agent::state::StateDir::open(&dir).with_context(|| {
            format!("the robot cannot keep its configuration in {}: give --state-dir DIR", dir.display())
        })
    }
}

fn main() -> Result<()> {
    let cli: Cli = settings::parse();
    settings::log::init(&cli.log, "info");
    match cli.command {
        Command::Bench(args) => bench_command(args),
        Command::Figures(args) => figures_command(args),
        Command::Calibrate(args) => calibrate_command(args),
        Command::Run(args) => run_command(args),
        Command::ProbeHw(args) => probe_hw(args),
        Command::SimPeripherals(args) => sim_peripherals(args),
        Command::Vision(VisionCommand::Bench(args)) => vision_bench(args),
        Command::Vision(VisionCommand::Run(args)) => vision_run(args),
        Command::Manpage => {
            use std::io::Write as _;
            std::io::stdout().write_all(&settings::manual_page::<Cli>()?)?;
            Ok(())
        }
    }
}

fn vision_run(args: VisionRunArgs) -> Result<()> {
    use agent::vision_process::{EmulatedCpu, Pipeline, ProcessConfig};
    if !wire::valid_robot_id(&args.robot_id) {
        bail!("--robot-id must match [a-z0-9-]{{1,64}}, got {:?}", args.robot_id);
    }
    let app: agent::vision::AppKind = args.app.parse().map_err(anyhow::Error::msg).context("--app")?;
    if !(args.recorded_speed_mps.is_finite() && args.recorded_speed_mps > 0.0) {
        bail!("--recorded-speed-mps must be a positive number, got {}", args.recorded_speed_mps);
    }
    if args.queue_events == 0 {
        bail!("--queue-events must be at least 1");
    }
    if args.window_ms < 10 {
        bail!("--window-ms must be at least 10, got {}", args.window_ms);
    }
    if !(args.max_speed_factor.is_finite() && args.max_speed_factor >= 1.0) {
        bail!("--max-speed-factor must be at least 1, got {}", args.max_speed_factor);
    }
    if let Some(c) = args.cycles_per_event
        && !(c.is_finite() && c > 0.0)
    {
        bail!("--cycles-per-event must be a positive number, got {c}");
    }
    let cfg = ProcessConfig {
        app,
        recorded_speed: agent::units::MetresPerSecond(args.recorded_speed_mps),
        queue_events: args.queue_events,
        window: Duration::from_millis(args.window_ms),
        max_speed_factor: args.max_speed_factor,
        cpu: args.cycles_per_event.map(|cycles_per_event| EmulatedCpu {
            cycles_per_event,
            cur_freq: agent::plant::linux::cpufreq::cpufreq_dir(&args.sysfs_root)
                .join(format!("policy{}", args.cpu_policy))
                .join("scaling_cur_freq"),
        }),
    };
    let rec = agent::recording::Recording::read(&args.recording)?;
    tracing::info!(
        recording = %args.recording.display(),
        events = rec.events.len(),
        frames = rec.frames.len(),
        seconds = rec.span_us() as f64 * 1e-6,
        app = app.as_str(),
        "replaying"
    );
    let pipeline = Pipeline::start(&rec, cfg)?;
    drop(rec);
    let zenoh = args.zenoh.options();
    let robot = args.robot_id;
    let stale = Duration::from_millis(args.stale_ms);
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async move {
        let session = zenoh.open().await.context("joining the zenoh network")?;
        let summary = agent::vision_process::run(&session, &robot, pipeline, stale, signal()).await?;
        tracing::info!(
            robot = %robot,
            windows = summary.windows,
            captured = summary.captured,
            lost = summary.lost,
            motor_refused = summary.motor_refused,
            "vision stopped"
        );
        session.close().await.map_err(|e| anyhow::anyhow!("closing the zenoh session: {e}"))?;
        Ok(())
    })
}

fn vision_bench(args: VisionBenchArgs) -> Result<()> {
    let rec = agent::recording::Recording::read(&args.recording)?;
    let report = agent::vision_bench::run(&rec, &args.recording.display().to_string());
    print!("{}", agent::vision_bench::table(&report));
    if let Some(path) = args.json {
        std::fs::write(&path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

fn calibrate_command(args: CalibrateArgs) -> Result<()> {
    let base = Profile::load(&args.base)?;
    let Some(surface_path) = args.surface else {
        let fit = agent::calibrate::paper::fit(&base);
        std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
        let path = args.out.join("paper-fit.toml");
        std::fs::write(&path, agent::calibrate::paper::profile_file(&base, &fit))
            .with_context(|| format!("cannot write {}", path.display()))?;
        println!("{}", path.display());
        print!("{}", agent::calibrate::paper::report(&base, &fit));
        return Ok(());
    };
    let text =
        std::fs::read_to_string(&surface_path).with_context(|| format!("cannot read {}", surface_path.display()))?;
    let surface: agent::calibrate::MeasuredSurface =
        serde_json::from_str(&text).with_context(|| format!("{} is not a surface", surface_path.display()))?;
    let fit = agent::calibrate::fit_surface(&base, &surface)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let header = format!(
        "# Fitted by `fleet-agent calibrate` to {} ({} on {}).\n",
        surface_path.display(),
        surface.app,
        base.name
    );
    for (name, body) in [
        ("profile.toml", fit.profile.to_toml()),
        ("environment.toml", sim::environments_to_toml(std::slice::from_ref(&fit.environment))),
    ] {
        let path = args.out.join(name);
        std::fs::write(&path, format!("{header}{body}")).with_context(|| format!("cannot write {}", path.display()))?;
        println!("{}", path.display());
    }
    let r = &fit.residuals;
    println!(
        "residuals: J/m rms {:.2} %, max {:.2} % over {} cells that lost no event; throughput rms {:.4} over {} that lost events",
        100.0 * r.j_per_m_rms,
        100.0 * r.j_per_m_max,
        r.cells.0,
        r.throughput_rms,
        r.cells.1
    );
    let p = &fit.profile;
    println!(
        "fitted: constant draw {:.2} W, motor {:.2} W/(m/s) + {:.2} W/(m/s)^2, CPU leakage {:.3} W/V^3, dynamic {:.3e} F, {:.0} events/m at {:.0} cycles/event",
        p.motor.p0.0,
        p.motor.a,
        p.motor.b,
        p.cpu.leakage_w_per_v3,
        p.cpu.capacitance_f,
        fit.environment.segments[0].events_per_metre,
        p.apps[0].cycles_per_event
    );
    Ok(())
}

fn figures_command(args: FiguresArgs) -> Result<()> {
    let profile = Profile::load(&args.profile)?;
    let files = agent::figures::render_all(&profile)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    for (name, contents) in &files {
        let path = args.out.join(name);
        std::fs::write(&path, contents).with_context(|| format!("cannot write {}", path.display()))?;
        println!("{}", path.display());
    }
    Ok(())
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

async fn signal() {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending().await } } => {}
    }
}

fn sim_peripherals(args: SimPeripheralsArgs) -> Result<()> {
    if !wire::valid_robot_id(&args.robot_id) {
        bail!("--robot-id must match [a-z0-9-]{{1,64}}, got {:?}", args.robot_id);
    }
    let cfg = agent::peripherals::SimPeripherals {
        robot: args.robot_id,
        policy_dir: agent::plant::linux::cpufreq::cpufreq_dir(&args.sysfs_root)
            .join(format!("policy{}", args.cpu_policy)),
        app: args.app,
        entropy_bits: args.entropy_bits,
        events_per_metre: args.events_per_metre,
        vision: !args.no_vision,
    };
    let zenoh = args.zenoh.options();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async move {
        let session = zenoh.open().await.context("joining the zenoh network")?;
        agent::peripherals::run(&session, cfg, signal()).await?;
        session.close().await.map_err(|e| anyhow::anyhow!("closing the zenoh session: {e}"))?;
        Ok(())
    })
}

fn run_linux(args: RunArgs, state: agent::state::StateDir) -> Result<()> {
    use agent::plant::linux::{cpufreq, plant::LinuxPlant, plant::Signals, power};
    use agent::units::MetresPerSecond;
    if args.speeds.is_empty()
        || args.speeds.windows(2).any(|w| w[0] >= w[1])
        || args.speeds.iter().any(|s| !(s.is_finite() && *s > 0.0))
    {
        bail!("--speeds must be positive and strictly increasing, got {:?}", args.speeds);
    }
    let policy = cpufreq::discover(&args.sysfs_root)?
        .into_iter()
        .find(|p| p.id == args.cpu_policy)
        .with_context(|| format!("no cpufreq policy{} under {}", args.cpu_policy, args.sysfs_root.display()))?;
    let rail = power::by_label(&power::discover(&args.sysfs_root), &args.cpu_rail)?;
    let kind: ControllerKind = args.controller.parse()?;
    if kind == ControllerKind::Oracle {
        bail!("--controller oracle reads the simulator's model; it cannot run on real hardware");
    }
    let knob = cpufreq::Knob::open(policy).context("taking over the cpufreq policy")?;
    let signals = std::sync::Arc::new(std::sync::Mutex::new(Signals::default()));
    let (motor_tx, motor_rx) = tokio::sync::watch::channel(0.0);
    let speeds: Vec<MetresPerSecond> = args.speeds.iter().map(|&s| MetresPerSecond(s)).collect();
    let plant = LinuxPlant::new(knob, rail, speeds, signals.clone(), motor_tx, Duration::from_millis(args.stale_ms));
    let grid = agent::plant::Plant::grid(&plant).clone();
    let factory_grid = grid.clone();
    let factory: agent::service::ControllerFactory = Box::new(move |p| {
        agent::control::build(p, &factory_grid)
            .ok_or_else(|| format!("controller {} cannot run on real hardware", p.controller))
    });
    let defaults = agent::control::ControlParams::defaults(&grid, kind);
    let params = agent::state::starting_params(Some(&state), &args.robot_id, &grid, defaults, |p| {
        if p.controller == ControllerKind::Oracle {
            return Err("oracle reads the simulator's model".into());
        }
        factory(p).map(drop)
    });
    let controller = factory(&params).map_err(anyhow::Error::msg)?;
    let agent = agent::runtime::Agent::new(plant, controller, Duration::from_millis(100))?;
    let spec = agent::service::RobotSpec {
        robot: args.robot_id.clone(),
        boot: agent::service::RobotSpec::new_boot(),
        period: Duration::from_millis(args.telemetry_period_ms),
        speedup: 1.0,
        plant: "linux".into(),
        profile: format!("linux policy{}", args.cpu_policy),
        app: args.app.clone(),
        state: Some(state),
    };
    let zenoh = args.zenoh.options();
    let robot = args.robot_id.clone();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async move {
        let session = zenoh.open().await.context("joining the zenoh network")?;
        let _peripherals = agent::bus::Peripherals::open(&session, &robot, signals, motor_rx).await?;
        // The agent (and with it the cpufreq knob) is dropped when this returns: the original
        // governor and limits are restored on SIGINT and SIGTERM too.
        let summary =
            agent::service::run(&session, agent, params, factory, spec, signal()).await.context("running the robot")?;
        tracing::info!(robot = %robot, telemetry = summary.telemetry_sent, "agent stopped; cpufreq restored");
        session.close().await.map_err(|e| anyhow::anyhow!("closing the zenoh session: {e}"))?;
        Ok(())
    })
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
    let state = args.state()?;
    if let PlantKind::Linux = args.plant {
        return run_linux(args, state);
    }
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
        state_dir: Some(state.path().to_owned()),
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
            outbox_dropped = summary.outbox_dropped,
            energy_j = summary.energy_total_j,
            distance_m = summary.distance_total_m,
            "agent stopped"
        );
        session.close().await.map_err(|e| anyhow::anyhow!("closing the zenoh session: {e}"))?;
        Ok(())
    })
}
