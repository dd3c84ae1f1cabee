//! Fleet energy reports from the per-minute rollups, as JSON or CSV.

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extract::{ApiQuery, Reader};
use crate::analysis::ReportGroup;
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
    let crate::service::reports::EnergyReport { groups, total } = s.fleet.energy_report(from, to, group).await?;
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
