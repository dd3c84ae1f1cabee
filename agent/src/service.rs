//! One robot online: the control loop of [`crate::runtime`] joined to the fleet through
//! [`crate::bus`]. It aggregates ticks into telemetry periods, publishes probes and events as they
//! happen, and applies configuration proposals between ticks (validated whole, or refused whole).

use crate::bus::{BusError, CommandRequest, ConfigRequest, RobotLink};
use crate::control::{self, Cell, ControlEvent, ControlParams, Controller, ControllerKind, Grid, Phase};
use crate::plant::Plant;
use crate::runtime::{Agent, TickReport};
use crate::units::Metres;
use crate::wire::{
    AppliedChange, CommandKind, CommandReply, ConfigReply, ConfigWire, EventKind, EventMsg, Info, ProbeMsg,
    SCHEMA_VERSION, Telemetry,
};
use std::collections::HashMap;
use std::future::Future;
use std::time::Duration;
use tokio::sync::mpsc;
use zenoh::Session;

/// Builds a controller for new parameters; `Err` names why it cannot (the controller field).
pub type ControllerFactory = Box<dyn Fn(&ControlParams) -> Result<Box<dyn Controller>, String> + Send + Sync>;

/// Who the robot is and how it reports.
#[derive(Debug, Clone)]
pub struct RobotSpec {
    pub robot: String,
    pub boot: String,
    /// Telemetry period, in the robot's (possibly simulated) time.
    pub period: Duration,
    /// Wall-clock speed-up of the loop (1 on real hardware).
    pub speedup: f64,
    pub plant: String,
    pub profile: String,
    pub app: String,
    /// Where the configuration it applies is kept across reboots (none: it is forgotten).
    pub state: Option<crate::state::StateDir>,
}

impl RobotSpec {
    /// A fresh boot id.
    pub fn new_boot() -> String {
        uuid::Uuid::new_v4().simple().to_string()
    }
}

pub use proto::clock::now_ms;

/// A mean over the ticks that measured a reading; `None` when none did.
#[derive(Debug, Clone, Copy, Default)]
struct Mean {
    sum: f64,
    n: u32,
}

impl Mean {
    fn add(&mut self, v: Option<f64>) {
        if let Some(v) = v {
            self.sum += v;
            self.n += 1;
        }
    }

    fn get(self) -> Option<f64> {
        (self.n > 0).then(|| self.sum / f64::from(self.n))
    }
}

/// Accumulates ticks into one telemetry period. A reading no tick measured is `None` on the wire,
/// never 0: a sensor dropout must not read as zero power, zero entropy or lost events.
#[derive(Debug, Clone, Default)]
pub struct TelemetryWindow {
    elapsed: Duration,
    cpu: Mean,
    motor: Mean,
    base: Mean,
    speed: Mean,
    thr: Mean,
    thr_min: Option<f64>,
    entropy: Mean,
    rate: Mean,
    n: u32,
    energy: f64,
    /// Whether some tick lacked CPU or motor power (the period's energy is then unknown).
    energy_unknown: bool,
    start_odometer: Option<Metres>,
    end_odometer: Metres,
}

fn valid(v: Option<f64>) -> Option<f64> {
    v.filter(|v| v.is_finite() && *v >= 0.0)
}

impl TelemetryWindow {
    /// Adds one tick. Energy is the measured power times the tick; distance the odometry's.
    pub fn add(&mut self, r: &TickReport) {
        let o = &r.observation;
        let secs = o.dt.as_secs_f64();
        self.elapsed += o.dt;
        let w = |x: Option<crate::units::Watts>| valid(x.map(|w| w.0));
        let (cpu, motor, base) = (w(o.cpu_power), w(o.motor_power), w(o.base_power));
        self.n += 1;
        self.cpu.add(cpu);
        self.motor.add(motor);
        self.base.add(base);
        self.speed.add(valid(o.speed.map(|v| v.0)));
        let thr = o.throughput.filter(|t| (0.0..=1.0).contains(t));
        self.thr.add(thr);
        if let Some(t) = thr {
            self.thr_min = Some(self.thr_min.map_or(t, |m| m.min(t)));
        }
        self.entropy.add(valid(o.entropy.map(|b| b.0)));
        self.rate.add(valid(o.event_rate.map(|r| r.0)));
        match (cpu, motor) {
            (Some(c), Some(m)) => self.energy += (c + m + base.unwrap_or(0.0)) * secs,
            _ => self.energy_unknown = true,
        }
        self.start_odometer.get_or_insert(o.odometer);
        self.end_odometer = o.odometer;
    }

