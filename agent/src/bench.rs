//! `fleet-agent bench`: controllers x environments x apps in simulated time.
//!
//! Every run drives the same seeded path; ratios compare policies of one run set side by side, so
//! the figures do not depend on how busy the machine is (only the decision timings do).

use crate::control::{self, ControlEvent, ControlParams, Controller, ControllerKind, Phase};
use crate::plant::sim::{Environment, Oracle, Profile, SimRobot};
use crate::runtime::Agent;
use serde::Serialize;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::time::Duration;

/// What to run.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    pub profile: Profile,
    pub environments: Vec<Environment>,
    pub apps: Vec<String>,
    pub controllers: Vec<ControllerKind>,
    pub seed: u64,
    /// Reading noise; `None` keeps the profile's.
    pub noise: Option<f64>,
    /// Print every controller event and probe to stderr.
    pub trace: bool,
}

/// Energy saved against each of the paper's baselines, in percent.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Savings {
    pub hs: f64,
    #[serde(rename = "as")]
    pub as_: f64,
    #[serde(rename = "as-star")]
    pub as_star: f64,
}

/// One controller on one path with one app.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RunReport {
    pub controller: String,
    pub environment: String,
    pub app: String,
    pub energy_j: f64,
    pub distance_m: f64,
    pub j_per_m: f64,
    /// Mission J/m over the oracle's on the same path (the search is part of the mission).
    pub ratio_to_oracle: f64,
    /// Configurations measured while searching.
    pub probes: u32,
    /// Seconds spent searching, summed over retunes.
    pub converge_s: f64,
    /// Fraction of ticks whose true throughput was below the minimum.
    pub below_throughput_fraction: f64,
    /// Mean true throughput over the mission's ticks (1: no event lost).
    pub throughput_mean: f64,
    /// Configuration changes after the first convergence.
    pub config_changes_after_converge: u32,
    pub savings_vs: Savings,
    /// Mean wall time of one controller decision, microseconds.
    pub decide_us_mean: f64,
    /// 99th percentile of one decision, microseconds.
    pub decide_us_p99: f64,
    /// Slowest decision of the mission, microseconds (includes any preemption by the OS).
    pub decide_us_max: f64,
    /// Median cost of the decisions that end a probe and plan the next step, microseconds: the
    /// controller's most expensive kind of tick.
    pub decide_us_planning_median: f64,
}

/// The whole bench.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct BenchReport {
    pub profile: String,
    pub seed: u64,
    pub noise: f64,
    pub runs: Vec<RunReport>,
}

/// Raw figures of one mission.
#[derive(Debug, Clone)]
struct Mission {
    energy_j: f64,
    distance_m: f64,
    probes: u32,
    search_s: f64,
    below_fraction: f64,
    throughput_mean: f64,
    changes_after_converge: u32,
    decide_ns: Vec<u64>,
    planning_ns: Vec<u64>,
}

/// A bench failure: an unknown app, mostly.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    Profile(#[from] crate::plant::sim::ProfileError),
    #[error("controller {0} could not be built")]
    Controller(ControllerKind),
    #[error(transparent)]
    Plant(#[from] crate::plant::PlantError),
}

/// The controller `kind` with its default parameters, the oracle built for `env` with `app`.
pub fn controller(
    kind: ControllerKind,
    profile: &Profile,
    app: &crate::plant::sim::App,
    env: &Environment,
) -> Result<Box<dyn Controller>, BenchError> {
    let params = ControlParams::defaults(&profile.grid, kind);
    if kind == ControllerKind::Oracle {
        return Ok(Box::new(Oracle::new(profile, app, env, params.throughput_min, false)));
    }
    control::build(&params, &profile.grid).ok_or(BenchError::Controller(kind))
}

