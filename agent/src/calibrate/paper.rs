//! `fleet-agent calibrate --to-paper`: the built-in robot's free parameters fitted to the paper's
//! published numbers, to show what those numbers imply physically.
//!
//! Two parameters are free: one scale on every app's cycles per event (the paper gives no cycle
//! counts; the scale keeps the apps' ratios) and the motor's quadratic term `b` (the only motor
//! number without a source). They are fitted by least squares, on a grid and then finer grids around
//! its best point, to the paper's nine baseline throughputs (HS, AS, AS* per environment, mean over
//! the apps) and its three savings (mean over the apps and the three baselines), in the steady state
//! of the model (what a mission converges to). The residuals say what the model cannot reproduce.

use crate::control::Cell;
use crate::plant::sim::{Profile, builtin_environments, optimum, physics};

/// The paper's Table: (environment, throughput HS, AS, AS*, energy saved %).
pub const PAPER: [(&str, [f64; 3], f64); 3] =
    [("low", [0.36, 0.60, 0.73], 50.5), ("medium", [0.23, 0.50, 0.63], 41.0), ("high", [0.10, 0.40, 0.54], 31.0)];

/// What a profile gives for each of the paper's numbers.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperFigures {
    /// Per environment of [`PAPER`]: baseline throughputs (HS, AS, AS*), mean over the apps.
    pub throughputs: Vec<[f64; 3]>,
    /// Per environment: energy the optimum saves against the baselines, percent.
    pub savings: Vec<f64>,
    /// (environment, app) pairs whose J/m along the frontier has one interior minimum.
    pub interior_minima: usize,
    /// Pairs checked.
    pub pairs: usize,
}

/// The fitted profile, its figures and the squared error of the fit.
#[derive(Debug, Clone)]
pub struct PaperFit {
    pub profile: Profile,
    pub figures: PaperFigures,
    pub cycles_scale: f64,
    pub error: f64,
}

fn baselines(p: &Profile) -> [Cell; 3] {
    let g = &p.grid;
    [
        Cell::new(g.max_freq(), g.max_level()),
        Cell::new(g.max_freq(), g.mid_level()),
        Cell::new(g.mid_freq(), g.mid_level()),
    ]
}

/// The paper's numbers as `p` reproduces them in the steady state.
pub fn figures(p: &Profile) -> PaperFigures {
    let envs = builtin_environments();
    let (mut throughputs, mut savings, mut interior, mut pairs) = (Vec::new(), Vec::new(), 0, 0);
    for (name, _, _) in PAPER {
        let Some(env) = envs.iter().find(|e| e.name == name) else { continue };
        let epm = env.segments[0].events_per_metre;
        let mut thr = [0.0; 3];
        let mut saved = 0.0;
        for app in &p.apps {
            let best = optimum(p, app, epm, 1.0);
            let (_, j_best) = physics::steady(p, app, best, epm);
            for (k, cell) in baselines(p).into_iter().enumerate() {
                let (t, j) = physics::steady(p, app, cell, epm);
                thr[k] += t / p.apps.len() as f64;
                saved += 100.0 * (1.0 - j_best / j) / (3 * p.apps.len()) as f64;
            }
            // J/m along the frontier: falls, then rises (one interior minimum).
            let frontier: Vec<f64> = (0..p.grid.speeds.len())
                .filter_map(|level| {
                    (0..p.grid.freqs.len())
                        .map(|f| physics::steady(p, app, Cell::new(f, level), epm))
                        .find(|(t, _)| *t >= 1.0)
                        .map(|(_, j)| j)
                })
                .collect();
            pairs += 1;
            if frontier.is_empty() {
                continue;
            }
            let at = frontier.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).map_or(0, |(i, _)| i);
            let falls = frontier[..=at].windows(2).all(|w| w[1] <= w[0]);
            let rises = frontier[at..].windows(2).all(|w| w[1] >= w[0]);
            if frontier.len() >= 3 && at > 0 && at + 1 < frontier.len() && falls && rises {
                interior += 1;
            }
        }
        throughputs.push(thr);
        savings.push(saved);
    }
    PaperFigures { throughputs, savings, interior_minima: interior, pairs }
}

/// Squared error of `f` against the paper (throughputs as fractions, savings as fractions).
pub fn error(f: &PaperFigures) -> f64 {
    let mut e = 0.0;
    for (i, (_, thr, saved)) in PAPER.iter().enumerate() {
        if let (Some(got), Some(s)) = (f.throughputs.get(i), f.savings.get(i)) {
            e += got.iter().zip(thr).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
            e += ((s - saved) / 100.0).powi(2);
        }
    }
    e
}

fn with(base: &Profile, scale: f64, b: f64) -> Profile {
    let mut p = base.clone();
    for (app, original) in p.apps.iter_mut().zip(&base.apps) {
        app.cycles_per_event = original.cycles_per_event * scale;
    }
    p.motor.b = b;
    p
}

