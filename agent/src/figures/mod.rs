//! `fleet-agent figures`: the paper's figures, regenerated from simulated missions as SVG, and the
//! table of savings beside the paper's.
//!
//! Everything is measured the way a robot would measure it: the configuration spaces are surveys
//! (the `survey` controller on the simulated robot, every cell measured once), the bars are bench
//! missions, the traces are one mission's ticks. Seeded and noiseless, so the output is the same
//! bytes on every machine and a test can tell when the committed copies are stale.

mod draw;

use crate::bench::{self, BenchOptions, BenchReport};
use crate::control::{Cell, ControlParams, Controller, ControllerKind, Probe, Survey};
use crate::plant::PlantError;
use crate::plant::sim::{Environment, Profile, SimRobot, builtin_environments};
use crate::runtime::Agent;
use std::fmt::Write as _;
use std::time::Duration;

/// The paper's reported savings (mean over its three apps and three baselines), by environment.
pub const PAPER_SAVINGS: [(&str, f64); 3] = [("low", 50.5), ("medium", 41.0), ("high", 31.0)];
/// The policies the bars compare, in the order they are drawn.
pub const POLICIES: [ControllerKind; 6] = [
    ControllerKind::Hs,
    ControllerKind::As,
    ControllerKind::AsStar,
    ControllerKind::Paper,
    ControllerKind::Frontier,
    ControllerKind::Oracle,
];

/// A figure that could not be made.
#[derive(Debug, thiserror::Error)]
pub enum FiguresError {
    #[error(transparent)]
    Bench(#[from] bench::BenchError),
    #[error(transparent)]
    Plant(#[from] PlantError),
    #[error("cannot draw {figure}: {reason}")]
    Draw { figure: String, reason: String },
}

/// One measured cell of a configuration space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurveyedCell {
    pub cell: Cell,
    pub throughput: f64,
    pub j_per_m: f64,
    pub feasible: bool,
}

/// A surveyed configuration space of one app on one environment.
#[derive(Debug, Clone)]
pub struct Space {
    pub environment: String,
    pub app: String,
    pub cells: Vec<SurveyedCell>,
}

impl Space {
    /// Per motor level, the lowest frequency measured feasible: the frontier of the plateau.
    pub fn frontier(&self) -> Vec<SurveyedCell> {
        let mut by_level: Vec<SurveyedCell> = Vec::new();
        for c in self.cells.iter().filter(|c| c.feasible) {
            match by_level.iter_mut().find(|f| f.cell.level == c.cell.level) {
                Some(f) if c.cell.freq < f.cell.freq => *f = *c,
                Some(_) => {}
                None => by_level.push(*c),
            }
        }
        by_level.sort_by_key(|c| c.cell.level);
        by_level
    }

    /// The cheapest feasible cell measured.
    pub fn optimum(&self) -> Option<SurveyedCell> {
        self.cells.iter().filter(|c| c.feasible).min_by(|a, b| a.j_per_m.total_cmp(&b.j_per_m)).copied()
    }
}

/// One tick of a mission, for the power and speed trace.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TracePoint {
    pub t_s: f64,
    pub cpu_w: f64,
    pub motor_w: f64,
    pub speed_mps: f64,
}

/// Surveys `app` on the first segment of `env` with readings of relative noise `noise`: every cell
/// measured once, as an operator's survey does on a robot.
pub fn survey(profile: &Profile, app: &str, env: &Environment, noise: f64) -> Result<Space, FiguresError> {
    let a = profile.app(app).map_err(bench::BenchError::from)?.clone();
    let params = ControlParams::defaults(&profile.grid, ControllerKind::Survey);
    let survey = Survey::new(&profile.grid, params.settle, params.measure, params.throughput_min, params.safe);
    let total = profile.grid.freqs.len() * profile.grid.speeds.len();
    let first = Environment { name: env.name.clone(), segments: vec![env.segments[0].clone()] };
    let robot = SimRobot::new(profile.clone(), a, first, 1, true).with_noise(noise);
    let mut agent = Agent::new(robot, Box::new(survey), Duration::from_secs_f64(profile.tick_s))?;
    let mut cells = Vec::with_capacity(total);
    // A generous bound: every cell's arrival, settle and window, ten times over.
    for _ in 0..total * 1000 {
        let report = agent.step();
        if let Some(Probe { cell, measurement, feasible, .. }) = report.probe().copied() {
            cells.push(SurveyedCell {
                cell,
                throughput: measurement.throughput,
                j_per_m: measurement.j_per_m.0,
                feasible,
            });
        }
        if cells.len() == total {
            break;
        }
    }
    Ok(Space { environment: env.name.clone(), app: app.to_owned(), cells })
}

