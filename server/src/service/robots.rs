//! The read side of the robots: the fleet overview with its totals, one robot, its telemetry
//! series, its probes and events (newest first, paged), and what the live streams send. Each
//! question is one method returning one typed view; REST serialises the view, the pages render it,
//! and the dashboard's script shows what it is sent without computing it again.

use super::bounds::{self, Check, Span};
use super::page::{PageArgs, before_cursor, cut, fetch};
use super::{Fleet, ReadError};
use crate::db::overview::{OverviewRow, Robots};
use crate::db::queries::{Robot, SeriesPoint};
use proto::params::ControllerKind;
use proto::vocab::{EventKind, Phase};
use proto::wire::{ConfigWire, Info};
use serde::Serialize;
use utoipa::ToSchema;

/// A UTC day in ms: "today" starts at the last midnight UTC.
pub const DAY_MS: i64 = 86_400_000;
/// The window of "the last minute" figures.
pub const MINUTE_MS: i64 = 60_000;
/// The most points a telemetry series returns.
pub const MAX_POINTS: i64 = 5000;
/// Points a series aims at when the client gives no step.
pub const DEFAULT_POINTS: i64 = 500;
/// Robots a page of `GET /robots` holds by default, and at most.
pub const ROBOTS_PAGE: u32 = 100;
pub const MAX_ROBOTS_PAGE: u32 = 1000;
/// How long a silent robot keeps its last-seen series in `/metrics` (then it is taken as gone).
pub const LAST_SEEN_WITHIN_MS: i64 = 86_400_000;
/// The range a series or a list covers when the client gives no `from`.
pub const DEFAULT_SPAN_MS: i64 = 3_600_000;

/// A robot as the fleet overview shows it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, ToSchema)]
pub struct RobotView {
    pub id: String,
    pub online: bool,
    pub last_seen_ms: Option<i64>,
    pub app: Option<String>,
    pub profile: Option<String>,
    /// The controller configured when the newest sample was taken.
    #[schema(value_type = Option<String>, example = "frontier")]
    pub controller: Option<ControllerKind>,
    pub phase: Option<Phase>,
    /// Configuration in force: CPU frequency and target speed.
    pub freq_khz: Option<i64>,
    pub speed_mps: Option<f64>,
    pub entropy_bits: Option<f64>,
    pub throughput: Option<f64>,
    pub cpu_w: Option<f64>,
    pub motor_w: Option<f64>,
    pub base_w: Option<f64>,
    /// Time of the newest sample.
    pub t_ms: Option<i64>,
    /// Energy over distance of the last minute of telemetry.
    pub j_per_m_last_minute: Option<f64>,
    /// Energy since midnight UTC, the distance of the samples that measured it, and all distance.
    pub energy_today_j: f64,
    pub energy_distance_today_m: f64,
    pub distance_today_m: f64,
    pub energy_total_j: Option<f64>,
    pub distance_total_m: Option<f64>,
    /// Reported thresholds and safe values.
    #[schema(value_type = Object)]
    pub config: Option<ConfigWire>,
    /// Fields on which the robot runs other values than its desired configuration (empty: none,
    /// or nothing desired); the reconciler pushes them again.
    pub drift: Vec<&'static str>,
    /// Why it needs an operator's attention, most urgent first (empty: it does not).
    pub attention: Vec<super::fleet_page::Attention>,
    pub freqs_khz: Vec<u32>,
    pub speeds_mps: Vec<f64>,
}

/// The fleet's figures of today, summed here once: the page and its live updates show these.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct FleetTotals {
    pub robots: usize,
    pub online: usize,
    /// Energy since midnight UTC of every robot.
    pub energy_today_j: f64,
    /// Distance since midnight UTC of every robot (all of it, measured energy or not).
    pub distance_today_m: f64,
    /// Energy today over the distance of the samples that measured it.
    pub j_per_m_today: Option<f64>,
}

impl FleetTotals {
    /// The totals of `robots` (the whole fleet).
    pub fn of(robots: &[RobotView]) -> FleetTotals {
        let energy: f64 = robots.iter().map(|r| r.energy_today_j).sum();
        let measured: f64 = robots.iter().map(|r| r.energy_distance_today_m).sum();
        FleetTotals {
            robots: robots.len(),
            online: robots.iter().filter(|r| r.online).count(),
            energy_today_j: energy,
            distance_today_m: robots.iter().map(|r| r.distance_today_m).sum(),
            j_per_m_today: (measured > 0.0).then(|| energy / measured),
        }
    }
}

/// The whole fleet: its totals and every robot (the fleet page and its `fleet` push).
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct FleetOverview {
    pub totals: FleetTotals,
    pub robots: Vec<RobotView>,
}

