//! `fleet-agent calibrate`: a simulator profile fitted to a robot's measured energy surface.
//!
//! The surface is what the server serves at `GET /api/v1/robots/{id}/surface`: per cell of the
//! (frequency x speed) grid, the measured J/m and throughput. From those alone the model's
//! parameters are identifiable in groups, and each group is fitted by linear least squares:
//!
//! - on cells that lost events, 1 / throughput = E v / f with E = cycles per event x events per
//!   metre: the app's cost and the scene's density appear only as their product;
//! - on every cell, P = J/m x v = P0 + k V^3 + a v + b v^2 + dynamic, where P0 folds every constant
//!   draw (CPU idle, board, motor quiescent), k V^3 is the CPU's leakage, a v + b v^2 the motors,
//!   and the dynamic power is D V^2 v where the app keeps up (D = C x E) and (D / E) V^2 f where it
//!   is saturated. Lossy cells matter: in a busy scene only two or three speeds lose no event, too
//!   few to separate a v from b v^2.
//!
//! The voltages come from a base profile with the same frequency table (a robot's DVFS table is per
//! chip, read from its firmware). The fitted profile carries one app and the fitted environment one
//! segment, so that the product E is split as the base profile's cycles per event and the density
//! that makes it.

pub mod paper;

use crate::plant::sim::{App, Environment, Profile, Segment};
use crate::units::{Bits, Metres, Watts};
use serde::Deserialize;

/// A surface as the server serves it (fields the fit does not use are ignored).
#[derive(Debug, Clone, Deserialize)]
pub struct MeasuredSurface {
    pub app: String,
    #[serde(default)]
    pub entropy_from: f64,
    #[serde(default)]
    pub entropy_to: f64,
    pub throughput_min: f64,
    pub freqs_khz: Vec<u32>,
    pub speeds_mps: Vec<f64>,
    pub cells: Vec<MeasuredCell>,
}

/// One cell of a served surface.
#[derive(Debug, Clone, Deserialize)]
pub struct MeasuredCell {
    pub freq_khz: u32,
    pub speed_mps: f64,
    pub j_per_m: Option<f64>,
    pub throughput: Option<f64>,
}

