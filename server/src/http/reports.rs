//! Fleet energy reports from the per-minute rollups, as JSON or CSV.

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extract::{ApiQuery, Reader};
use super::robots::info;
use crate::analysis::{self, ReportGroup};
use crate::db::queries::GroupBy;
use axum::Json;
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use proto::clock::now_ms;
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

/// What to report.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
pub struct ReportQuery {
    /// Start, Unix ms (rounded down to the minute); default a day before `to`.
    pub from: Option<i64>,
    /// End, Unix ms (rounded up to the minute); default now.
    pub to: Option<i64>,
    /// `robot`, `app`, `environment` (entropy bins: low < 6.135 <= medium < 6.965 <= high) or `day`.
    pub group_by: Option<String>,
    /// `json` or `csv`.
    pub format: Option<String>,
}

/// A report.
#[derive(Debug, Serialize, ToSchema)]
pub struct Report {
    pub from_ms: i64,
    pub to_ms: i64,
    pub group_by: String,
    pub groups: Vec<ReportGroup>,
    pub total: ReportGroup,
}

/// Each robot's measured HS J/m (max frequency, max speed), and their mean.
pub(super) async fn hs_baselines(
    s: &AppState,
) -> Result<(std::collections::HashMap<String, f64>, Option<f64>), ApiError> {
    let mut baselines = std::collections::HashMap::new();
    for r in s.db.robots_full().await? {
        if let Some(i) = info(&r)
            && let (Some(&f), Some(&v)) = (i.freqs_khz.last(), i.speeds_mps.last())
            && let Some(j) = s.db.probe_j_per_m_at(r.id, f, v).await?
        {
            baselines.insert(r.name.clone(), j);
        }
    }
    let fleet = (!baselines.is_empty()).then(|| baselines.values().sum::<f64>() / baselines.len() as f64);
    Ok((baselines, fleet))
}

/// Energy J, distance m, J/m, mean throughput, time below throughput, the HS baseline for the same
/// distance and the savings. The baseline is the robot's measured J/m at maximum speed and
/// frequency (a survey measures it); groups other than `robot` use the mean over robots that have it.
#[utoipa::path(get, path = "/reports/energy", tag = "reports", params(ReportQuery), responses(
    (status = 200, body = Report), (status = 422, body = ErrorBody)))]
pub async fn energy(
    State(s): State<AppState>,
    _r: Reader,
    ApiQuery(q): ApiQuery<ReportQuery>,
) -> Result<Response, ApiError> {
    let to = q.to.unwrap_or_else(now_ms);
    let from = q.from.unwrap_or(to - 86_400_000);
    if from >= to {
        return Err(ApiError::invalid("from", format!("must be before to ({from} >= {to})")));
    }
    let group_name = q.group_by.clone().unwrap_or_else(|| "robot".into());
    let group = match group_name.as_str() {
        "robot" => GroupBy::Robot,
        "app" => GroupBy::App,
        "environment" => GroupBy::Environment,
        "day" => GroupBy::Day,
        other => {
            return Err(ApiError::invalid(
                "group_by",
                format!("must be robot, app, environment or day, got {other:?}"),
            ));
        }
    };
    let csv = match q.format.as_deref().unwrap_or("json") {
        "json" => false,
        "csv" => true,
        other => return Err(ApiError::invalid("format", format!("must be json or csv, got {other:?}"))),
    };
    let (baselines, fleet_baseline) = hs_baselines(&s).await?;
    let rows = s.db.report(from, to, group).await?;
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
    let total_row = crate::db::queries::ReportRow {
        key: "total".into(),
        energy_j: rows.iter().map(|r| r.energy_j).sum(),
        distance_m: rows.iter().map(|r| r.distance_m).sum(),
        samples: rows.iter().map(|r| r.samples).sum(),
        throughput_sum: rows.iter().map(|r| r.throughput_sum).sum(),
        below_ms: rows.iter().map(|r| r.below_ms).sum(),
        duration_ms: rows.iter().map(|r| r.duration_ms).sum(),
    };
    let baseline_total: Option<f64> = groups.iter().map(|g| g.baseline_hs_energy_j).sum();
    let mut total = analysis::report_group(&total_row, None);
    total.baseline_hs_energy_j = baseline_total;
    total.savings_pct = baseline_total.filter(|b| *b > 0.0).map(|b| 100.0 * (1.0 - total.energy_j / b));
    let report = Report { from_ms: from, to_ms: to, group_by: group_name, groups, total };
    if !csv {
        return Ok(Json(report).into_response());
    }
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.6}")).unwrap_or_default();
    let mut out = String::from(
        "group,energy_j,distance_m,j_per_m,mean_throughput,time_below_throughput_s,baseline_hs_energy_j,savings_pct\n",
    );
    for g in report.groups.iter().chain(std::iter::once(&report.total)) {
        let key = if g.key.contains([',', '"', '\n']) {
            format!("\"{}\"", g.key.replace('"', "\"\""))
        } else {
            g.key.clone()
        };
        out.push_str(&format!(
            "{key},{:.6},{:.6},{},{},{:.3},{},{}\n",
            g.energy_j,
            g.distance_m,
            opt(g.j_per_m),
            opt(g.mean_throughput),
            g.time_below_throughput_s,
            opt(g.baseline_hs_energy_j),
            opt(g.savings_pct)
        ));
    }
    Ok((
        [
            (header::CONTENT_TYPE, "text/csv; charset=utf-8"),
            (header::CONTENT_DISPOSITION, "attachment; filename=\"energy-report.csv\""),
        ],
        out,
    )
        .into_response())
}
