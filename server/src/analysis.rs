//! The numbers the API serves that are more than a query: the energy surface with its frontier and
//! optimum, mission estimates, and report savings against the HS baseline. Pure functions.

use crate::db::queries::{CellRow, ReportRow};

/// Width of an entropy bin of the surface (bits): between the paper's environments' spacing
/// (0.8 bits) and the default retune threshold (0.25 bits).
pub const ENTROPY_BIN: f64 = 0.5;

/// The bin `[lo, hi)` that holds `entropy`.
pub fn entropy_bin(entropy: f64) -> (f64, f64) {
    let lo = (entropy / ENTROPY_BIN).floor() * ENTROPY_BIN;
    (lo, lo + ENTROPY_BIN)
}

/// A cell of the surface as served.
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct SurfaceCell {
    pub freq_khz: u32,
    pub speed_mps: f64,
    pub j_per_m: Option<f64>,
    pub throughput: Option<f64>,
    pub samples: i64,
    pub feasible: Option<bool>,
    pub frontier: bool,
    pub optimum: bool,
}

/// The whole grid with what was measured, the frontier (per speed, the lowest feasible measured
/// frequency) and the optimum (the cheapest feasible measured cell).
pub fn surface(freqs: &[u32], speeds: &[f64], rows: &[CellRow], throughput_min: f64) -> Vec<SurfaceCell> {
    let find = |f: u32, s: f64| rows.iter().find(|r| r.freq_khz == i64::from(f) && (r.speed_mps - s).abs() < 1e-6);
    let mut cells: Vec<SurfaceCell> = Vec::with_capacity(freqs.len() * speeds.len());
    for &s in speeds {
        for &f in freqs {
            let r = find(f, s);
            cells.push(SurfaceCell {
                freq_khz: f,
                speed_mps: s,
                j_per_m: r.map(|r| r.j_per_m),
                throughput: r.map(|r| r.throughput),
                samples: r.map_or(0, |r| r.samples),
                feasible: r.map(|r| r.throughput >= throughput_min - 1e-9),
                frontier: false,
                optimum: false,
            });
        }
    }
    for &s in speeds {
        if let Some(c) = cells
            .iter_mut()
            .filter(|c| (c.speed_mps - s).abs() < 1e-9 && c.feasible == Some(true))
            .min_by_key(|c| c.freq_khz)
        {
            c.frontier = true;
        }
    }
    if let Some(best) = cells
        .iter_mut()
        .filter(|c| c.feasible == Some(true))
        .min_by(|a, b| a.j_per_m.unwrap_or(f64::MAX).total_cmp(&b.j_per_m.unwrap_or(f64::MAX)))
    {
        best.optimum = true;
    }
    cells
}

/// Where an estimate comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum EstimateSource {
    /// The optimum measured in the entropy bin asked for.
    MeasuredCell,
    /// Linear in entropy between the optima of the nearest measured bins on either side.
    Interpolated,
    /// No probe near: the robot's recent telemetry J/m.
    Model,
}

/// A mission-leg estimate.
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct Estimate {
    pub freq_khz: Option<u32>,
    pub speed_mps: f64,
    pub j_per_m: f64,
    pub energy_j: f64,
    pub duration_s: f64,
    pub source: EstimateSource,
}

/// The optimum of one bin: (entropy centre, freq, speed, J/m).
pub type BinOptimum = (f64, u32, f64, f64);

/// Estimates a leg of `distance_m` at `entropy` from per-bin optima, else from `recent`
/// (J/m, speed) of telemetry.
pub fn estimate(entropy: f64, distance_m: f64, optima: &[BinOptimum], recent: Option<(f64, f64)>) -> Option<Estimate> {
    let (lo, hi) = entropy_bin(entropy);
    let leg = |freq: Option<u32>, speed: f64, jpm: f64, source| Estimate {
        freq_khz: freq,
        speed_mps: speed,
        j_per_m: jpm,
        energy_j: jpm * distance_m,
        duration_s: if speed > 0.0 { distance_m / speed } else { f64::INFINITY },
        source,
    };
    if let Some(&(_, f, s, j)) = optima.iter().find(|(c, ..)| *c >= lo && *c < hi) {
        return Some(leg(Some(f), s, j, EstimateSource::MeasuredCell));
    }
    let below = optima.iter().filter(|(c, ..)| *c < entropy).max_by(|a, b| a.0.total_cmp(&b.0));
    let above = optima.iter().filter(|(c, ..)| *c > entropy).min_by(|a, b| a.0.total_cmp(&b.0));
    if let (Some(a), Some(b)) = (below, above) {
        let t = (entropy - a.0) / (b.0 - a.0);
        let j = a.3 + t * (b.3 - a.3);
        let s = a.2 + t * (b.2 - a.2);
        let f = if t < 0.5 { a.1 } else { b.1 };
        return Some(leg(Some(f), s, j, EstimateSource::Interpolated));
    }
    recent.map(|(j, s)| leg(None, s, j, EstimateSource::Model))
}

