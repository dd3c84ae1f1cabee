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
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

/// What to report.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct ReportQuery {
    /// Start, Unix ms (rounded down to the minute); default a day before `to`.
    #[param(minimum = 0, maximum = 4_102_444_800_000_i64)]
    pub from: Option<i64>,
    /// End, Unix ms (rounded up to the minute); default now.
    #[param(minimum = 0, maximum = 4_102_444_800_000_i64)]
    pub to: Option<i64>,
    /// `robot` (default), `app`, `environment` (entropy bins: low < 6.135 <= medium < 6.965 <=
    /// high) or `day`.
    #[param(inline)]
    pub group_by: Option<ReportGrouping>,
    /// `json` (default) or `csv`.
    #[param(inline)]
    pub format: Option<ReportFormat>,
}

/// How a report groups.
#[derive(Debug, Clone, Copy, Default, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ReportGrouping {
    #[default]
    Robot,
    App,
    Environment,
    Day,
}

/// What a report is written as.
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ReportFormat {
    #[default]
    Json,
    Csv,
}

/// One CSV cell: quoted when it holds a separator, a quote or a line break, and prefixed with `'`
/// when it begins with `=`, `+`, `-`, `@`, a tab or a carriage return, so a spreadsheet shows it
/// as text instead of running it as a formula (OWASP's CSV injection advice).
pub fn csv_cell(v: &str) -> String {
    let v = if v.starts_with(['=', '+', '-', '@', '\t', '\r']) { format!("'{v}") } else { v.to_owned() };
    if v.contains([',', '"', '\n', '\r']) { format!("\"{}\"", v.replace('"', "\"\"")) } else { v }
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
    (status = 200, description = "the report (CSV with format=csv)", content((Report = "application/json"), (String = "text/csv"))),
    (status = 401, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub async fn energy(
    State(s): State<AppState>,
    _r: Reader,
    ApiQuery(q): ApiQuery<ReportQuery>,
) -> Result<Response, ApiError> {
    let (from, to) = super::bounds::time_range(q.from, q.to, 86_400_000)?;
    let (group, group_name) = match q.group_by.unwrap_or_default() {
        ReportGrouping::Robot => (GroupBy::Robot, "robot"),
        ReportGrouping::App => (GroupBy::App, "app"),
        ReportGrouping::Environment => (GroupBy::Environment, "environment"),
        ReportGrouping::Day => (GroupBy::Day, "day"),
    };
    let csv = q.format.unwrap_or_default() == ReportFormat::Csv;
    let crate::service::reports::EnergyReport { groups, total } = s.fleet.energy_report(from, to, group).await?;
    let report = Report { from_ms: from, to_ms: to, group_by: group_name.to_owned(), groups, total };
    if !csv {
        return Ok(Json(report).into_response());
    }
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.6}")).unwrap_or_default();
    let mut out = String::from(
        "group,energy_j,distance_m,j_per_m,mean_throughput,time_below_throughput_s,baseline_hs_energy_j,savings_pct\n",
    );
    for g in report.groups.iter().chain(std::iter::once(&report.total)) {
        let key = csv_cell(&g.key);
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

#[cfg(test)]
mod tests {
    use super::csv_cell;

    /// (cell, written)
    #[test]
    fn csv_cells_are_quoted_and_formulas_neutralised() {
        let cases = [
            ("corners", "corners"),
            ("=HYPERLINK(\"http://x\",\"y\")", "\"'=HYPERLINK(\"\"http://x\"\",\"\"y\"\")\""),
            ("+1", "'+1"),
            ("-1", "'-1"),
            ("@SUM(A1)", "'@SUM(A1)"),
            ("a,b", "\"a,b\""),
            ("say \"hi\"", "\"say \"\"hi\"\"\""),
            ("", ""),
        ];
        for (cell, written) in cases {
            assert_eq!(csv_cell(cell), written, "{cell}");
        }
    }
}
