//! Energy reports: the one query REST (JSON, CSV) and the dashboard page are views of. Every figure
//! is summed from the rollups, which equal the stored rows. Operation and surveys are reported
//! apart, and each robot is compared with its own HS measurement in the same app and environment.

use super::{Fleet, ReadError};
use crate::analysis::{self, Baseline, Baselines, ReportGroup};
use crate::db::DbError;
use crate::db::queries::ReportPart;
use crate::db::report_read::Cut;
use proto::vocab::Phase;

/// Whether a report part is a survey's (the robot tags those periods `surveying`).
fn is_survey(p: &ReportPart) -> bool {
    p.phase == Phase::Surveying
}

/// How a report groups (`group_by` in queries, the page's choice, the CSV's first header).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum GroupBy {
    #[default]
    Robot,
    App,
    Environment,
    Controller,
    /// What the robot was doing: the controller's phase, or `surveying`.
    Activity,
    Day,
}

impl GroupBy {
    /// Every grouping.
    pub const ALL: [GroupBy; 6] =
        [GroupBy::Robot, GroupBy::App, GroupBy::Environment, GroupBy::Controller, GroupBy::Activity, GroupBy::Day];

    /// The name in queries and CSV headers.
    pub fn as_str(self) -> &'static str {
        match self {
            GroupBy::Robot => "robot",
            GroupBy::App => "app",
            GroupBy::Environment => "environment",
            GroupBy::Controller => "controller",
            GroupBy::Activity => "activity",
            GroupBy::Day => "day",
        }
    }

    /// The key of `part` under this grouping.
    pub fn key_of(self, part: &ReportPart) -> &str {
        match self {
            GroupBy::Robot => &part.robot,
            GroupBy::App => &part.app,
            GroupBy::Environment => &part.environment,
            GroupBy::Controller => part.controller.as_str(),
            GroupBy::Activity => part.phase.as_str(),
            GroupBy::Day => &part.day,
        }
    }
}

/// A report: one group per key and the total, of operation; and the same of surveys.
#[derive(Debug, Clone, PartialEq)]
pub struct EnergyReport {
    pub groups: Vec<ReportGroup>,
    pub total: ReportGroup,
    pub surveys: Vec<ReportGroup>,
    pub surveys_total: ReportGroup,
}

/// `parts` grouped by `group` with the total, their baselines weighed from `weighed` (`parts`
/// themselves when `None`).
fn grouped(
    parts: &[&ReportPart],
    weighed: Option<&[&ReportPart]>,
    group: GroupBy,
    baselines: &Baselines,
) -> (Vec<ReportGroup>, ReportGroup) {
    let index = analysis::baseline_index(baselines);
    let mut weighed_by = weighed.map(|w| by_key(w, |p| group.key_of(p))).unwrap_or_default();
    let groups = by_key(parts, |p| group.key_of(p))
        .into_iter()
        .map(|(k, of)| match weighed {
            Some(_) => analysis::report_group_weighed(k, &of, &weighed_by.remove(k).unwrap_or_default(), &index),
            None => analysis::report_group_indexed(k, &of, &index),
        })
        .collect();
    (groups, analysis::report_group_weighed("total", parts, weighed.unwrap_or(parts), &index))
}

/// `parts` by `key`, in key order, in one pass.
fn by_key<'a, K: Ord>(
    parts: &[&'a ReportPart],
    key: impl Fn(&'a ReportPart) -> K,
) -> std::collections::BTreeMap<K, Vec<&'a ReportPart>> {
    let mut groups: std::collections::BTreeMap<K, Vec<&'a ReportPart>> = std::collections::BTreeMap::new();
    for p in parts {
        groups.entry(key(p)).or_default().push(p);
    }
    groups
}

impl Fleet {
    /// Each robot's own HS measurements (max frequency, max speed of its grid) per app and
    /// environment.
    pub async fn hs_baselines(&self) -> Result<Baselines, DbError> {
        let rows = self.db.hs_probes_by_scene().await?;
        Ok(rows
            .into_iter()
            .map(|(robot, app, env, j_per_m, throughput, probes)| {
                ((robot, app, env), Baseline { j_per_m, throughput, probes })
            })
            .collect())
    }

