//! Energy reports: the one query REST (JSON, CSV) and the dashboard page are views of. Every figure
//! is summed from the rollups, which equal the stored rows.

use super::Fleet;
use crate::analysis::{self, ReportGroup};
use crate::db::DbError;
use crate::db::queries::{GroupBy, ReportRow};
use std::collections::HashMap;

/// A report: one group per key and the total.
#[derive(Debug, Clone, PartialEq)]
pub struct EnergyReport {
    pub groups: Vec<ReportGroup>,
    pub total: ReportGroup,
}

impl Fleet {
    /// Each robot's measured HS J/m (max frequency, max speed), and their mean.
    pub async fn hs_baselines(&self) -> Result<(HashMap<String, f64>, Option<f64>), DbError> {
        let mut baselines = HashMap::new();
        for r in self.db.robots_full().await? {
            let info: Option<proto::wire::Info> = r.info_json.as_deref().and_then(|j| serde_json::from_str(j).ok());
            if let Some(i) = info
                && let (Some(&f), Some(&v)) = (i.freqs_khz.last(), i.speeds_mps.last())
                && let Some(j) = self.db.probe_j_per_m_at(r.id, f, v).await?
            {
                baselines.insert(r.name.clone(), j);
            }
        }
        let fleet = (!baselines.is_empty()).then(|| baselines.values().sum::<f64>() / baselines.len() as f64);
        Ok((baselines, fleet))
    }

    /// Energy, distance, J/m, mean throughput, time below throughput, the HS baseline for the same
    /// distance and the savings over `[from, to)`, grouped, with the total.
    pub async fn energy_report(&self, from: i64, to: i64, group: GroupBy) -> Result<EnergyReport, DbError> {
        let (baselines, fleet_baseline) = self.hs_baselines().await?;
        let rows = self.db.report(from, to, group).await?;
        let groups: Vec<ReportGroup> = rows
            .iter()
            .map(|row| {
                let b = match group {
                    GroupBy::Robot => baselines.get(&row.key).copied(),
                    _ => fleet_baseline,
                };
                analysis::report_group(row, b)
            })
            .collect();
        let mut total = analysis::report_group(&ReportRow::total("total", &rows), None);
        // The total's baseline exists only when every group has one (and there is a group: an
        // empty sum of floats is -0.0, not "no baseline").
        total.baseline_hs_energy_j =
            if groups.is_empty() { None } else { groups.iter().map(|g| g.baseline_hs_energy_j).sum() };
        total.savings_pct = total.baseline_hs_energy_j.filter(|b| *b > 0.0).map(|b| 100.0 * (1.0 - total.energy_j / b));
        Ok(EnergyReport { groups, total })
    }
}
