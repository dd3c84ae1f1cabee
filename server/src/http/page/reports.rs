//! The report pages: energy against each robot's own baseline, and the policy comparison.

use super::{PageError, Visitor, or_dash};
use crate::analysis::ReportGroup;
use crate::http::AppState;
use crate::http::error::ApiError;
use crate::http::time_arg::TimeArg;
use crate::service::reports::GroupBy;
use crate::service::robots::DAY_MS;
use askama::Template;
use askama_web::WebTemplate;
use axum::extract::{Query, State};

struct ReportRowView {
    key: String,
    total: bool,
    energy_kj: String,
    distance: String,
    j_per_m: String,
    hs_j_per_m: String,
    has_baseline: bool,
    ours_pct: u32,
    hs_pct: u32,
    throughput: String,
    hs_throughput: String,
    work: String,
    hs_work: String,
    savings: String,
    no_baseline: String,
}

struct ReportTable {
    id: &'static str,
    title: &'static str,
    groups: Vec<ReportRowView>,
}

struct Choice {
    value: &'static str,
    selected: bool,
}

#[derive(Template, WebTemplate)]
#[template(path = "reports.html")]
pub(super) struct ReportsPage {
    signed_in: bool,
    user: String,
    from: String,
    to: String,
    from_ms: i64,
    to_ms: i64,
    group_by: &'static str,
    groupings: Vec<Choice>,
    tables: Vec<ReportTable>,
}

#[derive(serde::Deserialize)]
pub(super) struct ReportParams {
    from: Option<String>,
    to: Option<String>,
    group_by: Option<String>,
}

/// The UTC day of a Unix time in ms, `YYYY-MM-DD`.
fn date_of(ms: i64) -> String {
    time::OffsetDateTime::from_unix_timestamp(ms.div_euclid(1000)).map(|t| t.date().to_string()).unwrap_or_default()
}

fn report_rows(groups: &[ReportGroup], total: &ReportGroup) -> Vec<ReportRowView> {
    let mut all: Vec<&ReportGroup> = groups.iter().collect();
    if !groups.is_empty() {
        all.push(total);
    }
    let max =
        all.iter().flat_map(|g| [g.j_per_m, g.baseline_hs.as_ref().map(|b| b.j_per_m)]).flatten().fold(0.0, f64::max);
    let pct = |x: Option<f64>| x.map_or(0, |x| if max > 0.0 { (100.0 * x / max).round() as u32 } else { 0 });
    let events = |x: Option<f64>| or_dash(x.map(|e| format!("{:.0}", e)));
    all.iter()
        .map(|g| {
            let hs = g.baseline_hs.as_ref();
            ReportRowView {
                key: g.key.clone(),
                total: std::ptr::eq(*g, total),
                energy_kj: format!("{:.2}", g.energy_j / 1000.0),
                distance: format!("{:.1}", g.distance_m),
                j_per_m: or_dash(g.j_per_m.map(|j| format!("{j:.2} J/m"))),
                hs_j_per_m: or_dash(hs.map(|b| format!("{:.2} J/m", b.j_per_m))),
                has_baseline: hs.is_some(),
                ours_pct: pct(g.j_per_m).max(8),
                hs_pct: pct(hs.map(|b| b.j_per_m)).max(8),
                throughput: or_dash(g.mean_throughput.map(|t| format!("{t:.3}"))),
                hs_throughput: or_dash(hs.map(|b| format!("{:.3}", b.throughput))),
                work: events(g.events_processed_per_m),
                hs_work: events(hs.and_then(|b| b.events_processed_per_m)),
                savings: or_dash(g.savings_pct.map(|p| format!("{p:.1} %"))),
                no_baseline: g.no_baseline.clone().unwrap_or_default(),
            }
        })
        .collect()
}

/// The page's `[from, to)`: whole UTC days, from and to inclusive; default the last seven.
fn days(from: &Option<String>, to: &Option<String>, now_ms: i64) -> Result<(i64, i64), ApiError> {
    let today = now_ms - now_ms.rem_euclid(DAY_MS);
    let day = |v: &Option<String>, field: &str| -> Result<Option<i64>, ApiError> {
        match v.as_deref().filter(|v| !v.is_empty()) {
            None => Ok(None),
            Some(v) => TimeArg::parse(v).map(|t| Some(t.0)).map_err(|e| ApiError::invalid(field, e)),
        }
    };
    let from_ms = day(from, "from")?.unwrap_or(today - 6 * 86_400_000);
    let to_ms = day(to, "to")?.unwrap_or(today) + 86_400_000;
    if from_ms >= to_ms {
        return Err(ApiError::invalid("from", "must not be after to"));
    }
    Ok((from_ms, to_ms))
}