/// The power and speed of `kind` driving `app` over `env`, tick by tick.
pub fn trace(
    profile: &Profile,
    app: &str,
    env: &Environment,
    kind: ControllerKind,
) -> Result<Vec<TracePoint>, FiguresError> {
    let a = profile.app(app).map_err(bench::BenchError::from)?.clone();
    let controller: Box<dyn Controller> = bench::controller(kind, profile, &a, env)?;
    let robot = SimRobot::new(profile.clone(), a, env.clone(), 1, false).with_noise(0.0);
    let tick = Duration::from_secs_f64(profile.tick_s);
    let mut agent = Agent::new(robot, controller, tick)?;
    let mut points = Vec::new();
    let length = env.length().0;
    let max_ticks = (10.0 * length / profile.grid.speeds[0].0 / profile.tick_s) as usize;
    let (mut ticks, mut held, mut last) = (0usize, None::<TracePoint>, None::<TracePoint>);
    while agent.plant().odometer().0 < length && ticks < max_ticks {
        agent.step();
        let truth = agent.plant().truth();
        let Some(s) = truth.state else { continue };
        ticks += 1;
        let point = TracePoint {
            t_s: ticks as f64 * profile.tick_s,
            cpu_w: s.cpu_w,
            motor_w: s.motor_w,
            speed_mps: truth.speed.0,
        };
        // Steady stretches are drawn from their ends: a point is kept when anything moved by more
        // than 0.5 % or ten seconds passed (the figure stays a few kilobytes, the steps stay sharp).
        let moved = |a: f64, b: f64| (a - b).abs() > 0.005 * a.abs().max(b.abs()).max(1e-9);
        let keep = held.is_none_or(|h: TracePoint| {
            moved(h.cpu_w, point.cpu_w)
                || moved(h.motor_w, point.motor_w)
                || moved(h.speed_mps, point.speed_mps)
                || point.t_s - h.t_s >= 10.0
        });
        if keep {
            if let Some(prev) = last.filter(|p: &TracePoint| held.is_some_and(|h| h.t_s < p.t_s)) {
                points.push(prev);
            }
            points.push(point);
            held = Some(point);
        }
        last = Some(point);
    }
    points.extend(last.filter(|p| held.is_some_and(|h| h.t_s < p.t_s)));
    Ok(points)
}

/// The built-in environments the paper reports on (low, medium, high), in its order.
fn paper_environments() -> Vec<Environment> {
    builtin_environments().into_iter().filter(|e| PAPER_SAVINGS.iter().any(|(n, _)| *n == e.name)).collect()
}

/// Every policy on every stationary environment and app of `profile`, noiseless.
pub fn missions(profile: &Profile) -> Result<BenchReport, FiguresError> {
    let environments = paper_environments();
    let opts = BenchOptions {
        profile: profile.clone(),
        environments,
        apps: profile.apps.iter().map(|a| a.name.clone()).collect(),
        controllers: POLICIES.to_vec(),
        seed: 1,
        noise: Some(0.0),
        trace: false,
    };
    Ok(bench::run(&opts)?)
}

/// Energy saved by `controller`, mean over the apps and then over the three baselines, per
/// environment of the report (in its order).
pub fn savings(report: &BenchReport, controller: &str) -> Vec<(String, f64)> {
    let mut out: Vec<(String, f64, usize)> = Vec::new();
    for r in report.runs.iter().filter(|r| r.controller == controller) {
        let s = (r.savings_vs.hs + r.savings_vs.as_ + r.savings_vs.as_star) / 3.0;
        match out.iter_mut().find(|(e, ..)| *e == r.environment) {
            Some(e) => {
                e.1 += s;
                e.2 += 1;
            }
            None => out.push((r.environment.clone(), s, 1)),
        }
    }
    out.into_iter().map(|(e, s, n)| (e, s / n as f64)).collect()
}