    /// Time covered so far.
    pub fn elapsed(&self) -> Duration {
        self.elapsed
    }

    /// Closes the period into (energy J, distance m, means), and starts the next one where this ended.
    fn close(&mut self) -> Option<Closed> {
        if self.n == 0 {
            return None;
        }
        let start = self.start_odometer.unwrap_or(self.end_odometer);
        let closed = Closed {
            cpu: self.cpu.get(),
            motor: self.motor.get(),
            base: self.base.get(),
            speed: self.speed.get(),
            thr: self.thr.get(),
            thr_min: self.thr_min,
            entropy: self.entropy.get(),
            rate: self.rate.get(),
            energy: (!self.energy_unknown).then_some(self.energy),
            distance: (self.end_odometer.0 - start.0).max(0.0),
        };
        *self = TelemetryWindow { start_odometer: Some(self.end_odometer), ..TelemetryWindow::default() };
        Some(closed)
    }
}

struct Closed {
    cpu: Option<f64>,
    motor: Option<f64>,
    base: Option<f64>,
    speed: Option<f64>,
    thr: Option<f64>,
    thr_min: Option<f64>,
    entropy: Option<f64>,
    rate: Option<f64>,
    energy: Option<f64>,
    distance: f64,
}

/// How long a stopping robot waits for its outbox to be published.
const LINK_CLOSE_TIMEOUT: Duration = Duration::from_secs(10);

/// What a robot did while online.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    /// Control ticks run.
    pub ticks: u64,
    /// Telemetry windows handed to the outbox. A window dropped there is not sent (its sequence
    /// number goes to the next), and the next one's running totals still include it.
    pub telemetry_sent: u64,
    /// Messages dropped because the outbox was full: the network was slower than the robot for
    /// longer than the outbox holds.
    pub outbox_dropped: u64,
    pub energy_total_j: f64,
    pub distance_total_m: f64,
}

/// The info message for a robot.
pub fn info_for(spec: &RobotSpec, grid: &Grid, config: ConfigWire) -> Info {
    Info {
        schema: SCHEMA_VERSION,
        robot: spec.robot.clone(),
        boot: spec.boot.clone(),
        t_ms: now_ms(),
        agent_version: env!("CARGO_PKG_VERSION").to_owned(),
        plant: spec.plant.clone(),
        profile: spec.profile.clone(),
        app: spec.app.clone(),
        freqs_khz: grid.freqs.iter().map(|f| f.0).collect(),
        speeds_mps: grid.speeds.iter().map(|s| s.0).collect(),
        telemetry_period_ms: spec.period.as_millis() as u32,
        config,
    }
}

struct Online<P: Plant> {
    agent: Agent<P>,
    params: ControlParams,
    factory: ControllerFactory,
    spec: RobotSpec,
    link: RobotLink,
    ticks: u64,
    window: TelemetryWindow,
    seq: u64,
    probe_seq: u64,
    event_seq: std::sync::atomic::AtomicU64,
    energy_total: f64,
    distance_total: f64,
    phase: Phase,
    sensor_errors: HashMap<&'static str, Duration>,
    clock: Duration,
    surveying: bool,
}