    /// Energy, distance, J/m, mean throughput, time below throughput, the work done, the HS
    /// baseline for the same distance and the savings over `[from, to)`, grouped, with the total;
    /// operation apart from surveys.
    pub async fn energy_report(&self, from: i64, to: i64, group: GroupBy) -> Result<EnergyReport, ReadError> {
        let baselines = self.hs_baselines().await?;
        // By day, a whole day is the fleet's sums of it per activity (a row a day and activity,
        // not one a robot), and of each robot's part only what its baseline weighs is read.
        let cut = if group == GroupBy::Day { Cut::FleetDays } else { Cut::Range };
        let parts = self.db.report_parts_cut(from, to, cut).await?;
        let (surveys, operation): (Vec<&ReportPart>, Vec<&ReportPart>) = parts.sums.iter().partition(|p| is_survey(p));
        let weighed: Option<(Vec<&ReportPart>, Vec<&ReportPart>)> =
            parts.baselines.as_ref().map(|w| w.iter().partition(|p| is_survey(p)));
        let (w_surveys, w_operation) = match &weighed {
            Some((s, o)) => (Some(s.as_slice()), Some(o.as_slice())),
            None => (None, None),
        };
        let (groups, total) = grouped(&operation, w_operation, group, &baselines);
        let (surveys, surveys_total) = grouped(&surveys, w_surveys, group, &baselines);
        let every = groups.iter().chain(&surveys).chain([&total, &surveys_total]);
        if every.flat_map(ReportGroup::figures).any(|f| !f.is_finite()) {
            return Err(ReadError::NotFinite(format!("[{from}, {to})")));
        }
        Ok(EnergyReport { groups, total, surveys, surveys_total })
    }
}

/// One bar pair of the policy comparison: a controller's operation in one app and environment.
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct PolicyRow {
    pub controller: String,
    pub app: String,
    pub environment: String,
    /// The robots whose operation it sums.
    pub robots: usize,
    pub distance_m: f64,
    pub duration_s: f64,
    pub j_per_m: Option<f64>,
    pub mean_throughput: Option<f64>,
    pub events_processed_per_m: Option<f64>,
}

impl Fleet {
    /// The paper's comparison from the fleet's own operation (surveys excluded): throughput and
    /// J/m per controller x app x environment over `[from, to)`.
    pub async fn policy_comparison(&self, from: i64, to: i64) -> Result<Vec<PolicyRow>, ReadError> {
        let parts = self.db.report_parts(from, to, false).await?;
        let operation: Vec<&ReportPart> = parts.iter().filter(|p| !is_survey(p)).collect();
        let rows: Vec<PolicyRow> = by_key(&operation, |p| (&*p.app, &*p.environment, p.controller.as_str()))
            .into_iter()
            .map(|((app, env, controller), of)| {
                let mut robots: Vec<&str> = of.iter().map(|p| &*p.robot).collect();
                robots.sort_unstable();
                robots.dedup();
                let g = analysis::report_group(controller, &of, &Baselines::new());
                PolicyRow {
                    controller: controller.to_owned(),
                    app: app.to_owned(),
                    environment: env.to_owned(),
                    robots: robots.len(),
                    distance_m: g.distance_m,
                    duration_s: g.duration_s,
                    j_per_m: g.j_per_m,
                    mean_throughput: g.mean_throughput,
                    events_processed_per_m: g.events_processed_per_m,
                }
            })
            .collect();
        let figures = |r: &PolicyRow| {
            [r.distance_m, r.duration_s]
                .into_iter()
                .chain([r.j_per_m, r.mean_throughput, r.events_processed_per_m].into_iter().flatten())
                .collect::<Vec<_>>()
        };
        if rows.iter().flat_map(figures).any(|f| !f.is_finite()) {
            return Err(ReadError::NotFinite(format!("[{from}, {to})")));
        }
        Ok(rows)
    }
}