/// The savings table in markdown: the paper's, then each controller's on `profile`.
pub fn savings_table(profile: &Profile, report: &BenchReport) -> String {
    let mut out = String::new();
    let envs: Vec<&str> = PAPER_SAVINGS.iter().map(|(e, _)| *e).collect();
    let _ = writeln!(out, "Energy saved against the paper's baselines (HS, AS, AS*), mean over the apps and the three");
    let _ = writeln!(out, "baselines, on the `{}` profile (noiseless, seed 1):", profile.name);
    let _ = writeln!(out);
    let _ = writeln!(out, "| saved vs baselines | {} |", envs.join(" | "));
    let _ = writeln!(out, "|---|{}", "---|".repeat(envs.len()));
    let paper: Vec<String> = PAPER_SAVINGS.iter().map(|(_, s)| format!("{s:.1} %")).collect();
    let _ = writeln!(out, "| the paper's reported result | {} |", paper.join(" | "));
    for (label, controller) in [("`frontier`", "frontier"), ("`paper` (Algorithm 1)", "paper"), ("oracle", "oracle")] {
        let row = savings(report, controller);
        let cells: Vec<String> = envs
            .iter()
            .map(|e| row.iter().find(|(n, _)| n == e).map_or("-".to_owned(), |(_, s)| format!("{s:+.1} %")))
            .collect();
        let _ = writeln!(out, "| {label} here | {} |", cells.join(" | "));
    }
    out
}

/// Every figure of `profile`: (file name, contents).
pub fn render_all(profile: &Profile) -> Result<Vec<(String, String)>, FiguresError> {
    let mut files = Vec::new();
    let envs = paper_environments();
    let mut spaces = Vec::new();
    for env in &envs {
        for app in &profile.apps {
            let space = survey(profile, &app.name, env, 0.0)?;
            files.push((format!("space-{}-{}.svg", env.name, app.name), draw::space(profile, &space)?));
            spaces.push(space);
        }
    }
    for env in &envs {
        let of_env: Vec<&Space> = spaces.iter().filter(|s| s.environment == env.name).collect();
        files.push((format!("frontier-{}.svg", env.name), draw::frontier(profile, &env.name, &of_env)?));
    }
    let report = missions(profile)?;
    files.push(("throughput.svg".to_owned(), draw::throughput(&report)?));
    files.push(("energy.svg".to_owned(), draw::energy(&report)?));
    let mixed = builtin_environments().into_iter().find(|e| e.name == "mixed").expect("built in");
    let app = profile.apps.last().expect("validated: at least one app").name.clone();
    let points = trace(profile, &app, &mixed, ControllerKind::Frontier)?;
    files.push(("mission.svg".to_owned(), draw::mission(&points, &app, &mixed.name)?));
    files.push(("savings.md".to_owned(), savings_table(profile, &report)));
    let fit = crate::calibrate::paper::fit(profile);
    files.push(("paper-fit.md".to_owned(), crate::calibrate::paper::report(profile, &fit)));
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_survey_measures_every_cell_and_its_frontier_holds_the_optimum() {
        let p = Profile::tx2();
        let env = &builtin_environments()[1];
        let space = survey(&p, "corners", env, 0.0).expect("surveyed");
        assert_eq!(space.cells.len(), 12 * 13);
        let opt = space.optimum().expect("something is feasible");
        let frontier = space.frontier();
        assert!(frontier.iter().any(|c| c.cell == opt.cell), "the optimum is on the frontier");
        // The model's optimum is the survey's: the survey measures what the physics says.
        let truth =
            crate::plant::sim::optimum(&p, p.app("corners").expect("app"), env.segments[0].events_per_metre, 1.0);
        assert_eq!(opt.cell, truth);
    }

    #[test]
    fn the_savings_table_puts_the_papers_figures_beside_ours() {
        let report = missions(&Profile::tx2()).expect("missions");
        let table = savings_table(&Profile::tx2(), &report);
        assert!(table.contains("| the paper's reported result | 50.5 % | 41.0 % | 31.0 % |"), "{table}");
        for row in ["`frontier` here", "`paper` (Algorithm 1) here", "oracle here"] {
            assert!(table.contains(row), "{table}");
        }
        let ours = savings(&report, "frontier");
        assert_eq!(ours.len(), 3);
        assert!(ours.iter().all(|(_, s)| s.is_finite()));
    }
}