/// A page of robots, by name.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct RobotPage {
    pub items: Vec<RobotView>,
    /// Pass as `cursor` for the next page; `null` on the last.
    pub next: Option<String>,
}

/// A downsampled telemetry point.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct Point {
    pub t_ms: i64,
    pub samples: i64,
    /// Means of the bucket's samples that measured them; `null` when none did.
    pub cpu_w: Option<f64>,
    pub motor_w: Option<f64>,
    pub base_w: Option<f64>,
    pub speed_mps: Option<f64>,
    pub throughput: Option<f64>,
    pub throughput_min: Option<f64>,
    pub entropy_bits: Option<f64>,
    /// Mean frequency; `null` from the rollups, which do not keep it (nor the powers and the lowest
    /// throughput).
    pub freq_khz: Option<f64>,
    /// Energy of the bucket's samples that measured it; `null` when none did.
    pub energy_j: Option<f64>,
    pub distance_m: f64,
    /// Energy over the distance of the samples that measured it.
    pub j_per_m: Option<f64>,
    /// The time the point sums: the step asked for, or, before the raw rows' horizon (they were
    /// pruned), the whole minutes of the rollups it was read from; 0 for one sample (the live
    /// stream's).
    pub resolution_ms: i64,
}

impl Point {
    /// A point of a series, summing `resolution_ms`.
    fn of(p: SeriesPoint, resolution_ms: i64) -> Point {
        Point { resolution_ms, ..Point::from(p) }
    }
}

impl From<SeriesPoint> for Point {
    fn from(p: SeriesPoint) -> Point {
        Point {
            resolution_ms: 0,
            t_ms: p.t_ms,
            samples: p.samples,
            cpu_w: p.cpu_w,
            motor_w: p.motor_w,
            base_w: p.base_w,
            speed_mps: p.speed_mps,
            throughput: p.throughput,
            throughput_min: p.throughput_min,
            entropy_bits: p.entropy_bits,
            freq_khz: p.freq_khz,
            energy_j: p.energy_j,
            distance_m: p.distance_m,
            j_per_m: match (p.energy_j, p.energy_distance_m) {
                (Some(e), Some(d)) if d > 0.0 => Some(e / d),
                _ => None,
            },
        }
    }
}

/// A measured configuration.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct ProbeView {
    pub t_ms: i64,
    pub app: String,
    pub freq_khz: i64,
    pub speed_mps: f64,
    /// `null` when the probe did not measure it.
    pub entropy_bits: Option<f64>,
    pub j_per_m: Option<f64>,
    pub throughput: Option<f64>,
    pub feasible: bool,
    pub accepted: bool,
}

/// A page of probes, newest first.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct ProbePage {
    pub items: Vec<ProbeView>,
    /// Pass as `cursor` for older probes; `null` on the last page.
    pub next: Option<String>,
}

/// A controller or agent event.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct EventView {
    pub t_ms: i64,
    pub kind: EventKind,
    pub detail: String,
}

/// A page of events, newest first.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct EventPage {
    pub items: Vec<EventView>,
    /// Pass as `cursor` for older events; `null` on the last page.
    pub next: Option<String>,
}

/// A robot a live stream follows, with where its events start.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Followed {
    pub(super) id: i64,
    pub name: String,
    /// The newest event's row id when the stream opened: only later ones are sent.
    pub after_event: i64,
}

/// A name of a closed vocabulary as the store holds it. The ingest stores only names this build
/// knows; a row an older build stored with another name reads as unknown (`None`), logged.
fn stored<T: std::str::FromStr>(what: &str, name: Option<String>) -> Option<T>
where
    T::Err: std::fmt::Display,
{
    let name = name?;
    name.parse().map_err(|e| tracing::warn!(what, %name, error = %e, "a stored name this build does not know")).ok()
}

/// An event as stored; an event kind this build does not know (an older build's row) is
/// left out, logged.
fn event_view(t_ms: i64, kind: String, detail: String) -> Option<EventView> {
    stored("event kind", Some(kind)).map(|kind| EventView { t_ms, kind, detail })
}

/// A robot's reported info (its grid and configuration), when it sent a readable one.
pub(super) fn info_of(r: &Robot) -> Option<Info> {
    r.info_json.as_deref().and_then(|j| serde_json::from_str(j).ok())
}

