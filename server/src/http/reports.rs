//! Fleet energy reports from the per-minute rollups, as JSON or CSV.

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extract::{ApiQuery, Reader};
use super::time_arg::{TimeArg, ms};
use crate::analysis::ReportGroup;
use crate::service::reports::GroupBy;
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
    /// Start, Unix ms or RFC 3339 (rounded down to the minute); default a day before `to`.
    #[param(inline, example = "2026-12-16T00:00:00Z")]
    pub from: Option<TimeArg>,
    /// End, Unix ms or RFC 3339 (rounded up to the minute); default now.
    #[param(inline, example = "2026-12-17T00:00:00Z")]
    pub to: Option<TimeArg>,
    /// `robot` (default), `app`, `environment` (entropy bins: low < 6.135 <= medium < 6.965 <=
    /// high), `controller`, `activity` (the phase: searching, converged, fallback, ...) or `day`.
    #[param(inline, example = "environment")]
    pub group_by: Option<GroupBy>,
    /// `json` (default) or `csv`.
    #[param(inline)]
    pub format: Option<ReportFormat>,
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

/// A report: operation grouped with its total, and surveys apart (their energy is real, but it
/// is not what the configured controller spends).
#[derive(Debug, Serialize, ToSchema)]
pub struct Report {
    pub from_ms: i64,
    pub to_ms: i64,
    pub group_by: String,
    pub groups: Vec<ReportGroup>,
    pub total: ReportGroup,
    pub surveys: Vec<ReportGroup>,
    pub surveys_total: ReportGroup,
}

/// The CSV header of a report.
pub const CSV_HEADER: &str = "section,group,energy_j,distance_m,duration_s,j_per_m,mean_throughput,\
time_below_throughput_s,events_captured_per_m,events_processed_per_m,baseline_hs_j_per_m,baseline_hs_energy_j,\
baseline_hs_throughput,baseline_hs_events_processed_per_m,savings_pct,no_baseline\n";

/// A report as CSV: one line per group, operation then surveys, each section with its total.
pub fn report_csv(report: &Report) -> String {
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.6}")).unwrap_or_default();
    let mut out = String::from(CSV_HEADER);
    let operation = report.groups.iter().chain(std::iter::once(&report.total)).map(|g| ("operation", g));
    let surveys = report.surveys.iter().chain(std::iter::once(&report.surveys_total)).map(|g| ("survey", g));
    for (section, g) in operation.chain(surveys) {
        let b = g.baseline_hs.as_ref();
        out.push_str(&format!(
            "{section},{},{:.6},{:.6},{:.3},{},{},{:.3},{},{},{},{},{},{},{},{}\n",
            csv_cell(&g.key),
            g.energy_j,
            g.distance_m,
            g.duration_s,
            opt(g.j_per_m),
            opt(g.mean_throughput),
            g.time_below_throughput_s,
            opt(g.events_captured_per_m),
            opt(g.events_processed_per_m),
            opt(b.map(|b| b.j_per_m)),
            opt(b.map(|b| b.energy_j)),
            opt(b.map(|b| b.throughput)),
            opt(b.and_then(|b| b.events_processed_per_m)),
            opt(g.savings_pct),
            csv_cell(g.no_baseline.as_deref().unwrap_or_default()),
        ));
    }
    out
}

/// Energy J, distance m, J/m, mean throughput, time below throughput, the work done (events
/// captured and processed per metre), the HS baseline for the same distance and the savings, with
/// surveys apart. Each robot is compared with its own HS measurement (maximum speed and
/// frequency, as a survey measures it) in the same app and environment; a group with a robot that
/// has none has no baseline, and `no_baseline` says which to survey. `from` and `to` are Unix ms
/// or RFC 3339. `format=csv` gives the CSV of `GET /reports/energy.csv`.
#[utoipa::path(get, path = "/reports/energy", operation_id = "energy_report", tag = "reports", params(ReportQuery), responses(
    (status = 200, description = "the report (CSV with `format=csv`)", content((Report = "application/json"), (String = "text/csv"))),
    (status = 401, body = ErrorBody), (status = 422, body = ErrorBody),
    (status = 409, body = ErrorBody, description = NOT_FINITE)))]