/// A surface the fit cannot use.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CalibrateError {
    #[error("the base profile's frequencies ({base}) are not the surface's ({surface})")]
    Frequencies { base: String, surface: String },
    #[error("the surface's speeds ({surface}) are not the base profile's ({base})")]
    Speeds { base: String, surface: String },
    #[error("{what}: {needed} measured cells needed, {got} usable")]
    TooFewCells { what: &'static str, needed: usize, got: usize },
    #[error("the {what} fit is degenerate (the cells do not vary enough to separate its terms)")]
    Degenerate { what: &'static str },
    #[error("cell {freq_khz} kHz x {speed_mps} m/s: {problem}")]
    BadCell { freq_khz: u32, speed_mps: f64, problem: String },
}

/// How well the fitted model reproduces the surface it was fitted to.
#[derive(Debug, Clone, PartialEq)]
pub struct Residuals {
    /// Root mean square of (model J/m / measured J/m - 1) over the measured cells.
    pub j_per_m_rms: f64,
    /// Largest such relative error.
    pub j_per_m_max: f64,
    /// Root mean square of (model throughput - measured) over the cells that lost events.
    pub throughput_rms: f64,
    /// Cells used by each fit: power (all), capacity (those that lost events).
    pub cells: (usize, usize),
}

/// A fitted robot: its profile, the surveyed scene as an environment, and the residuals.
#[derive(Debug, Clone)]
pub struct Fit {
    pub profile: Profile,
    pub environment: Environment,
    pub residuals: Residuals,
}

/// Solves min |A x - y| by the normal equations (Gaussian elimination with partial pivoting);
/// `None` when the columns are (nearly) dependent.
fn least_squares(rows: &[Vec<f64>], y: &[f64]) -> Option<Vec<f64>> {
    let n = rows.first()?.len();
    let mut m = vec![vec![0.0; n + 1]; n];
    for (row, &yi) in rows.iter().zip(y) {
        for i in 0..n {
            for j in 0..n {
                m[i][j] += row[i] * row[j];
            }
            m[i][n] += row[i] * yi;
        }
    }
    let scale = (0..n).map(|i| m[i][i]).fold(0.0, f64::max);
    for col in 0..n {
        let pivot = (col..n).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        if m[pivot][col].abs() <= 1e-12 * scale.max(f64::MIN_POSITIVE) {
            return None;
        }
        m.swap(col, pivot);
        let pivot_row = m[col].clone();
        for (r, row) in m.iter_mut().enumerate() {
            if r != col {
                let f = row[col] / pivot_row[col];
                for (x, p) in row.iter_mut().zip(&pivot_row).skip(col) {
                    *x -= f * p;
                }
            }
        }
    }
    Some((0..n).map(|i| m[i][n] / m[i][i]).collect())
}

/// Fits `base` (for its voltages, grid, tick and motor lag) to `surface`.
pub fn fit_surface(base: &Profile, surface: &MeasuredSurface) -> Result<Fit, CalibrateError> {
    let freqs: Vec<u32> = base.grid.freqs.iter().map(|f| f.0).collect();
    if freqs != surface.freqs_khz {
        return Err(CalibrateError::Frequencies {
            base: format!("{freqs:?}"),
            surface: format!("{:?}", surface.freqs_khz),
        });
    }
    let speeds: Vec<f64> = base.grid.speeds.iter().map(|v| v.0).collect();
    if speeds.len() != surface.speeds_mps.len()
        || speeds.iter().zip(&surface.speeds_mps).any(|(a, b)| (a - b).abs() > 1e-9)
    {
        return Err(CalibrateError::Speeds {
            base: format!("{speeds:?}"),
            surface: format!("{:?}", surface.speeds_mps),
        });
    }
    // Every usable cell: (frequency index, speed level, speed, voltage, Hz, J/m, throughput).
    let mut cells = Vec::new();
    for c in &surface.cells {
        let (Some(j), Some(thr)) = (c.j_per_m, c.throughput) else { continue };
        let bad = |problem: &str| CalibrateError::BadCell {
            freq_khz: c.freq_khz,
            speed_mps: c.speed_mps,
            problem: problem.to_owned(),
        };
        let fi = freqs.iter().position(|&f| f == c.freq_khz).ok_or_else(|| bad("frequency not in the table"))?;
        let level = speeds
            .iter()
            .position(|&s| (s - c.speed_mps).abs() < 1e-9)
            .ok_or_else(|| bad("speed not a motor level"))?;
        if !(j.is_finite() && j > 0.0 && thr.is_finite() && thr > 0.0 && thr <= 1.0) {
            return Err(bad("J/m must be positive and throughput in (0, 1]"));
        }
        cells.push((fi, level, c.speed_mps, base.cpu.volts[fi], f64::from(c.freq_khz) * 1e3, j, thr));
    }
    let lossless = |thr: f64| thr >= 0.999;
    // Capacity first: on a cell that lost events the processed rate is the capacity, so
    // 1 / throughput = E v / f.
    let (capacity_rows, inverse): (Vec<Vec<f64>>, Vec<f64>) =
        cells.iter().filter(|c| !lossless(c.6)).map(|c| (vec![c.2 / c.4], 1.0 / c.6)).unzip();
    if capacity_rows.is_empty() {
        return Err(CalibrateError::TooFewCells { what: "capacity (cells that lost events)", needed: 1, got: 0 });
    }
    let e = least_squares(&capacity_rows, &inverse).ok_or(CalibrateError::Degenerate { what: "capacity" })?[0];
    // Then power over every cell: the CPU's dynamic part is D V^2 v where the app keeps up and,
    // saturated, (D / E) V^2 f.
    let (power_rows, power): (Vec<Vec<f64>>, Vec<f64>) = cells
        .iter()
        .map(|&(_, _, v, volts, hz, j, thr)| {
            let dynamic = if lossless(thr) { volts * volts * v } else { volts * volts * hz / e };
            (vec![1.0, volts.powi(3), v, v * v, dynamic], j * v)
        })
        .unzip();
    if power_rows.len() < 5 {
        return Err(CalibrateError::TooFewCells { what: "power", needed: 5, got: power_rows.len() });
    }
    let x = least_squares(&power_rows, &power).ok_or(CalibrateError::Degenerate { what: "power" })?;
    let (p0, k, a, b, d) = (x[0], x[1], x[2], x[3], x[4]);
    if !(e > 0.0 && d > 0.0) {
        return Err(CalibrateError::Degenerate { what: "dynamic power" });
    }
    let template =
        base.apps.iter().find(|app| app.name == surface.app).or(base.apps.first()).expect("validated: an app");
    let cycles = template.cycles_per_event;
    let events_per_metre = e / cycles;
    let mut profile = base.clone();
    profile.name = format!("{}-fitted-{}", base.name, surface.app);
    profile.noise = 0.0;
    profile.base_power = Watts::ZERO;
    profile.cpu.idle = Watts::ZERO;
    profile.cpu.ipc = vec![1.0; freqs.len()];
    profile.cpu.stall_s = 0.0;
    profile.cpu.leakage_w_per_v3 = k.max(0.0);
    profile.cpu.capacitance_f = d / e;
    profile.motor.p0 = Watts(p0.max(0.0));
    profile.motor.a = a.max(0.0);
    profile.motor.b = b.max(0.0);
    profile.camera = crate::plant::sim::CameraModel { speed_exponent: 1.0, max_rate: None };
    profile.apps = vec![App { name: surface.app.clone(), cycles_per_event: cycles }];
    let entropy = Bits(0.5 * (surface.entropy_from + surface.entropy_to));
    let environment = Environment {
        name: format!("surveyed-{}", surface.app),
        segments: vec![Segment { length: Metres(100.0), entropy, events_per_metre }],
    };
    // Residuals of the fitted model on the cells it was fitted to.
    let app = &profile.apps[0];
    let model = |fi: usize, level: usize| {
        crate::plant::sim::physics::steady(&profile, app, crate::control::Cell::new(fi, level), events_per_metre)
    };
    let rel: Vec<f64> = cells.iter().map(|&(fi, level, .., j, _)| model(fi, level).1 / j - 1.0).collect();
    let thr_errors: Vec<f64> =
        cells.iter().filter(|c| !lossless(c.6)).map(|&(fi, level, .., thr)| model(fi, level).0 - thr).collect();
    let rms = |x: &[f64]| (x.iter().map(|v| v * v).sum::<f64>() / x.len().max(1) as f64).sqrt();
    let residuals = Residuals {
        j_per_m_rms: rms(&rel),
        j_per_m_max: rel.iter().map(|v| v.abs()).fold(0.0, f64::max),
        throughput_rms: rms(&thr_errors),
        cells: (cells.len(), thr_errors.len()),
    };
    Ok(Fit { profile, environment, residuals })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn least_squares_recovers_a_plane_and_refuses_dependent_columns() {
        // y = 2 + 3 x1 - x2 on a grid.
        let (mut rows, mut y) = (Vec::new(), Vec::new());
        for i in 0..4 {
            for j in 0..3 {
                let (x1, x2) = (f64::from(i), f64::from(j) * 0.5);
                rows.push(vec![1.0, x1, x2]);
                y.push(2.0 + 3.0 * x1 - x2);
            }
        }
        let x = least_squares(&rows, &y).expect("solvable");
        for (got, want) in x.iter().zip([2.0, 3.0, -1.0]) {
            assert!((got - want).abs() < 1e-9, "{x:?}");
        }
        let dependent: Vec<Vec<f64>> = rows.iter().map(|r| vec![r[1], 2.0 * r[1]]).collect();
        assert_eq!(least_squares(&dependent, &y), None);
    }

    #[test]
    fn a_surface_of_another_grid_or_without_lossy_cells_is_refused_by_name() {
        let base = Profile::tx2();
        let cell = |f: u32, v: f64, thr: f64| MeasuredCell {
            freq_khz: f,
            speed_mps: v,
            j_per_m: Some(10.0),
            throughput: Some(thr),
        };
        let surface = MeasuredSurface {
            app: "corners".into(),
            entropy_from: 6.5,
            entropy_to: 7.0,
            throughput_min: 1.0,
            freqs_khz: base.grid.freqs.iter().map(|f| f.0).collect(),
            speeds_mps: base.grid.speeds.iter().map(|v| v.0).collect(),
            cells: (0..6).map(|i| cell(base.grid.freqs[i].0, base.grid.speeds[i].0, 1.0)).collect(),
        };
        let other = MeasuredSurface { freqs_khz: vec![1, 2], ..surface.clone() };
        assert!(matches!(fit_surface(&base, &other), Err(CalibrateError::Frequencies { .. })));
        let err = fit_surface(&base, &surface).expect_err("no lossy cell");
        assert!(err.to_string().contains("capacity"), "{err}");
        let mut bad = surface.clone();
        bad.cells[0].throughput = Some(1.5);
        assert!(
            matches!(fit_surface(&base, &bad), Err(CalibrateError::BadCell { .. })),
            "{:?}",
            fit_surface(&base, &bad)
        );
    }
}