fn mission(opts: &BenchOptions, env: &Environment, app: &str, kind: ControllerKind) -> Result<Mission, BenchError> {
    let profile = &opts.profile;
    let app_name = app;
    let app = profile.app(app)?.clone();
    let controller = controller(kind, profile, &app, env)?;
    let mut robot = SimRobot::new(profile.clone(), app, env.clone(), opts.seed, false);
    if let Some(n) = opts.noise {
        robot = robot.with_noise(n);
    }
    let tick = Duration::from_secs_f64(profile.tick_s);
    let throughput_min = ControlParams::defaults(&profile.grid, kind).throughput_min;
    let mut agent = Agent::new(robot, controller, tick)?;
    let length = env.length().0;
    // Generous cap: the whole path at the slowest level, ten times over.
    let max_ticks = (10.0 * length / profile.grid.speeds[0].0 / profile.tick_s) as u64;
    let (mut ticks, mut below, mut probes, mut searching) = (0u64, 0u64, 0u32, 0u64);
    let mut throughput_sum = 0.0;
    let (mut converged_once, mut changes) = (false, 0u32);
    let mut decide_ns = Vec::new();
    let mut planning_ns = Vec::new();
    while agent.plant().odometer().0 < length && ticks < max_ticks {
        let r = agent.step();
        ticks += 1;
        decide_ns.push(r.decide_time.as_nanos() as u64);
        throughput_sum += agent.plant().truth().throughput;
        if agent.plant().truth().throughput < throughput_min - 1e-9 {
            below += 1;
        }
        if opts.trace && !opts.controllers.contains(&kind) {
            // Only the controllers asked for are traced.
        } else if opts.trace {
            let at = agent.plant().odometer().0;
            for e in r.events().iter().filter(|e| !matches!(e, ControlEvent::InvalidReading { .. })) {
                eprintln!("{kind} {}/{app_name} {at:8.2} m  {e:?}", env.name);
            }
            if let Some(p) = r.probe() {
                eprintln!(
                    "{kind} {}/{app_name} {at:8.2} m  probe {:?} j/m {:.3} thr {:.3} feasible {} accepted {}",
                    env.name, p.cell, p.measurement.j_per_m.0, p.measurement.throughput, p.feasible, p.accepted
                );
            }
        }
        if r.probe().is_some() {
            probes += 1;
            planning_ns.push(r.decide_time.as_nanos() as u64);
        }
        if r.decision.phase == Phase::Searching || r.decision.phase == Phase::Starting {
            searching += 1;
        }
        if converged_once && r.changed {
            changes += 1;
        }
        if r.events().iter().any(|e| matches!(e, ControlEvent::Converged { .. })) {
            converged_once = true;
        }
        if kind == ControllerKind::Oracle || r.decision.phase == Phase::Fixed {
            converged_once = true;
        }
    }
    Ok(Mission {
        energy_j: agent.plant().total_energy().0,
        distance_m: agent.plant().odometer().0,
        probes,
        search_s: searching as f64 * profile.tick_s,
        below_fraction: below as f64 / ticks.max(1) as f64,
        throughput_mean: throughput_sum / ticks.max(1) as f64,
        changes_after_converge: changes,
        decide_ns,
        planning_ns,
    })
}

fn percentile(sorted: &[u64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i] as f64 / 1e3
}