fn view(o: OverviewRow) -> RobotView {
    let info = info_of(&o.robot);
    let r = o.robot;
    let (e, d) = (o.minute_energy_j.unwrap_or(0.0), o.minute_energy_distance_m.unwrap_or(0.0));
    let mut v = RobotView {
        id: r.name,
        online: r.online,
        last_seen_ms: r.last_seen_ms,
        app: r.app,
        profile: r.profile,
        controller: o.controller.and_then(|name| {
            ControllerKind::named(&name)
                .map_err(|e| tracing::warn!(%name, error = %e, "a stored controller this build does not know"))
                .ok()
        }),
        phase: stored("phase", o.phase),
        freq_khz: o.freq_khz,
        speed_mps: o.speed_target_mps,
        entropy_bits: o.entropy_bits,
        throughput: o.throughput_mean,
        cpu_w: o.cpu_w,
        motor_w: o.motor_w,
        base_w: o.base_w,
        t_ms: o.t_ms,
        j_per_m_last_minute: (d > 0.0).then(|| e / d),
        energy_today_j: o.day_energy_j.unwrap_or(0.0),
        energy_distance_today_m: o.day_energy_distance_m.unwrap_or(0.0),
        distance_today_m: o.day_distance_m.unwrap_or(0.0),
        energy_total_j: o.energy_total_j,
        distance_total_m: o.distance_total_m,
        config: info.as_ref().map(|i| i.config.clone()),
        drift: info.as_ref().map_or_else(Vec::new, |i| {
            super::config::drift(
                i,
                o.desired_expected.as_deref(),
                o.desired_confirmed.as_deref(),
                o.desired_confirmed_boot.as_deref(),
            )
        }),
        freqs_khz: info.as_ref().map(|i| i.freqs_khz.clone()).unwrap_or_default(),
        speeds_mps: info.as_ref().map(|i| i.speeds_mps.clone()).unwrap_or_default(),
        attention: Vec::new(),
    };
    v.attention = super::fleet_page::Attention::of(&v);
    v
}

impl Fleet {
    /// When each robot seen in the last [`LAST_SEEN_WITHIN_MS`] was last seen (a sample, or its
    /// presence changing), from the database: the offline alert's series, which must outlive a
    /// server restart and a robot's silence, and end once the robot is taken as gone.
    pub async fn last_seen_by_robot(&self) -> Result<Vec<(String, i64)>, crate::db::DbError> {
        self.db.robots_seen_since(self.clock.now_ms() - LAST_SEEN_WITHIN_MS).await
    }

    /// Now, from the injected clock.
    pub fn now_ms(&self) -> i64 {
        self.clock.now_ms()
    }

    /// `[from, to)` from a client's optional ends: `to` defaults to now, `from` to `default_ms`
    /// before it.
    pub fn span(&self, from: Option<i64>, to: Option<i64>, default_ms: i64) -> Result<Span, ReadError> {
        bounds::time_range(from, to, default_ms, self.now_ms())
    }

    pub(super) async fn robot_row(&self, name: &str) -> Result<Robot, ReadError> {
        self.db.robot(name).await?.ok_or_else(|| ReadError::UnknownRobot(name.to_owned()))
    }

    /// The overview rows `which` names, "today" and "the last minute" by the clock.
    async fn overview(&self, which: Robots<'_>) -> Result<Vec<RobotView>, ReadError> {
        let now = self.now_ms();
        let rows = self.db.overview(which, now - MINUTE_MS, now - now.rem_euclid(DAY_MS)).await?;
        Ok(rows.into_iter().map(view).collect())
    }

    /// Every robot and the fleet's totals of today.
    pub async fn fleet_overview(&self) -> Result<FleetOverview, ReadError> {
        let robots = self.overview(Robots::default()).await?;
        Ok(FleetOverview { totals: FleetTotals::of(&robots), robots })
    }

    /// A page of robots in name order ([`ROBOTS_PAGE`] by default, at most [`MAX_ROBOTS_PAGE`]).
    pub async fn robots(&self, page: &PageArgs) -> Result<RobotPage, ReadError> {
        let limit = page.limit_within(ROBOTS_PAGE, MAX_ROBOTS_PAGE)?;
        if let Some(c) = &page.cursor {
            Check::default().text("cursor", Some(c), proto::wire::MAX_ID_LEN).done()?;
        }
        let which = Robots { name: None, after: page.cursor.as_deref(), limit: Some(fetch(limit)) };
        let (items, next) = cut(self.overview(which).await?, limit, |r| r.id.clone());
        Ok(RobotPage { items, next })
    }

    /// One robot.
    pub async fn robot(&self, name: &str) -> Result<RobotView, ReadError> {
        let which = Robots { name: Some(name), ..Robots::default() };
        self.overview(which).await?.pop().ok_or_else(|| ReadError::UnknownRobot(name.to_owned()))
    }