/// Runs a robot online until `shutdown` resolves; the liveliness token goes when it returns.
pub async fn run<P: Plant>(
    session: &Session,
    agent: Agent<P>,
    params: ControlParams,
    factory: ControllerFactory,
    spec: RobotSpec,
    shutdown: impl Future<Output = ()>,
) -> Result<Summary, BusError> {
    let grid = agent.plant().grid().clone();
    let (tx, mut configs) = mpsc::channel::<ConfigRequest>(8);
    let (ctx, mut commands) = mpsc::channel::<CommandRequest>(8);
    let config = ConfigWire::from_params(&params, &grid);
    let link = RobotLink::open(session, info_for(&spec, &grid, config), spec.period, tx, ctx).await?;
    tracing::info!(robot = %spec.robot, boot = %spec.boot, "robot online");
    let tick = agent.tick().div_f64(spec.speedup.max(1e-3));
    let mut online = Online {
        agent,
        params,
        factory,
        spec,
        link,
        window: TelemetryWindow::default(),
        ticks: 0,
        seq: 0,
        probe_seq: 0,
        event_seq: std::sync::atomic::AtomicU64::new(0),
        energy_total: 0.0,
        distance_total: 0.0,
        phase: Phase::Starting,
        sensor_errors: HashMap::new(),
        clock: Duration::ZERO,
        surveying: false,
    };
    let mut interval = tokio::time::interval(tick);
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            Some(req) = configs.recv() => online.configure(req).await,
            Some(req) = commands.recv() => online.command(req).await,
            _ = interval.tick() => online.tick().await,
        }
    }
    online.flush().await;
    let summary = Summary {
        ticks: online.ticks,
        telemetry_sent: online.seq,
        outbox_dropped: online.link.dropped(),
        energy_total_j: online.energy_total,
        distance_total_m: online.distance_total,
    };
    online.link.close(LINK_CLOSE_TIMEOUT).await;
    Ok(summary)
}

impl<P: Plant> Online<P> {
    fn event(&self, kind: EventKind, detail: String) -> EventMsg {
        self.change_event(kind, detail, None)
    }

    /// An event that records a change the robot applied, for the server's audit.
    fn change_event(&self, kind: EventKind, detail: String, change: Option<AppliedChange>) -> EventMsg {
        let seq = self.event_seq.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        EventMsg {
            schema: SCHEMA_VERSION,
            robot: self.spec.robot.clone(),
            boot: self.spec.boot.clone(),
            seq,
            t_ms: now_ms(),
            kind,
            detail: crate::wire::truncate_detail(detail),
            change,
        }
    }

    async fn send_event(&self, e: EventMsg) {
        tracing::info!(robot = %e.robot, kind = e.kind.as_str(), detail = %e.detail, "event");
        if let Err(err) = self.link.publish_event(&e).await {
            tracing::warn!(%err, "event not published");
        }
    }

    /// A cell as operators read it (MHz, as the dashboard shows frequencies).
    fn describe(&self, c: Cell) -> String {
        let g = self.agent.plant().grid();
        let khz = g.freq(c).0;
        let mhz =
            if khz.is_multiple_of(1000) { format!("{}", khz / 1000) } else { format!("{:.1}", f64::from(khz) / 1e3) };
        format!("{mhz} MHz, {} m/s", g.speed(c).0)
    }