/// A report group as served.
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct ReportGroup {
    pub key: String,
    pub energy_j: f64,
    pub distance_m: f64,
    pub j_per_m: Option<f64>,
    pub mean_throughput: Option<f64>,
    pub time_below_throughput_s: f64,
    /// What the HS baseline (max speed, max frequency) would spend on the same distance.
    pub baseline_hs_energy_j: Option<f64>,
    pub savings_pct: Option<f64>,
}

/// A report row with its baseline J/m (if one was measured for the group).
/// J/m, the baseline and the savings are over the distance whose energy was measured; the mean
/// throughput over the samples that measured it (an unmeasured reading is unknown, never 0).
pub fn report_group(row: &ReportRow, baseline_j_per_m: Option<f64>) -> ReportGroup {
    let jpm = (row.energy_distance_m > 0.0).then(|| row.energy_j / row.energy_distance_m);
    let baseline = baseline_j_per_m.map(|b| b * row.energy_distance_m);
    ReportGroup {
        key: row.key.clone(),
        energy_j: row.energy_j,
        distance_m: row.distance_m,
        j_per_m: jpm,
        mean_throughput: (row.throughput_samples > 0).then(|| row.throughput_sum / row.throughput_samples as f64),
        time_below_throughput_s: row.below_ms as f64 / 1000.0,
        baseline_hs_energy_j: baseline,
        savings_pct: baseline.filter(|b| *b > 0.0).map(|b| 100.0 * (1.0 - row.energy_j / b)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(f: i64, s: f64, j: f64, thr: f64) -> CellRow {
        CellRow { freq_khz: f, speed_mps: s, j_per_m: j, throughput: thr, samples: 2 }
    }

    #[test]
    fn the_surface_marks_the_frontier_and_the_optimum() {
        let rows = [
            cell(100, 0.1, 30.0, 1.0),
            cell(200, 0.1, 32.0, 1.0),
            cell(100, 0.2, 20.0, 0.8),
            cell(200, 0.2, 22.0, 1.0),
        ];
        let s = surface(&[100, 200], &[0.1, 0.2], &rows, 1.0);
        assert_eq!(s.len(), 4);
        let get = |f: u32, v: f64| s.iter().find(|c| c.freq_khz == f && c.speed_mps == v).expect("cell");
        assert!(get(100, 0.1).frontier && !get(200, 0.1).frontier);
        assert!(get(200, 0.2).frontier && get(100, 0.2).feasible == Some(false));
        assert!(get(200, 0.2).optimum, "cheapest feasible");
        assert!(!get(100, 0.2).optimum, "cheaper but loses events");
    }

    #[test]
    fn estimates_prefer_measured_then_interpolated_then_model() {
        let optima = [(5.75, 600, 0.5, 8.0), (7.25, 1200, 0.2, 14.0)];
        let e = estimate(5.8, 100.0, &optima, None).expect("measured");
        assert_eq!(e.source, EstimateSource::MeasuredCell);
        assert_eq!(e.energy_j, 800.0);
        assert_eq!(e.duration_s, 200.0);
        let e = estimate(6.5, 100.0, &optima, None).expect("interpolated");
        assert_eq!(e.source, EstimateSource::Interpolated);
        assert!((e.j_per_m - 11.0).abs() < 1e-9);
        let e = estimate(9.0, 10.0, &[], Some((12.0, 0.3))).expect("model");
        assert_eq!(e.source, EstimateSource::Model);
        assert!(estimate(9.0, 10.0, &[], None).is_none());
    }

    #[test]
    fn savings_follow_from_the_baseline() {
        let row = ReportRow {
            key: "r".into(),
            energy_j: 600.0,
            distance_m: 60.0,
            energy_distance_m: 50.0,
            samples: 5,
            throughput_sum: 3.8,
            throughput_samples: 4,
            below_ms: 1000,
            throughput_ms: 4000,
            duration_ms: 5000,
        };
        // One sample measured neither energy nor throughput: J/m and the mean leave it out.
        let g = report_group(&row, Some(20.0));
        assert_eq!(g.j_per_m, Some(12.0));
        assert_eq!(g.baseline_hs_energy_j, Some(1000.0));
        assert!((g.savings_pct.expect("savings") - 40.0).abs() < 1e-9);
        assert_eq!(g.time_below_throughput_s, 1.0);
        assert!((g.mean_throughput.expect("mean") - 0.95).abs() < 1e-9);
    }
}