    /// A robot's telemetry over `span`, averaged into buckets of `step` ms (default: about
    /// [`DEFAULT_POINTS`] buckets; at most [`MAX_POINTS`]).
    pub async fn telemetry(&self, name: &str, span: Span, step: Option<i64>) -> Result<Vec<Point>, ReadError> {
        let width = span.to - span.from;
        let step = step.unwrap_or((width / DEFAULT_POINTS).max(1));
        if !(1..=bounds::MAX_UNIX_MS).contains(&step) {
            return Err(ReadError::invalid("step", format!("must be 1 to {} ms, got {step}", bounds::MAX_UNIX_MS)));
        }
        if width / step > MAX_POINTS {
            return Err(ReadError::invalid(
                "step",
                format!("gives more than {MAX_POINTS} points; use at least {} ms", width / MAX_POINTS + 1),
            ));
        }
        let r = self.robot_row(name).await?;
        // Before the horizon (rounded up to a minute: the rollup of the minute it falls in holds
        // that minute's kept rows too), the raw rows may be gone: the minute rollups answer.
        let raw_from = match self.db.horizons().await?.telemetry {
            Some(h) if span.from < h => (h + MINUTE_MS - 1).div_euclid(MINUTE_MS) * MINUTE_MS,
            _ => span.from,
        };
        let mut points = Vec::new();
        if raw_from > span.from {
            let from = span.from.div_euclid(MINUTE_MS) * MINUTE_MS;
            let rstep = ((step + MINUTE_MS - 1) / MINUTE_MS).max(1) * MINUTE_MS;
            let rows = self.db.series_from_rollups(r.id, from, raw_from.min(span.to), rstep).await?;
            points.extend(rows.into_iter().map(|p| Point::of(p, rstep)));
        }
        if raw_from < span.to {
            let rows = self.db.series(r.id, raw_from.max(span.from), span.to, step).await?;
            points.extend(rows.into_iter().map(|p| Point::of(p, step)));
        }
        Ok(points)
    }

    /// A robot's probes over `span`, newest first.
    pub async fn probes(&self, name: &str, span: Span, page: &PageArgs) -> Result<ProbePage, ReadError> {
        let (limit, before) = (page.limit()?, page.before()?);
        let r = self.robot_row(name).await?;
        let rows = self.db.probes(r.id, span.pair(), before, fetch(limit)).await?;
        let (rows, next) = cut(rows, limit, |p| before_cursor(p.t_ms, p.id));
        let items = rows
            .into_iter()
            .map(|p| ProbeView {
                t_ms: p.t_ms,
                app: p.app,
                freq_khz: p.freq_khz,
                speed_mps: p.speed_mps,
                entropy_bits: p.entropy_bits,
                j_per_m: p.j_per_m,
                throughput: p.throughput,
                feasible: p.feasible,
                accepted: p.accepted,
            })
            .collect();
        Ok(ProbePage { items, next })
    }

    /// A robot's events over `span`, newest first.
    pub async fn events(&self, name: &str, span: Span, page: &PageArgs) -> Result<EventPage, ReadError> {
        let (limit, before) = (page.limit()?, page.before()?);
        let r = self.robot_row(name).await?;
        let rows = self.db.events(r.id, span.pair(), before, fetch(limit)).await?;
        let (rows, next) = cut(rows, limit, |e| before_cursor(e.t_ms, e.id));
        let items = rows.into_iter().filter_map(|e| event_view(e.t_ms, e.kind, e.detail)).collect();
        Ok(EventPage { items, next })
    }

    /// A robot for a live stream: only events stored from now on are sent.
    pub async fn follow(&self, name: &str) -> Result<Followed, ReadError> {
        let r = self.robot_row(name).await?;
        Ok(Followed { after_event: self.db.last_event_id(r.id).await?, id: r.id, name: r.name })
    }

    /// The followed robot's samples after `after_ms`, oldest first, at most `limit`, as points of
    /// one sample each.
    pub async fn samples_after(&self, robot: &Followed, after_ms: i64, limit: i64) -> Result<Vec<Point>, ReadError> {
        Ok(self.db.telemetry_after(robot.id, after_ms, limit).await?.into_iter().map(Point::from).collect())
    }

    /// The followed robot's events stored after its cursor, oldest first, at most `limit`; the
    /// cursor moves past them.
    pub async fn events_after(&self, robot: &mut Followed, limit: i64) -> Result<Vec<EventView>, ReadError> {
        let rows = self.db.events_after(robot.id, robot.after_event, limit).await?;
        if let Some(last) = rows.last() {
            robot.after_event = last.id;
        }
        Ok(rows.into_iter().filter_map(|e| event_view(e.t_ms, e.kind, e.detail)).collect())
    }
}