    async fn tick(&mut self) {
        self.ticks += 1;
        let r = self.agent.step();
        self.clock += r.observation.dt;
        // A survey's periods are tagged as such, whatever phase the survey controller is in, so the
        // server can keep them out of operational reports.
        self.phase = if self.surveying { Phase::Surveying } else { r.decision.phase };
        self.window.add(&r);
        for e in r.events() {
            let msg = match e {
                ControlEvent::RetuneStarted { trigger } => Some((EventKind::RetuneStarted, format!("{trigger:?}"))),
                ControlEvent::Converged { cell, j_per_m, probes } => Some((
                    EventKind::Converged,
                    format!("{} at {:.3} J/m after {probes} probes", self.describe(*cell), j_per_m.0),
                )),
                ControlEvent::SafetyFallback { trigger } => Some((EventKind::SafetyFallback, format!("{trigger:?}"))),
                ControlEvent::SkippedInfeasible { cell } => {
                    Some((EventKind::SkippedInfeasible, format!("{} predicted to lose events", self.describe(*cell))))
                }
                ControlEvent::SurveyProgress { measured, total } => {
                    // Progress in tenths, and the end.
                    let tenth = |n: usize| n * 10 / (*total).max(1);
                    (measured == total || tenth(*measured) != tenth(measured - 1))
                        .then(|| (EventKind::SurveyProgress, format!("{measured} of {total} cells measured")))
                }
                ControlEvent::InvalidReading { field } => {
                    // At most one report per field every ten seconds.
                    let last = self.sensor_errors.get(field).copied();
                    if last.is_none_or(|t| self.clock.saturating_sub(t) >= Duration::from_secs(10)) {
                        self.sensor_errors.insert(field, self.clock);
                        Some((EventKind::SensorError, format!("{field} gave no valid reading")))
                    } else {
                        None
                    }
                }
            };
            if let Some((kind, detail)) = msg {
                self.send_event(self.event(kind, detail)).await;
            }
        }
        if let Some(err) = &r.actuation_error {
            self.send_event(self.event(EventKind::ActuationError, err.clone())).await;
        }
        if let Some(p) = r.probe() {
            let g = self.agent.plant().grid();
            let msg = ProbeMsg {
                schema: SCHEMA_VERSION,
                robot: self.spec.robot.clone(),
                boot: self.spec.boot.clone(),
                seq: self.probe_seq,
                t_ms: now_ms(),
                app: self.spec.app.clone(),
                freq_khz: g.freq(p.cell).0,
                speed_mps: g.speed(p.cell).0,
                // Not measured is `null`, as in telemetry: never 0 bits or a free cell.
                entropy_bits: r.observation.entropy.map(|b| b.0).filter(|v| v.is_finite() && *v >= 0.0),
                j_per_m: Some(p.measurement.j_per_m.0).filter(|v| v.is_finite() && *v >= 0.0),
                throughput: Some(p.measurement.throughput).filter(|v| v.is_finite()).map(|t| t.clamp(0.0, 1.0)),
                feasible: p.feasible,
                accepted: p.accepted,
            };
            tracing::info!(
                robot = %msg.robot,
                freq_khz = msg.freq_khz,
                speed_mps = msg.speed_mps,
                j_per_m = msg.j_per_m,
                throughput = msg.throughput,
                feasible = msg.feasible,
                accepted = msg.accepted,
                "probe"
            );
            self.probe_seq += 1;
            if let Err(err) = self.link.publish_probe(&msg).await {
                tracing::warn!(%err, "probe not published");
            }
        }
        if self.window.elapsed() >= self.spec.period {
            self.publish_telemetry().await;
        }
        if self.surveying && r.decision.phase == Phase::Converged {
            self.surveying = false;
            match (self.factory)(&self.params).map(|c| self.agent.replace_controller(c)) {
                Ok(Ok(())) => {
                    self.send_event(self.event(EventKind::SurveyDone, "back to the configured controller".into())).await
                }
                Ok(Err(e)) => self.send_event(self.event(EventKind::ActuationError, e.to_string())).await,
                Err(e) => self.send_event(self.event(EventKind::ActuationError, e)).await,
            }
        }
    }

    async fn command(&mut self, req: CommandRequest) {
        let actor = req.command.actor.clone().unwrap_or_else(|| "unknown".into());
        let reply = match req.command.command {
            CommandKind::Survey if self.surveying => {
                CommandReply::Rejected { schema: SCHEMA_VERSION, reason: "a survey is already running".into() }
            }
            CommandKind::Survey => {
                let grid = self.agent.plant().grid().clone();
                let survey = ControlParams { controller: ControllerKind::Survey, pinned: None, ..self.params.clone() };
                match control::build(&survey, &grid).map(|c| self.agent.replace_controller(c)) {
                    Some(Ok(())) => {
                        self.surveying = true;
                        let cells = grid.freqs.len() * grid.speeds.len();
                        let detail = format!("by {actor}: {cells} cells");
                        let change = AppliedChange {
                            actor: actor.clone(),
                            old: ConfigWire::from_params(&self.params, &grid),
                            new: ConfigWire::from_params(&survey, &grid),
                        };
                        self.send_event(self.change_event(EventKind::SurveyStarted, detail.clone(), Some(change)))
                            .await;
                        CommandReply::Accepted { schema: SCHEMA_VERSION, detail }
                    }
                    Some(Err(e)) => CommandReply::Rejected { schema: SCHEMA_VERSION, reason: e.to_string() },
                    None => CommandReply::Rejected { schema: SCHEMA_VERSION, reason: "no survey controller".into() },
                }
            }
        };
        let _ = req.reply.send(reply);
    }