pub(super) async fn reports(
    State(s): State<AppState>,
    v: Visitor,
    Query(q): Query<ReportParams>,
) -> Result<ReportsPage, PageError> {
    let (from_ms, to_ms) = days(&q.from, &q.to, s.fleet.now_ms())?;
    let group = GroupBy::ALL.into_iter().find(|g| Some(g.as_str()) == q.group_by.as_deref()).unwrap_or(GroupBy::Robot);
    let report = s.fleet.energy_report(from_ms, to_ms, group).await?;
    let mut tables = vec![ReportTable {
        id: "report-operation",
        title: "Operation (surveys excluded)",
        groups: report_rows(&report.groups, &report.total),
    }];
    if !report.surveys.is_empty() {
        tables.push(ReportTable {
            id: "report-surveys",
            title: "Surveys",
            groups: report_rows(&report.surveys, &report.surveys_total),
        });
    }
    Ok(ReportsPage {
        signed_in: v.0.is_some(),
        user: v.name(),
        from: date_of(from_ms),
        to: date_of(to_ms - 86_400_000),
        from_ms,
        to_ms,
        group_by: group.as_str(),
        groupings: GroupBy::ALL.iter().map(|g| Choice { value: g.as_str(), selected: *g == group }).collect(),
        tables,
    })
}

/// One bar of the policy comparison.
struct PolicyBar {
    controller: String,
    value: String,
    pct: u32,
    class: String,
}

/// One app x environment of the comparison: a bar per controller for each figure.
struct PolicyGroup {
    app: String,
    environment: String,
    throughput: Vec<PolicyBar>,
    j_per_m: Vec<PolicyBar>,
}

#[derive(Template, WebTemplate)]
#[template(path = "policies.html")]
pub(super) struct PoliciesPage {
    signed_in: bool,
    user: String,
    from: String,
    to: String,
    groups: Vec<PolicyGroup>,
    rows: Vec<crate::service::reports::PolicyRow>,
}

#[derive(serde::Deserialize)]
pub(super) struct PolicyParams {
    from: Option<String>,
    to: Option<String>,
}

/// A CSS class for a controller's bars: each controller this build knows has its own colour.
fn controller_class(c: &str) -> String {
    match c.parse::<proto::params::ControllerKind>() {
        Ok(k) => format!("policy-{}", k.as_str()),
        Err(_) => "policy-other".into(),
    }
}

pub(super) async fn policies(
    State(s): State<AppState>,
    v: Visitor,
    Query(q): Query<PolicyParams>,
) -> Result<PoliciesPage, PageError> {
    let (from_ms, to_ms) = days(&q.from, &q.to, s.fleet.now_ms())?;
    let rows = s.fleet.policy_comparison(from_ms, to_ms).await?;
    let max_jpm = rows.iter().filter_map(|r| r.j_per_m).fold(0.0, f64::max);
    let mut groups: Vec<PolicyGroup> = Vec::new();
    for r in &rows {
        let g = match groups.iter_mut().find(|g| g.app == r.app && g.environment == r.environment) {
            Some(g) => g,
            None => {
                groups.push(PolicyGroup {
                    app: r.app.clone(),
                    environment: r.environment.clone(),
                    throughput: vec![],
                    j_per_m: vec![],
                });
                groups.last_mut().expect("just pushed")
            }
        };
        let class = controller_class(&r.controller);
        g.throughput.push(PolicyBar {
            controller: r.controller.clone(),
            value: or_dash(r.mean_throughput.map(|t| format!("{t:.3}"))),
            pct: r.mean_throughput.map_or(0, |t| (100.0 * t).round().clamp(0.0, 100.0) as u32),
            class: class.clone(),
        });
        g.j_per_m.push(PolicyBar {
            controller: r.controller.clone(),
            value: or_dash(r.j_per_m.map(|j| format!("{j:.2}"))),
            pct: r.j_per_m.filter(|_| max_jpm > 0.0).map_or(0, |j| (100.0 * j / max_jpm).round() as u32),
            class,
        });
    }
    Ok(PoliciesPage {
        signed_in: v.0.is_some(),
        user: v.name(),
        from: date_of(from_ms),
        to: date_of(to_ms - 86_400_000),
        groups,
        rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn days_are_utc_dates() {
        assert_eq!(date_of(0), "1970-01-01");
        assert_eq!(date_of(1_797_120_000_000), "2026-12-13");
        assert_eq!(date_of(1_797_120_000_000 - 1), "2026-12-12");
    }
}
