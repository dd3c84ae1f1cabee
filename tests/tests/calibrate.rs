//! The calibration round trip: a robot's missions surveyed, the surface served the way the server
//! serves it, a profile fitted back, and the fitted profile's optimum as good as the original's.

use agent::calibrate::{MeasuredSurface, fit_surface};
use agent::control::Cell;
use agent::figures::survey;
use agent::plant::sim::{Profile, builtin_environments, optimum, physics};
use server::analysis;
use server::db::queries::CellRow;

/// The server's JSON for a surveyed space: its cells through `analysis::surface`, as the
/// `/api/v1/robots/{id}/surface` handler builds them.
fn served(profile: &Profile, space: &agent::figures::Space, entropy: f64) -> String {
    let freqs: Vec<u32> = profile.grid.freqs.iter().map(|f| f.0).collect();
    let speeds: Vec<f64> = profile.grid.speeds.iter().map(|v| v.0).collect();
    let rows: Vec<CellRow> = space
        .cells
        .iter()
        .map(|c| CellRow {
            freq_khz: i64::from(freqs[c.cell.freq]),
            speed_mps: speeds[c.cell.level],
            j_per_m: c.j_per_m,
            j_per_m_sq: c.j_per_m * c.j_per_m,
            throughput: c.throughput,
            samples: 1,
        })
        .collect();
    let cells = analysis::surface(&freqs, &speeds, &rows, 1.0);
    let scene = analysis::Scene { from: entropy, to: entropy, probes: rows.len() };
    serde_json::json!({
        "robot": "r1", "app": space.app, "entropy_from": scene.from, "entropy_to": scene.to, "throughput_min": 1.0,
        "freqs_khz": freqs, "speeds_mps": speeds, "cells": cells, "optimum": null, "scenes": [scene],
    })
    .to_string()
}

#[test]
fn a_surveyed_robot_fitted_back_has_the_same_optimum_within_1_percent() {
    let original = Profile::tx2();
    let mut report = Vec::new();
    for noise in [0.0, 0.02] {
        for env in builtin_environments().into_iter().filter(|e| e.name != "mixed") {
            for app in &original.apps {
                let space = survey(&original, &app.name, &env, noise).expect("surveyed");
                let json = served(&original, &space, env.segments[0].entropy.0);
                let surface: MeasuredSurface = serde_json::from_str(&json).expect("the served surface parses");
                let fit = fit_surface(&original, &surface).expect("fits");
                let epm = env.segments[0].events_per_metre;
                let truth_cell = optimum(&original, app, epm, 1.0);
                let (_, truth) = physics::steady(&original, app, truth_cell, epm);
                let fitted_app = &fit.profile.apps[0];
                let fitted_epm = fit.environment.segments[0].events_per_metre;
                let fitted_cell: Cell = optimum(&fit.profile, fitted_app, fitted_epm, 1.0);
                let (_, predicted) = physics::steady(&fit.profile, fitted_app, fitted_cell, fitted_epm);
                // What the fitted optimum really costs, and whether it really loses no event.
                let (thr, real) = physics::steady(&original, app, fitted_cell, epm);
                let line = format!(
                    "noise {noise} {} {}: optimum {truth_cell:?} {truth:.3} J/m; fitted {fitted_cell:?} predicts {predicted:.3}, really {real:.3} (throughput {thr:.4}); residual rms {:.4}",
                    env.name, app.name, fit.residuals.j_per_m_rms
                );
                let ok =
                    (predicted / truth - 1.0).abs() <= 0.01 && (real / truth - 1.0).abs() <= 0.01 && thr >= 1.0 - 1e-9;
                report.push((ok, line));
            }
        }
    }
    let text: Vec<String> = report.iter().map(|(ok, l)| format!("{} {l}", if *ok { "ok  " } else { "FAIL" })).collect();
    println!("{}", text.join("\n"));
    assert!(report.iter().all(|(ok, _)| *ok), "\n{}", text.join("\n"));
}