    async fn publish_telemetry(&mut self) {
        let Some(c) = self.window.close() else { return };
        self.energy_total += c.energy.unwrap_or(0.0);
        self.distance_total += c.distance;
        let g = self.agent.plant().grid();
        let cell = self.agent.applied();
        let t = Telemetry {
            schema: SCHEMA_VERSION,
            robot: self.spec.robot.clone(),
            boot: self.spec.boot.clone(),
            seq: self.seq,
            t_ms: now_ms(),
            period_ms: self.spec.period.as_millis().max(1) as u32,
            freq_khz: g.freq(cell).0,
            speed_target_mps: g.speed(cell).0,
            cpu_w: c.cpu,
            motor_w: c.motor,
            base_w: c.base,
            speed_mps: c.speed,
            throughput_mean: c.thr.map(|t| t.clamp(0.0, 1.0)),
            throughput_min: c.thr_min.map(|t| t.clamp(0.0, 1.0)),
            entropy_bits: c.entropy,
            event_rate: c.rate,
            controller: self.params.controller,
            phase: self.phase,
            energy_j: c.energy,
            distance_m: c.distance,
            energy_total_j: self.energy_total,
            distance_total_m: self.distance_total,
        };
        match self.link.publish_telemetry(&t).await {
            Ok(()) => self.seq += 1,
            Err(err) => tracing::warn!(%err, seq = t.seq, "telemetry not published"),
        }
    }

    async fn configure(&mut self, req: ConfigRequest) {
        let grid = self.agent.plant().grid().clone();
        let actor = req.proposal.actor.clone().unwrap_or_else(|| "unknown".into());
        let outcome =
            self.params.with(&req.proposal.to_input(), &grid).map_err(|e| ConfigReply::rejected(&e)).and_then(|next| {
                let controller = (self.factory)(&next).map_err(|reason| ConfigReply::Rejected {
                    schema: SCHEMA_VERSION,
                    field: "controller".into(),
                    reason,
                })?;
                Ok((next, controller))
            });
        let old = ConfigWire::from_params(&self.params, &grid);
        let reply = match outcome {
            Err(rejected) => rejected,
            Ok((next, controller)) => match self.agent.replace_controller(controller) {
                Err(e) => ConfigReply::Rejected {
                    schema: SCHEMA_VERSION,
                    field: "plant".into(),
                    reason: format!("the robot refused the safe values: {e}"),
                },
                Ok(()) => {
                    self.params = next;
                    let config = ConfigWire::from_params(&self.params, &grid);
                    // Kept before it is confirmed: a robot that says "applied" keeps it after a
                    // reboot. A failed write keeps the change running and says so.
                    // On a blocking thread (its fsyncs may take tens of ms on flash), awaited: the
                    // answer says "applied" only once the change would survive a reboot.
                    if let Some(state) = self.spec.state.clone() {
                        let (robot, kept) = (self.spec.robot.clone(), config.clone());
                        match tokio::task::spawn_blocking(move || state.save(&robot, &kept)).await {
                            Ok(Ok(())) => {}
                            Ok(Err(e)) => {
                                tracing::error!(error = %e, "the applied configuration will not survive a reboot")
                            }
                            Err(e) => tracing::error!(error = %e, "the applied configuration was not kept"),
                        }
                    }
                    self.link.set_reported(config.clone());
                    if let Err(err) = self.link.publish_info().await {
                        tracing::warn!(%err, "info not published");
                    }
                    ConfigReply::Applied { schema: SCHEMA_VERSION, config }
                }
            },
        };
        let event = match &reply {
            ConfigReply::Applied { config, .. } => self.change_event(
                EventKind::ConfigApplied,
                format!("by {actor}: {}", serde_json::to_string(config).unwrap_or_default()),
                Some(AppliedChange { actor: actor.clone(), old, new: config.clone() }),
            ),
            ConfigReply::Rejected { field, reason, .. } => {
                self.event(EventKind::ConfigRejected, format!("by {actor}: {field}: {reason}"))
            }
        };
        self.send_event(event).await;
        let _ = req.reply.send(reply);
    }

