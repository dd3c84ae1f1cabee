//! Energy reports: the one query REST (JSON, CSV) and the dashboard page are views of. Every figure
//! is summed from the rollups, which equal the stored rows. Operation and surveys are reported
//! apart, and each robot is compared with its own HS measurement in the same app and environment.

use super::{Fleet, ReadError};
use crate::analysis::{self, Baseline, Baselines, ReportGroup, Weighed};
use crate::db::DbError;
use crate::db::queries::ReportPart;
use crate::db::report_read::{Cut, DayWeights};
use proto::vocab::Phase;

/// Whether a report part is a survey's (the robot tags those periods `surveying`).
fn is_survey(p: &ReportPart) -> bool {
    is_survey_phase(p.phase)
}

/// Whether periods of `phase` are a survey's.
fn is_survey_phase(phase: Phase) -> bool {
    phase == Phase::Surveying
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

/// `parts` grouped by `group` with the total. By the fleet's days (`weights`, of surveys or of
/// operation as `surveys` says), each day's baselines are weighed from the series' weights of it
/// and from the robots' own parts (its edges); otherwise from `parts` themselves.
fn grouped(
    parts: &[&ReportPart],
    weights: Option<(&DayWeights, bool)>,
    group: GroupBy,
    baselines: &Baselines,
) -> (Vec<ReportGroup>, ReportGroup) {
    let index = analysis::baseline_index(baselines);
    let Some((weights, surveys)) = weights else {
        let groups = by_key(parts, |p| group.key_of(p))
            .into_iter()
            .map(|(k, of)| analysis::report_group_indexed(k, &of, &index))
            .collect();
        return (groups, analysis::report_group_indexed("total", parts, &index));
    };
    let (mut by_day, mut total) = weighed_days(weights, surveys, &index);
    let groups = by_key(parts, |p| group.key_of(p))
        .into_iter()
        .map(|(k, of)| {
            // The robots' own parts are the day's edges.
            let robots: Vec<&ReportPart> = of.iter().copied().filter(|p| !p.robot.is_empty()).collect();
            let mut weighed = Weighed::parts(&robots, &index);
            total.merge(weighed.clone());
            weighed.merge(by_day.remove(k).unwrap_or_default());
            analysis::report_group_from(k, &of, weighed)
        })
        .collect();
    (groups, analysis::report_group_from("total", parts, total))
}

/// What the series' weights (of surveys or of operation, as `surveys` says) weigh each day, and
/// all the days together. A slice (robot, app, environment) without a baseline is named once a
/// day and once in the total, however many of its rows lack one.
fn weighed_days<'a>(
    weights: &'a DayWeights,
    surveys: bool,
    index: &analysis::BaselineIndex<'_>,
) -> (std::collections::BTreeMap<&'a str, Weighed<'a>>, Weighed<'a>) {
    // Each series' baseline looked up once; a series of the other kind weighs nothing here.
    let found: Vec<Option<Option<&Baseline>>> = weights
        .series
        .iter()
        .map(|s| {
            (is_survey_phase(s.phase) == surveys).then(|| index.get(&(&*s.robot, &*s.app, &*s.environment)).copied())
        })
        .collect();
    // Each series' slice, numbered in the slices' order.
    let slice_of = |i: usize| {
        let s = &weights.series[i];
        (&*s.robot, &*s.app, &*s.environment)
    };
    let mut by_name: Vec<usize> = (0..weights.series.len()).collect();
    by_name.sort_unstable_by_key(|&i| slice_of(i));
    let (mut slice, mut slices) = (vec![0; weights.series.len()], Vec::new());
    for i in by_name {
        if slices.last() != Some(&slice_of(i)) {
            slices.push(slice_of(i));
        }
        slice[i] = slices.len() - 1;
    }
    let (mut total, mut total_lacks) = (Weighed::default(), vec![false; slices.len()]);
    let mut by_day = std::collections::BTreeMap::new();
    for (day, rows) in &weights.days {
        let (mut weighed, mut lacks) = (Weighed::default(), vec![false; slices.len()]);
        for r in rows {
            match found[r.series] {
                Some(Some(b)) => weighed.add(slice_of(r.series), r.weights, Some(b)),
                Some(None) if r.weights.energy_distance_m > 0.0 => lacks[slice[r.series]] = true,
                _ => {}
            }
        }
        total.merge(weighed.clone());
        for ((lacking, t), name) in lacks.iter().zip(total_lacks.iter_mut()).zip(&slices) {
            if *lacking {
                *t = true;
                weighed.lacks(*name);
            }
        }
        by_day.insert(&**day, weighed);
    }
    for (_, name) in total_lacks.iter().zip(&slices).filter(|(lacking, _)| **lacking) {
        total.lacks(*name);
    }
    (by_day, total)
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
        let weights = parts.weights.as_ref();
        let (groups, total) = grouped(&operation, weights.map(|w| (w, false)), group, &baselines);
        let (surveys, surveys_total) = grouped(&surveys, weights.map(|w| (w, true)), group, &baselines);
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