/// Fits the cycles scale and the motor's `b` of `base` to the paper.
pub fn fit(base: &Profile) -> PaperFit {
    // (scale, b) on a geometric grid, then twice on finer grids around the best point.
    let (mut lo, mut hi) = ([0.2f64.ln(), 0.5f64.ln()], [5.0f64.ln(), 200.0f64.ln()]);
    let mut best = (f64::INFINITY, 1.0, base.motor.b);
    for steps in [40, 15, 15] {
        for i in 0..=steps {
            for j in 0..=steps {
                let s = (lo[0] + (hi[0] - lo[0]) * f64::from(i) / f64::from(steps)).exp();
                let b = (lo[1] + (hi[1] - lo[1]) * f64::from(j) / f64::from(steps)).exp();
                let e = error(&figures(&with(base, s, b)));
                if e < best.0 {
                    best = (e, s, b);
                }
            }
        }
        let (ds, db) = ((hi[0] - lo[0]) / f64::from(steps), (hi[1] - lo[1]) / f64::from(steps));
        lo = [best.1.ln() - 2.0 * ds, best.2.ln() - 2.0 * db];
        hi = [best.1.ln() + 2.0 * ds, best.2.ln() + 2.0 * db];
    }
    let mut profile = with(base, best.1, best.2);
    profile.name = "paper-fit".to_owned();
    PaperFit { figures: figures(&profile), profile, cycles_scale: best.1, error: best.0 }
}

/// The fitted profile as the file `agent/profiles/paper-fit.toml` ships it.
pub fn profile_file(base: &Profile, fit: &PaperFit) -> String {
    format!(
        "# Generated by `fleet-agent calibrate --to-paper --out agent/profiles` from the `{}` profile: its\n\
         # cycles per event scaled by {:.4} and its motor's b fitted to the paper's published throughputs and\n\
         # savings. Not a physical robot: see the README (Reproducing the paper) for what it implies.\n{}",
        base.name,
        fit.cycles_scale,
        fit.profile.to_toml()
    )
}

/// The fit beside the base profile and the paper, as a markdown table, plus what it implies.
pub fn report(base: &Profile, fit: &PaperFit) -> String {
    let ours = figures(base);
    let mut out = String::from("| | paper | ");
    out += &format!("`{}` | `paper-fit` |\n|---|---|---|---|\n", base.name);
    let labels = ["HS", "AS", "AS*"];
    for (i, (env, thr, saved)) in PAPER.iter().enumerate() {
        for (k, label) in labels.iter().enumerate() {
            out += &format!(
                "| {env}: throughput {label} | {:.2} | {:.2} | {:.2} |\n",
                thr[k], ours.throughputs[i][k], fit.figures.throughputs[i][k]
            );
        }
        out += &format!(
            "| {env}: energy saved | {saved:.1} % | {:+.1} % | {:+.1} % |\n",
            ours.savings[i], fit.figures.savings[i]
        );
    }
    out += &format!(
        "| one interior minimum along the frontier | every app | {} of {} | {} of {} |\n",
        ours.interior_minima, ours.pairs, fit.figures.interior_minima, fit.figures.pairs
    );
    let rms = |f: &PaperFigures| {
        let thr: Vec<f64> = PAPER
            .iter()
            .zip(&f.throughputs)
            .flat_map(|((_, paper, _), got)| paper.iter().zip(got).map(|(p, g)| g - p))
            .collect();
        let saved: Vec<f64> = PAPER.iter().zip(&f.savings).map(|((_, _, p), g)| g - p).collect();
        let root = |x: &[f64]| (x.iter().map(|v| v * v).sum::<f64>() / x.len().max(1) as f64).sqrt();
        (root(&thr), root(&saved))
    };
    let (base_thr, base_saved) = rms(&ours);
    let (fit_thr, fit_saved) = rms(&fit.figures);
    out += &format!(
        "| residual, rms: throughput; savings | - | {base_thr:.2}; {base_saved:.1} points | {fit_thr:.2}; {fit_saved:.1} points |\n"
    );
    let top = base.grid.speeds.last().map_or(0.0, |v| v.0);
    let motor = |p: &Profile| p.motor.p0.0 + p.motor.a * top + p.motor.b * top * top;
    out += &format!(
        "| motor b (W/(m/s)^2); motor power at {top} m/s | - | {:.1}; {:.1} W | {:.1}; {:.1} W |\n",
        base.motor.b,
        motor(base),
        fit.profile.motor.b,
        motor(&fit.profile)
    );
    out += &format!(
        "| cycles per event ({}) | - | {} | {} |\n",
        base.apps.iter().map(|a| a.name.as_str()).collect::<Vec<_>>().join(", "),
        base.apps.iter().map(|a| format!("{:.0}", a.cycles_per_event)).collect::<Vec<_>>().join(", "),
        fit.profile.apps.iter().map(|a| format!("{:.0}", a.cycles_per_event)).collect::<Vec<_>>().join(", ")
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fit_is_closer_to_the_paper_than_the_base_and_says_what_it_implies() {
        let base = Profile::tx2();
        let fit = fit(&base);
        let before = error(&figures(&base));
        assert!(fit.error < before, "fitted {} vs base {before}", fit.error);
        // The savings are what the motor's b buys: the fitted motor is stronger than the base's.
        assert!(fit.profile.motor.b > base.motor.b, "{}", fit.profile.motor.b);
        let table = report(&base, &fit);
        assert!(table.contains("| low: energy saved | 50.5 % |"), "{table}");
        assert!(table.contains("motor power at 1.5 m/s"), "{table}");
        assert!(table.contains("| residual, rms: throughput; savings |"), "{table}");
        // AS* can never beat AS here: capacity does not fall with frequency.
        for thr in &fit.figures.throughputs {
            assert!(thr[2] <= thr[1] + 1e-12, "{thr:?}");
        }
    }
}