    async fn flush(&mut self) {
        if self.window.elapsed() > Duration::ZERO {
            self.publish_telemetry().await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{Decision, Observation};
    use crate::units::{MetresPerSecond, Watts};

    fn report(p: f64, v: f64, thr: f64, odometer: f64) -> TickReport {
        TickReport {
            observation: Observation {
                dt: Duration::from_millis(100),
                cpu_power: Some(Watts(p)),
                motor_power: Some(Watts(p)),
                base_power: None,
                speed: Some(MetresPerSecond(v)),
                throughput: Some(thr),
                odometer: Metres(odometer),
                ..Observation::default()
            },
            decision: Decision::hold(Cell::new(0, 0), Phase::Converged),
            applied: Cell::new(0, 0),
            changed: false,
            actuation_error: None,
            decide_time: Duration::ZERO,
        }
    }

    #[test]
    fn a_window_sums_energy_and_distance_and_averages_the_rest() {
        let mut w = TelemetryWindow::default();
        w.add(&report(1.0, 0.5, 1.0, 10.0));
        w.add(&report(3.0, 0.7, 0.5, 10.06));
        assert_eq!(w.elapsed(), Duration::from_millis(200));
        let c = w.close().expect("two ticks");
        assert!((c.energy.expect("measured") - (2.0 * 0.1 + 6.0 * 0.1)).abs() < 1e-9);
        assert!((c.distance - 0.06).abs() < 1e-9);
        assert!((c.cpu.expect("measured") - 2.0).abs() < 1e-9);
        assert_eq!(c.thr_min, Some(0.5));
        // The next period starts where this one ended.
        w.add(&report(1.0, 0.5, 1.0, 10.11));
        let c = w.close().expect("one tick");
        assert!((c.distance - 0.05).abs() < 1e-9);
        assert!(w.close().is_none());
    }

    #[test]
    fn a_reading_no_tick_measured_is_none_not_zero() {
        let dropped = |mut r: TickReport| {
            r.observation.throughput = None;
            r.observation.entropy = None;
            r.observation.cpu_power = Some(Watts(f64::NAN));
            r
        };
        let mut w = TelemetryWindow::default();
        w.add(&dropped(report(1.0, 0.5, 1.0, 10.0)));
        w.add(&dropped(report(1.0, 0.5, 1.0, 10.05)));
        let c = w.close().expect("two ticks");
        assert_eq!((c.thr, c.thr_min, c.entropy, c.cpu), (None, None, None, None));
        assert_eq!(c.energy, None, "no CPU power, no energy: a partial sum would understate it");
        assert!((c.distance - 0.05).abs() < 1e-9, "distance is still measured");
        assert_eq!(c.motor, Some(1.0));
        // One measured tick among dropped ones: the mean of what was measured.
        w.add(&dropped(report(1.0, 0.5, 1.0, 10.1)));
        w.add(&report(1.0, 0.5, 0.8, 10.15));
        let c = w.close().expect("two ticks");
        assert_eq!((c.thr, c.thr_min), (Some(0.8), Some(0.8)));
        assert_eq!(c.energy, None, "one tick without CPU power makes the period's energy unknown");
    }
}