/// Runs the bench. The oracle and the three baselines always run, since ratios and savings need them.
pub fn run(opts: &BenchOptions) -> Result<BenchReport, BenchError> {
    let mut needed = opts.controllers.clone();
    for k in [ControllerKind::Oracle, ControllerKind::Hs, ControllerKind::As, ControllerKind::AsStar] {
        if !needed.contains(&k) {
            needed.push(k);
        }
    }
    let mut runs = Vec::new();
    for env in &opts.environments {
        for app in &opts.apps {
            let mut done: HashMap<ControllerKind, Mission> = HashMap::new();
            for &k in &needed {
                done.insert(k, mission(opts, env, app, k)?);
            }
            let jpm = |k: ControllerKind| done[&k].energy_j / done[&k].distance_m;
            let oracle = jpm(ControllerKind::Oracle);
            for &k in &opts.controllers {
                let m = &done[&k];
                let j = jpm(k);
                let saving = |b: ControllerKind| 100.0 * (1.0 - j / jpm(b));
                let mut ns = m.decide_ns.clone();
                ns.sort_unstable();
                let mut planning = m.planning_ns.clone();
                planning.sort_unstable();
                runs.push(RunReport {
                    controller: k.as_str().to_owned(),
                    environment: env.name.clone(),
                    app: app.clone(),
                    energy_j: m.energy_j,
                    distance_m: m.distance_m,
                    j_per_m: j,
                    ratio_to_oracle: j / oracle,
                    probes: m.probes,
                    converge_s: m.search_s,
                    below_throughput_fraction: m.below_fraction,
                    throughput_mean: m.throughput_mean,
                    config_changes_after_converge: m.changes_after_converge,
                    savings_vs: Savings {
                        hs: saving(ControllerKind::Hs),
                        as_: saving(ControllerKind::As),
                        as_star: saving(ControllerKind::AsStar),
                    },
                    decide_us_mean: ns.iter().sum::<u64>() as f64 / ns.len().max(1) as f64 / 1e3,
                    decide_us_p99: percentile(&ns, 0.99),
                    decide_us_max: percentile(&ns, 1.0),
                    decide_us_planning_median: percentile(&planning, 0.5),
                });
            }
        }
    }
    Ok(BenchReport {
        profile: opts.profile.name.clone(),
        seed: opts.seed,
        noise: opts.noise.unwrap_or(opts.profile.noise),
        runs,
    })
}

/// The report as a text table, one row per run, then the decision cost per controller.
pub fn table(report: &BenchReport) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "profile {}  seed {}  noise {}", report.profile, report.seed, report.noise);
    let _ = writeln!(
        out,
        "{:<8} {:<17} {:<9} {:>8} {:>7} {:>7} {:>9} {:>7} {:>7} {:>7} {:>7} {:>7}",
        "env",
        "app",
        "ctrl",
        "J/m",
        "xoracle",
        "probes",
        "search_s",
        "below%",
        "changes",
        "vs_hs%",
        "vs_as%",
        "vs_as*%"
    );
    for r in &report.runs {
        let _ = writeln!(
            out,
            "{:<8} {:<17} {:<9} {:>8.3} {:>7.3} {:>7} {:>9.1} {:>7.2} {:>7} {:>7.1} {:>7.1} {:>7.1}",
            r.environment,
            r.app,
            r.controller,
            r.j_per_m,
            r.ratio_to_oracle,
            r.probes,
            r.converge_s,
            100.0 * r.below_throughput_fraction,
            r.config_changes_after_converge,
            r.savings_vs.hs,
            r.savings_vs.as_,
            r.savings_vs.as_star
        );
    }
    let mut by: Vec<(&str, f64, f64, f64, f64, usize)> = Vec::new();
    for r in &report.runs {
        match by.iter_mut().find(|(c, ..)| *c == r.controller) {
            Some(e) => {
                e.1 += r.decide_us_mean;
                e.2 = e.2.max(r.decide_us_p99);
                e.3 = e.3.max(r.decide_us_planning_median);
                e.4 = e.4.max(r.decide_us_max);
                e.5 += 1;
            }
            None => by.push((
                &r.controller,
                r.decide_us_mean,
                r.decide_us_p99,
                r.decide_us_planning_median,
                r.decide_us_max,
                1,
            )),
        }
    }
    let _ =
        writeln!(out, "decision cost (wall clock, this machine; the paper's unit takes 50 ms to find the optimum):");
    for (c, mean, p99, planning, max, n) in by {
        let _ = writeln!(
            out,
            "  {c:<9} mean {:.2} us  p99 {p99:.2} us  planning tick median {planning:.2} us (worst run)  max {max:.1} us (includes preemption)",
            mean / n as f64
        );
    }
    out
}