pub async fn energy(
    State(s): State<AppState>,
    _r: Reader,
    ApiQuery(q): ApiQuery<ReportQuery>,
) -> Result<Response, ApiError> {
    let csv = q.format.unwrap_or_default() == ReportFormat::Csv;
    let report = report(&s, ReportRange { from: q.from, to: q.to, group_by: q.group_by }).await?;
    Ok(if csv { csv_answer(&report) } else { Json(report).into_response() })
}

/// A report's 409: the stored rows sum to a figure that is not a finite number.
const NOT_FINITE: &str = "the range's rows sum to a figure that is not a finite number (readings stored before plausibility bounds); the body says which to set aside";

/// The range and grouping of a CSV report.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct ReportRange {
    /// Start, Unix ms or RFC 3339 (rounded down to the minute); default a day before `to`.
    #[param(inline, example = "2026-12-16T00:00:00Z")]
    pub from: Option<TimeArg>,
    /// End, Unix ms or RFC 3339 (rounded up to the minute); default now.
    #[param(inline, example = "2026-12-17T00:00:00Z")]
    pub to: Option<TimeArg>,
    /// As for `GET /reports/energy`.
    #[param(inline)]
    pub group_by: Option<GroupBy>,
}

/// The energy report as CSV (a spreadsheet's download; a generated client's call for it): one
/// line per group, operation then surveys, each section with its total, under [`CSV_HEADER`].
#[utoipa::path(get, path = "/reports/energy.csv", operation_id = "energy_report_csv", tag = "reports", params(ReportRange), responses(
    (status = 200, description = "the report as CSV", body = String, content_type = "text/csv"),
    (status = 401, body = ErrorBody), (status = 422, body = ErrorBody),
    (status = 409, body = ErrorBody, description = NOT_FINITE)))]
pub async fn energy_csv(
    State(s): State<AppState>,
    _r: Reader,
    ApiQuery(q): ApiQuery<ReportRange>,
) -> Result<Response, ApiError> {
    Ok(csv_answer(&report(&s, q).await?))
}

async fn report(s: &AppState, q: ReportRange) -> Result<Report, ApiError> {
    let crate::service::bounds::Span { from, to } = s.fleet.span(ms(q.from), ms(q.to), 86_400_000)?;
    let group = q.group_by.unwrap_or_default();
    let crate::service::reports::EnergyReport { groups, total, surveys, surveys_total } =
        s.fleet.energy_report(from, to, group).await?;
    Ok(Report { from_ms: from, to_ms: to, group_by: group.as_str().to_owned(), groups, total, surveys, surveys_total })
}

fn csv_answer(report: &Report) -> Response {
    let name = format!("attachment; filename=\"energy-report-by-{}.csv\"", report.group_by);
    (
        [(header::CONTENT_TYPE, "text/csv; charset=utf-8".to_owned()), (header::CONTENT_DISPOSITION, name)],
        report_csv(report),
    )
        .into_response()
}

/// Which range to compare policies over.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct PolicyQuery {
    /// Start, Unix ms or RFC 3339; default a week before `to`.
    #[param(inline, example = "2026-12-16T00:00:00Z")]
    pub from: Option<TimeArg>,
    /// End, Unix ms or RFC 3339; default now.
    #[param(inline, example = "2026-12-17T00:00:00Z")]
    pub to: Option<TimeArg>,
}

/// The paper's policy comparison from the fleet's own operation (surveys excluded): mean
/// throughput, J/m and events processed per metre per controller x app x environment.
#[utoipa::path(get, path = "/reports/policies", operation_id = "policies_report", tag = "reports", params(PolicyQuery), responses(
    (status = 200, body = [crate::service::reports::PolicyRow], description = "each controller's energy, distance and J/m over the range"), (status = 401, body = ErrorBody), (status = 422, body = ErrorBody),
    (status = 409, body = ErrorBody, description = NOT_FINITE)))]
pub async fn policies(
    State(s): State<AppState>,
    _r: Reader,
    ApiQuery(q): ApiQuery<PolicyQuery>,
) -> Result<Json<Vec<crate::service::reports::PolicyRow>>, ApiError> {
    let crate::service::bounds::Span { from, to } = s.fleet.span(ms(q.from), ms(q.to), 7 * 86_400_000)?;
    Ok(Json(s.fleet.policy_comparison(from, to).await?))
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
